"""Sizes in metres (``--map-sizes-m``, ``--train-window-m``): converted per orthophoto with its
ground resolution, bounded like pixel sizes, recorded, reported, and UL14's ground extents as
the derived constants."""
import json
import re
from pathlib import Path

import cv2
import pytest

from ul14tools import splitmeta
from ul14tools.builder import BuildOptions
from ul14tools.builder.metres import ground_resolution_m, to_px
from ul14tools.cli import main
from ul14tools.constants import (UL14_M_PER_PX, UL14_MAP_SIZES, UL14_MAP_SIZES_M, UL14_TRAIN_WINDOW_M,
                                 UL14_TRAIN_WINDOW_PX)
from ul14tools.geo import geodesic_m
from ul14tools.layout import read_test_split
from ul14tools.sources.orthophoto import Orthophoto, find_orthophotos, write_tiled_tiff
from ul14tools.synth.tree import SynthSpec, corners_around, write_synth_sources

WORLD_PX = 600  # 78 m at 0.13 m: 300 px of 0.26 m after --downsample 2
FINE_PX = 900  # Birch resampled to 900 px over the same corners: 0.1733 m per downsampled px
FACTS = Path(__file__).resolve().parents[2] / "shared" / "reference" / "UL14-FACTS.md"


def two_resolution_tree(src: Path) -> Path:
    """A synthetic source tree at ``src`` whose Birch orthophotos (both years) are resampled to
    a finer ground resolution, with the same corners (PosInfo.txt is kept); also used by
    tests/test_scale_units.py."""
    write_synth_sources(src, seed=4, spec=SynthSpec(places=2, queries=1, world_px=WORLD_PX, uav_size=96))
    for ortho in find_orthophotos(src / "satellite", []):
        if ortho.place == "Birch":
            fine = cv2.resize(ortho.read(), (FINE_PX, FINE_PX), interpolation=cv2.INTER_LINEAR)
            write_tiled_tiff(ortho.path, fine, date_time="2020:01:01 00:00:00")
    return src


@pytest.fixture(scope="module")
def two_resolutions(tmp_path_factory) -> Path:
    return two_resolution_tree(tmp_path_factory.mktemp("metres") / "src")


def _build(kind, src, dest, *extra):
    return main(["build", kind, str(src), str(dest), "--seed", "1", "--all-places", "--no-progress",
                 *extra])


def _views(split_dir: Path):
    """(query, view name, GPS_info entry) of every view of a split."""
    for gps in sorted(split_dir.glob("*/GPS_info.json")):
        for name, info in json.loads(gps.read_text())["Satellite"].items():
            yield gps.parent.name, name, info


def _mean_side_m(info) -> float:
    """Mean of the north-south and east-west ground sides of a view, from its corners."""
    ns, ew = geodesic_m([info["tl_N"], info["tl_N"]], [info["tl_E"], info["tl_E"]],
                        [info["br_N"], info["tl_N"]], [info["tl_E"], info["br_E"]])
    return float(ns + ew) / 2


# --- test splits in metres -----------------------------------------------------------------

def test_views_cover_the_asked_metres_within_half_a_pixel(two_resolutions, tmp_path, capsys):
    asked = (20.0, 35.5, 50.0)
    assert _build("test", two_resolutions, tmp_path, "--map-sizes-m", "20,35.5,50", "--out-size", "64") == 0
    out = capsys.readouterr().out
    px_by_place: dict[str, set] = {}
    views = list(_views(tmp_path / "test"))
    assert len(views) == 6 * 3
    for query, name, info in views:
        k = int(name.split(".")[0])
        assert info["map_size_m"] == asked[k]
        side = _mean_side_m(info)
        half_px = side / info["map_size"] / 2
        assert abs(side - asked[k]) <= half_px + 1e-3, (query, name, side, info["map_size"])
        px_by_place.setdefault(query.split("_")[0], set()).add((k, info["map_size"]))
    # The same metres are other pixel sizes on the finer orthophotos: 0.26 vs 0.1733 m per px.
    alder, birch = dict(px_by_place["Alder"]), dict(px_by_place["Birch"])
    assert alder == {0: 77, 1: 137, 2: 192}
    assert birch == {0: 115, 1: 205, 2: 288}
    # The report names both: metres asked and the pixels they became, per orthophoto.
    assert "map sizes: 20 m = 77-115 px, 35.5 m = 137-205 px, 50 m = 192-288 px" in out
    assert "0.173-0.26 m per px after --downsample 2" in out
    report = json.loads(splitmeta.report_path(tmp_path / "test", (1, 1)).read_text())
    per = {Path(r["orthophoto"]).stem: r for r in report["sizes"]["by_orthophoto"]}
    # each named relative to SRC, as sources.json names its files: SRC may be a folder renamed later
    assert sorted(r["orthophoto"] for r in report["sizes"]["by_orthophoto"]) == \
        [f"satellite/{year}/{place}.tif" for year in (2019, 2022) for place in ("Alder", "Birch")]
    assert all((two_resolutions / r["orthophoto"]).is_file() for r in report["sizes"]["by_orthophoto"])
    assert per["Birch"]["m_per_px"] == pytest.approx(0.26 * WORLD_PX / FINE_PX, rel=1e-3)
    assert per["Birch"]["px"] == [115, 205, 288] and per["Alder"]["m"] == list(asked)
    # The record holds the metres (the pixels differ per orthophoto), and validate reads it.
    record = json.loads(splitmeta.build_record_path(tmp_path / "test").read_text())
    assert record["map_sizes_m"] == list(asked) and record["map_sizes"] is None
    assert main(["validate", str(tmp_path / "test")]) == 0
    assert len(read_test_split(tmp_path / "test").queries) == 6


def test_a_resumed_build_compares_the_metres(two_resolutions, tmp_path, capsys):
    assert _build("test", two_resolutions, tmp_path, "--map-sizes-m", "30,40", "--out-size", "32") == 0
    assert _build("test", two_resolutions, tmp_path, "--map-sizes-m", "30,40", "--out-size", "32") == 0
    assert "built 0, kept 6" in capsys.readouterr().out
    assert _build("test", two_resolutions, tmp_path, "--map-sizes-m", "30,41", "--out-size", "32") == 2
    assert "other options (map_sizes_m)" in capsys.readouterr().err
    # Pixel sizes equal to those the metres gave are another build too: the record says which.
    assert _build("test", two_resolutions, tmp_path, "--map-sizes", "115,154", "--out-size", "32") == 2
    assert "other options (map_sizes, map_sizes_m)" in capsys.readouterr().err


def test_a_pixel_build_reports_the_metres_of_each_size(two_resolutions, tmp_path, capsys):
    assert _build("test", two_resolutions, tmp_path, "--map-sizes", "100,200", "--out-size", "32") == 0
    out = capsys.readouterr().out
    assert "map sizes: 100 px = 17.3-26 m, 200 px = 34.7-52 m (4 orthophoto(s)" in out
    # A pixel build writes what it wrote before: no metre field, no metre key in its record.
    assert all("map_size_m" not in info for *_, info in _views(tmp_path / "test"))
    record = json.loads(splitmeta.build_record_path(tmp_path / "test").read_text())
    assert "map_sizes_m" not in record and record["map_sizes"] == [100, 200]


def test_train_windows_in_metres(two_resolutions, tmp_path, capsys):
    assert _build("train", two_resolutions, tmp_path, "--train-window-m", "40") == 0
    assert "train window: 40 m = 154-231 px" in capsys.readouterr().out
    sizes = {}
    for query, name, info in _views(tmp_path / "train"):
        side = _mean_side_m(info)
        assert info["map_size_m"] == 40.0
        assert abs(side - 40.0) <= side / info["map_size"] / 2 + 1e-3
        image = cv2.imread(str(tmp_path / "train" / query / "Satellite" / name))
        assert image.shape[:2] == (info["map_size"], info["map_size"])  # stored at its pixel size
        sizes[query.split("_")[0]] = info["map_size"]
    assert sizes == {"Alder": 154, "Birch": 231}
    record = json.loads(splitmeta.build_record_path(tmp_path / "train").read_text())
    assert record["train_window_m"] == 40.0 and record["train_window"] is None


# --- refusals ------------------------------------------------------------------------------

@pytest.mark.parametrize("kind, extra, says", [
    ("test", ["--map-sizes", "700,800", "--map-sizes-m", "180"], "--map-sizes and --map-sizes-m: give one"),
    # Given equal to the default, --map-sizes is still given.
    ("test", ["--map-sizes", ",".join(map(str, UL14_MAP_SIZES)), "--map-sizes-m", "ul14"],
     "--map-sizes and --map-sizes-m: give one"),
    ("train", ["--train-window", "1280", "--train-window-m", "40"], "--train-window and --train-window-m: give one"),
    ("test", ["--map-sizes-m", "0"], "--map-sizes-m 0: must be in (0, 100000] (metres)"),
    ("test", ["--map-sizes-m", "1"], "--map-sizes-m 1 = 4 px on "),
    ("test", ["--map-sizes-m", "400"], "= 1538 px on "),  # Alder: 300 px of 0.26 m a side
    ("test", ["--map-sizes-m", "400"], "more than 4 x its longest side (300 px); a larger view is nearly all padding"),
    ("test", ["--downsample", "1", "--map-sizes-m", "1100"],
     "--map-sizes-m 1100 = 8462 px on "),
])
def test_refused_in_one_line_before_any_work(kind, extra, says, two_resolutions, tmp_path, capsys):
    assert _build(kind, two_resolutions, tmp_path / "out", *extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err, err
    assert not (tmp_path / "out").exists()


def test_a_view_above_8192_px_names_the_orthophoto_and_the_downsample_to_give(two_resolutions, tmp_path, capsys):
    assert _build("test", two_resolutions, tmp_path / "out", "--downsample", "1", "--map-sizes-m", "1100") == 2
    err = capsys.readouterr().err
    assert re.search(r"--map-sizes-m 1100 = 8462 px on \S+/satellite/2019/Alder\.tif \(0\.13 m per px "
                     r"after --downsample 1\): above the largest view of 8192 px; give --downsample 2 or more", err), err


# --- the conversion on real-world resolutions (no pixels read) ---------------------------------

def _ortho(px: int, m_per_px: float, lat=30.0, lon=120.0) -> Orthophoto:
    return Orthophoto(Path(f"/nowhere/{px}.tif"), "P", 2020, px, px, 3, 256, 256,
                      corners_around(lat, lon, px, m_per_px))


def test_ul14_extents_from_a_3_cm_drone_orthophoto_and_a_half_metre_mosaic():
    drone, mosaic = _ortho(20_000, 0.03), _ortho(4_000, 0.5)  # 600 m and 2 km a side
    opts = BuildOptions(kind="test", places=("P",), map_sizes_m=UL14_MAP_SIZES_M)
    assert ground_resolution_m(drone, 2) == pytest.approx(0.06, rel=1e-6)
    assert opts.map_sizes_px(drone) == tuple(to_px(m, ground_resolution_m(drone, 2)) for m in UL14_MAP_SIZES_M)
    assert (opts.map_sizes_px(drone)[0], opts.map_sizes_px(drone)[-1]) == (3000, 7717)
    assert (opts.map_sizes_px(mosaic)[0], opts.map_sizes_px(mosaic)[-1]) == (180, 463)
    assert opts.size_problem([drone, mosaic]) is None  # 7717 px: under 8192 at --downsample 2
    fine = BuildOptions(kind="test", places=("P",), map_sizes_m=UL14_MAP_SIZES_M, downsample=1)
    problem = fine.size_problem([drone])
    assert problem.startswith("--map-sizes-m 257,283,309,334,360,386,412,437,463 = 8567,9433,10300,11133,"
                              "12000,12867,13733,14567,15433 px on /nowhere/20000.tif (0.03 m per px after "
                              "--downsample 1)")
    assert problem.endswith("above the largest view of 8192 px; give --downsample 2 or more")


def test_non_square_pixels_take_the_mean_of_the_two_sides():
    # Pixels square in degrees at 60 degrees north: 0.5 as wide east-west as north-south.
    ortho = Orthophoto(Path("/nowhere/deg.tif"), "P", 2020, 1000, 1000, 3, 0, 0,
                       _square_degrees(60.0, 10.0, 1000, 1e-5))
    ns = float(geodesic_m([60.0], [10.0], [60.0 - 2e-5], [10.0])[0])
    ew = float(geodesic_m([60.0], [10.0], [60.0], [10.0 + 2e-5])[0])
    assert ew / ns == pytest.approx(0.5, rel=0.01)
    assert ground_resolution_m(ortho, 2) == pytest.approx((ns + ew) / 2, rel=1e-4)


def _square_degrees(lat, lon, px, deg_per_px):
    from ul14tools.geo import Corners

    half = px * deg_per_px / 2
    return Corners(tl_lon=lon - half, tl_lat=lat + half, br_lon=lon + half, br_lat=lat - half)


# --- UL14's ground extents, derived --------------------------------------------------------

def test_ul14_metre_defaults_follow_from_the_facts():
    # UL14-FACTS.md: views of 700 ... 1800 half-resolution px, "The real side length of a test
    # view is 180 m to 463 m".
    if FACTS.is_file():
        assert "700, 800, ..., 1800" in FACTS.read_text() and "180 m to 463 m" in FACTS.read_text()
    low, high = 180, 463
    assert UL14_MAP_SIZES[0] == 700 and UL14_MAP_SIZES[-1] == 1800
    # The resolutions that round to both figures; the constant is the middle of that interval.
    lo = max((low - 0.5) / 700, (high - 0.5) / 1800)
    hi = min((low + 0.5) / 700, (high + 0.5) / 1800)
    assert lo < UL14_M_PER_PX < hi and UL14_M_PER_PX == pytest.approx((lo + hi) / 2, abs=1e-12)
    assert UL14_MAP_SIZES_M == (180, 206, 232, 257, 283, 309, 334, 360, 386, 412, 437, 463)
    assert all(abs(to_px(m, UL14_M_PER_PX) - s) <= 2 for m, s in zip(UL14_MAP_SIZES_M, UL14_MAP_SIZES))
    assert UL14_TRAIN_WINDOW_PX == BuildOptions.__dataclass_fields__["train_window"].default
    assert UL14_TRAIN_WINDOW_M == 329


def test_ul14_word_gives_the_derived_defaults():
    from ul14tools.cli import build_parser

    args = build_parser(["build"]).parse_args(["build", "test", "s", "d", "--seed", "0", "--all-places",
                                                "--map-sizes-m", "ul14", "--train-window-m", "UL14"])
    assert args.map_sizes_m == UL14_MAP_SIZES_M and args.train_window_m == UL14_TRAIN_WINDOW_M
    plain = build_parser(["build"]).parse_args(["build", "test", "s", "d", "--seed", "0", "--all-places"])
    assert plain.map_sizes_m is None and plain.map_sizes == UL14_MAP_SIZES  # pixels by default
