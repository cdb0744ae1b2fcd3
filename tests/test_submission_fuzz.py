"""Fuzz (hypothesis): no bytes make a submission reader crash.

Random bytes and mutations of valid files (CSV, JSON Lines, the authors' GPS_pred_gt.json with
single paths and with batch lists) are read and aligned with the ground truth: the result is
either a SubmissionError whose every problem names its line or item (or is one of the few
whole-file problems), or predictions that score, without a warning.
"""
import contextlib
import io
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ul14tools import geo
from ul14tools.cli import main
from ul14tools.errors import SubmissionError
from ul14tools.scoring import PROTOCOLS, align, evaluate, read_predictions

NAMES_ITS_PLACE = re.compile(r"(line|item) \d+: ")
WHOLE_FILE = re.compile(r"holds no header|holds no predictions|no prediction for query|"
                        r"expected the authors' result list")
#: A number written with a decimal point: a value, never part of a name such as Alder_80_0.
NUMBER = re.compile(rb"-?[0-9]+\.[0-9]+(?:e[+-]?[0-9]+)?")
#: What may replace a number: spellings Python reads but we refuse, values out of range, ...
NUMBERS = [b"1_0", b"1e308", b"-1e300", b"1e999", b"NaN", b"Infinity", b"-0", b'"200"', b"200",
           b"95", b"-181", b"1.5e1", b"\xd9\xa1", b"true", b"null", b"0x10", b"+1", b".5", b"5.",
           b"1e-400", b"9" * 400]
#: Fragments that tend to break readers: quotes, separators, odd numbers, bad UTF-8, JSON syntax.
TOKENS = [b'"', b",", b"\n", b"\r", b"\r\n", b"\x00", b"\xff", b"\xc3", b"\xef\xbb\xbf", b" ",
          b"1_0", b"1e308", b"-1e300", b"-1e999", b"200", b"95", b"NaN", b"inf", b"-0", b"\xd9\xa1",
          b'"200"', b"true", b"null", b"{", b"}", b"[", b"]", b":", b'"row": 1, ',
          b"query,satellite,lat,lon\n", b'"Pred_GPS": [1, 2], ', b"9" * 5000, b"x" * 140_000]

SHORT_TOKENS = [t for t in TOKENS if len(t) < 100]


def _latlon(truth):
    return geo.pixel_to_latlon(truth.label_row, truth.label_col, *truth.corners(),
                               truth.height, truth.width)


def _csv(truth, latlon=False):
    a, b = _latlon(truth) if latlon else (truth.label_row, truth.label_col)
    head = "query,satellite,lat,lon" if latlon else "query,satellite,row,col"
    rows = [f"{q},{s},{x!r},{y!r}" for (q, s), x, y in zip(truth.keys, a.tolist(), b.tolist())]
    return ("\n".join([head] + rows) + "\n").encode()


def _jsonl(truth):
    return "".join(json.dumps({"query": q, "satellite": s, "row": r, "col": c}) + "\n"
                   for (q, s), r, c in zip(truth.keys, truth.label_row.tolist(),
                                           truth.label_col.tolist())).encode()


def _authors(truth, batch_size):
    lat, lon = _latlon(truth)
    keys = list(truth.keys)
    items = []
    for start in range(0, len(keys), batch_size):
        batch = keys[start:start + batch_size]
        uav = [f"/d/test/{q}/UAV/0.JPG" for q, _ in batch]
        sat = [f"/d/test/{q}/Satellite/{s}" for q, s in batch]
        items += [{"GT_GPS": [0.0, 0.0], "Pred_GPS": [lon[i], lat[i]], "UAV_filename": uav,
                   "Satellite_filename": sat, "mapsize": 700.0}
                  for i in range(start, start + len(batch))]
    return json.dumps(items, indent=4).encode()


@pytest.fixture(scope="module")
def valid_files(small_truth):
    """(file name, bytes) of one valid submission per format."""
    return {"csv": ("p.csv", _csv(small_truth)), "csv-latlon": ("p.csv", _csv(small_truth, True)),
            "jsonl": ("p.jsonl", _jsonl(small_truth)),
            "authors-paths": ("GPS_pred_gt.json", _authors(small_truth, 1)),
            "authors-batches": ("GPS_pred_gt.json", _authors(small_truth, 8))}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


_byte_mutation = st.tuples(
    st.sampled_from(["insert", "delete", "replace", "duplicate-line", "drop-line", "truncate"]),
    st.floats(0, 1), st.integers(1, 64),
    st.one_of(st.sampled_from(TOKENS), st.binary(min_size=1, max_size=8)))
_number_mutation = st.tuples(
    st.just("replace-number"), st.floats(0, 1), st.just(0),
    st.one_of(st.sampled_from(NUMBERS), st.floats().map(lambda x: repr(x).encode())))
_mutation = st.one_of(_byte_mutation, _number_mutation)


def _mutate(data: bytes, mutations) -> bytes:
    for kind, where, length, payload in mutations:
        at = int(where * len(data))
        if kind == "insert":
            data = data[:at] + payload + data[at:]
        elif kind == "delete":
            data = data[:at] + data[at + length:]
        elif kind == "replace":
            data = data[:at] + payload + data[at + len(payload):]
        elif kind == "truncate":
            data = data[:at]
        elif kind == "replace-number":
            numbers = list(NUMBER.finditer(data))
            if numbers:
                m = numbers[min(int(where * len(numbers)), len(numbers) - 1)]
                data = data[:m.start()] + payload + data[m.end():]
        else:
            lines = data.split(b"\n")
            i = min(int(where * len(lines)), len(lines) - 1)
            lines[i:i + 1] = [lines[i]] * 2 if kind == "duplicate-line" else []
            data = b"\n".join(lines)
    return data


def _read_and_align(path, truth, allow_missing):
    """The reader and the alignment, as `ul14 score` runs them; checks whichever outcome."""
    try:
        raw = read_predictions(path, max_rows=len(truth))
        aligned = align(raw, truth, PROTOCOLS["ul14"], allow_missing=allow_missing)
    except SubmissionError as exc:
        assert exc.problems
        for problem in exc.problems:
            assert problem.startswith(f"{path}: "), problem
            rest = problem[len(f"{path}: "):]
            assert NAMES_ITS_PLACE.match(rest) or WHOLE_FILE.match(rest), problem
        return None
    results = evaluate(truth, aligned, PROTOCOLS["ul14"])
    assert np.all((results.rds >= 0) & (results.rds <= 1))
    assert np.all(np.isfinite(results.error_m[aligned.covered]))
    return results


@pytest.mark.filterwarnings("error")
@settings(max_examples=200, deadline=None)
@given(fmt=st.sampled_from(["csv", "csv-latlon", "jsonl", "authors-paths", "authors-batches"]),
       mutations=st.lists(_mutation, min_size=1, max_size=4), allow_missing=st.booleans())
def test_mutated_valid_files_never_crash(valid_files, workdir, small_truth, fmt, mutations,
                                         allow_missing):
    name, data = valid_files[fmt]
    path = workdir / name
    path.write_bytes(_mutate(data, mutations))
    _read_and_align(path, small_truth, allow_missing)


@pytest.mark.filterwarnings("error")
@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(["p.csv", "p.jsonl", "GPS_pred_gt.json"]),
       data=st.one_of(st.binary(max_size=400),
                      st.lists(st.sampled_from(SHORT_TOKENS), max_size=30).map(b"".join)))
def test_random_bytes_never_crash(workdir, small_truth, name, data):
    path = workdir / name
    path.write_bytes(data)
    _read_and_align(path, small_truth, allow_missing=True)


@pytest.mark.filterwarnings("error")
@settings(max_examples=200, deadline=None)
@given(fmt=st.sampled_from(["csv", "csv-latlon", "jsonl", "authors-paths", "authors-batches"]),
       mutations=st.lists(_number_mutation, min_size=1, max_size=3))
def test_replaced_numbers_never_crash(valid_files, workdir, small_truth, fmt, mutations):
    """Only values change, so the rest of the file stays valid and each odd number is judged."""
    name, data = valid_files[fmt]
    path = workdir / name
    path.write_bytes(_mutate(data, mutations))
    _read_and_align(path, small_truth, allow_missing=False)


def test_unmutated_files_score(valid_files, workdir, small_truth):
    """The fuzz starts from files that are valid, so a mutation is what makes each one fail."""
    for fmt, (name, data) in valid_files.items():
        path = workdir / name
        path.write_bytes(data)
        assert _read_and_align(path, small_truth, allow_missing=False) is not None, fmt


@settings(max_examples=15, deadline=None)
@given(fmt=st.sampled_from(["csv", "jsonl", "authors-batches"]),
       mutations=st.lists(_mutation, min_size=1, max_size=3))
def test_score_command_exits_0_or_2(valid_files, workdir, small_split_dir, fmt, mutations):
    name, data = valid_files[fmt]
    path = workdir / f"cli-{name}"
    path.write_bytes(_mutate(data, mutations))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["score", "--data", str(small_split_dir), "--pred", str(path),
                     "--allow-missing"])
    if code == 0:
        assert "RDS" in out.getvalue() or "rds" in out.getvalue().lower()
    else:
        assert code == 2
        message = err.getvalue()
        assert message.startswith("ul14 score: invalid submission: ")
        assert "Traceback" not in message
        assert re.search(r"(line|item) \d+: |holds no|no prediction for query|expected the authors",
                         message), message
