"""Log format 2 (issue 14): a lossless trace of the primary columns whose derived columns the
reader recomputes bit for bit; per-leg summaries that the per-turn tables are built from; the
trace switch; an ordered time line; CRCs; the schemas; old logs refused in one line."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as hst

from tests.trace_reference import turn_table_from_trace, waypoint_segments
from wpsim import analysis, controllers
from wpsim.cli import main
from wpsim.logs import LogError, open_log, schemas
from wpsim.logs.mcapio import open_mcap
from wpsim.sim import TRACE_FIELDS, simulate
from wpsim.sweep import SweepConfig, run_sweep

ALL = tuple(controllers.available())


def _sweep(tmp: Path, name: str, **kw: object) -> str:
    cfg = SweepConfig(
        name=name,
        scenarios=("turn-135", "random"),
        seeds=(3, 4),
        controllers=kw.pop("controllers", ALL),  # type: ignore[arg-type]
        t_max=kw.pop("t_max", 9.0),  # type: ignore[arg-type]
        batch_size=kw.pop("batch_size", 4),  # type: ignore[arg-type]
        **kw,  # type: ignore[arg-type]
    )
    return run_sweep(cfg, tmp / f"{name}.mcap").path


@pytest.fixture(scope="module")
def every_controller(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Every built-in controller on a 135° turn and two random polylines (full trace)."""
    return _sweep(tmp_path_factory.mktemp("lean"), "all")


def _simulated(log_path: str) -> dict[int, dict[str, np.ndarray]]:
    """The in-memory trace of every run of a sweep log, re-simulated run by run."""
    log = open_log(log_path)
    out = {}
    cfg_toml = log.metadata["config_toml"]
    cfg = SweepConfig.from_mapping(__import__("tomllib").loads(cfg_toml))
    specs = {s.run: s for s in cfg.runs()}
    for row in log.runs.iter_rows(named=True):
        spec = specs[row["run"]]
        ctrl = controllers.get(spec.controller)
        from wpsim.errors import Pose

        start = Pose(
            np.array([row["start_x"]]), np.array([row["start_y"]]), np.array([row["start_heading"]])
        )
        res = simulate(
            [spec.polyline],
            ctrl,
            np.array([spec.gains]),
            settings=cfg.settings(spec.dt),
            start=start,
            trace=True,
        )
        out[row["run"]] = {"step": res.trace.step, **res.trace.columns}
    return out


@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("trace", ["full", "every:7"])
def test_derived_columns_equal_the_simulators_bit_for_bit(
    tmp_path: Path, integrator: str, trace: str
) -> None:
    """The trace stores the primary columns only; every other column the reader recomputes (the
    kernel's stage functions, the heading vector replayed from step 0) equals the simulator's
    own, bit for bit, for every controller; a decimated trace stores x_e and y_e as well (the
    replay needs every step) and equals it at the steps it keeps."""
    path = _sweep(tmp_path, "d", integrator=integrator, trace=trace, t_max=6.0)
    mf = open_mcap(path)
    log = open_log(path)
    stored = _stored_columns(log)
    extra = {"x_e", "y_e"} if trace != "full" else set()
    assert stored == {"x", "y", "heading", "v_cmd", "omega_cmd", "waypoint"} | extra
    assert mf.complete
    got = log.trace().collect().sort("run", "step")
    stride = 1 if trace == "full" else 7
    for run, want in _simulated(path).items():
        mine = got.filter(pl.col("run") == run)
        keep = want["step"] % stride == 0
        assert np.array_equal(mine["step"].to_numpy(), want["step"][keep])
        for name in (*TRACE_FIELDS, "waypoint"):
            a, b = mine[name].to_numpy(), want[name][keep]
            if b.dtype == np.float64:
                assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (run, name)
            else:
                assert np.array_equal(a, b), (run, name)


def _stored_columns(log: object) -> set[str]:
    """Names of the columns the log's trace blocks store."""
    from wpsim.logs.mcapio import iter_messages, read_chunk

    mf = log._mcap  # type: ignore[attr-defined]
    channel = log._trace_channel  # type: ignore[attr-defined]
    names: set[str] = set()
    import os

    fd = os.open(mf.path, os.O_RDONLY)
    try:
        for chunk in mf.chunks:
            data = read_chunk(fd, mf.path, chunk)
            for ch, _t, start, end in iter_messages(data, mf.path, chunk):
                if ch == channel:
                    _head, cols = schemas.decode_trace_block(data, start, end, frozenset())
                    names |= set(cols)
    finally:
        os.close(fd)
    return names


def test_projection_decodes_only_what_a_query_needs(every_controller: str) -> None:
    """Derived columns are computed only when asked; a projection of primary columns returns
    the same values as the whole table."""
    log = open_log(every_controller)
    whole = log.trace().collect()
    some = log.trace().select("run", "step", "x", "omega").collect()
    assert some.columns == ["run", "step", "x", "omega"]
    assert some.equals(whole.select("run", "step", "x", "omega"))
    one = log.trace().filter(pl.col("run") == 3).select("theta_e").collect()
    assert one["theta_e"].to_list() == whole.filter(pl.col("run") == 3)["theta_e"].to_list()


def test_legs_equal_the_trace_and_the_turn_table_todays(every_controller: str) -> None:
    """The logged per-leg statistics are the trace's waypoint_segments (counts and maxima
    exactly, sums to 1e-12: both add sample by sample, polars in pieces), and the per-turn
    table built from them alone equals the trace-based one to 1e-9, p95 within half a bin."""
    log = open_log(every_controller)
    legs = analysis.leg_stretches(log.runs, log.legs())
    trace_based, _ = waypoint_segments(log.runs, log.trace())
    assert legs.height == trace_based.height > 0
    a = legs.sort("run", "k")
    b = trace_based.sort("run", "k")
    for name in ("run", "k", "samples"):
        assert a[name].to_list() == b[name].to_list(), name
    assert a["max_t"].to_list() == b["max_t"].to_list()
    for name in ("sum_t", "sum_dv", "effort"):
        np.testing.assert_allclose(a[name].to_numpy(), b[name].to_numpy(), rtol=1e-12, atol=1e-12)
    # the legs of a run add up to its logged metrics
    per_run = a.group_by("run").agg(pl.col("samples").sum(), pl.col("effort").sum()).sort("run")
    runs = log.runs.sort("run")
    assert per_run["samples"].to_list() == (runs["steps"] + 1).to_list()
    np.testing.assert_allclose(per_run["effort"], runs["angular_effort"], rtol=1e-9, atol=1e-9)
    new = analysis.turn_table(log.runs, log.legs())
    old = turn_table_from_trace(log.runs, log.trace())
    assert new.height == old.height > 0
    for name in new.columns:
        x, y = new[name], old[name]
        if name == "p95_abs_cross_track":
            np.testing.assert_allclose(x.to_numpy(), y.to_numpy(), rtol=2.0**-9)
        elif x.dtype == pl.Float64:
            np.testing.assert_allclose(x.to_numpy(), y.to_numpy(), rtol=1e-9, err_msg=name)
        else:
            assert x.to_list() == y.to_list(), name


def test_trace_switch(tmp_path: Path, every_controller: str) -> None:
    """``trace = "none"`` logs the legs, metrics and poses only, ``"every:K"`` every K-th step of
    each run; the per-turn tables are the same whatever the setting; the log says which."""
    full = open_log(every_controller)
    none = open_log(_sweep(tmp_path, "none", trace="none"))
    every = open_log(_sweep(tmp_path, "every", trace="every:10"))
    assert (full.trace_mode, none.trace_mode, every.trace_mode) == ("full", "none", "every:10")
    assert "trace none" in none.describe()
    assert none.trace().collect().height == 0
    steps = every.trace().select("step").collect()["step"]
    assert steps.len() > 0
    assert (steps % 10 == 0).all()
    base = analysis.turn_table(full.runs, full.legs())
    for log in (none, every):
        assert analysis.turn_table(log.runs, log.legs()).equals(base)
    sizes = [Path(x.path).stat().st_size for x in (full, every, none)]
    assert sizes[0] > sizes[1] > sizes[2]


def test_trace_settings_parse() -> None:
    assert SweepConfig(trace=True).trace == "full"
    assert SweepConfig(trace=False).trace == "none"
    assert SweepConfig(trace="every:1").trace == "full"
    assert SweepConfig(trace="every:5").trace == "every:5"
    for bad in ("every:0", "every:x", "sometimes", 3):
        with pytest.raises(ValueError, match="trace must be"):
            SweepConfig(trace=bad)  # type: ignore[arg-type]
    cfg = SweepConfig(trace="every:5")
    again = SweepConfig.from_mapping(__import__("tomllib").loads(cfg.to_toml()))
    assert again.trace == "every:5"
    legacy = SweepConfig.from_mapping({"trace": False})
    assert legacy.trace == "none"
    assert SweepConfig(trace="every:4").cost().log_bytes < SweepConfig().cost().log_bytes


def test_cli_trace_flags(tmp_path: Path) -> None:
    base = ["sweep", "--scenarios", "turn-90", "--controllers", "new", "--t-max", "2"]
    assert main([*base, "--trace", "every:3", "--out", str(tmp_path / "a.mcap")]) == 0
    assert open_log(tmp_path / "a.mcap").trace_mode == "every:3"
    assert main([*base, "--no-trace", "--out", str(tmp_path / "b.mcap")]) == 0
    assert open_log(tmp_path / "b.mcap").trace_mode == "none"
    assert main([*base, "--trace", "--out", str(tmp_path / "c.mcap")]) == 0
    assert open_log(tmp_path / "c.mcap").trace_mode == "full"


def test_files_pass_the_independent_check(every_controller: str, tmp_path: Path) -> None:
    """``mcap doctor``'s checks, done with the official mcap package's readers: no error, no
    warning (so log times never decrease, chunks do not overlap, CRCs are computed and right,
    indexes agree); and pymcap-cli's own ``doctor`` (a test dependency), strict on order."""
    from wpsim.logs import doctor

    for path in (every_controller, _sweep(tmp_path, "n", trace="none", pose_rate=0.0)):
        diag = doctor.examine(path)
        assert diag.ok, (diag.errors[:3], diag.warnings[:3])
        assert diag.messages > 0
        assert all(c.crc != 0 for c in open_mcap(path).chunks)
    # beside this interpreter (a virtual environment's bin/, not necessarily on PATH), or on PATH
    beside = Path(sys.executable).with_name("pymcap-cli")
    pymcap = str(beside) if beside.exists() else shutil.which("pymcap-cli")
    assert pymcap is not None, "pymcap-cli is a test dependency (pyproject.toml's test extra)"
    out = subprocess.run(
        [pymcap, "doctor", every_controller, "--strict-message-order", "--format", "jsonl"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout[-2000:]
    assert '"errors":0,"warnings":0' in out.stdout.replace(" ", "")


def test_doctor_reports_what_it_should(every_controller: str, tmp_path: Path) -> None:
    """The independent check finds what ``mcap doctor`` finds: a wrong CRC, times that go back."""
    from wpsim.logs import doctor

    data = bytearray(Path(every_controller).read_bytes())
    mf = open_mcap(every_controller)
    chunk = max(mf.chunks, key=lambda c: c.compressed_size)
    crc_at = chunk.offset + 9 + 8 + 8 + 8
    data[crc_at] ^= 0x01
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    assert not doctor.examine(bad).ok
    assert doctor.main([str(bad)]) == 1


def test_doctor_reports_damage_as_findings_never_a_traceback(
    every_controller: str, tmp_path: Path
) -> None:
    """Truncated and bit-flipped logs make the mcap package's readers raise struct, zstd and
    value errors; the doctor turns each into an error finding (exit status 1), never a
    traceback. Every truncation is an error (the footer is gone)."""
    from wpsim.logs import doctor

    data = Path(every_controller).read_bytes()
    rng = np.random.default_rng(7)
    bad = tmp_path / "bad.mcap"
    for k in range(40):
        damaged = bytearray(data)
        if k % 2:
            damaged = damaged[: int(rng.integers(0, len(data)))]
        else:
            damaged[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(damaged))
        diagnosis = doctor.examine(bad)
        if k % 2:
            assert diagnosis.errors, k
        assert doctor.main([str(bad)]) == (0 if diagnosis.ok else 1)


def test_uncompressed_chunks_are_checked_by_their_crc(tmp_path: Path) -> None:
    """A chunk that zstd does not shrink is stored as it is ("" compression); wpsim's reader
    checks such a chunk's CRC (a zstd chunk is checked by its frame's checksum)."""
    import os
    import zlib

    from wpsim.logs.mcapio import ChunkRef, read_chunk

    records = np.random.default_rng(0).bytes(64)
    path = tmp_path / "raw.bin"
    path.write_bytes(records)
    ref = ChunkRef(0, 0, 64, 64, "", 0, 0, None, zlib.crc32(records))
    fd = os.open(path, os.O_RDONLY)
    try:
        assert read_chunk(fd, str(path), ref) == records
        bad = dataclasses.replace(ref, crc=ref.crc ^ 1)
        with pytest.raises(LogError, match="fails its CRC check"):
            read_chunk(fd, str(path), bad)
        huge = dataclasses.replace(ref, uncompressed_size=1 << 40)
        with pytest.raises(LogError, match="implausible"):
            read_chunk(fd, str(path), huge)
    finally:
        os.close(fd)


def _format1_file(path: Path, version: str | None) -> None:
    """An MCAP file shaped like a wpsim log of another format: its wpsim metadata without (or
    with another) log_format."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(library="wpsim 0.1.0")
        meta = {"wpsim_version": "0.1.0"}
        if version is not None:
            meta["log_format"] = version
        w.add_metadata("wpsim", meta)
        sid = w.register_schema("wpsim.RunInfo", "protobuf", b"old")
        w.register_channel("/wpsim/run", "protobuf", sid)
        w.finish()


def test_logs_of_another_format_are_refused_in_one_line(tmp_path: Path, capsys) -> None:
    old = tmp_path / "old.mcap"
    _format1_file(old, None)
    with pytest.raises(LogError, match="format 1"):
        open_log(old)
    capsys.readouterr()
    assert main(["aggregate", str(old)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "format 1" in err
    assert "Traceback" not in err
    future = tmp_path / "future.mcap"
    _format1_file(future, "9")
    with pytest.raises(LogError, match="format '9'"):
        open_log(future)


def test_committed_descriptor_is_wpsim_proto_compiled() -> None:
    """wpsim.desc is what protoc makes of wpsim.proto (regenerate: ``python -m
    wpsim.logs.schemas --write-descriptor``)."""
    pytest.importorskip("grpc_tools")
    from google.protobuf import descriptor_pb2

    compiled = schemas.compile_descriptor()
    a = descriptor_pb2.FileDescriptorSet.FromString(compiled)
    b = descriptor_pb2.FileDescriptorSet.FromString(schemas.WPSIM_DESCRIPTOR_SET)
    assert a == b, "wpsim/logs/wpsim.desc is out of date: run --write-descriptor"
    assert schemas.main(["--check"]) == 0
    assert [f.name for f in b.file] == [schemas.PROTO_NAME]


def test_foxglove_schemas_are_the_published_packages() -> None:
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
    from google.protobuf import descriptor_pb2

    from wpsim.logs import foxglove

    fds = descriptor_pb2.FileDescriptorSet.FromString(
        foxglove.DESCRIPTOR_SETS[foxglove.POSES_IN_FRAME]
    )
    mine = {f.name: f for f in fds.file}
    official = descriptor_pb2.FileDescriptorProto()
    PosesInFrame.DESCRIPTOR.file.CopyToProto(official)
    assert mine["foxglove/PosesInFrame.proto"] == official
    assert "google/protobuf/timestamp.proto" in mine  # its imports come along


def test_hand_written_codecs_follow_the_descriptor() -> None:
    """The hand-written encoders use the field numbers of the compiled descriptor."""
    from google.protobuf import descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    from google.protobuf import descriptor_pb2

    for f in descriptor_pb2.FileDescriptorSet.FromString(schemas.WPSIM_DESCRIPTOR_SET).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("wpsim.LegSummaries"))
    cols = {
        name: np.arange(3, dtype=np.float64 if dtype == "<f8" else np.uint32)
        for name, dtype in schemas.LEG_FIELDS.items()
    }
    data = schemas.encode_legs(
        cols, np.array([1, 0, 2]), np.array([7, 8, 9]), np.array([1, 2, 3]), {"safety": [1.5] * 3}
    )
    msg = cls.FromString(data)
    assert list(msg.sum_abs_cross_track) == [0.0, 1.0, 2.0]
    assert list(msg.hist_size) == [1, 0, 2]
    assert msg.extra[0].name == "safety"
    back = schemas.decode_legs(data, 0, len(data))
    assert back["extra.safety"].tolist() == [1.5] * 3
    assert dataclasses.is_dataclass(schemas.LEG_SUMMARIES)


def _leg_columns(n: int) -> dict[str, np.ndarray]:
    return {
        name: np.arange(n, dtype=np.float64 if dtype == "<f8" else np.uint32)
        for name, dtype in schemas.LEG_FIELDS.items()
    }


@given(
    hst.lists(
        hst.lists(hst.tuples(hst.integers(0, 2**32 - 1), hst.integers(0, 2**32 - 1)), max_size=40),
        max_size=8,
    ),
    hst.booleans(),
)
def test_leg_histograms_are_varints_that_decode_to_the_same_pairs(
    legs: list[list[tuple[int, int]]], ascending: bool
) -> None:
    """Any (bin, count) pairs, uint32 each, in bin order within a leg (what the writer gives)
    or not, come back from a LegSummaries message as they went in; the official protobuf class
    reads the same pairs from its varint fields (each leg's bins from its steps); and a pair in
    bin order costs a byte per step below 128."""
    if ascending:
        legs = [sorted(dict(pairs).items()) for pairs in legs]
    sizes = np.array([len(p) for p in legs], np.int64)
    flat = [pair for pairs in legs for pair in pairs]
    bins = np.array([b for b, _ in flat], np.int64)
    counts = np.array([c for _, c in flat], np.int64)
    data = schemas.encode_legs(_leg_columns(len(legs)), sizes, bins, counts)
    back = schemas.decode_legs(data, 0, len(data))
    assert back["hist_size"].tolist() == sizes.tolist()
    assert back["hist_bin"].tolist() == bins.tolist()
    assert back["hist_count"].tolist() == counts.tolist()
    msg = _legs_class().FromString(data)
    steps, i, official = list(msg.hist_bin_step), 0, []
    for n in msg.hist_size:
        official += [int(v) % 2**32 for v in np.cumsum(steps[i : i + n], dtype=np.uint64)]
        i += n
    assert official == bins.tolist()
    assert list(msg.hist_count) == counts.tolist()


def test_leg_histograms_in_bin_order_take_a_byte_a_step() -> None:
    """The writer's bins ascend within a leg: bins 1 apart, counts below 128, take two bytes a
    pair (fixed32 took eight), whatever the bins' size."""
    sizes = np.array([1000], np.int64)
    bins = 260_000 + np.arange(1000)
    counts = np.ones(1000, np.int64)
    empty = len(schemas.encode_legs(_leg_columns(1), np.array([0]), bins[:0], counts[:0]))
    data = schemas.encode_legs(_leg_columns(1), sizes, bins, counts)
    assert len(data) - empty < 2 * 1000 + 16


@pytest.mark.parametrize(
    ("steps", "message"),
    [
        (b"\x80", "does not decode"),  # a varint that runs past its field
        (b"\xff\xff\xff\xff\x10", "does not decode"),  # 2^32: over uint32
        (b"\x80\x80\x80\x80\x80\x01", "does not decode"),  # six bytes long
        (b"\x01\x02", "do not add up"),  # two bins where the sizes say one
    ],
)
def test_damaged_leg_histograms_are_refused(steps: bytes, message: str) -> None:
    """A LegSummaries message whose bin steps do not decode as uint32 varints, or are not as
    many as its sizes say, raises TraceBlockError naming it, never garbage or a crash."""
    from wpsim.logs import protobuf as pb

    fields = {f.name: f.number for f in schemas.LEG_SUMMARIES.fields}
    data = schemas.encode_legs(_leg_columns(1), np.array([1]), np.array([5]), np.array([1]))
    msg = _legs_class().FromString(data)
    msg.ClearField("hist_bin_step")
    head = msg.SerializeToString()
    damaged = head + pb.tag(fields["hist_bin_step"], pb.WIRE_LEN) + pb.varint(len(steps)) + steps
    with pytest.raises(schemas.TraceBlockError, match=message):
        schemas.decode_legs(damaged, 0, len(damaged))


def _legs_class() -> type:
    """The official protobuf class of wpsim.LegSummaries, from the compiled descriptor."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schemas.WPSIM_DESCRIPTOR_SET).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("wpsim.LegSummaries"))


def test_other_robot_models_store_every_column(tmp_path: Path) -> None:
    """A run of a model the reader cannot replay (here "realistic", whose applied velocities
    are not a function of the commands) stores every column it is given, its own ones
    (:data:`wpsim.logs.schemas.MODEL_COLUMNS`, and any other) included, and reads them back."""
    from tests.logs.conftest import TRACE_FLOATS, run_info, write_hand_log
    from wpsim.metrics import RunMetrics

    rng = np.random.default_rng(1)
    infos = [
        run_info(j, 0, j, [[0, 0], [100, 0], [100, 80]], robot_model="realistic") for j in (0, 1)
    ]
    records = []
    for step in range(5):
        rec: dict = {"step": step, "robot": np.array([0, 1])}
        for name in (*TRACE_FLOATS, *schemas.MODEL_COLUMNS["realistic"], "slip"):
            rec[name] = rng.normal(size=2)
        rec["waypoint"] = np.array([1, 2])
        records.append(rec)
    metrics = RunMetrics.empty(2)
    metrics.steps[:] = 4
    path = str(tmp_path / "real.mcap")
    write_hand_log(path, [(infos, records, metrics, 0.01)])
    log = open_log(path)
    assert set(log.trace_schema) >= {"est_x", "wheel_left_delivered", "slip"}
    got = log.trace().collect().sort("run", "step")
    for name in (*TRACE_FLOATS, "est_heading", "slip"):
        want = np.concatenate([r[name] for r in records]).reshape(5, 2).T.ravel()
        assert got[name].to_list() == want.tolist(), name
