"""The sensitivity of Table III to what the paper leaves free (issue 17): leg length, waypoint
tolerance d_T, time step, start-heading spread and the gains' units, from the runs of a
sensitivity study (a sweep log over several legs or tolerances, e.g.
``data/sweeps/table3-sensitivity.toml``; :func:`wpsim.paper.sensitivity`). Which settings bring
the 16 numbers of Table III closest to the paper's, the numbers that never match, whether any
setting gives the claimed 19.5 % and 11 %, and where the paper's conclusion holds. Every number
is computed from the logs."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import polars as pl

from wpsim import defaults
from wpsim.paper import (
    CLAIM_POINTS,
    CONTROLLERS,
    GAIN_LENGTH_POWERS,
    MATCH_FACTOR,
    OFFSET_RANGE,
    PAPER_LABELS,
    PAPER_REDUCTIONS,
    SETTING_AXES,
    SPREAD_DECADES,
    Sensitivity,
    sensitivity,
)
from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import TABLE3_METRICS
from wpsim.report.jobs import recorded_command
from wpsim.report.model import FigureRef, Section, Table
from wpsim.report.sections._steps import SENSITIVITY
from wpsim.report.text import first_clause, num

FIGURES: tuple[str, ...] = ("sensitivity-fit",)

TITLE = "Sensitivity of Table III to the choices the paper leaves free"

AXIS_NAMES: dict[str, str] = {
    "leg": "leg length (mm)",
    "tolerance": "tolerance d_T (mm)",
    "dt": "time step dt (ms)",
    "spread": "start-heading spread (rad)",
    "gains_read": "gains read in",
}


def build(ctx: Context) -> Section:
    runs = ctx.inputs.sensitivity
    default_command = ctx.job.step(SENSITIVITY)
    if runs is None or runs.height == 0:
        return Section(
            "sensitivity",
            TITLE,
            missing=(
                "a sensitivity study of Table III: no sweep log holds runs of the paper's "
                f"trajectories at several legs or tolerances (make it with `{default_command}`)",
            ),
            command=default_command,
        )
    command = recorded_command(ctx.inputs.logs_of(runs), default_command)
    ctx.note("Table III at every setting of the sensitivity study (wpsim.paper.sensitivity)")
    try:
        s = sensitivity(runs)
    except ValueError as exc:
        return Section(
            "sensitivity", TITLE, missing=(f"sensitivity study: {exc}",), command=command
        )
    if s.settings.height == 0:
        return Section(
            "sensitivity",
            TITLE,
            missing=("sensitivity study: no setting has all 8 cells of Table III",),
            command=command,
        )
    default = s.setting(_defaults())
    # the spread moves the fit least: the five best settings that differ in another choice
    best = (
        s.best(s.settings.height)
        .unique(subset=list(_NO_SPREAD), keep="first", maintain_order=True)
        .head(5)
    )
    paragraphs = [_box_text(s, runs.height), _fit_text(s, best, default)]
    claims = _claims_text(s)
    paragraphs += [_never_text(s), claims, _conclusion_text(s)]
    tables = [_best_table(best, default)]
    if best.height:
        tables.append(_cells_table(s, best.row(0, named=True), default))
    tables += [_numbers_table(s), _conclusion_table(s), _claims_table(s, best, default)]
    figures = []
    if s.settings.filter(pl.col("all_arrived")).height:
        _figure(ctx, s)
        figures.append(
            FigureRef(
                "sensitivity-fit",
                "The best fit to Table III against each free choice",
                "For each value of one free choice, the best fit (the least typical factor "
                "e^residual between our 16 numbers and Table III's) over every setting of the "
                "other choices where every run arrived; one line per reading of the gains. "
                "1 = the paper's numbers exactly.",
            )
        )
    return Section(
        "sensitivity",
        TITLE,
        paragraphs=tuple(paragraphs),
        tables=tuple(tables),
        figures=tuple(figures),
        command=command,
        verdicts=(f"Sensitivity of Table III: {first_clause(claims)}",),
    )


# --------------------------------------------------------------------------- text


def _defaults() -> dict[str, object]:
    """wpsim's own choices: the setting of the main Table III."""
    return {
        "leg": defaults.TURN_LEG,
        "tolerance": defaults.TOLERANCE,
        "dt": defaults.DT,
        "spread": OFFSET_RANGE[1],
        "gains_read": "mm",
    }


def _value(axis: str, v: object) -> str:
    if v is None:
        return "–"
    if axis == "dt":
        return f"{1e3 * float(v):g}"  # type: ignore[arg-type]
    if axis == "spread":
        return "0" if v == 0 else f"{float(v):.0e}"  # type: ignore[arg-type]
    if axis == "gains_read":
        return str(v)
    return f"{float(v):g}"  # type: ignore[arg-type]


_UNITS = {"leg": " mm", "tolerance": " mm", "dt": " ms", "spread": " rad", "gains_read": ""}
_SHORT = {
    "leg": "leg",
    "tolerance": "d_T",
    "dt": "dt",
    "spread": "spread",
    "gains_read": "gains in",
}


def _setting_text(row: dict[str, Any], axes: tuple[str, ...] = SETTING_AXES) -> str:
    """ "leg 175 mm, d_T 30 mm, dt 20 ms, spread 1e-06 rad, gains in mm" (the ``axes``)."""
    return ", ".join(f"{_SHORT[a]} {_value(a, row[a])}{_UNITS[a]}" for a in axes)


_NO_LEG = tuple(a for a in SETTING_AXES if a != "leg")
_NO_SPREAD = tuple(a for a in SETTING_AXES if a != "spread")


def _values(values: tuple[object, ...], axis: str) -> str:
    return ", ".join(_value(axis, v) for v in values)


def _conversion_text() -> str:
    """ "standard k2 × 1e-06, k3 × 0.001; new k1 × 1e-06, k2 × 0.001"."""
    parts = []
    for c, powers in GAIN_LENGTH_POWERS.items():
        names = ("k1", "k2", "k3")[: len(powers)]
        scaled = [f"{n} × {10.0 ** (-3 * p):g}" for n, p in zip(names, powers, strict=True) if p]
        parts.append(f"{c} {', '.join(scaled)}")
    return "; ".join(parts)


def _box_text(s: Sensitivity, n_runs: int) -> str:
    a = s.axes
    spreads = [v for v in a["spread"] if v]
    return (
        "Table III recomputed at every setting of the choices the paper leaves free: leg length "
        f"of the turns {_values(a['leg'], 'leg')} mm (the complex trajectory has no leg: its "
        "cells are shared by every leg), waypoint tolerance d_T "
        f"{_values(a['tolerance'], 'tolerance')} mm, time step {_values(a['dt'], 'dt')} ms, "
        "start-heading spread "
        + ("0 (the unperturbed start alone) and " if 0.0 in a["spread"] else "")
        + (f"{spreads[0]:.0e} … {spreads[-1]:.0e} rad " if spreads else "")
        + f"(a cell at spread s averages the starts 0 and ±s·10^-k, k = 0 … {SPREAD_DECADES}; "
        f"s = {OFFSET_RANGE[1]:.0e} rad are the starts of the main Table III), and the paper's "
        "point-A gains read in mm (wpsim's reading) or, for contrast, as if they were per metre "
        f"(converted to mm units: {_conversion_text()}; eq. 6 and eq. 8 make the standard law's "
        "k1 1/s, k2 1/length², k3 1/length and the new law's k1 1/length², k2 1/length). "
        f"{s.settings.height} settings from {n_runs} runs. The complex trajectory is wpsim's own "
        "(the paper gives no coordinates), which this study does not vary."
    )


def _fit_text(s: Sensitivity, best: pl.DataFrame, default: dict[str, Any] | None) -> str:
    n_ok = int(s.settings["all_arrived"].sum())
    text = (
        "Fit of a setting = the root mean square over the 16 numbers (4 trajectories × 2 "
        "controllers × eq. 12 and eq. 13) of ln(ours / paper); e^residual is the typical factor "
        f"between ours and the paper's. Among the {n_ok} settings where every run reached its "
        "goal, "
    )
    if best.height == 0:
        return text + "there is none: every setting has a run that timed out."
    b = best.row(0, named=True)
    text += (
        f"the best is {_setting_text(b)}: factor {b['factor']:.2f} (residual "
        f"{b['residual']:.3f}), {b['within']} of the 16 numbers within ×{MATCH_FACTOR:g} of the "
        "paper's."
    )
    if default is not None:
        text += (
            f" At wpsim's own choices ({_setting_text(default)}) the factor is "
            f"{default['factor']:.2f} (residual {default['residual']:.3f}), {default['within']} "
            "of 16 within the factor."
        )
    return text


def _cell_name(r: dict[str, Any]) -> str:
    eq = TABLE3_METRICS[r["metric"]][2]
    return f"{PAPER_LABELS[r['scenario']]} {r['controller']} {eq}"


def _never_text(s: Sensitivity) -> str:
    near = s.closest_numbers()
    never = near.filter(~pl.col("matches"))
    head = (
        f"{near.height - never.height} of the {near.height} numbers come within "
        f"×{MATCH_FACTOR:g} of the paper's at some setting of the box (where every run arrived)"
    )
    if never.height == 0:
        return head + "; every number does, though not all at the same setting."
    parts = [
        f"{_cell_name(r)} (paper {r['paper']:g}; ours {num(r['box_min'])}–{num(r['box_max'])}, "
        f"nearest ×{r['ratio']:.2f})"
        for r in never.iter_rows(named=True)
    ]
    return head + "; never anywhere in the box: " + "; ".join(parts) + "."


def _claims_text(s: Sensitivity) -> str:
    c = s.claims()
    ok = c.filter(pl.col("all_arrived"))
    ct, ve = PAPER_REDUCTIONS["mean_cross_track"], PAPER_REDUCTIONS["mean_velocity_error"]
    if ok.height == 0:
        return "The complex trajectory timed out in every setting: no reduction to compare."
    hits = ok.filter(pl.col("reproduces"))
    first = ok.row(0, named=True)
    verdict = (
        f"{hits.height} of {ok.height} settings reproduce"
        if hits.height
        else f"No setting (of {ok.height}) reproduces"
    )
    return (
        f"{verdict} the paper's claims for the complex trajectory, a reduction of {ct:g} % in "
        f"eq. 12 and {ve:g} % in eq. 13 (both within ±{CLAIM_POINTS:g} percentage points): "
        f"over the settings where every complex run arrived the new controller's reductions span "
        f"{ok['reduction_ct'].min():.1f}–{ok['reduction_ct'].max():.1f} % (eq. 12) and "
        f"{ok['reduction_ve'].min():.1f}–{ok['reduction_ve'].max():.1f} % (eq. 13); the nearest, "
        f"at {_setting_text(first, _NO_LEG)}, gives "
        f"{first['reduction_ct']:.1f} % and {first['reduction_ve']:.1f} % "
        f"({first['distance']:.1f} points away)."
    )


def _conclusion_text(s: Sensitivity) -> str:
    st = s.settings
    n, holds = st.height, int(st["holds"].sum())
    text = (
        "The paper's conclusion (the new controller lower in both errors on every trajectory, "
        f"means) holds in {holds} of {n} settings"
    )
    if holds == n:
        return text + ": everywhere in the box."
    per = []
    for reading in sorted(st["gains_read"].unique().to_list()):
        part = st.filter(pl.col("gains_read") == reading)
        h = int(part["holds"].sum())
        per.append(f"{h} of {part.height} with the gains read in {reading}")
    fails = s.failing_comparisons()
    worst = ", ".join(
        f"{PAPER_LABELS[r['scenario']]} {TABLE3_METRICS[r['metric']][2]} in {r['fails']}"
        for r in fails.iter_rows(named=True)
    )
    timed = int((~st["all_arrived"]).sum())
    return (
        text
        + f" ({'; '.join(per)}). Where it fails, the comparisons that fail (settings): {worst}. "
        f"{timed} of the settings have a run that did not reach its goal (its errors then cover "
        "the run up to t_max). The table below breaks it down by each free choice."
    )


# --------------------------------------------------------------------------- tables


def _setting_cells(row: dict[str, Any]) -> list[str]:
    return [_value(a, row[a]) for a in SETTING_AXES]


def _best_table(best: pl.DataFrame, default: dict[str, Any] | None) -> Table:
    rows = []
    listed = [(str(i + 1), r) for i, r in enumerate(best.iter_rows(named=True))]
    if default is not None:
        listed.append(("wpsim's choices", default))
    for label, r in listed:
        rows.append(
            (
                label,
                *_setting_cells(r),
                f"×{r['factor']:.2f}",
                f"{r['residual']:.3f}",
                f"{r['within']} of 16",
                "holds" if r["holds"] else f"fails ({8 - r['n_lower']} of 8)",
                f"{num(r['reduction_ct'], 1)} / {num(r['reduction_ve'], 1)}",
            )
        )
    header = (
        "",
        *(AXIS_NAMES[a] for a in SETTING_AXES),
        "factor",
        "residual",
        f"within ×{MATCH_FACTOR:g}",
        "conclusion",
        "complex reductions eq. 12 / eq. 13 (%)",
    )
    caption = (
        "The settings whose 16 numbers fit Table III best (residual = RMS of ln(ours / paper); "
        "factor = e^residual), among those where every run arrived, each with its best "
        "start-heading spread (the spread moves the fit least), and wpsim's own choices (the "
        "setting of the main Table III). Conclusion: new below standard in both errors on all "
        "four trajectories (means); else how many of the 8 comparisons fail."
    )
    return Table(header, tuple(rows), align="l" + "r" * (len(header) - 1), caption=caption,
                 key="sensitivity-best")  # fmt: skip


def _cells_table(s: Sensitivity, best: dict[str, Any], default: dict[str, Any] | None) -> Table:
    cells = s.cell_table(best)
    base = s.cell_table(default) if default is not None else None
    rows = []
    for sc in PAPER_LABELS:
        for c in CONTROLLERS:
            row = [PAPER_LABELS[sc], c]
            for m in TABLE3_METRICS:
                pick = cells.filter(
                    (pl.col("scenario") == sc)
                    & (pl.col("controller") == c)
                    & (pl.col("metric") == m)
                ).row(0, named=True)
                dflt = "–"
                if base is not None:
                    dflt = num(
                        base.filter(
                            (pl.col("scenario") == sc)
                            & (pl.col("controller") == c)
                            & (pl.col("metric") == m)
                        )["value"][0]
                    )
                row += [num(pick["value"]), f"{pick['paper']:g}", dflt]
            rows.append(tuple(row))
    header = ["trajectory", "controller"]
    for short, unit, _eq in TABLE3_METRICS.values():
        header += [f"{short} best fit ({unit})", f"{short} paper", f"{short} wpsim's choices"]
    caption = (
        f"Table III at the best-fitting setting ({_setting_text(best)}) beside the paper's and "
        "beside wpsim's own choices (the main Table III). CT = eq. 12, VE = eq. 13; each the "
        "mean over the cell's starts."
    )
    return Table(tuple(header), tuple(rows), align="ll" + "r" * 6, caption=caption,
                 key="sensitivity-cells")  # fmt: skip


def _numbers_table(s: Sensitivity) -> Table:
    rows = []
    for r in s.closest_numbers().iter_rows(named=True):
        _short, unit, eq = TABLE3_METRICS[r["metric"]]
        rows.append(
            (
                PAPER_LABELS[r["scenario"]],
                r["controller"],
                f"{eq} ({unit})",
                f"{r['paper']:g}",
                f"{num(r['box_min'])}–{num(r['box_max'])}",
                "–" if r["ratio"] is None else f"×{r['ratio']:.2f}",
                "–" if r["ratio"] is None else _setting_text(r),
                "yes" if r["matches"] else "never",
            )
        )
    header = (
        "trajectory",
        "controller",
        "error",
        "paper",
        "ours over the box (min–max)",
        "nearest (ours / paper)",
        "at",
        f"within ×{MATCH_FACTOR:g} somewhere",
    )
    caption = (
        "Each of the 16 numbers of Table III over the settings where every run arrived: its "
        "range, the setting that comes nearest the paper's value (in ratio) and whether any "
        f"setting comes within ×{MATCH_FACTOR:g} (the paper prints two digits)."
    )
    return Table(header, tuple(rows), align="lllrrrll", caption=caption, key="sensitivity-numbers")


def _conclusion_table(s: Sensitivity) -> Table:
    rows = []
    for r in s.conclusion_by_axis().iter_rows(named=True):
        axis = r["axis"]
        value = _value(axis, _parse(axis, r["value"]))
        share = 100.0 * r["holds"] / r["settings"] if r["settings"] else math.nan
        rows.append(
            (
                AXIS_NAMES[axis],
                value,
                str(r["settings"]),
                f"{r['holds']} ({share:.0f} %)",
                str(r["timed_out"]),
                "–" if not math.isfinite(r["best_factor"]) else f"×{r['best_factor']:.2f}",
                _fails_text(r["fails"]),
            )
        )
    header = (
        "free choice",
        "value",
        "settings",
        "conclusion holds",
        "with a timed-out run",
        "best factor",
        "comparisons that fail (settings)",
    )
    caption = (
        "The paper's conclusion over the box, by the value of each free choice (every setting "
        "of the other choices counted); best factor = the best fit with that value, over all "
        "its settings (timed-out runs included)."
    )
    return Table(
        header, tuple(rows), align="llrrrrl", caption=caption, key="sensitivity-conclusion"
    )


def _parse(axis: str, text: str) -> object:
    return text if axis == "gains_read" else float(text)


def _fails_text(fails: str) -> str:
    """The failing comparisons, eq. names kept: "π/2 eq. 13 (12), …" or "none"."""
    return fails or "none"


def _claims_table(s: Sensitivity, best: pl.DataFrame, default: dict[str, Any] | None) -> Table:
    c = s.claims()
    ok = c.filter(pl.col("all_arrived"))
    near = ok.row(0, named=True) if ok.height else None
    b = best.row(0, named=True) if best.height else None
    rows = []
    for m, col in (("mean_cross_track", "reduction_ct"), ("mean_velocity_error", "reduction_ve")):
        eq = TABLE3_METRICS[m][2]
        rows.append(
            (
                f"{eq}",
                f"{PAPER_REDUCTIONS[m]:g}",
                f"{ok[col].min():.1f}–{ok[col].max():.1f}" if ok.height else "–",
                "–" if near is None else f"{near[col]:.1f}",
                "–" if b is None else f"{b[col]:.1f}",
                "–" if default is None else f"{default[col]:.1f}",
            )
        )
    at = _setting_text(near, _NO_LEG) if near is not None else "–"
    caption = (
        "The complex trajectory's reduction by the new controller, (standard − new) / standard "
        "of the means, %: the paper's claim (Sec. IV), our range over the settings where every "
        f"complex run arrived, the setting nearest both claims ({at}), the best-fitting setting "
        "and wpsim's own choices."
    )
    header = (
        "error",
        "paper's claim (%)",
        "ours over the box (%)",
        "nearest setting (%)",
        "best fit (%)",
        "wpsim's choices (%)",
    )
    return Table(header, tuple(rows), align="lrrrrr", caption=caption, key="sensitivity-claims")


# --------------------------------------------------------------------------- figure


def _figure(ctx: Context, s: Sensitivity) -> None:
    axes_shown = [a for a in SETTING_AXES if a != "gains_read"]
    ok = s.settings.filter(pl.col("all_arrived"))
    fig, axes = figs.new_figure(len(axes_shown), 1, width=3.0 * len(axes_shown), height=3.0)
    readings = sorted(ok["gains_read"].unique().to_list())
    for i, axis in enumerate(axes_shown):
        ax = axes[0, i]
        values = list(s.axes[axis])
        for j, reading in enumerate(readings):
            part = ok.filter(pl.col("gains_read") == reading)
            best = part.group_by(axis).agg(pl.col("factor").min()).sort(axis)
            got = dict(zip(best[axis].to_list(), best["factor"].to_list(), strict=True))
            y = np.array([got.get(v, math.nan) for v in values], dtype=np.float64)
            ax.plot(
                np.arange(len(values)),
                y,
                marker="o",
                color=figs.color("new" if reading == "mm" else "standard", j),
                label=f"gains in {reading}",
            )
        ax.set_xticks(np.arange(len(values)), [_value(axis, v) for v in values])
        ax.tick_params(axis="x", labelrotation=45 if axis == "spread" else 0)
        ax.set_xlabel(AXIS_NAMES[axis])
        figs.log_scale(ax)
        ax.axhline(1.0, color="0.6", linewidth=0.8)
        if i == 0:
            ax.set_ylabel("best factor to Table III")
            ax.legend(fontsize=8)
    ctx.save(fig, "sensitivity-fit")
