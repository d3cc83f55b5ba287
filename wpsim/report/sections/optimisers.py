"""Which optimiser tunes the gains: MOPSO (the paper's), OMOPSO, SMPSO (wpsim's default) and
plain random search on the paper's tuning problem at equal evaluations, by the hypervolume of
their re-measured fronts over several seeds — from the JSON that ``wpsim tune
--compare-algorithms`` writes (:mod:`wpsim.tune.compare`); and which algorithm ``wpsim tune``
runs by default, and why."""

from __future__ import annotations

from typing import Any

from wpsim.report.context import Context
from wpsim.report.model import Section, Table
from wpsim.report.sections._steps import COMPARE_OPTIMISERS
from wpsim.report.text import first_clause
from wpsim.tune.compare import HV_REFERENCE, AlgorithmComparison, metric_cells
from wpsim.tune.config import DEFAULT_PARTICLES
from wpsim.tune.mopso import ALGORITHM_LABELS, DEFAULT_ALGORITHM

FIGURES: tuple[str, ...] = ()

TITLE = "The optimiser: MOPSO, OMOPSO, SMPSO and random search on the paper's tuning problem"


def build(ctx: Context) -> Section:
    command = ctx.job.step(COMPARE_OPTIMISERS)
    default = (
        f"`wpsim tune` runs {ALGORITHM_LABELS[DEFAULT_ALGORITHM]} with {DEFAULT_PARTICLES} "
        "particles unless told otherwise (`--algorithm`, `--particles`); `--preset paper` runs "
        f"the paper's optimiser, {ALGORITHM_LABELS['mopso']} with 100 particles. The default "
        "swarm size was chosen by hypervolume on the new law's objective (wpsim.tune.run); "
        "with the compiled kernel a swarm of 100 costs per evaluation what one of 1 000 does, "
        "so speed no longer argues for large swarms."
    )
    if not ctx.inputs.optimisers:
        return Section(
            "optimisers",
            TITLE,
            paragraphs=(default,),
            missing=(
                "a comparison of optimisers (the JSON of `wpsim tune --compare-algorithms`; make "
                f"it with `{command}`)",
            ),
            command=command,
        )
    cmp: AlgorithmComparison = ctx.inputs.optimisers[-1]
    rows = cmp.table()
    paragraphs = [_setup_text(cmp), default]
    verdicts = [_verdict(cmp, [r for r in rows if r["controller"] == c]) for c in cmp.controllers]
    paragraphs += verdicts
    tables = tuple(
        _table(cmp, c, [r for r in rows if r["controller"] == c]) for c in cmp.controllers
    )
    return Section(
        "optimisers",
        TITLE,
        paragraphs=tuple(paragraphs),
        tables=tables,
        command=command,
        verdicts=tuple(f"Optimisers: {first_clause(v)}" for v in verdicts),
    )


def _setup_text(cmp: AlgorithmComparison) -> str:
    cfg = cmp.config
    settings = cfg.get("settings") or {}
    evals = {r.evaluations for r in cmp.runs}
    return (
        f"Each controller tuned once per algorithm and seed ({_seeds(cmp.seeds)}) with the same "
        f"budget of {', '.join(str(e) for e in sorted(evals))} evaluations on the same objective "
        f"(eq. 12 and eq. 13 on {cfg.get('scenario', '?')}, dt {settings.get('dt', '?')} s, "
        f"d_T {settings.get('tolerance', '?')} mm, {cfg.get('replicates', '?')} start heading(s) "
        "per evaluation). Each run's final front is re-measured over "
        f"{cmp.validation_replicates} start headings (the optimiser's own front values are its "
        "luckiest draws of a noisy objective) and scored by its hypervolume in one normalisation "
        "per controller, common to every algorithm and seed: each objective min–max normalised "
        "over the reference front (the non-dominated union of every run's re-measured front of "
        f"that controller: its ideal point → 0, its nadir → 1), reference point {HV_REFERENCE}; "
        "IGD = the mean distance from the reference front's points to the nearest point of a "
        "run's front, in the same normalisation. Random search draws uniform gain vectors in the "
        "gain box and keeps their non-dominated set."
    )


def _seeds(seeds: tuple[int, ...]) -> str:
    s = list(seeds)
    if len(s) > 2 and s == list(range(s[0], s[-1] + 1)):
        return f"seeds {s[0]}–{s[-1]}"
    return "seeds " + ", ".join(map(str, s))


def _name(r: dict[str, Any], *, mark: bool = True) -> str:
    """ "SMPSO 100 × 50 (wpsim's default)", "random search, 5000 samples"."""
    iters = -(-r["evaluations"] // r["particles"])
    tail = " (wpsim's default)" if r["default"] and mark else ""
    if r["algorithm"] == "random":
        return f"random search, {r['evaluations']} samples{tail}"
    return f"{r['algorithm'].upper()} {r['particles']} × {iters}{tail}"


def _table(cmp: AlgorithmComparison, controller: str, rows: list[dict[str, Any]]) -> Table:
    body = tuple((_name(r), r["label"], *metric_cells(r)) for r in rows)
    header = (
        "optimiser (particles × iterations)",
        "algorithm",
        "HV re-measured (mean ± sd)",
        "HV min–max",
        "IGD (mean)",
        "HV as tuned (mean)",
        "front size",
        "infeasible evaluations",
        "s per tuning",
        "rank",
    )
    first = rows[0] if rows else {}
    caption = (
        f"{controller}: {len(cmp.seeds)} seeds per optimiser. HV = hypervolume of the "
        "re-measured front (the reference front's own: "
        f"{first.get('union_hv', float('nan')):.4f}); as tuned = of the front as the optimiser "
        "measured it, normalised the same way over those fronts. s per tuning = wall time of "
        "the optimisation (simulation included), mean. Rank by mean HV."
    )
    return Table(
        header, body, align="ll" + "r" * 8, caption=caption, key=f"optimisers-{controller}"
    )


def _verdict(cmp: AlgorithmComparison, rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    ctrl = rows[0]["controller"]
    best = min(rows, key=lambda r: r["rank"])
    text = (
        f"{ctrl}: the best mean hypervolume is {_name(best)}'s, {best['hv_mean']:.4f} ± "
        f"{best['hv_sd']:.4f}"
    )
    dflt = next((r for r in rows if r["default"]), None)
    if dflt is not None and dflt is not best:
        gap = 100.0 * (best["hv_mean"] - dflt["hv_mean"]) / best["hv_mean"]
        text += (
            f"; wpsim's default ({_name(dflt, mark=False)}) ranks {dflt['rank']} of {len(rows)} "
            "with "
            f"{dflt['hv_mean']:.4f} ± {dflt['hv_sd']:.4f} ({gap:.1f} % less) in "
            f"{dflt['seconds']:.2f} s per tuning against {best['seconds']:.2f} s"
        )
    elif dflt is not None:
        text += f", which is wpsim's default ({dflt['seconds']:.2f} s per tuning)"
    paper = next((r for r in rows if r["algorithm"] == "mopso"), None)
    if paper is not None and paper is not best:
        text += (
            f"; the paper's optimiser ({_name(paper)}) gets {paper['hv_mean']:.4f} ± "
            f"{paper['hv_sd']:.4f} (rank {paper['rank']})"
        )
    rnd = next((r for r in rows if r["algorithm"] == "random"), None)
    if rnd is not None:
        text += f"; random search {rnd['hv_mean']:.4f} ± {rnd['hv_sd']:.4f} (rank {rnd['rank']})"
    overlap = [
        r
        for r in rows
        if r is not best and r["hv_max"] >= best["hv_min"] and r["algorithm"] != "random"
    ]
    if overlap:
        text += (
            ". The seeds' ranges of "
            + ", ".join(_name(r) for r in overlap)
            + " overlap the best one's"
        )
    return text + "."
