"""AerialVL (hmf21/AerialVL) as published: positions and corners in the file names.

    @name@LTlon@LTlat@RBlon@RBlat@.tif    a north-up map (geo_referenced_map/, raw_satellite_imagery/)
    @name@LBlon@LBlat@RTlon@RTlat@.png    a VPR map tile (map_database/level_N/), its top facing east
    @UTC@lon@lat@.png, @lon@lat@.png      frames (sequences) and VPR queries; heading east

Every file under SRC is looked at. A map's name gives its place (``large_map``, ...). Both
corner orders are read in both formats: both put the western corner first; the first latitude
north of the second is the maps' order, south of it the tiles'; a name that fits neither (equal
latitudes, the east before the west) is refused. A ``.png`` map is a VPR tile: its top faces
east (the README), so it is turned 90 degrees clockwise, north-up, as it is read; a ``.tif`` is
north-up. The maps of one name (the tiles of ``map_database/``, beside
``raw_satellite_imagery/@map@..@.tif``) make one mosaic (:mod:`ul14tools.sources.mosaic`: its
rules for overlaps, gaps and mixed resolutions). Frames carry no height: ``--height-source
fixed:H`` is required (BuildOptions refuses a build without it). Their tops face east (the
README), so each frame's heading is 90 degrees. The imagery year is not published: maps get
year 0.
"""
from __future__ import annotations

import re
from datetime import datetime, timezone
from pathlib import Path

from ..builder.sources import Discovery, SourceProblem
from ..geo import Corners
from ..sources.exif import GpsFix
from ..sources.mosaic import open_mosaic
from ..sources.orthophoto import ORTHO_SUFFIXES, open_east_up, open_orthophoto
from .common import IMAGE_SUFFIXES, add_items, check_position, photo_item, unused

_NUM = r"(-?\d+(?:\.\d+)?)"
MAP = re.compile(rf"^@([^@]+)@{_NUM}@{_NUM}@{_NUM}@{_NUM}@$")
FRAME = re.compile(rf"^@(?:{_NUM}@)?{_NUM}@{_NUM}@$")  # [UTC,] lon, lat
HEADING_DEG = 90.0
HEADING_FROM = "AerialVL frames face east (its README)"
YEAR = 0
MAP_SUFFIXES = ORTHO_SUFFIXES + (".png",)
MAP_FIX = "name it @name@LTlon@LTlat@RBlon@RBlat@.tif (or @name@LBlon@LBlat@RTlon@RTlat@.tif)"


def map_corners(path: Path) -> tuple[str, Corners]:
    """(place, corners) from a map's name, in either corner order; ValueError naming the file."""
    m = MAP.match(path.stem)
    if not m:
        raise ValueError(f"{path}: not an AerialVL map name; {MAP_FIX}")
    lon1, lat1, lon2, lat2 = (float(v) for v in m.groups()[1:])
    try:
        check_position(lat1, lon1)
        check_position(lat2, lon2)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}; {MAP_FIX}") from None
    if lat1 == lat2 or lon1 >= lon2:
        raise ValueError(f"{path}: ambiguous corners: neither @LT@RB@ (the maps' order, the first "
                         "latitude north of the second) nor @LB@RT@ (the VPR tiles', south of it), "
                         f"both west to east; {MAP_FIX}")
    north, south = max(lat1, lat2), min(lat1, lat2)  # LT..RB (lat1 > lat2) or LB..RT
    return m[1], Corners(tl_lon=lon1, tl_lat=north, br_lon=lon2, br_lat=south)


def _taken(utc: str | None) -> str | None:
    if utc is None:
        return None
    try:
        return datetime.fromtimestamp(float(utc), timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")
    except (ValueError, OverflowError, OSError):
        return None


def open_map(path: Path, place: str, corners: Corners, facts=None):
    """A map (``.tif``, north-up) or a VPR tile (``.png``, its top facing east: turned north-up)."""
    if path.suffix.lower() == ".png":
        return open_east_up(path, place, YEAR, corners, facts=facts)
    return open_orthophoto(path, place, YEAR, corners, None, facts=facts)


def read(src: Path, rule, facts=None, opts=None) -> Discovery:
    found = Discovery()
    files = sorted(p for p in src.rglob("*") if p.is_file()) if src.is_dir() else []
    maps = [p for p in files if p.suffix.lower() in ORTHO_SUFFIXES or
            (p.suffix.lower() in MAP_SUFFIXES and MAP.match(p.stem))]  # a .png frame is no map
    frames = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES and FRAME.match(p.stem)]
    by_place: dict[str, list] = {}
    failed: set[str] = set()
    for path in maps:
        m = MAP.match(path.stem)
        place = m[1] if m else None
        if place:
            found.places.add(place)
        try:
            place, corners = map_corners(path)
            by_place.setdefault(place, []).append(open_map(path, place, corners, facts))
        except (OSError, ValueError) as exc:
            found.unusable.append(SourceProblem(place, str(exc)))
            failed.add(place)
    for place, tiles in sorted(by_place.items()):
        if place in failed:
            continue
        try:  # several maps of one name (the VPR tiles of a level, ...) are one mosaic
            found.orthos.append(tiles[0] if len(tiles) == 1 else open_mosaic(tiles, place, YEAR))
        except ValueError as exc:
            found.unusable.append(SourceProblem(place, str(exc)))
    if not frames:
        found.skipped.append(SourceProblem(None, f"{src}: no AerialVL frames @UTC@lon@lat@.png"))
    items = []
    for path in frames:
        utc, lon, lat = FRAME.match(path.stem).groups()
        gps = GpsFix(float(lat), float(lon), None)
        try:
            check_position(gps.lat, gps.lon)
        except ValueError as exc:
            found.unusable.append(SourceProblem(None, f"{path}: {exc}; frames are named @UTC@lon@lat@"))
            continue
        # the position is in the name: the file's key in the provenance record holds it
        item = photo_item(found, path, gps, None, rule, None, (HEADING_DEG, HEADING_FROM), None, None,
                          taken=_taken(utc))
        if item is not None:
            items.append(item)
    add_items(found, items, src, opts)
    for path in files:
        if path not in maps and path not in frames:
            unused(found, None, path, "not an AerialVL map (@name@..@.tif), VPR tile (@name@..@.png) or "
                   "frame (@UTC@lon@lat@.png)")
    return found
