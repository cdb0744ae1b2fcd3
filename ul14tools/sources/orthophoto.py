"""Orthophotos: georeferenced, read in horizontal strips through OpenImageIO, never whole.

A strip is a run of full tile rows (or scanlines) over a column range; callers downsample each
strip as it arrives, so memory holds only the strip and what they keep of it.

Views are 8-bit. An orthophoto stored with other samples (uint16, float32, ...) is taken by
the range its colour channels actually hold, found in one streamed pass (:func:`sample_range`):
0..255 is taken as it is (rounded), floating point 0..1 is scaled by 255, and any other range
is refused, naming the file and the range (:func:`sample_rule`): a guess would silently give
white or black views.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..geo import Corners, latlon_to_pixel, pixel_to_latlon
from . import georef
from .posinfo import POSINFO_NAME, parse_posinfo

ORTHO_SUFFIXES = (".tif", ".tiff")
# How stored samples become 8-bit values (see sample_rule)
AS_UINT8 = "uint8"  # stored as 8-bit: read as they are
AS_0_255 = "0..255"  # a wider type holding 0..255: rounded to 8 bits
AS_0_1 = "0..1"  # floating point 0..1: scaled by 255
_RANGE_ROWS, _RANGE_COLS = 256, 4096  # the window of one read while a range is found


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
    corners_from: Path | None = None  # PosInfo.txt or the world file; None: the file's GeoTIFF tags
    samples: str = AS_UINT8  # AS_UINT8, AS_0_255 or AS_0_1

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
        return read_uint8(self, row0, row1, col0, col1)

    def read(self) -> np.ndarray:
        """The whole image (for small orthophotos and tests only)."""
        return self.read_strip(0, self.height, 0, self.width)


def read_uint8(raster, row0: int, row1: int, col0: int, col1: int) -> np.ndarray:
    """Pixels [row0, row1) x [col0, col1) of the stored image as HxWx3 uint8; ``raster`` is an
    :class:`Orthophoto` or anything with its ``path``, ``height``, ``width``, ``channels``,
    ``tile_height``, ``tile_width`` and ``samples`` (a projected orthophoto's stored image)."""
    inp = oiio.ImageInput.open(str(raster.path))
    if inp is None:
        raise OSError(f"{raster.path}: cannot open: {oiio.geterror()}")
    try:
        fmt = oiio.UINT8 if raster.samples == AS_UINT8 else oiio.UNKNOWN  # UNKNOWN: as stored
        data, offset_r, offset_c = _read_window(inp, raster, row0, row1, col0, col1, fmt)
        if data is None:
            raise OSError(f"{raster.path}: read failed: {inp.geterror()}")
    finally:
        inp.close()
    data = data[offset_r:offset_r + (row1 - row0), offset_c:offset_c + (col1 - col0)]
    if raster.samples != AS_UINT8:
        scaled = data.astype(np.float64) * (255.0 if raster.samples == AS_0_1 else 1.0)
        data = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    if data.shape[2] == 1:
        data = np.repeat(data, 3, axis=2)
    return np.ascontiguousarray(data)


def _read_window(inp, ortho, row0: int, row1: int, col0: int, col1: int, fmt):
    """(pixels of whole tiles covering the window, or its scanlines; row and column offset of
    the window in them). Colour channels only: grey (+ alpha) gives its grey channel."""
    nch = 3 if ortho.channels >= 3 else 1
    if ortho.tile_width:
        th, tw = ortho.tile_height, ortho.tile_width
        r0, c0 = row0 // th * th, col0 // tw * tw
        r1, c1 = min(-(-row1 // th) * th, ortho.height), min(-(-col1 // tw) * tw, ortho.width)
        return inp.read_tiles(0, 0, c0, c1, r0, r1, 0, 1, 0, nch, fmt), row0 - r0, col0 - c0
    return inp.read_scanlines(0, 0, row0, row1, 0, 0, nch, fmt), 0, col0


def sample_range(ortho: Orthophoto) -> tuple[float, float]:
    """(min, max) of the colour channels as stored, read once in windows of whole tiles (never
    the whole image); NaN when a sample is NaN."""
    low, high = math.inf, -math.inf
    inp = oiio.ImageInput.open(str(ortho.path))
    if inp is None:
        raise OSError(f"{ortho.path}: cannot open: {oiio.geterror()}")
    try:
        for r0 in range(0, ortho.height, _RANGE_ROWS):
            for c0 in range(0, ortho.width, _RANGE_COLS):
                r1, c1 = min(r0 + _RANGE_ROWS, ortho.height), min(c0 + _RANGE_COLS, ortho.width)
                data, _, _ = _read_window(inp, ortho, r0, r1, c0, c1, oiio.UNKNOWN)
                if data is None:
                    raise OSError(f"{ortho.path}: read failed: {inp.geterror()}")
                window_low, window_high = float(np.min(data)), float(np.max(data))
                if math.isnan(window_low) or math.isnan(window_high):
                    return math.nan, math.nan
                low, high = min(low, window_low), max(high, window_high)
    finally:
        inp.close()
    return low, high


def sample_rule(path: Path, stored: str, low: float, high: float) -> str:
    """How samples of type ``stored`` holding ``low..high`` become 8-bit values; ValueError
    naming the file and the range when no rule fits."""
    floating = stored in ("half", "float", "double")
    if 0 <= low and high <= 1 and floating:
        return AS_0_1
    if 0 <= low and high <= 255:
        return AS_0_255
    shown = "NaN" if math.isnan(low) else f"{low:g}..{high:g}"
    raise ValueError(f"{path}: {stored} samples holding {shown}: an orthophoto must hold 8-bit "
                     "values (0..255, in any sample type) or floating point 0..1; convert it "
                     "to 8 bits first (e.g. gdal_translate -ot Byte -scale MIN MAX 0 255)")


def open_orthophoto(path: Path, place: str, year: int, corners: Corners | None,
                    corners_from: Path | None = None, facts=None) -> Orthophoto:
    """Read the header; corners come from the argument (read from ``corners_from``), else a
    world file, else GeoTIFF tags. A file of other than 8-bit samples is read once to find its
    range; ``facts(path, name, compute)``, where given, remembers it between runs. A GeoTIFF in
    a UTM zone gives a :class:`~ul14tools.sources.projected.ProjectedOrthophoto`: the same
    interface over a grid of degrees resampled from it as it is read."""
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"{path}: cannot read orthophoto: {oiio.geterror() or 'unknown format'}")
    spec = inp.spec()
    inp.close()
    h, w = int(spec.height), int(spec.width)
    grid = None
    if corners is None:
        corners_from = georef.world_file_for(path)
        if corners_from is not None:
            corners = georef.corners_from_world_file(corners_from, h, w)
        else:
            found = georef.geotiff_georef(path, h, w)
            grid, corners = (found, None) if isinstance(found, georef.ProjectedGrid) else (None, found)
    if corners is None and grid is None:
        raise georef.NoGeoref(f"{path}: no corners: not in {POSINFO_NAME}, no world file, "
                                 "no GeoTIFF tags")
    stored = Orthophoto(path, place, year, h, w, int(spec.nchannels), int(spec.tile_height),
                        int(spec.tile_width), corners or Corners(0.0, 0.0, 0.0, 0.0), corners_from)
    if spec.format != oiio.UINT8:
        if facts is None:
            low, high = sample_range(stored)
        else:
            low, high = facts(path, "sample_range", lambda _: list(sample_range(stored)))
        stored = replace(stored, samples=sample_rule(path, str(spec.format), low, high))
    if grid is None:
        return stored
    from .projected import open_projected  # it builds on this module

    return open_projected(stored, grid)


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
                                             corners.get(path.stem), posinfo_path))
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


@dataclass(frozen=True)
class EastUpOrthophoto(Orthophoto):
    """An image stored with its top facing east (AerialVL's VPR map tiles), shown north-up:
    turned 90 degrees clockwise as it is read (pixel (r, c) is stored pixel (H - 1 - c, r), H
    the stored image's height, which is this one's width). ``stored`` is the image as stored;
    ``corners`` are the geographic corners (north-west, south-east)."""

    stored: Orthophoto | None = None

    def read_strip(self, row0: int, row1: int, col0: int, col1: int) -> np.ndarray:
        side = self.stored.height  # north-up columns run down the stored rows, reversed
        data = read_uint8(self.stored, side - col1, side - col0, row0, row1)
        return np.ascontiguousarray(np.rot90(data, k=-1))  # clockwise: the stored east to the right


def open_east_up(path: Path, place: str, year: int, corners: Corners, facts=None) -> EastUpOrthophoto:
    """``path`` (any format OpenImageIO reads, PNG included), its top facing east, as a north-up
    orthophoto of ``corners`` (north-west and south-east, from its name)."""
    stored = open_orthophoto(path, place, year, corners, facts=facts)
    return EastUpOrthophoto(stored.path, place, year, stored.width, stored.height, stored.channels,
                            0, 0, corners, None, stored.samples, stored=stored)
