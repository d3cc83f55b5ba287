"""The report's versions: those of the running environment, checked against the lock file."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from wpsim.report import reproducibility as rr


def test_locked_reads_every_pin_of_a_hashed_lock(tmp_path: Path) -> None:
    lock = tmp_path / "lock.txt"
    lock.write_text(
        "# header\n"
        "numpy==2.4.6 \\\n"
        "    --hash=sha256:" + "a" * 64 + "\n"
        "    # via wpsim (pyproject.toml)\n"
        "Typing-Extensions==4.16.0 ; python_full_version < '3.12' \\\n"
        "    --hash=sha256:" + "b" * 64 + "\n",
        encoding="utf-8",
    )
    assert rr.locked(lock) == {"numpy": "2.4.6", "typing-extensions": "4.16.0"}


def test_versions_are_the_installed_ones_and_name_a_difference_from_the_lock() -> None:
    have = metadata.version("numpy")
    shown = rr.versions({"numpy": have, "polars": "0.0.1", "no-such-package-wpsim": "1.0"})
    assert shown["numpy"] == have
    assert shown["polars"] == f"{metadata.version('polars')} (lock: 0.0.1)"
    assert shown["no-such-package-wpsim"] == "not installed (lock: 1.0)"
    assert next(iter(shown)) == "python"
    assert list(shown)[1:] == sorted(k for k in shown if k != "python")


def test_the_repository_lock_pins_every_dependency_of_wpsim() -> None:
    lock = rr.lock_file()
    assert lock is not None
    pins = rr.locked(lock)
    for text in metadata.requires("wpsim") or ():
        req = Requirement(text)
        if req.marker is not None and not any(
            req.marker.evaluate({"extra": extra}) for extra in ("", "test")
        ):
            continue  # another extra (dev)
        name = canonicalize_name(req.name)
        assert name in pins, f"{name} is not in {rr.LOCK_FILE}: run nox -s lock"
        assert req.specifier.contains(pins[name]), f"{name}=={pins[name]} is not {req}"
