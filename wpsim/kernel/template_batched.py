"""Template of the batched path's compiled halves: :mod:`wpsim.kernel.phases` 1 and 3, with
numba's on-disk cache.

For a controller that cannot be compiled (a batched ``command(err, ref, gains, memory)`` on (N,)
arrays, the :class:`wpsim.controllers.base.Controller` protocol), :mod:`wpsim.kernel.engine`
runs a Python loop over steps: :func:`before`, the controller, :func:`after`. The phases are
the fused kernel's, so both paths compute the same numbers. :mod:`wpsim.kernel.build` copies
this file into the kernel cache directory under a name that holds a hash of the kernel sources
(so that numba's cache, keyed by this file alone, never serves code compiled from older phases).
"""

import numba

from wpsim.kernel import phases

N_TF = phases.N_TF
N_TI = phases.N_TI


@numba.njit(cache=True, nogil=True)
def start(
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
    """Fill the lanes with the first runs of the queue."""
    phases.refill(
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


@numba.njit(cache=True, nogil=True)
def before(fs, ints, dead, m, xy, seg_cos, seg_sin, par, tf, ti):
    """Phase 1 (selector, errors) for lanes [0, m)."""
    phases.before(fs, ints, dead, m, xy, seg_cos, seg_sin, par, tf, ti)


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
    """Phase 3 (limits, wheels, sums, posture), refill and compaction."""
    return phases.after(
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
    )
