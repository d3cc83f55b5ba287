"""``wpsim run`` through :func:`wpsim.cli.main` in process, and once through the entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import wpsim.commands.run as run_cmd
from wpsim import paths
from wpsim.cli import main
from wpsim.controllers import CrossTrack, Standard
from wpsim.errors import Pose
from wpsim.metrics import METRIC_COLUMNS
from wpsim.sim import SimSettings, simulate

REPO = Path(__file__).resolve().parents[1]

REQUIRED = {
    "mean_cross_track": float,
    "mean_velocity_error": float,
    "max_cross_track": float,
    "rms_cross_track": float,
    "time_to_goal": float,
    "arrived": bool,
    "steps": int,
    "timed_out": bool,
    "saturated_fraction": float,
    "angular_effort": float,
}


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Exit status, stdout and stderr of ``wpsim *argv`` (argparse's exits included)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: --help and malformed flags
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def run_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    code, out, err = cli(["run", *argv, "--json"], capsys)
    assert code == 0, err
    assert err == ""
    return json.loads(out)


def metrics_of(record: dict) -> dict:
    return {k: record[k] for k in METRIC_COLUMNS}


def test_json_keys_and_types(capsys: pytest.CaptureFixture[str]) -> None:
    rec = run_json(["--scenario", "turn", "--turn-deg", "135", "--controller", "new"], capsys)
    for key, typ in REQUIRED.items():
        assert isinstance(rec[key], typ), (key, rec[key])
    assert set(METRIC_COLUMNS) <= set(rec)
    assert rec["arrived"] is True
    assert rec["timed_out"] is False
    assert rec["controller"] == "new"
    assert rec["gains"] == dict(
        zip(CrossTrack().gain_names, CrossTrack().default_gains, strict=True)
    )
    assert rec["settings"]["dt"] == 0.01
    assert rec["units"]["mean_cross_track"].startswith("mm")
    assert rec["units"]["mean_velocity_error"].startswith("mm/s")


def test_json_equals_simulate(capsys: pytest.CaptureFixture[str]) -> None:
    rec = run_json(["--scenario", "turn", "--turn-deg", "135", "--controller", "new"], capsys)
    expected = simulate(paths.turn(135.0), CrossTrack()).run.row(0)
    assert metrics_of(rec) == expected


def test_standard_by_name_and_by_import_path(capsys: pytest.CaptureFixture[str]) -> None:
    by_name = run_json(["--turn-deg", "90", "--controller", "standard"], capsys)
    by_path = run_json(
        ["--turn-deg", "90", "--controller", "wpsim.controllers.kanayama:Standard"], capsys
    )
    assert by_name["controller"] == by_path["controller"] == "standard"
    assert metrics_of(by_name) == metrics_of(by_path)
    assert metrics_of(by_name) == simulate(paths.turn(90.0), Standard()).run.row(0)


def test_gains_change_results(capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--turn-deg", "90", "--controller", "new"]
    default = run_json(base, capsys)
    same = run_json([*base, "--gains", "1.51,45.84"], capsys)
    other = run_json([*base, "--gains", "0.02,1.5"], capsys)
    assert metrics_of(same) == metrics_of(default)
    assert other["gains"] == {"k1": 0.02, "k2": 1.5}
    assert other["mean_cross_track"] != default["mean_cross_track"]
    expected = simulate(paths.turn(90.0), CrossTrack(), [0.02, 1.5]).run.row(0)
    assert metrics_of(other) == expected


def test_settings_reach_the_simulation(capsys: pytest.CaptureFixture[str]) -> None:
    flags = ["--dt", "0.005", "--tolerance", "5", "--integrator", "exact", "--t-max", "120"]
    rec = run_json(
        ["--turn-deg", "135", "--leg", "300", "--controller", "standard", *flags], capsys
    )
    settings = SimSettings(dt=0.005, tolerance=5.0, t_max=120.0, integrator="exact")
    expected = simulate(paths.turn(135.0, leg=300.0), Standard(), settings=settings).run.row(0)
    assert metrics_of(rec) == expected
    echoed = rec["settings"]
    assert (echoed["dt"], echoed["tolerance"], echoed["t_max"]) == (0.005, 5.0, 120.0)
    assert (echoed["integrator"], echoed["t_max_rule"]) == ("exact", "given")


def test_timeout_gives_null_time_to_goal(capsys: pytest.CaptureFixture[str]) -> None:
    rec = run_json(["--turn-deg", "45", "--t-max", "1"], capsys)
    assert rec["arrived"] is False
    assert rec["timed_out"] is True
    assert rec["time_to_goal"] is None
    assert rec["steps"] == 100  # first step with t_i >= t_max at dt = 0.01 s


def test_start_pose(capsys: pytest.CaptureFixture[str]) -> None:
    rec = run_json(["--turn-deg", "45", "--start=-20,15,0.3"], capsys)
    start = Pose(np.array([-20.0]), np.array([15.0]), np.array([0.3]))
    assert metrics_of(rec) == simulate(paths.turn(45.0), CrossTrack(), start=start).run.row(0)


def test_waypoints_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wp = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 300.0], [100.0, 350.0]])
    file = tmp_path / "path.csv"
    file.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in wp))
    rec = run_json(["--waypoints", str(file), "--controller", "standard"], capsys)
    expected = simulate(paths.Polyline(wp), Standard()).run.row(0)
    assert metrics_of(rec) == expected
    assert rec["path"]["name"] == str(file)
    assert rec["path"]["n_waypoints"] == 4
    assert rec["path"]["length"] == pytest.approx(400.0 + 300.0 + np.hypot(300.0, 50.0))


def test_random_scenario_is_seeded(capsys: pytest.CaptureFixture[str]) -> None:
    spec = ["--n-waypoints", "3,4", "--segment-length", "150,250", "--turn-range", "100,170"]
    a = run_json(["--scenario", "random", "--seed", "7", *spec], capsys)
    b = run_json(["--scenario", "random", "--seed", "7", *spec], capsys)
    c = run_json(["--scenario", "random", "--seed", "8", *spec], capsys)
    assert a == b
    assert a["path"] != c["path"]
    rng = np.random.default_rng(7)
    expected = paths.RandomPolylineSpec((3, 4), (150.0, 250.0), (100.0, 170.0))
    (poly,) = paths.random_polylines(1, rng, expected)
    assert a["path"]["length"] == poly.length
    assert metrics_of(a) == simulate(poly, CrossTrack()).run.row(0)


def test_table_output_has_units(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = cli(["run", "--scenario", "turn", "--turn-deg", "45"], capsys)
    assert code == 0, err
    lines = out.splitlines()
    for name, (_, unit) in METRIC_COLUMNS.items():
        row = next(line for line in lines if line.startswith(name + " "))
        if name == "waypoints_reached":  # "2 of 2", counted after the start
            unit = "waypoints after the start (waypoint 0 is where the robot starts)"
            assert " 2 of 2 " in row, row
        assert row.rstrip().endswith(unit), row
    assert "mm (eq. 12)" in out
    assert "mm/s (eq. 13)" in out
    assert "dt 0.01 s" in out
    assert "tolerance d_T 10 mm" in out


def test_help_states_units(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(["run", "--help"], capsys)
    assert code == 0
    text = " ".join(out.split())
    for phrase in ("time step, s", "d_T of eq. 11, mm", "time limit per run, s", "x mm, y mm"):
        assert phrase in text


def _csv(tmp_path: Path, name: str, text: str) -> str:
    file = tmp_path / name
    file.write_text(text)
    return str(file)


BAD_INPUTS = [
    # (id, argv builder, substring the message must contain)
    ("one waypoint", lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n0,0\n")], "at least 2"),
    ("no waypoint", lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n")], "got 0"),
    (
        "equal consecutive",
        lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n0,0\n5,5\n5,5\n")],
        "waypoints 1 and 2 are equal",
    ),
    (
        "nan coordinate",
        lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n0,0\n3,nan\n")],
        "waypoint 1 has a non-finite y",
    ),
    ("bad header", lambda d: ["--waypoints", _csv(d, "a.csv", "a,b\n0,0\n1,1\n")], "header"),
    ("short row", lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n0,0\n1\n")], "line 3"),
    ("word", lambda d: ["--waypoints", _csv(d, "a.csv", "x,y\n0,0\nfoo,1\n")], "line 3"),
    ("empty file", lambda d: ["--waypoints", _csv(d, "a.csv", "")], "empty file"),
    ("missing file", lambda d: ["--waypoints", str(d / "nope.csv")], "does not exist"),
    ("directory", lambda d: ["--waypoints", str(d)], "directory"),
    ("dt zero", lambda d: ["--dt", "0"], "--dt"),
    ("dt negative", lambda d: ["--dt", "-0.01"], "--dt"),
    ("dt nan", lambda d: ["--dt", "nan"], "--dt"),
    ("tolerance zero", lambda d: ["--tolerance", "0"], "--tolerance"),
    ("t_max negative", lambda d: ["--t-max", "-5"], "--t-max"),
    ("too many gains", lambda d: ["--gains", "1,2,3"], "k1, k2"),
    ("too few gains", lambda d: ["--controller", "standard", "--gains", "1,2"], "k1, k2, k3"),
    ("gain not a number", lambda d: ["--gains", "1,x"], "--gains"),
    ("unknown controller", lambda d: ["--controller", "nope"], "unknown controller 'nope'"),
    ("bad import path", lambda d: ["--controller", "no_such_module:X"], "no_such_module"),
    ("not a controller", lambda d: ["--controller", "os:path"], "Controller interface"),
    ("unknown scenario", lambda d: ["--scenario", "spiral"], "--scenario"),
    ("turn out of range", lambda d: ["--turn-deg", "180"], "turn angle"),
    ("flag for other scenario", lambda d: ["--scenario", "complex", "--leg", "300"], "--leg"),
    ("bad start", lambda d: ["--start", "1,2"], "--start"),
    ("bad integrator", lambda d: ["--integrator", "rk4"], "--integrator"),
    ("bad random spec", lambda d: ["--scenario", "random", "--n-waypoints", "1,3"], "n_waypoints"),
]


@pytest.mark.parametrize(
    ("make_argv", "needle"), [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS]
)
def test_bad_input_is_one_line_exit_2(
    make_argv: Callable[[Path], list[str]],
    needle: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_simulation(*args: object, **kw: object) -> None:
        raise AssertionError("the simulation started before the input was checked")

    monkeypatch.setattr(run_cmd, "simulate", no_simulation)
    code, out, err = cli(["run", *make_argv(tmp_path)], capsys)
    assert code == 2
    assert out == ""
    assert err.endswith("\n")
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    assert err.startswith("wpsim run: error: ")
    assert needle in err


def test_entry_point_subprocess() -> None:
    cmd = [sys.executable, "-m", "wpsim", "run", "--scenario", "turn", "--turn-deg", "45"]
    proc = subprocess.run(
        [*cmd, "--controller", "new", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert metrics_of(rec) == simulate(paths.turn(45.0), CrossTrack()).run.row(0)
