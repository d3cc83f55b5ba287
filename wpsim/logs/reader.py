"""Reading a sweep's log into polars: a runs table and a lazy trace table.

:func:`open_file` (reached through :func:`wpsim.logs.open_log`) checks the file (MCAP, complete
or recovered, channels with schemas wpsim knows) and reads the runs; :meth:`Log.trace` is a
:class:`polars.LazyFrame` over the trace that decodes only the columns a query uses, chunk by
chunk, on a thread pool (zstd releases the GIL), with every numeric column a zero-copy
:func:`numpy.frombuffer` view of the decompressed chunk.

Runs table (:attr:`Log.runs`, one row per run, sorted by run):

=====================  ==============  =========================================================
column                 dtype           meaning
=====================  ==============  =========================================================
run                    UInt32          run id (unique in the file)
batch, lane            UInt32          simulation batch and robot index within it
scenario               String          turn-45, turn-90, turn-135, complex, random, a CSV stem
path                   String          polyline name
controller             String          standard (eq. 6), new (eq. 8), or a plug-in's name
gain_names             List(String)    the controller's gain names
gains                  List(Float64)   gains, in gain_names order
gain_set               String          default (the controller's defaults), tuned (point A of a
                                       tuning summary, ``wpsim sweep --tuned``) or custom
seed                   Int64           generator seed of a random polyline, null otherwise
waypoints_x/_y         List(Float64)   waypoints, mm
n_waypoints            UInt32          M
turn_angles            List(Float64)   signed turn at interior waypoints 1 … M−2, rad
path_length            Float64         mm
start_x/_y/_heading    Float64         start pose, mm, mm, rad
dt, tolerance, t_max   Float64         s, mm (d_T of eq. 11), s
integrator             String          euler or exact
corridor               Float64         the safety metrics' corridor half-width, mm
v_ref                  Float64         v_r, mm/s
(metrics)              see wpsim.metrics.METRIC_COLUMNS; null for an incomplete run;
                                       time_to_goal null when the robot did not arrive
complete               Boolean         the run's metrics message is in the file
log_start, log_end     Int64           the run's window on the log's time line, ns (its step 0
                                       and its last step n; null for an incomplete run)
robot_model            String          ideal (the paper's model), or another model's name
wheel_diameter, …      Float64         the robot (mm, mm/s, rad/s): what the derived trace
                                       columns are recomputed from
robot_json             String          every parameter of the robot, and for a model other
                                       than ideal under "realism" every parameter of
                                       wpsim.realism.Realism with its noise_seed (JSON)
=====================  ==============  =========================================================

Trace table (:meth:`Log.trace`, one row per robot per logged step, block by block in logged
order, within a block by run, then step). Only the *primary* columns are stored (see
:mod:`wpsim.logs.schemas`); the others are recomputed on read, bit for bit as the simulator
computed them, and only when a query asks for them (polars' projection pushdown):

=====================  ========  =================================================================
column                 dtype     meaning
=====================  ========  =================================================================
run                    UInt32    run id
step                   UInt32    sample i (0 … n)
t                      Float64   i·dt, s (derived: computed exactly as the simulator does)
x, y, heading          Float64   pose, mm, mm, rad in [−π, π) (stored)
v_cmd, omega_cmd       Float64   controller output before limits, mm/s, rad/s (stored)
v, omega               Float64   applied after soft limits and wheel limit, mm/s, rad/s (derived)
wheel_right/_left      Float64   wheel speeds ω1, ω2 of eq. 7 after the wheel limit, rad/s
                                 (derived)
x_e, y_e, theta_e      Float64   posture error, eq. 3/4, mm, mm, rad (derived by replaying the
                                 heading vector from step 0; stored when decimated)
cross_track            Float64   T of eq. 9, mm (derived)
waypoint               UInt32    active waypoint index k (stored)
=====================  ========  =================================================================

Legs table (:meth:`Log.legs`, one row per run and leg, from ``/wpsim/legs``; what the per-turn
tables are built from, see :class:`Legs`).
"""

from __future__ import annotations

import contextlib
import os
import struct
import threading
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import polars as pl
import zstandard

from wpsim.kernel import fmath
from wpsim.legs import HIST_BITS
from wpsim.logs import codec, foxglove, schemas
from wpsim.logs import protobuf as pb
from wpsim.logs.mcapio import (
    LogError,
    McapFile,
    iter_messages,
    open_mcap,
    read_chunk,
)
from wpsim.logs.writer import COLUMNS_NAME, METADATA_NAME, ROBOT_FIELDS
from wpsim.metrics import METRIC_COLUMNS, SAFETY_COLUMNS

#: Trace columns and dtypes, in table order.
TRACE_SCHEMA: dict[str, pl.DataType] = {
    "run": pl.UInt32(),
    "step": pl.UInt32(),
    "t": pl.Float64(),
    **{name: pl.Float64() for name in schemas.FLOAT_COLUMNS},
    "waypoint": pl.UInt32(),
}

_RUN_INFO_COLUMNS: dict[str, pl.DataType] = {
    "run": pl.UInt32(),
    "batch": pl.UInt32(),
    "lane": pl.UInt32(),
    "scenario": pl.String(),
    "path": pl.String(),
    "controller": pl.String(),
    "gain_names": pl.List(pl.String()),
    "gains": pl.List(pl.Float64()),
    "gain_set": pl.String(),
    "seed": pl.Int64(),
    "waypoints_x": pl.List(pl.Float64()),
    "waypoints_y": pl.List(pl.Float64()),
    "n_waypoints": pl.UInt32(),
    "turn_angles": pl.List(pl.Float64()),
    "path_length": pl.Float64(),
    "start_x": pl.Float64(),
    "start_y": pl.Float64(),
    "start_heading": pl.Float64(),
    "dt": pl.Float64(),
    "tolerance": pl.Float64(),
    "t_max": pl.Float64(),
    "integrator": pl.String(),
    "corridor": pl.Float64(),
    "v_ref": pl.Float64(),
    "robot_model": pl.String(),
    **{name: pl.Float64() for name in ROBOT_FIELDS if name not in ("robot_model", "v_ref")},
    "robot_json": pl.String(),
}
#: Runs table columns and dtypes, in table order.
RUNS_SCHEMA: dict[str, pl.DataType] = {
    **_RUN_INFO_COLUMNS,
    **{name: dtype() for name, (dtype, _) in METRIC_COLUMNS.items()},
    "log_start": pl.Int64(),
    "log_end": pl.Int64(),
    "complete": pl.Boolean(),
}
#: Legs table columns and dtypes (see :class:`Legs`).
LEGS_SCHEMA: dict[str, pl.DataType] = {
    "run": pl.UInt32(),
    "leg": pl.UInt32(),
    "samples": pl.UInt32(),
    "first_step": pl.UInt32(),
    "last_step": pl.UInt32(),
    "sum_abs_cross_track": pl.Float64(),
    "sum_sq_cross_track": pl.Float64(),
    "max_abs_cross_track": pl.Float64(),
    "sum_abs_velocity_error": pl.Float64(),
    "angular_effort": pl.Float64(),
    "saturated": pl.UInt32(),
    "hist_start": pl.UInt64(),
    "hist_size": pl.UInt32(),
}

#: (schema name, encoding) -> schema data of every schema wpsim writes and reads.
KNOWN_SCHEMAS: dict[tuple[str, str], bytes] = {
    **{(name, "protobuf"): schemas.WPSIM_DESCRIPTOR_SET for name in schemas.MESSAGES},
    **{(name, "protobuf"): data for name, data in foxglove.DESCRIPTOR_SETS.items()},
}
_TOPIC_SCHEMA = {
    schemas.TOPIC_RUN: "wpsim.RunInfo",
    schemas.TOPIC_METRICS: "wpsim.RunMetrics",
    schemas.TOPIC_TRACE: "wpsim.TraceBlock",
    schemas.TOPIC_LEGS: "wpsim.LegSummaries",
}
#: Reader threads: one per core (measured on 2 cores: 2 threads beat 3 and 4).
T = TypeVar("T")
_THREAD_PREFIX = "wpsim-log-read"
_WORKERS = max(2, min(8, os.cpu_count() or 2))


def _format_version(mf: McapFile) -> dict[str, str]:
    """The ``wpsim`` metadata; LogError (one line, naming the format) for a log of another
    format version."""
    metadata: dict[str, str] = {}
    for name, values in mf.metadata:
        if name == METADATA_NAME:
            metadata = values
    version = metadata.get("log_format")
    if metadata and version is None:
        raise LogError(
            f"{mf.path}: a wpsim log of format 1 (written by wpsim before log format "
            f"{schemas.LOG_FORMAT}: full 13-column trace, no per-leg summaries); this wpsim "
            f"reads format {schemas.LOG_FORMAT} only: run its sweep again to rewrite it"
        )
    if version is not None and version != str(schemas.LOG_FORMAT):
        raise LogError(
            f"{mf.path}: a wpsim log of format {version!r}; this wpsim reads format "
            f"{schemas.LOG_FORMAT} only (a log from another wpsim version?): run its sweep "
            f"again to rewrite it"
        )
    return metadata


def _check_channels(mf: McapFile) -> dict[str, int]:
    """Topic -> channel id of the wpsim channels; LogError for a schema wpsim does not know."""
    known = ", ".join(sorted(name for name, _ in KNOWN_SCHEMAS))
    topics: dict[str, int] = {}
    for cid, ch in sorted(mf.channels.items()):
        schema = mf.schemas.get(ch.schema_id)
        if schema is None:
            raise LogError(
                f"{mf.path}: channel {ch.topic!r} has no schema (schema id {ch.schema_id}); "
                f"wpsim reads only channels with the schemas {known}"
            )
        key = (schema.name, schema.encoding)
        if key not in KNOWN_SCHEMAS:
            raise LogError(
                f"{mf.path}: channel {ch.topic!r} has schema {schema.name!r} "
                f"(encoding {schema.encoding!r}) that wpsim does not know; it reads {known}"
            )
        if schema.data != KNOWN_SCHEMAS[key]:
            raise LogError(
                f"{mf.path}: channel {ch.topic!r}: schema {schema.name!r} is not the one this "
                "wpsim version writes (a log from another wpsim version?)"
            )
        if ch.message_encoding != "protobuf":
            raise LogError(
                f"{mf.path}: channel {ch.topic!r} has message encoding "
                f"{ch.message_encoding!r}; wpsim expects 'protobuf'"
            )
        expected = _TOPIC_SCHEMA.get(ch.topic)
        if expected is not None:
            if schema.name != expected:
                raise LogError(
                    f"{mf.path}: channel {ch.topic!r} has schema {schema.name!r}, "
                    f"expected {expected!r}"
                )
            if ch.topic in topics:
                raise LogError(f"{mf.path}: two channels named {ch.topic!r}")
            topics[ch.topic] = cid
        elif schema.name in _TOPIC_SCHEMA.values():
            where = ", ".join(t for t, s in _TOPIC_SCHEMA.items() if s == schema.name)
            raise LogError(
                f"{mf.path}: channel {ch.topic!r} has schema {schema.name!r}, which wpsim "
                f"writes only on {where}"
            )
    for topic in (schemas.TOPIC_RUN, schemas.TOPIC_METRICS):
        if topic not in topics:
            raise LogError(f"{mf.path}: not a wpsim sweep log (no {topic!r} channel)")
    return topics


def _chunks_with(mf: McapFile, channel_ids: set[int]) -> list:
    return [c for c in mf.chunks if c.channels is None or c.channels & channel_ids]


def _decoded_chunks(
    mf: McapFile,
    chunks: list,
    channel_ids: set[int],
    work: Callable[[bytes, list], T] | None = None,
) -> Iterator[T]:
    """Yield, in file order, ``work(data, messages)`` for each chunk (``data`` its decompressed
    records, ``messages`` the ``(channel, log time, start, end)`` of ``channel_ids`` in it), or
    ``(data, messages)`` without ``work``.

    Reading, decompression and ``work`` run on a pool of one thread per core, a few chunks
    ahead of the consumer (zstd and numpy release the GIL). Reads go through the page cache:
    on this project's VMs, O_DIRECT reads measured 20-40 % slower than cold page-cache reads.
    """
    fd = os.open(mf.path, os.O_RDONLY)

    def load(chunk: object) -> T:
        data = read_chunk(fd, mf.path, chunk)  # type: ignore[arg-type]
        msgs = [m for m in iter_messages(data, mf.path, chunk) if m[0] in channel_ids]  # type: ignore[arg-type]
        return work(data, msgs) if work is not None else (data, msgs)  # type: ignore[return-value]

    pool = ThreadPoolExecutor(_WORKERS, thread_name_prefix=_THREAD_PREFIX)
    ahead: deque = deque()
    try:
        it = iter(chunks)
        for chunk in it:
            ahead.append(pool.submit(load, chunk))
            if len(ahead) >= 2 * _WORKERS:
                break
        while ahead:
            result = ahead.popleft().result()
            nxt = next(it, None)
            if nxt is not None:
                ahead.append(pool.submit(load, nxt))
            yield result
    finally:
        # Closed early (a query that needs only some rows) or garbage-collected: drop the
        # chunks read ahead. The collector may run this on one of the pool's own threads,
        # which must not wait for itself.
        for future in ahead:
            future.cancel()
        own = threading.current_thread().name.startswith(_THREAD_PREFIX)
        pool.shutdown(wait=not own, cancel_futures=True)
        os.close(fd)


def _corrupt(mf: McapFile, exc: Exception) -> LogError:
    return LogError(
        f"{mf.path}: corrupted: a {schemas.TOPIC_RUN} or {schemas.TOPIC_METRICS} message does "
        f"not decode ({exc})"
    )


def _decode_metrics(mf: McapFile, blobs: list[bytes]) -> dict[str, np.ndarray]:
    """Columns of the RunMetrics messages: all at once when they have wpsim's fixed layout,
    else message by message."""
    rec = pb.decode_fixed(schemas.RUN_METRICS, b"".join(blobs)) if blobs else None
    if rec is not None:
        return {f.name: rec[f.name] for f in schemas.RUN_METRICS.fields}
    try:
        rows = [pb.decode(schemas.RUN_METRICS, b) for b in blobs]
        # a log written before the safety metrics: NaN (unknown), not the proto3 default 0
        first = min(f.number for f in schemas.RUN_METRICS.fields if f.name in SAFETY_COLUMNS)
        for r, b in zip(rows, blobs, strict=True):
            if all(number < first for number, *_ in pb.iter_fields(b)):
                r.update(dict.fromkeys(SAFETY_COLUMNS, np.nan))
    except (pb.ProtobufError, UnicodeDecodeError) as exc:
        raise _corrupt(mf, exc) from None
    return {f.name: np.array([r[f.name] for r in rows]) for f in schemas.RUN_METRICS.fields}


def _list_column(name: str, items: list, inner: pl.DataType) -> pl.Series:
    """A List column from per-row sequences, built in polars (not element by element)."""
    n = len(items)
    lengths = np.array([len(v) for v in items], dtype=np.int64)
    if inner == pl.String:
        flat = pl.Series("v", [x for v in items for x in v], dtype=pl.String)
    else:
        parts = [np.asarray(v, dtype=np.float64) for v in items]
        flat = pl.Series("v", np.concatenate(parts) if parts else np.empty(0))
    grouped = (
        pl.DataFrame({"i": np.repeat(np.arange(n, dtype=np.int64), lengths), "v": flat})
        .group_by("i", maintain_order=True)
        .agg("v")
    )
    full = pl.DataFrame({"i": np.arange(n, dtype=np.int64)}).join(grouped, on="i", how="left")
    col = full["v"].fill_null(pl.lit([], dtype=pl.List(inner)))
    return col.cast(pl.List(inner)).alias(name)


def _check_runs(mf: McapFile, runs: pl.DataFrame) -> None:
    """Runs that the readers can use: polylines of two waypoints or more with as many x as y
    and the turn angles they imply, finite waypoints and settings, dt > 0, a known integrator
    (LogError naming the first run that is not)."""
    n = pl.col("n_waypoints").cast(pl.Int64)
    finite = [
        pl.col("waypoints_x").list.eval(pl.element().is_finite()).list.all(),
        pl.col("waypoints_y").list.eval(pl.element().is_finite()).list.all(),
        *[pl.col(c).is_finite() for c in ("dt", "tolerance", *ROBOT_FIELDS[1:])],
    ]
    ok = (
        (n >= 2)
        & (pl.col("waypoints_y").list.len() == n)
        & (pl.col("turn_angles").list.len() == n - 2)
        & pl.all_horizontal(finite)
        & (pl.col("dt") > 0)
        & pl.col("integrator").is_in(["euler", "exact"])
    )
    bad = runs.filter(~ok.fill_null(False))
    if bad.height:
        raise LogError(
            f"{mf.path}: corrupted: run {bad['run'][0]} has an unusable polyline or settings "
            "(waypoints, turn angles, dt, tolerance, robot or integrator)"
        )


class _Info(Mapping):
    """A decoded RunInfo as a read-only mapping of its fields (repeated fields as lists)."""

    __slots__ = ("_msg", "_repeated")

    def __init__(self, msg: object, repeated: frozenset[str]) -> None:
        self._msg = msg
        self._repeated = repeated

    def __getitem__(self, name: str) -> object:
        try:
            value = getattr(self._msg, name)
        except AttributeError:
            raise KeyError(name) from None
        return list(value) if name in self._repeated else value

    def __iter__(self) -> Iterator[str]:
        return (f.name for f in schemas.RUN_INFO.fields)

    def __len__(self) -> int:
        return len(schemas.RUN_INFO.fields)


def _read_runs(mf: McapFile, topics: dict[str, int]) -> tuple[pl.DataFrame, dict[int, dict]]:
    from google.protobuf.message import DecodeError

    run_ch, met_ch = topics[schemas.TOPIC_RUN], topics[schemas.TOPIC_METRICS]
    run_info = schemas.message_class("wpsim.RunInfo")
    repeated = frozenset(f.name for f in schemas.RUN_INFO.fields if f.repeated)
    infos: dict[int, dict[str, object]] = {}
    blobs: list[bytes] = []
    wanted = {run_ch, met_ch}
    for data, msgs in _decoded_chunks(mf, _chunks_with(mf, wanted), wanted):
        for channel, _t, start, end in msgs:
            if channel == met_ch:
                blobs.append(data[start:end])
                continue
            try:
                msg = run_info.FromString(data[start:end])
            except (DecodeError, ValueError) as exc:
                raise _corrupt(mf, exc) from None
            run = int(msg.run)
            if run in infos:
                raise LogError(f"{mf.path}: run {run} is logged twice")
            infos[run] = _Info(msg, repeated)  # type: ignore[assignment]
    met = _decode_metrics(mf, blobs)
    met_runs = met["run"].astype(np.int64)
    if np.unique(met_runs).size != met_runs.size:
        raise LogError(f"{mf.path}: the metrics of a run are logged twice")
    orphans = sorted(set(met_runs.tolist()) - set(infos))
    if orphans:
        raise LogError(f"{mf.path}: metrics of run {orphans[0]} without its /wpsim/run message")
    order = np.array(sorted(infos), dtype=np.int64)
    rows = [infos[r]._msg for r in order.tolist()]  # type: ignore[attr-defined]
    cols: dict[str, object] = {}
    for name in _RUN_INFO_COLUMNS:
        if name == "seed":
            cols[name] = [int(m.seed) if m.has_seed else None for m in rows]
        elif name == "n_waypoints":
            cols[name] = [len(m.waypoints_x) for m in rows]
        elif isinstance(RUNS_SCHEMA[name], pl.List):
            cols[name] = _list_column(
                name,
                [getattr(m, name) for m in rows],
                RUNS_SCHEMA[name].inner,  # type: ignore[attr-defined]
            )
        else:
            cols[name] = [getattr(m, name) for m in rows]
    # metrics, aligned to the runs (null where a run has none)
    pos = np.searchsorted(order, met_runs)
    has = np.zeros(order.size, dtype=bool)
    has[pos] = True
    missing = np.flatnonzero(~has)
    extra = {"log_start": (pl.Int64, ""), "log_end": (pl.Int64, "")}
    for name, (dtype, _unit) in {**METRIC_COLUMNS, **extra}.items():
        values = np.asarray(met[name])
        full = np.zeros(order.size, dtype=values.dtype if values.size else np.float64)
        full[pos] = values
        if name in extra:
            if (full > np.iinfo(np.int64).max).any():
                raise LogError(f"{mf.path}: corrupted: a run's window is out of range")
            full = full.astype(np.int64)
        series = pl.Series(name, full).cast(dtype)
        if name == "time_to_goal":
            series = series.fill_nan(None)
        cols[name] = series.scatter(missing, None) if missing.size else series
    cols["complete"] = has
    table = pl.DataFrame(cols, schema=RUNS_SCHEMA)
    _check_runs(mf, table)
    return table, infos


@dataclass(eq=False)
class Legs:
    """The per-leg statistics of a log (``/wpsim/legs``): the legs table and its |T| histograms.

    Attributes:
        table: one row per (run, leg), :data:`LEGS_SCHEMA`: ``leg`` k is the stretch whose
            active waypoint is k + 1 (0 the first leg; k ≥ 1 the turn at waypoint k);
            ``samples``, ``first_step``, ``last_step``; ``sum_abs_cross_track`` Σ|T| (mm),
            ``sum_sq_cross_track`` ΣT² (mm²), ``max_abs_cross_track`` (mm),
            ``sum_abs_velocity_error`` Σ|v − v_r| (mm/s), ``angular_effort`` Σ|Δω| (rad/s, the
            first sample's difference to the sample before it), ``saturated`` (samples);
            ``hist_start``/``hist_size``: where its histogram is in the arrays below; further
            per-leg columns (``extra``: e.g. safety metrics) by name.
        hist_bin, hist_count: (H,) uint32: bins (``(bits of |T|) >> (52 - hist_bits)``) and
            their counts; :func:`wpsim.legs.hist_value` gives a bin's value.
        hist_bits: bins per octave, log2.
    """

    table: pl.DataFrame
    hist_bin: np.ndarray
    hist_count: np.ndarray
    hist_bits: int = HIST_BITS
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def empty(cls) -> Legs:
        return cls(pl.DataFrame(schema=LEGS_SCHEMA), np.empty(0, np.uint32), np.empty(0, np.uint32))

    @classmethod
    def concat(cls, parts: list[tuple[int, Legs]]) -> Legs:
        """Legs of several logs, with a ``source`` column (UInt32, the given index)."""
        tables, bins, counts, offset = [], [], [], 0
        bits = {p.hist_bits for _, p in parts}
        if len(bits) > 1:
            raise ValueError(f"logs with different histogram resolutions ({sorted(bits)})")
        for i, legs in parts:
            tables.append(
                legs.table.with_columns(
                    pl.lit(i, dtype=pl.UInt32).alias("source"),
                    (pl.col("hist_start") + offset).alias("hist_start"),
                )
            )
            bins.append(legs.hist_bin)
            counts.append(legs.hist_count)
            offset += legs.hist_bin.size
        if not tables:
            return cls.empty()
        return cls(
            pl.concat(tables, how="diagonal"),
            np.concatenate(bins),
            np.concatenate(counts),
            bits.pop() if bits else HIST_BITS,
        )


def _read_legs(mf: McapFile, channel: int | None, runs: pl.DataFrame) -> Legs:
    if channel is None:
        return Legs.empty()

    def work(data: bytes, msgs: list) -> list[dict[str, np.ndarray]]:
        out = []
        for _ch, _t, start, end in msgs:
            try:
                out.append(schemas.decode_legs(data, start, end))
            except schemas.TraceBlockError as exc:
                raise LogError(
                    f"{mf.path}: corrupted: a {schemas.TOPIC_LEGS} message does not decode ({exc})"
                ) from None
        return out

    parts: list[dict[str, np.ndarray]] = []
    for chunk_parts in _decoded_chunks(mf, _chunks_with(mf, {channel}), {channel}, work):
        parts.extend(chunk_parts)
    if not parts:
        return Legs.empty()
    bits = {int(p["hist_bits"]) for p in parts}
    if len(bits) > 1 or not 0 <= min(bits) <= 20:
        raise LogError(f"{mf.path}: corrupted: {schemas.TOPIC_LEGS} histogram bits {sorted(bits)}")
    cols = {name: np.concatenate([p[name] for p in parts]) for name in schemas.LEG_FIELDS}
    size = np.concatenate([p["hist_size"] for p in parts]).astype(np.uint32)
    start = np.zeros(size.size, np.uint64)
    if size.size:
        start[1:] = np.cumsum(size[:-1], dtype=np.uint64)
    table = pl.DataFrame({**cols, "hist_start": start, "hist_size": size}, schema=LEGS_SCHEMA)
    extra_names = sorted({k for p in parts for k in p if k.startswith("extra.")})
    extra = {}
    for name in extra_names:
        extra[name[6:]] = np.concatenate(
            [p.get(name, np.full(p["run"].size, np.nan)) for p in parts]
        )
    if extra:
        table = table.with_columns(pl.Series(k, v) for k, v in extra.items())
    key = cols["run"].astype(np.uint64) << np.uint64(32) | cols["leg"].astype(np.uint64)
    if np.unique(key).size != key.size:
        raise LogError(f"{mf.path}: corrupted: a leg of a run is logged twice")
    known = np.isin(cols["run"], runs["run"].to_numpy())
    if not known.all():
        raise LogError(
            f"{mf.path}: corrupted: legs of run {cols['run'][~known][0]} without its "
            f"{schemas.TOPIC_RUN} message"
        )
    return Legs(
        table,
        np.concatenate([p["hist_bin"] for p in parts]),
        np.concatenate([p["hist_count"] for p in parts]),
        bits.pop(),
        extra,
    )


class _RunTables:
    """Per-run arrays the derivations need (:func:`wpsim.logs.codec.derive_ideal`), by row."""

    def __init__(self, infos: dict[int, dict[str, object]]) -> None:
        from wpsim.kernel import stages as st
        from wpsim.logs.writer import robot_parameters
        from wpsim.paths import PathBatch, Polyline

        ids = np.array(sorted(infos), dtype=np.int64)
        self.ids = ids
        self.row_of = {int(r): i for i, r in enumerate(ids)}
        polys = [
            Polyline(
                np.column_stack(
                    [np.asarray(infos[r]["waypoints_x"]), np.asarray(infos[r]["waypoints_y"])]
                )
            )
            for r in ids.tolist()
        ]
        pbatch = PathBatch.from_polylines(polys) if polys else None
        self.xy = pbatch.xy if pbatch else np.zeros((0, 1, 2))
        self.seg_cos = pbatch.seg_cos if pbatch else np.zeros((0, 1))
        self.seg_sin = pbatch.seg_sin if pbatch else np.zeros((0, 1))
        self.count = pbatch.count if pbatch else np.zeros(0, np.int64)
        self.model = [str(infos[r]["robot_model"]) for r in ids.tolist()]
        self.dt = np.array([float(infos[r]["dt"]) for r in ids.tolist()])  # type: ignore[arg-type]
        par, tables, coef_row = [], {}, []
        keys: dict[tuple, np.ndarray] = {}
        for r in ids.tolist():
            info = infos[r]
            key = tuple(str(info[k]) for k in (*ROBOT_FIELDS, "dt", "tolerance", "integrator"))
            if key not in keys:
                keys[key] = robot_parameters(info)
            p = keys[key]
            par.append(p)
            exact = info["integrator"] == "exact"
            a_max = float(info["omega_max"]) * float(info["dt"]) * (0.5 if exact else 1.0)  # type: ignore[arg-type]
            if a_max not in tables:
                tables[a_max] = (len(tables), st.taylor_table(a_max))
            coef_row.append(tables[a_max][0])
        self.par = np.array(par) if par else np.zeros((0, st.N_PAR))
        longest = max([t.shape[0] for _i, t in tables.values()], default=1)
        self.coefs = np.zeros((max(len(tables), 1), max(longest, 1), 2))
        self.n_coefs = np.zeros(max(len(tables), 1), np.int64)
        for i, t in tables.values():
            self.coefs[i, : t.shape[0]] = t
            self.n_coefs[i] = t.shape[0]
        self.coef_row = np.array(coef_row, dtype=np.int64)
        th0 = np.array([float(infos[r]["start_heading"]) for r in ids.tolist()])  # type: ignore[arg-type]
        self.c0 = fmath.cos(th0)  # as the simulator computes them (libm, every CPU alike)
        self.s0 = fmath.sin(th0)

    def state(self) -> np.ndarray:
        """(P, 3) replay state of every run at its step 0."""
        out = np.zeros((self.ids.size, 3))
        out[:, 0] = self.c0
        out[:, 1] = self.s0
        return out


#: Inputs of each derived column (the primary columns it is computed from).
_NEEDS = {
    "t": set(),
    "v": {"v_cmd", "omega_cmd"},
    "omega": {"v_cmd", "omega_cmd"},
    "wheel_right": {"v_cmd", "omega_cmd"},
    "wheel_left": {"v_cmd", "omega_cmd"},
    "cross_track": {"x", "y", "waypoint"},
    "x_e": {"x", "y", "waypoint", "v_cmd", "omega_cmd"},
    "y_e": {"x", "y", "waypoint", "v_cmd", "omega_cmd"},
    "theta_e": {"x", "y", "waypoint", "v_cmd", "omega_cmd", "x_e", "y_e"},
}
_DERIVED_ROW = {
    "v": codec.D_V,
    "omega": codec.D_W,
    "wheel_right": codec.D_WR,
    "wheel_left": codec.D_WL,
    "x_e": codec.D_XE,
    "y_e": codec.D_YE,
    "cross_track": codec.D_CROSS,
}


@dataclass(eq=False)
class OpenedLog:
    """What a log and a sharded sweep (:class:`wpsim.logs.shards.ShardedLog`) have alike: the
    path, whether complete (and if not, why), the ``wpsim`` metadata and the runs table."""

    path: str
    complete: bool
    problem: str | None
    metadata: dict[str, str]
    runs: pl.DataFrame

    @property
    def n_runs(self) -> int:
        return self.runs.height

    @property
    def n_complete(self) -> int:
        return int(self.runs["complete"].sum())


@dataclass(eq=False)
class Log(OpenedLog):
    """A wpsim sweep log opened by :func:`open_log`.

    Attributes:
        path: the file.
        complete: the file was finished (summary and footer); False for a recovered file.
        problem: for a recovered file, where and why reading stopped.
        metadata: the ``wpsim`` Metadata record: configuration, version, git commit, command,
            ``log_format``, ``trace`` (full, every:K or none) and ``pose_rate``.
        runs: the runs table (module docstring).
    """

    _mcap: McapFile
    _trace_channel: int | None
    _legs_channel: int | None = None
    _infos: dict[int, dict[str, object]] = field(default_factory=dict, repr=False)
    _legs: Legs | None = field(default=None, repr=False)
    _tables: _RunTables | None = field(default=None, repr=False)

    @property
    def trace_mode(self) -> str:
        """How the trace was logged: ``full``, ``every:K`` or ``none``."""
        return self.metadata.get("trace", "full")

    def describe(self) -> str:
        """One line: the file and how many complete runs it holds (and why, if recovered)."""
        trace = "" if self.trace_mode == "full" else f", trace {self.trace_mode}"
        if self.complete:
            return f"{self.path}: {self.n_complete} runs{trace}"
        return (
            f"{self.path}: recovered {self.n_complete} complete runs of {self.n_runs} started "
            f"(unfinished file: {self.problem}; complete data up to byte {self._mcap.end}){trace}"
        )

    def legs(self) -> Legs:
        """The per-leg statistics (:class:`Legs`), read once (small: a few bytes per leg and
        histogram bin)."""
        if self._legs is None:
            with _hostile(self.path):
                self._legs = _read_legs(self._mcap, self._legs_channel, self.runs)
        return self._legs

    def _run_tables(self) -> _RunTables:
        if self._tables is None:
            self._tables = _RunTables(self._infos)
        return self._tables

    def trace(self) -> pl.LazyFrame:
        """The trace table (module docstring) as a lazy frame over the file.

        Only the columns a query needs are decoded, and only the derived columns it asks for
        are computed; rows of incomplete runs of a recovered file are included (join with the
        complete runs to drop them). Empty for a log written with ``trace = "none"``.
        """
        from polars.io.plugins import register_io_source

        log = self
        mf, channel = self._mcap, self._trace_channel
        chunks = [] if channel is None else _chunks_with(mf, {channel})
        schema = self.trace_schema

        def source(
            with_columns: list[str] | None,
            predicate: pl.Expr | None,
            n_rows: int | None,
            batch_size: int | None,
        ) -> Iterator[pl.DataFrame]:
            names = list(schema) if with_columns is None else list(with_columns)
            need = set(names)
            if predicate is not None:
                need |= set(predicate.meta.root_names())
            left = n_rows
            if channel is None or left == 0:
                return
            frames = _iter_trace_frames(log, chunks, channel, need, schema)
            while True:
                with _hostile(log.path):
                    df = next(frames, None)
                if df is None:
                    return
                if predicate is not None:
                    df = df.filter(predicate)
                df = df.select(names)
                if left is not None:
                    if df.height >= left:
                        yield df.head(left)
                        return
                    left -= df.height
                yield df

        try:  # is_pure lets polars share one scan between the parts of a query
            return register_io_source(source, schema=schema, is_pure=True)
        except TypeError:  # pragma: no cover - polars releases without is_pure
            return register_io_source(source, schema=schema)

    @property
    def trace_schema(self) -> dict[str, pl.DataType]:
        """The trace table's columns: :data:`TRACE_SCHEMA`, then those of the robot models of
        the log's runs beyond the ideal model's (:data:`wpsim.logs.schemas.MODEL_COLUMNS`, and
        any the log lists), Float64."""
        extra: list[str] = []
        for model in self.runs["robot_model"].unique(maintain_order=True).to_list():
            extra += [c for c in schemas.MODEL_COLUMNS.get(str(model), ()) if c not in extra]
        for _name, values in self._mcap.metadata:
            if _name == COLUMNS_NAME:
                listed = values.get("trace_columns", "")
                extra += [c for c in listed.split(",") if c and c not in extra]
        return {**TRACE_SCHEMA, **{c: pl.Float64() for c in extra if c not in TRACE_SCHEMA}}


def _iter_trace_frames(
    log: Log, chunks: list, channel: int, need: set[str], schema: dict[str, pl.DataType]
) -> Iterator[pl.DataFrame]:
    """One frame per trace block of ``chunks``: the columns of ``need``, in ``schema``'s order
    (stored ones decoded on reader threads, run, step and t from the block's segments, derived
    ones recomputed by :func:`_derive_columns`); null where a block lacks a column."""
    mf = log._mcap
    order = [name for name in schema if name in need]
    decode = _stored_to_decode(need)

    def blocks(data: bytes, msgs: list) -> list[tuple[dict, dict]]:
        """The chunk's trace blocks, decoded (on a reader thread)."""
        out = []
        for _ch, _t, start, end in msgs:
            try:
                out.append(schemas.decode_trace_block(data, start, end, decode))
            except schemas.TraceBlockError as exc:
                raise LogError(
                    f"{mf.path}: corrupted: a trace message does not decode ({exc})"
                ) from None
        return out

    tables: _RunTables | None = None
    state: np.ndarray | None = None
    derive = [n for n in order if n in _DERIVED_ROW or n == "theta_e"]
    for chunk_blocks in _decoded_chunks(mf, chunks, {channel}, blocks):
        for head, cols in chunk_blocks:
            n = int(head["rows"])  # type: ignore[call-overload]
            if n == 0:
                continue
            seg_run = head["seg_run"].astype(np.int64)  # type: ignore[union-attr]
            seg_first = head["seg_first"].astype(np.int64)  # type: ignore[union-attr]
            seg_rows = head["seg_rows"].astype(np.int64)  # type: ignore[union-attr]
            stride = int(head["stride"])  # type: ignore[call-overload]
            if not cols:
                raise LogError(f"{mf.path}: corrupted: a trace message holds no column")
            step, out = _run_and_step(mf.path, seg_run, seg_first, seg_rows, stride, n)
            todo = [c for c in derive if not (c in cols and cols[c].size == n)]
            if "t" in need or todo:
                if tables is None:
                    tables = log._run_tables()
                    state = tables.state()
                rows_ = _table_rows(mf.path, tables, seg_run)
                if "t" in need:
                    out["t"] = step * np.repeat(tables.dt[rows_], seg_rows)
            if todo:
                assert tables is not None
                assert state is not None
                _derive_columns(
                    mf.path, tables, state, rows_, seg_first, seg_rows, stride, n, cols, todo, out
                )
            yield _block_frame(order, schema, out, cols, n)


def _stored_to_decode(need: set[str]) -> frozenset[str]:
    """The stored trace columns to decode for the columns ``need`` (run, step and t are not
    stored columns: they come from the block's segments)."""
    stored_wanted: set[str] = set()
    for name in need:
        stored_wanted |= {name} | _NEEDS.get(name, set())
    if stored_wanted & set(_DERIVED_ROW) - {"x_e", "y_e"} or need & set(_DERIVED_ROW):
        # derive_ideal reads every input of every derived column
        stored_wanted |= {"x", "y", "waypoint", "v_cmd", "omega_cmd"}
    return frozenset(stored_wanted - {"run", "step", "t"})


def _run_and_step(
    path: str,
    seg_run: np.ndarray,
    seg_first: np.ndarray,
    seg_rows: np.ndarray,
    stride: int,
    n: int,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A block's (n,) int64 steps, and its run and step columns (uint32), from its segments
    (segment j: ``seg_rows[j]`` rows of run ``seg_run[j]`` from step ``seg_first[j]``, every
    ``stride``-th step)."""
    run = np.repeat(seg_run, seg_rows)
    offsets = np.arange(n, dtype=np.int64) - np.repeat(np.cumsum(seg_rows) - seg_rows, seg_rows)
    step = np.repeat(seg_first, seg_rows) + offsets * stride
    if step.size and (step.max() >= 1 << 32 or run.max() >= 1 << 32):
        raise LogError(f"{path}: corrupted: a trace message's steps are out of range")
    return step, {"run": run.astype(np.uint32), "step": step.astype(np.uint32)}


def _table_rows(path: str, tables: _RunTables, seg_run: np.ndarray) -> np.ndarray:
    """The (S,) rows of ``tables`` of a block's segments' runs; every run must have one."""
    rows_ = np.array([tables.row_of.get(int(r), -1) for r in seg_run], np.int64)
    if (rows_ < 0).any():
        bad = int(seg_run[rows_ < 0][0])
        raise LogError(
            f"{path}: corrupted: trace rows of run {bad}, which has no {schemas.TOPIC_RUN} message"
        )
    return rows_


def _derive_columns(
    path: str,
    tables: _RunTables,
    state: np.ndarray,
    rows_: np.ndarray,
    seg_first: np.ndarray,
    seg_rows: np.ndarray,
    stride: int,
    n: int,
    cols: dict[str, np.ndarray],
    todo: list[str],
    out: dict[str, np.ndarray],
) -> None:
    """Recompute a block's derived columns ``todo`` (ideal model only) into ``out``:
    :func:`wpsim.logs.codec.derive_ideal`, continuing each run's heading vector in ``state``;
    x_e, y_e and theta_e are NaN (null) where it cannot be replayed (decimated trace, a gap)."""
    k = _derivation_inputs(path, tables, rows_, seg_rows, cols, todo, n)
    want = np.zeros(codec.N_DERIVED, np.bool_)
    for c in todo:
        if c == "theta_e":
            want[codec.D_XE] = want[codec.D_YE] = True
        else:
            want[_DERIVED_ROW[c]] = True
    if stride > 1:  # the heading vector cannot be replayed across skipped steps
        want[codec.D_XE] = want[codec.D_YE] = False
    derived = np.empty((codec.N_DERIVED, n))
    valid = np.ones(n, np.bool_)
    codec.derive_ideal(
        rows_,
        seg_first,
        seg_rows,
        cols["x"],
        cols["y"],
        k,
        cols["v_cmd"],
        cols["omega_cmd"],
        tables.xy,
        tables.seg_cos,
        tables.seg_sin,
        tables.par,
        tables.coefs,
        tables.n_coefs,
        tables.coef_row,
        state,
        want,
        derived,
        valid,
    )
    for c in todo:
        if c == "theta_e":
            xe = cols["x_e"] if "x_e" in cols and cols["x_e"].size == n else derived[codec.D_XE]
            ye = cols["y_e"] if "y_e" in cols and cols["y_e"].size == n else derived[codec.D_YE]
            from wpsim.errors import heading_error

            with np.errstate(invalid="ignore"):
                out[c] = heading_error(xe, ye)
        elif want[_DERIVED_ROW[c]]:
            out[c] = derived[_DERIVED_ROW[c]]
        else:
            out[c] = np.full(n, np.nan)
            valid[:] = False
    if not valid.all():
        for c in ("x_e", "y_e", "theta_e"):
            if c in out and c in todo:
                out[c] = _with_nulls(out[c], valid)


def _derivation_inputs(
    path: str,
    tables: _RunTables,
    rows_: np.ndarray,
    seg_rows: np.ndarray,
    cols: dict[str, np.ndarray],
    todo: list[str],
    n: int,
) -> np.ndarray:
    """Check that a block's derived columns can be recomputed (ideal-model runs, every input
    column stored, waypoint indices on the runs' polylines); returns the (n,) int64 waypoints."""
    if any(tables.model[p] != schemas.IDEAL for p in rows_.tolist()):
        raise LogError(
            f"{path}: the trace of a run of robot model "
            f"{tables.model[int(rows_[0])]!r} lacks {', '.join(todo)}, which wpsim "
            "recomputes only for the ideal model"
        )
    missing = [
        c
        for c in ("x", "y", "waypoint", "v_cmd", "omega_cmd")
        if c not in cols or cols[c].size != n
    ]
    if missing:
        raise LogError(f"{path}: corrupted: a trace message lacks {', '.join(missing)}")
    k = cols["waypoint"].astype(np.int64)
    if k.size and ((k < 0).any() or (k >= np.repeat(tables.count[rows_], seg_rows)).any()):
        raise LogError(
            f"{path}: corrupted: a trace message has waypoint indices past its runs' polylines"
        )
    return k


def _block_frame(
    order: list[str],
    schema: dict[str, pl.DataType],
    out: dict[str, np.ndarray],
    cols: dict[str, np.ndarray],
    n: int,
) -> pl.DataFrame:
    """A block's frame: the columns ``order`` from ``out`` (computed) or ``cols`` (stored), cast
    to ``schema``; all null where the block lacks one."""
    series = []
    for name in order:
        arr = out.get(name, cols.get(name))
        if arr is None or (isinstance(arr, np.ndarray) and arr.size != n):
            series.append(pl.Series(name, [None] * n, dtype=schema[name]))
        elif isinstance(arr, pl.Series):
            series.append(arr.alias(name))
        else:
            series.append(pl.Series(name, arr).cast(schema[name]))
    return pl.DataFrame(series)


def _with_nulls(values: np.ndarray, valid: np.ndarray) -> pl.Series:
    return pl.Series(values).scatter(np.flatnonzero(~valid), None)


#: What decoding a damaged file can raise besides LogError (a length or index that lies, bytes
#: that are not what they claim): turned into a one-line LogError naming the file.
_DAMAGE = (
    ValueError,
    struct.error,
    IndexError,
    KeyError,
    OverflowError,
    UnicodeDecodeError,
    EOFError,
    MemoryError,
    zstandard.ZstdError,
    pl.exceptions.PolarsError,
)


@contextlib.contextmanager
def _hostile(path: str) -> Iterator[None]:
    """Any failure to decode ``path`` becomes a LogError naming it (never a traceback)."""
    try:
        yield
    except LogError:
        raise
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except _DAMAGE as exc:
        raise LogError(
            f"{path}: corrupted: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
        ) from None


def open_file(path: str | os.PathLike[str], *, recover: bool = False) -> Log:
    """:func:`wpsim.logs.open_log` for one MCAP file (or its ``.partial`` file): the same
    arguments and errors."""
    path = os.fspath(path)
    recover = recover or path.endswith(".partial")
    with _hostile(path):
        mf = open_mcap(path, recover=recover)
        metadata = _format_version(mf)
        topics = _check_channels(mf)
        runs, infos = _read_runs(mf, topics)
    return Log(
        path=path,
        complete=mf.complete,
        problem=mf.problem,
        metadata=metadata,
        runs=runs,
        _mcap=mf,
        _trace_channel=topics.get(schemas.TOPIC_TRACE),
        _legs_channel=topics.get(schemas.TOPIC_LEGS),
        _infos=infos,
    )
