"""Fig. 6 of the paper: the standard (eq. 6) and new (eq. 8) controllers on each of the three
turns, from the unperturbed runs in the sweep logs."""

from __future__ import annotations

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import CONTROLLER_ORDER, PAPER_SCENARIOS, TURN_SCENARIOS
from wpsim.report.model import FigureRef, Section
from wpsim.report.sections._paper_runs import paper_cells

FIGURES: tuple[str, ...] = ("fig6-both-turns",)

TITLE = "Fig. 6: both controllers on each turn"


def build(ctx: Context) -> Section:
    runs = paper_cells(ctx, TURN_SCENARIOS, CONTROLLER_ORDER)
    shown = [s for s in TURN_SCENARIOS if any((s, c) in runs.cells for c in CONTROLLER_ORDER)]
    if not shown:
        return runs.section("fig6", TITLE)
    fig, axes = figs.new_figure(len(shown), 1, width=3.4 * len(shown), height=3.4)
    for ax, s in zip(axes[0], shown, strict=True):
        here = [c for c in CONTROLLER_ORDER if (s, c) in runs.cells]
        first = runs.cells[(s, here[0])]
        figs.trajectories(
            ax,
            runs.waypoints(first),
            {c: runs.trace((s, c)) for c in here},
            title=f"turn {PAPER_SCENARIOS[s]}",
            tolerance=first["tolerance"],
        )
    ctx.save(fig, "fig6-both-turns")
    caption = (
        "Reference path and the robot's path under the standard (eq. 6) and new (eq. 8) "
        "controllers. " + runs.caption
    )
    return runs.section(
        "fig6", TITLE, FigureRef("fig6-both-turns", "Both controllers on three turns", caption)
    )
