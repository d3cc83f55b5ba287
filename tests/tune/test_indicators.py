"""Tests for wpsim.tune.indicators: hand-computed values and independent brute-force references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tests.conftest import at_least
from wpsim.tune.indicators import hypervolume_2d, igd, non_dominated_mask
from wpsim.tune.problems import (
    ZDT1_HYPERVOLUME,
    ZDT2_HYPERVOLUME,
    zdt1,
    zdt1_front,
    zdt2,
    zdt2_front,
)

# Coordinates on a coarse lattice so that ties and duplicates are common.
_lattice = st.integers(0, 6).map(lambda k: k / 4.0)


def _point_sets(m: int, max_n: int = 9) -> st.SearchStrategy[np.ndarray]:
    return st.integers(0, max_n).flatmap(lambda n: arrays(np.float64, (n, m), elements=_lattice))


def _naive_non_dominated(F: np.ndarray) -> np.ndarray:
    """Definition, pair by pair."""
    n = F.shape[0]
    keep = np.ones(n, dtype=bool)
    for i, j in itertools.product(range(n), repeat=2):
        if np.all(F[j] <= F[i]) and np.any(F[j] < F[i]):
            keep[i] = False
    return keep


def _grid_hypervolume(F: np.ndarray, ref: tuple[float, float]) -> float:
    """Union area by coordinate compression: each grid cell is in or out."""
    P = F[(F[:, 0] < ref[0]) & (F[:, 1] < ref[1])]
    xs = np.unique(np.append(P[:, 0], ref[0]))
    ys = np.unique(np.append(P[:, 1], ref[1]))
    area = 0.0
    for x0, x1 in itertools.pairwise(xs):
        for y0, y1 in itertools.pairwise(ys):
            if np.any((P[:, 0] <= x0) & (P[:, 1] <= y0)):
                area += (x1 - x0) * (y1 - y0)
    return area


# ---------------------------------------------------------------------------- hypervolume_2d


def test_hypervolume_single_point() -> None:
    assert hypervolume_2d([[0.5, 0.5]]) == pytest.approx(0.6 * 0.6)


def test_hypervolume_two_points_is_union_not_sum() -> None:
    # Two 0.9 x 0.3 boxes overlapping in a 0.3 x 0.3 square.
    assert hypervolume_2d([[0.2, 0.8], [0.8, 0.2]]) == pytest.approx(0.27 + 0.27 - 0.09)


def test_hypervolume_ignores_dominated_points() -> None:
    base = [[0.2, 0.8], [0.8, 0.2]]
    assert hypervolume_2d([*base, [0.9, 0.9], [0.8, 0.8]]) == pytest.approx(hypervolume_2d(base))


def test_hypervolume_ignores_points_beyond_or_on_the_reference() -> None:
    assert hypervolume_2d([[1.2, 0.0], [0.0, 1.1], [1.1, 1.1], [5.0, 5.0]]) == 0.0
    assert hypervolume_2d([[0.5, 0.5], [1.2, 0.0], [0.0, 1.5]]) == pytest.approx(0.36)


def test_hypervolume_ignores_non_finite_rows() -> None:
    F = [[0.5, 0.5], [np.nan, 0.0], [0.0, np.inf], [-np.inf, 0.0]]
    assert hypervolume_2d(F) == pytest.approx(0.36)


def test_hypervolume_empty_and_duplicates() -> None:
    assert hypervolume_2d(np.empty((0, 2))) == 0.0
    assert hypervolume_2d([[0.5, 0.5]] * 3) == pytest.approx(0.36)


def test_hypervolume_custom_reference() -> None:
    assert hypervolume_2d([[1.0, 2.0]], ref=(3.0, 5.0)) == pytest.approx(2.0 * 3.0)


def test_hypervolume_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="2 objectives"):
        hypervolume_2d(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="2-D"):
        hypervolume_2d(np.zeros(2))
    with pytest.raises(ValueError, match="ref"):
        hypervolume_2d([[0.0, 0.0]], ref=(1.0, np.nan))


@pytest.mark.parametrize(
    ("front", "exact"), [(zdt1_front, ZDT1_HYPERVOLUME), (zdt2_front, ZDT2_HYPERVOLUME)]
)
def test_hypervolume_of_dense_exact_front_approaches_the_exact_value(front, exact) -> None:
    hv = hypervolume_2d(front(20_000))
    assert hv <= exact
    assert hv == pytest.approx(exact, abs=1e-4)


def test_exact_hypervolume_constants() -> None:
    assert pytest.approx(0.87667, abs=1e-5) == ZDT1_HYPERVOLUME
    assert pytest.approx(0.54333, abs=1e-5) == ZDT2_HYPERVOLUME


@settings(max_examples=at_least(200))
@given(F=_point_sets(2, max_n=8))
def test_hypervolume_matches_grid_reference(F: np.ndarray) -> None:
    assert hypervolume_2d(F) == pytest.approx(_grid_hypervolume(F, (1.1, 1.1)), abs=1e-12)


@settings(max_examples=at_least(100))
@given(F=_point_sets(2), extra=arrays(np.float64, (1, 2), elements=_lattice))
def test_hypervolume_is_monotone_and_permutation_invariant(
    F: np.ndarray, extra: np.ndarray
) -> None:
    hv = hypervolume_2d(F)
    assert hypervolume_2d(F[::-1]) == pytest.approx(hv, abs=1e-12)
    assert hypervolume_2d(np.concatenate((F, extra))) >= hv - 1e-12
    assert 0.0 <= hv <= 1.1 * 1.1


# ---------------------------------------------------------------------------- non_dominated_mask


def test_non_dominated_mask_by_hand() -> None:
    F = [[0.0, 1.0], [1.0, 0.0], [1.0, 1.0], [0.5, 0.5], [0.5, 0.6]]
    np.testing.assert_array_equal(non_dominated_mask(F), [True, True, False, True, False])


def test_non_dominated_mask_keeps_duplicates_and_drops_weak_dominance() -> None:
    # (0, 1) weakly dominates (0, 2): equal in f1, better in f2.
    F = [[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]]
    np.testing.assert_array_equal(non_dominated_mask(F), [True, True, False])


def test_non_dominated_mask_non_finite_rows_are_never_in_the_front() -> None:
    F = [[np.nan, 0.0], [5.0, 5.0], [np.inf, np.inf], [-np.inf, 0.0]]
    np.testing.assert_array_equal(non_dominated_mask(F), [False, True, False, False])
    np.testing.assert_array_equal(non_dominated_mask([[np.nan, np.nan]]), [False])
    assert non_dominated_mask(np.empty((0, 3))).shape == (0,)


def test_non_dominated_mask_three_objectives_by_hand() -> None:
    F = [[1, 2, 3], [3, 2, 1], [2, 2, 2], [3, 3, 3], [1, 2, 4]]
    np.testing.assert_array_equal(non_dominated_mask(F), [True, True, True, False, False])


@settings(max_examples=at_least(200))
@given(F=st.integers(1, 4).flatmap(_point_sets))
def test_non_dominated_mask_matches_definition(F: np.ndarray) -> None:
    np.testing.assert_array_equal(non_dominated_mask(F), _naive_non_dominated(F))


# ---------------------------------------------------------------------------- igd


def test_igd_is_zero_on_the_reference_itself() -> None:
    front = zdt1_front(50)
    assert igd(front, front) == 0.0


def test_igd_by_hand() -> None:
    # From each reference point the nearest solution is the origin, at distance 1.
    assert igd([[0.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]]) == pytest.approx(1.0)
    # Distances 0 and 1 -> mean 0.5.
    assert igd([[0.0, 0.0], [5.0, 5.0]], [[0.0, 0.0], [0.0, 1.0]]) == pytest.approx(0.5)
    # One reference point, one solution shifted by (0.1, 0.1).
    assert igd([[0.6, 0.3]], [[0.5, 0.2]]) == pytest.approx(0.1 * np.sqrt(2))
    # Nearest, not matching: the far copy of the front does not count against it.
    front = zdt2_front(30)
    assert igd(np.concatenate((front, front + 5.0)), front) == 0.0


def test_igd_ignores_non_finite_rows_and_is_inf_without_finite_rows() -> None:
    assert igd([[0.0, 0.0], [np.nan, 0.0]], [[3.0, 4.0]]) == pytest.approx(5.0)
    assert igd([[np.nan, 0.0]], [[3.0, 4.0]]) == float("inf")


def test_igd_rejects_mismatched_objectives() -> None:
    with pytest.raises(ValueError, match="reference_front"):
        igd(np.zeros((2, 2)), np.zeros((2, 3)))


# ---------------------------------------------------------------------------- problems


@pytest.mark.parametrize(("objective", "front"), [(zdt1, zdt1_front), (zdt2, zdt2_front)])
def test_zdt_pareto_set_maps_onto_the_exact_front(objective, front) -> None:
    x1 = np.linspace(0.0, 1.0, 11)
    X = np.column_stack((x1, np.zeros((11, 29))))
    np.testing.assert_allclose(objective(X), front(11), atol=1e-15)


def test_zdt_is_batch_of_scalar_rows() -> None:
    X = np.random.default_rng(0).random((7, 5))
    np.testing.assert_array_equal(zdt1(X), np.concatenate([zdt1(x[None]) for x in X]))
    assert zdt2(X).shape == (7, 2)
