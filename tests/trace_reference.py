"""Trace-based references of what the logs' legs and metrics hold: the per-leg statistics, the
per-turn table and the per-run metrics recomputed from every sample of a trace (the former
definitions, before the legs channel), to check a log against (``tests/logs/test_lean.py``,
``tests/test_analysis.py``, ``tests/logs/test_roundtrip.py``).

Bit for bit: the sums over trace samples are exact (:func:`_exact_sum`: Int128 of 2^-64), so
the batches the trace is read in never change them.
"""

from __future__ import annotations

from collections.abc import Iterator

import polars as pl

from wpsim.analysis import BIN_WIDTH, TURN_KEYS, _with_source, grouped_segments, summarise_turns

#: Fixed point of the exact trace sums: values are summed as integers of 2^-64 (Int128).
EXACT_SCALE = 2.0**64


def _exact_sum(expr: pl.Expr) -> pl.Expr:
    """The sum of ``expr`` (finite floats) as an exact Int128 of :data:`EXACT_SCALE` units:
    each value rounded to 2^-64 (a change below 1e-19 mm for the trace's values), then summed
    without rounding, so that the sum does not depend on the order or the batches the values
    come in. :func:`_from_exact` turns it back into a float."""
    return (expr * EXACT_SCALE).cast(pl.Int128).sum()


def _from_exact(name: str) -> pl.Expr:
    return (pl.col(name).cast(pl.Float64) / EXACT_SCALE).alias(name)


#: Trace rows per batch of the one-pass scan of :func:`waypoint_segments` (~40 MB of columns).
SCAN_BATCH_ROWS = 1 << 20


def _trace_batches(trace: pl.LazyFrame) -> Iterator[pl.DataFrame]:
    """The trace in logged order, in batches of about :data:`SCAN_BATCH_ROWS` rows (the whole
    frame at once on polars releases without ``LazyFrame.collect_batches``)."""
    if hasattr(trace, "collect_batches"):
        yield from trace.collect_batches(chunk_size=SCAN_BATCH_ROWS, maintain_order=True)
    else:  # pragma: no cover - older polars
        yield trace.collect()


def waypoint_segments(
    runs: pl.DataFrame, trace: pl.LazyFrame, *, pool: pl.DataFrame | None = None
) -> tuple[pl.DataFrame, pl.DataFrame | None]:
    """Per run and active-waypoint stretch of the trace, from one pass over it in batches (so
    memory stays small however long the trace is); complete runs only.

    Returns ``(stretches, pooled)``. ``stretches`` has one row per (``source``, ``run``,
    ``k``), k = active waypoint − 1 (the turn at waypoint k; 0 is the first leg): ``samples``,
    ``sum_t`` = Σ|T| (mm), ``sum_dv`` = Σ|v − v_r| (mm/s), ``max_t`` = max |T| (mm) and
    ``effort`` = Σ|ω_i − ω_{i−1}| over the stretch's samples, the first one's difference taken
    to the sample before it (rad/s; 0 for a run's first sample), so that a run's stretches add
    up to its logged ``angular_effort``. With ``pool`` (columns ``source``, ``run``, ``k``,
    ``group`` UInt32), ``pooled`` holds ``group`` and ``abs_t`` (|T|, mm) of every sample of
    those stretches, for pooled quantiles.

    Raises:
        ValueError: a run's samples are not consecutive steps in logged order (a trace that
            was not written by wpsim sweep, or rows dropped).
    """
    keys = ["source", "run"]
    info = (
        _with_source(runs.lazy())
        .filter(pl.col("complete"))
        .select(*keys, pl.col("v_ref").cast(pl.Float64))
        .collect()
    )
    v_refs = info["v_ref"].unique()
    columns = ("source", "run", "step", "waypoint", "cross_track", "v", "omega")
    k = (pl.col("waypoint").cast(pl.Int64) - 1).alias("k")
    parts: list[pl.DataFrame] = []
    pooled: list[pl.DataFrame] = []
    for batch in _trace_batches(_with_source(trace).select(columns)):
        # complete runs only; |v - v_r| with the run's v_r (a literal when all runs share it)
        if v_refs.len() == 1:
            df = batch.filter(pl.struct(keys).is_in(info.select(pl.struct(keys)).to_series()))
            dv = (pl.col("v") - v_refs[0]).abs()
        else:
            df = batch.join(info, on=keys, how="inner")
            dv = (pl.col("v") - pl.col("v_ref")).abs()
        # Within a group, polars keeps the rows in frame order: each run's steps ascending.
        parts.append(
            df.group_by(*keys, k).agg(
                pl.len().alias("samples"),
                _exact_sum(pl.col("cross_track").abs()).alias("sum_t"),
                _exact_sum(dv).alias("sum_dv"),
                pl.col("cross_track").abs().max().alias("max_t"),
                _exact_sum(pl.col("omega").diff().abs().fill_null(0.0)).alias("_inner"),
                pl.col("step").first().cast(pl.Int64).alias("_first_step"),
                pl.col("step").last().cast(pl.Int64).alias("_last_step"),
                pl.col("omega").first().alias("_first_w"),
                pl.col("omega").last().alias("_last_w"),
            )
        )
        if pool is not None:
            pooled.append(
                df.select(*keys, k, pl.col("cross_track").abs().alias("abs_t"))
                .join(pool, on=[*keys, "k"], how="inner")
                .select("group", "abs_t")
            )
    stretches = _join_pieces(parts, keys)
    if pool is None:
        return stretches, None
    values = (
        pl.concat(pooled)
        if pooled
        else pl.DataFrame(schema={"group": pl.UInt32, "abs_t": pl.Float64})
    )
    return stretches, values


def _join_pieces(parts: list[pl.DataFrame], keys: list[str]) -> pl.DataFrame:
    """The stretches of :func:`waypoint_segments` from its per-batch pieces ``parts``: a
    stretch cut by a batch boundary is summed back, and its ω jump across the cut is added to
    its effort. ValueError if a run's pieces are not consecutive steps."""
    schema = {"source": pl.UInt32, "run": pl.UInt32, "k": pl.Int64, "samples": pl.UInt32}
    schema |= {c: pl.Float64 for c in ("sum_t", "sum_dv", "max_t", "effort")}
    if not parts:
        return pl.DataFrame(schema=schema)
    # The pieces of a run (one per stretch and batch), in step order: each must start one
    # step after the one before ends, and adds the jump from that one's last ω.
    pieces = (
        pl.concat(parts)
        .sort(*keys, "_first_step")
        .with_columns(
            pl.col("_last_step").shift(1).over(keys).alias("_prev_step"),
            pl.col("_last_w").shift(1).over(keys).alias("_prev_w"),
        )
    )
    bad = pieces.filter(
        (pl.col("_last_step") - pl.col("_first_step") + 1 != pl.col("samples"))
        | pl.when(pl.col("_prev_step").is_null())
        .then(pl.col("_first_step") != 0)
        .otherwise(pl.col("_first_step") != pl.col("_prev_step") + 1)
    )
    if bad.height:
        r = bad.row(0, named=True)
        raise ValueError(
            f"trace of run {r['run']} (log {r['source']}): the steps from "
            f"{r['_first_step']} are not consecutive in logged order after step "
            f"{r['_prev_step']}; the per-turn tables need every step of a run, in order"
        )
    # exact sums (Int128 of 2^-64), turned into floats once the pieces are added up
    jump = (pl.col("_first_w") - pl.col("_prev_w")).abs().fill_null(0.0) * EXACT_SCALE
    return (
        pieces.with_columns((pl.col("_inner") + jump.cast(pl.Int128)).alias("effort"))
        .group_by(*keys, "k")
        .agg(
            pl.col("samples").sum(),
            pl.col("sum_t").sum(),
            pl.col("sum_dv").sum(),
            pl.col("max_t").max(),
            pl.col("effort").sum(),
        )
        .with_columns(_from_exact("sum_t"), _from_exact("sum_dv"), _from_exact("effort"))
        .sort(*keys, "k")
    )


def turn_table_from_trace(
    runs: pl.DataFrame, trace: pl.LazyFrame, *, bin_width: float = BIN_WIDTH
) -> pl.DataFrame:
    """:func:`wpsim.analysis.turn_table` computed from a trace instead of the logged legs
    (every sample read; p95 exact): to check a log, and the legs' p95."""
    seg = grouped_segments(runs, bin_width)
    stretches, values = waypoint_segments(
        runs, trace, pool=seg.select("source", "run", "k", "group")
    )
    per_segment = stretches.join(seg, on=["source", "run", "k"], how="inner")
    p95 = (
        values.group_by("group")  # type: ignore[union-attr]
        .agg(pl.col("abs_t").quantile(0.95, interpolation="linear").alias("p95_abs_cross_track"))
        .join(seg.select(*TURN_KEYS, "group").unique(), on="group", how="inner")
        .drop("group")
    )
    return summarise_turns(runs, per_segment, p95, safety=False)


def recompute_metrics(runs: pl.DataFrame, trace: pl.LazyFrame) -> pl.DataFrame:
    """Per-run metrics recomputed from the trace, with the simulator's definitions
    (:mod:`wpsim.metrics`): n = samples − 1 (at least 1), ``mean_cross_track`` = Σ|T|/n
    (eq. 12), ``mean_velocity_error`` = Σ|v − v_r|/n (eq. 13), ``max_cross_track``,
    ``rms_cross_track`` = √(ΣT²/(n+1)), ``angular_effort`` = Σ|Δω|, ``steps`` = n and
    ``time_to_goal`` = n·dt if arrived. Columns ``source`` (if present), ``run`` and those."""
    key = ["source", "run"] if "source" in runs.columns else ["run"]
    info = runs.lazy().select(*key, "v_ref", "dt", "arrived")
    per = (
        trace.select(*key, "step", "cross_track", "v", "omega")
        .join(info, on=key, how="inner")
        .sort(*key, "step")  # after the join, which need not keep the order
        .group_by(key, maintain_order=True)
        .agg(
            (pl.len() - 1).cast(pl.Int64).alias("steps"),
            pl.col("cross_track").abs().sum().alias("_sum_t"),
            (pl.col("v") - pl.col("v_ref")).abs().sum().alias("_sum_dv"),
            pl.col("cross_track").abs().max().alias("max_cross_track"),
            (pl.col("cross_track") ** 2).mean().sqrt().alias("rms_cross_track"),
            pl.col("omega").diff().abs().sum().alias("angular_effort"),
            pl.col("dt").first().alias("_dt"),
            pl.col("arrived").first().alias("_arrived"),
        )
        .with_columns(pl.max_horizontal(pl.col("steps"), pl.lit(1)).cast(pl.Float64).alias("_n"))
        .with_columns(
            (pl.col("_sum_t") / pl.col("_n")).alias("mean_cross_track"),
            (pl.col("_sum_dv") / pl.col("_n")).alias("mean_velocity_error"),
            pl.when(pl.col("_arrived"))
            .then(pl.col("steps") * pl.col("_dt"))
            .otherwise(None)
            .alias("time_to_goal"),
        )
        .select(
            *key,
            "steps",
            "mean_cross_track",
            "mean_velocity_error",
            "max_cross_track",
            "rms_cross_track",
            "angular_effort",
            "time_to_goal",
        )
        .sort(key)
    )
    return per.collect()


# --------------------------------------------------------------------------- for reports
