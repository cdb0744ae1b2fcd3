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


# --- hostile places and a full disk -------------------------------------------------------------

def _tree(*folders: Path) -> dict[str, bytes | str]:
    """Every entry below ``folders`` (links not followed): a file's bytes, a link's target. The
    SQLite database is left out: reading it may touch its journal."""
    found = {}
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            if path.name.startswith("site.db"):
                continue
            found[str(path)] = os.readlink(path) if path.is_symlink() else \
                path.read_bytes() if path.is_file() else "folder"
    return found


def _refused_in_one_line(capsys, *args) -> str:
    from ul14tools.cli import main

    assert main(["serve", "archive", *map(str, args)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and captured.out == "", captured
    return err[0]


def test_an_out_through_links_into_the_site_or_a_split_is_refused_and_nothing_is_written(
        site, small_truth, tmp_path, capsys):
    _scored(site, small_truth, teams=("Team A",))
    split = Path(site.store.phase("test").split_path)
    links = tmp_path / "links"
    links.mkdir()
    (links / "into-site").symlink_to(site.root / "board")  # links to nothing yet
    (links / "into-split").symlink_to(split / "board")
    (links / "site").symlink_to(site.root)
    (links / "split").symlink_to(split)
    before = _tree(site.root, split, links)
    for out, why in ((links / "into-site", "exists"), (links / "into-split", "exists"),
                     (links / "site" / "board", f"inside the input folder {site.root}"),
                     (links / "split" / "board", f"inside the input folder {split}")):
        err = _refused_in_one_line(capsys, site.root, "--out", out)
        assert str(out) in err and "--out" in err and why in err, err
    assert _tree(site.root, split, links) == before  # no board, no staging folder left anywhere


def test_a_phase_split_whose_links_loop_does_not_stop_the_archive_nor_an_out_through_a_loop(
        site, small_truth, tmp_path, capsys):
    """A split's link that loops (repointed after the phase was added) is no folder to write
    into: the archive is made; an --out through a loop is refused in one line."""
    from ul14tools.cli import main

    _scored(site, small_truth, teams=("Team A",))
    (tmp_path / "loop-a").symlink_to(tmp_path / "loop-b")
    (tmp_path / "loop-b").symlink_to(tmp_path / "loop-a")
    site.store.add_phase("dev", str(tmp_path / "loop-a"), small_truth.fingerprint, 5, 100, labels_hidden=False,
                         query_names=[q for q, _ in small_truth.keys])
    assert main(["serve", "archive", str(site.root), "--out", str(tmp_path / "board")]) == 0
    assert "phase 'test': 1 teams, phase 'dev': 0 teams" in capsys.readouterr().out
    assert len(list((tmp_path / "board" / "entries").glob("*.json"))) == 1
    err = _refused_in_one_line(capsys, site.root, "--out", tmp_path / "loop-a" / "board")
    assert "symbolic links loop" in err and str(tmp_path / "loop-a" / "board") in err, err


def test_an_out_made_while_the_archive_is_written_is_left_as_it_is(site, small_truth, tmp_path, capsys,
                                                                   monkeypatch):
    """Made after the check, before the rename (by another command): a rename would replace an
    empty folder without a word; the archive is refused in one line and the folder stays."""
    from ul14tools.serve import archive as archiving

    _scored(site, small_truth, teams=("Team A",))
    out, render = tmp_path / "out" / "board", archiving.render
    out.parent.mkdir()

    def render_then_taken(board):
        render(board)
        out.mkdir()

    monkeypatch.setattr(archiving, "render", render_then_taken)
    err = _refused_in_one_line(capsys, site.root, "--out", out)
    assert f"{out} (--out): was made by another command" in err, err
    assert list(out.iterdir()) == [] and list(out.parent.iterdir()) == [out]  # no staging folder left


def test_two_archives_at_once_onto_one_out_leave_one_whole_board(site, small_truth, tmp_path):
    import subprocess
    import sys

    _scored(site, small_truth)
    out = tmp_path / "out" / "board"
    out.parent.mkdir()
    command = [sys.executable, "-m", "ul14tools.cli", "serve", "archive", str(site.root), "--out", str(out)]
    runs = [subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    ended = sorted((run.wait(timeout=300), run.communicate()[1].strip()) for run in runs)
    assert [code for code, _ in ended] == [0, 2], ended
    refusal = ended[1][1].splitlines()
    assert len(refusal) == 1 and f"{out} (--out)" in refusal[0], refusal
    assert "exists" in refusal[0] or "made by another command" in refusal[0], refusal
    assert list(out.parent.iterdir()) == [out]  # the loser's staging folder is gone
    assert len(list((out / "entries").glob("*.json"))) == 3 and (out / "index.html").is_file()
    assert json.loads((out / "archive.json").read_text())["phases"] == {"test": 3}


def test_a_full_disk_at_any_write_leaves_nothing_and_says_so_in_one_line(site, small_truth, tmp_path, capsys,
                                                                        monkeypatch):
    """Every write of an archive, in turn, fails as on a full disk (ENOSPC): each time the
    command exits 2 with one line naming --out, and neither the board nor its staging folder is
    left; with the space back, the archive is made."""
    import errno

    from ul14tools.cli import main

    _scored(site, small_truth, teams=("Team A", "Team B"))
    real = {name: getattr(Path, name) for name in ("write_bytes", "write_text")}
    writes = {"n": 0, "fail_at": None}

    def patched(name):
        def write(self, data, *args, **kwargs):
            writes["n"] += 1
            if writes["n"] == writes["fail_at"]:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
            return real[name](self, data, *args, **kwargs)
        return write

    for name in real:
        monkeypatch.setattr(Path, name, patched(name))
    out = tmp_path / "out" / "board"
    out.parent.mkdir()
    assert main(["serve", "archive", str(site.root), "--out", str(tmp_path / "counted")]) == 0
    capsys.readouterr()
    total = writes["n"]
    assert total >= 5  # the entries, the board's records, the pages, archive.json
    before = _tree(site.root)
    for fail_at in range(1, total + 1):
        writes.update(n=0, fail_at=fail_at)
        err = _refused_in_one_line(capsys, site.root, "--out", out)
        assert f"{out} (--out)" in err and "No space left on device" in err and "nothing was left" in err, err
        assert list(out.parent.iterdir()) == [], fail_at  # no board, no .board.*.partial
    assert _tree(site.root) == before
    writes.update(n=0, fail_at=None)
    assert main(["serve", "archive", str(site.root), "--out", str(out)]) == 0

    def pages(board):  # archive.json records when it was made
        return {str(Path(k).relative_to(board)): v for k, v in _tree(board).items() if not k.endswith("archive.json")}
    assert pages(out) == pages(tmp_path / "counted")
