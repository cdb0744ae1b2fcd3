"""Training-free methods on a small synthetic split: correctness of the matchers and margins."""
import json
import math

import cv2
import numpy as np
import pytest

from ul14tools.baselines.matching import NccMatcher, SiftMatcher, footprint_px
from ul14tools.baselines.predict import predict_split
from ul14tools.builder import BuildOptions, build_split
from ul14tools.cli import main
from ul14tools.scoring.api import score_files
from ul14tools.synth.tree import SynthSpec, write_synth_sources


@pytest.fixture(scope="module")
def synth_split(tmp_path_factory):
    root = tmp_path_factory.mktemp("bl")
    write_synth_sources(root / "src", seed=11, spec=SynthSpec(places=1, queries=2, world_px=1600, uav_size=256))
    result = build_split(root / "src", root / "data", BuildOptions(kind="test", places=("*",), seed=4,
                                                                  map_sizes=(700, 1000, 1300)),
                         show_progress=False)
    return result.split_dir


def test_footprint_scale():
    # 80 m at 60 degrees: 2 * 80 * tan(30 deg) = 92.4 m; at 0.5 m per pixel that is 184.8 px.
    assert footprint_px(80, 60, 0.5) == pytest.approx(2 * 80 * math.tan(math.radians(30)) / 0.5)


def test_ncc_finds_a_pasted_patch():
    rng = np.random.default_rng(0)
    view = cv2.GaussianBlur(rng.integers(0, 256, (300, 300), dtype=np.uint8), (0, 0), 2)
    centre_r, centre_c, side = 180, 90, 92  # the true centre, as an edge position: pixels 134..225
    patch = view[centre_r - side // 2:centre_r + side // 2, centre_c - side // 2:centre_c + side // 2]
    uav = cv2.resize(np.rot90(patch).copy(), (256, 256), interpolation=cv2.INTER_CUBIC)  # turned 90 deg
    m_per_px = 2 * 80 * math.tan(math.radians(30)) / side
    p = NccMatcher().predict(uav, view, m_per_px, 80.0)
    assert abs(p.row - centre_r) <= 2 and abs(p.col - centre_c) <= 2


def test_sift_finds_a_pasted_patch_and_falls_back_on_noise():
    rng = np.random.default_rng(1)
    view = cv2.GaussianBlur(rng.integers(0, 256, (400, 400), dtype=np.uint8), (0, 0), 1.5)
    centre_r, centre_c, side = 150, 250, 120
    patch = view[centre_r - side // 2:centre_r + side // 2, centre_c - side // 2:centre_c + side // 2]
    uav = cv2.resize(patch, (256, 256), interpolation=cv2.INTER_CUBIC)
    m_per_px = 2 * 80 * math.tan(math.radians(30)) / side
    p = SiftMatcher().predict(uav, view, m_per_px, 80.0)
    assert not p.fallback and abs(p.row - centre_r) <= 2 and abs(p.col - centre_c) <= 2
    flat = np.full((400, 400), 128, np.uint8)
    assert SiftMatcher().predict(uav, flat, m_per_px, 80.0).fallback


def test_methods_beat_the_floors_on_synthetic_data(synth_split, tmp_path):
    rds = {}
    for method in ("center", "random", "ncc", "sift"):
        pred = tmp_path / f"{method}.csv"
        result = predict_split(synth_split, method, pred, show_progress=False)
        assert result.pairs == 18
        rds[method] = score_files(synth_split, pred, out=None).overall.rds
        meta = json.loads(pred.with_name(pred.name + ".meta.json").read_text())
        assert meta["method"] == method and meta["fallbacks"] == result.fallbacks
    floor = max(rds["center"], rds["random"])
    # Measured margins (see docs/benchmarks.md for the demo's figures), not assumed ones.
    assert rds["ncc"] > floor + 10, rds  # RDS x 100: ten points above the floor
    assert rds["sift"] > floor + 10, rds


def test_workers_give_the_same_predictions(synth_split, tmp_path):
    one = tmp_path / "one.csv"
    two = tmp_path / "two.csv"
    predict_split(synth_split, "ncc", one, show_progress=False)
    predict_split(synth_split, "ncc", two, workers=2, show_progress=False)
    assert one.read_text() == two.read_text()


def test_random_is_seeded(synth_split, tmp_path, capsys):
    a, b, c = (tmp_path / f"{k}.csv" for k in "abc")
    for path, seed in ((a, "1"), (b, "1"), (c, "2")):
        assert main(["predict", "--method", "random", "--data", str(synth_split), "--out", str(path),
                     "--seed", seed, "--no-progress"]) == 0
    assert a.read_text() == b.read_text() != c.read_text()
    assert f"wrote {c}: 18 predictions" in capsys.readouterr().out


def test_the_meta_file_names_the_split_as_the_caller_says(small_split_dir, tmp_path):
    # ul14 demo predicts in a staging folder renamed into place afterwards: it names the split
    # as it will be found then (relative to the demo folder), not the staging path
    pred = tmp_path / "center.csv"
    predict_split(small_split_dir, "center", pred, show_progress=False)
    meta = pred.with_name(pred.name + ".meta.json")
    assert json.loads(meta.read_text())["data"] == str(small_split_dir)  # as given, by default
    predict_split(small_split_dir, "center", pred, show_progress=False, overwrite=True, data_name="data/test")
    assert json.loads(meta.read_text())["data"] == "data/test"
