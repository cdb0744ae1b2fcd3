"""Where the cells of ``ul14 experiment run`` run: a GPU set per cell side by side, a cell's
training under torchrun, cells as submitit jobs (its LocalExecutor here; SLURM refused without
sbatch, its job script shown without submitting)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from ul14tools.cli import main  # noqa: E402
from ul14tools.experiment.cluster import parse_override, resources  # noqa: E402
from ul14tools.experiment.plan import PlanError, load_plan  # noqa: E402
from ul14tools.experiment.runner import gpu_slots  # noqa: E402


def tiny_plan(tmp_path: Path, splits, seeds=(0,), extra: str = "") -> Path:
    """One small FPI variant on the shared tiny splits, one optimiser step a cell."""
    train, test = splits
    path = tmp_path / "tiny.toml"
    path.write_text(f"""name = "tiny"
seeds = {list(seeds)}
resamples = 100
[data]
train = "{train}"
test = "{test}"
[budget]
epochs = 1
batch_size = 2
sat_size = 64
uav_size = 32
max_steps = 1
milestones = [1]
[[variants]]
name = "fpi"
model = "fpi"
options = {{ backbone = "deit_tiny_patch16_224" }}
{extra}""")
    return path


def cell_records(out: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted((out / "cells").glob("*/cell.json"))}


def train_step(record: dict) -> dict:
    return next(s for s in record["steps"] if s["step"] == "train")


# --- GPU slots -----------------------------------------------------------------------------------

def test_gpu_slots_go_round_robin_over_the_gpus():
    assert gpu_slots(("0", "1", "2", "3"), 4, 1) == [("0",), ("1",), ("2",), ("3",)]
    assert gpu_slots(("0", "1", "2", "3"), 2, 2) == [("0", "1"), ("2", "3")]
    assert gpu_slots(("0", "1"), 3, 1) == [("0",), ("1",), ("0",)]  # more jobs than GPUs: shared
    assert gpu_slots((), 2, 1) == [(), ()]


def test_cells_side_by_side_get_a_gpu_each(splits, tmp_path, capsys):
    plan = tiny_plan(tmp_path, splits, seeds=(0, 1))
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--jobs", "2", "--gpus", "3,5"]) == 0
    records = cell_records(out)
    assert set(records) == {"fpi-seed0", "fpi-seed1"} and all(r["done"] for r in records.values())
    # each cell kept its GPU for all its steps, and the two cells had different ones
    gpus = {name: {s["gpus"] for s in r["steps"]} for name, r in records.items()}
    assert sorted(gpus.values(), key=sorted) == [{"3"}, {"5"}]
    assert "GPUs 3,5: 2 cell(s) side by side" in capsys.readouterr().err


def test_gpus_are_numbered_as_this_process_sees_them(splits, tmp_path, monkeypatch, capsys):
    # inside an allocation of GPUs 2 and 3, --gpus 1 is the second of them: physical GPU 3
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,3")
    plan = tiny_plan(tmp_path, splits)
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--gpus", "1"]) == 0
    (record,) = cell_records(out).values()
    assert record["done"] and {s["gpus"] for s in record["steps"]} == {"3"}
    assert "GPUs 3: 1 cell(s) side by side" in capsys.readouterr().err


def test_a_gpu_beyond_those_this_process_sees_is_refused(splits, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,3")
    plan = tiny_plan(tmp_path, splits)
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--gpus", "0,2"]) == 2
    err = capsys.readouterr().err
    assert "--gpus 0,2: GPU 2 is not among those this process sees (CUDA_VISIBLE_DEVICES='2,3': GPUs 0 to 1" in err
    assert not out.exists()


def test_a_cell_asking_for_more_gpus_than_given_is_refused(splits, tmp_path, capsys):
    plan = tiny_plan(tmp_path, splits)
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--gpus", "0", "--gpus-per-cell", "2"]) == 2
    assert "--gpus-per-cell 2: there are 1 GPU(s) to hand out (0)" in capsys.readouterr().err
    assert not out.exists()


def test_a_batch_that_does_not_split_over_a_cells_processes_is_refused(splits, tmp_path, capsys):
    plan = tiny_plan(tmp_path, splits)  # batch_size = 2
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--gpus-per-cell", "3", "--gpus", "0,1,2"]) == 2
    assert "[budget] batch_size = 2 does not split over 3 training processes" in capsys.readouterr().err
    assert not out.exists()


def test_a_cell_trains_under_torchrun_with_gpus_per_cell(splits, tmp_path):
    # no GPU here: torchrun starts two CPU processes, which average their gradients over gloo
    plan = tiny_plan(tmp_path, splits)
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--gpus-per-cell", "2"]) == 0
    (record,) = cell_records(out).values()
    assert record["done"]
    assert train_step(record)["command"][:4] == ["torchrun", "--standalone", "--nproc-per-node", "2"]
    log = (out / "cells" / "fpi-seed0" / "log.txt").read_text()
    assert "2 processes (DDP over gloo)" in log
    # the recorded command, without the launcher, is the ul14 train command line
    assert train_step(record)["command"][4:7] == ["-m", "ul14tools.cli", "train"]


# --- submitit ------------------------------------------------------------------------------------

def test_slurm_table_is_checked_with_the_plan(splits, tmp_path):
    plan = tiny_plan(tmp_path, splits, extra='[slurm]\npartition = "gpu"\ntime = "4h"\nnodes = 2\n')
    with pytest.raises(PlanError) as info:
        load_plan(plan)
    text = str(info.value)
    assert "[slurm].time: expected int, got '4h'" in text and "[slurm]: unknown key 'nodes'" in text


def test_slurm_overrides_take_the_plans_keys():
    assert parse_override("time=240") == ("time", 240)
    assert parse_override("partition=gpu") == ("partition", "gpu")
    with pytest.raises(ValueError, match="time takes an integer"):
        parse_override("time=4h")
    merged = resources({"partition": "a", "time": 60}, [parse_override("time=240")], gpus_per_cell=4)
    assert merged == {"partition": "a", "time": 240, "gpus_per_node": 4}


def test_the_job_script_comes_from_submitit_with_the_plans_resources(splits, tmp_path, capsys):
    pytest.importorskip("submitit")
    plan = tiny_plan(tmp_path, splits, extra='[slurm]\npartition = "gpu"\ntime = 600\ngpus_per_node = 4\n'
                                             'setup = ["module load cuda"]\n')
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--show-job-script",
                 "--slurm", "mem=64G"]) == 0
    script = capsys.readouterr().out
    for line in ("#SBATCH --partition=gpu", "#SBATCH --time=600", "#SBATCH --gpus-per-node=4",
                 "#SBATCH --mem=64G", "#SBATCH --job-name=ul14-tiny", "module load cuda",
                 f"-m submitit.core._submit {out.resolve() / 'jobs' / '%j'}"):
        assert line in script
    assert not out.exists()  # shown, nothing written or submitted


def test_slurm_is_refused_where_there_is_no_sbatch(splits, tmp_path, capsys):
    pytest.importorskip("submitit")
    import shutil

    if shutil.which("sbatch"):
        pytest.skip("this machine has sbatch")
    plan = tiny_plan(tmp_path, splits, extra='[slurm]\ntime = 60\n')
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--executor", "slurm"]) == 2
    assert "no sbatch / srun on this machine's PATH" in capsys.readouterr().err
    assert not out.exists()


def test_cells_run_as_local_submitit_jobs_and_are_not_resubmitted(splits, tmp_path, capsys):
    pytest.importorskip("submitit")
    plan = tiny_plan(tmp_path, splits)
    out = tmp_path / "run"
    assert main(["experiment", "run", str(plan), "--out", str(out), "--executor", "local"]) == 0
    (record,) = cell_records(out).values()
    assert record["done"]
    job = json.loads((out / "cells" / "fpi-seed0" / "job.json").read_text())
    assert job["executor"] == "local" and (out / "jobs" / job["job_id"]).is_dir()
    assert "fpi-seed0: job" in capsys.readouterr().err
    results = json.loads((out / "results.json").read_text())
    assert results["cells"][0]["done"] and 0 <= results["cells"][0]["overall"]["rds"] <= 1
    jobs_before = sorted(p.name for p in (out / "jobs").iterdir())
    assert main(["experiment", "run", str(plan), "--out", str(out), "--executor", "local"]) == 0
    assert "1 of 1 cells already finished" in capsys.readouterr().err
    assert sorted(p.name for p in (out / "jobs").iterdir()) == jobs_before  # nothing submitted


def test_a_cell_job_that_fails_is_named_with_its_log(splits, tmp_path, capsys):
    pytest.importorskip("submitit")
    plan = tiny_plan(tmp_path, splits)
    plan.write_text(plan.read_text().replace("deit_tiny_patch16_224", "no_such_vit"))  # ul14 train refuses it
    out = tmp_path / "run"
    main(["experiment", "run", str(plan), "--out", str(out), "--executor", "local"])
    err = capsys.readouterr().err
    assert "fpi-seed0: train failed (exit 2) in job " in err and f"see {out / 'cells' / 'fpi-seed0' / 'log.txt'}" in err
