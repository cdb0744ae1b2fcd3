"""``ul14 ... --help``: every flag of every subcommand is named, has a help line and shows its
default; the defaults are the library's. Generated from the parser itself, so that a flag added
without help fails here."""
import argparse
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from ul14tools.cli import COMMANDS, build_parser, main
from ul14tools.cli.common import shown

UL14 = Path(sys.executable).with_name("ul14")


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(words, parser) for the parser and every subcommand below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*path, name))


ALL = dict(_commands(build_parser()))


def _flags(parser):
    return [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction))]


def _one_required(parser) -> set:
    """Flags of a required group of alternatives (predict's --method | --checkpoint)."""
    return {a for g in parser._mutually_exclusive_groups if g.required for a in g._group_actions}


def _help_of(words, capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "10000")  # one line per flag: nothing wrapped
    with pytest.raises(SystemExit) as done:
        main([*words, "--help"])
    assert done.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("words", [w for w in ALL if w], ids=" ".join)
def test_help_names_every_flag_with_its_help_and_default(words, capsys, monkeypatch):
    parser = ALL[words]
    text = _help_of(words, capsys, monkeypatch)
    assert text.startswith(f"usage: ul14 {' '.join(words)}")
    for action in _flags(parser):
        name = action.option_strings[0] if action.option_strings else action.dest
        assert action.help and action.help.strip(), f"{name} has no help line"
        for spelling in action.option_strings:
            assert spelling in text, f"--help does not name {spelling}"
        line = " ".join(parser._get_formatter()._expand_help(action).split())
        assert line in text, f"{name}: its help line is not shown"
        if not action.option_strings or action.required or action in _one_required(parser):
            continue
        assert "(default" in line, f"{name}: its help does not say what the default is"
        if action.default not in (None, False) and action.nargs != 0:
            assert f"(default: {shown(action.default)})" in line, f"{name}: the default is not shown"


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: c.name)
def test_top_level_help_lists_every_command(command, capsys, monkeypatch):
    text = _help_of([], capsys, monkeypatch)
    assert f"{command.name} {command.help}" in text


def test_predict_usage_says_method_or_checkpoint_is_required(capsys, monkeypatch):
    text = _help_of(["predict"], capsys, monkeypatch)
    assert "(--method {" in text and "| --checkpoint CHECKPOINT)" in text
    assert "One of --method and --checkpoint is required." in text


def _action(words, dest):
    return next(a for a in _flags(ALL[words]) if a.dest == dest)


def _dataclass_defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


@pytest.mark.parametrize("words, dest", [(("score",), "thresholds"), (("compare",), "thresholds")])
def test_threshold_defaults_are_the_protocol_module_s(words, dest):
    from ul14tools.scoring.protocol import DEFAULT_THRESHOLDS_M

    assert _action(words, dest).default == DEFAULT_THRESHOLDS_M


def test_build_defaults_are_the_build_options_fields():
    from ul14tools.builder import BuildOptions

    library = _dataclass_defaults(BuildOptions)
    shared = [a for a in _flags(ALL[("build",)]) if a.dest in library and a.dest != "seed"]
    assert len(shared) >= 8
    for action in shared:
        assert action.default == library[action.dest], action.dest


def test_train_defaults_are_the_train_config_fields():
    from ul14tools.models.config import TrainConfig

    library = _dataclass_defaults(TrainConfig)
    shared = [a for a in _flags(ALL[("train",)]) if a.dest in library]
    assert len(shared) >= 15
    for action in shared:
        assert action.default == library[action.dest], action.dest


def test_predict_methods_are_the_registered_predictors():
    from ul14tools.baselines import list_predictors

    assert tuple(_action(("predict",), "method").choices) == list_predictors()


def test_train_models_are_the_registered_models():
    from ul14tools.models import list_models

    assert list(_action(("train",), "model").choices) == list(list_models())


@pytest.mark.parametrize("how", ["module", "console script"])
def test_entry_points_print_help(how):
    if how == "console script" and not UL14.exists():
        pytest.skip("the ul14 script is not installed in this environment")
    exe = [sys.executable, "-m", "ul14tools.cli"] if how == "module" else [str(UL14)]
    done = subprocess.run([*exe, "score", "--help"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: ul14 score")


def test_score_reads_neither_opencv_nor_torch():
    """Only the subcommand being run is filled in: score's parser and handler import neither."""
    code = ("import sys\nfrom ul14tools.cli import main\n"
            "try:\n    main(['score', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('cv2', 'torch') if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stderr.strip().splitlines()[-1] == "[]"
