"""Robot parameters and the wheel/body velocity conversions (paper eq. 2, 5, 7, Table II).

Wheel convention. The paper's eq. 5 gives ``ω = d_w (ω1 − ω2) / (2 w_T)``, so ω (counter-clockwise
positive, x east, y north) is positive when wheel 1 turns faster. Physically that makes wheel 1 the
**right** wheel, although the paper's text calls it "left". wpsim keeps the equations exactly as
printed and names the wheels by their physics: ``wheel_right`` is the paper's ω1 and ``wheel_left``
is its ω2. Wheel speeds are angular, in rad/s.

Presets (:data:`PRESETS`, ``--robot NAME``; docs/robots.md gives every value's source): ``paper``,
Table II, and ``turtlebot3``, ROBOTIS' TurtleBot3 Burger. A robot of one's own is a robot file
(``--robot FILE.toml``: the keys of :data:`PARAMETERS`, each with its unit, a ``preset`` to start
from and a ``[realistic]`` table of the realistic model's parameters) or a sweep or tuning file's
``[robot]`` table; :func:`parse_robot` reads all of them into a :class:`Platform`, checked
(:func:`check_usable`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

from wpsim._types import F64


@dataclass(frozen=True, slots=True)
class Robot:
    """Parameters of a differential-drive robot (shared by every robot of a batch).

    Attributes:
        wheel_track: w_T, distance between the wheel contact points, mm.
        wheel_diameter: d_w, mm.
        v_ref: v_r, reference linear velocity, mm/s.
        omega_ref: ω_r, reference angular velocity, rad/s.
        v_min: soft lower limit on the commanded linear velocity, mm/s.
        v_max: soft upper limit on the commanded linear velocity, mm/s.
        omega_max: soft limit on |ω|, rad/s.
        wheel_speed_max: limit on |wheel angular speed|, rad/s (each wheel is clipped to it).
    """

    wheel_track: float
    wheel_diameter: float
    v_ref: float
    omega_ref: float
    v_min: float
    v_max: float
    omega_max: float
    wheel_speed_max: float

    def __post_init__(self) -> None:
        for name in (
            "wheel_track",
            "wheel_diameter",
            "v_ref",
            "omega_ref",
            "v_min",
            "v_max",
            "omega_max",
            "wheel_speed_max",
        ):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"robot.{name} must be a finite number, got {value!r}")
        for name in ("wheel_track", "wheel_diameter"):
            if getattr(self, name) <= 0:
                raise ValueError(f"robot.{name} must be > 0 mm, got {getattr(self, name)}")
        for name in ("omega_max", "wheel_speed_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"robot.{name} must be >= 0 (a limit), got {getattr(self, name)}")
        if self.v_max < 0:
            raise ValueError(f"robot.v_max must be >= 0 (a limit), got {self.v_max}")
        if self.v_min > self.v_max:
            raise ValueError(
                f"robot.v_min ({self.v_min} mm/s) must not exceed robot.v_max ({self.v_max} mm/s)"
            )

    @property
    def wheel_radius(self) -> float:
        """Wheel radius d_w / 2, mm."""
        return self.wheel_diameter / 2

    def body_to_wheels(self, v: F64, omega: F64) -> tuple[F64, F64]:
        """Eq. 7: body velocities (mm/s, rad/s) to wheel speeds (ω1 = right, ω2 = left), rad/s."""
        d, w = self.wheel_diameter, self.wheel_track
        return (2.0 * v + w * omega) / d, (2.0 * v - w * omega) / d

    def wheels_to_body(self, wheel_right: F64, wheel_left: F64) -> tuple[F64, F64]:
        """Eq. 5: wheel speeds (rad/s) to body velocities v (mm/s) and ω (rad/s)."""
        d, w = self.wheel_diameter, self.wheel_track
        return d * (wheel_right + wheel_left) / 4.0, d * (wheel_right - wheel_left) / (2.0 * w)


#: Table II of the paper. The wheel limit is not in the paper; 5.0 rad/s is just below the
#: 5.01 rad/s that v_max and ω_max together ask of the outer wheel, so with this preset it binds
#: only in that corner of the (v, ω) box.
PAPER = Robot(
    wheel_track=54.0,
    wheel_diameter=40.0,
    v_ref=40.0,
    omega_ref=0.0,
    v_min=0.0,
    v_max=80.0,
    omega_max=0.75,
    wheel_speed_max=5.0,
)

#: ROBOTIS TurtleBot3 Burger, from ROBOTIS' own repositories (docs/robots.md gives each value's
#: file and line): w_T 160 mm and wheel radius 33 mm (``turtlebot3_node/param/burger.yaml``
#: lines 10-11 of ROBOTIS-GIT/turtlebot3); v_max 220 mm/s and ω_max 2.84 rad/s, the published
#: maximum (``turtlebot3_teleop/.../teleop_keyboard.py`` lines 50-51); the wheel limit 61 rpm =
#: 6.388 rad/s of the firmware (ROBOTIS-GIT/OpenCR, ``turtlebot3_burger.h`` line 31, which
#: makes its own v_max 210.8 mm/s out of it). v_r = 110 mm/s, half of v_max as Table II's v_r is
#: half of its v_max (wpsim's choice: ROBOTIS publishes no reference speed).
TURTLEBOT3_BURGER = Robot(
    wheel_track=160.0,
    wheel_diameter=66.0,
    v_ref=110.0,
    omega_ref=0.0,
    v_min=0.0,
    v_max=220.0,
    omega_max=2.84,
    wheel_speed_max=61 * 2 * math.pi / 60,
)

#: Body parameters of the presets by name (``--robot NAME``).
PRESETS: dict[str, Robot] = {"paper": PAPER, "turtlebot3": TURTLEBOT3_BURGER}

#: Each preset's realistic robot model (``--robot-model realistic``) as (field, value)
#: overrides of :data:`wpsim.realism.REALISTIC` (the e-puck-like model that suits the paper's
#: robot). TurtleBot3 Burger: 4096 encoder ticks per revolution (the Dynamixel XL430's 0.088°
#: per tick, OpenCR ``turtlebot3_core_config.h`` line 64), control every 30 ms with one period
#: of latency (the firmware's motor loop runs at 30 Hz, line 45 of the same file: 33 ms, which
#: wpsim rounds to a whole number of 10 ms steps), and a wheel acceleration limit of
#: 2.5 m/s² / 33 mm = 75.8 rad/s² (the largest acceleration ROBOTIS' own navigation stack
#: commands, ``turtlebot3_navigation2/param/burger.yaml`` line 428). The rest (slip, wheel
#: scale, pose fixes) stays the realistic preset's.
REALISTIC_OVERRIDES: dict[str, tuple[tuple[str, object], ...]] = {
    "paper": (),
    "turtlebot3": (
        ("wheel_accel_max", 2500.0 / 33.0),
        ("encoder_ticks", 4096),
        ("control_period", 0.03),
        ("latency", 0.03),
    ),
}


@dataclass(frozen=True, slots=True)
class Parameter:
    """One robot parameter as a robot file and ``--robot NAME,KEY=VALUE`` give it.

    Attributes:
        name: the field of :class:`Robot`.
        unit: its unit.
        help: what it is.
    """

    name: str
    unit: str
    help: str

    @property
    def key(self) -> str:
        """Its key in a robot file (and a sweep or tuning file's ``[robot]`` table)."""
        return self.name.replace("_", "-")


#: The parameters of a robot file, in :class:`Robot`'s field order.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("wheel_track", "mm", "w_T, distance between the wheels' contact points"),
    Parameter("wheel_diameter", "mm", "d_w, wheel diameter (or give wheel-radius)"),
    Parameter("v_ref", "mm/s", "v_r, reference linear velocity (> 0, at most v-max)"),
    Parameter("omega_ref", "rad/s", "ω_r, reference angular velocity"),
    Parameter("v_min", "mm/s", "soft lower limit of the commanded linear velocity"),
    Parameter("v_max", "mm/s", "soft upper limit of the commanded linear velocity"),
    Parameter("omega_max", "rad/s", "soft limit of |ω| (> 0)"),
    Parameter("wheel_speed_max", "rad/s", "limit of each wheel's angular speed (> 0)"),
)
#: ``wheel-radius`` (mm): another way to give the wheel diameter (2 × the radius).
WHEEL_RADIUS = "wheel-radius"
#: The key of a robot file's table of realistic-model parameters (``[realistic]``).
REALISTIC = "realistic"
#: The key of a robot file naming the preset it starts from (``preset = "turtlebot3"``).
BASE = "preset"


@dataclass(frozen=True, slots=True)
class Platform:
    """A robot as ``--robot`` and a ``robot`` key give it: a preset, a robot file or a table.

    Attributes:
        name: the preset's name, the file's name, or ``custom``.
        robot: its body parameters (mm, mm/s, rad/s).
        realistic: (field, value) overrides of :data:`wpsim.realism.REALISTIC`, applied by
            every robot model but ideal (the preset's, then the file's).
        spec: the text it was given as (for an equivalent command line).
    """

    name: str
    robot: Robot
    realistic: tuple[tuple[str, object], ...] = ()
    spec: str = ""

    @property
    def is_paper(self) -> bool:
        """Whether the body is the paper's Table II robot (the gains of the paper suit it)."""
        return self.robot == PAPER


def label(robot: Robot) -> str:
    """The preset whose body ``robot`` is, else ``custom``."""
    return next((name for name, r in PRESETS.items() if r == robot), "custom")


def _number(key: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ValueError(f"{key}: expected a number ({unit}), got {value!r}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"{key}: expected a number ({unit}), got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{key}: must be a finite number ({unit}), got {value!r}")
    return number


def check_usable(robot: Robot, where: str = "robot") -> Robot:
    """``robot`` if a controller can drive it along a path, else ValueError naming the
    parameter and its unit: v_ref > 0 and within [v_min, v_max], ω_max > 0, and a wheel limit
    that allows v_ref (2 v_r / d_w rad/s, eq. 7 at ω = 0)."""
    keys = {p.name: p.key for p in PARAMETERS}
    if not robot.v_ref > 0:
        raise ValueError(f"{where}: {keys['v_ref']} must be > 0 mm/s, got {robot.v_ref:g}")
    if not robot.v_min <= robot.v_ref <= robot.v_max:
        raise ValueError(
            f"{where}: {keys['v_ref']} ({robot.v_ref:g} mm/s) must lie within v-min ... v-max "
            f"({robot.v_min:g} ... {robot.v_max:g} mm/s)"
        )
    if not robot.omega_max > 0:
        raise ValueError(f"{where}: omega-max must be > 0 rad/s (the robot must turn)")
    need = 2.0 * robot.v_ref / robot.wheel_diameter
    if not robot.wheel_speed_max >= need:
        raise ValueError(
            f"{where}: wheel-speed-max {robot.wheel_speed_max:g} rad/s is below the "
            f"{need:.4g} rad/s that v-ref {robot.v_ref:g} mm/s asks of each wheel "
            f"(2 v_r / d_w, eq. 7)"
        )
    return robot


def _from_table(table: Mapping[str, object], where: str, spec: str) -> Platform:
    """The platform of a robot table (a robot file's keys, or a ``[robot]`` table)."""
    from wpsim.configfile import realism_table

    known = (BASE, *(p.key for p in PARAMETERS), WHEEL_RADIUS, REALISTIC)
    for key in table:
        if key not in known:
            raise ValueError(f"{where}: unknown key {key!r}; the keys are: {', '.join(known)}")
    base = table.get(BASE, "paper")
    if not isinstance(base, str) or base not in PRESETS:
        raise ValueError(f"{where}: {BASE}: expected one of {', '.join(PRESETS)}, got {base!r}")
    if "wheel-diameter" in table and WHEEL_RADIUS in table:
        raise ValueError(f"{where}: give wheel-diameter or {WHEEL_RADIUS}, not both")
    values = {p.name: getattr(PRESETS[base], p.name) for p in PARAMETERS}
    for p in PARAMETERS:
        if p.key in table:
            values[p.name] = _number(f"{where}: {p.key}", table[p.key], p.unit)
    if WHEEL_RADIUS in table:
        radius = _number(f"{where}: {WHEEL_RADIUS}", table[WHEEL_RADIUS], "mm")
        values["wheel_diameter"] = 2 * radius
    try:
        robot = Robot(**values)
    except ValueError as exc:
        message = str(exc)
        for p in PARAMETERS:
            message = message.replace(f"robot.{p.name}", p.key)
        raise ValueError(f"{where}: {message}") from None
    check_usable(robot, where)
    realistic = dict(REALISTIC_OVERRIDES[base])
    if REALISTIC in table:
        try:
            realistic.update(realism_table(table[REALISTIC]))
        except ValueError as exc:
            raise ValueError(f"{where}: {REALISTIC}: {exc}") from None
    _check_model(realistic, where)
    given = [k for k in table if k != BASE]
    name = base if not given else "custom"
    return Platform(name, robot, tuple(realistic.items()), spec)


def _check_model(realistic: Mapping[str, object], where: str) -> None:
    from wpsim.realism import model

    try:
        model("realistic", **realistic)
    except ValueError as exc:
        raise ValueError(f"{where}: {REALISTIC}: {exc}") from None


def read_robot_file(path: str) -> Platform:
    """The platform of the robot file ``path`` (TOML; docs/robots.md). Raises ValueError (one
    line, naming the file and the key) for a missing file or a bad value."""
    from wpsim.configfile import read_toml

    table = read_toml(path, "robot file")
    platform = _from_table(table, path, path)
    name = platform.name if platform.name != "custom" else os.path.basename(path)
    return dataclasses.replace(platform, name=name)


def parse_robot(value: object) -> Platform:
    """A robot as a flag or a key gives it (ValueError, one line, for anything else):

    - a :class:`Platform` (returned as is) or a :class:`Robot`;
    - a preset's name (:data:`PRESETS`) or a robot file ``FILE.toml``, optionally followed by
      ``,KEY=VALUE`` overrides (``turtlebot3,v-ref=150``);
    - a table (a sweep or tuning file's ``[robot]``): the keys of a robot file.
    """
    if isinstance(value, Platform):
        return value
    if isinstance(value, Robot):
        name = label(value)
        return Platform(name, value, REALISTIC_OVERRIDES.get(name, ()), name)
    if isinstance(value, Mapping):
        return _from_table(value, "robot", "")
    if not isinstance(value, str) or not value.strip():
        raise ValueError(
            f"expected a preset ({', '.join(PRESETS)}), a robot file FILE.toml or a table, "
            f"got {value!r}"
        )
    head, *rest = (part.strip() for part in value.split(","))
    overrides: dict[str, object] = {}
    for item in rest:
        key, sep, v = item.partition("=")
        if not sep:
            raise ValueError(f"expected NAME|FILE.toml[,KEY=VALUE...], got {item!r} in {value!r}")
        overrides[key.strip()] = v.strip()
    if head in PRESETS:
        base = Platform(head, PRESETS[head], REALISTIC_OVERRIDES[head], head)
    elif head.endswith(".toml"):
        if not os.path.exists(head):
            raise ValueError(f"robot file {head!r} does not exist")
        base = read_robot_file(head)
    else:
        raise ValueError(
            f"unknown robot {head!r}; choose a preset ({', '.join(PRESETS)}) or a robot file "
            "FILE.toml (docs/robots.md)"
        )
    if not overrides:
        return dataclasses.replace(base, spec=value)
    table: dict[str, object] = {p.key: getattr(base.robot, p.name) for p in PARAMETERS}
    if WHEEL_RADIUS in overrides:
        del table["wheel-diameter"]
    table.update(overrides)
    where = f"--robot {value}"
    if REALISTIC in overrides:
        raise ValueError(f"{where}: give the realistic model's parameters in a robot file")
    platform = _from_table(table, where, value)
    _check_model(dict(base.realistic), where)
    return Platform("custom", platform.robot, base.realistic, value)


def table_of(platform: Platform) -> dict[str, object]:
    """A robot table (a sweep or tuning file's ``[robot]``) that :func:`parse_robot` reads back
    as ``platform``'s robot and realistic model."""
    out: dict[str, object] = {p.key: getattr(platform.robot, p.name) for p in PARAMETERS}
    if platform.realistic:
        out[REALISTIC] = {k.replace("_", "-"): v for k, v in platform.realistic}
    return out


def describe(robot: Robot) -> str:
    """One line of the body parameters with units."""
    return (
        f"w_T {robot.wheel_track:g} mm, d_w {robot.wheel_diameter:g} mm, v_r {robot.v_ref:g} "
        f"mm/s, ω_r {robot.omega_ref:g} rad/s, v in [{robot.v_min:g}, {robot.v_max:g}] mm/s, "
        f"|ω| <= {robot.omega_max:g} rad/s, wheels <= {robot.wheel_speed_max:.4g} rad/s"
    )


def top_speed(robot: Robot) -> float:
    """The fastest the robot can drive, mm/s: v_max, or less if the wheel limit binds
    (d_w / 2 × the wheel limit, eq. 5 with both wheels at it)."""
    return min(robot.v_max, robot.wheel_speed_max * robot.wheel_diameter / 2)


def check_step(robot: Robot, dt: float, tolerance: float, period: float | None = None) -> None:
    """ValueError (one line) if the robot can cross the waypoint tolerance circle (diameter
    2 d_T, eq. 11) between two updates of the waypoint selector, and so pass a waypoint without
    the selector seeing it: :func:`top_speed` × the update interval (``dt`` s, or the robot
    model's control ``period`` s if longer) > 2 × ``tolerance`` mm."""
    interval = dt if period is None else max(dt, period)
    speed = top_speed(robot)
    step = speed * interval
    if step > 2 * tolerance:
        what = f"dt {dt:g} s" if interval == dt else f"control period {interval:g} s"
        raise ValueError(
            f"{what} is too long for the tolerance d_T = {tolerance:g} mm: at up to {speed:g} "
            f"mm/s the robot moves up to {step:.4g} mm between two updates of the waypoint "
            f"selector, more than the {2 * tolerance:g} mm across the tolerance circle (2 d_T, "
            f"eq. 11), so it can pass a waypoint unseen; use at most {2 * tolerance / speed:.3g} s "
            "or a larger tolerance"
        )
