"""Beyond the paper: the distribution of a run's max |T| (mm) per controller at its default
gains, over the random sweep's runs (:func:`wpsim.report.tables.max_cross_track_table`)."""

from __future__ import annotations

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.model import FigureRef, Section, Table
from wpsim.report.sections._random import random_caption, random_inputs
from wpsim.report.tables import default_gains, max_cross_track_table
from wpsim.report.text import num

FIGURES: tuple[str, ...] = ("max-cross-track",)

TITLE = "Distribution of max |T| per controller (random sharp-turn polylines, default gains)"


def build(ctx: Context) -> Section:
    runs, command, empty = random_inputs(ctx, "max-t", TITLE, ctx.job.sweep_random)
    if empty is not None:
        return empty
    runs = default_gains(runs)
    fig, axes = figs.new_figure(1, 1, width=7.0, height=4.0)
    figs.max_cross_track_distribution(axes[0, 0], runs)
    ctx.save(fig, "max-cross-track")
    caption = (
        "Histogram of max |T| over each run (mm), on shared bins; dashed: medians. "
        + random_caption(runs)
    )
    t = max_cross_track_table(runs)
    rows = tuple(
        (
            r["controller"],
            str(r["n_runs"]),
            str(r["n_arrived"]),
            num(r["median"]),
            num(r["p90"]),
            num(r["max"]),
        )
        for r in t.iter_rows(named=True)
    )
    table = Table(
        ("controller", "runs", "arrived", "median (mm)", "90th percentile (mm)", "max (mm)"),
        rows,
        align="lrrrrr",
        caption="max |T| over a run (mm), over the runs",
        key="max-t",
    )
    return Section(
        "max-t",
        TITLE,
        tables=(table,),
        figures=(FigureRef("max-cross-track", "Distribution of max |T|", caption),),
        command=command,
    )
