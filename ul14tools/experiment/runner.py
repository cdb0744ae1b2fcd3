"""Run a plan: build its data, then every cell (variant x seed) as train -> predict -> score.

Each step is a ``ul14`` command run as a child process; the cell records the exact command
line, its time and its outcome in ``cells/<cell>/cell.json`` (written atomically after every
step). Rerunning the same plan into the same folder keeps finished cells untouched and resumes
an interrupted one (``ul14 train --resume`` from its last checkpoint). One run of a plan holds
an exclusive lock on its folder; a second is refused.
"""
from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .. import atomic
from ..errors import ProblemsError
from ..outputs import Output, check_outputs
from .plan import Plan

CELL_RECORD = "cell.json"
STEPS = ("train", "predict", "score", "score-authors")
PLAN_RECORD = "plan.json"
LOCK = ".ul14-experiment.lock"


class ExperimentError(ProblemsError):
    what = "experiment"


@dataclass(frozen=True)
class Cell:
    variant: str
    model: str
    options: dict
    seed: int

    @property
    def name(self) -> str:
        return f"{self.variant}-seed{self.seed}"


def cells_of(plan: Plan) -> list[Cell]:
    """Seed by seed, every variant of a seed before the next seed: a plan stopped part-way
    holds matched seeds, which is what the comparison needs."""
    return [Cell(v.name, v.model, v.options, s) for s in plan.seeds for v in plan.variants]


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:  # Linux: the kernel signals the child when the runner dies, even by SIGKILL
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, 15)  # PR_SET_PDEATHSIG, SIGTERM
    except (OSError, AttributeError):
        pass


def run_command(argv: list[str], log: Path, env: dict) -> tuple[int, float]:
    """Run ``ul14 <argv>`` in a child process, appending its output to ``log``."""
    start = time.perf_counter()
    with open(log, "a", encoding="utf-8") as out:
        out.write(f"$ ul14 {' '.join(argv)}\n")
        out.flush()
        proc = subprocess.run([sys.executable, "-m", "ul14tools.cli", *argv], stdout=out,
                              stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent)
    return proc.returncode, time.perf_counter() - start


class Runner:
    def __init__(self, plan: Plan, out: Path, jobs: int = 1, stream=None):
        self.plan, self.out, self.jobs = plan, Path(out), max(1, jobs)
        self.stream = stream if stream is not None else sys.stderr
        self.env = dict(os.environ)
        # Cells side by side share the cores instead of each taking all of them.
        threads = max(1, (os.cpu_count() or 1) // self.jobs)
        self.env.setdefault("OMP_NUM_THREADS", str(threads))
        self.env["PYTHONUNBUFFERED"] = "1"
        self._print_lock = threading.Lock()
        self.done = 0

    def say(self, text: str) -> None:
        with self._print_lock:
            print(text, file=self.stream, flush=True)

    # --- data ---------------------------------------------------------------------------------
    def prepare_data(self) -> tuple[Path, Path, list[dict]]:
        """(train split, test split, commands run): the plan's splits, or the synthetic world
        built under OUT/data (each step skipped when already complete)."""
        d = self.plan.data
        if "synth" not in d:
            return Path(d["train"]), Path(d["test"]), []
        root = self.out / "data"
        src, dest = root / "sources", root / "ul14"
        synth = d["synth"]
        steps = []
        if not (src / "synth.json").is_file():
            argv = ["synth", str(src), "--seed", str(synth["seed"])]
            for key, flag in (("places", "--places"), ("queries", "--queries"), ("world_px", "--world-px")):
                if key in synth:
                    argv += [flag, str(synth[key])]
            steps.append(argv)
        seed = str(d.get("build_seed", 0))
        fmt = ["--train-format", d["train_format"]] if "train_format" in d else []
        steps.append(["build", "train", str(src), str(dest), "--seed", seed, "--places",
                      ",".join(d["train_places"]), "--no-progress", *fmt])
        steps.append(["build", "test", str(src), str(dest), "--seed", seed, "--places",
                      ",".join(d["test_places"]), "--no-progress"])
        root.mkdir(parents=True, exist_ok=True)
        record = []
        for argv in steps:
            code, seconds = run_command(argv, root / "log.txt", self.env)
            record.append({"command": ["ul14", *argv], "seconds": round(seconds, 3), "exit": code})
            if code != 0:
                raise ExperimentError([f"ul14 {' '.join(argv)}: exit {code}; see {root / 'log.txt'}"])
        return dest / "train", dest / "test", record

    # --- cells --------------------------------------------------------------------------------
    def cell_dir(self, cell: Cell) -> Path:
        return self.out / "cells" / cell.name

    def read_cell(self, cell: Cell) -> dict | None:
        try:
            return json.loads((self.cell_dir(cell) / CELL_RECORD).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def _steps(self, cell: Cell, train: Path, test: Path, folder: Path, resume: bool) -> list[tuple[str, list[str]]]:
        run = folder / "run"
        variant = next(v for v in self.plan.variants if v.name == cell.variant)
        train_argv = ["train", "--model", cell.model, "--data", str(train), "--out", str(run),
                      "--seed", str(cell.seed), *self.plan.budget_flags(),
                      *variant.train_flags(self.plan.path.parent), "--no-progress"]
        if resume:
            train_argv.append("--resume")
        return [
            ("train", train_argv),
            # both decodings from one pass: ours (the argmax of the map) and the authors'
            ("predict", ["predict", "--checkpoint", str(run / "last.pt"), "--data", str(test),
                         "--out", str(folder / "predictions.csv"), "--decode", "both",
                         "--no-progress", "--overwrite"]),
            ("score", ["score", "--data", str(test), "--pred", str(folder / "predictions.csv"),
                       "--json", str(folder / "score.json"), "--overwrite"]),
            ("score-authors", ["score", "--data", str(test), "--pred",
                               str(folder / "predictions-authors.csv"),
                               "--json", str(folder / "score-authors.json"), "--overwrite"]),
        ]

    def finished(self, cell: Cell) -> bool:
        """Recorded as done, and its predictions and scores still there and readable. The
        checkpoint is not needed once the cell is done (a run folder can be kept without its
        large checkpoints and still be resumed)."""
        record = self.read_cell(cell)
        folder = self.cell_dir(cell)
        return bool(record and record.get("done")) and all(
            _step_output_ok(step, folder) for step in STEPS if step != "train")

    def run_cell(self, cell: Cell, train: Path, test: Path, total: int) -> dict:
        folder = self.cell_dir(cell)
        record = self.read_cell(cell)
        if self.finished(cell):
            return record
        folder.mkdir(parents=True, exist_ok=True)
        # steps that succeeded before an interruption are kept while their output is intact;
        # a damaged or missing output is made again (and every step after it)
        previous = {}
        for s in (record or {}).get("steps", []):
            if s.get("exit") != 0 or not _step_output_ok(s.get("step"), folder):
                break
            previous[s["step"]] = s
        record = {"name": cell.name, "variant": cell.variant, "model": cell.model,
                  "options": cell.options, "seed": cell.seed, "done": False, "steps": []}
        resume = (folder / "run" / "last.pt").is_file()
        for step, argv in self._steps(cell, train, test, folder, resume):
            if step in previous:
                record["steps"].append(previous[step])  # finished before the interruption
                continue
            code, seconds = run_command(argv, folder / "log.txt", self.env)
            record["steps"].append({"step": step, "command": ["ul14", *argv],
                                    "seconds": round(seconds, 3), "exit": code})
            atomic.write_text(folder / CELL_RECORD, json.dumps(record, indent=2) + "\n")
            if code != 0:
                self.say(f"  {cell.name}: {step} failed (exit {code}); see {folder / 'log.txt'}")
                return record
        record["done"] = True
        record["seconds"] = round(sum(s["seconds"] for s in record["steps"]), 3)
        atomic.write_text(folder / CELL_RECORD, json.dumps(record, indent=2) + "\n")
        with self._print_lock:
            self.done += 1
            n = self.done
        score = json.loads((folder / "score.json").read_text(encoding="utf-8"))
        self.say(f"[{n}/{total}] {cell.name}: RDS {100 * score['overall']['rds']:.2f} "
                 f"in {record['seconds']:.0f} s")
        return record

    def run(self) -> tuple[list[dict], dict]:
        train, test, data_commands = self.prepare_data()
        cells = cells_of(self.plan)
        finished = [c for c in cells if self.finished(c)]
        self.done = len(finished)
        if finished:
            self.say(f"{len(finished)} of {len(cells)} cells already finished; kept as they are")
        todo = [c for c in cells if c not in finished]
        with ThreadPoolExecutor(self.jobs) as pool:
            list(pool.map(lambda c: self.run_cell(c, train, test, len(cells)), todo))
        records = [self.read_cell(c) or {"name": c.name, "done": False} for c in cells]
        return records, {"train": str(train), "test": str(test), "commands": data_commands}


def _step_output_ok(step: str | None, folder: Path) -> bool:
    """Whether what ``step`` of a cell wrote is still there (and, for a score, readable)."""
    if step == "train":
        return (folder / "run" / "last.pt").is_file()
    if step == "predict":
        return (folder / "predictions.csv").is_file()
    if step in ("score", "score-authors"):
        from ..scoring.report import read_result

        try:
            read_result(folder / ("score.json" if step == "score" else "score-authors.json"))
        except ValueError:
            return False
        return True
    return False


def _claim(out: Path, plan: Plan):
    """The run folder: created or reused for the same plan; locked for this process."""
    record = out / PLAN_RECORD
    if out.exists() and any(out.iterdir()):
        try:
            have = json.loads(record.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise ExperimentError([f"{out}: exists and is not the run folder of an experiment; "
                                   "choose another --out"]) from None
        if have.get("sha256") != plan.digest:
            raise ExperimentError([f"{out}: holds the cells of another plan ({have.get('file')}); "
                                   "choose another --out, or rerun that plan unchanged"])
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / LOCK, "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise ExperimentError([f"{out}: another 'ul14 experiment run' is running in this folder"]) from None
    if not record.is_file():
        atomic.write_text(record, json.dumps(plan.as_dict(), indent=2) + "\n")
    return lock


def run_plan(plan: Plan, out: str | Path, jobs: int = 1, stream=None) -> dict:
    """Run (or resume) every cell of ``plan`` in ``out``; write results.json and summary.md."""
    from .summary import write_summary

    out = Path(out)
    inputs = [plan.path] + [Path(plan.data[k]) for k in ("train", "test") if k in plan.data]
    check_outputs([Output(out, "--out", folder=True)], inputs=inputs)
    lock = _claim(out, plan)
    try:
        runner = Runner(plan, out, jobs, stream)
        records, data = runner.run()
        return write_summary(plan, out, records, data)
    finally:
        lock.close()
