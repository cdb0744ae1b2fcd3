"""Parking lots beside the grid roads: bays of marked slots, parked cars, a hedge or trees."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import DECIDUOUS, PARKING, ROAD, px, random_car_colour
from .geometry import rect
from .raster import fill, polyline
from .roads import MARKED_WIDTH
from .site import Z_PARKING, CarSlot, OilStain, Road, Site

SLOT_WIDTH, SLOT_LENGTH, AISLE = px(2.5), px(5.0), px(6.5)
ROAD_GAP = px(1.6)   # between the sidewalk and the lot


@dataclass(frozen=True)
class _Lot:
    road: Road
    centre: np.ndarray
    side: int             # which side of the road, along its normal
    entrance_end: int     # which end of the lot the driveway is at, along the road
    half_length: float    # along the road
    half_depth: float
    n_bays: int           # double rows of slots with their aisle
    n_slots: int          # slots per row
    ident: int

    @property
    def towards_road(self) -> np.ndarray:
        return -self.side * self.road.normal


def place_parking_lots(site: Site) -> None:
    wide = [r for r in site.straight_roads() if r.width >= MARKED_WIDTH]
    wanted = int(round(site.area_m2 / 25000.0)) + (1 if site.side_m > 70 else 0)
    placed = 0
    for _ in range(wanted * 25):
        if placed >= wanted or not wide:
            break
        road = wide[int(site.rng.integers(len(wide)))]
        lot = _draw_lot(site, road, placed)
        if lot is None:
            continue
        _paint_slots(site, lot)
        _plant_far_edge(site, lot)
        placed += 1


def _draw_lot(site: Site, road: Road, ident: int) -> _Lot | None:
    """A lot beside `road` on free ground, claimed and drawn, or None."""
    rng = site.rng
    n_bays = int(rng.integers(1, 4))
    n_slots = int(rng.integers(6, 22))
    half_length = (n_slots * SLOT_WIDTH + AISLE) / 2
    half_depth = n_bays * (2 * SLOT_LENGTH + AISLE) / 2
    lo, hi = max(road.start, -site.size) + half_length, min(road.end, site.size) - half_length
    if lo >= hi:
        return None
    t = rng.uniform(lo, hi)
    side = 1 if rng.random() < 0.5 else -1
    off = road.width / 2 + road.sidewalk + ROAD_GAP + half_depth
    angle = math.atan2(road.direction[1], road.direction[0])
    origin = road.origin
    centre = origin + t * road.direction + side * off * road.normal
    outline = rect(centre, half_length, half_depth, angle)
    if not site.occupied.free([outline], 0.85):
        return None
    site.occupied.mark([rect(centre, half_length + px(1.5), half_depth + px(1.5), angle)])
    end = 1 if rng.random() < 0.5 else -1
    inner, outer = road.width / 2 - px(0.3), road.width / 2 + road.sidewalk + ROAD_GAP + px(0.3)
    drive_centre = origin + (t + end * (half_length - AISLE / 2)) * road.direction \
        + side * (inner + outer) / 2 * road.normal
    drive = rect(drive_centre, AISLE / 2, (outer - inner) / 2, angle)

    def draw_lot(ground, outline=outline, drive=drive):
        fill(ground, [drive], ROAD)
        fill(ground, [outline], PARKING)
    site.add_ground(Z_PARKING, draw_lot)
    return _Lot(road, centre, side, end, half_length, half_depth, n_bays, n_slots, ident)


def _paint_slots(site: Site, lot: _Lot) -> None:
    """Slot lines, and a car slot (some always taken) with an oil stain in every slot."""
    rng = site.rng
    direction = lot.road.direction
    lw = max(1.0, px(0.12))
    yellow_lines = rng.random() < 0.2
    paint = site.paint_yellow if yellow_lines else site.paint_white
    nn = lot.towards_road  # from the far side towards the road
    start_t = -lot.half_length + (AISLE if lot.entrance_end == -1 else 0.0)
    for b in range(lot.n_bays):
        base = lot.half_depth - b * (2 * SLOT_LENGTH + AISLE)  # from the centre to the far side
        rows = ((base - SLOT_LENGTH / 2, 1), (base - 1.5 * SLOT_LENGTH - AISLE, -1))
        for row_off, facing in rows:
            row_centre = lot.centre - nn * row_off
            for k in range(lot.n_slots + 1):
                p = row_centre + (start_t + k * SLOT_WIDTH) * direction
                polyline(paint, np.array([p - nn * SLOT_LENGTH / 2, p + nn * SLOT_LENGTH / 2]),
                         220, lw, aa=True)
            for k in range(lot.n_slots):
                p = row_centre + (start_t + (k + 0.5) * SLOT_WIDTH) * direction
                angle = math.atan2(nn[1], nn[0]) + (0 if rng.random() < 0.7 else math.pi)
                angle += (facing - 1) * math.pi / 2
                colour = None
                if rng.random() < 0.45:
                    colour = random_car_colour(rng)
                site.car_slots.append(CarSlot(p, angle, colour, lot.ident))
                site.patterns.append(OilStain(p, angle))


def _plant_far_edge(site: Site, lot: _Lot) -> None:
    """A hedge or a row of trees along the side away from the road, or nothing."""
    rng = site.rng
    direction, nn, half_length = lot.road.direction, lot.towards_road, lot.half_length
    far = lot.centre - nn * (lot.half_depth + px(1.2))
    if rng.random() < 0.5:
        site.hedges.append(np.array([far - half_length * direction, far + half_length * direction]))
    elif rng.random() < 0.7:
        n_trees = int(2 * half_length / px(8)) + 1
        for k in range(n_trees):
            at = far - nn * px(1.5) + (-half_length + k * 2 * half_length / max(n_trees - 1, 1)) \
                * direction
            site.add_tree(at, px(rng.uniform(2.3, 3.3)), rng.uniform(6, 10), DECIDUOUS)
