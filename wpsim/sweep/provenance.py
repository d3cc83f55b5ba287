"""Where a sweep log comes from: the configuration, the versions and the source tree's git
commit, as the log's ``wpsim`` metadata records them (:func:`provenance`). :func:`git_commit`
is also the report's (:mod:`wpsim.report.reproducibility`)."""

from __future__ import annotations

import json
import os
import platform
import subprocess

import numpy as np

from wpsim.sweep.config import SweepConfig

__all__ = ["git_commit", "provenance"]


def git_commit() -> tuple[str, str]:
    """(commit, "true"/"false" for uncommitted changes) of the wpsim source tree, or
    ("unknown", "unknown") outside a git checkout."""
    here = os.path.dirname(os.path.abspath(__file__))

    def git(*command: str) -> str:
        return subprocess.run(
            ["git", "-C", here, *command], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown", "unknown"
    return sha or "unknown", "true" if dirty else "false"


def provenance(config: SweepConfig) -> dict[str, str]:
    """Metadata of a sweep log: configuration (TOML and JSON; where it runs left out: the
    output file, the log being the output, and the engine), robot, version, git commit."""
    import dataclasses

    import polars
    import zstandard

    from wpsim import __version__

    sha, dirty = git_commit()
    robot = config.robot
    return {
        "wpsim_version": __version__,
        "git_commit": sha,
        "git_dirty": dirty,
        "config_toml": config.to_toml(record=True),
        "config_json": json.dumps(config.to_options(record=True), sort_keys=True),
        "robot_json": json.dumps(dataclasses.asdict(robot), sort_keys=True),
        "runs": str(config.n_runs),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "polars": polars.__version__,
        "zstandard": zstandard.__version__,
        "units": "lengths mm, angles rad, times s, velocities mm/s and rad/s",
    }
