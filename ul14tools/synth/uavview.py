"""UAV photos through a pinhole camera over the world's height field (issue 20).

camera.py warps the flat orthophoto plane to plane; here every output pixel casts its own ray
instead: from the camera (at the shot's altitude, heading and tilt, straight above the shot's
point: see below) through the pixel, down to the first surface of the height field it meets
(raycast.py). Roofs and crowns then lean away from the camera's nadir by ``d = r * h / (H - h)`` (relief
displacement), the walls that face the camera show (as facades, facades.py, when asked), and the
ground behind what stands up is hidden. Tops take their colour from the orthophoto, prefiltered
against aliasing the way camera.py does it.

The label is the UAV's nadir: the camera stands at the shot's altitude straight above the shot's
(centre_row, centre_col), which is where the EXIF GPS, the flight log and the label put the UAV.
With a tilt the optical axis then meets the ground ``h * tan(tilt)`` from the label (camera.py's
flat warp instead moves the camera so that the axis meets the label); the camera's nadir shows
at :func:`nadir_pixel`, and whatever stands exactly at the label shows its top and its foot at
that one pixel.

Lens distortion (Brown-Conrady, radial k1, k2) in OpenCV's normalised coordinates (x/z, y/z, in
units of the focal length): an ideal ray at radius r shows at radius r (1 + k1 r^2 + k2 r^4).
The photo is built backwards, so for each output (distorted) pixel the ideal ray is found by
inverting that polynomial numerically (Newton, per pixel) and then cast: no second resampling of
the image."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .camera import CameraEffects, UavShot, camera_rotation, photometric, prefiltered_crop, uav_homography
from .facades import shade_walls
from .raycast import cast
from .world import METRES_PER_PX


#: the most the optical axis may lean off the vertical: a UAV's gimbal holds a few degrees
MAX_TILT_DEG = 30.0


@dataclass(frozen=True)
class Lens:
    """Radial Brown-Conrady distortion; ``Lens()`` is an ideal pinhole."""
    k1: float = 0.0
    k2: float = 0.0

    @property
    def ideal(self) -> bool:
        return self.k1 == 0.0 and self.k2 == 0.0


def focal_px(out_size: int, fov_deg: float) -> float:
    """Focal length in output pixels of a square photo with horizontal field of view fov_deg."""
    return (out_size / 2.0) / math.tan(math.radians(fov_deg) / 2.0)


def distort(xn: np.ndarray, yn: np.ndarray, lens: Lens):
    """Ideal normalised coordinates -> where the lens shows them (normalised)."""
    r2 = xn * xn + yn * yn
    s = 1.0 + lens.k1 * r2 + lens.k2 * r2 * r2
    return xn * s, yn * s


def undistort(xd: np.ndarray, yd: np.ndarray, lens: Lens, iterations: int = 8):
    """The inverse of :func:`distort`: radial only, so one 1-D Newton solve per point for r in
    r (1 + k1 r^2 + k2 r^4) = r_d (cv2.undistortPoints iterates a fixed few times with no
    tolerance, not enough for a test to 1e-9)."""
    xd, yd = np.asarray(xd, np.float64), np.asarray(yd, np.float64)
    if lens.ideal:
        return xd, yd
    rd = np.hypot(xd, yd)
    r = rd.copy()
    for _ in range(iterations):
        r2 = r * r
        slope = 1.0 + 3.0 * lens.k1 * r2 + 5.0 * lens.k2 * r2 * r2
        if (slope <= 0).any():
            raise ValueError(f"lens k1={lens.k1:g}, k2={lens.k2:g} folds the image over itself "
                             f"within r={float(rd.max()):.3f}; give a milder distortion")
        r = r - (r * (1.0 + lens.k1 * r2 + lens.k2 * r2 * r2) - rd) / slope
    scale = np.divide(r, rd, out=np.ones_like(rd), where=rd > 0)
    return xd * scale, yd * scale


@functools.lru_cache(maxsize=4)
def _ideal_grid(N: int, fov_deg: float, lens: Lens):
    """Each output pixel's ideal normalised coordinates: the same for every photo of a camera,
    so solved once (read-only arrays)."""
    t = (np.arange(N, dtype=np.float64) - (N - 1) / 2.0) / focal_px(N, fov_deg)
    xn, yn = undistort(*np.meshgrid(t, t), lens)
    xn.flags.writeable = yn.flags.writeable = False
    return xn, yn


def nadir_pixel(heading_deg: float, out_size: int = 512, fov_deg: float = 60.0,
                tilt_deg: tuple[float, float] = (0.0, 0.0), lens: Lens = Lens()) -> tuple[float, float]:
    """The output pixel (x, y; cv2 convention) that shows the point straight below the camera:
    the label's pixel. The image centre without tilt."""
    R = camera_rotation(heading_deg, tilt_deg)
    xn, yn = distort(np.float64(R[2, 0] / R[2, 2]), np.float64(R[2, 1] / R[2, 2]), lens)
    f, c = focal_px(out_size, fov_deg), (int(out_size) - 1) / 2.0
    return float(c + f * xn), float(c + f * yn)


def nadir_homography(shot: UavShot, out_size: int = 512, metres_per_px: float = METRES_PER_PX,
                     fov_deg: float = 60.0, tilt_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """camera.uav_homography for a camera straight above the shot's point (this module's camera):
    that homography moved by the axis's offset from the nadir, ``h * R[:2, 2] / R[2, 2]``."""
    R = camera_rotation(shot.heading_deg, tilt_deg)
    h = float(shot.altitude_m)
    shift = np.array([[1.0, 0.0, h * R[0, 2] / R[2, 2] / metres_per_px],
                      [0.0, 1.0, h * R[1, 2] / R[2, 2] / metres_per_px], [0.0, 0.0, 1.0]])
    H = shift @ uav_homography(shot, out_size, metres_per_px, fov_deg, tilt_deg)
    return H / H[2, 2]


def ray_grid(shot: UavShot, out_size: int = 512, metres_per_px: float = METRES_PER_PX,
             fov_deg: float = 60.0, tilt_deg: tuple[float, float] = (0.0, 0.0), lens: Lens = Lens()):
    """Where each output pixel's ray meets the ground plane, and the camera's nadir, in
    orthophoto pixels (cv2 convention, pixel i centred on i): (gx, gy, cam_x, cam_y), gx and gy
    (N, N). The camera stands straight above the shot's point (the label); the same geometry as
    :func:`nadir_homography` (which it equals for an ideal lens), pixel by pixel."""
    N = int(out_size)
    R = camera_rotation(shot.heading_deg, tilt_deg)
    if (lean := math.degrees(math.acos(min(1.0, float(R[2, 2]))))) > MAX_TILT_DEG:
        raise ValueError(f"tilt {tilt_deg} leans the camera {lean:.1f} degrees off the vertical: give at most {MAX_TILT_DEG:g}")
    xn, yn = _ideal_grid(N, float(fov_deg), lens)
    h = float(shot.altitude_m)
    dx = R[0, 0] * xn + R[0, 1] * yn + R[0, 2]
    dy = R[1, 0] * xn + R[1, 1] * yn + R[1, 2]
    dz = R[2, 0] * xn + R[2, 1] * yn + R[2, 2]
    if (dz <= 0).any():
        raise ValueError(f"tilt {tilt_deg} with fov {fov_deg} degrees sees above the horizon")
    # the camera stands straight above the shot's point: the label is its nadir
    cam_x, cam_y = float(shot.centre_col), float(shot.centre_row)
    gx = cam_x + h * dx / dz / metres_per_px
    gy = cam_y + h * dy / dz / metres_per_px
    return gx, gy, cam_x, cam_y


def render_uav_photo(ortho: np.ndarray, shot: UavShot, effects: CameraEffects,
                     rng: np.random.Generator | None = None, out_size: int = 512,
                     metres_per_px: float = METRES_PER_PX, fov_deg: float = 60.0,
                     heights: np.ndarray | None = None, kind: np.ndarray | None = None,
                     lens: Lens = Lens(), facades: bool = True, step_m: float = 0.25) -> np.ndarray:
    """The photo of ``ortho`` (the world drawn top-down, roofs on their footprints) for given
    effects, through ``lens``; with ``heights`` (metres, ortho's grid) over the relief, walls
    drawn as facades when ``facades`` (else in the orthophoto's colour where the ray meets them).
    ``kind`` (heights.py): tree sides as foliage. Without heights and with an ideal lens this is
    camera.render_uav_view_with up to interpolation (remap instead of warpPerspective) of the
    shot whose optical axis meets the ground where this camera's does (the same shot without
    tilt: the label at the image centre, :func:`nadir_pixel`)."""
    if ortho.ndim != 3 or ortho.shape[2] != 3 or ortho.dtype != np.uint8:
        raise ValueError(f"ortho must be HxWx3 uint8, got {ortho.shape} {ortho.dtype}")
    if heights is not None and heights.shape != ortho.shape[:2]:
        raise ValueError(f"heights {heights.shape} must match the orthophoto {ortho.shape[:2]}")
    N = int(out_size)
    gx, gy, cam_x, cam_y = ray_grid(shot, N, metres_per_px, fov_deg, effects.tilt_deg, lens)
    H = nadir_homography(shot, N, metres_per_px, fov_deg, effects.tilt_deg)
    e = N - 0.5
    corners = H @ np.array([[-0.5, -0.5, 1], [e, -0.5, 1], [e, e, 1], [-0.5, e, 1]], float).T
    corners = (corners[:2] / corners[2]).T
    # the crop holds every ray's ground point and the camera's nadir: a ray meets what stands up
    # between the two (over a tall building near the nadir, outside the footprint under tilt)
    extent = np.vstack([corners, [[gx.min(), gy.min()], [gx.max(), gy.max()], [cam_x, cam_y]]])
    crop, to_crop = prefiltered_crop(ortho, corners, extent, N, effects.blur_px)
    sx, sy, hits, box = gx, gy, None, None
    if heights is not None:
        # the rays run between their ground points and the camera's nadir: cast over that box
        size_y, size_x = heights.shape
        x0 = max(int(math.floor(min(gx.min(), cam_x))) - 2, 0)
        y0 = max(int(math.floor(min(gy.min(), cam_y))) - 2, 0)
        x1 = min(int(math.ceil(max(gx.max(), cam_x))) + 3, size_x)
        y1 = min(int(math.ceil(max(gy.max(), cam_y))) + 3, size_y)
        if x0 < x1 and y0 < y1:
            box = (slice(y0, y1), slice(x0, x1))
            h = float(shot.altitude_m)
            # raycast.py centres pixel i on i + 0.5; w: px towards the camera per metre up
            hits = cast(heights[box], gx + 0.5 - x0, gy + 0.5 - y0, (cam_x - gx) / h,
                        (cam_y - gy) / h, step_m=step_m)
            sx, sy = hits.x.astype(np.float64) - 0.5 + x0, hits.y.astype(np.float64) - 0.5 + y0
    mx = (to_crop[0, 0] * sx + to_crop[0, 2]).astype(np.float32)
    my = (to_crop[1, 1] * sy + to_crop[1, 2]).astype(np.float32)
    img = cv2.remap(crop, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    if facades and hits is not None and hits.wall.any():
        sub = [np.ascontiguousarray(a[box]) if a is not None else None for a in (ortho, heights, kind)]
        img = shade_walls(img, sub[0], sub[1].astype(np.float32), hits, sub[2], origin=(x0, y0))
        if effects.blur_px > 0.15:
            # facades are drawn per output pixel, after the crop's blur: the lens's blur on them
            # and their edges too, so that they are not the only sharp thing in the photo
            near = cv2.dilate(hits.wall.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            img[near] = cv2.GaussianBlur(img, (0, 0), effects.blur_px)[near]
    return photometric(img, effects, rng)
