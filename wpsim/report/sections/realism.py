"""Under a realistic robot (issue 13, item 8): the paper's Table III, the random sharp-turn
comparison of every controller (default and tuned gains) and its per-turn-angle breakdown, under
the ``ideal`` and the ``realistic`` robot model (:mod:`wpsim.realism`) side by side; the wheel
angular accelerations each controller demands (commanded) and gets (delivered); and whether
gains tuned in the ideal world still win under the realistic model.

Inputs: the robot-model comparisons among the report's sweep logs (those with runs of a model
other than ideal, :attr:`wpsim.report.inputs.Inputs.realism`) and the tunings run under the
realistic model (a tuning summary or log whose record names ``robot_model``). A run's gains are
labelled ``default``, ``tuned (ideal)`` (point A of a tuning under the ideal model, ``wpsim sweep
--tuned``) or ``tuned (realistic)`` (gains equal to point A of a realistic tuning in the inputs).
Each (controller, gains, model, scenario) cell comes from the first log in input order that holds
it (a later log's runs of the cell repeat it with other run ids, hence other noise).

Numbers: eq. 12 (mean |T|, mm) and eq. 13 (mean |v − v_r|, mm/s) per run, averaged over the runs
of a cell; max |T| (mm) averaged over runs; arrival share; time to goal of the arrived runs (s);
the ratio realistic / ideal of the same cell. Wheel angular acceleration (rad/s²): |Δω_i| / dt of
each wheel i between consecutive samples of the trace (eq. 7's wheel speeds; commanded: after the
wheel clip, before the actuators; delivered: what the motors turned), of the nominal run of each
(trajectory, controller); under the ideal model the two are the same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl

from wpsim import analysis, ordered
from wpsim.paper import check_conclusion, table3
from wpsim.report.context import Context
from wpsim.report.inputs import PAPER_SCENARIOS, robot_model_of
from wpsim.report.jobs import MainJob
from wpsim.report.model import Section, Table
from wpsim.report.tables import nominal_runs
from wpsim.report.text import num

__all__ = ["FIGURES", "MODELS", "STEPS", "TITLE", "build", "gain_labels", "realistic_tunings"]

FIGURES: tuple[str, ...] = ()

TITLE = "Under a realistic robot: the comparison redone with actuators, odometry and timing"

#: The robot models compared, in column order.
MODELS: tuple[str, str] = ("ideal", "realistic")

#: The main job's steps (data/main.toml) that make this section's inputs, by role.
STEPS: dict[str, str] = {
    "paper": "paper realism sweep",
    "random": "random realism sweep",
    "random_rtuned": "random realism sweep (realistic-tuned)",
    "tune": "tune {controller} (realistic)",
}

DEFAULT = "default"
TUNED_IDEAL = "tuned (ideal)"
TUNED_REAL = "tuned (realistic)"


def _command(job: MainJob, role: str, controller: str = "new") -> str:
    """The main job's command of ``role`` (:data:`STEPS`), runnable from here
    (:mod:`wpsim.report.jobs`)."""
    if role == "tune":
        return job.for_controller(STEPS["tune"].format(controller="new"), controller)
    return job.step(STEPS[role])


# --------------------------------------------------------------------------- inputs


def realistic_tunings(tunes: Sequence[Any]) -> dict[str, np.ndarray]:
    """Point A's gains (K,) of the last tuning of each controller run under the realistic
    model, by controller."""
    out: dict[str, np.ndarray] = {}
    for t in tunes:
        record = robot_model_of(t)
        if record is None or record.get("name") != "realistic":
            continue
        a = t.point_a
        if a is not None:
            out[t.controller] = np.asarray(a[0], dtype=np.float64)
    return out


def gain_labels(runs: pl.DataFrame, tuned_realistic: dict[str, np.ndarray]) -> pl.DataFrame:
    """``runs`` with a ``gains_label`` column (module docstring); each (controller, gains,
    model, scenario) cell from one log only, the first in input order that holds it (a later
    log's runs of the cell repeat it with other run ids, hence other noise)."""
    labels = []
    for ctrl, gain_set, gains in runs.select("controller", "gain_set", "gains").iter_rows():
        a = tuned_realistic.get(ctrl)
        if gain_set == "default":
            labels.append(DEFAULT)
        elif a is not None and len(gains) == a.size and np.allclose(gains, a, rtol=1e-12, atol=0):
            labels.append(TUNED_REAL)
        elif gain_set == "tuned":
            labels.append(TUNED_IDEAL)
        else:
            labels.append(str(gain_set))
    df = runs.with_columns(pl.Series("gains_label", labels, dtype=pl.String))
    order = {name: i for i, name in enumerate(df["log"].unique(maintain_order=True).to_list())}
    keys = ["controller", "gains_label", "robot_model", "scenario"]
    keys = [k for k in keys if k in df.columns]
    first = (
        df.with_columns(pl.col("log").replace_strict(order, return_dtype=pl.Int64).alias("_o"))
        .group_by(keys)
        .agg(pl.col("_o").min())
    )
    return (
        df.with_columns(pl.col("log").replace_strict(order, return_dtype=pl.Int64).alias("_o"))
        .join(first, on=[*keys, "_o"], how="semi", nulls_equal=True)
        .drop("_o")
    )


# --------------------------------------------------------------------------- build


def build(ctx: Context) -> Section:
    runs = ctx.inputs.realism
    paper_cmd, random_cmd = _command(ctx.job, "paper"), _command(ctx.job, "random")
    if runs is None or runs.height == 0:
        return Section(
            "realism",
            TITLE,
            missing=(
                "runs under both robot models: no sweep log holds runs of the realistic model "
                f"(make them with `{paper_cmd}` and `{random_cmd}`)",
            ),
            command=random_cmd,
        )
    tuned_real = realistic_tunings(ctx.inputs.realism_tunes)
    runs = gain_labels(runs, tuned_real)
    paper = runs.filter(pl.col("scenario").is_in(list(PAPER_SCENARIOS)))
    rand = runs.filter(pl.col("seed").is_not_null())
    missing: list[str] = []
    paragraphs: list[str] = [
        "The same runs under the paper's model (ideal: pose known, commands applied in the "
        "step, control at every step) and under the realistic one (wpsim.realism: wheel "
        "acceleration limit, control period and latency, odometry from quantised, slipping "
        "encoders fused with noisy pose fixes by an EKF; the metrics on the true pose). "
        "Ratio = realistic / ideal of the same cell."
    ]
    tables: list[Table] = []
    notes: list[str] = []
    verdicts: list[str] = []
    if paper.height:
        ctx.note("Table III under both robot models")
        table, text = _table3(paper)
        tables.append(table)
        paragraphs += text
        verdicts += [f"Realistic robot: {t}" for t in text if t.startswith("Under the realistic")]
        ctx.note("reading the wheel speeds of the paper's trajectories")
        accel = _accelerations(ctx, paper)
        if accel is not None:
            tables.append(accel[0])
            paragraphs.append(accel[1])
    else:
        missing.append(f"Table III under both models: run `{_command(ctx.job, 'paper')}`")
    if rand.height:
        ctx.note("the random sharp-turn comparison under both robot models")
        table, text = _random(rand)
        tables.append(table)
        paragraphs += text
        turn = _per_turn(ctx, rand)
        if turn is not None:
            tables.append(turn[0])
            paragraphs.append(turn[1])
        if not (rand["gains_label"] == TUNED_IDEAL).any():
            missing.append(
                "ideal-tuned gains: no run of the comparison has tuned gains (run "
                f"`{_command(ctx.job, 'random')}` after the peer tunings)"
            )
        if not tuned_real:
            missing.append(
                "a tuning under the realistic model: none among the inputs (run "
                f"`{_command(ctx.job, 'tune')}` and `{_command(ctx.job, 'random_rtuned')}`)"
            )
        elif not (rand["gains_label"] == TUNED_REAL).any():
            missing.append(
                "runs at the realistic-tuned gains: none among the inputs (run "
                f"`{_command(ctx.job, 'random_rtuned')}`)"
            )
        cross = _cross_tuning(rand)
        if cross is not None:
            tables.append(cross[0])
            paragraphs += cross[1]
    else:
        missing.append(f"the random comparison under both models: run `{random_cmd}`")
    return Section(
        "realism",
        TITLE,
        paragraphs=tuple(paragraphs),
        tables=tuple(tables),
        command=random_cmd,
        missing=tuple(missing),
        notes=tuple(notes),
        verdicts=tuple(verdicts),
    )


def _ratio(a: float | None, b: float | None) -> float:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or a == 0:
        return math.nan
    return b / a


def _ratio_text(r: float) -> str:
    return "–" if not math.isfinite(r) else f"{r:.2f}×"


# --------------------------------------------------------------------------- Table III


#: Table columns of eq. 12 and eq. 13 under both models and their ratios.
_BOTH_MODELS = (
    "eq. 12 ideal (mm)",
    "eq. 12 realistic (mm)",
    "ratio",
    "eq. 13 ideal (mm/s)",
    "eq. 13 realistic (mm/s)",
    "ratio",
)


def _table3(paper: pl.DataFrame) -> tuple[Table, list[str]]:
    per = {m: table3(paper.filter(pl.col("robot_model") == m)) for m in MODELS}
    rows = []
    keys = per["ideal"].select("scenario", "label", "controller").rows()
    for scenario, label, ctrl in keys:
        cells = {}
        for m in MODELS:
            hit = per[m].filter((pl.col("scenario") == scenario) & (pl.col("controller") == ctrl))
            cells[m] = hit.row(0, named=True) if hit.height else None
        row = [label, ctrl]
        for metric in ("mean_cross_track", "mean_velocity_error"):
            vals = [None if cells[m] is None else cells[m][metric] for m in MODELS]
            row += [num(vals[0]), num(vals[1]), _ratio_text(_ratio(vals[0], vals[1]))]
        arrived = [
            "–" if cells[m] is None else f"{cells[m]['n_arrived']}/{cells[m]['n_runs']}"
            for m in MODELS
        ]
        rows.append((*row, *arrived))
    header = ("trajectory", "controller", *_BOTH_MODELS, "arrived ideal", "arrived realistic")
    n = {m: paper.filter(pl.col("robot_model") == m).height for m in MODELS}
    table = Table(
        header,
        tuple(rows),
        align="llrrrrrrrr",
        caption=(
            "Table III under both robot models: mean over the runs of a cell (the paper's "
            f"gains; {n['ideal']} ideal and {n['realistic']} realistic runs, the start headings "
            "of data/sweeps/paper-realism.toml; under the realistic model each run draws its own "
            "noise)."
        ),
        key="realism-table3",
    )
    text = []
    for m in MODELS:
        if per[m].height == 0:
            continue
        verdict = check_conclusion(per[m])
        fails = [f"{c.scenario} {c.metric}" for c in verdict.failures]
        if verdict.holds:
            text.append(
                f"Under the {m} model the paper's conclusion holds: new < standard in eq. 12 and "
                f"eq. 13 on every trajectory ({len(verdict.comparisons)} comparisons)."
            )
        else:
            text.append(
                f"Under the {m} model the paper's conclusion does not hold: new ≥ standard in "
                f"{len(fails)} of {len(verdict.comparisons)} comparisons ({', '.join(fails)})."
            )
    return table, text


# --------------------------------------------------------------------------- random polylines


def _random_stats(rand: pl.DataFrame) -> pl.DataFrame:
    return (
        rand.group_by("controller", "gains_label", "robot_model")
        .agg(
            pl.len().alias("n_runs"),
            # means over the runs whatever their order (wpsim.ordered)
            ordered.mean("mean_cross_track", ordered=False).alias("ct"),
            ordered.mean("mean_velocity_error", ordered=False).alias("ve"),
            ordered.mean("max_cross_track", ordered=False).alias("max_t"),
            ordered.mean("arrived", ordered=False).alias("arrival"),
            ordered.mean(pl.col("time_to_goal").filter(pl.col("arrived")), ordered=False).alias(
                "ttg"
            ),
        )
        .sort("gains_label", "controller", "robot_model")
    )


def _ranking(stats: pl.DataFrame, label: str, model: str, metric: str) -> list[str]:
    part = stats.filter((pl.col("gains_label") == label) & (pl.col("robot_model") == model))
    return part.sort(metric)["controller"].to_list()


def _random(rand: pl.DataFrame) -> tuple[Table, list[str]]:
    stats = _random_stats(rand)
    ideal = {
        (r["controller"], r["gains_label"]): r
        for r in stats.filter(pl.col("robot_model") == "ideal").iter_rows(named=True)
    }
    rows = []
    for r in stats.iter_rows(named=True):
        base = ideal.get((r["controller"], r["gains_label"]))
        real = r["robot_model"] != "ideal" and base is not None
        rows.append(
            (
                r["controller"],
                r["gains_label"],
                r["robot_model"],
                str(r["n_runs"]),
                num(r["ct"]),
                num(r["ve"]),
                num(r["max_t"]),
                f"{100 * r['arrival']:.1f} %",
                num(r["ttg"]),
                _ratio_text(_ratio(base["ct"], r["ct"])) if real else "",
                _ratio_text(_ratio(base["ve"], r["ve"])) if real else "",
            )
        )
    n_paths = rand.select("seed").unique().height
    table = Table(
        (
            "controller",
            "gains",
            "robot model",
            "runs",
            "eq. 12 (mm)",
            "eq. 13 (mm/s)",
            "max |T| (mm)",
            "arrived",
            "time to goal (s)",
            "eq. 12 ratio",
            "eq. 13 ratio",
        ),
        tuple(rows),
        align="lllrrrrrrrr",
        caption=(
            f"Every controller on {n_paths} random sharp-turn polylines under both models: means "
            "over runs of eq. 12, eq. 13 and a run's max |T|; arrival share; mean time to goal "
            "of the arrived runs. Ratio = realistic / ideal of the same controller and gains."
        ),
        key="realism-random",
    )
    text = []
    for label in (DEFAULT, TUNED_IDEAL, TUNED_REAL):
        for metric, name in (("ct", "eq. 12"), ("ve", "eq. 13")):
            a, b = (_ranking(stats, label, m, metric) for m in MODELS)
            if not a or not b:
                continue
            common = [c for c in a if c in b]
            a2, b2 = common, [c for c in b if c in common]
            verdict = "unchanged" if a2 == b2 else "changes"
            text.append(
                f"Ranking by {name} at {label} gains (best first): ideal {' < '.join(a2)}; "
                f"realistic {' < '.join(b2)} ({verdict})."
            )
    worst = []
    for r in stats.filter(
        (pl.col("robot_model") == "realistic") & (pl.col("gains_label") == DEFAULT)
    ).iter_rows(named=True):
        base = ideal.get((r["controller"], DEFAULT))
        if base is not None:
            worst.append((_ratio(base["ct"], r["ct"]), _ratio(base["ve"], r["ve"]), r))
    if worst:
        worst.sort(key=lambda w: -w[0] if math.isfinite(w[0]) else 0)
        text.append(
            "Degradation at default gains (realistic / ideal, eq. 12 and eq. 13): "
            + "; ".join(
                f"{w[2]['controller']} {_ratio_text(w[0])}, {_ratio_text(w[1])}" for w in worst
            )
            + "."
        )
    return table, text


def _per_turn(ctx: Context, rand: pl.DataFrame) -> tuple[Table, str] | None:
    """Eq. 12 per turn-angle bin (:func:`wpsim.analysis.turn_table`, from the logs' per-leg
    statistics) under both models, for default and ideal-tuned gains."""
    frames = []
    for path in rand["log"].unique(maintain_order=True).to_list():
        log = next(lg for lg in ctx.inputs.sweeps if lg.path == path)
        part = rand.filter(pl.col("log") == path)
        part = part.with_columns(
            (pl.col("gains_label") + "|" + pl.col("robot_model")).alias("gain_set")
        ).drop("log", "gains_label")
        frames.append(analysis.turn_table(part, log.legs()))
    if not frames:
        return None
    t = pl.concat(frames, how="vertical").with_columns(
        pl.col("gain_set").str.split("|").list.get(0).alias("gains_label"),
        pl.col("gain_set").str.split("|").list.get(1).alias("robot_model"),
    )
    keys = ["turn_lo", "turn_hi", "controller", "gains_label"]
    wide = (
        t.filter(pl.col("robot_model").is_in(list(MODELS)))
        .select(*keys, "robot_model", "mean_cross_track", "mean_velocity_error", "n_runs")
        .pivot(on="robot_model", index=keys, values=["mean_cross_track", "mean_velocity_error"])
        .sort("turn_lo", "gains_label", "controller")
    )
    cols = set(wide.columns)
    rows = []
    ratios: dict[str, list[float]] = {}
    for r in wide.iter_rows(named=True):
        ci = r.get("mean_cross_track_ideal") if "mean_cross_track_ideal" in cols else None
        cr = r.get("mean_cross_track_realistic") if "mean_cross_track_realistic" in cols else None
        vi = r.get("mean_velocity_error_ideal") if "mean_velocity_error_ideal" in cols else None
        vr = (
            r.get("mean_velocity_error_realistic")
            if "mean_velocity_error_realistic" in cols
            else None
        )
        ratio = _ratio(ci, cr)
        if r["gains_label"] == DEFAULT:
            ratios.setdefault(r["controller"], []).append(ratio)
        rows.append(
            (
                f"{r['turn_lo']:.0f}–{r['turn_hi']:.0f}",
                r["controller"],
                r["gains_label"],
                num(ci),
                num(cr),
                _ratio_text(ratio),
                num(vi),
                num(vr),
                _ratio_text(_ratio(vi, vr)),
            )
        )
    table = Table(
        ("turn (°)", "controller", "gains", *_BOTH_MODELS),
        tuple(rows),
        align="lllrrrrrr",
        caption=(
            "Per turn-angle bin: eq. 12 and eq. 13 of the segments around each turn "
            "(wpsim.analysis.turn_table, from the logs' per-leg statistics), mean over runs, "
            "under both models."
        ),
        key="realism-turn-angle",
    )
    spans = []
    for ctrl, rs in ratios.items():
        fin = [x for x in rs if math.isfinite(x)]
        if fin:
            spans.append(f"{ctrl} {min(fin):.2f}–{max(fin):.2f}×")
    text = (
        "Eq. 12 ratio realistic / ideal across the turn bins at default gains: "
        + "; ".join(spans)
        + "."
    )
    return table, text


# --------------------------------------------------------------------------- accelerations

_WHEEL = ("wheel_right", "wheel_left")
_DELIVERED = ("wheel_right_delivered", "wheel_left_delivered")


def _accelerations(ctx: Context, paper: pl.DataFrame) -> tuple[Table, str] | None:
    nominal = pl.concat(
        [nominal_runs(paper.filter(pl.col("robot_model") == m)) for m in MODELS],
        how="diagonal_relaxed",
    )
    if nominal.height == 0:
        return None
    try:
        traces = ctx.traces(nominal.select("log", "run"), (*_WHEEL, *_DELIVERED))
    except Exception:  # a log without traces (trace = "none"): say so, below
        traces = {}
    if not traces:
        return None
    rows = []
    peak: dict[tuple[str, str], float] = {}
    for r in nominal.sort("scenario", "controller", "robot_model").iter_rows(named=True):
        tr = traces.get((r["log"], int(r["run"])))
        if tr is None or tr.height < 2:
            continue
        dt = float(r["dt"])
        cmd = _abs_accel(tr, _WHEEL, dt)
        dlv = cmd if r["robot_model"] == "ideal" else _abs_accel(tr, _DELIVERED, dt)
        peak[(r["controller"], r["robot_model"])] = max(
            peak.get((r["controller"], r["robot_model"]), 0.0), float(cmd.max())
        )
        rows.append(
            (
                r["scenario"],
                r["controller"],
                r["robot_model"],
                num(float(cmd.mean()), 1),
                num(float(cmd.max()), 0),
                num(float(dlv.mean()), 1),
                num(float(dlv.max()), 1),
            )
        )
    if not rows:
        return None
    table = Table(
        (
            "trajectory",
            "controller",
            "robot model",
            "commanded mean (rad/s²)",
            "commanded max (rad/s²)",
            "delivered mean (rad/s²)",
            "delivered max (rad/s²)",
        ),
        tuple(rows),
        align="lllrrrr",
        caption=(
            "Wheel angular acceleration |Δω_i|/dt over both wheels and every step of the nominal "
            "run (unperturbed start) of each trajectory and controller, from the logged trace: "
            "commanded = eq. 7's wheel speeds after the wheel clip (under the realistic model "
            "held over each control period, so a change lands in one step), delivered = what "
            "the motors turned (the same under the ideal model). Mean = Σ|Δω_i| / (2 · run "
            "time): how fast the wheel speeds vary on average; max = the largest single step."
        ),
        key="realism-wheel-acceleration",
    )
    parts = [f"{c} {m} {v:.0f} rad/s²" for (c, m), v in sorted(peak.items(), key=lambda kv: kv[0])]
    text = "Largest commanded wheel acceleration on the paper's trajectories: " + "; ".join(parts)
    text += "."
    return table, text


def _abs_accel(trace: pl.DataFrame, columns: Sequence[str], dt: float) -> np.ndarray:
    """(2·(n−1),) |Δω|/dt of both wheels, rad/s²."""
    out = [np.abs(np.diff(trace[c].to_numpy())) / dt for c in columns]
    return np.concatenate(out)


# --------------------------------------------------------------------------- tunings


def _cross_tuning(rand: pl.DataFrame) -> tuple[Table, list[str]] | None:
    """Each controller's ideal-tuned and realistic-tuned point A (and default gains), each
    under both models, on the same polylines."""
    stats = _random_stats(rand)
    have = stats.filter(pl.col("gains_label") == TUNED_REAL)["controller"].unique().to_list()
    if not have:
        return None
    rows = []
    text = []
    for ctrl in sorted(have):
        cell: dict[tuple[str, str], dict[str, Any]] = {}
        for r in stats.filter(pl.col("controller") == ctrl).iter_rows(named=True):
            cell[(r["gains_label"], r["robot_model"])] = r
            gains = rand.filter(
                (pl.col("controller") == ctrl) & (pl.col("gains_label") == r["gains_label"])
            )["gains"][0]
            rows.append(
                (
                    ctrl,
                    r["gains_label"],
                    ", ".join(f"{g:.4g}" for g in gains),
                    r["robot_model"],
                    num(r["ct"]),
                    num(r["ve"]),
                    f"{100 * r['arrival']:.1f} %",
                )
            )
        for m in MODELS:
            i, t = cell.get((TUNED_IDEAL, m)), cell.get((TUNED_REAL, m))
            if i is None or t is None:
                continue
            both = t["ct"] < i["ct"] and t["ve"] < i["ve"]
            neither = t["ct"] >= i["ct"] and t["ve"] >= i["ve"]
            verdict = (
                "the realistic-tuned A is better in both errors"
                if both
                else "the ideal-tuned A is at least as good in both errors"
                if neither
                else "neither dominates"
            )
            text.append(
                f"{ctrl} under the {m} model: ideal-tuned A eq. 12 {num(i['ct'], 3)} mm, eq. 13 "
                f"{num(i['ve'], 3)} mm/s; realistic-tuned A {num(t['ct'], 3)} mm, "
                f"{num(t['ve'], 3)} mm/s ({verdict})."
            )
    table = Table(
        (
            "controller",
            "gains",
            "values",
            "evaluated under",
            "eq. 12 (mm)",
            "eq. 13 (mm/s)",
            "arrived",
        ),
        tuple(rows),
        align="llllrrr",
        caption=(
            "Point A tuned under the ideal model and under the realistic one (noise replicates "
            "in the objective), each evaluated under both models on the same random polylines."
        ),
        key="realism-tunings",
    )
    return table, text
