"""Fig. 2 of the paper: the standard controller (eq. 6) on the π/4, π/2 and 3π/4 turns, one
panel per turn, from the unperturbed run of each in the sweep logs."""

from __future__ import annotations

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import PAPER_SCENARIOS, TURN_SCENARIOS
from wpsim.report.model import FigureRef, Section
from wpsim.report.sections._paper_runs import paper_cells

FIGURES: tuple[str, ...] = ("fig2-standard-turns",)

TITLE = "Fig. 2: the standard controller on the π/4, π/2 and 3π/4 turns"


def build(ctx: Context) -> Section:
    runs = paper_cells(ctx, TURN_SCENARIOS, ("standard",))
    shown = [s for s in TURN_SCENARIOS if (s, "standard") in runs.cells]
    if not shown:
        return runs.section("fig2", TITLE)
    fig, axes = figs.new_figure(len(shown), 1, width=3.4 * len(shown), height=3.4)
    for ax, s in zip(axes[0], shown, strict=True):
        row = runs.cells[(s, "standard")]
        figs.trajectories(
            ax,
            runs.waypoints(row),
            {"standard": runs.trace((s, "standard"))},
            title=f"turn {PAPER_SCENARIOS[s]}",
            tolerance=row["tolerance"],
        )
    ctx.save(fig, "fig2-standard-turns")
    caption = (
        "Reference waypoint path (dashed, circles of radius d_T around the waypoints) and the "
        "path of the robot under the standard controller (eq. 6); × marks where the run ended. "
        + runs.caption
    )
    return runs.section(
        "fig2",
        TITLE,
        FigureRef("fig2-standard-turns", "Standard controller on three turns", caption),
    )
