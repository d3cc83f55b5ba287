"""Topics that Foxglove's 3D panel shows directly, in Foxglove's published protobuf schemas.

Per simulation batch b (each batch on its own stretch of the log's time line, after the batch
before it; a run's poses are at its own window, ``log_start`` … ``log_end`` of the runs table):

- ``/foxglove/batch<b>/paths`` — ``foxglove.SceneUpdate``, one message at the batch's start: one
  ``SceneEntity`` per run (id ``run-<id>``) holding a ``LinePrimitive`` line strip through the
  reference waypoints, colored by controller, with the run's scenario and controller as entity
  metadata.
- ``/foxglove/batch<b>/poses`` — ``foxglove.PosesInFrame``, the poses of the batch's running
  robots, decimated (10 Hz of simulation time by default).

Everything is in frame ``world``. Foxglove works in metres, so these topics are in metres (the
wpsim topics stay in mm). The schemas are those of Foxglove's published package
``foxglove-schemas-protobuf`` (its compiled descriptors, with every file they import).

The messages are encoded by hand, against those schemas' field numbers (checked by
``tests/logs/test_roundtrip.py``, which decodes them with the official classes): a pose is encoded
with the fields a planar robot can make non-zero (position x, y; orientation z, w), always
present, and without the three that are always zero (position z, orientation x, y), which proto3
readers take as 0 (the official encoder leaves them out too). So each pose has the same 42-byte
layout (69 with the zeros: 39 % fewer bytes to compress and write), and a hand-over's messages
are built in one compiled pass into one buffer (the official classes build one Python object per
pose).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from wpsim.logs import protobuf as pb

POSES_IN_FRAME = "foxglove.PosesInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"


def descriptor_set(message: type) -> bytes:
    """The binary ``google.protobuf.FileDescriptorSet`` of a generated protobuf message class:
    its file and every file it imports, dependencies first (MCAP's ``protobuf`` schema data)."""
    from google.protobuf import descriptor_pb2

    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(file: object) -> None:
        if file.name in seen:  # type: ignore[attr-defined]
            return
        seen.add(file.name)  # type: ignore[attr-defined]
        for dep in file.dependencies:  # type: ignore[attr-defined]
            add(dep)
        proto = fds.file.add()
        file.CopyToProto(proto)  # type: ignore[attr-defined]

    add(message.DESCRIPTOR.file)  # type: ignore[attr-defined]
    return fds.SerializeToString(deterministic=True)


def _descriptor_sets() -> dict[str, bytes]:
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    return {POSES_IN_FRAME: descriptor_set(PosesInFrame), SCENE_UPDATE: descriptor_set(SceneUpdate)}


#: Schema name -> binary FileDescriptorSet, from the official foxglove-schemas-protobuf package.
DESCRIPTOR_SETS: dict[str, bytes] = _descriptor_sets()

FRAME = "world"
MM = 1e-3  # Foxglove's unit is the metre

#: Line colors (r, g, b) by controller name; others get grey.
CONTROLLER_COLORS: dict[str, tuple[float, float, float]] = {
    "standard": (0.90, 0.35, 0.15),
    "new": (0.15, 0.55, 0.90),
}


def poses_topic(batch: int) -> str:
    return f"/foxglove/batch{batch}/poses"


def paths_topic(batch: int) -> str:
    return f"/foxglove/batch{batch}/paths"


def _timestamp(number: int, t_ns: int) -> bytes:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return pb.field_bytes(number, pb.field_varint(1, sec) + pb.field_varint(2, nsec))


# One pose as a repeated PosesInFrame.poses element: tag, len, Pose{position{x, y},
# orientation{z, w}}, these four double fields always present (the always-zero position.z and
# orientation.x, .y left out: proto3 reads them as 0).
_POSE_FIELDS: list[tuple[str, str]] = [("k", "u1"), ("n", "u1"), ("kp", "u1"), ("np", "u1")]
_POSE_FIELDS += [("tx", "u1"), ("x", "<f8"), ("ty", "u1"), ("y", "<f8")]
_POSE_FIELDS += [("ko", "u1"), ("no", "u1")]
_POSE_FIELDS += [("tqz", "u1"), ("qz", "<f8"), ("tqw", "u1"), ("qw", "<f8")]
_POSE_DTYPE = np.dtype(_POSE_FIELDS)  # packed: no alignment padding
assert _POSE_DTYPE.itemsize == 42


def _pose_template(n: int) -> np.ndarray:
    rec = np.zeros(n, _POSE_DTYPE)
    rec["k"] = (3 << 3) | pb.WIRE_LEN  # PosesInFrame.poses = 3
    rec["n"] = 40
    rec["kp"] = (1 << 3) | pb.WIRE_LEN  # Pose.position = 1
    rec["np"] = 18
    rec["ko"] = (2 << 3) | pb.WIRE_LEN  # Pose.orientation = 2
    rec["no"] = 18
    rec["tx"] = (1 << 3) | pb.WIRE_I64  # Vector3.x = 1
    rec["ty"] = (2 << 3) | pb.WIRE_I64  # Vector3.y = 2
    rec["tqz"] = (3 << 3) | pb.WIRE_I64  # Quaternion.z = 3
    rec["tqw"] = (4 << 3) | pb.WIRE_I64  # Quaternion.w = 4
    return rec


@numba.njit(cache=True, nogil=True)
def _pose_messages(  # pragma: no cover (compiled)
    t_ns, cuts, x_mm, y_mm, heading, frame, rec, rec_bytes, out, offsets
):
    """Message j of the poses ``cuts[j]:cuts[j + 1]`` at ``t_ns[j]`` into ``out`` from
    ``offsets[j]``: header (timestamp, frame) and the poses, each filled into ``rec`` (the
    template, whose bytes are ``rec_bytes``) first, in metres and with the heading's
    quaternion (libm's sin and cos, as :mod:`wpsim.kernel.fmath`). Returns the bytes used."""
    for i in range(x_mm.shape[0]):
        r = rec[i]
        r.x = x_mm[i] * MM
        r.y = y_mm[i] * MM
        half = 0.5 * heading[i]
        r.qz = math.sin(half)
        r.qw = math.cos(half)
    size = rec.itemsize
    p = 0
    for j in range(t_ns.shape[0]):
        offsets[j] = p
        sec = t_ns[j] // 1_000_000_000
        nsec = t_ns[j] - sec * 1_000_000_000
        out[p] = np.uint8((1 << 3) | pb.WIRE_LEN)  # PosesInFrame.timestamp = 1
        q = pb.put_varint(out, p + 3, sec)  # Timestamp.seconds = 1 after its tag
        out[p + 2] = np.uint8((1 << 3) | pb.WIRE_VARINT)
        out[q] = np.uint8((2 << 3) | pb.WIRE_VARINT)  # Timestamp.nanos = 2
        q = pb.put_varint(out, q + 1, nsec)
        out[p + 1] = np.uint8(q - p - 2)  # (at most 17 bytes: a one-byte length)
        p = q
        out[p] = np.uint8((2 << 3) | pb.WIRE_LEN)  # PosesInFrame.frame_id = 2
        out[p + 1] = np.uint8(frame.shape[0])
        p += 2
        p = pb.copy_bytes(frame, 0, frame.shape[0], out, p)
        p = pb.copy_bytes(rec_bytes, cuts[j] * size, (cuts[j + 1] - cuts[j]) * size, out, p)
    offsets[t_ns.shape[0]] = p
    return p


class PoseEncoder:
    """Builds ``foxglove.PosesInFrame`` messages of up to ``capacity`` robots, reusing a buffer."""

    def __init__(self, capacity: int) -> None:
        self._rec = _pose_template(max(int(capacity), 1))
        self._out = np.empty(0, np.uint8)

    def encode(self, t_ns: int, x_mm: np.ndarray, y_mm: np.ndarray, heading: np.ndarray) -> bytes:
        """One message: poses at (x, y) mm, heading rad (about +z), converted to metres."""
        one = self.encode_many([t_ns], np.array([0, x_mm.shape[0]]), x_mm, y_mm, heading)
        return one[0]

    def encode_many(
        self,
        t_ns: Sequence[int],
        cuts: np.ndarray,
        x_mm: np.ndarray,
        y_mm: np.ndarray,
        heading: np.ndarray,
    ) -> pb.Ragged:
        """Several messages at once, in one buffer (valid until the next call): message j
        holds the poses ``cuts[j]:cuts[j + 1]`` of the (R,) arrays, at log time ``t_ns[j]``
        (one compiled pass for all of them: measured in a ``--trace none`` sweep, 16-18 µs a
        run on the log's thread with numpy and a bytes object per message, 6.4 µs with this)."""
        n = x_mm.shape[0]
        if n > self._rec.shape[0]:
            self._rec = _pose_template(n)
        times = np.asarray(t_ns, dtype=np.int64)
        if times.shape[0] and int(times.min()) < 0:
            raise ValueError("pose messages before the log's time 0")
        need = n * _POSE_DTYPE.itemsize + times.shape[0] * (_HEADER_MAX + len(_FRAME_BYTES))
        if self._out.shape[0] < need:
            self._out = np.empty(max(need, 2 * self._out.shape[0]), np.uint8)
        offsets = np.empty(times.shape[0] + 1, np.int64)
        rec = self._rec[:n]
        x, y, h = (np.ascontiguousarray(v, dtype=np.float64) for v in (x_mm, y_mm, heading))
        cuts = np.ascontiguousarray(cuts, dtype=np.int64)
        frame = _FRAME_BYTES
        used = _pose_messages(
            times, cuts, x, y, h, frame, rec, rec.view(np.uint8), self._out, offsets
        )
        return pb.Ragged(self._out[:used], offsets)


_FRAME_BYTES = np.frombuffer(FRAME.encode(), np.uint8)
#: The longest header of a pose message: timestamp (tag, length, two tagged varints of at most
#: 10 and 5 bytes), frame_id's tag and length.
_HEADER_MAX = 2 + 11 + 6 + 2


_POINT_DTYPE = np.dtype(
    [
        ("k", "u1"),
        ("n", "u1"),
        ("tx", "u1"),
        ("x", "<f8"),
        ("ty", "u1"),
        ("y", "<f8"),
        ("tz", "u1"),
        ("z", "<f8"),
    ]
)


def scene_update_many(
    runs: np.ndarray,
    waypoints: tuple[np.ndarray, np.ndarray, np.ndarray],
    labels: dict[str, object],
    controller: str,
    *,
    t_ns: int = 0,
) -> bytes:
    """A ``foxglove.SceneUpdate`` with one line-strip entity per run through its waypoints, for
    N runs at once, with numpy (``tests/logs/test_foxglove_scene.py`` checks it against a plain
    encoding, run by run).

    Args:
        runs: (N,) run ids.
        waypoints: (xy, count, row): the polylines, (P, M, 2) mm and (P,) waypoints each, and
            (N,) each run's row among them.
        labels: metadata of every entity, key -> a string shared by all or (N,) strings.
        controller: picks the line color.
        t_ns: the entities' timestamp, ns.
    """
    ragged = pb.Ragged
    n = int(np.asarray(runs).shape[0])
    xy, count, row = waypoints
    r, g, b = CONTROLLER_COLORS.get(controller, (0.6, 0.6, 0.6))
    rgba = pb.field_double(1, r) + pb.field_double(2, g) + pb.field_double(3, b)
    color = pb.field_bytes(6, rgba + pb.field_double(4, 0.8))
    line_head = pb.field_varint(1, 0) + pb.field_double(3, 2.0) + pb.field_varint(4, 1)
    common = _timestamp(1, t_ns) + pb.field_string(2, FRAME)
    lifetime = pb.field_bytes(4, b"")
    # the points of each polyline (27 bytes each), then gathered per run
    m = xy.shape[1]
    rec = np.zeros((xy.shape[0], m), _POINT_DTYPE)
    rec["k"] = (5 << 3) | pb.WIRE_LEN
    rec["n"] = 27
    rec["tx"] = (1 << 3) | pb.WIRE_I64
    rec["ty"] = (2 << 3) | pb.WIRE_I64
    rec["tz"] = (3 << 3) | pb.WIRE_I64
    rec["x"] = xy[:, :, 0] * MM
    rec["y"] = xy[:, :, 1] * MM
    points = ragged.rows(rec.view(np.uint8).reshape(xy.shape[0], m, -1), count).take(row)
    line = pb.concat([ragged.same(line_head, n), points, ragged.same(color, n)])
    ids = ragged.strings(np.strings.add("run-", np.asarray(runs).astype(np.str_)))
    parts = [ragged.same(common, n), pb.length_delimited(3, ids), ragged.same(lifetime, n)]
    for key, value in labels.items():
        if np.ndim(value) == 0:
            kv = ragged.same(pb.field_string(1, key) + pb.field_string(2, str(value)), n)
        else:
            kv = pb.concat(
                [
                    ragged.same(pb.field_string(1, key), n),
                    pb.length_delimited(2, ragged.strings(value)),
                ]
            )
        parts.append(pb.length_delimited(6, kv))
    parts.append(pb.length_delimited(11, line))
    entities = pb.length_delimited(2, pb.concat(parts))
    return entities.data.tobytes()
