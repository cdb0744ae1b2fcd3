"""Units, ground classes, colour tables and the seeded generators every part of the world shares."""
from __future__ import annotations

import numpy as np

METRES_PER_PX = 0.13  # ground resolution of the orthophotos

# ground classes of the class map
(LAWN, MEADOW, DIRT, ROAD, PARKING, PATH, PLAZA, CURB, WATER, BANK, TRACK, PITCH, COURT,
 COURT_EDGE) = range(14)
N_GROUND_CLASSES = 14
# tree kinds (0 in a canopy map: no tree)
EVERGREEN, DECIDUOUS, SHRUB = 1, 2, 3

# Independent generator streams of one seed, by the tag after the seed: the layout, its noise
# fields and its tree canopy, then per imagery year its look and its rendering (cars, grain).
STREAM_LAYOUT, STREAM_NOISE, STREAM_CANOPY, STREAM_SEASONS, STREAM_LOOK, STREAM_RENDER = range(1, 7)

CAR_COLOURS = np.array([[225, 225, 222], [235, 233, 228], [30, 31, 34], [45, 46, 50],
                        [150, 152, 155], [175, 177, 180], [105, 107, 112], [40, 60, 120],
                        [150, 30, 30], [120, 115, 105], [50, 80, 60], [200, 180, 60]], np.float32)
CAR_COLOUR_WEIGHTS = np.array([12, 10, 12, 8, 14, 12, 10, 6, 6, 4, 3, 3], np.float64)
CAR_COLOUR_WEIGHTS /= CAR_COLOUR_WEIGHTS.sum()

FLAT_ROOFS = np.array([[150, 150, 147], [178, 176, 170], [112, 112, 114], [205, 205, 200],
                       [82, 82, 86], [160, 150, 132], [138, 142, 146], [188, 180, 165]],
                      np.float32)
PITCHED_ROOFS = np.array([[150, 78, 62], [128, 88, 70], [84, 86, 92], [92, 106, 122],
                          [72, 100, 86], [140, 60, 52], [110, 110, 112], [165, 105, 80]],
                         np.float32)


def px(metres: float) -> float:
    """Metres on the ground -> orthophoto pixels."""
    return metres / METRES_PER_PX


def seeded_rng(seed: int, *tags: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) % (1 << 64), *[int(t) % (1 << 32) for t in tags]])


def random_car_colour(rng: np.random.Generator) -> np.ndarray:
    return CAR_COLOURS[rng.choice(len(CAR_COLOURS), p=CAR_COLOUR_WEIGHTS)]
