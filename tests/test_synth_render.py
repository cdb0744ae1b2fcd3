"""Synthetic campus orthophotos and UAV views (ul14tools.synth): small sizes, a few seconds."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from ul14tools.synth import (METRES_PER_PX, UavShot, WorldSpec, draw_shots, render_uav_view,
                             render_world)
from ul14tools.synth.camera import (CameraEffects, footprint_corners, footprint_side_px,
                                    render_uav_view_with, uav_homography)
from ul14tools.synth.world.common import px
from ul14tools.synth.world.layout import build_layout

YEARS = (2019, 2022)


def _gray(im: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(im, cv2.COLOR_RGB2GRAY).astype(np.float64)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))


def _patch(ortho: np.ndarray, row: float, col: float, side: float, out: int) -> np.ndarray:
    """The axis-aligned square of `side` px centred on (row, col), resized to out x out."""
    scale = out / side
    # output pixel centre (out-1)/2 <- ortho (col, row); same pixel-centre convention as cv2
    M = np.array([[scale, 0, (out - 1) / 2 - scale * col],
                  [0, scale, (out - 1) / 2 - scale * row]], np.float64)
    blurred = cv2.GaussianBlur(ortho, (0, 0), 0.5 * math.sqrt(max(1 / scale ** 2 - 1, 0)) + 1e-3)
    return cv2.warpAffine(blurred, M, (out, out), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT_101)


@pytest.fixture(scope="module")
def small_world():
    return render_world(7, WorldSpec(512, YEARS))


@pytest.fixture(scope="module")
def world768():
    return render_world(3, WorldSpec(768, YEARS))


# ---- the world ------------------------------------------------------------------------------
def test_shapes_dtypes_and_content(small_world):
    assert tuple(small_world) == YEARS
    for im in small_world.values():
        assert im.shape == (512, 512, 3) and im.dtype == np.uint8
        g = _gray(im)
        assert g.std() > 12                           # not a flat image
        # no flat colour anywhere: every 32 px block has texture
        blocks = g.reshape(16, 32, 16, 32).std(axis=(1, 3))
        assert blocks.min() > 1.0
        q = (im // 8).reshape(-1, 3).astype(np.int64)
        assert len(np.unique(q[:, 0] * 1024 + q[:, 1] * 32 + q[:, 2])) > 150   # many colours


def test_other_sizes_and_years():
    w = render_world(1, WorldSpec(300, (2018, 2020, 2023)))
    assert tuple(w) == (2018, 2020, 2023)
    assert all(im.shape == (300, 300, 3) and im.dtype == np.uint8 for im in w.values())
    with pytest.raises(ValueError):
        render_world(1, WorldSpec(10))
    with pytest.raises(ValueError):
        render_world(1, WorldSpec(300, (2019, 2019)))


def test_world_is_deterministic(small_world):
    again = render_world(7, WorldSpec(512, YEARS))
    for y in YEARS:
        assert np.array_equal(again[y], small_world[y])
    other = render_world(8, WorldSpec(512, YEARS))
    for y in YEARS:
        assert np.abs(other[y].astype(int) - small_world[y].astype(int)).mean() > 10


def test_years_differ_but_share_the_layout(small_world):
    a, b = (_gray(small_world[y]) for y in YEARS)
    aligned = _ncc(a, b)
    assert 0.3 < aligned < 0.99
    # the layout is the same: the correlation is lost when the other year is shifted
    shifted = _ncc(a[:, :-64], b[:, 64:])
    assert aligned > shifted + 0.25
    ia, ib = (small_world[y].astype(np.float64) for y in YEARS)
    assert np.abs(ia - ib).mean() > 8
    # global colour balance / brightness differ
    assert np.abs(ia.mean(axis=(0, 1)) - ib.mean(axis=(0, 1))).max() > 2


def test_years_differ_in_season_and_sun():
    w = render_world(11, WorldSpec(1024, YEARS))
    greenness = [float((im[..., 1].astype(int) - im[..., 0]).mean()) for im in w.values()]
    assert abs(greenness[0] - greenness[1]) > 4
    # different shadows: the dark areas move between the years
    dark = [(_gray(im) < np.percentile(_gray(im), 12)) for im in w.values()]
    inter = (dark[0] & dark[1]).sum() / dark[0].sum()
    assert inter < 0.8


def test_some_buildings_are_built_or_demolished_between_years():
    size = 1200
    layout = build_layout(2, size, len(YEARS))
    changed = [b for b in layout.buildings if b.present(0) != b.present(1)]
    assert 1 <= len(changed) < len(layout.buildings) / 2
    ims = render_world(2, WorldSpec(size, YEARS))
    diff = np.abs(_gray(ims[YEARS[0]]) - _gray(ims[YEARS[1]]))
    for b in changed:
        mask = np.zeros((size, size), np.uint8)
        for p in b.polys(-px(1.0)):
            cv2.fillPoly(mask, [np.round(p).astype(np.int32)], 1)
        if mask.sum() > 400:        # inside the world
            # a roof in one year, ground in the other: far more change than elsewhere
            assert diff[mask > 0].mean() > np.median(diff) + 10


# ---- the camera ------------------------------------------------------------------------------
def test_footprint_follows_altitude():
    f80, f100 = footprint_side_px(80), footprint_side_px(100)
    assert f100 / f80 == pytest.approx(1.25)
    assert f80 == pytest.approx(2 * 80 * math.tan(math.radians(30)) / METRES_PER_PX)
    for alt, side in ((80, f80), (100, f100)):
        for heading in (0.0, 37.0):
            c = footprint_corners(UavShot(1000, 1200, alt, heading), out_size=512)
            edges = np.hypot(*(np.roll(c, -1, axis=0) - c).T)
            assert edges == pytest.approx([side] * 4, rel=1e-9)
    c0 = footprint_corners(UavShot(1000, 1200, 80, 0), out_size=512)
    # heading 0: image top is north (smaller rows), left is west (smaller columns)
    assert c0[0, 0] < 1000 and c0[0, 1] < 1200 and c0[2, 0] > 1000 and c0[2, 1] > 1200
    c90 = footprint_corners(UavShot(1000, 1200, 80, 90), out_size=512)
    # heading 90: the image top is east, so the top-left corner lies to the north-east
    assert c90[0, 0] < 1000 and c90[0, 1] > 1200


def test_centre_is_the_nadir_even_when_tilted():
    rng = np.random.default_rng(0)
    for _ in range(20):
        shot = UavShot(*rng.uniform(0, 3000, 2), rng.choice([80, 90, 100]), rng.uniform(0, 360))
        tilt = tuple(rng.uniform(-5, 5, 2))
        for n in (128, 512):
            H = uav_homography(shot, n, tilt_deg=tilt)
            p = H @ np.array([(n - 1) / 2, (n - 1) / 2, 1.0])
            err_px = np.hypot(p[0] / p[2] - shot.centre_col, p[1] / p[2] - shot.centre_row)
            assert err_px * METRES_PER_PX < 1e-6
        c = footprint_corners(shot, 512, tilt_deg=tilt)
        edges = np.hypot(*(np.roll(c, -1, axis=0) - c).T)
        assert edges.max() / edges.min() > 1.005          # the tilt is a real perspective
        assert edges.max() / edges.min() < 1.3


def test_view_matches_its_footprint(world768):
    ortho = world768[2019]
    shot = UavShot(384.3, 390.7, 40, 0.0)
    side = footprint_side_px(40)
    view = render_uav_view_with(ortho, shot, CameraEffects(), out_size=128)
    assert view.shape == (128, 128, 3) and view.dtype == np.uint8
    here = _ncc(_gray(view), _gray(_patch(ortho, 384.3, 390.7, side, 128)))
    elsewhere = max(_ncc(_gray(view), _gray(_patch(ortho, 384.3 + dr, 390.7 + dc, side, 128)))
                    for dr, dc in ((150, 0), (0, -150), (-120, 120)))
    assert here > 0.9
    assert here > elsewhere + 0.4
    # with every imperfection (tilt, blur, exposure, noise) it still matches, less well
    noisy = render_uav_view(ortho, shot, np.random.default_rng(5), out_size=128)
    noisy_here = _ncc(_gray(noisy), _gray(_patch(ortho, 384.3, 390.7, side, 128)))
    assert noisy_here > 0.6 and noisy_here > elsewhere + 0.3
    assert noisy_here < here


def test_heading_rotates_the_view(world768):
    ortho = world768[2022]
    views = {h: render_uav_view_with(ortho, UavShot(380, 400, 40, h), CameraEffects(),
                                     out_size=128) for h in (0, 90, 180)}
    # heading 90: what was on the right (east) is now at the top
    assert _ncc(_gray(views[90]), _gray(np.rot90(views[0], 1))) > 0.95
    assert _ncc(_gray(views[180]), _gray(np.rot90(views[0], 2))) > 0.95
    assert _ncc(_gray(views[90]), _gray(np.rot90(views[0], -1))) < 0.7


def test_view_scale_follows_altitude(world768):
    ortho = world768[2019]
    low = render_uav_view_with(ortho, UavShot(384, 384, 40, 0), CameraEffects(), out_size=128)
    high = render_uav_view_with(ortho, UavShot(384, 384, 50, 0), CameraEffects(), out_size=256)
    # the 40 m view is the central 80 % of the 50 m one
    k = 256 * 40 / 50
    M = np.array([[128 / k, 0, 63.5 - 127.5 * 128 / k], [0, 128 / k, 63.5 - 127.5 * 128 / k]])
    centre = cv2.warpAffine(high, M, (128, 128), flags=cv2.INTER_AREA)
    whole = cv2.resize(high, (128, 128), interpolation=cv2.INTER_AREA)
    assert _ncc(_gray(low), _gray(centre)) > 0.9
    assert _ncc(_gray(low), _gray(centre)) > _ncc(_gray(low), _gray(whole)) + 0.2


def test_no_black_holes_off_the_edge(world768):
    ortho = world768[2019]
    view = render_uav_view(ortho, UavShot(3.0, 5.0, 40, 30), np.random.default_rng(1),
                           out_size=128)
    assert (view.max(axis=2) < 8).mean() < 0.002
    for q in (view[:64, :64], view[:64, 64:], view[64:, :64], view[64:, 64:]):
        assert q.mean() > 30


def test_downscaling_does_not_alias():
    stripes = np.zeros((1200, 1200, 3), np.uint8)
    stripes[:, ::2] = 255                     # the finest pattern an orthophoto can hold
    alt = 1.75 * 128 * METRES_PER_PX / (2 * math.tan(math.radians(30)))  # 1.75 px per px
    view = render_uav_view_with(stripes, UavShot(600, 600, alt, 0), CameraEffects(),
                                out_size=128)
    assert view.std() < 25                    # a flat grey, not a moire pattern
    assert abs(view.mean() - 127.5) < 10


def test_render_uav_view_is_deterministic_for_its_rng(small_world):
    ortho = small_world[2019]
    shot = UavShot(250.5, 260.2, 30, 123.0)
    a = render_uav_view(ortho, shot, np.random.default_rng(4), out_size=96)
    b = render_uav_view(ortho, shot, np.random.default_rng(4), out_size=96)
    c = render_uav_view(ortho, shot, np.random.default_rng(5), out_size=96)
    assert a.shape == (96, 96, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    full = render_uav_view(ortho, shot, np.random.default_rng(4))
    assert full.shape == (512, 512, 3)


def test_draw_shots():
    shots = draw_shots(np.random.default_rng(3), 3000, margin_px=600)
    assert len(shots) == 9
    assert [s.altitude_m for s in shots] == [80] * 3 + [90] * 3 + [100] * 3
    for s in shots:
        assert 600 <= s.centre_row <= 3000 - 1 - 600
        assert 600 <= s.centre_col <= 3000 - 1 - 600
        assert 0 <= s.heading_deg < 360
    assert shots == draw_shots(np.random.default_rng(3), 3000, margin_px=600)
    assert shots != draw_shots(np.random.default_rng(4), 3000, margin_px=600)
    many = draw_shots(np.random.default_rng(0), 1000, altitudes=(50,), per_altitude=400,
                      margin_px=100)
    rows = np.array([s.centre_row for s in many])
    assert rows.min() >= 100 and rows.max() <= 899
    assert rows.min() < 150 and rows.max() > 850              # the whole allowed range is used
    assert len({s.heading_deg for s in many}) == 400
    with pytest.raises(ValueError):
        draw_shots(np.random.default_rng(0), 1000, margin_px=500)
