"""What a source tree holds: orthophotos with corners, and UAV images with positions.

    SRC/satellite/<year>/<place>.tif     orthophotos (tiled TIFF), PosInfo.txt beside them
    SRC/uav/<place>/<height>/<index>.JPG UAV images with EXIF GPS   (--uav-source exif)
    SRC/flights/<place>.mcap             frames + GNSS fixes        (--uav-source mcap)
    a CSV of image,lat,lon[,altitude]                               (--uav-source csv)

Every problem is recorded against the item it concerns; the item is skipped.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..sources.exif import GpsFix, read_gps
from ..sources.flightlog import read_flight
from ..sources.orthophoto import Orthophoto, find_orthophotos
from ..sources.positions import read_positions_csv

UAV_SUFFIXES = (".jpg", ".jpeg")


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


def _height_from(folder_name: str, gps: GpsFix) -> int | None:
    if folder_name.isdigit():
        return int(folder_name)
    if gps.altitude_m is not None:
        return int(round(gps.altitude_m / 10.0) * 10)
    return None


def _uav_images(src: Path, problems: list[str]) -> list[Path]:
    root = src / "uav"
    if not root.is_dir():
        problems.append(f"{root}: no UAV image folder")
        return []
    return sorted(p for p in root.rglob("*") if p.suffix.lower() in UAV_SUFFIXES and p.is_file())


def _from_images(paths, fixes: dict[Path, GpsFix] | None, src: Path, problems) -> list[UavItem]:
    items = []
    for path in paths:
        try:
            gps = fixes.get(path.resolve()) if fixes is not None else read_gps(path)
        except (OSError, ValueError) as exc:
            problems.append(f"{exc}; skipped")
            continue
        if gps is None:
            problems.append(f"{path}: no position in the positions file; skipped")
            continue
        rel = path.relative_to(src / "uav").parts
        height = _height_from(path.parent.name, gps)
        if height is None:
            problems.append(f"{path}: no UAV height (folder name or GPS altitude); skipped")
            continue
        if not path.stem.isdigit():
            problems.append(f"{path}: UAV image names are their index (e.g. 3.JPG); skipped")
            continue
        items.append(UavItem(str(path), rel[0] if len(rel) > 1 else None, height,
                             int(path.stem), gps, image_path=path))
    return items


def _from_flights(src: Path, problems) -> list[UavItem]:
    root = src / "flights"
    logs = sorted(root.glob("*.mcap")) if root.is_dir() else []
    if not logs:
        problems.append(f"{root}: no MCAP flight logs")
    items = []
    for log in logs:
        counters: dict[int, int] = {}
        for frame in read_flight(log, problems):
            gps = GpsFix(frame.lat, frame.lon, frame.altitude_m)
            height = _height_from("", gps)
            index = counters.get(height, 0)
            counters[height] = index + 1
            items.append(UavItem(f"{log}@{frame.time_ns}", log.stem, height, index, gps,
                                 image_bytes=frame.jpeg))
    return items


def discover(src: Path, uav_source: str, positions_csv: str | None,
             problems: list[str]) -> tuple[list[Orthophoto], list[UavItem]]:
    src = Path(src)
    orthos = find_orthophotos(src / "satellite", problems)
    if uav_source == "exif":
        items = _from_images(_uav_images(src, problems), None, src, problems)
    elif uav_source == "csv":
        fixes = read_positions_csv(Path(positions_csv), problems)
        items = _from_images(_uav_images(src, problems), fixes, src, problems)
    else:
        items = _from_flights(src, problems)
    return orthos, items
