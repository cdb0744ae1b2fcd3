"""``ul14 serve archive SITE --out BOARD``: a challenge's boards as a static ``ul14 leaderboard``
board, on SQLite and PostgreSQL; checked against the site's own board and stored results."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

if not os.environ.get("CI"):  # CI installs the serve extra (make test): there a missing one fails
    pytest.importorskip("sqlalchemy")

from test_serve_store import _predictions, _team, backend, pg_cluster, site  # noqa: E402,F401

pytestmark = pytest.mark.filterwarnings("error::ResourceWarning",
                                        "error::pytest.PytestUnraisableExceptionWarning")


def _scored(site, small_truth, teams=("Team A", "Team B", "Team C")) -> dict[str, int]:
    from ul14tools.serve.scorer import Scorer, work

    ids = {}
    for k, name in enumerate(teams):
        team = _team(site, name)
        for j in range(2):  # the board counts each team's best on the public part
            ids[(name, j)] = site.store.submit(team, "test", _predictions(small_truth, offset=2.0 + 3 * k + j,
                                                                          seed=j), f"p{j}.csv", f"method {k}").id
    assert work(site.store, Scorer(), once=True) == len(ids)
    return ids


def _entries(board) -> dict[str, dict]:
    return {e["method"]: e for e in (json.loads(p.read_text()) for p in sorted((board / "entries").glob("*.json")))}


def test_the_archive_holds_the_site_s_board_before_and_after_the_reveal(site, small_truth, tmp_path):
    from ul14tools.serve.archive import archive

    _scored(site, small_truth)
    shown = site.store.board("test")
    assert archive(site, tmp_path / "before") == {"test": 3}
    entries = _entries(tmp_path / "before")
    assert set(entries) == {f"{r.team}: {r.method}" for r in shown}
    for row in shown:  # each entry is the stored result of the part the site shows, as stored
        entry = entries[f"{row.team}: {row.method}"]
        assert entry["result"] == json.loads(site.store.part_json(row.submission_id, "public"))
        assert entry["notes"].startswith(f"submission {row.submission_id},")
    readme = (tmp_path / "before" / "README.md").read_text()
    assert "phase test, public part (not revealed)" in readme
    assert [line.split("|")[2].strip() for line in readme.splitlines() if "Team " in line and "|" in line][:3] == \
        [f"{r.team}: {r.method}" for r in shown]  # the site's order
    assert (tmp_path / "before" / "index.html").is_file()
    assert "per_pair" not in (tmp_path / "before" / "README.md").read_text()

    site.store.reveal("test")
    archive(site, tmp_path / "after")
    private = site.store.board("test")
    entries = _entries(tmp_path / "after")
    for row in private:
        assert entries[f"{row.team}: {row.method}"]["result"] == json.loads(site.store.part_json(row.submission_id,
                                                                                                  "private"))
    assert "phase test, private part (revealed " in (tmp_path / "after" / "README.md").read_text()
    assert json.loads((tmp_path / "after" / "archive.json").read_text())["phases"] == {"test": 3}


def test_an_existing_folder_or_nothing_scored_is_refused_and_nothing_is_left(site, small_truth, tmp_path):
    from ul14tools.serve.archive import archive

    with pytest.raises(ValueError, match="nothing to archive"):
        archive(site, tmp_path / "empty")
    assert not (tmp_path / "empty").exists()
    _scored(site, small_truth, teams=("Team A",))
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "mine.txt").write_text("keep")
    with pytest.raises(ValueError, match="exists"):
        archive(site, tmp_path / "taken")
    assert [p.name for p in (tmp_path / "taken").iterdir()] == ["mine.txt"]
    with pytest.raises(Exception, match="--out"):
        archive(site, site.root / "board")  # into the site itself
    assert not (site.root / "board").exists()
    split = site.store.phase("test").split_path
    with pytest.raises(Exception, match="--out"):
        archive(site, Path(split) / "board")  # into the phase's split
    assert not (Path(split) / "board").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_the_command_archives_and_refuses_in_one_line(site, small_truth, tmp_path, capsys):
    from ul14tools.cli import main

    _scored(site, small_truth, teams=("Team A", "Team B"))
    site.store.reveal("test")
    assert main(["serve", "archive", str(site.root), "--out", str(tmp_path / "board")]) == 0
    assert "phase 'test': 2 teams" in capsys.readouterr().out
    assert len(list((tmp_path / "board" / "entries").glob("*.json"))) == 2
    assert main(["serve", "archive", str(site.root), "--out", str(tmp_path / "board")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0]
