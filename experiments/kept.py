"""What the measuring scripts of experiments/ share: printing a table and keeping it."""
from __future__ import annotations

import json
from pathlib import Path


def report(table: dict, text: str, out: Path | None) -> None:
    """Print the Markdown ``text``; with ``out``, keep ``table`` as out/results.json and the text
    as out/summary.md (each written whole or not at all)."""
    print(text)
    if out:
        from ul14tools import atomic

        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "results.json", json.dumps(table, indent=2) + "\n")
        atomic.write_text(out / "summary.md", text)
        print(f"wrote {out}/results.json and summary.md")
