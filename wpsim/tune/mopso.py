"""Multi-objective particle swarm optimisers (and random search), ask/tell over whole-swarm
arrays.

Three swarm algorithms and a baseline, all minimising every objective inside a box
``lower <= x <= upper`` (:data:`ALGORITHM_LABELS` names them in text):

* :class:`MOPSO` -- Coello Coello, Pulido & Lechuga (2004), "Handling multiple objectives with
  particle swarm optimization", IEEE TEC 8(3):256-279. External repository of non-dominated
  solutions with an adaptive hypercube grid; leaders by roulette wheel over hypercubes with
  fitness ``10 / density``; truncation from the most crowded hypercubes; W = 0.4; the paper's
  mutation whose probability and range shrink as ``(1 - t / (T * pM))^1.5``.
* :class:`OMOPSO` -- Sierra & Coello Coello (2005), "Improving PSO-based multi-objective
  optimization using crowding, mutation and epsilon-dominance", EMO 2005, LNCS 3410:505-519.
  Crowding-distance leader archive, binary-tournament leaders, random W, C1, C2, the swarm split
  in thirds: unmutated / uniform mutation / non-uniform mutation. (The paper's optional
  epsilon-dominance output archive is not implemented: the leader archive is returned.)
* :class:`SMPSO` -- Nebro, Durillo, Garcia-Nieto, Coello Coello, Luna & Alba (2009), "SMPSO: a new
  PSO-based metaheuristic for multi-objective optimization", IEEE MCDM 2009:66-73. OMOPSO's
  archive and leader selection plus the constriction factor (SMPSO eqs. 3-4), velocity bounds
  (SMPSO eqs. 5-6), and polynomial mutation on every sixth particle. Parameters as in the
  authors' jMetal code.
* :class:`RandomSearch` -- the baseline: every batch uniform in the box, independent of what
  was told; the archive is the non-dominated set of everything evaluated, bounded like OMOPSO's.

:func:`minimize` runs one of them for an exact evaluation budget and returns a
:class:`ParetoResult`.

Default algorithm: ``"smpso"``. Measured with :func:`minimize` (100 particles, archive 100),
hypervolume of the returned front with reference point (1.1, 1.1), mean / min over seeds 0-9
(exact fronts: ZDT1 0.8767, ZDT2 0.5433):

=====================  =========  ===============  ===============  ===============
problem, D, evals      threshold  mopso            omopso           smpso
=====================  =========  ===============  ===============  ===============
ZDT1, 3, 5 000         0.86       0.8675 / 0.8665  0.8717 / 0.8715  0.8716 / 0.8715
ZDT2, 3, 5 000         0.53       0.5346 / 0.5337  0.5384 / 0.5383  0.5383 / 0.5381
ZDT1, 30, 25 000       0.865      0.6529 / 0.6089  0.8697 / 0.8686  0.8708 / 0.8705
ZDT2, 30, 25 000       0.53       0.3512 / 0.3344  0.5366 / 0.5362  0.5376 / 0.5371
=====================  =========  ===============  ===============  ===============

OMOPSO and SMPSO pass every row on every seed; SMPSO is the default because its worst case
clears the tightest rows by more (ZDT1-30: 0.8705 against 0.8686 for a threshold of 0.865;
ZDT2-30: 0.5371 against 0.5362), while OMOPSO's lead on the 3-variable rows is 1e-4. Plain
MOPSO, kept as published, passes the 3-variable rows but not the 30-variable ones: with
W = 0.4 and unit acceleration coefficients its 29 distance variables converge slowly (ZDT1,
seed 0: mean ``g`` of the front 1.26 after 25 000 evaluations, 1.06 and hypervolume 0.83 after
100 000; the optimum is ``g = 1``).

Cost of the optimiser itself (objective time excluded), 5 000 evaluations with 100 particles on
the 2-core development machine: about 15 ms (MOPSO), 30 ms (OMOPSO), 40-55 ms (SMPSO).

Conventions: a candidate with any non-finite objective (NaN or +/-inf) is treated as dominated by
every finite one: it never enters the archive and never replaces a finite personal best. Every
random draw comes from the ``np.random.Generator`` passed in, so a seed fixes every byte.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
import numpy.typing as npt

from wpsim._types import F64, I64, B
from wpsim.kernel import fmath
from wpsim.progress import Progress
from wpsim.tune.indicators import non_dominated_mask

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_LABELS",
    "DEFAULT_ALGORITHM",
    "MOPSO",
    "OMOPSO",
    "SMPSO",
    "ParetoResult",
    "RandomSearch",
    "SwarmOptimizer",
    "minimize",
]


# --------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True, slots=True, eq=False)
class ParetoResult:
    """Outcome of :func:`minimize`; all arrays are read-only.

    Attributes:
        X: ``(F, D)`` decision vectors of the final non-dominated archive.
        F: ``(F, M)`` their objectives, sorted by the first objective (ties by the next).
        history_X: ``(E, D)`` every evaluated decision vector, in evaluation order.
        history_F: ``(E, M)`` the objectives returned for them (NaN/inf kept as returned).
        n_evaluations: ``E``, the number of objective evaluations made (the budget).
        n_nonfinite: how many of them had any NaN or infinite objective.
        seed: the integer seed, or None when a Generator was passed.
        algorithm: a key of :data:`ALGORITHMS` (``"mopso"``, ``"omopso"``, ``"smpso"``,
            ``"random"``).
    """

    X: F64
    F: F64
    history_X: F64
    history_F: F64
    n_evaluations: int
    n_nonfinite: int
    seed: int | None
    algorithm: str


class SwarmOptimizer(Protocol):
    """What :func:`minimize` needs from an optimiser: ask/tell over whole-swarm arrays."""

    def ask(self) -> F64:
        """Positions to evaluate next, ``(P, D)``."""
        ...

    def tell(self, X: F64, F: F64) -> None:
        """Objectives ``F`` (n, M) of the first ``n`` asked positions ``X`` (n, D)."""
        ...

    @property
    def archive_X(self) -> F64:
        """``(A, D)`` decision vectors of the non-dominated archive."""
        ...

    @property
    def archive_F(self) -> F64:
        """``(A, M)`` objectives of the non-dominated archive."""
        ...


# --------------------------------------------------------------------------------------------
# Validation and array helpers


def _validate_bounds(lower: npt.ArrayLike, upper: npt.ArrayLike) -> tuple[F64, F64]:
    """Bounds as float64 ``(D,)`` arrays, or a ValueError saying what is wrong and where."""
    lo = np.array(lower, dtype=np.float64)
    hi = np.array(upper, dtype=np.float64)
    if lo.shape != hi.shape:
        raise ValueError(f"lower and upper must have the same shape, got {lo.shape} and {hi.shape}")
    if lo.ndim != 1 or lo.size == 0:
        raise ValueError(f"lower and upper must be 1-D and non-empty, got shape {lo.shape}")
    bad = np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi)))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"bounds must be finite: index {i} has lower={float(lo[i])}, upper={float(hi[i])}"
            f" (non-finite at indices {bad[:10].tolist()})"
        )
    bad = np.flatnonzero(lo >= hi)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"lower must be < upper at every index: index {i} has lower={float(lo[i])}"
            f" >= upper={float(hi[i])} (violated at indices {bad[:10].tolist()})"
        )
    lo.flags.writeable = False
    hi.flags.writeable = False
    return lo, hi


def _check_int(name: str, value: object, minimum: int) -> int:
    """``value`` as an int >= ``minimum``, or a TypeError / ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_probability(name: str, value: float) -> float:
    """``value`` as a float in [0, 1], or a ValueError naming ``name``."""
    p = float(value)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return p


def _finite_key(F: F64) -> F64:
    """Objectives for dominance tests: rows with any non-finite value become all ``+inf``.

    ``+inf`` rows are dominated by every finite row and dominate nothing, and two of them do not
    dominate each other, which is exactly the convention for NaN objectives.
    """
    finite = np.isfinite(F).all(axis=1, keepdims=True)
    return np.where(finite, F, np.inf)


def _dominates(a: F64, b: F64) -> B:
    """Row-wise Pareto dominance ``a[i] < b[i]`` for ``(n, M)`` arrays, as ``(n,)`` bool."""
    return (a <= b).all(axis=1) & (a < b).any(axis=1)


def _merge_non_dominated(AX: F64, AF: F64, CX: F64, CF: F64) -> tuple[F64, F64]:
    """Non-dominated union of an archive ``(AX, AF)`` and finite candidates ``(CX, CF)``.

    Members come first and keep their order; among rows with identical objective vectors only
    the first (so an existing member over a newcomer) is kept.

    Returns:
        ``(X (n, D), F (n, M))`` of the survivors.
    """
    X = np.concatenate((AX, CX))
    F = np.concatenate((AF, CF))
    idx = np.flatnonzero(non_dominated_mask(F))
    if idx.size > 1:
        _, first = np.unique(F[idx], axis=0, return_index=True)
        idx = np.sort(idx[first])
    return X[idx], F[idx]


def _reflect(X: F64, V: F64, lower: F64, upper: F64) -> tuple[F64, F64]:
    """Clip positions to the box and reverse the velocity where a bound was hit.

    MOPSO (2004) step 7c: "the value of the boundary is taken and the velocity is multiplied
    by -1"; OMOPSO and SMPSO's reference code does the same.
    """
    out = np.less(X, lower) | np.greater(X, upper)
    return np.clip(X, lower, upper), np.where(out, -V, V)


def _crowding_distance(F: F64) -> F64:
    """NSGA-II crowding distance (Deb et al. 2002) of ``F`` (n, M), as ``(n,)``.

    Per objective, sort (stably), give the two extremes ``inf`` and every interior point the gap
    between its neighbours divided by the objective's range; sum over objectives.
    """
    n, m = F.shape
    if n <= 2:
        return np.full(n, np.inf)
    d = np.zeros(n)
    gap = np.empty(n)
    for j in range(m):  # M is small; the work per objective is vectorised
        order = np.argsort(F[:, j], kind="stable")
        col = F[order, j]
        span = col[-1] - col[0]
        gap[1:-1] = (col[2:] - col[:-2]) / (span if span > 0 else 1.0)
        gap[0] = gap[-1] = np.inf
        d[order] += gap
    return d


def _crowding_truncate(F: F64, size: int) -> I64:
    """Indices (ascending) of the ``size`` rows kept when crowded rows are dropped one by one.

    Same result as repeatedly removing ``argmin(_crowding_distance(F[kept]))`` (the lowest
    index among ties) and recomputing, as jMetal's CrowdingDistanceArchive does, but
    incremental: removing a row only changes the distances of its neighbours in each
    objective's order, kept as linked lists, so each removal costs O(M) plus one argmin.
    The extremes (distance ``inf``) are never removed unless only extremes are left; then,
    and for ``size <= 2``, the plain recomputation is used.
    """
    n, m = F.shape
    if n <= size:
        return np.arange(n)
    if size <= 2:
        return _crowding_truncate_plain(F, np.arange(n), size)
    order = np.argsort(F, axis=0, kind="stable")  # (n, M)
    cols = np.arange(m)
    prev = np.full((n, m), -1)
    succ = np.full((n, m), -1)
    prev[order[1:], cols] = order[:-1]
    succ[order[:-1], cols] = order[1:]
    span = F[order[-1], cols] - F[order[0], cols]
    span = np.where(span > 0, span, 1.0)
    contrib = np.full((n, m), np.inf)
    inner = order[1:-1]
    contrib[inner, cols] = (F[succ[inner, cols], cols] - F[prev[inner, cols], cols]) / span
    dist = contrib.sum(axis=1)
    prev_l, succ_l, F_l, span_l = prev.tolist(), succ.tolist(), F.tolist(), span.tolist()
    alive = np.ones(n, dtype=bool)
    for _ in range(n - size):
        w = int(np.argmin(dist))
        if dist[w] == np.inf:  # only extremes left: fall back to recomputing
            return _crowding_truncate_plain(F, np.flatnonzero(alive), size)
        alive[w] = False
        dist[w] = np.inf
        pw, sw = prev_l[w], succ_l[w]
        for j in range(m):
            p, q = pw[j], sw[j]  # both exist: w is not an extreme
            succ_l[p][j] = q
            prev_l[q][j] = p
            for k in (p, q):
                if prev_l[k][j] >= 0 and succ_l[k][j] >= 0:
                    contrib[k, j] = (F_l[succ_l[k][j]][j] - F_l[prev_l[k][j]][j]) / span_l[j]
        dist[pw] = contrib[pw].sum(axis=1)  # p and q of every objective, dead rows excluded
        dist[sw] = contrib[sw].sum(axis=1)
        dist[~alive] = np.inf
    return np.flatnonzero(alive)


def _crowding_truncate_plain(F: F64, idx: I64, size: int) -> I64:
    """Reference version of :func:`_crowding_truncate` on the rows ``idx`` (ascending)."""
    while idx.size > size:
        idx = np.delete(idx, int(np.argmin(_crowding_distance(F[idx]))))
    return idx


def _random_in_box(rng: np.random.Generator, n: int, lower: F64, upper: F64) -> F64:
    """``n`` uniform points in the box, ``(n, D)``."""
    return lower + rng.random((n, lower.size)) * (upper - lower)


# --------------------------------------------------------------------------------------------
# Shared ask/tell machinery


class _Swarm:
    """State and ask/tell protocol shared by the three swarms; subclasses supply the moves.

    Position ``X`` (P, D), velocity ``V`` (P, D), personal bests ``pbest_X`` (P, D) with their
    objectives ``pbest_F`` (P, M) (non-finite rows stored as +inf), and the archive
    ``archive_X`` (A, D), ``archive_F`` (A, M). ``_iteration`` counts tells.
    """

    name: ClassVar[str] = ""

    def __init__(
        self,
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
        *,
        n_particles: int,
        archive_size: int,
        max_iterations: int,
        rng: np.random.Generator,
    ) -> None:
        self._lower, self._upper = _validate_bounds(lower, upper)
        self._n_particles = _check_int("n_particles", n_particles, 1)
        self._archive_size = _check_int("archive_size", archive_size, 1)
        self._max_iterations = _check_int("max_iterations", max_iterations, 1)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        d = self._lower.size
        self._X = _random_in_box(rng, self._n_particles, self._lower, self._upper)
        self._V = np.zeros_like(self._X)
        self._pbest_X = self._X.copy()
        self._pbest_F: F64 | None = None
        self._archive_X = np.empty((0, d))
        self._archive_F = np.empty((0, 0))
        self._iteration = 0
        self._awaiting_tell = False

    # -- public protocol ----------------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        """Swarm size ``P``."""
        return self._n_particles

    @property
    def archive_X(self) -> F64:
        """``(A, D)`` decision vectors of the non-dominated archive (a copy)."""
        return self._archive_X.copy()

    @property
    def archive_F(self) -> F64:
        """``(A, M)`` objectives of the non-dominated archive (a copy; ``(0, 0)`` before tell)."""
        return self._archive_F.copy()

    @property
    def personal_best_X(self) -> F64:
        """``(P, D)`` personal-best positions (a copy)."""
        return self._pbest_X.copy()

    @property
    def personal_best_F(self) -> F64:
        """``(P, M)`` personal-best objectives (a copy), non-finite rows stored as +inf.

        ``(P, 0)`` before the first tell.
        """
        if self._pbest_F is None:
            return np.empty((self._n_particles, 0))
        return self._pbest_F.copy()

    def ask(self) -> F64:
        """Move the swarm (except on the first call) and return positions to evaluate.

        Returns:
            ``(P, D)`` positions inside the bounds; a copy the caller may keep or modify.
        """
        if self._awaiting_tell:
            raise RuntimeError("ask() called twice without tell(): tell() the last batch first")
        if self._iteration > 0:
            self._move()
        self._awaiting_tell = True
        return self._X.copy()

    def tell(self, X: npt.ArrayLike, F: npt.ArrayLike) -> None:
        """Report objectives of the last ``ask()``.

        Args:
            X: ``(n, D)`` positions that were evaluated: the first ``n`` rows (1 <= n <= P) of
                what ``ask()`` returned, so a final partial batch can be told.
            F: ``(n, M)`` their objectives; M is fixed by the first call. NaN/inf allowed.
        """
        if not self._awaiting_tell:
            raise RuntimeError("tell() without a preceding ask()")
        Xa = np.asarray(X, dtype=np.float64)
        Fa = np.asarray(F, dtype=np.float64)
        p, d = self._X.shape
        if Xa.ndim != 2 or Xa.shape[1] != d or not 1 <= Xa.shape[0] <= p:
            raise ValueError(f"X must have shape (n, {d}) with 1 <= n <= {p}, got {Xa.shape}")
        n = Xa.shape[0]
        if Fa.ndim != 2 or Fa.shape[0] != n or Fa.shape[1] < 1:
            raise ValueError(f"F must have shape ({n}, M) with M >= 1, got {Fa.shape}")
        if self._pbest_F is not None and Fa.shape[1] != self._pbest_F.shape[1]:
            raise ValueError(
                f"F must have shape ({n}, {self._pbest_F.shape[1]}) like earlier batches,"
                f" got {Fa.shape}"
            )
        key = _finite_key(Fa)
        if self._pbest_F is None:
            self._pbest_F = np.full((p, Fa.shape[1]), np.inf)
            self._archive_F = np.empty((0, Fa.shape[1]))
            self._pbest_X[:n] = Xa
            self._pbest_F[:n] = key
        else:
            replace = self._pbest_replacement(key, self._pbest_F[:n])
            self._pbest_X[:n][replace] = Xa[replace]
            self._pbest_F[:n][replace] = key[replace]
        self._X[:n] = Xa
        finite = np.isfinite(Fa).all(axis=1)
        self._update_archive(Xa[finite], Fa[finite])
        self._iteration += 1
        self._awaiting_tell = False

    # -- hooks --------------------------------------------------------------------------------

    def _move(self) -> None:
        """Update ``self._X`` and ``self._V`` in place of the old arrays (one swarm step)."""
        raise NotImplementedError

    def _update_archive(self, X: F64, F: F64) -> None:
        """Merge finite candidates ``X`` (k, D), ``F`` (k, M) into the archive."""
        raise NotImplementedError

    def _pbest_replacement(self, new: F64, old: F64) -> B:
        """``(n,)`` mask: which personal bests ``old`` (n, M) the new keys ``new`` replace."""
        raise NotImplementedError

    # -- shared pieces ------------------------------------------------------------------------

    @property
    def _progress(self) -> float:
        """Fraction of the iteration budget used, ``t / T`` clipped to [0, 1]."""
        return min(1.0, self._iteration / self._max_iterations)


# --------------------------------------------------------------------------------------------
# MOPSO (Coello Coello, Pulido & Lechuga 2004)


class MOPSO(_Swarm):
    """MOPSO of Coello Coello, Pulido & Lechuga (2004), vectorised over the swarm.

    Step numbers refer to the paper's outline of the main algorithm (steps 1-8, loop 7a-g).

    * 7a, velocity: ``V = W V + R1 (PBEST - X) + R2 (REP[h] - X)``, W = 0.4, R1, R2 ~ U(0, 1)
      per particle and dimension; ``REP[h]`` is a leader chosen per particle by roulette wheel
      over the occupied hypercubes with fitness ``10 / (members in the cube)``, then uniformly
      inside the chosen cube.
    * 7b-c, position ``X += V``, clipped to the bounds with the velocity reversed there.
    * Mutation (the paper's operator and its pseudo-code): with probability
      ``pm = (1 - t / (T pM))^1.5`` a particle has one random variable redrawn uniformly in
      ``x +/- pm (upper - lower)`` (clipped to the bounds); none once ``t >= T pM``. (The
      reference C code, as ported in METCO, uses half that range; the paper is followed.)
    * 7e, repository: non-dominated union of the archive and the new finite solutions. The
      adaptive grid (``grid_divisions`` per objective, PAES-style, as in the reference code:
      cells of width ``(max - min) / (div - 1)``, starting half a cell below the minimum) is
      refit to the archive whenever a member falls outside it, so it expands with the front.
      When over ``archive_size``, members are removed at random from the most crowded cubes,
      one at a time in effect (computed in one pass as a water-filling of the cube counts).
    * 7f, personal best: replaced if the new position dominates it, kept if it dominates the
      new one, otherwise either with probability 1/2.

    Args:
        lower, upper: ``(D,)`` bounds, finite, ``lower < upper``.
        n_particles: swarm size P (paper: 100).
        archive_size: repository capacity (paper: 100).
        grid_divisions: hypercube divisions per objective, >= 2 (paper: 30).
        mutation_rate: pM in [0, 1], the fraction of iterations that mutate (paper: 0.5).
        max_iterations: T, the number of ask/tell cycles planned; used by the mutation schedule.
        rng: source of every random draw.
    """

    name: ClassVar[str] = "mopso"
    inertia: ClassVar[float] = 0.4
    leader_fitness: ClassVar[float] = 10.0  # the paper's x > 1 in fitness = x / density

    def __init__(
        self,
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
        *,
        n_particles: int = 100,
        archive_size: int = 100,
        grid_divisions: int = 30,
        mutation_rate: float = 0.5,
        max_iterations: int = 100,
        rng: np.random.Generator,
    ) -> None:
        super().__init__(
            lower,
            upper,
            n_particles=n_particles,
            archive_size=archive_size,
            max_iterations=max_iterations,
            rng=rng,
        )
        self._divisions = _check_int("grid_divisions", grid_divisions, 2)
        self._mutation_rate = _check_probability("mutation_rate", mutation_rate)
        self._grid_start: F64 | None = None  # (M,) lower edge of the first cell
        self._grid_width: F64 | None = None  # (M,) cell width
        self._density = np.empty(0)  # (A,) members in each archive member's hypercube

    # -- grid ---------------------------------------------------------------------------------

    def _refit_grid(self, F: F64) -> None:
        """Fit the grid to the extent of ``F`` (n, M), half a cell of margin each side."""
        fmin = F.min(axis=0)
        width = (F.max(axis=0) - fmin) / (self._divisions - 1)
        width = np.where(width > 0, width, 1.0)
        self._grid_start = fmin - width / 2
        self._grid_width = width

    def _cells(self, F: F64) -> I64:
        """``(n, M)`` integer cell coordinates of ``F`` (n, M) in the current grid."""
        assert self._grid_start is not None
        assert self._grid_width is not None
        return np.floor((F - self._grid_start) / self._grid_width).astype(np.int64)

    def _cube_ids(self, F: F64) -> tuple[I64, I64]:
        """Hypercube of each row of ``F``, refitting the grid first if a row lies outside.

        Returns:
            ``inverse`` (n,): index of each row's cube among the occupied cubes, and
            ``counts`` (K,): members of each occupied cube.
        """
        cells = None if self._grid_start is None else self._cells(F)
        if cells is None or ((cells < 0) | (cells >= self._divisions)).any():
            self._refit_grid(F)
            cells = np.clip(self._cells(F), 0, self._divisions - 1)
        m = F.shape[1]
        if m * math.log2(self._divisions) < 62:
            flat = np.ravel_multi_index(tuple(cells.T), (self._divisions,) * m)
            _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
        else:
            _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
        return inverse.reshape(-1), counts

    def _thin_crowded_cubes(self, inverse: I64, counts: I64) -> B:
        """Keep ``archive_size`` of the ``n`` members, removing from the most crowded cubes.

        Removing one random member of a most crowded cube until ``archive_size`` remain ends
        with every cube at ``min(count, L)`` except some at ``L - 1``; find that level L, pick
        which cubes drop to ``L - 1`` at random, then keep random members of each cube.

        Args:
            inverse: ``(n,)`` cube index of each member.
            counts: ``(K,)`` members per cube.

        Returns:
            ``(n,)`` bool mask of the members kept.
        """
        n = inverse.size
        remove = n - self._archive_size
        levels = np.arange(counts.max() + 1)
        excess = np.maximum(counts[None, :] - levels[:, None], 0).sum(axis=1)  # (Lmax+1,)
        level = int(np.argmax(excess <= remove))  # >= 1 since excess[0] = n > remove
        target = np.minimum(counts, level)
        extra = remove - int(excess[level])
        if extra > 0:
            at_level = np.flatnonzero(counts >= level)
            target[self._rng.choice(at_level, size=extra, replace=False)] -= 1
        order = np.lexsort((self._rng.random(n), inverse))
        cube_sorted = inverse[order]
        rank = np.arange(n) - np.searchsorted(cube_sorted, cube_sorted, side="left")
        keep = np.zeros(n, dtype=bool)
        keep[order[rank < target[cube_sorted]]] = True
        return keep

    # -- hooks --------------------------------------------------------------------------------

    def _update_archive(self, X: F64, F: F64) -> None:
        AX, AF = _merge_non_dominated(self._archive_X, self._archive_F, X, F)
        if AX.shape[0] == 0:
            return
        inverse, counts = self._cube_ids(AF)
        if AX.shape[0] > self._archive_size:
            keep = self._thin_crowded_cubes(inverse, counts)
            AX, AF = AX[keep], AF[keep]
            inverse, counts = self._cube_ids(AF)
        self._archive_X, self._archive_F = AX, AF
        self._density = counts[inverse].astype(np.float64)

    def _leaders(self) -> F64:
        """``(P, D)`` leader per particle: roulette over cubes (fitness 10 / density).

        Choosing a cube with probability proportional to ``10 / c`` and then one of its ``c``
        members uniformly gives each member probability proportional to ``1 / c^2``. With an
        empty archive (all objectives non-finite so far) leaders are uniform in the box.
        """
        p = self._n_particles
        if self._archive_X.shape[0] == 0:
            return _random_in_box(self._rng, p, self._lower, self._upper)
        weight = self.leader_fitness / self._density**2
        pick = self._rng.choice(weight.size, size=p, p=weight / weight.sum())
        return self._archive_X[pick]

    def _mutate(self, X: F64) -> F64:
        """The paper's mutation on a copy of ``X`` (P, D); see the class docstring."""
        t = self._iteration
        horizon = self._max_iterations * self._mutation_rate
        if t >= horizon:
            return X
        pm = (1.0 - t / horizon) ** 1.5
        p, d = X.shape
        rows = np.arange(p)
        dim = self._rng.integers(d, size=p)
        flip = self._rng.random(p) < pm
        u = self._rng.random(p)
        x = X[rows, dim]
        reach = (self._upper - self._lower)[dim] * pm
        lo = np.maximum(x - reach, self._lower[dim])
        hi = np.minimum(x + reach, self._upper[dim])
        out = X.copy()
        out[rows[flip], dim[flip]] = (lo + u * (hi - lo))[flip]
        return out

    def _move(self) -> None:
        p, d = self._X.shape
        leaders = self._leaders()
        r1 = self._rng.random((p, d))
        r2 = self._rng.random((p, d))
        # Step 7a: VEL = W * VEL + R1 * (PBEST - POP) + R2 * (REP[h] - POP)
        V = self.inertia * self._V + r1 * (self._pbest_X - self._X) + r2 * (leaders - self._X)
        X, V = _reflect(self._X + V, V, self._lower, self._upper)  # steps 7b, 7c
        self._X = self._mutate(X)
        self._V = V

    def _pbest_replacement(self, new: F64, old: F64) -> B:
        coin = self._rng.random(new.shape[0]) < 0.5
        return _dominates(new, old) | (~_dominates(old, new) & coin)


# --------------------------------------------------------------------------------------------
# OMOPSO and SMPSO: crowding-distance archive, binary-tournament leaders


class _CrowdingSwarm(_Swarm):
    """Archive bounded by crowding distance and leaders by binary tournament on it.

    Personal bests are replaced unless they dominate the new position (jMetal's rule for both
    OMOPSO and SMPSO).
    """

    def __init__(
        self,
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
        *,
        n_particles: int = 100,
        archive_size: int = 100,
        mutation_probability: float | None = None,
        max_iterations: int = 100,
        rng: np.random.Generator,
    ) -> None:
        super().__init__(
            lower,
            upper,
            n_particles=n_particles,
            archive_size=archive_size,
            max_iterations=max_iterations,
            rng=rng,
        )
        self._pm = (
            1.0 / self._lower.size
            if mutation_probability is None
            else _check_probability("mutation_probability", mutation_probability)
        )
        self._crowding = np.empty(0)  # (A,)

    def _update_archive(self, X: F64, F: F64) -> None:
        AX, AF = _merge_non_dominated(self._archive_X, self._archive_F, X, F)
        if AX.shape[0] > self._archive_size:
            keep = _crowding_truncate(AF, self._archive_size)
            AX, AF = AX[keep], AF[keep]
        self._archive_X, self._archive_F = AX, AF
        self._crowding = _crowding_distance(AF)

    def _leaders(self) -> F64:
        """``(P, D)`` leader per particle: the less crowded of two distinct random members."""
        p = self._n_particles
        a_size = self._archive_X.shape[0]
        if a_size == 0:
            return _random_in_box(self._rng, p, self._lower, self._upper)
        if a_size == 1:
            return np.repeat(self._archive_X, p, axis=0)
        a = self._rng.integers(a_size, size=p)
        b = (a + self._rng.integers(1, a_size, size=p)) % a_size
        coin = self._rng.random(p) < 0.5
        ca, cb = self._crowding[a], self._crowding[b]
        pick = np.where(ca > cb, a, np.where(cb > ca, b, np.where(coin, a, b)))
        return self._archive_X[pick]

    def _pbest_replacement(self, new: F64, old: F64) -> B:
        return ~_dominates(old, new)

    def _random_coefficients(self, low: float, high: float) -> F64:
        """``(P, 1)`` per-particle coefficients uniform in ``[low, high]``."""
        return self._rng.uniform(low, high, size=(self._n_particles, 1))


class OMOPSO(_CrowdingSwarm):
    """OMOPSO of Sierra & Coello Coello (2005), without the epsilon-dominance output archive.

    * Velocity: ``V = W V + C1 r1 (pbest - X) + C2 r2 (leader - X)`` with, per particle,
      W ~ U(0.1, 0.5), C1, C2 ~ U(1.5, 2.0), r1, r2 ~ U(0, 1); leader by binary tournament on
      crowding distance; position clipped with velocity reversed at the bounds.
    * Mutation on the swarm split in thirds (particle index mod 3): 0 uniform mutation
      ``x += (u - 0.5) * 0.5 (upper - lower)``; 1 non-uniform mutation (Michalewicz)
      ``x += (bound - x) (1 - r^((1 - t/T)^0.5))`` towards a random bound; 2 unmutated. Each
      variable mutates with probability ``mutation_probability`` (default 1/D).

    Args:
        lower, upper: ``(D,)`` bounds, finite, ``lower < upper``.
        n_particles, archive_size: swarm size and leader-archive capacity (paper: 100, 100).
        mutation_probability: per-variable mutation probability, default ``1 / D``.
        max_iterations: T, used by the non-uniform mutation.
        rng: source of every random draw.
    """

    name: ClassVar[str] = "omopso"
    perturbation: ClassVar[float] = 0.5

    def _mutate(self, X: F64) -> F64:
        p, d = X.shape
        span = self._upper - self._lower
        part = np.arange(p)[:, None] % 3
        mutate = self._rng.random((p, d)) < self._pm
        u = self._rng.random((p, d))
        towards_upper = self._rng.random((p, d)) <= 0.5
        r = self._rng.random((p, d))
        uniform = X + (u - 0.5) * self.perturbation * span
        target = np.where(towards_upper, self._upper, self._lower)
        shrink = (1.0 - self._progress) ** self.perturbation
        non_uniform = X + (target - X) * (1.0 - fmath.power(r, shrink))
        mutated = np.where(part == 0, uniform, non_uniform)
        out = np.where(mutate & (part < 2), mutated, X)
        return np.clip(out, self._lower, self._upper)

    def _move(self) -> None:
        w = self._random_coefficients(0.1, 0.5)
        c1 = self._random_coefficients(1.5, 2.0)
        c2 = self._random_coefficients(1.5, 2.0)
        r1 = self._random_coefficients(0.0, 1.0)
        r2 = self._random_coefficients(0.0, 1.0)
        leaders = self._leaders()
        V = w * self._V + c1 * r1 * (self._pbest_X - self._X) + c2 * r2 * (leaders - self._X)
        X, V = _reflect(self._X + V, V, self._lower, self._upper)
        self._X = self._mutate(X)
        self._V = V


class SMPSO(_CrowdingSwarm):
    """SMPSO of Nebro et al. (2009), with the parameters of the authors' jMetal code.

    * Velocity (SMPSO eq. 2) with constriction (SMPSO eqs. 3-4):
      ``V = chi (W V + C1 r1 (pbest - X) + C2 r2 (leader - X))`` with W = 0.1 and, per
      particle, C1, C2 ~ U(1.5, 2.5), r1, r2 ~ U(0, 1);
      ``chi = 2 / (2 - phi - sqrt(phi^2 - 4 phi))`` if ``phi = C1 + C2 > 4`` else 1, taken
      literally as in jMetal (no absolute value, so chi is negative when phi > 4).
    * Velocity bounds (SMPSO eqs. 5-6): ``|V_j| <= (upper_j - lower_j) / 2``.
    * Position ``X += V``, clipped with velocity reversed at the bounds.
    * Polynomial mutation (Deb & Agrawal; distribution index 20, per-variable probability
      ``mutation_probability``, default 1/D) on every sixth particle (index mod 6 == 0).

    Args:
        lower, upper: ``(D,)`` bounds, finite, ``lower < upper``.
        n_particles, archive_size: swarm size and leader-archive capacity (paper: 100, 100).
        mutation_probability: per-variable mutation probability, default ``1 / D``.
        max_iterations: accepted for a common signature; SMPSO has no schedule.
        rng: source of every random draw.
    """

    name: ClassVar[str] = "smpso"
    inertia: ClassVar[float] = 0.1
    distribution_index: ClassVar[float] = 20.0

    def _mutate(self, X: F64) -> F64:
        """Polynomial mutation (jMetal's bounded variant) of the rows with index mod 6 == 0."""
        rows = np.arange(0, X.shape[0], 6)
        sub = X[rows]
        span = self._upper - self._lower
        mutate = self._rng.random(sub.shape) < self._pm
        u = self._rng.random(sub.shape)
        eta1 = self.distribution_index + 1.0
        d1 = (sub - self._lower) / span
        d2 = (self._upper - sub) / span
        low = u <= 0.5
        # powers through libm (fmath.power): numpy's ** rounds differently with AVX-512
        val_low = 2.0 * u + (1.0 - 2.0 * u) * fmath.power(1.0 - d1, eta1)
        val_high = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * fmath.power(1.0 - d2, eta1)
        deltaq = np.where(
            low, fmath.power(val_low, 1.0 / eta1) - 1.0, 1.0 - fmath.power(val_high, 1.0 / eta1)
        )
        mutated = np.clip(sub + deltaq * span, self._lower, self._upper)
        out = X.copy()
        out[rows] = np.where(mutate, mutated, sub)
        return out

    def _move(self) -> None:
        c1 = self._random_coefficients(1.5, 2.5)
        c2 = self._random_coefficients(1.5, 2.5)
        r1 = self._random_coefficients(0.0, 1.0)
        r2 = self._random_coefficients(0.0, 1.0)
        phi = c1 + c2
        root = np.sqrt(np.maximum(phi * phi - 4.0 * phi, 0.0))
        chi = np.where(phi > 4.0, 2.0 / (2.0 - phi - root), 1.0)  # SMPSO eqs. 3-4
        leaders = self._leaders()
        V = chi * (
            self.inertia * self._V
            + c1 * r1 * (self._pbest_X - self._X)
            + c2 * r2 * (leaders - self._X)
        )
        delta = (self._upper - self._lower) / 2.0
        V = np.clip(V, -delta, delta)  # SMPSO eqs. 5-6
        X, V = _reflect(self._X + V, V, self._lower, self._upper)
        self._X = self._mutate(X)
        self._V = V


class RandomSearch(_CrowdingSwarm):
    """Plain random search, the baseline of the swarms: every ``ask()`` returns ``P`` new
    points uniform in the box, whatever was told.

    The archive is the non-dominated set of every finite evaluation, truncated by crowding
    distance to ``archive_size`` like OMOPSO's and SMPSO's (so every algorithm returns a front
    of the same capacity). The points drawn do not depend on ``n_particles``: ``k`` batches of
    ``P`` are the first ``k P`` rows of one stream of uniform draws.

    Args:
        lower, upper: ``(D,)`` bounds, finite, ``lower < upper``.
        n_particles: points per batch.
        archive_size: capacity of the front.
        mutation_probability, max_iterations: accepted for a common signature; unused.
        rng: source of every random draw.
    """

    name: ClassVar[str] = "random"

    def _move(self) -> None:
        self._X = _random_in_box(self._rng, self._n_particles, self._lower, self._upper)


# --------------------------------------------------------------------------------------------
# Driver


ALGORITHMS: dict[str, type[MOPSO] | type[OMOPSO] | type[SMPSO] | type[RandomSearch]] = {
    "mopso": MOPSO,
    "omopso": OMOPSO,
    "smpso": SMPSO,
    "random": RandomSearch,
}
"""The optimisers by name, as accepted by ``minimize(algorithm=...)``."""

ALGORITHM_LABELS: dict[str, str] = {
    "mopso": "MOPSO (Coello Coello, Pulido & Lechuga 2004)",
    "omopso": "OMOPSO (Sierra & Coello Coello 2005)",
    "smpso": "SMPSO (Nebro et al. 2009)",
    "random": "random search (uniform in the gain box)",
}
"""What each algorithm is, for text: the name and the paper that defines it."""

DEFAULT_ALGORITHM = "smpso"
"""The algorithm :func:`minimize` uses unless told otherwise (see the module docstring)."""


def minimize(
    f: Callable[[F64], npt.ArrayLike],
    lower: npt.ArrayLike,
    upper: npt.ArrayLike,
    *,
    evaluations: int,
    seed: int | np.random.Generator,
    n_particles: int = 100,
    archive_size: int = 100,
    algorithm: str = DEFAULT_ALGORITHM,
    progress: Progress | None = None,
) -> ParetoResult:
    """Minimise the objectives of ``f`` in a box with exactly ``evaluations`` evaluations.

    Args:
        f: vectorised objective, ``f(X (n, D)) -> F (n, M)``; called with a copy of at most
            ``n_particles`` rows at a time (fewer for the last batch). NaN/inf objectives are
            allowed and mark a candidate as worse than every finite one.
        lower, upper: ``(D,)`` finite bounds with ``lower < upper``.
        evaluations: exact number of rows evaluated, >= 1.
        seed: integer seed or a Generator (then ``result.seed`` is None).
        n_particles: swarm size P, >= 1.
        archive_size: capacity of the non-dominated archive, >= 1.
        algorithm: a key of :data:`ALGORITHMS`.
        progress: counts the evaluations (its total is set to ``evaluations``; updated after
            each batch). The caller closes it.

    Returns:
        A :class:`ParetoResult` whose front is the optimiser's final archive.

    Raises:
        ValueError / TypeError before any evaluation for bad bounds, budget, swarm size,
        archive size or algorithm name; ValueError when ``f`` returns the wrong shape.
    """
    lo, hi = _validate_bounds(lower, upper)
    evaluations = _check_int("evaluations", evaluations, 1)
    n_particles = _check_int("n_particles", n_particles, 1)
    archive_size = _check_int("archive_size", archive_size, 1)
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {sorted(ALGORITHMS)}")
    if not callable(f):
        raise TypeError(f"f must be callable, got {type(f).__name__}")
    if progress is not None and not isinstance(progress, Progress):
        raise TypeError(
            f"progress must be a wpsim.progress.Progress or None, got {type(progress).__name__}"
        )
    if isinstance(seed, np.random.Generator):
        rng, seed_value = seed, None
    else:
        seed_value = _check_int("seed", seed, 0)
        rng = np.random.default_rng(seed_value)

    opt = ALGORITHMS[algorithm](
        lo,
        hi,
        n_particles=n_particles,
        archive_size=archive_size,
        max_iterations=math.ceil(evaluations / n_particles),
        rng=rng,
    )
    batches_X: list[F64] = []
    batches_F: list[F64] = []
    n_objectives: int | None = None
    done = 0
    if progress is not None:
        progress.total = evaluations
        progress.update(0, force=True)
    while done < evaluations:
        X = opt.ask()[: evaluations - done]
        F = _objectives(f(X.copy()), X.shape[0], n_objectives)
        n_objectives = F.shape[1]
        opt.tell(X, F)
        batches_X.append(X)
        batches_F.append(F)
        done += X.shape[0]
        if progress is not None:
            progress.update(done)
    return _result(opt, np.concatenate(batches_X), np.concatenate(batches_F), seed_value, algorithm)


def _objectives(value: npt.ArrayLike, n: int, n_objectives: int | None) -> F64:
    """``f``'s answer for ``n`` candidates as an ``(n, M)`` float64 array; ValueError for another
    shape, or an M other than ``n_objectives`` (that of the earlier calls; None: the first)."""
    F = np.asarray(value, dtype=np.float64)
    expected = f"({n}, {'M' if n_objectives is None else n_objectives})"
    if F.ndim != 2 or F.shape[0] != n or F.shape[1] < 1:
        raise ValueError(
            f"objective returned shape {F.shape}, expected {expected}:"
            " one row of objectives per candidate"
        )
    if n_objectives is not None and F.shape[1] != n_objectives:
        raise ValueError(
            f"objective returned shape {F.shape}, expected {expected}:"
            " the number of objectives changed between calls"
        )
    return F


def _result(
    opt: MOPSO | OMOPSO | SMPSO | RandomSearch,
    history_X: F64,
    history_F: F64,
    seed: int | None,
    algorithm: str,
) -> ParetoResult:
    """The :class:`ParetoResult` of a finished run: ``opt``'s archive sorted by the objectives
    (lexicographically), every evaluation ``(E, D)``, ``(E, M)``; all arrays read-only."""
    front_X, front_F = opt.archive_X, opt.archive_F
    order = np.lexsort(front_F.T[::-1])
    arrays = (front_X[order], front_F[order], history_X, history_F)
    for arr in arrays:
        arr.flags.writeable = False
    return ParetoResult(
        X=arrays[0],
        F=arrays[1],
        history_X=history_X,
        history_F=history_F,
        n_evaluations=history_X.shape[0],
        n_nonfinite=int((~np.isfinite(history_F).all(axis=1)).sum()),
        seed=seed,
        algorithm=algorithm,
    )
