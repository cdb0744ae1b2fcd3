"""Reading and validating prediction files, then aligning them with the ground truth.

Accepted files (see ``docs/formats.md``):

- CSV with a header, or JSON Lines, with ``query,satellite,row,col`` (pixels of the stored
  satellite image, floats allowed) or ``query,satellite,lat,lon`` (degrees);
- the UL14 authors' ``GPS_pred_gt*.json`` (a JSON list with ``UAV_filename``,
  ``Satellite_filename`` and ``Pred_GPS`` = [lon, lat]).

Every problem is collected with the line (or item) it comes from; nothing is scored unless the
whole file is valid.
"""
from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path, PurePath

import numpy as np

from .. import geo
from ..errors import SubmissionError
from .protocol import Protocol
from .truth import GroundTruth

PIXEL_COLUMNS = ("query", "satellite", "row", "col")
LATLON_COLUMNS = ("query", "satellite", "lat", "lon")


@dataclass(frozen=True)
class RawPredictions:
    """Predictions as read, before they are matched with a data set."""

    path: Path
    kind: str  # "pixel" (a = row, b = col) or "latlon" (a = lat, b = lon)
    keys: list[tuple[str, str]]
    a: np.ndarray
    b: np.ndarray
    lines: list[str]  # where each prediction came from ("line 7", "item 3")


@dataclass(frozen=True)
class Aligned:
    """Predictions in ground-truth order; NaN where a pair was not predicted."""

    kind: str
    a: np.ndarray
    b: np.ndarray
    covered: np.ndarray


class _Problems:
    def __init__(self, path: Path):
        self.path = path
        self.items: list[str] = []
        self.kinds: Counter = Counter()

    def add(self, kind: str, where: str, text: str) -> None:
        self.kinds[kind] += 1
        self.items.append(f"{self.path}: {where}: {text}" if where else f"{self.path}: {text}")

    def raise_if_any(self) -> None:
        if self.items:
            raise SubmissionError(self.items, counts=dict(self.kinds))


def _schema(columns, problems: _Problems, where: str) -> str | None:
    names = list(columns)
    dupes = sorted(n for n, c in Counter(names).items() if c > 1)
    if dupes:
        problems.add("wrong columns", where, f"repeated column(s): {', '.join(dupes)}")
        return None
    for kind, wanted in (("pixel", PIXEL_COLUMNS), ("latlon", LATLON_COLUMNS)):
        if set(names) == set(wanted):
            return kind
    have = set(names)
    best = PIXEL_COLUMNS if {"row", "col"} & have or not {"lat", "lon"} & have else LATLON_COLUMNS
    missing = [c for c in best if c not in have]
    extra = [c for c in names if c not in best]
    text = f"columns must be {','.join(PIXEL_COLUMNS)} or {','.join(LATLON_COLUMNS)}"
    if missing:
        text += f"; missing: {', '.join(missing)}"
    if extra:
        text += f"; unexpected: {', '.join(extra)}"
    problems.add("wrong columns", where, text)
    return None


def _value(raw, column: str, where: str, problems: _Problems) -> float:
    if isinstance(raw, bool) or raw is None or isinstance(raw, (list, dict)):
        problems.add("non-numeric value", where, f"column {column!r}: {raw!r} is not a number")
        return math.nan
    try:
        value = float(raw)
    except OverflowError:
        problems.add("non-finite value", where, f"column {column!r}: {str(raw)[:40]} is not finite")
        return math.nan
    except (TypeError, ValueError):
        problems.add("non-numeric value", where, f"column {column!r}: {raw!r} is not a number")
        return math.nan
    if not math.isfinite(value):
        problems.add("non-finite value", where, f"column {column!r}: {raw!r} is not finite")
    return value


def _name(raw, column: str, where: str, problems: _Problems) -> str | None:
    if not isinstance(raw, str) or not raw.strip():
        problems.add("missing value", where, f"column {column!r}: empty or not text ({raw!r})")
        return None
    return raw.strip()


class _Collector:
    def __init__(self, path: Path):
        self.problems = _Problems(path)
        self.kind: str | None = None
        self.keys: list[tuple[str, str]] = []
        self.a: list[float] = []
        self.b: list[float] = []
        self.lines: list[str] = []

    def add_record(self, record: dict, where: str) -> None:
        cols = PIXEL_COLUMNS if self.kind == "pixel" else LATLON_COLUMNS
        query = _name(record.get("query"), "query", where, self.problems)
        sat = _name(record.get("satellite"), "satellite", where, self.problems)
        a = _value(record.get(cols[2]), cols[2], where, self.problems)
        b = _value(record.get(cols[3]), cols[3], where, self.problems)
        self.add(query, sat, a, b, where)

    def add(self, query, sat, a, b, where) -> None:
        if query is None or sat is None:
            return
        self.keys.append((query, sat))
        self.a.append(a)
        self.b.append(b)
        self.lines.append(where)

    def result(self) -> RawPredictions:
        self.problems.raise_if_any()
        if not self.keys:
            self.problems.add("empty", "", "holds no predictions")
            self.problems.raise_if_any()
        return RawPredictions(self.problems.path, self.kind, self.keys,
                              np.array(self.a, dtype=np.float64),
                              np.array(self.b, dtype=np.float64), self.lines)


def _read_csv(path: Path, text: str) -> RawPredictions:
    out = _Collector(path)
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        out.problems.add("empty", "", "holds no header")
        out.problems.raise_if_any()
    header = [h.strip() for h in header]
    out.kind = _schema(header, out.problems, "line 1")
    out.problems.raise_if_any()
    cols = PIXEL_COLUMNS if out.kind == "pixel" else LATLON_COLUMNS
    iq, isat, ia, ib = (header.index(c) for c in cols)
    problems, width = out.problems, len(header)
    for line_no, row in enumerate(reader, start=2):
        if len(row) != width:
            if not row or all(not c.strip() for c in row):
                continue
            problems.add("wrong columns", f"line {line_no}",
                         f"has {len(row)} field(s), the header has {width}")
            continue
        where = f"line {line_no}"
        out.add(_name(row[iq], "query", where, problems), _name(row[isat], "satellite", where, problems),
                _value(row[ia], cols[2], where, problems), _value(row[ib], cols[3], where, problems),
                where)
    return out.result()


def _read_jsonl(path: Path, text: str) -> RawPredictions:
    out = _Collector(path)
    for line_no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"line {line_no}"
        try:
            record = json.loads(line)
        except ValueError as exc:
            out.problems.add("malformed JSON", where, f"malformed JSON: {exc}")
            continue
        if not isinstance(record, dict):
            out.problems.add("malformed JSON", where, "expected a JSON object")
            continue
        kind = _schema(record.keys(), out.problems, where)
        if kind is None:
            continue
        if out.kind is None:
            out.kind = kind
        elif kind != out.kind:
            out.problems.add("wrong columns", where,
                             f"uses {kind} columns, earlier lines use {out.kind} columns")
            continue
        out.add_record(record, where)
    if out.kind is None:
        out.kind = "pixel"
    return out.result()


def _path_field(raw):
    # The authors' loader batches one sample, so their file stores each path as a 1-element list.
    if isinstance(raw, list) and len(raw) == 1:
        raw = raw[0]
    return raw if isinstance(raw, str) else None


def _read_authors_json(path: Path, data) -> RawPredictions:
    out = _Collector(path)
    out.kind = "latlon"
    for item_no, item in enumerate(data, start=1):
        where = f"item {item_no}"
        if not isinstance(item, dict):
            out.problems.add("malformed JSON", where, "expected a JSON object")
            continue
        uav = _path_field(item.get("UAV_filename"))
        sat = _path_field(item.get("Satellite_filename"))
        pred = item.get("Pred_GPS")
        if uav is None or sat is None:
            out.problems.add("wrong columns", where,
                             "needs UAV_filename and Satellite_filename paths")
            continue
        if not isinstance(pred, list) or len(pred) != 2:
            out.problems.add("wrong columns", where, f"Pred_GPS must be [lon, lat], got {pred!r}")
            continue
        uav_parts = PurePath(uav.replace("\\", "/")).parts
        if len(uav_parts) < 3 or uav_parts[-2] != "UAV":
            out.problems.add("wrong columns", where,
                             f"UAV_filename {uav!r} is not <query>/UAV/<image>")
            continue
        lon = _value(pred[0], "Pred_GPS[0]", where, out.problems)
        lat = _value(pred[1], "Pred_GPS[1]", where, out.problems)
        out.add(uav_parts[-3], PurePath(sat.replace("\\", "/")).name, lat, lon, where)
    return out.result()


def read_predictions(path: str | Path) -> RawPredictions:
    """Read a predictions file; raise :class:`SubmissionError` listing every problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise SubmissionError([f"{path}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SubmissionError([f"{path}: unreadable: {exc}"]) from None
    suffix = path.suffix.lower()
    if suffix in (".jsonl", ".ndjson"):
        return _read_jsonl(path, text)
    if suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise SubmissionError([f"{path}: malformed JSON: {exc}"]) from None
        if not isinstance(data, list):
            raise SubmissionError([f"{path}: expected the authors' result list (GPS_pred_gt.json)"])
        return _read_authors_json(path, data)
    return _read_csv(path, text)


def align(raw: RawPredictions, truth: GroundTruth, protocol: Protocol,
          allow_missing: bool = False) -> Aligned:
    """Match predictions to ground-truth pairs; raise on unknown, duplicate, missing or
    out-of-image predictions."""
    problems = _Problems(raw.path)
    n = len(truth)
    a = np.full(n, np.nan)
    b = np.full(n, np.nan)
    seen: dict[int, str] = {}
    for i, key in enumerate(raw.keys):
        j = truth.index.get(key)
        if j is None:
            problems.add("unknown pair", raw.lines[i],
                         f"query {key[0]!r}, satellite {key[1]!r} is not in the data set")
            continue
        if j in seen:
            problems.add("duplicate pair", raw.lines[i],
                         f"query {key[0]!r}, satellite {key[1]!r} already predicted on {seen[j]}")
            continue
        seen[j] = raw.lines[i]
        a[j], b[j] = raw.a[i], raw.b[i]
    covered = np.zeros(n, dtype=bool)
    covered[list(seen)] = True
    if not allow_missing and not covered.all():
        missing = np.flatnonzero(~covered)
        for j in missing:
            q, s = truth.keys[j]
            problems.add("missing pair", "", f"no prediction for query {q!r}, satellite {s!r}")
    _check_inside(raw, truth, protocol, a, b, covered, seen, problems)
    problems.raise_if_any()
    return Aligned(raw.kind, a, b, covered)


def _check_inside(raw, truth, protocol, a, b, covered, seen, problems) -> None:
    """A prediction must lie on its image: -0.5 <= row <= H - 0.5, likewise for col."""
    if raw.kind == "pixel":
        row, col = a, b
    else:
        row, col = geo.latlon_to_pixel(a, b, *truth.corners(), truth.height, truth.width,
                                       offset=protocol.pixel_offset)
    with np.errstate(invalid="ignore"):
        bad = covered & np.isfinite(row) & np.isfinite(col) & ~(
            (row >= -0.5) & (row <= truth.height - 0.5)
            & (col >= -0.5) & (col <= truth.width - 0.5))
    for j in np.flatnonzero(bad):
        q, s = truth.keys[j]
        shown = f"row {row[j]:.6g}, col {col[j]:.6g}" if raw.kind == "pixel" else \
            f"lat {a[j]:.9g}, lon {b[j]:.9g} (pixel row {row[j]:.1f}, col {col[j]:.1f})"
        problems.add("outside the image", seen[j],
                     f"{shown} is outside the {int(truth.height[j])} x {int(truth.width[j])} "
                     f"image {q}/Satellite/{s}")
