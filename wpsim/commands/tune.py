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
    wpsim tune --controller new --seeds 0,1,2,3,4   # spread of point A over seeds
    wpsim tune my-tuning.toml --seed 3      # a tuning file, one key overridden by a flag
    wpsim tune --preset paper               # the paper's optimiser: MOPSO, 100 x 50
    wpsim tune --compare --compare-algorithms --seeds 0-9   # MOPSO, OMOPSO, SMPSO, random
    wpsim tune --controller new --robot-model realistic --noise-replicates 4

Minimises eq. 12 (mean cross-track error, mm) and eq. 13 (mean velocity error, mm/s) over the
gain box (default: the controller's ``gain_bounds``, Table I), by default on the paper's 3π/4
turn. Prints the Pareto front, point A (least mean square of the min-max normalised objectives)
and A re-measured over more start headings (and on ``--test-paths`` held-out random polylines),
beside the controller's default gains (the paper's A for the built-in laws). Writes
``tune-<controller>-seed<seed>.json`` (summary) and ``.mcap`` (every evaluation, the front, A)
into ``--out``.

A tuning file (TOML) describes one tuning; its keys are the long flags without the dashes (all
but ``--compare``, ``--compare-algorithms``, ``--seeds``, ``--json``, ``--rows``, ``--no-log`` and
``--progress``, which only repeat the tuning or shape the output), e.g.::

    controller = "standard"
    scenario = "random"
    n-paths = 8
    path-seed = 1000
    evaluations = 2000
    particles = 200
    test-paths = 64
    bounds = "0:50,0:50,0:50"       # or [[0, 50], [0, 50], [0, 50]]
    out = "data/runs/peers"

(:mod:`wpsim.tune.config` lists every key.) A flag overrides the file's key. Before the first
simulation the tuning's cost is estimated (runs, robot-steps, memory; :mod:`wpsim.budget`); one
that would exhaust the machine is refused unless ``--allow-large`` is given.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from wpsim.cli import UsageError
from wpsim.commands import _common
from wpsim.progress import Progress
from wpsim.realism import PRESETS as REALISM_PRESETS
from wpsim.tune.compare import (
    DEFAULT_SEEDS,
    DEFAULT_VARIANTS,
    compare_algorithms,
    parse_variants,
)
from wpsim.tune.config import (
    DEFAULT_N_PATHS,
    DEFAULT_OUT,
    DEFAULT_PARTICLES,
    DEFAULT_TURN_DEG,
    DEFAULT_VALIDATION_REPLICATES,
    SCENARIOS,
    TUNE_TIME_FACTOR,
    TUNING_PRESETS,
    TuneConfig,
    TuneKeys,
    parse_bounds,
)
from wpsim.tune.mopso import ALGORITHM_LABELS, ALGORITHMS, DEFAULT_ALGORITHM
from wpsim.tune.run import TuneResult, compare_fronts, remeasure_front, seed_spread, tune
from wpsim.tune.select import NORMALISATIONS

#: Controllers tuned by ``--compare``, in the order of the comparison.
COMPARE: tuple[str, str] = ("new", "standard")

_bounds = _common.arg_type(parse_bounds, "bounds")


def _int_at_least(minimum: int):
    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    convert.__name__ = "int"
    return convert


def _seed_list(text: str) -> tuple[int, ...]:
    """argparse ``type=``: comma-separated seeds >= 0, or a range ``A-B`` (inclusive)."""
    text = text.strip()
    try:
        if "-" in text and "," not in text:
            a, b = (int(x) for x in text.split("-"))
            seeds = tuple(range(a, b + 1))
        else:
            seeds = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected seeds like 0,1,2 or 0-4, got {text!r}"
        ) from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"expected seeds >= 0, got {text!r}")
    return seeds


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tune",
        help="tune a controller's gains (a multi-objective swarm, SMPSO by default, on eq. 12 "
        "and eq. 13)",
        description="Tune a controller's gains with a multi-objective particle swarm (by "
        f"default {ALGORITHM_LABELS[DEFAULT_ALGORITHM]} with {DEFAULT_PARTICLES} particles; "
        f"--preset paper: {ALGORITHM_LABELS['mopso']} with 100, the paper's optimiser), "
        "minimising eq. 12 (mean cross-track error, mm) and eq. 13 (mean velocity error, mm/s), "
        "by default on the paper's 3pi/4 turn within the controller's gain bounds (Table I). "
        "Prints the Pareto front and point A (least mean square of the objectives, min-max "
        "normalised over the front), and writes a JSON summary and an MCAP log of every "
        "evaluation. A tuning file (TOML) uses the flag names as keys; flags override it.",
    )
    parser.add_argument(
        "config",
        nargs="?",
        default=None,
        metavar="TUNE.toml",
        help="tuning file; its keys are the flags below (without --), but for --compare, "
        "--compare-algorithms, --seeds, --json, --rows, --no-log and --progress",
    )
    what = parser.add_argument_group("what to tune")
    what.add_argument(
        "--controller",
        default=None,
        metavar="NAME",
        help="control law: 'standard' (eq. 6), 'new' (eq. 8), another built-in or an import "
        "path 'package.module:Class' (default new)",
    )
    what.add_argument(
        "--compare",
        action="store_true",
        help="tune both paper controllers (new, standard) and compare their fronts as Fig. 5 "
        "does: hypervolume in a common normalisation and distance to the origin",
    )
    what.add_argument(
        "--bounds",
        type=_bounds,
        default=None,
        metavar="LO:HI,...",
        help="gain ranges, one LO:HI per gain in the controller's order (default: the "
        "controller's gain_bounds; 0:50 each for the paper's laws, Table I)",
    )
    _add_optimiser_options(parser.add_argument_group("optimiser"))
    _add_path_options(parser)
    _common.add_settings_options(
        parser, unset=True, t_max_default=f"{TUNE_TIME_FACTOR:g} x the longest path / v_r"
    )
    parser.add_argument(
        "--corridor",
        type=_common.corridor_width,
        default=None,
        metavar="W",
        help="half-width of the safety metrics' corridor around the path, mm (default 20)",
    )
    _common.add_robot_option(parser, unset=True)
    _add_output_options(parser.add_argument_group("output"))
    _common.add_engine_options(
        parser, "swarm's evaluations (split over the workers each iteration)"
    )
    parser.set_defaults(func=run)
    parser.epilog = (
        f"t_max defaults to {TUNE_TIME_FACTOR:g} x the longest training path / v_r (50 s on the "
        "3pi/4 turn): a slower run has eq. 13 >= v_r (1 - distance travelled / (2 x length))."
    )


def _variants(text: str) -> str:
    """argparse ``type=``: checks the list; the variants are built once --particles is known."""
    try:
        parse_variants(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


_DEFAULT_VARIANTS = ",".join(f"{v.algorithm}:{v.particles}" for v in DEFAULT_VARIANTS)


def _add_optimiser_options(opt: argparse._ArgumentGroup) -> None:
    """The "optimiser" group: the swarm, how each candidate is scored, then --allow-large."""
    _add_swarm_options(opt)
    _add_scoring_options(opt)
    opt.add_argument(
        "--allow-large",
        action="store_true",
        default=None,
        help="start even if the estimated cost (robot-steps, memory) passes the limits of "
        "this machine (wpsim.budget)",
    )


def _add_swarm_options(opt: argparse._ArgumentGroup) -> None:
    """--preset, the budget, the seeds, the swarm's size and algorithm, --compare-algorithms."""
    opt.add_argument(
        "--preset",
        choices=sorted(TUNING_PRESETS),
        default=None,
        help="named optimiser settings, laid under the flags and keys given: 'paper' = "
        "--algorithm mopso --particles 100 --archive 100 --evaluations 5000 (the paper's "
        "optimiser, Coello Coello et al. 2004, 50 iterations of 100); 'default' = what runs "
        f"without one (--algorithm {DEFAULT_ALGORITHM} --particles {DEFAULT_PARTICLES})",
    )
    opt.add_argument(
        "--evaluations",
        type=int,
        default=None,
        metavar="N",
        help="objective evaluations (gain vectors tried; default 5000, as the paper)",
    )
    seeds = opt.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=None, help="optimiser seed (default 0)")
    seeds.add_argument(
        "--seeds",
        type=_seed_list,
        default=None,
        metavar="LIST",
        help="run once per seed (e.g. 0,1,2 or 0-4) and report the spread of point A",
    )
    opt.add_argument(
        "--particles",
        type=_int_at_least(1),
        default=None,
        metavar="P",
        help=f"swarm size, evaluations per iteration (default {DEFAULT_PARTICLES}; the paper's "
        "MOPSO setting: 100)",
    )
    opt.add_argument(
        "--archive",
        type=_int_at_least(1),
        default=None,
        metavar="N",
        help="capacity of the front (default 100)",
    )
    opt.add_argument(
        "--algorithm",
        choices=sorted(ALGORITHMS),
        default=None,
        help="optimiser: "
        + "; ".join(f"{k} = {v}" for k, v in ALGORITHM_LABELS.items())
        + f" (default {DEFAULT_ALGORITHM})",
    )
    opt.add_argument(
        "--compare-algorithms",
        nargs="?",
        const=_DEFAULT_VARIANTS,
        default=None,
        type=_variants,
        metavar="ALGO[:P],...",
        help="tune once per algorithm (ALGO[:PARTICLES], comma-separated; default "
        f"{_DEFAULT_VARIANTS}) and seed (--seeds, default "
        f"{DEFAULT_SEEDS[0]}-{DEFAULT_SEEDS[-1]}) at equal evaluations, re-measure each front "
        "and compare them by hypervolume; writes <out>/compare-algorithms.json",
    )


def _add_scoring_options(opt: argparse._ArgumentGroup) -> None:
    """What each candidate is run on (start headings, robot model, noise) and how A is chosen."""
    opt.add_argument(
        "--replicates",
        type=_int_at_least(1),
        default=None,
        metavar="R",
        help="start headings per evaluation (offsets 0, +-1e-9, +-2e-9 ... rad), averaged to "
        "take the chattering noise out of eq. 12/13 (default 1)",
    )
    opt.add_argument(
        "--robot-model",
        choices=sorted(REALISM_PRESETS),
        default=None,
        help="robot model the gains are tuned (and A re-measured) under (wpsim.realism; "
        "default ideal, the paper's): realistic adds actuator limits, control period, latency "
        "and odometry with noise",
    )
    opt.add_argument(
        "--noise-replicates",
        type=_int_at_least(1),
        default=None,
        metavar="M",
        help="runs per training path and start heading with different noise, averaged in "
        "every evaluation (noise id (q*R + r)*M + m: the same for every candidate; default 1; "
        "needs a robot model with noise)",
    )
    opt.add_argument(
        "--noise-seed",
        type=_int_at_least(0),
        default=None,
        metavar="S",
        help="seed of the robot model's noise (default 0)",
    )
    opt.add_argument(
        "--validation-replicates",
        type=_int_at_least(1),
        default=None,
        metavar="R",
        help="start headings used to re-measure point A and the default gains "
        f"(default {DEFAULT_VALIDATION_REPLICATES})",
    )
    opt.add_argument(
        "--allow-timeouts",
        action="store_true",
        default=None,
        help="score runs that do not reach the goal by t_max too (default: such gains are "
        "infeasible, NaN)",
    )
    opt.add_argument(
        "--normalisation",
        choices=NORMALISATIONS,
        default=None,
        help="how point A is chosen: least mean square of the objectives min-max normalised "
        "over the front (default minmax), or of the raw values (none)",
    )


def _add_output_options(out: argparse._ArgumentGroup) -> None:
    out.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help=f"directory of the JSON summary and MCAP log (default {DEFAULT_OUT})",
    )
    out.add_argument("--no-log", action="store_true", help="write no files")
    out.add_argument("--json", action="store_true", help="print JSON instead of text")
    out.add_argument(
        "--rows",
        type=_int_at_least(2),
        default=None,
        metavar="N",
        help="print at most N rows of each front, spread evenly, plus A (default: all)",
    )
    out.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: only on a terminal)",
    )


def _add_path_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group(
        "training and test paths (one of --scenario, --sweep, --waypoints; default the 3pi/4 turn)"
    )
    which = group.add_mutually_exclusive_group()
    which.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default=None,
        help="training set: 'turn' (leg, turn, leg), 'complex' (the Fig. 7-like trajectory), "
        "'random' (--n-paths seeded random polylines), 'paper' (the four trajectories of "
        "Table III)",
    )
    which.add_argument(
        "--sweep",
        default=None,
        metavar="SWEEP.toml",
        help="train on the paths of a sweep file (its scenarios, seeds, spec, leg, waypoints; "
        "see wpsim sweep and data/sweeps/); its controllers, gains and settings are not used",
    )
    which.add_argument(
        "--waypoints",
        default=None,
        metavar="FILE",
        help="train on a CSV file with the header 'x,y', mm",
    )
    group.add_argument(
        "--turn-deg",
        type=_common.finite_float,
        default=None,
        metavar="DEG",
        help=f"turn scenario: turn angle, degrees (default {DEFAULT_TURN_DEG:g})",
    )
    group.add_argument(
        "--leg",
        type=_common.positive_float,
        default=None,
        metavar="MM",
        help="turn scenario: leg length, mm (default 500)",
    )
    group.add_argument(
        "--n-paths",
        type=_int_at_least(1),
        default=None,
        metavar="Q",
        help="random scenario: training polylines, each run by every evaluation "
        f"(default {DEFAULT_N_PATHS})",
    )
    group.add_argument(
        "--test-paths",
        type=_int_at_least(1),
        default=None,
        metavar="N",
        help="held-out random polylines (from --spec) on which point A is measured after tuning",
    )
    group.add_argument(
        "--path-seed",
        type=int,
        default=None,
        metavar="S",
        help="seed of the random polylines, training then test (default 0)",
    )
    _common.add_random_spec_options(group)


def keys_from_args(args: argparse.Namespace) -> TuneKeys:
    """The flags given (not None) as :class:`TuneKeys` (the flags' dests are its fields)."""
    return TuneKeys(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TuneKeys)})


def configs_from_args(args: argparse.Namespace) -> list[TuneConfig]:
    """One :class:`TuneConfig` per (controller, seed) asked for, each fully checked."""
    flags = keys_from_args(args)
    keys = flags if args.config is None else TuneKeys.from_toml(args.config).merged(flags)
    if args.compare and keys.controller is not None:
        where = (
            "drop --controller"
            if flags.controller is not None
            else f"drop the key controller of {args.config}"
        )
        raise UsageError(f"--compare tunes the controllers new and standard; {where}")
    if args.compare and keys.bounds is not None:
        raise UsageError("--bounds does not apply to --compare (the controllers differ in gains)")
    if args.compare_algorithms is not None and flags.algorithm is not None:
        raise UsageError(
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
                raise UsageError(_flag_message(str(exc), flags, args.config)) from None
            configs.append(config)
    return configs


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
    if args.compare_algorithms is not None:
        return _run_comparison(args, configs)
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
    table = _common.text_table(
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
        raise UsageError(_flag_message(str(exc), keys_from_args(args), args.config)) from None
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
