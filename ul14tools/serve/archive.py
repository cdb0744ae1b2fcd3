"""A challenge as a static board: ``ul14 serve archive SITE --out BOARD``.

What a finished challenge leaves for good, with no server: the board of every phase as the site
shows it (each team's counted submission, ranked by the phase's rule; the private part once
revealed, the public part before), written as an ``ul14 leaderboard`` board and rendered
(README.md, index.html), one data set section per phase and part. Each entry holds the result
JSON that the site stored for that part, which is what ``ul14 score`` writes for the part's
queries; only aggregates, as on the site's pages (no per-pair table: the labels stay hidden).

The board is made in a staging folder beside BOARD and renamed onto it when whole (a write that
fails, a full disk, removes it); an existing BOARD is refused, so an archive never replaces another.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from .. import atomic
from ..leaderboard.board import add_entry
from ..leaderboard.render import render
from ..outputs import Output, check_outputs
from .models import Phase


def _phases(store) -> list[Phase]:
    from sqlalchemy import select

    with store.Session() as s:
        return list(s.scalars(select(Phase).order_by(Phase.id)))


def _utc(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(t))


def _unwritten(out: Path, exc: OSError) -> OSError:
    return OSError(f"{out} (--out): the archive could not be written ({exc.strerror or exc}); nothing was left")


def archive(site, out: Path, inputs=()) -> dict[str, int]:
    """Write the static board of ``site`` to ``out``; {phase: teams ranked}. ``ValueError`` (one
    line) when ``out`` exists or a phase has nothing scored to show."""
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ValueError(f"{out} (--out): exists; an archive is written to a new folder, never over one")
    phases = _phases(site.store)
    # never into the site nor into a phase's split
    check_outputs([Output(out, flag="--out", folder=True)],
                  inputs=[site.root, *(Path(p.split_path) for p in phases), *inputs])
    name = site.config.get("name") or site.root.name
    try:
        staging = atomic.staging_dir(out)
    except OSError as exc:
        raise _unwritten(out, exc) from None
    counted = {}
    try:
        board = staging / "board"
        for phase in phases:
            rows = site.store.board(phase.name)
            counted[phase.name] = len(rows)
            part = rows[0].part if rows else ("private" if phase.revealed_at is not None else "public")
            section = f"{name}: phase {phase.name}, {part} part" + (
                f" (revealed {_utc(phase.revealed_at)})" if phase.revealed_at is not None else " (not revealed)")
            for row in rows:
                result = staging / f"{row.submission_id}.json"
                result.write_text(site.store.part_json(row.submission_id, row.part), encoding="utf-8")
                method = f"{row.team}: {row.method}" if row.method else row.team
                add_entry(board, result, method, notes=f"submission {row.submission_id}, submitted "
                          f"{_utc(row.created_at)}", new_dataset=section, new_board=not board.exists(),
                          today=time.strftime("%Y-%m-%d", time.gmtime(row.created_at)))
                result.unlink()
        if not board.exists():
            raise ValueError(f"{site.root}: no phase has a scored submission on its board: nothing to archive")
        render(board)
        (board / "archive.json").write_text(json.dumps(
            {"site": name, "archived_at": time.time(), "phases": counted}, indent=2) + "\n", encoding="utf-8")
        atomic.rename_new(board, out)
    except FileExistsError:  # another command wrote it since the check above: it stays as it is
        raise ValueError(f"{out} (--out): was made by another command while this archive was being "
                         "written; it was left as it is and this archive was not written") from None
    except OSError as exc:  # a full disk, a folder taken away: the staging folder goes, nothing is left
        raise _unwritten(out, exc) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        atomic.release(staging)
    return counted
