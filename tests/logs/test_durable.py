"""What survives the writer's process: a durable chunk (the default) hands it and every chunk
before it to the OS once written, so a reader of the unfinished file sees them all; chunks
closed with ``durable=False`` (a sweep's trace and poses) may stay staged until then."""

from __future__ import annotations

import os
from pathlib import Path

from wpsim.logs.mcapio import McapWriter, iter_messages, open_mcap, read_chunk


def _seen(path: Path) -> list[bytes]:
    """The message bodies an independent reader finds in the file as it is on disk now."""
    if path.stat().st_size == 0:  # nothing handed to the OS yet, not even the magic
        return []
    mf = open_mcap(path, recover=True)
    out = []
    fd = os.open(path, os.O_RDONLY)
    try:
        for chunk in mf.chunks:
            data = read_chunk(fd, str(path), chunk)
            out += [data[a:b] for _, _, a, b in iter_messages(data, str(path), chunk)]
    finally:
        os.close(fd)
    return out


def test_a_durable_chunk_brings_every_chunk_before_it_to_the_os(tmp_path: Path) -> None:
    path = tmp_path / "d.mcap"
    w = McapWriter(path)
    try:
        sid = w.register_schema("s", "protobuf", b"")
        cid = w.register_channel("/t", "protobuf", sid)
        bodies = []
        for i in range(12):  # chunks of sizes that leave partial 4 KiB blocks behind
            body = bytes([i]) * (1000 + 3779 * i)
            bodies.append(body)
            w.add_message(cid, i, [body])
            w.close_chunk(durable=False)
        w._worker.drain()
        staged = _seen(path)
        assert staged == bodies[: len(staged)]  # a prefix of whole chunks, never a torn one
        last = b"complete" * 10
        w.add_message(cid, 12, [last])
        w.close_chunk()  # durable
        w._worker.drain()
        assert _seen(path) == [*bodies, last]
    finally:
        w.close()
