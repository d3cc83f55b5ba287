"""Posture error (eq. 3, 4) and cross-track error (eq. 9, 10).

Sign conventions: x_e is the distance to the active waypoint along the robot's heading, y_e to its
left (mm); θ_e = θ_wk − θ wrapped to [−π, π), rad; the cross-track error T is negative when the
robot is to the left of the segment k−1 → k (eq. 9 as printed), mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpsim._types import F64
from wpsim.kernel import fmath


@dataclass(frozen=True, slots=True)
class Pose:
    """Poses of a batch: x, y in mm, heading in rad; each (N,)."""

    x: F64
    y: F64
    heading: F64

    def __post_init__(self) -> None:
        x, y, h = (
            np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (self.x, self.y, self.heading)
        )
        if not (x.shape == y.shape == h.shape) or x.ndim != 1:
            raise ValueError(
                f"pose fields must be (N,) arrays of one shape, got x {x.shape}, y {y.shape}, "
                f"heading {h.shape}"
            )
        for name, a in (("x", x), ("y", y), ("heading", h)):
            if not np.isfinite(a).all():
                i = int(np.argmin(np.isfinite(a)))
                raise ValueError(f"start pose of robot {i} has a non-finite {name} ({a[i]})")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "heading", h)

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True, slots=True)
class TrackingError:
    """What a controller sees of the robot at one step, for the N lanes of a batch; all (N,).

    Attributes:
        x_e, y_e: posture error in the robot frame (eq. 3), mm.
        cos_theta_e, sin_theta_e: cos θ_e and sin θ_e, computed as x_e/d and y_e/d (exact,
            and cheaper than trigonometry); at d = 0 they are 1 and 0.
        cross_track: T, eq. 9, mm.
        distance: d = √(x_e² + y_e²), distance to the active waypoint, mm (eq. 11).
        x, y: robot position, mm.
        cos_heading, sin_heading: cos θ and sin θ of the robot heading.
    """

    x_e: F64
    y_e: F64
    cos_theta_e: F64
    sin_theta_e: F64
    cross_track: F64
    distance: F64
    x: F64
    y: F64
    cos_heading: F64
    sin_heading: F64

    @property
    def theta_e(self) -> F64:
        """Heading error θ_wk − θ (eq. 3, 4 with atan2), wrapped to [−π, π), rad; (N,).

        Computed on access (atan2 of y_e and x_e), since the paper's laws only need sin θ_e and
        cos θ_e."""
        return heading_error(self.x_e, self.y_e)


def heading_error(x_e: F64, y_e: F64) -> F64:
    """θ_e = atan2(y_e, x_e) wrapped to [−π, π) (eq. 3, 4: equal to θ_wk − θ wrapped), rad."""
    theta_e = fmath.arctan2(y_e, x_e)
    return np.where(theta_e == np.pi, -np.pi, theta_e)


def posture_error(x: F64, y: F64, heading: F64, x_w: F64, y_w: F64) -> tuple[F64, F64, F64]:
    """Eq. 3 and 4: posture error (x_e mm, y_e mm, θ_e rad in [−π, π)) of robots at (x, y, θ)
    with respect to waypoint (x_w, y_w). θ_wk uses atan2 (four quadrants)."""
    dx, dy = x_w - x, y_w - y
    c, s = fmath.cos(heading), fmath.sin(heading)
    theta_w = fmath.arctan2(dy, dx)  # eq. 4
    theta_e = (theta_w - heading + np.pi) % (2 * np.pi) - np.pi
    return c * dx + s * dy, -s * dx + c * dy, theta_e


def cross_track_error(x: F64, y: F64, x_w: F64, y_w: F64, phi: F64) -> F64:
    """Eq. 9: T = sin φ (x − x_wk) − cos φ (y − y_wk), mm, with φ the direction of the segment
    from waypoint k−1 to waypoint k (eq. 10, rad)."""
    return fmath.sin(phi) * (x - x_w) - fmath.cos(phi) * (y - y_w)
