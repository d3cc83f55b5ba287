"""``wpsim paper``: the paper's Table III, reproduced, beside the paper's values.

Runs the paper's four trajectories with both controllers and the paper's gains (see
:mod:`wpsim.paper`), over a few start-heading perturbations and time steps because both laws
chatter with those gains, and prints the mean and min–max of eq. 12 (mm) and eq. 13 (mm/s) beside
the paper's numbers, then whether the paper's conclusion holds, with the numbers. Formats: a text
table (default), ``--markdown`` or ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import polars as pl

from wpsim import configfile, defaults, ordered
from wpsim.commands import _common
from wpsim.configfile import Key, switch
from wpsim.options import PROGRESS, ROBOT
from wpsim.paper import (
    CONTROLLERS,
    METRICS,
    PAPER_REDUCTIONS,
    Reproduction,
    reproduce_table3,
)
from wpsim.robot import label
from wpsim.textformat import plural, text_table

#: Time steps run by default, s.
DEFAULT_DTS: tuple[float, ...] = (0.01, 0.005)
#: Perturbed start headings per cell and time step, by default.
DEFAULT_PERTURBATIONS = 8

HELP = "reproduce the paper's Table III and check its conclusion"
DESCRIPTION = (
    "Run the paper's four trajectories (turns of pi/4, pi/2, 3pi/4 and the complex one) with "
    "the standard (eq. 6) and new (eq. 8) controllers and the paper's gains; print our eq. 12 "
    "mean cross-track error (mm) and eq. 13 mean velocity error (mm/s) beside Table III, as "
    "mean and min-max over perturbed start headings and time steps, and state whether the "
    "paper's conclusion (new lower in both on every trajectory) holds."
)
_DT = Key(
    "time steps, s, comma-separated; every run is repeated at each "
    f"(default {','.join(f'{d:g}' for d in DEFAULT_DTS)})",
    configfile.positive_floats,
    DEFAULT_DTS,
    metavar="S[,S...]",
    name="dt",
    group=_common.SETTINGS[0].group,
)
FLAGS: tuple[Key, ...] = (
    _DT,
    *_common.SETTINGS[1:],
    Key(
        f"leg length of the turn trajectories, mm (default {defaults.TURN_LEG:g})",
        configfile.positive,
        defaults.TURN_LEG,
        metavar="MM",
        name="leg",
    ),
    Key(
        "perturbed start headings per cell and time step, besides the nominal start: offsets "
        f"of +-1e-12 ... +-1e-9 rad (default {DEFAULT_PERTURBATIONS})",
        configfile.whole,
        DEFAULT_PERTURBATIONS,
        metavar="N",
        name="perturbations",
    ),
    ROBOT,
    switch("json", "print one JSON object", exclusive="to"),
    switch("markdown", "print Markdown", exclusive="to"),
    switch("check", "exit with status 1 if the paper's conclusion does not hold on the means"),
    PROGRESS,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def run(args: argparse.Namespace) -> int:
    if args.perturbations < 0:
        raise _common.UsageError(f"--perturbations must be >= 0, got {args.perturbations}")
    settings = _common.settings_from_args(args, dt=args.dt[0])
    began = time.perf_counter()
    _common.warn_default_gains(args, args.robot, CONTROLLERS)
    rep = reproduce_table3(
        settings=settings,
        dts=args.dt,
        perturbations=args.perturbations,
        leg=args.leg,
        robot=args.robot.robot,
    )
    elapsed = time.perf_counter() - began
    if args.json:
        text = json.dumps(to_json(rep, elapsed), allow_nan=False, ensure_ascii=False)
    elif args.markdown:
        text = format_markdown(rep, elapsed)
    else:
        text = format_text(rep, elapsed)
    sys.stdout.write(text + "\n")
    return 1 if args.check and not rep.verdict.holds else 0


# --------------------------------------------------------------------------- formatting


def _g(x: float) -> str:
    """A metric value (mm or mm/s) to two decimals, like Table III's one plus one."""
    return f"{x:.2f}"


def _range(lo: float, hi: float) -> str:
    return f"{_g(lo)}–{_g(hi)}"


def _settings_lines(rep: Reproduction) -> list[str]:
    s = rep.settings
    gains = "; ".join(
        f"{c} " + ", ".join(f"{k}={v:g}" for k, v in g.items()) for c, g in rep.gains.items()
    )
    if s.t_max is None:
        limits = ", ".join(f"{k} {v:.4g} s" for k, v in rep.t_max.items())
        t_max = (
            f"auto, {defaults.TIME_FACTOR:g} x path length / v_r + {defaults.TIME_SLACK:g} s "
            f"({limits})"
        )
    else:
        t_max = f"{s.t_max:g} s"
    n_off = rep.offsets.shape[0] - 1
    if n_off:
        offsets = ", ".join(f"{o:+.0e}" for o in rep.offsets[1:])
        starts = (
            f"on waypoint 0 facing waypoint 1, and that heading offset by {offsets} rad "
            f"({plural(n_off, 'perturbation')})"
        )
    else:
        starts = "on waypoint 0 facing waypoint 1 (no perturbations)"
    r = rep.robot
    name = label(r)
    which = "paper preset (Table II" if name == "paper" else f"{name} ("
    return [
        f"robot: {which}: w_T {r.wheel_track:g} mm, d_w {r.wheel_diameter:g} mm, "
        f"v_r {r.v_ref:g} mm/s, v in [{r.v_min:g}, {r.v_max:g}] mm/s, |omega| <= "
        f"{r.omega_max:g} rad/s; wheel limit {r.wheel_speed_max:.4g} rad/s)",
        f"gains (the paper's point A): {gains}",
        f"dt: {', '.join(f'{d:g}' for d in rep.dts)} s; tolerance d_T: {s.tolerance:g} mm; "
        f"turn legs: {rep.leg:g} mm; integrator: {s.integrator}",
        f"t_max: {t_max}",
        f"start: {starts}; {rep.runs_per_cell} runs per cell "
        f"({len(rep.dts)} dt x {rep.offsets.shape[0]} starts)",
    ]


def _spread_line(rep: Reproduction) -> str:
    parts = []
    for m, unit in METRICS.items():
        rel = (rep.table[f"{m}_max"] - rep.table[f"{m}_min"]) / rep.table[m]
        j = int(np.argmax(rel.to_numpy()))
        row = rep.table.row(j, named=True)
        parts.append(
            f"{'eq. 12' if m == 'mean_cross_track' else 'eq. 13'} up to "
            f"{100 * rel[j]:.1f} % of the mean ({row['label']}, {row['controller']}: "
            f"{_range(row[f'{m}_min'], row[f'{m}_max'])} {unit})"
        )
    return "Spread (max − min) over the runs of a cell: " + "; ".join(parts) + "."


def _ratio_line(rep: Reproduction) -> str:
    parts = []
    for m in METRICS:
        ratio = (rep.table[m] / rep.table[f"paper_{m}"]).to_numpy()
        parts.append(
            f"{'eq. 12' if m == 'mean_cross_track' else 'eq. 13'} {ratio.min():.2f}–"
            f"{ratio.max():.2f}"
        )
    return (
        "Absolute values: ours / paper = " + ", ".join(parts) + ". The paper gives no leg "
        "lengths, tolerance, time step or complex-path geometry (wpsim's choices are in "
        "wpsim.defaults), so only the direction of the comparison is checked."
    )


def _saturation_line(rep: Reproduction) -> str:
    """Share of samples at which a limit acted, by controller and nominal/perturbed start."""
    runs = rep.runs
    by_ctrl = ", ".join(
        f"{c} {100 * runs.filter(pl.col('controller') == c)['saturated_fraction'].mean():.0f} %"
        for c in CONTROLLERS
    )
    text = f"Saturation (share of samples at which a limit acted, mean over runs): {by_ctrl}"
    perturbed = runs.filter(pl.col("heading_offset") != 0.0)["saturated_fraction"]
    if perturbed.len():
        nominal = runs.filter(pl.col("heading_offset") == 0.0)["saturated_fraction"]
        text += (
            f"; nominal starts {100 * nominal.mean():.0f} %, perturbed starts "
            f"{100 * perturbed.mean():.0f} % (a nominal start lies exactly on the first segment, "
            "where both laws command omega = 0 until the first waypoint)"
        )
    return text + "."


def _table_rows(rep: Reproduction) -> tuple[list[str], list[list[str]]]:
    header = ["trajectory", "controller"]
    for tag in ("CT", "VE"):
        header += [f"{tag} ours", f"{tag} min–max", f"{tag} nominal", f"{tag} paper"]
    header.append("saturated")
    rows = []
    for r in rep.table.iter_rows(named=True):
        row = [r["label"], r["controller"]]
        for m in METRICS:
            row += [
                _g(r[m]),
                _range(r[f"{m}_min"], r[f"{m}_max"]),
                _g(r[f"{m}_nominal"]),
                _g(r[f"paper_{m}"]),
            ]
        row.append(f"{100 * r['saturated_fraction']:.0f} %")
        rows.append(row)
    return header, rows


def _legend(rep: Reproduction) -> str:
    return (
        "CT = eq. 12 mean cross-track error, mm; VE = eq. 13 mean velocity error, mm/s; ours = "
        f"mean over the {rep.runs_per_cell} runs of a cell, min–max = their range, nominal = "
        f"the unperturbed start at dt {rep.dts[0]:g} s, paper = Table III; saturated = mean "
        "share of samples at which a velocity or wheel limit acted."
    )


def format_text(rep: Reproduction, elapsed: float) -> str:
    """The reproduction as plain text: settings, table, spread, verdict."""
    header, rows = _table_rows(rep)
    n_runs = int(rep.table["n_runs"].sum())
    lines = [
        "Table III of the paper, reproduced by wpsim (ours) beside the paper's values",
        "",
        *_settings_lines(rep),
        "",
        text_table(header, rows, align="ll" + "rrrr" * 2 + "r"),
        "",
        _legend(rep),
        _spread_line(rep),
        _saturation_line(rep),
        _ratio_line(rep),
        "",
        *rep.verdict.lines(),
        "",
        f"{n_runs} runs in {len(rep.dts) * len(CONTROLLERS)} batched simulations, {elapsed:.1f} s.",
    ]
    return "\n".join(lines)


def format_markdown(rep: Reproduction, elapsed: float) -> str:
    """The reproduction as Markdown (for reports)."""
    header, rows = _table_rows(rep)
    table = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + "|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    verdict = rep.verdict.lines()
    lines = [
        "## Table III, reproduced",
        "",
        *(f"- {line}" for line in _settings_lines(rep)),
        "",
        *table,
        "",
        _legend(rep),
        "",
        _spread_line(rep),
        "",
        _saturation_line(rep),
        "",
        _ratio_line(rep),
        "",
        f"**{verdict[0]}**",
        "",
        *(f"- {line.strip()}" if line.startswith("  ") else line for line in verdict[1:]),
        "",
        f"_{int(rep.table['n_runs'].sum())} runs, {elapsed:.1f} s._",
    ]
    return "\n".join(lines)


def to_json(rep: Reproduction, elapsed: float) -> dict[str, object]:
    """The reproduction as a JSON-ready dict."""
    v = rep.verdict
    by_dt = (
        rep.runs.lazy()
        .group_by("scenario", "controller", "dt", maintain_order=True)
        .agg(*(ordered.mean(m, ordered=False).alias(m) for m in METRICS))
        .collect()
        .to_dicts()
    )
    return {
        "settings": {
            "dt": list(rep.dts),
            "tolerance": rep.settings.tolerance,
            "integrator": rep.settings.integrator,
            "t_max": rep.t_max,
            "t_max_rule": "given" if rep.settings.t_max is not None else "auto",
            "leg": rep.leg,
            "heading_offsets": rep.offsets.tolist(),
            "runs_per_cell": rep.runs_per_cell,
            "gains": rep.gains,
        },
        "units": {
            "mean_cross_track": "mm (eq. 12)",
            "mean_velocity_error": "mm/s (eq. 13)",
            "dt": "s",
            "tolerance": "mm",
            "t_max": "s",
            "leg": "mm",
            "heading_offsets": "rad",
            "angular_effort": "rad/s, sum of |delta omega|",
            "saturated_fraction": "fraction of samples",
        },
        "table": rep.table.to_dicts(),
        "by_dt": by_dt,
        "verdict": {
            "holds": v.holds,
            "robust": v.robust,
            "all_arrived": v.all_arrived,
            "comparisons": [
                {
                    "scenario": c.scenario,
                    "metric": c.metric,
                    "standard": c.standard,
                    "new": c.new,
                    "standard_range": [c.standard_min, c.standard_max],
                    "new_range": [c.new_min, c.new_max],
                    "new_lower": c.new_lower,
                    "separated": c.separated,
                    "reduction_percent": c.reduction,
                }
                for c in v.comparisons
            ],
            "complex_reduction_percent": {
                "ours": {m: v.reduction("complex", m) for m in METRICS},
                "paper_claim": dict(PAPER_REDUCTIONS),
            },
            "text": v.lines(),
        },
        "elapsed_s": elapsed,
    }
