import numpy as np
import pytest

from ul14tools.crop import (Box, box_at_centre, centre_square, crop_with_mean_padding, draw_view_box,
                            label_in_box, nearest_label)


@pytest.fixture
def image():
    return np.arange(4 * 5 * 2, dtype=np.uint8).reshape(4, 5, 2)  # 4 rows, 5 cols, 2 channels


def test_inside_is_a_plain_slice(image):
    np.testing.assert_array_equal(crop_with_mean_padding(image, 1, 2, 2, 3), image[1:3, 2:5])


@pytest.mark.parametrize("top, left, inside", [
    (-2, 1, (slice(0, 1), slice(1, 4))),   # across the top border
    (3, 1, (slice(3, 4), slice(1, 4))),    # across the bottom border
    (1, -1, (slice(1, 4), slice(0, 2))),   # across the left border
    (0, 4, (slice(0, 3), slice(4, 5))),    # across the right border
    (-1, -1, (slice(0, 2), slice(0, 2))),  # across a corner
])
def test_across_each_border_pads_with_the_mean_of_the_inside(image, top, left, inside):
    h, w = 3, 3
    got = crop_with_mean_padding(image, top, left, h, w)
    part = image[inside]
    mean = np.round(part.reshape(-1, 2).astype(float).mean(axis=0)).astype(np.uint8)
    expected = np.empty((h, w, 2), np.uint8)
    expected[...] = mean
    r0, c0 = inside[0].start - top, inside[1].start - left
    expected[r0:r0 + part.shape[0], c0:c0 + part.shape[1]] = part
    np.testing.assert_array_equal(got, expected)


def test_mean_by_hand():
    img = np.array([[[10], [20]], [[30], [41]]], dtype=np.uint8)  # mean 25.25 -> 25
    got = crop_with_mean_padding(img, 0, 0, 3, 3)
    assert got[:2, :2, 0].tolist() == [[10, 20], [30, 41]]
    assert set(got[2, :, 0].tolist()) == {25} and set(got[:, 2, 0].tolist()) == {25}
    float_img = img.astype(np.float32)
    assert crop_with_mean_padding(float_img, 1, 1, 2, 2)[1, 1, 0] == pytest.approx(41.0)
    assert crop_with_mean_padding(float_img, -1, -1, 2, 2)[0, 0, 0] == pytest.approx(10.0)


def test_fully_outside_is_refused(image):
    with pytest.raises(ValueError, match="entirely outside the 4 x 5 image"):
        crop_with_mean_padding(image, 10, 0, 2, 2)
    with pytest.raises(ValueError):
        crop_with_mean_padding(image, 0, -3, 2, 3)


def test_box_at_centre():
    assert box_at_centre(10.0, 20.0, 4) == Box(8, 18, 4)
    assert box_at_centre(10.5, 20.49, 5) == Box(8, 18, 5)
    b = box_at_centre(100.3, 50.7, 200)
    assert abs(b.top + 100 - 100.3) <= 0.5 and abs(b.left + 100 - 50.7) <= 0.5


def test_drawn_views_keep_the_uav_in_the_cover_rate():
    rng = np.random.default_rng(0)
    for size in (700, 1234, 1800):
        for _ in range(300):
            b = draw_view_box(rng, 5000.25, 3000.75, size, 0.9)
            assert abs(b.top + size / 2 - 5000.25) <= 0.45 * size + 0.5
            assert abs(b.left + size / 2 - 3000.75) <= 0.45 * size + 0.5
    offsets = [draw_view_box(rng, 0, 0, 1000, 0.9).top + 500 for _ in range(2000)]
    assert min(offsets) < -400 and max(offsets) > 400  # the whole range is used


# --- labels of a crop ------------------------------------------------------------------------

@pytest.mark.parametrize("position, label", [(2.5, 2), (3.5, 4), (2.49, 2), (-0.6, 0), (63.7, 63), (1e9, 63)])
def test_nearest_label_rounds_half_to_even_and_stays_inside(position, label):
    assert nearest_label(position, 64) == label


def test_label_in_box_scales_from_the_box_to_the_stored_image():
    # 350 px into an 800 px box stored at 400 px: pixel 175
    assert label_in_box(1350.0, 1000, 800, 400) == 175
    # 0.625 px into a 2 px box stored at 1 px is 0.3125 px: pixel 0; past the far edge: the last
    assert label_in_box(10.625, 10, 2, 1) == 0
    assert label_in_box(1900.0, 1000, 800, 400) == 399


def test_label_in_box_is_the_builders_formula():
    rng = np.random.default_rng(5)
    uavs, tops, sizes = rng.uniform(0, 5000, 500), rng.integers(0, 4000, 500), rng.integers(8, 1800, 500)
    for uav, top, size in zip(uavs, tops, sizes):
        expected = int(min(max(round((uav - top) * (400 / size)), 0), 399))
        assert label_in_box(float(uav), int(top), int(size), 400) == expected


# --- the UAV photo's centre square -------------------------------------------------------------

@pytest.mark.parametrize("shape, top, left", [((6, 10), 0, 2), ((7, 4), 1, 0), ((5, 5), 0, 0),
                                               ((4, 7), 0, 1)])
def test_centre_square_takes_the_middle_and_leaves_an_odd_pixel_at_the_far_side(shape, top, left):
    img = np.arange(shape[0] * shape[1]).reshape(shape)
    side = min(shape)
    np.testing.assert_array_equal(centre_square(img), img[top:top + side, left:left + side])


def test_centre_square_keeps_the_channels():
    assert centre_square(np.zeros((30, 40, 3), np.uint8)).shape == (30, 30, 3)
