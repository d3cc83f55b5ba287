"""Waypoint arrival with the paper's gains (point "A"), the paper's robot and dt = 10 ms.

The class of polylines on which both controllers reach every waypoint in bounded time was found
by experiment (≈ 2 × 10⁴ random polylines over turn magnitude, segment length and tolerance):

- 3 to 6 waypoints (up to 4 turns), starting at the default pose (on waypoint 0, facing 1);
- every segment at least 2R long, with R = v_r / ω_max = 53.3 mm the minimum turning radius;
- any turn magnitude up to 179.9°, either sign;
- tolerance d_T between 2 mm and 30 mm. The upper end is the new controller's: below
  k2/k1 = 45.84 / 1.51 = 30.36 mm, which is where it breaks (see below).

On this class each controller arrives within the bound

    t ≤ L / v_r + Σ_k |turn_k| / ω_max + 1 s

(L the polyline length): driving the polyline at v_r plus turning in place at ω_max at every
waypoint, and 1 s of slack for the discrete start of each manoeuvre. Neither controller can
beat it by much: the new one never drives faster than v_r (v = v_r cos θ_e), and both save only
about d_T / v_r per corner by switching early. Measured: the worst case was 1.05 s inside the
bound (i.e. 0.05 s *without* the slack) for the new controller, 1.25 s for the standard one,
which drives faster than v_r (v = v_r cos θ_e + k1 x_e) on long legs.

Outside the class (pinned below as strict xfails, each a genuine limitation of a control law
with saturated ω, not of the simulator):

1. The new controller loops when the switch leaves it more than k2/k1 off the next segment.
   Switching at d_T before a corner puts the robot about d_T sin|turn| from the next segment;
   if |T| > k2/k1, then |k1 T| > k2 ≥ |k2 sin θ_e|, no heading makes ω = 0, ω stays saturated
   and the robot pirouettes (≈ 2π/ω_max = 8.4 s per loop) until a loop happens to bring |T|
   below k2/k1. Example: a 90° turn with 500 mm legs and d_T = 40 mm takes 7.7 s too long
   (the standard controller: 7.8 s inside the bound). The threshold is sharp: at 90°,
   d_T = 30.66 mm is inside the bound, 30.86 mm is 1.9 s over.
2. Both controllers orbit a waypoint that ends up abeam and closer than about
   v_r / (2 ω_max) = 26.7 mm: with θ_e ≈ ±π/2 the robot crawls (v = v_r cos θ_e → 0) with ω
   saturated and spirals in slowly (the distance shrinks like 1/t). Segments shorter than 2R
   trigger it: the turn overshoots and the robot comes back to the next waypoint broadside
   (a 90° turn with 53.3 mm legs and d_T = 3 mm: both ≈ 15 s over).
3. The new controller also orbits at tolerances below about 1.4 mm: its chattering leaves a
   residual cross-track error of that order on the final approach, so it passes the waypoint
   abeam (a 175° turn with 2R legs and d_T = 1 mm: 10 s over; the standard one arrives).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from wpsim.controllers import CrossTrack, get
from wpsim.paths import Polyline, turn
from wpsim.robot import PAPER
from wpsim.sim import SimSettings, simulate

R = PAPER.v_ref / PAPER.omega_max  # minimum turning radius, mm
K2_OVER_K1 = CrossTrack().default_gains[1] / CrossTrack().default_gains[0]  # 30.36 mm
SLACK = 1.0  # s


def time_bound(path: Polyline) -> float:
    """L / v_r + Σ |turn| / ω_max + 1 s."""
    return (
        path.length / PAPER.v_ref + float(np.abs(path.turn_angles).sum()) / PAPER.omega_max + SLACK
    )


def _polyline(lengths: list[float], turns_deg: list[float]) -> Polyline:
    heading, pts = 0.0, [(0.0, 0.0)]
    for j, length in enumerate(lengths):
        if j > 0:
            heading += math.radians(turns_deg[j - 1])
        x, y = pts[-1]
        pts.append((x + length * math.cos(heading), y + length * math.sin(heading)))
    return Polyline(np.array(pts), name="arrival")


@st.composite
def arrival_polylines(draw: st.DrawFn) -> Polyline:
    """The class: 2–4 segments of length in [2R, 400] mm (the experiments went to 600 mm;
    longer legs add only straight driving), turns of magnitude ≤ 179.9° of either sign."""
    m = draw(st.integers(2, 4))
    lengths = [draw(st.floats(2 * R, 400.0)) for _ in range(m)]
    turns = [draw(st.floats(0.0, 179.9)) * draw(st.sampled_from([-1.0, 1.0])) for _ in range(m - 1)]
    return _polyline(lengths, turns)


def _check(paths: list[Polyline], tolerance: float, integrator: str) -> None:
    bounds = np.array([time_bound(p) for p in paths])
    sim_settings = SimSettings(
        tolerance=tolerance, integrator=integrator, t_max=float(bounds.max())
    )
    for name in ("standard", "new"):
        run = simulate(paths, get(name), settings=sim_settings).run
        for j, p in enumerate(paths):
            assert run.arrived[j], (
                f"{name}: no arrival within {bounds[j]:.2f} s on {p.waypoints.round(3).tolist()} "
                f"(d_T = {tolerance} mm, {integrator}; reached waypoint {run.waypoints_reached[j]})"
            )
            assert run.time_to_goal[j] <= bounds[j]
            assert run.waypoints_reached[j] == p.n_waypoints - 1


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["euler", "exact"])
@given(
    paths=st.lists(arrival_polylines(), min_size=1, max_size=4),
    tolerance=st.floats(2.0, 30.0),
)
@example(paths=[turn(179.9, leg=2 * R)], tolerance=2.0)
@example(paths=[turn(90.0, leg=2 * R), turn(90.0, leg=400.0)], tolerance=30.0)
@example(paths=[_polyline([2 * R] * 4, [179.9, -179.9, 179.9])], tolerance=2.0)
def test_both_controllers_reach_every_waypoint_in_bounded_time(
    integrator: str, paths: list[Polyline], tolerance: float
) -> None:
    _check(paths, tolerance, integrator)


# --------------------------------------------------------------------------- outside the class


def _over_bound(name: str, path: Polyline, tolerance: float) -> float:
    """Seconds by which ``name`` arrives after :func:`time_bound` (negative: inside it); the
    robot must arrive within 200 s (the limitations below only make it late)."""
    run = simulate(path, get(name), settings=SimSettings(tolerance=tolerance, t_max=200.0)).run
    assert run.arrived[0]  # they do get there eventually
    return float(run.time_to_goal[0] - time_bound(path))


class Late(AssertionError):
    """Arrived, but after the time bound: the only failure the xfails below accept."""


def _in_bound(name: str, path: Polyline, tolerance: float) -> None:
    """Raise :class:`Late` if ``name`` arrives after the bound (a robot that never arrives, or
    an exception, is another failure, which a ``raises=Late`` xfail does not absorb)."""
    over = _over_bound(name, path, tolerance)
    if over > 0.0:
        raise Late(f"{name}: {over:.2f} s over the bound")


@pytest.mark.xfail(
    strict=True,
    raises=Late,
    reason="new controller with the paper's gains: d_T sin|turn| > k2/k1 = 30.4 mm leaves "
    "|k1 T| > k2 after the switch; ω stays saturated and the robot loops",
)
def test_new_controller_beyond_k2_over_k1() -> None:
    _in_bound("new", turn(90.0), 40.0)


@pytest.mark.xfail(
    strict=True,
    raises=Late,
    reason="both controllers: a waypoint abeam within ~v_r/(2 ω_max) = 26.7 mm is orbited "
    "(saturated ω, v = v_r cos θ_e → 0); segments shorter than 2R produce that geometry",
)
@pytest.mark.parametrize("name", ["standard", "new"])
def test_segments_shorter_than_two_turning_radii(name: str) -> None:
    _in_bound(name, turn(90.0, leg=R), 3.0)


@pytest.mark.xfail(
    strict=True,
    raises=Late,
    reason="new controller: below ~1.4 mm its chattering cross-track error exceeds d_T on the "
    "final approach and it orbits the waypoint",
)
def test_new_controller_with_a_tolerance_of_1mm() -> None:
    _in_bound("new", turn(175.0, leg=2 * R), 1.0)


def test_the_documented_overruns() -> None:
    """The module docstring's figures for the cases above, each to ±0.5 s: the loop at
    d_T = 40 mm costs 7.7 s, the orbits of 2R-short legs about 15 s, the 1 mm orbit 10 s."""
    assert _over_bound("new", turn(90.0), 40.0) == pytest.approx(7.7, abs=0.5)
    for name in ("standard", "new"):
        assert _over_bound(name, turn(90.0, leg=R), 3.0) == pytest.approx(15.0, abs=0.5), name
    assert _over_bound("new", turn(175.0, leg=2 * R), 1.0) == pytest.approx(10.0, abs=0.5)


def test_the_k2_over_k1_threshold_is_sharp() -> None:
    """At a 90° turn the new controller arrives in bound for d_T just below k2/k1 (+0.3 mm of
    residual offset) and loops just above; the standard controller has no such threshold."""
    path = turn(90.0)
    assert _over_bound("new", path, K2_OVER_K1 - 0.5) < 0.0
    assert _over_bound("new", path, K2_OVER_K1 + 0.5) > 0.0
    assert _over_bound("standard", path, K2_OVER_K1 + 0.5) < 0.0
    assert _over_bound("standard", path, 40.0) < 0.0


def test_standard_controller_with_a_tolerance_of_1mm() -> None:
    """The standard controller's ω ∝ y_e keeps the waypoint dead ahead: no orbit at 1 mm."""
    assert _over_bound("standard", turn(175.0, leg=2 * R), 1.0) < 0.0
