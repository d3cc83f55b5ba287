"""The ``wpsim`` command line: :func:`main` parses the arguments with the parser of
:mod:`wpsim.commands` and runs the subcommand. A user's mistake (bad flag value, bad file, bad
gains: :class:`~wpsim.commands._common.UsageError` or ``ValueError``) becomes a one-line
message on stderr with exit status 2, never a traceback. Nothing in wpsim imports this module.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from wpsim.commands import build_parser
from wpsim.commands._common import UsageError


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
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


if __name__ == "__main__":
    raise SystemExit(main())
