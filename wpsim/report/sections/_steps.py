"""The commands of main-job steps that :class:`wpsim.report.jobs.MainJob` does not name: read
from ``data/main.toml`` (:mod:`wpsim.mainjob`) by the step's name, for the sections added with
issue 17 (the sensitivity study of Table III, the comparison of optimisers)."""

from __future__ import annotations

import os

from wpsim import mainjob

__all__ = ["COMPARE_OPTIMISERS", "SENSITIVITY", "step_command"]

#: The names of the steps in data/main.toml (a test keeps them in step).
SENSITIVITY = "table3 sensitivity"
COMPARE_OPTIMISERS = "compare optimisers"


def step_command(name: str, path: str | os.PathLike[str] = mainjob.DEFAULT_FILE) -> str:
    """The command of the main job's step ``name`` (``wpsim sweep …``); where the main job is
    described instead, if the file or the step is not there."""
    where = f"the step {name!r} of the main job ({os.fspath(path)} of a wpsim checkout)"
    if not os.path.isfile(path):
        return where
    try:
        return mainjob.MainJob.from_toml(path).step(name).command
    except ValueError:
        return where
