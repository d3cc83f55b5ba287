"""A user's own controller written as a scalar law, which wpsim compiles (the fast way).

Run it from the repository root (the directory that holds ``examples/``)::

    wpsim run --controller examples.my_law:LineOfSight --scenario turn --turn-deg 135
    wpsim evaluate examples.my_law:LineOfSight --out reports/example

The second gives it a scorecard: the benchmark suite (data/suites/v1.toml) beside the six
built-ins, ranked with 95 % intervals under the ideal and the realistic robot
(``reports/example/index.html``; docs/evaluate.md).

``wpsim.controllers.get`` imports ``examples.my_law`` (from ``sys.path``, else from the current
working directory) and instantiates ``LineOfSight()`` with no arguments.

When to use a law. Whenever numba can compile the code: plain arithmetic, ``math``, ``if`` /
``else``, loops, the helpers of :mod:`wpsim.controllers.laws` and other ``numba.njit``
functions. The law is written for ONE robot: no masks, no ``np.where``. wpsim compiles it into
its fused step kernel the first time it is used (about 10 s) and caches the result on disk, so
later runs start at once (``wpsim run --json`` reports ``kernel.compile_seconds``: ~10 s the
first time, 0.2 s after). Measured cost of this law (``bench/bench_sim.py::bench_peer``):
55 ns per robot-step at N = 4096 on one core (eq. 8 compiled: 20 ns; its atan and atan2 cost
most of the difference); for comparison, eq. 8 in numpy on the batched path
(``examples/my_batched.py``) takes 31 ns per robot-step at N = 16 384 and 26 µs per step at
N = 1, against 0.3 µs per step compiled.

What the law sees (:mod:`wpsim.kernel.records`): ``err`` (x_e, y_e, cos/sin θ_e, the
cross-track error T of eq. 9, the distance to the waypoint, the pose), ``ref`` (the active
waypoint, the segment direction φ of eq. 10, k, v_r, ω_r, the limits, dt and the polyline),
``gains`` (the robot's K gains) and ``memory`` (its ``memory_size`` floats, zero at the start,
writable). It returns (v, ω) in mm/s and rad/s, before any limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wpsim.controllers.laws import ahead_of_waypoint, segment_heading_error, theta_e, wrap


def line_of_sight(err, ref, gains, memory):
    """ψ_d = φ + atan(T / Δ), e = wrap(ψ_d − θ) before waypoint k along φ (the bearing error θ_e
    past it), ω = k_h e, v = v_r max(cos e, 0)."""
    delta, k_h = gains[0], gains[1]
    if ahead_of_waypoint(err, ref) > 0.0:
        e = wrap(segment_heading_error(err, ref) + math.atan(err.cross_track / delta))
    else:
        e = theta_e(err)
    return ref.v_ref * max(math.cos(e), 0.0), k_h * e


@dataclass(frozen=True, slots=True)
class LineOfSight:
    """Line-of-sight guidance (as used for ships and AUVs): steer toward the point on the active
    segment a distance Δ ahead of the robot's projection.

    ψ_d = φ + atan(T / Δ), ω = k_h · wrap(ψ_d − θ), v = v_r · max(cos(ψ_d − θ), 0),

    with φ the segment direction (eq. 10) and T the cross-track error (eq. 9, negative to the left
    of the segment). Past the active waypoint (without having reached it) the robot steers for the
    waypoint itself. Gains: ``delta`` Δ (mm) and ``k_h`` (1/s). Units: mm, mm/s, rad/s.
    """

    name: str = "line_of_sight"
    gain_names: tuple[str, ...] = ("delta", "k_h")
    default_gains: tuple[float, ...] = (30.0, 3.0)
    gain_bounds: tuple[tuple[float, float], ...] = ((1.0, 500.0), (0.1, 20.0))
    memory_size: int = 0
    law = staticmethod(line_of_sight)
