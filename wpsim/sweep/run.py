"""Running a sweep: :func:`run_sweep` simulates the batches of its lazy plan
(:class:`wpsim.sweep.plan.Plan`), one :func:`wpsim.sim.simulate` call each
(:func:`simulate_batch`, on the batch's arrays: :mod:`wpsim.sweep.batch`), and logs them with
:class:`wpsim.logs.SweepLog`: into one ``.mcap`` file in this process
(:func:`_run_one_file`), or as one shard per batch into a directory (:func:`run_shard`, the
task of a batch, which expands its own runs from the sweep file and its index), in this process
or on a Dask cluster (:func:`_run_sharded`, :mod:`wpsim.distributed`). Runs, numbers and tables
are the same bit for bit whichever way."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wpsim import controllers, distributed
from wpsim.controllers import compiled_law
from wpsim.errors import Pose
from wpsim.kernel import engine as kernel
from wpsim.metrics import RunMetrics
from wpsim.paths import PathBatch
from wpsim.progress import Progress
from wpsim.sim import LegHandover, simulate
from wpsim.sweep.batch import Batch, expand
from wpsim.sweep.config import SweepConfig
from wpsim.sweep.plan import SIM_THREADS, Plan, in_process_seconds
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


class _Counts:
    """Runs and robot-steps done so far, from any thread, for the progress display."""

    def __init__(self, progress: Progress, runs: int = 0, steps: int = 0) -> None:
        self._p = progress
        self._lock = threading.Lock()
        self.runs = runs
        self.steps = steps

    def add(self, runs: int, steps: int) -> None:
        with self._lock:
            self.runs += runs
            self.steps += steps
            self._p.update(self.runs, self.steps)


class _Feed:
    """Streams one batch to its log and to the progress display: the trace rows to the log's
    sink and every run that completes, with its per-leg sums, to the log at once (its metrics
    message: crash safety) and to the progress counts. Fits :func:`wpsim.sim.simulate`'s
    ``trace=`` block-sink protocol (``record_rows``, ``trace_fields``), its ``legs`` and its
    ``on_complete``."""

    def __init__(self, sink: BatchSink, counts: _Counts) -> None:
        self._sink = sink
        self._counts = counts
        self.trace_fields = sink.trace_fields
        self.trace_rows = sink.trace_rows
        self._legs: LegHandover | None = None

    def record_rows(self, run: np.ndarray, step: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        self._sink.record_rows(run, step, fields)

    def legs(self, handover: LegHandover) -> None:
        self._legs = handover

    def complete(self, index: np.ndarray, metrics: RunMetrics) -> None:
        legs, self._legs = self._legs, None
        self._sink.complete(index, metrics, legs)
        self._counts.add(len(index), int((metrics.steps + 1).sum()))


@dataclass(frozen=True, slots=True, eq=False)
class _Prepared:
    """A batch ready to simulate: its arrays, the simulator's input and its log sink."""

    batch: Batch
    paths: PathBatch
    start: Pose
    sink: BatchSink


def _prepare(config: SweepConfig, log: SweepLog, plan: Plan, b: int) -> _Prepared:
    """Expand batch ``b`` of ``plan`` (:func:`wpsim.sweep.batch.expand`) and begin it in
    ``log`` (its runs' RunInfo messages, written after every batch begun before)."""
    robot = config.robot
    batch = expand(config, plan, plan.shard(b))
    ctrl = controllers.get(batch.controller)
    paths = batch.paths.path_batch()
    start = batch.start(paths)
    table = batch.run_table(paths, start, robot, batch.t_max(paths, robot))
    sink = log.begin_batch(b, table, controller=ctrl.name, dt=batch.dt, kernel_legs=KERNEL_LEGS)
    return _Prepared(batch, paths, start, sink)


def _simulate(
    config: SweepConfig, log: SweepLog, ready: _Prepared, counts: _Counts, *, wait: bool = True
) -> RunMetrics:
    """Simulate a prepared batch into its sink and end it in ``log``; its metrics. Continuous
    batching: the kernel keeps its lanes full from the batch's queue and hands over each run
    as it completes, with its per-leg sums (logged at once; see BatchSink.complete). One
    kernel thread (:data:`SIM_THREADS`), whoever runs the batch."""
    batch, sink = ready.batch, ready.sink
    ctrl = controllers.get(batch.controller)
    # the rows feed the trace, the poses and the legs' |T| histograms (always logged)
    feed = _Feed(sink, counts)
    lanes = kernel.FUSED_LANES if compiled_law(ctrl) is not None else kernel.BATCHED_LANES
    result = simulate(
        ready.paths,
        ctrl,
        batch.gains,
        robot=config.robot,
        settings=batch.settings,
        start=ready.start,
        path_index=batch.path,
        trace=feed,
        lanes=lanes,
        threads=SIM_THREADS,
        on_complete=feed.complete,
        legs=feed.legs if KERNEL_LEGS else False,
        robot_model=batch.model,
        noise_ids=batch.noise,  # a run's noise is its own (or common), whatever its batch
    )
    log.end_batch(sink, result.run, dt=batch.dt, wait=wait)
    return result.run


def simulate_batch(
    config: SweepConfig,
    log: SweepLog,
    plan: Plan,
    b: int,
    progress: Progress,
    runs_before: int,
    steps_before: int,
) -> RunMetrics:
    """Simulate batch ``b`` of ``plan`` (runs of one controller, time step and tolerance) into
    ``log``; its metrics. The batch's runs are expanded from its shard as arrays
    (:func:`wpsim.sweep.batch.expand`)."""
    ready = _prepare(config, log, plan, b)
    return _simulate(config, log, ready, _Counts(progress, runs_before, steps_before))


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
    """One task of a sharded sweep: batch ``index`` of the sweep ``config`` into shard
    ``index`` of the shard directory ``directory`` (absolute; every worker must see it at this
    path), whose manifest carries ``token``. The task carries no runs: the worker expands
    them from the sweep and the index (:class:`wpsim.sweep.plan.Plan`)."""

    index: int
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
        ready = _prepare(task.config, log, _plan_of(task.config), task.index)
        metrics = _simulate(task.config, log, ready, _Counts(progress, done_before, steps_before))
        written = log.finish()
    final = shards.promote(written, task.directory, task.index)
    return ShardDone(
        index=task.index,
        file=os.path.basename(final),
        runs=len(metrics),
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
    plan = _plan_of(config)
    md = provenance(config)
    md.update(metadata or {})
    if progress is None:
        progress = Progress(plan.n_runs, enabled=False)
    progress.total = plan.n_runs
    if not sharded:
        return _run_one_file(config, out, plan, md, progress, overwrite_partial)
    choice = distributed.sweep_choice(
        engine,
        sharded=True,
        logged=True,  # since log format 2: every sweep logs its legs from the rows, on one thread
        in_process_seconds=in_process_seconds(config),
    )
    return _run_sharded(config, out, plan, md, progress, overwrite_partial, choice)


#: The lazy plan of the last sweep configuration seen by this process (a worker runs many
#: tasks of one sweep: the plan's groups and fixed polylines are made once).
_PLANS: dict[int, tuple[SweepConfig, Plan]] = {}


def _plan_of(config: SweepConfig) -> Plan:
    """``Plan(config)``, kept for the next task of the same sweep."""
    held = _PLANS.get(0)
    if held is not None and held[0] == config:
        return held[1]
    plan = Plan(config)
    _PLANS[0] = (config, plan)
    return plan


def _run_one_file(
    config: SweepConfig,
    out: str,
    plan: Plan,
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
) -> SweepResult:
    t0, cpu0 = time.perf_counter(), time.process_time()
    counts = _Counts(progress)
    results: list[RunMetrics] = []
    with _open_log(config, out, md, overwrite) as log:
        progress.update(0, 0, force=True)
        parallel = min(batches_at_once(config), plan.n_shards)
        if parallel <= 1:
            for b in range(plan.n_shards):
                results.append(_simulate(config, log, _prepare(config, log, plan, b), counts))
        else:
            results = _in_parallel(config, log, plan, counts, parallel)
        path = log.finish()
    progress.update(counts.runs, counts.steps, force=True)
    progress.close()
    return SweepResult(
        path=path,
        runs=sum(len(m) for m in results),
        robot_steps=sum(int((m.steps + 1).sum()) for m in results),
        seconds=time.perf_counter() - t0,
        bytes=os.path.getsize(path),
        arrived=sum(int(m.arrived.sum()) for m in results),
        cpu_seconds=time.process_time() - cpu0,
    )


def batches_at_once(config: SweepConfig) -> int:
    """Batches a sweep to one file simulates at once in this process: one per core (each on one
    kernel thread; the log writes them in order, the same file), with :data:`PARALLEL`."""
    return distributed.cores() if PARALLEL else 1


#: Simulate a one-file sweep's batches on every core at once (False: one after the other).
PARALLEL = True


def _in_parallel(
    config: SweepConfig, log: SweepLog, plan: Plan, counts: _Counts, threads: int
) -> list[RunMetrics]:
    """Every batch of ``plan``, ``threads`` at once: each thread takes the next batch (begun in
    the log in batch order), simulates it and ends it without waiting for the file; the log
    writes the batches in order (:class:`wpsim.logs.SweepLog`)."""
    order = threading.Lock()
    state = {"next": 0}
    results: dict[int, RunMetrics] = {}
    errors: list[BaseException] = []

    def work() -> None:
        try:
            while not errors:
                with order:
                    b = state["next"]
                    if b >= plan.n_shards:
                        return
                    state["next"] = b + 1
                    ready = _prepare(config, log, plan, b)
                results[b] = _simulate(config, log, ready, counts, wait=False)
        except BaseException as exc:  # re-raised by the calling thread
            errors.append(exc)
            log._abandon()

    pool = [threading.Thread(target=work, name=f"wpsim-sweep-{i}") for i in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    if errors:
        raise errors[0]
    return [results[b] for b in range(plan.n_shards)]


def _run_sharded(
    config: SweepConfig,
    out: str,
    plan: Plan,
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
    choice: distributed.Choice,
) -> SweepResult:
    from wpsim.logs import shards

    t0 = time.perf_counter()
    directory = os.path.abspath(out)
    writer = shards.ManifestWriter.start(
        directory,
        name=config.name,
        shards=plan.n_shards,
        runs=plan.n_runs,
        metadata=md,
        overwrite=overwrite,
    )
    tasks = _Tasks(plan.n_shards, config, md, directory, writer.token)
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


class _Tasks(Sequence[ShardTask]):
    """The tasks of a sharded sweep, one per batch, made when asked for (the client holds the
    sweep and the count, never a list of runs or of tasks)."""

    def __init__(
        self, n: int, config: SweepConfig, md: dict[str, str], directory: str, token: str
    ) -> None:
        self._n = n
        self._args = (config, md, directory, token)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> ShardTask:  # type: ignore[override]
        if not 0 <= i < self._n:
            raise IndexError(i)
        return ShardTask(i, *self._args)

    def __iter__(self) -> Iterator[ShardTask]:
        return (ShardTask(i, *self._args) for i in range(self._n))
