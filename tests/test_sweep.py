"""wpsim.sweep and ``wpsim sweep``: the configuration (TOML keys = flag names, flags override),
the runs it lists, the shipped sweep files, and the CLI's errors (one line, status 2)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from wpsim import controllers, paths
from wpsim.cli import main
from wpsim.commands.sweep import load_config
from wpsim.logs import open_log
from wpsim.progress import Progress
from wpsim.sweep import SweepConfig, batches, to_toml

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "data" / "sweeps"


def _error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> None:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err, err
    for n in needles:
        assert n in err, err


def test_paper_sweep_file() -> None:
    config = load_config(str(SWEEPS / "paper.toml"))
    assert config == SweepConfig.from_toml(SWEEPS / "paper.toml")
    runs = config.runs()
    assert config.output == str(Path("data", "runs", "paper.mcap"))
    assert sorted({r.scenario for r in runs}) == ["complex", "turn-135", "turn-45", "turn-90"]
    assert {r.controller for r in runs} == {"standard", "new"}
    # 4 trajectories x 2 controllers x 9 start headings (the nominal one and ±1e-12 … ±1e-9 rad)
    assert len(runs) == 72
    assert {r.gains for r in runs} == {(0.03, 7.13, 7.02), (1.51, 45.84)}
    for r in runs:
        want = {p.name: p for p in paths.paper_scenarios()}[r.scenario]
        assert np.array_equal(r.polyline.waypoints, want.waypoints)


def test_random_sharp_sweep_file() -> None:
    config = load_config(str(SWEEPS / "random-sharp.toml"))
    runs = config.runs()
    seeds = {r.seed for r in runs}
    assert len(seeds) >= 1000
    assert None not in seeds
    assert {r.controller for r in runs} == set(controllers.BUILTIN)
    assert {r.gain_set for r in runs} == {"default"}
    assert len(runs) == len(controllers.BUILTIN) * len(seeds)
    sharp = math.radians(120)
    for r in runs[:: 6 * 50]:
        assert (np.abs(r.polyline.turn_angles) >= sharp).all()


def test_flags_override_the_file(tmp_path: Path) -> None:
    config = load_config(
        str(SWEEPS / "random-sharp.toml"),
        ["--seeds", "5:8", "--controllers", "new", "--dt", "0.005,0.01", "--out", "x.mcap"],
    )
    assert tuple(config.seeds) == (5, 6, 7)
    assert config.controllers == ("new",)
    assert config.dts == (0.005, 0.01)
    assert config.output == "x.mcap"
    assert config.gain_sets("new") == (("default", (1.51, 45.84)),)  # from the file
    assert len(config.runs()) == 3 * 2


def test_toml_round_trip(tmp_path: Path) -> None:
    config = SweepConfig(
        name="rt",
        scenarios=("turn-30", "random"),
        seeds=(3, 9),
        controllers=("new",),
        gains=(("new", ((1.0, 2.0), (3.5, 4.0))),),
        dts=(0.02,),
        heading_offsets=(0.0, 1e-6),
        t_max=12.5,
        batch_size=7,
        trace=False,
        pose_rate=0.0,
        integrator="exact",
    )
    file = tmp_path / "rt.toml"
    file.write_text(config.to_toml())
    assert to_toml(config) == config.to_toml()
    assert SweepConfig.from_toml(file) == config
    assert load_config(str(file)) == config


def test_runs_order_and_batches() -> None:
    config = SweepConfig(
        scenarios=("turn-45", "complex"),
        controllers=("standard", "new"),
        gains=(("new", ((1.0, 2.0), (3.0, 4.0))),),
        heading_offsets=(0.0, 0.1),
        batch_size=3,
    )
    runs = config.runs()
    assert [r.run for r in runs] == list(range(len(runs)))
    assert len(runs) == 2 * (1 + 2) * 2
    assert [(r.scenario, r.controller, r.gains, r.heading_offset) for r in runs[:4]] == [
        ("turn-45", "standard", (0.03, 7.13, 7.02), 0.0),
        ("turn-45", "standard", (0.03, 7.13, 7.02), 0.1),
        ("turn-45", "new", (1.0, 2.0), 0.0),
        ("turn-45", "new", (1.0, 2.0), 0.1),
    ]
    groups = batches(runs, 3)
    assert all(len(g) <= 3 and len({(r.controller, r.dt) for r in g}) == 1 for g in groups)
    assert sorted(r.run for g in groups for r in g) == list(range(len(runs)))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scenarios": ("turn-200",)}, "turn must be in"),
        ({"scenarios": ("circle",)}, "unknown scenario 'circle'"),
        ({"scenarios": ("random",)}, "needs seeds"),
        ({"seeds": (1,)}, "seeds apply only to the random scenario"),
        ({"controllers": ("nope",)}, "unknown controller 'nope'"),
        ({"gains": (("new", ((1.0,),)),)}, "takes 2 gains (k1, k2), got 1"),
        ({"gains": (("stanley", ((1.0, 2.0),)),)}, "not in controllers"),
        ({"dts": (0.0,)}, "dt must be"),
        ({"batch_size": 0}, "batch-size"),
        ({"pose_rate": -1.0}, "pose-rate"),
        ({"waypoints": ("/no/such.csv",)}, "does not exist"),
        ({"t_max": -1.0}, "t_max"),
    ],
)
def test_bad_configs_are_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        SweepConfig(**kwargs)


def test_sweep_cli_writes_a_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "mini.toml"
    toml.write_text('scenarios = ["turn-90"]\ncontrollers = "new"\nt-max = 8\n')
    capsys.readouterr()
    assert main(["sweep", str(toml), "--out", str(tmp_path / "mini.mcap")]) == 0
    captured = capsys.readouterr()
    assert captured.err == "", "no progress bar when stderr is not a terminal"
    assert "wrote " in captured.out
    assert "1 runs" in captured.out
    log = open_log(tmp_path / "mini.mcap")
    assert log.n_complete == 1
    assert log.runs["t_max"].item() == 8.0
    cmd = log.metadata["command_line"]
    assert cmd.startswith("wpsim sweep ")
    assert str(toml) in cmd
    assert "--out" in cmd
    assert "t-max = 8.0" in log.metadata["config_toml"]


def test_sweep_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad_key = tmp_path / "bad.toml"
    bad_key.write_text('scenarios = ["paper"]\nspeed = 3\n')
    _error(capsys, ["sweep", str(bad_key)], str(bad_key), "unknown key 'speed'")
    _error(capsys, ["sweep", str(tmp_path / "missing.toml")], "missing.toml", "does not exist")
    bad_value = tmp_path / "value.toml"
    bad_value.write_text("dt = -1\n")
    _error(capsys, ["sweep", str(bad_value)], "key 'dt'", "> 0")
    bad_type = tmp_path / "type.toml"
    bad_type.write_text("trace = 3\n")
    _error(capsys, ["sweep", str(bad_type)], "key 'trace'", "true or false")
    bad_gains = tmp_path / "gains.toml"
    bad_gains.write_text('controllers = ["new"]\n[gains]\nnew = [1.0]\n')
    _error(capsys, ["sweep", str(bad_gains)], "takes 2 gains")
    not_toml = tmp_path / "x.toml"
    not_toml.write_text("scenarios = [\n")
    _error(capsys, ["sweep", str(not_toml)], "not valid TOML")
    _error(
        capsys,
        ["sweep", "--scenarios", "paper", "--spec", "sharp"],
        "apply only to the random scenario",
    )
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--seeds", "9:3"])
    assert info.value.code == 2


def _summary(path: Path, controller: str, gains: dict[str, float]) -> str:
    """A tuning summary as `wpsim tune` writes it (the fields `wpsim sweep --tuned` reads)."""
    path.write_text(
        json.dumps(
            {
                "controller": controller,
                "gain_names": list(gains),
                "selected": {"index": 0, "gains": gains, "objectives": {}},
            }
        )
    )
    return str(path)


def test_tuned_gains_run_beside_the_defaults(tmp_path: Path) -> None:
    stanley = _summary(tmp_path / "s.json", "stanley", {"k_e": 2.0, "k_s": 3.0, "k_h": 4.0})
    config = load_config(
        None,
        ["--scenarios", "turn-135", "--controllers", "new,stanley", "--tuned", stanley],
    )
    assert config.gain_sets("stanley") == (("default", (1.0, 1.0, 3.0)), ("tuned", (2.0, 3.0, 4.0)))
    assert config.gain_sets("new") == (("default", (1.51, 45.84)),)
    assert [(r.controller, r.gain_set) for r in config.runs()] == [
        ("new", "default"),
        ("stanley", "default"),
        ("stanley", "tuned"),
    ]
    # listed gains are "custom" unless they are the defaults
    config = load_config(
        None, ["--scenarios", "turn-90", "--controllers", "new", "--gains", "new=1,2"]
    )
    assert config.gain_sets("new") == (("custom", (1.0, 2.0)),)
    config = load_config(
        None,
        [
            *("--scenarios", "turn-90", "--controllers", "new", "--gains", "new=1,2"),
            *("--gains", "new=1.51,45.84", "--gains", "new=3,4"),
        ],
    )
    assert [label for label, _ in config.gain_sets("new")] == ["custom 1", "default", "custom 2"]
    # --controllers narrows the file's tuning summaries too
    toml = tmp_path / "t.toml"
    toml.write_text(f'scenarios = ["turn-90"]\ncontrollers = "all"\ntuned = ["{stanley}"]\n')
    config = load_config(str(toml))
    assert config.controllers == tuple(controllers.available())
    assert [t.controller for t in config.tuned] == ["stanley"]
    config = load_config(str(toml), ["--controllers", "new"])
    assert config.tuned == ()


def test_tuned_summary_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    new = _summary(tmp_path / "n.json", "new", {"k1": 1.0, "k2": 2.0})
    two = _summary(tmp_path / "n2.json", "new", {"k1": 3.0, "k2": 4.0})
    short = _summary(tmp_path / "short.json", "new", {"k1": 1.0})
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    other = tmp_path / "other.json"
    other.write_text('{"controller": "new"}')
    base = ["sweep", "--scenarios", "turn-90", "--controllers", "new"]
    _error(capsys, [*base, "--tuned", str(tmp_path / "none.json")], "none.json", "does not exist")
    _error(capsys, [*base, "--tuned", str(junk)], "junk.json", "not a JSON tuning summary")
    _error(capsys, [*base, "--tuned", str(other)], "other.json", "selected.gains")
    _error(capsys, [*base, "--tuned", f"{new},{two}"], "two tuning summaries", "'new'")
    _error(capsys, [*base, "--tuned", short], "short.json", "takes 2 gains")
    _error(
        capsys,
        ["sweep", "--scenarios", "turn-90", "--controllers", "stanley", "--tuned", new],
        "n.json tunes controller 'new'",
        "not in controllers",
    )
    _error(capsys, [*base[:-1], "all,new"], "'all' stands alone")


def test_tuned_sweep_logs_the_gain_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """wpsim tune, then wpsim sweep --tuned with its summary: the log labels both gain sets."""
    args = ["--controller", "stanley", "--evaluations", "20", "--particles", "10"]
    assert main(["tune", *args, "--turn-deg", "135", "--out", str(tmp_path)]) == 0
    (summary,) = tmp_path.glob("tune-stanley*.json")
    tuned = tuple(json.loads(summary.read_text())["selected"]["gains"].values())
    out = tmp_path / "s.mcap"
    sweep = ["sweep", "--scenarios", "turn-135", "--controllers", "stanley", "--no-trace"]
    assert main([*sweep, "--tuned", str(summary), "--out", str(out)]) == 0
    capsys.readouterr()
    runs = open_log(out).runs
    assert runs["gain_set"].to_list() == ["default", "tuned"]
    assert tuple(runs["gains"][1]) == pytest.approx(tuned)
    assert str(summary) in open_log(out).metadata["config_toml"]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar() -> None:
    now = [0.0]
    stream = _Tty()
    p = Progress(10, stream=stream, min_interval=0.1, clock=lambda: now[0])
    assert p.enabled
    now[0] = 2.0
    p.update(5, 4_000_000, fraction=0.5)
    text = stream.getvalue()
    assert "5/10 runs" in text
    assert "2.00 M robot-steps/s" in text
    assert "ETA 0:00:02" in text
    now[0] = 2.05
    p.update(6, 5_000_000)  # throttled: not drawn
    assert "6/10" not in stream.getvalue()
    now[0] = 4.0
    p.update(10, 8_000_000)
    p.close()
    assert stream.getvalue().endswith("ETA 0:00:00\n")
    quiet = io.StringIO()
    q = Progress(10, stream=quiet)
    q.update(3, 100)
    q.close()
    assert not q.enabled
    assert quiet.getvalue() == ""


def test_keys_are_the_flags(tmp_path: Path) -> None:
    """Every flag of wpsim sweep but --force, --plan and --progress is a key, and nothing else
    is."""
    import argparse
    import dataclasses

    from wpsim.commands.sweep import add_arguments
    from wpsim.sweep import SweepKeys

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    dests = set(vars(parser.parse_args([]))) - {"config", "force", "plan", "progress"}
    assert dests == {f.name for f in dataclasses.fields(SweepKeys)}
    assert set(SweepKeys.keys()) == {d.replace("_", "-") for d in dests}
    for key in ("help", "no-trace", "force"):
        file = tmp_path / f"{key}.toml"
        file.write_text(f"{key} = true\n")
        with pytest.raises(ValueError, match=f"unknown key '{key}'; the keys are: allow-large"):
            SweepConfig.from_toml(file)


def test_a_file_completed_by_flags(tmp_path: Path) -> None:
    """The file and the flags are checked together: a file may leave the seeds to a flag,
    and a flag overrides the file's output."""
    file = tmp_path / "template.toml"
    file.write_text('scenarios = ["random"]\ncontrollers = "new"\nout = "in-file.mcap"\n')
    with pytest.raises(ValueError, match="needs seeds"):
        SweepConfig.from_toml(file)
    config = load_config(str(file), ["--seeds", "3,4"])
    assert tuple(config.seeds) == (3, 4)
    assert config.name == "template"
    assert config.output == "in-file.mcap"
    assert load_config(str(file), ["--seeds", "3", "--out", "flag.mcap"]).output == "flag.mcap"
    assert SweepConfig.from_mapping({"scenarios": "turn-45", "controllers": "new"}).name == "sweep"


def test_round_trip_of_every_field(tmp_path: Path) -> None:
    config = SweepConfig(
        name="all",
        scenarios=("random", "paper"),
        seeds=range(0, 10**12),
        controllers=("standard", "new"),
        gains=(("standard", ((0.1, 2.0, 3.0),)),),
        spec=paths.RandomPolylineSpec((3, 4), (100.0, 200.0), (130.0, 150.0)),
        spec_name="sharp (modified)",
        dts=(0.005, 0.01),
        zstd_level=3,
        out="x/y.mcap",
        allow_large=True,
    )
    text = config.to_toml()
    assert 'seeds = "0:1000000000000"' in text
    assert 'out = "x/y.mcap"' in text
    file = tmp_path / "all.toml"
    file.write_text(text)
    assert SweepConfig.from_toml(file) == config
    # the log records the sweep, not where it went, and no allow-large unless given
    small = SweepConfig(seeds=(), out="somewhere.mcap")
    from wpsim.sweep import provenance

    recorded = provenance(small)
    assert "out" not in recorded["config_toml"]
    assert "allow-large" not in recorded["config_toml"]
    assert json.loads(recorded["config_json"]) == SweepConfig().to_options()
    assert recorded["runs"] == str(len(small.runs()))


def test_leg_and_tolerance_are_list_axes(tmp_path: Path) -> None:
    """``leg`` and ``tolerance`` take one value (as before) or a list, like ``dt``: each turn is
    drawn once per leg (complex once), every run repeated at each tolerance, in that order."""
    file = tmp_path / "box.toml"
    file.write_text(
        'scenarios = ["paper", "turn-30"]\ncontrollers = "new"\nleg = [250, 500]\n'
        "tolerance = [5, 10]\nheading-offsets = [0, 1e-9]\n"
    )
    config = SweepConfig.from_toml(file)
    assert config.legs == (250.0, 500.0)
    assert config.tolerances == (5.0, 10.0)
    polys = config.polylines()
    assert [(s, p.name) for s, p, _ in polys] == [
        ("turn-45", "turn-45-leg250"),
        ("turn-90", "turn-90-leg250"),
        ("turn-135", "turn-135-leg250"),
        ("turn-45", "turn-45-leg500"),
        ("turn-90", "turn-90-leg500"),
        ("turn-135", "turn-135-leg500"),
        ("complex", "complex"),
        ("turn-30", "turn-30-leg250"),
        ("turn-30", "turn-30-leg500"),
    ]
    for scenario, p, _ in polys:
        if scenario != "complex":
            leg = float(p.name.rsplit("leg", 1)[1])
            np.testing.assert_array_equal(
                p.waypoints, paths.turn(float(scenario[5:]), leg=leg).waypoints
            )
    runs = config.runs()
    assert len(runs) == config.n_runs == config.n_paths * 2 * 2 == 9 * 4
    assert [(r.tolerance, r.heading_offset) for r in runs[:4]] == [
        (5.0, 0.0),
        (5.0, 1e-9),
        (10.0, 0.0),
        (10.0, 1e-9),
    ]
    groups = batches(runs, 1000)
    assert [len(g) for g in groups] == [18, 18]
    assert all(len({(r.controller, r.dt, r.tolerance) for r in g}) == 1 for g in groups)
    # round trip, lists written as lists
    text = config.to_toml()
    assert "leg = [250.0, 500.0]" in text
    assert "tolerance = [5.0, 10.0]" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert SweepConfig.from_toml(again) == config
    # flags take lists too
    flagged = load_config(str(file), ["--leg", "100", "--tolerance", "1,2,3"])
    assert (flagged.legs, flagged.tolerances) == ((100.0,), (1.0, 2.0, 3.0))
    assert flagged.settings(0.01, 2.0).tolerance == 2.0
    with pytest.raises(ValueError, match="3 tolerances: say which one"):
        flagged.settings(0.01)


def test_single_leg_and_tolerance_files_are_unchanged(tmp_path: Path) -> None:
    """A sweep with one leg and one tolerance lists the same runs, paths and path names as
    before the axes were lists, and records leg and tolerance as numbers."""
    config = load_config(str(SWEEPS / "paper.toml"))
    assert [p.name for _, p, _ in config.polylines()] == [p.name for p in paths.paper_scenarios()]
    assert {r.tolerance for r in config.runs()} == {10.0}
    opts = config.to_options()
    assert (opts["leg"], opts["tolerance"]) == (500.0, 10.0)
    file = tmp_path / "one.toml"
    file.write_text('scenarios = "turn-60"\ncontrollers = "new"\nleg = 300\ntolerance = 4\n')
    one = SweepConfig.from_toml(file)
    ((scenario, poly, _),) = one.polylines()
    assert (scenario, poly.name, one.tolerances) == ("turn-60", "turn-60", (4.0,))
    np.testing.assert_array_equal(poly.waypoints, paths.turn(60.0, leg=300.0).waypoints)


def test_the_paper_scenario_uses_the_leg() -> None:
    """``scenarios = ["paper"]`` draws its turns with the sweep's leg (the complex trajectory
    has none): the same paths as ``wpsim paper --leg`` (wpsim.paper.scenarios)."""
    from wpsim.paper import scenarios

    config = SweepConfig(legs=(250.0,), controllers=("new",))
    got = [(s, p.waypoints) for s, p, _ in config.polylines()]
    want = scenarios(250.0)
    assert [s for s, _ in got] == [p.name for p in want]
    for (_, wp), p in zip(got, want, strict=True):
        np.testing.assert_array_equal(wp, p.waypoints)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"legs": ()}, "leg must be one or more"),
        ({"legs": (100.0, -1.0)}, "leg must be one or more"),
        ({"legs": (100.0, 100.0)}, "listed twice"),
        ({"tolerances": ()}, "at least one waypoint tolerance"),
        ({"tolerances": (5.0, 5.0)}, "listed twice"),
        ({"tolerances": (5.0, 0.0)}, "tolerance"),
    ],
)
def test_bad_leg_and_tolerance_lists(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SweepConfig(**kwargs)


def test_a_sweep_over_legs_and_tolerances_logs_both(tmp_path: Path) -> None:
    """Each run's tolerance is in its log (RunInfo.tolerance) and its leg in its waypoints;
    a run equals the same run simulated alone."""
    from wpsim.sim import simulate

    config = SweepConfig(
        scenarios=("turn-90",),
        controllers=("new",),
        legs=(150.0, 300.0),
        tolerances=(2.0, 20.0),
        trace=False,
        pose_rate=0.0,
    )
    out = tmp_path / "box.mcap"
    from wpsim.sweep import run_sweep

    run_sweep(config, out)
    runs = open_log(out).runs.sort("run")
    specs = config.runs()
    assert runs["tolerance"].to_list() == [r.tolerance for r in specs]
    legs = [
        math.hypot(x[1] - x[0], y[1] - y[0])
        for x, y in zip(runs["waypoints_x"].to_list(), runs["waypoints_y"].to_list(), strict=True)
    ]
    assert legs == pytest.approx([150.0, 150.0, 300.0, 300.0])
    assert runs["path"].to_list() == ["turn-90-leg150"] * 2 + ["turn-90-leg300"] * 2
    for r, row in zip(specs, runs.iter_rows(named=True), strict=True):
        alone = simulate(
            [r.polyline],
            controllers.get("new"),
            np.array([r.gains]),
            settings=config.settings(r.dt, r.tolerance),
        ).run.row(0)
        assert row["mean_cross_track"] == alone["mean_cross_track"]
        assert row["steps"] == alone["steps"]


def test_the_cost_of_a_box_bounds_its_runs(tmp_path: Path) -> None:
    """The estimate counts every leg and tolerance: runs exactly, robot-steps as a bound."""
    from wpsim.sweep import run_sweep

    config = SweepConfig(
        scenarios=("paper",),
        controllers=("new",),
        legs=(100.0, 200.0),
        tolerances=(5.0, 20.0),
        t_max=120.0,
        trace=False,
        pose_rate=0.0,
    )
    cost = config.cost()
    assert cost.runs == config.n_runs == (3 * 2 + 1) * 2  # 3 turns x 2 legs + complex, x 2 d_T
    result = run_sweep(config, tmp_path / "box.mcap")
    assert result.runs == cost.runs
    assert result.robot_steps <= cost.robot_steps


def test_a_description_is_recorded_in_the_log(tmp_path: Path) -> None:
    """``description`` (key and flag) is recorded with the configuration, and only when given:
    the configuration a log records of a sweep without one is what it was before the key."""
    from wpsim.sweep import provenance

    file = tmp_path / "d.toml"
    file.write_text('scenarios = "turn-90"\ncontrollers = "new"\ndescription = "one turn"\n')
    config = SweepConfig.from_toml(file)
    assert config.description == "one turn"
    assert 'description = "one turn"' in provenance(config)["config_toml"]
    assert json.loads(provenance(config)["config_json"])["description"] == "one turn"
    again = tmp_path / "again.toml"
    again.write_text(config.to_toml())
    assert SweepConfig.from_toml(again) == config
    assert load_config(str(file), ["--description", "two"]).description == "two"
    plain = load_config(str(SWEEPS / "paper.toml"))
    assert plain.description == ""
    assert "description" not in provenance(plain)["config_toml"]


@pytest.mark.parametrize("common", [True, False])
def test_common_noise_pairs_the_controllers(tmp_path: Path, common: bool) -> None:
    """The sweep key ``common-noise``: under the realistic robot, eq. 8 compiled (``new``) and
    in numpy (``examples/my_batched.py``, the same numbers bit for bit under the same noise)
    give equal runs on every path with common random numbers, and not without them (each run
    then draws the noise of its own id)."""
    from wpsim.sweep import run_sweep

    config = SweepConfig(
        scenarios=("random",),
        seeds=range(3),
        controllers=("new", "examples.my_batched:CrossTrack"),
        robot_models=("realistic",),
        heading_offsets=(0.0, 1e-9),
        common_noise=common,
        trace=False,
        pose_rate=0.0,
    )
    out = tmp_path / "crn.mcap"
    run_sweep(config, out)
    runs = open_log(out).runs
    cols = ["path", "start_heading", "mean_cross_track", "mean_velocity_error", "steps"]
    a = runs.filter(runs["controller"] == "new").sort("path", "start_heading").select(cols)
    b = runs.filter(runs["controller"] == "new_batched").sort("path", "start_heading").select(cols)
    assert a.height == b.height == 6
    assert a.equals(b) is common
