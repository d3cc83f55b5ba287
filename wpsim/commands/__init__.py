"""The subcommands of the ``wpsim`` command line, one module each, and the parser of them all.

A subcommand module ``wpsim/commands/<name>.py`` has ``HELP`` (its line in ``wpsim --help``),
``DESCRIPTION`` (and optionally ``EPILOG``) for its own ``--help``, ``add_arguments(parser)``
and ``run(args) -> int``; :func:`build_parser` makes its parser from them. A user's mistake
(bad flag value, bad file, bad gains) raises :class:`wpsim.commands._common.UsageError` or
``ValueError``, which :func:`wpsim.cli.main` prints as one line with exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import re
from collections.abc import Sequence
from typing import Any

from wpsim import __version__

__all__ = ["COMMANDS", "build_parser", "parse_error"]

#: Subcommand modules under wpsim.commands, in the order of ``wpsim --help``.
COMMANDS: tuple[str, ...] = (
    "run",
    "paper",
    "sweep",
    "aggregate",
    "tune",
    "report",
    "evaluate",
    "reproduce",
)


#: What argparse takes for a value, not a flag, when it starts with "-": a negative number,
#: and lists and ranges that start with one (``--seeds -3:2``, ``--start -20,5,0``,
#: ``--heading-offsets -1e-9,1e-9``), so that they need no ``=``. No flag of wpsim starts
#: with a digit, so none is mistaken for a value.
NEGATIVE_VALUE = re.compile(r"^-\.?\d[\d.eE+\-:,]*$")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_VALUE

    def error(self, message: str) -> None:  # argparse's own errors: one line, status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``wpsim`` and every subcommand (each sets ``func``, its ``run``)."""
    parser = _Parser(
        prog="wpsim",
        description="Benchmark suite for waypoint-tracking controllers of differential-drive "
        "robots (units: mm, mm/s, rad/s, s).",
    )
    parser.add_argument("--version", action="version", version=f"wpsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"wpsim.commands.{name}")
        command = sub.add_parser(
            name,
            help=module.HELP,
            description=module.DESCRIPTION,
            epilog=getattr(module, "EPILOG", None),
        )
        module.add_arguments(command)
        # what a command that runs other commands (reproduce) needs of the parser, handed in
        # rather than imported: the parser imports the commands, so they must not import it
        command.set_defaults(func=module.run, subcommands=COMMANDS, parse_error=parse_error)
    return parser


def parse_error(argv: Sequence[str]) -> str | None:
    """What ``wpsim *argv`` would say about its arguments, or None if they parse; nothing runs
    (the main job checks its steps with this)."""
    parser = build_parser()
    with (
        contextlib.redirect_stderr(io.StringIO()) as err,
        contextlib.redirect_stdout(io.StringIO()),
    ):
        try:
            args = parser.parse_args(list(argv))
        except SystemExit as exc:
            lines = err.getvalue().strip().splitlines()
            return lines[-1] if lines else f"wpsim exits at once (status {exc.code})"
    if getattr(args, "func", None) is None:
        return "no subcommand"
    return None
