"""The UL14 authors' ``GPS_pred_gt*.json``: its items, read one at a time, and which entry of
a batch's path lists is each item's own path.

``submission.read_predictions`` reads these files with the helpers here; each takes the
reader's problem list (anything with ``add(kind, where, text)``) so that every problem names
its item.
"""
from __future__ import annotations

import itertools
import re
from typing import TYPE_CHECKING

from .. import jsonread

if TYPE_CHECKING:  # the reader's own classes; imported for annotations only (no cycle)
    from .submission import _Problems, _StrictJson

_JSON_BLANKS = re.compile(r"[ \t\n\r]*")


class JsonList:
    """The items of a top-level JSON list, decoded one at a time so that a syntax error names
    its item and reading can stop early; ``complete`` once the list was read to its end. The
    caller checks each item for repeated keys (``strict.check``) before asking for the next."""

    def __init__(self, text: str, strict: _StrictJson, problems: _Problems):
        self.text, self.strict, self.problems = text, strict, problems
        self.complete = False

    def _skip(self, pos: int) -> int:
        return _JSON_BLANKS.match(self.text, pos).end()

    def _malformed(self, pos: int, text: str, where: str | None = None) -> None:
        line = self.text.count("\n", 0, pos) + 1
        if where is None:
            self.problems.add("malformed JSON", f"line {line}", f"malformed JSON: {text}")
        else:
            self.problems.add("malformed JSON", where, f"malformed JSON: {text} (line {line})")

    def __iter__(self):
        text, decoder = self.text, self.strict.decoder
        pos = self._skip(0)
        if not text.startswith("[", pos):
            try:
                jsonread.decode(decoder, text)
            except ValueError as exc:
                self._malformed(getattr(exc, "pos", 0), str(exc))
            else:
                self.problems.add("wrong columns", "",
                                  "expected the authors' result list (GPS_pred_gt.json)")
            return
        pos = self._skip(pos + 1)
        if not text.startswith("]", pos):
            for item_no in itertools.count(1):
                try:
                    item, pos = jsonread.raw_decode(decoder, text, pos)
                except ValueError as exc:  # "[1,]" fails here too, on the item after the comma
                    self.problems.add("malformed JSON", f"item {item_no}", f"malformed JSON: {exc}")
                    return
                yield item_no, item
                pos = self._skip(pos)
                if text.startswith("]", pos):
                    break
                if not text.startswith(",", pos):
                    self._malformed(pos, "expected ',' or ']' after it", f"item {item_no}")
                    return
                pos = self._skip(pos + 1)
        end = self._skip(pos + 1)
        if end != len(text):
            self._malformed(end, "extra data after the list")
            return
        self.complete = True


class BatchPositions:
    """Which entry of a batch list is an item's own path, as the authors' newest script writes.

    Their DRL ``test_meter.py`` runs the test loader (``shuffle=False``) in batches of
    ``data_config["val_batchsize"]`` (8 in every published config); its ``collate_fn`` zips a
    batch, so ``UAV_image_path`` and ``Satellite_image_path`` are tuples of the batch's paths, and
    for each sample, ``for ind, map in enumerate(maps)``, it appends one item holding both whole
    tuples: the sample's own paths are entry ``ind``. Items are appended batch after batch and
    every batch but the last is full, so item i (counting from 0) is entry ``i mod B``, where B
    is the length of the first item's lists; all items of a batch hold the same lists, of
    length B, or in the last batch as many as there are items left. Their FPI ``test_meter.py``
    loads one sample per batch: 1-entry lists, B = 1.
    """

    def __init__(self, problems: _Problems):
        self.problems = problems
        self.size: int | None = None  # B
        #: (index, uav, sat) of the first item seen of the current batch
        self.first: tuple[int, list, list] | None = None
        self.short: tuple[int, int] | None = None  # (first index, length) of a short batch seen
        self.short_reported = False
        #: "single paths" or "batch lists", and the item that set it
        self.form: tuple[str, str] | None = None

    def own(self, index: int, uav: list, sat: list, where: str) -> tuple[str, str] | None:
        """The own (UAV, satellite) paths of item ``index`` (from 0), or None after a problem."""
        if len(uav) != len(sat) or not uav:
            self.problems.add("wrong columns", where, f"UAV_filename lists {len(uav)} path(s), "
                              f"Satellite_filename {len(sat)}: they must list the same batch")
            return None
        if self.size is None:
            self.size = len(uav)
        position, start = index % self.size, index - index % self.size
        batch = f"batch of items {start + 1}-{start + self.size}"
        if self.first is None or self.first[0] < start:
            if self.short is not None:  # said once: every later batch would say it again
                s, n = self.short
                if self.short_reported:
                    return None
                self.short_reported = True
                return self._bad(where, f"follows the batch of items {s + 1}-{s + n}, which lists "
                                 f"only {n} path(s) and so must be the last")
            if len(uav) > self.size:
                return self._bad(where, f"lists {len(uav)} paths, more than the batch size "
                                 f"{self.size} set by the first item")
            self.first = (index, uav, sat)
            if len(uav) < self.size:
                self.short = (start, len(uav))
        elif (uav, sat) != (self.first[1], self.first[2]):
            return self._bad(where, f"its path lists differ from those of item {self.first[0] + 1} "
                             f"of the same {batch}")
        if position >= len(uav):
            return self._bad(where, f"is entry {position + 1} of its {batch}, but the batch lists "
                             f"only {len(uav)} path(s)")
        return uav[position], sat[position]

    def _bad(self, where: str, text: str) -> None:
        self.problems.add("wrong columns", where,
                          f"UAV_filename/Satellite_filename batch lists do not fit: {text}")
        return None

    def finish(self, n_items: int) -> None:
        """The last batch must list exactly the items the file holds of it."""
        if self.size is None or self.first is None:
            return
        start = (n_items - 1) // self.size * self.size
        listed = len(self.first[1])
        if self.first[0] >= start and listed > n_items - start:
            self.problems.add("wrong columns", f"item {n_items}",
                              f"the last batch (from item {start + 1}) lists {listed} paths, but "
                              f"the file ends after {n_items - start} of its items")


def _paths(raw) -> str | list | None:
    """A path, a list of paths (a batch), or None."""
    if isinstance(raw, str):
        return raw
    if isinstance(raw, list) and all(isinstance(p, str) for p in raw):
        return raw
    return None


def path_parts(path: str) -> tuple[str, ...]:
    """The parts of a path written with either separator (the authors' scripts ran on both), as
    PurePosixPath(...).parts gives them. By hand: pathlib spends seconds on a 27,972-item file
    (two paths an item), a split spends milliseconds."""
    text = path.replace("\\", "/")
    parts = tuple(p for p in text.split("/") if p and p != ".")
    if not text.startswith("/"):
        return parts
    return ("//" if text.startswith("//") and not text.startswith("///") else "/", *parts)


def own_paths(item: dict, index: int, where: str, batches: BatchPositions):
    """The item's own (UAV, satellite) paths, from single paths or from its batch's lists; the
    first item with paths sets which of the two forms the whole file uses."""
    uav, sat = _paths(item.get("UAV_filename")), _paths(item.get("Satellite_filename"))
    problems = batches.problems
    if uav is None or sat is None or type(uav) is not type(sat):
        problems.add("wrong columns", where, "needs UAV_filename and Satellite_filename, both "
                     "paths or both lists of paths (the batch)")
        return None
    form = "batch lists" if isinstance(uav, list) else "single paths"
    if batches.form is None:
        batches.form = (form, where)
    elif batches.form[0] != form:
        problems.add("wrong columns", where,
                     f"gives {form}, but {batches.form[1]} gives {batches.form[0]}")
        return None
    return batches.own(index, uav, sat, where) if isinstance(uav, list) else (uav, sat)
