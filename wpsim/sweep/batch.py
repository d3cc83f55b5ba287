"""One batch of a sweep as arrays: a :class:`~wpsim.sweep.plan.Shard` expanded into its runs.

A batch is a range of one group's runs (:class:`~wpsim.sweep.plan.Plan`); :func:`expand`
turns it into (N,) arrays (run ids, gains, gain-set labels, start-heading offsets, each run's
polyline among the batch's) and the batch's polylines into (P, M, 2) arrays (:class:`Paths`;
random ones drawn for the whole range of seeds at once, :mod:`wpsim.sweep.draw`), from which
come the simulator's input (:meth:`Batch.path_batch`, :meth:`Batch.start`) and the log's
``wpsim.RunInfo`` messages (:meth:`Batch.run_table`), with numpy, never a Python loop over
runs. Every value is the one the listed runs (:meth:`wpsim.sweep.SweepConfig.runs`) give,
bit for bit (``tests/test_sweep_plan.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpsim import controllers, defaults
from wpsim._types import F64, I64
from wpsim.errors import Pose
from wpsim.kernel import fmath
from wpsim.logs import RunTable, robot_fields
from wpsim.paths import PathBatch, wrap_angle
from wpsim.realism import Realism
from wpsim.robot import Robot
from wpsim.sim import SimSettings
from wpsim.sweep import draw
from wpsim.sweep.plan import PathSegment, Plan, Shard, SweepPlan

__all__ = ["Batch", "Paths", "expand", "path_table"]


@dataclass(frozen=True, slots=True, eq=False)
class Paths:
    """P polylines as arrays.

    Attributes:
        xy: (P, M, 2) waypoints, mm, each polyline's last waypoint repeated past its end.
        count: (P,) waypoints of each.
        name: (P,) its name (``random-seed<k>``, ``turn-45``, a CSV stem, …).
        scenario: (P,) its scenario label.
        seed: (P,) int64 the seed of a random polyline (0 for the others); has_seed: (P,) bool.
    """

    xy: F64
    count: I64
    name: np.ndarray
    scenario: np.ndarray
    seed: I64
    has_seed: np.ndarray

    @property
    def n(self) -> int:
        return int(self.count.shape[0])

    def segments(self) -> F64:
        """(P, M − 1, 2) each segment's vector q_k − q_{k−1}, mm (0 past a polyline's end)."""
        return np.diff(self.xy, axis=1)

    def lengths(self) -> F64:
        """(P,) each polyline's length, mm, as :attr:`wpsim.paths.Polyline.length` sums it
        (numpy's sum of the segment lengths, over each polyline's own segments)."""
        d = self.segments()
        seg = fmath.hypot(d[..., 0], d[..., 1])
        out = np.empty(self.n)
        for k in np.unique(self.count):  # one sum per polyline length, not per polyline
            rows = np.flatnonzero(self.count == k)
            out[rows] = np.sum(seg[rows, : k - 1], axis=1)
        return out

    def turn_angles(self) -> F64:
        """(P, M − 2) each polyline's signed turn at its interior waypoints, rad, in (−π, π]
        (:attr:`wpsim.paths.Polyline.turn_angles`; the first count − 2 of each row)."""
        d = self.segments()
        h = fmath.arctan2(d[..., 1], d[..., 0])
        t = wrap_angle(np.diff(h, axis=1))
        return np.where(t == -np.pi, np.pi, t)

    def path_batch(self) -> PathBatch:
        """The simulator's :class:`wpsim.paths.PathBatch` of these polylines (the values of
        :meth:`PathBatch.from_polylines`, with no Polyline objects)."""
        return PathBatch.from_arrays(self.xy, self.count, self.lengths())


def _pad(xy: F64, m: int) -> F64:
    if xy.shape[1] == m:
        return xy
    out = np.empty((xy.shape[0], m, 2))
    out[:, : xy.shape[1]] = xy
    out[:, xy.shape[1] :] = xy[:, -1:]
    return out


def path_table(config: SweepPlan, segments: tuple[PathSegment, ...], lo: int, hi: int) -> Paths:
    """The polylines ``lo`` … ``hi − 1`` of a sweep's path axis (``segments``,
    :meth:`SweepPlan.path_segments`) as :class:`Paths`: random ones drawn for the range of
    seeds at once (:func:`wpsim.sweep.draw.random_waypoints`)."""
    parts: list[tuple[F64, I64, np.ndarray, np.ndarray, I64, np.ndarray]] = []
    for seg in segments:
        a = max(lo, seg.start) - seg.start
        b = min(hi, seg.start + seg.count) - seg.start
        if b <= a:
            continue
        if seg.seeds is not None:
            chosen = seg.seeds[a:b]
            seeds = (
                np.arange(chosen.start, chosen.stop, dtype=np.int64)
                if isinstance(chosen, range)
                else np.array(chosen, dtype=np.int64)
            )
            xy, count = draw.random_waypoints(seeds, config.spec)
            name = np.strings.add("random-seed", seeds.astype(np.str_))
            parts.append((xy, count, name, np.full(b - a, "random"), seeds, np.ones(b - a, bool)))
        else:
            fixed = seg.fixed[a:b]
            m = max(p.n_waypoints for _, p in fixed)
            xy = np.stack([_pad(p.waypoints[None], m)[0] for _, p in fixed])
            parts.append(
                (
                    xy,
                    np.array([p.n_waypoints for _, p in fixed], np.int64),
                    np.array([p.name for _, p in fixed], dtype=np.str_),
                    np.array([sc for sc, _ in fixed], dtype=np.str_),
                    np.zeros(b - a, np.int64),
                    np.zeros(b - a, bool),
                )
            )
    m = max(p[0].shape[1] for p in parts)
    return Paths(
        np.concatenate([_pad(p[0], m) for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2].astype(np.str_) for p in parts]),
        np.concatenate([p[3].astype(np.str_) for p in parts]),
        np.concatenate([p[4] for p in parts]),
        np.concatenate([p[5] for p in parts]),
    )


@dataclass(frozen=True, slots=True, eq=False)
class Batch:
    """A batch's runs as arrays (N runs; :func:`expand`).

    Attributes:
        shard: the batch's place in the sweep.
        run: (N,) run ids; noise: (N,) the ids that key their noise
            (:meth:`wpsim.sweep.plan.Plan.noise_ids`).
        controller: the controller's name; dt (s), tolerance (mm), model: the group's.
        paths: the batch's polylines; path: (N,) each run's row in them.
        gains: (N, K) gains; gain_set: (N,) their labels (``default``, ``tuned``, ``custom``…).
        offset: (N,) start heading minus the first segment's heading, rad.
        settings: the simulation settings of the batch.
    """

    shard: Shard
    run: I64
    noise: I64
    controller: str
    dt: float
    tolerance: float
    model: Realism
    paths: Paths
    path: I64
    gains: F64
    gain_set: np.ndarray
    offset: F64
    settings: SimSettings

    @property
    def n(self) -> int:
        return int(self.run.shape[0])

    def start(self, batch: PathBatch) -> Pose:
        """(N,) start poses: each run on its first waypoint, facing the second, turned by its
        offset (exact for an offset of 0)."""
        heading = fmath.arctan2(batch.seg_sin[:, 1], batch.seg_cos[:, 1])[self.path]
        heading = heading + self.offset
        xy = batch.xy[self.path, 0]
        return Pose(xy[:, 0].copy(), xy[:, 1].copy(), heading)

    def t_max(self, batch: PathBatch, robot: Robot) -> F64:
        """(N,) each run's time limit, s."""
        if self.settings.t_max is not None:
            return np.full(self.n, float(self.settings.t_max))
        limit = defaults.TIME_FACTOR * batch.length / robot.v_ref + defaults.TIME_SLACK
        return limit[self.path]

    def run_table(self, batch: PathBatch, start: Pose, robot: Robot, t_max: F64) -> RunTable:
        """The batch's ``wpsim.RunInfo`` messages as a :class:`wpsim.logs.RunTable`."""
        ctrl = controllers.get(self.controller)
        p = self.path
        s = self.settings
        columns: dict[str, object] = {
            "run": self.run,
            "batch": self.shard.index,
            "lane": np.arange(self.n),
            "scenario": self.paths.scenario[p],
            "path": self.paths.name[p],
            "controller": ctrl.name,
            "gain_names": list(ctrl.gain_names),
            "gains": self.gains,
            "gain_set": self.gain_set,
            "has_seed": self.paths.has_seed[p],
            "seed": self.paths.seed[p],
            "path_length": batch.length[p],
            "start_x": batch.xy[p, 0, 0],
            "start_y": batch.xy[p, 0, 1],
            "start_heading": start.heading,
            "dt": s.dt,
            "tolerance": s.tolerance,
            "t_max": t_max,
            "integrator": s.integrator,
            "corridor": s.corridor,
            "v_ref": robot.v_ref,
            **robot_fields(robot, self.model.label, self.model),
        }
        paths = self.paths
        return RunTable(columns, paths.xy, paths.count, p, paths.turn_angles())


def expand(config: SweepPlan, plan: Plan, shard: Shard) -> Batch:
    """The runs of ``shard`` (a batch of ``plan``, the sweep ``config``'s) as a :class:`Batch`."""
    group = plan.groups[shard.group]
    path, gain_set, offset = plan.indices(shard)
    name = config.controllers[group.controller]
    sets = config.gain_sets(name)
    labels = np.array([label for label, _ in sets], dtype=np.str_)
    table = np.array([g for _, g in sets], dtype=np.float64)
    first = int(path[0])
    paths = path_table(config, plan.segments, first, int(path[-1]) + 1)
    dt = config.dts[group.dt]
    tolerance = config.tolerances[group.tolerance]
    return Batch(
        shard=shard,
        run=plan.run_ids(shard),
        noise=plan.noise_ids(shard),
        controller=name,
        dt=dt,
        tolerance=tolerance,
        model=config.models()[group.model],
        paths=paths,
        path=path - first,
        gains=np.ascontiguousarray(table[gain_set]),
        gain_set=labels[gain_set],
        offset=np.asarray(config.heading_offsets, dtype=np.float64)[offset],
        settings=config.settings(dt, tolerance),
    )
