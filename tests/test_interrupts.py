"""A command killed part-way (SIGTERM or SIGKILL) never blocks the next run, which succeeds and
removes what a SIGKILL left (tests/test_leftovers.py: never a live command's); a SIGTERM unwinds
as Ctrl-C does and leaves no staging folder; the demo's previous output stays until a new one is
complete.

Each command runs in a real subprocess that sends itself the signal at a chosen point (the
n-th call of one of its functions), so the kill lands part-way every time; the experiment
runner, whose work is in its cells' processes, is stopped once its first cell has started."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from ul14tools import splitmeta
from ul14tools.cli import main

SIGNALS = [signal.SIGTERM, signal.SIGKILL]
BUILD = ["--seed", "3", "--all-places", "--map-sizes", "100,160,240", "--out-size", "64", "--workers", "1",
         "--no-progress"]

# Run CODE after making the N-th call of MODULE:ATTRIBUTE send the process SIGNAL.
STOP_AT = r"""
import importlib, os, sys
where, nth, signum, code = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
module_name, _, attribute = where.partition(":")
owner = importlib.import_module(module_name)
*path, name = attribute.split(".")
for part in path:
    owner = getattr(owner, part)
original = getattr(owner, name)
calls = [0]

def stop_here(*args, **kwargs):
    calls[0] += 1
    if calls[0] == nth:
        os.kill(os.getpid(), signum)
    return original(*args, **kwargs)

setattr(owner, name, stop_here)
exec(code)
"""


def cli(argv) -> str:
    return f"import sys\nfrom ul14tools.cli import main\nsys.exit(main({[str(a) for a in argv]!r}))"


def stopped(where: str, code: str, sig: signal.Signals, nth: int = 1) -> subprocess.CompletedProcess:
    """Run ``code`` in a subprocess killed by ``sig`` at the ``nth`` call of ``where``; it must
    have ended by SIGKILL, or unwound from SIGTERM and exited 143 (as the CLI does)."""
    run = subprocess.run([sys.executable, "-c", STOP_AT, where, str(nth), str(int(sig)), code],
                         capture_output=True, text=True, timeout=600)
    expected = -signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM
    assert run.returncode == expected, f"exit {run.returncode}, expected a stop by {sig.name}:\n{run.stderr}"
    return run


def hidden(folder: Path) -> list[str]:
    """Dot-named entries of a folder: where staging folders and temporary files are kept."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# --- data sets --------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_fixture_leaves_no_split_and_the_rerun_writes_it(tmp_path, sig):
    dest = tmp_path / "fixture"
    stopped("ul14tools.fixtures:_write_queries", cli(["fixture", dest]), sig)
    assert not dest.exists()
    if sig == signal.SIGTERM:
        assert hidden(tmp_path) == []  # its staging folder went with it
    assert main(["fixture", str(dest)]) == 0
    assert hidden(tmp_path) == []  # a killed run's staging folder was removed by the rerun
    assert main(["validate", str(dest)]) == 0


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_synth_leaves_no_source_tree_and_the_rerun_writes_it(tmp_path, sig):
    src = tmp_path / "src"
    argv = ["synth", src, "--seed", "1", "--places", "2", "--queries", "1", "--world-px", "512"]
    stopped("ul14tools.synth.tree:build_world", cli(argv), sig, nth=2)  # the first place is written
    assert not src.exists()
    if sig == signal.SIGTERM:
        assert hidden(tmp_path) == []
    assert main([str(a) for a in argv]) == 0
    assert hidden(tmp_path) == []
    assert json.loads((src / "synth.json").read_text())["seed"] == 1


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_build_resumes_and_completes(tiny_sources, tmp_path, sig, capsys):
    src, _ = tiny_sources
    argv = ["build", "test", src, tmp_path, *BUILD]
    # stopped while the second query is published: the first is on disk, the second in staging
    stopped("ul14tools.builder.writer:QueryWriter._publish", cli(argv), sig, nth=2)
    split = tmp_path / "test"
    staging = splitmeta.meta_dir(split) / "partial"
    if sig == signal.SIGTERM:
        assert not any(staging.rglob("*"))  # the unfinished query went with the run
    assert main([str(a) for a in argv]) == 0
    assert "complete" in capsys.readouterr().out
    assert not staging.exists() and splitmeta.existing(splitmeta.manifest_path(split)) is not None
    assert main(["validate", str(split)]) == 0


# --- scoring outputs, replay, board -------------------------------------------------------------

@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_export_leaves_no_replay_and_the_rerun_writes_it(small_split_dir, oracle_csv, tmp_path, sig):
    out = tmp_path / "replay.mcap"
    argv = ["export", "mcap", "--data", small_split_dir, "--pred", oracle_csv, "--out", out]
    stopped("ul14tools.export:_write_query", cli(argv), sig, nth=3)
    assert not out.exists()
    if sig == signal.SIGTERM:
        assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    assert main([str(a) for a in argv]) == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.fixture
def scored(small_split_dir, oracle_csv, tmp_path):
    """(result JSON, per-pair CSV, an example PNG) of the oracle on the small split."""
    result, pairs, example = tmp_path / "r.json", tmp_path / "pairs.csv", tmp_path / "example.png"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(result),
                 "--pairs", str(pairs)]) == 0
    cv2.imwrite(str(example), np.full((40, 60, 3), 128, np.uint8))
    return result, pairs, example


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_leaderboard_add_does_not_block_the_same_add(scored, tmp_path, sig):
    result, pairs, example = scored
    board = tmp_path / "board"
    argv = ["leaderboard", "add", result, "--method", "Oracle", "--board", board, "--new-board",
            "--new-dataset", "small", "--example", example, "--pairs", pairs]
    # stopped after the example is written, before the entry: the example is left alone
    stopped("ul14tools.atomic:write_bytes", cli(argv), sig, nth=2)
    assert not list((board / "entries").glob("*.json"))
    assert main([str(a) for a in argv]) == 0
    entries = list((board / "entries").glob("*.json"))
    assert len(entries) == 1 and (board / "entries" / json.loads(entries[0].read_text())["example"]).is_file()


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stopped_leaderboard_render_does_not_block_the_next(scored, tmp_path, sig):
    result, pairs, example = scored
    board = tmp_path / "board"
    assert main(["leaderboard", "add", str(result), "--method", "Oracle", "--board", str(board), "--new-board",
                 "--new-dataset", "small", "--example", str(example), "--pairs", str(pairs)]) == 0
    assert main(["leaderboard", "render", "--board", str(board)]) == 0
    # stopped at its first file written
    stopped("ul14tools.atomic:write_bytes", cli(["leaderboard", "render", "--board", board]), sig)
    if sig == signal.SIGTERM:
        assert [name for name in hidden(board) if name.startswith(".render.")] == []
    assert main(["leaderboard", "render", "--board", str(board)]) == 0
    assert [name for name in hidden(board) if name.startswith(".render.") or name.endswith(".tmp")] == []
    assert (board / "index.html").is_file() and (board / "assets").is_dir() and (board / "pages").is_dir()


# --- the demo ------------------------------------------------------------------------------------

DEMO = ("import sys\nfrom pathlib import Path\nfrom ul14tools.cli.interrupts import sigterm_unwinds\n"
        "from ul14tools.demo import run_demo\nfrom ul14tools.synth.tree import SynthSpec\n"
        "try:\n"
        "    with sigterm_unwinds():  # as the CLI does\n"
        "        run_demo(Path({out!r}), synth=SynthSpec(places=1, queries=1, world_px=1024, uav_size=128),"
        " workers=1, models=False)\n"
        "except KeyboardInterrupt as exc:\n"
        "    sys.exit(exc.exit_code)\n")


def _fake_previous_demo(out: Path) -> dict[str, bytes]:
    """A complete earlier demo output (its marker lists its files); its bytes."""
    (out / "results").mkdir(parents=True)
    (out / "summary.md").write_text("the previous summary\n")
    (out / "results" / "center.json").write_text("{}\n")
    (out / ".ul14-demo").write_text(json.dumps({"written_by": "ul14 demo", "complete": True,
                                                "files": ["results/center.json", "summary.md"]}))
    return {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()}


def test_a_stopped_demo_keeps_the_previous_output_and_never_blocks_the_next(tmp_path):
    from ul14tools.demo import run_demo
    from ul14tools.synth.tree import SynthSpec

    out = tmp_path / "demo"
    previous = _fake_previous_demo(out)

    def unchanged() -> bool:
        return {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()} == previous

    # killed (SIGKILL) after the synth and the build, with the methods still to run
    stopped("ul14tools.demo:predict_split", DEMO.format(out=str(out)), signal.SIGKILL)
    assert unchanged()
    left = [name for name in hidden(tmp_path) if name.endswith(".partial")]
    assert len(left) == 1 and (tmp_path / left[0] / "sources").is_dir()  # its staging: not in demo/
    # stopped by SIGTERM: it cleared the killed run's staging when it started, and its own on the way out
    stopped("ul14tools.demo:predict_split", DEMO.format(out=str(out)), signal.SIGTERM)
    assert unchanged()
    assert [name for name in hidden(tmp_path) if name.endswith(".partial")] == []
    stopped("ul14tools.demo:predict_split", DEMO.format(out=str(out)), signal.SIGKILL)  # and again
    # the next run clears what the killed one left and replaces the previous output when complete
    run_demo(out, synth=SynthSpec(places=1, queries=1, world_px=1024, uav_size=128), workers=1, models=False)
    assert (out / "summary.md").read_text() != "the previous summary\n"
    assert (out / "leaderboard" / "index.html").is_file() and (out / "results" / "center.json").read_text() != "{}\n"
    assert [name for name in hidden(tmp_path) if name.endswith(".partial")] == []
    assert json.loads((out / ".ul14-demo").read_text())["complete"] is True
    # what the results and the board record names the demo folder, not the staging folder it was made in
    assert json.loads((out / "results" / "center.json").read_text())["submission"] == "predictions/center.csv"
    assert not [p for p in (out / "results").glob("*.json") if ".partial" in p.read_text()]
    assert not [p for p in (out / "leaderboard" / "entries").glob("*.json") if ".partial" in p.read_text()]


# --- training and predicting -------------------------------------------------------------------

TRAIN = ["--model", "fpi", "--epochs", "2", "--batch-size", "2", "--sat-size", "64", "--uav-size", "32",
         "--milestones", "1", "--no-progress"]


def test_a_stopped_training_resumes_and_a_stopped_heatmap_run_reruns(splits, tmp_path):
    pytest.importorskip("torch")
    train_dir, test_dir = splits
    run = tmp_path / "run"
    argv = ["train", "--data", train_dir, "--val", test_dir, "--out", run, *TRAIN]
    # killed while the second epoch's checkpoint is written: the first is on disk
    stopped("ul14tools.models.train:torch.save", cli(argv), signal.SIGKILL, nth=2)
    assert main([str(a) for a in argv] + ["--resume"]) == 0
    assert [e["epoch"] for e in json.loads((run / "history.json").read_text())] == [1, 2]
    # the same stop by SIGTERM in a fresh run folder: resumed the same way
    again = tmp_path / "again"
    stopped("ul14tools.models.train:torch.save",
            cli([a if a != run else again for a in argv]), signal.SIGTERM, nth=2)
    assert [p.name for p in again.iterdir() if p.name.endswith(".tmp")] == []  # the half checkpoint went
    assert main([str(a if a != run else again) for a in argv] + ["--resume"]) == 0

    predict = ["predict", "--checkpoint", run / "last.pt", "--data", test_dir, "--out", tmp_path / "p.csv",
               "--heatmaps", tmp_path / "heat", "--no-progress"]
    for sig in SIGNALS:  # killed after a heatmap is written, before it is recorded
        stopped("ul14tools.outputs:WrittenRecord.add", cli(predict), sig, nth=2)
        assert not (tmp_path / "p.csv").exists()
    assert main([str(a) for a in predict]) == 0  # its own heatmaps replaced, no --overwrite
    assert len(list((tmp_path / "heat").glob("*.png"))) == 6


def test_a_stopped_experiment_run_resumes(tmp_path):
    pytest.importorskip("torch")
    plan = tmp_path / "plan.toml"
    smoke = (Path(__file__).resolve().parents[1] / "experiments" / "smoke.toml").read_text()
    plan.write_text(smoke.split("[[variants]]")[0].replace("seeds = [0, 1]", "seeds = [0]")
                    + '[[variants]]\nname = "fpi"\nmodel = "fpi"\noptions = { backbone = "deit_tiny_patch16_224" }\n')
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ul14tools.cli", "experiment", "run", str(plan), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    log = out / "cells" / "fpi-seed0" / "log.txt"
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not log.is_file():
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before it could be stopped"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert main(["experiment", "run", str(plan), "--out", str(out)]) == 0
    assert all(c["done"] for c in json.loads((out / "results.json").read_text())["cells"])
