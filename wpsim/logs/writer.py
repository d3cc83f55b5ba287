"""Writing a sweep's log: one MCAP file holding every run, its trace, its legs and its metrics.

:class:`SweepLog` is a thin context manager over :class:`~wpsim.logs.mcapio.McapWriter`:

- the file is written as ``<path>.partial`` and renamed to ``<path>`` once it is complete (summary
  and footer written, fsynced). A sweep that dies leaves ``<path>.partial``: every chunk written
  before the end is intact and ``wpsim aggregate --recover`` reads it;
- :meth:`SweepLog.begin_batch` logs a batch's runs (``/wpsim/run``) and the Foxglove reference
  lines, and returns a :class:`BatchSink`, the :class:`wpsim.sim.TraceSink` to pass to
  :func:`wpsim.sim.simulate` (with ``on_complete=sink.complete``); :meth:`SweepLog.end_batch`
  logs the metrics of the runs not completed before. A run is complete when its metrics message
  is in the file; its legs (``/wpsim/legs``) and trace rows are written before it.

The time line. Log times are simulation time in integer nanoseconds on one time line for the
whole file: batch b starts when batch b − 1 has ended (at the next whole second), and within a
batch a run starts at the kernel tick (step of the batch) at which it took a lane, so a run's
samples are at ``log_start + i·dt`` (its window ``log_start`` … ``log_end`` is in its metrics
message and in the runs table), and the runs in flight at one time are the ones Foxglove shows
side by side. Every message's log time is at or after the one before it, whatever its channel
(ordered: readers replay the file without merging chunks; ``mcap doctor`` is silent): trace
blocks at their first tick, poses at their tick, legs and metrics when they are handed over (at
or after the run's end). Until the simulator hands over its kernel's tick, the sink derives it
from the rows: a run's first row is placed at the latest tick of the rows before it (at most one
tick early when a run starts a tick's rows), and each later row one tick per step after it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence

import numpy as np

from wpsim._types import I64
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.legs import ClosedLegs, LegHistograms, LegStatistics, leg_columns
from wpsim.logs import codec, foxglove, schemas
from wpsim.logs import protobuf as pb
from wpsim.logs.mcapio import CHUNK_SIZE, ZSTD_LEVEL, McapWriter, SerialWorker
from wpsim.metrics import METRIC_COLUMNS, RunMetrics

PARTIAL_SUFFIX = ".partial"
#: Rows per trace message at most (a kernel hands over 65 536 rows at a time: one block).
TRACE_BLOCK_ROWS = 1 << 17
#: Metadata record name holding the sweep's configuration and provenance.
METADATA_NAME = "wpsim"
#: Metadata record listing each run's window on the time line (written when the file completes).
WINDOWS_NAME = "wpsim.runs"
#: Metadata record listing the trace columns beyond the ideal model's (when there are any).
COLUMNS_NAME = "wpsim.columns"
NS = 1_000_000_000


def partial_path(path: str | os.PathLike[str]) -> str:
    """Where :class:`SweepLog` writes ``path`` until it is complete."""
    return os.fspath(path) + PARTIAL_SUFFIX


def ns(seconds: float) -> int:
    """Simulation time in integer nanoseconds."""
    return round(seconds * 1e9)


def robot_parameters(info: dict[str, object]) -> np.ndarray:
    """The kernel's ``par`` array (:func:`wpsim.kernel.engine.parameters`) of a RunInfo dict."""
    from wpsim.kernel.engine import parameters
    from wpsim.robot import Robot

    robot = Robot(
        wheel_track=float(info["wheel_track"]),  # type: ignore[arg-type]
        wheel_diameter=float(info["wheel_diameter"]),  # type: ignore[arg-type]
        v_ref=float(info["v_ref"]),  # type: ignore[arg-type]
        omega_ref=float(info["omega_ref"]),  # type: ignore[arg-type]
        v_min=float(info["v_min"]),  # type: ignore[arg-type]
        v_max=float(info["v_max"]),  # type: ignore[arg-type]
        omega_max=float(info["omega_max"]),  # type: ignore[arg-type]
        wheel_speed_max=float(info["wheel_speed_max"]),  # type: ignore[arg-type]
    )
    return parameters(
        robot,
        float(info["dt"]),  # type: ignore[arg-type]
        float(info["tolerance"]),  # type: ignore[arg-type]
        info["integrator"] == "exact",
    )


#: RunInfo fields that describe the robot (shared by the runs of one batch).
ROBOT_FIELDS = (
    "robot_model",
    "wheel_diameter",
    "wheel_track",
    "v_min",
    "v_max",
    "omega_max",
    "wheel_speed_max",
    "omega_ref",
    "v_ref",
)


def robot_fields(
    robot: object, model: str = schemas.IDEAL, realism: object = None
) -> dict[str, object]:
    """The robot fields of a RunInfo dict for a :class:`wpsim.robot.Robot`, its model's name
    and its :class:`wpsim.realism.Realism` (``robot_json`` then holds every parameter of the
    model and its noise seed under ``realism``: inf and none as null)."""
    import dataclasses
    import math

    values = dataclasses.asdict(robot)  # type: ignore[call-overload]
    out: dict[str, object] = {"robot_model": model}
    for name in ROBOT_FIELDS[1:]:
        out[name] = float(values[name])
    record: dict[str, object] = {"model": model, **values}
    if realism is not None and model != schemas.IDEAL:
        record["realism"] = {
            k: None if isinstance(v, float) and math.isinf(v) else v
            for k, v in realism.to_dict().items()  # type: ignore[attr-defined]
        }
    out["robot_json"] = json.dumps(record, sort_keys=True)
    return out


#: The trace fields a sink keeps of each hand-over (the rest it does not need).
_KEPT = ("x", "y", "heading", "v_cmd", "omega_cmd", "waypoint")


class BatchSink:
    """The :class:`wpsim.sim.TraceSink` of one batch: trace rows into TraceBlock messages (the
    primary columns, rows grouped by run), decimated poses into ``foxglove.PosesInFrame``
    messages (one per pose tick, every robot in flight), per-leg statistics into LegSummaries
    messages, and (:meth:`complete`) each run's metrics as it completes.

    The calls only copy what they are given and queue it: the encoding runs on the log's own
    thread (:class:`SweepLog`), in call order, while the simulation goes on. ``rows`` counts
    the robot-steps recorded and ``running`` the rows of the last call, which a progress display
    can read.

    The legs' statistics come from one of two places. With ``kernel_legs`` (a sweep: the
    simulator computes each run's per-leg sums as it steps, ``wpsim.sim.simulate(legs=...)``,
    and :meth:`complete` gets them), the rows only feed the |T| histograms, the trace and the
    poses, and :attr:`trace_fields` names the few columns that takes. Otherwise (rows made by
    hand) every statistic is measured on the rows (:class:`wpsim.legs.LegStatistics`), the same
    numbers bit for bit.
    """

    def __init__(
        self,
        log: SweepLog,
        batch: int,
        infos: Sequence[dict[str, object]],
        dt: float,
        pose_every: int,
        pose_channel: int | None,
        kernel_legs: bool = False,
    ) -> None:
        self._log = log
        self.batch = int(batch)
        self._run_ids = np.array([int(i["run"]) for i in infos], dtype=np.int64)
        self._dt = float(dt)
        self._origin = 0  # log time of tick 0, ns (set on the log thread)
        self._stride = log.stride
        self._model = str(infos[0].get("robot_model", schemas.IDEAL))
        n = self._run_ids.shape[0]
        self._start_tick = np.full(n, -1, np.int64)
        self._tick = 0  # the latest tick seen
        self._pose_every = int(pose_every)
        self._pose_channel = pose_channel
        self._poses = foxglove.PoseEncoder(n) if pose_every else None
        self._pending: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.kernel_legs = bool(kernel_legs)
        self._legs: LegStatistics | None = None
        self._hist: LegHistograms | None = None
        if self.kernel_legs:
            self._hist = LegHistograms(n)
        else:
            self._legs = LegStatistics(
                [
                    np.column_stack([np.asarray(i["waypoints_x"]), np.asarray(i["waypoints_y"])])
                    for i in infos
                ],
                robot_parameters(infos[0]),
                ideal=self._model == schemas.IDEAL,
                corridor=float(infos[0].get("corridor", DEFAULT_CORRIDOR)),  # type: ignore[arg-type]
            )
        self._closed = ClosedLegs()
        self.rows = 0
        self.lanes = n
        self.running = n
        self._completed = np.zeros(n, dtype=bool)
        if self._model != schemas.IDEAL:  # a model the reader cannot replay: keep everything
            self._kept = None
        else:
            self._kept = set(_KEPT) | ({"x_e", "y_e"} if self._stride > 1 else set())
        #: The trace fields this sink reads (:class:`wpsim.sim.TraceSink`), None for all.
        self.trace_fields: frozenset[str] | None = None
        if self.kernel_legs:
            wanted = {"cross_track"}  # the legs' |T| histograms
            if self._pose_every:
                wanted |= {"x", "y", "heading"}
            if self._stride:
                if self._kept is None:
                    wanted |= set(schemas.FLOAT_COLUMNS) | set(schemas.MODEL_COLUMNS["realistic"])
                else:
                    wanted |= self._kept
            self.trace_fields = frozenset(wanted - {"waypoint", "t"})

    # -- the clock
    def _ticks(self, run: I64, step: I64, given: np.ndarray | None) -> I64:
        """The kernel tick of each row (``given`` when the simulator hands it over, else
        derived; see the module docstring); sets the start tick of runs seen the first time."""
        start = self._start_tick[run]
        new = start < 0
        if given is not None:
            ticks = np.asarray(given, dtype=np.int64)
            if new.any():
                self._start_tick[run[new]] = ticks[new] - step[new]
        else:
            if new.any():
                known = np.where(new, -1, start + step)
                latest = np.maximum.accumulate(np.maximum(known, self._tick))
                lanes, first = np.unique(run[new], return_index=True)
                idx = np.flatnonzero(new)[first]
                self._start_tick[lanes] = latest[idx] - step[idx]
            ticks = self._start_tick[run] + step
        if ticks.size:
            self._tick = max(self._tick, int(ticks.max()))
        return ticks

    def _time(self, tick: int) -> int:
        return self._origin + ns(tick * self._dt)

    # -- rows
    def record_rows(self, run: I64, step: I64, fields: dict[str, np.ndarray]) -> None:
        """The :class:`wpsim.sim.TraceSink` protocol: R rows of any runs of the batch (``run``
        holds lane indices into the batch's runs), each run's rows in step order."""
        m = run.shape[0]
        self.rows += m
        self.running = m
        if m == 0:
            return
        kept = {
            name: np.array(value, copy=True)
            for name, value in fields.items()
            if name != "t"
            and (
                self._kept is None
                or name in self._kept
                or name not in schemas.FLOAT_COLUMNS
                or (self.kernel_legs and name == "cross_track")
            )
        }
        self._log._submit(
            self._rows,
            np.array(run, dtype=np.int64, copy=True),
            np.array(step, dtype=np.int64, copy=True),
            kept,
        )

    def _rows(self, run: I64, step: I64, fields: dict[str, np.ndarray]) -> None:
        """(On the log thread.) Encode one hand-over of rows."""
        given = fields.pop("tick", None)
        if given is None:
            ticks, self._tick = codec.row_ticks(run, step, self._start_tick, self._tick)
        else:
            ticks = self._ticks(run, step, given)
        self._flush_poses(below=int(ticks.min()))
        groups = None
        if self._stride:
            # trace blocks and poses in chunks of their own: a reader of either skips the other
            groups = codec.group_by_key(run)
            self._log._writer.close_chunk()
            self._write_trace(run, step, ticks, fields, groups)
            self._log._writer.close_chunk()
        if self._hist is not None:
            self._hist.add(run, fields["waypoint"], fields["cross_track"])
        else:
            order, seg_lane, seg_start = codec.group_by_key(run) if groups is None else groups
            self._closed.add(
                self._legs.add(order, seg_lane, seg_start, self._run_ids[seg_lane], step, fields)  # type: ignore[union-attr]
            )
        if self._poses is not None:
            self._add_poses(ticks, fields)

    def _write_trace(
        self,
        run: I64,
        step: I64,
        ticks: I64,
        fields: dict[str, np.ndarray],
        groups: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> None:
        keep = None
        if self._stride > 1:
            keep = np.flatnonzero(step % self._stride == 0)
            if keep.size == 0:
                return
            run, step, ticks = run[keep], step[keep], ticks[keep]
        given = tuple(c for c in (*schemas.FLOAT_COLUMNS, *schemas.INT_COLUMNS) if c in fields)
        extra = tuple(c for c in fields if c not in given)
        names = schemas.primary_columns(self._model, self._stride, given + extra)
        self._log._columns.update(c for c in extra if c in names)
        limit = self._log.block_rows
        for lo in range(0, run.shape[0], limit):
            hi = min(run.shape[0], lo + limit)
            if keep is None and lo == 0 and hi == run.shape[0]:
                order, seg_lane, seg_start = groups
            else:
                order, seg_lane, seg_start = codec.group_by_key(run[lo:hi])
            seg_lane, seg_start = codec.split_steps(
                order, seg_lane, seg_start, step[lo:hi], max(self._stride, 1)
            )
            cols = {}
            for name in names:
                col = fields[name] if keep is None else fields[name][keep]
                cols[name] = col[lo:hi]
            data = schemas.encode_trace_block(
                self.batch,
                self._dt,
                self._stride,
                self._run_ids[seg_lane],
                step[lo:hi][order[seg_start[:-1]]],
                seg_start,
                order,
                cols,
            )
            t = self._time(int(ticks[lo:hi].min()))
            self._log._emit(self._log._trace_channel, t, [data])

    # -- poses
    def _add_poses(self, ticks: I64, fields: dict[str, np.ndarray]) -> None:
        at = np.flatnonzero(ticks % self._pose_every == 0)
        if not at.size:
            return
        order = at[np.argsort(ticks[at], kind="stable")]
        tk = ticks[order]
        cuts = np.concatenate([[0], np.flatnonzero(np.diff(tk)) + 1, [order.size]])
        x, y, h = fields["x"][order], fields["y"][order], fields["heading"][order]
        # the latest tick may get more rows in the next hand-over: held back
        last = int(cuts[-2])
        t_last = int(tk[last])
        px, py, ph = x[last:], y[last:], h[last:]
        if self._pending is not None:
            t0, x0, y0, h0 = self._pending
            if t0 == t_last:
                px, py, ph = (
                    np.concatenate([x0, px]),
                    np.concatenate([y0, py]),
                    np.concatenate([h0, ph]),
                )
            else:
                self._pose_message(t0, x0, y0, h0)
        if len(cuts) > 2:
            times = [max(self._time(int(tk[c])), self._log._last) for c in cuts[:-2]]
            data = self._poses.encode_many(times, cuts[:-1], x, y, h)  # type: ignore[union-attr]
            for t, message in zip(times, data, strict=True):
                self._log._emit(self._pose_channel, t, [message])  # type: ignore[arg-type]
        self._pending = (t_last, px, py, ph)

    def _flush_poses(self, below: int | None = None) -> None:
        if self._pending is not None and (below is None or self._pending[0] < below):
            self._pose_message(*self._pending)
            self._pending = None

    def _pose_message(self, tick: int, x: np.ndarray, y: np.ndarray, h: np.ndarray) -> None:
        t = max(self._time(tick), self._log._last)
        data = self._poses.encode(t, x, y, h)  # type: ignore[union-attr]
        self._log._emit(self._pose_channel, t, [data])  # type: ignore[arg-type]

    # -- completions
    def complete(self, index: I64, metrics: RunMetrics, legs: np.ndarray | None = None) -> None:
        """Log runs that have completed (``index``: their lanes in the batch; ``metrics``:
        theirs, in that order): their last legs, then their metrics, after every trace row
        so far; once written, a kill leaves those runs complete in the file. It fits
        :func:`wpsim.sim.simulate`'s ``on_complete``. :meth:`SweepLog.end_batch` then logs only
        the runs not completed here. With ``kernel_legs``, ``legs`` are the runs' per-leg sums
        ((R, M, N_LEG), :data:`wpsim.sim.LegsCallback`)."""
        index = np.array(index, dtype=np.int64, copy=True)
        if self.kernel_legs and legs is None:
            raise ValueError(f"batch {self.batch}: completed runs without their per-leg sums")
        self._completed[index] = True
        self._log._submit(self._complete, index, metrics, legs)

    def _complete(self, index: I64, metrics: RunMetrics, sums: np.ndarray | None) -> None:
        run_ids = self._run_ids[index]
        if self._hist is not None:
            sizes, bins, counts = self._hist.take(index)
            cols, extra = leg_columns(run_ids, sums)  # type: ignore[arg-type]
            if sizes.shape[0] != cols["run"].shape[0]:
                raise ValueError(
                    f"batch {self.batch}: {cols['run'].shape[0]} legs but {sizes.shape[0]} "
                    "histograms (rows missing?)"
                )
            legs = (cols, sizes, bins, counts, extra) if sizes.shape[0] else None
        else:
            closed, safety = self._legs.close(index, run_ids)  # type: ignore[union-attr]
            self._closed.add(closed)
            legs = self._closed.take(run_ids, safety)
        self._log._writer.close_chunk()  # legs, then metrics: small chunks of their own
        if legs is not None:
            data = schemas.encode_legs(*legs)
            self._log._emit(self._log._legs_channel, self._time(self._tick), [data])
            self._log._writer.close_chunk()
        self._log._write_metrics(self, index, metrics)

    def window(self, index: I64, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(log_start, log_end) ns of runs ``index`` with ``steps`` posture updates: from their
        start tick (0 for a run whose rows were never seen, e.g. logged without rows)."""
        start = np.maximum(self._start_tick[index], 0)
        t0 = self._origin + np.round(start * self._dt * 1e9).astype(np.int64)
        t1 = self._origin + np.round((start + steps) * self._dt * 1e9).astype(np.int64)
        return t0, t1

    def close(self) -> None:
        """Write what is still held back (the poses of the last tick)."""
        self._log._submit(self._flush_poses)


class SweepLog:
    """One sweep's MCAP log (see the module docstring). Use as a context manager.

    Args:
        path: the final file; written as ``<path>.partial`` until complete.
        metadata: string key/values for the ``wpsim`` Metadata record (configuration, version,
            git commit, command line); written first, with ``log_format``, ``trace`` and
            ``pose_rate`` added.
        trace: ``"full"`` (every step of every run, the default), ``"every:K"`` (every K-th
            step of each run) or ``"none"`` (legs, metrics and poses only); True and False mean
            full and none.
        pose_rate: rate of the Foxglove pose topics, Hz of simulation time (0: none).
        chunk_size: uncompressed chunk size, bytes; zstd_level: compression level.
        overwrite_partial: replace a ``<path>.partial`` left by an earlier sweep (otherwise an
            error, since it may be the only copy of an interrupted sweep).
        block_rows: rows per trace message at most.

    Raises:
        FileExistsError: ``<path>.partial`` exists and ``overwrite_partial`` is False.
        ValueError: a bad trace setting, pose rate or block size.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: dict[str, str],
        trace: bool | str = "full",
        pose_rate: float = 10.0,
        chunk_size: int = CHUNK_SIZE,
        zstd_level: int = ZSTD_LEVEL,
        overwrite_partial: bool = False,
        block_rows: int = TRACE_BLOCK_ROWS,
    ) -> None:
        from wpsim import __version__

        self.path = os.fspath(path)
        self.partial = partial_path(self.path)
        self.trace, self.stride = schemas.trace_mode(trace)
        if os.path.exists(self.partial) and not overwrite_partial:
            raise FileExistsError(
                f"{self.partial} exists (left by an interrupted sweep?); read it with "
                "'wpsim aggregate --recover', or remove it, or pass --force to overwrite it"
            )
        if pose_rate < 0 or not np.isfinite(pose_rate):
            raise ValueError(f"pose_rate must be a finite number >= 0 Hz, got {pose_rate}")
        parent = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(parent, exist_ok=True)
        if block_rows < 1:
            raise ValueError(f"block_rows must be >= 1, got {block_rows}")
        self.block_rows = int(block_rows)
        self._pose_rate = float(pose_rate)
        self._writer = McapWriter(
            self.partial,
            chunk_size=chunk_size,
            zstd_level=zstd_level,
            library=f"wpsim {__version__}",
        )
        self._batches: set[int] = set()
        self._runs_logged = 0
        self._started = False  # a batch has taken the time line's start
        self._finished = False
        self._worker = SerialWorker("wpsim-log", 4)
        self._last = 0  # the latest log time written, ns
        self._windows: dict[int, tuple[int, int, int]] = {}
        self._columns: set[str] = set()  # trace columns beyond the ideal model's
        self._describe: dict[int, str] = {}
        w = self._writer
        md = dict(metadata)
        md.update(
            log_format=str(schemas.LOG_FORMAT),
            trace=self.trace,
            pose_rate=f"{self._pose_rate:g}",
            time_line=(
                "log times are simulation time, ns: batch b starts after batch b-1 ends; a "
                "run's samples are at log_start + i*dt (runs table: log_start, log_end)"
            ),
        )
        w.add_metadata(METADATA_NAME, md)
        sid = {
            name: w.register_schema(name, "protobuf", schemas.WPSIM_DESCRIPTOR_SET)
            for name in schemas.MESSAGES
        }
        self._fox_schemas = {
            name: w.register_schema(name, "protobuf", data)
            for name, data in foxglove.DESCRIPTOR_SETS.items()
        }
        units = {"units": "lengths mm, angles rad, times s, velocities mm/s and rad/s"}
        self._run_channel = w.register_channel(
            schemas.TOPIC_RUN, "protobuf", sid["wpsim.RunInfo"], units
        )
        self._metrics_channel = w.register_channel(
            schemas.TOPIC_METRICS, "protobuf", sid["wpsim.RunMetrics"], units
        )
        self._legs_channel = w.register_channel(
            schemas.TOPIC_LEGS, "protobuf", sid["wpsim.LegSummaries"], units
        )
        self._trace_channel = w.register_channel(
            schemas.TOPIC_TRACE,
            "protobuf",
            sid["wpsim.TraceBlock"],
            {**units, "trace": self.trace},
        )

    @property
    def bytes_written(self) -> int:
        return self._writer.bytes_written

    # -- the log thread
    def _raise(self) -> None:
        error = self._worker.take_error()
        if error is not None:
            raise RuntimeError(f"{self.partial}: writing the log failed: {error}") from error

    def _submit(self, fn: Callable[..., object], *args: object) -> None:
        """Run ``fn(*args)`` on the log thread, after everything submitted before."""
        self._raise()
        self._worker.submit(fn, *args)

    def _drain(self) -> None:
        """Wait until the log thread has done every job submitted."""
        self._worker.drain()
        self._raise()

    def _emit(self, channel: int, t: int, parts: list[bytes | memoryview | np.ndarray]) -> None:
        """A message at log time ``t`` ns, or at the latest time written if that is later."""
        t = max(int(t), self._last)
        self._last = t
        self._writer.add_message(channel, t, parts)  # type: ignore[arg-type]

    def begin_batch(
        self,
        batch: int,
        runs: Sequence[dict[str, object]],
        *,
        controller: str,
        dt: float,
        kernel_legs: bool = False,
    ) -> BatchSink:
        """Log a batch's runs and return the trace sink for its simulation.

        Args:
            batch: batch number, unique in the file.
            runs: one dict per lane, in lane order, with every field of ``wpsim.RunInfo``
                (see ``wpsim/logs/wpsim.proto``); the robot fields (:func:`robot_fields`) must
                be the same for every run of the batch.
            controller: the batch's controller name (colors the Foxglove lines).
            dt: time step, s.
            kernel_legs: the simulator hands over each run's per-leg sums with its completion
                (:meth:`BatchSink.complete`); else they are measured on the rows.
        """
        if batch in self._batches:
            raise ValueError(f"batch {batch} was already logged")
        if not runs:
            raise ValueError(f"batch {batch} has no runs")
        self._batches.add(batch)
        for name in (*ROBOT_FIELDS, "dt", "tolerance", "integrator"):
            values = {str(info.get(name)) for info in runs}
            if len(values) > 1:
                raise ValueError(f"batch {batch}: its runs differ in {name} ({sorted(values)})")
        for lane, info in enumerate(runs):
            if info["lane"] != lane or info["batch"] != batch:
                raise ValueError(f"run {info['run']}: lane/batch do not match its position")
        pose_every = max(1, round(1.0 / (self._pose_rate * dt))) if self._pose_rate > 0 else 0
        sink = BatchSink(self, batch, runs, dt, pose_every, None, kernel_legs)
        self._runs_logged += len(runs)
        self._submit(self._begin, sink, list(runs), controller, dt)
        return sink

    def _begin(
        self, sink: BatchSink, runs: list[dict[str, object]], controller: str, dt: float
    ) -> None:
        """(On the log thread.) The batch's RunInfo messages and Foxglove lines, at the start
        of its stretch of the time line: the next whole second after everything so far."""
        batch = sink.batch
        origin = (self._last // NS + 1) * NS if self._started else 0
        self._started = True
        sink._origin = origin
        w = self._writer
        for info in runs:
            # a RunInfo from before the safety metrics: their default corridor (as its legs use)
            info = {"corridor": DEFAULT_CORRIDOR, **info}
            self._emit(self._run_channel, origin, [pb.encode(schemas.RUN_INFO, info)])
            self._describe[int(info["run"])] = (  # type: ignore[call-overload]
                f"{info['scenario']} {info['path']}, {info['controller']} "
                f"({info['gain_set']} gains), batch {batch}"
            )
        if sink._pose_every:
            scene = foxglove.scene_update(
                [int(r["run"]) for r in runs],  # type: ignore[call-overload]
                [np.column_stack([r["waypoints_x"], r["waypoints_y"]]) for r in runs],
                [
                    {
                        "scenario": str(r["scenario"]),
                        "controller": controller,
                        "path": str(r["path"]),
                    }
                    for r in runs
                ],
                controller,
                t_ns=origin,
            )
            paths_channel = w.register_channel(
                foxglove.paths_topic(batch),
                "protobuf",
                self._fox_schemas[foxglove.SCENE_UPDATE],
                {"units": "m"},
            )
            self._emit(paths_channel, origin, [scene])
            sink._pose_channel = w.register_channel(
                foxglove.poses_topic(batch),
                "protobuf",
                self._fox_schemas[foxglove.POSES_IN_FRAME],
                {"units": "m", "rate_hz": f"{1.0 / (sink._pose_every * dt):g}"},
            )
        w.close_chunk()  # the runs sit in a small chunk of their own: fast to list

    def end_batch(self, sink: BatchSink, metrics: RunMetrics, *, dt: float) -> None:
        """Write the batch's held-back poses, then the legs and metrics of the runs not already
        logged by :meth:`BatchSink.complete`; returns once everything of the batch is handed
        to the file writer."""
        if len(metrics) != sink.lanes:
            raise ValueError(f"batch {sink.batch}: {len(metrics)} metrics for {sink.lanes} runs")
        sink.close()
        rest = np.flatnonzero(~sink._completed)
        if rest.size:
            if sink.kernel_legs:
                raise ValueError(
                    f"batch {sink.batch}: {rest.size} runs were not completed with their legs"
                )
            sink.complete(rest, metrics.take(rest))
        self._submit(self._writer.close_chunk)
        self._drain()

    def _write_metrics(self, sink: BatchSink, index: np.ndarray, metrics: RunMetrics) -> None:
        """One ``wpsim.RunMetrics`` message per run ``index`` (lanes of the sink's batch), in a
        chunk of their own, at the hand-over (at or after each run's end)."""
        w = self._writer
        cols = {name: getattr(metrics, name) for name in METRIC_COLUMNS}
        cols["run"] = sink._run_ids[index]
        start, end = sink.window(index, np.asarray(metrics.steps, dtype=np.int64))
        cols["log_start"], cols["log_end"] = start, end
        records = pb.encode_fixed(schemas.RUN_METRICS, cols)
        data = memoryview(records.tobytes())
        size = records.dtype.itemsize
        for lane in range(len(index)):
            run = int(cols["run"][lane])
            self._windows[run] = (int(start[lane]), int(end[lane]), sink.batch)
            self._emit(
                self._metrics_channel, int(end[lane]), [data[lane * size : (lane + 1) * size]]
            )
        w.close_chunk()

    def finish(self) -> str:
        """Complete the file (with the ``wpsim.runs`` metadata record: each run's window) and
        rename it to its final path; returns the path."""
        self._drain()
        self._worker.close()
        if self._columns:
            self._writer.add_metadata(
                COLUMNS_NAME, {"trace_columns": ",".join(sorted(self._columns))}
            )
        self._writer.add_metadata(
            WINDOWS_NAME,
            {
                str(run): f"{t0 / NS:.6f} s to {t1 / NS:.6f} s: {self._describe.get(run, '')}"
                for run, (t0, t1, _b) in sorted(self._windows.items())
            },
        )
        self._writer.finish()
        self._writer.close()
        os.replace(self.partial, self.path)
        self._finished = True
        return self.path

    def abort(self) -> None:
        """Stop writing, leaving ``<path>.partial`` with everything written so far."""
        try:
            self._worker.close()  # what is queued is written (a few hand-overs at most)
            self._writer.close_chunk()
        finally:
            self._writer.close()

    def __enter__(self) -> SweepLog:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if self._finished:
            return
        if exc_type is None:
            self.finish()
        else:
            self.abort()
