"""The end-to-end demo on the embedded synthetic world.

synth -> build test -> every training-free method (and, with the models extra, FPI and WAMF-FPI
trained briefly) -> score -> leaderboard -> MCAP replay. Everything is written into a staging
folder beside ``--out`` and swapped in when complete (:mod:`ul14tools.demofolder`).
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from . import atomic, demofolder
from .baselines.predict import METHODS, predict_split
from .builder import BuildOptions, build_split
from .errors import ProblemsError
from .export import export_mcap
from .layout import read_test_split
from .outputs import Output, check_outputs
from .leaderboard.board import add_entry
from .leaderboard.overlay import render_overlay
from .leaderboard.render import render
from .models import REFERENCE_MODELS
from .models.extra import install_hint, missing_module, require_models_extra
from .scoring import api
from .scoring.report import to_dict
from .scoring.summary import RDS, ma
from .synth.tree import REALISM, SynthSpec, write_synth_sources

DEMO_SYNTH = SynthSpec(places=3, queries=3, factors=REALISM["ul14"])
TEST_PLACES = ("Alder", "Birch")  # the third synthetic place, Cedar, is for training
MODEL_EPOCHS = 3
SUMMARY_THRESHOLDS = (3, 5, 10, 20, 50)  # the MA@K columns of summary.md
MARKER = demofolder.MARKER  # only a folder carrying this marker is ever replaced by the demo
DESCRIPTIONS = {"center": "image centre", "random": "uniform random position (seed 0)",
                "ncc": "multi-scale, multi-rotation normalised cross-correlation",
                "sift": "SIFT + ratio test + RANSAC homography, NCC fallback"}


def models_available() -> bool:
    return missing_module() is None


def _train_models(out: Path, data: Path, seed: int, workers: int, epochs: int) -> dict[str, Path]:
    """A short CPU run of each reference model on the training place; their predictions."""
    from dataclasses import replace

    from .models.infer import predict_with_model
    from .models.train import TrainConfig, load_model, train

    train_split = _built(build_split(out / "sources", out / "data",
                                     BuildOptions(kind="train", places=("Cedar",), seed=seed, train_format="jpg"),
                                     workers=workers, show_progress=False))
    preds = {}
    for name in REFERENCE_MODELS:
        run = out / "models" / name
        cfg = TrainConfig(model=name, data=str(train_split), out=str(run), epochs=epochs, batch_size=8,
                          sat_size=160, uav_size=64, seed=seed)
        # the checkpoint records its paths within the demo folder, not in the staging folder
        train(cfg, show_progress=True, recorded=replace(cfg, data=_within(out, train_split), out=_within(out, run)))
        model, _ = load_model(run / "last.pt")
        preds[name] = predict_with_model(model, data, out / "predictions" / f"{name}.csv",
                                         heatmaps=run / "heatmaps", show_progress=True)
    return preds


def _built(result) -> Path:
    """The folder of a split the demo built; a build that left any query out stops the demo,
    whose tables would otherwise rest on fewer queries than the world has."""
    if result.exit_code() == 0:
        return result.split_dir
    problems = result.problems + [f"{name}: {why}" for name, why in result.missing.items()]
    raise ProblemsError(problems, what=f"the demo's {result.split_dir.name} split was not built whole")


def _within(out: Path, path: Path) -> str:
    """``path`` relative to the demo folder ``out`` (POSIX): ``out`` is the staging folder, renamed
    onto --out at the end, so a path recorded in a file of the demo names its place within it."""
    return Path(path).relative_to(out).as_posix()


def _summary_table(reports: dict, model_epochs: int) -> str:
    """The demo's Markdown table: RDS and MA@K of every method, overall."""
    columns = [RDS, *(ma(k) for k in SUMMARY_THRESHOLDS)]
    table = ["| method | " + " | ".join(m.label for m in columns) + " | what |",
             "|---" * (len(columns) + 2) + "|"]
    for method, report in reports.items():
        cells = [m.text(m.shown(report.overall)) for m in columns]
        what = DESCRIPTIONS.get(method, f"pipeline check: trained {model_epochs} epochs on the CPU, not a result")
        table.append(f"| {method} | " + " | ".join(cells) + f" | {what} |")
    return "\n".join(table) + "\n"


def run_demo(out: Path, seed: int = 0, stream=None, synth: SynthSpec = DEMO_SYNTH,
             workers: int | None = None, models: bool | None = None, model_epochs: int = MODEL_EPOCHS) -> dict:
    out = Path(out)
    stream = stream if stream is not None else sys.stdout  # looked up now, not at import
    workers = workers or min(2, os.cpu_count() or 1)
    if models:  # asked for: refused before the synth and the build, not after them
        require_models_extra("--models")
    elif models is None:
        why = missing_module()
        models = why is None
        if not models:
            print(f"ul14 demo: FPI and WAMF-FPI skipped: {install_hint('training them')} ({why})",
                  file=sys.stderr, flush=True)
    check_outputs([Output(out, folder=True)])  # never inside a split or a source tree
    with demofolder.staged(out) as (work, notes):
        for note in notes:
            print(f"ul14 demo: {note}", file=sys.stderr, flush=True)
        results, shown = _run_in(work, seed, synth, workers, models, model_epochs)
    for line in shown:  # printed once the output is in place: the paths name where it is now
        print(line.replace(str(work), str(out)), file=stream)
    return results


def _run_in(out: Path, seed: int, synth: SynthSpec, workers: int, models: bool,
            model_epochs: int) -> tuple[dict, list[str]]:
    """Every stage of the demo, written into ``out`` (the staging folder); the summary and
    the lines to print."""
    methods = list(METHODS) + (list(REFERENCE_MODELS) if models else [])
    total = 3 + 2 * len(methods) + (1 if models else 0)
    done = [0]

    def stage(name):  # each stage shows its own progress bar; this numbers the stages
        done[0] += 1
        print(f"[{done[0]}/{total}] {name}", file=sys.stderr, flush=True)

    stage("synth")
    write_synth_sources(out / "sources", seed=seed, spec=synth,
                        progress=lambda place: print(f"  wrote {place}", file=sys.stderr))
    stage("build test")
    test_places = tuple(p for p in TEST_PLACES if (out / "sources" / "uav" / p).is_dir()) or ("*",)
    data = _built(build_split(out / "sources", out / "data", BuildOptions(kind="test", places=test_places, seed=seed),
                              workers=workers, show_progress=True))
    split = read_test_split(data)
    board = out / "leaderboard"
    reports = {}
    trained = {}
    if models:
        stage("train FPI and WAMF-FPI")
        trained = _train_models(out, data, seed, workers, model_epochs)
    for method in methods:
        stage(f"predict {method}")
        pred = out / "predictions" / f"{method}.csv"
        fallback = None if method in trained else \
            predict_split(split, method, pred, workers=workers, seed=seed, show_progress=True,
                          data_name=_within(out, data))
        stage(f"score {method}")
        result_json = out / "results" / f"{method}.json"
        pairs = out / "results" / f"{method}-pairs.csv"
        report = api.score_files(data, pred, json_path=result_json,
                                 csv_path=out / "results" / f"{method}.csv",
                                 plot_path=out / "results" / f"{method}-ma.png", out=None, pairs_path=pairs,
                                 submission_name=_within(out, pred))  # "predictions/<method>.csv"
        # a model's example shows its heatmaps (normalised per view) under the marks
        heatmaps = out / "models" / method / "heatmaps" if method in trained else None
        example = render_overlay(data, pred, out / "results" / f"{method}-overlay.png", heatmaps=heatmaps)
        notes = DESCRIPTIONS.get(method, "")
        if method in trained:
            notes = f"{method.upper()} trained {model_epochs} epochs on the CPU from random weights, 160 px input"
        if method == "sift":
            notes += f"; {100 * fallback.fallback_share:.1f} % of views fell back to NCC"
        # A few epochs only show that training works: the board lists such rows apart, unranked.
        add_entry(board, result_json, method, notes=notes, example=example, pairs=pairs,
                  pipeline_check=method in trained, new_dataset=f"synthetic demo world ({synth.realism} imagery)", new_board=True)
        reports[method] = report
    stage("leaderboard and MCAP")
    readme, index = render(board)
    best = max((m for m in reports if m not in trained), key=lambda m: reports[m].overall.rds)
    replay = export_mcap(data, out / "predictions" / f"{best}.csv", out / f"replay-{best}.mcap")
    summary = _summary_table(reports, model_epochs)
    results = {method: to_dict(report) for method, report in reports.items()}
    atomic.write_text(out / "summary.md", summary)
    atomic.write_text(out / "summary.json", json.dumps(results, indent=2) + "\n")
    return results, [
        f"data set: {data} ({len(split.queries)} queries, {split.n_views} views, {reports[best].fingerprint}; "
        f"imagery {synth.realism}{': ' + ','.join(synth.factors) if synth.factors else ''})",
        summary,
        f"tables:  {out / 'summary.md'}; per method {out / 'results'}/<method>.json and .csv",
        f"page:    {index} (and {readme})",
        f"replay:  {replay} (best method: {best}; open it in an MCAP viewer such as Foxglove)"]
