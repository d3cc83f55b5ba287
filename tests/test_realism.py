"""The robot model of issue 13 (:mod:`wpsim.realism`): its limits hold, odometry tracks the
true pose to its discretisation error, the drift statistic follows the noise model, a run's
noise does not depend on its batch, and bad values are one-line errors before any work.

The ideal model's bit-identity with the simulator before issue 13 is in
``tests/kernel/test_ideal_bits.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hst

from wpsim import paths
from wpsim.cli import main
from wpsim.controllers import get
from wpsim.kernel import engine
from wpsim.realism import IDEAL, PARAMETERS, PRESETS, REALISTIC, Realism, model, run_keys
from wpsim.robot import PAPER
from wpsim.sim import SimSettings, simulate

NEW = get("new")
STRAIGHT = paths.Polyline(np.array([[0.0, 0.0], [1000.0, 0.0]]), name="straight")
TURN = paths.turn(135.0)


def _one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# --------------------------------------------------------------------------- parameters


def test_presets() -> None:
    assert IDEAL.is_ideal
    assert IDEAL.label == "ideal"
    assert IDEAL.replace(noise_seed=7).is_ideal
    assert not REALISTIC.is_ideal
    assert REALISTIC.label == "realistic"
    assert REALISTIC.replace(latency=0.0).label == "custom"
    assert set(PRESETS) == {"ideal", "realistic"}
    assert model("realistic", noise_seed=3).noise_seed == 3
    # every parameter has a flag and a field
    names = {p.name for p in PARAMETERS}
    assert names == set(IDEAL.to_dict()) - {"noise_seed"}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"motor_tau": -0.1}, "motor_tau must be a finite number >= 0"),
        ({"deadband": -1.0}, "deadband must be"),
        ({"wheel_accel_max": 0.0}, "wheel_accel_max must be > 0"),
        ({"wheel_accel_max": float("nan")}, "wheel_accel_max must be a number"),
        ({"estimator": "gps"}, "estimator must be one of"),
        ({"encoder_ticks": -3}, "encoder_ticks must be a whole number"),
        ({"encoder_ticks": 2.5}, "encoder_ticks must be a whole number"),
        ({"wheel_scale_sigma": 0.7}, "wheel_scale_sigma must be in [0, 0.5)"),
        ({"control_period": 0.0}, "control_period must be a finite number > 0"),
        ({"noise_seed": -1}, "noise_seed must be a whole number"),
        ({"fix_rate": 5.0}, "fix_rate > 0 needs estimator = 'odometry'"),
        ({"slip_sigma": 0.1}, "act on odometry"),
        (
            {"estimator": "odometry", "fix_rate": 5.0, "fix_sigma_xy": 0.0},
            "needs fix_sigma_xy > 0",
        ),
    ],
)
def test_bad_values_are_one_line_errors(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=r".") as exc:
        IDEAL.replace(**changes)
    assert message in _one_line(exc)


@pytest.mark.parametrize(
    ("changes", "dt", "message"),
    [
        ({"control_period": 0.015}, 0.01, "not a whole multiple of dt = 0.01 s"),
        ({"control_period": 0.06, "latency": 0.05}, 0.01, "not a whole number of control periods"),
        ({"latency": 0.015}, 0.01, "not a whole number of control periods (0.01 s)"),
    ],
)
def test_timing_errors_before_any_work(changes: dict[str, object], dt: float, message: str) -> None:
    realism = IDEAL.replace(**changes)
    with pytest.raises(ValueError, match=r".") as exc:
        realism.timing(dt)
    assert message in _one_line(exc)
    # simulate raises the same before it compiles or steps anything
    with pytest.raises(ValueError, match="whole"):
        simulate(TURN, NEW, robot_model=realism, settings=SimSettings(dt=dt))


def test_simulate_argument_errors() -> None:
    with pytest.raises(ValueError, match="unknown robot model 'real'; choose ideal, realistic"):
        simulate(TURN, NEW, robot_model="real")
    with pytest.raises(TypeError, match="robot_model must be a Realism"):
        simulate(TURN, NEW, robot_model=3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"noise_ids must be \(N,\) = \(2,\)"):
        simulate([TURN, STRAIGHT], NEW, robot_model="realistic", noise_ids=[1])


def test_cli_bad_values_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, message in (
        (["--motor-tau", "-1"], "motor_tau must be a finite number >= 0 s"),
        (["--robot-model", "realistic", "--latency", "0.05"], "not a whole number of control"),
        (["--control-period", "0.015"], "not a whole multiple of dt"),
        (["--encoder-ticks", "2.5"], "expected a whole number"),
    ):
        try:
            code = main(["run", "--scenario", "turn", *argv])
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
        _, err = capsys.readouterr()
        assert code == 2, argv
        assert message in err
        assert len(err.strip().splitlines()) == 1, err


def test_cli_realistic_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["run", "--scenario", "turn", "--turn-deg", "135", "--controller", "new"]
    code = main([*argv, "--robot-model", "realistic", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    rec = json.loads(out)
    assert rec["robot_model"]["name"] == "realistic"
    for name, value in REALISTIC.to_dict().items():
        assert rec["robot_model"][name] == value
    res = simulate(TURN, NEW, robot_model=REALISTIC)
    assert rec["mean_cross_track"] == res.run.row(0)["mean_cross_track"]
    # an ideal run's record says so, and a single override makes a custom model
    main([*argv, "--json", "--latency", "0.02"])
    rec = json.loads(capsys.readouterr().out)
    assert rec["robot_model"]["name"] == "custom"
    assert rec["robot_model"]["latency"] == 0.02
    assert rec["robot_model"]["wheel_accel_max"] is None  # inf: no limit


# --------------------------------------------------------------------------- actuators, timing

ACTUATED = Realism(wheel_accel_max=20.0, motor_tau=0.05, deadband=0.2)


@given(
    accel=hst.floats(2.0, 200.0),
    tau=hst.sampled_from([0.0, 0.01, 0.1, 0.5]),
    deadband=hst.sampled_from([0.0, 0.3]),
    every=hst.integers(1, 6),
    lat=hst.integers(0, 3),
    turn_deg=hst.floats(20.0, 170.0),
)
def test_wheel_limits_hold(
    accel: float, tau: float, deadband: float, every: int, lat: int, turn_deg: float
) -> None:
    """Every step: |Δω_i| ≤ a_max dt for each delivered wheel speed (to rounding), |ω_i| within
    the wheel limit, the command held between control updates, the motors at rest before the
    first command arrives, and delivered = commanded L periods later when nothing limits it."""
    dt = 0.01
    realism = Realism(
        wheel_accel_max=accel,
        motor_tau=tau,
        deadband=deadband,
        control_period=every * dt,
        latency=lat * every * dt,
    )
    res = simulate(paths.turn(turn_deg), NEW, robot_model=realism, trace=True)
    tr = res.trace
    assert tr is not None
    for side in ("right", "left"):
        delivered = tr[f"wheel_{side}_delivered"]
        commanded = tr[f"wheel_{side}"]
        steps = np.diff(np.concatenate([[0.0], delivered]))  # from rest
        assert np.abs(steps).max() <= accel * dt * (1 + 1e-12) + 1e-12
        assert np.abs(delivered).max() <= PAPER.wheel_speed_max * (1 + 1e-12)
        # zero-order hold: the command changes only at control updates
        changes = np.flatnonzero(np.diff(commanded) != 0) + 1
        assert (tr.step[changes] % every == 0).all()
        # no command reaches the motors before L periods
        assert (delivered[tr.step < lat * every] == 0).all()
    # body speeds are eq. 5 of the delivered wheel speeds
    np.testing.assert_allclose(
        tr["v"],
        PAPER.wheel_diameter / 4 * (tr["wheel_right_delivered"] + tr["wheel_left_delivered"]),
        rtol=0,
        atol=1e-12,
    )


def test_latency_is_a_fifo_of_whole_periods() -> None:
    """Without lag, limit or deadband the motors deliver exactly the command of L updates ago."""
    every, lat = 3, 2
    realism = Realism(control_period=every * 0.01, latency=lat * every * 0.01)
    tr = simulate(TURN, NEW, robot_model=realism, trace=True).trace
    assert tr is not None
    shift = lat * every
    for side in ("right", "left"):
        np.testing.assert_array_equal(
            tr[f"wheel_{side}_delivered"][shift:], tr[f"wheel_{side}"][:-shift]
        )


def test_metrics_on_the_true_pose() -> None:
    """cross_track in the trace is eq. 9 of the true pose against the active segment, and the
    metrics are its sums."""
    res = simulate(TURN, NEW, robot_model=REALISTIC, trace=True)
    tr = res.trace
    assert tr is not None
    n = res.run.steps[0]
    assert res.run.max_cross_track[0] == np.abs(tr["cross_track"]).max()
    assert math.isclose(res.run.mean_cross_track[0], np.abs(tr["cross_track"]).sum() / n)
    assert res.run.final_x[0] != tr["est_x"][-1]  # the estimate is not the truth


# --------------------------------------------------------------------------- odometry


def _odometry(ticks: int) -> Realism:
    return Realism(estimator="odometry", encoder_ticks=ticks)


def test_exact_encoders_track_the_true_pose() -> None:
    """No noise, no quantisation, control at every step: dead reckoning integrates the same
    wheel travels as the true motion (eq. 2), so only rounding separates them."""
    for integrator in ("euler", "exact"):
        res = simulate(
            [TURN, paths.turn(60.0)],
            NEW,
            robot_model=_odometry(0),
            settings=SimSettings(integrator=integrator),
            trace=True,
        )
        tr = res.trace
        assert tr is not None
        assert np.abs(tr["est_x"] - tr["x"]).max() < 1e-8
        assert np.abs(tr["est_y"] - tr["y"]).max() < 1e-8
        dh = (tr["est_heading"] - tr["heading"] + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(dh).max() < 1e-11


def test_fine_encoders_track_to_their_resolution() -> None:
    """With N ticks per revolution each wheel's reading is at most one tick (2π r / N mm) behind
    its travel, so the heading error is at most 2 ticks / w_T at any time (the increments
    telescope) and the position error at most the distance travelled times that."""
    ticks = 4096
    tr = simulate(TURN, NEW, robot_model=_odometry(ticks), trace=True).trace
    assert tr is not None
    mm_tick = 2 * np.pi * PAPER.wheel_diameter / 2 / ticks
    bound = 2 * mm_tick / PAPER.wheel_track
    dh = (tr["est_heading"] - tr["heading"] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(dh).max() <= bound * (1 + 1e-9)
    assert np.abs(dh).max() > bound / 20  # the quantisation is really there
    travelled = np.concatenate([[0.0], np.cumsum(np.abs(tr["v"][:-1]) * 0.01)])
    err = np.hypot(tr["est_x"] - tr["x"], tr["est_y"] - tr["y"])
    assert (err <= travelled * bound + mm_tick + 1e-9).all()


def test_drift_variance_grows_with_distance() -> None:
    """Slip noise only: θ̂ − θ = Σ (n_r − n_l) / w_T with independent per-step wheel errors of
    variance σ² |s|, so Var(θ̂ − θ) = σ² (D_r + D_l) / w_T² after wheel travels D_r, D_l: linear
    in the distance. Checked at three distances over 240 seeded runs (the sample variance of
    240 values has a relative standard deviation of 9 %; the bound is 3.3 of them)."""
    sigma = 0.2
    n = 240
    realism = Realism(estimator="odometry", slip_sigma=sigma, noise_seed=11)
    tr = simulate(STRAIGHT, NEW, n_robots=n, robot_model=realism, trace=True).trace
    assert tr is not None
    r_w = PAPER.wheel_diameter / 2
    ratios = []
    for target in (150, 400, 800):  # mm along the line
        errs, travel = [], []
        for j in range(n):
            run = tr.for_robot(j)
            i = int(np.searchsorted(run["x"], target))
            d_r = np.abs(run["wheel_right_delivered"][:i]).sum() * 0.01 * r_w
            d_l = np.abs(run["wheel_left_delivered"][:i]).sum() * 0.01 * r_w
            errs.append(run["est_heading"][i] - run["heading"][i])
            travel.append(d_r + d_l)
        predicted = sigma**2 * np.mean(travel) / PAPER.wheel_track**2
        ratios.append(np.var(errs) / predicted)
    assert all(abs(r - 1) < 0.3 for r in ratios), ratios


# --------------------------------------------------------------------------- determinism

RANDOM = paths.random_polylines(5, np.random.default_rng(3))


@pytest.fixture(scope="module")
def singles() -> list[np.ndarray]:
    """Each of 5 runs (its own path and id) simulated alone under the realistic model."""
    out = []
    for j, poly in enumerate(RANDOM):
        res = simulate(poly, NEW, robot_model=REALISTIC, noise_ids=[100 + j])
        out.append(_row(res, 0))
    return out


def _row(res: object, j: int) -> np.ndarray:
    df = res.run.to_polars()  # type: ignore[attr-defined]
    return df.fill_null(np.nan).to_numpy()[j].astype(np.float64)


@given(
    order=hst.permutations(range(5)).flatmap(
        lambda p: hst.integers(1, 5).map(lambda k: list(p)[:k])
    ),
    lanes=hst.integers(1, 4),
    threads=hst.integers(1, 2),
)
def test_noise_is_per_run(
    singles: list[np.ndarray], order: list[int], lanes: int, threads: int
) -> None:
    """A run's result, noise included, depends only on its own inputs and id: any batch,
    order, lane count or thread count gives the bits of the run alone."""
    res = simulate(
        [RANDOM[j] for j in order],
        NEW,
        robot_model=REALISTIC,
        noise_ids=[100 + j for j in order],
        lanes=lanes,
        threads=threads,
    )
    for pos, j in enumerate(order):
        assert _row(res, pos).tobytes() == singles[j].tobytes()


def test_noise_seed_and_id_matter() -> None:
    a = simulate(TURN, NEW, robot_model=REALISTIC, n_robots=3).run.mean_cross_track
    b = simulate(TURN, NEW, robot_model=REALISTIC.replace(noise_seed=1), n_robots=3)
    assert len(set(a.tolist())) == 3  # three ids, three noises
    assert not np.array_equal(a, b.run.mean_cross_track)
    keys = run_keys(5, np.arange(1000))
    assert keys.dtype == np.uint64
    assert np.unique(keys).size == 1000
    np.testing.assert_array_equal(keys, run_keys(5, np.arange(1000)))


def test_batched_controllers_run_at_the_control_rate() -> None:
    """Issue 21: a batched controller runs under the realistic model too, called once per
    control update (every R_EVERY steps) for the robots due, never between updates."""
    from tests.test_sim import Spy
    from wpsim.kernel import stages as st

    every = int(engine.real_parameters(REALISTIC, PAPER, 0.01)[0][st.R_EVERY])
    spy = Spy()
    res = simulate(TURN, spy, robot_model="realistic")  # type: ignore[arg-type]
    n = int(res.run.steps[0])
    assert every > 1
    assert len(spy.calls) == n // every + 1
    assert res.engine == "batched"


def test_real_parameters() -> None:
    rpar, extra = engine.real_parameters(REALISTIC, PAPER, 0.01)
    from wpsim.kernel import stages as st

    assert rpar[st.R_EVERY] == 6
    assert rpar[st.R_LAT] == 1
    assert extra == st.N_REAL_F + 2
    assert rpar[st.R_DW_MAX] == pytest.approx(0.25)
    assert rpar[st.R_FIX_PER_STEP] == pytest.approx(0.1)


# --------------------------------------------------------------------------- sweeps and logs


def _sweep(tmp_path: object, **extra: object) -> object:
    from wpsim.sweep import SweepConfig

    table: dict[str, object] = {
        "scenarios": ["turn-135", "turn-60"],
        "controllers": ["new"],
        "robot-models": ["ideal", "realistic"],
        "trace": "full",
        "pose-rate": 0,
        "batch-size": 3,
        **extra,
    }
    return SweepConfig.from_mapping(table, name="realism")


def test_sweep_axis_and_lossless_log(tmp_path: object) -> None:
    """A sweep over both models: the ideal runs keep their ids, each realistic run equals the
    same run simulated alone (its noise keyed by its run id, not its batch), the log records
    the model and its seed, and the trace read back is the simulator's, bit for bit."""
    from pathlib import Path

    from wpsim.logs import open_log
    from wpsim.sweep import SweepConfig, run_sweep

    config = _sweep(tmp_path, **{"noise-seed": 4})
    assert isinstance(config, SweepConfig)
    runs = config.runs()
    assert [r.robot_model.label for r in runs] == ["ideal", "ideal", "realistic", "realistic"]
    assert runs[2].robot_model.noise_seed == 4
    import tomllib

    again = SweepConfig.from_mapping(tomllib.loads(config.to_toml()), name="realism")
    assert again == config
    out = Path(str(tmp_path)) / "realism.mcap"
    run_sweep(config, out)
    log = open_log(out)
    info = log.runs.sort("run")
    assert info["robot_model"].to_list() == ["ideal", "ideal", "realistic", "realistic"]
    rec = json.loads(info["robot_json"][2])
    assert rec["realism"]["noise_seed"] == 4
    assert rec["realism"]["latency"] == REALISTIC.latency
    trace = log.trace().collect()
    for r in runs:
        alone = simulate(
            r.polyline,
            NEW,
            robot_model=r.robot_model,
            noise_ids=[r.run],
            trace=True,
        )
        assert alone.trace is not None
        mine = trace.filter(trace["run"] == r.run).sort("step")
        assert mine["step"].to_numpy().tolist() == alone.trace.step.tolist()
        for col, values in alone.trace.columns.items():
            got = mine[col].to_numpy()
            assert got.astype(values.dtype).tobytes() == values.tobytes(), (r.run, col)
        if r.robot_model.is_ideal:
            assert mine["est_x"].null_count() == len(mine)
    # aggregation groups by robot model
    from wpsim import analysis

    table = analysis.scenario_table(log.runs)
    assert table.columns[:4] == ["controller", "gain_set", "robot_model", "scenario"]
    assert sorted(zip(table["robot_model"], table["scenario"], strict=True)) == [
        ("ideal", "turn-135"),
        ("ideal", "turn-60"),
        ("realistic", "turn-135"),
        ("realistic", "turn-60"),
    ]


def test_sweep_errors() -> None:
    from wpsim.sweep import SweepConfig

    base = {"scenarios": ["turn-135"], "controllers": ["new"]}
    for extra, message in (
        ({"robot-models": ["ideal", "real"]}, "unknown robot model 'real'"),
        ({"robot-models": ["ideal", "ideal"]}, "listed twice"),
        ({"realism": {"latency": 0.0}}, "applies only to robot models other than ideal"),
        (
            {"robot-models": ["realistic"], "realism": {"motor-tau": -1}},
            "motor_tau must be a finite number >= 0",
        ),
        (
            {"robot-models": ["realistic"], "dt": [0.01, 0.025]},
            "not a whole multiple of dt = 0.025 s",
        ),
        ({"robot-models": ["realistic"], "realism": {"tau": 1}}, "unknown robot-model parameter"),
    ):
        with pytest.raises(ValueError, match=r".") as exc:
            SweepConfig.from_mapping({**base, **extra})
        assert message in _one_line(exc), extra
