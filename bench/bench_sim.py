"""Simulator throughput: the fused kernel and the batched numpy path, N = 1 … 131 072 robots on
the 3π/4 trajectory with eq. 8 (paper gains, dt = 10 ms), and every peer controller.

``bench_simulator[engine-N]``: engine "fused-1" is the fused kernel on one thread, "fused-2" on
two, "batched" is the batched path with the same law in numpy (``examples/my_batched.py``).
Each stores ``ns_per_robot_step`` (the benchmark's clock: CPU seconds under ``nox -s bench``,
so for "fused-2" the CPU time of both threads), ``wall_ns_per_robot_step`` (wall clock, min of
3 extra runs: what two threads buy), ``threads``, ``lanes``, and the ratios to references
measured in the same session: ``speedup`` against the scalar reference (tests/reference.py),
``speedup_vs_batched_numpy`` against the batched path at the same N, and for the fused kernel
``ratio_to_minimal`` against :func:`minimal_step`, the floor of a fused step on this machine (eq. 8,
the selector, soft limits, the wheel clip, eq. 12/13's sums and the Euler update in one numba
loop: no safety metrics, no trace, no lanes to refill).

``bench_peer[name]``: every built-in controller and variant at N = 4096 (its own default gains,
one thread), with ``ratio_to_eq8`` against eq. 8 measured in the same session.

Compilation is measured in ``bench/bench_compile.py``.

Targets (issues 12, 21): ≤ 12 ns per robot-step at N = 16 384 on one core with the default
metrics (the safety metrics on), where issue 21 measured 9.2 ns for a minimal fused step
(``ratio_to_minimal`` ≤ 1.30); ≤ 7 ns on two (wall); ≤ 1 µs per step at N = 1; every peer
within 2× of eq. 8.
"""

from __future__ import annotations

import math
import time

import numba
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


def _minimal(switch: bool):
    """:func:`minimal_step` with the integrator as a run-time value (``switch``: its last
    argument, ``exact``, picks forward Euler or the midpoint heading per robot-step, as the
    kernel's ``par[P_EXACT]`` does) or compiled in (Euler; the argument is ignored)."""

    @numba.njit(nogil=True)
    def step(xy, n, k1, k2, v_r, v_max, w_max, wheel_max, a_v, a_w, b_v, b_w, dt, tol2, n_max, ex):
        return _minimal_body(
            xy, n, k1, k2, v_r, v_max, w_max, wheel_max, a_v, a_w, b_v, b_w, dt, tol2, n_max,
            ex if switch else False,
        )  # fmt: skip

    return step


@numba.njit(inline="always")
def _minimal_body(
    xy, n, k1, k2, v_r, v_max, w_max, wheel_max, a_v, a_w, b_v, b_w, dt, tol2, n_max, exact
):
    """Eq. 8 on ``n`` identical robots along the polyline ``xy`` (M, 2), every robot in one
    loop per step: selector (eq. 11), errors (eq. 3, 9), the law, soft limits, eq. 7 and the
    wheel clip, eq. 5, the sums of eq. 12 and 13, forward Euler with the heading kept as a unit
    vector and rotated by a Taylor polynomial (as the kernel does; with ``exact``, the position
    is advanced along the midpoint heading). Returns (robot-steps, Σ|T|)."""
    x = np.full(n, xy[0, 0])
    y = np.full(n, xy[0, 1])
    h0 = math.atan2(xy[1, 1] - xy[0, 1], xy[1, 0] - xy[0, 0])
    cs = np.full(n, math.cos(h0))
    sn = np.full(n, math.sin(h0))
    k = np.ones(n, np.int64)
    alive = np.ones(n, np.bool_)
    sum_t = np.zeros(n)
    sum_dv = np.zeros(n)
    last = xy.shape[0] - 1
    steps = 0
    for _step in range(n_max):
        running = 0
        for i in range(n):
            if not alive[i]:
                continue
            running += 1
            c = cs[i]
            s = sn[i]
            dx = xy[k[i], 0] - x[i]
            dy = xy[k[i], 1] - y[i]
            while dx * dx + dy * dy <= tol2 and k[i] < last:
                k[i] += 1
                dx = xy[k[i], 0] - x[i]
                dy = xy[k[i], 1] - y[i]
            if dx * dx + dy * dy <= tol2:
                alive[i] = False
                continue
            sx = xy[k[i], 0] - xy[k[i] - 1, 0]
            sy = xy[k[i], 1] - xy[k[i] - 1, 1]
            inv = 1.0 / math.sqrt(sx * sx + sy * sy)
            cross = (sx * dy - sy * dx) * inv
            d = math.sqrt(dx * dx + dy * dy)
            cos_e = (c * dx + s * dy) / d
            sin_e = (c * dy - s * dx) / d
            v = min(max(v_r * cos_e, 0.0), v_max)
            w = min(max(v_r * (k1 * cross + k2 * sin_e), -w_max), w_max)
            wr = min(max(a_v * v + a_w * w, -wheel_max), wheel_max)
            wl = min(max(a_v * v - a_w * w, -wheel_max), wheel_max)
            v = b_v * (wr + wl)
            w = b_w * (wr - wl)
            sum_t[i] += abs(cross)
            sum_dv[i] += abs(v - v_r)
            a = w * dt
            if exact:
                h = 0.5 * a
                ch = 1.0 - 0.5 * h * h
                x[i] += v * dt * (c * ch - s * h)
                y[i] += v * dt * (s * ch + c * h)
            else:
                x[i] += v * dt * c
                y[i] += v * dt * s
            u = a * a
            ca = 1.0 - u * (0.5 - u * (1.0 / 24.0))
            sa = a * (1.0 - u * (1.0 / 6.0 - u * (1.0 / 120.0)))
            cs[i] = c * ca - s * sa
            sn[i] = s * ca + c * sa
        steps += running
        if running == 0:
            break
    return steps, sum_t.sum() + 0.0 * sum_dv.sum()


#: The minimal fused step with Euler compiled in, and with the integrator a run-time value.
minimal_step = _minimal(False)
minimal_step_switched = _minimal(True)


def _minimal_args(turn_135):
    from wpsim.robot import PAPER

    r = PAPER
    d_w, w_t = r.wheel_diameter, r.wheel_track
    args = (1.51, 45.84, r.v_ref, r.v_max, r.omega_max, r.wheel_speed_max)
    args += (2.0 / d_w, w_t / d_w, d_w / 4.0, d_w / (2.0 * w_t), 0.01, 100.0, 100_000, False)
    return np.ascontiguousarray(turn_135.waypoints), args


def _minimal_ns(fn, xy, args, n: int = 16384, repeats: int = 3) -> tuple[float, float]:
    """(min CPU ns per robot-step over ``repeats`` calls of ``fn`` at N = ``n``, Σ|T|)."""
    fn(xy, 4, *args)  # compile
    best = float("inf")
    total = math.nan
    for _ in range(repeats):
        t0 = time.process_time()
        steps, total = fn(xy, n, *args)
        best = min(best, (time.process_time() - t0) / steps * 1e9)
    return best, total


@pytest.fixture(scope="session")
def minimal_step_ns(turn_135) -> float:
    """ns per robot-step of :func:`minimal_step` at N = 16 384 on the 3π/4 turn (min of 3),
    this session: the floor of a fused step on this machine."""
    xy, args = _minimal_args(turn_135)
    best, total = _minimal_ns(minimal_step, xy, args)
    assert math.isfinite(total)
    return best


def bench_runtime_switch(benchmark, turn_135):
    """Issue 21: what a switch costs as a run-time value rather than compiled in. The minimal
    fused step with the integrator read at run time (``minimal_step_switched``, Euler chosen)
    against the same step with Euler compiled in, at N = 16 384 on one core, alternated 5
    times (min of 3 calls each). Stores ``switch_ns_per_robot_step`` (the difference; the
    kernel keeps a switch run-time where it is ≤ 0.5 ns) and ``ratio_to_compiled``. The two
    give the same Σ|T| bit for bit (a wrong answer fails)."""
    benchmark.group = "simulator"
    xy, args = _minimal_args(turn_135)
    n = 256 if benchmark.disabled else 16384
    compiled, switched = [], []
    for _ in range(1 if benchmark.disabled else 5):
        ns_c, t_c = _minimal_ns(minimal_step, xy, args, n)
        ns_s, t_s = _minimal_ns(minimal_step_switched, xy, args, n)
        assert t_c == t_s
        compiled.append(ns_c)
        switched.append(ns_s)
    benchmark.pedantic(minimal_step_switched, args=(xy, n, *args), rounds=3, iterations=1)
    if benchmark.stats is None:
        return
    c, w = min(compiled), min(switched)
    info = benchmark.extra_info
    info["n_robots"] = n
    info["compiled_ns_per_robot_step"] = c
    info["runtime_ns_per_robot_step"] = w
    info["switch_ns_per_robot_step"] = w - c
    info["ratio_to_compiled"] = w / c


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
def bench_simulator(benchmark, request, turn_135, scalar_reference_ns, batched_numpy_ns, engine, n):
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
    if engine.startswith("fused"):
        floor = request.getfixturevalue("minimal_step_ns")
        info["minimal_step_ns_per_robot_step"] = floor
        info["ratio_to_minimal"] = ns / floor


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
