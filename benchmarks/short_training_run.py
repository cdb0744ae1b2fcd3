#!/usr/bin/env python3
"""A short CPU training run on the synthetic world, scored beside the training-free floors.

Not a speed benchmark: it measures what a few minutes of training reach. Every step is the
``ul14`` command a user would type, run as its own process:

1. ``ul14 synth`` (6 places, ``--queries`` UAV images per place and height, 2400 px worlds);
2. ``ul14 build train`` on the first five places (jpg windows, one per imagery year) and
   ``ul14 build test`` on the sixth (12 views per query): the test place is never trained on;
3. ``ul14 train`` per configuration given with ``--config NAME=FLAGS`` (default: WAMF-FPI on a
   ResNet-18 pyramid and on the paper's PCPVT-S, both with ``--augment uav-rotation,dihedral``),
   at 160 px satellite / 64 px UAV, batch 8, the paper's optimiser, lr drops at --milestones;
4. ``ul14 predict --checkpoint`` and ``ul14 score --json`` for each model, plus
   ``ul14 predict --method center`` and ``--method random`` on the same test split;
5. prints (and with ``--out-md`` writes) a Markdown table: RDS, MA@20, MA@50, median error,
   training wall time, the validation RDS after each epoch, and the machine.

Run:  .venv/bin/python benchmarks/short_training_run.py --workdir DIR [--epochs 24]
      [--config NAME="--model wamf-fpi --backbone resnet18 ..."] [--out-md F]
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

from common import machine_info, write_markdown

AUG = "--augment uav-rotation,dihedral"
DEFAULT_CONFIGS = {
    "wamf-fpi, ResNet-18 pyramid": f"--model wamf-fpi --backbone resnet18 {AUG}",
    "wamf-fpi, PCPVT-S (paper)": f"--model wamf-fpi {AUG}",
}
TRAIN_PLACES = "Alder,Birch,Cedar,Dogwood,Elm"
TEST_PLACE = "Fir"


def ul14(*args: str) -> float:
    """Run one ul14 command (same interpreter), fail loudly, return its wall seconds."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ul14tools.cli", *args], check=True)
    return time.perf_counter() - start


def score(data: Path, pred: Path) -> dict:
    out = pred.with_suffix(".score.json")
    ul14("score", "--data", str(data), "--pred", str(pred), "--json", str(out))
    return json.loads(out.read_text())["overall"]


def row(name: str, s: dict, extra: str = "") -> str:
    ma = {float(k): 100 * v for k, v in s["ma"].items()}  # fractions -> %
    return (f"| {name} | {100 * s['rds']:.2f} | {ma[20.0]:.2f} | {ma[50.0]:.2f} | "
            f"{s['median_error_m']:.1f} | {extra} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workdir", required=True, type=Path, help="data, runs and scores go here")
    p.add_argument("--queries", type=int, default=20, help="UAV images per place and height (default 20)")
    p.add_argument("--epochs", type=int, default=24)
    p.add_argument("--milestones", default="12,18,21")
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--config", action="append", default=[], metavar="NAME=FLAGS",
                   help="a training configuration (repeatable); default: the two of the docstring")
    p.add_argument("--out-md")
    args = p.parse_args()
    configs = dict(c.split("=", 1) for c in args.config) if args.config else DEFAULT_CONFIGS
    work = args.workdir
    src, ds = work / "src", work / "ds"
    if not (ds / "test").is_dir():
        ul14("synth", str(src), "--seed", str(args.seed), "--places", "6", "--queries", str(args.queries),
             "--world-px", "2400")
        ul14("build", "train", str(src), str(ds), "--seed", "0", "--places", TRAIN_PLACES,
             "--train-format", "jpg", "--workers", "2", "--no-progress")
        ul14("build", "test", str(src), str(ds), "--seed", "0", "--places", TEST_PLACE, "--workers", "2",
             "--no-progress")
    test = ds / "test"
    rows = []
    for method in ("center", "random"):
        pred = work / f"{method}.csv"
        ul14("predict", "--method", method, "--data", str(test), "--out", str(pred), "--no-progress")
        rows.append(row(method, score(test, pred), "no training"))
    for name, flags in configs.items():
        run = work / "runs" / name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "")
        seconds = ul14("train", *shlex.split(flags), "--data", str(ds / "train"), "--val", str(test),
                       "--out", str(run), "--epochs", str(args.epochs), "--milestones", args.milestones,
                       "--batch-size", "8", "--sat-size", "160", "--uav-size", "64", "--workers", "1",
                       "--no-progress")
        history = json.loads((run / "history.json").read_text())
        curve = " ".join(f"{100 * h['val_rds']:.1f}" for h in history)
        pred = run / "test.csv"
        ul14("predict", "--checkpoint", str(run / "last.pt"), "--data", str(test), "--out", str(pred),
             "--no-progress")
        rows.append(row(f"{name} (`{flags}`)", score(test, pred),
                        f"{seconds / 60:.1f} min; val RDS by epoch: {curve}"))
    m = machine_info()
    text = "\n".join([
        f"Short CPU training run, {m['date']}: {m['cpu_model'] or m['processor']}, {m['usable_cpus']} usable "
        f"CPUs, {m['memory']}, Python {m['python']}. Train: places {TRAIN_PLACES}; test: {TEST_PLACE} "
        f"(never trained on); {args.epochs} epochs, lr / 5 after epochs {args.milestones}, random initial "
        "weights, 160 px satellite / 64 px UAV, batch 8.", "",
        "| method | RDS | MA@20 | MA@50 | median error (m) | training |", "|---|---|---|---|---|---|",
        *rows, ""])
    print(text)
    write_markdown(args.out_md, text)


if __name__ == "__main__":
    main()
