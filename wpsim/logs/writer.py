"""Writing a sweep's log: one MCAP file holding every run, its trace, its legs and its metrics.

:class:`SweepLog` is a thin context manager over :class:`~wpsim.logs.mcapio.McapWriter`:

- the file is written as ``<path>.partial`` and renamed to ``<path>`` once it is complete (summary
  and footer written, fsynced). A sweep that dies leaves ``<path>.partial``: every chunk up to
  the last metrics written is intact (a batch's runs and metrics are durable chunks, its trace,
  poses and legs are handed to the OS with the metrics after them: every complete run is in it)
  and ``wpsim aggregate --recover`` reads it;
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

import collections
import contextlib
import json
import os
import signal
import threading
from collections.abc import Callable, Sequence

import numpy as np

from wpsim._types import I64
from wpsim.kernel import stages as st
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.legs import ClosedLegs, LegStatistics, leg_columns, leg_histograms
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
#: Test hook (tests/logs/test_recovery.py): with this environment variable set to N ≥ 1, the
#: process SIGKILLs itself right after the N-th run's metrics are written to the OS (a kill at a
#: deterministic point of a sweep, instead of a race against a timer). Unset in normal use.
KILL_AFTER_RUNS_ENV = "WPSIM_TEST_KILL_AFTER_RUNS"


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


class RunTable:
    """A batch's ``wpsim.RunInfo`` messages as columns, one row per lane (N runs), to be encoded
    all at once (:func:`wpsim.logs.protobuf.encode_many`).

    Args:
        columns: every field of ``wpsim.RunInfo`` but ``waypoints_x``, ``waypoints_y`` and
            ``turn_angles``, each either shared by the batch (a number or a string;
            ``gain_names`` a list of str) or per run: (N,) values (strings for a string field),
            ``gains`` (N, K). ``corridor`` defaults to the safety metrics' default.
        xy, count, row: the runs' polylines, (P, M, 2) mm with each one's last waypoint repeated
            past its end, (P,) waypoints each, and (N,) each run's polyline.
        turn_angles: (P, max(M − 2, 0)) each polyline's signed turns, rad (its first
            count − 2), or a :class:`~wpsim.logs.protobuf.Ragged` of each run's packed turns.
    """

    def __init__(
        self,
        columns: dict[str, object],
        xy: np.ndarray,
        count: np.ndarray,
        row: np.ndarray,
        turn_angles: np.ndarray | pb.Ragged,
    ) -> None:
        self.columns = {"corridor": DEFAULT_CORRIDOR, **columns}
        self.xy = np.asarray(xy, dtype=np.float64)
        self.count = np.asarray(count, dtype=np.int64)
        self.row = np.asarray(row, dtype=np.int64)
        self.n = int(self.row.shape[0])
        self._turns = turn_angles
        missing = [
            f.name
            for f in schemas.RUN_INFO.fields
            if f.name not in self.columns and f.name not in _WAYPOINT_FIELDS
        ]
        if missing:
            raise KeyError(f"wpsim.RunInfo: no value for field(s) {', '.join(missing)}")

    @classmethod
    def from_dicts(cls, infos: Sequence[dict[str, object]]) -> RunTable:
        """The table of RunInfo dicts (one per lane, in lane order; for logs made by hand)."""
        infos = [{"corridor": DEFAULT_CORRIDOR, **i} for i in infos]
        wps = [
            np.column_stack([np.asarray(i["waypoints_x"]), np.asarray(i["waypoints_y"])])
            for i in infos
        ]
        n = len(infos)
        m = max(len(w) for w in wps)
        xy = np.zeros((n, m, 2))
        for j, w in enumerate(wps):
            xy[j, : len(w)] = w
            xy[j, len(w) :] = w[-1]
        columns: dict[str, object] = {}
        for f in schemas.RUN_INFO.fields:
            if f.name in _WAYPOINT_FIELDS:
                continue
            values = [i[f.name] for i in infos]
            if f.repeated and f.type == "string":
                if any(list(v) != list(values[0]) for v in values):  # type: ignore[call-overload]
                    raise ValueError(f"runs of one batch differ in {f.name}")
                columns[f.name] = [str(v) for v in values[0]]  # type: ignore[union-attr]
            elif f.repeated:  # (converted when encoded: on the batch's thread)
                columns[f.name] = np.array(values, dtype=object).reshape(n, -1)
            elif f.type == "string":
                columns[f.name] = np.array([str(v) for v in values], dtype=np.str_)
            else:
                columns[f.name] = np.array(values)
        turns = [np.ascontiguousarray(i["turn_angles"], dtype="<f8") for i in infos]
        packed = pb.Ragged.of(
            np.concatenate([t.view(np.uint8) for t in turns]), np.array([t.nbytes for t in turns])
        )
        return cls(columns, xy, np.array([len(w) for w in wps]), np.arange(n), packed)

    def value(self, name: str) -> np.ndarray:
        """(N,) the column ``name``, per run."""
        v = self.columns[name]
        return np.broadcast_to(np.asarray(v), (self.n,)) if np.ndim(v) == 0 else np.asarray(v)

    def shared(self, name: str) -> object:
        """The value of ``name`` that every run of the batch shares (ValueError otherwise)."""
        v = self.columns[name]
        if np.ndim(v) == 0:
            return v.item() if isinstance(v, np.generic) else v
        values = np.unique(np.asarray(v).astype(str))
        if values.shape[0] > 1:
            raise ValueError(f"its runs differ in {name} ({sorted(values.tolist())})")
        return np.asarray(v).reshape(-1)[0].item()

    def waypoints(self, lane: int) -> np.ndarray:
        """(M_i, 2) the waypoints of run ``lane``, mm."""
        p = self.row[lane]
        return self.xy[p, : self.count[p]]

    def encoded(self) -> pb.Ragged:
        """Every run's RunInfo message, in lane order."""
        xs = pb.Ragged.rows(self.xy[:, :, 0], self.count).take(self.row)
        ys = pb.Ragged.rows(self.xy[:, :, 1], self.count).take(self.row)
        if isinstance(self._turns, pb.Ragged):
            turns = self._turns
        else:
            turns = pb.Ragged.rows(self._turns, np.maximum(self.count - 2, 0)).take(self.row)
        values = {**self.columns, "waypoints_x": xs, "waypoints_y": ys, "turn_angles": turns}
        return pb.encode_many(schemas.RUN_INFO, values, self.n)


_WAYPOINT_FIELDS = ("waypoints_x", "waypoints_y", "turn_angles")


class BatchSink:
    """The :class:`wpsim.sim.TraceSink` of one batch: trace rows into TraceBlock messages (the
    primary columns, rows grouped by run), decimated poses into ``foxglove.PosesInFrame``
    messages (one per pose tick, every robot in flight), per-leg statistics into LegSummaries
    messages, and (:meth:`complete`) each run's metrics as it completes.

    The calls only copy what they are given and queue it. The batch's own thread then does the
    work (the clock, the |T| histograms, the trace encoding, the legs), in call order, while
    the simulation goes on, and leaves what the file gets as a script of writes (messages at
    ticks of the batch, chunk ends) that the log plays into the file in batch order
    (:class:`SweepLog`): so several batches may be simulated at once, on several cores, and the
    file is the one a sweep of one batch after the other writes, byte for byte. ``rows``
    counts the robot-steps recorded and ``running`` the rows of the last call, which a progress
    display can read.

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
        table: RunTable,
        dt: float,
        pose_every: int,
        pose_channel: int | None,
        kernel_legs: bool = False,
    ) -> None:
        self._log = log
        self.batch = int(batch)
        self.table = table
        self._run_ids = np.asarray(table.value("run"), dtype=np.int64).copy()
        self._dt = float(dt)
        self._origin = 0  # log time of tick 0, ns (set when the log plays the batch's start)
        self._stride = log.stride
        self._model = str(table.shared("robot_model"))
        n = self._run_ids.shape[0]
        self._start_tick = np.full(n, -1, np.int64)
        self._tick = 0  # the latest tick seen
        self._pose_every = int(pose_every)
        self._pose_channel = pose_channel
        self._poses = foxglove.PoseEncoder(n) if pose_every else None
        self._pending: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.kernel_legs = bool(kernel_legs)
        self._legs: LegStatistics | None = None
        if not self.kernel_legs:
            robot = {k: table.shared(k) for k in (*ROBOT_FIELDS, "dt", "tolerance", "integrator")}
            self._legs = LegStatistics(
                [table.waypoints(j) for j in range(n)],
                robot_parameters(robot),
                ideal=self._model == schemas.IDEAL,
                corridor=float(table.shared("corridor")),  # type: ignore[arg-type]
            )
        self._closed = ClosedLegs()
        self.rows = 0
        self.lanes = n
        self.running = n
        self._completed = np.zeros(n, dtype=bool)
        if self._model != schemas.IDEAL:  # a model the reader cannot replay: keep everything
            self._kept = None
        else:
            self._kept = schemas.ideal_stored(self._stride)  # the fields a sink keeps
        #: The trace fields and rows this sink reads (:class:`wpsim.sim.TraceSink`): None and
        #: every row (rows made by hand), or, with ``kernel_legs``, the trace's columns of the
        #: trace's steps and the pose of the Foxglove pose ticks.
        self.trace_fields: frozenset[str] | None = None
        self.trace_rows = (1, 0)
        if self.kernel_legs:
            wanted: set[str] = set()
            if self._pose_every:
                wanted |= {"x", "y", "heading"}
            if self._stride:
                if self._kept is None:
                    wanted |= set(schemas.FLOAT_COLUMNS) | set(schemas.MODEL_COLUMNS["realistic"])
                else:
                    wanted |= self._kept
            self.trace_fields = frozenset(wanted - {"waypoint", "t"})
            self.trace_rows = (self._stride, self._pose_every if self._stride != 1 else 0)
        # the script the log plays into the file (appended here, taken by the log's thread)
        self._script: collections.deque[tuple] = collections.deque()
        self._buffered = 0  # bytes of the script not played yet (about)
        self._worker = SerialWorker(f"wpsim-batch{self.batch}", 4)
        self._ended = False  # end_batch has run: the batch's thread is done
        self._played = threading.Event()  # the log has played the batch's end

    # -- the batch's thread and its script
    def _submit(self, fn: Callable[..., object], *args: object) -> None:
        """Run ``fn(*args)`` on the batch's thread, after everything submitted before."""
        self._log._raise()
        self._raise()
        self._worker.submit(fn, *args)

    def _raise(self) -> None:
        error = self._worker.take_error()
        if error is not None:
            raise RuntimeError(f"{self._log.partial}: writing the log failed: {error}") from error

    def _put(self, *op: object, size: int = 0) -> None:
        """(On the batch's thread.) Append a write to the script; wait while the batch is not
        the one being played and its script holds more than :data:`SCRIPT_BYTES`."""
        self._buffered += size
        self._script.append(op)
        self._log._wake()
        if size and self._buffered > SCRIPT_BYTES:
            self._log._wait_turn(self)

    # -- the clock
    def _ticks(self, run: I64, step: I64, given: np.ndarray | None) -> I64:
        """The kernel tick of each row (``given`` when the simulator hands it over, else
        derived; see the module docstring); sets the start tick of runs seen the first time."""
        if given is None:
            ticks, self._tick = codec.row_ticks(run, step, self._start_tick, self._tick)
            return ticks
        ticks = np.asarray(given, dtype=np.int64)
        new = self._start_tick[run] < 0
        if new.any():
            self._start_tick[run[new]] = ticks[new] - step[new]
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
            and (self._kept is None or name in self._kept or name not in schemas.FLOAT_COLUMNS)
        }
        self._submit(
            self._rows,
            np.array(run, dtype=np.int64, copy=True),
            np.array(step, dtype=np.int64, copy=True),
            kept,
        )

    def _rows(self, run: I64, step: I64, fields: dict[str, np.ndarray]) -> None:
        """(On the batch's thread.) One hand-over of rows."""
        ticks = self._ticks(run, step, fields.pop("tick", None))
        self._flush_poses(below=int(ticks.min()))
        groups = None
        if self._stride:
            # trace blocks and poses in chunks of their own: a reader of either skips the other
            groups = codec.group_by_key(run)
            self._put("close")
            self._write_trace(run, step, ticks, fields, groups)
            self._put("close")
        if self._legs is not None:  # rows made by hand: measure the legs on them
            order, seg_lane, seg_start = codec.group_by_key(run) if groups is None else groups
            self._closed.add(
                self._legs.add(order, seg_lane, seg_start, self._run_ids[seg_lane], step, fields)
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
        columns = tuple(c for c in extra if c in names)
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
            self._put("trace", int(ticks[lo:hi].min()), data, columns, size=data.nbytes)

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
                self._put("pose", t0, x0, y0, h0, size=24 * x0.size)
        if len(cuts) > 2:
            ticks_at = [int(tk[c]) for c in cuts[:-2]]
            self._put("poses", ticks_at, cuts[:-1], x, y, h, size=24 * x.size)
        self._pending = (t_last, px, py, ph)

    def _flush_poses(self, below: int | None = None) -> None:
        if self._pending is not None and (below is None or self._pending[0] < below):
            t0, x0, y0, h0 = self._pending
            self._put("pose", t0, x0, y0, h0, size=24 * x0.size)
            self._pending = None

    # -- completions
    def complete(self, index: I64, metrics: RunMetrics, legs: object = None) -> None:
        """Log runs that have completed (``index``: their lanes in the batch; ``metrics``:
        theirs, in that order): their last legs, then their metrics, after every trace row
        so far; once written, a kill leaves those runs complete in the file. It fits
        :func:`wpsim.sim.simulate`'s ``on_complete``. :meth:`SweepLog.end_batch` then logs only
        the runs not completed here. With ``kernel_legs``, ``legs`` is the simulator's
        :class:`wpsim.sim.LegHandover` of those runs (their per-leg sums, |T| bins and start
        ticks, the kernel's tick)."""
        index = np.array(index, dtype=np.int64, copy=True)
        if self.kernel_legs and legs is None:
            raise ValueError(f"batch {self.batch}: completed runs without their per-leg sums")
        self._completed[index] = True
        self._submit(self._complete, index, metrics, legs)

    def _complete(self, index: I64, metrics: RunMetrics, handover: object) -> None:
        run_ids = self._run_ids[index]
        if handover is not None:
            sums = handover.sums  # type: ignore[attr-defined]
            self._start_tick[index] = handover.start  # type: ignore[attr-defined]
            self._tick = max(self._tick, int(handover.tick))  # type: ignore[attr-defined]
            cols, extra = leg_columns(run_ids, sums)
            n_legs = (sums[:, :, st.LG_SAMPLES] > 0).sum(axis=1)
            try:
                sizes, bins, counts = leg_histograms(
                    handover.bins,  # type: ignore[attr-defined]
                    handover.counts,  # type: ignore[attr-defined]
                    n_legs,
                    cols["samples"],
                )
            except ValueError as exc:
                raise ValueError(f"batch {self.batch}: {exc}") from None
            legs = (cols, sizes, bins, counts, extra) if sizes.shape[0] else None
        else:
            closed, safety = self._legs.close(index, run_ids)  # type: ignore[union-attr]
            self._closed.add(closed)
            legs = self._closed.take(run_ids, safety)
        self._put("close")  # legs, then metrics: small chunks of their own
        if legs is not None:
            data = schemas.encode_legs(*legs)
            self._put("legs", self._tick, data, size=len(data))
            self._put("close")
        start = np.maximum(self._start_tick[index], 0)
        self._put("metrics", index, start, metrics, size=200 * index.size)

    def window(self, index: I64, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(log_start, log_end) ns of runs ``index`` with ``steps`` posture updates: from their
        start tick (0 for a run whose rows were never seen, e.g. logged without rows)."""
        return self._window(np.maximum(self._start_tick[index], 0), steps)

    def _window(self, start: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t0 = self._origin + np.round(start * self._dt * 1e9).astype(np.int64)
        t1 = self._origin + np.round((start + steps) * self._dt * 1e9).astype(np.int64)
        return t0, t1

    def close(self) -> None:
        """Write what is still held back (the poses of the last tick)."""
        self._submit(self._flush_poses)

    def _end(self) -> None:
        self._put("close")
        self._put("end")


#: Bytes of its script a batch may hold while an earlier batch is still being written: its
#: thread (and so its simulation) waits beyond, so batches simulated ahead use bounded memory.
SCRIPT_BYTES = 256 << 20


class SweepLog:
    """One sweep's MCAP log (see the module docstring). Use as a context manager.

    Batches may be simulated at once (each :class:`BatchSink` does its work on a thread of its
    own); the log plays their scripts into the file in the order of :meth:`begin_batch`, each
    batch once the one before it has ended, so the file is the same whichever way.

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
        self._started = False  # a batch has taken the time line's start
        self._finished = False
        self._worker = SerialWorker("wpsim-log", 4)
        self._last = 0  # the latest log time written, ns
        # the batches begun, in order, whose scripts are not all played yet
        self._queue: collections.deque[BatchSink] = collections.deque()
        self._turn = threading.Condition()  # notified as scripts are played
        self._woken = False
        self._aborting = False
        # each metrics hand-over's runs and windows; each batch's runs and descriptions
        self._windows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._columns: set[str] = set()  # trace columns beyond the ideal model's
        self._describe: list[tuple[np.ndarray, np.ndarray]] = []
        self._kill_after = int(os.environ.get(KILL_AFTER_RUNS_ENV) or 0)  # the test hook
        self._metrics_written = 0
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
        """Wait until every batch's thread has done its work and the log has played every
        script it holds (the batches not ended wait for more)."""
        for sink in list(self._queue):
            if not sink._ended:
                sink._worker.drain()
            sink._raise()
        self._worker.drain()
        self._raise()

    def _wake(self) -> None:
        """(From a batch's thread.) Have the log thread play what the scripts hold."""
        with self._turn:
            if self._woken:
                return
            self._woken = True
        self._worker.submit(self._play)

    def _wait_turn(self, sink: BatchSink) -> None:
        """(On a batch's thread.) Wait until ``sink`` is the batch being played (or the log
        failed)."""
        with self._turn:
            while (
                self._queue
                and self._queue[0] is not sink
                and self._worker.error is None
                and not self._aborting
            ):
                self._turn.wait(1.0)

    def _play(self) -> None:
        """(On the log thread.) Play the scripts into the file: the first batch's as far as it
        goes, and once it has ended, the next one's."""
        with self._turn:
            self._woken = False
        while self._queue:
            sink = self._queue[0]
            while sink._script:
                op = sink._script.popleft()
                if op[0] == "end":
                    sink._played.set()
                    break
                self._play_op(sink, op)
            if not sink._played.is_set():
                break
            with self._turn:
                self._queue.popleft()
                self._turn.notify_all()
        with self._turn:
            self._turn.notify_all()

    def _play_op(self, sink: BatchSink, op: tuple) -> None:
        kind = op[0]
        w = self._writer
        if kind == "close":  # trace, poses, legs: made durable by the metrics after them
            w.close_chunk(durable=False)
        elif kind == "trace":
            _, tick, data, columns = op
            self._columns.update(columns)
            self._emit(self._trace_channel, sink._time(tick), [data])
            sink._buffered -= data.nbytes
        elif kind == "legs":
            _, tick, data = op
            self._emit(self._legs_channel, sink._time(tick), [data])
            sink._buffered -= len(data)
        elif kind == "pose":
            _, tick, x, y, h = op
            t = max(sink._time(tick), self._last)
            data = sink._poses.encode(t, x, y, h)  # type: ignore[union-attr]
            self._emit(sink._pose_channel, t, [data])  # type: ignore[arg-type]
            sink._buffered -= 24 * x.size
        elif kind == "poses":
            _, ticks, cuts, x, y, h = op
            times = [max(sink._time(t), self._last) for t in ticks]
            messages = sink._poses.encode_many(times, cuts, x, y, h)  # type: ignore[union-attr]
            # one call for the hand-over's messages: the records of as many _emit calls, without
            # the ~4 us of Python each one cost (a message per pose tick)
            self._emit_many(sink._pose_channel, np.asarray(times, np.int64), messages)  # type: ignore[arg-type]
            sink._buffered -= 24 * x.size
        elif kind == "metrics":
            _, index, start, metrics = op
            self._write_metrics(sink, index, start, metrics)
            sink._buffered -= 200 * index.size
        elif kind == "begin":
            _, encoded, controller, dt = op
            self._begin(sink, encoded, controller, dt)
        else:  # pragma: no cover - a bug
            raise ValueError(f"unknown log script entry {kind!r}")

    def _emit(self, channel: int, t: int, parts: list[bytes | memoryview | np.ndarray]) -> None:
        """A message at log time ``t`` ns, or at the latest time written if that is later."""
        t = max(int(t), self._last)
        self._last = t
        self._writer.add_message(channel, t, parts)  # type: ignore[arg-type]

    def _emit_many(self, channel: int, times: np.ndarray, messages: pb.Ragged) -> None:
        """Messages at log times ``times`` ns (each at the latest time written, if that is
        later), as many :meth:`_emit` calls would write them."""
        t = np.maximum.accumulate(np.maximum(np.asarray(times, dtype=np.int64), self._last))
        if t.shape[0]:
            self._last = int(t[-1])
        self._writer.add_messages(channel, t, messages.data, messages.offsets)

    def begin_batch(
        self,
        batch: int,
        runs: Sequence[dict[str, object]] | RunTable,
        *,
        controller: str,
        dt: float,
        kernel_legs: bool = False,
    ) -> BatchSink:
        """Log a batch's runs and return the trace sink for its simulation. The batch is
        written after every batch begun before it.

        Args:
            batch: batch number, unique in the file.
            runs: the batch's RunInfo messages: a :class:`RunTable`, or one dict per lane, in
                lane order, with every field of ``wpsim.RunInfo`` (see
                ``wpsim/logs/wpsim.proto``); the robot fields (:func:`robot_fields`) must be
                the same for every run of the batch.
            controller: the batch's controller name (colors the Foxglove lines).
            dt: time step, s.
            kernel_legs: the simulator hands over each run's per-leg sums with its completion
                (:meth:`BatchSink.complete`); else they are measured on the rows.
        """
        self._raise()
        if batch in self._batches:
            raise ValueError(f"batch {batch} was already logged")
        if not isinstance(runs, RunTable):
            if not runs:
                raise ValueError(f"batch {batch} has no runs")
            runs = RunTable.from_dicts(runs)
        if runs.n == 0:
            raise ValueError(f"batch {batch} has no runs")
        self._batches.add(batch)
        for name in (*ROBOT_FIELDS, "dt", "tolerance", "integrator"):
            try:
                runs.shared(name)
            except ValueError as exc:
                raise ValueError(f"batch {batch}: {exc}") from None
        lanes = runs.value("lane")
        bad = np.flatnonzero((lanes != np.arange(runs.n)) | (runs.value("batch") != batch))
        if bad.size:
            raise ValueError(
                f"run {runs.value('run')[bad[0]]}: lane/batch do not match its position"
            )
        pose_every = max(1, round(1.0 / (self._pose_rate * dt))) if self._pose_rate > 0 else 0
        sink = BatchSink(self, batch, runs, dt, pose_every, None, kernel_legs)
        with self._turn:
            self._queue.append(sink)
        sink._submit(lambda: sink._put("begin", runs.encoded(), controller, dt))
        return sink

    def _begin(self, sink: BatchSink, encoded: pb.Ragged, controller: str, dt: float) -> None:
        """(On the log thread.) The batch's RunInfo messages and Foxglove lines, at the start
        of its stretch of the time line: the next whole second after everything so far."""
        batch = sink.batch
        runs = sink.table
        origin = (self._last // NS + 1) * NS if self._started else 0
        self._started = True
        sink._origin = origin
        w = self._writer
        self._emit_many(self._run_channel, np.full(runs.n, origin), encoded)
        text = np.strings.add
        describe = text(text(runs.value("scenario").astype(np.str_), " "), runs.value("path"))
        describe = text(text(describe, ", "), runs.value("controller").astype(np.str_))
        describe = text(text(describe, " ("), runs.value("gain_set").astype(np.str_))
        self._describe.append((sink._run_ids, text(describe, f" gains), batch {batch}")))
        if sink._pose_every:
            scene = foxglove.scene_update_many(
                sink._run_ids,
                (runs.xy, runs.count, runs.row),
                {
                    "scenario": runs.columns["scenario"],
                    "controller": controller,
                    "path": runs.columns["path"],
                },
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

    def end_batch(
        self, sink: BatchSink, metrics: RunMetrics, *, dt: float, wait: bool = True
    ) -> None:
        """Write the batch's held-back poses, then the legs and metrics of the runs not already
        logged by :meth:`BatchSink.complete`, and end the batch; returns once the batch's
        thread has done its work and (``wait``) the log has written everything of the batch
        (after every batch begun before it)."""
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
        sink._submit(sink._end)
        sink._worker.drain()
        sink._raise()
        sink._worker.close()
        sink._ended = True
        if wait:
            self._wait_played(sink)

    def _abandon(self) -> None:
        """Stop the batches' threads from waiting for their turn (a batch before them failed
        and will never end); what they hold is not written."""
        with self._turn:
            self._aborting = True
            self._turn.notify_all()

    def _wait_played(self, sink: BatchSink) -> None:
        """Wait until the log has played ``sink``'s script to its end (or failed)."""
        while not sink._played.wait(0.5):
            self._raise()
            if self._worker.error is not None:
                break
        self._raise()

    def _write_metrics(
        self, sink: BatchSink, index: np.ndarray, start: np.ndarray, metrics: RunMetrics
    ) -> None:
        """One ``wpsim.RunMetrics`` message per run ``index`` (lanes of the sink's batch,
        starting at ticks ``start``), in a chunk of their own, at the hand-over (at or after
        each run's end)."""
        w = self._writer
        cols = {name: getattr(metrics, name) for name in METRIC_COLUMNS}
        cols["run"] = sink._run_ids[index]
        t0, t1 = sink._window(start, np.asarray(metrics.steps, dtype=np.int64))
        cols["log_start"], cols["log_end"] = t0, t1
        records = pb.encode_fixed(schemas.RUN_METRICS, cols)
        size = records.dtype.itemsize
        n = records.shape[0]
        kill = self._metrics_written < self._kill_after <= self._metrics_written + n
        if kill:  # the test hook (KILL_AFTER_RUNS_ENV): the runs up to the N-th, then the kill
            n = self._kill_after - self._metrics_written
            records, t0, t1, cols["run"] = records[:n], t0[:n], t1[:n], cols["run"][:n]
        self._windows.append((cols["run"], t0, t1))
        messages = pb.Ragged(records.view(np.uint8), np.arange(n + 1, dtype=np.int64) * size)
        self._emit_many(self._metrics_channel, t1, messages)
        self._metrics_written += n
        if kill:
            w.flush()
            os.kill(os.getpid(), signal.SIGKILL)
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
        self._writer.add_metadata_record(WINDOWS_NAME, self._windows_record())
        self._writer.finish()
        self._writer.close()
        os.replace(self.partial, self.path)
        self._finished = True
        return self.path

    def _windows_record(self) -> bytes:
        """The ``wpsim.runs`` Metadata record: each run's window and description, by run id
        (as ``{str(run): f"{t0 / NS:.6f} s to {t1 / NS:.6f} s: {description}"}``), built with
        numpy."""
        if self._windows:
            runs = np.concatenate([w[0] for w in self._windows])
            t0 = np.concatenate([w[1] for w in self._windows])
            t1 = np.concatenate([w[2] for w in self._windows])
        else:
            runs = t0 = t1 = np.zeros(0, np.int64)
        order = np.argsort(runs, kind="stable")
        runs, t0, t1 = runs[order], t0[order], t1[order]
        what = np.full(runs.shape[0], "")
        if self._describe and runs.size:
            known = np.concatenate([d[0] for d in self._describe])
            texts = np.concatenate([d[1] for d in self._describe]).astype(np.str_)
            by_run = np.argsort(known, kind="stable")
            known, texts = known[by_run], texts[by_run]
            at = np.searchsorted(known, runs).clip(0, known.size - 1)
            what = np.where(known[at] == runs, texts[at], what)
        text = np.strings.add
        f6 = np.char.mod("%.6f", t0 / NS)
        value = text(text(text(text(f6, " s to "), np.char.mod("%.6f", t1 / NS)), " s: "), what)
        keys = pb.Ragged.strings(runs.astype(np.str_))
        values = pb.Ragged.strings(value)

        def prefixed(r: pb.Ragged) -> list[pb.Ragged]:
            sizes = r.lengths.astype("<u4").reshape(-1, 1).view(np.uint8)
            return [pb.Ragged.of(sizes.reshape(-1), np.full(r.n, 4)), r]

        entries = pb.concat([*prefixed(keys), *prefixed(values)]) if runs.size else None
        body = len(WINDOWS_NAME).to_bytes(4, "little") + WINDOWS_NAME.encode()
        payload = b"" if entries is None else entries.data.tobytes()
        body += len(payload).to_bytes(4, "little") + payload
        return bytes([0x0C]) + len(body).to_bytes(8, "little") + body

    def abort(self) -> None:
        """Stop writing, leaving ``<path>.partial`` with everything written so far (and what
        the batches' threads hold, as far as it can be written in order)."""
        try:
            with self._turn:
                self._aborting = True
                self._turn.notify_all()
            for sink in list(self._queue):
                if not sink._ended:
                    sink._worker.close()  # what is queued is done (a few hand-overs at most)
            with contextlib.suppress(RuntimeError):
                self._worker.submit(self._play)
            self._worker.close()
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
