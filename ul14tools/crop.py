"""Crops and their labels: the one definition shared by the builder, the fixtures and training.

A crop box may leave the image; the part outside is filled with the per-channel mean of the part
inside (the grey borders of UL14's test views). Both the builder and the training-time random
crop call :func:`crop_with_mean_padding` and label the UAV with :func:`label_in_box`, and the
builder and the models take the UAV photo's :func:`centre_square`, so they can never drift apart.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Box:
    """A square crop [top, top + size) x [left, left + size) in integer pixels."""

    top: int
    left: int
    size: int

    @property
    def bottom(self) -> int:
        return self.top + self.size

    @property
    def right(self) -> int:
        return self.left + self.size


def box_at_centre(centre_row: float, centre_col: float, size: int) -> Box:
    """The integer box of side ``size`` whose centre (top + size / 2) is nearest the given one."""
    return Box(math.floor(centre_row - size / 2 + 0.5), math.floor(centre_col - size / 2 + 0.5), int(size))


def draw_view_box(rng: np.random.Generator, uav_row: float, uav_col: float, size: int,
                  cover_rate: float) -> Box:
    """A crop whose centre is drawn uniformly within +-cover_rate / 2 * size of the UAV, so that
    the UAV lies in the central ``cover_rate`` share of the crop."""
    half = cover_rate / 2 * size
    d_row, d_col = rng.uniform(-half, half, size=2)
    return box_at_centre(uav_row + d_row, uav_col + d_col, size)


def nearest_label(position: float, size: int) -> int:
    """The integer label of a position given in pixels of an image of side ``size``: rounded
    half to even (Python's ``round``), then kept inside [0, size - 1]."""
    return int(min(max(round(position), 0), size - 1))


def label_in_box(position: float, start: float, box_size: float, out_size: int) -> int:
    """The label, along one axis, of a position inside the crop [start, start + box_size)
    stored at ``out_size`` pixels (all but ``out_size`` in the cropped image's pixels)."""
    return nearest_label((position - start) * (out_size / box_size), out_size)


def centre_square(image: np.ndarray) -> np.ndarray:
    """The largest centred square of an image (a view, not a copy); an odd margin leaves its
    extra pixel at the bottom or right."""
    h, w = image.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    return image[top:top + side, left:left + side]


def crop_with_mean_padding(image: np.ndarray, top: int, left: int, height: int, width: int) -> np.ndarray:
    """``image[top:top + height, left:left + width]``, where pixels outside the image take the
    per-channel mean (rounded) of the pixels inside. Raises ``ValueError`` when nothing is inside.
    """
    h, w = image.shape[:2]
    r0, r1 = max(top, 0), min(top + height, h)
    c0, c1 = max(left, 0), min(left + width, w)
    if r0 >= r1 or c0 >= c1:
        raise ValueError(f"crop [{top}:{top + height}, {left}:{left + width}] lies entirely "
                         f"outside the {h} x {w} image")
    inside = image[r0:r1, c0:c1]
    if r0 == top and c0 == left and r1 == top + height and c1 == left + width:
        return inside.copy()
    if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] <= 4:
        # OpenCV sums uint8 pixels exactly and some 20 x faster than numpy's float64 mean.
        mean = np.array(cv2.mean(np.ascontiguousarray(inside))[:image.shape[2]])
    else:
        mean = inside.reshape(-1, *image.shape[2:]).mean(axis=0, dtype=np.float64)
    fill = np.round(mean).astype(image.dtype) if np.issubdtype(image.dtype, np.integer) \
        else mean.astype(image.dtype)
    out = np.empty((height, width, *image.shape[2:]), dtype=image.dtype)
    out[...] = fill
    out[r0 - top:r1 - top, c0 - left:c1 - left] = inside
    return out
