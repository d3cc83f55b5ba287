"""Compiled codecs of the log: trace columns and the derived trace columns.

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

import numba
import numpy as np

from wpsim.kernel import stages as st
from wpsim.logs import protobuf as pb

U8 = np.uint8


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


@numba.njit(cache=True, nogil=True)
def row_ticks(run, step, start_tick, latest):
    """The kernel tick of each of a hand-over's rows (run ``run[i]``, a lane of the batch, at
    step ``step[i]``; in the kernel's order), as :class:`wpsim.logs.writer.BatchSink` derives
    it: a run seen before is at its start tick plus its step; a run's first row is placed at
    the latest tick of the rows before it in this hand-over of runs seen before (``latest``,
    the latest tick of every earlier hand-over, if later), which sets its start tick
    (``start_tick``, −1 for a run not seen yet; updated). Returns (ticks, the latest tick now)."""
    n = run.shape[0]
    ticks = np.empty(n, np.int64)
    fresh = np.zeros(start_tick.shape[0], np.bool_)
    known = latest
    top = latest
    for i in range(n):
        r = run[i]
        s = start_tick[r]
        if s < 0:  # the run's first row: a new run
            s = known - step[i]
            start_tick[r] = s
            fresh[r] = True
            t = s + step[i]
        else:
            t = s + step[i]
            if not fresh[r]:
                known = max(known, t)
        ticks[i] = t
        top = max(top, t)
    return ticks, top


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


# --------------------------------------------------------------------------- histograms

#: Bytes of the longest varint of a uint32.
VARINT_MAX = 5


@numba.njit(cache=True, nogil=True)
def encode_hist(sizes, bins, counts, out):
    """The |T| histograms of legs as two runs of protobuf varints into ``out`` (uint8, room for
    :data:`VARINT_MAX` per value): first the bins, each leg's first one as it is and each later
    one as its difference to the one before (mod 2^32; the bins ascend within a leg, so most take
    one byte), then the counts. Leg i has ``sizes[i]`` of the (bins, counts) pairs, int64 in
    [0, 2^32). Returns (the bins' bytes, the counts' bytes).

    Measured on the random sharp-turn sweep (2 159 pairs a run): 17.7 kB a run of legs messages
    as fixed32, 4.8 kB as these varints, and zstd's time on them 23.5 → 8.7 µs a run."""
    p = 0
    i = 0
    for g in range(sizes.shape[0]):
        prev = np.uint32(0)
        for _ in range(sizes[g]):
            v = np.uint32(bins[i])
            d = np.uint32(v - prev)
            prev = v
            i += 1
            p = pb.put_varint(out, p, d)
    n_bins = p
    for j in range(counts.shape[0]):
        p = pb.put_varint(out, p, np.uint32(counts[j]))
    return n_bins, p - n_bins


@numba.njit(cache=True, nogil=True)
def decode_varints(data, start, end, out):
    """The packed varints ``data[start:end]`` (uint8) into ``out`` (uint32). Returns how many
    there were, or −1 when they do not decode as uint32 varints (one runs past ``end``, is longer
    than :data:`VARINT_MAX` bytes or over 2^32 − 1), −2 when there are more than ``out`` holds."""
    n = 0
    p = start
    while p < end:
        v = np.uint64(0)
        shift = np.uint64(0)
        while True:
            if p >= end or shift >= np.uint64(7 * VARINT_MAX):
                return -1
            b = np.uint64(data[p])
            p += 1
            v |= (b & np.uint64(0x7F)) << shift
            shift += np.uint64(7)
            if b < np.uint64(0x80):
                break
        if v > np.uint64(0xFFFFFFFF):
            return -1
        if n == out.shape[0]:
            return -2
        out[n] = np.uint32(v)
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def undo_steps(sizes, values):
    """Inverse of :func:`encode_hist`'s differences, in place: ``values`` (uint32), leg i's
    ``sizes[i]`` after those of the legs before it, each summed from the leg's first (mod 2^32)."""
    i = 0
    for g in range(sizes.shape[0]):
        prev = np.uint32(0)
        for _ in range(sizes[g]):
            prev = np.uint32(prev + values[i])
            values[i] = prev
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
