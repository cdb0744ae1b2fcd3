"""``ul14 experiment``: a plan is held to what ``ul14 train`` accepts when it is loaded (a
value every cell would fail on is refused before any data are built), and the runner's record
and placement of cells."""
from __future__ import annotations

from pathlib import Path

import pytest

from ul14tools.cli import build_parser
from ul14tools.cli.train import train_config
from ul14tools.experiment.plan import PlanError, load_plan
from ul14tools.models.config import option_problems

ROOT = Path(__file__).resolve().parents[1]
DATA = ('[data]\nsynth = { seed = 5, places = 2, queries = 1, world_px = 900 }\n'
        'train_places = ["Alder"]\ntest_places = ["Birch"]\n')


def plan_file(tmp_path: Path, budget: str = "", options: str = "") -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(f'{DATA}[budget]\nepochs = 1\n{budget}\n[[variants]]\nname = "a"\nmodel = "wamf-fpi"\n'
                    f'options = {{ {options} }}\n')
    return path


def train_argvs(plan) -> list[list[str]]:
    """The ``ul14 train`` command line of every cell, as the runner makes it."""
    from ul14tools.experiment.runner import Runner, cells_of

    runner = Runner(plan, Path("/nonexistent"))
    return [runner._steps(cell, Path("T"), Path("S"), Path("C"), resume=False)[0][1] for cell in cells_of(plan)]


@pytest.mark.parametrize("budget, options, says", [
    ("milestones = []", "", "[budget].milestones: must be a list of epochs (1 to 100 of them)"),
    ('augment = ["rotaton"]', "", "[budget].augment: must be a list of augmentation names (uav-rotation, "
                                  "dihedral), got ['rotaton']"),
    ("sat_size = 64", "center_r = 65", "variants[0].options.center_r: must be at most the satellite "
                                       "input's side (64), got 65"),
    ("", "center_r = 401", "variants[0].options.center_r: must be at most the satellite input's side (400)"),
    ("", 'pretrained = "weights/none.pth"', "variants[0].options.pretrained: 'weights/none.pth': no such "
                                            "weights file"),
], ids=["empty-milestones", "unknown-augmentation", "center-r-over-sat-size", "center-r-over-default",
        "missing-pretrained"])
def test_a_plan_value_ul14_train_refuses_is_refused_at_load(tmp_path, budget, options, says):
    path = plan_file(tmp_path, budget, options)
    with pytest.raises(PlanError) as info:
        load_plan(path)
    assert [p for p in info.value.problems if p.startswith(f"{path}: ") and says in p], info.value.problems


def test_a_missing_pretrained_file_is_left_to_a_plan_checked_without_its_paths(tmp_path):
    plan = load_plan(plan_file(tmp_path, options='pretrained = "weights/none.pth"'), check_paths=False)
    assert plan.variants[0].options["pretrained"] == "weights/none.pth"


@pytest.mark.parametrize("budget, options", [
    ("milestones = [1]\nsat_size = 64", "center_r = 64"),
    ('augment = ["dihedral", "uav-rotation"]', "center_r = 400"),
])
def test_what_a_plan_accepts_ul14_train_accepts(tmp_path, budget, options):
    plan = load_plan(plan_file(tmp_path, budget, options))
    for argv in train_argvs(plan):
        assert option_problems(train_config(build_parser().parse_args(argv))) == []


def test_every_shipped_plan_makes_train_commands_ul14_train_accepts():
    for path in sorted((ROOT / "experiments").glob("*.toml")):
        for argv in train_argvs(load_plan(path, check_paths=False)):
            assert option_problems(train_config(build_parser().parse_args(argv))) == [], (path, argv)


# --- the record of a cell ------------------------------------------------------------------------

def cell_plan(tmp_path: Path, splits, epochs: int = 1) -> Path:
    """One small FPI variant on the shared tiny splits."""
    path = tmp_path / "cell.toml"
    path.write_text(f'name = "cell"\nseeds = [0]\nresamples = 100\n[data]\ntrain = "{splits[0]}"\n'
                    f'test = "{splits[1]}"\n[budget]\nepochs = {epochs}\nbatch_size = 2\nsat_size = 64\n'
                    'uav_size = 32\nmilestones = [1]\n[[variants]]\nname = "fpi"\nmodel = "fpi"\n'
                    'options = { backbone = "deit_tiny_patch16_224" }\n')
    return path


def test_a_resumed_training_keeps_every_attempt_and_their_seconds(splits, tmp_path, monkeypatch):
    pytest.importorskip("torch")
    pytest.importorskip("timm")
    import json

    from ul14tools.cli import main
    from ul14tools.experiment.runner import PLAN_RECORD, Runner, cells_of

    plan = load_plan(cell_plan(tmp_path, splits, epochs=2))
    out, (cell,) = tmp_path / "run", cells_of(plan)
    folder = out / "cells" / cell.name
    (_, argv), *_ = Runner(plan, out)._steps(cell, *splits, folder, resume=False)
    # a first attempt that trained one epoch of two and failed, as a cell.json of before
    # attempts were recorded holds it: one entry for the step
    first = [*argv[:argv.index("--epochs") + 1], "1", *argv[argv.index("--epochs") + 2:]]
    assert main(first) == 0
    old = {"step": "train", "command": ["ul14", *argv], "seconds": 5.0, "exit": 1}
    (folder / "cell.json").write_text(json.dumps({"name": cell.name, "done": False, "steps": [old]}))
    (out / PLAN_RECORD).write_text(json.dumps(plan.as_dict()))  # the folder is this plan's
    from test_outputs import record_syncs
    events = record_syncs(monkeypatch)
    assert main(["experiment", "run", str(plan.path), "--out", str(out)]) == 0
    record = json.loads((folder / "cell.json").read_text())
    # the record of hours of work survives a crash of the machine: every write of it is synced
    # before its rename, and its folder after
    renames = [i for i, event in enumerate(events) if event == ("replace", "cell.json")]
    assert len(renames) >= 3, events
    for i in renames:
        assert events[i - 1][0] == "fsync" and Path(events[i - 1][1]).name.startswith(".cell.json."), events
        assert events[i + 1] == ("fsync", str(folder)), events
    train = record["steps"][0]
    assert [a["exit"] for a in train["attempts"]] == [1, 0]
    assert {k: train["attempts"][0][k] for k in old if k != "step"} == {k: v for k, v in old.items() if k != "step"}
    assert train["attempts"][1]["command"][-1] == "--resume" and train["command"][-1] == "--resume"
    assert train["seconds"] == pytest.approx(5.0 + train["attempts"][1]["seconds"], abs=1e-3)
    assert record["seconds"] == pytest.approx(sum(s["seconds"] for s in record["steps"]), abs=1e-3)
    results = json.loads((out / "results.json").read_text())
    assert results["cells"][0]["seconds"] == record["seconds"]
    assert len(json.loads((folder / "run" / "history.json").read_text())) == 2


def test_an_attempt_a_killed_runner_left_lasts_until_its_last_log_line(tmp_path):
    import os

    from ul14tools.experiment.runner import step_attempts

    log = tmp_path / "log.txt"
    log.write_text("ul14 train: epoch 1/2\n")
    os.utime(log, (1_000_042.5, 1_000_042.5))
    entry = {"step": "train", "command": ["ul14", "train"], "seconds": None, "exit": None,
             "attempts": [{"command": ["ul14", "train"], "seconds": 7.0, "exit": 1},
                          {"command": ["ul14", "train", "--resume"], "started": 1_000_000.0, "seconds": None,
                           "exit": None}]}
    assert [(a["seconds"], a["exit"]) for a in step_attempts(entry, log)] == [(7.0, 1), (42.5, None)]


def test_old_cell_records_are_still_summarised():
    import json

    from ul14tools.experiment.summary import _cell_result

    results = ROOT / "experiments" / "results" / "table2-cpu-long"
    for path in sorted((results / "cells").glob("*/cell.json")):
        record = json.loads(path.read_text())
        entry = _cell_result(results, record)
        assert entry["seconds"] == record["seconds"] and len(entry["commands"]) == len(record["steps"])
