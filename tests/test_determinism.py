"""The same inputs give the same bytes: a realistic tuning run again, on one core or two, in
process or on two Dask workers; ``wpsim aggregate`` of one log, three times; the polars
reductions of the result tables, whatever the row order. Timings and host names are left out
of what is compared (:data:`wpsim.digests.EXCLUDED_KEYS`); nothing else is."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal

from wpsim import analysis, ordered
from wpsim.digests import EXCLUDED_KEYS

ROOT = Path(__file__).resolve().parents[1]

#: A small realistic tuning like the main job's (data/main.toml, "tune new (realistic)"):
#: 2 training polylines from path seed 1000, 2 noise replicates, 40 evaluations = 2 iterations
#: of 20 particles, A re-measured on 2 held-out polylines.
TUNE = (
    "tune",
    "--controller",
    "new",
    "--robot-model",
    "realistic",
    "--noise-replicates",
    "2",
    "--scenario",
    "random",
    "--n-paths",
    "2",
    "--path-seed",
    "1000",
    "--evaluations",
    "40",
    "--particles",
    "20",
    "--test-paths",
    "2",
)


def _wpsim(*args: str, cwd: Path, one_core: bool = False, env: dict[str, str] | None = None) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT), **(env or {})}
    done = subprocess.run(
        [sys.executable, "-m", "wpsim", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        # what `taskset -c 0` does: the process and its threads on CPU 0 alone
        preexec_fn=(lambda: os.sched_setaffinity(0, {0})) if one_core else None,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def _results(value: object) -> object:
    """A tuning summary without its timings (EXCLUDED_KEYS), anywhere in it."""
    if isinstance(value, dict):
        return {k: _results(v) for k, v in value.items() if k not in EXCLUDED_KEYS}
    if isinstance(value, list):
        return [_results(v) for v in value]
    return value


def _tune(out: Path, *more: str, one_core: bool = False) -> dict[str, object]:
    _wpsim(*TUNE, "--out", str(out), *more, cwd=out.parent, one_core=one_core)
    raw = json.loads((out / "tune-new-smpso-seed0.json").read_text())
    assert "timings_s" in raw  # there, and left out of the comparison
    return _results(raw)  # type: ignore[return-value]


@pytest.fixture(scope="module")
def first_tuning(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    return _tune(tmp_path_factory.mktemp("tune") / "first")


def test_a_realistic_tuning_is_the_same_run_again(
    first_tuning: dict[str, object], tmp_path: Path
) -> None:
    assert first_tuning["front"]  # a tuning that found something
    assert _tune(tmp_path / "again") == first_tuning


@pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2, reason="needs two cores to compare one against two"
)
def test_a_realistic_tuning_is_the_same_on_one_core_as_on_two(
    first_tuning: dict[str, object], tmp_path: Path
) -> None:
    assert _tune(tmp_path / "one-core", one_core=True) == first_tuning


def test_a_realistic_tuning_is_the_same_on_two_dask_workers(
    first_tuning: dict[str, object], tmp_path: Path
) -> None:
    assert _tune(tmp_path / "workers", "--workers", "2") == first_tuning


def _numpy_avx512() -> list[str]:
    """numpy's AVX-512 code paths that it would run on this CPU (NPY_DISABLE_CPU_FEATURES
    names), [] where it has none."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as umath  # type: ignore[no-redef]
    dispatch = getattr(umath, "__cpu_dispatch__", [])
    features = getattr(umath, "__cpu_features__", {})
    return [f for f in dispatch if ("AVX512" in f or f == "X86_V4") and features.get(f)]


@pytest.mark.skipif(
    not _numpy_avx512(),
    reason="numpy runs no AVX-512 code on this CPU: switched off, it would be the same run",
)
def test_every_optimiser_gives_the_same_bits_with_numpy_avx512_switched_off(
    tmp_path: Path,
) -> None:
    # numpy picks its SIMD loops (pow, arctan2, sin, ...) by the CPU, and with AVX-512 they
    # round differently; a result may not depend on which CPU a user has. Every optimiser,
    # two seeds, each front re-measured and compared: once as numpy runs here, once as on a
    # CPU without AVX-512. (np.power through `**` in the mutations once made 18 of the main
    # job's 45 digests differ on such a machine.)
    compare = (
        "tune",
        "--compare-algorithms",
        "mopso:10,omopso:10,smpso:10,random:10",
        "--seeds",
        "0:2",
        "--evaluations",
        "40",
        "--force",
    )
    results = []
    for tag, disabled in (("native", None), ("no-avx512", " ".join(_numpy_avx512()))):
        out = tmp_path / tag
        env = {} if disabled is None else {"NPY_DISABLE_CPU_FEATURES": disabled}
        _wpsim(*compare, "--out", str(out), cwd=tmp_path, env=env)
        results.append(_results(json.loads((out / "compare-algorithms.json").read_text())))
    assert results[0]["runs"]  # the comparison ran every optimiser
    assert results[0] == results[1]


def test_aggregate_of_one_log_gives_the_same_tables_three_times(tmp_path: Path) -> None:
    """Few groups (two controllers, one gain set), where polars' own group means were not
    stable; realistic runs, with safety tables."""
    log = tmp_path / "sweep.mcap"
    _wpsim(
        "sweep",
        str(ROOT / "data" / "sweeps" / "random-sharp.toml"),
        "--seeds",
        "0:24",
        "--controllers",
        "new,standard",
        "--robot-models",
        "realistic",
        "--trace",
        "none",
        "--out",
        str(log),
        cwd=tmp_path,
    )
    names = ("turns", "scenarios", "safety-turns", "safety-scenarios")
    tables = []
    for i in range(3):
        out = tmp_path / f"agg{i}"
        _wpsim("aggregate", str(log), "--out", str(out), cwd=tmp_path)
        tables.append({n: pl.read_parquet(out / f"sweep.{n}.parquet") for n in names})
    assert tables[0]["scenarios"].height == 2
    for again in tables[1:]:
        for n in names:
            assert_frame_equal(again[n], tables[0][n], check_exact=True)


def test_ordered_reductions_are_the_same_bits_every_time_and_in_any_order() -> None:
    """wpsim.ordered on a small group_by (5 groups, 2 000 rows of mixed magnitudes), 30 times;
    with ``ordered=False``, also on the rows shuffled."""
    rng = np.random.default_rng(11)
    n = 2000
    df = pl.DataFrame(
        {"k": rng.integers(0, 5, n), "x": rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)}
    )

    def reduce(frame: pl.DataFrame, *, keep: bool) -> pl.DataFrame:
        return (
            frame.lazy()
            .group_by("k")
            .agg(
                ordered.mean("x", ordered=keep).alias("m"),
                ordered.total("x", ordered=keep).alias("s"),
                ordered.std("x", ordered=keep).alias("sd"),
            )
            .sort("k")
            .collect(engine="in-memory")
        )

    for keep in (True, False):
        first = reduce(df, keep=keep)
        for _ in range(30):
            assert_frame_equal(reduce(df, keep=keep), first, check_exact=True)
    first = reduce(df, keep=False)
    for seed in range(5):
        shuffled = df.sample(fraction=1.0, shuffle=True, seed=seed)
        assert_frame_equal(reduce(shuffled, keep=False), first, check_exact=True)
    # the same values as polars' own reductions, to rounding
    plain = df.group_by("k").agg(pl.col("x").mean().alias("m")).sort("k")
    np.testing.assert_allclose(first["m"].to_numpy(), plain["m"].to_numpy(), rtol=1e-9)


def test_scenario_table_is_the_same_bits_for_the_runs_in_any_order() -> None:
    """The per-scenario table of a runs table sorts by run before its means: shuffled runs
    give the same bits."""
    rng = np.random.default_rng(2)
    n = 300
    runs = pl.DataFrame(
        {
            "run": np.arange(n, dtype=np.uint32),
            "controller": rng.choice(["new", "standard"], n),
            "gain_set": "default",
            "robot_model": "realistic",
            "scenario": "random",
            "complete": True,
            "arrived": rng.random(n) < 0.9,
            **{
                c: rng.random(n) * 10.0 ** rng.integers(-3, 3, n)
                for c in ("mean_cross_track", "mean_velocity_error", "max_cross_track")
            },
            "angular_effort": rng.random(n) * 100.0,
            "time_to_goal": rng.random(n) * 30.0,
        }
    )
    first = analysis.scenario_table(runs)
    for seed in range(5):
        again = analysis.scenario_table(runs.sample(fraction=1.0, shuffle=True, seed=seed))
        assert_frame_equal(again, first, check_exact=True)
