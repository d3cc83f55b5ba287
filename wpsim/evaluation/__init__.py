"""A scorecard for any controller in one call: :func:`evaluate` runs controllers on a
versioned benchmark suite (:mod:`wpsim.evaluation.suite`) beside the six built-ins, and writes
a card ranking them with 95 % intervals (:mod:`wpsim.report.scorecard`), built from the logs
alone. ``wpsim evaluate`` is its command line; docs/evaluate.md says what it does and why.

- :mod:`wpsim.evaluation.suite`: the suite (``data/suites/v1.toml``), its version and digest;
- :mod:`wpsim.evaluation.runs`: the built-ins' results (made once, kept under
  ``data/runs/suites/``) and each evaluated controller's runs, its failures caught;
- this module: the orchestration and the :class:`Scorecard` it returns.

Example::

    import wpsim

    card = wpsim.evaluate(["examples.my_law:LineOfSight"], suite="v1", out="reports/mine")
    card.rankings.filter(metric="mean_cross_track")  # polars
    card.html  # reports/mine/index.html

Report layer: it runs the experiments and builds the card.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from wpsim.evaluation.runs import (
    RESULTS_DIR,
    Builtins,
    Evaluated,
    builtin_results,
    probe,
    run_controller,
    safe_name,
)
from wpsim.evaluation.suite import DEFAULT_SUITE, Suite, load_suite

__all__ = ["DEFAULT_OUT", "Scorecard", "evaluate"]

#: Where the card is written without ``out``.
DEFAULT_OUT = os.path.join("reports", "evaluate")
#: What a card's directory holds that :func:`evaluate` writes (and replaces with ``force``).
_WRITTEN = ("index.html", "README.md", "figures", "runs")


@dataclass(frozen=True, slots=True, eq=False)
class Scorecard:
    """What :func:`evaluate` made.

    Attributes:
        suite: the suite (its ``label``, ``digest``).
        directory, html, markdown, figures: the card written (``index.html``, ``README.md``,
            ``figures/*.png|svg``).
        rankings: one row per (metric, robot model, controller): mean, 95 % interval, rank,
            paired difference to the best (:func:`wpsim.report.scorecard.rankings`).
        turns: eq. 12 and eq. 13 per turn-angle bin (:func:`wpsim.analysis.turn_table`).
        paper: eq. 12 and eq. 13 on the paper's four trajectories.
        chattering: the share of steps with ω at its limit, per controller and model.
        runs: one row per run of every controller (the metrics of the card).
        failures: one row per failing run named (controller, kind, part, robot_model,
            gain_set, run, path, reason).
        verdicts: the findings in words.
        evaluated: each evaluated controller's record (:class:`wpsim.evaluation.runs.Evaluated`).
        builtins: the built-ins' results used (and whether this call made them).
        seconds, cpu_seconds: wall and CPU time of the whole evaluation (this process), s.
    """

    suite: Suite
    directory: Path
    html: Path
    markdown: Path
    figures: tuple[Path, ...]
    rankings: pl.DataFrame
    turns: pl.DataFrame
    paper: pl.DataFrame
    chattering: pl.DataFrame
    runs: pl.DataFrame
    failures: pl.DataFrame
    verdicts: tuple[str, ...]
    evaluated: tuple[Evaluated, ...]
    builtins: Builtins
    seconds: float
    cpu_seconds: float

    @property
    def ok(self) -> bool:
        """Whether every controller evaluated has a result everywhere (no fatal failure)."""
        return not any(f.fatal for e in self.evaluated for f in e.failures)


def _failures_frame(records: Sequence[Evaluated]) -> pl.DataFrame:
    rows = []
    for e in records:
        for f in e.failures:
            named = f.runs or ((-1, "", f.reason),)
            for run, path, reason in named:
                rows.append(
                    {
                        "controller": f.controller,
                        "kind": f.kind,
                        "part": f.part,
                        "robot_model": f.robot_model,
                        "gain_set": f.gain_set,
                        "n_runs": f.n_runs,
                        "run": None if run < 0 else run,
                        "path": path or None,
                        "reason": reason,
                    }
                )
    schema = {
        "controller": pl.String,
        "kind": pl.String,
        "part": pl.String,
        "robot_model": pl.String,
        "gain_set": pl.String,
        "n_runs": pl.Int64,
        "run": pl.Int64,
        "path": pl.String,
        "reason": pl.String,
    }
    return pl.DataFrame(rows, schema=schema)


def _names(controllers: str | Sequence[str]) -> list[str]:
    if isinstance(controllers, str):
        controllers = controllers.split(",")
    names = [c.strip() for c in controllers]
    if not names or any(not c for c in names):
        raise ValueError(
            f"give one or more controllers (a built-in name or module:Class), got {controllers!r}"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"a controller is listed twice: {', '.join(names)}")
    return names


def evaluate(
    controllers: str | Sequence[str],
    *,
    suite: str | os.PathLike[str] | Suite = DEFAULT_SUITE,
    tune: bool = False,
    out: str | os.PathLike[str] = DEFAULT_OUT,
    results: str | os.PathLike[str] = RESULTS_DIR,
    force: bool = False,
    progress: bool | None = False,
    command: str = "",
) -> Scorecard:
    """Evaluate ``controllers`` (built-in names or import paths ``module:Class``, a list or
    a comma-separated string) on ``suite`` beside the built-ins, and write the card into
    ``out``.

    Each controller is checked first (it imports, compiles under every robot model of the
    suite and runs a step); the built-ins' results are reused from ``results`` (made there
    the first time, :func:`wpsim.evaluation.runs.builtin_results`); each controller is then
    (with ``tune``) tuned on the suite's training set and swept on its parts, its logs under
    ``<out>/runs/<name>/``; a controller that raises, returns a non-finite command, never
    arrives or fails to tune gets its failure on the card, and no one else's results change.
    With ``tune``, the card ranks every controller at its tuned gains (the built-ins' tuned
    on the same training set), else at its default gains.

    Args:
        progress: progress bars on stderr (None: on a terminal; False: silent).
        command: the command line to print on the card (default: this call as ``wpsim
            evaluate`` would be given it).

    Raises:
        ValueError: a bad suite, an unknown or broken controller, two controllers of one
            name, or a controller named as a built-in; before any work.
        FileExistsError: ``out`` holds a card and ``force`` is False.
    """
    from wpsim.controllers import BUILTIN
    from wpsim.progress import Progress
    from wpsim.report.scorecard import build_card

    t0, cpu0 = time.perf_counter(), time.process_time()
    names = _names(controllers)
    the_suite = load_suite(suite)
    directory = Path(out)
    if not force and any((directory / n).exists() for n in _WRITTEN):
        raise FileExistsError(
            f"{os.fspath(directory)} holds a card of an earlier evaluation; give force=True "
            "(--force) to replace it, or another out (--out)"
        )
    loaded = _load(names, the_suite)

    def make(label: str, unit: str) -> Progress:
        return Progress(label=label, unit=unit, enabled=progress)

    builtins = builtin_results(the_suite, root=results, progress=make)
    if force:
        _clear(directory)
    directory.mkdir(parents=True, exist_ok=True)
    records = []
    for spec, ctrl in loaded.items():
        if spec in BUILTIN:
            tuned = next((t for t in builtins.tuned if f"tune-{ctrl.name}-" in Path(t).name), None)
            records.append(
                Evaluated(spec, ctrl.name, builtin=True, logs=builtins.logs, tuned=tuned)
            )
            continue
        where = directory / "runs" / safe_name(ctrl.name)
        records.append(run_controller(the_suite, spec, where, tune=tune, progress=make))
    line = command or " ".join(
        [
            "wpsim evaluate",
            ",".join(names),
            *(["--tune"] if tune else []),
            "--suite",
            os.fspath(suite) if not isinstance(suite, Suite) else the_suite.source,
            "--out",
            os.fspath(directory),
        ]
    )
    gain_set = "tuned" if tune else "default"
    card = build_card(the_suite, builtins, records, directory, gain_set=gain_set, command=line)
    return Scorecard(
        suite=the_suite,
        directory=directory,
        html=card.html,
        markdown=card.markdown,
        figures=card.figures,
        rankings=card.rankings,
        turns=card.turns,
        paper=card.paper,
        chattering=card.chattering,
        runs=card.runs,
        failures=_failures_frame(records),
        verdicts=card.verdicts,
        evaluated=tuple(records),
        builtins=builtins,
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - cpu0,
    )


def _load(names: Sequence[str], suite: Suite) -> dict[str, object]:
    """Each controller of ``names`` loaded, a user's checked first (it imports, compiles under
    every robot model of ``suite`` and runs a step: :func:`probe`), by its spec.

    Raises:
        ValueError: a controller that does not load, compile or run; one named as a built-in;
            two of one name.
    """
    from wpsim import controllers as registry
    from wpsim.controllers import BUILTIN

    loaded = {}
    for spec in names:
        if spec in BUILTIN:
            loaded[spec] = registry.get(spec)
            continue
        ctrl = probe(spec, suite.robot_models)  # ValueError: does not load, compile or run
        if ctrl.name in BUILTIN:
            raise ValueError(
                f"controller {spec!r} is named {ctrl.name!r}, as a built-in: give it a name of "
                "its own (its name attribute)"
            )
        loaded[spec] = ctrl
    seen: dict[str, str] = {}
    for spec, ctrl in loaded.items():
        if ctrl.name in seen:
            raise ValueError(
                f"controllers {seen[ctrl.name]!r} and {spec!r} are both named {ctrl.name!r}: "
                "the card tells controllers apart by name"
            )
        seen[ctrl.name] = spec
    return loaded


def _clear(directory: Path) -> None:
    """Remove what :func:`evaluate` writes into ``directory`` (:data:`_WRITTEN`), nothing else."""
    for n in _WRITTEN:
        target = directory / n
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
