"""Tuning under a robot model with noise (issue 13, item 8): noise replicates in the objective,
their determinism, and the configuration's keys, flags and errors."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest

from wpsim import paths
from wpsim.cli import main
from wpsim.controllers import get
from wpsim.realism import IDEAL, REALISTIC
from wpsim.sim import SimSettings, simulate
from wpsim.tune.config import TuneConfig, TuneKeys
from wpsim.tune.objective import TuningObjective, heading_offsets
from wpsim.tune.run import tune

SHORT = paths.turn(135.0, leg=150.0)
SETTINGS = SimSettings(t_max=6.0)
NEW = get("new")


def _objective(m: int, *, offsets: int = 1, model=REALISTIC) -> TuningObjective:
    return TuningObjective(
        NEW,
        (SHORT, paths.turn(90.0, leg=150.0)),
        settings=SETTINGS,
        offsets=heading_offsets(offsets),
        require_arrival=False,
        robot_model=model,
        noise_replicates=m,
    )


def test_noise_replicates_differ_and_are_averaged() -> None:
    """Each of the M replicates of a (path, heading) draws other noise: their eq. 12 differ,
    and F is the mean of the per-run values of one simulate call with those noise ids."""
    obj = _objective(3, offsets=2)
    g = np.array([[1.51, 45.84]])
    e = obj.evaluate(g)
    assert e.runs == 2 * 2 * 3
    gains, path_index, start = obj._lanes(g)
    run = simulate(
        list(obj.paths),
        NEW,
        gains,
        settings=SETTINGS,
        start=start,
        path_index=path_index,
        robot_model=REALISTIC,
        noise_ids=obj.noise_ids(),
    ).run
    per_run = run.mean_cross_track.reshape(2, 2, 3)  # (path, heading, noise replicate)
    assert np.unique(per_run[0, 0]).size == 3  # the noise replicates differ
    assert e.spread[0, 0] > 0
    np.testing.assert_array_equal(e.F[0, 0], run.mean_cross_track.mean())
    np.testing.assert_array_equal(obj.noise_ids(), np.arange(12))


def test_noise_is_independent_of_the_swarm() -> None:
    """A gain vector's objectives do not depend on the other candidates of its batch (its runs'
    noise ids are (q·R + r)·M + m whatever its position)."""
    obj = _objective(2)
    g = np.array([[1.51, 45.84]])
    alone = obj.evaluate(g).F
    others = np.array([[0.5, 20.0], [3.0, 10.0], [1.51, 45.84]])
    in_swarm = obj.evaluate(others).F
    np.testing.assert_array_equal(in_swarm[2], alone[0])


def test_noise_seed_changes_the_noise_and_ideal_is_unchanged() -> None:
    g = np.array([[1.51, 45.84]])
    a = _objective(2).evaluate(g).F
    b = _objective(2, model=dataclasses.replace(REALISTIC, noise_seed=7)).evaluate(g).F
    assert not np.array_equal(a, b)
    # The default model is the ideal one: the objective is what it always was.
    plain = TuningObjective(NEW, (SHORT,), settings=SETTINGS, require_arrival=False)
    explicit = TuningObjective(
        NEW, (SHORT,), settings=SETTINGS, require_arrival=False, robot_model=IDEAL
    )
    ref = simulate(SHORT, NEW, g[0], settings=SETTINGS).run
    np.testing.assert_array_equal(plain.evaluate(g).F[0, 0], ref.mean_cross_track[0])
    np.testing.assert_array_equal(explicit.evaluate(g).F, plain.evaluate(g).F)


def test_objective_rejects_noise_replicates_without_noise() -> None:
    with pytest.raises(ValueError, match="needs a robot model with noise"):
        _objective(2, model=IDEAL)
    with pytest.raises(ValueError, match="noise_replicates must be a whole number >= 1"):
        _objective(0)


def _config(seed: int = 0) -> TuneConfig:
    return TuneConfig(
        controller="new",
        evaluations=60,
        n_particles=20,
        seed=seed,
        paths=(SHORT,),
        validation_replicates=2,
        require_arrival=False,
        robot_model=REALISTIC,
        noise_replicates=2,
    )


def test_same_seed_same_front() -> None:
    a, b = tune(_config()), tune(_config())
    np.testing.assert_array_equal(a.front_X, b.front_X)
    np.testing.assert_array_equal(a.front_F, b.front_F)
    assert a.summary(timings=False) == b.summary(timings=False)
    summary = a.summary(timings=False)
    assert summary["robot_model"]["name"] == "realistic"
    assert summary["noise_replicates"] == 2
    assert summary["runs_per_evaluation"] == 2
    assert "2 noise replicate(s), robot model realistic" in a.text()


def test_tuning_file_keys(tmp_path: Path) -> None:
    file = tmp_path / "t.toml"
    file.write_text('robot-model = "realistic"\nnoise-replicates = 3\nnoise-seed = 5\n')
    config = TuneConfig.from_toml(file)
    assert config.robot_model == dataclasses.replace(REALISTIC, noise_seed=5)
    assert config.noise_replicates == 3
    keys = TuneKeys.keys()
    assert "robot-model" in keys
    # An ideal tuning's record has no model keys: it is what it always was.
    assert "robot_model" not in TuneConfig().to_dict()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--noise-replicates", "3"], "--noise-replicates 3 needs a robot model with noise"),
        (["--noise-replicates", "0"], "argument --noise-replicates: must be >= 1, got 0"),
        (["--robot-model", "nope"], "argument --robot-model: invalid choice: 'nope'"),
        (["--noise-seed", "2"], "--noise-seed applies only to a robot model with noise"),
        (["--robot-model", "realistic", "--dt", "0.007"], "is not a whole multiple of dt"),
    ],
)
def test_bad_values_exit_2_with_one_line(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(["tune", *argv, "--out", str(tmp_path)])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert message in err
    assert "Traceback" not in err
    assert not any(tmp_path.iterdir())


def test_cli_realistic_json(tmp_path: Path) -> None:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            ["tune", "--controller", "new", "--robot-model", "realistic",
             "--noise-replicates", "2", "--evaluations", "40", "--particles", "20",
             "--leg", "150", "--validation-replicates", "2", "--json", "--no-log",
             "--out", str(tmp_path)]
        )  # fmt: skip
    assert code == 0
    record = json.loads(buf.getvalue())
    assert record["robot_model"]["name"] == "realistic"
    assert record["noise_replicates"] == 2
