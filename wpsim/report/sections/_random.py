"""What the sections on random sharp-turn polylines share: the notice when there are no such
runs, and the caption sentence that says which polylines, runs, settings and gains they are."""

from __future__ import annotations

import numpy as np
import polars as pl

from wpsim.report.context import Context
from wpsim.report.jobs import recorded_command
from wpsim.report.model import Section
from wpsim.report.text import gains_text, settings_text

__all__ = ["random_caption", "random_inputs", "random_missing"]


def random_inputs(
    ctx: Context, key: str, title: str, sweep: str
) -> tuple[pl.DataFrame, str, Section | None]:
    """The runs of random polylines, the command that made them (as their logs record it, else
    ``sweep``) and, when there are none, the section ``key`` saying so (else None)."""
    runs = ctx.inputs.random_runs()
    command = recorded_command(ctx.inputs.logs_of(runs), sweep)
    empty = None
    if runs.height == 0:
        empty = Section(key, title, missing=random_missing(ctx), command=command)
    return runs, command, empty


def random_missing(ctx: Context) -> tuple[str, ...]:
    """The notice for a report without runs of random polylines."""
    return (
        "runs of random sharp-turn polylines: no sweep log holds runs with a generator seed "
        f"(make them with `{ctx.job.sweep_random}`)",
    )


def random_caption(runs: pl.DataFrame) -> str:
    """ "1000 random polylines (seed 0, 1, …; 3–6 waypoints, turns of 120°–170°), 6000 runs.
    Settings: …. Gains: …." for the random runs ``runs``."""
    seeds = ", ".join(str(s) for s in runs["seed"].unique().sort().to_list()[:6])
    n_paths = runs.select("seed", "path").unique().height
    turns = runs["turn_angles"].explode().abs()
    lo, hi = (
        (float(np.degrees(turns.min())), float(np.degrees(turns.max()))) if turns.len() else (0, 0)
    )
    nwp = runs["n_waypoints"]
    return (
        f"{n_paths} random polylines (seed {seeds}; {int(nwp.min())}–{int(nwp.max())} waypoints, "
        f"turns of {lo:.0f}°–{hi:.0f}°), {runs.height} runs. Settings: {settings_text(runs)}. "
        f"Gains: {gains_text(runs)}."
    )
