"""Every Python example of docs/api.md runs, in order, as one script in an empty folder."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def test_the_api_page_has_examples_of_everything_it_promises():
    text = "\n".join(blocks())
    for call in ("read_test_split", "score_files", "compare_files", "predict_checkpoint",
                 "UL14TrainDataset", "UL14TestDataset", "Report.from_json"):
        assert call in text, call


def test_every_example_runs(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torch")
    pytest.importorskip("timm")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for k, code in enumerate(blocks()):
        exec(compile(code, f"{DOC.name} example {k + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "queries," in out and "['fpi', 'wamf-fpi']" in out
