"""Scaling: how the simulator and an end-to-end sweep cost grow with the batch size N and the
trajectory length, with their peak memory; and the end-to-end reproduction (``wpsim paper``).

Groups (``benchmark.group``):

- ``simulator scaling``: :func:`wpsim.sim.simulate` on the paper's 3π/4 turn with the new
  controller (paper gains, dt = 10 ms), N identical robots, N = 1 … 131 072 (``sweep`` "batch");
  and N = 4096 robots on turns with legs of 125 … 4000 mm (``sweep`` "length").
- ``end-to-end scaling``: a sweep as a user runs it: N robots spread over 16 random sharp-turn
  polylines, each robot with its own gains (the paper's ±10 %), simulated in one batch, then the
  per-robot metrics frame (polars) and a per-path aggregation; N = 1 … 131 072.
- ``end-to-end reproduction``: ``wpsim paper --json`` (Table III with the default perturbations
  and time steps), through :func:`wpsim.cli.main`.

Each benchmark records in ``extra_info``: ``sweep``, ``n_robots``, ``leg_mm``, ``loop_steps``
(passes of the step loop, = max steps + 1), ``robot_steps`` (Σ over robots of steps + 1),
``robot_steps_per_s``, ``ns_per_robot_step``, and the peak memory: ``peak_bytes`` and
``peak_bytes_per_robot`` with ``memory_method``:

- "tracemalloc" (simulator): the peak of :mod:`tracemalloc` over one untimed extra run, above its
  level at the start. numpy reports its data buffers to tracemalloc, so this is the simulator's
  arrays plus Python objects; it is measured after the timed rounds because tracing slows
  every allocation.
- "VmHWM" (end-to-end): the peak resident set size of a fresh subprocess during one run (Linux
  ``/proc/self/status``, its high-water mark reset just before), above its RSS just before
  (after imports and a warm-up run); it includes polars' own allocations, which tracemalloc
  does not see, and counts whole pages.

The simulator sweep also records ``speedup`` against the scalar reference (tests/reference.py),
timed with the same clock right after each benchmark's rounds: a ratio of two times measured
together, which the regression gate trusts on a busy machine. ``python -m bench.track fit`` fits
``time = a + b·robot_steps`` to these.

Under ``--benchmark-disable`` (``nox -s tests``) each benchmark runs once, untimed, on at most
:data:`UNTIMED_N` robots for :data:`UNTIMED_T_MAX` s of simulated time, and checks that result.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from pytest_benchmark.utils import load_timer

from tests.reference import simulate_one
from wpsim import cli, controllers, paths, sim
from wpsim.paper import reproduce_table3
from wpsim.robot import PAPER

#: Batch sizes of the simulator sweep (powers of 4, with 2048 and 8192 around the L2 boundary).
BATCH_SIZES = (1, 4, 16, 64, 256, 1024, 2048, 4096, 8192, 16384, 65536, 131072)
#: Batch sizes of the end-to-end sweep.
E2E_SIZES = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536, 131072)
#: Leg lengths of the length sweep, mm (the 3π/4 turn; 500 mm is the paper preset).
LEGS_MM = (125, 250, 500, 1000, 2000, 4000)
#: Batch size of the length sweep.
LENGTH_SWEEP_N = 4096
#: Paths in the end-to-end pool and their distribution (2–3 segments of 200–400 mm, sharp turns).
E2E_POOL = 16
E2E_SPEC = paths.RandomPolylineSpec(n_waypoints=(3, 4), segment_length=(200.0, 400.0))
#: Untimed runs (``--benchmark-disable``): at most this many robots, for this long (s).
UNTIMED_N = 64
UNTIMED_T_MAX = 1.0

ROOT = Path(__file__).resolve().parents[1]


def _rounds(n: int) -> int:
    return 5 if n <= 4096 else 3


def _untimed_settings() -> sim.SimSettings:
    return sim.SimSettings(t_max=UNTIMED_T_MAX)


def _record(benchmark, *, sweep: str, n: int, run, leg_mm: float | None = None) -> None:
    """Store the sizes and throughput of a timed benchmark in ``extra_info``."""
    t = benchmark.stats.stats.min
    robot_steps = int((run.steps + 1).sum())
    info = benchmark.extra_info
    info["sweep"] = sweep
    info["n_robots"] = n
    if leg_mm is not None:
        info["leg_mm"] = float(leg_mm)
    info["loop_steps"] = int(run.steps.max()) + 1
    info["robot_steps"] = robot_steps
    info["robot_steps_per_s"] = robot_steps / t
    info["ns_per_robot_step"] = t / robot_steps * 1e9


def _tracemalloc_peak(fn: Callable[[], object]) -> int:
    """Peak traced memory of one call of ``fn`` above the level at its start, bytes."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        start, _ = tracemalloc.get_traced_memory()
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak - start


def _check_identical(run, one, n: int) -> None:
    """All N identical robots agree exactly with the single-robot run."""
    assert run.mean_cross_track.shape == (n,)
    assert np.array_equal(run.mean_cross_track, np.full(n, one.mean_cross_track[0]))
    assert np.array_equal(run.steps, np.full(n, one.steps[0]))
    assert np.array_equal(run.final_x, np.full(n, one.final_x[0]))


def _check_untimed(run, settings: sim.SimSettings) -> None:
    """The short untimed run: every robot timed out exactly at t_max, with finite metrics."""
    last = math.ceil(settings.t_max / settings.dt - 1e-9)
    assert run.timed_out.all()
    assert not run.arrived.any()
    assert np.all(run.steps == last)
    assert np.all(np.isfinite(run.mean_cross_track))


# --------------------------------------------------------------------------- simulator


def _scalar_reference_ns(clock: Callable[[], float], path: paths.Polyline) -> float:
    """Nanoseconds per robot-step of the scalar reference (tests/reference.py) on ``path`` with
    the new controller: the minimum of 5 runs timed with ``clock``."""
    best = float("inf")
    for _ in range(5):
        t0 = clock()
        run = simulate_one(path, "new")
        elapsed = clock() - t0
        best = min(best, elapsed / (run.metrics()["steps"] + 1) * 1e9)
    return best


@pytest.fixture(scope="session")
def single_robot():
    """The single-robot run of the 3π/4 turn, per settings (None = defaults), cached."""
    cache: dict[object, object] = {}

    def get(path: paths.Polyline, settings: sim.SimSettings | None):
        key = (path.name, float(path.length), settings)
        if key not in cache:
            cache[key] = sim.simulate(path, controllers.get("new"), settings=settings).run
        return cache[key]

    return get


@pytest.mark.parametrize("n", BATCH_SIZES)
def bench_simulator_batch(request, benchmark, turn_135, single_robot, n):
    benchmark.group = "simulator scaling"
    ctrl = controllers.get("new")
    settings = _untimed_settings() if benchmark.disabled else None
    n_run = min(n, UNTIMED_N) if benchmark.disabled else n
    result = benchmark.pedantic(
        sim.simulate,
        args=(turn_135, ctrl),
        kwargs={"n_robots": n_run, "settings": settings},
        rounds=_rounds(n),
        iterations=1,
    )
    run = result.run
    _check_identical(run, single_robot(turn_135, settings), n_run)
    if benchmark.disabled:
        _check_untimed(run, settings)
        return
    assert run.arrived.all()
    _record(benchmark, sweep="batch", n=n, run=run, leg_mm=500.0)
    info = benchmark.extra_info
    # The reference right after the rounds, on the benchmarks' own clock: a ratio of two times
    # measured together, which a change of the machine's load between benchmarks moves little.
    clock = load_timer(request.config.getoption("benchmark_timer")).target
    reference = _scalar_reference_ns(clock, turn_135)
    info["scalar_reference_ns_per_robot_step"] = reference
    info["speedup"] = reference / info["ns_per_robot_step"]
    peak = _tracemalloc_peak(lambda: sim.simulate(turn_135, ctrl, n_robots=n))
    info["peak_bytes"] = peak
    info["peak_bytes_per_robot"] = peak / n
    info["memory_method"] = "tracemalloc"


@pytest.mark.parametrize("leg", LEGS_MM)
def bench_simulator_length(benchmark, single_robot, leg):
    benchmark.group = "simulator scaling"
    ctrl = controllers.get("new")
    path = paths.turn(135, leg=leg)
    settings = _untimed_settings() if benchmark.disabled else None
    n_run = min(LENGTH_SWEEP_N, UNTIMED_N) if benchmark.disabled else LENGTH_SWEEP_N
    result = benchmark.pedantic(
        sim.simulate,
        args=(path, ctrl),
        kwargs={"n_robots": n_run, "settings": settings},
        rounds=3,
        iterations=1,
    )
    run = result.run
    one = single_robot(path, settings)
    _check_identical(run, one, n_run)
    if benchmark.disabled:
        _check_untimed(run, settings)
        return
    assert run.arrived.all()
    # The robot moves at most v_max·dt per step and passes within d_T of each waypoint, so it
    # needs at least (length − 3·d_T) / (v_max·dt) steps: a longer path costs more steps.
    s = sim.SimSettings()
    assert one.steps[0] * s.dt * PAPER.v_max >= path.length - 3 * s.tolerance
    _record(benchmark, sweep="length", n=LENGTH_SWEEP_N, run=run, leg_mm=leg)
    peak = _tracemalloc_peak(lambda: sim.simulate(path, ctrl, n_robots=LENGTH_SWEEP_N))
    benchmark.extra_info["peak_bytes"] = peak
    benchmark.extra_info["peak_bytes_per_robot"] = peak / LENGTH_SWEEP_N
    benchmark.extra_info["memory_method"] = "tracemalloc"


# --------------------------------------------------------------------------- end to end


def e2e_pool() -> list[paths.Polyline]:
    """The 16 random sharp-turn polylines of the end-to-end sweep (seed 2024)."""
    return paths.random_polylines(E2E_POOL, np.random.default_rng(2024), E2E_SPEC)


def e2e_pipeline(
    pool: list[paths.Polyline], n: int, settings: sim.SimSettings | None = None
) -> tuple[sim.SimResult, pl.DataFrame, np.ndarray, np.ndarray]:
    """One end-to-end sweep of N robots: gains drawn per robot (the new controller's defaults
    times U(0.9, 1.1), seed 1), robot j on ``pool[j % 16]``, one batched simulation, the
    per-robot metrics frame and a per-path aggregation.

    Returns:
        (result, summary with one row per path, (N, 2) gains, (N,) path index).
    """
    ctrl = controllers.get("new")
    rng = np.random.default_rng(1)
    base = np.asarray(ctrl.default_gains, dtype=np.float64)
    gains = base * rng.uniform(0.9, 1.1, size=(n, base.shape[0]))
    path_index = np.arange(n, dtype=np.int64) % len(pool)
    result = sim.simulate(pool, ctrl, gains, path_index=path_index, settings=settings)
    summary = (
        result.metrics.lazy()
        .group_by("path")
        .agg(
            pl.len().alias("robots"),
            pl.col("arrived").mean().alias("arrived_fraction"),
            pl.col("mean_cross_track").mean().alias("mean_cross_track"),
            pl.col("mean_velocity_error").mean().alias("mean_velocity_error"),
            pl.col("time_to_goal").max().alias("max_time_to_goal"),
        )
        .sort("path")
        .collect()
    )
    return result, summary, gains, path_index


def _status_kib(field: str) -> int:
    """A ``kB`` field of /proc/self/status (Linux), e.g. VmRSS or VmHWM."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(f"{field}:"):
                return int(line.split()[1])
    raise KeyError(field)


def _rss_main(n: int) -> None:
    """Subprocess entry: print the resident set size (KiB) before one end-to-end run of N robots
    and its peak during the run.

    The peak is the kernel's high-water mark VmHWM, reset to the current RSS just before the run
    (``echo 5 > /proc/self/clear_refs``). Not ``getrusage().ru_maxrss``: on Linux a process
    started by fork + exec inherits its parent's peak there, so a small child of a big pytest
    process would report the parent's peak.
    """
    pool = e2e_pool()
    e2e_pipeline(pool, 1)  # warm-up: every lazy import and polars' thread pool
    with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
        fh.write("5")
    before = _status_kib("VmRSS")
    e2e_pipeline(pool, n)
    after = _status_kib("VmHWM")
    print(json.dumps({"before_kib": before, "after_kib": after}))


def _rss_growth(n: int) -> int:
    """Peak RSS of a fresh process during one end-to-end run of N robots above its RSS just
    before, bytes."""
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); import bench.bench_scaling as b; "
    code += f"b._rss_main({n})"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    rss = json.loads(out.stdout.strip().splitlines()[-1])
    return (rss["after_kib"] - rss["before_kib"]) * 1024


@pytest.fixture(scope="session")
def pool() -> list[paths.Polyline]:
    return e2e_pool()


@pytest.mark.parametrize("n", E2E_SIZES)
def bench_end_to_end_batch(benchmark, pool, n):
    benchmark.group = "end-to-end scaling"
    settings = _untimed_settings() if benchmark.disabled else None
    n_run = min(n, UNTIMED_N) if benchmark.disabled else n
    result, summary, gains, path_index = benchmark.pedantic(
        e2e_pipeline, args=(pool, n_run, settings), rounds=_rounds(n), iterations=1
    )
    run = result.run
    # A fast wrong answer fails: the frame has every robot, the summary every path it used, and
    # robots picked from the batch agree exactly with their own single-robot simulation.
    assert result.metrics.height == n_run
    assert summary.height == min(n_run, len(pool))
    assert summary["robots"].sum() == n_run
    ctrl = controllers.get("new")
    for j in sorted({0, n_run // 2, n_run - 1}):
        alone = sim.simulate(pool[path_index[j]], ctrl, gains[j], settings=settings).run
        assert run.mean_cross_track[j] == alone.mean_cross_track[0]
        assert run.steps[j] == alone.steps[0]
    if benchmark.disabled:
        _check_untimed(run, settings)
        return
    assert run.arrived.all()
    assert (summary["arrived_fraction"] == 1.0).all()
    _record(benchmark, sweep="batch", n=n, run=run)
    peak = _rss_growth(n)
    benchmark.extra_info["peak_bytes"] = peak
    benchmark.extra_info["peak_bytes_per_robot"] = peak / n
    benchmark.extra_info["memory_method"] = "VmHWM"


# --------------------------------------------------------------------------- wpsim paper


def bench_paper_reproduction(benchmark):
    """``wpsim paper --json``: Table III with the default perturbations and time steps (untimed:
    no perturbation and one dt, about a second)."""
    benchmark.group = "end-to-end reproduction"
    argv = ["paper", "--json"]
    if benchmark.disabled:
        argv += ["--perturbations", "0", "--dt", "0.01"]

    def run() -> tuple[int, str]:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            status = cli.main(argv)
        return status, buf.getvalue()

    status, text = benchmark.pedantic(run, rounds=3, iterations=1)
    assert status == 0
    out = json.loads(text)
    table = out["table"]
    assert len(table) == 8  # 4 trajectories x 2 controllers, Table III's rows
    n_runs = sum(row["n_runs"] for row in table)
    assert n_runs == 8 * out["settings"]["runs_per_cell"]
    assert all(row["n_arrived"] == row["n_runs"] for row in table)
    if benchmark.disabled:
        return
    t = benchmark.stats.stats.min
    # The same runs again, untimed, for their step counts.
    perturbations = len(out["settings"]["heading_offsets"]) - 1
    rep = reproduce_table3(dts=out["settings"]["dt"], perturbations=perturbations)
    assert rep.runs.height == n_runs
    robot_steps = int((rep.runs["steps"] + 1).sum())
    benchmark.extra_info["n_runs"] = n_runs
    benchmark.extra_info["runs_per_s"] = n_runs / t
    benchmark.extra_info["robot_steps"] = robot_steps
    benchmark.extra_info["robot_steps_per_s"] = robot_steps / t
