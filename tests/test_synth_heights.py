"""The world's height field (issue 20): buildings with their roofs, rooftop boxes and trees,
from the layout; checked against the geometry of each object, not against itself."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ul14tools.synth.world.common import METRES_PER_PX
from ul14tools.synth.world.heights import CROWN_BASE, ROOF_PITCH_DEG, height_field
from ul14tools.synth.world.layout import build_layout
from ul14tools.synth.world.site import Building

SIZE = 1200


@pytest.fixture(scope="module")
def layout():
    return build_layout(11, SIZE, 2)


class _Layout:
    """A layout of chosen objects only: the field is a function of these fields alone."""

    def __init__(self, size, buildings=(), trees=()):
        self.size, self.buildings = size, list(buildings)
        self.trees = np.array(trees, np.float64).reshape(-1, 6)


def _building(roof: str, height=10.0, hl=40.0, hw=20.0, angle=0.0, units=()):
    return Building(parts=[(np.array([100.0, 100.0]), hl, hw, angle)], height=height, roof=roof,
                    colour=np.zeros(3, np.float32), material=0, units=list(units))


def test_the_ground_is_zero_and_nothing_is_below_it(layout):
    h = height_field(layout, 0)
    assert h.shape == (SIZE, SIZE) and h.dtype == np.float32
    assert h.min() == 0 and (h == 0).mean() > 0.5


def test_the_field_is_a_pure_function_of_the_layout_and_year(layout):
    a, b = height_field(layout, 0), height_field(layout, 0)
    assert np.array_equal(a, b)
    again = build_layout(11, SIZE, 2)
    assert np.array_equal(height_field(again, 1), height_field(layout, 1))


def test_a_flat_roof_is_at_the_building_height_over_its_footprint_only():
    h = height_field(_Layout(200, [_building("flat", height=12.5)]), 0)
    assert h[100, 100] == pytest.approx(12.5)
    assert h[100, 100 + 39] == pytest.approx(12.5) and h[100, 100 + 41] == 0  # 40 px half length
    assert h[100 + 19, 100] == pytest.approx(12.5) and h[100 + 21, 100] == 0   # 20 px half width
    assert (h > 0).sum() == pytest.approx(80 * 40, rel=0.06)


def test_a_gable_roof_rises_at_its_pitch_from_the_long_eaves_to_the_ridge():
    h = height_field(_Layout(200, [_building("gable", height=6.0)]), 0)
    rise = math.tan(math.radians(ROOF_PITCH_DEG)) * METRES_PER_PX
    ridge = h[100, 100]
    assert ridge == pytest.approx(6.0 + rise * 19.5, abs=rise)  # pixel centres: 19.5 px from the eave
    # constant along the ridge, falling linearly across it to the eave height
    assert np.allclose(h[100, 70:131], h[100, 100])
    across = h[80:100, 100]  # the eave's row (centre 19.5 px from the ridge) up to the ridge's
    assert np.allclose(np.diff(across), rise, atol=1e-4)
    assert h[80, 100] == pytest.approx(6.0 + rise * 0.5, abs=1e-4) and h[79, 100] == 0


def test_a_hip_roof_falls_towards_all_four_eaves():
    h = height_field(_Layout(200, [_building("hip", height=6.0)]), 0)
    rise = math.tan(math.radians(ROOF_PITCH_DEG)) * METRES_PER_PX
    assert h[100, 100] == pytest.approx(6.0 + rise * 19.5, abs=rise)
    assert h[100, 138] < h[100, 120] < h[100, 100] + 1e-6   # the hip ends fall along the length
    assert h[100, 138] == pytest.approx(6.0 + rise * 1.5, abs=1e-4)


def test_a_turned_building_is_turned_in_the_field():
    flat = height_field(_Layout(200, [_building("flat", angle=math.pi / 2)]), 0)
    assert flat[100 + 39, 100] > 0 and flat[100, 100 + 39] == 0  # its length now runs down the rows


def test_rooftop_boxes_stand_on_a_flat_roof():
    unit = (np.array([110.0, 100.0]), 3.0, 2.0, 0.0, 1.5, np.zeros(3))
    h = height_field(_Layout(200, [_building("flat", height=10.0, units=[unit])]), 0)
    assert h[100, 110] == pytest.approx(11.5) and h[100, 90] == pytest.approx(10.0)


def test_a_tree_is_a_trunk_and_a_crown_highest_at_its_centre():
    h = height_field(_Layout(100, trees=[[50.0, 50.0, 10.0, 9.0, 1, 1.0]]), 0)
    assert h[49, 49] == pytest.approx(9.0, rel=0.01) and h.max() <= 9.0
    rim = h[49, 40]  # 9.5 px from the centre: low on the crown, above the trunk's top
    assert CROWN_BASE * 9.0 <= rim < 0.6 * 9.0 and h[49, 38] == 0  # 11.5 px: outside
    assert np.all(np.diff(h[49, 40:50]) > 0)  # rising to the centre


def test_buildings_follow_their_years(layout):
    gone = [b for b in layout.buildings if b.exists is not None]
    assert gone, "the world of seed 11 at 1200 px has a building that changes between years"
    b = gone[0]
    (c, hl, hw, _), = b.parts[:1]
    x, y = int(c[0]), int(c[1])
    first, second = height_field(layout, 0)[y, x], height_field(layout, 1)[y, x]
    if b.present(0):
        assert first >= b.height and second < b.height
    else:
        assert second >= b.height and first < b.height


def test_every_building_of_the_world_stands_at_least_its_wall_height(layout):
    h = height_field(layout, 0)
    for b in layout.buildings:
        if b.present(0):
            for c, _, _, _ in b.parts:
                assert h[int(c[1]), int(c[0])] >= b.height - 1e-4
