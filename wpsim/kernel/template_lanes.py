"""Template of a robot model's lane module: every stage of a step but the control law, written
once, for the ideal robot and the realistic one (issue 21).

:mod:`wpsim.kernel.build` copies this file into the kernel cache directory twice, with ``REAL``
set to False (the paper's ideal robot) and to True (:mod:`wpsim.realism`: control period, latency,
actuators, encoders, odometry and fixes), so that numba's on-disk cache applies to each (a module
global is a compile-time constant: the realistic code is not compiled into the ideal module).
Every other switch is a run-time value: the integrator (``par[P_EXACT]``), the odometry, the
fixes and the noise (``rpar[R_ODO]``, ``rpar[R_FIXES]``, ``rpar[R_NOISE]``).

A step of the lanes [0, m) runs in three phases over the lanes, each a loop of its own (measured:
shorter loop bodies let the processor overlap more robots' dependency chains):

A. **control** (:func:`control_inputs`, then the law): at a control update, the pose the
   controller sees (the true pose, or odometry by eq. 2 and the EKF's fixes), the waypoint
   selector (eq. 11), the errors (eq. 3, 4, 9, 10), then the law's command. The law is called
   by the fused kernel (:mod:`wpsim.kernel.template_fused`, the law compiled in) or, for a
   batched controller, from Python between :func:`before` and :func:`after`;
B. **actuation and accounting** (:func:`act`): at a control update the
   soft limits, eq. 7 and the wheel clip (and the latency FIFO); every step the actuators, eq. 5,
   the metric sums and the safety metrics on the true pose, and for a logged simulation the
   per-leg sums and the trace row; the end of a run;
C. **integration** (:func:`advance`): the posture update (eq. 2) of the lanes still running, and
   the encoders.

Then :func:`end_of_tick`: continuous batching (a finished lane takes the next waiting run of its
queue) and compaction. No decision looks at more than one lane, so a robot's result cannot depend
on its neighbours (issue 16); a dead lane's stale values (even a NaN) are never read.
"""

import math

import numba

from wpsim.kernel import safety
from wpsim.kernel import stages as st
from wpsim.kernel.records import Ref

# --- MODEL: the generator replaces this block ---
REAL = False
# --- end MODEL ---

# Rows of the batched path's float scratch ``tf`` (TrackingError, then Reference) and int
# scratch ``ti`` (k, last index, path row, at a control update).
E_XE, E_YE, E_COSE, E_SINE, E_CROSS, E_DIST, E_X, E_Y, E_CH, E_SH = range(10)
R_WX, R_WY, R_CPHI, R_SPHI = range(10, 14)
N_TF = 14
R_K, R_LAST, R_PROW, R_DUE = range(4)
N_TI = 4


@numba.njit(inline="always")
def due(ints, lane):
    """Whether the lane's robot is at a control update (every step for the ideal robot)."""
    if REAL:
        return ints[lane, st.CNT] == 0
    return True


@numba.njit(cache=True, nogil=True, _nrt=False)
def estimate(fs, ints, lane, exact, rpar, keys):
    """The pose the controller sees at a control update of a realistic robot, (x, y, cos θ,
    sin θ): the true pose, or (``rpar[R_ODO]``) the odometry's estimate, first advanced by eq. 2
    from the encoder ticks counted since the last update (with the EKF's prediction, and its
    update when a fix has arrived, ``rpar[R_FIXES]``).

    Not inlined: it runs once per control period, and as a function of its own it is compiled
    once per machine instead of into every fused kernel (measured: 22 → 8 s of CPU to compile
    the built-ins' realistic phase A, under load)."""
    if rpar[st.R_ODO] == 0.0:
        return fs[lane, st.X], fs[lane, st.Y], fs[lane, st.C], fs[lane, st.S]
    step = ints[lane, st.STEP]
    if step > 0:
        ticks_per_rad = rpar[st.R_TICKS_PER_RAD]
        tick_rad = rpar[st.R_TICK_RAD]
        radius = rpar[st.R_RADIUS]
        # eq. 2 dead reckoning from the ticks counted since the last update
        if ticks_per_rad > 0.0:
            q_r = math.floor(fs[lane, st.ENC_R] * ticks_per_rad) * tick_rad
            q_l = math.floor(fs[lane, st.ENC_L] * ticks_per_rad) * tick_rad
        else:
            q_r = fs[lane, st.ENC_R]
            q_l = fs[lane, st.ENC_L]
        s_r = (q_r - fs[lane, st.LAST_R]) * radius
        s_l = (q_l - fs[lane, st.LAST_L]) * radius
        fs[lane, st.LAST_R] = q_r
        fs[lane, st.LAST_L] = q_l
        # eq. 2 over the period (the chosen integrator), its turn by Taylor or libm
        odo_ncos = int(rpar[st.R_ODO_NCOS])
        odo_nsinc = int(rpar[st.R_ODO_NSINC])
        fixes = rpar[st.R_FIXES] != 0.0
        ch = fs[lane, st.CH]
        sh = fs[lane, st.SH]
        d_th = (s_r - s_l) / rpar[st.R_TRACK]
        half = 0.5 * d_th
        ca, sc = st.cos_sinc(half, odo_ncos, odo_nsinc)
        cm, sm = st.rotate(ch, sh, ca, sc * half)  # mid-period heading
        ds = 0.5 * (s_r + s_l)
        if fixes:
            st.ekf_predict(fs, lane, cm, sm, s_r, s_l, rpar)
        if exact:  # the chord ds sinc(Δθ/2) along the mid-period heading
            u = ds * sc
            fs[lane, st.XH] += cm * u
            fs[lane, st.YH] += sm * u
            ch, sh = st.rotate(cm, sm, ca, sc * half)
        else:  # forward Euler: along the heading at the period's start
            fs[lane, st.XH] += ch * ds
            fs[lane, st.YH] += sh * ds
            ca2, sc2 = st.cos_sinc(d_th, odo_ncos, odo_nsinc)
            ch, sh = st.rotate(ch, sh, ca2, sc2 * d_th)
        norm = 1.0 / math.sqrt(ch * ch + sh * sh)  # (libm's hypot is slower)
        ch *= norm
        sh *= norm
        fs[lane, st.THH] += d_th
        fs[lane, st.CH] = ch
        fs[lane, st.SH] = sh
        # fixes arrive every 1/fix_rate s; the latest is fused at this update
        n_fix = math.floor(step * rpar[st.R_FIX_PER_STEP] + 1e-9) if fixes else 0.0
        if fixes and n_fix > fs[lane, st.FIX_N]:
            fs[lane, st.FIX_N] = n_fix
            key = keys[ints[lane, st.RUN]]
            n1 = st.irwin_hall(st.draw(key, step, st.STREAM_FIX_A))
            n2 = st.irwin_hall(st.draw(key, step, st.STREAM_FIX_B))
            n3 = st.irwin_hall(st.draw(key, step, st.STREAM_FIX_C))
            st.ekf_update(
                fs,
                lane,
                fs[lane, st.X] + rpar[st.R_FIX_XY] * n1,
                fs[lane, st.Y] + rpar[st.R_FIX_XY] * n2,
                fs[lane, st.TH] + rpar[st.R_FIX_TH] * n3,
                rpar[st.R_FIX_XY] * rpar[st.R_FIX_XY],
                rpar[st.R_FIX_TH] * rpar[st.R_FIX_TH],
            )
    return fs[lane, st.XH], fs[lane, st.YH], fs[lane, st.CH], fs[lane, st.SH]


@numba.njit(inline="always")
def control_parameters(par):
    """What :func:`control_inputs` reads of ``par`` (read once per tick, not per lane: the
    compiler cannot tell that the lanes' stores leave ``par`` alone)."""
    return (
        par[st.P_TOL2],
        par[st.P_V_R],
        par[st.P_W_R],
        par[st.P_V_MIN],
        par[st.P_V_MAX],
        par[st.P_W_MAX],
        par[st.P_DT],
        par[st.P_EXACT] != 0.0,
    )


@numba.njit(inline="always")
def control_inputs(fs, ints, lane, xy, seg_cos, seg_sin, cpar, rpar, keys):
    """Stages 1–2 of a lane at a control update: the pose the controller sees, the selector
    (eq. 11) and the errors (eq. 3, 4, 9, 10), with ``cpar`` = :func:`control_parameters`.
    Stores the selector's state and the errors the trace shows; returns the law's
    (:class:`~wpsim.kernel.records.Err`, :class:`~wpsim.kernel.records.Ref`)."""
    tol2, v_r, w_r, v_min, v_max, w_max, dt, exact = cpar
    if REAL:
        x, y, c, s = estimate(fs, ints, lane, exact, rpar, keys)
    else:
        x = fs[lane, st.X]
        y = fs[lane, st.Y]
        c = fs[lane, st.C]
        s = fs[lane, st.S]
    p = ints[lane, st.PROW]
    last = ints[lane, st.LAST]
    k, wx, wy, cphi, sphi, dx, dy, d2, arrived = st.select_waypoint(
        xy,
        seg_cos,
        seg_sin,
        p,
        ints[lane, st.K],
        last,
        x,
        y,
        fs[lane, st.WX],
        fs[lane, st.WY],
        fs[lane, st.CPHI],
        fs[lane, st.SPHI],
        tol2,
    )
    err = st.tracking_error(x, y, c, s, cphi, sphi, dx, dy, d2)
    ref = Ref(wx, wy, cphi, sphi, k, last, v_r, w_r, v_min, v_max, w_max, dt, xy[p])
    ints[lane, st.K] = k
    ints[lane, st.ARRIVED] = 1 if arrived else 0
    fs[lane, st.WX] = wx
    fs[lane, st.WY] = wy
    fs[lane, st.CPHI] = cphi
    fs[lane, st.SPHI] = sphi
    fs[lane, st.U_XE] = err.x_e
    fs[lane, st.U_YE] = err.y_e
    return err, ref


@numba.njit(inline="always")
def actuation_parameters(par, rpar):
    """What :func:`actuate` reads of ``par`` and ``rpar`` (read once per tick)."""
    return (
        par[st.P_V_MIN],
        par[st.P_V_MAX],
        par[st.P_W_MAX],
        par[st.P_A_V],
        par[st.P_A_W],
        par[st.P_B_V],
        par[st.P_B_W],
        par[st.P_WHEEL_MAX],
        rpar[st.R_DEADBAND],
        rpar[st.R_LAG],
        rpar[st.R_DW_MAX],
        int(rpar[st.R_LAT]),
    )


@numba.njit(inline="always")
def _command(fs, ints, lane, apar):
    """A realistic robot's control update: soft limits, eq. 7 and the wheel clip of the law's
    command, then the latency FIFO (the command of L updates ago reaches the motors; 0 before
    the first)."""
    v_min, v_max, w_max, a_v, a_w, b_v, b_w, wheel_max, _, _, _, lat = apar
    v_cmd = fs[lane, st.U_V]
    w_cmd = fs[lane, st.U_W]
    v_c, w_c = st.soft_limits(v_cmd, w_cmd, v_min, v_max, w_max)
    _, _, wr_c, wl_c, clipped = st.wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
    fs[lane, st.WC_R] = wr_c
    fs[lane, st.WC_L] = wl_c
    fs[lane, st.SAT_H] = 1.0 if (v_c != v_cmd or w_c != w_cmd or clipped) else 0.0
    if lat > 0:
        j = ints[lane, st.SLOT]
        slot = st.FIFO + 2 * j
        fs[lane, st.U_R] = fs[lane, slot]
        fs[lane, st.U_L] = fs[lane, slot + 1]
        fs[lane, slot] = wr_c
        fs[lane, slot + 1] = wl_c
        ints[lane, st.SLOT] = j + 1 if j + 1 < lat else 0
    else:
        fs[lane, st.U_R] = wr_c
        fs[lane, st.U_L] = wl_c


@numba.njit(inline="always")
def actuate(fs, ints, lane, apar):
    """Stages 4–5 of a lane: the applied (v, ω) of the law's command. Ideal: soft limits, eq. 7,
    the wheel clip and eq. 5. Realistic: at a control update the command (:func:`_command`),
    every step each wheel's actuator (deadband, lag, acceleration limit) and eq. 5 of the
    delivered wheel speeds. ``apar`` = :func:`actuation_parameters`.

    Returns (v, ω, commanded right and left wheel speeds, delivered ones, saturated)."""
    v_min, v_max, w_max, a_v, a_w, b_v, b_w, wheel_max, deadband, lag, dw_max, _ = apar
    if REAL:
        if ints[lane, st.CNT] == 0:
            _command(fs, ints, lane, apar)
        wr = st.actuator(fs[lane, st.U_R], fs[lane, st.WD_R], deadband, lag, dw_max)
        wl = st.actuator(fs[lane, st.U_L], fs[lane, st.WD_L], deadband, lag, dw_max)
        fs[lane, st.WD_R] = wr
        fs[lane, st.WD_L] = wl
        v = b_v * (wr + wl)  # eq. 5 of the delivered wheel speeds
        w = b_w * (wr - wl)
        return v, w, fs[lane, st.WC_R], fs[lane, st.WC_L], wr, wl, fs[lane, st.SAT_H] != 0.0
    v_cmd = fs[lane, st.U_V]
    w_cmd = fs[lane, st.U_W]
    v_c, w_c = st.soft_limits(v_cmd, w_cmd, v_min, v_max, w_max)
    v, w, wr, wl, clipped = st.wheels(v_c, w_c, a_v, a_w, b_v, b_w, wheel_max)
    return v, w, wr, wl, wr, wl, v_c != v_cmd or w_c != w_cmd or clipped


@numba.njit(inline="always")
def trace_row(tr_f, tr_i, n, fs, ints, lane, step, v, w, wr_c, wl_c, wr_d, wl_d, cross, odo, level):
    """Write the lane's trace row ``n`` (rows :data:`wpsim.kernel.stages.T_X` …): the int rows,
    and the float rows of ``level`` (``TRACE_ALL``, ``TRACE_POSE``: x, y, θ and T,
    ``TRACE_CROSS``: T)."""
    tr_i[st.T_RUN, n] = ints[lane, st.RUN]
    tr_i[st.T_STEP, n] = step
    tr_i[st.T_WAYPOINT, n] = ints[lane, st.K]
    tr_i[st.T_TICK, n] = ints[lane, st.START_TICK] + step
    tr_f[st.T_CROSS, n] = cross
    if level == st.TRACE_CROSS:
        return
    x = fs[lane, st.X]
    y = fs[lane, st.Y]
    tr_f[st.T_X, n] = x
    tr_f[st.T_Y, n] = y
    tr_f[st.T_TH, n] = fs[lane, st.TH]
    if level == st.TRACE_POSE:
        return
    tr_f[st.T_V_CMD, n] = fs[lane, st.U_V]
    tr_f[st.T_W_CMD, n] = fs[lane, st.U_W]
    tr_f[st.T_V, n] = v
    tr_f[st.T_W, n] = w
    tr_f[st.T_WR, n] = wr_c
    tr_f[st.T_WL, n] = wl_c
    tr_f[st.T_XE, n] = fs[lane, st.U_XE]
    tr_f[st.T_YE, n] = fs[lane, st.U_YE]
    if REAL:
        tr_f[st.T_WRD, n] = wr_d
        tr_f[st.T_WLD, n] = wl_d
        if odo:
            tr_f[st.T_XH, n] = fs[lane, st.XH]
            tr_f[st.T_YH, n] = fs[lane, st.YH]
            tr_f[st.T_THH, n] = fs[lane, st.THH]
        else:
            tr_f[st.T_XH, n] = x
            tr_f[st.T_YH, n] = y
            tr_f[st.T_THH, n] = fs[lane, st.TH]


@numba.njit(inline="always")
def bin_sample(ints, lane, ctl, bins, bin_next, a):
    """Append the bin of |T| = ``a`` (:func:`wpsim.kernel.stages.hist_bin`) to the lane's run's
    bins in the store ``bins`` (chunks of BIN_CHUNK uint16, linked by ``bin_next``; a new chunk
    from the free list ``ctl[CTL_BIN_FREE]``, which the caller keeps long enough)."""
    fill = ints[lane, st.BIN_FILL]
    tail = ints[lane, st.BIN_TAIL]
    if fill == st.BIN_CHUNK:
        c = ctl[st.CTL_BIN_FREE]
        ctl[st.CTL_BIN_FREE] = bin_next[c]
        ctl[st.CTL_BIN_N] -= 1
        bin_next[c] = -1
        if tail < 0:
            ints[lane, st.BIN_HEAD] = c
        else:
            bin_next[tail] = c
        ints[lane, st.BIN_TAIL] = c
        tail = c
        fill = 0
    bins[tail, fill] = st.hist_bin(a)
    ints[lane, st.BIN_FILL] = fill + 1


@numba.njit(inline="always")
def leg_sample(out_legs, r, g, step, a, cross, v, dw, v_r, saturated, safe):
    """Add the lane's sample to row g of its run's per-leg sums (``out_legs[r]``, the
    ``LG_*`` columns of :mod:`wpsim.kernel.stages`): |T| = ``a``, T, v, |ω − ω_prev| = ``dw``
    (from the second sample on), and ``safe``, what :func:`wpsim.kernel.safety.step` returned
    (the turn's maxima go to row ``turn``). The same values, added in the same order, as the
    run's sums."""
    d, stepped, d_prev, outside, moved, turn, where = safe
    n = out_legs[r, g, st.LG_SAMPLES]
    if n == 0.0:
        out_legs[r, g, st.LG_FIRST] = step
    out_legs[r, g, st.LG_SAMPLES] = n + 1.0
    out_legs[r, g, st.LG_LAST] = step
    out_legs[r, g, st.LG_ABS_T] += a
    out_legs[r, g, st.LG_SQ_T] += cross * cross
    out_legs[r, g, st.LG_MAX_T] = max(out_legs[r, g, st.LG_MAX_T], a)
    out_legs[r, g, st.LG_ABS_DV] += abs(v - v_r)
    if step > 0:
        out_legs[r, g, st.LG_EFFORT] += dw
    if saturated:
        out_legs[r, g, st.LG_SAT] += 1.0
    out_legs[r, g, st.LG_MAX_D] = max(out_legs[r, g, st.LG_MAX_D], d)
    if stepped:
        out_legs[r, g, st.LG_SUM_D] += d_prev
        if outside:
            out_legs[r, g, st.LG_OUT_N] += 1.0
            out_legs[r, g, st.LG_OUT_D] += moved
    if where > 0:
        out_legs[r, turn, st.LG_CUT] = max(out_legs[r, turn, st.LG_CUT], d)
    elif where < 0:
        out_legs[r, turn, st.LG_OVER] = max(out_legs[r, turn, st.LG_OVER], d)


@numba.njit(cache=True, nogil=True, _nrt=False)
def act(
    fs,
    ints,
    dead,
    ctl,
    m,
    xy,
    seg_cos,
    seg_sin,
    par,
    rpar,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    out_legs,
    bins,
    bin_next,
):
    """Phase B of lanes [0, m): the lanes finished after it, or −1 for a non-finite command
    (lane in ``ctl[CTL_ERR_LANE]``, the command in ``errv``).

    ``tr_f``, ``tr_i``, ``out_legs``, ``bins`` and ``bin_next`` are arrays for a logged
    simulation (the trace rows, at ``ctl[CTL_TRACE_LEVEL]``, when the trace buffer has columns,
    for the samples ``ctl[CTL_ROW_STEPS]`` and ``ctl[CTL_ROW_TICKS]`` select; the per-leg sums
    and every sample's |T| bin when ``out_legs`` has rows) and None otherwise: numba compiles
    one specialisation of each kind, and prunes the code of the arguments that are None before
    compiling the other (so the unlogged phase B, what plain simulations run, is the shortest
    loop body and costs no compile time for the logging)."""
    v_r = par[st.P_V_R]
    corridor = par[st.P_CORRIDOR]
    with_safety = par[st.P_SAFETY] != 0.0
    odo = rpar[st.R_ODO] != 0.0
    apar = actuation_parameters(par, rpar)
    tracing = False
    legs = False
    if tr_f is not None:
        tracing = tr_f.shape[1] > 0
    if out_legs is not None:
        legs = out_legs.shape[0] > 0
    level = ctl[st.CTL_TRACE_LEVEL]
    row_steps = ctl[st.CTL_ROW_STEPS]
    row_ticks = ctl[st.CTL_ROW_TICKS]
    tick = ctl[st.CTL_TICK]
    tr_n = ctl[st.CTL_TRACE_N]
    done_n = ctl[st.CTL_DONE_N]
    n_dead = 0
    for lane in range(m):
        if dead[lane]:
            n_dead += 1
            continue
        if due(ints, lane):
            v_cmd = fs[lane, st.U_V]
            w_cmd = fs[lane, st.U_W]
            if not (math.isfinite(v_cmd) and math.isfinite(w_cmd)):
                errv[0] = v_cmd
                errv[1] = w_cmd
                ctl[st.CTL_ERR_LANE] = lane
                return -1
        step = ints[lane, st.STEP]
        v, w, wr_c, wl_c, wr_d, wl_d, saturated = actuate(fs, ints, lane, apar)
        # 6. metric sums of this sample, on the true pose: T against the active segment (eq. 9)
        x = fs[lane, st.X]
        y = fs[lane, st.Y]
        cross = fs[lane, st.CPHI] * (fs[lane, st.WY] - y) - fs[lane, st.SPHI] * (
            fs[lane, st.WX] - x
        )
        dw = abs(w - fs[lane, st.W_PREV])  # (read by the per-leg sums only)
        st.accumulate(fs, lane, step, cross, v, w, v_r, saturated)
        safe = (0.0, False, 0.0, False, 0.0, 0, 0)
        if with_safety:
            safe = safety.step(fs, ints, lane, xy, seg_cos, seg_sin, corridor)
        if out_legs is not None and legs:
            leg_sample(
                out_legs, ints[lane, st.RUN], ints[lane, st.K] - 1, step, abs(cross), cross, v,
                dw, v_r, saturated, safe,
            )  # fmt: skip
            bin_sample(ints, lane, ctl, bins, bin_next, abs(cross))
        if (
            tr_f is not None
            and tracing
            and (
                (row_steps > 0 and step % row_steps == 0)
                or (row_ticks > 0 and tick % row_ticks == 0)
            )
        ):
            trace_row(
                tr_f,
                tr_i,
                tr_n,
                fs,
                ints,
                lane,
                step,
                v,
                w,
                wr_c,
                wl_c,
                wr_d,
                wl_d,
                cross,
                odo,
                level,
            )
            tr_n += 1
        # end of run: arrived (the robot believes it has), or the step limit
        arrived = ints[lane, st.ARRIVED] != 0
        if arrived or step >= ints[lane, st.NLIM]:
            st.finish(fs, ints, lane, out_f, out_i, arrived)
            done[done_n] = ints[lane, st.RUN]
            done_n += 1
            dead[lane] = 1
            n_dead += 1
            continue
        fs[lane, st.V_APP] = v
        fs[lane, st.W_APP] = w
    ctl[st.CTL_TRACE_N] = tr_n
    ctl[st.CTL_DONE_N] = done_n
    return n_dead


@numba.njit(inline="always")
def integration_parameters(par, rpar):
    """What :func:`integrate` reads of ``par`` and ``rpar`` (read once per tick)."""
    return (
        par[st.P_DT],
        par[st.P_HALF_DT],
        par[st.P_EXACT] != 0.0,
        int(par[st.P_N_COS]),
        int(par[st.P_N_SINC]),
        rpar[st.R_ODO] != 0.0,
        rpar[st.R_NOISE] != 0.0,
        rpar[st.R_SLIP],
        int(rpar[st.R_EVERY]),
    )


@numba.njit(inline="always")
def integrate(fs, ints, lane, ipar, keys):
    """Stage 7 of a running lane: the posture update (eq. 2, the chosen integrator) with the
    applied (v, ω); a realistic robot's encoders (its wheels' true rotation, with the run's scale
    error and slip noise) and its control-update countdown. ``ipar`` =
    :func:`integration_parameters`."""
    dt, half_dt, exact, n_cos, n_sinc, odo, noise, slip, every = ipar
    x, y, th, c, s = st.posture_update(
        fs[lane, st.X],
        fs[lane, st.Y],
        fs[lane, st.TH],
        fs[lane, st.C],
        fs[lane, st.S],
        fs[lane, st.V_APP],
        fs[lane, st.W_APP],
        dt,
        half_dt,
        exact,
        n_cos,
        n_sinc,
    )
    step = ints[lane, st.STEP]
    if REAL:
        if odo:
            a_r = fs[lane, st.WD_R] * dt  # the wheels' true rotation over the step, rad
            a_l = fs[lane, st.WD_L] * dt
            e_r = a_r * fs[lane, st.SC_R]
            e_l = a_l * fs[lane, st.SC_L]
            if noise and slip > 0.0:
                # slip: σ √|s| mm on a travel of s mm = a r, as wheel angle: σ √|a| / √r rad;
                # one 64-bit draw per step, a uniform value per wheel
                z = st.draw(keys[ints[lane, st.RUN]], step, st.STREAM_SLIP)
                n_r, n_l = st.uniform_pair(z)
                e_r += slip * math.sqrt(abs(a_r)) * n_r
                e_l += slip * math.sqrt(abs(a_l)) * n_l
            fs[lane, st.ENC_R] += e_r
            fs[lane, st.ENC_L] += e_l
        cnt = ints[lane, st.CNT] + 1
        ints[lane, st.CNT] = 0 if cnt == every else cnt
    step += 1
    if step & (st.RENORM_EVERY - 1) == 0:
        c, s = st.renormalise(c, s)
    fs[lane, st.X] = x
    fs[lane, st.Y] = y
    fs[lane, st.TH] = th
    fs[lane, st.C] = c
    fs[lane, st.S] = s
    ints[lane, st.STEP] = step


@numba.njit(cache=True, nogil=True, _nrt=False)
def advance(fs, ints, dead, m, par, rpar, keys):
    """Phase C: :func:`integrate` for the running lanes of [0, m)."""
    ipar = integration_parameters(par, rpar)
    for lane in range(m):
        if dead[lane]:
            continue
        integrate(fs, ints, lane, ipar, keys)


@numba.njit(nogil=True, _nrt=False)
def _start(fs, ints, mem, glane, dead, lane, r, tick, queue_args, gains, geometry, keys, rpar):
    """Start run ``r`` in ``lane`` at tick ``tick`` (its step 0): its start pose (targeting
    waypoint 1), sums, controller memory and gains, and a realistic robot's state
    (:func:`wpsim.kernel.stages.init_real`). Once per run, so not inlined (its two call sites
    would each copy it)."""
    prow, x0, y0, th0, c0, s0, nlim = queue_args
    xy, seg_cos, seg_sin, count = geometry
    st.init_lane(fs, ints, lane, r, prow, x0, y0, th0, c0, s0, nlim, xy, seg_cos, seg_sin, count)
    ints[lane, st.START_TICK] = tick
    if REAL:
        st.init_real(fs, ints, lane, keys[r], rpar, rpar[st.R_NOISE] != 0.0)
    for j in range(mem.shape[1]):
        mem[lane, j] = 0.0
    for j in range(glane.shape[1]):
        glane[lane, j] = gains[r, j]
    dead[lane] = 0


@numba.njit(cache=True, nogil=True, _nrt=False)
def refill(fs, ints, mem, glane, dead, ctl, queue, queue_args, gains, geometry, keys, rpar):
    """Continuous batching: dead lanes of [0, m), then new lanes up to capacity, take the next
    runs of the queue ``queue[ctl[CTL_Q_NEXT]:ctl[CTL_Q_END]]``. Returns the dead lanes left."""
    m = ctl[st.CTL_M]
    q_next = ctl[st.CTL_Q_NEXT]
    q_end = ctl[st.CTL_Q_END]
    tick = ctl[st.CTL_TICK]
    n_dead = 0
    for lane in range(m):
        if not dead[lane]:
            continue
        if q_next == q_end:
            n_dead += 1
            continue
        _start(
            fs, ints, mem, glane, dead, lane, queue[q_next], tick, queue_args, gains, geometry,
            keys, rpar,
        )  # fmt: skip
        q_next += 1
    while m < fs.shape[0] and q_next < q_end:
        _start(
            fs, ints, mem, glane, dead, m, queue[q_next], tick, queue_args, gains, geometry,
            keys, rpar,
        )  # fmt: skip
        q_next += 1
        m += 1
    ctl[st.CTL_M] = m
    ctl[st.CTL_Q_NEXT] = q_next
    return n_dead


@numba.njit(inline="always")
def _compact(fs, ints, mem, glane, dead, ctl):
    """Drop the dead lanes of [0, m), keeping the others in order."""
    m = ctl[st.CTL_M]
    keep = 0
    for lane in range(m):
        if dead[lane]:
            continue
        if keep != lane:
            for j in range(fs.shape[1]):
                fs[keep, j] = fs[lane, j]
            for j in range(ints.shape[1]):
                ints[keep, j] = ints[lane, j]
            for j in range(mem.shape[1]):
                mem[keep, j] = mem[lane, j]
            for j in range(glane.shape[1]):
                glane[keep, j] = glane[lane, j]
            dead[keep] = 0
        keep += 1
    ctl[st.CTL_M] = keep


@numba.njit(cache=True, nogil=True, _nrt=False)
def end_of_tick(
    fs, ints, mem, glane, dead, ctl, n_dead, queue, queue_args, gains, geometry, keys, rpar
):
    """After a tick with ``n_dead`` finished lanes: the clock moves on to the next tick, the
    finished lanes take the next runs of the queue (starting at it); with nothing left to
    start, the finished lanes leave once they are 1/16 of the batch."""
    ctl[st.CTL_TICK] += 1
    if n_dead:
        n_dead = refill(
            fs, ints, mem, glane, dead, ctl, queue, queue_args, gains, geometry, keys, rpar
        )
    m = ctl[st.CTL_M]
    if n_dead and ctl[st.CTL_MORE] == 0 and (n_dead * 16 >= m or n_dead == m):
        _compact(fs, ints, mem, glane, dead, ctl)
        n_dead = 0
    ctl[st.CTL_DEAD] = n_dead


# ------------------------------------------------------------------ the batched path's halves


@numba.njit(cache=True, nogil=True)
def before(fs, ints, dead, m, xy, seg_cos, seg_sin, par, rpar, keys, tf, ti):
    """Phase A of lanes [0, m) for a batched controller, without the law: the errors and the
    reference of every lane at a control update into the rows of ``tf``/``ti`` (the (N,) arrays
    the controller sees; ``ti[R_DUE]`` marks those lanes). Returns their number."""
    cpar = control_parameters(par)
    n_due = 0
    for lane in range(m):
        ti[R_DUE, lane] = 0
        if dead[lane] or not due(ints, lane):
            continue
        err, ref = control_inputs(fs, ints, lane, xy, seg_cos, seg_sin, cpar, rpar, keys)
        tf[E_XE, lane] = err.x_e
        tf[E_YE, lane] = err.y_e
        tf[E_COSE, lane] = err.cos_theta_e
        tf[E_SINE, lane] = err.sin_theta_e
        tf[E_CROSS, lane] = err.cross_track
        tf[E_DIST, lane] = err.distance
        tf[E_X, lane] = err.x
        tf[E_Y, lane] = err.y
        tf[E_CH, lane] = err.cos_heading
        tf[E_SH, lane] = err.sin_heading
        tf[R_WX, lane] = ref.waypoint_x
        tf[R_WY, lane] = ref.waypoint_y
        tf[R_CPHI, lane] = ref.segment_cos
        tf[R_SPHI, lane] = ref.segment_sin
        ti[R_K, lane] = ref.index
        ti[R_LAST, lane] = ref.last_index
        ti[R_PROW, lane] = ints[lane, st.PROW]
        ti[R_DUE, lane] = 1
        n_due += 1
    return n_due


@numba.njit(cache=True, nogil=True)
def after(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    v_cmd,
    w_cmd,
    ti,
    queue,
    queue_args,
    gains,
    geometry,
    par,
    rpar,
    keys,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    out_legs,
    bins,
    bin_next,
):
    """Phases B and C of lanes [0, m) with the batched controller's commands (v_cmd, w_cmd) of
    the lanes at a control update, then refill and compaction. Returns ``ST_ERROR`` for a
    non-finite command (lane in ``ctl[CTL_ERR_LANE]``), else ``ST_IDLE``. The caller makes room
    in the trace buffer, the buffer of completed runs and the bin store for m rows first."""
    m = ctl[st.CTL_M]
    for lane in range(m):
        if ti[R_DUE, lane]:
            fs[lane, st.U_V] = v_cmd[lane]
            fs[lane, st.U_W] = w_cmd[lane]
    xy, seg_cos, seg_sin, _count = geometry
    if tr_f.shape[1] > 0 or out_legs.shape[0] > 0:  # logged
        n_dead = act(
            fs, ints, dead, ctl, m, xy, seg_cos, seg_sin, par, rpar, out_f, out_i, done, tr_f,
            tr_i, errv, out_legs, bins, bin_next,
        )  # fmt: skip
    else:
        n_dead = act(
            fs, ints, dead, ctl, m, xy, seg_cos, seg_sin, par, rpar, out_f, out_i, done, None,
            None, errv, None, None, None,
        )  # fmt: skip
    if n_dead < 0:
        return st.ST_ERROR
    advance(fs, ints, dead, m, par, rpar, keys)
    end_of_tick(
        fs, ints, mem, glane, dead, ctl, n_dead, queue, queue_args, gains, geometry, keys, rpar
    )
    return st.ST_IDLE


@numba.njit(cache=True, nogil=True)
def start(fs, ints, mem, glane, dead, ctl, queue, queue_args, gains, geometry, keys, rpar):
    """Fill the lanes with the first runs of the queue."""
    refill(fs, ints, mem, glane, dead, ctl, queue, queue_args, gains, geometry, keys, rpar)
