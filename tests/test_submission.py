"""Every kind of bad submission is refused with the line and the problem, exit 2, no output."""
import json
import re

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
    items[4]["UAV_filename"] = ["nowhere.jpg"]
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
    assert code == 2 and "it is the input" in capsys.readouterr().err
    assert oracle_csv.read_bytes() == before


# --- numbers: plain notation only, finite, and degrees within range ---------------------------

def _latlon_rows(truth):
    lat, lon = geo.pixel_to_latlon(truth.label_row, truth.label_col, *truth.corners(),
                                   truth.height, truth.width)
    return [[q, s, repr(float(a)), repr(float(b))] for (q, s), a, b in zip(truth.keys, lat, lon)]


@pytest.mark.parametrize("value", ["1_0", "1__0", "\u0661\u0660", "0x1a", "1e5_0", "1.2.3"])
def test_python_only_number_spellings_are_refused(capsys, small_split_dir, small_truth, tmp_path, value):
    rows = _rows(small_truth)
    rows[5][2] = value
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert f"line 7: column 'row': {value!r} is not a number" in err


def test_plain_and_scientific_notation_are_read(small_truth, tmp_path):
    rows = _rows(small_truth)
    rows[0][2:] = [f" {small_truth.label_row[0]:e} ", f"+{small_truth.label_col[0]:.1f}"]
    raw = read_predictions(write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows))
    assert (raw.a[0], raw.b[0]) == (small_truth.label_row[0], small_truth.label_col[0])


@pytest.mark.filterwarnings("error")  # 1e308 used to be scored, with an overflow warning
@pytest.mark.parametrize("column, value, expected", [
    (2, "1e308", "column 'lat': 1e+308 is outside [-90, 90] degrees"),
    (2, "-90.5", "column 'lat': -90.5 is outside [-90, 90] degrees"),
    (3, "180.01", "column 'lon': 180.01 is outside [-180, 180] degrees"),
    (3, "1e999", "column 'lon': '1e999' is not finite"),
])
def test_latlon_must_be_finite_degrees(capsys, small_split_dir, small_truth, tmp_path, column, value,
                                       expected):
    rows = _latlon_rows(small_truth)
    rows[0][column] = value
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "lat", "lon"], rows)
    assert f"line 2: {expected}" in _refused(capsys, small_split_dir, pred, tmp_path)


def test_huge_pixel_position_is_outside_the_image(small_truth, tmp_path):
    rows = _rows(small_truth)
    rows[0][2] = "1e308"
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    with pytest.raises(SubmissionError, match="line 2: row 1e\\+308, col .* is outside the 64 x 64"):
        align(read_predictions(pred), small_truth, PROTOCOLS["ul14"])


# --- JSON: numbers are JSON numbers, keys are given once ----------------------------------------

def _jsonl_lines(truth):
    return [json.dumps({"query": q, "satellite": s, "row": float(r), "col": float(c)})
            for (q, s), r, c in zip(truth.keys, truth.label_row, truth.label_col)]


def test_jsonl_number_given_as_a_string_is_refused(small_truth, tmp_path):
    lines = _jsonl_lines(small_truth)
    lines[2] = lines[2].replace('"row": ', '"row": "').replace(', "col"', '", "col"')
    path = tmp_path / "p.jsonl"
    path.write_text("\n".join(lines))
    with pytest.raises(SubmissionError, match=r"line 3: column 'row': '\d+\.0' is a string, not a number"):
        read_predictions(path)


def test_jsonl_repeated_key_is_refused(small_truth, tmp_path):
    lines = _jsonl_lines(small_truth)
    lines[4] = lines[4][:-1] + ', "row": 1.0}'
    path = tmp_path / "p.jsonl"
    path.write_text("\n".join(lines))
    with pytest.raises(SubmissionError) as info:
        read_predictions(path)
    assert "line 5: key(s) given twice: 'row'" in str(info.value)
    assert info.value.counts == {"repeated key": 1}


# --- CSV that cannot be read at all -------------------------------------------------------------

def _csv_text(truth, mutate_line=None, mutation=None):
    lines = ["query,satellite,row,col"] + [",".join(r) for r in _rows(truth)]
    if mutate_line is not None:
        lines[mutate_line - 1] = mutation(lines[mutate_line - 1])
    return "\n".join(lines) + "\n"


def test_stray_quote_beyond_the_field_limit_exits_2(capsys, small_split_dir, small_truth, tmp_path):
    pred = tmp_path / "p.csv"
    pred.write_text(_csv_text(small_truth, 5, lambda line: '"' + line) + ("x" * 1000 + "\n") * 200)
    err = _refused(capsys, small_split_dir, pred, tmp_path)
    assert "line 5: not readable as CSV: field larger than field limit" in err
    assert "Traceback" not in err


def test_unclosed_quote_at_the_end_is_named(small_truth, tmp_path):
    pred = tmp_path / "p.csv"
    pred.write_text(_csv_text(small_truth, 140, lambda line: line.replace(",", ',"', 1)))
    with pytest.raises(SubmissionError, match="line 140: not readable as CSV: unexpected end of data"):
        read_predictions(pred)


def test_text_after_a_closing_quote_is_refused(small_truth, tmp_path):
    pred = tmp_path / "p.csv"
    pred.write_text(_csv_text(small_truth, 3, lambda line: '"Alder"_80_0' + line[len("Alder_80_0"):]))
    with pytest.raises(SubmissionError, match="line 3: not readable as CSV: ',' expected after '\"'"):
        read_predictions(pred)


def test_line_that_is_not_utf8_is_named(small_truth, tmp_path):
    pred = tmp_path / "p.csv"
    pred.write_bytes(_csv_text(small_truth).encode().replace(b"Birch_80_0,0.jpg", b"Birch_80_0,\xff.jpg"))
    with pytest.raises(SubmissionError, match=r"line \d+: not UTF-8 text"):
        read_predictions(pred)


def test_quoted_field_spanning_lines_is_named_by_its_first_line(small_truth, tmp_path):
    pred = tmp_path / "p.csv"
    pred.write_text(_csv_text(small_truth, 4, lambda line: line.replace("Alder_80_0", '"Alder\n_80_0"')))
    raw = read_predictions(pred)
    assert raw.keys[2] == ("Alder\n_80_0", "2.jpg")
    assert raw.lines[1:4] == ["line 3", "line 4", "line 6"]


# --- reading is bounded -------------------------------------------------------------------------

def test_many_more_rows_than_pairs_stop_reading(small_truth, tmp_path):
    """A file with 50 times the data set's pairs is refused at the first row beyond them, with
    the rows read so far named (here duplicates); a line past that point is never read."""
    n = len(small_truth)
    row = ",".join(_rows(small_truth)[0]) + "\n"
    pred = tmp_path / "p.csv"
    pred.write_bytes(("query,satellite,row,col\n" + row * (50 * n)).encode() + b"\xff,\xff,1,1\n")
    raw = read_predictions(pred, max_rows=n)
    assert raw.stopped_at == f"line {n + 2}" and len(raw.keys) == n
    with pytest.raises(SubmissionError) as bounded:
        align(raw, small_truth, PROTOCOLS["ul14"])
    assert bounded.value.counts == {"duplicate pair": n - 1, "too many rows": 1}
    assert f"line {n + 2}: more predictions than the data set's {n} pairs" in str(bounded.value)
    with pytest.raises(SubmissionError) as unbounded:
        read_predictions(pred)
    assert f"line {50 * n + 2}: not UTF-8 text" in str(unbounded.value)


def test_reading_stops_after_max_problems(monkeypatch, small_truth, tmp_path):
    from ul14tools.scoring import submission

    monkeypatch.setattr(submission, "MAX_PROBLEMS", 7)
    rows = [[q, s, "x", "1"] for q, s in small_truth.keys]
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows)
    with pytest.raises(SubmissionError) as info:
        read_predictions(pred)
    assert info.value.counts == {"non-numeric value": 7}
    assert info.value.problems[-1].endswith("line 9: stopped reading after 7 problems")


def test_overlong_line_is_refused_unread(monkeypatch, small_truth, tmp_path):
    from ul14tools.scoring import submission

    monkeypatch.setattr(submission, "MAX_LINE_BYTES", 100)
    pred = tmp_path / "p.csv"
    pred.write_text(_csv_text(small_truth, 6, lambda line: line + "0" * 200))
    with pytest.raises(SubmissionError, match="line 6: longer than 100 bytes"):
        read_predictions(pred)


# --- the authors' GPS_pred_gt.json --------------------------------------------------------------

def _authors_items(truth, batch_size=8, drop=0):
    """Items as the authors' newest test_meter.py (DRL) writes them: one per pair, in loader
    order, each holding the path lists of its whole batch (its own paths at its index in it)."""
    lat, lon = geo.pixel_to_latlon(truth.label_row, truth.label_col, *truth.corners(),
                                   truth.height, truth.width)
    keys = list(truth.keys)[: len(truth) - drop]
    items = []
    for start in range(0, len(keys), batch_size):
        batch = keys[start:start + batch_size]
        uav = [f"/data/test/{q}/UAV/0.JPG" for q, _ in batch]
        sat = [f"/data/test/{q}/Satellite/{s}" for q, s in batch]
        for i in range(start, start + len(batch)):
            items.append({"GT_GPS": [0.0, 0.0], "Pred_GPS": [float(lon[i]), float(lat[i])],
                          "UAV_filename": uav, "Satellite_filename": sat, "mapsize": 700.0,
                          "drone_in_satellite_relative_position": [0.1, -0.2],
                          "Satellite_GPS_info": [0.0, 0.0, 0.0, 0.0]})
    return items, lat


def _write_items(tmp_path, items):
    path = tmp_path / "GPS_pred_gt_filterR-5.json"
    path.write_text(json.dumps(items, indent=4))
    return path


def test_authors_batch_lists_are_read_as_they_write_them(capsys, small_split_dir, small_truth, tmp_path):
    items, lat = _authors_items(small_truth)
    path = _write_items(tmp_path, items)
    aligned = align(read_predictions(path), small_truth, PROTOCOLS["ul14"])
    np.testing.assert_array_equal(aligned.a, lat)
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(path), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["overall"]["rds"] == pytest.approx(1.0, abs=1e-9)


def test_authors_single_paths(small_truth, tmp_path):
    items, lat = _authors_items(small_truth, batch_size=1)
    for item in items:
        item["UAV_filename"], = item["UAV_filename"]
        item["Satellite_filename"], = item["Satellite_filename"]
    aligned = align(read_predictions(_write_items(tmp_path, items)), small_truth, PROTOCOLS["ul14"])
    np.testing.assert_array_equal(aligned.a, lat)


def test_authors_short_last_batch(small_truth, tmp_path):
    items, lat = _authors_items(small_truth, drop=5)  # 139 items: the last batch holds 3
    assert len(items[-1]["UAV_filename"]) == 3
    aligned = align(read_predictions(_write_items(tmp_path, items)), small_truth, PROTOCOLS["ul14"],
                    allow_missing=True)
    assert aligned.covered.sum() == len(small_truth) - 5
    np.testing.assert_array_equal(aligned.a[aligned.covered], lat[: len(small_truth) - 5])


def _drop_item(items, i):
    del items[i]


def _shorten_uav_list(items, i):
    items[i]["UAV_filename"] = items[i]["UAV_filename"][:-1]


def _shorten_batch(items, first, n):
    for item in items[first:first + 8]:
        item["UAV_filename"] = item["UAV_filename"][:n]
        item["Satellite_filename"] = item["Satellite_filename"][:n]


@pytest.mark.parametrize("mutate, expected", [
    (lambda items: _drop_item(items, 3),
     "item 8: UAV_filename/Satellite_filename batch lists do not fit: its path lists differ from "
     "those of item 1 of the same batch of items 1-8"),
    (lambda items: _drop_item(items, -1),
     "item 143: the last batch (from item 137) lists 8 paths, but the file ends after 7 of its items"),
    (lambda items: _shorten_uav_list(items, 9),
     "item 10: UAV_filename lists 7 path(s), Satellite_filename 8"),
    (lambda items: _shorten_batch(items, 16, 6),
     "item 23: UAV_filename/Satellite_filename batch lists do not fit: is entry 7 of its batch of "
     "items 17-24, but the batch lists only 6 path(s)"),
    (lambda items: _shorten_batch(items, 16, 8) or items[24].update(UAV_filename=["a"] * 9,
                                                                   Satellite_filename=["b"] * 9),
     "item 25: UAV_filename/Satellite_filename batch lists do not fit: lists 9 paths, more than the "
     "batch size 8 set by the first item"),
    (lambda items: items[40].update(UAV_filename="/d/Alder_80_0/UAV/0.JPG",
                                    Satellite_filename="/d/Alder_80_0/Satellite/0.jpg"),
     "item 41: gives single paths, but item 1 gives batch lists"),
])
def test_authors_batch_lists_that_do_not_fit(small_truth, tmp_path, mutate, expected):
    items, _ = _authors_items(small_truth)
    mutate(items)
    with pytest.raises(SubmissionError) as info:
        read_predictions(_write_items(tmp_path, items))
    assert expected in str(info.value)


def test_authors_short_batch_must_be_the_last(small_truth, tmp_path):
    items, _ = _authors_items(small_truth)
    _shorten_batch(items, 0, 8)
    for item in items[8:16]:  # a batch of 5 in the middle, its items 6-8 removed
        for key in ("UAV_filename", "Satellite_filename"):
            item[key] = item[key][:5]
    del items[13:16]
    with pytest.raises(SubmissionError) as info:
        read_predictions(_write_items(tmp_path, items))
    assert "item 14: UAV_filename/Satellite_filename batch lists do not fit: its path lists " \
        "differ from those of item 9 of the same batch of items 9-16" in info.value.problems[0]
    assert "item 17: UAV_filename/Satellite_filename batch lists do not fit: follows the batch of " \
        "items 9-13, which lists only 5 path(s) and so must be the last" in info.value.problems[3]
    assert len(info.value.problems) == 4  # items 14-16, then 17; said once, not for every batch


def test_authors_satellite_of_another_query(small_truth, tmp_path):
    items, _ = _authors_items(small_truth, batch_size=1)
    items[2]["Satellite_filename"] = ["/data/test/Birch_80_0/Satellite/2.jpg"]
    with pytest.raises(SubmissionError, match="item 3: Satellite_filename '/data/test/Birch_80_0/"
                                              "Satellite/2.jpg' is not in the query folder 'Alder_80_0'"):
        read_predictions(_write_items(tmp_path, items))


def test_authors_prediction_given_as_a_string(small_truth, tmp_path):
    items, _ = _authors_items(small_truth)
    items[9]["Pred_GPS"][1] = "200"
    with pytest.raises(SubmissionError,
                       match=r"item 10: column 'Pred_GPS\[1\]': '200' is a string, not a number"):
        read_predictions(_write_items(tmp_path, items))


def test_authors_repeated_key_is_named_with_its_item(small_truth, tmp_path):
    items, _ = _authors_items(small_truth, batch_size=1)
    text = json.dumps(items, indent=1)
    marker = '"mapsize": 700.0'
    at = [i for i in range(len(text)) if text.startswith(marker, i)][6]  # in item 7
    path = tmp_path / "GPS_pred_gt.json"
    path.write_text(text[:at] + '"Pred_GPS": [1, 2], ' + text[at:])
    with pytest.raises(SubmissionError) as info:
        read_predictions(path)
    assert "item 7: key(s) given twice: 'Pred_GPS'" in str(info.value)
    assert info.value.counts == {"repeated key": 1}


def test_authors_truncated_file_names_the_item(small_truth, tmp_path):
    items, _ = _authors_items(small_truth)
    path = tmp_path / "GPS_pred_gt.json"
    text = json.dumps(items)
    path.write_text(text[: len(text) // 2])
    with pytest.raises(SubmissionError) as info:
        read_predictions(path)
    assert info.value.counts == {"malformed JSON": 1}
    assert re.search(r"GPS_pred_gt.json: item (72|73): malformed JSON: .* \(line 1\)", str(info.value))


def test_authors_loader_label_rounding_is_documented():
    """Their loader turns a label X of a 400-pixel view into int(X / 400 * 400): some move."""
    from pathlib import Path

    moved = [x for x in range(400) if int(x / 400 * 400) != x]
    assert len(moved) == 18
    doc = " ".join((Path(__file__).parents[1] / "docs" / "metrics.md").read_text().split())
    assert "18 of the 400 possible values" in doc
    assert ", ".join(map(str, moved)) in doc


def test_huge_integers_are_reported_not_raised(small_split_dir, small_truth, tmp_path, capsys):
    from ul14tools.cli import main

    lines = [json.dumps({"query": q, "satellite": s, "row": 1.0, "col": 1.0}) for q, s in small_truth.keys]
    lines[2] = lines[2].replace('"row": 1.0', '"row": ' + "9" * 400)
    pred = tmp_path / "p.jsonl"
    pred.write_text("\n".join(lines) + "\n")
    assert main(["score", "--data", str(small_split_dir), "--pred", str(pred)]) == 2
    assert "line 3: column 'row'" in capsys.readouterr().err


def test_a_few_rows_too_many_are_each_named_with_the_true_pair_count(small_split_dir, small_truth, tmp_path, capsys):
    n = len(small_truth)
    rows = _rows(small_truth) + _rows(small_truth)[:1200 - n] * 10
    pred = write_rows(tmp_path / "p.csv", ["query", "satellite", "row", "col"], rows[:n + 1200])
    assert main(["score", "--data", str(small_split_dir), "--pred", str(pred)]) == 2
    err = capsys.readouterr().err
    assert f"more predictions than the data set's {n} pairs" in err and "duplicate pair: 1000" in err


# --- writing a pixel CSV ------------------------------------------------------------------------

def test_written_csv_reads_back_the_same_floats(small_truth, tmp_path):
    from ul14tools.scoring.submission import write_predictions_csv

    rng = np.random.default_rng(8)
    rows, cols = rng.uniform(0, 64, (2, len(small_truth)))
    path = tmp_path / "p.csv"
    write_predictions_csv(path, [(q, s, r, c) for (q, s), r, c in zip(small_truth.keys, rows, cols)])
    raw = read_predictions(path)
    assert raw.kind == "pixel" and raw.keys == list(small_truth.keys)
    assert raw.a.tolist() == rows.tolist() and raw.b.tolist() == cols.tolist()


def test_written_csv_holds_repr_by_default_and_the_format_asked_for(tmp_path):
    from ul14tools.scoring.submission import write_predictions_csv

    rows = [("A_80_0", "0.jpg", np.float64(0.1), 2), ("A_80_0", "1.jpg", 1 / 3, np.float32(0.5))]
    write_predictions_csv(tmp_path / "repr.csv", rows)
    write_predictions_csv(tmp_path / "2f.csv", rows, float_format=".2f")
    assert (tmp_path / "repr.csv").read_text() == \
        "query,satellite,row,col\nA_80_0,0.jpg,0.1,2.0\nA_80_0,1.jpg,0.3333333333333333,0.5\n"
    assert (tmp_path / "2f.csv").read_text() == \
        "query,satellite,row,col\nA_80_0,0.jpg,0.10,2.00\nA_80_0,1.jpg,0.33,0.50\n"


def test_a_name_with_a_comma_is_quoted_and_reads_back(tmp_path):
    from ul14tools.scoring.submission import write_predictions_csv

    path = tmp_path / "p.csv"
    write_predictions_csv(path, [('Ash,"Oak"_80_0', "0.jpg", 1.5, 2.5)])
    assert path.read_text().splitlines()[1] == '"Ash,""Oak""_80_0",0.jpg,1.5,2.5'
    assert read_predictions(path).keys == [('Ash,"Oak"_80_0', "0.jpg")]


def test_fixture_predictions_of_the_wrong_length_write_nothing(small_split_dir, tmp_path):
    from ul14tools.fixtures import write_predictions_csv
    from ul14tools.layout import read_test_split

    path = tmp_path / "p.csv"
    with pytest.raises(ValueError):
        write_predictions_csv(path, read_test_split(small_split_dir), [1.0, 2.0], [1.0, 2.0])
    assert not path.exists()


def test_authors_path_parts_are_those_of_pathlib_for_every_short_path():
    """path_parts splits by hand for speed; it must give PurePosixPath's parts (either separator)."""
    import itertools
    from pathlib import PurePosixPath

    from ul14tools.scoring.authors_json import path_parts

    pieces = ["/", "\\", ".", "..", "UAV", "//", "", " "]
    for k in range(1, 5):
        for combo in itertools.product(pieces, repeat=k):
            text = "".join(combo)
            assert path_parts(text) == PurePosixPath(text.replace("\\", "/")).parts, text
