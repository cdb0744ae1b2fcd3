"""An independent, pair-by-pair scorer written from the formulas in docs/metrics.md.

It shares no code with ul14tools: it parses the JSON files itself, decodes images with OpenCV
for their size, and uses the math module and geographiclib directly.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
from geographiclib.geodesic import Geodesic

R_UL14 = 6378137.0


def haversine(lat1, lon1, lat2, lon2, radius=R_UL14):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * radius * math.asin(math.sqrt(h))


def score_pair(split_dir: Path, query: str, sat: str, a: float, b: float, kind: str,
               protocol: str) -> tuple[float, float]:
    """(metre error, RDS) of one prediction: kind 'pixel' (a=row, b=col) or 'latlon'."""
    folder = Path(split_dir) / query
    labels = json.loads((folder / "labels.json").read_text())
    gps = json.loads((folder / "GPS_info.json").read_text())
    info = gps["Satellite"][sat]
    h, w = cv2.imread(str(folder / "Satellite" / sat)).shape[:2]
    tl_n, tl_e, br_n, br_e = info["tl_N"], info["tl_E"], info["br_N"], info["br_E"]
    off = 0.0 if protocol == "ul14" else 0.5
    if kind == "pixel":
        row, col = a, b
        lat = tl_n - (tl_n - br_n) * (row + off) / h
        lon = tl_e + (br_e - tl_e) * (col + off) / w
    else:  # a position: RDS uses the pixel a label for it would carry (index convention)
        lat, lon = a, b
        row = (tl_n - lat) / (tl_n - br_n) * h
        col = (lon - tl_e) / (br_e - tl_e) * w
    uav_lat, uav_lon = gps["UAV"]["N"], gps["UAV"]["E"]
    if protocol == "ul14":
        error = haversine(uav_lat, uav_lon, lat, lon)
    else:
        error = Geodesic.WGS84.Inverse(uav_lat, uav_lon, lat, lon)["s12"]
    label_row, label_col = labels[sat]
    rds = math.exp(-10 * math.sqrt((((row - label_row) / h) ** 2 + ((col - label_col) / w) ** 2) / 2))
    return error, rds
