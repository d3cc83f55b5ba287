"""``wpsim tune``: tune a controller's gains with a multi-objective particle swarm (Sec. III).

The swarm is SMPSO (Nebro et al. 2009) with 100 particles × 50 iterations unless told
otherwise; ``--preset paper`` (= ``--algorithm mopso --particles 100``) runs the paper's setting,
MOPSO of Coello Coello, Pulido & Lechuga (2004) for 5 000 evaluations; ``--algorithm`` also takes
omopso and random (plain random search). ``--compare-algorithms`` tunes with several of them at
equal evaluations over several seeds and compares their fronts by hypervolume
(:mod:`wpsim.tune.compare`).

Examples::

    wpsim tune --controller new --evaluations 5000 --seed 0
    wpsim tune --controller standard --bounds 0:50,0:50,0:50 --replicates 4
    wpsim tune --controller new --scenario random --n-paths 32 --test-paths 64 --path-seed 1
    wpsim tune --controller standard --sweep data/sweeps/paper.toml
    wpsim tune --compare                    # both paper controllers, fronts compared (Fig. 5)
    wpsim tune --controller new --seeds 0:5     # spread of point A over seeds 0 to 4
    wpsim tune my-tuning.toml --seed 3      # a tuning file, one key overridden by a flag
    wpsim tune --preset paper               # the paper's optimiser: MOPSO, 100 x 50
    wpsim tune --compare --compare-algorithms --seeds 0:10  # MOPSO, OMOPSO, SMPSO, random
    wpsim tune --controller new --robot-model realistic --noise-replicates 4

Minimises eq. 12 (mean cross-track error, mm) and eq. 13 (mean velocity error, mm/s) over the
gain box (default: the controller's ``gain_bounds``, Table I), by default on the paper's 3π/4
turn; prints the Pareto front and point A, re-measured; writes a JSON summary and an MCAP log
into ``--out``. The flags are the keys of :class:`wpsim.tune.config.TuneKeys` (a tuning file's
keys; a flag overrides the file's), with ``--compare``, ``--compare-algorithms``, ``--seeds``,
``--json``, ``--rows``, ``--no-log`` and ``--progress``, which repeat the tuning or shape the
output. Tuning files, the output and the cost estimate (``--allow-large``): docs/tuning.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from wpsim import configfile
from wpsim.commands import _common
from wpsim.configfile import Key, positional, switch
from wpsim.controllers import get
from wpsim.options import PROGRESS, in_group
from wpsim.progress import Progress
from wpsim.sweep.keys import SEEDS_SYNTAX, parse_seeds
from wpsim.textformat import plural, text_table
from wpsim.tune.compare import (
    DEFAULT_SEEDS,
    DEFAULT_VARIANTS,
    FILE_NAME,
    compare_algorithms,
    parse_variants,
)
from wpsim.tune.config import DEFAULT_PARTICLES, TUNE_TIME_FACTOR, TuneConfig, TuneKeys
from wpsim.tune.mopso import ALGORITHM_LABELS, DEFAULT_ALGORITHM
from wpsim.tune.run import (
    TuneResult,
    compare_fronts,
    outputs,
    remeasure_front,
    seed_spread,
    tune,
)

#: Controllers tuned by ``--compare``, in the order of the comparison.
COMPARE: tuple[str, str] = ("new", "standard")

HELP = "tune a controller's gains (a multi-objective swarm, SMPSO by default, on eq. 12 and eq. 13)"
DESCRIPTION = (
    "Tune a controller's gains with a multi-objective particle swarm (by default "
    f"{ALGORITHM_LABELS[DEFAULT_ALGORITHM]} with {DEFAULT_PARTICLES} particles; --preset paper: "
    f"{ALGORITHM_LABELS['mopso']} with 100, the paper's optimiser), minimising eq. 12 (mean "
    "cross-track error, mm) and eq. 13 (mean velocity error, mm/s), by default on the paper's "
    "3pi/4 turn within the controller's gain bounds (Table I). Prints the Pareto front and "
    "point A (least mean square of the objectives, min-max normalised over the front), and "
    "writes a JSON summary and an MCAP log of every evaluation. A tuning file (TOML) uses the "
    "flag names as keys; flags override it."
)
EPILOG = (
    f"t_max defaults to {TUNE_TIME_FACTOR:g} x the longest training path / v_r (50 s on the "
    "3pi/4 turn): a slower run has eq. 13 >= v_r (1 - distance travelled / (2 x length))."
)


def _seed_list(value: object) -> tuple[int, ...]:
    """Optimiser seeds >= 0 in the one seed syntax (:data:`wpsim.sweep.keys.SEEDS_SYNTAX`)."""
    seeds = tuple(parse_seeds(value))
    if not seeds:
        raise ValueError(f"expected at least one seed, got {value!r}")
    if min(seeds) < 0:
        raise ValueError(f"seeds must be >= 0, got {value!r}")
    return seeds


def _variants(value: object) -> str:
    """The list of ``--compare-algorithms``, checked; built once --particles is known."""
    parse_variants(str(value))
    return str(value)


_DEFAULT_VARIANTS = ",".join(f"{v.algorithm}:{v.particles}" for v in DEFAULT_VARIANTS)
_FILE = positional(
    "config",
    "TUNE.toml",
    "tuning file; its keys are the flags below (without --), but for --compare, "
    "--compare-algorithms, --seeds, --json, --rows, --no-log and --progress",
)
#: The flags that are not keys of a tuning file, after the key they follow in ``--help``.
_FLAGS_ONLY = {
    "controller": (
        switch(
            "compare",
            "tune both paper controllers (new, standard) and compare their fronts as Fig. 5 "
            "does: hypervolume in a common normalisation and distance to the origin",
            group="what to tune",
        ),
    ),
    "seed": (
        Key(
            f"run once per seed ({SEEDS_SYNTAX}; e.g. 0:5 for 0 to 4) and report the spread of "
            "point A",
            _seed_list,
            name="seeds",
            dest="seeds",
            metavar="LIST",
            group="optimiser",
            exclusive="seed",
        ),
    ),
    "algorithm": (
        Key(
            "tune once per algorithm (ALGO[:PARTICLES], comma-separated; default "
            f"{_DEFAULT_VARIANTS}) and seed (--seeds, default "
            f"{DEFAULT_SEEDS[0]}:{DEFAULT_SEEDS[-1] + 1}) at equal evaluations, re-measure each "
            "front and compare them by hypervolume; writes <out>/compare-algorithms.json",
            _variants,
            name="compare-algorithms",
            dest="compare_algorithms",
            metavar="ALGO[:P],...",
            nargs="?",
            const=_DEFAULT_VARIANTS,
            group="optimiser",
        ),
    ),
    "out": (
        switch(
            "plan",
            "print what each tuning would run (evaluations, runs, robot-steps, estimated time "
            "and bytes) and exit without simulating",
            group="output",
        ),
        switch("no-log", "write no files", group="output"),
        switch(
            "force",
            "overwrite the summary and log of an earlier tuning (default: refuse)",
            group="output",
        ),
        switch("json", "print JSON instead of text", group="output"),
        Key(
            "print at most N rows of each front, spread evenly, plus A (default: all)",
            lambda v: configfile.whole(v, 2),
            name="rows",
            dest="rows",
            metavar="N",
            group="output",
        ),
        *in_group((PROGRESS,), "output"),
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``wpsim tune``: the keys of :class:`TuneKeys` and the flags that repeat
    the tuning or shape the output; every default is None (given or not is what counts)."""
    flags = configfile.inserted(TuneKeys.flags(), _FLAGS_ONLY)
    configfile.add_flags(parser, (_FILE, *flags), given=True)


def configs_from_args(args: argparse.Namespace) -> list[TuneConfig]:
    """One :class:`TuneConfig` per (controller, seed) asked for, each fully checked."""
    flags = TuneKeys.from_args(args)
    keys = flags if args.config is None else TuneKeys.from_toml(args.config).merged(flags)
    if args.compare and keys.controller is not None:
        where = (
            "drop --controller"
            if flags.controller is not None
            else f"drop the key controller of {args.config}"
        )
        raise _common.UsageError(f"--compare tunes the controllers new and standard; {where}")
    if args.compare and keys.bounds is not None:
        raise _common.UsageError(
            "--bounds does not apply to --compare (the controllers differ in gains)"
        )
    if args.compare_algorithms is not None and flags.algorithm is not None:
        raise _common.UsageError(
            "--algorithm does not apply to --compare-algorithms, which names the algorithms"
        )
    base = keys.config()
    controllers = COMPARE if args.compare else (base.controller,)
    seeds = args.seeds if args.seeds is not None else (base.seed,)
    configs = []
    for name in controllers:
        for seed in seeds:
            config = dataclasses.replace(base, controller=name, seed=seed)
            try:
                config.resolve()
            except ValueError as exc:
                raise _common.UsageError(_flag_message(str(exc), flags, args.config)) from None
            configs.append(config)
    return configs


def _plan(config: TuneConfig) -> str:
    """What ``wpsim tune --plan`` prints of one tuning: its cost estimate
    (:meth:`TuneConfig.cost`) and the time the sweep's cost model gives its robot-step bound
    (:data:`wpsim.sweep.plan.SIM_S_PER_STEP`, one core, no trace)."""
    from wpsim.sweep.plan import SIM_S_PER_STEP

    cost = config.cost()
    iterations = -(-config.evaluations // config.n_particles)
    return (
        f"tune {config.controller} seed {config.seed}: {config.evaluations:,} evaluations "
        f"({iterations:,} iterations of {config.n_particles}); {cost.describe()}; its "
        f"simulation ~{cost.robot_steps * SIM_S_PER_STEP:.3g} s of one core at most (the "
        "sweep's cost model; the optimiser's own time not included); nothing simulated "
        "(--plan)"
    )


#: Leading words of :meth:`TuneConfig.resolve`'s messages and the keys (flags) they come from.
_FIELD_KEYS = {
    "evaluations": "evaluations",
    "seed": "seed",
    "bounds": "bounds",
    "n_particles": "particles",
    "archive_size": "archive",
    "replicates": "replicates",
    "validation_replicates": "validation-replicates",
    "noise_replicates": "noise-replicates",
}


def _flag_message(message: str, flags: TuneKeys, file: str | None) -> str:
    """``message`` with its leading config field name replaced by the flag that sets it, or by
    the tuning file's key when the file set it."""
    word = message.split(" ", 1)[0].rstrip(":")
    key = _FIELD_KEYS.get(word)
    if key is None:
        return message
    if file is not None and getattr(flags, key.replace("-", "_")) is None:
        return f"{file}: {key}" + message[len(word) :]
    return f"--{key}" + message[len(word) :]


def run(args: argparse.Namespace) -> int:
    configs = configs_from_args(args)  # every check before the first simulation
    if args.plan:
        print("\n".join(_plan(c) for c in configs))
        return 0
    if args.compare_algorithms is not None:
        if not args.no_log:
            _common.refuse_overwrite([Path(configs[0].out) / FILE_NAME], args.force)
        return _run_comparison(args, configs)
    if not args.no_log:
        _common.refuse_overwrite(
            [f for c in configs for f in outputs(c, get(c.controller).name)], args.force
        )
    first = configs[0]
    if first.evaluations < first.n_particles:
        _common.warn(
            args,
            f"{plural(first.evaluations, 'evaluation')} are less than one swarm of "
            f"{first.n_particles} particles: the optimiser never moves the swarm (a random "
            "search); give --evaluations of several swarms, or fewer --particles",
        )
    results: list[TuneResult] = [
        tune(
            c,
            progress=Progress(
                0,
                enabled=args.progress,
                label=f"tune {c.controller} seed {c.seed}",
                unit="evaluations",
            ),
        )
        for c in configs
    ]
    written: list[dict[str, str]] = []
    if not args.no_log:
        written = [{k: str(v) for k, v in r.write().items()} for r in results]
    by_controller: dict[str, list[TuneResult]] = {}
    for r in results:
        by_controller.setdefault(r.controller, []).append(r)
    comparisons = []
    if args.compare:
        first, second = (by_controller[name][0] for name in COMPARE)
        comparisons.append(compare_fronts(first, second))
        comparisons.append(
            compare_fronts(
                first,
                second,
                fronts=(remeasure_front(first), remeasure_front(second)),
                label=f"fronts re-measured over {configs[0].validation_replicates} start headings",
            )
        )
    spreads = (
        {name: seed_spread(rs) for name, rs in by_controller.items()}
        if args.seeds is not None
        else {}
    )
    if args.json:
        record: dict[str, object] = {
            "runs": [r.summary() for r in results],
            "files": written,
        }
        if comparisons:
            record["comparison"] = comparisons[0].to_dict()
            record["comparison_remeasured"] = comparisons[1].to_dict()
        if spreads:
            record["seed_spread"] = spreads
        if len(results) == 1 and not comparisons:
            record = {**results[0].summary(), "files": written[0] if written else {}}
        sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
        return 0
    blocks = []
    for r, files in zip(results, written or [None] * len(results), strict=True):
        text = r.text(max_rows=args.rows)
        if files:
            text += "\nwrote " + ", ".join(files.values())
        blocks.append(text)
    if comparisons:
        blocks.append("\n".join(c.text() for c in comparisons))
    for name, spread in spreads.items():
        blocks.append(_spread_text(name, spread))
    sys.stdout.write("\n\n".join(blocks) + "\n")
    return 0


def _spread_text(name: str, spread: dict) -> str:
    rows = []
    for kind in ("gains", "objectives"):
        for key, s in spread[kind].items():
            unit = {"mean_cross_track": "mm", "mean_velocity_error": "mm/s"}.get(key, "")
            rows.append(
                [
                    f"{key} {unit}".strip(),
                    " ".join(f"{v:.4g}" for v in s["values"]),
                    f"{s['min']:.4g}",
                    f"{s['max']:.4g}",
                    f"{s['mean']:.4g}",
                    f"{s['std']:.3g}",
                ]
            )
    hv = spread["hypervolume"]
    table = text_table(
        ["point A of " + name, "per seed", "min", "max", "mean", "sd"], rows, align="llrrrr"
    )
    return (
        f"seeds {', '.join(map(str, spread['seeds']))}: point A (objectives re-measured)\n"
        + table
        + "\nfront hypervolume per seed (min-max normalised over all the fronts, ref 1.1): "
        + " ".join(f"{v:.4f}" for v in hv["values"])
        + f"; of the union {spread['hypervolume_union']:.4f}"
    )


def _run_comparison(args: argparse.Namespace, configs: list[TuneConfig]) -> int:
    """``--compare-algorithms``: every variant × seed of each controller asked for."""
    base = configs[0]
    variants = parse_variants(args.compare_algorithms, particles=base.n_particles)
    seeds = args.seeds if args.seeds is not None else DEFAULT_SEEDS
    controllers = COMPARE if args.compare else (base.controller,)
    progress = Progress(0, enabled=args.progress, label="compare algorithms", unit="tunings")
    try:
        comparison = compare_algorithms(
            base, variants, seeds, controllers=controllers, progress=progress
        )
    except ValueError as exc:
        raise _common.UsageError(
            _flag_message(str(exc), TuneKeys.from_args(args), args.config)
        ) from None
    path = None if args.no_log else comparison.write(base.out)
    if args.json:
        record = {**comparison.to_dict(), "table": comparison.table()}
        if path is not None:
            record["file"] = str(path)
        sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
        return 0
    text = comparison.text()
    if path is not None:
        text += f"\nwrote {path}"
    sys.stdout.write(text + "\n")
    return 0
