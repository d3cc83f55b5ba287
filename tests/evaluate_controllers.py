"""Misbehaving controllers for tests/test_evaluate.py, batched (numpy, so that no kernel is
compiled for them): eq. 8 until the robot's active waypoint is waypoint 3, which only a
polyline of 4 waypoints or more reaches, then each misbehaves in its own way. A polyline of 3
waypoints (the paper's turns) never sees it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpsim.controllers import Command, Reference
from wpsim.errors import TrackingError

#: The active waypoint from which the controllers below misbehave.
BAD_FROM = 3


def eq8(err: TrackingError, ref: Reference, gains: np.ndarray) -> Command:
    """The paper's eq. 8 on (N,) arrays (mm/s, rad/s)."""
    r = ref.robot
    omega = r.v_ref * (gains[:, 0] * err.cross_track + gains[:, 1] * err.sin_theta_e)
    return Command(r.v_ref * err.cos_theta_e, omega + r.omega_ref)


@dataclass(frozen=True, slots=True)
class Raising:
    """Raises ZeroDivisionError once a robot's active waypoint is :data:`BAD_FROM`."""

    name: str = "raising"
    gain_names: tuple[str, ...] = ("k1", "k2")
    default_gains: tuple[float, ...] = (1.51, 45.84)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 50.0), (0.0, 50.0))
    memory_size: int = 0

    def command(self, err: TrackingError, ref: Reference, gains: np.ndarray, memory: np.ndarray):
        if (ref.index >= BAD_FROM).any():
            raise ZeroDivisionError("waypoint 3 is too far")
        return eq8(err, ref, gains)


@dataclass(frozen=True, slots=True)
class NotFinite:
    """Returns v = NaN for the robots whose active waypoint is :data:`BAD_FROM`."""

    name: str = "not_finite"
    gain_names: tuple[str, ...] = ("k1", "k2")
    default_gains: tuple[float, ...] = (1.51, 45.84)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 50.0), (0.0, 50.0))
    memory_size: int = 0

    def command(self, err: TrackingError, ref: Reference, gains: np.ndarray, memory: np.ndarray):
        c = eq8(err, ref, gains)
        return Command(np.where(ref.index >= BAD_FROM, np.nan, c.v), c.omega)


@dataclass(frozen=True, slots=True)
class Stuck:
    """Never moves: v = ω = 0, so it never arrives (and eq. 12 is 0: not a result)."""

    name: str = "stuck"
    gain_names: tuple[str, ...] = ("k",)
    default_gains: tuple[float, ...] = (1.0,)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 1.0),)
    memory_size: int = 0

    def command(self, err: TrackingError, ref: Reference, gains: np.ndarray, memory: np.ndarray):
        zero = np.zeros_like(err.cross_track)
        return Command(zero, zero)
