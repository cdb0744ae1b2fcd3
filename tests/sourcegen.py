"""Writes tiny raw source trees (orthophotos, PosInfo.txt, geotagged UAV JPEGs, flight logs)
for the builder tests, with the project's own writers. Texture is smooth noise."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from ul14tools.geo import Corners
from ul14tools.sources.exif import GpsFix, write_jpeg
from ul14tools.sources.flightlog import write_flight
from ul14tools.sources.orthophoto import write_tiled_tiff
from ul14tools.sources.posinfo import write_posinfo

M_PER_PX = 0.13
PLACES = {"Alpha": (30.2650, 120.1210), "Bravo": (22.5400, 113.9360)}


def texture(rng, h, w):
    coarse = rng.integers(0, 256, (h // 16 + 1, w // 16 + 1, 3), dtype=np.uint8)
    img = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.add(img, rng.integers(0, 30, (h, w, 3), dtype=np.uint8))


def corners_for(lat0, lon0, h, w) -> Corners:
    dlat = h * M_PER_PX / 111320.0
    dlon = w * M_PER_PX / (111320.0 * math.cos(math.radians(lat0)))
    return Corners(tl_lon=lon0, tl_lat=lat0 + dlat, br_lon=lon0 + dlon, br_lat=lat0)


def make_sources(root: Path, seed=0, size=(900, 1100), per_height=2, heights=(80, 90),
                 places=("Alpha", "Bravo"), years=(2019, 2022), tile=256) -> dict:
    """Returns {"orthos": {(place, year): array}, "corners": {place: Corners}, "uav": [...]}."""
    rng = np.random.default_rng(seed)
    h, w = size
    out = {"orthos": {}, "corners": {}, "uav": []}
    for place in places:
        out["corners"][place] = corners_for(*PLACES[place], h, w)
        base = texture(rng, h, w)
        for k, year in enumerate(years):
            out["orthos"][(place, year)] = base if k == 0 else cv2.convertScaleAbs(base, alpha=0.8, beta=20)
    for year in years:
        folder = root / "satellite" / str(year)
        folder.mkdir(parents=True)
        for place in places:
            write_tiled_tiff(folder / f"{place}.tif", out["orthos"][(place, year)], tile=tile)
        write_posinfo(folder / "PosInfo.txt", {p: out["corners"][p] for p in places})
    for place in places:
        c = out["corners"][place]
        frames, fixes = [], []
        t = 1_000_000_000
        for height in heights:
            folder = root / "uav" / place / str(height)
            folder.mkdir(parents=True)
            for i in range(per_height):
                fr, fc = rng.uniform(0.15, 0.85, 2)
                lat = c.tl_lat - (c.tl_lat - c.br_lat) * fr
                lon = c.tl_lon + (c.br_lon - c.tl_lon) * fc
                photo = texture(rng, 240, 320)
                path = folder / f"{i}.JPG"
                write_jpeg(path, photo, GpsFix(lat, lon, float(height)))
                out["uav"].append((place, height, i, lat, lon))
                frames.append((t, path.read_bytes()))
                fixes.append((t, lat, lon, float(height)))  # a fix at the frame's own time
                t += 1_000_000_000
        (root / "flights").mkdir(exist_ok=True)
        write_flight(root / "flights" / f"{place}.mcap", frames, fixes)
    return out
