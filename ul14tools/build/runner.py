"""Orchestration of a build: plan, resume, shard, spread over workers, report."""
from __future__ import annotations

import json
import multiprocessing as mp
import queue
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .. import atomic
from ..errors import LayoutError, ProblemsError
from ..layout import read_test_split
from ..manifest import write_manifest
from .options import PARTIAL, BuildOptions
from .plan import QueryPlan, plan_all
from .sources import discover


BUILD_RECORD = "build.json"


@dataclass
class BuildResult:
    split_dir: Path
    planned: int  # queries of the whole split (all shards)
    built: int  # queries written by this run
    kept: int  # queries of this shard already present from an earlier run
    problems: list[str] = field(default_factory=list)
    complete: bool = False  # every planned query exists; the manifest was written
    fingerprint: str | None = None


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must be i/N, e.g. 2/4, not {text!r}") from None
    if not 1 <= i <= n:
        raise ValueError(f"--shard {text}: i must be between 1 and N")
    return i, n


def _read_record(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ProblemsError([f"{path}: unreadable build record: {exc}"], what="refusing to build") from None
    if not isinstance(data, dict):
        raise ProblemsError([f"{path}: not a build record"], what="refusing to build")
    return data


def _check_record(split_dir: Path, opts: BuildOptions) -> None:
    """A resumed build must continue with the same options; never mix two data sets, and
    never let train and test share a place."""
    other = split_dir.parent / ("test" if opts.kind == "train" else "train") / BUILD_RECORD
    if other.is_file():
        theirs = set(_read_record(other).get("places", []))
        mine = set(opts.places)
        shared = sorted(mine & theirs) if "*" not in mine | theirs else sorted(mine | theirs)
        if shared:
            raise ProblemsError([f"{other}: the {other.parent.name} split of this data set already holds "
                                 f"place(s) {', '.join(shared)}; train and test places must differ"],
                                what="refusing to build")
    path = split_dir / BUILD_RECORD
    wanted = opts.record()
    if path.is_file():
        have = _read_record(path)
        if have != wanted:
            diff = sorted(k for k in set(have) | set(wanted) if have.get(k) != wanted.get(k))
            raise ProblemsError([f"{path}: this split was built with other options "
                                 f"({', '.join(diff)}); use another DEST or the same options"],
                                what="refusing to mix two builds")
    else:
        split_dir.mkdir(parents=True, exist_ok=True)
        atomic.write_text(path, json.dumps(wanted, indent=2, sort_keys=True) + "\n")


def _build_chunk(plans: list[QueryPlan], split_dir: Path, opts: BuildOptions,
                 progress=None) -> tuple[list[str], list[str]]:
    """Build some queries in this process; returns (problems met, names of queries given up)."""
    # Imported here: with several workers the parent only plans and never needs OpenCV.
    from .sweep import sweep
    from .writer import QueryWriter

    writer = QueryWriter(split_dir, opts.jpeg_quality)
    problems, started, failed = [], [], set()
    for plan in plans:
        try:
            writer.start(plan, opts.uav_size)
            started.append(plan)
        except ValueError as exc:
            problems.append(str(exc))
            failed.add(plan.name)

    def on_view(plan, view, pixels):
        if writer.add_view(plan, view, pixels) and progress is not None:
            progress(1)

    def on_error(message, affected):
        unfinished = [p.name for p in affected if writer.abandon(p.name)]
        failed.update(unfinished)
        problems.append(f"{message}; skipped queries: {', '.join(unfinished) or 'none'}")

    sweep(started, opts.downsample, on_view, on_error)
    return problems, sorted(failed)


_EVENTS = None  # the progress queue of a worker process


def _init_worker(events) -> None:
    global _EVENTS
    _EVENTS = events


def _worker(plans, split_dir, opts) -> tuple[list[str], list[str]]:
    result = _build_chunk(plans, split_dir, opts, progress=lambda n: _EVENTS.put(n))
    _EVENTS.put(0)  # this chunk is done
    return result


def _chunks(plans: list[QueryPlan], n: int) -> list[list[QueryPlan]]:
    """Contiguous groups in orthophoto and column order: each worker's band spans only the
    columns of its own queries."""
    ordered = sorted(plans, key=lambda p: (str(p.views[0].ortho.path), p.views[0].box.left, p.name))
    size = -(-len(ordered) // n)
    return [ordered[i:i + size] for i in range(0, len(ordered), size)]


def build_split(src, dest, opts: BuildOptions, workers: int = 1, shard: tuple[int, int] = (1, 1),
                show_progress: bool = True) -> BuildResult:
    split_dir = Path(dest) / opts.kind
    problems: list[str] = []
    orthos, items = discover(Path(src), opts.uav_source, opts.positions_csv, problems)
    plans = plan_all(items, orthos, opts, problems)
    if not plans:
        raise LayoutError(problems + [f"{src}: nothing to build for places {', '.join(opts.places)}"])
    _check_record(split_dir, opts)
    i, n = shard
    mine = [p for k, p in enumerate(plans) if k % n == i - 1]
    todo = [p for p in mine if not (split_dir / p.name).exists()]
    result = BuildResult(split_dir, len(plans), 0, len(mine) - len(todo), problems)
    bar = tqdm(total=len(todo), unit="query", desc=f"build {opts.kind}", disable=not show_progress)

    def advance(k):
        result.built += k
        bar.update(k)

    failed: list[str] = []
    if workers <= 1 or len(todo) < 2:
        more, failed = _build_chunk(todo, split_dir, opts, progress=advance)
        problems += more
    else:
        ctx = mp.get_context("spawn")
        events = ctx.Queue()
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(events,)) as pool:
            chunks = _chunks(todo, workers)
            futures = [pool.submit(_worker, chunk, split_dir, opts) for chunk in chunks]
            running = len(futures)
            while running:
                try:
                    finished = events.get(timeout=0.5)  # queries done, or 0 when a chunk ends
                except queue.Empty:  # a worker that died leaves a failed future, raised below
                    if any(f.done() and f.exception() for f in futures):
                        break
                    continue
                if finished:
                    advance(finished)
                else:
                    running -= 1
            for f in futures:
                more, gave_up = f.result()
                problems += more
                failed += gave_up
    bar.close()
    partial = split_dir / PARTIAL
    if partial.is_dir() and not any(partial.iterdir()):
        shutil.rmtree(partial)
    # Settled: built, or given up with a reported problem. A split whose every query is settled
    # gets its manifest, so one bad UAV image does not leave it without a fingerprint forever.
    gave_up = set(failed)
    result.complete = all((split_dir / p.name).is_dir() or p.name in gave_up for p in plans)
    _write_report(split_dir, shard, result)
    if result.complete:
        split = read_test_split(split_dir)
        write_manifest(split)
        result.fingerprint = split.fingerprint()
    return result


def _write_report(split_dir: Path, shard, result: BuildResult) -> None:
    name = "build-report.json" if shard == (1, 1) else f"build-report-{shard[0]}of{shard[1]}.json"
    body = {"planned": result.planned, "built": result.built, "kept": result.kept,
            "skipped": len(result.problems), "problems": result.problems}
    atomic.write_text(split_dir / name, json.dumps(body, indent=2) + "\n")
