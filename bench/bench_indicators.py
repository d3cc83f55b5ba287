"""The tuner's quality indicators (:mod:`wpsim.tune.indicators`, moocore) against the numpy code
they replaced, kept here as the reference, on the sizes the tuner uses: 2-D sets of 100, 1000
and 5000 points (a swarm's archive is ~100 points, a comparison's union of fronts ~1000), a
front and the points it dominates, on a lattice so that ties and duplicates occur.

Each benchmark times wpsim's indicator and, in the same run and for as many rounds, the
reference (the former function whole: the same input checks and filtering, numpy in place of
moocore), and records ``points_per_s`` and ``time_ratio_to_numpy`` (wpsim's best time over the
reference's; below 1 is faster) in ``extra_info``. Each checks that both give the same result:
the same masks, hypervolumes and IGDs to 1e-12 relative. Measured on the project's 2-core VM
(noisy, shared): mask 0.84-0.87x, hypervolume 0.76-0.85x, IGD 0.01-0.13x.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from wpsim.tune.indicators import _as_objectives, hypervolume_2d, igd, non_dominated_mask

SIZES = (100, 1000, 5000)
REF = (1.1, 1.1)
#: Elements per broadcast block of the reference IGD (temporaries of a few tens of MB).
_BLOCK_ELEMENTS = 1 << 22


def numpy_non_dominated_mask(F: np.ndarray) -> np.ndarray:
    """The former :func:`~wpsim.tune.indicators.non_dominated_mask` of (n, 2) points, O(n log n):
    sorted by (f1, f2), a finite point is dominated iff a point strictly before it has f2 <= its
    f2 (exact duplicates are not strictly before one another)."""
    arr = _as_objectives(F)
    finite = np.isfinite(arr).all(axis=1)
    mask = np.zeros(arr.shape[0], dtype=bool)
    G = arr[finite]
    n = G.shape[0]
    if n == 0:
        return mask
    order = np.lexsort((G[:, 1], G[:, 0]))
    f1, f2 = G[order, 0], G[order, 1]
    prefix_min = np.empty(n)
    prefix_min[0] = np.inf
    np.minimum.accumulate(f2[:-1], out=prefix_min[1:])
    same_as_prev = np.zeros(n, dtype=bool)
    same_as_prev[1:] = (f1[1:] == f1[:-1]) & (f2[1:] == f2[:-1])
    run_start = np.maximum.accumulate(np.where(same_as_prev, 0, np.arange(n)))
    front = np.empty(n, dtype=bool)
    front[order] = ~(prefix_min[run_start] <= f2)
    mask[finite] = front
    return mask


def numpy_hypervolume_2d(F: np.ndarray, ref: tuple[float, float]) -> float:
    """The former :func:`~wpsim.tune.indicators.hypervolume_2d`: over the finite points that
    strictly dominate ``ref``, sorted by f1, the area is sum_i (f1_{i+1} − f1_i)·(ref2 −
    min_{j≤i} f2_j) with f1_n = ref1."""
    arr = _as_objectives(F)
    r = np.asarray(ref, dtype=np.float64)
    if r.shape != (2,) or not np.isfinite(r).all():
        raise ValueError(f"ref must be two finite numbers, got {ref!r}")
    finite = np.isfinite(arr).all(axis=1)
    P = arr[finite & (arr[:, 0] < r[0]) & (arr[:, 1] < r[1])]
    if P.shape[0] == 0:
        return 0.0
    order = np.lexsort((P[:, 1], P[:, 0]))
    best_f2 = np.minimum.accumulate(P[order, 1])
    widths = np.diff(np.append(P[order, 0], r[0]))
    return float(np.sum(widths * (r[1] - best_f2)))


def numpy_igd(F: np.ndarray, reference_front: np.ndarray) -> float:
    """The former :func:`~wpsim.tune.indicators.igd`: blocked pairwise distances from each
    reference point to the finite points of ``F``."""
    arr = _as_objectives(F)
    ref = _as_objectives(reference_front, "reference_front")
    G = arr[np.isfinite(arr).all(axis=1)]
    if G.shape[0] == 0:
        return float("inf")
    nearest = np.empty(ref.shape[0])
    block = max(1, _BLOCK_ELEMENTS // max(1, G.shape[0] * G.shape[1]))
    for start in range(0, ref.shape[0], block):
        d2 = ((G[None, :, :] - ref[start : start + block, None, :]) ** 2).sum(axis=2)
        nearest[start : start + block] = np.sqrt(d2.min(axis=1))
    return float(nearest.mean())


def _points(n: int) -> np.ndarray:
    """n points around ZDT1's front f2 = 1 − √f1 and above it, on a 1e-3 lattice."""
    rng = np.random.default_rng(n)
    x = rng.random(n)
    return np.round(np.column_stack([x, 1.0 - np.sqrt(x) + 0.3 * rng.random(n) ** 3]), 3)


#: 200 points on ZDT1's front: the IGD's reference front.
FRONT = np.column_stack([np.linspace(0, 1, 200), 1.0 - np.sqrt(np.linspace(0, 1, 200))])


def _compare(benchmark, n: int, ours, theirs, rounds: int) -> None:
    """Time ``ours`` (the benchmark) and ``theirs`` (the numpy reference, best of ``rounds``),
    check they agree, record throughput and the time ratio."""
    benchmark.group = "indicators"
    got = benchmark.pedantic(ours, rounds=rounds if not benchmark.disabled else 1, iterations=1)
    best = float("inf")
    for _ in range(rounds if not benchmark.disabled else 1):
        t0 = time.perf_counter()
        want = theirs()
        best = min(best, time.perf_counter() - t0)
    if isinstance(want, np.ndarray):
        assert np.array_equal(got, want)
    else:
        assert got == pytest.approx(want, rel=1e-12)
    if not benchmark.disabled:
        seconds = benchmark.stats.stats.min
        benchmark.extra_info["points"] = n
        benchmark.extra_info["points_per_s"] = n / seconds
        benchmark.extra_info["numpy_points_per_s"] = n / best
        benchmark.extra_info["time_ratio_to_numpy"] = seconds / best


@pytest.mark.parametrize("n", SIZES)
def test_non_dominated_mask(benchmark, n: int) -> None:
    F = _points(n)
    _compare(benchmark, n, lambda: non_dominated_mask(F), lambda: numpy_non_dominated_mask(F), 50)


@pytest.mark.parametrize("n", SIZES)
def test_hypervolume_2d(benchmark, n: int) -> None:
    F = _points(n)
    _compare(benchmark, n, lambda: hypervolume_2d(F, REF), lambda: numpy_hypervolume_2d(F, REF), 50)


@pytest.mark.parametrize("n", SIZES)
def test_igd(benchmark, n: int) -> None:
    F = _points(n)
    _compare(benchmark, n, lambda: igd(F, FRONT), lambda: numpy_igd(F, FRONT), 10)
