"""A coarse occupancy grid: where the placement steps may still put something."""
from __future__ import annotations

import cv2
import numpy as np

from .raster import fill, polyline


class OccupancyGrid:
    """One cell per `cell` x `cell` pixels; a cell is 1 once anything covers part of it."""

    def __init__(self, size: int, cell: int = 4):
        self.cell = cell
        self.cells = -(-size // cell)
        self.grid = np.zeros((self.cells, self.cells), np.uint8)
        self._clearance = None       # distance to the nearest occupied cell, px, cached
        self._clearance_key = -1     # ... for the grid with this many occupied cells

    def free(self, polys, min_inside: float = 0.8) -> bool:
        """Whether the polygons touch nothing occupied and at least `min_inside` of them lies
        inside the world."""
        q = [np.asarray(p, np.float64) / self.cell for p in polys]
        allp = np.vstack(q)
        x0, y0 = np.floor(allp.min(0)).astype(int) - 1
        x1, y1 = np.ceil(allp.max(0)).astype(int) + 2
        local = np.zeros((y1 - y0, x1 - x0), np.uint8)
        fill(local, [p - (x0, y0) for p in q], 1)
        total = int(local.sum())
        gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x1, self.cells), min(y1, self.cells)
        if total == 0 or gx0 >= gx1 or gy0 >= gy1:
            return False
        inside = local[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0]
        if int(inside.sum()) < min_inside * total:
            return False
        return not np.any(inside & self.grid[gy0:gy1, gx0:gx1])

    def mark(self, polys) -> None:
        fill(self.grid, [np.asarray(p, np.float64) / self.cell for p in polys], 1)

    def mark_line(self, pts, thick: float) -> None:
        polyline(self.grid, np.asarray(pts, np.float64) / self.cell, 1, thick / self.cell + 1)

    def sample(self, rng: np.random.Generator, min_dist_px: float):
        """A random point at least min_dist_px from anything occupied, or None."""
        key = int(self.grid.sum())
        if self._clearance is None or self._clearance_key != key:
            free = (self.grid == 0).astype(np.uint8)
            free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = 0
            self._clearance = cv2.distanceTransform(free, cv2.DIST_L2, 3).ravel() * self.cell
            self._clearance_key = key
        candidates = np.flatnonzero(self._clearance >= min_dist_px)
        if len(candidates) == 0:
            return None
        i = int(candidates[int(rng.integers(len(candidates)))])
        return np.array([(i % self.cells + rng.uniform()) * self.cell,
                         (i // self.cells + rng.uniform()) * self.cell])

    def at(self, x: float, y: float) -> bool:
        """Whether the point is occupied; outside the world counts as occupied."""
        i, j = int(y // self.cell), int(x // self.cell)
        if not (0 <= i < self.cells and 0 <= j < self.cells):
            return True
        return bool(self.grid[i, j])
