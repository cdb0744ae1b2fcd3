"""Leaderboard: validation and refusals, rendering parsed back, MCAP export read back, browser."""
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from ul14tools.cli import main
from ul14tools.fixtures import write_predictions_csv
from ul14tools.layout import read_test_split


@pytest.fixture
def results(small_split_dir, small_truth, tmp_path):
    """Result JSONs of two methods on the small fixture split, and their predictions."""
    split = read_test_split(small_split_dir)
    out = {}
    for name, shift in (("good", 1.0), ("poor", 9.0)):
        pred = tmp_path / f"{name}.csv"
        write_predictions_csv(pred, split, (small_truth.label_row + shift).clip(0, 63), small_truth.label_col)
        res = tmp_path / f"{name}.json"
        assert main(["score", "--data", str(small_split_dir), "--pred", str(pred), "--json", str(res)]) == 0
        out[name] = (res, pred)
    return out


@pytest.fixture
def board_with_two(results, tmp_path):
    """A board holding Good and Poor on the small split."""
    board = tmp_path / "board"
    assert main(["leaderboard", "add", str(results["good"][0]), "--method", "Good", "--board", str(board)]) == 0
    assert main(["leaderboard", "add", str(results["poor"][0]), "--method", "Poor", "--board", str(board),
                 "--url", "http://x"]) == 0
    return board


@pytest.fixture
def other_result(make_split, tmp_path, capsys):
    """A result JSON scored on a second split, so on another data set."""
    other = make_split(seed=3)
    pred = tmp_path / "o.csv"
    write_predictions_csv(pred, other, [v.label_row for q in other.queries for v in q.views],
                          [v.label_col for q in other.queries for v in q.views])
    res = tmp_path / "o.json"
    assert main(["score", "--data", str(other.root), "--pred", str(pred), "--json", str(res)]) == 0
    capsys.readouterr()
    return res


def _entries(board):
    return sorted((board / "entries").glob("*.json"))


def test_add_stores_the_result_unchanged(board_with_two, results):
    entries = [json.loads(p.read_text()) for p in _entries(board_with_two)]
    good = next(e for e in entries if e["method"] == "Good")
    assert len(entries) == 2 and good["result"] == json.loads(results["good"][0].read_text())
    assert next(e for e in entries if e["method"] == "Poor")["url"] == "http://x"


def test_add_refuses_a_second_result_of_the_same_method(board_with_two, results, capsys):
    capsys.readouterr()
    assert main(["leaderboard", "add", str(results["good"][0]), "--method", "Good",
                 "--board", str(board_with_two)]) == 2
    assert "already has a ul14 result on this data set" in capsys.readouterr().err
    assert len(_entries(board_with_two)) == 2


def test_add_refuses_a_data_set_the_board_does_not_hold(board_with_two, other_result, capsys):
    assert main(["leaderboard", "add", str(other_result), "--method", "Good",
                 "--board", str(board_with_two)]) == 2
    assert "which this board does not hold" in capsys.readouterr().err
    assert len(_entries(board_with_two)) == 2


def test_new_dataset_opens_a_section(board_with_two, other_result):
    assert main(["leaderboard", "add", str(other_result), "--method", "Good", "--board", str(board_with_two),
                 "--new-dataset", "second"]) == 0
    names = [d["name"] for d in json.loads((board_with_two / "board.json").read_text())["datasets"].values()]
    assert len(_entries(board_with_two)) == 3 and "second" in names


@pytest.mark.parametrize("change, message", [
    (lambda d: d.__setitem__("protocol", "mine"), "protocol must be one of"),
    (lambda d: d["dataset"].__setitem__("fingerprint", "abc"), "dataset.fingerprint must be"),
    (lambda d: d["overall"].__setitem__("rds", 65.3), "overall.rds: must be a fraction"),
    (lambda d: d.pop("by_map_size"), "missing 'by_map_size'"),
    (lambda d: d.__setitem__("format", "x"), "format must be"),
], ids=["unknown-protocol", "bad-fingerprint", "rds-in-percent", "no-map-sizes", "wrong-format"])
def test_add_refuses_a_broken_result(board_with_two, results, tmp_path, capsys, change, message):
    broken = json.loads(results["good"][0].read_text())
    change(broken)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(broken))
    capsys.readouterr()
    assert main(["leaderboard", "add", str(path), "--method", "B", "--board", str(board_with_two)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err
    assert len(_entries(board_with_two)) == 2


class _Tables(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.images, self._cell = [], [], None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self.tables.append({"class": attrs.get("class"), "rows": []})
        elif tag == "tr":
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = ""
        elif tag == "img":
            self.images.append(attrs["src"])

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1]["rows"][-1].append(self._cell)
            self._cell = None


@pytest.fixture
def rendered(results, small_split_dir, tmp_path):
    board = tmp_path / "board"
    example = tmp_path / "ex.png"
    assert main(["overlay", "--data", str(small_split_dir), "--pred", str(results["good"][1]),
                 "--out", str(example)]) == 0
    main(["leaderboard", "add", str(results["poor"][0]), "--method", "Poor", "--board", str(board)])
    main(["leaderboard", "add", str(results["good"][0]), "--method", "Good", "--board", str(board),
          "--example", str(example)])
    assert main(["leaderboard", "render", "--board", str(board)]) == 0
    return board


def test_render_parsed_back(rendered, results):
    board = rendered
    page = _Tables()
    page.feed((board / "index.html").read_text())
    entries = next(t for t in page.tables if t["class"] == "entries")
    header, *rows = entries["rows"]
    assert header[:3] == ["method", "protocol", "RDS"]
    good = json.loads(results["good"][0].read_text())["overall"]
    assert [r[0] for r in rows] == ["Good", "Poor"]  # sorted by RDS
    assert float(rows[0][2]) == pytest.approx(100 * good["rds"], abs=0.005)
    assert float(rows[0][header.index("MA@10")]) == pytest.approx(100 * good["ma"]["10"], abs=0.005)
    scales = next(t for t in page.tables if t["class"] == "scales")
    assert scales["rows"][0][2:] == [str(m) for m in range(700, 1900, 100)]
    reported = next(t for t in page.tables if t["class"] == "reported")
    assert ["WAMF-FPI", "Tables 2, 5, 6", "65.33", "12.50"] == reported["rows"][2][:4]
    for src in page.images:
        assert not re.match(r"^[a-z]+://", src) and (board / src).is_file()  # local files only
    good_entry = next(p for p in (board / "entries").glob("*.json") if json.loads(p.read_text())["method"] == "Good")
    assert f"assets/section0-example-{good_entry.stem}.png" in page.images
    md = (board / "README.md").read_text()
    assert "| Good | ul14 |" in md and "## Reported on UL14 (not reproduced here)" in md
    assert "| WAMF-FPI | Tables 2, 5, 6 | 65.33 | 12.50 | 26.99 | 52.63 | 69.73 | 73.11 | 75.12 | 77.24 |" in md


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_browser_opens_the_page(rendered, tmp_path):
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium for the browser test")
        pytest.skip("chromium is not installed here (.ci/run installs it)")
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000"]
    url = (rendered / "index.html").resolve().as_uri()
    dom = subprocess.run(flags + ["--dump-dom", url], capture_output=True, text=True, timeout=120).stdout
    body = re.search(r"<body[^>]*>", dom).group(0)
    images = int(re.search(r'data-images="(\d+)"', body).group(1))
    loaded = int(re.search(r'data-images-loaded="(\d+)"', body).group(1))
    assert images >= 4 and loaded == images  # every plot and example loaded from disk
    page = _Tables()
    page.feed(dom)
    assert [r[0] for r in next(t for t in page.tables if t["class"] == "entries")["rows"][1:]] == ["Good", "Poor"]
    shot = Path(os.environ.get("UL14_SCREENSHOT_DIR", tmp_path)) / "leaderboard.png"
    subprocess.run(flags + ["--window-size=1300,2000", f"--screenshot={shot}", url],
                   capture_output=True, timeout=120)
    assert shot.is_file() and shot.stat().st_size > 10_000


def test_mcap_export_read_back(results, small_split_dir, small_truth, tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "run.mcap"
    assert main(["export", "mcap", "--pred", str(results["good"][1]), "--data", str(small_split_dir),
                 "--out", str(out)]) == 0
    split = read_test_split(small_split_dir)
    with open(out, "rb") as f:
        messages = [(c.topic, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()]
    truth = [m for t, m in messages if t == "/groundtruth/fix"]
    assert [(m["frame_id"], m["latitude"], m["longitude"]) for m in truth] == \
        [(q.name, q.lat, q.lon) for q in split.queries]
    frames = [m for t, m in messages if t == "/uav/camera/image"]
    assert len(frames) == len(split.queries) and frames[0]["format"] == "jpeg"
    preds = [m for t, m in messages if t.startswith("/prediction/")]
    assert len(preds) == len(small_truth)
    # a prediction one pixel below the label lies about one pixel's metres from the UAV
    first = next(m for t, m in messages if t == "/prediction/0")
    q = split.queries[0]
    from ul14tools.geo import haversine_m
    d = haversine_m(q.lat, q.lon, first["latitude"], first["longitude"])
    assert d == pytest.approx(q.views[0].map_size * 0.26 / 64, rel=0.02)
