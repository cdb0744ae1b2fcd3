"""Leaderboard entries: validated result files, one JSON file per (data set, protocol, method).

    <board>/board.json        the data sets this board accepts, by fingerprint
    <board>/entries/*.json    one entry each: who, where from, and the result JSON itself
    <board>/entries/*.png     an entry's example image, re-encoded from what the user gave
    <board>/entries/*.pairs.csv  an entry's per-pair table (``ul14 score --pairs``), re-written
    <board>/.board.lock       flock()ed by every ``add`` around its read-modify-write
"""
from __future__ import annotations

import contextlib
import csv
import datetime
import fcntl
import io
import hashlib
import json
import math
import os
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from .. import atomic
from ..errors import ProblemsError
from ..outputs import Output, check_outputs
from ..scoring.pairs import PAIR_COLUMNS, PairTable, to_pairs_csv
from ..scoring.protocol import PROTOCOLS
from ..scoring.report import RESULT_FORMAT

BOARD_FORMAT = "ul14tools-board/1"
ENTRY_FORMAT = "ul14tools-leaderboard-entry/1"
LOCK_NAME = ".board.lock"
_FINGERPRINT = re.compile(r"^sha256:[0-9a-f]{64}$")
# What an entry may name as its example: a file beside it, never a path out of entries/.
_EXAMPLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_PAIRS_SUFFIX = ".pairs.csv"
# The per-pair table must reproduce the result's overall RDS and MA@K: the same pairs, scored
# the same way (floats are stored exactly, only the order of the summation may differ).
_PAIRS_TOLERANCE = 1e-9
GROUPS = ("by_map_size", "by_place", "by_height")
_READABLE_CHARS = 40  # of the method name kept in an entry's file name


class LeaderboardError(ProblemsError):
    what = "leaderboard refused"


@dataclass(frozen=True)
class Entry:
    path: Path
    method: str
    url: str | None
    paper: str | None
    notes: str | None
    added: str
    example: str | None  # file name of an example image beside the entry
    result: dict
    pairs: str | None = None  # file name of the per-pair table beside the entry
    pipeline_check: bool = False  # a run that only checks the pipeline (a few epochs): not ranked

    @property
    def fingerprint(self) -> str:
        return self.result["dataset"]["fingerprint"]

    @property
    def protocol(self) -> str:
        return self.result["protocol"]

    @property
    def id(self) -> str:
        """Unique within a board: the entry's file name without ``.json``."""
        return self.path.stem


def readable_slug(text: str) -> str:
    """The ASCII letters and digits of ``text`` (accents dropped by NFKD), joined by '-'."""
    ascii_text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    return re.sub(r"[^a-z0-9]+", "-", ascii_text.lower()).strip("-")


def entry_stem(fingerprint: str, protocol: str, method: str) -> str:
    """The file name (without suffix) of an entry: the same for the same exact method name,
    different for different names ('a b c' and 'a|b|c' share a readable part, not a hash)."""
    readable = readable_slug(method)[:_READABLE_CHARS].strip("-") or "method"
    digest = hashlib.sha256(method.encode("utf-8")).hexdigest()[:8]
    return f"{fingerprint[7:19]}-{protocol}-{readable}-{digest}"


# --- validation --------------------------------------------------------------------------

def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_fraction(v) -> bool:
    return _is_number(v) and 0 <= v <= 1


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _is_positive_number_key(k: str) -> bool:
    try:
        value = float(k)
    except ValueError:
        return False
    return math.isfinite(value) and value > 0


def _check_ma(ma, where: str, problems: list[str]) -> None:
    if not isinstance(ma, dict) or not ma:
        problems.append(f"{where}: expected an object of threshold -> fraction")
        return
    for k, v in ma.items():
        if not _is_positive_number_key(k):
            problems.append(f"{where}: key {k!r} is not a threshold in metres (a positive number)")
        if not _is_fraction(v):
            problems.append(f"{where}.{k}: must be a fraction in [0, 1], got {v!r}")


def _check_summary(summary, where: str, problems: list[str]) -> None:
    if not isinstance(summary, dict):
        problems.append(f"{where}: expected an object")
        return
    for key in ("count", "rds", "ma"):
        if key not in summary:
            problems.append(f"{where}: missing {key!r}")
    if "count" in summary and not _is_count(summary["count"]):
        problems.append(f"{where}.count: must be a whole number >= 0, got {summary['count']!r}")
    if "covered" in summary:
        covered, count = summary["covered"], summary.get("count")
        if not _is_count(covered) or (_is_count(count) and covered > count):
            problems.append(f"{where}.covered: must be a whole number in [0, count], got {covered!r}")
    for key in ("rds", "coverage"):
        if key in summary and not _is_fraction(summary[key]):
            problems.append(f"{where}.{key}: must be a fraction in [0, 1], got {summary[key]!r}")
    covered, count, coverage = summary.get("covered"), summary.get("count"), summary.get("coverage")
    if _is_count(covered) and _is_count(count) and count > 0 and _is_fraction(coverage) \
            and covered <= count and abs(coverage - covered / count) > 1e-9:
        problems.append(f"{where}.coverage: {coverage!r} disagrees with covered / count = "
                        f"{covered} / {count}")
    if "ma" in summary:
        _check_ma(summary["ma"], f"{where}.ma", problems)
    median = summary.get("median_error_m")
    if median is not None and not (_is_number(median) and median >= 0):
        problems.append(f"{where}.median_error_m: must be a number >= 0 or null, got {median!r}")
    if "side_m" in summary and not (_is_number(summary["side_m"]) and summary["side_m"] > 0):
        problems.append(f"{where}.side_m: must be a number > 0, got {summary['side_m']!r}")


def _check_dataset(dataset, source: str, problems: list[str]) -> None:
    if not isinstance(dataset, dict) or not isinstance(dataset.get("fingerprint"), str) \
            or not _FINGERPRINT.match(dataset["fingerprint"]):
        problems.append(f"{source}: dataset.fingerprint must be 'sha256:' and 64 hex digits")
        return
    for key in ("pairs", "queries", "inconsistent_views"):
        if key in dataset and not _is_count(dataset[key]):
            problems.append(f"{source}: dataset.{key}: must be a whole number >= 0, got {dataset[key]!r}")


def validate_result(result, source: str) -> list[str]:
    """Problems of a result JSON (from ``ul14 score --json``); empty when it is sound."""
    problems: list[str] = []
    if not isinstance(result, dict):
        return [f"{source}: expected a result object"]
    if result.get("format") != RESULT_FORMAT:
        problems.append(f"{source}: format must be {RESULT_FORMAT!r}, got {result.get('format')!r}")
    protocol = result.get("protocol")
    if not isinstance(protocol, str) or protocol not in PROTOCOLS:
        problems.append(f"{source}: protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    details = result.get("protocol_details")
    if details is not None and not (isinstance(details, dict) and details.get("name") == protocol):
        problems.append(f"{source}: protocol_details must be an object naming protocol {protocol!r}")
    _check_dataset(result.get("dataset"), source, problems)
    thresholds = result.get("thresholds_m")
    if thresholds is not None and not (isinstance(thresholds, list)
                                       and all(_is_number(t) and t > 0 for t in thresholds)):
        problems.append(f"{source}: thresholds_m must be a list of numbers > 0, got {thresholds!r}")
    _check_summary(result.get("overall"), f"{source}: overall", problems)
    for group in GROUPS:
        rows = result.get(group)
        if not isinstance(rows, dict):
            problems.append(f"{source}: missing {group!r}")
            continue
        for name, summary in rows.items():
            if group == "by_map_size" and not _is_positive_number_key(name):
                problems.append(f"{source}: {group}: key {name!r} is not a map size (a positive number)")
            _check_summary(summary, f"{source}: {group}.{name}", problems)
    return problems


def _optional_text(data: dict, key: str, where: str, problems: list[str]) -> None:
    if data.get(key) is not None and not isinstance(data[key], str):
        problems.append(f"{where}: {key} must be text or null, got {data[key]!r}")


def validate_entry(data, path: Path) -> list[str]:
    """Problems of an entry file's contents; empty when it is sound."""
    where = str(path)
    if not isinstance(data, dict):
        return [f"{where}: expected an entry object"]
    if data.get("format") != ENTRY_FORMAT:
        return [f"{where}: not a {ENTRY_FORMAT} file (format {data.get('format')!r})"]
    problems: list[str] = []
    method = data.get("method")
    if not isinstance(method, str) or not method.strip():
        problems.append(f"{where}: method must be a non-empty text, got {method!r}")
    for key in ("url", "paper", "notes"):
        _optional_text(data, key, where, problems)
    if not isinstance(data.get("added", ""), str):
        problems.append(f"{where}: added must be a date as text, got {data['added']!r}")
    example = data.get("example")
    if example is not None and not (isinstance(example, str) and _EXAMPLE_NAME.match(example)):
        problems.append(f"{where}: example must be the name of a file beside the entry, got {example!r}")
    pairs = data.get("pairs")
    if pairs is not None and not (isinstance(pairs, str) and _EXAMPLE_NAME.match(pairs)
                                  and pairs.endswith(_PAIRS_SUFFIX)):
        problems.append(f"{where}: pairs must be the name of a {_PAIRS_SUFFIX} file beside the entry, "
                        f"got {pairs!r}")
    if not isinstance(data.get("pipeline_check", False), bool):
        problems.append(f"{where}: pipeline_check must be true or false, got {data['pipeline_check']!r}")
    return problems + validate_result(data.get("result"), f"{where}: result")


# --- reading -----------------------------------------------------------------------------

def _unique_keys(pairs):
    obj = {}
    for key, value in pairs:
        if key in obj:
            raise ValueError(f"duplicate key {key!r}")
        obj[key] = value
    return obj


def _no_constants(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _load_json(path: Path, what: str):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"), object_pairs_hook=_unique_keys,
                          parse_constant=_no_constants)
    except FileNotFoundError:
        raise LeaderboardError([f"{path}: no such {what}"]) from None
    except (OSError, ValueError) as exc:  # UnicodeDecodeError and JSONDecodeError included
        raise LeaderboardError([f"{path}: unreadable {what}: {exc}"]) from None


def load_board(board: Path) -> dict:
    path = Path(board) / "board.json"
    if not path.is_file():
        return {"format": BOARD_FORMAT, "datasets": {}}
    data = _load_json(path, "board file")
    if not isinstance(data, dict) or data.get("format") != BOARD_FORMAT \
            or not isinstance(data.get("datasets"), dict):
        raise LeaderboardError([f"{path}: not a {BOARD_FORMAT} file"])
    problems = [f"{path}: datasets.{k}: expected a 'sha256:...' fingerprint -> {{\"name\": text}}"
                for k, v in data["datasets"].items()
                if not _FINGERPRINT.match(k) or not isinstance(v, dict) or not isinstance(v.get("name"), str)]
    if problems:
        raise LeaderboardError(problems)
    return data


def load_entries(board: Path) -> list[Entry]:
    """Every entry of the board, each validated; a bad one is refused by its file name."""
    entries = []
    folder = Path(board) / "entries"
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        data = _load_json(path, "entry")
        problems = validate_entry(data, path)
        if problems:
            raise LeaderboardError(problems)
        entries.append(Entry(path, data["method"], data.get("url"), data.get("paper"),
                             data.get("notes"), data.get("added", ""), data.get("example"),
                             data["result"], data.get("pairs"), data.get("pipeline_check", False)))
    return entries


# --- per-pair tables ---------------------------------------------------------------------

def _pair_row(fields: list[str], where: str, problems: list[str]) -> tuple | None:
    if len(fields) != len(PAIR_COLUMNS):
        problems.append(f"{where}: expected {len(PAIR_COLUMNS)} fields, got {len(fields)}")
        return None
    query, satellite, map_size, place, height, error_m, rds = fields
    try:
        size, err, score = float(map_size), float(error_m), float(rds)
        level = int(height)
    except ValueError:
        problems.append(f"{where}: map_size, error_m and rds must be numbers and height a whole number")
        return None
    if not (math.isfinite(size) and size > 0):
        problems.append(f"{where}: map_size must be a positive number, got {map_size!r}")
    elif not (err >= 0):  # inf (no prediction) is allowed, NaN and negatives are not
        problems.append(f"{where}: error_m must be a number >= 0 or inf, got {error_m!r}")
    elif not (0 <= score <= 1):
        problems.append(f"{where}: rds must be a fraction in [0, 1], got {rds!r}")
    elif math.isinf(err) and score != 0:
        problems.append(f"{where}: a pair without prediction (error_m inf) must have rds 0, got {rds!r}")
    else:
        return (query, satellite, size, place, level, err, score)
    return None


def _pair_table(rows: list[tuple]) -> PairTable:
    import numpy as np

    columns = list(zip(*rows)) if rows else [()] * len(PAIR_COLUMNS)
    kinds = (object, object, float, object, np.int64, float, float)
    return PairTable(*(np.array(c, dtype=k) for c, k in zip(columns, kinds)))


def _check_pairs_match(pairs: PairTable, result: dict, source: str, problems: list[str]) -> None:
    """The table must hold the result's pairs: their count, overall RDS and MA@K."""
    import numpy as np

    expected = result["overall"]["count"]
    if len(pairs) != expected:
        problems.append(f"{source}: {len(pairs)} pair rows, but the result scored {expected} pairs")
        return
    if not len(pairs):
        return
    rds = float(np.mean(pairs.rds))
    if abs(rds - result["overall"]["rds"]) > _PAIRS_TOLERANCE:
        problems.append(f"{source}: the mean rds of the rows is {rds!r}, the result's overall RDS is "
                        f"{result['overall']['rds']!r}: not this result's pairs")
    protocol = PROTOCOLS[result["protocol"]]
    errors = pairs.error_m
    for key, fraction in result["overall"]["ma"].items():
        share = float(np.mean(protocol.hits(errors, float(key))))
        if abs(share - fraction) > _PAIRS_TOLERANCE:
            problems.append(f"{source}: {100 * share:.2f} % of the rows are within {key} m, the result's "
                            f"MA@{key} is {100 * fraction:.2f} %: not this result's pairs")


def read_pairs(path: Path, result: dict, owner: str) -> PairTable:
    """The per-pair CSV at ``path`` (``ul14 score --pairs``), checked against ``result``;
    ``owner`` names who gave it (a flag or an entry) in the refusal."""
    source = f"{path} ({owner})"
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LeaderboardError([f"{source}: no such per-pair table"]) from None
    except (OSError, ValueError) as exc:
        raise LeaderboardError([f"{source}: unreadable per-pair table: {exc}"]) from None
    lines = csv.reader(io.StringIO(text, newline=""))
    header = next(lines, None)
    if header != list(PAIR_COLUMNS):
        raise LeaderboardError([f"{source} line 1: the header must be {','.join(PAIR_COLUMNS)} "
                                f"(as 'ul14 score --pairs' writes it), got {header!r}"])
    problems: list[str] = []
    rows = []
    limit = result["overall"]["count"]
    for number, fields in enumerate(lines, start=2):
        if len(rows) > limit:  # more rows than the result has pairs: no need to read on
            break
        row = _pair_row(fields, f"{source} line {number}", problems)
        if row is not None:
            rows.append(row)
        if len(problems) >= 10:
            problems.append(f"{source}: stopped after 10 problems")
            break
    if problems:
        raise LeaderboardError(problems)
    pairs = _pair_table(rows)
    _check_pairs_match(pairs, result, source, problems)
    if problems:
        raise LeaderboardError(problems)
    return pairs


def entry_pairs(entry: Entry) -> PairTable | None:
    """The entry's stored per-pair table, checked again; None when it has none."""
    if entry.pairs is None:
        return None
    return read_pairs(entry.path.parent / entry.pairs, entry.result, f"per-pair table of {entry.path}")


def example_png(path: Path, owner: str) -> bytes:
    """``path`` decoded as an image and re-encoded as PNG: whatever else the file holds (a
    script, an HTML or SVG document, trailing bytes) never reaches the published page.
    ``owner`` names who gave the file (a flag or an entry) in the refusal."""
    import cv2
    import numpy as np

    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise LeaderboardError([f"{path} ({owner}): no such example image"]) from None
    except OSError as exc:
        raise LeaderboardError([f"{path} ({owner}): unreadable example image: {exc}"]) from None
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        ok, png = (False, None) if image is None else cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    except cv2.error:
        ok = False
    if not ok:
        raise LeaderboardError([f"{path} ({owner}): not an image that decodes (PNG, JPEG, ...); "
                                "an example must be an overlay or heatmap picture"])
    return png.tobytes()


# --- writing -----------------------------------------------------------------------------

@contextlib.contextmanager
def board_lock(board: Path, shared: bool = False, create: bool = True):
    """Hold ``<board>/.board.lock``: exclusive for a read-modify-write of the board, shared for
    reading it. flock() is per open file, so it serialises processes on this machine and, on
    file systems that support it (local, NFSv4), on others sharing the folder.
    With ``create=False`` a board without a lock file is read without locking (no ``add`` has
    ever run there, and every file is replaced atomically anyway)."""
    path = Path(board) / LOCK_NAME
    if not create and not path.exists():
        yield
        return
    fd = os.open(path, os.O_RDONLY | (os.O_CREAT if create else 0), 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _dump(data) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def _write_entry(board: Path, stem: str, body: dict, meta: dict | None, png: bytes | None,
                 pairs_csv: str | None = None) -> Path:
    """Write example, pairs, board.json (when a data set is new) and entry; undo all on failure.

    board.json goes before the entry: a crash in between leaves an empty section, which a
    second ``add`` fills, never an entry that no section shows."""
    entries = board / "entries"
    target = entries / f"{stem}.json"
    example = entries / f"{stem}.png" if png is not None else None
    pairs = entries / f"{stem}{_PAIRS_SUFFIX}" if pairs_csv is not None else None
    for path in (target, example, pairs):
        if path is not None and path.exists():
            raise LeaderboardError([f"{path}: already exists"])
    board_json = board / "board.json"
    old_board = board_json.read_text(encoding="utf-8") if board_json.is_file() else None
    written: list[Path] = []
    try:
        if example is not None:
            atomic.write_bytes(example, png)
            written.append(example)
        if pairs is not None:
            atomic.write_text(pairs, pairs_csv)
            written.append(pairs)
        if meta is not None:
            atomic.write_text(board_json, json.dumps(meta, indent=2, sort_keys=True) + "\n")
        atomic.write_text(target, _dump(body))
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        if meta is not None:
            if old_board is None:
                board_json.unlink(missing_ok=True)
            else:
                atomic.write_text(board_json, old_board)
        raise
    return target


def add_entry(board: Path, result_path: Path, method: str, url: str | None = None,
              paper: str | None = None, notes: str | None = None, new_dataset: str | None = None,
              example: Path | None = None, today: str | None = None, pairs: Path | None = None,
              pipeline_check: bool = False) -> Path:
    """Validate a result and write it as a new entry; refuse duplicates and foreign data sets.

    ``pairs``: the per-pair CSV of the same scoring (``ul14 score --pairs``), for the entry
    page's error distribution. ``pipeline_check``: the run only checks that the pipeline
    works (a few epochs); the board shows it apart and never ranks it.
    Safe to run concurrently: the read-modify-write of the board happens under its lock."""
    board = Path(board)
    check_outputs([Output(board, flag="--board", folder=True)],
                  inputs=[result_path, example, pairs], own=[board])
    result = _load_json(result_path, "result file")
    problems = validate_result(result, str(result_path))
    if not method.strip():
        problems.append("--method must name the method")
    if problems:
        raise LeaderboardError(problems)
    png = example_png(example, "--example") if example is not None else None
    pairs_csv = to_pairs_csv(read_pairs(pairs, result, "--pairs")) if pairs is not None else None
    fingerprint, protocol = result["dataset"]["fingerprint"], result["protocol"]
    stem = entry_stem(fingerprint, protocol, method)
    body = {"format": ENTRY_FORMAT, "method": method, "url": url, "paper": paper, "notes": notes,
            "added": today or datetime.date.today().isoformat(),
            "example": f"{stem}.png" if png is not None else None,
            "pairs": f"{stem}{_PAIRS_SUFFIX}" if pairs_csv is not None else None,
            "pipeline_check": bool(pipeline_check), "result": result}
    board.mkdir(parents=True, exist_ok=True)
    with board_lock(board):
        meta = load_board(board)
        new_meta = None
        if fingerprint not in meta["datasets"]:
            if meta["datasets"] and new_dataset is None:
                known = ", ".join(f"{v['name']} ({k[:19]}...)" for k, v in meta["datasets"].items())
                raise LeaderboardError([
                    f"{result_path}: scored on data set {fingerprint}, which this board does not "
                    f"hold (it holds: {known}); pass --new-dataset NAME to open a section for it"])
            meta["datasets"][fingerprint] = {"name": new_dataset or f"data set {fingerprint[7:15]}"}
            new_meta = meta
        for entry in load_entries(board):
            if (entry.fingerprint, entry.protocol, entry.method) == (fingerprint, protocol, method):
                raise LeaderboardError([f"{entry.path}: {method!r} already has a {protocol} "
                                        "result on this data set; remove that entry to replace it"])
        return _write_entry(board, stem, body, new_meta, png, pairs_csv)


def reported_rows() -> dict:
    """The figures the WAMF-FPI paper reports on UL14, shipped with the package."""
    return json.loads((Path(__file__).with_name("reported_ul14.json")).read_text(encoding="utf-8"))
