"""No command destroys a user's data: the output-path guard, and every command that writes.

Each refused case checks exit 2, a message naming the path, and that the target's bytes are
unchanged (nothing written)."""
from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import pytest

from ul14tools import atomic
from ul14tools.cli import main
from ul14tools.errors import LayoutError
from ul14tools.outputs import Output, OutputRefused, check_outputs
from ul14tools.sources.posinfo import parse_posinfo


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): digest(p) for p in sorted(Path(root).rglob("*")) if p.is_file()}


def first_query(split: Path) -> Path:
    return sorted(p for p in split.iterdir() if p.is_dir() and not p.name.startswith("."))[0]


def refused(capsys, argv, target: Path) -> str:
    """Run the CLI, expect exit 2 naming ``target``; return stderr."""
    before = digest(target) if target.is_file() else None
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(target) in err and "refusing to write" in err
    if before is not None:
        assert digest(target) == before
    return err


# --- the guard itself ---------------------------------------------------------------------------

def test_guard_refuses_an_input_named_as_output(tmp_path):
    pred = tmp_path / "pred.csv"
    pred.write_text("x")
    with pytest.raises(OutputRefused, match="it is the input"):
        check_outputs([pred], inputs=[pred], overwrite=True)


def test_guard_sees_through_a_symlink_to_an_input(tmp_path):
    pred = tmp_path / "pred.csv"
    pred.write_text("x")
    (tmp_path / "link.csv").symlink_to(pred)
    with pytest.raises(OutputRefused, match="it is the input"):
        check_outputs([tmp_path / "link.csv"], inputs=[pred], overwrite=True)


def test_guard_sees_through_a_hard_link_to_an_input(tmp_path):
    pred = tmp_path / "pred.csv"
    pred.write_text("x")
    os.link(pred, tmp_path / "hard.csv")
    with pytest.raises(OutputRefused, match="it is the input"):
        check_outputs([tmp_path / "hard.csv"], inputs=[pred], overwrite=True)


def test_guard_refuses_a_file_inside_a_query_folder(small_split_dir):
    target = first_query(small_split_dir) / "notes.txt"
    with pytest.raises(OutputRefused, match="query folder"):
        check_outputs([target], overwrite=True)


def test_guard_refuses_a_file_directly_in_a_split_without_metadata(small_split_dir):
    # a downloaded UL14 split carries no metadata: its query folders give it away
    with pytest.raises(OutputRefused, match="the split"):
        check_outputs([small_split_dir / "preds.csv"], overwrite=True)


def test_guard_refuses_a_path_through_a_symlink_into_a_split(small_split_dir, tmp_path):
    (tmp_path / "door").symlink_to(first_query(small_split_dir))
    with pytest.raises(OutputRefused, match="query folder"):
        check_outputs([tmp_path / "door" / "labels.json"], overwrite=True)


def test_guard_refuses_a_file_inside_a_source_tree(tiny_sources):
    root, _ = tiny_sources
    with pytest.raises(OutputRefused, match="source tree"):
        check_outputs([root / "uav" / "new.png"], overwrite=True)


def test_guard_refuses_an_existing_file_without_overwrite(tmp_path):
    target = tmp_path / "result.json"
    target.write_text("mine")
    with pytest.raises(OutputRefused, match="--overwrite"):
        check_outputs([target])
    check_outputs([target], overwrite=True)  # the user said so


def test_guard_lets_a_command_replace_what_it_wrote(tmp_path):
    target = tmp_path / "page.html"
    target.write_text("<!-- ours -->")
    check_outputs([Output(target, ours=lambda p: p.read_text().startswith("<!-- ours"))])
    target.write_text("a user's page")
    with pytest.raises(OutputRefused):
        check_outputs([Output(target, ours=lambda p: p.read_text().startswith("<!-- ours"))])


def test_guard_refuses_a_folder_where_a_file_is_wanted(tmp_path):
    with pytest.raises(OutputRefused, match="it is a folder"):
        check_outputs([tmp_path], overwrite=True)


def test_guard_refuses_a_parent_that_is_a_file(tmp_path):
    (tmp_path / "plain").write_text("x")
    with pytest.raises(OutputRefused, match="is not a folder"):
        check_outputs([tmp_path / "plain" / "out.png"])


def test_guard_refuses_two_outputs_on_one_path(tmp_path):
    with pytest.raises(OutputRefused, match="same path"):
        check_outputs([tmp_path / "a.json", Output(tmp_path / "b" / ".." / "a.json", "--csv")])


def test_guard_names_every_refused_path_one_line_each(tmp_path, small_split_dir):
    (tmp_path / "old.csv").write_text("x")
    with pytest.raises(OutputRefused) as info:
        check_outputs([tmp_path / "old.csv", small_split_dir / "p.csv"])
    lines = str(info.value).splitlines()
    assert len(lines) == 2 and all(line.startswith("refusing to write ") for line in lines)


# --- every command that writes ------------------------------------------------------------------

def test_predict_refuses_to_replace_labels(capsys, split_copy):
    labels = first_query(split_copy) / "labels.json"
    refused(capsys, ["predict", "--method", "center", "--data", str(split_copy), "--out", str(labels),
                     "--overwrite"], labels)


def test_predict_refuses_an_existing_file_unless_overwrite(capsys, small_split_dir, tmp_path):
    out = tmp_path / "center.csv"
    out.write_text("a user's own file\n")
    refused(capsys, ["predict", "--method", "center", "--data", str(small_split_dir), "--out", str(out)], out)
    assert not (tmp_path / "center.csv.meta.json").exists()
    assert main(["predict", "--method", "center", "--data", str(small_split_dir), "--out", str(out),
                 "--overwrite", "--no-progress"]) == 0
    assert out.read_text().startswith("query,satellite,row,col\n")


def test_predict_refuses_a_meta_file_it_did_not_write(capsys, small_split_dir, tmp_path):
    out = tmp_path / "center.csv"
    meta = tmp_path / "center.csv.meta.json"
    meta.write_text("my notes\n")
    refused(capsys, ["predict", "--method", "center", "--data", str(small_split_dir), "--out", str(out)], meta)
    assert not out.exists()


def test_overlay_refuses_to_replace_a_satellite_view(capsys, split_copy, tmp_path):
    pred = tmp_path / "p.csv"
    assert main(["predict", "--method", "center", "--data", str(split_copy), "--out", str(pred),
                 "--no-progress"]) == 0
    view = first_query(split_copy) / "Satellite" / "1.jpg"
    refused(capsys, ["overlay", "--data", str(split_copy), "--pred", str(pred), "--out", str(view),
                     "--overwrite"], view)


def test_overlay_refuses_to_write_into_a_source_tree(capsys, tiny_sources, small_split_dir, oracle_csv):
    root, _ = tiny_sources
    photo = sorted((root / "uav").rglob("*.JPG"))[0]
    refused(capsys, ["overlay", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--out",
                     str(photo), "--overwrite"], photo)


def test_overlay_writes_the_format_its_suffix_names(small_split_dir, oracle_csv, tmp_path, capsys):
    for name, magic in (("o.jpg", b"\xff\xd8\xff"), ("o.png", b"\x89PNG")):
        assert main(["overlay", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                     "--out", str(tmp_path / name)]) == 0
        assert (tmp_path / name).read_bytes().startswith(magic)
    assert main(["overlay", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--out", str(tmp_path / "o.gif")]) == 2
    assert "name a .png or .jpg file" in capsys.readouterr().err
    assert not (tmp_path / "o.gif").exists()


def test_export_refuses_to_replace_labels(capsys, split_copy, tmp_path):
    pred = tmp_path / "p.csv"
    assert main(["predict", "--method", "center", "--data", str(split_copy), "--out", str(pred),
                 "--no-progress"]) == 0
    labels = first_query(split_copy) / "labels.json"
    refused(capsys, ["export", "mcap", "--data", str(split_copy), "--pred", str(pred), "--out",
                     str(labels), "--overwrite"], labels)


def test_export_refuses_a_partial_submission_unless_allowed(capsys, small_split_dir, oracle_csv, tmp_path):
    partial = tmp_path / "partial.csv"
    partial.write_text("".join(oracle_csv.read_text().splitlines(keepends=True)[:-5]))
    out = tmp_path / "r.mcap"
    assert main(["export", "mcap", "--data", str(small_split_dir), "--pred", str(partial),
                 "--out", str(out)]) == 2
    assert "missing" in capsys.readouterr().err and not out.exists()
    assert main(["export", "mcap", "--data", str(small_split_dir), "--pred", str(partial),
                 "--out", str(out), "--allow-missing"]) == 0
    assert out.read_bytes().startswith(b"\x89MCAP")


def test_score_checks_every_output_before_writing_any(capsys, small_split_dir, oracle_csv, tmp_path):
    (tmp_path / "plain").write_text("x")
    json_out = tmp_path / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--json", str(json_out), "--plot", str(tmp_path / "plain" / "ma.png")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert not json_out.exists()


def test_score_refuses_an_output_that_is_a_folder_before_writing_any(capsys, small_split_dir, oracle_csv,
                                                                    tmp_path):
    (tmp_path / "plot.png").mkdir()
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "plot.png")]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def test_score_refuses_to_replace_an_existing_result(capsys, small_split_dir, oracle_csv, tmp_path):
    out = tmp_path / "r.json"
    out.write_text("{}")
    refused(capsys, ["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                     "--json", str(out)], out)
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--json", str(out), "--overwrite"]) == 0
    assert out.read_text() != "{}"


def test_score_refuses_an_output_through_links_that_loop_in_one_line(capsys, small_split_dir, oracle_csv,
                                                                      tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    out = tmp_path / "a" / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "links loop" in err[0] and "Traceback" not in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["a", "b", oracle_csv.name])  # nothing new


def test_score_refuses_to_replace_its_predictions(capsys, small_split_dir, oracle_csv):
    refused(capsys, ["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                     "--csv", str(oracle_csv), "--overwrite"], oracle_csv)


def test_demo_refuses_a_folder_inside_a_split(capsys, split_copy):
    target = split_copy / "demo"
    before = tree_digest(split_copy)
    assert main(["demo", "--out", str(target), "--no-models"]) == 2
    assert "refusing to write" in capsys.readouterr().err
    assert tree_digest(split_copy) == before and not target.exists()


# --- files readable like any Unix tool's ----------------------------------------------------------

@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_atomic_writes_honour_the_umask(tmp_path, umask_022):
    atomic.write_text(tmp_path / "a.txt", "x")
    assert mode(tmp_path / "a.txt") == 0o644
    os.umask(0o077)
    atomic.write_text(tmp_path / "b.txt", "x")
    assert mode(tmp_path / "b.txt") == 0o600


def test_atomic_replace_keeps_an_existing_files_mode(tmp_path, umask_022):
    target = tmp_path / "page.html"
    target.write_text("old")
    os.chmod(target, 0o664)
    atomic.write_text(target, "new")
    assert mode(target) == 0o664 and target.read_text() == "new"


def record_syncs(monkeypatch) -> list[tuple[str, str]]:
    """Every fsync and replace from now on, in order: ("fsync", what the descriptor names) and
    ("replace", the new name)."""
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(src, dst, **kw):
        events.append(("replace", os.fspath(dst)))
        return real_replace(src, dst, **kw)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return events


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="names descriptors through /proc")
@pytest.mark.parametrize("write", ["write_text", "atomic_path"])
def test_a_durable_write_syncs_the_file_before_the_rename_and_the_folder_after(write, tmp_path, monkeypatch):
    target = tmp_path / "last.pt"
    target.write_text("old")
    events = record_syncs(monkeypatch)
    if write == "write_text":
        atomic.write_text(target, "new", durable=True)
    else:
        with atomic.atomic_path(target, durable=True) as tmp:
            tmp.write_text("new")
    assert target.read_text() == "new"
    assert [kind for kind, _ in events] == ["fsync", "replace", "fsync"], events
    synced_file, renamed, synced_folder = (name for _, name in events)
    assert Path(synced_file).parent == tmp_path and Path(synced_file).name.startswith(".last.pt.")
    assert renamed == "last.pt" and synced_folder == str(tmp_path)


def test_a_plain_atomic_write_does_not_sync(tmp_path, monkeypatch):
    events = record_syncs(monkeypatch)
    atomic.write_text(tmp_path / "a.txt", "x")
    assert [kind for kind, _ in events] == ["replace"]


@pytest.mark.parametrize("syscall", ["renameat2", "check then rename"])
@pytest.mark.parametrize("taken_by", ["empty folder", "file"])
def test_rename_new_never_replaces_what_took_the_name(syscall, taken_by, tmp_path, monkeypatch):
    if syscall != "renameat2":
        monkeypatch.setattr(atomic, "_renameat2", lambda: None)
    staged, dest = tmp_path / "staged", tmp_path / "dest"
    staged.mkdir()
    (staged / "made.txt").write_text("new")
    dest.mkdir() if taken_by == "empty folder" else dest.write_text("theirs")
    with pytest.raises(FileExistsError):
        atomic.rename_new(staged, dest)  # rename(2) replaces both an empty folder and a file
    assert (dest.is_dir() and not any(dest.iterdir())) if taken_by == "empty folder" else dest.read_text() == "theirs"
    assert (staged / "made.txt").read_text() == "new"
    (dest.rmdir() if taken_by == "empty folder" else dest.unlink())
    atomic.rename_new(staged, dest)
    assert (dest / "made.txt").read_text() == "new" and not staged.exists()


@pytest.mark.parametrize("command, writer", [("fixture", "ul14tools.fixtures._write_queries"),
                                             ("synth", "ul14tools.synth.tree._write")])
def test_a_new_folder_whose_name_is_taken_while_it_is_written_is_left_as_it_is(command, writer, tmp_path,
                                                                                monkeypatch, capsys):
    dest = tmp_path / "made"

    def taken_meanwhile(*args):  # another command makes the folder while this one writes
        dest.mkdir()
        return [] if command == "fixture" else {}

    monkeypatch.setattr(writer, taken_meanwhile)
    assert main([command, str(dest), "--seed", "0"]) == 2
    assert f"{dest}: made by another command meanwhile" in capsys.readouterr().err
    assert list(dest.iterdir()) == [] and list(tmp_path.iterdir()) == [dest]  # no staging folder left


def test_written_splits_and_results_are_readable_by_others(tmp_path, umask_022, oracle_csv,
                                                            small_split_dir):
    from ul14tools.fixtures import make_test_split

    split = make_test_split(tmp_path / "fresh", seed=3).root
    assert mode(split) == 0o755
    query = first_query(split)
    assert mode(query / "labels.json") == 0o644 and mode(query / "GPS_info.json") == 0o644
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--json", str(tmp_path / "r.json"), "--csv", str(tmp_path / "r.csv")]) == 0
    assert mode(tmp_path / "r.json") == 0o644 and mode(tmp_path / "r.csv") == 0o644


# --- sources ------------------------------------------------------------------------------------

@pytest.mark.parametrize("line, why", [
    ("a.tif TN95 TE8 BN94 BE9", "latitudes"),
    ("a.tif TN47 TE181 BN46 BE182", "longitudes"),
    ("a.tif TN47 TN48 TE8 BN46 BE9", "TN given twice"),
])
def test_posinfo_refuses_corners_off_the_globe(tmp_path, line, why):
    path = tmp_path / "PosInfo.txt"
    path.write_text(line + "\n")
    with pytest.raises(LayoutError, match=why) as info:
        parse_posinfo(path)
    assert f"{path}: line 1" in str(info.value)


def test_fixture_and_synth_refuse_a_folder_inside_a_split(capsys, split_copy):
    before = tree_digest(split_copy)
    assert main(["fixture", str(split_copy / "fx")]) == 2
    assert main(["synth", str(first_query(split_copy) / "sx"), "--seed", "1", "--places", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("refusing to write") == 2
    assert tree_digest(split_copy) == before and not (split_copy / "fx").exists()


def test_fixture_refuses_a_folder_inside_a_source_tree(capsys, tiny_sources):
    root, _ = tiny_sources
    assert main(["fixture", str(root / "fx")]) == 2
    assert "source tree" in capsys.readouterr().err and not (root / "fx").exists()


def test_guard_refuses_an_existing_folder_that_cannot_be_written(tmp_path):
    import subprocess

    folder = tmp_path / "locked"
    folder.mkdir()
    # root ignores mode bits; the immutable flag binds root too (skip where chattr is unavailable)
    if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        os.chmod(folder, 0o500)
        if os.access(folder, os.W_OK):
            pytest.skip("cannot make a folder unwritable here")
    try:
        with pytest.raises(OutputRefused, match="the folder is not writable"):
            check_outputs([Output(folder, folder=True)])
    finally:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        os.chmod(folder, 0o755)


def test_demo_reruns_over_its_own_folder_but_keeps_a_users_file(tmp_path):
    import io

    from ul14tools.demo import SynthSpec, run_demo

    out, small = tmp_path / "demo", SynthSpec(places=2, queries=1, world_px=1000)  # 500 px after downsampling: the default 1800 px views are within 4x
    run_demo(out, synth=small, models=False, stream=io.StringIO())
    run_demo(out, synth=small, models=False, stream=io.StringIO())  # its own files: replaced
    (out / "results" / "my-notes.txt").write_text("precious")
    with pytest.raises(FileExistsError, match="results/my-notes.txt"):
        run_demo(out, synth=small, models=False, stream=io.StringIO())
    assert (out / "results" / "my-notes.txt").read_text() == "precious"


def test_a_demo_whose_build_leaves_a_query_out_stops_and_writes_nothing(tmp_path, monkeypatch):
    import io

    from ul14tools.builder import writer
    from ul14tools.demo import SynthSpec, run_demo
    from ul14tools.errors import ProblemsError

    start, refused = writer.QueryWriter.start, []

    def start_all_but_the_first(self, plan, uav_size):  # as a photo that cannot be read would
        if not refused:
            refused.append(plan.name)
            raise ValueError("its UAV photo cannot be read")
        return start(self, plan, uav_size)

    monkeypatch.setattr(writer.QueryWriter, "start", start_all_but_the_first)
    out = tmp_path / "demo"
    with pytest.raises(ProblemsError, match="the demo's test split was not built whole") as exc:
        run_demo(out, synth=SynthSpec(places=2, queries=1, world_px=1000), workers=1, models=False,
                 stream=io.StringIO())
    assert f"{refused[0]}: not built: its UAV photo cannot be read" in str(exc.value)
    assert list(tmp_path.iterdir()) == []  # no --out, no staging folder left


def test_an_interrupted_demo_folder_is_replaced_only_when_it_holds_demo_folders(tmp_path, capsys):
    import json as _json

    from ul14tools.demo import MARKER

    out = tmp_path / "demo"
    (out / "sources").mkdir(parents=True)
    (out / "sources" / "partial.tif").write_bytes(b"x")
    (out / MARKER).write_text(_json.dumps({"written_by": "ul14 demo", "complete": False}))
    (out / "thesis.tex").write_text("mine")
    assert main(["demo", "--out", str(out), "--no-models"]) == 2
    assert "thesis.tex" in capsys.readouterr().err and (out / "thesis.tex").is_file()


def test_a_leaderboard_board_is_protected_from_other_commands(capsys, small_split_dir, oracle_csv, tmp_path):
    result = tmp_path / "r.json"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(result)]) == 0
    board = tmp_path / "board"
    assert main(["leaderboard", "add", str(result), "--method", "Oracle", "--board", str(board),
                 "--new-board", "--new-dataset", "small"]) == 0
    assert main(["leaderboard", "render", "--board", str(board)]) == 0  # its own board
    record = board / "board.json"
    before = digest(record)
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv),
                 "--json", str(record), "--overwrite"]) == 2
    assert "leaderboard" in capsys.readouterr().err and digest(record) == before
