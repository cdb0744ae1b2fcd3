"""Rays cast over a height field: what a camera sees of a world that is not flat (issue 20).

One method serves both cameras. For each output pixel its ray meets the ground plane at ``g``
(x, y in world pixels) and, ``t`` metres above the ground, passes over ``g + w * t``: ``w`` is
the same for every pixel of a satellite (a parallel view, ``w`` = the horizontal shift per metre
of height towards the satellite) and ``(c - g) / A`` for a pinhole camera at ``c``, ``A``
metres up. The pixel sees the first surface its ray meets coming down from the sky: the
highest ``t`` with ``height(g + w t) >= t``. Heights are walked downwards in steps of ``step_m``
(each step one ``cv2.remap`` of the height field, so the cost is steps x output pixels, with no
Python loop over pixels); the hit is then refined by bisection to a hundredth of a step.

Where the ray meets the top of what stands there (a roof, a crown, the ground), the pixel shows
the orthophoto at the hit point; where it meets the side of it (one pixel further on the ray's
way down the surface stands higher than the ray by more than the tolerance), it shows a wall:
the caller colours walls (facades). This is written by hand because no library we use casts rays over a raster
(OpenCV remaps, scikit-image warps: neither has occlusion)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Hits:
    x: np.ndarray       # (H, W) float32 world px of the point each pixel sees
    y: np.ndarray
    z: np.ndarray       # metres above the ground of that point
    wall: np.ndarray    # (H, W) bool: the point is on a vertical side, not a top


def _sample(field: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``field`` at pixel-centre coordinates (x, y); 0 outside."""
    return cv2.remap(field, (x - 0.5).astype(np.float32), (y - 0.5).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def cast(heights: np.ndarray, gx: np.ndarray, gy: np.ndarray, wx, wy, step_m: float = 0.25,
         wall_tolerance_m: float = 0.3) -> Hits:
    """The point each ray sees (module docstring). ``heights``: (N, N) float32 metres;
    ``gx, gy``: (H, W) ground points of the rays, world px (pixel centres at .5); ``wx, wy``:
    the rays' horizontal px per metre of height, scalars or (H, W)."""
    heights = np.ascontiguousarray(heights, np.float32)
    gx, gy = np.asarray(gx, np.float64), np.asarray(gy, np.float64)
    wx, wy = np.broadcast_to(wx, gx.shape), np.broadcast_to(wy, gx.shape)
    top = float(heights.max())
    n = int(np.ceil(top / step_m)) + 1 if top > 0 else 1
    found = np.zeros(gx.shape, bool)
    hit_t = np.zeros(gx.shape, np.float64)
    # from the top down: the first level at which the ray is at or below the surface
    for k in range(n - 1, -1, -1):
        t = k * step_m
        under = ~found & (_sample(heights, gx + wx * t, gy + wy * t) >= t)
        hit_t[under] = t
        found |= under
    # refine between the hit level and the one above it (where the ray was still above)
    lo, hi = hit_t.copy(), np.where(found, hit_t + step_m, 0.0)
    for _ in range(7):  # step / 128
        mid = (lo + hi) / 2
        below = _sample(heights, gx + wx * mid, gy + wy * mid) >= mid
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    t = np.where(found, lo, 0.0)
    x, y = gx + wx * t, gy + wy * t
    # a wall: one pixel further on the ray's way down (along -w), the surface stands well above
    # the ray; on a top it is about the ray's height (a roof's slope is 0.08 m a pixel)
    norm = np.hypot(wx, wy)
    ux, uy = np.divide(wx, norm, out=np.zeros_like(gx), where=norm > 0), \
        np.divide(wy, norm, out=np.zeros_like(gx), where=norm > 0)
    beyond = _sample(heights, x - ux, y - uy)
    wall = (norm > 0) & (t > 0) & (beyond - t > wall_tolerance_m)
    return Hits(x.astype(np.float32), y.astype(np.float32), t.astype(np.float32), wall)


def sample_points(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``image`` bilinearly at K scattered pixel-centre points (1-D ``x``, ``y``): (K, ...) .
    cv2.remap takes maps under 32767 on a side, so the points go in rows of 4096."""
    k = len(x)
    rows = -(-k // 4096) or 1
    pad = rows * 4096 - k
    mx = np.pad(np.asarray(x, np.float32) - 0.5, (0, pad)).reshape(rows, 4096)
    my = np.pad(np.asarray(y, np.float32) - 0.5, (0, pad)).reshape(rows, 4096)
    out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out.reshape(rows * 4096, *image.shape[2:])[:k]


def look_up(image: np.ndarray, hits: Hits) -> np.ndarray:
    """The image (the orthophoto, drawn at ground positions) at the points the rays see."""
    return cv2.remap(image, hits.x - 0.5, hits.y - 0.5, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
