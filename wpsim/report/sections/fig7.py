"""Fig. 7 of the paper: both controllers on the complex trajectory: (a) paths, (b) cross-track
error T (eq. 9, mm) over time, (c) v (mm/s) and (d) ω (rad/s) as applied, from the unperturbed
runs in the sweep logs."""

from __future__ import annotations

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import CONTROLLER_ORDER
from wpsim.report.model import FigureRef, Section
from wpsim.report.sections._paper_runs import paper_cells
from wpsim.report.text import geometry_text

FIGURES: tuple[str, ...] = ("fig7-complex",)

TITLE = "Fig. 7: the complex trajectory"


def build(ctx: Context) -> Section:
    runs = paper_cells(ctx, ("complex",), CONTROLLER_ORDER)
    here = [c for c in CONTROLLER_ORDER if ("complex", c) in runs.cells]
    if not here:
        return runs.section("fig7", TITLE)
    tr = {c: runs.trace(("complex", c)) for c in here}
    first = runs.cells[("complex", here[0])]
    dt = float(first["dt"])
    window = max(1, round(1.0 / dt))  # samples in the 1 s running window of (c) and (d)
    fig, axes = figs.new_figure(2, 2, width=10.0, height=7.2)
    figs.trajectories(
        axes[0, 0], runs.waypoints(first), tr, title="(a) paths", tolerance=first["tolerance"]
    )
    figs.time_series(
        axes[0, 1],
        tr,
        "cross_track",
        ylabel="T, eq. 9 (mm)",
        title="(b) cross-track error",
        reference=0.0,
    )
    figs.time_series(
        axes[1, 0],
        tr,
        "v",
        ylabel="v (mm/s)",
        title="(c) linear velocity",
        reference=float(first["v_ref"]),
        smooth=window,
    )
    figs.time_series(
        axes[1, 1],
        tr,
        "omega",
        ylabel="ω (rad/s)",
        title="(d) angular velocity",
        reference=0.0,
        smooth=window,
    )
    ctx.save(fig, "fig7-complex")
    caption = (
        f"(a) Reference path and the robot's paths; (b) cross-track error T (eq. 9) over time; "
        f"(c), (d) the applied linear and angular velocity (after the soft limits and the wheel "
        f"limit), as a centred {window * dt:g} s running mean (line) and the running min–max "
        "(band), which shows chattering (a command flipping between its limits from one "
        f"step to the next) without drawing every sample. Geometry: {geometry_text(first)}. "
        + runs.caption
    )
    return runs.section(
        "fig7",
        TITLE,
        FigureRef("fig7-complex", "Complex trajectory: paths, error, commands", caption),
    )
