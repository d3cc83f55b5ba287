"""Plain-text output shared by the command line and the experiments: aligned tables.

A core-level helper (it imports nothing from wpsim), so that an experiment's ``text()`` and a
subcommand's output format tables the same way without the experiments importing the command
line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

__all__ = ["column_format", "plural", "text_table"]


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]], *, align: str = "") -> str:
    """A plain-text table: columns padded to their widest cell, two spaces apart, a rule under
    the header. ``align`` gives one letter per column, ``l`` or ``r`` (missing ones are ``l``)."""
    cells = [list(header), *[list(r) for r in rows]]
    ncol = len(header)
    if any(len(r) != ncol for r in cells):
        raise ValueError(f"every row must have {ncol} cells")
    width = [max(len(r[c]) for r in cells) for c in range(ncol)]
    align = align.ljust(ncol, "l")

    def fmt(row: list[str]) -> str:
        padded = (
            cell.rjust(w) if a == "r" else cell.ljust(w)
            for cell, w, a in zip(row, width, align, strict=False)
        )
        return "  ".join(padded).rstrip()

    rule = "  ".join("-" * w for w in width)
    return "\n".join([fmt(cells[0]), rule, *(fmt(r) for r in cells[1:])])


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 iteration"``, ``"2 iterations"``: ``n`` and ``word``, or its plural (``many``,
    default ``word + "s"``) unless ``n`` is 1."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def column_format(
    values: Iterable[object], significant: int = 3, *, missing: str = "-"
) -> Callable[[object], str]:
    """One number format for a whole column, for its values and their intervals alike: fixed
    decimals chosen so that the column's smallest non-zero magnitude among ``values`` shows
    ``significant`` digits (0 to 4 decimals: "1109.21 [721.45, 1496.98]" beside "2.96 [2.52,
    3.40]", never "1.11e+03" beside "2.96"); scientific for every cell when the largest
    magnitude is 10^7 or more. A value that is None or not finite prints as ``missing``."""
    finite = [
        abs(float(v))  # type: ignore[arg-type]
        for v in values
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    ]
    nonzero = [v for v in finite if v > 0]
    if max(finite, default=0.0) >= 1e7:
        spec = f".{max(significant - 1, 0)}e"
    elif not nonzero:
        spec = f".{min(max(significant - 1, 0), 4)}f"
    else:
        decimals = significant - 1 - math.floor(math.log10(min(nonzero)))
        spec = f".{min(max(decimals, 0), 4)}f"

    def fmt(value: object) -> str:
        if not isinstance(value, int | float) or isinstance(value, bool):
            return missing
        if not math.isfinite(value):
            return missing
        text = format(float(value), spec)
        return text[1:] if text.startswith("-") and float(text) == 0 else text

    return fmt
