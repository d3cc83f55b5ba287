"""Sweeps: many runs, simulated in batches and logged to one MCAP file.

A sweep is the product scenarios (× seeds for random polylines) × controllers × gain sets ×
time steps × start-heading offsets. :class:`SweepConfig` describes it (the TOML file and the
flags of ``wpsim sweep`` use the same names, see :mod:`wpsim.commands.sweep`), :meth:`runs`
lists the runs with their ids, and :func:`run_sweep` simulates them — one
:func:`wpsim.sim.simulate` call per batch of up to ``batch_size`` runs sharing a controller and
a time step — and logs everything with :class:`wpsim.logs.SweepLog`.

Scenario names: ``paper`` (the paper's four trajectories: ``turn-45``, ``turn-90``,
``turn-135``, ``complex``), ``turn-<deg>`` (a turn of <deg> degrees, legs of ``leg`` mm),
``complex``, ``random`` (one random polyline per seed, drawn from ``spec`` with
``numpy.random.default_rng(seed)``, named ``random-seed<seed>`` as ``wpsim run --scenario random
--seed <seed>`` names it), and CSV files given by ``waypoints`` (scenario = file stem).

Every run starts on its first waypoint facing the second, turned by its heading offset (rad).
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wpsim import controllers, defaults, paths
from wpsim.errors import Pose
from wpsim.logs.mcapio import ZSTD_LEVEL
from wpsim.paths import PathBatch, Polyline, RandomPolylineSpec
from wpsim.progress import Progress
from wpsim.robot import PRESETS
from wpsim.sim import SimSettings, simulate

#: Built-in scenario names (``turn-<deg>`` is also accepted).
SCENARIOS: tuple[str, ...] = ("paper", "complex", "random", "turn-<deg>")
RANDOM_SPECS: dict[str, RandomPolylineSpec] = {"sharp": paths.SHARP, "any-turn": paths.ANY_TURN}
DEFAULT_BATCH_SIZE = 16384
_TURN = re.compile(r"^turn-(\d+(?:\.\d+)?)$")


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        run: run id, 0 … (runs − 1), in the order of :meth:`SweepConfig.runs`.
        scenario: scenario label (``turn-45``, ``complex``, ``random``, a CSV stem, …).
        polyline: the reference path (mm).
        controller: controller name or import path.
        gains: the controller's gains.
        seed: generator seed of a random polyline, else None.
        dt: time step, s.
        heading_offset: start heading minus the first segment's heading, rad.
        gain_set: where the gains come from: ``default`` (the controller's documented
            defaults), ``tuned`` (point A of a tuning summary, :attr:`SweepConfig.tuned`) or
            ``custom`` (listed in :attr:`SweepConfig.gains`; ``custom 1``, ``custom 2``, … when
            a controller has several). Tables group runs by controller and gain set.
    """

    run: int
    scenario: str
    polyline: Polyline
    controller: str
    gains: tuple[float, ...]
    seed: int | None
    dt: float
    heading_offset: float
    gain_set: str = "default"


@dataclass(frozen=True, slots=True)
class TunedGains:
    """Point A of a tuning summary (``wpsim tune``'s JSON): ``controller``, ``gains`` in the
    controller's order, and the ``source`` file."""

    controller: str
    gains: tuple[float, ...]
    source: str


def read_tuned(file: str) -> TunedGains:
    """Point A of the tuning summary ``file`` (written by ``wpsim tune``).

    Raises:
        ValueError: the file is missing, not JSON, or not a tuning summary; the message names
            the file and the field.
    """
    import json

    if not os.path.isfile(file):
        raise ValueError(f"tuned: file {file!r} does not exist (wpsim tune writes it)")
    try:
        with open(file, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"tuned: {file}: not a JSON tuning summary ({exc})") from None
    try:
        name = data["controller"]
        names = data["gain_names"]
        chosen = data["selected"]["gains"]
        gains = tuple(float(chosen[n]) for n in names)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"tuned: {file}: not a tuning summary of wpsim tune (needs controller, gain_names "
            f"and selected.gains; problem with {exc})"
        ) from None
    if not isinstance(name, str) or not all(math.isfinite(g) for g in gains):
        raise ValueError(f"tuned: {file}: point A has non-finite gains {list(gains)}")
    return TunedGains(name, gains, file)


@dataclass(frozen=True, slots=True)
class SweepConfig:
    """A sweep. Units: mm, s, rad, Hz.

    Attributes:
        name: label; the default output is ``data/runs/<name>.mcap``.
        scenarios: scenario names (module docstring).
        waypoints: CSV files of waypoints (header ``x,y``, mm), each one more scenario.
        controllers: controller names or ``module:Class`` import paths.
        gains: per controller, the gain sets to run (controllers not listed use their defaults);
            labelled ``default`` when equal to the defaults, else ``custom``.
        tuned: point A of tuning summaries, one per controller at most; each is run in addition
            to the controller's other gain sets, labelled ``tuned``.
        seeds: seeds of the ``random`` scenario.
        spec: distribution of random polylines; spec_name is how it was chosen (for the log).
        leg: leg length of ``turn-<deg>`` scenarios, mm.
        dts: time steps, s; every run is repeated at each.
        heading_offsets: start-heading offsets, rad; every run is repeated at each.
        tolerance, t_max, integrator: simulation settings (see :class:`wpsim.sim.SimSettings`).
        robot: a key of :data:`wpsim.robot.PRESETS`.
        batch_size: runs per simulation batch (lanes of one :func:`~wpsim.sim.simulate`).
        trace: log the full per-step trace.
        pose_rate: rate of the Foxglove pose topics, Hz of simulation time (0: none).
        zstd_level: zstd level of the log's chunks.
    """

    name: str = "sweep"
    scenarios: tuple[str, ...] = ("paper",)
    waypoints: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ("standard", "new")
    gains: tuple[tuple[str, tuple[tuple[float, ...], ...]], ...] = ()
    tuned: tuple[TunedGains, ...] = ()
    seeds: tuple[int, ...] = ()
    spec: RandomPolylineSpec = field(default=paths.SHARP)
    spec_name: str = "sharp"
    leg: float = defaults.TURN_LEG
    dts: tuple[float, ...] = (defaults.DT,)
    heading_offsets: tuple[float, ...] = (0.0,)
    tolerance: float = defaults.TOLERANCE
    t_max: float | None = None
    integrator: str = defaults.INTEGRATOR
    robot: str = "paper"
    batch_size: int = DEFAULT_BATCH_SIZE
    trace: bool = True
    pose_rate: float = 10.0
    zstd_level: int = ZSTD_LEVEL

    def __post_init__(self) -> None:
        if not self.scenarios and not self.waypoints:
            raise ValueError("scenarios: give at least one scenario or waypoints file")
        for s in self.scenarios:
            if s not in ("paper", "complex", "random") and not _TURN.match(s):
                raise ValueError(
                    f"scenarios: unknown scenario {s!r}; choose paper, complex, random or "
                    "turn-<deg> (e.g. turn-135)"
                )
            m = _TURN.match(s)
            if m and not 0 <= float(m.group(1)) < 180:
                raise ValueError(f"scenarios: {s!r}: the turn must be in [0, 180) degrees")
        if len(set(self.scenarios)) != len(self.scenarios):
            raise ValueError("scenarios: a scenario is listed twice")
        if "random" in self.scenarios and not self.seeds:
            raise ValueError('seeds: the random scenario needs seeds (e.g. seeds = "0:1000")')
        if self.seeds and "random" not in self.scenarios:
            raise ValueError("seeds apply only to the random scenario, which is not in scenarios")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds: a seed is listed twice")
        if any(s < 0 for s in self.seeds):
            raise ValueError("seeds must be >= 0")
        if not self.controllers:
            raise ValueError("controllers: give at least one controller")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError("controllers: a controller is listed twice")
        for name in self.controllers:
            controllers.get(name)  # ValueError naming an unknown controller
        listed = dict(self.gains)
        for name, sets in self.gains:
            if name not in self.controllers:
                raise ValueError(f"gains: controller {name!r} is not in controllers")
            ctrl = controllers.get(name)
            k = len(ctrl.gain_names)
            if not sets:
                raise ValueError(f"gains: no gain set for controller {name!r}")
            for g in sets:
                if len(g) != k:
                    raise ValueError(
                        f"gains: controller {name!r} takes {k} gains "
                        f"({', '.join(ctrl.gain_names)}), got {len(g)}: {list(g)}"
                    )
                if not all(math.isfinite(v) for v in g):
                    raise ValueError(f"gains: controller {name!r}: gains must be finite: {g}")
        if len(listed) != len(self.gains):
            raise ValueError("gains: a controller is listed twice")
        tuned_for: dict[str, str] = {}
        for t in self.tuned:
            if t.controller not in self.controllers:
                raise ValueError(
                    f"tuned: {t.source} tunes controller {t.controller!r}, which is not in "
                    f"controllers ({', '.join(self.controllers)})"
                )
            if t.controller in tuned_for:
                raise ValueError(
                    f"tuned: two tuning summaries for controller {t.controller!r}: "
                    f"{tuned_for[t.controller]} and {t.source}"
                )
            tuned_for[t.controller] = t.source
            ctrl = controllers.get(t.controller)
            if len(t.gains) != len(ctrl.gain_names):
                raise ValueError(
                    f"tuned: {t.source}: controller {t.controller!r} takes "
                    f"{len(ctrl.gain_names)} gains ({', '.join(ctrl.gain_names)}), the summary "
                    f"has {len(t.gains)}"
                )
        if not self.dts or any(not (math.isfinite(d) and d > 0) for d in self.dts):
            raise ValueError(f"dt must be one or more finite numbers > 0 s, got {self.dts}")
        if not self.heading_offsets or not all(math.isfinite(h) for h in self.heading_offsets):
            raise ValueError(
                f"heading-offsets must be finite numbers (rad): {self.heading_offsets}"
            )
        if self.robot not in PRESETS:
            raise ValueError(f"robot: unknown preset {self.robot!r}; choose {', '.join(PRESETS)}")
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ValueError(f"batch-size must be an integer >= 1, got {self.batch_size!r}")
        if not (math.isfinite(self.pose_rate) and self.pose_rate >= 0):
            raise ValueError(f"pose-rate must be a number >= 0 Hz, got {self.pose_rate}")
        if not (math.isfinite(self.leg) and self.leg > 0):
            raise ValueError(f"leg must be a number > 0 mm, got {self.leg}")
        if not -7 <= self.zstd_level <= 22:
            raise ValueError(f"zstd-level must be in -7 … 22, got {self.zstd_level}")
        for d in self.dts:
            self.settings(d)  # checks tolerance, t_max, integrator
        for file in self.waypoints:
            if not os.path.isfile(file):
                raise ValueError(f"waypoints: file {file!r} does not exist")

    def settings(self, dt: float) -> SimSettings:
        return SimSettings(
            dt=float(dt), tolerance=self.tolerance, t_max=self.t_max, integrator=self.integrator
        )

    def polylines(self) -> list[tuple[str, Polyline, int | None]]:
        """(scenario, polyline, seed) of every path of the sweep, in order."""
        out: list[tuple[str, Polyline, int | None]] = []
        for s in self.scenarios:
            if s == "paper":
                out += [(p.name, p, None) for p in paths.paper_scenarios()]
            elif s == "complex":
                out.append(("complex", paths.complex_trajectory(), None))
            elif s == "random":
                for seed in self.seeds:
                    (p,) = paths.random_polylines(1, np.random.default_rng(seed), self.spec)
                    out.append(("random", Polyline(p.waypoints, name=f"random-seed{seed}"), seed))
            else:
                deg = float(_TURN.match(s).group(1))  # type: ignore[union-attr]
                p = paths.turn(deg, leg=self.leg)
                out.append((p.name, p, None))
        for file in self.waypoints:
            stem = os.path.splitext(os.path.basename(file))[0]
            p = paths.read_waypoints_csv(file)
            out.append((stem, Polyline(p.waypoints, name=stem), None))
        return out

    def gain_sets(self, controller: str) -> tuple[tuple[str, tuple[float, ...]], ...]:
        """(label, gains) of every gain set of ``controller`` (labels as
        :attr:`RunSpec.gain_set`): the listed sets or else the defaults, then the tuned set."""
        default = tuple(float(g) for g in controllers.get(controller).default_gains)
        listed = [tuple(g) for g in dict(self.gains).get(controller, (default,))]
        n_custom = sum(g != default for g in listed)
        sets, i = [], 0
        for g in listed:
            if g == default:
                sets.append(("default", g))
            else:
                i += 1
                sets.append(("custom" if n_custom == 1 else f"custom {i}", g))
        sets += [("tuned", t.gains) for t in self.tuned if t.controller == controller]
        return tuple(sets)

    def runs(self) -> list[RunSpec]:
        """Every run: for each path, controller, gain set, dt and heading offset, in order."""
        out: list[RunSpec] = []
        for scenario, poly, seed in self.polylines():
            for ctrl in self.controllers:
                for label, g in self.gain_sets(ctrl):
                    for dt in self.dts:
                        for off in self.heading_offsets:
                            out.append(
                                RunSpec(len(out), scenario, poly, ctrl, g, seed, dt, off, label)
                            )
        return out

    def to_options(self) -> dict[str, object]:
        """The configuration under the names of the TOML keys / CLI flags (None left out)."""
        base = self.spec_name.split(" ", 1)[0]
        if base not in RANDOM_SPECS:  # a custom spec: the sharp preset plus overrides
            base = "sharp"
        preset = RANDOM_SPECS[base]
        opts: dict[str, object] = {
            "name": self.name,
            "scenarios": list(self.scenarios),
            "waypoints": list(self.waypoints),
            "controllers": list(self.controllers),
            "gains": {c: [list(g) for g in sets] for c, sets in self.gains},
            "tuned": [t.source for t in self.tuned],
            "seeds": list(self.seeds),
            "spec": base,
            "leg": self.leg,
            "dt": list(self.dts),
            "heading-offsets": list(self.heading_offsets),
            "tolerance": self.tolerance,
            "t-max": self.t_max,
            "integrator": self.integrator,
            "robot": self.robot,
            "batch-size": self.batch_size,
            "trace": self.trace,
            "pose-rate": self.pose_rate,
            "zstd-level": self.zstd_level,
        }
        for key, mine, theirs in (
            ("n-waypoints", self.spec.n_waypoints, preset.n_waypoints),
            ("segment-length", self.spec.segment_length, preset.segment_length),
            ("turn-range", self.spec.turn_deg, preset.turn_deg),
        ):
            if tuple(mine) != tuple(theirs):
                opts[key] = list(mine)
        if "random" not in self.scenarios:
            del opts["spec"]
        return {k: v for k, v in opts.items() if v is not None}


def _toml_value(value: object) -> str:
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else "inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
        )
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def to_toml(config: SweepConfig) -> str:
    """The configuration as a TOML file that ``wpsim sweep`` reads back to the same sweep."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in config.to_options().items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- running


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What :func:`run_sweep` did: the file, the runs, robot-steps simulated, wall time (s),
    file size (bytes), runs that arrived."""

    path: str
    runs: int
    robot_steps: int
    seconds: float
    bytes: int
    arrived: int


class _ProgressSink:
    """Wraps a batch's trace sink (or none) to feed a :class:`Progress`."""

    def __init__(
        self,
        inner: object | None,
        progress: Progress,
        runs_before: int,
        steps_before: int,
        nominal_steps: np.ndarray,
    ) -> None:
        self._inner = inner
        self._p = progress
        self._runs_before = runs_before
        self._steps_before = steps_before
        self._nominal = nominal_steps
        self._n = nominal_steps.shape[0]
        self.rows = 0

    def record(self, step: int, robot: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        if self._inner is not None:
            self._inner.record(step, robot, fields)  # type: ignore[attr-defined]
        m = robot.shape[0]
        self.rows += m
        p = self._p
        if p.enabled and step % 16 == 0:
            running = float(np.minimum(1.0, (step + 1) / self._nominal[robot]).sum())
            done = self._n - m
            total = max(p.total, 1)
            p.update(
                self._runs_before + done,
                self._steps_before + self.rows,
                fraction=(self._runs_before + done + running) / total,
            )


def batches(runs: Sequence[RunSpec], batch_size: int) -> list[list[RunSpec]]:
    """Runs grouped by (controller, dt) in run order, each group cut into batches."""
    groups: dict[tuple[str, float], list[RunSpec]] = {}
    for r in runs:
        groups.setdefault((r.controller, r.dt), []).append(r)
    out = []
    for group in groups.values():
        out += [group[i : i + batch_size] for i in range(0, len(group), batch_size)]
    return out


def run_sweep(
    config: SweepConfig,
    out: str | os.PathLike[str],
    *,
    metadata: dict[str, str] | None = None,
    progress: Progress | None = None,
    overwrite_partial: bool = False,
) -> SweepResult:
    """Simulate every run of ``config`` and log it to ``out`` (written as ``out.partial`` and
    renamed when complete; see :class:`wpsim.logs.SweepLog`).

    Args:
        config: the sweep.
        out: the MCAP file to write.
        metadata: extra key/values for the log's ``wpsim`` metadata record (e.g. the command
            line); the configuration, wpsim version and git commit are always recorded.
        progress: a progress display (its total is set to the number of runs).
        overwrite_partial: replace a leftover ``out.partial``.

    Raises:
        ValueError: a bad path file or configuration, before anything is simulated.
        FileExistsError: ``out.partial`` exists and ``overwrite_partial`` is False.
    """
    from wpsim.logs import SweepLog

    runs = config.runs()
    robot = PRESETS[config.robot]
    groups = batches(runs, config.batch_size)
    md = provenance(config)
    md.update(metadata or {})
    if progress is None:
        progress = Progress(len(runs), enabled=False)
    progress.total = len(runs)
    t0 = time.perf_counter()
    done = 0
    steps_total = 0
    arrived = 0
    with SweepLog(
        out,
        metadata=md,
        trace=config.trace,
        pose_rate=config.pose_rate,
        zstd_level=config.zstd_level,
        overwrite_partial=overwrite_partial,
    ) as log:
        progress.update(0, 0, force=True)
        for b, group in enumerate(groups):
            ctrl = controllers.get(group[0].controller)
            dt = group[0].dt
            settings = config.settings(dt)
            polys = [r.polyline for r in group]
            pb = PathBatch.from_polylines(polys)
            heading = np.arctan2(pb.seg_sin[:, 1], pb.seg_cos[:, 1])
            offsets = np.array([r.heading_offset for r in group])
            heading = heading + offsets  # exact for an offset of 0
            start = Pose(pb.xy[:, 0, 0].copy(), pb.xy[:, 0, 1].copy(), heading)
            gains = np.array([r.gains for r in group], dtype=np.float64)
            if settings.t_max is not None:
                t_max = np.full(len(group), float(settings.t_max))
            else:
                t_max = defaults.TIME_FACTOR * pb.length / robot.v_ref + defaults.TIME_SLACK
            infos = [
                _run_info(r, b, lane, ctrl, settings, robot.v_ref, heading[lane], t_max[lane])
                for lane, r in enumerate(group)
            ]
            sink = log.begin_batch(b, infos, controller=ctrl.name, dt=dt)
            need_sink = config.trace or config.pose_rate > 0
            trace: object = sink if need_sink else False
            if progress.enabled:
                nominal = np.maximum(pb.length / max(robot.v_ref, 1e-9) / dt, 1.0)
                trace = _ProgressSink(
                    sink if need_sink else None, progress, done, steps_total, nominal
                )
            result = simulate(
                polys,
                ctrl,
                gains,
                robot=robot,
                settings=settings,
                start=start,
                trace=trace,  # type: ignore[arg-type]
            )
            log.end_batch(sink, result.run, dt=dt)
            done += len(group)
            steps_total += int((result.run.steps + 1).sum())
            arrived += int(result.run.arrived.sum())
            progress.update(done, steps_total, force=True)
        path = log.finish()
    progress.close()
    return SweepResult(
        path=path,
        runs=len(runs),
        robot_steps=steps_total,
        seconds=time.perf_counter() - t0,
        bytes=os.path.getsize(path),
        arrived=arrived,
    )


def _run_info(
    r: RunSpec,
    batch: int,
    lane: int,
    ctrl: controllers.Controller,
    settings: SimSettings,
    v_ref: float,
    heading: float,
    t_max: float,
) -> dict[str, object]:
    wp = r.polyline.waypoints
    return {
        "run": r.run,
        "batch": batch,
        "lane": lane,
        "scenario": r.scenario,
        "path": r.polyline.name,
        "controller": ctrl.name,
        "gain_names": list(ctrl.gain_names),
        "gains": list(r.gains),
        "gain_set": r.gain_set,
        "has_seed": r.seed is not None,
        "seed": 0 if r.seed is None else r.seed,
        "waypoints_x": wp[:, 0],
        "waypoints_y": wp[:, 1],
        "turn_angles": r.polyline.turn_angles,
        "path_length": r.polyline.length,
        "start_x": float(wp[0, 0]),
        "start_y": float(wp[0, 1]),
        "start_heading": float(heading),
        "dt": settings.dt,
        "tolerance": settings.tolerance,
        "t_max": float(t_max),
        "integrator": settings.integrator,
        "v_ref": v_ref,
    }


def git_commit() -> tuple[str, str]:
    """(commit, "true"/"false" for uncommitted changes) of the wpsim source tree, or
    ("unknown", "unknown") outside a git checkout."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        sha = subprocess.run(
            ["git", "-C", here, "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown", "unknown"
    return sha or "unknown", "true" if dirty else "false"


def provenance(config: SweepConfig) -> dict[str, str]:
    """Metadata of a sweep log: configuration (TOML and JSON), robot, version, git commit."""
    import dataclasses
    import json
    import platform

    import polars
    import zstandard

    from wpsim import __version__

    sha, dirty = git_commit()
    robot = PRESETS[config.robot]
    return {
        "wpsim_version": __version__,
        "git_commit": sha,
        "git_dirty": dirty,
        "config_toml": to_toml(config),
        "config_json": json.dumps(config.to_options(), sort_keys=True),
        "robot_json": json.dumps(dataclasses.asdict(robot), sort_keys=True),
        "runs": str(len(config.runs())),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "polars": polars.__version__,
        "zstandard": zstandard.__version__,
        "units": "lengths mm, angles rad, times s, velocities mm/s and rad/s",
    }
