"""The simulator: N runs (robots), each with its own polyline, gains and start pose.

One step follows the paper's Fig. 4, in this order, for every robot still running:

1. waypoint selector (eq. 11): while the robot is within d_T of its active waypoint k, move on to
   k + 1; within d_T of the last waypoint, the robot has *arrived*;
2. error estimation: posture error (eq. 3, 4, atan2, θ_e wrapped to [−π, π)), cross-track error
   T (eq. 9) against the segment k−1 → k (φ by eq. 10);
3. control law;
4. soft limits: v clipped to [v_min, v_max], ω to [−ω_max, ω_max];
5. wheel speeds by eq. 7, each clipped to ±wheel_speed_max, and back to (v, ω) by eq. 5;
6. the metric sums of eq. 12, 13 and the rest of :class:`~wpsim.metrics.RunMetrics`;
7. posture update over dt (forward Euler, or the exact unicycle solution for a held command).

Sampling. Steps are numbered i = 0, 1, …, n. Step i evaluates 1–6 at time t_i = i·dt and, unless
the run ends at step i, applies 7. A run ends at the step where the robot arrives, or at the first
step with t_i ≥ t_max (timed out). So a run with n posture updates has n + 1 samples; eq. 12 and
13 are sums over the samples i = 0 … n divided by n, exactly as printed (n ≥ 1; with n = 0 they
are the single sample). The robot starts by targeting waypoint 1: waypoint 0 is where the path
begins (the default start pose is on it, facing waypoint 1).

Engines. The stages are small compiled scalar functions (:mod:`wpsim.kernel.stages`), assembled
two ways:

- the **fused kernel**, for a controller with a scalar ``law`` (every built-in): the steps, the
  robots and the law in one compiled loop (:mod:`wpsim.kernel.template_fused`), 21 ns per
  robot-step with eq. 8 on one core at N = 16 384 and 0.3 µs per step at N = 1
  (``bench/bench_sim.py``);
- the **batched path**, for a controller with a batched ``command`` on (N,) arrays: a Python
  loop over steps around the compiled stages before and after the law.

Continuous batching. Runs wait in a queue; a fixed number of lanes hold the robots in flight and
a lane whose run ends takes the next waiting run, so batches stay full to the end and finished
robots cost nothing. A run's result depends only on its own inputs: a batch of N runs equals N
runs of one, bit for bit, whatever the lanes, threads or neighbours. Large fused workloads run
on every core (``threads``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import polars as pl

from wpsim import defaults
from wpsim import trace as trace_schema
from wpsim._types import F64, I64
from wpsim.controllers.base import Controller, Reference
from wpsim.errors import Pose, TrackingError
from wpsim.kernel import build, engine, fmath
from wpsim.kernel import stages as st
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.kernel.template_lanes import (
    E_CH,
    E_COSE,
    E_CROSS,
    E_DIST,
    E_SH,
    E_SINE,
    E_X,
    E_XE,
    E_Y,
    E_YE,
    R_CPHI,
    R_K,
    R_LAST,
    R_PROW,
    R_SPHI,
    R_WX,
    R_WY,
)
from wpsim.metrics import RunMetrics
from wpsim.paths import PathBatch, Polyline
from wpsim.realism import IDEAL, Realism, model, run_keys
from wpsim.robot import PAPER, Robot

Integrator = Literal["euler", "exact"]
INTEGRATORS: tuple[str, ...] = ("euler", "exact")

#: The per-step fields a trace holds, with their units (:mod:`wpsim.trace`), and ``waypoint``.
TRACE_FIELDS: dict[str, str] = trace_schema.fields()

#: The trace fields a robot model other than ideal adds (:mod:`wpsim.realism`). With such a
#: model, ``wheel_right``/``wheel_left`` are the *commanded* wheel speeds (after eq. 7's clip, at
#: the last control update), ``v``/``omega`` the body speeds of the *delivered* ones (eq. 5),
#: ``v_cmd``/``omega_cmd`` the law's output held between updates, ``x_e``/``y_e``/``theta_e``
#: what the law saw (on the estimate), ``x``/``y``/``heading``/``cross_track`` the true pose.
REALISM_TRACE_FIELDS: dict[str, str] = {
    k: v for k, v in trace_schema.fields(realistic=True).items() if k not in TRACE_FIELDS
}


@dataclass(frozen=True, slots=True)
class SimSettings:
    """Simulation settings (defaults in :mod:`wpsim.defaults`).

    Attributes:
        dt: time step, s, > 0.
        tolerance: waypoint tolerance d_T of eq. 11, mm, > 0.
        t_max: time limit, s, > 0; None gives each robot
            ``TIME_FACTOR * path length / v_r + TIME_SLACK``.
        integrator: "euler" (forward Euler) or "exact" (unicycle arc for a held command).
        corridor: half-width w of the corridor around the path of the safety metrics
            (``time_outside_corridor``, ``distance_outside_corridor``; :mod:`wpsim.kernel.safety`),
            mm, finite, ≥ 0.
    """

    dt: float = defaults.DT
    tolerance: float = defaults.TOLERANCE
    t_max: float | None = None
    integrator: Integrator = defaults.INTEGRATOR  # type: ignore[assignment]
    corridor: float = DEFAULT_CORRIDOR

    def __post_init__(self) -> None:
        w = self.corridor
        if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w < 0:
            raise ValueError(f"corridor must be a finite number >= 0 (mm), got {w!r}")
        for name in ("dt", "tolerance", "t_max"):
            value = getattr(self, name)
            if value is None and name == "t_max":
                continue
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )

    def step_limits(self, path_length: F64, robot: Robot) -> I64:
        """(P,) index of the last step allowed for each path: the first i with i·dt ≥ t_max."""
        if self.t_max is not None:
            t_max = np.full(path_length.shape, float(self.t_max))
        else:
            if robot.v_ref <= 0:
                raise ValueError("t_max must be given when v_ref <= 0 (no default time bound)")
            t_max = defaults.TIME_FACTOR * path_length / robot.v_ref + defaults.TIME_SLACK
        return np.ceil(t_max / self.dt - 1e-9).astype(np.int64)


class TraceSink(Protocol):
    """Receives the trace of a simulation in blocks of rows (for streaming logs).

    ``record_rows(run, step, fields)`` gets R rows: ``run`` (R,) int64, the robot's index in
    the :func:`simulate` call; ``step`` (R,) int64, the step index i; ``fields`` the
    :data:`TRACE_FIELDS` (R,) float64 arrays plus ``waypoint`` (R,) int64, the active waypoint.
    A block holds rows of many runs in any order (continuous batching interleaves them), but
    each run's rows arrive in increasing step order, across blocks too. The arrays are only
    valid during the call. Calls come from one thread at a time (perhaps not the caller's).

    A sink that needs only some of the fields or rows says so in attributes: ``trace_fields``
    (a set of field names; ``waypoint`` and ``tick`` then always come), and ``trace_rows`` (steps,
    ticks): rows only of the samples whose step is a multiple of ``steps`` or whose tick is a
    multiple of ``ticks`` (0: none; default (1, 0), every sample; (0, 0): no rows at all). The
    kernel then writes and the simulator derives only those (a sweep logged without a trace
    needs the pose of its Foxglove pose ticks alone). ``fields["tick"]`` (R,) int64 is each
    row's tick on the kernel's clock (a run's step i is at its start tick + i; one tick steps
    every run in flight once; :attr:`LegHandover.start`).
    """

    def record_rows(self, run: I64, step: I64, fields: dict[str, np.ndarray]) -> None: ...


@dataclass(frozen=True, slots=True, eq=False)
class LegHandover:
    """What :func:`simulate` hands a ``legs`` callback of completed runs (R of them), just
    before ``on_complete`` gets their metrics.

    Attributes:
        robots: (R,) their indices.
        sums: (R, M, N_LEG) per-leg sums (:data:`wpsim.kernel.stages.LG_SAMPLES` …; row g is
            leg g, the samples whose active waypoint is g + 1; M the most waypoints of the
            batch's polylines).
        bins: (Σ n_i + 1,) uint16 the |T| histogram bin of every sample
            (:func:`wpsim.kernel.stages.hist_bin`), run by run in the order of ``robots``, each
            in step order; counts: (R,) each run's samples (n + 1).
        start: (R,) each run's start tick on the kernel's clock (its step 0).
        tick: the last tick the kernel has stepped.
    """

    robots: I64
    sums: F64
    bins: np.ndarray
    counts: I64
    start: I64
    tick: int


#: ``legs=`` of :func:`simulate` as a callback: it gets a :class:`LegHandover` each time runs
#: complete.
LegsCallback = Callable[[LegHandover], None]


@dataclass(frozen=True, slots=True, eq=False)
class Trace:
    """A full trace in long form: one row per robot per step, sorted by (robot, step).

    Attributes:
        robot: (R,) int64 robot index in the batch.
        step: (R,) int64 step index i.
        columns: the :data:`TRACE_FIELDS` (float64) and ``waypoint`` (int64), each (R,).
    """

    robot: I64
    step: I64
    columns: dict[str, np.ndarray] = field(repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "robot":
            return self.robot
        if name == "step":
            return self.step
        return self.columns[name]

    def for_robot(self, j: int) -> dict[str, np.ndarray]:
        """All columns of robot ``j``'s rows."""
        lo, hi = np.searchsorted(self.robot, [j, j + 1])
        out = {"step": self.step[lo:hi]}
        out.update({k: v[lo:hi] for k, v in self.columns.items()})
        return out

    def to_polars(self) -> pl.DataFrame:
        return pl.DataFrame({"robot": self.robot, "step": self.step, **self.columns})


class _Recorder:
    """Default in-memory :class:`TraceSink`; builds a :class:`Trace`."""

    def __init__(self) -> None:
        self._run: list[np.ndarray] = []
        self._step: list[np.ndarray] = []
        self._cols: dict[str, list[np.ndarray]] = {}

    def record_rows(self, run: I64, step: I64, fields: dict[str, np.ndarray]) -> None:
        self._run.append(run.copy())
        self._step.append(step.copy())
        for k, v in fields.items():
            self._cols.setdefault(k, []).append(np.array(v, copy=True))

    def build(self) -> Trace:
        if not self._run:
            empty = {k: np.empty(0) for k in TRACE_FIELDS}
            empty["waypoint"] = np.empty(0, dtype=np.int64)
            return Trace(np.empty(0, np.int64), np.empty(0, np.int64), empty)
        run = np.concatenate(self._run)
        order = np.argsort(run, kind="stable")  # each run's rows are already in step order
        cols = {k: np.concatenate(v)[order] for k, v in self._cols.items()}
        return Trace(run[order], np.concatenate(self._step)[order], cols)


@dataclass(frozen=True, slots=True, eq=False)
class SimResult:
    """What :func:`simulate` returns.

    Attributes:
        run: per-robot metrics and outcome, (N,) arrays.
        trace: the full trace if one was requested with ``trace=True``, else None.
        controller: the controller's name.
        gains: (N, K) gains used.
        gain_names: names of the K gains.
        settings, robot: what was simulated.
        path_names: (N,) name of each robot's polyline.
        engine: "fused" (a compiled law) or "batched" (a batched ``command``).
        threads: worker threads used; lanes: robots in flight per thread.
        compile_seconds: time this call spent compiling the kernel or loading it from the
            on-disk cache, s (0 when this process had it already).
        compiled_from_cache: the kernel was loaded from the on-disk cache, not compiled.
        robot_model: the robot model simulated (:class:`wpsim.realism.Realism`).
        legs: (N, M, N_LEG) per-leg sums of each robot (``legs=True``; see
            :class:`LegHandover`), else None; leg_bins: then each robot's |T| bins, in step
            order (a tuple of (n_j + 1,) uint16 arrays).
    """

    run: RunMetrics
    trace: Trace | None
    controller: str
    gains: F64
    gain_names: tuple[str, ...]
    settings: SimSettings
    robot: Robot
    path_names: tuple[str, ...]
    engine: str = "fused"
    threads: int = 1
    lanes: int = 1
    compile_seconds: float = 0.0
    compiled_from_cache: bool = False
    robot_model: Realism = IDEAL
    legs: F64 | None = None
    leg_bins: tuple[np.ndarray, ...] | None = None

    @property
    def metrics(self) -> pl.DataFrame:
        """One row per robot: the metrics of :class:`~wpsim.metrics.RunMetrics`, plus labels."""
        df = self.run.to_polars()
        return df.insert_column(0, pl.Series("path", list(self.path_names))).insert_column(
            0, pl.Series("controller", [self.controller] * len(df))
        )


def _gains_array(controller: Controller, gains: object, n: int) -> F64:
    k = len(controller.gain_names)
    g = np.array(controller.default_gains if gains is None else gains, dtype=np.float64)
    if g.ndim == 1:
        if g.shape[0] != k:
            raise ValueError(
                f"controller {controller.name!r} takes {k} gains "
                f"({', '.join(controller.gain_names)}), got {g.shape[0]}"
            )
        g = np.broadcast_to(g, (n, k))
    elif g.ndim == 2:
        if g.shape != (n, k):
            raise ValueError(
                f"gains for controller {controller.name!r} must have shape ({n}, {k}) "
                f"(robots × {', '.join(controller.gain_names)}), got {g.shape}"
            )
    else:
        raise ValueError(f"gains must be a (K,) or (N, K) array, got shape {g.shape}")
    if not np.isfinite(g).all():
        i, j = np.argwhere(~np.isfinite(g))[0]
        raise ValueError(f"gain {controller.gain_names[j]} of robot {i} is not finite ({g[i, j]})")
    return np.array(g, dtype=np.float64, order="C")


CompletionCallback = Callable[[I64, RunMetrics], None]


def simulate(
    paths: Polyline | Sequence[Polyline] | PathBatch,
    controller: Controller,
    gains: object = None,
    *,
    n_robots: int | None = None,
    robot: Robot = PAPER,
    settings: SimSettings | None = None,
    start: Pose | None = None,
    path_index: Sequence[int] | None = None,
    trace: bool | TraceSink = False,
    threads: int | None = None,
    lanes: int | None = None,
    on_complete: CompletionCallback | None = None,
    report_every: int | None = None,
    robot_model: Realism | str | None = None,
    noise_ids: Sequence[int] | None = None,
    legs: bool | LegsCallback = False,
) -> SimResult:
    """Simulate N runs until each has arrived or timed out.

    Args:
        paths: one polyline shared by all robots, a sequence of polylines, or a
            :class:`~wpsim.paths.PathBatch` of them (built without Polyline objects, e.g. by a
            sweep for a whole batch at once).
        controller: the control law: a compiled scalar ``law`` or a batched ``command`` (see
            :mod:`wpsim.controllers`).
        gains: (K,) gains for every robot or (N, K) per robot; None for the controller's defaults.
        n_robots: N when it is not implied by ``paths``, ``path_index``, ``gains`` or ``start``.
        robot: robot parameters (units mm, mm/s, rad/s).
        settings: dt, tolerance, t_max, integrator.
        start: (N,) start poses; by default each robot is on its first waypoint facing the second.
        path_index: (N,) index into ``paths`` of each robot's polyline; by default robot j runs
            ``paths[j]`` (or the single path for all).
        trace: True to keep a full trace in memory, or a :class:`TraceSink` to stream it.
        threads: worker threads (each with its own lanes and a share of the queue); None picks
            every core this process may use when the work pays for it (one for small workloads,
            for a batched controller and for a sink unless ``lanes`` is given). Results do not
            depend on it.
        lanes: robots in flight per thread; None for a good default (the fused kernel: 256, or
            all N when a sink is given; the batched path: up to 16 384). Results do not depend
            on it.
        on_complete: called as runs complete, before the call returns, with ``(robots, metrics)``:
            the robots' (R,) indices and their :class:`~wpsim.metrics.RunMetrics` (R rows), in
            completion order, at the latest every ``report_every`` steps (each run exactly
            once; a streamed trace's rows of those runs are handed over before). From one thread
            at a time.
        report_every: steps between hand-overs at the latest (default 4096 steps).
        robot_model: the robot model (:mod:`wpsim.realism`): a :class:`~wpsim.realism.Realism`
            or a preset's name ("ideal", "realistic"); None for ideal (the paper's model, bit
            for bit what wpsim always simulated). Any other model needs a compiled ``law``.
        noise_ids: (N,) each run's own id, whose noise (with the model's ``noise_seed``) it
            draws; by default 0 … N−1. A run's result depends only on its id and inputs: a
            batch of N runs with ids I equals N runs of one with ids I[j], bit for bit.
        legs: the per-leg sums of each run (what a sweep's ``/wpsim/legs`` channel holds,
            computed in the kernel as it computes the run's sums): True to keep them in
            :attr:`SimResult.legs`, or a :data:`LegsCallback` to receive them as runs complete.

    Returns:
        A :class:`SimResult`. Memory is O(N) without a trace.

    Raises:
        ValueError: for inconsistent shapes, bad gains, settings or poses — before any step.
        FloatingPointError: the control law returned a non-finite command for a running robot
            (naming the robot and the step).
    """
    settings = _checked_settings(settings, controller)
    batch, path_names, n, rows = _batch_of(paths, path_index, gains, start, n_robots)
    g = _gains_array(controller, gains, n)
    _check_counts(n, lanes=lanes, report_every=report_every, threads=threads)
    dt = float(settings.dt)
    sink, kept, common = _streams(trace, legs, on_complete, dt, report_every)
    realism = _realism(robot_model)
    runs = _runs(batch, rows, start, g, controller, robot, settings, realism, noise_ids)
    user_sink = sink is not None and not isinstance(sink, _Recorder)
    outcome, kernel, engine_name = _run_kernel(
        controller, runs, realism, robot, dt, lanes, threads, user_sink, common
    )
    return SimResult(
        run=RunMetrics.from_sums(outcome.out_f, outcome.out_i, dt),
        trace=sink.build() if isinstance(sink, _Recorder) else None,
        controller=controller.name,
        gains=g,
        gain_names=tuple(controller.gain_names),
        settings=settings,
        robot=robot,
        path_names=path_names,
        engine=engine_name,
        threads=outcome.threads,
        lanes=outcome.lanes,
        compile_seconds=kernel.compile_seconds,
        compiled_from_cache=kernel.cached,
        robot_model=realism,
        legs=outcome.out_legs if kept is not None else None,
        leg_bins=_bins_by_robot(kept, n) if kept is not None else None,
    )


def _run_kernel(
    controller: Controller,
    runs: engine.Runs,
    realism: Realism,
    robot: Robot,
    dt: float,
    lanes: int | None,
    threads: int | None,
    user_sink: bool,
    common: dict[str, object],
) -> tuple[engine.Outcome, build.Kernel, str]:
    """Run ``runs`` on the fused kernel (a compiled law) or the batched path (a batched
    command); (the outcome, the kernel used, "fused" or "batched"). Raises FloatingPointError
    when the controller returned a non-finite command. ``common``: the engines'
    shared keyword arguments (callbacks, tick limit, legs, trace rows)."""
    from wpsim.controllers import compiled_law

    n = int(runs.prow.shape[0])
    real = not realism.is_ideal
    law = compiled_law(controller)
    if law is None:
        kernel = build.batched(real, engine.warm_batched)
        command = _batched_command(controller, robot, runs.batch, dt)
        n_lanes = min(lanes or engine.BATCHED_LANES, n)
        outcome = engine.run_batched(kernel.module, command, runs, lanes=n_lanes, **common)
        return _checked(outcome, controller), kernel, "batched"
    options = tuple(getattr(controller, "law_options", ()))
    kernel, law_id = _fused_kernel(law, options, real)
    if user_sink and lanes is None and threads is None:
        n_threads, n_lanes = 1, n  # a user's sink: one thread, every run in flight
    else:
        n_threads = engine.auto_threads(runs, threads)
        n_lanes = lanes or min(engine.FUSED_LANES, math.ceil(n / n_threads))
    outcome = engine.run_fused(
        kernel.module.run,
        runs,
        law_id=law_id,
        lopt=build.option_values(options),
        lanes=min(n_lanes, n),
        threads=n_threads,
        **common,
    )
    return _checked(outcome, controller), kernel, "fused"


def _checked(outcome: engine.Outcome, controller: Controller) -> engine.Outcome:
    """``outcome``, unless the controller returned a non-finite command (FloatingPointError,
    naming the robot and the step)."""
    if outcome.error is not None:
        run_id, step, v, w = outcome.error
        raise FloatingPointError(
            f"controller {controller.name!r} returned a non-finite command for robot {run_id} "
            f"at step {step} (v={v}, omega={w})"
        )
    return outcome


def _batch_of(
    paths: Polyline | Sequence[Polyline] | PathBatch,
    path_index: Sequence[int] | None,
    gains: object,
    start: Pose | None,
    n_robots: int | None,
) -> tuple[PathBatch, tuple[str, ...], int, np.ndarray]:
    """:func:`simulate`'s paths as a batch: the :class:`PathBatch`, each run's path name
    (``path-<row>`` for a batch given as such), N (checked against every argument that implies
    it) and each run's (N,) row in the batch."""
    if isinstance(paths, PathBatch):
        batch = paths
        polylines = list(batch.polylines)
        n_paths = int(batch.xy.shape[0])
    else:
        polylines = [paths] if isinstance(paths, Polyline) else list(paths)
        batch = PathBatch.from_polylines(polylines)
        n_paths = len(polylines)
    sizes = {}
    if path_index is not None:
        sizes["path_index"] = len(path_index)
    elif n_paths > 1:
        sizes["paths"] = n_paths
    if gains is not None and np.ndim(gains) == 2:
        sizes["gains"] = np.shape(gains)[0]
    if start is not None:
        sizes["start"] = len(start)
    if n_robots is not None:
        if n_robots < 1:
            raise ValueError(f"n_robots must be >= 1, got {n_robots}")
        sizes["n_robots"] = n_robots
    if len(set(sizes.values())) > 1:
        raise ValueError(
            "inconsistent batch sizes: " + ", ".join(f"{k} has {v}" for k, v in sizes.items())
        )
    n = next(iter(sizes.values())) if sizes else 1
    if path_index is None:
        rows = np.zeros(n, np.int64) if n_paths == 1 else np.arange(n, dtype=np.int64)
    else:
        rows = np.asarray(path_index, dtype=np.int64)
        if rows.ndim != 1 or ((rows < 0) | (rows >= n_paths)).any():
            raise ValueError(f"path_index must be (N,) indices into the {n_paths} paths")
    if polylines:
        names = tuple(polylines[r].name for r in rows)
    else:
        names = tuple(f"path-{r}" for r in rows)
    return batch, names, n, rows


def _streams(
    trace: bool | TraceSink,
    legs: bool | LegsCallback | None,
    on_complete: CompletionCallback | None,
    dt: float,
    report_every: int | None,
) -> tuple[object, list[LegHandover] | None, dict[str, object]]:
    """:func:`simulate`'s outputs as they stream: (the trace sink or None, the list that keeps
    the per-leg hand-overs when ``legs`` is True else None, the engines' keyword arguments:
    callbacks, tick limit, legs, kernel rows, trace rows)."""
    sink, wanted, trace_rows = _trace_sink(trace)
    rows_sink = None if trace_rows == (0, 0) else sink  # no rows wanted: no trace buffer
    legs = False if legs is None else legs
    if legs is not True and legs is not False and not callable(legs):
        raise TypeError(f"legs must be a bool or a callable(LegHandover), got {legs!r}")
    kept: list[LegHandover] | None = [] if legs is True else None
    legs_cb = legs if callable(legs) else (kept.append if kept is not None else None)
    rows_cb, done_cb = _callbacks(rows_sink, on_complete, dt, wanted, legs_cb)
    common = {
        "rows": rows_cb,
        "done": done_cb,
        "max_ticks": report_every or engine.MAX_TICKS,
        "legs": legs is not False,
        "names": trace_schema.kernel_rows(wanted),
        "trace_rows": trace_rows,
    }
    return sink, kept, common


def _checked_settings(settings: SimSettings | None, controller: Controller) -> SimSettings:
    """:func:`simulate`'s settings (default :class:`SimSettings`), and the controller checked."""
    from wpsim.controllers import check

    settings = SimSettings() if settings is None else settings
    if not isinstance(settings, SimSettings):
        raise TypeError(f"settings must be a SimSettings, got {type(settings).__name__}")
    check(controller, getattr(controller, "name", repr(controller)))
    return settings


def _check_counts(n: int, *, lanes: object, report_every: object, threads: object) -> None:
    """:func:`simulate`'s ``lanes`` and ``report_every`` (ints >= 1 or None) and ``threads``."""
    for name, value in (("lanes", lanes), ("report_every", report_every)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 1
        ):
            raise ValueError(f"{name} must be an int >= 1 or None, got {value!r}")
    if threads is not None:
        engine.auto_threads(_work_queue(n, 0.0), threads)  # validates


def _trace_sink(trace: bool | TraceSink) -> tuple[object, frozenset[str] | None, tuple[int, int]]:
    """:func:`simulate`'s ``trace`` as (the sink or None, the columns it reads or None for all,
    its ``trace_rows`` (steps, ticks))."""
    sink: object
    if trace is True:
        sink = _Recorder()
    elif trace is False or trace is None:
        sink = None
    else:
        sink = trace
        if not hasattr(sink, "record_rows"):
            raise TypeError(
                f"trace must be a bool or a sink with record_rows(run, step, fields), got "
                f"{type(sink).__name__}"
            )
    wanted = getattr(sink, "trace_fields", None)
    wanted = None if wanted is None else frozenset(wanted)
    trace_rows = tuple(int(v) for v in getattr(sink, "trace_rows", (1, 0)))
    if len(trace_rows) != 2 or min(trace_rows) < 0:
        raise ValueError(f"trace_rows must be (steps, ticks), each >= 0, got {trace_rows}")
    return sink, wanted, trace_rows  # type: ignore[return-value]


def _runs(
    batch: PathBatch,
    rows: np.ndarray,
    start: Pose | None,
    g: np.ndarray,
    controller: Controller,
    robot: Robot,
    settings: SimSettings,
    realism: Realism,
    noise_ids: Sequence[int] | None,
) -> engine.Runs:
    """The kernel's input for :func:`simulate`'s N runs: start poses (by default on the first
    waypoint facing the second), step limits, gains, the parameters and, under a model other
    than ideal, its parameters and each run's noise key."""
    n = int(rows.shape[0])
    if start is None:
        x0 = batch.xy[rows, 0, 0].copy()
        y0 = batch.xy[rows, 0, 1].copy()
        th0 = fmath.arctan2(batch.seg_sin[rows, 1], batch.seg_cos[rows, 1])
    else:
        x0, y0, th0 = start.x.copy(), start.y.copy(), start.heading.copy()
    n_limit = settings.step_limits(batch.length, robot)[rows]
    dt = float(settings.dt)
    exact = settings.integrator == "exact"
    par = engine.parameters(robot, dt, settings.tolerance, exact, float(settings.corridor))
    extra: dict[str, object] = {}
    if not realism.is_ideal:
        rpar, extra_f = engine.real_parameters(realism, robot, dt)  # checks the periods
        if noise_ids is None:
            ids = np.arange(n, dtype=np.int64)
        else:
            ids = np.asarray(noise_ids, dtype=np.int64)
            if ids.shape != (n,):
                raise ValueError(f"noise_ids must be (N,) = ({n},) run ids, got {ids.shape}")
        # the delivered wheels may turn the body faster than omega_max (each lags on its own)
        turn = max(float(robot.omega_max), 2.0 * par[st.P_B_W] * float(robot.wheel_speed_max))
        n_cos, n_sinc = st.taylor_counts(turn * dt * (0.5 if exact else 1.0))
        par[st.P_N_COS], par[st.P_N_SINC] = n_cos, n_sinc
        extra = {
            "keys": run_keys(realism.noise_seed, ids),
            "rpar": rpar,
            "extra_f": extra_f,
            "trace_f": st.N_TRACE_F_REAL,
        }
    nominal = batch.length[rows] / max(float(robot.v_ref), 1e-9) / dt
    return engine.Runs(
        batch=batch,
        prow=rows,
        x0=np.ascontiguousarray(x0, dtype=np.float64),
        y0=np.ascontiguousarray(y0, dtype=np.float64),
        th0=np.ascontiguousarray(th0, dtype=np.float64),
        c0=fmath.cos(th0),
        s0=fmath.sin(th0),
        nlim=np.ascontiguousarray(n_limit, dtype=np.int64),
        gains=g,
        par=par,
        memory_size=int(controller.memory_size),
        work=float(np.minimum(n_limit + 1.0, 1.5 * nominal + 1.0).sum()),
        **extra,  # type: ignore[arg-type]
    )


def _bins_by_robot(handovers: list[LegHandover], n: int) -> tuple[np.ndarray, ...]:
    """Each robot's |T| bins from the hand-overs (n robots)."""
    out: list[np.ndarray] = [np.zeros(0, np.uint16)] * n
    for h in handovers:
        ends = np.cumsum(h.counts)
        for j, r in enumerate(h.robots.tolist()):
            out[r] = h.bins[ends[j] - h.counts[j] : ends[j]]
    return tuple(out)


@functools.cache
def builtin_laws() -> tuple[build.Law, ...]:
    """The compiled laws of the built-in controllers (:data:`wpsim.controllers.BUILTIN`, in its
    order), which share one fused kernel per robot model (``law_id`` = the index here)."""
    from wpsim.controllers import BUILTIN, compiled_law

    out = []
    for cls in BUILTIN.values():
        ctrl = cls()
        out.append(
            build.Law(
                build.law_function(compiled_law(ctrl)),
                build.option_types(tuple(getattr(ctrl, "law_options", ()))),
            )
        )
    return tuple(out)


def _fused_kernel(law: object, options: tuple[object, ...], real: bool) -> tuple[build.Kernel, int]:
    """The fused kernel that runs ``law`` with options of the types of ``options`` under the
    robot model (``real``), and the law's id in it: the built-ins' shared kernel when the law is
    a built-in one (with its options' types), else a kernel of the law's own."""
    spec = build.Law(build.law_function(law), build.option_types(options))
    shared = builtin_laws()
    if spec in shared:
        return build.fused(shared, real, engine.warm_fused, "builtin"), shared.index(spec)
    return build.fused((spec,), real, engine.warm_fused, spec.fn.__name__), 0


def prepare_kernels(robot_models: Sequence[str] = ("ideal", "realistic")) -> list[build.Kernel]:
    """Compile (or load from the kernel cache) the fused kernel of the built-in controllers
    under each robot model (a name of :data:`wpsim.realism.PRESETS`: "ideal" or any other,
    which all share the realistic kernel), so that later processes only load them."""
    out = []
    for name in robot_models:
        real = not model(name).is_ideal
        out.append(build.fused(builtin_laws(), real, engine.warm_fused, "builtin"))
    return out


def _realism(robot_model: Realism | str | None) -> Realism:
    """The :class:`Realism` of ``simulate``'s ``robot_model`` argument."""
    if robot_model is None:
        return IDEAL
    if isinstance(robot_model, str):
        return model(robot_model)
    if not isinstance(robot_model, Realism):
        raise TypeError(
            f"robot_model must be a Realism or a preset's name, got {type(robot_model).__name__}"
        )
    return robot_model


def _work_queue(n: int, work: float) -> engine.Runs:
    """A stand-in queue of n runs (only its size and work are read, to validate ``threads``)."""
    z = np.zeros(n)
    zi = np.zeros(n, np.int64)
    return engine.Runs(None, zi, z, z, z, z, z, zi, z[:, None], z, 0, work)  # type: ignore[arg-type]


def _callbacks(
    sink: object,
    on_complete: CompletionCallback | None,
    dt: float,
    wanted: frozenset[str] | None = None,
    legs: LegsCallback | None = None,
) -> tuple[engine.RowsCallback | None, engine.DoneCallback | None]:
    """The engine's callbacks: kernel trace rows to :data:`TRACE_FIELDS` (those ``wanted``)
    for the sink; completed runs to their per-leg sums for ``legs`` and their metrics for
    ``on_complete``."""
    rows_cb = None
    if sink is not None:
        deliver = sink.record_rows  # type: ignore[attr-defined]

        def rows_cb(run: I64, step: I64, raw: dict[str, np.ndarray]) -> None:
            fields = trace_schema.derive(step, raw, dt, wanted)
            if wanted is not None:  # a sink that chose its fields gets the ticks too
                fields["tick"] = raw["tick"]
            deliver(run, step, fields)

    done_cb = None
    if on_complete is not None or legs is not None:

        def done_cb(run: I64, out_f: F64, out_i: I64, out_legs: F64, bins: tuple | None) -> None:
            if legs is not None and bins is not None:
                flat, counts, tick = bins
                legs(LegHandover(run, out_legs[run], flat, counts, out_i[run, st.O_START], tick))
            if on_complete is not None:
                on_complete(run, RunMetrics.from_sums(out_f[run], out_i[run], dt))

    return rows_cb, done_cb


def _batched_command(
    controller: Controller, robot: Robot, batch: PathBatch, dt: float
) -> Callable[[F64, I64, F64, F64, int], tuple[F64, F64]]:
    """The batched path's call of ``controller.command`` on the lanes [0, m)."""

    def command(tf: F64, ti: I64, gains: F64, memory: F64, m: int) -> tuple[F64, F64]:
        err = TrackingError(
            tf[E_XE, :m],
            tf[E_YE, :m],
            tf[E_COSE, :m],
            tf[E_SINE, :m],
            tf[E_CROSS, :m],
            tf[E_DIST, :m],
            tf[E_X, :m],
            tf[E_Y, :m],
            tf[E_CH, :m],
            tf[E_SH, :m],
        )
        ref = Reference(
            robot,
            tf[R_WX, :m],
            tf[R_WY, :m],
            tf[R_CPHI, :m],
            tf[R_SPHI, :m],
            ti[R_K, :m],
            ti[R_LAST, :m],
            ti[R_PROW, :m],
            batch,
            dt,
        )
        cmd = controller.command(err, ref, gains, memory)
        v = np.asarray(cmd.v, dtype=np.float64)
        w = np.asarray(cmd.omega, dtype=np.float64)
        if v.shape != (m,) or w.shape != (m,):
            raise ValueError(
                f"controller {controller.name!r} returned v {v.shape} and omega {w.shape}; "
                f"expected ({m},) each"
            )
        return engine._c(v, np.float64), engine._c(w, np.float64)

    return command
