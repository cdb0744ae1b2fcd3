"""``ul14 synth``: a synthetic source tree in the layout the builder reads.

    SRC/satellite/<year>/<place>.tif + PosInfo.txt   campus orthophotos, 0.13 m per pixel
    SRC/uav/<place>/<height>/<index>.JPG              UAV photos with EXIF GPS and altitude
    SRC/flights/<place>.mcap                          the same frames with GNSS fixes
    SRC/synth.json                                    the ground truth of every shot

UAV photos are rendered from the campus as it is on the day of the flight (a year after the
newest imagery), so no satellite view is an exact copy of what the UAV saw. The UAV hovers for two seconds at each shot while its GNSS receiver reports at 1 Hz, half a
second off the camera's clock, so that positions from the flight log need interpolation and
still come out exact.

Realism (issue 20) comes in factors, each on its own for ablations (``SynthSpec.factors``):
``offnadir`` (each imagery year seen by a satellite 0-25 degrees off nadir, towards an azimuth
drawn from the seed, georeferenced at ground level: offnadir.py), ``relief`` (UAV photos cast
through a pinhole camera over the height field: uavview.py), ``facades`` (walls with windows
wherever a view shows them; needs offnadir or relief) and ``distortion`` (a Brown-Conrady lens
k1, k2 drawn from the seed). The presets: ``flat`` (none, today's bytes exactly) and ``ul14``
(all four). What a factor draws comes from its own generator, ``[seed, REALISM_STREAM]``, so
that the layout, the shots and every photo's imperfections stay those of the flat preset, and
every preset draws the same view angles and lens (an ablation changes only what it switches
off). ``synth.json`` records the factors and the drawn values, except for flat, whose file stays
byte for byte what it was.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geographiclib.geodesic import Geodesic

from .. import atomic
from ..bounds import SEED, Range
from ..constants import SYNTH_PLACE_COUNT, SYNTH_PLACES, SYNTH_QUERIES, SYNTH_WORLD_PX, UL14_HEIGHTS
from ..geo import Corners, pixel_to_latlon
from ..outputs import Output, check_outputs
from ..sources.exif import GpsFix, write_jpeg
from ..sources.flightlog import START_NS, write_flight
from ..sources.orthophoto import write_tiled_tiff
from ..sources.posinfo import write_posinfo
from .camera import draw_effects, draw_shots, render_uav_view
from .offnadir import off_nadir
from .uavview import Lens, render_uav_photo
from .world import METRES_PER_PX, WorldSpec, build_world
from .world.heights import height_field

PLACES = SYNTH_PLACES  # (name, lat, lon) of each place, in the order --places counts them
FRAME_PERIOD_NS = 6_000_000_000
UAV_SIZE = Range(32, 4096)  # side of the rendered UAV photos


#: the realism factors (module docstring), in the order they are recorded
FACTORS = ("offnadir", "relief", "facades", "distortion")
REALISM = {"flat": (), "ul14": FACTORS}
#: the seed's generator stream of the realism draws: [seed, REALISM_STREAM]
REALISM_STREAM = 20
SATELLITE_VIEW_DEG = (0.0, 25.0)   # the range of a year's view angle off nadir
LENS_K1, LENS_K2 = (-0.14, -0.08), (0.0, 0.03)  # barrel: 81-86 degrees diagonal at 60 across
UAV_FOV_DEG = 60.0


@dataclass(frozen=True)
class SynthSpec:
    places: int = 2
    queries: int = 3  # UAV images per place and height
    world_px: int = 3000
    years: tuple[int, ...] = (2019, 2022)
    uav_size: int = 512
    factors: tuple[str, ...] = ()  # realism factors (FACTORS); () is the flat preset

    @property
    def realism(self) -> str:
        """The preset these factors are (``flat``, ``ul14``), else ``custom``."""
        return next((name for name, f in REALISM.items() if set(f) == set(self.factors)), "custom")


def parse_factors(text: str) -> tuple[str, ...]:
    """``"relief,facades"`` -> the factors in FACTORS' order; a preset's name gives its factors.
    Unknown names, or facades with nothing that shows a wall: ValueError, one line."""
    if text.strip() in REALISM:
        return REALISM[text.strip()]
    return check_factors([t.strip() for t in text.split(",") if t.strip()])


def check_factors(factors) -> tuple[str, ...]:
    """The factors in FACTORS' order, checked (ValueError, one line)."""
    unknown = [f for f in factors if f not in FACTORS]
    if unknown:
        raise ValueError(f"unknown realism factor {unknown[0]!r}: give some of {', '.join(FACTORS)} "
                         f"(or a preset: {', '.join(REALISM)})")
    if "facades" in factors and not {"offnadir", "relief"} & set(factors):
        raise ValueError("realism factor facades needs offnadir or relief: nothing else shows a wall")
    return tuple(f for f in FACTORS if f in set(factors))


def realism_draws(seed: int, spec: SynthSpec) -> dict:
    """What the realism factors draw, whichever are on (so that ablations share them): the UAV
    lens, then per place and imagery year the satellite's view angle and azimuth."""
    rng = np.random.default_rng([seed, REALISM_STREAM])
    lens = Lens(float(rng.uniform(*LENS_K1)), float(rng.uniform(*LENS_K2)))
    views = {place: {year: (float(rng.uniform(*SATELLITE_VIEW_DEG)), float(rng.uniform(0.0, 360.0)))
                     for year in spec.years} for place, _, _ in PLACES[: spec.places]}
    return {"lens": lens, "satellite_views": views}


def corners_around(lat: float, lon: float, size_px: int, m_per_px: float = METRES_PER_PX) -> Corners:
    """Corners of a square image of ``size_px`` pixels centred on (lat, lon), on WGS84."""
    half = size_px * m_per_px / 2
    geod = Geodesic.WGS84
    north = geod.Direct(lat, lon, 0.0, half)["lat2"]
    south = geod.Direct(lat, lon, 180.0, half)["lat2"]
    east = geod.Direct(lat, lon, 90.0, half)["lon2"]
    west = geod.Direct(lat, lon, 270.0, half)["lon2"]
    return Corners(tl_lon=west, tl_lat=north, br_lon=east, br_lat=south)


def _shot_latlon(c: Corners, size: int, row: float, col: float) -> tuple[float, float]:
    """A shot's centre, in cv2 pixel-centre coordinates (pixel i spans [i - 0.5, i + 0.5)), in
    degrees."""
    lat, lon = pixel_to_latlon(row, col, *c.lat_lon(), size, size, offset=0.5)
    return float(lat), float(lon)


def write_synth_sources(dest: str | Path, seed: int, spec: SynthSpec = SynthSpec(), progress=None) -> dict:
    """Write the source tree under ``dest`` (which must not exist); returns its ground truth."""
    dest = Path(dest)
    if dest.exists():
        raise FileExistsError(f"{dest}: already exists; refusing to overwrite")
    check_outputs([Output(dest, "SRC", folder=True)])  # never inside a split or a source tree
    for flag, value, bound in (("--seed", seed, SEED), ("--places", spec.places, SYNTH_PLACE_COUNT),
                               ("--queries", spec.queries, SYNTH_QUERIES),
                               ("--world-px", spec.world_px, SYNTH_WORLD_PX), ("uav_size", spec.uav_size, UAV_SIZE)):
        if (problem := bound.problem(value)) is not None:
            raise ValueError(f"{flag} {value}: {problem}")
    check_factors(spec.factors)
    tmp = atomic.staging_dir(dest)
    try:
        truth = _write(tmp, seed, spec, progress)
        atomic.write_text(tmp / "synth.json", json.dumps(truth, indent=1) + "\n")
        try:
            atomic.rename_new(tmp, dest)
        except FileExistsError:  # something took the name since the check above
            raise FileExistsError(f"{dest}: made by another command meanwhile; refusing to overwrite") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        atomic.release(tmp)
    return truth


def _write(root: Path, seed: int, spec: SynthSpec, progress) -> dict:
    truth = {"seed": seed, "metres_per_px": METRES_PER_PX, "years": list(spec.years)}
    factors = check_factors(spec.factors)
    draws = realism_draws(seed, spec) if factors else None
    if factors:  # flat records nothing: its synth.json keeps its bytes
        realism = truth["realism"] = {"preset": spec.realism, "factors": list(factors),
                                      "uav_fov_deg": UAV_FOV_DEG}
        if "distortion" in factors:
            realism["lens"] = {"k1": draws["lens"].k1, "k2": draws["lens"].k2}
        if "offnadir" in factors:
            realism["satellite_views"] = {
                place: {str(year): {"view_deg": v, "azimuth_deg": a} for year, (v, a) in years.items()}
                for place, years in draws["satellite_views"].items()}
    truth.update(places={}, shots=[])
    posinfo = {year: {} for year in spec.years}
    for k, (place, lat0, lon0) in enumerate(PLACES[: spec.places]):
        rng = np.random.default_rng([seed, k])
        # One more "year" is rendered for the UAV flights and never published as satellite
        # imagery: no test view then shares the photos' cars, shadows or season exactly.
        flight_year = max(spec.years) + 1
        layout, worlds = build_world(int(rng.integers(2**31)), WorldSpec(spec.world_px, (*spec.years, flight_year)))
        ground = worlds.pop(flight_year)
        relief = None
        if "relief" in factors:  # the campus as it stands on the flight's day (its year index)
            relief = height_field(layout, len(spec.years), kinds=True)
        corners = corners_around(lat0, lon0, spec.world_px)
        truth["places"][place] = {"tl_lat": corners.tl_lat, "tl_lon": corners.tl_lon,
                                  "br_lat": corners.br_lat, "br_lon": corners.br_lon,
                                  "size_px": spec.world_px}
        for year, image in worlds.items():
            if "offnadir" in factors:
                view_deg, azimuth_deg = draws["satellite_views"][place][year]
                # the campus as the render drew it that year: its index among the sorted years
                heights, kind = height_field(layout, sorted(spec.years).index(year), kinds=True)
                image = off_nadir(image, heights, view_deg, azimuth_deg, kind, facades="facades" in factors)
            write_tiled_tiff(root / "satellite" / str(year) / f"{place}.tif", image,
                             date_time=f"{year}:06:01 12:00:00")  # the imagery year, reproducibly
            posinfo[year][place] = corners
        shots = draw_shots(rng, spec.world_px, altitudes=UL14_HEIGHTS, per_altitude=spec.queries,
                           margin_px=spec.world_px // 4)  # the UAV flies over the campus centre
        frames, fixes = [], []
        counters = {h: 0 for h in UL14_HEIGHTS}
        t = START_NS
        for shot in shots:
            height = int(round(shot.altitude_m))
            index = counters[height]
            counters[height] += 1
            lat, lon = _shot_latlon(corners, spec.world_px, shot.centre_row, shot.centre_col)
            if relief is None and "distortion" not in factors:
                photo = render_uav_view(ground, shot, rng, out_size=spec.uav_size, fov_deg=UAV_FOV_DEG)
            else:  # the same draws from rng as render_uav_view: the effects, then the noise
                photo = render_uav_photo(
                    ground, shot, draw_effects(rng), rng, out_size=spec.uav_size, fov_deg=UAV_FOV_DEG,
                    heights=None if relief is None else relief[0], kind=None if relief is None else relief[1],
                    lens=draws["lens"] if "distortion" in factors else Lens(), facades="facades" in factors)
            path = root / "uav" / place / str(height) / f"{index}.JPG"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_jpeg(path, photo, GpsFix(lat, lon, float(shot.altitude_m)))
            frames.append((t, path.read_bytes()))
            for dt in (-1_500_000_000, -500_000_000, 500_000_000, 1_500_000_000):
                fixes.append((t + dt, lat, lon, float(shot.altitude_m)))  # hovering
            truth["shots"].append({"place": place, "height": height, "index": index,
                                   "lat": lat, "lon": lon, "altitude_m": shot.altitude_m,
                                   "heading_deg": shot.heading_deg, "row_px": shot.centre_row,
                                   "col_px": shot.centre_col, "time_ns": t})
            t += FRAME_PERIOD_NS
        write_flight(root / "flights" / f"{place}.mcap", frames, fixes)
        if progress is not None:
            progress(place)
    for year, entries in posinfo.items():
        write_posinfo(root / "satellite" / str(year) / "PosInfo.txt", entries)
    return truth
