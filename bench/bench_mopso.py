"""Benchmark: the default optimiser on ZDT1 (3 variables, 5 000 evaluations).

Checks the validation threshold on the benchmarked result and records throughput in
``extra_info["evaluations_per_s"]``, and the optimiser's own time (wall seconds of a run less the
objective's, best round) in ``extra_info["optimiser_own_s"]``: ZDT1 costs microseconds, so this
is the overhead a tuning pays on top of its simulations. Under ``--benchmark-disable`` it runs
once, untimed.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from wpsim.tune.indicators import hypervolume_2d
from wpsim.tune.mopso import DEFAULT_ALGORITHM, ParetoResult, minimize
from wpsim.tune.problems import ZDT1

EVALUATIONS = 5_000
N_VAR = 3
THRESHOLD = 0.86  # hypervolume with reference (1.1, 1.1), from the validation table


@pytest.fixture(scope="session")
def zdt1_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the 3-variable ZDT1, shared by the session."""
    return ZDT1.bounds(N_VAR)


def test_minimize_zdt1_3var_5000(benchmark, zdt1_bounds) -> None:
    benchmark.group = "tuning"
    lower, upper = zdt1_bounds

    spent = [0.0]
    own: list[float] = []

    def timed(X: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        F = ZDT1.objective(X)
        spent[0] += time.perf_counter() - start
        return F

    def run() -> ParetoResult:
        spent[0] = 0.0
        start = time.perf_counter()
        result = minimize(timed, lower, upper, evaluations=EVALUATIONS, seed=0)
        own.append(time.perf_counter() - start - spent[0])
        return result

    result = benchmark(run)
    assert result.algorithm == DEFAULT_ALGORITHM
    assert result.n_evaluations == EVALUATIONS
    assert hypervolume_2d(result.F) >= THRESHOLD
    if benchmark.stats is not None:  # None under --benchmark-disable
        benchmark.extra_info["evaluations_per_s"] = EVALUATIONS / benchmark.stats.stats.min
        benchmark.extra_info["optimiser_own_s"] = min(own)
