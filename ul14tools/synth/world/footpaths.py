"""Footpaths: from building entrances straight out to the nearest road, and free curves."""
from __future__ import annotations

import numpy as np

from .common import PATH, px
from .geometry import resample, unit_vectors
from .occupancy import OccupancyGrid
from .raster import polyline
from .site import Z_PATHS, Site


def place_footpaths(site: Site, road_grid: OccupancyGrid) -> None:
    """`road_grid`: where the roads and their sidewalks are."""
    _entrance_paths(site, road_grid)
    _free_paths(site, road_grid)
    for pts, width in site.footpaths:
        site.occupied.mark_line(pts, width + px(1.0))
    footpaths = site.footpaths

    def draw_paths(ground):
        for pts, width in footpaths:
            polyline(ground, pts, PATH, width)
    site.add_ground(Z_PATHS, draw_paths)


def _entrance_paths(site: Site, road_grid: OccupancyGrid) -> None:
    rng, size = site.rng, site.size
    for b in site.buildings:
        c, hl, hw, angle = b.parts[0]
        if rng.random() > 0.75:
            continue
        along, across = unit_vectors(angle)
        s = 1 if rng.random() < 0.5 else -1
        outwards = s * across
        start = c + (hw + px(1.0)) * outwards + rng.uniform(-0.5, 0.5) * hl * along
        # walk outwards until a road / sidewalk
        step = px(1.0)
        p = start.copy()
        reached = False
        for _k in range(int(px(45) / step)):
            p = p + step * outwards
            if road_grid.at(*p):
                reached = True
                break
            if not (0 <= p[0] < size and 0 <= p[1] < size):
                break
        if reached and np.hypot(*(p - start)) > px(3):
            site.footpaths.append((np.array([start, p]), px(rng.uniform(1.8, 3.0))))


def _free_paths(site: Site, road_grid: OccupancyGrid) -> None:
    """Gentle curves (quadratic Bezier) across open ground, which may cross roads."""
    rng, size = site.rng, site.size
    wanted = int(site.area_m2 / 12000.0)
    placed = 0
    for _ in range(wanted * 10):
        if placed >= wanted:
            break
        p0 = rng.uniform(0, size, 2)
        p2 = rng.uniform(0, size, 2)
        if np.hypot(*(p2 - p0)) < px(25) or np.hypot(*(p2 - p0)) > px(150):
            continue
        mid = (p0 + p2) / 2 + rng.uniform(-0.3, 0.3, 2) * np.hypot(*(p2 - p0))
        t = np.linspace(0, 1, 40)[:, None]
        pts = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * mid + t ** 2 * p2
        q, _ = resample(pts, px(1.0))
        inside = [p for p in q if 0 <= p[0] < size and 0 <= p[1] < size]
        if len(inside) < 10:
            continue
        if any(site.occupied.at(*p) and not road_grid.at(*p) for p in q):
            continue
        site.footpaths.append((pts, px(rng.uniform(1.8, 2.8))))
        placed += 1
