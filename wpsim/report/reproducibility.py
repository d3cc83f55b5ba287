"""The report's reproducibility block: package versions, the lock file, the source tree's
commit (:func:`wpsim.sweep.provenance.git_commit`, as a sweep log records it), the seeds and
provenance the input logs record, their configurations and the rebuild command.

The versions are those of the running environment (``importlib.metadata``): every package the
lock file (``requirements/lock.txt``, :func:`lock_file`) pins, each marked where the installed
version is not the locked one, and the lock file's sha256; without a lock file, wpsim's own
dependencies."""

from __future__ import annotations

import os
import platform
import re
from importlib import metadata
from pathlib import Path

from wpsim.digests import file_sha256
from wpsim.report.inputs import Inputs
from wpsim.report.model import Reproducibility
from wpsim.report.text import short_list
from wpsim.sweep.provenance import git_commit

__all__ = ["LOCK_FILE", "lock_file", "lock_rows", "locked", "reproducibility", "versions"]

#: The pinned environment, relative to the source tree (``nox -s lock`` writes it).
LOCK_FILE = "requirements/lock.txt"
#: Packages always listed (the report's own), whether or not a lock file is found.
_ALWAYS = ("numpy", "polars", "mcap", "matplotlib", "wpsim")
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)", re.MULTILINE)
_REQ_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*")


def lock_file() -> Path | None:
    """The lock file of the source tree wpsim runs from, else of the current directory (the
    main job runs from the repository's top), else None."""
    for top in (Path(__file__).resolve().parents[2], Path(os.getcwd())):
        candidate = top / LOCK_FILE
        if candidate.is_file():
            return candidate
    return None


def locked(path: str | os.PathLike[str]) -> dict[str, str]:
    """Package -> pinned version of a lock file (``name==version`` lines), in file order."""
    text = Path(path).read_text(encoding="utf-8")
    return {m.group(1).lower(): m.group(2) for m in _PIN.finditer(text)}


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def versions(lock: dict[str, str] | None = None) -> dict[str, str]:
    """Python's version and the installed version of each package of ``lock`` (package ->
    pinned version; default: :func:`locked` of :func:`lock_file`, or wpsim's direct
    dependencies if there is none), sorted by name after "python"; "2.5.0 (lock: 2.4.6)" where
    the environment differs from the lock, "not installed" where it lacks a package."""
    if lock is None:
        path = lock_file()
        lock = locked(path) if path is not None else {}
    names = set(lock) | set(_ALWAYS)
    if not lock:
        for req in metadata.requires("wpsim") or ():
            m = _REQ_NAME.match(req)
            if m and "extra ==" not in req:
                names.add(m.group(0).lower())
    out = {"python": platform.python_version()}
    for name in sorted(names):
        have = _installed(name)
        pin = lock.get(name)
        if have is None:
            out[name] = "not installed" + (f" (lock: {pin})" if pin else "")
        elif pin is not None and have != pin and name != "wpsim":
            out[name] = f"{have} (lock: {pin})"
        else:
            out[name] = have
    return out


def lock_rows() -> tuple[tuple[str, str], ...]:
    """(what, value) rows of the lock file: its path and sha256, and whether the environment
    matches it; () without a lock file."""
    path = lock_file()
    if path is None:
        return (("lock file", f"none found ({LOCK_FILE})"),)
    lock = locked(path)
    differ = [n for n in lock if _installed(n) != lock[n]]
    match = "matches the lock" if not differ else f"differs from the lock in {', '.join(differ)}"
    return (("lock file", f"{LOCK_FILE} (sha256 {file_sha256(path)})"), ("environment", match))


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
        lock=lock_rows(),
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
