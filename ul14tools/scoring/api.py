"""Score files end to end: what ``ul14 score`` does, callable from Python."""
from __future__ import annotations

import sys
from pathlib import Path

from .. import atomic
from ..errors import ProblemsError
from ..layout import read_test_split
from . import report as reporting
from .evaluate import PairResults, evaluate
from .protocol import DEFAULT_THRESHOLDS_M, get_protocol
from .submission import align, read_predictions
from .summary import Report, summarize
from .truth import GroundTruth


def score(truth: GroundTruth, pred_path, protocol="ul14", thresholds=DEFAULT_THRESHOLDS_M,
          allow_missing=False) -> tuple[PairResults, Report]:
    """Validate a predictions file against ``truth`` and score it."""
    proto = get_protocol(protocol)
    aligned = align(read_predictions(pred_path), truth, proto, allow_missing=allow_missing)
    results = evaluate(truth, aligned, proto)
    return results, summarize(results, thresholds)


def _check_outputs(data: Path, pred_path: Path, outputs: list[Path | None]) -> None:
    """Outputs never overwrite the predictions and are never written into the data set."""
    chosen = [Path(p) for p in outputs if p is not None]
    problems = []
    resolved = [p.resolve() for p in chosen]
    if Path(pred_path).resolve() in resolved:
        problems.append(f"{pred_path}: an output path names the predictions file; "
                        "refusing to overwrite it")
    data = Path(data).resolve()
    for given, path in zip(chosen, resolved):
        if path.is_relative_to(data):
            problems.append(f"{given}: lies inside the data set {data}; refusing to write there")
    for given, path in zip(chosen, resolved):
        if path.is_dir():
            problems.append(f"{given}: is a folder; name a file")
    if len(set(resolved)) != len(resolved):
        problems.append("two outputs name the same file: " + ", ".join(map(str, chosen)))
    if problems:
        raise ProblemsError(problems, what="invalid output paths")


def score_files(data, pred, protocol="ul14", thresholds=DEFAULT_THRESHOLDS_M,
                allow_missing=False, json_path=None, csv_path=None, plot_path=None,
                out="stdout") -> Report:
    """Read a split and a predictions file, print Markdown (to ``out``: standard output by
    default, None for silence), write the requested outputs.

    Every output is rendered before any is written, and each is written atomically, so a
    failure leaves no output file behind.
    """
    _check_outputs(data, pred, [json_path, csv_path, plot_path])
    truth = GroundTruth.from_split(read_test_split(data))
    results, report = score(truth, pred, protocol, thresholds, allow_missing)
    markdown = reporting.to_markdown(report)
    rendered = {}
    if json_path is not None:
        rendered[json_path] = reporting.to_json(report, submission=str(pred)).encode("utf-8")
    if csv_path is not None:
        rendered[csv_path] = reporting.to_csv(report).encode("utf-8")
    if plot_path is not None:
        rendered[plot_path] = reporting.plot_png(results, report)
    for path, data in rendered.items():  # everything rendered: now write, each atomically
        atomic.write_bytes(path, data)
    if out == "stdout":  # looked up at call time: sys.stdout may have been replaced since import
        out = sys.stdout
    if out is not None:
        out.write(markdown + "\n")
    return report
