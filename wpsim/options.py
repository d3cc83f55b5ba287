"""Options that several commands and config files share, each declared once as a
:class:`wpsim.configfile.Key`: the random-polyline distribution (``wpsim run``, ``wpsim
sweep``, ``wpsim tune``), one run's simulation settings (``run``, ``paper``, ``tune``), the
robot preset, the safety corridor and the progress bar. A command or a config class takes a
key as it is or with its group changed (:func:`in_group`).
"""

from __future__ import annotations

import argparse
import dataclasses

from wpsim import configfile, defaults, paths
from wpsim.configfile import Key
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.paths import RandomPolylineSpec
from wpsim.robot import parse_robot
from wpsim.sim import INTEGRATORS

__all__ = [
    "CORRIDOR",
    "DT",
    "INTEGRATOR",
    "PROGRESS",
    "RANDOM_SPECS",
    "ROBOT",
    "SETTINGS",
    "SPEC_KEYS",
    "TOLERANCE",
    "T_MAX",
    "in_group",
]

#: Presets of the random-polyline distribution (key ``spec``).
RANDOM_SPECS: dict[str, RandomPolylineSpec] = {"sharp": paths.SHARP, "any-turn": paths.ANY_TURN}
#: The group of one run's simulation settings in ``--help``.
SETTINGS = "simulation settings"

_RANGE = dict(parse=lambda v: configfile.floats(v, 2), metavar="MIN,MAX")
#: ``spec``, ``n-waypoints``, ``segment-length``, ``turn-range``: the distribution of random
#: polylines, a preset with (min, max) ranges replaced (:func:`wpsim.sweep.random_spec`).
SPEC_KEYS: tuple[Key, ...] = (
    Key(
        "random scenario: preset distribution (default sharp: turns of 120-170 degrees; "
        "any-turn: 0-170 degrees)",
        name="spec",
        choices=sorted(RANDOM_SPECS),
    ),
    Key(
        "random scenario: range of the number of waypoints (overrides the preset)",
        name="n-waypoints",
        **_RANGE,
    ),
    Key(
        "random scenario: range of segment lengths, mm (overrides the preset)",
        name="segment-length",
        **_RANGE,
    ),
    Key(
        "random scenario: range of turn magnitudes, degrees (overrides the preset)",
        name="turn-range",
        **_RANGE,
    ),
)


def _setting(name: str, help: str, default: float | None = None, metavar: str = "S") -> Key:
    return Key(help, configfile.positive, default, metavar=metavar, group=SETTINGS, name=name)


#: One run's time step, s.
DT = _setting("dt", f"time step, s (default {defaults.DT:g})", defaults.DT)
#: Waypoint tolerance d_T of eq. 11, mm.
TOLERANCE = _setting(
    "tolerance",
    f"waypoint tolerance d_T of eq. 11, mm (default {defaults.TOLERANCE:g})",
    defaults.TOLERANCE,
    "MM",
)
#: Time limit per run, s (None: the simulator's bound).
T_MAX = _setting(
    "t-max",
    f"time limit per run, s (default {defaults.TIME_FACTOR:g} x path length / v_r + "
    f"{defaults.TIME_SLACK:g} s)",
)
#: The posture update.
INTEGRATOR = Key(
    f"posture update over dt (default {defaults.INTEGRATOR}): forward Euler, or the exact "
    "unicycle arc for a held command",
    default=defaults.INTEGRATOR,
    choices=INTEGRATORS,
    group=SETTINGS,
    name="integrator",
)
#: The robot (:func:`wpsim.robot.parse_robot`): a preset, a robot file, or (in a file) a table.
ROBOT = Key(
    "the robot: a preset (paper: Table II, w_T 54 mm, v_r 40 mm/s; turtlebot3: ROBOTIS "
    "TurtleBot3 Burger, w_T 160 mm, v_r 110 mm/s), a robot file FILE.toml, or either with "
    ",KEY=VALUE overrides (paper,v-ref=60); keys, units and sources: docs/robots.md "
    "(default paper)",
    parse_robot,
    "paper",
    metavar="NAME|FILE.toml",
    name="robot",
)
#: Half-width of the safety metrics' corridor, mm (:mod:`wpsim.kernel.safety`).
CORRIDOR = Key(
    "half-width of the safety metrics' corridor around the path, mm "
    f"(default {DEFAULT_CORRIDOR:g})",
    configfile.nonnegative,
    DEFAULT_CORRIDOR,
    metavar="W",
    name="corridor",
)
#: The progress bar of a long command (a flag only).
PROGRESS = Key(
    "progress bar on stderr (default: only on a terminal)",
    action=argparse.BooleanOptionalAction,
    file=False,
    name="progress",
)


def in_group(keys: tuple[Key, ...], group: str | tuple[str, str] | None) -> tuple[Key, ...]:
    """``keys`` in the ``--help`` group ``group``."""
    return tuple(dataclasses.replace(k, group=group) for k in keys)
