"""``wpsim run``: simulate one robot on one path and print its metrics.

Examples::

    wpsim run --scenario turn --turn-deg 135 --controller new --json
    wpsim run --scenario complex --controller standard --gains 0.03,7.13,7.02 --dt 0.005
    wpsim run --waypoints path.csv --tolerance 5 --integrator exact --t-max 120
    wpsim run --scenario turn --turn-deg 150 --controller standard --corridor 10
    wpsim run --scenario turn --turn-deg 135 --controller new --robot-model realistic --json
    wpsim run --robot-model realistic --latency 0 --slip-sigma 0.1 --noise-seed 3

The output is a table of the metrics of :mod:`wpsim.metrics` with their units, or with
``--json`` one JSON object: the metrics of :meth:`wpsim.metrics.RunMetrics.row` at the top level
(``time_to_goal`` is null if the robot did not arrive; ``max_corner_cut`` and ``max_overshoot``
are null for a path without turns), plus ``controller``, ``gains``, ``path``, ``settings``
(with ``corridor``, the safety metrics' corridor half-width, mm, ``--corridor``), ``kernel``
(``engine``: "fused" or "batched"; ``compile_seconds``: time spent compiling the step kernel,
or loading it from the on-disk cache; ``compiled_from_cache``), ``robot_model`` (``name``:
ideal, realistic or custom, and every parameter of :class:`wpsim.realism.Realism` with the
noise seed; null for "none": no acceleration limit, control at every step) and ``units``. The
safety metrics (``max_path_deviation``, ``mean_path_deviation``, ``time_outside_corridor``,
``distance_outside_corridor``, ``max_corner_cut``, ``max_overshoot``) are defined in
:mod:`wpsim.kernel.safety`; they are always computed on the true pose.

The robot model (:mod:`wpsim.realism`): ``--robot-model ideal|realistic`` picks a preset, and
one flag per parameter (``--wheel-accel-max``, ``--motor-tau``, …, generated from
:data:`wpsim.realism.PARAMETERS`) overrides it; ``--noise-seed`` seeds the run's noise. Bad values
(a negative time constant, a latency that is not a whole number of control periods, …) are
one-line errors with exit status 2, before any work.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence

import numpy as np
import polars as pl

from wpsim import configfile, defaults, paths
from wpsim._types import F64
from wpsim.commands import _common
from wpsim.configfile import Key, switch
from wpsim.controllers import BUILTIN, Controller, get
from wpsim.errors import Pose
from wpsim.metrics import METRIC_COLUMNS
from wpsim.options import CORRIDOR, PROGRESS, ROBOT, SPEC_KEYS, in_group
from wpsim.paths import Polyline
from wpsim.realism import PARAMETERS, PRESETS, Parameter, Realism, model, parse_value
from wpsim.robot import PARAMETERS as ROBOT_PARAMETERS
from wpsim.robot import Platform, check_step, describe
from wpsim.sim import SimResult, SimSettings, simulate
from wpsim.sweep import random_spec
from wpsim.textformat import text_table

HELP = "simulate one scenario and print its metrics"
DESCRIPTION = (
    "Simulate one robot on one path (a built-in scenario or a CSV file of waypoints) and print "
    "its metrics with units: eq. 12 mean cross-track error (mm), eq. 13 mean velocity error "
    "(mm/s), max and RMS cross-track error (mm), time to goal (s), …"
)
#: Built-in scenarios of ``--scenario``.
SCENARIOS: tuple[str, ...] = ("turn", "complex", "random")
#: Default turn of ``--scenario turn``: the paper's tuning trajectory (3π/4), degrees.
DEFAULT_TURN_DEG = 135.0
#: The noise seed's flag (not a parameter of the model's physics, so not in PARAMETERS).
NOISE_SEED = Parameter("noise_seed", "", "seed of the run's noise (with the run's id), >= 0")


def _plot_file(value: object) -> str:
    """``--plot``'s file: a name ending in .png or .svg, in a directory that exists."""
    text = configfile.text(value)
    if os.path.splitext(text)[1].lower() not in (".png", ".svg"):
        raise ValueError(f"expected a file name ending in .png or .svg, got {text!r}")
    folder = os.path.dirname(text)
    if folder and not os.path.isdir(folder):
        raise ValueError(f"the directory {folder!r} of {text!r} does not exist")
    return text


_PATH = "path (one of --scenario, --waypoints)"
_MODEL = (
    "robot model",
    "actuators, sensing, estimation and timing (wpsim.realism; docs/realism.md)",
)
_PEERS = ", ".join(n for n in BUILTIN if n not in ("standard", "new"))
#: The flags of ``wpsim run``: the path (each None unless given: an option given for the wrong
#: scenario is an error), the controller, the settings, the robot and its model, the output.
FLAGS: tuple[Key, ...] = (
    Key(
        "built-in path (default turn): 'turn' (leg, turn, leg), 'complex' (the Fig. 7-like "
        "trajectory), 'random' (a seeded random polyline)",
        choices=SCENARIOS,
        name="scenario",
        group=_PATH,
        exclusive="path",
    ),
    Key(
        "CSV file of waypoints, one per line, under a header naming the columns x and y "
        "(in mm; or with their unit, x_m,y_m; other columns, such as a heading, are ignored)",
        name="waypoints",
        metavar="FILE",
        group=_PATH,
        exclusive="path",
    ),
    Key(
        "waypoints file: the unit of its numbers when its header does not say (default mm)",
        choices=tuple(paths.UNITS),
        name="units",
        group=_PATH,
    ),
    Key(
        f"turn scenario: turn angle, degrees in [0, 180) (default {DEFAULT_TURN_DEG:g})",
        configfile.finite,
        name="turn-deg",
        metavar="DEG",
        group=_PATH,
    ),
    Key(
        f"turn scenario: length of each leg, mm (default {defaults.TURN_LEG:g})",
        configfile.positive,
        name="leg",
        metavar="MM",
        group=_PATH,
    ),
    Key(
        "random scenario: seed of the generator (default 0)",
        configfile.whole,
        name="seed",
        group=_PATH,
    ),
    *in_group(SPEC_KEYS, _PATH),
    Key(
        f"control law: 'standard' (eq. 6), 'new' (eq. 8), a peer controller ({_PEERS}), an "
        "entry point of the group 'wpsim.controllers', or an import path "
        "'package.module:Class' (default new)",
        default="new",
        name="controller",
        metavar="NAME",
        group="controller",
    ),
    Key(
        "comma-separated gains in the controller's order (standard: k1 1/s, k2 1/mm^2, k3 "
        "1/mm; new: k1 1/mm^2, k2 1/mm); default: the paper's point A (standard "
        "0.03,7.13,7.02; new 1.51,45.84); other controllers: their documented defaults (see "
        "`wpsim.controllers`)",
        configfile.floats,
        name="gains",
        metavar="G1,G2,...",
        group="controller",
    ),
    *_common.SETTINGS,
    ROBOT,
    Key(
        "start pose: x mm, y mm, heading rad (default: on the first waypoint, facing the "
        "second); write --start=-20,5,0 when x is negative",
        lambda v: configfile.floats(v, 3),
        name="start",
        metavar="X,Y,HEADING",
    ),
    Key(
        "preset (default ideal: the paper's model; realistic: an e-puck-like robot)",
        default="ideal",
        choices=sorted(PRESETS),
        name="robot-model",
        group=_MODEL,
    ),
    *(
        Key(
            p.help + (f", {p.unit}" if p.unit and p.unit != "1" else "") + " (default: the "
            "preset's)",
            functools.partial(parse_value, p.name),
            flags=(p.flag,),
            dest=f"rm_{p.name}",
            metavar="VALUE",
            group=_MODEL,
        )
        for p in (*PARAMETERS, NOISE_SEED)
    ),
    dataclasses.replace(
        CORRIDOR,
        help="half-width of the corridor around the path of the safety metrics "
        "(time_outside_corridor, distance_outside_corridor), mm "
        f"(default {CORRIDOR.default:g})",
    ),
    switch("json", "print one JSON object instead of a table"),
    Key(
        "draw the run into FILE (.png or .svg): the path, the waypoints and the robot's "
        "trajectory (true and, under a robot model with an estimator, estimated), and the "
        "cross-track error and omega over time",
        _plot_file,
        name="plot",
        metavar="FILE.png|FILE.svg",
    ),
    dataclasses.replace(
        PROGRESS,
        help="say on stderr when a controller's law is compiled for the first time (default: "
        "only on a terminal)",
    ),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def realism_from_args(args: argparse.Namespace, dt: float) -> Realism:
    """The :class:`Realism` of the robot-model flags (``--robot-model`` and one per parameter,
    over the realistic model of ``--robot`` for a model other than ideal), checked against the
    time step ``dt`` (s). Raises UsageError (one line) for a bad combination."""
    platform: Platform = args.robot
    overrides = dict(platform.realistic) if args.robot_model != "ideal" else {}
    overrides |= {
        p.name: getattr(args, f"rm_{p.name}")
        for p in (*PARAMETERS, NOISE_SEED)
        if getattr(args, f"rm_{p.name}", None) is not None
    }
    try:
        realism = model(args.robot_model, **overrides)
        realism.timing(dt)
    except ValueError as exc:
        raise _common.UsageError(f"robot model: {exc}") from None
    return realism


def model_name(args: argparse.Namespace, realism: Realism) -> str:
    """The robot model's name: the preset's (``--robot-model``; for a model other than ideal,
    the one of ``--robot``'s platform) when no parameter flag changed it, else ``custom``."""
    changed = any(getattr(args, f"rm_{p.name}", None) is not None for p in PARAMETERS)
    return args.robot_model if not changed else realism.label


def realism_record(realism: Realism, name: str | None = None) -> dict[str, object]:
    """The model as JSON values: its name (default :attr:`Realism.label`) and every parameter
    (None for inf / none)."""
    out: dict[str, object] = {"name": realism.label if name is None else name}
    for name, value in realism.to_dict().items():
        out[name] = None if isinstance(value, float) and math.isinf(value) else value
    return out


_TURN_FLAGS = ("turn_deg", "leg")
_RANDOM_FLAGS = ("seed", "spec", "n_waypoints", "segment_length", "turn_range")


def path_from_args(args: argparse.Namespace) -> Polyline:
    """The polyline of ``--scenario`` / ``--waypoints``, validated (raises before simulating)."""
    scenario = args.scenario or "turn"
    chosen = f"--scenario {scenario}" if args.waypoints is None else "--waypoints"
    if chosen != "--scenario turn":
        configfile.check_applies(args, _TURN_FLAGS, "--scenario turn", chosen)
    if chosen != "--scenario random":
        configfile.check_applies(args, _RANDOM_FLAGS, "--scenario random", chosen)
    if args.waypoints is None:
        configfile.check_applies(args, ("units",), "--waypoints", chosen)
    else:
        file = args.waypoints
        if not os.path.exists(file):
            raise _common.UsageError(f"--waypoints: file {file!r} does not exist")
        if os.path.isdir(file):
            raise _common.UsageError(f"--waypoints: {file!r} is a directory, expected a CSV file")
        read = paths.read_waypoints(file, args.units)
        for note in read.notes():
            _common.note(args, note)
        return read.polyline
    if scenario == "turn":
        turn_deg = DEFAULT_TURN_DEG if args.turn_deg is None else args.turn_deg
        leg = defaults.TURN_LEG if args.leg is None else args.leg
        return paths.turn(turn_deg, leg=leg)
    if scenario == "complex":
        return paths.complex_trajectory()
    seed = 0 if args.seed is None else args.seed
    spec, _ = random_spec(args.spec, args.n_waypoints, args.segment_length, args.turn_range)
    (poly,) = paths.random_polylines(1, np.random.default_rng(seed), spec)
    return Polyline(poly.waypoints, name=f"random-seed{seed}")


def parse_gains(values: Sequence[float] | None, controller: Controller) -> F64:
    """(K,) gains for ``controller``: ``values`` checked against its gain names, or its
    defaults when ``values`` is None. Raises UsageError naming the gains on a wrong count."""
    names = tuple(controller.gain_names)
    if values is None:
        return np.array(controller.default_gains, dtype=np.float64)
    if len(values) != len(names):
        raise _common.UsageError(
            f"--gains: controller {controller.name!r} takes {len(names)} gains "
            f"({', '.join(names)}), got {len(values)}"
        )
    return np.array(values, dtype=np.float64)


def start_from_args(args: argparse.Namespace) -> Pose | None:
    """A one-robot :class:`Pose` from ``--start``, or None for the default start."""
    if args.start is None:
        return None
    x, y, heading = args.start
    return Pose(np.array([x]), np.array([y]), np.array([heading]))


def _compiled_law(controller: object) -> object | None:
    from wpsim.controllers import compiled_law

    return compiled_law(controller)


def _t_max(settings_t_max: float | None, length: float, v_ref: float) -> tuple[float, str]:
    """The time limit of a run, s, and how it was chosen."""
    if settings_t_max is not None:
        return settings_t_max, "given"
    return defaults.TIME_FACTOR * length / v_ref + defaults.TIME_SLACK, (
        f"auto: {defaults.TIME_FACTOR:g} x length / v_r + {defaults.TIME_SLACK:g} s"
    )


def _format_value(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def run(args: argparse.Namespace) -> int:
    # Everything the user gave is checked here, before the simulation.
    path = path_from_args(args)
    controller = get(args.controller)
    gains = parse_gains(args.gains, controller)
    settings = dataclasses.replace(_common.settings_from_args(args), corridor=args.corridor)
    platform: Platform = args.robot
    robot = platform.robot
    start = start_from_args(args)
    realism = realism_from_args(args, settings.dt)
    try:
        paths.check_reachable(path, settings.tolerance)
        check_step(robot, settings.dt, settings.tolerance, realism.control_period)
    except ValueError as exc:
        raise _common.UsageError(str(exc)) from None
    if args.gains is None:
        _common.warn_default_gains(args, platform, (controller.name,))
    if not realism.is_ideal and _compiled_law(controller) is None:
        raise _common.UsageError(
            f"--robot-model {realism.label}: controller {controller.name!r} has no compiled law "
            "(only the ideal model runs batched controllers)"
        )

    result = simulate(
        path,
        controller,
        gains,
        robot=robot,
        settings=settings,
        start=start,
        robot_model=realism,
        trace=args.plot is not None,
    )
    metrics = result.run.row(0)
    if args.plot is not None:
        model_text = "" if realism.is_ideal else f", model {model_name(args, realism)}"
        title = (
            f"{controller.name} on {path.name} (robot {platform.name}{model_text}, "
            f"d_T {settings.tolerance:g} mm)"
        )
        _plot(args.plot, result, path, controller.name, settings.tolerance, title)
    t_max, t_max_rule = _t_max(settings.t_max, path.length, robot.v_ref)
    gain_map = dict(zip(result.gain_names, (float(g) for g in gains), strict=True))

    if args.json:
        record = _json_record(
            args, result, metrics, gain_map, path, settings, realism, t_max, t_max_rule
        )
        print(json.dumps(record, allow_nan=False))
        return 0

    gains_txt = ", ".join(f"{k}={v:g}" for k, v in gain_map.items())
    lines = [
        f"controller {result.controller} ({gains_txt}) on {path.name}: "
        f"{path.n_waypoints} waypoints, {path.length:.6g} mm",
        f"robot {platform.name}; dt {settings.dt:g} s; tolerance d_T {settings.tolerance:g} mm; "
        f"t_max {t_max:.6g} s ({t_max_rule}); integrator {settings.integrator}; "
        f"corridor +-{settings.corridor:g} mm",
    ]
    if not platform.is_paper:
        lines.append(f"robot {platform.name}: {describe(robot)}")
    if not realism.is_ideal:
        params = ", ".join(
            f"{k} {_format_value(v)}" for k, v in realism_record(realism).items() if k != "name"
        )
        lines.append(f"robot model {model_name(args, realism)}: {params}")
    if start is not None:
        lines.append(
            f"start pose x {start.x[0]:g} mm, y {start.y[0]:g} mm, heading {start.heading[0]:g} rad"
        )
    rows = [[name, _format_value(metrics[name]), METRIC_COLUMNS[name][1]] for name in metrics]
    for row in rows:  # waypoint 0 is where the robot starts: "2 of 2", not "2" of 3 waypoints
        if row[0] == "waypoints_reached":
            row[1:] = [
                f"{metrics['waypoints_reached']} of {path.n_waypoints - 1}",
                "waypoints after the start (waypoint 0 is where the robot starts)",
            ]
    table = text_table(["metric", "value", "unit"], rows, align="lrl")
    outcome = (
        f"arrived after {metrics['time_to_goal']:.6g} s"
        if metrics["arrived"]
        else f"timed out at t_max = {t_max:.6g} s without reaching the last waypoint"
    )
    sys.stdout.write("\n".join([*lines, "", table, "", outcome]) + "\n")
    return 0


def _plot(
    file: str, result: SimResult, path: Polyline, name: str, tolerance: float, title: str
) -> None:
    """Draw the one run of ``result`` (its trace) into ``file`` (:func:`~wpsim.report.figures.
    one_run`)."""
    from wpsim.report import figures

    assert result.trace is not None
    trace = result.trace.to_polars().filter(pl.col("robot") == 0).sort("step")
    fig, axes = figures.new_mosaic([["path", "cross_track"], ["path", "omega"]])
    with figures.literal_text():
        figures.one_run(
            axes,
            path.waypoints,
            trace,
            label=name,
            tolerance=tolerance,
            title=title,
        )
    figures.save_as(fig, file)


def _json_record(
    args: argparse.Namespace,
    result: SimResult,
    metrics: Mapping[str, object],
    gain_map: dict[str, float],
    path: Polyline,
    settings: SimSettings,
    realism: Realism,
    t_max: float,
    t_max_rule: str,
) -> dict[str, object]:
    """``--json``'s object (the module docstring): the metrics, then what was run, with units."""
    record: dict[str, object] = dict(metrics)
    record["controller"] = result.controller
    record["gains"] = gain_map
    record["path"] = {
        "name": path.name,
        "n_waypoints": path.n_waypoints,
        "length": path.length,
    }
    record["settings"] = {
        "dt": settings.dt,
        "tolerance": settings.tolerance,
        "t_max": t_max,
        "t_max_rule": t_max_rule,
        "integrator": settings.integrator,
        "corridor": settings.corridor,
        "robot": args.robot.name,
    }
    record["robot"] = {"name": args.robot.name, **dataclasses.asdict(args.robot.robot)}
    record["robot_model"] = realism_record(realism, model_name(args, realism))
    record["kernel"] = {
        "engine": result.engine,
        "compile_seconds": result.compile_seconds,
        "compiled_from_cache": result.compiled_from_cache,
    }
    record["units"] = (
        {name: unit for name, (_, unit) in METRIC_COLUMNS.items()}
        | {
            "path.length": "mm",
            "settings.dt": "s",
            "settings.tolerance": "mm",
            "settings.t_max": "s",
            "settings.corridor": "mm",
            "kernel.compile_seconds": "s",
        }
        | {f"robot.{p.name}": p.unit for p in ROBOT_PARAMETERS}
        | {f"robot_model.{p.name}": p.unit for p in PARAMETERS if p.unit}
    )
    return record
