"""Tests for `wpsim tune`, wpsim.tune.run and wpsim.tune.log: output, logs, determinism, errors."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from wpsim import paths
from wpsim.cli import main
from wpsim.controllers import get
from wpsim.sim import simulate
from wpsim.tune.log import read_tune_log
from wpsim.tune.run import TuneConfig, compare_fronts, remeasure_front, seed_spread, tune
from wpsim.tune.select import select_a

SHORT = paths.turn(135.0, leg=100.0)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """``wpsim tune --controller new --evaluations 200`` on the default 3π/4 trajectory."""
    out = tmp_path_factory.mktemp("tune")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            ["tune", "--controller", "new", "--evaluations", "200", "--particles", "100",
             "--seed", "0", "--out", str(out)]
        )  # fmt: skip
    assert code == 0
    return buf.getvalue(), out


def test_cli_prints_front_and_point_a(cli_run: tuple[str, Path]) -> None:
    text, out = cli_run
    assert "tuned new (k1, k2) on turn-135" in text
    assert "200 evaluations = 2 iterations of 100" in text
    assert "Pareto front (" in text
    assert "point A (least mean square" in text
    assert "default gains (1.51, 45.84" in text
    summary = json.loads((out / "tune-new-smpso-seed0.json").read_text())
    assert summary["n_evaluations"] == 200
    a = summary["selected"]
    front = np.array(
        [[p["objectives"][k] for k in summary["objectives"]] for p in summary["front"]]
    )
    assert a["index"] == select_a(front)
    rows = [line.split() for line in text.splitlines()]
    a_rows = [r for r in rows if r[:1] == ["A"] and len(r) == 5]  # the front table's A row
    assert len(a_rows) == 1
    assert a_rows[0][1:3] == [f"{a['gains']['k1']:.4g}", f"{a['gains']['k2']:.4g}"]


def test_log_is_readable_and_holds_every_evaluation(cli_run: tuple[str, Path]) -> None:
    _, out = cli_run
    path = out / "tune-new-smpso-seed0.mcap"
    with open(path, "rb") as fh:  # the mcap package's own reader, through the summary
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        counts = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
        schemas = {s.encoding for s in summary.schemas.values()}
    assert counts["/tune/evaluation"] == 200
    assert counts["/tune/config"] == 1
    assert schemas == {"jsonschema"}
    log = read_tune_log(path)
    evals = log["/tune/evaluation"]
    assert [e["index"] for e in evals] == list(range(200))
    assert [e["iteration"] for e in evals] == [0] * 100 + [1] * 100
    front = log["/tune/front"]
    assert counts["/tune/front"] == len(front) >= 1
    assert sum(p["selected"] for p in front) == 1
    # every front point is one of the evaluations, with the same gains and objectives
    seen = {tuple(e["gains"]): e["objectives"] for e in evals}
    for p in front:
        assert seen[tuple(p["gains"])] == p["objectives"]
    # an evaluation's objectives are simulate()'s for its gains
    e = evals[17]
    run = simulate(paths.turn(135.0), get("new"), np.array(e["gains"])).run
    assert e["objectives"] == [run.mean_cross_track[0], run.mean_velocity_error[0]]
    assert not list(out.glob("*.partial"))


def _small(controller: str = "new", seed: int = 0, **kw: object) -> TuneConfig:
    return TuneConfig(
        controller=controller,
        evaluations=60,
        n_particles=30,
        seed=seed,
        paths=(SHORT,),
        validation_replicates=4,
        **kw,  # type: ignore[arg-type]
    )


def test_same_seed_same_front_bytes_and_log(tmp_path: Path) -> None:
    a, b = tune(_small()), tune(_small())
    assert a.front_X.tobytes() == b.front_X.tobytes()
    assert a.front_F.tobytes() == b.front_F.tobytes()
    assert a.pareto.history_F.tobytes() == b.pareto.history_F.tobytes()
    a.write(tmp_path / "a")
    b.write(tmp_path / "b")
    name = "tune-new-smpso-seed0.mcap"
    assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    c = tune(_small(seed=1))
    assert c.pareto.history_X.tobytes() != a.pareto.history_X.tobytes()


def test_test_split_and_seed_spread() -> None:
    rng = np.random.default_rng(3)
    spec = paths.RandomPolylineSpec(n_waypoints=(3, 4), segment_length=(80.0, 150.0))
    train = tuple(paths.random_polylines(2, rng, spec))
    test = tuple(paths.random_polylines(3, rng, spec))
    results = [
        tune(dataclasses.replace(_small(seed=s, replicates=2), paths=train, test_paths=test))
        for s in (0, 1)
    ]
    for r in results:
        assert r.test is not None
        assert r.reference_test is not None
        assert r.test.runs == 3 * 4
        assert r.validation.runs == 2 * 4
        np.testing.assert_array_equal(r.test.gains, r.a_gains)
        assert r.evaluations.runs == 2 * 2
    spread = seed_spread(results)
    k1 = spread["gains"]["k1"]
    assert k1["values"] == [float(r.a_gains[0]) for r in results]
    assert k1["min"] <= k1["mean"] <= k1["max"]


def test_compare_fronts_on_hand_results() -> None:
    new, std = tune(_small("new")), tune(_small("standard"))
    cmp = compare_fronts(new, std)
    assert cmp.names == ("new", "standard")
    both = np.concatenate([new.front_F, std.front_F])
    np.testing.assert_array_equal(cmp.scale, both.max(axis=0))
    d_new = np.hypot(*new.front_F.T)
    d_std = np.hypot(*std.front_F.T)
    assert cmp.distance_min.tolist() == [d_new.min(), d_std.min()]
    assert cmp.closer_than_any == bool(d_new.max() < d_std.min())
    assert cmp.hypervolume.min() >= 0.0
    assert cmp.hypervolume.max() <= 1.1 * 1.1
    assert cmp.hypervolume_minmax.max() <= 1.1 * 1.1
    # re-measured fronts: same gains, more start headings; the point A row agrees with the
    # run's own re-measurement of A (same replicates, same batch layout)
    again = remeasure_front(new)
    assert again.shape == new.front_F.shape
    np.testing.assert_array_equal(again[new.selected], new.validation.mean)
    cmp2 = compare_fronts(new, std, fronts=(again, remeasure_front(std)), label="re-measured")
    assert cmp2.label == "re-measured"


def test_cli_compare_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["tune", "--compare", "--evaluations", "40", "--particles", "20", "--leg", "100",
         "--validation-replicates", "2", "--json", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in record["runs"]] == ["new", "standard"]
    assert set(record["comparison"]["hypervolume"]) == {"new", "standard"}
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "tune-new-smpso-seed0.json",
        "tune-new-smpso-seed0.mcap",
        "tune-standard-smpso-seed0.json",
        "tune-standard-smpso-seed0.mcap",
    ]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--bounds", "0:50,5:1"], "--bounds: gain k2: low must be below high, got 5:1"),
        (["--bounds", "0:50"], "--bounds: controller 'new' has 2 gains"),
        (["--bounds", "0-50,0-50"], "argument --bounds: range 1 must be LO:HI"),
        (["--evaluations", "0"], "--evaluations must be >= 1, got 0"),
        (["--controller", "nope"], "unknown controller 'nope'"),
        (["--controller", "no.such.module:X"], "cannot import module 'no.such.module'"),
        (["--compare", "--controller", "new"], "--compare tunes the controllers"),
        (["--n-paths", "4"], "--n-paths only applies to --scenario random"),
        (["--leg", "100", "--scenario", "complex"], "--leg applies only to --scenario turn"),
        (["--path-seed", "3"], "--path-seed applies only to --scenario random or --test-paths"),
        (["--sweep", "no-such-sweep.toml"], "sweep file 'no-such-sweep.toml' does not exist"),
        (["--seeds", "a,b"], "argument --seeds"),
    ],
)
def test_bad_input_exits_2_with_one_line(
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
    assert not any(tmp_path.iterdir())  # nothing was run or written


def test_cli_random_split_and_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["tune", "--controller", "new", "--scenario", "random", "--n-paths", "2",
         "--test-paths", "2", "--n-waypoints", "3,4", "--segment-length", "80,150",
         "--seeds", "0,1", "--evaluations", "40", "--particles", "20",
         "--validation-replicates", "2", "--no-log", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "on random (2 sharp polylines, path seed 0)" in text
    assert text.count("A on the test set (") == 2
    assert "seeds 0, 1: point A (objectives re-measured)" in text
    assert not any(tmp_path.iterdir())  # --no-log


def test_cli_trains_on_a_sweep_files_paths(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = tmp_path / "two-turns.toml"
    sweep.write_text('scenarios = ["turn-135", "turn-90"]\nleg = 100\ncontrollers = ["new"]\n')
    code = main(
        ["tune", "--controller", "standard", "--sweep", str(sweep), "--evaluations", "40",
         "--particles", "20", "--validation-replicates", "2", "--json", "--no-log"]
    )  # fmt: skip
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    assert record["controller"] == "standard"
    assert record["scenario"] == "sweep two-turns (2 path(s))"
    assert record["n_paths"] == 2
    assert record["runs_per_evaluation"] == 2


def test_tuning_file_and_flags_over_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wpsim.commands import build_parser
    from wpsim.commands.tune import configs_from_args
    from wpsim.tune.config import TuneKeys

    file = tmp_path / "t.toml"
    file.write_text(
        'controller = "standard"\nevaluations = 40\nparticles = 20\nleg = 100\n'
        "validation-replicates = 2\nbounds = [[0, 10], [0, 10], [0, 10]]\n"
        f'out = "{tmp_path / "out"}"\n'
    )
    config = TuneConfig.from_toml(file)
    assert (config.controller, config.evaluations, config.n_particles) == ("standard", 40, 20)
    assert config.bounds == ((0.0, 10.0),) * 3
    assert config.paths[0].length == pytest.approx(200.0)
    assert config.out == str(tmp_path / "out")

    parser = build_parser()
    (from_cli,) = configs_from_args(parser.parse_args(["tune", str(file)]))
    assert from_cli.to_dict() == config.to_dict()  # polylines compare by their waypoints
    assert from_cli.out == config.out
    (over,) = configs_from_args(
        parser.parse_args(["tune", str(file), "--seed", "3", "--leg", "50"])
    )
    assert (over.seed, over.paths[0].length) == (3, pytest.approx(100.0))
    # a training set chosen by a flag replaces the file's
    wp = tmp_path / "p.csv"
    wp.write_text("x,y\n0,0\n300,0\n300,300\n")
    keys = TuneKeys.from_toml(file).merged(TuneKeys(waypoints=str(wp), leg=None))
    with pytest.raises(ValueError, match="--leg applies only to --scenario turn"):
        keys.config()  # the file's leg no longer applies
    assert main(["tune", str(file), "--no-log"]) == 0
    assert "tuned standard (k1, k2, k3) on turn-135" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("speed = 3\n", "unknown key 'speed'; the keys are: algorithm, allow-large"),
        ("evaluations = 0\n", "t.toml: evaluations must be >= 1, got 0"),
        ("particles = 0\n", "t.toml: key 'particles': must be >= 1, got 0"),
        ('bounds = "0:1"\ncontroller = "standard"\n', "t.toml: bounds: controller 'standard'"),
        ('scenario = "turn"\nsweep = "s.toml"\n', "at most one of the keys scenario, sweep"),
        ("allow-timeouts = 1\n", "key 'allow-timeouts': expected true or false"),
        ('controller = "new"\n', "--compare tunes the controllers new and standard; drop the key"),
    ],
)
def test_tuning_file_errors(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = tmp_path / "t.toml"
    file.write_text(text)
    extra = ["--compare"] if "compare" in message else []
    assert main(["tune", str(file), *extra, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert message in err, err
    assert not (tmp_path / "o").exists()


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_tuning_progress_counts_evaluations() -> None:
    from wpsim.progress import Progress

    stream = _Tty()
    progress = Progress(stream=stream, label="tune new", unit="evaluations", min_interval=0.0)
    tune(_small(), progress=progress)
    text = stream.getvalue()
    assert "30/60 evaluations" in text
    assert "60/60 evaluations" in text
    assert "re-measuring point A" in text
    assert text.endswith("\n")


def test_the_test_set_has_each_paths_own_time_limit() -> None:
    """Held-out paths longer than the training turn are measured with 3 L / v_r + 20 s each,
    as run and sweep do (issue 26: with the training turn's 50 s, one of these four timed
    out, so "arrived 75 %" described the limit, not the gains)."""
    from wpsim.tune.config import TuneKeys
    from wpsim.tune.objective import TuningObjective, heading_offsets

    config = TuneKeys(
        controller="new", test_paths=4, evaluations=20, particles=10, validation_replicates=2
    ).config()
    result = tune(config)
    assert result.settings.t_max == 50.0  # 2 x the 1000 mm turn / 40 mm/s
    assert result.reference_test is not None
    assert result.reference_test.arrived_fraction == 1.0
    assert max(p.length for p in config.test_paths) > 1000.0
    default = np.array([get("new").default_gains])
    at_training_limit = TuningObjective(
        get("new"),
        config.test_paths,
        config.robot,
        result.settings,
        heading_offsets(2),
        require_arrival=False,
    ).evaluate(default)
    assert at_training_limit.arrived_fraction[0] < 1.0  # what the old limit did


def test_tuning_file_names_carry_the_algorithm(tmp_path: Path) -> None:
    from wpsim.tune.run import default_stem, outputs

    base = TuneConfig(controller="new", out=str(tmp_path))
    assert default_stem("new", 0, "smpso") == "tune-new-smpso-seed0"
    smpso = outputs(base, "new")
    mopso = outputs(dataclasses.replace(base, algorithm="mopso"), "new")
    assert smpso[0].name == "tune-new-smpso-seed0.json"
    assert mopso[1].name == "tune-new-mopso-seed0.mcap"
    assert not set(smpso) & set(mopso)
