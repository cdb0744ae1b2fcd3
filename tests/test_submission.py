"""Every kind of bad submission is refused with the line and the problem, exit 2, no output."""
import json

import numpy as np
import pytest

from conftest import write_rows
from ul14tools import geo
from ul14tools.cli import main
from ul14tools.errors import SubmissionError
from ul14tools.scoring import PROTOCOLS, align, read_predictions


def _rows(truth, rows=None, cols=None):
    rows = truth.label_row if rows is None else rows
    cols = truth.label_col if cols is None else cols
    return [[q, s, repr(float(r)), repr(float(c))] for (q, s), r, c in zip(truth.keys, rows, cols)]


def _refused(capsys, data, pred, tmp_path, *extra):
    out = tmp_path / "result.json"
    code = main(["score", "--data", str(data), "--pred", str(pred), "--json", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert not out.exists()
    return err


def test_valid_csv_scores(capsys, small_split_dir, oracle_csv, tmp_path):
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["overall"]["rds"] == 1.0


def test_unknown_pair(capsys, small_split_dir, small_truth, tmp_path):
    rows = _rows(small_truth) + [["Nowhere_80_0", "0.jpg", "1", "1"]]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert f"line {len(rows) + 1}: query 'Nowhere_80_0', satellite '0.jpg' is not in the data set" in err
    assert "unknown pair: 1" in err


def test_duplicate_pair(capsys, small_split_dir, small_truth, tmp_path):
    rows = _rows(small_truth)
    rows.insert(5, list(rows[2]))
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert "line 7: query 'Alder_80_0', satellite '2.jpg' already predicted on line 4" in err


def test_missing_pairs_are_refused_or_scored_as_failures(capsys, small_split_dir, small_truth, tmp_path):
    rows = _rows(small_truth)[:-10]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert "missing pair: 10" in err and "no prediction for query 'Birch_100_1', satellite '2.jpg'" in err
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(pred), "--json", str(out),
                 "--allow-missing"]) == 0
    result = json.loads(out.read_text())["overall"]
    assert result["covered"] == len(small_truth) - 10
    assert result["coverage"] == pytest.approx(1 - 10 / len(small_truth))
    assert result["rds"] == pytest.approx(1 - 10 / len(small_truth))


@pytest.mark.parametrize("header, expected", [
    (["query", "satellite", "row"], "missing: col"),
    (["query", "satellite", "row", "col", "score"], "unexpected: score"),
    (["query", "sat", "lat", "lon"], "missing: satellite; unexpected: sat"),
    (["query", "satellite", "row", "row"], "repeated column(s): row"),
])
def test_wrong_or_missing_columns(capsys, small_split_dir, tmp_path, header, expected):
    pred = write_rows(tmp_path / "p.csv", header, [["Alder_80_0", "0.jpg", "1", "1", "1"][: len(header)]])
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert "line 1: " in err and expected in err


def test_ragged_row(capsys, small_split_dir, small_truth, tmp_path):
    rows = _rows(small_truth)
    rows[3] = rows[3][:3]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    assert "line 5: has 3 field(s), the header has 4" in _refused(capsys, small_split_dir, pred, tmp_path)


@pytest.mark.parametrize("value, expected", [
    ("abc", "column 'row': 'abc' is not a number"),
    ("", "column 'row': '' is not a number"),
    ("nan", "column 'row': 'nan' is not finite"),
    ("inf", "column 'row': 'inf' is not finite"),
])
def test_non_numeric_and_non_finite(capsys, small_split_dir, small_truth, tmp_path, value, expected):
    rows = _rows(small_truth)
    rows[10][2] = value
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert f"line 12: {expected}" in err


def test_outside_the_image(capsys, small_split_dir, small_truth, tmp_path):
    rows = _rows(small_truth)
    rows[0][2] = "63.6"  # beyond H - 0.5 for a 64-pixel image
    rows[1][3] = "-0.7"
    rows[2][2] = "63.5"  # exactly on the border: accepted
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert "line 2: row 63.6, col" in err and "outside the 64 x 64 image Alder_80_0/Satellite/0.jpg" in err
    assert "line 3: row" in err and "outside the image: 2" in err
    assert "line 4" not in err


def test_latlon_outside_the_image(small_truth, tmp_path):
    lat, lon = geo.pixel_to_latlon(small_truth.label_row, small_truth.label_col, *small_truth.corners(),
                                   small_truth.height, small_truth.width)
    lat = lat.copy()
    lat[7] = small_truth.br_lat[7] - 0.001
    rows = [[q, s, repr(float(a)), repr(float(b))] for (q, s), a, b in zip(small_truth.keys, lat, lon)]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "lat", "lon"], rows)
    with pytest.raises(SubmissionError, match="line 9: lat .* is outside the 64 x 64 image"):
        align(read_predictions(pred), small_truth, PROTOCOLS["ul14"])


def test_problem_list_is_capped_with_counts(capsys, small_split_dir, small_truth, tmp_path):
    rows = [[q, s, "x", "1"] for q, s in small_truth.keys]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert f"non-numeric value: {len(rows)}" in err and f"... and {len(rows) - 20} more" in err


def test_empty_and_unreadable_files(capsys, small_split_dir, tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "holds no header" in _refused(capsys, small_split_dir, empty, tmp_path)
    header_only = write_rows(tmp_path / "h.csv", ["query", "satellite", "row", "col"], [])
    assert "holds no predictions" in _refused(capsys, small_split_dir, header_only, tmp_path)
    assert "no such file" in _refused(capsys, small_split_dir, tmp_path / "nope.csv", tmp_path)


def test_jsonl_submission(small_split_dir, small_truth, tmp_path):
    lines = [json.dumps({"query": q, "satellite": s, "row": float(r), "col": float(c)})
             for (q, s), r, c in zip(small_truth.keys, small_truth.label_row, small_truth.label_col)]
    good = tmp_path / "p.jsonl"
    good.write_text("\n".join(lines) + "\n")
    aligned = align(read_predictions(good), small_truth, PROTOCOLS["ul14"])
    np.testing.assert_array_equal(aligned.a, small_truth.label_row)
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines[:3] + ["{oops", json.dumps({"query": "A", "satellite": "0.jpg",
                                                                 "lat": 1.0, "lon": 2.0}), "[1, 2]"]))
    with pytest.raises(SubmissionError) as info:
        read_predictions(bad)
    msg = str(info.value)
    assert "line 4: malformed JSON" in msg
    assert "line 5: uses latlon columns, earlier lines use pixel columns" in msg
    assert "line 6: expected a JSON object" in msg


def test_authors_result_file_import(small_split_dir, small_truth, tmp_path):
    lat, lon = geo.pixel_to_latlon(small_truth.label_row, small_truth.label_col, *small_truth.corners(),
                                   small_truth.height, small_truth.width)
    items = [{"GT_GPS": [0, 0], "Pred_GPS": [float(b), float(a)],
              "UAV_filename": [f"/data/FPI/test/{q}/UAV/0.JPG"],
              "Satellite_filename": [f"/data/FPI/test/{q}/Satellite/{s}"], "mapsize": 700}
             for (q, s), a, b in zip(small_truth.keys, lat, lon)]
    path = tmp_path / "GPS_pred_gt.json"
    path.write_text(json.dumps(items))
    raw = read_predictions(path)
    assert raw.kind == "latlon" and raw.keys == list(small_truth.keys)
    aligned = align(raw, small_truth, PROTOCOLS["ul14"])
    np.testing.assert_array_equal(aligned.a, lat)
    items[3]["Pred_GPS"] = [1.0]
    items[4]["UAV_filename"] = "nowhere.jpg"
    path.write_text(json.dumps(items))
    with pytest.raises(SubmissionError) as info:
        read_predictions(path)
    assert "item 4: Pred_GPS must be [lon, lat], got [1.0]" in str(info.value)
    assert "item 5: UAV_filename 'nowhere.jpg' is not <query>/UAV/<image>" in str(info.value)


def test_bad_ground_truth_exits_2(capsys, split_copy, oracle_csv, tmp_path):
    (split_copy / "Alder_80_0" / "labels.json").write_text("[")
    err = _refused(capsys, split_copy, oracle_csv, tmp_path)
    assert "Alder_80_0/labels.json: malformed JSON" in err


def test_outputs_never_overwrite_the_predictions(capsys, small_split_dir, oracle_csv):
    before = oracle_csv.read_bytes()
    code = main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--csv", str(oracle_csv)])
    assert code == 2 and "refusing to overwrite it" in capsys.readouterr().err
    assert oracle_csv.read_bytes() == before
