"""Template of the fused kernel: every stage of Fig. 4 and one compiled control law, for all lanes
of a batch, in one compiled loop.

This file is not imported by the simulator. :mod:`wpsim.kernel.build` copies it, with the block
between the ``LAW`` markers replaced by an import of the controller's law, into a module of its
own in the kernel cache directory (one file per law and variant), so that numba's on-disk cache
(``cache=True``) applies to each specialisation; the defaults below (the paper's eq. 8) keep the
template a valid module.

Each tick steps every lane in flight once: the stages of :mod:`wpsim.kernel.stages` and the law,
in one loop body per lane (``for tick: for lane``), so consecutive robots' independent
dependency chains overlap in the processor. A finished lane takes the next waiting run of its
queue (continuous batching): a run's result depends only on its own inputs, never on its lane or
its neighbours.
"""

# ruff: noqa: I001 (the block between the LAW markers must stay where it is)
import math

import numba

from wpsim.kernel import phases, safety
from wpsim.kernel import stages as rl
from wpsim.kernel.records import Ref
from wpsim.kernel.stages import (
    ARRIVED,
    U_CROSS,
    U_V,
    U_W,
    U_XE,
    U_YE,
    CPHI,
    CTL_DEAD,
    CTL_DONE_N,
    CTL_ERR_LANE,
    CTL_M,
    CTL_MORE,
    CTL_Q_END,
    CTL_Q_NEXT,
    CTL_TRACE_N,
    K,
    LAST,
    NLIM,
    P_A_V,
    P_A_W,
    P_B_V,
    P_CORRIDOR,
    P_SAFETY,
    P_B_W,
    P_DT,
    P_HALF_DT,
    P_N_COS,
    P_N_SINC,
    P_TOL2,
    P_V_MAX,
    P_V_MIN,
    P_V_R,
    P_W_MAX,
    P_W_R,
    P_WHEEL_MAX,
    PROW,
    RENORM_EVERY,
    RUN,
    SPHI,
    ST_DONE_FULL,
    ST_ERROR,
    ST_IDLE,
    ST_NEED_WORK,
    ST_TICKS,
    ST_TRACE_FULL,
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
    S,
    X,
    Y,
    accumulate,
    cos_sinc,
    finish,
    posture_update,
    renormalise,
    rotate,
    select_waypoint,
    soft_limits,
    tracking_error,
    wheels,
)

# --- LAW: the generator replaces this block ---
from wpsim.controllers.kanayama import cross_track_law as _law_source

_law = (
    _law_source
    if isinstance(_law_source, numba.core.dispatcher.Dispatcher)
    else numba.njit(inline="always")(_law_source)
)


@numba.njit(inline="always")
def _call_law(err, ref, gains, memory):
    return _law(err, ref, gains, memory)


# compile-time flags of this kernel (numba freezes module globals into the compiled code)
EXACT = False
REAL = False
ODO = False
FIXES = False
NOISE = False

# --- end LAW ---


@numba.njit(cache=True, nogil=True, _nrt=False)
def run(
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
    par,
    keys,
    rpar,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    max_ticks,
):
    """Step the lanes until something needs Python (the ``ST_*`` codes of
    :mod:`wpsim.kernel.stages`); all state lives in the arrays, so the next call resumes.

    Compiled without numba's reference counting (``_nrt=False``): the kernel allocates nothing,
    and the per-robot array views it hands the law (gains, memory, polyline) would otherwise
    cost two atomic operations each per robot-step (measured: 12 % of the time)."""
    tracing = tr_f.shape[1] > 0
    ticks = 0
    if ctl[CTL_Q_NEXT] < ctl[CTL_Q_END]:
        ctl[CTL_DEAD] = phases.refill(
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
    while True:
        m = ctl[CTL_M]
        if ctl[CTL_DEAD] > 0 and ctl[CTL_MORE] != 0 and ctl[CTL_Q_NEXT] == ctl[CTL_Q_END]:
            return ST_NEED_WORK
        if m == 0:
            return ST_IDLE
        if ticks >= max_ticks:
            return ST_TICKS
        if tracing and ctl[CTL_TRACE_N] + m > tr_f.shape[1]:
            return ST_TRACE_FULL
        if ctl[CTL_DONE_N] + m > done.shape[0]:
            return ST_DONE_FULL
        if tracing:
            n_dead = _tick_traced(
                fs,
                ints,
                mem,
                glane,
                dead,
                ctl,
                m,
                xy,
                seg_cos,
                seg_sin,
                par,
                keys,
                rpar,
                out_f,
                out_i,
                done,
                tr_f,
                tr_i,
                errv,
            )
        else:
            n_dead = _tick_plain(
                fs,
                ints,
                mem,
                glane,
                dead,
                ctl,
                m,
                xy,
                seg_cos,
                seg_sin,
                par,
                keys,
                rpar,
                out_f,
                out_i,
                done,
                tr_f,
                tr_i,
                errv,
            )
        if n_dead < 0:
            return ST_ERROR
        phases.end_of_tick(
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
        ticks += 1


@numba.njit(nogil=True, _nrt=False)
def _tick_plain(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    m,
    xy,
    seg_cos,
    seg_sin,
    par,
    keys,
    rpar,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
):
    """:func:`_tick` without the trace (its code gone: measured 2.5 ns per robot-step less)."""
    if REAL:  # a compile-time constant: the other branch is not compiled in
        return _tick_real(
            fs,
            ints,
            mem,
            glane,
            dead,
            ctl,
            m,
            xy,
            seg_cos,
            seg_sin,
            par,
            keys,
            rpar,
            out_f,
            out_i,
            done,
            tr_f,
            tr_i,
            errv,
            False,
        )
    return _tick(
        fs,
        ints,
        mem,
        glane,
        dead,
        ctl,
        m,
        xy,
        seg_cos,
        seg_sin,
        par,
        out_f,
        out_i,
        done,
        tr_f,
        tr_i,
        errv,
        False,
    )


@numba.njit(nogil=True, _nrt=False)
def _tick_traced(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    m,
    xy,
    seg_cos,
    seg_sin,
    par,
    keys,
    rpar,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
):
    """:func:`_tick`, recording a trace row per robot."""
    if REAL:  # a compile-time constant: the other branch is not compiled in
        return _tick_real(
            fs,
            ints,
            mem,
            glane,
            dead,
            ctl,
            m,
            xy,
            seg_cos,
            seg_sin,
            par,
            keys,
            rpar,
            out_f,
            out_i,
            done,
            tr_f,
            tr_i,
            errv,
            True,
        )
    return _tick(
        fs,
        ints,
        mem,
        glane,
        dead,
        ctl,
        m,
        xy,
        seg_cos,
        seg_sin,
        par,
        out_f,
        out_i,
        done,
        tr_f,
        tr_i,
        errv,
        True,
    )


@numba.njit(inline="always", _nrt=False)
def _tick(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    m,
    xy,
    seg_cos,
    seg_sin,
    par,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    tracing,
):
    """One step of lanes [0, m), in three phases over the lanes: the number of finished lanes
    among them, or −1 for a non-finite command (lane in ``ctl[CTL_ERR_LANE]``).

    Why phases: one robot's step is a single chain of ~100 dependent operations, too long for
    the processor to overlap two robots' chains in one loop body; shorter loops over the lanes
    let it run more robots' chains at once (measured with eq. 8 at N = 16 384 on one core:
    24 ns per robot-step in one loop body, 20 ns in phases). A function of its own, so that
    the queue's arrays are not live in the loops (fewer registers spilled)."""
    dt = par[P_DT]
    half_dt = par[P_HALF_DT]
    tol2 = par[P_TOL2]
    v_min = par[P_V_MIN]
    v_max = par[P_V_MAX]
    w_max = par[P_W_MAX]
    wheel_max = par[P_WHEEL_MAX]
    a_v = par[P_A_V]
    a_w = par[P_A_W]
    b_v = par[P_B_V]
    b_w = par[P_B_W]
    v_r = par[P_V_R]
    w_r = par[P_W_R]
    n_cos = int(par[P_N_COS])
    n_sinc = int(par[P_N_SINC])
    tr_n = ctl[CTL_TRACE_N]
    done_n = ctl[CTL_DONE_N]
    n_dead = 0
    # phase A: selector (eq. 11), errors (eq. 3, 4, 9, 10) and the control law, robot by robot
    for lane in range(m):
        if dead[lane]:
            continue
        p = ints[lane, PROW]
        last = ints[lane, LAST]
        x = fs[lane, X]
        y = fs[lane, Y]
        c = fs[lane, C]
        s = fs[lane, S]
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
        ref = Ref(wx, wy, cphi, sphi, k, last, v_r, w_r, v_min, v_max, w_max, dt, xy[p])
        v_cmd, w_cmd = _call_law(err, ref, glane[lane], mem[lane])
        ints[lane, K] = k
        ints[lane, ARRIVED] = 1 if arrived else 0
        fs[lane, WX] = wx
        fs[lane, WY] = wy
        fs[lane, CPHI] = cphi
        fs[lane, SPHI] = sphi
        fs[lane, U_V] = v_cmd
        fs[lane, U_W] = w_cmd
        fs[lane, U_CROSS] = err.cross_track
        fs[lane, U_XE] = err.x_e
        fs[lane, U_YE] = err.y_e
    corridor = par[P_CORRIDOR]
    with_safety = par[P_SAFETY] != 0.0
    # phase B: limits, wheels (eq. 7, clip, eq. 5), metric sums, the end of a run
    for lane in range(m):
        if dead[lane]:
            n_dead += 1
            continue
        step = ints[lane, STEP]
        v_cmd = fs[lane, U_V]
        w_cmd = fs[lane, U_W]
        if not (math.isfinite(v_cmd) and math.isfinite(w_cmd)):
            errv[0] = v_cmd
            errv[1] = w_cmd
            ctl[CTL_ERR_LANE] = lane
            return -1
        v_c, w_c = soft_limits(v_cmd, w_cmd, v_min, v_max, w_max)
        v, w, wr, wl, clipped = wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
        cross = fs[lane, U_CROSS]
        accumulate(fs, lane, step, cross, v, w, v_r, v_c != v_cmd or w_c != w_cmd or clipped)
        if with_safety:  # the safety metrics of the sample, on the true pose
            safety.step(fs, ints, lane, xy, seg_cos, seg_sin, corridor)
        x = fs[lane, X]
        y = fs[lane, Y]
        if tracing:
            tr_f[T_X, tr_n] = x
            tr_f[T_Y, tr_n] = y
            tr_f[T_TH, tr_n] = fs[lane, TH]
            tr_f[T_V_CMD, tr_n] = v_cmd
            tr_f[T_W_CMD, tr_n] = w_cmd
            tr_f[T_V, tr_n] = v
            tr_f[T_W, tr_n] = w
            tr_f[T_WR, tr_n] = wr
            tr_f[T_WL, tr_n] = wl
            tr_f[T_XE, tr_n] = fs[lane, U_XE]
            tr_f[T_YE, tr_n] = fs[lane, U_YE]
            tr_f[T_CROSS, tr_n] = cross
            tr_i[T_RUN, tr_n] = ints[lane, RUN]
            tr_i[T_STEP, tr_n] = step
            tr_i[T_WAYPOINT, tr_n] = ints[lane, K]
            tr_n += 1
        arrived = ints[lane, ARRIVED] != 0
        if arrived or step >= ints[lane, NLIM]:
            finish(fs, ints, lane, out_f, out_i, arrived)
            done[done_n] = ints[lane, RUN]
            done_n += 1
            dead[lane] = 1
            n_dead += 1
            continue
        fs[lane, U_V] = v
        fs[lane, U_W] = w
    # phase C: posture update (eq. 2) of the lanes still running
    for lane in range(m):
        if dead[lane]:
            continue
        step = ints[lane, STEP]
        x, y, th, c, s = posture_update(
            fs[lane, X],
            fs[lane, Y],
            fs[lane, TH],
            fs[lane, C],
            fs[lane, S],
            fs[lane, U_V],
            fs[lane, U_W],
            dt,
            half_dt,
            EXACT,
            n_cos,
            n_sinc,
        )
        step += 1
        if step & (RENORM_EVERY - 1) == 0:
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


@numba.njit(inline="always", _nrt=False)
def _tick_real(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    m,
    xy,
    seg_cos,
    seg_sin,
    par,
    keys,
    rpar,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    tracing,
):
    """:func:`_tick` of a robot that can exist (:mod:`wpsim.realism`; compiled in only when
    ``REAL``), in the same three phases:

    A. at a control update (every ``R_EVERY`` steps): odometry (eq. 2 from the encoder ticks
       since the last update; with ``FIXES`` the EKF's prediction, and its update at a fix),
       then the selector (eq. 11), errors (eq. 3, 4, 9, 10) and the law on the *estimated*
       pose (with ``ODO``; else the true pose);
    B. at a control update: soft limits, eq. 7 and the wheel clip, the latency FIFO; every step:
       each wheel's actuator (deadband, lag, acceleration limit), eq. 5 of the delivered wheel
       speeds, the metric sums on the *true* pose (T against the active segment), the end of a
       run (the robot believes it has arrived, or the time limit);
    C. the true posture update (eq. 2) with the delivered (v, ω), and the encoders.

    Between control updates the command is held (zero-order hold)."""
    dt = par[P_DT]
    half_dt = par[P_HALF_DT]
    tol2 = par[P_TOL2]
    v_min = par[P_V_MIN]
    v_max = par[P_V_MAX]
    w_max = par[P_W_MAX]
    wheel_max = par[P_WHEEL_MAX]
    a_v = par[P_A_V]
    a_w = par[P_A_W]
    b_v = par[P_B_V]
    b_w = par[P_B_W]
    v_r = par[P_V_R]
    w_r = par[P_W_R]
    n_cos = int(par[P_N_COS])
    n_sinc = int(par[P_N_SINC])
    corridor = par[P_CORRIDOR]
    with_safety = par[P_SAFETY] != 0.0
    every = int(rpar[rl.R_EVERY])
    lat = int(rpar[rl.R_LAT])
    fix_per_step = rpar[rl.R_FIX_PER_STEP]
    deadband = rpar[rl.R_DEADBAND]
    lag = rpar[rl.R_LAG]
    dw_max = rpar[rl.R_DW_MAX]
    ticks_per_rad = rpar[rl.R_TICKS_PER_RAD]
    tick_rad = rpar[rl.R_TICK_RAD]
    slip = rpar[rl.R_SLIP]
    odo_ncos = int(rpar[rl.R_ODO_NCOS])
    odo_nsinc = int(rpar[rl.R_ODO_NSINC])
    radius = rpar[rl.R_RADIUS]
    track = rpar[rl.R_TRACK]
    rxy = rpar[rl.R_FIX_XY] * rpar[rl.R_FIX_XY]
    rth = rpar[rl.R_FIX_TH] * rpar[rl.R_FIX_TH]
    tr_n = ctl[CTL_TRACE_N]
    done_n = ctl[CTL_DONE_N]
    n_dead = 0
    # phase A: estimation, selector, errors and the law, at the control updates
    for lane in range(m):
        if dead[lane]:
            continue
        step = ints[lane, STEP]
        if step == 0:
            rl.init_real(fs, ints, lane, keys[ints[lane, RUN]], rpar, NOISE)
        if ints[lane, rl.CNT] != 0:  # a countdown: an integer division costs ~40 cycles
            continue
        if ODO:
            if step > 0:
                # eq. 2 dead reckoning from the ticks counted since the last update
                if ticks_per_rad > 0.0:
                    q_r = math.floor(fs[lane, rl.ENC_R] * ticks_per_rad) * tick_rad
                    q_l = math.floor(fs[lane, rl.ENC_L] * ticks_per_rad) * tick_rad
                else:
                    q_r = fs[lane, rl.ENC_R]
                    q_l = fs[lane, rl.ENC_L]
                s_r = (q_r - fs[lane, rl.LAST_R]) * radius
                s_l = (q_l - fs[lane, rl.LAST_L]) * radius
                fs[lane, rl.LAST_R] = q_r
                fs[lane, rl.LAST_L] = q_l
                # eq. 2 over the period (the chosen integrator), its turn by Taylor or libm
                ch = fs[lane, rl.CH]
                sh = fs[lane, rl.SH]
                d_th = (s_r - s_l) / track
                half = 0.5 * d_th
                ca, sc = cos_sinc(half, odo_ncos, odo_nsinc)
                cm, sm = rotate(ch, sh, ca, sc * half)  # mid-period heading
                ds = 0.5 * (s_r + s_l)
                if FIXES:
                    rl.ekf_predict(fs, lane, cm, sm, s_r, s_l, rpar)
                if EXACT:  # the chord ds sinc(Δθ/2) along the mid-period heading
                    u = ds * sc
                    fs[lane, rl.XH] += cm * u
                    fs[lane, rl.YH] += sm * u
                    ch, sh = rotate(cm, sm, ca, sc * half)
                else:  # forward Euler: along the heading at the period's start
                    fs[lane, rl.XH] += ch * ds
                    fs[lane, rl.YH] += sh * ds
                    ca2, sc2 = cos_sinc(d_th, odo_ncos, odo_nsinc)
                    ch, sh = rotate(ch, sh, ca2, sc2 * d_th)
                norm = 1.0 / math.sqrt(ch * ch + sh * sh)  # (libm's hypot is slower)
                ch *= norm
                sh *= norm
                fs[lane, rl.THH] += d_th
                fs[lane, rl.CH] = ch
                fs[lane, rl.SH] = sh
                # fixes arrive every 1/fix_rate s; the latest is fused at this update
                n_fix = math.floor(step * fix_per_step + 1e-9) if FIXES else 0.0
                if FIXES and n_fix > fs[lane, rl.FIX_N]:
                    fs[lane, rl.FIX_N] = n_fix
                    key = keys[ints[lane, RUN]]
                    n1 = rl.irwin_hall(rl.draw(key, step, rl.STREAM_FIX_A))
                    n2 = rl.irwin_hall(rl.draw(key, step, rl.STREAM_FIX_B))
                    n3 = rl.irwin_hall(rl.draw(key, step, rl.STREAM_FIX_C))
                    rl.ekf_update(
                        fs,
                        lane,
                        fs[lane, X] + rpar[rl.R_FIX_XY] * n1,
                        fs[lane, Y] + rpar[rl.R_FIX_XY] * n2,
                        fs[lane, TH] + rpar[rl.R_FIX_TH] * n3,
                        rxy,
                        rth,
                    )
            x = fs[lane, rl.XH]
            y = fs[lane, rl.YH]
            c = fs[lane, rl.CH]
            s = fs[lane, rl.SH]
        else:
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
        ref = Ref(wx, wy, cphi, sphi, k, last, v_r, w_r, v_min, v_max, w_max, dt, xy[p])
        v_cmd, w_cmd = _call_law(err, ref, glane[lane], mem[lane])
        ints[lane, K] = k
        ints[lane, ARRIVED] = 1 if arrived else 0
        fs[lane, WX] = wx
        fs[lane, WY] = wy
        fs[lane, CPHI] = cphi
        fs[lane, SPHI] = sphi
        fs[lane, rl.V_LAW] = v_cmd
        fs[lane, rl.W_LAW] = w_cmd
        fs[lane, U_XE] = err.x_e
        fs[lane, U_YE] = err.y_e
    # phase B: at an update the command (limits, eq. 7, clip, FIFO); every step the actuators,
    # eq. 5, the metric sums on the true pose, the end of a run
    for lane in range(m):
        if dead[lane]:
            n_dead += 1
            continue
        step = ints[lane, STEP]
        if ints[lane, rl.CNT] == 0:
            v_cmd = fs[lane, rl.V_LAW]
            w_cmd = fs[lane, rl.W_LAW]
            if not (math.isfinite(v_cmd) and math.isfinite(w_cmd)):
                errv[0] = v_cmd
                errv[1] = w_cmd
                ctl[CTL_ERR_LANE] = lane
                return -1
            v_c, w_c = soft_limits(v_cmd, w_cmd, v_min, v_max, w_max)
            _, _, wr_c, wl_c, clipped = wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
            fs[lane, rl.WC_R] = wr_c
            fs[lane, rl.WC_L] = wl_c
            fs[lane, rl.SAT_H] = 1.0 if (v_c != v_cmd or w_c != w_cmd or clipped) else 0.0
            if lat > 0:  # the command of L updates ago reaches the motors (0 before the first)
                j = ints[lane, rl.SLOT]
                slot = rl.FIFO + 2 * j
                fs[lane, rl.U_R] = fs[lane, slot]
                fs[lane, rl.U_L] = fs[lane, slot + 1]
                fs[lane, slot] = wr_c
                fs[lane, slot + 1] = wl_c
                ints[lane, rl.SLOT] = j + 1 if j + 1 < lat else 0
            else:
                fs[lane, rl.U_R] = wr_c
                fs[lane, rl.U_L] = wl_c
        wr = rl.actuator(fs[lane, rl.U_R], fs[lane, rl.WD_R], deadband, lag, dw_max)
        wl = rl.actuator(fs[lane, rl.U_L], fs[lane, rl.WD_L], deadband, lag, dw_max)
        fs[lane, rl.WD_R] = wr
        fs[lane, rl.WD_L] = wl
        v = b_v * (wr + wl)  # eq. 5 of the delivered wheel speeds
        w = b_w * (wr - wl)
        x = fs[lane, X]
        y = fs[lane, Y]
        cross = fs[lane, CPHI] * (fs[lane, WY] - y) - fs[lane, SPHI] * (fs[lane, WX] - x)
        accumulate(fs, lane, step, cross, v, w, v_r, fs[lane, rl.SAT_H] != 0.0)
        if with_safety:  # the safety metrics of the sample, on the true pose
            safety.step(fs, ints, lane, xy, seg_cos, seg_sin, corridor)
        if tracing:
            tr_f[T_X, tr_n] = x
            tr_f[T_Y, tr_n] = y
            tr_f[T_TH, tr_n] = fs[lane, TH]
            tr_f[T_V_CMD, tr_n] = fs[lane, rl.V_LAW]
            tr_f[T_W_CMD, tr_n] = fs[lane, rl.W_LAW]
            tr_f[T_V, tr_n] = v
            tr_f[T_W, tr_n] = w
            tr_f[T_WR, tr_n] = fs[lane, rl.WC_R]
            tr_f[T_WL, tr_n] = fs[lane, rl.WC_L]
            tr_f[T_XE, tr_n] = fs[lane, U_XE]
            tr_f[T_YE, tr_n] = fs[lane, U_YE]
            tr_f[T_CROSS, tr_n] = cross
            tr_f[rl.T_WRD, tr_n] = wr
            tr_f[rl.T_WLD, tr_n] = wl
            if ODO:
                tr_f[rl.T_XH, tr_n] = fs[lane, rl.XH]
                tr_f[rl.T_YH, tr_n] = fs[lane, rl.YH]
                tr_f[rl.T_THH, tr_n] = fs[lane, rl.THH]
            else:
                tr_f[rl.T_XH, tr_n] = x
                tr_f[rl.T_YH, tr_n] = y
                tr_f[rl.T_THH, tr_n] = fs[lane, TH]
            tr_i[T_RUN, tr_n] = ints[lane, RUN]
            tr_i[T_STEP, tr_n] = step
            tr_i[T_WAYPOINT, tr_n] = ints[lane, K]
            tr_n += 1
        arrived = ints[lane, ARRIVED] != 0
        if arrived or step >= ints[lane, NLIM]:
            finish(fs, ints, lane, out_f, out_i, arrived)
            done[done_n] = ints[lane, RUN]
            done_n += 1
            dead[lane] = 1
            n_dead += 1
            continue
        fs[lane, U_V] = v
        fs[lane, U_W] = w
    # phase C: the true posture update (eq. 2) and the encoders
    for lane in range(m):
        if dead[lane]:
            continue
        step = ints[lane, STEP]
        x, y, th, c, s = posture_update(
            fs[lane, X],
            fs[lane, Y],
            fs[lane, TH],
            fs[lane, C],
            fs[lane, S],
            fs[lane, U_V],
            fs[lane, U_W],
            dt,
            half_dt,
            EXACT,
            n_cos,
            n_sinc,
        )
        if ODO:
            a_r = fs[lane, rl.WD_R] * dt  # the wheels' true rotation over the step, rad
            a_l = fs[lane, rl.WD_L] * dt
            e_r = a_r * fs[lane, rl.SC_R]
            e_l = a_l * fs[lane, rl.SC_L]
            if NOISE and slip > 0.0:
                # slip: σ √|s| mm on a travel of s mm = a r, as wheel angle: σ √|a| / √r rad;
                # one 64-bit draw per step, a uniform value per wheel
                n_r, n_l = rl.uniform_pair(rl.draw(keys[ints[lane, RUN]], step, rl.STREAM_SLIP))
                e_r += slip * math.sqrt(abs(a_r)) * n_r
                e_l += slip * math.sqrt(abs(a_l)) * n_l
            fs[lane, rl.ENC_R] += e_r
            fs[lane, rl.ENC_L] += e_l
        step += 1
        if step & (RENORM_EVERY - 1) == 0:
            c, s = renormalise(c, s)
        fs[lane, X] = x
        fs[lane, Y] = y
        fs[lane, TH] = th
        fs[lane, C] = c
        fs[lane, S] = s
        ints[lane, STEP] = step
        cnt = ints[lane, rl.CNT] + 1
        ints[lane, rl.CNT] = 0 if cnt == every else cnt
    ctl[CTL_TRACE_N] = tr_n
    ctl[CTL_DONE_N] = done_n
    return n_dead
