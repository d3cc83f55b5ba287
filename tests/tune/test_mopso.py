"""Tests for wpsim.tune.mopso: validation, ask/tell invariants, determinism, ZDT hypervolumes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tests.conftest import at_least
from wpsim.progress import Progress
from wpsim.tune.indicators import hypervolume_2d, igd, non_dominated_mask
from wpsim.tune.mopso import (
    ALGORITHMS,
    DEFAULT_ALGORITHM,
    MOPSO,
    OMOPSO,
    SMPSO,
    ParetoResult,
    _crowding_distance,
    _crowding_truncate,
    _crowding_truncate_plain,
    minimize,
)
from wpsim.tune.problems import PROBLEMS, zdt1, zdt1_front

ALL = sorted(ALGORITHMS)

# The validation table: (problem, variables, evaluations, hypervolume at least), ref (1.1, 1.1).
SMALL_ROWS = [("zdt1", 3, 5_000, 0.86), ("zdt2", 3, 5_000, 0.53)]
LARGE_ROWS = [("zdt1", 30, 25_000, 0.865), ("zdt2", 30, 25_000, 0.53)]
SEEDS = (0, 1, 2)


def _hypervolume(problem: str, n_var: int, evaluations: int, seed: int, algorithm: str) -> float:
    pr = PROBLEMS[problem]
    lower, upper = pr.bounds(n_var)
    result = minimize(
        pr.objective, lower, upper, evaluations=evaluations, seed=seed, algorithm=algorithm
    )
    return hypervolume_2d(result.F)


class _Recorder:
    """ZDT1 that records the batch sizes it was called with."""

    def __init__(self) -> None:
        self.batches: list[int] = []

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.batches.append(X.shape[0])
        return zdt1(X)


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("lower", "upper", "match"),
    [
        ([0.0, 0.0], [1.0, 1.0, 1.0], r"same shape, got \(2,\) and \(3,\)"),
        ([0.0, 1.0, 0.0], [1.0, 1.0, 1.0], r"index 1 has lower=1\.0 >= upper=1\.0"),
        ([0.0, 2.0], [1.0, 1.0], r"index 1 has lower=2\.0 >= upper=1\.0"),
        ([0.0, np.nan], [1.0, 1.0], r"finite: index 1 has lower=nan"),
        ([0.0, 0.0], [np.inf, 1.0], r"finite: index 0 has lower=0\.0, upper=inf"),
        ([[0.0, 0.0]], [[1.0, 1.0]], r"1-D"),
    ],
)
def test_bad_bounds_fail_before_any_evaluation(lower, upper, match) -> None:
    f = _Recorder()
    with pytest.raises(ValueError, match=match):
        minimize(f, lower, upper, evaluations=10, seed=0)
    assert f.batches == []


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"evaluations": 0}, ValueError, "evaluations must be >= 1, got 0"),
        ({"evaluations": -5}, ValueError, "evaluations must be >= 1, got -5"),
        ({"evaluations": 10.0}, TypeError, "evaluations must be an integer"),
        ({"n_particles": 0}, ValueError, "n_particles must be >= 1, got 0"),
        ({"archive_size": 0}, ValueError, "archive_size must be >= 1, got 0"),
        ({"algorithm": "nsga2"}, ValueError, "unknown algorithm 'nsga2'"),
    ],
)
def test_bad_options_fail_before_any_evaluation(options, error, match) -> None:
    f = _Recorder()
    kwargs = {"evaluations": 10, "seed": 0, **options}
    with pytest.raises(error, match=match):
        minimize(f, [0.0, 0.0], [1.0, 1.0], **kwargs)
    assert f.batches == []


@pytest.mark.parametrize(
    ("objective", "match"),
    [
        (lambda X: X[:, 0], r"returned shape \(10,\), expected \(10, M\)"),
        (lambda X: zdt1(X)[:-1], r"returned shape \(9, 2\), expected \(10, M\)"),
        (lambda X: zdt1(X).T, r"returned shape \(2, 10\), expected \(10, M\)"),
        (lambda X: np.zeros((X.shape[0], 0)), r"returned shape \(10, 0\), expected \(10, M\)"),
    ],
)
def test_objective_of_wrong_shape_is_an_error(objective, match) -> None:
    with pytest.raises(ValueError, match=match):
        minimize(objective, [0.0, 0.0], [1.0, 1.0], evaluations=30, seed=0, n_particles=10)


def test_objective_changing_its_number_of_objectives_is_an_error() -> None:
    calls = []

    def objective(X: np.ndarray) -> np.ndarray:
        calls.append(1)
        return np.zeros((X.shape[0], 2 if len(calls) == 1 else 3))

    with pytest.raises(ValueError, match=r"shape \(10, 3\), expected \(10, 2\)"):
        minimize(objective, [0.0, 0.0], [1.0, 1.0], evaluations=30, seed=0, n_particles=10)


@pytest.mark.parametrize("cls", [MOPSO, OMOPSO, SMPSO])
def test_ask_tell_misuse_is_an_error(cls) -> None:
    opt = cls([0.0, 0.0], [1.0, 1.0], n_particles=4, rng=np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="without a preceding ask"):
        opt.tell(np.zeros((4, 2)), np.zeros((4, 2)))
    X = opt.ask()
    with pytest.raises(RuntimeError, match="twice"):
        opt.ask()
    with pytest.raises(ValueError, match=r"X must have shape \(n, 2\)"):
        opt.tell(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"F must have shape \(4, M\)"):
        opt.tell(X, np.zeros((3, 2)))
    opt.tell(X, zdt1(X))
    X = opt.ask()
    with pytest.raises(ValueError, match=r"F must have shape \(4, 2\) like earlier"):
        opt.tell(X, np.zeros((4, 3)))


def test_mopso_rejects_bad_grid_and_mutation_rate() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="grid_divisions must be >= 2, got 1"):
        MOPSO([0.0], [1.0], grid_divisions=1, rng=rng)
    with pytest.raises(ValueError, match=r"mutation_rate must be in \[0, 1\], got 1.5"):
        MOPSO([0.0], [1.0], mutation_rate=1.5, rng=rng)
    with pytest.raises(TypeError, match="Generator"):
        MOPSO([0.0], [1.0], rng=0)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- budget, result


@pytest.mark.parametrize("algorithm", ALL)
def test_exact_budget_with_truncated_last_batch(algorithm: str) -> None:
    f = _Recorder()
    seen: list[tuple[int, int]] = []

    class Recorder(Progress):
        def update(
            self,
            done: int,
            robot_steps: int = 0,
            *,
            fraction: float | None = None,
            force: bool = False,
        ) -> None:
            seen.append((done, self.total))

    result = minimize(
        f,
        np.zeros(3),
        np.ones(3),
        evaluations=250,
        seed=0,
        n_particles=100,
        algorithm=algorithm,
        progress=Recorder(unit="evaluations", enabled=False),
    )
    assert f.batches == [100, 100, 50]
    assert seen == [(0, 250), (100, 250), (200, 250), (250, 250)]
    assert result.n_evaluations == 250
    assert result.history_X.shape == (250, 3)
    assert result.history_F.shape == (250, 2)
    np.testing.assert_array_equal(result.history_F, zdt1(result.history_X))
    assert result.algorithm == algorithm
    assert result.seed == 0


@pytest.mark.parametrize("algorithm", ALL)
def test_front_is_sorted_non_dominated_and_from_the_history(algorithm: str) -> None:
    result = minimize(zdt1, np.zeros(3), np.ones(3), evaluations=1_000, seed=3, algorithm=algorithm)
    assert isinstance(result, ParetoResult)
    assert 1 <= result.F.shape[0] <= 100
    assert result.X.shape == (result.F.shape[0], 3)
    assert np.all(np.diff(result.F[:, 0]) >= 0)
    assert non_dominated_mask(result.F).all()
    np.testing.assert_array_equal(result.F, zdt1(result.X))
    # Every front member was evaluated, and nothing evaluated dominates it.
    history = {row.tobytes() for row in result.history_X}
    assert all(row.tobytes() in history for row in result.X)
    assert np.array_equal(
        non_dominated_mask(np.concatenate((result.F, result.history_F)))[: len(result.F)],
        np.ones(len(result.F), dtype=bool),
    )
    with pytest.raises(ValueError, match="read-only"):
        result.F[0, 0] = 0.0


@pytest.mark.parametrize("algorithm", ALL)
def test_same_seed_same_bytes_other_seed_other_bytes(algorithm: str) -> None:
    def run(seed: int | np.random.Generator) -> ParetoResult:
        return minimize(
            zdt1, np.zeros(4), np.ones(4), evaluations=1_234, seed=seed, algorithm=algorithm
        )

    a, b, c = run(7), run(7), run(8)
    for name in ("X", "F", "history_X", "history_F"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.history_X.tobytes() != c.history_X.tobytes()
    g = run(np.random.default_rng(7))
    assert g.seed is None
    assert g.F.tobytes() == a.F.tobytes()


# ---------------------------------------------------------------------------- NaN objectives


def _nan_right_half(X: np.ndarray) -> np.ndarray:
    """ZDT1, but NaN wherever x1 > 0.5 and +inf in f2 wherever x1 < 0.05."""
    F = zdt1(X)
    F[X[:, 0] > 0.5] = np.nan
    F[X[:, 0] < 0.05, 1] = np.inf
    return F


@pytest.mark.parametrize("algorithm", ALL)
def test_non_finite_objectives_are_dominated_counted_and_kept_in_history(algorithm: str) -> None:
    result = minimize(
        _nan_right_half, np.zeros(3), np.ones(3), evaluations=2_000, seed=1, algorithm=algorithm
    )
    bad = ~np.isfinite(result.history_F).all(axis=1)
    assert result.n_nonfinite == int(bad.sum()) > 0
    assert result.history_F.shape == (2_000, 2)
    assert np.isfinite(result.F).all()
    assert np.all((result.X[:, 0] >= 0.05) & (result.X[:, 0] <= 0.5))
    # the swarms spread a front; random search's 2000 uniform points leave a sparse one
    assert result.F.shape[0] > (10 if algorithm != "random" else 1)


@pytest.mark.parametrize("algorithm", ALL)
def test_all_nan_objective_is_not_an_error(algorithm: str) -> None:
    def nan(X: np.ndarray) -> np.ndarray:
        return np.full((X.shape[0], 2), np.nan)

    result = minimize(nan, [0.0], [1.0], evaluations=300, seed=0, algorithm=algorithm)
    assert result.n_nonfinite == 300
    assert result.F.shape == (0, 2)
    assert result.X.shape == (0, 1)
    assert np.all((result.history_X >= 0.0) & (result.history_X <= 1.0))


@pytest.mark.parametrize("cls", [MOPSO, OMOPSO, SMPSO])
def test_nan_never_replaces_a_finite_personal_best(cls) -> None:
    opt = cls(np.zeros(2), np.ones(2), n_particles=8, rng=np.random.default_rng(0))
    X = opt.ask()
    F = zdt1(X)
    opt.tell(X, F)
    best_X, best_F = opt.personal_best_X, opt.personal_best_F
    for _ in range(5):
        X = opt.ask()
        opt.tell(X, np.full((8, 2), np.nan))
    np.testing.assert_array_equal(opt.personal_best_X, best_X)
    np.testing.assert_array_equal(opt.personal_best_F, best_F)
    # ...but a finite result replaces a non-finite personal best.
    opt = cls(np.zeros(2), np.ones(2), n_particles=8, rng=np.random.default_rng(0))
    X = opt.ask()
    opt.tell(X, np.full((8, 2), np.nan))
    assert np.isinf(opt.personal_best_F).all()
    X = opt.ask()
    opt.tell(X, zdt1(X))
    np.testing.assert_array_equal(opt.personal_best_X, X)


# ---------------------------------------------------------------------------- invariants


@given(
    seed=st.integers(0, 2**32 - 1),
    algorithm=st.sampled_from(ALL),
    n_particles=st.integers(1, 30),
    archive_size=st.integers(1, 15),
    n_objectives=st.integers(1, 3),
)
def test_archive_and_swarm_invariants_under_random_objectives(
    seed: int, algorithm: str, n_particles: int, archive_size: int, n_objectives: int
) -> None:
    """Random objectives (some NaN): archive stays bounded, finite, non-dominated, in the box."""
    rng = np.random.default_rng(seed)
    lower, upper = np.array([-1.0, 0.0, 10.0]), np.array([1.0, 0.5, 20.0])
    opt = ALGORITHMS[algorithm](
        lower,
        upper,
        n_particles=n_particles,
        archive_size=archive_size,
        max_iterations=10,
        rng=np.random.default_rng(seed + 1),
    )
    any_finite = False
    for _ in range(10):
        X = opt.ask()
        assert X.shape == (n_particles, 3)
        assert np.all((lower <= X) & (upper >= X))
        F = rng.random((n_particles, n_objectives))
        F[rng.random(n_particles) < 0.2, 0] = np.nan
        before = opt.archive_F
        opt.tell(X, F)
        any_finite |= bool(np.isfinite(F).all(axis=1).any())
        AF, AX = opt.archive_F, opt.archive_X
        assert AF.shape[0] <= archive_size
        assert AF.shape[0] >= 1 or not any_finite
        assert AX.shape == (AF.shape[0], 3)
        assert np.isfinite(AF).all()
        assert non_dominated_mask(AF).all()
        assert np.all((lower <= AX) & (upper >= AX))
        # Nothing in this batch or the previous archive dominates a member. (Older solutions
        # may: a bounded archive forgets what truncation removed.)
        everything = np.concatenate((AF, before.reshape(-1, AF.shape[1]), F))
        assert non_dominated_mask(everything)[: AF.shape[0]].all()


def test_crowding_distance_by_hand() -> None:
    # f1 = 0, 1, 3, 4 (range 4), f2 the reverse: interior gaps (3 - 0)/4 and (4 - 1)/4, twice.
    F = np.array([[0.0, 4.0], [1.0, 3.0], [3.0, 1.0], [4.0, 0.0]])
    np.testing.assert_allclose(_crowding_distance(F), [np.inf, 1.5, 1.5, np.inf])
    assert np.isinf(_crowding_distance(F[:2])).all()


@settings(max_examples=at_least(300))
@given(
    F=st.integers(1, 25).flatmap(
        lambda n: st.integers(1, 3).flatmap(
            lambda m: arrays(np.float64, (n, m), elements=st.integers(0, 5).map(float))
        )
    ),
    data=st.data(),
)
def test_incremental_crowding_truncation_equals_recomputation(F: np.ndarray, data) -> None:
    size = data.draw(st.integers(1, F.shape[0]))
    np.testing.assert_array_equal(
        _crowding_truncate(F, size), _crowding_truncate_plain(F, np.arange(F.shape[0]), size)
    )


def test_mopso_truncation_removes_from_the_most_crowded_hypercube() -> None:
    """15 points crowd one hypercube, 5 are alone: cap 10 keeps the 5 and 5 of the crowd."""
    cluster = np.linspace(0.0, 0.01, 15)
    spread = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    f1 = np.concatenate((cluster, spread))
    F = np.column_stack((f1, 1.0 - f1))  # all mutually non-dominated
    opt = MOPSO([0.0], [1.0], n_particles=20, archive_size=10, rng=np.random.default_rng(0))
    X = opt.ask()
    X[:, 0] = f1
    opt.tell(X, F)
    kept = np.sort(opt.archive_F[:, 0])
    assert kept.shape == (10,)
    np.testing.assert_array_equal(kept[-5:], spread)
    assert np.isin(kept[:5], cluster).all()


def test_mopso_leader_roulette_favours_sparse_hypercubes() -> None:
    """Cubes of 1 and 9 members: fitness 10/1 vs 10/9, so the lone member leads 90 % of the time."""
    f1 = np.concatenate((np.linspace(0.0, 0.01, 9), [1.0]))
    F = np.column_stack((f1, 1.0 - f1))
    opt = MOPSO([0.0], [1.0], n_particles=10, rng=np.random.default_rng(0))
    X = opt.ask()
    X[:, 0] = f1
    opt.tell(X, F)
    leaders = np.concatenate([opt._leaders()[:, 0] for _ in range(400)])  # 4000 draws
    share = np.mean(leaders == 1.0)
    assert share == pytest.approx(0.9, abs=0.03)


def test_mopso_mutation_schedule() -> None:
    """pm = (1 - t / (T pM))^1.5: while t < T pM about a fraction pm of the particles get one
    variable redrawn within +/- pm (upper - lower); from t = T pM on, none."""
    lower, upper = np.zeros(4), np.full(4, 2.0)
    opt = MOPSO(lower, upper, n_particles=4000, max_iterations=10, rng=np.random.default_rng(0))
    X = np.full((4000, 4), 1.0)
    opt._iteration = 1  # pm = (1 - 1/5)^1.5
    pm = 0.8**1.5
    changed = opt._mutate(X) != X
    assert changed.sum(axis=1).max() == 1
    assert changed.any(axis=1).mean() == pytest.approx(pm, abs=0.03)
    assert np.abs(opt._mutate(X) - X).max() <= pm * 2.0
    for t in (5, 6, 9):
        opt._iteration = t
        np.testing.assert_array_equal(opt._mutate(X), X)


# ---------------------------------------------------------------------------- ZDT validation


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("problem", "n_var", "evaluations", "threshold"), SMALL_ROWS)
def test_default_algorithm_reaches_hypervolume_small(
    problem: str, n_var: int, evaluations: int, threshold: float, seed: int
) -> None:
    assert _hypervolume(problem, n_var, evaluations, seed, DEFAULT_ALGORITHM) >= threshold


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("problem", "n_var", "evaluations", "threshold"), LARGE_ROWS)
def test_default_algorithm_reaches_hypervolume_large(
    problem: str, n_var: int, evaluations: int, threshold: float, seed: int
) -> None:
    assert _hypervolume(problem, n_var, evaluations, seed, DEFAULT_ALGORITHM) >= threshold


@pytest.mark.parametrize("algorithm", ["mopso", "omopso"])
@pytest.mark.parametrize(("problem", "n_var", "evaluations", "threshold"), SMALL_ROWS)
def test_other_algorithms_reach_the_small_rows(
    problem: str, n_var: int, evaluations: int, threshold: float, algorithm: str
) -> None:
    assert _hypervolume(problem, n_var, evaluations, 0, algorithm) >= threshold


@pytest.mark.slow
def test_plain_mopso_on_zdt1_30_is_recorded_below_the_threshold() -> None:
    """Plain MOPSO as published converges slowly on 30 variables (see the module docstring:
    mean 0.653 over seeds 0-9): it is why SMPSO is the default. Pin the measured band."""
    hv = _hypervolume("zdt1", 30, 25_000, 0, "mopso")
    assert 0.60 < hv < 0.865


def test_default_front_is_close_to_the_true_front() -> None:
    result = minimize(zdt1, np.zeros(3), np.ones(3), evaluations=5_000, seed=0)
    assert result.algorithm == DEFAULT_ALGORITHM
    assert igd(result.F, zdt1_front(1_000)) < 0.01


# ---------------------------------------------------------------------------- random search


def test_random_search_draws_the_same_points_whatever_the_batch_size() -> None:
    """Random search ignores what it is told: k batches of P are the first k P rows of one
    stream of uniform draws in the box, so the swarm size changes nothing."""
    lower, upper = np.array([0.0, -2.0]), np.array([50.0, 3.0])
    small = minimize(
        _shifted,
        lower,
        upper,
        evaluations=600,
        seed=4,
        n_particles=100,
        algorithm="random",
    )
    large = minimize(
        _shifted, lower, upper, evaluations=600, seed=4, n_particles=600, algorithm="random"
    )
    np.testing.assert_array_equal(small.history_X, large.history_X)
    expected = lower + np.random.default_rng(4).random((600, 2)) * (upper - lower)
    np.testing.assert_array_equal(small.history_X, expected)
    np.testing.assert_array_equal(small.F, large.F)


def test_random_search_front_is_the_non_dominated_set_of_its_samples() -> None:
    result = minimize(
        _shifted,
        [0.0, -2.0],
        [50.0, 3.0],
        evaluations=3000,
        seed=0,
        n_particles=250,
        archive_size=10_000,
        algorithm="random",
    )
    keep = non_dominated_mask(result.history_F)
    want = result.history_F[keep]
    want = want[np.lexsort(want.T[::-1])]
    np.testing.assert_array_equal(result.F, want)


def _shifted(X: np.ndarray) -> np.ndarray:
    """A bi-objective test function on the box [0, 50] x [-2, 3]."""
    u = X[:, 0] / 50.0
    v = (X[:, 1] + 2.0) / 5.0
    return np.column_stack([u, 1.0 + v - np.sqrt(u * (1.0 + v))])
