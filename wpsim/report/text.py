"""Plain-text pieces that several sections' captions share: numbers, gains, settings and
geometry of a set of runs (columns of :data:`wpsim.logs.RUNS_SCHEMA`).

Each function formats what it is given; choosing the runs, and the sentence around the pieces,
is the section's job. Units: mm, mm/s, rad/s, s; angles in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl

from wpsim.kernel import fmath

__all__ = [
    "CONSTANT",
    "INTERVALS",
    "ci_text",
    "first_clause",
    "gain_list",
    "gains_text",
    "geometry_text",
    "num",
    "settings_text",
    "short_list",
    "sig",
]


def num(x: object, digits: int = 2) -> str:
    """A number to ``digits`` decimals; "–" for None or a non-finite value."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{float(x):.{digits}f}"  # type: ignore[arg-type]


def sig(x: float) -> str:
    """A number to 4 significant digits."""
    return f"{x:.4g}"


def short_list(values: Sequence[object], limit: int = 6) -> str:
    """ "a, b, c" or, past ``limit`` values, "a, b, …, (n in all)"."""
    vals = [str(v) for v in values]
    if len(vals) > limit:
        return ", ".join(vals[:limit]) + f", … ({len(vals)} in all)"
    return ", ".join(vals)


def gain_list(names: Sequence[str], values: Sequence[float]) -> str:
    """ "k1 = 1.51, k2 = 45.84"."""
    return ", ".join(f"{n} = {sig(float(v))}" for n, v in zip(names, values, strict=False))


def gains_text(runs: pl.DataFrame) -> str:
    """ "standard k1 = 0.03, k2 = 7.13, k3 = 7.02; new k1 = 1.51, k2 = 45.84": every distinct
    (controller, gains) of ``runs``, in order of appearance."""
    parts = []
    seen = (
        runs.select("controller", "gain_names", "gains")
        .unique(subset=["controller", "gains"], maintain_order=True)
        .iter_rows()
    )
    for controller, names, gains in seen:
        parts.append(f"{controller} " + gain_list(names, gains))
    return "; ".join(parts) if parts else "none"


def _values(runs: pl.DataFrame, col: str, unit: str) -> str:
    vals = runs[col].unique().sort().to_list()
    if not vals:
        return "–"
    if len(vals) > 4:
        return f"{sig(min(vals))}–{sig(max(vals))} {unit}"
    return ", ".join(sig(v) for v in vals) + f" {unit}"


def settings_text(runs: pl.DataFrame) -> str:
    """dt, tolerance d_T (eq. 11), t_max, v_r and integrator of ``runs`` (a range past four
    distinct values)."""
    integ = ", ".join(runs["integrator"].unique().sort().to_list())
    return (
        f"dt {_values(runs, 'dt', 's')}; tolerance d_T {_values(runs, 'tolerance', 'mm')} "
        f"(eq. 11); t_max {_values(runs, 't_max', 's')}; v_r {_values(runs, 'v_ref', 'mm/s')}; "
        f"integrator {integ}"
    )


def geometry_text(row: dict[str, Any]) -> str:
    """ "turn-90: 500 + 500 mm, turn +90° (+ = left)": the segments and turns of one run."""
    x, y = np.asarray(row["waypoints_x"]), np.asarray(row["waypoints_y"])
    seg = fmath.hypot(np.diff(x), np.diff(y))
    turns = np.degrees(np.asarray(row["turn_angles"], dtype=np.float64))
    if seg.size <= 3:
        segs = " + ".join(f"{s:.0f}" for s in seg) + " mm"
    else:
        segs = f"{seg.size} segments, {seg.sum():.0f} mm in all"
    if turns.size == 0:
        turn_txt = "no turn"
    elif turns.size <= 6:
        word = "turn" if turns.size == 1 else "turns"
        turn_txt = f"{word} " + ", ".join(f"{t:+.0f}°" for t in turns) + " (+ = left)"
    else:
        turn_txt = f"{turns.size} turns, the largest {np.abs(turns).max():.0f}°"
    return f"{row['scenario']}: {segs}, {turn_txt}"


#: How the tables' intervals are made (:func:`wpsim.analysis._with_t_interval`), for captions.
INTERVALS = (
    "95 % Student-t intervals over runs (on a log scale for a quantity that cannot be negative "
    "whose t-interval would reach below 0; none below 5 runs, too few for one)"
)
#: The mark of a metric that is constant by construction (:func:`wpsim.report.tables.
#: constant_metrics`).
CONSTANT = "constant"


def ci_text(row: dict[str, Any], name: str, digits: int = 2, *, constant: bool = False) -> str:
    """ "2.01 [1.95, 2.07]": ``row[name]`` with its ``_ci_low`` / ``_ci_high`` if present;
    with ``constant``, "0.00 (constant)": the metric is the same in every run, by construction
    (:func:`wpsim.report.tables.constant_metrics`), and has no interval to show."""
    if constant:
        return f"{num(row[name], digits)} ({CONSTANT})"
    lo, hi = row.get(f"{name}_ci_low"), row.get(f"{name}_ci_high")
    if lo is None or hi is None:
        return num(row[name], digits)
    return f"{num(row[name], digits)} [{num(lo, digits)}, {num(hi, digits)}]"


def first_clause(text: str) -> str:
    """The first clause of a finding, up to its first ": " or "; " or sentence end, ending
    in a full stop (for the report's summary at the top)."""
    cut = min((i for i in (text.find(": "), text.find("; "), text.find(". ")) if i > 0), default=-1)
    head = text if cut < 0 else text[:cut]
    return head.rstrip(".") + "."
