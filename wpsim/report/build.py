"""Building a report from log files alone: sweep logs (:mod:`wpsim.logs`) and tuning logs
(:mod:`wpsim.tune.log`). Nothing is simulated here, so a report can be rebuilt from files a
colleague sends.

:func:`build` reads the inputs, runs every section of :data:`wpsim.report.sections.SECTIONS`
(each draws the figures it has the data for, PNG and SVG under ``<out>/figures/``), and writes
``<out>/index.html`` and ``<out>/README.md``. A part whose data are not in the inputs (no
tuning log, no random sweep, …) is replaced by a notice saying what is missing and which
command makes it.

Which input feeds which item:

=================================  ==========================================================
item                               data
=================================  ==========================================================
Table III, reductions              runs of the paper's scenarios (turn-45, turn-90, turn-135,
                                   complex) in any sweep log, both controllers
Fig. 2, 6, 7, corner zoom          the traces of those runs (the unperturbed start)
Fig. 5                             tuning logs of the standard and new controllers on one path
turn angle, max |T|                runs of random polylines (``seed`` set) in any sweep log,
                                   at default gains
every controller, default/tuned    the same runs, every controller and gain set
                                   (``wpsim sweep --tuned``)
robust tuning                      tuning logs on several polylines
performance                        the benchmark page's manifest (``performance.json``)
=================================  ==========================================================

Units: mm, mm/s, rad/s, s; angles in tables in degrees.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from wpsim.progress import Progress
from wpsim.report import figures as figs
from wpsim.report import jobs, render
from wpsim.report.context import Context
from wpsim.report.inputs import Inputs, load_inputs
from wpsim.report.jobs import MainJob, main_job
from wpsim.report.model import Report
from wpsim.report.reproducibility import reproducibility
from wpsim.report.sections import FIGURE_STEMS, SECTIONS
from wpsim.report.sections.performance import DEFAULT_DIR as PERFORMANCE_DIR
from wpsim.report.summary import glance, summary

__all__ = ["FIGURE_STEMS", "PERFORMANCE_DIR", "BuiltReport", "build", "make_report"]


@dataclass(frozen=True, slots=True)
class BuiltReport:
    """What :func:`build` wrote: the report, its folder, the two pages and the figure stems."""

    report: Report
    directory: Path
    html: Path
    markdown: Path
    figures: tuple[str, ...]


def make_report(
    inputs: Inputs,
    *,
    name: str,
    fig_dir: Path,
    command: str,
    progress: Progress | None = None,
    job: MainJob | None = None,
    performance_dir: str | os.PathLike[str] | None = None,
) -> tuple[Report, list[str]]:
    """Run every section on ``inputs`` (drawing the figures into ``fig_dir``) and assemble the
    :class:`~wpsim.report.model.Report`; returns it and the stems of the figures written.

    ``command`` is the command that rebuilds the report; ``job`` the main job's facts
    (default :func:`wpsim.report.jobs.main_job`); ``performance_dir`` the folder of the
    benchmark page's manifest (None: :data:`PERFORMANCE_DIR` when the working directory is
    the checkout wpsim runs from, else no performance section: the page measures that
    checkout, not the reader's logs)."""
    if performance_dir is None and jobs.in_checkout():
        performance_dir = PERFORMANCE_DIR
    ctx = Context(
        inputs=inputs,
        fig_dir=fig_dir,
        progress=Progress.quiet() if progress is None else progress,
        job=main_job() if job is None else job,
        performance_dir=None if performance_dir is None else Path(performance_dir),
        figure_stems=FIGURE_STEMS,
    )
    # The per-turn aggregation decompresses the random sweep's whole trace (polars and zstd
    # release the GIL): it runs on a thread while the figures before it are drawn.
    with ThreadPoolExecutor(1, thread_name_prefix="wpsim-report-turns") as pool:
        if inputs.random_runs().height:
            ctx.turn_table = pool.submit(ctx.compute_turns)
        with figs.literal_text():  # names from the logs are drawn as written
            built = (section.build(ctx) for section in SECTIONS)
            sections = tuple(s for s in built if s is not None)  # None: not for these inputs
    report = Report(
        name=name,
        title=f"wpsim report: {name}",
        summary=summary(inputs),
        sections=sections,
        reproducibility=reproducibility(inputs, command),
        missing=tuple(dict.fromkeys(m for s in sections for m in s.missing)),  # once each
        glance=glance(sections),
    )
    return report, ctx.written


def build(
    paths: Sequence[str | os.PathLike[str]],
    *,
    name: str,
    out_dir: str | os.PathLike[str] | None = None,
    progress: Progress | None = None,
    performance_dir: str | os.PathLike[str] | None = None,
) -> BuiltReport:
    """Build ``<out_dir>/index.html`` and ``<out_dir>/README.md`` (default out_dir
    ``reports/<name>``) and their figures from the log files ``paths``.

    ``progress`` (None: silent) gets a note per phase; ``performance_dir`` is the folder of
    the benchmark page (``performance.json``; None: ``reports/performance`` when the working
    directory is wpsim's checkout, else no performance section).

    Raises:
        ValueError: a bad name, or an input that is not a wpsim sweep or tuning log;
        FileNotFoundError: a missing input. Both before anything is written.
    """
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ValueError(f"report name must be a plain folder name, got {name!r}")
    progress = Progress.quiet() if progress is None else progress
    directory = Path(out_dir) if out_dir is not None else Path("reports") / name
    inputs = load_inputs(paths, progress=progress)
    fig_dir = directory / render.FIGURE_DIR
    fig_dir.mkdir(parents=True, exist_ok=True)
    for stem in FIGURE_STEMS:  # an earlier build's figures, which this one may not redraw
        for ext in (".png", ".svg"):
            (fig_dir / f"{stem}{ext}").unlink(missing_ok=True)
    command = shlex.join(
        [
            "wpsim",
            "report",
            "--name",
            name,
            *(["--performance", os.fspath(performance_dir)] if performance_dir else []),
            *(os.fspath(p) for p in paths),
        ]
    )
    report, written = make_report(
        inputs,
        name=name,
        fig_dir=fig_dir,
        command=command,
        progress=progress,
        performance_dir=performance_dir,
    )
    progress.note("writing index.html and README.md")
    html_path = directory / "index.html"
    md_path = directory / "README.md"
    html_path.write_text(render.to_html(report), encoding="utf-8")
    md_path.write_text(render.to_markdown(report), encoding="utf-8")
    return BuiltReport(report, directory, html_path, md_path, tuple(written))
