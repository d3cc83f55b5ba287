"""Safety metrics: how far the robot strays from the path *as a set*, computed on the true pose.

Definitions (one run of n posture updates, samples i = 0 … n at the poses p_i; lengths mm,
times s; ``docs/safety.md`` has the same with figures of merit and costs):

- **Deviation** d_i: the distance from p_i to the nearest point of the whole polyline (every
  segment, not only the active one; the segments are closed, so past an end of the path it is
  the distance to that end). ``max_path_deviation`` = max_{i=0..n} d_i;
  ``mean_path_deviation`` = Σ_{i=0}^{n−1} d_i / n, the time average of d over the run with d
  held over each step (left Riemann sum; d_0 when n = 0). Always d_i ≥ 0, d_i ≤ the distance to
  the active segment, and d_i ≤ |T_i| is *not* implied (T, eq. 9, is to the segment's line).
- **Corridor** of half-width w (mm, ``SimSettings.corridor``, default
  :data:`DEFAULT_CORRIDOR`): the set of points within w of the path. Sample i is outside when
  d_i > w. ``time_outside_corridor`` = dt · #{i < n : d_i > w} (s; step i's interval
  [t_i, t_{i+1}) counts when it starts outside, so it is at most the run time n·dt);
  ``distance_outside_corridor`` = Σ_{i<n, d_i > w} |p_{i+1} − p_i| (mm, the same steps).
- **Turns.** Interior waypoint j (1 ≤ j ≤ M − 2) turns left (σ_j = +1) or right (σ_j = −1) by
  the sign of u_j × u_{j+1} (u_j the unit direction of segment j, from waypoint j − 1 to j;
  a turn of exactly 0 counts as a left turn). Its **neighbourhood** is the set of points whose
  nearest point of the polyline lies on the second half of segment j or the first half of
  segment j + 1 (so the two adjacent legs' halves next to the corner; every point of the plane
  belongs to at most one turn; the first half of the first segment and the last half of the
  last belong to none). A sample in turn j's neighbourhood is on the **inside** of the turn
  (the side toward which the path turns) when its nearest point is interior to its segment
  and σ_j · (u × (p − a)) > 0 (u, a: that segment's direction and start); it is on the
  **outside** when σ_j · (u × (p − a)) < 0 or when its nearest point is the corner itself (the
  points nearest a corner lie in its outer wedge). The **corner cut** of turn j is the largest
  d_i over its inside samples, its **overshoot** the largest d_i over its outside samples (mm,
  0 when there are none). ``max_corner_cut`` / ``max_overshoot`` are the largest over the
  run's turns (NaN for a path without interior waypoints).

The nearest-point search (:func:`nearest`) costs O(segments) per sample in principle; it keeps
a window of three segments around the last nearest one and a lower bound B on the distance to
every other segment, valid at a reference point p_r (the last full scan). By the triangle
inequality the other segments are at least B − |p − p_r| away from p, so when the window's
nearest distance is below that (less a margin of :data:`MARGIN` mm for rounding) it is the
nearest of all segments, exactly (the same floating-point value a scan of every segment gives);
otherwise a full scan starts a new window. Measured in ``bench/bench_safety.py``.
"""

from __future__ import annotations

import math

import numba

from wpsim.kernel.stages import (
    LAST,
    PROW,
    SF_BOUND,
    SF_CUT,
    SF_D_PREV,
    SF_MAX_D,
    SF_NEAR,
    SF_OUT_D,
    SF_OUT_N,
    SF_OUT_PREV,
    SF_OVER,
    SF_SUM_D,
    SF_X_PREV,
    SF_XREF,
    SF_Y_PREV,
    SF_YREF,
    STEP,
    X,
    Y,
)

#: Default corridor half-width, mm.
DEFAULT_CORRIDOR = 20.0
#: Slack of the window test, mm: covers the rounding of the distances (relative 1e-15 of
#: coordinates up to 1e8 mm), so the window is trusted only when it is the nearest for sure.
MARGIN = 1e-6


@numba.njit(inline="always")
def segment_distance2(xy, seg_cos, seg_sin, p, j, x, y):
    """Squared distance from (x, y) to segment j of polyline row p (waypoint j − 1 to j), with
    the side u × (p − a) (> 0 left of the segment, mm), the position of the foot along it
    (u · (p − a), mm) and its length (mm). Branch-free: the foot clamped to the segment (the
    clamps are min and max instructions; measured cheaper than branches in the fused kernel)."""
    ax = xy[p, j - 1, 0]
    ay = xy[p, j - 1, 1]
    c = seg_cos[p, j]
    s = seg_sin[p, j]
    ex = x - ax
    ey = y - ay
    along = c * ex + s * ey
    length = c * (xy[p, j, 0] - ax) + s * (xy[p, j, 1] - ay)
    side = c * ey - s * ex
    t = min(max(along, 0.0), length)
    fx = ex - t * c
    fy = ey - t * s
    return fx * fx + fy * fy, side, along, length


@numba.njit(inline="always")
def _window_min(xy, seg_cos, seg_sin, p, lo, hi, x, y):
    best = math.inf
    bj = lo
    b_side = 0.0
    b_along = 0.0
    b_len = 0.0
    for j in range(lo, hi + 1):
        d2, side, along, length = segment_distance2(xy, seg_cos, seg_sin, p, j, x, y)
        if d2 < best:
            best = d2
            bj = j
            b_side = side
            b_along = along
            b_len = length
    return best, bj, b_side, b_along, b_len


@numba.njit(inline="always")
def nearest(xy, seg_cos, seg_sin, p, last, x, y, near, bound, xr, yr):
    """The nearest segment of the whole polyline (segments 1 … last of row p) to (x, y).

    ``near``, ``bound``, ``xr``, ``yr``: the search state (window centre, lower bound on the
    distance from (xr, yr) to the segments outside the window; bound < 0: none yet). Returns
    (d, j, side, along, length, near, bound, xr, yr): the distance (mm), the nearest segment
    (the first of equals), :func:`segment_distance2`'s side, foot and length for it, and the
    new state."""
    lo = max(near - 1, 1)
    hi = min(near + 1, last)
    best, bj, side, along, length = _window_min(xy, seg_cos, seg_sin, p, lo, hi, x, y)
    d = math.sqrt(best)
    # the window holds the nearest segment if |p − p_r| ≤ bound − d − MARGIN (squared: no sqrt)
    slack = bound - d - MARGIN
    mx = x - xr
    my = y - yr
    if slack >= 0.0 and mx * mx + my * my <= slack * slack:
        return d, bj, side, along, length, near, bound, xr, yr
    return _full_scan(xy, seg_cos, seg_sin, p, last, x, y)


@numba.njit(nogil=True, _nrt=False)
def _full_scan(xy, seg_cos, seg_sin, p, last, x, y):
    """:func:`nearest` by a scan of every segment: the nearest one, then the bound on the others
    and a new window around it. Not inlined: the window holds the nearest segment at most
    steps, and a function of its own is not copied into every kernel that inlines
    :func:`nearest` (numba's inlining copies the code it inlines, the larger part of a
    kernel's compile time)."""
    best, bj, side, along, length = _window_min(xy, seg_cos, seg_sin, p, 1, last, x, y)
    near = bj
    lo = max(near - 1, 1)
    hi = min(near + 1, last)
    other = math.inf
    for j in range(1, last + 1):
        if j < lo or j > hi:
            d2, _s, _a, _l = segment_distance2(xy, seg_cos, seg_sin, p, j, x, y)
            other = min(other, d2)
    return math.sqrt(best), bj, side, along, length, near, math.sqrt(other), x, y


@numba.njit(inline="always")
def turn_of(seg_cos, seg_sin, p, last, j, side, along, length):
    """The turn whose neighbourhood holds a sample nearest to segment j (foot ``along`` of
    ``length``, ``side`` as :func:`segment_distance2`): (w, where), w the turn's waypoint (0
    when none) and where +1 inside, −1 outside, 0 on the path's line."""
    w = j if along + along > length else j - 1
    if w < 1 or w >= last:
        return 0, 0
    if along <= 0.0 or along >= length:
        return w, -1  # nearest the corner itself: its outer wedge
    turn = seg_cos[p, w] * seg_sin[p, w + 1] - seg_sin[p, w] * seg_cos[p, w + 1]
    s = side if turn >= 0.0 else -side
    if s > 0.0:
        return w, 1
    if s < 0.0:
        return w, -1
    return w, 0


@numba.njit(inline="always")
def step(fs, ints, lane, xy, seg_cos, seg_sin, corridor):
    """The safety sums of the lane's current sample (the pose in ``fs[lane, X]``, ``Y``, before
    the posture update; see the module docstring).

    Returns what the sample added, for the sums per leg and per turn of a logged sweep:
    (d, stepped, d_prev, moved_outside, moved, turn, where): the distance d (mm); whether a
    step ended at this sample (i > 0), the distance at its start (mm, added to the mean) and
    whether it started outside the corridor, then its length (mm); the turn whose
    neighbourhood holds the sample and where (+1 inside, −1 outside, 0 neither or d = 0)."""
    p = ints[lane, PROW]
    last = ints[lane, LAST]
    x = fs[lane, X]
    y = fs[lane, Y]
    d, j, side, along, length, near, bound, xr, yr = nearest(
        xy,
        seg_cos,
        seg_sin,
        p,
        last,
        x,
        y,
        ints[lane, SF_NEAR],
        fs[lane, SF_BOUND],
        fs[lane, SF_XREF],
        fs[lane, SF_YREF],
    )
    ints[lane, SF_NEAR] = near
    fs[lane, SF_BOUND] = bound
    fs[lane, SF_XREF] = xr
    fs[lane, SF_YREF] = yr
    fs[lane, SF_MAX_D] = max(fs[lane, SF_MAX_D], d)
    stepped = ints[lane, STEP] > 0
    d_prev = fs[lane, SF_D_PREV]
    outside = stepped and fs[lane, SF_OUT_PREV] != 0.0
    moved = 0.0
    if stepped:  # the step from the previous sample
        fs[lane, SF_SUM_D] += d_prev
        if outside:
            mx = x - fs[lane, SF_X_PREV]
            my = y - fs[lane, SF_Y_PREV]
            moved = math.sqrt(mx * mx + my * my)
            fs[lane, SF_OUT_N] += 1.0
            fs[lane, SF_OUT_D] += moved
    fs[lane, SF_D_PREV] = d
    fs[lane, SF_OUT_PREV] = 1.0 if d > corridor else 0.0
    fs[lane, SF_X_PREV] = x
    fs[lane, SF_Y_PREV] = y
    w = 0
    where = 0
    if d > 0.0:
        w, where = turn_of(seg_cos, seg_sin, p, last, j, side, along, length)
        if where > 0:
            fs[lane, SF_CUT] = max(fs[lane, SF_CUT], d)
        elif where < 0:
            fs[lane, SF_OVER] = max(fs[lane, SF_OVER], d)
    return d, stepped, d_prev, outside, moved, w, where
