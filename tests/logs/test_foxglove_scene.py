"""The batch's ``foxglove.SceneUpdate`` (:func:`wpsim.logs.foxglove.scene_update_many`, built
with numpy for a whole batch) against a plain encoding of the same message, run by run, and as
the official protobuf classes read it."""

from __future__ import annotations

import numpy as np
import pytest

from wpsim.logs import foxglove
from wpsim.logs import protobuf as pb


def _points(number: int, xy_mm: np.ndarray) -> bytes:
    """Repeated ``foxglove.Point3`` field ``number`` for (M, 2) points in mm (z = 0), in m."""
    out = b""
    for x, y in xy_mm:
        point = pb.field_double(1, x * foxglove.MM) + pb.field_double(2, y * foxglove.MM)
        out += pb.field_bytes(number, point + pb.field_double(3, 0.0))
    return out


def scene_update(
    runs: list[int],
    waypoints: list[np.ndarray],
    labels: list[dict[str, str]],
    controller: str,
    t_ns: int,
) -> bytes:
    """The SceneUpdate, one entity after the other, field by field."""
    r, g, b = foxglove.CONTROLLER_COLORS.get(controller, (0.6, 0.6, 0.6))
    rgba = pb.field_double(1, r) + pb.field_double(2, g) + pb.field_double(3, b)
    color = pb.field_bytes(6, rgba + pb.field_double(4, 0.8))
    # LINE_STRIP, 2 px thick, scale invariant
    line_head = pb.field_varint(1, 0) + pb.field_double(3, 2.0) + pb.field_varint(4, 1)
    sec, nsec = divmod(t_ns, 1_000_000_000)
    stamp = pb.field_bytes(1, pb.field_varint(1, sec) + pb.field_varint(2, nsec))
    common = stamp + pb.field_string(2, foxglove.FRAME)
    lifetime = pb.field_bytes(4, b"")  # zero: the entity stays until replaced
    out = b""
    for run, wp, meta in zip(runs, waypoints, labels, strict=True):
        line = line_head + _points(5, wp) + color
        entity = common + pb.field_string(3, f"run-{run}") + lifetime
        for key, value in meta.items():
            entity += pb.field_bytes(6, pb.field_string(1, key) + pb.field_string(2, value))
        entity += pb.field_bytes(11, line)
        out += pb.field_bytes(2, entity)
    return out


@pytest.mark.parametrize("controller", ["new", "someone:Else"])
def test_scene_update_many_is_the_plain_encoding(controller: str) -> None:
    rng = np.random.default_rng(3)
    count = np.array([2, 5, 3])  # waypoints of each of 3 polylines, padded to 5
    xy = rng.uniform(-4000.0, 4000.0, (3, 5, 2))
    row = np.array([2, 0, 1, 1, 0])  # each run's polyline
    runs = np.array([7, 8, 9, 10, 1234])
    scenario = np.array(["random", "paper", "random", "random", "paper"])
    got = foxglove.scene_update_many(
        runs,
        (xy, count, row),
        {"scenario": scenario, "controller": controller},
        controller,
        t_ns=3_000_000_123,
    )
    want = scene_update(
        [int(r) for r in runs],
        [xy[j, : count[j]] for j in row],
        [{"scenario": str(s), "controller": controller} for s in scenario],
        controller,
        3_000_000_123,
    )
    assert got == want
    scene_pb2 = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2")
    msg = scene_pb2.SceneUpdate.FromString(got)
    assert [e.id for e in msg.entities] == [f"run-{r}" for r in runs]
    for e, j in zip(msg.entities, row, strict=True):
        (line,) = e.lines
        assert [(p.x, p.y) for p in line.points] == [
            (x * foxglove.MM, y * foxglove.MM) for x, y in xy[j, : count[j]]
        ]
        assert (e.timestamp.seconds, e.timestamp.nanos) == (3, 123)
