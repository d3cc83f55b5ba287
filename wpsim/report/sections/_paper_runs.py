"""The runs of the paper's four trajectories that the figures draw (Fig. 2, 6, 7 and the corner
zoom): which run stands for each (trajectory, controller), its trace, what is missing, and the
caption sentence that says which runs these are."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from wpsim.report.context import Context
from wpsim.report.inputs import CONTROLLER_ORDER, PAPER_SCENARIOS
from wpsim.report.jobs import recorded_command
from wpsim.report.model import FigureRef, Section
from wpsim.report.text import gains_text, settings_text

__all__ = ["PaperCells", "paper_cells", "paper_missing"]

Cell = tuple[str, str]  # (scenario, controller)


def paper_missing(ctx: Context) -> list[str]:
    """The notice for the (trajectory, controller) cells of Table III that no sweep log holds
    (empty if every cell is there)."""
    have = set(ctx.inputs.paper_runs().select("scenario", "controller").unique().iter_rows())
    missing = [f"{s}/{c}" for s in PAPER_SCENARIOS for c in CONTROLLER_ORDER if (s, c) not in have]
    if not missing:
        return []
    return [
        "runs of the paper's trajectories: no sweep log holds "
        + ", ".join(missing)
        + f" (make them with `{ctx.job.sweep_paper}`)"
    ]


@dataclass(frozen=True, slots=True, eq=False)
class PaperCells:
    """The unperturbed run of each (trajectory, controller) asked for that has a trace.

    Attributes:
        cells: (scenario, controller) -> the run's row (columns of the runs table).
        traces: (log, run) -> its trace rows, sorted by step.
        missing: what keeps the other cells asked for from the figure.
        command: the command that made the runs (as their log records it).
        caption: "One run per path and controller, from …; Settings …; Gains …; Runs shown …".
    """

    cells: dict[Cell, dict[str, Any]]
    traces: dict[tuple[str, int], pl.DataFrame]
    missing: tuple[str, ...]
    command: str
    caption: str

    def trace(self, cell: Cell) -> pl.DataFrame:
        row = self.cells[cell]
        return self.traces[(row["log"], row["run"])]

    def section(self, key: str, title: str, figure: FigureRef | None = None) -> Section:
        """The report item ``key`` showing ``figure`` (nothing when None), with the runs'
        command and what is missing."""
        figures = () if figure is None else (figure,)
        return Section(key, title, figures=figures, command=self.command, missing=self.missing)

    @staticmethod
    def waypoints(row: dict[str, Any]) -> np.ndarray:
        """(M, 2) waypoints of a run's row, mm."""
        return np.column_stack([row["waypoints_x"], row["waypoints_y"]])


def paper_cells(ctx: Context, scenarios: Sequence[str], controllers: Sequence[str]) -> PaperCells:
    """The cells ``scenarios`` × ``controllers`` (in that order), their traces and caption."""
    nominal, traces = ctx.paper_traces()
    nom = nominal.filter(
        pl.col("scenario").is_in(list(scenarios)) & pl.col("controller").is_in(list(controllers))
    )
    cells = {
        (r["scenario"], r["controller"]): r
        for r in nom.iter_rows(named=True)
        if (r["log"], r["run"]) in traces
    }
    want = [(s, c) for s in scenarios for c in controllers]
    # What keeps a cell from the figure: no runs at all (the same notice as Table III's), or
    # runs logged without their trace.
    have = set(ctx.inputs.paper_runs().select("scenario", "controller").unique().iter_rows())
    missing = paper_missing(ctx) if any(w not in have for w in want) else []
    lost = [f"{s}/{c}" for s, c in want if (s, c) in have and (s, c) not in cells]
    if lost:
        missing.append(
            "traces of " + ", ".join(lost) + " (the sweep log has their runs but no trace: "
            f"run the sweep with full traces, `{ctx.job.sweep_paper}`)"
        )
    caption = ""
    if cells:
        rows = pl.DataFrame([cells[k] for k in sorted(cells)])
        offs = sorted({abs(r["heading_offset"]) for r in cells.values()})
        start = (
            "the unperturbed start (on waypoint 0 facing waypoint 1)"
            if offs[-1] < 1e-15
            else f"start headings offset by up to {offs[-1]:.0e} rad"
        )
        ids = ", ".join(f"{k[0]}/{k[1]} run {v['run']}" for k, v in sorted(cells.items()))
        caption = (
            f"One run per path and controller, from {start}. Settings: {settings_text(rows)}. "
            f"Gains: {gains_text(rows)}. Runs shown: {ids}."
        )
    return PaperCells(
        cells=cells,
        traces=traces,
        missing=tuple(missing),
        command=recorded_command(ctx.inputs.logs_of(nom), ctx.job.sweep_paper),
        caption=caption,
    )
