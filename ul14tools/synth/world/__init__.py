"""A synthetic university campus seen from a satellite, one orthophoto per imagery year.

Pure arrays, no file I/O. The layout (roads, buildings, trees, lawns, sports fields, water,
parking) is drawn once from the seed (layout.py and the placement modules it calls); every
imagery year then renders that layout (render.py) with its own look (look.py): season, sun
(shadow direction and length), colour balance, sharpness and grain, and with the few things that
really change between two acquisitions: some buildings built or demolished, one roof repainted,
cars parked elsewhere. All sizes are chosen in metres and converted with ``METRES_PER_PX``, so a
small world simply holds fewer things.

Drawing uses cv2 (polygons, lines, circles, blurs) and numpy; everything random comes from
``numpy.random.default_rng`` generators derived from the seed (no global state), so a seed
always gives the same pixels. The order of the draws is part of that promise: a change that
adds, drops or reorders one changes every image after it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import METRES_PER_PX
from .layout import build_layout
from .look import make_looks
from .render import render_year

__all__ = ["METRES_PER_PX", "WorldSpec", "build_world", "render_world"]


@dataclass(frozen=True)
class WorldSpec:
    size_px: int = 3000          # the square orthophoto side, pixels
    years: tuple[int, ...] = (2019, 2022)


def render_world(seed: int, spec: WorldSpec = WorldSpec()) -> dict[int, np.ndarray]:
    """{year: HxWx3 uint8 RGB orthophoto}; same layout in every year, deterministic for a seed."""
    return build_world(seed, spec)[1]


def build_world(seed: int, spec: WorldSpec = WorldSpec()):
    """(layout, {year: orthophoto}): :func:`render_world` with the layout it drew, for what needs
    the third dimension (world/heights.py)."""
    size = int(spec.size_px)
    if size < 64:
        raise ValueError(f"size_px must be at least 64, got {spec.size_px}")
    years = tuple(int(y) for y in spec.years)
    if not years or len(set(years)) != len(years):
        raise ValueError(f"years must be distinct and non-empty, got {spec.years}")
    layout = build_layout(seed, size, len(years))
    looks = make_looks(seed, years)
    return layout, {y: render_year(layout, looks[y], seed, y) for y in years}
