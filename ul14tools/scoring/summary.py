"""Accumulate per-pair results into summaries: overall, per map size, per place, per height."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .evaluate import PairResults
from .pairs import PairTable, pair_table
from .protocol import Protocol, threshold_key  # noqa: F401  (threshold_key: re-exported)
from .truth import DEFAULT_TOLERANCE_PX


@dataclass(frozen=True)
class Summary:
    count: int
    covered: int
    rds: float  # mean over all pairs of the group, missing pairs count 0
    ma: dict[float, float]  # threshold K in metres -> fraction of pairs with error within K
    median_error_m: float
    side_m: float  # mean real side length of the group's views

    @property
    def coverage(self) -> float:
        return self.covered / self.count if self.count else 0.0

    def as_dict(self) -> dict:
        return {
            "count": self.count, "covered": self.covered, "coverage": self.coverage,
            "rds": self.rds, "ma": {threshold_key(k): v for k, v in self.ma.items()},
            "median_error_m": self.median_error_m if np.isfinite(self.median_error_m) else None,
            "side_m": self.side_m,
        }


@dataclass(frozen=True)
class Report:
    """Every summary of one scored submission. ``per_pair``: the per-pair table the summaries
    were computed from (None for a report read back from a result file)."""

    protocol: Protocol
    fingerprint: str
    pairs: int
    queries: int
    thresholds: tuple[float, ...]
    overall: Summary
    by_map_size: dict[str, Summary]
    by_place: dict[str, Summary]
    by_height: dict[str, Summary]
    inconsistent_views: list[tuple[str, str, float]] = field(default_factory=list)
    tolerance_px: float = DEFAULT_TOLERANCE_PX
    per_pair: PairTable | None = field(default=None, repr=False, compare=False)
    #: Set for a report read from a file, which stores only the number of inconsistent views.
    inconsistent_count: int | None = field(default=None, compare=False)

    @property
    def n_inconsistent(self) -> int:
        return len(self.inconsistent_views) if self.inconsistent_count is None else self.inconsistent_count

    @classmethod
    def from_json(cls, source) -> "Report":
        """A report from a result file (``ul14 score --json``) or its parsed dict."""
        from .report import read_result

        return read_result(source)


def _summary(results: PairResults, mask: np.ndarray, thresholds, side_m) -> Summary:
    err = results.error_m[mask]
    ma = {float(k): float(np.mean(results.protocol.hits(err, k))) for k in thresholds}
    return Summary(
        count=int(mask.sum()), covered=int(results.covered[mask].sum()),
        rds=float(results.rds[mask].mean()), ma=ma,
        median_error_m=float(np.median(err)), side_m=float(side_m[mask].mean()),
    )


def _grouped(results, values, thresholds, side_m, sort_key=None) -> dict[str, Summary]:
    groups = sorted(set(values.tolist()), key=sort_key)
    return {str(g): _summary(results, values == g, thresholds, side_m) for g in groups}


def summarize(results: PairResults, thresholds, tolerance_px: float = DEFAULT_TOLERANCE_PX) -> Report:
    """Group per-pair results and report RDS, MA@K, coverage and ground-truth consistency."""
    truth = results.truth
    thresholds = tuple(float(k) for k in thresholds)
    side_m = truth.side_m()
    everything = np.ones(len(truth), dtype=bool)
    map_size = np.array([threshold_key(m) for m in truth.map_size], dtype=object)
    residual = truth.label_residual_px()
    bad = np.flatnonzero(~(residual <= tolerance_px))
    return Report(
        protocol=results.protocol,
        fingerprint=truth.fingerprint,
        pairs=len(truth),
        queries=truth.n_queries,
        thresholds=thresholds,
        overall=_summary(results, everything, thresholds, side_m),
        by_map_size=_grouped(results, map_size, thresholds, side_m, sort_key=float),
        by_place=_grouped(results, truth.place, thresholds, side_m),
        by_height=_grouped(results, truth.uav_height, thresholds, side_m),
        inconsistent_views=[(*truth.keys[j], float(residual[j])) for j in bad],
        tolerance_px=tolerance_px,
        per_pair=pair_table(results),
    )
