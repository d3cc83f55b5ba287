"""Helpers for scalar control laws (compiled with numba; callable from Python as well).

A law is a plain function ``law(err, ref, gains, memory) -> (v, omega)`` of one robot (see
:mod:`wpsim.kernel.records` for ``err`` and ``ref``); wpsim compiles it into its step kernel. It
may call ``math`` functions, these helpers, and other ``numba.njit`` functions.
"""

from __future__ import annotations

import math

import numba


@numba.njit(inline="always")
def wrap(a):
    """Angle wrapped to [−π, π), rad: (a + π) mod 2π − π (Python's modulo, sign of 2π).

    For a + π in [0, 2π) the modulo is a + π itself (fmod is exact and leaves it unchanged), so
    that case skips it: the same bits, without the fmod call (measured 7 ns, and a call spills
    every live floating-point register)."""
    t = a + math.pi
    if 0.0 <= t < 2.0 * math.pi:
        return t - math.pi
    return t % (2.0 * math.pi) - math.pi


@numba.njit(inline="always")
def theta_e(err):
    """θ_e = atan2(y_e, x_e) wrapped to [−π, π) (eq. 3, 4: θ_wk − θ wrapped), rad."""
    t = math.atan2(err.y_e, err.x_e)
    return -math.pi if t == math.pi else t


@numba.njit(inline="always")
def segment_heading_error(err, ref):
    """φ − θ wrapped to (−π, π], rad: from the robot's heading θ to the direction φ of the
    active segment k−1 → k (eq. 10)."""
    cp, sp = ref.segment_cos, ref.segment_sin
    ch, sh = err.cos_heading, err.sin_heading
    return math.atan2(sp * ch - cp * sh, cp * ch + sp * sh)


@numba.njit(inline="always")
def ahead_of_waypoint(err, ref):
    """Distance from the robot to the active waypoint k measured along φ, mm: positive while the
    robot has not yet passed waypoint k along its segment."""
    return (ref.waypoint_x - err.x) * ref.segment_cos + (ref.waypoint_y - err.y) * ref.segment_sin
