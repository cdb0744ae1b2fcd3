"""What the measuring scripts of experiments/ share: printing a table and keeping it."""
from __future__ import annotations

import json
from pathlib import Path


def report(table: dict, text: str, out: Path | None, inputs=()) -> None:
    """Print the Markdown ``text``; with ``out``, keep ``table`` as out/results.json and the text
    as out/summary.md (each written whole or not at all). An ``out`` that is, or lies inside, one
    of ``inputs`` (a kept run, whose own results.json it would replace) is refused."""
    print(text)
    if out:
        from ul14tools import atomic
        from ul14tools.outputs import Output, OutputRefused, check_outputs

        try:  # the scripts replace their own earlier outputs: overwrite, but never into an input
            check_outputs([Output(out / name) for name in ("results.json", "summary.md")], inputs=inputs,
                          overwrite=True)
        except OutputRefused as e:
            raise SystemExit(f"FAILED: {e}") from None
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "results.json", json.dumps(table, indent=2) + "\n")
        atomic.write_text(out / "summary.md", text)
        print(f"wrote {out}/results.json and summary.md")
