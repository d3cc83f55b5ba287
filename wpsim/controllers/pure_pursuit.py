"""Pure pursuit and regulated pure pursuit on the robot's polyline.

Both chase a lookahead point ("carrot") found by :func:`wpsim.controllers.lookahead.find_carrot`
and steer on the arc toward it: curvature κ = 2 y_L / L² (1/mm; Coulter 1992), with y_L the
carrot's lateral offset in the robot frame (mm, positive to the left) and L the lookahead distance
— replaced by the carrot's distance d where d < L (see
:attr:`~wpsim.controllers.lookahead.Carrot.curvature`) — and ω = v κ.

:class:`PurePursuit` follows MATLAB's ``controllerPurePursuit``: constant linear velocity (there
``DesiredLinearVelocity``, here the robot's v_r), angular velocity saturated at ω_max (there
``MaxAngularVelocity``; here the simulator's soft limit does it), a fixed lookahead distance
(``LookaheadDistance``). MATLAB has no velocity-scaled lookahead; that option comes from Nav2 /
adaptive pure pursuit. At the constant speed v_r it only gives the constant L = clamp(v_r t_L)
(after step 0, where the remembered speed is 0 and L = L_min); it matters for the regulated one.

:class:`RegulatedPurePursuit` follows Nav2's regulated pure pursuit (Macenski et al. 2023,
``nav2_regulated_pure_pursuit_controller``), without its obstacle terms: linear velocity regulated
by curvature, rotation in place toward the carrot when it lies too far to the side, slowing on
approach to the goal.

Speed for the velocity-scaled lookahead. Nav2 scales L with the measured speed; a wpsim controller
does not see the applied speed, so it keeps its own previous command, clipped to [v_min, v_max]
(what the simulator applies unless the wheel limit binds), in ``memory[0]``.

ω_r (the paper's reference angular velocity) is not used by either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wpsim.controllers.lookahead import (
    MAX_SEGMENTS,
    curvature,
    find_carrot,
    remaining_length,
    velocity_scaled,
)
from wpsim.kernel.records import Err, Ref

_FIXED = (("lookahead",), (45.0,), ((5.0, 500.0),))
_SCALED = (
    ("lookahead_time", "min_lookahead", "max_lookahead"),
    (1.5, 24.0, 72.0),
    ((0.0, 10.0), (5.0, 500.0), (5.0, 500.0)),
)


def pure_pursuit_law(
    err: Err,
    ref: Ref,
    gains,
    memory,
    velocity_scaled_: bool,
    through_waypoints: bool,
    max_segments: int,
) -> tuple[float, float]:
    """One robot's pure pursuit command (see :class:`PurePursuit`); the variant is
    ``law_options`` = (velocity_scaled, through_waypoints, max_segments), compiled in."""
    if velocity_scaled_:
        lookahead = velocity_scaled(memory[0], gains[0], gains[1], gains[2])
    else:
        lookahead = gains[0]
    _, y_r, d2 = find_carrot(err, ref, lookahead, through_waypoints, max_segments)
    v = ref.v_ref
    if velocity_scaled_:
        memory[0] = min(max(v, ref.v_min), ref.v_max)
    return v, v * curvature(y_r, d2, lookahead)


def rpp_law(
    err: Err,
    ref: Ref,
    gains,
    memory,
    velocity_scaled_: bool,
    use_rotate_to_heading: bool,
    through_waypoints: bool,
    max_segments: int,
) -> tuple[float, float]:
    """One robot's regulated pure pursuit command (steps 1–5 of :class:`RegulatedPurePursuit`);
    ``law_options`` = (velocity_scaled, use_rotate_to_heading, through_waypoints,
    max_segments)."""
    v_r = ref.v_ref
    w_max = ref.omega_max
    if velocity_scaled_:
        lookahead = velocity_scaled(memory[0], gains[0], gains[1], gains[2])
        j = 3
    else:
        lookahead = gains[0]
        j = 1
    min_radius = gains[j]
    min_speed = gains[j + 1]
    j += 2
    rotate_min_angle = 0.0
    if use_rotate_to_heading:
        rotate_min_angle = gains[j]
        j += 1
    approach_dist = gains[j]
    min_approach = gains[j + 1]
    x_r, y_r, d2 = find_carrot(err, ref, lookahead, through_waypoints, max_segments)
    kappa = curvature(y_r, d2, lookahead)
    abs_k = abs(kappa)
    # 2. curvature regulation: v_r · min(1, r / r_min) with r = 1 / |κ|
    scale = 1.0 / (abs_k * min_radius) if abs_k * min_radius > 1.0 else 1.0
    v = min(max(v_r * scale, min_speed), v_r)
    # 3. approach scaling near the goal; the path length left is at least the straight
    # distance to the goal, so only a robot closer than approach_dist needs it
    gx = ref.path[ref.last_index, 0]
    gy = ref.path[ref.last_index, 1]
    ex = gx - err.x
    ey = gy - err.y
    # d_goal = hypot(ex, ey) is needed only below approach_dist: farther away (by a margin far
    # above the roundings of hypot and of ex² + ey²) it is skipped, with the same decision
    if ex * ex + ey * ey <= approach_dist * approach_dist * (1.0 + 1e-9):
        d_goal = math.hypot(ex, ey)
        if d_goal < approach_dist and remaining_length(err, ref) < approach_dist:
            v = min(v, max(v * d_goal / approach_dist, min_approach))
    # 4. ω = v κ, with the curvature kept when ω would exceed ω_max
    omega = v * kappa
    if abs(omega) > w_max:
        v = w_max / abs_k
        omega = w_max if kappa > 0.0 else -w_max
    # 5. rotate to heading
    # (atan2 decides only when the carrot may lie beyond rotate_min_angle: for x_r > 0,
    # |α| = atan(|y_r| / x_r) ≤ |y_r| / x_r, so below the margin the decision is the same and
    # the atan2 call, 19 ns, is skipped)
    if use_rotate_to_heading and not (
        x_r > 0.0 and abs(y_r) < x_r * rotate_min_angle * (1.0 - 1e-9)
    ):
        alpha = math.atan2(y_r, x_r)
        if abs(alpha) > rotate_min_angle:
            v = 0.0
            omega = w_max if alpha >= 0.0 else -w_max
    if velocity_scaled_:
        memory[0] = min(max(v, ref.v_min), ref.v_max)
    return v, omega


def _suffix(velocity_scaled_: bool, through_waypoints: bool) -> str:
    return ("_vs" if velocity_scaled_ else "") + ("" if through_waypoints else "_cut")


@dataclass(frozen=True, slots=True)
class PurePursuit:
    """Pure pursuit (Coulter 1992) in the form of MATLAB's ``controllerPurePursuit``:

    v = v_r,   ω = v κ,   κ = 2 y_L / min(d, L)²   (the simulator clips ω to ±ω_max).

    Gains (the columns of ``gains``), fixed lookahead: ``lookahead`` L, mm. Velocity-scaled:
    ``lookahead_time`` t_L (s), ``min_lookahead`` and ``max_lookahead`` (mm), with
    L = min(max(v_prev t_L, L_min), L_max).

    Default L = 45 mm for the paper's robot (v_r = 40 mm/s, ω_max = 0.75 rad/s, so a turning
    radius of at least v_r / ω_max = 53 mm): the best of L ∈ {5, …, 120} mm on 100 sharp-turn
    polylines by the paper's rule for point "A" (least eq. 12² + eq. 13²; eq. 13 is 0 here, so
    least eq. 12). Below L ≈ 20 mm the carrot lies inside the robot's turning circle after a
    sharp turn and the robot can orbit it (53 % arrive at L = 10 mm). Velocity-scaled defaults:
    Nav2's (1.5 s, 0.3 m, 0.9 m at 0.5 m/s) scaled by travel time to v_r = 40 mm/s: 1.5 s,
    24 mm, 72 mm.

    Attributes:
        velocity_scaled: scale L with the speed (Nav2's ``use_velocity_scaled_lookahead_dist``).
        through_waypoints: the carrot never passes the active waypoint (see
            :mod:`wpsim.controllers.lookahead`); False gives classic corner-cutting pursuit, which
            misses sharp-turn waypoints by more than d_T and must loop back for them (eq. 11).
        max_segments: segments searched per step when ``through_waypoints`` is False.
    """

    velocity_scaled: bool = False
    through_waypoints: bool = True
    max_segments: int = MAX_SEGMENTS

    @property
    def name(self) -> str:
        return "pure_pursuit" + _suffix(self.velocity_scaled, self.through_waypoints)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return (_SCALED if self.velocity_scaled else _FIXED)[0]

    @property
    def default_gains(self) -> tuple[float, ...]:
        return (_SCALED if self.velocity_scaled else _FIXED)[1]

    @property
    def gain_bounds(self) -> tuple[tuple[float, float], ...]:
        return (_SCALED if self.velocity_scaled else _FIXED)[2]

    @property
    def memory_size(self) -> int:
        return 1 if self.velocity_scaled else 0

    law = staticmethod(pure_pursuit_law)

    @property
    def law_options(self) -> tuple[bool, bool, int]:
        """The variant, compiled into the kernel: (velocity_scaled, through_waypoints,
        max_segments)."""
        return (bool(self.velocity_scaled), bool(self.through_waypoints), int(self.max_segments))


#: Nav2's defaults scaled to the paper's robot by travel time at v_r = 40 mm/s (Nav2: 0.5 m/s).
_RPP_FIXED = (("lookahead",), (48.0,), ((5.0, 500.0),))
_RPP_GAINS = (
    ("min_radius", "min_speed", "rotate_min_angle", "approach_dist", "min_approach_speed"),
    (72.0, 20.0, 0.785, 80.0, 4.0),
    ((1.0, 1000.0), (0.0, 80.0), (0.05, 3.1), (0.0, 500.0), (0.0, 80.0)),
)


@dataclass(frozen=True, slots=True)
class RegulatedPurePursuit:
    """Regulated pure pursuit in the style of Nav2's RPP (no obstacle/cost terms). Per lane:

    1. carrot and κ as in :class:`PurePursuit`; α = atan2(y_L, x_L), the carrot's bearing;
    2. curvature regulation: with r = 1/|κ|, v = v_r · r / r_min if r < r_min
       (``regulated_linear_scaling_min_radius``), then v = min(max(v, v_min_reg), v_r)
       (``regulated_linear_scaling_min_speed``);
    3. approach scaling: if the path length left to the goal is below ``approach_dist``,
       v = min(v, max(v · d_goal / approach_dist, ``min_approach_speed``)), d_goal the straight
       distance to the last waypoint (Nav2's ``approach_velocity_scaling_dist`` and
       ``min_approach_linear_velocity``);
    4. ω = v κ; if |ω| > ω_max, v is lowered to ω_max / |κ| so the arc's curvature is kept
       (wpsim's addition: otherwise the simulator's ω limit would flatten the arc);
    5. rotate to heading (``use_rotate_to_heading``, Nav2's ``shouldRotateToPath``): if
       |α| > ``rotate_min_angle``, v = 0 and ω = sign(α) ω_max instead (Nav2's
       ``rotate_to_heading_angular_vel``; wpsim turns at the robot's ω_max and has no
       acceleration limit, so ``max_angular_accel`` has no counterpart).

    Gains: the lookahead gains of :class:`PurePursuit`, then ``min_radius`` (mm), ``min_speed``
    (mm/s), ``rotate_min_angle`` (rad; absent when ``use_rotate_to_heading`` is False),
    ``approach_dist`` (mm), ``min_approach_speed`` (mm/s). Defaults: Nav2's defaults (at
    0.5 m/s: lookahead 0.6 m, r_min 0.9 m, min speed 0.25 m/s, 0.785 rad, approach 1.0 m,
    min approach speed 0.05 m/s) scaled to the paper's robot by travel time at v_r = 40 mm/s:
    L = 48 mm, r_min = 72 mm, v_min_reg = 20 mm/s, 0.785 rad, approach_dist = 80 mm,
    min_approach_speed = 4 mm/s. On this benchmark the two speed regulations cost eq. 13 and
    buy almost no cross-track error: on 100 sharp-turn polylines, the approach scaling adds
    2.1 mm/s to eq. 13 (8.58 against 6.50 without it) for 0.1 mm less eq. 12; the paper's
    rule for point "A" would switch both off (see docs/controllers.md).

    Attributes:
        velocity_scaled: scale L with the previous speed command (``memory[0]``).
        use_rotate_to_heading: step 2 on or off.
        through_waypoints, max_segments: as in :class:`PurePursuit`.
    """

    velocity_scaled: bool = False
    use_rotate_to_heading: bool = True
    through_waypoints: bool = True
    max_segments: int = MAX_SEGMENTS

    @property
    def name(self) -> str:
        return (
            "rpp"
            + _suffix(self.velocity_scaled, self.through_waypoints)
            + ("" if self.use_rotate_to_heading else "_norotate")
        )

    def _parts(self) -> tuple[tuple, tuple, tuple]:
        la = _SCALED if self.velocity_scaled else _RPP_FIXED
        keep = [i for i in range(5) if self.use_rotate_to_heading or i != 2]
        return tuple(la[j] + tuple(_RPP_GAINS[j][i] for i in keep) for j in range(3))

    @property
    def gain_names(self) -> tuple[str, ...]:
        return self._parts()[0]

    @property
    def default_gains(self) -> tuple[float, ...]:
        return self._parts()[1]

    @property
    def gain_bounds(self) -> tuple[tuple[float, float], ...]:
        return self._parts()[2]

    @property
    def memory_size(self) -> int:
        return 1 if self.velocity_scaled else 0

    law = staticmethod(rpp_law)

    @property
    def law_options(self) -> tuple[bool, bool, bool, int]:
        """The variant, compiled into the kernel: (velocity_scaled, use_rotate_to_heading,
        through_waypoints, max_segments)."""
        return (
            bool(self.velocity_scaled),
            bool(self.use_rotate_to_heading),
            bool(self.through_waypoints),
            int(self.max_segments),
        )
