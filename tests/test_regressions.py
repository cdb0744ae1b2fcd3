"""Leaderboard render: foreign assets survive, a failure keeps the old page. (Moves to the
leaderboard tests once they are regrouped; every other former regression test lives with its
subject now.)"""
import pytest

from ul14tools.cli import main
from ul14tools.layout import read_test_split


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
