"""MCAP logs of sweeps: writing (:class:`SweepLog`) and reading into polars (:func:`open_log`).

File layout (log format 3; all channels protobuf, schemas in the file as FileDescriptorSets: see
``wpsim/logs/wpsim.proto`` and :mod:`wpsim.logs.foxglove`):

- Metadata record ``wpsim``: the sweep's configuration (TOML and JSON), robot, settings, wpsim
  version, git commit, command line, ``log_format``, ``trace`` (full, every:K or none);
  ``wpsim.runs`` (written last): each run's window on the time line;
- ``/wpsim/run`` (``wpsim.RunInfo``): one message per run, at its batch's start;
- ``/wpsim/trace`` (``wpsim.TraceBlock``): the primary trace columns, one block per kernel
  hand-over (the reader recomputes the others);
- ``/wpsim/legs`` (``wpsim.LegSummaries``): per run and leg between waypoints, the statistics of
  the per-turn tables (eq. 12/13 partial sums, max |T|, effort, a |T| histogram);
- ``/wpsim/metrics`` (``wpsim.RunMetrics``): one message per run, when it completes;
- ``/foxglove/batch<b>/paths`` (``foxglove.SceneUpdate``) and ``/foxglove/batch<b>/poses``
  (``foxglove.PosesInFrame``): what Foxglove's 3D panel shows.

Chunked (8 MB uncompressed), zstd level -7 by default (``mcapio.ZSTD_LEVEL``), CRC-32 of every
chunk and of the data section, with a summary, chunk and message indexes. Log times are
simulation time in integer ns on one time line, never decreasing from a message to the next
(:mod:`wpsim.logs.writer`).
Tables and dtypes: :mod:`wpsim.logs.reader`.
"""

from __future__ import annotations

import os

import polars as pl

from wpsim.logs import shards
from wpsim.logs.mcapio import LogError
from wpsim.logs.reader import LEGS_SCHEMA, RUNS_SCHEMA, TRACE_SCHEMA, Legs, Log, open_file
from wpsim.logs.schemas import LOG_FORMAT, TOPIC_LEGS, TOPIC_METRICS, TOPIC_RUN, TOPIC_TRACE
from wpsim.logs.writer import (
    PARTIAL_SUFFIX,
    BatchSink,
    RunTable,
    SweepLog,
    partial_path,
    robot_fields,
)

__all__ = [
    "LEGS_SCHEMA",
    "LOG_FORMAT",
    "PARTIAL_SUFFIX",
    "RUNS_SCHEMA",
    "TOPIC_LEGS",
    "TOPIC_METRICS",
    "TOPIC_RUN",
    "TOPIC_TRACE",
    "TRACE_SCHEMA",
    "BatchSink",
    "Legs",
    "Log",
    "LogError",
    "RunTable",
    "SweepLog",
    "open_log",
    "partial_path",
    "read_legs",
    "read_runs",
    "robot_fields",
    "scan_trace",
]


def open_log(path: str | os.PathLike[str], *, recover: bool = False) -> Log | shards.ShardedLog:
    """Open a wpsim sweep log and read its runs table.

    Args:
        path: an MCAP file written by ``wpsim sweep`` (or its ``.partial`` file), or a sharded
            sweep: its shard directory or a glob of its shards (:mod:`wpsim.logs.shards`),
            opened as one :class:`~wpsim.logs.shards.ShardedLog` with the same attributes.
        recover: accept an unfinished file (killed sweep, truncated copy) and use every complete
            chunk in it. A file whose name ends in ``.partial`` is always read this way.

    Raises:
        LogError: not MCAP; corrupted; truncated/unfinished without ``recover``; a log of
            another format version; a channel whose schema wpsim does not know; not a wpsim
            log. The message names the file.
    """
    if shards.is_sharded(path):
        return shards.open_shards(path, recover=recover)
    return open_file(path, recover=recover)


def read_runs(path: str | os.PathLike[str], *, recover: bool = False) -> pl.DataFrame:
    """The runs table of a log or sharded sweep (see :func:`open_log`)."""
    return open_log(path, recover=recover).runs


def read_legs(path: str | os.PathLike[str], *, recover: bool = False) -> Legs:
    """The per-leg statistics of a log (see :meth:`Log.legs`)."""
    return open_log(path, recover=recover).legs()


def scan_trace(path: str | os.PathLike[str], *, recover: bool = False) -> pl.LazyFrame:
    """The trace table of a log or sharded sweep as a lazy frame (see :meth:`Log.trace`)."""
    return open_log(path, recover=recover).trace()
