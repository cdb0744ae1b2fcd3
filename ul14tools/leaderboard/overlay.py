"""Example overlays: satellite views with the true (red) and predicted (blue) UAV position."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import atomic
from ..layout import read_test_split
from ..scoring.api import score
from ..scoring.truth import GroundTruth

TILE = 256


def render_overlay(data, pred, out, views: int = 4, protocol: str = "ul14") -> Path:
    """A PNG strip of ``views`` views spread over the split, each marked and captioned with its
    metre error."""
    split = read_test_split(data)
    truth = GroundTruth.from_split(split)
    results, _ = score(truth, pred, protocol=protocol, allow_missing=True)
    picks = np.linspace(0, len(truth) - 1, num=min(views, len(truth))).round().astype(int)
    tiles = []
    for j in picks:
        q, s = truth.keys[j]
        img = cv2.imread(str(split.root / q / "Satellite" / s))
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
    ok, buf = cv2.imencode(".png", strip)
    atomic.write_bytes(out, buf.tobytes())
    return Path(out)
