"""The ``ul14`` command: what each subcommand writes and says, ``predict``'s registered methods,
and ``train --config`` (help texts: test_cli_help.py)."""
import csv
import dataclasses
import io
import json
import tomllib
from pathlib import Path

import cv2
import pytest

from ul14tools import baselines
from ul14tools.cli import build_parser, main
from ul14tools.fixtures import write_predictions_csv
from ul14tools.layout import read_test_split
from ul14tools.splitmeta import manifest_path


# --- score --------------------------------------------------------------------------------------
@pytest.fixture
def scored(capsys, small_split_dir, oracle_csv, tmp_path):
    """``ul14 score`` of the oracle with every output: (stdout, {kind: path})."""
    paths = {k: tmp_path / f"r.{k}" for k in ("json", "csv", "png")}
    code = main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--protocol", "geodesic",
                 "--thresholds", "2.5,5,50", "--json", str(paths["json"]), "--csv", str(paths["csv"]),
                 "--plot", str(paths["png"])])
    assert code == 0
    return capsys.readouterr().out, paths


def test_score_prints_the_markdown_tables(scored):
    markdown, _ = scored
    for heading in ("### Overall", "### By map size", "### By place", "### By UAV height (m)"):
        assert heading in markdown
    assert "protocol `geodesic`" in markdown and "MA@2.5" in markdown


def test_score_json_records_the_data_set_and_every_group(scored, small_split_dir):
    result = json.loads(scored[1]["json"].read_text())
    assert result["protocol"] == "geodesic"
    assert result["dataset"]["pairs"] == 144
    assert result["dataset"]["fingerprint"] == read_test_split(small_split_dir).fingerprint()
    assert set(result["overall"]["ma"]) == {"2.5", "5", "50"}
    assert list(result["by_map_size"]) == [str(m) for m in range(700, 1900, 100)]
    assert set(result["by_place"]) == {"Alder", "Birch"} and set(result["by_height"]) == {"80", "90", "100"}
    for group in [result["overall"], *result["by_map_size"].values()]:
        assert 0 <= group["rds"] <= 1 and all(0 <= v <= 1 for v in group["ma"].values())


def test_score_csv_has_a_row_per_group_as_in_the_json(scored):
    result = json.loads(scored[1]["json"].read_text())
    rows = list(csv.DictReader(io.StringIO(scored[1]["csv"].read_text())))
    assert len(rows) == 1 + 12 + 2 + 3
    assert float(rows[0]["rds"]) == result["overall"]["rds"]
    assert float(rows[0]["ma@5"]) == result["overall"]["ma"]["5"]


def test_score_plot_is_a_picture(scored):
    img = cv2.imread(str(scored[1]["png"]))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 300


def test_score_reports_the_swapped_offset_defect(capsys, make_split, tmp_path):
    split = make_split(seed=9, swap_offsets=True)
    pred = tmp_path / "p.csv"
    rows = [v.label_row for q in split.queries for v in q.views]
    cols = [v.label_col for q in split.queries for v in q.views]
    write_predictions_csv(pred, split, rows, cols)
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(split.root), "--pred", str(pred), "--json", str(out)]) == 0
    markdown = capsys.readouterr().out
    n_bad = json.loads(out.read_text())["dataset"]["inconsistent_views"]
    assert n_bad > 100
    assert f"WARNING: {n_bad} view(s) whose label" in markdown


def test_bad_thresholds_are_refused(small_split_dir, oracle_csv):
    with pytest.raises(SystemExit) as info:
        main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--thresholds", "3,x"])
    assert info.value.code == 2


# --- fixture and manifest -----------------------------------------------------------------------
def test_fixture_writes_the_split_and_names_it(capsys, tmp_path):
    dest = tmp_path / "fx"
    assert main(["fixture", str(dest), "--queries", "1", "--views", "3", "--seed", "4"]) == 0
    split = read_test_split(dest)
    assert len(split.queries) == 6 and split.n_views == 18
    assert capsys.readouterr().out.splitlines() == [f"wrote {dest}: 6 queries, 18 views",
                                                    f"fingerprint {split.fingerprint()}"]


def test_fixture_never_overwrites(tmp_path):
    dest = tmp_path / "fx"
    assert main(["fixture", str(dest), "--queries", "1", "--views", "1"]) == 0
    before = sorted(p.relative_to(dest) for p in dest.rglob("*"))
    assert main(["fixture", str(dest)]) == 2
    assert sorted(p.relative_to(dest) for p in dest.rglob("*")) == before


def test_manifest_is_written_again_with_the_fingerprint(capsys, tmp_path):
    dest = tmp_path / "fx"
    assert main(["fixture", str(dest), "--queries", "1", "--views", "2"]) == 0
    manifest_path(dest).unlink()
    capsys.readouterr()
    assert main(["manifest", str(dest)]) == 0
    fingerprint = read_test_split(dest).fingerprint()
    assert json.loads(manifest_path(dest).read_text())["fingerprint"] == fingerprint
    assert capsys.readouterr().out.startswith(f"wrote {manifest_path(dest)}: 12 views")


# --- predict ------------------------------------------------------------------------------------
@pytest.mark.parametrize("choice, message", [
    ([], "one of the arguments --method --checkpoint is required"),
    (["--method", "center", "--checkpoint", "x.pt"], "not allowed with argument"),
], ids=["neither", "both"])
def test_predict_needs_one_of_method_and_checkpoint(choice, message, capsys, small_split_dir, tmp_path):
    out = tmp_path / "p.csv"
    with pytest.raises(SystemExit) as info:
        main(["predict", "--data", str(small_split_dir), "--out", str(out), *choice])
    assert info.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_predict_names_the_file_it_wrote(capsys, small_split_dir, tmp_path):
    out = tmp_path / "p.csv"
    assert main(["predict", "--method", "center", "--data", str(small_split_dir), "--out", str(out),
                 "--no-progress"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {out}: 144 predictions in ")


@pytest.fixture
def registry(monkeypatch):
    """The predictor registry, restored after the test."""
    baselines.list_predictors()  # the built-in ones registered before the copy
    monkeypatch.setattr(baselines, "_PREDICTORS", dict(baselines._PREDICTORS))
    return baselines


def _top_left(query, *, seed, fov_deg):
    return [(v.name, 0.0, 0.0, False) for v in query.views]


def test_a_registered_predictor_runs_through_predict(registry, small_split_dir, tmp_path):
    registry.register_predictor("top-left", "the first pixel")(_top_left)
    assert registry.list_predictors()[:4] == ("center", "random", "ncc", "sift")
    assert registry.list_predictors()[-1] == "top-left"
    out = tmp_path / "p.csv"
    assert main(["predict", "--method", "top-left", "--data", str(small_split_dir), "--out", str(out),
                 "--no-progress"]) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 144 and {(float(r["row"]), float(r["col"])) for r in rows} == {(0.0, 0.0)}


def test_a_predictor_name_is_registered_once(registry):
    with pytest.raises(ValueError, match="'ncc' is registered already"):
        registry.register_predictor("ncc", "another")(_top_left)


def test_an_unknown_predictor_is_named_with_the_known_ones(registry):
    with pytest.raises(ValueError, match="unknown method 'nope'; choose from center, random, ncc, sift"):
        registry.get_predictor("nope")


# --- train --config (parsed only) ---------------------------------------------------------------
def _write(path, text):
    path.write_text(text)
    return path


@pytest.fixture
def run_toml(tmp_path):
    return _write(tmp_path / "run.toml", 'model = "fpi"\ndata = "ds/train"\nout = "runs/a"\nepochs = 3\n'
                                         'milestones = [1, 2]\naugment = ["dihedral"]\nno_pyramid = true\n')


def test_config_file_sets_the_training_flags(run_toml, tmp_path):
    args = build_parser().parse_args(["train", "--config", str(run_toml)])
    assert (args.model, args.epochs, args.milestones, args.augment) == ("fpi", 3, (1, 2), ("dihedral",))
    assert args.no_pyramid is True and args.batch_size == 16  # the flag's own default


def test_config_file_paths_are_taken_from_its_folder(run_toml, tmp_path):
    args = build_parser().parse_args(["train", "--config", str(run_toml)])
    assert (args.data, args.out) == (tmp_path / "ds" / "train", tmp_path / "runs" / "a")


def test_command_line_flags_override_the_config_file(run_toml):
    args = build_parser().parse_args(["train", "--epochs", "7", "--config", str(run_toml), "--model", "wamf-fpi"])
    assert (args.epochs, args.model, args.milestones) == (7, "wamf-fpi", (1, 2))


def test_config_file_is_found_by_an_abbreviated_flag(run_toml):
    assert build_parser().parse_args(["train", f"--conf={run_toml}"]).epochs == 3


def test_required_flags_stay_required_without_a_config_file(capsys):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["train", "--epochs", "2"])
    assert info.value.code == 2
    assert "the following arguments are required: --model, --data, --out" in capsys.readouterr().err


def test_unknown_config_key_is_refused_naming_the_file_and_key(capsys, tmp_path):
    path = _write(tmp_path / "run.toml", 'model = "fpi"\nepoch = 3\n')
    with pytest.raises(SystemExit) as info:
        main(["train", "--config", str(path), "--data", "d", "--out", "o"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"--config {path}: unknown key 'epoch' (did you mean 'epochs'?)" in err


@pytest.mark.parametrize("line, problem", [
    ('epochs = "many"', "epochs = 'many': invalid int value"),
    ("epochs = 2.5", "epochs = 2.5: invalid int value"),
    ('no_pyramid = "yes"', "no_pyramid = 'yes': expected true or false"),
    ("lr = true", "lr = True: a bool is not a value of this option"),
    ('uav_input = "round"', "uav_input = 'round': choose from square, squash"),
    ('augment = ["spin"]', "augment = ['spin']: unknown augmentation 'spin'"),
    ("milestones = []", "milestones = []: expected at least one value"),
], ids=["text for int", "float for int", "text for flag", "bool for float", "bad choice",
        "bad augmentation", "empty list"])
def test_bad_config_value_is_refused_naming_the_key(line, problem, capsys, tmp_path):
    path = _write(tmp_path / "run.toml", line + "\n")
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["train", "--config", str(path)])
    assert info.value.code == 2
    assert f"--config {path}: {problem}" in capsys.readouterr().err


@pytest.mark.parametrize("content, problem", [
    (None, "cannot read it"), (b"epochs = \n", "not a TOML file: "), (b"\xff = 1\n", "not a TOML file: ")],
    ids=["missing", "bad TOML", "not UTF-8"])
def test_unreadable_config_file_is_refused_naming_it(content, problem, capsys, tmp_path):
    path = tmp_path / "run.toml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["train", "--config", str(path)])
    assert info.value.code == 2
    assert f"--config {path}: {problem}" in capsys.readouterr().err


# --- train: the run folder keeps the resolved options -------------------------------------------
class FakeTraining(list):
    """The configs models.train.train was called with; ``fail``: it refuses them."""

    fail = False

    def __call__(self, cfg, resume=False, overwrite=False, show_progress=True, **_):
        self.append(cfg)
        if self.fail:
            raise ValueError(f"{cfg.data}: no such split folder (--data)")
        Path(cfg.out).mkdir(parents=True, exist_ok=True)
        (Path(cfg.out) / "last.pt").write_bytes(b"weights")
        return {"epochs": cfg.epochs, "step": 4, "history": [], "checkpoint": str(Path(cfg.out) / "last.pt")}


@pytest.fixture
def fake_train(monkeypatch):
    """models.train.train replaced by a FakeTraining (the checks before it are the real ones)."""
    pytest.importorskip("torch")
    from ul14tools.models import train as training

    fake = FakeTraining()
    monkeypatch.setattr(training, "train", fake)
    return fake


def _train_argv(tmp_path, *extra):
    return ["train", "--model", "wamf-fpi", "--data", str(tmp_path / "ds"), "--out", str(tmp_path / "run"),
            "--epochs", "2", "--milestones", "1", "--no-progress", *extra]


def test_train_keeps_the_resolved_options_in_the_run_folder(fake_train, capsys, tmp_path):
    assert main(_train_argv(tmp_path, "--augment", "dihedral")) == 0
    config = tmp_path / "run" / "config.toml"
    values = tomllib.loads(config.read_text())
    assert values["model"] == "wamf-fpi" and values["epochs"] == 2 and values["milestones"] == [1]
    assert values["augment"] == ["dihedral"] and values["data"] == str(tmp_path / "ds")
    assert values["drop_path"] == fake_train[0].drop_path and values["xcorr_scale"] == 0.01
    assert not {"resume", "overwrite", "no_progress", "config"} & set(values)
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {config}"


def test_the_recorded_config_trains_the_same_run_again(fake_train, tmp_path):
    assert main(_train_argv(tmp_path, "--lr", "1e-5", "--no-upsample")) == 0
    assert main(["train", "--config", str(tmp_path / "run" / "config.toml"), "--out", str(tmp_path / "b")]) == 0
    first, again = fake_train
    assert again == dataclasses.replace(first, out=str(tmp_path / "b"))


def test_a_refused_run_leaves_no_config(fake_train, capsys, tmp_path):
    fake_train.fail = True
    assert main(_train_argv(tmp_path)) == 2
    assert "no such split folder (--data)" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_refused_resume_puts_back_the_config_of_the_run(fake_train, tmp_path):
    assert main(_train_argv(tmp_path)) == 0
    config = tmp_path / "run" / "config.toml"
    before = config.read_bytes()
    fake_train.fail = True
    assert main(_train_argv(tmp_path, "--resume", "--epochs", "5")) == 2
    assert config.read_bytes() == before


def test_resuming_from_the_recorded_config_leaves_it_as_it_is(fake_train, tmp_path):
    assert main(_train_argv(tmp_path)) == 0
    config = tmp_path / "run" / "config.toml"
    stamp = config.stat().st_mtime_ns
    assert main(["train", "--config", str(config), "--resume"]) == 0
    assert config.stat().st_mtime_ns == stamp and len(fake_train) == 2


def test_a_config_written_by_an_earlier_version_resumes_its_run(fake_train, tmp_path):
    # an earlier ul14tools wrote another version in the header and knew fewer flags: the run's
    # own config.toml, given as --config, is rewritten with today's options, not refused as an input
    assert main(_train_argv(tmp_path)) == 0
    config = tmp_path / "run" / "config.toml"
    old = config.read_text().replace("(ul14tools ", "(ul14tools 0.0.1; was ", 1)
    old = "".join(line for line in old.splitlines(keepends=True) if not line.startswith("equal_fusion"))
    config.write_text(old)
    assert main(["train", "--config", str(config), "--resume"]) == 0
    assert len(fake_train) == 2 and fake_train[1] == fake_train[0]
    assert "equal_fusion = false" in config.read_text() and "0.0.1" not in config.read_text()


def test_allow_test_split_is_recorded_only_where_it_was_given(fake_train, tmp_path):
    assert main(_train_argv(tmp_path)) == 0
    values = tomllib.loads((tmp_path / "run" / "config.toml").read_text())
    assert "allow_test_split" not in values and values["model"] == "wamf-fpi"


def test_a_config_toml_of_ones_own_in_the_run_folder_is_not_replaced(fake_train, capsys, tmp_path):
    (tmp_path / "run").mkdir()
    mine = _write(tmp_path / "run" / "config.toml", "# my notes\n")
    assert main(_train_argv(tmp_path)) == 2
    assert "config.toml" in capsys.readouterr().err
    assert mine.read_text() == "# my notes\n" and not fake_train


# --- messages -----------------------------------------------------------------------------------
def test_leaderboard_add_names_the_entry_it_wrote(capsys, small_split_dir, oracle_csv, tmp_path):
    result, board = tmp_path / "r.json", tmp_path / "board"
    assert main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(result)]) == 0
    capsys.readouterr()
    assert main(["leaderboard", "add", str(result), "--method", "oracle", "--board", str(board),
                 "--new-board", "--pipeline-check"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"wrote {board}") and line.endswith(".json")


# --- demo ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from ul14tools.demo import run_demo
    from ul14tools.synth.tree import SynthSpec

    out = tmp_path_factory.mktemp("demo") / "demo"
    small = SynthSpec(places=2, queries=1, world_px=1024, uav_size=128)
    summary = run_demo(out, synth=small, workers=1, models=False)
    return out, small, summary


def test_demo_scores_every_training_free_method(demo):
    out, _, summary = demo
    assert set(summary) == {"center", "random", "ncc", "sift"}
    for method in summary:
        assert 0 < summary[method]["overall"]["rds"] < 1
    assert json.loads((out / "summary.json").read_text()) == summary


def test_demo_writes_plots_board_and_replay(demo):
    out = demo[0]
    assert (out / "results" / "center-ma.png").is_file()
    assert (out / "leaderboard" / "index.html").is_file()
    assert len(list((out / "leaderboard" / "entries").glob("*.json"))) == 4
    assert len(list(out.glob("replay-*.mcap"))) == 1


def recorded_staging(out):
    """Every text file under the demo folder ``out`` that names a staging folder (one of
    ``.<name>.<random>.partial``, which is renamed onto ``out`` at the end), with the line."""
    found = []
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            text = path.read_bytes().decode("latin-1")  # a checkpoint's pickle names its config's paths
        if ".partial" in text:
            found.append(str(path.relative_to(out)))
    return found


def test_demo_records_the_paths_its_files_have_once_in_place(demo):
    # The demo writes into a staging folder renamed onto --out at the end: a path into it names
    # nothing afterwards. What its files record is relative to the demo folder, and is there.
    out = demo[0]
    assert recorded_staging(out) == []
    for method in ("center", "sift"):
        meta = json.loads((out / "predictions" / f"{method}.csv.meta.json").read_text())
        assert meta["data"] == "data/test" and (out / meta["data"] / ".ul14tools" / "manifest.json").is_file()
        result = json.loads((out / "results" / f"{method}.json").read_text())
        assert result["submission"] == f"predictions/{method}.csv" and (out / result["submission"]).is_file()
    report = json.loads((out / "data" / "test" / ".ul14tools" / "build-report.json").read_text())
    for record in report["sizes"]["by_orthophoto"]:  # relative to SRC, as sources.json names them
        assert not Path(record["orthophoto"]).is_absolute()
        assert (out / "sources" / record["orthophoto"]).is_file()


def test_demo_may_rewrite_its_own_folder(demo):
    from ul14tools.demo import run_demo

    out, small, summary = demo
    assert run_demo(out, synth=small, workers=1, models=False) == summary


def test_demo_refuses_a_foreign_folder(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep")
    assert main(["demo", "--out", str(foreign)]) == 2
    assert (foreign / "precious.txt").read_text() == "keep"
