"""Developer sessions: ``nox -s tests``, ``properties``, ``lint``, ``bench``, ``bench_compare``,
``paper``, ``lock``, and the main job: ``reproduce`` and ``report`` (both call
``wpsim reproduce``, which reads the steps from ``data/main.toml``).

Every session that runs wpsim installs the pinned environment of :data:`LOCK` (exact versions
with hashes), then wpsim itself without dependencies (:func:`_install`); ``nox -s lock``
refreshes the lock from pyproject.toml, whose ranges ``pip install wpsim`` keeps using."""

from __future__ import annotations

import json
import os

import nox

nox.options.default_venv_backend = "venv"
nox.options.reuse_existing_virtualenvs = True

#: The pinned environment: every run-time and test dependency of wpsim (pyproject.toml's
#: dependencies and its ``test`` extra, and theirs), one exact version each with the hashes of
#: its files, resolved for CPython 3.11 on Linux x86-64 (CI's machine). ``nox -s lock`` writes it.
LOCK = "requirements/lock.txt"
#: The uv that compiles :data:`LOCK` (one version, so the lock does not change with uv's releases).
UV = "uv==0.13.15"


def _install(session: nox.Session, *, editable: bool = True) -> None:
    """Install :data:`LOCK` (pip checks every file's hash), then wpsim from this tree with
    ``--no-deps``; then ``pip check``, which fails when pyproject.toml asks for a package or a
    version the lock lacks (run ``nox -s lock`` then)."""
    session.install("--require-hashes", "-r", LOCK)
    session.install("--no-deps", *(["-e"] if editable else []), ".")
    problems = session.run("python", "-m", "pip", "check", silent=True, success_codes=[0, 1])
    if problems and "No broken requirements" not in problems:
        session.error(
            f"{LOCK} does not satisfy pyproject.toml ({problems.strip().splitlines()[0]}); "
            "refresh it with: nox -s lock"
        )


@nox.session
def lock(session: nox.Session) -> None:
    """Rewrite requirements/lock.txt from pyproject.toml (uv pip compile, hashes of every file).

    nox -s lock                            follow pyproject.toml: add or drop packages, keep
                                           every pin that still fits its range
    nox -s lock -- --upgrade               every package to the newest version its range allows
    nox -s lock -- --upgrade-package numpy one package (any argument goes to uv pip compile)

    Commit the new lock with the change that needed it; the sessions install from it.
    """
    session.install(UV)
    session.run(
        "uv",
        "pip",
        "compile",
        "pyproject.toml",
        "--extra",
        "test",
        "--generate-hashes",
        "--python-version",
        "3.11",
        "--python-platform",
        "linux",
        "--custom-compile-command",
        "nox -s lock",
        "--quiet",
        "-o",
        LOCK,
        *session.posargs,
    )


@nox.session
def tests(session: nox.Session) -> None:
    """Run the test suite; benchmarks run once each, untimed, to keep them correct."""
    _install(session)
    session.run(
        "pytest",
        "--benchmark-disable",
        "--hypothesis-profile=ci",
        *session.posargs,
        env={"MPLBACKEND": "Agg"},
    )


@nox.session
def fuzz(session: nox.Session) -> None:
    """Hostile log files, 10^4 seeded cases (tests/logs/test_fuzz.py; the test suite runs 300):
    truncations, bit flips, lying record lengths, duplicated and reordered records, foreign
    channels, damaged messages. Prints the count of each mutation and outcome.

    nox -s fuzz                       10 000 cases, seed 20261217
    nox -s fuzz -- 50000 7            50 000 cases, seed 7
    """
    _install(session)
    cases = session.posargs[0] if session.posargs else "10000"
    seed = session.posargs[1] if len(session.posargs) > 1 else "20261217"
    report = os.path.join(session.create_tmp(), "fuzz-report.json")
    session.run(
        "pytest",
        "tests/logs/test_fuzz.py",
        "-q",
        "-p",
        "no:cacheprovider",
        env={"WPSIM_FUZZ_CASES": cases, "WPSIM_FUZZ_SEED": seed, "WPSIM_FUZZ_REPORT": report},
        success_codes=[0, 1],
    )
    with open(report) as fh:
        summary = json.load(fh)
    session.log(json.dumps(summary, indent=2))
    if summary["failures"]:
        session.error(f"{len(summary['failures'])} hostile files were not refused cleanly")


@nox.session
def properties(session: nox.Session) -> None:
    """Every Hypothesis property (``pytest -m property``, tests/README.md lists them) on the
    randomized ``dev`` profile, with the example database in ``.hypothesis/examples`` (a failure
    found once is replayed first next time) and many examples per property; CI runs the same
    properties derandomized, 40 examples each (``ci``, tests/conftest.py).

    nox -s properties                         2000 examples per property
    nox -s properties -- 300                  300 examples per property
    nox -s properties -- 300 -k invariants    ...and any other argument goes to pytest
    """
    _install(session)
    args = list(session.posargs)
    examples = args.pop(0) if args and args[0].isdigit() else "2000"
    session.run(
        "pytest",
        "-m",
        "property",
        "--hypothesis-profile=dev",
        "--hypothesis-show-statistics",
        "-p",
        "no:cacheprovider",
        *args,
        env={"MPLBACKEND": "Agg", "WPSIM_HYPOTHESIS_EXAMPLES": examples},
    )


@nox.session
def lint(session: nox.Session) -> None:
    """Static checks with ruff."""
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


#: The committed benchmark history (see bench/results/README.md).
BENCH_RESULTS = "bench/results"


@nox.session
def bench(session: nox.Session) -> None:
    """Timed benchmarks of bench/ (pytest-benchmark); saves the run under bench/results/.

    nox -s bench                      run every benchmark, save the run, print its throughput
    nox -s bench -- --compare         ...and gate it against the last saved run of this machine:
                                      fail (not saved) on a regression larger than the noise
                                      that a second run of the regressed benchmarks confirms
    nox -s bench -- --compare=0003    ...against the history up to run 0003
    nox -s bench -- --gate-verbose    list the checks that are not gated, too
    nox -s bench -- --no-save         do not save
    nox -s bench -- --wall-time       time wall-clock seconds instead of CPU seconds
    nox -s bench -- -k simulator      any other argument goes to pytest: -k, -x, node ids,
                                      --benchmark-json=out.json (written, and the run recorded),
                                      --benchmark-min-rounds=N, ... (bench/track/plan.py says
                                      which pytest-benchmark options are refused, and why)
    WPSIM_BENCH_SLOWDOWN=1.3 nox -s bench -- --compare
                                      time with a clock running 1.3x fast, a deliberate 30 %
                                      slowdown that the gate must catch (never saved)

    Times are CPU seconds of the benchmarking process (time.process_time) unless --wall-time:
    on a shared machine they leave out the time other processes hold the CPU, so they move far
    less with the load; the single-threaded simulator's CPU and wall times agree on a quiet
    machine. Runs are only compared with runs timed by the same clock. The work is done by
    `python -m bench.track run` (bench/track/runner.py), which passes --benchmark-enable to
    pytest (pyproject.toml's addopts has --benchmark-disable, so that a bare pytest times
    nothing).
    """
    _install(session)
    session.run(
        "python",
        "-m",
        "bench.track",
        "run",
        f"--results={BENCH_RESULTS}",
        f"--tmp={session.create_tmp()}",
        "--",
        *session.posargs,
        env={"MPLBACKEND": "Agg"},
    )


@nox.session
def bench_compare(session: nox.Session) -> None:
    """Gate a saved run against the runs before it, without running anything.

    nox -s bench_compare                       the last saved run of the latest machine
    nox -s bench_compare -- 0004 --baseline 0002 -v
    """
    _install(session)
    session.run(
        "python", "-m", "bench.track", "compare", f"--results={BENCH_RESULTS}", *session.posargs
    )


@nox.session
def paper(session: nox.Session) -> None:
    """Table III at once: the paper's four trajectories, both controllers (`wpsim paper`)."""
    _install(session, editable=False)
    session.run("wpsim", "paper", *session.posargs)


#: The main job (its steps, their arguments and the report's inputs): wpsim.mainjob reads it.
MAIN_JOB = "data/main.toml"


def _performance_page(session: nox.Session) -> None:
    """The benchmark tooling's performance page (reports/performance/: its manifest, figures and
    page), which the report's performance section reads; the reproduce and report sessions run
    this first. It reads the committed history in bench/results/ and simulates nothing."""
    session.run("python", "-m", "bench.track", "page", env={"MPLBACKEND": "Agg"})


@nox.session
def report(session: nox.Session) -> None:
    """Build reports/paper/ (index.html, README.md, figures) from the logs in data/runs/ alone.

    nox -s report                                   the report step of data/main.toml (the logs
                                                    nox -s reproduce wrote)
    nox -s report -- --name mine a.mcap b.mcap      other logs, reports/mine/
    """
    _install(session, editable=False)
    _performance_page(session)
    args = list(session.posargs)
    if not args:
        session.run("wpsim", "reproduce", MAIN_JOB, "--only", "report", env={"MPLBACKEND": "Agg"})
        return
    if not any(a.endswith((".mcap", ".partial", ".json")) for a in args):
        session.error("name the logs to report on, or give no arguments for the main job's report")
    if "--name" not in args:
        args = ["--name", "paper", *args]
    session.run("wpsim", "report", *args, env={"MPLBACKEND": "Agg"})


@nox.session
def reproduce(session: nox.Session) -> None:
    """The main job: the paper's sweeps and tunings, then the report (reports/paper/).

    Runs `wpsim reproduce data/main.toml`: every step of the main job, the independent ones
    side by side (one per core), each one's output in data/runs/logs/, and prints how long each
    step took. Arguments go to wpsim reproduce (--jobs N, --only STEP,..., --dry-run).
    """
    _install(session, editable=False)
    _performance_page(session)
    session.run("wpsim", "reproduce", MAIN_JOB, *session.posargs, env={"MPLBACKEND": "Agg"})
