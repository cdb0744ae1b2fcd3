"""``ul14 validate``: structure, our build's state, full decoding, views per query."""
import json
import os
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from ul14tools import splitmeta
from ul14tools.cli import main
from ul14tools.layout import read_test_split
from ul14tools.manifest import find_manifest, plan_path, write_plan
from ul14tools.scoring.truth import GroundTruth
from ul14tools.validate import decode_problem, validate_split

VIEWS = (700, 800, 900)


@pytest.fixture
def split(make_split):
    """A fresh fixture split (6 queries x 3 views) with its manifest, as a build leaves it."""
    return make_split(seed=5, queries_per_group=1, map_sizes=VIEWS).root


@pytest.fixture
def downloaded(make_split):
    """A split without any ul14tools metadata, like the released UL14 data."""
    root = make_split(seed=6, queries_per_group=1, map_sizes=VIEWS, write_manifest=False).root
    assert not splitmeta.meta_dir(root).exists()
    return root


def _kinds(report) -> set[str]:
    return {kind for kind, _ in report.problems}


def _messages(report, kind) -> str:
    return "\n".join(m for k, m in report.problems if k == kind)


def _record(root, place=splitmeta.build_record_path, views=VIEWS):
    path = place(root)
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps({"kind": "test", "map_sizes": list(views)}))
    return path


def _queries(root) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))


def _built(root, planned=()):
    """``root`` as our builder leaves it: record and plan; ``planned``: more planned queries,
    never built."""
    _record(root)
    write_plan(root, _queries(root) + list(planned))


def _truncate(path, keep):
    data = path.read_bytes()
    path.write_bytes(data[:keep])


def test_fixture_split_is_sound(split):
    report = validate_split(split)
    assert report.ok, report.summary()
    assert (report.queries, report.views) == (6, 18)


def test_downloaded_split_without_metadata_is_validated_as_it_is(downloaded):
    report = validate_split(downloaded)
    assert report.ok, report.summary()


# --- our build's state -----------------------------------------------------------------------

def test_build_record_without_manifest_is_an_unfinished_build(split):
    _record(split)
    splitmeta.manifest_path(split).unlink()
    shutil.rmtree(split / "Birch_90_0")
    report = validate_split(split)
    assert "unfinished build" in _kinds(report)
    msg = _messages(report, "unfinished build")
    assert str(splitmeta.build_record_path(split)) in msg and "no manifest" in msg
    assert "5 query folders present" in msg


def test_legacy_build_record_without_manifest_is_an_unfinished_build(split):
    _record(split, place=lambda root: splitmeta.legacy(splitmeta.build_record_path(root)))
    splitmeta.manifest_path(split).unlink()
    report = validate_split(split)
    assert f"{split / 'build.json'} but no manifest" in _messages(report, "unfinished build")


def test_unfinished_build_says_what_the_reports_planned(split):
    _record(split)
    splitmeta.manifest_path(split).unlink()
    for shard in ((1, 2), (2, 2)):
        splitmeta.report_path(split, shard).write_text(json.dumps({"planned": 9, "built": 3}))
    msg = _messages(validate_split(split), "unfinished build")
    assert "build-report-1of2.json, build-report-2of2.json: 9 queries planned" in msg
    assert "6 query folders present" in msg


def test_complete_build_is_not_unfinished(split):
    _built(split)
    report = validate_split(split)
    assert report.ok, report.summary()


def test_a_manifest_over_an_unfinished_build_does_not_hide_it(split):
    _built(split, planned=["Birch_90_7", "Cedar_80_3"])  # the manifest is there, as if by hand
    msg = _messages(validate_split(split), "unfinished build")
    assert f"{split}: 2 of the 8 queries planned in {plan_path(split)} are not on disk " \
           "(Birch_90_7, Cedar_80_3): the build did not finish" in msg


def test_a_query_folder_the_build_did_not_plan_is_named(split):
    _built(split)
    shutil.copytree(split / "Alder_90_0", split / "Alder_90_7")
    assert f"{split / 'Alder_90_7'}: not a query of the build planned in {plan_path(split)}" \
        in _messages(validate_split(split), "unfinished build")


def test_an_earlier_versions_build_is_checked_against_its_newest_report(split):
    _record(split, place=lambda root: splitmeta.legacy(splitmeta.build_record_path(root)))
    old, new = splitmeta.report_path(split, (1, 2)), splitmeta.report_path(split, (2, 2))
    old.write_text(json.dumps({"planned": 6, "built": 3}))
    new.write_text(json.dumps({"planned": 9, "built": 3}))
    os.utime(old, ns=(1, 1))  # the newest run planned 9
    msg = _messages(validate_split(split), "unfinished build")
    assert f"{split}: 6 query folders on disk, 9 planned ({new}): the build did not finish" in msg


def test_a_build_record_that_says_nothing_of_its_plan_is_not_taken_for_finished(split):
    _record(split)
    assert "no plan.json or build report says what the build planned: cannot tell whether it " \
           "finished" in _messages(validate_split(split), "unfinished build")


def test_a_damaged_plan_record_is_named(split):
    _built(split)
    plan_path(split).write_text('{"format": "ul14tools-plan/1", "queries": "all"}')
    assert f"{plan_path(split)}: not a ul14tools-plan/1 plan record" in \
        _messages(validate_split(split), "unfinished build")


# --- `ul14 manifest` writes none for an unfinished build -------------------------------------

def test_manifest_command_refuses_an_unfinished_build(split, capsys):
    _built(split, planned=["Birch_90_7"])
    splitmeta.manifest_path(split).unlink()
    assert main(["manifest", str(split)]) == 2
    err = capsys.readouterr().err
    assert f"refusing to write a manifest for {split}, an unfinished ul14 build" in err
    assert "Birch_90_7" in err and "run the same `ul14 build` again" in err
    assert find_manifest(split) is None


def test_manifest_command_refuses_an_earlier_versions_unfinished_build(split, capsys):
    legacy = _record(split, place=lambda root: splitmeta.legacy(splitmeta.build_record_path(root)))
    splitmeta.manifest_path(split).unlink()
    assert main(["manifest", str(split)]) == 2
    assert f"build record {legacy}, but no plan.json or build report" in capsys.readouterr().err
    assert find_manifest(split) is None


def test_manifest_command_writes_the_manifest_of_a_finished_build(split):
    _built(split)
    before = splitmeta.manifest_path(split).read_bytes()
    splitmeta.manifest_path(split).unlink()
    assert main(["manifest", str(split)]) == 0
    assert splitmeta.manifest_path(split).read_bytes() == before


def test_manifest_command_writes_the_manifest_of_a_downloaded_split(downloaded):
    assert main(["manifest", str(downloaded)]) == 0
    assert validate_split(downloaded).ok and find_manifest(downloaded) is not None


def test_manifest_names_a_missing_query_folder(split):
    shutil.rmtree(split / "Alder_90_0")
    msg = _messages(validate_split(split), "manifest disagrees with disk")
    assert f"{split / 'Alder_90_0'}: recorded in {splitmeta.manifest_path(split)}, missing on disk" in msg


def test_manifest_names_an_extra_query_folder(split):
    shutil.copytree(split / "Alder_90_0", split / "Alder_90_7")
    msg = _messages(validate_split(split), "manifest disagrees with disk")
    assert f"{split / 'Alder_90_7'}: on disk, not recorded in" in msg


def test_manifest_names_an_image_whose_byte_count_changed(split):
    img = split / "Birch_80_0" / "Satellite" / "1.jpg"
    size = img.stat().st_size
    with open(img, "ab") as f:
        f.write(b"\0" * 10)  # still decodes: libjpeg ignores what follows the end marker
    msg = _messages(validate_split(split), "manifest disagrees with disk")
    assert f"{img}: {size + 10} bytes, {splitmeta.manifest_path(split)} records {size}" in msg


def test_manifest_names_an_image_it_does_not_record(split):
    extra = split / "Birch_80_0" / "Satellite" / "9.jpg"
    shutil.copy(split / "Birch_80_0" / "Satellite" / "0.jpg", extra)
    assert f"{extra}: on disk, not recorded in" in _messages(validate_split(split),
                                                              "manifest disagrees with disk")


def test_manifest_fingerprint_must_match_the_ground_truth(split):
    labels = split / "Alder_80_0" / "labels.json"
    data = json.loads(labels.read_text())
    data["0.jpg"] = [data["0.jpg"][0], (data["0.jpg"][1] + 1) % 64]
    labels.write_text(json.dumps(data))
    msg = _messages(validate_split(split, tolerance_px=1e9), "manifest disagrees with disk")
    assert "fingerprint" in msg and "differs from that of the ground truth on disk" in msg


def test_unreadable_manifest_is_a_problem(split):
    splitmeta.manifest_path(split).write_text("{broken")
    msg = _messages(validate_split(split), "manifest disagrees with disk")
    assert f"{splitmeta.manifest_path(split)}: malformed JSON" in msg


def test_views_per_query_come_from_the_build_record(split):
    _record(split, views=(700, 800))
    assert "3 views, expected 2" in _messages(validate_split(split), "views per query")


def test_views_per_query_come_from_a_legacy_build_record(split):
    _record(split, place=lambda root: splitmeta.legacy(splitmeta.build_record_path(root)),
            views=(700, 800, 900, 1000))
    assert "3 views, expected 4" in _messages(validate_split(split), "views per query")


# --- every image decodes completely ----------------------------------------------------------

def test_truncated_jpeg_does_not_decode(downloaded):
    img = downloaded / "Alder_80_0" / "Satellite" / "2.jpg"
    _truncate(img, img.stat().st_size * 2 // 3)
    assert cv2.imread(str(img)) is not None  # OpenCV only warns: the reason for this check
    msg = _messages(validate_split(downloaded), "image does not decode")
    assert f"{img}: JPEG error: Premature end of JPEG file" in msg


def test_zeroed_jpeg_does_not_decode(downloaded):
    img = downloaded / "Birch_100_0" / "Satellite" / "0.jpg"
    img.write_bytes(bytes(img.stat().st_size))
    msg = _messages(validate_split(downloaded), "image does not decode")
    assert str(img) in msg and "not a JPEG file" in msg


def test_truncated_uav_image_does_not_decode(split):
    img = split / "Alder_100_0" / "UAV" / "0.JPG"
    _truncate(img, img.stat().st_size // 2)
    assert f"{img}: JPEG error" in _messages(validate_split(split), "image does not decode")


def test_truncated_png_does_not_decode(tmp_path):
    path = tmp_path / "a.png"
    rng = np.random.default_rng(0)
    cv2.imwrite(str(path), rng.integers(0, 256, (64, 64, 3), dtype=np.uint8))
    _truncate(path, path.stat().st_size // 2)
    kind, msg = decode_problem(path)
    assert kind == "image does not decode" and msg.startswith(f"{path}: ") and "end of file" in msg


def test_truncated_png_view_does_not_decode(downloaded):
    folder = downloaded / "Alder_90_0"
    for name in ("labels.json", "GPS_info.json"):
        (folder / name).write_text((folder / name).read_text().replace('"1.jpg"', '"1.png"'))
    png = folder / "Satellite" / "1.png"
    cv2.imwrite(str(png), cv2.imread(str(folder / "Satellite" / "1.jpg")))
    (folder / "Satellite" / "1.jpg").unlink()
    _truncate(png, png.stat().st_size // 2)
    assert str(png) in _messages(validate_split(downloaded), "image does not decode")


def test_sound_image_decodes_at_its_declared_size(tmp_path):
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), np.zeros((20, 30, 3), np.uint8))
    assert decode_problem(path, (20, 30)) is None
    assert decode_problem(path, (30, 20)) == ("image size differs",
                                              f"{path}: decodes to 30 x 20, declared 20 x 30")


# --- structure: only query folders in a split ------------------------------------------------

def test_file_in_place_of_a_query_folder(split):
    shutil.rmtree(split / "Birch_80_0")
    (split / "Birch_80_0").write_text("not a folder")
    msg = _messages(validate_split(split), "structure")
    assert f"{split / 'Birch_80_0'}: not a query folder but a file" in msg


def test_folder_not_named_like_a_query(split):
    (split / "notes").mkdir()
    msg = _messages(validate_split(split), "structure")
    assert f"{split / 'notes'}: query folder name 'notes' is not <Place>_<Height>_<Index>" in msg


def test_legacy_metadata_in_the_split_folder_is_named(split):
    splitmeta.manifest_path(split).rename(split / "manifest.json")
    (split / "build-report.json").write_text("{}")
    report = validate_split(split)
    msg = _messages(report, "metadata in the split folder")
    assert f"{split / 'manifest.json'}: ul14tools metadata at its old place; move it into" in msg
    assert f"{split / 'build-report.json'}" in msg
    assert "structure" not in _kinds(report)  # recognised, not taken for a stray query


def test_dot_named_entries_are_ignored(split):
    (split / ".DS_Store").write_bytes(b"\0")
    (split / ".cache").mkdir()
    report = validate_split(split)
    assert report.ok, report.summary()


# --- names that are not UTF-8 ----------------------------------------------------------------

def test_validate_names_a_non_utf8_query_folder(split, capsys):
    os.mkdir(os.path.join(os.fsencode(split), b"Alder_80_\xff1"))
    assert main(["validate", str(split)]) == 1
    out = capsys.readouterr().out
    assert "entry b'Alder_80_\\xff1': name is not valid UTF-8" in out


def test_validate_names_a_non_utf8_query_folder_with_images(split, capsys):
    shutil.copytree(split / "Alder_80_0", os.fsdecode(os.path.join(os.fsencode(split), b"\xffAlder_80_1")))
    assert main(["validate", str(split)]) == 1
    out = capsys.readouterr().out
    assert "entry b'\\xffAlder_80_1': name is not valid UTF-8" in out


def test_score_refuses_a_non_utf8_query_folder(split, capsys, tmp_path):
    os.mkdir(os.path.join(os.fsencode(split), b"Alder_80_\xff1"))
    pred = tmp_path / "p.csv"
    pred.write_text("query,satellite,row,col\n")
    assert main(["score", "--data", str(split), "--pred", str(pred)]) == 2
    assert "entry b'Alder_80_\\xff1': name is not valid UTF-8" in capsys.readouterr().err


def test_non_utf8_file_in_the_split_folder_is_named(split):
    open(os.path.join(os.fsencode(split), b"x\xff.txt"), "wb").close()
    msg = _messages(validate_split(split), "structure")
    assert "entry b'x\\xff.txt': name is not valid UTF-8; and it is a file" in msg


# --- labels against the UAV's GPS ------------------------------------------------------------

def _misses(report) -> list[str]:
    return [m for k, m in report.problems if k == "label misses the UAV's GPS"]


def test_swapped_corner_offsets_are_named_view_by_view_as_scoring_counts_them(make_split):
    split = make_split(seed=2, queries_per_group=1, map_sizes=VIEWS, swap_offsets=True)
    misses = _misses(validate_split(split.root))
    bad = GroundTruth.from_split(read_test_split(split.root)).inconsistent()
    assert len(misses) == int(bad.sum()) > 0
    q, v = GroundTruth.from_split(split).keys[int(np.flatnonzero(bad)[0])]
    assert any(m.startswith(f"{split.root / q}/Satellite/{v}: label lies ") and
               "px from the UAV's GPS mapped through the corners (tolerance 1.5 px)" in m for m in misses)


def test_a_wide_enough_tolerance_accepts_swapped_corner_offsets(make_split):
    split = make_split(seed=2, queries_per_group=1, map_sizes=VIEWS, swap_offsets=True)
    assert not _misses(validate_split(split.root, tolerance_px=1e6))


def test_a_gps_the_corners_map_to_no_position_is_inconsistent(downloaded):
    # Finite but absurd numbers: (UAV.E - tl_E) / (br_E - tl_E) is inf / inf, NaN, in view 0.
    query = sorted(p for p in downloaded.iterdir() if p.is_dir())[0]
    gps_file = query / "GPS_info.json"
    gps = json.loads(gps_file.read_text())
    gps["UAV"]["E"] = 1e308
    gps["Satellite"]["0.jpg"].update(tl_E=-1e308, br_E=1e308)
    gps_file.write_text(json.dumps(gps))
    misses = _misses(validate_split(downloaded))
    assert f"{query}/Satellite/0.jpg: label cannot be compared with the UAV's GPS mapped through " \
           "the corners (tolerance 1.5 px)" in misses
    assert len(misses) == len(VIEWS)  # the query's other views: inf px
    truth = GroundTruth.from_split(read_test_split(downloaded))
    assert int(truth.inconsistent().sum()) == len(VIEWS)



def test_validating_imports_nothing_of_scoring():
    # the data-set stage stands on its own: scoring depends on it, never the reverse
    code = "import sys, ul14tools.validate; print(sorted(m for m in sys.modules if '.scoring' in m))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# --- train splits (no labels.json anywhere) --------------------------------------------------

@pytest.fixture
def train_split(tmp_path):
    """A released-style train split: UAV image and satellite windows, nothing else."""
    rng = np.random.default_rng(3)
    root = tmp_path / "train"
    for name in ("Alder_80_0", "Alder_90_1", "Birch_100_2"):
        (root / name / "UAV").mkdir(parents=True)
        (root / name / "Satellite").mkdir()
        cv2.imwrite(str(root / name / "UAV" / "0.JPG"), rng.integers(0, 256, (48, 48, 3), dtype=np.uint8))
        for i in range(2):
            cv2.imwrite(str(root / name / "Satellite" / f"{i}.tif"),
                        rng.integers(0, 256, (32, 32, 3), dtype=np.uint8))
    return root


def test_train_split_is_sound(train_split):
    report = validate_split(train_split)
    assert report.ok, report.summary()
    assert (report.queries, report.views) == (3, 6)


def test_train_split_truncated_image_does_not_decode(train_split):
    uav = train_split / "Alder_90_1" / "UAV" / "0.JPG"
    _truncate(uav, uav.stat().st_size // 2)
    sat = train_split / "Birch_100_2" / "Satellite" / "1.tif"
    _truncate(sat, sat.stat().st_size // 2)
    msg = _messages(validate_split(train_split), "image does not decode")
    assert f"{uav}: JPEG error: Premature end of JPEG file" in msg and str(sat) in msg


def test_train_split_file_in_place_of_a_query_folder(train_split):
    shutil.rmtree(train_split / "Alder_80_0")
    (train_split / "Alder_80_0").write_text("")
    report = validate_split(train_split)
    assert f"{train_split / 'Alder_80_0'}: not a query folder but a file" in _messages(report, "structure")
    assert report.queries == 2  # the other queries are still checked


def test_train_split_one_broken_folder_does_not_hide_the_others(train_split):
    (train_split / "Alder_80_0" / "UAV" / "0.JPG").unlink()
    sat = train_split / "Birch_100_2" / "Satellite" / "0.tif"
    sat.write_bytes(bytes(100))
    report = validate_split(train_split)
    assert f"{train_split / 'Alder_80_0' / 'UAV'}: no UAV image" in _messages(report, "structure")
    assert str(sat) in _messages(report, "image does not decode")


def test_train_split_non_utf8_query_folder(train_split, capsys):
    shutil.copytree(train_split / "Alder_80_0",
                    os.fsdecode(os.path.join(os.fsencode(train_split), b"Alder_80_\xff1")))
    assert main(["validate", str(train_split)]) == 1
    assert "entry b'Alder_80_\\xff1': name is not valid UTF-8" in capsys.readouterr().out
