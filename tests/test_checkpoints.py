"""Checkpoints and run folders: nothing a user has is lost, every bad file gets one clear line.

Reading checkpoints (damaged, foreign, malicious, mismatched configs), the run folder of
``ul14 train`` (--resume / --overwrite), the inputs checked before any work, and the output
guard of prediction.
"""
import hashlib
import os
import pickle
import shutil
from pathlib import Path

import pytest
from conftest import TINY_TRAIN

if os.environ.get("CI"):
    import torch
else:
    torch = pytest.importorskip("torch")

from ul14tools.cli import main  # noqa: E402
from ul14tools.layout import read_test_split  # noqa: E402
from ul14tools.models.checkpoints import CheckpointError  # noqa: E402
from ul14tools.models.infer import for_inference, predict_with_model  # noqa: E402
from ul14tools.models.train import load_model  # noqa: E402
from ul14tools.outputs import OutputRefused  # noqa: E402

TINY = TINY_TRAIN  # the smallest `ul14 train` run (conftest.py)


@pytest.fixture
def run_copy(wamf_run, tmp_path):
    dest = tmp_path / "run"
    shutil.copytree(wamf_run, dest)
    return dest


def _train(splits, out, *extra, model="wamf-fpi"):
    return main(["train", "--model", model, "--data", str(splits[0]), "--out", str(out), *TINY, *extra])


def _predict(checkpoint, data, out, *extra):
    return main(["predict", "--checkpoint", str(checkpoint), "--data", str(data), "--out", str(out),
                 "--no-progress", *extra])


def _snapshot(folder: Path) -> dict:
    """Every file under ``folder`` with its content hash: to show that nothing changed."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def _edited(run: Path, dest: Path, edit) -> Path:
    """A copy of the run's checkpoint with ``edit(state)`` applied."""
    state = torch.load(run / "last.pt", weights_only=True)
    edit(state)
    torch.save(state, dest)
    return dest


class Payload:
    """A pickle that would create ``marker`` when unpickled by a loader that runs code."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return Path.touch, (self.marker,)


# --- predicting from a checkpoint -------------------------------------------------------------

def test_training_writes_its_checkpoint_and_history_durably(splits, tmp_path, monkeypatch):
    """A machine that crashes mid-run keeps the last epoch's checkpoint whole: each epoch's
    last.pt and history.json are synced before they replace the old ones, and the folder after."""
    from test_outputs import record_syncs
    out = tmp_path / "run"
    events = record_syncs(monkeypatch)
    assert _train(splits, out) == 0
    for name in ("last.pt", "history.json"):
        at = [i for i, event in enumerate(events) if event == ("replace", name)]
        assert at, f"{name} was not written by a rename: {events}"
        for i in at:
            assert events[i - 1][0] == "fsync" and Path(events[i - 1][1]).name.startswith(f".{name}."), events
            assert events[i + 1] == ("fsync", str(out)), events


def test_predict_refuses_to_write_its_predictions_over_the_checkpoint(wamf_run, splits, tmp_path, capsys):
    ckpt = tmp_path / "X.pt"
    shutil.copy(wamf_run / "last.pt", ckpt)
    before = _snapshot(tmp_path)
    assert _predict(ckpt, splits[1], ckpt) == 2
    err = _one_line(capsys)
    assert str(ckpt) in err and "input" in err
    assert _snapshot(tmp_path) == before


def test_predict_refuses_an_existing_file_without_overwrite(wamf_run, splits, tmp_path, capsys):
    pred = tmp_path / "pred.csv"
    pred.write_text("mine\n")
    assert _predict(wamf_run / "last.pt", splits[1], pred) == 2
    assert "--overwrite" in _one_line(capsys)
    assert pred.read_text() == "mine\n"
    assert _predict(wamf_run / "last.pt", splits[1], pred, "--overwrite") == 0
    assert pred.read_text().startswith("query,satellite,row,col\n")


def test_predict_refuses_heatmaps_inside_the_split(wamf_run, splits, tmp_path, capsys):
    test_dir = splits[1]
    before = _snapshot(test_dir)
    assert _predict(wamf_run / "last.pt", test_dir, tmp_path / "p.csv", "--heatmaps", str(test_dir / "heat")) == 2
    assert "--heatmaps" in _one_line(capsys)
    assert _snapshot(test_dir) == before and not (tmp_path / "p.csv").exists()


def _tiny_model():
    from ul14tools.models import create_model

    torch.manual_seed(0)
    return for_inference(create_model("fpi", sat_size=64, uav_size=32))


def test_predict_with_model_guards_its_output(splits, tmp_path):
    pred = tmp_path / "pred.csv"
    pred.write_text("mine\n")
    model = _tiny_model()
    with pytest.raises(OutputRefused, match="pred.csv"):
        predict_with_model(model, splits[1], pred, show_progress=False)
    assert pred.read_text() == "mine\n"
    query = next(p for p in sorted(splits[1].iterdir()) if (p / "labels.json").is_file())
    with pytest.raises(OutputRefused, match="inside the input folder"):
        predict_with_model(model, splits[1], query / "labels.json", show_progress=False, overwrite=True)
    predict_with_model(model, splits[1], pred, show_progress=False, overwrite=True)
    assert pred.read_text().startswith("query,satellite,row,col\n")


# --- heatmap files: only those ul14 wrote are replaced without --overwrite ------------------------

def _first_heatmap(test_dir: Path, folder: Path) -> Path:
    query = read_test_split(test_dir).queries[0]
    return folder / f"{query.name}_{Path(query.views[0].name).stem}.png"


def test_predict_refuses_a_users_file_in_the_heatmap_folder(wamf_run, splits, tmp_path, capsys):
    heat = tmp_path / "heat"
    heat.mkdir()
    mine = _first_heatmap(splits[1], heat)
    mine.write_text("mine")
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "p.csv", "--heatmaps", str(heat)) == 2
    err = _one_line(capsys)
    assert str(mine) in err and "--overwrite" in err
    assert mine.read_text() == "mine" and sorted(heat.iterdir()) == [mine]
    assert not (tmp_path / "p.csv").exists()  # refused before any work


def test_predict_overwrite_replaces_a_users_heatmap(wamf_run, splits, tmp_path):
    heat = tmp_path / "heat"
    heat.mkdir()
    mine = _first_heatmap(splits[1], heat)
    mine.write_text("mine")
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "p.csv", "--heatmaps", str(heat), "--overwrite") == 0
    assert mine.read_bytes().startswith(b"\x89PNG")


def test_predict_replaces_the_heatmaps_it_wrote_before(wamf_run, splits, tmp_path):
    heat = tmp_path / "heat"
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "a.csv", "--heatmaps", str(heat)) == 0
    first = _snapshot(heat)
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "b.csv", "--heatmaps", str(heat)) == 0
    again = _snapshot(heat)
    pngs = {k: v for k, v in first.items() if k.endswith(".png")}
    assert len(pngs) == 6 and {k: again[k] for k in pngs} == pngs


def test_predict_refuses_a_heatmap_it_wrote_once_the_user_changed_it(wamf_run, splits, tmp_path, capsys):
    heat = tmp_path / "heat"
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "a.csv", "--heatmaps", str(heat)) == 0
    edited = _first_heatmap(splits[1], heat)
    edited.write_bytes(edited.read_bytes()[::-1])
    assert _predict(wamf_run / "last.pt", splits[1], tmp_path / "b.csv", "--heatmaps", str(heat)) == 2
    assert str(edited) in _one_line(capsys)
    assert not (tmp_path / "b.csv").exists()


# --- damaged, foreign and malicious files -------------------------------------------------------

def _garbage(run, path):
    path.write_bytes(bytes(range(256)) * 40)


def _empty(run, path):
    path.write_bytes(b"")


def _truncated(run, path):
    data = (run / "last.pt").read_bytes()
    path.write_bytes(data[:len(data) // 2])


def _a_csv(run, path):
    path.write_text("query,satellite,row,col\nBirch_150_0,0.jpg,1,2\n")


def _a_list(run, path):
    torch.save([1, 2, 3], path)


def _a_bare_state_dict(run, path):
    torch.save(torch.load(run / "last.pt", weights_only=True)["model"], path)


def _a_folder(run, path):
    path.mkdir()


@pytest.mark.parametrize("make, says", [
    (_garbage, "not a PyTorch file"), (_empty, "empty file"), (_truncated, "truncated"),
    (_a_csv, "not a PyTorch file"), (_a_list, "not a ul14tools checkpoint"),
    (_a_bare_state_dict, "no format tag"), (_a_folder, "is a folder"),
])
def test_a_file_that_is_no_checkpoint_is_refused_in_one_line(make, says, wamf_run, splits, tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    make(wamf_run, bad)
    assert _predict(bad, splits[1], tmp_path / "pred.csv") == 2
    err = _one_line(capsys)
    assert str(bad) in err and says in err
    assert "weights_only" not in err
    assert not (tmp_path / "pred.csv").exists()


def _a_middle_weight(state) -> str:
    floats = [k for k, v in state["model"].items() if v.is_floating_point()]
    return floats[len(floats) // 2]


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_checkpoint_with_non_finite_weights_is_refused_naming_the_tensor(value, wamf_run, splits, tmp_path,
                                                                           capsys):
    name = _a_middle_weight(torch.load(wamf_run / "last.pt", weights_only=True))

    def spoil(state):
        state["model"][name].view(-1)[-1] = value

    bad = _edited(wamf_run, tmp_path / "diverged.pt", spoil)
    assert _predict(bad, splits[1], tmp_path / "pred.csv") == 2
    err = _one_line(capsys)
    assert str(bad) in err and name in err and "NaN or infinite" in err
    assert not (tmp_path / "pred.csv").exists()


def test_pretrained_weights_with_nan_are_refused_naming_the_tensor(splits, tmp_path, capsys):
    import timm

    state = timm.create_model("twins_pcpvt_small", pretrained=False).state_dict()
    state["patch_embeds.0.proj.weight"][0, 0, 0, 0] = float("nan")
    bad = tmp_path / "pcpvt.pth"
    torch.save(state, bad)
    assert _train(splits, tmp_path / "run", "--pretrained", str(bad)) == 2
    err = _one_line(capsys)
    assert str(bad) in err and "patch_embeds.0.proj.weight" in err
    assert not (tmp_path / "run" / "last.pt").exists()


def _drop_key(key):
    return lambda state: state["config"].pop(key)


def _set_key(key, value):
    return lambda state: state["config"].__setitem__(key, value)


@pytest.mark.parametrize("edit, says", [
    (_drop_key("sat_size"), "its config lacks sat_size"),
    (_drop_key("model"), "its config lacks model"),
    (_set_key("colour", "red"), "unknown keys colour"),
    (_set_key("sat_size", "64"), "wrong type: sat_size = '64'"),
    (_set_key("model", "fpi"), "do not fit the fpi model its config describes"),
    (_set_key("model", "resnet"), "describes no model we can build"),
    (_set_key("model_options", {"colour": 1}), "describes no model we can build"),
    (lambda state: state.pop("config"), "its config is a NoneType"),
    (lambda state: state.__setitem__("format", "other/2"), "its format is 'other/2'"),
    (lambda state: state["model"].pop("fusion_logits"), "1 missing (first: fusion_logits)"),
])
def test_a_checkpoint_whose_config_or_weights_do_not_fit_is_refused(edit, says, wamf_run, tmp_path):
    bad = _edited(wamf_run, tmp_path / "bad.pt", edit)
    with pytest.raises(CheckpointError) as exc:
        load_model(bad)
    message = str(exc.value)
    assert len(message.splitlines()) == 1 and message.startswith(f"{bad}: ") and says in message


def test_a_wamf_checkpoint_whose_config_says_fpi_is_refused_by_predict(wamf_run, splits, tmp_path, capsys):
    bad = _edited(wamf_run, tmp_path / "fpi.pt", _set_key("model", "fpi"))
    assert _predict(bad, splits[1], tmp_path / "pred.csv") == 2
    err = _one_line(capsys)
    assert str(bad) in err and "look like a wamf-fpi model's" in err


def _write_zip_pickle(payload, path):
    torch.save({"format": "ul14tools-checkpoint/1", "config": payload}, path)


def _write_legacy_pickle(payload, path):  # the format of torch.save before PyTorch 1.6
    with open(path, "wb") as f:
        pickle.dump({"model": payload}, f, protocol=2)


@pytest.mark.parametrize("write", [_write_zip_pickle, _write_legacy_pickle])
def test_a_malicious_pickle_is_refused_and_runs_nothing(write, splits, tmp_path, capsys):
    # the payload works: a loader that runs code creates the marker
    control = tmp_path / "control"
    pickle.loads(pickle.dumps(Payload(control)))
    assert control.exists()
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    write(Payload(marker), evil)
    assert _predict(evil, splits[1], tmp_path / "pred.csv") == 2
    err = _one_line(capsys)
    assert str(evil) in err and "refused" in err
    assert "weights_only" not in err
    assert not marker.exists()
    # as pretrained backbone weights: the same loader
    assert _train(splits, tmp_path / "run", "--pretrained", str(evil)) == 2
    err = _one_line(capsys)
    assert str(evil) in err and "weights_only" not in err
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_damaged_pretrained_weights_are_refused_in_one_line(splits, tmp_path, capsys):
    bad = tmp_path / "pcpvt.pth"
    bad.write_bytes(b"\x80\x02garbage")
    assert _train(splits, tmp_path / "run", "--pretrained", str(bad)) == 2
    err = _one_line(capsys)
    assert str(bad) in err and "damaged" in err
    assert not (tmp_path / "run").exists()


# --- the run folder of ul14 train -------------------------------------------------------------

def _fake_run(folder, name):
    folder.mkdir()
    (folder / name).write_bytes(b"a user's earlier run\n")


@pytest.mark.parametrize("name", ["last.pt", "best-epoch3.pt", "history.json"])
def test_train_refuses_a_folder_with_an_earlier_run(name, splits, tmp_path, capsys):
    run = tmp_path / "run"
    _fake_run(run, name)
    before = _snapshot(run)
    assert _train(splits, run) == 2
    err = _one_line(capsys)
    assert str(run) in err and name in err and "--resume" in err and "--overwrite" in err
    assert _snapshot(run) == before


def test_train_refuses_to_replace_a_real_checkpoint_without_resume(run_copy, splits, capsys):
    before = _snapshot(run_copy)
    assert _train(splits, run_copy) == 2
    assert "--resume" in _one_line(capsys)
    assert _snapshot(run_copy) == before


def test_train_overwrite_starts_a_new_run(splits, tmp_path, capsys):
    run = tmp_path / "run"
    _fake_run(run, "history.json")
    assert _train(splits, run, "--overwrite") == 0
    history = (run / "history.json").read_text()
    assert '"epoch": 1' in history and "earlier run" not in history
    load_model(run / "last.pt")


def test_train_resume_without_a_checkpoint_is_refused(splits, tmp_path, capsys):
    run = tmp_path / "run"
    assert _train(splits, run, "--resume") == 2
    err = _one_line(capsys)
    assert str(run) in err and "no last.pt" in err
    assert not run.exists()


def test_train_refuses_resume_and_overwrite_together(run_copy, splits, capsys):
    before = _snapshot(run_copy)
    assert _train(splits, run_copy, "--resume", "--overwrite") == 2
    assert "not both" in _one_line(capsys)
    assert _snapshot(run_copy) == before


@pytest.mark.parametrize("extra, model, says", [
    ((), "fpi", "model 'fpi' (the run: 'wamf-fpi')"),
    (("--lr", "1e-3"), "wamf-fpi", "lr 0.001 (the run: 0.0004)"),
    (("--no-pyramid",), "wamf-fpi", "model_options"),
])
def test_train_resume_with_other_options_than_the_runs_is_refused(extra, model, says, run_copy, splits, capsys):
    before = _snapshot(run_copy)
    assert _train(splits, run_copy, "--resume", "--epochs", "2", *extra, model=model) == 2
    err = _one_line(capsys)
    assert str(run_copy / "last.pt") in err and says in err
    assert _snapshot(run_copy) == before


def test_train_resume_from_a_damaged_checkpoint_is_refused(run_copy, splits, capsys):
    data = (run_copy / "last.pt").read_bytes()
    (run_copy / "last.pt").write_bytes(data[:1000])
    before = _snapshot(run_copy)
    assert _train(splits, run_copy, "--resume", "--epochs", "2") == 2
    assert str(run_copy / "last.pt") in _one_line(capsys)
    assert _snapshot(run_copy) == before


def test_train_resume_continues_the_run(run_copy, splits):
    # --max-steps counts over the whole run: one more step, in a second epoch
    assert _train(splits, run_copy, "--resume", "--epochs", "2", "--max-steps", "2") == 0
    state = torch.load(run_copy / "last.pt", weights_only=True)
    assert state["epoch"] == 2 and state["step"] == 2 and [h["epoch"] for h in state["history"]] == [1, 2]


def test_a_run_cut_by_max_steps_inside_an_epoch_resumes_only_to_its_limit(splits, tmp_path, capsys):
    """Batch 1 over the 3 training pairs: 3 steps an epoch, the run ends after the first. Resumed
    at its limit there is nothing to add (before: one more step and epoch at every resume);
    with more steps it cannot go on as one run would have (that epoch's schedule step was
    taken), so it is refused in one line and left as it is."""
    run, cut = tmp_path / "run", ("--batch-size", "1", "--epochs", "3")  # --max-steps 1 (TINY)
    assert _train(splits, run, *cut, model="fpi") == 0
    capsys.readouterr()
    assert _train(splits, run, *cut, "--resume", model="fpi") == 0
    state = torch.load(run / "last.pt", weights_only=True)
    assert (state["epoch"], state["step"], len(state["history"])) == (1, 1, 1)
    capsys.readouterr()
    before = _snapshot(run)
    assert _train(splits, run, *cut, "--resume", "--max-steps", "3", model="fpi") == 2
    err = _one_line(capsys)
    assert str(run / "last.pt") in err and "part-way through epoch 1" in err and "--overwrite" in err
    assert _snapshot(run) == before


@pytest.mark.parametrize("where", ["data", "split", "query"])
def test_train_refuses_an_out_folder_in_data(where, splits, capsys):
    train_dir, test_dir = splits
    query = next(p for p in sorted(test_dir.iterdir()) if (p / "labels.json").is_file())
    out = {"data": train_dir, "split": test_dir / "run", "query": query / "run"}[where]
    before = _snapshot(test_dir), _snapshot(train_dir)
    assert _train(splits, out) == 2
    assert "refusing to write" in _one_line(capsys)
    assert (_snapshot(test_dir), _snapshot(train_dir)) == before


def test_train_refuses_pretrained_weights_at_the_checkpoint_it_would_write(run_copy, splits, capsys):
    before = _snapshot(run_copy)
    assert _train(splits, run_copy, "--overwrite", "--pretrained", str(run_copy / "last.pt")) == 2
    err = _one_line(capsys)
    assert "last.pt" in err and "input" in err
    assert _snapshot(run_copy) == before


# --- validation files in the run folder are outputs too ------------------------------------------

def test_train_refuses_a_users_val_file_in_the_run_folder(splits, tmp_path, capsys, no_work):
    run = tmp_path / "run"
    run.mkdir()
    mine = run / "val-epoch1.csv"
    mine.write_text("mine\n")
    assert _train(splits, run, "--val", str(splits[1])) == 2
    err = _one_line(capsys)
    assert str(mine) in err and "--overwrite" in err
    assert sorted(run.iterdir()) == [mine] and mine.read_text() == "mine\n"


def test_train_overwrite_replaces_a_users_val_file(splits, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "val-epoch1-authors.csv").write_text("mine\n")
    assert _train(splits, run, "--val", str(splits[1]), "--overwrite") == 0
    assert (run / "val-epoch1-authors.csv").read_text().startswith("query,satellite,row,col\n")


def test_a_new_try_of_a_run_replaces_its_own_val_files(splits, tmp_path):
    run = tmp_path / "run"
    assert _train(splits, run, "--val", str(splits[1])) == 0
    for name in ("last.pt", "history.json", "config.toml"):  # as if the run had failed after validating
        (run / name).unlink(missing_ok=True)
    assert _train(splits, run, "--val", str(splits[1])) == 0
    assert (run / "last.pt").is_file()


# --- every input checked before any work ---------------------------------------------------------

@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if training gets as far as building a model."""
    import ul14tools.models.train as train_module

    def refuse(*args, **kwargs):
        raise AssertionError("a model was built before the inputs were checked")

    monkeypatch.setattr(train_module, "build_model", refuse)
    monkeypatch.setattr(train_module, "build_checked", refuse)


@pytest.mark.parametrize("flag", ["--val", "--data", "--pretrained"])
def test_train_checks_a_missing_input_before_any_work(flag, splits, tmp_path, capsys, no_work):
    missing = tmp_path / "MISSING"
    run = tmp_path / "run"
    if flag == "--data":
        code = main(["train", "--model", "wamf-fpi", "--data", str(missing), "--out", str(run), *TINY])
    else:
        code = _train(splits, run, flag, str(missing))
    assert code == 2
    assert str(missing) in _one_line(capsys)
    assert not run.exists()


def test_train_checks_an_unreadable_val_split_before_any_work(splits, tmp_path, capsys, no_work):
    val = tmp_path / "val"
    (val / "Birch_150_0").mkdir(parents=True)  # a query folder without its files
    assert _train(splits, tmp_path / "run", "--val", str(val)) == 2
    assert "Birch_150_0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.fixture
def no_reading(monkeypatch):
    """Fail the test if training gets as far as reading the train split."""
    import ul14tools.models.train as train_module

    def refuse(*args, **kwargs):
        raise AssertionError("the train split was read before the options were checked")

    monkeypatch.setattr(train_module, "UL14TrainDataset", refuse)


def test_train_names_an_unknown_backbone_before_reading_data(splits, tmp_path, capsys, no_reading):
    assert _train(splits, tmp_path / "run", "--backbone", "no_such_backbone") == 2
    err = _one_line(capsys)
    assert "no_such_backbone" in err and "timm.list_models(" in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("flag", ["--epochs", "--batch-size", "--max-steps"])
def test_train_refuses_a_count_below_one_before_any_work(flag, splits, tmp_path, capsys, no_reading):
    assert _train(splits, tmp_path / "run", flag, "0") == 2
    assert f"{flag} 0: must be from 1 to " in _one_line(capsys)
    assert not (tmp_path / "run").exists()


def test_train_refuses_an_ablation_the_model_lacks_before_any_work(splits, tmp_path, capsys, no_reading):
    assert _train(splits, tmp_path / "run", "--no-pyramid", model="fpi") == 2
    err = _one_line(capsys)
    assert "'fpi' has no option pyramid" in err and "--no-pyramid" in err
    assert not (tmp_path / "run").exists()


def test_train_refuses_a_test_split_as_training_data(splits, tmp_path, capsys, no_reading):
    run = tmp_path / "run"
    code = main(["train", "--model", "wamf-fpi", "--data", str(splits[1]), "--out", str(run), *TINY])
    assert code == 2
    err = _one_line(capsys)
    assert str(splits[1]) in err and "test split" in err and "--allow-test-split" in err
    assert not run.exists()


def test_train_on_a_test_split_when_asked(splits, tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--model", "wamf-fpi", "--data", str(splits[1]), "--out", str(run), *TINY,
                 "--allow-test-split"]) == 0
    assert (run / "last.pt").is_file()
    assert "allow_test_split = true" in (run / "config.toml").read_text()


def test_train_refuses_a_train_split_as_val(splits, tmp_path, capsys, no_reading):
    run = tmp_path / "run"
    assert _train(splits, run, "--val", str(splits[0])) == 2
    err = _one_line(capsys)
    assert err.count("--val") == 1 and "train split" in err and str(splits[0]) in err
    assert not run.exists()


# --- training processes (DDP) --------------------------------------------------------------------

def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_log_their_mean_loss_and_resume_only_as_two(splits, tmp_path, capsys):
    """torchrun with two CPU processes (gloo), one step of one pair each at drop path 0: the
    epoch's loss is the mean of both processes' losses, computed here again from the same
    weights and pairs; the checkpoint records the two, and a resume in one process is refused."""
    import json
    import subprocess
    import sys

    from ul14tools.cli import build_parser
    from ul14tools.cli.train import train_config
    from ul14tools.models.dataset import UL14TrainDataset
    from ul14tools.models.train import build_model, epoch_loader, loss_on_batch

    out = tmp_path / "ddp"
    argv = ["train", "--model", "fpi", "--backbone", "deit_tiny_patch16_224", "--drop-path", "0", "--data",
            str(splits[0]), "--out", str(out), "--seed", "1", *TINY]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), "-m", "ul14tools.cli", *argv]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    (record,) = json.loads((out / "history.json").read_text())
    assert torch.load(out / "last.pt", weights_only=True)["world"] == 2

    cfg = train_config(build_parser().parse_args(argv))
    torch.manual_seed(cfg.seed)  # the initial weights, as train() draws them
    model = build_model(cfg).train()
    dataset = UL14TrainDataset(cfg.data, cfg.sat_size, cfg.uav_size, seed=cfg.seed)
    losses = []
    for rank in range(2):
        sampler = torch.utils.data.DistributedSampler(dataset, num_replicas=2, rank=rank, seed=0)
        uav, sat, labels = next(iter(epoch_loader(dataset, cfg, 0, 2, sampler, torch.Generator())))
        with torch.no_grad():
            losses.append(loss_on_batch(model, uav, sat, labels, cfg).item())
    assert abs(losses[0] - losses[1]) > 1e-4  # else the mean could not be told from rank 0's
    assert record["loss"] == pytest.approx(sum(losses) / 2, rel=1e-4)

    capsys.readouterr()
    assert main([*argv, "--resume", "--epochs", "2"]) == 2
    err = _one_line(capsys)
    assert str(out / "last.pt") in err and "trained in 2 process(es), this resume has 1" in err


def test_a_checkpoint_without_its_process_count_resumes_as_one_process(run_copy, splits):
    _edited(run_copy, run_copy / "last.pt", lambda state: state.pop("world", None))  # as before it was recorded
    assert _train(splits, run_copy, "--resume", "--epochs", "2", "--max-steps", "2") == 0
    state = torch.load(run_copy / "last.pt", weights_only=True)
    assert state["epoch"] == 2 and state["world"] == 1
