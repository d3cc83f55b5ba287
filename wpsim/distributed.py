"""The engine for everything that fans out: :mod:`dask.distributed`.

Sweeps (one task per batch of the run queue, each writing one MCAP shard), the objective
evaluations of tunings (the swarm's candidates split across the workers at every iteration) and
the main job's independent steps all run on the one engine chosen here, by the same three
choices, given as flags (``wpsim sweep|tune|reproduce``), file keys (``workers``,
``scheduler``) or :class:`Engine` in the Python API:

- nothing given (``Engine()``): every core of this machine, the way that measures fastest for
  the job (:func:`sweep_choice`): in this process, or a ``LocalCluster`` of one worker process
  per core;
- ``workers = N`` (``--workers N``): a ``LocalCluster`` of N worker processes, one task
  thread each (a sweep task's simulation runs on 1 kernel thread, as in-process:
  :data:`wpsim.sweep.SIM_THREADS`, one kernel clock for the log's time line);
- ``scheduler = ADDRESS`` (``--scheduler tcp://host:8786``): an existing Dask cluster (started
  by hand with ``dask scheduler`` / ``dask worker``, by dask-jobqueue on SLURM or PBS, or by
  dask-kubernetes). Its workers need wpsim (and any ``module:Class`` controller) installed, and
  sweep shards go to a directory they all see at the same path (a shared filesystem).

Faults. A worker process that dies mid-task has its task re-run elsewhere by the scheduler
(after :data:`ALLOWED_FAILURES` deaths of the same task the job stops with an error). Nothing
hangs: an unreachable scheduler fails after :data:`CONNECT_TIMEOUT`, a cluster without workers
after :data:`WORKER_TIMEOUT`, and a worker that cannot import a controller fails the probe
(:func:`probe_controllers`) before any task is sent; each is one :class:`EngineError` line.

Measured costs (``bench/bench_distributed.py``, this project's 2-core VM under a load average
of 2-8 from other jobs, log format 1): a task costs 4.7-5.3 ms of Dask overhead
(:data:`TASK_OVERHEAD_S`) and a shard 3.4-3.5 ms of file work, so sweep tasks are sized to ~2 s
of work (:data:`wpsim.sweep.TASK_SECONDS`): 0.4 % overhead. Starting a 2-worker
``LocalCluster``, importing wpsim and loading the compiled kernel in its workers adds ~5 s to a
sweep (:data:`LOCAL_CLUSTER_START_S`). A worker's CPU per logged run is the same with 1 or 2
workers (2.0-2.4 ms, within 5 %): a second worker costs the first nothing. With log format 2,
under a load average of 4.5-11: 11-19 ms of wall time and 5.8-8.5 ms of the client's and
scheduler's CPU per task, 17-18 ms per shard, 1.5-1.8 % of a 2 s task; CPU per run 2.2-2.6 ms
on 1 and on 2 workers; a LocalCluster started and warmed in 8-15 s.

Experiments layer: it imports nothing from the report or the command line.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from distributed import Client

__all__ = [
    "ALLOWED_FAILURES",
    "CONNECT_TIMEOUT",
    "TASK_OVERHEAD_S",
    "WORKER_TIMEOUT",
    "Engine",
    "EngineError",
    "cores",
    "open_client",
    "parse_scheduler",
    "parse_workers",
    "pin_workers",
    "probe_controllers",
    "run_tasks",
    "sweep_choice",
]

#: Seconds to reach a scheduler (``--scheduler``) before giving up.
CONNECT_TIMEOUT = 10.0
#: Seconds to wait for a first worker (or for one to come back when all are gone).
WORKER_TIMEOUT = 60.0
#: Deaths of workers running the same task before the job stops (Dask's ``allowed-failures``).
ALLOWED_FAILURES = 3
#: Dask's overhead per task, s (``bench/bench_distributed.py``: 4.7-5.3 ms on the 2-core VM,
#: where client, scheduler and workers share the cores; rounded up).
TASK_OVERHEAD_S = 0.006
#: What a LocalCluster adds to a sweep, s: start 2 worker processes, import wpsim, load the
#: compiled kernel, probe the controllers (measured: the same sweep of 3 624 logged runs took
#: 5.0-5.2 s longer from a fresh cluster than on a warm one when the VM's load was steady).
LOCAL_CLUSTER_START_S = 6.0

T = TypeVar("T")
R = TypeVar("R")


class EngineError(ValueError):
    """The engine cannot run the job: an unreachable scheduler, no workers, a worker that lacks
    a module, a task that keeps killing workers. One line, naming the cause and the fix."""


def cores() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def parse_workers(value: object) -> int:
    """A ``workers`` key: a whole number >= 1."""
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ValueError(f"expected a whole number of worker processes >= 1, got {value!r}")
    try:
        n = int(value)
    except ValueError:
        raise ValueError(
            f"expected a whole number of worker processes >= 1, got {value!r}"
        ) from None
    if n < 1:
        raise ValueError(f"expected a whole number of worker processes >= 1, got {n}")
    return n


def parse_scheduler(value: object) -> str:
    """A ``scheduler`` key: the address of a Dask scheduler (``tcp://host:8786``,
    ``host:8786``)."""
    if not isinstance(value, str) or not value.strip() or any(c.isspace() for c in value.strip()):
        raise ValueError(f"expected a Dask scheduler address like tcp://host:8786, got {value!r}")
    return value.strip()


@dataclass(frozen=True, slots=True)
class Engine:
    """Where work that fans out runs (module docstring).

    Attributes:
        workers: a LocalCluster of this many worker processes; None: not asked for.
        scheduler: the address of an existing Dask scheduler; None: not asked for.

    Give at most one; ``Engine()`` lets the job choose (in-process or a LocalCluster of one
    worker per core, whichever measures fastest for it).
    """

    workers: int | None = None
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.workers is not None and self.scheduler is not None:
            raise ValueError(
                "workers and scheduler: give one or the other (a local cluster of N worker "
                "processes, or the address of an existing cluster)"
            )
        if self.workers is not None:
            object.__setattr__(self, "workers", parse_workers(self.workers))
        if self.scheduler is not None:
            object.__setattr__(self, "scheduler", parse_scheduler(self.scheduler))

    @property
    def automatic(self) -> bool:
        """Nothing was asked for: the job chooses."""
        return self.workers is None and self.scheduler is None

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"the Dask cluster at {self.scheduler}"
        if self.workers is not None:
            return f"a local Dask cluster of {self.workers} worker process(es)"
        return "this machine (automatic)"


def _quiet_dask() -> None:
    """Dask's own loggers say only what is wrong (a killed worker is expected in a fault)."""
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)


@contextlib.contextmanager
def open_client(
    engine: Engine,
    *,
    n_workers: int | None = None,
    processes: bool = True,
    threads_per_worker: int = 1,
) -> Iterator[Client]:
    """A :class:`distributed.Client` for ``engine``, closed (and its LocalCluster shut down) on
    exit.

    Args:
        engine: ``scheduler`` connects to that cluster (and waits for a first worker);
            otherwise a LocalCluster of ``engine.workers`` (else ``n_workers``, else one per
            core) worker processes of ``threads_per_worker`` threads each (``processes=False``:
            threads of this process, for work that only waits on subprocesses).

    Raises:
        EngineError: the scheduler cannot be reached within :data:`CONNECT_TIMEOUT` or has no
            worker within :data:`WORKER_TIMEOUT`; a LocalCluster fails to start.
    """
    import dask
    from distributed import Client

    _quiet_dask()
    settings = {
        "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
        "distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT:g}s",
        "distributed.admin.large-graph-warning-threshold": "1GB",
    }
    with dask.config.set(settings), contextlib.ExitStack() as stack:
        if engine.scheduler is not None:
            address = engine.scheduler
            try:
                client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise EngineError(
                    f"cannot reach the Dask scheduler at {address} within "
                    f"{CONNECT_TIMEOUT:g} s ({type(exc).__name__}: {_first_line(exc)}); is "
                    "`dask scheduler` running there, and is the address right?"
                ) from None
            stack.callback(client.close)
            try:
                client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
            except (TimeoutError, OSError):
                raise EngineError(
                    f"the Dask scheduler at {address} has no worker after {WORKER_TIMEOUT:g} s: "
                    f"start some (`dask worker {address}`)"
                ) from None
        else:
            n = engine.workers or n_workers or cores()
            try:
                cluster = local_cluster(
                    n, processes=processes, threads_per_worker=threads_per_worker
                )
            except Exception as exc:
                raise EngineError(
                    f"could not start a local Dask cluster of {n} worker(s): {_first_line(exc)}"
                ) from None
            stack.callback(cluster.close)
            client = Client(cluster, set_as_default=False)
            stack.callback(client.close)
        yield client


#: Environment of local worker processes: Dask's defaults but for ``MALLOC_TRIM_THRESHOLD_``,
#: which (set to 64 KiB by Dask, turning off glibc's adaptive mmap threshold) made a logged
#: sweep cost 12 % more CPU per run (1.92 s against 2.14-2.19 s for 906 runs, min of 4, 2-core
#: VM): every trace buffer went back to the OS and came back zeroed.
WORKER_ENVIRON = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}

#: Dask settings of wpsim's own LocalClusters that keep the scheduler, the nannies and the
#: workers from waking up every few milliseconds while the workers simulate: no statistical
#: profiler (a sample of every thread's stack each 10 ms; the dashboard's Profile page stays
#: empty, ``python -m bench.profile_sweep`` or py-spy profile a sweep instead), the event
#: loop's health check each second instead of each 20 ms, the memory limits checked each second
#: instead of each 100 ms, the dashboard's system plots each 2 s instead of 0.5 s. Measured on
#: the 2-core VM (Zen 5): an idle 2-worker cluster used 7-8 % of a core with Dask's defaults
#: (the client's process 2.4-3.4 %, each worker 1.9-2.9 %) and 0.8-0.9 % with these; the
#: 2-worker sweep of ``bench/bench_distributed.py`` took 4.57 s against 4.79 s (medians of 8,
#: alternating clusters), 0.81 against 0.83 ms of worker CPU per run. A cluster given by
#: address (``scheduler``) keeps its own settings.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


def local_cluster(n_workers: int, *, processes: bool = True, threads_per_worker: int = 1) -> Any:
    """A :class:`distributed.LocalCluster` as wpsim runs it: ``n_workers`` workers of
    ``threads_per_worker`` threads (processes, or threads of this one), the dashboard on a free
    port, Dask's logs silent, :data:`WORKER_ENVIRON`, :data:`ALLOWED_FAILURES`, and worker
    processes pinned to a core each when there are as many of them as cores
    (:func:`pin_workers`), and Dask's periodic work slowed (:data:`QUIET_CLUSTER`)."""
    import dask
    from distributed import LocalCluster

    _quiet_dask()
    settings = {
        **QUIET_CLUSTER,
        "distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON),
        "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
    }
    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=threads_per_worker,
            processes=processes,
            dashboard_address=":0",  # a free port: several clusters may run at once
            silence_logs=logging.CRITICAL,
        )
    if processes:
        try:
            pin_workers(cluster)
        except BaseException:
            cluster.close()
            raise
    return cluster


def _pin_process(core: int) -> int:
    """(In a worker process.) Every thread of this process on ``core`` alone; threads started
    later (a task's simulation and log threads) inherit it."""
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError):  # a thread that has just ended
            os.sched_setaffinity(int(tid), {core})
    return core


def pin_workers(cluster: Any) -> dict[str, int]:
    """Pin the worker processes of a LocalCluster to one core each (in address order), when
    there are exactly as many workers as cores this process may use (Linux; else
    nothing is pinned: with fewer workers, a worker's log threads use the cores left over, and
    one worker pinned on 2 cores took 7.2 s against 4.8 s unpinned). Returns {address: core}.

    Why: a logged sweep's threads (the kernel's, the log's, zstd's) cost more CPU per run when
    they move between the cores than when they stay on one (the same in-process sweep: 0.63 ms
    per run pinned to one core, 0.73 on two). ``bench/bench_distributed.py``'s 2-worker sweep
    (10 704 runs in 12 shards, full trace; the 2-core VM, Zen 5): 0.64-0.68 ms of worker CPU
    per run pinned against 0.70-0.74 unpinned, and 1.58-1.89 times the sweep pinned to one core
    (12 runs, median 1.77) against 1.57-1.65 (5 runs). A worker that its nanny restarts after a
    crash runs unpinned."""
    from distributed import Client

    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        return {}
    usable = sorted(os.sched_getaffinity(0))
    with Client(cluster, set_as_default=False) as client:
        workers = client.scheduler_info(n_workers=-1)["workers"]
        if len(workers) != len(usable):
            return {}
        pinned = zip(sorted(workers), usable, strict=True)
        return {a: client.run(_pin_process, core, workers=[a])[a] for a, core in pinned}


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def worker_count(client: Client) -> int:
    """Workers connected to the scheduler now."""
    return len(client.scheduler_info(n_workers=-1)["workers"])


def _probe(names: Sequence[str]) -> str | None:
    """On a worker: import every controller of ``names``; the first problem, or None."""
    from wpsim import controllers

    for name in names:
        try:
            controllers.get(name)
        except Exception as exc:  # a missing module, a bad class: reported by the client
            return f"controller {name!r}: {_first_line(exc)}"
    return None


def probe_controllers(client: Client, names: Sequence[str]) -> None:
    """Check that every worker can import wpsim and the controllers ``names`` before any task
    is sent (a worker without the user's ``module:Class`` would fail every task).

    Raises:
        EngineError: naming the worker and the problem (and how to fix it).
    """
    try:
        found = client.run(_probe, list(names), wait=True, on_error="return")
    except Exception as exc:
        raise EngineError(f"could not probe the Dask workers: {_first_line(exc)}") from None
    for address, problem in sorted(found.items()):
        if isinstance(problem, BaseException):
            problem = f"{type(problem).__name__}: {_first_line(problem)}"
            hint = "install wpsim on every worker"
        else:
            hint = "install the controller's module on every worker (or put it on PYTHONPATH)"
        if problem:
            raise EngineError(f"Dask worker {address} cannot run the job: {problem}; {hint}")


def run_tasks(
    client: Client,
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    on_result: Callable[[int, R], None] | None = None,
    key: str = "wpsim-task",
    priorities: Sequence[int] | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` on the cluster; ``on_result(i, result)`` is called in
    this thread as each task ends (in completion order). Results come back in item order.

    A task whose worker dies is re-run elsewhere by the scheduler; one that kills
    :data:`ALLOWED_FAILURES` workers stops the job. If every worker is gone for longer than
    :data:`WORKER_TIMEOUT`, the job stops instead of waiting for ever.

    Raises:
        EngineError: a task killed too many workers, or no worker was left.
        Exception: the exception a task raised (a bug, or a problem the task found), as is.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    futures = []
    for i, item in enumerate(items):
        priority = 0 if priorities is None else priorities[i]
        futures.append(
            client.submit(fn, item, key=f"{key}-{i}", pure=False, retries=0, priority=priority)
        )
    index = {f.key: i for i, f in enumerate(futures)}
    results: list[Any] = [None] * len(futures)
    left = len(futures)
    ready = as_completed(futures, loop=client.loop, raise_errors=False)
    no_workers_since: float | None = None
    checked = time.monotonic()
    try:
        while left:
            batch = ready.next_batch(block=False)
            if not batch:
                time.sleep(0.02)
                now = time.monotonic()
                if now - checked >= 1.0:  # no worker at all for too long: stop, do not hang
                    checked = now
                    if worker_count(client) == 0:
                        no_workers_since = no_workers_since or now
                        if now - no_workers_since > WORKER_TIMEOUT:
                            raise EngineError(
                                f"no Dask worker left for {WORKER_TIMEOUT:g} s with {left} "
                                "task(s) to run; stopped"
                            )
                    else:
                        no_workers_since = None
                continue
            for f in sorted(batch, key=lambda f: index[f.key]):
                i = index[f.key]
                try:
                    results[i] = f.result()
                except KilledWorker:
                    raise EngineError(
                        f"task {i} of {len(futures)} killed {ALLOWED_FAILURES} Dask workers in a "
                        "row (out of memory? see the workers' logs); stopped"
                    ) from None
                left -= 1
                f.release()
                if on_result is not None:
                    on_result(i, results[i])
    finally:
        if left:
            client.cancel(futures, force=True)
    return results


# --------------------------------------------------------------------------- choosing


@dataclass(frozen=True, slots=True)
class Choice:
    """How a job runs: ``in_process`` (this process, the simulator's threads) or on a cluster
    (``engine``: the one asked for, or a LocalCluster of one worker per core), and why."""

    in_process: bool
    engine: Engine
    reason: str


#: Share of a logged sweep's in-process wall time that a warm LocalCluster of one worker per
#: core saves on 2 cores: median of 24 measurements (3 624 logged runs, load average 4-8 from
#: other jobs) of warm 2-worker / in-process wall time = 0.68 (log format 1, the in-process
#: sweep then on 2 simulator threads; with format 2 both run 1 kernel thread, so the share saved
#: is larger: this is a lower bound).
CLUSTER_GAIN = 0.3


def sweep_choice(
    engine: Engine,
    *,
    sharded: bool,
    logged: bool,
    in_process_seconds: float,
    n_cores: int | None = None,
) -> Choice:
    """How a sweep runs (module docstring).

    ``Engine()`` (automatic): one ``.mcap`` file is written by one process, so in-process; a
    shard directory goes to a LocalCluster of one worker per core when the sweep is logged
    (trace or poses: in-process, the logging runs on one thread, on a cluster on every worker)
    and the share :data:`CLUSTER_GAIN` of its estimated in-process time
    (:func:`wpsim.sweep.in_process_seconds`) exceeds what starting the cluster costs
    (:data:`LOCAL_CLUSTER_START_S`): from ~20 s of work. Otherwise in-process, where the
    simulation already runs on every core (the simulator's threads).
    """
    if not engine.automatic:
        return Choice(False, engine, f"asked for: {engine.describe()}")
    if not sharded:
        return Choice(True, engine, "one .mcap file is written by one process")
    n = n_cores or cores()
    if n < 2:
        return Choice(True, engine, "one core: nothing to share")
    if not logged:
        return Choice(True, engine, "no trace or poses: the simulator's threads use every core")
    saved = in_process_seconds * CLUSTER_GAIN
    if saved > LOCAL_CLUSTER_START_S:
        return Choice(
            False,
            Engine(workers=n),
            f"~{in_process_seconds:.0f} s in-process: {n} workers save ~{saved:.0f} s, more than "
            f"the {LOCAL_CLUSTER_START_S:g} s a local cluster takes to start",
        )
    return Choice(
        True,
        engine,
        f"~{in_process_seconds:.1f} s in-process: a local cluster's start "
        f"({LOCAL_CLUSTER_START_S:g} s) costs more than it saves",
    )


def split(n: int, parts: int) -> list[slice]:
    """``parts`` contiguous slices covering ``range(n)``, sizes differing by at most one
    (empty slices left out)."""
    parts = max(1, min(parts, n))
    bounds = [round(i * n / parts) for i in range(parts + 1)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds) if b > a]
