"""Template of a fused kernel: phase A with the control law compiled in, and the loop over ticks
that calls the robot model's lane phases (:mod:`wpsim.kernel.template_lanes`).

This file is not imported by the simulator. :mod:`wpsim.kernel.build` copies it into the kernel
cache directory, with the blocks between the markers replaced: ``LANES`` by an import of the
robot model's lane module, ``LAWS`` by imports of the laws and :func:`_call_law`, which calls
law number ``law_id`` with its options converted from the float64 array ``lopt``. The six
built-in laws share one such module per robot model (dispatched by ``law_id``); a user's law
has one of its own. The defaults below (the ideal lanes, eq. 8) keep the template a valid module.

Each tick steps every lane in flight once, in the three phases of the lane module (phase A
here, with the law inlined: a call per robot-step would cost more than the law); a finished lane
takes the next waiting run of its queue (continuous batching): a run's result depends only on
its own inputs, never on its lane or its neighbours.
"""

# ruff: noqa: I001 (the blocks between the markers must stay where they are)
import numba

from wpsim.kernel import stages as st

# --- LANES: the generator replaces this block ---
from wpsim.kernel import template_lanes as lanes
# --- end LANES ---

# --- LAWS: the generator replaces this block ---
from wpsim.controllers.kanayama import cross_track_law as _law_source_0

_law_0 = numba.njit(inline="always")(_law_source_0)


@numba.njit(inline="always")
def _call_law(law_id, err, ref, gains, memory, lopt):
    return _law_0(err, ref, gains, memory)


# --- end LAWS ---


@numba.njit(nogil=True, _nrt=False)
def control(fs, ints, mem, glane, dead, m, xy, seg_cos, seg_sin, par, rpar, keys, lopt, law_id):
    """Phase A of lanes [0, m): at each running lane's control update, the controller's inputs
    (:func:`wpsim.kernel.template_lanes.control_inputs`) and the law's command (mm/s, rad/s,
    before any limit), stored for phase B.

    Compiled without numba's reference counting (``_nrt=False``): the kernel allocates nothing,
    and the per-robot array views it hands the law (gains, memory, polyline) would otherwise
    cost two atomic operations each per robot-step (measured: 12 % of the time)."""
    cpar = lanes.control_parameters(par)
    for lane in range(m):
        if dead[lane] or not lanes.due(ints, lane):
            continue
        err, ref = lanes.control_inputs(fs, ints, lane, xy, seg_cos, seg_sin, cpar, rpar, keys)
        v_cmd, w_cmd = _call_law(law_id, err, ref, glane[lane], mem[lane], lopt)
        fs[lane, st.U_V] = v_cmd
        fs[lane, st.U_W] = w_cmd


@numba.njit(cache=True, nogil=True, _nrt=False)
def run(
    fs,
    ints,
    mem,
    glane,
    dead,
    ctl,
    queue,
    queue_args,
    gains,
    geometry,
    par,
    keys,
    rpar,
    lopt,
    law_id,
    out_f,
    out_i,
    done,
    tr_f,
    tr_i,
    errv,
    out_legs,
    bins,
    bin_next,
    max_ticks,
):
    """Step the lanes until something needs Python (the ``ST_*`` codes of
    :mod:`wpsim.kernel.stages`); all state lives in the arrays, so the next call resumes.

    ``queue_args`` = (prow, x0, y0, th0, c0, s0, nlim), the runs' inputs; ``geometry`` = (xy,
    seg_cos, seg_sin, count), the padded polylines (:class:`wpsim.kernel.engine.Runs`);
    ``out_legs`` the runs' per-leg sums (``LG_*`` of :mod:`wpsim.kernel.stages`), or no rows;
    ``bins``/``bin_next`` the store of their |T| bins (:func:`wpsim.kernel.template_lanes.
    bin_sample`)."""
    xy, seg_cos, seg_sin, _count = geometry
    tracing = tr_f.shape[1] > 0
    with_legs = out_legs.shape[0] > 0
    logged = tracing or with_legs
    ticks = 0
    if ctl[st.CTL_Q_NEXT] < ctl[st.CTL_Q_END]:
        ctl[st.CTL_DEAD] = lanes.refill(
            fs, ints, mem, glane, dead, ctl, queue, queue_args, gains, geometry, keys, rpar
        )
    while True:
        m = ctl[st.CTL_M]
        if (
            ctl[st.CTL_DEAD] > 0
            and ctl[st.CTL_MORE] != 0
            and ctl[st.CTL_Q_NEXT] == ctl[st.CTL_Q_END]
        ):
            return st.ST_NEED_WORK
        if m == 0:
            return st.ST_IDLE
        if ticks >= max_ticks:
            return st.ST_TICKS
        if tracing and ctl[st.CTL_TRACE_N] + m > tr_f.shape[1]:
            return st.ST_TRACE_FULL
        if ctl[st.CTL_DONE_N] + m > done.shape[0]:
            return st.ST_DONE_FULL
        if with_legs and ctl[st.CTL_BIN_N] < m:
            return st.ST_BINS_FULL
        control(fs, ints, mem, glane, dead, m, xy, seg_cos, seg_sin, par, rpar, keys, lopt, law_id)
        if logged:
            n_dead = lanes.act(
                fs, ints, dead, ctl, m, xy, seg_cos, seg_sin, par, rpar, out_f, out_i, done,
                tr_f, tr_i, errv, out_legs, bins, bin_next,
            )  # fmt: skip
        else:
            n_dead = lanes.act(
                fs, ints, dead, ctl, m, xy, seg_cos, seg_sin, par, rpar, out_f, out_i, done,
                None, None, errv, None, None, None,
            )  # fmt: skip
        if n_dead < 0:
            return st.ST_ERROR
        lanes.advance(fs, ints, dead, m, par, rpar, keys)
        lanes.end_of_tick(
            fs, ints, mem, glane, dead, ctl, n_dead, queue, queue_args, gains, geometry, keys, rpar
        )
        ticks += 1
