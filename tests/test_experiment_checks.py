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
