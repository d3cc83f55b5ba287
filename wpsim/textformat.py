"""Plain-text output shared by the command line and the experiments: aligned tables.

A core-level helper (it imports nothing from wpsim), so that an experiment's ``text()`` and a
subcommand's output format tables the same way without the experiments importing the command
line.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["plural", "text_table"]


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
