"""A tuning's configuration: :class:`TuneConfig`, and the tuning file that describes one.

A tuning file is TOML whose keys are the long flags of ``wpsim tune`` without the dashes: the
fields of :class:`TuneKeys`, each declared once with its type, default and help text
(``wpsim tune --help`` lists them). File names are relative to the working directory. A file
describes one tuning; the command line's ``--compare`` and ``--seeds`` repeat it for both paper
controllers or for several seeds, and ``--json``, ``--rows``, ``--no-log``, ``--progress`` only
shape the output.

:meth:`TuneConfig.from_toml` reads a file. ``wpsim tune FILE FLAGS`` reads its keys
(:meth:`TuneKeys.from_toml`), lays the flags on top (:meth:`TuneKeys.merged`) and builds the
config (:meth:`TuneKeys.config`): a flag overrides a key.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from wpsim import budget, configfile, defaults, distributed
from wpsim import paths as _paths
from wpsim._types import F64
from wpsim.configfile import key
from wpsim.controllers import Controller, get
from wpsim.options import CORRIDOR, DT, INTEGRATOR, ROBOT, SPEC_KEYS, T_MAX, TOLERANCE, in_group
from wpsim.paths import Polyline
from wpsim.realism import IDEAL, Realism
from wpsim.realism import PRESETS as REALISM_PRESETS
from wpsim.realism import model as realism_model
from wpsim.robot import PAPER, Robot, check_step, parse_robot
from wpsim.sim import SimSettings
from wpsim.sweep import SweepConfig, engine_keys, random_spec
from wpsim.tune.mopso import ALGORITHM_LABELS, ALGORITHMS, DEFAULT_ALGORITHM
from wpsim.tune.select import NORMALISATIONS

__all__ = [
    "DEFAULT_N_PATHS",
    "DEFAULT_OUT",
    "DEFAULT_PARTICLES",
    "DEFAULT_TURN_DEG",
    "DEFAULT_VALIDATION_REPLICATES",
    "SCENARIOS",
    "TUNE_TIME_FACTOR",
    "TUNING_PRESETS",
    "TuneConfig",
    "TuneKeys",
    "parse_bounds",
    "tune_t_max",
    "tuning_cost",
]

#: Swarm size of :func:`wpsim.tune.run.tune`, chosen for optimisation quality (see
#: :mod:`wpsim.tune.run`).
DEFAULT_PARTICLES = 100
#: Default tuning time limit: this many times the longest path's nominal travel time L / v_r.
TUNE_TIME_FACTOR = 2.0
#: Start-heading replicates used to re-measure point A and the reference gains.
DEFAULT_VALIDATION_REPLICATES = 16
#: Random training polylines by default.
DEFAULT_N_PATHS = 16
#: Default turn of the ``turn`` scenario: the paper's tuning trajectory (3π/4), degrees.
DEFAULT_TURN_DEG = 135.0
#: Default output directory.
DEFAULT_OUT = "data/runs"
#: Training sets of the ``scenario`` key.
SCENARIOS: tuple[str, ...] = ("turn", "complex", "random", "paper")
#: Named optimiser settings (key ``preset``, flag ``--preset``): the keys each one sets unless
#: they are given. ``paper``: the paper's tuning (Sec. III), MOPSO as Coello Coello, Pulido &
#: Lechuga (2004) published it (swarm and repository of 100, 30 grid divisions, mutation rate
#: 0.5) for the paper's 5 000 evaluations = 50 iterations of 100. ``default``: what ``wpsim
#: tune`` runs without a preset, SMPSO with 100 particles × 50 iterations (chosen by hypervolume;
#: see :mod:`wpsim.tune.run` and the report's optimiser comparison).
TUNING_PRESETS: dict[str, dict[str, object]] = {
    "paper": {"algorithm": "mopso", "particles": 100, "archive": 100, "evaluations": 5000},
    "default": {
        "algorithm": DEFAULT_ALGORITHM,
        "particles": DEFAULT_PARTICLES,
        "archive": 100,
        "evaluations": 5000,
    },
}


def tune_t_max(paths: Sequence[Polyline], robot: Robot) -> float:
    """Default tuning time limit, s: :data:`TUNE_TIME_FACTOR` × max path length / v_r."""
    if robot.v_ref <= 0:
        raise ValueError("t_max must be given when v_ref <= 0 (no default time bound)")
    return TUNE_TIME_FACTOR * max(p.length for p in paths) / robot.v_ref


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def tuning_cost(
    *,
    evaluations: int,
    n_particles: int,
    n_gains: int,
    replicates: int,
    validation_replicates: int,
    n_train: int,
    n_test: int,
    longest: float,
    dt: float,
    t_max: float | None,
    v_ref: float,
) -> budget.Cost:
    """What a tuning would cost (:mod:`wpsim.budget`), from counts alone: ``n_train`` training
    and ``n_test`` test polylines, the longest ``longest`` mm; every run bounded by ``t_max``
    (None: :data:`TUNE_TIME_FACTOR` × longest / v_ref). The optimiser's runs are
    ``evaluations × n_train × replicates``; A and the default gains are re-measured on
    ``2 × (n_train + n_test) × validation_replicates`` more."""
    if t_max is None:
        t_max = TUNE_TIME_FACTOR * longest / v_ref if v_ref > 0 else math.inf
    runs = float(evaluations) * n_train * replicates
    runs += 2.0 * (n_train + n_test) * validation_replicates
    steps = runs * budget.samples(t_max, dt)
    batch = min(n_particles, evaluations) * n_train * replicates
    lanes = max(batch, 2 * max(n_train, n_test) * validation_replicates)
    memory = (
        budget.SWEEP_BYTES_BASE
        + (n_train + n_test) * budget.SWEEP_BYTES_PER_PATH
        + lanes * budget.TUNE_BYTES_PER_LANE
        + float(n_particles) * (n_gains + 2) * 8 * 8  # the swarm's arrays
        + float(evaluations) * budget.TUNE_BYTES_PER_EVALUATION
    )
    log = float(evaluations) * budget.TUNE_LOG_BYTES_PER_EVALUATION
    return budget.Cost("tuning", runs, steps, log, memory, lanes)


# --------------------------------------------------------------------------- the tuning file


def parse_bounds(value: object) -> tuple[tuple[float, float], ...]:
    """Gain ranges: ``"LO:HI,LO:HI"`` or a TOML array of ``[lo, hi]`` pairs."""
    if isinstance(value, list | tuple):
        out = []
        for i, pair in enumerate(value):
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise ValueError(f"range {i + 1} must be [LO, HI], got {pair!r}")
            lo, hi = configfile.floats(list(pair), 2)
            out.append((lo, hi))
        return tuple(out)
    if not isinstance(value, str):
        raise ValueError(f"expected LO:HI,LO:HI,... or [[LO, HI], ...], got {value!r}")
    out = []
    for i, part in enumerate(value.split(",")):
        ends = part.split(":")
        if len(ends) != 2:
            raise ValueError(f"range {i + 1} must be LO:HI, got {part!r} in {value!r}")
        try:
            lo, hi = configfile.floats(ends, 2)
        except ValueError as exc:
            raise ValueError(f"range {i + 1}: {exc}") from None
        out.append((lo, hi))
    return tuple(out)


def _at_least(minimum: int) -> Callable[[object], int]:
    return lambda value: configfile.whole(value, minimum)


_WHAT, _OPTIMISER, _OUT = "what to tune", "optimiser", "output"
_PATHS = "training and test paths (one of --scenario, --sweep, --waypoints; default the 3pi/4 turn)"
_TURN_KEYS = ("turn_deg", "leg")
_RANDOM_KEYS = ("path_seed", "spec", "n_waypoints", "segment_length", "turn_range")
_SPEC, _N_WAYPOINTS, _SEGMENT_LENGTH, _TURN_RANGE = in_group(SPEC_KEYS, _PATHS)
_WORKERS, _SCHEDULER = engine_keys("swarm's evaluations (split over the workers each iteration)")


@dataclass(frozen=True, slots=True)
class TuneKeys(configfile.Keys):
    """The keys of a tuning file, each parsed and checked on its own; None = not given.

    Each field declares a key and its flag of ``wpsim tune`` once
    (:func:`wpsim.configfile.key`: the key is the field's name with ``-`` for ``_``, the
    default the value when not given), in the order of ``wpsim tune --help``.
    :meth:`config` checks their combination and builds the :class:`TuneConfig` (paths drawn,
    files read); range checks of the counts are :meth:`TuneConfig.resolve`'s.
    """

    FILE: ClassVar[str] = "tuning file"

    controller: str | None = key(
        "new",
        "control law: 'standard' (eq. 6), 'new' (eq. 8), another built-in or an import path "
        "'package.module:Class' (default new)",
        metavar="NAME",
        group=_WHAT,
    )
    bounds: tuple[tuple[float, float], ...] | None = key(
        None,
        "gain ranges, one LO:HI per gain in the controller's order (default: the controller's "
        "gain_bounds; 0:50 each for the paper's laws, Table I)",
        parse=parse_bounds,
        metavar="LO:HI,...",
        group=_WHAT,
    )
    preset: str | None = key(
        None,
        "named optimiser settings, laid under the flags and keys given: 'paper' = --algorithm "
        "mopso --particles 100 --archive 100 --evaluations 5000 (the paper's optimiser, Coello "
        "Coello et al. 2004, 50 iterations of 100); 'default' = what runs without one "
        f"(--algorithm {DEFAULT_ALGORITHM} --particles {DEFAULT_PARTICLES})",
        choices=sorted(TUNING_PRESETS),
        group=_OPTIMISER,
    )
    evaluations: int | None = key(
        5000,
        "objective evaluations (gain vectors tried; default 5000, as the paper)",
        parse=configfile.whole,
        metavar="N",
        group=_OPTIMISER,
    )
    seed: int | None = key(
        0, "optimiser seed (default 0)", parse=configfile.whole, group=_OPTIMISER, exclusive="seed"
    )  # exclusive with the command's --seeds
    particles: int | None = key(
        DEFAULT_PARTICLES,
        f"swarm size, evaluations per iteration (default {DEFAULT_PARTICLES}; the paper's MOPSO "
        "setting: 100)",
        parse=_at_least(1),
        metavar="P",
        group=_OPTIMISER,
    )
    archive: int | None = key(
        100, "capacity of the front (default 100)", parse=_at_least(1), metavar="N",
        group=_OPTIMISER,
    )  # fmt: skip
    algorithm: str | None = key(
        DEFAULT_ALGORITHM,
        "optimiser: "
        + "; ".join(f"{k} = {v}" for k, v in ALGORITHM_LABELS.items())
        + f" (default {DEFAULT_ALGORITHM})",
        choices=sorted(ALGORITHMS),
        group=_OPTIMISER,
    )
    replicates: int | None = key(
        1,
        "start headings per evaluation (offsets 0, +-1e-9, +-2e-9 ... rad), averaged to take "
        "the chattering noise out of eq. 12/13 (default 1)",
        parse=_at_least(1),
        metavar="R",
        group=_OPTIMISER,
    )
    robot_model: str | None = key(
        "ideal",
        "robot model the gains are tuned (and A re-measured) under (wpsim.realism; default "
        "ideal, the paper's): realistic adds actuator limits, control period, latency and "
        "odometry with noise",
        choices=sorted(REALISM_PRESETS),
        group=_OPTIMISER,
    )
    noise_replicates: int | None = key(
        1,
        "runs per training path and start heading with different noise, averaged in every "
        "evaluation (noise id (q*R + r)*M + m: the same for every candidate; default 1; needs "
        "a robot model with noise)",
        parse=_at_least(1),
        metavar="M",
        group=_OPTIMISER,
    )
    noise_seed: int | None = key(
        0,
        "seed of the robot model's noise (default 0)",
        parse=_at_least(0),
        metavar="S",
        group=_OPTIMISER,
    )
    validation_replicates: int | None = key(
        DEFAULT_VALIDATION_REPLICATES,
        "start headings used to re-measure point A and the default gains "
        f"(default {DEFAULT_VALIDATION_REPLICATES})",
        parse=_at_least(1),
        metavar="R",
        group=_OPTIMISER,
    )
    allow_timeouts: bool | None = key(
        False,
        "score runs that do not reach the goal by t_max too (default: such gains are "
        "infeasible, NaN)",
        parse=configfile.boolean,
        action="store_true",
        group=_OPTIMISER,
    )
    normalisation: str | None = key(
        "minmax",
        "how point A is chosen: least mean square of the objectives min-max normalised over "
        "the front (default minmax), or of the raw values (none)",
        choices=NORMALISATIONS,
        group=_OPTIMISER,
    )
    allow_large: bool | None = key(
        False,
        "start even if the estimated cost (robot-steps, memory) passes the limits of this "
        "machine (wpsim.budget)",
        parse=configfile.boolean,
        action="store_true",
        group=_OPTIMISER,
    )
    scenario: str | None = key(
        "turn",
        "training set: 'turn' (leg, turn, leg), 'complex' (the Fig. 7-like trajectory), "
        "'random' (--n-paths seeded random polylines), 'paper' (the four trajectories of "
        "Table III)",
        choices=SCENARIOS,
        group=_PATHS,
        exclusive="training set",
    )
    sweep: str | None = key(
        None,
        "train on the paths of a sweep file (its scenarios, seeds, spec, leg, waypoints; see "
        "wpsim sweep and data/sweeps/); its controllers, gains and settings are not used",
        metavar="SWEEP.toml",
        group=_PATHS,
        exclusive="training set",
    )
    waypoints: str | None = key(
        None,
        "train on a CSV file of waypoints (header x,y in mm, or x_m,y_m in metres; other "
        "columns are ignored)",
        metavar="FILE",
        group=_PATHS,
        exclusive="training set",
    )
    units: str | None = key(
        None,
        "waypoints file: the unit of its numbers when its header does not say (default mm)",
        choices=tuple(_paths.UNITS),
        group=_PATHS,
    )
    turn_deg: float | None = key(
        DEFAULT_TURN_DEG,
        f"turn scenario: turn angle, degrees (default {DEFAULT_TURN_DEG:g})",
        parse=configfile.finite,
        metavar="DEG",
        group=_PATHS,
    )
    leg: float | None = key(
        defaults.TURN_LEG,
        f"turn scenario: leg length, mm (default {defaults.TURN_LEG:g})",
        parse=configfile.positive,
        metavar="MM",
        group=_PATHS,
    )
    n_paths: int | None = key(
        DEFAULT_N_PATHS,
        "random scenario: training polylines, each run by every evaluation "
        f"(default {DEFAULT_N_PATHS})",
        parse=_at_least(1),
        metavar="Q",
        group=_PATHS,
    )
    test_paths: int | None = key(
        None,
        "held-out random polylines (from --spec) on which point A is measured after tuning",
        parse=_at_least(1),
        metavar="N",
        group=_PATHS,
    )
    path_seed: int | None = key(
        0,
        "seed of the random polylines, training then test (default 0)",
        parse=configfile.whole,
        metavar="S",
        group=_PATHS,
    )
    spec: str | None = key(like=_SPEC)
    n_waypoints: tuple[float, ...] | None = key(like=_N_WAYPOINTS)
    segment_length: tuple[float, ...] | None = key(like=_SEGMENT_LENGTH)
    turn_range: tuple[float, ...] | None = key(like=_TURN_RANGE)
    dt: float | None = key(like=DT)
    tolerance: float | None = key(like=TOLERANCE)
    t_max: float | None = key(
        None,
        f"time limit per run, s (default {TUNE_TIME_FACTOR:g} x the longest path / v_r)",
        like=T_MAX,
    )
    integrator: str | None = key(like=INTEGRATOR)
    corridor: float | None = key(like=CORRIDOR)
    robot: str | None = key(like=ROBOT)
    out: str | None = key(
        DEFAULT_OUT,
        f"directory of the JSON summary and MCAP log (default {DEFAULT_OUT})",
        metavar="DIR",
        group=_OUT,
    )
    workers: int | None = key(like=_WORKERS)
    scheduler: str | None = key(like=_SCHEDULER)

    def with_preset(self) -> TuneKeys:
        """These keys with the :data:`TUNING_PRESETS` entry of :attr:`preset` filling the
        optimiser keys not given (a key given wins over the preset)."""
        if self.preset is None:
            return self
        values = {
            k: getattr(self, k) if getattr(self, k) is not None else v
            for k, v in TUNING_PRESETS[self.preset].items()
        }
        return dataclasses.replace(self, **values)

    def config(self) -> TuneConfig:
        """The :class:`TuneConfig` of these keys (:attr:`preset` filling the optimiser keys not
        given, defaults the others): the paths drawn and read, every combination checked.
        Raises ValueError naming the problem."""
        return self.with_preset()._config()

    def _config(self) -> TuneConfig:
        scenario = self._scenario()
        if scenario != "turn":
            configfile.check_applies(self, _TURN_KEYS, "--scenario turn", _chosen(scenario))
        if scenario != "random" and self.test_paths is None:
            configfile.check_applies(self, _RANDOM_KEYS, "--scenario random or --test-paths")
        if scenario != "waypoints":
            configfile.check_applies(self, ("units",), "--waypoints", _chosen(scenario))
        if scenario != "random" and self.n_paths is not None:
            raise ValueError(
                f"--n-paths only applies to --scenario random, not to {_chosen(scenario)}"
            )
        spec = random_spec(self.spec, self.n_waypoints, self.segment_length, self.turn_range)[0]
        platform = parse_robot(self.value("robot"))
        robot = platform.robot
        settings = SimSettings(
            **{k: self.value(k) for k in ("dt", "tolerance", "t_max", "integrator", "corridor")}
        )
        if self.robot_model in (None, "ideal") and self.noise_seed is not None:
            raise ValueError(
                "--noise-seed applies only to a robot model with noise (--robot-model)"
            )
        name = self.value("robot_model")
        overrides = dict(platform.realistic) if name != "ideal" else {}
        realism = realism_model(name, **overrides, noise_seed=self.value("noise_seed"))
        self._check_size(scenario, spec, settings, robot)
        rng = np.random.default_rng(self.value("path_seed"))
        label, train = self._training_set(scenario, spec, rng)
        test: tuple[Polyline, ...] = ()
        if self.test_paths is not None:
            test = tuple(
                Polyline(p.waypoints, name=f"test-{i}")
                for i, p in enumerate(_paths.random_polylines(self.test_paths, rng, spec))
            )
        v = self.value
        return TuneConfig(
            controller=v("controller"),
            evaluations=v("evaluations"),
            seed=v("seed"),
            n_particles=v("particles"),
            archive_size=v("archive"),
            algorithm=v("algorithm"),
            bounds=self.bounds,
            paths=train,
            test_paths=test,
            scenario=label,
            robot=robot,
            settings=settings,
            replicates=v("replicates"),
            validation_replicates=v("validation_replicates"),
            require_arrival=not v("allow_timeouts"),
            normalisation=v("normalisation"),
            robot_model=realism,
            noise_replicates=v("noise_replicates"),
            out=v("out"),
            allow_large=v("allow_large"),
            workers=self.workers,
            scheduler=self.scheduler,
        )

    def _scenario(self) -> str:
        if self.waypoints is not None:
            return "waypoints"
        if self.sweep is not None:
            return "sweep"
        return self.scenario or "turn"

    def _check_size(
        self, scenario: str, spec: _paths.RandomPolylineSpec, settings: SimSettings, robot: Robot
    ) -> None:
        """Refuse a training or test set too large to draw (before drawing it): the tuning's
        cost from the counts alone (:func:`tuning_cost`)."""
        longest = (spec.n_waypoints[1] - 1) * spec.segment_length[1]
        if scenario == "random":
            n_train = self.value("n_paths")
        elif scenario == "sweep":
            sweep = SweepConfig.from_toml(str(self.sweep))
            n_train = sweep.n_paths
            longest = max(length for _, length in sweep.path_bounds())
        else:
            return  # a handful of paths: TuneConfig.resolve estimates the cost
        if self.allow_large:
            return
        v = self.value
        noise = v("noise_replicates")
        tuning_cost(
            evaluations=max(v("evaluations"), 0),
            n_particles=v("particles"),
            n_gains=0,
            replicates=v("replicates") * noise,
            validation_replicates=v("validation_replicates") * noise,
            n_train=n_train,
            n_test=0 if self.test_paths is None else self.test_paths,
            longest=longest,
            dt=settings.dt,
            t_max=settings.t_max,
            v_ref=robot.v_ref,
        ).check(allowed=False)

    def _training_set(
        self, scenario: str, spec: _paths.RandomPolylineSpec, rng: np.random.Generator
    ) -> tuple[str, tuple[Polyline, ...]]:
        """(label, polylines) of the training set."""
        if scenario == "waypoints":
            file = str(self.waypoints)
            if not os.path.exists(file):
                raise ValueError(f"--waypoints: file {file!r} does not exist")
            if os.path.isdir(file):
                raise ValueError(f"--waypoints: {file!r} is a directory, expected a CSV file")
            poly = _paths.read_waypoints_csv(file, self.units)
            return poly.name, (poly,)
        if scenario == "sweep":
            sweep = SweepConfig.from_toml(str(self.sweep))
            polys = tuple(p for _, p, _ in sweep.polylines())
            return f"sweep {sweep.name} ({len(polys)} path(s))", polys
        if scenario == "turn":
            poly = _paths.turn(self.value("turn_deg"), leg=self.value("leg"))
            return poly.name, (poly,)
        if scenario == "complex":
            return "complex", (_paths.complex_trajectory(),)
        if scenario == "paper":
            return "paper (turns of 45, 90, 135 degrees and complex)", tuple(
                _paths.paper_scenarios()
            )
        q = self.value("n_paths")
        train = tuple(
            Polyline(p.waypoints, name=f"train-{i}")
            for i, p in enumerate(_paths.random_polylines(q, rng, spec))
        )
        seed = self.path_seed or 0
        return f"random ({q} {self.spec or 'sharp'} polylines, path seed {seed})", train


#: The value of each key of a tuning file when it is not given.
_DEFAULT = TuneKeys.defaults()


@dataclass(frozen=True, slots=True)
class TuneConfig:
    """What to tune, on what, and how (built from :class:`TuneKeys`, whose declarations give the
    defaults).

    Attributes:
        controller: a built-in name ("standard", "new", …) or an import path "module:Class".
        evaluations: objective evaluations (gain vectors tried), >= 1; the paper used 5 000.
        seed: optimiser seed, >= 0.
        n_particles: swarm size P (evaluations per iteration).
        archive_size: capacity of the front (non-dominated archive).
        algorithm: "smpso" (default), "omopso", "mopso" or "random" (a key of
            :data:`wpsim.tune.mopso.ALGORITHMS`).
        bounds: K (low, high) gain ranges; None for the controller's ``gain_bounds`` (Table I).
        paths: the Q training polylines, mm (default: the paper's 3π/4 turn, 500 mm legs).
        test_paths: held-out polylines on which point A is measured after tuning.
        scenario: a label for the training set (for reports and logs).
        robot: robot parameters.
        settings: dt (s), tolerance (mm), integrator, and t_max (s; None for
            :func:`tune_t_max`).
        replicates: R, start-heading replicates averaged in every evaluation (chattering).
        robot_model: the robot model the gains are tuned under (:mod:`wpsim.realism`; its
            ``noise_seed`` seeds the noise); A and the default gains are re-measured under it.
        noise_replicates: M, runs per (path, start heading) with different noise ids, averaged
            in every evaluation (:class:`wpsim.tune.objective.TuningObjective`); > 1 only for a
            model with noise.
        validation_replicates: replicates used to re-measure A and the reference gains.
        require_arrival: NaN objectives for gains any of whose runs does not arrive.
        normalisation: how point A is chosen (:mod:`wpsim.tune.select`).
        out: directory of the summary and log (:meth:`wpsim.tune.run.TuneResult.write`).
        allow_large: start even if :meth:`cost` passes a limit of :class:`wpsim.budget.Limits`.
        workers, scheduler: where the evaluations run (:attr:`engine`): a local Dask cluster
            of ``workers`` processes or the cluster at ``scheduler``; neither: this process.

    ``out``, ``allow_large``, ``workers`` and ``scheduler`` say where and whether to run, not
    what: :meth:`to_dict` (the log's record of the tuning) leaves them out.
    """

    controller: str = _DEFAULT["controller"]
    evaluations: int = _DEFAULT["evaluations"]
    seed: int = _DEFAULT["seed"]
    n_particles: int = _DEFAULT["particles"]
    archive_size: int = _DEFAULT["archive"]
    algorithm: str = _DEFAULT["algorithm"]
    bounds: tuple[tuple[float, float], ...] | None = None
    paths: tuple[Polyline, ...] = field(default_factory=lambda: (_paths.turn(DEFAULT_TURN_DEG),))
    test_paths: tuple[Polyline, ...] = ()
    scenario: str = f"turn-{DEFAULT_TURN_DEG:g}"
    robot: Robot = PAPER
    settings: SimSettings = field(default_factory=SimSettings)
    replicates: int = _DEFAULT["replicates"]
    validation_replicates: int = _DEFAULT["validation_replicates"]
    require_arrival: bool = not _DEFAULT["allow_timeouts"]
    normalisation: str = _DEFAULT["normalisation"]
    robot_model: Realism = IDEAL
    noise_replicates: int = _DEFAULT["noise_replicates"]
    out: str = _DEFAULT["out"]
    allow_large: bool = False
    workers: int | None = None
    scheduler: str | None = None

    @property
    def engine(self) -> distributed.Engine:
        """Where the swarm's evaluations run (:mod:`wpsim.distributed`)."""
        return distributed.Engine(workers=self.workers, scheduler=self.scheduler)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> TuneConfig:
        """The tuning of the tuning file ``path`` (module docstring). Raises ValueError for a
        missing or malformed file, an unknown key (listing the keys) or a bad value."""
        return TuneKeys.from_toml(path).config()

    def resolve(self) -> tuple[Controller, F64, F64, SimSettings]:
        """Check everything before any work; the controller, (K,) lower and upper bounds, and
        the settings with t_max filled in. Raises ValueError naming the problem, and
        :class:`wpsim.budget.TooLarge` if :meth:`cost` passes a limit (unless
        ``allow_large``)."""
        _check_int("evaluations", self.evaluations, 1)
        _check_int("seed", self.seed, 0)
        _check_int("n_particles", self.n_particles, 1)
        _check_int("archive_size", self.archive_size, 1)
        _check_int("replicates", self.replicates, 1)
        _check_int("validation_replicates", self.validation_replicates, 1)
        self.engine  # noqa: B018 (checks workers and scheduler)
        _check_int("noise_replicates", self.noise_replicates, 1)
        if not isinstance(self.robot_model, Realism):
            raise ValueError(
                "robot_model must be a wpsim.realism.Realism, got "
                f"{type(self.robot_model).__name__}"
            )
        if self.noise_replicates > 1 and not self.robot_model.has_noise:
            raise ValueError(
                f"noise_replicates {self.noise_replicates} needs a robot model with noise "
                f"(e.g. --robot-model realistic); the {self.robot_model.label} model draws none"
            )
        self.robot_model.timing(self.settings.dt)
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(
                f"unknown normalisation {self.normalisation!r}; choose one of "
                f"{', '.join(NORMALISATIONS)}"
            )
        if not self.paths:
            raise ValueError("the training set needs at least one polyline")
        controller = get(self.controller)
        if not self.robot_model.is_ideal:
            from wpsim.controllers import compiled_law

            if compiled_law(controller) is None:
                raise ValueError(
                    f"robot model {self.robot_model.label}: controller {controller.name!r} has "
                    "no compiled law (only the fused kernel simulates other robot models)"
                )
        names = tuple(controller.gain_names)
        bounds = controller.gain_bounds if self.bounds is None else self.bounds
        if len(bounds) != len(names):
            raise ValueError(
                f"bounds: controller {controller.name!r} has {len(names)} gains "
                f"({', '.join(names)}), got {len(bounds)} ranges"
            )
        lo = np.empty(len(names))
        hi = np.empty(len(names))
        for j, (name, pair) in enumerate(zip(names, bounds, strict=True)):
            if len(pair) != 2:
                raise ValueError(f"bounds: gain {name}: expected (low, high), got {pair!r}")
            a, b = float(pair[0]), float(pair[1])
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError(f"bounds: gain {name}: must be finite, got {a:g}:{b:g}")
            if not a < b:
                raise ValueError(f"bounds: gain {name}: low must be below high, got {a:g}:{b:g}")
            lo[j], hi[j] = a, b
        settings = self.settings
        for p in (*self.paths, *self.test_paths):
            _paths.check_reachable(p, settings.tolerance)
        check_step(self.robot, settings.dt, settings.tolerance, self.robot_model.control_period)
        if settings.t_max is None:
            settings = dataclasses.replace(settings, t_max=tune_t_max(self.paths, self.robot))
        self.cost().check(allowed=self.allow_large)
        return controller, lo, hi, settings

    def cost(self) -> budget.Cost:
        """What the tuning would cost, estimated from the configuration (:func:`tuning_cost`)."""
        return tuning_cost(
            evaluations=self.evaluations,
            n_particles=self.n_particles,
            n_gains=len(get(self.controller).gain_names),
            replicates=self.replicates * self.noise_replicates,
            validation_replicates=self.validation_replicates * self.noise_replicates,
            n_train=len(self.paths),
            n_test=len(self.test_paths),
            longest=max(p.length for p in self.paths),
            dt=self.settings.dt,
            t_max=self.settings.t_max,
            v_ref=self.robot.v_ref,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (polylines as waypoint lists, mm). The robot model and the
        noise replicates are in it when they are not the ideal model's single run (so an ideal
        tuning's record is what it always was)."""
        out = {
            "controller": self.controller,
            "evaluations": self.evaluations,
            "seed": self.seed,
            "n_particles": self.n_particles,
            "archive_size": self.archive_size,
            "algorithm": self.algorithm,
            "bounds": None if self.bounds is None else [list(b) for b in self.bounds],
            "scenario": self.scenario,
            "paths": [_path_dict(p) for p in self.paths],
            "test_paths": [_path_dict(p) for p in self.test_paths],
            "robot": dataclasses.asdict(self.robot),
            "settings": dataclasses.asdict(self.settings),
            "replicates": self.replicates,
            "validation_replicates": self.validation_replicates,
            "require_arrival": self.require_arrival,
            "normalisation": self.normalisation,
        }
        if not self.robot_model.is_ideal or self.noise_replicates > 1:
            model = {"name": self.robot_model.label, **self.robot_model.to_dict()}
            out["robot_model"] = {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in model.items()
            }
            out["noise_replicates"] = self.noise_replicates
        return out


def _path_dict(p: Polyline) -> dict[str, Any]:
    return {"name": p.name, "waypoints": p.waypoints.tolist()}


def _chosen(scenario: str) -> str:
    if scenario in ("waypoints", "sweep"):
        return f"--{scenario}"
    return f"--scenario {scenario}"
