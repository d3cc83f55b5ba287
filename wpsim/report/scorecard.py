"""The scorecard of ``wpsim evaluate``: controllers ranked on a benchmark suite beside the
built-ins, as HTML and Markdown, built from the logs alone (and each evaluated controller's
record of what went wrong, :class:`wpsim.evaluation.runs.Evaluated`); nothing here simulates.

What it holds (:func:`build_card`), in order; the definitions are in docs/evaluate.md:

- **What to cite**: the suite's version and digest, wpsim's version and commit, the lock
  file's sha256, the key of the built-ins' results.
- **Failures** of the controllers evaluated (the runs named, the reason), when there are any.
- **Rankings** on the suite's test set, one table per metric of :data:`METRICS`, the ideal and
  the realistic robot side by side: the mean over runs with its 95 % interval
  (:func:`wpsim.analysis.run_means`), the rank by the mean, and the difference to the best
  controller paired by polyline (the same polylines for every controller) with its interval;
  a metric constant by construction for a controller (:func:`wpsim.report.tables.
  constant_metrics`) is marked and not ranked.
- **Error against turn angle** (eq. 12 per turn, :func:`wpsim.analysis.turn_table`), one
  panel per robot model, the evaluated controllers beside the built-ins.
- **Chattering**: the share of steps at which ω is at its limit, flagged in words.
- **The paper's four trajectories**: eq. 12 and eq. 13 over the suite's start headings.
- **The worst runs**, drawn beside the paper's new law on the same polyline.
- **The verdict** in words at the top (:func:`verdicts`), computed from the numbers.

Units: mm, mm/s, rad/s, s; turn angles in degrees; shares in %.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wpsim import analysis
from wpsim.digests import file_sha256
from wpsim.evaluation.runs import Builtins, Evaluated, Failure, safe_name
from wpsim.evaluation.suite import Suite
from wpsim.report import figures as figs
from wpsim.report import render
from wpsim.report.model import FigureRef, InputFile, Report, Reproducibility, Section, Table
from wpsim.report.reproducibility import lock_rows, versions
from wpsim.report.tables import constant_metrics, controller_rank
from wpsim.report.text import INTERVALS, num, short_list
from wpsim.sweep.provenance import git_commit

__all__ = [
    "METRICS",
    "REFERENCE",
    "BuiltCard",
    "CardData",
    "Metric",
    "build_card",
    "load_card_data",
    "rankings",
    "verdicts",
]


@dataclass(frozen=True, slots=True)
class Metric:
    """A ranked metric: the per-run column, its title and unit, the digits shown, whether
    higher is better, and what it is (for the caption)."""

    column: str
    title: str
    unit: str
    digits: int = 2
    higher_better: bool = False
    scale: float = 1.0
    about: str = ""

    @property
    def label(self) -> str:
        return f"{self.title} ({self.unit})" if self.unit else self.title


#: The ranked metrics, in the card's order (per-run values of the runs table, and of
#: :func:`wpsim.analysis.trace_metrics`).
METRICS: tuple[Metric, ...] = (
    Metric(
        "mean_cross_track",
        "eq. 12, mean |T| over time",
        "mm",
        about="eq. 12 of a run (Σ|T_i| / n), the paper's cross-track objective",
    ),
    Metric(
        "distance_cross_track",
        "|T| per distance travelled",
        "mm",
        about=(
            "Σ ½(|T_i| + |T_i+1|)·|p_i+1 − p_i| / Σ|p_i+1 − p_i| over the logged samples "
            "(wpsim.analysis.trace_metrics): eq. 12 weighted by distance instead of time, so "
            "slowing down or turning in place where T is small does not lower it"
        ),
    ),
    Metric(
        "mean_velocity_error",
        "eq. 13, mean |v − v_r|",
        "mm/s",
        about="eq. 13 of a run, the paper's velocity objective",
    ),
    Metric("max_cross_track", "max |T| of a run", "mm", 1, about="the largest |T| of a run"),
    Metric(
        "arrival_rate",
        "arrival rate",
        "%",
        1,
        higher_better=True,
        scale=100.0,
        about="share of runs that reached the last waypoint by t_max (Wilson interval)",
    ),
    Metric(
        "time_to_goal",
        "time to goal",
        "s",
        1,
        about="of the runs that arrived (interval over those runs)",
    ),
    Metric(
        "max_corner_cut",
        "deepest corner cut of a run",
        "mm",
        1,
        about="inside a turn, the deepest over a run's turns (docs/safety.md)",
    ),
    Metric(
        "max_overshoot",
        "deepest overshoot of a run",
        "mm",
        1,
        about="outside a turn, the deepest over a run's turns (docs/safety.md)",
    ),
    Metric(
        "time_outside_corridor",
        "time outside the corridor",
        "s",
        about="time farther than the corridor's half-width from the path (docs/safety.md)",
    ),
    Metric(
        "angular_effort",
        "angular effort Σ|Δω|",
        "rad/s",
        0,
        about="Σ|ω_i − ω_i−1| of the applied ω over a run; it grows with chattering",
    ),
    Metric(
        "omega_saturation",
        "steps with ω at its limit",
        "%",
        1,
        scale=100.0,
        about=(
            "share of the logged samples at which the law's ω is at or beyond ω_max "
            "(wpsim.analysis.trace_metrics)"
        ),
    ),
)
_BY_COLUMN = {m.column: m for m in METRICS}
#: Per-run mean columns (all but the arrival rate, which run_means gives from ``arrived``).
_MEANS = tuple(m.column for m in METRICS if m.column != "arrival_rate")
#: The metrics a controller can make constant by its construction alone, which the card marks
#: and does not rank when every run of a controller under a model has one value: eq. 13 (a law
#: that always commands v = v_r has no velocity error). Any other metric that is the same in
#: every run (never outside the corridor: 0 s) is a result, and ranked.
_BY_CONSTRUCTION = ("mean_velocity_error",)
#: The built-in the turn-angle verdict compares with: the paper's new law (eq. 8).
REFERENCE = "new"
#: A controller "chatters" under a model when ω is at its limit on more than this share of
#: steps.
CHATTER_SHARE = 0.5
#: The worst runs drawn per controller and robot model.
WORST_RUNS = 3
MODEL_WORDS = {"ideal": "the ideal robot", "realistic": "the realistic robot"}
_RUN_COLUMNS = (
    "run",
    "scenario",
    "path",
    "seed",
    "controller",
    "gain_set",
    "robot_model",
    "start_heading",
    "waypoints_x",
    "waypoints_y",
    "turn_angles",
    "omega_max",
    "v_ref",
    "dt",
    "t_max",
    "complete",
    "arrived",
    "mean_cross_track",
    "mean_velocity_error",
    "max_cross_track",
    "time_to_goal",
    "max_corner_cut",
    "max_overshoot",
    "time_outside_corridor",
    "angular_effort",
)


def _model_words(model: str) -> str:
    return MODEL_WORDS.get(model, f"the {model} robot")


# --------------------------------------------------------------------------- data


@dataclass(eq=False)
class CardData:
    """What the card is made of, read from the logs.

    Attributes:
        suite: the suite.
        builtins: the built-ins' results.
        evaluated: the records of the controllers evaluated.
        gain_set: the gain set ranked ("default" or "tuned").
        runs: one row per complete run of every log (``source`` the log's index, ``part``
            "paper" or "test", ``evaluated``), with the metrics of :data:`METRICS`.
        legs: the logs' per-leg statistics (``source`` as in ``runs``).
        logs: the log paths, by ``source``.
    """

    suite: Suite
    builtins: Builtins
    evaluated: tuple[Evaluated, ...]
    gain_set: str
    runs: pl.DataFrame
    legs: Any
    logs: list[str]
    _logs: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        """The evaluated controllers' names."""
        return [e.name for e in self.evaluated]

    def ranked(self, part: str = "test") -> pl.DataFrame:
        """The runs of ``part`` at the ranked gain set: each built-in's and each evaluated
        controller's, but those of a controller under a robot model where it failed (a
        controller that never arrives has complete runs with eq. 12 near 0: not a result)."""
        runs = self.runs.filter((pl.col("part") == part) & (pl.col("gain_set") == self.gain_set))
        for c in self.names:
            for model in self.suite.robot_models:
                if self.fatal(c, model, part):
                    runs = runs.filter(
                        (pl.col("controller") != c) | (pl.col("robot_model") != model)
                    )
        return runs

    def log(self, source: int) -> Any:
        from wpsim.logs import open_log

        path = self.logs[source]
        if path not in self._logs:
            self._logs[path] = open_log(path)
        return self._logs[path]

    def fatal(self, controller: str, model: str, part: str = "test") -> list[Failure]:
        """The fatal failures of ``controller`` under ``model`` on ``part`` at the ranked gain
        set, and its tuning's failure."""
        out = []
        for e in self.evaluated:
            if e.name != controller:
                continue
            for f in e.failures:
                if not f.fatal:
                    continue
                if f.kind == "tuning failed" or (
                    f.robot_model == model and f.part == part and f.gain_set == self.gain_set
                ):
                    out.append(f)
        return out


def _part(runs: pl.DataFrame) -> pl.Expr:
    return pl.when(pl.col("seed").is_null()).then(pl.lit("paper")).otherwise(pl.lit("test"))


def load_card_data(
    suite: Suite, builtins: Builtins, evaluated: Sequence[Evaluated], *, gain_set: str
) -> CardData:
    """Read the built-ins' logs and the evaluated controllers' logs: runs, legs and the
    per-run trace metrics (:func:`wpsim.analysis.trace_metrics`) of the complete runs."""
    from wpsim.logs import Legs, open_log

    if gain_set not in ("default", "tuned"):
        raise ValueError(f"gain_set must be 'default' or 'tuned', got {gain_set!r}")
    own = [p for e in evaluated if not e.builtin for p in e.logs]
    paths = [*builtins.logs, *own]
    evaluated_names = [e.name for e in evaluated]
    parts, legs = [], []
    for i, path in enumerate(paths):
        log = open_log(path)
        src = pl.lit(i, dtype=pl.UInt32).alias("source")
        runs = log.runs.filter(pl.col("complete")).select(_RUN_COLUMNS).with_columns(src)
        if runs.height == 0:
            continue
        measured = analysis.trace_metrics(runs, log.trace().with_columns(src))
        runs = runs.join(measured, on=["source", "run"], how="left")
        parts.append(runs)
        legs.append((i, log.legs()))
    frame = pl.concat(parts, how="vertical_relaxed") if parts else pl.DataFrame()
    frame = frame.with_columns(
        _part(frame).alias("part"),
        pl.col("controller").is_in(evaluated_names).alias("evaluated"),
    )
    return CardData(
        suite=suite,
        builtins=builtins,
        evaluated=tuple(evaluated),
        gain_set=gain_set,
        runs=frame,
        legs=Legs.concat(legs),
        logs=paths,
    )


def _order(names: Sequence[str], first: Sequence[str]) -> list[str]:
    rank = controller_rank()
    rest = sorted((n for n in names if n not in first), key=lambda c: (rank.get(c, len(rank)), c))
    return [*[n for n in first if n in names], *rest]


# --------------------------------------------------------------------------- rankings


def rankings(data: CardData) -> pl.DataFrame:
    """One row per (metric, robot model, controller) of the test set at the ranked gain set:
    ``value``, ``ci_low``, ``ci_high``, ``n`` (runs with a value), ``rank`` (1 = best; null
    when the metric is constant by construction for the controller), ``diff``,
    ``diff_ci_low``, ``diff_ci_high`` (the mean paired difference to the best controller over
    the polylines both have a value for; null for the best and for the arrival rate),
    ``constant``. Units: the metric's (shares as fractions)."""
    runs = data.ranked("test")
    keys = ["controller", "gain_set", "robot_model"]
    means = analysis.run_means(runs, keys, _MEANS)
    rows = []
    for model in sorted(means["robot_model"].unique().to_list()):
        mine = means.filter(pl.col("robot_model") == model)
        # per robot model: pure pursuit's eq. 13 is 0 under the ideal robot only
        constant = constant_metrics(
            runs.filter(pl.col("robot_model") == model), {c: c for c in _BY_CONSTRUCTION}
        )
        for m in METRICS:
            if m.column == "arrival_rate":
                sub = mine.select(
                    *keys,
                    pl.col("arrival_rate").alias("value"),
                    pl.col("arrival_ci_low").alias("ci_low"),
                    pl.col("arrival_ci_high").alias("ci_high"),
                    pl.col("n_runs").cast(pl.UInt32).alias("n"),
                )
            else:
                sub = mine.select(
                    *keys,
                    pl.col(m.column).alias("value"),
                    pl.col(f"{m.column}_ci_low").alias("ci_low"),
                    pl.col(f"{m.column}_ci_high").alias("ci_high"),
                    pl.col(f"{m.column}_n").alias("n"),
                )
            const = [
                (constant.get((c, g), {}).get(m.column) is not None)
                for c, g in zip(sub["controller"], sub["gain_set"], strict=True)
            ]
            sub = sub.with_columns(
                pl.lit(m.column).alias("metric"), pl.Series("constant", const, pl.Boolean)
            )
            ranked = sub.filter(~pl.col("constant") & pl.col("value").is_not_null())
            order = ranked.sort(
                "value", "controller", descending=[m.higher_better, False], nulls_last=True
            )
            # equal means share a rank (1, 1, 3): "min" ranking
            score = order["value"].rank("min", descending=m.higher_better).cast(pl.Int64)
            rank = dict(zip(order["controller"].to_list(), score.to_list(), strict=True))
            sub = sub.with_columns(
                pl.col("controller")
                .replace_strict(rank, default=None, return_dtype=pl.Int64)
                .alias("rank")
            )
            best = order["controller"][0] if order.height else None
            sub = sub.join(_paired(runs, m, model, best), on="controller", how="left")
            rows.append(sub)
    columns = [
        "metric",
        "robot_model",
        "controller",
        "gain_set",
        "value",
        "ci_low",
        "ci_high",
        "n",
        "rank",
        "constant",
        "diff",
        "diff_ci_low",
        "diff_ci_high",
    ]
    if not rows:
        return pl.DataFrame(schema=dict.fromkeys(columns, pl.Null))
    return pl.concat([r.select(columns) for r in rows], how="vertical_relaxed")


def _paired(runs: pl.DataFrame, m: Metric, model: str, best: str | None) -> pl.DataFrame:
    """``controller``, ``diff``, ``diff_ci_low``, ``diff_ci_high``: the mean over polylines of
    the controller's value less the best's (same seed), with its interval."""
    empty = pl.DataFrame(
        schema={
            "controller": pl.String,
            "diff": pl.Float64,
            "diff_ci_low": pl.Float64,
            "diff_ci_high": pl.Float64,
        }
    )
    if best is None or m.column == "arrival_rate":
        return empty
    mine = runs.filter(pl.col("robot_model") == model).select(
        "controller", "seed", "run", pl.col(m.column).fill_nan(None).alias("v")
    )
    ref = mine.filter(pl.col("controller") == best).select("seed", pl.col("v").alias("ref"))
    diffs = (
        mine.filter(pl.col("controller") != best)
        .join(ref, on="seed", how="inner")
        .with_columns((pl.col("v") - pl.col("ref")).alias("diff"))
        .drop_nulls("diff")
    )
    if diffs.height == 0:
        return empty
    table = analysis.run_means(diffs, ["controller"], ["diff"])
    return table.select("controller", "diff", "diff_ci_low", "diff_ci_high")


# --------------------------------------------------------------------------- turn angles


def turn_angles(data: CardData) -> pl.DataFrame:
    """Eq. 12 and eq. 13 per turn-angle bin of the test set at the ranked gain set
    (:func:`wpsim.analysis.turn_table`, 10° bins), every robot model (``robot_model`` always
    present); ``turn_mid`` the bin's centre, degrees."""
    runs = data.ranked("test")
    if runs.height == 0:
        return pl.DataFrame()
    table = analysis.turn_table(runs, data.legs)
    if "robot_model" not in table.columns:
        table = table.with_columns(pl.lit("ideal").alias("robot_model"))
    return table.with_columns(((pl.col("turn_lo") + pl.col("turn_hi")) / 2).alias("turn_mid"))


def _bin_ranges(bins: list[tuple[float, float]]) -> str:
    """ "120–140° and 150–170°": consecutive bins (lo, hi) joined."""
    spans: list[list[float]] = []
    for lo, hi in sorted(bins):
        if spans and math.isclose(spans[-1][1], lo):
            spans[-1][1] = hi
        else:
            spans.append([lo, hi])
    texts = [f"{lo:g}–{hi:g}°" for lo, hi in spans]
    return texts[0] if len(texts) == 1 else ", ".join(texts[:-1]) + " and " + texts[-1]


def turn_verdict(table: pl.DataFrame, controller: str, reference: str, model: str) -> str | None:
    """ "lower eq. 12 than new for turns of 150–170° under the realistic robot; higher for
    120–130°; no difference at 95 % elsewhere" from the per-turn table: a bin is lower (higher)
    where the controller's 95 % interval lies wholly below (above) the reference's; None when
    either has no bins with intervals."""
    cols = ["turn_lo", "turn_hi", "mean_cross_track_ci_low", "mean_cross_track_ci_high"]
    mine = table.filter((pl.col("controller") == controller) & (pl.col("robot_model") == model))
    ref = table.filter((pl.col("controller") == reference) & (pl.col("robot_model") == model))
    both = mine.select(cols).join(ref.select(cols), on=["turn_lo", "turn_hi"], suffix="_ref")
    both = both.drop_nulls()
    if both.height == 0:
        return None
    lower, higher, same = [], [], []
    for r in both.iter_rows(named=True):
        b = (r["turn_lo"], r["turn_hi"])
        if r["mean_cross_track_ci_high"] < r["mean_cross_track_ci_low_ref"]:
            lower.append(b)
        elif r["mean_cross_track_ci_low"] > r["mean_cross_track_ci_high_ref"]:
            higher.append(b)
        else:
            same.append(b)
    where = f"under {_model_words(model)}"
    if not lower and not higher:
        return (
            f"{controller}: eq. 12 per turn no different from {reference}'s at 95 % for turns "
            f"of {_bin_ranges(same)} {where}"
        )
    parts = []
    if lower:
        parts.append(f"lower eq. 12 than {reference} for turns of {_bin_ranges(lower)} {where}")
    if higher:
        word = "higher" if lower else f"higher eq. 12 than {reference}"
        parts.append(f"{word} for turns of {_bin_ranges(higher)}" + ("" if lower else f" {where}"))
    if same:
        parts.append(f"no difference at 95 % for {_bin_ranges(same)}")
    return f"{controller}: " + "; ".join(parts)


# --------------------------------------------------------------------------- verdicts


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _value_text(row: dict[str, Any], m: Metric) -> str:
    s = m.scale
    v, lo, hi = row["value"], row["ci_low"], row["ci_high"]
    text = num(None if v is None else v * s, m.digits)
    if lo is not None and hi is not None:
        text += f" [{num(lo * s, m.digits)}, {num(hi * s, m.digits)}]"
    return text + (f" {m.unit}" if m.unit else "")


def chattering(data: CardData) -> pl.DataFrame:
    """Per (controller, robot model) of the test set at the ranked gain set: the mean share of
    steps with ω at its limit (``omega_saturation``, a fraction) and ``chatters`` (above
    :data:`CHATTER_SHARE`)."""
    runs = data.ranked("test")
    if runs.height == 0:
        return pl.DataFrame()
    table = analysis.run_means(runs, ["controller", "robot_model"], ["omega_saturation"])
    return table.select(
        "controller",
        "robot_model",
        "omega_saturation",
        (pl.col("omega_saturation") > CHATTER_SHARE).alias("chatters"),
    )


def _chatter_sentence(controller: str, table: pl.DataFrame) -> str | None:
    mine = {
        r["robot_model"]: r["omega_saturation"]
        for r in table.filter(pl.col("controller") == controller).iter_rows(named=True)
        if r["omega_saturation"] is not None
    }
    if not mine:
        return None
    flagged = [m for m, v in mine.items() if v > CHATTER_SHARE]
    parts = [
        f"{v:.0%}{' of the steps' if i == 0 else ''} under {_model_words(m)}"
        for i, (m, v) in enumerate(sorted(mine.items()))
    ]
    shares = " and ".join(parts)
    if flagged:
        where = " and ".join(_model_words(m) for m in sorted(flagged))
        return (
            f"{controller} chatters under {where}: the law asks for ω at or beyond ω_max on "
            f"most steps ({shares}), so ω flips between its limits"
        )
    return f"{controller} does not chatter: ω is at its limit on {shares}"


def verdicts(
    data: CardData,
    ranks: pl.DataFrame,
    turns: pl.DataFrame,
    chatter: pl.DataFrame,
) -> list[str]:
    """The card's findings in words, computed from the tables (module docstring): per
    evaluated controller its failures, its rank on eq. 12 (and per distance travelled when
    that ranks it otherwise) under each robot model, where it beats or trails the paper's new
    law by turn angle, whether it chatters, whether it arrives, and what tuning changed."""
    out: list[str] = []
    eq12, dist = _BY_COLUMN["mean_cross_track"], _BY_COLUMN["distance_cross_track"]
    for e in data.evaluated:
        c = e.name
        out += _failure_sentences(e)
        for model in data.suite.robot_models:
            if data.fatal(c, model):
                continue
            mine = ranks.filter((pl.col("controller") == c) & (pl.col("robot_model") == model))
            for m in (eq12, dist):
                row = mine.filter(pl.col("metric") == m.column)
                if row.height == 0 or row["rank"][0] is None:
                    continue
                r = row.row(0, named=True)
                field_ = ranks.filter(
                    (pl.col("metric") == m.column)
                    & (pl.col("robot_model") == model)
                    & pl.col("rank").is_not_null()
                )
                n = field_.height
                best = field_.sort("rank", "controller").row(0, named=True)
                tied = field_.filter((pl.col("rank") == r["rank"]) & (pl.col("controller") != c))[
                    "controller"
                ].to_list()
                tie = f" (tied with {', '.join(sorted(tied))})" if tied else ""
                if m is dist:
                    rank12 = mine.filter(pl.col("metric") == eq12.column)["rank"][0]
                    if rank12 == r["rank"]:
                        continue
                    lead = f"{c}: per distance travelled it ranks {_ordinal(r['rank'])} of {n}{tie}"
                    tail = " (eq. 12 averages over time: slowing down where T is small lowers it)"
                else:
                    lead = f"{c} ranks {_ordinal(r['rank'])} of {n}{tie} on eq. 12"
                    tail = ""
                against = (
                    "the best"
                    if r["rank"] == 1
                    else f"best {best['controller']} {_value_text(best, m)}" + _gap_text(r, m)
                )
                out.append(
                    f"{lead} under {_model_words(model)}: {_value_text(r, m)}; {against}{tail}"
                )
            if c != REFERENCE and turns.height:
                sentence = turn_verdict(turns, c, REFERENCE, model)
                if sentence:
                    out.append(sentence)
        sentence = _chatter_sentence(c, chatter)  # None where it has no result
        if sentence:
            out.append(sentence)
        late = [f for f in e.failures if f.kind == "timed out"]
        if late:
            total = sum(f.n_runs for f in late)
            where = ", ".join(
                f"{f.n_runs} {f.part} run(s) under {_model_words(f.robot_model)}" for f in late
            )
            out.append(f"{c} did not arrive in {total} run(s): {where} (the worst runs, drawn)")
        if data.gain_set == "tuned":
            out += _tuning_sentences(data, c)
    return out


def _gap_text(row: dict[str, Any], m: Metric) -> str:
    d, lo, hi = row.get("diff"), row.get("diff_ci_low"), row.get("diff_ci_high")
    if d is None:
        return ""
    s = m.scale
    if lo is not None and hi is not None and lo <= 0 <= hi:
        word = "no different at 95 %"
    else:
        word = "worse" if (d > 0) != m.higher_better else "better"
    interval = f" [{num(lo * s, m.digits)}, {num(hi * s, m.digits)}]" if lo is not None else ""
    return f" (paired difference {d * s:+.{m.digits}f}{interval}: {word})"


def _failure_sentences(e: Evaluated) -> list[str]:
    """One sentence per kind of fatal failure of ``e``: how many runs, where, an example."""
    out = []
    kinds: dict[str, list[Failure]] = {}
    for f in e.failures:
        if f.fatal:
            kinds.setdefault(f.kind, []).append(f)
    for kind, found in kinds.items():
        if kind == "tuning failed":
            out.append(
                f"{e.name}: the tuning on the training set failed ({found[0].reason}): no result"
            )
            continue
        where = "; ".join(
            f"{f.n_runs or 'some'} {f.part} run(s) under {_model_words(f.robot_model)}"
            for f in found
        )
        named = [(f, p) for f in found for r, p, _ in f.runs if r >= 0]
        example = f", e.g. {named[0][1]} ({named[0][0].robot_model})" if named else ""
        if kind == "never arrives":
            out.append(f"{e.name} never arrives: no run reached its last waypoint ({where})")
            continue
        verb = "raised" if kind == "raised" else "returned a non-finite command"
        reason = found[0].reason if kind == "raised" else "v or ω NaN or infinite"
        out.append(
            f"{e.name} {verb} ({reason}) in {where}{example}: no result there; every other "
            "controller's results are unaffected"
        )
    return out


def _tuning_sentences(data: CardData, controller: str) -> list[str]:
    runs = data.runs.filter((pl.col("part") == "test") & (pl.col("controller") == controller))
    if runs.filter(pl.col("gain_set") == "tuned").height == 0:
        return []
    table = analysis.run_means(runs, ["gain_set", "robot_model"], ["mean_cross_track"])
    out = []
    for model in data.suite.robot_models:
        rows = {
            r["gain_set"]: r
            for r in table.filter(pl.col("robot_model") == model).iter_rows(named=True)
        }
        if "default" in rows and "tuned" in rows:
            a, b = rows["default"]["mean_cross_track"], rows["tuned"]["mean_cross_track"]
            out.append(
                f"{controller}: tuning on the training set took eq. 12 on the test set from "
                f"{num(a)} mm (default gains) to {num(b)} mm under {_model_words(model)}"
            )
    return out


# --------------------------------------------------------------------------- sections


def _cite_section(data: CardData, command: str) -> Section:
    s = data.suite
    sha, dirty = git_commit()
    from wpsim import __version__

    lock = dict(lock_rows())
    rows = [
        ("suite", s.label),
        ("suite digest (sha256)", s.digest),
        ("suite file", s.source),
        ("wpsim version", __version__),
        ("git commit", sha + ("+dirty" if dirty == "true" else "")),
        ("lock file", lock.get("lock file", "none")),
        ("environment", lock.get("environment", "–")),
        ("built-ins' results", os.fspath(data.builtins.directory)),
    ]
    pin = s.published
    paragraphs = [
        f"Cite: wpsim {__version__}, benchmark suite {s.label} (sha256 {s.digest[:16]}…), "
        f"{lock.get('lock file', 'no lock file')}.",
    ]
    if pin is not None and pin != s.digest:
        paragraphs.append(
            f"This suite names the published version {s.version}, whose digest is {pin}: it "
            "has been changed, so its results are not those of the published suite."
        )
    return Section(
        key="cite",
        title="What to cite",
        paragraphs=tuple(paragraphs),
        tables=(Table(("what", "value"), tuple(rows), key="cite"),),
        command=command,
    )


def _suite_section(data: CardData) -> Section:
    s = data.suite
    paper = s.sweep("paper", ("new",))
    test = s.sweep("test", ("new",))
    train = s.training_paths()
    tune = s.tune_config("new", out=".")
    seeds = test.seeds
    seed_text = (
        f"{seeds.start}:{seeds.stop}" if isinstance(seeds, range) else short_list(list(seeds))
    )
    models = ", ".join(s.robot_models)
    return Section(
        key="suite",
        title=f"The suite ({s.label})",
        paragraphs=(
            f"{s.description}." if s.description else "",
            f"Every controller runs the paper's four trajectories (turn-45, turn-90, turn-135, "
            f"complex) from {len(paper.heading_offsets)} start headings, and {len(seeds)} random "
            f"polylines of the test set (seeds {seed_text}, polyline k from "
            f"numpy.random.default_rng(k)), under the robot models {models}: "
            f"{s.runs_per_controller()} runs at a gain set. dt {paper.dts[0]:g} s, tolerance "
            f"{paper.tolerances[0]:g} mm, corridor half-width {paper.corridor:g} mm, trace "
            f"{paper.trace}. The test set is held out from every tuning: `--tune` (and the "
            f"built-ins' tuned gains) tune on {len(train)} other polylines "
            f"({tune.algorithm}, {tune.evaluations} evaluations of {tune.n_particles} "
            f"particles, seed {tune.seed}, under the {tune.robot_model.label} robot).",
        ),
    )


#: Runs named per failure in the card's table (the record keeps up to NAMED_RUNS).
SHOWN_RUNS = 5


def _failures_section(data: CardData) -> Section | None:
    failures = [f for e in data.evaluated for f in e.failures]
    if not failures:
        return None
    rows = []
    for f in failures:
        named = [(r, p, w) for r, p, w in f.runs if r >= 0]
        runs = ", ".join(f"{p} (run {r})" for r, p, _ in named[:SHOWN_RUNS])
        if len(named) > SHOWN_RUNS or f.n_runs > len(named):
            runs += f", … ({f.n_runs} in all)"
        reason = named[0][2] if named else f.reason
        rows.append(
            (
                f.controller,
                f.kind,
                f.part,
                f.robot_model or "–",
                f.gain_set or "–",
                str(f.n_runs) if f.n_runs else "–",
                runs or "–",
                reason,
            )
        )
    return Section(
        key="failures",
        title="Failures",
        paragraphs=(
            "What went wrong with the controllers evaluated. A run that raised or returned a "
            "non-finite command stopped its sweep; every run the sweep had not completed was "
            "then simulated again alone, and those that fail are named with the reason (the "
            "first one's shown; the record evaluation.json beside the logs names up to "
            "20). Runs that did not arrive are read from the logs. A controller with no result "
            "under a robot model (it raised, returned a non-finite command or never arrived) "
            "is not ranked there. Each controller runs in sweeps of its own, so no failure "
            "touches another controller's results.",
        ),
        tables=(
            Table(
                ("controller", "what", "part", "robot model", "gains", "runs", "e.g.", "reason"),
                tuple(rows),
                align="lllllrll",
                key="failures",
            ),
        ),
    )


def _rank_tables(data: CardData, ranks: pl.DataFrame) -> Section:
    models = list(data.suite.robot_models)
    tables = []
    names = ranks["controller"].unique().to_list() if ranks.height else []
    order = _order(names, data.names)
    for m in METRICS:
        mine = ranks.filter(pl.col("metric") == m.column)
        by = {(r["controller"], r["robot_model"]): r for r in mine.iter_rows(named=True)}
        first = models[0]

        def key(c: str, first: str = first, by: dict = by) -> tuple[int, int]:
            r = by.get((c, first))
            rank = r["rank"] if r is not None and r["rank"] is not None else 10**6
            return rank, order.index(c)

        shown = sorted(
            [c for c in order if any((c, mo) in by for mo in models) or c in data.names], key=key
        )
        rows = []
        for c in shown:
            label = f"{c} (evaluated)" if c in data.names else c
            cells: list[str] = [label]
            for model in models:
                r = by.get((c, model))
                fatal = data.fatal(c, model)
                if r is None:
                    cells += ["–", f"failed: {fatal[0].kind}" if fatal else "–", "–"]
                    continue
                rank = "–" if r["rank"] is None else str(r["rank"])
                value = (
                    _value_text(r, m).removesuffix(f" {m.unit}") if m.unit else _value_text(r, m)
                )
                if r["constant"]:
                    value += " (constant)"
                if r["rank"] == 1:
                    diff = "best"
                elif r["diff"] is None or r["constant"]:
                    diff = "–"
                else:
                    gap = _gap_text(r, m)
                    diff = gap.removeprefix(" (paired difference ").removesuffix(")")
                cells += [rank, value, diff]
            rows.append(tuple(cells))
        header = ["controller"]
        for model in models:
            header += [f"{model}: rank", f"{model}: mean [95 % CI]", f"{model}: vs best"]
        tables.append(
            Table(
                tuple(header),
                tuple(rows),
                align="l" + "rrl" * len(models),
                caption=(
                    f"{m.about[:1].upper()}{m.about[1:]}. Test set, {data.gain_set} gains; "
                    f"{'higher' if m.higher_better else 'lower'} is better. "
                    + (
                        "vs best: the mean difference to the best controller over the "
                        "polylines both ran (paired), with its 95 % interval."
                        if m.column != "arrival_rate"
                        else "Wilson score intervals."
                    )
                ),
                key=f"rank-{m.column}",
                title=m.label,
            )
        )
    return Section(
        key="rankings",
        title="Rankings on the test set",
        paragraphs=(
            f"Every controller on the suite's {len(data.suite.test.value('seeds'))} held-out "
            f"polylines at its {data.gain_set} gains, ranked by the mean over runs (1 = best) "
            f"under each robot model; {INTERVALS}. A metric constant by construction for a "
            "controller (pure pursuit drives at v_r, so its eq. 13 is 0) is marked and not "
            "ranked.",
        ),
        tables=tuple(tables),
    )


def _turn_section(data: CardData, turns: pl.DataFrame, fig_dir: Path) -> Section | None:
    if turns.height == 0:
        return None
    models = list(data.suite.robot_models)
    fig, axes = figs.new_figure(ncols=len(models), width=5.2 * len(models), height=4.0)
    names = _order(turns["controller"].unique().to_list(), data.names)
    rank = {c: i for i, c in enumerate(names)}
    for ax, model in zip(axes[0], models, strict=True):
        mine = turns.filter(pl.col("robot_model") == model).with_columns(
            pl.col("controller").replace_strict(rank, return_dtype=pl.Int64).alias("_o")
        )
        figs.error_vs_turn_angle(
            ax,
            mine.sort("_o", "turn_lo"),
            x="turn_mid",
            y="mean_cross_track",
            lo="mean_cross_track_ci_low",
            hi="mean_cross_track_ci_high",
            ylabel="eq. 12 per turn (mm)",
            title=_model_words(model),
        )
        figs.log_scale(ax, "y")
    figs.save(fig, fig_dir, "turn-angle")
    return Section(
        key="turn-angle",
        title="Error against turn angle",
        paragraphs=(
            "Eq. 12 of each turn of the test set (the samples from the switch to waypoint k to "
            "the switch to waypoint k + 1), averaged per run and bin, then over runs "
            f"(wpsim.analysis.turn_table, 10° bins); bands: {INTERVALS}.",
        ),
        figures=(
            FigureRef(
                "turn-angle",
                "eq. 12 per turn against turn angle, per robot model",
                f"The evaluated controllers beside the built-ins, {data.gain_set} gains.",
            ),
        ),
    )


def _chatter_section(data: CardData, chatter: pl.DataFrame) -> Section | None:
    if chatter.height == 0:
        return None
    models = list(data.suite.robot_models)
    by = {(r["controller"], r["robot_model"]): r for r in chatter.iter_rows(named=True)}
    names = _order(chatter["controller"].unique().to_list(), data.names)
    rows = []
    for c in names:
        cells = [f"{c} (evaluated)" if c in data.names else c]
        for model in models:
            r = by.get((c, model))
            if r is None or r["omega_saturation"] is None:
                cells.append("–")
            else:
                flag = " chatters" if r["chatters"] else ""
                cells.append(f"{r['omega_saturation']:.0%}{flag}")
        rows.append(tuple(cells))
    test = data.suite.sweep("test", ("new",))
    realistic = [m for m in test.models() if not m.is_ideal]
    notes = []
    if realistic and realistic[0].encoder_ticks:
        robot = test.robot
        tick = (
            2
            * math.pi
            * (robot.wheel_diameter / 2)
            / (realistic[0].encoder_ticks * robot.wheel_track)
        )
        notes.append(
            f"Why a law chatters under {_model_words(realistic[0].label)}: its heading comes "
            f"from encoders of {realistic[0].encoder_ticks} ticks per turn, so one tick of one "
            f"wheel moves it by {tick * 1e3:.1f} mrad; a law whose ω answers a heading error "
            f"with a gain above ω_max / {tick * 1e3:.1f} mrad = {robot.omega_max / tick:.0f} "
            "rad/s per rad (eq. 8's k2·v_r at the paper's gains is 1834) jumps to ±ω_max on a "
            "single tick."
        )
    return Section(
        key="chattering",
        title="Chattering",
        paragraphs=(
            "The share of logged steps at which the law's ω is at or beyond ω_max (the soft "
            "limit clips it), the mean over the test set's runs; above "
            f"{CHATTER_SHARE:.0%} the controller is flagged: ω flips between its limits "
            "(bang-bang), which the angular effort shows too.",
        ),
        tables=(
            Table(
                ("controller", *(f"{m}: steps with ω at its limit" for m in models)),
                tuple(rows),
                align="l" + "r" * len(models),
                key="chattering",
            ),
        ),
        notes=tuple(notes),
    )


def paper_table(data: CardData) -> pl.DataFrame:
    """Eq. 12 and eq. 13 per (controller, robot model, scenario) of the paper's trajectories
    at the ranked gain set, means over the suite's start headings with intervals."""
    runs = data.ranked("paper")
    if runs.height == 0:
        return pl.DataFrame()
    return analysis.run_means(
        runs,
        ["controller", "robot_model", "scenario"],
        ["mean_cross_track", "mean_velocity_error"],
    )


def _paper_section(data: CardData, table: pl.DataFrame) -> Section | None:
    if table.height == 0:
        return None
    scenarios = [s for s in ("turn-45", "turn-90", "turn-135", "complex") if s in table["scenario"]]
    models = list(data.suite.robot_models)
    names = _order(table["controller"].unique().to_list(), data.names)
    by = {
        (r["controller"], r["robot_model"], r["scenario"]): r for r in table.iter_rows(named=True)
    }
    tables = []
    for column, what, unit in (
        ("mean_cross_track", "eq. 12", "mm"),
        ("mean_velocity_error", "eq. 13", "mm/s"),
    ):
        rows = []
        for c in names:
            cells = [f"{c} (evaluated)" if c in data.names else c]
            for model in models:
                for s in scenarios:
                    r = by.get((c, model, s))
                    if r is None:
                        cells.append("–")
                        continue
                    lo, hi = r[f"{column}_ci_low"], r[f"{column}_ci_high"]
                    cell = num(r[column])
                    if lo is not None and hi is not None:
                        cell += f" [{num(lo)}, {num(hi)}]"
                    cells.append(cell)
            rows.append(tuple(cells))
        header = ("controller", *(f"{m}: {s}" for m in models for s in scenarios))
        tables.append(
            Table(
                header,
                tuple(rows),
                align="l" + "r" * (len(header) - 1),
                caption=(
                    f"{what} ({unit}) on the paper's trajectories, the mean over "
                    f"{len(data.suite.paper.value('heading_offsets'))} start headings with its "
                    f"95 % interval; {data.gain_set} gains."
                ),
                key=f"paper-{column}",
            )
        )
    return Section(
        key="paper",
        title="The paper's four trajectories",
        paragraphs=(
            "Table III's trajectories (turns of 45°, 90° and 135° with 500 mm legs, and the "
            "complex one) under each robot model.",
        ),
        tables=tuple(tables),
    )


def _worst(data: CardData) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """(controller, robot model, rows) of the worst test runs of each evaluated controller
    under each model: those that did not arrive first, then by eq. 12, at most
    :data:`WORST_RUNS`."""
    runs = data.ranked("test")
    out = []
    for c in data.names:
        for model in data.suite.robot_models:
            mine = runs.filter((pl.col("controller") == c) & (pl.col("robot_model") == model))
            if mine.height == 0:
                continue
            worst = mine.sort(
                "arrived", "mean_cross_track", descending=[False, True], nulls_last=True
            ).head(WORST_RUNS)
            out.append((c, model, list(worst.iter_rows(named=True))))
    return out


def _traces(data: CardData, rows: Sequence[dict[str, Any]]) -> dict[tuple[int, int], pl.DataFrame]:
    """The trace (``step``, ``x``, ``y``) of each of ``rows`` (``source``, ``run``), by
    (source, run): one scan of each log."""
    out: dict[tuple[int, int], pl.DataFrame] = {}
    wanted: dict[int, set[int]] = {}
    for r in rows:
        wanted.setdefault(int(r["source"]), set()).add(int(r["run"]))
    for source, ids in wanted.items():
        frame = (
            data.log(source)
            .trace()
            .filter(pl.col("run").is_in(sorted(ids)))
            .select("run", "step", "x", "y")
            .collect()
            .sort("run", "step")
        )
        for (run,), part in frame.group_by("run"):
            out[(source, int(run))] = part  # type: ignore[arg-type]
    return out


def _worst_section(data: CardData, fig_dir: Path) -> Section | None:
    chosen = _worst(data)
    if not chosen:
        return None
    runs = data.ranked("test")
    refs: dict[tuple[str, int], dict[str, Any]] = {}
    for _, model, rows in chosen:
        for r in rows:
            ref = runs.filter(
                (pl.col("controller") == REFERENCE)
                & (pl.col("robot_model") == model)
                & (pl.col("seed") == r["seed"])
            )
            if ref.height:
                refs[(model, int(r["seed"]))] = ref.row(0, named=True)
    traces = _traces(data, [r for _, _, rows in chosen for r in rows] + list(refs.values()))
    figures = []
    for c in data.names:
        mine = [(model, rows) for name, model, rows in chosen if name == c]
        if not mine:
            continue
        fig, axes = figs.new_figure(
            ncols=WORST_RUNS, nrows=len(mine), width=3.4 * WORST_RUNS, height=3.2 * len(mine)
        )
        captions = []
        for row, (model, rows) in enumerate(mine):
            for col, r in enumerate(rows):
                drawn = {c: traces[(int(r["source"]), int(r["run"]))]}
                ref = refs.get((model, int(r["seed"])))
                if ref is not None and c != REFERENCE:
                    drawn[REFERENCE] = traces[(int(ref["source"]), int(ref["run"]))]
                figs.trajectories(
                    axes[row][col],
                    np.column_stack([r["waypoints_x"], r["waypoints_y"]]),
                    drawn,
                    title=f"{r['path']} ({model})",
                    legend=col == 0 and row == 0,
                )
                arrived = "arrived" if r["arrived"] else "did not arrive"
                captions.append(
                    f"{r['path']} under {_model_words(model)}: eq. 12 "
                    f"{num(r['mean_cross_track'])} mm, max |T| {num(r['max_cross_track'], 1)} "
                    f"mm, {arrived}"
                )
            for col in range(len(rows), WORST_RUNS):
                axes[row][col].set_visible(False)
        stem = f"worst-{safe_name(c)}"
        figs.save(fig, fig_dir, stem)
        figures.append(
            FigureRef(
                stem,
                f"the worst test runs of {c}",
                f"The {WORST_RUNS} worst test runs of {c} per robot model (those that did not "
                f"arrive first, then by eq. 12), beside {REFERENCE} on the same polyline, from "
                "the logged trace: " + "; ".join(captions) + ".",
            )
        )
    return Section(
        key="worst",
        title="The worst runs",
        paragraphs=("The runs each evaluated controller does worst on, drawn from its log.",),
        figures=tuple(figures),
    )


# --------------------------------------------------------------------------- the card


@dataclass(frozen=True, slots=True)
class BuiltCard:
    """What :func:`build_card` wrote and computed: the report, its folder, the two pages, the
    figure files, and the tables (polars)."""

    report: Report
    directory: Path
    html: Path
    markdown: Path
    figures: tuple[Path, ...]
    rankings: pl.DataFrame
    turns: pl.DataFrame
    paper: pl.DataFrame
    chattering: pl.DataFrame
    runs: pl.DataFrame
    verdicts: tuple[str, ...]


def _inputs(data: CardData) -> tuple[InputFile, ...]:
    known = {
        os.fspath(data.builtins.directory / f["file"]): f
        for f in data.builtins.manifest.get("logs", ())
    }
    out = []
    for path in data.logs:
        f = known.get(os.fspath(path))
        size = f["bytes"] if f else os.path.getsize(path)
        digest = f["sha256"] if f else file_sha256(path)
        kind = "built-ins' sweep" if f else "sweep log"
        out.append(InputFile(os.fspath(path), kind, int(size), digest))
    return tuple(out)


def build_card(
    suite: Suite,
    builtins: Builtins,
    evaluated: Sequence[Evaluated],
    out_dir: str | os.PathLike[str],
    *,
    gain_set: str = "default",
    command: str = "",
) -> BuiltCard:
    """Write the scorecard (``index.html``, ``README.md``, ``figures/``) into ``out_dir`` from
    the logs of ``builtins`` and ``evaluated`` (module docstring)."""
    directory = Path(out_dir)
    fig_dir = directory / render.FIGURE_DIR
    fig_dir.mkdir(parents=True, exist_ok=True)
    data = load_card_data(suite, builtins, evaluated, gain_set=gain_set)
    ranks = rankings(data)
    turns = turn_angles(data)
    chatter = chattering(data)
    paper = paper_table(data)
    lines = verdicts(data, ranks, turns, chatter)
    with figs.literal_text():
        sections = [
            _cite_section(data, command),
            _failures_section(data),
            _rank_tables(data, ranks),
            _turn_section(data, turns, fig_dir),
            _chatter_section(data, chatter),
            _paper_section(data, paper),
            _worst_section(data, fig_dir),
            _suite_section(data),
        ]
    shown = tuple(s for s in sections if s is not None)
    names = ", ".join(data.names)
    sha, dirty = git_commit()
    seeds = (
        ("test set polylines", _seeds(suite.test.value("seeds"))),
        ("training set polylines", _seeds(suite.training.value("seeds"))),
        ("optimiser", str(suite.tuning.value("seed"))),
        ("robot-model noise", str(suite.settings.value("noise_seed"))),
    )
    report = Report(
        name=directory.name,
        title=f"wpsim scorecard: {names} on suite {suite.label}",
        summary=(
            f"{names} evaluated on the benchmark suite {suite.label} (sha256 "
            f"{suite.digest[:16]}…) beside the built-in controllers at their {gain_set} gains, "
            "built from the sweep logs alone. Units: mm, mm/s, rad/s, s.",
        ),
        sections=shown,
        reproducibility=Reproducibility(
            versions=versions(),
            git_commit=sha + ("+dirty" if dirty == "true" else ""),
            seeds=seeds,
            inputs=_inputs(data),
            command=command,
            lock=lock_rows(),
        ),
        glance=tuple(lines) or ("No finding: no controller has results on this suite.",),
    )
    html_path, md_path = directory / "index.html", directory / "README.md"
    html_path.write_text(render.to_html(report), encoding="utf-8")
    md_path.write_text(render.to_markdown(report), encoding="utf-8")
    written = tuple(
        fig_dir / f"{f.stem}{ext}" for f in report.figures() for ext in (".png", ".svg")
    )
    return BuiltCard(
        report=report,
        directory=directory,
        html=html_path,
        markdown=md_path,
        figures=written,
        rankings=ranks,
        turns=turns,
        paper=paper,
        chattering=chatter,
        runs=data.runs,
        verdicts=tuple(lines),
    )


def _seeds(seeds: Sequence[int]) -> str:
    if isinstance(seeds, range) and len(seeds) > 2:
        return f"{seeds.start}:{seeds.stop} ({len(seeds)} polylines)"
    return short_list([str(s) for s in seeds], 12)
