"""UAV positions from a CSV file: ``image,lat,lon[,altitude]`` with image paths relative to it."""
from __future__ import annotations

import csv
import math
from pathlib import Path

from .exif import GpsFix


def read_positions_csv(path: Path, problems: list[str]) -> dict[Path, GpsFix]:
    path = Path(path)
    out: dict[Path, GpsFix] = {}
    try:
        reader = csv.DictReader(path.read_text(encoding="utf-8-sig").splitlines())
        rows = [(reader.line_num, row) for row in reader]  # line_num: true lines, blanks counted
    except (OSError, UnicodeDecodeError) as exc:
        problems.append(f"{path}: unreadable: {exc}")
        return out
    for no, row in rows:
        try:
            image = (path.parent / row["image"]).resolve()
            lat, lon = float(row["lat"]), float(row["lon"])
            alt = float(row["altitude"]) if row.get("altitude") not in (None, "") else None
        except (KeyError, TypeError, ValueError) as exc:
            problems.append(f"{path}: line {no}: expected image,lat,lon[,altitude]: {exc}")
            continue
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            problems.append(f"{path}: line {no}: position ({lat}, {lon}) is not valid")
            continue
        out[image] = GpsFix(lat, lon, alt)
    return out
