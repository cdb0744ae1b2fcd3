"""What the placement steps share while a campus is laid out: the site and the things on it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from .common import METRES_PER_PX, STREAM_LAYOUT, seeded_rng
from .geometry import lerp, rect, unit_vectors
from .occupancy import OccupancyGrid

# Ground layers are drawn in this order, later ones over earlier ones.
Z_PATHS, Z_PLAZAS, Z_ROADS, Z_PARKING, Z_TRACK, Z_COURTS, Z_POND = 1, 1.5, 2, 4, 6, 7, 8


@dataclass
class Road:
    pts: np.ndarray          # polyline (x, y) px
    width: float             # px
    sidewalk: float          # px, each side (0: none)
    # straight roads only: the line centre + offset * normal + t * direction, t in [start, end]
    direction: np.ndarray | None = None
    normal: np.ndarray | None = None
    offset: float = 0.0
    start: float = 0.0
    end: float = 0.0
    main: bool = False       # the one wide avenue of the grid

    @property
    def origin(self) -> np.ndarray:
        """The point at t = 0 of a straight road."""
        return self.pts[0] - self.start * self.direction


@dataclass
class Building:
    parts: list                 # [(centre, half_length, half_width, angle)]
    height: float               # metres
    roof: str                   # "flat" | "gable" | "hip"
    colour: np.ndarray
    material: int               # 0 plain, 1 tiles, 2 metal seams
    units: list = field(default_factory=list)    # rooftop boxes (c, hl, hw, ang, h_m, colour)
    panels: list = field(default_factory=list)   # solar arrays (c, hl, hw, ang)
    exists: tuple | None = None                  # ("new"|"gone", k) by year index
    absent_fill: int = -1                        # ground class where absent (-1: unchanged)
    repaint: tuple | None = None                 # (k, colour) from year index k on

    def present(self, k: int) -> bool:
        if self.exists is None:
            return True
        kind, cut = self.exists
        return k >= cut if kind == "new" else k < cut

    def polys(self, grow: float = 0.0) -> list:
        return [rect(c, hl + grow, hw + grow, a) for c, hl, hw, a in self.parts]


class CarSlot(NamedTuple):
    centre: np.ndarray
    angle: float
    colour: np.ndarray | None   # a car parked there every year, or None: some years, any car
    lot: int


# Marks in the static texture, drawn once the ground map is known (surface.py).
class PitchStripes(NamedTuple):
    poly: np.ndarray
    angle: float
    period: float
    amplitude: float


class WaterDepth(NamedTuple):
    poly: np.ndarray


class OilStain(NamedTuple):
    centre: np.ndarray
    angle: float


class NetShadow(NamedTuple):
    centre: np.ndarray
    half_length: float
    angle: float


@dataclass
class Site:
    size: int                    # the square world's side, px
    angle: float                 # the campus grid's orientation, radians
    n_years: int
    rng: np.random.Generator     # every placement draw, in placement order
    colours: dict
    occupied: OccupancyGrid
    paint_white: np.ndarray      # (size, size) uint8 coverage of white markings
    paint_yellow: np.ndarray
    ground_layers: list = field(default_factory=list)  # (z, draw(ground_map)), drawn by z
    patterns: list = field(default_factory=list)       # PitchStripes, WaterDepth, OilStain, ...
    roads: list = field(default_factory=list)
    buildings: list = field(default_factory=list)
    plazas: list = field(default_factory=list)         # paved surrounds, one poly list each
    footpaths: list = field(default_factory=list)      # (polyline, width px)
    car_slots: list = field(default_factory=list)
    lanes: list = field(default_factory=list)          # (road polyline, offset px) of moving cars
    trees: list = field(default_factory=list)          # [x, y, r_px, height_m, kind, density]
    hedges: list = field(default_factory=list)         # polylines

    @property
    def side_m(self) -> float:
        return self.size * METRES_PER_PX

    @property
    def area_m2(self) -> float:
        return self.size * self.size * METRES_PER_PX * METRES_PER_PX

    @property
    def centre(self) -> np.ndarray:
        return np.array([self.size / 2.0, self.size / 2.0])

    def grid_axes(self) -> tuple[np.ndarray, np.ndarray]:
        return unit_vectors(self.angle)

    def straight_roads(self) -> list:
        return [r for r in self.roads if r.direction is not None]

    def add_ground(self, z: float, draw: Callable[[np.ndarray], None]) -> None:
        self.ground_layers.append((z, draw))

    def add_tree(self, at, radius: float, height_m: float, kind: int) -> None:
        self.trees.append([at[0], at[1], radius, height_m, kind, 1.0])


def new_site(seed: int, size: int, n_years: int) -> Site:
    rng = seeded_rng(seed, STREAM_LAYOUT)
    angle = float(rng.uniform(-0.4, 0.4))
    colours = _draw_colours(rng)
    return Site(size=size, angle=angle, n_years=n_years, rng=rng, colours=colours,
                occupied=OccupancyGrid(size), paint_white=np.zeros((size, size), np.uint8),
                paint_yellow=np.zeros((size, size), np.uint8))


def _draw_colours(rng: np.random.Generator) -> dict:
    """The campus's own materials, the same in every year."""
    colours = {
        "road": lerp([78, 79, 82], [112, 111, 108], rng.uniform()),
        "parking": None,
        "plaza": [[192, 186, 174], [170, 128, 108], [178, 176, 170], [200, 190, 160]][
            int(rng.integers(4))],
        "path": lerp([168, 164, 156], [190, 180, 160], rng.uniform()),
        "track": [[168, 72, 58], [150, 62, 55], [70, 105, 150]][int(rng.choice(3, p=[.6, .3, .1]))],
        "court": [[60, 105, 150], [70, 125, 92], [150, 80, 62], [60, 120, 80]][
            int(rng.integers(4))],
        "court_edge": [[70, 125, 92], [150, 80, 62], [90, 140, 100]][int(rng.integers(3))],
        "turf": bool(rng.random() < 0.5),
        "water": lerp([38, 62, 70], [52, 76, 60], rng.uniform()),
        "yellow_centre": bool(rng.random() < 0.5),
    }
    colours["parking"] = np.asarray(colours["road"]) * rng.uniform(1.0, 1.12)
    return colours
