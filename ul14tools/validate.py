"""``ul14 validate``: is a built or downloaded split sound enough to score on?"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from .errors import LayoutError
from .layout import LABELS_FILE, TestSplit, query_dirs, read_query, read_train_split
from .manifest import ImageSizes
from .scoring.truth import DEFAULT_TOLERANCE_PX, GroundTruth

SHOWN_PER_KIND = 5


@dataclass
class Validation:
    root: Path
    queries: int = 0
    views: int = 0
    problems: list[tuple[str, str]] = field(default_factory=list)  # (kind, message)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, kind: str, message: str) -> None:
        self.problems.append((kind, message))

    def summary(self) -> str:
        lines = [f"{self.root}: {self.queries} queries, {self.views} views: "
                 + ("OK" if self.ok else f"{len(self.problems)} problem(s)")]
        counts = Counter(kind for kind, _ in self.problems)
        for kind, n in counts.items():
            lines.append(f"  {kind}: {n}")
            shown = [m for k, m in self.problems if k == kind][:SHOWN_PER_KIND]
            lines += [f"    {m}" for m in shown]
            if n > len(shown):
                lines.append(f"    ... and {n - len(shown)} more")
        return "\n".join(lines)


def _expected_views(root: Path, views: int | None) -> int | None:
    if views is not None:
        return views or None
    record = root / "build.json"
    if record.is_file():
        try:
            data = json.loads(record.read_text(encoding="utf-8"))
            return len(data["map_sizes"]) if data.get("kind") == "test" else None
        except (OSError, ValueError, KeyError, TypeError):
            return 12 if root.name in ("test", "val") else None  # an unreadable record: the UL14 rule
    return 12 if root.name in ("test", "val") else None


def _decodes(path: Path, size: tuple[int, int] | None, report: Validation) -> None:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        report.add("image does not decode", f"{path}")
    elif size is not None and img.shape[:2] != size:
        report.add("image size differs", f"{path}: decodes to {img.shape[1]} x {img.shape[0]}, "
                                         f"declared {size[1]} x {size[0]}")


def validate_split(root, views: int | None = None,
                   tolerance_px: float = DEFAULT_TOLERANCE_PX) -> Validation:
    root = Path(root)
    report = Validation(root)
    try:
        has_labels = any((d / LABELS_FILE).is_file() for d in root.iterdir() if d.is_dir())
    except OSError as exc:
        report.add("structure", f"{root}: {exc}")
        return report
    if not has_labels:  # a released-style train split: UAV image and satellite windows only
        try:
            pairs = read_train_split(root)
        except LayoutError as exc:
            for p in exc.problems:
                report.add("structure", p)
            return report
        report.queries = len(pairs)
        for pair in pairs:
            _decodes(pair.uav_path, None, report)
            for sat in pair.satellite_paths:
                report.views += 1
                _decodes(sat, None, report)
        return report
    # Query by query, so that one broken folder does not hide the state of the others.
    sizes, problems, queries = ImageSizes(root), [], []
    try:
        folders = query_dirs(root)
    except LayoutError as exc:
        folders, problems = [], list(exc.problems)
    for folder in folders:
        query = read_query(folder, sizes, problems)
        if query is not None:
            queries.append(query)
    for p in problems:
        report.add("structure", p)
    split = TestSplit(root, tuple(queries))
    if not queries:
        return report
    report.queries, report.views = len(split.queries), split.n_views
    expected = _expected_views(root, views)
    for q in split.queries:
        _decodes(q.uav_path, None, report)
        if expected is not None and len(q.views) != expected:
            report.add("views per query", f"{root / q.name}: {len(q.views)} views, expected {expected}")
        for v in q.views:
            _decodes(v.path, (v.height, v.width), report)
    truth = GroundTruth.from_split(split)
    residual = truth.label_residual_px()
    for j in (residual > tolerance_px).nonzero()[0]:
        q, s = truth.keys[j]
        report.add("label misses the UAV's GPS",
                   f"{root / q}/Satellite/{s}: label lies {residual[j]:.1f} px from the UAV's GPS "
                   f"mapped through the corners (tolerance {tolerance_px:g} px)")
    return report
