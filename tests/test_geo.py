import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic

from ul14tools import geo


def test_one_degree_of_latitude_on_the_ul14_sphere():
    # On a sphere a degree along a meridian is pi * R / 180.
    assert geo.haversine_m(30.0, 120.0, 31.0, 120.0) == pytest.approx(math.pi * 6378137.0 / 180, rel=1e-12)


def test_haversine_radius_is_a_parameter():
    d_ul14 = geo.haversine_m(0.0, 0.0, 0.0, 1.0)
    d_6371 = geo.haversine_m(0.0, 0.0, 0.0, 1.0, radius=6371000.0)
    assert d_ul14 == pytest.approx(math.pi * 6378137.0 / 180, rel=1e-12)
    assert d_6371 / d_ul14 == pytest.approx(6371000.0 / 6378137.0, rel=1e-12)


def test_geodesic_equals_geographiclib_on_random_points():
    rng = np.random.default_rng(3)
    lat1, lat2 = rng.uniform(-60, 60, (2, 200))
    lon1 = rng.uniform(-180, 180, 200)
    lon2 = lon1 + rng.uniform(-0.01, 0.01, 200)
    got = geo.geodesic_m(lat1, lon1, lat2, lon2)
    for i in range(200):
        assert got[i] == Geodesic.WGS84.Inverse(lat1[i], lon1[i], lat2[i], lon2[i])["s12"]


def test_geodesic_gives_inf_for_non_finite_input():
    got = geo.geodesic_m([30.0, np.nan], [120.0, 120.0], [30.001, 30.0], [120.0, np.inf])
    assert np.isfinite(got[0]) and got[1] == np.inf


def test_pixel_latlon_round_trip_and_corners():
    c = dict(tl_lat=30.01, tl_lon=120.0, br_lat=30.0, br_lon=120.02, height=400, width=800)
    lat, lon = geo.pixel_to_latlon(0, 0, **c)
    assert (lat, lon) == (30.01, 120.0)
    lat, lon = geo.pixel_to_latlon(400, 800, **c)
    assert lat == pytest.approx(30.0, abs=1e-12) and lon == pytest.approx(120.02, abs=1e-12)
    # Centre convention moves by half a pixel.
    lat, lon = geo.pixel_to_latlon(0, 0, offset=0.5, **c)
    assert lat == pytest.approx(30.01 - 0.01 * 0.5 / 400, abs=1e-12)
    assert lon == pytest.approx(120.0 + 0.02 * 0.5 / 800, abs=1e-12)
    rows = np.array([0.0, 12.5, 399.0])
    cols = np.array([799.0, 3.25, 0.0])
    for offset in (0.0, 0.5):
        r, k = geo.latlon_to_pixel(*geo.pixel_to_latlon(rows, cols, offset=offset, **c), offset=offset, **c)
        np.testing.assert_allclose(r, rows, atol=1e-8)
        np.testing.assert_allclose(k, cols, atol=1e-8)


def test_view_side_lengths():
    ns, ew = geo.view_side_lengths_m(1.0, 0.0, 0.0, 1.0)
    deg = math.pi * 6378137.0 / 180
    assert ns == pytest.approx(deg, rel=1e-12)
    assert ew == pytest.approx(deg * math.cos(math.radians(1.0)), rel=1e-6)


def test_corners_in_the_order_the_mappings_take():
    c = geo.Corners(tl_lon=120.0, tl_lat=30.01, br_lon=120.02, br_lat=30.0)
    assert c.lat_lon() == (30.01, 120.0, 30.0, 120.02)
    assert geo.pixel_to_latlon(400, 800, *c.lat_lon(), 400, 800) == (30.0, 120.02)


# --- labels against the UAV's GPS ------------------------------------------------------------

def test_label_residual_is_the_pixel_distance_to_the_mapped_gps():
    corners = (30.01, 120.0, 30.0, 120.02)  # 400 x 800 px
    lat, lon = geo.pixel_to_latlon(103.0, 204.0, *corners, 400, 800)
    assert geo.label_residual_px(100, 200, lat, lon, *corners, 400, 800) == pytest.approx(5.0, abs=1e-8)
    got = geo.label_residual_px(np.array([103, 100]), np.array([204, 200]), lat, lon, *corners, 400, 800)
    np.testing.assert_allclose(got, [0.0, 5.0], atol=1e-8)


def test_beyond_tolerance_counts_nan_as_inconsistent():
    got = geo.beyond_tolerance(np.array([0.0, 1.5, 1.5000001, np.nan, np.inf]), 1.5)
    assert got.tolist() == [False, False, True, True, True]
    assert bool(geo.beyond_tolerance(float("nan"))) and not geo.beyond_tolerance(0.7)


def test_overflowing_corners_give_a_nan_residual_that_is_inconsistent():
    # absurd but finite corners: br_E - tl_E overflows to inf, (lon - tl_E) too: inf / inf
    residual = geo.label_residual_px(0, 0, 0.0, 1e308, 1.0, -1e308, 0.0, 1e308, 10, 10)
    assert np.isnan(residual) and geo.beyond_tolerance(residual)
