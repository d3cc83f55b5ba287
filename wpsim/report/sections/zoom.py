"""Beyond the paper: the robots' paths near the sharpest corner of the complex trajectory, with
the tolerance circle d_T (eq. 11), from the unperturbed runs in the sweep logs."""

from __future__ import annotations

import numpy as np

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import CONTROLLER_ORDER
from wpsim.report.model import FigureRef, Section
from wpsim.report.sections._paper_runs import paper_cells

FIGURES: tuple[str, ...] = ("corner-zoom",)

TITLE = "Zoom on a sharp corner"

#: Radius of the zoom around the corner, in tolerances d_T.
ZOOM_TOLERANCES = 12.0


def build(ctx: Context) -> Section:
    runs = paper_cells(ctx, ("complex",), CONTROLLER_ORDER)
    here = [c for c in CONTROLLER_ORDER if ("complex", c) in runs.cells]
    if not here:
        return runs.section("zoom", TITLE)
    first = runs.cells[("complex", here[0])]
    turns = np.asarray(first["turn_angles"], dtype=np.float64)
    corner = int(np.argmax(np.abs(turns))) + 1  # the waypoint of the sharpest turn
    tol = float(first["tolerance"])
    radius = ZOOM_TOLERANCES * tol
    fig, axes = figs.new_figure(1, 1, width=5.6, height=5.0)
    figs.corner_zoom(
        axes[0, 0],
        runs.waypoints(first),
        {c: runs.trace(("complex", c)) for c in here},
        corner=corner,
        radius=radius,
        tolerance=tol,
        title=f"complex trajectory, waypoint {corner}: "
        f"turn of {np.degrees(turns[corner - 1]):+.0f}°",
    )
    ctx.save(fig, "corner-zoom")
    caption = (
        f"The sharpest corner of the complex trajectory (waypoint {corner}, turn "
        f"{np.degrees(turns[corner - 1]):+.0f}°): the robots' paths within {radius:g} mm of "
        f"it; the circle is the tolerance d_T = {tol:g} mm within which the waypoint counts "
        "as reached (eq. 11) and the target moves on. " + runs.caption
    )
    return Section(
        "zoom",
        TITLE,
        figures=(FigureRef("corner-zoom", "Zoom on the sharpest corner", caption),),
        command=runs.command,
    )
