"""Running a suite (:mod:`wpsim.evaluation.suite`): the built-ins' results, made once and
reused, and the runs of each controller evaluated, whose misbehaviour is caught, named and
kept from touching anyone else's results.

**The built-ins' results** (:func:`builtin_results`): the six built-in controllers, each at its
default gains and at the gains tuned on the suite's training set (:meth:`Suite.tune_config`),
swept on the suite's parts under every robot model: ``paper.mcap`` and ``test.mcap`` with the
six tuning summaries ``tuned/tune-<controller>-...json`` and ``manifest.json``, in
``<root>/<version>-<key>/`` (default root :data:`RESULTS_DIR`, ``data/runs/suites``). The key
(:func:`results_key`) is the sha256 of the suite's digest and of :func:`engine_key`: wpsim's
version, Python's, numpy's and numba's, and the bytes of every source file of the code that
makes the numbers (the core, logs and experiments layers: everything in ``wpsim/`` but what
only reads results: ``analysis.py``, ``digests.py``, ``report/``, ``commands/``, ``cli.py``,
``__main__.py`` and the card's orchestration, ``evaluation/__init__.py``). So a changed
suite, a new wpsim, a new numba or an edit to the simulator, a controller, the logs, the
sweeps or the tuning makes a new directory (and new runs); a change to the card or the command
line does not. The directory is built under a
lock (one build at a time; a second process waits, then reuses it) and its manifest is written
last, so a directory without one is unfinished (the next build starts it again).

**A controller evaluated** (:func:`run_controller`): optionally tuned on the training set
(:meth:`Suite.tune_config`), then one sweep per part and robot model
(``<part>-<model>.mcap`` in its directory), so that a failure under one model or on one part
leaves the others' logs whole. What goes wrong is a :class:`Failure`, recorded beside the logs
in ``evaluation.json`` (:meth:`Evaluated.write`), which the card reads with the logs:

- a run *raises* (any exception from the law or the batched command) or its controller
  returns a *non-finite command* (the simulator stops it): the sweep stops; the runs it did not
  complete are simulated again one by one (each alone, without a log) to name the runs that
  fail and the exception each raises;
- runs that *never arrive* (time out) are read from the complete logs;
- the *tuning fails* (no feasible gain vector, or an exception): no sweep at the tuned gains.

A controller that cannot run at all (does not import, does not compile, or fails on its first
step: :func:`probe`) is refused before any work, as every other command refuses a broken
controller.

Experiments layer: sweeps and tunings, no card.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import wpsim
from wpsim import controllers, paths
from wpsim.controllers import BUILTIN, Controller
from wpsim.digests import file_sha256
from wpsim.errors import Pose
from wpsim.evaluation.suite import PARTS, Suite
from wpsim.kernel import fmath
from wpsim.progress import Progress
from wpsim.sim import simulate
from wpsim.sweep import RunSpec, SweepConfig, run_sweep

__all__ = [
    "RESULTS_DIR",
    "Builtins",
    "Evaluated",
    "Failure",
    "builtin_results",
    "engine_key",
    "key_sources",
    "probe",
    "results_key",
    "run_controller",
    "safe_name",
]

#: Where the built-ins' results are kept, relative to the working directory.
RESULTS_DIR = os.path.join("data", "runs", "suites")
#: The name of a built-ins' directory's manifest and of a controller's record.
MANIFEST = "manifest.json"
RECORD = "evaluation.json"
#: The ``format`` of both files.
FORMAT = "wpsim-evaluation-1"
#: At most this many failing runs are named per failure (the count says how many in all).
NAMED_RUNS = 20

_PACKAGE = Path(wpsim.__file__).resolve().parent
#: What :func:`engine_key` leaves out: the layers that only read results.
_NOT_IN_KEY = (
    "analysis.py",
    "digests.py",
    "report",
    "commands",
    "cli.py",
    "__main__.py",
    os.path.join("evaluation", "__init__.py"),
)
_SOURCE_SUFFIXES = (".py", ".proto", ".desc")


def key_sources() -> list[Path]:
    """The source files :func:`engine_key` reads (module docstring), in path order."""
    out = []
    for path in sorted(_PACKAGE.rglob("*")):
        rel = path.relative_to(_PACKAGE)
        if path.suffix not in _SOURCE_SUFFIXES or "__pycache__" in rel.parts:
            continue
        if any(os.fspath(rel) == x or rel.parts[0] == x for x in _NOT_IN_KEY):
            continue
        out.append(path)
    return out


def engine_key() -> str:
    """The sha256 (hex) of wpsim's version, Python's, numpy's and numba's, and every file of
    :func:`key_sources` (its path and bytes)."""
    import numba

    h = hashlib.sha256(
        f"{FORMAT} wpsim {wpsim.__version__} python {sys.version} numpy {np.__version__} "
        f"numba {numba.__version__}\n".encode()
    )
    for path in key_sources():
        rel = os.fspath(path.relative_to(_PACKAGE))
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def results_key(suite: Suite) -> str:
    """The key of the built-ins' results of ``suite`` (module docstring)."""
    return hashlib.sha256(f"{suite.digest} {engine_key()}".encode()).hexdigest()


def safe_name(name: str) -> str:
    """``name`` made a file name (letters, digits, ``_.-``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "controller"


def _files(directory: Path, names: Sequence[str]) -> list[dict[str, Any]]:
    return [
        {"file": n, "bytes": (directory / n).stat().st_size, "sha256": file_sha256(directory / n)}
        for n in names
    ]


# --------------------------------------------------------------------------- failures


@dataclass(frozen=True, slots=True)
class Failure:
    """What went wrong with one controller, in one place.

    Attributes:
        controller: the controller's name.
        kind: "raised", "non-finite command", "never arrives" (no run arrived), "timed out"
            (some runs did not arrive), or "tuning failed".
        reason: the exception or the count, in a line.
        part: the suite's part ("paper", "test"; "training" for the tuning).
        robot_model: the robot model ("" for the tuning).
        gain_set: "default" or "tuned" ("" for the tuning).
        runs: up to :data:`NAMED_RUNS` (run id, path, reason) of the failing runs.
        n_runs: how many runs failed in all (0 for the tuning).
    """

    controller: str
    kind: str
    reason: str
    part: str = ""
    robot_model: str = ""
    gain_set: str = ""
    runs: tuple[tuple[int, str, str], ...] = ()
    n_runs: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "runs": [list(r) for r in self.runs]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Failure:
        fields = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in fields}
        values["runs"] = tuple((int(r), str(p), str(w)) for r, p, w in values.get("runs", ()))
        return cls(**values)

    @property
    def fatal(self) -> bool:
        """Whether the controller has no result where this happened (all but "timed out")."""
        return self.kind != "timed out"


def _describe(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _isolate(
    config: SweepConfig, done: set[int], exc: BaseException
) -> tuple[tuple[tuple[int, str, str], ...], int]:
    """The runs of ``config`` not in ``done`` that fail when simulated alone: up to
    :data:`NAMED_RUNS` (run id, path, reason) and how many in all. Each run is simulated as its
    sweep simulates it (its path, gains, start heading, settings, robot model and noise id),
    without a log."""
    ctrl = controllers.get(config.controllers[0])
    named: list[tuple[int, str, str]] = []
    count = 0
    for r in config.runs():
        if r.run in done:
            continue
        reason = _alone(config, ctrl, r)
        if reason is not None:
            count += 1
            if len(named) < NAMED_RUNS:
                named.append((r.run, r.polyline.name, reason))
    if not count:  # the failure does not repeat alone: name the sweep's own message
        named.append((-1, "", _describe(exc)))
    return tuple(named), count


def _alone(config: SweepConfig, ctrl: Controller, r: RunSpec) -> str | None:
    """Why run ``r`` fails when simulated alone, or None if it does not."""
    wp = r.polyline.waypoints
    heading = fmath.arctan2(wp[1:2, 1] - wp[0:1, 1], wp[1:2, 0] - wp[0:1, 0]) + r.heading_offset
    start = Pose(wp[0:1, 0].copy(), wp[0:1, 1].copy(), heading)
    try:
        simulate(
            [r.polyline],
            ctrl,
            np.array([r.gains], dtype=np.float64),
            robot=config.robot,
            settings=config.settings(r.dt, r.tolerance),
            start=start,
            robot_model=r.robot_model,
            noise_ids=[r.noise_id],
        )
    except Exception as exc:  # user code: whatever it raises is the reason
        return _describe(exc).replace(" for robot 0 at step", " at step")  # robot 0: alone
    return None


def _kind(exc: BaseException) -> str:
    return "non-finite command" if isinstance(exc, FloatingPointError) else "raised"


def _timeouts(log_path: str, controller: str, part: str, model: str) -> list[Failure]:
    """ "never arrives" / "timed out" failures of the complete runs of ``log_path``, per gain
    set."""
    import polars as pl

    from wpsim.logs import open_log

    runs = open_log(log_path).runs.filter(pl.col("complete"))
    out = []
    for (gain_set,), part_runs in runs.group_by("gain_set", maintain_order=True):
        late = part_runs.filter(~pl.col("arrived")).sort("run")
        if late.height == 0:
            continue
        kind = "never arrives" if late.height == part_runs.height else "timed out"
        t = late["t_max"].to_list()
        named = tuple(
            (int(run), str(path), f"did not reach its last waypoint in {tm:.0f} s")
            for run, path, tm in zip(late["run"], late["path"], t, strict=True)
        )[:NAMED_RUNS]
        out.append(
            Failure(
                controller=controller,
                kind=kind,
                reason=f"{late.height} of {part_runs.height} runs did not arrive by t_max",
                part=part,
                robot_model=model,
                gain_set=str(gain_set),
                runs=named,
                n_runs=late.height,
            )
        )
    return out


def _complete_runs(path: str) -> set[int]:
    """Run ids of the complete runs in the (possibly unfinished) log ``path``."""
    import polars as pl

    from wpsim.logs import LogError, open_log, partial_path

    for candidate in (path, partial_path(path)):
        if os.path.exists(candidate):
            try:
                runs = open_log(candidate, recover=True).runs
            except LogError:
                return set()
            return set(runs.filter(pl.col("complete"))["run"].to_list())
    return set()


# --------------------------------------------------------------------------- a controller


@dataclass(frozen=True, slots=True)
class Evaluated:
    """One controller's runs on a suite (what the card reads, with the logs).

    Attributes:
        spec: the controller as given (a built-in name or ``module:Class``).
        name: its name (``controller.name``).
        builtin: whether it is a built-in (its runs are the built-ins' results).
        logs: its complete sweep logs (paths).
        tuned: the tuning summary of its tuned gains, if tuned and the tuning succeeded.
        failures: what went wrong (:class:`Failure`).
        seconds, cpu_seconds: wall and CPU time of its tuning and sweeps, s.
    """

    spec: str
    name: str
    builtin: bool = False
    logs: tuple[str, ...] = ()
    tuned: str | None = None
    failures: tuple[Failure, ...] = ()
    seconds: float = 0.0
    cpu_seconds: float = 0.0

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write the record as JSON to ``path`` (atomically)."""
        data = {
            "format": FORMAT,
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)},
            "logs": list(self.logs),
            "failures": [f.to_dict() for f in self.failures],
        }
        out = Path(path)
        tmp = out.with_name(out.name + ".partial")
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        tmp.replace(out)
        return out

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> Evaluated:
        """The record written by :meth:`write`. Raises ValueError naming the file."""
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            if data.get("format") != FORMAT:
                raise ValueError(f"format {data.get('format')!r}, expected {FORMAT!r}")
            return cls(
                spec=str(data["spec"]),
                name=str(data["name"]),
                builtin=bool(data.get("builtin", False)),
                logs=tuple(str(p) for p in data.get("logs", ())),
                tuned=data.get("tuned"),
                failures=tuple(Failure.from_dict(f) for f in data.get("failures", ())),
                seconds=float(data.get("seconds", 0.0)),
                cpu_seconds=float(data.get("cpu_seconds", 0.0)),
            )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"{path}: not an evaluation record of wpsim evaluate ({exc})"
            ) from None


def probe(spec: str, robot_models: Sequence[str]) -> Controller:
    """The controller ``spec``, loaded and compiled under each of ``robot_models`` by a run of
    one step (the kernels a sweep then uses). Raises ValueError, one line naming the
    controller, for one that does not load, does not compile or fails at once."""
    ctrl = controllers.get(spec)  # ValueError naming the problem
    path = paths.turn(90.0)
    for model in robot_models:
        try:
            simulate(path, ctrl, settings=_one_step(), robot_model=model)
        except Exception as exc:  # user code
            raise ValueError(
                f"controller {spec!r} cannot run ({model} robot): {_describe(exc)}"
            ) from None
    return ctrl


def _one_step():  # a SimSettings of one step of the default dt
    from wpsim import defaults
    from wpsim.sim import SimSettings

    return SimSettings(t_max=defaults.DT)


def run_controller(
    suite: Suite,
    spec: str,
    directory: str | os.PathLike[str],
    *,
    tune: bool = False,
    progress: Callable[[str, str], Progress] | None = None,
) -> Evaluated:
    """Tune (with ``tune``) and sweep the controller ``spec`` on ``suite`` into
    ``directory`` (its logs, tuning summary and ``evaluation.json``); module docstring.

    ``progress(label, unit)`` makes the progress display of each job (None: silent). Never
    raises for the controller's misbehaviour: that is in the record's failures."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    make = progress or (lambda label, unit: Progress.quiet())
    ctrl = controllers.get(spec)
    failures: list[Failure] = []
    logs: list[str] = []
    tuned: str | None = None
    if tune:
        tuned, failure = _tune(suite, spec, ctrl.name, d / "tuned", make)
        if failure is not None:
            failures.append(failure)
    if not (tune and tuned is None):  # a failed tuning leaves nothing to sweep
        for part in PARTS:
            for model in suite.robot_models:
                out = d / f"{part}-{model}.mcap"
                config = suite.sweep(
                    part,
                    (spec,),
                    tuned=(tuned,) if tuned else (),
                    robot_models=(model,),
                    name=f"{safe_name(ctrl.name)}-{part}-{model}",
                    out=os.fspath(out),
                )
                try:
                    run_sweep(
                        config,
                        out,
                        metadata={"evaluation": f"wpsim evaluate {spec}"},
                        progress=make(f"{ctrl.name}: {part} ({model})", "runs"),
                        overwrite_partial=True,
                    )
                except Exception as exc:  # the controller's own misbehaviour, caught
                    done = _complete_runs(os.fspath(out))
                    named, count = _isolate(config, done, exc)
                    failures.append(
                        Failure(
                            controller=ctrl.name,
                            kind=_kind(exc),
                            reason=_describe(exc),
                            part=part,
                            robot_model=model,
                            gain_set="tuned" if tuned else "default",
                            runs=named,
                            n_runs=count,
                        )
                    )
                    continue
                logs.append(os.fspath(out))
                failures += _timeouts(os.fspath(out), ctrl.name, part, model)
    record = Evaluated(
        spec=spec,
        name=ctrl.name,
        logs=tuple(logs),
        tuned=tuned,
        failures=tuple(failures),
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - cpu0,
    )
    record.write(d / RECORD)
    return record


def _tune(
    suite: Suite,
    spec: str,
    name: str,
    directory: Path,
    make: Callable[[str, str], Progress],
) -> tuple[str | None, Failure | None]:
    """Tune ``spec`` on the training set; (its summary, None) or (None, the failure)."""
    from wpsim.tune.run import tune

    config = suite.tune_config(spec, out=os.fspath(directory))
    try:
        result = tune(config, progress=make(f"{name}: tuning", "evaluations"))
    except Exception as exc:  # the controller's own misbehaviour, caught
        return None, Failure(
            controller=name, kind="tuning failed", reason=_describe(exc), part="training"
        )
    written = result.write(directory)
    return os.fspath(written["summary"]), None


# --------------------------------------------------------------------------- the built-ins


@dataclass(frozen=True, slots=True)
class Builtins:
    """The built-ins' results of a suite (module docstring).

    Attributes:
        directory: where they are.
        logs: the sweep logs (``paper.mcap``, ``test.mcap``).
        tuned: the tuning summaries, one per built-in.
        manifest: what ``manifest.json`` holds (suite, key, versions, files with their sha256,
            times).
        made: whether this call made them (False: reused).
    """

    directory: Path
    logs: tuple[str, ...]
    tuned: tuple[str, ...]
    manifest: dict[str, Any]
    made: bool = False


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (created) while inside."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _read_manifest(directory: Path, key: str) -> Builtins | None:
    file = directory / MANIFEST
    if not file.is_file():
        return None
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    if data.get("format") != FORMAT or data.get("key") != key:
        return None
    logs = tuple(os.fspath(directory / f["file"]) for f in data.get("logs", ()))
    tuned = tuple(os.fspath(directory / f["file"]) for f in data.get("tuned", ()))
    if not all(os.path.isfile(p) for p in (*logs, *tuned)):
        return None
    return Builtins(directory, logs, tuned, data)


def builtin_results(
    suite: Suite,
    *,
    root: str | os.PathLike[str] = RESULTS_DIR,
    progress: Callable[[str, str], Progress] | None = None,
) -> Builtins:
    """The built-ins' results of ``suite`` under ``root`` (module docstring): reused if made
    before for the same key, else made now (tunings, then the two sweeps)."""
    key = results_key(suite)
    directory = Path(root) / f"{safe_name(suite.version)}-{key[:16]}"
    found = _read_manifest(directory, key)
    if found is not None:
        return found
    with _locked(directory.with_name(directory.name + ".lock")):
        found = _read_manifest(directory, key)  # made by another process while we waited
        if found is not None:
            return found
        make = progress or (lambda label, unit: Progress.quiet())
        return _make_builtins(suite, key, directory, make)


def _make_builtins(
    suite: Suite, key: str, directory: Path, make: Callable[[str, str], Progress]
) -> Builtins:
    """Make the built-ins' results in ``directory`` (the caller holds its lock): emptied, the
    tunings, the sweeps, and the manifest last (a directory without it is unfinished)."""
    from wpsim.tune.run import tune

    t0, cpu0 = time.perf_counter(), time.process_time()
    shutil.rmtree(directory, ignore_errors=True)  # an unfinished build
    (directory / "tuned").mkdir(parents=True)
    names = tuple(BUILTIN)
    summaries = []
    for name in names:
        config = suite.tune_config(name, out=os.fspath(directory / "tuned"))
        result = tune(config, progress=make(f"built-ins: tuning {name}", "evaluations"))
        summaries.append(os.fspath(result.write(directory / "tuned", log=False)["summary"]))
    logs = []
    for part in PARTS:
        out = directory / f"{part}.mcap"
        config = suite.sweep(
            part, names, tuned=tuple(summaries), name=f"builtins-{part}", out=os.fspath(out)
        )
        run_sweep(
            config,
            out,
            metadata={"evaluation": f"the built-ins of suite {suite.version}"},
            progress=make(f"built-ins: {part}", "runs"),
            overwrite_partial=True,
        )
        logs.append(out.name)
    manifest = {
        "format": FORMAT,
        "suite": suite.version,
        "suite_digest": suite.digest,
        "key": key,
        "engine_key": engine_key(),
        "wpsim_version": wpsim.__version__,
        "controllers": list(names),
        "logs": _files(directory, logs),
        "tuned": _files(directory, [os.path.relpath(s, directory) for s in summaries]),
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - cpu0,
    }
    tmp = directory / (MANIFEST + ".partial")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    tmp.replace(directory / MANIFEST)
    return Builtins(
        directory,
        tuple(os.fspath(directory / n) for n in logs),
        tuple(summaries),
        manifest,
        made=True,
    )
