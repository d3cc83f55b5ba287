"""Sweeps on Dask: scaling from 1 to 2 workers, the cost of a task, and what 10^6 runs would take.

The workload is a logged sweep (:func:`wpsim.sweep.run_sweep` into a shard directory): random
sharp-turn polylines (``random-sharp.toml``'s distribution, seeds 0 … S−1), the new controller
at the paper's gains, full trace and 10 Hz poses, cut into batches of ~2 s of work each
(:data:`wpsim.sweep.TASK_SECONDS`; here :data:`TASKS` tasks). It runs on warm LocalClusters of 1
and of 2 worker processes (one thread each; started, wpsim imported and the kernel loaded before
any timing), alternately, :data:`REPEATS` times each; the minimum wall time of each counts (the
machine is shared with other jobs: its load average is recorded before and after).

Benchmarks and their ``extra_info``:

- ``test_sweep_two_workers_against_one``: ``speedup`` = wall time on 1 worker / on 2, and
  ``speedup_vs_pinned`` = the same sweep in-process pinned to one core / on 2 workers (the
  target of issue 23: at least 1.8 on 2 idle cores; recorded as ``target_met``, never
  asserted: a benchmark fails only when its result is wrong),
  ``robot_steps_per_s_1w`` / ``_2w``, ``cpu_ms_per_run_1w`` / ``_2w`` (the workers' CPU per
  run: equal when the second worker costs the first nothing), the tasks, the load;
  also ``in_process_s`` (the same sweep to one .mcap file in-process, the simulator's threads)
  and ``local_cluster_start_s`` (a 2-worker LocalCluster started and warmed), the figures
  behind the automatic choice (:func:`wpsim.distributed.sweep_choice`).
- ``test_task_overhead``: ``task_overhead_ms``: wall time per task of :data:`NOOP_TASKS` empty
  tasks through :func:`wpsim.distributed.run_tasks` on the 2-worker cluster (what the
  scheduler, the transfers and the result handling cost a task), ``scheduler_cpu_ms`` (the
  CPU this process, client and scheduler, spent per task), ``round_trip_ms`` (one task
  at a time) and ``shard_fixed_ms`` (a one-run shard written: file, schemas, metadata, fsync
  and renames); ``overhead_share`` = (overhead + shard) / :data:`wpsim.sweep.TASK_SECONDS`.
- ``test_million_run_estimate``: a paper estimate, from the figures above, of a sweep of 10^6
  runs (random sharp-turn polylines, logged as here) on 100 workers: the work, the tasks, the
  time the scheduler spends on them (``scheduler_bound``: more than the compute time), the
  client's planning measured at 10^6 and 10^8 runs (``client_plan_s_1e+06``, ``_1e+08``: the
  lazy plan and every task made and pickled; ``client_bound``), the wall time modelled on 10,
  100 and 1 000 workers (``wall_s_<W>w``), the bytes to write and the write rate that keeps
  up.

Under ``--benchmark-disable`` (the normal test run) each runs once, untimed, on a tiny sweep.
``nox -s bench -- -k distributed`` runs them alone.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any

import pytest

from wpsim import distributed
from wpsim.logs import open_log
from wpsim.sweep import (
    TASK_SECONDS,
    SweepConfig,
    run_shard,
    run_sweep,
    task_size,
)

#: Tasks of the timed sweep (so that 2 workers end within a task of each other).
TASKS = 12
#: Timed sweeps per cluster size (alternating 1 and 2 workers).
REPEATS = 2
#: Empty tasks of the overhead measurement.
NOOP_TASKS = 2000
#: The paper estimate's sweep.
MILLION = 1_000_000
ESTIMATE_WORKERS = 100


def _config(tasks: int) -> SweepConfig:
    """Random sharp-turn polylines, the new controller, trace and poses: ``tasks`` batches."""
    probe = SweepConfig(
        name="bench-dist", scenarios=("random",), seeds=range(1000), controllers=("new",)
    )
    per = task_size(probe)
    return dataclasses.replace(probe, seeds=range(per * tasks))


def _tiny() -> SweepConfig:
    return SweepConfig(
        name="bench-dist",
        scenarios=("random",),
        seeds=range(6),
        controllers=("new",),
        batch_size=2,
        t_max=8.0,
    )


def _noop(x: int) -> int:
    return x


def _warm(client: Any) -> None:
    """Import wpsim and load the compiled kernel in every worker (not timed)."""
    cfg = _tiny()
    from wpsim import controllers
    from wpsim.sim import simulate

    def warm() -> int:
        simulate(cfg.polylines()[0][1], controllers.get("new"), threads=1)
        return 0

    client.run(warm)


@pytest.fixture(scope="module")
def timed(request: pytest.FixtureRequest) -> bool:
    """Whether benchmarks are timed: as pytest-benchmark decides it, --benchmark-enable
    overriding the --benchmark-disable of pyproject.toml's addopts (what bench.track run
    passes)."""
    get = request.config.getoption
    return not (
        get("benchmark_disable", default=False) and not get("benchmark_enable", default=False)
    )


@pytest.fixture(scope="module")
def clusters(timed: bool) -> Any:
    """Warm LocalClusters of 1 and 2 worker processes, and how long the 2-worker one took to
    start and warm."""
    from distributed import Client

    made = {}
    start_s = math.nan
    for n in (1, 2):
        t0 = time.perf_counter()
        cluster = distributed.local_cluster(n)
        client = Client(cluster, set_as_default=False)
        _warm(client)
        if n == 2:
            start_s = time.perf_counter() - t0
        made[n] = (cluster, client)
    yield {"clusters": made, "start_s": start_s}
    for cluster, client in made.values():
        client.close()
        cluster.close()


FIGURES: dict[str, float] = {}


def _sweep_on(cfg: SweepConfig, client: Any, out: Path) -> Any:
    address = client.scheduler.address
    return run_sweep(cfg, out, engine=distributed.Engine(scheduler=address), overwrite_partial=True)


def test_sweep_two_workers_against_one(benchmark, clusters, timed: bool, tmp_path: Path) -> None:
    benchmark.group = "distributed"
    cfg = _config(TASKS) if timed else _tiny()
    c1 = clusters["clusters"][1][1]
    c2 = clusters["clusters"][2][1]
    load_before = os.getloadavg()
    times: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    results: dict[int, Any] = {}
    for _ in range(REPEATS if timed else 1):
        for n, client in ((1, c1), (2, c2)):
            out = tmp_path / f"w{n}"
            r = _sweep_on(cfg, client, out)
            times[n].append(r.seconds)
            cpus[n].append(r.cpu_seconds)
            results[n] = r
    load_after = os.getloadavg()
    t1, t2 = min(times[1]), min(times[2])
    r1, r2 = results[1], results[2]
    assert r1.runs == r2.runs == cfg.n_runs
    assert r1.robot_steps == r2.robot_steps
    assert open_log(r2.path).runs.equals(open_log(r1.path).runs)
    # the same sweep in-process, to one file (the automatic choice for an .mcap output)
    inproc = min(
        (run_sweep(cfg, tmp_path / f"one{i}.mcap") for i in range(REPEATS if timed else 1)),
        key=lambda r: r.seconds,
    )
    assert inproc.robot_steps == r1.robot_steps
    # the same sweep in-process pinned to one core (its threads inherit this thread's affinity)
    pinned = _pinned_to_one_core(cfg, tmp_path, REPEATS if timed else 1)
    assert pinned.robot_steps == r1.robot_steps
    assert open_log(pinned.path).runs.equals(open_log(inproc.path).runs)

    def once() -> None:  # the benchmark's own round: the sweep on 2 workers
        _sweep_on(cfg, c2, tmp_path / "w2")

    benchmark.pedantic(once, rounds=1, iterations=1)
    info = benchmark.extra_info
    info["runs"] = r1.runs
    info["robot_steps"] = r1.robot_steps
    info["tasks"] = r1.shards
    info["seconds_1w"] = t1
    info["seconds_2w"] = t2
    info["speedup"] = t1 / t2
    info["robot_steps_per_s_1w"] = r1.robot_steps / t1
    info["robot_steps_per_s_2w"] = r2.robot_steps / t2
    # CPU seconds per run in the workers: equal on 1 and 2 workers unless a worker pays for the
    # other (a slower speedup with equal CPU per run is the machine's other jobs)
    info["cpu_ms_per_run_1w"] = min(cpus[1]) / r1.runs * 1e3
    info["cpu_ms_per_run_2w"] = min(cpus[2]) / r2.runs * 1e3
    info["in_process_s"] = inproc.seconds
    info["pinned_1core_s"] = pinned.seconds
    info["speedup_vs_pinned"] = pinned.seconds / t2
    info["in_process_vs_pinned"] = pinned.seconds / inproc.seconds
    info["local_cluster_start_s"] = clusters["start_s"]
    info["load_before"] = load_before[0]
    info["load_after"] = load_after[0]
    FIGURES.update(info)
    FIGURES["bytes_per_run"] = r1.bytes / r1.runs
    # a run's work: CPU seconds in a worker (less moved by other jobs than wall time)
    FIGURES["core_s_per_run"] = min(cpus[1]) / r1.runs
    # The target (2 workers at least 1.8x the sweep pinned to one core, issue 23) is judged by
    # the gate and the performance page from the history, never here: a benchmark fails only
    # when its result is wrong (the tables above), so a missed target is still recorded.
    info["target_speedup"] = 1.8
    info["target_met"] = bool(timed and pinned.seconds / t2 >= 1.8)
    info["machine_idle"] = load_before[0] < 0.5


def _pinned_to_one_core(cfg: SweepConfig, tmp_path: Path, repeats: int) -> Any:
    """The sweep in-process to one file with this process's affinity set to one core (the
    batches then run one at a time: :func:`wpsim.sweep.run.batches_at_once` counts the cores
    the process may use); the fastest of ``repeats``."""
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        return min(
            (run_sweep(cfg, tmp_path / f"pinned{i}.mcap") for i in range(repeats)),
            key=lambda r: r.seconds,
        )
    finally:
        os.sched_setaffinity(0, before)


def test_task_overhead(benchmark, clusters, timed: bool, tmp_path: Path) -> None:
    benchmark.group = "distributed"
    client = clusters["clusters"][2][1]
    n = NOOP_TASKS if timed else 20
    walls = []
    cpus = []

    def many() -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        out = distributed.run_tasks(client, _noop, list(range(n)), key=f"noop-{len(walls)}")
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)  # this process: the client and the scheduler
        assert out == list(range(n))

    benchmark.pedantic(many, rounds=3 if timed else 1, iterations=1)
    per_task = min(walls) / n
    trips = []
    for i in range(50 if timed else 3):
        t0 = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        trips.append(time.perf_counter() - t0)
    # the fixed cost of a shard: one run, no trace
    cfg = dataclasses.replace(_tiny(), seeds=range(1), trace="none", pose_rate=0.0)
    shard_walls = []
    from wpsim.logs.shards import ManifestWriter
    from wpsim.sweep import ShardTask

    for i in range(10 if timed else 2):
        d = tmp_path / f"fixed{i}"
        writer = ManifestWriter.start(str(d), name="x", shards=1, runs=1, metadata={})
        task = ShardTask(0, cfg, {}, str(d), writer.token)
        t0 = time.perf_counter()
        run_shard(task)
        shard_walls.append(time.perf_counter() - t0)
    info = benchmark.extra_info
    info["tasks"] = n
    info["task_overhead_ms"] = per_task * 1e3
    info["scheduler_cpu_ms"] = min(cpus) / n * 1e3
    info["round_trip_ms"] = min(trips) * 1e3
    info["shard_fixed_ms"] = min(shard_walls) * 1e3
    info["task_seconds"] = TASK_SECONDS
    info["overhead_share"] = (per_task + min(shard_walls)) / TASK_SECONDS
    info["load"] = os.getloadavg()[0]
    FIGURES.update({k: v for k, v in info.items() if k != "tasks"})


def test_million_run_estimate(benchmark, timed: bool) -> None:
    """A paper estimate from the figures measured above (nothing is run at that size)."""
    benchmark.group = "distributed"
    needed = (
        "core_s_per_run",
        "task_overhead_ms",
        "scheduler_cpu_ms",
        "shard_fixed_ms",
        "bytes_per_run",
    )
    if not all(k in FIGURES for k in needed):
        pytest.skip("needs the two benchmarks above in the same session")
    holder: list[dict[str, float]] = []
    sizes = PLANNED if timed else (10**4, 10**5)
    planning = {n: client_planning(n) for n in sizes}
    benchmark.pedantic(lambda: holder.append(estimate(FIGURES, planning)), rounds=1, iterations=1)
    est = holder[0]
    benchmark.extra_info.update(est)
    assert est["tasks"] > ESTIMATE_WORKERS  # enough tasks to keep 100 workers busy


#: Sweep sizes whose client planning is timed (issue 23: <= 2 s at 10^6 runs, <= 10 s at 10^8).
PLANNED = (10**6, 10**8)


def client_planning(runs: int) -> dict[str, float]:
    """What the client does before the first task of a ``runs``-run sweep (random sharp-turn
    polylines, the new law) is sent: the lazy plan (:class:`wpsim.sweep.plan.Plan`) and every
    task made and pickled (a task carries the sweep and its index, never its runs); the CPU
    seconds, the tasks, and the bytes pickled per task."""
    import pickle

    from wpsim.sweep import ShardTask
    from wpsim.sweep.plan import Plan

    cfg = SweepConfig(
        scenarios=("random",), seeds=range(runs), controllers=("new",), allow_large=True
    )
    c0 = time.process_time()
    plan = Plan(cfg)
    pickled = sum(len(pickle.dumps(ShardTask(i, cfg, {}, "/x", "t"))) for i in range(plan.n_shards))
    return {
        "seconds": time.process_time() - c0,
        "tasks": plan.n_shards,
        "task_bytes": pickled / plan.n_shards,
    }


def estimate(fig: dict[str, float], planning: dict[int, dict[str, float]]) -> dict[str, float]:
    """10^6 runs of this workload on 100 workers (and the same on 10 and 1 000): work (core-s:
    the workers' CPU per run and the fixed cost of each shard), tasks (of
    :func:`wpsim.sweep.task_size` runs), compute time (work / workers), the scheduler's time
    (tasks x the overhead per task measured here, where client, scheduler and workers share 2
    cores: pessimistic), the client's planning (:func:`client_planning`, measured: the lazy
    plan and every task pickled), the bytes written and the write rate that keeps up with it."""
    cfg = SweepConfig(scenarios=("random",), seeds=range(MILLION), controllers=("new",))
    per_task = task_size(cfg)
    client = planning.get(MILLION, {"seconds": math.nan})["seconds"]
    tasks = math.ceil(MILLION / per_task)
    work = MILLION * fig["core_s_per_run"] + tasks * fig["shard_fixed_ms"] / 1e3
    compute = work / ESTIMATE_WORKERS
    # the scheduler's (and client's) CPU per task, and the wall time per task measured with
    # client, scheduler and workers on the same 2 loaded cores (an upper bound)
    scheduler = tasks * fig["scheduler_cpu_ms"] / 1e3
    scheduler_wall = tasks * fig["task_overhead_ms"] / 1e3
    data = MILLION * fig["bytes_per_run"]
    return {
        "runs": MILLION,
        "workers": ESTIMATE_WORKERS,
        "runs_per_task": per_task,
        "tasks": tasks,
        "work_core_s": work,
        "compute_s": compute,
        "scheduler_s": scheduler,
        "scheduler_share": scheduler / compute,
        "scheduler_bound": scheduler > compute,
        "scheduler_wall_s": scheduler_wall,
        "scheduler_wall_share": scheduler_wall / compute,
        # the client plans lazily and sends ranges: serial work that the workers do not share
        "client_plan_s": client,
        "client_share": client / compute,
        "client_bound": client > compute,
        **{f"client_plan_s_{n:.0e}": p["seconds"] for n, p in planning.items()},
        **{f"client_tasks_{n:.0e}": p["tasks"] for n, p in planning.items()},
        **{f"client_task_bytes_{n:.0e}": p["task_bytes"] for n, p in planning.items()},
        # the wall time on 10, 100 and 1 000 workers: the client's planning, then the larger of
        # the compute and the scheduler's time (docs/cluster.md)
        **{f"wall_s_{w}w": client + max(work / w, scheduler) for w in (10, ESTIMATE_WORKERS, 1000)},
        "bytes": data,
        "write_gb_per_s": data / compute / 1e9,
    }
