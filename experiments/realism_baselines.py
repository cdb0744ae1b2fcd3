#!/usr/bin/env python3
"""The training-free methods on the flat synthetic world, the ``ul14`` world and each realism
factor alone: how much of SIFT's lead the flat world's homography gave it.

Per world (one seed and layout, so the queries and their labels are the same in every world):
``ul14 synth`` with the world's switches, ``ul14 build test`` over every place, ``ul14 predict``
with centre, random, NCC and SIFT; each file scored with ``ul14 score``'s code. Printed and
written (``--out``): RDS and MA@5/20/50 with the 95 % query-bootstrap interval of
:func:`ul14tools.scoring.compare.mean_ci95`, and per method the paired difference of each world
against the flat one (``ul14 compare``'s bootstrap over queries: the worlds share their pairs).

Resumable: a world whose predictions exist is not made again (delete its folder to redo it).

Run:  .venv/bin/python experiments/realism_baselines.py --work /tmp/realism \\
          --out experiments/results/realism --figure docs/img/synth-realism.jpg
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from kept import report  # experiments/kept.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("center", "random", "ncc", "sift")
SHOWN_MA = (5, 20, 50)
#: ``ul14 synth`` switches of each world; "flat" first: every other world is compared with it.
WORLDS = {
    "flat": ["--realism", "flat"],
    "ul14": ["--realism", "ul14"],
    "offnadir": ["--factors", "offnadir"],
    "relief": ["--factors", "relief"],
    "facades": ["--factors", "relief,facades"],
    "distortion": ["--factors", "distortion"],
}


def ul14(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "ul14tools.cli", *args], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"FAILED: ul14 {' '.join(args)} exited {done.returncode}:\n{done.stderr[-2000:]}")


def make_world(work: Path, name: str, switches: list[str], args) -> dict:
    """Synth, build and predict one world; the seconds of each stage."""
    world = work / name
    preds = world / "predictions"
    if all((preds / f"{m}.csv").exists() for m in METHODS):
        return json.loads((world / "seconds.json").read_text())
    seconds = {}
    for stage, command in (
            ("synth", ["synth", str(world / "sources"), "--seed", str(args.seed), "--places", str(args.places),
                       "--queries", str(args.queries), "--world-px", str(args.world_px), *switches]),
            ("build", ["build", "test", str(world / "sources"), str(world / "data"), "--seed", str(args.seed),
                       "--all-places", "--no-progress"])):
        if stage == "synth" and (world / "sources").exists():
            continue
        if stage == "build" and (world / "data" / "test").exists():
            continue
        start = time.perf_counter()
        ul14(*command)
        seconds[stage] = time.perf_counter() - start
    preds.mkdir(parents=True, exist_ok=True)
    for method in METHODS:
        start = time.perf_counter()
        ul14("predict", "--method", method, "--data", str(world / "data" / "test"), "--out", str(preds / f"{method}.csv"),
             "--workers", str(args.workers), "--seed", str(args.seed), "--no-progress", "--overwrite")
        seconds[method] = time.perf_counter() - start
    (world / "seconds.json").write_text(json.dumps(seconds))
    return seconds


def measure(work: Path, names: list[str], resamples: int) -> dict:
    import numpy as np

    from ul14tools.layout import read_finished_split
    from ul14tools.scoring import api
    from ul14tools.scoring.compare import compare_pair, mean_ci95
    from ul14tools.scoring.truth import GroundTruth

    truths = {n: GroundTruth.from_split(read_finished_split(work / n / "data" / "test")) for n in names}
    if len({t.fingerprint for t in truths.values()}) != 1:  # pairs, labels, corners and sizes
        raise SystemExit("FAILED: the worlds' test splits differ in their pairs or labels: they are not paired")
    out = {"pairs": len(truths[names[0]]), "queries": truths[names[0]].n_queries, "worlds": {}}
    for name in names:
        rows = {}
        for method in METHODS:
            results, report = api.score(truths[name], work / name / "predictions" / f"{method}.csv")
            query = [q for q, _ in results.truth.keys]
            entry = {"rds": 100 * report.overall.rds_fraction,
                     "rds_ci95": [100 * v for v in mean_ci95(results.rds, query, resamples)]}
            for k in SHOWN_MA:
                hits = results.protocol.hits(results.error_m, k).astype(np.float64)
                entry[f"ma{k}"] = 100 * float(hits.mean())
                entry[f"ma{k}_ci95"] = [100 * v for v in mean_ci95(hits, query, resamples)]
            entry["median_error_m"] = float(np.median(results.error_m))
            if name != names[0]:
                flat, _ = api.score(truths[names[0]], work / names[0] / "predictions" / f"{method}.csv")
                diff = compare_pair(results, flat, SHOWN_MA, resamples=resamples)[0][("overall", "all")]
                entry["delta_rds_vs_flat"] = diff.delta_rds
                entry["delta_rds_vs_flat_ci95"] = list(diff.ci95_rds)
            rows[method] = entry
        out["worlds"][name] = rows
    return out


def markdown(table: dict, args) -> str:
    lines = [f"Seed {args.seed}: {args.places} places x 3 heights x {args.queries} UAV photos, world {args.world_px} px; "
             f"test split of every place: {table['queries']} queries, {table['pairs']} pairs. 95 % intervals: "
             f"bootstrap over queries ({args.resamples} resamples).", "",
             "| world | method | RDS [95 % CI] | MA@5 | MA@20 | MA@50 | median error (m) | RDS vs flat [95 % CI] |",
             "|---|---|---|---|---|---|---:|---|"]
    for world, rows in table["worlds"].items():
        for method, e in rows.items():
            vs = (f"{e['delta_rds_vs_flat']:+.2f} [{e['delta_rds_vs_flat_ci95'][0]:+.2f}, "
                  f"{e['delta_rds_vs_flat_ci95'][1]:+.2f}]" if "delta_rds_vs_flat" in e else "-")
            ma = " | ".join(f"{e[f'ma{k}']:.1f}" for k in SHOWN_MA)
            lines.append(f"| {world} | {method} | {e['rds']:.2f} [{e['rds_ci95'][0]:.2f}, {e['rds_ci95'][1]:.2f}] | "
                         f"{ma} | {e['median_error_m']:.1f} | {vs} |")
    return "\n".join(lines) + "\n"


def figure(work: Path, names: list[str], query: str, view: str, path: Path) -> None:
    """One UAV photo and one of its satellite views (the label marked) per world, a row each."""
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(names), 2, figsize=(9, 4.7 * len(names)), squeeze=False)
    for r, world in enumerate(names):
        folder = work / world / "data" / "test" / query
        row, col = json.loads((folder / "labels.json").read_text())[f"{view}.jpg"]
        axes[r, 0].imshow(cv2.imread(str(folder / "UAV" / "0.JPG"))[:, :, ::-1])
        axes[r, 0].set_title(f"{world}: UAV photo ({query})", fontsize=10)
        axes[r, 1].imshow(cv2.imread(str(folder / "Satellite" / f"{view}.jpg"))[:, :, ::-1])
        axes[r, 1].plot([col], [row], "+", color="red", markersize=16, mew=2)
        axes[r, 1].set_title(f"{world}: satellite view {view} (+: the label)", fontsize=10)
        for a in axes[r]:
            a.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80, pil_kwargs={"quality": 88})
    plt.close(fig)
    print(f"wrote {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True, help="where the worlds are made (kept: resumable)")
    parser.add_argument("--out", type=Path, help="folder for results.json and summary.md")
    parser.add_argument("--worlds", default=",".join(WORLDS), help="comma-separated, from: " + ", ".join(WORLDS))
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--places", type=int, default=2)
    parser.add_argument("--queries", type=int, default=10)
    parser.add_argument("--world-px", type=int, default=2400)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--resamples", type=int, default=10000)
    parser.add_argument("--figure", type=Path, help="also draw one photo and view of the first two worlds here "
                        "(docs/img/synth-realism.jpg)")
    parser.add_argument("--figure-view", default="Alder_100_3/0", help="QUERY/VIEW of the figure")
    args = parser.parse_args()
    names = args.worlds.split(",")
    unknown = [n for n in names if n not in WORLDS]
    if unknown or names[0] != "flat":
        raise SystemExit(f"--worlds: the first must be flat, and each one of {', '.join(WORLDS)} (got {args.worlds})")
    seconds = {}
    for name in names:
        print(f"{name}: synth, build, predict ...", flush=True)
        seconds[name] = make_world(args.work, name, WORLDS[name], args)
    if args.figure:
        query, view = args.figure_view.split("/")
        figure(args.work, names[:2], query, view, args.figure)
    table = measure(args.work, names, args.resamples)
    table["seconds"] = seconds
    table["switches"] = {n: WORLDS[n] for n in names}
    report(table, markdown(table, args), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
