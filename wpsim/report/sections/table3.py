"""Table III: mean eq. 12 (mm) and eq. 13 (mm/s) per trajectory and controller, from the runs
of the paper's trajectories in the sweep logs (:func:`wpsim.paper.table3`, the aggregation
``wpsim paper`` uses), beside the paper's values; the verdict on the paper's conclusion
(:func:`wpsim.paper.check_conclusion`) and the reductions on the complex trajectory."""

from __future__ import annotations

import math

import numpy as np
import polars as pl

from wpsim.paper import PAPER_REDUCTIONS, check_conclusion, paper_reduction, table3
from wpsim.report.context import Context
from wpsim.report.inputs import TABLE3_METRICS
from wpsim.report.jobs import recorded_command
from wpsim.report.model import Section, Table
from wpsim.report.sections._paper_runs import paper_missing
from wpsim.report.tables import nominal_runs
from wpsim.report.text import gains_text, geometry_text, num, settings_text

FIGURES: tuple[str, ...] = ()

TITLE = "Table III: mean errors on the paper's four trajectories"


def build(ctx: Context) -> Section:
    runs = ctx.inputs.paper_runs()
    missing = tuple(paper_missing(ctx))
    if runs.height == 0:
        return Section("table3", TITLE, missing=missing, command=ctx.job.sweep_paper)
    t = table3(runs)
    tables = [_table(t, runs)]
    paragraphs: list[str] = []
    notes: list[str] = []
    verdict = check_conclusion(t) if not missing else None
    if verdict is not None:
        paragraphs = [verdict.lines()[0]]
        notes = [line.strip() for line in verdict.lines()[1:]]
        ct = verdict.reduction("complex", "mean_cross_track")
        ve = verdict.reduction("complex", "mean_velocity_error")
        if ct is not None and ve is not None:
            tables.append(_reductions(t, {"mean_cross_track": ct, "mean_velocity_error": ve}))
    return Section(
        "table3",
        TITLE,
        paragraphs=tuple(paragraphs),
        tables=tuple(tables),
        command=recorded_command(ctx.inputs.logs_of(runs), ctx.job.sweep_paper),
        missing=missing,
        notes=tuple(notes),
        verdicts=tuple(
            f"Table III, the paper's conclusion (new < standard in eq. 12 and 13): {n}"
            for n in notes[:1]
        ),
    )


def _table(t: pl.DataFrame, runs: pl.DataFrame) -> Table:
    """Table III as shown (``t`` from :func:`wpsim.paper.table3` of ``runs``), with the
    caption that says which runs make it."""
    header = ["trajectory", "controller"]
    for short, unit, _eq in TABLE3_METRICS.values():
        header += [f"{short} ours ({unit})", f"{short} min–max", f"{short} paper"]
    header += ["runs", "arrived"]
    rows = []
    for r in t.iter_rows(named=True):
        row = [r["label"], r["controller"]]
        for m in TABLE3_METRICS:
            spread = f"{num(r[f'{m}_min'])}–{num(r[f'{m}_max'])}"
            row += [num(r[m]), spread, num(r[f"paper_{m}"], 1)]
        row += [str(r["n_runs"]), str(r["n_arrived"])]
        rows.append(tuple(row))
    geometry = "; ".join(
        geometry_text(r)
        for r in nominal_runs(runs)
        .filter(pl.col("controller") == pl.first("controller"))
        .iter_rows(named=True)
    )
    caption = (
        "CT = mean cross-track error (eq. 12, mm), VE = mean velocity error (eq. 13, mm/s); ours = "
        "mean over the runs of a cell, min–max = their range, paper = Table III. "
        f"Geometry: {geometry}. Settings: {settings_text(runs)}. Gains: {gains_text(runs)}. "
        f"Starts: {_starts_text(runs)}."
    )
    return Table(
        tuple(header), tuple(rows), align="ll" + "rlr" * 2 + "rr", caption=caption, key="table3"
    )


def _starts_text(runs: pl.DataFrame) -> str:
    """How the start headings of the runs of one cell vary."""
    counts = runs.group_by("scenario", "controller", "dt").len()["len"]
    per = int(counts.max()) if counts.len() else 0
    nom = nominal_runs(runs)
    offs = []
    if per > 1:
        df = runs.join(
            nom.select("scenario", "controller", "heading_offset"), on=["scenario", "controller"]
        )
        wx, wy = df["waypoints_x"].to_list(), df["waypoints_y"].to_list()
        h0 = np.array([math.atan2(b[1] - b[0], a[1] - a[0]) for a, b in zip(wx, wy, strict=True)])
        offs = np.abs(df["start_heading"].to_numpy() - h0)
        offs = offs[offs > 0]
    if per <= 1 or len(offs) == 0:
        return "every run starts on waypoint 0 facing waypoint 1"
    return (
        f"{per} start headings per cell and dt: on waypoint 0 facing waypoint 1, and that "
        f"heading offset by ±{np.min(offs):.0e} … ±{np.max(offs):.0e} rad"
    )


def _reductions(t: pl.DataFrame, ours: dict[str, float]) -> Table:
    """The complex trajectory's reductions by the new controller: ours (``ours``, %, from the
    verdict), the paper's claim (Sec. IV) and what its own Table III gives."""

    row = t.filter(pl.col("scenario") == "complex")
    rows = []
    for m, reduction in ours.items():
        short, unit, eq = TABLE3_METRICS[m]
        std = row.filter(pl.col("controller") == "standard")[m][0]
        new = row.filter(pl.col("controller") == "new")[m][0]
        rows.append(
            (
                f"{short} ({eq}, {unit})",
                num(std),
                num(new),
                f"{reduction:.1f} %",
                f"{PAPER_REDUCTIONS[m]:g} %",
                f"{paper_reduction(m):.1f} %",
            )
        )
    caption = (
        "Complex trajectory: reduction by the new controller = (standard − new) / standard, of "
        "the means over the runs of the cell above. The paper (Sec. IV) quotes "
        + " and ".join(f"{PAPER_REDUCTIONS[m]:g} %" for m in TABLE3_METRICS)
        + "; its own Table III gives "
        + " and ".join(f"{paper_reduction(m):.1f} %" for m in TABLE3_METRICS)
        + "."
    )
    return Table(
        (
            "error",
            "standard (ours)",
            "new (ours)",
            "reduction (ours)",
            "reduction (paper, Sec. IV)",
            "reduction (paper, from Table III)",
        ),
        tuple(rows),
        align="lrrrrr",
        caption=caption,
        key="reductions",
    )
