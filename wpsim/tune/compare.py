"""The optimisers compared on the paper's tuning problem at equal evaluations.

:func:`compare_algorithms` tunes each controller once per (variant, seed), a *variant* being an
algorithm of :data:`wpsim.tune.mopso.ALGORITHMS` with a swarm size (:class:`Variant`), every
run with the same budget of evaluations on the same objective (by default the paper's: eq. 12
and eq. 13 on the 3π/4 turn, :class:`~wpsim.tune.config.TuneConfig`). Each run's final front
is then re-measured over ``validation_replicates`` start headings
(:func:`~wpsim.tune.run.remeasure_front`): the optimiser's own front values are its luckiest
draws of a noisy objective (the closed loop chatters), so an algorithm that resamples near the
front would look better than it is on them.

:meth:`AlgorithmComparison.table` scores every run by the hypervolume of its front in one
normalisation common to every algorithm and seed of a controller: each objective min–max
normalised over the *reference front*, the non-dominated points of the union of all the runs'
fronts of that controller (its ideal point → 0, its nadir → 1), reference point
:data:`HV_REFERENCE` (1.1, 1.1), so that a point worse than 1.1 × the reference front's nadir in
an objective adds nothing and a poor front cannot stretch the scale — separately for the
re-measured fronts and for the fronts as the optimisers measured them — and summarises them per
variant over the seeds (mean, standard deviation, min, max), with the wall time per tuning.

:meth:`AlgorithmComparison.write` saves everything (each run's front and re-measured front,
counts, timings, the configuration) as one JSON file that :func:`read_comparison` reads back;
the report computes its table from that file alone.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wpsim._types import F64
from wpsim.progress import Progress
from wpsim.tune.config import DEFAULT_PARTICLES, TuneConfig
from wpsim.tune.indicators import hypervolume_2d, igd, non_dominated_mask
from wpsim.tune.mopso import ALGORITHM_LABELS, ALGORITHMS, DEFAULT_ALGORITHM
from wpsim.tune.objective import OBJECTIVES

__all__ = [
    "DEFAULT_SEEDS",
    "DEFAULT_VARIANTS",
    "FILE_NAME",
    "HV_REFERENCE",
    "KIND",
    "AlgorithmComparison",
    "AlgorithmRun",
    "Variant",
    "compare_algorithms",
    "parse_variants",
    "read_comparison",
]

#: The ``kind`` of the JSON file, which tells it from a tuning summary.
KIND = "wpsim.tune.compare-algorithms"
#: Version of the JSON layout.
VERSION = 1
#: File name of the comparison in the output directory.
FILE_NAME = "compare-algorithms.json"
#: Reference point of the hypervolumes, after min-max normalisation.
HV_REFERENCE: tuple[float, float] = (1.1, 1.1)
#: Seeds of a comparison unless given (spread over 10 seeds).
DEFAULT_SEEDS: tuple[int, ...] = tuple(range(10))


@dataclass(frozen=True, slots=True)
class Variant:
    """An optimiser setting: ``algorithm`` (a key of :data:`~wpsim.tune.mopso.ALGORITHMS`) and
    ``particles``, the swarm size (evaluations per iteration; for random search only the batch
    size, which changes none of its points)."""

    algorithm: str
    particles: int

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        if isinstance(self.particles, bool) or not isinstance(self.particles, int):
            raise ValueError(f"particles must be a whole number, got {self.particles!r}")
        if self.particles < 1:
            raise ValueError(f"particles must be >= 1, got {self.particles}")

    @property
    def label(self) -> str:
        """``"smpso 1000"``: the algorithm and the swarm size."""
        return f"{self.algorithm} {self.particles}"

    @property
    def is_default(self) -> bool:
        """What ``wpsim tune`` runs without ``--algorithm`` and ``--particles``."""
        return self.algorithm == DEFAULT_ALGORITHM and self.particles == DEFAULT_PARTICLES


#: The comparison's variants unless given: the three swarms at the paper's swarm size (100
#: particles × 50 iterations for 5 000 evaluations; SMPSO 100 is ``wpsim tune``'s default),
#: SMPSO with 1 000 particles × 5 iterations (the default before the compiled kernel made
#: small swarms as cheap per evaluation as large ones) and random search.
DEFAULT_VARIANTS: tuple[Variant, ...] = tuple(
    dict.fromkeys(
        (
            Variant("mopso", 100),
            Variant("omopso", 100),
            Variant("smpso", 100),
            Variant(DEFAULT_ALGORITHM, DEFAULT_PARTICLES),
            Variant("smpso", 1000),
            Variant("random", 100),
        )
    )
)


def parse_variants(text: str, *, particles: int = 100) -> tuple[Variant, ...]:
    """Variants from ``"mopso:100,smpso:1000,random"``: ALGORITHM or ALGORITHM:PARTICLES,
    comma-separated; ``particles`` where a count is not given. Raises ValueError naming the
    bad item."""
    out: list[Variant] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            raise ValueError(f"expected ALGORITHM[:PARTICLES],... without empty items: {text!r}")
        name, _, count = item.partition(":")
        try:
            p = int(count) if count else particles
        except ValueError:
            raise ValueError(f"{item!r}: the swarm size must be a whole number") from None
        try:
            variant = Variant(name.strip(), p)
        except ValueError as exc:
            raise ValueError(f"{item!r}: {exc}") from None
        if variant in out:
            raise ValueError(f"{item!r} is listed twice")
        out.append(variant)
    return tuple(out)


@dataclass(frozen=True, slots=True, eq=False)
class AlgorithmRun:
    """One tuning of the comparison.

    Attributes:
        controller: the controller tuned.
        variant: algorithm and swarm size.
        seed: the optimiser's seed.
        evaluations: evaluations made (the budget).
        n_nonfinite: of them, infeasible (did not arrive, or diverged).
        front_X: (A, K) gains of the final front; front_F: (A, 2) their objectives as the
            optimiser measured them (eq. 12 mm, eq. 13 mm/s).
        remeasured_F: (A, 2) the same gains re-measured over the comparison's
            ``validation_replicates`` start headings (NaN where a run diverged).
        seconds: wall time of the optimisation (simulation included), s.
    """

    controller: str
    variant: Variant
    seed: int
    evaluations: int
    n_nonfinite: int
    front_X: F64
    front_F: F64
    remeasured_F: F64
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "algorithm": self.variant.algorithm,
            "particles": self.variant.particles,
            "seed": self.seed,
            "evaluations": self.evaluations,
            "n_nonfinite": self.n_nonfinite,
            "front_X": self.front_X.tolist(),
            "front_F": _rows(self.front_F),
            "remeasured_F": _rows(self.remeasured_F),
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AlgorithmRun:
        fx = np.array(d["front_X"], dtype=np.float64)
        return cls(
            controller=str(d["controller"]),
            variant=Variant(str(d["algorithm"]), int(d["particles"])),
            seed=int(d["seed"]),
            evaluations=int(d["evaluations"]),
            n_nonfinite=int(d["n_nonfinite"]),
            front_X=fx.reshape(len(d["front_X"]), -1) if fx.size else np.empty((0, 0)),
            front_F=_array(d["front_F"]),
            remeasured_F=_array(d["remeasured_F"]),
            seconds=float(d["seconds"]),
        )


def _rows(F: F64) -> list[list[float | None]]:
    return [[None if not math.isfinite(v) else float(v) for v in row] for row in F.tolist()]


def _array(rows: list[list[float | None]]) -> F64:
    a = np.array([[math.nan if v is None else v for v in row] for row in rows], dtype=np.float64)
    return a.reshape(-1, 2)


def _scores(fronts: Sequence[F64]) -> tuple[F64, F64, F64, F64, float]:
    """Hypervolume and IGD of each front (finite rows), each objective min-max normalised over
    the reference front (the non-dominated union of all of them: its ideal point → 0, its
    nadir → 1), HV reference point :data:`HV_REFERENCE`; the normalisation's (lo, span); and
    the reference front's own hypervolume."""
    finite = [F[np.isfinite(F).all(axis=1)] for F in fronts]
    union = np.concatenate([F for F in finite if F.size] or [np.empty((0, 2))])
    if union.shape[0] == 0:
        n = len(fronts)
        return np.zeros(n), np.full(n, np.inf), np.zeros(2), np.ones(2), 0.0
    union = union[non_dominated_mask(union)]
    lo = union.min(axis=0)
    span = union.max(axis=0) - lo
    span = np.where(span > 0, span, 1.0)
    ref = (union - lo) / span
    hv = np.array([hypervolume_2d((F - lo) / span, HV_REFERENCE) for F in finite])
    dist = np.array([igd((F - lo) / span, ref) for F in finite])
    return hv, dist, lo, span, hypervolume_2d(ref, HV_REFERENCE)


def metric_cells(row: dict[str, Any]) -> list[str]:
    """A row of :meth:`AlgorithmComparison.table` as table cells: HV mean ± sd, HV min–max, IGD,
    HV as tuned, front size, infeasible share, seconds per tuning, rank."""
    r = row
    return [
        f"{r['hv_mean']:.4f} ± {r['hv_sd']:.4f}",
        f"{r['hv_min']:.4f}–{r['hv_max']:.4f}",
        f"{r['igd_mean']:.4g}",
        f"{r['hv_tuned_mean']:.4f}",
        f"{r['front_size']:.0f}",
        f"{100 * r['infeasible']:.1f} %",
        f"{r['seconds']:.2f}",
        str(r["rank"]),
    ]


@dataclass(frozen=True, slots=True, eq=False)
class AlgorithmComparison:
    """What :func:`compare_algorithms` returns (and :func:`read_comparison` reads back).

    Attributes:
        runs: every tuning, by controller, variant, seed.
        config: the tuning they share (:meth:`TuneConfig.to_dict`, without controller,
            algorithm, swarm size and seed).
        validation_replicates: start headings of the re-measured fronts.
        path: the file it was read from (None if not read).
    """

    runs: tuple[AlgorithmRun, ...]
    config: dict[str, Any]
    validation_replicates: int
    path: str | None = None

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.controller for r in self.runs))

    @property
    def variants(self) -> tuple[Variant, ...]:
        return tuple(dict.fromkeys(r.variant for r in self.runs))

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(dict.fromkeys(r.seed for r in self.runs))

    def table(self) -> list[dict[str, Any]]:
        """One row per (controller, variant), in run order: ``controller``, ``algorithm``,
        ``particles``, ``label`` (:data:`~wpsim.tune.mopso.ALGORITHM_LABELS`), ``default``
        (what ``wpsim tune`` runs by default), ``seeds``, ``evaluations``; ``hv`` (the
        re-measured fronts' hypervolumes, one per seed, in the controller's common
        normalisation) and its ``hv_mean``, ``hv_sd``, ``hv_min``, ``hv_max``; ``igd_mean`` and
        ``igd_sd``, the inverted generational distance of the re-measured fronts to the
        reference front in the same normalisation (0 = on it); ``hv_tuned_*``
        the same for the fronts as the optimisers measured them; ``front_size`` (mean),
        ``infeasible`` (mean share of the evaluations), ``seconds`` (mean wall time per
        tuning); ``rank`` (by ``hv_mean``, 1 = best, per controller); ``union_hv``, the
        hypervolume of the reference front (the non-dominated union of every re-measured front
        of the controller: the best any run could reach); ``scale_lo`` and ``scale_span``, the
        normalisation (mm, mm/s)."""
        out: list[dict[str, Any]] = []
        for ctrl in self.controllers:
            mine = [r for r in self.runs if r.controller == ctrl]
            hv, dist, lo, span, union_hv = _scores([r.remeasured_F for r in mine])
            hv_t = _scores([r.front_F for r in mine])[0]
            rows = []
            for v in dict.fromkeys(r.variant for r in mine):
                idx = [i for i, r in enumerate(mine) if r.variant == v]
                runs = [mine[i] for i in idx]
                h, ht = hv[idx], hv_t[idx]
                rows.append(
                    {
                        "controller": ctrl,
                        "algorithm": v.algorithm,
                        "particles": v.particles,
                        "label": ALGORITHM_LABELS[v.algorithm],
                        "default": v.is_default,
                        "seeds": [r.seed for r in runs],
                        "evaluations": runs[0].evaluations,
                        "hv": h.tolist(),
                        "hv_mean": float(h.mean()),
                        "hv_sd": float(h.std(ddof=1)) if h.size > 1 else 0.0,
                        "hv_min": float(h.min()),
                        "hv_max": float(h.max()),
                        "igd_mean": float(dist[idx].mean()),
                        "igd_sd": float(dist[idx].std(ddof=1)) if h.size > 1 else 0.0,
                        "hv_tuned_mean": float(ht.mean()),
                        "hv_tuned_sd": float(ht.std(ddof=1)) if ht.size > 1 else 0.0,
                        "hv_tuned_min": float(ht.min()),
                        "front_size": float(np.mean([r.front_F.shape[0] for r in runs])),
                        "infeasible": float(
                            np.mean([r.n_nonfinite / max(r.evaluations, 1) for r in runs])
                        ),
                        "seconds": float(np.mean([r.seconds for r in runs])),
                        "union_hv": float(union_hv),
                        "scale_lo": lo.tolist(),
                        "scale_span": span.tolist(),
                    }
                )
            order = sorted(range(len(rows)), key=lambda i: -rows[i]["hv_mean"])
            for rank, i in enumerate(order, start=1):
                rows[i]["rank"] = rank
            out += rows
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": KIND,
            "version": VERSION,
            "objectives": list(OBJECTIVES),
            "hv_reference": list(HV_REFERENCE),
            "validation_replicates": self.validation_replicates,
            "config": self.config,
            "runs": [r.to_dict() for r in self.runs],
        }

    def write(self, directory: str | os.PathLike[str]) -> Path:
        """Write :data:`FILE_NAME` into ``directory`` (as ``*.partial``, then renamed)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        path = d / FILE_NAME
        part = path.with_name(path.name + ".partial")
        part.write_text(json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")
        part.replace(path)
        return path

    def text(self) -> str:
        """The table per controller, as text."""
        from wpsim.textformat import text_table

        blocks = []
        rows = self.table()
        for ctrl in self.controllers:
            mine = [r for r in rows if r["controller"] == ctrl]
            body = [
                [
                    f"{r['algorithm']} {r['particles']}" + (" (default)" if r["default"] else ""),
                    *metric_cells(r),
                ]
                for r in mine
            ]
            head = [
                "variant",
                "HV re-measured",
                "min–max",
                "IGD",
                "HV as tuned",
                "front",
                "infeasible",
                "s/tuning",
                "rank",
            ]
            blocks.append(
                f"{ctrl}: {mine[0]['evaluations']} evaluations per tuning, seeds "
                f"{_seed_text(mine[0]['seeds'])}; reference front (all re-measured fronts): HV "
                f"{mine[0]['union_hv']:.4f}\n" + text_table(head, body, align="lrrrrrrrr")
            )
        blocks.append(
            "HV = hypervolume, each objective min-max normalised over the reference front (the "
            "non-dominated union of all the runs' fronts of the controller), reference point "
            f"{HV_REFERENCE}; IGD = mean distance from the reference front's points to the "
            "nearest point of a front, same normalisation; re-measured over "
            f"{self.validation_replicates} start headings; mean ± sd over the seeds."
        )
        return "\n\n".join(blocks)


def _seed_text(seeds: Sequence[int]) -> str:
    s = list(seeds)
    if len(s) > 2 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}–{s[-1]}"
    return ", ".join(map(str, s))


def read_comparison(path: str | os.PathLike[str]) -> AlgorithmComparison:
    """The comparison written by :meth:`AlgorithmComparison.write`. Raises ValueError naming
    the file if it is not one."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a comparison of optimisers (JSON: {exc})") from None
    if not is_comparison(data):
        raise ValueError(f"{path}: not a comparison of optimisers (kind is not {KIND!r})")
    try:
        runs = tuple(AlgorithmRun.from_dict(r) for r in data["runs"])
        return AlgorithmComparison(
            runs=runs,
            config=dict(data.get("config") or {}),
            validation_replicates=int(data["validation_replicates"]),
            path=os.fspath(path),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: malformed comparison of optimisers ({exc})") from None


def is_comparison(data: object) -> bool:
    """``data`` (parsed JSON) is a comparison written by :meth:`AlgorithmComparison.write`."""
    return isinstance(data, dict) and data.get("kind") == KIND


def compare_algorithms(
    base: TuneConfig,
    variants: Sequence[Variant] = DEFAULT_VARIANTS,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    *,
    controllers: Sequence[str] | None = None,
    progress: Progress | None = None,
) -> AlgorithmComparison:
    """Tune each of ``controllers`` (default: ``base.controller``) once per variant and seed,
    everything else as ``base`` (objective, paths, budget, settings), and re-measure each
    front over ``base.validation_replicates`` start headings.

    Every configuration is checked (:meth:`TuneConfig.resolve`) before the first simulation.
    ``progress`` counts tunings and is closed at the end.
    """
    from wpsim.tune.run import remeasure_front, tune

    if not variants:
        raise ValueError("give at least one algorithm to compare")
    if not seeds:
        raise ValueError("give at least one seed")
    names = (base.controller,) if controllers is None else tuple(controllers)
    configs = [
        dataclasses.replace(
            base, controller=c, algorithm=v.algorithm, n_particles=v.particles, seed=int(s)
        )
        for c in names
        for v in variants
        for s in seeds
    ]
    for cfg in configs:
        cfg.resolve()  # every check (and cost) before the first simulation
    progress = Progress.quiet() if progress is None else progress
    progress.total = len(configs)
    progress.update(0, force=True)
    runs: list[AlgorithmRun] = []
    for i, cfg in enumerate(configs):
        progress.note(f"{cfg.controller}: {cfg.algorithm} {cfg.n_particles}, seed {cfg.seed}")
        result = tune(cfg)
        seconds = result.timings["total"]
        remeasured = remeasure_front(result)
        runs.append(
            AlgorithmRun(
                controller=result.controller,
                variant=Variant(cfg.algorithm, cfg.n_particles),
                seed=cfg.seed,
                evaluations=result.pareto.n_evaluations,
                n_nonfinite=result.pareto.n_nonfinite,
                front_X=np.array(result.front_X),
                front_F=np.array(result.front_F),
                remeasured_F=np.asarray(remeasured, dtype=np.float64),
                seconds=float(seconds),
            )
        )
        progress.update(i + 1)
    progress.note("")
    progress.close()
    shared = base.to_dict()
    for key in ("controller", "algorithm", "n_particles", "seed"):
        shared.pop(key, None)
    return AlgorithmComparison(
        runs=tuple(runs), config=shared, validation_replicates=base.validation_replicates
    )
