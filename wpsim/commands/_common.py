"""Command-line options shared by the subcommands that simulate (run, paper, sweep, tune, …).

Each ``add_*`` function adds one group of flags to a parser; the matching ``*_from_args``
function turns the parsed namespace into library objects. Both halves report a user's mistake
before any simulation starts:

- malformed flag values (not a number, not positive, wrong number of fields) are rejected by the
  ``type=`` converters below, so argparse prints ``wpsim CMD: error: argument --dt: …`` and exits
  with status 2;
- mistakes that need more context (a gain count that does not match the controller, an option
  that does not apply to the chosen scenario, a bad waypoints file) raise :class:`UsageError` or
  ``ValueError``, which :func:`wpsim.cli.main` prints as one line with exit status 2.

Units on the command line are the paper preset's: mm, mm/s, rad (start heading), rad/s, s; turn
angles are in degrees.

Flag groups and the ``args`` attributes they set:

- :func:`add_settings_options`: ``dt`` (s; a tuple of s with ``dt_list=True``), ``tolerance``
  (mm), ``t_max`` (s, or None for the simulator's default bound), ``integrator``;
- :func:`add_robot_option`: ``robot`` (a key of :data:`wpsim.robot.PRESETS`);
- :func:`add_controller_options`: ``controller`` (a name or ``module:Class``), ``gains`` (a tuple,
  or None for the controller's defaults);
- :func:`add_path_options`: ``scenario``, ``waypoints``, ``turn_deg``, ``leg``, ``seed``, ``spec``,
  ``n_waypoints``, ``segment_length``, ``turn_range`` (None when not given, so that an option
  given for the wrong scenario is an error);
- :func:`add_start_option`: ``start`` (x mm, y mm, heading rad), or None.

Typical use in a subcommand::

    def register(subparsers):
        parser = subparsers.add_parser("mycmd", help=..., description=...)
        _common.add_path_options(parser)
        _common.add_controller_options(parser)
        _common.add_settings_options(parser)
        parser.set_defaults(func=run)

    def run(args):
        path = _common.path_from_args(args)             # all checks first ...
        controller, gains = _common.controller_from_args(args)
        settings = _common.settings_from_args(args)
        result = simulate(path, controller, gains, settings=settings)  # ... then the work
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from wpsim import configfile, defaults, distributed, paths
from wpsim._types import F64
from wpsim.cli import UsageError
from wpsim.controllers import BUILTIN, Controller, get
from wpsim.errors import Pose
from wpsim.paths import Polyline, RandomPolylineSpec
from wpsim.robot import PRESETS, Robot
from wpsim.sim import INTEGRATORS, SimSettings
from wpsim.textformat import text_table

__all__ = [
    "RANDOM_SPECS",
    "SCENARIOS",
    "add_controller_options",
    "add_path_options",
    "add_robot_option",
    "add_settings_options",
    "add_start_option",
    "arg_type",
    "controller_from_args",
    "finite_float",
    "float_list",
    "parse_gains",
    "path_from_args",
    "positive_float",
    "positive_float_list",
    "robot_from_args",
    "settings_from_args",
    "start_from_args",
    "text_table",
]

#: Built-in scenarios of ``--scenario``.
SCENARIOS: tuple[str, ...] = ("turn", "complex", "random")
#: Presets of ``--spec`` for ``--scenario random``.
RANDOM_SPECS: dict[str, RandomPolylineSpec] = {"sharp": paths.SHARP, "any-turn": paths.ANY_TURN}
#: Default turn of ``--scenario turn``: the paper's tuning trajectory (3π/4), degrees.
DEFAULT_TURN_DEG = 135.0


# --------------------------------------------------------------------------- value converters

T = TypeVar("T")


def arg_type(parse: Callable[[object], T], name: str) -> Callable[[str], T]:
    """argparse ``type=`` from a config-file value parser (:mod:`wpsim.configfile`): a flag
    then accepts what the matching file key accepts, and its ValueError becomes argparse's
    ``argument --flag: message``."""

    def convert(text: str) -> T:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name
    return convert


def _float(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{what} must be finite, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse ``type=``: a finite number."""
    return _float(text, "value")


def positive_float(text: str) -> float:
    """argparse ``type=``: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def float_list(count: int | None = None) -> Callable[[str], tuple[float, ...]]:
    """argparse ``type=`` factory: comma-separated finite numbers (exactly ``count`` if given)."""

    def convert(text: str) -> tuple[float, ...]:
        fields = [f.strip() for f in text.split(",")]
        if any(f == "" for f in fields):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated numbers without empty fields, got {text!r}"
            )
        if count is not None and len(fields) != count:
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers, got {len(fields)} in {text!r}"
            )
        return tuple(_float(f, f"field {i + 1}") for i, f in enumerate(fields))

    convert.__name__ = "float_list"
    return convert


def positive_float_list(text: str) -> tuple[float, ...]:
    """argparse ``type=``: comma-separated finite numbers, each > 0."""
    values = float_list()(text)
    for i, v in enumerate(values):
        if v <= 0:
            raise argparse.ArgumentTypeError(f"field {i + 1} must be > 0, got {v:g} in {text!r}")
    return values


# --------------------------------------------------------------------------- settings


def add_settings_options(
    parser: argparse.ArgumentParser,
    *,
    dt_list: bool = False,
    dt_default: float | tuple[float, ...] | None = None,
    unset: bool = False,
    t_max_default: str | None = None,
) -> None:
    """Add ``--dt``, ``--tolerance``, ``--t-max`` and ``--integrator``.

    ``t_max_default`` states the default time limit in ``--t-max``'s help where a command's
    differs from the simulator's (a tuning's).

    With ``dt_list=True``, ``--dt`` takes comma-separated values and ``args.dt`` is a tuple (s);
    build one :class:`SimSettings` per value with ``settings_from_args(args, dt=value)``.
    ``dt_default`` (s, a tuple with ``dt_list``) replaces :data:`wpsim.defaults.DT`. With
    ``unset=True`` every default is None (the help still states the effective one), for a
    command whose config file fills what the flags do not give.
    """
    group = parser.add_argument_group("simulation settings")
    if dt_list:
        default = (defaults.DT,) if dt_default is None else tuple(dt_default)
        group.add_argument(
            "--dt",
            type=positive_float_list,
            default=None if unset else default,
            metavar="S[,S...]",
            help="time steps, s, comma-separated; every run is repeated at each "
            f"(default {','.join(f'{d:g}' for d in default)})",
        )
    else:
        default = defaults.DT if dt_default is None else float(dt_default)
        group.add_argument(
            "--dt",
            type=positive_float,
            default=None if unset else default,
            metavar="S",
            help=f"time step, s (default {default:g})",
        )
    group.add_argument(
        "--tolerance",
        type=positive_float,
        default=None if unset else defaults.TOLERANCE,
        metavar="MM",
        help=f"waypoint tolerance d_T of eq. 11, mm (default {defaults.TOLERANCE:g})",
    )
    group.add_argument(
        "--t-max",
        type=positive_float,
        default=None,
        metavar="S",
        help="time limit per run, s (default "
        + (
            t_max_default
            or f"{defaults.TIME_FACTOR:g} x path length / v_r + {defaults.TIME_SLACK:g} s"
        )
        + ")",
    )
    group.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default=None if unset else defaults.INTEGRATOR,
        help=f"posture update over dt (default {defaults.INTEGRATOR}): forward Euler, or the "
        "exact unicycle arc for a held command",
    )


def settings_from_args(args: argparse.Namespace, *, dt: float | None = None) -> SimSettings:
    """The :class:`SimSettings` of ``args``; ``dt`` (s) overrides ``args.dt`` (needed when
    ``--dt`` is a list)."""
    step = args.dt if dt is None else dt
    if isinstance(step, tuple):
        raise TypeError("args.dt is a list of time steps; pass dt= explicitly")
    return SimSettings(
        dt=float(step),
        tolerance=float(args.tolerance),
        t_max=None if args.t_max is None else float(args.t_max),
        integrator=args.integrator,
    )


def add_robot_option(parser: argparse.ArgumentParser, *, unset: bool = False) -> None:
    """Add ``--robot`` (a preset of :data:`wpsim.robot.PRESETS`; default None if ``unset``)."""
    parser.add_argument(
        "--robot",
        choices=sorted(PRESETS),
        default=None if unset else "paper",
        help="robot parameters (default paper: Table II, mm and mm/s, wheel limit 5 rad/s)",
    )


def robot_from_args(args: argparse.Namespace) -> Robot:
    return PRESETS[args.robot]


# --------------------------------------------------------------------------- controller


def add_controller_options(parser: argparse.ArgumentParser, *, default: str = "new") -> None:
    """Add ``--controller`` and ``--gains``."""
    group = parser.add_argument_group("controller")
    group.add_argument(
        "--controller",
        default=default,
        metavar="NAME",
        help=f"control law: 'standard' (eq. 6), 'new' (eq. 8), a peer controller "
        f"({', '.join(n for n in BUILTIN if n not in ('standard', 'new'))}), an entry point of "
        f"the group 'wpsim.controllers', or an import path 'package.module:Class' "
        f"(default {default})",
    )
    group.add_argument(
        "--gains",
        type=float_list(),
        default=None,
        metavar="G1,G2,...",
        help="comma-separated gains in the controller's order (standard: k1 1/s, k2 1/mm^2, "
        "k3 1/mm; new: k1 1/mm^2, k2 1/mm); default: the paper's point A "
        "(standard 0.03,7.13,7.02; new 1.51,45.84); other controllers: their documented "
        "defaults (see `wpsim.controllers`)",
    )


def parse_gains(values: Sequence[float] | None, controller: Controller) -> F64:
    """(K,) gains for ``controller``: ``values`` checked against its gain names, or its
    defaults when ``values`` is None. Raises UsageError naming the gains on a wrong count."""
    names = tuple(controller.gain_names)
    if values is None:
        return np.array(controller.default_gains, dtype=np.float64)
    if len(values) != len(names):
        raise UsageError(
            f"--gains: controller {controller.name!r} takes {len(names)} gains "
            f"({', '.join(names)}), got {len(values)}"
        )
    return np.array(values, dtype=np.float64)


def controller_from_args(args: argparse.Namespace) -> tuple[Controller, F64]:
    """The controller of ``--controller`` and its (K,) gains from ``--gains``."""
    controller = get(args.controller)
    return controller, parse_gains(args.gains, controller)


# --------------------------------------------------------------------------- path


def add_path_options(parser: argparse.ArgumentParser) -> None:
    """Add the path flags: ``--scenario`` or ``--waypoints``, and the scenarios' parameters."""
    group = parser.add_argument_group("path (one of --scenario, --waypoints)")
    which = group.add_mutually_exclusive_group()
    which.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default=None,
        help="built-in path (default turn): 'turn' (leg, turn, leg), 'complex' (the Fig. 7-like "
        "trajectory), 'random' (a seeded random polyline)",
    )
    which.add_argument(
        "--waypoints",
        default=None,
        metavar="FILE",
        help="CSV file with the header 'x,y', one waypoint per line, mm",
    )
    group.add_argument(
        "--turn-deg",
        type=finite_float,
        default=None,
        metavar="DEG",
        help=f"turn scenario: turn angle, degrees in [0, 180) (default {DEFAULT_TURN_DEG:g})",
    )
    group.add_argument(
        "--leg",
        type=positive_float,
        default=None,
        metavar="MM",
        help=f"turn scenario: length of each leg, mm (default {defaults.TURN_LEG:g})",
    )
    group.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random scenario: seed of the generator (default 0)",
    )
    add_random_spec_options(group)


def add_random_spec_options(group: argparse._ArgumentGroup | argparse.ArgumentParser) -> None:
    """Add ``--spec``, ``--n-waypoints``, ``--segment-length`` and ``--turn-range``: the
    distribution of random polylines (None when not given; see :func:`path_from_args`)."""
    group.add_argument(
        "--spec",
        choices=sorted(RANDOM_SPECS),
        default=None,
        help="random scenario: preset distribution (default sharp: turns of 120-170 degrees; "
        "any-turn: 0-170 degrees)",
    )
    group.add_argument(
        "--n-waypoints",
        type=float_list(2),
        default=None,
        metavar="MIN,MAX",
        help="random scenario: range of the number of waypoints (overrides the preset)",
    )
    group.add_argument(
        "--segment-length",
        type=float_list(2),
        default=None,
        metavar="MIN,MAX",
        help="random scenario: range of segment lengths, mm (overrides the preset)",
    )
    group.add_argument(
        "--turn-range",
        type=float_list(2),
        default=None,
        metavar="MIN,MAX",
        help="random scenario: range of turn magnitudes, degrees (overrides the preset)",
    )


_TURN_FLAGS = {"turn_deg": "--turn-deg", "leg": "--leg"}
_RANDOM_FLAGS = {
    "seed": "--seed",
    "spec": "--spec",
    "n_waypoints": "--n-waypoints",
    "segment_length": "--segment-length",
    "turn_range": "--turn-range",
}


def _reject(args: argparse.Namespace, flags: dict[str, str], owner: str, chosen: str) -> None:
    """UsageError if any of ``flags`` (dest -> flag), which belong to ``owner``, was given."""
    given = [flag for dest, flag in flags.items() if getattr(args, dest) is not None]
    if given:
        verb = "applies" if len(given) == 1 else "apply"
        raise UsageError(f"{', '.join(given)} {verb} only to {owner}, not to {chosen}")


def _random_spec(args: argparse.Namespace) -> RandomPolylineSpec:
    spec = RANDOM_SPECS[args.spec or "sharp"]
    n_wp = spec.n_waypoints
    if args.n_waypoints is not None:
        lo, hi = args.n_waypoints
        if lo != int(lo) or hi != int(hi):
            raise UsageError(f"--n-waypoints must be whole numbers, got {lo:g},{hi:g}")
        n_wp = (int(lo), int(hi))
    try:
        return RandomPolylineSpec(
            n_waypoints=n_wp,
            segment_length=args.segment_length or spec.segment_length,
            turn_deg=args.turn_range or spec.turn_deg,
        )
    except ValueError as exc:
        raise UsageError(f"random scenario: {exc}") from None


def path_from_args(args: argparse.Namespace) -> Polyline:
    """The polyline of ``--scenario`` / ``--waypoints``, validated (raises before simulating)."""
    turn, rand = "--scenario turn", "--scenario random"
    if args.waypoints is not None:
        _reject(args, _TURN_FLAGS, turn, "--waypoints")
        _reject(args, _RANDOM_FLAGS, rand, "--waypoints")
        file = args.waypoints
        if not os.path.exists(file):
            raise UsageError(f"--waypoints: file {file!r} does not exist")
        if os.path.isdir(file):
            raise UsageError(f"--waypoints: {file!r} is a directory, expected a CSV file")
        return paths.read_waypoints_csv(file)
    scenario = args.scenario or "turn"
    chosen = f"--scenario {scenario}"
    if scenario != "turn":
        _reject(args, _TURN_FLAGS, turn, chosen)
    if scenario != "random":
        _reject(args, _RANDOM_FLAGS, rand, chosen)
    if scenario == "turn":
        turn_deg = DEFAULT_TURN_DEG if args.turn_deg is None else args.turn_deg
        leg = defaults.TURN_LEG if args.leg is None else args.leg
        return paths.turn(turn_deg, leg=leg)
    if scenario == "complex":
        return paths.complex_trajectory()
    seed = 0 if args.seed is None else args.seed
    spec = _random_spec(args)
    (poly,) = paths.random_polylines(1, np.random.default_rng(seed), spec)
    return Polyline(poly.waypoints, name=f"random-seed{seed}")


# --------------------------------------------------------------------------- start pose


def add_start_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--start X,Y,HEADING``."""
    parser.add_argument(
        "--start",
        type=float_list(3),
        default=None,
        metavar="X,Y,HEADING",
        help="start pose: x mm, y mm, heading rad (default: on the first waypoint, facing the "
        "second); write --start=-20,5,0 when x is negative",
    )


def start_from_args(args: argparse.Namespace) -> Pose | None:
    """A one-robot :class:`Pose` from ``--start``, or None for the default start."""
    if args.start is None:
        return None
    x, y, heading = args.start
    return Pose(np.array([x]), np.array([y]), np.array([heading]))


def corridor_width(text: str) -> float:
    """argparse ``type=``: a finite number >= 0 (mm)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0 (mm), got {text!r}")
    return value


_count = arg_type(lambda v: configfile.whole(v, 1), "count")
_scheduler = arg_type(distributed.parse_scheduler, "address")


def add_engine_options(parser: argparse.ArgumentParser, job: str) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` (:mod:`wpsim.distributed`), dests
    ``workers`` and ``scheduler``, default None; shared by sweep, tune and reproduce."""
    where = parser.add_argument_group(
        "where it runs (default: every core of this machine, the fastest way)"
    )
    one = where.add_mutually_exclusive_group()
    one.add_argument(
        "--workers",
        type=_count,
        default=None,
        metavar="N",
        help=f"run the {job} on a local Dask cluster of N worker processes",
    )
    one.add_argument(
        "--scheduler",
        type=_scheduler,
        default=None,
        metavar="ADDRESS",
        help=f"run the {job} on the Dask cluster whose scheduler is at ADDRESS "
        "(tcp://host:8786); its workers need wpsim installed"
        + (", and --out a directory on a filesystem they all mount" if job == "sweep" else ""),
    )
