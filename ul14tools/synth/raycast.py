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
         wall_tolerance_m: float = 0.3, skip: bool = True) -> Hits:
    """The point each ray sees (module docstring). ``heights``: (N, N) float32 metres;
    ``gx, gy``: (H, W) ground points of the rays, world px (pixel centres at .5); ``wx, wy``:
    the rays' horizontal px per metre of height, scalars or (H, W).

    Float32 throughout, in place (the maps are float32 for cv2.remap anyway); for a parallel
    view over the height field's own pixel grid each level is one translation (cv2.warpAffine)
    instead of a remap, which reads no maps. Other rays (a pinhole camera's) skip empty space
    (``skip``, :func:`_march`): the same hits, found sooner."""
    heights = np.ascontiguousarray(heights, np.float32)
    gx, gy = np.asarray(gx, np.float64), np.asarray(gy, np.float64)
    parallel = np.ndim(wx) == 0 and np.ndim(wy) == 0
    own_grid = parallel and gx.shape == heights.shape and _is_pixel_grid(gx, gy)
    # cv2 maps centre pixel i on i: the rays' ground points as a map base
    bx, by = (gx - 0.5).astype(np.float32), (gy - 0.5).astype(np.float32)
    wx32 = np.float32(wx) if parallel else np.ascontiguousarray(np.broadcast_to(wx, gx.shape), np.float32)
    wy32 = np.float32(wy) if parallel else np.ascontiguousarray(np.broadcast_to(wy, gx.shape), np.float32)
    mx, my = np.empty_like(bx), np.empty_like(by)

    def sample_at(t) -> np.ndarray:
        """The height field under each ray at its height t (a scalar or per ray)."""
        np.multiply(wx32, t, out=mx)
        np.add(mx, bx, out=mx)
        np.multiply(wy32, t, out=my)
        np.add(my, by, out=my)
        return cv2.remap(heights, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)

    def level(t: np.float32) -> np.ndarray:
        if own_grid:
            shift = np.array([[1.0, 0.0, float(wx32 * t)], [0.0, 1.0, float(wy32 * t)]])
            return cv2.warpAffine(heights, shift, heights.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return sample_at(t)

    top = float(heights.max())
    n = int(np.ceil(top / step_m)) + 1 if top > 0 else 1
    if skip and not own_grid:
        t = _march(heights, bx.ravel(), by.ravel(), wx32.ravel(), wy32.ravel(), n, step_m).reshape(gx.shape)
    else:
        # from the top down: the first level at which the ray is at or below the surface
        hit_t = np.full(gx.shape, -1.0, np.float32)
        for k in range(n - 1, -1, -1):
            t = np.float32(k * step_m)
            under = level(t) >= t
            under &= hit_t < 0
            np.copyto(hit_t, t, where=under)
        found = hit_t >= 0
        # refine between the hit level and the one above it (where the ray was still above)
        lo = np.where(found, hit_t, np.float32(0))
        hi = np.where(found, hit_t + np.float32(step_m), np.float32(0))
        mid = np.empty_like(lo)
        for _ in range(BISECTIONS):
            np.add(lo, hi, out=mid)
            mid *= np.float32(0.5)
            below = sample_at(mid) >= mid
            np.copyto(lo, mid, where=below)
            np.copyto(hi, mid, where=~below)
        t = lo
    x = (gx + wx32.astype(np.float64) * t).astype(np.float32)
    y = (gy + wy32.astype(np.float64) * t).astype(np.float32)
    # a wall: one pixel further on the ray's way down (along -w), the surface stands well above
    # the ray; on a top it is about the ray's height (a roof's slope is 0.08 m a pixel)
    norm = np.hypot(wx32, wy32)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = np.where(norm > 0, wx32 / norm, np.float32(0))
        uy = np.where(norm > 0, wy32 / norm, np.float32(0))
    beyond = _sample(heights, x - ux, y - uy)
    wall = (norm > 0) & (t > 0) & (beyond - t > wall_tolerance_m)
    return Hits(x, y, t.astype(np.float32), np.asarray(wall))


BISECTIONS = 7  # the hit refined to step / 128
BLOCK = 8       # levels tested at once against the dilated height field (_march)


def _march(heights, bx, by, wx, wy, n: int, step_m: float) -> np.ndarray:
    """The levels loop and the refinement of :func:`cast` for K rays (1-D float32 map bases and
    w), skipping empty space; the same samples at the same points, so the same hits.

    The levels go in blocks of BLOCK: over one block a ray moves along a segment of at most
    ``reach`` px from its middle, so if the height field dilated by ``reach`` + 2 px (a bilinear
    sample reads pixels within 1 px) is below the block's lowest level at the middle, no level
    of the block can be hit and only the remaining rays that could are sampled level by level
    (compacted). A ray whose whole lowest block is over bare ground meets it at 0 exactly and
    needs no refinement."""
    k_rays = bx.size
    hit = np.full(k_rays, -1.0, np.float32)
    reach = float(np.hypot(wx, wy).max()) * step_m * (BLOCK - 1) / 2.0
    r = int(np.ceil(reach + 2.0))
    # dilated on a border of r: rays outside the field but within r of it must see its heights
    padded = cv2.copyMakeBorder(heights, r, r, r, r, cv2.BORDER_CONSTANT, value=0.0)
    hmax = cv2.dilate(padded, np.ones((2 * r + 1, 2 * r + 1), np.uint8), borderType=cv2.BORDER_CONSTANT,
                      borderValue=0.0)

    def at(field, rays, t, shift=0):
        return _points(field, wx[rays] * t + bx[rays] + shift, wy[rays] * t + by[rays] + shift)

    open_ = np.arange(k_rays)
    bare = np.zeros(k_rays, bool)
    for ka in range((n - 1) // BLOCK * BLOCK, -1, -BLOCK):
        kb = min(ka + BLOCK - 1, n - 1)
        most = at(hmax, open_, np.float32((ka + kb) / 2.0 * step_m), np.float32(r))
        rays = open_
        if ka == 0:
            flat = most <= 0
            hit[open_[flat]] = 0.0
            bare[open_[flat]] = True
            rays, most = open_[~flat], most[~flat]
        rays = rays[most >= np.float32(ka * step_m)]
        for k in range(kb, ka - 1, -1):
            if rays.size == 0:
                break
            t = np.float32(k * step_m)
            under = at(heights, rays, t) >= t
            hit[rays[under]] = t
            rays = rays[~under]
        open_ = open_[hit[open_] < 0]
    # refine between the hit level and the one above it (where the ray was still above)
    rays = np.flatnonzero(~bare)
    lo = hit[rays]
    hi = lo + np.float32(step_m)
    for _ in range(BISECTIONS):
        mid = lo + hi
        mid *= np.float32(0.5)
        below = _points(heights, wx[rays] * mid + bx[rays], wy[rays] * mid + by[rays]) >= mid
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    hit[rays] = lo
    return hit


def _points(field: np.ndarray, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
    """``field`` at K points (1-D float32 cv2 maps), 0 outside; in rows of 4096 (cv2.remap takes
    maps under 32767 on a side)."""
    k = mx.size
    if k == 0:
        return np.zeros(0, np.float32)
    rows = -(-k // 4096)
    pad = rows * 4096 - k
    out = cv2.remap(field, np.pad(mx, (0, pad)).reshape(rows, 4096), np.pad(my, (0, pad)).reshape(rows, 4096),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return out.reshape(-1)[:k]


def _is_pixel_grid(gx: np.ndarray, gy: np.ndarray) -> bool:
    """Whether (gx, gy) are the pixel centres (i + 0.5) of their own shape."""
    h, w = gx.shape
    return (np.array_equal(gx, np.broadcast_to(np.arange(w) + 0.5, (h, w)))
            and np.array_equal(gy, np.broadcast_to((np.arange(h) + 0.5)[:, None], (h, w))))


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


def nearest_points(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``image`` at K scattered pixel-centre points (1-D ``x``, ``y``), nearest neighbour: the
    value of the pixel each point lies in (pixel i spans [i, i + 1)), the border's beyond it. For
    maps of categories (heights.py's kinds), which a bilinear sample would blend into another
    category (halfway between ground, 0, and tree, 2, reads building, 1)."""
    h, w = image.shape[:2]
    cols = np.clip(np.floor(np.asarray(x, np.float64)).astype(np.int64), 0, w - 1)
    rows = np.clip(np.floor(np.asarray(y, np.float64)).astype(np.int64), 0, h - 1)
    return image[rows, cols]


def look_up(image: np.ndarray, hits: Hits) -> np.ndarray:
    """The image (the orthophoto, drawn at ground positions) at the points the rays see."""
    return cv2.remap(image, hits.x - 0.5, hits.y - 0.5, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
