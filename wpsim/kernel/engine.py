"""The drivers around the compiled kernels: lanes, the run queue, threads, trace and completions.

:func:`run_fused` runs a compiled law's fused kernel; :func:`run_batched` runs a batched
controller between the compiled halves of a lane module (:mod:`wpsim.kernel.template_lanes`,
``before`` and ``after``), which run the same stages as the fused kernel. Both take the
runs as a :class:`Runs` queue and return the per-run sums (``out_f``, ``out_i``, see
:mod:`wpsim.kernel.stages`), from which :class:`wpsim.metrics.RunMetrics` is computed.

Continuous batching. A worker keeps ``lanes`` robots in flight; a lane whose run ends takes the
next run of its queue, so the lanes stay full until the queue is empty. With several threads
each worker has its own lanes and takes chunks of the shared queue as it needs them (so a worker
whose runs are short takes more of them). The kernels release the GIL.

Streaming. A kernel returns to Python when its trace buffer is full, when its buffer of
completed runs is full, or every ``max_ticks`` steps; the driver then hands the trace rows to the
sink and the completed runs to ``on_complete``, in that order (a run's rows always precede its
completion), one worker at a time (a lock serialises the calls).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from wpsim._types import F64, I64
from wpsim.kernel import stages as st
from wpsim.kernel.safety import DEFAULT_CORRIDOR
from wpsim.paths import PathBatch
from wpsim.trace import KERNEL_ROWS, KERNEL_ROWS_REALISTIC

#: Robots in flight per worker of the fused kernel (see bench/bench_scaling.py for the sweep
#: over lane counts that chose it: fewer lanes keep a worker's state in L1/L2, more lanes
#: overlap more robots' dependency chains).
FUSED_LANES = 256
#: Compute the safety metrics (:mod:`wpsim.kernel.safety`). A benchmarking switch only
#: (``bench/bench_safety.py`` measures their cost against a run without them): with it off,
#: the safety metrics of the runs are meaningless.
SAFETY_METRICS = True
#: Robots per step of the batched path (numpy's per-call overhead wants big batches).
BATCHED_LANES = 16384
#: Trace rows buffered per worker before they go to the sink.
TRACE_ROWS = 1 << 16
#: Completed runs buffered per worker before they go to ``on_complete``.
DONE_ROWS = 4096
#: Steps a kernel runs before it returns to Python at the latest (Ctrl-C, streaming).
MAX_TICKS = 4096
#: Work (estimated robot-steps) below which a second thread does not pay for itself.
THREAD_MIN_ROBOT_STEPS = 400_000

RowsCallback = Callable[[I64, I64, dict[str, np.ndarray]], None]
#: (runs, out_f, out_i, out_legs, bins): bins is None, or with the per-leg sums the runs' |T|
#: bins (:func:`take_bins`: flat uint16, per-run counts) and the last tick stepped.
DoneCallback = Callable[[I64, F64, I64, F64, tuple | None], None]
#: Chunks of the bin store per lane to start with (it doubles when full).
BIN_CHUNKS_PER_LANE = 8


def _c(a: object, dtype: type) -> np.ndarray:
    """A writeable C-contiguous array (numba compiles one signature per array type)."""
    return np.require(np.asarray(a, dtype=dtype), dtype=dtype, requirements=("C", "W", "A"))


@dataclass(frozen=True, slots=True, eq=False)
class Runs:
    """The queue's inputs, one entry per run (R runs), and the shared parameters.

    Attributes:
        batch: the padded polylines; prow: (R,) each run's row in it.
        x0, y0, th0: (R,) start pose, mm, mm, rad; c0, s0: (R,) its cos θ and sin θ.
        nlim: (R,) index of the last step allowed.
        gains: (R, K) gains.
        par: (N_PAR,) parameters (:func:`parameters`).
        memory_size: float64 values of controller memory per run.
        work: estimated robot-steps of all runs (for the choice of threads).
        keys: (R,) uint64 per-run noise keys (:func:`wpsim.realism.run_keys`), or (0,) for the
            ideal model.
        rpar: (N_RPAR,) realism parameters (:func:`real_parameters`); zeros for the ideal model.
        extra_f: float columns of a lane beyond N_FLOAT (the realism fields and the latency
            FIFO; 0 for the ideal model).
        trace_f: float rows of a trace buffer (N_TRACE_F, or N_TRACE_F_REAL).
    """

    batch: PathBatch
    prow: I64
    x0: F64
    y0: F64
    th0: F64
    c0: F64
    s0: F64
    nlim: I64
    gains: F64
    par: F64
    memory_size: int
    work: float
    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))
    rpar: F64 = field(default_factory=lambda: np.zeros(st.N_RPAR))
    extra_f: int = 0
    trace_f: int = st.N_TRACE_F

    @property
    def n(self) -> int:
        return int(self.prow.shape[0])

    @property
    def real(self) -> bool:
        """Whether the runs are of a robot model other than ideal (the lanes carry its state)."""
        return self.trace_f != st.N_TRACE_F

    def geometry(self) -> tuple[F64, F64, F64, I64]:
        """(xy, seg_cos, seg_sin, count) of the padded polylines, as the kernels take them."""
        b = self.batch
        return (
            _c(b.xy, np.float64),
            _c(b.seg_cos, np.float64),
            _c(b.seg_sin, np.float64),
            _c(b.count, np.int64),
        )

    def queue_args(self) -> tuple[I64, F64, F64, F64, F64, F64, I64]:
        """(prow, x0, y0, th0, c0, s0, nlim), the runs' inputs as the kernels take them."""
        return (self.prow, self.x0, self.y0, self.th0, self.c0, self.s0, self.nlim)


def parameters(
    robot: object, dt: float, tolerance: float, exact: bool, corridor: float = DEFAULT_CORRIDOR
) -> F64:
    """The kernels' ``par`` array of a robot (:class:`wpsim.robot.Robot`) and settings (the
    Taylor polynomials' lengths for the largest turn of one step, ω_max dt, or half of it for
    the exact arc; ``corridor``: the safety metrics' corridor half-width, mm)."""
    d_w, w_t = float(robot.wheel_diameter), float(robot.wheel_track)  # type: ignore[attr-defined]
    par = np.zeros(st.N_PAR)
    par[st.P_DT] = float(dt)
    par[st.P_TOL2] = float(tolerance) ** 2
    par[st.P_V_MIN] = float(robot.v_min)  # type: ignore[attr-defined]
    par[st.P_V_MAX] = float(robot.v_max)  # type: ignore[attr-defined]
    par[st.P_W_MAX] = float(robot.omega_max)  # type: ignore[attr-defined]
    par[st.P_WHEEL_MAX] = float(robot.wheel_speed_max)  # type: ignore[attr-defined]
    par[st.P_A_V] = 2.0 / d_w  # eq. 7: ω1,2 = a_v v ± a_w ω
    par[st.P_A_W] = w_t / d_w
    par[st.P_B_V] = d_w / 4.0  # eq. 5
    par[st.P_B_W] = d_w / (2.0 * w_t)
    par[st.P_V_R] = float(robot.v_ref)  # type: ignore[attr-defined]
    par[st.P_W_R] = float(robot.omega_ref)  # type: ignore[attr-defined]
    par[st.P_HALF_DT] = 0.5 * float(dt)
    par[st.P_EXACT] = 1.0 if exact else 0.0
    par[st.P_CORRIDOR] = float(corridor)
    par[st.P_SAFETY] = 1.0 if SAFETY_METRICS else 0.0
    n_cos, n_sinc = st.taylor_counts(float(robot.omega_max) * dt * (0.5 if exact else 1.0))  # type: ignore[attr-defined]
    par[st.P_N_COS] = n_cos
    par[st.P_N_SINC] = n_sinc
    return par


def real_parameters(realism: object, robot: object, dt: float) -> tuple[F64, int]:
    """The kernels' ``rpar`` array (:data:`wpsim.kernel.stages.R_EVERY` …) of a
    :class:`wpsim.realism.Realism` for a robot and dt (s), and the lane's extra float columns
    (the realism fields and 2 per control period of latency).

    Raises:
        ValueError: the model's periods are not whole multiples of dt (:meth:`Realism.timing`).
    """
    timing = realism.timing(dt)  # type: ignore[attr-defined]
    r = realism
    d_w, w_t = float(robot.wheel_diameter), float(robot.wheel_track)  # type: ignore[attr-defined]
    radius = d_w / 2.0
    ticks = int(r.encoder_ticks)  # type: ignore[attr-defined]
    rpar = np.zeros(st.N_RPAR)
    rpar[st.R_EVERY] = timing.control_every
    rpar[st.R_LAT] = timing.latency_periods
    rpar[st.R_FIX_PER_STEP] = timing.fixes_per_step
    rpar[st.R_DEADBAND] = float(r.deadband)  # type: ignore[attr-defined]
    tau = float(r.motor_tau)  # type: ignore[attr-defined]
    rpar[st.R_LAG] = math.exp(-dt / tau) if tau > 0 else 0.0
    rpar[st.R_DW_MAX] = float(r.wheel_accel_max) * dt  # type: ignore[attr-defined]
    rpar[st.R_TICKS_PER_RAD] = ticks / (2.0 * math.pi) if ticks else 0.0
    rpar[st.R_TICK_RAD] = 2.0 * math.pi / ticks if ticks else 0.0
    slip = float(r.slip_sigma)  # type: ignore[attr-defined]
    rpar[st.R_SLIP] = slip * math.sqrt(12.0) / math.sqrt(radius)
    rpar[st.R_SCALE_SIGMA] = float(r.wheel_scale_sigma)  # type: ignore[attr-defined]
    rpar[st.R_RADIUS] = radius
    rpar[st.R_TRACK] = w_t
    rpar[st.R_FIX_XY] = float(r.fix_sigma_xy)  # type: ignore[attr-defined]
    rpar[st.R_FIX_TH] = float(r.fix_sigma_heading)  # type: ignore[attr-defined]
    rpar[st.R_Q_SLIP] = slip * slip
    rpar[st.R_Q_SCALE] = float(r.wheel_scale_sigma) ** 2  # type: ignore[attr-defined]
    mm_per_tick = 2.0 * math.pi * radius / ticks if ticks else 0.0
    rpar[st.R_Q_TICK] = mm_per_tick * mm_per_tick / 6.0
    # the odometry's turn over one period: at most 2 wheel_max r P dt / w_T, and the noise on
    # top (a margin of 1.5); Taylor polynomials where they are exact to 1e-17, else libm
    turn = 2.0 * float(robot.wheel_speed_max) * radius * timing.control_period / w_t  # type: ignore[attr-defined]
    n_cos, n_sinc = st.taylor_counts(1.5 * turn)
    rpar[st.R_ODO_NCOS] = n_cos
    rpar[st.R_ODO_NSINC] = n_sinc
    rpar[st.R_ODO] = 1.0 if r.estimator == "odometry" else 0.0  # type: ignore[attr-defined]
    rpar[st.R_FIXES] = 1.0 if float(r.fix_rate) > 0 else 0.0  # type: ignore[attr-defined]
    rpar[st.R_NOISE] = 1.0 if r.has_noise else 0.0  # type: ignore[attr-defined]
    return rpar, st.N_REAL_F + 2 * timing.latency_periods


def auto_threads(runs: Runs, threads: int | None) -> int:
    """The number of worker threads: ``threads`` if given, else every core this process may
    use when the work pays for it (at least :data:`THREAD_MIN_ROBOT_STEPS` per thread)."""
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an int >= 1 or None (automatic), got {threads!r}")
        return min(threads, max(runs.n, 1))
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    by_work = int(runs.work // THREAD_MIN_ROBOT_STEPS)
    return max(1, min(cores, by_work, runs.n))


@dataclass
class _Shared:
    """What the workers of one simulation share."""

    order: I64
    pos: int
    chunk: int
    lock: threading.Lock
    stop: threading.Event
    error: BaseException | None = None

    def take(self) -> tuple[int, int, bool]:
        """The next chunk of the queue: (start, end, more left)."""
        with self.lock:
            lo = self.pos
            hi = min(self.pos + self.chunk, self.order.shape[0])
            self.pos = hi
            return lo, hi, hi < self.order.shape[0]


#: The kernel's trace rows written at each trace level (``ctl[CTL_TRACE_LEVEL]``), by name.
LEVEL_ROWS: dict[int, tuple[str, ...]] = {
    st.TRACE_ALL: (*KERNEL_ROWS, *KERNEL_ROWS_REALISTIC),
    st.TRACE_POSE: ("x", "y", "heading_raw", "cross_track"),
    st.TRACE_CROSS: ("cross_track",),
}


def trace_level(names: frozenset[str] | None) -> int:
    """The cheapest trace level (``TRACE_*`` of :mod:`wpsim.kernel.stages`) whose rows hold the
    kernel rows ``names`` (None: all)."""
    if names is not None:
        for level in (st.TRACE_CROSS, st.TRACE_POSE):
            if names <= set(LEVEL_ROWS[level]):
                return level
    return st.TRACE_ALL


class BinStore:
    """A worker's store of its runs' |T| bins (a logged simulation with legs): ``bins``
    (chunks of BIN_CHUNK uint16) and ``next`` (the chunk after each, −1: none; the free
    chunks are a list from ``ctl[CTL_BIN_FREE]``, ``ctl[CTL_BIN_N]`` of them)."""

    def __init__(self, chunks: int, ctl: I64) -> None:
        self.bins = np.zeros((0, st.BIN_CHUNK), np.uint16)
        self.next = np.zeros(0, np.int64)
        ctl[st.CTL_BIN_FREE] = -1
        ctl[st.CTL_BIN_N] = 0
        if chunks:
            self.grow(chunks, ctl)

    def grow(self, chunks: int, ctl: I64) -> None:
        """Room for ``chunks`` chunks in all (the new ones join the free list)."""
        old = self.bins.shape[0]
        bins = np.empty((chunks, st.BIN_CHUNK), np.uint16)
        bins[:old] = self.bins
        nxt = np.empty(chunks, np.int64)
        nxt[:old] = self.next
        nxt[old:] = np.arange(old + 1, chunks + 1)
        nxt[chunks - 1] = ctl[st.CTL_BIN_FREE]
        self.bins, self.next = bins, nxt
        ctl[st.CTL_BIN_FREE] = old
        ctl[st.CTL_BIN_N] += chunks - old


@numba.njit(cache=True, nogil=True)
def take_bins(runs, out_i, bins, nxt, ctl):
    """The |T| bins of completed ``runs`` (each run's chunks from ``out_i[run, O_BINS]``, its
    steps + 1 bins, in step order), concatenated in the order of ``runs``, and each run's
    count; their chunks go back to the free list."""
    total = 0
    for j in range(runs.shape[0]):
        total += out_i[runs[j], st.O_STEPS] + 1
    flat = np.empty(total, np.uint16)
    counts = np.empty(runs.shape[0], np.int64)
    p = 0
    for j in range(runs.shape[0]):
        r = runs[j]
        n = out_i[r, st.O_STEPS] + 1
        counts[j] = n
        c = out_i[r, st.O_BINS]
        left = n
        while c >= 0:
            k = min(left, st.BIN_CHUNK)
            row = bins[c]
            at = np.uint64(p)
            for q in range(np.uint64(k)):  # unsigned: no wraparound test, so LLVM vectorises
                flat[at + q] = row[q]  # (160 runs' bins: 0.22 -> 0.02 ms)
            p += k
            left -= k
            after = nxt[c]
            nxt[c] = ctl[st.CTL_BIN_FREE]
            ctl[st.CTL_BIN_FREE] = c
            ctl[st.CTL_BIN_N] += 1
            c = after
        out_i[r, st.O_BINS] = -1
    return flat, counts


class _Output:
    """Hands trace rows and completed runs to the caller, one worker at a time: of the trace,
    the kernel rows ``names`` (None: every row written)."""

    def __init__(
        self,
        rows: RowsCallback | None,
        done: DoneCallback | None,
        lock: threading.Lock,
        out: tuple[F64, I64, F64],
        names: frozenset[str] | None = None,
    ) -> None:
        self.rows = rows
        self.done = done
        self.lock = lock
        self.out = out
        self.names = names
        self.with_legs = out[2].shape[0] > 0

    def flush(self, tr_f: F64, tr_i: I64, ctl: I64) -> None:
        n = int(ctl[st.CTL_TRACE_N])
        if n and self.rows is not None:
            rows = {**KERNEL_ROWS, **KERNEL_ROWS_REALISTIC}
            written = LEVEL_ROWS[int(ctl[st.CTL_TRACE_LEVEL])]
            fields = {
                name: tr_f[rows[name], :n]
                for name in written
                if rows[name] < tr_f.shape[0] and (self.names is None or name in self.names)
            }
            fields["waypoint"] = tr_i[st.T_WAYPOINT, :n]
            fields["tick"] = tr_i[st.T_TICK, :n]
            with self.lock:
                self.rows(tr_i[st.T_RUN, :n], tr_i[st.T_STEP, :n], fields)
        ctl[st.CTL_TRACE_N] = 0

    def report(self, done: I64, ctl: I64, store: BinStore | None = None) -> None:
        n = int(ctl[st.CTL_DONE_N])
        if n and (self.done is not None or store is not None):
            runs = done[:n].copy()
            bins = None
            if store is not None and self.with_legs:
                flat, counts = take_bins(runs, self.out[1], store.bins, store.next, ctl)
                bins = (flat, counts, max(int(ctl[st.CTL_TICK]) - 1, 0))
            if self.done is not None:
                with self.lock:
                    self.done(runs, *self.out, bins)
        ctl[st.CTL_DONE_N] = 0


@dataclass(frozen=True, slots=True)
class Outcome:
    """Per-run results of a kernel run and how it ran (``out_legs``: (R, M, N_LEG) per-leg
    sums, or no rows when they were not asked for)."""

    out_f: F64
    out_i: I64
    threads: int
    lanes: int
    error: tuple[int, int, float, float] | None  # (run, step, v, ω) of a non-finite command
    out_legs: F64 = field(default_factory=lambda: np.zeros((0, 1, st.N_LEG)))


def _outputs(runs: Runs, legs: bool) -> tuple[F64, I64, F64]:
    """The per-run output arrays: sums, counts, and the per-leg sums (rows only with ``legs``:
    (R, M, N_LEG) zeros, M the polylines' most waypoints)."""
    n = runs.n
    m = runs.batch.xy.shape[1]
    return (
        np.full((n, st.N_OUT_F), np.nan),
        np.zeros((n, st.N_OUT_I), np.int64),
        np.zeros((n if legs else 0, m, st.N_LEG)),
    )


def _lane_state(
    L: int, runs: Runs, level: int = st.TRACE_ALL, rows: tuple[int, int] = (1, 0)
) -> tuple[np.ndarray, ...]:
    """A worker's lane arrays: fs, ints, mem, glane, dead, ctl (at trace level ``level``,
    writing the rows of steps and ticks multiple of ``rows``), tf, ti (see
    :mod:`wpsim.kernel.template_lanes`)."""
    from wpsim.kernel.template_lanes import N_TF, N_TI

    ctl = np.zeros(st.N_CTL, np.int64)
    ctl[st.CTL_TRACE_LEVEL] = level
    ctl[st.CTL_ROW_STEPS], ctl[st.CTL_ROW_TICKS] = rows
    return (
        np.zeros((L, st.N_FLOAT + runs.extra_f)),
        np.zeros((L, st.N_INT + (st.N_REAL_I if runs.real else 0)), np.int64),
        np.zeros((L, runs.memory_size)),
        np.zeros((L, runs.gains.shape[1])),
        np.zeros(L, np.int64),
        ctl,
        np.zeros((N_TF, L + _PAD)),
        np.zeros((N_TI, L + _PAD), np.int64),
    )


#: Extra columns of the (fields, lanes) scratch and trace arrays: rows a power of two apart
#: would all map to the same cache sets (measured: the batched path at N = 16 384 took 67 ns
#: per robot-step with rows 128 KiB apart).
_PAD = 8


def _trace_capacity(lanes: int, tracing: bool) -> int:
    return max(lanes, TRACE_ROWS) + _PAD if tracing else 0


def run_fused(
    run_kernel: Callable[..., int],
    runs: Runs,
    *,
    law_id: int,
    lopt: F64,
    lanes: int,
    threads: int,
    rows: RowsCallback | None,
    done: DoneCallback | None,
    max_ticks: int = MAX_TICKS,
    legs: bool = False,
    names: frozenset[str] | None = None,
    trace_rows: tuple[int, int] = (1, 0),
) -> Outcome:
    """Run every run of ``runs`` through the fused kernel ``run_kernel``, with law number
    ``law_id`` of its module and the law's options ``lopt``; with ``legs``, the per-leg sums
    and the |T| bins too; of the trace, the kernel rows ``names`` (None: all) of the samples
    whose step or tick is a multiple of ``trace_rows`` (steps, ticks; 0: none)."""
    n = runs.n
    out_f, out_i, out_legs = _outputs(runs, legs)
    geometry = runs.geometry()
    args_mid = (runs.queue_args(), runs.gains, geometry, runs.par, _c(runs.keys, np.uint64))
    args_tail = (runs.rpar, _c(lopt, np.float64), int(law_id), out_f, out_i)
    lock = threading.Lock()
    chunk = n if threads == 1 else max(lanes, math.ceil(n / (threads * 8)))
    shared = _Shared(np.arange(n, dtype=np.int64), 0, chunk, threading.Lock(), threading.Event())
    output = _Output(rows, done, lock, (out_f, out_i, out_legs), names)
    tracing = rows is not None
    level = trace_level(names)
    errors: list[tuple[int, int, float, float]] = []

    def work() -> None:
        L = lanes
        fs, ints, mem, glane, dead, ctl, _, _ = _lane_state(L, runs, level, trace_rows)
        store = BinStore(L * BIN_CHUNKS_PER_LANE if legs else 0, ctl)
        lo, hi, more = shared.take()
        ctl[st.CTL_Q_NEXT], ctl[st.CTL_Q_END], ctl[st.CTL_MORE] = lo, hi, more
        done_buf = np.zeros(max(L, DONE_ROWS), np.int64)
        cap = _trace_capacity(L, tracing)
        tr_f = np.zeros((runs.trace_f, cap))
        tr_i = np.zeros((st.N_TRACE_I, cap), np.int64)
        errv = np.zeros(2)
        while not shared.stop.is_set():
            status = run_kernel(
                fs,
                ints,
                mem,
                glane,
                dead,
                ctl,
                shared.order,
                *args_mid,
                *args_tail,
                done_buf,
                tr_f,
                tr_i,
                errv,
                out_legs,
                store.bins,
                store.next,
                max_ticks,
            )
            if status == st.ST_ERROR:
                lane = int(ctl[st.CTL_ERR_LANE])
                errors.append((int(ints[lane, st.RUN]), int(ints[lane, st.STEP]), errv[0], errv[1]))
                shared.stop.set()
                return
            if tracing and (
                status in (st.ST_TRACE_FULL, st.ST_IDLE) or (done and ctl[st.CTL_DONE_N])
            ):
                output.flush(tr_f, tr_i, ctl)
            output.report(done_buf, ctl, store)
            if status == st.ST_BINS_FULL:
                store.grow(2 * store.bins.shape[0], ctl)
            if status == st.ST_NEED_WORK:
                lo, hi, more = shared.take()
                ctl[st.CTL_Q_NEXT], ctl[st.CTL_Q_END], ctl[st.CTL_MORE] = lo, hi, more
            elif status == st.ST_IDLE:
                return

    _in_threads(work, threads, shared)
    return Outcome(out_f, out_i, threads, lanes, errors[0] if errors else None, out_legs)


def _in_threads(work: Callable[[], None], threads: int, shared: _Shared) -> None:
    """``work`` in ``threads`` threads (the calling thread is one of them); an exception in any
    stops the others and is re-raised here."""

    def guarded() -> None:
        try:
            work()
        except BaseException as exc:  # re-raised in the calling thread
            shared.error = shared.error or exc
            shared.stop.set()

    if threads == 1:
        work()
        return
    pool = [threading.Thread(target=guarded, daemon=True) for _ in range(threads - 1)]
    for t in pool:
        t.start()
    try:
        guarded()
    finally:
        for t in pool:
            t.join()
    if shared.error is not None:
        raise shared.error


def run_batched(
    kernels: object,
    command: Callable[[F64, I64, F64, F64, int], tuple[F64, F64]],
    runs: Runs,
    *,
    lanes: int,
    rows: RowsCallback | None,
    done: DoneCallback | None,
    max_ticks: int = MAX_TICKS,
    legs: bool = False,
    names: frozenset[str] | None = None,
    trace_rows: tuple[int, int] = (1, 0),
) -> Outcome:
    """Run every run of ``runs`` on the batched path (``legs``, ``names``, ``trace_rows``: as
    :func:`run_fused`): per step, ``kernels.before`` (compiled),
    ``command(tf, ti, gains, memory, m)`` (the controller, through the caller's adapter, on the
    lanes at a control update) and ``kernels.after`` (compiled).

    Under the ideal robot every running lane is at a control update at every step, and the
    controller gets all lanes [0, m) (finished ones with stale inputs, whose commands are
    ignored). Under a robot model with a control period it gets only the lanes at an update,
    gathered (their rows of ``tf``, ``ti``, gains and memory), and their memory is written back."""
    n = runs.n
    out_f, out_i, out_legs = _outputs(runs, legs)
    geometry = runs.geometry()
    xy, seg_cos, seg_sin, _count = geometry
    L = lanes
    fs, ints, mem, glane, dead, ctl, tf, ti = _lane_state(L, runs, trace_level(names), trace_rows)
    store = BinStore(L * BIN_CHUNKS_PER_LANE if legs else 0, ctl)
    ctl[st.CTL_Q_NEXT], ctl[st.CTL_Q_END] = 0, n
    order = np.arange(n, dtype=np.int64)
    done_buf = np.zeros(max(L, DONE_ROWS), np.int64)
    tracing = rows is not None
    cap = _trace_capacity(L, tracing)
    tr_f = np.zeros((runs.trace_f, cap))
    tr_i = np.zeros((st.N_TRACE_I, cap), np.int64)
    errv = np.zeros(2)
    output = _Output(rows, done, threading.Lock(), (out_f, out_i, out_legs), names)
    queue_args = runs.queue_args()
    keys = _c(runs.keys, np.uint64)
    v = np.zeros(L + _PAD)
    w = np.zeros(L + _PAD)
    kernels.start(
        fs, ints, mem, glane, dead, ctl, order, queue_args, runs.gains, geometry, keys, runs.rpar
    )  # type: ignore[attr-defined]
    ticks = 0
    while ctl[st.CTL_M] > 0:
        m = int(ctl[st.CTL_M])
        n_due = kernels.before(
            fs, ints, dead, m, xy, seg_cos, seg_sin, runs.par, runs.rpar, keys, tf, ti
        )  # type: ignore[attr-defined]
        if not runs.real:
            v, w = command(tf, ti, glane[:m], mem[:m].T, m)
        elif n_due:
            _gathered_command(command, tf, ti, glane, mem, m, v, w)
        if tracing and ctl[st.CTL_TRACE_N] + m > cap:
            output.flush(tr_f, tr_i, ctl)
        if ctl[st.CTL_DONE_N] + m > done_buf.shape[0]:
            output.report(done_buf, ctl, store)
        if legs and ctl[st.CTL_BIN_N] < m:
            store.grow(2 * store.bins.shape[0], ctl)
        status = kernels.after(  # type: ignore[attr-defined]
            fs, ints, mem, glane, dead, ctl, v, w, ti, order, queue_args, runs.gains, geometry,
            runs.par, runs.rpar, keys, out_f, out_i, done_buf, tr_f, tr_i, errv, out_legs,
            store.bins, store.next,
        )  # fmt: skip
        if status == st.ST_ERROR:
            lane = int(ctl[st.CTL_ERR_LANE])
            err = (int(ints[lane, st.RUN]), int(ints[lane, st.STEP]), errv[0], errv[1])
            return Outcome(out_f, out_i, 1, L, err, out_legs)
        ticks += 1
        if done is not None and ctl[st.CTL_DONE_N] and ticks % max_ticks == 0:
            if tracing:
                output.flush(tr_f, tr_i, ctl)
            output.report(done_buf, ctl, store)
    if tracing:
        output.flush(tr_f, tr_i, ctl)
    output.report(done_buf, ctl, store)
    return Outcome(out_f, out_i, 1, L, None, out_legs)


def _gathered_command(
    command: Callable[[F64, I64, F64, F64, int], tuple[F64, F64]],
    tf: F64,
    ti: I64,
    glane: F64,
    mem: F64,
    m: int,
    v: F64,
    w: F64,
) -> None:
    """The controller's command for the lanes of [0, m) at a control update only (into v, w at
    their lanes); their memory written back."""
    from wpsim.kernel.template_lanes import R_DUE

    idx = np.flatnonzero(ti[R_DUE, :m])
    k = idx.shape[0]
    tf_d = np.ascontiguousarray(tf[:, idx])
    ti_d = np.ascontiguousarray(ti[:, idx])
    memory = np.ascontiguousarray(mem[idx].T)
    v_d, w_d = command(tf_d, ti_d, glane[idx], memory, k)
    mem[idx] = memory.T
    v[idx] = v_d
    w[idx] = w_d


def _dummy_runs(real: bool = False) -> Runs:
    """A queue of no runs with arrays of the real types (to compile the kernels ahead)."""
    from wpsim.paths import Polyline

    batch = PathBatch.from_polylines([Polyline(np.array([[0.0, 0.0], [1.0, 0.0]]))])
    z, zi = np.zeros(0), np.zeros(0, np.int64)
    return Runs(
        batch,
        zi,
        z,
        z,
        z,
        z,
        z,
        zi,
        np.zeros((0, 1)),
        np.zeros(st.N_PAR),
        0,
        0.0,
        trace_f=st.N_TRACE_F_REAL if real else st.N_TRACE_F,
    )


def warm_fused(module: object) -> None:
    """Compile (or load from the cache) a fused kernel module's ``run``, with and without a
    trace (one signature: the trace buffer's size is a run-time value)."""
    real = bool(module.lanes.REAL)  # type: ignore[attr-defined]
    runs = _dummy_runs(real)
    run_fused(
        module.run,  # type: ignore[attr-defined]
        runs,
        law_id=0,
        lopt=np.zeros(1),
        lanes=1,
        threads=1,
        rows=None,
        done=None,
    )


def warm_batched(module: object) -> None:
    """Compile (or load) a lane module's ``start``, ``before`` and ``after``."""
    real = bool(module.REAL)  # type: ignore[attr-defined]
    runs = _dummy_runs(real)
    fs, ints, mem, glane, dead, ctl, tf, ti = _lane_state(1, runs)
    geometry = runs.geometry()
    xy, seg_cos, seg_sin, _count = geometry
    keys = np.zeros(0, np.uint64)
    order = np.zeros(0, np.int64)
    module.start(
        fs,
        ints,
        mem,
        glane,
        dead,
        ctl,
        order,
        runs.queue_args(),
        runs.gains,
        geometry,
        keys,
        runs.rpar,
    )  # type: ignore[attr-defined]
    module.before(fs, ints, dead, 0, xy, seg_cos, seg_sin, runs.par, runs.rpar, keys, tf, ti)  # type: ignore[attr-defined]
    module.after(  # type: ignore[attr-defined]
        fs,
        ints,
        mem,
        glane,
        dead,
        ctl,
        np.zeros(1 + _PAD),
        np.zeros(1 + _PAD),
        ti,
        order,
        runs.queue_args(),
        runs.gains,
        geometry,
        runs.par,
        runs.rpar,
        keys,
        np.zeros((0, st.N_OUT_F)),
        np.zeros((0, st.N_OUT_I), np.int64),
        np.zeros(1, np.int64),
        np.zeros((runs.trace_f, 0)),
        np.zeros((st.N_TRACE_I, 0), np.int64),
        np.zeros(2),
        np.zeros((0, 1, st.N_LEG)),
        np.zeros((0, st.BIN_CHUNK), np.uint16),
        np.zeros(0, np.int64),
    )
