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
import sys
from collections.abc import Mapping

from wpsim import defaults
from wpsim.cli import UsageError
from wpsim.commands import _common
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.metrics import METRIC_COLUMNS
from wpsim.paths import Polyline
from wpsim.realism import PARAMETERS, PRESETS, Parameter, Realism, model, parse_value
from wpsim.sim import SimResult, SimSettings, simulate

#: The noise seed's flag (not a parameter of the model's physics, so not in PARAMETERS).
NOISE_SEED = Parameter("noise_seed", "", "seed of the run's noise (with the run's id), >= 0")


def add_realism_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--robot-model`` and one flag per :data:`wpsim.realism.PARAMETERS` (and
    ``--noise-seed``), each default None: the preset's value."""
    group = parser.add_argument_group(
        "robot model", "actuators, sensing, estimation and timing (wpsim.realism; docs/realism.md)"
    )
    group.add_argument(
        "--robot-model",
        choices=sorted(PRESETS),
        default="ideal",
        help="preset (default ideal: the paper's model; realistic: an e-puck-like robot)",
    )
    for p in (*PARAMETERS, NOISE_SEED):
        unit = f", {p.unit}" if p.unit and p.unit != "1" else ""
        group.add_argument(
            p.flag,
            dest=f"rm_{p.name}",
            type=_common.arg_type(functools.partial(parse_value, p.name), p.name),
            default=None,
            metavar="VALUE",
            help=f"{p.help}{unit} (default: the preset's)",
        )


def realism_from_args(args: argparse.Namespace, dt: float) -> Realism:
    """The :class:`Realism` of the flags of :func:`add_realism_options`, checked against the
    time step ``dt`` (s). Raises UsageError (one line) for a bad combination."""
    overrides = {
        p.name: getattr(args, f"rm_{p.name}")
        for p in (*PARAMETERS, NOISE_SEED)
        if getattr(args, f"rm_{p.name}", None) is not None
    }
    try:
        realism = model(args.robot_model, **overrides)
        realism.timing(dt)
    except ValueError as exc:
        raise UsageError(f"robot model: {exc}") from None
    return realism


def realism_record(realism: Realism) -> dict[str, object]:
    """The model as JSON values: its name and every parameter (None for inf / none)."""
    out: dict[str, object] = {"name": realism.label}
    for name, value in realism.to_dict().items():
        out[name] = None if isinstance(value, float) and math.isinf(value) else value
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="simulate one scenario and print its metrics",
        description="Simulate one robot on one path (a built-in scenario or a CSV file of "
        "waypoints) and print its metrics with units: eq. 12 mean cross-track error (mm), eq. 13 "
        "mean velocity error (mm/s), max and RMS cross-track error (mm), time to goal (s), …",
    )
    _common.add_path_options(parser)
    _common.add_controller_options(parser)
    _common.add_settings_options(parser)
    _common.add_robot_option(parser)
    _common.add_start_option(parser)
    add_realism_options(parser)
    parser.add_argument(
        "--corridor",
        type=_common.corridor_width,
        default=DEFAULT_CORRIDOR,
        metavar="W",
        help="half-width of the corridor around the path of the safety metrics "
        f"(time_outside_corridor, distance_outside_corridor), mm (default {DEFAULT_CORRIDOR:g})",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of a table"
    )
    parser.set_defaults(func=run)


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
    path = _common.path_from_args(args)
    controller, gains = _common.controller_from_args(args)
    settings = dataclasses.replace(_common.settings_from_args(args), corridor=args.corridor)
    robot = _common.robot_from_args(args)
    start = _common.start_from_args(args)
    realism = realism_from_args(args, settings.dt)
    if not realism.is_ideal and _compiled_law(controller) is None:
        raise UsageError(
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
    )
    metrics = result.run.row(0)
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
        f"robot {args.robot}; dt {settings.dt:g} s; tolerance d_T {settings.tolerance:g} mm; "
        f"t_max {t_max:.6g} s ({t_max_rule}); integrator {settings.integrator}; "
        f"corridor +-{settings.corridor:g} mm",
    ]
    if not realism.is_ideal:
        params = ", ".join(
            f"{k} {_format_value(v)}" for k, v in realism_record(realism).items() if k != "name"
        )
        lines.append(f"robot model {realism.label}: {params}")
    if start is not None:
        lines.append(
            f"start pose x {start.x[0]:g} mm, y {start.y[0]:g} mm, heading {start.heading[0]:g} rad"
        )
    rows = [[name, _format_value(metrics[name]), METRIC_COLUMNS[name][1]] for name in metrics]
    table = _common.text_table(["metric", "value", "unit"], rows, align="lrl")
    outcome = (
        f"arrived after {metrics['time_to_goal']:.6g} s"
        if metrics["arrived"]
        else f"timed out at t_max = {t_max:.6g} s without reaching the last waypoint"
    )
    sys.stdout.write("\n".join([*lines, "", table, "", outcome]) + "\n")
    return 0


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
        "robot": args.robot,
    }
    record["robot_model"] = realism_record(realism)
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
        | {f"robot_model.{p.name}": p.unit for p in PARAMETERS if p.unit}
    )
    return record
