"""Every shell command shown in README.md and docs/*.md, checked so that the docs cannot drift.

Each command of a ``sh``/``bash`` block is one of:
- run, in the block's order, in a sandbox holding a tiny synthetic world (``src``, ``SRC``) and
  the splits and prediction files the docs assume (``UL14/train``, ``UL14/test``, ``preds.csv``
  ...), and must exit 0;
- or, where it cannot run here in a few seconds (it trains, downloads, needs a cluster or a
  file only the reader has), listed in ``NOT_RUN`` with the reason; then its words are still
  parsed by the real ``ul14`` parser (a renamed flag or subcommand fails), its make target must
  exist, its script must exist and accept its flags.
A command that is neither run successfully nor listed fails the test: a new doc command is
either runnable or named here with its reason.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ul14tools.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BIN = Path(sys.executable).parent
FENCE = re.compile(r"^```(sh|bash)\n(.*?)^```", re.S | re.M)

# (regex on the command line, reason): commands shown but not run here.
NOT_RUN = [
    (r"^make (demo|test|models|env|env-all)\b", "set-up commands: CI runs make test (which installs the models extra); test_wheel runs the demo"),
    (r"^ul14 synth src --seed 0\b", "the full-size world takes half a minute; the sandbox holds a small one"),
    (r"\btrain\b.*--model", "trains a model (minutes)"),
    (r"--pretrained|timm\.create_model", "downloads or needs downloaded weights"),
    (r"^ul14 experiment run", "runs a whole plan (minutes to days)"),
    (r"--checkpoint", "needs a trained checkpoint"),
    (r"GPS_pred_gt\.json", "needs the authors' test_meter.py output"),
    (r"/shared/", "a cluster's shared file system (SLURM example)"),
    (r"^ul14 models summary", "builds both models (needs the models extra; tests/test_models.py checks it)"),
    (r"\[--", "usage synopsis: its options are checked against the parser"),
    (r"^(\.venv/bin/)?python benchmarks/", "a benchmark (minutes); its flags are checked by --help"),
    (r"--experiment runs/", "needs the results of a whole plan"),
    (r"--heatmaps", "needs the heat maps of a trained model's predict"),
    (r"^ul14 submit\b|^ul14 serve (run|export|reveal|archive)\b", "needs a running scoring server (and, to archive, scored submissions: tests/test_serve_archive.py)"),
    (r"^ul14 serve init \S+ --from\b", "needs the dump of an export (tests/test_serve_store.py makes and imports them)"),
    (r"^curl\b", "the scoring server's API (tests/test_serve_web.py drives it over HTTP)"),
    (r"--db postgresql://", "a PostgreSQL server of the reader's (tests/test_serve_store.py runs one)"),
    (r"^ul14 serve worker SITE\s*(#|$)", "keeps scoring until stopped (worker --once runs here)"),
    (r"^ul14 serve worker SITE --workers", "keeps scoring until stopped (tests/test_serve_workers.py runs it)"),
    (r"^pip install|^\.venv/bin/pip install", "installs packages"),
    (r"\bSURVEY\b", "the reader's own survey (DJI photos with XMP; tests/test_real_survey.py builds one)"),
    (r"^gdalwarp\b", "GDAL, on the reader's own orthophoto"),
    (r"^ul14 build \w+ (UAV_VisLoc_dataset|AerialVL|DenseUAV)/", "a public data set the reader downloaded (tests/test_layouts.py builds a tiny copy of each layout)"),
]

# values for the shell variables of examples (SLURM's)
SHELL_VARS = {"SLURM_CPUS_PER_TASK": "4", "SLURM_ARRAY_TASK_ID": "1"}


def _commands(text: str):
    """(line number, command line) of every command in the shell blocks of ``text``."""
    for block in FENCE.finditer(text):
        if block.group(2).startswith("#!"):
            continue  # a job script for a cluster: see _script_commands
        first = text[:block.start()].count("\n") + 2
        pending, start = "", None
        for k, line in enumerate(block.group(2).splitlines()):
            if not pending and (not line.strip() or line.lstrip().startswith("#")):
                continue
            if start is None:
                start = first + k
            pending += line.rstrip()
            if pending.endswith("\\"):
                pending = pending[:-1] + " "
                continue
            yield start, _expand(pending.strip())
            pending, start = "", None


def _script_commands(text: str):
    """(line number, command) of the ul14 commands inside job scripts (blocks starting with
    ``#!``): never run here, but parsed."""
    for block in FENCE.finditer(text):
        if block.group(2).startswith("#!"):
            first = text[:block.start()].count("\n") + 2
            body = block.group(2).replace("\\\n", " ")
            for k, line in enumerate(body.splitlines()):
                words = line.split()
                if words and (words[0] == "ul14" or words[0].endswith("/ul14")):
                    yield first + k, _expand(line.strip())


def _expand(line: str) -> str:
    for name, value in SHELL_VARS.items():
        line = line.replace(f'"${name}"', value).replace(f"${{{name}}}", value).replace(f"${name}", value)
    return line


def _normal(line: str) -> str:
    """The command as the tables above spell it: ``.venv/bin/ul14`` as ``ul14``, no comment."""
    words = shlex.split(line, comments=True)
    if words and words[0].endswith("/ul14"):
        words[0] = "ul14"
    return shlex.join(words)


def _not_run(line: str) -> str | None:
    for pattern, reason in NOT_RUN:
        if re.search(pattern, line):
            return reason
    return None


def _all_commands():
    for doc in DOCS:
        for lineno, line in _commands(doc.read_text(encoding="utf-8")):
            yield doc, lineno, line


def _check_words(line: str) -> None:
    """The command exists and takes these words (without running it)."""
    synopsis = "[--" in line
    words = shlex.split(line, comments=True)
    if words[0].endswith("/ul14") or words[0] == "ul14":
        args = words[1:]
        if synopsis:  # ul14 score ... [--protocol a|b] [--thresholds ...]: every option must exist
            flags = set(re.findall(r"\[(--[a-z-]+)", line))
            plain = shlex.split(re.sub(r"\[[^\]]*\]", " ", line), comments=True)[1:]
            parser = _subparser(plain)
            known = {s for a in parser._actions for s in a.option_strings}
            assert flags <= known, f"options not taken by ul14 {plain[0]}: {sorted(flags - known)}"
            return
        command = next(w for w in args if not w.startswith("-"))
        try:
            build_parser([command]).parse_args(args)
        except SystemExit as exc:
            raise AssertionError(f"the ul14 parser refuses: {line}") from exc
    elif words[0] == "make":
        makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
        for target in words[1:]:
            assert re.search(rf"^{re.escape(target)}\s*:", makefile, re.M) or \
                re.search(rf"^\.PHONY:.*\b{re.escape(target)}\b", makefile, re.M), f"no make target {target}"
    elif "python" in words[0] and len(words) > 1 and words[1].endswith(".py"):
        script = ROOT / words[1]
        assert script.is_file(), f"no script {words[1]}"
        out = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
        assert out.returncode == 0, out.stderr
        for flag in re.findall(r"(--[a-z][a-z-]*)", line):
            assert flag in out.stdout, f"{words[1]} does not take {flag}"


def _subparser(words):
    import argparse

    parser = build_parser([words[0]])
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices[words[0]]
            for w in words[1:]:  # a group command: ul14 leaderboard add ...
                for a in sub._actions:
                    if isinstance(a, argparse._SubParsersAction) and w in a.choices:
                        sub = a.choices[w]
            return sub
    raise AssertionError(f"no ul14 {words[0]}")


def test_every_doc_command_is_found():
    """The scan itself finds the commands it is meant to check (a broken regex finds none)."""
    found = [_normal(line) for _, _, line in _all_commands()]
    assert any(c.startswith("ul14 score --data UL14/test") for c in found)
    assert any(c.startswith("ul14 build test") for c in found)
    assert len(found) > 30


@pytest.mark.parametrize("doc,lineno,line", [pytest.param(d, n, c, id=f"{d.name}:{n}")
                                             for d, n, c in _all_commands() if _not_run(_normal(c))])
def test_commands_not_run_still_parse(doc, lineno, line):
    _check_words(line)


@pytest.mark.parametrize("doc,lineno,line", [
    pytest.param(d, n, c, id=f"{d.name}:{n}") for d in DOCS
    for n, c in _script_commands(d.read_text(encoding="utf-8"))])
def test_commands_of_job_scripts_parse(doc, lineno, line):
    _check_words(line)


# --- the sandbox --------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def sandbox_base(tmp_path_factory):
    """A tiny world and what the docs assume beside it, made once; each document gets a copy."""
    from ul14tools.builder import BuildOptions, build_split
    from ul14tools.synth.tree import SynthSpec, write_synth_sources

    base = tmp_path_factory.mktemp("doc-sandbox")
    write_synth_sources(base / "src", seed=0, spec=SynthSpec(places=3, queries=1, world_px=1200, uav_size=128))
    shutil.copytree(base / "src", base / "SRC")
    build_split(base / "src", base / "UL14", BuildOptions(kind="train", places=("Alder",), seed=0),
                show_progress=False)
    build_split(base / "src", base / "UL14", BuildOptions(kind="test", places=("Birch",), seed=0),
                show_progress=False)
    for name, method in (("preds.csv", "center"), ("fpi.csv", "random"), ("wamf-fpi.csv", "center"),
                         ("wamf.csv", "center")):
        _ul14(["predict", "--method", method, "--data", "UL14/test", "--out", name], base)
    return base


def _ul14(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    out = subprocess.run([str(BIN / "ul14"), *args], cwd=cwd, capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 0, f"ul14 {shlex.join(args)} (in {cwd}): exit {out.returncode}\n{out.stderr[-2000:]}"
    return out


@pytest.mark.parametrize("doc", [d for d in DOCS if any(
    not _not_run(_normal(c)) for _, c in _commands(d.read_text(encoding="utf-8")))], ids=lambda d: d.name)
def test_doc_commands_run(doc, sandbox_base, tmp_path):
    """Every runnable command of ``doc``, in order, in a copy of the sandbox: exit 0."""
    box = tmp_path / "box"
    text = doc.read_text(encoding="utf-8")
    builds = any(_normal(c).startswith("ul14 build ") for _, c in _commands(text))
    # a document that builds its own splits starts without the prebuilt ones
    shutil.copytree(sandbox_base, box, symlinks=True,
                    ignore=(lambda d, names: ["UL14"] if builds and Path(d) == sandbox_base else []))
    ran = 0
    for lineno, line in _commands(text):
        normal = _normal(line)
        if _not_run(normal):
            continue
        words = shlex.split(normal)
        assert words[0] == "ul14", f"{doc.name}:{lineno}: only ul14 commands run here: {line}"
        _ul14(words[1:], box)
        ran += 1
    assert ran > 0


def test_the_demo_table_of_the_benchmarks_is_the_committed_board():
    """docs/benchmarks.md's demo table and leaderboard/ show the same demo: the same RDS and MA
    for every method on both (the figures drifted apart once)."""
    import json

    text = (ROOT / "docs" / "benchmarks.md").read_text(encoding="utf-8")
    section = text.split("## The demo and the baselines", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 7 and re.fullmatch(r"\d+\.\d\d", cells[1]):
            rows[cells[0].split(" (")[0]] = [float(c) for c in cells[1:7]]
    board = {}
    for entry in (ROOT / "leaderboard" / "entries").glob("*.json"):
        e = json.loads(entry.read_text(encoding="utf-8"))
        o = e["result"]["overall"]
        board[e["method"]] = [round(100 * o["rds"], 2)] + [round(100 * o["ma"][k], 2) for k in ("3", "5", "10", "20", "50")]
    assert set(rows) == set(board)
    for method, figures in rows.items():
        assert figures == pytest.approx(board[method], abs=0.005), method
