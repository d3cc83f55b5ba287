"""``wpsim sweep``: simulate scenarios × controllers × gains (× seeds, dts, heading offsets) and log
every run to one MCAP file.

Examples::

    wpsim sweep data/sweeps/paper.toml
    wpsim sweep data/sweeps/random-sharp.toml --seeds 0:200 --out /tmp/quick.mcap
    wpsim sweep --scenarios turn-135 --controllers new --gains new=1.51,45.84 --gains new=2,40

A sweep file is TOML whose keys are the long flags without the dashes in front (``t-max = 60``,
``batch-size = 4096``, ``trace = false``); lists are TOML arrays or comma-separated strings, and
``gains`` is a table of controller = one gain list or a list of them. A flag given on the command
line overrides the file's value. The log is written as ``<out>.partial`` and renamed to ``<out>``
once complete; an interrupted sweep leaves ``<out>.partial``, which ``wpsim aggregate --recover``
reads.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tomllib

from wpsim import controllers, defaults
from wpsim.cli import UsageError
from wpsim.commands import _common
from wpsim.logs.mcapio import ZSTD_LEVEL
from wpsim.paths import RandomPolylineSpec
from wpsim.progress import Progress
from wpsim.robot import PRESETS
from wpsim.sim import INTEGRATORS
from wpsim.sweep import DEFAULT_BATCH_SIZE, RANDOM_SPECS, SweepConfig, read_tuned, run_sweep

#: Flags that only make sense on the command line (not keys of a sweep file).
_CLI_ONLY = ("config", "force", "progress")


def _names(text: str) -> tuple[str, ...]:
    items = tuple(t.strip() for t in text.split(","))
    if any(not t for t in items):
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return items


def _gains(text: str) -> tuple[str, tuple[float, ...]]:
    name, sep, values = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(
            f"expected CONTROLLER=G1,G2,... (e.g. new=1.51,45.84), got {text!r}"
        )
    return name.strip(), _common.float_list()(values)


def _seeds(text: str) -> tuple[int, ...]:
    text = text.strip()
    try:
        if ":" in text:
            lo, hi = (int(v) for v in text.split(":"))
            if hi <= lo:
                raise argparse.ArgumentTypeError(f"seed range {text!r} is empty (STOP <= START)")
            return tuple(range(lo, hi))
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected START:STOP (STOP excluded) or comma-separated integers, got {text!r}"
        ) from None


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _nonnegative(text: str) -> float:
    value = _common.finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="simulate many runs and log them all to one MCAP file",
        description="Simulate scenarios x controllers x gain sets (x seeds of random polylines, "
        "time steps, start-heading offsets) in batches and log every run — its configuration, "
        "full per-step trace and metrics — to one MCAP file, with Foxglove topics. A sweep file "
        "(TOML) uses the flag names as keys; flags override it.",
    )
    add_options(parser)
    parser.set_defaults(func=run)


def add_options(parser: argparse.ArgumentParser) -> None:
    """The flags of ``wpsim sweep``; every default is None (given or not is what counts)."""
    parser.add_argument(
        "config",
        nargs="?",
        default=None,
        metavar="SWEEP.toml",
        help="sweep file; its keys are the flags below (without --)",
    )
    out = parser.add_argument_group("output")
    out.add_argument(
        "--out", default=None, metavar="FILE.mcap", help="log file (default data/runs/<name>.mcap)"
    )
    out.add_argument(
        "--name", default=None, help="sweep name (default: the sweep file's stem, else 'sweep')"
    )
    out.add_argument(
        "--trace",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="log the full per-step trace of every run (default yes)",
    )
    out.add_argument(
        "--pose-rate",
        type=_nonnegative,
        default=None,
        metavar="HZ",
        help="rate of the Foxglove pose topics, Hz of simulation time; 0 for none (default 10)",
    )
    out.add_argument(
        "--zstd-level",
        type=_int,
        default=None,
        metavar="N",
        help=f"zstd level of the log's chunks (default {ZSTD_LEVEL}: zstd's fast mode, "
        "which compresses and decompresses about twice as fast as level 1 for ~8 %% larger "
        "files)",
    )
    out.add_argument(
        "--force",
        action="store_true",
        default=None,
        help="overwrite <out>.partial left by an interrupted sweep",
    )
    out.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: only on a terminal)",
    )
    what = parser.add_argument_group("runs")
    what.add_argument(
        "--scenarios",
        type=_names,
        default=None,
        metavar="NAME[,NAME...]",
        help="paper (turn-45, turn-90, turn-135, complex), turn-<deg>, complex, "
        "random (default paper)",
    )
    what.add_argument(
        "--waypoints",
        type=_names,
        default=None,
        metavar="FILE[,FILE...]",
        help="CSV files (header x,y; mm), one more scenario each",
    )
    what.add_argument(
        "--controllers",
        type=_names,
        default=None,
        metavar="NAME[,NAME...]",
        help="controllers: standard (eq. 6), new (eq. 8), switching, pure_pursuit, rpp, "
        "stanley, module:Class, or 'all' (every built-in and entry point) (default standard,new)",
    )
    what.add_argument(
        "--gains",
        type=_gains,
        action="append",
        default=None,
        metavar="CONTROLLER=G1,G2,...",
        help="a gain set of a controller; repeat for more sets (default: each "
        "controller's default gains, the paper's point A)",
    )
    what.add_argument(
        "--tuned",
        type=_names,
        default=None,
        metavar="SUMMARY.json[,...]",
        help="tuning summaries written by `wpsim tune` (at most one per controller): each "
        "controller is also run with its tuned gains (point A), labelled 'tuned' in the log",
    )
    what.add_argument(
        "--seeds",
        type=_seeds,
        default=None,
        metavar="START:STOP|S1,S2,...",
        help="seeds of the random scenario, one polyline each",
    )
    _common.add_random_spec_options(what)
    what.add_argument(
        "--leg",
        type=_common.positive_float,
        default=None,
        metavar="MM",
        help=f"turn-<deg> scenarios: leg length, mm (default {defaults.TURN_LEG:g})",
    )
    what.add_argument(
        "--heading-offsets",
        type=_common.float_list(),
        default=None,
        metavar="RAD[,RAD...]",
        help="start-heading offsets from the first segment, rad; every run is "
        "repeated at each (default 0)",
    )
    sim = parser.add_argument_group("simulation settings")
    sim.add_argument(
        "--dt",
        type=_common.positive_float_list,
        default=None,
        metavar="S[,S...]",
        help=f"time steps, s; every run is repeated at each (default {defaults.DT:g})",
    )
    sim.add_argument(
        "--tolerance",
        type=_common.positive_float,
        default=None,
        metavar="MM",
        help=f"waypoint tolerance d_T of eq. 11, mm (default {defaults.TOLERANCE:g})",
    )
    sim.add_argument(
        "--t-max",
        type=_common.positive_float,
        default=None,
        metavar="S",
        help=f"time limit per run, s (default {defaults.TIME_FACTOR:g} x path "
        f"length / v_r + {defaults.TIME_SLACK:g} s)",
    )
    sim.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default=None,
        help=f"posture update (default {defaults.INTEGRATOR})",
    )
    sim.add_argument(
        "--robot",
        choices=sorted(PRESETS),
        default=None,
        help="robot parameters (default paper: Table II)",
    )
    sim.add_argument(
        "--batch-size",
        type=_count,
        default=None,
        metavar="N",
        help=f"runs per simulation batch (default {DEFAULT_BATCH_SIZE})",
    )


def _actions(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """TOML key -> argparse action, for every flag that a sweep file may set."""
    out = {}
    for action in parser._actions:
        for opt in action.option_strings:
            if opt.startswith("--") and action.dest not in _CLI_ONLY:
                out[opt[2:]] = action
    return out


def _from_toml(parser: argparse.ArgumentParser, file: str) -> dict[str, object]:
    """The sweep file's values, converted and checked like the flags, by dest."""
    if not os.path.exists(file):
        raise UsageError(f"sweep file {file!r} does not exist")
    if os.path.isdir(file):
        raise UsageError(f"sweep file {file!r} is a directory")
    try:
        with open(file, "rb") as fh:
            table = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{file}: not valid TOML: {exc}") from None
    actions = _actions(parser)
    values: dict[str, object] = {}
    for key, value in table.items():
        action = actions.get(key)
        if action is None:
            known = ", ".join(sorted(actions))
            raise UsageError(f"{file}: unknown key {key!r}; the keys are: {known}")
        try:
            values[action.dest] = _convert(action, value)
        except (argparse.ArgumentTypeError, ValueError, TypeError) as exc:
            raise UsageError(f"{file}: key {key!r}: {exc}") from None
    return values


def _convert(action: argparse.Action, value: object) -> object:
    if isinstance(action, argparse.BooleanOptionalAction):
        if not isinstance(value, bool):
            raise TypeError(f"expected true or false, got {value!r}")
        return value
    if action.dest == "gains":
        if not isinstance(value, dict):
            raise TypeError("expected a table: controller = [g1, g2, ...] or [[...], [...]]")
        out = []
        for name, sets in value.items():
            if not isinstance(sets, list) or not sets:
                raise TypeError(f"{name}: expected a list of numbers or of lists")
            if not isinstance(sets[0], list):
                sets = [sets]
            for g in sets:
                if not isinstance(g, list) or not all(
                    isinstance(v, int | float) and not isinstance(v, bool) for v in g
                ):
                    raise TypeError(f"{name}: expected lists of numbers, got {g!r}")
                out.append((name, tuple(float(v) for v in g)))
        return out
    if isinstance(value, bool | dict):
        raise TypeError(f"expected a {'list or ' if action.metavar else ''}value, got {value!r}")
    if isinstance(value, list):
        if not value and action.dest in ("waypoints", "seeds", "tuned"):
            return ()
        if any(isinstance(v, list | dict | bool) for v in value):
            raise TypeError(f"expected a list of plain values, got {value!r}")
        text = ",".join(str(v) for v in value)
    else:
        text = str(value)
    converted = action.type(text) if action.type is not None else text  # type: ignore[operator]
    if action.choices is not None and converted not in action.choices:
        raise ValueError(f"{converted!r} is not one of {', '.join(map(str, action.choices))}")
    return converted


def _spec(values: dict[str, object]) -> tuple[RandomPolylineSpec, str]:
    name = str(values.get("spec") or "sharp")
    base = RANDOM_SPECS[name]
    n_wp = base.n_waypoints
    if values.get("n_waypoints") is not None:
        lo, hi = values["n_waypoints"]  # type: ignore[misc]
        if lo != int(lo) or hi != int(hi):
            raise UsageError(f"n-waypoints must be whole numbers, got {lo:g},{hi:g}")
        n_wp = (int(lo), int(hi))
    try:
        spec = RandomPolylineSpec(
            n_waypoints=n_wp,
            segment_length=values.get("segment_length") or base.segment_length,  # type: ignore[arg-type]
            turn_deg=values.get("turn_range") or base.turn_deg,  # type: ignore[arg-type]
        )
    except ValueError as exc:
        raise UsageError(f"random scenario: {exc}") from None
    return spec, name if spec == base else f"{name} (modified)"


def config_from(values: dict[str, object], *, default_name: str = "sweep") -> SweepConfig:
    """A :class:`SweepConfig` from merged option values (by argparse dest; None = not given)."""

    def get(key: str, default: object) -> object:
        value = values.get(key)
        return default if value is None else value

    scenarios = tuple(get("scenarios", ("paper",)))  # type: ignore[arg-type]
    if "random" not in scenarios:
        given = [
            f
            for f in ("spec", "n_waypoints", "segment_length", "turn_range")
            if values.get(f) is not None
        ]
        if given:
            names = ", ".join(g.replace("_", "-") for g in given)
            raise UsageError(f"{names}: apply only to the random scenario, not in scenarios")
    spec, spec_name = _spec(values)
    gains: dict[str, list[tuple[float, ...]]] = {}
    for name, g in get("gains", []):  # type: ignore[attr-defined]
        gains.setdefault(name, []).append(g)
    names = tuple(get("controllers", ("standard", "new")))  # type: ignore[arg-type]
    if "all" in names:
        if len(names) > 1:
            raise UsageError("controllers: 'all' stands alone (it is every built-in controller)")
        names = tuple(controllers.available())
    try:
        tuned = tuple(read_tuned(f) for f in get("tuned", ()))  # type: ignore[attr-defined]
        return SweepConfig(
            name=str(get("name", default_name)),
            scenarios=scenarios,
            waypoints=tuple(get("waypoints", ())),  # type: ignore[arg-type]
            controllers=names,
            gains=tuple((k, tuple(v)) for k, v in gains.items()),
            tuned=tuned,
            seeds=tuple(get("seeds", ())),  # type: ignore[arg-type]
            spec=spec,
            spec_name=spec_name,
            leg=float(get("leg", defaults.TURN_LEG)),  # type: ignore[arg-type]
            dts=tuple(get("dt", (defaults.DT,))),  # type: ignore[arg-type]
            heading_offsets=tuple(get("heading_offsets", (0.0,))),  # type: ignore[arg-type]
            tolerance=float(get("tolerance", defaults.TOLERANCE)),  # type: ignore[arg-type]
            t_max=values.get("t_max"),  # type: ignore[arg-type]
            integrator=str(get("integrator", defaults.INTEGRATOR)),
            robot=str(get("robot", "paper")),
            batch_size=int(get("batch_size", DEFAULT_BATCH_SIZE)),  # type: ignore[call-overload]
            trace=bool(get("trace", True)),
            pose_rate=float(get("pose_rate", 10.0)),  # type: ignore[arg-type]
            zstd_level=int(get("zstd_level", ZSTD_LEVEL)),  # type: ignore[call-overload]
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def load_config(
    file: str | None, argv: list[str] | None = None
) -> tuple[SweepConfig, str, dict[str, object]]:
    """(config, output path, merged values) of a sweep file and flags, as ``wpsim sweep`` builds
    them (for scripts and tests)."""
    parser = argparse.ArgumentParser(prog="wpsim sweep", exit_on_error=False)
    add_options(parser)
    args = parser.parse_args([*([file] if file else []), *(argv or [])])
    return _resolve(parser, args)


def _resolve(
    parser: argparse.ArgumentParser, args: argparse.Namespace
) -> tuple[SweepConfig, str, dict[str, object]]:
    values: dict[str, object] = {}
    default_name = "sweep"
    if args.config is not None:
        values.update(_from_toml(parser, args.config))
        default_name = os.path.splitext(os.path.basename(args.config))[0]
    for dest, value in vars(args).items():
        if dest in ("func", "command", *_CLI_ONLY) or value is None:
            continue
        values[dest] = value
    if args.controllers is not None and args.gains is None and values.get("gains"):
        # --controllers narrows the file's controllers: drop the file's gains of the others
        values["gains"] = [(c, g) for c, g in values["gains"] if c in args.controllers]  # type: ignore[attr-defined]
    narrow = args.controllers is not None and "all" not in args.controllers
    if narrow and args.tuned is None and values.get("tuned"):
        # likewise the file's tuning summaries of the other controllers
        try:
            keep = [f for f in values["tuned"] if read_tuned(f).controller in args.controllers]  # type: ignore[attr-defined]
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        values["tuned"] = tuple(keep)
    config = config_from(values, default_name=default_name)
    out = str(values.get("out") or os.path.join("data", "runs", f"{config.name}.mcap"))
    return config, out, values


def _command_line(args: argparse.Namespace, parser: argparse.ArgumentParser) -> str:
    """An equivalent ``wpsim sweep`` command for what was given on the command line."""
    words = ["wpsim", "sweep"]
    if args.config is not None:
        words.append(args.config)
    for key, action in _actions(parser).items():
        value = getattr(args, action.dest, None)
        if value is None:
            continue
        if isinstance(action, argparse.BooleanOptionalAction):
            words.append(f"--{key}" if value else f"--no-{key}")
        elif action.dest == "gains":
            for name, g in value:
                words += ["--gains", f"{name}=" + ",".join(f"{v:g}" for v in g)]
        elif isinstance(value, tuple):
            if (
                action.dest == "seeds"
                and len(value) > 2
                and value == tuple(range(value[0], value[-1] + 1))
            ):
                words += [f"--{key}", f"{value[0]}:{value[-1] + 1}"]
            else:
                words += [
                    f"--{key}",
                    ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value),
                ]
        else:
            words += [f"--{key}", f"{value:g}" if isinstance(value, float) else str(value)]
    if args.force:
        words.append("--force")
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    parser = argparse.ArgumentParser(prog="wpsim sweep")
    add_options(parser)
    config, out, _values = _resolve(parser, args)
    progress = Progress(0, enabled=args.progress, label=f"sweep {config.name}")
    try:
        result = run_sweep(
            config,
            out,
            metadata={"command_line": _command_line(args, parser), "argv": shlex.join(sys.argv)},
            progress=progress,
            overwrite_partial=bool(args.force),
        )
    except FileExistsError as exc:
        raise UsageError(str(exc)) from None
    rate = result.robot_steps / max(result.seconds, 1e-9)
    print(
        f"wrote {result.path}: {result.runs} runs ({result.arrived} arrived), "
        f"{result.robot_steps:,} robot-steps in {result.seconds:.1f} s "
        f"({rate / 1e6:.2f} M robot-steps/s), {result.bytes / 1e6:.1f} MB "
        f"({result.bytes / max(result.robot_steps, 1):.1f} bytes per robot-step)"
    )
    return 0
