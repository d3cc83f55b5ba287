"""The report's aggregations, from the runs and traces of the logs (polars frames in, polars
frames out; no formatting, no simulation).

Table III is :func:`wpsim.paper.table3`, the same aggregation as ``wpsim paper``'s.

- :func:`max_cross_track_table`: max |T| over a run (mm), per controller;
- :func:`nominal_runs`: the unperturbed run of each (scenario, controller), for the figures;
- :func:`turn_angle_table`: errors per turn-angle bin (:func:`wpsim.analysis.turn_table`);
- :func:`controller_rank`, :func:`peer_order`: the order in which the report shows controllers;
- :func:`constant_metrics`: the metrics a controller holds constant by construction (never
  ranked).
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl

from wpsim import defaults
from wpsim.report.inputs import CONTROLLER_ORDER, Inputs

__all__ = [
    "WHOLE_METRICS",
    "constant_metrics",
    "controller_rank",
    "default_gains",
    "max_cross_track_table",
    "nominal_runs",
    "peer_order",
    "turn_angle_table",
]


#: The whole-run means of :func:`wpsim.analysis.scenario_table` and the run column each is the
#: mean of.
WHOLE_METRICS: dict[str, str] = {
    "mean_cross_track": "mean_cross_track",
    "mean_velocity_error": "mean_velocity_error",
    "mean_max_cross_track": "max_cross_track",
    "angular_effort": "angular_effort",
    "time_to_goal": "time_to_goal",
}


def constant_metrics(
    runs: pl.DataFrame, metrics: dict[str, str] = WHOLE_METRICS
) -> dict[tuple[str, str], dict[str, float]]:
    """The metrics (keys of ``metrics``, each the mean of a run column) that take one value in
    every run of a (controller, gain set) of two runs or more, with that value: constant by
    construction (pure pursuit drives at v_r, so its eq. 13 is 0 in every run). Such a metric
    tells nothing about the runs; the report marks it and never ranks it."""
    aggs = []
    for name, col in metrics.items():
        c = pl.col(col)
        aggs.append(((c.min() == c.max()) & (c.null_count() == 0)).alias(f"{name}__same"))
        aggs.append(c.min().alias(f"{name}__value"))
    grouped = (
        runs.group_by("controller", "gain_set")
        .agg(pl.len().alias("_n"), *aggs)
        .filter(pl.col("_n") >= 2)
    )
    out: dict[tuple[str, str], dict[str, float]] = {}
    for r in grouped.iter_rows(named=True):
        same = {m: float(r[f"{m}__value"]) for m in metrics if r[f"{m}__same"]}
        if same:
            out[(r["controller"], r["gain_set"])] = same
    return out


def max_cross_track_table(runs: pl.DataFrame) -> pl.DataFrame:
    """Per controller over ``runs``: ``n_runs``, ``n_arrived``, and max |T| (mm) over a run:
    ``median``, ``p90``, ``max``; controllers in :data:`CONTROLLER_ORDER` first."""
    corder = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    return (
        runs.lazy()
        .group_by("controller")
        .agg(
            pl.len().cast(pl.Int64).alias("n_runs"),
            pl.col("arrived").sum().cast(pl.Int64).alias("n_arrived"),
            pl.col("max_cross_track").median().alias("median"),
            pl.col("max_cross_track").quantile(0.9, "linear").alias("p90"),
            pl.col("max_cross_track").max().alias("max"),
        )
        .with_columns(
            pl.col("controller")
            .replace_strict(corder, default=len(corder), return_dtype=pl.Int64)
            .alias("_c")
        )
        .sort("_c", "controller")
        .drop("_c")
        .collect()
    )


def nominal_runs(runs: pl.DataFrame) -> pl.DataFrame:
    """One run per (scenario, controller): at dt = :data:`wpsim.defaults.DT` if present (else
    the smallest dt), the run whose start heading is closest to its first segment's direction
    (the unperturbed start), ties to the lowest run id. Adds ``heading_offset`` (rad)."""
    if runs.height == 0:
        return runs.with_columns(pl.lit(None, pl.Float64).alias("heading_offset"))
    wx = runs["waypoints_x"].to_list()
    wy = runs["waypoints_y"].to_list()
    h0 = np.array([math.atan2(y[1] - y[0], x[1] - x[0]) for x, y in zip(wx, wy, strict=True)])
    off = runs["start_heading"].to_numpy() - h0
    off = (off + np.pi) % (2 * np.pi) - np.pi
    df = runs.with_columns(pl.Series("heading_offset", off))
    best_dt = df.group_by("scenario", "controller").agg(
        pl.when((pl.col("dt") == defaults.DT).any())
        .then(pl.lit(defaults.DT))
        .otherwise(pl.col("dt").min())
        .alias("_dt")
    )
    return (
        df.join(best_dt, on=["scenario", "controller"])
        .filter(pl.col("dt") == pl.col("_dt"))
        .sort(pl.col("heading_offset").abs(), "run")
        .group_by("scenario", "controller", maintain_order=True)
        .first()
        .drop("_dt")
    )


def turn_angle_table(
    inputs: Inputs, *, trace_command: str
) -> tuple[pl.DataFrame | None, str, list[str]]:
    """The per-turn aggregation of the random runs (:func:`wpsim.analysis.turn_table`, from
    the logs' per-leg statistics), the sentence that defines it, and what is missing (logs
    without per-leg statistics are left out, and named, with ``trace_command``, the sweep that
    logs them)."""
    from wpsim import analysis
    from wpsim.logs import Legs
    from wpsim.report.text import INTERVALS

    runs_parts, legs_parts, missing = [], [], []
    for i, log in enumerate(inputs.sweeps):
        runs = log.runs.filter(pl.col("complete") & pl.col("seed").is_not_null())
        if runs.height == 0:
            continue
        legs = log.legs()
        if legs.table.height == 0:
            missing.append(
                f"the per-leg statistics of {log.path} (none logged; the per-turn errors need "
                f"them: `{trace_command}` logs them)"
            )
            continue
        src = pl.lit(i, dtype=pl.UInt32).alias("source")
        runs_parts.append(runs.with_columns(src))
        legs_parts.append((i, legs))
    if not runs_parts:
        return None, "", missing
    table = analysis.turn_table(pl.concat(runs_parts), Legs.concat(legs_parts))
    corder = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    table = (
        table.with_columns(
            pl.col("controller")
            .replace_strict(corder, default=len(corder), return_dtype=pl.Int64)
            .alias("_c")
        )
        .sort("_c", "controller", "turn_lo")
        .drop("_c")
    )
    how = (
        "A turn's errors are eq. 12 and eq. 13 over the samples from the switch to waypoint k "
        "to the switch to waypoint k + 1 (the last turn keeps the final leg); each run is "
        "averaged over its turns in the bin, and runs are the independent units "
        f"({analysis.BIN_WIDTH:g}° bins, {INTERVALS}; wpsim.analysis.turn_table)."
    )
    return table, how, missing


def controller_rank() -> dict[str, int]:
    """Position of each controller the report knows: the paper's two, then the other
    built-ins (others come after, by name)."""
    from wpsim.controllers import BUILTIN

    return {c: i for i, c in enumerate(dict.fromkeys([*CONTROLLER_ORDER, *BUILTIN]))}


def peer_order(frame: pl.DataFrame) -> pl.DataFrame:
    """``frame`` sorted as the report shows controllers (:func:`controller_rank`); within a
    controller default, tuned, then the other gain sets (and by ``turn_lo`` if present)."""
    corder = controller_rank()
    gorder = {"default": 0, "tuned": 1}
    extra = [c for c in ("turn_lo",) if c in frame.columns]
    return (
        frame.with_columns(
            pl.col("controller")
            .replace_strict(corder, default=len(corder), return_dtype=pl.Int64)
            .alias("_c"),
            pl.col("gain_set")
            .replace_strict(gorder, default=len(gorder), return_dtype=pl.Int64)
            .alias("_g"),
        )
        .sort("_c", "controller", "_g", "gain_set", *extra)
        .drop("_c", "_g")
    )


def default_gains(frame: pl.DataFrame) -> pl.DataFrame:
    """The rows at each controller's default gains, if there are any (else all rows)."""
    if "gain_set" not in frame.columns:
        return frame
    default = frame.filter(pl.col("gain_set") == "default")
    return default if default.height else frame
