"""Issue 22: no result depends on the CPU's SIMD features.

numpy chooses its ``arctan2``/``sin``/``cos``/… implementation by the CPU at run time (AVX-512
or not), and the two round differently; the kernel calls libm's scalar functions. So every
value on a result path comes from :mod:`wpsim.kernel.fmath` (libm, one value at a time) or
from the kernel. The first test makes numpy's elementary functions raise while the simulator,
the trace derivation, a log and its reader run: a result path that still calls one fails here,
on any machine, instead of only on a machine with other SIMD features. The second checks that
``fmath`` gives libm's bits (Python's ``math`` calls the same libm functions).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wpsim import paths
from wpsim.controllers import get
from wpsim.kernel import fmath
from wpsim.sim import simulate

#: numpy's functions whose SIMD paths differ between CPUs.
SIMD_DEPENDENT = (
    "arctan2",
    "arctan",
    "arcsin",
    "arccos",
    "sin",
    "cos",
    "tan",
    "hypot",
    "exp",
    "expm1",
    "log",
    "log1p",
    "log2",
    "log10",
    "power",
    "sinh",
    "cosh",
    "tanh",
)


def _refuse(name: str):
    def call(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"np.{name} on a result path (its bits depend on the CPU)")

    return call


def _results(tmp_path, robot_model: str, tag: str) -> dict[str, object]:
    """A simulation with its trace, and a sweep's log read back (runs and derived trace)."""
    from wpsim.logs import open_log
    from wpsim.sweep import SweepConfig, run_sweep

    polys = [*paths.paper_scenarios(), *paths.random_polylines(3, np.random.default_rng(3))]
    res = simulate(polys, get("new"), trace=True, robot_model=robot_model)
    assert res.trace is not None
    out = tmp_path / f"{tag}.mcap"
    cfg = SweepConfig(controllers=("new",), scenarios=("turn-135",), robot_models=(robot_model,))
    run_sweep(cfg, out)
    log = open_log(str(out))
    return {
        "metrics": res.metrics,
        "trace": res.trace.to_polars(),
        "log_runs": log.runs.drop("log_start", "log_end", strict=False),
        "log_trace": log.trace().collect(),
    }


@pytest.mark.parametrize("robot_model", ["ideal", "realistic"])
def test_results_use_no_simd_dependent_numpy(
    tmp_path, monkeypatch: pytest.MonkeyPatch, robot_model: str
) -> None:
    # once as usual (numba registers numpy's ufuncs when it first compiles), then with numpy's
    # CPU-dependent functions refusing to run: the same results, and none of them was called
    before = _results(tmp_path, robot_model, "before")
    for name in SIMD_DEPENDENT:
        monkeypatch.setattr(np, name, _refuse(name))
    after = _results(tmp_path, robot_model, "after")
    assert after["trace"]["theta_e"].is_finite().all()
    assert after["log_trace"].height > 0
    for key, frame in before.items():
        assert frame.equals(after[key]), key


def test_fmath_gives_libm_bits() -> None:
    rng = np.random.default_rng(22)
    x = rng.normal(scale=500.0, size=4000)
    y = rng.normal(scale=500.0, size=4000)
    a = rng.uniform(-10.0, 10.0, size=4000)
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    libm.hypot.restype = ctypes.c_double
    libm.hypot.argtypes = (ctypes.c_double, ctypes.c_double)
    assert fmath.arctan2(y, x).tolist() == [math.atan2(q, p) for p, q in zip(x, y, strict=True)]
    assert fmath.cos(a).tolist() == [math.cos(v) for v in a]
    assert fmath.sin(a).tolist() == [math.sin(v) for v in a]
    assert fmath.hypot(x, y).tolist() == [libm.hypot(p, q) for p, q in zip(x, y, strict=True)]
    u = rng.uniform(0.0, 1.0, size=4000)
    e = rng.uniform(0.0, 25.0, size=4000)
    assert fmath.power(u, e).tolist() == [math.pow(p, q) for p, q in zip(u, e, strict=True)]
    assert fmath.power(u, 1.0 / 21.0).tolist() == [math.pow(p, 1.0 / 21.0) for p in u]
    # shapes broadcast like numpy's
    assert fmath.arctan2(np.ones((2, 3)), 1.0).shape == (2, 3)


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=64))
def test_wrap_angle_is_python_remainder_arithmetic(values: list[float]) -> None:
    """fmath.wrap_angle (compiled) gives the bits of (a + π) % 2π − π in Python's float
    arithmetic (numpy's ``%`` is the same), with the +π that rounding can give taken to −π."""
    a = np.array(values, dtype=np.float64)
    want = []
    for v in values:
        w = (v + math.pi) % (2 * math.pi) - math.pi if math.isfinite(v) else math.nan
        want.append(w - 2 * math.pi if w >= math.pi else w)
    got = fmath.wrap_angle(a)
    assert [g if g == g else "nan" for g in got.tolist()] == [w if w == w else "nan" for w in want]
    assert all(-math.pi <= g < math.pi for g in got.tolist() if g == g)


def test_wrap_angle_at_the_edges() -> None:
    k = np.arange(-1000, 1001, dtype=np.float64) * np.pi
    edges = np.concatenate([k, np.nextafter(k, np.inf), np.nextafter(k, -np.inf), [0.0, -0.0]])
    with np.errstate(invalid="ignore"):
        w = (edges + np.pi) % (2 * np.pi) - np.pi
        want = np.where(w >= np.pi, w - 2 * np.pi, w)
    assert fmath.wrap_angle(edges).view(np.uint64).tolist() == want.view(np.uint64).tolist()
    assert fmath.wrap_angle(3.5).shape == ()


#: numpy's calls into BLAS, whose kernels (and so the order of their sums) OpenBLAS picks by
#: the CPU.
BLAS = ("dot", "matmul", "inner", "vdot", "tensordot", "einsum", "linalg")

#: The powers in wpsim that are not numpy's: Python floats and ints (CPython's float ** is
#: libm's pow, its int ** exact), with their file. Any other `**` with an exponent that is not
#: an integer literal fails :func:`test_no_numpy_power_or_simd_function_in_the_package`.
SCALAR_POWERS = {
    ("tune/mopso.py", "(1.0 - t / horizon) ** 1.5"),  # iteration counts
    ("tune/mopso.py", "(1.0 - self._progress) ** self.perturbation"),  # two floats
    ("kernel/stages.py", "(-1) ** j"),  # Taylor coefficients, at import
    ("kernel/stages.py", "a_max ** (2 * j)"),
    ("paper.py", "10.0 ** (-3 * p)"),  # gain units, per gain
    ("paper.py", "10.0**-k"),  # the spread's decades
    ("report/sections/sensitivity.py", "10.0 ** (-3 * p)"),
}


def test_no_numpy_power_or_simd_function_in_the_package() -> None:
    """On any CPU, what only a CPU with AVX-512 would show at run time: no numpy function of
    :data:`SIMD_DEPENDENT` or :data:`BLAS` (nor ``@``) is named anywhere in wpsim (fmath has
    the libm ones), and every
    `x ** y` has an integer literal exponent (numpy computes x ** 2 and x ** 3 exactly) or is
    a known Python-scalar power (:data:`SCALAR_POWERS`): numpy's `**` on float arrays is its
    SIMD pow, which once moved 18 of the main job's 45 digests on such a CPU."""
    import ast
    from pathlib import Path

    import wpsim

    root = Path(wpsim.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        text = path.read_text()
        for node in ast.walk(ast.parse(text)):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in ("np", "numpy")
                and node.attr in (*SIMD_DEPENDENT, *BLAS)
            ):
                found.append(f"{rel}:{node.lineno}: np.{node.attr}")
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
                found.append(f"{rel}:{node.lineno}: @ (BLAS)")
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
                exp = node.right
                if isinstance(exp, ast.UnaryOp) and isinstance(exp.op, ast.USub):
                    exp = exp.operand
                if isinstance(exp, ast.Constant) and isinstance(exp.value, int):
                    continue
                source = ast.get_source_segment(text, node)
                if (rel, source) not in SCALAR_POWERS:
                    found.append(f"{rel}:{node.lineno}: {source}")
    assert not found, (
        "CPU-dependent numpy maths (use wpsim.kernel.fmath, or add a Python-scalar power to "
        f"SCALAR_POWERS): {found}"
    )
