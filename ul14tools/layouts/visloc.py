"""UAV-VisLoc (IntelliSensing/UAV-VisLoc) as published::

    SRC/satellite_coordinates_range.csv   mapname,LT_lat_map,LT_lon_map,RB_lat_map,RB_lon_map,region
    SRC/NN/NN.csv                         num,filename,date,lat,lon,height,Omega,Kappa,Phi1,Phi2
                                          (flight 07's has only num,filename,date,lat,lon,height)
    SRC/NN/drone/NN_XXXX.JPG              the flight's photos
    SRC/NN/satelliteNN.tif                its satellite map; several tiles satelliteNN_*.tif
                                          (area 09: satellite09_01-01.tif ...) make one mosaic

Each flight NN is a place, ``visloc<NN>``; its orthophoto is the mosaic of its tiles (one tile
is a mosaic of one), each placed by its row of the corner table (else its own GeoTIFF tags).
Heights come from the ``height`` column (whether above take-off or sea level is not said: the
builder refuses one over 300 m, asking for ``--height-source fixed:H``), binned like any other
measured height. The heading is ``Phi1``: the data set's authors give Phi1 and Phi2 as the yaw,
Phi1 the more reliable (its issue #3); Omega and Kappa are the other two angles. The imagery
year is not published: the flight's year (``date``) stands for it.
"""
from __future__ import annotations

import csv
import re
from pathlib import Path

from ..builder.sources import Discovery, SourceProblem
from ..geo import Corners
from ..sources.exif import GpsFix
from ..sources.mosaic import open_mosaic
from ..sources.orthophoto import ORTHO_SUFFIXES, open_orthophoto
from .common import add_items, check_position, number, photo_item, unused

RANGES = "satellite_coordinates_range.csv"
RANGE_COLUMNS = ("mapname", "LT_lat_map", "LT_lon_map", "RB_lat_map", "RB_lon_map")
FLIGHT_COLUMNS = ("filename", "lat", "lon")  # and height, Phi1 where the CSV has them
HEADING_COLUMN = "Phi1"
_FLIGHT = re.compile(r"^\d+$")


def place_name(flight: str) -> str:
    return f"visloc{flight}"


def _rows(path: Path, needed: tuple[str, ...], found: Discovery, place: str | None):
    """(line, row) of a CSV with the columns ``needed``; a file without them is unusable."""
    try:
        reader = csv.DictReader(path.read_text(encoding="utf-8-sig").splitlines())
        missing = [c for c in needed if c not in (reader.fieldnames or ())]
        if missing:
            found.unusable.append(SourceProblem(place, f"{path}: no column {', '.join(missing)} (its "
                                                f"header: {','.join(reader.fieldnames or ())}); give "
                                                f"the header {','.join(needed)},..."))
            return []
        return [(reader.line_num, row) for row in reader]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        found.unusable.append(SourceProblem(place, f"{path}: unreadable CSV: {exc}"))
        return []


def _ranges(src: Path, found: Discovery) -> dict[str, tuple[int, Corners]]:
    """Map file stem -> (line, corners) from the corner table."""
    path = src / RANGES
    if not path.is_file():
        found.unusable.append(SourceProblem(None, f"{path}: missing; UAV-VisLoc gives each satellite "
                                            f"map's corners there ({','.join(RANGE_COLUMNS)},region)"))
        return {}
    out = {}
    for line, row in _rows(path, RANGE_COLUMNS, found, None):
        stem = Path((row["mapname"] or "").strip()).stem
        flight = re.match(r"satellite(\d+)", stem)
        place = place_name(flight[1]) if flight else None
        try:
            tl_lat, tl_lon, br_lat, br_lon = (number(row[c], f"column {c}") for c in RANGE_COLUMNS[1:])
            check_position(tl_lat, tl_lon)
            check_position(br_lat, br_lon)
            if not (tl_lat > br_lat and br_lon > tl_lon):
                raise ValueError("LT is not north-west of RB")
        except ValueError as exc:
            found.unusable.append(SourceProblem(place, f"{path}: line {line}: {exc}; fix the row of "
                                                f"{row['mapname']}"))
            continue
        out[stem] = (line, Corners(tl_lon=tl_lon, tl_lat=tl_lat, br_lon=br_lon, br_lat=br_lat))
    return out


def _is_tile(path: Path, flight: Path) -> bool:
    """``satelliteNN.tif`` or a tile ``satelliteNN_*.tif`` of flight folder NN."""
    return path.suffix.lower() in ORTHO_SUFFIXES and \
        re.match(rf"satellite{flight.name}(?![0-9])", path.stem) is not None


def _year(rows) -> int:
    """The flight's year from its ``date`` column (0 when it has none)."""
    for _, row in rows:
        m = re.search(r"(19|20)\d\d", row.get("date") or "")
        if m:
            return int(m[0])
    return 0


def read(src: Path, rule, facts=None, opts=None) -> Discovery:
    found = Discovery()
    ranges = _ranges(src, found)
    flights = sorted(p for p in src.iterdir() if p.is_dir() and _FLIGHT.match(p.name)) if src.is_dir() else []
    if not flights:
        found.skipped.append(SourceProblem(None, f"{src}: no flight folders NN/ (UAV-VisLoc layout)"))
    for path in sorted(src.iterdir()) if src.is_dir() else ():
        if path not in flights and path.name != RANGES:
            unused(found, None, path, "not a UAV-VisLoc flight folder NN/ or " + RANGES)
    tables = {f.name: f / f"{f.name}.csv" for f in flights}
    rows_of = {}
    for flight in flights:
        place = place_name(flight.name)
        table = tables[flight.name]
        rows_of[flight.name] = _rows(table, FLIGHT_COLUMNS, found, place) if table.is_file() else []
        tiles = sorted(p for p in flight.iterdir() if _is_tile(p, flight))
        if tiles:
            found.places.add(place)
        _orthophoto(found, place, tiles, ranges, src / RANGES, _year(rows_of[flight.name]), facts)
    for flight in flights:
        _photos(src, flight, tables[flight.name], rows_of[flight.name], found, rule, opts)
        for path in sorted(flight.iterdir()):
            if (path.is_dir() and path.name == "drone") or path == tables[flight.name] or _is_tile(path, flight):
                continue
            unused(found, place_name(flight.name), path, f"not in the UAV-VisLoc layout of flight {flight.name}")
    for stem in sorted(set(ranges) - {p.stem for f in flights for p in f.iterdir()}):
        unused(found, None, src / RANGES, f"the row of {stem}: no such map in its flight folder")
    return found


def _orthophoto(found, place, tiles, ranges, table, year, facts) -> None:
    opened, rows = [], []
    for path in tiles:
        line, corners = ranges.get(path.stem, (None, None))
        try:
            opened.append(open_orthophoto(path, place, year, corners, table if corners else None, facts=facts))
        except (OSError, ValueError) as exc:
            found.unusable.append(SourceProblem(place, str(exc)))
            continue
        if corners is not None:
            rows.append((path.stem, corners))
    if opened and len(opened) == len(tiles):
        found.orthos.append(open_mosaic(opened, place, year, table if rows else None, tuple(rows)))


def _photos(src: Path, flight: Path, table: Path, rows, found: Discovery, rule, opts=None) -> None:
    place = place_name(flight.name)
    drone = flight / "drone"
    if not table.is_file():
        found.unusable.append(SourceProblem(place, f"{table}: missing; UAV-VisLoc gives each photo's "
                                            "position there (num,filename,date,lat,lon,height,...)"))
        return
    items, named = [], set()
    for line, row in rows:
        at = f"{table}: line {line}"
        photo = drone / (row["filename"] or "").strip()
        named.add(photo)
        try:
            lat, lon = number(row["lat"], "column lat"), number(row["lon"], "column lon")
            check_position(lat, lon)
            height = None if row.get("height") in (None, "") else \
                (number(row["height"], "column height"), f"{at} (column height)", True)
            heading = None if row.get(HEADING_COLUMN) in (None, "") else \
                (number(row[HEADING_COLUMN], f"column {HEADING_COLUMN}"), f"{at} (column {HEADING_COLUMN})")
        except ValueError as exc:
            found.unusable.append(SourceProblem(place, f"{at}: {exc}; fix the row of {row['filename']}"))
            continue
        if not photo.is_file():
            found.unusable.append(SourceProblem(place, f"{at}: no photo {photo}; fix the row's filename "
                                                f"or put the photo in {drone}"))
            continue
        item = photo_item(found, photo, GpsFix(lat, lon, None), place, rule, height, heading,
                          table, f"line {line}")
        if item is not None:
            items.append(item)
    add_items(found, items, src, opts)
    for path in sorted(drone.rglob("*")) if drone.is_dir() else ():
        if path.is_file() and path not in named:
            unused(found, place, path, f"no row in {table}")
