"""The end-to-end demo: a generated test split, the trivial predictors, scores and tables.

Until the synthetic world of the builder lands, the data are a fixture split (noise images with
exact ground truth), and the methods are those that need no pixels.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from . import baselines
from .fixtures import FixtureSpec, make_test_split, write_predictions_csv
from .scoring import api
from .scoring.report import to_dict
from .scoring.truth import GroundTruth

DEMO_SPEC = FixtureSpec(queries_per_group=5, places=FixtureSpec().places, image_size=400)
MARKER = ".ul14-demo"  # only a folder carrying this marker is ever replaced by the demo


def _prepare(out: Path) -> None:
    if out.exists():
        if not (out / MARKER).exists():
            raise FileExistsError(f"{out}: exists and was not written by 'ul14 demo'; "
                                  "choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("written by ul14 demo; deleted and rewritten on the next run\n")


def run_demo(out: Path, seed: int = 0, stream=sys.stdout) -> dict:
    out = Path(out)
    _prepare(out)
    data = out / "data" / "test"
    split = make_test_split(data, seed=seed, spec=DEMO_SPEC)
    truth = GroundTruth.from_split(split)
    rows = []
    for name, predict in tqdm(baselines.PREDICTORS.items(), desc="predict and score",
                              unit="method", file=sys.stderr):
        pred = out / "predictions" / f"{name}.csv"
        pred.parent.mkdir(parents=True, exist_ok=True)
        write_predictions_csv(pred, split, *predict(truth))
        report = api.score_files(data, pred, json_path=out / "results" / f"{name}.json",
                                 csv_path=out / "results" / f"{name}.csv",
                                 plot_path=out / "results" / f"{name}-ma.png", out=None)
        rows.append((name, to_dict(report)))
    table = ["| method | RDS | MA@3 | MA@5 | MA@10 | MA@20 | MA@50 |", "|---|---|---|---|---|---|---|"]
    for name, result in rows:
        o = result["overall"]
        ma = [f"{100 * o['ma'][k]:.2f}" for k in ("3", "5", "10", "20", "50")]
        table.append(f"| {name} | {100 * o['rds']:.2f} | " + " | ".join(ma) + " |")
    summary = "\n".join(table) + "\n"
    (out / "summary.md").write_text(summary, encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(dict(rows), indent=2) + "\n", encoding="utf-8")
    print(f"data set: {data} ({len(split.queries)} queries, {split.n_views} views, "
          f"{truth.fingerprint})", file=stream)
    print(summary, file=stream)
    print(f"tables: {out / 'summary.md'}, per method {out / 'results'}/<method>.json|csv", file=stream)
    print(f"plots:  {out / 'results'}/<method>-ma.png", file=stream)
    return dict(rows)
