"""The cost of the safety metrics (``wpsim.kernel.safety``) in the fused kernel.

``bench_safety[law]``: N = 16 384 robots on 16 384 random sharp polylines (seed 0, the
``sharp`` spec: 5-10 waypoints, turns 120-175°), the paper's default gains of ``law`` (eq. 8,
``new``; eq. 6, ``standard``), one thread. The timed run computes the safety metrics; in the
same session the same runs are timed with them switched off
(``wpsim.kernel.engine.SAFETY_METRICS``, a benchmarking switch), alternating, CPU time, the
minimum of :data:`ROUNDS` each. Stores ``ns_per_robot_step`` (with), ``ns_without``,
``extra_ns_per_robot_step`` and ``ratio`` (with / without). That the nearest-segment window does
the work (few full scans) is checked by tests/test_safety.py, ``test_window_search_is_exact``.

The switched-off run still carries the safety metrics' lane state (13 more float64 rows per
lane), so the ratio is the cost of the computation; the memory footprint's share is measured by
comparing with an older wpsim in a separate process, not here.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from wpsim import controllers, sim
from wpsim.kernel import engine
from wpsim.paths import random_polylines

N = 16384
ROUNDS = 3
#: Untimed runs (``--benchmark-disable``): this many robots.
UNTIMED_N = 32


@pytest.fixture(scope="session")
def sharp_paths():
    return random_polylines(N, np.random.default_rng(0))


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


@pytest.mark.parametrize("law", ["new", "standard"])
def bench_safety(benchmark, sharp_paths, law):
    benchmark.group = "safety"
    ctrl = controllers.get(law)
    paths = sharp_paths[: UNTIMED_N if benchmark.disabled else N]

    def run(safety: bool) -> sim.SimResult:
        engine.SAFETY_METRICS = safety
        try:
            return sim.simulate(paths, ctrl, threads=1)
        finally:
            engine.SAFETY_METRICS = True

    sim.simulate(paths[:2], ctrl, threads=1)  # compile (or load) outside the timing
    result = benchmark.pedantic(run, args=(True,), rounds=1 if benchmark.disabled else ROUNDS)
    off = run(False)
    # the switch changes nothing else, bit for bit; and the metrics are there
    for name in ("mean_cross_track", "mean_velocity_error", "angular_effort", "steps"):
        assert np.array_equal(getattr(result.run, name), getattr(off.run, name)), name
    assert (result.run.max_path_deviation >= result.run.mean_path_deviation).all()
    assert np.isfinite(result.run.max_path_deviation).all()
    if benchmark.stats is None:
        return
    robot_steps = int((result.run.steps + 1).sum())
    with_s = benchmark.stats.stats.min
    without = min(_cpu(lambda: run(False)) for _ in range(ROUNDS))
    with_s = min(with_s, *(_cpu(lambda: run(True)) for _ in range(ROUNDS)))
    info = benchmark.extra_info
    info["n_robots"] = len(paths)
    info["robot_steps"] = robot_steps
    info["ns_per_robot_step"] = with_s / robot_steps * 1e9
    info["ns_without"] = without / robot_steps * 1e9
    info["extra_ns_per_robot_step"] = (with_s - without) / robot_steps * 1e9
    info["ratio"] = with_s / without
    info["robot_steps_per_s"] = robot_steps / with_s
