"""Logging and ingest: the random sharp-turn sweep with every controller, logged to MCAP (log
format 2), read back into polars, aggregated from its per-leg summaries.

The workload is a real sweep (:func:`wpsim.sweep.run_sweep`): ``data/sweeps/random-sharp.toml``'s
polylines (seeds 0 … S−1) with every built-in controller at its default gains, full trace and
10 Hz Foxglove poses, the default zstd level. S is chosen so the sweep has at least
:data:`ROBOT_STEPS` robot-steps (10^7; env ``WPSIM_BENCH_LOG_ROBOT_STEPS`` overrides it). Under
``--benchmark-disable`` (the normal test run) every benchmark runs once, untimed, on a few
short runs.

Benchmarks, their ``extra_info`` and the targets of issue 14 (checked by the report, not by an
assert: speed depends on the machine and its load):

- ``test_sweep_with_logging``: ``robot_steps_per_s_wall`` (target ≥ 5·10^6), also by CPU time,
  and ``bytes_per_robot_step`` (target ≤ 20 with the full lossless trace), the same sweep's
  ``robot_steps_per_s_unlogged`` (no trace, no poses: what the simulation alone costs here) and
  ``logging_time_ratio``; ``trace_bytes_per_robot_step`` etc. split the file by channel.
- ``test_ingest_primary_columns``: the stored columns (run, step, pose, commands, waypoint)
  collected into polars, ``rows_per_s_wall`` (target ≥ 3·10^7); ``test_ingest_all_columns``:
  every column, the derived ones recomputed (the projection pushdown's other end).
- ``test_aggregate_from_legs``: :func:`wpsim.analysis.turn_table` from the legs of an open log
  (target: ≤ 1 s for the main job's 12 000 runs; ``seconds_per_1000_runs`` scales it) and the
  whole ``wpsim aggregate`` path (open, runs, legs, both tables) in ``load_seconds``.
- ``test_trace_encodings``: bytes per row of each primary column under each encoding (the table
  in :mod:`wpsim.logs.codec`); ``test_packed_codec_vs_protobuf``: the hand-written packed-column
  encoder against the protobuf package's classes; ``test_chunk_crc``: CRC-32 against zstd.
- ``test_sweep_share_of_simulator`` (issue 23): 4 000 random sharp-turn polylines with the new
  law, swept with ``--trace none --pose-rate 0``, ``--trace none`` (10 Hz poses) and the full
  trace, each sweep's robot-steps/s as a share of :func:`wpsim.sim.simulate`'s on the same runs,
  timed in each round just before the sweeps (``share_<mode>``; targets ≥ 0.5 with ``--trace
  none`` and ≥ 0.25 with the full trace, judged from the history, never asserted), and the
  microseconds per run outside the simulator (``us_per_run_outside_<mode>``). The simulator is
  also timed with the per-leg sums and |T| bins that a logged sweep's kernel computes
  (``legs_cost``: what they add; ``share_<mode>_of_legs``: the sweep against that, the share its
  log's work leaves).
- ``test_mcap_package_writer``, ``test_mcap_package_reader``: the ``mcap`` package's writer and
  reader against wpsim's on the same records, ``package_time_ratio`` (the package's time over
  wpsim's; :mod:`wpsim.logs.mcapio` keeps its own code where it is above ~1.1).

Each checks its result: every run complete in the file, one row per robot-step, every run in
the tables.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard

from wpsim import analysis, controllers
from wpsim.logs import open_log
from wpsim.logs.mcapio import read_chunk
from wpsim.sweep import SweepConfig, run_sweep

#: Robot-steps of the timed sweep.
ROBOT_STEPS = int(float(os.environ.get("WPSIM_BENCH_LOG_ROBOT_STEPS", "1e7")))
#: Mean robot-steps per run of this polyline distribution over every controller (measured:
#: 4.9·10^7 robot-steps for the main job's 12 000 runs); used only to choose S.
STEPS_PER_RUN = 4_100
#: The primary (stored) trace columns.
PRIMARY = ["run", "step", "x", "y", "heading", "v_cmd", "omega_cmd", "waypoint"]


def _config(robot_steps: int | None, *, logged: bool) -> SweepConfig:
    base = SweepConfig.from_toml("data/sweeps/random-sharp.toml")
    names = tuple(controllers.available())
    if robot_steps is None:  # untimed: a few short runs of every controller
        seeds, t_max = range(2), 20.0
    else:
        seeds, t_max = range(math.ceil(robot_steps / STEPS_PER_RUN / len(names))), None
    return dataclasses.replace(
        base,
        name="bench",
        seeds=seeds,
        controllers=names,
        gains=(),
        t_max=t_max,
        trace="full" if logged else "none",
        pose_rate=10.0 if logged else 0.0,
    )


@pytest.fixture(scope="module")
def size(request: pytest.FixtureRequest) -> int | None:
    # pytest-benchmark's own rule: --benchmark-enable overrides --benchmark-disable (in addopts)
    disabled = request.config.getoption(
        "benchmark_disable", default=False
    ) and not request.config.getoption("benchmark_enable", default=False)
    return None if disabled else ROBOT_STEPS


@pytest.fixture(scope="module")
def logged_sweep(tmp_path_factory: pytest.TempPathFactory, size: int | None) -> dict:
    """A logged sweep written once (untimed) for the read benchmarks."""
    out = tmp_path_factory.mktemp("bench-logs") / "sweep.mcap"
    result = run_sweep(_config(size, logged=True), out)
    if size is not None:
        assert result.robot_steps >= size
    return {"path": result.path, "result": result}


def _channel_bytes(path: str) -> dict[str, float]:
    """Compressed bytes of each kind of channel: each chunk's compressed size shared among its
    channels in proportion to their messages' bytes in it."""
    from wpsim.logs.mcapio import iter_messages

    log = open_log(path)
    mf = log._mcap
    names = {cid: ch.topic for cid, ch in mf.channels.items()}

    def kind(topic: str) -> str:
        if topic.endswith("/poses") or topic.endswith("/paths"):
            return "foxglove"
        return {"/wpsim/trace": "trace", "/wpsim/legs": "legs"}.get(topic, "runs_and_metrics")

    out: dict[str, float] = {}
    fd = os.open(mf.path, os.O_RDONLY)
    try:
        for c in mf.chunks:
            data = read_chunk(fd, mf.path, c)
            sizes: dict[str, int] = {}
            for ch, _t, start, end in iter_messages(data, mf.path, c):
                k = kind(names[ch])
                sizes[k] = sizes.get(k, 0) + end - start
            total = sum(sizes.values()) or 1
            for k, n in sizes.items():
                out[k] = out.get(k, 0.0) + c.compressed_size * n / total
    finally:
        os.close(fd)
    return out


def test_sweep_with_logging(benchmark, tmp_path: Path, size: int | None) -> None:
    benchmark.group = "logging"
    logged = _config(size, logged=True)
    unlogged = _config(size, logged=False)
    base = min(
        (run_sweep(unlogged, tmp_path / f"plain{i}.mcap") for i in range(1 if size is None else 2)),
        key=lambda r: r.seconds,
    )
    runs: list = []
    cpu: list[float] = []

    def sweep() -> None:
        out = tmp_path / f"logged{len(runs)}.mcap"
        c0 = time.process_time()
        runs.append(run_sweep(logged, out))
        cpu.append(time.process_time() - c0)
        if len(runs) > 1:
            os.remove(runs[-2].path)  # keep one file on disk at a time

    benchmark.pedantic(sweep, rounds=2 if size is not None else 1, iterations=1)
    result = min(runs, key=lambda r: r.seconds)
    assert result.robot_steps == base.robot_steps
    log = open_log(runs[-1].path)
    assert log.complete
    assert log.n_complete == result.runs
    assert log.metadata["trace"] == "full"
    seconds = benchmark.stats.stats.min if not benchmark.disabled else result.seconds
    info = benchmark.extra_info
    info["robot_steps"] = result.robot_steps
    info["runs"] = result.runs
    info["robot_steps_per_s"] = result.robot_steps / seconds
    info["robot_steps_per_s_wall"] = result.robot_steps / result.seconds
    info["robot_steps_per_s_cpu"] = result.robot_steps / min(cpu)
    info["cpu_ns_per_robot_step"] = min(cpu) / result.robot_steps * 1e9
    info["bytes_per_robot_step"] = result.bytes / result.robot_steps
    info["file_bytes"] = result.bytes
    for kind, n in _channel_bytes(runs[-1].path).items():
        info[f"{kind}_bytes_per_robot_step"] = n / result.robot_steps
    info["robot_steps_per_s_unlogged"] = base.robot_steps / base.seconds
    info["logging_time_ratio"] = result.seconds / base.seconds


def _timed(benchmark, fn, rounds: int) -> tuple[float, object]:
    walls: list[float] = []
    held: list[object] = []

    def run() -> None:
        held.clear()
        t0 = time.perf_counter()
        held.append(fn())
        walls.append(time.perf_counter() - t0)

    benchmark.pedantic(run, rounds=rounds if not benchmark.disabled else 1, iterations=1)
    return min(walls), held[0]


def test_ingest_primary_columns(benchmark, logged_sweep: dict) -> None:
    benchmark.group = "ingest and aggregation"
    log = open_log(str(logged_sweep["path"]))
    wall, df = _timed(benchmark, lambda: log.trace().select(PRIMARY).collect(), 3)
    rows = logged_sweep["result"].robot_steps
    assert df.height == rows  # type: ignore[attr-defined]
    assert df.columns == PRIMARY  # type: ignore[attr-defined]
    benchmark.extra_info["rows"] = rows
    benchmark.extra_info["rows_per_s_wall"] = rows / wall
    benchmark.extra_info["zstd_ceiling_rows_per_s"] = rows / _decompress_all(log)


def test_ingest_all_columns(benchmark, logged_sweep: dict) -> None:
    benchmark.group = "ingest and aggregation"
    log = open_log(str(logged_sweep["path"]))
    wall, df = _timed(benchmark, lambda: log.trace().collect(), 2)
    rows = logged_sweep["result"].robot_steps
    assert df.height == rows  # type: ignore[attr-defined]
    assert df.width == 17  # type: ignore[attr-defined]
    benchmark.extra_info["rows_per_s_wall"] = rows / wall


def test_aggregate_from_legs(benchmark, logged_sweep: dict) -> None:
    benchmark.group = "ingest and aggregation"
    path = str(logged_sweep["path"])
    log = open_log(path)
    legs = log.legs()
    wall, turns = _timed(benchmark, lambda: analysis.turn_table(log.runs, legs), 5)
    result = logged_sweep["result"]
    assert turns.height > 0  # type: ignore[attr-defined]
    assert (turns["n_samples"] > 0).all()  # type: ignore[index]
    t0 = time.perf_counter()
    src = analysis.load([path])
    tables = (analysis.turn_table(src.runs, src.legs), analysis.scenario_table(src.runs))
    load = time.perf_counter() - t0
    assert tables[1]["n_runs"].sum() == result.runs
    info = benchmark.extra_info
    info["runs"] = result.runs
    info["aggregation_seconds"] = wall
    info["seconds_per_1000_runs"] = wall / result.runs * 1000
    info["load_seconds"] = load
    info["load_seconds_per_1000_runs"] = load / result.runs * 1000
    info["legs"] = legs.table.height
    info["histogram_pairs"] = int(legs.hist_bin.size)


def _decompress_all(log: object) -> float:
    """Wall seconds to read and decompress every trace chunk of ``log`` on one thread per core,
    keeping every decompressed chunk until all are done: what any reader of these chunks pays."""
    from concurrent.futures import ThreadPoolExecutor

    from wpsim.logs.reader import _WORKERS, _chunks_with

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


def _hand_over(log_path: str) -> dict[str, np.ndarray]:
    """The rows of the largest trace block of a log, as the kernel handed them over (decoded)."""
    from wpsim.logs import schemas

    log = open_log(log_path)
    mf = log._mcap
    fd = os.open(mf.path, os.O_RDONLY)
    best: tuple[dict, dict] | None = None
    try:
        for chunk in mf.chunks:
            if chunk.channels and log._trace_channel not in chunk.channels:
                continue
            from wpsim.logs.mcapio import iter_messages

            data = read_chunk(fd, mf.path, chunk)
            for ch, _t, start, end in iter_messages(data, mf.path, chunk):
                if ch == log._trace_channel:
                    head, cols = schemas.decode_trace_block(data, start, end)
                    if best is None or head["rows"] > best[0]["rows"]:
                        best = (head, {k: v.copy() for k, v in cols.items()})
    finally:
        os.close(fd)
    assert best is not None
    head, cols = best
    cols["run"] = np.repeat(head["seg_run"], head["seg_rows"]).astype(np.int64)
    return cols


def test_trace_encodings(benchmark, logged_sweep: dict) -> None:
    """Bytes per row of each primary column after zstd level -1, rows by run then step (as
    the blocks store them), for: raw, byte-stream split, XOR / delta / second difference of the
    bit patterns within each run, each then split."""
    benchmark.group = "encodings"
    cols = _hand_over(str(logged_sweep["path"]))
    run = cols["run"]
    first = np.ones(run.size, bool)
    first[1:] = run[1:] != run[:-1]
    cctx = zstandard.ZstdCompressor(level=-1)

    def planes(u: np.ndarray) -> bytes:
        return np.ascontiguousarray(u.view(np.uint8).reshape(-1, 8).T).tobytes()

    def measure() -> dict[str, float]:
        out = {}
        for name in ("x", "y", "heading", "v_cmd", "omega_cmd"):
            u = cols[name].view(np.uint64)
            prev = np.concatenate([[np.uint64(0)], u[:-1]])
            prev[first] = 0
            d1 = u - prev
            prev_d = np.concatenate([[np.uint64(0)], d1[:-1]])
            prev_d[first] = 0
            for how, data in (
                ("raw", u.tobytes()),
                ("bss", planes(u)),
                ("xor", planes(u ^ prev)),
                ("delta", planes(d1)),
                ("delta2", planes(d1 - prev_d)),
            ):
                out[f"{name}_{how}"] = len(cctx.compress(data)) / u.size
        return out

    _wall, table = _timed(benchmark, measure, 1)
    benchmark.extra_info.update({k: round(v, 3) for k, v in table.items()})  # type: ignore[union-attr]
    if not benchmark.disabled:  # (a few short runs compress too little to compare)
        for name in ("x", "y", "heading"):
            assert table[f"{name}_delta2"] < table[f"{name}_raw"]  # type: ignore[index]


def test_packed_codec_vs_protobuf(benchmark) -> None:
    """Encoding one packed repeated double field of 65 536 values (a trace column's size): the
    hand-written encoder (the array's bytes behind a tag and a length) against the protobuf
    package's message class (LegSummaries.sum_abs_cross_track), same bytes."""
    from wpsim.logs import protobuf as pb
    from wpsim.logs import schemas

    benchmark.group = "encodings"
    values = np.random.default_rng(0).normal(size=1 << 16)
    cls = schemas.message_class("wpsim.LegSummaries")

    def official() -> bytes:
        msg = cls()
        msg.sum_abs_cross_track.extend(values)
        return msg.SerializeToString()

    def hand() -> bytes:
        return pb.field_packed(6, values)

    assert official() == hand()
    reps = 3 if benchmark.disabled else 30
    t0 = time.perf_counter()
    for _ in range(reps):
        official()
    t_official = (time.perf_counter() - t0) / reps
    wall, _ = _timed(benchmark, hand, 30)
    benchmark.extra_info["official_seconds"] = t_official
    benchmark.extra_info["hand_seconds"] = wall
    benchmark.extra_info["speedup"] = t_official / wall


def test_chunk_crc(benchmark, logged_sweep: dict) -> None:
    """CRC-32 of a chunk's records (zlib) against compressing them (the default zstd level)."""
    benchmark.group = "encodings"
    log = open_log(str(logged_sweep["path"]))
    mf = log._mcap
    big = max(mf.chunks, key=lambda c: c.uncompressed_size)
    fd = os.open(mf.path, os.O_RDONLY)
    try:
        records = read_chunk(fd, mf.path, big)
    finally:
        os.close(fd)
    from wpsim.logs.mcapio import ZSTD_LEVEL

    cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_checksum=True)
    t0 = time.perf_counter()
    cctx.compress(records)
    t_zstd = time.perf_counter() - t0
    wall, crc = _timed(benchmark, lambda: zlib.crc32(records), 10)
    assert crc == big.crc
    benchmark.extra_info["crc_mb_per_s"] = len(records) / wall / 1e6
    benchmark.extra_info["zstd_mb_per_s"] = len(records) / t_zstd / 1e6
    benchmark.extra_info["crc_to_zstd_time"] = wall / t_zstd


def _records(path: str) -> tuple[list, list, list[tuple[int, int, bytes]]]:
    """The schemas, channels and every message (channel id, log time, data) of a log, in file
    order (read with the official reader)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        messages = [
            (channel.id, message.log_time, bytes(message.data))
            for _schema, channel, message in reader.iter_messages(log_time_order=False)
        ]
    return list(summary.schemas.values()), list(summary.channels.values()), messages


def test_mcap_package_writer(benchmark, logged_sweep: dict, tmp_path: Path) -> None:
    """The same records (every message of the logged sweep) written by wpsim's McapWriter
    (its defaults: 8 MB chunks, zstd level -7 on two threads, writes on a third) and by the
    ``mcap`` package's ``mcap.writer.Writer`` (8 MB chunks, zstd at zstandard's default level
    3, which it does not let one change, on the calling thread): ``package_time_ratio`` is the
    package's wall time over wpsim's; both files are read back by the official reader."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    from wpsim.logs.mcapio import CHUNK_SIZE, McapWriter

    benchmark.group = "mcap package"
    schemas, channels, messages = _records(str(logged_sweep["path"]))
    size = sum(len(m[2]) for m in messages)

    def ours() -> str:
        out = str(tmp_path / "ours.mcap")
        with McapWriter(out) as w:
            ids = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in schemas}
            chans = {
                c.id: w.register_channel(
                    c.topic, c.message_encoding, ids[c.schema_id], dict(c.metadata)
                )
                for c in channels
            }
            for channel, t, data in messages:
                w.add_message(chans[channel], t, [data])
        return out

    def theirs() -> str:
        out = str(tmp_path / "theirs.mcap")
        with open(out, "wb") as f:
            w = Writer(f, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
            w.start(profile="", library="bench")
            for s in schemas:
                w.register_schema(s.name, s.encoding, s.data)
            for c in channels:
                w.register_channel(c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
            sequence: dict[int, int] = {}
            for channel, t, data in messages:
                seq = sequence[channel] = sequence.get(channel, -1) + 1
                w.add_message(channel, t, data, t, seq)
            w.finish()
        return out

    rounds = 3 if not benchmark.disabled else 1
    wall, path = _timed(benchmark, ours, rounds)
    theirs_wall = min(_wall_of(theirs) for _ in range(rounds))
    for f in (path, str(tmp_path / "theirs.mcap")):
        with open(f, "rb") as fh:  # type: ignore[arg-type]
            n = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=False))
        assert n == len(messages)
    info = benchmark.extra_info
    info["message_mb"] = size / 1e6
    info["wpsim_mb_per_s"] = size / wall / 1e6
    info["package_mb_per_s"] = size / theirs_wall / 1e6
    info["package_time_ratio"] = theirs_wall / wall


def test_mcap_package_reader(benchmark, logged_sweep: dict) -> None:
    """Every message's bytes of the logged sweep read by wpsim's reader (:mod:`wpsim.logs.
    mcapio`: summary, chunk by chunk, message offsets, on one thread) and by the ``mcap``
    package's ``make_reader(...).iter_messages()``: ``package_time_ratio`` is the package's
    wall time over wpsim's."""
    from mcap.reader import make_reader

    from wpsim.logs.mcapio import iter_messages, open_mcap

    benchmark.group = "mcap package"
    path = str(logged_sweep["path"])

    def ours() -> int:
        mf = open_mcap(path)
        fd = os.open(path, os.O_RDONLY)
        total = 0
        try:
            for chunk in mf.chunks:
                data = read_chunk(fd, path, chunk)
                for _ch, _t, start, end in iter_messages(data, path, chunk):
                    total += len(data[start:end])
        finally:
            os.close(fd)
        return total

    def theirs() -> int:
        with open(path, "rb") as f:
            return sum(
                len(bytes(m.data))
                for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)
            )

    rounds = 3 if not benchmark.disabled else 1
    wall, total = _timed(benchmark, ours, rounds)
    theirs_wall = min(_wall_of(theirs) for _ in range(rounds))
    assert total == theirs()
    info = benchmark.extra_info
    info["message_mb"] = total / 1e6  # type: ignore[operator]
    info["wpsim_mb_per_s"] = total / wall / 1e6  # type: ignore[operator]
    info["package_mb_per_s"] = total / theirs_wall / 1e6  # type: ignore[operator]
    info["package_time_ratio"] = theirs_wall / wall


def _wall_of(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


#: The sweeps of :func:`test_sweep_share_of_simulator`: (label, trace, pose rate in Hz).
SHARE_MODES = (("none_nopose", "none", 0.0), ("none", "none", 10.0), ("full", "full", 10.0))
#: Its polylines (issue 23's measurement: 4 000 random sharp-turn polylines, the new law).
SHARE_PATHS = 4000


def simulate_alone(cfg: SweepConfig, *, legs: bool = False) -> tuple[int, float, int]:
    """The sweep's runs through :func:`wpsim.sim.simulate` alone: its batches expanded as the
    sweep expands them (untimed), then simulated one after the other with no trace and no log
    (and, with ``legs``, the per-leg sums and |T| bins that every logged sweep has its kernel
    compute), on the simulator's default threads; (robot-steps, wall seconds, arrived)."""
    from wpsim.sim import simulate
    from wpsim.sweep.batch import expand
    from wpsim.sweep.plan import Plan

    plan = Plan(cfg)
    robot = cfg.robot
    ready = []
    for shard in plan.shards():
        batch = expand(cfg, plan, shard)
        paths = batch.paths.path_batch()
        ready.append((batch, paths, batch.start(paths)))
    steps = arrived = 0
    t0 = time.perf_counter()
    for batch, paths, start in ready:
        run = simulate(
            paths,
            controllers.get(batch.controller),
            batch.gains,
            robot=robot,
            settings=batch.settings,
            start=start,
            path_index=batch.path,
            robot_model=batch.model,
            noise_ids=batch.run,
            legs=legs,
        ).run
        steps += int((run.steps + 1).sum())
        arrived += int(run.arrived.sum())
    return steps, time.perf_counter() - t0, arrived


def test_sweep_share_of_simulator(benchmark, tmp_path: Path, size: int | None) -> None:
    benchmark.group = "logging"
    base = SweepConfig.from_toml("data/sweeps/random-sharp.toml")
    timed = size is not None
    cfg = dataclasses.replace(
        base,
        name="share",
        seeds=range(SHARE_PATHS if timed else 4),
        controllers=("new",),
        gains=tuple(g for g in base.gains if g[0] == "new"),  # the paper's point A
        t_max=None if timed else 8.0,
    )
    rounds = 2 if timed else 1
    info = benchmark.extra_info
    info["runs"] = cfg.n_runs
    info["load_before"] = os.getloadavg()[0]
    # Each round times the simulator alone (and, timed, with the per-leg sums a log needs: the
    # fastest any logged sweep can go here, so share_<mode>_of_legs is what the log's own work
    # leaves of it, and legs_cost what the per-leg sums add to the simulation; untimed, it would
    # compile a kernel specialisation that nothing else in the suite uses, ~6 s), then each
    # sweep: the reference and the sweeps are measured side by side in time, so the machine's
    # drift over the benchmark moves both. Each figure is the fastest of its rounds.
    alones: list[tuple[int, float, int]] = []
    legs_runs: list[tuple[int, float, int]] = []
    swept: dict[str, list] = {label: [] for label, _, _ in SHARE_MODES}
    modes = {
        label: dataclasses.replace(cfg, trace=trace, pose_rate=pose_rate)
        for label, trace, pose_rate in SHARE_MODES
    }
    for i in range(rounds):
        alones.append(simulate_alone(cfg))
        if timed:
            legs_runs.append(simulate_alone(cfg, legs=True))
        for label, mode in modes.items():
            swept[label].append(run_sweep(mode, tmp_path / f"{label}{i}.mcap"))
            if i:
                os.remove(swept[label][-2].path)
    alone = min(alones, key=lambda r: r[1])
    info["robot_steps"] = alone[0]
    info["robot_steps_per_s_simulate"] = alone[0] / alone[1]
    with_legs = None
    if legs_runs:
        with_legs = min(legs_runs, key=lambda r: r[1])
        assert (with_legs[0], with_legs[2]) == (alone[0], alone[2])
        info["robot_steps_per_s_simulate_legs"] = with_legs[0] / with_legs[1]
        info["legs_cost"] = with_legs[1] / alone[1] - 1.0
    last: list = []
    for label, mode in modes.items():
        results = swept[label]
        result = min(results, key=lambda r: r.seconds)
        # the result: the same runs, steps and arrivals as the simulator alone, a complete log
        assert (result.runs, result.robot_steps, result.arrived) == (
            cfg.n_runs,
            alone[0],
            alone[2],
        )
        assert open_log(results[-1].path).n_complete == cfg.n_runs
        rate = result.robot_steps / result.seconds
        info[f"robot_steps_per_s_{label}"] = rate
        info[f"share_{label}"] = rate / info["robot_steps_per_s_simulate"]
        if with_legs is not None:
            info[f"share_{label}_of_legs"] = rate / info["robot_steps_per_s_simulate_legs"]
        info[f"us_per_run_outside_{label}"] = (result.seconds - alone[1]) / cfg.n_runs * 1e6
        info[f"bytes_per_run_{label}"] = result.bytes / cfg.n_runs
        last = [mode, result]
    info["load_after"] = os.getloadavg()[0]
    # targets (issue 23), recorded for the gate and the performance page, never asserted
    info["target_met_none"] = info["share_none"] >= 0.5
    info["target_met_full"] = info["share_full"] >= 0.25

    def once() -> None:  # the benchmark's own round: the full-trace sweep
        run_sweep(last[0], tmp_path / "timed.mcap", overwrite_partial=True)
        os.remove(tmp_path / "timed.mcap")

    benchmark.pedantic(once, rounds=1, iterations=1)
