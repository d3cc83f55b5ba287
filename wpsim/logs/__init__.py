"""MCAP logs of sweeps: writing (:class:`SweepLog`) and reading into polars (:func:`open_log`).

File layout (log format 2; all channels protobuf, schemas in the file as FileDescriptorSets: see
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

from wpsim.logs.mcapio import LogError
from wpsim.logs.reader import (
    LEGS_SCHEMA,
    RUNS_SCHEMA,
    TRACE_SCHEMA,
    Legs,
    Log,
    open_log,
    read_legs,
    read_runs,
    scan_trace,
)
from wpsim.logs.schemas import LOG_FORMAT, TOPIC_LEGS, TOPIC_METRICS, TOPIC_RUN, TOPIC_TRACE
from wpsim.logs.writer import PARTIAL_SUFFIX, BatchSink, SweepLog, partial_path, robot_fields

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
    "SweepLog",
    "open_log",
    "partial_path",
    "read_legs",
    "read_runs",
    "robot_fields",
    "scan_trace",
]
