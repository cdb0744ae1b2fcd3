"""``ul14 serve worker --workers N``: N real worker processes on one site, on SQLite and on
PostgreSQL; every job scored exactly once, and SIGTERM of the parent stops every child."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

if not os.environ.get("CI"):  # CI installs the serve extra (make test): there a missing one fails
    pytest.importorskip("sqlalchemy")
from sqlalchemy import text  # noqa: E402

from test_serve_store import _die_with_pytest, _predictions, _set_phase, _team, backend, pg_cluster, site  # noqa: E402,F401

pytestmark = pytest.mark.filterwarnings("error::ResourceWarning",
                                        "error::pytest.PytestUnraisableExceptionWarning")

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _worker(site, *extra) -> list[str]:
    return [sys.executable, "-m", "ul14tools.cli", "serve", "worker", str(site.root), "--poll", "0.1", *extra]


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_three_worker_processes_score_every_job_exactly_once(site, small_truth):
    team = _team(site)
    _set_phase(site, quota_per_day=10)
    ids = [site.store.submit(team, "test", _predictions(small_truth, seed=i), f"p{i}.csv").id for i in range(6)]
    done = subprocess.run(_worker(site, "--once", "--workers", "3"), env=ENV, cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    starts = [line for line in done.stdout.splitlines() if line.startswith("worker ") and " of 3: process " in line]
    assert len(starts) == 3 and len({line.split()[-1] for line in starts}) == 3  # three processes
    finished = [int(line.rsplit(" ", 1)[1]) for line in done.stdout.splitlines()
                if line.startswith("no queued jobs left; this worker finished")]
    assert len(finished) == 3 and sum(finished) == 6
    with site.store.engine.connect() as conn:
        rows = conn.execute(text("SELECT submission_id FROM result ORDER BY submission_id")).scalars().all()
    assert rows == ids  # each once
    assert all(site.store.submission(i).status == "scored" for i in ids)


def test_sigterm_of_the_parent_stops_every_child_and_hands_its_job_back(site, small_truth, small_split_dir,
                                                                        tmp_path):
    """SIGTERM of ``--workers 2`` while one child is stuck scoring (one of the split's files is a
    FIFO no one writes): every child ends, and the stuck job is back in the queue at once (not
    at its lease's expiry, an hour away), its attempt not counted."""
    site.store.set_settings({"lease_seconds": "3600"})
    stuck = tmp_path / "stuck-split"
    shutil.copytree(small_split_dir, stuck)
    first = sorted(stuck.glob("*/labels.json"))[0]
    first.unlink()
    os.mkfifo(first)
    parent = subprocess.Popen(_worker(site, "--workers", "2"), env=ENV, cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, preexec_fn=_die_with_pytest)
    try:
        deadline = time.time() + 120
        while len(_children(parent.pid)) < 2:
            assert time.time() < deadline and parent.poll() is None
            time.sleep(0.1)
        children = _children(parent.pid)
        team = _team(site)
        _set_phase(site, split_path=str(stuck))  # before any job: a worker keeps the truth it read
        held = site.store.submit(team, "test", _predictions(small_truth, seed=1), "q.csv").id
        while site.store.submission(held).status != "scoring":
            assert time.time() < deadline and parent.poll() is None
            time.sleep(0.1)
        parent.send_signal(signal.SIGTERM)
        out, err = parent.communicate(timeout=60)
        assert parent.returncode != 0  # stopped, not finished
        assert not any(_alive(c) for c in children), err
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.communicate(timeout=30)
    assert site.store.submission(held).status == "queued"
    with site.store.engine.connect() as conn:
        assert conn.execute(text("SELECT lease_id, attempts, done FROM job WHERE submission_id = :s"),
                            {"s": held}).one() == (None, 0, False)


def test_workers_out_of_range_are_refused(site, capsys):
    from ul14tools.cli import main

    for bad in ("0", "65", "x"):
        with pytest.raises(SystemExit) as exc:
            main(["serve", "worker", str(site.root), "--workers", bad])
        assert exc.value.code == 2 and "--workers" in capsys.readouterr().err
