"""UAV photos of an orthophoto: a nadir camera at a given height and heading, with the small
imperfections of a real flight (tilt, defocus, exposure, white balance, vignetting, noise).

Geometry: a pinhole camera of horizontal and vertical field of view ``fov_deg`` at ``altitude_m``
above the ground point (centre_row, centre_col); the square image covers
``2 * altitude * tan(fov / 2)`` metres on a side, i.e. that divided by ``metres_per_px``
orthophoto pixels. ``heading_deg`` is the camera yaw, clockwise from north: at 0 the top of the
image is north, at 90 it is east. A small tilt turns the square footprint into a slightly
perspective quadrilateral; the homography is re-centred so that the image centre always sees the
nadir point exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..constants import UL14_HEIGHTS
from .world import METRES_PER_PX


@dataclass(frozen=True)
class UavShot:
    centre_row: float   # UAV nadir position in orthophoto pixels (float)
    centre_col: float
    altitude_m: float   # 80, 90 or 100 typically
    heading_deg: float  # camera yaw; 0 = image top is north


@dataclass(frozen=True)
class CameraEffects:
    """The per-photo imperfections; ``CameraEffects()`` is a perfect camera."""
    tilt_deg: tuple[float, float] = (0.0, 0.0)   # rotation about the image x and y axes
    blur_px: float = 0.0                          # optical blur, Gaussian sigma in output pixels
    gain: float = 1.0                             # exposure error relative to auto-exposure
    gamma: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    saturation: float = 1.0
    vignette: float = 0.0                         # relative darkening in the corners
    noise: float = 0.0                            # sensor noise sigma, 0..255 scale


def footprint_side_px(altitude_m: float, metres_per_px: float = METRES_PER_PX,
                      fov_deg: float = 60.0) -> float:
    """Side of the ground square a nadir photo covers, in orthophoto pixels."""
    return 2.0 * altitude_m * math.tan(math.radians(fov_deg) / 2.0) / metres_per_px


def camera_rotation(heading_deg: float, tilt_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """3x3 rotation from camera axes (x right, y down the image, z along the optical axis) to
    world axes (x east, y south, z down); at heading 0 and no tilt the camera axes are the world
    axes."""
    psi = math.radians(heading_deg)
    c, s = math.cos(psi), math.sin(psi)
    r_yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    a, b = (math.radians(t) for t in tilt_deg)
    r_x = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    r_y = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    return r_yaw @ r_x @ r_y


def uav_homography(shot: UavShot, out_size: int = 512, metres_per_px: float = METRES_PER_PX,
                   fov_deg: float = 60.0, tilt_deg: tuple[float, float] = (0.0, 0.0)
                   ) -> np.ndarray:
    """3x3 map from output pixel (x=col, y=row, 1) to orthophoto pixel (col, row, 1).

    Pixel-centre convention of cv2: output pixel (N-1)/2 is the image centre and maps exactly to
    (centre_col, centre_row)."""
    N = int(out_size)
    f = 1.0 / math.tan(math.radians(fov_deg) / 2.0)        # focal length, half-width = 1
    R = camera_rotation(shot.heading_deg, tilt_deg)
    h = float(shot.altitude_m)
    # normalised image coords (xn, yn, 1) -> ground metres (east, south, 1), homogeneous
    ground = np.diag([h, h, 1.0]) @ R @ np.diag([1.0, 1.0, f])
    g0 = ground @ np.array([0.0, 0.0, 1.0])
    g0 = g0[:2] / g0[2]
    to_px = np.array([[1 / metres_per_px, 0, shot.centre_col - g0[0] / metres_per_px],
                      [0, 1 / metres_per_px, shot.centre_row - g0[1] / metres_per_px],
                      [0, 0, 1.0]])
    half = N / 2.0
    from_out = np.array([[1 / half, 0, -(N - 1) / 2.0 / half],
                         [0, 1 / half, -(N - 1) / 2.0 / half],
                         [0, 0, 1.0]])
    H = to_px @ ground @ from_out
    return H / H[2, 2]


def footprint_corners(shot: UavShot, out_size: int = 512, metres_per_px: float = METRES_PER_PX,
                      fov_deg: float = 60.0, tilt_deg: tuple[float, float] = (0.0, 0.0)
                      ) -> np.ndarray:
    """(4, 2) orthophoto (row, col) of the image corners: top-left, top-right, bottom-right,
    bottom-left."""
    H = uav_homography(shot, out_size, metres_per_px, fov_deg, tilt_deg)
    e = out_size - 0.5
    pts = np.array([[-0.5, -0.5, 1], [e, -0.5, 1], [e, e, 1], [-0.5, e, 1]], np.float64).T
    q = H @ pts
    q = (q[:2] / q[2]).T
    return q[:, ::-1].copy()


def draw_shots(rng: np.random.Generator, world_size_px: int, altitudes=UL14_HEIGHTS,
               per_altitude: int = 3, margin_px: int = 0) -> list[UavShot]:
    """Random shots inside the world (centre at least margin_px from the border), deterministic
    for rng. Centres are uniform in [margin, size - 1 - margin] in row and column, headings
    uniform in [0, 360); shots come grouped by altitude, in the order given."""
    lo, hi = float(margin_px), float(world_size_px - 1 - margin_px)
    if margin_px < 0 or hi < lo:
        raise ValueError(f"margin_px={margin_px} leaves no room in a {world_size_px} px world")
    shots = []
    for alt in altitudes:
        for _ in range(int(per_altitude)):
            r, c = rng.uniform(lo, hi, 2)
            shots.append(UavShot(float(r), float(c), float(alt), float(rng.uniform(0.0, 360.0))))
    return shots


def draw_effects(rng: np.random.Generator) -> CameraEffects:
    """Random but mild imperfections of one UAV photo."""
    tilt = tuple(float(t) for t in rng.uniform(-4.0, 4.0, 2))
    wb = rng.uniform(0.93, 1.07, 3)
    wb /= wb.mean()
    return CameraEffects(tilt_deg=tilt, blur_px=float(rng.uniform(0.3, 1.1)),
                         gain=float(rng.uniform(0.8, 1.15)), gamma=float(rng.uniform(0.9, 1.15)),
                         white_balance=tuple(float(x) for x in wb),
                         saturation=float(rng.uniform(0.85, 1.25)),
                         vignette=float(rng.uniform(0.0, 0.25)), noise=float(rng.uniform(1.0, 4.0)))


def _reflect_index(idx: np.ndarray, n: int) -> np.ndarray:
    """Indices reflected into [0, n) the way BORDER_REFLECT_101 does (any distance)."""
    if n == 1:
        return np.zeros_like(idx)
    period = 2 * (n - 1)
    m = np.mod(idx, period)
    return np.where(m < n, m, period - m)


def render_uav_view_with(ortho: np.ndarray, shot: UavShot, effects: CameraEffects,
                         rng: np.random.Generator | None = None, out_size: int = 512,
                         metres_per_px: float = METRES_PER_PX, fov_deg: float = 60.0
                         ) -> np.ndarray:
    """The photo for given effects (rng only draws the sensor noise)."""
    if ortho.ndim != 3 or ortho.shape[2] != 3 or ortho.dtype != np.uint8:
        raise ValueError(f"ortho must be HxWx3 uint8, got {ortho.shape} {ortho.dtype}")
    N = int(out_size)
    H = uav_homography(shot, N, metres_per_px, fov_deg, effects.tilt_deg)
    e = N - 0.5
    corners = H @ np.array([[-0.5, -0.5, 1], [e, -0.5, 1], [e, e, 1], [-0.5, e, 1]], float).T
    corners = (corners[:2] / corners[2]).T                     # (x, y) in the orthophoto
    crop, to_crop = prefiltered_crop(ortho, corners, corners, N, effects.blur_px)
    Hc = to_crop @ H
    img = cv2.warpPerspective(crop, Hc, (N, N), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT_101)
    return photometric(img, effects, rng)


def prefiltered_crop(ortho: np.ndarray, corners: np.ndarray, extent: np.ndarray, N: int,
                     blur_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The part of ``ortho`` a photo of N x N pixels samples, reduced and blurred against
    aliasing, and the 3x3 map from orthophoto (x, y, 1) to that crop. ``corners``: the ideal
    footprint's (4, 2) corners (x, y), which set the scale; ``extent``: (K, 2) points the crop
    must hold (the corners, or every ray's ground point of a distorted lens)."""
    scale = math.sqrt(abs(cv2.contourArea(corners.astype(np.float32)))) / N  # src px per out px
    level = max(0, int(math.floor(math.log2(scale)))) if scale >= 2 else 0
    k = 1 << level
    rest = scale / k
    sigma = math.sqrt(max(0.25 * (rest * rest - 1.0), 0.0) + (blur_px * rest) ** 2)
    margin = int(math.ceil(3 * sigma * k)) + 2 * k + 2
    x0 = int(math.floor(extent[:, 0].min())) - margin
    y0 = int(math.floor(extent[:, 1].min())) - margin
    x1 = int(math.ceil(extent[:, 0].max())) + margin
    y1 = int(math.ceil(extent[:, 1].max())) + margin
    # make the crop a whole number of pyramid cells
    x1 += (-(x1 - x0)) % k
    y1 += (-(y1 - y0)) % k
    rows = _reflect_index(np.arange(y0, y1), ortho.shape[0])
    cols = _reflect_index(np.arange(x0, x1), ortho.shape[1])
    crop = ortho.take(rows, axis=0).take(cols, axis=1)
    if k > 1:
        crop = cv2.resize(crop, ((x1 - x0) // k, (y1 - y0) // k), interpolation=cv2.INTER_AREA)
    if sigma > 0.15:
        crop = cv2.GaussianBlur(crop, (0, 0), sigma)
    # orthophoto pixel -> crop pixel (INTER_AREA cell i covers source k*i .. k*i + k - 1)
    to_crop = np.array([[1.0 / k, 0, -(x0 + (k - 1) / 2.0) / k],
                        [0, 1.0 / k, -(y0 + (k - 1) / 2.0) / k],
                        [0, 0, 1.0]])
    return crop, to_crop


def photometric(img: np.ndarray, fx: CameraEffects, rng: np.random.Generator | None
                ) -> np.ndarray:
    """The shot's exposure, colour, vignetting and sensor noise applied to a sharp photo."""
    neutral = (fx.gain == 1.0 and fx.gamma == 1.0 and fx.white_balance == (1.0, 1.0, 1.0)
               and fx.saturation == 1.0 and fx.vignette == 0.0 and fx.noise == 0.0)
    if neutral:
        return img
    N = img.shape[0]
    x = img.astype(np.float32) * np.float32(1 / 255.0)
    if fx.saturation != 1.0:
        grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
        x = grey[..., None] + np.float32(fx.saturation) * (x - grey[..., None])
    # auto-exposure towards mid-grey (within limits), then the shot's own exposure error
    auto = float(np.clip(0.42 / max(float(x.mean()), 1e-3), 0.6, 1.6))
    x *= (np.asarray(fx.white_balance, np.float32) * np.float32(fx.gain * auto))
    # highlights roll off instead of clipping hard
    knee = np.float32(0.85)
    hi = x > knee
    x[hi] = knee + (1 - knee) * np.tanh((x[hi] - knee) / (1 - knee))
    np.clip(x, 0, 1, out=x)
    if fx.gamma != 1.0:
        x **= np.float32(fx.gamma)
    if fx.vignette > 0:
        t = (np.arange(N, dtype=np.float32) - (N - 1) / 2.0) / (N / 2.0)
        r2 = (t[None, :] ** 2 + t[:, None] ** 2) / 2.0
        x *= (1.0 - np.float32(fx.vignette) * r2)[..., None]
    x *= 255.0
    if fx.noise > 0 and rng is not None:
        # read noise plus a little shot noise that grows with the signal
        sig = np.float32(fx.noise) * (0.6 + 0.4 * np.sqrt(np.clip(x, 0, 255) / 128.0))
        x += rng.standard_normal(x.shape, dtype=np.float32) * sig
    x += 0.5
    np.clip(x, 0, 255, out=x)
    return x.astype(np.uint8)


def render_uav_view(ortho: np.ndarray, shot: UavShot, rng: np.random.Generator,
                    out_size: int = 512, metres_per_px: float = METRES_PER_PX,
                    fov_deg: float = 60.0) -> np.ndarray:
    """out_size x out_size x 3 uint8 RGB photo of the ground around the shot, as a UAV camera
    sees it."""
    fx = draw_effects(rng)
    return render_uav_view_with(ortho, shot, fx, rng, out_size, metres_per_px, fov_deg)
