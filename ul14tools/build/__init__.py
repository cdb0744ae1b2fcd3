"""Building UL14-style splits from orthophotos and UAV images.

``sources`` finds what a source tree holds, ``plan`` decides every crop of every query from a
per-query seed, ``sweep`` cuts the crops while streaming each orthophoto once, and ``runner``
ties them together with resume, shards, workers, progress and the error report.
"""
from .options import BuildOptions
from .runner import build_split

__all__ = ["BuildOptions", "build_split"]
