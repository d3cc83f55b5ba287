"""Tables of cross-track and velocity error per controller and turn angle, from sweep logs alone.

Definitions (all numbers come from the logs of :mod:`wpsim.logs`):

- **Runs are the independent units.** Only complete runs (metrics message present) are used.
- **Turn segments.** The turn at interior waypoint k (1 ≤ k ≤ M − 2) spans the steps from the
  switch at waypoint k to the switch at waypoint k + 1: the steps whose active waypoint index is
  k + 1 (the trace's ``waypoint`` column). Steps with active waypoint 1 — before the first
  switch, the first leg — belong to no turn. Steps after the last switch (active waypoint
  M − 1, the final leg) belong to the turn at M − 2. A run-segment is one run's steps of one
  turn; its turn angle is |turn_angles[k − 1]| in degrees.
- **Turn bins.** ``[lo, lo + width)`` degrees with lo a multiple of ``width`` (10° by default);
  180° goes in the last bin.
- **Per run-segment**: mean |T| (the eq. 12 average over the segment's samples: Σ|T_i| / count)
  and mean |v_i − v_r| (eq. 13 likewise). Per run and bin: the mean over the run's segments in
  that bin (equal weight per segment). Per group (controller, bin): the mean over runs, with a
  95 % Student-t interval over runs (mean ± t_{0.975, n−1}·s/√n; none for n = 1).
- **max and p95 of |T|**: over all samples of the group's segments (pooled; p95 by linear
  interpolation). No interval.
- **Angular effort per run-segment**: Σ|ω_i − ω_{i−1}| over the segment's samples (rad/s; the
  difference to the sample before, so a run's segments and first leg add up to its logged
  ``angular_effort``); averaged per run and group like eq. 12.
- **Arrival rate**: the share of the group's runs that reached their last waypoint, with a 95 %
  Wilson score interval. **Time to goal**: mean over the group's arrived runs (whole run, s),
  with a t-interval.
- **Safety per turn** (from the legs' safety columns, :mod:`wpsim.safety`; the definitions are
  :mod:`wpsim.kernel.safety`'s): ``max_corner_cut`` / ``max_overshoot``, the largest over the
  group's turns (mm), and ``mean_corner_cut`` / ``mean_overshoot``, the mean over runs of each
  run's mean over its turns in the bin (mm, t-interval), of the turn at waypoint k (its
  neighbourhood: the halves of the two legs next to the corner); ``time_outside_corridor``
  (s) and ``distance_outside_corridor`` (mm) of the turn segment (the steps ending in it),
  averaged per run and group like eq. 12; ``max_path_deviation``, the largest distance to the
  whole polyline over the group's turn segments (mm). Null for logs without safety columns.
- **Groups** are (controller, gain set): ``gain_set`` is ``default``, ``tuned`` or ``custom``
  (:attr:`wpsim.sweep.RunSpec.gain_set`), so a controller's default and tuned gains are
  compared side by side, never pooled.

:func:`turn_table` builds the per-turn table from the runs and the per-leg statistics of the logs
(``/wpsim/legs``, :class:`wpsim.logs.Legs`), never from the trace; :func:`scenario_table` the
whole-run table (eq. 12 and 13 as logged per run) per controller and scenario;
:func:`waypoint_segments` and :func:`recompute_metrics` recompute the per-leg and per-run
statistics from a trace (to check a log: the tests compare them with what is logged).
The polars pipelines are lazy; only the tiny per-group tables are finished eagerly (the
t-quantiles depend on each group's size).

**p95 of |T|** comes from the legs' |T| histograms (bins of relative width 2^-8, each
standing for its middle): the order statistics of the pooled samples are located exactly in
the merged histogram and interpolated linearly, as polars' ``quantile(0.95, "linear")`` does on
the samples, so it differs from that by at most half a bin, 2^-9 = 0.2 % (checked by
``tests/test_analysis.py``). Every other column equals the trace-based computation to 1e-9.

Bit for bit. The tables depend on the runs alone, not on how a sweep was partitioned or its
log laid out (one file, shards, threads): means over runs take the runs sorted by run id
(then log), the histograms behind p95 are merged as integer counts, sums over trace samples
(:func:`turn_table_from_trace`) are exact (:func:`_exact_sum`, so the batches the trace is
read in never change them), and every float mean and standard deviation of a group reduces
the group's values in that row order (:mod:`wpsim.ordered`: polars' own ``mean()`` in a
``group_by`` may merge partial sums in an order that varies between runs).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from wpsim import ordered

if TYPE_CHECKING:
    from wpsim.logs import Legs

#: polars engine of the aggregations. Its streaming engine (the "auto" choice of polars 2)
#: combines partial group sums in an order that depends on its threads (the same runs gave
#: tables differing in the last bits, 4 times in 40); so may the in-memory engine (a lone
#: ``mean()`` of 2 000 rows in 5 groups differed in 12 of 60 repeats with polars 2.2), which
#: is why the float reductions are :mod:`wpsim.ordered`'s.
ENGINE = "in-memory"
#: Fixed point of the exact trace sums: values are summed as integers of 2^-64 (Int128).
EXACT_SCALE = 2.0**64
#: z for a two-sided 95 % interval.
Z95 = 1.959963984540054
#: Default turn-bin width, degrees.
BIN_WIDTH = 10.0


# --------------------------------------------------------------------------- statistics


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularized incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b), 0 ≤ x ≤ 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(ln)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T ≤ t) for Student's t with ``df`` degrees of freedom."""
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


def t_quantile(p: float, df: float) -> float:
    """The p-quantile of Student's t (0 < p < 1, df > 0), by bisection on :func:`t_cdf`."""
    if not 0.0 < p < 1.0 or df <= 0:
        raise ValueError(f"t_quantile needs 0 < p < 1 and df > 0, got p={p}, df={df}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def _t_table(sizes: Sequence[int]) -> pl.DataFrame:
    """t_{0.975, n−1} for each sample size n ≥ 2 in ``sizes`` (null for n < 2)."""
    values = sorted({int(n) for n in sizes if n is not None})
    return pl.DataFrame(
        {
            "_n": values,
            "_t": [t_quantile(0.975, n - 1) if n >= 2 else None for n in values],
        },
        schema={"_n": pl.UInt32, "_t": pl.Float64},
    )


def _with_t_interval(lf: pl.LazyFrame, name: str, n: str) -> pl.LazyFrame:
    """Add ``<name>_ci_low`` / ``_ci_high`` from columns name, ``<name>_sd`` and ``n`` and the
    joined ``_t`` column."""
    half = pl.col("_t_" + n) * pl.col(f"{name}_sd") / pl.col(n).cast(pl.Float64).sqrt()
    return lf.with_columns(
        (pl.col(name) - half).alias(f"{name}_ci_low"),
        (pl.col(name) + half).alias(f"{name}_ci_high"),
    ).drop(f"{name}_sd")


def _wilson(k: pl.Expr, n: pl.Expr, which: str) -> pl.Expr:
    """Wilson score interval bound (``which`` = "low" or "high") for k successes of n."""
    nf = n.cast(pl.Float64)
    p = k.cast(pl.Float64) / nf
    z2 = Z95 * Z95
    centre = (p + z2 / (2 * nf)) / (1 + z2 / nf)
    half = Z95 * (p * (1 - p) / nf + z2 / (4 * nf * nf)).sqrt() / (1 + z2 / nf)
    return centre - half if which == "low" else centre + half


def _exact_sum(expr: pl.Expr) -> pl.Expr:
    """The sum of ``expr`` (finite floats) as an exact Int128 of :data:`EXACT_SCALE` units:
    each value rounded to 2^-64 (a change below 1e-19 mm for the trace's values), then summed
    without rounding, so that the sum does not depend on the order or the batches the values
    come in. :func:`_from_exact` turns it back into a float."""
    return (expr * EXACT_SCALE).cast(pl.Int128).sum()


def _from_exact(name: str) -> pl.Expr:
    return (pl.col(name).cast(pl.Float64) / EXACT_SCALE).alias(name)


def _by_run(lf: pl.LazyFrame, *more: str) -> pl.LazyFrame:
    """``lf`` sorted by run id (then log, then ``more``): the order means over runs take."""
    names = lf.collect_schema().names()
    return lf.sort("run", *(["source"] if "source" in names else []), *more)


def _mean_sd(column: str, name: str) -> list[pl.Expr]:
    """``name`` = mean of ``column`` and ``name_sd`` = its standard deviation, the pair that
    :func:`_finish` turns into a t-interval."""
    return [ordered.mean(column).alias(name), ordered.std(column).alias(f"{name}_sd")]


def _arrival_columns() -> list[pl.Expr]:
    """``arrival_rate`` = n_arrived / n_runs with its Wilson interval."""
    k, n = pl.col("n_arrived"), pl.col("n_runs")
    return [
        (k.cast(pl.Float64) / n).alias("arrival_rate"),
        _wilson(k, n, "low").alias("arrival_ci_low"),
        _wilson(k, n, "high").alias("arrival_ci_high"),
    ]


def _finish(df: pl.DataFrame, t_columns: Sequence[tuple[str, str]]) -> pl.DataFrame:
    """Join the t-quantiles for the count columns used and add the t-intervals."""
    lf = df.lazy()
    for n in {n for _, n in t_columns}:
        table = _t_table(df[n].to_list()).rename({"_n": n, "_t": "_t_" + n}).lazy()
        lf = lf.join(table.with_columns(pl.col(n).cast(df.schema[n])), on=n, how="left")
    for name, n in t_columns:
        lf = _with_t_interval(lf, name, n)
    return lf.drop([c for c in lf.collect_schema().names() if c.startswith("_t_")]).collect(
        engine=ENGINE
    )


# --------------------------------------------------------------------------- inputs


@dataclass(eq=False)
class Sources:
    """Runs and traces of one or more logs, with a ``source`` column (index of the file);
    ``notes`` has one line per log (:meth:`wpsim.logs.Log.describe`), ``recovered`` those of the
    unfinished logs read up to their last complete chunk."""

    paths: list[str]
    runs: pl.DataFrame
    trace: pl.LazyFrame
    notes: list[str]
    recovered: list[str]
    legs: Legs | None = None


def load(paths: Sequence[str | os.PathLike[str]], *, recover: bool = False) -> Sources:
    """Open logs (see :func:`wpsim.logs.open_log`); runs and legs get a ``source`` column
    (UInt32); the legs (small) are read at once, the traces stay lazy."""
    from wpsim.logs import Legs, open_log

    runs, traces, notes, recovered, legs = [], [], [], [], []
    names = [os.fspath(p) for p in paths]
    if not names:
        raise ValueError("no log files given")
    for i, path in enumerate(names):
        log = open_log(path, recover=recover)
        notes.append(log.describe())
        if not log.complete:
            recovered.append(log.describe())
        src = pl.lit(i, dtype=pl.UInt32).alias("source")
        runs.append(log.runs.with_columns(src))
        traces.append(log.trace().with_columns(src))
        legs.append((i, log.legs()))
    return Sources(names, pl.concat(runs), pl.concat(traces), notes, recovered, Legs.concat(legs))


def _turn_bins(width: float) -> pl.Expr:
    deg = pl.col("turn_deg")
    lo = (deg / width).floor() * width
    return pl.min_horizontal(lo, pl.lit(180.0 - width)).alias("turn_lo")


# --------------------------------------------------------------------------- tables


def _with_source(lf: pl.LazyFrame) -> pl.LazyFrame:
    """``lf`` with a ``source`` column (UInt32 0, one log) if it has none."""
    if "source" in lf.collect_schema().names():
        return lf
    return lf.with_columns(pl.lit(0, dtype=pl.UInt32).alias("source"))


def _with_model(lf: pl.LazyFrame) -> pl.LazyFrame:
    """``lf`` with a ``robot_model`` column ("ideal") if it has none (a runs table built by
    hand, or read from a log before issue 13's models)."""
    if "robot_model" in lf.collect_schema().names():  # "" (not recorded) is the ideal model
        model = pl.col("robot_model")
        return lf.with_columns(
            pl.when(model == "").then(pl.lit("ideal")).otherwise(model).alias("robot_model")
        )
    return lf.with_columns(pl.lit("ideal").alias("robot_model"))


def with_model_column(columns: tuple[str, ...]) -> list[str]:
    """``columns`` with ``robot_model`` after ``gain_set``."""
    i = columns.index("gain_set") + 1
    return [*columns[:i], "robot_model", *columns[i:]]


def _models_shown(table: pl.DataFrame) -> pl.DataFrame:
    """``table`` without its ``robot_model`` column when every row is the ideal model: the
    tables of logs of the paper's model keep the columns they always had."""
    if "robot_model" in table.columns and (table["robot_model"] == "ideal").all():
        return table.drop("robot_model")
    return table


def segments(runs: pl.DataFrame, *, bin_width: float = BIN_WIDTH) -> pl.LazyFrame:
    """One row per (run, interior waypoint k) of the complete runs: ``source``, ``run``, ``k``
    (Int64), ``turn_deg`` (|turn angle|, degrees), ``turn_lo``/``turn_hi`` (bin, degrees),
    ``controller``, ``gain_set``, ``robot_model``, ``v_ref``."""
    if not (0 < bin_width <= 180):
        raise ValueError(f"bin width must be in (0, 180] degrees, got {bin_width}")
    return (
        _with_model(_with_source(runs.lazy()))
        .filter(pl.col("complete"))
        .select("source", "run", "controller", "gain_set", "robot_model", "v_ref", "turn_angles")
        .with_columns(
            pl.int_ranges(1, pl.col("turn_angles").list.len() + 1, dtype=pl.Int64).alias("k")
        )
        .explode("turn_angles", "k")
        .drop_nulls("k")
        .with_columns((pl.col("turn_angles").abs() * (180.0 / math.pi)).alias("turn_deg"))
        .with_columns(_turn_bins(bin_width))
        .with_columns((pl.col("turn_lo") + bin_width).alias("turn_hi"))
        .drop("turn_angles")
    )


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


def leg_stretches(runs: pl.DataFrame, legs: Legs) -> pl.DataFrame:
    """The stretches of :func:`waypoint_segments` (same columns: ``source``, ``run``, ``k``,
    ``samples``, ``sum_t``, ``sum_dv``, ``max_t``, ``effort``) from the logged per-leg
    statistics, for the complete runs, plus ``hist_start``/``hist_size`` (the leg's |T|
    histogram in ``legs``)."""
    keys = ["source", "run"]
    complete = _with_source(runs.lazy()).filter(pl.col("complete")).select(keys)
    have = set(legs.table.columns)
    safety = [
        (pl.col(c) if c in have else pl.lit(None, dtype=pl.Float64)).alias(c)
        for c in LEG_SAFETY_COLUMNS
    ]
    return (
        _with_source(legs.table.lazy())
        .join(complete, on=keys, how="semi")
        .select(
            *keys,
            pl.col("leg").cast(pl.Int64).alias("k"),
            "samples",
            pl.col("sum_abs_cross_track").alias("sum_t"),
            pl.col("sum_abs_velocity_error").alias("sum_dv"),
            pl.col("max_abs_cross_track").alias("max_t"),
            pl.col("angular_effort").alias("effort"),
            "hist_start",
            "hist_size",
            *safety,
        )
        .sort(*keys, "k")
        .collect()
    )


#: The legs' safety columns (:data:`wpsim.safety.LEG_COLUMNS`) that the per-turn table reads.
LEG_SAFETY_COLUMNS: tuple[str, ...] = (
    "max_path_deviation",
    "samples_outside_corridor",
    "distance_outside_corridor",
    "corner_cut",
    "overshoot",
)


def pooled_quantile(legs: Legs, leg_group: np.ndarray, n_groups: int, q: float) -> np.ndarray:
    """The q-quantile of |T| over the pooled samples of each group's legs, from their
    histograms: (n_groups,) mm (NaN for a group without samples).

    ``leg_group`` (len(legs.table),) int64 is each leg's group in [0, n_groups), −1 for a leg in
    none. The order statistics at ranks floor(h) and floor(h) + 1, h = q (N − 1) (polars'
    "linear" interpolation), are located exactly in the merged histogram; each is its bin's
    middle value (within 2^-(hist_bits + 1) of it)."""
    from wpsim.logs.codec import hist_value, merge_histograms

    out = np.full(n_groups, np.nan)
    if legs.hist_bin.size == 0 or not (leg_group >= 0).any():
        return out
    start = legs.table["hist_start"].to_numpy().astype(np.int64)
    sizes = legs.table["hist_size"].to_numpy().astype(np.int64)
    if start.size and int((start + sizes).max()) > legs.hist_bin.size:
        raise ValueError("the legs' histograms run past their pairs")
    dense, lo = merge_histograms(
        start, sizes, leg_group.astype(np.int64), legs.hist_bin, legs.hist_count, n_groups
    )
    lo = int(lo)
    cum = np.cumsum(dense, axis=1)
    for j in range(n_groups):
        n = cum[j, -1]
        if n <= 0:
            continue
        h = q * (n - 1)
        r0 = math.floor(h)
        r1 = min(r0 + 1, int(n) - 1)
        b0 = int(np.searchsorted(cum[j], r0, side="right"))
        b1 = int(np.searchsorted(cum[j], r1, side="right"))
        v0, v1 = hist_value(np.array([b0 + lo, b1 + lo]))
        out[j] = v0 + (h - r0) * (v1 - v0)
    return out


def turn_table(
    runs: pl.DataFrame, legs: Legs, *, bin_width: float = BIN_WIDTH, safety: bool = False
) -> pl.DataFrame:
    """Per controller, gain set, robot model and turn bin (module docstring for the
    definitions), from the runs table and the logs' per-leg statistics alone
    (:meth:`wpsim.logs.Log.legs`; with several logs, :attr:`Sources.legs`, whose ``source``
    matches the runs'). With ``safety``, also :data:`TURN_SAFETY_COLUMNS`.

    Columns: ``controller``, ``gain_set``, ``robot_model`` (:mod:`wpsim.realism`; left out
    when every run is of the ideal model, as in every log before issue 13); ``turn_lo``,
    ``turn_hi`` (deg); ``n_runs``,
    ``n_segments``, ``n_samples``; ``mean_cross_track`` (mm, eq. 12 per segment),
    ``mean_velocity_error`` (mm/s, eq. 13 per segment) and ``angular_effort`` (rad/s, Σ|Δω| per
    segment), each with ``_ci_low``/``_ci_high``;
    ``max_abs_cross_track``, ``p95_abs_cross_track`` (mm; p95 from the legs' histograms, see
    the module docstring); ``n_arrived``, ``arrival_rate``, ``arrival_ci_low``/``_high``;
    ``time_to_goal`` (s, arrived runs) with its interval. Sorted by controller, gain set and
    bin. With ``safety``, also :data:`TURN_SAFETY_COLUMNS` (the module docstring's safety per
    turn).
    """
    if not hasattr(legs, "hist_bin"):
        raise TypeError(
            "turn_table takes the logs' per-leg statistics (wpsim.logs.Log.legs(), or "
            "wpsim.analysis.load(...).legs), not a trace"
        )
    keys = ["controller", "gain_set", "robot_model", "turn_lo", "turn_hi"]
    seg = (
        segments(runs, bin_width=bin_width)
        .select("source", "run", "k", *keys)
        .collect()
        .with_columns(pl.struct(keys).rank("dense").cast(pl.UInt32).alias("group"))
    )
    stretches = leg_stretches(runs, legs)
    dt = _with_source(runs.lazy()).select("source", "run", "dt").collect()
    per_segment = (
        stretches.join(seg, on=["source", "run", "k"], how="inner")
        .join(dt, on=["source", "run"], how="left")
        .with_columns(
            (pl.col("sum_t") / pl.col("samples")).alias("seg_t"),
            (pl.col("sum_dv") / pl.col("samples")).alias("seg_dv"),
            (pl.col("samples_outside_corridor") * pl.col("dt")).alias("seg_out_t"),
        )
    )
    groups = _turn_groups(runs, per_segment, keys)
    p95_table = _turn_p95(legs, seg, per_segment, keys)
    table = (
        groups.collect(engine=ENGINE)
        .join(p95_table, on=keys, how="left")
        .with_columns(_arrival_columns())
    )
    table = _finish(
        table,
        [
            ("mean_cross_track", "n_runs"),
            ("mean_velocity_error", "n_runs"),
            ("angular_effort", "n_runs"),
            ("time_to_goal", "n_arrived"),
            *((c, "n_runs") for c in _SAFETY_T),
        ],
    )
    columns = (*with_model_column(TURN_COLUMNS), *(TURN_SAFETY_COLUMNS if safety else ()))
    return _models_shown(table.select(columns).sort(keys))


def _turn_groups(runs: pl.DataFrame, per_segment: pl.DataFrame, keys: list[str]) -> pl.LazyFrame:
    """:func:`turn_table`'s columns but the p95, one row per group of ``keys``, from its turn
    segments (``seg_t``, ``seg_dv``: eq. 12, eq. 13 per segment): averaged per run and bin, then
    over the runs."""
    outcome = _with_source(runs.lazy()).select("source", "run", "arrived", "time_to_goal")
    per_run = (
        _by_run(per_segment.lazy(), "k")
        .group_by("source", "run", *keys, maintain_order=True)
        .agg(
            pl.len().alias("segments"),
            pl.col("samples").sum().alias("samples"),
            ordered.mean("seg_t").alias("run_t"),
            ordered.mean("seg_dv").alias("run_dv"),
            ordered.mean("effort").alias("run_effort"),
            pl.col("max_t").max().alias("max_t"),
            *_safety_per_run(),
        )
        .join(outcome, on=["source", "run"], how="left")
    )
    return (
        _by_run(per_run)
        .group_by(keys, maintain_order=True)
        .agg(
            pl.len().cast(pl.UInt32).alias("n_runs"),
            pl.col("segments").sum().cast(pl.UInt32).alias("n_segments"),
            pl.col("samples").sum().cast(pl.UInt64).alias("n_samples"),
            *_mean_sd("run_t", "mean_cross_track"),
            *_mean_sd("run_dv", "mean_velocity_error"),
            *_mean_sd("run_effort", "angular_effort"),
            pl.col("arrived").sum().cast(pl.UInt32).alias("n_arrived"),
            *_mean_sd("time_to_goal", "time_to_goal"),
            pl.col("max_t").max().alias("max_abs_cross_track"),
            *_safety_per_group(),
        )
    )


def _turn_p95(
    legs: Legs, seg: pl.DataFrame, per_segment: pl.DataFrame, keys: list[str]
) -> pl.DataFrame:
    """``p95_abs_cross_track`` (mm) per group of ``keys``: the 0.95-quantile of |T| over the
    pooled samples of the group's legs (:func:`pooled_quantile`)."""
    group_ids = seg.select(*keys, "group").unique()
    n_groups = int(seg["group"].max() or 0) + 1
    # each logged leg's group (−1: not a turn segment of a complete run), in the legs' order
    leg_group = (
        _with_source(legs.table.lazy())
        .select("source", "run", pl.col("leg").cast(pl.Int64).alias("k"))
        .with_row_index("_i")
        .join(
            per_segment.lazy().select("source", "run", "k", "group"),
            on=["source", "run", "k"],
            how="left",
        )
        .sort("_i")
        .select(pl.col("group").cast(pl.Int64).fill_null(-1))
        .collect()
        .to_series()
        .to_numpy()
    )
    p95 = pooled_quantile(legs, leg_group, n_groups, 0.95)
    return group_ids.with_columns(
        pl.Series("p95_abs_cross_track", p95)
        .gather(group_ids["group"].cast(pl.Int64))
        .alias("p95_abs_cross_track")
    ).drop("group")


#: Per-turn safety columns with a t-interval (``_ci_low``/``_ci_high``) in :func:`turn_table`.
_SAFETY_T = (
    "mean_corner_cut",
    "mean_overshoot",
    "time_outside_corridor",
    "distance_outside_corridor",
)
#: The per-turn safety columns of :func:`turn_table` (after :data:`TURN_COLUMNS`).
TURN_SAFETY_COLUMNS: tuple[str, ...] = (
    "max_corner_cut",
    "max_overshoot",
    "max_path_deviation",
    *(f"{c}{s}" for c in _SAFETY_T for s in ("", "_ci_low", "_ci_high")),
)


def _safety_per_run() -> list[pl.Expr]:
    """Per run and bin: its turns' mean and max cut and overshoot, mean outside-corridor time
    and distance per segment, max deviation."""
    return [
        ordered.mean("corner_cut").alias("run_cut"),
        ordered.mean("overshoot").alias("run_over"),
        pl.col("corner_cut").max().alias("max_cut"),
        pl.col("overshoot").max().alias("max_over"),
        ordered.mean("seg_out_t").alias("run_out_t"),
        ordered.mean("distance_outside_corridor").alias("run_out_d"),
        pl.col("max_path_deviation").max().alias("max_dev"),
    ]


def _safety_per_group() -> list[pl.Expr]:
    return [
        pl.col("max_cut").max().alias("max_corner_cut"),
        pl.col("max_over").max().alias("max_overshoot"),
        pl.col("max_dev").max().alias("max_path_deviation"),
        *_mean_sd("run_cut", "mean_corner_cut"),
        *_mean_sd("run_over", "mean_overshoot"),
        *_mean_sd("run_out_t", "time_outside_corridor"),
        *_mean_sd("run_out_d", "distance_outside_corridor"),
    ]


def turn_table_from_trace(
    runs: pl.DataFrame, trace: pl.LazyFrame, *, bin_width: float = BIN_WIDTH
) -> pl.DataFrame:
    """:func:`turn_table` computed from a trace instead of the logged legs (the former
    definition, reading every sample; p95 exact): to check a log, and the legs' p95."""
    keys = ["controller", "gain_set", "robot_model", "turn_lo", "turn_hi"]
    seg = (
        segments(runs, bin_width=bin_width)
        .select("source", "run", "k", *keys)
        .collect()
        .with_columns(pl.struct(keys).rank("dense").cast(pl.UInt32).alias("group"))
    )
    stretches, values = waypoint_segments(
        runs, trace, pool=seg.select("source", "run", "k", "group")
    )
    per_segment = stretches.join(seg, on=["source", "run", "k"], how="inner").with_columns(
        (pl.col("sum_t") / pl.col("samples")).alias("seg_t"),
        (pl.col("sum_dv") / pl.col("samples")).alias("seg_dv"),
    )
    outcome = _with_source(runs.lazy()).select("source", "run", "arrived", "time_to_goal")
    per_run = (
        _by_run(per_segment.lazy(), "k")
        .group_by("source", "run", *keys, maintain_order=True)
        .agg(
            pl.len().alias("segments"),
            pl.col("samples").sum().alias("samples"),
            ordered.mean("seg_t").alias("run_t"),
            ordered.mean("seg_dv").alias("run_dv"),
            ordered.mean("effort").alias("run_effort"),
            pl.col("max_t").max().alias("max_t"),
        )
        .join(outcome, on=["source", "run"], how="left")
    )
    groups = (
        _by_run(per_run)
        .group_by(keys, maintain_order=True)
        .agg(
            pl.len().cast(pl.UInt32).alias("n_runs"),
            pl.col("segments").sum().cast(pl.UInt32).alias("n_segments"),
            pl.col("samples").sum().cast(pl.UInt64).alias("n_samples"),
            *_mean_sd("run_t", "mean_cross_track"),
            *_mean_sd("run_dv", "mean_velocity_error"),
            *_mean_sd("run_effort", "angular_effort"),
            pl.col("arrived").sum().cast(pl.UInt32).alias("n_arrived"),
            *_mean_sd("time_to_goal", "time_to_goal"),
            pl.col("max_t").max().alias("max_abs_cross_track"),
        )
    )
    p95 = (
        values.group_by("group")  # type: ignore[union-attr]
        .agg(pl.col("abs_t").quantile(0.95, interpolation="linear").alias("p95_abs_cross_track"))
        .join(seg.select(*keys, "group").unique(), on="group", how="inner")
        .drop("group")
    )
    table = (
        groups.collect(engine=ENGINE)
        .join(p95, on=keys, how="left")
        .with_columns(_arrival_columns())
    )
    table = _finish(
        table,
        [
            ("mean_cross_track", "n_runs"),
            ("mean_velocity_error", "n_runs"),
            ("angular_effort", "n_runs"),
            ("time_to_goal", "n_arrived"),
        ],
    )
    return _models_shown(table.select(with_model_column(TURN_COLUMNS)).sort(keys))


#: Column order of :func:`turn_table` (``robot_model`` follows ``gain_set`` when shown).
TURN_COLUMNS: tuple[str, ...] = (
    "controller",
    "gain_set",
    "turn_lo",
    "turn_hi",
    "n_runs",
    "n_segments",
    "n_samples",
    "mean_cross_track",
    "mean_cross_track_ci_low",
    "mean_cross_track_ci_high",
    "mean_velocity_error",
    "mean_velocity_error_ci_low",
    "mean_velocity_error_ci_high",
    "angular_effort",
    "angular_effort_ci_low",
    "angular_effort_ci_high",
    "max_abs_cross_track",
    "p95_abs_cross_track",
    "n_arrived",
    "arrival_rate",
    "arrival_ci_low",
    "arrival_ci_high",
    "time_to_goal",
    "time_to_goal_ci_low",
    "time_to_goal_ci_high",
)

#: Column order of :func:`scenario_table` (``robot_model`` follows ``gain_set`` when shown).
SCENARIO_COLUMNS: tuple[str, ...] = (
    "controller",
    "gain_set",
    "scenario",
    "n_runs",
    "mean_cross_track",
    "mean_cross_track_ci_low",
    "mean_cross_track_ci_high",
    "mean_velocity_error",
    "mean_velocity_error_ci_low",
    "mean_velocity_error_ci_high",
    "mean_max_cross_track",
    "mean_max_cross_track_ci_low",
    "mean_max_cross_track_ci_high",
    "max_cross_track",
    "angular_effort",
    "angular_effort_ci_low",
    "angular_effort_ci_high",
    "n_arrived",
    "arrival_rate",
    "arrival_ci_low",
    "arrival_ci_high",
    "time_to_goal",
    "time_to_goal_ci_low",
    "time_to_goal_ci_high",
)


#: The run-level safety columns of :func:`scenario_table` with ``safety`` (after
#: :data:`SCENARIO_COLUMNS`): means over runs with t-intervals, and the largest values.
_SCENARIO_SAFETY_T = ("mean_path_deviation", "time_outside_corridor", "distance_outside_corridor")
SCENARIO_SAFETY_COLUMNS: tuple[str, ...] = (
    *(f"{c}{s}" for c in _SCENARIO_SAFETY_T for s in ("", "_ci_low", "_ci_high")),
    "max_path_deviation",
    "max_corner_cut",
    "max_overshoot",
)


def scenario_table(runs: pl.DataFrame, *, safety: bool = False) -> pl.DataFrame:
    """Per controller, gain set, robot model (a ``robot_model`` column unless every run is of
    the ideal model) and scenario, from the per-run metrics as logged: the mean over
    runs of eq. 12 (``mean_cross_track``, mm), eq. 13 (``mean_velocity_error``, mm/s), a run's
    max |T| (``mean_max_cross_track``, mm) and ``angular_effort`` (Σ|Δω| over a run, rad/s), each
    with a t-interval; the largest ``max_cross_track`` (mm); arrival rate (Wilson) and mean time
    to goal of the arrived runs (s, t-interval). For the paper's sweep this is Table III. With
    ``safety``, also :data:`SCENARIO_SAFETY_COLUMNS`: the mean over runs of
    ``mean_path_deviation`` (mm), ``time_outside_corridor`` (s) and
    ``distance_outside_corridor`` (mm), each with a t-interval, and the largest
    ``max_path_deviation``, ``max_corner_cut`` and ``max_overshoot`` (mm) of the runs."""
    keys = ["controller", "gain_set", "robot_model", "scenario"]
    grouped = (
        _by_run(_with_model(runs.lazy()).filter(pl.col("complete")))
        .group_by(keys, maintain_order=True)
        .agg(
            pl.len().cast(pl.UInt32).alias("n_runs"),
            *_mean_sd("mean_cross_track", "mean_cross_track"),
            *_mean_sd("mean_velocity_error", "mean_velocity_error"),
            *_mean_sd("max_cross_track", "mean_max_cross_track"),
            pl.col("max_cross_track").max().alias("max_cross_track"),
            *_mean_sd("angular_effort", "angular_effort"),
            pl.col("arrived").sum().cast(pl.UInt32).alias("n_arrived"),
            *_mean_sd("time_to_goal", "time_to_goal"),
            *(
                [
                    *(e for c in _SCENARIO_SAFETY_T for e in _mean_sd(c, c)),
                    *(
                        pl.col(c).max().alias(c)
                        for c in ("max_path_deviation", "max_corner_cut", "max_overshoot")
                    ),
                ]
                if safety
                else []
            ),
        )
        .with_columns(_arrival_columns())
        .collect(engine=ENGINE)
    )
    table = _finish(
        grouped,
        [
            ("mean_cross_track", "n_runs"),
            ("mean_velocity_error", "n_runs"),
            ("mean_max_cross_track", "n_runs"),
            ("angular_effort", "n_runs"),
            ("time_to_goal", "n_arrived"),
            *(((c, "n_runs") for c in _SCENARIO_SAFETY_T) if safety else ()),
        ],
    )
    columns = (*with_model_column(SCENARIO_COLUMNS), *(SCENARIO_SAFETY_COLUMNS if safety else ()))
    return _models_shown(table.select(columns).sort(keys))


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
            ordered.total(pl.col("cross_track").abs()).alias("_sum_t"),  # in step order
            ordered.total((pl.col("v") - pl.col("v_ref")).abs()).alias("_sum_dv"),
            pl.col("cross_track").abs().max().alias("max_cross_track"),
            ordered.mean(pl.col("cross_track") ** 2).sqrt().alias("rms_cross_track"),
            ordered.total(pl.col("omega").diff().abs()).alias("angular_effort"),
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


def report_turn_bins(
    runs: pl.DataFrame, *, bin_width: float = BIN_WIDTH
) -> tuple[pl.DataFrame, str]:
    """Per-run metrics (as logged) binned by each run's sharpest turn, in long form.

    Columns: ``controller``, ``gain_set``, ``robot_model`` (left out when every run is of
    the ideal model), ``metric`` (mean_cross_track mm, mean_velocity_error
    mm/s, max_cross_track mm, angular_effort rad/s, time_to_goal s over arrived runs,
    arrival_rate), ``turn_lo``,
    ``turn_hi``, ``turn_deg`` (bin centre, degrees), ``n`` (runs), ``mean``, ``ci_low``,
    ``ci_high`` (t-interval over runs; Wilson for the arrival rate). Also returns a sentence
    saying how runs were binned. Runs without an interior waypoint are left out.
    """
    complete = runs.filter(pl.col("complete") & (pl.col("turn_angles").list.len() > 0))
    sharp = complete.with_columns(
        (pl.col("turn_angles").list.eval(pl.element().abs()).list.max() * (180.0 / math.pi)).alias(
            "turn_deg"
        )
    ).with_columns(_turn_bins(bin_width))
    metrics = [
        "mean_cross_track",
        "mean_velocity_error",
        "max_cross_track",
        "angular_effort",
        "time_to_goal",
    ]
    index = ["controller", "gain_set", "robot_model", "turn_lo"]
    long = (
        _by_run(_with_model(sharp.lazy()))
        .select(*index, *metrics, pl.col("arrived").cast(pl.Float64))
        .unpivot(index=index, variable_name="metric", value_name="value")
        .drop_nulls("value")
        .group_by("controller", "gain_set", "robot_model", "metric", "turn_lo", maintain_order=True)
        .agg(
            pl.len().cast(pl.UInt32).alias("n"),
            ordered.total("value").alias("_sum"),
            *_mean_sd("value", "mean"),
        )
        .collect(engine=ENGINE)
    )
    table = _finish(long, [("mean", "n")])
    arrival = pl.col("metric") == "arrived"
    table = table.with_columns(
        pl.when(arrival)
        .then(_wilson(pl.col("_sum"), pl.col("n"), "low"))
        .otherwise(pl.col("mean_ci_low"))
        .alias("ci_low"),
        pl.when(arrival)
        .then(_wilson(pl.col("_sum"), pl.col("n"), "high"))
        .otherwise(pl.col("mean_ci_high"))
        .alias("ci_high"),
        pl.when(arrival).then(pl.lit("arrival_rate")).otherwise(pl.col("metric")).alias("metric"),
        (pl.col("turn_lo") + bin_width).alias("turn_hi"),
        (pl.col("turn_lo") + bin_width / 2).alias("turn_deg"),
    ).select(
        "controller",
        "gain_set",
        "robot_model",
        "metric",
        "turn_lo",
        "turn_hi",
        "turn_deg",
        "n",
        "mean",
        "ci_low",
        "ci_high",
    )
    sentence = (
        f"each run is binned by its sharpest turn, in {bin_width:g}° bins; intervals are 95 % "
        "Student-t intervals over runs (Wilson for the arrival rate)"
    )
    table = table.sort("controller", "gain_set", "robot_model", "metric", "turn_lo")
    return _models_shown(table), sentence


# --------------------------------------------------------------------------- output


def markdown(df: pl.DataFrame, *, digits: int = 4) -> str:
    """A GitHub-flavoured markdown table of ``df`` (floats to ``digits`` significant digits)."""

    def cell(v: object) -> str:
        if v is None:
            return "–"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.{digits}g}"
        return str(v)

    head = "| " + " | ".join(df.columns) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    rows = ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.iter_rows()]
    return "\n".join([head, rule, *rows])
