"""A sweep's runs and batches, cut from the sweep file alone.

A sweep is a product of axes: robot models × paths (scenarios, seeds of random polylines, leg
lengths, CSV files) × controllers × (the controller's gain sets × time steps × tolerances ×
start-heading offsets). Run ids number that product in this order (:meth:`SweepPlan.runs`
lists it). The runs that one :func:`wpsim.sim.simulate` call shares (a robot model, a
controller, a time step and a tolerance) form a :class:`Group`, and each group is cut into
batches of about :data:`TASK_SECONDS` of work by the cost model below (:func:`task_size`), so
that batch ``b`` (its runs, and the ``batch`` and ``lane`` of each in the log) is the same
in-process and on any cluster.

:class:`Plan` is that cut, lazily: a batch is a :class:`Shard`, a range of indices into its
group's runs, found by arithmetic on the axes' sizes; nothing is listed or drawn until a shard
is expanded (:mod:`wpsim.sweep.batch`), so planning 10^8 runs takes microseconds and memory
that grows with the groups, and a cluster's client sends ranges, each worker expanding its own.
:func:`plan` lists the same batches run by run (for tests and small sweeps)."""

from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from wpsim import budget, controllers, defaults, distributed, paths
from wpsim.logs.schemas import trace_mode
from wpsim.paths import Polyline
from wpsim.realism import IDEAL, Realism
from wpsim.realism import model as realism_model
from wpsim.sim import SimSettings

__all__ = [
    "POSE_S_PER_SAMPLE",
    "SIM_S_PER_STEP",
    "SIM_THREADS",
    "TASK_SECONDS",
    "TRACE_S_PER_STEP",
    "TURN",
    "Group",
    "PathSegment",
    "Plan",
    "RunSpec",
    "Shard",
    "SweepPlan",
    "batches",
    "describe_plan",
    "in_process_seconds",
    "plan",
    "seconds_per_step",
    "task_size",
    "turn_deg",
]

#: A scenario of one turn: ``turn-<deg>``.
TURN = re.compile(r"^turn-(\d+(?:\.\d+)?)$")


@dataclass(frozen=True, slots=True)
class PathSegment:
    """A stretch of a sweep's path axis (:meth:`SweepPlan.path_segments`): paths ``start`` …
    ``start + count − 1``, either polylines given in full (``fixed``: (scenario, polyline)
    each) or random polylines (scenario ``random``), one per seed of ``seeds``."""

    start: int
    count: int
    fixed: tuple[tuple[str, Polyline], ...] = ()
    seeds: range | tuple[int, ...] | None = None


@dataclass(frozen=True, slots=True)
class Group:
    """The runs of one kind of :func:`wpsim.sim.simulate` call: robot model ``model``,
    controller ``controller``, time step ``dt`` and tolerance ``tolerance`` (indices into the
    sweep's axes), over every path × the controller's gain sets × start-heading offsets
    (``size`` runs, in run-id order); cut into ``batches`` shards, the first of which is shard
    ``first``."""

    model: int
    controller: int
    dt: int
    tolerance: int
    size: int
    batches: int
    first: int


@dataclass(frozen=True, slots=True)
class Shard:
    """Batch ``index`` of a sweep: the runs ``lo`` … ``hi − 1`` of group ``group`` (one
    simulate call; on a cluster one task and one shard file)."""

    index: int
    group: int
    lo: int
    hi: int

    @property
    def runs(self) -> int:
        return self.hi - self.lo


def common_noise_id(path, dt, tolerance, offset, sizes: tuple[int, int, int]):
    """The noise id of a run under ``common_noise``: its index among (path, dt, tolerance,
    start-heading offset), ``sizes`` = (dts, tolerances, offsets); ints or int64 arrays. The
    robot model is left out, so the same sweep split by model (as ``wpsim evaluate`` runs a
    controller) draws the same noise."""
    n_dts, n_tolerances, n_offsets = sizes
    return ((path * n_dts + dt) * n_tolerances + tolerance) * n_offsets + offset


class Plan:
    """A sweep's batches, lazily (module docstring): the axes' sizes, its groups
    (:class:`Group`) and arithmetic to find any :class:`Shard` and its run ids. Memory grows
    with the groups (robot models × controllers × time steps × tolerances), never with the
    runs.

    Attributes:
        task_size: runs per batch at most (:func:`task_size`).
        groups: every group, in batch order.
        n_runs, n_shards: the sweep's runs and batches.
    """

    def __init__(self, config: SweepPlan) -> None:
        self.config = config
        self.n_paths = config.n_paths
        self.sets = tuple(len(config.gain_sets(c)) for c in config.controllers)
        self.n_dts = len(config.dts)
        self.n_tolerances = len(config.tolerances)
        self.n_offsets = len(config.heading_offsets)
        repeats = self.n_dts * self.n_tolerances * self.n_offsets
        #: runs of each controller per (robot model, path), and where they start among them
        self.per_controller = tuple(g * repeats for g in self.sets)
        self.per_path = sum(self.per_controller)
        self.controller_offset = tuple(
            int(v) for v in np.concatenate([[0], np.cumsum(self.per_controller)[:-1]])
        )
        self.task_size = task_size(config)
        #: the path axis (random polylines are drawn only when a shard is expanded)
        self.segments = config.path_segments()
        groups = []
        first = 0
        for m in range(len(config.robot_models)):
            for c in range(len(config.controllers)):
                size = self.n_paths * self.sets[c] * self.n_offsets
                for d in range(self.n_dts):
                    for t in range(self.n_tolerances):
                        k = batches_of(size, self.task_size)
                        groups.append(Group(m, c, d, t, size, k, first))
                        first += k
        self.groups = tuple(groups)
        self.n_shards = first
        self.n_runs = self.n_paths * self.per_path * len(config.robot_models)
        self._firsts = np.array([g.first for g in self.groups], np.int64)

    def shard(self, index: int) -> Shard:
        """Batch ``index`` (0 … n_shards − 1): its group and range, cut as
        :func:`wpsim.distributed.split` cuts a group (sizes differing by at most one)."""
        if not 0 <= index < self.n_shards:
            raise IndexError(f"shard {index} of a sweep of {self.n_shards}")
        g = int(np.searchsorted(self._firsts, index, side="right")) - 1
        group = self.groups[g]
        i, k, n = index - group.first, group.batches, group.size
        return Shard(index, g, round(i * n / k), round((i + 1) * n / k))

    def shards(self, start: int = 0, stop: int | None = None) -> Iterator[Shard]:
        """Batches ``start`` … ``stop − 1`` (default all), in order."""
        stop = self.n_shards if stop is None else stop
        for b in range(start, stop):
            yield self.shard(b)

    def run_ids(self, shard: Shard) -> np.ndarray:
        """(R,) int64 the run ids of a shard's runs (:meth:`SweepPlan.runs`' numbering), in
        order; :meth:`indices` gives each one's path, gain set and start-heading offset."""
        path, gain_set, offset = self.indices(shard)
        group = self.groups[shard.group]
        inner = (
            (gain_set * self.n_dts + group.dt) * self.n_tolerances + group.tolerance
        ) * self.n_offsets + offset
        return (group.model * self.n_paths + path) * self.per_path + (
            self.controller_offset[group.controller] + inner
        )

    def noise_ids(self, shard: Shard) -> np.ndarray:
        """(R,) int64 the ids that key the noise of a shard's runs: their run ids, or with the
        sweep's ``common_noise`` the index of (path, dt, tolerance, start-heading offset), the
        same for every controller, gain set and robot model (:attr:`RunSpec.noise`)."""
        if not self.config.common_noise:
            return self.run_ids(shard)
        path, _, offset = self.indices(shard)
        group = self.groups[shard.group]
        sizes = (self.n_dts, self.n_tolerances, self.n_offsets)
        return common_noise_id(path, group.dt, group.tolerance, offset, sizes)

    def indices(self, shard: Shard) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(path, gain set, start-heading offset) of each of a shard's runs, (R,) int64 each:
        indices into the path axis, the controller's gain sets and the offsets."""
        group = self.groups[shard.group]
        j = np.arange(shard.lo, shard.hi, dtype=np.int64)
        per_path = self.sets[group.controller] * self.n_offsets
        return j // per_path, (j % per_path) // self.n_offsets, j % self.n_offsets


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        run: run id, 0 … (runs − 1), in the order of :meth:`~wpsim.sweep.SweepConfig.runs`.
        scenario: scenario label (``turn-45``, ``complex``, ``random``, a CSV stem, …).
        polyline: the reference path (mm).
        controller: controller name or import path.
        gains: the controller's gains.
        seed: generator seed of a random polyline, else None.
        dt: time step, s.
        heading_offset: start heading minus the first segment's heading, rad.
        tolerance: waypoint tolerance d_T of eq. 11, mm.
        gain_set: where the gains come from: ``default`` (the controller's documented
            defaults), ``tuned`` (point A of a tuning summary, the sweep's ``tuned``) or
            ``custom`` (listed in the sweep's ``gains``; ``custom 1``, ``custom 2``, … when a
            controller has several). Tables group runs by controller and gain set.
        robot_model: the robot model (:mod:`wpsim.realism`); its noise is keyed by ``noise``.
        noise: the id that keys its noise: ``run``, or with the sweep's ``common_noise`` the
            same for every controller and gain set (:func:`common_noise_id`); -1: ``run``.
    """

    run: int
    scenario: str
    polyline: Polyline
    controller: str
    gains: tuple[float, ...]
    seed: int | None
    dt: float
    heading_offset: float
    gain_set: str = "default"
    tolerance: float = defaults.TOLERANCE
    robot_model: Realism = IDEAL
    noise: int = -1

    @property
    def noise_id(self) -> int:
        """The id that keys this run's noise (:attr:`noise`, else :attr:`run`)."""
        return self.run if self.noise < 0 else self.noise


class SweepPlan:
    """What a sweep runs and what it costs, for :class:`wpsim.sweep.SweepConfig` (a base
    class of it, reading its fields): the paths, the gain sets, the runs with their ids, how
    many, and the cost estimated from the configuration alone (:mod:`wpsim.budget`)."""

    __slots__ = ()

    def models(self) -> tuple[Realism, ...]:
        """The :class:`wpsim.realism.Realism` of each of :attr:`robot_models`."""
        out = []
        for name in self.robot_models:
            if name == "ideal":
                out.append(IDEAL)
            else:
                out.append(realism_model(name, **dict(self.realism), noise_seed=self.noise_seed))
        return tuple(out)

    def settings(self, dt: float, tolerance: float | None = None) -> SimSettings:
        """The simulation settings of the runs at time step ``dt`` (s) and waypoint tolerance
        ``tolerance`` (mm; may be left out when the sweep has one)."""
        if tolerance is None:
            if len(self.tolerances) != 1:
                raise ValueError(f"the sweep has {len(self.tolerances)} tolerances: say which one")
            tolerance = self.tolerances[0]
        return SimSettings(
            dt=float(dt),
            tolerance=float(tolerance),
            t_max=self.t_max,
            integrator=self.integrator,
            corridor=float(self.corridor),
        )

    def _turns(self, turns_deg: Sequence[float]) -> list[tuple[str, Polyline, int | None]]:
        """(scenario, polyline, None) of the turns ``turns_deg`` (degrees) at every leg length,
        leg by leg; the path is named ``turn-<deg>-leg<mm>`` when there are several legs."""
        out: list[tuple[str, Polyline, int | None]] = []
        for leg in self.legs:
            for deg in turns_deg:
                p = paths.turn(deg, leg=leg)
                if len(self.legs) > 1:
                    p = Polyline(p.waypoints, name=f"{p.name}-leg{leg:g}")
                out.append((f"turn-{deg:g}", p, None))
        return out

    def path_segments(self) -> tuple[PathSegment, ...]:
        """The path axis in stretches (:class:`PathSegment`): the paths of
        :meth:`polylines`, in order, without drawing any random polyline or listing a seed."""
        out: list[PathSegment] = []
        fixed: list[tuple[str, Polyline]] = []
        start = 0

        def flush() -> None:
            nonlocal start, fixed
            if fixed:
                out.append(PathSegment(start, len(fixed), fixed=tuple(fixed)))
                start += len(fixed)
                fixed = []

        for s in self.scenarios:
            if s == "paper":
                fixed += [(sc, p) for sc, p, _ in self._turns(defaults.PAPER_TURNS_DEG)]
                fixed.append(("complex", paths.complex_trajectory()))
            elif s == "complex":
                fixed.append(("complex", paths.complex_trajectory()))
            elif s == "random":
                flush()
                out.append(PathSegment(start, len(self.seeds), seeds=self.seeds))
                start += len(self.seeds)
            else:
                fixed += [(sc, p) for sc, p, _ in self._turns([turn_deg(s, math.nan)])]
        for file in self.waypoints:
            stem = os.path.splitext(os.path.basename(file))[0]
            p = paths.read_waypoints_csv(file)
            fixed.append((stem, Polyline(p.waypoints, name=stem)))
        flush()
        return tuple(out)

    def polylines(self) -> list[tuple[str, Polyline, int | None]]:
        """(scenario, polyline, seed) of every path of the sweep, in order."""
        out: list[tuple[str, Polyline, int | None]] = []
        for s in self.scenarios:
            if s == "paper":  # the turns of paths.paper_scenarios() at every leg, then complex
                out += self._turns(defaults.PAPER_TURNS_DEG)
                out.append(("complex", paths.complex_trajectory(), None))
            elif s == "complex":
                out.append(("complex", paths.complex_trajectory(), None))
            elif s == "random":
                for seed in self.seeds:
                    (p,) = paths.random_polylines(1, np.random.default_rng(seed), self.spec)
                    out.append(("random", Polyline(p.waypoints, name=f"random-seed{seed}"), seed))
            else:
                out += self._turns([turn_deg(s, math.nan)])
        for file in self.waypoints:
            stem = os.path.splitext(os.path.basename(file))[0]
            p = paths.read_waypoints_csv(file)
            out.append((stem, Polyline(p.waypoints, name=stem), None))
        return out

    def gain_sets(self, controller: str) -> tuple[tuple[str, tuple[float, ...]], ...]:
        """(label, gains) of every gain set of ``controller`` (labels as
        :attr:`RunSpec.gain_set`): the listed sets or else the defaults, then the tuned set."""
        default = tuple(float(g) for g in controllers.get(controller).default_gains)
        listed = [tuple(g) for g in dict(self.gains).get(controller, (default,))]
        n_custom = sum(g != default for g in listed)
        sets, i = [], 0
        for g in listed:
            if g == default:
                sets.append(("default", g))
            else:
                i += 1
                sets.append(("custom" if n_custom == 1 else f"custom {i}", g))
        sets += [("tuned", t.gains) for t in self.tuned if t.controller == controller]
        return tuple(sets)

    def runs(self) -> list[RunSpec]:
        """Every run: for each robot model, path, controller, gain set, dt, tolerance and
        heading offset, in order."""
        out: list[RunSpec] = []
        sizes = (len(self.dts), len(self.tolerances), len(self.heading_offsets))
        axes = itertools.product(self.models(), enumerate(self.polylines()), self.controllers)
        for model, (p, (scenario, poly, seed)), ctrl in axes:
            repeats = (self.gain_sets(ctrl), self.dts, self.tolerances, self.heading_offsets)
            for (label, g), (d, dt), (t, tol), (o, off) in itertools.product(
                repeats[0], *(enumerate(r) for r in repeats[1:])
            ):
                noise = common_noise_id(p, d, t, o, sizes) if self.common_noise else -1
                out.append(
                    RunSpec(
                        len(out), scenario, poly, ctrl, g, seed, dt, off, label, tol, model, noise
                    )
                )
        return out

    @property
    def n_paths(self) -> int:
        """Paths of the sweep (the length of :meth:`polylines`), counted without drawing any."""
        turns = len(self.legs)
        per = {
            "paper": len(defaults.PAPER_TURNS_DEG) * turns + 1,
            "random": len(self.seeds),
            "complex": 1,
        }
        return sum(per.get(s, turns) for s in self.scenarios) + len(self.waypoints)

    @property
    def n_runs(self) -> int:
        """Runs of the sweep (the length of :meth:`runs`), counted without listing them."""
        sets = sum(len(self.gain_sets(c)) for c in self.controllers)
        repeats = len(self.dts) * len(self.tolerances) * len(self.heading_offsets)
        return self.n_paths * sets * repeats * len(self.robot_models)

    def path_bounds(self) -> list[tuple[int, float]]:
        """(count, longest length mm) of the paths of each scenario and waypoints file, without
        drawing any random polyline (the longest a spec allows stands for them)."""
        out: list[tuple[int, float]] = []
        for s in self.scenarios:
            if s == "paper":
                out += [(1, p.length) for _, p, _ in self._turns(defaults.PAPER_TURNS_DEG)]
                out.append((1, paths.complex_trajectory().length))
            elif s == "complex":
                out.append((1, paths.complex_trajectory().length))
            elif s == "random":
                longest = (self.spec.n_waypoints[1] - 1) * self.spec.segment_length[1]
                out.append((len(self.seeds), longest))
            else:
                out += [(1, p.length) for _, p, _ in self._turns([turn_deg(s, math.nan)])]
        out += [(1, paths.read_waypoints_csv(f).length) for f in self.waypoints]
        return out

    def cost(self) -> budget.Cost:
        """What the sweep would cost, estimated from the configuration alone in a few
        microseconds (see :mod:`wpsim.budget`): robot-steps bounded by each run's time limit."""
        robot = self.robot
        per_path = (
            sum(len(self.gain_sets(c)) for c in self.controllers)
            * len(self.heading_offsets)
            * len(self.tolerances)
            * len(self.robot_models)
        )
        steps = pose_samples = 0.0
        for dt in self.dts:
            for count, length in self.path_bounds():
                if self.t_max is not None:
                    t_max = self.t_max
                elif robot.v_ref > 0:
                    t_max = defaults.TIME_FACTOR * length / robot.v_ref + defaults.TIME_SLACK
                else:
                    t_max = math.inf
                n = count * per_path * budget.samples(t_max, dt)
                steps += n
                pose_samples += n * min(1.0, self.pose_rate * dt)
        stride = trace_mode(self.trace)[1]
        runs = self.n_runs
        group = max(self.n_paths * len(self.gain_sets(c)) for c in self.controllers)
        lanes = min(self.batch_size, group * len(self.heading_offsets))
        log = (
            runs * budget.LOG_BYTES_PER_RUN
            + pose_samples * budget.LOG_BYTES_PER_POSE
            + steps * budget.LOG_BYTES_PER_LEG_STEP
            + (steps * budget.LOG_BYTES_PER_TRACE_STEP / stride if stride else 0.0)
        )
        memory = (
            budget.SWEEP_BYTES_BASE
            + self.n_paths * budget.SWEEP_BYTES_PER_PATH
            + runs * budget.SWEEP_BYTES_PER_RUN
            + lanes * budget.SWEEP_BYTES_PER_LANE
        )
        return budget.Cost("sweep", runs, steps, log, memory, lanes)

    def check_cost(self, limits: budget.Limits | None = None) -> budget.Cost:
        """:meth:`cost`, after raising :class:`wpsim.budget.TooLarge` if it passes a limit
        and :attr:`allow_large` is False."""
        cost = self.cost()
        cost.check(allowed=self.allow_large, limits=limits)
        return cost


def turn_deg(scenario: str, default: float) -> float:
    """The angle of a ``turn-<deg>`` scenario, degrees, else ``default``."""
    m = TURN.match(scenario)
    return float(m.group(1)) if m else default


#: Work aimed at per batch, s of one core: a batch is one simulate call, and on a cluster one
#: task and one shard. The scheduling overhead of a task (``TASK_OVERHEAD_S`` in
#: :mod:`wpsim.distributed`, measured 2-6 ms) is then ~0.3 % of it, and a sweep of 10^6 runs
#: still makes thousands of tasks to balance over a hundred workers.
TASK_SECONDS = 2.0
#: Cost model of a sweep per robot-step of :meth:`SweepConfig.cost` (a bound: each run's time
#: limit; the random sharp-turn sweep takes 1/6 of it), s of one core: simulating, writing the
#: trace, and a pose message sample (times the share of steps that have one, ``pose_rate·dt``).
#: Measured on the 2-core VM (906 random sharp-turn runs of the new law, one thread, 24 500
#: robot-steps of the bound per run): 0.41 ms per run simulated, 1.4 ms more with the trace,
#: 0.43 ms more with 10 Hz poses.
SIM_S_PER_STEP = 1.7e-8
TRACE_S_PER_STEP = 5.7e-8
POSE_S_PER_SAMPLE = 1.75e-7
#: The simulator's threads in a batch, in this process and in a task on a Dask worker: 1, one
#: kernel clock for the log's time line (since log format 2: a run's samples are at its start tick
#: plus i·dt, the start tick being the kernel tick at which it took a lane; with 2 kernel
#: threads that tick would depend on how the threads interleave, and a run's ``log_start``
#: with it). The other core compresses in this process; on a cluster each worker is one core.
SIM_THREADS = 1


def batches(runs: Sequence[RunSpec], batch_size: int) -> list[list[RunSpec]]:
    """Runs grouped by (controller, dt, tolerance, robot model) in run order (the runs of
    one :func:`~wpsim.sim.simulate` call share its settings), each group cut into batches."""
    groups: dict[tuple[str, float, float, Realism], list[RunSpec]] = {}
    for r in runs:
        groups.setdefault((r.controller, r.dt, r.tolerance, r.robot_model), []).append(r)
    out = []
    for group in groups.values():
        out += [group[i : i + batch_size] for i in range(0, len(group), batch_size)]
    return out


def seconds_per_step(config: SweepPlan) -> float:
    """Estimated seconds of one core per robot-step of :meth:`SweepConfig.cost` (the cost
    model above: simulation, trace, poses)."""
    pose_share = sum(min(1.0, config.pose_rate * dt) for dt in config.dts) / len(config.dts)
    stride = trace_mode(config.trace)[1]  # 0: no trace; K: every K-th step
    return (
        SIM_S_PER_STEP
        + (TRACE_S_PER_STEP / stride if stride else 0.0)
        + POSE_S_PER_SAMPLE * pose_share
    )


def task_size(config: SweepPlan) -> int:
    """Runs per batch: at most :attr:`SweepConfig.batch_size`, and about :data:`TASK_SECONDS`
    of work by the cost model (:func:`seconds_per_step`). It depends on the sweep file alone,
    never on where the sweep runs, so that the batches (the ``batch`` and ``lane`` of every
    run in the log) are the same in-process and on any number of workers."""
    cost = config.cost()
    per_run = cost.robot_steps / max(cost.runs, 1) * seconds_per_step(config)
    if not per_run > 0 or not math.isfinite(per_run):
        return config.batch_size
    return max(1, min(config.batch_size, int(TASK_SECONDS / per_run)))


#: A group of at least 2 × MIN_BATCH_RUNS runs is cut into at least MIN_BATCHES batches, so
#: that a sweep of one group (one controller, time step and tolerance) still simulates on two
#: cores at once in this process (one batch per core, :func:`wpsim.sweep.run.batches_at_once`);
#: 1 024 runs fill 256 lanes four times over, so a batch's tail, when its lanes empty, stays
#: short.
MIN_BATCHES = 2
MIN_BATCH_RUNS = 1024


def batches_of(size: int, per_batch: int) -> int:
    """The batches a group of ``size`` runs is cut into: the fewest of at most ``per_batch``
    runs (:func:`task_size`), and at least :data:`MIN_BATCHES` for a large enough group."""
    k = -(-size // per_batch)
    if size >= MIN_BATCHES * MIN_BATCH_RUNS:
        k = max(k, MIN_BATCHES)
    return k


def plan(config: SweepPlan, runs: Sequence[RunSpec] | None = None) -> list[list[RunSpec]]:
    """The batches of the sweep, in order: the runs grouped as :func:`batches` groups them, each
    group cut into the fewest batches of at most :func:`task_size` runs, of sizes differing by
    at most one (so that no task is a small leftover). Batch ``b`` is ``plan(config)[b]``:
    one simulate call, and on a cluster one task and shard ``b``."""
    size = task_size(config)
    out = []
    for group in batches(config.runs() if runs is None else runs, 2**62):
        k = batches_of(len(group), size)
        out += [group[s] for s in distributed.split(len(group), k)]
    return out


def in_process_seconds(config: SweepPlan) -> float:
    """The cost model's estimate of the sweep's wall time in this process, s: its robot-step
    bound times :func:`seconds_per_step` (one kernel thread, :data:`SIM_THREADS`)."""
    return config.cost().robot_steps * seconds_per_step(config)


def describe_plan(
    config: SweepPlan, workers: int | None = None, shown: int = 4
) -> tuple[Plan, list[str]]:
    """The lazy plan of a sweep and what ``wpsim sweep --plan`` prints of it: the shards, the
    runs, the robot-step bound, the estimated time (the cost model of :func:`seconds_per_step`
    on one core; on ``workers`` workers that divided, plus each task's
    :data:`wpsim.distributed.TASK_OVERHEAD_S`) and the log's bytes (:meth:`SweepConfig.cost`),
    the first and last ``shown`` shards, and the client's planning time. Nothing is listed or
    drawn: the time and memory grow with the groups, not the runs."""
    t0 = time.perf_counter()
    lazy = Plan(config)
    cost = config.cost()
    seconds = in_process_seconds(config)
    planned = time.perf_counter() - t0
    n = workers if workers is not None else distributed.cores()
    wall = seconds / n + lazy.n_shards * distributed.TASK_OVERHEAD_S / n
    lines = [
        f"sweep {config.name}: {lazy.n_runs:,} runs in {lazy.n_shards:,} shards "
        f"({len(lazy.groups)} group(s) of one simulate call each; at most {lazy.task_size:,} "
        "runs per shard)",
        f"robot-steps: up to {cost.robot_steps:.4g} (each run's time limit)",
        f"estimated time: ~{_duration(seconds)} of one core; ~{_duration(wall)} on {n} "
        f"worker(s) ({distributed.TASK_OVERHEAD_S * 1e3:g} ms per task)",
        f"estimated log: up to {budget.format_bytes(cost.log_bytes)} "
        f"({cost.log_bytes / max(cost.robot_steps, 1):.3g} bytes per robot-step)",
    ]
    excess = [] if config.allow_large else cost.excess()
    if excess:
        lines.append("refused without --allow-large: " + "; ".join(excess))

    def row(s: Shard) -> str:
        g = lazy.groups[s.group]
        return (
            f"  shard {s.index}: {config.controllers[g.controller]}, "
            f"dt {config.dts[g.dt]:g} s, tolerance {config.tolerances[g.tolerance]:g} mm, "
            f"{config.robot_models[g.model]}: runs {s.lo:,}-{s.hi - 1:,} of its group "
            f"({s.runs:,})"
        )

    if lazy.n_shards <= 2 * shown:
        lines += [row(s) for s in lazy.shards()]
    else:
        lines += [row(s) for s in lazy.shards(0, shown)]
        lines.append(f"  … {lazy.n_shards - 2 * shown:,} more shards …")
        lines += [row(s) for s in lazy.shards(lazy.n_shards - shown)]
    lines.append(f"planned in {planned * 1e3:.1f} ms; nothing simulated (--plan)")
    return lazy, lines


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"
