"""The scoring harness: protocol -> per-pair errors -> tables per group.

Typical use::

    split = layout.read_test_split("UL14/test")
    truth = GroundTruth.from_split(split)
    preds = read_predictions("preds.csv")
    results = evaluate(truth, align(preds, truth, PROTOCOLS["ul14"]), PROTOCOLS["ul14"])
    report = summarize(results, thresholds=(3, 5, 10, 20, 30, 40, 50))
"""
from .evaluate import PairResults, evaluate
from .protocol import PROTOCOLS, Protocol, get_protocol
from .submission import Aligned, RawPredictions, align, read_predictions
from .summary import Report, Summary, summarize
from .truth import GroundTruth

__all__ = [
    "PROTOCOLS", "Protocol", "get_protocol", "GroundTruth", "RawPredictions", "Aligned",
    "read_predictions", "align", "PairResults", "evaluate", "Report", "Summary", "summarize",
]
