"""Tiny fake UL14 test splits with exactly known ground truth, for tests, demos and benchmarks.

The images are flat noise (scoring only needs their size); what matters is that labels, corners
and UAV positions agree the way a correct builder makes them, or disagree the way the authors'
published generator does (``swap_offsets=True``: row offset applied to longitude and column
offset to latitude).
"""
from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from . import atomic, geo
from .bounds import SEED, Range
from .constants import SYNTH_PLACES, UL14_HEIGHTS, UL14_MAP_SIZES
from .crop import nearest_label
from .layout import Query, SatelliteView, TestSplit, write_query_json
from .manifest import write_manifest
from .outputs import Output, check_outputs

#: The places of a fixture: the first four synthetic places (a UL14-sized fixture uses all four).
DEFAULT_PLACES = SYNTH_PLACES[:4]
METRES_PER_SOURCE_PX = 0.26  # UL14 orthophotos at half resolution
_DEG_PER_M_LAT = 180.0 / (math.pi * geo.UL14_EARTH_RADIUS_M)
#: What a fixture may be asked for: UL14 has about 200 queries per place and height, and its
#: views are stored at 400 or 768 px (4096 px of noise is 48 MiB a view).
QUERIES = Range(1, 10_000)
IMAGE_SIZE = Range(8, 4096)


@dataclass(frozen=True)
class FixtureSpec:
    queries_per_group: int = 2  # per place and UAV height
    places: tuple = DEFAULT_PLACES[:2]
    heights: tuple = UL14_HEIGHTS
    map_sizes: tuple = UL14_MAP_SIZES
    image_size: int = 64
    cover_rate: float = 0.9
    swap_offsets: bool = False
    #: Where the UAV sits relative to its label: 0.0 at the pixel index (the UL14 convention),
    #: 0.5 at the pixel centre.
    label_offset: float = 0.0
    write_manifest: bool = True


def _jpeg(rng: np.random.Generator, size: int) -> bytes:
    img = rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
    assert ok
    return buf.tobytes()


def _view(rng, name, query_dir, uav_lat, uav_lon, map_size, spec) -> SatelliteView:
    """A view whose crop centre is drawn within the cover rate, as the UL14 generator does.

    The crop is then shifted by under a pixel so that the integer label, mapped through the
    corners with ``spec.label_offset``, lands exactly on the UAV: fixtures are exactly consistent.
    """
    s = spec.image_size
    half = spec.cover_rate / 2 * map_size
    d_row, d_col = rng.uniform(-half, half, size=2)  # crop centre minus UAV, source px
    scale = map_size / s  # source px per output px
    label_row = nearest_label((map_size / 2 - d_row) / scale - spec.label_offset, s)
    label_col = nearest_label((map_size / 2 - d_col) / scale - spec.label_offset, s)
    # UAV position inside the crop, in source px from the crop's top-left corner.
    uav_row_src = (label_row + spec.label_offset) * scale
    uav_col_src = (label_col + spec.label_offset) * scale
    m_lat = _DEG_PER_M_LAT * METRES_PER_SOURCE_PX
    m_lon = m_lat / math.cos(math.radians(uav_lat))
    row_off, col_off = (uav_col_src, uav_row_src) if spec.swap_offsets else (uav_row_src, uav_col_src)
    tl_lat = uav_lat + row_off * m_lat
    tl_lon = uav_lon - col_off * m_lon
    corners = geo.Corners(tl_lon=tl_lon, tl_lat=tl_lat,
                          br_lon=tl_lon + map_size * m_lon, br_lat=tl_lat - map_size * m_lat)
    centre_minus_uav = (map_size / 2 - uav_row_src, map_size / 2 - uav_col_src)
    return SatelliteView(name, query_dir, s, s, label_row, label_col, corners, float(map_size),
                         (centre_minus_uav[0] / map_size * 2, centre_minus_uav[1] / map_size * 2))


def make_test_split(dest: str | Path, seed: int = 0, spec: FixtureSpec = FixtureSpec()) -> TestSplit:
    """Write a fake test split under ``dest`` (which must not exist yet) and return it."""
    for flag, value, bound in (("--seed", seed, SEED), ("--queries", spec.queries_per_group, QUERIES),
                               ("--image-size", spec.image_size, IMAGE_SIZE)):
        if (problem := bound.problem(value)) is not None:
            raise ValueError(f"{flag} {value}: {problem}")
    dest = Path(dest)
    if dest.exists():
        raise FileExistsError(f"{dest}: already exists; refusing to overwrite")
    check_outputs([Output(dest, "DEST", folder=True)])  # never inside a split or a source tree
    rng = np.random.default_rng(seed)
    sat_bytes = [_jpeg(rng, spec.image_size) for _ in range(4)]
    uav_bytes = _jpeg(rng, 32)
    tmp = atomic.staging_dir(dest)
    try:
        queries = _write_queries(tmp, dest, rng, spec, sat_bytes, uav_bytes)
        try:
            atomic.rename_new(tmp, dest)
        except FileExistsError:  # something took the name since the check above
            raise FileExistsError(f"{dest}: made by another command meanwhile; refusing to overwrite") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        atomic.release(tmp)
    split = TestSplit(dest, tuple(queries))
    if spec.write_manifest:
        write_manifest(split)
    return split


def _write_queries(tmp: Path, dest: Path, rng, spec: FixtureSpec, sat_bytes, uav_bytes) -> list[Query]:
    queries = []
    for place, lat0, lon0 in spec.places:
        for height in spec.heights:
            for index in range(spec.queries_per_group):
                name = f"{place}_{height}_{index}"
                folder = tmp / name
                (folder / "UAV").mkdir(parents=True)
                (folder / "Satellite").mkdir()
                (folder / "UAV" / "0.JPG").write_bytes(uav_bytes)
                # UAV within about 300 m of the place centre.
                lat = lat0 + rng.uniform(-1, 1) * 300 * _DEG_PER_M_LAT
                lon = lon0 + rng.uniform(-1, 1) * 300 * _DEG_PER_M_LAT / math.cos(math.radians(lat0))
                views = []
                for i, m in enumerate(spec.map_sizes):
                    vname = f"{i}.jpg"
                    (folder / "Satellite" / vname).write_bytes(sat_bytes[i % len(sat_bytes)])
                    views.append(_view(rng, vname, dest / name, lat, lon, m, spec))
                query = Query(name, place, height, index, dest / name / "UAV" / "0.JPG",
                              lat, lon, tuple(views))
                write_query_json(folder, query)
                queries.append(query)
    return queries


def write_predictions_csv(path: str | Path, split: TestSplit, rows, cols) -> None:
    """Write a pixel submission of one (row, col) per view of ``split``, in its order (through
    :func:`ul14tools.scoring.submission.write_predictions_csv`)."""
    # imported here: making splits is the data-set stage and needs nothing of scoring
    from .scoring.submission import write_predictions_csv as write_rows

    keys = [(q.name, v.name) for q in split.queries for v in q.views]
    write_rows(path, ((q, s, r, c) for (q, s), r, c in zip(keys, rows, cols, strict=True)))
