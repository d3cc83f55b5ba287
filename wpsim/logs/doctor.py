"""An independent structural check of an MCAP file: the checks of ``mcap doctor`` (the Go CLI of
the MCAP project), done with the official ``mcap`` Python package's readers, not wpsim's.

``python -m wpsim.logs.doctor FILE...`` prints one line per finding and a summary line per
file; exit status 1 if any file has an error or a warning. :func:`examine` returns the findings.

What is checked (each as ``mcap doctor`` does, a finding being an error unless marked warning):

- the records, read in file order by ``mcap.stream_reader.StreamReader`` with CRC validation:
  every chunk's CRC of its records and the data section's CRC in DataEnd; a non-zero CRC is
  required (a zero, "not computed", is a warning here: wpsim always computes them);
- the Header's library is set (warning); schema id 0 is not used; no schema or channel is
  defined twice in the data section differently (warning if twice identically); every message's
  channel is defined before it;
- message log times never decrease in file order, whatever the channel (``mcap doctor`` warns,
  and errors with ``--strict-message-order``); so chunks' time ranges cannot overlap;
- each chunk's message_start_time / message_end_time equal its messages' earliest and latest
  log times; each message has an entry in its chunk's MessageIndex for its channel, with its
  offset and log time; no duplicate MessageIndex per channel (warning);
- the summary (``mcap.reader.SeekingReader``): every chunk index points at a chunk record
  whose length, compression, sizes and time range match it; every channel and schema a chunk
  uses is repeated in the summary; Statistics' message counts (total and per channel) and time
  range equal what the data section holds; the footer's summary CRC (validated by the reader).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

#: Severities.
ERROR = "error"
WARNING = "warning"


@dataclass
class Diagnosis:
    """Findings of :func:`examine` on one file."""

    path: str
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    messages: int = 0
    chunks: int = 0

    @property
    def ok(self) -> bool:
        return not self.errors and not self.warnings

    def summary(self) -> str:
        verdict = "OK" if self.ok else "FAILED"
        return (
            f"{verdict} {self.path}: {len(self.errors)} errors, {len(self.warnings)} warnings "
            f"({self.chunks} chunks, {self.messages} messages)"
        )


def examine(path: str | os.PathLike[str]) -> Diagnosis:
    """Check ``path`` (see the module docstring)."""
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader
    from mcap.records import (
        Channel,
        Chunk,
        ChunkIndex,
        DataEnd,
        Footer,
        Header,
        Message,
        MessageIndex,
        Schema,
        Statistics,
    )
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = os.fspath(path)
    d = Diagnosis(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    summary_schemas: set[int] = set()
    summary_channels: set[int] = set()
    chunk_at: dict[int, tuple[Chunk, int]] = {}  # offset -> (chunk, record length)
    chunk_channels: dict[int, set[int]] = {}
    counts: dict[int, int] = {}
    stats: Statistics | None = None
    chunk_indexes: list[ChunkIndex] = []
    in_summary = False
    latest = 0
    t_min, t_max = None, 0
    pending: tuple[Chunk, int] | None = None
    indexes: dict[int, MessageIndex] = {}

    def examine_chunk(chunk: Chunk, offset: int, idx: dict[int, MessageIndex]) -> None:
        nonlocal latest, t_min, t_max
        d.chunks += 1
        if chunk.uncompressed_crc == 0:
            d.warnings.append(f"chunk at {offset}: CRC not computed (0)")
        try:
            records = breakup_chunk(chunk, validate_crc=True)
        except (McapError, ValueError) as exc:
            d.errors.append(f"chunk at {offset}: {exc}")
            return
        first, last = None, 0
        pos = 0
        used: set[int] = set()
        from mcap.data_stream import RecordBuilder

        for rec in records:
            builder = RecordBuilder()
            rec.write(builder)
            size = len(builder.end())
            if isinstance(rec, Message):
                used.add(rec.channel_id)
                channel = channels.get(rec.channel_id)
                if channel is None:
                    d.errors.append(f"message on channel {rec.channel_id} before its channel")
                if rec.log_time < latest:
                    d.warnings.append(
                        f"Message.log_time {rec.log_time} on "
                        f"{channel.topic if channel else rec.channel_id!r} is less than the "
                        f"latest log time {latest}"
                    )
                latest = max(latest, rec.log_time)
                first = rec.log_time if first is None else min(first, rec.log_time)
                last = max(last, rec.log_time)
                d.messages += 1
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                mi = idx.get(rec.channel_id)
                if mi is None:
                    d.warnings.append(f"chunk at {offset}: no MessageIndex for {rec.channel_id}")
                else:
                    entry = dict((o, t) for t, o in mi.records).get(pos)
                    if entry is None:
                        d.warnings.append(
                            f"chunk at {offset}: no MessageIndex entry at offset {pos}"
                        )
                    elif entry != rec.log_time:
                        d.errors.append(
                            f"chunk at {offset}: MessageIndex entry at {pos} has time "
                            f"{entry}, the message {rec.log_time}"
                        )
            elif isinstance(rec, Schema):
                add_schema(rec)
            elif isinstance(rec, Channel):
                add_channel(rec)
            else:
                d.errors.append(f"chunk at {offset}: illegal record {type(rec).__name__}")
            pos += size
        if first is not None:
            if first != chunk.message_start_time:
                d.errors.append(
                    f"chunk at {offset}: message_start_time {chunk.message_start_time} is not "
                    f"the earliest message's {first}"
                )
            if last != chunk.message_end_time:
                d.errors.append(
                    f"chunk at {offset}: message_end_time {chunk.message_end_time} is not "
                    f"the latest message's {last}"
                )
            t_min = first if t_min is None else min(t_min, first)
            t_max = max(t_max, last)
        chunk_channels[offset] = used

    def add_schema(s: Schema) -> None:
        if s.id == 0:
            d.errors.append("schema id 0 is reserved")
        prev = schemas.get(s.id)
        if in_summary:
            if prev is None:
                d.errors.append(f"schema {s.id} in the summary is not in the data section")
            elif (prev.name, prev.encoding, prev.data) != (s.name, s.encoding, s.data):
                d.errors.append(f"schema {s.id} differs between data section and summary")
            summary_schemas.add(s.id)
            return
        if prev is not None:
            if (prev.name, prev.encoding, prev.data) != (s.name, s.encoding, s.data):
                d.errors.append(f"two different schemas with id {s.id}")
            else:
                d.warnings.append(f"duplicate schema record {s.id} in the data section")
        schemas[s.id] = s

    def add_channel(c: Channel) -> None:
        prev = channels.get(c.id)
        if in_summary:
            if prev is None:
                d.errors.append(f"channel {c.id} in the summary is not in the data section")
            summary_channels.add(c.id)
            return
        if prev is not None:
            if (prev.topic, prev.schema_id, prev.message_encoding, prev.metadata) != (
                c.topic,
                c.schema_id,
                c.message_encoding,
                c.metadata,
            ):
                d.errors.append(f"two different channels with id {c.id}")
            else:
                d.warnings.append(f"duplicate channel record {c.id} in the data section")
        if c.schema_id and c.schema_id not in schemas:
            d.errors.append(f"channel {c.id} uses unknown schema {c.schema_id}")
        channels[c.id] = c

    offset = 8
    data_end = footer = False
    from mcap.data_stream import RecordBuilder

    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(
                fh, skip_magic=False, emit_chunks=True, validate_crcs=True
            ).records:
                builder = RecordBuilder()
                rec.write(builder)
                size = len(builder.end())
                if not isinstance(rec, MessageIndex) and pending is not None:
                    examine_chunk(pending[0], pending[1], indexes)
                    pending = None
                    indexes = {}
                if isinstance(rec, Header):
                    if not rec.library:
                        d.warnings.append("Header.library is empty")
                elif isinstance(rec, Schema):
                    add_schema(rec)
                elif isinstance(rec, Channel):
                    add_channel(rec)
                elif isinstance(rec, Chunk):
                    pending = (rec, offset)
                    chunk_at[offset] = (rec, size)
                elif isinstance(rec, MessageIndex):
                    if rec.channel_id in indexes:
                        d.warnings.append(f"duplicate MessageIndex for channel {rec.channel_id}")
                    indexes[rec.channel_id] = rec
                elif isinstance(rec, Message):
                    d.errors.append("a message outside chunks (wpsim writes none)")
                elif isinstance(rec, DataEnd):
                    data_end = True
                    in_summary = True
                    if rec.data_section_crc == 0:
                        d.warnings.append("DataEnd: data section CRC not computed (0)")
                elif isinstance(rec, ChunkIndex):
                    chunk_indexes.append(rec)
                elif isinstance(rec, Statistics):
                    if stats is not None:
                        d.errors.append("two Statistics records")
                    stats = rec
                elif isinstance(rec, Footer):
                    footer = True
                offset += size
        except (McapError, ValueError, EOFError) as exc:
            d.errors.append(f"reading stopped at byte {offset}: {exc}")
    if pending is not None:
        examine_chunk(pending[0], pending[1], indexes)
    if not data_end:
        d.errors.append("no DataEnd record")
    if not footer:
        d.errors.append("no Footer record")
    for ci in chunk_indexes:
        found = chunk_at.get(ci.chunk_start_offset)
        if found is None:
            d.errors.append(f"chunk index points at {ci.chunk_start_offset}: no chunk there")
            continue
        chunk, length = found
        for name, a, b in (
            ("length", ci.chunk_length, length),
            ("compression", ci.compression, chunk.compression),
            ("compressed size", ci.compressed_size, len(chunk.data)),
            ("uncompressed size", ci.uncompressed_size, chunk.uncompressed_size),
            ("start time", ci.message_start_time, chunk.message_start_time),
            ("end time", ci.message_end_time, chunk.message_end_time),
        ):
            if a != b:
                d.errors.append(f"chunk index at {ci.chunk_start_offset}: {name} {a} != {b}")
        for cid in chunk_channels.get(ci.chunk_start_offset, ()):
            if cid not in summary_channels:
                d.errors.append(f"channel {cid} of an indexed chunk is not in the summary")
            ch = channels.get(cid)
            if ch is not None and ch.schema_id and ch.schema_id not in summary_schemas:
                d.errors.append(f"schema {ch.schema_id} of an indexed chunk is not in the summary")
    if stats is not None:
        if stats.message_count != d.messages:
            d.errors.append(f"Statistics: {stats.message_count} messages, found {d.messages}")
        for cid, n in counts.items():
            if stats.channel_message_counts.get(cid) != n:
                d.errors.append(f"Statistics: channel {cid} count differs ({n} found)")
        if d.messages and (stats.message_start_time, stats.message_end_time) != (t_min, t_max):
            d.errors.append("Statistics: message time range differs from the messages'")
    try:  # the summary, through the seeking reader (its summary CRC check included)
        with open(path, "rb") as fh:
            summary = SeekingReader(fh, validate_crcs=True).get_summary()
        if summary is None:
            d.errors.append("no summary section")
    except (McapError, ValueError, EOFError) as exc:
        d.errors.append(f"the summary does not read: {exc}")
    return d


def main(argv: list[str] | None = None) -> int:
    """``python -m wpsim.logs.doctor FILE...``."""
    files = sys.argv[1:] if argv is None else argv
    if not files:
        print("usage: python -m wpsim.logs.doctor FILE.mcap...", file=sys.stderr)
        return 2
    status = 0
    for f in files:
        diag = examine(f)
        for e in diag.errors:
            print(f"{f}: error: {e}")
        for w in diag.warnings:
            print(f"{f}: warning: {w}")
        print(diag.summary())
        status = status or (0 if diag.ok else 1)
    return status


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
