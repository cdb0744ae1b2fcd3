"""Trees: along roads and paths, in clusters, scattered, as hedges; none on built ground."""
from __future__ import annotations

import numpy as np

from .common import DECIDUOUS, EVERGREEN, SHRUB, px
from .geometry import circle_poly, resample
from .occupancy import OccupancyGrid
from .site import Site


def place_trees(site: Site, road_grid: OccupancyGrid, building_grid: OccupancyGrid) -> np.ndarray:
    """All trees of the site as an (n, 6) array: x, y, radius px, height m, kind, density."""
    _street_trees(site)
    _tree_clusters(site)
    _scattered_trees(site)
    _footpath_trees(site)
    _hedges(site)
    kept = [t for t in site.trees if _on_open_ground(site, t, road_grid, building_grid)]
    return np.array(kept, np.float64).reshape(-1, 6)


def _street_trees(site: Site) -> None:
    rng, size = site.rng, site.size
    for r in site.straight_roads():
        for s in (-1, 1):
            if rng.random() > 0.6:
                continue
            spacing = px(rng.uniform(7, 12))
            radius = px(rng.uniform(2.2, 3.6))
            kind = DECIDUOUS if rng.random() < 0.8 else EVERGREEN
            off = r.width / 2 + r.sidewalk + px(0.8) + radius * 0.5
            base = site.centre + r.offset * r.normal + s * off * r.normal
            lo, hi = max(r.start, -size), min(r.end, size)
            for t in np.arange(lo + rng.uniform(0, spacing), hi, spacing):
                at = base + t * r.direction + rng.normal(0, px(0.3), 2)
                site.add_tree(at, radius * rng.uniform(0.85, 1.15), rng.uniform(7, 12), kind)


def _tree_clusters(site: Site) -> None:
    rng = site.rng
    for _ in range(int(site.area_m2 / 3500.0) + 1):
        centre = site.occupied.sample(rng, px(4.0))
        if centre is None:
            break
        spread = px(rng.uniform(5, 18))
        p_deciduous = rng.uniform(0.2, 0.95)
        mean_radius_m = rng.uniform(2.5, 5.0)
        for _k in range(int(rng.integers(4, 40))):
            at = centre + rng.normal(0, spread, 2)
            site.add_tree(at, px(mean_radius_m * rng.uniform(0.7, 1.3)), rng.uniform(6, 16),
                          DECIDUOUS if rng.random() < p_deciduous else EVERGREEN)


def _scattered_trees(site: Site) -> None:
    rng = site.rng
    for _ in range(int(site.area_m2 / 2500.0)):
        at = rng.uniform(0, site.size, 2)
        site.add_tree(at, px(rng.uniform(2.0, 5.0)), rng.uniform(5, 14),
                      DECIDUOUS if rng.random() < 0.6 else EVERGREEN)


def _footpath_trees(site: Site) -> None:
    """Rows along some footpaths, on one side or both."""
    rng = site.rng
    for pts, width in site.footpaths:
        if rng.random() < 0.4:
            spacing = px(rng.uniform(7, 11))
            q, _ = resample(pts, spacing)
            radius = px(rng.uniform(2.2, 3.8))
            side = 1 if rng.random() < 0.5 else -1
            for i in range(1, len(q) - 1):
                d = q[i + 1] - q[i - 1]
                d /= max(np.hypot(*d), 1e-9)
                for s in ((-1, 1) if rng.random() < 0.5 else (side,)):
                    at = q[i] + s * (width / 2 + radius * 0.7 + px(1.0)) * np.array([-d[1], d[0]])
                    site.add_tree(at, radius * rng.uniform(0.85, 1.15), rng.uniform(6, 11),
                                  DECIDUOUS)


def _hedges(site: Site) -> None:
    """A hedge is a dense line of small shrubs."""
    rng = site.rng
    for hedge in site.hedges:
        q, _ = resample(hedge, px(0.55))
        width = px(rng.uniform(0.55, 0.8))
        for at in q:
            site.add_tree(at, width * rng.uniform(0.9, 1.15), 1.4, SHRUB)


def _on_open_ground(site: Site, tree, road_grid, building_grid) -> bool:
    """Inside the world and off roads, buildings, water, parking and courts (shrubs only need
    to be off roads and buildings)."""
    x, y, radius, _height, kind, _density = tree
    size = site.size
    if not (-radius < x < size + radius and -radius < y < size + radius):
        return False
    if kind == SHRUB:
        return not road_grid.at(x, y) and not building_grid.at(x, y)
    return site.occupied.free([circle_poly((x, y), max(radius * 0.5, px(0.8)), 8)], 0.0)
