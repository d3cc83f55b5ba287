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
from wpsim.report.tables import default_gains
from wpsim.report.text import num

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
        "Lines: mean per turn-angle bin; bands: 95 % confidence interval over runs. "
        + how
        + " "
        + random_caption(runs)
    )
    return Section(
        "turn-angle",
        TITLE,
        tables=(_table(agg, how),),
        figures=(FigureRef("turn-angle-errors", "Errors against turn angle", caption),),
        command=command,
        missing=tuple(missing),
    )


def _table(agg: pl.DataFrame, how: str) -> Table:
    """The per-turn table ``agg`` (default gains) as shown; ``how`` defines it."""
    rows = tuple(
        (
            r["controller"],
            f"{r['turn_lo']:.0f}–{r['turn_hi']:.0f}",
            str(r["n_runs"]),
            str(r["n_segments"]),
            num(r["mean_cross_track"]),
            f"{num(r['mean_cross_track_ci_low'])}–{num(r['mean_cross_track_ci_high'])}",
            num(r["mean_velocity_error"]),
            f"{num(r['mean_velocity_error_ci_low'])}–{num(r['mean_velocity_error_ci_high'])}",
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
        caption=f"Per controller and turn-angle bin. {how}",
        key="turn-angle",
    )
