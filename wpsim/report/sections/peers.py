"""Beyond the paper: every controller of the random sweep on the same polylines, at its
default and at its tuned gains (point A of its own tuning on other random polylines, by the
optimiser its tuning summary names): whole-run metrics (:func:`wpsim.analysis.scenario_table`)
and the breakdown by turn-angle bin (:func:`wpsim.analysis.turn_table`), with 95 % intervals
over runs (:data:`wpsim.report.text.INTERVALS`). A metric a controller holds constant by
construction (pure pursuit's eq. 13) is marked and never ranked."""

from __future__ import annotations

import shlex

import polars as pl

from wpsim import analysis
from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.jobs import peer_tuning_paths, recorded_command
from wpsim.report.model import FigureRef, Section, Table
from wpsim.report.sections._random import random_caption, random_missing
from wpsim.report.sections._tuned import tuning_algorithms
from wpsim.report.tables import WHOLE_METRICS, constant_metrics, peer_order
from wpsim.report.text import INTERVALS, ci_text, num, sig
from wpsim.tune.mopso import ALGORITHM_LABELS, DEFAULT_ALGORITHM

FIGURES: tuple[str, ...] = ("peers-turn-angle",)

TITLE = "Every controller on random sharp-turn polylines, with default and tuned gains"


def build(ctx: Context) -> Section:
    runs = ctx.inputs.random_runs()
    logs = ctx.inputs.logs_of(runs)
    command = recorded_command(logs, ctx.job.peer_sweep)
    if runs.height == 0:
        return Section("peers", TITLE, missing=random_missing(ctx), command=command)
    missing: list[str] = []
    tuned = bool((runs["gain_set"] == "tuned").any())
    shown = list(dict.fromkeys(peer_order(runs.select("controller", "gain_set"))["controller"]))
    if not tuned:
        words = shlex.split(ctx.job.peer_sweep)  # it reads the tunings of its controllers
        at = words.index("--controllers") + 1 if "--controllers" in words else 0
        first, *rest = words[at].split(",") if at else shown
        also = f", and the same with --controller {', '.join(rest)}" if rest else ""
        both = f"; `{ctx.job.reproduce}` does both" if ctx.job.reproduce else ""
        missing.append(
            "tuned gains: no random run has the gain set 'tuned' (tune each controller: "
            f"`{ctx.job.peer_tune_for(first)}`{also}; then run `{ctx.job.peer_sweep}`{both})"
        )
    ctx.note("comparing every controller and gain set (wpsim.analysis.scenario_table)")
    whole = peer_order(analysis.scenario_table(runs))
    constant = constant_metrics(runs, WHOLE_METRICS)
    tables = [_whole_table(whole, runs, constant)]
    figures: list[FigureRef] = []
    algorithms = tuning_algorithms(logs, ALGORITHM_LABELS[DEFAULT_ALGORITHM])
    agg, how, more = ctx.turns()
    missing += [m for m in more if m not in missing]
    if agg is not None:
        table, figure = _per_turn(ctx, agg, how, runs, algorithms, constant)
        tables.append(table)
        figures.append(figure)
    n_paths = peer_tuning_paths(logs, ctx.job.peer_tune_paths)
    tuned_text = (
        f"'tuned' is point A of its own tuning, by {algorithms}, on {n_paths} other random "
        "sharp-turn polylines (least mean square of eq. 12 and eq. 13, min–max normalised over "
        f"its Pareto front; `{ctx.job.peer_tune_for(shown[0])}` for {shown[0]}). Point A "
        "trades eq. 12 against eq. 13, so tuned gains are not better on both: read the two "
        "columns together."
        if tuned
        else "no gain set of these runs is 'tuned'."
    )
    paragraphs = (
        "Every controller on the same polylines, robot limits, time step and metrics. "
        "'default' is a controller's documented default gains (the paper's point A for "
        "standard and new); " + tuned_text,
        "From these runs: " + _findings(whole, constant) + ".",
    )
    return Section(
        "peers",
        TITLE,
        paragraphs=paragraphs,
        tables=tuple(tables),
        figures=tuple(figures),
        command=command,
        missing=tuple(missing),
        verdicts=(_glance(whole, constant, runs),),
    )


def _whole_table(
    whole: pl.DataFrame, runs: pl.DataFrame, constant: dict[tuple[str, str], dict[str, float]]
) -> Table:
    """Whole runs per controller and gain set (``whole``, from ``runs``), with the gains; a
    metric in ``constant`` (:func:`~wpsim.report.tables.constant_metrics`) is marked."""
    gain_text = {}
    for r in (
        runs.group_by("controller", "gain_set")
        .agg(pl.col("gain_names").first(), pl.col("gains").unique().alias("sets"))
        .iter_rows(named=True)
    ):
        sets = r["sets"]
        gain_text[(r["controller"], r["gain_set"])] = (
            ", ".join(f"{n} {sig(v)}" for n, v in zip(r["gain_names"], sets[0], strict=False))
            if len(sets) == 1
            else f"{len(sets)} sets"
        )

    def cell(r: dict, name: str, digits: int = 2) -> str:
        same = name in constant.get((r["controller"], r["gain_set"]), {})
        return ci_text(r, name, digits, constant=same)

    rows = tuple(
        (
            r["controller"],
            r["gain_set"],
            gain_text.get((r["controller"], r["gain_set"]), ""),
            str(r["n_runs"]),
            cell(r, "mean_cross_track"),
            cell(r, "mean_velocity_error"),
            cell(r, "mean_max_cross_track"),
            num(r["max_cross_track"]),
            f"{r['n_arrived']}/{r['n_runs']}",
            cell(r, "time_to_goal", 1),
            cell(r, "angular_effort"),
        )
        for r in whole.iter_rows(named=True)
    )
    return Table(
        (
            "controller",
            "gains",
            "gain values",
            "runs",
            "eq. 12 (mm) [95 % CI]",
            "eq. 13 (mm/s) [95 % CI]",
            "run's max |T| (mm) [95 % CI]",
            "max |T| (mm)",
            "arrived",
            "time to goal (s) [95 % CI]",
            "angular effort Σ|Δω| (rad/s) [95 % CI]",
        ),
        rows,
        align="lllrrrrrrrr",
        caption="Whole runs, per controller and gain set: means over runs of the per-run "
        "metrics as logged (eq. 12, eq. 13, a run's max |T|, Σ|Δω| over the run) with "
        f"{INTERVALS}; max |T| over every run; time to goal over the arrived runs. "
        "(constant): the same value in every run, by construction of the controller (pure "
        "pursuit drives at v_r, so its eq. 13 is 0), never ranked.",
        key="peers",
    )


def _per_turn(
    ctx: Context,
    agg: pl.DataFrame,
    how: str,
    runs: pl.DataFrame,
    algorithms: str,
    constant: dict[tuple[str, str], dict[str, float]],
) -> tuple[Table, FigureRef]:
    """The per-turn table ``agg`` of every controller and gain set (``how`` defines it) and
    its figure: eq. 12, eq. 13, max |T| and Σ|Δω| per turn against the turn angle."""
    agg = peer_order(agg).with_columns(
        ((pl.col("turn_lo") + pl.col("turn_hi")) / 2).alias("turn_deg")
    )

    def same(r: dict, name: str) -> bool:  # constant over whole runs: in every turn too
        return name in constant.get((r["controller"], r["gain_set"]), {})

    rows = tuple(
        (
            r["controller"],
            r["gain_set"],
            f"{r['turn_lo']:.0f}–{r['turn_hi']:.0f}",
            str(r["n_runs"]),
            ci_text(r, "mean_cross_track", constant=same(r, "mean_cross_track")),
            ci_text(r, "mean_velocity_error", constant=same(r, "mean_velocity_error")),
            num(r["max_abs_cross_track"]),
            num(r["p95_abs_cross_track"]),
            f"{r['n_arrived']}/{r['n_runs']}",
            ci_text(r, "time_to_goal", 1),
            ci_text(r, "angular_effort"),
        )
        for r in agg.iter_rows(named=True)
    )
    table = Table(
        (
            "controller",
            "gains",
            "turn (°)",
            "runs",
            "eq. 12 per turn (mm) [95 % CI]",
            "eq. 13 per turn (mm/s) [95 % CI]",
            "max |T| (mm)",
            "p95 |T| (mm)",
            "arrived",
            "time to goal (s) [95 % CI]",
            "Σ|Δω| per turn (rad/s) [95 % CI]",
        ),
        rows,
        align="lllrrrrrrrr",
        caption="Per controller, gain set and turn-angle bin. "
        + how
        + " max and p95 of |T| over the pooled samples of the turns; Σ|Δω| per turn "
        "includes the step into the turn; arrival and time to goal are those of the "
        "whole runs with a turn in the bin.",
        key="peers-turn-angle",
    )
    fig, axes = figs.new_figure(2, 2, width=10.0, height=7.4)
    panels = (  # column, y label, title, 95 % band
        ("mean_cross_track", "eq. 12 per turn (mm)", "mean cross-track error", True),
        ("mean_velocity_error", "eq. 13 per turn (mm/s)", "mean velocity error", True),
        ("max_abs_cross_track", "max |T| in the turn (mm)", "largest cross-track error", False),
        ("angular_effort", "Σ|Δω| per turn (rad/s)", "angular effort", True),
    )
    for ax, (col, ylabel, ttl, band) in zip(axes.flat, panels, strict=True):
        figs.gain_sets_vs_turn_angle(
            ax,
            agg,
            x="turn_deg",
            y=col,
            lo=f"{col}_ci_low" if band else None,
            hi=f"{col}_ci_high" if band else None,
            ylabel=ylabel,
            title=ttl,
            legend=False,
        )
    figs.log_scale(axes[1, 1])
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=8)
    ctx.save(fig, "peers-turn-angle")
    figure = FigureRef(
        "peers-turn-angle",
        "Every controller against turn angle, default and tuned gains",
        "Dashed: default gains; solid: tuned gains (point A of the controller's own "
        f"tuning by {algorithms}, on other random sharp-turn polylines); bands: 95 % confidence "
        "intervals over runs; angular effort on a log axis. " + how + " " + random_caption(runs),
    )
    return table, figure


#: The whole-run metrics ranked, with their names and units.
_RANKED: tuple[tuple[str, str, str], ...] = (
    ("mean_cross_track", "eq. 12", "mm"),
    ("mean_velocity_error", "eq. 13", "mm/s"),
    ("mean_max_cross_track", "run's max |T|", "mm"),
    ("angular_effort", "angular effort", "rad/s"),
    ("time_to_goal", "time to goal", "s"),
)


def _ranked(
    table: pl.DataFrame, column: str, constant: dict[tuple[str, str], dict[str, float]]
) -> pl.DataFrame:
    """The rows of ``table`` with a value of ``column``, lowest first, without those whose
    ``column`` is constant by construction."""
    keep = [
        column not in constant.get((c, g), {})
        for c, g in zip(table["controller"], table["gain_set"], strict=True)
    ]
    return table.filter(pl.Series(keep, dtype=pl.Boolean) & pl.col(column).is_not_null()).sort(
        column
    )


def _best(
    table: pl.DataFrame,
    column: str,
    label: str,
    unit: str,
    constant: dict[tuple[str, str], dict[str, float]],
) -> str:
    """ "lowest eq. 12 (mm): switching (default) 1.47, then …" over the rows of ``table``."""
    ranked = _ranked(table, column, constant)
    if ranked.height == 0:
        return ""
    parts = [
        f"{r['controller']} ({r['gain_set']}) {num(r[column])}"
        for r in ranked.head(3).iter_rows(named=True)
    ]
    return f"lowest {label} ({unit}): " + ", then ".join(parts)


def _constant_text(constant: dict[tuple[str, str], dict[str, float]]) -> str:
    """ "pure_pursuit (default)'s eq. 13 is 0.00 in every run": the metrics not ranked."""
    labels = {c: label for c, label, _ in _RANKED}
    parts = [
        f"{c} ({g})'s {labels[m]} is {num(v)} in every run"
        for (c, g), metrics in sorted(constant.items())
        for m, v in metrics.items()
        if m in labels
    ]
    if not parts:
        return ""
    return "not ranked, as constant by construction: " + ", ".join(parts)


def _findings(whole: pl.DataFrame, constant: dict[tuple[str, str], dict[str, float]]) -> str:
    """The three best of each whole-run metric (a metric constant by construction not
    ranked), and which runs did not arrive."""
    findings = [
        s
        for s in (
            *(_best(whole, c, label, unit, constant) for c, label, unit in _RANKED),
            _constant_text(constant),
        )
        if s
    ]
    arrival = whole.filter(pl.col("n_arrived") < pl.col("n_runs"))
    findings.append(
        "every controller and gain set reached the goal on every polyline"
        if arrival.height == 0
        else "runs that did not reach the goal: "
        + ", ".join(
            f"{r['controller']} ({r['gain_set']}) {r['n_runs'] - r['n_arrived']} of {r['n_runs']}"
            for r in arrival.iter_rows(named=True)
        )
    )
    return "; ".join(findings)


def _glance(
    whole: pl.DataFrame, constant: dict[tuple[str, str], dict[str, float]], runs: pl.DataFrame
) -> str:
    """The best controller and gain set for each of eq. 12, eq. 13 and a run's max |T| on the
    random polylines, with its interval, for the report's summary."""
    n_paths = runs.select("seed", "path").unique().height
    parts = []
    for column, label, unit in _RANKED[:3]:
        ranked = _ranked(whole, column, constant)
        if ranked.height:
            r = ranked.row(0, named=True)
            parts.append(f"{label} {r['controller']} ({r['gain_set']}) {ci_text(r, column)} {unit}")
    best = "; ".join(parts) if parts else "no metric to rank"
    skipped = _constant_text(constant)
    return (
        f"On {n_paths} random sharp-turn polylines, the lowest {best} (95 % intervals over runs)"
        + (f"; {skipped}" if skipped else "")
        + "."
    )
