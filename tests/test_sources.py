"""Readers of raw sources: corners from PosInfo.txt, world files and GeoTIFF tags; EXIF; MCAP."""
import numpy as np
import pytest
import tifffile

from ul14tools.errors import LayoutError
from ul14tools.geo import Corners
from ul14tools.sources import georef
from ul14tools.sources.exif import GpsFix, read_gps, write_jpeg
from ul14tools.sources.flightlog import read_flight, write_flight
from ul14tools.sources.orthophoto import find_orthophotos, open_orthophoto, write_tiled_tiff
from ul14tools.sources.posinfo import format_posinfo, parse_posinfo


def test_posinfo_round_trip_and_errors(tmp_path):
    entries = {"A": Corners(120.1, 30.3, 120.2, 30.2), "B": Corners(-70.7, -33.4, -70.6, -33.5)}
    path = tmp_path / "PosInfo.txt"
    path.write_text(format_posinfo(entries))
    assert parse_posinfo(path) == entries
    path.write_text("A TN30.3 TE120.1 BN30.2 BE120.2\n\nB TN30.3 TE120.1\nC TN30.1 TE120.2 BN30.2 BE120.3\n"
                    "A TN30.3 TE120.1 BN30.2 BE120.2\nD TN30 TE120 BN29 BE12x\n")
    problems = []
    got = parse_posinfo(path, problems)
    assert list(got) == ["A"]
    assert problems == [
        f"{path}: line 3: expected '<name> TN<lat> TE<lon> BN<lat> BE<lon>', missing BN, BE",
        f"{path}: line 4: TN must be north of BN and BE east of TE",
        f"{path}: line 5: 'A' listed twice",
        f"{path}: line 6: cannot read 'BE12x'; expected TN<lat>, TE<lon>, BN<lat> or BE<lon>",
    ]
    with pytest.raises(LayoutError, match="line 3"):
        parse_posinfo(path)


def test_world_file_corners(tmp_path):
    image = tmp_path / "ortho.tif"
    write_tiled_tiff(image, np.zeros((200, 300, 3), np.uint8))
    # 1e-5 degree pixels; the world file names the CENTRE of the top-left pixel.
    (tmp_path / "ortho.tfw").write_text("0.00001\n0\n0\n-0.00001\n120.000005\n30.002995\n")
    o = open_orthophoto(image, "ortho", 2020, None)
    assert o.corners.tl_lon == pytest.approx(120.0, abs=1e-12)
    assert o.corners.tl_lat == pytest.approx(30.003, abs=1e-12)
    assert o.corners.br_lon == pytest.approx(120.003, abs=1e-12)
    assert o.corners.br_lat == pytest.approx(30.001, abs=1e-12)
    (tmp_path / "ortho.tfw").write_text("0.00001\n0.1\n0\n-0.00001\n120\n30\n")
    with pytest.raises(georef.GeorefError, match="rotated"):
        open_orthophoto(image, "ortho", 2020, None)


def _geotiff(path, tie, scale, geokeys=None):
    tags = [(33550, "d", 3, scale, True), (33922, "d", 6, tie, True)]
    if geokeys is not None:
        tags.append((34735, "H", len(geokeys), geokeys, True))
    tifffile.imwrite(path, np.zeros((100, 400, 3), np.uint8), tile=(64, 64), extratags=tags)


def test_geotiff_corners(tmp_path):
    path = tmp_path / "g.tif"
    _geotiff(path, (0, 0, 0, 113.9, 22.55, 0), (1e-5, 2e-5, 0))
    o = open_orthophoto(path, "g", 2021, None)
    assert (o.height, o.width, o.tile_width) == (100, 400, 64)
    c = o.corners
    assert (c.tl_lon, c.tl_lat, c.br_lon, c.br_lat) == pytest.approx((113.9, 22.55, 113.904, 22.548), abs=1e-12)
    # PixelIsPoint: the tie point is the centre of pixel (0, 0).
    _geotiff(path, (0, 0, 0, 113.9, 22.55, 0), (1e-5, 2e-5, 0),
             geokeys=(1, 1, 0, 2, 1024, 0, 1, 2, 1025, 0, 1, 2))
    o = open_orthophoto(path, "g", 2021, None)
    assert o.corners.tl_lon == pytest.approx(113.9 - 0.5e-5, abs=1e-12)
    assert o.corners.tl_lat == pytest.approx(22.55 + 1e-5, abs=1e-12)
    _geotiff(path, (0, 0, 0, 500000, 2500000, 0), (0.1, 0.1, 0), geokeys=(1, 1, 0, 1, 1024, 0, 1, 1))
    with pytest.raises(georef.GeorefError, match="projected CRS"):
        open_orthophoto(path, "g", 2021, None)


def test_orthophoto_without_corners_is_reported(tmp_path):
    year = tmp_path / "satellite" / "2020"
    year.mkdir(parents=True)
    write_tiled_tiff(year / "Lost.tif", np.zeros((64, 64, 3), np.uint8))
    problems = []
    assert find_orthophotos(tmp_path / "satellite", problems) == []
    assert problems == [f"{year / 'Lost.tif'}: no corners: not in PosInfo.txt, no world file, no GeoTIFF tags"]


def test_windowed_reads_match_the_image(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (300, 520, 3), dtype=np.uint8)
    write_tiled_tiff(tmp_path / "t.tif", img, tile=64)
    o = open_orthophoto(tmp_path / "t.tif", "t", 2020, Corners(0, 1, 1, 0))
    for r0, r1, c0, c1 in ((0, 64, 0, 520), (10, 250, 33, 517), (299, 300, 519, 520), (128, 192, 64, 128)):
        np.testing.assert_array_equal(o.read_strip(r0, r1, c0, c1), img[r0:r1, c0:c1])


def test_orthophoto_maps_degrees_and_source_pixels_as_geo_does(tmp_path):
    from ul14tools import geo

    write_tiled_tiff(tmp_path / "t.tif", np.zeros((60, 80, 3), np.uint8), tile=16)
    c = Corners(tl_lon=120.0, tl_lat=30.01, br_lon=120.02, br_lat=30.0)
    o = open_orthophoto(tmp_path / "t.tif", "t", 2020, c)
    assert o.source_px_to_latlon(0, 0) == (30.01, 120.0)
    lat, lon = o.source_px_to_latlon(15, 40)
    assert (lat, lon) == tuple(float(x) for x in geo.pixel_to_latlon(15, 40, *c.lat_lon(), 60, 80))
    assert type(lat) is float and type(lon) is float  # they go into JSON and f-strings
    row, col = o.latlon_to_source_px(lat, lon)
    assert type(row) is float and (row, col) == pytest.approx((15, 40), abs=1e-9)


@pytest.mark.parametrize("lat, lon", [(30.2650123456, 120.1210987654), (-33.45, -70.66), (0.0, 0.0)])
def test_exif_gps_round_trip(tmp_path, lat, lon):
    path = tmp_path / "u.jpg"
    write_jpeg(path, np.zeros((16, 16, 3), np.uint8), GpsFix(lat, lon, 95.5))
    gps = read_gps(path)
    assert gps.lat == pytest.approx(lat, abs=1e-7) and gps.lon == pytest.approx(lon, abs=1e-7)
    assert gps.altitude_m == pytest.approx(95.5)


def test_flight_log_interpolates_between_fixes(tmp_path):
    path = tmp_path / "f.mcap"
    s = 1_000_000_000
    write_flight(path, [(int(1.25 * s), b"one"), (3 * s, b"two"), (9 * s, b"late")],
                 [(1 * s, 30.0, 120.0, 80.0), (2 * s, 30.004, 120.008, 90.0), (4 * s, 30.004, 120.010, 100.0)])
    problems = []
    frames = read_flight(path, problems)
    assert [f.jpeg for f in frames] == [b"one", b"two"]
    assert (frames[0].lat, frames[0].lon, frames[0].altitude_m) == pytest.approx((30.001, 120.002, 82.5))
    assert (frames[1].lat, frames[1].lon, frames[1].altitude_m) == pytest.approx((30.004, 120.009, 95.0))
    assert len(problems) == 1 and "frame at t=9000000000 ns lies outside the GNSS fixes" in problems[0]
    # Readable by the mcap library's own reader, with the Foxglove schema names.
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {s.name for s in summary.schemas.values()} == {"foxglove.CompressedImage", "foxglove.LocationFix"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_positions_csv_line_numbers_count_blank_lines(tmp_path):
    from ul14tools.sources.positions import read_positions_csv

    path = tmp_path / "pos.csv"
    path.write_text("image,lat,lon\n\na.jpg,30,120\n\nb.jpg,x,120\n")
    problems = []
    read_positions_csv(path, problems)
    assert problems and problems[0].startswith(f"{path}: line 5:")
