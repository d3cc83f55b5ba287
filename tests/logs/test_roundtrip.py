"""Logs round trip: what is written is read back bit for bit, by wpsim and by the spec's readers.

- a property test writes random traces (any float64 bit pattern, any lane subsets per step, tiny
  messages and chunks so that blocks straddle chunks) and reads back identical arrays;
- a simulated sweep's trace equals the simulator's in-memory trace, bit for bit, and the metrics
  recomputed from the logged trace equal the logged metrics;
- the file follows the MCAP specification (chunked, zstd, summary, indexes), and the official
  ``mcap`` reader with the ``protobuf`` decoder decodes every channel, including the Foxglove
  ones, from the schemas in the file.
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.logs.conftest import TRACE_FLOATS, run_info, write_hand_log
from tests.trace_reference import recompute_metrics
from wpsim import controllers, metrics, paths
from wpsim.logs import LOG_FORMAT, TRACE_SCHEMA, open_log
from wpsim.metrics import METRIC_COLUMNS, RunMetrics
from wpsim.sim import TRACE_FIELDS, simulate


def _metrics(n: int, steps: list[int]) -> RunMetrics:
    m = RunMetrics.empty(n)
    for name in METRIC_COLUMNS:
        arr = getattr(m, name)
        if arr.dtype == np.float64:
            arr[:] = np.arange(n) + 0.5
    m.steps[:] = steps
    m.arrived[:] = np.arange(n) % 2 == 0
    m.timed_out[:] = ~m.arrived
    m.time_to_goal[~m.arrived] = np.nan
    return m


@st.composite
def traces(draw: st.DrawFn) -> tuple[int, list[dict[str, np.ndarray]]]:
    lanes = draw(st.integers(1, 6))
    n_steps = draw(st.integers(1, 25))
    records = []
    for step in range(n_steps):
        mask = draw(hnp.arrays(np.bool_, lanes))
        robot = np.flatnonzero(mask).astype(np.int64)
        m = robot.size
        rec: dict[str, np.ndarray] = {"step": np.int64(step * 3), "robot": robot}
        for name in TRACE_FLOATS:
            bits = draw(hnp.arrays(np.uint64, m, elements=st.integers(0, 2**64 - 1)))
            rec[name] = bits.view(np.float64)
        rec["t"] = np.full(m, step * 3 * 0.01)
        rec["waypoint"] = draw(hnp.arrays(np.int64, m, elements=st.integers(0, 2**31 - 1)))
        records.append(rec)
    return lanes, records


@given(data=traces(), block_rows=st.integers(1, 40), chunk_size=st.sampled_from([256, 5000]))
def test_random_traces_round_trip_bit_for_bit(
    tmp_path_factory: pytest.TempPathFactory, data: tuple, block_rows: int, chunk_size: int
) -> None:
    lanes, records = data
    path = str(tmp_path_factory.mktemp("rt") / "rt.mcap")
    infos = [run_info(10 + j, 0, j, [[0, 0], [100, 0], [100, 50]]) for j in range(lanes)]
    steps = [len(records)] * lanes
    write_hand_log(
        path,
        [(infos, records, _metrics(lanes, steps), 0.01)],
        block_rows=block_rows,
        chunk_size=chunk_size,
    )
    log = open_log(path)
    assert log.complete
    assert log.n_complete == lanes
    got = log.trace().collect()
    assert got.schema == pl.Schema(TRACE_SCHEMA)
    want_run = np.concatenate([r["robot"] for r in records]) + 10
    want_step = np.concatenate([np.full(r["robot"].size, r["step"]) for r in records])
    order = np.lexsort((want_step, want_run))  # the reader gives each block's rows by run
    got = got.sort("run", "step")
    assert np.array_equal(got["run"].to_numpy(), want_run[order])
    assert np.array_equal(got["step"].to_numpy(), want_step[order])
    t = got["t"].to_numpy()
    assert np.array_equal(t.view(np.uint64), (want_step[order] * 0.01).view(np.uint64))
    for name in (*TRACE_FLOATS, "waypoint"):
        want = np.concatenate([r[name] for r in records])[order]
        have = got[name].to_numpy()
        if want.dtype == np.float64:
            assert np.array_equal(have.view(np.uint64), want.view(np.uint64)), name
        else:
            assert np.array_equal(have, want), name
    # projections decode only what is asked, with the same values
    sub = log.trace().select("run", "step", "cross_track", "t").collect().sort("run", "step")
    assert np.array_equal(
        sub["cross_track"].to_numpy().view(np.uint64), got["cross_track"].to_numpy().view(np.uint64)
    )


def test_runs_table_matches_what_was_logged(small_log: str, small_config) -> None:
    log = open_log(small_log)
    runs = log.runs
    specs = small_config.runs()
    assert runs["run"].to_list() == [r.run for r in specs]
    assert runs["complete"].all()
    assert runs["scenario"].to_list() == [r.scenario for r in specs]
    assert runs["controller"].to_list() == [r.controller for r in specs]
    assert runs["seed"].to_list() == [r.seed for r in specs]
    for row, spec in zip(runs.iter_rows(named=True), specs, strict=True):
        assert row["gains"] == list(spec.gains)
        assert np.array_equal(row["waypoints_x"], spec.polyline.waypoints[:, 0])
        assert np.array_equal(row["turn_angles"], spec.polyline.turn_angles)
        assert row["n_waypoints"] == spec.polyline.n_waypoints
        assert row["t_max"] == 15.0
        assert row["dt"] == 0.01
        assert row["v_ref"] == 40.0
    assert log.metadata["command_line"] == "test"
    assert 'scenarios = ["turn-90", "random"]' in log.metadata["config_toml"]
    for key in ("wpsim_version", "git_commit", "config_json", "robot_json"):
        assert log.metadata[key]


def test_simulated_trace_and_metrics_round_trip(small_log: str, small_config) -> None:
    """Each batch re-simulated in memory gives the logged trace and metrics, bit for bit."""
    log = open_log(small_log)
    trace = log.trace().collect().sort("run", "step")
    runs = log.runs
    for controller in runs["controller"].unique().to_list():
        ctrl = controllers.get(str(controller))
        specs = [s for s in small_config.runs() if s.controller == controller]
        res = simulate(
            [s.polyline for s in specs],
            ctrl,
            np.array([s.gains for s in specs]),
            settings=small_config.settings(0.01),
            trace=True,
        )
        ids = np.array([s.run for s in specs])
        mine = trace.filter(pl.col("run").is_in(ids.tolist()))
        ref = res.trace
        assert mine.height == ref.robot.size
        assert np.array_equal(mine["run"].to_numpy(), ids[ref.robot])
        assert np.array_equal(mine["step"].to_numpy(), ref.step)
        for name in (*TRACE_FIELDS, "waypoint"):
            a, b = mine[name].to_numpy(), ref.columns[name]
            if b.dtype == np.float64:
                assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), name
            else:
                assert np.array_equal(a, b), name
        logged = runs.filter(pl.col("run").is_in(ids.tolist())).sort("run")
        want = res.run.to_polars()
        for name in METRIC_COLUMNS:
            assert logged[name].to_list() == want[name].to_list(), name


def test_metrics_recomputed_from_the_trace_equal_the_logged_ones(small_log: str) -> None:
    """wpsim.metrics.from_trace and the trace reference's recompute_metrics on the logged
    trace give the logged metrics: exactly for counts and maxima; sums to 1e-12 relative (the
    simulator adds sample by sample, numpy and polars add pairwise, so the last bits may
    differ)."""
    log = open_log(small_log)
    trace = log.trace().collect().sort("run", "step")
    runs = log.runs.sort("run")
    by_run = trace.partition_by("run", as_dict=True)
    for row in runs.iter_rows(named=True):
        rows = by_run[(row["run"],)]
        assert rows.height == row["steps"] + 1
        got = metrics.from_trace(
            rows["cross_track"].to_numpy(),
            rows["v"].to_numpy(),
            rows["omega"].to_numpy(),
            v_ref=row["v_ref"],
        )
        assert got["max_cross_track"] == row["max_cross_track"]
        for name in (
            "mean_cross_track",
            "mean_velocity_error",
            "rms_cross_track",
            "angular_effort",
        ):
            assert got[name] == pytest.approx(row[name], rel=1e-12, abs=1e-12), name
    again = recompute_metrics(runs, log.trace())
    assert again["run"].to_list() == runs["run"].to_list()
    assert again["steps"].to_list() == runs["steps"].to_list()
    assert again["max_cross_track"].to_list() == runs["max_cross_track"].to_list()
    assert again["time_to_goal"].to_list() == runs["time_to_goal"].to_list()
    for name in ("mean_cross_track", "mean_velocity_error", "rms_cross_track", "angular_effort"):
        np.testing.assert_allclose(
            again[name].to_numpy(), runs[name].to_numpy(), rtol=1e-12, atol=1e-12, err_msg=name
        )


def test_file_follows_the_mcap_spec(small_log: str) -> None:
    from mcap.reader import make_reader

    with open(small_log, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        assert summary.chunk_indexes, "chunked"
        kinds = {ci.compression for ci in summary.chunk_indexes}
        assert kinds <= {"zstd", ""}, kinds  # "": a tiny chunk that zstd does not shrink
        big = max(summary.chunk_indexes, key=lambda ci: ci.uncompressed_size)
        assert big.compression == "zstd"
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes), "message indexes"
        topics = {ch.topic for ch in summary.channels.values()}
        assert {"/wpsim/run", "/wpsim/trace", "/wpsim/metrics", "/wpsim/legs"} <= topics
        assert "/foxglove/batch0/poses" in topics
        assert "/foxglove/batch0/paths" in topics
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "protobuf"
            assert ch.message_encoding == "protobuf"
        n = sum(1 for _ in reader.iter_messages(log_time_order=False))
        assert n == summary.statistics.message_count
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["wpsim", "wpsim.runs"]
        assert meta[0].metadata["log_format"] == str(LOG_FORMAT)
        assert meta[0].metadata["trace"] == "full"
    # the streaming (non-seeking) reader reads the same messages
    with open(small_log, "rb") as fh:
        from mcap.stream_reader import StreamReader

        kinds = [type(r).__name__ for r in StreamReader(fh, validate_crcs=True).records]
        assert kinds.count("Message") == n


def test_log_times_are_one_ordered_time_line(small_log: str) -> None:
    """Log times never decrease in file order, whatever the channel; each batch has its own
    stretch of the time line; a run's window is its start tick plus n·dt, listed in the runs
    table and the ``wpsim.runs`` metadata; its info precedes and its metrics follow it."""
    from mcap.reader import make_reader

    from wpsim.logs import protobuf as pb
    from wpsim.logs import schemas

    log = open_log(small_log)
    runs = log.runs
    assert (runs["log_end"] - runs["log_start"]).to_list() == [
        round(s * 0.01 * 1e9) for s in runs["steps"]
    ]
    start = dict(zip(runs["run"], runs["log_start"], strict=True))
    end = dict(zip(runs["run"], runs["log_end"], strict=True))
    with open(small_log, "rb") as fh:
        reader = make_reader(fh)
        last = 0
        for _schema, channel, msg in reader.iter_messages(log_time_order=False):
            assert msg.log_time >= last, channel.topic
            assert msg.publish_time == msg.log_time
            last = msg.log_time
            if channel.topic == "/wpsim/run":
                run = pb.decode(schemas.RUN_INFO, msg.data)["run"]
                assert msg.log_time <= start[run]
            elif channel.topic == "/wpsim/metrics":
                run = pb.decode(schemas.RUN_METRICS, msg.data)["run"]
                assert msg.log_time >= end[run]
        windows = {m.name: m.metadata for m in reader.iter_metadata()}["wpsim.runs"]
    assert len(windows) == runs.height
    for row in runs.iter_rows(named=True):
        assert windows[str(row["run"])].startswith(f"{row['log_start'] / 1e9:.6f} s to ")
    # batches follow each other on the time line
    by_batch = (
        runs.group_by("batch")
        .agg(pl.col("log_start").min().alias("t0"), pl.col("log_end").max().alias("t1"))
        .sort("batch")
    )
    assert (by_batch["t0"].to_numpy()[1:] > by_batch["t1"].to_numpy()[:-1]).all()


def test_official_protobuf_decoder_reads_every_channel(small_log: str) -> None:
    """The official protobuf classes, built from the schemas in the file, decode every message:
    the trace blocks' segment tables and columns (whose bytes wpsim's codec turns back into the
    trace), the legs, the runs and metrics, and the Foxglove topics."""
    pytest.importorskip("google.protobuf")
    mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder")
    from mcap.reader import make_reader

    from wpsim.logs import codec

    log = open_log(small_log)
    trace = log.trace().select("run", "step", "x", "waypoint").collect()
    all_legs = log.legs()
    legs = all_legs.table
    seen = set()
    rows = 0
    n_legs = 0
    with open(small_log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[mcap_protobuf.DecoderFactory()])
        for schema, channel, _msg, obj in reader.iter_decoded_messages(log_time_order=False):
            seen.add(schema.name)
            if schema.name == "wpsim.TraceBlock":
                seg_rows = np.array(obj.rows, dtype=np.int64)
                n = int(seg_rows.sum())
                part = trace.slice(rows, n)
                assert np.repeat(list(obj.run), seg_rows).tolist() == part["run"].to_list()
                cols = {c.name: c for c in obj.columns}
                assert cols["x"].encoding == "f64/delta2/bss"
                x = np.empty(n, np.uint64)
                codec.decode_f64(np.frombuffer(cols["x"].data, np.uint8), seg_rows, x)
                assert x.view(np.float64).tolist() == part["x"].to_list()
                rows += n
            elif schema.name == "wpsim.LegSummaries":
                part = legs.slice(n_legs, len(obj.run))
                assert list(obj.run) == part["run"].to_list()
                assert list(obj.sum_abs_cross_track) == part["sum_abs_cross_track"].to_list()
                # the bins as varint steps within each leg, the counts as varints
                steps = list(obj.hist_bin_step)
                assert sum(obj.hist_size) == len(steps) == len(obj.hist_count)
                bins, i = [], 0
                for n in obj.hist_size:
                    bins += np.cumsum(steps[i : i + n], dtype=np.int64).tolist()
                    i += n
                lo = int(part["hist_start"][0])
                assert bins == all_legs.hist_bin[lo : lo + len(bins)].tolist()
                assert list(obj.hist_count) == all_legs.hist_count[lo : lo + len(bins)].tolist()
                n_legs += len(obj.run)
            elif schema.name == "wpsim.RunInfo":
                row = log.runs.filter(pl.col("run") == obj.run).row(0, named=True)
                assert obj.scenario == row["scenario"]
                assert obj.controller == row["controller"]
                assert list(obj.waypoints_y) == row["waypoints_y"]
                assert obj.start_heading == row["start_heading"]
                assert obj.robot_model == "ideal"
            elif schema.name == "wpsim.RunMetrics":
                row = log.runs.filter(pl.col("run") == obj.run).row(0, named=True)
                assert obj.mean_cross_track == row["mean_cross_track"]
                assert obj.steps == row["steps"]
                assert obj.arrived == row["arrived"]
                assert obj.log_start == row["log_start"]
            elif schema.name == "foxglove.PosesInFrame":
                assert obj.frame_id == "world"
                assert len(obj.poses) > 0
                q = obj.poses[0].orientation
                assert math.isclose(q.z**2 + q.w**2, 1.0)
            elif schema.name == "foxglove.SceneUpdate":
                assert channel.topic.endswith("/paths")
                assert all(len(e.lines) == 1 and len(e.lines[0].points) >= 2 for e in obj.entities)
    assert rows == trace.height
    assert n_legs == legs.height
    assert seen == {
        "wpsim.RunInfo",
        "wpsim.TraceBlock",
        "wpsim.LegSummaries",
        "wpsim.RunMetrics",
        "foxglove.PosesInFrame",
        "foxglove.SceneUpdate",
    }


def test_foxglove_poses_follow_the_trace(small_log: str) -> None:
    """Each PosesInFrame holds, at its log time, the pose of every run in flight then: the
    trace's (x, y) in metres and its heading, at 10 Hz of simulation time."""
    pytest.importorskip("google.protobuf")
    mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder")
    from mcap.reader import make_reader

    log = open_log(small_log)
    first = log.runs.filter(pl.col("batch") == 0)
    trace = (
        log.trace()
        .filter(pl.col("run").is_in(first["run"].to_list()))
        .select("run", "step", "x", "y", "heading")
        .collect()
        .join(first.select("run", "log_start"), on="run")
        .with_columns((pl.col("log_start") + pl.col("step").cast(pl.Int64) * 10_000_000).alias("t"))
    )
    with open(small_log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[mcap_protobuf.DecoderFactory()])
        poses = [
            (msg.log_time, obj)
            for _s, ch, msg, obj in reader.iter_decoded_messages(
                topics=["/foxglove/batch0/poses"], log_time_order=True
            )
        ]
    assert [t for t, _ in poses[:3]] == [0, 100_000_000, 200_000_000]
    for t_ns, obj in poses[:20]:
        assert obj.timestamp.seconds * 10**9 + obj.timestamp.nanos == t_ns
        at = trace.filter(pl.col("t") == t_ns).sort("x", "y")
        assert len(obj.poses) == at.height
        got = sorted(
            (p.position.x, p.position.y, p.orientation.z, p.orientation.w) for p in obj.poses
        )
        want = sorted(
            (x * 0.001, y * 0.001, math.sin(h / 2), math.cos(h / 2))
            for x, y, h in at.select("x", "y", "heading").iter_rows()
        )
        for g, w in zip(got, want, strict=True):
            assert g[:2] == w[:2]
            assert math.isclose(g[2], w[2], abs_tol=1e-15)
            assert math.isclose(g[3], w[3], abs_tol=1e-15)


def test_descriptor_sets_load_in_protobuf() -> None:
    pytest.importorskip("google.protobuf")
    from google.protobuf import descriptor_pb2, descriptor_pool

    from wpsim.logs import foxglove, schemas

    for data, names in (
        (
            schemas.WPSIM_DESCRIPTOR_SET,
            ["wpsim.RunInfo", "wpsim.RunMetrics", "wpsim.TraceBlock", "wpsim.LegSummaries"],
        ),
        (foxglove.DESCRIPTOR_SETS["foxglove.PosesInFrame"], ["foxglove.PosesInFrame"]),
        (foxglove.DESCRIPTOR_SETS["foxglove.SceneUpdate"], ["foxglove.SceneUpdate"]),
    ):
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        for name in names:
            desc = pool.FindMessageTypeByName(name)
            assert desc.full_name == name
    pool_desc = pool.FindMessageTypeByName("foxglove.LinePrimitive")
    assert [f.name for f in pool_desc.fields] == [
        "type",
        "pose",
        "thickness",
        "scale_invariant",
        "points",
        "color",
        "colors",
        "indices",
    ]


def test_trace_schema_covers_the_simulator_fields() -> None:
    assert set(TRACE_SCHEMA) == {*TRACE_FIELDS, "run", "step", "waypoint"}


def test_same_sweep_gives_the_same_bytes(tmp_path, small_config) -> None:
    from wpsim.sweep import run_sweep

    cfg = type(small_config)(name="d", scenarios=("turn-45",), controllers=("new",), t_max=5.0)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    run_sweep(cfg, a, metadata={"command_line": "x"})
    run_sweep(cfg, b, metadata={"command_line": "x"})
    assert a.read_bytes() == b.read_bytes()


def test_random_scenario_is_the_cli_random_path(small_config) -> None:
    """Sweep polyline of seed k = `wpsim run --scenario random --seed k`'s."""
    for spec in small_config.runs():
        if spec.seed is None:
            continue
        (p,) = paths.random_polylines(1, np.random.default_rng(spec.seed), paths.SHARP)
        assert np.array_equal(p.waypoints, spec.polyline.waypoints)
        assert spec.polyline.name == f"random-seed{spec.seed}"


def test_a_reader_closed_early_or_on_its_own_thread_stops_cleanly(small_log: str) -> None:
    """A query that needs a few rows stops the read-ahead; a reader generator that the garbage
    collector finalises on one of the reader's own threads must not try to wait for itself."""
    import threading

    from wpsim.logs import reader

    log = open_log(small_log)
    assert log.trace().head(3).collect().height == 3
    mf, channel = log._mcap, log._trace_channel
    gen = reader._decoded_chunks(mf, reader._chunks_with(mf, {channel}), {channel})
    next(gen)
    errors: list[BaseException] = []

    def close() -> None:
        try:
            gen.close()
        except BaseException as exc:  # pragma: no cover - the failure being tested
            errors.append(exc)

    t = threading.Thread(target=close, name=f"{reader._THREAD_PREFIX}-test")
    t.start()
    t.join(10)
    assert not t.is_alive()
    assert errors == []
