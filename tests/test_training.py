"""Training and inference on the CPU: data, checkpoints and resume, predict -> score, DDP."""
import dataclasses
import json
import os
import socket

import numpy as np
import pytest

if os.environ.get("CI"):
    import torch
else:
    torch = pytest.importorskip("torch")

from ul14tools.cli import main  # noqa: E402
from ul14tools.models.dataset import UL14TrainDataset as TrainDataset  # noqa: E402
from ul14tools.models.infer import predict_with_model  # noqa: E402
from ul14tools.models.train import TrainConfig, build_model, load_model, loss_on_batch, train  # noqa: E402
from ul14tools.synth.tree import SynthSpec  # noqa: E402


def _cfg(splits, out, **kw):
    train_dir, test_dir = splits
    base = dict(model="wamf-fpi", data=str(train_dir), out=str(out), epochs=2, batch_size=2, sat_size=64,
                uav_size=32, seed=1)
    base.update(kw)
    return TrainConfig(**base)


def test_training_labels_are_rounded_like_the_builders(splits):
    ds = TrainDataset(splits[0], sat_size=64, uav_size=32, seed=4)
    from ul14tools.crop import draw_view_box
    s = ds.samples[0]
    rng = np.random.default_rng([4, 0, 0])
    k = int(rng.integers(len(s.windows)))
    window_side = 160
    size = max(8, int(rng.uniform(512, 1000) * window_side / 1280))
    row, col = s.labels[k]
    box = draw_view_box(rng, row, col, size, 0.9)
    expected = [round((row - box.top) * 64 / size), round((col - box.left) * 64 / size)]
    assert ds[0][2].tolist() == expected


def test_training_crops_keep_the_uav_inside_and_are_deterministic(splits):
    ds = TrainDataset(splits[0], sat_size=64, uav_size=32, window_reference=1280, seed=4)
    assert len(ds) == 3
    a = ds[1]
    b = ds[1]
    torch.testing.assert_close(a[1], b[1])
    assert a[0].shape == (3, 32, 32) and a[1].shape == (3, 64, 64)
    ds.set_epoch(1)
    assert not torch.equal(ds[1][1], a[1])
    for epoch in range(5):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            row, col = ds[i][2].tolist()
            # the UAV lies in the central 90 % of the crop (plus rounding)
            assert 0.05 * 64 - 1 <= row <= 0.95 * 64 + 1 and 0.05 * 64 - 1 <= col <= 0.95 * 64 + 1


def test_resume_gives_the_same_model_as_one_run(splits, tmp_path):
    # milestones=(1,): the learning rate drops after epoch 1, so resuming must restore the
    # scheduler as well as the weights and the optimiser
    straight = train(_cfg(splits, tmp_path / "a", milestones=(1,)), show_progress=False)
    assert straight["epochs"] == 2 and (tmp_path / "a" / "last.pt").is_file()
    train(_cfg(splits, tmp_path / "b", epochs=1, milestones=(1,)), show_progress=False)
    resumed = train(_cfg(splits, tmp_path / "b", milestones=(1,)), resume=True, show_progress=False)
    assert [h["epoch"] for h in resumed["history"]] == [1, 2]
    a, _ = load_model(tmp_path / "a" / "last.pt")
    b, _ = load_model(tmp_path / "b" / "last.pt")
    for (name, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items()):
        torch.testing.assert_close(pa, pb, msg=name)
    history = json.loads((tmp_path / "a" / "history.json").read_text())
    assert len(history) == 2 and all(np.isfinite(h["loss"]) for h in history)
    states = [torch.load(tmp_path / run / "last.pt", weights_only=True) for run in ("a", "b")]
    assert [g["lr"] for g in states[0]["optimizer"]["param_groups"]] == \
        [g["lr"] for g in states[1]["optimizer"]["param_groups"]] == pytest.approx([4e-4 * 0.2, 6e-4 * 0.2])


def test_each_seed_has_its_own_data_order_which_ddp_deals_out(splits, tmp_path):
    from torch.utils.data import DistributedSampler

    from ul14tools.models.train import epoch_loader

    data = list(range(40))

    def order(seed, epoch, world=1, rank=0):
        cfg = _cfg(splits, tmp_path, seed=seed, batch_size=4)
        sampler = DistributedSampler(data, num_replicas=world, rank=rank, seed=0) if world > 1 else None
        return [int(i) for batch in epoch_loader(data, cfg, epoch, world, sampler, torch.Generator()) for i in batch]

    assert sorted(order(0, 0)) == data and order(0, 3) == order(0, 3)
    # seeding with seed + epoch gave seed s + 1 the order of seed s one epoch later
    assert order(0, 1) != order(1, 0) and order(1, 5) != order(2, 4) and order(0, 0) != order(0, 1)
    ranks = [order(0, 3, world=2, rank=r) for r in range(2)]
    assert sorted(ranks[0] + ranks[1]) == data  # each item once, over the two processes


def test_predict_from_a_checkpoint_and_score(splits, tmp_path, capsys):
    train_dir, test_dir = splits
    assert main(["train", "--model", "fpi", "--data", str(train_dir), "--val", str(test_dir), "--out",
                 str(tmp_path / "run"), "--epochs", "1", "--batch-size", "2", "--sat-size", "64",
                 "--uav-size", "32", "--milestones", "1", "--no-progress"]) == 0
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert state["config"]["milestones"] == (1,)
    assert [g["lr"] for g in state["optimizer"]["param_groups"]] == pytest.approx([4e-4 * 0.2, 6e-4 * 0.2])
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert 0 <= history[0]["val_rds"] <= 1
    pred = tmp_path / "pred.csv"
    assert main(["predict", "--checkpoint", str(tmp_path / "run" / "last.pt"), "--data", str(test_dir),
                 "--out", str(pred), "--heatmaps", str(tmp_path / "heat"), "--no-progress"]) == 0
    assert len(list((tmp_path / "heat").glob("*.png"))) == 6
    out = tmp_path / "r.json"
    assert main(["score", "--data", str(test_dir), "--pred", str(pred), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["overall"]["rds"] == pytest.approx(history[0]["val_rds"])
    # validation also scored the authors' decoding, as predict --decode authors makes it
    theirs = tmp_path / "theirs.csv"
    assert main(["predict", "--checkpoint", str(tmp_path / "run" / "last.pt"), "--data", str(test_dir),
                 "--out", str(theirs), "--decode", "authors", "--no-progress"]) == 0
    assert theirs.read_text() == (tmp_path / "run" / "val-epoch1-authors.csv").read_text()
    assert main(["score", "--data", str(test_dir), "--pred", str(theirs), "--json", str(out), "--overwrite"]) == 0
    assert json.loads(out.read_text())["overall"]["rds"] == pytest.approx(history[0]["val_rds_authors"])
    # the same model in memory predicts the same file
    model, _ = load_model(tmp_path / "run" / "last.pt")
    patch_embed = model.sat_branch.model.patch_embed.proj.weight
    assert patch_embed.is_contiguous(memory_format=torch.channels_last)  # for_inference on the CPU
    again = predict_with_model(model, test_dir, tmp_path / "again.csv", show_progress=False)
    assert again.read_text() == pred.read_text()
    assert _exit_code(["predict", "--data", str(test_dir), "--out", str(pred)]) == 2  # neither method nor model


def _exit_code(argv) -> int:
    """main's exit status, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_training_prints_a_line_per_epoch_without_progress_bars(splits, tmp_path, capsys):
    train_dir, test_dir = splits
    assert main(["train", "--model", "wamf-fpi", "--data", str(train_dir), "--val", str(test_dir), "--out",
                 str(tmp_path / "run"), "--epochs", "2", "--batch-size", "2", "--sat-size", "64",
                 "--uav-size", "32", "--milestones", "1", "--no-progress"]) == 0
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("ul14 train: epoch")]
    assert lines == [f"ul14 train: epoch {h['epoch']}/2: loss {h['loss']:.4f}, lr {lr}, "
                     f"val RDS {100 * h['val_rds']:.2f} (authors' decoding {100 * h['val_rds_authors']:.2f})"
                     for h, lr in zip(history, ("0.0004", "8e-05"))]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank, world, port, cfg, batch, out_dir):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank),
                      LOCAL_RANK=str(rank))
    import torch.distributed as dist
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.manual_seed(0)
    model = build_model(cfg)
    net = torch.nn.parallel.DistributedDataParallel(model)
    uav, sat, labels = (t[rank::world] for t in batch)
    loss_on_batch(net, uav, sat, labels, cfg, core=model).backward()
    if rank == 0:
        torch.save({"weights": model.state_dict(),
                    "grads": {n: p.grad for n, p in model.named_parameters() if p.grad is not None}},
                   out_dir / "ddp.pt")
    dist.destroy_process_group()


def test_ddp_on_two_cpu_processes_equals_one_process(splits, tmp_path):
    # no drop path: each process draws its own masks, one process on the whole batch others
    cfg = _cfg(splits, tmp_path, drop_path=0.0)
    ds = TrainDataset(splits[0], sat_size=64, uav_size=32, seed=0)
    items = [ds[i % len(ds)] for i in range(4)]
    batch = tuple(torch.stack([it[k] for it in items]) for k in range(3))
    torch.multiprocessing.start_processes(_ddp_worker, args=(2, _free_port(), cfg, batch, tmp_path), nprocs=2,
                                          start_method="spawn")
    saved = torch.load(tmp_path / "ddp.pt", weights_only=True)
    model = build_model(cfg)
    model.load_state_dict(saved["weights"])  # the very weights the two processes trained
    loss_on_batch(model, *batch, cfg).backward()
    single = {n: p.grad for n, p in model.named_parameters() if p.grad is not None}
    ddp = saved["grads"]
    assert set(ddp) == set(single) and len(single) > 100
    for name in single:
        torch.testing.assert_close(ddp[name], single[name], rtol=1e-4, atol=1e-6, msg=lambda m: f"{name}: {m}")


def test_demo_with_the_models(tmp_path):
    from ul14tools.demo import run_demo

    small = SynthSpec(places=3, queries=1, world_px=900, uav_size=96)
    summary = run_demo(tmp_path / "demo", synth=small, workers=1, models=True, model_epochs=1)
    assert {"fpi", "wamf-fpi"} <= set(summary)
    for name in ("fpi", "wamf-fpi"):
        assert 0 <= summary[name]["overall"]["rds"] <= 1
        assert (tmp_path / "demo" / "models" / name / "last.pt").is_file()
        # trained in the demo's staging folder, renamed into place at the end: the checkpoint
        # records the paths within the demo folder, which are there now
        config = torch.load(tmp_path / "demo" / "models" / name / "last.pt", weights_only=True)["config"]
        assert (config["data"], config["out"]) == ("data/train", f"models/{name}")
        assert (tmp_path / "demo" / config["data"]).is_dir() and (tmp_path / "demo" / config["out"]).is_dir()
    entries = list((tmp_path / "demo" / "leaderboard" / "entries").glob("*.json"))
    assert len(entries) == 6


def test_training_under_torchrun_with_two_cpu_processes(splits, tmp_path):
    import subprocess
    import sys

    train_dir, _ = splits
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), "-m", "ul14tools.cli", "train", "--model", "wamf-fpi", "--data",
           str(train_dir), "--out", str(out), "--epochs", "1", "--batch-size", "2", "--sat-size", "64",
           "--uav-size", "32", "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    history = json.loads((out / "history.json").read_text())
    # 3 samples padded to 4 by the sampler: 2 per process, batch 2 in total = 1 per process and step
    assert history[0]["step"] == 2
    model, cfg = load_model(out / "last.pt")
    assert cfg.model == "wamf-fpi"


@pytest.mark.parametrize("turns", range(4))
@pytest.mark.parametrize("transpose", [False, True])
@pytest.mark.parametrize("label", [(2, 6), (0, 3), (5, 0), (8, 8)])
def test_dihedral_moves_the_label_with_the_images(turns, transpose, label):
    """Each pixel holds its own centre (row + 0.5, col + 0.5); after the symmetry, the map from
    new to old centres is read off the images themselves and inverted, which moves the label as
    a position (measured from the top-left edge, as heatmap cells are), independently of the
    index arithmetic in ``dihedral``."""
    from ul14tools.models.data import dihedral

    n = 9
    rows, cols = torch.meshgrid(torch.arange(n) + 0.5, torch.arange(n) + 0.5, indexing="ij")
    sat = torch.stack([rows, cols, torch.zeros_like(rows)]).double()
    uav = torch.randn(3, n, n).double()
    new_uav, new_sat, new_label = dihedral(uav, sat, label, turns, transpose)
    new_centres = torch.stack([rows.flatten(), cols.flatten(), torch.ones(n * n)], 1).double()
    old_centres = new_sat[:2].reshape(2, -1).T
    affine = torch.linalg.lstsq(new_centres, old_centres).solution.T  # old = A @ new + b
    a, b = affine[:, :2], affine[:, 2]
    expected = torch.linalg.solve(a, torch.tensor(label).double() - b).round().long().clamp(max=n - 1)
    assert new_label == tuple(expected.tolist())
    # the UAV image is turned exactly as the satellite image
    sat_in_the_uav_slot, _, _ = dihedral(sat, uav, label, turns, transpose)
    torch.testing.assert_close(new_sat, sat_in_the_uav_slot)
    if turns or transpose:
        assert not torch.equal(new_uav, uav)


def test_the_eight_symmetries_differ():
    from ul14tools.models.data import dihedral

    img = torch.arange(3 * 5 * 5).reshape(3, 5, 5).float()
    seen = {dihedral(img, img, (1, 2), t, f)[1].numpy().tobytes() for t in range(4) for f in (False, True)}
    assert len(seen) == 8


def test_uav_rotation_turns_about_the_centre_counter_clockwise():
    from ul14tools.models.data import rotate_about_centre

    img = np.zeros((21, 31, 3), np.uint8)
    img[10, 15] = 255          # the centre
    img[10, 20] = 128          # 5 px right of it
    out = rotate_about_centre(img, 90.0)
    assert out[10, 15, 0] == 255
    assert out[5, 15, 0] == 128  # right of centre -> above it after a quarter turn counter-clockwise
    assert out[10, 20, 0] == 0


def test_augmentation_keeps_the_crops_of_a_plain_run(splits):
    from ul14tools.models.data import dihedral

    plain = TrainDataset(splits[0], sat_size=64, uav_size=32, seed=4)
    turned = TrainDataset(splits[0], sat_size=64, uav_size=32, seed=4, augment=("uav-rotation",))
    both = TrainDataset(splits[0], sat_size=64, uav_size=32, seed=4, augment=("uav-rotation", "dihedral"))
    for i in range(len(plain)):
        a, b, c = plain[i], turned[i], both[i]
        torch.testing.assert_close(a[1], b[1])  # same satellite crop and label
        assert a[2].tolist() == b[2].tolist()
        assert not torch.equal(a[0], b[0])      # another heading of the same photo
        torch.testing.assert_close(b[0], turned[i][0])  # deterministic
        # the dihedral view is a symmetry of the plain one, its label within a pixel of the
        # plain label's image under that symmetry (the exact rule: test above)
        matches = [(t, f) for t in range(4) for f in (False, True)
                   if torch.equal(dihedral(a[0], a[1], (0, 0), t, f)[1], c[1])]
        assert matches
        moved = dihedral(a[0], a[1], tuple(a[2].tolist()), *matches[0])[2]
        assert moved == tuple(c[2].tolist())
        torch.testing.assert_close(dihedral(b[0], b[1], (0, 0), *matches[0])[0], c[0])  # UAV alike
    with pytest.raises(ValueError, match="unknown augmentation"):
        TrainDataset(splits[0], augment=("mixup",))


def test_train_refuses_an_unknown_augmentation(splits, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--model", "wamf-fpi", "--data", str(splits[0]), "--out", str(tmp_path / "o"),
              "--augment", "uav-rotation,mixup"])
    assert exc.value.code == 2
    assert "unknown augmentation 'mixup'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_checkpoint_whose_weights_do_not_fit_is_refused(splits, tmp_path):
    train(_cfg(splits, tmp_path / "run", epochs=1, max_steps=1), show_progress=False)
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    dropped = next(k for k in state["model"] if "lateral" in k)
    del state["model"][dropped]
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"bad\.pt: its weights do not fit"):
        load_model(tmp_path / "bad.pt")


def test_the_cli_offers_exactly_the_datasets_augmentations(splits):
    from ul14tools.cli import _augment_list
    from ul14tools.models import AUGMENTATIONS

    assert _augment_list(",".join(AUGMENTATIONS)) == AUGMENTATIONS
    TrainDataset(splits[0], sat_size=64, uav_size=32, augment=AUGMENTATIONS)[0]  # accepted there too


# --- --device and --no-amp ---------------------------------------------------------------------

def _no_gpu():
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU")


def test_auto_takes_the_cpu_without_a_gpu_and_runs_no_amp_there():
    from ul14tools.models.devices import choose_device

    _no_gpu()
    choice = choose_device("auto", amp=True)
    assert choice.device == torch.device("cpu") and choice.amp is False
    assert choice.line == "device: cpu (no GPU found; full precision)"


@pytest.mark.parametrize("device", ["cuda", "cuda:1"])
def test_train_refuses_a_device_this_machine_lacks_before_any_work(splits, tmp_path, capsys, device):
    _no_gpu()
    out = tmp_path / "run"
    assert main(["train", "--model", "fpi", "--data", str(splits[0]), "--out", str(out), "--device", device,
                 "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"ul14 train: --device {device}: no CUDA GPU is visible to torch")
    assert not out.exists()


def test_train_and_predict_name_their_device_and_no_amp_is_recorded(splits, tmp_path, capsys):
    train_dir, test_dir = splits
    run = tmp_path / "run"
    assert main(["train", "--model", "fpi", "--data", str(train_dir), "--out", str(run), "--epochs", "1",
                 "--batch-size", "2", "--sat-size", "64", "--uav-size", "32", "--max-steps", "1",
                 "--device", "cpu", "--no-amp", "--no-progress"]) == 0
    assert "ul14 train: device: cpu (--device cpu; full precision)" in capsys.readouterr().err.splitlines()
    assert torch.load(run / "last.pt", weights_only=True)["config"]["amp"] is False
    recorded = (run / "config.toml").read_text()
    assert "no_amp = true" in recorded and "device" not in recorded  # the device is the machine's, not the run's
    pred = tmp_path / "pred.csv"
    assert main(["predict", "--checkpoint", str(run / "last.pt"), "--data", str(test_dir), "--out", str(pred),
                 "--device", "auto", "--no-progress"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("device: cpu (no GPU found") and out[1].startswith(f"wrote {pred}")
    if not torch.backends.mps.is_available():
        assert _exit_code(["predict", "--checkpoint", str(run / "last.pt"), "--data", str(test_dir), "--out",
                           str(tmp_path / "mps.csv"), "--device", "mps"]) == 2
        assert "--device mps: Apple's Metal (mps) is not available" in capsys.readouterr().err
        assert not (tmp_path / "mps.csv").exists()


def test_device_flags_apply_to_a_checkpoint_only(splits, tmp_path, capsys):
    _, test_dir = splits
    assert main(["predict", "--method", "center", "--data", str(test_dir), "--out", str(tmp_path / "c.csv"),
                 "--device", "cpu", "--no-amp"]) == 2
    assert "--no-amp, --device apply to --checkpoint only" in capsys.readouterr().err
    assert _exit_code(["train", "--model", "fpi", "--data", str(test_dir), "--out", str(tmp_path / "r"),
                       "--device", "gpu0"]) == 2
    assert "give auto|cpu|cuda|cuda:N|mps" in capsys.readouterr().err


def test_the_recorded_config_may_differ_in_its_paths_only(splits, tmp_path):
    cfg = _cfg(splits, tmp_path / "run", epochs=1, max_steps=1)
    with pytest.raises(ValueError, match="only the paths"):
        train(cfg, show_progress=False, recorded=dataclasses.replace(cfg, seed=2))
    assert not (tmp_path / "run").exists()  # refused before anything is written
    train(cfg, show_progress=False, epoch_log=False,
          recorded=dataclasses.replace(cfg, data="data/train", out="models/run"))
    config = torch.load(tmp_path / "run" / "last.pt", weights_only=True)["config"]
    assert (config["data"], config["out"], config["seed"]) == ("data/train", "models/run", cfg.seed)
