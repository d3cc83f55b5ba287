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
  95 % Student-t interval over runs (mean ± t_{0.975, n−1}·s/√n); for a quantity that is never
  negative whose t-interval would reach below 0, the interval on a log scale (x̄ ÷× exp(t s /
  (√n x̄)), the delta method); none for fewer than 5 runs (:data:`MIN_RUNS_FOR_INTERVAL`).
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
the tests recompute both from a trace (``tests/trace_reference.py``) to check a log.
The polars pipelines are lazy; only the tiny per-group tables are finished eagerly (the
t-quantiles depend on each group's size).

**p95 of |T|** comes from the legs' |T| histograms (bins of relative width 2^-8, each
standing for its middle): the order statistics of the pooled samples are located exactly in
the merged histogram and interpolated linearly, as polars' ``quantile(0.95, "linear")`` does on
the samples, so it differs from that by at most half a bin, 2^-9 = 0.2 % (checked by
``tests/test_analysis.py``). Every other column equals the trace-based computation to 1e-9
(``tests/logs/test_lean.py``).

Bit for bit. The tables depend on the runs alone, not on how a sweep was partitioned or its
log laid out (one file, shards, threads): means over runs take the runs sorted by run id
(then log), the histograms behind p95 are merged as integer counts, every float mean and
standard deviation of a group reduces the group's values in that row order (:mod:`wpsim.ordered`:
polars' own ``mean()`` in a ``group_by`` may merge partial sums in an order that varies between
runs), and aggregations run on polars' in-memory engine (:data:`ENGINE`). The intervals'
quantiles are scipy's (``scipy.stats``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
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
#: Default turn-bin width, degrees.
BIN_WIDTH = 10.0


# --------------------------------------------------------------------------- statistics


def _t_table(sizes: Sequence[int]) -> pl.DataFrame:
    """t_{0.975, n−1} (``scipy.stats.t.ppf``) for each sample size n ≥ 2 in ``sizes`` (null
    for n < 2)."""
    from scipy.stats import t

    values = sorted({int(n) for n in sizes if n is not None})
    df = np.array(values, dtype=np.float64) - 1.0
    quantiles = t.ppf(0.975, np.where(df >= 1.0, df, np.nan))
    return pl.DataFrame(
        {"_n": values, "_t": pl.Series(quantiles, dtype=pl.Float64).fill_nan(None)},
        schema={"_n": pl.UInt32, "_t": pl.Float64},
    )


#: The fewest runs a group's interval is given for. With fewer, the t-quantile (12.7 at n = 2,
#: 3.18 at n = 4) makes an interval wider than the data's range, reaching below 0 for
#: quantities that cannot, and a bootstrap of n <= 4 values has at most 35 distinct means: the
#: tables give no interval and the report says why.
MIN_RUNS_FOR_INTERVAL = 5


def _with_t_interval(lf: pl.LazyFrame, name: str, n: str) -> pl.LazyFrame:
    """Add ``<name>_ci_low`` / ``_ci_high`` from columns name, ``<name>_sd``, ``<name>_min``
    and ``n`` and the joined ``_t`` column: the 95 % Student-t interval over runs; for a
    quantity that is never negative (``_min`` >= 0) whose t-interval would reach below 0, the
    interval of the mean on a log scale instead (delta method, sd(log x̄) ≈ s / (√n x̄): x̄
    divided and multiplied by exp(t s / (√n x̄)), which stays above 0 and tends to the
    t-interval as the relative error shrinks); none (null) below
    :data:`MIN_RUNS_FOR_INTERVAL` runs."""
    mean, sd = pl.col(name), pl.col(f"{name}_sd")
    half = pl.col("_t_" + n) * sd / pl.col(n).cast(pl.Float64).sqrt()
    log_scale = (pl.col(f"{name}_min") >= 0) & (mean - half < 0) & (mean > 0)
    factor = (half / mean).exp()
    few = pl.col(n) < MIN_RUNS_FOR_INTERVAL
    low = pl.when(few).then(None).when(log_scale).then(mean / factor).otherwise(mean - half)
    high = pl.when(few).then(None).when(log_scale).then(mean * factor).otherwise(mean + half)
    return lf.with_columns(low.alias(f"{name}_ci_low"), high.alias(f"{name}_ci_high")).drop(
        f"{name}_sd", f"{name}_min"
    )


def _wilson(k: pl.Expr, n: pl.Expr, which: str) -> pl.Expr:
    """Wilson score interval bound (``which`` = "low" or "high") for k successes of n (95 %)."""
    from scipy.stats import norm

    z = float(norm.ppf(0.975))
    nf = n.cast(pl.Float64)
    p = k.cast(pl.Float64) / nf
    z2 = z * z
    centre = (p + z2 / (2 * nf)) / (1 + z2 / nf)
    half = z * (p * (1 - p) / nf + z2 / (4 * nf * nf)).sqrt() / (1 + z2 / nf)
    return centre - half if which == "low" else centre + half


def _by_run(lf: pl.LazyFrame, *more: str) -> pl.LazyFrame:
    """``lf`` sorted by run id (then log, then ``more``): the order means over runs take."""
    names = lf.collect_schema().names()
    return lf.sort("run", *(["source"] if "source" in names else []), *more)


def _mean_sd(column: str, name: str) -> list[pl.Expr]:
    """``name`` = mean of ``column``, ``name_sd`` its standard deviation and ``name_min`` its
    least value, which :func:`_finish` turns into an interval (:func:`_with_t_interval`)."""
    return [
        ordered.mean(column).alias(name),
        ordered.std(column).alias(f"{name}_sd"),
        pl.col(column).min().alias(f"{name}_min"),
    ]


def _with_ci(*names: str) -> tuple[str, ...]:
    """Each of ``names`` followed by its ``_ci_low`` and ``_ci_high``."""
    return tuple(f"{c}{s}" for c in names for s in ("", "_ci_low", "_ci_high"))


_ARRIVAL = ("n_arrived", "arrival_rate", "arrival_ci_low", "arrival_ci_high")


def _arrival_columns() -> list[pl.Expr]:
    """``arrival_rate`` = n_arrived / n_runs with its Wilson interval."""
    k, n = pl.col("n_arrived"), pl.col("n_runs")
    return [
        (k.cast(pl.Float64) / n).alias("arrival_rate"),
        _wilson(k, n, "low").alias("arrival_ci_low"),
        _wilson(k, n, "high").alias("arrival_ci_high"),
    ]


def _finish(df: pl.DataFrame, columns: Sequence[str], keys: Sequence[str]) -> pl.DataFrame:
    """The table of ``df`` (one row per group of ``keys``): each ``<name>``/``<name>_sd`` pair
    of :func:`_mean_sd` turned into ``<name>_ci_low``/``_ci_high``, a t-interval over
    ``n_runs`` (over ``n_arrived`` for ``time_to_goal``), with the arrival rate and its Wilson
    interval; ``columns`` in that order, sorted by ``keys``, ``robot_model`` only if needed."""
    t_columns = [
        (c[: -len("_sd")], "n_arrived" if c == "time_to_goal_sd" else "n_runs")
        for c in df.columns
        if c.endswith("_sd")
    ]
    lf = df.lazy().with_columns(_arrival_columns())
    for n in sorted({n for _, n in t_columns}):
        table = _t_table(df[n].to_list()).rename({"_n": n, "_t": "_t_" + n}).lazy()
        lf = lf.join(table.with_columns(pl.col(n).cast(df.schema[n])), on=n, how="left")
    for name, n in t_columns:
        lf = _with_t_interval(lf, name, n)
    return _models_shown(lf.select(columns).collect(engine=ENGINE).sort(keys))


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
    from wpsim.legs import hist_value, merge_histograms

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
    seg = grouped_segments(runs, bin_width)
    per_segment = leg_stretches(runs, legs).join(seg, on=["source", "run", "k"], how="inner")
    if safety:
        dt = _with_source(runs.lazy()).select("source", "run", "dt").collect()
        per_segment = per_segment.join(dt, on=["source", "run"], how="left").with_columns(
            (pl.col("samples_outside_corridor") * pl.col("dt")).alias("seg_out_t")
        )
    return summarise_turns(runs, per_segment, _turn_p95(legs, seg, per_segment), safety=safety)


#: The groups of :func:`turn_table`.
TURN_KEYS = ("controller", "gain_set", "robot_model", "turn_lo", "turn_hi")


def grouped_segments(runs: pl.DataFrame, bin_width: float) -> pl.DataFrame:
    """The turn segments of :func:`segments` (``source``, ``run``, ``k``, :data:`TURN_KEYS`)
    with ``group`` (UInt32), a number per group of :data:`TURN_KEYS`."""
    keys = list(TURN_KEYS)
    return (
        segments(runs, bin_width=bin_width)
        .select("source", "run", "k", *keys)
        .collect()
        .with_columns(pl.struct(keys).rank("dense").cast(pl.UInt32).alias("group"))
    )


def summarise_turns(
    runs: pl.DataFrame, per_segment: pl.DataFrame, p95: pl.DataFrame, *, safety: bool
) -> pl.DataFrame:
    """:func:`turn_table` from its turn segments ``per_segment`` (:func:`grouped_segments`
    joined with each segment's ``samples``, ``sum_t`` mm, ``sum_dv`` mm/s, ``max_t`` mm and
    ``effort`` rad/s; with ``safety`` also its safety columns and ``seg_out_t`` s) and the
    ``p95_abs_cross_track`` of each group of :data:`TURN_KEYS` in ``p95``: eq. 12 and 13 per
    segment, averaged per run and bin, then over the runs, with the intervals."""
    keys = list(TURN_KEYS)
    per_segment = per_segment.with_columns(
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
            *(_safety_per_run() if safety else ()),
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
            *(_safety_per_group() if safety else ()),
        )
        .collect(engine=ENGINE)
    )
    columns = (*with_model_column(TURN_COLUMNS), *(TURN_SAFETY_COLUMNS if safety else ()))
    return _finish(groups.join(p95, on=keys, how="left"), columns, keys)


def _turn_p95(legs: Legs, seg: pl.DataFrame, per_segment: pl.DataFrame) -> pl.DataFrame:
    """``p95_abs_cross_track`` (mm) per group of :data:`TURN_KEYS`: the 0.95-quantile of |T|
    over the pooled samples of the group's legs (:func:`pooled_quantile`)."""
    group_ids = seg.select(*TURN_KEYS, "group").unique()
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
    *_with_ci(*_SAFETY_T),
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


#: Column order of :func:`turn_table` (``robot_model`` follows ``gain_set`` when shown).
TURN_COLUMNS: tuple[str, ...] = (
    *("controller", "gain_set", "turn_lo", "turn_hi", "n_runs", "n_segments", "n_samples"),
    *_with_ci("mean_cross_track", "mean_velocity_error", "angular_effort"),
    *("max_abs_cross_track", "p95_abs_cross_track", *_ARRIVAL),
    *_with_ci("time_to_goal"),
)

#: Column order of :func:`scenario_table` (``robot_model`` follows ``gain_set`` when shown).
SCENARIO_COLUMNS: tuple[str, ...] = (
    *("controller", "gain_set", "scenario", "n_runs"),
    *_with_ci("mean_cross_track", "mean_velocity_error", "mean_max_cross_track"),
    "max_cross_track",
    *_with_ci("angular_effort"),
    *_ARRIVAL,
    *_with_ci("time_to_goal"),
)


#: The run-level safety columns of :func:`scenario_table` with ``safety`` (after
#: :data:`SCENARIO_COLUMNS`): means over runs with t-intervals, and the largest values.
_SCENARIO_SAFETY_T = ("mean_path_deviation", "time_outside_corridor", "distance_outside_corridor")
SCENARIO_SAFETY_COLUMNS: tuple[str, ...] = (
    *_with_ci(*_SCENARIO_SAFETY_T),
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
        .collect(engine=ENGINE)
    )
    columns = (*with_model_column(SCENARIO_COLUMNS), *(SCENARIO_SAFETY_COLUMNS if safety else ()))
    return _finish(grouped, columns, keys)


#: The per-run columns of :func:`trace_metrics`.
TRACE_METRICS: tuple[str, ...] = (
    "distance_travelled",
    "distance_cross_track",
    "omega_saturation",
    "trace_samples",
)


def trace_metrics(runs: pl.DataFrame, trace: pl.LazyFrame) -> pl.DataFrame:
    """Per complete run of ``runs`` (``run``, and ``source`` if ``runs`` has it), from the
    trace ``trace`` of its log (:meth:`wpsim.logs.Log.trace`; every logged sample, so a log
    traced every K-th step gives these over those samples):

    - ``distance_travelled``: Σ_i |p_{i+1} − p_i| over consecutive samples, mm;
    - ``distance_cross_track``: the cross-track error weighted by distance travelled,
      Σ_i ½ (|T_i| + |T_{i+1}|) |p_{i+1} − p_i| / ``distance_travelled``, mm (T of eq. 9; the
      trapezoid rule for ∫|T| ds / ∫ds along the robot's path; null for a robot that did not
      move). Eq. 12 is a time average: a robot that slows down or turns in place where T is
      small lowers it; this one counts each mm driven once, however slowly;
    - ``omega_saturation``: the share of samples at which the law's ω (``omega_cmd``, before
      the limits) is at or beyond ω_max (the run's ``omega_max``), a fraction: the soft limit
      clips ω there; a law that chatters (ω flipping between ±ω_max) has it near 1;
    - ``trace_samples``: the samples these are over.

    ``trace`` needs the columns ``run``, ``step``, ``x``, ``y``, ``cross_track`` and
    ``omega_cmd``. The sums run in step order within a run (numpy, the same bits every time).
    """
    keyed = "source" in runs.columns
    keys = ["source", "run"] if keyed else ["run"]
    done = runs.filter(pl.col("complete")).select(*keys, "omega_max")
    rows = (
        trace.select(*keys, "step", "x", "y", "cross_track", "omega_cmd")
        .join(done.lazy().select(keys), on=keys, how="semi")
        .collect(engine=ENGINE)
        .sort(*keys, "step")
    )
    from wpsim.kernel import fmath

    if rows.height == 0:
        return done.select(keys).with_columns(
            pl.lit(0.0).alias("distance_travelled"),
            pl.lit(None, pl.Float64).alias("distance_cross_track"),
            pl.lit(None, pl.Float64).alias("omega_saturation"),
            pl.lit(0, pl.Int64).alias("trace_samples"),
        )
    change = np.zeros(rows.height, dtype=bool)
    change[0] = True
    for k in keys:  # a new run starts where any key changes (rows sorted by the keys)
        v = rows[k].to_numpy()
        change[1:] |= v[1:] != v[:-1]
    ident = np.cumsum(change) - 1
    first = rows.filter(pl.Series(change)).select(keys)
    x, y = rows["x"].to_numpy(), rows["y"].to_numpy()
    t = np.abs(rows["cross_track"].to_numpy())
    n = int(ident.max()) + 1
    same = ident[1:] == ident[:-1]
    ds = np.where(same, fmath.hypot(np.diff(x), np.diff(y)), 0.0)
    weighted = 0.5 * (t[:-1] + t[1:]) * ds
    dist = np.bincount(ident[1:], weights=ds, minlength=n)
    num = np.bincount(ident[1:], weights=weighted, minlength=n)
    limit = (
        rows.select(keys)
        .join(done, on=keys, how="left", maintain_order="left")["omega_max"]
        .to_numpy()
    )
    at_limit = np.abs(rows["omega_cmd"].to_numpy()) >= limit
    samples = np.bincount(ident, minlength=n)
    sat = np.bincount(ident, weights=at_limit.astype(np.float64), minlength=n) / samples
    with np.errstate(invalid="ignore", divide="ignore"):
        dct = np.where(dist > 0, num / dist, np.nan)
    measured = first.with_columns(
        pl.Series("distance_travelled", dist),
        pl.Series("distance_cross_track", dct).fill_nan(None),
        pl.Series("omega_saturation", sat),
        pl.Series("trace_samples", samples.astype(np.int64)),
    )
    return done.select(keys).join(measured, on=keys, how="left", maintain_order="left")


def run_means(runs: pl.DataFrame, keys: Sequence[str], columns: Sequence[str]) -> pl.DataFrame:
    """Per group of ``keys`` of ``runs`` (one row per run; the rows of a group reduced in
    run-id order, :func:`_by_run`), the mean over runs of each per-run value of ``columns``
    with its 95 % interval as every table here gives it (Student-t over the runs that have a
    value; on a log scale for a quantity that is never negative whose t-interval would reach
    below 0; none below :data:`MIN_RUNS_FOR_INTERVAL` runs): ``<c>``, ``<c>_ci_low``,
    ``<c>_ci_high`` and ``<c>_n`` (runs with a value; nulls and NaNs are skipped). With an
    ``arrived`` column, also ``n_arrived``, ``arrival_rate`` and its Wilson interval
    (``arrival_ci_low``, ``arrival_ci_high``). Columns: ``keys``, ``n_runs``, then those;
    sorted by ``keys``. Units are the columns'."""
    keys = list(keys)
    values = [pl.col(c).fill_nan(None).alias(c) for c in columns]
    lf = _by_run(runs.lazy().with_columns(values))
    has_arrived = "arrived" in runs.columns
    grouped = (
        lf.group_by(keys, maintain_order=True)
        .agg(
            pl.len().cast(pl.UInt32).alias("n_runs"),
            *(pl.col(c).count().cast(pl.UInt32).alias(f"{c}_n") for c in columns),
            *(e for c in columns for e in _mean_sd(c, c)),
            *([pl.col("arrived").sum().cast(pl.UInt32).alias("n_arrived")] if has_arrived else []),
        )
        .collect(engine=ENGINE)
    )
    out = grouped.lazy()
    if has_arrived:
        out = out.with_columns(_arrival_columns())
    for c in columns:
        n = f"{c}_n"
        table = _t_table(grouped[n].to_list()).rename({"_n": n, "_t": "_t_" + n}).lazy()
        out = _with_t_interval(
            out.join(table.with_columns(pl.col(n).cast(pl.UInt32)), on=n, how="left"), c, n
        ).drop("_t_" + n)
    parts = ("", "_ci_low", "_ci_high", "_n")
    order = [*keys, "n_runs", *(f"{c}{s}" for c in columns for s in parts)]
    if has_arrived:
        order += list(_ARRIVAL)
    return out.select(order).collect(engine=ENGINE).sort(keys)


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
