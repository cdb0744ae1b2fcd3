"""The typed report: per-pair results, MA keyed by threshold, and reading a result file back."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ul14tools.scoring import api
from ul14tools.scoring.report import ResultError, read_result, to_dict
from ul14tools.scoring.summary import Report


def test_score_files_is_silent_and_returns_the_per_pair_table(small_split_dir, oracle_csv, small_truth, capsys):
    report = api.score_files(small_split_dir, oracle_csv)
    assert capsys.readouterr().out == ""
    table = report.per_pair
    assert len(table) == len(small_truth) == report.pairs
    assert list(zip(table.query, table.satellite)) == list(small_truth.keys)
    assert np.all(table.error_m < 1e-6) and np.all(table.rds == 1.0)
    assert float(np.mean(table.rds)) == report.overall.rds


def test_ma_is_keyed_by_the_threshold_in_python_and_by_its_string_in_json(small_split_dir, oracle_csv):
    report = api.score_files(small_split_dir, oracle_csv, thresholds=(2.5, 10))
    assert set(report.overall.ma) == {2.5, 10.0} and report.overall.ma[10] == 1.0
    assert set(to_dict(report)["overall"]["ma"]) == {"2.5", "10"}


def test_a_result_file_reads_back_into_the_same_report(small_split_dir, oracle_csv, tmp_path):
    out = tmp_path / "r.json"
    report = api.score_files(small_split_dir, oracle_csv, json_path=out)
    again = Report.from_json(out)
    assert again == report  # per_pair is not compared: a file does not hold it
    assert again.per_pair is None and again.protocol is report.protocol
    assert to_dict(again, submission=str(oracle_csv)) == json.loads(out.read_text())


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format="other"), "not a ul14tools result file"),
    (lambda d: d.pop("overall"), "missing 'overall'"),
    (lambda d: d["protocol_details"].update(earth_radius_m=6371000.0), "other details"),
    (lambda d: d["by_place"]["Alder"].update(rds="high"), r"by_place.Alder.rds: must be a fraction in \[0, 1\], got 'high'"),
])
def test_a_damaged_result_file_is_refused_naming_it(small_split_dir, oracle_csv, tmp_path, edit, message):
    out = tmp_path / "r.json"
    api.score_files(small_split_dir, oracle_csv, json_path=out)
    data = json.loads(out.read_text())
    edit(data)
    out.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message) as info:
        read_result(out)
    assert str(out) in str(info.value)


def test_every_problem_of_a_result_file_is_named_at_once(small_split_dir, oracle_csv, tmp_path):
    out = tmp_path / "r.json"
    api.score_files(small_split_dir, oracle_csv, json_path=out)
    data = json.loads(out.read_text())
    data["overall"]["rds"] = 1.5
    data["by_height"]["80"]["ma"]["3"] = -0.1
    del data["by_map_size"]["700"]["side_m"]
    with pytest.raises(ResultError) as info:
        read_result(data, where="mine.json")
    assert info.value.problems == [
        "mine.json: overall.rds: must be a fraction in [0, 1], got 1.5",
        "mine.json: by_map_size.700: missing 'side_m'",
        "mine.json: by_height.80.ma.3: must be a fraction in [0, 1], got -0.1"]


def test_a_result_file_with_a_repeated_key_is_refused(small_split_dir, oracle_csv, tmp_path):
    out = tmp_path / "r.json"
    api.score_files(small_split_dir, oracle_csv, json_path=out)
    out.write_text(out.read_text().replace('"format"', '"format": "x", "format"', 1))
    with pytest.raises(ResultError, match="unreadable result file: duplicate key 'format'"):
        read_result(out)
