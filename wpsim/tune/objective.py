"""The controller-tuning objective: the paper's eq. 12 and eq. 13 as a function of the gains.

The paper (Sec. III) tunes each controller by minimising, with MOPSO, two objectives measured on
one simulation of the 3π/4 turn per evaluation:

1. the mean cross-track error of eq. 12, Σ_{i=0}^{n} |T_i| / n, mm;
2. the mean velocity tracking error of eq. 13, Σ_{i=0}^{n} |v_i − v_r| / n, mm/s.

:class:`TuningObjective` evaluates a whole swarm at once: ``objective(X)`` with ``X`` an
``(n, K)`` array of gain vectors returns the ``(n, 2)`` objectives, from ONE batched
:func:`~wpsim.sim.simulate` call of ``n × Q × R`` robots, where

* Q is the number of polylines (one for the paper's turn, many for robust tuning on random
  sharp-turn polylines), and
* R is the number of *replicates*: start headings offset by a tiny angle
  (:func:`heading_offsets`). With gains near the paper's point "A" both control laws saturate
  ω and chatter at dt = 10 ms, so eq. 12 of a single run moves by about 1 % (standard deviation
  over start headings 1e-9 rad apart: 0.022 mm at the new law's tuned A, 0.08 mm at the standard
  law's); averaging R replicates takes that noise out of the optimisation (the replicates share
  the batch, so they cost lanes, not steps).

* M is the number of *noise replicates* (``noise_replicates``), for a robot model with noise
  (:mod:`wpsim.realism`, e.g. the ``realistic`` preset: odometry slip and scale errors, fix
  noise): each run of a (path q, heading replicate r) is repeated M times with different noise.
  Run (q, r, m) draws the noise of id ``(q·R + r)·M + m`` (:meth:`TuningObjective.noise_ids`),
  the same for every gain vector, batch and swarm: the candidates are compared on common random
  numbers, and the same seed gives the same front.

Each objective of a gain vector is the mean over its Q × R × M runs.

Infeasible gain sets are not errors. A gain vector gets NaN objectives (which the optimiser
treats as dominated by every finite one, and counts) when

* any of its runs does not reach the last waypoint before ``t_max`` and ``require_arrival`` is
  True (the default): eq. 12 of a robot that stops or circles is no measure of tracking — a robot
  that stops at the turn has a tiny cross-track error;
* the controller returned a non-finite command for any of its runs (the simulator raises
  ``FloatingPointError``; the batch is then split until the offending gain vectors are isolated).

On a Dask cluster (:mod:`wpsim.distributed`), :class:`DistributedObjective` splits every swarm
into one contiguous part of candidates per worker, evaluates the parts side by side (each a
single-threaded simulation on its worker) and joins them: the same objectives, bit for bit,
since a candidate's runs depend only on its own gains and a row's mean only on its own runs.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wpsim._types import F64, I64, B
from wpsim.controllers import Controller
from wpsim.errors import Pose
from wpsim.paths import Polyline
from wpsim.realism import IDEAL, Realism
from wpsim.robot import PAPER, Robot
from wpsim.sim import SimSettings, simulate

if TYPE_CHECKING:
    from wpsim.distributed import Engine

__all__ = [
    "OBJECTIVES",
    "OBJECTIVE_UNITS",
    "DistributedObjective",
    "Evaluation",
    "TuningObjective",
    "concat_evaluations",
    "heading_offsets",
    "open_evaluator",
]

#: The two objectives, in column order: RunMetrics field names.
OBJECTIVES: tuple[str, str] = ("mean_cross_track", "mean_velocity_error")
#: Their units and equation numbers.
OBJECTIVE_UNITS: dict[str, str] = {
    "mean_cross_track": "mm (eq. 12)",
    "mean_velocity_error": "mm/s (eq. 13)",
}
#: Step of the start-heading offsets of the replicates, rad.
OFFSET_STEP = 1e-9


def heading_offsets(replicates: int) -> F64:
    """``(replicates,)`` start-heading offsets, rad: 0 (the nominal start) first, then
    +δ, −δ, +2δ, −2δ, … with δ = :data:`OFFSET_STEP` = 1e-9 rad.

    Offsets this small change nothing visible in a run but decorrelate the chattering part of
    eq. 12/13 (near point "A" an offset of 1e-12 rad already changes them by ~1 %).
    """
    if isinstance(replicates, bool) or not isinstance(replicates, int | np.integer):
        raise ValueError(f"replicates must be a whole number >= 1, got {replicates!r}")
    if replicates < 1:
        raise ValueError(f"replicates must be >= 1, got {replicates}")
    j = np.arange(1, int(replicates))
    magnitude = (j + 1) // 2
    sign = np.where(j % 2 == 1, 1.0, -1.0)
    return np.concatenate([[0.0], sign * magnitude * OFFSET_STEP])


@dataclass(frozen=True, slots=True, eq=False)
class Evaluation:
    """Objectives of n gain vectors, and what lies behind them.

    Attributes:
        F: ``(n, 2)`` objectives (:data:`OBJECTIVES`): mean over the Q × R × M runs of each gain
            vector of eq. 12 (mm) and eq. 13 (mm/s); NaN for an infeasible gain vector.
        spread: ``(n, 2)`` standard deviation of the same metrics over the Q × R × M runs (NaN where
            F is NaN): with one polyline it is the chattering noise of one run.
        arrived_fraction: ``(n,)`` share of the runs that reached the last waypoint.
        diverged: ``(n,)`` bool, the controller returned a non-finite command in some run.
        max_steps: ``(n,)`` int64, the longest of the runs, steps (0 where diverged).
        runs: Q × R × M, the number of runs behind each row.
    """

    F: F64
    spread: F64
    arrived_fraction: F64
    diverged: B
    max_steps: I64
    runs: int

    @property
    def timed_out(self) -> B:
        """``(n,)`` bool: some run did not arrive (and the controller did not diverge)."""
        return (self.arrived_fraction < 1.0) & ~self.diverged

    def __len__(self) -> int:
        return int(self.F.shape[0])


def _as_gains(X: npt.ArrayLike, k: int, name: str) -> F64:
    arr = np.asarray(X, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != k:
        raise ValueError(
            f"gains for controller {name!r} must be an (n, {k}) array, got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"gain {j} of candidate {i} is not finite ({arr[i, j]})")
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class TuningObjective:
    """The tuning objective, vectorised over gain vectors (see the module docstring).

    Attributes:
        controller: the control law whose gains are tuned.
        paths: the Q polylines every gain vector is run on (mm).
        robot: robot parameters (mm, mm/s, rad/s).
        settings: dt (s), tolerance d_T (mm), t_max (s), integrator.
        offsets: ``(R,)`` start-heading offsets of the replicates, rad (see
            :func:`heading_offsets`); each run starts on its path's first waypoint, facing the
            second, turned by the offset.
        require_arrival: NaN objectives for a gain vector any of whose runs times out.
        threads: the simulator's threads (None: automatic; 1 on a Dask worker). Results do not
            depend on it.
        robot_model: the robot model (:mod:`wpsim.realism`; default the paper's, ideal); its
            ``noise_seed`` seeds every run's noise with the run's noise id.
        noise_replicates: M >= 1, runs per (path, heading replicate) with different noise ids
            (more than 1 only with a model that has noise).
    """

    controller: Controller
    paths: tuple[Polyline, ...]
    robot: Robot = PAPER
    settings: SimSettings = field(default_factory=SimSettings)
    offsets: F64 = field(default_factory=lambda: heading_offsets(1))
    require_arrival: bool = True
    threads: int | None = None
    robot_model: Realism = IDEAL
    noise_replicates: int = 1

    def __post_init__(self) -> None:
        from wpsim.controllers import check

        check(self.controller, getattr(self.controller, "name", repr(self.controller)))
        polylines = (self.paths,) if isinstance(self.paths, Polyline) else tuple(self.paths)
        if not polylines:
            raise ValueError("the tuning objective needs at least one polyline")
        for i, p in enumerate(polylines):
            if not isinstance(p, Polyline):
                raise TypeError(f"path {i} must be a Polyline, got {type(p).__name__}")
        object.__setattr__(self, "paths", polylines)
        off = np.array(self.offsets, dtype=np.float64).ravel()
        if off.size == 0 or not np.isfinite(off).all():
            raise ValueError(f"offsets must be a non-empty array of finite angles, got {off}")
        off.setflags(write=False)
        object.__setattr__(self, "offsets", off)
        if not isinstance(self.settings, SimSettings):
            raise TypeError(f"settings must be a SimSettings, got {type(self.settings).__name__}")
        if not isinstance(self.robot_model, Realism):
            raise TypeError(
                "robot_model must be a wpsim.realism.Realism, got "
                f"{type(self.robot_model).__name__}"
            )
        m = self.noise_replicates
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise ValueError(f"noise_replicates must be a whole number >= 1, got {m!r}")
        if m > 1 and not self.robot_model.has_noise:
            raise ValueError(
                f"noise_replicates = {m} needs a robot model with noise (e.g. realistic); "
                f"the {self.robot_model.label} model draws none, so its replicates would be equal"
            )
        object.__setattr__(self, "noise_replicates", int(m))
        self.robot_model.timing(self.settings.dt)

    @property
    def n_gains(self) -> int:
        """K, the number of gains of the controller."""
        return len(self.controller.gain_names)

    @property
    def runs_per_candidate(self) -> int:
        """Q × R × M, the simulations behind each gain vector."""
        return len(self.paths) * int(self.offsets.size) * self.noise_replicates

    def noise_ids(self) -> I64:
        """``(Q·R·M,)`` the noise id of each run of one gain vector, in lane order: run
        (path q, heading replicate r, noise replicate m) has id ``(q·R + r)·M + m``, whatever
        the gain vector, batch or swarm."""
        return np.arange(self.runs_per_candidate, dtype=np.int64)

    def __call__(self, X: F64) -> F64:
        """``(n, 2)`` objectives of the ``(n, K)`` gain vectors ``X``: :attr:`Evaluation.F`."""
        return self.evaluate(X).F

    def evaluate(self, X: npt.ArrayLike) -> Evaluation:
        """Evaluate the ``(n, K)`` gain vectors ``X`` in one batched simulation.

        Lane ``((i · Q + q) · R + r) · M + m`` runs gain vector i on path q from start-heading
        offset r with noise replicate m (noise id ``(q · R + r) · M + m``).
        """
        G = _as_gains(X, self.n_gains, self.controller.name)
        n = G.shape[0]
        if n == 0:
            empty = np.empty((0, 2))
            return Evaluation(
                empty, empty.copy(), np.empty(0), np.zeros(0, bool), np.zeros(0, np.int64), 0
            )
        per = self.runs_per_candidate
        ct, ve, arrived, steps, bad = self._simulate(G)
        ct = ct.reshape(n, per)
        ve = ve.reshape(n, per)
        stacked = np.stack([ct, ve], axis=2)  # (n, runs, 2)
        arrived_fraction = arrived.reshape(n, per).mean(axis=1)
        infeasible = bad.copy()
        if self.require_arrival:
            infeasible |= arrived_fraction < 1.0
        with np.errstate(invalid="ignore"):
            F = stacked.mean(axis=1)
            spread = stacked.std(axis=1) if per > 1 else np.zeros((n, 2))
        F[infeasible] = np.nan
        spread[infeasible] = np.nan
        max_steps = np.where(bad, 0, steps.reshape(n, per).max(axis=1))
        return Evaluation(F, spread, arrived_fraction, bad, max_steps.astype(np.int64), per)

    def _lanes(self, G: F64) -> tuple[F64, I64, Pose]:
        """Gains ``(n·Q·R·M, K)``, path index and start poses of the lanes of ``G``."""
        n = G.shape[0]
        q = len(self.paths)
        r = int(self.offsets.size)
        m = self.noise_replicates
        gains = np.repeat(G, q * r * m, axis=0)
        path_index = np.tile(np.repeat(np.arange(q, dtype=np.int64), r * m), n)
        x0 = np.array([p.waypoints[0, 0] for p in self.paths])
        y0 = np.array([p.waypoints[0, 1] for p in self.paths])
        h0 = np.array([p.segment_headings[0] for p in self.paths])
        heading = h0[path_index] + np.tile(np.repeat(self.offsets, m), q * n)
        return gains, path_index, Pose(x0[path_index], y0[path_index], heading)

    def _simulate(self, G: F64) -> tuple[F64, F64, B, I64, B]:
        """Per-lane eq. 12, eq. 13, arrived and steps, and the per-candidate divergence mask.

        A ``FloatingPointError`` (a non-finite command) splits the candidates in halves until
        each failing candidate is alone; its lanes then get NaN.
        """
        n = G.shape[0]
        per = self.runs_per_candidate
        gains, path_index, start = self._lanes(G)
        ideal = self.robot_model.is_ideal
        try:
            res = simulate(
                list(self.paths),
                self.controller,
                gains,
                robot=self.robot,
                settings=self.settings,
                start=start,
                path_index=path_index,
                threads=self.threads,
                robot_model=None if ideal else self.robot_model,
                noise_ids=None if ideal else np.tile(self.noise_ids(), n),
            ).run
        except FloatingPointError:
            if n == 1:
                nan = np.full(per, np.nan)
                return (
                    nan,
                    nan.copy(),
                    np.zeros(per, bool),
                    np.zeros(per, np.int64),
                    np.ones(1, bool),
                )
            half = math.ceil(n / 2)
            parts = [self._simulate(G[:half]), self._simulate(G[half:])]
            return tuple(np.concatenate(arrs) for arrs in zip(*parts, strict=True))  # type: ignore[return-value]
        return (
            res.mean_cross_track,
            res.mean_velocity_error,
            res.arrived.copy(),
            res.steps.copy(),
            np.zeros(n, bool),
        )

    def with_paths(self, paths: Sequence[Polyline]) -> TuningObjective:
        """The same objective on other polylines (e.g. a held-out test set)."""
        return replace(self, paths=tuple(paths))

    def with_offsets(self, offsets: npt.ArrayLike) -> TuningObjective:
        """The same objective with other replicate offsets (e.g. more, for validation)."""
        return replace(self, offsets=np.asarray(offsets))


def concat_evaluations(parts: Sequence[Evaluation]) -> Evaluation:
    """The evaluations ``parts`` (of consecutive candidates, the same runs each) as one."""
    if not parts:
        raise ValueError("no evaluations to join")
    return Evaluation(
        F=np.concatenate([e.F for e in parts]),
        spread=np.concatenate([e.spread for e in parts]),
        arrived_fraction=np.concatenate([e.arrived_fraction for e in parts]),
        diverged=np.concatenate([e.diverged for e in parts]),
        max_steps=np.concatenate([e.max_steps for e in parts]),
        runs=parts[0].runs,
    )


def _evaluate_part(item: tuple[TuningObjective, F64]) -> Evaluation:
    """On a Dask worker: one part of a swarm."""
    objective, G = item
    return objective.evaluate(G)


class DistributedObjective:
    """A :class:`TuningObjective` evaluated on a Dask cluster (module docstring).

    The objective is sent to every worker once (single-threaded simulations there); each
    :meth:`evaluate` splits the ``(n, K)`` candidates into ``parts`` contiguous parts (default:
    one per worker connected when it is made) and joins their :class:`Evaluation` in order.

    Args:
        objective: what to evaluate.
        client: a :class:`distributed.Client` (:func:`wpsim.distributed.open_client`).
        parts: parts per swarm; None for the workers' count.
    """

    def __init__(self, objective: TuningObjective, client: object, parts: int | None = None):
        from wpsim import distributed

        self.objective = objective
        self._client = client
        self.parts = parts or max(1, distributed.worker_count(client))  # type: ignore[arg-type]
        remote = replace(objective, threads=1)
        self._remote = client.scatter(remote, broadcast=True, hash=False)  # type: ignore[attr-defined]
        self._calls = 0

    @property
    def runs_per_candidate(self) -> int:
        return self.objective.runs_per_candidate

    def __call__(self, X: F64) -> F64:
        return self.evaluate(X).F

    def evaluate(self, X: npt.ArrayLike) -> Evaluation:
        """:meth:`TuningObjective.evaluate` of ``X``, its parts on the workers."""
        from wpsim import distributed

        objective = self.objective
        G = _as_gains(X, objective.n_gains, objective.controller.name)
        parts = distributed.split(G.shape[0], self.parts)
        if len(parts) <= 1:
            return objective.evaluate(G) if G.shape[0] == 0 else self._run([G])[0]
        return concat_evaluations(self._run([G[s] for s in parts]))

    def _run(self, chunks: list[F64]) -> list[Evaluation]:
        from wpsim import distributed

        self._calls += 1
        return distributed.run_tasks(
            self._client,  # type: ignore[arg-type]
            _evaluate_part,
            [(self._remote, G) for G in chunks],
            key=f"wpsim-tune-{id(self):x}-{self._calls}",
        )


@contextlib.contextmanager
def open_evaluator(
    objective: TuningObjective,
    engine: Engine,
    *,
    controllers: Sequence[str] = (),
    note: Callable[[str], None] | None = None,
) -> Iterator[Callable[[npt.ArrayLike], Evaluation]]:
    """``evaluate(X) -> Evaluation`` of ``objective`` where ``engine`` says
    (:mod:`wpsim.distributed`): in this process for ``Engine()`` (the simulator's threads:
    measured faster than a local cluster for tunings, whose swarms are small and unlogged,
    ``bench/bench_distributed.py``), else a :class:`DistributedObjective` on the cluster, which
    is closed on exit, after checking that every worker imports ``controllers`` (names or
    ``module:Class`` paths). ``note`` gets a line while the cluster starts.

    Raises:
        wpsim.distributed.EngineError: the cluster cannot be reached, or a worker cannot import
            the controller.
    """
    if engine.automatic:
        yield objective.evaluate
        return
    from wpsim import distributed

    if note is not None:
        note(f"starting {engine.describe()}")
    with distributed.open_client(engine) as client:
        distributed.probe_controllers(client, list(controllers))
        if note is not None:
            note("")
        yield DistributedObjective(objective, client).evaluate
