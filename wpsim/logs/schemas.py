"""wpsim's own MCAP channels: their protobuf schemas (``wpsim/logs/wpsim.proto``) and codecs.

Four protobuf messages (package ``wpsim``), one channel each:

========================  ======================  ===========================================
topic                     schema                  one message per
========================  ======================  ===========================================
``/wpsim/run``            ``wpsim.RunInfo``       run, at its batch's start
``/wpsim/trace``          ``wpsim.TraceBlock``    block of trace rows (one kernel hand-over)
``/wpsim/legs``           ``wpsim.LegSummaries``  block of legs that ended
``/wpsim/metrics``        ``wpsim.RunMetrics``    run, when it completes
========================  ======================  ===========================================

The schema text is the ``.proto`` file shipped in the package; its compiled descriptor
(``wpsim.desc``, protoc's ``--descriptor_set_out``) is committed beside it and is the schema
data of every wpsim channel. ``python -m wpsim.logs.schemas --write-descriptor`` regenerates it
with protoc (grpcio-tools, a development dependency); ``tests/logs/test_schemas.py`` fails when
the two disagree.

Trace blocks store only the *primary* columns of a run's model (:func:`primary_columns`): what
cannot be recomputed from the run's RunInfo and the other columns. For the ideal model these
are the pose and the commands (x, y, heading, v_cmd, omega_cmd) and the active waypoint (cheaper
to store than to replay); a decimated trace (every k-th step) also stores x_e and y_e, whose
heading vector cannot be replayed across the steps left out. Any other model stores every
column it is given.

Log format 3: the ``wpsim`` Metadata record's ``log_format`` key. Logs of other formats are
refused with a one-line message: format 1 (no key: the full 13-column trace, before per-leg
summaries) and format 2 (the legs' histograms as fixed32, four times the bytes of format 3's
varints).
"""

from __future__ import annotations

import functools
import os
import threading
from importlib import resources

import numpy as np

from wpsim import trace
from wpsim.legs import HIST_BITS
from wpsim.logs import codec
from wpsim.logs import protobuf as pb
from wpsim.metrics import METRIC_COLUMNS

TOPIC_RUN = "/wpsim/run"
TOPIC_TRACE = "/wpsim/trace"
TOPIC_METRICS = "/wpsim/metrics"
TOPIC_LEGS = "/wpsim/legs"

#: The log format this wpsim writes and reads (the ``log_format`` metadata key).
LOG_FORMAT = 3
#: Where the schema and its compiled descriptor live (package data).
PROTO_FILE = "wpsim.proto"
DESCRIPTOR_FILE = "wpsim.desc"
#: The descriptor's file name for the .proto (its path from the package root's parent).
PROTO_NAME = "wpsim/logs/wpsim.proto"


def _read_descriptor() -> bytes:
    return resources.files("wpsim.logs").joinpath(DESCRIPTOR_FILE).read_bytes()


#: The FileDescriptorSet of wpsim.proto (schema data of every wpsim channel).
WPSIM_DESCRIPTOR_SET: bytes = _read_descriptor()
_ALL: dict[str, pb.MessageType] = pb.message_types(WPSIM_DESCRIPTOR_SET)
#: The top-level messages that are channel schemas, by full name.
MESSAGES: dict[str, pb.MessageType] = {
    name: _ALL[name]
    for name in ("wpsim.RunInfo", "wpsim.RunMetrics", "wpsim.TraceBlock", "wpsim.LegSummaries")
}
RUN_INFO = _ALL["wpsim.RunInfo"]
RUN_METRICS = _ALL["wpsim.RunMetrics"]
TRACE_BLOCK = _ALL["wpsim.TraceBlock"]
COLUMN = _ALL["wpsim.Column"]
LEG_SUMMARIES = _ALL["wpsim.LegSummaries"]
LEG_COLUMN = _ALL["wpsim.LegColumn"]
#: RunMetrics fields that are not metrics of wpsim.metrics: the run's window on the time line.
LOG_WINDOW = ("log_start", "log_end")

if {f.name for f in RUN_METRICS.fields} - {"run", *LOG_WINDOW} != set(METRIC_COLUMNS):
    raise ImportError(  # pragma: no cover - caught by tests
        "wpsim.RunMetrics does not match wpsim.metrics.METRIC_COLUMNS"
    )


@functools.cache
def message_class(full_name: str) -> type:
    """The protobuf package's message class of a wpsim message, built from the committed
    descriptor (for the small messages: its C decoder reads a RunInfo in ~9 µs, the hand-written
    one in ~80 µs)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(WPSIM_DESCRIPTOR_SET).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


# --------------------------------------------------------------------------- column sets

#: Robot models whose derived columns the reader can recompute.
IDEAL = "ideal"
#: The column sets below are read from the one trace schema, :data:`wpsim.trace.COLUMNS`
#: (its ``realistic``, ``stored`` and ``integer`` flags), which the kernel and the simulator
#: share.
#: The columns a simulator hands a trace sink that are float64 (all but waypoint), in order.
FLOAT_COLUMNS: tuple[str, ...] = tuple(
    c.name for c in trace.COLUMNS if not (c.realistic or c.integer or c.name == "t")
)
INT_COLUMNS: tuple[str, ...] = tuple(c.name for c in trace.COLUMNS if c.integer)
#: The columns an ideal model's log stores (the reader recomputes the rest).
IDEAL_PRIMARY: tuple[str, ...] = tuple(c.name for c in trace.COLUMNS if c.stored)
#: Derived columns of the ideal model, recomputed by the reader (:mod:`wpsim.logs.codec`).
IDEAL_DERIVED: tuple[str, ...] = tuple(c for c in FLOAT_COLUMNS if c not in IDEAL_PRIMARY)


#: Trace columns beyond the ideal model's, by robot model (float64 each): the reader's trace
#: table has them (null for runs of other models). A model that is not "ideal" stores every
#: column it is given; those not listed here are still listed in the log (metadata
#: ``trace_columns``, written when the file completes) and read.
_REALISM_COLUMNS = tuple(c.name for c in trace.COLUMNS if c.realistic)
#: (the columns of :data:`wpsim.sim.REALISM_TRACE_FIELDS`: the delivered wheel speeds and the
#: estimated pose; with these models ``wheel_right``/``wheel_left`` are the commanded ones.)
MODEL_COLUMNS: dict[str, tuple[str, ...]] = {
    "realistic": _REALISM_COLUMNS,
    "custom": _REALISM_COLUMNS,
}


def primary_columns(model: str, stride: int, given: tuple[str, ...]) -> tuple[str, ...]:
    """The columns of ``given`` that a trace block stores for runs of ``model`` at ``stride``
    (1: every step): for the ideal model its primary columns (plus x_e, y_e when decimated);
    for any other model every column but ``t`` (a model the reader cannot replay)."""
    if model == IDEAL:
        keep = ideal_stored(stride)
        return tuple(c for c in given if c in keep)
    return tuple(c for c in given if c != "t")


def ideal_stored(stride: int) -> frozenset[str]:
    """The trace columns an ideal model's log stores at ``stride``: :data:`IDEAL_PRIMARY`, and
    x_e, y_e when decimated (stride > 1: the reader cannot replay eq. 3 across skipped steps)."""
    return frozenset(IDEAL_PRIMARY) | ({"x_e", "y_e"} if stride > 1 else frozenset())


def trace_mode(value: object) -> tuple[str, int]:
    """(canonical text, stride) of a trace setting: ``"full"`` or True (stride 1),
    ``"every:K"`` (K ≥ 1, every K-th step of each run), ``"none"`` or False (stride 0)."""
    if value is True or value == "full":
        return "full", 1
    if value is False or value == "none":
        return "none", 0
    if isinstance(value, str) and value.startswith("every:"):
        try:
            k = int(value[6:])
        except ValueError:
            k = 0
        if k >= 1:
            return ("full", 1) if k == 1 else (f"every:{k}", k)
    raise ValueError(
        f'trace must be "full", "every:K" (K a whole number >= 1), "none", or true or false '
        f"(full or none), got {value!r}"
    )


# --------------------------------------------------------------------------- trace blocks

ENC_F64 = "f64/delta2/bss"
ENC_U32 = "u32/delta/bss"


def _framed(number: int, payload_len: int) -> bytes:
    return pb.tag(number, pb.WIRE_LEN) + pb.varint(payload_len)


def encode_trace_block(
    batch: int,
    dt: float,
    stride: int,
    seg_run: np.ndarray,
    seg_first: np.ndarray,
    seg_start: np.ndarray,
    order: np.ndarray,
    columns: dict[str, np.ndarray],
) -> np.ndarray:
    """One TraceBlock message as a uint8 array.

    Args:
        batch, dt, stride: scalar fields (dt in s).
        seg_run, seg_first: (S,) run id and first step of each segment; seg_start: (S + 1,)
            where each segment's rows start in ``order``.
        order: (R,) the rows in segment order (indices into the columns).
        columns: name -> (R,) float64 or int64 column (ints: waypoint), in the rows' arrival order.
    """
    n = int(order.shape[0])
    rows = np.diff(seg_start).astype(np.uint32)
    head = bytearray(
        pb.field_varint(1, batch) + pb.field_double(2, dt) + pb.field_varint(3, stride)
    )
    for number, arr in ((4, seg_run.astype("<u4")), (5, seg_first.astype("<u4")), (6, rows)):
        head += pb.field_packed(number, arr)
    pieces: list[tuple[bytes, int, str, np.ndarray]] = []
    total = len(head)
    for name, col in columns.items():
        enc = ENC_U32 if name in INT_COLUMNS else ENC_F64
        width = 4 if enc == ENC_U32 else 8
        data_len = width * n
        sub = pb.field_string(1, name) + pb.field_string(2, enc)
        sub += _framed(3, data_len)
        frame = _framed(7, len(sub) + data_len) + sub
        pieces.append((frame, data_len, enc, col))
        total += len(frame) + data_len
    out = np.empty(total, np.uint8)
    out[: len(head)] = np.frombuffer(bytes(head), np.uint8)
    pos = len(head)
    for frame, data_len, enc, col in pieces:
        out[pos : pos + len(frame)] = np.frombuffer(frame, np.uint8)
        pos += len(frame)
        target = out[pos : pos + data_len]
        if enc == ENC_U32:
            codec.encode_u32(np.ascontiguousarray(col, dtype=np.int64), order, seg_start, target)
        else:
            bits = np.ascontiguousarray(col, dtype=np.float64).view(np.uint64)
            codec.encode_f64(bits, order, seg_start, target)
        pos += data_len
    return out


class TraceBlockError(ValueError):
    """A TraceBlock that does not decode (the reader names the file)."""


def decode_trace_block(
    buf: bytes | memoryview, start: int, end: int, columns: frozenset[str] | None = None
) -> tuple[dict[str, object], dict[str, np.ndarray]]:
    """(header, columns) of the TraceBlock in ``buf[start:end]``.

    ``header`` has ``batch``, ``dt``, ``stride`` and the (S,) ``seg_run``, ``seg_first``,
    ``seg_rows`` (uint32); columns are (R,) float64 (uint32 for waypoint), only those in
    ``columns`` (all when None). Raises :class:`TraceBlockError` for anything malformed (every
    length is checked against the message before anything is allocated)."""
    head: dict[str, object] = {"batch": 0, "dt": 0.0, "stride": 1}
    segs: dict[int, np.ndarray] = {}
    raw: list[tuple[int, int]] = []
    try:
        for number, wire, value, pos in pb.iter_fields(buf, start, end):
            if number == 1 and wire == pb.WIRE_VARINT:
                head["batch"] = value
            elif number == 2 and wire == pb.WIRE_I64:
                head["dt"] = float(np.frombuffer(buf, "<f8", 1, pos)[0])
            elif number == 3 and wire == pb.WIRE_VARINT:
                head["stride"] = value
            elif number in (4, 5, 6) and wire == pb.WIRE_LEN:
                if value % 4 or number in segs:
                    raise TraceBlockError(f"segment field {number} is malformed")
                segs[number] = np.frombuffer(buf, "<u4", value // 4, pos)
            elif number == 7 and wire == pb.WIRE_LEN:
                raw.append((pos, value))
            elif number in (1, 2, 3, 4, 5, 6, 7):
                raise TraceBlockError(f"field {number} has wire type {wire}")
    except pb.ProtobufError as exc:
        raise TraceBlockError(str(exc)) from None
    if set(segs) != {4, 5, 6} or not (segs[4].size == segs[5].size == segs[6].size):
        raise TraceBlockError("its segment table is missing or uneven")
    seg_rows = segs[6]
    n = int(seg_rows.sum(dtype=np.uint64))
    head.update(seg_run=segs[4], seg_first=segs[5], seg_rows=seg_rows, rows=n)
    if not isinstance(head["stride"], int) or head["stride"] < 1:
        raise TraceBlockError(f"stride {head['stride']}")
    out: dict[str, np.ndarray] = {}
    for pos, length in raw:
        name, enc, data = "", "", None
        try:
            for number, wire, value, p in pb.iter_fields(buf, pos, pos + length):
                if wire != pb.WIRE_LEN:
                    raise TraceBlockError(f"column field {number} has wire type {wire}")
                if number == 1:
                    name = bytes(buf[p : p + value]).decode()
                elif number == 2:
                    enc = bytes(buf[p : p + value]).decode()
                elif number == 3:
                    data = (p, value)
        except (pb.ProtobufError, UnicodeDecodeError) as exc:
            raise TraceBlockError(f"a column does not decode ({exc})") from None
        if data is None or not name:
            raise TraceBlockError("a column without name or data")
        if name in out:
            raise TraceBlockError(f"column {name!r} appears twice")
        if columns is not None and name not in columns:
            out[name] = np.empty(0)  # present, not decoded
            continue
        width = {ENC_F64: 8, ENC_U32: 4}.get(enc)
        if width is None:
            raise TraceBlockError(f"column {name!r} has encoding {enc!r}, which wpsim cannot read")
        p, length_ = data
        if length_ != width * n:
            raise TraceBlockError(
                f"column {name!r} holds {length_} bytes, its {n} rows need {width * n}"
            )
        planes = np.frombuffer(buf, np.uint8, length_, p)
        if enc == ENC_F64:
            bits = np.empty(n, np.uint64)
            codec.decode_f64(planes, seg_rows, bits)
            out[name] = bits.view(np.float64)
        else:
            ints = np.empty(n, np.uint32)
            codec.decode_u32(planes, seg_rows, ints)
            out[name] = ints
    return head, out


# --------------------------------------------------------------------------- leg summaries

#: LegSummaries' per-leg columns: name -> numpy dtype (packed fields 1 … 11).
LEG_FIELDS: dict[str, str] = {
    "run": "<u4",
    "leg": "<u4",
    "samples": "<u4",
    "first_step": "<u4",
    "last_step": "<u4",
    "sum_abs_cross_track": "<f8",
    "sum_sq_cross_track": "<f8",
    "max_abs_cross_track": "<f8",
    "sum_abs_velocity_error": "<f8",
    "angular_effort": "<f8",
    "saturated": "<u4",
}
_LEG_NUMBERS = {f.name: f.number for f in LEG_SUMMARIES.fields}


_SCRATCH = threading.local()


def _varint_buffer(size: int) -> np.ndarray:
    """This thread's scratch buffer for :func:`encode_legs`' varints, at least ``size`` bytes,
    grown by half again and kept, as :func:`wpsim.legs._buffers` (a fresh one per message would
    cost a page fault per 4 KiB; grown to each new largest message, it was made 10 times in a
    4 000-run sweep, up to 3.7 MB)."""
    held = getattr(_SCRATCH, "varints", None)
    if held is None or held.shape[0] < size:
        held = np.empty(max(size + size // 2, 1 << 16), np.uint8)
        _SCRATCH.varints = held
    return held


def encode_legs(
    columns: dict[str, np.ndarray],
    hist_size: np.ndarray,
    hist_bin: np.ndarray,
    hist_count: np.ndarray,
    extra: dict[str, np.ndarray] | None = None,
) -> bytes:
    """One LegSummaries message: ``columns`` has every :data:`LEG_FIELDS` column (L,);
    ``hist_size`` (L,), ``hist_bin``/``hist_count`` (sum of hist_size,); ``extra`` further
    (L,) float64 columns by name."""
    out = bytearray()
    for name, dtype in LEG_FIELDS.items():
        arr = np.ascontiguousarray(columns[name], dtype=dtype)
        out += pb.field_packed(_LEG_NUMBERS[name], arr)
    out += pb.field_varint(_LEG_NUMBERS["hist_bits"], HIST_BITS)
    sizes = np.ascontiguousarray(hist_size, dtype=np.int64)
    out += pb.field_packed(_LEG_NUMBERS["hist_size"], sizes.astype("<u4"))
    bins = np.ascontiguousarray(hist_bin, dtype=np.int64)
    counts = np.ascontiguousarray(hist_count, dtype=np.int64)
    if bins.shape != counts.shape or bins.shape[0] != int(sizes.sum()):
        raise ValueError("the histograms' bins and counts do not add up to their sizes")
    varints = _varint_buffer(codec.VARINT_MAX * 2 * bins.shape[0])
    n_bins, n_counts = codec.encode_hist(sizes, bins, counts, varints)
    for name, lo, hi in (("hist_bin_step", 0, n_bins), ("hist_count", n_bins, n_bins + n_counts)):
        out += _framed(_LEG_NUMBERS[name], hi - lo)
        out += varints[lo:hi].data  # (a memoryview: ndarray would take + as its own)
    for name, values in (extra or {}).items():
        v = np.ascontiguousarray(values, dtype="<f8")
        sub = pb.field_string(1, name) + pb.field_packed(2, v)
        out += _framed(_LEG_NUMBERS["extra"], len(sub)) + sub
    return bytes(out)


def decode_legs(buf: bytes | memoryview, start: int, end: int) -> dict[str, np.ndarray]:
    """The columns of the LegSummaries message in ``buf[start:end]``: every
    :data:`LEG_FIELDS` column, ``hist_bits`` (a 0-d array), ``hist_size``, ``hist_bin``,
    ``hist_count``, and ``extra.<name>`` for each extra column. Raises
    :class:`TraceBlockError` when malformed or uneven."""
    by_number = {num: name for name, num in _LEG_NUMBERS.items()}
    dtypes = {**LEG_FIELDS, "hist_size": "<u4", "hist_bin": "<u4", "hist_count": "<u4"}
    out: dict[str, np.ndarray] = {}
    varints: dict[str, tuple[int, int]] = {}
    try:
        for number, wire, value, pos in pb.iter_fields(buf, start, end):
            name = by_number.get(number)
            if name is None:
                continue
            if name in ("hist_bin_step", "hist_count"):
                if wire != pb.WIRE_LEN or name in varints:
                    raise TraceBlockError(f"{name} is malformed")
                varints[name] = (pos, pos + value)
                continue
            if name == "hist_bits":
                if wire != pb.WIRE_VARINT:
                    raise TraceBlockError("hist_bits has the wrong wire type")
                out[name] = np.array(value)
                continue
            if wire != pb.WIRE_LEN:
                raise TraceBlockError(f"{name} has wire type {wire}")
            if name == "extra":
                cname, values = "", np.empty(0)
                for n2, w2, v2, p2 in pb.iter_fields(buf, pos, pos + value):
                    if w2 != pb.WIRE_LEN:
                        raise TraceBlockError("an extra column is malformed")
                    if n2 == 1:
                        cname = bytes(buf[p2 : p2 + v2]).decode()
                    elif n2 == 2:
                        if v2 % 8:
                            raise TraceBlockError("an extra column is not whole doubles")
                        values = np.frombuffer(buf, "<f8", v2 // 8, p2)
                out[f"extra.{cname}"] = values
                continue
            dtype = np.dtype(dtypes[name])
            if value % dtype.itemsize or name in out:
                raise TraceBlockError(f"{name} is malformed")
            out[name] = np.frombuffer(buf, dtype, value // dtype.itemsize, pos)
    except (pb.ProtobufError, UnicodeDecodeError) as exc:
        raise TraceBlockError(str(exc)) from None
    missing = [n for n in (*LEG_FIELDS, "hist_size") if n not in out]
    for name in missing:
        out[name] = np.empty(0, dtypes[name])
    data = np.frombuffer(buf, np.uint8)
    sizes = out["hist_size"].astype(np.int64)
    total = int(sizes.sum())
    for field, name in (("hist_bin_step", "hist_bin"), ("hist_count", "hist_count")):
        lo, hi = varints.get(field, (0, 0))
        values = np.empty(total, np.uint32)
        got = codec.decode_varints(data, lo, hi, values)
        if got == -1:
            raise TraceBlockError(f"{field} does not decode as uint32 varints")
        if got != total:
            raise TraceBlockError("its histograms do not add up")
        out[name] = values
    codec.undo_steps(sizes, out["hist_bin"])
    n = out["run"].size
    per_leg = [k for k in (*LEG_FIELDS, "hist_size") if out[k].size != n]
    per_leg += [k for k in out if k.startswith("extra.") and out[k].size != n]
    if per_leg:
        raise TraceBlockError(f"its columns have unequal lengths ({', '.join(per_leg)})")
    if "hist_bits" not in out:
        out["hist_bits"] = np.array(HIST_BITS)
    return out


# --------------------------------------------------------------------------- the descriptor


def compile_descriptor() -> bytes:
    """wpsim.proto compiled by protoc (grpcio-tools): the bytes ``wpsim.desc`` must hold."""
    import tempfile

    try:
        from grpc_tools import protoc
    except ImportError:  # pragma: no cover - a development dependency
        raise RuntimeError(
            "compiling wpsim.proto needs protoc: pip install grpcio-tools (pip install -e "
            ".[dev] has it)"
        ) from None
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "wpsim.desc")
        status = protoc.main(
            ["protoc", f"--proto_path={root}", f"--descriptor_set_out={out}", PROTO_NAME]
        )
        if status != 0:
            raise RuntimeError(f"protoc failed on {PROTO_NAME} (status {status})")
        with open(out, "rb") as fh:
            return fh.read()


def main(argv: list[str] | None = None) -> int:
    """``python -m wpsim.logs.schemas --write-descriptor``: compile wpsim.proto and write the
    committed descriptor (``--check``: only say whether it is up to date)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m wpsim.logs.schemas", description=main.__doc__)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write-descriptor", action="store_true")
    group.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    data = compile_descriptor()
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), DESCRIPTOR_FILE)
    if args.check:
        with open(path, "rb") as fh:
            same = fh.read() == data
        print(f"{path}: {'up to date' if same else 'out of date: run --write-descriptor'}")
        return 0 if same else 1
    with open(path, "wb") as fh:
        fh.write(data)
    print(f"wrote {path} ({len(data)} bytes)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
