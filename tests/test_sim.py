"""wpsim.sim: equivalence with the scalar reference (tests/reference.py), the step order and
sampling convention, the selector (eq. 11), t_max, outcome flags, traces and sinks, and bad
input (rejected before any step).

Tolerance of the equivalence tests. The simulator and the reference compute the same equations
in different floating-point ways (cos θ_e as x_e/d against cos(atan2(…) − θ); the heading as a
rotated (cos, sin) pair against θ += ω dt and cos θ; eq. 5∘7 skipped when no wheel limit binds),
so they differ by rounding, ~1e-16 per operation. In a loop that does not chatter (gains from
:func:`tests.conftest.smooth_gains`, where the linearised heading loop contracts) these
differences are not amplified; over ≤ 1000 steps the measured worst relative difference of any
metric was 1e-11. We assert 1e-9 (relative, with an absolute floor of 1e-9 in the metric's
unit): a 100× margin over rounding, and orders of magnitude below any modelling slip (an
off-by-one sample changes eq. 12 by ~1e-3 relative, a wrong sign or limit by far more).

Exact ties are excluded, because there the last bit of rounding decides and two correct
implementations may take either branch: a start pose facing exactly along or across the line to
waypoint 1 (θ_e = ±π: which way to turn; ±π/2: whether v = v_r cos θ_e is clipped at v_min = 0)
is kept 1e-6 rad away, and runs in which some eq. 11 comparison came within 1e-9 mm of a tie
(|d − d_T|, reported by the reference) are discarded. Hypothesis finds both kinds, because it
likes round numbers: a 20 mm segment, v_r dt = 0.2 mm and d_T = 10 mm put the robot at exactly
d = d_T after 50 steps, and the simulator (comparing d² with d_T²) and the reference (comparing
d) rounded the tie differently.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from tests.conftest import polylines, pose, smooth_gains, start_poses
from tests.reference import METRIC_NAMES, ReferenceRun, ScalarState, simulate_one
from wpsim import defaults
from wpsim.controllers import Command, CrossTrack, Standard, get
from wpsim.errors import Pose
from wpsim.metrics import RunMetrics
from wpsim.paths import ANY_TURN, Polyline, random_polylines, turn
from wpsim.robot import PAPER
from wpsim.sim import TRACE_FIELDS, SimSettings, Trace, simulate

RTOL = 1e-9
ATOL = 1e-9
INTS = ("arrived", "timed_out", "steps", "waypoints_reached")


def _wrapped(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def assert_run_matches(row: dict[str, object], ref: ReferenceRun, *, label: str = "") -> None:
    """The simulator's metrics of one robot (``RunMetrics.row``) against the reference's."""
    want = ref.metrics()
    for name in INTS:
        assert row[name] == want[name], f"{label}{name}: sim {row[name]} != reference {want[name]}"
    for name in METRIC_NAMES:
        if name in INTS:
            continue
        got, exp = row[name], want[name]
        if name == "time_to_goal" and not ref.arrived:
            assert got is None
            continue
        assert isinstance(got, float)
        diff = abs(_wrapped(got - exp)) if name == "final_heading" else abs(got - exp)
        assert diff <= ATOL + RTOL * abs(exp), f"{label}{name}: sim {got!r} vs reference {exp!r}"


def assert_trace_matches(trace: dict[str, np.ndarray], ref: ReferenceRun) -> None:
    assert ref.trace is not None
    rows = ref.trace
    assert trace["step"].tolist() == list(range(len(rows)))
    np.testing.assert_array_equal(trace["waypoint"], [r["waypoint"] for r in rows])
    for name in TRACE_FIELDS:
        exp = np.array([r[name] for r in rows])
        got = trace[name]
        if name in ("heading", "theta_e"):
            diff = np.abs(np.remainder(got - exp + np.pi, 2 * np.pi) - np.pi)
            assert diff.max() <= ATOL, name
        else:
            np.testing.assert_allclose(got, exp, rtol=RTOL, atol=ATOL, err_msg=name)


def _bearing_ok(path: Polyline, start: tuple[float, ...]) -> bool:
    """False when the start pose faces exactly along or across the line to waypoint 1."""
    x, y, h = start
    wx, wy = path.waypoints[1]
    if math.hypot(wx - x, wy - y) <= 2 * defaults.TOLERANCE:
        return True
    te = math.remainder(math.atan2(wy - y, wx - x) - h, math.pi / 2)
    return abs(te) > 1e-6


@st.composite
def cases(draw: st.DrawFn, controller: str, dt: float) -> tuple[Polyline, tuple, tuple]:
    path = draw(polylines())
    start = draw(st.one_of(st.none(), start_poses(path)))
    if start is not None:
        assume(_bearing_ok(path, start))
    return path, draw(smooth_gains(controller, dt)), start


# --------------------------------------------------------------------------- equivalence


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), dt=st.floats(0.005, 0.02), t_max=st.floats(0.5, 4.0))
def test_batched_equals_scalar_reference(
    controller_name: str, integrator: str, data: st.DataObject, dt: float, t_max: float
) -> None:
    batch = data.draw(st.lists(cases(controller_name, dt), min_size=1, max_size=4), "cases")
    paths = [c[0] for c in batch]
    gains = np.array([c[1] for c in batch])
    starts = [c[2] if c[2] is not None else _default_start(c[0]) for c in batch]
    sim_settings = SimSettings(dt=dt, t_max=t_max, integrator=integrator)
    res = simulate(
        paths, get(controller_name), gains, settings=sim_settings, start=pose(*starts), trace=True
    )
    assert res.trace is not None
    for j, (path, g, start) in enumerate(batch):
        ref = simulate_one(
            path,
            controller_name,
            g,
            dt=dt,
            t_max=t_max,
            integrator=integrator,
            start=start,
            trace=True,
        )
        assume(ref.selector_margin > 1e-9)
        assert_run_matches(res.run.row(j), ref, label=f"robot {j}: ")
        assert_trace_matches(res.trace.for_robot(j), ref)


def _default_start(path: Polyline) -> tuple[float, float, float]:
    (x0, y0), (x1, y1) = path.waypoints[0], path.waypoints[1]
    return (float(x0), float(y0), math.atan2(y1 - y0, x1 - x0))


def test_default_start_pose_and_time_bound_match_the_reference(controller_name: str) -> None:
    """No start pose and no t_max: both sides derive them (waypoint 0 facing waypoint 1;
    TIME_FACTOR · length / v_r + TIME_SLACK). A robot that cannot move times out exactly then.

    Smooth gains: with the paper's, even a motionless robot's heading loop is unstable at this
    dt, and the rounding of T ≈ 1e-14 mm at the start decides its whole history."""
    still = dataclasses.replace(PAPER, v_max=0.0)
    path = Polyline(np.array([[0.0, 0.0], [300.0, 400.0], [600.0, 0.0]]))
    ctrl = get(controller_name)
    gains = (0.1, 1e-4, 0.1) if controller_name == "standard" else (0.01, 0.1)
    res = simulate(path, ctrl, gains, robot=still, settings=SimSettings(dt=0.1), trace=True)
    ref = simulate_one(path, controller_name, gains, robot=still, dt=0.1, trace=True)
    assert_run_matches(res.run.row(0), ref)
    t_max = defaults.TIME_FACTOR * 1000.0 / PAPER.v_ref + defaults.TIME_SLACK  # 95 s
    assert res.run.steps[0] == round(t_max / 0.1)
    tr = res.trace
    assert tr is not None
    assert (tr["x"][0], tr["y"][0]) == (0.0, 0.0)
    assert tr["heading"][0] == pytest.approx(math.atan2(400.0, 300.0), abs=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("deg", [135.0])
def test_paper_gains_at_1ms_equal_the_reference(integrator: str, deg: float) -> None:
    """The paper's gains with the new controller at dt = 1 ms: the heading loop contracts
    (|1 − v_r k2 dt| = 0.83), so the full run agrees with the reference to 1e-9 as well.

    Angular effort is the exception that proves the rule: it sums n ≈ 26 000 terms |Δω|, each
    carrying the rounding of ω = v_r (k1 T + k2 sin θ_e), up to 2 v_r (k1 + k2) · 1e-15 ≈
    4e-12 rad/s; its bound is n times that (measured difference: ~2e-9 rad/s)."""
    path = turn(deg)
    res = simulate(path, CrossTrack(), settings=SimSettings(dt=0.001, integrator=integrator))
    ref = simulate_one(path, "new", dt=0.001, integrator=integrator)
    row = res.run.row(0)
    effort = (row.pop("angular_effort"), ref.angular_effort)
    assert abs(effort[0] - effort[1]) <= ref.steps * 4e-12
    assert_run_matches({**row, "angular_effort": ref.angular_effort}, ref)
    assert ref.arrived


# A batched controller with memory, and its scalar twin, to check that memory follows the robot
# (through compaction) and that the reference runs other control laws.
@dataclass(frozen=True)
class FilteredPursuit:
    """Head for the active waypoint: v = v_r cos θ_e, ω = m with the filter state
    m ← m + a (k v_r sin θ_e − m) kept in memory[0]."""

    name: str = "filtered"
    gain_names: tuple[str, ...] = ("k", "a")
    default_gains: tuple[float, ...] = (0.5, 0.5)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 5.0), (0.0, 1.0))
    memory_size: int = 1

    def command(self, err: object, ref: object, gains: np.ndarray, memory: np.ndarray) -> Command:
        v_r = ref.robot.v_ref  # type: ignore[attr-defined]
        k, a = gains[:, 0], gains[:, 1]
        memory[0] += a * (k * v_r * err.sin_theta_e - memory[0])  # type: ignore[attr-defined]
        return Command(v_r * err.cos_theta_e, memory[0].copy())  # type: ignore[attr-defined]


def filtered_law(s: ScalarState, gains: tuple[float, ...], memory: list[float]) -> tuple:
    k, a = gains
    memory[0] += a * (k * s.robot.v_ref * math.sin(s.theta_e) - memory[0])
    return s.robot.v_ref * math.cos(s.theta_e), memory[0]


def test_controller_memory_and_custom_scalar_law(integrator: str) -> None:
    rng = np.random.default_rng(7)
    n = 20  # robots finish at different times: the batch is compacted several times
    path = Polyline(np.array([[0.0, 0.0], [150.0, 0.0], [150.0, 120.0], [30.0, 200.0]]))
    starts = [(rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-1, 1)) for _ in range(n)]
    gains = np.column_stack([rng.uniform(0.5, 2.0, n), rng.uniform(0.05, 1.0, n)])
    st_ = SimSettings(dt=0.01, t_max=30.0, integrator=integrator)
    res = simulate(path, FilteredPursuit(), gains, start=pose(*starts), settings=st_)
    assert res.run.arrived.any()
    assert len(set(res.run.steps.tolist())) > 5
    for j in range(n):
        ref = simulate_one(
            path,
            filtered_law,
            gains[j],
            dt=0.01,
            t_max=30.0,
            integrator=integrator,
            start=starts[j],
            memory_size=1,
        )
        assert_run_matches(res.run.row(j), ref, label=f"robot {j}: ")


# --------------------------------------------------------------------------- step count, flags


@pytest.mark.parametrize(
    ("t_max", "dt", "steps"),
    [
        (0.05, 0.01, 5),
        (0.055, 0.01, 6),
        (0.3, 0.1, 3),
        (0.7, 0.1, 7),
        (0.1 * 3, 0.1, 3),
        (0.01, 0.01, 1),
        (0.001, 0.01, 1),
    ],
)
def test_t_max_step_count(straight: Polyline, t_max: float, dt: float, steps: int) -> None:
    """The run ends at the first step i with i·dt ≥ t_max (so t_max < dt still takes one step:
    step 0 has t_0 = 0 < t_max)."""
    res = simulate(straight, CrossTrack(), settings=SimSettings(dt=dt, t_max=t_max), trace=True)
    run = res.run
    assert run.steps[0] == steps
    assert run.timed_out[0]
    assert not run.arrived[0]
    assert math.isnan(run.time_to_goal[0])
    assert res.trace is not None
    np.testing.assert_array_equal(res.trace.step, np.arange(steps + 1))  # n + 1 samples
    np.testing.assert_allclose(res.trace["t"], np.arange(steps + 1) * dt, rtol=1e-15)
    ref = simulate_one(straight, "new", dt=dt, t_max=t_max)
    assert ref.steps == steps


def test_arrived_and_timed_out_are_separate_flags() -> None:
    path = turn(90.0, leg=100.0)
    starts = pose((0.0, 0.0, 0.0), (0.0, 0.0, math.pi))  # the second starts facing away
    run = simulate(
        path, CrossTrack(), n_robots=2, start=starts, settings=SimSettings(t_max=6.5)
    ).run
    assert run.arrived.tolist() == [True, False]
    assert run.timed_out.tolist() == [False, True]
    assert run.time_to_goal[0] == run.steps[0] * 0.01
    assert math.isnan(run.time_to_goal[1])
    assert run.steps[1] == 650
    assert run.waypoints_reached[0] == 2


# --------------------------------------------------------------------------- selector, eq. 11


def test_selector_starts_at_waypoint_1_and_advances_several_in_one_step() -> None:
    # from (100, 0) with d_T = 10: waypoints 1, 2, 3 are within 1, 2.2 and 3.6 mm
    path = Polyline(np.array([[0.0, 0.0], [101.0, 0.0], [101.0, 2.0], [103.0, 2.0], [400.0, 0.0]]))
    far = (0.0, 0.0, 0.0)
    near = (100.0, 0.0, 0.0)
    res = simulate(
        path,
        CrossTrack(),
        n_robots=2,
        start=pose(far, near),
        settings=SimSettings(t_max=0.02),
        trace=True,
    )
    tr = res.trace
    assert tr is not None
    assert tr.for_robot(0)["waypoint"][0] == 1
    assert tr.for_robot(1)["waypoint"][0] == 4
    # the errors of step 0 are then against waypoint 4 and the segment 3 → 4 (eq. 9, 10)
    r1 = tr.for_robot(1)
    assert r1["x_e"][0] == pytest.approx(300.0, abs=1e-12)
    phi = math.atan2(0.0 - 2.0, 400.0 - 103.0)
    t_exp = math.sin(phi) * (100.0 - 400.0) - math.cos(phi) * (0.0 - 0.0)
    assert r1["cross_track"][0] == pytest.approx(t_exp, rel=1e-14)


def test_arrival_at_step_zero_is_the_single_sample() -> None:
    """Within d_T of every remaining waypoint at step 0: arrived with n = 0 posture updates;
    eq. 12 and 13 are then the single sample (no division by zero)."""
    path = Polyline(np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 3.0]]))
    start = pose((4.0, 1.0, 0.0))  # 1.4 mm from waypoint 1, 2.2 mm from waypoint 2
    res = simulate(path, CrossTrack(), start=start, trace=True)
    run = res.run
    assert run.arrived[0]
    assert run.steps[0] == 0
    assert run.time_to_goal[0] == 0.0
    assert run.waypoints_reached[0] == 2
    # segment 1 → 2 points along +y; the robot at x = 4 is 1 mm to its left: T = −1
    assert run.mean_cross_track[0] == pytest.approx(1.0, rel=1e-15)
    assert run.max_cross_track[0] == pytest.approx(1.0, rel=1e-15)
    v0 = res.trace["v"][0] if res.trace is not None else math.nan
    assert run.mean_velocity_error[0] == pytest.approx(abs(v0 - PAPER.v_ref), rel=1e-15)
    assert run.final_x[0] == 4.0
    assert run.final_y[0] == 1.0


_TIE = (6 * math.cos(0.01), 6 * math.sin(0.01))  # hypot: exactly 6.0; x² + y²: 36.00000000000001


@pytest.mark.parametrize("name", ["standard", "new"])
@example(path=Polyline(np.array([[0.0, 0.0], _TIE, [_TIE[0], _TIE[1] + 50.0]])), tol=6.0)
@given(
    path=polylines(n_waypoints=(2, 6), segment_length=(5.0, 120.0)),
    tol=st.floats(1.0, 40.0),
)
def test_selector_invariants(name: str, path: Polyline, tol: float) -> None:
    """At every sample the active waypoint is farther than d_T, except at the last sample of an
    arrived run; k never decreases, and when it moves on from k0 to k1 at a sample, the robot is
    within d_T of every waypoint k0 … k1 − 1 there. Up to a relative 1e-12: the simulator
    compares d² with d_T², this test d with d_T, and an exact tie may round either way (found by
    hypothesis: a 6 mm segment with d_T = 6 mm)."""
    res = simulate(path, get(name), settings=SimSettings(tolerance=tol, t_max=15.0), trace=True)
    tr = res.trace
    assert tr is not None
    k = tr["waypoint"]
    x, y = tr["x"], tr["y"]
    wp = path.waypoints
    d = np.hypot(wp[k, 0] - x, wp[k, 1] - y)
    arrived = bool(res.run.arrived[0])
    lo, hi = tol * (1 - 1e-12), tol * (1 + 1e-12)
    inner = d[:-1] if arrived else d
    assert np.all(inner > lo)
    if arrived:
        assert d[-1] <= hi
        assert k[-1] == path.n_waypoints - 1
    prev = np.concatenate([[1], k[:-1]])
    assert np.all(k >= prev)
    for i in np.flatnonzero(k > prev):
        for j in range(prev[i], k[i]):
            assert math.hypot(wp[j, 0] - x[i], wp[j, 1] - y[i]) <= hi


# --------------------------------------------------------------------------- traces and sinks


@dataclass
class ListSink:
    """A trace sink that keeps every block it is handed."""

    calls: list[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]] = field(default_factory=list)

    def record_rows(self, run: np.ndarray, step: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        self.calls.append((run.copy(), step.copy(), {k: np.array(v) for k, v in fields.items()}))


def test_trace_sink_streams_what_the_trace_holds() -> None:
    paths = [turn(90.0, leg=60.0), turn(45.0, leg=150.0), turn(135.0, leg=90.0)]
    sink = ListSink()
    done: list[np.ndarray] = []
    streamed = simulate(
        paths, CrossTrack(), trace=sink, report_every=7, on_complete=lambda r, _m: done.append(r)
    )
    kept = simulate(paths, CrossTrack(), trace=True)
    assert streamed.trace is None
    assert kept.trace is not None
    assert len(sink.calls) > 1  # streamed in blocks: a run's rows are handed over before it ends
    assert sorted(np.concatenate(done).tolist()) == [0, 1, 2]
    for run, step, fields in sink.calls:
        assert set(fields) == {*TRACE_FIELDS, "waypoint"}
        assert all(v.shape == run.shape == step.shape for v in fields.values())
    run = np.concatenate([c[0] for c in sink.calls])
    step = np.concatenate([c[1] for c in sink.calls])
    order = np.lexsort((step, run))
    # each run's rows arrive in increasing step order, across blocks too
    assert (np.argsort(run, kind="stable") == order).all()
    np.testing.assert_array_equal(run[order], kept.trace.robot)
    np.testing.assert_array_equal(step[order], kept.trace.step)
    for name in (*TRACE_FIELDS, "waypoint"):
        col = np.concatenate([c[2][name] for c in sink.calls])[order]
        np.testing.assert_array_equal(col, kept.trace[name], err_msg=name)
    # finished robots are no longer recorded: each robot has steps + 1 rows
    counts = np.bincount(kept.trace.robot)
    np.testing.assert_array_equal(counts, kept.run.steps + 1)
    assert isinstance(kept.trace, Trace)
    df = kept.trace.to_polars()
    assert df.height == counts.sum()
    assert {"robot", "step", *TRACE_FIELDS} <= set(df.columns)


def test_metrics_frame_and_path_index() -> None:
    a, b = turn(45.0, leg=100.0), turn(135.0, leg=100.0)
    res = simulate([a, b], CrossTrack(), path_index=[1, 0, 1])
    df = res.metrics
    assert df.height == 3
    assert df["controller"].to_list() == ["new"] * 3
    assert df["path"].to_list() == [b.name, a.name, b.name]
    solo = simulate(b, CrossTrack()).run
    for name in ("mean_cross_track", "steps", "final_x"):
        assert getattr(res.run, name)[0] == getattr(res.run, name)[2] == getattr(solo, name)[0]
    assert res.gain_names == ("k1", "k2")
    np.testing.assert_array_equal(res.gains, [CrossTrack().default_gains] * 3)


def test_simulate_does_not_write_to_its_inputs() -> None:
    path = turn(90.0, leg=80.0)
    start = pose((0.0, 0.0, 0.1), (5.0, 5.0, -0.2))
    gains = np.array([[1.51, 45.84], [1.0, 20.0]])
    copies = (start.x.copy(), start.y.copy(), start.heading.copy(), gains.copy())
    simulate(path, CrossTrack(), gains, start=start)
    for got, exp in zip((start.x, start.y, start.heading, gains), copies, strict=True):
        np.testing.assert_array_equal(got, exp)


# --------------------------------------------------------------------------- bad input


@dataclass
class Spy:
    """A controller that counts its calls (must stay at zero when input is rejected)."""

    name: str = "spy"
    gain_names: tuple[str, ...] = ("k",)
    default_gains: tuple[float, ...] = (1.0,)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 1.0),)
    memory_size: int = 0
    calls: list[int] = field(default_factory=list)
    v: float = 10.0

    def command(self, err: object, ref: object, gains: np.ndarray, memory: np.ndarray) -> Command:
        self.calls.append(1)
        n = gains.shape[0]
        return Command(np.full(n, self.v), np.zeros(n))


@pytest.mark.parametrize(
    ("field_name", "value", "match"),
    [
        ("dt", 0.0, r"dt must be a finite number > 0, got 0.0"),
        ("dt", -0.01, r"dt must be a finite number > 0"),
        ("dt", math.nan, r"dt must be a finite number > 0, got nan"),
        ("tolerance", 0.0, r"tolerance must be a finite number > 0"),
        ("tolerance", math.inf, r"tolerance must be a finite number > 0, got inf"),
        ("t_max", -1.0, r"t_max must be a finite number > 0, got -1.0"),
        ("t_max", 0.0, r"t_max must be a finite number > 0"),
        ("integrator", "rk4", r"integrator must be one of euler, exact, got 'rk4'"),
    ],
)
def test_bad_settings(field_name: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimSettings(**{field_name: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gains": [1.0, 2.0]}, r"controller 'spy' takes 1 gains \(k\), got 2"),
        (
            {"gains": [[1.0], [2.0]], "n_robots": 3},
            r"inconsistent batch sizes: gains has 2, n_robots has 3",
        ),
        ({"gains": [[1.0, 2.0]]}, r"gains for controller 'spy' must have shape \(1, 1\)"),
        ({"gains": [math.nan]}, r"gain k of robot 0 is not finite \(nan\)"),
        ({"gains": [[1.0], [math.inf]]}, r"gain k of robot 1 is not finite \(inf\)"),
        ({"gains": np.ones((1, 1, 1))}, r"gains must be a \(K,\) or \(N, K\) array"),
        ({"n_robots": 0}, r"n_robots must be >= 1, got 0"),
        (
            {"start": Pose(np.zeros(2), np.zeros(2), np.zeros(2)), "n_robots": 3},
            r"inconsistent batch sizes: start has 2, n_robots has 3",
        ),
        ({"path_index": [0, 1]}, r"path_index must be \(N,\) indices into the 1 paths"),
    ],
)
def test_bad_simulate_arguments_fail_before_any_step(
    straight: Polyline, kwargs: dict[str, object], match: str
) -> None:
    spy = Spy()
    sink = ListSink()
    with pytest.raises(ValueError, match=match):
        simulate(straight, spy, trace=sink, **kwargs)  # type: ignore[arg-type]
    assert spy.calls == []
    assert sink.calls == []


def test_settings_must_be_sim_settings(straight: Polyline) -> None:
    with pytest.raises(TypeError, match=r"settings must be a SimSettings, got dict"):
        simulate(straight, Spy(), settings={"dt": 0.1})  # type: ignore[arg-type]


def test_controller_with_wrong_output_shape(straight: Polyline) -> None:
    @dataclass
    class Wrong(Spy):
        def command(self, err: object, ref: object, gains: np.ndarray, memory: object) -> Command:
            return Command(np.zeros(3), np.zeros(3))

    with pytest.raises(ValueError, match=r"returned v \(3,\) and omega \(3,\); expected \(1,\)"):
        simulate(straight, Wrong())


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("t_max", [0.05, 1.0])
def test_non_finite_command_is_an_error(straight: Polyline, bad: float, t_max: float) -> None:
    """A NaN or infinite command is a broken controller, whether the run is long or short."""
    with pytest.raises(FloatingPointError, match=r"controller 'spy' returned a non-finite"):
        simulate(straight, Spy(v=bad), settings=SimSettings(t_max=t_max))


def test_standard_and_new_are_distinct_controllers() -> None:
    assert Standard().name == "standard"
    assert CrossTrack().name == "new"


# --------------------------------------------------------------------------- engines and streaming


@dataclass
class RowSink:
    """A sink of the block protocol (``record_rows``), keeping copies."""

    blocks: list[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]] = field(default_factory=list)

    def record_rows(self, run: np.ndarray, step: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        self.blocks.append((run.copy(), step.copy(), {k: np.array(v) for k, v in fields.items()}))


def test_row_sink_gets_every_row_and_runs_complete_after_their_rows() -> None:
    """With continuous batching (3 lanes for 12 runs) a block sink receives every row of the
    trace, each run's rows in step order; ``on_complete`` reports each run once, after its last
    row was handed over, with the metrics of the result."""
    polys = random_polylines(12, np.random.default_rng(4), ANY_TURN)
    sink = RowSink()
    events: list[tuple[str, int]] = []
    completed: dict[int, dict] = {}

    class Watch(RowSink):
        def record_rows(self, run, step, fields) -> None:
            super().record_rows(run, step, fields)
            events.extend(("row", int(r)) for r in run)

    def done(robots: np.ndarray, metrics: RunMetrics) -> None:
        for j, r in enumerate(robots.tolist()):
            assert r not in completed
            completed[r] = metrics.row(j)
            events.append(("done", r))

    sink = Watch()
    res = simulate(polys, CrossTrack(), trace=sink, lanes=3, on_complete=done, report_every=50)
    kept = simulate(polys, CrossTrack(), trace=True)
    assert res.lanes == 3
    assert sorted(completed) == list(range(12))
    for r in range(12):
        assert completed[r] == res.run.row(r) == kept.run.row(r)
        last_row = max(i for i, e in enumerate(events) if e == ("row", r))
        assert events.index(("done", r)) > last_row
    run = np.concatenate([b[0] for b in sink.blocks])
    step = np.concatenate([b[1] for b in sink.blocks])
    order = np.argsort(run, kind="stable")
    np.testing.assert_array_equal(run[order], kept.trace.robot)
    np.testing.assert_array_equal(step[order], kept.trace.step)  # step order within each run
    for name in (*TRACE_FIELDS, "waypoint"):
        col = np.concatenate([b[2][name] for b in sink.blocks])[order]
        np.testing.assert_array_equal(col, kept.trace[name], err_msg=name)


def test_the_batched_path_equals_the_fused_kernel() -> None:
    """Eq. 8 in numpy (examples/my_batched.py) and compiled (the built-in): the same stages
    around the law, the same bits, metrics and trace."""
    polys = random_polylines(8, np.random.default_rng(9), ANY_TURN)
    fused = simulate(polys, CrossTrack(), trace=True)
    batched = simulate(polys, get("examples.my_batched:CrossTrack"), trace=True, lanes=3)
    assert (fused.engine, batched.engine) == ("fused", "batched")
    for f in dataclasses.fields(fused.run):
        assert getattr(fused.run, f.name).tobytes() == getattr(batched.run, f.name).tobytes()
    for name in ("robot", "step", *TRACE_FIELDS, "waypoint"):
        assert fused.trace[name].tobytes() == batched.trace[name].tobytes(), name


def _nan_after(err, ref, gains, memory):
    """v_r, and a NaN ω from step gains[0] on (counted in memory[0])."""
    memory[0] += 1.0
    return ref.v_ref, (math.nan if memory[0] > gains[0] else 0.0)


@pytest.mark.parametrize("threads", [1, 2])
def test_non_finite_command_of_a_compiled_law_names_robot_and_step(threads: int) -> None:
    from wpsim.controllers import Compiled

    ctrl = Compiled(_nan_after, "nan_after", ("after",), (5.0,), ((0.0, 100.0),), memory_size=1)
    gains = np.array([[1000.0]] * 5 + [[7.0]] + [[1000.0]] * 3)
    path = Polyline(np.array([[0.0, 0.0], [2000.0, 0.0]]))
    with pytest.raises(
        FloatingPointError,
        match=r"controller 'nan_after' returned a non-finite command for robot 5 at step 7 "
        r"\(v=40.0, omega=nan\)",
    ):
        simulate(path, ctrl, gains, threads=threads, lanes=2, settings=SimSettings(t_max=5.0))


def test_bad_engine_options() -> None:
    for kw, match in (
        ({"threads": 0}, r"threads must be an int >= 1 or None"),
        ({"lanes": 0}, r"lanes must be an int >= 1 or None"),
        ({"report_every": 1.5}, r"report_every must be an int >= 1 or None"),
        ({"trace": object()}, r"trace must be a bool or a sink with record_rows"),
    ):
        with pytest.raises((ValueError, TypeError), match=match):
            simulate(turn(90.0), CrossTrack(), **kw)  # type: ignore[arg-type]


@pytest.mark.slow
def test_a_second_process_loads_the_compiled_kernel_from_the_cache(tmp_path: object) -> None:
    """A law's kernel is compiled once; a second process (a second ``wpsim run``) loads it from
    the on-disk cache instead of compiling it again, and gets the same numbers. The law is a
    module of this test's own (a copy of eq. 8 in ``tmp_path``), so its kernel is new to the
    cache; the lane stages it links come from the cache either way."""
    import json
    import os
    import subprocess
    import sys
    import uuid
    from pathlib import Path

    import wpsim.controllers.kanayama as kanayama

    module = Path(str(tmp_path)) / "eq8_copy_for_the_cache_test.py"
    # a line of its own (the kernel's cache key covers the law's source), so that the law is
    # new to a kernel cache that an earlier run of this test filled
    unique = f"\n# kernel cache test {uuid.uuid4().hex}\n"
    module.write_text(Path(kanayama.__file__).read_text() + unique)
    code = (
        "import json; from wpsim import sim, paths, controllers; "
        "r = sim.simulate(paths.turn(90.0), "
        "controllers.get('eq8_copy_for_the_cache_test:CrossTrack')); "
        "print(json.dumps([r.compile_seconds, r.compiled_from_cache, r.run.row(0)]))"
    )
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    runs = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            ).stdout
        )
        for _ in range(2)
    ]
    (_, cold_cached, cold_row), (_, warm_cached, warm_row) = runs
    # how much cheaper loading is than compiling: bench/bench_compile.py
    assert not cold_cached
    assert warm_cached
    assert cold_row == warm_row
    assert cold_row == simulate(turn(90.0), CrossTrack()).run.row(0)


class _Crash(Exception):
    pass


def test_streamed_completions_survive_a_crash(tmp_path: object) -> None:
    """A sweep-like use of continuous batching: one BatchSink for 24 runs in 4 lanes, completed
    runs logged as they complete (``on_complete=sink.complete``); a crash after the first
    completions leaves those runs complete and readable in the ``.partial`` file, with the
    metrics of the simulation."""
    from tests.logs.conftest import run_info
    from wpsim.logs import SweepLog, open_log, partial_path

    polys = random_polylines(24, np.random.default_rng(3), ANY_TURN)
    out = f"{tmp_path}/crash.mcap"
    full = simulate(polys, CrossTrack())
    seen: list[int] = []
    with pytest.raises(_Crash), SweepLog(out, metadata={"test": "crash"}) as log:  # noqa: PT012
        infos = [run_info(j, 0, j, p.waypoints) for j, p in enumerate(polys)]
        sink = log.begin_batch(0, infos, controller="new", dt=0.01)

        def done(robots: np.ndarray, metrics: RunMetrics) -> None:
            sink.complete(robots, metrics)
            seen.extend(robots.tolist())
            if len(seen) >= 6:
                raise _Crash

        simulate(polys, CrossTrack(), trace=sink, lanes=4, on_complete=done, report_every=20)
    recovered = open_log(partial_path(out), recover=True)
    runs = recovered.runs.filter(pl.col("complete")).sort("run")
    assert runs["run"].to_list() == sorted(seen)
    assert 6 <= len(seen) < 24
    for row in runs.iter_rows(named=True):
        assert row["mean_cross_track"] == full.run.mean_cross_track[row["run"]]
        assert row["steps"] == full.run.steps[row["run"]]
