"""Where an orthophoto lies: corners from PosInfo.txt, a world file or GeoTIFF tags.

Corners are the outer edges of the image (top-left of the first pixel, bottom-right of the last),
in degrees of WGS84 longitude and latitude.
"""
from __future__ import annotations

from pathlib import Path

from ..geo import Corners

WORLD_FILE_SUFFIXES = (".tfw", ".tifw", ".wld")
_TAG_PIXEL_SCALE, _TAG_TIEPOINT, _TAG_GEOKEYS = 33550, 33922, 34735
_GEOKEY_MODEL_TYPE, _MODEL_TYPE_GEOGRAPHIC = 1024, 2
_GEOKEY_RASTER_TYPE, _RASTER_PIXEL_IS_POINT = 1025, 2


class GeorefError(ValueError):
    pass


def world_file_for(image: Path) -> Path | None:
    for suffix in WORLD_FILE_SUFFIXES:
        candidate = image.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None


def corners_from_world_file(path: Path, height: int, width: int) -> Corners:
    """A world file holds six numbers: x pixel size, two rotations, y pixel size (negative),
    and the x, y of the CENTRE of the top-left pixel."""
    try:
        values = [float(v) for v in Path(path).read_text(encoding="utf-8").split()]
    except (OSError, ValueError) as exc:
        raise GeorefError(f"{path}: not a world file: {exc}") from None
    if len(values) != 6:
        raise GeorefError(f"{path}: a world file has 6 numbers, found {len(values)}")
    a, d, b, e, c, f = values
    if d != 0 or b != 0:
        raise GeorefError(f"{path}: rotated world files are not supported")
    if not (a > 0 and e < 0):
        raise GeorefError(f"{path}: expected a positive x and a negative y pixel size")
    tl_lon, tl_lat = c - a / 2, f - e / 2
    return Corners(tl_lon=tl_lon, tl_lat=tl_lat, br_lon=tl_lon + a * width, br_lat=tl_lat + e * height)


def corners_from_geotiff(path: Path, height: int, width: int) -> Corners | None:
    """Corners from ModelPixelScale + ModelTiepoint tags; None when the file has neither.

    OpenImageIO does not expose these tags, so tifffile reads them (without the pixels).
    """
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            tags = tif.pages[0].tags
            scale = tags.get(_TAG_PIXEL_SCALE)
            tie = tags.get(_TAG_TIEPOINT)
            keys = tags.get(_TAG_GEOKEYS)
            scale, tie = (scale.value if scale else None), (tie.value if tie else None)
            keys = keys.value if keys else None
    except (OSError, tifffile.TiffFileError) as exc:
        raise GeorefError(f"{path}: unreadable TIFF: {exc}") from None
    if scale is None or tie is None:
        return None
    geokeys = {}
    if keys is not None and len(keys) >= 4:
        for i in range(4, len(keys) - 3, 4):
            geokeys[keys[i]] = keys[i + 3]
    if geokeys.get(_GEOKEY_MODEL_TYPE, _MODEL_TYPE_GEOGRAPHIC) != _MODEL_TYPE_GEOGRAPHIC:
        raise GeorefError(f"{path}: GeoTIFF in a projected CRS; reproject it to WGS84 degrees "
                          "(EPSG:4326) or give its corners in PosInfo.txt")
    i, j, _, x, y, _ = tie[:6]
    sx, sy = scale[0], scale[1]
    if geokeys.get(_GEOKEY_RASTER_TYPE) == _RASTER_PIXEL_IS_POINT:
        i, j = i + 0.5, j + 0.5  # the tie point names the centre of pixel (i, j)
    tl_lon, tl_lat = x - i * sx, y + j * sy
    return Corners(tl_lon=tl_lon, tl_lat=tl_lat, br_lon=tl_lon + sx * width, br_lat=tl_lat - sy * height)
