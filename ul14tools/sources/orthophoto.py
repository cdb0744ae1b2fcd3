"""Orthophotos: georeferenced, read in horizontal strips through OpenImageIO, never whole.

A strip is a run of full tile rows (or scanlines) over a column range; callers downsample each
strip as it arrives, so memory holds only the strip and what they keep of it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..geo import Corners, latlon_to_pixel, pixel_to_latlon
from . import georef
from .posinfo import POSINFO_NAME, parse_posinfo

ORTHO_SUFFIXES = (".tif", ".tiff")


@dataclass(frozen=True)
class Orthophoto:
    path: Path
    place: str
    year: int
    height: int
    width: int
    channels: int
    tile_height: int  # 0 for scanline images
    tile_width: int
    corners: Corners

    def contains(self, lat: float, lon: float) -> bool:
        c = self.corners
        return c.br_lat <= lat < c.tl_lat and c.tl_lon <= lon < c.br_lon

    def latlon_to_source_px(self, lat: float, lon: float) -> tuple[float, float]:
        """Continuous (row, col) in source pixels; (0, 0) is the top-left edge."""
        row, col = latlon_to_pixel(lat, lon, *self.corners.lat_lon(), self.height, self.width)
        return float(row), float(col)

    def source_px_to_latlon(self, row: float, col: float) -> tuple[float, float]:
        """(lat, lon) of a position in source pixels; (0, 0) is the top-left edge."""
        lat, lon = pixel_to_latlon(row, col, *self.corners.lat_lon(), self.height, self.width)
        return float(lat), float(lon)

    def read_strip(self, row0: int, row1: int, col0: int, col1: int) -> np.ndarray:
        """Pixels [row0, row1) x [col0, col1) as HxWx3 uint8 (grey is repeated, alpha dropped)."""
        inp = oiio.ImageInput.open(str(self.path))
        if inp is None:
            raise OSError(f"{self.path}: cannot open: {oiio.geterror()}")
        try:
            nch = 3 if self.channels >= 3 else 1  # grey (+ alpha): the grey channel only
            if self.tile_width:
                th, tw = self.tile_height, self.tile_width
                r0, c0 = row0 // th * th, col0 // tw * tw
                r1, c1 = min(-(-row1 // th) * th, self.height), min(-(-col1 // tw) * tw, self.width)
                data = inp.read_tiles(0, 0, c0, c1, r0, r1, 0, 1, 0, nch, oiio.UINT8)
                offset_r, offset_c = row0 - r0, col0 - c0
            else:
                data = inp.read_scanlines(0, 0, row0, row1, 0, 0, nch, oiio.UINT8)
                offset_r, offset_c = 0, col0
            if data is None:
                raise OSError(f"{self.path}: read failed: {inp.geterror()}")
        finally:
            inp.close()
        data = data[offset_r:offset_r + (row1 - row0), offset_c:offset_c + (col1 - col0)]
        if nch == 1:
            data = np.repeat(data, 3, axis=2)
        return np.ascontiguousarray(data)

    def read(self) -> np.ndarray:
        """The whole image (for small orthophotos and tests only)."""
        return self.read_strip(0, self.height, 0, self.width)


def open_orthophoto(path: Path, place: str, year: int, corners: Corners | None) -> Orthophoto:
    """Read the header; corners come from the argument, else a world file, else GeoTIFF tags."""
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"{path}: cannot read orthophoto: {oiio.geterror() or 'unknown format'}")
    spec = inp.spec()
    inp.close()
    h, w = int(spec.height), int(spec.width)
    if corners is None:
        world = georef.world_file_for(path)
        if world is not None:
            corners = georef.corners_from_world_file(world, h, w)
        else:
            corners = georef.corners_from_geotiff(path, h, w)
    if corners is None:
        raise georef.GeorefError(f"{path}: no corners: not in {POSINFO_NAME}, no world file, "
                                 "no GeoTIFF tags")
    return Orthophoto(path, place, year, h, w, int(spec.nchannels), int(spec.tile_height),
                      int(spec.tile_width), corners)


def find_orthophotos(satellite_dir: Path, problems: list[str]) -> list[Orthophoto]:
    """``<satellite_dir>/<year>/<place>.tif`` with ``PosInfo.txt`` beside them."""
    found = []
    satellite_dir = Path(satellite_dir)
    if not satellite_dir.is_dir():
        problems.append(f"{satellite_dir}: no satellite folder")
        return found
    for year_dir in sorted(p for p in satellite_dir.iterdir() if p.is_dir()):
        if not year_dir.name.isdigit():
            problems.append(f"{year_dir}: imagery folders are named by year (e.g. 2019)")
            continue
        posinfo_path = year_dir / POSINFO_NAME
        corners = parse_posinfo(posinfo_path, problems) if posinfo_path.is_file() else {}
        for path in sorted(p for p in year_dir.iterdir() if p.suffix.lower() in ORTHO_SUFFIXES):
            try:
                found.append(open_orthophoto(path, path.stem, int(year_dir.name),
                                             corners.get(path.stem)))
            except (OSError, ValueError) as exc:
                problems.append(str(exc))
    return found


def write_tiled_tiff(path: Path, image: np.ndarray, tile: int = 256, compression: str = "zip",
                     date_time: str | None = None) -> None:
    """Write an RGB uint8 array as a tiled TIFF (to a temporary name, then renamed).

    ``date_time`` ("YYYY:MM:DD HH:MM:SS") is stored as the TIFF DateTime; without it the writer
    stamps the current time and two writes of the same pixels differ."""
    from .oiio_write import write_image

    h, w = image.shape[:2]
    spec = oiio.ImageSpec(w, h, image.shape[2], oiio.UINT8)
    spec.tile_width = spec.tile_height = tile
    spec.attribute("compression", compression)
    if date_time is not None:
        spec.attribute("DateTime", date_time)
    write_image(path, image, spec, "x.tif")


def source_rows_per_strip(ortho: Orthophoto, factor: int) -> int:
    """Strip height: whole tile rows and a multiple of the downsampling factor."""
    base = ortho.tile_height or 64
    return base * factor // math.gcd(base, factor)
