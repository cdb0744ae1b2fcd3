"""How one imagery year looks: season, sun, colour balance, sharpness, grain; its ground palette."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import (BANK, COURT, COURT_EDGE, CURB, DIRT, LAWN, MEADOW, N_GROUND_CLASSES,
                     PARKING, PATH, PITCH, PLAZA, ROAD, STREAM_LOOK, STREAM_SEASONS, TRACK, WATER,
                     seeded_rng)
from .geometry import lerp


@dataclass
class Look:
    index: int           # the year's position among the imagery years
    season: float        # 0 dry / winter .. 1 lush summer
    sun_az: float        # degrees clockwise from north
    sun_el: float        # degrees above the horizon
    wb: np.ndarray       # per-channel gains
    brightness: float
    contrast: float
    gamma: float
    saturation: float
    haze: float
    haze_col: np.ndarray
    blur: float
    grain: float
    shadow_depth: float  # fraction of light left in shadow
    paint_fresh: float
    mow_amp: float
    seam: tuple | None   # (a, b, c, gain): gain where a*x + b*y > c
    bare_trees: bool


def make_looks(seed: int, years) -> dict[int, Look]:
    """Green and dry years alternate (which comes first depends on the seed)."""
    order = {y: i for i, y in enumerate(sorted(years))}
    flip = int(seeded_rng(seed, STREAM_SEASONS).integers(2))
    looks = {}
    for y in years:
        r = seeded_rng(seed, STREAM_LOOK, y)
        i = order[y]
        green = (i + flip) % 2 == 0
        season = r.uniform(0.72, 1.0) if green else r.uniform(0.0, 0.35)
        el = r.uniform(50, 68) if green else r.uniform(27, 42)
        az = r.uniform(125, 152) if green else r.uniform(160, 210)
        wb = np.array([r.uniform(0.9, 1.1), r.uniform(0.95, 1.05), r.uniform(0.88, 1.12)])
        wb /= wb.mean()
        seam = None
        if r.random() < 0.6:   # a mosaic seam between two acquisitions
            t = r.uniform(0, math.pi)
            seam = (math.cos(t), math.sin(t), r.uniform(0.3, 0.7), r.uniform(0.95, 1.05))
        looks[y] = Look(
            index=i, season=float(season), sun_az=float(az), sun_el=float(el), wb=wb,
            brightness=float(r.uniform(0.88, 1.12)), contrast=float(r.uniform(0.85, 1.15)),
            gamma=float(r.uniform(0.85, 1.15)), saturation=float(r.uniform(0.75, 1.15)),
            haze=float(r.uniform(0.0, 0.12)),
            haze_col=np.array([r.uniform(150, 190), r.uniform(165, 200), r.uniform(185, 225)]),
            blur=float(r.uniform(0.5, 1.2)), grain=float(r.uniform(2.0, 5.0)),
            shadow_depth=float(r.uniform(0.38, 0.55)), paint_fresh=float(r.uniform(0.55, 1.0)),
            mow_amp=float(r.uniform(0.0, 0.06)) * (1.0 if green else 0.4), seam=seam,
            bare_trees=bool(r.random() < 0.5))
    return looks


def ground_palette(colours: dict, look: Look) -> np.ndarray:
    """(N_GROUND_CLASSES, 3) float32 RGB of every ground class this year."""
    s = look.season
    palette = np.zeros((N_GROUND_CLASSES, 3), np.float64)
    palette[LAWN] = lerp([150, 140, 100], [92, 114, 60], s)
    palette[MEADOW] = lerp([160, 146, 108], [106, 118, 68], s)
    palette[DIRT] = [146, 126, 100]
    palette[ROAD] = colours["road"]
    palette[PARKING] = colours["parking"]
    palette[PATH] = colours["path"]
    palette[PLAZA] = colours["plaza"]
    palette[CURB] = [198, 196, 190]
    palette[WATER] = lerp(colours["water"], np.asarray(colours["water"]) * [0.9, 1.1, 0.8], s)
    palette[BANK] = lerp([128, 116, 92], [96, 104, 70], s)
    palette[TRACK] = colours["track"]
    palette[PITCH] = [58, 118, 62] if colours["turf"] else lerp([140, 134, 84], [72, 128, 48], s)
    palette[COURT] = colours["court"]
    palette[COURT_EDGE] = colours["court_edge"]
    return palette.astype(np.float32)


def sun_vectors(look: Look) -> tuple[np.ndarray, float]:
    """(dx, dy) towards the sun, and metres of shadow per metre of height."""
    az = math.radians(look.sun_az)
    toward = np.array([math.sin(az), -math.cos(az)])
    shadow_len = 1.0 / math.tan(math.radians(look.sun_el))
    return toward, shadow_len
