"""Fig. 5 of the paper: the Pareto fronts of the tuning of the standard and new controllers (eq.
12 mm against eq. 13 mm/s; the optimiser each log records, SMPSO by default, the paper's MOPSO
with ``--preset paper``), with point A, from their tuning logs."""

from __future__ import annotations

from wpsim.report import figures as figs
from wpsim.report.context import Context
from wpsim.report.inputs import CONTROLLER_ORDER
from wpsim.report.model import FigureRef, Section
from wpsim.report.sections._tuning import reference_point, tune_caption, tune_table

FIGURES: tuple[str, ...] = ("fig5-pareto",)

TITLE = "Fig. 5: Pareto fronts of the tuning, with point A"


def build(ctx: Context) -> Section:
    tunes = [t for c in CONTROLLER_ORDER if (t := ctx.inputs.tune_for(c, robust=False))]
    have = {t.controller for t in tunes}
    missing = tuple(
        f"tuning log of the {c} controller (make it with `{ctx.job.tune_for(c)}`)"
        for c in CONTROLLER_ORDER
        if c not in have
    )
    # Tuning logs record no command line: the main job's.
    command = " && ".join(ctx.job.tune_for(c) for c in CONTROLLER_ORDER)
    if not tunes:
        return Section("fig5", TITLE, missing=missing, command=command)
    references = {t.controller: r for t in tunes if (r := reference_point(t)) is not None}
    fig, axes = figs.new_figure(len(tunes) + 1, 1, width=3.6 * (len(tunes) + 1), height=3.8)
    letters = "abc"
    for i, t in enumerate(tunes):
        pa = t.point_a
        figs.pareto_fronts(
            axes[0, i],
            {t.controller: t.front_F},
            point_a={} if pa is None else {t.controller: pa[1]},
            evaluations={t.controller: t.history_F},
            references={k: v for k, v in references.items() if k == t.controller},
            title=f"({letters[i]}) {t.controller}, tuned on {t.scenario}",
        )
    figs.pareto_fronts(
        axes[0, len(tunes)],
        {t.controller: t.front_F for t in tunes},
        point_a={t.controller: pa[1] for t in tunes if (pa := t.point_a) is not None},
        origin=True,
        title=f"({letters[len(tunes)]}) the fronts together, from the origin",
    )
    ctx.save(fig, "fig5-pareto")
    caption = (
        "Lines: the final non-dominated front of each controller's tuning; faint dots: every "
        "evaluation (the view is cut to the front); stars: point A; diamonds: the controller's "
        "default gains (the paper's point A) re-measured over more start headings. The last "
        "panel puts both fronts on axes from the origin, as the paper compares them. "
        "Objectives: eq. 12 and eq. 13 on the tuning path, each the mean over the start "
        "headings of an evaluation. " + " | ".join(tune_caption(t) for t in tunes)
    )
    return Section(
        "fig5",
        TITLE,
        tables=(tune_table(tunes, key="tuning", test=False),),
        figures=(FigureRef("fig5-pareto", "Pareto fronts with point A", caption),),
        command=command,
        missing=missing,
    )
