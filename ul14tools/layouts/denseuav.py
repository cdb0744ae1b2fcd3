"""DenseUAV (Dmmm1997/DenseUAV) as published::

    SRC/Dense_GPS_ALL.txt                       lines  <path> E<lon> N<lat> <height>
    SRC/train/drone/<id>/H80.JPG, H90, H100     the drone photos (also test/query_drone/<id>/)
    SRC/train/satellite/<id>/H80.tif, H80_old   satellite tiles (also test/gallery_satellite/<id>/)
    SRC/satellite/<year>/<place>.tif            optional: larger orthophotos, as in a UL14 tree

A photo's position is its location's line of ``Dense_GPS_ALL.txt`` (W and S give negative
degrees). The data set writes one line per location, naming its H80 satellite tile by the
authors' absolute path (``/home/.../train/satellite/000001/H80.tif E120.. N30.. 95.3``, the H80
photo's GPS; its own evaluation keys the lines by the location folder): a line is read by its
location folder and file stem only, whatever its root, so the H80, H90 and H100 photos of a
location all get its line's position; a line of the same location and stem (``.../H90.JPG``)
gives a photo its own. A photo's height is the ``H80`` of its name (else the line's height,
binned like any measured one). Each location ``<id>`` is a place, ``dense<id>``, whose
orthophotos are its tiles; the data set gives no imagery years, so a ``_old`` tile gets year 1,
the others year 2 (an order, not a date). ``test/gallery_*`` repeat the locations of ``train/``
and ``test/query_*``: each copy is reported as not used.

The tiles are UAV-centred crops of 640 to 896 px and carry no georeference of their own (the
data set derives it from the UAV's GPS and a map resolution it does not publish): a tile is
read only with a world file beside it (``H80.tfw``) or GeoTIFF tags. Tiles with neither (all of
them, as published) are refused in one line naming the first and their count, with the fix; with
larger orthophotos under ``SRC/satellite/<year>/`` (and ``PosInfo.txt``) they are reported as
not used in one line instead. A tile too small for the views of the build is refused, naming
its size. DenseUAV's photos are very likely UL14's (the same counts): never train on one and test on the
other (the builder warns when splits under one DEST share photos).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..builder.sources import Discovery, SourceProblem, _orthophotos
from ..sources.exif import GpsFix
from ..sources.georef import NoGeoref
from ..sources.orthophoto import ORTHO_SUFFIXES, open_orthophoto
from .common import IMAGE_SUFFIXES, add_items, check_position, number, photo_item, unused

GPS_FILE = "Dense_GPS_ALL.txt"
DRONE_FOLDERS = ("drone", "query_drone", "gallery_drone")
SATELLITE_FOLDERS = ("satellite", "query_satellite", "gallery_satellite")  # the first read
_HEIGHT_NAME = re.compile(r"^H(\d+)$")
_TILE_NAME = re.compile(r"^H\d+(_old)?$")
LINE_FORM = "<path> E<lon> N<lat> <height>"


def place_name(location: str) -> str:
    return f"dense{location}"


def _degrees(text: str, plus: str, minus: str, what: str) -> float:
    head = text[:1].upper()
    if head not in (plus, minus):
        raise ValueError(f"{what} {text!r} does not start with {plus} or {minus}")
    value = number(text[1:], what)
    return value if head == plus else -value


@dataclass(frozen=True)
class _Line:
    no: int
    lat: float
    lon: float
    height: float | None
    named: str  # the path as the line gives it


def _key(named: str) -> tuple[str, str] | None:
    """(location, file stem) of a path as a GPS line gives it: ``/home/x/train/satellite/000001/
    H80.tif`` -> (000001, H80); None when it has no folder."""
    parts = [p for p in re.split(r"[/\\]", named) if p]
    return (parts[-2], Path(parts[-1]).stem) if len(parts) >= 2 else None


def _gps_lines(path: Path, found: Discovery) -> dict[tuple[str, str], _Line]:
    """(location, stem) -> its line. The data set's own lines name each location's H80
    satellite tile by its authors' absolute path (one line per location); a line may as well
    name a photo relative to SRC. Only the location folder and the file's stem are read."""
    out: dict[tuple[str, str], _Line] = {}
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        found.unusable.append(SourceProblem(None, f"{path}: unreadable: {exc}"))
        return out
    for no, text in enumerate(lines, 1):
        fields = text.split()
        if not fields:
            continue
        key = _key(fields[0])
        place = place_name(key[0]) if key else None
        try:
            if key is None:
                raise ValueError(f"{fields[0]!r} names no <location>/<file>")
            if len(fields) not in (3, 4):
                raise ValueError(f"{len(fields)} fields")
            first, second = fields[1], fields[2]
            if first[:1].upper() in ("N", "S") and second[:1].upper() in ("E", "W"):
                first, second = second, first  # the README's order (latitude first): the letters tell
            lon = _degrees(first, "E", "W", "longitude")
            lat = _degrees(second, "N", "S", "latitude")
            check_position(lat, lon)
            height = number(fields[3], "height") if len(fields) == 4 else None
        except ValueError as exc:
            found.unusable.append(SourceProblem(place, f"{path}: line {no}: {exc}; give {LINE_FORM}"))
            continue
        if key in out:
            found.unusable.append(SourceProblem(place, f"{path}: line {no}: {fields[0]} again (line "
                                                f"{out[key].no} gives {key[1]} of location {key[0]}); "
                                                "give one line per location and height"))
            continue
        out[key] = _Line(no, lat, lon, height, fields[0])
    return out


def _line_of(photo: Path, lines: dict[tuple[str, str], _Line],
             by_location: dict[str, list[_Line]]) -> _Line | str:
    """The line giving ``photo``'s position: the one of its location and stem (H80), else the
    location's only line (the data set gives one per location, its H80's); or why none."""
    location = photo.parent.name
    line = lines.get((location, photo.stem))
    if line is not None:
        return line
    mine = by_location.get(location, [])
    if len(mine) == 1:
        return mine[0]
    if not mine:
        return "no line of its location"
    return (f"no line for {photo.stem} of location {location}, and its location has several "
            f"(lines {', '.join(str(m.no) for m in mine)}): which holds is not told")


def _in(path: Path, src: Path, folders) -> bool:
    rel = path.relative_to(src).parts
    return len(rel) >= 3 and rel[-3] in folders


def _copies(found: Discovery, copies: set, paths: list[Path], src: Path, folders) -> list[Path]:
    """``paths`` less the copies: DenseUAV's test/gallery_* folders repeat the locations of
    train/ and test/query_* (the same files); the first by ``folders`` order is read, each copy
    reported as not used."""
    first: dict[tuple[str, str], Path] = {}
    out = []
    for path in sorted(paths, key=lambda p: (folders.index(p.relative_to(src).parts[-3]), p)):
        key = (path.parent.name, path.name.lower())
        if key in first:
            unused(found, place_name(key[0]), path, f"location {key[0]}'s {path.name} again (read from "
                   f"{first[key]}; DenseUAV's gallery repeats the train and query locations)")
            copies.add(path)
            continue
        first[key] = path
        out.append(path)
    return sorted(out)


def read(src: Path, rule, facts=None, opts=None) -> Discovery:
    found = Discovery()
    larger = (src / "satellite").is_dir() and any(p.name.isdigit() for p in (src / "satellite").iterdir())
    if larger:
        _orthophotos(src / "satellite", found, facts)  # larger orthophotos, UL14-style
    files = sorted(p for p in src.rglob("*") if p.is_file()) if src.is_dir() else []
    ul14_tree = {p for p in files if p.is_relative_to(src / "satellite") and p.parent.name.isdigit()}
    copies: set[Path] = set()
    tiles = _copies(found, copies, [p for p in files if p not in ul14_tree and p.suffix.lower() in ORTHO_SUFFIXES
                            and _in(p, src, SATELLITE_FOLDERS) and _TILE_NAME.match(p.stem)],
                    src, SATELLITE_FOLDERS)
    photos = _copies(found, copies, [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES
                             and _in(p, src, DRONE_FOLDERS)], src, DRONE_FOLDERS)
    worlds, bare = set(), []
    for tile in tiles:
        _tile(found, tile, opts, facts, worlds, bare, larger)
    _no_georeference(found, bare, src, larger, opts)
    gps_path = src / GPS_FILE
    if not gps_path.is_file():
        found.unusable.append(SourceProblem(None, f"{gps_path}: missing; DenseUAV gives each photo's "
                                            f"position there ({LINE_FORM})"))
        return found
    lines = _gps_lines(gps_path, found)
    by_location: dict[str, list[_Line]] = {}
    for (location, _), line in sorted(lines.items(), key=lambda kv: kv[1].no):
        by_location.setdefault(location, []).append(line)
    items, read_lines = [], set()
    for photo in photos:
        place = place_name(photo.parent.name)
        line = _line_of(photo, lines, by_location)
        if isinstance(line, str):
            found.unusable.append(SourceProblem(place, f"{photo}: {line} in {gps_path}; add "
                                                f"{photo.relative_to(src)} {LINE_FORM[7:]}"))
            continue
        read_lines.add(line.no)
        m = _HEIGHT_NAME.match(photo.stem)
        height = (float(m[1]), f"file name {photo.name}", False) if m else \
            None if line.height is None else (line.height, f"{gps_path}: line {line.no} (height)", True)
        item = photo_item(found, photo, GpsFix(line.lat, line.lon, None), place, rule, height, None,
                          gps_path, f"line {line.no}")
        if item is not None:
            items.append(item)
    add_items(found, items, src)
    for (location, _), line in sorted(lines.items(), key=lambda kv: kv[1].no):
        if line.no not in read_lines:  # e.g. the test/ half of the data set not downloaded
            unused(found, place_name(location), gps_path, f"line {line.no}: no photo of location "
                   f"{location} under {src} ({line.named})")
    used = set(tiles) | set(photos) | {gps_path} | worlds | ul14_tree | set(bare)
    for path in files:
        if path not in used and path not in copies:
            unused(found, None, path, "not a DenseUAV drone photo, satellite tile or " + GPS_FILE)
    return found


def _no_georeference(found: Discovery, bare: list[Path], src: Path, larger: bool, opts) -> None:
    """One line for all the tiles without a georeference of the build's places (and one for
    those of the other places), not one per tile: the real data set has none on any."""
    if not bare:
        return
    if larger:
        found.skipped.append(SourceProblem(None, (
            f"{bare[0]}: no georeference (no world file, no GeoTIFF tags), nor {len(bare) - 1} "
            f"other DenseUAV tile(s): not used; the orthophotos under {src / 'satellite'} give the views")))
        return
    covered = [t for t in bare if opts is None or opts.covers(place_name(t.parent.name))]
    others = [t for t in bare if t not in covered]
    for group in (covered, others):
        if not group:
            continue
        more = f" (and {len(group) - 1} other tile(s) of the same kind)" if len(group) > 1 else ""
        found.unusable.append(SourceProblem(place_name(group[0].parent.name), (
            f"{group[0]}: no georeference{more}: DenseUAV's satellite tiles come without world "
            f"files or GeoTIFF tags, and the data set gives each location's centre ({GPS_FILE}) "
            "but not the tiles' ground resolution, so their corners cannot be derived; give each "
            f"tile a world file in degrees ({group[0].with_suffix('.tfw').name} beside it), or a "
            f"larger orthophoto of the area as {src / 'satellite'}/<year>/<place>.tif with its "
            "corners in PosInfo.txt (the tiles are then not used)")))


def _largest_view_px(opts, ortho) -> int | None:
    """The side in source pixels of the build's largest view (test) or window (train)."""
    if opts is None:
        return None
    sizes = opts.map_sizes_px(ortho) if opts.kind == "test" else (opts.train_window_px(ortho),)
    return max(sizes) * opts.downsample


def _tile(found: Discovery, tile: Path, opts, facts, worlds: set, bare: list, larger: bool) -> None:
    place = place_name(tile.parent.name)
    year = 1 if tile.stem.endswith("_old") else 2
    try:
        ortho = open_orthophoto(tile, place, year, None, facts=facts)
    except NoGeoref:
        if not larger:  # refused, as a place of the build (not when the larger ones stand in)
            found.places.add(place)
        bare.append(tile)  # the data set as published: reported once for all (_no_georeference)
        return
    except (OSError, ValueError) as exc:
        found.places.add(place)
        found.unusable.append(SourceProblem(place, str(exc)))
        return
    found.places.add(place)
    if ortho.corners_from is not None:
        worlds.add(ortho.corners_from)
    need = _largest_view_px(opts, ortho)
    if need is not None and min(ortho.height, ortho.width) < need:
        flag = "--map-sizes" if opts.kind == "test" else "--train-window"
        found.unusable.append(SourceProblem(place, (
            f"{tile}: {ortho.width}x{ortho.height} px, smaller than the largest view of this build "
            f"({need} px: {flag} {need // opts.downsample} at --downsample {opts.downsample}); DenseUAV's "
            "tiles are UAV-centred crops: give a larger orthophoto of the area under "
            f"SRC/satellite/<year>/ (and move the tiles out), or {flag} at most "
            f"{min(ortho.height, ortho.width) // opts.downsample}")))
        return
    found.orthos.append(ortho)
