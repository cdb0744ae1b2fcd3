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
import contextlib
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .. import atomic, jsonread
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


def launched(argv: list[str], processes: int = 1) -> tuple[list[str], list[str]]:
    """(what runs, what is recorded) for ``ul14 <argv>``: one process, or under torchrun with
    ``processes`` of them on this node (``--standalone`` picks a free port, so that cells side by
    side do not collide)."""
    if processes <= 1:
        return [sys.executable, "-m", "ul14tools.cli", *argv], ["ul14", *argv]
    torchrun = ["--standalone", "--nproc-per-node", str(processes), "-m", "ul14tools.cli", *argv]
    return [sys.executable, "-m", "torch.distributed.run", *torchrun], ["torchrun", *torchrun]


def run_command(argv: list[str], log: Path, env: dict, processes: int = 1) -> tuple[int, float]:
    """Run ``ul14 <argv>`` in a child process (under torchrun with ``processes`` > 1), appending
    its output to ``log``."""
    command, shown = launched(argv, processes)
    start = time.perf_counter()
    with open(log, "a", encoding="utf-8") as out:
        out.write(f"$ {' '.join(shown)}\n")
        out.flush()
        proc = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent)
    return proc.returncode, time.perf_counter() - start


def usable_cpus() -> int:
    """The cores this process may run on (a SLURM allocation's, not the whole node's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def visible_gpus(env: dict) -> tuple[str, ...]:
    """The GPUs this process may hand to its children, as CUDA_VISIBLE_DEVICES names them: that
    variable's entries when it is set, else 0 .. n-1 for the n GPUs torch counts (none without
    torch or CUDA)."""
    given = env.get("CUDA_VISIBLE_DEVICES")
    if given is not None:
        return tuple(g.strip() for g in given.split(",") if g.strip())
    try:
        import torch
    except ImportError:
        return ()
    return tuple(str(i) for i in range(torch.cuda.device_count()))


def gpu_slots(gpus: tuple[str, ...], jobs: int, per_cell: int) -> list[tuple[str, ...]]:
    """One GPU set per cell running side by side, round-robin over ``gpus``: slot j takes
    gpus[(j x per_cell + i) mod len(gpus)] for i < per_cell (no GPUs: empty sets)."""
    if not gpus:
        return [()] * jobs
    return [tuple(gpus[(j * per_cell + i) % len(gpus)] for i in range(per_cell)) for j in range(jobs)]


def synth_argv(synth: dict, src: Path) -> list[str]:
    """The ``ul14 synth`` command of a plan's ``[data] synth`` table (``realism`` flat unless named)."""
    argv = ["synth", str(src), "--seed", str(synth["seed"])]
    for key, flag in (("places", "--places"), ("queries", "--queries"), ("world_px", "--world-px")):
        if key in synth:
            argv += [flag, str(synth[key])]
    if "factors" in synth:  # an empty list is the flat world
        return argv + ["--factors", ",".join(synth["factors"]) or "flat"]
    # always named, and flat when the plan names none: a plan's world never changes with the
    # default of 'ul14 synth' (the plans written before the realism presets are flat)
    return argv + ["--realism", synth.get("realism", "flat")]


class Runner:
    """Runs the cells of a plan in ``out``: ``jobs`` side by side, each on its own GPU set of
    ``gpus`` (CUDA_VISIBLE_DEVICES per child, :func:`gpu_slots`; None: leave it as it is), its
    training under torchrun when ``gpus_per_cell`` > 1; ``executor``: "process" (child
    processes of this one) or a submitit executor's name (each cell a job, ``cluster.py``)."""

    def __init__(self, plan: Plan, out: Path, jobs: int = 1, stream=None, gpus: tuple[str, ...] | None = None,
                 gpus_per_cell: int = 1, executor: str = "process", slurm: dict | None = None):
        self.plan, self.out, self.jobs = plan, Path(out), max(1, jobs)
        self.stream = stream if stream is not None else sys.stderr
        self.gpus_per_cell, self.executor, self.slurm = max(1, gpus_per_cell), executor, dict(slurm or {})
        self.env = dict(os.environ)
        # Cells side by side share the cores instead of each taking all of them.
        threads = max(1, usable_cpus() // (self.jobs * self.gpus_per_cell))
        self.env.setdefault("OMP_NUM_THREADS", str(threads))
        self.env["PYTHONUNBUFFERED"] = "1"
        self._slots: queue.Queue = queue.Queue()
        for slot in (gpu_slots(gpus, self.jobs, self.gpus_per_cell) if gpus is not None else [None] * self.jobs):
            self._slots.put(slot)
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
            steps.append(synth_argv(synth, src))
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
            return jsonread.read(self.cell_dir(cell) / CELL_RECORD)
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

    def run_cell(self, cell: Cell, train: Path, test: Path, total: int, report: bool = True) -> dict:
        """Run (or resume) one cell on a free GPU slot, holding the cell's lock; ``report``: say
        its score when it finishes."""
        if self.finished(cell):
            return self.read_cell(cell)
        folder = self.cell_dir(cell)
        folder.mkdir(parents=True, exist_ok=True)
        slot = self._slots.get()
        try:
            with _cell_lock(folder):
                record = self._run_steps(cell, train, test, folder, slot)
        finally:
            self._slots.put(slot)
        if record["done"] and report:
            self.report_done(cell, record, total)
        return record

    def cell_env(self, slot: tuple[str, ...] | None) -> dict:
        """The children's environment: this one's, with the slot's GPUs (None: as it is)."""
        if slot is None:
            return self.env
        return {**self.env, "CUDA_VISIBLE_DEVICES": ",".join(slot)}

    def _run_steps(self, cell: Cell, train: Path, test: Path, folder: Path, slot: tuple[str, ...] | None) -> dict:
        record = self.read_cell(cell)
        # steps that succeeded before an interruption are kept while their output is intact;
        # a damaged or missing output is made again (and every step after it)
        previous, unfinished = {}, None
        for s in (record or {}).get("steps", []):
            if s.get("exit") != 0 or not _step_output_ok(s.get("step"), folder):
                unfinished = s
                break
            previous[s["step"]] = s
        record = {"name": cell.name, "variant": cell.variant, "model": cell.model,
                  "options": cell.options, "seed": cell.seed, "done": False, "steps": []}
        resume = (folder / "run" / "last.pt").is_file()
        env = self.cell_env(slot)
        for step, argv in self._steps(cell, train, test, folder, resume):
            if step in previous:
                record["steps"].append(previous[step])  # finished before the interruption
                continue
            processes = self.gpus_per_cell if step == "train" else 1
            # a resumed training continues the attempts before it: they are its time too
            earlier = (step_attempts(unfinished, folder / "log.txt")
                       if step == "train" and resume and unfinished and unfinished.get("step") == step else [])
            attempt = {"command": launched(argv, processes)[1], "started": round(time.time(), 3),
                       "seconds": None, "exit": None}  # recorded before it runs: a killed runner leaves it
            if "CUDA_VISIBLE_DEVICES" in env:
                attempt["gpus"] = env["CUDA_VISIBLE_DEVICES"]
            record["steps"].append(step_entry(step, [*earlier, attempt]))
            atomic.write_text(folder / CELL_RECORD, json.dumps(record, indent=2) + "\n", durable=True)
            code, seconds = run_command(argv, folder / "log.txt", env, processes)
            attempt.update(seconds=round(seconds, 3), exit=code)
            record["steps"][-1] = step_entry(step, [*earlier, attempt])
            atomic.write_text(folder / CELL_RECORD, json.dumps(record, indent=2) + "\n", durable=True)
            if code != 0:
                self.say(f"  {cell.name}: {step} failed (exit {code}); see {folder / 'log.txt'}")
                return record
        record["done"] = True
        record["seconds"] = round(sum(s["seconds"] for s in record["steps"]), 3)
        atomic.write_text(folder / CELL_RECORD, json.dumps(record, indent=2) + "\n", durable=True)
        return record

    def report_done(self, cell: Cell, record: dict, total: int) -> None:
        with self._print_lock:
            self.done += 1
            n = self.done
        score = jsonread.read(self.cell_dir(cell) / "score.json")
        self.say(f"[{n}/{total}] {cell.name}: RDS {100 * score['overall']['rds']:.2f} "
                 f"in {record['seconds']:.0f} s")

    def run(self) -> tuple[list[dict], dict]:
        train, test, data_commands = self.prepare_data()
        cells = cells_of(self.plan)
        finished = [c for c in cells if self.finished(c)]
        self.done = len(finished)
        if finished:
            self.say(f"{len(finished)} of {len(cells)} cells already finished; kept as they are")
        todo = [c for c in cells if c not in finished]
        if self.executor == "process":
            with ThreadPoolExecutor(self.jobs) as pool:
                list(pool.map(lambda c: self.run_cell(c, train, test, len(cells)), todo))
        else:
            from .cluster import run_as_jobs

            run_as_jobs(self, todo, train, test, len(cells))
        records = [self.read_cell(c) or {"name": c.name, "done": False} for c in cells]
        return records, {"train": str(train), "test": str(test), "commands": data_commands}


def step_attempts(entry: dict, log: Path) -> list[dict]:
    """The attempts of a step recorded in cell.json, oldest first: its ``attempts`` list, or the
    entry itself (a cell.json written before attempts were recorded). An attempt that a killed
    runner left without an exit gets the seconds from its start to the last line of ``log``."""
    attempts = [dict(a) for a in entry.get("attempts", [entry])]
    for attempt in attempts:
        if attempt.get("seconds") is None:
            ended = log.stat().st_mtime if log.is_file() else attempt.get("started", 0)
            attempt["seconds"] = round(max(0.0, ended - attempt.get("started", ended)), 3)
    return [{k: a[k] for k in ("command", "gpus", "started", "seconds", "exit") if k in a} for a in attempts]


def step_entry(step: str, attempts: list[dict]) -> dict:
    """A step of cell.json: the last attempt's command, GPUs and exit status, the seconds of all
    of them (a resumed training's time is every attempt's), and the attempts themselves."""
    last = attempts[-1]
    seconds = None if last["seconds"] is None else round(sum(a["seconds"] for a in attempts), 3)
    return {"step": step, "command": last["command"], "seconds": seconds, "exit": last["exit"],
            **({"gpus": last["gpus"]} if "gpus" in last else {}), "attempts": attempts}


@contextlib.contextmanager
def _cell_lock(folder: Path):
    """One writer per cell: a cell job left running by an earlier runner (on a cluster) and
    a new one never write the same folder at once."""
    with open(folder / LOCK, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ExperimentError([f"{folder}: this cell is being run by another process or job; "
                                   "wait for it to end"]) from None
        yield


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
            have = jsonread.read(record)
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


def through_visible(gpus: tuple[str, ...], env: dict) -> tuple[str, ...]:
    """``--gpus`` as the children's CUDA_VISIBLE_DEVICES must name them: where this process has
    that variable (an allocation's GPUs 2,3), ``--gpus 0,1`` are its 0th and 1st entries (2 and
    3), as torch numbers them here; without it, the numbers themselves."""
    if env.get("CUDA_VISIBLE_DEVICES") is None:
        return gpus
    visible, given = visible_gpus(env), env["CUDA_VISIBLE_DEVICES"]
    beyond = [g for g in gpus if not g.isdigit() or int(g) >= len(visible)]
    if beyond:
        sees = f"GPUs 0 to {len(visible) - 1}" if visible else "no GPU"
        raise ExperimentError([f"--gpus {','.join(gpus)}: GPU {beyond[0]} is not among those this process sees "
                               f"(CUDA_VISIBLE_DEVICES={given!r}: {sees} here)"])
    return tuple(visible[int(g)] for g in gpus)


def check_gpus(gpus: tuple[str, ...] | None, gpus_per_cell: int) -> tuple[str, ...] | None:
    """The GPUs to hand out (``--gpus``, numbered as this process sees them, else all it sees;
    None where there are none: the children's environment is left as it is), as the children's
    CUDA_VISIBLE_DEVICES names them; refused if a cell asks for more than there are."""
    if gpus is not None and len(set(gpus)) != len(gpus):
        raise ExperimentError([f"--gpus {','.join(gpus)}: names a GPU twice"])
    present = through_visible(gpus, os.environ) if gpus is not None else visible_gpus(os.environ)
    if present and gpus_per_cell > len(present):
        raise ExperimentError([f"--gpus-per-cell {gpus_per_cell}: there are {len(present)} GPU(s) to hand out "
                               f"({','.join(present)})"])
    return tuple(present) or None


def run_plan(plan: Plan, out: str | Path, jobs: int | None = None, stream=None, gpus: tuple[str, ...] | None = None,
             gpus_per_cell: int = 1, executor: str = "process", slurm: list[tuple[str, object]] = ()) -> dict:
    """Run (or resume) every cell of ``plan`` in ``out``; write results.json and summary.md.
    ``jobs``: cells at once (default: 1 here, every cell on a cluster); ``gpus``: the GPUs cells
    side by side take turns on (default: every GPU present); ``gpus_per_cell`` > 1: a cell's
    training under torchrun; ``executor``: "process", or "local" / "slurm" through submitit
    (``cluster.py``) with ``slurm`` (KEY, VALUE) overrides of the plan's [slurm] table. Everything
    that can be refused is, before any work."""
    from ..models.extra import require_models_extra
    from ..models.config import TrainConfig  # torch-free: the trainer's defaults
    from .cluster import EXECUTORS, cell_processes, check_executor, resources
    from .summary import write_summary

    out = Path(out)
    inputs = [plan.path] + [Path(plan.data[k]) for k in ("train", "test") if k in plan.data]
    check_outputs([Output(out, "--out", folder=True)], inputs=inputs)
    if executor not in EXECUTORS:
        raise ExperimentError([f"--executor {executor!r}: choose from {', '.join(EXECUTORS)}"])
    if gpus_per_cell < 1 or (jobs is not None and jobs < 1):
        raise ExperimentError([f"--jobs and --gpus-per-cell must be at least 1, got {jobs} and {gpus_per_cell}"])
    if executor != "process" and gpus is not None:
        raise ExperimentError([f"--gpus applies to --executor process; with --executor {executor} the "
                               "scheduler gives each job its GPUs ([slurm] gpus_per_node)"])
    res = resources(plan.slurm, list(slurm), gpus_per_cell) if executor != "process" else {}
    processes = cell_processes(res, gpus_per_cell)
    batch = plan.budget.get("batch_size", TrainConfig.__dataclass_fields__["batch_size"].default)
    if batch % processes:  # the batch is the total over a cell's training processes
        raise ExperimentError([f"{plan.path}: [budget] batch_size = {batch} does not split over {processes} "
                               "training processes (--gpus-per-cell or [slurm] gpus_per_node)"])
    unfinished = [c for c in cells_of(plan) if not Runner(plan, out).finished(c)]
    if unfinished:  # a finished plan only writes its summary again, which needs no torch
        require_models_extra(f"{plan.path}: training its {len(unfinished)} unfinished cell(s)")
    if executor != "process":
        check_executor(executor, res)
    elif unfinished:
        gpus = check_gpus(gpus, gpus_per_cell)
    lock = _claim(out, plan)
    try:
        count = jobs or (len(unfinished) or 1 if executor != "process" else 1)
        runner = Runner(plan, out, count, stream, gpus=gpus if executor == "process" else None,
                        gpus_per_cell=gpus_per_cell, executor=executor, slurm=res)
        if gpus:
            runner.say(f"GPUs {','.join(gpus)}: {count} cell(s) side by side, {gpus_per_cell} GPU(s) each "
                       "(CUDA_VISIBLE_DEVICES per cell)")
        records, data = runner.run()
        return write_summary(plan, out, records, data)
    finally:
        lock.close()
