"""Several orthophoto tiles of one area read as one orthophoto (UAV-VisLoc's area 09 is four).

The mosaic is a *virtual* grid of degrees over the union of the tiles' rectangles, at the finest
tile's pixel size along each axis. Its windowed reads read, from each tile the window overlaps,
only the tile window that the requested pixels need (through the tile's own ``read_strip``, so
a tile is never read whole), and resample it bilinearly at the position of each virtual pixel's
centre. Tiles of the same pixel size that abut on the pixel grid (the usual case: one image cut
into tiles) land exactly on virtual pixels, so their pixels are copied unchanged.

- **Mixed ground resolutions** are resampled to the finest (bilinearly: a coarser tile is
  enlarged, and holds no more detail than it had).
- **Overlaps**: a virtual pixel under several tiles takes the finest tile's pixel; among tiles of
  the same pixel size, the last by file name (then path). Deterministic, whatever the window.
- **Gaps**: a virtual pixel whose centre lies under no tile holds no imagery (it reads black).
  A UAV position under no tile lies outside the mosaic (:meth:`contains`), as elsewhere; a UAV
  item any of whose views could reach a gap is skipped and reported by the layout readers
  (:meth:`gap_in`, :func:`ul14tools.layouts.common.add_items`), never built on the black.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..geo import Corners
from .orthophoto import AS_UINT8, Orthophoto

# cv2.remap's bilinear weights have 1/32 pixel steps: positions are rounded to them first, so a
# pixel comes out the same whatever window asked for it.
_SUBPIXEL = 32
_BLOCK_ROWS, _BLOCK_COLS = 256, 1024  # the block a caller's strips are cut to (tile size)


@dataclass(frozen=True)
class MosaicOrthophoto(Orthophoto):
    """An :class:`Orthophoto` over ``tiles`` (each an Orthophoto with its own corners).
    ``path`` is the first tile's (messages), ``corners_from`` the table of the tiles' corners,
    ``corner_rows`` each tile's (name, corners) as that table gives them (provenance)."""

    tiles: tuple[Orthophoto, ...] = ()
    corner_rows: tuple[tuple[str, Corners], ...] = ()
    paint_order: tuple[int, ...] = ()  # indices of ``tiles``, the last drawn wins an overlap

    @property
    def source_files(self) -> tuple:
        return tuple(t.path for t in self.tiles)

    def contains(self, lat: float, lon: float) -> bool:
        return any(t.contains(lat, lon) for t in self.tiles)

    def read_strip(self, row0: int, row1: int, col0: int, col1: int) -> np.ndarray:
        out = np.zeros((row1 - row0, col1 - col0, 3), np.uint8)
        lat, lon = self._centres(row0, row1, col0, col1)
        for tile in (self.tiles[i] for i in self.paint_order or range(len(self.tiles))):
            t = tile.corners
            rows, cols = _under(tile, lat, lon)
            if not len(rows) or not len(cols):
                continue
            # tile positions, pixel centres at integers (cv2's convention); separable: both grids
            # are linear in latitude and longitude
            y = (t.tl_lat - lat[rows]) / ((t.tl_lat - t.br_lat) / tile.height) - 0.5
            x = (lon[cols] - t.tl_lon) / ((t.br_lon - t.tl_lon) / tile.width) - 0.5
            y, x = np.round(y * _SUBPIXEL) / _SUBPIXEL, np.round(x * _SUBPIXEL) / _SUBPIXEL
            y0, y1 = max(int(np.floor(y.min())), 0), min(int(np.floor(y.max())) + 2, tile.height)
            x0, x1 = max(int(np.floor(x.min())), 0), min(int(np.floor(x.max())) + 2, tile.width)
            window = tile.read_strip(y0, y1, x0, x1)
            mx = np.broadcast_to((x - x0)[None, :], (len(rows), len(cols))).astype(np.float32)
            my = np.broadcast_to((y - y0)[:, None], (len(rows), len(cols))).astype(np.float32)
            part = cv2.remap(window, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] = part
        return out

    def _centres(self, row0: int, row1: int, col0: int, col1: int):
        """Latitudes and longitudes of the virtual pixel centres of the window."""
        c = self.corners
        d_lat = (c.tl_lat - c.br_lat) / self.height
        d_lon = (c.br_lon - c.tl_lon) / self.width
        return (c.tl_lat - (np.arange(row0, row1) + 0.5) * d_lat,
                c.tl_lon + (np.arange(col0, col1) + 0.5) * d_lon)

    def gap_in(self, row0: int, row1: int, col0: int, col1: int) -> tuple[float, float] | None:
        """(lat, lon) of a virtual pixel in [row0, row1) x [col0, col1) (clipped to the mosaic)
        whose centre lies under no tile, None when every one lies under a tile. Exact on the
        pixel grid: the tiles' row and column ranges cut the window into cells, each checked once."""
        row0, row1 = max(row0, 0), min(row1, self.height)
        col0, col1 = max(col0, 0), min(col1, self.width)
        if row0 >= row1 or col0 >= col1:
            return None
        lat, lon = self._centres(row0, row1, col0, col1)
        # the last row and column may reach past the tiles by less than a pixel (whole pixels):
        # an edge, not a gap
        south = min(t.corners.br_lat for t in self.tiles)
        east = max(t.corners.br_lon for t in self.tiles)
        lat, lon = lat[lat >= south], lon[lon < east]
        if not len(lat) or not len(lon):
            return None
        row1, col1 = row0 + len(lat), col0 + len(lon)
        spans = []
        for tile in self.tiles:
            rows, cols = _under(tile, lat, lon)
            if len(rows) and len(cols):
                spans.append((rows[0], rows[-1] + 1, cols[0], cols[-1] + 1))
        r_cuts = sorted({0, row1 - row0, *(v for s in spans for v in s[:2])})
        c_cuts = sorted({0, col1 - col0, *(v for s in spans for v in s[2:])})
        covered = np.zeros((len(r_cuts) - 1, len(c_cuts) - 1), bool)
        for r_a, r_b, c_a, c_b in spans:
            covered[r_cuts.index(r_a):r_cuts.index(r_b), c_cuts.index(c_a):c_cuts.index(c_b)] = True
        if covered.all():
            return None
        i, j = (int(v[0]) for v in np.nonzero(~covered))
        return float(lat[r_cuts[i]]), float(lon[c_cuts[j]])


def _under(tile: Orthophoto, lat: np.ndarray, lon: np.ndarray):
    """Indices of the (sorted) pixel-centre latitudes and longitudes that lie under ``tile``."""
    t = tile.corners
    return (np.nonzero((lat < t.tl_lat) & (lat >= t.br_lat))[0],
            np.nonzero((lon >= t.tl_lon) & (lon < t.br_lon))[0])


def _pixel_area(tile: Orthophoto) -> float:
    c = tile.corners
    return (c.tl_lat - c.br_lat) / tile.height * (c.br_lon - c.tl_lon) / tile.width


def open_mosaic(tiles: list[Orthophoto], place: str, year: int, corners_from=None,
                corner_rows: tuple = ()) -> MosaicOrthophoto:
    """The mosaic of ``tiles`` (sorted by file name; at least one)."""
    tiles = sorted(tiles, key=lambda t: (t.path.name, str(t.path)))
    finest = min(_pixel_area(t) for t in tiles)
    # painted coarsest first, so the finest wins an overlap; equal sizes (to 1e-6) by name
    paint = sorted(range(len(tiles)), key=lambda i: (-round(_pixel_area(tiles[i]) / finest, 6), i))
    d_lat = min((t.corners.tl_lat - t.corners.br_lat) / t.height for t in tiles)
    d_lon = min((t.corners.br_lon - t.corners.tl_lon) / t.width for t in tiles)
    north = max(t.corners.tl_lat for t in tiles)
    west = min(t.corners.tl_lon for t in tiles)
    # whole pixels: a span that is a whole number of pixels up to rounding stays that number
    height = math.ceil((north - min(t.corners.br_lat for t in tiles)) / d_lat - 1e-6)
    width = math.ceil((max(t.corners.br_lon for t in tiles) - west) / d_lon - 1e-6)
    corners = Corners(tl_lon=west, tl_lat=north, br_lon=west + width * d_lon, br_lat=north - height * d_lat)
    return MosaicOrthophoto(tiles[0].path, place, year, height, width, 3, _BLOCK_ROWS, _BLOCK_COLS,
                            corners, corners_from, AS_UINT8, tiles=tuple(tiles),
                            corner_rows=tuple(corner_rows), paint_order=tuple(paint))
