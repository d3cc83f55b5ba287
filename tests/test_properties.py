"""Properties of whole simulations (hypothesis, full traces).

- Limits at every step, for random robots, gains anywhere in the tuner's bounds, paths, start
  poses and dt: each wheel within ±wheel_speed_max (exactly: it is clipped); ω within ±ω_max and
  v within [min(v_min, 0), v_max]. Why min(v_min, 0): the simulator clips the wheels *after* the
  soft limits. Clipping both wheels to a symmetric box keeps the signs of ω1 + ω2 and ω1 − ω2
  and does not increase their magnitudes, so the applied v and ω have the signs of the
  soft-limited ones and are no larger. With v_min ≤ 0 this keeps v in [v_min, v_max]; with
  v_min > 0 the wheel limit *can* pull v below v_min (towards 0, never below it), which
  :func:`test_wheel_limit_can_pull_v_below_a_positive_v_min` shows. Signs hold exactly (rounding
  is monotone); magnitudes up to the rounding of the eq. 7 → eq. 5 round trip, 1e-13 relative to
  |v| + w_T |ω| (found by hypothesis: with v ≈ 0.003 mm/s and ω at its limit, the round trip's
  rounding is 1e-15 mm/s, 5e-13 of v itself).
- Every recorded state is finite; heading and θ_e are wrapped to [−π, π).
- Metrics are invariant under a rotation + translation of polyline and start pose together, and
  under mirroring (y → −y, heading → −heading; ω_r = 0). Tolerance 1e-9 in the smooth setting of
  :func:`tests.conftest.smooth_gains` (the transformed inputs differ by rounding, ~1e-13 mm
  for coordinates up to 1e3 mm, which a non-chattering loop does not amplify; measured worst
  relative difference ~1e-11).
- Same inputs, same bytes; and a batch of N robots gives each robot, bit for bit, what it gets
  when run alone (the simulator is elementwise across robots): here with a robot at the wheel
  limit and with adversarial controllers; for every built-in controller, both robot models,
  both integrators and lane and thread counts in tests/test_invariants.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tests.conftest import polylines, pose, smooth_gains, start_poses
from tests.reference import simulate_one
from wpsim.controllers import CrossTrack, Standard, get
from wpsim.errors import Pose
from wpsim.metrics import RunMetrics
from wpsim.paths import ANY_TURN, Polyline, random_polylines, turn
from wpsim.robot import PAPER, Robot
from wpsim.sim import TRACE_FIELDS, SimResult, SimSettings, simulate

#: Rounding allowance of the eq. 7 → eq. 5 round trip, relative to |v| + w_T |ω|: a few
#: roundings of 1.1e-16 each, with a margin of ~200.
EPS = 1e-13


@st.composite
def robots(draw: st.DrawFn) -> Robot:
    v_min = draw(st.floats(-60.0, 40.0))
    return Robot(
        wheel_track=draw(st.floats(20.0, 200.0)),
        wheel_diameter=draw(st.floats(10.0, 100.0)),
        v_ref=draw(st.floats(1.0, 100.0)),
        omega_ref=draw(st.sampled_from([0.0, 0.3, -0.2])),
        v_min=v_min,
        v_max=draw(st.floats(max(v_min, 0.0), 150.0)),
        omega_max=draw(st.floats(0.0, 3.0)),
        wheel_speed_max=draw(st.floats(0.0, 20.0)),
    )


def _gains(name: str) -> st.SearchStrategy[tuple[float, ...]]:
    bounds = get(name).gain_bounds
    paper = st.just(tuple(get(name).default_gains))
    anywhere = st.tuples(*(st.floats(lo, hi) for lo, hi in bounds))
    return st.one_of(paper, anywhere)


@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("name", ["standard", "new"])
@given(data=st.data(), robot=robots(), dt=st.floats(0.001, 0.05), steps=st.integers(1, 400))
def test_limits_hold_at_every_step(
    name: str, integrator: str, data: st.DataObject, robot: Robot, dt: float, steps: int
) -> None:
    paths = data.draw(st.lists(polylines(), min_size=1, max_size=3), "paths")
    starts = [data.draw(st.one_of(st.none(), start_poses(p))) for p in paths]
    starts = [
        s if s is not None else (*p.waypoints[0], 0.0) for s, p in zip(starts, paths, strict=True)
    ]
    gains = np.array([data.draw(_gains(name)) for _ in paths])
    res = simulate(
        paths,
        get(name),
        gains,
        robot=robot,
        start=pose(*starts),
        trace=True,
        settings=SimSettings(dt=dt, t_max=steps * dt + dt / 2, integrator=integrator),
    )
    check_limits(res, robot)


def test_limits_at_a_tiny_velocity() -> None:
    """Pinned from hypothesis: v ≈ 0.003 mm/s with ω at its limit and the wheel limit binding
    in the batch; the eq. 7 → eq. 5 round trip then rounds v by ~5e-13 of itself."""
    robot = Robot(137.0, 10.0, 2.0, 0.0, 0.0, 2.0, 1.0, 14.0)
    paths = [
        Polyline(np.array([[0.0, 0.0], [10.80604612, 16.8294197]])),
        Polyline(np.array([[0.0, 0.0], [17.55165124, 9.58851077]])),
    ]
    start = pose((0.0, 0.0, 0.0), (23.46875, 30.25, -0.006706850776649453))
    res = simulate(
        paths,
        Standard(),
        robot=robot,
        start=start,
        trace=True,
        settings=SimSettings(dt=0.0078125, t_max=34 * 0.0078125 + 0.004),
    )
    check_limits(res, robot)


def check_limits(res: SimResult, robot: Robot) -> None:
    """The limit properties of the module docstring, at every recorded step."""
    tr = res.trace
    assert tr is not None
    for col in TRACE_FIELDS:
        assert np.isfinite(tr[col]).all(), col
    wr, wl = tr["wheel_right"], tr["wheel_left"]
    assert np.abs(wr).max() <= robot.wheel_speed_max
    assert np.abs(wl).max() <= robot.wheel_speed_max
    v, w = tr["v"], tr["omega"]
    v_c = np.clip(tr["v_cmd"], robot.v_min, robot.v_max)
    w_c = np.clip(tr["omega_cmd"], -robot.omega_max, robot.omega_max)
    # Rounding of eq. 7 → eq. 5 is relative to the wheel speeds combined, not to v or ω alone
    # (v = d_w (ω1 + ω2) / 4 with |ω1|, |ω2| up to (2|v| + w_T|ω|) / d_w): these scales.
    tol_v = EPS * (np.abs(v_c) + robot.wheel_track * np.abs(w_c))
    tol_w = tol_v / robot.wheel_track
    # the applied v, ω have the signs of the soft-limited ones (exactly) and are no larger
    assert np.all(v * v_c >= 0)
    assert np.all(w * w_c >= 0)
    assert np.all(np.abs(v) <= np.abs(v_c) + tol_v)
    assert np.all(np.abs(w) <= np.abs(w_c) + tol_w)
    assert np.all(v <= robot.v_max + tol_v)
    assert np.all(v >= min(robot.v_min, 0.0) - tol_v)
    assert np.all(np.abs(w) <= robot.omega_max + tol_w)
    # v, ω are eq. 5 of the recorded (clipped) wheel speeds
    v5, w5 = robot.wheels_to_body(wr, wl)
    assert np.all(np.abs(v - v5) <= tol_v)
    assert np.all(np.abs(w - w5) <= tol_w)
    for col in ("heading", "theta_e"):
        assert np.all(tr[col] >= -math.pi), col
        assert np.all(tr[col] < math.pi), col


def test_wheel_limit_can_pull_v_below_a_positive_v_min() -> None:
    """v_min = 30 mm/s but a wheel limit of 1 rad/s allows at most d_w · 1 / 2 = 20 mm/s."""
    robot = dataclasses.replace(PAPER, v_min=30.0, wheel_speed_max=1.0)
    res = simulate(
        turn(90.0), CrossTrack(), robot=robot, settings=SimSettings(t_max=5.0), trace=True
    )
    v = res.trace["v"] if res.trace is not None else np.array([])
    assert v.max() <= robot.wheel_diameter * robot.wheel_speed_max / 2
    assert v.min() > 0
    assert v.max() < robot.v_min


# --------------------------------------------------------------------------- invariance


def _transform_pose(
    start: tuple[float, ...], angle: float, offset: tuple[float, float], mirror: bool
) -> tuple[float, float, float]:
    x, y, h = start
    if mirror:
        y, h = -y, -h
    c, s = math.cos(angle), math.sin(angle)
    return (c * x - s * y + offset[0], s * x + c * y + offset[1], h + angle)


INVARIANT = (
    "mean_cross_track",
    "mean_velocity_error",
    "max_cross_track",
    "rms_cross_track",
    "time_to_goal",
    "saturated_fraction",
    "angular_effort",
)


@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("name", ["standard", "new"])
@given(
    data=st.data(),
    dt=st.floats(0.005, 0.02),
    motions=st.lists(
        st.tuples(
            st.floats(-math.pi, math.pi), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.booleans()
        ),
        min_size=1,
        max_size=3,
    ),
)
def test_metrics_invariant_under_rigid_motion_and_mirroring(
    name: str, integrator: str, data: st.DataObject, dt: float, motions: list
) -> None:
    path = data.draw(polylines(), "path")
    start = data.draw(start_poses(path), "start")
    x, y, h = start
    wx, wy = path.waypoints[1]
    te = math.remainder(math.atan2(wy - y, wx - x) - h, math.pi / 2)
    assume(abs(te) > 1e-6)  # not exactly along/across the line to waypoint 1 (see test_sim)
    gains = data.draw(smooth_gains(name, dt), "gains")
    ref = simulate_one(path, name, gains, dt=dt, t_max=4.0, integrator=integrator, start=start)
    assume(ref.selector_margin > 1e-9)  # no eq. 11 tie: see tests/test_sim.py
    paths = [path]
    starts = [start]
    for angle, dx, dy, mirror in motions:
        paths.append(path.transformed(angle=angle, offset=(dx, dy), mirror=mirror))
        starts.append(_transform_pose(start, angle, (dx, dy), mirror))
    res = simulate(
        paths,
        get(name),
        gains,
        start=pose(*starts),
        settings=SimSettings(dt=dt, t_max=4.0, integrator=integrator),
    )
    run = res.run
    for j, (angle, dx, dy, mirror) in enumerate(motions, start=1):
        assert run.steps[j] == run.steps[0]
        assert run.arrived[j] == run.arrived[0]
        assert run.waypoints_reached[j] == run.waypoints_reached[0]
        for field in INVARIANT:
            a, b = getattr(run, field)[j], getattr(run, field)[0]
            if math.isnan(b):
                assert math.isnan(a)
                continue
            assert abs(a - b) <= 1e-9 + 1e-9 * abs(b), field
        fx, fy, fh = _transform_pose(
            (run.final_x[0], run.final_y[0], run.final_heading[0]), angle, (dx, dy), mirror
        )
        scale = 1e-9 * (1.0 + abs(fx) + abs(fy))
        assert abs(run.final_x[j] - fx) <= scale
        assert abs(run.final_y[j] - fy) <= scale
        assert abs(math.remainder(run.final_heading[j] - fh, 2 * math.pi)) <= 1e-9


# --------------------------------------------------------------------------- determinism


def _metric_bytes(run: RunMetrics) -> list[bytes]:
    return [getattr(run, f.name).tobytes() for f in dataclasses.fields(run)]


@pytest.mark.parametrize("name", ["standard", "new"])
def test_same_seed_same_bytes(name: str) -> None:
    def once(seed: int) -> tuple[list[bytes], list[bytes]]:
        rng = np.random.default_rng(seed)
        paths = random_polylines(6, rng, ANY_TURN)
        ctrl = get(name)
        gains = np.array(ctrl.default_gains) * rng.uniform(0.5, 1.5, (6, len(ctrl.gain_names)))
        start = Pose(rng.uniform(-30, 30, 6), rng.uniform(-30, 30, 6), rng.uniform(-3, 3, 6))
        res = simulate(
            paths, ctrl, gains, start=start, settings=SimSettings(t_max=20.0), trace=True
        )
        assert res.trace is not None
        trace = [res.trace[c].tobytes() for c in ("robot", "step", *TRACE_FIELDS, "waypoint")]
        return _metric_bytes(res.run), trace

    assert once(99) == once(99)
    assert once(99)[0] != once(100)[0]


def _assert_same(batch: RunMetrics, j: int, solo: RunMetrics) -> None:
    for f in dataclasses.fields(batch):
        a, b = getattr(batch, f.name)[j], getattr(solo, f.name)[0]
        assert a == b or (a != a and b != b), f"robot {j} {f.name}: batch {a!r} alone {b!r}"


@pytest.mark.parametrize("integrator", ["euler", "exact"])
def test_batch_equals_alone_when_another_robot_hits_the_wheel_limit(integrator: str) -> None:
    """Robot 0 drives at v_max with ω saturated (its outer wheel is clipped at nearly every
    step); robot 1 never reaches the wheel limit. Robot 1 must not notice robot 0.

    Fails with wpsim/sim.py choosing *for the whole batch* whether to apply eq. 5 after eq. 7
    (``wheel_bound = bool(t1.max() > wheel_max)``): the round trip changes a robot's v and ω by
    rounding, so robot 1's result depends on whether robot 0 is in its batch."""
    long = Polyline(np.array([[0.0, 0.0], [3000.0, 0.0]]))
    paths = [long, turn(90.0)]
    start = pose((0.0, 0.0, 0.3), (0.0, 0.0, 0.0))
    st_ = SimSettings(t_max=20.0, integrator=integrator)
    both = simulate(paths, Standard(), start=start, settings=st_, trace=True)
    tr = both.trace
    assert tr is not None
    r0, r1 = tr.for_robot(0), tr.for_robot(1)
    outer0 = np.maximum(np.abs(r0["wheel_right"]), np.abs(r0["wheel_left"]))
    outer1 = np.maximum(np.abs(r1["wheel_right"]), np.abs(r1["wheel_left"]))
    assert (outer0 == PAPER.wheel_speed_max).mean() > 0.5
    assert outer1.max() < PAPER.wheel_speed_max
    solo = simulate(paths[1], Standard(), start=pose((0.0, 0.0, 0.0)), settings=st_).run
    _assert_same(both.run, 1, solo)


# --------------------------------------------------------------------------- issue 16: isolation

#: Commands an adversarial controller returns for a robot that has finished (gain "mode").
BAD_VALUES = (math.nan, math.inf, -math.inf, 1e300, -1e300)


def adversarial_law(err, ref, gains, memory):
    """Eq. 8, except for a robot that has been within d_T (gain 2, mm) of its last waypoint for
    more than one step, i.e. one that has finished: then the command is BAD_VALUES[mode]. The
    simulator must never let that value reach a running robot (it may call a finished robot's
    law, or not)."""
    if ref.index == ref.last_index and err.distance <= gains[2]:
        memory[0] += 1.0
    if memory[0] > 1.0:
        mode = int(gains[3])
        if mode == 0:
            return math.nan, math.nan
        if mode == 1:
            return math.inf, -math.inf
        if mode == 2:
            return -math.inf, math.inf
        if mode == 3:
            return 1e300, 1e300
        return -1e300, -1e300
    v = ref.v_ref * err.cos_theta_e
    return v, ref.v_ref * (gains[0] * err.cross_track + gains[1] * err.sin_theta_e)


class AdversarialLaw:
    """The compiled adversary (gains: k1, k2, d_T, mode)."""

    name = "adversarial_law"
    gain_names = ("k1", "k2", "d_t", "mode")
    default_gains = (1.51, 45.84, 10.0, 0.0)
    gain_bounds = ((0.0, 50.0), (0.0, 50.0), (0.0, 100.0), (0.0, 4.0))
    memory_size = 1
    law = staticmethod(adversarial_law)


class AdversarialBatched(AdversarialLaw):
    """The same adversary on the batched path (a numpy ``command`` on every lane, finished
    lanes included until they are compacted away)."""

    name = "adversarial_batched"
    law = None  # type: ignore[assignment]

    def command(self, err, ref, gains, memory):
        from wpsim.controllers import Command

        near = (ref.index == ref.last_index) & (err.distance <= gains[:, 2])
        memory[0] += near
        bad = memory[0] > 1.0
        v = ref.robot.v_ref * err.cos_theta_e
        w = ref.robot.v_ref * (gains[:, 0] * err.cross_track + gains[:, 1] * err.sin_theta_e)
        value = np.array(BAD_VALUES)[gains[:, 3].astype(int)]
        return Command(np.where(bad, value, v), np.where(bad, -value, w))


def test_a_finished_robot_cannot_stop_the_others() -> None:
    """Issue 16's reproduction: a 2-waypoint polyline (finishes first) and 39 copies of a
    4-waypoint one in one batch, a controller returning NaN for finished robots: the 39 must
    get what the 4-waypoint polyline gets alone."""
    short = Polyline(np.array([[0.0, 0.0], [60.0, 0.0]]))
    long_ = Polyline(np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 250.0], [0.0, 250.0]]))
    for ctrl in (AdversarialBatched(), AdversarialLaw()):
        res = simulate([short] + [long_] * 39, ctrl)
        alone = simulate(long_, ctrl).run
        assert res.run.arrived.all()
        for j in range(1, 40):
            _assert_same(res.run, j, alone)


@pytest.mark.parametrize("batched", [False, True], ids=["compiled", "batched"])
@pytest.mark.parametrize("mode", range(len(BAD_VALUES)), ids=[repr(v) for v in BAD_VALUES])
@given(
    data=st.data(),
    paths=st.lists(
        polylines(n_waypoints=(2, 4), segment_length=(20.0, 150.0)), min_size=2, max_size=8
    ),
    lanes=st.sampled_from([None, 1, 3, 7]),
    t_max=st.floats(1.0, 10.0),
)
def test_finished_robots_never_influence_running_ones(
    mode: int,
    batched: bool,
    data: st.DataObject,
    paths: list[Polyline],
    lanes: int | None,
    t_max: float,
) -> None:
    """Adversarial controllers (batched and compiled) return NaN, ±inf or ±1e300 for finished
    robots only; a drawn robot's result equals its result alone (one per example: the batched
    path steps in Python, and every example draws its own robot)."""
    n = len(paths)
    ctrl = AdversarialBatched() if batched else AdversarialLaw()
    factors = data.draw(
        st.lists(st.tuples(st.floats(0.5, 1.5), st.floats(0.5, 1.5)), min_size=n, max_size=n),
        "gain factors",
    )
    gains = np.tile(ctrl.default_gains, (n, 1))
    gains[:, :2] *= np.array(factors)
    gains[:, 3] = mode
    st_ = SimSettings(t_max=t_max)
    batch = simulate(paths, ctrl, gains, settings=st_, lanes=lanes)
    j = data.draw(st.integers(0, n - 1), "robot checked")
    solo = simulate(paths[j], ctrl, gains[j], settings=st_).run
    _assert_same(batch.run, j, solo)
