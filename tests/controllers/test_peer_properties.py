"""Properties of the peer controllers on the class of polylines of the core issue.

The class: 3–6 waypoints, segments of 200–600 mm, turns of any sign up to 170° in magnitude
(``wpsim.paths.ANY_TURN``), here also rotated and translated anywhere (a rigid motion changes
nothing for a correct controller). Tolerance d_T = 10 mm; time bound 3 × length / v_r + 20 s (the
simulator's default). Each example simulates a batch of polylines in one call.

- limits: at every step of every robot, v_min ≤ v ≤ v_max, |ω| ≤ ω_max and each wheel within
  ±wheel_speed_max, with finite commands;
- arrival: every robot reaches every waypoint within d_T, in order, inside the time bound.

Measured arrival rates on 3 000 random polylines each of ``ANY_TURN`` (``default_rng(11)``) and
``SHARP`` (``default_rng(12)``): 100 % for every controller here with its defaults (pure pursuit
lost 0.1 % of the sharp ones before its curvature used min(d, L)²; see
:attr:`wpsim.controllers.lookahead.Carrot.curvature`), except corner-cutting pure pursuit
(``PurePursuit(through_waypoints=False)``): 100 % of ``ANY_TURN``, 99.8 % of ``SHARP`` (6 of
3 000; 2 of 1 000 with ``default_rng(0)``). Limits and arrival are separate tests, so the
limits of every controller are checked; corner-cutting pure pursuit's arrival is pinned with
``@example`` and a strict xfail that only a robot that does not arrive satisfies, and
:func:`test_corner_cutting_pure_pursuit_loops_on_two_sharp_turns` asserts the failure itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from tests.conftest import spec_polylines
from tests.test_invariants import NotArrived, check_arrival
from tests.test_properties import check_limits
from wpsim import paths, sim
from wpsim.controllers import PurePursuit, RegulatedPurePursuit, Stanley, Switching
from wpsim.robot import PAPER

CONTROLLERS = {
    "switching": Switching(),
    "pure_pursuit": PurePursuit(),
    "rpp": RegulatedPurePursuit(),
    "stanley": Stanley(),
    "pure_pursuit_vs": PurePursuit(velocity_scaled=True),
    "rpp_vs": RegulatedPurePursuit(velocity_scaled=True),
    "pure_pursuit_cut": PurePursuit(through_waypoints=False),
}

#: Two sharp turns (−159°, 134°) 276–321 mm apart, robot 388 of ``random_polylines(1000,
#: default_rng(0), SHARP)`` rounded to µm: corner-cutting pure pursuit misses waypoint 1 by more
#: than d_T, loops back for it, then misses and loops for waypoint 2 until the time bound.
TWO_SHARP_TURNS = paths.Polyline(
    np.array([[0.0, 0.0], [276.351, 0.0], [-24.034, -114.093], [224.738, -231.104]]),
    name="two-sharp-turns",
)

#: The arrival property's cases: corner-cutting pure pursuit's is a strict xfail that only the
#: documented failure satisfies (a robot that does not arrive: :class:`NotArrived`); a limit
#: violation, a crash or a late arrival fails it. Its limits are checked by :func:`test_limits`.
ARRIVAL_PARAMS = [
    pytest.param(
        name,
        marks=pytest.mark.xfail(
            strict=True,
            raises=NotArrived,
            reason="corner-cutting pure pursuit misses sharp-turn waypoints and loops back for "
            "them; 0.2 % of SHARP polylines time out (6 of 3 000)",
        ),
    )
    if name == "pure_pursuit_cut"
    else name
    for name in CONTROLLERS
]

BATCH = 10

#: A batch of polylines of the core issue's class, placed anywhere (mm, rad).
batches = st.lists(spec_polylines(paths.ANY_TURN), min_size=BATCH, max_size=BATCH)


@pytest.mark.parametrize("name", list(CONTROLLERS))
@given(polylines=batches)
@example(polylines=[TWO_SHARP_TURNS])
def test_limits(name: str, polylines: list[paths.Polyline]) -> None:
    """Every controller, corner-cutting pure pursuit too (its failure is arrival, not limits)."""
    check_limits(sim.simulate(polylines, CONTROLLERS[name], trace=True), PAPER)


@pytest.mark.parametrize("name", ARRIVAL_PARAMS)
@given(polylines=batches)
@example(polylines=[TWO_SHARP_TURNS])
def test_arrival(name: str, polylines: list[paths.Polyline]) -> None:
    check_arrival(sim.simulate(polylines, CONTROLLERS[name]), polylines)


def test_corner_cutting_pure_pursuit_loops_on_two_sharp_turns() -> None:
    """The documented failure itself: no arrival, the run cut off at the time bound, within
    the limits; the other pure pursuits arrive."""
    bound = 3.0 * TWO_SHARP_TURNS.length / PAPER.v_ref + 20.0
    res = sim.simulate(TWO_SHARP_TURNS, CONTROLLERS["pure_pursuit_cut"], trace=True)
    assert res.run.timed_out[0]
    assert not res.run.arrived[0]
    assert res.run.steps[0] * sim.SimSettings().dt >= bound
    check_limits(res, PAPER)
    for name in ("pure_pursuit", "pure_pursuit_vs"):
        check_arrival(sim.simulate(TWO_SHARP_TURNS, CONTROLLERS[name]), [TWO_SHARP_TURNS])


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_any_gains_in_the_bounds_give_finite_runs(name: str) -> None:
    """The tuner samples the whole box: every corner and random points must simulate."""
    ctrl = CONTROLLERS[name]
    rng = np.random.default_rng(3)
    lo, hi = np.array(ctrl.gain_bounds).T
    k = lo.size
    corners = np.array([[hi[i] if (c >> i) & 1 else lo[i] for i in range(k)] for c in range(2**k)])
    gains = np.vstack([corners, rng.uniform(lo, hi, size=(16, k))])
    result = sim.simulate(
        paths.turn(150.0), ctrl, gains, settings=sim.SimSettings(t_max=15.0), trace=True
    )
    check_limits(result, PAPER)
    assert np.isfinite(result.run.mean_cross_track).all()
    assert np.isfinite(result.run.mean_velocity_error).all()
