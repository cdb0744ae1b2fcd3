"""experiments/realism_models.py: the table of models and training-free methods on two worlds,
checked against `ul14 score` of each file and against the paired differences done by hand."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from ul14tools.cli import main
from ul14tools.fixtures import DEFAULT_PLACES, write_predictions_csv
from ul14tools.layout import read_test_split

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "realism_models.py"


def load_script(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))  # as when run: its folder comes first (kept.py)
    spec = importlib.util.spec_from_file_location("realism_models", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def kept_run(folder: Path, split, truth, rng, spread: dict[str, float]) -> Path:
    """A run as experiments/results keeps it: baselines/<method>.csv and two seeds per model,
    each the labels moved by a random offset of up to ``spread[method]`` pixels."""
    def write(path: Path, px: float) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        dr, dc = (rng.uniform(-px, px, len(truth)) for _ in range(2))
        rows = np.clip(truth.label_row + dr, 0, truth.height - 1)
        cols = np.clip(truth.label_col + dc, 0, truth.width - 1)
        write_predictions_csv(path, split, rows, cols)

    for method in ("center", "random", "ncc", "sift"):
        write(folder / "baselines" / f"{method}.csv", spread[method])
    for model in ("fpi", "wamf-fpi"):
        for seed in (0, 1):
            write(folder / "cells" / f"{model}-seed{seed}" / "predictions.csv", spread[model])
    return folder


def rds_of(split_dir: Path, pred: Path, tmp_path: Path) -> float:
    out = tmp_path / f"score-{abs(hash(str(pred)))}.json"
    assert main(["score", "--data", str(split_dir), "--pred", str(pred), "--json", str(out)]) == 0
    return 100 * json.loads(out.read_text())["overall"]["rds"]


def test_the_table_matches_ul14_score_and_the_paired_differences(small_split_dir, small_truth, tmp_path,
                                                                 monkeypatch, capsys):
    split = read_test_split(small_split_dir)
    rng = np.random.default_rng(3)
    flat = kept_run(tmp_path / "flat", split, small_truth, rng,
                    {"center": 30, "random": 40, "ncc": 10, "sift": 1, "fpi": 25, "wamf-fpi": 8})
    ul14 = kept_run(tmp_path / "ul14", split, small_truth, rng,
                    {"center": 30, "random": 40, "ncc": 12, "sift": 6, "fpi": 20, "wamf-fpi": 5})
    out = tmp_path / "out"
    monkeypatch.setattr(sys, "argv", ["realism_models.py", "--data", str(small_split_dir), "--flat", str(flat),
                                      "--ul14", str(ul14), "--out", str(out), "--resamples", "500"])
    assert load_script(monkeypatch).main() == 0
    table = json.loads((out / "results.json").read_text())
    assert (out / "summary.md").read_text() in capsys.readouterr().out
    for world, folder in (("flat", flat), ("ul14", ul14)):
        rows = table["worlds"][world]
        for method in ("center", "random", "ncc", "sift"):
            assert rows[method]["rds"] == pytest.approx(rds_of(small_split_dir, folder / "baselines" /
                                                               f"{method}.csv", tmp_path), abs=1e-9)
        for model in ("fpi", "wamf-fpi"):
            seeds = [rds_of(small_split_dir, folder / "cells" / f"{model}-seed{s}" / "predictions.csv", tmp_path)
                     for s in (0, 1)]
            e = rows[model]
            assert e["rds_per_run"] == pytest.approx(seeds, abs=1e-9)
            assert e["rds"] == pytest.approx(np.mean(seeds), abs=1e-9)
            assert e["rds_sd"] == pytest.approx(np.std(seeds, ddof=1), abs=1e-9)
            assert e["rds_ci95"][0] < e["rds"] < e["rds_ci95"][1]
    for method, e in table["worlds"]["ul14"].items():
        expected = e["rds"] - table["worlds"]["flat"][method]["rds"]
        assert e["vs_flat"]["delta_rds"] == pytest.approx(expected, abs=1e-9)
        if method != "sift":
            expected = e["rds"] - table["worlds"]["ul14"]["sift"]["rds"]
            assert e["vs_sift"]["delta_rds"] == pytest.approx(expected, abs=1e-9)
            assert e["vs_sift"]["ci95"][0] <= expected <= e["vs_sift"]["ci95"][1]
    assert "vs_sift" not in table["worlds"]["ul14"]["sift"]


def test_a_run_missing_a_file_is_refused_naming_it(small_split_dir, small_truth, tmp_path, monkeypatch):
    split = read_test_split(small_split_dir)
    rng = np.random.default_rng(0)
    spread = dict.fromkeys(("center", "random", "ncc", "sift", "fpi", "wamf-fpi"), 5.0)
    flat = kept_run(tmp_path / "flat", split, small_truth, rng, spread)
    ul14 = kept_run(tmp_path / "ul14", split, small_truth, rng, spread)
    (ul14 / "baselines" / "ncc.csv").unlink()
    monkeypatch.setattr(sys, "argv", ["realism_models.py", "--data", str(small_split_dir), "--flat", str(flat),
                                      "--ul14", str(ul14), "--resamples", "100"])
    with pytest.raises(SystemExit, match=r"ncc\.csv: no predictions of ncc"):
        load_script(monkeypatch).main()


def test_predictions_of_another_split_are_refused_naming_the_file(small_split_dir, small_truth, make_split,
                                                                   tmp_path, monkeypatch):
    split = read_test_split(small_split_dir)
    spread = dict.fromkeys(("center", "random", "ncc", "sift", "fpi", "wamf-fpi"), 5.0)
    runs = [kept_run(tmp_path / w, split, small_truth, np.random.default_rng(0), spread) for w in ("flat", "ul14")]
    other = make_split(seed=7, places=DEFAULT_PLACES[2:4])  # other places: no pair in common
    monkeypatch.setattr(sys, "argv", ["realism_models.py", "--data", str(other.root), "--flat", str(runs[0]),
                                      "--ul14", str(runs[1]), "--resamples", "100"])
    with pytest.raises(SystemExit, match=r"(?s)FAILED: invalid submission.*flat/baselines/center\.csv: line 2"):
        load_script(monkeypatch).main()


def test_an_out_inside_a_kept_run_is_refused_and_its_results_stay(small_split_dir, small_truth, tmp_path,
                                                                  monkeypatch):
    split = read_test_split(small_split_dir)
    spread = dict.fromkeys(("center", "random", "ncc", "sift", "fpi", "wamf-fpi"), 5.0)
    runs = [kept_run(tmp_path / w, split, small_truth, np.random.default_rng(0), spread) for w in ("flat", "ul14")]
    (runs[0] / "results.json").write_text("the plan's own results")
    monkeypatch.setattr(sys, "argv", ["realism_models.py", "--data", str(small_split_dir), "--flat", str(runs[0]),
                                      "--ul14", str(runs[1]), "--out", str(runs[0]), "--resamples", "100"])
    with pytest.raises(SystemExit, match="FAILED: refusing to write"):
        load_script(monkeypatch).main()
    assert (runs[0] / "results.json").read_text() == "the plan's own results"
    assert not (runs[0] / "summary.md").exists()
