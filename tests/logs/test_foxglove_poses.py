"""The ``foxglove.PosesInFrame`` messages of a hand-over (:meth:`wpsim.logs.foxglove.PoseEncoder.
encode_many`, compiled into one buffer) as the official protobuf class reads them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wpsim.logs import foxglove

finite = st.floats(-1e7, 1e7, allow_nan=False)


@given(
    st.lists(
        st.tuples(
            st.integers(0, 2**42),  # log time, ns: from 0 to ~73 min, multi-byte varints
            st.lists(st.tuples(finite, finite, st.floats(-200.0, 200.0)), max_size=5),
        ),
        max_size=6,
    ),
    st.integers(1, 8),
)
def test_pose_messages_decode_to_the_poses_given(
    messages: list[tuple[int, list[tuple[float, float, float]]]], capacity: int
) -> None:
    """Message j holds, at time t_j, every pose given for it (none is an empty message): (x, y)
    in metres, z = 0, and the quaternion about +z of the heading, libm's sin and cos of its half,
    bit for bit; a buffer smaller than the poses grows."""
    pytest.importorskip("google.protobuf")
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

    poses = [p for _, ps in messages for p in ps]
    x, y, h = (np.array([p[i] for p in poses], dtype=np.float64) for i in range(3))
    cuts = np.cumsum([0] + [len(ps) for _, ps in messages])
    encoder = foxglove.PoseEncoder(capacity)
    got = encoder.encode_many([t for t, _ in messages], cuts, x, y, h)
    assert got.n == len(messages)
    for j, (t_ns, ps) in enumerate(messages):
        msg = PosesInFrame.FromString(got[j])
        assert msg.timestamp.seconds * 10**9 + msg.timestamp.nanos == t_ns
        assert msg.timestamp.nanos < 10**9
        assert msg.frame_id == foxglove.FRAME
        assert len(msg.poses) == len(ps)
        for pose, (px, py, ph) in zip(msg.poses, ps, strict=True):
            assert (pose.position.x, pose.position.y, pose.position.z) == (
                px * foxglove.MM,
                py * foxglove.MM,
                0.0,
            )
            q = pose.orientation
            assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, math.sin(0.5 * ph), math.cos(0.5 * ph))


def test_one_pose_message_is_the_first_of_many() -> None:
    encoder = foxglove.PoseEncoder(2)
    x, y, h = np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([0.5, -0.5])
    one = encoder.encode(1_500_000_000, x, y, h)
    many = encoder.encode_many([1_500_000_000], np.array([0, 2]), x, y, h)
    assert one == many[0]


def test_pose_messages_before_time_zero_are_refused() -> None:
    with pytest.raises(ValueError, match="before the log's time 0"):
        foxglove.PoseEncoder(1).encode(-1, np.zeros(1), np.zeros(1), np.zeros(1))
