import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from ul14tools.cli import main
from ul14tools.fixtures import write_predictions_csv
from ul14tools.layout import read_test_split
from ul14tools.splitmeta import manifest_path

UL14 = Path(sys.executable).with_name("ul14")


@pytest.mark.parametrize("command", [[], ["score"], ["fixture"], ["manifest"], ["demo"], ["synth"],
                                     ["build"], ["validate"], ["predict"], ["overlay"], ["leaderboard"],
                                     ["leaderboard", "add"], ["leaderboard", "render"], ["export"],
                                     ["export", "mcap"], ["train"], ["models"], ["models", "summary"]])
def test_every_command_has_help(command):
    exe = [str(UL14)] if UL14.exists() else [sys.executable, "-m", "ul14tools.cli"]
    done = subprocess.run(exe + command + ["--help"], capture_output=True, text=True)
    assert done.returncode == 0
    assert "usage: ul14" in done.stdout


def test_score_writes_json_csv_plot(capsys, small_split_dir, oracle_csv, tmp_path):
    paths = {k: tmp_path / f"r.{k}" for k in ("json", "csv", "png")}
    code = main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--protocol", "geodesic",
                 "--thresholds", "2.5,5,50", "--json", str(paths["json"]), "--csv", str(paths["csv"]),
                 "--plot", str(paths["png"])])
    assert code == 0
    markdown = capsys.readouterr().out
    for heading in ("### Overall", "### By map size", "### By place", "### By UAV height (m)"):
        assert heading in markdown
    assert "protocol `geodesic`" in markdown and "MA@2.5" in markdown

    result = json.loads(paths["json"].read_text())
    assert result["protocol"] == "geodesic"
    assert result["dataset"]["pairs"] == 144
    assert result["dataset"]["fingerprint"] == read_test_split(small_split_dir).fingerprint()
    assert set(result["overall"]["ma"]) == {"2.5", "5", "50"}
    assert list(result["by_map_size"]) == [str(m) for m in range(700, 1900, 100)]
    assert set(result["by_place"]) == {"Alder", "Birch"} and set(result["by_height"]) == {"80", "90", "100"}
    for group in [result["overall"], *result["by_map_size"].values()]:
        assert 0 <= group["rds"] <= 1 and all(0 <= v <= 1 for v in group["ma"].values())

    rows = list(csv.DictReader(io.StringIO(paths["csv"].read_text())))
    assert len(rows) == 1 + 12 + 2 + 3
    assert float(rows[0]["rds"]) == result["overall"]["rds"]
    assert float(rows[0]["ma@5"]) == result["overall"]["ma"]["5"]

    img = cv2.imread(str(paths["png"]))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 300


def test_score_reports_the_swapped_offset_defect(capsys, make_split, tmp_path):
    split = make_split(seed=9, swap_offsets=True)
    pred = tmp_path / "p.csv"
    rows = [v.label_row for q in split.queries for v in q.views]
    cols = [v.label_col for q in split.queries for v in q.views]
    write_predictions_csv(pred, split, rows, cols)
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(split.root), "--pred", str(pred), "--json", str(out)]) == 0
    markdown = capsys.readouterr().out
    n_bad = json.loads(out.read_text())["dataset"]["inconsistent_views"]
    assert n_bad > 100
    assert f"WARNING: {n_bad} view(s) whose label" in markdown


def test_fixture_and_manifest_commands(capsys, tmp_path):
    dest = tmp_path / "fx"
    assert main(["fixture", str(dest), "--queries", "1", "--views", "3", "--seed", "4"]) == 0
    split = read_test_split(dest)
    assert len(split.queries) == 6 and split.n_views == 18
    assert main(["fixture", str(dest)]) == 2  # never overwrites
    manifest_path(dest).unlink()
    assert main(["manifest", str(dest)]) == 0
    assert json.loads(manifest_path(dest).read_text())["fingerprint"] == split.fingerprint()


def test_bad_thresholds_are_refused(small_split_dir, oracle_csv):
    with pytest.raises(SystemExit) as info:
        main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--thresholds", "3,x"])
    assert info.value.code == 2


def test_demo_runs_and_refuses_foreign_folders(capsys, tmp_path):
    from ul14tools.demo import run_demo
    from ul14tools.synth.tree import SynthSpec

    out = tmp_path / "demo"
    small = SynthSpec(places=2, queries=1, world_px=1024, uav_size=128)
    summary = run_demo(out, synth=small, workers=1, models=False)
    assert set(summary) == {"center", "random", "ncc", "sift"}
    for method in summary:
        assert 0 < summary[method]["overall"]["rds"] < 1
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (out / "results" / "center-ma.png").is_file()
    assert (out / "leaderboard" / "index.html").is_file()
    assert len(list((out / "leaderboard" / "entries").glob("*.json"))) == 4
    assert len(list(out.glob("replay-*.mcap"))) == 1
    run_demo(out, synth=small, workers=1, models=False)  # its own folder may be rewritten
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep")
    assert main(["demo", "--out", str(foreign)]) == 2
    assert (foreign / "precious.txt").read_text() == "keep"
