"""Compiled codecs of the log: trace columns, leg statistics and the derived trace columns.

Trace columns (chosen by measurement: ``bench/bench_logging.py::test_trace_encodings`` prints the
table; bytes per row after zstd level -1, one kernel hand-over of 256 lanes per block, the random
sharp-turn sweep with every controller, seeds 0-49):

============  ====  ====  ====  =====  ======
column        raw   BSS   XOR   delta  delta2
============  ====  ====  ====  =====  ======
x             5.8   4.3   4.1   3.2    2.8
y             5.5   4.1   4.0   3.1    2.7
heading       4.4   2.5   2.3   1.8    1.7
v_cmd         3.2   2.2   2.2   2.0    1.8
omega_cmd     5.6   4.3   4.3   3.9    3.6
============  ====  ====  ====  =====  ======

(rows sorted by run, then step, within a block; interleaved in lane order, as the kernel hands
them over, every encoding stays above 5 bytes per value for x and y). So a float64 column is
stored as ``f64/delta2/bss``: its bit patterns as uint64, second differences within each run's
segment (mod 2^64, exactly invertible), then byte-stream split (the 8 byte planes one after the
other, which zstd compresses plane by plane). Integer columns (the waypoint index, 0.005 bytes
per row: cheaper to store than to recompute by replaying eq. 11) are ``u32/delta/bss``.

Derived columns (:func:`derive_ideal`) are recomputed with the kernel's own stage functions
(:mod:`wpsim.kernel.stages`), so they are bit for bit the simulator's: eq. 7, 5 and the soft
limits from the commands; eq. 9 from the pose and the active waypoint; eq. 3 from the pose and
the heading vector (cos θ, sin θ), which the kernel rotates step by step (it is not cos of the
logged heading: the two differ by ~1e-13 after thousands of steps), so it is replayed here from
the run's start heading and the applied turn rates, in step order.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wpsim.kernel import stages as st

U8 = np.uint8
#: Bits of mantissa kept by the |T| histograms of the leg statistics (relative bin width
#: 2^-HIST_BITS; see :func:`hist_value`).
HIST_BITS = 8
_SHIFT = np.uint64(52 - HIST_BITS)


# --------------------------------------------------------------------------- grouping


@numba.njit(cache=True, nogil=True)
def group_by_key(key):
    """A stable counting sort of the (R,) int64 ``key``: (order, seg_key, seg_start) with
    ``key[order]`` ascending, rows of one key in their original order, segment j the rows
    ``order[seg_start[j]:seg_start[j + 1]]`` of key ``seg_key[j]``."""
    n = key.shape[0]
    if n == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.zeros(1, np.int64)
    lo = key[0]
    hi = key[0]
    for i in range(n):
        lo = min(lo, key[i])
        hi = max(hi, key[i])
    width = hi - lo + 1
    counts = np.zeros(width + 1, np.int64)
    for i in range(n):
        counts[key[i] - lo + 1] += 1
    nseg = 0
    for j in range(width):
        if counts[j + 1] > 0:
            nseg += 1
        counts[j + 1] += counts[j]
    pos = counts[:width].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        r = key[i] - lo
        order[pos[r]] = i
        pos[r] += 1
    seg_key = np.empty(nseg, np.int64)
    seg_start = np.empty(nseg + 1, np.int64)
    s = 0
    for j in range(width):
        if counts[j + 1] > counts[j]:
            seg_key[s] = j + lo
            seg_start[s] = counts[j]
            s += 1
    seg_start[nseg] = n
    return order, seg_key, seg_start


@numba.njit(cache=True, nogil=True)
def split_steps(order, seg_key, seg_start, step, stride):
    """Cut the segments of :func:`group_by_key` where a run's next row is not ``stride`` steps
    after the one before (a segment of a trace block is a run's rows at consecutive steps):
    (seg_key, seg_start) of the cut segments (the same when nothing is cut)."""
    n_cut = 0
    for s in range(seg_key.shape[0]):
        for j in range(seg_start[s] + 1, seg_start[s + 1]):
            if step[order[j]] != step[order[j - 1]] + stride:
                n_cut += 1
    if n_cut == 0:
        return seg_key, seg_start
    keys = np.empty(seg_key.shape[0] + n_cut, np.int64)
    starts = np.empty(seg_key.shape[0] + n_cut + 1, np.int64)
    m = 0
    for s in range(seg_key.shape[0]):
        keys[m] = seg_key[s]
        starts[m] = seg_start[s]
        m += 1
        for j in range(seg_start[s] + 1, seg_start[s + 1]):
            if step[order[j]] != step[order[j - 1]] + stride:
                keys[m] = seg_key[s]
                starts[m] = j
                m += 1
    starts[m] = seg_start[seg_key.shape[0]]
    return keys, starts


# --------------------------------------------------------------------------- trace columns


@numba.njit(cache=True, nogil=True)
def encode_f64(bits, order, seg_start, out):
    """``f64/delta2/bss`` of ``bits[order]`` (uint64 bit patterns) into ``out`` (8 R uint8).

    Two passes (the differences, then each byte plane in a loop of its own that the compiler
    vectorises): measured 4 ns per value, against 12 ns in one pass."""
    n = order.shape[0]
    tmp = np.empty(n, np.uint64)
    zero = np.uint64(0)
    for s in range(seg_start.shape[0] - 1):
        p1 = zero
        p2 = zero
        for i in range(seg_start[s], seg_start[s + 1]):
            v = bits[order[i]]
            d = v - p1
            tmp[i] = d - p2
            p1 = v
            p2 = d
    mask = np.uint64(0xFF)
    for b in range(8):
        sh = np.uint64(8 * b)
        base = b * n
        for i in range(n):
            out[base + i] = U8((tmp[i] >> sh) & mask)


@numba.njit(cache=True, nogil=True)
def decode_f64(data, seg_rows, out):
    """Inverse of :func:`encode_f64`: (R,) uint64 bit patterns into ``out``."""
    n = out.shape[0]
    for i in range(n):
        out[i] = np.uint64(0)
    for b in range(8):
        sh = np.uint64(8 * b)
        base = b * n
        for i in range(n):
            out[i] |= np.uint64(data[base + i]) << sh
    i = 0
    zero = np.uint64(0)
    for s in range(seg_rows.shape[0]):
        p1 = zero
        p2 = zero
        for _ in range(seg_rows[s]):
            p2 = p2 + out[i]
            p1 = p1 + p2
            out[i] = p1
            i += 1


@numba.njit(cache=True, nogil=True)
def encode_u32(values, order, seg_start, out):
    """``u32/delta/bss`` of ``values[order]`` (int64 in [0, 2^32)) into ``out`` (4 R uint8)."""
    n = order.shape[0]
    for s in range(seg_start.shape[0] - 1):
        prev = np.uint32(0)
        for i in range(seg_start[s], seg_start[s + 1]):
            v = np.uint32(values[order[i]])
            d = np.uint32(v - prev)
            prev = v
            for b in range(4):
                out[b * n + i] = U8(d & np.uint32(0xFF))
                d = np.uint32(d >> np.uint32(8))


@numba.njit(cache=True, nogil=True)
def decode_u32(data, seg_rows, out):
    """Inverse of :func:`encode_u32` into ``out`` ((R,) uint32)."""
    n = out.shape[0]
    i = 0
    for s in range(seg_rows.shape[0]):
        prev = np.uint32(0)
        for _ in range(seg_rows[s]):
            d = np.uint32(0)
            for b in range(3, -1, -1):
                d = np.uint32((d << np.uint32(8)) | np.uint32(data[b * n + i]))
            prev = np.uint32(prev + d)
            out[i] = prev
            i += 1


# --------------------------------------------------------------------------- derived columns

#: The kernel's posture update takes the Taylor table (``coefs``) or, in kernels that unroll the
#: polynomials, their lengths from ``par`` (``P_N_COS``, ``P_N_SINC``): the replay follows
#: whichever :mod:`wpsim.kernel.stages` this wpsim has.
_UNROLLED = hasattr(st, "P_N_COS")
if _UNROLLED:

    @numba.njit(inline="always")
    def _advance(x, y, c, s, v, w, par_row, tab):  # pragma: no cover - the unrolled kernel
        return st.posture_update(
            x,
            y,
            0.0,
            c,
            s,
            v,
            w,
            par_row[st.P_DT],
            par_row[st.P_HALF_DT],
            par_row[st.P_EXACT] != 0.0,
            np.int64(par_row[st.P_N_COS]),
            np.int64(par_row[st.P_N_SINC]),
        )

else:

    @numba.njit(inline="always")
    def _advance(x, y, c, s, v, w, par_row, tab):
        return st.posture_update(
            x,
            y,
            0.0,
            c,
            s,
            v,
            w,
            par_row[st.P_DT],
            par_row[st.P_HALF_DT],
            par_row[st.P_EXACT] != 0.0,
            tab,
        )


# Columns of the derived outputs (rows of ``out`` in derive_ideal).
D_V, D_W, D_WR, D_WL, D_XE, D_YE, D_CROSS = range(7)
N_DERIVED = 7


@numba.njit(cache=True, nogil=True)
def derive_ideal(
    seg_table,
    seg_first,
    seg_rows,
    x,
    y,
    k,
    v_cmd,
    w_cmd,
    xy,
    seg_cos,
    seg_sin,
    par,
    coefs,
    n_coefs,
    coef_row,
    state,
    want,
    out,
    valid,
):
    """The derived trace columns of the rows of one block, for runs of the ideal model.

    Args:
        seg_table: (S,) row of each segment's run in the per-run tables below; seg_first: (S,)
            its first step; seg_rows: (S,) its rows (consecutive steps).
        x, y, v_cmd, w_cmd: (R,) float64; k: (R,) int64 active waypoint.
        xy, seg_cos, seg_sin: (P, M, 2), (P, M), (P, M) each run's polyline (PathBatch rows).
        par: (P, N_PAR) each run's kernel parameters; coefs: (T, L, 2) Taylor tables, padded;
            n_coefs: (T,) their lengths; coef_row: (P,) each run's table.
        state: (P, 3) per run: cos θ, sin θ of its next step and that step's index (−1 when the
            heading vector is unknown: a run whose rows do not start at step 0 or skip steps).
        want: (N_DERIVED,) bool, the columns to compute; out: (N_DERIVED, R) float64;
        valid: (R,) bool, set False for rows whose x_e, y_e cannot be replayed.
    """
    i = 0
    replay = want[D_XE] or want[D_YE]
    for s in range(seg_table.shape[0]):
        p = seg_table[s]
        v_min = par[p, st.P_V_MIN]
        v_max = par[p, st.P_V_MAX]
        w_max = par[p, st.P_W_MAX]
        a_v = par[p, st.P_A_V]
        a_w = par[p, st.P_A_W]
        b_v = par[p, st.P_B_V]
        b_w = par[p, st.P_B_W]
        wheel_max = par[p, st.P_WHEEL_MAX]
        tab = coefs[coef_row[p], : n_coefs[coef_row[p]]]
        step = seg_first[s]
        ok = replay and state[p, 2] == step
        c = state[p, 0]
        sn = state[p, 1]
        for _ in range(seg_rows[s]):
            v_c, w_c = st.soft_limits(v_cmd[i], w_cmd[i], v_min, v_max, w_max)
            v, w, wr, wl, _clip = st.wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
            out[D_V, i] = v
            out[D_W, i] = w
            out[D_WR, i] = wr
            out[D_WL, i] = wl
            kk = k[i]
            dx = xy[p, kk, 0] - x[i]
            dy = xy[p, kk, 1] - y[i]
            out[D_CROSS, i] = seg_cos[p, kk] * dy - seg_sin[p, kk] * dx  # eq. 9
            if replay:
                if ok:
                    out[D_XE, i] = c * dx + sn * dy  # eq. 3
                    out[D_YE, i] = c * dy - sn * dx
                    _x, _y, _th, c, sn = _advance(x[i], y[i], c, sn, v, w, par[p], tab)
                    if (step + 1) & (st.RENORM_EVERY - 1) == 0:
                        c, sn = st.renormalise(c, sn)
                else:
                    out[D_XE, i] = np.nan
                    out[D_YE, i] = np.nan
                    valid[i] = False
            step += 1
            i += 1
        if replay:
            state[p, 0] = c
            state[p, 1] = sn
            state[p, 2] = step if ok else -1


# --------------------------------------------------------------------------- leg statistics

# Per-slot accumulators of the legs being measured (rows of ``acc``, float64) and ``iacc``.
A_SUM_T, A_SUM_SQ, A_MAX_T, A_SUM_DV, A_EFFORT, A_W_PREV = range(6)
N_ACC = 6
I_LEG, I_SAMPLES, I_FIRST, I_LAST, I_SAT, I_HAS_PREV, I_HLO, I_HHI = range(8)
N_IACC = 8
# Columns of a closed leg (``legs_f`` float64 and ``legs_i`` int64 rows).
L_SUM_T, L_SUM_SQ, L_MAX_T, L_SUM_DV, L_EFFORT = range(5)
N_LEG_F = 5
L_RUN, L_LEG, L_SAMPLES, L_FIRST, L_LAST, L_SAT, L_HIST = range(7)
N_LEG_I = 7
#: Histogram bins kept per slot: |T| from 2^-HIST_EXP_MIN to 2^HIST_EXP_MAX mm (smaller values
#: go to the first bin, larger ones to the last).
HIST_EXP_MIN = -24
HIST_EXP_MAX = 24
HIST_BASE = ((1023 + HIST_EXP_MIN) << HIST_BITS) if HIST_EXP_MIN > -1023 else 0
N_HIST = (HIST_EXP_MAX - HIST_EXP_MIN) << HIST_BITS


@numba.njit(cache=True, nogil=True)
def _close_leg(slot, run_id, acc, iacc, hist, legs_f, legs_i, n_legs, pairs, n_pairs):
    """Append the slot's open leg to the closed legs (and its histogram to ``pairs``);
    returns (legs_f, legs_i, n_legs, pairs, n_pairs), grown when full."""
    if n_legs == legs_f.shape[1]:
        bigger_f = np.empty((N_LEG_F, 2 * n_legs + 16))
        bigger_i = np.empty((N_LEG_I, 2 * n_legs + 16), np.int64)
        bigger_f[:, :n_legs] = legs_f[:, :n_legs]
        bigger_i[:, :n_legs] = legs_i[:, :n_legs]
        legs_f = bigger_f
        legs_i = bigger_i
    legs_f[L_SUM_T, n_legs] = acc[slot, A_SUM_T]
    legs_f[L_SUM_SQ, n_legs] = acc[slot, A_SUM_SQ]
    legs_f[L_MAX_T, n_legs] = acc[slot, A_MAX_T]
    legs_f[L_SUM_DV, n_legs] = acc[slot, A_SUM_DV]
    legs_f[L_EFFORT, n_legs] = acc[slot, A_EFFORT]
    legs_i[L_RUN, n_legs] = run_id
    legs_i[L_LEG, n_legs] = iacc[slot, I_LEG]
    legs_i[L_SAMPLES, n_legs] = iacc[slot, I_SAMPLES]
    legs_i[L_FIRST, n_legs] = iacc[slot, I_FIRST]
    legs_i[L_LAST, n_legs] = iacc[slot, I_LAST]
    legs_i[L_SAT, n_legs] = iacc[slot, I_SAT]
    lo = iacc[slot, I_HLO]
    hi = iacc[slot, I_HHI]
    need = n_pairs + (hi - lo + 1 if hi >= lo else 0)
    if need > pairs.shape[1]:
        bigger = np.empty((2, max(2 * pairs.shape[1], need + 1024)), np.int64)
        bigger[:, :n_pairs] = pairs[:, :n_pairs]
        pairs = bigger
    start = n_pairs
    for b in range(lo, hi + 1):
        c = hist[slot, b]
        if c:
            pairs[0, n_pairs] = b + HIST_BASE
            pairs[1, n_pairs] = c
            n_pairs += 1
            hist[slot, b] = 0
    legs_i[L_HIST, n_legs] = n_pairs - start
    # the slot starts a new leg
    for j in range(A_W_PREV):
        acc[slot, j] = 0.0
    iacc[slot, I_SAMPLES] = 0
    iacc[slot, I_SAT] = 0
    iacc[slot, I_HLO] = N_HIST
    iacc[slot, I_HHI] = -1
    return legs_f, legs_i, n_legs + 1, pairs, n_pairs


@numba.njit(cache=True, nogil=True, inline="always")
def _hist_bin(a):
    """The slot-histogram bin (0 … N_HIST − 1) of |T| = ``a`` >= 0: ``(bits of a) >> (52 −
    HIST_BITS)`` less HIST_BASE, clipped, computed exactly through frexp (a = m 2^e, m in
    [0.5, 1): the biased exponent is e + 1022 and the top mantissa bits floor((2m − 1) 2^b))."""
    if not a > 0.0:
        return 0
    if a == math.inf:
        return N_HIST - 1
    m, e = math.frexp(a)
    b = ((e + 1022) << HIST_BITS) + np.int64(math.floor((2.0 * m - 1.0) * (1 << HIST_BITS)))
    return min(max(b - HIST_BASE, 0), N_HIST - 1)


# The open leg of a slot, kept in locals while a segment is added (as tuples, to pass them to
# the helpers below, which numba inlines): ``sums`` (Σ|T|, ΣT², max |T|, Σ|v − v_r|, Σ|Δω|, ω of
# the last sample), the float accumulators in ``acc``'s row order; ``counts`` (has a previous
# sample, saturated samples, lowest and highest histogram bin used).


@numba.njit(cache=True, nogil=True, inline="always")
def _limits(par):
    """(v_r, v_min, v_max, ω_max, a_v, a_ω, b_v, b_ω, wheel max) of ``par`` (N_PAR,)."""
    return (
        par[st.P_V_R],
        par[st.P_V_MIN],
        par[st.P_V_MAX],
        par[st.P_W_MAX],
        par[st.P_A_V],
        par[st.P_A_W],
        par[st.P_B_V],
        par[st.P_B_W],
        par[st.P_WHEEL_MAX],
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _slot_sums(acc, slot):
    """The slot's ``sums``."""
    return (
        acc[slot, A_SUM_T],
        acc[slot, A_SUM_SQ],
        acc[slot, A_MAX_T],
        acc[slot, A_SUM_DV],
        acc[slot, A_EFFORT],
        acc[slot, A_W_PREV],
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _slot_counts(iacc, slot):
    """The slot's (leg, samples, last step, ``counts``)."""
    counts = (iacc[slot, I_HAS_PREV], iacc[slot, I_SAT], iacc[slot, I_HLO], iacc[slot, I_HHI])
    return iacc[slot, I_LEG], iacc[slot, I_SAMPLES], iacc[slot, I_LAST], counts


@numba.njit(cache=True, nogil=True, inline="always")
def _store_slot(acc, iacc, slot, sums, samples, last, counts):
    """Write the open leg's sums and counts back to the slot (what :func:`_close_leg` reads;
    not ω of the last sample, the leg index nor has-a-previous-sample)."""
    acc[slot, A_SUM_T] = sums[0]
    acc[slot, A_SUM_SQ] = sums[1]
    acc[slot, A_MAX_T] = sums[2]
    acc[slot, A_SUM_DV] = sums[3]
    acc[slot, A_EFFORT] = sums[4]
    iacc[slot, I_SAMPLES] = samples
    iacc[slot, I_SAT] = counts[1]
    iacc[slot, I_HLO] = counts[2]
    iacc[slot, I_HHI] = counts[3]
    iacc[slot, I_LAST] = last


@numba.njit(cache=True, nogil=True, inline="always")
def _add_rows(rows, j, stop, given, ideal, wpt, lim, hist, slot, sums, counts):
    """Add the rows ``order[j:stop]`` of one leg, in step order, to ``sums`` and ``counts`` and
    the slot's histogram; returns the new (sums, counts). ``rows`` is (order, x, y, v_cmd,
    ω_cmd), ``given`` (T, v, ω) given (not ideal), ``wpt`` the active waypoint (x, y, cos φ,
    sin φ) (ideal), ``lim`` from :func:`_limits`."""
    order, x, y, v_cmd, w_cmd = rows
    given_cross, given_v, given_w = given
    wx, wy, cphi, sphi = wpt
    v_r, v_min, v_max, w_max, a_v, a_w, b_v, b_w, wheel_max = lim
    sum_t, sum_sq, max_t, sum_dv, effort, w_prev = sums
    has_prev, sat, hlo, hhi = counts
    for jj in range(j, stop):
        i = order[jj]
        v_c, w_c = st.soft_limits(v_cmd[i], w_cmd[i], v_min, v_max, w_max)
        v, w, _wr, _wl, clipped = st.wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
        if ideal:
            c = cphi * (wy - y[i]) - sphi * (wx - x[i])  # eq. 9, as the kernel
        else:
            c = given_cross[i]
            v = given_v[i]
            w = given_w[i]
        if v_c != v_cmd[i] or w_c != w_cmd[i] or clipped:
            sat += 1
        a = abs(c)
        sum_t += a
        sum_sq += c * c
        max_t = max(max_t, a)
        sum_dv += abs(v - v_r)
        if has_prev:
            effort += abs(w - w_prev)
        w_prev = w
        has_prev = 1
        b = _hist_bin(a)
        hist[slot, b] += 1
        hlo = min(hlo, b)
        hhi = max(hhi, b)
    return (sum_t, sum_sq, max_t, sum_dv, effort, w_prev), (has_prev, sat, hlo, hhi)


@numba.njit(cache=True, nogil=True)
def accumulate_legs(
    order,
    seg_start,
    seg_slot,
    seg_run,
    seg_lane,
    step,
    k,
    x,
    y,
    v_cmd,
    w_cmd,
    given_cross,
    given_v,
    given_w,
    xy,
    seg_cos,
    seg_sin,
    count,
    par,
    acc,
    iacc,
    hist,
    legs_f,
    legs_i,
    pairs,
):
    """Add a block's rows (segment j: rows ``order[seg_start[j]:seg_start[j + 1]]`` of run
    ``seg_run[j]``, lane ``seg_lane[j]`` of the batch, in accumulator slot ``seg_slot[j]``,
    in step order) to the open legs; a row whose active waypoint differs from its slot's leg
    closes that leg first.

    For the ideal model (``given_cross`` empty) T, v and ω are recomputed from the pose, the
    waypoint and the commands with the kernel's stage functions (eq. 9, the soft limits, eq. 7
    and 5: the simulator's bits), from the lane's polyline ``xy[lane]``, ``seg_cos[lane]``,
    ``seg_sin[lane]``; otherwise they are ``given_*``. ``par`` (N_PAR,) gives v_r and the
    limits (the saturated samples are counted as the kernel counts them). The sums are kept in
    locals within a segment and added sample by sample, in step order (as the simulator adds
    its run sums). Returns (legs_f, legs_i, n_legs, pairs, n_pairs): the legs closed, columns
    [0, n_legs); n_legs is −1 for a row whose waypoint index ``k`` is not one of its polyline's
    (``count[lane]`` waypoints)."""
    n_legs = 0
    n_pairs = 0
    ideal = given_cross.shape[0] == 0
    lim = _limits(par)
    rows = (order, x, y, v_cmd, w_cmd)
    given = (given_cross, given_v, given_w)
    for s in range(seg_slot.shape[0]):
        slot = seg_slot[s]
        run_id = seg_run[s]
        p = seg_lane[s]
        sums = _slot_sums(acc, slot)
        leg_cur, samples, last, counts = _slot_counts(iacc, slot)
        j = seg_start[s]
        end = seg_start[s + 1]
        while j < end:
            kk = k[order[j]]
            leg = kk - 1
            if samples > 0 and leg != leg_cur:
                _store_slot(acc, iacc, slot, sums, samples, last, counts)
                legs_f, legs_i, n_legs, pairs, n_pairs = _close_leg(
                    slot, run_id, acc, iacc, hist, legs_f, legs_i, n_legs, pairs, n_pairs
                )
                sums = (0.0, 0.0, 0.0, 0.0, 0.0, sums[5])  # ω of the last sample is kept
                samples = 0
                counts = (counts[0], 0, N_HIST, -1)  # has_prev is kept
            if samples == 0:
                leg_cur = leg
                iacc[slot, I_LEG] = leg
                iacc[slot, I_FIRST] = step[order[j]]
            stop = j
            while stop < end and k[order[stop]] == kk:
                stop += 1
            wpt = (0.0, 0.0, 0.0, 0.0)
            if ideal:
                if kk < 0 or kk >= count[p]:  # not a waypoint of the run's polyline
                    return legs_f, legs_i, -1, pairs, n_pairs
                wpt = (xy[p, kk, 0], xy[p, kk, 1], seg_cos[p, kk], seg_sin[p, kk])
            sums, counts = _add_rows(
                rows, j, stop, given, ideal, wpt, lim, hist, slot, sums, counts
            )
            samples += stop - j
            last = step[order[stop - 1]]
            j = stop
        _store_slot(acc, iacc, slot, sums, samples, last, counts)
        acc[slot, A_W_PREV] = sums[5]
        iacc[slot, I_LEG] = leg_cur
        iacc[slot, I_HAS_PREV] = counts[0]
    return legs_f, legs_i, n_legs, pairs, n_pairs


@numba.njit(cache=True, nogil=True)
def close_slots(slots, runs, acc, iacc, hist, legs_f, legs_i, pairs):
    """Close the open leg of each of ``slots`` (runs that completed) and reset the slots."""
    n_legs = 0
    n_pairs = 0
    for j in range(slots.shape[0]):
        slot = slots[j]
        if iacc[slot, I_SAMPLES] > 0:
            legs_f, legs_i, n_legs, pairs, n_pairs = _close_leg(
                slot, runs[j], acc, iacc, hist, legs_f, legs_i, n_legs, pairs, n_pairs
            )
        iacc[slot, I_HAS_PREV] = 0
        acc[slot, A_W_PREV] = 0.0
    return legs_f, legs_i, n_legs, pairs, n_pairs


@numba.njit(cache=True, nogil=True)
def merge_histograms(hist_start, hist_size, leg_group, bins, counts, n_groups):
    """The legs' histograms merged per group: (dense, lo), ``dense`` (n_groups, width) float64
    counts of the bins lo … lo + width − 1 of the legs whose ``leg_group`` is ≥ 0 (leg i's
    pairs: ``bins``/``counts`` [hist_start[i], hist_start[i] + hist_size[i]))."""
    lo = np.int64(1) << 40
    hi = np.int64(-1)
    for i in range(leg_group.shape[0]):
        if leg_group[i] < 0:
            continue
        for j in range(hist_start[i], hist_start[i] + hist_size[i]):
            b = np.int64(bins[j])
            lo = min(lo, b)
            hi = max(hi, b)
    if hi < lo:
        return np.zeros((n_groups, 1)), np.int64(0)
    dense = np.zeros((n_groups, hi - lo + 1))
    for i in range(leg_group.shape[0]):
        g = leg_group[i]
        if g < 0:
            continue
        for j in range(hist_start[i], hist_start[i] + hist_size[i]):
            dense[g, np.int64(bins[j]) - lo] += counts[j]
    return dense, lo


def hist_bins(cross: np.ndarray) -> np.ndarray:
    """(R,) int64 slot-histogram bin (0 … N_HIST − 1) of each |T| of ``cross`` (mm)."""
    bits = np.abs(cross).view(np.uint64) >> _SHIFT
    return np.clip(bits.astype(np.int64) - HIST_BASE, 0, N_HIST - 1)


def hist_value(bins: np.ndarray) -> np.ndarray:
    """The value a logged histogram bin (``LegSummaries.hist_bin``) stands for: the middle (in
    bit patterns, about the geometric middle) of the |T| it holds, mm; within
    2^-(HIST_BITS + 1) of each of them, relatively."""
    bits = (bins.astype(np.uint64) << _SHIFT) | (np.uint64(1) << (_SHIFT - np.uint64(1)))
    return bits.view(np.float64)
