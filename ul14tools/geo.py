"""Degrees, metres and pixels: the one module that converts between them.

A satellite view is georeferenced by the longitude/latitude of its top-left and bottom-right
corners (UL14's ``tl_E, tl_N, br_E, br_N``); inside a view, longitude is linear in the column and
latitude linear in the row.  Every function here accepts numpy arrays and broadcasts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geographiclib.geodesic import Geodesic

#: Earth radius used by the UL14 authors' metre-error script (the WGS84 equatorial radius).
UL14_EARTH_RADIUS_M = 6378137.0
#: A label farther than this from the UAV's GPS mapped into its view is inconsistent.
LABEL_TOLERANCE_PX = 1.5


@dataclass(frozen=True)
class Corners:
    """Geographic corners of an image, in degrees."""

    tl_lon: float
    tl_lat: float
    br_lon: float
    br_lat: float

    def lat_lon(self) -> tuple[float, float, float, float]:
        """(tl_lat, tl_lon, br_lat, br_lon): the order the functions below take."""
        return self.tl_lat, self.tl_lon, self.br_lat, self.br_lon


def pixel_to_latlon(row, col, tl_lat, tl_lon, br_lat, br_lon, height, width, offset=0.0):
    """Map a pixel position to (lat, lon) through the image corners.

    ``offset`` is added to row and col first: 0.0 treats the pixel index as the position (the
    UL14 authors' convention), 0.5 maps the pixel's centre.
    """
    row = np.asarray(row, dtype=np.float64) + offset
    col = np.asarray(col, dtype=np.float64) + offset
    lat = tl_lat - (np.asarray(tl_lat) - br_lat) * row / height
    lon = tl_lon + (np.asarray(br_lon) - tl_lon) * col / width
    return lat, lon


def latlon_to_pixel(lat, lon, tl_lat, tl_lon, br_lat, br_lon, height, width, offset=0.0):
    """Inverse of :func:`pixel_to_latlon`: fractional (row, col) of a geographic position."""
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    row = (np.asarray(tl_lat) - lat) / (np.asarray(tl_lat) - br_lat) * height - offset
    col = (lon - tl_lon) / (np.asarray(br_lon) - tl_lon) * width - offset
    return row, col


def label_residual_px(label_row, label_col, lat, lon, tl_lat, tl_lon, br_lat, br_lon, height, width):
    """Pixel distance between a label and the position (lat, lon) mapped into its view through
    the corners (pixel-index mapping). A correctly built view is off by at most the rounding of
    the label (about 0.7 px), or 1.2 px if the builder used pixel centres. Corners so far apart
    that their differences overflow give NaN, without a warning (:func:`beyond_tolerance`)."""
    with np.errstate(over="ignore", invalid="ignore"):
        row, col = latlon_to_pixel(lat, lon, tl_lat, tl_lon, br_lat, br_lon, height, width)
        return np.hypot(row - label_row, col - label_col)


def beyond_tolerance(residual_px, tolerance_px: float = LABEL_TOLERANCE_PX):
    """Where a label is inconsistent with its GPS: farther than ``tolerance_px``, or NaN (the
    corners map the GPS to no position, so nothing vouches for the label)."""
    return ~(np.asarray(residual_px) <= tolerance_px)


def haversine_m(lat1, lon1, lat2, lon2, radius=UL14_EARTH_RADIUS_M):
    """Great-circle distance in metres on a sphere of ``radius`` metres (vectorised)."""
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    dphi = phi2 - phi1
    dlam = np.radians(np.asarray(lon2, dtype=np.float64) - lon1)
    a = np.sin(dphi / 2) ** 2 + np.cos(phi1) * np.cos(phi2) * np.sin(dlam / 2) ** 2
    return 2 * radius * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def geodesic_m(lat1, lon1, lat2, lon2):
    """WGS84 ellipsoidal (Karney) distance in metres; non-finite inputs give ``inf``.

    geographiclib has no array interface, so this loops in Python (about 10 us a pair).
    """
    lat1, lon1, lat2, lon2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (lat1, lon1, lat2, lon2))
    )
    out = np.full(lat1.shape, np.inf)
    finite = np.isfinite(lat1) & np.isfinite(lon1) & np.isfinite(lat2) & np.isfinite(lon2)
    inverse = Geodesic.WGS84.Inverse
    mask = Geodesic.DISTANCE
    for idx in zip(*np.nonzero(finite)):
        out[idx] = inverse(lat1[idx], lon1[idx], lat2[idx], lon2[idx], mask)["s12"]
    return out


def view_side_lengths_m(tl_lat, tl_lon, br_lat, br_lon):
    """(north-south, east-west) extent of views in metres, by haversine along the edges."""
    ns = haversine_m(tl_lat, tl_lon, br_lat, tl_lon)
    ew = haversine_m(tl_lat, tl_lon, tl_lat, br_lon)
    return ns, ew
