"""A sweep's configuration: :class:`SweepConfig`, whose fields declare the keys of a sweep
file and the flags of ``wpsim sweep`` (:func:`wpsim.configfile.option`), and
:class:`SweepKeys`, the keys as given (a file, the flags, the one laid over the other).

Scenario names: ``paper`` (the paper's four trajectories: ``turn-45``, ``turn-90``,
``turn-135`` with legs of ``leg`` mm, and ``complex``), ``turn-<deg>`` (a turn of <deg>
degrees, legs of ``leg`` mm), ``complex``, ``random`` (one random polyline per seed, drawn
from ``spec`` with ``numpy.random.default_rng(seed)``, named ``random-seed<seed>`` as ``wpsim
run --scenario random --seed <seed>`` names it), and CSV files given by ``waypoints``
(scenario = file stem). Every run starts on its first waypoint facing the second, turned by
its heading offset (rad).

``leg`` and ``tolerance`` take one value or a list, like ``dt``: each turn trajectory is drawn
once per leg length (the complex trajectory, random polylines and CSV files have no leg and
are drawn once), and every run is repeated at each tolerance. With one leg length a turn's
path is named like its scenario (``turn-45``); with several, the path name carries the leg
(``turn-45-leg250``) while the scenario stays ``turn-45``. A run's leg is in its log either
way: its waypoints (``waypoints_x``, ``waypoints_y``) and ``path_length`` (twice the leg).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

from wpsim import configfile, controllers, defaults, distributed, paths
from wpsim.configfile import option
from wpsim.logs.mcapio import ZSTD_LEVEL
from wpsim.logs.schemas import trace_mode
from wpsim.options import CORRIDOR, RANDOM_SPECS, ROBOT, SETTINGS, SPEC_KEYS, T_MAX, in_group
from wpsim.paths import RandomPolylineSpec
from wpsim.realism import PRESETS as REALISM_PRESETS
from wpsim.robot import PAPER, Robot, check_step, check_usable, parse_robot
from wpsim.sim import INTEGRATORS
from wpsim.sweep.keys import (
    SEEDS_SYNTAX,
    Seeds,
    TunedGains,
    canonical_seeds,
    engine_keys,
    every_controller,
    gain_table,
    grouped,
    one_or_list,
    parse_seeds,
    random_spec,
    read_tuned,
    realism_written,
    robot_realism,
    robot_written,
    seeds_written,
)
from wpsim.sweep.plan import TURN, SweepPlan, turn_deg

__all__ = ["DEFAULT_BATCH_SIZE", "SCENARIOS", "SweepConfig", "SweepKeys", "to_toml"]

#: Built-in scenario names (``turn-<deg>`` is also accepted).
SCENARIOS: tuple[str, ...] = ("paper", "complex", "random", "turn-<deg>")
DEFAULT_BATCH_SIZE = 16384
_WORKERS, _SCHEDULER = engine_keys(
    "sweep", ", and --out a directory on a filesystem they all mount"
)
_OUT, _RUNS = "output", "runs"
#: The order of the keys in a sweep file that :meth:`SweepConfig.to_toml` writes (and a log
#: records), kept from before the keys were declared in the order of ``--help``; a key not
#: named here follows, in the order of the fields.
_WRITTEN_ORDER = (
    "name", "scenarios", "waypoints", "controllers", "gains", "tuned", "seeds", "spec", "leg",
    "dt", "heading-offsets", "tolerance", "t-max", "integrator", "corridor", "robot",
    "batch-size", "trace", "pose-rate", "zstd-level", "n-waypoints", "segment-length",
    "turn-range", "robot-models", "realism", "noise-seed", "out", "allow-large",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class SweepConfig(SweepPlan):
    """A sweep. Units: mm, s, rad, Hz.

    Each field but ``spec_name`` is a key of a sweep file and a flag of ``wpsim sweep``,
    declared once by its :func:`~wpsim.configfile.option` (type, default, help text with the
    unit, key and flag); the key is the field's name with ``-`` for ``_`` unless it says
    otherwise (``dts`` is ``dt``). Read one from a sweep file with :meth:`from_toml`, write one
    with :meth:`to_toml`; the two round-trip. Besides the help texts:

    - ``gains`` holds, per controller, its gain sets (a set equal to the controller's defaults
      is labelled ``default``, else ``custom``); ``tuned`` point A of tuning summaries, each
      run in addition to the controller's other gain sets, labelled ``tuned``.
    - ``seeds`` is a range (kept lazy, so that counting a huge one costs nothing) or a tuple;
      consecutive seeds are stored as a range.
    - ``spec`` is the distribution of random polylines (keys ``spec``, ``n-waypoints``,
      ``segment-length``, ``turn-range``), ``spec_name`` how it was chosen (for the log).
    - ``robot_models`` repeat every run under each model (outermost: the ideal runs keep the
      ids of the sweep without the axis); ``realism`` holds (parameter, value) overrides of
      every model but ideal; each run's noise is keyed by ``noise_seed`` and its id, so it
      does not depend on the batch size (with ``common_noise``, by its noise id instead: the
      same for every controller and gain set on one path, heading, dt and tolerance).
    - ``out``, ``workers`` and ``scheduler`` say where the work goes, not what it is: the
      log's recorded configuration leaves them out.
    """

    out: str | None = option(
        None,
        "the log: one MCAP file (a name ending in .mcap, written by this process), or a shard "
        "directory (any other name: one MCAP shard per task and a manifest; what --workers and "
        "--scheduler write); default data/runs/<name>.mcap, or data/runs/<name>/ with --workers "
        "or --scheduler",
        metavar="FILE.mcap|DIR",
        group=_OUT,
        record="never",
    )
    name: str = option(
        "sweep", "sweep name (default: the sweep file's stem, else 'sweep')", group=_OUT
    )
    description: str = option(
        "",
        "what the sweep is for, in a sentence; the log records it with the configuration "
        "(default none)",
        metavar="TEXT",
        group=_OUT,
        record="changed",
    )
    trace: str = option(
        "full",
        "the per-step trace logged: every step (full, the default; --trace alone), every K-th "
        "step of each run (every:K), or none (per-leg statistics, metrics and poses only)",
        parse=lambda v: trace_mode(v)[0],
        metavar="full|every:K|none",
        nargs="?",
        const="full",
        group=_OUT,
    )
    pose_rate: float = option(
        10.0,
        "rate of the Foxglove pose topics, Hz of simulation time; 0 for none (default 10)",
        parse=configfile.nonnegative,
        metavar="HZ",
        group=_OUT,
    )
    zstd_level: int = option(
        ZSTD_LEVEL,
        f"zstd level of the log's chunks (default {ZSTD_LEVEL}: zstd's fast mode, which "
        "compresses and decompresses about twice as fast as level 1 for ~14 %% larger files)",
        parse=configfile.whole,
        metavar="N",
        group=_OUT,
    )
    scenarios: tuple[str, ...] = option(
        ("paper",),
        "paper (turn-45, turn-90, turn-135, complex), turn-<deg>, complex, random (default paper)",
        parse=configfile.names,
        metavar="NAME[,NAME...]",
        group=_RUNS,
    )
    waypoints: tuple[str, ...] = option(
        (),
        "CSV files of waypoints (header x,y in mm, or x_m,y_m in metres; other columns are "
        "ignored), one more scenario each",
        parse=configfile.names,
        metavar="FILE[,FILE...]",
        group=_RUNS,
    )
    controllers: tuple[str, ...] = option(
        ("standard", "new"),
        "controllers: standard (eq. 6), new (eq. 8), switching, pure_pursuit, rpp, stanley, "
        "module:Class, or 'all' (every built-in and entry point) (default standard,new)",
        parse=configfile.names,
        build=every_controller,
        metavar="NAME[,NAME...]",
        group=_RUNS,
    )
    gains: tuple[tuple[str, tuple[tuple[float, ...], ...]], ...] = option(
        (),
        "a gain set of a controller; repeat for more sets (default: each controller's default "
        "gains, the paper's point A)",
        parse=gain_table,
        build=grouped,
        write=lambda gains: {c: [list(g) for g in sets] for c, sets in gains},
        action="append",
        metavar="CONTROLLER=G1,G2,...",
        group=_RUNS,
    )
    tuned: tuple[TunedGains, ...] = option(
        (),
        "tuning summaries written by `wpsim tune` (at most one per controller): each "
        "controller is also run with its tuned gains (point A), labelled 'tuned' in the log",
        parse=configfile.names,
        build=lambda files: tuple(read_tuned(f) for f in files),
        write=lambda tuned: [t.source for t in tuned],
        metavar="SUMMARY.json[,...]",
        group=_RUNS,
    )
    seeds: Seeds = option(
        (),
        f"seeds of the random scenario, one polyline each: {SEEDS_SYNTAX} (0:100 is seeds 0 to 99)",
        parse=parse_seeds,
        write=seeds_written,
        metavar="START:STOP|S1,S2,...",
        group=_RUNS,
    )
    spec: RandomPolylineSpec = option(paths.SHARP, keys=in_group(SPEC_KEYS, _RUNS))
    spec_name: str = "sharp"
    legs: tuple[float, ...] = option(
        (defaults.TURN_LEG,),
        "leg lengths of the turn trajectories (turn-<deg> and the turns of paper), mm; each "
        f"turn is run at each (default {defaults.TURN_LEG:g})",
        name="leg",
        parse=configfile.positive_floats,
        write=one_or_list,
        metavar="MM[,MM...]",
        group=_RUNS,
    )
    heading_offsets: tuple[float, ...] = option(
        (0.0,),
        "start-heading offsets from the first segment, rad; every run is repeated at each "
        "(default 0)",
        parse=configfile.floats,
        metavar="RAD[,RAD...]",
        group=_RUNS,
    )
    dts: tuple[float, ...] = option(
        (defaults.DT,),
        f"time steps, s; every run is repeated at each (default {defaults.DT:g})",
        name="dt",
        parse=configfile.positive_floats,
        metavar="S[,S...]",
        group=SETTINGS,
    )
    tolerances: tuple[float, ...] = option(
        (defaults.TOLERANCE,),
        "waypoint tolerances d_T of eq. 11, mm; every run is repeated at each "
        f"(default {defaults.TOLERANCE:g})",
        name="tolerance",
        parse=configfile.positive_floats,
        write=one_or_list,
        metavar="MM[,MM...]",
        group=SETTINGS,
    )
    t_max: float | None = option(None, like=T_MAX)
    integrator: str = option(
        defaults.INTEGRATOR,
        f"posture update (default {defaults.INTEGRATOR})",
        choices=INTEGRATORS,
        group=SETTINGS,
    )
    corridor: float = option(CORRIDOR.default, like=CORRIDOR, group=SETTINGS)
    robot: Robot = option(
        PAPER,
        like=ROBOT,
        group=SETTINGS,
        build=lambda v: parse_robot(v).robot,
        write=robot_written,
    )
    robot_models: tuple[str, ...] = option(
        ("ideal",),
        "robot models, a sweep axis: ideal (the paper's), realistic (an e-puck-like robot: "
        "actuators, odometry, timing; docs/realism.md) (default ideal)",
        parse=configfile.names,
        metavar="NAME[,NAME...]",
        group=SETTINGS,
        record="changed",
    )
    realism: tuple[tuple[str, object], ...] = option(
        (),
        "robot-model parameters overriding every model but ideal, e.g. latency=0,slip-sigma=0.1 "
        "(the keys of the sweep file's realism table)",
        parse=configfile.realism_table,
        write=realism_written,
        metavar="KEY=VALUE[,KEY=VALUE...]",
        group=SETTINGS,
        record="changed",
    )
    noise_seed: int = option(
        0,
        "seed of the robot models' noise (with each run's id; default 0)",
        parse=lambda v: configfile.whole(v, 0),
        metavar="N",
        group=SETTINGS,
        record="changed",
    )
    common_noise: bool = option(
        False,
        "common random numbers: every controller and gain set on the same path, start heading, "
        "dt and tolerance draws the same noise under a robot model, so that differences "
        "between controllers are paired (default: each run's own noise, keyed by its id)",
        parse=configfile.boolean,
        action="store_true",
        group=SETTINGS,
        record="changed",
    )
    batch_size: int = option(
        DEFAULT_BATCH_SIZE,
        f"at most N runs per simulation batch (default {DEFAULT_BATCH_SIZE}); batches are also "
        "cut to about 2 s of work each, the task a worker runs and the shard it writes",
        parse=lambda v: configfile.whole(v, 1),
        metavar="N",
        group=SETTINGS,
    )
    allow_large: bool = option(
        False,
        "start the sweep even if its estimated cost (robot-steps, log size, memory) passes the "
        "limits of this machine (wpsim.budget)",
        parse=configfile.boolean,
        action="store_true",
        group=SETTINGS,
        record="changed",
    )
    workers: int | None = option(None, like=_WORKERS)
    scheduler: str | None = option(None, like=_SCHEDULER)

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", canonical_seeds(self.seeds))
        object.__setattr__(self, "trace", trace_mode(self.trace)[0])  # ValueError if bad
        self.engine  # noqa: B018 (checks workers and scheduler)
        self._check_paths()
        self._check_controllers()
        if not self.dts or any(not (math.isfinite(d) and d > 0) for d in self.dts):
            raise ValueError(f"dt must be one or more finite numbers > 0 s, got {self.dts}")
        if not self.heading_offsets or not all(math.isfinite(h) for h in self.heading_offsets):
            raise ValueError(
                f"heading-offsets must be finite numbers (rad): {self.heading_offsets}"
            )
        if not isinstance(self.robot, Robot):
            raise ValueError(f"robot must be a wpsim.robot.Robot, got {self.robot!r}")
        check_usable(self.robot)
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ValueError(f"batch-size must be an integer >= 1, got {self.batch_size!r}")
        if not (math.isfinite(self.pose_rate) and self.pose_rate >= 0):
            raise ValueError(f"pose-rate must be a number >= 0 Hz, got {self.pose_rate}")
        if not self.legs or not all(math.isfinite(v) and v > 0 for v in self.legs):
            raise ValueError(f"leg must be one or more numbers > 0 mm, got {self.legs}")
        if len(set(self.legs)) != len(self.legs):
            raise ValueError(f"leg: a leg length is listed twice: {self.legs}")
        if not self.tolerances:
            raise ValueError("tolerance: give at least one waypoint tolerance (mm)")
        if len(set(self.tolerances)) != len(self.tolerances):
            raise ValueError(f"tolerance: a tolerance is listed twice: {self.tolerances}")
        if not -7 <= self.zstd_level <= 22:
            raise ValueError(f"zstd-level must be in -7 … 22, got {self.zstd_level}")
        if self.out is not None and not (isinstance(self.out, str) and self.out):
            raise ValueError(f"out must be a file or directory name, got {self.out!r}")
        for d in self.dts:
            for tol in self.tolerances:
                self.settings(d, tol)  # checks tolerance, t_max, integrator
        self._check_models()
        for d in self.dts:
            for tol in self.tolerances:
                for m in self.models():
                    try:
                        check_step(self.robot, d, tol, m.control_period)
                    except ValueError as exc:
                        raise ValueError(f"dt: {exc}") from None
        for file in self.waypoints:
            if not os.path.isfile(file):
                raise ValueError(f"waypoints: file {file!r} does not exist")
            poly = paths.read_waypoints_csv(file)
            for tol in self.tolerances:
                paths.check_reachable(poly, tol)

    def _check_paths(self) -> None:
        if not self.scenarios and not self.waypoints:
            raise ValueError("scenarios: give at least one scenario or waypoints file")
        for s in self.scenarios:
            if s not in ("paper", "complex", "random") and not TURN.match(s):
                raise ValueError(
                    f"scenarios: unknown scenario {s!r}; choose paper, complex, random or "
                    "turn-<deg> (e.g. turn-135)"
                )
            if not 0 <= turn_deg(s, 0.0) < 180:
                raise ValueError(f"scenarios: {s!r}: the turn must be in [0, 180) degrees")
        if len(set(self.scenarios)) != len(self.scenarios):
            raise ValueError("scenarios: a scenario is listed twice")
        seeds = self.seeds
        if "random" in self.scenarios and not seeds:
            raise ValueError('seeds: the random scenario needs seeds (e.g. seeds = "0:1000")')
        if seeds and "random" not in self.scenarios:
            raise ValueError("seeds apply only to the random scenario, which is not in scenarios")
        if isinstance(seeds, tuple) and len(set(seeds)) != len(seeds):
            raise ValueError("seeds: a seed is listed twice")
        if seeds and (seeds.start if isinstance(seeds, range) else min(seeds)) < 0:
            raise ValueError("seeds must be >= 0")

    def _check_models(self) -> None:
        if not self.robot_models:
            raise ValueError("robot-models: give at least one robot model (e.g. ideal)")
        if len(set(self.robot_models)) != len(self.robot_models):
            raise ValueError(f"robot-models: a model is listed twice: {list(self.robot_models)}")
        for name in self.robot_models:
            if name not in REALISM_PRESETS:
                raise ValueError(
                    f"robot-models: unknown robot model {name!r}; choose "
                    f"{', '.join(REALISM_PRESETS)}"
                )
        if self.realism and all(n == "ideal" for n in self.robot_models):
            raise ValueError("realism: applies only to robot models other than ideal")
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, int):
            raise ValueError(f"noise-seed must be a whole number >= 0, got {self.noise_seed!r}")
        try:
            models = self.models()
            for m in models:
                for d in self.dts:
                    m.timing(d)
        except ValueError as exc:
            raise ValueError(f"realism: {exc}") from None

    def _check_controllers(self) -> None:
        if not self.controllers:
            raise ValueError("controllers: give at least one controller")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError("controllers: a controller is listed twice")
        for name in self.controllers:
            controllers.get(name)  # ValueError naming an unknown controller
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
        if len(dict(self.gains)) != len(self.gains):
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

    # ----------------------------------------------------------------------- files

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> SweepConfig:
        """The sweep of the sweep file ``path`` (its name defaults to the file's stem).

        Raises:
            ValueError: a missing or malformed file, an unknown key (the message lists the
                keys), a bad value (naming the file and the key) or a bad combination.
        """
        stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
        return SweepKeys.from_toml(path).config(default_name=stem)

    @classmethod
    def from_mapping(
        cls, table: Mapping[str, object], *, source: str = "", name: str = "sweep"
    ) -> SweepConfig:
        """The sweep of a parsed sweep file ``table`` (``name`` unless it has a name key)."""
        return SweepKeys.from_mapping(table, source=source).config(default_name=name)

    @classmethod
    def from_keys(cls, keys: SweepKeys, *, default_name: str = "sweep") -> SweepConfig:
        """The sweep of ``keys``, the defaults filling the keys not given. Raises ValueError
        naming the problem (before any simulation)."""
        ranges = (keys.n_waypoints, keys.segment_length, keys.turn_range)
        if "random" not in keys.value("scenarios"):
            given = [k.name for k in SPEC_KEYS if getattr(keys, k.dest) is not None]
            if given:
                raise ValueError(
                    f"{', '.join(given)}: apply only to the random scenario, not in scenarios"
                )
        spec, spec_name = random_spec(keys.spec, *ranges)
        name = default_name if keys.name is None else keys.name
        given = dict(spec=spec, spec_name=spec_name, name=name)
        platform = parse_robot(keys.value("robot"))
        if any(m != "ideal" for m in keys.value("robot_models")):
            given["realism"] = robot_realism(platform, keys.value("realism"))
        return cls(**configfile.built(cls, keys, **given))

    def to_options(self, *, record: bool = False) -> dict[str, object]:
        """The configuration under the names of the keys (and flags), None left out; with
        ``record``, as a log records it (without where the work goes)."""
        base = self.spec_name.split(" ", 1)[0]
        if base not in RANDOM_SPECS:  # a custom spec: the sharp preset plus overrides
            base = "sharp"
        preset = RANDOM_SPECS[base]
        spec: dict[str, object] = {"spec": base} if "random" in self.scenarios else {}
        for key, mine, theirs in (
            ("n-waypoints", self.spec.n_waypoints, preset.n_waypoints),
            ("segment-length", self.spec.segment_length, preset.segment_length),
            ("turn-range", self.spec.turn_deg, preset.turn_deg),
        ):
            if tuple(mine) != tuple(theirs):
                spec[key] = list(mine)
        return configfile.options_of(self, record=record, order=_WRITTEN_ORDER, extra=spec)

    def to_toml(self, *, record: bool = False) -> str:
        """The configuration as a sweep file that :meth:`from_toml` reads back equal (with
        ``record``: as a log records it, :meth:`to_options`)."""
        options = self.to_options(record=record).items()
        return "".join(f"{k} = {configfile.toml_value(v)}\n" for k, v in options)

    @property
    def output(self) -> str:
        """The log: :attr:`out`; else ``data/runs/<name>.mcap`` (one file) in this process, or
        the shard directory ``data/runs/<name>`` when :attr:`workers` or :attr:`scheduler`
        asks for a cluster (a distributed sweep writes one shard per task)."""
        if self.out:
            return self.out
        if not self.engine.automatic:
            return os.path.join("data", "runs", self.name)
        return os.path.join("data", "runs", f"{self.name}.mcap")

    @property
    def engine(self) -> distributed.Engine:
        """Where the sweep runs (:mod:`wpsim.distributed`)."""
        return distributed.Engine(workers=self.workers, scheduler=self.scheduler)


def to_toml(config: SweepConfig) -> str:
    """:meth:`SweepConfig.to_toml` (kept for scripts)."""
    return config.to_toml()


class SweepKeys(configfile.keys_of(SweepConfig, "SweepKeys")):  # type: ignore[misc]
    """The keys of a sweep file as given, each parsed and checked on its own; None = not
    given. One field per key of :class:`SweepConfig` (the key with ``_`` for ``-``, the
    ``dest`` of its flag): a file and the flags each give a :class:`SweepKeys`,
    :meth:`merged` lays the flags over the file, and :meth:`config` checks the whole and
    builds the :class:`SweepConfig`."""

    __slots__ = ()
    FILE = "sweep file"

    def merged(self, over: SweepKeys) -> SweepKeys:
        """These keys with those given in ``over`` laid on top (``over`` wins where it is not
        None; a workers or scheduler given replaces both). When ``over`` narrows
        ``controllers`` without giving ``gains`` or ``tuned``, the gain sets and tuning
        summaries of the controllers left out are dropped, so that ``wpsim sweep FILE
        --controllers new`` runs the file's sweep for ``new`` alone."""
        merged = configfile.Keys.merged(self, over)
        kept = over.controllers
        if kept is None or "all" in kept:
            return merged
        narrowed = {}
        if over.gains is None and self.gains:
            narrowed["gains"] = tuple((c, g) for c, g in self.gains if c in kept)
        if over.tuned is None and self.tuned:
            narrowed["tuned"] = tuple(f for f in self.tuned if read_tuned(f).controller in kept)
        return dataclasses.replace(merged, **narrowed)

    def config(self, *, default_name: str = "sweep") -> SweepConfig:
        """The :class:`SweepConfig` of these keys (:meth:`SweepConfig.from_keys`)."""
        return SweepConfig.from_keys(self, default_name=default_name)

    def to_argv(self) -> list[str]:
        """The flags of ``wpsim sweep`` that give these keys (those given), so that a sweep
        file's keys (or a log's recorded configuration) become a command that runs from any
        directory. Nothing is read (``tuned`` files stay names)."""
        words: list[str] = []
        for k in self.flags():
            value = getattr(self, k.dest)
            if value is None:
                continue
            flag = f"--{k.name}"
            if isinstance(value, bool):
                words += [flag] if value else []
            elif k.name == "realism":
                words += [flag, ",".join(f"{n.replace('_', '-')}={_word(v)}" for n, v in value)]
            elif k.name == "gains":
                for name, g in value:
                    words += [flag, f"{name}=" + ",".join(_word(v) for v in g)]
            elif k.name == "robot":
                words += [flag, _robot_word(parse_robot(value))]
            elif isinstance(value, range) and len(value) > 2:
                words += [flag, f"{value.start}:{value.stop}"]
            elif isinstance(value, range | tuple | list):
                words += [flag, ",".join(_word(v) for v in value)]
            else:
                words += [flag, _word(value)]
        return words


def _word(value: object) -> str:
    """A value as a flag's text: floats exactly (``repr``: 1e-12, 0.03), the rest as text."""
    return repr(value) if isinstance(value, float) else str(value)


def _robot_word(platform: object) -> str:
    """``--robot``'s text for a platform: as it was given, else its preset's name, else the
    paper preset with every parameter set (``paper,wheel-track=160,...``)."""
    from wpsim.robot import PARAMETERS, label

    spec = getattr(platform, "spec", "")
    if spec:
        return spec
    robot = platform.robot  # type: ignore[attr-defined]
    name = label(robot)
    if name != "custom":
        return name
    return "paper," + ",".join(f"{p.key}={_word(getattr(robot, p.name))}" for p in PARAMETERS)
