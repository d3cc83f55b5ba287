"""wpsim's own MCAP channels: their protobuf schemas and message codecs.

Three protobuf messages (package ``wpsim``), one channel each:

========================  ====================  ==============================================
topic                     schema                one message per
========================  ====================  ==============================================
``/wpsim/run``            ``wpsim.RunInfo``     run, when its batch starts (log time 0)
``/wpsim/trace``          ``wpsim.TraceBlock``  block of steps of one batch (about 36 000 rows)
``/wpsim/metrics``        ``wpsim.RunMetrics``  run, when its batch ends (log time n·dt)
========================  ====================  ==============================================

A :class:`TraceBlock` is long-form: row i is robot ``run[i]`` at step ``step[i]``, rows ordered by
step, then run. Every column is a packed repeated ``double`` (float64) or ``fixed32`` (uint32)
field, so its payload is the array's little-endian bytes: writing is one copy per column, reading
is :func:`numpy.frombuffer`. The writer places each column's payload at an offset that is a
multiple of 8 bytes in the chunk (the ``padding`` field fills the gaps), so a reader gets
aligned arrays with no copy. The sample time is not stored per row: ``t = step · dt`` exactly
(``dt`` is a field of the block), the same float64 product the simulator computes.
"""

from __future__ import annotations

import numpy as np

from wpsim.logs import protobuf as pb
from wpsim.metrics import METRIC_COLUMNS
from wpsim.sim import TRACE_FIELDS

TOPIC_RUN = "/wpsim/run"
TOPIC_TRACE = "/wpsim/trace"
TOPIC_METRICS = "/wpsim/metrics"

WPSIM_PROTO = """
syntax = "proto3";
package wpsim;

// One run of a sweep: what was simulated. Lengths mm, angles rad, times s.
message RunInfo {
  uint32 run = 1;                 // run id, unique within the file
  uint32 batch = 2;               // simulation batch (one simulate() call)
  uint32 lane = 3;                // robot index within the batch
  string scenario = 4;            // scenario label: turn-45, complex, random, a CSV stem, ...
  string path = 5;                // polyline name
  string controller = 6;          // controller name (standard = eq. 6, new = eq. 8)
  repeated string gain_names = 7;
  repeated double gains = 8;
  bool has_seed = 9;              // true for random polylines
  uint64 seed = 10;               // generator seed of a random polyline
  repeated double waypoints_x = 11;
  repeated double waypoints_y = 12;
  repeated double turn_angles = 13;  // signed turn at interior waypoints 1 .. M-2, rad
  double path_length = 14;
  double start_x = 15;
  double start_y = 16;
  double start_heading = 17;
  double dt = 18;
  double tolerance = 19;          // d_T of eq. 11, mm
  double t_max = 20;              // time limit of this run, s
  string integrator = 21;
  double v_ref = 22;              // v_r, mm/s (eq. 13)
  string gain_set = 23;           // default, tuned (point A of a tuning) or custom
}

// Per-run metrics as the simulator computed them (wpsim.metrics; eq. 12, 13). Every field is
// fixed-size, so all messages share one layout.
message RunMetrics {
  fixed32 run = 1;
  double mean_cross_track = 2;    // eq. 12, mm
  double mean_velocity_error = 3; // eq. 13, mm/s
  double max_cross_track = 4;
  double rms_cross_track = 5;
  double time_to_goal = 6;        // s; NaN if the robot did not arrive
  bool arrived = 7;
  bool timed_out = 8;
  fixed64 steps = 9;              // posture updates n
  double saturated_fraction = 10;
  double angular_effort = 11;
  fixed64 waypoints_reached = 12;
  double final_x = 13;
  double final_y = 14;
  double final_heading = 15;
}

// A block of trace rows of one batch: row i is robot run[i] at step step[i]; t = step * dt.
message TraceBlock {
  uint32 batch = 1;
  double dt = 2;                  // s
  repeated fixed32 run = 3;
  repeated fixed32 step = 4;
  repeated fixed32 waypoint = 5;  // active waypoint index k
  repeated bytes padding = 15;    // alignment filler, ignore
  repeated double x = 16;         // mm
  repeated double y = 17;         // mm
  repeated double heading = 18;   // rad, wrapped to [-pi, pi)
  repeated double v_cmd = 19;     // mm/s, controller output before limits
  repeated double omega_cmd = 20; // rad/s, controller output before limits
  repeated double v = 21;         // mm/s, applied
  repeated double omega = 22;     // rad/s, applied
  repeated double wheel_right = 23;  // rad/s, eq. 7 omega_1
  repeated double wheel_left = 24;   // rad/s, eq. 7 omega_2
  repeated double x_e = 25;       // mm, eq. 3
  repeated double y_e = 26;       // mm, eq. 3
  repeated double theta_e = 27;   // rad, eq. 3/4
  repeated double cross_track = 28;  // mm, eq. 9
}
"""

WPSIM_FILE = pb.parse_proto("wpsim/sweep.proto", WPSIM_PROTO)
#: The FileDescriptorSet of the three messages (schema data of every wpsim channel).
WPSIM_DESCRIPTOR_SET: bytes = pb.file_descriptor_set([WPSIM_FILE])
MESSAGES: dict[str, pb.MessageType] = pb.resolve([WPSIM_FILE])
RUN_INFO = MESSAGES["wpsim.RunInfo"]
RUN_METRICS = MESSAGES["wpsim.RunMetrics"]
TRACE_BLOCK = MESSAGES["wpsim.TraceBlock"]

#: The float64 trace columns, in TraceBlock order (all of TRACE_FIELDS except ``t``).
TRACE_FLOAT_COLUMNS: tuple[str, ...] = tuple(
    f.name for f in TRACE_BLOCK.fields if f.type == "double" and f.repeated
)
#: The uint32 trace columns, in TraceBlock order.
TRACE_UINT_COLUMNS: tuple[str, ...] = ("run", "step", "waypoint")
_PADDING = TRACE_BLOCK.field("padding").number

if set(TRACE_FLOAT_COLUMNS) | {"t"} != set(TRACE_FIELDS):  # pragma: no cover - caught by tests
    raise ImportError("wpsim.TraceBlock does not match wpsim.sim.TRACE_FIELDS")
if {f.name for f in RUN_METRICS.fields} - {"run"} != set(METRIC_COLUMNS):  # pragma: no cover
    raise ImportError("wpsim.RunMetrics does not match wpsim.metrics.METRIC_COLUMNS")


# --------------------------------------------------------------------------- trace blocks


def _pad(number: int, need: int) -> bytes:
    """A padding field of exactly ``need`` bytes (0 or 2 … 9), or b"" for 0."""
    if need == 0:
        return b""
    if need == 1:
        need = 9
    return pb.tag(number, pb.WIRE_LEN) + pb.varint(need - 2) + bytes(need - 2)


def trace_block_parts(
    batch: int,
    dt: float,
    uints: np.ndarray,
    floats: np.ndarray,
    rows: int,
    offset: int,
) -> list[bytes | memoryview]:
    """The encoded parts of one TraceBlock whose first byte lands at ``offset`` in its chunk.

    Args:
        batch, dt: scalar fields (dt in s).
        uints: (3, C) uint32 buffer: run, step, waypoint; the first ``rows`` columns are used.
        floats: (13, C) float64 buffer in :data:`TRACE_FLOAT_COLUMNS` order.
        rows: number of rows.
        offset: byte offset of the message data in the uncompressed chunk; each column's payload
            is placed at a multiple of 8.

    Returns:
        Parts to be written one after the other (views into the buffers, no copy).
    """
    head = bytearray(pb.field_varint(1, batch) + pb.field_double(2, dt))
    parts: list[bytes | memoryview] = []
    pos = offset + len(head)
    columns = [(3 + i, uints[i, :rows]) for i in range(3)]
    columns += [
        (TRACE_BLOCK.field(n).number, floats[i, :rows]) for i, n in enumerate(TRACE_FLOAT_COLUMNS)
    ]
    for number, column in columns:
        nbytes = column.nbytes
        key = pb.tag(number, pb.WIRE_LEN) + pb.varint(nbytes)
        pad = _pad(_PADDING, (-(pos + len(key))) % 8)
        head += pad + key
        pos += len(pad) + len(key)
        parts.append(bytes(head))
        parts.append(memoryview(column).cast("B"))
        head = bytearray()
        pos += nbytes
    return parts


def decode_trace_block(
    buf: bytes, start: int, end: int, columns: frozenset[str] | None = None
) -> tuple[int, float, dict[str, np.ndarray]]:
    """(batch, dt, columns) of the TraceBlock in ``buf[start:end]``.

    Columns are read-only numpy views into ``buf`` when the payload is 8-byte aligned in memory
    (as wpsim writes it), else copies. Only ``columns`` are decoded (all when None). A column that
    appears more than once (allowed by protobuf) is concatenated.
    """
    by_number = {f.number: f for f in TRACE_BLOCK.fields}
    batch, dt = 0, 0.0
    out: dict[str, list[np.ndarray]] = {}
    for number, wire, value, pos in pb.iter_fields(buf, start, end):
        fld = by_number.get(number)
        if fld is None or number == _PADDING:
            continue
        if number == 1:
            batch = value
            continue
        if number == 2:
            dt = float(np.frombuffer(buf, "<f8", 1, pos)[0])
            continue
        if columns is not None and fld.name not in columns:
            continue
        dtype = np.dtype("<f8") if fld.type == "double" else np.dtype("<u4")
        if wire == pb.WIRE_LEN:
            if value % dtype.itemsize:
                raise pb.ProtobufError(f"TraceBlock.{fld.name}: length {value} is not whole values")
            arr = np.frombuffer(buf, dtype, value // dtype.itemsize, pos)
        else:  # an unpacked element
            arr = np.frombuffer(buf, dtype, 1, pos)
        out.setdefault(fld.name, []).append(arr)
    cols = {
        name: (parts[0] if len(parts) == 1 else np.concatenate(parts))
        for name, parts in out.items()
    }
    for name, arr in cols.items():
        if not arr.flags.aligned:
            cols[name] = arr.copy()
    return batch, dt, cols
