"""Facades: what a camera that is not straight overhead sees of a wall (issue 20). The wall's
colour is its roof's, mixed with concrete grey and darker (walls face sideways, away from most
of the sky); windows are a grid in metres on the wall: a row every ``FLOOR_M`` of height, a
column every ``BAY_M`` along the wall. No random draw: a pure function of what the rays hit."""
from __future__ import annotations

import cv2
import numpy as np

from .raycast import nearest_points, sample_points
from .world.common import METRES_PER_PX

FLOOR_M, BAY_M = 3.0, 2.5
WINDOW_ROWS = (1.0, 2.2)    # metres within a floor
WINDOW_COLS = (0.6, 1.8)    # metres within a bay
CONCRETE = np.array([178.0, 176.0, 170.0], np.float32)
GLASS = np.array([62.0, 74.0, 92.0], np.float32)


def shade_walls(seen: np.ndarray, ortho: np.ndarray, heights: np.ndarray, hits, kind=None,
                origin: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """``seen`` (the orthophoto looked up at the hit points) with wall pixels drawn as facades.
    ``kind`` (heights.py's map of what stands where): the side of a tree crown is foliage, the
    crown's colour a little darker, not a facade; without it every wall is a building's.
    ``origin``: (x0, y0), where ``ortho``, ``heights``, ``kind`` and the hits' coordinates start
    in the whole orthophoto (a UAV photo's crop): the windows are laid out in the world's
    coordinates, so that every photo and the satellite put them at the same places."""
    if not hits.wall.any():
        return seen
    out = seen.astype(np.float32)
    wall = hits.wall
    # the wall's outward normal: down the height field's slope at the hit
    gx = cv2.Sobel(heights, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(heights, cv2.CV_32F, 0, 1, ksize=3)
    hx, hy = hits.x[wall], hits.y[wall]
    sx, sy = sample_points(gx, hx, hy), sample_points(gy, hx, hy)
    norm = np.hypot(sx, sy) + 1e-6
    nx, ny = -sx / norm, -sy / norm
    # the roof's colour a metre inside the wall, blended with concrete
    inside = 1.0 / METRES_PER_PX
    roof = sample_points(ortho, hx - nx * inside, hy - ny * inside).astype(np.float32)
    colour = (0.5 * roof + 0.5 * CONCRETE) * 0.78
    foliage = np.zeros(len(hx), bool)
    if kind is not None:
        from .world.heights import TREE

        what = nearest_points(kind, hx - nx, hy - ny)  # a pixel inside: what the wall belongs to
        foliage = what == TREE
    wx, wy = hx + np.float32(origin[0]), hy + np.float32(origin[1])   # world px
    along_m = (wx * -ny + wy * nx) * METRES_PER_PX
    in_floor = np.mod(hits.z[wall], FLOOR_M)
    in_bay = np.mod(along_m, BAY_M)
    window = ((in_floor >= WINDOW_ROWS[0]) & (in_floor < WINDOW_ROWS[1]) & (in_bay >= WINDOW_COLS[0])
              & (in_bay < WINDOW_COLS[1]))
    window &= ~foliage
    colour[window] = 0.35 * colour[window] + 0.65 * GLASS
    colour[foliage] = roof[foliage] * 0.85
    out[wall] = colour
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
