"""The end-to-end demo on the embedded synthetic world.

synth -> build test -> trivial predictors -> score -> tables and plots. The learned models and the
classical baselines join when their issues land.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from . import baselines
from .build import BuildOptions, build_split
from .fixtures import write_predictions_csv
from .layout import read_test_split
from .scoring import api
from .scoring.report import to_dict
from .scoring.truth import GroundTruth
from .synth.tree import SynthSpec, write_synth_sources

DEMO_SYNTH = SynthSpec(places=2, queries=3)
MARKER = ".ul14-demo"  # only a folder carrying this marker is ever replaced by the demo
METHODS = {"center": "image centre", "random": "uniform random pixel (seed 0)",
           "oracle": "the labels themselves: a check of the harness, not a method"}


def _prepare(out: Path) -> None:
    if out.exists():
        if not (out / MARKER).exists():
            raise FileExistsError(f"{out}: exists and was not written by 'ul14 demo'; "
                                  "choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("written by ul14 demo; deleted and rewritten on the next run\n")


def run_demo(out: Path, seed: int = 0, stream=sys.stdout, synth: SynthSpec = DEMO_SYNTH) -> dict:
    out = Path(out)
    _prepare(out)
    stages = tqdm(total=3 + len(METHODS), desc="demo", unit="stage", file=sys.stderr)
    stages.set_postfix_str("synth")
    write_synth_sources(out / "sources", seed=seed, spec=synth)
    stages.update()
    stages.set_postfix_str("build test")
    result = build_split(out / "sources", out / "data",
                         BuildOptions(kind="test", places=("*",), seed=seed), show_progress=False)
    stages.update()
    data = result.split_dir
    split = read_test_split(data)
    truth = GroundTruth.from_split(split)
    stages.update()
    rows = []
    for name, predict in baselines.PREDICTORS.items():
        stages.set_postfix_str(f"score {name}")
        pred = out / "predictions" / f"{name}.csv"
        pred.parent.mkdir(parents=True, exist_ok=True)
        write_predictions_csv(pred, split, *predict(truth))
        report = api.score_files(data, pred, json_path=out / "results" / f"{name}.json",
                                 csv_path=out / "results" / f"{name}.csv",
                                 plot_path=out / "results" / f"{name}-ma.png", out=None)
        rows.append((name, to_dict(report)))
        stages.update()
    stages.close()
    table = ["| method | what | RDS | MA@3 | MA@5 | MA@10 | MA@20 | MA@50 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, res in rows:
        o = res["overall"]
        ma = [f"{100 * o['ma'][k]:.2f}" for k in ("3", "5", "10", "20", "50")]
        table.append(f"| {name} | {METHODS[name]} | {100 * o['rds']:.2f} | " + " | ".join(ma) + " |")
    summary = "\n".join(table) + "\n"
    (out / "summary.md").write_text(summary, encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(dict(rows), indent=2) + "\n", encoding="utf-8")
    print(f"data set: {data} ({len(split.queries)} queries, {split.n_views} views, "
          f"{truth.fingerprint})", file=stream)
    print(summary, file=stream)
    print(f"tables: {out / 'summary.md'}; per method {out / 'results'}/<method>.json and .csv",
          file=stream)
    print(f"plots:  {out / 'results'}/<method>-ma.png", file=stream)
    return dict(rows)
