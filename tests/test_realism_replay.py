"""The realistic kernel against its plain-Python replay (tests/realism_reference.py).

The replay writes out every operation of a realistic run in the kernel's order, so the two
agree bit for bit: the tolerance is zero. Only public interfaces are used (``simulate``, the
trace columns, :mod:`wpsim.realism`, :mod:`wpsim.paths`, :func:`wpsim.controllers.get`), so
the test guards a rewrite of the kernel that keeps realistic results the same.

Cost: the realistic lane module (one for every realistic model, integrator and built-in law,
shared with tests/test_realism.py through the kernel cache) and short runs; the replay takes
about 0.1 s per run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests import realism_reference as ref
from wpsim import paths
from wpsim.controllers import get
from wpsim.realism import REALISTIC, Realism, run_keys
from wpsim.sim import SimSettings, simulate

NEW = get("new")

#: Three short random sharp-turn polylines (about 0.6 m, 15 s each).
POLYS = paths.random_polylines(
    3,
    np.random.default_rng(21),
    paths.RandomPolylineSpec(n_waypoints=(3, 4), segment_length=(150.0, 300.0)),
)

#: The models: the preset; a slow controller (0.1 s, whose odometry turn needs libm) with motor
#: lag, deadband, two periods of latency, coarse encoders and fixes at 3 Hz; a fast one (0.02 s)
#: without latency, acceleration limit or quantisation, with fixes at 25 Hz; odometry without
#: fixes (no EKF); odometry without noise; the true pose with motor lag and deadband.
MODELS: dict[str, Realism] = {
    "realistic": REALISTIC.replace(noise_seed=3),
    "slow-lagged": REALISTIC.replace(
        control_period=0.1,
        latency=0.2,
        motor_tau=0.05,
        deadband=0.2,
        encoder_ticks=250,
        fix_rate=3.0,
        noise_seed=11,
    ),
    "fast-exact-encoders": REALISTIC.replace(
        control_period=0.02,
        latency=0.0,
        wheel_accel_max=math.inf,
        encoder_ticks=0,
        slip_sigma=0.1,
        fix_rate=25.0,
        noise_seed=7,
    ),
    "odometry-no-fixes": REALISTIC.replace(fix_rate=0.0, noise_seed=2),
    "odometry-no-noise": REALISTIC.replace(wheel_scale_sigma=0.0, slip_sigma=0.0, fix_rate=0.0),
    "true-pose-lagged": REALISTIC.replace(
        estimator="true",
        encoder_ticks=0,
        wheel_scale_sigma=0.0,
        slip_sigma=0.0,
        fix_rate=0.0,
        motor_tau=0.05,
        deadband=0.2,
    ),
}
#: Each run's own id (noise_ids): small, large and one past 2**32.
IDS = np.array([0, 41, 2**40 + 5], dtype=np.int64)

#: The trace's columns the replay gives (headings wrapped as the trace wraps them).
COLUMNS = (
    "x",
    "y",
    "heading",
    "est_x",
    "est_y",
    "est_heading",
    "v_cmd",
    "omega_cmd",
    "v",
    "omega",
    "wheel_right",
    "wheel_left",
    "wheel_right_delivered",
    "wheel_left_delivered",
    "x_e",
    "y_e",
    "cross_track",
    "waypoint",
)


@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("name", list(MODELS))
def test_replay_matches_the_kernel_bit_for_bit(name: str, integrator: str) -> None:
    """Every trace column of every run equals the replay's, bit for bit, to the run's end."""
    realism = MODELS[name]
    res = simulate(
        POLYS,
        NEW,
        robot_model=realism,
        settings=SimSettings(integrator=integrator),
        noise_ids=IDS,
        trace=True,
    )
    assert res.trace is not None
    keys = run_keys(realism.noise_seed, IDS)
    fixes = 0
    for j, poly in enumerate(POLYS):
        got = res.trace.for_robot(j)
        rep = ref.replay(
            poly, ref.new_law, NEW.default_gains, realism, keys[j], integrator=integrator
        )
        fixes += rep.fixes.step.shape[0]
        assert got["step"].shape[0] == rep.steps + 1, f"run {j}: steps differ"
        for col in COLUMNS:
            want = rep.columns[col]
            if col.endswith("heading"):
                want = ref.wrap_trace(want)
            bad = np.flatnonzero(got[col] != want)
            assert bad.shape[0] == 0, (
                f"{name}, {integrator}, run {j}: {col} differs first at step {bad[0]} "
                f"(kernel {got[col][bad[0]]!r}, replay {want[bad[0]]!r}); max difference "
                f"{np.abs(got[col] - want).max():.3g}"
            )
        assert int(res.run.arrived[j]) == rep.arrived
    assert (fixes > 0) == (realism.fix_rate > 0)  # the EKF's update ran, with fixes


def test_full_g_is_the_jacobian_of_the_odometry_model() -> None:
    """From P = 0, the prediction gives G Q Gᵀ, G the Jacobian of the odometry model by the
    wheel travels (Siegwart et al., eq. 5.7 and 5.9: x += Δs cos(θ + Δθ/2), …): it equals
    J Q Jᵀ with J by central differences; the truncated G (the kernel before commit 0c7fe5b)
    does not."""
    w_t, th = 54.0, 0.7
    q = (0.05**2, 0.002**2, 0.0)  # σ_slip², σ_scale², no tick term: Q grows with the travel
    for s_r, s_l in ((6.0, 2.0), (3.0, -2.0), (-4.0, 5.0)):

        def model(sr: float, sl: float) -> np.ndarray:
            ds, dth = 0.5 * (sr + sl), (sr - sl) / w_t
            return np.array([ds * math.cos(th + dth / 2), ds * math.sin(th + dth / 2), dth])

        h = 1e-6
        jac = np.stack(
            [(model(s_r + h, s_l) - model(s_r - h, s_l)) / (2 * h),
             (model(s_r, s_l + h) - model(s_r, s_l - h)) / (2 * h)],
            axis=1,
        )  # fmt: skip
        qq = np.diag([q[0] * abs(s) + q[1] * s * s for s in (s_r, s_l)])
        want = jac @ qq @ jac.T
        mid = th + 0.5 * (s_r - s_l) / w_t
        got = {}
        for g in ("full", "truncated"):
            p = [0.0] * 6
            ref.ekf_predict(p, math.cos(mid), math.sin(mid), s_r, s_l, q, w_t, g)
            got[g] = np.array([[p[0], p[1], p[2]], [p[1], p[3], p[4]], [p[2], p[4], p[5]]])
        scale = np.abs(want).max()
        assert np.abs(got["full"] - want).max() <= 1e-8 * scale
        assert np.abs(got["truncated"] - want).max() > 1e-3 * scale


def test_each_fix_shrinks_the_covariance() -> None:
    """The EKF update with H = I: P⁺ = P − P (P + R)⁻¹ P is symmetric positive definite and
    below both P⁻ and R (P⁻ − P⁺ and R − P⁺ positive semidefinite), at every fix of a run."""
    realism = MODELS["realistic"]
    rep = ref.replay(POLYS[0], ref.new_law, NEW.default_gains, realism, run_keys(3, IDS)[0])
    r = np.diag([realism.fix_sigma_xy**2] * 2 + [realism.fix_sigma_heading**2])
    f = rep.fixes
    assert f.step.shape[0] > 0
    for prior, post in zip(f.cov_prior, f.cov_post, strict=True):
        tol = 1e-9 * np.abs(prior).max()
        assert np.linalg.eigvalsh(post).min() > 0
        assert np.linalg.eigvalsh(prior - post).min() >= -tol
        assert np.linalg.eigvalsh(r - post).min() >= -tol
    assert np.isfinite(f.nees_prior).all()
    assert np.isfinite(f.nees_post).all()


def test_cli_needs_a_task() -> None:
    for argv in ([], ["--nees", "--runs", "1"], ["--nees", "--noise-seed", "-1"]):
        with pytest.raises(SystemExit) as exc:
            ref.main(argv)
        assert exc.value.code == 2
