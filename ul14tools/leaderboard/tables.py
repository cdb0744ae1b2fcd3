"""What the board's tables hold: sections per data set and protocol, ranks, columns (metrics of
the metric table in ``scoring.summary``), the best value of each column and which links are
safe. The Markdown (render.py) and the HTML pages (pages.py) both read this module, so that the
two always show the same thing."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from urllib.parse import quote, urlsplit

from .board import Entry, LeaderboardError, load_board, load_entries, readable_slug
from ..constants import SYNTH_PLACES
from ..scoring.compare import DEFAULT_RESAMPLES, mean_ci95
from ..scoring.pairs import PairTable
from ..scoring.protocol import DEFAULT_THRESHOLDS_M, PROTOCOLS, threshold_key
from ..scoring.summary import COVERAGE, MEDIAN_ERROR, RDS, Metric, Report, Summary, ma, scale_text
from ..scoring.summary import MISSING  # noqa: F401  (re-exported: how a cell without a value reads)

#: The MA thresholds the board's tables show (the defaults of ``ul14 score``).
MA_THRESHOLDS = DEFAULT_THRESHOLDS_M
MA_KEYS = tuple(threshold_key(k) for k in MA_THRESHOLDS)  # "3", "5", ...: keys of reported figures


def percent(x) -> float | None:
    """A reported fraction as the board prints it (the reported figures are not summaries)."""
    return None if x is None else RDS.scale * x


@dataclass(frozen=True)
class Column:
    """A numeric column of the board: one metric of the metric table, printed to ``digits``."""

    metric: Metric
    digits: int

    @property
    def heading(self) -> str:
        return self.metric.short

    @property
    def better(self) -> str:
        return self.metric.better

    @property
    def hint(self) -> str:
        return self.metric.hint

    def value(self, summary: Summary) -> float | None:
        """The value shown (x 100, %, metres); None where the summary has none."""
        return self.metric.shown(summary)

    def text(self, value: float | None) -> str:
        return self.metric.text(value, self.digits)


def metric_columns(thresholds=MA_THRESHOLDS) -> list[Column]:
    """RDS, MA@K at each threshold, median error and coverage, as the board prints them."""
    return [Column(RDS, 2), *(Column(ma(k), 2) for k in thresholds), Column(MEDIAN_ERROR, 1),
            Column(COVERAGE, 1)]


METRICS = metric_columns()


def best_rows(column: Column, values: list[float | None]) -> set[int]:
    """Indices of the rows holding the column's best value as shown (rounded as printed);
    none where fewer than two rows have a value or every row shows the same."""
    shown = [None if v is None else round(v, column.digits) for v in values]
    present = [v for v in shown if v is not None]
    if len(present) < 2 or len(set(present)) == 1:
        return set()
    best = max(present) if column.better == "high" else min(present)
    return {i for i, v in enumerate(shown) if v == best}


def ranks(entries: list[Entry]) -> list[int]:
    """Competition ranks by overall RDS (1, 2, 2, 4) of entries sorted best first."""
    out = []
    for i, e in enumerate(entries):
        tied = i and e.report.overall.rds == entries[i - 1].report.overall.rds
        out.append(out[-1] if tied else i + 1)
    return out


# --- links -------------------------------------------------------------------------------

_CONTROL = re.compile(r"[\x00-\x20\x7f]")


def safe_url(text) -> str | None:
    """``text`` as a link target when it is a plain http(s) URL with a host, else None (the
    page shows it as text): no javascript:, data:, file: or relative targets."""
    if not isinstance(text, str) or _CONTROL.search(text):
        return None
    try:
        parts = urlsplit(text)
    except ValueError:
        return None
    if parts.scheme.lower() not in ("http", "https") or not parts.hostname:
        return None
    # Percent-encode what could end a Markdown link or an HTML attribute; keep URL syntax.
    return quote(text, safe=":/?#@!$&*+,;=%~")


# --- sections ----------------------------------------------------------------------------

@dataclass(frozen=True)
class ProtocolTable:
    """The entries of one data set scored under one protocol: results, ranked best first,
    and pipeline checks (runs that only show the pipeline works), never ranked."""

    protocol: str
    results: list[Entry]
    checks: list[Entry]

    @property
    def ranks(self) -> list[int]:
        return ranks(self.results)


@dataclass(frozen=True)
class Section:
    number: int  # position on the board: names its assets
    fingerprint: str
    name: str
    tables: list[ProtocolTable]

    @property
    def entries(self) -> list[Entry]:
        return [e for t in self.tables for e in t.results + t.checks]


def _best_first(entries) -> list[Entry]:
    return sorted(entries, key=lambda e: (-e.report.overall.rds, e.method, e.id))


def mixed_units(entries) -> str | None:
    """Why ``entries`` (of one data set) cannot share a section: map sizes in pixels in one and
    in metres in another, so their per-scale columns would not line up; one line naming both."""
    first = next(iter(entries), None)
    other = next((e for e in entries if e.report.map_size_unit != first.report.map_size_unit), None)
    if other is None:
        return None
    return (f"{other.path}: map sizes in {other.report.map_size_unit}, but {first.path} of the same data set "
            f"has them in {first.report.map_size_unit}; one data set section holds results of one unit "
            "(rescore both with this version of ul14tools)")


def sections(board) -> list[Section]:
    """Every data set of the board with its tables, one per protocol; every file validated."""
    meta = load_board(board)
    entries = load_entries(board)
    out = []
    for n, (fingerprint, info) in enumerate(meta["datasets"].items()):
        mine = [e for e in entries if e.fingerprint == fingerprint]
        mixed = mixed_units(mine)
        if mixed:
            raise LeaderboardError([mixed])
        tables = [ProtocolTable(p, _best_first(e for e in mine if e.protocol == p and not e.pipeline_check),
                                _best_first(e for e in mine if e.protocol == p and e.pipeline_check))
                  for p in PROTOCOLS if any(e.protocol == p for e in mine)]
        out.append(Section(n, fingerprint, info["name"], tables))
    return out


def protocol_note(protocol: str) -> str:
    return PROTOCOLS[protocol].description


def page_id(e: Entry) -> str:
    """The entry's id where it is a plain file name, else a readable part and its hash:
    names its page and assets."""
    import hashlib

    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", e.id):
        return e.id
    digest = hashlib.sha256(e.id.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"{readable_slug(e.id) or 'entry'}-{digest}"


def group_keys(report: Report, group: str) -> list:
    """A report's group keys in reading order: map sizes and heights (numbers) numerically,
    places by name."""
    keys = list(getattr(report, group))
    if group in ("by_map_size", "by_height"):
        return sorted(keys, key=lambda k: float(k) if _is_number(k) else math.inf)
    return sorted(keys)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def thresholds_of(report: Report) -> list[float]:
    """Every threshold of a report's overall MA, numerically."""
    return sorted(report.overall.ma)


# --- how sure a row is -------------------------------------------------------------------

#: The board's intervals: ``ul14 compare``'s bootstrap over queries, at its default resamples,
#: with a fixed seed so that a re-render shows the same interval.
BOOTSTRAP_SEED = 0
#: The heading of the column of RDS's 95 % interval, beside RDS.
CI_HEADING = "RDS 95 % CI"
INTERVAL_NOTE = (f"95 % CI: percentile bootstrap over the queries ({DEFAULT_RESAMPLES} resamples, "
                 "the views of a query drawn together), from the per-pair table added with the entry")


def rds_interval(pairs: PairTable) -> tuple[float, float]:
    """The 95 % interval of a run's RDS, as fractions: its queries resampled (never its pairs),
    as ``ul14 compare`` does."""
    return mean_ci95(pairs.rds_fraction, pairs.query, DEFAULT_RESAMPLES, BOOTSTRAP_SEED)


def interval_text(interval: tuple[float, float] | None) -> str:
    """``[12.34, 15.67]`` on the printed scale of RDS (x 100); ``-`` without one."""
    if interval is None:
        return MISSING
    return "[" + ", ".join(RDS.text(RDS.scale * v, 2) for v in interval) + "]"


# --- what the data set is ----------------------------------------------------------------

_SYNTH_NAMES = frozenset(name for name, _, _ in SYNTH_PLACES)
SYNTHETIC_NOTE = ("These results are on the synthetic world of 'ul14 synth', not on UL14. Its imagery "
                  "is rendered: the UAV photos and the satellite views come from one renderer with "
                  "the same textures (with 'ul14 synth --realism ul14' also relief, off-nadir "
                  "satellites, facades and a lens), which flatters keypoint matching (SIFT) far above "
                  "what it reaches on real imagery. Compare the rows with each other, not with figures "
                  "measured on UL14.")


def synthetic_world(s: Section) -> bool:
    """Whether the section's split was built from 'ul14 synth' sources: every place its
    results name is a place of the synthetic world (constants.SYNTH_PLACES)."""
    places = {str(p) for e in s.entries for p in e.report.by_place}
    return bool(places) and places <= _SYNTH_NAMES


def map_side(report: Report, key) -> str:
    """The mean real side of a map size's views, as ``ul14 score`` prints it (``181 m``); ``-``
    where the report lacks the map size."""
    summary = report.by_map_size.get(key)
    return f"{summary.side_m:.0f} m" if summary is not None else MISSING


#: Said under the per-scale table of a data set whose map sizes are metres.
METRE_SIZES_NOTE = ("Map sizes in metres: the side each view was cut to on the ground ('ul14 build "
                    "--map-sizes-m'); its pixels depend on the resolution of its orthophoto.")


def metre_sizes(t: ProtocolTable) -> bool:
    """Whether a table's map sizes are metres (a section holds one unit: :func:`mixed_units`)."""
    return any(e.report.map_size_unit == "m" for e in t.results + t.checks)


def scale_name(report: Report, key) -> str:
    """A map size in its unit: ``700`` (pixels, as UL14 has them) or ``180 m``."""
    return scale_text(key, report.map_size_unit)


def map_size_label(report: Report, key) -> str:
    """A map size with the real side of its views in metres: ``700 (181 m)``; a size given in
    metres, ``180 m (181 m)``."""
    return f"{scale_name(report, key)} ({map_side(report, key)})"
