"""What every section builder is given: the inputs, where figures go, progress, the main
job's facts, and the data several sections share (read or computed once).

A section (:mod:`wpsim.report.sections`) is ``build(ctx: Context) -> Section``; it reads the
inputs through the context, saves its figures with :meth:`Context.save`, and says what it does
through :meth:`Context.note`.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from wpsim.progress import Progress
from wpsim.report import figures as figs
from wpsim.report.inputs import Inputs
from wpsim.report.jobs import MainJob
from wpsim.report.tables import nominal_runs, turn_angle_table

__all__ = ["PAPER_TRACE_COLUMNS", "Context", "TurnTable"]

#: The trace columns the figures of the paper's trajectories draw (mm, mm/s, rad/s, s).
PAPER_TRACE_COLUMNS: tuple[str, ...] = ("t", "x", "y", "cross_track", "v", "omega")

#: :func:`wpsim.report.tables.turn_angle_table`'s answer: the table (or None), the sentence
#: that defines it, and what is missing.
TurnTable = tuple[pl.DataFrame | None, str, list[str]]

Traces = dict[tuple[str, int], pl.DataFrame]


@dataclass(eq=False)
class Context:
    """The shared state of one report build.

    Attributes:
        inputs: the logs, read (:func:`wpsim.report.inputs.load_inputs`).
        fig_dir: where figures are written (``<out>/figures``).
        progress: where notes go (:class:`wpsim.progress.Progress`).
        job: the main job's facts (:mod:`wpsim.report.jobs`).
        performance_dir: the folder of the performance manifest (``performance.json``); None
            for no performance section.
        figure_stems: the stems a section may save (the registry's).
        written: stems written so far, in order.
        turn_table: a Future of :meth:`turns`'s answer, if one was started ahead.
    """

    inputs: Inputs
    fig_dir: Path
    progress: Progress
    job: MainJob
    performance_dir: Path | None
    figure_stems: Collection[str]
    written: list[str] = field(default_factory=list)
    turn_table: Future[TurnTable] | None = None
    _paper: tuple[pl.DataFrame, Traces] | None = None

    def note(self, message: str) -> None:
        """Say what the build is doing now ("drawing fig7-complex")."""
        self.progress.note(message)

    def save(self, fig: Any, stem: str) -> None:
        """Write ``fig`` as ``<fig_dir>/<stem>.png`` and ``.svg`` and record it."""
        if stem not in self.figure_stems:
            raise AssertionError(f"figure stem {stem!r} is not in the sections' FIGURES")
        self.note(f"drawing {stem}")
        figs.save(fig, self.fig_dir, stem)
        self.written.append(stem)

    def turns(self) -> TurnTable:
        """:func:`~wpsim.report.tables.turn_angle_table` of the inputs, computed once (on the
        thread :func:`wpsim.report.build.make_report` started, if any) for every section that
        shows it."""
        if self.turn_table is None:
            self.turn_table = Future()
            self.turn_table.set_result(self.compute_turns())
        return self.turn_table.result()

    def compute_turns(self) -> TurnTable:
        """The per-turn aggregation of the random runs, not cached (see :meth:`turns`)."""
        return turn_angle_table(self.inputs, trace_command=self.job.sweep_random)

    def traces(self, chosen: pl.DataFrame, columns: Sequence[str]) -> Traces:
        """Trace rows (sorted by step) of the runs in ``chosen`` (columns ``log``, ``run``), by
        (log, run); one scan of each log."""
        out: Traces = {}
        if chosen.height == 0:
            return out
        by_log = chosen.group_by("log", maintain_order=True).agg(pl.col("run"))
        for path, ids in by_log.iter_rows():
            log = next(lg for lg in self.inputs.sweeps if lg.path == path)
            df = (
                log.trace()
                .filter(pl.col("run").is_in(ids))
                .select("run", "step", *columns)
                .collect()
                .sort("run", "step")
            )
            for (run,), part in df.group_by("run"):
                out[(path, int(run))] = part  # type: ignore[arg-type]
        return out

    def paper_traces(self) -> tuple[pl.DataFrame, Traces]:
        """The unperturbed run of every (scenario, controller) of the paper's trajectories
        (:func:`~wpsim.report.tables.nominal_runs`) and their traces (columns
        :data:`PAPER_TRACE_COLUMNS`), read once for all the sections that draw them."""
        if self._paper is None:
            nominal = nominal_runs(self.inputs.paper_runs())
            self.note("reading the traces of the paper's trajectories")
            self._paper = (nominal, self.traces(nominal, PAPER_TRACE_COLUMNS))
        return self._paper
