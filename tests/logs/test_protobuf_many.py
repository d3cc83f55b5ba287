"""The batch encoders of :mod:`wpsim.logs.protobuf` (compiled varints and concatenation) against
the one-message encoder and plain Python bytes."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from wpsim.logs import protobuf as pb

raggeds = st.integers(0, 6).flatmap(
    lambda n: st.lists(st.lists(st.binary(max_size=40), min_size=n, max_size=n), max_size=5)
)


def _ragged(strings: list[bytes]) -> pb.Ragged:
    data = np.frombuffer(b"".join(strings), np.uint8)
    return pb.Ragged.of(data, np.array([len(s) for s in strings], np.int64))


@given(raggeds, st.integers(0, 3))
def test_concat_joins_string_i_of_every_part(parts: list[list[bytes]], skip: int) -> None:
    """String i of the result is string i of each part, in order (parts that are views into a
    larger buffer, as ``take`` and slices make them, included)."""
    if not parts:
        return
    n = len(parts[0])
    made = []
    for strings in parts:
        padded = _ragged([b"x" * skip, *strings])  # the part starts past a first string
        made.append(pb.Ragged(padded.data, padded.offsets[1:]))
    got = pb.concat(made)
    assert got.n == n
    assert [got[i] for i in range(n)] == [b"".join(p[i] for p in parts) for i in range(n)]


@given(st.lists(st.integers(-(2**63), 2**64 - 1), max_size=50))
def test_varints_are_the_one_value_encoder(values: list[int]) -> None:
    """Every value's varint, negative int64 as its two's complement, as :func:`pb.varint`."""
    arr = np.array([v - 2**64 if v >= 2**63 else v for v in values], np.int64)
    got = pb._varints(arr)
    assert [got[i] for i in range(got.n)] == [pb.varint(int(v)) for v in arr]


MESSAGE = pb.MessageType(
    "test.Mixed",
    (
        pb.Field("id", 1, "uint32", False),
        pb.Field("name", 2, "string", False),
        pb.Field("x", 3, "double", False),
        pb.Field("values", 4, "double", True),
        pb.Field("tags", 5, "string", True),
        pb.Field("big", 6, "int64", False),
    ),
)


@given(
    st.lists(
        st.tuples(
            st.integers(0, 2**32 - 1),
            st.text(max_size=8),
            st.floats(allow_nan=False),
            st.integers(-(2**63), 2**63 - 1),
        ),
        max_size=8,
    ),
    st.lists(st.floats(allow_nan=False), max_size=3),
)
def test_encode_many_is_encode_message_by_message(
    rows: list[tuple[int, str, float, int]], values: list[float]
) -> None:
    """N messages at once (per-message scalars, strings, a repeated double of the same length
    in each, a shared repeated string) are the N messages :func:`pb.encode` makes."""
    n = len(rows)
    columns = {
        "id": np.array([r[0] for r in rows], np.int64),
        "name": np.array([r[1] for r in rows], np.str_),
        "x": np.array([r[2] for r in rows], np.float64),
        "values": np.tile(np.array(values, np.float64), (n, 1)),
        "tags": ["a", "bc"],
        "big": np.array([r[3] for r in rows], np.int64),
    }
    got = pb.encode_many(MESSAGE, columns, n)
    want = [
        pb.encode(
            MESSAGE,
            {
                "id": r[0],
                "name": r[1],
                "x": r[2],
                "values": values,
                "tags": ["a", "bc"],
                "big": r[3],
            },
        )
        for r in rows
    ]
    assert [got[i] for i in range(n)] == want
