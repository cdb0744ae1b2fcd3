import json
import os
import shutil

import pytest

from ul14tools import layout, manifest, splitmeta
from ul14tools.cli import main
from ul14tools.errors import LayoutError
from ul14tools.manifest import MANIFEST_FORMAT, ImageSizes, write_manifest


def _edit_json(path, change):
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _problems(split_dir) -> str:
    with pytest.raises(LayoutError) as info:
        layout.read_test_split(split_dir)
    return str(info.value)


def test_reads_fixture_split(small_split_dir):
    split = layout.read_test_split(small_split_dir)
    assert len(split.queries) == 12 and split.n_views == 144
    q = split.queries[0]
    assert (q.place, q.uav_height, q.index) == ("Alder", 80, 0)
    assert [v.name for v in q.views] == [f"{i}.jpg" for i in range(12)]
    assert [v.map_size for v in q.views] == [float(m) for m in range(700, 1900, 100)]
    v = q.views[0]
    assert (v.height, v.width) == (64, 64)
    assert v.corners.tl_lat > v.corners.br_lat and v.corners.br_lon > v.corners.tl_lon


def test_parse_query_name():
    assert layout.parse_query_name("Some_Place_90_17") == ("Some_Place", 90, 17)
    with pytest.raises(ValueError, match="not <Place>_<Height>_<Index>"):
        layout.parse_query_name("nonsense")


def test_round_trip_through_write_query_json(small_split_dir, tmp_path):
    split = layout.read_test_split(small_split_dir)
    dest = tmp_path / "copy"
    shutil.copytree(small_split_dir, dest)
    splitmeta.manifest_path(dest).unlink()
    for q in split.queries:
        (dest / q.name / "labels.json").unlink()
        layout.write_query_json(dest / q.name, q)
    again = layout.read_test_split(dest)
    assert again.fingerprint() == split.fingerprint()
    assert [v.label_row for v in again.queries[3].views] == [v.label_row for v in split.queries[3].views]


def test_fingerprint_ignores_location_but_not_ground_truth(split_copy, small_split_dir):
    original = layout.read_test_split(small_split_dir).fingerprint()
    assert layout.read_test_split(split_copy).fingerprint() == original
    _edit_json(split_copy / "Alder_80_0" / "labels.json", lambda d: d.__setitem__("3.jpg", [d["3.jpg"][0] + 1, d["3.jpg"][1]]))
    assert layout.read_test_split(split_copy).fingerprint() != original


def test_fingerprint_changes_with_corners(split_copy, small_split_dir):
    original = layout.read_test_split(small_split_dir).fingerprint()
    _edit_json(split_copy / "Birch_90_1" / "GPS_info.json",
               lambda d: d["Satellite"]["0.jpg"].__setitem__("tl_N", d["Satellite"]["0.jpg"]["tl_N"] + 1e-9))
    assert layout.read_test_split(split_copy).fingerprint() != original


def test_missing_satellite_image_is_named(split_copy):
    (split_copy / "Alder_90_1" / "Satellite" / "5.jpg").unlink()
    msg = _problems(split_copy)
    assert "Alder_90_1/Satellite/5.jpg: missing satellite image" in msg


def test_missing_uav_image_is_named(split_copy):
    (split_copy / "Birch_80_0" / "UAV" / "0.JPG").unlink()
    assert "Birch_80_0/UAV: no UAV image" in _problems(split_copy)


def test_malformed_json_is_named(split_copy):
    (split_copy / "Alder_80_1" / "GPS_info.json").write_text("{not json")
    msg = _problems(split_copy)
    assert "Alder_80_1/GPS_info.json: malformed JSON" in msg


def test_missing_json_is_named(split_copy):
    (split_copy / "Alder_80_1" / "labels.json").unlink()
    assert "Alder_80_1/labels.json: missing" in _problems(split_copy)


def test_label_outside_image(split_copy):
    _edit_json(split_copy / "Alder_100_0" / "labels.json", lambda d: d.__setitem__("2.jpg", [64, 10]))
    msg = _problems(split_copy)
    assert "Alder_100_0/labels.json: 2.jpg: label [64, 10] is outside the 64 x 64 image" in msg


def test_view_in_one_file_only(split_copy):
    _edit_json(split_copy / "Birch_100_1" / "labels.json", lambda d: d.pop("7.jpg"))
    _edit_json(split_copy / "Birch_100_0" / "GPS_info.json", lambda d: d["Satellite"].pop("4.jpg"))
    msg = _problems(split_copy)
    assert "Birch_100_1/GPS_info.json: view '7.jpg' has no label in labels.json" in msg
    assert "Birch_100_0/labels.json: view '4.jpg' has no entry in GPS_info.json" in msg


def test_missing_and_bad_fields(split_copy):
    _edit_json(split_copy / "Alder_80_0" / "GPS_info.json", lambda d: d["Satellite"]["1.jpg"].pop("map_size"))
    _edit_json(split_copy / "Alder_80_0" / "GPS_info.json", lambda d: d["Satellite"]["2.jpg"].__setitem__("tl_E", "east"))
    _edit_json(split_copy / "Alder_80_1" / "GPS_info.json", lambda d: d["UAV"].__setitem__("N", None))
    msg = _problems(split_copy)
    assert "Alder_80_0/GPS_info.json: Satellite.1.jpg: missing field 'map_size'" in msg
    assert "Alder_80_0/GPS_info.json: Satellite.2.jpg.tl_E: expected a number, got 'east'" in msg
    assert "Alder_80_1/GPS_info.json: UAV.N: expected a number, got None" in msg


def test_swapped_corners_are_refused(split_copy):
    def swap(d):
        s = d["Satellite"]["0.jpg"]
        s["tl_N"], s["br_N"] = s["br_N"], s["tl_N"]
    _edit_json(split_copy / "Alder_90_0" / "GPS_info.json", swap)
    assert "Satellite.0.jpg: tl_N" in _problems(split_copy)


def test_bad_query_folder_name(split_copy):
    (split_copy / "Alder_80_0").rename(split_copy / "not-a-query")
    assert "not-a-query: query folder name 'not-a-query' is not <Place>_<Height>_<Index>" in _problems(split_copy)


def test_unreadable_image(split_copy):
    (split_copy / "Birch_90_0" / "Satellite" / "3.jpg").write_bytes(b"this is not an image")
    splitmeta.manifest_path(split_copy).unlink()
    assert "Birch_90_0/Satellite/3.jpg" in _problems(split_copy)


def test_empty_or_missing_split(tmp_path):
    with pytest.raises(LayoutError, match="not a folder"):
        layout.read_test_split(tmp_path / "nowhere")
    with pytest.raises(LayoutError, match="holds no query folders"):
        layout.read_test_split(tmp_path)


def test_manifest_is_used_only_while_file_sizes_match(split_copy):
    sizes = ImageSizes(split_copy)
    folder = split_copy / "Alder_80_0"
    img = folder / "Satellite" / "0.jpg"
    assert sizes.size(folder, "Satellite/0.jpg") == (64, 64) and sizes.hits == 1
    # Replace the image by a bigger one: the stale entry must not be trusted.
    import cv2
    import numpy as np
    cv2.imwrite(str(img), np.zeros((50, 70, 3), np.uint8))
    assert sizes.size(folder, "Satellite/0.jpg") == (50, 70) and sizes.misses == 1


def test_malformed_manifest_entries_are_ignored(split_copy):
    path = splitmeta.manifest_path(split_copy)
    data = json.loads(path.read_text())
    data["images"]["Alder_80_0/Satellite/0.jpg"] = ["a", 1, 2]
    data["images"]["Alder_80_0/Satellite/1.jpg"] = [999, 999]
    data["images"]["Alder_80_0/Satellite/2.jpg"] = {"h": 1}
    path.write_text(json.dumps(data))
    sizes = ImageSizes(split_copy)
    for i in range(3):
        assert sizes.size(split_copy / "Alder_80_0", f"Satellite/{i}.jpg") == (64, 64)
    assert sizes.misses == 3
    path.write_text(json.dumps({"format": "ul14tools-manifest/1", "images": [1, 2]}))
    assert layout.read_test_split(split_copy).n_views == 144
    path.write_text("{broken")
    assert layout.read_test_split(split_copy).n_views == 144


def test_manifest_round_trip(split_copy):
    splitmeta.manifest_path(split_copy).unlink()
    split = layout.read_test_split(split_copy)
    assert write_manifest(split) == splitmeta.manifest_path(split_copy)
    data = json.loads(splitmeta.manifest_path(split_copy).read_text())
    assert data["fingerprint"] == split.fingerprint() and len(data["images"]) == 144
    sizes = ImageSizes(split_copy)
    layout.read_query(split_copy / "Alder_80_0", sizes, [])
    assert sizes.hits == 12 and sizes.misses == 0


def test_reads_train_split(tmp_path):
    for name in ("PlaceA_80_0", "PlaceA_90_3"):
        (tmp_path / name / "UAV").mkdir(parents=True)
        (tmp_path / name / "Satellite").mkdir()
        (tmp_path / name / "UAV" / "0.JPG").write_bytes(b"x")
        (tmp_path / name / "Satellite" / "0.tif").write_bytes(b"x")
        (tmp_path / name / "Satellite" / "1.tif").write_bytes(b"x")
    pairs = layout.read_train_split(tmp_path)
    assert [(p.place, p.uav_height, p.index, len(p.satellite_paths)) for p in pairs] == \
        [("PlaceA", 80, 0, 2), ("PlaceA", 90, 3, 2)]
    (tmp_path / "PlaceA_90_3" / "Satellite" / "0.tif").unlink()
    (tmp_path / "PlaceA_90_3" / "Satellite" / "1.tif").unlink()
    with pytest.raises(LayoutError, match="PlaceA_90_3/Satellite: no satellite image"):
        layout.read_train_split(tmp_path)


# --- where the manifest lives ----------------------------------------------------------------

def _only_query_folders(split_dir) -> bool:
    """The UL14 authors' loader takes every non-dot entry of the split for a query folder."""
    return all(p.is_dir() for p in split_dir.iterdir() if not p.name.startswith("."))


def test_manifest_is_written_into_the_metadata_folder(split_copy):
    splitmeta.manifest_path(split_copy).unlink()
    target = write_manifest(layout.read_test_split(split_copy))
    assert target == split_copy / ".ul14tools" / "manifest.json" and target.is_file()
    assert not (split_copy / "manifest.json").exists() and _only_query_folders(split_copy)


def test_manifest_at_the_legacy_place_is_still_read(split_copy):
    splitmeta.manifest_path(split_copy).rename(split_copy / "manifest.json")
    sizes = ImageSizes(split_copy)
    layout.read_query(split_copy / "Alder_80_0", sizes, [])
    assert sizes.hits == 12 and sizes.misses == 0


def test_manifest_in_the_metadata_folder_wins_over_the_legacy_one(split_copy):
    legacy = split_copy / "manifest.json"
    legacy.write_text(json.dumps({"format": MANIFEST_FORMAT, "images": {}}))
    sizes = ImageSizes(split_copy)
    layout.read_query(split_copy / "Alder_80_0", sizes, [])
    assert sizes.hits == 12


def test_writing_the_manifest_drops_our_legacy_one(split_copy):
    splitmeta.manifest_path(split_copy).rename(split_copy / "manifest.json")
    write_manifest(layout.read_test_split(split_copy))
    assert not (split_copy / "manifest.json").exists()
    assert splitmeta.manifest_path(split_copy).is_file() and _only_query_folders(split_copy)


def test_writing_the_manifest_keeps_a_user_file_of_that_name(split_copy):
    user_file = split_copy / "manifest.json"
    user_file.write_text("my own notes\n")
    write_manifest(layout.read_test_split(split_copy))
    assert user_file.read_text() == "my own notes\n"


def test_manifest_command_writes_into_the_metadata_folder(split_copy, capsys):
    path = splitmeta.manifest_path(split_copy)
    path.unlink()
    assert main(["manifest", str(split_copy)]) == 0
    assert str(path) in capsys.readouterr().out
    assert json.loads(path.read_text())["fingerprint"] == layout.read_test_split(split_copy).fingerprint()


def test_scoring_reads_sizes_from_the_manifest_in_the_metadata_folder(split_copy, oracle_csv,
                                                                      monkeypatch, capsys):
    def no_header_reads(path):
        raise AssertionError(f"read the header of {path}: the manifest was not used")

    assert splitmeta.manifest_path(split_copy).is_file()
    monkeypatch.setattr(manifest, "read_image_size", no_header_reads)
    assert main(["score", "--data", str(split_copy), "--pred", str(oracle_csv)]) == 0
    sizes = ImageSizes(split_copy)
    for q in layout.query_dirs(split_copy):
        layout.read_query(q, sizes, [])
    assert sizes.hits == 144 and sizes.misses == 0


def test_metadata_files_at_the_legacy_place_are_not_query_folders(split_copy):
    for name in ("manifest.json", "build.json", "build-report.json"):
        (split_copy / name).write_text("{}")
    split = layout.read_test_split(split_copy)
    assert len(split.queries) == 12 and all(q.name.count("_") == 2 for q in split.queries)


# --- names that are not UTF-8 ----------------------------------------------------------------

def _non_utf8_copy(split_dir, name: bytes = b"Alder_80_\xff1"):
    """Copy query Alder_80_0 under a name whose bytes are not UTF-8; returns that name."""
    target = os.path.join(os.fsencode(split_dir), name)
    shutil.copytree(split_dir / "Alder_80_0", os.fsdecode(target))
    return name


def test_non_utf8_query_folder_is_named(split_copy):
    _non_utf8_copy(split_copy, b"\xffAlder_80_1")  # matches <Place>_<Height>_<Index>
    msg = _problems(split_copy)
    assert "entry b'\\xffAlder_80_1': name is not valid UTF-8" in msg
    msg.encode("utf-8")  # printable


def test_score_refuses_a_non_utf8_query_folder(split_copy, oracle_csv, capsys):
    _non_utf8_copy(split_copy)
    assert main(["score", "--data", str(split_copy), "--pred", str(oracle_csv)]) == 2
    err = capsys.readouterr().err
    assert "entry b'Alder_80_\\xff1': name is not valid UTF-8" in err and "Traceback" not in err


def test_non_utf8_uav_image_name_is_named(split_copy):
    uav = split_copy / "Alder_80_0" / "UAV"
    os.rename(uav / "0.JPG", os.path.join(os.fsencode(uav), b"\xfe.JPG"))
    assert "entry b'\\xfe.JPG': name is not valid UTF-8" in _problems(split_copy)


def test_view_name_with_a_lone_surrogate_is_named(split_copy):
    labels = split_copy / "Alder_80_0" / "labels.json"
    labels.write_text(labels.read_text().replace('"0.jpg"', '"\\udcff.jpg"', 1))
    gps = split_copy / "Alder_80_0" / "GPS_info.json"
    gps.write_text(gps.read_text().replace('"0.jpg"', '"\\udcff.jpg"', 1))
    msg = _problems(split_copy)
    assert "labels.json: view '\\udcff.jpg': name is not valid UTF-8" in msg


def test_non_utf8_satellite_name_in_a_train_split_is_named(tmp_path):
    for name in ("PlaceA_80_0", "PlaceA_90_3"):
        (tmp_path / name / "UAV").mkdir(parents=True)
        (tmp_path / name / "Satellite").mkdir()
        (tmp_path / name / "UAV" / "0.JPG").write_bytes(b"x")
    sat = os.fsencode(tmp_path / "PlaceA_90_3" / "Satellite")
    open(os.path.join(sat, b"0\xff.tif"), "wb").close()
    (tmp_path / "PlaceA_80_0" / "Satellite" / "0.tif").write_bytes(b"x")
    with pytest.raises(LayoutError, match=r"entry b'0\\xff.tif': name is not valid UTF-8"):
        layout.read_train_split(tmp_path)


def test_names_equal_as_numbers_still_sort_deterministically():
    from ul14tools.layout import natural_key

    assert natural_key("1.jpg") != natural_key("01.jpg")
    names = ["10.jpg", "01.jpg", "2.jpg", "1.jpg", "a1.jpg", "1.5.jpg"]
    assert sorted(names, key=natural_key) == sorted(reversed(names), key=natural_key)
    assert sorted(["A_80_10", "A_80_2", "A_100_1"], key=natural_key) == ["A_80_2", "A_80_10", "A_100_1"]


def test_a_name_and_the_same_name_with_a_number_compare():
    from ul14tools.layout import natural_key

    names = ["Foo10", "Foo", "Foo2", "10.jpg", "Foo_80_1", "Foo_80_10", "Foo_80_9"]
    assert sorted(names, key=natural_key) == ["10.jpg", "Foo", "Foo2", "Foo10", "Foo_80_1", "Foo_80_9", "Foo_80_10"]


# --- labelled (test-style) or released train split ---------------------------------------------

def test_a_test_split_has_labels(small_split_dir):
    assert layout.has_labels(small_split_dir)


def test_a_released_train_split_has_no_labels(tmp_path):
    (tmp_path / "Alder_80_0" / "Satellite").mkdir(parents=True)
    assert not layout.has_labels(tmp_path)


def test_labels_in_a_dot_named_folder_do_not_count(tmp_path):
    (tmp_path / "Alder_80_0").mkdir()
    (tmp_path / ".ul14tools").mkdir()
    (tmp_path / ".ul14tools" / layout.LABELS_FILE).write_text("{}")
    assert not layout.has_labels(tmp_path)


def test_one_labelled_query_makes_a_labelled_split(tmp_path):
    for name in ("Alder_80_0", "Alder_80_1"):
        (tmp_path / name).mkdir()
    (tmp_path / "Alder_80_1" / layout.LABELS_FILE).write_text("{}")
    assert layout.has_labels(tmp_path)


def test_a_missing_folder_has_no_labels(tmp_path):
    assert not layout.has_labels(tmp_path / "nothing")


def test_a_train_split_is_refused_where_it_would_be_scored(splits, tmp_path, capsys):
    from ul14tools.layout import read_finished_split

    train_dir, test_dir = splits
    with pytest.raises(LayoutError, match="train split"):
        read_finished_split(train_dir)
    read_finished_split(test_dir)  # the test split of the same build is taken
    pred = tmp_path / "centre.csv"
    assert main(["predict", "--method", "center", "--data", str(train_dir), "--out", str(pred)]) == 2
    assert "measure nothing" in capsys.readouterr().err and not pred.exists()


@pytest.mark.parametrize("body", ["{not json", "[1, 2]", '{"kind": "val"}'])
def test_a_damaged_build_record_is_refused_not_taken_for_a_downloaded_split(splits, tmp_path, body):
    from ul14tools.layout import read_finished_split

    copy = tmp_path / "train"
    shutil.copytree(splits[0], copy)
    record = splitmeta.build_record_path(copy)
    record.write_text(body)
    with pytest.raises(LayoutError, match="build record") as info:
        read_finished_split(copy)
    assert str(record) in str(info.value)
