"""``wpsim run``: simulate one robot on one path and print its metrics.

Examples::

    wpsim run --scenario turn --turn-deg 135 --controller new --json
    wpsim run --scenario complex --controller standard --gains 0.03,7.13,7.02 --dt 0.005
    wpsim run --waypoints path.csv --tolerance 5 --integrator exact --t-max 120
    wpsim run --scenario turn --turn-deg 150 --controller standard --corridor 10

The output is a table of the metrics of :mod:`wpsim.metrics` with their units, or with
``--json`` one JSON object: the metrics of :meth:`wpsim.metrics.RunMetrics.row` at the top level
(``time_to_goal`` is null if the robot did not arrive; ``max_corner_cut`` and ``max_overshoot``
are null for a path without turns), plus ``controller``, ``gains``, ``path``, ``settings``
(with ``corridor``, the safety metrics' corridor half-width, mm, ``--corridor``), ``kernel``
(``engine``: "fused" or "batched"; ``compile_seconds``: time spent compiling the step kernel,
or loading it from the on-disk cache; ``compiled_from_cache``) and ``units``. The safety
metrics (``max_path_deviation``, ``mean_path_deviation``, ``time_outside_corridor``,
``distance_outside_corridor``, ``max_corner_cut``, ``max_overshoot``) are defined in
:mod:`wpsim.kernel.safety`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from wpsim import defaults
from wpsim.commands import _common
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.metrics import METRIC_COLUMNS
from wpsim.sim import simulate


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

    result = simulate(path, controller, gains, robot=robot, settings=settings, start=start)
    metrics = result.run.row(0)
    t_max, t_max_rule = _t_max(settings.t_max, path.length, robot.v_ref)
    gain_map = dict(zip(result.gain_names, (float(g) for g in gains), strict=True))

    if args.json:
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
        record["kernel"] = {
            "engine": result.engine,
            "compile_seconds": result.compile_seconds,
            "compiled_from_cache": result.compiled_from_cache,
        }
        record["units"] = {name: unit for name, (_, unit) in METRIC_COLUMNS.items()} | {
            "path.length": "mm",
            "settings.dt": "s",
            "settings.tolerance": "mm",
            "settings.t_max": "s",
            "settings.corridor": "mm",
            "kernel.compile_seconds": "s",
        }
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
