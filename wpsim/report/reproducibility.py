"""The report's reproducibility block: package versions, the source tree's commit
(:func:`wpsim.sweep.provenance.git_commit`, as a sweep log records it), the seeds and
provenance the input logs record, their configurations and the rebuild command."""

from __future__ import annotations

import platform

from wpsim.report.inputs import Inputs
from wpsim.report.model import Reproducibility
from wpsim.report.text import short_list
from wpsim.sweep.provenance import git_commit

__all__ = ["reproducibility", "versions"]


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a report depends on."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("numpy", "polars", "mcap", "matplotlib", "wpsim"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _commit(sha: str, dirty: str) -> str:
    """A commit as the report shows it: ``sha``, with "+dirty" if the tree had changes."""
    return sha + "+dirty" if dirty == "true" else sha


def _seeds(inputs: Inputs) -> tuple[tuple[str, str], ...]:
    out = []
    for log in inputs.sweeps:
        seeds = log.runs["seed"].drop_nulls().unique().sort().to_list()
        if seeds:
            out.append((f"{log.path}: random polylines", short_list(seeds, 12)))
    for t in inputs.tunes:
        what = f"{t.path}: optimiser ({t.controller}, tuned on {t.scenario})"
        out.append((what, str(t.seed)))
    return tuple(out)


def _provenance(inputs: Inputs) -> tuple[tuple[str, str, str, str], ...]:
    """(file, wpsim version, git commit, command) of each sweep log, from its metadata."""
    out = []
    for log in inputs.sweeps:
        md = log.metadata or {}
        commit = _commit(md.get("git_commit", "unknown"), md.get("git_dirty", ""))
        command = next((md[k] for k in ("command", "command_line", "argv") if md.get(k)), "–")
        out.append((log.path, md.get("wpsim_version", "unknown"), commit, command))
    return tuple(out)


def reproducibility(inputs: Inputs, command: str) -> Reproducibility:
    """The block for a report built from ``inputs`` by ``command``."""
    return Reproducibility(
        versions=versions(),
        git_commit=_commit(*git_commit()),
        seeds=_seeds(inputs),
        inputs=tuple(inputs.files),
        command=command,
        provenance=_provenance(inputs),
        configs=tuple(
            (log.path, log.metadata["config_toml"])
            for log in inputs.sweeps
            if (log.metadata or {}).get("config_toml")
        ),
    )
