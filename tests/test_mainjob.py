"""The main job (wpsim.mainjob, ``wpsim reproduce``): data/main.toml is valid and every step's
arguments parse with wpsim's own parser; the reader's one-line errors; the runner's order,
logs, failure handling and exit statuses."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from wpsim.cli import main
from wpsim.commands import COMMANDS, parse_error
from wpsim.commands.reproduce import load
from wpsim.mainjob import MainJob, Step, StepFailed, run
from wpsim.progress import Progress

ROOT = Path(__file__).resolve().parents[1]
MAIN = ROOT / "data" / "main.toml"


def _error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> None:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


def _outputs(step: Step) -> set[str]:
    """The files a sweep or tune step writes (by its --out), as the report's inputs name them."""
    out = step.option("--out")
    if step.subcommand == "sweep":
        return {str(out)}
    if step.subcommand == "tune" and "--compare-algorithms" in step.args:
        from wpsim.tune.compare import FILE_NAME

        return {f"{out}/{FILE_NAME}"}
    if step.subcommand == "tune":
        from wpsim.tune.mopso import DEFAULT_ALGORITHM
        from wpsim.tune.run import default_stem

        algorithm = step.option("--algorithm") or DEFAULT_ALGORITHM
        name = default_stem(
            str(step.option("--controller")), int(step.option("--seed") or 0), algorithm
        )
        stem = f"{out}/{name}"
        return {f"{stem}.mcap", f"{stem}.json"}
    return set()


def _needed(job: MainJob, step: Step) -> set[str]:
    """Every step that ``step`` waits for, directly or not."""
    seen: set[str] = set()
    todo = list(step.after)
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += job.step(name).after
    return seen


def test_the_main_job_file_is_valid_and_every_step_parses() -> None:
    job = load(str(MAIN), COMMANDS, parse_error)  # from_toml, then the real parser
    assert job == MainJob.from_toml(MAIN, commands=COMMANDS)
    assert {s.subcommand for s in job.steps} <= set(COMMANDS)
    for step in job.steps:
        assert parse_error([*step.args, *step.inputs]) is None, step.name
        assert step.command.startswith(f"wpsim {step.subcommand} ")
    # every log the report reads, and every tuning summary a sweep reads, is written by a step
    # that it waits for
    report = job.report
    assert report is not None
    assert report.name == "report"
    made = set().union(*(_outputs(job.step(n)) for n in _needed(job, report)))
    assert set(report.inputs) <= made, set(report.inputs) - made
    for step in job.steps:
        tuned = step.option("--tuned")
        if tuned:
            made = set().union(*(_outputs(job.step(n)) for n in _needed(job, step)))
            assert set(tuned.split(",")) <= made, step.name
    # the paper sweep is Table III's: the paper's file, nine start headings
    paper = job.step("paper sweep")
    assert paper.args[:2] == ("sweep", "data/sweeps/paper.toml")
    assert len(str(paper.option("--heading-offsets")).split(",")) == 9


def test_reproduce_dry_run_prints_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", str(MAIN), "--dry-run"]) == 0
    out = capsys.readouterr().out
    job = MainJob.from_toml(MAIN)
    for step in job.steps:
        assert f"[{step.name}]" in out
        assert f"  {step.command}\n" in out
    assert main(["reproduce", str(MAIN), "--dry-run", "--only", "report"]) == 0
    out = capsys.readouterr().out
    assert out.count("[") == 1
    assert "wpsim report --name paper data/runs/paper.mcap" in out


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _job(tmp_path: Path, body: str) -> Path:
    file = tmp_path / "main.toml"
    file.write_text(f'logs = "{tmp_path / "logs"}"\n' + body)
    return file


STEP = '[[step]]\nname = "{name}"\nargs = {args}\n'
QUICK = '["run", "--scenario", "turn", "--turn-deg", "45", "--t-max", "2"]'


@pytest.mark.parametrize(
    ("body", "needles"),
    [
        (STEP.format(name="a", args=QUICK) * 2, ["two steps are named 'a'"]),
        (
            STEP.format(name="a", args=QUICK) + 'after = ["b"]\n',
            ["step 'a': after: no step is named 'b'"],
        ),
        (
            STEP.format(name="a", args=QUICK)
            + 'after = ["b"]\n'
            + STEP.format(name="b", args=QUICK)
            + 'after = ["a"]\n',
            ["cycle", "a -> b -> a"],
        ),
        (STEP.format(name="a", args='["simulate"]'), ["unknown wpsim subcommand 'simulate'"]),
        (STEP.format(name="a", args=QUICK) + "speed = 3\n", ["step 'a'", "unknown key 'speed'"]),
        ('[[step]]\nname = "a"\n', ["step 'a': needs args"]),
        (STEP.format(name="a", args='["run", "--dt", "0"]'), ["step 'a'", "argument --dt"]),
        ("", ["no steps"]),
        ("jobs = 3\n", ["unknown key 'jobs'"]),
    ],
)
def test_bad_main_job_files_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, needles: list[str]
) -> None:
    file = _job(tmp_path, body)
    _error(capsys, ["reproduce", str(file)], str(file), *needles)
    assert not (tmp_path / "logs").exists()  # nothing ran


def test_unknown_step_and_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = _job(tmp_path, STEP.format(name="a", args=QUICK))
    _error(capsys, ["reproduce", str(file), "--only", "b"], "no step is named 'b'", "a")
    _error(capsys, ["reproduce", str(tmp_path / "none.toml")], "does not exist")


def test_runner_respects_after_and_logs_every_step(tmp_path: Path) -> None:
    body = (
        STEP.format(name="first", args=QUICK)
        + STEP.format(name="second", args=QUICK)
        + 'after = ["first"]\n'
        + STEP.format(name="other", args=QUICK)
    )
    job = MainJob.from_toml(_job(tmp_path, body))
    out = io.StringIO()
    bar = _Tty()
    progress = Progress(stream=bar, label="reproduce", unit="steps", min_interval=0.0)
    result = run(job, jobs=2, out=out, progress=progress, kernels=())
    assert "3/3 steps" in bar.getvalue()
    assert bar.getvalue().endswith("\n")
    by = {r.name: r for r in result.steps}
    assert set(by) == {"first", "second", "other"}
    assert by["second"].start >= by["first"].end  # waited for its after
    assert by["other"].start < by["first"].end  # ran beside "first" (2 jobs)
    for r in result.steps:
        assert r.returncode == 0
        log = Path(r.log).read_text()
        assert log.startswith("$ wpsim run --scenario turn")
        assert "arrived" in log or "timed out" in log
    assert result.timings().endswith("(wall clock)")
    text = out.getvalue()
    assert "start: first: wpsim run" in text
    assert "done: second in " in text
    # one at a time: file order among the steps ready at the start ("first", "other"), then
    # "second", ready once "first" is done (Dask's priorities: a step ready earlier goes first)
    serial = run(job, jobs=1, out=io.StringIO(), kernels=())
    assert [r.name for r in serial.steps] == ["first", "other", "second"]
    assert serial.steps[2].start >= serial.steps[1].end  # one at a time


def test_a_failed_step_stops_the_others_and_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    long = '["tune", "--evaluations", "1000000", "--particles", "10", "--t-max", "5", "--no-log"]'
    body = (
        STEP.format(name="long", args=long)
        + STEP.format(name="bad", args='["run", "--waypoints", "no-such-file.csv"]')
        + STEP.format(name="never", args=QUICK)
        + 'after = ["bad"]\n'
    )
    file = _job(tmp_path, body)
    capsys.readouterr()
    # returning at all means the long tuning (10^6 evaluations) was stopped, not waited for
    assert main(["reproduce", str(file), "--jobs", "2"]) == 1
    out, err = capsys.readouterr()
    assert err.count("\n") == 1
    assert "step 'bad' failed (exit status 2)" in err
    assert "bad.log" in err
    assert "no-such-file.csv" in out  # the failed step's last lines
    assert not (tmp_path / "logs" / "never.log").exists()
    job = MainJob.from_toml(file)
    with pytest.raises(StepFailed, match="'bad' failed"):
        run(job, jobs=1, only=["bad"], out=io.StringIO(), kernels=())


def test_inputs_that_do_not_exist_are_left_out(tmp_path: Path) -> None:
    there = tmp_path / "there.mcap"
    there.write_bytes(b"")
    step = Step("report", ("report",), inputs=(str(there), str(tmp_path / "missing.mcap")))
    assert step.argv() == ("report", str(there))
    assert step.command.endswith("missing.mcap")
    job = MainJob((Step("report", ("report",), inputs=(str(tmp_path / "missing.mcap"),)),))
    with pytest.raises(StepFailed, match="none of its inputs exist"):
        run(job, jobs=1, out=io.StringIO(), kernels=())


def test_step_api() -> None:
    step = Step("s", ("sweep", "f.toml", "--out", "a.mcap", "--dt=0.01"), after=("x",))
    assert step.option("--out") == "a.mcap"
    assert step.option("--dt") == "0.01"
    assert step.option("--seed") is None
    assert step.command == "wpsim sweep f.toml --out a.mcap --dt=0.01"
    assert Step("tune rpp (peers)", ("tune",)).slug == "tune-rpp-peers"


def test_readme_lists_the_main_jobs_steps_in_the_files_order() -> None:
    """The README's table of the main job's steps names exactly data/main.toml's steps, in its
    order (the file is the one description; the README must not drift from it)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## What the main job does", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ")][1:]
    names = tuple(row.split("|")[1].strip() for row in rows)
    assert names == MainJob.from_toml(MAIN).names
