"""``wpsim sweep``: simulate scenarios × controllers × gains (× seeds, legs, dts, tolerances,
heading offsets) and log every run to one MCAP file.

Examples::

    wpsim sweep data/sweeps/paper.toml
    wpsim sweep data/sweeps/random-sharp.toml --seeds 0:200 --out /tmp/quick.mcap
    wpsim sweep --scenarios turn-135 --controllers new --gains new=1.51,45.84 --gains new=2,40

A sweep file is TOML whose keys are the long flags without the dashes in front (``t-max = 60``,
``batch-size = 4096``, ``trace = false``; every flag but ``--force`` and ``--progress``); lists
are TOML arrays or comma-separated strings, and ``gains`` is a table of controller = one gain list
or a list of them. :meth:`wpsim.sweep.SweepConfig.from_toml` reads it. A flag given on the command
line overrides the file's value (``--controllers`` also drops the file's gains and tuning
summaries of the controllers it leaves out). The log is written as ``<out>.partial`` and renamed
to ``<out>`` once complete; an interrupted sweep leaves ``<out>.partial``, which ``wpsim aggregate
--recover`` reads.

Before anything runs, the sweep's cost is estimated from the config (runs, robot-steps, log
bytes, memory; :mod:`wpsim.budget`); a sweep that would exhaust the machine is refused unless
``--allow-large`` is given (key ``allow-large = true``).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys

from wpsim import configfile, defaults
from wpsim.cli import UsageError
from wpsim.commands import _common
from wpsim.logs.mcapio import ZSTD_LEVEL
from wpsim.progress import Progress
from wpsim.robot import PRESETS
from wpsim.sim import INTEGRATORS
from wpsim.sweep import DEFAULT_BATCH_SIZE, SweepConfig, SweepKeys, parse_seeds, run_sweep


def _gains(text: str) -> tuple[str, tuple[float, ...]]:
    name, sep, values = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(
            f"expected CONTROLLER=G1,G2,... (e.g. new=1.51,45.84), got {text!r}"
        )
    return name.strip(), _common.float_list()(values)


_names = _common.arg_type(configfile.names, "names")
_seeds = _common.arg_type(parse_seeds, "seeds")
_count = _common.arg_type(lambda v: configfile.whole(v, 1), "count")
_int = _common.arg_type(configfile.whole, "int")
_nonnegative = _common.arg_type(configfile.nonnegative, "nonnegative")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="simulate many runs and log them all to one MCAP file",
        description="Simulate scenarios x controllers x gain sets (x seeds of random polylines, "
        "leg lengths, time steps, tolerances, start-heading offsets) in batches and log every "
        "run — its configuration, "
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
        nargs="?",
        const="full",
        default=None,
        metavar="full|every:K|none",
        help="the per-step trace logged: every step (full, the default; --trace alone), every "
        "K-th step of each run (every:K), or none (per-leg statistics, metrics and poses only)",
    )
    out.add_argument(
        "--no-trace", dest="trace", action="store_const", const="none", help="--trace none"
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
    _add_run_options(parser.add_argument_group("runs"))
    _add_simulation_options(parser.add_argument_group("simulation settings"))


def _add_run_options(what: argparse._ArgumentGroup) -> None:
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
        type=_common.positive_float_list,
        default=None,
        metavar="MM[,MM...]",
        help="leg lengths of the turn trajectories (turn-<deg> and the turns of paper), mm; "
        f"each turn is run at each (default {defaults.TURN_LEG:g})",
    )
    what.add_argument(
        "--heading-offsets",
        type=_common.float_list(),
        default=None,
        metavar="RAD[,RAD...]",
        help="start-heading offsets from the first segment, rad; every run is "
        "repeated at each (default 0)",
    )


def _add_simulation_options(sim: argparse._ArgumentGroup) -> None:
    sim.add_argument(
        "--dt",
        type=_common.positive_float_list,
        default=None,
        metavar="S[,S...]",
        help=f"time steps, s; every run is repeated at each (default {defaults.DT:g})",
    )
    sim.add_argument(
        "--tolerance",
        type=_common.positive_float_list,
        default=None,
        metavar="MM[,MM...]",
        help="waypoint tolerances d_T of eq. 11, mm; every run is repeated at each "
        f"(default {defaults.TOLERANCE:g})",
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
        "--robot-models",
        type=_names,
        default=None,
        metavar="NAME[,NAME...]",
        help="robot models, a sweep axis: ideal (the paper's), realistic (an e-puck-like robot: "
        "actuators, odometry, timing; docs/realism.md) (default ideal)",
    )
    sim.add_argument(
        "--realism",
        type=_realism,
        default=None,
        metavar="KEY=VALUE[,KEY=VALUE...]",
        help="robot-model parameters overriding every model but ideal, e.g. "
        "latency=0,slip-sigma=0.1 (the keys of the sweep file's realism table)",
    )
    sim.add_argument(
        "--noise-seed",
        type=_common.arg_type(lambda v: configfile.whole(v, 0), "noise-seed"),
        default=None,
        metavar="N",
        help="seed of the robot models' noise (with each run's id; default 0)",
    )
    sim.add_argument(
        "--batch-size",
        type=_count,
        default=None,
        metavar="N",
        help=f"runs per simulation batch (default {DEFAULT_BATCH_SIZE})",
    )
    sim.add_argument(
        "--allow-large",
        action="store_true",
        default=None,
        help="start the sweep even if its estimated cost (robot-steps, log size, memory) passes "
        "the limits of this machine (wpsim.budget)",
    )


def _realism(text: str) -> tuple[tuple[str, object], ...]:
    """``KEY=VALUE,…`` as the realism table of a sweep file."""
    table: dict[str, object] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {item!r}")
        table[key.strip()] = value.strip()
    try:
        return configfile.realism_table(table)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def keys_from_args(args: argparse.Namespace) -> SweepKeys:
    """The flags given (not None) as :class:`SweepKeys` (the flags' dests are its fields)."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(SweepKeys)}
    if values["gains"] is not None:
        values["gains"] = tuple(values["gains"])
    return SweepKeys(**values)


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """The sweep of ``wpsim sweep [SWEEP.toml] FLAGS``: the file's keys, the flags on top."""
    flags = keys_from_args(args)
    if args.config is None:
        return flags.config()
    stem = os.path.splitext(os.path.basename(args.config))[0]
    return SweepKeys.from_toml(args.config).merged(flags).config(default_name=stem)


def load_config(file: str | None, argv: list[str] | None = None) -> SweepConfig:
    """The config ``wpsim sweep [file] *argv`` would run (for scripts and tests)."""
    parser = argparse.ArgumentParser(prog="wpsim sweep", exit_on_error=False)
    add_options(parser)
    return config_from_args(parser.parse_args([*([file] if file else []), *(argv or [])]))


def _format(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _command_line(args: argparse.Namespace) -> str:
    """An equivalent ``wpsim sweep`` command for what was given on the command line."""
    words = ["wpsim", "sweep"]
    if args.config is not None:
        words.append(args.config)
    for f in dataclasses.fields(SweepKeys):
        key, value = f.name.replace("_", "-"), getattr(args, f.name, None)
        if value is None:
            continue
        if isinstance(value, bool):
            words.append(f"--{key}" if value else f"--no-{key}")
        elif key == "realism":
            words += [f"--{key}", ",".join(f"{k.replace('_', '-')}={v}" for k, v in value)]
        elif key == "gains":
            for name, g in value:
                words += ["--gains", f"{name}=" + ",".join(f"{v:g}" for v in g)]
        elif isinstance(value, range) and len(value) > 2:
            words += [f"--{key}", f"{value.start}:{value.stop}"]
        elif isinstance(value, range | tuple):
            words += [f"--{key}", ",".join(_format(v) for v in value)]
        else:
            words += [f"--{key}", _format(value)]
    if args.force:
        words.append("--force")
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    progress = Progress(0, enabled=args.progress, label=f"sweep {config.name}")
    try:
        result = run_sweep(
            config,
            config.output,
            metadata={"command_line": _command_line(args), "argv": shlex.join(sys.argv)},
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
