"""Example overlays: satellite views with the true (red) and predicted (blue) UAV position."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import atomic
from ..layout import read_test_split
from ..outputs import check_outputs
from ..scoring.api import score
from ..scoring.truth import GroundTruth

TILE = 256
# The image format follows the output's suffix, so that the bytes match the name.
FORMATS = {".png": ".png", ".jpg": ".jpg", ".jpeg": ".jpg"}


def image_format(out: Path) -> str:
    suffix = Path(out).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{out}: name a .png or .jpg file (the format follows the suffix)")
    return FORMATS[suffix]


def render_overlay(data, pred, out, views: int = 4, protocol: str = "ul14",
                   overwrite: bool = False) -> Path:
    """An image strip of ``views`` views spread over the split, each marked and captioned with
    its metre error (PNG or JPEG, by the suffix of ``out``)."""
    fmt = image_format(out)
    if views < 1:
        raise ValueError(f"--views must be at least 1, not {views}")
    check_outputs([out], inputs=[data, pred], overwrite=overwrite)
    split = read_test_split(data)
    truth = GroundTruth.from_split(split)
    results, _ = score(truth, pred, protocol=protocol, allow_missing=True)
    picks = np.linspace(0, len(truth) - 1, num=min(views, len(truth))).round().astype(int)
    tiles = []
    for j in picks:
        q, s = truth.keys[j]
        path = split.root / q / "Satellite" / s
        img = cv2.imread(str(path))
        if img is None:
            raise OSError(f"{path}: cannot decode the satellite view")
        k = TILE / img.shape[1]
        img = cv2.resize(img, (TILE, int(round(img.shape[0] * k))), interpolation=cv2.INTER_AREA)
        gt = (int(truth.label_col[j] * k), int(truth.label_row[j] * k))
        cv2.circle(img, gt, 9, (0, 0, 255), 2)
        if results.covered[j]:
            p = (int(results.pred_col[j] * k), int(results.pred_row[j] * k))
            cv2.circle(img, p, 6, (255, 128, 0), 2)
            caption = f"{results.error_m[j]:.1f} m"
        else:
            caption = "no prediction"
        cv2.rectangle(img, (0, 0), (TILE, 22), (0, 0, 0), -1)
        cv2.putText(img, f"{q} {s}: {caption}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    height = max(t.shape[0] for t in tiles)
    strip = np.hstack([np.pad(t, ((0, height - t.shape[0]), (0, 4), (0, 0))) for t in tiles])
    ok, buf = cv2.imencode(fmt, strip)
    if not ok:
        raise OSError(f"{out}: could not encode the overlay as {fmt}")
    atomic.write_bytes(out, buf.tobytes())
    return Path(out)
