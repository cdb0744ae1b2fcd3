"""A satellite orthophoto as a real one is: taken off-nadir, then georeferenced at ground level
(issue 20). The ground stays where it is; whatever stands up leans away from the satellite by
``height * tan(view angle)``, shows the wall that faces the satellite, and hides the ground
behind it. Rays over the height field (raycast.py); walls drawn as facades (facades.py)."""
from __future__ import annotations

import math

import numpy as np

from .facades import shade_walls
from .raycast import cast, look_up
from .world.common import METRES_PER_PX


def lean_px_per_m(view_deg: float, azimuth_deg: float, metres_per_px: float = METRES_PER_PX):
    """(wx, wy): how far a ray climbs towards the satellite, px per metre of height.
    ``azimuth_deg``: the direction of the satellite seen from the ground, clockwise from north
    (north = up = -y in the image), as satellite metadata gives it."""
    shift = math.tan(math.radians(view_deg)) / metres_per_px
    a = math.radians(azimuth_deg)
    return shift * math.sin(a), -shift * math.cos(a)


def off_nadir(ortho: np.ndarray, heights: np.ndarray, view_deg: float, azimuth_deg: float,
              kind: np.ndarray | None = None, step_m: float = 0.25, facades: bool = True) -> np.ndarray:
    """``ortho`` (H x W x 3 uint8, drawn at ground positions, roofs on their footprints) as a
    satellite ``view_deg`` off nadir towards ``azimuth_deg`` sees it, on the same ground grid.
    ``kind``: what stands where (heights.py), so that trees are not given facades. Without
    ``facades`` a wall keeps the orthophoto's colour where the ray meets it (an ablation)."""
    if not 0 <= view_deg < 60:
        raise ValueError(f"view angle {view_deg} degrees: give 0 to 60 (satellites image at 0-30)")
    if view_deg == 0 or not heights.any():
        return ortho.copy()
    n = ortho.shape[0]
    ys, xs = np.mgrid[0:n, 0:n].astype(np.float64)
    wx, wy = lean_px_per_m(view_deg, azimuth_deg)
    hits = cast(heights, xs + 0.5, ys + 0.5, wx, wy, step_m=step_m)
    seen = look_up(ortho, hits)
    return shade_walls(seen, ortho, heights, hits, kind) if facades else seen
