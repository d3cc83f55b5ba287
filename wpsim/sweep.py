"""Sweeps: many runs, simulated in batches and logged to one MCAP file.

A sweep is the product scenarios (× seeds for random polylines, × leg lengths for the turn
trajectories) × controllers × gain sets × time steps × waypoint tolerances × start-heading
offsets. :class:`SweepConfig` describes it and reads itself from a
sweep file (:meth:`SweepConfig.from_toml`; the keys, :class:`SweepKeys`, are the flags of
``wpsim sweep`` without the dashes, see :mod:`wpsim.commands.sweep`), :meth:`SweepConfig.cost`
estimates what it would cost (:mod:`wpsim.budget`), :meth:`SweepConfig.runs` lists the runs with
their ids, and :func:`run_sweep` simulates them — one :func:`wpsim.sim.simulate` call per
batch (:func:`plan`: runs sharing a controller, a time step and a tolerance, at most
``batch_size`` and about :data:`TASK_SECONDS` of work, fixed by the sweep file alone) — and logs
everything with :class:`wpsim.logs.SweepLog`: into one ``.mcap`` file in this process, or as one
shard per batch into a directory (:mod:`wpsim.logs.shards`), in this process or on a Dask
cluster (:mod:`wpsim.distributed`, keys ``workers`` and ``scheduler``). Runs, numbers and tables
are the same bit for bit whichever way.

Scenario names: ``paper`` (the paper's four trajectories: ``turn-45``, ``turn-90``,
``turn-135`` with legs of ``leg`` mm, and ``complex``), ``turn-<deg>`` (a turn of <deg> degrees,
legs of ``leg`` mm),
``complex``, ``random`` (one random polyline per seed, drawn from ``spec`` with
``numpy.random.default_rng(seed)``, named ``random-seed<seed>`` as ``wpsim run --scenario random
--seed <seed>`` names it), and CSV files given by ``waypoints`` (scenario = file stem).

Every run starts on its first waypoint facing the second, turned by its heading offset (rad).

``leg`` and ``tolerance`` take one value or a list, like ``dt``: each turn trajectory is drawn
once per leg length (the complex trajectory, random polylines and CSV files have no leg and are
drawn once), and every run is repeated at each tolerance. With one leg length a turn's path is
named like its scenario (``turn-45``); with several, the path name carries the leg
(``turn-45-leg250``) while the scenario stays ``turn-45``. A run's leg is in its log either way:
its waypoints (``waypoints_x``, ``waypoints_y``) and ``path_length`` (twice the leg).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wpsim import budget, configfile, controllers, defaults, distributed, paths
from wpsim.controllers import compiled_law
from wpsim.errors import Pose
from wpsim.kernel import engine as kernel
from wpsim.kernel import fmath
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.logs import robot_fields
from wpsim.logs.mcapio import ZSTD_LEVEL
from wpsim.logs.schemas import trace_mode
from wpsim.metrics import RunMetrics
from wpsim.paths import PathBatch, Polyline, RandomPolylineSpec
from wpsim.progress import Progress
from wpsim.realism import IDEAL, Realism
from wpsim.realism import PARAMETERS as REALISM_PARAMETERS
from wpsim.realism import PRESETS as REALISM_PRESETS
from wpsim.realism import model as realism_model
from wpsim.robot import PRESETS, Robot
from wpsim.sim import INTEGRATORS, SimSettings, simulate

if TYPE_CHECKING:
    from wpsim.logs import BatchSink, SweepLog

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
        tolerance: waypoint tolerance d_T of eq. 11, mm.
        gain_set: where the gains come from: ``default`` (the controller's documented
            defaults), ``tuned`` (point A of a tuning summary, :attr:`SweepConfig.tuned`) or
            ``custom`` (listed in :attr:`SweepConfig.gains`; ``custom 1``, ``custom 2``, … when
            a controller has several). Tables group runs by controller and gain set.
        robot_model: the robot model (:mod:`wpsim.realism`); its noise is keyed by ``run``.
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
    tolerance: float = defaults.TOLERANCE
    robot_model: Realism = IDEAL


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


#: Seeds of the random scenario: a range (``seeds = "0:1000"``, listed lazily) or a tuple.
Seeds = range | tuple[int, ...]
#: Seed lists longer than this are written to TOML as ``"START:STOP"`` (a range) or in full.
_SEEDS_LISTED = 100_000


def _canonical_seeds(seeds: Sequence[int]) -> Seeds:
    """``seeds`` as a range if they are consecutive and ascending (so that a list and the range
    it spells compare equal), else as a tuple. A range of step 1 is never listed."""
    if isinstance(seeds, range):
        if seeds.step == 1 or len(seeds) <= 1:
            return range(seeds.start, seeds.start + len(seeds)) if len(seeds) else ()
        if len(seeds) > _SEEDS_LISTED:
            raise ValueError("seeds: a range with a step other than 1 is not supported")
    out = tuple(int(s) for s in seeds)
    if out and all(b == a + 1 for a, b in itertools.pairwise(out)):
        return range(out[0], out[-1] + 1)
    return out


def parse_seeds(value: object) -> Seeds:
    """Seeds from ``START:STOP`` (STOP excluded), comma-separated integers, a TOML array of
    integers or one integer. A range stays a range (``"0:1000000000000"`` costs nothing)."""
    usage = f"expected START:STOP (STOP excluded) or comma-separated integers, got {value!r}"
    if isinstance(value, list | tuple):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise ValueError(usage)
        return _canonical_seeds(value)
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ValueError(usage)
    text = str(value).strip()
    try:
        if ":" in text:
            lo, hi = (int(v) for v in text.split(":"))
            bounds: tuple[int, int] | None = (lo, hi)
        else:
            bounds = None
            listed = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(usage) from None
    if bounds is None:
        return _canonical_seeds(listed)
    if bounds[1] <= bounds[0]:
        raise ValueError(f"seed range {text!r} is empty (STOP <= START)")
    return range(*bounds)


def _gain_table(value: object) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """``[gains]`` of a sweep file: controller = one gain list or a list of them."""
    if not isinstance(value, dict):
        raise ValueError("expected a table: controller = [g1, g2, ...] or [[...], [...]]")
    out = []
    for name, sets in value.items():
        if not isinstance(sets, list) or not sets:
            raise ValueError(f"{name}: expected a list of numbers or of lists")
        for g in sets if isinstance(sets[0], list) else [sets]:
            if not isinstance(g, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in g
            ):
                raise ValueError(f"{name}: expected lists of numbers, got {g!r}")
            out.append((str(name), tuple(float(v) for v in g)))
    return tuple(out)


def random_spec(
    name: str | None,
    n_waypoints: tuple[float, ...] | None = None,
    segment_length: tuple[float, ...] | None = None,
    turn_range: tuple[float, ...] | None = None,
) -> tuple[RandomPolylineSpec, str]:
    """The distribution of random polylines: the preset ``name`` (default ``sharp``) with the
    given (min, max) ranges replaced, and how it was chosen (``"sharp"``, ``"sharp
    (modified)"``). Raises ValueError naming the bad range."""
    base_name = name or "sharp"
    base = RANDOM_SPECS[base_name]
    n_wp = base.n_waypoints
    if n_waypoints is not None:
        lo, hi = n_waypoints
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"n-waypoints must be whole numbers, got {lo:g},{hi:g}")
        n_wp = (int(lo), int(hi))
    seg = base.segment_length if segment_length is None else segment_length
    turn = base.turn_deg if turn_range is None else turn_range
    try:
        spec = RandomPolylineSpec(
            n_waypoints=n_wp,
            segment_length=(float(seg[0]), float(seg[1])),
            turn_deg=(float(turn[0]), float(turn[1])),
        )
    except ValueError as exc:
        raise ValueError(f"random scenario: {exc}") from None
    return spec, base_name if spec == base else f"{base_name} (modified)"


def _trace(value: object) -> str:
    """``trace``: "full", "every:K", "none", or true/false (full/none)."""
    return trace_mode(value)[0]


def _whole_at_least_1(value: object) -> int:
    return configfile.whole(value, 1)


def _whole(value: object) -> int:
    return configfile.whole(value)


@dataclass(frozen=True, slots=True)
class SweepKeys:
    """The keys of a sweep file, each parsed and checked on its own; None = not given.

    The fields are the keys with ``-`` written ``_`` (and the ``dest`` of the flags of
    ``wpsim sweep``, which sets the same values): a file and the flags each give a
    :class:`SweepKeys`, :meth:`merged` lays the flags over the file, and :meth:`config` checks
    the whole and builds the :class:`SweepConfig`. ``gains`` holds (controller, gains) pairs in
    the order given, ``tuned`` the files of the tuning summaries. The field order is that of
    the flags in ``wpsim sweep --help``.
    """

    out: str | None = None
    name: str | None = None
    trace: str | None = None
    pose_rate: float | None = None
    zstd_level: int | None = None
    scenarios: tuple[str, ...] | None = None
    waypoints: tuple[str, ...] | None = None
    controllers: tuple[str, ...] | None = None
    gains: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    tuned: tuple[str, ...] | None = None
    seeds: Seeds | None = None
    spec: str | None = None
    n_waypoints: tuple[float, ...] | None = None
    segment_length: tuple[float, ...] | None = None
    turn_range: tuple[float, ...] | None = None
    leg: tuple[float, ...] | None = None
    heading_offsets: tuple[float, ...] | None = None
    dt: tuple[float, ...] | None = None
    tolerance: tuple[float, ...] | None = None
    t_max: float | None = None
    integrator: str | None = None
    corridor: float | None = None
    robot: str | None = None
    robot_models: tuple[str, ...] | None = None
    realism: tuple[tuple[str, object], ...] | None = None
    noise_seed: int | None = None
    batch_size: int | None = None
    allow_large: bool | None = None
    workers: int | None = None
    scheduler: str | None = None

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The keys of a sweep file (the long flags of ``wpsim sweep`` without dashes, but for
        ``--force`` and ``--progress``)."""
        return tuple(f.name.replace("_", "-") for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, table: Mapping[str, object], *, source: str = "") -> SweepKeys:
        """The keys of ``table`` (a parsed sweep file), each checked; ``source`` names the
        file in errors. Raises ValueError for an unknown key (listing the keys) or a bad
        value (naming the file and the key)."""
        t = configfile.Table(table, cls.keys(), source)
        c = configfile
        two = functools.partial(c.floats, count=2)
        return cls(
            out=t.get("out", c.text),
            name=t.get("name", c.text),
            trace=t.get("trace", _trace),
            pose_rate=t.get("pose-rate", c.nonnegative),
            zstd_level=t.get("zstd-level", _whole),
            scenarios=t.get("scenarios", c.names),
            waypoints=t.get("waypoints", c.names),
            controllers=t.get("controllers", c.names),
            gains=t.get("gains", _gain_table),
            tuned=t.get("tuned", c.names),
            seeds=t.get("seeds", parse_seeds),
            spec=t.get("spec", c.choice(sorted(RANDOM_SPECS))),
            n_waypoints=t.get("n-waypoints", two),
            segment_length=t.get("segment-length", two),
            turn_range=t.get("turn-range", two),
            leg=t.get("leg", c.positive_floats),
            heading_offsets=t.get("heading-offsets", c.floats),
            dt=t.get("dt", c.positive_floats),
            tolerance=t.get("tolerance", c.positive_floats),
            t_max=t.get("t-max", c.positive),
            integrator=t.get("integrator", c.choice(INTEGRATORS)),
            corridor=t.get("corridor", c.nonnegative),
            robot=t.get("robot", c.choice(sorted(PRESETS))),
            robot_models=t.get("robot-models", c.names),
            realism=t.get("realism", c.realism_table),
            noise_seed=t.get("noise-seed", _whole),
            batch_size=t.get("batch-size", _whole_at_least_1),
            allow_large=t.get("allow-large", c.boolean),
            workers=t.get("workers", distributed.parse_workers),
            scheduler=t.get("scheduler", distributed.parse_scheduler),
        )

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> SweepKeys:
        """The keys of the sweep file ``path`` (see :meth:`from_mapping`)."""
        return cls.from_mapping(configfile.read_toml(path, "sweep file"), source=os.fspath(path))

    def merged(self, over: SweepKeys) -> SweepKeys:
        """These keys with those given in ``over`` laid on top (``over`` wins where it is not
        None). When ``over`` narrows ``controllers`` without giving ``gains`` or ``tuned``,
        the gain sets and tuning summaries of the controllers left out are dropped, so that
        ``wpsim sweep FILE --controllers new`` runs the file's sweep for ``new`` alone."""
        values = {
            f.name: getattr(self, f.name)
            if getattr(over, f.name) is None
            else getattr(over, f.name)
            for f in dataclasses.fields(self)
        }
        if over.workers is not None or over.scheduler is not None:  # one engine: the last given
            values["workers"], values["scheduler"] = over.workers, over.scheduler
        kept = over.controllers
        if kept is not None and "all" not in kept:
            if over.gains is None and self.gains:
                values["gains"] = tuple((c, g) for c, g in self.gains if c in kept)
            if over.tuned is None and self.tuned:
                values["tuned"] = tuple(f for f in self.tuned if read_tuned(f).controller in kept)
        return SweepKeys(**values)

    def config(self, *, default_name: str = "sweep") -> SweepConfig:
        """The :class:`SweepConfig` of these keys, the defaults filling the keys not given.
        Raises ValueError naming the problem (before any simulation)."""
        scenarios = ("paper",) if self.scenarios is None else self.scenarios
        if "random" not in scenarios:
            given = [
                key
                for key, value in (
                    ("spec", self.spec),
                    ("n-waypoints", self.n_waypoints),
                    ("segment-length", self.segment_length),
                    ("turn-range", self.turn_range),
                )
                if value is not None
            ]
            if given:
                raise ValueError(
                    f"{', '.join(given)}: apply only to the random scenario, not in scenarios"
                )
        spec, spec_name = random_spec(
            self.spec, self.n_waypoints, self.segment_length, self.turn_range
        )
        names = ("standard", "new") if self.controllers is None else self.controllers
        if "all" in names:
            if len(names) > 1:
                raise ValueError(
                    "controllers: 'all' stands alone (it is every built-in controller)"
                )
            names = tuple(controllers.available())
        grouped: dict[str, list[tuple[float, ...]]] = {}
        for name, g in self.gains or ():
            grouped.setdefault(name, []).append(g)
        return SweepConfig(
            name=default_name if self.name is None else self.name,
            scenarios=scenarios,
            waypoints=self.waypoints or (),
            controllers=names,
            gains=tuple((k, tuple(v)) for k, v in grouped.items()),
            tuned=tuple(read_tuned(f) for f in self.tuned or ()),
            seeds=self.seeds or (),
            spec=spec,
            spec_name=spec_name,
            legs=(defaults.TURN_LEG,) if self.leg is None else self.leg,
            dts=(defaults.DT,) if self.dt is None else self.dt,
            heading_offsets=(0.0,) if self.heading_offsets is None else self.heading_offsets,
            tolerances=(defaults.TOLERANCE,) if self.tolerance is None else self.tolerance,
            t_max=self.t_max,
            integrator=defaults.INTEGRATOR if self.integrator is None else self.integrator,
            corridor=DEFAULT_CORRIDOR if self.corridor is None else self.corridor,
            robot="paper" if self.robot is None else self.robot,
            robot_models=("ideal",) if self.robot_models is None else self.robot_models,
            realism=self.realism or (),
            noise_seed=0 if self.noise_seed is None else self.noise_seed,
            batch_size=DEFAULT_BATCH_SIZE if self.batch_size is None else self.batch_size,
            trace="full" if self.trace is None else self.trace,
            pose_rate=10.0 if self.pose_rate is None else self.pose_rate,
            zstd_level=ZSTD_LEVEL if self.zstd_level is None else self.zstd_level,
            out=self.out,
            allow_large=bool(self.allow_large),
            workers=self.workers,
            scheduler=self.scheduler,
        )


@dataclass(frozen=True, slots=True)
class SweepConfig:
    """A sweep. Units: mm, s, rad, Hz.

    Read one from a sweep file with :meth:`from_toml` (keys: :meth:`SweepKeys.keys`), write
    one with :meth:`to_toml`; the two round-trip.

    Attributes:
        name: label; the default output is ``data/runs/<name>.mcap``.
        scenarios: scenario names (module docstring).
        waypoints: CSV files of waypoints (header ``x,y``, mm), each one more scenario.
        controllers: controller names or ``module:Class`` import paths.
        gains: per controller, the gain sets to run (controllers not listed use their defaults);
            labelled ``default`` when equal to the defaults, else ``custom``.
        tuned: point A of tuning summaries, one per controller at most; each is run in addition
            to the controller's other gain sets, labelled ``tuned``.
        seeds: seeds of the ``random`` scenario: a range (kept lazy, so that counting a huge
            one costs nothing) or a tuple; consecutive seeds are stored as a range.
        spec: distribution of random polylines; spec_name is how it was chosen (for the log).
        legs: leg lengths of the turn trajectories (``turn-<deg>`` and the turns of ``paper``),
            mm; each turn is drawn once per leg length (key ``leg``).
        dts: time steps, s; every run is repeated at each (key ``dt``).
        heading_offsets: start-heading offsets, rad; every run is repeated at each.
        tolerances: waypoint tolerances d_T of eq. 11, mm; every run is repeated at each (key
            ``tolerance``).
        t_max, integrator: simulation settings (see :class:`wpsim.sim.SimSettings`).
        corridor: half-width of the safety metrics' corridor, mm (key ``corridor``).
        robot: a key of :data:`wpsim.robot.PRESETS`.
        robot_models: the robot models, a sweep axis (key ``robot-models``): names of
            :data:`wpsim.realism.PRESETS`; every run is repeated under each (outermost: the
            ideal runs keep the ids of the sweep without the axis).
        realism: (parameter, value) overrides of every model but ideal (key ``realism``, a
            table such as ``{ latency = 0, slip-sigma = 0.1 }``).
        noise_seed: the models' noise seed (key ``noise-seed``); each run's noise is keyed by
            it and the run's id, so it does not depend on the batch size.
        batch_size: runs per simulation batch (lanes of one :func:`~wpsim.sim.simulate`).
        trace: the trace logged: ``"full"`` (every step), ``"every:K"`` (every K-th step of
            each run) or ``"none"`` (legs, metrics and poses only); True/False mean full/none.
        pose_rate: rate of the Foxglove pose topics, Hz of simulation time (0: none).
        zstd_level: zstd level of the log's chunks.
        out: the log file; None for :attr:`output`'s default. Not part of the log's recorded
            configuration (the log is the output).
        allow_large: start the sweep even if :meth:`cost` passes a limit of
            :class:`wpsim.budget.Limits`.
        workers, scheduler: where the sweep runs (:attr:`engine`, :mod:`wpsim.distributed`):
            a local Dask cluster of ``workers`` processes, or the Dask cluster at
            ``scheduler``; neither: this machine, the fastest way. Like :attr:`out`, not part
            of the log's recorded configuration (they change where, not what).
    """

    name: str = "sweep"
    scenarios: tuple[str, ...] = ("paper",)
    waypoints: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ("standard", "new")
    gains: tuple[tuple[str, tuple[tuple[float, ...], ...]], ...] = ()
    tuned: tuple[TunedGains, ...] = ()
    seeds: Seeds = ()
    spec: RandomPolylineSpec = field(default=paths.SHARP)
    spec_name: str = "sharp"
    legs: tuple[float, ...] = (defaults.TURN_LEG,)
    dts: tuple[float, ...] = (defaults.DT,)
    heading_offsets: tuple[float, ...] = (0.0,)
    tolerances: tuple[float, ...] = (defaults.TOLERANCE,)
    t_max: float | None = None
    integrator: str = defaults.INTEGRATOR
    corridor: float = DEFAULT_CORRIDOR
    robot: str = "paper"
    robot_models: tuple[str, ...] = ("ideal",)
    realism: tuple[tuple[str, object], ...] = ()
    noise_seed: int = 0
    batch_size: int = DEFAULT_BATCH_SIZE
    trace: str = "full"
    pose_rate: float = 10.0
    zstd_level: int = ZSTD_LEVEL
    out: str | None = None
    allow_large: bool = False
    workers: int | None = None
    scheduler: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", _canonical_seeds(self.seeds))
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
        if self.robot not in PRESETS:
            raise ValueError(f"robot: unknown preset {self.robot!r}; choose {', '.join(PRESETS)}")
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
        for file in self.waypoints:
            if not os.path.isfile(file):
                raise ValueError(f"waypoints: file {file!r} does not exist")

    def _check_paths(self) -> None:
        if not self.scenarios and not self.waypoints:
            raise ValueError("scenarios: give at least one scenario or waypoints file")
        for s in self.scenarios:
            if s not in ("paper", "complex", "random") and not _TURN.match(s):
                raise ValueError(
                    f"scenarios: unknown scenario {s!r}; choose paper, complex, random or "
                    "turn-<deg> (e.g. turn-135)"
                )
            if not 0 <= _turn_deg(s, 0.0) < 180:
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

    def models(self) -> tuple[Realism, ...]:
        """The :class:`wpsim.realism.Realism` of each of :attr:`robot_models`."""
        out = []
        for name in self.robot_models:
            if name == "ideal":
                out.append(IDEAL)
            else:
                out.append(realism_model(name, **dict(self.realism), noise_seed=self.noise_seed))
        return tuple(out)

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
        for m in models:
            if m.is_ideal:
                continue
            for name in self.controllers:
                if compiled_law(controllers.get(name)) is None:
                    raise ValueError(
                        f"robot-models: {m.label!r} needs controllers with a compiled law; "
                        f"{name!r} has only a batched command"
                    )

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

    def to_options(self) -> dict[str, object]:
        """The configuration under the names of the TOML keys / CLI flags (None left out)."""
        base = self.spec_name.split(" ", 1)[0]
        if base not in RANDOM_SPECS:  # a custom spec: the sharp preset plus overrides
            base = "sharp"
        preset = RANDOM_SPECS[base]
        seeds: object = list(self.seeds) if len(self.seeds) <= _SEEDS_LISTED else None
        if isinstance(self.seeds, range) and len(self.seeds) > _SEEDS_LISTED:
            seeds = f"{self.seeds.start}:{self.seeds.stop}"  # a range too long to list
        elif seeds is None:
            seeds = list(self.seeds)
        opts: dict[str, object] = {
            "name": self.name,
            "scenarios": list(self.scenarios),
            "waypoints": list(self.waypoints),
            "controllers": list(self.controllers),
            "gains": {c: [list(g) for g in sets] for c, sets in self.gains},
            "tuned": [t.source for t in self.tuned],
            "seeds": seeds,
            "spec": base,
            # one value is written as a number (the file format before leg and tolerance were
            # lists, and what a log of such a sweep records), several as a list
            "leg": self.legs[0] if len(self.legs) == 1 else list(self.legs),
            "dt": list(self.dts),
            "heading-offsets": list(self.heading_offsets),
            "tolerance": self.tolerances[0] if len(self.tolerances) == 1 else list(self.tolerances),
            "t-max": self.t_max,
            "integrator": self.integrator,
            "corridor": self.corridor,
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
        if self.robot_models != ("ideal",):
            opts["robot-models"] = list(self.robot_models)
        if self.realism:
            keys = {p.name: p.key for p in REALISM_PARAMETERS}
            opts["realism"] = {keys[k]: _realism_value(v) for k, v in self.realism}
        if self.noise_seed:
            opts["noise-seed"] = self.noise_seed
        opts["out"] = self.out
        if self.allow_large:
            opts["allow-large"] = True
        opts["workers"] = self.workers
        opts["scheduler"] = self.scheduler
        return {k: v for k, v in opts.items() if v is not None}

    def to_toml(self) -> str:
        """The configuration as a sweep file that :meth:`from_toml` reads back equal."""
        lines = [f"{k} = {_toml_value(v)}" for k, v in self.to_options().items()]
        return "\n".join(lines) + "\n"

    # ----------------------------------------------------------------------- runs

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

    def settings(self, dt: float, tolerance: float | None = None) -> SimSettings:
        """The simulation settings of the runs at time step ``dt`` (s) and waypoint tolerance
        ``tolerance`` (mm; may be left out when the sweep has one)."""
        if tolerance is None:
            if len(self.tolerances) != 1:
                raise ValueError(f"the sweep has {len(self.tolerances)} tolerances: say which one")
            tolerance = self.tolerances[0]
        return SimSettings(
            dt=float(dt),
            tolerance=float(tolerance),
            t_max=self.t_max,
            integrator=self.integrator,
            corridor=float(self.corridor),
        )

    def _turns(self, turns_deg: Sequence[float]) -> list[tuple[str, Polyline, int | None]]:
        """(scenario, polyline, None) of the turns ``turns_deg`` (degrees) at every leg length,
        leg by leg; the path is named ``turn-<deg>-leg<mm>`` when there are several legs."""
        out: list[tuple[str, Polyline, int | None]] = []
        for leg in self.legs:
            for deg in turns_deg:
                p = paths.turn(deg, leg=leg)
                if len(self.legs) > 1:
                    p = Polyline(p.waypoints, name=f"{p.name}-leg{leg:g}")
                out.append((f"turn-{deg:g}", p, None))
        return out

    def polylines(self) -> list[tuple[str, Polyline, int | None]]:
        """(scenario, polyline, seed) of every path of the sweep, in order."""
        out: list[tuple[str, Polyline, int | None]] = []
        for s in self.scenarios:
            if s == "paper":  # the turns of paths.paper_scenarios() at every leg, then complex
                out += self._turns(defaults.PAPER_TURNS_DEG)
                out.append(("complex", paths.complex_trajectory(), None))
            elif s == "complex":
                out.append(("complex", paths.complex_trajectory(), None))
            elif s == "random":
                for seed in self.seeds:
                    (p,) = paths.random_polylines(1, np.random.default_rng(seed), self.spec)
                    out.append(("random", Polyline(p.waypoints, name=f"random-seed{seed}"), seed))
            else:
                out += self._turns([_turn_deg(s, math.nan)])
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
        """Every run: for each robot model, path, controller, gain set, dt, tolerance and
        heading offset, in order."""
        out: list[RunSpec] = []
        polylines = self.polylines()
        for model in self.models():
            for scenario, poly, seed in polylines:
                for ctrl in self.controllers:
                    for label, g in self.gain_sets(ctrl):
                        for dt in self.dts:
                            for tol in self.tolerances:
                                for off in self.heading_offsets:
                                    out.append(
                                        RunSpec(
                                            len(out),
                                            scenario,
                                            poly,
                                            ctrl,
                                            g,
                                            seed,
                                            dt,
                                            off,
                                            label,
                                            tol,
                                            model,
                                        )
                                    )
        return out

    @property
    def n_paths(self) -> int:
        """Paths of the sweep (the length of :meth:`polylines`), counted without drawing any."""
        turns = len(self.legs)
        per = {
            "paper": len(defaults.PAPER_TURNS_DEG) * turns + 1,
            "random": len(self.seeds),
            "complex": 1,
        }
        return sum(per.get(s, turns) for s in self.scenarios) + len(self.waypoints)

    @property
    def n_runs(self) -> int:
        """Runs of the sweep (the length of :meth:`runs`), counted without listing them."""
        sets = sum(len(self.gain_sets(c)) for c in self.controllers)
        repeats = len(self.dts) * len(self.tolerances) * len(self.heading_offsets)
        return self.n_paths * sets * repeats * len(self.robot_models)

    def path_bounds(self) -> list[tuple[int, float]]:
        """(count, longest length mm) of the paths of each scenario and waypoints file, without
        drawing any random polyline (the longest a spec allows stands for them)."""
        out: list[tuple[int, float]] = []
        for s in self.scenarios:
            if s == "paper":
                out += [(1, p.length) for _, p, _ in self._turns(defaults.PAPER_TURNS_DEG)]
                out.append((1, paths.complex_trajectory().length))
            elif s == "complex":
                out.append((1, paths.complex_trajectory().length))
            elif s == "random":
                longest = (self.spec.n_waypoints[1] - 1) * self.spec.segment_length[1]
                out.append((len(self.seeds), longest))
            else:
                out += [(1, p.length) for _, p, _ in self._turns([_turn_deg(s, math.nan)])]
        out += [(1, paths.read_waypoints_csv(f).length) for f in self.waypoints]
        return out

    def cost(self) -> budget.Cost:
        """What the sweep would cost, estimated from the configuration alone in a few
        microseconds (see :mod:`wpsim.budget`): robot-steps bounded by each run's time limit."""
        robot = PRESETS[self.robot]
        per_path = (
            sum(len(self.gain_sets(c)) for c in self.controllers)
            * len(self.heading_offsets)
            * len(self.tolerances)
            * len(self.robot_models)
        )
        steps = pose_samples = 0.0
        for dt in self.dts:
            for count, length in self.path_bounds():
                if self.t_max is not None:
                    t_max = self.t_max
                elif robot.v_ref > 0:
                    t_max = defaults.TIME_FACTOR * length / robot.v_ref + defaults.TIME_SLACK
                else:
                    t_max = math.inf
                n = count * per_path * budget.samples(t_max, dt)
                steps += n
                pose_samples += n * min(1.0, self.pose_rate * dt)
        stride = trace_mode(self.trace)[1]
        runs = self.n_runs
        group = max(self.n_paths * len(self.gain_sets(c)) for c in self.controllers)
        lanes = min(self.batch_size, group * len(self.heading_offsets))
        log = (
            runs * budget.LOG_BYTES_PER_RUN
            + pose_samples * budget.LOG_BYTES_PER_POSE
            + steps * budget.LOG_BYTES_PER_LEG_STEP
            + (steps * budget.LOG_BYTES_PER_TRACE_STEP / stride if stride else 0.0)
        )
        memory = (
            budget.SWEEP_BYTES_BASE
            + self.n_paths * budget.SWEEP_BYTES_PER_PATH
            + runs * budget.SWEEP_BYTES_PER_RUN
            + lanes * budget.SWEEP_BYTES_PER_LANE
        )
        return budget.Cost("sweep", runs, steps, log, memory, lanes)

    def check_cost(self, limits: budget.Limits | None = None) -> budget.Cost:
        """:meth:`cost`, after raising :class:`wpsim.budget.TooLarge` if it passes a limit
        and :attr:`allow_large` is False."""
        cost = self.cost()
        cost.check(allowed=self.allow_large, limits=limits)
        return cost


def _turn_deg(scenario: str, default: float) -> float:
    """The angle of a ``turn-<deg>`` scenario, degrees, else ``default``."""
    m = _TURN.match(scenario)
    return float(m.group(1)) if m else default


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


def _realism_value(value: object) -> object:
    """A realism parameter's value as TOML can write it (None, the every-step control
    period, as "none")."""
    return "none" if value is None else value


def to_toml(config: SweepConfig) -> str:
    """:meth:`SweepConfig.to_toml` (kept for scripts)."""
    return config.to_toml()


# --------------------------------------------------------------------------- running

#: Work aimed at per batch, s of one core: a batch is one simulate call, and on a cluster one
#: task and one shard. The scheduling overhead of a task (``TASK_OVERHEAD_S`` in
#: :mod:`wpsim.distributed`, measured 2-6 ms) is then ~0.3 % of it, and a sweep of 10^6 runs
#: still makes thousands of tasks to balance over a hundred workers.
TASK_SECONDS = 2.0
#: Cost model of a sweep per robot-step of :meth:`SweepConfig.cost` (a bound: each run's time
#: limit; the random sharp-turn sweep takes 1/6 of it), s of one core: simulating, writing the
#: trace, and a pose message sample (times the share of steps that have one, ``pose_rate·dt``).
#: Measured on the 2-core VM (906 random sharp-turn runs of the new law, one thread, 24 500
#: robot-steps of the bound per run): 0.41 ms per run simulated, 1.4 ms more with the trace,
#: 0.43 ms more with 10 Hz poses.
SIM_S_PER_STEP = 1.7e-8
TRACE_S_PER_STEP = 5.7e-8
POSE_S_PER_SAMPLE = 1.75e-7
#: The simulator's threads in a batch, in this process and in a task on a Dask worker: 1, one
#: kernel clock for the log's time line (log format 2: a run's samples are at its start tick
#: plus i·dt, the start tick being the kernel tick at which it took a lane; with 2 kernel
#: threads that tick would depend on how the threads interleave, and a run's ``log_start``
#: with it). The other core compresses in this process; on a cluster each worker is one core.
SIM_THREADS = 1


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What :func:`run_sweep` did: the log (a file, or a shard directory), the runs,
    robot-steps simulated, wall time (s), bytes written, runs that arrived; the shards written
    (0 for one file), where it ran (``engine``: "in-process" or the Dask cluster) and the CPU
    seconds it took (this process's; on a cluster, the workers' while running its tasks)."""

    path: str
    runs: int
    robot_steps: int
    seconds: float
    bytes: int
    arrived: int
    shards: int = 0
    engine: str = "in-process"
    cpu_seconds: float = 0.0


class _Feed:
    """Streams one batch to its log and to the progress display: the trace rows to the log's
    sink (if the log wants them) and every run that completes to the log at once (its metrics
    message: crash safety) and to the progress counts. Fits :func:`wpsim.sim.simulate`'s
    ``trace=`` block-sink protocol (``record_rows``) and its ``on_complete``."""

    def __init__(
        self,
        sink: BatchSink,
        progress: Progress,
        runs_before: int,
        steps_before: int,
        rows: bool,
    ) -> None:
        self._sink = sink
        self._p = progress
        self._runs_before = runs_before
        self._steps_before = steps_before
        self._rows = rows
        self.done = 0
        self.steps = 0

    def record_rows(self, run: np.ndarray, step: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        if self._rows:
            self._sink.record_rows(run, step, fields)

    def complete(self, index: np.ndarray, metrics: RunMetrics) -> None:
        self._sink.complete(index, metrics)
        self.done += len(index)
        self.steps += int((metrics.steps + 1).sum())
        self._p.update(self._runs_before + self.done, self._steps_before + self.steps)


def batches(runs: Sequence[RunSpec], batch_size: int) -> list[list[RunSpec]]:
    """Runs grouped by (controller, dt, tolerance, robot model) in run order (the runs of
    one :func:`~wpsim.sim.simulate` call share its settings), each group cut into batches."""
    groups: dict[tuple[str, float, float, Realism], list[RunSpec]] = {}
    for r in runs:
        groups.setdefault((r.controller, r.dt, r.tolerance, r.robot_model), []).append(r)
    out = []
    for group in groups.values():
        out += [group[i : i + batch_size] for i in range(0, len(group), batch_size)]
    return out


def seconds_per_step(config: SweepConfig) -> float:
    """Estimated seconds of one core per robot-step of :meth:`SweepConfig.cost` (the cost
    model above: simulation, trace, poses)."""
    pose_share = sum(min(1.0, config.pose_rate * dt) for dt in config.dts) / len(config.dts)
    stride = trace_mode(config.trace)[1]  # 0: no trace; K: every K-th step
    return (
        SIM_S_PER_STEP
        + (TRACE_S_PER_STEP / stride if stride else 0.0)
        + POSE_S_PER_SAMPLE * pose_share
    )


def task_size(config: SweepConfig) -> int:
    """Runs per batch: at most :attr:`SweepConfig.batch_size`, and about :data:`TASK_SECONDS`
    of work by the cost model (:func:`seconds_per_step`). It depends on the sweep file alone,
    never on where the sweep runs, so that the batches (the ``batch`` and ``lane`` of every
    run in the log) are the same in-process and on any number of workers."""
    cost = config.cost()
    per_run = cost.robot_steps / max(cost.runs, 1) * seconds_per_step(config)
    if not per_run > 0 or not math.isfinite(per_run):
        return config.batch_size
    return max(1, min(config.batch_size, int(TASK_SECONDS / per_run)))


def plan(config: SweepConfig, runs: Sequence[RunSpec] | None = None) -> list[list[RunSpec]]:
    """The batches of the sweep, in order: the runs grouped as :func:`batches` groups them, each
    group cut into the fewest batches of at most :func:`task_size` runs, of sizes differing by
    at most one (so that no task is a small leftover). Batch ``b`` is ``plan(config)[b]``:
    one simulate call, and on a cluster one task and shard ``b``."""
    size = task_size(config)
    out = []
    for group in batches(config.runs() if runs is None else runs, 2**62):
        k = -(-len(group) // size)
        out += [group[s] for s in distributed.split(len(group), k)]
    return out


def in_process_seconds(config: SweepConfig) -> float:
    """The cost model's estimate of the sweep's wall time in this process, s: its robot-step
    bound times :func:`seconds_per_step` (one kernel thread, :data:`SIM_THREADS`)."""
    return config.cost().robot_steps * seconds_per_step(config)


def _simulate_batch(
    config: SweepConfig,
    log: SweepLog,
    b: int,
    group: Sequence[RunSpec],
    progress: Progress,
    runs_before: int,
    steps_before: int,
) -> RunMetrics:
    """Simulate batch ``b`` (runs of one controller, time step and tolerance) into ``log``; its
    metrics. Continuous batching: the kernel keeps its lanes full from the batch's queue and
    hands over each run as it completes (logged at once; see BatchSink.complete). One kernel
    thread (:data:`SIM_THREADS`), whoever runs the batch."""
    robot = PRESETS[config.robot]
    ctrl = controllers.get(group[0].controller)
    dt = group[0].dt
    settings = config.settings(dt, group[0].tolerance)
    polys = [r.polyline for r in group]
    pb = PathBatch.from_polylines(polys)
    heading = fmath.arctan2(pb.seg_sin[:, 1], pb.seg_cos[:, 1])
    offsets = np.array([r.heading_offset for r in group])
    heading = heading + offsets  # exact for an offset of 0
    start = Pose(pb.xy[:, 0, 0].copy(), pb.xy[:, 0, 1].copy(), heading)
    gains = np.array([r.gains for r in group], dtype=np.float64)
    if settings.t_max is not None:
        t_max = np.full(len(group), float(settings.t_max))
    else:
        t_max = defaults.TIME_FACTOR * pb.length / robot.v_ref + defaults.TIME_SLACK
    infos = [
        _run_info(r, b, lane, ctrl, settings, robot, heading[lane], t_max[lane])
        for lane, r in enumerate(group)
    ]
    sink = log.begin_batch(b, infos, controller=ctrl.name, dt=dt)
    # the rows feed the trace, the poses and the per-leg statistics (always logged)
    feed = _Feed(sink, progress, runs_before, steps_before, True)
    lanes = kernel.FUSED_LANES if compiled_law(ctrl) is not None else kernel.BATCHED_LANES
    result = simulate(
        polys,
        ctrl,
        gains,
        robot=robot,
        settings=settings,
        start=start,
        trace=feed,
        lanes=lanes,
        threads=SIM_THREADS,
        on_complete=feed.complete,
        robot_model=group[0].robot_model,
        noise_ids=[r.run for r in group],  # a run's noise is its own, whatever its batch
    )
    log.end_batch(sink, result.run, dt=dt)
    return result.run


def _open_log(
    config: SweepConfig, path: str, metadata: dict[str, str], overwrite: bool
) -> SweepLog:
    from wpsim.logs import SweepLog

    return SweepLog(
        path,
        metadata=metadata,
        trace=config.trace,
        pose_rate=config.pose_rate,
        zstd_level=config.zstd_level,
        overwrite_partial=overwrite,
    )


@dataclass(frozen=True, slots=True)
class ShardTask:
    """One task of a sharded sweep: batch ``index`` (its runs) into shard ``index`` of the
    shard directory ``directory`` (absolute; every worker must see it at this path), whose
    manifest carries ``token``."""

    index: int
    runs: tuple[RunSpec, ...]
    config: SweepConfig
    metadata: dict[str, str]
    directory: str
    token: str


@dataclass(frozen=True, slots=True)
class ShardDone:
    """A shard written by :func:`run_shard`: its task, file name (in the directory), runs,
    robot-steps, runs that arrived, bytes, wall seconds and CPU seconds of the process that
    wrote it (every thread: simulation, framing, compression)."""

    index: int
    file: str
    runs: int
    robot_steps: int
    arrived: int
    bytes: int
    seconds: float
    cpu_seconds: float = 0.0


def run_shard(
    task: ShardTask,
    progress: Progress | None = None,
    done_before: int = 0,
    steps_before: int = 0,
) -> ShardDone:
    """Simulate one task's batch into its shard (the function a Dask worker runs).

    The shard is written under a name of its own attempt (``shard-<i>.mcap.<attempt>``, as
    ``….partial`` while written, see :class:`wpsim.logs.SweepLog`) and renamed to
    ``shard-<i>.mcap`` once complete, so that a re-run of a task whose worker died never
    writes into the leftover of the attempt that died, and a shard's final name always holds
    a complete file.

    Raises:
        ValueError: the shard directory is not this sweep's on this machine (on a cluster:
            not on a filesystem every worker sees at the same path).
    """
    from wpsim.logs import shards

    t0, cpu0 = time.perf_counter(), time.process_time()
    shards.check_directory(task.directory, task.token)
    attempt = shards.attempt_path(task.directory, task.index)
    md = dict(task.metadata)
    md["shard"] = str(task.index)
    progress = Progress(0, enabled=False) if progress is None else progress
    with _open_log(task.config, attempt, md, overwrite=False) as log:
        metrics = _simulate_batch(
            task.config,
            log,
            task.index,
            task.runs,
            progress,
            done_before,
            steps_before,
        )
        written = log.finish()
    final = shards.promote(written, task.directory, task.index)
    return ShardDone(
        index=task.index,
        file=os.path.basename(final),
        runs=len(task.runs),
        robot_steps=int((metrics.steps + 1).sum()),
        arrived=int(metrics.arrived.sum()),
        bytes=os.path.getsize(final),
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - cpu0,
    )


def run_sweep(
    config: SweepConfig,
    out: str | os.PathLike[str],
    *,
    metadata: dict[str, str] | None = None,
    progress: Progress | None = None,
    overwrite_partial: bool = False,
    engine: distributed.Engine | None = None,
) -> SweepResult:
    """Simulate every run of ``config`` and log it to ``out``.

    ``out`` ending in ``.mcap`` is one file, written by this process as ``out.partial`` and
    renamed when complete (see :class:`wpsim.logs.SweepLog`). Any other ``out`` is a shard
    directory (:mod:`wpsim.logs.shards`): one MCAP shard per batch, each written the same way
    by whoever runs its task, and ``manifest.json`` listing the shards completed (rewritten
    atomically). The batches, and so every run's numbers, are the same either way
    (:func:`plan`).

    Args:
        config: the sweep.
        out: the MCAP file, or the shard directory, to write.
        metadata: extra key/values for the log's ``wpsim`` metadata record (e.g. the command
            line); the configuration, wpsim version and git commit are always recorded.
        progress: a progress display (its total is set to the number of runs).
        overwrite_partial: replace a leftover ``out.partial`` (a shard directory: the shards
            of an unfinished sweep in it).
        engine: where to run (:mod:`wpsim.distributed`); None for ``config.engine``. One file
            is always written in this process; a cluster needs a shard directory.

    Raises:
        ValueError: a bad path file or configuration, or a cluster asked for with an ``.mcap``
            output, before anything is simulated; :class:`wpsim.budget.TooLarge` if
            :meth:`SweepConfig.cost` passes a limit and ``config.allow_large`` is False;
            :class:`wpsim.distributed.EngineError` when the cluster cannot run it.
        FileExistsError: ``out.partial`` (or an unfinished sweep in the shard directory)
            exists and ``overwrite_partial`` is False.
    """
    from wpsim.logs import shards

    config.check_cost()  # before any work: refuse what would exhaust the machine
    engine = config.engine if engine is None else engine
    out = os.fspath(out)
    sharded = shards.is_shard_output(out)
    if not sharded and not engine.automatic:
        raise ValueError(
            f"out: {out!r} is one .mcap file, which one process writes; a sweep on "
            f"{engine.describe()} writes one shard per task into a directory: give --out DIR "
            f"(e.g. {os.path.splitext(out)[0]})"
        )
    runs = config.runs()
    groups = plan(config, runs)
    md = provenance(config)
    md.update(metadata or {})
    if progress is None:
        progress = Progress(len(runs), enabled=False)
    progress.total = len(runs)
    if not sharded:
        return _run_one_file(config, out, groups, md, progress, overwrite_partial)
    choice = distributed.sweep_choice(
        engine,
        sharded=True,
        logged=True,  # log format 2: every sweep logs its legs from the rows, on one thread
        in_process_seconds=in_process_seconds(config),
    )
    return _run_sharded(config, out, groups, md, progress, overwrite_partial, choice)


def _run_one_file(
    config: SweepConfig,
    out: str,
    groups: list[list[RunSpec]],
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
) -> SweepResult:
    t0, cpu0 = time.perf_counter(), time.process_time()
    done = steps_total = arrived = 0
    with _open_log(config, out, md, overwrite) as log:
        progress.update(0, 0, force=True)
        for b, group in enumerate(groups):
            metrics = _simulate_batch(config, log, b, group, progress, done, steps_total)
            done += len(group)
            steps_total += int((metrics.steps + 1).sum())
            arrived += int(metrics.arrived.sum())
            progress.update(done, steps_total, force=True)
        path = log.finish()
    progress.close()
    return SweepResult(
        path=path,
        runs=done,
        robot_steps=steps_total,
        seconds=time.perf_counter() - t0,
        bytes=os.path.getsize(path),
        arrived=arrived,
        cpu_seconds=time.process_time() - cpu0,
    )


def _run_sharded(
    config: SweepConfig,
    out: str,
    groups: list[list[RunSpec]],
    md: dict[str, str],
    progress: Progress,
    overwrite: bool,
    choice: distributed.Choice,
) -> SweepResult:
    from wpsim.logs import shards

    t0 = time.perf_counter()
    directory = os.path.abspath(out)
    n_runs = sum(len(g) for g in groups)
    writer = shards.ManifestWriter.start(
        directory,
        name=config.name,
        shards=len(groups),
        runs=n_runs,
        metadata=md,
        overwrite=overwrite,
    )
    tasks = [
        ShardTask(b, tuple(g), config, md, directory, writer.token) for b, g in enumerate(groups)
    ]
    total = {"runs": 0, "steps": 0, "arrived": 0, "bytes": 0, "cpu": 0.0}

    def record(_i: int, shard: ShardDone) -> None:
        writer.add(shard.index, shard.file, shard.runs, shard.bytes)
        total["runs"] += shard.runs
        total["steps"] += shard.robot_steps
        total["arrived"] += shard.arrived
        total["bytes"] += shard.bytes
        total["cpu"] += shard.cpu_seconds
        progress.update(total["runs"], total["steps"], force=True)

    progress.update(0, 0, force=True)
    if choice.in_process:
        where = "in-process"
        for task in tasks:
            record(
                task.index,
                run_shard(
                    task,
                    progress,
                    int(total["runs"]),
                    int(total["steps"]),
                ),
            )
    else:
        where = choice.engine.describe()
        progress.note(f"starting {where}")
        with distributed.open_client(choice.engine) as client:
            distributed.probe_controllers(client, config.controllers)
            progress.note(f"on {where}")
            distributed.run_tasks(
                client, run_shard, tasks, on_result=record, key=f"wpsim-shard-{writer.token}"
            )
        progress.note("")
    writer.finish()
    progress.close()
    return SweepResult(
        path=directory,
        runs=total["runs"],
        robot_steps=total["steps"],
        seconds=time.perf_counter() - t0,
        bytes=total["bytes"],
        arrived=total["arrived"],
        shards=len(tasks),
        engine=where,
        cpu_seconds=float(total["cpu"]),
    )


def _run_info(
    r: RunSpec,
    batch: int,
    lane: int,
    ctrl: controllers.Controller,
    settings: SimSettings,
    robot: Robot,
    heading: float,
    t_max: float,
) -> dict[str, object]:
    v_ref = robot.v_ref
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
        "corridor": settings.corridor,
        "v_ref": v_ref,
        **robot_fields(robot, r.robot_model.label, r.robot_model),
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
    """Metadata of a sweep log: configuration (TOML and JSON; the output file left out, the log
    being the output), robot, version, git commit."""
    import json
    import platform

    import polars
    import zstandard

    from wpsim import __version__

    sha, dirty = git_commit()
    robot = PRESETS[config.robot]
    recorded = dataclasses.replace(config, out=None, workers=None, scheduler=None)
    return {
        "wpsim_version": __version__,
        "git_commit": sha,
        "git_dirty": dirty,
        "config_toml": recorded.to_toml(),
        "config_json": json.dumps(recorded.to_options(), sort_keys=True),
        "robot_json": json.dumps(dataclasses.asdict(robot), sort_keys=True),
        "runs": str(config.n_runs),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "polars": polars.__version__,
        "zstandard": zstandard.__version__,
        "units": "lengths mm, angles rad, times s, velocities mm/s and rad/s",
    }
