"""The robot model of a simulation beyond the paper's kinematics: actuators, sensing and
estimation, control timing (issue 13). :class:`Realism` holds its parameters; two presets,
:data:`IDEAL` (the paper's model, what wpsim always simulated) and :data:`REALISTIC` (a small
differential-drive robot like the e-puck, every value with its source below).

What each part does, in the order of the paper's Fig. 4 (the kernel's stages,
:mod:`wpsim.kernel.stages`):

- **Timing.** The controller runs every ``control_period`` s (a whole multiple of dt; None for
  every step): posture estimation, waypoint selector (eq. 11, on the *estimated* pose: the
  robot only knows its estimate), errors (eq. 3, 4, 9, 10 on the estimate), the control law,
  the soft limits and eq. 7 with the wheel clip. Between updates the command is held (zero-order
  hold). The commanded wheel speeds reach the motors ``latency`` s later (a whole number of
  control periods; a FIFO per robot; the motors get 0 rad/s until the first command arrives).
- **Actuators, per wheel**, every step, on the command that reached them: a deadband (|u| below
  ``deadband`` rad/s gives 0), a first-order lag of time constant ``motor_tau`` s discretised
  exactly for a target held over dt (ω ← u + (ω − u) e^{−dt/τ}), then the angular-acceleration
  limit (the change of ω in one step is clipped to ±``wheel_accel_max`` dt). The body moves by
  eq. 5 of the *delivered* wheel speeds (eq. 2, the chosen integrator, held over the step).
  The commanded wheel speeds (after eq. 7's clip) and the delivered ones are both logged.
- **Sensing.** Each wheel's encoder accumulates the wheel's rotation with two errors: a
  systematic scale error ε (one per wheel and run, normal with σ = ``wheel_scale_sigma``) and a
  per-step slip noise of standard deviation ``slip_sigma`` √s mm on a travel of s mm (so its
  variance grows linearly with the distance travelled, the usual odometry error model). The
  estimator sees whole ticks, ``encoder_ticks`` per revolution (0: no quantisation). The body's
  true motion has no slip: the errors are those of odometry against the ground truth.
- **Estimation** (``estimator = "odometry"``; ``"true"`` lets the controller see the true pose):
  dead reckoning from the tick counts at each control update, eq. 2 integrated with the
  simulation's integrator over the wheel travels since the last update. With ``fix_rate`` > 0
  absolute pose fixes (an external tracking system: the true pose plus normal noise of σ
  ``fix_sigma_xy`` mm on x and y and ``fix_sigma_heading`` rad on θ) arrive every 1/fix_rate s,
  asynchronously: each is fused at the first control update at or after its arrival (the pose
  at that update: no fix latency beyond the wait), by an **extended Kalman filter**. Why an EKF
  rather than a complementary filter: the fix noise and the odometry noise are both modelled
  here, so the filter's gains follow from them (and from the time since the last fix) instead
  of a blending constant that wpsim would have to choose; its covariance is propagated with the
  odometry error model above (per-step errors white, variance slip_sigma² |s| + scale² s² +
  the tick quantisation's Δ²/6 per wheel; Thrun, Burgard & Fox, *Probabilistic Robotics*, the
  odometry motion model). The systematic scale error is not estimated: it is what drifts
  between fixes. The robot knows its start pose exactly.
- **Noise.** Seeded per run: every random draw is a counter-based hash (SplitMix64's output
  function) of a per-run key, made from ``noise_seed`` and the run's own id, and of (step,
  stream). A run's noise therefore never depends on its batch, lane, thread or neighbours: a
  batch of N runs equals N runs of one, bit for bit (numba's ``np.random`` keeps one state per
  thread and is not used). The per-step slip noise is uniform (one 64-bit draw per step gives
  both wheels' values, scaled to the σ above): its sum over the hundreds of steps of a leg is
  normal to within the central limit theorem, and it costs a multiply-and-shift hash instead of
  a logarithm, a square root and a sine. Scale errors are normal (Box–Muller, once per
  run); fix noise is the Irwin–Hall sum of four uniforms (one draw per coordinate, unit
  variance, bounded at ±2√3 σ: a tracking system's error has no far tail either).

Metrics are always computed on the true pose (:mod:`wpsim.metrics`), and a run ends when the
robot *believes* it has arrived (the selector on the estimate) or at the time limit.

The realistic preset (:data:`REALISTIC`; a value without a source is wpsim's assumption, and
says why):

==================  ==========  =============================================================
parameter           value       source
==================  ==========  =============================================================
encoder_ticks       1000        e-puck: stepper motors of 20 steps per revolution with a 50:1
                                gear, 1000 steps per wheel revolution (e-puck.org, "Mechanics
                                of the e-puck"); the encoder is the step counter (Cyberbotics'
                                Webots e-puck model: position sensor resolution 2π/1000 rad)
motor_tau           0 s         a stepper runs at the commanded step rate: no first-order lag
                                (e-puck.org: stepper motors)
deadband            0 rad/s     a stepper has no deadband (same source)
wheel_accel_max     25 rad/s²   wpsim's assumption: no published figure for the e-puck; a
                                stepper commanded a speed step it cannot follow loses steps,
                                so a firmware ramp is assumed that reaches the e-puck's
                                maximum wheel speed of one revolution per second (e-puck.org:
                                about 1000 steps/s) in 0.25 s
control_period      0.06 s      Cyberbotics' Webots e-puck sample controllers step every
                                64 ms (``TIME_STEP = 64``); rounded to a whole multiple of
                                wpsim's dt = 10 ms (and of 5 and 20 ms)
latency             0.06 s      one control period: a command computed at one update reaches
                                the motors at the next (wpsim's assumption for a remote
                                controller over a radio link: measured wireless command
                                spacing of small educational robots is 60–64 ms, Makeblock
                                forum measurement of the mBot over Bluetooth and 2.4 GHz)
estimator           odometry    the paper's Fig. 4 posture-estimation block "with the help of
                                odometry or by using any other localization method"
wheel_scale_sigma   0.002       wpsim's assumption: a 0.2 % wheel-diameter mismatch, twice
                                the 0.1 % that CVRA's odometry calibration guide treats as the
                                level calibration must reach ("Odometry calibration",
                                cvra.ch); the e-puck's O-ring tyres are only "about 41 mm"
slip_sigma          0.05 √mm    wpsim's assumption: a wheel's travel error of 1.6 mm (σ) per
                                metre, a heading error of 0.04 rad per metre on the 54 mm
                                track, the order of an uncalibrated small robot on a smooth
                                floor
fix_rate            10 Hz       wpsim's assumption: an overhead tracking system whose poses
                                reach the robot over the same radio link as its commands
fix_sigma_xy        1 mm        Vicon positioning error in dynamic experiments below 2 mm
                                (Merriaux et al., "A Study of Vicon System Positioning
                                Performance", Sensors 17(7):1591, 2017); static 0.15 mm
fix_sigma_heading   0.02 rad    derived: √2 · 1 mm over a 70 mm marker baseline (the
                                e-puck's body diameter, e-puck.org)
==================  ==========  =============================================================

The robot's geometry and limits stay the paper's Table II (:data:`wpsim.robot.PAPER`: w_T
54 mm, d_w 40 mm, which match the e-puck's about 53 mm and 41 mm; its wheel limit of 5 rad/s
is below the e-puck's 2π rad/s, so every command of the paper's box is one the e-puck can run).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from wpsim._types import I64

ESTIMATORS: tuple[str, ...] = ("true", "odometry")


@dataclass(frozen=True, slots=True)
class Parameter:
    """One realism parameter: its field, unit, command-line flag and help."""

    name: str
    unit: str
    help: str

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def key(self) -> str:
        """Its key in a sweep file."""
        return self.name.replace("_", "-")


#: Every parameter of :class:`Realism` but ``noise_seed``, in field order.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("wheel_accel_max", "rad/s^2", "wheel angular-acceleration limit (inf: none)"),
    Parameter("motor_tau", "s", "first-order motor lag time constant (0: none)"),
    Parameter("deadband", "rad/s", "motor deadband: commands below it give 0 (0: none)"),
    Parameter("estimator", "", "what the controller sees: 'true' pose or 'odometry' estimate"),
    Parameter("encoder_ticks", "ticks/rev", "encoder resolution per wheel revolution (0: exact)"),
    Parameter("wheel_scale_sigma", "1", "per-run systematic wheel scale error, sigma (relative)"),
    Parameter("slip_sigma", "sqrt(mm)", "per-step slip noise: sigma * sqrt(travel in mm)"),
    Parameter("fix_rate", "Hz", "absolute pose fixes fused by an EKF (0: none)"),
    Parameter("fix_sigma_xy", "mm", "pose fix noise on x and y, sigma"),
    Parameter("fix_sigma_heading", "rad", "pose fix noise on the heading, sigma"),
    Parameter("control_period", "s", "control period, a whole multiple of dt (0: every step)"),
    Parameter("latency", "s", "command latency, a whole number of control periods"),
)

#: Relative tolerance of "a whole multiple" (periods given in decimal seconds).
_WHOLE = 1e-9


def _whole_ratio(a: float, b: float) -> int | None:
    """a / b if it is a whole number ≥ 1 to within :data:`_WHOLE`, else None."""
    q = a / b
    n = round(q)
    return n if n >= 1 and abs(q - n) <= _WHOLE * max(1.0, q) else None


@dataclass(frozen=True, slots=True)
class Timing:
    """:class:`Realism`'s periods in steps of one dt (:meth:`Realism.timing`).

    Attributes:
        control_every: steps per control period P (≥ 1).
        latency_periods: command latency L in control periods (≥ 0).
        fixes_per_step: pose fixes per step (fix_rate · dt), 0 for none.
        control_period: P·dt, s.
    """

    control_every: int
    latency_periods: int
    fixes_per_step: float
    control_period: float


@dataclass(frozen=True, slots=True)
class Realism:
    """Parameters of the robot model (module docstring); the defaults are :data:`IDEAL`.

    Attributes:
        wheel_accel_max: rad/s², > 0; ``math.inf`` for no limit.
        motor_tau: s, ≥ 0.
        deadband: rad/s, ≥ 0.
        estimator: "true" or "odometry".
        encoder_ticks: ticks per wheel revolution, ≥ 0 (0: the exact wheel angle).
        wheel_scale_sigma: relative, ≥ 0 (< 0.5).
        slip_sigma: √mm, ≥ 0.
        fix_rate: Hz, ≥ 0 (0: no fixes; needs ``estimator = "odometry"``).
        fix_sigma_xy: mm, ≥ 0. fix_sigma_heading: rad, ≥ 0 (both > 0 with fixes).
        control_period: s, > 0, or None for every step (checked against dt by :meth:`timing`).
        latency: s, ≥ 0, a whole number of control periods.
        noise_seed: int ≥ 0, the seed of every run's noise (with the run's own id).
    """

    wheel_accel_max: float = math.inf
    motor_tau: float = 0.0
    deadband: float = 0.0
    estimator: str = "true"
    encoder_ticks: int = 0
    wheel_scale_sigma: float = 0.0
    slip_sigma: float = 0.0
    fix_rate: float = 0.0
    fix_sigma_xy: float = 0.0
    fix_sigma_heading: float = 0.0
    control_period: float | None = None
    latency: float = 0.0
    noise_seed: int = 0

    def __post_init__(self) -> None:
        def number(name: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
                raise ValueError(f"{name} must be a number, got {value!r}")
            return float(value)

        if not number("wheel_accel_max") > 0:
            raise ValueError(
                f"wheel_accel_max must be > 0 rad/s^2 (inf for no limit), got "
                f"{self.wheel_accel_max!r}"
            )
        for name, unit in (
            ("motor_tau", "s"),
            ("deadband", "rad/s"),
            ("slip_sigma", "sqrt(mm)"),
            ("fix_rate", "Hz"),
            ("fix_sigma_xy", "mm"),
            ("fix_sigma_heading", "rad"),
            ("latency", "s"),
        ):
            value = number(name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0 {unit}, got {value!r}")
        scale = number("wheel_scale_sigma")
        if not (math.isfinite(scale) and 0 <= scale < 0.5):
            raise ValueError(f"wheel_scale_sigma must be in [0, 0.5) (relative), got {scale!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(
                f"estimator must be one of {', '.join(ESTIMATORS)}, got {self.estimator!r}"
            )
        ticks = self.encoder_ticks
        if isinstance(ticks, bool) or not isinstance(ticks, int | np.integer) or ticks < 0:
            raise ValueError(f"encoder_ticks must be a whole number >= 0, got {ticks!r}")
        if self.control_period is not None:
            cp = number("control_period")
            if not (math.isfinite(cp) and cp > 0):
                raise ValueError(f"control_period must be a finite number > 0 s, got {cp!r}")
        seed = self.noise_seed
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"noise_seed must be a whole number >= 0, got {seed!r}")
        if seed >= 1 << 63:
            raise ValueError(f"noise_seed must be below 2**63, got {seed}")
        if self.fix_rate > 0 and self.estimator != "odometry":
            raise ValueError("fix_rate > 0 needs estimator = 'odometry' (fixes are fused with it)")
        if self.fix_rate > 0 and not (self.fix_sigma_xy > 0 and self.fix_sigma_heading > 0):
            raise ValueError(
                "fix_rate > 0 needs fix_sigma_xy > 0 mm and fix_sigma_heading > 0 rad (the EKF "
                "weighs a fix by its noise; a perfect fix would be a division by zero)"
            )
        if self.estimator == "true" and (
            self.encoder_ticks or self.wheel_scale_sigma or self.slip_sigma
        ):
            raise ValueError(
                "encoder_ticks, wheel_scale_sigma and slip_sigma act on odometry; with "
                "estimator = 'true' the controller sees the true pose (set estimator = "
                "'odometry' or leave them 0)"
            )
        object.__setattr__(self, "encoder_ticks", int(ticks))
        object.__setattr__(self, "noise_seed", int(seed))

    # ----------------------------------------------------------------------- derived

    @property
    def is_ideal(self) -> bool:
        """Whether this is the paper's model (:data:`IDEAL`, whatever the noise seed): the
        simulator then runs today's kernel, with today's results bit for bit."""
        return dataclasses.replace(self, noise_seed=0) == IDEAL

    @property
    def label(self) -> str:
        """``ideal`` or ``realistic`` for a preset (any noise seed), else ``custom``."""
        plain = dataclasses.replace(self, noise_seed=0)
        for name, preset in PRESETS.items():
            if plain == preset:
                return name
        return "custom"

    @property
    def has_noise(self) -> bool:
        """Whether any random draw is made (else ``noise_seed`` changes nothing)."""
        odo = self.estimator == "odometry"
        fixes = self.fix_rate > 0 and (self.fix_sigma_xy > 0 or self.fix_sigma_heading > 0)
        return odo and (self.wheel_scale_sigma > 0 or self.slip_sigma > 0 or fixes)

    def timing(self, dt: float) -> Timing:
        """The periods in steps of ``dt`` (s).

        Raises:
            ValueError: the control period is not a whole multiple of dt, or the latency not a
                whole number of control periods.
        """
        if self.control_period is None:
            every = 1
        else:
            n = _whole_ratio(self.control_period, dt)
            if n is None:
                raise ValueError(
                    f"control_period {self.control_period:g} s is not a whole multiple of "
                    f"dt = {dt:g} s"
                )
            every = n
        period = every * dt
        if self.latency == 0:
            lat = 0
        else:
            n = _whole_ratio(self.latency, period)
            if n is None:
                raise ValueError(
                    f"latency {self.latency:g} s is not a whole number of control periods "
                    f"({period:g} s)"
                )
            lat = n
        fix = float(self.fix_rate) * dt
        return Timing(every, lat, fix, period)

    def to_dict(self) -> dict[str, object]:
        """The parameters by field name (``control_period`` None for every step)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes: object) -> Realism:
        """A copy with ``changes`` (field names), validated."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


#: The paper's model: perfect pose, commands applied in the same step, control at every step.
IDEAL = Realism()

#: A robot that can exist: the e-puck-like model of the module docstring's table.
REALISTIC = Realism(
    wheel_accel_max=25.0,
    motor_tau=0.0,
    deadband=0.0,
    estimator="odometry",
    encoder_ticks=1000,
    wheel_scale_sigma=0.002,
    slip_sigma=0.05,
    fix_rate=10.0,
    fix_sigma_xy=1.0,
    fix_sigma_heading=0.02,
    control_period=0.06,
    latency=0.06,
)

#: The presets by name (``--robot-model``).
PRESETS: dict[str, Realism] = {"ideal": IDEAL, "realistic": REALISTIC}


def parse_value(name: str, value: object) -> object:
    """A parameter's value from text or a TOML value (``inf``, ``none`` for control_period);
    ValueError naming the expected form."""
    if name == "estimator":
        if value not in ESTIMATORS:
            raise ValueError(f"expected one of {', '.join(ESTIMATORS)}, got {value!r}")
        return value
    if name in ("encoder_ticks", "noise_seed"):
        try:
            number = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ValueError(f"expected a whole number, got {value!r}") from None
        if isinstance(value, bool) or number != int(number):
            raise ValueError(f"expected a whole number, got {value!r}")
        return int(number)
    if name == "control_period" and (value is None or str(value).strip().lower() in ("none", "0")):
        return None
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"expected a number, got {value!r}") from None


def model(preset: str = "ideal", **overrides: object) -> Realism:
    """The preset ``preset`` with ``overrides`` (field names), validated in :class:`Realism`.

    Raises:
        ValueError: an unknown preset or field, or a bad value (one line).
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown robot model {preset!r}; choose {', '.join(PRESETS)}")
    known = {f.name for f in dataclasses.fields(Realism)}
    for key in overrides:
        if key not in known:
            raise ValueError(
                f"unknown realism parameter {key!r}; choose {', '.join(sorted(known))}"
            )
    return dataclasses.replace(PRESETS[preset], **overrides)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- per-run keys

_GAMMA = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_MASK = (1 << 64) - 1


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's output function on uint64 arrays (the kernel's ``mix64``)."""
    z = z.copy()
    z ^= z >> np.uint64(30)
    z *= np.uint64(_M1)
    z ^= z >> np.uint64(27)
    z *= np.uint64(_M2)
    z ^= z >> np.uint64(31)
    return z


def run_keys(noise_seed: int, ids: I64) -> np.ndarray:
    """(R,) uint64 per-run noise keys from the seed and each run's own id (R,) (any int64):
    key = mix(mix(seed·γ + 1) + id·γ), γ the golden-ratio increment of SplitMix64."""
    with np.errstate(over="ignore"):
        seed = np.array([(int(noise_seed) * _GAMMA + 1) & _MASK], dtype=np.uint64)
        base = _mix(seed)[0]
        z = np.asarray(ids, dtype=np.int64).astype(np.uint64) * np.uint64(_GAMMA) + base
        return _mix(z)
