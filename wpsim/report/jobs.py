"""The main job's facts that the report states, read from the main job's own description,
``data/main.toml`` (:mod:`wpsim.mainjob`): which command makes each input, and how the peer
controllers were tuned.

The report prefers what its inputs record about themselves: a sweep log's own command line
(metadata ``command_line``), a tuning log's configuration (bounds, budget, seed, polylines) and,
for the peer comparison, the tuning summaries that the random sweep's configuration names
(``tuned``). The values of :class:`MainJob` are used where the inputs do not say: in the
notices of missing inputs ("make them with …"), as the regeneration command of a section whose
logs record none (tuning logs record no command line), and as the peer tuning's polyline count
when its summaries are not at hand.

Every command the report prints is one its reader can run from the directory the report was
built in. The main job is read from ``data/main.toml`` there (a checkout: its commands name the
sweep files beside it), else from the checkout wpsim runs from (an editable install), else from
:data:`BUILT_IN`, the main job's steps as flags alone; a sweep file that is not there becomes the
flags it holds (:meth:`wpsim.sweep.SweepKeys.to_argv`), and so does a log's recorded command
line that names one. ``--force`` is left out: a command to make a missing input should not
overwrite an earlier one. A test keeps :data:`BUILT_IN` equal to what data/main.toml gives.

The steps are found by the names :data:`STEPS` gives them in ``data/main.toml``; a test keeps
the two in step.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wpsim import mainjob

__all__ = [
    "BUILT_IN",
    "STEPS",
    "MainJob",
    "in_checkout",
    "main_job",
    "peer_tuning_paths",
    "recorded_command",
    "runnable",
]

#: The main job's step behind each fact (names of ``[[step]]`` in data/main.toml). The tuning
#: steps are those of the controller "new"; the report states them for any controller.
STEPS: dict[str, str] = {
    "sweep_paper": "paper sweep",
    "sweep_random": "random sweep",
    "tune": "tune new",
    "peer_tune": "tune new (peers)",
    "peer_sweep": "random sweep",
    "robust_tune": "robust tuning",
}
#: The other steps whose commands sections print (the sensitivity study, the optimisers, the
#: realistic robot's sweeps and tunings).
OTHER_STEPS: tuple[str, ...] = (
    "table3 sensitivity",
    "compare optimisers",
    "paper realism sweep",
    "random realism sweep",
    "random realism sweep (realistic-tuned)",
    "tune new (realistic)",
)
#: Steps whose ``--controller new`` stands for any controller (:meth:`MainJob.for_controller`).
TEMPLATES: tuple[str, ...] = ("tune new", "tune new (peers)", "tune new (realistic)")
#: The command that runs the whole main job, in a checkout.
REPRODUCE = "nox -s reproduce"

#: The main job's steps that the report names, as commands of flags alone (no file needed):
#: what :func:`main_job` gives where neither the working directory nor wpsim's own checkout
#: has data/main.toml. Generated from data/main.toml with ``runnable(step, flags=True)``; a
#: test keeps the two equal.
BUILT_IN: dict[str, str] = {
    "paper sweep": (
        "wpsim sweep --out data/runs/paper.mcap --name paper --scenarios paper --controllers "
        "standard,new --gains standard=0.03,7.13,7.02 --gains new=1.51,45.84 "
        "--heading-offsets 0.0,1e-12,-1e-12,1e-11,-1e-11,1e-10,-1e-10,1e-09,-1e-09"
    ),
    "random sweep": (
        "wpsim sweep --out data/runs/random-sharp.mcap --name random-sharp --trace none "
        "--scenarios random --controllers standard,new,switching,pure_pursuit,rpp,stanley --gains "
        "standard=0.03,7.13,7.02 --gains new=1.51,45.84 --tuned "
        "data/runs/peers/tune-standard-smpso-seed0.json,"
        "data/runs/peers/tune-new-smpso-seed0.json,"
        "data/runs/peers/tune-switching-smpso-seed0.json,"
        "data/runs/peers/tune-pure_pursuit-smpso-seed0.json,"
        "data/runs/peers/tune-rpp-smpso-seed0.json,"
        "data/runs/peers/tune-stanley-smpso-seed0.json --seeds 0:1000 --spec sharp"
    ),
    "tune new": ("wpsim tune --controller new --out data/runs"),
    "tune new (peers)": (
        "wpsim tune --controller new --scenario random --n-paths 8 --path-seed 1000 "
        "--evaluations 2000 --particles 200 --test-paths 64 --out data/runs/peers"
    ),
    "robust tuning": (
        "wpsim tune --controller new --scenario random --n-paths 8 --evaluations 1000 "
        "--test-paths 64 --path-seed 1 --out data/runs/robust"
    ),
    "table3 sensitivity": (
        "wpsim sweep --out data/runs/table3-sensitivity.mcap --name table3-sensitivity "
        "--trace none --pose-rate 0.0 --scenarios paper --controllers standard,new --gains "
        "standard=0.03,7.13,7.02 --gains standard=0.03,7.13e-06,0.00702 --gains new=1.51,"
        "45.84 --gains new=1.51e-06,0.04584 --leg 100.0,175.0,250.0,350.0,500.0,700.0,1000.0 "
        "--heading-offsets 0.0,1e-12,-1e-12,1e-11,-1e-11,1e-10,-1e-10,1e-09,-1e-09,1e-08,"
        "-1e-08,1e-07,-1e-07,1e-06,-1e-06,1e-05,-1e-05,0.0001,-0.0001,0.001,-0.001,0.01,"
        "-0.01,0.1,-0.1 --dt 0.001,0.002,0.005,0.01,0.02 --tolerance 1.0,3.0,5.0,10.0,20.0,"
        "30.0"
    ),
    "compare optimisers": (
        "wpsim tune --compare --compare-algorithms --seeds 0:10 --out data/runs/optimisers"
    ),
    "paper realism sweep": (
        "wpsim sweep --out data/runs/paper-realism.mcap --name paper-realism --scenarios "
        "paper --controllers standard,new,switching,pure_pursuit,rpp,stanley --gains "
        "standard=0.03,7.13,7.02 --gains new=1.51,45.84 --heading-offsets 0.0,1e-12,-1e-12,"
        "1e-11,-1e-11,1e-10,-1e-10,1e-09,-1e-09 --robot-models ideal,realistic"
    ),
    "random realism sweep": (
        "wpsim sweep --out data/runs/random-sharp-realism.mcap --name random-sharp-realism "
        "--trace none --scenarios random --controllers standard,new,switching,pure_pursuit,"
        "rpp,stanley --gains standard=0.03,7.13,7.02 --gains new=1.51,45.84 --tuned "
        "data/runs/peers/tune-standard-smpso-seed0.json,"
        "data/runs/peers/tune-new-smpso-seed0.json,"
        "data/runs/peers/tune-switching-smpso-seed0.json,"
        "data/runs/peers/tune-pure_pursuit-smpso-seed0.json,"
        "data/runs/peers/tune-rpp-smpso-seed0.json,"
        "data/runs/peers/tune-stanley-smpso-seed0.json --seeds 0:200 --spec sharp "
        "--robot-models ideal,realistic"
    ),
    "random realism sweep (realistic-tuned)": (
        "wpsim sweep --out data/runs/random-sharp-realism-rtuned.mcap --name "
        "random-sharp-realism --trace none --scenarios random --controllers standard,new "
        "--gains standard=0.03,7.13,7.02 --gains new=1.51,45.84 --tuned "
        "data/runs/realism/tune-standard-smpso-seed0.json,"
        "data/runs/realism/tune-new-smpso-seed0.json --seeds 0:200 --spec sharp "
        "--robot-models ideal,realistic"
    ),
    "tune new (realistic)": (
        "wpsim tune --controller new --robot-model realistic --noise-replicates 2 --scenario "
        "random --n-paths 8 --path-seed 1000 --evaluations 1000 --particles 100 --test-paths "
        "64 --out data/runs/realism"
    ),
}


@dataclass(frozen=True, slots=True)
class MainJob:
    """The commands of the main job that make the report's inputs, each runnable from the
    working directory (module docstring).

    Attributes:
        commands: step name -> command (the steps of :data:`STEPS` and :data:`OTHER_STEPS`).
        reproduce: the command that runs the whole main job, or None where there is no main
            job to run (outside a checkout: run the commands of the report in order).
        peer_tune_paths: how many random polylines the peer tunings tune on (``--n-paths``).
        where: where the commands come from, for the report's reader.
    """

    commands: Mapping[str, str] = field(default_factory=dict)
    reproduce: str | None = None
    peer_tune_paths: int = 0
    where: str = ""

    def step(self, name: str) -> str:
        """The command of the step ``name``."""
        return self.commands[name]

    def for_controller(self, name: str, controller: str) -> str:
        """The command of the step ``name`` (one of :data:`TEMPLATES`) for ``controller``
        (shell-quoted: a name may come from a log)."""
        words = shlex.split(self.commands[name])
        i = words.index("--controller")
        words[i + 1] = controller
        return shlex.join(words)

    @property
    def sweep_paper(self) -> str:
        """The sweep of the paper's four trajectories (``data/runs/paper.mcap``)."""
        return self.step(STEPS["sweep_paper"])

    @property
    def sweep_random(self) -> str:
        """The sweep of random sharp-turn polylines."""
        return self.step(STEPS["sweep_random"])

    @property
    def peer_sweep(self) -> str:
        """The random sweep with every controller's tuned gains as well."""
        return self.step(STEPS["peer_sweep"])

    @property
    def robust_tune(self) -> str:
        """The robust tuning (on several random polylines at once)."""
        return self.step(STEPS["robust_tune"])

    def tune_for(self, controller: str) -> str:
        """The paper's tuning of ``controller`` on the 3π/4 turn."""
        return self.for_controller(STEPS["tune"], controller)

    def peer_tune_for(self, controller: str) -> str:
        """The tuning of ``controller`` for the peer comparison."""
        return self.for_controller(STEPS["peer_tune"], controller)


def runnable(step: mainjob.Step, root: str | os.PathLike[str] = ".", *, flags: bool = False) -> str:
    """``step`` as a command to run from the working directory: without ``--force``, and a
    sweep file (relative to ``root``, the main job's directory) replaced by the flags it holds
    when it is not at the same path from here, or when ``flags``."""
    from wpsim import configfile
    from wpsim.sweep import SweepKeys

    args = [a for a in step.args if a != "--force"]
    if args[0] == "sweep" and len(args) > 1 and args[1].endswith(".toml"):
        here = Path(args[1])
        there = Path(root) / args[1]
        same = here.is_file() and os.path.samefile(here, there) if there.is_file() else False
        if flags or not same:
            import argparse

            parser = argparse.ArgumentParser(exit_on_error=False)
            configfile.add_flags(parser, SweepKeys.flags(), given=True)
            given = SweepKeys.from_args(parser.parse_args(args[2:]))
            keys = SweepKeys.from_toml(there).merged(given)
            if keys.name is None:  # the sweep's name is its file's stem
                keys = dataclasses.replace(keys, name=there.stem)
            args = ["sweep", *keys.to_argv()]
    return shlex.join(["wpsim", *args])


def _read(path: Path, root: Path, *, flags: bool = False) -> MainJob:
    job = mainjob.MainJob.from_toml(path)
    names = (*dict.fromkeys(STEPS.values()), *OTHER_STEPS)
    commands = {name: runnable(job.step(name), root, flags=flags) for name in names}
    return _job(commands, REPRODUCE if root.resolve() == Path.cwd().resolve() else None, str(path))


def _job(commands: Mapping[str, str], reproduce: str | None, where: str) -> MainJob:
    words = shlex.split(commands[STEPS["peer_tune"]])
    n_paths = words[words.index("--n-paths") + 1] if "--n-paths" in words else "0"
    return MainJob(dict(commands), reproduce, int(n_paths), where)


def _checkout() -> Path | None:
    """The checkout wpsim runs from (an editable install), if it has a main job."""
    import wpsim

    root = Path(wpsim.__file__).resolve().parents[1]
    return root if (root / mainjob.DEFAULT_FILE).is_file() else None


def in_checkout() -> bool:
    """Whether the working directory is the checkout wpsim runs from (its benchmark page,
    ``reports/performance``, describes that checkout)."""
    checkout = _checkout()
    return checkout is not None and checkout == Path.cwd().resolve()


def main_job(path: str | os.PathLike[str] | None = mainjob.DEFAULT_FILE) -> MainJob:
    """The main job's commands (module docstring): from ``path`` (default ``data/main.toml`` of
    the working directory), else from wpsim's own checkout, else :data:`BUILT_IN`; with
    ``path`` None, :data:`BUILT_IN` only. Raises ValueError if a file exists but lacks a step
    of :data:`STEPS`."""
    if path is not None and os.path.isfile(path):
        return _read(Path(path), Path(path).resolve().parents[1])
    checkout = _checkout() if path is not None else None
    if checkout is not None:
        return _read(checkout / mainjob.DEFAULT_FILE, checkout)
    return _job(BUILT_IN, None, "wpsim's description of its main job (wpsim.report.jobs)")


def recorded_command(logs: Sequence[Any], default: str) -> str:
    """The command recorded in the first of ``logs`` whose metadata has one (``command``,
    ``command_line`` or ``argv``), else ``default``; a recorded ``wpsim sweep FILE.toml …``
    whose file is not at that path from here becomes the flags the log's configuration holds
    (with ``--out`` the log), so that it runs from here."""
    for log in logs:
        md = getattr(log, "metadata", {}) or {}
        for key in ("command", "command_line", "argv"):
            if md.get(key):
                return _here(str(md[key]), md, getattr(log, "path", None))
    return default


def _here(command: str, metadata: Mapping[str, str], path: str | None) -> str:
    """``command`` runnable from here (see :func:`recorded_command`)."""
    try:
        words = shlex.split(command)
    except ValueError:
        return command
    file = words[2] if len(words) > 2 and words[:2] == ["wpsim", "sweep"] else ""
    if not file.endswith(".toml") or os.path.isfile(file) or not metadata.get("config_toml"):
        return command
    from wpsim.sweep import SweepKeys

    try:
        keys = SweepKeys.from_mapping(tomllib.loads(metadata["config_toml"]))
    except (tomllib.TOMLDecodeError, ValueError):
        return command
    out = ["--out", str(path)] if path else []
    return shlex.join(["wpsim", "sweep", *keys.to_argv(), *out])


def _find(recorded: str, near: str) -> Path | None:
    """The file ``recorded`` (a path as the sweep was given it): as is, else relative to the
    log's folder ``near`` or one of its parents (the sweep ran from a project's root)."""
    path = Path(recorded)
    if path.is_absolute():
        return path if path.is_file() else None
    if path.is_file():
        return path
    for parent in Path(os.path.abspath(near)).parents:
        if (parent / path).is_file():
            return parent / path
    return None


def peer_tuning_paths(sweeps: Sequence[Any], default: int) -> str:
    """How many polylines the tuned gains of ``sweeps`` were tuned on, as text ("8", or
    "4–8" if they differ): ``n_paths`` of the tuning summaries (JSON) that the sweeps'
    configurations name (``tuned``), when every one is found; else ``default``."""
    counts: set[int] = set()
    for log in sweeps:
        try:
            config = json.loads((log.metadata or {}).get("config_json") or "{}")
        except json.JSONDecodeError:
            return str(default)
        for source in config.get("tuned") or ():
            found = _find(str(source), log.path)
            try:
                n = json.loads(found.read_text(encoding="utf-8")).get("n_paths") if found else None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                n = None
            if not isinstance(n, int):
                return str(default)
            counts.add(n)
    if not counts:
        return str(default)
    return f"{min(counts)}" if len(counts) == 1 else f"{min(counts)}–{max(counts)}"
