"""Regression tests for defects found in review: each failed before its fix."""
import json
import shutil

import numpy as np
import pytest

from ul14tools.build import BuildOptions, build_split
from ul14tools.cli import main
from ul14tools.errors import ProblemsError
from ul14tools.layout import natural_key, read_test_split
from ul14tools.sources.orthophoto import Orthophoto, write_tiled_tiff
from ul14tools.sources.positions import read_positions_csv


def _opts(kind="test", **kw):
    base = dict(kind=kind, places=("*",), seed=3, map_sizes=(100, 160), out_size=48, train_window=64)
    base.update(kw)
    return BuildOptions(**base)


def test_names_equal_as_numbers_still_sort_deterministically():
    assert natural_key("1.jpg") != natural_key("01.jpg")
    names = ["10.jpg", "01.jpg", "2.jpg", "1.jpg", "a1.jpg", "1.5.jpg"]
    assert sorted(names, key=natural_key) == sorted(reversed(names), key=natural_key)
    assert sorted(["A_80_10", "A_80_2", "A_100_1"], key=natural_key) == ["A_80_2", "A_80_10", "A_100_1"]


def test_huge_integers_are_reported_not_raised(small_split_dir, small_truth, tmp_path, capsys):
    lines = [json.dumps({"query": q, "satellite": s, "row": 1.0, "col": 1.0}) for q, s in small_truth.keys]
    lines[2] = lines[2].replace('"row": 1.0', '"row": ' + "9" * 400)
    pred = tmp_path / "p.jsonl"
    pred.write_text("\n".join(lines) + "\n")
    assert main(["score", "--data", str(small_split_dir), "--pred", str(pred)]) == 2
    assert "line 3: column 'row'" in capsys.readouterr().err


def test_output_that_is_a_folder_is_refused_before_anything_is_written(small_split_dir, oracle_csv, tmp_path, capsys):
    (tmp_path / "plot.png").mkdir()
    code = main(["score", "--data", str(small_split_dir), "--pred", str(oracle_csv), "--json", str(tmp_path / "r.json"),
                 "--plot", str(tmp_path / "plot.png")])
    assert code == 2 and "is a folder" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def test_positions_csv_line_numbers_count_blank_lines(tmp_path):
    path = tmp_path / "pos.csv"
    path.write_text("image,lat,lon\n\na.jpg,30,120\n\nb.jpg,x,120\n")
    problems = []
    read_positions_csv(path, problems)
    assert problems and problems[0].startswith(f"{path}: line 5:")


def test_grey_alpha_orthophoto_builds(tiny_sources, tmp_path):
    src, info = tiny_sources
    grey = tmp_path / "src"
    shutil.copytree(src, grey)
    for year in (2019, 2022):
        rgb = info["orthos"][("Alpha", year)]
        g = rgb.mean(axis=2).astype(np.uint8)
        write_tiled_tiff(grey / "satellite" / str(year) / "Alpha.tif", np.dstack([g, np.full_like(g, 255)]))
    result = build_split(grey, tmp_path / "out", _opts(places=("Alpha",)), show_progress=False)
    assert result.complete and not result.problems


def test_unreadable_orthophoto_skips_its_queries_and_the_build_goes_on(tiny_sources, tmp_path, monkeypatch):
    src, _ = tiny_sources
    original = Orthophoto.read_strip

    def broken(self, *a):
        if self.place == "Bravo":
            raise OSError("tile 3 is corrupt")
        return original(self, *a)

    monkeypatch.setattr(Orthophoto, "read_strip", broken)
    result = build_split(src, tmp_path, _opts(year=2019), show_progress=False)
    assert result.built == 4 and len(result.problems) == 1
    assert "Bravo.tif: tile 3 is corrupt; skipped queries: Bravo_80_0, Bravo_80_1, Bravo_90_0, Bravo_90_1" \
        in result.problems[0]
    assert result.complete  # settled: the manifest covers what could be built
    assert len(read_test_split(tmp_path / "test").queries) == 4
    assert not any((tmp_path / "test" / ".partial").glob("*"))
    report = json.loads((tmp_path / "test" / "build-report.json").read_text())
    assert report["skipped"] == 1


def test_a_query_skipped_while_building_does_not_block_the_manifest(tiny_sources, tmp_path):
    src, _ = tiny_sources
    broken = tmp_path / "src"
    shutil.copytree(src, broken)
    uav = broken / "uav" / "Alpha" / "80" / "0.JPG"
    data = uav.read_bytes()
    uav.write_bytes(data[: len(data) // 3])  # EXIF readable, pixels not
    result = build_split(broken, tmp_path / "out", _opts(), show_progress=False)
    assert any("Alpha/80/0.JPG" in p for p in result.problems)
    assert result.complete and (tmp_path / "out" / "test" / "manifest.json").is_file()


def test_train_and_test_may_not_share_places(tiny_sources, tmp_path):
    src, _ = tiny_sources
    build_split(src, tmp_path, _opts("train", places=("Alpha",)), show_progress=False)
    with pytest.raises(ProblemsError, match="already holds place\\(s\\) Alpha"):
        build_split(src, tmp_path, _opts(places=("Alpha", "Bravo")), show_progress=False)
    build_split(src, tmp_path, _opts(places=("Bravo",)), show_progress=False)


def test_damaged_build_record_names_its_file(tiny_sources, tmp_path):
    src, _ = tiny_sources
    (tmp_path / "test").mkdir()
    (tmp_path / "test" / "build.json").write_text("{broken")
    with pytest.raises(ProblemsError, match="build.json: unreadable build record"):
        build_split(src, tmp_path, _opts(), show_progress=False)


def test_render_never_deletes_foreign_assets_and_a_failure_keeps_the_old_page(results_board, tmp_path):
    board = results_board
    out = tmp_path / "site"
    (out / "assets").mkdir(parents=True)
    (out / "assets" / "logo.svg").write_text("<svg/>")
    assert main(["leaderboard", "render", "--board", str(board), "--out", str(out)]) == 2
    assert (out / "assets" / "logo.svg").is_file()
    assert main(["leaderboard", "render", "--board", str(board)]) == 0
    before = (board / "index.html").read_text()
    broken = next((board / "entries").glob("*.json"))
    broken.write_text("{")
    assert main(["leaderboard", "render", "--board", str(board)]) == 2
    assert (board / "index.html").read_text() == before
    for src in ("reported-ma.png",):
        assert (board / "assets" / src).is_file()


@pytest.fixture
def results_board(small_split_dir, small_truth, tmp_path):
    from ul14tools.fixtures import write_predictions_csv
    pred = tmp_path / "p.csv"
    write_predictions_csv(pred, read_test_split(small_split_dir), small_truth.label_row, small_truth.label_col)
    res = tmp_path / "r.json"
    main(["score", "--data", str(small_split_dir), "--pred", str(pred), "--json", str(res)])
    board = tmp_path / "board"
    main(["leaderboard", "add", str(res), "--method", "Oracle", "--board", str(board)])
    return board
