"""Random sharp-turn polylines for a whole range of seeds at once, the same bits as
:func:`wpsim.paths.random_polylines` drawn with ``numpy.random.default_rng(seed)`` seed by seed.

A sweep's random scenario draws polyline k with ``numpy.random.default_rng(k)``. Building one
``Generator`` per seed costs ~16 µs (its ``SeedSequence``) and drawing the polyline through
numpy's Python API and :class:`~wpsim.paths.Polyline` ~300 µs on the development VM: more than
simulating the run. So :func:`random_waypoints` reproduces, for an array of seeds in one
compiled call, exactly what numpy does:

- ``SeedSequence(seed)``'s entropy pool (the seed's 32-bit words hashed, pool size 4) and
  ``generate_state(4, uint64)`` (O'Neill's ``seed_seq``-style hash mix, numpy's constants);
- ``PCG64``'s seeding from those four words (``pcg64_srandom_r``: the 128-bit LCG stepped, the
  initial state added, stepped again) and its XSL-RR output; 128-bit arithmetic on two uint64;
- the draws of :func:`~wpsim.paths.random_polylines` in its order: ``integers(lo, hi + 1)``
  (Lemire's bounded method on 32-bit words, ``buffered_bounded_lemire_uint32``, through the
  bit generator's 32-bit buffer), ``uniform`` twice (53-bit doubles, ``low + range · u``) and
  ``choice([-1, 1], size)`` (``integers(0, 2, size)``);

then the geometry with the same numpy operations (``radians``, cumulative sums, :mod:`wpsim.
kernel.fmath`'s libm ``cos``/``sin``). ``tests/sweep/test_draw.py`` checks it against numpy's
``default_rng`` and :func:`wpsim.paths.random_polylines` on thousands of seeds of every
shipped spec and on odd ones.
"""

from __future__ import annotations

import numba
import numpy as np

from wpsim.kernel import fmath
from wpsim.paths import RandomPolylineSpec

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx)
_INIT_A = _U(0x43B0D7E5)
_MULT_A = _U(0x931E8875)
_INIT_B = _U(0x8B51F9DD)
_MULT_B = _U(0x58F38DED)
_MIX_L = _U(0xCA01F9DD)
_MIX_R = _U(0x4973F715)
_POOL = 4
# PCG64's 128-bit multiplier (high, low words)
_MUL_HI = _U(2549297995355413924)
_MUL_LO = _U(4865540595714422341)


@numba.njit(inline="always")
def _hashmix(value, h):
    """(hashed value, next hash constant), uint32 arithmetic in uint64."""
    value = (value ^ h) & _M32
    h = (h * _MULT_A) & _M32
    value = (value * h) & _M32
    value ^= value >> _U(16)
    return value, h


@numba.njit(inline="always")
def _mix(x, y):
    r = (_MIX_L * x - _MIX_R * y) & _M32
    return r ^ (r >> _U(16))


@numba.njit(inline="always")
def _mulhi(a, b):
    """The high 64 bits of the 128-bit product of two uint64."""
    a_lo = a & _M32
    a_hi = a >> _U(32)
    b_lo = b & _M32
    b_hi = b >> _U(32)
    lo_lo = a_lo * b_lo
    hi_lo = a_hi * b_lo
    lo_hi = a_lo * b_hi
    hi_hi = a_hi * b_hi
    cross = (lo_lo >> _U(32)) + (hi_lo & _M32) + lo_hi
    return hi_hi + (hi_lo >> _U(32)) + (cross >> _U(32))


@numba.njit(inline="always")
def _step(s_hi, s_lo, i_hi, i_lo):
    """One step of PCG64's 128-bit LCG: state · multiplier + increment (mod 2^128)."""
    lo = s_lo * _MUL_LO
    hi = _mulhi(s_lo, _MUL_LO) + s_hi * _MUL_LO + s_lo * _MUL_HI
    new_lo = lo + i_lo
    carry = _U(1) if new_lo < lo else _U(0)
    return hi + i_hi + carry, new_lo


@numba.njit(inline="always")
def _output(s_hi, s_lo):
    """PCG64's XSL-RR output of a state."""
    x = s_hi ^ s_lo
    rot = s_hi >> _U(58)
    return (x >> rot) | (x << ((_U(64) - rot) & _U(63)))


@numba.njit(cache=True, nogil=True)
def _pcg_states(seeds):
    """(n, 4) uint64 PCG64 states (state high, low, increment high, low) of
    ``default_rng(seed)`` for each of ``seeds`` (n,) uint64."""
    n = seeds.shape[0]
    out = np.empty((n, 4), np.uint64)
    entropy = np.empty(2, np.uint64)
    pool = np.empty(_POOL, np.uint64)
    words = np.empty(2 * 4, np.uint64)
    for r in range(n):
        s = seeds[r]
        n_ent = 1
        entropy[0] = s & _M32
        if s >> _U(32):
            entropy[1] = s >> _U(32)
            n_ent = 2
        # SeedSequence.mix_entropy
        h = _INIT_A
        for i in range(_POOL):
            v = entropy[i] if i < n_ent else _U(0)
            pool[i], h = _hashmix(v, h)
        for i_src in range(_POOL):
            for i_dst in range(_POOL):
                if i_src != i_dst:
                    v, h = _hashmix(pool[i_src], h)
                    pool[i_dst] = _mix(pool[i_dst], v)
        # (no entropy beyond the pool's four words: a seed has at most two)
        # SeedSequence.generate_state(4, uint64): eight 32-bit words, two per uint64
        h = _INIT_B
        for i in range(8):
            v = pool[i % _POOL]
            v = (v ^ h) & _M32
            h = (h * _MULT_B) & _M32
            v = (v * h) & _M32
            v ^= v >> _U(16)
            words[i] = v
        init_hi = words[0] | (words[1] << _U(32))
        init_lo = words[2] | (words[3] << _U(32))
        seq_hi = words[4] | (words[5] << _U(32))
        seq_lo = words[6] | (words[7] << _U(32))
        # pcg64_srandom_r: inc = (initseq << 1) | 1; step; state += initstate; step
        i_hi = (seq_hi << _U(1)) | (seq_lo >> _U(63))
        i_lo = (seq_lo << _U(1)) | _U(1)
        s_hi, s_lo = _step(_U(0), _U(0), i_hi, i_lo)
        lo = s_lo + init_lo
        s_hi = s_hi + init_hi + (_U(1) if lo < s_lo else _U(0))
        s_lo = lo
        s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
        out[r, 0] = s_hi
        out[r, 1] = s_lo
        out[r, 2] = i_hi
        out[r, 3] = i_lo
    return out


@numba.njit(cache=True, nogil=True)
def _draw(states, n_lo, n_hi, len_lo, len_range, turn_lo, turn_range, m_max):
    """The raw draws of :func:`wpsim.paths.random_polylines` for one polyline per state:
    (count (n,), lengths (n, m_max − 1), turns in degrees with their signs (n, m_max − 2))."""
    n = states.shape[0]
    count = np.empty(n, np.int64)
    lengths = np.zeros((n, max(m_max - 1, 1)))
    turns = np.zeros((n, max(m_max - 2, 1)))
    signs = np.zeros((n, max(m_max - 2, 1)))
    rng_m = _U(n_hi - n_lo)
    for r in range(n):
        s_hi = states[r, 0]
        s_lo = states[r, 1]
        i_hi = states[r, 2]
        i_lo = states[r, 3]
        has32 = False
        buf32 = _U(0)
        # integers(n_lo, n_hi + 1): Lemire's method on 32-bit words
        m = n_lo
        if rng_m != _U(0):
            excl = rng_m + _U(1)
            # next32
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            z = _output(s_hi, s_lo)
            has32 = True
            buf32 = z >> _U(32)
            prod = (z & _M32) * excl
            left = prod & _M32
            if left < excl:
                threshold = (_M32 - rng_m) % excl
                while left < threshold:
                    if has32:
                        w = buf32
                        has32 = False
                    else:
                        s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
                        z = _output(s_hi, s_lo)
                        has32 = True
                        buf32 = z >> _U(32)
                        w = z & _M32
                    prod = w * excl
                    left = prod & _M32
            m = n_lo + np.int64(prod >> _U(32))
        count[r] = m
        # uniform(segment_length, size=m - 1), uniform(turn_deg, size=m - 2): 53-bit doubles
        for j in range(m - 1):
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            u = np.float64(_output(s_hi, s_lo) >> _U(11)) * (1.0 / 9007199254740992.0)
            lengths[r, j] = len_lo + len_range * u
        for j in range(m - 2):
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            u = np.float64(_output(s_hi, s_lo) >> _U(11)) * (1.0 / 9007199254740992.0)
            turns[r, j] = turn_lo + turn_range * u
        # choice([-1, 1], size=m - 2) = integers(0, 2, size): Lemire with rng 1 (no rejection:
        # its threshold is 0), the top bit of each 32-bit word
        for j in range(m - 2):
            if has32:
                w = buf32
                has32 = False
            else:
                s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
                z = _output(s_hi, s_lo)
                has32 = True
                buf32 = z >> _U(32)
                w = z & _M32
            signs[r, j] = 1.0 if (w * _U(2)) >> _U(32) else -1.0
    return count, lengths, turns, signs


def random_waypoints(seeds: np.ndarray, spec: RandomPolylineSpec) -> tuple[np.ndarray, np.ndarray]:
    """The waypoints of ``paths.random_polylines(1, numpy.random.default_rng(seed), spec)[0]``
    for each of ``seeds`` ((n,) integers ≥ 0, < 2^64), bit for bit: (xy, count), xy (n, M, 2)
    mm with each polyline's last waypoint repeated past its end (M the most waypoints drawn),
    count (n,) its waypoints."""
    seeds = np.ascontiguousarray(seeds, dtype=np.uint64)
    n_lo, n_hi = (int(v) for v in spec.n_waypoints)
    a, b = (float(v) for v in spec.segment_length)
    c, d = (float(v) for v in spec.turn_deg)
    count, lengths, turns_deg, signs = _draw(
        _pcg_states(seeds), n_lo, n_hi, a, b - a, c, d - c, n_hi
    )
    n = seeds.shape[0]
    m = int(count.max()) if n else 2
    # the geometry of random_polylines, the same numpy operations on the padded rows
    turns = np.radians(turns_deg[:, : max(m - 2, 0)])
    turns *= signs[:, : max(m - 2, 0)]
    heading = np.zeros((n, max(m - 1, 1)))
    heading[:, 1:] = np.cumsum(turns, axis=1)
    steps = np.empty((n, m - 1, 2))
    steps[:, :, 0] = lengths[:, : m - 1] * fmath.cos(heading[:, : m - 1])
    steps[:, :, 1] = lengths[:, : m - 1] * fmath.sin(heading[:, : m - 1])
    xy = np.zeros((n, m, 2))
    xy[:, 1:] = np.cumsum(steps, axis=1)
    # past a polyline's end: its last waypoint (PathBatch's padding)
    last = xy[np.arange(n), count - 1]
    past = np.arange(m)[None, :] >= count[:, None]
    xy[past] = np.repeat(last, m - count, axis=0)
    return xy, count
