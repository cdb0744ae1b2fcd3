"""Drawing into arrays with cv2 (sub-pixel polygons, lines, discs) and band-limited noise."""
from __future__ import annotations

import math

import cv2
import numpy as np

SUBPIXEL_BITS = 4  # fractional bits of cv2's drawing coordinates
SUBPIXEL_ONE = 1 << SUBPIXEL_BITS


def subpixel(value: float) -> int:
    """A coordinate or length in cv2's fixed-point drawing units."""
    return int(round(value * SUBPIXEL_ONE))


def _fixed_point(pts) -> np.ndarray:
    return np.round(np.asarray(pts, np.float64).reshape(-1, 2) * SUBPIXEL_ONE).astype(np.int32)


def fill(img, polys, val, aa=False) -> None:
    """Fill the union of the polygons (one call per polygon: cv2 fills a list even-odd)."""
    for p in polys:
        cv2.fillPoly(img, [_fixed_point(p)], val, cv2.LINE_AA if aa else cv2.LINE_8, SUBPIXEL_BITS)


def polyline(img, pts, val, thick, aa=False, closed=False) -> None:
    cv2.polylines(img, [_fixed_point(pts)], closed, val, max(1, int(round(thick))),
                  cv2.LINE_AA if aa else cv2.LINE_8, SUBPIXEL_BITS)


def disc(img, centre, radius, val, aa=False) -> None:
    cx, cy = (subpixel(v) for v in centre)
    cv2.circle(img, (cx, cy), max(1, subpixel(radius)), val, -1,
               cv2.LINE_AA if aa else cv2.LINE_8, SUBPIXEL_BITS)


def fill_add(arr: np.ndarray, poly: np.ndarray, val: float) -> None:
    """arr += val inside poly (anti-aliased, drawn locally and clipped to arr)."""
    rows, cols = arr.shape
    x0, y0 = np.floor(poly.min(0)).astype(int)
    x1, y1 = np.ceil(poly.max(0)).astype(int) + 1
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, cols), min(y1, rows)
    if cx0 >= cx1 or cy0 >= cy1:
        return
    m = np.zeros((cy1 - cy0, cx1 - cx0), np.uint8)
    fill(m, [poly - (cx0, cy0)], 255, aa=True)
    arr[cy0:cy1, cx0:cx1] += m.astype(np.float32) * np.float32(val / 255.0)


def shadow_hull(poly: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The ground a prism over `poly` shades when its top is cast by `offset`."""
    pts = np.vstack([poly, poly + offset]).astype(np.float32)
    return cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)


def stripes(size: int, angle: float, period: float, phase: float) -> np.ndarray:
    """Soft square-wave stripes clip(3 sin(2 pi u / period + phase)) with u = x cos + y sin,
    as an (size, size) float32 field: a 1-D profile spread by cv2.warpAffine."""
    ca, sa = math.cos(angle), math.sin(angle)
    corners = np.array([0.0, ca * (size - 1), sa * (size - 1), ca * (size - 1) + sa * (size - 1)])
    u0, u1 = corners.min(), corners.max()
    n = int(math.ceil(u1 - u0)) + 3
    u = np.arange(n, dtype=np.float64) + u0
    row = np.clip(3.0 * np.sin(2 * math.pi * u / period + phase), -1, 1).astype(np.float32)[None, :]
    spread = np.float32([[ca, sa, -u0], [0, 0, 0]])
    return cv2.warpAffine(row, spread, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def lookup(table: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """table[classes] as float32 through cv2.LUT (much faster than numpy fancy indexing)."""
    lut = np.zeros(256, np.float32)
    lut[:len(table)] = table
    return cv2.LUT(classes, lut)


def noise(rng: np.random.Generator, h: int, w: int, cells, weights) -> np.ndarray:
    """Band-limited multi-octave noise, about unit standard deviation, float32 (h, w).

    Octaves are summed at the resolution of the finest one and upsampled once (bicubic)."""
    finest = max(1.0, float(min(cells)))
    hs, ws = int(math.ceil(h / finest)) + 1, int(math.ceil(w / finest)) + 1
    small = np.zeros((hs, ws), np.float32)
    for cell, weight in zip(cells, weights):
        k = max(1.0, cell / finest)
        g = rng.standard_normal((int(math.ceil(hs / k)) + 1, int(math.ceil(ws / k)) + 1),
                                dtype=np.float32)
        if k > 1:
            g = cv2.resize(g, (ws, hs), interpolation=cv2.INTER_CUBIC)
        else:
            g = g[:hs, :ws]
        small += g * np.float32(weight / max(float(g[::3, ::3].std()), 1e-6))
    if finest > 1:
        big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    else:
        big = np.ascontiguousarray(small[:h, :w])
    big *= np.float32(1.0 / max(float(big[::7, ::7].std()), 1e-6))
    return big
