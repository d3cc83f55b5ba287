"""Per-leg statistics of the runs in flight, from their trace rows: what the legs channel holds.

A leg is a run's stretch of samples with one active waypoint (the trace's ``waypoint`` column
k + 1: leg k; leg 0 is the first leg, leg k ≥ 1 the turn at waypoint k, as
:mod:`wpsim.analysis` counts turns). Per leg (columns of ``wpsim.LegSummaries``, see
:class:`wpsim.logs.Legs`): ``samples``, ``first_step``/``last_step``, Σ|T| and ΣT² (mm, mm², T
of eq. 9), max |T| (mm), Σ|v − v_r| (mm/s, eq. 13), the angular effort Σ|ω_i − ω_{i−1}| (rad/s,
the difference to the sample before, across leg boundaries), the saturated samples (soft
limits or the wheel limit active), and a histogram of |T| (relative bin width 2^-:data:`HIST_BITS`,
for pooled quantiles: :func:`hist_value`); and the safety columns of :mod:`wpsim.safety`.

:class:`LegStatistics` accumulates one slot per run in flight, with compiled kernels that add a
hand-over's rows in step order, sample by sample, as the simulator adds its run sums (the
ideal model's T, v and ω are recomputed from the pose and the commands with the kernel's stage
functions, :mod:`wpsim.kernel.stages`: the simulator's bits); :class:`ClosedLegs` holds the
closed legs until their run completes. :class:`wpsim.logs.SweepLog` runs them on its thread
and writes what they return.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numba
import numpy as np

from wpsim.kernel import stages as st

#: Bits of mantissa kept by the |T| histograms of the leg statistics (relative bin width
#: 2^-HIST_BITS; see :func:`hist_value`); the bins are the kernel's
#: (:func:`wpsim.kernel.stages.hist_bin`).
HIST_BITS = st.HIST_BITS
_SHIFT = np.uint64(52 - HIST_BITS)


# --------------------------------------------------------------------------- kernels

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
#: Histogram bins kept per slot (:data:`wpsim.kernel.stages.N_HIST`).
HIST_BASE = st.HIST_BASE
N_HIST = st.N_HIST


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


_hist_bin = st.hist_bin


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


#: 64-bit words of a bitmap of the histogram bins.
N_WORDS = -(-N_HIST // 64)


#: De Bruijn's sequence B(2, 6) and its table: the top 6 bits of 2^i · _DEBRUIJN (mod 2^64) are
#: different for every i < 64, so they index i (:func:`_lowest_bit`).
_DEBRUIJN = 0x03F79D71B4CB0A89
_BIT_OF = np.zeros(64, np.int64)
_BIT_OF[[(((1 << i) * _DEBRUIJN) % (1 << 64)) >> 58 for i in range(64)]] = np.arange(64)


@numba.njit(inline="always")
def _lowest_bit(word):
    """The index of the lowest set bit of a non-zero uint64: its lowest bit alone (``word &
    −word``) times :data:`_DEBRUIJN`, the top 6 bits looked up. Integer arithmetic: measured
    on a sweep's 16 M |T| bins, :func:`leg_histograms` took 2.4 ns a sample with it against
    6.6 with the former ``log2`` of the bit as a float64 (a libm call for each of ~0.46 bins
    per sample)."""
    return _BIT_OF[((word & (~word + np.uint64(1))) * np.uint64(_DEBRUIJN)) >> np.uint64(58)]


@numba.njit(cache=True, nogil=True)
def _histograms(bins, run_counts, n_legs, samples, scratch, used, out_bins, out_counts):
    """The |T| histograms of legs from their runs' bins (see :func:`leg_histograms`); a (0,)
    sizes array when a run's legs do not hold as many samples as it has bins. Each leg is
    counted in the dense ``scratch`` (N_HIST int32, 48 KiB: it stays in the L2 cache; zero on
    entry and exit) and read back in bin order through ``used``, a bitmap of the bins it
    touched (one word per 64 bins)."""
    sizes = np.empty(samples.shape[0], np.int64)
    one = np.uint64(1)
    leg = 0
    pos = 0
    p = 0
    for j in range(run_counts.shape[0]):
        want = 0
        for g in range(n_legs[j]):
            want += samples[leg + g]
        if want != run_counts[j]:
            return np.empty(0, np.int64), out_bins[:0], out_counts[:0]
        for _g in range(n_legs[j]):
            lo = N_HIST
            hi = -1
            for q in range(pos, pos + samples[leg]):
                b = np.int64(bins[q])
                scratch[b] += 1
                used[b >> 6] |= one << np.uint64(b & 63)
                lo = min(lo, b)
                hi = max(hi, b)
            pos += samples[leg]
            start = p
            if hi >= lo:
                for w in range(lo >> 6, (hi >> 6) + 1):
                    word = used[w]
                    while word:
                        b = (w << 6) + _lowest_bit(word)
                        out_bins[p] = b + HIST_BASE
                        out_counts[p] = scratch[b]
                        p += 1
                        scratch[b] = 0
                        word &= word - one
                    used[w] = np.uint64(0)
            sizes[leg] = p - start
            leg += 1
    return sizes, out_bins[:p], out_counts[:p]


def leg_histograms(
    bins: np.ndarray, run_counts: np.ndarray, n_legs: np.ndarray, samples: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The |T| histograms of the legs of R runs from every sample's bin
    (:func:`wpsim.kernel.stages.hist_bin`, as :class:`wpsim.sim.LegHandover` hands them over):
    ``bins`` the runs' bins one run after the other, each in step order (run j has
    ``run_counts[j]`` of them), cut into run j's ``n_legs[j]`` legs of ``samples`` (flat, run by
    run, leg by leg) samples each. Returns
    (each leg's pair count (L,), the pairs' bins (with HIST_BASE), their counts): the pairs,
    in the order, that :class:`LegStatistics` gives; the last two are views of this thread's
    scratch arrays, valid until its next call.

    Raises:
        ValueError: a run's legs do not hold as many samples as it has bins.
    """
    samples = np.ascontiguousarray(samples, dtype=np.int64)
    bins = np.ascontiguousarray(bins, dtype=np.uint16)
    buffers = _buffers(bins.shape[0])
    sizes, out_bins, out_counts = _histograms(
        bins,
        np.ascontiguousarray(run_counts, dtype=np.int64),
        np.ascontiguousarray(n_legs, dtype=np.int64),
        samples,
        *buffers,
    )
    if sizes.shape[0] != np.asarray(samples).shape[0]:
        raise ValueError("the legs' samples do not add up to the samples of their runs")
    return sizes, out_bins, out_counts


_SCRATCH = threading.local()


def _buffers(total: int) -> tuple[np.ndarray, ...]:
    """This thread's scratch arrays of :func:`_histograms` (the dense histogram, its bitmap,
    room for ``total`` pairs), grown as needed, by half again, and kept. Fresh arrays cost a
    page fault per 4 KiB: grown to each new largest hand-over, they took ~10 ms of CPU a time
    (13-24 ns a sample against 3.1-3.5 for the other calls, in a 4 000-run sweep)."""
    held = getattr(_SCRATCH, "buffers", None)
    if held is None or held[2].shape[0] < total:
        n = max(total + total // 2, 0 if held is None else held[2].shape[0])
        held = (
            np.zeros(N_HIST, np.int32),
            np.zeros(N_WORDS, np.uint64),
            np.empty(n, np.int64),
            np.empty(n, np.int64),
        )
        _SCRATCH.buffers = held
    return held


def leg_columns(
    run_ids: np.ndarray, legs: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The LegSummaries columns of runs ``run_ids`` (R,) from their per-leg sums ``legs``
    ((R, M, N_LEG), :func:`wpsim.sim.simulate`'s ``legs``): every leg with samples, by run in
    the order given and by leg within each. Returns (the :data:`wpsim.logs.schemas.LEG_FIELDS`
    columns, the safety columns :data:`wpsim.safety.LEG_COLUMNS`; the turn columns NaN for
    leg 0)."""
    from wpsim.safety import LEG_COLUMNS

    r, g = np.nonzero(legs[:, :, st.LG_SAMPLES] > 0)
    sel = legs[r, g]
    cols = {
        "run": np.asarray(run_ids)[r],
        "leg": g,
        "samples": sel[:, st.LG_SAMPLES],
        "first_step": sel[:, st.LG_FIRST],
        "last_step": sel[:, st.LG_LAST],
        "sum_abs_cross_track": sel[:, st.LG_ABS_T],
        "sum_sq_cross_track": sel[:, st.LG_SQ_T],
        "max_abs_cross_track": sel[:, st.LG_MAX_T],
        "sum_abs_velocity_error": sel[:, st.LG_ABS_DV],
        "angular_effort": sel[:, st.LG_EFFORT],
        "saturated": sel[:, st.LG_SAT],
    }
    cut = np.where(g == 0, np.nan, sel[:, st.LG_CUT])
    over = np.where(g == 0, np.nan, sel[:, st.LG_OVER])
    values = (
        sel[:, st.LG_MAX_D],
        sel[:, st.LG_SUM_D],
        sel[:, st.LG_OUT_N],
        sel[:, st.LG_OUT_D],
        cut,
        over,
    )
    return cols, dict(zip(LEG_COLUMNS, values, strict=True))


def hist_value(bins: np.ndarray) -> np.ndarray:
    """The value a logged histogram bin (``LegSummaries.hist_bin``) stands for: the middle (in
    bit patterns, about the geometric middle) of the |T| it holds, mm; within
    2^-(HIST_BITS + 1) of each of them, relatively."""
    bits = (bins.astype(np.uint64) << _SHIFT) | (np.uint64(1) << (_SHIFT - np.uint64(1)))
    return bits.view(np.float64)


# --------------------------------------------------------------------------- runs in flight


class LegStatistics:
    """The per-leg statistics of a batch's runs in flight, one accumulator slot per run.

    Args:
        waypoints: each run's waypoints (M_i, 2) mm, in lane order.
        par: the kernel's parameter array (:func:`wpsim.kernel.engine.parameters`) of the
            batch's robot, time step and tolerance.
        ideal: the runs are of the ideal model (T, v and ω recomputed from the rows; else the
            rows give them).
        corridor: the safety metrics' corridor half-width, mm.
    """

    def __init__(
        self, waypoints: Sequence[np.ndarray], par: np.ndarray, *, ideal: bool, corridor: float
    ) -> None:
        from wpsim.paths import PathBatch, Polyline
        from wpsim.safety import LegSafety

        self.par = par
        self.ideal = ideal
        batch = PathBatch.from_polylines([Polyline(np.asarray(w)) for w in waypoints])
        self.xy, self.seg_cos, self.seg_sin = batch.xy, batch.seg_cos, batch.seg_sin
        self.count = batch.count
        # the safety metrics per leg and turn (wpsim.safety), on the rows' true pose
        self.safety = LegSafety(batch.xy.shape[1], float(corridor))
        self.polylines = tuple(
            np.ascontiguousarray(a, dtype=t)
            for a, t in (
                (batch.xy, np.float64),
                (batch.seg_cos, np.float64),
                (batch.seg_sin, np.float64),
                (batch.count, np.int64),
            )
        )
        n_runs = len(waypoints)
        self.slot_of = np.full(n_runs, -1, np.int64)
        self.free: list[int] = []
        self._alloc(256)

    def _alloc(self, n: int) -> None:
        old = getattr(self, "acc", None)
        acc = np.zeros((n, N_ACC))
        iacc = np.zeros((n, N_IACC), np.int64)
        iacc[:, I_HLO] = N_HIST
        iacc[:, I_HHI] = -1
        hist = np.zeros((n, N_HIST), np.int32)
        if old is not None:
            m = old.shape[0]
            acc[:m], iacc[:m], hist[:m] = self.acc, self.iacc, self.hist
            self.free += list(range(n - 1, m - 1, -1))
        else:
            self.free = list(range(n - 1, -1, -1))
        self.acc, self.iacc, self.hist = acc, iacc, hist

    def slots(self, lanes: np.ndarray) -> np.ndarray:
        """The slot of each of ``lanes`` (runs of the batch), allocated on first sight."""
        out = self.slot_of[lanes]
        for j in np.flatnonzero(out < 0):
            if not self.free:
                self._alloc(2 * self.acc.shape[0])
            s = self.free.pop()
            self.slot_of[lanes[j]] = s
            out[j] = s
        return out

    def add(
        self,
        order: np.ndarray,
        seg_lane: np.ndarray,
        seg_start: np.ndarray,
        seg_run: np.ndarray,
        step: np.ndarray,
        fields: dict[str, np.ndarray],
    ) -> tuple:
        """Add one hand-over's rows of lanes ``seg_lane`` (runs ``seg_run``), grouped by lane
        (:func:`wpsim.logs.codec.group_by_key`: segment j the rows ``order[seg_start[j]:
        seg_start[j + 1]]``), each in step order; ``fields`` the rows' trace columns (x, y,
        v_cmd, omega_cmd, waypoint; cross_track, v, omega unless ideal). Returns the legs they
        closed (for :meth:`ClosedLegs.add`)."""
        k = np.ascontiguousarray(fields["waypoint"], dtype=np.int64)
        slots = self.slots(seg_lane)
        empty = np.empty(0)
        given = (
            (empty, empty, empty)
            if self.ideal
            else (fields["cross_track"], fields["v"], fields["omega"])
        )
        out = accumulate_legs(
            order,
            seg_start,
            slots,
            seg_run,
            seg_lane,
            step,
            k,
            fields["x"],
            fields["y"],
            fields["v_cmd"],
            fields["omega_cmd"],
            *given,
            self.xy,
            self.seg_cos,
            self.seg_sin,
            self.count,
            self.par,
            self.acc,
            self.iacc,
            self.hist,
            *self._empty(),
        )
        if out[2] < 0:
            raise ValueError("trace rows with an active waypoint index past their polyline")
        self.safety.ensure(self.acc.shape[0])
        self.safety.add(
            order, seg_start, slots, seg_lane, step, k, fields["x"], fields["y"], self.polylines
        )
        return out

    def close(self, lanes: np.ndarray, run_ids: np.ndarray) -> tuple[tuple, dict[int, np.ndarray]]:
        """Close the open legs of ``lanes`` (completed runs) and free their slots; returns the
        closed legs and each run's safety columns by leg ((6, M), :meth:`LegSafety.take`)."""
        have = self.slot_of[lanes] >= 0
        slots = self.slot_of[lanes[have]]
        out = close_slots(slots, run_ids[have], self.acc, self.iacc, self.hist, *self._empty())
        self.safety.ensure(self.acc.shape[0])
        safety = dict(zip(run_ids[have].tolist(), self.safety.take(slots), strict=True))
        self.free += slots.tolist()
        self.slot_of[lanes[have]] = -1
        return out, safety

    @staticmethod
    def _empty() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.empty((N_LEG_F, 64)),
            np.empty((N_LEG_I, 64), np.int64),
            np.empty((2, 4096), np.int64),
        )


class ClosedLegs:
    """Legs that have ended, held by run id until their run completes (a run's legs are
    logged together, just before its metrics)."""

    def __init__(self) -> None:
        self._by_run: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def add(self, result: tuple) -> None:
        legs_f, legs_i, n, pairs, _n_pairs = result
        if not n:
            return
        sizes = legs_i[L_HIST, :n]
        ends = np.cumsum(sizes)
        for j, run in enumerate(legs_i[L_RUN, :n].tolist()):
            self._by_run.setdefault(run, []).append(
                (
                    legs_f[:, j].copy(),
                    legs_i[:, j].copy(),
                    pairs[:, ends[j] - sizes[j] : ends[j]].copy(),
                )
            )

    def take(
        self, run_ids: np.ndarray, safety: dict[int, np.ndarray] | None = None
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict | None] | None:
        """The legs of ``run_ids`` (removed from the store), None if they have none: (columns
        of ``wpsim.LegSummaries`` (L,), each leg's number of histogram pairs (L,), the pairs'
        bins and counts, the safety columns (:data:`wpsim.safety.LEG_COLUMNS`, (L,) each) of
        each run's legs in ``safety``, or None), the arguments of
        :func:`wpsim.logs.schemas.encode_legs`."""
        from wpsim.safety import LEG_COLUMNS

        parts = [leg for r in run_ids.tolist() for leg in self._by_run.pop(r, ())]
        if not parts:
            return None
        legs_f = np.stack([p[0] for p in parts], axis=1)
        legs_i = np.stack([p[1] for p in parts], axis=1)
        pairs = np.concatenate([p[2] for p in parts], axis=1)
        cols = {
            "run": legs_i[L_RUN],
            "leg": legs_i[L_LEG],
            "samples": legs_i[L_SAMPLES],
            "first_step": legs_i[L_FIRST],
            "last_step": legs_i[L_LAST],
            "sum_abs_cross_track": legs_f[L_SUM_T],
            "sum_sq_cross_track": legs_f[L_SUM_SQ],
            "max_abs_cross_track": legs_f[L_MAX_T],
            "sum_abs_velocity_error": legs_f[L_SUM_DV],
            "angular_effort": legs_f[L_EFFORT],
            "saturated": legs_i[L_SAT],
        }
        extra = None
        if safety:
            runs, legs = legs_i[L_RUN], legs_i[L_LEG]
            nan = np.full(len(LEG_COLUMNS), np.nan)

            def column(r: int, g: int) -> np.ndarray:
                got = safety.get(r)
                return got[:, g] if got is not None and 0 <= g < got.shape[1] else nan

            table = np.stack(
                [column(int(r), int(g)) for r, g in zip(runs, legs, strict=True)], axis=1
            )
            extra = {name: table[c] for c, name in enumerate(LEG_COLUMNS)}
        return cols, legs_i[L_HIST], pairs[0], pairs[1], extra
