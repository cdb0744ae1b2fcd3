"""The campus layout, drawn once from the seed and shared by every imagery year: placement steps
over one Site in a fixed order (each draws from the site's generator in turn, so the order is
part of what a seed means), then the rasters the years are rendered from."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .buildings import place_buildings
from .canopy import Canopy, draw_canopy
from .common import (COURT, COURT_EDGE, CURB, LAWN, MEADOW, PARKING, PATH, PITCH, PLAZA, ROAD,
                     TRACK, px)
from .footpaths import place_footpaths
from .occupancy import OccupancyGrid
from .parking import place_parking_lots
from .roads import finish_roads, make_roads
from .site import Site, new_site
from .sports import place_courts, place_running_track
from .surface import draw_ground_map, noise_fields, texture_fields
from .trees import place_trees
from .water import place_pond


@dataclass
class Layout:
    size: int
    ground: np.ndarray           # (size, size) uint8 ground class
    ground3: np.ndarray          # the same in three channels, for cv2.LUT
    paint_pixels: np.ndarray     # flat indices of painted pixels
    paint_alpha: np.ndarray
    paint_yellow: np.ndarray
    texture: np.ndarray          # 1 + static multiplicative texture
    mowing: np.ndarray | None    # mowing stripes in [-1, 1] on lawns
    vegetation: np.ndarray       # vegetation patchiness (signed)
    noise_low: np.ndarray
    noise_mid: np.ndarray
    noise_fine: np.ndarray
    canopy: Canopy
    trees: np.ndarray            # (K, 6): x, y, r_px, height_m, kind, density
    buildings: list
    car_slots: list
    lanes: list                  # (polyline, offset px) lane centre lines for moving cars
    colours: dict


def build_layout(seed: int, size: int, n_years: int = 2) -> Layout:
    site = new_site(seed, size, n_years)
    site.roads = make_roads(site.rng, size, site.angle)
    place_running_track(site)      # before the roads are final: they make way for it
    finish_roads(site)
    place_pond(site)
    place_parking_lots(site)
    place_courts(site)
    place_buildings(site)
    road_grid, building_grid = _footprints(site)
    place_footpaths(site, road_grid)
    trees = place_trees(site, road_grid, building_grid)

    ground = draw_ground_map(site)
    noise_low, noise_mid, noise_fine = noise_fields(seed, size)
    ground[(ground == LAWN) & (noise_low > 0.9)] = MEADOW   # rough grass where noise_low is high
    texture, mowing, vegetation = texture_fields(site, ground, noise_low, noise_mid, noise_fine)
    canopy = draw_canopy(seed, trees, size, noise_fine)
    paint_pixels, paint_alpha, paint_yellow = _sparse_paint(site, ground)
    return Layout(size=size, ground=ground, ground3=cv2.merge([ground, ground, ground]),
                  paint_pixels=paint_pixels, paint_alpha=paint_alpha, paint_yellow=paint_yellow,
                  texture=texture, mowing=mowing, vegetation=vegetation, noise_low=noise_low,
                  noise_mid=noise_mid, noise_fine=noise_fine, canopy=canopy, trees=trees,
                  buildings=site.buildings, car_slots=site.car_slots, lanes=site.lanes,
                  colours=site.colours)


def _footprints(site: Site) -> tuple[OccupancyGrid, OccupancyGrid]:
    """Where the roads with their sidewalks are, and where the buildings are."""
    roads = OccupancyGrid(site.size)
    for r in site.roads:
        roads.mark_line(r.pts, r.width + 2 * r.sidewalk)
    buildings = OccupancyGrid(site.size)
    for b in site.buildings:
        buildings.mark(b.polys(px(0.5)))
    return roads, buildings


def _sparse_paint(site: Site, ground: np.ndarray):
    """The painted pixels (flat indices), their coverage and whether yellow; paint never
    shows on water or grass."""
    white, yellow = site.paint_white.ravel(), site.paint_yellow.ravel()
    both = np.maximum(white, yellow)
    pixels = np.flatnonzero(both)
    alpha = both[pixels].astype(np.float32) / 255.0
    is_yellow = yellow[pixels] > white[pixels]
    ok = np.isin(ground.ravel()[pixels], (ROAD, PARKING, TRACK, PITCH, COURT, COURT_EDGE, PLAZA,
                                          PATH, CURB))
    return pixels[ok], alpha[ok], is_yellow[ok]
