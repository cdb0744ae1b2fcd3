"""What a source tree holds: orthophotos with corners, and UAV images with positions.

    SRC/satellite/<year>/<place>.tif     orthophotos (tiled TIFF), PosInfo.txt beside them
    SRC/uav/<place>/<height>/<index>.JPG UAV images with EXIF GPS   (--uav-source exif)
    SRC/flights/<place>.mcap             frames + GNSS fixes        (--uav-source mcap)
    a CSV of image,lat,lon[,altitude]                               (--uav-source csv)

The plan of a build is a function of every source item that exists, so an item that exists but
cannot be used (an orthophoto that does not open or has no corners, a bad ``PosInfo.txt`` line,
a UAV image whose position cannot be read, a bad positions or flight-log entry) goes to
``Discovery.unusable`` with the place it belongs to, and the runner refuses to build that place.
What is read correctly but lies elsewhere (a position outside every orthophoto, a frame outside
its GNSS fixes) goes to ``Discovery.skipped``: skipped, and the plan is the same on every run.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..sources.exif import GpsFix, read_gps
from ..sources.flightlog import read_flight
from ..sources.orthophoto import ORTHO_SUFFIXES, Orthophoto, open_orthophoto
from ..sources.posinfo import POSINFO_NAME, parse_posinfo
from ..sources.positions import read_positions_csv

UAV_SUFFIXES = (".jpg", ".jpeg")
_LINE = re.compile(r": line (\d+): ")  # how parse_posinfo and read_positions_csv name a line
# read_flight's one per-frame problem that is not a defect of the log: frames before the first
# or after the last GNSS fix have no position to interpolate (a camera started before the fix).
_OUTSIDE_FIXES = "lies outside the GNSS fixes"


@dataclass(frozen=True)
class UavItem:
    """One UAV image and where it was taken."""

    origin: str  # a file, or "<log>@<time>" for a flight-log frame
    place_hint: str | None
    height: int
    index: int
    gps: GpsFix
    image_path: Path | None = None
    image_bytes: bytes | None = None

    def jpeg(self) -> bytes:
        return self.image_bytes if self.image_bytes is not None else self.image_path.read_bytes()


@dataclass(frozen=True)
class SourceProblem:
    """What is wrong with a source item (``message`` names it) and the place it belongs to;
    None where that cannot be told: it then concerns every build."""

    place: str | None
    message: str


@dataclass
class Discovery:
    orthos: list[Orthophoto] = field(default_factory=list)
    items: list[UavItem] = field(default_factory=list)
    unusable: list[SourceProblem] = field(default_factory=list)  # exist, cannot be used
    skipped: list[SourceProblem] = field(default_factory=list)  # read, lie elsewhere: skipped
    places: set[str] = field(default_factory=set)  # every place with an orthophoto file

    def of_places(self, problems: list[SourceProblem], opts) -> list[str]:
        """The messages of ``problems`` that concern the places of the build ``opts``."""
        return [p.message for p in problems if opts.covers(p.place)]


# --- orthophotos --------------------------------------------------------------------------

def _line_names(path: Path) -> list[str]:
    """The first word of each line of ``path`` (the orthophoto a PosInfo line is for)."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return []
    return [(line.split() or [""])[0] for line in lines]


def _posinfo(path: Path, found: Discovery) -> dict:
    """Corners from ``PosInfo.txt``; each bad line is an unusable entry of the place it names."""
    local: list[str] = []
    corners = parse_posinfo(path, local)
    names = _line_names(path) if local else []
    for message in local:
        m = _LINE.search(message)
        no = int(m[1]) if m else 0
        name = names[no - 1] if 0 < no <= len(names) and names[no - 1] else None
        found.unusable.append(SourceProblem(name, message))
    return corners


def _orthophotos(satellite: Path, found: Discovery) -> None:
    """``<satellite>/<year>/<place>.tif`` with ``PosInfo.txt`` beside them."""
    if not satellite.is_dir():
        found.skipped.append(SourceProblem(None, f"{satellite}: no satellite folder"))
        return
    for folder in sorted(p for p in satellite.iterdir() if p.is_dir()):
        tifs = sorted(p for p in folder.iterdir() if p.suffix.lower() in ORTHO_SUFFIXES)
        found.places.update(p.stem for p in tifs)
        if not folder.name.isdigit():
            found.unusable += [SourceProblem(p.stem, f"{p}: lies in {folder}, not in a folder named by "
                                        "its imagery year (e.g. 2019)") for p in tifs]
            continue
        posinfo = folder / POSINFO_NAME
        corners = _posinfo(posinfo, found) if posinfo.is_file() else {}
        for path in tifs:
            try:
                found.orthos.append(open_orthophoto(path, path.stem, int(folder.name),
                                                    corners.get(path.stem)))
            except (OSError, ValueError) as exc:
                found.unusable.append(SourceProblem(path.stem, str(exc)))


# --- UAV images ---------------------------------------------------------------------------

def _height_from(folder_name: str, gps: GpsFix) -> int | None:
    if folder_name.isdigit():
        return int(folder_name)
    if gps.altitude_m is not None:
        return int(round(gps.altitude_m / 10.0) * 10)
    return None


def _uav_images(src: Path, found: Discovery) -> list[Path]:
    root = src / "uav"
    if not root.is_dir():
        found.skipped.append(SourceProblem(None, f"{root}: no UAV image folder"))
        return []
    return sorted(p for p in root.rglob("*") if p.suffix.lower() in UAV_SUFFIXES and p.is_file())


def _hint(path: Path, src: Path) -> str | None:
    """The place folder of ``SRC/uav/<place>/...``, if the image lies in one."""
    rel = path.relative_to(src / "uav").parts
    return rel[0] if len(rel) > 1 else None


def place_of(hint: str | None, gps: GpsFix | None, orthos: list[Orthophoto]) -> str | None:
    """The place a UAV item belongs to: that of the orthophotos containing its position (its
    folder or log name breaks ties), else its folder or log name; as the plan assigns it."""
    if gps is not None:
        places = sorted({o.place for o in orthos if o.contains(gps.lat, gps.lon)})
        if places:
            return hint if hint in places else places[0]
    return hint


def _unusable_image(found: Discovery, path: Path, src: Path, gps: GpsFix | None, why: str) -> None:
    hint = _hint(path, src)
    place = place_of(hint if hint in found.places else None, gps, found.orthos)
    found.unusable.append(SourceProblem(place, why))


def _from_images(paths, fixes: dict[Path, GpsFix] | None, src: Path, found: Discovery) -> None:
    for path in paths:
        try:
            gps = fixes.get(path.resolve()) if fixes is not None else read_gps(path)
        except (OSError, ValueError) as exc:
            _unusable_image(found, path, src, None, str(exc))
            continue
        if gps is None:
            _unusable_image(found, path, src, None, f"{path}: no position in the positions file")
            continue
        height = _height_from(path.parent.name, gps)
        if height is None:
            _unusable_image(found, path, src, gps,
                            f"{path}: no UAV height (folder name or GPS altitude)")
            continue
        if not path.stem.isdigit():
            _unusable_image(found, path, src, gps,
                            f"{path}: UAV image names are their index (e.g. 3.JPG)")
            continue
        found.items.append(UavItem(str(path), _hint(path, src), height, int(path.stem), gps,
                                   image_path=path))


def _csv_line_images(path: Path) -> dict[int, str]:
    """Line number -> the ``image`` field of that row, as far as it can be read."""
    try:
        reader = csv.DictReader(path.read_text(encoding="utf-8-sig").splitlines())
        return {reader.line_num: row.get("image") or "" for row in reader}
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}


def _positions(path: Path, src: Path, found: Discovery) -> dict[Path, GpsFix]:
    """Positions from the CSV; a bad line is an unusable entry of the place of its image."""
    local: list[str] = []
    fixes = read_positions_csv(path, local)
    images = _csv_line_images(path) if local else {}
    uav = (src / "uav").resolve()
    for message in local:
        m = _LINE.search(message)
        image = images.get(int(m[1])) if m else None
        place = None
        if image:
            rel = (path.parent / image).resolve()
            parts = rel.relative_to(uav).parts if rel.is_relative_to(uav) else ()
            place = parts[0] if len(parts) > 1 and parts[0] in found.places else None
        found.unusable.append(SourceProblem(place, message))
    return fixes


def _from_flights(src: Path, found: Discovery) -> None:
    root = src / "flights"
    logs = sorted(root.glob("*.mcap")) if root.is_dir() else []
    if not logs:
        found.skipped.append(SourceProblem(None, f"{root}: no MCAP flight logs"))
    for log in logs:
        local: list[str] = []
        frames = read_flight(log, local)
        place = log.stem if log.stem in found.places else None
        for message in local:
            problem = SourceProblem(place, message)
            (found.skipped if _OUTSIDE_FIXES in message else found.unusable).append(problem)
        counters: dict[int, int] = {}
        for frame in frames:
            gps = GpsFix(frame.lat, frame.lon, frame.altitude_m)
            height = _height_from("", gps)
            index = counters.get(height, 0)
            counters[height] = index + 1
            found.items.append(UavItem(f"{log}@{frame.time_ns}", log.stem, height, index, gps,
                                       image_bytes=frame.jpeg))


def discover(src: Path, uav_source: str, positions_csv: str | None) -> Discovery:
    """Every orthophoto and UAV item of ``src``, the unusable ones and the skipped ones."""
    src = Path(src)
    found = Discovery()
    _orthophotos(src / "satellite", found)
    if uav_source == "exif":
        _from_images(_uav_images(src, found), None, src, found)
    elif uav_source == "csv":
        fixes = _positions(Path(positions_csv), src, found)
        _from_images(_uav_images(src, found), fixes, src, found)
    else:
        _from_flights(src, found)
    return found
