"""The stages of one robot's step (the paper's Fig. 4), each a small compiled scalar function.

Both engines of :mod:`wpsim.sim` are built from these functions (assembled once, in the lane
stages of :mod:`wpsim.kernel.template_lanes`), in this order:

1. :func:`select_waypoint` (eq. 11);
2. :func:`tracking_error` (eq. 3, 4, 9, 10);
3. the control law (a compiled scalar law, or a batched ``command`` between two compiled halves);
4. :func:`soft_limits`;
5. :func:`wheels` (eq. 7, the wheel clip, eq. 5);
6. :func:`accumulate` (the sums behind eq. 12, 13 and the rest of
   :class:`~wpsim.metrics.RunMetrics`), and :func:`wpsim.kernel.safety.step` (the safety
   metrics, on the true pose);
7. :func:`posture_update` (eq. 2: forward Euler or the exact arc of a held command).

Every function takes and returns plain floats and ints of ONE robot: no decision ever looks at
another robot, so a robot's result cannot depend on its neighbours in a batch (issue 16).

Floating point. The operations are those of the former numpy simulator, in the same order (no
fused multiply-add: numba does not contract without ``fastmath``), so both give the same bits;
``tests/reference.py`` is the independent oracle. The heading is kept as the unit vector
(cos θ, sin θ), rotated each step by the angle turned, whose cosine and sine/angle come from a
Taylor polynomial (:func:`taylor_table`): measured 3–4 ns per step cheaper than libm's
``sin`` and ``cos`` in the fused kernel (``bench/bench_sim.py``), and exact to 1e-17 for the
angles one step can turn. Its length (3–8 terms) is a parameter; :func:`cos_sinc` unrolls
Horner's scheme for each length with the coefficients as compile-time constants (measured
1.1 ns per robot-step less than a loop over a coefficient table, same bits).

Lane state. A batch keeps each robot ("lane") in a row of two arrays, ``fs`` (float64) and
``ints`` (int64), whose columns are the fields named below (``fs[lane, X]``: lanes × fields;
fields × lanes measured 2.6 ns per robot-step slower with eq. 8 at N = 16 384); the realism
stages (actuators, encoders, odometry, EKF, timing; issue 13, at the end of this module) add
fields, not arrays, and only to the lanes of a realistic robot.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wpsim.kernel.records import Err

# Float rows of the lane state ``fs`` (fields × lanes).
X, Y, TH, C, S, WX, WY, CPHI, SPHI = range(9)
ABS_T, SQ_T, MAX_T, ABS_DV, SAT, EFFORT, W_PREV = range(9, 16)
# Between the phases of a step: the law's command (held between control updates under a robot
# model with a control period), the errors it saw (for the trace), and the applied (v, ω) that
# the posture update integrates.
U_V, U_W, U_XE, U_YE, V_APP, W_APP = range(16, 22)
# The safety metrics' state and sums (:mod:`wpsim.kernel.safety`): the nearest-segment search's
# bound and its reference point, max and Σ of the distance to the path, samples and distance
# outside the corridor, the previous sample (distance, outside flag, x, y), deepest corner cut
# and largest overshoot.
(
    SF_BOUND,
    SF_XREF,
    SF_YREF,
    SF_MAX_D,
    SF_SUM_D,
    SF_OUT_N,
    SF_OUT_D,
    SF_D_PREV,
    SF_OUT_PREV,
    SF_X_PREV,
    SF_Y_PREV,
    SF_CUT,
    SF_OVER,
) = range(22, 35)
N_FLOAT = 35
# Int rows of ``ints``.
RUN, PROW, K, LAST, NLIM, STEP, ARRIVED = range(7)
SF_NEAR = 7  # the safety search's nearest segment
# A logged run's tick of step 0 (the kernel's clock, ``ctl[CTL_TICK]``), and its |T| bins so
# far: the first and last chunk of the bin store, and the bins in the last one.
START_TICK, BIN_HEAD, BIN_TAIL, BIN_FILL = range(8, 12)
N_INT = 12

# Per-run outputs (rows of ``out_f`` / ``out_i``, indexed by run).
O_ABS_T, O_SQ_T, O_MAX_T, O_ABS_DV, O_SAT, O_EFFORT, O_X, O_Y, O_TH = range(9)
# the safety metrics: max and Σ_{i<n} of the distance to the path, samples i < n and distance
# travelled outside the corridor, deepest corner cut, largest overshoot
O_MAX_DEV, O_SUM_DEV, O_OUT_N, O_OUT_D, O_CUT, O_OVER = range(9, 15)
N_OUT_F = 15
# the run's steps n, arrived (0/1), final waypoint, its start tick and (logged with its legs)
# the first chunk of its |T| bins in the bin store (−1: none)
O_STEPS, O_ARRIVED, O_WAYPOINT, O_START, O_BINS = range(5)
N_OUT_I = 5

# Per-leg sums of a run (``out_legs[run, g, LG_*]``, float64; only when the caller asks for the
# legs: a logged sweep). Row g is leg g, the samples whose active waypoint is g + 1: their
# count, first and last step, Σ|T|, ΣT², max |T|, Σ|v − v_r|, Σ|ω_i − ω_{i−1}| (each sample's
# difference to the one before it, across leg boundaries), the saturated samples, and the safety
# metrics of :mod:`wpsim.kernel.safety` split by leg: max distance to the path, the sum over the
# steps ending in the leg of the distance at their start, those steps that started outside the
# corridor and their length. ``LG_CUT``/``LG_OVER`` of row w are the turn at waypoint w's
# deepest corner cut and largest overshoot (over the samples in its neighbourhood, whatever
# their active waypoint). Counts and steps are whole numbers stored as float64 (exact).
(
    LG_SAMPLES,
    LG_FIRST,
    LG_LAST,
    LG_ABS_T,
    LG_SQ_T,
    LG_MAX_T,
    LG_ABS_DV,
    LG_EFFORT,
    LG_SAT,
    LG_MAX_D,
    LG_SUM_D,
    LG_OUT_N,
    LG_OUT_D,
    LG_CUT,
    LG_OVER,
) = range(15)
N_LEG = 15

# Parameters (``par``): robot, settings and derived constants.
(
    P_DT,
    P_TOL2,
    P_V_MIN,
    P_V_MAX,
    P_W_MAX,
    P_WHEEL_MAX,
    P_A_V,
    P_A_W,
    P_B_V,
    P_B_W,
    P_V_R,
    P_W_R,
    P_HALF_DT,
    P_EXACT,
    P_N_COS,
    P_N_SINC,
    P_CORRIDOR,  # half-width of the safety metrics' corridor, mm
    P_SAFETY,  # 1: compute the safety metrics; 0: skip them (a benchmark's reference)
) = range(18)
N_PAR = 18

# Trace buffer rows: floats (the raw heading; t, the wrapped heading and θ_e are derived from
# these columns when the rows are handed to a sink, with numpy) and ints. A sink that needs
# fewer columns gets fewer rows written (``ctl[CTL_TRACE_LEVEL]``: ``TRACE_ALL``; ``TRACE_POSE``:
# x, y, heading and T; ``TRACE_CROSS``: T alone), the int rows always.
(
    T_X,
    T_Y,
    T_TH,
    T_V_CMD,
    T_W_CMD,
    T_V,
    T_W,
    T_WR,
    T_WL,
    T_XE,
    T_YE,
    T_CROSS,
) = range(12)
N_TRACE_F = 12
T_RUN, T_STEP, T_WAYPOINT, T_TICK = range(4)
N_TRACE_I = 4

#: Steps between renormalisations of (cos θ, sin θ).
RENORM_EVERY = 256

# The kernels' control block ``ctl`` (int64): lanes, the run queue, buffer fill levels.
# CTL_M: lanes [0, m) in use; CTL_DEAD: finished lanes among them; the queue is
# queue[CTL_Q_NEXT:CTL_Q_END]; CTL_MORE: another chunk of runs may come (threads).
# CTL_TRACE_LEVEL: the trace rows written (TRACE_ALL, TRACE_POSE, TRACE_CROSS).
(
    CTL_M,
    CTL_DEAD,
    CTL_Q_NEXT,
    CTL_Q_END,
    CTL_MORE,
    CTL_TRACE_N,
    CTL_DONE_N,
    CTL_ERR_LANE,
    CTL_TRACE_LEVEL,
    CTL_TICK,
    CTL_ROW_STEPS,
    CTL_ROW_TICKS,
    CTL_BIN_FREE,
    CTL_BIN_N,
) = range(14)
N_CTL = 14
TRACE_ALL, TRACE_POSE, TRACE_CROSS = range(3)
# CTL_TICK: the kernel's clock, the tick being stepped (one step of every lane in flight),
# counted from 0 over the whole simulation. CTL_ROW_STEPS, CTL_ROW_TICKS: a trace row is
# written for a sample whose step is a multiple of the first or whose tick is a multiple of
# the second (0: never; (1, 0): every sample). CTL_BIN_FREE, CTL_BIN_N: the first free chunk of
# the bin store and the free chunks left (a logged simulation's |T| bins, :func:`hist_bin`).
# Why a kernel returned to Python.
ST_IDLE = 0  # no lane running and no run left in its queue
ST_NEED_WORK = 1  # lanes finished, its queue empty, but more runs wait elsewhere (CTL_MORE)
ST_TRACE_FULL = 2  # the trace buffer cannot take another step of every lane
ST_DONE_FULL = 3  # the buffer of completed runs is full
ST_TICKS = 4  # max_ticks steps done (streaming: hand completed runs over)
ST_ERROR = 5  # a running robot's control law returned a non-finite command (lane CTL_ERR_LANE)
ST_BINS_FULL = 6  # the bin store has fewer free chunks than lanes in flight

#: Bits of mantissa kept by the |T| histograms of the per-leg statistics (relative bin width
#: 2^-HIST_BITS): a bin holds the |T| whose float64 bit pattern shifted right by 52 − HIST_BITS
#: is the same.
HIST_BITS = 8
#: Bins kept: |T| from 2^HIST_EXP_MIN to 2^HIST_EXP_MAX mm (smaller values go to the first
#: bin, larger ones to the last); bin b (0 … N_HIST − 1) is the bit pattern's HIST_BASE + b.
HIST_EXP_MIN = -24
HIST_EXP_MAX = 24
HIST_BASE = ((1023 + HIST_EXP_MIN) << HIST_BITS) if HIST_EXP_MIN > -1023 else 0
N_HIST = (HIST_EXP_MAX - HIST_EXP_MIN) << HIST_BITS
#: |T| bins per chunk of a logged simulation's bin store (uint16 each).
BIN_CHUNK = 1024


@numba.njit(inline="always")
def hist_bin(a):
    """The histogram bin (0 … N_HIST − 1) of |T| = ``a`` >= 0: ``(bits of a) >> (52 −
    HIST_BITS)`` less HIST_BASE, clipped (NaN: 0). The bits come from a scalar ``view`` (an
    LLVM bitcast, numba's own lowering): through frexp, a call into numba's helpers per
    sample, the 4 000-run sweep's kernel with its legs took 0.61-0.67 s of CPU, 0.57-0.63 s
    this way (and as much as frexp through integer arithmetic on a 2^32)."""
    if not a > 0.0:
        return 0
    b = np.int64(np.float64(a).view(np.uint64) >> np.uint64(52 - HIST_BITS)) - HIST_BASE
    return min(max(b, 0), N_HIST - 1)


def taylor_counts(a_max: float) -> tuple[int, int]:
    """(terms of cos a, terms of sin(a)/a) of :func:`taylor_table` (its column lengths without
    the zero padding); (0, 0) for libm."""
    table = taylor_table(a_max)
    return int(table.shape[0]), int(np.count_nonzero(table[:, 1]))


def taylor_table(a_max: float) -> np.ndarray:
    """(L, 2) Taylor coefficients, in u = a², of cos a (column 0) and sin(a)/a (column 1): enough
    terms that the first omitted one is below 1e-17 for |a| ≤ a_max (the shorter column padded
    with zeros). (0, 2) when a_max > 0.5: :func:`cos_sinc` then calls libm."""
    if a_max > 0.5:
        return np.zeros((0, 2))
    cols: list[list[float]] = []
    for offset in (0, 1):  # cos: 1/(2j)!, sinc: 1/(2j+1)!
        coefs = []
        j = 0
        while True:
            coefs.append((-1) ** j / math.factorial(2 * j + offset))
            j += 1
            if a_max ** (2 * j) / math.factorial(2 * j + offset) < 1e-17:
                break
        cols.append(coefs)
    n = max(len(c) for c in cols)
    table = np.zeros((n, 2))
    for i, c in enumerate(cols):
        table[: len(c), i] = c
    return table


@numba.njit(inline="always")
def select_waypoint(xy, seg_cos, seg_sin, prow, k, last, x, y, wx, wy, cphi, sphi, tol2):
    """Eq. 11: while the robot is within d_T of waypoint k (d² ≤ d_T²) and k is not the last,
    move on to k + 1 (several in one step if they are close).

    Returns (k, x_wk, y_wk, cos φ, sin φ, Δx, Δy, d², arrived) with Δ = q_wk − (x, y) and
    ``arrived`` true within d_T of the last waypoint."""
    dx = wx - x
    dy = wy - y
    d2 = dx * dx + dy * dy
    near = d2 <= tol2
    while near and k < last:
        k += 1
        wx = xy[prow, k, 0]
        wy = xy[prow, k, 1]
        cphi = seg_cos[prow, k]
        sphi = seg_sin[prow, k]
        dx = wx - x
        dy = wy - y
        d2 = dx * dx + dy * dy
        near = d2 <= tol2
    return k, wx, wy, cphi, sphi, dx, dy, d2, near and k == last


@numba.njit(inline="always")
def tracking_error(x, y, c, s, cphi, sphi, dx, dy, d2):
    """Eq. 3 (x_e, y_e: the offset to q_wk rotated by −θ), θ_e of eq. 4 through
    cos θ_e = x_e / d and sin θ_e = y_e / d (1 and 0 at d = 0), and T of eq. 9 against the
    segment of direction φ (eq. 10). Returns an :class:`~wpsim.kernel.records.Err`."""
    dist = math.sqrt(d2)
    x_e = c * dx + s * dy
    y_e = c * dy - s * dx
    if dist == 0.0:
        cos_e = 1.0
        sin_e = 0.0
    else:
        inv = 1.0 / dist
        cos_e = x_e * inv
        sin_e = y_e * inv
    cross = cphi * dy - sphi * dx  # eq. 9: sin φ (x − x_wk) − cos φ (y − y_wk)
    return Err(x_e, y_e, cos_e, sin_e, cross, dist, x, y, c, s)


@numba.njit(inline="always")
def soft_limits(v_cmd, w_cmd, v_min, v_max, w_max):
    """v clipped to [v_min, v_max] (mm/s), ω to [−ω_max, ω_max] (rad/s)."""
    return min(max(v_cmd, v_min), v_max), min(max(w_cmd, -w_max), w_max)


@numba.njit(inline="always")
def wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max):
    """Eq. 7 wheel speeds ω1 (right) = a_v v + a_w ω, ω2 (left) = a_v v − a_w ω (rad/s), each
    clipped to ±wheel_max, and eq. 5 back to (v, ω) where a wheel was clipped (elsewhere eq. 5
    after eq. 7 is the identity up to rounding, and (v, ω) are kept as they are).

    Returns (v, ω, ω1, ω2, clipped)."""
    p = v_c * a_v
    q = w_c * a_w
    wr = min(max(p + q, -wheel_max), wheel_max)
    wl = min(max(p - q, -wheel_max), wheel_max)
    clipped = abs(p) + abs(q) > wheel_max
    if clipped:
        return b_v * (wr + wl), b_w * (wr - wl), wr, wl, True
    return v_c, w_c, wr, wl, False


@numba.njit(inline="always")
def accumulate(fs, lane, step, cross, v, w, v_r, saturated):
    """Add sample ``step`` to the lane's sums: Σ|T|, ΣT², max|T|, Σ|v − v_r|, the saturated
    samples and Σ|ω_i − ω_{i−1}| (from the second sample on)."""
    a = abs(cross)
    fs[lane, SAT] += 1.0 if saturated else 0.0
    fs[lane, ABS_T] += a
    fs[lane, MAX_T] = max(fs[lane, MAX_T], a)
    fs[lane, SQ_T] += cross * cross
    fs[lane, ABS_DV] += abs(v - v_r)
    if step > 0:
        fs[lane, EFFORT] += abs(w - fs[lane, W_PREV])
    fs[lane, W_PREV] = w


#: Taylor coefficients of cos a and sin(a)/a in u = a² (the values :func:`taylor_table` lists).
_COS = tuple((-1) ** j / math.factorial(2 * j) for j in range(8))
_SINC = tuple((-1) ** j / math.factorial(2 * j + 1) for j in range(8))
C0, C1, C2, C3, C4, C5, C6, C7 = _COS
S0, S1, S2, S3, S4, S5, S6, S7 = _SINC


@numba.njit(inline="always")
def _horner(u, n, k0, k1, k2, k3, k4, k5, k6, k7):
    """k0 + k1 u + … + k_{n−1} u^{n−1} (1 ≤ n ≤ 8) by Horner's scheme, unrolled for each n (the
    coefficients are compile-time constants: no loads, no loop)."""
    if n == 1:
        return k0
    if n == 2:
        return u * k1 + k0
    if n == 3:
        return (u * k2 + k1) * u + k0
    if n == 4:
        return ((u * k3 + k2) * u + k1) * u + k0
    if n == 5:
        return (((u * k4 + k3) * u + k2) * u + k1) * u + k0
    if n == 6:
        return ((((u * k5 + k4) * u + k3) * u + k2) * u + k1) * u + k0
    if n == 7:
        return (((((u * k6 + k5) * u + k4) * u + k3) * u + k2) * u + k1) * u + k0
    return ((((((u * k7 + k6) * u + k5) * u + k4) * u + k3) * u + k2) * u + k1) * u + k0


@numba.njit(inline="always")
def cos_sinc(a, n_cos, n_sinc):
    """cos a and sin(a)/a: the Taylor polynomials of :func:`taylor_table` with ``n_cos`` and
    ``n_sinc`` terms (its table's column lengths without the zero padding, which adds nothing:
    u·0 + c = c exactly), or libm when ``n_cos`` is 0."""
    if n_cos == 0:
        return math.cos(a), (math.sin(a) / a if a != 0.0 else 1.0)
    u = a * a
    oc = _horner(u, n_cos, C0, C1, C2, C3, C4, C5, C6, C7)
    os_ = _horner(u, n_sinc, S0, S1, S2, S3, S4, S5, S6, S7)
    return oc, os_


@numba.njit(inline="always")
def rotate(c, s, ca, sa):
    """The unit vector (c, s) rotated by the angle whose cosine and sine are (ca, sa)."""
    return c * ca - s * sa, s * ca + c * sa


@numba.njit(inline="always")
def posture_update(x, y, th, c, s, v, w, dt, half_dt, exact, n_cos, n_sinc):
    """Eq. 2 over dt for the held command (v, ω): forward Euler (x += v dt cos θ, …), or the
    exact arc (the chord v dt sinc(ω dt / 2) along the mid-step heading). (c, s) is rotated,
    not recomputed. Returns (x, y, θ, cos θ, sin θ)."""
    # one cos_sinc for both integrators (half the turn for the exact arc, all of it for Euler):
    # its Taylor polynomials are the largest part of the inlined code numba copies
    a = w * half_dt if exact else w * dt
    ca, sc = cos_sinc(a, n_cos, n_sinc)
    sa = sc * a
    u = v * dt
    if exact:
        u = u * sc  # chord length
        c, s = rotate(c, s, ca, sa)  # heading at mid-step
        x = x + c * u
        y = y + s * u
        c, s = rotate(c, s, ca, sa)
        th = th + a * 2.0
    else:
        x = x + c * u
        y = y + s * u
        th = th + a
        c, s = rotate(c, s, ca, sa)
    return x, y, th, c, s


@numba.njit(inline="always")
def renormalise(c, s):
    """(c, s) / |(c, s)|: keeps the heading a unit vector despite rounding."""
    t = math.hypot(c, s)
    return c / t, s / t


@numba.njit(inline="always")
def init_lane(fs, ints, lane, r, prow, x0, y0, th0, c0, s0, nlim, xy, seg_cos, seg_sin, count):
    """Start run ``r`` in ``lane``: its start pose, targeting waypoint 1, its sums zero (the
    caller zeroes the controller's memory, whose layout differs between the two paths)."""
    p = prow[r]
    fs[lane, X] = x0[r]
    fs[lane, Y] = y0[r]
    fs[lane, TH] = th0[r]
    fs[lane, C] = c0[r]
    fs[lane, S] = s0[r]
    fs[lane, WX] = xy[p, 1, 0]
    fs[lane, WY] = xy[p, 1, 1]
    fs[lane, CPHI] = seg_cos[p, 1]
    fs[lane, SPHI] = seg_sin[p, 1]
    for j in range(ABS_T, W_PREV + 1):
        fs[lane, j] = 0.0
    for j in range(SF_BOUND, SF_OVER + 1):
        fs[lane, j] = 0.0
    fs[lane, SF_BOUND] = -1.0  # no search yet: the first sample scans every segment
    if count[p] < 3:  # no interior waypoint, no turn
        fs[lane, SF_CUT] = math.nan
        fs[lane, SF_OVER] = math.nan
    ints[lane, SF_NEAR] = 1
    ints[lane, RUN] = r
    ints[lane, PROW] = p
    ints[lane, K] = 1
    ints[lane, LAST] = count[p] - 1
    ints[lane, NLIM] = nlim[r]
    ints[lane, STEP] = 0
    ints[lane, ARRIVED] = 0
    ints[lane, BIN_HEAD] = -1
    ints[lane, BIN_TAIL] = -1
    ints[lane, BIN_FILL] = BIN_CHUNK


@numba.njit(inline="always")
def finish(fs, ints, lane, out_f, out_i, arrived):
    """Store the lane's run: its sums, final pose, steps and outcome, by run."""
    r = ints[lane, RUN]
    out_f[r, O_ABS_T] = fs[lane, ABS_T]
    out_f[r, O_SQ_T] = fs[lane, SQ_T]
    out_f[r, O_MAX_T] = fs[lane, MAX_T]
    out_f[r, O_ABS_DV] = fs[lane, ABS_DV]
    out_f[r, O_SAT] = fs[lane, SAT]
    out_f[r, O_EFFORT] = fs[lane, EFFORT]
    out_f[r, O_X] = fs[lane, X]
    out_f[r, O_Y] = fs[lane, Y]
    out_f[r, O_TH] = fs[lane, TH]
    out_f[r, O_MAX_DEV] = fs[lane, SF_MAX_D]
    out_f[r, O_SUM_DEV] = fs[lane, SF_SUM_D]
    out_f[r, O_OUT_N] = fs[lane, SF_OUT_N]
    out_f[r, O_OUT_D] = fs[lane, SF_OUT_D]
    out_f[r, O_CUT] = fs[lane, SF_CUT]
    out_f[r, O_OVER] = fs[lane, SF_OVER]
    out_i[r, O_STEPS] = ints[lane, STEP]
    out_i[r, O_ARRIVED] = 1 if arrived else 0
    out_i[r, O_WAYPOINT] = ints[lane, K]
    out_i[r, O_START] = ints[lane, START_TICK]
    out_i[r, O_BINS] = ints[lane, BIN_HEAD]


# --------------------------------------------------------------------------- realism (issue 13)
#
# Compiled in only by the realistic lane module (``REAL``, :mod:`wpsim.realism`): its lanes have
# N_REAL_F more float columns after N_FLOAT, then the latency FIFO (2 per control period of
# latency: right, left). The ideal kernel never touches them.
(
    XH,  # estimated pose: x, mm
    YH,  # y, mm
    THH,  # heading, rad (not wrapped)
    CH,  # cos of it
    SH,  # sin of it
    ENC_R,  # encoder readings before quantisation: right wheel angle as measured, rad
    ENC_L,
    LAST_R,  # the (quantised) reading at the previous control update, rad
    LAST_L,
    SC_R,  # 1 + the run's systematic scale error of each wheel's encoder
    SC_L,
    U_R,  # the motor targets (the command that reached the motors), rad/s
    U_L,
    WD_R,  # the delivered wheel speeds (the motors' state), rad/s
    WD_L,
    WC_R,  # the commanded wheel speeds after eq. 7's clip (the last control update), rad/s
    WC_L,
    SAT_H,  # 1.0 when that command was limited (held with it)
    P00,  # EKF covariance of (x, y, θ), upper triangle, mm², mm·rad, rad²
    P01,
    P02,
    P11,
    P12,
    P22,
    FIX_N,  # fixes arrived up to the last control update
) = range(N_FLOAT, N_FLOAT + 25)
N_REAL_F = 25
#: First FIFO column: slot j holds (right, left) at FIFO + 2j, FIFO + 2j + 1.
FIFO = N_FLOAT + N_REAL_F

# The realism parameters ``rpar`` (float64), from :func:`wpsim.kernel.engine.real_parameters`.
(
    R_EVERY,  # steps per control period P
    R_LAT,  # latency in control periods
    R_FIX_PER_STEP,  # fixes per step, fix_rate · dt (0: none)
    R_DEADBAND,  # rad/s
    R_LAG,  # e^{−dt/τ} (0 for τ = 0)
    R_DW_MAX,  # wheel_accel_max · dt, rad/s per step (inf: none)
    R_TICKS_PER_RAD,  # ticks per radian (0: no quantisation)
    R_TICK_RAD,  # radians per tick
    R_SLIP,  # slip σ · √12 / √r: the uniform draw has variance 1/12; per √rad of wheel turn
    R_SCALE_SIGMA,  # relative
    R_RADIUS,  # wheel radius d_w / 2, mm
    R_TRACK,  # wheel track w_T, mm
    R_FIX_XY,  # σ of a fix on x and y, mm
    R_FIX_TH,  # σ of a fix on θ, rad
    R_Q_SLIP,  # EKF: slip σ², mm
    R_Q_SCALE,  # EKF: scale σ²
    R_Q_TICK,  # EKF: (mm per tick)² / 6, mm²
    R_ODO_NCOS,  # Taylor terms of the odometry's turn over one control period (0: libm)
    R_ODO_NSINC,
    R_ODO,  # 1: the law sees the odometry's estimate; 0: the true pose
    R_FIXES,  # 1: absolute fixes are fused (fix rate > 0)
    R_NOISE,  # 1: the model draws noise (scale, slip, fixes)
) = range(22)
N_RPAR = 22
# Int columns of a realistic robot's lanes after N_INT: steps to the next control update, the
# latency FIFO's next slot.
CNT, SLOT = range(N_INT, N_INT + 2)
N_REAL_I = 2

# Extra trace rows of a realistic robot (after N_TRACE_F).
T_WRD, T_WLD, T_XH, T_YH, T_THH = range(N_TRACE_F, N_TRACE_F + 5)
N_TRACE_F_REAL = N_TRACE_F + 5

_U = np.uint64
_GAMMA = _U(0x9E3779B97F4A7C15)
_M1 = _U(0xBF58476D1CE4E5B9)
_M2 = _U(0x94D049BB133111EB)
_TWO_M32 = 2.0**-32
_TWO_M53 = 2.0**-53
#: Noise streams of one step (the counter is 8 · step + stream).
STREAM_SLIP, STREAM_FIX_A, STREAM_FIX_B, STREAM_SCALE, STREAM_FIX_C = 0, 2, 3, 4, 6


@numba.njit(inline="always")
def mix64(z):
    """SplitMix64's output function (uint64 → uint64; :func:`wpsim.realism._mix`)."""
    z = (z ^ (z >> _U(30))) * _M1
    z = (z ^ (z >> _U(27))) * _M2
    return z ^ (z >> _U(31))


@numba.njit(inline="always")
def draw(key, step, stream):
    """A run's 64 random bits for (step, stream): mix64(key + (8 step + stream + 1) γ), a
    counter-based generator (nothing but the run's key and the counter goes in)."""
    return mix64(key + _U(8 * step + stream + 1) * _GAMMA)


@numba.njit(inline="always")
def uniform_pair(z):
    """Two values uniform on [−1/2, 1/2) (variance 1/12) from the 32-bit halves of z."""
    hi = np.int64(z >> _U(32))
    lo = np.int64(z & _U(0xFFFFFFFF))
    return float(hi) * _TWO_M32 - 0.5, float(lo) * _TWO_M32 - 0.5


@numba.njit(inline="always")
def irwin_hall(z):
    """An approximately standard normal value from one 64-bit draw: the sum of its four 16-bit
    uniforms, centred and scaled to variance 1 (Irwin–Hall of order 4: bounded at ±2√3, its
    kurtosis 2.4 against 3). One hash instead of Box–Muller's logarithm, root and sine."""
    m = _U(0xFFFF)
    a = np.int64(z & m) + np.int64((z >> _U(16)) & m)
    b = np.int64((z >> _U(32)) & m) + np.int64(z >> _U(48))
    return (float(a + b) * (1.0 / 65536.0) - 2.0) * 1.7320508075688772


@numba.njit(inline="always")
def normal_pair(z1, z2):
    """Two standard normal values by Box–Muller from two 64-bit draws."""
    u1 = (float(np.int64(z1 >> _U(11))) + 1.0) * _TWO_M53  # (0, 1]
    u2 = float(np.int64(z2 >> _U(11))) * _TWO_M53
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


@numba.njit(inline="always")
def actuator(u, w, deadband, lag, dw_max):
    """One wheel's motor over one step (rad/s): a deadband (|u| < deadband gives 0), the exact
    first-order lag for a target u held over dt (u + (ω_prev − u) e^{−dt/τ}; lag = e^{−dt/τ}, 0
    for no lag gives u exactly), then the acceleration limit: ω clipped to
    [ω_prev − dw_max, ω_prev + dw_max], dw_max = a_max dt (so |Δω| ≤ dw_max to rounding)."""
    u = 0.0 if abs(u) < deadband else u
    target = u + (w - u) * lag
    # branchless (min/max): the law's chattering makes the limit's branches unpredictable
    return min(max(target, w - dw_max), w + dw_max)


@numba.njit(inline="always")
def wrap(a):
    """a wrapped to [−π, π)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@numba.njit(inline="always")
def ekf_predict(fs, lane, cm, sm, s_r, s_l, rpar):
    """Propagate the EKF covariance over one odometry increment (wheel travels s_r, s_l, mm)
    about the mid-increment heading (cos, sin = cm, sm): P ← F P Fᵀ + G Q Gᵀ,
    F = ∂(eq. 2)/∂(x, y, θ), G = ∂(eq. 2)/∂(s_r, s_l), Q = diag(q(s_r), q(s_l)),
    q(s) = σ_slip² |s| + σ_scale² s² + (mm per tick)²/6.

    G is the full Jacobian of the standard differential-drive odometry model (Siegwart,
    Nourbakhsh and Scaramuzza, *Introduction to Autonomous Mobile Robots*, eq. 5.9): with
    Δs = (s_r + s_l)/2, θ_m the mid-increment heading and e = Δs / (2 w_T),
    ∂x/∂s_{r,l} = cos θ_m / 2 ∓ e sin θ_m, ∂y/∂s_{r,l} = sin θ_m / 2 ± e cos θ_m,
    ∂θ/∂s_{r,l} = ±1 / w_T."""
    w_t = rpar[R_TRACK]
    ds = 0.5 * (s_r + s_l)
    a = -ds * sm
    b = ds * cm
    q_r = rpar[R_Q_SLIP] * abs(s_r) + rpar[R_Q_SCALE] * s_r * s_r + rpar[R_Q_TICK]
    q_l = rpar[R_Q_SLIP] * abs(s_l) + rpar[R_Q_SCALE] * s_l * s_l + rpar[R_Q_TICK]
    e = ds / (2.0 * w_t)
    gxr = 0.5 * cm - e * sm  # G's rows: x, y by the right and the left wheel's travel
    gxl = 0.5 * cm + e * sm
    gyr = 0.5 * sm + e * cm
    gyl = 0.5 * sm - e * cm
    p00 = fs[lane, P00]
    p01 = fs[lane, P01]
    p02 = fs[lane, P02]
    p11 = fs[lane, P11]
    p12 = fs[lane, P12]
    p22 = fs[lane, P22]
    fs[lane, P00] = p00 + 2.0 * a * p02 + a * a * p22 + (gxr * gxr * q_r + gxl * gxl * q_l)
    fs[lane, P01] = p01 + a * p12 + b * (p02 + a * p22) + (gxr * gyr * q_r + gxl * gyl * q_l)
    fs[lane, P02] = p02 + a * p22 + (gxr * q_r - gxl * q_l) / w_t
    fs[lane, P11] = p11 + 2.0 * b * p12 + b * b * p22 + (gyr * gyr * q_r + gyl * gyl * q_l)
    fs[lane, P12] = p12 + b * p22 + (gyr * q_r - gyl * q_l) / w_t
    fs[lane, P22] = p22 + (q_r + q_l) / (w_t * w_t)


@numba.njit(inline="always")
def ekf_update(fs, lane, zx, zy, zth, rxy, rth):
    """Fuse an absolute pose fix z = (x, y, θ) (H = I, R = diag(rxy, rxy, rth), variances) into
    the estimate: K = P (P + R)⁻¹, x̂ += K ν (ν's heading wrapped), P ← P − K P."""
    p00 = fs[lane, P00]
    p01 = fs[lane, P01]
    p02 = fs[lane, P02]
    p11 = fs[lane, P11]
    p12 = fs[lane, P12]
    p22 = fs[lane, P22]
    s00 = p00 + rxy
    s11 = p11 + rxy
    s22 = p22 + rth
    # S⁻¹ of the symmetric S by its adjugate
    c00 = s11 * s22 - p12 * p12
    c01 = p02 * p12 - p01 * s22
    c02 = p01 * p12 - p02 * s11
    c11 = s00 * s22 - p02 * p02
    c12 = p01 * p02 - s00 * p12
    c22 = s00 * s11 - p01 * p01
    inv = 1.0 / (s00 * c00 + p01 * c01 + p02 * c02)
    i00, i01, i02 = c00 * inv, c01 * inv, c02 * inv
    i11, i12, i22 = c11 * inv, c12 * inv, c22 * inv
    # K = P S⁻¹ (P and S⁻¹ symmetric)
    k00 = p00 * i00 + p01 * i01 + p02 * i02
    k01 = p00 * i01 + p01 * i11 + p02 * i12
    k02 = p00 * i02 + p01 * i12 + p02 * i22
    k10 = p01 * i00 + p11 * i01 + p12 * i02
    k11 = p01 * i01 + p11 * i11 + p12 * i12
    k12 = p01 * i02 + p11 * i12 + p12 * i22
    k20 = p02 * i00 + p12 * i01 + p22 * i02
    k21 = p02 * i01 + p12 * i11 + p22 * i12
    k22 = p02 * i02 + p12 * i12 + p22 * i22
    nx = zx - fs[lane, XH]
    ny = zy - fs[lane, YH]
    nt = wrap(zth - fs[lane, THH])
    fs[lane, XH] += k00 * nx + k01 * ny + k02 * nt
    fs[lane, YH] += k10 * nx + k11 * ny + k12 * nt
    d_th = k20 * nx + k21 * ny + k22 * nt
    fs[lane, THH] += d_th
    if abs(d_th) <= 0.5:  # rotate (cos, sin) by the correction: Taylor, exact to 1e-17 here
        ca, sc = cos_sinc(d_th, 8, 8)
        c, s = rotate(fs[lane, CH], fs[lane, SH], ca, sc * d_th)
        fs[lane, CH] = c
        fs[lane, SH] = s
    else:
        fs[lane, CH] = math.cos(fs[lane, THH])
        fs[lane, SH] = math.sin(fs[lane, THH])
    fs[lane, P00] = p00 - (k00 * p00 + k01 * p01 + k02 * p02)
    fs[lane, P01] = p01 - (k00 * p01 + k01 * p11 + k02 * p12)
    fs[lane, P02] = p02 - (k00 * p02 + k01 * p12 + k02 * p22)
    fs[lane, P11] = p11 - (k10 * p01 + k11 * p11 + k12 * p12)
    fs[lane, P12] = p12 - (k10 * p02 + k11 * p12 + k12 * p22)
    fs[lane, P22] = p22 - (k20 * p02 + k21 * p12 + k22 * p22)


@numba.njit(inline="always")
def init_real(fs, ints, lane, key, rpar, noise):
    """A new run's realism state: the estimate at the true start pose (the robot knows where it
    starts), encoders at 0, the motors at rest, no command in the FIFO, covariance 0, and the
    run's wheel scale errors (normal, σ = R_SCALE_SIGMA) drawn from its key."""
    fs[lane, XH] = fs[lane, X]
    fs[lane, YH] = fs[lane, Y]
    fs[lane, THH] = fs[lane, TH]
    fs[lane, CH] = fs[lane, C]
    fs[lane, SH] = fs[lane, S]
    for j in range(ENC_R, SC_R):
        fs[lane, j] = 0.0
    for j in range(U_R, fs.shape[1]):
        fs[lane, j] = 0.0
    fs[lane, SC_R] = 1.0
    fs[lane, SC_L] = 1.0
    ints[lane, CNT] = 0
    ints[lane, SLOT] = 0
    if noise and rpar[R_SCALE_SIGMA] > 0.0:
        e_r, e_l = normal_pair(draw(key, 0, STREAM_SCALE), draw(key, 0, STREAM_SCALE + 1))
        fs[lane, SC_R] = 1.0 + rpar[R_SCALE_SIGMA] * e_r
        fs[lane, SC_L] = 1.0 + rpar[R_SCALE_SIGMA] * e_l
