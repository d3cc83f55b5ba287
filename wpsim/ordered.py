"""Float sums, means and standard deviations of polars groups that give the same bits every run.

Inside ``group_by(...).agg(...)``, polars (2.x) may compute ``pl.col(x).sum()`` or ``.mean()``
as partial sums over pieces of a group that its threads merge in varying order, on either
engine and with ``maintain_order=True``. Floating-point addition is not associative, so the
last bits of the result move from one run to the next. Measured with polars 2.2.0: 2 000 rows
in 5 groups, ``lazy().sort(...).group_by(..., maintain_order=True).agg(x.mean())`` collected
on the in-memory engine gave a different mean in 12 of 60 repeats; adding ``x.std()`` to the
same ``agg`` made it stable, by changing the plan, which is no guarantee.

The expressions here gather a group's values into a list first and reduce that list, one list
at a time. polars keeps a group's rows in frame order (``group_by``'s documented contract), so
the same rows in the same order give the same bits. ``ordered=False`` sorts the values before
the reduction: the result then depends on the group's values alone, not on the frame's row
order. With the default, sort the frame by a total key first (run id, ...).

Integer and boolean sums, counts, min, max, quantiles and ``first``/``last`` of a sorted
frame need none of this; nor do reductions outside a ``group_by`` (``select``, a Series).

Core layer: polars only.
"""

from __future__ import annotations

import polars as pl

__all__ = ["mean", "std", "total"]


def _values(column: str | pl.Expr, ordered: bool) -> pl.Expr:
    expr = pl.col(column) if isinstance(column, str) else column
    return (expr if ordered else expr.sort()).implode()


def total(column: str | pl.Expr, *, ordered: bool = True) -> pl.Expr:
    """The sum of a group's values (nulls skipped), added in row order (``ordered``) or in
    ascending order of value. In ``agg`` or ``select``; name it with ``.alias``."""
    return _values(column, ordered).list.sum()


def mean(column: str | pl.Expr, *, ordered: bool = True) -> pl.Expr:
    """The mean of a group's values (nulls skipped; null for none), as :func:`total`."""
    return _values(column, ordered).list.mean()


def std(column: str | pl.Expr, *, ddof: int = 1, ordered: bool = True) -> pl.Expr:
    """The standard deviation of a group's values (``ddof`` 1: the sample's; nulls skipped;
    null for fewer than ``ddof + 1``), as :func:`total`."""
    return _values(column, ordered).list.std(ddof=ddof)
