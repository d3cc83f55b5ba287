"""The cost of a robot that can exist (issue 13): the realistic robot model against the ideal
one, per robot-step, at N = 16 384 on one thread (the 3π/4 trajectory, eq. 8 at the paper's
gains, dt = 10 ms).

``bench_robot_model[ideal]`` and ``bench_robot_model[realistic]`` each store
``ns_per_robot_step`` (the benchmark's clock) and ``robot_steps_per_s``; the realistic one also
``ideal_ns_per_robot_step``, the ideal model measured in the same session (min of 3 runs), and
``ratio_to_ideal``. Target (issue 13): ratio ≤ 2.

The realistic preset runs every stage: the latency FIFO and the zero-order hold, both wheels'
actuators, one counter-based noise draw per step (both wheels' slip), the encoders, odometry
(eq. 2) and an EKF prediction at every control update, and an EKF update at every pose fix.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from wpsim import controllers, sim
from wpsim.realism import REALISTIC

N = 16384
ROUNDS = 3
#: Untimed runs (``--benchmark-disable``): at most this many robots.
UNTIMED_N = 64
MODELS = ("ideal", "realistic")


def _simulate(turn_135: object, model: str, n: int) -> sim.SimResult:
    return sim.simulate(
        turn_135,  # type: ignore[arg-type]
        controllers.get("new"),
        n_robots=n,
        threads=1,
        robot_model=model,
    )


@pytest.fixture(scope="session")
def ideal_ns(turn_135: object) -> float:
    """ns per robot-step (CPU) of the ideal model at N = 16 384, one thread, min of 3."""
    _simulate(turn_135, "ideal", 1)
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        r = _simulate(turn_135, "ideal", N)
        best = min(best, (time.process_time() - t0) / int((r.run.steps + 1).sum()) * 1e9)
    return best


@pytest.mark.parametrize("model", MODELS)
def bench_robot_model(benchmark, turn_135, ideal_ns, model):
    benchmark.group = "robot model"
    n = min(N, UNTIMED_N) if benchmark.disabled else N
    _simulate(turn_135, model, 1)  # compile (or load) outside the timing
    result = benchmark.pedantic(_simulate, args=(turn_135, model, n), rounds=ROUNDS, iterations=1)
    run = result.run
    # a fast wrong answer fails: every robot arrives; under the ideal model all N identical
    # robots agree, under the realistic one each robot's noise is its own (robot 7 of the batch
    # is robot 7 alone)
    assert run.arrived.all()
    if model == "ideal":
        assert np.unique(run.mean_cross_track).size == 1
    else:
        assert result.robot_model == REALISTIC
        alone = sim.simulate(turn_135, controllers.get("new"), robot_model=model, noise_ids=[7]).run
        assert run.mean_cross_track[7] == alone.mean_cross_track[0]
        assert np.unique(run.mean_cross_track).size > n // 2
    if benchmark.stats is None:
        return
    robot_steps = int((run.steps + 1).sum())
    t = benchmark.stats.stats.min
    ns = t / robot_steps * 1e9
    info = benchmark.extra_info
    info["n_robots"] = n
    info["robot_steps"] = robot_steps
    info["robot_steps_per_s"] = robot_steps / t
    info["ns_per_robot_step"] = ns
    info["ideal_ns_per_robot_step"] = ideal_ns
    info["ratio_to_ideal"] = ns / ideal_ns
