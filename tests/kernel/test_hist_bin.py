"""The kernel's |T| histogram bin (:func:`wpsim.kernel.stages.hist_bin`) is its definition: the
float64 bit pattern shifted right by 52 − HIST_BITS, less HIST_BASE, clipped; 0 for NaN."""

from __future__ import annotations

import numba
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from wpsim.kernel import stages


@numba.njit(cache=True)
def _bins(a, out):  # pragma: no cover (compiled)
    for i in range(a.shape[0]):
        out[i] = stages.hist_bin(a[i])


def _defined(a: np.ndarray) -> np.ndarray:
    bits = (a.view(np.uint64) >> np.uint64(52 - stages.HIST_BITS)).astype(np.int64)
    b = np.clip(bits - stages.HIST_BASE, 0, stages.N_HIST - 1)
    b[~(a > 0)] = 0
    return b


def _check(values: np.ndarray) -> None:
    out = np.empty(values.shape[0], np.int64)
    _bins(values, out)
    np.testing.assert_array_equal(out, _defined(values))


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), max_size=64))
def test_hist_bin_is_the_bit_pattern_bin(values: list[float]) -> None:
    _check(np.abs(np.array(values, dtype=np.float64)))


def test_hist_bin_at_every_power_of_two_and_its_neighbours() -> None:
    """Every octave's edges (the clip at 2^HIST_EXP_MIN and 2^HIST_EXP_MAX included), zero,
    the smallest subnormal, infinity and NaN."""
    p2 = 2.0 ** np.arange(-1074, 1024, dtype=np.float64)
    edges = np.concatenate([p2, np.nextafter(p2, 0), np.nextafter(p2, np.inf)])
    _check(np.concatenate([edges, [0.0, 5e-324, np.inf, np.nan]]))
    out = np.empty(4, np.int64)
    _bins(np.array([2.0**stages.HIST_EXP_MIN, 2.0**stages.HIST_EXP_MAX, 0.0, np.nan]), out)
    assert out.tolist() == [0, stages.N_HIST - 1, 0, 0]
