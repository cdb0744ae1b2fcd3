"""Leaderboard entries: validated result files, one JSON file per (data set, protocol, method).

    <board>/board.json        the data sets this board accepts, by fingerprint
    <board>/entries/*.json    one entry each: who, where from, and the result JSON itself
"""
from __future__ import annotations

import datetime
import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from .. import atomic
from ..errors import ProblemsError
from ..scoring.protocol import PROTOCOLS
from ..scoring.report import RESULT_FORMAT

BOARD_FORMAT = "ul14tools-board/1"
ENTRY_FORMAT = "ul14tools-leaderboard-entry/1"
_FINGERPRINT = re.compile(r"^sha256:[0-9a-f]{64}$")
GROUPS = ("by_map_size", "by_place", "by_height")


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

    @property
    def fingerprint(self) -> str:
        return self.result["dataset"]["fingerprint"]

    @property
    def protocol(self) -> str:
        return self.result["protocol"]


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "method"


def _check_summary(summary, where: str, problems: list[str]) -> None:
    if not isinstance(summary, dict):
        problems.append(f"{where}: expected an object")
        return
    for key in ("count", "rds", "ma"):
        if key not in summary:
            problems.append(f"{where}: missing {key!r}")
    rds = summary.get("rds")
    if "rds" in summary and not (isinstance(rds, (int, float)) and 0 <= rds <= 1):
        problems.append(f"{where}.rds: must be a fraction in [0, 1], got {rds!r}")
    ma = summary.get("ma")
    if "ma" in summary:
        if not isinstance(ma, dict) or not ma:
            problems.append(f"{where}.ma: expected an object of threshold -> fraction")
        else:
            for k, v in ma.items():
                if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                    problems.append(f"{where}.ma.{k}: must be a fraction in [0, 1], got {v!r}")


def validate_result(result, source: str) -> list[str]:
    """Problems of a result JSON (from ``ul14 score --json``); empty when it is sound."""
    problems: list[str] = []
    if not isinstance(result, dict):
        return [f"{source}: expected a result object"]
    if result.get("format") != RESULT_FORMAT:
        problems.append(f"{source}: format must be {RESULT_FORMAT!r}, got {result.get('format')!r}")
    if result.get("protocol") not in PROTOCOLS:
        problems.append(f"{source}: protocol must be one of {', '.join(PROTOCOLS)}, "
                        f"got {result.get('protocol')!r}")
    dataset = result.get("dataset")
    if not isinstance(dataset, dict) or not _FINGERPRINT.match(str(dataset.get("fingerprint"))):
        problems.append(f"{source}: dataset.fingerprint must be 'sha256:' and 64 hex digits")
    _check_summary(result.get("overall"), f"{source}: overall", problems)
    for group in GROUPS:
        rows = result.get(group)
        if not isinstance(rows, dict):
            problems.append(f"{source}: missing {group!r}")
            continue
        for name, summary in rows.items():
            _check_summary(summary, f"{source}: {group}.{name}", problems)
    return problems


def _load_json(path: Path, what: str):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LeaderboardError([f"{path}: no such {what}"]) from None
    except (OSError, ValueError) as exc:
        raise LeaderboardError([f"{path}: unreadable {what}: {exc}"]) from None


def load_board(board: Path) -> dict:
    path = Path(board) / "board.json"
    if not path.is_file():
        return {"format": BOARD_FORMAT, "datasets": {}}
    data = _load_json(path, "board file")
    if data.get("format") != BOARD_FORMAT or not isinstance(data.get("datasets"), dict):
        raise LeaderboardError([f"{path}: not a {BOARD_FORMAT} file"])
    return data


def load_entries(board: Path) -> list[Entry]:
    entries = []
    folder = Path(board) / "entries"
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        data = _load_json(path, "entry")
        problems = validate_result(data.get("result"), str(path))
        if data.get("format") != ENTRY_FORMAT or problems:
            raise LeaderboardError(problems or [f"{path}: not a {ENTRY_FORMAT} file"])
        entries.append(Entry(path, data["method"], data.get("url"), data.get("paper"),
                             data.get("notes"), data.get("added", ""), data.get("example"),
                             data["result"]))
    return entries


def add_entry(board: Path, result_path: Path, method: str, url: str | None = None,
              paper: str | None = None, notes: str | None = None, new_dataset: str | None = None,
              example: Path | None = None, today: str | None = None) -> Path:
    """Validate a result and write it as a new entry; refuse duplicates and foreign data sets."""
    board = Path(board)
    result = _load_json(result_path, "result file")
    problems = validate_result(result, str(result_path))
    if not method.strip():
        problems.append("--method must name the method")
    if problems:
        raise LeaderboardError(problems)
    meta = load_board(board)
    fingerprint = result["dataset"]["fingerprint"]
    if fingerprint not in meta["datasets"]:
        if meta["datasets"] and new_dataset is None:
            known = ", ".join(f"{v['name']} ({k[:19]}...)" for k, v in meta["datasets"].items())
            raise LeaderboardError([
                f"{result_path}: scored on data set {fingerprint}, which this board does not hold "
                f"(it holds: {known}); pass --new-dataset NAME to open a section for it"])
        meta["datasets"][fingerprint] = {"name": new_dataset or f"data set {fingerprint[7:15]}"}
    for entry in load_entries(board):
        if (entry.fingerprint, entry.protocol, entry.method) == (fingerprint, result["protocol"], method):
            raise LeaderboardError([f"{entry.path}: {method!r} already has a {result['protocol']} "
                                    "result on this data set; remove that entry to replace it"])
    name = f"{fingerprint[7:19]}-{result['protocol']}-{slug(method)}"
    example_name = None
    if example is not None:
        if not Path(example).is_file():
            raise LeaderboardError([f"{example}: no such example image"])
        example_name = f"{name}{Path(example).suffix.lower()}"
    body = {"format": ENTRY_FORMAT, "method": method, "url": url, "paper": paper, "notes": notes,
            "added": today or datetime.date.today().isoformat(), "example": example_name,
            "result": result}
    target = board / "entries" / f"{name}.json"
    if target.exists():
        raise LeaderboardError([f"{target}: already exists"])
    if example_name is not None:
        with atomic.atomic_path(board / "entries" / example_name) as tmp:
            shutil.copyfile(example, tmp)
    atomic.write_text(target, json.dumps(body, indent=2) + "\n")
    atomic.write_text(board / "board.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return target


def reported_rows() -> dict:
    """The figures the WAMF-FPI paper reports on UL14, shipped with the package."""
    return json.loads((Path(__file__).with_name("reported_ul14.json")).read_text(encoding="utf-8"))
