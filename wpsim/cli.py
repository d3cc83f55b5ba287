"""The ``wpsim`` command line: :func:`main` parses the arguments with the parser of
:mod:`wpsim.commands` and runs the subcommand. A user's mistake (bad flag value, bad file, bad
gains: :class:`~wpsim.commands._common.UsageError` or ``ValueError``) becomes a one-line
message on stderr with exit status 2, never a traceback. Nothing in wpsim imports this module.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence

from wpsim.commands import build_parser
from wpsim.commands._common import UsageError


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        with _messages(args):
            return int(args.func(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"wpsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `wpsim run --json | head`: the reader left; not an error
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"wpsim {args.command}: interrupted", file=sys.stderr)
        return 130


@contextlib.contextmanager
def _messages(args: argparse.Namespace) -> Iterator[None]:
    """Show wpsim's progress messages (logger ``wpsim`` at INFO: "compiling <law> (first use,
    about N s)") on stderr when it is a terminal or ``--progress`` forces them, like the
    progress bars; ``--no-progress`` silences them."""
    forced = getattr(args, "progress", None)
    show = sys.stderr.isatty() if forced is None else bool(forced)
    logger = logging.getLogger("wpsim")
    if not show:
        yield
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"wpsim {args.command}: %(message)s"))
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


if __name__ == "__main__":
    raise SystemExit(main())
