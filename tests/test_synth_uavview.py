"""UAV photos through a pinhole camera over the height field (ul14tools/synth/uavview.py),
against the geometry: today's warp over a flat world, the relief displacement of a roof, the
radial distortion of a lens, and the label at the camera's nadir."""
from __future__ import annotations

import numpy as np
import pytest

from ul14tools.synth import WorldSpec, render_world
from ul14tools.synth.camera import CameraEffects, UavShot, camera_rotation, render_uav_view_with
from ul14tools.synth.facades import CONCRETE, GLASS
from ul14tools.synth.uavview import (Lens, distort, focal_px, nadir_pixel, ray_grid, render_uav_photo,
                                     undistort)
from ul14tools.synth.world.common import METRES_PER_PX

ROOF, GROUND = (220, 40, 40), (60, 120, 60)


@pytest.fixture(scope="module")
def world():
    return render_world(2, WorldSpec(900, (2019,)))[2019]


@pytest.mark.parametrize("tilt, heading", [((0.0, 0.0), 0.0), ((2.5, -3.0), 37.0), ((-1.0, 4.0), 250.0)])
def test_over_a_flat_world_the_rays_give_today_s_warp(world, tilt, heading):
    """Heights all 0: every ray ends on the ground plane where camera.py's homography puts the
    pixel for the same camera, so the picture is today's warp of that camera, up to remap against
    warpPerspective rounding. camera.py places its camera so that the optical axis meets the
    label; this one stands above the label, so its axis meets the ground h tan(tilt) further:
    today's warp of the shot moved there is the same camera."""
    shot = UavShot(452.3, 431.7, 90.0, heading)
    fx = CameraEffects(tilt_deg=tilt, blur_px=0.6)
    R = camera_rotation(heading, tilt)
    axis = np.array([R[0, 2], R[1, 2]]) / R[2, 2] * shot.altitude_m / METRES_PER_PX   # ortho px
    assert np.hypot(*axis) * METRES_PER_PX == pytest.approx(90.0 * np.sqrt(1 / R[2, 2] ** 2 - 1))
    same = UavShot(shot.centre_row + axis[1], shot.centre_col + axis[0], 90.0, heading)
    today = render_uav_view_with(world, same, fx, None, 192)
    rays = render_uav_photo(world, shot, fx, None, 192, heights=np.zeros(world.shape[:2], np.float32))
    diff = np.abs(today.astype(int) - rays)
    assert diff.mean() < 0.05 and diff.max() <= 2


def _box_world(n, x0, x1, y0, y1, height):
    ortho = np.empty((n, n, 3), np.uint8)
    ortho[:] = GROUND
    ortho[y0:y1, x0:x1] = ROOF
    heights = np.zeros((n, n), np.float32)
    heights[y0:y1, x0:x1] = height
    return ortho, heights


@pytest.mark.parametrize("offset", [(150.0, 0.0), (-120.0, 90.0), (0.0, -170.0)])
def test_a_roof_leans_outwards_by_the_relief_displacement(offset):
    """A 20 m box at ground distance r from the nadir of a camera 100 m up shows its roof at
    r + d, d = r h / (H - h) (11 image px here): the centre of the pixels that show the roof's
    colour says so to half a pixel (whole pixels of a 12 px square)."""
    n, H, h, N = 1000, 100.0, 20.0, 257
    c = (n - 1) / 2.0
    bx, by = c + offset[0], c + offset[1]
    x0, y0 = int(round(bx)) - 20, int(round(by)) - 20
    ortho, heights = _box_world(n, x0, x0 + 40, y0, y0 + 40, h)
    centre = np.array([x0 + 19.5, y0 + 19.5]) - c   # the roof's centre from the nadir, px
    shot = UavShot(c, c, H, 0.0)
    photo = render_uav_photo(ortho, shot, CameraEffects(), None, N, heights=heights)
    roof = (photo == ROOF).all(axis=2)
    assert roof.sum() > 60
    ys, xs = np.nonzero(roof)
    seen = np.array([xs.mean(), ys.mean()]) - (N - 1) / 2.0
    px_per_ground_px = focal_px(N, 60.0) * METRES_PER_PX / H    # image px per ortho px at the ground
    d = centre * h / (H - h)
    assert seen == pytest.approx((centre + d) * px_per_ground_px, abs=0.5)
    flat = render_uav_photo(ortho, shot, CameraEffects(), None, N)   # no relief: no lean
    ys, xs = np.nonzero((flat == ROOF).all(axis=2))
    assert np.array([xs.mean(), ys.mean()]) - (N - 1) / 2.0 == pytest.approx(centre * px_per_ground_px, abs=0.5)


def test_the_wall_that_faces_the_camera_shows_as_a_facade():
    n, N = 1000, 257
    ortho, heights = _box_world(n, 640, 700, 470, 530, 20.0)   # east of the nadir: its west wall shows
    shot = UavShot(499.5, 499.5, 100.0, 0.0)
    photo = render_uav_photo(ortho, shot, CameraEffects(), None, N, heights=heights).astype(float)
    row = photo[(N - 1) // 2]
    colours = row[~((row == ROOF).all(axis=1) | (row == GROUND).all(axis=1))]
    assert len(colours) >= 5                                    # a strip of wall between ground and roof
    window = 0.35 * (0.5 * np.array(ROOF) + 0.5 * CONCRETE) * 0.78 + 0.65 * GLASS
    assert (np.abs(photo - window).sum(axis=2) < 12).sum() > 10   # with windows
    plain = render_uav_photo(ortho, shot, CameraEffects(), None, N, heights=heights, facades=False)
    assert not (np.abs(plain.astype(float) - window).sum(axis=2) < 12).any()
    # the lens's blur reaches the facades too: their windows' edges soften like the rest
    soft = render_uav_photo(ortho, shot, CameraEffects(blur_px=1.0), None, N, heights=heights).astype(float)
    wall = ~((photo == ROOF).all(axis=2) | (photo == GROUND).all(axis=2))
    step = lambda im: np.abs(np.diff(im, axis=0)).sum(axis=2)[wall[1:] & wall[:-1]].max()
    assert step(soft) < 0.7 * step(photo)


def test_undistort_inverts_distort():
    lens = Lens(-0.12, 0.03)
    x, y = np.meshgrid(np.linspace(-0.6, 0.6, 31), np.linspace(-0.6, 0.6, 31))
    xd, yd = distort(x, y, lens)
    assert not np.allclose(xd, x)
    xu, yu = undistort(xd, yd, lens)
    assert np.abs(xu - x).max() < 1e-9 and np.abs(yu - y).max() < 1e-9
    with pytest.raises(ValueError, match="folds the image over"):
        undistort(np.array([1.5]), np.array([0.0]), Lens(-0.4, 0.0))


@pytest.mark.parametrize("xn, yn", [(0.45, 0.3), (-0.3, 0.45)])
def test_the_lens_moves_a_point_by_the_radial_polynomial(xn, yn):
    """A bright dot on the ground where the ideal ray (xn, yn) lands shows at
    c + f (xn, yn) (1 + k1 r^2 + k2 r^4) through the lens, at c + f (xn, yn) without."""
    n, H, N = 1400, 100.0, 257
    c = (n - 1) / 2.0
    ortho = np.zeros((n, n, 3), np.uint8)
    gx, gy = c + H * xn / METRES_PER_PX, c + H * yn / METRES_PER_PX
    ortho[int(round(gy)) - 3:int(round(gy)) + 4, int(round(gx)) - 3:int(round(gx)) + 4] = 255
    dot = np.array([int(round(gx)), int(round(gy))]) - c   # the dot's centre, ortho px
    xn, yn = dot * METRES_PER_PX / H
    f, centre = focal_px(N, 60.0), (N - 1) / 2.0
    lens = Lens(-0.12, 0.03)
    for k, lensed in ((Lens(), (xn, yn)), (lens, distort(xn, yn, lens))):
        photo = render_uav_photo(ortho, UavShot(c, c, H, 0.0), CameraEffects(), None, N, lens=k)
        w = photo[..., 0].astype(float)
        ys, xs = np.mgrid[0:N, 0:N]
        seen = np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()
        assert seen == pytest.approx(centre + f * np.array(lensed), abs=0.15)
    r2 = xn * xn + yn * yn
    assert abs(lens.k1 * r2 + lens.k2 * r2 * r2) * f * np.hypot(xn, yn) > 2  # a real move


@pytest.mark.parametrize("lens", [Lens(), Lens(-0.1, 0.02)])
def test_the_camera_s_nadir_is_the_label(lens):
    """Whatever the heading, tilt and lens, the camera stands straight above the shot's point
    (the label, the EXIF GPS): the ray of nadir_pixel meets the ground there; a dot there shows at
    that pixel with relief on and a building nearby, and not at the image centre under tilt."""
    shot, tilt, N = UavShot(480.25, 515.75, 80.0, 123.0), (3.0, -2.0), 129
    gx, gy, cam_x, cam_y = ray_grid(shot, N, tilt_deg=tilt, lens=lens)
    assert (cam_x, cam_y) == (515.75, 480.25)
    px, py = nadir_pixel(123.0, N, 60.0, tilt, lens)
    assert np.hypot(px - 64, py - 64) > 4                     # h tan(tilt) away from the centre
    # the ground points of the pixels round the nadir pixel, interpolated there: the label
    i, j = int(np.floor(py)), int(np.floor(px))
    a, b = py - i, px - j
    bil = lambda g: ((1 - a) * (1 - b) * g[i, j] + (1 - a) * b * g[i, j + 1] + a * (1 - b) * g[i + 1, j]
                     + a * b * g[i + 1, j + 1])
    assert (bil(gx), bil(gy)) == pytest.approx((515.75, 480.25), abs=0.02)
    assert nadir_pixel(123.0, N, 60.0, (0.0, 0.0), lens) == pytest.approx((64.0, 64.0), abs=1e-12)
    ortho, heights = _box_world(1000, 600, 660, 380, 440, 25.0)
    ortho[ortho[..., 0] != ROOF[0]] = 0
    ortho[..., 2] = 0
    ortho[478:483, 513:519] = 255                  # the dot: the only blue in the world
    photo = render_uav_photo(ortho, UavShot(480.0, 515.5, 80.0, 123.0), CameraEffects(tilt_deg=tilt),
                             None, N, heights=heights, lens=lens, facades=False)
    assert (photo[..., 0] > 150).sum() > 20        # the building is in the picture
    w = photo[..., 2].astype(float)
    ys, xs = np.mgrid[0:N, 0:N]
    px, py = nadir_pixel(123.0, N, 60.0, tilt, lens)
    assert (w * xs).sum() / w.sum() == pytest.approx(px, abs=0.3)
    assert (w * ys).sum() / w.sum() == pytest.approx(py, abs=0.3)


@pytest.mark.parametrize("tilt, heading", [((4.0, -4.0), 0.0), ((-3.0, 2.5), 211.0)])
def test_a_mast_at_the_label_shows_top_and_foot_at_one_pixel(tilt, heading):
    """A tall thin box standing exactly at the label, under tilt: its roof (30 m up) shows where
    its footprint shows without relief, at nadir_pixel, and no wall of it shows: true only when
    the camera is straight above the label (a camera 5.6 m off would see the roof lean 3 m)."""
    n, H, N = 1000, 80.0, 257
    c = (n - 1) / 2.0
    ortho, heights = _box_world(n, 492, 508, 492, 508, 30.0)   # 2 m square, centred on c
    shot = UavShot(c, c, H, heading)
    fx = CameraEffects(tilt_deg=tilt)
    ys, xs = np.mgrid[0:N, 0:N]

    def centroid(photo):
        roof = (photo == ROOF).all(axis=2)
        assert roof.sum() > 10
        return np.array([xs[roof].mean(), ys[roof].mean()])

    relief = render_uav_photo(ortho, shot, fx, None, N, heights=heights)
    foot = render_uav_photo(ortho, shot, fx, None, N)
    top = centroid(relief)
    assert top == pytest.approx(centroid(foot), abs=0.3)
    assert top == pytest.approx(nadir_pixel(heading, N, 60.0, tilt), abs=0.3)
    # no wall shows: the only pixels neither roof nor ground are the roof's edge, as many as the
    # footprint's edge (the roof is nearer, so a little larger)
    mixed = lambda p: int((~((p == ROOF).all(axis=2) | (p == GROUND).all(axis=2))).sum())
    assert mixed(relief) <= 1.7 * mixed(foot)


def _wall_windows(shot, N=385):
    """(y, window) of the pixels that show the west wall (x = 639.5) of a 20 m box east of the
    shot at the height of a window row: where their rays cross the wall's plane (metres along
    the wall = world y), and whether they show a window."""
    ortho, heights = _box_world(1000, 640, 700, 440, 560, 20.0)
    photo = render_uav_photo(ortho, shot, CameraEffects(), None, N, heights=heights).astype(float)
    gx, gy, cx, cy = ray_grid(shot, N)
    wall = ~((photo == ROOF).all(axis=2) | (photo == GROUND).all(axis=2)) & (gx > 639.5)
    z = np.where(wall, shot.altitude_m * (gx - 639.5) / np.where(wall, gx - cx, 1.0), 0.0)
    y = gy + (cy - gy) * z / shot.altitude_m
    window_colour = 0.35 * (0.5 * np.array(ROOF) + 0.5 * CONCRETE) * 0.78 + 0.65 * GLASS
    window = np.abs(photo - window_colour).sum(axis=2) < 12
    keep = wall & (z > 0.5) & (z < 19.5) & (np.mod(z, 3.0) > 1.3) & (np.mod(z, 3.0) < 1.9)
    return y[keep] * METRES_PER_PX, window[keep]


def test_facade_windows_stand_at_the_same_world_positions_in_every_photo():
    """Two photos whose crops start at different points see the same wall: each window bay is
    where the other photo (and the satellite, which works on the whole orthophoto) puts it, in
    world coordinates, not in each photo's own crop's."""
    cells = []
    for shot in (UavShot(499.5, 430.5, 100.0, 0.0), UavShot(511.3, 407.9, 100.0, 0.0)):
        y, window = _wall_windows(shot)
        assert window.sum() > 20 and (~window).sum() > 20
        votes = {}
        for key, w in zip(np.floor(y / 0.1).astype(int), window):
            votes.setdefault(key, []).append(w)
        cells.append({k: np.mean(v) > 0.5 for k, v in votes.items()})
    shared = set(cells[0]) & set(cells[1])
    assert len(shared) > 60
    assert np.mean([cells[0][k] == cells[1][k] for k in shared]) > 0.9


def test_a_tilt_beyond_the_limit_is_refused_in_one_line():
    shot = UavShot(500.0, 500.0, 100.0, 10.0)
    ray_grid(shot, 33, tilt_deg=(20.0, 20.0))                       # 27.9 degrees off the vertical
    for tilt in ((31.0, 0.0), (0.0, -31.0), (22.0, 22.0)):
        with pytest.raises(ValueError, match=r"off the vertical: give at most 30") as refused:
            ray_grid(shot, 33, tilt_deg=tilt)
        assert "\n" not in str(refused.value)
    with pytest.raises(ValueError, match="above the horizon"):
        ray_grid(shot, 33, fov_deg=140.0, tilt_deg=(25.0, 0.0))


def test_a_tower_between_the_nadir_and_a_tilted_footprint_shows_its_roof():
    """Tilted 25 degrees with a 20 degree lens the camera's nadir lies outside what it sees: the
    rays that meet a 60 m tower 15 m from the nadir see its roof there, outside the footprint;
    the photo's crop holds the nadir too, so the roof shows in its own colour."""
    n, H, N = 1000, 100.0, 129
    c = (n - 1) / 2.0
    shot, tilt = UavShot(c, c, H, 0.0), (-25.0, 0.0)
    R = camera_rotation(0.0, tilt)
    axis = np.array([R[0, 2], R[1, 2]]) / np.hypot(R[0, 2], R[1, 2])
    tx, ty = np.round(np.array([c, c]) + axis * 15.0 / METRES_PER_PX).astype(int)
    ortho, heights = _box_world(n, tx - 20, tx + 20, ty - 20, ty + 20, 60.0)
    gx, gy, _, _ = ray_grid(shot, N, fov_deg=20.0, tilt_deg=tilt)
    near = np.hypot(gx - c, gy - c).min() * METRES_PER_PX
    assert near > 25                                                # the nadir is out of the picture
    photo = render_uav_photo(ortho, shot, CameraEffects(tilt_deg=tilt), None, N, fov_deg=20.0,
                             heights=heights, facades=False)
    assert (photo == ROOF).all(axis=2).sum() > 100
