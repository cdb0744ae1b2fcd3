"""Rays over a height field (ul14tools/synth/raycast.py), against what the geometry of a box
building says a parallel (satellite) and a pinhole (UAV) camera must see."""
from __future__ import annotations

import numpy as np
import pytest

from ul14tools.synth.raycast import cast, look_up

N = 200
LEFT, RIGHT, TOP, BOTTOM = 90, 110, 90, 110   # the box's footprint, px [LEFT, RIGHT)
H = 10.0


def _grid(n=N):
    ys, xs = np.mgrid[0:n, 0:n].astype(np.float64)
    return xs + 0.5, ys + 0.5


def _box_world():
    h = np.zeros((N, N), np.float32)
    h[TOP:BOTTOM, LEFT:RIGHT] = H
    return h


def test_over_a_flat_world_every_ray_sees_its_ground_point():
    gx, gy = _grid()
    hits = cast(np.zeros((N, N), np.float32), gx, gy, 0.3, -0.2)
    assert np.allclose(hits.x, gx) and np.allclose(hits.y, gy) and not hits.wall.any()
    image = np.random.default_rng(0).integers(0, 255, (N, N, 3), dtype=np.uint8)
    assert np.array_equal(look_up(image, hits), image)


def test_a_satellite_sees_the_roof_shifted_away_from_it_and_the_wall_facing_it():
    """Satellite towards +x, 0.5 px of lean per metre: the 10 m roof is drawn 5 px towards -x,
    the ground 5 px left of the box is hidden under it, the east wall shows as a 5 px strip."""
    gx, gy = _grid()
    hits = cast(_box_world(), gx, gy, 0.5, 0.0)
    row = (TOP + BOTTOM) // 2
    z, wall = hits.z[row], hits.wall[row]
    assert np.all(z[:LEFT - 6] == 0) and not wall[:LEFT - 6].any()               # ground
    roof = slice(LEFT - 4, RIGHT - 6)
    assert np.allclose(z[roof], H, atol=0.05) and not wall[roof].any()            # the roof, moved
    assert np.allclose(hits.x[row, roof], gx[row, roof] + 5.0, atol=0.05)         # seen 5 px on
    assert wall[RIGHT - 4:RIGHT - 1].all()                                         # the east wall
    assert np.all(np.diff(z[RIGHT - 4:RIGHT - 1]) < 0)                             # falling to its base
    assert np.all(z[RIGHT + 1:] == 0)                                              # ground again
    assert np.all(hits.z[:TOP - 1] == 0) and np.all(hits.z[BOTTOM + 1:] == 0)     # no lean across


def test_look_up_shows_the_roof_s_pixels_where_the_rays_meet_it():
    gx, gy = _grid()
    image = np.zeros((N, N, 3), np.uint8)
    image[TOP:BOTTOM, LEFT:RIGHT] = 200          # the roof as the orthophoto draws it
    seen = look_up(image, cast(_box_world(), gx, gy, 0.5, 0.0))
    row = (TOP + BOTTOM) // 2
    assert (seen[row, LEFT - 4:RIGHT - 6] == 200).all() and (seen[row, :LEFT - 6] == 0).all()


@pytest.mark.parametrize("offset", [50.0, -60.0])
def test_a_pinhole_camera_sees_a_roof_away_from_nadir_lean_outwards(offset):
    """Camera 100 m above (cx, cy): a roof point at x_r, 10 m up, lies on the ray of the ground
    point g with g + (c - g) * 10 / 100 = x_r, so it shows (x_r - c) / 9 px further out."""
    altitude, cx, cy = 100.0, 100.0, 100.0
    h = np.zeros((N, N), np.float32)
    x_r = int(cx + offset)
    h[95:105, x_r - 5:x_r + 5] = H
    gx, gy = _grid()
    hits = cast(h, gx, gy, (cx - gx) / altitude, (cy - gy) / altitude, step_m=0.1)
    shift = (x_r - cx) / 9.0
    g = int(round(x_r + shift))
    assert hits.z[100, g] == pytest.approx(H, abs=0.05) and not hits.wall[100, g]
    assert hits.x[100, g] == pytest.approx(gx[100, g] + (cx - gx[100, g]) * H / altitude, abs=0.02)
    # the wall facing the camera shows between its base and the roof's edge, about
    # |x_edge - c| / 9 px wide (5 px here); the wall facing away is hidden under the roof
    if offset > 0:
        near, far = hits.wall[100, x_r - 5 + 1:x_r - 5 + 4], hits.wall[100, x_r + 5:x_r + 12]
    else:
        near, far = hits.wall[100, x_r + 5 - 4:x_r + 5 - 1], hits.wall[100, x_r - 12:x_r - 5]
    assert near.all() and not far.any()


def test_a_lower_thing_behind_a_taller_one_is_hidden():
    h = _box_world()
    h[TOP:BOTTOM, LEFT - 8:LEFT - 2] = 3.0        # a 3 m shed just west of the 10 m box
    gx, gy = _grid()
    hits = cast(h, gx, gy, 0.5, 0.0)               # satellite to the east: the box leans over it
    row = (TOP + BOTTOM) // 2
    assert np.allclose(hits.z[row, LEFT - 4:LEFT - 2], H, atol=0.05)  # the box's roof, not the shed
    assert np.allclose(hits.z[row, LEFT - 9:LEFT - 6], 3.0, atol=0.05)


def test_a_parallel_view_over_the_own_grid_takes_the_shortcut_to_the_same_hits():
    """Over the height field's own pixel grid a parallel view steps by translations
    (warpAffine); per-ray w (the same everywhere) takes the general remap path: same hits."""
    rng = np.random.default_rng(3)
    h = _box_world()
    h[20:60, 130:170] = 6.0 + rng.uniform(0, 2, (40, 40)).astype(np.float32)  # a rough roof
    gx, gy = _grid()
    fast = cast(h, gx, gy, 0.4, -0.3)
    slow = cast(h, gx, gy, np.full(gx.shape, 0.4), np.full(gx.shape, -0.3))
    assert np.abs(fast.z - slow.z).max() < 0.01
    assert np.abs(fast.x - slow.x).max() < 0.01 and np.abs(fast.y - slow.y).max() < 0.01
    assert (fast.wall != slow.wall).mean() < 0.001 and fast.wall.sum() > 100


def test_a_pinhole_camera_skipping_empty_space_finds_the_same_hits():
    """_march samples only where the dilated field says a hit is possible: the same hits as the
    full level-by-level walk, for rays that start outside the field too."""
    rng = np.random.default_rng(4)
    h = _box_world()
    h[20:60, 130:170] = 6.0 + rng.uniform(0, 2, (40, 40)).astype(np.float32)
    h[150:153, 0:40] = 14.0                                   # a tall wall at the field's edge
    ys, xs = np.mgrid[-40:240, -40:240].astype(np.float64)
    gx, gy = xs + 0.5, ys + 0.5
    cx, cy, altitude = 60.0, 120.0, 40.0
    args = (h, gx, gy, (cx - gx) / altitude, (cy - gy) / altitude)
    full, skipping = cast(*args, skip=False), cast(*args)
    assert (full.z > 0).mean() > 0.05 and full.wall.sum() > 100
    for name in ("x", "y", "z", "wall"):
        assert np.array_equal(getattr(full, name), getattr(skipping, name)), name


def test_kinds_are_looked_up_nearest_not_blended():
    """heights.py's kinds are categories: halfway between ground (0) and tree (2) is one of the
    two, never building (1), which a bilinear sample would read (facades.py asks what a wall
    belongs to this way)."""
    from ul14tools.synth.raycast import nearest_points, sample_points
    from ul14tools.synth.world.heights import BUILDING, GROUND, TREE

    kind = np.full((4, 6), GROUND, np.uint8)
    kind[:, 3:] = TREE
    x = np.linspace(0.0, 6.0, 121)
    y = np.full_like(x, 2.0)
    assert (sample_points(kind, np.array([3.0]), np.array([2.0])) == BUILDING).all()   # the old way
    got = nearest_points(kind, x, y)
    assert set(got.tolist()) == {GROUND, TREE}
    assert (got == np.where(x < 3.0, GROUND, TREE)).all()        # the pixel the point lies in
    assert nearest_points(kind, np.array([-2.0, 9.0]), np.array([-1.0, 7.0])).tolist() == [GROUND, TREE]
