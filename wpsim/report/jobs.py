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

The steps are found by the names :data:`STEPS` gives them in ``data/main.toml``; a test keeps
the two in step. Without the file (wpsim installed away from its checkout) the commands say
where the main job is described instead.
"""

from __future__ import annotations

import json
import os
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wpsim import mainjob

__all__ = ["STEPS", "MainJob", "main_job", "peer_tuning_paths", "recorded_command"]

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
#: The command that runs the whole main job.
REPRODUCE = "nox -s reproduce"


@dataclass(frozen=True, slots=True)
class MainJob:
    """The commands of the main job (``nox -s reproduce``) that make the report's inputs.

    Attributes:
        sweep_paper: the sweep of the paper's four trajectories (``data/runs/paper.mcap``).
        sweep_random: the sweep of random sharp-turn polylines.
        tune: the paper's tuning of one controller on the 3π/4 turn; ``{controller}`` is
            replaced by the controller's name.
        peer_tune: the tuning of one controller for the peer comparison (``{controller}``).
        peer_sweep: the random sweep with every controller's tuned gains as well.
        robust_tune: the robust tuning (on several random polylines at once).
        reproduce: the command that runs all of the above and the report.
        peer_tune_paths: how many random polylines ``peer_tune`` tunes on (its ``--n-paths``).
    """

    sweep_paper: str
    sweep_random: str
    tune: str
    peer_tune: str
    peer_sweep: str
    robust_tune: str
    reproduce: str
    peer_tune_paths: int

    def tune_for(self, controller: str) -> str:
        """:attr:`tune` for ``controller`` (shell-quoted: a name may come from a log)."""
        return self.tune.format(controller=shlex.quote(controller))

    def peer_tune_for(self, controller: str) -> str:
        """:attr:`peer_tune` for ``controller`` (shell-quoted)."""
        return self.peer_tune.format(controller=shlex.quote(controller))


def _template(step: mainjob.Step) -> str:
    """The step's command with its ``--controller`` value replaced by ``{controller}``."""
    mark = "WPSIM_CONTROLLER"  # a word shlex leaves unquoted, replaced after quoting
    args = list(step.args)
    for i, arg in enumerate(args[:-1]):
        if arg == "--controller":
            args[i + 1] = mark
    command = mainjob.Step(step.name, tuple(args), step.after, step.inputs).command
    return command.replace(mark, "{controller}")


def main_job(path: str | os.PathLike[str] = mainjob.DEFAULT_FILE) -> MainJob:
    """The main job's commands, from ``path`` (default ``data/main.toml`` of the working
    directory). Raises ValueError if the file exists but lacks a step of :data:`STEPS`."""
    if not os.path.isfile(path):
        where = f"the main job ({os.fspath(path)} of a wpsim checkout)"
        return MainJob(where, where, where, where, where, where, REPRODUCE, 0)
    job = mainjob.MainJob.from_toml(path)
    steps = {fact: job.step(name) for fact, name in STEPS.items()}
    n_paths = steps["peer_tune"].option("--n-paths")
    return MainJob(
        sweep_paper=steps["sweep_paper"].command,
        sweep_random=steps["sweep_random"].command,
        tune=_template(steps["tune"]),
        peer_tune=_template(steps["peer_tune"]),
        peer_sweep=steps["peer_sweep"].command,
        robust_tune=steps["robust_tune"].command,
        reproduce=REPRODUCE,
        peer_tune_paths=int(n_paths) if n_paths is not None else 0,
    )


def recorded_command(logs: Sequence[Any], default: str) -> str:
    """The command recorded in the first of ``logs`` whose metadata has one (``command``,
    ``command_line`` or ``argv``), else ``default``."""
    for log in logs:
        md = getattr(log, "metadata", {}) or {}
        for key in ("command", "command_line", "argv"):
            if md.get(key):
                return str(md[key])
    return default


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
