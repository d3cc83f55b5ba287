"""Beyond the paper: eq. 12 (mm) and eq. 13 (mm/s) per turn against the turn angle, per
controller at its default gains, from the random sweep's per-leg statistics (the log's
``/wpsim/legs``, never the trace; :func:`wpsim.analysis.turn_table`)."""

from __future__ import annotations

import polars as pl

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import TABLE3_METRICS
from wpsim.report.model import FigureRef, Section, Table
from wpsim.report.sections._random import random_caption, random_inputs
from wpsim.report.tables import WHOLE_METRICS, constant_metrics, default_gains
from wpsim.report.text import CONSTANT, num

FIGURES: tuple[str, ...] = ("turn-angle-errors",)

TITLE = "Errors against turn angle (random sharp-turn polylines, default gains)"


def build(ctx: Context) -> Section:
    runs, command, empty = random_inputs(ctx, "turn-angle", TITLE, ctx.job.sweep_random)
    if empty is not None:
        return empty
    ctx.note("aggregating the random sweep per turn (wpsim.analysis.turn_table)")
    agg, how, missing = ctx.turns()
    if agg is None:
        return Section("turn-angle", TITLE, missing=tuple(missing), command=command)
    agg, runs = default_gains(agg), default_gains(runs)
    fig, axes = figs.new_figure(2, 1, width=10.0, height=3.8)
    agg = agg.with_columns(((pl.col("turn_lo") + pl.col("turn_hi")) / 2).alias("turn_deg"))
    for ax, (m, (short, unit, eq)) in zip(axes[0], TABLE3_METRICS.items(), strict=True):
        figs.error_vs_turn_angle(
            ax,
            agg,
            x="turn_deg",
            y=m,
            lo=f"{m}_ci_low",
            hi=f"{m}_ci_high",
            ylabel=f"{short}, {eq} per turn ({unit})",
            title=f"mean {'cross-track' if short == 'CT' else 'velocity'} error per turn",
        )
    ctx.save(fig, "turn-angle-errors")
    caption = (
        "Lines: mean per turn-angle bin; bands: 95 % interval over runs (none below 5 runs). "
        + how
        + " "
        + random_caption(runs)
    )
    return Section(
        "turn-angle",
        TITLE,
        tables=(_table(agg, how, constant_metrics(runs, WHOLE_METRICS)),),
        figures=(FigureRef("turn-angle-errors", "Errors against turn angle", caption),),
        command=command,
        missing=tuple(missing),
    )


def _interval(r: dict, name: str, constant: dict[tuple[str, str], dict[str, float]]) -> str:
    """ "1.95–2.07", or why there is none: the metric is constant by construction for the
    controller (the same in every run), or the bin has fewer than 5 runs."""
    if name in constant.get((r["controller"], r["gain_set"]), {}):
        return f"({CONSTANT})"
    lo, hi = r[f"{name}_ci_low"], r[f"{name}_ci_high"]
    if lo is None or hi is None:
        return f"(n = {r['n_runs']}: none)"
    return f"{num(lo)}–{num(hi)}"


def _table(agg: pl.DataFrame, how: str, constant: dict[tuple[str, str], dict[str, float]]) -> Table:
    """The per-turn table ``agg`` (default gains) as shown; ``how`` defines it; a metric in
    ``constant`` (:func:`~wpsim.report.tables.constant_metrics`) has no interval."""
    rows = tuple(
        (
            r["controller"],
            f"{r['turn_lo']:.0f}–{r['turn_hi']:.0f}",
            str(r["n_runs"]),
            str(r["n_segments"]),
            num(r["mean_cross_track"]),
            _interval(r, "mean_cross_track", constant),
            num(r["mean_velocity_error"]),
            _interval(r, "mean_velocity_error", constant),
            num(r["max_abs_cross_track"]),
            f"{100 * r['arrival_rate']:.0f} %",
        )
        for r in agg.iter_rows(named=True)
    )
    return Table(
        (
            "controller",
            "turn (°)",
            "runs",
            "turns",
            "CT (mm)",
            "CT 95 % CI",
            "VE (mm/s)",
            "VE 95 % CI",
            "max |T| (mm)",
            "arrived",
        ),
        rows,
        align="llrrrlrlrr",
        caption=f"Per controller and turn-angle bin. {how} (constant): the same value in every "
        "run, by construction of the controller (pure pursuit drives at v_r: eq. 13 = 0).",
        key="turn-angle",
    )
