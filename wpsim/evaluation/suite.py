"""A benchmark suite: the fixed, versioned set of runs ``wpsim evaluate`` puts every controller
through (``data/suites/<version>.toml``; docs/evaluate.md).

A suite file holds, besides its ``suite`` (the version) and ``description``:

- the settings of every run, keys of a sweep file (:data:`SETTING_KEYS`: the robot, the robot
  models, the corridor, dt, the tolerance, the trace, ...);
- ``[paper]``: the paper's four trajectories (Table III), from the start headings
  ``heading-offsets`` (rad);
- ``[test]``: random polylines, polyline k drawn with ``numpy.random.default_rng(k)`` for each
  seed k of ``seeds`` (``spec`` and its ranges as in a sweep file), held out from every tuning;
- ``[training]``: other such polylines (``seeds`` disjoint from the test set's) and the
  tuning's keys (:data:`TUNING_KEYS`, those of ``wpsim tune``) that ``wpsim evaluate --tune``
  and the built-ins' tuned gains use.

Every key is read by the parser that declares it (:class:`wpsim.sweep.SweepKeys`,
:class:`wpsim.tune.config.TuneKeys`), and the sweeps it makes are checked whole
(:class:`wpsim.sweep.SweepConfig`) when the file is read, so a bad suite is a one-line error
before any work.

**Digest.** :attr:`Suite.digest` is the sha256 (:func:`wpsim.digests.json_digest`, floats by
their bits) of :meth:`Suite.canonical`: what the suite makes, not how the file spells it:
every path's waypoints (mm) with its seed and start headings, the robot's body parameters and
each robot model's parameters, the run settings, the trace, and the tuning's settings. Comments,
the description, key order and spelling (``20`` or ``20.0``) do not enter it; a changed seed,
spec, preset value or model parameter does, even one made by a new wpsim. :data:`PUBLISHED`
pins the digest of each published version (a test checks the shipped files against it): a file
that names a published version but digests otherwise is that version *modified*
(:attr:`Suite.label`).

Experiments layer: it makes sweep and tuning configurations; it runs nothing.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wpsim import configfile
from wpsim.digests import json_digest
from wpsim.paths import Polyline
from wpsim.realism import model as realism_model
from wpsim.robot import parse_robot
from wpsim.sim import SimSettings
from wpsim.sweep import SweepConfig, SweepKeys
from wpsim.tune.config import TuneConfig, TuneKeys

__all__ = [
    "DEFAULT_SUITE",
    "FORMAT",
    "PUBLISHED",
    "SETTING_KEYS",
    "SUITES_DIR",
    "TUNING_KEYS",
    "Suite",
    "find_suite",
    "load_suite",
]

#: The suite ``wpsim evaluate`` runs without ``--suite``.
DEFAULT_SUITE = "v1"
#: Where suites live, relative to a checkout's top (and the working directory).
SUITES_DIR = os.path.join("data", "suites")
#: The ``format`` of the canonical form (:meth:`Suite.canonical`), part of the digest.
FORMAT = "wpsim-suite-1"
#: The digest of each published suite version (``data/suites/<version>.toml``).
PUBLISHED: dict[str, str] = {
    "v1": "2aacdf40e61d66c4eb47c8e55fc1566f37b221c2ed0e9caaef3039429537201a",
}

#: The keys of a sweep file a suite's top level may hold: the settings of every run.
SETTING_KEYS: tuple[str, ...] = (
    "robot",
    "robot-models",
    "realism",
    "corridor",
    "dt",
    "tolerance",
    "t-max",
    "integrator",
    "noise-seed",
    "common-noise",
    "trace",
    "pose-rate",
)
#: The keys of ``[paper]`` (sweep keys).
PAPER_KEYS: tuple[str, ...] = ("heading-offsets",)
#: The keys of the random sets ``[test]`` and ``[training]`` (sweep keys).
RANDOM_KEYS: tuple[str, ...] = ("seeds", "spec", "n-waypoints", "segment-length", "turn-range")
#: The keys of ``[training]`` that set the tuning (those of a tuning file, ``wpsim tune``).
TUNING_KEYS: tuple[str, ...] = (
    "evaluations",
    "particles",
    "archive",
    "algorithm",
    "seed",
    "replicates",
    "validation-replicates",
    "robot-model",
    "noise-replicates",
    "noise-seed",
    "allow-timeouts",
    "normalisation",
)
#: The parts of a suite, the sweeps of each controller (the training set is tuned on, never
#: swept).
PARTS: tuple[str, ...] = ("paper", "test")
_TOP_KEYS = ("suite", "description", *SETTING_KEYS, "paper", "test", "training")


def _sweep_keys(table: Mapping[str, object], allowed: Sequence[str], source: str) -> SweepKeys:
    """The sweep keys of ``table`` (only ``allowed`` ones), each parsed by its declaration."""
    configfile.Table(table, allowed, source)  # an unknown key: one line listing the known ones
    return SweepKeys.from_mapping(table, source=source)


def _table(value: object, name: str, source: str) -> Mapping[str, object]:
    if not isinstance(value, Mapping):
        raise ValueError(f"{source}: [{name}] must be a table, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class Suite:
    """A benchmark suite, read from its file (:func:`load_suite`; module docstring).

    Attributes:
        version: the file's ``suite`` (e.g. "v1").
        description: what it is, in a sentence.
        source: the file it was read from.
        settings: the settings of every run (sweep keys, :data:`SETTING_KEYS`).
        paper: the sweep keys of ``[paper]``; test: of ``[test]``; training: the random keys
            of ``[training]``.
        tuning: the tuning keys of ``[training]`` (:class:`wpsim.tune.config.TuneKeys`).
    """

    version: str
    description: str
    source: str
    settings: SweepKeys
    paper: SweepKeys
    test: SweepKeys
    training: SweepKeys
    tuning: TuneKeys

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Suite:
        """The suite of the file ``path``, every key and every sweep it makes checked.

        Raises:
            ValueError: a missing or malformed file, an unknown key (the message lists the
                keys), a bad value (naming the file and the key), test and training sets that
                share a polyline, or sweeps that cannot run.
        """
        source = os.fspath(path)
        return cls.from_mapping(configfile.read_toml(source, "suite file"), source=source)

    @classmethod
    def from_mapping(cls, table: Mapping[str, object], *, source: str = "") -> Suite:
        """The suite of a parsed suite file ``table`` (see :meth:`from_toml`)."""
        where = source or "suite"
        t = configfile.Table(table, _TOP_KEYS, source)
        version = t.get("suite", configfile.text)
        if not version or not version.strip() or any(c in version for c in "/\\\0"):
            raise ValueError(f"{where}: key 'suite': give the suite's version, e.g. suite = 'v1'")
        for part in ("paper", "test", "training"):
            if part not in table:
                raise ValueError(f"{where}: the suite has no [{part}] table")
        settings = {k: v for k, v in table.items() if k in SETTING_KEYS}
        train = _table(table["training"], "training", where)
        suite = cls(
            version=version.strip(),
            description=t.get("description", configfile.text) or "",
            source=source,
            settings=_sweep_keys(settings, SETTING_KEYS, source),
            paper=_sweep_keys(_table(table["paper"], "paper", where), PAPER_KEYS, source),
            test=_sweep_keys(_table(table["test"], "test", where), RANDOM_KEYS, source),
            training=_sweep_keys(
                {k: v for k, v in train.items() if k in RANDOM_KEYS},
                RANDOM_KEYS,
                source,
            ),
            tuning=_tuning_keys(train, source),
        )
        suite._check(where)
        return suite

    def _check(self, where: str) -> None:
        for name in ("test", "training"):
            if getattr(self, name).seeds is None:
                raise ValueError(f"{where}: [{name}] needs seeds (e.g. seeds = '0:300')")
        self.sweep("paper", ("new",))  # every check of a sweep, before any work
        test = self.sweep("test", ("new",))
        both = sorted(set(test.seeds) & set(self.training.value("seeds")))
        if both:
            raise ValueError(
                f"{where}: the test and training sets share seeds ({both[:5]}): a test "
                "polyline must be held out from the tuning, drawn from a generator of its own"
            )
        train = {p.waypoints.tobytes() for p in self.training_paths()}
        shared = [seed for _, p, seed in test.polylines() if p.waypoints.tobytes() in train]
        if shared:
            raise ValueError(
                f"{where}: the test set shares polylines with the training set (seeds "
                f"{shared[:5]}): a test polyline must be held out from the tuning"
            )
        self.tune_config("new", out=".").resolve()  # the tuning's checks (and its cost)

    # ------------------------------------------------------------------ what it makes

    def sweep(
        self,
        part: str,
        controllers: Sequence[str],
        *,
        tuned: Sequence[str] = (),
        robot_models: Sequence[str] | None = None,
        name: str | None = None,
        out: str | None = None,
    ) -> SweepConfig:
        """The sweep of ``part`` ("paper" or "test") for ``controllers`` at their default
        gains (and at the tuned gains of the tuning summaries ``tuned``), under the suite's
        robot models (or ``robot_models``, a subset), logged to ``out``."""
        if part not in PARTS:
            raise ValueError(f"a suite's parts are {', '.join(PARTS)}, not {part!r}")
        mine = self.paper if part == "paper" else self.test
        keys = self.settings.merged(mine)
        models = self.robot_models if robot_models is None else tuple(robot_models)
        extra: dict[str, Any] = {
            "scenarios": ("paper",) if part == "paper" else ("random",),
            "controllers": tuple(controllers),
            "robot_models": models,
            "name": name or f"suite-{self.version}-{part}",
            "description": f"wpsim benchmark suite {self.version}: {part}",
            "out": out,
        }
        if tuned:
            extra["tuned"] = tuple(tuned)
        if not any(m != "ideal" for m in models):  # the overrides apply to the others only
            extra["realism"] = None
        return dataclasses.replace(keys, **extra).config()

    @property
    def robot_models(self) -> tuple[str, ...]:
        """The suite's robot models, in order ("ideal", "realistic")."""
        return tuple(self.settings.value("robot_models"))

    def training_paths(self) -> tuple[Polyline, ...]:
        """The training polylines (mm), named ``train-seed<k>``."""
        keys = self.settings.merged(self.training)
        config = dataclasses.replace(
            keys, scenarios=("random",), controllers=("new",), realism=None, robot_models=None
        ).config()
        return tuple(
            Polyline(p.waypoints, name=f"train-seed{seed}") for _, p, seed in config.polylines()
        )

    def tune_config(self, controller: str, *, out: str) -> TuneConfig:
        """The tuning of ``controller`` on the training polylines, its summary and log written
        into ``out``: the tuning keys of ``[training]``, the suite's robot, dt, tolerance,
        integrator and corridor (t_max: the tuning's own default, 2 x the longest path / v_r,
        unless the suite sets t-max)."""
        v = self.tuning.value
        s = self.settings.value
        platform = parse_robot(s("robot"))
        model_name = v("robot_model")
        overrides = dict(platform.realistic) if model_name != "ideal" else {}
        seeds = self.training.value("seeds")
        return TuneConfig(
            controller=controller,
            evaluations=v("evaluations"),
            seed=v("seed"),
            n_particles=v("particles"),
            archive_size=v("archive"),
            algorithm=v("algorithm"),
            paths=self.training_paths(),
            scenario=(
                f"suite {self.version} training set ({len(seeds)} polylines, seeds "
                f"{_seed_text(seeds)})"
            ),
            robot=platform.robot,
            settings=SimSettings(
                dt=float(s("dt")[0]),
                tolerance=float(s("tolerance")[0]),
                t_max=s("t_max"),
                integrator=s("integrator"),
                corridor=float(s("corridor")),
            ),
            replicates=v("replicates"),
            validation_replicates=v("validation_replicates"),
            require_arrival=not v("allow_timeouts"),
            normalisation=v("normalisation"),
            robot_model=realism_model(model_name, **overrides, noise_seed=v("noise_seed")),
            noise_replicates=v("noise_replicates"),
            out=out,
        )

    def runs_per_controller(self) -> int:
        """Runs of one controller at one gain set (every part, every robot model)."""
        return sum(self.sweep(p, ("new",)).n_runs for p in PARTS)

    # ------------------------------------------------------------------ identity

    def canonical(self) -> dict[str, Any]:
        """What the suite makes, as plain data (module docstring): the input of :attr:`digest`."""
        paper = self.sweep("paper", ("new",))
        test = self.sweep("test", ("new",))
        robot = paper.robot
        train = self.tune_config("new", out=".")
        tuning = train.to_dict()
        for k in ("controller", "bounds", "scenario", "paths", "test_paths", "robot"):
            tuning.pop(k, None)
        return {
            "format": FORMAT,
            "suite": self.version,
            "robot": dataclasses.asdict(robot),
            "robot_models": {m.label: _plain(m.to_dict()) for m in paper.models()},
            "settings": _plain(dataclasses.asdict(paper.settings(paper.dts[0]))),
            "trace": paper.trace,
            "common_noise": paper.common_noise,
            "paper": {
                "heading_offsets": list(paper.heading_offsets),
                "paths": [_path(p, seed) for _, p, seed in paper.polylines()],
            },
            "test": {"paths": [_path(p, seed) for _, p, seed in test.polylines()]},
            "training": {
                "paths": [_path(p, None) for p in self.training_paths()],
                "tuning": _plain(tuning),
            },
        }

    @property
    def digest(self) -> str:
        """The sha256 (hex) of :meth:`canonical` (module docstring)."""
        return json_digest(self.canonical())

    @property
    def published(self) -> str | None:
        """The pinned digest of the published version this suite names, if any."""
        return PUBLISHED.get(self.version) or None

    @property
    def label(self) -> str:
        """The version, with " (modified)" when it names a published version whose digest is
        not this suite's."""
        pin = self.published
        return self.version if pin is None or pin == self.digest else f"{self.version} (modified)"


def _tuning_keys(table: Mapping[str, object], source: str) -> TuneKeys:
    """The tuning keys of ``[training]`` (:data:`TUNING_KEYS`; the rest are random keys)."""
    configfile.Table(table, (*TUNING_KEYS, *RANDOM_KEYS), source)
    tuning = {k: v for k, v in table.items() if k in TUNING_KEYS}
    return TuneKeys.from_mapping(tuning, source=source)


def _path(p: Polyline, seed: int | None) -> dict[str, Any]:
    return {"name": p.name, "seed": seed, "waypoints": p.waypoints.tolist()}


def _plain(value: object) -> Any:
    """``value`` with non-finite floats as text (inf) and tuples as lists, for JSON."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def _seed_text(seeds: Sequence[int]) -> str:
    if isinstance(seeds, range) and len(seeds) > 2:
        return f"{seeds.start}:{seeds.stop}"
    return ",".join(str(s) for s in seeds)


def find_suite(name: str | os.PathLike[str]) -> Path:
    """The file of the suite ``name``: a path to a ``.toml`` file as given, else
    ``data/suites/<name>.toml`` in the working directory, else in the checkout wpsim runs
    from. Raises ValueError (one line) naming where it looked and the suites found there."""
    given = Path(name)
    if given.suffix == ".toml" or given.parent != Path():
        if not given.is_file():
            raise ValueError(f"suite file {os.fspath(given)!r} does not exist")
        return given
    places = [Path.cwd() / SUITES_DIR]
    checkout = Path(__file__).resolve().parents[2] / SUITES_DIR
    if checkout not in places:
        places.append(checkout)
    for place in places:
        candidate = place / f"{name}.toml"
        if candidate.is_file():
            return candidate
    found = sorted({p.stem for place in places if place.is_dir() for p in place.glob("*.toml")})
    where = " or ".join(os.fspath(p) for p in places)
    listed = f" (suites there: {', '.join(found)})" if found else ""
    raise ValueError(f"no suite {name!r} in {where}{listed}; give a suite file FILE.toml")


def load_suite(name: str | os.PathLike[str] | Suite = DEFAULT_SUITE) -> Suite:
    """The suite ``name`` (:func:`find_suite`), read and checked; a :class:`Suite` as is."""
    if isinstance(name, Suite):
        return name
    return Suite.from_toml(find_suite(name))
