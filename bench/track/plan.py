"""What ``nox -s bench -- ARGS`` runs: the split of ARGS into the record step's options and
pytest's arguments, checked before any benchmark runs (:func:`plan_bench`).

ARGS mixes the bench session's own options (:data:`OWN_OPTIONS`) with any pytest and
pytest-benchmark argument. Each pytest-benchmark option either works or is refused with a
one-line :class:`PlanError`:

- ``--benchmark-json=PATH`` writes PATH (pytest-benchmark's full document) and the run is
  recorded from it; without it the session's own scratch file is used.
- ``--benchmark-timer=F`` times with F instead of the session's clock (the saved run names it,
  and runs are only compared on the same clock); refused with ``--wall-time`` or
  ``WPSIM_BENCH_SLOWDOWN``, which choose the clock themselves.
- ``--benchmark-disable`` (nothing is timed) and ``--benchmark-skip`` (no benchmark runs) are
  refused: they leave nothing to record.
- ``--benchmark-save``/``--benchmark-autosave`` also save into pytest-benchmark's storage
  (``--benchmark-storage``, default ``.benchmarks/``); refused when that storage is the
  history folder, which holds curated runs only.
- every other option (``--benchmark-columns``, ``--benchmark-min-rounds``,
  ``--benchmark-compare``, ``--benchmark-only`` again, ``-k``, ``-x``, node ids …) goes to
  pytest; later arguments win over the session's defaults. The options that shape a
  measurement go to the confirming rerun too (:meth:`BenchPlan.rerun_args`); the selection
  (``-k``, ``-m``, paths) and the outputs (``--benchmark-json``, ``--benchmark-save`` …) do not.
- options that run nothing (``--collect-only``, ``--fixtures``, ``--help`` …) run pytest and
  record nothing.

pytest refuses abbreviated long options, so the names here are the only spellings.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bench.track import clocks
from bench.track.gate import Gate

__all__ = ["OWN_OPTIONS", "BenchPlan", "PlanError", "addopts_from_env", "plan_bench"]


class PlanError(ValueError):
    """Arguments of ``nox -s bench`` that cannot work together; the message is one line."""


#: The bench session's own options (everything else goes to pytest), with their help.
OWN_OPTIONS = {
    "--compare": "--compare[=RUN]: gate against the saved runs (up to RUN)",
    "--no-save": "--no-save: do not save the run",
    "--machine": "--machine=NAME: the machine's name instead of its hardware key",
    "--floor": "--floor=PERCENT: the gate's smallest change flagged",
    "--min-seconds": "--min-seconds=S: the gate's shortest gated baseline minimum",
    "--min-rounds": "--min-rounds=N: the gate's fewest gated rounds",
    "--gate-verbose": "--gate-verbose: list the checks that are not gated too",
    "--wall-time": "--wall-time: time wall-clock seconds instead of CPU seconds",
}
_OWN_VALUED = ("--machine", "--floor", "--min-seconds", "--min-rounds")

#: pytest-benchmark 5's options that take a value ("1"), an optional one ("?") or several ("+").
_BENCHMARK_VALUED = {
    **dict.fromkeys(
        (
            "--benchmark-min-time",
            "--benchmark-max-time",
            "--benchmark-min-rounds",
            "--benchmark-precision",
            "--benchmark-confidence",
            "--benchmark-timer",
            "--benchmark-calibration-precision",
            "--benchmark-warmup-iterations",
            "--benchmark-save",
            "--benchmark-json",
            "--benchmark-cprofile",
            "--benchmark-cprofile-loops",
            "--benchmark-cprofile-top",
            "--benchmark-storage",
            "--benchmark-sort",
            "--benchmark-group-by",
            "--benchmark-columns",
            "--benchmark-name",
            "--benchmark-time-unit",
        ),
        "1",
    ),
    **dict.fromkeys(
        (
            "--benchmark-warmup",
            "--benchmark-compare",
            "--benchmark-cprofile-dump",
            "--benchmark-netrc",
            "--benchmark-histogram",
            "--benchmark-csv",
        ),
        "?",
    ),
    "--benchmark-compare-fail": "+",
}
#: pytest's own options (and hypothesis') that take a value.
_PYTEST_VALUED = {
    **dict.fromkeys(
        (
            "-k",
            "-m",
            "-p",
            "-o",
            "-c",
            "-W",
            "-r",
            "--maxfail",
            "--pdbcls",
            "--capture",
            "--lfnf",
            "--last-failed-no-failures",
            "--durations",
            "--durations-min",
            "--verbosity",
            "--report-chars",
            "--tb",
            "--show-capture",
            "--color",
            "--code-highlight",
            "--pastebin",
            "--junitxml",
            "--junit-xml",
            "--junitprefix",
            "--junit-prefix",
            "--pythonwarnings",
            "--max-warnings",
            "--ignore",
            "--ignore-glob",
            "--deselect",
            "--confcutdir",
            "--import-mode",
            "--doctest-report",
            "--doctest-glob",
            "--config-file",
            "--rootdir",
            "--basetemp",
            "--override-ini",
            "--assert",
            "--log-level",
            "--log-format",
            "--log-date-format",
            "--log-cli-level",
            "--log-cli-format",
            "--log-cli-date-format",
            "--log-file",
            "--log-file-mode",
            "--log-file-level",
            "--log-file-format",
            "--log-file-date-format",
            "--log-auto-indent",
            "--log-disable",
            "--hypothesis-profile",
            "--hypothesis-verbosity",
            "--hypothesis-seed",
        ),
        "1",
    ),
    "--cache-show": "?",
    "--debug": "?",
}
_VALUED = _BENCHMARK_VALUED | _PYTEST_VALUED
#: Options that choose which tests run: not passed to the rerun, which names its benchmarks.
_SELECTION = {
    "-k",
    "-m",
    "--deselect",
    "--ignore",
    "--ignore-glob",
    "--lf",
    "--last-failed",
    "--ff",
    "--failed-first",
    "--nf",
    "--new-first",
    "--sw",
    "--stepwise",
    "--sw-skip",
    "--stepwise-skip",
    "--sw-reset",
    "--stepwise-reset",
    "--lfnf",
    "--last-failed-no-failures",
    "--keepduplicates",
    "--keep-duplicates",
}
#: pytest-benchmark options that write or compare whole runs: not passed to the rerun.
_OUTPUT = {
    "--benchmark-json",
    "--benchmark-save",
    "--benchmark-autosave",
    "--benchmark-save-data",
    "--benchmark-compare",
    "--benchmark-compare-fail",
    "--benchmark-histogram",
    "--benchmark-csv",
    "--benchmark-cprofile-dump",
    "--benchmark-storage",
    "--benchmark-netrc",
}
#: Options with which pytest runs no test: pytest runs, nothing is recorded.
_NO_RUN = {
    "--collect-only",
    "--collectonly",
    "--co",
    "--fixtures",
    "--funcargs",
    "--fixtures-per-test",
    "--markers",
    "--setup-only",
    "--setuponly",
    "--setup-plan",
    "--setupplan",
    "--cache-show",
    "-h",
    "--help",
    "-V",
    "--version",
}
#: The session's defaults, before the user's arguments (a later option wins). The warning that
#: no benchmark ran is not an error (pytest runs with filterwarnings = error): pytest then exits
#: with "no tests ran" (-k matched nothing) or the record step says that no benchmark ran.
_DEFAULTS = (
    "--benchmark-enable",  # over --benchmark-disable in pyproject.toml (a bare pytest: untimed)
    "--benchmark-only",
    "--benchmark-columns=min,median,rounds",
    "-Wignore:Not saving anything:pytest_benchmark.logger.PytestBenchmarkWarning",
)


@dataclass(frozen=True, slots=True)
class _Option:
    """One option of the arguments: its name, its value (None for a flag) and its tokens."""

    name: str
    value: str | None
    tokens: tuple[str, ...]


def _tokens(args: Sequence[str]) -> tuple[list[_Option], list[str]]:
    """(options, positional arguments) of pytest arguments, as argparse would read them: a
    valued option takes ``=VALUE``, an attached short value (``-kEXPR``) or the next token; an
    optional value is the next token only if it does not start with "-"."""
    options: list[_Option] = []
    positional: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        i += 1
        if not a.startswith("-") or a == "-":
            positional.append(a)
            continue
        if a == "--":  # pytest reads what follows as paths
            positional += args[i:]
            break
        name, eq, value = a.partition("=")
        if not a.startswith("--") and len(a) > 2 and a[:2] in _VALUED:
            options.append(_Option(a[:2], a[2:], (a,)))
            continue
        arity = _VALUED.get(name)
        if eq or arity is None:
            options.append(_Option(name, value if eq else None, (a,)))
            continue
        taken: list[str] = []
        while i < len(args) and (arity == "1" or not args[i].startswith("-")):
            taken.append(args[i])
            i += 1
            if arity != "+":
                break
        if arity == "1" and not taken:
            raise PlanError(f"{name} needs a value")
        options.append(_Option(name, " ".join(taken) if taken else None, (a, *taken)))
    return options, positional


@dataclass(frozen=True, slots=True)
class _Own:
    """The session's own options, parsed."""

    compare: str | None = None
    no_save: bool = False
    machine: str | None = None
    gate: Gate = field(default_factory=Gate)
    verbose: bool = False
    wall: bool = False


def _number(name: str, value: str, kind: type) -> float:
    try:
        return kind(value)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise PlanError(f"{name} must be {what}, got {value!r}") from None


def _gate_of(values: Mapping[str, str]) -> Gate:
    """The gate of ``--floor`` (%), ``--min-seconds`` and ``--min-rounds``, defaults elsewhere."""
    d = Gate()
    floor = _number("--floor", values.get("--floor", str(100 * d.floor)), float)
    min_s = _number("--min-seconds", values.get("--min-seconds", str(d.min_seconds)), float)
    rounds = _number("--min-rounds", values.get("--min-rounds", str(d.min_rounds)), int)
    try:
        return Gate(min_seconds=min_s, min_rounds=int(rounds), floor=floor / 100)
    except ValueError as exc:
        raise PlanError(f"the gate's options: {exc}") from None


def _split_own(posargs: Sequence[str]) -> tuple[_Own, list[str]]:
    """The session's own options of ``posargs`` and the rest (pytest's), in order."""
    values: dict[str, str] = {}
    flags: set[str] = set()
    rest: list[str] = []
    args = list(posargs)
    while args:
        a = args.pop(0)
        name, eq, value = a.partition("=")
        if name not in OWN_OPTIONS:
            rest.append(a)
        elif name in _OWN_VALUED:
            if not eq:
                if not args or args[0].startswith("-"):
                    raise PlanError(f"{name} needs a value ({OWN_OPTIONS[name]})")
                value = args.pop(0)
            values[name] = value
        elif name == "--compare":
            values[name] = value or "last"
        elif eq:
            raise PlanError(f"{name} takes no value, got {a!r}")
        else:
            flags.add(name)
    if "--machine" in values and not values["--machine"].strip():
        raise PlanError("--machine needs a name")
    own = _Own(
        compare=values.get("--compare"),
        no_save="--no-save" in flags,
        machine=values.get("--machine"),
        gate=_gate_of(values),
        verbose="--gate-verbose" in flags,
        wall="--wall-time" in flags,
    )
    return own, rest


@dataclass(frozen=True, slots=True)
class BenchPlan:
    """What ``nox -s bench`` runs, from :func:`plan_bench`.

    Attributes:
        pytest_args: the arguments of the first pass, ``python -m pytest <pytest_args>``.
        raw_json: the pytest-benchmark JSON that the first pass writes and the record step reads.
        user_json: whether ``raw_json`` is the user's own ``--benchmark-json``.
        user_args: the user's pytest arguments (noted in the saved run).
        timer: the ``--benchmark-timer`` of both passes.
        rerun_options: the user's options that the confirming rerun repeats.
        compare, no_save, machine, gate, verbose: the record step's options
            (:class:`bench.track.record.RecordOptions`).
        record: False when pytest runs no benchmark (``--collect-only`` …); ``note`` says why.
    """

    pytest_args: tuple[str, ...]
    raw_json: Path
    user_json: bool
    user_args: tuple[str, ...]
    timer: str
    rerun_options: tuple[str, ...]
    compare: str | None
    no_save: bool
    machine: str | None
    gate: Gate
    verbose: bool
    record: bool = True
    note: str = ""

    def rerun_args(self, names: Sequence[str], json_path: Path) -> tuple[str, ...]:
        """The arguments of the confirming rerun of the benchmarks ``names`` (node ids), which
        writes ``json_path``: the same clock and measurement options as the first pass."""
        return (
            *names,
            f"--benchmark-json={json_path}",
            *_DEFAULTS,
            f"--benchmark-timer={self.timer}",
            *self.rerun_options,
        )


def _resolve(path: str, cwd: Path) -> Path:
    p = Path(path).expanduser()
    return (p if p.is_absolute() else cwd / p).resolve()


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _check_clock(user: Mapping[str, _Option], own: _Own, slowdown: bool) -> None:
    """Refuse two ways of choosing the clock."""
    if "--benchmark-timer" not in user:
        return
    if own.wall:
        raise PlanError("--wall-time and --benchmark-timer both choose the clock: give one")
    if slowdown:
        raise PlanError(
            f"{clocks.SLOWDOWN_ENV} times with the session's slowed clock: drop "
            "--benchmark-timer (add --wall-time for a slowed wall clock)"
        )


def _check_outputs(opts: Mapping[str, _Option], results: Path, cwd: Path) -> None:
    """Refuse options that time nothing, and pytest-benchmark files inside the history."""
    if "--benchmark-disable" in opts and "--benchmark-enable" not in opts:
        raise PlanError(
            "--benchmark-disable times nothing, so there is nothing to record: "
            "`nox -s tests` runs every benchmark once untimed"
        )
    if "--benchmark-skip" in opts:
        raise PlanError("--benchmark-skip skips every benchmark: there is nothing to time")
    if "--benchmark-save" in opts or "--benchmark-autosave" in opts:
        storage = opts.get("--benchmark-storage")
        uri = storage.value if storage is not None and storage.value else "file://./.benchmarks"
        local = uri.startswith("file://") or "://" not in uri
        if local and _inside(_resolve(uri.removeprefix("file://"), cwd), results):
            raise PlanError(
                f"--benchmark-storage={uri} with --benchmark-save/--benchmark-autosave would put "
                f"pytest-benchmark's uncurated files into {results}, which holds curated runs "
                "only: save them elsewhere (default .benchmarks/)"
            )
    json_opt = opts.get("--benchmark-json")
    if json_opt is not None and _inside(_resolve(str(json_opt.value), cwd), results):
        raise PlanError(
            f"--benchmark-json={json_opt.value} is inside {results}, which holds curated runs "
            "only: write it elsewhere (the run is saved there anyway)"
        )


def plan_bench(
    posargs: Sequence[str],
    *,
    tmp_dir: str | Path,
    results: str | Path,
    slowdown: bool = False,
    addopts: Sequence[str] = (),
    cwd: str | Path | None = None,
) -> BenchPlan:
    """Plan ``nox -s bench -- <posargs>`` (see this module's docstring).

    Args:
        posargs: the session's arguments.
        tmp_dir: the session's scratch folder (its JSON files go there).
        results: the history folder.
        slowdown: ``WPSIM_BENCH_SLOWDOWN`` is set (time with a slowed clock).
        addopts: ``PYTEST_ADDOPTS`` split into arguments (pytest reads them before the command
            line, so the session's own options win over them, and the user's over both).
        cwd: where pytest runs (relative paths are relative to it); default the working folder.

    Raises:
        PlanError: naming the problem, for arguments that cannot work (before anything runs).
    """
    cwd = Path.cwd() if cwd is None else Path(cwd)
    own, user = _split_own(posargs)
    user_options, user_positional = _tokens(user)
    env_options, _ = _tokens(addopts)
    mine = {o.name: o for o in user_options}  # the last occurrence wins, as in argparse
    every = {o.name: o for o in env_options} | mine
    _check_clock(mine, own, slowdown)
    _check_outputs(every, _resolve(str(results), cwd), cwd)
    session_timer = clocks.timer_for(wall=own.wall, slowed=slowdown)
    timer = str(mine["--benchmark-timer"].value) if "--benchmark-timer" in mine else session_timer
    json_opt = every.get("--benchmark-json")
    raw = _resolve(str(json_opt.value), cwd) if json_opt else Path(tmp_dir) / "benchmark.json"
    no_run = sorted(set(every) & _NO_RUN)
    first = [] if user_positional else ["bench"]
    if json_opt is None and not no_run:
        first.append(f"--benchmark-json={raw}")
    first += [*_DEFAULTS, f"--benchmark-timer={session_timer}"]
    skipped = _SELECTION | _OUTPUT | _NO_RUN
    rerun = [t for o in user_options if o.name not in skipped for t in o.tokens]
    note = f"{', '.join(no_run)}: pytest runs no benchmark, nothing is recorded" if no_run else ""
    return BenchPlan(
        pytest_args=(*first, *user),
        raw_json=raw,
        user_json=json_opt is not None,
        user_args=tuple(user),
        timer=timer,
        rerun_options=tuple(rerun),
        compare=own.compare,
        no_save=own.no_save,
        machine=own.machine,
        gate=own.gate,
        verbose=own.verbose,
        record=not no_run,
        note=note,
    )


def addopts_from_env(environ: Mapping[str, str] | None = None) -> list[str]:
    """``PYTEST_ADDOPTS`` split as a shell would (pytest does the same)."""
    import shlex

    env = os.environ if environ is None else environ
    return shlex.split(env.get("PYTEST_ADDOPTS", ""))
