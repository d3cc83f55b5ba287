"""A newcomer's first hour (issue 26): the README's "Using it" commands, run in a directory
outside the checkout at small sizes, exit 0 and print no placeholder, and the report they make
prints only commands that run from there; a catalogue of user mistakes each gets one line on
stderr and exit status 2.

Commands run in-process (:func:`wpsim.cli.main`): the built-in controllers share one compiled
kernel per robot model, so after the first call a command costs what its simulation does.
"""

from __future__ import annotations

import glob
import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

from wpsim.cli import main
from wpsim.commands import parse_error
from wpsim.logs import doctor

ROOT = Path(__file__).resolve().parents[1]

#: What a command's output or a report must never hold: a template's field, a stand-in for a
#: name, the words that stood for a command wpsim could not name.
PLACEHOLDERS = (
    re.compile(r"\{[a-z_]+\}"),
    re.compile(r"\bNAME\b"),
    re.compile(r"the main job \("),
    re.compile(r"of a wpsim checkout"),
    re.compile(r"<(?:name|controller|c|out|step|stem|seed)>"),
    re.compile(r"\bTODO\b"),
)

#: Flags laid over each README command (argparse: the last value wins) to keep it small, by
#: its first two words; reproduce only prints its steps (it would run the whole main job).
SMALL: dict[tuple[str, str], list[str]] = {
    ("wpsim", "paper"): ["--dt", "0.01", "--perturbations", "0"],
    ("wpsim", "sweep"): ["--seeds", "0:2", "--controllers", "new,pure_pursuit"],
    ("wpsim", "tune"): ["--evaluations", "200", "--particles", "20", "--validation-replicates=2"],
    ("wpsim", "reproduce"): [str(ROOT / "data" / "main.toml"), "--dry-run"],
    # the suite of tests/test_evaluate.py (20 runs per controller), not v1's 664 x 7 controllers
    ("wpsim", "evaluate"): ["--suite", str(ROOT / "tests" / "suites" / "tiny.toml")],
}


def readme_commands() -> list[str]:
    """The commands of the README's "Using it" section (its first ``sh`` block), comments cut."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Using it", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line.split("  #", 1)[0].strip() for line in block.splitlines() if line.strip()]


def _placeholders(text: str) -> list[str]:
    return [m.group(0) for p in PLACEHOLDERS for m in p.finditer(text)]


def _run(argv: list[str]) -> int:
    """``wpsim *argv`` in-process; its exit status (argparse's SystemExit too)."""
    try:
        return int(main(argv))
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.fixture(scope="module")
def newcomer_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory outside the checkout with what a newcomer brings: the sweep files copied
    from a clone and a waypoint file of their own, in metres."""
    d = tmp_path_factory.mktemp("newcomer")
    shutil.copytree(ROOT / "data" / "sweeps", d / "data" / "sweeps")
    (d / "my_path.csv").write_text("x,y,theta\n0,0,0\n0.5,0,0\n0.5,0.4,1.57\n", encoding="utf-8")
    return d


def test_readme_commands_run_outside_the_checkout(
    newcomer_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(newcomer_dir)
    assert not (newcomer_dir / "data" / "main.toml").exists()  # not a checkout
    commands = readme_commands()
    assert len(commands) >= 10
    for command in commands:
        words = shlex.split(command)
        small = SMALL.get((words[0], words[1]), [])
        if words[:3] == ["python", "-m", "wpsim.logs.doctor"]:
            argv = words[3:]
            status = doctor.main([f for a in argv for f in sorted(glob.glob(a)) or [a]])
        else:
            assert words[0] == "wpsim", command
            argv = [f for a in words[1:] for f in (sorted(glob.glob(a)) if "*" in a else [a])]
            status = _run([*argv, *small])
        out = capsys.readouterr()
        assert status == 0, f"{command}: exit {status}\n{out.err}"
        assert _placeholders(out.out + out.err) == [], command
    assert (newcomer_dir / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs = newcomer_dir / "data" / "runs"
    assert (runs / "tune-new-smpso-seed0.json").is_file()  # --seed 0: SMPSO
    assert (runs / "tune-new-mopso-seed0.json").is_file()  # --preset paper: MOPSO, not the same
    _check_report(newcomer_dir / "reports" / "mine", newcomer_dir)


def _check_report(folder: Path, here: Path) -> None:
    """The report stands alone: no placeholder, a summary at the top, and every command in
    it one that parses, whose sweep file (if any) is there from where it was built."""
    md = (folder / "README.md").read_text(encoding="utf-8")
    html = (folder / "index.html").read_text(encoding="utf-8")
    assert _placeholders(md) == []
    assert _placeholders(re.sub(r"<[^>]+>", " ", html)) == []
    head = md.split("Contents:", 1)[0]
    assert "**At a glance:**" in head
    assert "the lowest eq. 12" in head  # the best controller, with its interval
    assert "Not in these inputs" in head  # and what is missing, as one list
    assert "Performance of wpsim itself" not in md  # not this checkout's data
    commands = re.findall(r"```sh\n(.*?)\n```", md, flags=re.S)
    commands += re.findall(r"`(wpsim [^`]+)`", md)
    assert commands
    for block in commands:
        for command in block.split(" && "):
            words = shlex.split(command)
            if words[0] != "wpsim":
                continue
            assert parse_error(words[1:]) is None, command
            if words[1] == "sweep" and words[2].endswith(".toml"):
                assert (here / words[2]).is_file(), command


def test_the_report_ranks_no_metric_that_is_constant_by_construction(
    newcomer_dir: Path,
) -> None:
    """Pure pursuit drives at v_r: its eq. 13 is 0 in every run, marked, never the lowest."""
    md = (newcomer_dir / "reports" / "mine" / "README.md").read_text(encoding="utf-8")
    assert "0.00 (constant)" in md
    assert "pure\\_pursuit (default)'s eq. 13 is 0.00 in every run" in md
    assert not re.search(r"eq\. 13 pure\\_pursuit", md)


# --------------------------------------------------------------------------- mistakes

_BAD_LAW = """
import math
from dataclasses import dataclass


def heading_law(err, ref, gains, memory):
    e = math.atan2(err.sin_theta_e, err.cos_theta_e)
    return ref.v_ref * max(math.cos(e), 0.0), gains[0] * e - gains[1] * err.crosstrack


@dataclass(frozen=True)
class Heading2:
    name: str = "heading2"
    gain_names: tuple = ("k_theta", "k_t")
    default_gains: tuple = (2.0, 0.01)
    gain_bounds: tuple = ((0.0, 20.0), (0.0, 1.0))
    memory_size: int = 0
    law = staticmethod(heading_law)
"""


@pytest.fixture(scope="module")
def mistakes_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The files the mistakes are made with."""
    d = tmp_path_factory.mktemp("mistakes")
    (d / "metres.csv").write_text("x,y\n0,0\n0.5,0\n0.5,0.4\n", encoding="utf-8")
    (d / "header.csv").write_text("a,b\n0,0\n100,0\n", encoding="utf-8")
    (d / "newcomer_badlaw.py").write_text(_BAD_LAW, encoding="utf-8")
    (d / "negative.toml").write_text("wheel-track = -5\n", encoding="utf-8")
    (d / "typo.toml").write_text("wheel-trak = 100\n", encoding="utf-8")
    (d / "slow.toml").write_text("wheel-speed-max = 1\n", encoding="utf-8")
    (d / "speed.toml").write_text('scenarios = ["paper"]\nspeed = 3\n', encoding="utf-8")
    (d / "existing.mcap").write_bytes(b"an earlier log")
    (d / "tunes").mkdir()
    (d / "tunes" / "tune-new-smpso-seed0.json").write_text("{}", encoding="utf-8")
    summary = {"controller": "new", "front": [], "selected": {"gains": {"k1": 1, "k2": 2}}}
    (d / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    (d / "shards").mkdir()
    return d


#: (arguments of ``wpsim``, or of ``python -m wpsim.logs.doctor`` after "doctor"; what the one
#: line says). Every mistake of issue 26 is here, and more.
MISTAKES: list[tuple[list[str], str]] = [
    # issue 26's own
    (["run", "--controller", "newcomer_badlaw:Heading2"], "err.crosstrack, which does not exist"),
    (["run", "--waypoints", "metres.csv"], "every waypoint lies within the tolerance"),
    (["run", "--dt", "5"], "the robot moves up to 400 mm between two updates"),
    (["run", "--robot", "tb3"], "unknown robot 'tb3'"),
    (["tune", "--seeds", "0-4"], "write 0:5 for the seeds 0 to 4"),
    (["sweep", "--scenarios", "random", "--seeds", "0-5"], "write 0:6 for the seeds 0 to 5"),
    (["sweep", "--scenarios", "turn-90", "--out", "existing.mcap"], "give --force"),
    (["tune", "--controller", "new", "--evaluations", "20", "--out", "tunes"], "give --force"),
    (["sweep", "--scenarios", "random", "--seeds", "-3:2"], "seeds must be >= 0"),
    (["aggregate", "summary.json"], "is a tuning log (wpsim tune)"),
    (["reproduce", "--workers", "2"], "unrecognized arguments: --workers"),
    (["report", "--quiet", "existing.mcap"], "unrecognized arguments: --quiet"),
    (["doctor", "missing.mcap"], "missing.mcap: no such file"),
    (["doctor", "shards"], "is a directory"),
    # the robot
    (["run", "--robot", "negative.toml"], "wheel-track must be > 0 mm"),
    (["run", "--robot", "typo.toml"], "unknown key 'wheel-trak'"),
    (["run", "--robot", "slow.toml"], "asks of each wheel"),
    (["run", "--robot", "paper,v-ref=500"], "must lie within v-min ... v-max"),
    (["run", "--robot", "missing.toml"], "robot file 'missing.toml' does not exist"),
    (["sweep", "--scenarios", "turn-90", "--robot", "paper,vref=3"], "unknown key 'vref'"),
    # paths and units
    (["run", "--units", "m"], "--units applies only to --waypoints"),
    (["run", "--waypoints", "header.csv"], "naming the columns x and y"),
    (["run", "--waypoints", "nope.csv"], "does not exist"),
    (["run", "--waypoints", "shards"], "is a directory"),
    (["sweep", "--waypoints", "metres.csv"], "every waypoint lies within the tolerance"),
    (["tune", "--waypoints", "metres.csv"], "every waypoint lies within the tolerance"),
    (["run", "--scenario", "complex", "--turn-deg", "90"], "applies only to --scenario turn"),
    # flags of run and paper
    (["run", "--plot", "run.pdf"], "ending in .png or .svg"),
    (["run", "--plot", "nodir/run.png"], "'nodir' of 'nodir/run.png' does not exist"),
    (["run", "--gains", "1"], "takes 2 gains"),
    (["run", "--controller", "nosuch"], "nosuch"),
    (["run", "--tolerance", "0"], "must be a finite number > 0"),
    (["run", "--t-max", "-1"], "must be a finite number > 0"),
    (["run", "--integrator", "rk4"], "invalid choice: 'rk4'"),
    (["run", "--robot-model", "fancy"], "invalid choice: 'fancy'"),
    (["run", "--robot-model", "realistic", "--latency", "0.05"], "not a whole number"),
    (["run", "--start", "1,2"], "expected 3 comma-separated numbers"),
    (["paper", "--perturbations", "-1"], "must be >= 0"),
    # sweeps
    (["sweep", "speed.toml"], "unknown key 'speed'"),
    (["sweep", "missing.toml"], "does not exist"),
    (["sweep", "--controllers", "nosuch"], "nosuch"),
    (["sweep", "--scenarios", "turn-200"], "[0, 180)"),
    (["sweep", "--scenarios", "turn-90", "--robot-models", "fancy"], "unknown robot model"),
    (["sweep", "--scenarios", "turn-90", "--dt", "5"], "too long for the tolerance"),
    # tunings
    (["tune", "--bounds", "0:1"], "controller 'new' has 2 gains"),
    (["tune", "--evaluations", "0", "--no-log"], "--evaluations must be >= 1"),
    (["tune", "--noise-seed", "3"], "applies only to a robot model with noise"),
    # reading logs
    (["aggregate", "missing.mcap"], "does not exist"),
    (["report", "--name", "a/b", "existing.mcap"], "plain folder name"),
    (["report", "header.csv"], "header.csv"),
    (["runn"], "invalid choice: 'runn'"),
]


def test_the_catalogue_is_large_enough() -> None:
    assert len(MISTAKES) >= 40


@pytest.mark.parametrize(("argv", "says"), MISTAKES, ids=[" ".join(a) for a, _ in MISTAKES])
def test_a_mistake_is_one_line_and_exit_2(
    argv: list[str],
    says: str,
    mistakes_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(mistakes_dir)
    monkeypatch.syspath_prepend(str(mistakes_dir))
    capsys.readouterr()
    status = doctor.main(argv[1:]) if argv[0] == "doctor" else _run(argv)
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert status == 2, out.err
    assert len(lines) == 1, out.err
    assert says in lines[0]
    assert "Traceback" not in out.err + out.out


def test_a_law_that_does_not_compile_names_the_fields(
    mistakes_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With --progress the first use is announced, then the one line lists err's and ref's
    fields and suggests the nearest name."""
    monkeypatch.chdir(mistakes_dir)
    monkeypatch.syspath_prepend(str(mistakes_dir))
    capsys.readouterr()
    assert _run(["run", "--controller", "newcomer_badlaw:Heading2", "--progress"]) == 2
    first, error = capsys.readouterr().err.strip().splitlines()
    assert re.fullmatch(r"wpsim run: compiling heading_law \(first use, about \d+ s\)", first)
    line = next(i for i, t in enumerate(_BAD_LAW.splitlines(), 1) if "err.crosstrack" in t)
    assert f"(newcomer_badlaw.py, line {line})" in error
    assert "did you mean cross_track?" in error
    assert "err has x_e, y_e, cos_theta_e" in error
    assert "ref has waypoint_x" in error


def test_doctor_helps_and_explains(
    mistakes_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert doctor.main(["--help"]) == 0
    assert "usage: python -m wpsim.logs.doctor" in capsys.readouterr().out
    log = tmp_path / "turn.mcap"
    assert _run(["sweep", "--scenarios", "turn-90", "--controllers", "new", "--out", str(log)]) == 0
    tune = tmp_path / "tunes"
    argv = ["tune", "--evaluations", "20", "--particles", "10", "--validation-replicates", "2"]
    assert _run([*argv, "--out", str(tune)]) == 0
    capsys.readouterr()
    assert doctor.main([str(log), *map(str, tune.glob("*.mcap"))]) == 0  # wpsim's own: pass
    assert capsys.readouterr().out.count("OK ") == 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:5000])
    assert doctor.main([str(cut)]) == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert re.search(r"reading stopped at byte \d+: \S", first)  # a reason after the colon


def test_csv_with_a_byte_order_mark_and_a_heading_column_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("excel.csv").write_text("x_m,y_m,theta\n0,0,0\n0.5,0,0\n0.5,0.4,1.57\n", "utf-8-sig")
    assert _run(["run", "--waypoints", "excel.csv", "--json"]) == 0
    out = capsys.readouterr()
    assert "ignored the column(s) 'theta'" in out.err
    record = json.loads(out.out)
    assert record["arrived"]
    assert record["path"]["length"] == pytest.approx(900.0)  # 0.5 m + 0.4 m, in mm


def test_the_papers_gains_on_another_robot_warn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Default gains are the paper robot's (mm): on a TurtleBot a command says so, and how to
    tune them; with gains of one's own, or on the paper's robot, nothing is said."""
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert _run(["run", "--robot", "turtlebot3", "--json"]) == 0
    (warning,) = capsys.readouterr().err.strip().splitlines()
    assert warning.startswith("wpsim run: warning: the default gains of new are tuned for")
    assert "wpsim tune --robot turtlebot3 --controller new" in warning
    assert _run(["run", "--robot", "turtlebot3", "--gains", "0.0076,0.17", "--json"]) == 0
    assert _run(["run", "--json"]) == 0
    assert capsys.readouterr().err == ""
    sweep = ["sweep", "--scenarios", "turn-90", "--robot", "turtlebot3", "--out", "tb.mcap"]
    assert _run(sweep) == 0
    assert "wpsim sweep: warning: the default gains of standard, new" in capsys.readouterr().err
