"""Logging and ingest: a sweep with full traces written to MCAP, read back into polars, aggregated.

The workload is a real sweep (:func:`wpsim.sweep.run_sweep`): random sharp-turn polylines
(``random-sharp.toml``'s distribution, seeds 0 … S−1), the new controller at the paper's gains,
one batch, every run to its goal, full trace and 10 Hz Foxglove poses logged, zstd level
:data:`ZSTD_LEVEL`. S is chosen so the sweep has at least :data:`ROBOT_STEPS` robot-steps
(10^7; env ``WPSIM_BENCH_LOG_ROBOT_STEPS`` overrides it). Under ``--benchmark-disable`` (the
normal test run) every benchmark runs once, untimed, on :data:`UNTIMED_ROBOT_STEPS`.

Benchmarks and their ``extra_info`` (throughputs end in ``_per_s``):

- ``test_sweep_with_logging``: ``robot_steps_per_s`` (end to end: simulation, encoding,
  compression, writing, rename; by the benchmark clock, CPU seconds of every thread unless
  ``--wall-time``) and ``robot_steps_per_s_wall`` (wall clock, the best round),
  ``mb_written_per_s`` (wall), ``bytes_per_robot_step``, and ``logging_time_ratio`` = wall time
  with logging / wall time of the same sweep without trace or poses
  (``robot_steps_per_s_unlogged``), both measured in this session.
- ``test_ingest_trace``: the whole trace table collected into polars, ``rows_per_s`` (by the
  benchmark clock: CPU seconds of all threads unless ``--wall-time``) and ``rows_per_s_wall``;
  beside it, measured in the same session, ``zstd_ceiling_rows_per_s``: the trace chunks read
  and decompressed on one thread per core into buffers that are kept, as a table held in memory
  needs, and nothing else (no MCAP record parsing, no protobuf, no polars) — the least work any
  reader of these zstd chunks does; ``ingest_to_ceiling`` = ingest wall time / ceiling time.
- ``test_aggregate``: :func:`wpsim.analysis.turn_table` and :func:`~wpsim.analysis.scenario_table`
  on the file (reading included), ``rows_per_s`` of trace rows aggregated.

Each checks its result: every run arrived and is complete in the file, the trace has one row
per robot-step, the aggregation counts every run.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import polars as pl
import pytest

from wpsim import analysis
from wpsim.logs import open_log
from wpsim.logs.mcapio import read_chunk
from wpsim.logs.reader import _WORKERS, _chunks_with
from wpsim.sweep import SweepConfig, run_sweep

#: Robot-steps of the timed sweep.
ROBOT_STEPS = int(float(os.environ.get("WPSIM_BENCH_LOG_ROBOT_STEPS", "1e7")))
#: Robot-steps of the untimed run (``--benchmark-disable``): 8 runs cut at t_max = 12 s.
UNTIMED_ROBOT_STEPS = 8 * 1201
#: Mean robot-steps per run of this polyline distribution and controller (measured: 3 800 to
#: 4 100 over seeds 0 … 2 700); used only to choose the number of seeds.
STEPS_PER_RUN = 3_700
#: zstd level of the logs (the sweep default).
ZSTD_LEVEL = SweepConfig().zstd_level


def _config(robot_steps: int, *, logged: bool) -> SweepConfig:
    untimed = robot_steps <= UNTIMED_ROBOT_STEPS
    seeds = 8 if untimed else math.ceil(robot_steps / STEPS_PER_RUN)
    return SweepConfig(
        name="bench",
        scenarios=("random",),
        seeds=tuple(range(seeds)),
        controllers=("new",),
        gains=(("new", ((1.51, 45.84),)),),
        batch_size=seeds,
        t_max=12.0 if untimed else None,
        trace=logged,
        pose_rate=10.0 if logged else 0.0,
        zstd_level=ZSTD_LEVEL,
    )


@pytest.fixture(scope="module")
def size(request: pytest.FixtureRequest) -> int:
    disabled = request.config.getoption("benchmark_disable", default=False)
    return UNTIMED_ROBOT_STEPS if disabled else ROBOT_STEPS


@pytest.fixture(scope="module")
def logged_sweep(tmp_path_factory: pytest.TempPathFactory, size: int) -> dict[str, object]:
    """A logged sweep written once (untimed) for the read benchmarks."""
    out = tmp_path_factory.mktemp("bench-logs") / "sweep.mcap"
    result = run_sweep(_config(size, logged=True), out)
    assert result.robot_steps >= size
    return {"path": result.path, "result": result}


def test_sweep_with_logging(benchmark, tmp_path: Path, size: int) -> None:
    benchmark.group = "logging"
    logged = _config(size, logged=True)
    unlogged = _config(size, logged=False)
    # the same sweep without trace or poses, for the ratio (best of 2, same session)
    base = min(
        (
            run_sweep(unlogged, tmp_path / f"plain{i}.mcap")
            for i in range(1 if benchmark.disabled else 2)
        ),
        key=lambda r: r.seconds,
    )
    runs = []

    def sweep() -> None:
        out = tmp_path / f"logged{len(runs)}.mcap"
        runs.append(run_sweep(logged, out))
        if len(runs) > 1:
            os.remove(runs[-2].path)  # keep one file on disk at a time

    benchmark.pedantic(sweep, rounds=2 if not benchmark.disabled else 1, iterations=1)
    result = min(runs, key=lambda r: r.seconds)
    assert result.robot_steps == base.robot_steps >= size
    assert result.runs == len(logged.seeds)
    if logged.t_max is None:
        assert result.arrived == result.runs
    log = open_log(runs[-1].path)
    assert log.complete
    assert log.n_complete == result.runs
    seconds = benchmark.stats.stats.min if not benchmark.disabled else result.seconds
    info = benchmark.extra_info
    info["robot_steps"] = result.robot_steps
    info["runs"] = result.runs
    info["zstd_level"] = ZSTD_LEVEL
    info["robot_steps_per_s"] = result.robot_steps / seconds
    info["robot_steps_per_s_wall"] = result.robot_steps / result.seconds
    info["mb_written_per_s"] = result.bytes / 1e6 / result.seconds
    info["bytes_per_robot_step"] = result.bytes / result.robot_steps
    info["file_bytes"] = result.bytes
    info["robot_steps_per_s_unlogged"] = base.robot_steps / base.seconds
    # both wall clock (the sweep's own timing), so the ratio does not mix clocks
    info["logging_time_ratio"] = result.seconds / base.seconds


def test_ingest_trace(benchmark, logged_sweep: dict[str, object]) -> None:
    benchmark.group = "ingest and aggregation"
    log = open_log(str(logged_sweep["path"]))
    holder: list[pl.DataFrame] = []

    def ingest() -> None:
        holder.clear()
        holder.append(log.trace().collect())

    walls: list[float] = []

    def timed_ingest() -> None:
        t0 = time.perf_counter()
        ingest()
        walls.append(time.perf_counter() - t0)

    benchmark.pedantic(timed_ingest, rounds=3 if not benchmark.disabled else 1, iterations=1)
    df = holder[0]
    result = logged_sweep["result"]
    assert df.height == result.robot_steps  # type: ignore[attr-defined]
    assert df.width == 17
    steps = log.runs["steps"].sum() + log.n_runs
    assert df.height == steps
    seconds = benchmark.stats.stats.min if not benchmark.disabled else _once(ingest)
    table_bytes = df.estimated_size()
    holder.clear()
    del df
    ceiling = min(_decompress_all(log) for _ in range(1 if benchmark.disabled else 3))
    rows = result.robot_steps  # type: ignore[attr-defined]
    info = benchmark.extra_info
    info["rows"] = rows
    info["rows_per_s"] = rows / seconds
    info["rows_per_s_wall"] = rows / min(walls)
    info["mb_decoded_per_s"] = table_bytes / 1e6 / min(walls)
    info["zstd_ceiling_rows_per_s"] = rows / ceiling
    info["ingest_to_ceiling"] = min(walls) / ceiling


def test_aggregate(benchmark, logged_sweep: dict[str, object]) -> None:
    benchmark.group = "ingest and aggregation"
    path = str(logged_sweep["path"])
    holder: list[tuple[pl.DataFrame, pl.DataFrame]] = []

    def aggregate() -> None:
        src = analysis.load([path])
        holder.clear()
        holder.append((analysis.turn_table(src.runs, src.trace), analysis.scenario_table(src.runs)))

    benchmark.pedantic(aggregate, rounds=3 if not benchmark.disabled else 1, iterations=1)
    turns, scen = holder[0]
    result = logged_sweep["result"]
    assert scen["n_runs"].sum() == result.runs  # type: ignore[attr-defined]
    if result.arrived == result.runs:  # type: ignore[attr-defined]  # each run: ≥ 1 turn bin
        assert turns["n_runs"].sum() >= result.runs  # type: ignore[attr-defined]
    assert turns.height > 0
    assert (turns["n_samples"] > 0).all()
    seconds = benchmark.stats.stats.min if not benchmark.disabled else _once(aggregate)
    benchmark.extra_info["aggregation_seconds"] = seconds
    benchmark.extra_info["rows_per_s"] = result.robot_steps / seconds  # type: ignore[attr-defined]


def _decompress_all(log: object) -> float:
    """Wall seconds to read and decompress every trace chunk of ``log`` on one thread per core
    (as many as the reader uses), keeping every decompressed chunk until all are done."""
    mf, channel = log._mcap, log._trace_channel  # type: ignore[attr-defined]
    chunks = _chunks_with(mf, {channel})
    fd = os.open(mf.path, os.O_RDONLY)
    try:
        t0 = time.perf_counter()
        with ThreadPoolExecutor(_WORKERS) as pool:
            kept = list(pool.map(lambda c: read_chunk(fd, mf.path, c), chunks))
        seconds = time.perf_counter() - t0
    finally:
        os.close(fd)
    assert sum(map(len, kept)) == sum(c.uncompressed_size for c in chunks)
    return seconds


def _once(fn: object) -> float:
    t0 = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - t0
