"""MCAP in and out at the record level: a fast chunked writer and a reader that also recovers.

Writer (:class:`McapWriter`). A file is written as the MCAP specification lays it out: magic,
Header, then the data section — Schema, Channel and Metadata records (outside chunks, each
written when it is registered, so even an unfinished file has them before any message that needs
them) and zstd-compressed Chunk records, each followed by its MessageIndex records — then
DataEnd, the summary (Schemas, Channels, Statistics, ChunkIndexes, MetadataIndexes, each group
listed by a SummaryOffset), the Footer and the closing magic. The small records are serialized
by the ``mcap`` package's record classes; the Chunk and Message records, which carry the bulk of
the bytes, are framed here so their payloads are never copied into an intermediate buffer.

Compression runs on a pool of :data:`COMPRESS_THREADS` threads (zstd releases the GIL) and
all file writes on one more thread, in submission order: the simulation thread only frames
messages. A chunk's parts are gathered into a reused buffer and compressed in one call (zstd level
:data:`ZSTD_LEVEL` by default, with the frame's content checksum, so a damaged chunk fails to
decompress instead of yielding wrong numbers), and each chunk's CRC-32 of its records is computed
beside it (zlib, 3.5 GB/s), as is the data section's, so any MCAP reader can validate them.
Each chunk is flushed to the OS as soon as it is
written, so a process killed at any moment leaves every completed chunk readable.

Why not the ``mcap`` package's Writer and reader for the chunks and messages (its record classes
serialize and parse everything else here): on the same records, ``mcap.writer.Writer`` took
1.86x the wall time of :class:`McapWriter` (it compresses at zstd level 3, which it does not let
one change, on the calling thread) and ``mcap.reader.make_reader(f).iter_messages()`` 1.49x that
of :func:`read_chunk` with :func:`iter_messages` (one thread each), on a logged sweep of every
controller (114 MB of messages; ``WPSIM_BENCH_LOG_ROBOT_STEPS=2e6 python -m pytest
bench/bench_logging.py -k mcap_package``, ``package_time_ratio``; on the paper sweep's 17.6 MB:
2.2x and 1.75x; a shared 2-core VM, noisy).

Reader (:func:`open_mcap`). A complete file is read through its summary (chunk indexes say which
channels each chunk holds). A file without a valid footer — truncated, or still being written
when its writer was killed — is refused unless ``recover=True``; then it is scanned record by
record from the start and everything up to the last complete chunk is used. Errors are
:class:`LogError` (a ValueError) and name the file and the problem.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
import threading
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from wpsim.logs import protobuf as pb

MAGIC = b"\x89MCAP0\r\n"
_REC = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<BQHIQQ")  # Message: opcode, length, channel, sequence, log/publish time
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
MESSAGE_HEADER_SIZE = _MSG.size  # bytes before a message's data inside a chunk

#: Default uncompressed chunk size, bytes.
CHUNK_SIZE = 8 << 20
#: Default zstd level: -7, the fastest of zstd's "fast" levels that wpsim allows. On the lean
#: trace's chunks (byte planes of second differences) it measured, against level -1: 1.6x the
#: compression speed and 2.7x the decompression speed, for 12 % larger chunks (ratio 2.81
#: against 3.14; a sweep's log ~18 instead of ~16 bytes per robot-step). Level 1: ratio 3.19,
#: 0.8x the compression speed of -1 (measured on the main job's random sweep log, 275 MB of
#: chunks, CPU time on the project's 2-core VM).
ZSTD_LEVEL = -7
#: zstd's match-finder tables at the fast (negative) levels: a hash table of 2^12 entries
#: (16 KiB: in the core's L1/L2 caches) and a 256 KiB window, instead of 2^13 and 512 KiB. On
#: a sweep's chunks (300 random sharp-turn polylines × 6 controllers, thread CPU, median of 7,
#: the 2-core VM): the full trace's 11 % faster to compress for 0.6 % more bytes, ``--trace
#: none``'s 6 % faster for 1.5 % more. Levels from 1 up keep zstd's own tables.
FAST_HASH_LOG = 12
FAST_WINDOW_LOG = 18
#: Threads compressing chunks (file writes stay on one thread, in order).
COMPRESS_THREADS = 2


class LogError(ValueError):
    """A log file that cannot be read: not MCAP, corrupted, truncated, or not a wpsim log."""


def _serialize(record: object) -> bytes:
    builder = RecordBuilder()
    record.write(builder)  # type: ignore[attr-defined]
    return builder.end()


# --------------------------------------------------------------------------- writer


BLOCK = 4096
_O_DIRECT = getattr(os, "O_DIRECT", 0)


def _aligned(size: int) -> mmap.mmap:
    """A page-aligned anonymous buffer (what O_DIRECT needs) of at least ``size`` bytes."""
    return mmap.mmap(-1, max(BLOCK, -(-size // BLOCK) * BLOCK))


class AppendFile:
    """An append-only file written in whole 4 KiB blocks with ``O_DIRECT`` where the OS and the
    file system allow it, bypassing the page cache (on this project's VMs, filling fresh page
    cache costs more CPU than zstd; direct I/O costs almost none). :meth:`flush` hands the last
    partial block to the kernel through an ordinary descriptor, so everything written before a
    flush survives the death of the process; the next direct write of that block supersedes it
    (Linux keeps the two paths coherent). Without ``O_DIRECT`` it is a plain buffered file.
    """

    def __init__(self, path: str) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._direct: int | None = None
        if _O_DIRECT:
            try:
                self._direct = os.open(path, os.O_WRONLY | _O_DIRECT)
            except OSError:  # e.g. tmpfs: no direct I/O
                self._direct = None
        self._stage = _aligned(16 << 20)
        self._n = 0  # bytes staged
        self._base = 0  # file offset of the staging buffer's first byte (block-aligned)

    def write(self, data: bytes | memoryview) -> None:
        size = len(data) if not isinstance(data, memoryview) else data.nbytes
        if self._n + size > len(self._stage):
            self._write_blocks()
            if self._n + size > len(self._stage):
                bigger = _aligned(self._n + size)
                bigger[: self._n] = self._stage[: self._n]
                self._stage.close()
                self._stage = bigger
        self._stage[self._n : self._n + size] = data
        self._n += size
        if self._n >= (1 << 20):
            self._write_blocks()

    def _write_blocks(self) -> None:
        """Write the staged whole blocks; keep the partial last block staged."""
        whole = (self._n // BLOCK) * BLOCK
        if whole == 0:
            return
        view = memoryview(self._stage)[:whole]
        try:
            if self._direct is not None:
                try:
                    done = os.pwrite(self._direct, view, self._base)
                except OSError:  # the file system refuses direct I/O after all
                    os.close(self._direct)
                    self._direct = None
                    done = 0
                if done != whole:
                    _pwrite_all(self._fd, view[done:], self._base + done)
            else:
                _pwrite_all(self._fd, view, self._base)
        finally:
            view.release()
        rest = self._n - whole
        if rest:
            self._stage.move(0, whole, rest)
        self._n = rest
        self._base += whole

    def flush(self) -> None:
        """Hand everything written so far to the kernel."""
        self._write_blocks()
        if self._n:
            view = memoryview(self._stage)[: self._n]
            try:
                _pwrite_all(self._fd, view, self._base)
            finally:
                view.release()

    def fsync(self) -> None:
        self.flush()
        os.fsync(self._fd)

    def close(self) -> None:
        try:
            self.flush()
        finally:
            if self._direct is not None:
                os.close(self._direct)
                self._direct = None
            if self._fd >= 0:
                os.close(self._fd)
                self._fd = -1
            self._stage.close()


def _pwrite_all(fd: int, view: memoryview, offset: int) -> None:
    while view.nbytes:
        done = os.pwrite(fd, view, offset)
        view = view[done:]
        offset += done


class SerialWorker:
    """Calls run on a thread of their own, one at a time in submission order, with at most
    ``depth`` waiting (:meth:`submit` blocks beyond: the caller never runs far ahead of the
    file). A call that raises is kept in :attr:`error`, and every call after it is skipped;
    the owner raises it on its next call. Threads: a ``ThreadPoolExecutor`` of one, so what is
    submitted is run even when the interpreter exits without :meth:`close`."""

    def __init__(self, name: str, depth: int) -> None:
        self._pool = ThreadPoolExecutor(1, thread_name_prefix=name)
        self._room = threading.BoundedSemaphore(depth)
        self.error: BaseException | None = None

    def submit(self, fn: Callable[..., object], *args: object) -> None:
        self._room.acquire()
        self._pool.submit(self._run, fn, args)

    def _run(self, fn: Callable[..., object], args: tuple) -> None:
        try:
            if self.error is None:
                fn(*args)
        except BaseException as exc:  # handed to the owner's next call
            self.error = exc
        finally:
            self._room.release()

    def drain(self) -> None:
        """Wait until every call submitted so far has run."""
        self._pool.submit(int).result()

    def close(self) -> None:
        """Run what is submitted, then stop the thread."""
        self._pool.shutdown(wait=True)

    def take_error(self) -> BaseException | None:
        error, self.error = self.error, None
        return error


@dataclass(slots=True)
class _Chunk:
    parts: list[bytes | memoryview] = field(default_factory=list)
    size: int = 0
    start: int = 0
    end: int = 0
    count: int = 0
    #: per channel, its messages' (log time, offset) pairs: single pairs, or (k, 2) uint64
    #: arrays of the messages added at once
    index: dict[int, list[tuple[int, int] | np.ndarray]] = field(default_factory=dict)
    releases: list[Callable[[], None]] = field(default_factory=list)


#: A Message record's header: opcode, record length, channel, sequence, log and publish time.
_MSG_DTYPE = np.dtype(
    [
        ("op", "u1"),
        ("len", "<u8"),
        ("channel", "<u2"),
        ("seq", "<u4"),
        ("log", "<u8"),
        ("pub", "<u8"),
    ]
)
assert _MSG_DTYPE.itemsize == MESSAGE_HEADER_SIZE


def _message_index(channel_id: int, entries: list[tuple[int, int] | np.ndarray]) -> bytes:
    """A MessageIndex record (as the ``mcap`` package's ``MessageIndex.write`` lays it out)."""
    pairs = (
        np.concatenate([np.asarray(e, dtype="<u8").reshape(-1, 2) for e in entries])
        if entries
        else np.zeros((0, 2), "<u8")
    )
    body = struct.pack("<HI", channel_id, pairs.nbytes) + pairs.astype("<u8").tobytes()
    return _REC.pack(Opcode.MESSAGE_INDEX, len(body)) + body


def _compression_params(level: int) -> zstandard.ZstdCompressionParameters:
    """zstd's parameters at ``level``, with the smaller tables of :data:`FAST_HASH_LOG` and
    :data:`FAST_WINDOW_LOG` at the fast levels; frames with a checksum and their content size."""
    params = zstandard.ZstdCompressionParameters.from_level(level)
    extra = {}
    if level < 0:
        extra = {
            "hash_log": min(params.hash_log, FAST_HASH_LOG),
            "window_log": min(params.window_log, FAST_WINDOW_LOG),
        }
    return zstandard.ZstdCompressionParameters.from_level(
        level, write_checksum=True, write_content_size=True, **extra
    )


class McapWriter:
    """A chunked, zstd-compressed MCAP writer whose compression and I/O run on worker threads.

    Use as a context manager, or call :meth:`finish` (writes the summary and footer) and
    :meth:`close`. All times are integer nanoseconds.

    Args:
        path: file to create (truncated if it exists).
        chunk_size: a chunk is closed once its uncompressed records reach this size, bytes.
        zstd_level: zstd compression level.
        library: the Header's library string.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = CHUNK_SIZE,
        zstd_level: int = ZSTD_LEVEL,
        library: str = "wpsim",
    ) -> None:
        self.path = os.fspath(path)
        self._file = AppendFile(self.path)
        self._chunk_size = int(chunk_size)
        self._level = int(zstd_level)
        self._compressors = threading.local()
        self._pool = ThreadPoolExecutor(COMPRESS_THREADS, thread_name_prefix="wpsim-zstd")
        self._chunk = _Chunk()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._sequence: dict[int, int] = {}
        self._message_counts: dict[int, int] = {}
        self._message_count = 0
        self._t_min: int | None = None
        self._t_max = 0
        # written by the worker thread only
        self._pos = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._bytes_written = 0
        self._data_crc = 0
        self._data_done = False
        self._worker = SerialWorker("wpsim-mcap-writer", 2 * COMPRESS_THREADS)
        self._finished = False
        self._closed = False
        self._submit(self._write, MAGIC + _serialize(Header(profile="", library=library)))

    # -- worker side

    def _write(self, data: bytes | memoryview) -> None:
        self._file.write(data)
        self._pos += len(data)
        if not self._data_done:  # the data section's CRC: every byte from the magic on
            self._data_crc = zlib.crc32(data, self._data_crc)

    def _write_metadata(self, name: str, record: bytes) -> None:
        index = MetadataIndex(offset=self._pos, length=len(record), name=name)
        self._metadata_indexes.append(index)
        self._write(record)
        self._file.flush()

    def _compress(self, chunk: _Chunk) -> tuple[bytes, int, str]:
        """Compress a chunk's records (on a pool thread): (compressed bytes, CRC-32 of the
        records, compression: "zstd", or "" for a small chunk that zstd does not shrink).

        The parts are gathered with numpy, which releases the GIL while copying, and compressed
        in one call (python-zstandard releases the GIL there; its streaming API does not).
        zlib.crc32 releases it too; measured on a logged sweep's chunks (bench/bench_logging.py,
        ``test_chunk_crc``): 3.5 GB/s, against 0.5-1 GB/s for zstd's fast levels, so the CRC
        adds 15-30 % to the compression's CPU time, ~3 % of a logged sweep's.
        """
        scratch = getattr(self._compressors, "scratch", None)
        if scratch is None or scratch.size < chunk.size:  # reused: no page faults per chunk
            scratch = np.empty(max(chunk.size, self._chunk_size + (1 << 20)), np.uint8)
            self._compressors.scratch = scratch
        records = scratch[: chunk.size]
        pos = 0
        for p in chunk.parts:
            n = p.nbytes if isinstance(p, memoryview) else len(p)
            records[pos : pos + n] = np.frombuffer(p, np.uint8)
            pos += n
        for release in chunk.releases:
            release()
        chunk.parts.clear()
        cctx = getattr(self._compressors, "cctx", None)
        if cctx is None:
            cctx = zstandard.ZstdCompressor(compression_params=_compression_params(self._level))
            self._compressors.cctx = cctx
        crc = zlib.crc32(records)
        data = cctx.compress(records)
        if len(data) >= chunk.size:  # e.g. one small message: stored as it is
            return records.tobytes(), crc, ""
        return data, crc, "zstd"

    def _write_chunk(self, chunk: _Chunk, future: Future, durable: bool) -> None:
        data, crc, kind = future.result()
        pieces = [data]
        compressed = len(data)
        compression = kind.encode()
        body_len = 8 + 8 + 8 + 4 + 4 + len(compression) + 8 + compressed
        start = self._pos
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, body_len, chunk.start, chunk.end, chunk.size, crc)
        self._write(head + _U32.pack(len(compression)) + compression + _U64.pack(compressed))
        for p in pieces:
            if p:
                self._write(p)
        chunk_length = self._pos - start
        offsets = {}
        index_start = self._pos
        for channel_id in sorted(chunk.index):
            offsets[channel_id] = self._pos
            self._write(_message_index(channel_id, chunk.index[channel_id]))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.start,
                message_end_time=chunk.end,
                chunk_start_offset=start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=self._pos - index_start,
                compression=kind,
                compressed_size=compressed,
                uncompressed_size=chunk.size,
            )
        )
        if durable:
            self._file.flush()
        self._bytes_written = self._pos

    # -- caller side
    def _check(self) -> None:
        error = self._worker.take_error()
        if error is not None:
            raise OSError(f"{self.path}: writing failed: {error}") from error
        if self._finished:
            raise RuntimeError(f"{self.path}: the writer is finished")

    def _submit(self, fn: Callable[..., object], *args: object) -> None:
        self._check()
        self._worker.submit(fn, *args)

    @property
    def bytes_written(self) -> int:
        """Bytes written to the file so far (updated as chunks are written)."""
        return self._bytes_written

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._submit(self._write, _serialize(schema))
        return schema.id

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels.append(channel)
        self._sequence[channel.id] = 0
        self._submit(self._write, _serialize(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written (and flushed) at once, outside chunks."""
        record = _serialize(Metadata(name=name, metadata=dict(data)))
        self._submit(self._write_metadata, name, record)

    def add_metadata_record(self, name: str, record: bytes) -> None:
        """A Metadata record serialized by the caller (opcode, length, name, map), written at
        once, outside chunks, and listed in the summary's metadata index under ``name``."""
        self._submit(self._write_metadata, name, record)

    def add_message(
        self,
        channel_id: int,
        log_time: int,
        parts: Sequence[bytes | memoryview],
        *,
        release: Callable[[], None] | None = None,
    ) -> None:
        """Append a message whose data is ``parts`` (bytes-like, concatenated) to the chunk.

        The parts are not copied: they must stay unchanged until ``release`` is called (on the
        worker thread, once the chunk is compressed). Log times must not decrease from one
        message to the next, whatever the channel (so chunks' time ranges never overlap and the
        file replays in order: ``mcap doctor`` warns otherwise); ValueError if one does.
        """
        self._check()
        if log_time < self._t_max or log_time < 0:
            raise ValueError(
                f"message log time {log_time} ns is before the last one ({self._t_max} ns): "
                "log times must not decrease (MCAP readers replay a file in time order)"
            )
        chunk = self._chunk
        if chunk.size >= self._chunk_size:
            self.close_chunk()
            chunk = self._chunk
        length = sum(p.nbytes if isinstance(p, memoryview) else len(p) for p in parts)
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        header = _MSG.pack(
            Opcode.MESSAGE, 2 + 4 + 8 + 8 + length, channel_id, seq, log_time, log_time
        )
        chunk.index.setdefault(channel_id, []).append((log_time, chunk.size))
        chunk.parts.append(header)
        chunk.parts.extend(parts)
        chunk.size += len(header) + length
        if chunk.count == 0:
            chunk.start = chunk.end = log_time
        else:
            chunk.start = min(chunk.start, log_time)
            chunk.end = max(chunk.end, log_time)
        chunk.count += 1
        if release is not None:
            chunk.releases.append(release)
        self._message_count += 1
        self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + 1
        self._t_min = log_time if self._t_min is None else min(self._t_min, log_time)
        self._t_max = max(self._t_max, log_time)

    def add_messages(
        self, channel_id: int, log_times: np.ndarray, data: np.ndarray, offsets: np.ndarray
    ) -> None:
        """Append N messages of one channel at once: message i at ``log_times[i]`` holding
        ``data[offsets[i]:offsets[i + 1]]`` (``data`` uint8, ``offsets`` (N + 1,)). The same
        records, chunks and index as N calls of :meth:`add_message` (a chunk is closed where
        one of them would close it); the header of every message is built with numpy."""
        self._check()
        times = np.asarray(log_times, dtype=np.int64)
        n = times.shape[0]
        if n == 0:
            return
        if times[0] < self._t_max or (np.diff(times) < 0).any() or times[0] < 0:
            raise ValueError(
                "message log times must not decrease (MCAP readers replay a file in time order)"
            )
        data = np.ascontiguousarray(data, dtype=np.uint8)
        offsets = np.asarray(offsets, dtype=np.int64)
        lengths = np.diff(offsets)
        sizes = MESSAGE_HEADER_SIZE + lengths
        pos = 0
        while pos < n:
            if self._chunk.size >= self._chunk_size:
                self.close_chunk()
            chunk = self._chunk
            rest = sizes[pos:]
            before = chunk.size + np.cumsum(rest) - rest  # the chunk's size before each one
            k = max(1, int(np.searchsorted(before, self._chunk_size, side="left")))
            end = pos + k
            seq0 = self._sequence[channel_id]
            self._sequence[channel_id] = seq0 + k
            head = np.empty(k, _MSG_DTYPE)
            head["op"] = Opcode.MESSAGE
            head["len"] = 2 + 4 + 8 + 8 + lengths[pos:end]
            head["channel"] = channel_id
            head["seq"] = np.arange(seq0, seq0 + k)
            head["log"] = times[pos:end]
            head["pub"] = times[pos:end]
            # header i then body i, for each message: one compiled gather (pb.concat); 263
            # pose messages of ~10 kB took 0.23 ms with a slice each, 2 000 of 200 bytes 0.34
            # ms with a byte mask, against 0.14 and 0.06 ms this way
            heads = pb.Ragged.of(head.view(np.uint8), np.full(k, MESSAGE_HEADER_SIZE, np.int64))
            records = pb.concat([heads, pb.Ragged(data, offsets[pos : end + 1])])
            out = records.data
            starts = records.offsets[:-1]  # where each record starts in ``out``
            entries = np.stack([times[pos:end], chunk.size + starts], axis=1).astype(np.uint64)
            chunk.index.setdefault(channel_id, []).append(entries)
            chunk.parts.append(memoryview(out))
            if chunk.count == 0:
                chunk.start = int(times[pos])
                chunk.end = int(times[end - 1])
            else:
                chunk.start = min(chunk.start, int(times[pos]))
                chunk.end = max(chunk.end, int(times[end - 1]))
            chunk.size += out.shape[0]
            chunk.count += k
            self._message_count += k
            self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + k
            t_lo = int(times[pos])
            self._t_min = t_lo if self._t_min is None else min(self._t_min, t_lo)
            self._t_max = max(self._t_max, int(times[end - 1]))
            pos = end

    def close_chunk(self, durable: bool = True) -> None:
        """Hand the current chunk to the worker (compressed and written in the background).

        ``durable``: once written, the chunk and everything before it are handed to the OS
        (:meth:`AppendFile.flush`), so they survive the death of this process. With False the
        chunk's last partial 4 KiB block stays staged until the next durable chunk (or until
        1 MiB more is staged): for chunks that no reader needs on their own before a later
        one is written (a sweep's trace and poses, before the metrics that complete its runs).
        Each flush makes the next direct write of that block go through the page cache: a
        flush per 90 kB chunk costs 95 µs of the writer's CPU against 12 µs staged
        (``AppendFile``, 3 000 chunks, the 2-core VM).
        """
        if self._chunk.count:
            chunk, self._chunk = self._chunk, _Chunk()
            self._check()
            future = self._pool.submit(self._compress, chunk)
            self._submit(self._write_chunk, chunk, future, durable)

    def flush(self) -> None:
        """Close the current chunk and wait until everything so far is written to the OS."""
        self.close_chunk()
        self._submit(self._file.flush)
        self._worker.drain()
        self._check()

    def finish(self) -> None:
        """Write the last chunk, DataEnd, the summary and the footer (the file is complete)."""
        if self._finished:
            return
        self.flush()
        self._finished = True
        self._worker.close()
        self._pool.shutdown()
        if self._worker.error is not None:
            error = self._worker.error
            raise OSError(f"{self.path}: writing failed: {error}") from error
        self._write(_serialize(DataEnd(data_section_crc=self._data_crc)))
        self._data_done = True
        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []

        def group(opcode: int, records: Sequence[object]) -> None:
            start = builder.count
            for r in records:
                r.write(builder)  # type: ignore[attr-defined]
            if builder.count > start:
                offsets.append(SummaryOffset(opcode, summary_start + start, builder.count - start))

        stats = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._t_min or 0,
            message_end_time=self._t_max,
            channel_message_counts=dict(sorted(self._message_counts.items())),
        )
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for o in offsets:
            o.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self._write(summary)
        self._write(_serialize(Footer(summary_start, summary_offset_start, crc)) + MAGIC)
        self._file.flush()
        self._file.fsync()
        self._bytes_written = self._pos

    def close(self) -> None:
        """Stop the worker and close the file (without finishing it if :meth:`finish` was not
        called: the file is then a valid but unfinished MCAP prefix)."""
        if self._closed:
            return
        self._closed = True
        if not self._finished:
            self._finished = True
            self._worker.close()
            self._pool.shutdown()
        self._file.close()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        try:
            if exc_type is None:
                self.finish()
        finally:
            self.close()


# --------------------------------------------------------------------------- reader


@dataclass(frozen=True, slots=True)
class ChunkRef:
    """Where one chunk is: its record offset, its compressed payload and which channels it holds
    (None when unknown)."""

    offset: int
    data_offset: int
    compressed_size: int
    uncompressed_size: int
    compression: str
    start: int
    end: int
    channels: frozenset[int] | None
    crc: int = 0


@dataclass(slots=True)
class McapFile:
    """What :func:`open_mcap` found in a file.

    Attributes:
        path: the file.
        schemas: id -> Schema record; channels: id -> Channel record.
        metadata: (name, key/values) of each Metadata record, in file order.
        chunks: the chunks, in file order.
        complete: True if the file has a valid summary and footer.
        end: offset where the readable data ends (the file size when complete).
        problem: for a recovered file, why the scan stopped (None when complete).
        message_counts: channel id -> messages (from the summary; None when recovered).
    """

    path: str
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    metadata: list[tuple[str, dict[str, str]]]
    chunks: list[ChunkRef]
    complete: bool
    end: int
    problem: str | None = None
    message_counts: dict[int, int] | None = None


def _read_exact(f: io.BufferedReader, n: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise EOFError
    return data


def _parse_chunk_header(body: bytes, path: str, offset: int) -> tuple[int, int, int, str, int, int]:
    """(start, end, uncompressed size, compression, records length, CRC) of a Chunk record
    body (only its first bytes are needed)."""
    try:
        start, end, usize, crc = struct.unpack_from("<QQQI", body, 0)
        (clen,) = _U32.unpack_from(body, 28)
        compression = body[32 : 32 + clen].decode()
        (rlen,) = _U64.unpack_from(body, 32 + clen)
    except (struct.error, UnicodeDecodeError):
        raise LogError(
            f"{path}: corrupted: the chunk record at byte {offset} is malformed"
        ) from None
    return start, end, usize, compression, rlen, crc


def open_mcap(path: str | os.PathLike[str], *, recover: bool = False) -> McapFile:
    """Index an MCAP file: schemas, channels, metadata and chunks.

    Args:
        path: the file.
        recover: read a file without a valid summary/footer (truncated, or left by a killed
            writer) by scanning it from the start, up to its last complete record.

    Raises:
        LogError: not an MCAP file; corrupted (summary or record structure); truncated or
            unfinished and ``recover`` is False.
        FileNotFoundError / IsADirectoryError: as ``open`` raises them.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(8)
        if head != MAGIC:
            what = "an empty file" if size == 0 else "it does not start with the MCAP magic bytes"
            raise LogError(f"{path}: not an MCAP file ({what})")
        footer_ok = False
        if size >= 8 + _FOOTER_SIZE + 8:
            f.seek(size - 8 - _FOOTER_SIZE)
            tail = f.read(_FOOTER_SIZE + 8)
            footer_ok = tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER
        if footer_ok:
            return _open_complete(f, path, size, tail)
        if not recover:
            raise LogError(
                f"{path}: truncated or unfinished MCAP file (no footer at its end: the writer "
                "did not finish it); read it with recover=True (wpsim aggregate --recover) to "
                "use its complete chunks"
            )
        return _scan(f, path, size)


def _open_complete(f: io.BufferedReader, path: str, size: int, tail: bytes) -> McapFile:
    (footer_len,) = _U64.unpack_from(tail, 1)
    summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
    footer_at = size - 8 - _FOOTER_SIZE
    if (
        footer_len != 20
        or summary_start > footer_at
        or (summary_offset_start and not summary_start <= summary_offset_start <= footer_at)
    ):
        raise LogError(f"{path}: corrupted: the footer points outside the file")
    if summary_start == 0:
        # A valid file without a summary: fall back to a scan, which reads it all.
        mf = _scan(f, path, size)
        if mf.problem is not None:
            raise LogError(f"{path}: corrupted: {mf.problem}")
        mf.complete = True
        return mf
    f.seek(summary_start)
    summary = f.read(footer_at - summary_start)
    if summary_crc:
        crc = zlib.crc32(summary)
        crc = zlib.crc32(tail[: 1 + 8 + 8 + 8], crc)
        if crc != summary_crc:
            raise LogError(f"{path}: corrupted: the summary section fails its CRC check")
    schemas, channels, chunk_indexes, metadata_indexes, counts = _read_summary(summary, path)
    metadata = [_read_metadata(f, path, size, mi) for mi in metadata_indexes]
    chunks = [_chunk_ref(f, path, size, ci) for ci in chunk_indexes]
    chunks.sort(key=lambda c: c.offset)
    return McapFile(path, schemas, channels, metadata, chunks, True, size, None, counts)


def _read_summary(
    summary: bytes, path: str
) -> tuple[
    dict[int, Schema],
    dict[int, Channel],
    list[ChunkIndex],
    list[MetadataIndex],
    dict[int, int] | None,
]:
    """The summary section's schemas, channels, chunk and metadata indexes and message counts
    (None without a Statistics record)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    chunk_indexes: list[ChunkIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    counts: dict[int, int] | None = None
    stream = ReadDataStream(io.BytesIO(summary))
    try:
        while stream.count < len(summary):
            opcode = stream.read1()
            length = stream.read8()
            start = stream.count
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                _read_definition(opcode, stream, schemas, channels, [])
            elif opcode == Opcode.CHUNK_INDEX:
                chunk_indexes.append(ChunkIndex.read(stream))
            elif opcode == Opcode.METADATA_INDEX:
                metadata_indexes.append(MetadataIndex.read(stream))
            elif opcode == Opcode.STATISTICS:
                counts = dict(Statistics.read(stream).channel_message_counts)
            rest = length - (stream.count - start)
            if rest < 0:
                raise ValueError("record overruns its length")
            stream.read(rest)
    except Exception as exc:
        raise LogError(f"{path}: corrupted: the summary section is malformed ({exc})") from None
    return schemas, channels, chunk_indexes, metadata_indexes, counts


def _read_definition(
    opcode: int,
    stream: ReadDataStream,
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    metadata: list[tuple[str, dict[str, str]]],
) -> None:
    """Read the body of a Schema, Channel or Metadata record (``opcode``) into ``schemas``,
    ``channels`` or ``metadata``."""
    if opcode == Opcode.SCHEMA:
        s = Schema.read(stream)
        schemas[s.id] = s
    elif opcode == Opcode.CHANNEL:
        c = Channel.read(stream)
        channels[c.id] = c
    else:
        m = Metadata.read(stream)
        metadata.append((m.name, dict(m.metadata)))


def _read_metadata(
    f: io.BufferedReader, path: str, size: int, mi: MetadataIndex
) -> tuple[str, dict[str, str]]:
    """(name, key/values) of the Metadata record a metadata index points to."""
    if mi.offset + mi.length > size or mi.length < 9:
        raise LogError(f"{path}: corrupted: a metadata index points outside the file")
    f.seek(mi.offset)
    try:
        rec = _read_exact(f, mi.length)
        if rec[0] != Opcode.METADATA:
            raise ValueError
        m = Metadata.read(ReadDataStream(io.BytesIO(rec[9:])))
    except Exception:
        raise LogError(
            f"{path}: corrupted: no metadata record at byte {mi.offset} as its index says"
        ) from None
    return m.name, dict(m.metadata)


def _chunk_ref(f: io.BufferedReader, path: str, size: int, ci: ChunkIndex) -> ChunkRef:
    """The chunk a chunk index points to, its record header read and checked against the file."""
    if ci.chunk_start_offset >= size:
        raise LogError(f"{path}: corrupted: a chunk index points outside the file")
    f.seek(ci.chunk_start_offset)
    try:
        rec = _read_exact(f, 9 + 64)
    except EOFError:
        raise LogError(
            f"{path}: corrupted: the chunk at byte {ci.chunk_start_offset} is past the end"
        ) from None
    if rec[0] != Opcode.CHUNK:
        raise LogError(
            f"{path}: corrupted: no chunk record at byte {ci.chunk_start_offset} as the "
            "chunk index says"
        )
    _start, _end, usize, compression, rlen, crc = _parse_chunk_header(
        rec[9:], path, ci.chunk_start_offset
    )
    data_offset = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(compression) + 8
    if data_offset + rlen > size:
        raise LogError(
            f"{path}: corrupted: the chunk at byte {ci.chunk_start_offset} runs past the end"
        )
    return ChunkRef(
        offset=ci.chunk_start_offset,
        data_offset=data_offset,
        compressed_size=rlen,
        uncompressed_size=usize,
        compression=compression,
        start=ci.message_start_time,
        end=ci.message_end_time,
        channels=frozenset(ci.message_index_offsets) or None,
        crc=crc,
    )


def _scan(f: io.BufferedReader, path: str, size: int) -> McapFile:
    """Read the data section record by record; stop at the first incomplete or bad record."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: list[tuple[str, dict[str, str]]] = []
    chunks: list[ChunkRef] = []
    pending: dict | None = None  # the last chunk, until its message indexes are read
    pos = 8
    problem: str | None = None

    def close_pending() -> None:
        nonlocal pending
        if pending is not None:
            chans = pending.pop("channels")
            chunks.append(ChunkRef(**pending, channels=frozenset(chans) if chans else None))
            pending = None

    f.seek(pos)
    while True:
        head = f.read(9)
        if len(head) == 0:
            problem = f"the file ends at byte {pos} without a DataEnd record"
            break
        if len(head) < 9:
            problem = f"the file ends inside a record header at byte {pos}"
            break
        opcode, length = _REC.unpack(head)
        if pos + 9 + length > size:
            problem = f"the file ends inside a record at byte {pos} (truncated)"
            break
        if opcode == Opcode.CHUNK:
            body = f.read(min(length, 64))
            start, end, usize, compression, rlen, crc = _parse_chunk_header(body, path, pos)
            data_offset = pos + 9 + 8 + 8 + 8 + 4 + 4 + len(compression) + 8
            if data_offset + rlen > pos + 9 + length:
                problem = f"the chunk record at byte {pos} is malformed"
                break
            close_pending()
            pending = {
                "offset": pos,
                "data_offset": data_offset,
                "compressed_size": rlen,
                "uncompressed_size": usize,
                "crc": crc,
                "compression": compression,
                "start": start,
                "end": end,
                "channels": set(),
            }
        elif opcode == Opcode.MESSAGE_INDEX:
            body = f.read(2)
            if pending is not None and len(body) == 2:
                pending["channels"].add(struct.unpack("<H", body)[0])
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
            close_pending()
            body = f.read(length)
            try:
                _read_definition(
                    opcode, ReadDataStream(io.BytesIO(body)), schemas, channels, metadata
                )
            except Exception:
                problem = f"the record at byte {pos} is malformed"
                break
        elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
            close_pending()
            pos += 9 + length
            problem = None if opcode == Opcode.DATA_END else "the data section ends at the footer"
            break
        elif opcode == Opcode.HEADER:
            pass
        elif opcode == Opcode.MESSAGE:
            problem = f"message record outside a chunk at byte {pos}: wpsim writes none"
            break
        else:
            close_pending()
        pos += 9 + length
        f.seek(pos)
    close_pending()
    return McapFile(path, schemas, channels, metadata, chunks, False, pos, problem, None)


# --------------------------------------------------------------------------- chunks


#: The largest chunk wpsim decompresses, bytes (it writes 8 MB ones), and the largest ratio of
#: decompressed to compressed size it believes: a header claiming more is corrupted (so a lying
#: length never makes the reader allocate more than a bounded multiple of the file).
MAX_CHUNK_BYTES = 1 << 30
MAX_RATIO = 4096


def read_chunk(fd: int, path: str, chunk: ChunkRef) -> bytes:
    """The decompressed records of ``chunk`` (``fd`` an open descriptor of the file).

    Integrity: a zstd chunk whose frame has a content checksum (wpsim writes them) is checked
    by zstd as it decompresses; any other chunk by its CRC-32 when the header has one (the
    chunk CRC of a zstd chunk is left to other readers: checking it too would cost ~30 % more
    per chunk, measured in bench/bench_logging.py). Thread-safe (positional reads); zstd
    releases the GIL, so chunks decompress in parallel.
    """
    where = f"{path}: corrupted: the chunk at byte {chunk.offset}"
    limit = min(MAX_CHUNK_BYTES, MAX_RATIO * chunk.compressed_size + 4096)
    if chunk.uncompressed_size > limit:
        raise LogError(
            f"{where} claims {chunk.uncompressed_size} bytes uncompressed from "
            f"{chunk.compressed_size}: implausible"
        )
    data = os.pread(fd, chunk.compressed_size, chunk.data_offset)
    if len(data) != chunk.compressed_size:
        raise LogError(f"{path}: truncated: the chunk at byte {chunk.offset} is cut short")
    checked = False
    if chunk.compression == "zstd":
        try:
            params = zstandard.get_frame_parameters(data)
            if params.content_size not in (chunk.uncompressed_size, zstandard.CONTENTSIZE_UNKNOWN):
                raise LogError(
                    f"{where}: its zstd frame holds {params.content_size} bytes, its header "
                    f"says {chunk.uncompressed_size}"
                )
            checked = bool(params.has_checksum)
            out = zstandard.ZstdDecompressor().decompress(
                data, max_output_size=chunk.uncompressed_size
            )
        except zstandard.ZstdError as exc:
            raise LogError(f"{where} does not decompress ({exc})") from None
    elif chunk.compression == "":
        out = bytes(data)
    elif chunk.compression == "lz4":
        try:
            import lz4.frame
        except ImportError:  # pragma: no cover - mcap depends on lz4
            raise LogError(f"{path}: chunk compression lz4 needs the lz4 package") from None
        try:
            out = lz4.frame.decompress(data)
        except RuntimeError as exc:
            raise LogError(f"{where} does not decompress ({exc})") from None
    else:
        raise LogError(
            f"{path}: the chunk at byte {chunk.offset} uses compression {chunk.compression!r}, "
            "which wpsim cannot read (zstd, lz4 or none)"
        )
    if len(out) != chunk.uncompressed_size:
        raise LogError(
            f"{where} decompresses to {len(out)} bytes, its header says {chunk.uncompressed_size}"
        )
    if not checked and chunk.crc and zlib.crc32(out) != chunk.crc:
        raise LogError(f"{where} fails its CRC check")
    return out


def iter_messages(data: bytes, path: str, chunk: ChunkRef) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(channel id, log time, data start, data end)`` for each message of a chunk's
    decompressed records (other records are skipped)."""
    pos = 0
    n = len(data)
    while pos < n:
        if pos + 9 > n:
            raise LogError(
                f"{path}: corrupted: a record in the chunk at byte {chunk.offset} is cut"
            )
        opcode, length = _REC.unpack_from(data, pos)
        end = pos + 9 + length
        if end > n:
            raise LogError(
                f"{path}: corrupted: a record in the chunk at byte {chunk.offset} overruns it"
            )
        if opcode == Opcode.MESSAGE:
            if length < 22:
                raise LogError(f"{path}: corrupted: a message in the chunk at byte {chunk.offset}")
            channel_id, _seq, log_time = struct.unpack_from("<HIQ", data, pos + 9)
            yield channel_id, log_time, pos + MESSAGE_HEADER_SIZE, end
        pos = end
