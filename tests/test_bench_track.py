"""Tests of bench.track: saving and loading the benchmark history, the regression gate, the
scaling fits, the plots, the performance page and its manifest, the bench session's arguments,
and that the runtime package does not import the tooling.

Runs are synthetic pytest-benchmark documents, except in :func:`test_real_pytest_benchmark_run`,
which runs pytest-benchmark itself on a tiny benchmark (with and without the slowed clock), and
:func:`test_nox_bench_with_the_users_benchmark_json`, which runs one quick benchmark of bench/
the way ``nox -s bench -- --benchmark-json=...`` does.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from matplotlib.figure import Figure

from bench.track import clocks, fits, gate, history, page, plan, plots, results, runner
from bench.track.cli import main

MACHINE = "box-test-cpu-2cpu-py3.11"
#: The checkout (bench/ and wpsim/).
ROOT = Path(__file__).resolve().parents[1]


def bench(
    name: str,
    times: list[float],
    *,
    group: str | None = "simulator",
    extra: dict | None = None,
    timer: str = "perf_counter",
) -> dict:
    """One benchmark of a pytest-benchmark document, with its per-round times (s)."""
    data = sorted(times)
    mean = float(np.mean(data))
    q1, q3 = (float(np.quantile(data, q)) for q in (0.25, 0.75))
    return {
        "group": group,
        "name": name,
        "fullname": f"bench/bench_x.py::{name}",
        "params": None,
        "param": None,
        "extra_info": dict(extra or {}),
        "options": {"timer": timer, "min_rounds": 5, "disable_gc": False, "warmup": False},
        "stats": {
            "min": data[0],
            "max": data[-1],
            "mean": mean,
            "stddev": float(np.std(data, ddof=1)) if len(data) > 1 else 0.0,
            "rounds": len(data),
            "median": float(np.median(data)),
            "iqr": q3 - q1,
            "q1": q1,
            "q3": q3,
            "ops": 1 / mean,
            "total": float(np.sum(data)),
            "iterations": 1,
            "data": list(times),
        },
    }


def document(
    benches: list[dict], *, when: str = "2025-01-01T00:00:00+00:00", dirty: bool = False
) -> dict:
    """A pytest-benchmark JSON document (--benchmark-json) holding ``benches``."""
    return {
        "machine_info": {
            "node": "box",
            "processor": "x86_64",
            "machine": "x86_64",
            "python_version": "3.11.7",
            "cpu": {"brand_raw": "Test(R) CPU", "count": 2},
        },
        "commit_info": {"id": "0123456789abcdef" * 2 + "01234567", "dirty": dirty, "branch": "m"},
        "benchmarks": benches,
        "datetime": when,
        "version": "5.1.0",
    }


def rounds(t: float, spread: float = 0.01, n: int = 5) -> list[float]:
    """``n`` round times from ``t`` (the minimum) to ``t·(1 + spread)``, s."""
    return list(t * (1 + np.linspace(0.0, spread, n)))


def suite(scale: float = 1.0, speedup_scale: float = 1.0, when: str = "2025-01-01") -> dict:
    """A run of four benchmarks: a simulator benchmark with a speedup, the scalar reference,
    a short (2 ms) one and a tuning one. ``scale`` multiplies every time."""
    s = scale
    sim_time = 0.5 * s
    return document(
        [
            bench(
                "bench_simulator[16384]",
                rounds(sim_time),
                extra={
                    "robot_steps": 43_581_440,
                    "robot_steps_per_s": 43_581_440 / sim_time,
                    "speedup": 90.0 / speedup_scale,
                },
            ),
            bench(
                "bench_scalar_reference",
                rounds(0.03 * s),
                extra={"robot_steps_per_s": 2660 / (0.03 * s), "speedup": 1.0},
            ),
            bench("bench_tiny", rounds(0.002 * s), extra={"items_per_s": 1000 / (0.002 * s)}),
            bench(
                "bench_mopso",
                rounds(0.08 * s, n=13),
                group="tuning",
                extra={"evaluations_per_s": 5000 / (0.08 * s)},
            ),
        ],
        when=f"{when}T00:00:00+00:00",
    )


def history_with(tmp_path: Path, *docs: dict) -> Path:
    folder = tmp_path / "results"
    for d in docs:
        results.save_run(results.curate(d), folder)
    return folder


def current_rows(doc: dict) -> pl.DataFrame:
    return history.run_frame(history.run_rows(results.curate(doc)))


# --------------------------------------------------------------------------- saving, loading


def test_curate_drops_round_data_and_keeps_the_fastest_rounds():
    times = list(np.linspace(0.2, 0.1, 100))
    run = results.curate(document([bench("b", times)]), load_average=(1.0, 2.0, 3.0))
    entry = run["benchmarks"][0]
    assert "data" not in entry["stats"]
    assert entry["fastest"] == sorted(times)[: results.FASTEST_KEPT]
    assert entry["stats"]["min"] == min(times)
    assert run["wpsim"]["machine"] == MACHINE
    assert run["wpsim"]["load_average"] == [1.0, 2.0, 3.0]
    assert run["wpsim"]["slowdown"] is None


def test_curate_rejects_what_is_not_a_benchmark_document():
    with pytest.raises(ValueError, match="no 'benchmarks' field"):
        results.curate({"machine_info": {}, "commit_info": {}, "datetime": "x"})
    with pytest.raises(ValueError, match="holds no benchmark"):
        results.curate(document([]))


def test_machine_key_from_hardware_or_name(monkeypatch):
    monkeypatch.delenv(results.MACHINE_ENV, raising=False)
    assert results.machine_key(document([])["machine_info"]) == MACHINE
    # a CPU with AVX-512 gets a folder of its own: the same brand string without it is another
    # CPU generation, and numba compiles the kernels for it differently
    info = document([])["machine_info"]
    info["cpu"]["flags"] = ["sse2", "avx2", "avx512f", "avx512bw"]
    assert results.machine_key(info) == "box-test-cpu-avx512-2cpu-py3.11"
    info["cpu"]["flags"] = ["sse2", "avx2"]
    assert results.machine_key(info) == MACHINE
    assert results.machine_key({}, "CI runner #1") == "ci-runner-1"
    monkeypatch.setenv(results.MACHINE_ENV, "Lab desktop")
    assert results.machine_key(document([])["machine_info"]) == "lab-desktop"
    with pytest.raises(ValueError, match="must not be empty"):
        results.machine_key({}, "  ")


def test_saved_runs_are_numbered_per_machine_and_never_overwritten(tmp_path):
    folder = history_with(
        tmp_path,
        suite(when="2025-01-01"),
        document([bench("b", rounds(0.1))], when="2025-01-02T10:20:30+00:00", dirty=True),
    )
    names = sorted(p.name for p in (folder / MACHINE).iterdir())
    assert names == [
        "0001_01234567_20250101_000000.json",
        "0002_01234567_20250102_102030_uncommitted-changes.json",
    ]
    text = (folder / MACHINE / names[0]).read_text()
    assert '"data"' not in text
    assert len(text) < 8000  # four benchmarks: small enough to commit


def test_load_history_one_row_per_benchmark_per_run(tmp_path):
    folder = history_with(tmp_path, suite(when="2025-01-01"), suite(1.05, when="2025-01-02"))
    df = history.load_history(folder)
    assert df.height == 8
    for col in ("commit", "date", "machine", "group", "name", "min", "median", "speedup"):
        assert col in df.columns
    for col in ("robot_steps_per_s", "evaluations_per_s", "items_per_s", "robot_steps"):
        assert df.schema[col] == pl.Float64
    assert df.schema["date"] == pl.Datetime("us", "UTC")
    assert df["run"].unique().sort().to_list() == [1, 2]
    assert set(df["machine"].to_list()) == {MACHINE}
    row = df.filter((pl.col("run") == 2) & (pl.col("name") == "bench_simulator[16384]")).row(
        0, named=True
    )
    assert row["min"] == pytest.approx(0.525)
    assert row["throughput_key"] == "robot_steps_per_s"
    assert row["throughput"] == pytest.approx(43_581_440 / 0.525)
    assert row["speedup"] == 90.0
    tiny = df.filter(pl.col("name") == "bench_tiny")
    assert tiny["throughput_key"].to_list() == ["items_per_s"] * 2
    assert df.filter(pl.col("name") == "bench_mopso")["group"].to_list() == ["tuning"] * 2


def test_load_history_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="no benchmark history folder"):
        history.load_history(tmp_path / "nowhere")
    bad = tmp_path / "results" / MACHINE / "0001_x.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"0001_x\.json"):
        history.load_history(tmp_path / "results")
    (tmp_path / "empty").mkdir()
    assert history.load_history(tmp_path / "empty").height == 0


# --------------------------------------------------------------------------- the gate


def test_two_runs_of_an_unchanged_tree_pass(tmp_path):
    folder = history_with(tmp_path, suite())
    # The same tree again: times within a few percent either way.
    for jitter in (0.97, 1.0, 1.04):
        comparison = gate.compare(history.load_history(folder), current_rows(suite(jitter)))
        assert comparison.passed, comparison.format()
        assert {c.status for c in comparison.checks} >= {"ok"}
    # A faster tree passes too, and says so.
    comparison = gate.compare(history.load_history(folder), current_rows(suite(0.7)))
    assert comparison.passed
    assert "faster" in {c.status for c in comparison.checks}


def test_a_30_percent_slowdown_fails(tmp_path):
    folder = history_with(tmp_path, suite())
    comparison = gate.compare(history.load_history(folder), current_rows(suite(1.3, 1.3)))
    assert not comparison.passed
    flagged = {(c.fullname.split("::")[-1], c.quantity) for c in comparison.regressions}
    assert flagged == {
        ("bench_simulator[16384]", "min"),
        ("bench_simulator[16384]", "speedup"),
        ("bench_scalar_reference", "min"),
        ("bench_mopso", "min"),
        ("median of 3 (whole run)", "min"),  # the run as a whole is slower
    }
    for c in comparison.regressions:
        assert c.change == pytest.approx(0.3)
        assert c.threshold == pytest.approx(0.10)  # the floor: the rounds spread 1 %
    text = comparison.format()
    assert "FAIL: 5 of" in text
    assert "REGRESSION" in text


def test_short_benchmarks_and_the_reference_ratio_are_not_gated(tmp_path):
    folder = history_with(tmp_path, suite())
    comparison = gate.compare(history.load_history(folder), current_rows(suite(3.0)))
    tiny = [c for c in comparison.checks if c.fullname.endswith("bench_tiny")]
    assert [c.status for c in tiny] == ["not gated"]
    assert "< 20 ms" in tiny[0].reason
    ref = [c for c in comparison.checks if c.fullname.endswith("bench_scalar_reference")]
    assert [c.quantity for c in ref] == ["min"]  # its speedup is 1 by definition


def test_a_same_run_ratio_separates_a_slow_machine_from_slow_code(tmp_path):
    folder = history_with(tmp_path, suite())
    past = history.load_history(folder)
    # The whole machine 30 % slower: times fail, the speedup ratio holds.
    busy = gate.compare(past, current_rows(suite(1.3, 1.0)))
    sim = {c.quantity: c.status for c in busy.checks if "16384" in c.fullname}
    assert sim == {"min": "regression", "speedup": "ok"}
    # The batched code 30 % slower on a machine that is faster overall: the ratio catches it.
    code = gate.compare(past, current_rows(suite(1.0, 1.3)))
    sim = {c.quantity: c.status for c in code.checks if "16384" in c.fullname}
    assert sim == {"min": "ok", "speedup": "regression"}


def test_noise_raises_the_threshold(tmp_path):
    # Within-run noise: the median round 40 % above the fastest -> a 30 % change is inside it.
    noisy = document([bench("b", rounds(0.1, spread=0.8))])
    folder = history_with(tmp_path, noisy)
    slower = document([bench("b", rounds(0.13, spread=0.8))])
    (check,) = gate.compare(history.load_history(folder), current_rows(slower)).checks
    assert check.status == "ok"
    assert check.threshold == pytest.approx(0.4)
    # Between-run noise: earlier minima 0.10, 0.135, 0.12 s -> 35 % between runs.
    folder = history_with(
        tmp_path / "h",
        *(
            document([bench("b", rounds(t))], when=f"2025-01-0{i + 1}T00:00:00+00:00")
            for i, t in enumerate((0.10, 0.135, 0.12))
        ),
    )
    past = history.load_history(folder)
    (check,) = gate.compare(past, current_rows(document([bench("b", rounds(0.15))]))).checks
    assert check.baseline == pytest.approx(0.12)
    assert check.noise == pytest.approx(0.35)
    assert check.status == "ok"  # +25 % < 35 %
    (check,) = gate.compare(past, current_rows(document([bench("b", rounds(0.17))]))).checks
    assert check.status == "regression"  # +42 % > 35 %


def noisy_run(factors: np.ndarray, when: str = "2025-01-01") -> dict:
    """20 benchmarks in two groups (0.1 … 1 s), each time multiplied by its factor."""
    benches = []
    for i, f in enumerate(factors):
        group = "simulator scaling" if i < 10 else "end-to-end scaling"
        benches.append(bench(f"bench_{i}", rounds((0.1 + 0.05 * i) * f), group=group))
    return document(benches, when=f"{when}T00:00:00+00:00")


def test_a_noisy_machine_widens_the_thresholds_but_a_shift_still_fails(tmp_path):
    """Run-to-run noise of 15 % per benchmark (a shared machine): no single benchmark fails on
    it, but a 30 % slowdown of a group, or of everything, does; a 30 % slowdown of one benchmark
    alone is within that noise and passes (the limit of one baseline on a noisy machine)."""
    folder = history_with(tmp_path, noisy_run(np.ones(20)))
    past = history.load_history(folder)
    noise = np.exp(np.random.default_rng(7).normal(0.0, 0.15, 20))
    unchanged = gate.compare(past, current_rows(noisy_run(noise)))
    assert unchanged.passed, unchanged.format()
    assert unchanged.sigma["min"] == pytest.approx(0.15, rel=0.5)
    assert all(c.threshold > 0.3 for c in unchanged.checks if c.reason != "group median")

    everything = gate.compare(past, current_rows(noisy_run(1.3 * noise)))
    failed = {c.fullname for c in everything.regressions}
    assert {"median of 10", "median of 20 (whole run)"} <= failed

    group = noise * np.where(np.arange(20) < 10, 1.3, 1.0)
    one_group = gate.compare(past, current_rows(noisy_run(group)))
    medians = {c.group: c.status for c in one_group.checks if c.reason == "group median"}
    assert medians["simulator scaling"] == "regression"
    assert medians["end-to-end scaling"] == "ok"

    single = noise * np.where(np.arange(20) == 3, 1.3, 1.0)
    assert gate.compare(past, current_rows(noisy_run(single))).passed


def test_the_baseline_is_the_latest_run_with_the_benchmark(tmp_path):
    first = suite(when="2025-01-01")
    partial = document(
        [bench("bench_mopso", rounds(0.5), group="tuning")], when="2025-01-02T00:00:00+00:00"
    )
    folder = history_with(tmp_path, first, partial)
    comparison = gate.compare(history.load_history(folder), current_rows(suite(when="2025-01-03")))
    runs = {c.fullname.split("::")[-1]: c.baseline_run for c in comparison.checks}
    assert runs["bench_mopso"] == 2
    assert runs["bench_simulator[16384]"] == 1
    assert comparison.baseline_runs == (1, 2)


def test_another_machine_is_no_baseline(tmp_path, monkeypatch):
    monkeypatch.setenv(results.MACHINE_ENV, "other")
    folder = history_with(tmp_path, suite())
    monkeypatch.delenv(results.MACHINE_ENV)
    with pytest.raises(ValueError, match=f"no saved run of machine {MACHINE}.*other"):
        gate.compare(history.load_history(folder), current_rows(suite()))


def test_runs_are_only_compared_on_the_same_clock(tmp_path):
    wall = suite()
    cpu = suite()
    for b in cpu["benchmarks"]:
        b["options"]["timer"] = "process_time"
    folder = history_with(tmp_path, wall)
    comparison = gate.compare(history.load_history(folder), current_rows(cpu))
    assert {c.status for c in comparison.checks} == {"new"}
    assert "no earlier run timed with process_time" in comparison.checks[0].reason
    # A run on the slowed CPU clock is compared with CPU-time runs.
    folder = history_with(tmp_path / "cpu", cpu)
    for b in cpu["benchmarks"]:
        b["options"]["timer"] = "slowed_cpu_clock"
    comparison = gate.compare(history.load_history(folder), current_rows(cpu))
    assert comparison.passed
    assert "ok" in {c.status for c in comparison.checks}


def test_gate_rejects_nonsense():
    with pytest.raises(ValueError, match="floor"):
        gate.Gate(floor=0)
    with pytest.raises(ValueError, match="min_rounds"):
        gate.Gate(min_rounds=0)


# --------------------------------------------------------------------------- the slowed clock


def test_slowed_clock_runs_fast_by_the_factor(monkeypatch):
    monkeypatch.setenv(clocks.SLOWDOWN_ENV, "1.3")
    clocks.slowdown.cache_clear()
    try:
        ratio = clocks.slowed_clock() / time.perf_counter()
        assert ratio == pytest.approx(1.3, rel=1e-6)
        ratio = clocks.slowed_cpu_clock() / time.process_time()
        assert ratio == pytest.approx(1.3, rel=1e-3)  # CPU time moves on between the calls
        monkeypatch.setenv(clocks.SLOWDOWN_ENV, "fast")
        clocks.slowdown.cache_clear()
        with pytest.raises(ValueError, match="WPSIM_BENCH_SLOWDOWN must be a number >= 1"):
            clocks.slowed_clock()
    finally:
        clocks.slowdown.cache_clear()


def test_a_slowed_run_is_never_saved(tmp_path, monkeypatch):
    monkeypatch.setenv(clocks.SLOWDOWN_ENV, "1.3")
    clocks.slowdown.cache_clear()
    try:
        run = results.curate(document([bench("b", rounds(0.1), timer="slowed_clock")]))
    finally:
        clocks.slowdown.cache_clear()
    assert run["wpsim"]["slowdown"] == 1.3
    with pytest.raises(ValueError, match="refusing to save"):
        results.save_run(run, tmp_path)


# --------------------------------------------------------------------------- the command line


def test_record_prints_throughput_saves_and_gates(tmp_path, capsys):
    results = tmp_path / "results"
    raw = tmp_path / "raw.json"
    raw.write_text(json.dumps(suite()))
    assert main(["record", str(raw), f"--results={results}"]) == 0
    out = capsys.readouterr().out
    assert "robot_steps/s" in out
    assert "evaluations/s" in out
    assert "90x" in out
    assert "Groups with no benchmark yet: logging, ingest and aggregation" in out
    assert "Saved" in out
    raw.write_text(json.dumps(suite(1.02)))
    assert main(["record", str(raw), f"--results={results}", "--compare"]) == 0
    assert "PASS" in capsys.readouterr().out
    raw.write_text(json.dumps(suite(1.3, 1.3)))
    assert main(["record", str(raw), f"--results={results}", "--compare"]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out
    assert "Not saved: the run failed the gate" in out
    assert len(list((results / MACHINE).iterdir())) == 2
    # Against run 0001 explicitly, and the compare command on saved runs.
    raw.write_text(json.dumps(suite(1.0)))
    assert main(["record", str(raw), f"--results={results}", "--compare=1", "--no-save"]) == 0
    assert main(["compare", f"--results={results}"]) == 0
    assert "Run 0002" in capsys.readouterr().out


def test_a_rerun_keeps_the_lower_minimum(tmp_path):
    first = results.curate(suite())
    again = results.curate(
        document(
            [
                bench("bench_simulator[16384]", rounds(0.45), extra={"speedup": 100.0}),
                bench("bench_mopso", rounds(0.2), group="tuning"),
            ]
        )
    )
    merged = results.merge_rerun(first, again)
    by_name = {b["name"]: b for b in merged["benchmarks"]}
    assert [b["name"] for b in merged["benchmarks"]] == [b["name"] for b in first["benchmarks"]]
    assert by_name["bench_simulator[16384]"]["stats"]["min"] == pytest.approx(0.45)
    assert by_name["bench_simulator[16384]"]["extra_info"]["speedup"] == 100.0
    assert by_name["bench_mopso"]["stats"]["min"] == pytest.approx(0.08)  # the first was faster
    assert by_name["bench_mopso"]["rerun"] is True
    assert "rerun" not in by_name["bench_tiny"]
    assert merged["wpsim"]["rerun"] == sorted(b["fullname"] for b in again["benchmarks"])


def test_record_flags_regressions_for_a_confirming_rerun(tmp_path, capsys):
    results = tmp_path / "results"
    raw, rerun, flagged = tmp_path / "raw.json", tmp_path / "rerun.json", tmp_path / "flagged"
    raw.write_text(json.dumps(suite()))
    assert main(["record", str(raw), f"--results={results}"]) == 0
    # A burst of load slowed two benchmarks in the first pass, not in the second.
    slow = suite()
    for b in slow["benchmarks"]:
        if b["name"] in ("bench_mopso", "bench_scalar_reference"):
            b["stats"] = bench(b["name"], rounds(1.5 * b["stats"]["min"]))["stats"]
    raw.write_text(json.dumps(slow))
    args = ["record", str(raw), f"--results={results}", "--compare"]
    assert main([*args, f"--flagged={flagged}"]) == 1
    assert "Not saved yet: 2 benchmark(s) regressed" in capsys.readouterr().out
    names = flagged.read_text().split()
    assert [n.split("::")[-1] for n in names] == ["bench_mopso", "bench_scalar_reference"]
    again = [b for b in suite(1.02)["benchmarks"] if b["fullname"] in names]
    rerun.write_text(json.dumps(document(again)))
    assert main([*args, f"--merge={rerun}"]) == 0
    out = capsys.readouterr().out
    assert "Run again, keeping the lower minimum: 2 benchmark(s)" in out
    assert "PASS" in out
    assert len(list((results / MACHINE).iterdir())) == 2
    # A real slowdown shows in the second pass too.
    raw.write_text(json.dumps(suite(1.3)))
    assert main([*args, f"--flagged={flagged}"]) == 1
    rerun.write_text(json.dumps(suite(1.31)))
    assert main([*args, f"--merge={rerun}"]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_record_without_a_baseline_saves_the_first_run(tmp_path, capsys):
    raw = tmp_path / "raw.json"
    raw.write_text(json.dumps(suite()))
    assert main(["record", str(raw), f"--results={tmp_path}/r", "--compare"]) == 0
    assert "NO BASELINE" in capsys.readouterr().out
    assert len(list((tmp_path / "r" / MACHINE).iterdir())) == 1


def test_record_mistakes_are_one_line_errors(tmp_path, capsys):
    raw = tmp_path / "raw.json"
    raw.write_text(json.dumps(suite()))
    assert main(["record", str(raw), f"--results={tmp_path}/r", "--compare=7"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "no saved run of machine" in err
    assert main(["record", str(tmp_path / "missing.json")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_real_pytest_benchmark_run(tmp_path):
    """pytest-benchmark's own --benchmark-json output goes through record, and the slowed clock
    inflates its timings by the factor. (Whether the gate then fails depends on the machine's
    noise, which a busy machine can push past 30 % for a 25 ms sleep; the gate itself is tested
    on synthetic runs above.)"""
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "bench_sleep.py").write_text(
        textwrap.dedent(
            """
            import time

            def test_sleep(benchmark):
                benchmark.group = "simulator"
                benchmark.pedantic(time.sleep, args=(0.025,), rounds=3, iterations=1)
                benchmark.extra_info["sleeps_per_s"] = 1 / benchmark.stats.stats.min
            """
        )
    )
    results = tmp_path / "results"
    env = {k: v for k, v in os.environ.items() if k != clocks.SLOWDOWN_ENV}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "bench_sleep.py"]
    mins = {}
    for label, extra, extra_env in (
        ("plain", [], {}),
        (
            "slowed",
            ["--benchmark-timer=bench.track.clocks.slowed_clock"],
            {clocks.SLOWDOWN_ENV: "1.3"},
        ),
    ):
        raw = tmp_path / f"{label}.json"
        subprocess.run(
            [*argv, f"--benchmark-json={raw}", *extra],
            cwd=tmp_path,
            env=env | extra_env,
            check=True,
            capture_output=True,
        )
        mins[label] = json.loads(raw.read_text())["benchmarks"][0]["stats"]["min"]
        proc = subprocess.run(
            [sys.executable, "-m", "bench.track", "record", str(raw), f"--results={results}"],
            cwd=tmp_path,
            env=env | extra_env,
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "sleeps/s" in proc.stdout
        if label == "slowed":
            assert "Not saved: timed with a slowed clock" in proc.stdout
    assert mins["plain"] >= 0.025
    assert mins["slowed"] >= 1.3 * 0.025
    df = history.load_history(results)
    assert df.height == 1  # the slowed run was not saved
    assert df["sleeps_per_s"][0] == pytest.approx(1 / mins["plain"])


# --------------------------------------------------------------------------- fits and plots


def test_fit_linear_recovers_a_cost_model():
    n = np.array([1, 4, 16, 64, 256, 1024, 4096], dtype=float)
    steps = np.array([2660, 1000, 2660, 500, 2660, 4000, 2660], dtype=float)
    t = 2e-3 + 50e-6 * steps + 30e-9 * n * steps
    fit = fits.fit_linear(t, {"loop_steps": steps, "robot_steps": n * steps})
    assert fit.intercept == pytest.approx(2e-3, rel=1e-9)
    assert fit.coefficients == pytest.approx((50e-6, 30e-9), rel=1e-9)
    assert fit.max_abs_residual < 1e-9
    with pytest.raises(ValueError, match="cannot fit"):
        fits.fit_linear(t[:3], {"a": steps[:3], "b": n[:3]})
    with pytest.raises(ValueError, match="> 0 s"):
        fits.fit_linear(-t, {"a": steps})


def scaling_doc(when: str = "2025-01-01") -> dict:
    """A run of scaling benchmarks with a known cost: 50 µs per step, 25 ns per robot-step up to
    N = 4096 and 35 ns above (a cache boundary), 300 B per robot."""
    benches = []
    steps = 2660
    for n in (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536, 131072):
        per = 25e-9 if n <= 4096 else 35e-9
        t = steps * (50e-6 + per * n)
        extra = {
            "sweep": "batch",
            "n_robots": n,
            "loop_steps": steps,
            "robot_steps": n * steps,
            "ns_per_robot_step": t / (n * steps) * 1e9,
            "peak_bytes": 16_000 + 300 * n,
            "peak_bytes_per_robot": (16_000 + 300 * n) / n,
            "memory_method": "tracemalloc",
            "robot_steps_per_s": n * steps / t,
        }
        benches.append(
            bench(f"bench_simulator_batch[{n}]", rounds(t), group="simulator scaling", extra=extra)
        )
        e2e = dict(extra, ns_per_robot_step=1.2 * extra["ns_per_robot_step"])
        benches.append(
            bench(
                f"bench_end_to_end_batch[{n}]",
                rounds(1.2 * t),
                group="end-to-end scaling",
                extra=e2e,
            )
        )
    for leg, s in ((125, 787), (500, 2660), (2000, 10157), (4000, 20157)):
        n = 4096
        t = s * (50e-6 + 25e-9 * n)
        extra = {
            "sweep": "length",
            "n_robots": n,
            "leg_mm": leg,
            "loop_steps": s,
            "robot_steps": n * s,
            "ns_per_robot_step": t / (n * s) * 1e9,
        }
        benches.append(
            bench(
                f"bench_simulator_length[{leg}]", rounds(t), group="simulator scaling", extra=extra
            )
        )
    return document(benches, when=f"{when}T00:00:00+00:00")


def test_scaling_fits_find_the_per_step_overhead_and_the_cache_boundary(tmp_path):
    folder = history_with(tmp_path, scaling_doc())
    found = fits.scaling_fits(history.load_history(folder))
    two = found["simulator vs N, two regimes"]
    assert two.coefficients == pytest.approx((25e-9, 35e-9), rel=1e-6)
    assert two.intercept == pytest.approx(2660 * 50e-6, rel=1e-6)
    assert "split after N = 4096" in two.note
    assert two.max_abs_residual < 1e-6
    # One line through both regimes does not fit: the residuals show the boundary.
    line = found["simulator vs N"]
    assert line.max_abs_residual > 0.05
    assert "fixed cost per step" in line.note
    # The marginal cost is flat at 25 ns up to the boundary and 35 ns past it (plus the jump
    # of the first points beyond, whose every robot-step got dearer).
    marginal = dict(fits.marginal_costs(line))
    assert marginal["1→1024"] == pytest.approx(25e-9, rel=1e-6)
    assert marginal["1024→4096"] == pytest.approx(25e-9, rel=1e-6)
    assert marginal["65536→131072"] == pytest.approx(35e-9, rel=1e-6)
    assert marginal["4096→16384"] > 35e-9
    length = found["simulator vs length"]
    assert length.coefficients[0] == pytest.approx(50e-6 + 25e-9 * 4096, rel=1e-6)
    assert length.intercept == pytest.approx(0.0, abs=1e-9)
    assert "end-to-end vs N" in found
    memory = found["simulator peak memory vs N"]
    assert memory.unit == "B"
    assert memory.coefficients[0] == pytest.approx(300, rel=1e-9)
    assert memory.intercept == pytest.approx(16_000, rel=1e-9)
    text = fits.format_fits(found)
    assert "peak = 0.016 MB + 300 B per robot" in text
    assert "25 ns per robot-step (small N), 35 ns per robot-step (large N)" in text
    assert "residuals" in text
    assert "marginal cost per robot-step" in text


def test_plots_draw_on_the_axes_they_are_given(tmp_path):
    folder = history_with(
        tmp_path, suite(when="2025-01-01"), suite(1.1, when="2025-01-02"), scaling_doc("2025-01-03")
    )
    df = history.load_history(folder)
    ax = Figure().subplots()
    plots.plot_history(ax, df, group="simulator")
    assert len(ax.lines) == 3  # three benchmarks
    assert len(ax.lines[0].get_xdata()) == 2  # over two runs
    assert ax.get_yscale() == "log"
    ax = Figure().subplots()
    found = fits.scaling_fits(df)
    plots.plot_scaling(ax, df, fit=found["simulator vs N"])
    assert len(ax.lines) == 2
    assert len(ax.lines[0].get_xdata()) == 10
    ax = Figure().subplots()
    plots.plot_scaling(ax, df, sweep="length", y="min")
    assert len(ax.lines[0].get_xdata()) == 4
    with pytest.raises(ValueError, match="no benchmark of group 'logging'"):
        plots.plot_history(Figure().subplots(), df, group="logging")
    with pytest.raises(ValueError, match="sweep must be"):
        plots.plot_scaling(Figure().subplots(), df, sweep="width")


def test_write_performance_page(tmp_path):
    folder = history_with(
        tmp_path,
        suite(when="2025-01-01"),
        scaling_doc("2025-01-02"),
        suite(1.02, when="2025-01-03"),
    )
    written = page.write_performance_page(tmp_path / "out", results=folder)
    names = sorted(p.name for p in written.figures)
    assert names == [f"performance_{k}.{e}" for k in ("history", "scaling") for e in ("png", "svg")]
    assert all(p.stat().st_size > 1000 for p in written.figures)
    text = written.markdown.read_text()
    assert text == written.text
    assert text.startswith("# Performance")
    assert "](performance_history.svg)" in text
    assert "](performance_scaling.svg)" in text
    assert "0003" in text
    assert "PASS" in text
    assert "ns per robot-step" in text
    with pytest.raises(FileNotFoundError):
        page.write_performance_page(tmp_path / "out2", results=tmp_path / "nowhere")


#: The manifest's keys that the report reads (bench/track/page.py states the format).
MANIFEST_KEYS = {
    "format",
    "machine",
    "timer",
    "runs",
    "latest_run",
    "commit",
    "date",
    "summary",
    "figures",
    "tables",
    "commands",
}


def test_the_manifest_describes_the_page(tmp_path):
    folder = history_with(
        tmp_path,
        suite(when="2025-01-01"),
        scaling_doc("2025-01-02"),
        suite(1.02, when="2025-01-03"),
    )
    out = tmp_path / "out"
    written = page.write_performance_page(out, results=folder)
    data = json.loads((out / "performance.json").read_text(encoding="utf-8"))
    assert data == written.data
    assert set(data) >= MANIFEST_KEYS
    assert data["format"] == "wpsim-performance/1"
    assert data["machine"] == MACHINE
    assert data["timer"] == "perf_counter"
    assert (data["runs"], data["latest_run"]) == (3, 3)
    assert data["commit"] == "0123456"
    assert data["date"] == "2025-01-03T00:00:00Z"
    assert dt.datetime.fromisoformat(data["date"]).tzinfo == dt.UTC
    assert data["commands"]["record"] == "nox -s bench"
    assert data["commands"]["page"] == "python -m bench.track page"
    assert "\n" not in data["summary"]
    assert "3 run(s)" in data["summary"]
    assert [f["stem"] for f in data["figures"]] == ["performance_history", "performance_scaling"]
    for fig in data["figures"]:
        assert fig["files"] == [f"{fig['stem']}.png", f"{fig['stem']}.svg"]
        assert all((out / name).is_file() for name in fig["files"])
        assert fig["title"]
        assert fig["caption"]
    texts = {t["title"]: t["text"] for t in data["tables"]}
    assert len(texts) == 3
    assert all(text in written.text for text in texts.values())  # the page shows every table
    assert any("PASS" in text for text in texts.values())
    assert data["comparison"]["passed"] is True


def test_the_page_is_deterministic(tmp_path):
    folder = history_with(tmp_path, suite(when="2025-01-01"), scaling_doc("2025-01-02"))
    first = page.write_performance_page(tmp_path / "a", results=folder)
    page.write_performance_page(tmp_path / "b", results=folder)
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert {"performance.md", "performance.json"} <= set(files)
    assert len(first.figures) == 4
    for name in files:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_the_page_without_a_saved_run(tmp_path, monkeypatch):
    out = tmp_path / "out"
    stale = out / "performance_scaling.svg"
    stale.parent.mkdir()
    stale.write_text("<svg/>")  # from an earlier page
    (tmp_path / "empty").mkdir()
    written = page.write_performance_page(out, results=tmp_path / "empty")
    data = json.loads((out / "performance.json").read_text(encoding="utf-8"))
    assert set(data) >= MANIFEST_KEYS
    assert (data["figures"], data["tables"], data["runs"]) == ([], [], 0)
    assert data["machine"] is None
    assert data["latest_run"] is None
    assert "No saved benchmark run" in data["summary"]
    assert "nox -s bench" in data["summary"]
    assert not written.figures
    assert not stale.exists()
    # The default history folder may be missing altogether (a copy of the package alone).
    monkeypatch.setattr(page, "DEFAULT_RESULTS", tmp_path / "missing")
    assert page.write_performance_page(tmp_path / "out2").data["runs"] == 0


def test_page_command(tmp_path, capsys):
    folder = history_with(tmp_path, suite())
    out = tmp_path / "out"
    assert main(["page", f"--results={folder}", f"--out={out}"]) == 0
    assert "performance.json" in capsys.readouterr().out
    assert (out / "performance_history.png").is_file()
    assert main(["page", f"--results={tmp_path / 'nowhere'}", f"--out={out}"]) == 2
    assert "no benchmark history folder" in capsys.readouterr().err


# --------------------------------------------------------------------------- the bench session

PLAN = {"tmp_dir": Path("/scratch"), "results": "bench/results", "cwd": ROOT}


def test_plan_default_run():
    p = plan.plan_bench([], **PLAN)
    assert p.pytest_args == (
        "bench",
        "--benchmark-json=/scratch/benchmark.json",
        "--benchmark-enable",
        "--benchmark-only",
        "--benchmark-columns=min,median,rounds",
        "-Wignore:Not saving anything:pytest_benchmark.logger.PytestBenchmarkWarning",
        "--benchmark-timer=time.process_time",
    )
    assert (p.raw_json, p.user_json, p.record) == (Path("/scratch/benchmark.json"), False, True)
    assert (p.compare, p.no_save, p.machine, p.timer) == (None, False, None, "time.process_time")
    assert p.gate == gate.Gate()


def test_plan_uses_the_users_benchmark_json():
    """The user's own --benchmark-json is written (not overridden by the session's) and the
    run is recorded from it; the rerun writes its own file."""
    for args in (["--benchmark-json=out.json"], ["--benchmark-json", "out.json"]):
        p = plan.plan_bench([*args, "-k", "simulator", "--compare"], **PLAN)
        assert p.raw_json == ROOT / "out.json"
        assert p.user_json
        assert not any(a.startswith("--benchmark-json=/scratch") for a in p.pytest_args)
        assert p.pytest_args[0] == "bench"
        assert p.pytest_args[-3:] == (*args, "-k", "simulator")[-3:]
        assert p.user_args == (*args, "-k", "simulator")
        assert p.compare == "last"
        rerun = p.rerun_args(["bench/b.py::x"], Path("/scratch/rerun.json"))
        assert rerun[:2] == ("bench/b.py::x", "--benchmark-json=/scratch/rerun.json")
        assert "out.json" not in " ".join(rerun)
        assert "-k" not in rerun
    # From PYTEST_ADDOPTS too (pytest reads it before the command line).
    p = plan.plan_bench([], addopts=["--benchmark-json=env.json"], **PLAN)
    assert p.raw_json == ROOT / "env.json"
    assert not any(a.startswith("--benchmark-json") for a in p.pytest_args)


def test_plan_splits_the_sessions_options_from_pytests():
    args = [
        "--compare=0003",
        "-x",
        "--machine",
        "ci box",
        "--floor=15",
        "--min-seconds=0.05",
        "--min-rounds",
        "4",
        "--gate-verbose",
        "--no-save",
        "-k",
        "bench_scalar_reference or simulator",
        "--benchmark-min-rounds=7",
        "--benchmark-only",  # twice: harmless
        "--benchmark-columns=min,max",
    ]
    p = plan.plan_bench(args, **PLAN)
    assert p.user_args == (
        "-x",
        "-k",
        "bench_scalar_reference or simulator",
        "--benchmark-min-rounds=7",
        "--benchmark-only",
        "--benchmark-columns=min,max",
    )
    assert p.pytest_args[-len(p.user_args) :] == p.user_args  # later wins: the user's columns
    assert (p.compare, p.no_save, p.machine, p.verbose) == ("0003", True, "ci box", True)
    assert p.gate == gate.Gate(min_seconds=0.05, min_rounds=4, floor=0.15)
    rerun = p.rerun_args(["n"], Path("r.json"))
    assert "--benchmark-min-rounds=7" in rerun
    assert "-x" in rerun
    assert "-k" not in rerun
    assert "bench_scalar_reference or simulator" not in rerun


def test_plan_clocks(monkeypatch):
    assert plan.plan_bench(["--wall-time"], **PLAN).timer == "time.perf_counter"
    slowed = plan.plan_bench([], slowdown=True, **PLAN)
    assert slowed.timer == "bench.track.clocks.slowed_cpu_clock"
    wall = plan.plan_bench(["--wall-time"], slowdown=True, **PLAN)
    assert wall.timer == "bench.track.clocks.slowed_clock"
    own = plan.plan_bench(["--benchmark-timer", "time.perf_counter"], **PLAN)
    assert own.timer == "time.perf_counter"
    assert own.rerun_args([], Path("r"))[-2:] == ("--benchmark-timer", "time.perf_counter")
    # The user's PYTEST_ADDOPTS timer loses to the session's command line, so it is not used.
    env = plan.plan_bench([], addopts=["--benchmark-timer=time.time"], **PLAN)
    assert env.timer == "time.process_time"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--benchmark-disable"], "--benchmark-disable times nothing"),
        (["--benchmark-skip"], "--benchmark-skip skips every benchmark"),
        (["--wall-time", "--benchmark-timer=time.time"], "both choose the clock"),
        (["--benchmark-autosave", "--benchmark-storage=bench/results"], "curated runs only"),
        (["--benchmark-save=x", "--benchmark-storage=file://bench/results/m"], "curated runs"),
        (["--benchmark-json=bench/results/m/0009_x.json"], "curated runs only"),
        (["--machine"], "--machine needs a value"),
        (["--floor=ten"], "--floor must be a number"),
        (["--min-rounds=0"], "min_rounds must be >= 1"),
        (["--no-save=yes"], "--no-save takes no value"),
        (["--benchmark-min-rounds"], "--benchmark-min-rounds needs a value"),
    ],
)
def test_plan_refuses_what_cannot_work(args, message):
    with pytest.raises(plan.PlanError, match=re.escape(message)) as info:
        plan.plan_bench(args, **PLAN)
    assert "\n" not in str(info.value)


def test_plan_refusals_that_depend_on_the_environment():
    with pytest.raises(plan.PlanError, match="WPSIM_BENCH_SLOWDOWN"):
        plan.plan_bench(["--benchmark-timer=time.time"], slowdown=True, **PLAN)
    with pytest.raises(plan.PlanError, match="--benchmark-disable"):
        plan.plan_bench([], addopts=["--benchmark-disable"], **PLAN)
    # --benchmark-enable overrides --benchmark-disable; saving elsewhere is fine.
    plan.plan_bench(["--benchmark-disable", "--benchmark-enable"], **PLAN)
    p = plan.plan_bench(["--benchmark-autosave", "--benchmark-storage=/tmp/elsewhere"], **PLAN)
    assert "--benchmark-autosave" not in p.rerun_args([], Path("r"))


def test_plan_paths_replace_the_default_selection():
    p = plan.plan_bench(["bench/bench_sim.py::bench_scalar_reference", "-x"], **PLAN)
    assert "bench" not in p.pytest_args
    assert p.pytest_args[-2:] == ("bench/bench_sim.py::bench_scalar_reference", "-x")
    assert "bench/bench_sim.py::bench_scalar_reference" not in p.rerun_args([], Path("r"))
    # An option's value is not a path.
    for args in (["-k", "bench"], ["-kbench"], ["-m", "slow"], ["--benchmark-histogram=h"]):
        assert plan.plan_bench(args, **PLAN).pytest_args[0] == "bench", args


def test_plan_options_that_run_nothing_record_nothing():
    for args in (["--collect-only"], ["--co", "-q"], ["--fixtures"], ["--help"]):
        p = plan.plan_bench(args, **PLAN)
        assert not p.record
        assert "nothing is recorded" in p.note
        assert not any(a.startswith("--benchmark-json") for a in p.pytest_args)


def test_bench_run_errors_before_running_anything(tmp_path, capsys):
    """Misuse is a one-line error with exit status 2, and no pytest starts (a wrong python
    would fail if it did)."""
    base = ["run", f"--results={tmp_path}", f"--tmp={tmp_path / 'tmp'}", "--"]
    assert main([*base, "--benchmark-disable"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "bench.track run: error: --benchmark-disable" in err
    assert main(["run", f"--results={tmp_path}", "-k", "x"]) == 2
    assert "put the benchmark arguments after --" in capsys.readouterr().err
    with pytest.raises(ValueError, match="must be a number >= 1"):
        runner.run_bench([], results=tmp_path, env={"WPSIM_BENCH_SLOWDOWN": "fast"}, python="/no")


def test_nox_bench_with_the_users_benchmark_json(tmp_path):
    """`nox -s bench -- --benchmark-json=out.json -k ...`, end to end on one quick benchmark of
    bench/: pytest-benchmark writes the user's file, and the run is recorded from it."""
    out_json = tmp_path / "out.json"
    results = tmp_path / "results"
    env = {k: v for k, v in os.environ.items() if k not in (clocks.SLOWDOWN_ENV, "PYTEST_ADDOPTS")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.track",
            "run",
            f"--results={results}",
            f"--tmp={tmp_path / 'tmp'}",
            "--",
            f"--benchmark-json={out_json}",
            "-k",
            "bench_scalar_reference",
            "-p",
            "no:cacheprovider",
        ],
        cwd=ROOT,
        env=env | {"MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    raw = json.loads(out_json.read_text())
    assert [b["name"] for b in raw["benchmarks"]] == ["bench_scalar_reference"]
    assert "data" in raw["benchmarks"][0]["stats"]  # pytest-benchmark's full document
    assert raw["benchmarks"][0]["options"]["timer"] == "process_time"
    (saved,) = (results / results_key(raw)).iterdir()
    run = json.loads(saved.read_text())
    assert run["wpsim"]["pytest_args"] == [
        f"--benchmark-json={out_json}",
        "-k",
        "bench_scalar_reference",
        "-p",
        "no:cacheprovider",
    ]
    assert run["benchmarks"][0]["stats"]["min"] == raw["benchmarks"][0]["stats"]["min"]
    assert "Saved" in proc.stdout
    assert not (tmp_path / "tmp" / "benchmark.json").exists()


def results_key(raw: dict) -> str:
    return results.machine_key(raw["machine_info"])


# --------------------------------------------------------------------------- layering


def test_wpsim_does_not_import_the_tooling():
    """No module of the runtime package imports bench (statically, anywhere in its code), and
    importing every module of it loads no bench module."""
    import ast

    for path in sorted((ROOT / "wpsim").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            assert not any(n == "bench" or n.startswith("bench.") for n in names), path
    code = (
        "import importlib, pkgutil, sys, wpsim\n"
        "for m in pkgutil.walk_packages(wpsim.__path__, 'wpsim.'):\n"
        "    if not m.name.endswith('__main__'):\n"
        "        importlib.import_module(m.name)\n"
        "print(sorted(n for n in sys.modules if n == 'bench' or n.startswith('bench.')))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=os.environ | {"MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
        check=True,
    )
    assert proc.stdout.strip() == "[]"
