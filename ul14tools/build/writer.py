"""Writing query folders so that a half-written one never appears.

Each query is assembled under ``<split>/.partial/<name>/`` and renamed into place once its UAV
image, every view and both JSON files are written.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from ..layout import Query, SatelliteView, write_query_json
from .options import PARTIAL
from .plan import QueryPlan, ViewPlan



def uav_image(jpeg: bytes, size: int, quality: int) -> bytes:
    """Centre square of the UAV photo resized to ``size``, re-encoded without metadata (the
    source EXIF holds the answer)."""
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("cannot decode the UAV image")
    h, w = img.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    img = cv2.resize(img[top:top + side, left:left + side], (size, size), interpolation=cv2.INTER_AREA)
    return encode(img, ".jpg", quality, bgr=True)


def encode(img: np.ndarray, suffix: str, quality: int, bgr: bool = False) -> bytes:
    if not bgr:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if suffix == ".jpg" else []
    ok, buf = cv2.imencode(suffix, img, params)
    if not ok:
        raise OSError(f"cannot encode {suffix} image")
    return buf.tobytes()


class QueryWriter:
    """Collects the views of the planned queries and publishes each query when complete."""

    def __init__(self, split_dir: Path, quality: int):
        self.split_dir = Path(split_dir)
        self.quality = quality
        self.pending: dict[str, int] = {}

    def partial(self, name: str) -> Path:
        return self.split_dir / PARTIAL / name

    def start(self, plan: QueryPlan, uav_size: int) -> None:
        folder = self.partial(plan.name)
        shutil.rmtree(folder, ignore_errors=True)  # leftovers of an interrupted run
        (folder / "UAV").mkdir(parents=True)
        (folder / "Satellite").mkdir()
        try:
            data = uav_image(plan.item.jpeg(), uav_size, self.quality)
        except (OSError, ValueError) as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise ValueError(f"{plan.item.origin}: {exc}; skipped") from None
        (folder / "UAV" / "0.JPG").write_bytes(data)
        self.pending[plan.name] = len(plan.views)

    def add_view(self, plan: QueryPlan, view: ViewPlan, pixels: np.ndarray) -> bool:
        """Store one view; True when this completed (and published) the query."""
        if plan.name not in self.pending:
            return False
        suffix = Path(view.name).suffix
        (self.partial(plan.name) / "Satellite" / view.name).write_bytes(encode(pixels, suffix, self.quality))
        self.pending[plan.name] -= 1
        if self.pending[plan.name]:
            return False
        del self.pending[plan.name]
        self._publish(plan)
        return True

    def abandon(self, name: str) -> bool:
        """Drop a query that cannot be finished; True if it was still pending."""
        if name not in self.pending:
            return False
        del self.pending[name]
        shutil.rmtree(self.partial(name), ignore_errors=True)
        return True

    def _publish(self, plan: QueryPlan) -> None:
        folder = self.partial(plan.name)
        final = self.split_dir / plan.name
        views = tuple(
            SatelliteView(v.name, final, v.out_size, v.out_size, v.label_row,
                          v.label_col, v.corners, float(v.box.size), v.center_distribute)
            for v in plan.views)
        query = Query(plan.name, plan.place, plan.height, plan.index, final / "UAV" / "0.JPG",
                      plan.item.gps.lat, plan.item.gps.lon, views)
        write_query_json(folder, query, years={v.name: v.year for v in plan.views})
        os.rename(folder, final)
