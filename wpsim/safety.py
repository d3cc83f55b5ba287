"""The safety metrics per leg and per turn, from a run's samples (for the legs channel).

The definitions are those of :mod:`wpsim.kernel.safety` (which computes the per-run metrics in
the step kernel); this module applies the same compiled functions to a run's trace rows, in
step order, and splits the sums by leg and by turn:

- leg k (the samples whose active waypoint is k + 1, as in :class:`wpsim.logs.Legs`):
  ``max_path_deviation`` (max d over the leg's samples, mm), ``sum_path_deviation`` (Σ d_{i−1}
  over the steps i − 1 → i that end in the leg, mm), ``samples_outside_corridor`` (those steps
  that started outside the corridor) and ``distance_outside_corridor`` (their length, mm). A
  step is counted in the leg of the sample it ends at, so the legs' sums add up to the run's.
- the turn at waypoint k ≥ 1 (stored with leg k): ``corner_cut`` and ``overshoot`` (mm) over
  the samples in the turn's neighbourhood, whatever their active waypoint; NaN for leg 0.

The per-run maximum over a run's legs of ``max_path_deviation``, ``corner_cut`` and
``overshoot`` equals the run's metric bit for bit; the legs' sums equal the run's up to the
order of the additions (~1e-15 relative). A turn whose neighbourhood the robot entered but whose
leg it never reached (it timed out first, or passed waypoint k + 1 within the step it passed
k) has no leg row: its values count in the run's metrics only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wpsim.kernel.safety import nearest, turn_of

#: Per-slot search state (rows of ``state``): bound, reference point, previous sample.
S_BOUND, S_XREF, S_YREF, S_D_PREV, S_OUT_PREV, S_X_PREV, S_Y_PREV = range(7)
N_STATE = 7
#: Per-leg sums (rows of ``legs``, (slots, N_LEG, M)) and per-turn maxima (``turns``).
G_MAX_D, G_SUM_D, G_OUT_N, G_OUT_D = range(4)
N_LEG = 4
T_CUT, T_OVER = range(2)
N_TURN = 2
#: The legs channel's extra columns, in order: four per leg, then the turn's two.
LEG_COLUMNS: tuple[str, ...] = (
    "max_path_deviation",
    "sum_path_deviation",
    "samples_outside_corridor",
    "distance_outside_corridor",
    "corner_cut",
    "overshoot",
)


@numba.njit(cache=True, nogil=True)
def accumulate(
    order,
    seg_start,
    seg_slot,
    seg_lane,
    step,
    k,
    x,
    y,
    xy,
    seg_cos,
    seg_sin,
    count,
    corridor,
    state,
    near,
    legs,
    turns,
):
    """Add a block's rows (segment j: rows ``order[seg_start[j]:seg_start[j + 1]]`` of lane
    ``seg_lane[j]`` of the batch, in slot ``seg_slot[j]``, in step order) to the slots' sums;
    ``k`` is each row's active waypoint, (x, y) its true position (mm). A row whose ``k`` is
    not one of its polyline's waypoints 1 … M − 1 (only in hand-made logs) is left out."""
    for s in range(seg_slot.shape[0]):
        slot = seg_slot[s]
        p = seg_lane[s]
        last = count[p] - 1
        for jj in range(seg_start[s], seg_start[s + 1]):
            i = order[jj]
            leg = k[i] - 1
            if leg < 0 or leg >= last:  # not a waypoint of the polyline (a hand-made log)
                continue
            xi = x[i]
            yi = y[i]
            d, j, side, along, length, nr, bound, xr, yr = nearest(
                xy,
                seg_cos,
                seg_sin,
                p,
                last,
                xi,
                yi,
                near[slot],
                state[slot, S_BOUND],
                state[slot, S_XREF],
                state[slot, S_YREF],
            )
            near[slot] = nr
            state[slot, S_BOUND] = bound
            state[slot, S_XREF] = xr
            state[slot, S_YREF] = yr
            legs[slot, G_MAX_D, leg] = max(legs[slot, G_MAX_D, leg], d)
            if step[i] > 0:
                legs[slot, G_SUM_D, leg] += state[slot, S_D_PREV]
                if state[slot, S_OUT_PREV] != 0.0:
                    mx = xi - state[slot, S_X_PREV]
                    my = yi - state[slot, S_Y_PREV]
                    legs[slot, G_OUT_N, leg] += 1.0
                    legs[slot, G_OUT_D, leg] += math.sqrt(mx * mx + my * my)
            state[slot, S_D_PREV] = d
            state[slot, S_OUT_PREV] = 1.0 if d > corridor else 0.0
            state[slot, S_X_PREV] = xi
            state[slot, S_Y_PREV] = yi
            if d > 0.0:
                w, where = turn_of(seg_cos, seg_sin, p, last, j, side, along, length)
                if where > 0:
                    turns[slot, T_CUT, w] = max(turns[slot, T_CUT, w], d)
                elif where < 0:
                    turns[slot, T_OVER, w] = max(turns[slot, T_OVER, w], d)


class LegSafety:
    """The per-leg and per-turn safety sums of the runs in flight, one slot per run (the slots
    of :class:`wpsim.legs.LegStatistics`), for polylines of at most ``m`` waypoints."""

    def __init__(self, m: int, corridor: float) -> None:
        self.m = int(m)
        self.corridor = float(corridor)
        self._alloc(0)

    def _alloc(self, n: int) -> None:
        self.state = np.zeros((n, N_STATE))
        self.near = np.ones(n, np.int64)
        self.legs = np.zeros((n, N_LEG, self.m))
        self.turns = np.zeros((n, N_TURN, self.m))
        self.reset(np.arange(n))

    def ensure(self, n: int) -> None:
        """Room for slots [0, n)."""
        old = self.state.shape[0]
        if n <= old:
            return
        state, near, legs, turns = self.state, self.near, self.legs, self.turns
        self._alloc(max(n, 2 * old))
        self.state[:old], self.near[:old] = state, near
        self.legs[:old], self.turns[:old] = legs, turns

    def reset(self, slots: np.ndarray) -> None:
        """Slots that start a new run."""
        self.state[slots] = 0.0
        self.state[slots, S_BOUND] = -1.0
        self.near[slots] = 1
        self.legs[slots] = 0.0
        self.turns[slots] = 0.0

    def add(
        self,
        order: np.ndarray,
        seg_start: np.ndarray,
        slots: np.ndarray,
        seg_lane: np.ndarray,
        step: np.ndarray,
        k: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        polylines: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    ) -> None:
        """Add one hand-over's rows (grouped as :func:`wpsim.logs.codec.group_by_key` does)."""
        xy, seg_cos, seg_sin, count = polylines
        accumulate(
            order,
            seg_start,
            np.ascontiguousarray(slots, dtype=np.int64),
            np.ascontiguousarray(seg_lane, dtype=np.int64),
            np.ascontiguousarray(step, dtype=np.int64),
            np.ascontiguousarray(k, dtype=np.int64),
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(y, dtype=np.float64),
            xy,
            seg_cos,
            seg_sin,
            count,
            self.corridor,
            self.state,
            self.near,
            self.legs,
            self.turns,
        )

    def take(self, slots: np.ndarray) -> np.ndarray:
        """(len(slots), 6, m) the :data:`LEG_COLUMNS` of each slot's run by leg index (a copy;
        the turn columns NaN for leg 0), and the slots reset."""
        out = np.concatenate([self.legs[slots], self.turns[slots]], axis=1)
        out[:, N_LEG:, 0] = np.nan
        self.reset(slots)
        return out
