"""Elementary functions on arrays that give the same bits on every x86-64 CPU (issue 22).

numpy picks a SIMD implementation of ``arctan2``, ``sin``, ``cos``, … at run time from the CPU's
features: on a machine with AVX-512 (numpy's ``X86_V4``/``AVX512_*``) it runs other code than
on one without, and the results differ in the last bit. The paper's gains chatter, so one bit
of a start heading moves eq. 12 by percents. Every value that reaches a result, a log, a digest
or a test therefore comes from here (or from the kernel): loops compiled by numba that call the
C library's scalar function once per value, as the kernel itself does, so a value computed
here equals the kernel's. No fast-math, and numba's SVML is switched off in :mod:`wpsim`, so
the loops are never vectorised.

Each function takes array-likes (any shape; broadcast like numpy) and returns a new float64
array of the broadcast shape. Angles are in rad.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wpsim._types import F64


@numba.njit(cache=True, nogil=True)
def _atan2(y, x, out):  # pragma: no cover (compiled)
    for i in range(out.shape[0]):
        out[i] = math.atan2(y[i], x[i])


@numba.njit(cache=True, nogil=True)
def _hypot(x, y, out):  # pragma: no cover (compiled)
    for i in range(out.shape[0]):
        out[i] = math.hypot(x[i], y[i])


@numba.njit(cache=True, nogil=True)
def _pow(x, y, out):  # pragma: no cover (compiled)
    for i in range(out.shape[0]):
        out[i] = math.pow(x[i], y[i])


@numba.njit(cache=True, nogil=True)
def _cos(a, out):  # pragma: no cover (compiled)
    for i in range(out.shape[0]):
        out[i] = math.cos(a[i])


@numba.njit(cache=True, nogil=True)
def _sin(a, out):  # pragma: no cover (compiled)
    for i in range(out.shape[0]):
        out[i] = math.sin(a[i])


@numba.njit(cache=True, nogil=True)
def _wrap(a, out):  # pragma: no cover (compiled)
    two_pi = 2.0 * np.pi
    for i in range(out.shape[0]):
        w = (a[i] + np.pi) % two_pi - np.pi  # numba's float % is Python's, as numpy's is
        out[i] = w - two_pi if w >= np.pi else w


def _flat(*args: object) -> tuple[tuple[int, ...], list[np.ndarray]]:
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
    shape = arrays[0].shape
    return shape, [np.ascontiguousarray(a).reshape(-1) for a in arrays]


def arctan2(y: object, x: object) -> F64:
    """atan2(y, x) elementwise (libm), rad in [−π, π]."""
    shape, (fy, fx) = _flat(y, x)
    out = np.empty(fy.shape[0])
    _atan2(fy, fx, out)
    return out.reshape(shape)


def hypot(x: object, y: object) -> F64:
    """√(x² + y²) elementwise (libm's hypot)."""
    shape, (fx, fy) = _flat(x, y)
    out = np.empty(fx.shape[0])
    _hypot(fx, fy, out)
    return out.reshape(shape)


def power(x: object, y: object) -> F64:
    """x ** y elementwise (libm's pow). numpy's ``**`` on float arrays runs its own SIMD pow on
    a CPU with AVX-512, which rounds differently: the optimisers' mutations call this instead."""
    shape, (fx, fy) = _flat(x, y)
    out = np.empty(fx.shape[0])
    _pow(fx, fy, out)
    return out.reshape(shape)


def wrap_angle(a: object) -> F64:
    """Angles wrapped to [−π, π), rad: (a + π) mod 2π − π, a result of +π (the remainder just
    below 2π, rounded) taken to −π. Exact arithmetic, the same bits as numpy's ``%`` (checked on
    3 M values, specials included), in one compiled pass: 4.9 ns a value against 12.8, and the
    pose rows of a ``--trace none`` sweep have their headings wrapped (4 % of its simulation
    thread)."""
    shape, (fa,) = _flat(a)
    out = np.empty(fa.shape[0])
    _wrap(fa, out)
    return out.reshape(shape)


def cos(a: object) -> F64:
    """cos a elementwise (libm)."""
    shape, (fa,) = _flat(a)
    out = np.empty(fa.shape[0])
    _cos(fa, out)
    return out.reshape(shape)


def sin(a: object) -> F64:
    """sin a elementwise (libm)."""
    shape, (fa,) = _flat(a)
    out = np.empty(fa.shape[0])
    _sin(fa, out)
    return out.reshape(shape)
