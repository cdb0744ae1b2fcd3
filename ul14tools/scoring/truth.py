"""Ground truth of a test split as flat numpy arrays, one entry per (query, satellite) pair."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geo
from ..layout import TestSplit

#: A label farther than this from the UAV's GPS (mapped into the view) is inconsistent.
DEFAULT_TOLERANCE_PX = 1.5


@dataclass(frozen=True)
class GroundTruth:
    fingerprint: str
    keys: tuple[tuple[str, str], ...]
    index: dict
    label_row: np.ndarray
    label_col: np.ndarray
    height: np.ndarray
    width: np.ndarray
    tl_lat: np.ndarray
    tl_lon: np.ndarray
    br_lat: np.ndarray
    br_lon: np.ndarray
    uav_lat: np.ndarray
    uav_lon: np.ndarray
    map_size: np.ndarray
    place: np.ndarray
    uav_height: np.ndarray
    n_queries: int

    @classmethod
    def from_split(cls, split: TestSplit) -> "GroundTruth":
        rows = [(q, v) for q in split.queries for v in q.views]
        keys = tuple((q.name, v.name) for q, v in rows)

        def column(get, dtype=np.float64):
            return np.array([get(q, v) for q, v in rows], dtype=dtype)

        return cls(
            fingerprint=split.fingerprint(),
            keys=keys,
            index={k: i for i, k in enumerate(keys)},
            label_row=column(lambda q, v: v.label_row),
            label_col=column(lambda q, v: v.label_col),
            height=column(lambda q, v: v.height),
            width=column(lambda q, v: v.width),
            tl_lat=column(lambda q, v: v.corners.tl_lat),
            tl_lon=column(lambda q, v: v.corners.tl_lon),
            br_lat=column(lambda q, v: v.corners.br_lat),
            br_lon=column(lambda q, v: v.corners.br_lon),
            uav_lat=column(lambda q, v: q.lat),
            uav_lon=column(lambda q, v: q.lon),
            map_size=column(lambda q, v: v.map_size),
            place=column(lambda q, v: q.place, dtype=object),
            uav_height=column(lambda q, v: q.uav_height, dtype=np.int64),
            n_queries=len(split.queries),
        )

    def __len__(self) -> int:
        return len(self.keys)

    def corners(self):
        return self.tl_lat, self.tl_lon, self.br_lat, self.br_lon

    def label_residual_px(self) -> np.ndarray:
        """Pixel distance between each label and the UAV's GPS mapped into its view.

        Uses the pixel-index mapping; a correctly built view is off by at most the rounding of
        the label (about 0.7 px), or 1.2 px if the builder used pixel centres.
        """
        row, col = geo.latlon_to_pixel(self.uav_lat, self.uav_lon, *self.corners(),
                                       self.height, self.width)
        return np.hypot(row - self.label_row, col - self.label_col)

    def inconsistent(self, tolerance_px: float = DEFAULT_TOLERANCE_PX) -> np.ndarray:
        """Boolean mask of views whose label and corners disagree with the UAV's GPS."""
        return ~(self.label_residual_px() <= tolerance_px)

    def side_m(self) -> np.ndarray:
        """Mean real side length of each view in metres (descriptive: haversine, UL14 radius)."""
        ns, ew = geo.view_side_lengths_m(*self.corners())
        return (ns + ew) / 2
