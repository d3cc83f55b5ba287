"""An independent structural check of an MCAP file: the checks of ``mcap doctor`` (the Go CLI of
the MCAP project), done with the official ``mcap`` Python package's readers, not wpsim's.

``python -m wpsim.logs.doctor FILE...`` prints one line per finding (each with its reason) and a
summary line per file; exit status 1 if any file has an error or a warning, 2 for a missing
file, a directory or no file (one line on stderr); ``--help`` says so. :func:`examine` returns
the findings. Every kind of log wpsim writes passes it: sweep logs, their shards, tuning logs.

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
import struct
import sys
from dataclasses import dataclass, field
from typing import Any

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
    doctor = _Doctor(Diagnosis(os.fspath(path)))
    with open(doctor.d.path, "rb") as fh:
        try:
            doctor.read_records(fh)
        except _DAMAGE as exc:
            doctor.d.errors.append(f"reading stopped at byte {doctor.offset}: {_why(exc)}")
    doctor.finish()
    return doctor.d


#: What the mcap package's readers raise on a damaged file: besides its McapError, the errors of
#: the struct, zstandard and lz4 calls it makes on lying lengths and corrupt bytes (measured on
#: truncated and bit-flipped wpsim logs). A damaged file is a finding, never a traceback.
_DAMAGE = (Exception,)


def _why(exc: BaseException) -> str:
    """The message of ``exc``; named by its type unless it is one of mcap's own reading errors,
    and never empty (a bare EOFError is the end of the file inside a record: a truncated file)."""
    from mcap.exceptions import McapError

    text = str(exc).strip()
    ends = isinstance(exc, EOFError | struct.error) or type(exc).__name__ == "EndOfFile"
    if ends and (not text or "unpack requires" in text):
        return "the file ends inside a record (truncated)"
    if not text:
        return f"{type(exc).__name__} (no message)"
    if isinstance(exc, McapError | ValueError | EOFError):
        return text
    return f"{type(exc).__name__}: {text}"


def _record_size(rec: object) -> int:
    """The bytes of ``rec`` as a record (opcode, length, content), re-serialised."""
    from mcap.data_stream import RecordBuilder

    builder = RecordBuilder()
    rec.write(builder)  # type: ignore[attr-defined]
    return len(builder.end())


class _Doctor:
    """The state of one file's check: what the data section defined, what its chunks held, and
    what the summary claims. The mcap package's record classes are imported lazily (only the
    doctor needs them)."""

    def __init__(self, d: Diagnosis) -> None:
        self.d = d
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.summary_schemas: set[int] = set()
        self.summary_channels: set[int] = set()
        self.chunk_at: dict[int, tuple[Any, int]] = {}  # offset -> (chunk, record length)
        self.chunk_channels: dict[int, set[int]] = {}
        self.counts: dict[int, int] = {}
        self.stats: Any = None
        self.chunk_indexes: list[Any] = []
        self.in_summary = False
        self.latest = 0
        self.t_min: int | None = None
        self.t_max = 0
        self.pending: tuple[Any, int] | None = None
        self.indexes: dict[int, Any] = {}
        self.offset = 8
        self.data_end = False
        self.footer = False

    # -- the records in file order ------------------------------------------------------------

    def read_records(self, fh: Any) -> None:
        from mcap import records as r
        from mcap.stream_reader import StreamReader

        d = self.d
        reader = StreamReader(fh, skip_magic=False, emit_chunks=True, validate_crcs=True)
        for rec in reader.records:
            size = _record_size(rec)
            if not isinstance(rec, r.MessageIndex) and self.pending is not None:
                self.examine_chunk(*self.pending)
                self.pending = None
                self.indexes = {}
            if isinstance(rec, r.Header):
                if not rec.library:
                    d.warnings.append("Header.library is empty")
            elif isinstance(rec, r.Schema):
                self.add_schema(rec)
            elif isinstance(rec, r.Channel):
                self.add_channel(rec)
            elif isinstance(rec, r.Chunk):
                self.pending = (rec, self.offset)
                self.chunk_at[self.offset] = (rec, size)
            elif isinstance(rec, r.MessageIndex):
                if rec.channel_id in self.indexes:
                    d.warnings.append(f"duplicate MessageIndex for channel {rec.channel_id}")
                self.indexes[rec.channel_id] = rec
            elif isinstance(rec, r.Message):
                d.errors.append("a message outside chunks (wpsim writes none)")
            elif isinstance(rec, r.DataEnd):
                self.data_end = self.in_summary = True
                if rec.data_section_crc == 0:
                    d.warnings.append("DataEnd: data section CRC not computed (0)")
            elif isinstance(rec, r.ChunkIndex):
                self.chunk_indexes.append(rec)
            elif isinstance(rec, r.Statistics):
                if self.stats is not None:
                    d.errors.append("two Statistics records")
                self.stats = rec
            elif isinstance(rec, r.Footer):
                self.footer = True
            self.offset += size

    def examine_chunk(self, chunk: Any, offset: int) -> None:
        """A chunk's CRC, its records, their MessageIndex entries and its time range."""
        from mcap import records as r
        from mcap.stream_reader import breakup_chunk

        d = self.d
        d.chunks += 1
        if chunk.uncompressed_crc == 0:
            d.warnings.append(f"chunk at {offset}: CRC not computed (0)")
        try:
            records = breakup_chunk(chunk, validate_crc=True)
        except _DAMAGE as exc:
            d.errors.append(f"chunk at {offset}: {_why(exc)}")
            return
        first: int | None = None
        last = 0
        pos = 0
        used: set[int] = set()
        for rec in records:
            if isinstance(rec, r.Message):
                used.add(rec.channel_id)
                self.check_message(rec, offset, pos)
                first = rec.log_time if first is None else min(first, rec.log_time)
                last = max(last, rec.log_time)
            elif isinstance(rec, r.Schema):
                self.add_schema(rec)
            elif isinstance(rec, r.Channel):
                self.add_channel(rec)
            else:
                d.errors.append(f"chunk at {offset}: illegal record {type(rec).__name__}")
            pos += _record_size(rec)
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
            self.t_min = first if self.t_min is None else min(self.t_min, first)
            self.t_max = max(self.t_max, last)
        self.chunk_channels[offset] = used

    def check_message(self, rec: Any, offset: int, pos: int) -> None:
        """A message's channel, time order and MessageIndex entry (``pos``: its offset in the
        chunk's records)."""
        d = self.d
        channel = self.channels.get(rec.channel_id)
        if channel is None:
            d.errors.append(f"message on channel {rec.channel_id} before its channel")
        if rec.log_time < self.latest:
            d.warnings.append(
                f"Message.log_time {rec.log_time} on "
                f"{channel.topic if channel else rec.channel_id!r} is less than the "
                f"latest log time {self.latest}"
            )
        self.latest = max(self.latest, rec.log_time)
        d.messages += 1
        self.counts[rec.channel_id] = self.counts.get(rec.channel_id, 0) + 1
        mi = self.indexes.get(rec.channel_id)
        if mi is None:
            d.warnings.append(f"chunk at {offset}: no MessageIndex for {rec.channel_id}")
            return
        entry = dict((o, t) for t, o in mi.records).get(pos)
        if entry is None:
            d.warnings.append(f"chunk at {offset}: no MessageIndex entry at offset {pos}")
        elif entry != rec.log_time:
            d.errors.append(
                f"chunk at {offset}: MessageIndex entry at {pos} has time "
                f"{entry}, the message {rec.log_time}"
            )

    def add_schema(self, s: Any) -> None:
        d = self.d
        if s.id == 0:
            d.errors.append("schema id 0 is reserved")
        prev = self.schemas.get(s.id)
        if self.in_summary:
            if prev is None:
                d.errors.append(f"schema {s.id} in the summary is not in the data section")
            elif (prev.name, prev.encoding, prev.data) != (s.name, s.encoding, s.data):
                d.errors.append(f"schema {s.id} differs between data section and summary")
            self.summary_schemas.add(s.id)
            return
        if prev is not None:
            if (prev.name, prev.encoding, prev.data) != (s.name, s.encoding, s.data):
                d.errors.append(f"two different schemas with id {s.id}")
            else:
                d.warnings.append(f"duplicate schema record {s.id} in the data section")
        self.schemas[s.id] = s

    def add_channel(self, c: Any) -> None:
        d = self.d
        prev = self.channels.get(c.id)
        if self.in_summary:
            if prev is None:
                d.errors.append(f"channel {c.id} in the summary is not in the data section")
            self.summary_channels.add(c.id)
            return
        if prev is not None:
            same = (prev.topic, prev.schema_id, prev.message_encoding, prev.metadata) == (
                c.topic,
                c.schema_id,
                c.message_encoding,
                c.metadata,
            )
            if same:
                d.warnings.append(f"duplicate channel record {c.id} in the data section")
            else:
                d.errors.append(f"two different channels with id {c.id}")
        if c.schema_id and c.schema_id not in self.schemas:
            d.errors.append(f"channel {c.id} uses unknown schema {c.schema_id}")
        self.channels[c.id] = c

    # -- after the last record ----------------------------------------------------------------

    def finish(self) -> None:
        if self.pending is not None:
            self.examine_chunk(*self.pending)
        if not self.data_end:
            self.d.errors.append("no DataEnd record")
        if not self.footer:
            self.d.errors.append("no Footer record")
        self.check_chunk_indexes()
        self.check_statistics()
        self.check_summary()

    def check_chunk_indexes(self) -> None:
        """Every chunk index matches its chunk; the chunks' channels and schemas are in the
        summary."""
        d = self.d
        for ci in self.chunk_indexes:
            found = self.chunk_at.get(ci.chunk_start_offset)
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
            for cid in self.chunk_channels.get(ci.chunk_start_offset, ()):
                if cid not in self.summary_channels:
                    d.errors.append(f"channel {cid} of an indexed chunk is not in the summary")
                ch = self.channels.get(cid)
                if ch is not None and ch.schema_id and ch.schema_id not in self.summary_schemas:
                    d.errors.append(
                        f"schema {ch.schema_id} of an indexed chunk is not in the summary"
                    )

    def check_statistics(self) -> None:
        d, stats = self.d, self.stats
        if stats is None:
            return
        if stats.message_count != d.messages:
            d.errors.append(f"Statistics: {stats.message_count} messages, found {d.messages}")
        for cid, n in self.counts.items():
            if stats.channel_message_counts.get(cid) != n:
                d.errors.append(f"Statistics: channel {cid} count differs ({n} found)")
        time_range = (stats.message_start_time, stats.message_end_time)
        if d.messages and time_range != (self.t_min, self.t_max):
            d.errors.append("Statistics: message time range differs from the messages'")

    def check_summary(self) -> None:
        """The summary, through the seeking reader (its summary CRC check included)."""
        from mcap.reader import SeekingReader

        try:
            with open(self.d.path, "rb") as fh:
                summary = SeekingReader(fh, validate_crcs=True).get_summary()
            if summary is None:
                self.d.errors.append("no summary section")
        except _DAMAGE as exc:
            self.d.errors.append(f"the summary does not read: {_why(exc)}")


USAGE = "usage: python -m wpsim.logs.doctor [-h] FILE.mcap [FILE.mcap ...]"
HELP = f"""{USAGE}

A structural check of MCAP files, independent of wpsim's reader: the checks of `mcap doctor`
(the MCAP project's Go CLI) done with the official mcap Python package. For each file, one line
per finding (an error or a warning, each with its reason) and a summary line.

Exit status: 0 if every file passed, 1 if a file has an error or a warning, 2 for a missing
file, a directory (a sharded sweep: give its shards, DIR/shard-*.mcap) or no file.
"""


def _bad_argument(path: str) -> str | None:
    """Why ``path`` cannot be examined, or None."""
    if not os.path.exists(path):
        return f"{path}: no such file"
    if os.path.isdir(path):
        return (
            f"{path} is a directory; give its MCAP files (a sharded sweep: "
            f"python -m wpsim.logs.doctor {os.path.join(path, 'shard-*.mcap')})"
        )
    if not os.access(path, os.R_OK):
        return f"{path}: not readable (permission denied)"
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m wpsim.logs.doctor FILE...``: exit status 0 (every file passed), 1 (a finding)
    or 2 (a bad argument: one line on stderr, nothing examined)."""
    files = sys.argv[1:] if argv is None else argv
    if any(f in ("-h", "--help") for f in files):
        print(HELP, end="")
        return 0
    if not files:
        print(f"{USAGE}\ndoctor: error: give one or more MCAP files", file=sys.stderr)
        return 2
    for f in files:
        if f.startswith("-"):
            print(f"doctor: error: unknown option {f!r} (only -h/--help)", file=sys.stderr)
            return 2
        why = _bad_argument(f)
        if why is not None:
            print(f"doctor: error: {why}", file=sys.stderr)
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
