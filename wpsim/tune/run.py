"""The tuning job: tune a controller's gains as the paper's Sec. III does, and report on it.

:func:`tune` runs the multi-objective optimiser of :func:`wpsim.tune.mopso.minimize` (SMPSO
unless ``config.algorithm`` says otherwise; ``"mopso"`` is the paper's) on the
:class:`~wpsim.tune.objective.TuningObjective` (eq. 12 mm, eq. 13 mm/s) within the gain bounds of
Table I (``controller.gain_bounds``), picks point "A" of the front (:mod:`wpsim.tune.select`),
re-measures A with more start-heading replicates, on held-out test polylines if any, and
measures the controller's default gains (the paper's "A" for the built-in controllers) the same
way for reference. :meth:`TuneResult.write` saves the JSON summary and the MCAP log of every
evaluation (:mod:`wpsim.tune.log`).

:func:`compare_fronts` compares two controllers' fronts as the paper's Fig. 5 does;
:func:`seed_spread` says how stable point A is across optimiser seeds.

Choices made here (each measured; see docs/tuning.md):

* ``n_particles`` = :data:`DEFAULT_PARTICLES` = 100, chosen for optimisation quality: on the
  paper's objective (new law, 5 000 evaluations, seeds 0–4; ``python -m bench.bench_tune``)
  SMPSO's normalised hypervolume is 1.0700 ± 0.0003 with 100 × 50 against 1.0673 ± 0.0001
  with 1 000 × 5, and 100 × 50 leads at 1 000 and 2 500 evaluations as well; with the compiled
  kernel a robot-step costs the same in a swarm of 100 as of 1 000 (0.5 s either way), so the
  old reason for large swarms (a fixed numpy cost per step) is gone.
* ``t_max`` = :data:`TUNE_TIME_FACTOR` × longest path length L / v_r unless given (50 s on the
  3π/4 turn, instead of the simulator's 3 L / v_r + 20 s = 95 s). Gain vectors that cannot turn
  (k2 = k3 = 0 for the standard law, k1 = k2 = 0 for the new one: ω ≡ 0, the robot stops at the
  first waypoint) never arrive; the swarm puts some particles exactly on the bounds in every
  iteration, and each such run holds its iteration for t_max / dt steps, so the limit sets the
  cost of an iteration. The limit cuts nothing that could be on a front: eq. 13 is at least
  |Σ (v_r − v_i)| / n = v_r − D / T for a run of duration T that travels D mm (v ≥ v_min = 0),
  so a run slower than 2 L / v_r has eq. 13 ≥ v_r (1 − D / 2L), i.e. ≥ 20 mm/s unless it
  travels far more than the path (front points on the 3π/4 turn have eq. 13 < 2.9 mm/s, which
  needs D > 1.85 L). On the 3π/4 turn, 1 000 uniformly random gain vectors of either law all
  arrive within 46 s and every front point within 27 s. The number of evaluations that did not
  arrive is reported; ``t_max`` can be given.
* The held-out test paths are longer than the training path, so A and the default gains are
  measured on each with its own limit, 3 L / v_r + 20 s as in ``wpsim run`` and ``wpsim sweep``
  (a given ``t_max`` applies to both sets).
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wpsim import defaults
from wpsim._types import F64, I64
from wpsim.controllers import Controller, get
from wpsim.kernel import fmath
from wpsim.progress import Progress
from wpsim.sim import SimSettings
from wpsim.textformat import plural, text_table
from wpsim.tune.config import (
    DEFAULT_PARTICLES,
    DEFAULT_VALIDATION_REPLICATES,
    TUNE_TIME_FACTOR,
    TuneConfig,
    tune_t_max,
)
from wpsim.tune.indicators import hypervolume_2d, non_dominated_mask
from wpsim.tune.mopso import ALGORITHM_LABELS, ParetoResult, minimize
from wpsim.tune.objective import (
    OBJECTIVE_UNITS,
    OBJECTIVES,
    Evaluation,
    TuningObjective,
    heading_offsets,
    open_evaluator,
)
from wpsim.tune.select import select_a

__all__ = [
    "DEFAULT_PARTICLES",
    "DEFAULT_VALIDATION_REPLICATES",
    "TUNE_TIME_FACTOR",
    "Assessment",
    "FrontComparison",
    "TuneConfig",
    "TuneResult",
    "compare_fronts",
    "default_stem",
    "outputs",
    "remeasure_front",
    "seed_spread",
    "tune",
    "tune_t_max",
]

#: Reference point of the hypervolumes of :func:`compare_fronts` and :func:`seed_spread`
#: (objectives divided by their largest value over the fronts compared).
HV_REFERENCE = (1.1, 1.1)


@dataclass(frozen=True, slots=True)
class Assessment:
    """One gain vector measured on a set of runs.

    Attributes:
        label: what was measured, e.g. "train" or "test".
        gains: (K,) gains.
        mean: (2,) eq. 12 (mm) and eq. 13 (mm/s), mean over the runs (runs that timed out
            included, measured up to t_max; NaN if the controller diverged).
        std: (2,) standard deviation over the runs.
        runs: number of runs (paths × replicates).
        arrived_fraction: share of the runs that arrived.
    """

    label: str
    gains: F64
    mean: F64
    std: F64
    runs: int
    arrived_fraction: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "gains": self.gains.tolist(),
            "objectives": dict(zip(OBJECTIVES, self.mean.tolist(), strict=True)),
            "std": dict(zip(OBJECTIVES, self.std.tolist(), strict=True)),
            "runs": self.runs,
            "arrived_fraction": self.arrived_fraction,
        }


def _assessment(e: Evaluation, i: int, gains: F64, label: str) -> Assessment:
    return Assessment(
        label=label,
        gains=np.array(gains, dtype=np.float64),
        mean=e.F[i].copy(),
        std=e.spread[i].copy(),
        runs=e.runs,
        arrived_fraction=float(e.arrived_fraction[i]),
    )


@dataclass(frozen=True, slots=True, eq=False)
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes:
        config: what was asked for.
        controller: the controller's name; gain_names its K gains.
        lower, upper: (K,) bounds searched.
        settings: the simulation settings used (t_max filled in), s and mm.
        pareto: the optimiser's result (front ``X`` (A, K), ``F`` (A, 2) sorted by eq. 12, and
            the history of every evaluation).
        evaluations: per-evaluation details aligned with ``pareto.history_X`` (E rows).
        iteration: (E,) swarm iteration of each evaluation.
        selected: row of point A in the front.
        validation: A re-measured on the training paths with more replicates.
        test: A on the held-out test paths (None without test paths).
        reference: the controller's default gains measured like ``validation`` (the paper's
            point A for the built-in controllers).
        reference_test: the default gains on the test paths (None without test paths).
        timings: wall-clock seconds: "total", "simulate" (inside the objective) and
            "optimiser" (the rest of the optimisation loop), "assess" (A and reference).
    """

    config: TuneConfig
    controller: str
    gain_names: tuple[str, ...]
    lower: F64
    upper: F64
    settings: SimSettings
    pareto: ParetoResult
    evaluations: Evaluation
    iteration: I64
    selected: int
    validation: Assessment
    test: Assessment | None
    reference: Assessment
    reference_test: Assessment | None
    timings: dict[str, float]

    @property
    def front_X(self) -> F64:
        """(A, K) gains of the front, sorted by eq. 12."""
        return self.pareto.X

    @property
    def front_F(self) -> F64:
        """(A, 2) objectives of the front: eq. 12 (mm), eq. 13 (mm/s)."""
        return self.pareto.F

    @property
    def a_gains(self) -> F64:
        """(K,) gains of point A."""
        return self.pareto.X[self.selected]

    @property
    def a_objectives(self) -> F64:
        """(2,) objectives of point A as the optimiser measured them."""
        return self.pareto.F[self.selected]

    @property
    def n_timed_out(self) -> int:
        """Evaluations with a run that did not arrive (infeasible when arrival is required)."""
        return int(self.evaluations.timed_out.sum())

    @property
    def n_diverged(self) -> int:
        """Evaluations with a non-finite controller command."""
        return int(self.evaluations.diverged.sum())

    @property
    def reference_dominated_by(self) -> int:
        """Front points that dominate the default gains' re-measured objectives."""
        ref = self.reference.mean
        if not np.isfinite(ref).all():
            return 0
        front = self.front_F
        no_worse = np.less_equal(front, ref).all(axis=1)
        better = np.less(front, ref).any(axis=1)
        return int((no_worse & better).sum())

    @property
    def evaluations_per_s(self) -> float:
        return self.pareto.n_evaluations / max(self.timings["total"], 1e-12)

    def summary(self, *, timings: bool = True) -> dict[str, Any]:
        """JSON-able summary (NaN as None). ``timings=False`` leaves out the wall-clock
        measurements, so that the same seed gives the same summary."""
        from wpsim.tune.log import _clean

        n_iter = int(self.iteration.max()) + 1 if self.iteration.size else 0
        out: dict[str, Any] = {
            "controller": self.controller,
            "gain_names": list(self.gain_names),
            "bounds": self._bounds_list(),
            "objectives": list(OBJECTIVES),
            "units": dict(OBJECTIVE_UNITS),
            "scenario": self.config.scenario,
            "n_paths": len(self.config.paths),
            "n_test_paths": len(self.config.test_paths),
            "settings": dataclasses.asdict(self.settings),
            "algorithm": self.pareto.algorithm,
            "seed": self.config.seed,
            "n_particles": self.config.n_particles,
            "iterations": n_iter,
            "replicates": self.config.replicates,
            "runs_per_evaluation": self.evaluations.runs,
            "n_evaluations": self.pareto.n_evaluations,
            "n_nonfinite": self.pareto.n_nonfinite,
            "n_timed_out": self.n_timed_out,
            "n_diverged": self.n_diverged,
            "normalisation": self.config.normalisation,
            "front": [
                {
                    "gains": dict(zip(self.gain_names, x.tolist(), strict=True)),
                    "objectives": dict(zip(OBJECTIVES, f.tolist(), strict=True)),
                }
                for x, f in zip(self.front_X, self.front_F, strict=True)
            ],
            "selected": {
                "index": self.selected,
                "gains": dict(zip(self.gain_names, self.a_gains.tolist(), strict=True)),
                "objectives": dict(zip(OBJECTIVES, self.a_objectives.tolist(), strict=True)),
            },
            "validation": self.validation.to_dict(),
            "test": None if self.test is None else self.test.to_dict(),
            "reference": self.reference.to_dict(),
            "reference_dominated_by": self.reference_dominated_by,
            "reference_test": None
            if self.reference_test is None
            else self.reference_test.to_dict(),
        }
        if "robot_model" in (record := self.config.to_dict()):
            out["robot_model"] = record["robot_model"]
            out["noise_replicates"] = record["noise_replicates"]
        if timings:
            out["timings_s"] = dict(self.timings)
            out["evaluations_per_s"] = self.evaluations_per_s
        return _clean(out)

    def text(self, *, max_rows: int | None = None) -> str:
        """The front (all rows, or ``max_rows`` spread evenly plus A) and point A, as text."""
        f = self.front_F
        rows_idx = list(range(f.shape[0]))
        if max_rows is not None and f.shape[0] > max_rows:
            pick = set(np.linspace(0, f.shape[0] - 1, max(max_rows, 2)).round().astype(int))
            pick.add(self.selected)
            rows_idx = sorted(pick)
        header = ["", *self.gain_names, "eq.12 mm", "eq.13 mm/s"]
        rows = [
            [
                "A" if i == self.selected else str(i),
                *(f"{g:.4g}" for g in self.front_X[i]),
                f"{f[i, 0]:.4f}",
                f"{f[i, 1]:.4f}",
            ]
            for i in rows_idx
        ]
        n_iter = int(self.iteration.max()) + 1 if self.iteration.size else 0
        s = self.settings
        lines = [
            f"tuned {self.controller} ({', '.join(self.gain_names)}) on {self.config.scenario} "
            f"({len(self.config.paths)} path(s) x {self.config.replicates} start heading(s) "
            f"per evaluation{_model_text(self.config)}); "
            f"{ALGORITHM_LABELS.get(self.pareto.algorithm, self.pareto.algorithm)}"
            f", seed {self.config.seed}, "
            f"{plural(self.pareto.n_evaluations, 'evaluation')} = "
            f"{plural(n_iter, 'iteration')} of {self.config.n_particles}",
            f"dt {s.dt:g} s, tolerance {s.tolerance:g} mm, t_max {s.t_max:g} s, "
            f"integrator {s.integrator}; bounds "
            + ", ".join(
                f"{n} {a:g}:{b:g}"
                for n, a, b in zip(self.gain_names, self.lower, self.upper, strict=True)
            ),
            f"infeasible (NaN) evaluations: {self.pareto.n_nonfinite} "
            f"({self.n_timed_out} did not arrive, {self.n_diverged} diverged)",
            "",
            f"Pareto front ({f.shape[0]} points"
            + (f", {len(rows_idx)} shown" if len(rows_idx) < f.shape[0] else "")
            + ", sorted by eq. 12):",
            text_table(header, rows, align="r" * len(header)),
            "",
            f"point A (least mean square of the objectives, normalised "
            f"'{self.config.normalisation}' over the front): "
            + _gains_text(self.gain_names, self.a_gains)
            + f" -> eq.12 {self.a_objectives[0]:.4f} mm, eq.13 {self.a_objectives[1]:.4f} mm/s",
            _assess_text("A re-measured", self.validation),
        ]
        per_path = ""
        if self.config.settings.t_max is None:
            per_path = (
                f" (t_max per test path: {defaults.TIME_FACTOR:g} x its length / v_r + "
                f"{defaults.TIME_SLACK:g} s)"
            )
        if self.test is not None:
            lines.append(_assess_text("A on the test set", self.test) + per_path)
        lines.append(
            _assess_text("default gains", self.reference)
            + f"; dominated by {self.reference_dominated_by} of the front's points"
        )
        if self.reference_test is not None:
            lines.append(_assess_text("default gains on the test set", self.reference_test))
        t = self.timings
        lines.append(
            f"time {t['total']:.2f} s (simulate {t['simulate']:.2f} s, optimiser "
            f"{t['optimiser']:.2f} s) + {t['assess']:.2f} s re-measuring; "
            f"{self.evaluations_per_s:.0f} evaluations/s"
        )
        return "\n".join(lines)

    def write(
        self, directory: str | Path | None = None, *, stem: str | None = None, log: bool = True
    ) -> dict[str, Path]:
        """Write ``<stem>.json`` (the summary) and, with ``log``, ``<stem>.mcap`` (every
        evaluation, the front, A; :mod:`wpsim.tune.log`) into ``directory`` (default the
        config's ``out``). The default stem is ``tune-<controller>-<algorithm>-seed<seed>``
        (:func:`default_stem`). Returns the paths written by kind."""
        import json

        from wpsim.tune.log import PARTIAL_SUFFIX, write_tune_log

        d = Path(self.config.out if directory is None else directory)
        d.mkdir(parents=True, exist_ok=True)
        stem = stem or default_stem(self.controller, self.config.seed, self.config.algorithm)
        out: dict[str, Path] = {}
        if log:
            out["log"] = write_tune_log(
                d / f"{stem}.mcap",
                config=self.config_record(),
                history_X=self.pareto.history_X,
                history_F=self.pareto.history_F,
                iteration=self.iteration,
                spread=self.evaluations.spread,
                arrived_fraction=self.evaluations.arrived_fraction,
                diverged=self.evaluations.diverged,
                max_steps=self.evaluations.max_steps,
                front_X=self.front_X,
                front_F=self.front_F,
                selected=self.selected,
                summary=self.summary(timings=False),
            )
        path = d / f"{stem}.json"
        part = path.with_name(path.name + PARTIAL_SUFFIX)
        part.write_text(json.dumps(self.summary(), indent=2, allow_nan=False) + "\n")
        part.replace(path)
        out["summary"] = path
        return out

    def _bounds_list(self) -> list[list[float]]:
        return [[float(a), float(b)] for a, b in zip(self.lower, self.upper, strict=True)]

    def config_record(self) -> dict[str, Any]:
        """The ``/tune/config`` message of the log."""
        rec = self.config.to_dict()
        rec.update(
            {
                "controller": self.controller,
                "controller_spec": self.config.controller,
                "gain_names": list(self.gain_names),
                "bounds": self._bounds_list(),
                "objectives": list(OBJECTIVES),
                "units": dict(OBJECTIVE_UNITS),
                "settings": dataclasses.asdict(self.settings),
                "offsets": heading_offsets(self.config.replicates).tolist(),
            }
        )
        return rec


def _model_text(config: TuneConfig) -> str:
    """`` x M noise replicate(s), robot model <name>`` for a non-ideal model, else ``""``."""
    if config.robot_model.is_ideal:
        return ""
    return (
        f" x {config.noise_replicates} noise replicate(s), robot model "
        f"{config.robot_model.label} (noise seed {config.robot_model.noise_seed})"
    )


def default_stem(controller: str, seed: int, algorithm: str) -> str:
    """File stem of a run's outputs: ``tune-<controller>-<algorithm>-seed<seed>`` (the
    controller's name made file-safe), so that tunings by different optimisers (``--preset
    paper`` is MOPSO, the default SMPSO) never write the same file."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", controller)
    return f"tune-{safe}-{algorithm}-seed{seed}"


def outputs(config: TuneConfig, controller: str) -> tuple[Path, Path]:
    """The summary and the log that :meth:`TuneResult.write` writes for ``config`` (by default
    stem and directory), ``controller`` being the controller's name."""
    stem = default_stem(controller, config.seed, config.algorithm)
    d = Path(config.out)
    return d / f"{stem}.json", d / f"{stem}.mcap"


def _gains_text(names: Sequence[str], gains: F64) -> str:
    return ", ".join(f"{n}={g:.4g}" for n, g in zip(names, gains, strict=True))


def _assess_text(label: str, a: Assessment) -> str:
    m, s = a.mean, a.std
    return (
        f"{label} ({_gains_text_short(a.gains)}; {a.label}, {a.runs} runs): "
        f"eq.12 {m[0]:.4f} ± {s[0]:.4f} mm, eq.13 {m[1]:.4f} ± {s[1]:.4f} mm/s (mean ± sd)"
        + ("" if a.arrived_fraction == 1.0 else f", arrived {a.arrived_fraction:.0%}")
    )


def _gains_text_short(gains: F64) -> str:
    return ", ".join(f"{g:.4g}" for g in gains)


def tune(config: TuneConfig, *, progress: Progress | None = None) -> TuneResult:
    """Tune ``config.controller``'s gains (the paper's Sec. III); see the module docstring.

    Every check of the configuration runs before the first simulation (including its cost,
    :meth:`TuneConfig.cost`). ``progress`` counts evaluations (its total is set to
    ``config.evaluations``), notes the re-measuring of A, and is closed at the end.
    """
    controller, lo, hi, settings = config.resolve()
    if progress is None:
        progress = Progress.quiet()
    objective = TuningObjective(
        controller,
        config.paths,
        config.robot,
        settings,
        heading_offsets(config.replicates),
        require_arrival=config.require_arrival,
        robot_model=config.robot_model,
        noise_replicates=config.noise_replicates,
    )
    batches: list[Evaluation] = []
    sim_time = 0.0

    def f(X: F64) -> F64:
        nonlocal sim_time
        t0 = time.perf_counter()
        e = evaluate(X)  # this process, or the swarm split over a Dask cluster's workers
        sim_time += time.perf_counter() - t0
        batches.append(e)
        return e.F

    t_start = time.perf_counter()
    with open_evaluator(
        objective, config.engine, controllers=[config.controller], note=progress.note
    ) as evaluate:
        pareto = minimize(
            f,
            lo,
            hi,
            evaluations=config.evaluations,
            seed=config.seed,
            n_particles=config.n_particles,
            archive_size=config.archive_size,
            algorithm=config.algorithm,
            progress=progress,
        )
    t_opt = time.perf_counter() - t_start
    progress.note("re-measuring point A and the default gains")
    evaluations, iteration = _concatenate(batches, objective.runs_per_candidate)
    if pareto.F.shape[0] == 0:
        raise ValueError(
            f"no feasible gain vector in {pareto.n_evaluations} evaluations "
            f"({int(evaluations.timed_out.sum())} did not arrive, "
            f"{int(evaluations.diverged.sum())} diverged): widen the bounds or t_max"
        )
    selected = select_a(pareto.F, config.normalisation)
    t0 = time.perf_counter()
    validation, reference, test, reference_test = _remeasure(
        config, controller, settings, pareto.X[selected]
    )
    t_assess = time.perf_counter() - t0
    progress.note("")
    progress.close()
    return TuneResult(
        config=config,
        controller=controller.name,
        gain_names=tuple(controller.gain_names),
        lower=lo,
        upper=hi,
        settings=settings,
        pareto=pareto,
        evaluations=evaluations,
        iteration=iteration,
        selected=selected,
        validation=validation,
        test=test,
        reference=reference,
        reference_test=reference_test,
        timings={
            "total": t_opt,
            "simulate": sim_time,
            "optimiser": t_opt - sim_time,
            "assess": t_assess,
        },
    )


def _concatenate(batches: Sequence[Evaluation], runs: int) -> tuple[Evaluation, I64]:
    """The swarm's evaluations in evaluation order, one :class:`Evaluation` of ``(E, ...)``
    arrays (``runs`` per candidate), and ``(E,)`` int64 the iteration (batch) of each."""
    evaluations = Evaluation(
        F=np.concatenate([b.F for b in batches]),
        spread=np.concatenate([b.spread for b in batches]),
        arrived_fraction=np.concatenate([b.arrived_fraction for b in batches]),
        diverged=np.concatenate([b.diverged for b in batches]),
        max_steps=np.concatenate([b.max_steps for b in batches]),
        runs=runs,
    )
    iteration = np.concatenate([np.full(len(b), i, dtype=np.int64) for i, b in enumerate(batches)])
    return evaluations, iteration


def _remeasure(
    config: TuneConfig, controller: Controller, settings: SimSettings, a_gains: F64
) -> tuple[Assessment, Assessment, Assessment | None, Assessment | None]:
    """Point A (``a_gains``, ``(K,)``) and the default gains re-measured with
    ``config.validation_replicates`` start headings, in one batch per path set: (A, default)
    on the training paths, then on the test paths (None without ``config.test_paths``)."""
    # Timed-out runs count here (with their eq. 12/13 up to t_max) and show in arrived_fraction.
    check = TuningObjective(
        controller,
        config.paths,
        config.robot,
        settings,
        heading_offsets(config.validation_replicates),
        require_arrival=False,
        robot_model=config.robot_model,
        noise_replicates=config.noise_replicates,
    )
    default = np.array(controller.default_gains, dtype=np.float64)
    pair = np.stack([a_gains, default])
    e_train = check.evaluate(pair)
    validation = _assessment(e_train, 0, pair[0], "train")
    reference = _assessment(e_train, 1, pair[1], "train")
    test = reference_test = None
    if config.test_paths:
        # the test paths are longer than the training path: their time limit is each one's own,
        # as in `wpsim run` and `wpsim sweep` (3 L / v_r + 20 s), unless t_max was given
        test_settings = dataclasses.replace(settings, t_max=config.settings.t_max)
        on_test = dataclasses.replace(check.with_paths(config.test_paths), settings=test_settings)
        e_test = on_test.evaluate(pair)
        test = _assessment(e_test, 0, pair[0], "test")
        reference_test = _assessment(e_test, 1, pair[1], "test")
    return validation, reference, test, reference_test


# --------------------------------------------------------------------------- comparisons


def remeasure_front(result: TuneResult, replicates: int | None = None) -> F64:
    """``(A, 2)`` objectives of ``result``'s front re-measured over ``replicates`` start
    headings (default: the run's ``validation_replicates``) on its training paths, in one batch.

    The optimiser's own front values are its luckiest draws of a noisy objective (the closed
    loop chatters), so they are biased low; these are not.
    """
    config = result.config
    objective = TuningObjective(
        get(config.controller),
        config.paths,
        config.robot,
        result.settings,
        heading_offsets(config.validation_replicates if replicates is None else replicates),
        require_arrival=False,
        robot_model=config.robot_model,
        noise_replicates=config.noise_replicates,
    )
    return objective.evaluate(result.front_X).F


@dataclass(frozen=True, slots=True)
class FrontComparison:
    """Two controllers' fronts compared, as in the paper's Fig. 5.

    All arrays are (2,), one entry per controller in ``names`` order.

    Attributes:
        names: the two controllers.
        label: which fronts: the optimiser's, or re-measured.
        scale: (2,) per objective, the largest value over both fronts (mm, mm/s).
        hypervolume: hypervolume of each front with each objective divided by ``scale`` (the
            origin stays the origin; at most 1.21), reference point :data:`HV_REFERENCE`.
        hypervolume_minmax: the same after min-max normalisation over the union of both fronts
            (its ideal point → 0, its nadir → 1): how much of the joint trade-off each covers.
        distance_min, distance_median, distance_max: Euclidean distance of the front's points
            to the origin, objectives in their units taken as plain numbers (Fig. 5's axes).
        distance_a: the same for each point A (the optimiser's values).
        coverage: ``coverage[i]`` = share of the OTHER front's points that front i weakly
            dominates (Zitzler's C-metric).
        closer_than_any: the paper's claim in its literal form: every point of front 0 is
            nearer the origin than every point of front 1 (max distance 0 < min distance 1).
        closer_best: front 0's nearest point is nearer than front 1's nearest point.
    """

    names: tuple[str, str]
    label: str
    scale: F64
    hypervolume: F64
    hypervolume_minmax: F64
    distance_min: F64
    distance_median: F64
    distance_max: F64
    distance_a: F64
    coverage: F64
    closer_than_any: bool
    closer_best: bool

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"names": list(self.names), "label": self.label}
        out["scale"] = dict(zip(OBJECTIVES, self.scale.tolist(), strict=True))
        for k in (
            "hypervolume",
            "hypervolume_minmax",
            "distance_min",
            "distance_median",
            "distance_max",
            "distance_a",
            "coverage",
        ):
            out[k] = dict(zip(self.names, getattr(self, k).tolist(), strict=True))
        out["closer_than_any"] = self.closer_than_any
        out["closer_best"] = self.closer_best
        return out

    def text(self) -> str:
        a, b = self.names
        lines = [
            f"fronts compared (Fig. 5), {self.label}: {a} vs {b}; hypervolume with eq. 12 / "
            f"{self.scale[0]:.4g} mm and eq. 13 / {self.scale[1]:.4g} mm/s (and min-max over "
            f"both fronts), reference point {HV_REFERENCE}",
        ]
        for i, n in enumerate(self.names):
            lines.append(
                f"  {n}: hypervolume {self.hypervolume[i]:.4f} (min-max "
                f"{self.hypervolume_minmax[i]:.4f}); distance to the origin min "
                f"{self.distance_min[i]:.4f} / median {self.distance_median[i]:.4f} / max "
                f"{self.distance_max[i]:.4f}, A {self.distance_a[i]:.4f}; dominates "
                f"{self.coverage[i]:.0%} of the other front"
            )
        lines.append(
            f"  paper's claim (every point of {a}'s front nearer the origin than any point of "
            f"{b}'s): {'holds' if self.closer_than_any else 'does not hold'} "
            f"(max {self.distance_max[0]:.4f} vs min {self.distance_min[1]:.4f}); nearest point "
            f"of {a} {'nearer' if self.closer_best else 'not nearer'} than {b}'s "
            f"({self.distance_min[0]:.4f} vs {self.distance_min[1]:.4f})"
        )
        return "\n".join(lines)


def _coverage(A: F64, B: F64) -> float:
    """Share of the rows of B weakly dominated by some row of A."""
    if B.shape[0] == 0:
        return float("nan")
    dom = (A[None, :, :] <= B[:, None, :]).all(axis=2).any(axis=1)
    return float(dom.mean())


def _minmax_hypervolumes(fronts: Sequence[F64]) -> F64:
    union = np.concatenate(fronts)
    lo = union.min(axis=0)
    span = union.max(axis=0) - lo
    span = np.where(span > 0, span, 1.0)
    return np.array([hypervolume_2d((F - lo) / span, HV_REFERENCE) for F in fronts])


def compare_fronts(
    first: TuneResult,
    second: TuneResult,
    *,
    fronts: tuple[F64, F64] | None = None,
    label: str = "the optimiser's fronts",
) -> FrontComparison:
    """Compare two tuning results' fronts (e.g. "new" then "standard").

    Args:
        first, second: the results.
        fronts: ``(A1, 2)`` and ``(A2, 2)`` objectives to use instead of the optimiser's front
            values (e.g. :func:`remeasure_front`); rows that are not finite are dropped.
        label: says which fronts, in the text.
    """
    pair = [first.front_F, second.front_F] if fronts is None else [np.asarray(f) for f in fronts]
    pair = [F[np.isfinite(F).all(axis=1)] if F.ndim == 2 else F for F in pair]
    for r, F in zip((first, second), pair, strict=True):
        if F.ndim != 2 or F.shape[0] == 0 or F.shape[1] != 2:
            raise ValueError(f"the front of {r.controller!r} is empty or not (n, 2)")
    scale = np.concatenate(pair).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    hv = np.array([hypervolume_2d(F / scale, HV_REFERENCE) for F in pair])
    dist = [fmath.hypot(F[:, 0], F[:, 1]) for F in pair]
    d_a = np.array([float(fmath.hypot(*r.a_objectives)) for r in (first, second)])
    cov = np.array([_coverage(pair[0], pair[1]), _coverage(pair[1], pair[0])])
    return FrontComparison(
        names=(first.controller, second.controller),
        label=label,
        scale=scale,
        hypervolume=hv,
        hypervolume_minmax=_minmax_hypervolumes(pair),
        distance_min=np.array([d.min() for d in dist]),
        distance_median=np.array([np.median(d) for d in dist]),
        distance_max=np.array([d.max() for d in dist]),
        distance_a=d_a,
        coverage=cov,
        closer_than_any=bool(dist[0].max() < dist[1].min()),
        closer_best=bool(dist[0].min() < dist[1].min()),
    )


def seed_spread(results: Sequence[TuneResult]) -> dict[str, Any]:
    """How stable point A is across runs that differ only in the seed.

    Returns a JSON-able dict: per gain and per objective (A as re-measured), the values per seed
    and their min, max, mean and standard deviation; and each run's front hypervolume after
    min-max normalisation over the union of all the fronts (reference point 1.1, 1.1), with
    that of the union's non-dominated points for comparison.
    """
    if not results:
        raise ValueError("seed_spread needs at least one result")
    names = results[0].gain_names
    if any(r.gain_names != names or r.controller != results[0].controller for r in results):
        raise ValueError("seed_spread needs results of one controller")

    def stats(values: F64) -> dict[str, Any]:
        return {
            "values": values.tolist(),
            "min": float(values.min()),
            "max": float(values.max()),
            "mean": float(values.mean()),
            "std": float(values.std()),
        }

    gains = np.stack([r.a_gains for r in results])
    objs = np.stack([r.validation.mean for r in results])
    fronts = [r.front_F for r in results]
    union = np.concatenate(fronts)
    union = union[non_dominated_mask(union)]
    hv = _minmax_hypervolumes([*fronts, union])
    return {
        "controller": results[0].controller,
        "seeds": [r.config.seed for r in results],
        "gains": {n: stats(gains[:, j]) for j, n in enumerate(names)},
        "objectives": {o: stats(objs[:, j]) for j, o in enumerate(OBJECTIVES)},
        "hypervolume": stats(hv[:-1]),
        "hypervolume_union": float(hv[-1]),
    }
