"""The batched path's step of every lane in three phases; lane refill and compaction.

A tick (one step of every robot in flight) is:

1. :func:`before`: stages 1–2 for every lane (selector, errors), written into the rows of
   ``tf`` / ``ti`` (the (N,) arrays a batched controller sees);
2. the controller's batched ``command`` on those arrays (:mod:`wpsim.kernel.engine`);
3. :func:`after`: stages 4–7 for every lane (limits, wheels, metric sums, posture update), then
   continuous batching (:func:`refill`) and compaction.

The fused kernel does not use :func:`before` and :func:`after`: it runs the same stages in one
loop body per lane (measured faster: the phases' scratch rows cost memory traffic), and shares
:func:`refill`, :func:`compact` and :func:`end_of_tick`.

Lanes [0, m) are in use (``ctl[CTL_M]``); ``dead[lane]`` marks a finished lane not yet
refilled or compacted. A dead lane's inputs to the law are stale and its outputs are ignored:
no decision looks at more than one lane, so a finished lane's values (even a NaN) cannot
influence a running one (issue 16). The controller's memory is ``mem`` (lanes, memory_size);
the lanes' gains are ``glane`` (lanes, K).
"""

import math

import numba

from wpsim.kernel import safety
from wpsim.kernel.stages import (
    ARRIVED,
    CPHI,
    CTL_DEAD,
    CTL_DONE_N,
    CTL_ERR_LANE,
    CTL_M,
    CTL_MORE,
    CTL_Q_END,
    CTL_Q_NEXT,
    CTL_TRACE_N,
    LAST,
    NLIM,
    P_A_V,
    P_A_W,
    P_B_V,
    P_B_W,
    P_CORRIDOR,
    P_DT,
    P_EXACT,
    P_HALF_DT,
    P_N_COS,
    P_N_SINC,
    P_SAFETY,
    P_TOL2,
    P_V_MAX,
    P_V_MIN,
    P_V_R,
    P_W_MAX,
    P_WHEEL_MAX,
    PROW,
    RENORM_EVERY,
    RUN,
    SPHI,
    ST_ERROR,
    ST_IDLE,
    STEP,
    T_CROSS,
    T_RUN,
    T_STEP,
    T_TH,
    T_V,
    T_V_CMD,
    T_W,
    T_W_CMD,
    T_WAYPOINT,
    T_WL,
    T_WR,
    T_X,
    T_XE,
    T_Y,
    T_YE,
    TH,
    WX,
    WY,
    C,
    K,
    S,
    X,
    Y,
    accumulate,
    finish,
    init_lane,
    posture_update,
    renormalise,
    select_waypoint,
    soft_limits,
    tracking_error,
    wheels,
)

# Rows of the float scratch ``tf`` (TrackingError, then Reference, then the command).
E_XE, E_YE, E_COSE, E_SINE, E_CROSS, E_DIST, E_X, E_Y, E_CH, E_SH = range(10)
R_WX, R_WY, R_CPHI, R_SPHI = range(10, 14)
U_V, U_W = range(14, 16)
N_TF = 16
# Rows of the int scratch ``ti``: k, last index, path row.
R_K, R_LAST, R_PROW = range(3)
N_TI = 3


@numba.njit
def refill(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    queue,
    prow,
    x0,
    y0,
    th0,
    c0,
    s0,
    nlim,
    gains,
    xy,
    seg_cos,
    seg_sin,
    count,
):
    """Continuous batching: dead lanes of [0, m), then new lanes up to capacity, take the next
    runs of the queue ``queue[ctl[CTL_Q_NEXT]:ctl[CTL_Q_END]]``. Returns the dead lanes left."""
    m = ctl[CTL_M]
    q_next = ctl[CTL_Q_NEXT]
    q_end = ctl[CTL_Q_END]
    n_dead = 0
    for lane in range(m):
        if not dead[lane]:
            continue
        if q_next == q_end:
            n_dead += 1
            continue
        _start(
            fs,
            ints,
            mem,
            glane,
            dead,
            lane,
            queue[q_next],
            prow,
            x0,
            y0,
            th0,
            c0,
            s0,
            nlim,
            gains,
            xy,
            seg_cos,
            seg_sin,
            count,
        )
        q_next += 1
    while m < fs.shape[0] and q_next < q_end:
        _start(
            fs,
            ints,
            mem,
            glane,
            dead,
            m,
            queue[q_next],
            prow,
            x0,
            y0,
            th0,
            c0,
            s0,
            nlim,
            gains,
            xy,
            seg_cos,
            seg_sin,
            count,
        )
        q_next += 1
        m += 1
    ctl[CTL_M] = m
    ctl[CTL_Q_NEXT] = q_next
    return n_dead


@numba.njit
def _start(
    fs,
    ints,
    mem,
    glane,
    dead,
    lane,
    r,
    prow,
    x0,
    y0,
    th0,
    c0,
    s0,
    nlim,
    gains,
    xy,
    seg_cos,
    seg_sin,
    count,
):
    init_lane(fs, ints, lane, r, prow, x0, y0, th0, c0, s0, nlim, xy, seg_cos, seg_sin, count)
    for j in range(mem.shape[1]):
        mem[lane, j] = 0.0
    for j in range(glane.shape[1]):
        glane[lane, j] = gains[r, j]
    dead[lane] = 0


@numba.njit
def compact(fs, ints, mem, glane, dead, ctl, n_dead):
    """Drop the dead lanes of [0, m), keeping the others in order."""
    m = ctl[CTL_M]
    keep = 0
    for lane in range(m):
        if dead[lane]:
            continue
        if keep != lane:
            for j in range(fs.shape[1]):  # N_FLOAT, or more with the realism fields
                fs[keep, j] = fs[lane, j]
            for j in range(ints.shape[1]):  # N_INT, or more with the realism fields
                ints[keep, j] = ints[lane, j]
            for j in range(mem.shape[1]):
                mem[keep, j] = mem[lane, j]
            for j in range(glane.shape[1]):
                glane[keep, j] = glane[lane, j]
            dead[keep] = 0
        keep += 1
    ctl[CTL_M] = keep


@numba.njit
def before(fs, ints, dead, m, xy, seg_cos, seg_sin, par, tf, ti):
    """Phase 1 for lanes [0, m): selector (eq. 11) and errors (eq. 3, 4, 9, 10)."""
    tol2 = par[P_TOL2]
    for lane in range(m):
        if dead[lane]:
            continue
        x = fs[lane, X]
        y = fs[lane, Y]
        c = fs[lane, C]
        s = fs[lane, S]
        p = ints[lane, PROW]
        last = ints[lane, LAST]
        k, wx, wy, cphi, sphi, dx, dy, d2, arrived = select_waypoint(
            xy,
            seg_cos,
            seg_sin,
            p,
            ints[lane, K],
            last,
            x,
            y,
            fs[lane, WX],
            fs[lane, WY],
            fs[lane, CPHI],
            fs[lane, SPHI],
            tol2,
        )
        err = tracking_error(x, y, c, s, cphi, sphi, dx, dy, d2)
        ints[lane, K] = k
        ints[lane, ARRIVED] = 1 if arrived else 0
        fs[lane, WX] = wx
        fs[lane, WY] = wy
        fs[lane, CPHI] = cphi
        fs[lane, SPHI] = sphi
        tf[E_XE, lane] = err.x_e
        tf[E_YE, lane] = err.y_e
        tf[E_COSE, lane] = err.cos_theta_e
        tf[E_SINE, lane] = err.sin_theta_e
        tf[E_CROSS, lane] = err.cross_track
        tf[E_DIST, lane] = err.distance
        tf[E_X, lane] = x
        tf[E_Y, lane] = y
        tf[E_CH, lane] = c
        tf[E_SH, lane] = s
        tf[R_WX, lane] = wx
        tf[R_WY, lane] = wy
        tf[R_CPHI, lane] = cphi
        tf[R_SPHI, lane] = sphi
        ti[R_K, lane] = k
        ti[R_LAST, lane] = last
        ti[R_PROW, lane] = p


@numba.njit
def after(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    v_cmd,
    w_cmd,
    tf,
    queue,
    prow,
    x0,
    y0,
    th0,
    c0,
    s0,
    nlim,
    gains,
    xy,
    seg_cos,
    seg_sin,
    count,
    par,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
):
    """Phase 3 for the running lanes of [0, m), then refill and compaction.

    Returns ``ST_ERROR`` (lane in ``ctl[CTL_ERR_LANE]``, nothing changed) if a running lane's
    command is not finite, else ``ST_IDLE``. The caller makes room in the trace buffer and the
    buffer of completed runs (``done``) for m rows first."""
    bad = _first_bad_command(dead, ctl[CTL_M], v_cmd, w_cmd)
    if bad >= 0:
        errv[0] = v_cmd[bad]
        errv[1] = w_cmd[bad]
        ctl[CTL_ERR_LANE] = bad
        return ST_ERROR
    n_dead = _step_lanes(
        fs,
        ints,
        dead,
        ctl,
        v_cmd,
        w_cmd,
        tf,
        xy,
        seg_cos,
        seg_sin,
        par,
        out_f,
        out_i,
        done,
        tr_f,
        tr_i,
    )
    end_of_tick(
        fs,
        ints,
        mem,
        glane,
        dead,
        ctl,
        n_dead,
        queue,
        prow,
        x0,
        y0,
        th0,
        c0,
        s0,
        nlim,
        gains,
        xy,
        seg_cos,
        seg_sin,
        count,
    )
    return ST_IDLE


@numba.njit(inline="always")
def _first_bad_command(dead, m, v_cmd, w_cmd):
    """The first running lane of [0, m) whose command is not finite, or −1."""
    for lane in range(m):
        if dead[lane]:
            continue
        if not (math.isfinite(v_cmd[lane]) and math.isfinite(w_cmd[lane])):
            return lane
    return -1


@numba.njit
def _step_lanes(
    fs, ints, dead, ctl, v_cmd, w_cmd, tf, xy, seg_cos, seg_sin, par, out_f, out_i, done, tr_f, tr_i
):
    """Stages 4–7 of the running lanes of [0, m) with the commands (v_cmd, w_cmd): limits,
    wheels, metric sums (and safety metrics), a trace row, the end of a finished run (into
    ``out_f``/``out_i`` and ``done``), the posture update. Returns the lanes dead after it."""
    m = ctl[CTL_M]
    dt = par[P_DT]
    half_dt = par[P_HALF_DT]
    v_min = par[P_V_MIN]
    v_max = par[P_V_MAX]
    w_max = par[P_W_MAX]
    wheel_max = par[P_WHEEL_MAX]
    a_v = par[P_A_V]
    a_w = par[P_A_W]
    b_v = par[P_B_V]
    b_w = par[P_B_W]
    v_r = par[P_V_R]
    exact = par[P_EXACT] != 0.0
    corridor = par[P_CORRIDOR]
    with_safety = par[P_SAFETY] != 0.0
    n_cos = int(par[P_N_COS])
    n_sinc = int(par[P_N_SINC])
    tracing = tr_f.shape[1] > 0
    tr_n = ctl[CTL_TRACE_N]
    done_n = ctl[CTL_DONE_N]
    n_dead = 0
    for lane in range(m):
        if dead[lane]:
            n_dead += 1
            continue
        vc = v_cmd[lane]
        wc = w_cmd[lane]
        step = ints[lane, STEP]
        # 4. soft limits; 5. wheels (eq. 7, wheel clip, eq. 5)
        v_c, w_c = soft_limits(vc, wc, v_min, v_max, w_max)
        v, w, wr, wl, clipped = wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
        # 6. metric sums of this sample
        cross = tf[E_CROSS, lane]
        accumulate(fs, lane, step, cross, v, w, v_r, v_c != vc or w_c != wc or clipped)
        if with_safety:
            safety.step(fs, ints, lane, xy, seg_cos, seg_sin, corridor)
        x = fs[lane, X]
        y = fs[lane, Y]
        if tracing:
            _trace_row(
                tr_f, tr_i, tr_n, fs, ints, tf, lane, step, x, y, vc, wc, v, w, wr, wl, cross
            )
            tr_n += 1
        # end of run: arrived, or the step limit
        arrived = ints[lane, ARRIVED] != 0
        if arrived or step >= ints[lane, NLIM]:
            finish(fs, ints, lane, out_f, out_i, arrived)
            done[done_n] = ints[lane, RUN]
            done_n += 1
            dead[lane] = 1
            n_dead += 1
            continue
        # 7. posture update (eq. 2)
        x, y, th, c, s = posture_update(
            x, y, fs[lane, TH], fs[lane, C], fs[lane, S], v, w, dt, half_dt, exact, n_cos, n_sinc
        )
        step += 1
        if step % RENORM_EVERY == 0:
            c, s = renormalise(c, s)
        fs[lane, X] = x
        fs[lane, Y] = y
        fs[lane, TH] = th
        fs[lane, C] = c
        fs[lane, S] = s
        ints[lane, STEP] = step
    ctl[CTL_TRACE_N] = tr_n
    ctl[CTL_DONE_N] = done_n
    return n_dead


@numba.njit(inline="always")
def _trace_row(tr_f, tr_i, tr_n, fs, ints, tf, lane, step, x, y, vc, wc, v, w, wr, wl, cross):
    """Write the lane's trace row ``tr_n``: pose, commands, applied v and ω, wheel speeds
    (eq. 5), errors (eq. 3, 9), run, step and active waypoint."""
    tr_f[T_X, tr_n] = x
    tr_f[T_Y, tr_n] = y
    tr_f[T_TH, tr_n] = fs[lane, TH]
    tr_f[T_V_CMD, tr_n] = vc
    tr_f[T_W_CMD, tr_n] = wc
    tr_f[T_V, tr_n] = v
    tr_f[T_W, tr_n] = w
    tr_f[T_WR, tr_n] = wr
    tr_f[T_WL, tr_n] = wl
    tr_f[T_XE, tr_n] = tf[E_XE, lane]
    tr_f[T_YE, tr_n] = tf[E_YE, lane]
    tr_f[T_CROSS, tr_n] = cross
    tr_i[T_RUN, tr_n] = ints[lane, RUN]
    tr_i[T_STEP, tr_n] = step
    tr_i[T_WAYPOINT, tr_n] = ints[lane, K]


@numba.njit
def end_of_tick(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    n_dead,
    queue,
    prow,
    x0,
    y0,
    th0,
    c0,
    s0,
    nlim,
    gains,
    xy,
    seg_cos,
    seg_sin,
    count,
):
    """After a tick with ``n_dead`` finished lanes: refill them from the queue; with nothing
    left to start, the finished lanes leave once they are 1/16 of the batch."""
    if n_dead:
        n_dead = refill(
            fs,
            ints,
            mem,
            glane,
            dead,
            ctl,
            queue,
            prow,
            x0,
            y0,
            th0,
            c0,
            s0,
            nlim,
            gains,
            xy,
            seg_cos,
            seg_sin,
            count,
        )
    m = ctl[CTL_M]
    if n_dead and ctl[CTL_MORE] == 0 and (n_dead * 16 >= m or n_dead == m):
        compact(fs, ints, mem, glane, dead, ctl, n_dead)
        n_dead = 0
    ctl[CTL_DEAD] = n_dead
