"""Reading a report's inputs: sweep logs (:func:`wpsim.logs.open_log`, runs only — traces
stay on disk until a figure asks for them), tuning logs (:func:`wpsim.tune.log.read_tune_log`,
or the JSON summary ``wpsim tune`` writes beside it) and comparisons of optimisers (the JSON of
``wpsim tune --compare-algorithms``, :func:`wpsim.tune.compare.read_comparison`), with each
file's size and sha256.

A sweep log whose runs of Table III's trajectories span more than one turn leg or waypoint
tolerance (:func:`wpsim.paper.several_settings`) is a sensitivity study of Table III: its runs
go to :attr:`Inputs.sensitivity`, not to :attr:`Inputs.runs` (one Table III is one setting).

Nothing here simulates. Units: mm, mm/s, rad/s, s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from wpsim.digests import file_sha256
from wpsim.paper import CONTROLLERS, PAPER_LABELS, several_settings
from wpsim.progress import Progress
from wpsim.report.model import InputFile
from wpsim.report.text import short_list

__all__ = [
    "CONTROLLER_ORDER",
    "PAPER_SCENARIOS",
    "TABLE3_METRICS",
    "TURN_SCENARIOS",
    "Inputs",
    "TuneRun",
    "load_inputs",
    "read_tune_run",
    "read_tune_summary",
    "robot_model_of",
]

#: The paper's trajectories, in Table III order, and their labels (Table III's rows).
PAPER_SCENARIOS: dict[str, str] = PAPER_LABELS
TURN_SCENARIOS: tuple[str, ...] = ("turn-45", "turn-90", "turn-135")
#: The two metrics of Table III: column -> (short name, unit, equation).
TABLE3_METRICS: dict[str, tuple[str, str, str]] = {
    "mean_cross_track": ("CT", "mm", "eq. 12"),
    "mean_velocity_error": ("VE", "mm/s", "eq. 13"),
}
#: The paper's two controllers, in Table III's order.
CONTROLLER_ORDER: tuple[str, ...] = CONTROLLERS


@dataclass(frozen=True, slots=True, eq=False)
class TuneRun:
    """One tuning log (:func:`wpsim.tune.log.read_tune_log`), as arrays.

    Attributes:
        path: the file.
        config: the ``/tune/config`` message.
        summary: the ``/tune/summary`` message.
        history_X: (E, K) gains of every evaluation; history_F: (E, 2) objectives (eq. 12 mm,
            eq. 13 mm/s), NaN where infeasible.
        front_X: (A, K), front_F: (A, 2): the final front, sorted by eq. 12.
        selected: row of point "A" in the front, or None if the log marks none.
    """

    path: str
    config: dict[str, Any]
    summary: dict[str, Any]
    history_X: np.ndarray
    history_F: np.ndarray
    front_X: np.ndarray
    front_F: np.ndarray
    selected: int | None

    @property
    def controller(self) -> str:
        return str(self.config.get("controller", "?"))

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(str(g) for g in self.config.get("gain_names", ()))

    @property
    def scenario(self) -> str:
        """What the gains were tuned on (the tuning's own label), e.g. "turn-135"."""
        for source in (self.config, self.summary):
            if source.get("scenario"):
                return str(source["scenario"])
        paths = self.config.get("paths")
        if isinstance(paths, list) and len(paths) == 1 and isinstance(paths[0], dict):
            return str(paths[0].get("name", "?"))
        return f"{self.n_paths} polylines"

    @property
    def n_evaluations(self) -> int | None:
        n = self.summary.get("n_evaluations", self.config.get("evaluations"))
        if isinstance(n, int):
            return n
        return int(self.history_F.shape[0]) if self.history_F.size else None

    @property
    def n_paths(self) -> int:
        """How many polylines each evaluation ran (1 for the paper's tuning)."""
        paths = self.config.get("paths")
        if isinstance(paths, list):
            return len(paths)
        for source in (self.config, self.summary):
            n = source.get("n_paths")
            if isinstance(n, int | float):
                return int(n)
        return 1

    @property
    def robust(self) -> bool:
        """Tuned on several polylines (robust tuning) rather than the paper's one turn."""
        flag = self.config.get("robust")
        if isinstance(flag, bool):
            return flag
        return self.n_paths > 1

    @property
    def point_a(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(gains (K,), objectives (2,)) of point A, or None."""
        if self.selected is None:
            return None
        return self.front_X[self.selected], self.front_F[self.selected]

    @property
    def seed(self) -> object:
        for source in (self.config, self.summary):
            for key in ("seed", "optimizer_seed"):
                if key in source:
                    return source[key]
            opt = source.get("optimizer")
            if isinstance(opt, dict) and "seed" in opt:
                return opt["seed"]
        return None


def _num(value: object) -> float:
    return math.nan if value is None else float(value)  # type: ignore[arg-type]


def read_tune_summary(path: str) -> TuneRun:
    """A tuning summary (the ``.json`` that ``wpsim tune`` writes beside its log) as a
    :class:`TuneRun` without the per-evaluation history; ValueError if the file is not one."""
    import json

    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a wpsim tuning summary (JSON: {exc})") from None
    need = ("controller", "gain_names", "front", "selected")
    if not isinstance(data, dict) or any(k not in data for k in need):
        raise ValueError(
            f"{path}: not a wpsim tuning summary (expected the keys {', '.join(need)})"
        )
    names = [str(n) for n in data["gain_names"]]
    objectives = list(TABLE3_METRICS)
    front = data["front"]
    fx = np.array([[_num(p["gains"].get(n)) for n in names] for p in front], dtype=np.float64)
    ff = np.array([[_num(p["objectives"].get(m)) for m in objectives] for p in front])
    sel = data["selected"]
    selected = int(sel["index"]) if isinstance(sel, dict) and "index" in sel else None
    k = len(names)
    return TuneRun(
        path=path,
        config=data,
        summary=data,
        history_X=np.empty((0, k)),
        history_F=np.empty((0, 2)),
        front_X=fx.reshape(-1, k),
        front_F=ff.reshape(-1, 2),
        selected=selected,
    )


def read_tune_run(path: str) -> TuneRun:
    """A tuning log as a :class:`TuneRun`; ValueError if the file is not one."""
    from wpsim.tune.log import read_tune_log

    try:
        topics = read_tune_log(path)
    except Exception as exc:  # the mcap reader raises several types for a non-MCAP file
        raise ValueError(f"{path}: not a wpsim log ({type(exc).__name__}: {exc})") from None
    config = topics.get("/tune/config") or []
    if not config:
        raise ValueError(f"{path}: not a wpsim sweep or tuning log (no /tune/config message)")
    evals = topics.get("/tune/evaluation", [])
    front = topics.get("/tune/front", [])
    summary = topics.get("/tune/summary") or [{}]
    k = len(config[0].get("gain_names", [])) or (len(evals[0]["gains"]) if evals else 0)
    hx = np.array([e["gains"] for e in evals], dtype=np.float64).reshape(-1, k)
    hf = np.array([[_num(v) for v in e["objectives"]] for e in evals], dtype=np.float64)
    fx = np.array([p["gains"] for p in front], dtype=np.float64).reshape(-1, k)
    ff = np.array([[_num(v) for v in p["objectives"]] for p in front], dtype=np.float64)
    selected = next((i for i, p in enumerate(front) if p.get("selected")), None)
    return TuneRun(
        path=path,
        config=config[0],
        summary=summary[0],
        history_X=hx,
        history_F=hf.reshape(-1, 2),
        front_X=fx,
        front_F=ff.reshape(-1, 2),
        selected=selected,
    )


@dataclass(eq=False)
class Inputs:
    """The report's inputs, read.

    Attributes:
        files: every input file with its size and sha256, in the order given.
        sweeps: the sweep logs (:class:`wpsim.logs.Log`), sensitivity studies included.
        tunes: the tuning logs.
        runs: all complete runs of the sweep logs but the sensitivity studies, with a ``log``
            column (the file).
        sensitivity: all complete runs of the sensitivity studies of Table III (module
            docstring), with a ``log`` column.
        optimisers: the comparisons of optimisers (:class:`wpsim.tune.compare.AlgorithmComparison`).
        realism: all complete runs of the robot-model comparisons (sweep logs with a run of a
            model other than ideal, issue 13), with a ``log`` column; kept out of ``runs`` so
            that the paper's sections show the ideal model only, each run once.
        realism_tunes: the tunings run under a robot model other than ideal (their record
            names ``robot_model``), kept out of ``tunes`` for the same reason.
    """

    files: list[InputFile]
    sweeps: list[Any]
    tunes: list[TuneRun]
    runs: pl.DataFrame
    notes: list[str] = field(default_factory=list)
    sensitivity: pl.DataFrame | None = None
    optimisers: list[Any] = field(default_factory=list)
    realism: pl.DataFrame | None = None
    realism_tunes: list[TuneRun] = field(default_factory=list)

    def paper_runs(self) -> pl.DataFrame:
        """Runs of the paper's four trajectories (by scenario name)."""
        return self.runs.filter(pl.col("scenario").is_in(list(PAPER_SCENARIOS)))

    def random_runs(self) -> pl.DataFrame:
        """Runs of random polylines (those with a generator seed)."""
        return self.runs.filter(pl.col("seed").is_not_null())

    def tune_for(self, controller: str, *, robust: bool) -> TuneRun | None:
        """The last tuning log of ``controller`` (robust or the paper's kind), or None."""
        found = [t for t in self.tunes if t.controller == controller and t.robust == robust]
        return found[-1] if found else None

    def logs_of(self, runs: pl.DataFrame) -> list[Any]:
        """The sweep logs that hold ``runs`` (by their ``log`` column), in input order."""
        names = set(runs["log"].unique().to_list()) if runs.height else set()
        return [log for log in self.sweeps if log.path in names]


def _describe_sweep(log: Any) -> str:
    runs = log.runs
    scen = runs["scenario"].unique(maintain_order=True).to_list()
    ctrl = runs["controller"].unique(maintain_order=True).to_list()
    return (
        f"{log.n_complete} complete runs of {log.n_runs}; scenarios {short_list(scen)}; "
        f"controllers {short_list(ctrl)}; trace {log.trace_mode}"
    )


def _describe_tune(t: TuneRun) -> str:
    n = t.n_evaluations
    return (
        f"{t.controller} tuned on {t.scenario}; {'?' if n is None else n} evaluations; "
        f"front of {t.front_F.shape[0]}"
    )


def _is_tune_log(path: str) -> bool:
    """The file is a complete MCAP file whose summary lists a ``/tune/config`` channel."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # not MCAP, or no summary: left to the sweep-log reader to explain
        return False
    if summary is None:
        return False
    return any(ch.topic == "/tune/config" for ch in summary.channels.values())


def load_inputs(
    paths: Sequence[str | os.PathLike[str]], *, progress: Progress | None = None
) -> Inputs:
    """Read every input: sweep logs (runs only; traces stay on disk until a figure needs them)
    and tuning logs. Raises FileNotFoundError / ValueError naming the file before any drawing;
    ``progress`` (None: silent) gets a note per file."""
    from wpsim.logs import open_log, shards

    progress = Progress.quiet() if progress is None else progress
    if not paths:
        raise ValueError("no input files: give sweep logs and tuning logs (.mcap)")
    from wpsim.tune.compare import is_comparison, read_comparison

    files: list[InputFile] = []
    sweeps: list[Any] = []
    studies: set[str] = set()
    models: set[str] = set()
    tunes: list[TuneRun] = []
    optimisers: list[Any] = []
    notes: list[str] = []
    seen: set[str] = set()
    for p in paths:
        path = os.fspath(p)
        sharded = shards.is_sharded(path)  # a sharded sweep: its directory or a glob of shards
        if not sharded and not os.path.exists(path):
            raise FileNotFoundError(f"input file {path!r} does not exist")
        real = os.path.realpath(path)
        if real in seen:
            continue
        seen.add(real)
        progress.note(f"reading {path}")
        if path.endswith(".json") and is_comparison(_json_or_none(path)):
            optimisers.append(read_comparison(path))
            kind = "comparison of optimisers (JSON)"
        elif path.endswith(".json"):
            tunes.append(read_tune_summary(path))
            kind = "tuning summary (JSON)"
        elif not sharded and _is_tune_log(path):
            tunes.append(read_tune_run(path))
            kind = "tuning log"
        else:
            log = open_log(path)  # LogError (a ValueError) names the file and the problem
            kind = "sweep log" if log.complete else "sweep log (recovered)"
            if several_settings(log.runs.filter(pl.col("complete"))):
                kind += ", a sensitivity study of Table III"
                studies.add(log.path)
            elif (log.runs["robot_model"] != "ideal").any():
                kind += ", a comparison of robot models"
                models.add(log.path)
            sweeps.append(log)
            if not log.complete:
                notes.append(log.describe())
        if kind.startswith("sweep"):
            contents = _describe_sweep(sweeps[-1])
        elif kind.startswith("comparison"):
            contents = _describe_comparison(optimisers[-1])
        else:
            contents = _describe_tune(tunes[-1])
        if sharded:
            size, digest = shards.total_bytes(path), shards.sha256(path)
        else:
            size, digest = os.path.getsize(path), file_sha256(path)
        files.append(InputFile(path, kind, size, digest, contents))
    runs = _complete_runs([log for log in sweeps if log.path not in studies | models])
    sensitivity = (
        _complete_runs([log for log in sweeps if log.path in studies]) if studies else None
    )
    realism = _complete_runs([log for log in sweeps if log.path in models]) if models else None
    modelled = [t for t in tunes if robot_model_of(t) is not None]
    tunes = [t for t in tunes if robot_model_of(t) is None]
    return Inputs(files, sweeps, tunes, runs, notes, sensitivity, optimisers, realism, modelled)


def robot_model_of(t: TuneRun) -> dict[str, Any] | None:
    """The robot model a tuning ran under (its record's ``robot_model``), None for ideal."""
    for record in (t.summary, t.config):
        if isinstance(record, dict) and isinstance(record.get("robot_model"), dict):
            return record["robot_model"]
    return None


def _complete_runs(logs: Sequence[Any]) -> pl.DataFrame:
    """The complete runs of ``logs`` with a ``log`` column (the file)."""
    frames = [
        log.runs.filter(pl.col("complete")).with_columns(pl.lit(log.path).alias("log"))
        for log in logs
    ]
    if frames:
        return pl.concat(frames, how="vertical")
    from wpsim.logs import RUNS_SCHEMA

    return pl.DataFrame(schema={**RUNS_SCHEMA, "log": pl.String()})


def _json_or_none(path: str) -> object:
    """The parsed JSON of ``path``, or None if it is not JSON (the reader says why)."""
    import json

    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def _describe_comparison(c: Any) -> str:
    variants = ", ".join(v.label for v in c.variants)
    return (
        f"optimisers {variants} on {', '.join(c.controllers)}; seeds "
        f"{short_list([str(s) for s in c.seeds])}; {len(c.runs)} tunings"
    )
