"""Where an orthophoto lies: corners from PosInfo.txt, a world file or GeoTIFF tags.

Corners are the outer edges of the image (top-left of the first pixel, bottom-right of the last),
in degrees of WGS84 longitude and latitude.
"""
from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path

from ..geo import Corners
from ..tmerc import UtmCrs, utm_crs

WORLD_FILE_SUFFIXES = (".tfw", ".tifw", ".wld")
_TAG_PIXEL_SCALE, _TAG_TIEPOINT, _TAG_TRANSFORMATION, _TAG_GEOKEYS = 33550, 33922, 34264, 34735
_GEOKEY_MODEL_TYPE, _MODEL_TYPE_PROJECTED, _MODEL_TYPE_GEOGRAPHIC = 1024, 1, 2
_GEOKEY_RASTER_TYPE, _RASTER_PIXEL_IS_POINT = 1025, 2
_GEOKEY_PROJECTED_CRS, _GEOKEY_LINEAR_UNITS = 3072, 3076
_USER_DEFINED, _UNIT_METRE = 32767, 9001


class GeorefError(ValueError):
    pass


class NoGeoref(GeorefError):
    """An image with no georeference at all (no corners given, no world file, no GeoTIFF tags)."""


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
    if not (-90 <= tl_lat + e * height and tl_lat <= 90 and -360 <= tl_lon and tl_lon + a * width <= 360):
        raise GeorefError(f"{path}: its numbers are no WGS84 degrees (a world file of a projected "
                          "image, in metres?); a world file gives degrees: remove it to read a "
                          "UTM GeoTIFF's own tags, or give the corners in PosInfo.txt")
    return Corners(tl_lon=tl_lon, tl_lat=tl_lat, br_lon=tl_lon + a * width, br_lat=tl_lat + e * height)


@dataclass(frozen=True)
class ProjectedGrid:
    """Where a GeoTIFF in a UTM zone lies: the easting and northing of the outer top-left edge of
    its first pixel and the pixel size, in metres (rows go south, columns east)."""

    crs: UtmCrs
    left: float
    top: float
    pixel_x: float
    pixel_y: float


def _reproject_hint(path: Path) -> str:
    """The one command that turns ``path`` into a GeoTIFF in WGS84 degrees, read as it is."""
    out = shlex.quote(str(path.with_name(path.stem + ".wgs84.tmp.tif")))
    return (f"reproject it to WGS84 degrees: gdalwarp -t_srs EPSG:4326 -r bilinear -co TILED=YES "
            f"{shlex.quote(str(path))} {out} && mv {out} {shlex.quote(str(path))}")


def _geokeys(values) -> dict[int, int]:
    """Key id -> value of the GeoKeyDirectory's short keys (those stored in the directory
    itself, TIFFTagLocation 0); keys held in the double or ASCII parameter tags are left out:
    none of those we read is one."""
    keys: dict[int, int] = {}
    if values is None or len(values) < 4:
        return keys
    count = int(values[3])
    for i in range(4, min(4 + 4 * count, len(values) - 3), 4):
        key, location, _, value = (int(v) for v in values[i:i + 4])
        if location == 0:
            keys[key] = value
    return keys


def geotiff_georef(path: Path, height: int, width: int) -> Corners | ProjectedGrid | None:
    """Corners (WGS84 degrees) or a UTM grid from the GeoTIFF tags (ModelPixelScale +
    ModelTiepoint, or a ModelTransformation without rotation); None when the file has neither.
    GeorefError for what cannot be read: a rotated transformation, a projected CRS other than
    a UTM zone we know, a unit other than the metre.

    OpenImageIO does not expose these tags, so tifffile reads them (without the pixels).
    """
    import tifffile

    path = Path(path)
    try:
        with tifffile.TiffFile(path) as tif:
            tags = tif.pages[0].tags
            values = {tag: (tags.get(tag).value if tags.get(tag) else None)
                      for tag in (_TAG_PIXEL_SCALE, _TAG_TIEPOINT, _TAG_TRANSFORMATION, _TAG_GEOKEYS)}
    except (OSError, tifffile.TiffFileError) as exc:
        raise GeorefError(f"{path}: unreadable TIFF: {exc}") from None
    scale, tie, matrix = values[_TAG_PIXEL_SCALE], values[_TAG_TIEPOINT], values[_TAG_TRANSFORMATION]
    geokeys = _geokeys(values[_TAG_GEOKEYS])
    if scale is not None and tie is not None:
        i, j, _, x, y, _ = (float(v) for v in tie[:6])
        sx, sy = float(scale[0]), float(scale[1])
    elif matrix is not None and len(matrix) >= 8:
        m = [float(v) for v in matrix]
        if m[1] != 0 or m[4] != 0:
            raise GeorefError(f"{path}: GeoTIFF ModelTransformation with rotation or shear, which "
                              f"is not read; {_reproject_hint(path)}")
        i, j, x, y, sx, sy = 0.0, 0.0, m[3], m[7], m[0], -m[5]
    else:
        return None
    if not (sx > 0 and sy > 0):
        raise GeorefError(f"{path}: GeoTIFF pixel size {sx:g} x {sy:g}: expected a north-up image "
                          f"(positive sizes, rows going south); {_reproject_hint(path)}")
    if geokeys.get(_GEOKEY_RASTER_TYPE) == _RASTER_PIXEL_IS_POINT:
        i, j = i + 0.5, j + 0.5  # the tie point names the centre of pixel (i, j)
    left, top = x - i * sx, y + j * sy  # the outer edge of the first pixel
    model = geokeys.get(_GEOKEY_MODEL_TYPE, _MODEL_TYPE_GEOGRAPHIC)
    if model == _MODEL_TYPE_GEOGRAPHIC:
        return Corners(tl_lon=left, tl_lat=top, br_lon=left + sx * width, br_lat=top - sy * height)
    if model != _MODEL_TYPE_PROJECTED:
        raise GeorefError(f"{path}: GeoTIFF model type {model} (neither geographic nor projected) "
                          f"is not read; {_reproject_hint(path)}")
    return ProjectedGrid(_utm_of(path, geokeys), left, top, sx, sy)



def _utm_of(path: Path, geokeys: dict[int, int]) -> UtmCrs:
    code = geokeys.get(_GEOKEY_PROJECTED_CRS)
    if code is None:
        raise GeorefError(f"{path}: GeoTIFF in a projected CRS without an EPSG code "
                          f"(no ProjectedCSTypeGeoKey); {_reproject_hint(path)}")
    if code == _USER_DEFINED:
        raise GeorefError(f"{path}: GeoTIFF in a user-defined projected CRS (ProjectedCSTypeGeoKey "
                          f"32767), which is not read; {_reproject_hint(path)}")
    crs = utm_crs(code)
    if crs is None:
        raise GeorefError(f"{path}: GeoTIFF in projected CRS EPSG:{code}, which is not read (UTM "
                          "only: EPSG:326zz/327zz, 25828-25838, 26901-26923); "
                          f"{_reproject_hint(path)}")
    unit = geokeys.get(_GEOKEY_LINEAR_UNITS, _UNIT_METRE)
    if unit != _UNIT_METRE:
        raise GeorefError(f"{path}: GeoTIFF in EPSG:{code} with linear unit {unit} "
                          f"(ProjLinearUnitsGeoKey), not the metre (9001); {_reproject_hint(path)}")
    return crs


def corners_from_geotiff(path: Path, height: int, width: int) -> Corners | None:
    """Corners in WGS84 degrees from the GeoTIFF tags; None when the file has none. A GeoTIFF
    in a UTM zone has no such corners (its grid is not one of degrees): GeorefError, naming
    :func:`geotiff_georef`, which reads it."""
    found = geotiff_georef(path, height, width)
    if isinstance(found, ProjectedGrid):
        raise GeorefError(f"{path}: GeoTIFF in projected CRS EPSG:{found.crs.epsg}: its pixels are "
                          "not a grid of degrees (open it with open_orthophoto)")
    return found
