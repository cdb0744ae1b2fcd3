"""``ul14 experiment run``: plans checked (equal budgets), the smoke plan end to end, finished
cells kept, an interrupted run resumed, one run per folder."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from ul14tools.cli import main  # noqa: E402
from ul14tools.experiment.plan import PlanError, load_plan  # noqa: E402
from test_models_extra import no_torch  # noqa: E402,F401  (the fixture: a child process without torch)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "experiments" / "smoke.toml"


def write_plan(tmp_path: Path, text: str, name: str = "plan.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


BASE = """
seeds = [0]
[data]
synth = { seed = 5, places = 2, queries = 1, world_px = 900 }
train_places = ["Alder"]
test_places = ["Birch"]
[budget]
epochs = 1
"""


# --- plans ---------------------------------------------------------------------------------------

def test_every_shipped_plan_loads():
    plans = sorted((ROOT / "experiments").glob("*.toml"))
    assert {p.stem for p in plans} >= {"smoke", "table2", "table2-cpu", "table3", "table3-cpu",
                                       "table4", "table4-cpu", "table5", "table5-cpu", "table6",
                                       "table6-cpu"}
    for path in plans:
        plan = load_plan(path, check_paths=False)  # the GPU plans name UL14, not shipped here
        assert plan.variants and plan.baseline in {v.name for v in plan.variants}
        cpu = "-cpu" in path.stem or path.stem == "smoke"
        assert ("synth" in plan.data) == cpu, path


def test_a_variant_may_not_change_the_budget(tmp_path):
    path = write_plan(tmp_path, BASE + '[[variants]]\nname = "a"\nmodel = "fpi"\n'
                                       '[[variants]]\nname = "b"\nmodel = "wamf-fpi"\nepochs = 30\n')
    with pytest.raises(PlanError, match=r"variants\[1\]: sets 'epochs', which belongs to \[budget\]") as info:
        load_plan(path)
    assert str(path) in str(info.value)


def test_a_variant_option_may_not_change_the_budget(tmp_path):
    path = write_plan(tmp_path, BASE + '[[variants]]\nname = "a"\nmodel = "fpi"\n'
                                       'options = { sat_size = 400 }\n')
    with pytest.raises(PlanError, match="sets 'sat_size', which belongs to"):
        load_plan(path)


@pytest.mark.parametrize("variants, message", [
    ('[[variants]]\nname = "a"\nmodel = "fpi"\noptions = { pyramid = false }\n', "FPI has none"),
    ('[[variants]]\nname = "a"\nmodel = "wamf-fpi"\noptions = { colour = 1 }\n', "unknown key 'colour'"),
    ('[[variants]]\nname = "a"\nmodel = "vit"\n', "model must be one of"),
    ('[[variants]]\nname = "a"\nmodel = "fpi"\n[[variants]]\nname = "a"\nmodel = "fpi"\n', "used twice"),
    ('baseline = "zzz"\n[[variants]]\nname = "a"\nmodel = "fpi"\n', "baseline 'zzz' is not a variant"),
    ('[[variants]]\nname = "a"\nmodel = "wamf-fpi"\noptions = { branches = ["A4"] }\n', "subset of A1, A2, A3"),
])
def test_bad_plans_are_refused_naming_the_problem(tmp_path, variants, message):
    head, _, rest = variants.partition("[[variants]]")
    path = write_plan(tmp_path, head + BASE + "[[variants]]" + rest)
    with pytest.raises(PlanError, match=message.replace("[", r"\[")):
        load_plan(path)


def test_train_and_test_places_must_differ(tmp_path):
    path = write_plan(tmp_path, BASE.replace('test_places = ["Birch"]', 'test_places = ["Alder"]')
                      + '[[variants]]\nname = "a"\nmodel = "fpi"\n')
    with pytest.raises(PlanError, match="share place"):
        load_plan(path)


def test_a_broken_plan_file_exits_2(tmp_path, capsys):
    path = write_plan(tmp_path, "name = [unclosed\n")
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "run")]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_same_budget_reaches_every_cell():
    plan = load_plan(SMOKE)
    from ul14tools.experiment.runner import Runner, cells_of

    from ul14tools.experiment.plan import BUDGET_FLAGS

    runner = Runner(plan, Path("/nonexistent"))
    budgets = []
    for cell in cells_of(plan):
        (_, train), *_ = runner._steps(cell, Path("T"), Path("S"), Path("C"), resume=False)
        budgets.append({f: train[train.index(f) + 1] for f in BUDGET_FLAGS.values() if f in train})
    assert len(budgets) == 4 and all(b == budgets[0] for b in budgets)
    assert budgets[0] == {"--epochs": "1", "--batch-size": "2", "--sat-size": "64", "--uav-size": "32",
                          "--max-steps": "2", "--milestones": "1"}


# --- the summary ---------------------------------------------------------------------------------

def _summary_of(tmp_path: Path, result: dict, seeds=(0, 1)) -> tuple[dict, str]:
    """write_summary over baseline cells (no comparison to score) whose score files are ``result``."""
    from ul14tools.experiment.summary import write_summary

    plan = load_plan(SMOKE)
    out = tmp_path / "run"
    records = []
    for seed in seeds:
        name = f"{plan.baseline}-seed{seed}"
        (out / "cells" / name).mkdir(parents=True)
        for file in ("score.json", "score-authors.json"):
            (out / "cells" / name / file).write_text(json.dumps(result))
        records.append({"name": name, "variant": plan.baseline, "model": plan.baseline, "options": {},
                        "seed": seed, "done": True, "steps": [], "seconds": 1.0})
    results = write_summary(plan, out, records, {"test": str(tmp_path / "unused")})
    return results, (out / "summary.md").read_text()


@pytest.mark.parametrize("unit", ["px", "m"])
def test_the_summary_keeps_the_unit_of_the_map_sizes(perfect_result_path, tmp_path, unit):
    result = json.loads(perfect_result_path.read_text())
    if unit == "m":  # as a split built with --map-sizes-m is scored; absent means pixels
        result["map_size_unit"] = "m"
    results, summary = _summary_of(tmp_path, result)
    assert [c["map_size_unit"] for c in results["cells"]] == [unit, unit]
    assert results["summary"]["map_size_unit"] == unit
    assert set(results["cells"][0]["by_map_size"]) == set(result["by_map_size"])
    assert ("metres (m)" if unit == "m" else "pixels (px)") in summary


def test_a_summary_of_cells_in_two_units_is_refused():
    from ul14tools.experiment.summary import _map_size_unit

    cells = [{"done": True, "map_size_unit": "px"}, {"done": True, "map_size_unit": "m"},
             {"done": False}]
    with pytest.raises(ValueError, match="different units"):
        _map_size_unit(cells)
    assert _map_size_unit([{"done": False}]) == "px"


# --- running -------------------------------------------------------------------------------------

def digests(root: Path) -> dict[str, tuple[str, int]]:
    return {str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    assert main(["experiment", "run", str(SMOKE), "--out", str(out)]) == 0
    return out


def test_smoke_plan_writes_results_and_summary(smoke_run):
    results = json.loads((smoke_run / "results.json").read_text())
    assert results["plan"]["name"] == "smoke"
    cells = results["cells"]
    assert [(c["variant"], c["seed"]) for c in cells] == [("fpi", 0), ("wamf-fpi", 0), ("fpi", 1), ("wamf-fpi", 1)]
    for c in cells:
        assert c["done"] and 0 <= c["overall"]["rds"] <= 1 and set(c["overall"]["ma"]) >= {"3", "50"}
        assert Path(c["checkpoint"]).is_file() and c["seconds"] > 0
        assert [cmd[1] for cmd in c["commands"]] == ["train", "predict", "score", "score"]
        score = json.loads((smoke_run / "cells" / c["name"] / "score.json").read_text())
        assert score["overall"]["rds"] == c["overall"]["rds"]
    wamf = [c for c in cells if c["variant"] == "wamf-fpi"]
    fpi = [c for c in cells if c["variant"] == "fpi"]
    stats = results["summary"]["variants"]["wamf-fpi"]
    mean = sum(c["overall"]["rds"] for c in wamf) / 2
    assert stats["rds"]["mean"] == pytest.approx(mean) and stats["rds"]["n"] == 2
    (comparison,) = results["summary"]["comparisons"]
    assert comparison["variant"] == "wamf-fpi" and comparison["seeds"] == [0, 1]
    pooled = sum(c["overall"]["rds"] for c in wamf) / 2 - sum(c["overall"]["rds"] for c in fpi) / 2
    assert comparison["overall"]["delta"]["rds"] == pytest.approx(pooled, abs=1e-12)
    lo, hi = comparison["overall"]["ci95"]["rds"]
    assert lo <= hi
    summary = (smoke_run / "summary.md").read_text()
    assert "| wamf-fpi | wamf-fpi | 2 |" in summary and "Against `fpi`" in summary


def test_the_recorded_commands_reproduce_a_cell(smoke_run, tmp_path):
    cell = json.loads((smoke_run / "cells" / "fpi-seed0" / "cell.json").read_text())
    score = next(s["command"] for s in cell["steps"] if s["step"] == "score")
    args = score[1:]
    args[args.index("--json") + 1] = str(tmp_path / "again.json")
    assert main(args) == 0
    again = json.loads((tmp_path / "again.json").read_text())
    first = json.loads((smoke_run / "cells" / "fpi-seed0" / "score.json").read_text())
    assert again["overall"] == first["overall"]


def test_rerunning_a_finished_plan_touches_no_cell(smoke_run, capsys):
    before = digests(smoke_run / "cells")
    assert main(["experiment", "run", str(SMOKE), "--out", str(smoke_run)]) == 0
    assert "4 of 4 cells already finished" in capsys.readouterr().err
    assert digests(smoke_run / "cells") == before


def test_a_finished_plan_reruns_without_torch(smoke_run, no_torch):
    # only the summary is written again, which needs no models extra
    before = digests(smoke_run / "cells")
    done = subprocess.run([sys.executable, "-m", "ul14tools.cli", "experiment", "run", str(SMOKE), "--out",
                           str(smoke_run)], env=no_torch, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "4 of 4 cells already finished" in done.stderr
    assert digests(smoke_run / "cells") == before


def test_the_paper_setting_plans_run_three_seeds():
    for path in sorted((ROOT / "experiments").glob("table[2-6].toml")):
        assert load_plan(path, check_paths=False).seeds == (0, 1, 2), path


def test_another_plan_is_refused_in_a_used_folder(smoke_run, tmp_path, capsys):
    other = write_plan(tmp_path, SMOKE.read_text().replace("seeds = [0, 1]", "seeds = [0]"))
    assert main(["experiment", "run", str(other), "--out", str(smoke_run)]) == 2
    assert "holds the cells of another plan" in capsys.readouterr().err


def test_a_second_run_in_the_same_folder_is_refused(smoke_run, capsys):
    import fcntl

    with open(smoke_run / ".ul14-experiment.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running ul14 experiment holds it
        assert main(["experiment", "run", str(SMOKE), "--out", str(smoke_run)]) == 2
    assert "another 'ul14 experiment run' is running" in capsys.readouterr().err


def test_a_killed_run_resumes_and_keeps_finished_cells(tmp_path):
    plan = write_plan(tmp_path, SMOKE.read_text().split("[[variants]]")[0]
                      .replace("max_steps = 2", "max_steps = 6")
                      + '[[variants]]\nname = "fpi"\nmodel = "fpi"\n'
                        'options = { backbone = "deit_tiny_patch16_224" }\n')
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ul14tools.cli", "experiment", "run", str(plan), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first, second = out / "cells" / "fpi-seed0", out / "cells" / "fpi-seed1"
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if (second / "log.txt").is_file() and (first / "cell.json").is_file() \
                and json.loads((first / "cell.json").read_text()).get("done"):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", f"--out {second / 'run'}"], capture_output=True, text=True)
    assert left.stdout.strip() == "", "the cell's train process outlived its runner"
    kept = digests(first)
    assert main(["experiment", "run", str(plan), "--out", str(out)]) == 0
    assert digests(first) == kept
    results = json.loads((out / "results.json").read_text())
    assert all(c["done"] for c in results["cells"])


@pytest.mark.parametrize("damage", ["garbage", "other json", "missing"])
def test_a_damaged_score_of_a_finished_cell_is_made_again(smoke_run, damage):
    score = smoke_run / "cells" / "wamf-fpi-seed1" / "score.json"
    good = json.loads(score.read_text())
    checkpoint = smoke_run / "cells" / "wamf-fpi-seed1" / "run" / "last.pt"
    trained = checkpoint.stat().st_mtime_ns
    if damage == "garbage":
        score.write_bytes(b"\xa5\x00garbage")
    elif damage == "other json":
        score.write_text('{"format": 1}')
    else:
        score.unlink()
    assert main(["experiment", "run", str(SMOKE), "--out", str(smoke_run)]) == 0
    assert json.loads(score.read_text())["overall"] == good["overall"]
    assert checkpoint.stat().st_mtime_ns == trained  # only the score step ran again


@pytest.mark.parametrize("synth, message", [
    ('realism = "ul15"', "'ul15' is not a preset"),
    ('realism = "ul14", factors = ["relief"]', "not both"),
    ('factors = ["facades"]', "facades needs offnadir or relief"),
    ('factors = ["parallax"]', "unknown realism factor 'parallax'"),
    ('factors = "relief"', "expected a list of factor names"),
])
def test_bad_realism_of_a_synthetic_world_is_refused(tmp_path, synth, message):
    text = BASE.replace("world_px = 900 }", f"world_px = 900, {synth} }}") + '[[variants]]\nname = "a"\nmodel = "fpi"\n'
    with pytest.raises(PlanError, match=message):
        load_plan(write_plan(tmp_path, text))


def test_the_realism_of_a_plan_reaches_ul14_synth(tmp_path):
    from ul14tools.cli import build_parser
    from ul14tools.experiment.runner import synth_argv
    from ul14tools.synth.tree import REALISM

    for extra, factors in (("", ()), (', realism = "ul14"', REALISM["ul14"]),
                           (', factors = ["relief", "distortion"]', ("relief", "distortion")),
                           (", factors = []", ())):
        text = BASE.replace("world_px = 900 }", f"world_px = 900{extra} }}") + '[[variants]]\nname = "a"\nmodel = "fpi"\n'
        plan = load_plan(write_plan(tmp_path, text))
        args = build_parser().parse_args(synth_argv(plan.data["synth"], tmp_path / "src"))
        given = args.factors if args.factors is not None else REALISM[args.realism or "ul14"]
        assert given == factors and args.seed == 5 and args.world_px == 900
        assert "--realism" in synth_argv(plan.data["synth"], tmp_path) or "--factors" in synth_argv(
            plan.data["synth"], tmp_path)  # named, whatever the default of ul14 synth
