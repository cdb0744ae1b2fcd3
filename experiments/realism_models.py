#!/usr/bin/env python3
"""FPI and WAMF-FPI beside the training-free methods, on the flat world and on the ``ul14`` world.

The inputs are two finished runs of one plan, one per world (``table2-cpu-long`` on the flat
world, ``table2-cpu-long-ul14`` on the ``ul14`` one), as kept in ``experiments/results/``: each
with ``cells/<variant>-seed<k>/predictions.csv`` and ``baselines/<method>.csv`` (``ul14 predict
--method`` on that run's test split). The two worlds share their layout and labels, so their
test splits have one fingerprint and every file is scored on the one split given by ``--data``;
a file of another split is refused by the scorer.

Per world and method: RDS and MA@5/20/50 with the 95 % query-bootstrap interval of
:func:`ul14tools.scoring.compare.mean_ci95` (a model's seeds pooled: each pair's metric is
averaged over the seeds first, as ``ul14 compare`` pools runs), its mean ± sd over seeds, and
the median error. Then each method on the ``ul14`` world against the flat world and every method
against SIFT on the ``ul14`` world, paired by query (``ul14 compare``'s bootstrap and sign flip).

Run:  .venv/bin/python experiments/realism_models.py --data SPLIT \\
          --flat experiments/results/table2-cpu-long --ul14 experiments/results/table2-cpu-long-ul14 \\
          --out experiments/results/realism-models
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from kept import report  # experiments/kept.py, beside this script

BASELINES = ("center", "random", "ncc", "sift")
MODELS = ("fpi", "wamf-fpi")
SHOWN_MA = (5, 20, 50)
AGAINST = "sift"


def runs_of(folder: Path, method: str) -> list[Path]:
    """The predictions files of a method in a kept run: one for a training-free method, one per
    seed (in seed order) for a model."""
    if method in BASELINES:
        found = [folder / "baselines" / f"{method}.csv"]
    else:
        found = sorted((folder / "cells").glob(f"{method}-seed*/predictions.csv"),
                       key=lambda p: int(p.parent.name.rsplit("seed", 1)[1]))
    missing = [p for p in found if not p.is_file()] or ([] if found else [folder / "cells" / f"{method}-seed*"])
    if missing:
        raise SystemExit(f"FAILED: {missing[0]}: no predictions of {method}")
    return found


def describe(runs, resamples: int) -> dict:
    """RDS and MA@K in points, intervals over queries with the runs pooled, and per run."""
    import numpy as np

    from ul14tools.scoring.compare import mean_ci95

    query = [q for q, _ in runs[0].truth.keys]
    rds = np.mean([r.rds for r in runs], axis=0)
    entry = {"runs": len(runs), "rds": 100 * float(rds.mean()),
             "rds_ci95": [100 * v for v in mean_ci95(rds, query, resamples)],
             "rds_per_run": [100 * float(r.rds.mean()) for r in runs],
             "median_error_m": statistics.fmean(float(np.median(r.error_m)) for r in runs)}
    if len(runs) > 1:
        entry["rds_sd"] = statistics.stdev(entry["rds_per_run"])
    for k in SHOWN_MA:
        hits = np.mean([r.protocol.hits(r.error_m, k).astype(np.float64) for r in runs], axis=0)
        entry[f"ma{k}"] = 100 * float(hits.mean())
        entry[f"ma{k}_ci95"] = [100 * v for v in mean_ci95(hits, query, resamples)]
    return entry


def paired(method, baseline, resamples: int) -> dict:
    from ul14tools.scoring.compare import compare_runs

    found, _ = compare_runs(method, baseline, SHOWN_MA, resamples=resamples, seed=0)
    c = found[("overall", "all")]
    return {"delta_rds": c.delta_rds, "ci95": list(c.ci95_rds), "p": c.p_rds, "better_share": c.better_share}


def measure(args) -> dict:
    from ul14tools.layout import read_finished_split
    from ul14tools.scoring import api
    from ul14tools.scoring.truth import GroundTruth

    truth = GroundTruth.from_split(read_finished_split(args.data))
    worlds = {"flat": args.flat, "ul14": args.ul14}
    scored = {w: {m: [api.score(truth, p)[0] for p in runs_of(folder, m)] for m in (*BASELINES, *MODELS)}
              for w, folder in worlds.items()}
    table = {"fingerprint": truth.fingerprint, "queries": truth.n_queries, "pairs": len(truth),
             "resamples": args.resamples, "runs": {w: str(f) for w, f in worlds.items()}, "worlds": {}}
    for w in worlds:
        table["worlds"][w] = {m: describe(runs, args.resamples) for m, runs in scored[w].items()}
    for m, runs in scored["ul14"].items():
        flat = scored["flat"][m]
        if len(flat) != len(runs):
            raise SystemExit(f"FAILED: {m}: {len(flat)} flat runs against {len(runs)} ul14 runs: not matched")
        table["worlds"]["ul14"][m]["vs_flat"] = paired(runs, flat, args.resamples)
        if m != AGAINST:
            table["worlds"]["ul14"][m]["vs_sift"] = paired(runs, scored["ul14"][AGAINST] * len(runs), args.resamples)
    return table


def _ci(pair) -> str:
    return f"[{pair[0]:+.2f}, {pair[1]:+.2f}]"


def markdown(table: dict) -> str:
    lines = [f"Test split {table['fingerprint'][:19]}...: {table['queries']} queries, {table['pairs']} pairs, "
             f"the same in both worlds. 95 % intervals: bootstrap over queries ({table['resamples']} resamples); "
             "a model's seeds pooled.", "",
             "| world | method | RDS [95 % CI] | RDS per seed (mean ± sd) | MA@5 | MA@20 | MA@50 | median error (m) |"
             " ul14 - flat [95 % CI] |",
             "|---|---|---|---|---:|---:|---:|---:|---|"]
    for world, rows in table["worlds"].items():
        for method, e in rows.items():
            seeds = (", ".join(f"{v:.2f}" for v in e["rds_per_run"]) + f" ({e['rds']:.2f} ± {e['rds_sd']:.2f})"
                     if "rds_sd" in e else "-")
            vs = f"{e['vs_flat']['delta_rds']:+.2f} {_ci(e['vs_flat']['ci95'])}" if "vs_flat" in e else "-"
            ma = " | ".join(f"{e[f'ma{k}']:.1f}" for k in SHOWN_MA)
            lines.append(f"| {world} | {method} | {e['rds']:.2f} [{e['rds_ci95'][0]:.2f}, {e['rds_ci95'][1]:.2f}] | "
                         f"{seeds} | {ma} | {e['median_error_m']:.1f} | {vs} |")
    lines += ["", f"On the `ul14` world, against {AGAINST} (paired over queries):", "",
              "| method | delta RDS [95 % CI] | p (sign flip) | queries better |", "|---|---|---|---:|"]
    for method, e in table["worlds"]["ul14"].items():
        if "vs_sift" in e:
            s = e["vs_sift"]
            lines.append(f"| {method} | {s['delta_rds']:+.2f} {_ci(s['ci95'])} | {s['p']:.4f} | "
                         f"{100 * s['better_share']:.1f} % |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="the test split both runs were scored on")
    parser.add_argument("--flat", type=Path, required=True, help="the kept run on the flat world")
    parser.add_argument("--ul14", type=Path, required=True, help="the kept run on the ul14 world")
    parser.add_argument("--out", type=Path, help="folder for results.json and summary.md")
    parser.add_argument("--resamples", type=int, default=10000)
    args = parser.parse_args()
    from ul14tools.errors import ProblemsError

    try:
        table = measure(args)
    except (ProblemsError, OSError) as e:  # a split or a predictions file that does not fit: no traceback
        raise SystemExit(f"FAILED: {e}") from None
    report(table, markdown(table), args.out, inputs=[args.data, args.flat, args.ul14])
    return 0


if __name__ == "__main__":
    sys.exit(main())
