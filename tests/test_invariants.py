"""The mission's invariants as properties (issue 27): every built-in controller
(:data:`wpsim.controllers.BUILTIN`, at its default gains), both robot models (``ideal``, the
paper's; ``realistic``, :data:`wpsim.realism.REALISTIC` with a drawn noise seed) and both
integrators are parametrized, not drawn, so every combination runs in CI; polylines, start
poses, time limits, gain factors and noise seeds are drawn from shrinkable strategies
(waypoint counts, segment lengths, turn angles, placement: :func:`tests.conftest.polylines`,
:func:`tests.conftest.spec_polylines`). Each parametrized case reuses the one kernel of its
controller, integrator and model. The properties, one line each, are in tests/README.md.

- **Limits** at every step. Ideal model: :func:`tests.test_properties.check_limits` (each wheel
  within ±wheel_speed_max exactly, v and ω within their soft limits up to the rounding of the
  eq. 7 → eq. 5 round trip, every value finite, angles wrapped). Realistic model: the
  commanded wheel speeds within ±wheel_speed_max exactly, the body speeds they command (eq. 5)
  within the soft limits to that rounding; the *delivered* wheel speeds within
  ±wheel_speed_max and changing by at most wheel_accel_max · dt per step (from rest), and v, ω
  eq. 5 of the delivered ones. (The delivered v and ω are not held to the soft limits: each
  wheel lags on its own, so their combination can leave the box, e.g. |ω| up to
  d_w ω_wmax / w_T; only the wheel limits bind the motors.)
- **Arrival** on :data:`wpsim.paths.SHARP` polylines (3–6 waypoints, segments 200–600 mm,
  turns 120°–170° of either sign, placed anywhere) at the default d_T = 10 mm: every robot
  reaches every waypoint, in order, within the default time bound 3 L / v_r + 20 s. Documented
  in tests/controllers/test_peer_properties.py (100 % of 3 000 SHARP polylines for every
  built-in with its defaults); measured for this issue under both models and both
  integrators with ``default_rng(27)`` (1 000 polylines each: 100 % in all 24 cases).
- **Mirroring** (ideal model): the mirror image of a polyline (y → −y; the default start pose
  mirrors with it) gives the signed cross-track error T (eq. 9) with the opposite sign at
  every step, and equal eq. 12 and eq. 13. Not for the realistic model: its noise is drawn per
  wheel, and mirroring swaps the wheels.
- **eq. 12 and eq. 13 on the trace**: ``mean_cross_track`` is Σ_{i=0}^{n} |T_i| / n and
  ``mean_velocity_error`` Σ_{i=0}^{n} |v_i − v_r| / n of the trace's columns (n the steps;
  the single sample for n = 0), with n + 1 rows at t_i = i dt; to 1e-12 relative (the kernel
  adds the samples in step order, numpy pairwise).
- **Batch isolation**: a batch of runs with their own polylines, start poses, gains (the
  defaults scaled per robot and gain by 0.5–1.5), noise ids and lane counts, on 1 or 2
  threads, gives each run the bits it gets alone (a drawn run per example).
- **Odometry** (controller ``new``): without noise, the estimated pose equals the true pose up
  to the encoders' quantisation (at the control updates, where it is estimated) wherever the
  wheels turn at a constant speed over each control period (so that dead reckoning over a
  period integrates the same arc as the steps of the truth): any period with the exact
  integrator and no acceleration limit or lag; control at every step with either integrator
  and any actuator.
- **Fixes**: under the realistic model, the EKF's estimate stays within :func:`fix_bounds`
  of the true pose at every step (14.4 mm and 0.19 rad for the realistic preset).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tests.conftest import polylines, pose, spec_polylines, start_poses
from tests.test_properties import check_limits
from wpsim import controllers, defaults
from wpsim.paths import SHARP, Polyline
from wpsim.realism import IDEAL, REALISTIC, Realism
from wpsim.robot import PAPER, Robot
from wpsim.sim import INTEGRATORS, SimResult, SimSettings, simulate

CONTROLLERS = tuple(controllers.BUILTIN)
MODELS = ("ideal", "realistic")
DT = defaults.DT  # s, the default time step (every simulation here uses it)
#: Rounding allowance of the eq. 7 → eq. 5 round trip (tests/test_properties.py).
EPS = 1e-13

noise_seeds = st.integers(0, 2**63 - 1)
short_paths = polylines(n_waypoints=(2, 4))


def robot_model(model: str, noise_seed: int) -> Realism:
    """The model by name; the realistic one with its noise seeded by ``noise_seed``."""
    return IDEAL if model == "ideal" else REALISTIC.replace(noise_seed=noise_seed)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


# --------------------------------------------------------------------------- limits


def check_realistic_limits(res: SimResult, robot: Robot, realism: Realism, dt: float) -> None:
    """The realistic model's limits of the module docstring, at every step of every robot."""
    tr = res.trace
    assert tr is not None
    for col, values in tr.columns.items():
        assert np.isfinite(values).all(), col
    w_max = robot.wheel_speed_max
    wr, wl = tr["wheel_right"], tr["wheel_left"]  # commanded, after eq. 7's clip
    assert np.abs(wr).max() <= w_max
    assert np.abs(wl).max() <= w_max
    v_c, w_c = robot.wheels_to_body(wr, wl)
    tol_v = EPS * (np.abs(v_c) + robot.wheel_track * np.abs(w_c))
    tol_w = tol_v / robot.wheel_track
    assert np.all(v_c <= robot.v_max + tol_v)
    assert np.all(v_c >= min(robot.v_min, 0.0) - tol_v)
    assert np.all(np.abs(w_c) <= robot.omega_max + tol_w)
    dr, dl = tr["wheel_right_delivered"], tr["wheel_left_delivered"]
    for delivered in (dr, dl):
        assert np.abs(delivered).max() <= w_max * (1 + 1e-12)
    step_max = realism.wheel_accel_max * dt * (1 + 1e-12) + 1e-12
    for j in np.unique(tr.robot):
        run = tr.for_robot(int(j))
        for side in ("right", "left"):
            delivered = run[f"wheel_{side}_delivered"]
            change = np.diff(np.concatenate([[0.0], delivered]))  # the motors start at rest
            assert np.abs(change).max() <= step_max, (int(j), side)
    v5, w5 = robot.wheels_to_body(dr, dl)
    np.testing.assert_allclose(tr["v"], v5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr["omega"], w5, rtol=0, atol=1e-12)
    for col in ("heading", "est_heading", "theta_e"):
        assert np.all(tr[col] >= -math.pi), col
        assert np.all(tr[col] < math.pi), col


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(
    data=st.data(),
    paths=st.lists(short_paths, min_size=1, max_size=3),
    t_max=st.floats(0.5, 30.0),
    noise_seed=noise_seeds,
)
def test_limits_at_every_step(
    name: str,
    model: str,
    integrator: str,
    data: st.DataObject,
    paths: list[Polyline],
    t_max: float,
    noise_seed: int,
) -> None:
    """Start poses anywhere near the first waypoint, facing anywhere (the hard start: the
    controllers saturate ω), or on it facing the second."""
    starts = [
        data.draw(st.one_of(st.none(), start_poses(p)), f"start {j}") for j, p in enumerate(paths)
    ]
    starts = [
        s
        if s is not None
        else (*p.waypoints[0], math.atan2(*(p.waypoints[1] - p.waypoints[0])[::-1]))
        for s, p in zip(starts, paths, strict=True)
    ]
    realism = robot_model(model, noise_seed)
    res = simulate(
        paths,
        controllers.get(name),
        start=pose(*starts),
        trace=True,
        robot_model=realism,
        settings=SimSettings(t_max=t_max, integrator=integrator),  # type: ignore[arg-type]
    )
    if realism.is_ideal:
        check_limits(res, PAPER)
    else:
        check_realistic_limits(res, PAPER, realism, DT)


class NotWrapped(AssertionError):
    """A recorded heading outside [−π, π)."""


def test_realistic_true_heading_is_wrapped_at_pi() -> None:
    """The shrunk counterexample found by test_limits_at_every_step on the dev profile (the
    recorded true heading was exactly +π: the remainder of θ + π just below 2π, less π, rounds
    to π; wpsim.paths.wrap_angle now maps it to −π): a robot starting at heading −π on a 20 mm
    segment that points 2e-15 rad off −x turns through ±π within a second."""
    polys = [
        Polyline(np.array([[0.0, 0.0], [20.0, 0.0]])),
        Polyline(np.array([[0.0, 9.0], [-20.0, 8.999999999999998]])),
    ]
    res = simulate(
        polys,
        controllers.get("new"),
        start=pose((0.0, 0.0, 0.0), (0.0, 9.0, -math.pi)),
        trace=True,
        robot_model=REALISTIC,
        settings=SimSettings(t_max=1.0),
    )
    assert res.trace is not None
    heading = res.trace["heading"]
    assert np.isfinite(heading).all()
    assert (heading >= -math.pi).all()
    if not (heading < math.pi).all():
        raise NotWrapped(f"{int((heading >= math.pi).sum())} headings at +π")


# --------------------------------------------------------------------------- arrival


class NotArrived(AssertionError):
    """A robot did not reach every waypoint in time (the failure an arrival xfail may pin)."""


def check_arrival(res: SimResult, paths: list[Polyline]) -> None:
    """Every robot arrived, within the default time bound 3 L / v_r + 20 s, at its last
    waypoint; raises :class:`NotArrived` naming the first that did not."""
    run = res.run
    bound = np.array([3.0 * p.length / PAPER.v_ref + 20.0 for p in paths])
    for j, p in enumerate(paths):
        if not run.arrived[j]:
            raise NotArrived(
                f"{res.controller}: robot {j} timed out at waypoint {run.waypoints_reached[j]} "
                f"of {p.n_waypoints - 1} on {p.waypoints.round(3).tolist()}"
            )
    assert (run.time_to_goal <= bound).all()
    assert (run.waypoints_reached == [p.n_waypoints - 1 for p in paths]).all()
    assert not run.timed_out.any()


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(paths=st.lists(spec_polylines(SHARP), min_size=1, max_size=3), noise_seed=noise_seeds)
def test_arrival_on_sharp_polylines(
    name: str, model: str, integrator: str, paths: list[Polyline], noise_seed: int
) -> None:
    res = simulate(
        paths,
        controllers.get(name),
        robot_model=robot_model(model, noise_seed),
        settings=SimSettings(integrator=integrator),  # type: ignore[arg-type]
    )
    check_arrival(res, paths)


# --------------------------------------------------------------------------- mirroring


#: Mirroring's allowance on positions and T, mm. Five of the six built-ins mirror bit for bit
#: (negation is exact, and libm's atan2, sin and cos are odd); ``stanley``'s arithmetic is not
#: odd to the last bit (measured on 1 000 SHARP polylines, ``default_rng(6)``: T differs by at
#: most 1.2e-12 mm, eq. 12 and 13 by 7e-15 relative, the same steps).
MIRROR_MM = 1e-9


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(path=spec_polylines(SHARP, max_waypoints=4), t_max=st.floats(1.0, 40.0))
def test_mirroring_flips_the_cross_track_error(
    name: str, integrator: str, path: Polyline, t_max: float
) -> None:
    # A segment exactly along −x has heading +π in both images (the difference of two equal
    # y is +0, never −0), where the mirror image needs −π: sin(±π) = ±1.2e-16 then differs in
    # sign, and the paper's chattering gains amplify that ~17-fold per step (found by
    # hypothesis: a path from (0, 256) to (−200, 256)). Mirroring is exact off that set.
    d = np.diff(path.waypoints, axis=0)
    assume(not ((d[:, 1] == 0) & (d[:, 0] < 0)).any())
    mirrored = Polyline(path.waypoints * np.array([1.0, -1.0]), name="mirrored")
    res = simulate(
        [path, mirrored],
        controllers.get(name),
        trace=True,
        settings=SimSettings(t_max=t_max, integrator=integrator),  # type: ignore[arg-type]
    )
    assert res.trace is not None
    a, b = res.trace.for_robot(0), res.trace.for_robot(1)
    run = res.run
    assert run.steps[0] == run.steps[1]
    assert run.arrived[0] == run.arrived[1]
    np.testing.assert_allclose(b["cross_track"], -a["cross_track"], rtol=0, atol=MIRROR_MM)
    np.testing.assert_allclose(b["y"], -a["y"], rtol=0, atol=MIRROR_MM)
    np.testing.assert_allclose(b["x"], a["x"], rtol=0, atol=MIRROR_MM)
    for metric in ("mean_cross_track", "mean_velocity_error"):  # eq. 12, eq. 13
        values = getattr(run, metric)
        assert values[1] == pytest.approx(values[0], rel=1e-12, abs=1e-300), metric


# --------------------------------------------------------------------------- eq. 12, eq. 13


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(
    paths=st.lists(short_paths, min_size=1, max_size=3),
    t_max=st.floats(0.005, 30.0),
    noise_seed=noise_seeds,
)
def test_eq12_and_eq13_are_their_definitions_on_the_trace(
    name: str, model: str, integrator: str, paths: list[Polyline], t_max: float, noise_seed: int
) -> None:
    res = simulate(
        paths,
        controllers.get(name),
        trace=True,
        robot_model=robot_model(model, noise_seed),
        settings=SimSettings(t_max=t_max, integrator=integrator),  # type: ignore[arg-type]
    )
    assert res.trace is not None
    for j in range(len(paths)):
        tr = res.trace.for_robot(j)
        n = int(res.run.steps[j])
        np.testing.assert_array_equal(tr["step"], np.arange(n + 1))
        np.testing.assert_allclose(tr["t"], tr["step"] * DT, rtol=1e-12, atol=0)
        div = max(n, 1)
        eq12 = np.abs(tr["cross_track"]).sum() / div
        eq13 = np.abs(tr["v"] - PAPER.v_ref).sum() / div
        assert res.run.mean_cross_track[j] == pytest.approx(eq12, rel=1e-12, abs=1e-300)
        assert res.run.mean_velocity_error[j] == pytest.approx(eq13, rel=1e-12, abs=1e-300)


# --------------------------------------------------------------------------- batch isolation


def _metric_row(res: SimResult, j: int) -> bytes:
    df = res.run.to_polars().fill_null(np.nan)
    return df.to_numpy()[j].astype(np.float64).tobytes()


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(data=st.data(), paths=st.lists(short_paths, min_size=2, max_size=6))
def test_a_run_in_a_batch_gets_the_bits_it_gets_alone(
    name: str,
    model: str,
    integrator: str,
    threads: int,
    data: st.DataObject,
    paths: list[Polyline],
) -> None:
    """A drawn run j of the batch against the same run alone (one check per example keeps
    each example to two simulations; the examples draw every position), with the default
    (chattering) gains scaled per robot, so that any cross-talk between runs, however small,
    would be amplified and show."""
    ctrl = controllers.get(name)
    n, k = len(paths), len(ctrl.gain_names)
    factor = st.lists(st.floats(0.5, 1.5), min_size=k, max_size=k)
    gains = np.array(ctrl.default_gains) * np.array(
        data.draw(st.lists(factor, min_size=n, max_size=n), "gain factors")
    )
    starts = [data.draw(start_poses(p), f"start {i}") for i, p in enumerate(paths)]
    ids = data.draw(st.lists(st.integers(0, 2**40), min_size=n, max_size=n, unique=True), "ids")
    lanes = data.draw(st.integers(1, n), "lanes")
    j = data.draw(st.integers(0, n - 1), "run checked")
    realism = robot_model(model, data.draw(noise_seeds, "noise seed"))
    t_max = data.draw(st.floats(0.5, 20.0), "t_max")
    sim_settings = SimSettings(t_max=t_max, integrator=integrator)  # type: ignore[arg-type]
    batch = simulate(
        paths,
        ctrl,
        gains,
        start=pose(*starts),
        settings=sim_settings,
        robot_model=realism,
        noise_ids=ids,
        lanes=lanes,
        threads=threads,
    )
    alone = simulate(
        paths[j],
        ctrl,
        gains[j],
        start=pose(starts[j]),
        settings=sim_settings,
        robot_model=realism,
        noise_ids=[ids[j]],
    )
    assert _metric_row(batch, j) == _metric_row(alone, 0)


# --------------------------------------------------------------------------- odometry


@st.composite
def noiseless_odometry(draw: st.DrawFn, integrator: str) -> Realism:
    """Odometry without noise or fixes, with the wheels at a constant speed over each control
    period: control every step (any acceleration limit, lag, deadband, latency), or, with the
    exact integrator, every P steps with ideal actuators."""
    every = draw(st.integers(1, 6)) if integrator == "exact" else 1
    actuated = every == 1 and draw(st.booleans())
    return Realism(
        estimator="odometry",
        encoder_ticks=draw(st.one_of(st.just(0), st.integers(16, 8192))),
        control_period=every * DT,
        latency=draw(st.integers(0, 3)) * every * DT,
        wheel_accel_max=draw(st.floats(2.0, 200.0)) if actuated else math.inf,
        motor_tau=draw(st.sampled_from([0.0, 0.02, 0.1])) if actuated else 0.0,
        deadband=draw(st.sampled_from([0.0, 0.3])) if actuated else 0.0,
    )


@pytest.mark.parametrize("integrator", INTEGRATORS)
@given(data=st.data(), path=short_paths, t_max=st.floats(0.5, 30.0))
def test_noiseless_odometry_is_the_true_pose_to_the_encoder_resolution(
    integrator: str, data: st.DataObject, path: Polyline, t_max: float
) -> None:
    """At every control update (the estimate is only updated there): each wheel's reading is
    within one tick (2π r / N mm) of its travel, so the heading error is at most 2 ticks / w_T
    (the increments telescope). The position error is at most the distance travelled times
    that, plus a tick times (1 + the estimate's total turning so far): the travel errors of the
    updates telescope too, but each is added along its own direction (Abel summation: Σ e_k u_k
    = E_n u_n − Σ E_k (u_{k+1} − u_k), |E_k| ≤ a tick; found by hypothesis with 16 ticks per
    revolution and a robot turning 2 rad). With N = 0 (exact readings) only rounding separates
    them (1e-8 mm, 1e-11 rad over 3000 steps)."""
    realism = data.draw(noiseless_odometry(integrator), "model")
    start = data.draw(start_poses(path), "start")
    res = simulate(
        path,
        controllers.get("new"),
        start=pose(start),
        trace=True,
        robot_model=realism,
        settings=SimSettings(t_max=t_max, integrator=integrator),  # type: ignore[arg-type]
    )
    tr = res.trace
    assert tr is not None
    ticks = realism.encoder_ticks
    mm_tick = math.pi * PAPER.wheel_diameter / ticks if ticks else 0.0
    bound = 2 * mm_tick / PAPER.wheel_track
    travelled = np.concatenate([[0.0], np.cumsum(np.abs(tr["v"][:-1]) * DT)])
    # the estimate is updated at control updates only: compare there
    update = tr["step"] % round(realism.timing(DT).control_every) == 0
    dh = _wrap(tr["est_heading"] - tr["heading"])[update]
    assert np.abs(dh).max() <= bound * (1 + 1e-9) + 1e-11
    turned = np.concatenate([[0.0], np.cumsum(np.abs(_wrap(np.diff(tr["est_heading"][update]))))])
    err = np.hypot(tr["est_x"] - tr["x"], tr["est_y"] - tr["y"])[update]
    allowed = travelled[update] * bound + mm_tick * (1.0 + turned)
    assert (err <= allowed * (1 + 1e-9) + 1e-8).all()


# --------------------------------------------------------------------------- fixes


def fix_bounds(realism: Realism, robot: Robot, dt: float) -> tuple[float, float]:
    """Bounds on |estimate − truth| with fixes on: (position, mm; heading, rad).

    A fix's error is bounded: each coordinate's noise is an Irwin–Hall sum within ±2√3 σ
    (wpsim.realism), so a fix is at most 2√3 σ_xy √2 mm and 2√3 σ_θ rad off. The EKF moves the
    estimate towards each fix it fuses; between two fusions (at most 1/fix_rate plus one
    control period apart: a fix waits for the next control update) odometry drifts by at most
    what the wheels can travel, ω_wmax d_w / 2 per second: its slip noise (uniform, within
    √3 σ_slip √s per step of s mm, all of one sign), a 5 σ scale error, a tick, and the heading
    error times the travel. The bound counts that drift twice, since the estimate before a
    fusion still carries part of the previous gap's. Measured for this issue on 300 SHARP
    polylines per controller (``default_rng(27)``, 1.5 M samples each): at most 4.3 mm and
    0.070 rad, at most 0.37 of the bounds (14.4 mm, 0.19 rad for the realistic preset)."""
    gap = 1.0 / realism.fix_rate + (realism.control_period or dt)  # s
    per_step = robot.wheel_speed_max * robot.wheel_diameter / 2 * dt  # mm of wheel travel
    steps = gap / dt
    travel = per_step * steps  # mm per wheel between two fusions, at most
    slip = math.sqrt(3) * realism.slip_sigma * math.sqrt(per_step) * steps
    scale = 5 * realism.wheel_scale_sigma * travel
    tick = math.pi * robot.wheel_diameter / realism.encoder_ticks if realism.encoder_ticks else 0
    wheel = slip + scale + tick  # mm, one wheel's odometry error over a gap
    fix_xy = 2 * math.sqrt(3) * realism.fix_sigma_xy * math.sqrt(2)
    fix_heading = 2 * math.sqrt(3) * realism.fix_sigma_heading
    heading = fix_heading + 2 * (2 * wheel / robot.wheel_track)
    return fix_xy + 2 * (heading * travel + wheel), heading


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("name", CONTROLLERS)
@given(
    paths=st.lists(spec_polylines(SHARP, max_waypoints=4), min_size=1, max_size=2),
    noise_seed=noise_seeds,
)
def test_with_fixes_the_estimate_stays_near_the_true_pose(
    name: str, integrator: str, paths: list[Polyline], noise_seed: int
) -> None:
    """The realistic preset (fixes at 10 Hz, σ 1 mm and 0.02 rad) within :func:`fix_bounds`."""
    realism = REALISTIC.replace(noise_seed=noise_seed)
    res = simulate(
        paths,
        controllers.get(name),
        trace=True,
        robot_model=realism,
        settings=SimSettings(integrator=integrator),  # type: ignore[arg-type]
    )
    tr = res.trace
    assert tr is not None
    bound_xy, bound_heading = fix_bounds(realism, PAPER, DT)
    err = np.hypot(tr["est_x"] - tr["x"], tr["est_y"] - tr["y"])
    dh = np.abs(_wrap(tr["est_heading"] - tr["heading"]))
    assert err.max() <= bound_xy
    assert dh.max() <= bound_heading
