"""Simulator throughput: the fused kernel and the batched numpy path, N = 1 … 131 072 robots on
the 3π/4 trajectory with eq. 8 (paper gains, dt = 10 ms), and every peer controller.

``bench_simulator[engine-N]``: engine "fused-1" is the fused kernel on one thread, "fused-2" on
two, "batched" is the batched path with the same law in numpy (``examples/my_batched.py``).
Each stores ``ns_per_robot_step`` (the benchmark's clock: CPU seconds under ``nox -s bench``,
so for "fused-2" the CPU time of both threads), ``wall_ns_per_robot_step`` (wall clock, min of
3 extra runs: what two threads buy), ``threads``, ``lanes``, and the ratios to references
measured in the same session: ``speedup`` against the scalar reference (tests/reference.py) and
``speedup_vs_batched_numpy`` against the batched path at the same N.

``bench_peer[name]``: every built-in controller and variant at N = 4096 (its own default gains,
one thread), with ``ratio_to_eq8`` against eq. 8 measured in the same session.

``bench_compile``: the cold compilation of a fused kernel in a fresh cache directory and the
start-up of a second process that loads it from the cache (two subprocesses).

Targets (issue 12): ≤ 12 ns per robot-step at N = 16 384 on one core, ≤ 7 ns on two (wall);
≤ 1 µs per step at N = 1; every peer within 2× of eq. 8.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

from tests.reference import simulate_one
from wpsim import controllers, sim
from wpsim.controllers import PurePursuit, RegulatedPurePursuit

SIZES = (1, 1024, 16384, 131072)
ROUNDS = {1: 5, 1024: 5, 16384: 3, 131072: 1}
ENGINES = ("fused-1", "fused-2", "batched")
#: Untimed runs (``--benchmark-disable``): at most this many robots.
UNTIMED_N = 64


def _controller(engine: str) -> object:
    return controllers.get("examples.my_batched:CrossTrack" if engine == "batched" else "new")


def _threads(engine: str) -> int:
    return 2 if engine == "fused-2" else 1


def _wall_ns(fn, robot_steps: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / robot_steps * 1e9


@pytest.fixture(scope="session")
def batched_numpy_ns(turn_135):
    """ns per robot-step (CPU) of the batched numpy path at N, measured once per session."""
    cache: dict[int, float] = {}

    def get(n: int) -> float:
        if n not in cache:
            ctrl = _controller("batched")
            sim.simulate(turn_135, ctrl, n_robots=min(n, 16))  # warm
            t0 = time.process_time()
            r = sim.simulate(turn_135, ctrl, n_robots=n)
            cache[n] = (time.process_time() - t0) / int((r.run.steps + 1).sum()) * 1e9
        return cache[n]

    return get


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("engine", ENGINES)
def bench_simulator(benchmark, turn_135, scalar_reference_ns, batched_numpy_ns, engine, n):
    benchmark.group = "simulator"
    ctrl = _controller(engine)
    n_run = min(n, UNTIMED_N) if benchmark.disabled else n
    kwargs = {"n_robots": n_run, "threads": _threads(engine)}
    sim.simulate(turn_135, ctrl, n_robots=1)  # compile (or load) outside the timing
    result = benchmark.pedantic(
        sim.simulate, args=(turn_135, ctrl), kwargs=kwargs, rounds=ROUNDS[n], iterations=1
    )
    run = result.run
    # A fast wrong answer fails: every robot arrived, and all N identical robots agree exactly
    # with the single-robot run of the fused kernel.
    assert run.arrived.all()
    one = sim.simulate(turn_135, controllers.get("new")).run
    assert np.array_equal(run.mean_cross_track, np.full(n_run, one.mean_cross_track[0]))
    assert np.array_equal(run.steps, np.full(n_run, one.steps[0]))
    if benchmark.stats is None:
        return
    robot_steps = int((run.steps + 1).sum())
    t = benchmark.stats.stats.min
    ns = t / robot_steps * 1e9
    info = benchmark.extra_info
    info["engine"] = result.engine
    info["threads"] = result.threads
    info["lanes"] = result.lanes
    info["n_robots"] = n
    info["robot_steps"] = robot_steps
    info["robot_steps_per_s"] = robot_steps / t
    info["ns_per_robot_step"] = ns
    info["ns_per_step"] = t / (int(run.steps.max()) + 1) * 1e9
    info["wall_ns_per_robot_step"] = _wall_ns(
        lambda: sim.simulate(turn_135, ctrl, **kwargs), robot_steps
    )
    info["scalar_reference_ns_per_robot_step"] = scalar_reference_ns
    info["speedup"] = scalar_reference_ns / ns
    reference = batched_numpy_ns(n)
    info["batched_numpy_ns_per_robot_step"] = reference
    info["speedup_vs_batched_numpy"] = reference / ns


def bench_scalar_reference(benchmark, turn_135):
    benchmark.group = "simulator"
    run = benchmark.pedantic(simulate_one, args=(turn_135, "new"), rounds=5)
    m = run.metrics()
    assert m["arrived"]
    batched = sim.simulate(turn_135, controllers.get("new")).run
    assert m["steps"] == batched.steps[0]
    if benchmark.stats is not None:
        t = benchmark.stats.stats.min
        benchmark.extra_info["robot_steps_per_s"] = (m["steps"] + 1) / t
        benchmark.extra_info["speedup"] = 1.0


PEERS = {
    "standard": controllers.get("standard"),
    "new": controllers.get("new"),
    "switching": controllers.get("switching"),
    "pure_pursuit": controllers.get("pure_pursuit"),
    "rpp": controllers.get("rpp"),
    "stanley": controllers.get("stanley"),
    "pure_pursuit_vs": PurePursuit(velocity_scaled=True),
    "pure_pursuit_cut": PurePursuit(through_waypoints=False),
    "rpp_vs": RegulatedPurePursuit(velocity_scaled=True),
    "rpp_norotate": RegulatedPurePursuit(use_rotate_to_heading=False),
    "line_of_sight (examples/my_law.py)": controllers.get("examples.my_law:LineOfSight"),
}
PEER_N = 4096


@pytest.fixture(scope="session")
def eq8_ns(turn_135) -> float:
    """ns per robot-step of eq. 8 at N = 4096 on one thread (min of 3), this session."""
    ctrl = controllers.get("new")
    sim.simulate(turn_135, ctrl)
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        r = sim.simulate(turn_135, ctrl, n_robots=PEER_N, threads=1)
        best = min(best, (time.process_time() - t0) / int((r.run.steps + 1).sum()) * 1e9)
    return best


@pytest.mark.parametrize("name", list(PEERS))
def bench_peer(benchmark, turn_135, eq8_ns, name):
    benchmark.group = "peer controllers"
    ctrl = PEERS[name]
    n = min(PEER_N, UNTIMED_N) if benchmark.disabled else PEER_N
    sim.simulate(turn_135, ctrl)  # compile (or load) outside the timing
    result = benchmark.pedantic(
        sim.simulate,
        args=(turn_135, ctrl),
        kwargs={"n_robots": n, "threads": 1},
        rounds=3,
        iterations=1,
    )
    run = result.run
    assert run.arrived.all()
    assert result.engine == "fused"
    assert np.unique(run.mean_cross_track).size == 1  # identical robots, identical results
    if benchmark.stats is None:
        return
    robot_steps = int((run.steps + 1).sum())
    ns = benchmark.stats.stats.min / robot_steps * 1e9
    benchmark.extra_info["ns_per_robot_step"] = ns
    benchmark.extra_info["robot_steps_per_s"] = robot_steps / benchmark.stats.stats.min
    benchmark.extra_info["eq8_ns_per_robot_step"] = eq8_ns
    benchmark.extra_info["ratio_to_eq8"] = ns / eq8_ns


_PROBE = (
    "import json, time; t0 = time.perf_counter(); from wpsim import sim, paths, controllers; "
    "r = sim.simulate(paths.turn(135.0), controllers.get('new')); "
    "print(json.dumps([r.compile_seconds, r.compiled_from_cache, time.perf_counter() - t0]))"
)


def _probe(cache: str) -> tuple[float, bool, float]:
    env = {**os.environ, "WPSIM_KERNEL_CACHE": cache}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True
    )
    return tuple(json.loads(out.stdout))  # type: ignore[return-value]


def bench_compile(benchmark):
    """Cold compilation of eq. 8's fused kernel, then a second process's start from the cache
    (each a fresh interpreter: import, compile or load, one run)."""
    benchmark.group = "kernel compilation"
    if benchmark.disabled:  # tests/test_sim.py checks the cache across processes
        benchmark.pedantic(lambda: None, rounds=1, iterations=1)
        return
    with tempfile.TemporaryDirectory() as cache:

        def cold() -> tuple[float, bool, float]:
            for entry in os.listdir(cache):
                subprocess.run(["rm", "-rf", os.path.join(cache, entry)], check=True)
            return _probe(cache)

        compile_s, cached, process_s = benchmark.pedantic(cold, rounds=1, iterations=1)
        warm_compile_s, warm_cached, warm_process_s = _probe(cache)
    assert not cached
    assert warm_cached
    assert warm_compile_s < compile_s / 5  # loading from the cache is far cheaper than compiling
    info = benchmark.extra_info
    info["compile_seconds_cold"] = compile_s
    info["process_seconds_cold"] = process_s
    info["load_seconds_warm"] = warm_compile_s
    info["process_seconds_warm"] = warm_process_s
