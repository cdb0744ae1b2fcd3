"""Cells as cluster jobs: ``ul14 experiment run --executor slurm|local``, through submitit.

Each unfinished cell becomes one job, which runs the cell's commands (train -> predict ->
score) on its node exactly as the local runner does, into the same run folder: the node and this
machine must share that file system. This process waits for the jobs (``--jobs N``: at most N
submitted at once), then writes the summary. Rerunning the same command resumes: a finished cell
is never resubmitted, a SLURM job of an earlier run that still queues or runs is waited for
instead of being submitted again, and a cell lock keeps two jobs out of one cell folder.
``local`` is submitit's LocalExecutor (jobs as processes of this machine): the same path
without a cluster, which is how the tests run it.

Resources come from the plan's ``[slurm]`` table, overridden by ``--slurm KEY=VALUE``; the keys
are those of submitit's SlurmExecutor (sbatch's options, ``time`` in minutes).
"""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from .. import atomic, jsonread
from ..errors import ProblemsError

#: "process": child processes of the runner; the others submit each cell through submitit
EXECUTORS = ("process", "local", "slurm")
JOBS = "jobs"  # OUT/jobs/<job id>/: submitit's job scripts, pickles and logs
JOB_RECORD = "job.json"  # in a cell folder: the job that runs (or ran) it
#: the keys of a plan's [slurm] table and of --slurm KEY=VALUE: submitit SlurmExecutor parameters
SLURM_KEYS = {"partition": str, "time": int, "gpus_per_node": int, "cpus_per_task": int, "mem": str,
              "account": str, "qos": str, "constraint": str, "exclude": str, "setup": list}
_MEM = re.compile(r"\d+(\.\d+)?\s*[KMGT]B?", re.IGNORECASE)
#: SLURM job states in which a job will still write its cell (it is waited for, not resubmitted)
LIVE_STATES = ("PENDING", "RUNNING", "REQUEUED", "CONFIGURING", "COMPLETING", "RESIZING", "SUSPENDED")
LOCAL_TIMEOUT_MIN = 7 * 24 * 60  # a local job without [slurm] time: a week


class ClusterError(ProblemsError):
    what = "experiment"
    headline = False


def slurm_problems(table: Any, where: str) -> list[str]:
    """What is wrong with a [slurm] table (or the --slurm overrides): unknown keys, wrong types,
    values sbatch would refuse."""
    if not isinstance(table, dict):
        return [f"{where}: expected a table"]
    problems = []
    for key, value in table.items():
        kind = SLURM_KEYS.get(key)
        if kind is None:
            problems.append(f"{where}: unknown key {key!r} (allowed: {', '.join(SLURM_KEYS)})")
        elif not isinstance(value, kind) or isinstance(value, bool):
            problems.append(f"{where}.{key}: expected {kind.__name__}, got {value!r}")
        elif kind is int and value < (0 if key == "gpus_per_node" else 1):
            problems.append(f"{where}.{key}: must be at least {0 if key == 'gpus_per_node' else 1}, got {value}")
        elif key == "mem" and not _MEM.fullmatch(value.strip()):
            problems.append(f"{where}.mem: a size such as '32G' or '4000M', got {value!r}")
        elif key == "setup" and not all(isinstance(line, str) for line in value):
            problems.append(f"{where}.setup: a list of shell lines, got {value!r}")
    return problems


def parse_override(text: str) -> tuple[str, Any]:
    """``--slurm KEY=VALUE``: an integer where the key takes one, ``setup`` one shell line;
    ValueError for a malformed one."""
    key, sep, value = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key:
        raise ValueError(f"--slurm {text!r}: give KEY=VALUE, e.g. partition=gpu or time=240")
    if SLURM_KEYS.get(key) is int:
        try:
            return key, int(value)
        except ValueError:
            raise ValueError(f"--slurm {text!r}: {key} takes an integer") from None
    return key, [value] if key == "setup" else value


def resources(plan_table: dict, overrides: list[tuple[str, Any]], gpus_per_cell: int) -> dict:
    """The job resources: the plan's [slurm] table, then the overrides; ``gpus_per_node``
    defaults to ``gpus_per_cell`` (> 1) and must not contradict it. ClusterError otherwise."""
    merged = dict(plan_table)
    for key, value in overrides:
        merged[key] = merged.get("setup", []) + value if key == "setup" else value
    problems = slurm_problems(dict(overrides), "--slurm")
    per_node = merged.get("gpus_per_node")
    if gpus_per_cell > 1 and per_node is None:
        merged["gpus_per_node"] = gpus_per_cell
    elif gpus_per_cell > 1 and per_node != gpus_per_cell:
        problems.append(f"--gpus-per-cell {gpus_per_cell} but gpus_per_node = {per_node}: give one of them")
    if problems:
        raise ClusterError(problems)
    return merged


def cell_processes(res: dict, gpus_per_cell: int) -> int:
    """How many processes train a cell on its node: one per GPU of the job (torchrun beyond one)."""
    return max(gpus_per_cell, int(res.get("gpus_per_node") or 1))


def check_executor(kind: str, res: dict) -> None:
    """Refuse, before any work, an executor this machine cannot use: submitit missing, no
    ``sbatch``, a SLURM job without a time limit."""
    try:
        import submitit  # noqa: F401
    except ImportError:
        raise ClusterError([f"--executor {kind} needs submitit, which is not installed; install the "
                            "cluster extra: make cluster (in a checkout) or pip install 'ul14tools[cluster]'"]) from None
    if kind == "slurm":
        problems = []
        if "time" not in res:
            problems.append("--executor slurm: give each cell's time limit in minutes ([slurm] time = 240 in "
                            "the plan, or --slurm time=240); submitit's default, 5 minutes, ends any training")
        if shutil.which("sbatch") is None or shutil.which("srun") is None:
            problems.append("--executor slurm: no sbatch / srun on this machine's PATH: run it on a SLURM "
                            "login node (--show-job-script prints a cell's job script without submitting)")
        if problems:
            raise ClusterError(problems)


def _slurm_parameters(res: dict, plan_name: str) -> dict:
    return {"job_name": f"ul14-{plan_name}", **{k: v for k, v in res.items() if v is not None}}


def make_executor(kind: str, folder: Path, res: dict, plan_name: str):
    import submitit

    if kind == "local":
        executor = submitit.LocalExecutor(folder=folder / "%j")
        executor.update_parameters(timeout_min=res.get("time", LOCAL_TIMEOUT_MIN),
                                   gpus_per_node=res.get("gpus_per_node", 0), setup=res.get("setup", []))
        return executor
    executor = submitit.SlurmExecutor(folder=folder / "%j")
    executor.update_parameters(**_slurm_parameters(res, plan_name))
    return executor


def job_script(out: Path, res: dict, plan_name: str) -> str:
    """The sbatch script submitit writes for one cell of this run, made by submitit's own
    generator without submitting anything (its private ``_make_sbatch_string``: the public API
    only writes the script while submitting)."""
    from submitit.slurm.slurm import _make_sbatch_string

    folder = Path(out).resolve() / JOBS / "%j"
    # the command and parameters as SlurmExecutor passes them (its _submitit_command_str)
    command = " ".join([shlex.quote(sys.executable), "-u -m submitit.core._submit", shlex.quote(str(folder))])
    return _make_sbatch_string(command=command, folder=folder, **_slurm_parameters(res, plan_name))


def run_cell_job(plan_file: str, digest: str, out: str, cell_name: str, train: str, test: str,
                 processes: int, threads: int | None = None) -> dict:
    """What a job runs on its node: one cell of the plan, as ``ul14 experiment run`` runs it
    locally (the plan is read again, and refused if it changed since the submission).
    ``threads``: OMP threads per process where jobs share this machine's cores (local)."""
    from .plan import load_plan
    from .runner import Runner, cells_of

    if threads is not None:
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))

    plan = load_plan(plan_file, check_paths=False)
    if plan.digest != digest:
        raise ClusterError([f"{plan_file}: changed since this job was submitted; rerun 'ul14 experiment run' "
                            "with the plan unchanged"])
    cell = next(c for c in cells_of(plan) if c.name == cell_name)
    runner = Runner(plan, Path(out), gpus_per_cell=processes, stream=sys.stdout)
    return runner.run_cell(cell, Path(train), Path(test), 0, report=False)


def _live_slurm_job(runner, cell):
    """The SLURM job an earlier run submitted for ``cell``, if it still queues or runs."""
    import submitit

    try:
        recorded = jsonread.read(runner.cell_dir(cell) / JOB_RECORD)
    except (OSError, ValueError):
        return None
    if not isinstance(recorded, dict) or recorded.get("executor") != "slurm" or "job_id" not in recorded:
        return None
    job = submitit.SlurmJob(folder=runner.out / JOBS / "%j", job_id=str(recorded["job_id"]))
    try:
        state = str(job.get_info(mode="force").get("State") or "UNKNOWN").split()[0]
    except Exception:  # noqa: BLE001  (sacct unreachable: the cell lock still keeps two jobs apart)
        return None
    return job if state in LIVE_STATES else None


def run_as_jobs(runner, cells: list, train: Path, test: Path, total: int) -> None:
    """Submit each cell as a job (at most ``runner.jobs`` at once) and wait for them all."""
    from .runner import usable_cpus

    kind, res = runner.executor, runner.slurm
    processes = cell_processes(res, runner.gpus_per_cell)
    # local jobs share this machine's cores; a SLURM job has its allocation's (usable_cpus there)
    threads = max(1, usable_cpus() // (runner.jobs * processes)) if kind == "local" else None
    executor = make_executor(kind, runner.out / JOBS, res, runner.plan.name)
    submitting = threading.Lock()  # one sbatch call at a time

    def one(cell) -> None:
        folder = runner.cell_dir(cell)
        folder.mkdir(parents=True, exist_ok=True)
        job = _live_slurm_job(runner, cell) if kind == "slurm" else None
        if job is not None:
            runner.say(f"  {cell.name}: waiting for job {job.job_id} of an earlier run")
        else:
            with submitting:
                job = executor.submit(run_cell_job, str(runner.plan.path), runner.plan.digest, str(runner.out),
                                      cell.name, str(train), str(test), processes, threads)
            atomic.write_text(folder / JOB_RECORD, json.dumps({"executor": kind, "job_id": job.job_id,
                                                               "logs": str(job.paths.folder)}, indent=2) + "\n")
            runner.say(f"  {cell.name}: job {job.job_id} submitted ({kind})")
        try:
            record = job.result()
        except Exception as exc:  # the job's own traceback is in its log; one line here
            lines = [line for line in str(exc).splitlines() if line.strip()]
            runner.say(f"  {cell.name}: job {job.job_id} failed ({lines[-1] if lines else type(exc).__name__}); "
                       f"see {job.paths.stderr}")
            return
        if record.get("done"):
            runner.report_done(cell, record, total)
        else:  # the job's own lines went to its log: say here which cell did not finish
            failed = next((s for s in record.get("steps", []) if s.get("exit") != 0), None)
            what = f"{failed['step']} failed (exit {failed['exit']})" if failed else "not finished"
            runner.say(f"  {cell.name}: {what} in job {job.job_id}; see {runner.cell_dir(cell) / 'log.txt'}")

    with ThreadPoolExecutor(runner.jobs) as pool:
        list(pool.map(one, cells))
