"""The ``ul14`` command: a thin layer over the library, one subcommand per job.

Each subcommand's parser is built beside its handler (``cli/<module>.py``), its defaults and
choices read from the library. Only the subcommand being run is filled in, so that a command
imports no more of the library (OpenCV, torch) than it needs.
"""
from __future__ import annotations

import sys
from typing import Iterable

from .. import __version__
from ..errors import ProblemsError
from . import board, data, predict, runs, scoring, serve, train
from .common import EXIT_INPUT, EXIT_INTERRUPTED, Command, HelpFormatter, Parser, split_refusal
from .interrupts import sigterm_unwinds
from .train import _augment_list  # noqa: F401  (tests use it)

COMMANDS: tuple[Command, ...] = (*scoring.COMMANDS, *data.COMMANDS, *predict.COMMANDS,
                                 *board.COMMANDS, *train.COMMANDS, *runs.COMMANDS,
                                 serve.COMMAND, serve.SUBMIT)

__all__ = ["COMMANDS", "EXIT_INPUT", "EXIT_INTERRUPTED", "build_parser", "main"]


def build_parser(commands: Iterable[str] | None = None) -> Parser:
    """The ``ul14`` parser with every subcommand filled in, or only those named in ``commands``
    (the others are listed in ``ul14 --help`` and left empty)."""
    parser = Parser(prog="ul14", description="Build, score and compare UL14-style UAV localisation.",
                    formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"ul14tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for c in COMMANDS:
        p = sub.add_parser(c.name, help=c.help, formatter_class=HelpFormatter)
        if commands is None or c.name in commands:
            c.fill(p)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named on the command line: ``ul14`` itself has no option taking a value,
    so its first word not starting with '-' is that name."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_in(argv)
    args = build_parser([command] if command else []).parse_args(argv)
    for dest, (flag, prefer) in getattr(args, "split_options", {}).items():
        why = split_refusal(getattr(args, dest), flag, prefer) if getattr(args, dest) else None
        if why:
            print(f"ul14 {args.command}: {why}", file=sys.stderr)
            return EXIT_INPUT
    try:
        with sigterm_unwinds():  # SIGTERM cleans up as Ctrl-C does
            return args.func(args)
    except ProblemsError as exc:
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (OSError, ValueError) as exc:  # a path that cannot be read or written, a bad value
        print(f"ul14 {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM: every writer renames complete files only
        print(f"ul14 {args.command}: interrupted; nothing half-written was left (rerun to resume "
              "where the command can)", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_INTERRUPTED)
