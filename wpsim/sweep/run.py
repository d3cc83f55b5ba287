"""Running a sweep: :func:`run_sweep` simulates the batches of :func:`wpsim.sweep.plan.plan`,
one :func:`wpsim.sim.simulate` call each (:func:`simulate_batch`), and logs them with
:class:`wpsim.logs.SweepLog`: into one ``.mcap`` file in this process
(:func:`_run_one_file`), or as one shard per batch into a directory (:func:`run_shard`, the
task of a batch), in this process or on a Dask cluster (:func:`_run_sharded`,
:mod:`wpsim.distributed`). Runs, numbers and tables are the same bit for bit whichever way."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wpsim import controllers, defaults, distributed
from wpsim.controllers import compiled_law
from wpsim.errors import Pose
from wpsim.kernel import engine as kernel
from wpsim.kernel import fmath
from wpsim.logs import robot_fields
from wpsim.metrics import RunMetrics
from wpsim.paths import PathBatch
from wpsim.progress import Progress
from wpsim.robot import PRESETS, Robot
from wpsim.sim import SimSettings, simulate
from wpsim.sweep.config import SweepConfig
from wpsim.sweep.plan import SIM_THREADS, RunSpec, in_process_seconds, plan
from wpsim.sweep.provenance import provenance

if TYPE_CHECKING:
    from wpsim.logs import BatchSink, SweepLog

__all__ = ["ShardDone", "ShardTask", "SweepResult", "run_shard", "run_sweep", "simulate_batch"]

#: Where a sweep's per-leg statistics come from: the simulator's kernel, which sums them as it
#: steps (True), or the log, which measures them on every trace row (False: the reference the
#: tests compare with, ``tests/test_legs.py``; the same bytes, at several times the cost).
KERNEL_LEGS = True


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What :func:`run_sweep` did: the log (a file, or a shard directory), the runs,
    robot-steps simulated, wall time (s), bytes written, runs that arrived; the shards written
    (0 for one file), where it ran (``engine``: "in-process" or the Dask cluster) and the CPU
    seconds it took (this process's; on a cluster, the workers' while running its tasks)."""

    path: str
    runs: int
    robot_steps: int
    seconds: float
    bytes: int
    arrived: int
    shards: int = 0
    engine: str = "in-process"
    cpu_seconds: float = 0.0


class _Feed:
    """Streams one batch to its log and to the progress display: the trace rows to the log's
    sink and every run that completes, with its per-leg sums, to the log at once (its metrics
    message: crash safety) and to the progress counts. Fits :func:`wpsim.sim.simulate`'s
    ``trace=`` block-sink protocol (``record_rows``, ``trace_fields``), its ``legs`` and its
    ``on_complete``."""

    def __init__(
        self,
        sink: BatchSink,
        progress: Progress,
        runs_before: int,
        steps_before: int,
    ) -> None:
        self._sink = sink
        self._p = progress
        self._runs_before = runs_before
        self._steps_before = steps_before
        self.trace_fields = sink.trace_fields
        self._legs: np.ndarray | None = None
        self.done = 0
        self.steps = 0

    def record_rows(self, run: np.ndarray, step: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        self._sink.record_rows(run, step, fields)

    def legs(self, index: np.ndarray, legs: np.ndarray) -> None:
        self._legs = legs

    def complete(self, index: np.ndarray, metrics: RunMetrics) -> None:
        legs, self._legs = self._legs, None
        self._sink.complete(index, metrics, legs)
        self.done += len(index)
        self.steps += int((metrics.steps + 1).sum())
        self._p.update(self._runs_before + self.done, self._steps_before + self.steps)


def simulate_batch(
    config: SweepConfig,
    log: SweepLog,
    b: int,
    group: Sequence[RunSpec],
    progress: Progress,
    runs_before: int,
    steps_before: int,
) -> RunMetrics:
    """Simulate batch ``b`` (runs of one controller, time step and tolerance) into ``log``; its
    metrics. Continuous batching: the kernel keeps its lanes full from the batch's queue and
    hands over each run as it completes (logged at once; see BatchSink.complete). One kernel
    thread (:data:`SIM_THREADS`), whoever runs the batch."""
    robot = PRESETS[config.robot]
    ctrl = controllers.get(group[0].controller)
    dt = group[0].dt
    settings = config.settings(dt, group[0].tolerance)
    polys = [r.polyline for r in group]
    pb = PathBatch.from_polylines(polys)
    heading = fmath.arctan2(pb.seg_sin[:, 1], pb.seg_cos[:, 1])
    offsets = np.array([r.heading_offset for r in group])
    heading = heading + offsets  # exact for an offset of 0
    start = Pose(pb.xy[:, 0, 0].copy(), pb.xy[:, 0, 1].copy(), heading)
    gains = np.array([r.gains for r in group], dtype=np.float64)
    if settings.t_max is not None:
        t_max = np.full(len(group), float(settings.t_max))
    else:
        t_max = defaults.TIME_FACTOR * pb.length / robot.v_ref + defaults.TIME_SLACK
    infos = [
        _run_info(r, b, lane, ctrl, settings, robot, heading[lane], t_max[lane])
        for lane, r in enumerate(group)
    ]
    sink = log.begin_batch(b, infos, controller=ctrl.name, dt=dt, kernel_legs=KERNEL_LEGS)
    # the rows feed the trace, the poses and the legs' |T| histograms (always logged)
    feed = _Feed(sink, progress, runs_before, steps_before)
    lanes = kernel.FUSED_LANES if compiled_law(ctrl) is not None else kernel.BATCHED_LANES
    result = simulate(
        polys,
        ctrl,
        gains,
        robot=robot,
        settings=settings,
        start=start,
        trace=feed,
        lanes=lanes,
        threads=SIM_THREADS,
        on_complete=feed.complete,
        legs=feed.legs if KERNEL_LEGS else False,
        robot_model=group[0].robot_model,
        noise_ids=[r.run for r in group],  # a run's noise is its own, whatever its batch
    )
    log.end_batch(sink, result.run, dt=dt)
    return result.run


def _open_log(
    config: SweepConfig, path: str, metadata: dict[str, str], overwrite: bool
) -> SweepLog:
    from wpsim.logs import SweepLog

    return SweepLog(
        path,
        metadata=metadata,
        trace=config.trace,
        pose_rate=config.pose_rate,
        zstd_level=config.zstd_level,
        overwrite_partial=overwrite,
    )


@dataclass(frozen=True, slots=True)
class ShardTask:
    """One task of a sharded sweep: batch ``index`` (its runs) into shard ``index`` of the
    shard directory ``directory`` (absolute; every worker must see it at this path), whose
    manifest carries ``token``."""

    index: int
    runs: tuple[RunSpec, ...]
    config: SweepConfig
    metadata: dict[str, str]
    directory: str
    token: str


@dataclass(frozen=True, slots=True)
class ShardDone:
    """A shard written by :func:`run_shard`: its task, file name (in the directory), runs,
    robot-steps, runs that arrived, bytes, wall seconds and CPU seconds of the process that
    wrote it (every thread: simulation, framing, compression)."""

    index: int
    file: str
    runs: int
    robot_steps: int
    arrived: int
    bytes: int
    seconds: float
    cpu_seconds: float = 0.0


def run_shard(
    task: ShardTask,
    progress: Progress | None = None,
    done_before: int = 0,
    steps_before: int = 0,
) -> ShardDone:
    """Simulate one task's batch into its shard (the function a Dask worker runs).

    The shard is written under a name of its own attempt (``shard-<i>.mcap.<attempt>``, as
    ``….partial`` while written, see :class:`wpsim.logs.SweepLog`) and renamed to
    ``shard-<i>.mcap`` once complete, so that a re-run of a task whose worker died never
    writes into the leftover of the attempt that died, and a shard's final name always holds
    a complete file.

    Raises:
        ValueError: the shard directory is not this sweep's on this machine (on a cluster:
            not on a filesystem every worker sees at the same path).
    """
    from wpsim.logs import shards

    t0, cpu0 = time.perf_counter(), time.process_time()
    shards.check_directory(task.directory, task.token)
    attempt = shards.attempt_path(task.directory, task.index)
    md = dict(task.metadata)
    md["shard"] = str(task.index)
    progress = Progress(0, enabled=False) if progress is None else progress
    with _open_log(task.config, attempt, md, overwrite=False) as log:
        metrics = simulate_batch(
            task.config,
            log,
            task.index,
            task.runs,
            progress,
            done_before,
            steps_before,
        )
        written = log.finish()
    final = shards.promote(written, task.directory, task.index)
    return ShardDone(
        index=task.index,
        file=os.path.basename(final),
        runs=len(task.runs),
        robot_steps=int((metrics.steps + 1).sum()),
        arrived=int(metrics.arrived.sum()),
        bytes=os.path.getsize(final),
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - cpu0,
    )


def run_sweep(
    config: SweepConfig,
    out: str | os.PathLike[str],
    *,
    metadata: dict[str, str] | None = None,
    progress: Progress | None = None,
    overwrite_partial: bool = False,
    engine: distributed.Engine | None = None,
) -> SweepResult:
    """Simulate every run of ``config`` and log it to ``out``.

    ``out`` ending in ``.mcap`` is one file, written by this process as ``out.partial`` and
    renamed when complete (see :class:`wpsim.logs.SweepLog`). Any other ``out`` is a shard
    directory (:mod:`wpsim.logs.shards`): one MCAP shard per batch, each written the same way
    by whoever runs its task, and ``manifest.json`` listing the shards completed (rewritten
    atomically). The batches, and so every run's numbers, are the same either way
    (:func:`plan`).

    Args:
        config: the sweep.
        out: the MCAP file, or the shard directory, to write.
        metadata: extra key/values for the log's ``wpsim`` metadata record (e.g. the command
            line); the configuration, wpsim version and git commit are always recorded.
        progress: a progress display (its total is set to the number of runs).
        overwrite_partial: replace a leftover ``out.partial`` (a shard directory: the shards
            of an unfinished sweep in it).
        engine: where to run (:mod:`wpsim.distributed`); None for ``config.engine``. One file
            is always written in this process; a cluster needs a shard directory.

    Raises:
        ValueError: a bad path file or configuration, or a cluster asked for with an ``.mcap``
            output, before anything is simulated; :class:`wpsim.budget.TooLarge` if
            :meth:`SweepConfig.cost` passes a limit and ``config.allow_large`` is False;
            :class:`wpsim.distributed.EngineError` when the cluster cannot run it.
        FileExistsError: ``out.partial`` (or an unfinished sweep in the shard directory)
            exists and ``overwrite_partial`` is False.
    """
    from wpsim.logs import shards

    config.check_cost()  # before any work: refuse what would exhaust the machine
    engine = config.engine if engine is None else engine
    out = os.fspath(out)
    sharded = shards.is_shard_output(out)
    if not sharded and not engine.automatic:
        raise ValueError(
            f"out: {out!r} is one .mcap file, which one process writes; a sweep on "
            f"{engine.describe()} writes one shard per task into a directory: give --out DIR "
            f"(e.g. {os.path.splitext(out)[0]})"
        )
    runs = config.runs()
    groups = plan(config, runs)
    md = provenance(config)
    md.update(metadata or {})
    if progress is None:
        progress = Progress(len(runs), enabled=False)
    progress.total = len(runs)
    if not sharded:
        return _run_one_file(config, out, groups, md, progress, overwrite_partial)
    choice = distributed.sweep_choice(
        engine,
        sharded=True,
        logged=True,  # log format 2: every sweep logs its legs from the rows, on one thread
        in_process_seconds=in_process_seconds(config),
    )
    return _run_sharded(config, out, groups, md, progress, overwrite_partial, choice)


def _run_one_file(
    config: SweepConfig,
    out: str,
    groups: list[list[RunSpec]],
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
) -> SweepResult:
    t0, cpu0 = time.perf_counter(), time.process_time()
    done = steps_total = arrived = 0
    with _open_log(config, out, md, overwrite) as log:
        progress.update(0, 0, force=True)
        for b, group in enumerate(groups):
            metrics = simulate_batch(config, log, b, group, progress, done, steps_total)
            done += len(group)
            steps_total += int((metrics.steps + 1).sum())
            arrived += int(metrics.arrived.sum())
            progress.update(done, steps_total, force=True)
        path = log.finish()
    progress.close()
    return SweepResult(
        path=path,
        runs=done,
        robot_steps=steps_total,
        seconds=time.perf_counter() - t0,
        bytes=os.path.getsize(path),
        arrived=arrived,
        cpu_seconds=time.process_time() - cpu0,
    )


def _run_sharded(
    config: SweepConfig,
    out: str,
    groups: list[list[RunSpec]],
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
    choice: distributed.Choice,
) -> SweepResult:
    from wpsim.logs import shards

    t0 = time.perf_counter()
    directory = os.path.abspath(out)
    n_runs = sum(len(g) for g in groups)
    writer = shards.ManifestWriter.start(
        directory,
        name=config.name,
        shards=len(groups),
        runs=n_runs,
        metadata=md,
        overwrite=overwrite,
    )
    tasks = [
        ShardTask(b, tuple(g), config, md, directory, writer.token) for b, g in enumerate(groups)
    ]
    total = {"runs": 0, "steps": 0, "arrived": 0, "bytes": 0, "cpu": 0.0}

    def record(_i: int, shard: ShardDone) -> None:
        writer.add(shard.index, shard.file, shard.runs, shard.bytes)
        total["runs"] += shard.runs
        total["steps"] += shard.robot_steps
        total["arrived"] += shard.arrived
        total["bytes"] += shard.bytes
        total["cpu"] += shard.cpu_seconds
        progress.update(total["runs"], total["steps"], force=True)

    progress.update(0, 0, force=True)
    if choice.in_process:
        where = "in-process"
        for task in tasks:
            record(
                task.index,
                run_shard(
                    task,
                    progress,
                    int(total["runs"]),
                    int(total["steps"]),
                ),
            )
    else:
        where = choice.engine.describe()
        progress.note(f"starting {where}")
        with distributed.open_client(choice.engine) as client:
            distributed.probe_controllers(client, config.controllers)
            progress.note(f"on {where}")
            distributed.run_tasks(
                client, run_shard, tasks, on_result=record, key=f"wpsim-shard-{writer.token}"
            )
        progress.note("")
    writer.finish()
    progress.close()
    return SweepResult(
        path=directory,
        runs=total["runs"],
        robot_steps=total["steps"],
        seconds=time.perf_counter() - t0,
        bytes=total["bytes"],
        arrived=total["arrived"],
        shards=len(tasks),
        engine=where,
        cpu_seconds=float(total["cpu"]),
    )


def _run_info(
    r: RunSpec,
    batch: int,
    lane: int,
    ctrl: controllers.Controller,
    settings: SimSettings,
    robot: Robot,
    heading: float,
    t_max: float,
) -> dict[str, object]:
    v_ref = robot.v_ref
    wp = r.polyline.waypoints
    return {
        "run": r.run,
        "batch": batch,
        "lane": lane,
        "scenario": r.scenario,
        "path": r.polyline.name,
        "controller": ctrl.name,
        "gain_names": list(ctrl.gain_names),
        "gains": list(r.gains),
        "gain_set": r.gain_set,
        "has_seed": r.seed is not None,
        "seed": 0 if r.seed is None else r.seed,
        "waypoints_x": wp[:, 0],
        "waypoints_y": wp[:, 1],
        "turn_angles": r.polyline.turn_angles,
        "path_length": r.polyline.length,
        "start_x": float(wp[0, 0]),
        "start_y": float(wp[0, 1]),
        "start_heading": float(heading),
        "dt": settings.dt,
        "tolerance": settings.tolerance,
        "t_max": float(t_max),
        "integrator": settings.integrator,
        "corridor": settings.corridor,
        "v_ref": v_ref,
        **robot_fields(robot, r.robot_model.label, r.robot_model),
    }
