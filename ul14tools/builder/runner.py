"""Orchestration of a build: check, lock, plan, resume, shard, spread over workers, settle, report.

Before any work: the output guard, the sources (a source item of this build's places that
exists but cannot be used is refused, see :mod:`.sources`), the record of an earlier build
(same options or refuse) and every entry of the split folder (see :mod:`.splitstate`; a query
built from other sources than the present ones is rebuilt, see :mod:`.provenance`). Then the
shard's lock (a second run of the same shard is refused, naming the holder; other shards run
side by side, on one machine or many), the plan recorded, the build itself, and the settle
step: under a lock of the whole split, every planned query is verified on disk; only when all
are there is the split "complete" and the manifest written. Whichever shard settles last
therefore writes it, and a settle that finds the split incomplete removes a manifest that would
claim otherwise. Each run's report records that run only.
"""
from __future__ import annotations

import ctypes
import json
import multiprocessing as mp
import os
import queue
import re
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .. import atomic, splitmeta
from ..errors import LayoutError, ProblemsError
from ..layout import fingerprint, read_test_split
from ..manifest import write_manifest, write_plan
from ..outputs import Output, check_outputs
from . import metres, provenance, splitstate
from .locks import FileLock, held
from .options import BuildOptions, lock_dir, shard_tag, staging_dir, staging_root
from .plan import QueryPlan, plan_all
from .sourcecache import SourceCache
from .heights import ROUND_TO_M, HeightRule
from .sources import Discovery, discover
from .writer import planned_query

EXIT_OK = 0
EXIT_FAILED = 1  # some planned queries of this run's shard are not on disk, or items were skipped
EXIT_REFUSED = 2  # refused before any work (raised as ProblemsError / OSError; see ul14tools.cli)
SHOWN = 20  # missing queries listed in the summary; the report lists all
SHOWN_IGNORED = 3  # unusable items of other places named in the note about them


class UnusableSources(ProblemsError):
    """Source items of this build's places exist but cannot be used: refused before any work,
    every item named (the plan would silently differ from the one the full sources give)."""

    def __init__(self, problems: list[str], src: Path):
        self.src = src
        super().__init__(problems, what="refusing to build")

    def _format(self) -> str:
        lines = [f"{self.what}: {len(self.problems)} source item(s) of the places of this build "
                 "exist but cannot be used (a build is planned from every source item, so "
                 "building without them would silently make another data set):"]
        lines += [f"  {p}" for p in self.problems]
        lines.append(f"fix each one, or move it out of {self.src} to build without it (which is "
                     "then another data set); nothing was written")
        return "\n".join(lines)


@dataclass
class BuildResult:
    split_dir: Path
    shard: tuple[int, int]
    planned: int  # queries of the whole split (all shards)
    shard_queries: int  # queries of this run's shard
    built: int = 0  # of this shard: written by this run, on disk and verified at the end
    kept: int = 0  # of this shard: on disk and verified from an earlier run
    on_disk: int = 0  # of the whole split: on disk and verified when this run ended
    missing: dict[str, str] = field(default_factory=dict)  # this shard's query -> why not on disk
    pending: dict[int, int] = field(default_factory=dict)  # other shard -> its queries not on disk
    others_damaged: dict[str, str] = field(default_factory=dict)  # other shards' queries on disk but wrong
    heights: dict[int, int] = field(default_factory=dict)  # height in the query names -> planned queries
    replaced: dict[str, list[str]] = field(default_factory=dict)  # removed to be rebuilt -> what changed
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    complete: bool = False  # every planned query on disk and verified; the manifest was written
    fingerprint: str | None = None
    views: int = 0  # views in the manifest (when complete)
    manifest: Path | None = None
    report: Path | None = None
    sizes: str | None = None  # the views' (train windows') sizes in px and m, one line
    sizes_by_orthophoto: list[dict] = field(default_factory=list)

    def exit_code(self, keep_going: bool = False) -> int:
        """0 when this run's shard is on disk and nothing was skipped; else 1 (0 with
        ``keep_going``). Refusals before any work are exceptions (exit 2 in the CLI)."""
        failed = bool(self.problems or self.missing or self.others_damaged)
        return EXIT_FAILED if failed and not keep_going else EXIT_OK

    def summary(self) -> str:
        i, n = self.shard
        head = f"{self.split_dir}" + (f" (shard {i}/{n})" if n > 1 else "")
        head += f": built {self.built}, kept {self.kept} from an earlier run"
        if self.problems:
            head += f", {len(self.problems)} problem(s) listed above"
        head += f" (report: {self.report})" if self.report else " (no report written)"
        lines = [head] + ([self.sizes] if self.sizes else []) + [f"note: {note}" for note in self.notes]
        if self.complete:
            lines.append(f"complete: {self.on_disk} queries, {self.views} views, fingerprint "
                         f"{self.fingerprint} (manifest: {self.manifest})")
            return "\n".join(lines)
        lines.append(f"incomplete: {self.on_disk} of {self.planned} planned queries on disk and "
                     "verified; no manifest written")
        wrong = {**self.missing, **self.others_damaged}
        lines += _by_cause(wrong)
        if self.pending:
            counts = ", ".join(f"{k} of shard {s}/{n}" for s, k in sorted(self.pending.items()))
            lines.append(f"  not on disk yet: {counts}; run those shards (a failed shard resumes "
                         "when run again); the last one to finish writes the manifest")
        if wrong:
            lines.append("fix the causes above and run the same command again: what is on disk "
                         "is kept")
        elif not self.pending:
            lines.append("  every query is on disk, but the split did not settle: see the "
                         "problems listed above")
        return "\n".join(lines)


def _by_cause(why: dict[str, str]) -> list[str]:
    """One line per cause, naming its queries (the first few; the report lists all)."""
    causes: dict[str, list[str]] = {}
    for name, cause in why.items():
        causes.setdefault(cause, []).append(name)
    lines = []
    for cause, names in causes.items():
        listed = ", ".join(names[:SHOWN]) + (f" and {len(names) - SHOWN} more" if len(names) > SHOWN else "")
        lines.append(f"  {listed}: {cause}")
    return lines


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must be i/N, e.g. 2/4, not {text!r}") from None
    if not 1 <= i <= n:
        raise ValueError(f"--shard {text}: i must be between 1 and N")
    return i, n


def _shard_of(index: int, n: int) -> int:
    return index % n + 1


# --- building -----------------------------------------------------------------------------

def _build_chunk(plans: list[QueryPlan], split_dir: Path, staging: Path, opts: BuildOptions,
                 progress=None) -> tuple[list[str], dict[str, str]]:
    """Build some queries in this process; returns (problems met, query -> why not built)."""
    # Imported here: with several workers the parent only plans and never needs OpenCV.
    from .sweep import sweep
    from .writer import OutputError, QueryWriter

    writer = QueryWriter(split_dir, staging, opts.jpeg_quality)
    problems: list[str] = []
    failed: dict[str, str] = {}

    def on_view(plan, view, pixels):
        if writer.add_view(plan, view, pixels) and progress is not None:
            progress(1)

    def on_error(message, affected):
        unfinished = [p.name for p in affected if writer.abandon(p.name)]
        failed.update({name: f"not built: {message}" for name in unfinished})
        problems.append(f"{message}; skipped queries: {', '.join(unfinished) or 'none'}")

    try:
        started = []
        for plan in plans:
            try:
                writer.start(plan, opts.uav_size)
                started.append(plan)
            except ValueError as exc:
                problems.append(f"{exc}; query {plan.name} not built")
                failed[plan.name] = f"not built: {exc}"
        sweep(started, opts.downsample, on_view, on_error)
    except OutputError as exc:  # disk full, no permission: every further write would fail too
        writer.abandon_all()
        unbuilt = [p.name for p in plans if p.name not in writer.published and p.name not in failed]
        failed.update({name: f"not built: the build stopped: {exc}" for name in unbuilt})
        problems.append(f"{exc}; the build stopped, queries not built: {', '.join(unbuilt)}")
    return problems, failed


_EVENTS = None  # the progress queue of a worker process
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PARENT_POLL_S = 0.5


def _exit_with_parent(parent_pid: int) -> None:
    """A worker never outlives the build that started it (kill -9 included): Linux sends it
    SIGKILL when the parent dies; elsewhere a thread notices the parent has gone."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(_PARENT_POLL_S)
    os._exit(1)


def _init_worker(events, parent_pid: int) -> None:
    global _EVENTS
    _EVENTS = events
    # Ctrl-C reaches the whole process group: the build decides, and stops its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(parent_pid)


def _worker(plans, split_dir, staging, opts) -> tuple[list[str], dict[str, str]]:
    result = _build_chunk(plans, split_dir, staging, opts, progress=lambda n: _EVENTS.put(n))
    _EVENTS.put(0)  # this chunk is done
    return result


def _chunks(plans: list[QueryPlan], n: int) -> list[list[QueryPlan]]:
    """Contiguous groups in orthophoto and column order: each worker's band spans only the
    columns of its own queries."""
    ordered = sorted(plans, key=lambda p: (str(p.views[0].ortho.path), p.views[0].box.left, p.name))
    size = -(-len(ordered) // n)
    return [ordered[i:i + size] for i in range(0, len(ordered), size)]


def _build_in_workers(todo, split_dir, staging, opts, workers, bar) -> tuple[list[str], dict[str, str]]:
    ctx = mp.get_context("spawn")
    events = ctx.Queue()
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(events, os.getpid()))
    try:
        futures = {pool.submit(_worker, chunk, split_dir, staging, opts): chunk
                   for chunk in _chunks(todo, workers)}
        _follow(futures, events, bar)
        return _collect(futures)
    except BaseException:  # Ctrl-C, or an error here: the workers stop now, not after their work
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _follow(futures, events, bar) -> None:
    """Advance the bar until every chunk has ended (or a worker died)."""
    running = len(futures)
    while running:
        try:
            finished = events.get(timeout=0.5)  # queries done, or 0 when a chunk ends
        except queue.Empty:  # a worker that died leaves a failed future, read below
            if any(f.done() and f.exception() for f in futures):
                return
            continue
        if finished:
            bar.update(finished)
        else:
            running -= 1


def _collect(futures) -> tuple[list[str], dict[str, str]]:
    problems: list[str] = []
    failed: dict[str, str] = {}
    for future, chunk in futures.items():
        try:
            more, gave_up = future.result()
        except BrokenProcessPool as exc:  # killed from outside (out of memory, a signal)
            more = [f"a worker process ended abruptly ({exc}); queries of its group not "
                    f"built: {', '.join(p.name for p in chunk)}"]
            gave_up = {p.name: "not built: its worker process ended abruptly" for p in chunk}
        problems += more
        failed.update(gave_up)
    return problems, failed


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes and wait for them (shutting the executor down waits
    until their work is done). A worker killed mid-query leaves it in staging, unpublished."""
    if hasattr(pool, "kill_workers"):  # Python 3.14
        pool.kill_workers()
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public way before
    for process in processes:
        process.kill()
    for process in processes:
        process.join()


def _build(todo, split_dir, staging, opts, workers, show_progress) -> tuple[list[str], dict[str, str]]:
    bar = tqdm(total=len(todo), unit="query", desc=f"build {opts.kind}", disable=not show_progress)
    try:
        if workers <= 1 or len(todo) < 2:
            return _build_chunk(todo, split_dir, staging, opts, progress=bar.update)
        return _build_in_workers(todo, split_dir, staging, opts, workers, bar)
    finally:
        bar.close()


# --- locks, settle, report ----------------------------------------------------------------

def _shard_lock(split_dir: Path, shard: tuple[int, int]) -> Path:
    return lock_dir(split_dir) / f"shard-{shard_tag(shard)}.lock"


def _split_lock(split_dir: Path):
    """The whole split, held briefly: record and migration at the start, the settle step."""
    return held(lock_dir(split_dir) / "split.lock", f"{split_dir}", wait=True)


def _prepare(split_dir: Path, opts: BuildOptions, shard, plans,
             origins: provenance.Origins) -> tuple[Path, list[str], dict[str, list[str]]]:
    """Under the split lock: record (checked again: a build with other options may have
    started meanwhile), legacy metadata moved, a fresh staging folder for this shard, the
    queries built from other sources than the present ones removed (of every shard: the record
    of sources is one for the split), what every planned query is made of recorded, then the
    plan, then the record (a split with our record always says what its build planned, for
    ``ul14 validate`` and ``ul14 manifest``). Returns the removed queries with what changed."""
    with _split_lock(split_dir):
        splitstate.check_places(split_dir, opts)
        splitstate.check_record(split_dir, opts)
        notes = splitstate.migrate_legacy(split_dir)
        staging = staging_dir(split_dir, shard)
        atomic.remove_tree(staging, split_dir)  # an interrupted run of this shard; ours
        staging.mkdir(parents=True)
        origins.cache.refresh()
        stale, why_none = _stale(split_dir, plans, origins)
        for name in stale:  # renamed first: a query folder is never seen half removed
            os.rename(split_dir / name, staging / f"{name}.replaced")
            atomic.remove_tree(staging / f"{name}.replaced", split_dir)
        notes += _replaced_notes(stale, why_none, plans, shard)
        provenance.write_record(split_dir, origins.record(plans))
        origins.cache.save()
        write_plan(split_dir, [p.name for p in plans])
        splitstate.write_record(split_dir, opts)
    return staging, notes, stale


def _stale(split_dir: Path, plans: list[QueryPlan], origins: provenance.Origins):
    """(planned queries on disk built from other sources: name -> what changed, why the split
    has no record of its sources or None)."""
    by_name = {p.name: p for p in plans}
    recorded, why_none = provenance.read_record(split_dir)
    stale = provenance.stale_on_disk(
        split_dir, by_name, origins, recorded,
        verified=lambda name: splitstate.verify_query(split_dir / name, by_name[name]) is None)
    return stale, why_none


def _replaced_notes(stale: dict[str, list[str]], why_none: str | None, plans, shard) -> list[str]:
    """One note per cause, naming its queries; those of other shards are left to them."""
    i, n = shard
    shard_of = {p.name: _shard_of(k, n) for k, p in enumerate(plans)}
    causes: dict[tuple[bool, str], list[str]] = {}
    for name, changes in stale.items():
        cause = "; ".join(changes)
        if changes == [provenance.NO_RECORD] and why_none:
            cause += f" ({why_none})"
        causes.setdefault((shard_of[name] == i, cause), []).append(name)
    notes = []
    for (mine, cause), names in causes.items():
        listed = ", ".join(names[:SHOWN]) + (f" and {len(names) - SHOWN} more" if len(names) > SHOWN else "")
        notes.append(f"rebuilding {listed}: {cause}" if mine else
                     f"removed {listed}, of other shards, for them to rebuild: {cause}")
    return notes


def _drop_manifest(split_dir: Path) -> None:
    """A split that is not complete has no manifest (one left from before would claim it is)."""
    splitmeta.manifest_path(split_dir).unlink(missing_ok=True)


_SHARD_TAG = re.compile(r"^\d+of\d+$")  # the staging folder of a shard, as shard_tag names it


def _remove_stale_staging(split_dir: Path) -> None:
    """Staging folders of shards that no run holds (crashed runs of other shardings)."""
    root = staging_root(split_dir)
    for folder in sorted(root.iterdir()) if root.is_dir() and not root.is_symlink() else ():
        if not _SHARD_TAG.match(folder.name) or folder.is_symlink() or not folder.is_dir():
            continue  # not a staging folder of ours: left as it is
        lock = FileLock(lock_dir(split_dir) / f"shard-{folder.name}.lock", folder.name)
        try:
            lock.acquire()
        except (OSError, ValueError):
            continue  # held: a run of that shard is building
        try:
            atomic.remove_tree(folder, split_dir)
        finally:
            lock.release()
    try:
        root.rmdir()
    except OSError:
        pass


def _settle(result: BuildResult, plans: list[QueryPlan], failed: dict[str, str],
            todo: set[str], origins: provenance.Origins) -> None:
    """Verify every planned query; write the manifest if and only if all are there."""
    split_dir = result.split_dir
    i, n = result.shard
    with _split_lock(split_dir):
        for k, plan in enumerate(plans):
            why = splitstate.verify_query(split_dir / plan.name, plan)
            if why is None:
                result.on_disk += 1
                result.built += plan.name in todo
            elif _shard_of(k, n) == i:
                result.missing[plan.name] = failed.get(plan.name, why)
            elif why == "not on disk":
                result.pending[_shard_of(k, n)] = result.pending.get(_shard_of(k, n), 0) + 1
            else:
                result.others_damaged[plan.name] = why
        strays = _strays(split_dir, {p.name for p in plans})
        changed = [f"{origins.describe(key, None)}: changed while the build ran, so the queries "
                   "made of it may hold either version; run the same build again (it rebuilds "
                   "them)" for key in origins.changed_files()]
        result.problems += strays + changed
        if result.on_disk == len(plans) and not strays and not changed:
            _write_manifest(result, plans)
        if result.complete:
            _remove_stale_staging(split_dir)
        else:
            _drop_manifest(split_dir)


def _strays(split_dir: Path, names: set[str]) -> list[str]:
    """Entries that appeared in the split folder during the build and are not ours."""
    return [f"{splitstate.shown(split_dir / e)}: appeared in the split folder during the build and "
            "is not a query of it; move it out and run again" for e in sorted(os.listdir(split_dir))
            if not e.startswith(".") and e not in names]


def _write_manifest(result: BuildResult, plans: list[QueryPlan]) -> None:
    split_dir = result.split_dir
    try:
        split = read_test_split(split_dir)
    except (LayoutError, OSError) as exc:
        result.problems.append(f"{split_dir}: the built split does not read back: {exc}")
        return
    expected = fingerprint([planned_query(p, split_dir / p.name) for p in plans])
    if split.fingerprint() != expected:
        result.problems.append(f"{split_dir}: the ground truth on disk differs from the plan "
                               f"({split.fingerprint()} instead of {expected})")
        return
    try:
        result.manifest = write_manifest(split)
    except OSError as exc:
        result.problems.append(f"{splitmeta.manifest_path(split_dir)}: cannot write the manifest: "
                               f"{exc.strerror or exc}")
        return
    result.complete = True
    result.fingerprint = expected
    result.on_disk = len(split.queries)
    result.views = split.n_views


def _write_report(result: BuildResult) -> None:
    """The record of this run, never updated by a later one: ``complete_after_this_run`` says
    whether this run's settle found the whole split on disk; the split's state now is its
    manifest (and ``ul14 validate``)."""
    path = splitmeta.report_path(result.split_dir, result.shard)
    body = {"shard": list(result.shard), "planned": result.planned,
            "shard_queries": result.shard_queries, "built": result.built, "kept": result.kept,
            "on_disk": result.on_disk, "complete_after_this_run": result.complete,
            "fingerprint": result.fingerprint, "skipped": len(result.problems),
            "problems": result.problems, "missing": result.missing,
            "damaged_of_other_shards": result.others_damaged,
            "sources_changed": result.replaced,
            "heights": {str(k): v for k, v in sorted(result.heights.items())},
            "pending_by_shard": {str(k): v for k, v in sorted(result.pending.items())},
            "sizes": {"summary": result.sizes, "by_orthophoto": result.sizes_by_orthophoto}}
    try:
        atomic.write_text(path, json.dumps(body, indent=2) + "\n")
    except OSError as exc:
        result.problems.append(f"{path}: cannot write the build report: {exc.strerror or exc}")
        return
    result.report = path


# --- the build ----------------------------------------------------------------------------

def _check_sources(found: Discovery, opts: BuildOptions, src) -> list[str]:
    """Refuse unusable items of this build's places; notes on those of other places."""
    mine = found.of_places(found.unusable, opts)
    if mine:
        raise UnusableSources(mine, Path(src))
    others = [p.message for p in found.unusable if not opts.covers(p.place)]
    if not others:
        return []
    shown = "; ".join(others[:SHOWN_IGNORED]) + (f"; and {len(others) - SHOWN_IGNORED} more"
                                                 if len(others) > SHOWN_IGNORED else "")
    return [f"ignored {len(others)} unusable source item(s) of places this build does not "
            f"cover: {shown}"]


def _sizes(opts: BuildOptions, orthos, name) -> tuple[str | None, list[dict]]:
    """Pixels and metres of each view size (of the train window) on the build's orthophotos,
    each named by ``name(path)``: relative to SRC (absolute outside it), never as found, which
    may be a folder renamed afterwards (``ul14 demo`` builds in its staging folder)."""
    mine = [o for o in orthos if opts.covers(o.place)]
    if opts.kind == "test":
        return metres.describe("map sizes", opts.map_sizes_px, opts.map_sizes_m, mine, opts.downsample, name)
    asked = None if opts.train_window_m is None else (opts.train_window_m,)
    return metres.describe("train window", lambda o: (opts.train_window_px(o),), asked, mine,
                           opts.downsample, name)


def _height_counts(plans: list[QueryPlan]) -> dict[int, int]:
    counts: dict[int, int] = {}
    for plan in plans:
        counts[plan.height] = counts.get(plan.height, 0) + 1
    return counts


def _height_notes(plans: list[QueryPlan], opts: BuildOptions) -> list[str]:
    """How the heights in the query names were found, when any was measured (not a folder name
    or fixed:H): binned to --heights, or rounded to 10 m; with the queries per height."""
    measured = [p for p in plans if p.item.height_m is not None]
    if not measured:
        return []
    counts = ", ".join(f"{h} m: {n}" for h, n in sorted(_height_counts(plans).items()))
    how = (f"binned to the nearest of --heights {','.join(map(str, opts.heights))}" if opts.heights
           else f"rounded to the nearest {ROUND_TO_M} m (no --heights given)")
    sources = sorted({_height_kind(p.item.height_from) for p in measured})
    return [f"UAV heights of {len(measured)} photo(s), from {', '.join(sources)}, {how}; queries per "
            f"height: {counts}"]


def _height_kind(source: str) -> str:
    """"XMP", "the positions CSV" or the source as named (EXIF GPSAltitude, ...)."""
    if source.startswith("XMP"):
        return "XMP"
    return "the positions CSV" if ": line " in source else source


def _shared_photos(split_dir: Path, plans: list[QueryPlan], origins: provenance.Origins) -> list[str]:
    """A warning for each sibling split under the same DEST (DEST/train, DEST/test) whose
    recorded UAV photos (sources.json) share a sha256 with this build's: one set's photos in
    another's splits (DenseUAV's are UL14's) would test a model on what it was trained on."""
    notes = []
    for kind in ("train", "test"):
        sibling = split_dir.parent / kind
        if sibling == split_dir or not splitmeta.sources_path(sibling).is_file():
            continue
        try:
            recorded = json.loads(splitmeta.sources_path(sibling).read_text(encoding="utf-8")).get("uav", {})
            theirs = {entry["sha256"] for entry in recorded.values() if isinstance(entry, dict) and "sha256" in entry}
        except (OSError, ValueError, AttributeError):
            continue  # no readable record: nothing to compare
        shared = sorted(origins.photo(plan).get("photo") or plan.item.origin for plan in plans
                        if origins.photo(plan)["sha256"] in theirs)
        if shared:
            shown = ", ".join(shared[:SHOWN_IGNORED]) + (", ..." if len(shared) > SHOWN_IGNORED else "")
            notes.append(f"warning: {len(shared)} UAV photo(s) of this split are also in {sibling} (the same "
                         f"sha256), e.g. {shown}: never train on one of these splits and test on the other")
    return notes


def build_split(src, dest, opts: BuildOptions, workers: int = 1, shard: tuple[int, int] = (1, 1),
                show_progress: bool = True) -> BuildResult:
    split_dir = Path(dest) / opts.kind
    check_outputs([Output(split_dir, flag="DEST", folder=True, may_be_tree=True)],
                  inputs=[src, opts.positions_csv])
    splitstate.check_metadata(split_dir)  # a link there is refused: nothing is followed out of it
    cache = SourceCache(Path(src), splitmeta.source_cache_path(split_dir))
    found = discover(Path(src), opts.uav_source, opts.positions_csv, facts=cache.fact,
                     heights=HeightRule.of(opts), layout=opts.layout, opts=opts)
    unknown_places = opts.places_problem(found.places, src)
    if unknown_places:
        raise LayoutError([unknown_places])
    too_large = opts.size_problem(found.orthos)
    if too_large:  # before any crop: a view of 100,000 px would take 28 GiB
        raise ValueError(too_large)
    plans = plan_all(found, opts)
    ignored = _check_sources(found, opts, src)
    problems = found.of_places(found.skipped, opts)
    if not plans:
        raise LayoutError(problems + [f"{src}: nothing to build for places {', '.join(opts.places)}"])
    by_name = {p.name: p for p in plans}
    # Read-only checks first, so that a refusal leaves nothing written.
    splitstate.check_places(split_dir, opts)
    splitstate.check_record(split_dir, opts)
    origins = provenance.Origins(Path(src), cache, opts)
    shared = _shared_photos(split_dir, plans, origins)
    stale, _ = _stale(split_dir, plans, origins)  # rebuilt, not refused: their sources changed
    kept = splitstate.check_entries(split_dir, by_name, splitstate.legacy_metadata(split_dir),
                                    rebuild=set(stale), explain=provenance.orphans(
                                        split_dir, by_name, origins, provenance.read_record(split_dir)[0]))
    i, n = shard
    mine = [p for k, p in enumerate(plans) if _shard_of(k, n) == i]
    with held(_shard_lock(split_dir, shard), f"shard {i}/{n} of {split_dir}"):
        staging, notes, replaced = _prepare(split_dir, opts, shard, plans, origins)
        try:
            # Queries another run published since the check above are taken as they are now.
            todo = [p for p in mine if (p.name not in kept or p.name in replaced)
                    and splitstate.verify_query(split_dir / p.name, p) is not None]
            result = BuildResult(split_dir, shard, len(plans), len(mine), kept=len(mine) - len(todo),
                                 problems=problems, notes=ignored + shared + _height_notes(plans, opts) + notes,
                                 replaced=replaced, heights=_height_counts(plans))
            result.sizes, result.sizes_by_orthophoto = _sizes(opts, found.orthos, cache.key)
            if todo:
                with _split_lock(split_dir):
                    _drop_manifest(split_dir)
            more, failed = _build(todo, split_dir, staging, opts, workers, show_progress)
        finally:  # also when interrupted (Ctrl-C): what is published stays, the rest goes
            atomic.remove_tree(staging, split_dir)
        problems += more
        _settle(result, plans, failed, {p.name for p in todo}, origins)
        _write_report(result)
    return result
