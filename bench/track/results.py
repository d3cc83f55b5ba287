"""The saved runs: curate a pytest-benchmark JSON document, save it, find and select saved runs.

A saved run is ``<results>/<machine>/NNNN_<commit>_<YYYYmmdd_HHMMSS>[_uncommitted-changes].json``
in pytest-benchmark's own file format (so ``pytest-benchmark --storage file://bench/results
list`` reads it), made small enough to commit by :func:`curate`. bench/results/README.md
describes the folder.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bench.track import clocks

__all__ = [
    "DEFAULT_RESULTS",
    "FASTEST_KEPT",
    "MACHINE_ENV",
    "curate",
    "machine_key",
    "merge_rerun",
    "read_raw",
    "run_files",
    "save_run",
    "select_run",
]

#: The committed history folder of this checkout, bench/results.
DEFAULT_RESULTS = Path(__file__).resolve().parents[1] / "results"
#: Environment variable naming the machine, instead of the key derived from its hardware.
MACHINE_ENV = "WPSIM_BENCH_MACHINE"
#: Rounds kept per benchmark in a saved run (the fastest ones, sorted), s.
FASTEST_KEPT = 5

_RUN_FILE = re.compile(r"^(\d{4})_.*\.json$")
_STATS_KEPT = (
    "min",
    "max",
    "mean",
    "stddev",
    "rounds",
    "median",
    "iqr",
    "q1",
    "q3",
    "iqr_outliers",
    "stddev_outliers",
    "outliers",
    "ld15iqr",
    "hd15iqr",
    "ops",
    "total",
    "iterations",
)
_BENCH_KEPT = ("group", "name", "fullname", "params", "param", "extra_info", "options")


def _slug(text: str) -> str:
    text = re.sub(r"\((r|tm|c)\)", "", text.lower())
    return re.sub(r"[^a-z0-9.]+", "-", text).strip("-.") or "unknown"


def machine_key(machine_info: Mapping[str, Any], override: str | None = None) -> str:
    """The name of a machine's folder in the history, e.g. ``vm-amd-epyc-avx512-2cpu-py3.11``.

    Made of the host name, the CPU model, ``avx512`` if the CPU has AVX-512 (``avx512f`` among
    its flags), the CPU count (from pytest-benchmark's ``machine_info``) and the Python version,
    because timings are only comparable on the same hardware and interpreter: cloud VMs report
    one brand, such as ``AMD EPYC``, for CPU generations with and without AVX-512, whose kernels
    numba compiles differently. ``override`` (or the environment variable
    ``WPSIM_BENCH_MACHINE``) names the machine instead.

    Raises:
        ValueError: if the name given is empty.
    """
    name = override if override is not None else os.environ.get(MACHINE_ENV)
    if name is not None:
        if not name.strip():
            raise ValueError(f"machine name must not be empty (check ${MACHINE_ENV})")
        return _slug(name)
    cpu = machine_info.get("cpu") or {}
    brand = cpu.get("brand_raw") or machine_info.get("processor") or machine_info.get("machine")
    count = cpu.get("count")
    python = ".".join(str(machine_info.get("python_version", "")).split(".")[:2])
    parts = [
        str(machine_info.get("node") or "host"),
        str(brand or "cpu"),
        "avx512" if "avx512f" in (cpu.get("flags") or ()) else "",
        f"{count}cpu" if count else "",
        f"py{python}" if python else "",
    ]
    return _slug("-".join(p for p in parts if p))


def _finite_or_none(value: Any) -> Any:
    """JSON without NaN/inf: non-finite floats become null, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def _curate_benchmark(i: int, bench: Mapping[str, Any]) -> dict[str, Any]:
    """One benchmark of a pytest-benchmark document without its per-round data."""
    try:
        stats = {k: bench["stats"][k] for k in _STATS_KEPT if k in bench["stats"]}
        for k in ("min", "median", "rounds"):
            stats[k] = bench["stats"][k]
        entry = {k: bench.get(k) for k in _BENCH_KEPT}
        if not entry["fullname"]:
            raise KeyError("fullname")
    except (KeyError, TypeError) as exc:
        raise ValueError(f"benchmark {i} of the document lacks the field {exc}") from None
    entry["stats"] = stats
    data = bench["stats"].get("data")
    if data:
        entry["fastest"] = sorted(data)[:FASTEST_KEPT]
    return entry


def curate(
    raw: Mapping[str, Any],
    *,
    machine: str | None = None,
    load_average: Sequence[float] | None = None,
    pytest_args: Sequence[str] = (),
) -> dict[str, Any]:
    """A pytest-benchmark JSON document (``--benchmark-json``), made small enough to commit.

    Every round's timing (``stats.data``) is dropped except the :data:`FASTEST_KEPT` fastest
    (``fastest``, sorted, s); failed benchmarks are not in pytest-benchmark's output. Added under
    ``wpsim``: the machine key (:func:`machine_key`), the load average (1, 5, 15 min) and CPU
    count, the timer and the slowdown factor if a slowed clock (:mod:`bench.track.clocks`) was
    used, and the pytest arguments.

    Raises:
        ValueError: if ``raw`` is not a pytest-benchmark document or holds no benchmark.
    """
    for key in ("machine_info", "commit_info", "benchmarks", "datetime"):
        if key not in raw:
            raise ValueError(f"not a pytest-benchmark JSON document: no {key!r} field")
    if not raw["benchmarks"]:
        raise ValueError("the pytest-benchmark document holds no benchmark (all skipped?)")
    benches = [_curate_benchmark(i, b) for i, b in enumerate(raw["benchmarks"])]
    timers = {
        str((b.get("options") or {}).get("timer", clocks.DEFAULT_TIMER)) for b in raw["benchmarks"]
    }
    slowed = any(clocks.is_slowed(t) for t in timers)
    out = {
        "machine_info": raw["machine_info"],
        "commit_info": raw["commit_info"],
        "benchmarks": benches,
        "datetime": raw["datetime"],
        "version": raw.get("version"),
        "wpsim": {
            "machine": machine_key(raw["machine_info"], machine),
            "load_average": list(load_average) if load_average is not None else None,
            "cpu_count": os.cpu_count(),
            "timer": sorted(timers),
            "slowdown": clocks.slowdown() if slowed else None,
            "pytest_args": list(pytest_args),
        },
    }
    return _finite_or_none(out)


def merge_rerun(run: Mapping[str, Any], rerun: Mapping[str, Any]) -> dict[str, Any]:
    """A curated run in which every benchmark that was run again (``rerun``, curated too) keeps
    the run with the lower minimum time: its stats and ``extra_info``, marked ``"rerun": true``.

    The minimum is the estimator of a benchmark's time; a second run of only the benchmarks that
    looked slower extends it over a second stretch of the machine's load, so an interruption that
    lasted a whole benchmark does not count as a regression, while a real slowdown shows in both.
    ``wpsim.rerun`` lists the benchmarks run again.

    Raises:
        ValueError: if the runs are of different machines or clocks.
    """
    if run["wpsim"]["machine"] != rerun["wpsim"]["machine"]:
        raise ValueError("the rerun is of another machine")
    if run["wpsim"]["timer"] != rerun["wpsim"]["timer"]:
        raise ValueError("the rerun was timed with another clock")
    again = {b["fullname"]: b for b in rerun["benchmarks"]}
    out = dict(run)
    out["benchmarks"] = []
    for b in run["benchmarks"]:
        r = again.get(b["fullname"])
        if r is not None:
            b = dict(r if r["stats"]["min"] < b["stats"]["min"] else b, rerun=True)
        out["benchmarks"].append(b)
    out["wpsim"] = dict(run["wpsim"], rerun=sorted(again))
    return out


def read_raw(path: str | Path) -> dict[str, Any]:
    """A pytest-benchmark JSON document read from ``path``.

    Raises:
        ValueError: naming the file, if it is missing or not JSON.
    """
    raw_path = Path(path)
    try:
        return json.loads(raw_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{raw_path}: no such file (did the benchmarks run?)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{raw_path}: not JSON ({exc})") from None


def _run_number(path: Path) -> int | None:
    m = _RUN_FILE.match(path.name)
    return int(m.group(1)) if m else None


def run_files(folder: str | Path, machine: str | None = None) -> list[tuple[str, int, Path]]:
    """(machine, number, path) of every saved run under ``folder`` (of ``machine`` only, if
    given), sorted by machine and number."""
    folder = Path(folder)
    out = []
    dirs = [folder / machine] if machine is not None else sorted(folder.iterdir())
    for d in dirs:
        if not d.is_dir():
            continue
        for p in d.iterdir():
            n = _run_number(p)
            if n is not None and p.is_file():
                out.append((d.name, n, p))
    return sorted(out, key=lambda t: (t[0], t[1]))


def save_run(curated: Mapping[str, Any], folder: str | Path) -> Path:
    """Write a curated run to ``folder/<machine>/NNNN_<commit>_<date>[_uncommitted-changes].json``.

    NNNN is one more than the highest number already in the machine's folder; the commit is the
    first 8 hex digits of ``commit_info.id`` and the date the run's UTC time. Never overwrites a
    file. Returns the path.

    Raises:
        ValueError: if the run was timed with a slowed clock (a deliberate slowdown).
    """
    info = curated.get("wpsim") or {}
    if info.get("slowdown") is not None:
        raise ValueError(
            f"refusing to save a run timed with a slowed clock ({clocks.SLOWDOWN_ENV}="
            f"{info['slowdown']:g}): its timings are inflated on purpose"
        )
    machine = info.get("machine") or machine_key(curated["machine_info"])
    folder = Path(folder) / machine
    folder.mkdir(parents=True, exist_ok=True)
    numbers = [n for _, n, _ in run_files(folder.parent, machine)]
    number = max(numbers, default=0) + 1
    commit = curated["commit_info"]
    when = dt.datetime.fromisoformat(curated["datetime"]).astimezone(dt.UTC)
    name = f"{number:04d}_{str(commit.get('id', 'unversioned'))[:8]}_{when:%Y%m%d_%H%M%S}"
    if commit.get("dirty"):
        name += "_uncommitted-changes"
    path = folder / f"{name}.json"
    text = json.dumps(curated, indent=1, allow_nan=False, ensure_ascii=True) + "\n"
    with path.open("x", encoding="utf-8") as fh:  # never overwrite a saved run
        fh.write(text)
    return path


def select_run(folder: str | Path, machine: str, ref: str) -> int:
    """The run number of ``ref``: "last", a number (3 or 0003) or a saved file's path.

    Raises:
        ValueError: if the machine has no saved run or ``ref`` names none of them.
    """
    folder = Path(folder)
    files = run_files(folder, machine) if (folder / machine).is_dir() else []
    if not files:
        raise ValueError(f"no saved run of machine {machine} in {folder}")
    if ref == "last":
        return files[-1][1]
    p = Path(ref)
    if p.suffix == ".json":
        for _, n, path in files:
            if path.resolve() == p.resolve():
                return n
        raise ValueError(f"{ref} is not a saved run of machine {machine} in {folder}")
    if not ref.isdigit():
        raise ValueError(f"a run is 'last', its number (e.g. 0003) or its file, got {ref!r}")
    n = int(ref)
    if n not in {m for _, m, _ in files}:
        raise ValueError(f"no run {n:04d} of machine {machine} in {folder}")
    return n
