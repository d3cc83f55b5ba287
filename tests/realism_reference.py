"""Replay of ONE realistic run in plain Python (``math``, integers, numpy only for the NEES), an
oracle for the realistic kernel (:mod:`wpsim.realism`, docs/realism.md) and the tool that
measures its EKF's consistency.

It imports nothing of :mod:`wpsim.kernel`: it takes the run's inputs (polyline, law, gains,
:class:`wpsim.realism.Realism`, robot, dt, integrator and the run's noise key from
:func:`wpsim.realism.run_keys`) and steps the robot the way docs/realism.md describes, writing
out every operation in the kernel's order, so that its floats are the kernel's, bit for bit
(IEEE double arithmetic is the same in Python and in numba without fast-math, and the few
elementary functions are the C library's: ``math.cos``, ``sin``, ``atan2``, ``log``, ``exp``
call libm, and ``hypot`` is libm's through ctypes because Python's own ``math.hypot`` is
another algorithm: it differs from glibc 2.36's in the last bit for 0.6 % of random arguments).
One step i (time i·dt) of the run:

A. at a control update (every P = control_period / dt steps; step 0 is one): odometry from the
   encoder ticks since the last update (eq. 2 over the period with the run's integrator, the
   turn's cos and sin(a)/a by Taylor polynomials), the EKF's prediction and, when a pose fix
   has arrived, its update; then the selector (eq. 11), the errors (eq. 3, 9, 10) and the law
   on the estimate;
B. at a control update: soft limits, eq. 7 and the wheel clip, the latency FIFO of L commands;
   every step: both actuators (deadband, first-order lag, acceleration limit), eq. 5 of the
   delivered wheel speeds; the run ends here when the robot believes it has arrived or at the
   step limit;
C. the true posture update (eq. 2, dt) and the encoders (scale error, uniform slip noise).

Noise is counter-based: draw(key, step, stream) = mix64(key + (8·step + stream + 1)·γ), with
SplitMix64's output function; scale errors by Box–Muller at step 0 (streams 4, 5), slip as two
uniforms per step (stream 0), fix noise as Irwin–Hall sums of four 16-bit uniforms (streams 2,
3, 6 for x, y, θ).

What the kernel does not expose, the replay returns: the EKF covariance P at every step and, at
every fix, the normalised estimation error squared NEES = eᵀ P⁻¹ e (e = estimate − true pose,
its heading wrapped to [−π, π); 3 degrees of freedom, mean 3 for a consistent filter), both
*before* the fix's update (the prediction, P⁻) and *after* it (P⁺). Switches that the kernel
does not have let one measure what makes the filter over- or under-confident: the EKF's
process-noise Jacobian G (``g="truncated"``: the one before commit 0c7fe5b, without the
∓Δs/(2 w_T)·sin/cos terms, which replays that kernel bit for bit), a second filter beside the
first on the same run (``shadow_g``: the two G's compared on the same wheel travels and fixes),
Gaussian fix or slip noise instead of Irwin–Hall and uniform, and dead reckoning by another
integrator than the true motion's.

Run ``python -m tests.realism_reference --nees`` for the measurement of docs/realism.md (EKF).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from wpsim import defaults
from wpsim.paths import Polyline, random_polylines
from wpsim.realism import REALISTIC, Realism, run_keys
from wpsim.robot import PAPER, Robot

_libm = ctypes.CDLL(ctypes.util.find_library("m"))
_libm.hypot.restype = ctypes.c_double
_libm.hypot.argtypes = (ctypes.c_double, ctypes.c_double)


def hypot(x: float, y: float) -> float:
    """√(x² + y²) by the C library's ``hypot`` (what numba's ``math.hypot`` calls)."""
    return float(_libm.hypot(x, y))


# --------------------------------------------------------------------------- what a law sees


class Err(NamedTuple):
    """The tracking error a law sees (the fields of the compiled laws' ``err``, docs of
    :mod:`wpsim.controllers`): x_e, y_e of eq. 3 (mm), cos θ_e = x_e / d and sin θ_e = y_e / d
    (1 and 0 at d = 0), T of eq. 9 (mm), d (mm), the (estimated) position (mm) and the heading's
    cosine and sine."""

    x_e: float
    y_e: float
    cos_theta_e: float
    sin_theta_e: float
    cross_track: float
    distance: float
    x: float
    y: float
    cos_heading: float
    sin_heading: float


class Ref(NamedTuple):
    """The reference a law sees: active waypoint (mm), cos and sin of φ (eq. 10), its index and
    the last one's, v_r (mm/s), ω_r (rad/s), v_min, v_max (mm/s), ω_max (rad/s), dt (s) and the
    polyline ((M, 2) mm)."""

    waypoint_x: float
    waypoint_y: float
    segment_cos: float
    segment_sin: float
    index: int
    last_index: int
    v_ref: float
    omega_ref: float
    v_min: float
    v_max: float
    omega_max: float
    dt: float
    path: np.ndarray


#: A law: (err, ref, gains, memory) -> (v mm/s, ω rad/s) before any limit; ``memory`` a list of
#: floats, zero at the start, that the law may change. ``wpsim.controllers.get(name).law`` (its
#: ``py_func`` if compiled) is one too.
Law = Callable[[Err, Ref, Sequence[float], list[float]], tuple[float, float]]


def new_law(err: Err, ref: Ref, gains: Sequence[float], memory: list[float]) -> tuple[float, float]:
    """Eq. 8: v = v_r cos θ_e, ω = ω_r + v_r (k1 T + k2 sin θ_e), in this order of operations."""
    v = ref.v_ref * err.cos_theta_e
    w = gains[0] * err.cross_track
    w = w + gains[1] * err.sin_theta_e
    w = w * ref.v_ref
    if ref.omega_ref != 0.0:
        w = w + ref.omega_ref
    return v, w


def standard_law(
    err: Err, ref: Ref, gains: Sequence[float], memory: list[float]
) -> tuple[float, float]:
    """Eq. 6: v = v_r cos θ_e + k1 x_e, ω = ω_r + v_r (k2 y_e + k3 sin θ_e)."""
    v = ref.v_ref * err.cos_theta_e
    v = v + gains[0] * err.x_e
    w = gains[1] * err.y_e
    w = w + gains[2] * err.sin_theta_e
    w = w * ref.v_ref
    if ref.omega_ref != 0.0:
        w = w + ref.omega_ref
    return v, w


# --------------------------------------------------------------------------- elementary parts

_COS = tuple((-1) ** j / math.factorial(2 * j) for j in range(8))
_SINC = tuple((-1) ** j / math.factorial(2 * j + 1) for j in range(8))


def taylor_terms(a_max: float) -> tuple[int, int]:
    """(terms of cos a, terms of sin(a)/a) for |a| ≤ a_max: enough that the first omitted term
    is below 1e-17 (the cosine's count is that of the longer series); (0, 0), libm, above
    a_max = 0.5."""
    if a_max > 0.5:
        return 0, 0
    counts = []
    for offset in (0, 1):
        j = 0
        while True:
            j += 1
            if a_max ** (2 * j) / math.factorial(2 * j + offset) < 1e-17:
                break
        counts.append(j)
    return max(counts), counts[1]


def _horner(u: float, n: int, k: tuple[float, ...]) -> float:
    r = k[n - 1]
    for j in range(n - 2, -1, -1):
        r = r * u + k[j]
    return r


def cos_sinc(a: float, n_cos: int, n_sinc: int) -> tuple[float, float]:
    """cos a and sin(a)/a: Taylor polynomials in u = a² by Horner's scheme, or libm (n_cos 0)."""
    if n_cos == 0:
        return math.cos(a), (math.sin(a) / a if a != 0.0 else 1.0)
    u = a * a
    return _horner(u, n_cos, _COS), _horner(u, n_sinc, _SINC)


def rotate(c: float, s: float, ca: float, sa: float) -> tuple[float, float]:
    """The unit vector (c, s) turned by the angle of cosine ca and sine sa."""
    return c * ca - s * sa, s * ca + c * sa


def wrap(a: float) -> float:
    """a wrapped to [−π, π) (the EKF's innovation)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def wrap_trace(a: float | np.ndarray) -> float | np.ndarray:
    """The wrap of the trace's heading columns, (a + π) mod 2π − π."""
    return (a + np.pi) % (2 * np.pi) - np.pi


_MASK = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
STREAM_SLIP, STREAM_FIX_X, STREAM_FIX_Y, STREAM_SCALE, STREAM_FIX_TH = 0, 2, 3, 4, 6


def mix64(z: int) -> int:
    """SplitMix64's output function on a 64-bit integer."""
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def draw(key: int, step: int, stream: int) -> int:
    """The run's 64 random bits of (step, stream)."""
    return mix64((key + (8 * step + stream + 1) * _GAMMA) & _MASK)


def uniform_pair(z: int) -> tuple[float, float]:
    """Two uniforms on [−1/2, 1/2) from the high and low 32 bits."""
    return float(z >> 32) * 2.0**-32 - 0.5, float(z & 0xFFFFFFFF) * 2.0**-32 - 0.5


def irwin_hall(z: int) -> float:
    """Sum of the four 16-bit uniforms of z, centred, scaled to variance 1."""
    m = 0xFFFF
    a = (z & m) + ((z >> 16) & m)
    b = ((z >> 32) & m) + (z >> 48)
    return (float(a + b) * (1.0 / 65536.0) - 2.0) * 1.7320508075688772


def normal_pair(z1: int, z2: int) -> tuple[float, float]:
    """Two standard normals by Box–Muller from two draws."""
    u1 = (float(z1 >> 11) + 1.0) * 2.0**-53
    u2 = float(z2 >> 11) * 2.0**-53
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


def normal_fix(key: int, step: int) -> tuple[float, float, float]:
    """Three standard normals for the fix of a step (a replay-only switch): Box–Muller of the
    x and y streams, and of the θ stream with stream 7, which the kernel leaves unused."""
    n1, n2 = normal_pair(draw(key, step, STREAM_FIX_X), draw(key, step, STREAM_FIX_Y))
    n3 = normal_pair(draw(key, step, STREAM_FIX_TH), draw(key, step, 7))[0]
    return n1, n2, n3


# --------------------------------------------------------------------------- the EKF


def ekf_predict(
    p: list[float],
    cm: float,
    sm: float,
    s_r: float,
    s_l: float,
    q: tuple[float, float, float],
    w_t: float,
    g: str,
) -> None:
    """P ← F P Fᵀ + G Q Gᵀ in place (P's upper triangle p00 p01 p02 p11 p12 p22, mm², mm·rad,
    rad²) over an odometry increment of wheel travels s_r, s_l (mm) about the mid-increment
    heading (cos, sin = cm, sm); q = (σ_slip², σ_scale², (mm per tick)²/6) gives
    Q = diag(q(s_r), q(s_l)), q(s) = σ_slip² |s| + σ_scale² s² + (mm per tick)²/6.

    ``g = "full"``: G the full Jacobian of the odometry model (Siegwart, Nourbakhsh and
    Scaramuzza, *Introduction to Autonomous Mobile Robots*, eq. 5.9); ``"truncated"``: without
    its ∓Δs/(2 w_T)·sin/cos terms in x and y (the kernel before commit 0c7fe5b)."""
    q_slip, q_scale, q_tick = q
    ds = 0.5 * (s_r + s_l)
    a = -ds * sm
    b = ds * cm
    q_r = q_slip * abs(s_r) + q_scale * s_r * s_r + q_tick
    q_l = q_slip * abs(s_l) + q_scale * s_l * s_l + q_tick
    p00, p01, p02, p11, p12, p22 = p
    if g == "full":
        e = ds / (2.0 * w_t)
        gxr = 0.5 * cm - e * sm
        gxl = 0.5 * cm + e * sm
        gyr = 0.5 * sm + e * cm
        gyl = 0.5 * sm - e * cm
        p[0] = p00 + 2.0 * a * p02 + a * a * p22 + (gxr * gxr * q_r + gxl * gxl * q_l)
        p[1] = p01 + a * p12 + b * (p02 + a * p22) + (gxr * gyr * q_r + gxl * gyl * q_l)
        p[2] = p02 + a * p22 + (gxr * q_r - gxl * q_l) / w_t
        p[3] = p11 + 2.0 * b * p12 + b * b * p22 + (gyr * gyr * q_r + gyl * gyl * q_l)
        p[4] = p12 + b * p22 + (gyr * q_r - gyl * q_l) / w_t
        p[5] = p22 + (q_r + q_l) / (w_t * w_t)
    elif g == "truncated":
        qs = q_r + q_l
        qd = q_r - q_l
        p[0] = p00 + 2.0 * a * p02 + a * a * p22 + 0.25 * cm * cm * qs
        p[1] = p01 + a * p12 + b * (p02 + a * p22) + 0.25 * cm * sm * qs
        p[2] = p02 + a * p22 + 0.5 * cm * qd / w_t
        p[3] = p11 + 2.0 * b * p12 + b * b * p22 + 0.25 * sm * sm * qs
        p[4] = p12 + b * p22 + 0.5 * sm * qd / w_t
        p[5] = p22 + qs / (w_t * w_t)
    else:
        raise ValueError(f"g must be 'full' or 'truncated', got {g!r}")


def ekf_update(
    est: list[float], p: list[float], zx: float, zy: float, zth: float, rxy: float, rth: float
) -> None:
    """Fuse the pose fix z (mm, mm, rad; H = I, R = diag(rxy, rxy, rth)) into the estimate
    est = [x̂, ŷ, θ̂, cos θ̂, sin θ̂] and P, in place: K = P (P + R)⁻¹ (S⁻¹ by its adjugate),
    x̂ += K ν with ν's heading wrapped, (cos, sin) turned by the heading's correction,
    P ← P − K P."""
    p00, p01, p02, p11, p12, p22 = p
    s00 = p00 + rxy
    s11 = p11 + rxy
    s22 = p22 + rth
    c00 = s11 * s22 - p12 * p12
    c01 = p02 * p12 - p01 * s22
    c02 = p01 * p12 - p02 * s11
    c11 = s00 * s22 - p02 * p02
    c12 = p01 * p02 - s00 * p12
    c22 = s00 * s11 - p01 * p01
    inv = 1.0 / (s00 * c00 + p01 * c01 + p02 * c02)
    i00, i01, i02 = c00 * inv, c01 * inv, c02 * inv
    i11, i12, i22 = c11 * inv, c12 * inv, c22 * inv
    k00 = p00 * i00 + p01 * i01 + p02 * i02
    k01 = p00 * i01 + p01 * i11 + p02 * i12
    k02 = p00 * i02 + p01 * i12 + p02 * i22
    k10 = p01 * i00 + p11 * i01 + p12 * i02
    k11 = p01 * i01 + p11 * i11 + p12 * i12
    k12 = p01 * i02 + p11 * i12 + p12 * i22
    k20 = p02 * i00 + p12 * i01 + p22 * i02
    k21 = p02 * i01 + p12 * i11 + p22 * i12
    k22 = p02 * i02 + p12 * i12 + p22 * i22
    nx = zx - est[0]
    ny = zy - est[1]
    nt = wrap(zth - est[2])
    est[0] += k00 * nx + k01 * ny + k02 * nt
    est[1] += k10 * nx + k11 * ny + k12 * nt
    d_th = k20 * nx + k21 * ny + k22 * nt
    est[2] += d_th
    if abs(d_th) <= 0.5:
        ca, sc = cos_sinc(d_th, 8, 8)
        est[3], est[4] = rotate(est[3], est[4], ca, sc * d_th)
    else:
        est[3] = math.cos(est[2])
        est[4] = math.sin(est[2])
    p[0] = p00 - (k00 * p00 + k01 * p01 + k02 * p02)
    p[1] = p01 - (k00 * p01 + k01 * p11 + k02 * p12)
    p[2] = p02 - (k00 * p02 + k01 * p12 + k02 * p22)
    p[3] = p11 - (k10 * p01 + k11 * p11 + k12 * p12)
    p[4] = p12 - (k10 * p02 + k11 * p12 + k12 * p22)
    p[5] = p22 - (k20 * p02 + k21 * p12 + k22 * p22)


def _matrix(p: Sequence[float]) -> np.ndarray:
    p00, p01, p02, p11, p12, p22 = p
    return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])


#: P counts as singular above this condition number (its NEES is then NaN).
SINGULAR = 1e12


def nees(err: np.ndarray, cov: np.ndarray) -> float:
    """eᵀ P⁻¹ e of an error e (3,) and its covariance P (3, 3); NaN when P is singular (its
    condition number above :data:`SINGULAR`). That happens at a run's first fix when the
    odometry's noise model has no term at rest (``encoder_ticks = 0``): P then has had a
    single prediction with motion, G Q Gᵀ of rank 2, and the 3-dof NEES is undefined."""
    if not np.linalg.cond(cov) <= SINGULAR:
        return math.nan
    return float(err @ np.linalg.solve(cov, err))


# --------------------------------------------------------------------------- the replay


@dataclass(frozen=True, slots=True, eq=False)
class Fixes:
    """The run's K pose fixes, each at the control update that fused it.

    Attributes:
        step: (K,) int64 step index of the update.
        error_prior, error_post: (K, 3) estimate − true pose (mm, mm, rad wrapped to [−π, π))
            before and after the fix's update.
        cov_prior, cov_post: (K, 3, 3) the EKF's P then (mm², mm·rad, rad²).
        nees_prior, nees_post: (K,) eᵀ P⁻¹ e of the two (3 degrees of freedom).
    """

    step: np.ndarray
    error_prior: np.ndarray
    error_post: np.ndarray
    cov_prior: np.ndarray
    cov_post: np.ndarray
    nees_prior: np.ndarray
    nees_post: np.ndarray


@dataclass(frozen=True, slots=True)
class _Odometry:
    """What dead reckoning needs: w_T (mm), the Taylor terms of its turn, its integrator, the
    EKF's q = (σ_slip², σ_scale², (mm per tick)²/6)."""

    w_t: float
    n_cos: int
    n_sinc: int
    exact: bool
    q: tuple[float, float, float]


def _dead_reckon(
    est: list[float], p: list[float], s_r: float, s_l: float, o: _Odometry, g: str | None
) -> None:
    """Eq. 2 over one control period from the wheel travels s_r, s_l (mm), in place on
    est = [x̂, ŷ, θ̂, cos θ̂, sin θ̂], with the EKF's prediction of P first (``g``: its G, None
    for no EKF): forward Euler along the heading at the period's start, or the exact chord
    ds·sinc(Δθ/2) along the mid-period heading; (cos, sin) turned, then renormalised."""
    ch, sh = est[3], est[4]
    d_th = (s_r - s_l) / o.w_t
    half = 0.5 * d_th
    ca, sc = cos_sinc(half, o.n_cos, o.n_sinc)
    cm, sm = rotate(ch, sh, ca, sc * half)  # mid-period heading
    ds = 0.5 * (s_r + s_l)
    if g is not None:
        ekf_predict(p, cm, sm, s_r, s_l, o.q, o.w_t, g)
    if o.exact:
        u = ds * sc
        est[0] += cm * u
        est[1] += sm * u
        ch, sh = rotate(cm, sm, ca, sc * half)
    else:
        est[0] += ch * ds
        est[1] += sh * ds
        ca2, sc2 = cos_sinc(d_th, o.n_cos, o.n_sinc)
        ch, sh = rotate(ch, sh, ca2, sc2 * d_th)
    norm = 1.0 / math.sqrt(ch * ch + sh * sh)  # the kernel's renormalisation (not hypot)
    est[2] += d_th
    est[3] = ch * norm
    est[4] = sh * norm


def _fixes(fx: dict[str, list[Any]]) -> Fixes:
    ep = np.array(fx["ep"], dtype=np.float64).reshape(-1, 3)
    eq = np.array(fx["eq"], dtype=np.float64).reshape(-1, 3)
    pp = np.array([_matrix(pv) for pv in fx["pp"]]).reshape(-1, 3, 3)
    pq = np.array([_matrix(pv) for pv in fx["pq"]]).reshape(-1, 3, 3)
    return Fixes(
        step=np.array(fx["step"], dtype=np.int64),
        error_prior=ep,
        error_post=eq,
        cov_prior=pp,
        cov_post=pq,
        nees_prior=np.array([nees(e, m) for e, m in zip(ep, pp, strict=True)]),
        nees_post=np.array([nees(e, m) for e, m in zip(eq, pq, strict=True)]),
    )


@dataclass(frozen=True, slots=True, eq=False)
class Replay:
    """One realistic run, a row per step i = 0 … n (the simulator's trace rows).

    Attributes:
        columns: (n + 1,) arrays named as the trace columns of :mod:`wpsim.sim` (``x``, ``y``
            mm and ``heading`` rad the true pose; ``est_x``, ``est_y``, ``est_heading`` the
            estimate after step i's control update; ``v_cmd``, ``omega_cmd``, ``v``, ``omega``,
            ``wheel_right``, ``wheel_left``, ``wheel_right_delivered``,
            ``wheel_left_delivered``, ``x_e``, ``y_e``, ``cross_track``, ``waypoint``), the
            headings NOT wrapped (:func:`wrap_trace` gives the trace's).
        cov: (n + 1, 3, 3) the EKF's P at step i (after its update), zeros without fixes.
        fixes: the fixes and their NEES (none without fixes).
        arrived: whether the run ended by arriving (else at the step limit).
        shadow: with ``shadow_g``, a second EKF's estimate, (n + 1, 3) x̂ mm, ŷ mm, θ̂ rad (not
            wrapped), fed the same wheel travels and fixes but not seen by the controller
            (the run is the first filter's); else None.
        shadow_fixes: that filter's :class:`Fixes`, or None.
    """

    columns: dict[str, np.ndarray]
    cov: np.ndarray
    fixes: Fixes
    arrived: bool
    shadow: np.ndarray | None = None
    shadow_fixes: Fixes | None = None

    @property
    def steps(self) -> int:
        return int(self.columns["x"].shape[0]) - 1


def replay(
    path: Polyline,
    law: Law,
    gains: Sequence[float],
    realism: Realism,
    key: int,
    *,
    robot: Robot = PAPER,
    dt: float = defaults.DT,
    tolerance: float = defaults.TOLERANCE,
    t_max: float | None = None,
    integrator: str = defaults.INTEGRATOR,
    memory_size: int = 0,
    g: str = "full",
    shadow_g: str | None = None,
    fix_noise: str = "irwin-hall",
    slip_noise: str = "uniform",
    odometry_integrator: str | None = None,
) -> Replay:
    """Replay one run of ``simulate(path, controller, gains, robot=robot,
    settings=SimSettings(dt, tolerance, t_max, integrator), robot_model=realism)`` with the
    noise key ``key`` (:func:`wpsim.realism.run_keys` of the model's noise seed and the run's
    id), from the path's first waypoint facing its second.

    Args:
        path: the polyline (mm). law: the controller's law (:data:`Law`); gains its gains.
        realism: the robot model (any :class:`~wpsim.realism.Realism` but the ideal one).
        key: the run's 64-bit noise key (int or numpy uint64).
        robot, dt (s), tolerance (mm), t_max (s; None for the default bound), integrator
            ("euler" or "exact"), memory_size (floats of the law's memory): as for simulate.
        g: the EKF's G, "full" (the kernel's) or "truncated" (before commit 0c7fe5b).
        shadow_g: run a second, open-loop EKF with this G beside the first (None: none).
        The replay-only switches (the kernel's choice first):
        fix_noise: "irwin-hall" or "normal" (Box–Muller).
        slip_noise: "uniform" or "normal" (the same variance).
        odometry_integrator: None (the run's integrator), "euler" or "exact": dead reckoning's
            integrator, apart from the true motion's.

    Raises:
        ValueError: an ideal model, or an unknown integrator or switch.
    """
    if realism.is_ideal:
        raise ValueError("the replay is of a realistic model; tests/reference.py is the ideal's")
    if integrator not in ("euler", "exact"):
        raise ValueError(f"integrator must be 'euler' or 'exact', got {integrator!r}")
    if odometry_integrator not in (None, "euler", "exact"):
        raise ValueError(f"odometry_integrator must be None, 'euler' or 'exact', got "
                         f"{odometry_integrator!r}")  # fmt: skip
    if fix_noise not in ("irwin-hall", "normal") or slip_noise not in ("uniform", "normal"):
        raise ValueError(f"unknown noise switch {fix_noise!r} / {slip_noise!r}")
    exact = integrator == "exact"
    key = int(key)
    gains = tuple(float(v) for v in gains)
    # ------------------------------------------------------------- geometry and parameters
    wps = [(float(px), float(py)) for px, py in np.asarray(path.waypoints)]
    last = len(wps) - 1
    seg = [(1.0, 0.0)]  # cos, sin of the segment ending at waypoint k (k ≥ 1)
    for k in range(1, last + 1):
        ddx = wps[k][0] - wps[k - 1][0]
        ddy = wps[k][1] - wps[k - 1][1]
        norm = hypot(ddx, ddy)
        seg.append((ddx / norm, ddy / norm))
    seg[0] = seg[1]
    path_xy = np.array(wps)
    if t_max is None:
        t_max = defaults.TIME_FACTOR * path.length / robot.v_ref + defaults.TIME_SLACK
    n_limit = math.ceil(t_max / dt - 1e-9)
    d_w, w_t = float(robot.wheel_diameter), float(robot.wheel_track)
    v_r, w_r = float(robot.v_ref), float(robot.omega_ref)
    v_min, v_max, w_max = float(robot.v_min), float(robot.v_max), float(robot.omega_max)
    wheel_max = float(robot.wheel_speed_max)
    tol2 = float(tolerance) ** 2
    a_v, a_w = 2.0 / d_w, w_t / d_w  # eq. 7
    b_v, b_w = d_w / 4.0, d_w / (2.0 * w_t)  # eq. 5
    half_dt = 0.5 * dt
    # the delivered wheels may turn the body at up to 2 b_w wheel_max
    turn = max(w_max, 2.0 * b_w * wheel_max)
    n_cos, n_sinc = taylor_terms(turn * dt * (0.5 if exact else 1.0))

    timing = realism.timing(dt)
    every, lat, fix_per_step = timing.control_every, timing.latency_periods, timing.fixes_per_step
    odo = realism.estimator == "odometry"
    fixes_on = realism.fix_rate > 0
    noise = realism.has_noise
    deadband = float(realism.deadband)
    tau = float(realism.motor_tau)
    lag = math.exp(-dt / tau) if tau > 0 else 0.0
    dw_max = float(realism.wheel_accel_max) * dt
    radius = d_w / 2.0
    ticks = int(realism.encoder_ticks)
    ticks_per_rad = ticks / (2.0 * math.pi) if ticks else 0.0
    tick_rad = 2.0 * math.pi / ticks if ticks else 0.0
    slip_sigma = float(realism.slip_sigma)
    slip = slip_sigma * math.sqrt(12.0) / math.sqrt(radius)  # per √rad, for a uniform of var 1/12
    scale_sigma = float(realism.wheel_scale_sigma)
    mm_per_tick = 2.0 * math.pi * radius / ticks if ticks else 0.0
    fix_xy, fix_th = float(realism.fix_sigma_xy), float(realism.fix_sigma_heading)
    rxy, rth = fix_xy * fix_xy, fix_th * fix_th
    odo_turn = 2.0 * wheel_max * radius * timing.control_period / w_t
    odo_par = _Odometry(
        w_t,
        *taylor_terms(1.5 * odo_turn),
        (odometry_integrator or integrator) == "exact",
        (slip_sigma * slip_sigma, scale_sigma**2, mm_per_tick * mm_per_tick / 6.0),
    )
    shadow = shadow_g is not None and odo and fixes_on

    # ------------------------------------------------------------- the run's state
    x, y = wps[0]
    th = math.atan2(seg[1][1], seg[1][0])
    c, s = math.cos(th), math.sin(th)
    k = 1
    wx, wy = wps[1]
    cphi, sphi = seg[1]
    est = [x, y, th, c, s]  # x̂, ŷ, θ̂, cos θ̂, sin θ̂
    enc_r = enc_l = last_r = last_l = 0.0
    sc_r = sc_l = 1.0
    if noise and scale_sigma > 0.0:
        e_r, e_l = normal_pair(draw(key, 0, STREAM_SCALE), draw(key, 0, STREAM_SCALE + 1))
        sc_r = 1.0 + scale_sigma * e_r
        sc_l = 1.0 + scale_sigma * e_l
    u_r = u_l = wd_r = wd_l = wc_r = wc_l = v_law = w_law = 0.0
    x_e = y_e = 0.0
    p = [0.0] * 6
    est2, p2 = list(est), [0.0] * 6  # the shadow filter
    fix_n = 0.0
    fifo = [(0.0, 0.0)] * lat
    slot = 0
    cnt = 0
    arrived = False
    memory = [0.0] * memory_size

    names = ("x", "y", "heading", "est_x", "est_y", "est_heading", "v_cmd", "omega_cmd", "v",
             "omega", "wheel_right", "wheel_left", "wheel_right_delivered",
             "wheel_left_delivered", "x_e", "y_e", "cross_track", "waypoint")  # fmt: skip
    rows: dict[str, list[float]] = {name: [] for name in names}
    covs: list[list[float]] = []
    fx: dict[str, list[Any]] = {name: [] for name in ("step", "ep", "eq", "pp", "pq")}
    sx: dict[str, list[Any]] = {name: [] for name in ("step", "ep", "eq", "pp", "pq")}
    shadow_rows: list[tuple[float, float, float]] = []
    step = 0
    while True:
        # A. control update: odometry, EKF, selector, errors, law
        if cnt == 0:
            if odo:
                if step > 0:
                    if ticks_per_rad > 0.0:
                        q_r = math.floor(enc_r * ticks_per_rad) * tick_rad
                        q_l = math.floor(enc_l * ticks_per_rad) * tick_rad
                    else:
                        q_r, q_l = enc_r, enc_l
                    s_r = (q_r - last_r) * radius
                    s_l = (q_l - last_l) * radius
                    last_r, last_l = q_r, q_l
                    _dead_reckon(est, p, s_r, s_l, odo_par, g if fixes_on else None)
                    if shadow:
                        _dead_reckon(est2, p2, s_r, s_l, odo_par, shadow_g)
                    n_fix = math.floor(step * fix_per_step + 1e-9) if fixes_on else 0.0
                    if fixes_on and n_fix > fix_n:
                        fix_n = n_fix
                        if fix_noise == "irwin-hall":
                            n1 = irwin_hall(draw(key, step, STREAM_FIX_X))
                            n2 = irwin_hall(draw(key, step, STREAM_FIX_Y))
                            n3 = irwin_hall(draw(key, step, STREAM_FIX_TH))
                        else:
                            n1, n2, n3 = normal_fix(key, step)
                        fx["step"].append(step)
                        fx["ep"].append((est[0] - x, est[1] - y, wrap(est[2] - th)))
                        fx["pp"].append(tuple(p))
                        zx, zy, zth = x + fix_xy * n1, y + fix_xy * n2, th + fix_th * n3
                        ekf_update(est, p, zx, zy, zth, rxy, rth)
                        fx["eq"].append((est[0] - x, est[1] - y, wrap(est[2] - th)))
                        fx["pq"].append(tuple(p))
                        if shadow:
                            sx["step"].append(step)
                            sx["ep"].append((est2[0] - x, est2[1] - y, wrap(est2[2] - th)))
                            sx["pp"].append(tuple(p2))
                            ekf_update(est2, p2, zx, zy, zth, rxy, rth)
                            sx["eq"].append((est2[0] - x, est2[1] - y, wrap(est2[2] - th)))
                            sx["pq"].append(tuple(p2))
                xs, ys, cs, ss = est[0], est[1], est[3], est[4]
            else:
                xs, ys, cs, ss = x, y, c, s
            # eq. 11: the selector
            dx, dy = wx - xs, wy - ys
            d2 = dx * dx + dy * dy
            near = d2 <= tol2
            while near and k < last:
                k += 1
                wx, wy = wps[k]
                cphi, sphi = seg[k]
                dx, dy = wx - xs, wy - ys
                d2 = dx * dx + dy * dy
                near = d2 <= tol2
            arrived = near and k == last
            # eq. 3, θ_e through x_e / d, eq. 9
            dist = math.sqrt(d2)
            x_e = cs * dx + ss * dy
            y_e = cs * dy - ss * dx
            if dist == 0.0:
                cos_e, sin_e = 1.0, 0.0
            else:
                inv = 1.0 / dist
                cos_e, sin_e = x_e * inv, y_e * inv
            err = Err(x_e, y_e, cos_e, sin_e, cphi * dy - sphi * dx, dist, xs, ys, cs, ss)
            ref = Ref(wx, wy, cphi, sphi, k, last, v_r, w_r, v_min, v_max, w_max, dt, path_xy)
            v_law, w_law = (float(a) for a in law(err, ref, gains, memory))
            if not (math.isfinite(v_law) and math.isfinite(w_law)):
                raise FloatingPointError(f"non-finite command at step {step}: {v_law}, {w_law}")
            # B at the update: soft limits, eq. 7, the wheel clip, the latency FIFO
            v_c = min(max(v_law, v_min), v_max)
            w_c = min(max(w_law, -w_max), w_max)
            pp, qq = v_c * a_v, w_c * a_w
            wc_r = min(max(pp + qq, -wheel_max), wheel_max)
            wc_l = min(max(pp - qq, -wheel_max), wheel_max)
            if lat > 0:
                u_r, u_l = fifo[slot]
                fifo[slot] = (wc_r, wc_l)
                slot = slot + 1 if slot + 1 < lat else 0
            else:
                u_r, u_l = wc_r, wc_l
        # B every step: the actuators (deadband, lag, acceleration limit) and eq. 5
        wheel = []
        for u_, w_ in ((u_r, wd_r), (u_l, wd_l)):
            u_ = 0.0 if abs(u_) < deadband else u_
            target = u_ + (w_ - u_) * lag
            wheel.append(min(max(target, w_ - dw_max), w_ + dw_max))
        wd_r, wd_l = wheel
        v = b_v * (wd_r + wd_l)
        w = b_w * (wd_r - wd_l)
        for name, value in (
            ("x", x), ("y", y), ("heading", th), ("v_cmd", v_law), ("omega_cmd", w_law),
            ("v", v), ("omega", w), ("wheel_right", wc_r), ("wheel_left", wc_l),
            ("wheel_right_delivered", wd_r), ("wheel_left_delivered", wd_l), ("x_e", x_e),
            ("y_e", y_e), ("cross_track", cphi * (wy - y) - sphi * (wx - x)), ("waypoint", k),
        ):  # fmt: skip
            rows[name].append(value)
        if odo:
            rows["est_x"].append(est[0])
            rows["est_y"].append(est[1])
            rows["est_heading"].append(est[2])
        else:
            rows["est_x"].append(x)
            rows["est_y"].append(y)
            rows["est_heading"].append(th)
        covs.append(list(p))
        if shadow:
            shadow_rows.append((est2[0], est2[1], est2[2]))
        if arrived or step >= n_limit:
            break
        # C. the true posture update (eq. 2) and the encoders
        if exact:
            a = w * half_dt
            ca, sc = cos_sinc(a, n_cos, n_sinc)
            u = v * dt
            u = u * sc
            sa = sc * a
            c, s = rotate(c, s, ca, sa)
            x = x + c * u
            y = y + s * u
            c, s = rotate(c, s, ca, sa)
            th = th + a * 2.0
        else:
            u = v * dt
            x = x + c * u
            y = y + s * u
            a = w * dt
            th = th + a
            ca, sc = cos_sinc(a, n_cos, n_sinc)
            c, s = rotate(c, s, ca, sc * a)
        if odo:
            a_r = wd_r * dt  # the wheels' true rotation over the step, rad
            a_l = wd_l * dt
            e_r = a_r * sc_r
            e_l = a_l * sc_l
            if noise and slip > 0.0:
                if slip_noise == "uniform":
                    n_r, n_l = uniform_pair(draw(key, step, STREAM_SLIP))
                else:  # unit variance / √12, the uniform's
                    z_r, z_l = normal_pair(draw(key, step, STREAM_SLIP), draw(key, step, 1))
                    n_r, n_l = z_r / math.sqrt(12.0), z_l / math.sqrt(12.0)
                e_r += slip * math.sqrt(abs(a_r)) * n_r
                e_l += slip * math.sqrt(abs(a_l)) * n_l
            enc_r += e_r
            enc_l += e_l
        step += 1
        if step % 256 == 0:  # renormalise (cos θ, sin θ)
            t = hypot(c, s)
            c, s = c / t, s / t
        cnt = cnt + 1
        cnt = 0 if cnt == every else cnt

    columns = {name: np.asarray(vals, dtype=np.float64) for name, vals in rows.items()}
    columns["waypoint"] = columns["waypoint"].astype(np.int64)
    cov = np.array([_matrix(pv) for pv in covs])
    if not shadow:
        return Replay(columns, cov, _fixes(fx), bool(arrived))
    return Replay(columns, cov, _fixes(fx), bool(arrived), np.array(shadow_rows), _fixes(sx))


# --------------------------------------------------------------------------- the NEES study


@dataclass(frozen=True, slots=True)
class NeesSummary:
    """The mean NEES of many runs' fixes.

    Attributes:
        mean: mean NEES over the fixes (3 for a consistent filter).
        low, high: its 95 % interval: mean ± 1.96 standard errors, the error's variance
            estimated with the runs as independent clusters (a run's fixes are correlated:
            an estimation error lasts over several fixes).
        fixes: fixes with a defined NEES; singular: those left out (:func:`nees`); runs.
        position, heading: mean NEES of (x, y) alone (2 for a consistent filter) and of θ
            alone (1).
    """

    mean: float
    low: float
    high: float
    fixes: int
    singular: int
    runs: int
    position: float
    heading: float


def summarise(fixes: Sequence[Fixes], which: str = "prior") -> NeesSummary:
    """The :class:`NeesSummary` of runs' fixes, before (``"prior"``) or after (``"post"``)
    each fix's update."""
    sums, counts, pos, head = [], [], [], []
    singular = 0
    for f in fixes:
        v = getattr(f, "nees_" + which)
        e = getattr(f, "error_" + which)
        p = getattr(f, "cov_" + which)
        ok = np.isfinite(v)
        singular += int((~ok).sum())
        sums.append(float(v[ok].sum()))
        counts.append(int(ok.sum()))
        pos += [
            float(ei[:2] @ np.linalg.solve(pi[:2, :2], ei[:2]))
            for ei, pi in zip(e[ok], p[ok], strict=True)
        ]
        head += list(e[ok, 2] ** 2 / p[ok, 2, 2])
    s, n = np.array(sums), np.array(counts)
    r = len(s)
    mean = s.sum() / n.sum()
    se = (
        math.sqrt(r / (r - 1) * float(((s - mean * n) ** 2).sum())) / n.sum() if r > 1 else math.nan
    )
    return NeesSummary(
        float(mean), mean - 1.96 * se, mean + 1.96 * se, int(n.sum()), singular, r,
        float(np.mean(pos)), float(np.mean(head)),
    )  # fmt: skip


def paired_difference(a: Sequence[Fixes], b: Sequence[Fixes]) -> tuple[float, float, float, int]:
    """Mean NEES (before the update) of filter a minus filter b over the same runs' same fixes
    (a shadow filter's: :attr:`Replay.shadow_fixes`), with its 95 % interval (runs as
    clusters, as :func:`summarise`), and the number of fixes: (mean, low, high, fixes)."""
    sums, counts = [], []
    for fa, fb in zip(a, b, strict=True):
        ok = np.isfinite(fa.nees_prior) & np.isfinite(fb.nees_prior)
        sums.append(float((fa.nees_prior[ok] - fb.nees_prior[ok]).sum()))
        counts.append(int(ok.sum()))
    s, n = np.array(sums), np.array(counts)
    r = len(s)
    mean = s.sum() / n.sum()
    se = math.sqrt(r / (r - 1) * float(((s - mean * n) ** 2).sum())) / n.sum()
    return float(mean), mean - 1.96 * se, mean + 1.96 * se, int(n.sum())


def scaled(realism: Realism, factor: float) -> Realism:
    """``realism`` with every noise σ (slip, wheel scale, fix x/y and θ) times ``factor``."""
    return realism.replace(
        slip_sigma=realism.slip_sigma * factor,
        wheel_scale_sigma=realism.wheel_scale_sigma * factor,
        fix_sigma_xy=realism.fix_sigma_xy * factor,
        fix_sigma_heading=realism.fix_sigma_heading * factor,
    )


def _row(label: str, s: NeesSummary, post: NeesSummary | None = None) -> str:
    after = f" | {post.mean:.2f}" if post is not None else " | "
    note = f" ({s.singular} singular P left out)" if s.singular else ""
    return (
        f"| {label} | {s.fixes} | **{s.mean:.2f}** [{s.low:.2f}, {s.high:.2f}]{after} | "
        f"{s.position:.2f} | {s.heading:.2f} |{note}"
    )


def _header() -> str:
    return (
        "| setting | fixes | NEES before the update [95 %] | after | (x, y) | θ |\n"
        "|---|---|---|---|---|---|"
    )


def study(runs: int, seed: int, noise_seed: int, compare: int = 12) -> None:
    """Print the NEES of the realistic preset (eq. 8, the paper's gains, ``runs`` random
    sharp-turn polylines of :func:`wpsim.paths.random_polylines` with
    ``np.random.default_rng(seed)``, run ids 0 … runs − 1 under ``noise_seed``), both
    integrators, the preset's noise and 10× every σ, with the full and the truncated G; the
    truncated G's effect on the estimate over the first ``compare`` runs; and the mean NEES
    with one noise source at a time switched off or replaced."""
    from wpsim.controllers import get

    polys = random_polylines(runs, np.random.default_rng(seed))
    keys = run_keys(noise_seed, np.arange(runs, dtype=np.int64))
    gains = get("new").default_gains
    print(
        f"realistic preset with fixes ({REALISTIC.fix_rate:g} Hz), eq. 8 with gains {gains}, "
        f"{runs} random sharp-turn polylines (seed {seed}), noise seed {noise_seed}, run ids "
        f"0..{runs - 1}, dt {defaults.DT} s"
    )

    def batch(model: Realism, integrator: str, **kw: Any) -> list[Replay]:
        return [
            replay(p, new_law, gains, model, int(k), integrator=integrator, **kw)
            for p, k in zip(polys, keys, strict=True)
        ]

    for integrator in ("euler", "exact"):
        t0 = time.process_time()
        print(f"\n### integrator {integrator}\n\n{_header()}")
        effect = []
        for factor in (1.0, 10.0):
            model = scaled(REALISTIC, factor)
            full = batch(model, integrator, shadow_g="truncated")
            trunc = batch(model, integrator, g="truncated")
            tag = "preset" if factor == 1 else f"{factor:g}x noise"
            fixes_f = [r.fixes for r in full]
            print(_row(f"{tag}, full G", summarise(fixes_f), summarise(fixes_f, "post")))
            fixes_t = [r.fixes for r in trunc]
            print(_row(f"{tag}, truncated G", summarise(fixes_t), summarise(fixes_t, "post")))
            shadow = [r.shadow_fixes for r in full if r.shadow_fixes is not None]
            print(_row(f"{tag}, truncated G beside the full (open loop)", summarise(shadow)))
            diff = paired_difference(fixes_f, shadow)
            print(
                f"| {tag}: full − truncated G, same fixes (open loop) | {diff[3]} | "
                f"{diff[0]:+.3f} [{diff[1]:+.3f}, {diff[2]:+.3f}] | | | |"
            )
            # the estimates of the two G's: on the same trajectory, and each in its own run
            open_xy = open_th = closed_xy = closed_th = true_xy = 0.0
            for a, b in zip(full[:compare], trunc[:compare], strict=True):
                est = np.stack([a.columns["est_x"], a.columns["est_y"], a.columns["est_heading"]])
                assert a.shadow is not None
                d = est.T - a.shadow
                open_xy = max(open_xy, float(np.hypot(d[:, 0], d[:, 1]).max()))
                open_th = max(open_th, float(np.abs(d[:, 2]).max()))
                n = min(a.steps, b.steps) + 1
                dx = a.columns["est_x"][:n] - b.columns["est_x"][:n]
                dy = a.columns["est_y"][:n] - b.columns["est_y"][:n]
                closed_xy = max(closed_xy, float(np.hypot(dx, dy).max()))
                dth = a.columns["est_heading"][:n] - b.columns["est_heading"][:n]
                closed_th = max(closed_th, float(np.abs(wrap_trace(dth)).max()))
                tx = a.columns["x"][:n] - b.columns["x"][:n]
                ty = a.columns["y"][:n] - b.columns["y"][:n]
                true_xy = max(true_xy, float(np.hypot(tx, ty).max()))
            effect.append((tag, open_xy, open_th, closed_xy, closed_th, true_xy))
        for label, model, kw in (
            ("preset, encoder_ticks = 0", REALISTIC.replace(encoder_ticks=0), {}),
            ("preset, wheel_scale_sigma = 0", REALISTIC.replace(wheel_scale_sigma=0.0), {}),
            ("preset, slip_sigma = 0", REALISTIC.replace(slip_sigma=0.0), {}),
            ("10x noise, wheel_scale_sigma = 0",
             scaled(REALISTIC, 10.0).replace(wheel_scale_sigma=0.0), {}),
            ("preset, normal fix noise (replay only)", REALISTIC, {"fix_noise": "normal"}),
            ("preset, normal slip noise (replay only)", REALISTIC, {"slip_noise": "normal"}),
            ("preset, exact dead reckoning (replay only)", REALISTIC,
             {"odometry_integrator": "exact"}),
        ):  # fmt: skip
            if integrator == "exact" and "odometry_integrator" in kw:
                continue
            fixes = [r.fixes for r in batch(model, integrator, **kw)]
            print(_row(label, summarise(fixes), summarise(fixes, "post")))
        print(
            f"\nfull G against the truncated one, over the first {compare} runs (max over "
            f"runs and steps):\n\n| noise | same run, estimates (open loop) | each its own run: "
            f"estimates | true positions |\n|---|---|---|---|"
        )
        for tag, oxy, oth, cxy, cth, txy in effect:
            print(
                f"| {tag} | {oxy:.2g} mm, {oth:.2g} rad | {cxy:.3g} mm, {cth:.3g} rad | "
                f"{txy:.3g} mm |"
            )
        print(f"\n({time.process_time() - t0:.0f} s of CPU for this integrator)")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tests.realism_reference",
        description="Replay realistic runs in plain Python and measure the EKF's NEES.",
    )
    parser.add_argument("--nees", action="store_true", help="measure the NEES (docs/realism.md)")
    parser.add_argument("--runs", type=int, default=48, help="runs (polylines), >= 2")
    parser.add_argument("--seed", type=int, default=2026, help="seed of the random polylines")
    parser.add_argument("--noise-seed", type=int, default=0, help="the model's noise seed")
    args = parser.parse_args(argv)
    if not args.nees:
        parser.error("nothing to do: give --nees")
    if args.runs < 2:
        parser.error(f"--runs must be >= 2, got {args.runs}")
    if args.noise_seed < 0:
        parser.error(f"--noise-seed must be >= 0, got {args.noise_seed}")
    study(args.runs, args.seed, args.noise_seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
