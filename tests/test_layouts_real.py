"""The public layouts as their data sets really are (issue 18, remaining work): DenseUAV as
published (one GPS line per location naming its H80 tile by the authors' absolute path, tiles
without world files, the gallery's copies), AerialVL's VPR tiles (PNG, east-up, @LB@RT@),
mosaics with gaps, overlaps and mixed resolutions. Built from the synthetic world."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from test_layouts import (OPTIONS, _check_split, _corners, _map, _mkdir, _photo, _shots, _sources,
                          _uav_gps, _world_file, world)  # noqa: F401 (world: a fixture)
from ul14tools.builder.heights import HeightRule
from ul14tools.cli import main

# --- DenseUAV as published ----------------------------------------------------------------

AUTHORS_ROOT = "/home/dmmm/Dataset/DenseUAV/data_2022"


def _dense_published(world, tmp_path, world_files: bool) -> tuple[Path, dict]:
    """Locations 000000 (Alder, train/) and 000001 (Birch, test/ with its gallery copies):
    Dense_GPS_ALL.txt as the data set writes it, one line per location, naming its H80 tile by
    the authors' path, with the H80 photo's position; the tiles with world files or without."""
    synth, truth = world
    src = tmp_path / "denseuav"
    lines, h80 = [], {}
    for place, loc, drones, sats in (("Alder", "000000", ["train/drone"], ["train/satellite"]),
                                     ("Birch", "000001", ["test/query_drone", "test/gallery_drone"],
                                      ["test/query_satellite", "test/gallery_satellite"])):
        for sat in sats:
            for name in ("H80.tif", "H80_old.tif"):
                tile = _mkdir(src / sat / loc) / name
                shutil.copy(synth / "satellite" / "2019" / f"{place}.tif", tile)
                if world_files:
                    _world_file(tile, _corners(truth, place), 1024, 1024)
        for drone in drones:
            for shot in _shots(truth, place):
                shutil.copy(_photo(synth, shot), _mkdir(src / drone / loc) / f"H{shot['height']}.JPG")
        shot = next(s for s in _shots(truth, place) if s["height"] == 80)
        h80[loc] = shot
        mode = "train" if loc == "000000" else "test"
        lines.append(f"{AUTHORS_ROOT}/{mode}/satellite/{loc}/H80.tif E{shot['lon']!r} N{shot['lat']!r} "
                     f"{shot['altitude_m'] + 12.3:.6f}")
    lines.append(f"{AUTHORS_ROOT}/test/satellite/000099/H80.tif E120.3 N30.3 95.1")  # not downloaded
    (src / "Dense_GPS_ALL.txt").write_text("\n".join(lines) + "\n")
    return src, h80


def test_denseuav_as_published_places_each_photo_by_its_location_line(world, tmp_path, capsys):
    src, h80 = _dense_published(world, tmp_path, world_files=True)
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--all-places", "--layout", "denseuav",
                 "--keep-going"]) == 0
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert "complete: 6 queries" in out
    # every photo of a location at the position of the location's line (its H80 photo's)
    for loc, shot in h80.items():
        for height in (80, 90, 100):
            assert _uav_gps(dest / "test", f"dense{loc}_{height}_0") == pytest.approx(
                (shot["lat"], shot["lon"]), abs=1e-7)
    uav = _sources(dest / "test")["uav"]
    assert uav["dense000001_90_0"]["photo"] == "test/query_drone/000001/H90.JPG"  # not the copy
    assert "Dense_GPS_ALL.txt#test/query_drone/000001/H90.JPG" in _sources(dest / "test")["items"]
    # the gallery's copies, the line of a location not downloaded: reported, not used
    assert f"{src / 'test/gallery_drone/000001/H90.JPG'}: location 000001's H90.JPG again (read from " \
           f"{src / 'test/query_drone/000001/H90.JPG'}" in out
    assert f"{src / 'Dense_GPS_ALL.txt'}: line 3: no photo of location 000099" in out
    capsys.readouterr()
    assert main(["validate", str(dest / "test")]) == 0


def test_denseuav_tiles_without_world_files_are_refused_in_one_line(world, tmp_path, capsys):
    src, _ = _dense_published(world, tmp_path, world_files=False)
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--places", "dense000000",
                 "--layout", "denseuav"]) == 2
    err = capsys.readouterr().err
    problems = [line for line in err.splitlines() if line.startswith("  ")]
    assert len(problems) == 1, err
    tile = src / "train" / "satellite" / "000000" / "H80.tif"
    assert f"{tile}: no georeference (and 1 other tile(s) of the same kind): DenseUAV's satellite " \
           "tiles come without world files" in problems[0]
    assert "give each tile a world file in degrees (H80.tfw beside it), or a larger orthophoto" in problems[0]
    assert not dest.exists()


def test_denseuav_tiles_without_world_files_give_way_to_a_larger_orthophoto(world, tmp_path, capsys):
    synth, truth = world
    src, h80 = _dense_published(world, tmp_path, world_files=False)
    shutil.copytree(synth / "satellite", src / "satellite")  # Alder.tif, Birch.tif + PosInfo.txt
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--all-places", "--layout", "denseuav"]) == 1
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert "complete: 6 queries" in out
    assert f"{src / 'test/query_satellite/000001/H80.tif'}: no georeference (no world file, no GeoTIFF " \
           f"tags), nor 3 other DenseUAV tile(s): not used; the orthophotos under {src / 'satellite'} " \
           "give the views" in out
    assert _uav_gps(dest / "test", "Alder_100_0") == pytest.approx((h80["000000"]["lat"], h80["000000"]["lon"]))


def test_denseuav_a_location_with_several_lines_and_none_for_the_photo_is_refused(world, tmp_path, capsys):
    src, h80 = _dense_published(world, tmp_path, world_files=True)
    gps = src / "Dense_GPS_ALL.txt"
    shot = h80["000000"]
    gps.write_text(gps.read_text() + f"{AUTHORS_ROOT}/train/satellite/000000/H80_old.tif "
                                      f"E{shot['lon']!r} N{shot['lat']!r} 1.0\n")
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--places", "dense000000",
                 "--layout", "denseuav"]) == 2
    err = capsys.readouterr().err
    assert f"{src / 'train/drone/000000/H90.JPG'}: no line for H90 of location 000000, and its location " \
           "has several (lines 1, 4): which holds is not told" in err
    assert not dest.exists()


# --- AerialVL's VPR tiles: PNG, their tops facing east, @LB@RT@ -----------------------------

def _east_up_png(path: Path, north_up: np.ndarray) -> None:
    """A tile as AerialVL's map_database stores it: turned so that its top faces east."""
    cv2.imwrite(str(path), np.ascontiguousarray(np.rot90(north_up, k=1))[:, :, ::-1])


@pytest.fixture
def vpr(world, tmp_path):
    """Alder's map as two VPR tiles of one name (west half @LB@RT@, east half @LT@RB@), both
    east-up PNGs; its frames as VPR queries @lon@lat@.png."""
    synth, truth = world
    src = tmp_path / "aerialvl"
    c = _corners(truth, "Alder")
    image = _map(synth, "Alder")
    cut = c.tl_lon + (c.br_lon - c.tl_lon) * 512 / image.shape[1]
    level = _mkdir(src / "map_database" / "level_1")
    _east_up_png(level / f"@map@{c.tl_lon!r}@{c.br_lat!r}@{cut!r}@{c.tl_lat!r}@.png", image[:, :512])
    _east_up_png(level / f"@map@{cut!r}@{c.tl_lat!r}@{c.br_lon!r}@{c.br_lat!r}@.png", image[:, 512:])
    queries = _mkdir(src / "query_images" / "query_images_1")
    expected = {}
    for shot in _shots(truth, "Alder"):
        cv2.imwrite(str(queries / f"@{shot['lon']!r}@{shot['lat']!r}@.png"), cv2.imread(str(_photo(synth, shot))))
    for k, shot in enumerate(sorted(_shots(truth, "Alder"),
                                    key=lambda s: str(queries / f"@{s['lon']!r}@{s['lat']!r}@.png"))):
        expected[f"map_90_{k}"] = shot  # no capture time: indices by path
    return src, expected, image


def test_aerialvl_vpr_tiles_are_png_turned_north_up_in_either_corner_order(vpr, tmp_path, capsys):
    from ul14tools.layouts.aerialvl import read

    src, expected, image = vpr
    found = read(src, HeightRule(source="fixed:90"))
    [mosaic] = found.orthos
    assert (mosaic.place, mosaic.height, mosaic.width) == ("map", 1024, 1024)
    assert np.array_equal(mosaic.read(), image)  # turned back north-up, the two tiles one map
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--all-places", "--layout", "aerialvl",
                 "--height-source", "fixed:90"]) == 0
    assert "complete: 3 queries" in capsys.readouterr().out
    _check_split(dest / "test", expected, capsys)


def test_aerialvl_an_ambiguous_vpr_tile_name_is_refused_in_one_line(vpr, tmp_path, capsys):
    src, _, image = vpr
    bad = src / "map_database" / "level_2" / "@map@120.2@36.6@120.1@36.5@.png"  # east before west
    _mkdir(bad.parent)
    _east_up_png(bad, image[:64, :64])
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--all-places", "--layout", "aerialvl",
                 "--height-source", "fixed:90"]) == 2
    err = capsys.readouterr().err
    problems = [line for line in err.splitlines() if line.startswith("  ")]
    assert len(problems) == 1 and f"{bad}: ambiguous corners: neither @LT@RB@" in problems[0], err
    assert not dest.exists()


# --- Mosaics: overlaps, mixed resolutions, gaps --------------------------------------------

def _tile(path: Path, image: np.ndarray, west: float, north: float, east: float, south: float):
    from ul14tools.geo import Corners
    from ul14tools.sources.orthophoto import open_orthophoto, write_tiled_tiff

    write_tiled_tiff(path, np.ascontiguousarray(image), tile=16)
    return open_orthophoto(path, "m", 2020, Corners(tl_lon=west, tl_lat=north, br_lon=east, br_lat=south))


def _flat(h: int, w: int, value: int) -> np.ndarray:
    return np.full((h, w, 3), value, np.uint8)


def test_mosaic_overlap_the_last_by_name_wins_among_equal_pixel_sizes(tmp_path):
    from ul14tools.sources.mosaic import open_mosaic

    a = _tile(tmp_path / "a.tif", _flat(64, 64, 50), 0.0, 1.0, 1.0, 0.0)
    b = _tile(tmp_path / "b.tif", _flat(64, 64, 200), 0.5, 1.0, 1.5, 0.0)  # overlaps a's east half
    for order in ([a, b], [b, a]):  # whatever order the tiles are given in
        image = open_mosaic(order, "m", 2020).read()
        assert image.shape == (64, 96, 3)
        assert (image[:, :32] == 50).all() and (image[:, 32:] == 200).all()


def test_mosaic_overlap_the_finest_tile_wins_and_coarser_ones_are_resampled(tmp_path):
    from ul14tools.sources.mosaic import open_mosaic

    fine = _tile(tmp_path / "a.tif", _flat(64, 64, 50), 0.0, 1.0, 1.0, 0.0)
    ramp = np.repeat(np.repeat((np.arange(32) * 4).astype(np.uint8)[None, :, None], 32, 0), 3, 2)
    coarse = _tile(tmp_path / "b.tif", ramp, 0.5, 1.0, 1.5, 0.0)  # half the resolution, later name
    mosaic = open_mosaic([fine, coarse], "m", 2020)
    assert (mosaic.height, mosaic.width) == (64, 96)  # the finest pixel size
    image = mosaic.read()
    assert (image[:, :64] == 50).all()  # the overlap is the fine tile's, though b comes later
    # east of the fine tile: the coarse tile enlarged bilinearly, virtual column j at its x = j / 2 - 0.25
    x = (np.arange(64, 96) - 32) / 2 - 0.25
    assert np.abs(image[5, 64:, 0].astype(float) - 4 * x).max() <= 1
    assert (image[:, 64:] == image[:1, 64:]).all()  # the same along the rows


def test_mosaic_gap_in_finds_a_pixel_under_no_tile_and_none_where_tiles_cover(tmp_path):
    from ul14tools.sources.mosaic import open_mosaic

    tiles = [_tile(tmp_path / f"{n}.tif", _flat(32, 32, 100), w, n_, w + 1, n_ - 1)
             for n, w, n_ in (("nw", 0.0, 2.0), ("ne", 1.0, 2.0), ("sw", 0.0, 1.0))]  # no south-east tile
    mosaic = open_mosaic(tiles, "m", 2020)
    assert (mosaic.height, mosaic.width) == (64, 64)
    assert mosaic.gap_in(0, 64, 0, 32) is None and mosaic.gap_in(0, 32, 0, 64) is None
    lat, lon = mosaic.gap_in(20, 40, 20, 40)  # reaches into the south-east quadrant
    assert lat < 1.0 and lon > 1.0
    assert mosaic.gap_in(32, 33, 32, 33) == pytest.approx((1 - 0.5 / 32, 1 + 0.5 / 32))
    assert mosaic.gap_in(-10, 0, 0, 64) is None  # outside the mosaic: an edge, not a gap
    assert not mosaic.contains(0.5, 1.5)


def test_mosaic_the_part_pixel_at_its_edge_is_no_gap(tmp_path):
    """Tiles whose union is no whole number of the finest pixels: each tile's edges are snapped
    to the nearest pixel edge, so the mosaic has no part pixel at its edge (no column that reads
    black yet is no gap)."""
    from ul14tools.sources.mosaic import open_mosaic

    fine = _tile(tmp_path / "a.tif", _flat(64, 64, 50), 0.0, 1.0, 1.0, 0.0)
    coarse = _tile(tmp_path / "b.tif", _flat(30, 30, 90), 1.0, 1.0, 1.49, 0.0)
    mosaic = open_mosaic([fine, coarse], "m", 2020)
    assert mosaic.width == 95  # b spans 31.36 fine pixels: 31
    assert mosaic.gap_in(0, 64, 0, 95) is None
    assert mosaic.gap_in(0, 64, 0, 200) is None
    image = mosaic.read()
    assert (image[:, :64] == 50).all() and (image[:, 64:] == 90).all()  # no black column


def test_a_visloc_photo_whose_views_could_reach_a_gap_is_skipped_and_counted(world, tmp_path, capsys):
    """Flight 01's map as two tiles with a strip missing between them, beside one photo: that
    photo is skipped and reported (exit 1, the count in the build report), the others built."""
    import json

    from test_layouts import VISLOC_HEADER, _write_csv
    from ul14tools.sources.orthophoto import write_tiled_tiff

    synth, truth = world
    src = tmp_path / "visloc"
    c = _corners(truth, "Alder")
    image = _map(synth, "Alder")
    shots = sorted(_shots(truth, "Alder"), key=lambda s: s["col_px"])
    near = shots[0]  # the westernmost: the gap just east of it
    gap0 = int(near["col_px"]) + 40
    gap1 = gap0 + 16
    lon_at = lambda col: c.tl_lon + (c.br_lon - c.tl_lon) * col / image.shape[1]  # noqa: E731
    ranges = []
    for name, part, west, east in (("satellite01_01-01", image[:, :gap0], c.tl_lon, lon_at(gap0)),
                                   ("satellite01_01-02", image[:, gap1:], lon_at(gap1), c.br_lon)):
        write_tiled_tiff(src / "01" / f"{name}.tif", np.ascontiguousarray(part))
        ranges.append([f"{name}.tif", repr(c.tl_lat), repr(west), repr(c.br_lat), repr(east), "Alder"])
    _write_csv(src / "satellite_coordinates_range.csv",
               ["mapname", "LT_lat_map", "LT_lon_map", "RB_lat_map", "RB_lon_map", "region"], ranges)
    rows = []
    for k, shot in enumerate(shots, 1):
        shutil.copy(_photo(synth, shot), _mkdir(src / "01" / "drone") / f"01_{k:04d}.JPG")
        rows.append([k, f"01_{k:04d}.JPG", "2023-05-01", repr(shot["lat"]), repr(shot["lon"]),
                     shot["altitude_m"], 0, 0, 0, 0])
    _write_csv(src / "01" / "01.csv", VISLOC_HEADER, rows)
    # --map-sizes 20 at --downsample 2: a view reaches (0.9 / 2 + 0.5) * 20 + 1 = 20 downsampled px
    reach = 20 * 2
    far = [s for s in shots if min(abs(s["col_px"] - gap0), abs(s["col_px"] - gap1)) > reach + 2]
    assert near["col_px"] + reach > gap0 and len(far) == len(shots) - 1  # the world's shots allow the test
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), "--seed", "0", "--map-sizes", "20", "--out-size", "16",
                 "--no-progress", "--all-places", "--layout", "uav-visloc"]) == 1
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert f"{src / '01/drone/01_0001.JPG'}: a view around it could reach a gap between the tiles of " \
           f"visloc01's mosaic (2 tiles from {src / '01/satellite01_01-01.tif'}; no imagery at (" in out
    assert f"complete: {len(far)} queries" in out
    report = json.loads((dest / "test" / ".ul14tools" / "build-report.json").read_text())
    assert report["skipped"] == 1 and "could reach a gap" in report["problems"][0]


def test_denseuav_a_line_in_the_readmes_order_latitude_first_is_read_by_its_letters(world, tmp_path, capsys):
    src, h80 = _dense_published(world, tmp_path, world_files=True)
    gps = src / "Dense_GPS_ALL.txt"
    lines = gps.read_text().splitlines()
    path, lon, lat, height = lines[0].split()
    lines[0] = f"{path} {lat} {lon} {height}"  # N.. E..
    gps.write_text("\n".join(lines) + "\n")
    dest = tmp_path / "out"
    assert main(["build", "test", str(src), str(dest), *OPTIONS, "--places", "dense000000",
                 "--layout", "denseuav", "--keep-going"]) == 0
    assert _uav_gps(dest / "test", "dense000000_90_0") == pytest.approx(
        (h80["000000"]["lat"], h80["000000"]["lon"]), abs=1e-7)
