"""Tree crowns as sparse per-pixel arrays: a dome per crown, its slope for the shading, a soft
edge, each pixel's tree kind and tone."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .common import SHRUB, STREAM_CANOPY, px, seeded_rng
from .raster import disc, noise


@dataclass
class Canopy:
    pixels: np.ndarray     # flat indices of the pixels a crown covers at least a little
    slope_x: np.ndarray    # height field gradients there
    slope_y: np.ndarray
    alpha: np.ndarray      # coverage, 0..1
    kind: np.ndarray       # EVERGREEN, DECIDUOUS or SHRUB
    tone: np.ndarray       # per-tree brightness, 20..235
    texture: np.ndarray    # leaf clumps


@dataclass
class _CrownMaps:
    kind: np.ndarray      # the tallest crown's kind at each pixel (0: none)
    tone: np.ndarray
    radius4: np.ndarray   # its radius, its centre's x and y, times 4
    x4: np.ndarray
    y4: np.ndarray


def draw_canopy(seed: int, trees: np.ndarray, size: int, noise_fine: np.ndarray) -> Canopy:
    rng = seeded_rng(seed, STREAM_CANOPY)
    maps = _crown_maps(rng, trees, size)
    heights, crown_pixels = _dome_heights(maps, size)
    mask = maps.kind > 0
    clumps = noise(rng, size, size, (12, 6, 3), (1.0, 0.9, 0.6)) if mask.any() else None
    if clumps is not None:
        heights.ravel()[crown_pixels] += clumps.ravel()[crown_pixels] * np.float32(px(0.45))
    alpha = cv2.GaussianBlur(mask.view(np.uint8) * np.uint8(255), (0, 0), 0.9)
    pixels = np.flatnonzero(alpha > 5)
    if not len(pixels):
        empty, none = np.zeros(0, np.float32), np.zeros(0, np.uint8)
        return Canopy(pixels, empty, empty, empty, none, none, empty)
    heights = cv2.GaussianBlur(heights, (0, 0), 1.3)     # no cliff at the crown edge
    slope_x = cv2.Sobel(heights, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8.0).ravel()[pixels]
    slope_y = cv2.Sobel(heights, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8.0).ravel()[pixels]
    # kind and tone at the soft rim: the nearest canopy pixel's (dilate)
    inside = mask.ravel()[pixels]
    kind = np.where(inside, maps.kind.ravel()[pixels],
                    cv2.dilate(maps.kind, np.ones((3, 3), np.uint8)).ravel()[pixels])
    tone = np.where(inside, maps.tone.ravel()[pixels],
                    cv2.dilate(maps.tone, np.ones((3, 3), np.uint8)).ravel()[pixels])
    return Canopy(pixels, slope_x, slope_y,
                  alpha.ravel()[pixels].astype(np.float32) * np.float32(1 / 255.0), kind, tone,
                  clumps.ravel()[pixels] * 0.6 + noise_fine.ravel()[pixels] * 0.4)


def _crown_maps(rng, trees: np.ndarray, size: int) -> _CrownMaps:
    """Crown discs drawn lowest first, so that each pixel holds the tallest tree over it."""
    maps = _CrownMaps(np.zeros((size, size), np.uint8), np.zeros((size, size), np.uint8),
                      np.zeros((size, size), np.uint8), np.zeros((size, size), np.int16),
                      np.zeros((size, size), np.int16))
    tones = rng.integers(20, 236, len(trees))
    for i in np.argsort(trees[:, 3], kind="stable"):
        x, y, radius, _height, kind, _density = trees[i]
        centre = (x, y)
        disc(maps.kind, centre, radius, int(kind))
        disc(maps.tone, centre, radius, int(tones[i]))
        disc(maps.radius4, centre, radius, int(round(min(radius * 4, 255))))
        disc(maps.x4, centre, radius, int(round(min(max(x * 4, -32000), 32000))))
        disc(maps.y4, centre, radius, int(round(min(max(y * 4, -32000), 32000))))
    return maps


def _dome_heights(maps: _CrownMaps, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Each canopy pixel belongs to the tallest crown drawn over it: a dome around that centre.
    Returns the height field and the flat indices of the crown pixels."""
    rows, cols = np.nonzero(maps.kind)
    crown_pixels = rows.astype(np.int64) * size + cols
    heights = np.zeros((size, size), np.float32)
    if len(crown_pixels):
        d2 = (cols.astype(np.float32) - maps.x4.ravel()[crown_pixels] * np.float32(0.25)) ** 2 \
            + (rows.astype(np.float32) - maps.y4.ravel()[crown_pixels] * np.float32(0.25)) ** 2
        radius = maps.radius4.ravel()[crown_pixels] * np.float32(0.25)
        kind = maps.kind.ravel()[crown_pixels]
        flatness = np.where(kind == SHRUB, np.float32(0.45), np.float32(0.6))   # paraboloids
        heights.ravel()[crown_pixels] = np.maximum(radius - d2 / np.maximum(radius, 1), 0) \
            * flatness + 0.1 * radius + 0.5
    return heights, crown_pixels
