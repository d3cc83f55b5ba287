"""Shared test configuration: hypothesis profiles, strategies and fixtures.

Hypothesis profiles (choose with ``--hypothesis-profile=NAME``; ``ci`` is loaded by default, and
the ``HYPOTHESIS_PROFILE`` environment variable overrides the default):

- ``ci``: no deadline (simulations take milliseconds to seconds), 40 examples for every property
  (a test may ask for more with :func:`at_least`, never for fewer), derandomized (the same
  examples on every run and machine, so CI is reproducible) and no example database;
  ``print_blob`` so a failure prints the blob that reproduces it. The ``too_slow`` health check
  is suppressed: generating a polyline is cheap, but the tests run whole simulations.
- ``dev``: randomized, with an example database (``.hypothesis/examples`` in the working
  folder, or ``$WPSIM_HYPOTHESIS_DB``) that replays the failures it found first, and
  ``$WPSIM_HYPOTHESIS_EXAMPLES`` examples per property (default 2000): for hunting
  counterexamples. ``nox -s properties`` runs every property so (tests/README.md).

Every test that Hypothesis drives gets the ``property`` marker
(:func:`pytest_collection_modifyitems`), so ``pytest -m property`` selects exactly the properties.

Shared strategies (import them with ``from tests.conftest import …``) draw polylines, start
poses and "smooth" gains: gains small enough that the discrete heading loop does not amplify
rounding errors (see :func:`smooth_gains`), the setting in which the batched simulator can be
compared with the scalar reference and with itself under rigid motions to 1e-9.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.database import DirectoryBasedExampleDatabase

from wpsim.errors import Pose
from wpsim.paths import Polyline, RandomPolylineSpec
from wpsim.robot import PAPER

settings.register_profile(
    "ci",
    deadline=None,
    max_examples=40,
    derandomize=True,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev",
    deadline=None,
    max_examples=int(os.environ.get("WPSIM_HYPOTHESIS_EXAMPLES", "2000")),
    database=DirectoryBasedExampleDatabase(
        os.environ.get("WPSIM_HYPOTHESIS_DB", os.path.join(".hypothesis", "examples"))
    ),
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def at_least(n: int) -> int:
    """``max_examples`` for a cheap property that should see at least ``n`` examples: ``n`` or
    the active profile's count, whichever is larger (so ``dev`` still runs its full count).

    Read when a test module is imported, i.e. after ``--hypothesis-profile`` was applied."""
    return max(n, settings().max_examples)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every Hypothesis-driven test ``property`` (``pytest -m property``)."""
    for item in items:
        if getattr(getattr(item, "obj", None), "is_hypothesis_test", False):
            item.add_marker(pytest.mark.property)


# --------------------------------------------------------------------------- strategies


@st.composite
def polylines(
    draw: st.DrawFn,
    *,
    n_waypoints: tuple[int, int] = (2, 5),
    segment_length: tuple[float, float] = (20.0, 300.0),
    max_turn_deg: float = 175.0,
    origin: float = 100.0,
) -> Polyline:
    """A polyline with a random start point (|x|, |y| ≤ origin mm), first direction, segment
    lengths (mm) and signed turns (|turn| ≤ max_turn_deg)."""
    m = draw(st.integers(*n_waypoints))
    x0 = draw(st.floats(-origin, origin))
    y0 = draw(st.floats(-origin, origin))
    heading = draw(st.floats(-math.pi, math.pi))
    pts = [(x0, y0)]
    for j in range(m - 1):
        if j > 0:
            heading += math.radians(draw(st.floats(-max_turn_deg, max_turn_deg)))
        length = draw(st.floats(*segment_length))
        x, y = pts[-1]
        pts.append((x + length * math.cos(heading), y + length * math.sin(heading)))
    return Polyline(np.array(pts), name="drawn")


@st.composite
def spec_polylines(
    draw: st.DrawFn,
    spec: RandomPolylineSpec,
    *,
    max_waypoints: int | None = None,
    placed: bool = True,
) -> Polyline:
    """A polyline of the class of ``spec`` (:class:`wpsim.paths.RandomPolylineSpec`, e.g.
    ``paths.SHARP``): its number of waypoints (at most ``max_waypoints`` if given), segment
    lengths (mm) and turn magnitudes (degrees) drawn from spec's ranges, each turn's sign drawn;
    with ``placed``, moved to a drawn start point (|x|, |y| ≤ 1000 mm) and first direction, a
    rigid motion (without it: from the origin along +x, as :func:`wpsim.paths.random_polylines`).
    Each value is drawn on its own, so a failure shrinks towards fewer waypoints, the shortest
    segments, the mildest turns, left turns and the origin."""
    lo, hi = spec.n_waypoints
    m = draw(st.integers(lo, hi if max_waypoints is None else max(lo, min(hi, max_waypoints))))
    x, y, heading = 0.0, 0.0, 0.0
    if placed:
        x, y = draw(st.floats(-1000.0, 1000.0)), draw(st.floats(-1000.0, 1000.0))
        heading = draw(st.floats(-math.pi, math.pi))
    pts = [(x, y)]
    for j in range(m - 1):
        if j > 0:
            turn = math.radians(draw(st.floats(*spec.turn_deg)))
            heading += -turn if draw(st.booleans()) else turn
        length = draw(st.floats(*spec.segment_length))
        x, y = x + length * math.cos(heading), y + length * math.sin(heading)
        pts.append((x, y))
    return Polyline(np.array(pts), name="drawn")


@st.composite
def start_poses(draw: st.DrawFn, path: Polyline, *, offset: float = 50.0) -> tuple[float, ...]:
    """(x mm, y mm, heading rad) within ``offset`` mm of the path's first waypoint, any heading."""
    x0, y0 = path.waypoints[0]
    return (
        float(x0) + draw(st.floats(-offset, offset)),
        float(y0) + draw(st.floats(-offset, offset)),
        draw(st.floats(-math.pi, math.pi)),
    )


def pose(*poses: tuple[float, ...]) -> Pose:
    """A :class:`Pose` batch from (x, y, heading) tuples."""
    x, y, h = (np.array(a, dtype=np.float64) for a in zip(*poses, strict=True))
    return Pose(x, y, h)


@st.composite
def smooth_gains(draw: st.DrawFn, controller: str, dt: float) -> tuple[float, ...]:
    """Gains for which the discrete closed loop does not chatter at time step ``dt`` (s).

    Linearised about a robot heading for its waypoint at distance d, a heading error δ evolves
    as δ ← δ (1 − v_r dt g) with g = k2 d + k3 for eq. 6 and g = k2 for eq. 8. The paper's gains
    give |1 − v_r dt g| ≫ 1 at dt = 10 ms (the loop chatters and amplifies rounding errors
    exponentially). Here v_r dt g ≤ 0.8 for every d up to 1000 mm, so rounding differences stay
    at their own size and two correct implementations agree to ~1e-12.
    """
    budget_g = 0.8 / (PAPER.v_ref * dt)
    if controller == "standard":
        k1 = draw(st.floats(0.0, 1.0))
        k3 = draw(st.floats(0.0, 0.5)) * budget_g
        k2 = draw(st.floats(0.0, 0.5)) * budget_g / 1000.0
        return (k1, k2, k3)
    k1 = draw(st.floats(0.0, 0.05))
    k2 = draw(st.floats(0.0, 1.0)) * budget_g
    return (k1, k2)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture
def straight() -> Polyline:
    """A 2000 mm straight path along +x from the origin."""
    return Polyline(np.array([[0.0, 0.0], [2000.0, 0.0]]), name="straight")


@pytest.fixture(scope="session", params=["standard", "new"])
def controller_name(request: pytest.FixtureRequest) -> str:
    """Each of the paper's two controllers by registry name."""
    return request.param


@pytest.fixture(scope="session", params=["euler", "exact"])
def integrator(request: pytest.FixtureRequest) -> str:
    """Each integrator."""
    return request.param
