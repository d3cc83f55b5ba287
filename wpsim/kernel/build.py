"""Compiling the kernels, once per law and variant, cached on disk across processes.

Design (measured and chosen for issue 12). numba's on-disk cache (``cache=True``) keys a
compiled function by its source file's path, modification time and size. It does not see the
functions it calls: a kernel that took the control law as an argument (a first-class function)
or closed over it could not be cached at all, or would be served stale after the law changed.
So each kernel is a module of its own, generated from a template
(:mod:`wpsim.kernel.template_fused`, :mod:`wpsim.kernel.template_batched`) with one line that
imports the law (``from <the law's module> import <the law>``) and its variant constants written
as literals. The file is named by a hash of everything its compiled code depends on: the
template and stage sources, the source file of the law's module, the law's qualified name and
variant, and the numba, numpy and Python versions. A changed law or a new wpsim gets a new file
(and a fresh compilation); an unchanged one is found on disk and numba loads the compiled code
instead of compiling it.

Where: ``$WPSIM_KERNEL_CACHE`` if set, else ``$XDG_CACHE_HOME/wpsim/kernels``, else
``~/.cache/wpsim/kernels``; numba's ``.nbi``/``.nbc`` files go into its ``__pycache__``. Files
are created atomically (``os.link`` of a finished temporary file), so two processes that start
the same controller at once (``nox -s reproduce`` runs two lanes) never see a half-written file
and never rewrite one (which would change its modification time and so invalidate numba's
index). A law that cannot be imported by name (defined in ``__main__`` without a file, in a
function, or in a notebook) is compiled in memory, uncached.

Measured on the development machine (2 cores; ``bench/bench_sim.py::bench_compile``): the
fused kernel of eq. 8 compiles in 10.0 s cold (a fresh process: 10.6 s to the first result) and
loads in 0.21 s from the cache (0.63 s to the first result, imports included). Each law or
variant is its own kernel (7–14 s cold); the batched path's halves are one module for every
batched controller.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import threading
import time
import types
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

import wpsim

_HERE = Path(__file__).resolve().parent
#: Sources whose text enters every kernel's hash.
_KERNEL_SOURCES = (
    "records.py",
    "stages.py",
    "safety.py",
    "phases.py",
    "template_fused.py",
    "template_batched.py",
)
_BEGIN = "# --- LAW: the generator replaces this block ---"
_END = "# --- end LAW ---"
_LOCK = threading.Lock()
_LOADED: dict[str, Kernel] = {}


@dataclass(frozen=True, slots=True)
class Kernel:
    """A compiled kernel module.

    Attributes:
        module: the generated module (``run`` for a fused kernel; ``start``, ``before`` and
            ``after`` for the batched path).
        path: its source file (None when compiled in memory).
        key: the hash in its name.
        compile_seconds: wall time to generate, import and compile (or load) it in this
            process, s; 0 for later uses in the same process.
        cached: whether numba loaded every function from its on-disk cache (no compilation).
    """

    module: types.ModuleType
    path: Path | None
    key: str
    compile_seconds: float
    cached: bool


def cache_dir() -> Path:
    """The directory of generated kernel modules (see the module docstring)."""
    env = os.environ.get("WPSIM_KERNEL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wpsim" / "kernels"


def _kernel_sources_hash() -> str:
    h = hashlib.sha256()
    for name in _KERNEL_SOURCES:
        h.update((_HERE / name).read_bytes())
    h.update(f"{wpsim.__version__} {numba.__version__} {np.__version__} {sys.version}".encode())
    return h.hexdigest()


_SOURCES_HASH = _kernel_sources_hash()


def law_function(law: object) -> types.FunctionType:
    """The plain Python function behind a law (a function, a staticmethod's function or a numba
    dispatcher)."""
    fn = getattr(law, "py_func", law)
    if not isinstance(fn, types.FunctionType):
        raise TypeError(f"a control law must be a function, got {type(law).__name__}")
    return fn


def _importable(fn: types.FunctionType) -> tuple[str, str] | None:
    """(module, qualified name) by which a generated module can import ``fn``, or None."""
    module = sys.modules.get(fn.__module__)
    if module is None or fn.__module__ == "__main__" or "<locals>" in fn.__qualname__:
        return None
    if not getattr(module, "__file__", None):
        return None
    obj: object = module
    for part in fn.__qualname__.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    if getattr(obj, "py_func", obj) is not fn:
        return None
    return fn.__module__, fn.__qualname__


def _literal(value: object) -> str:
    if isinstance(value, bool | int | float) and not (
        isinstance(value, float) and not np.isfinite(value)
    ):
        return repr(value)
    raise TypeError(f"law options must be finite bools, ints or floats, got {value!r}")


def _law_block(
    where: tuple[str, str] | None,
    options: tuple[object, ...],
    flags: tuple[tuple[str, object], ...] = (),
) -> str:
    args = "".join(f", {_literal(o)}" for o in options)
    consts = "".join(f"{name} = {_literal(value)}\n" for name, value in flags)
    if where is None:
        head = "_law_source = __wpsim_law__  # noqa: F821 (injected before execution)"
    else:
        module, qualname = where
        top, _, rest = qualname.partition(".")
        head = f"from {module} import {top} as _law_owner\n\n_law_source = _law_owner"
        head += "".join(f".{part}" for part in rest.split(".")) if rest else ""
    return f"""{_BEGIN}
{head}

_law = (
    _law_source
    if isinstance(_law_source, numba.core.dispatcher.Dispatcher)
    else numba.njit(inline="always")(_law_source)
)


@numba.njit(inline="always")
def _call_law(err, ref, gains, memory):
    return _law(err, ref, gains, memory{args})


# compile-time flags of this kernel (numba freezes module globals into the compiled code)
{consts}
{_END}"""


def _fused_source(
    where: tuple[str, str] | None,
    options: tuple[object, ...],
    flags: tuple[tuple[str, object], ...],
) -> str:
    template = (_HERE / "template_fused.py").read_text()
    head, rest = template.split(_BEGIN)
    _, tail = rest.split(_END)
    return head + _law_block(where, options, flags) + tail


def _write_once(path: Path, text: str) -> None:
    """Create ``path`` with ``text`` unless it exists (atomic; never rewrites a file)."""
    if path.exists():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".py")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        with contextlib.suppress(FileExistsError):  # another process was first: same text
            os.link(tmp, path)
    finally:
        os.unlink(tmp)


def _load(name: str, path: Path) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _dispatchers(module: types.ModuleType, names: tuple[str, ...]) -> list[object]:
    return [getattr(module, n) for n in names]


def _compiled(module: types.ModuleType, names: tuple[str, ...], warm: object) -> bool:
    """Compile (or load) the kernels by calling ``warm`` on dummy arguments; whether every one
    came from numba's cache."""
    warm(module)
    stats = [d.stats for d in _dispatchers(module, names)]
    return all(s.cache_misses == {} or not any(s.cache_misses.values()) for s in stats) and all(
        any(s.cache_hits.values()) for s in stats
    )


def fused(
    law: object,
    options: tuple[object, ...],
    warm: object,
    flags: tuple[tuple[str, object], ...] = (),
) -> Kernel:
    """The fused kernel of ``law`` with its variant ``options`` (literals passed after
    ``memory``) and the compile-time ``flags`` of the template (name, literal) pairs, compiled
    or loaded; ``warm(module)`` calls ``module.run`` once on dummy arguments of the real
    types."""
    fn = law_function(law)
    where = _importable(fn)
    h = hashlib.sha256(_SOURCES_HASH.encode())
    if where is not None:
        src = inspect.getsourcefile(fn)
        h.update(Path(src).read_bytes() if src else fn.__code__.co_code)
        h.update(repr(where).encode())
    else:
        h.update(f"{fn.__module__}.{fn.__qualname__}:{id(fn)}".encode())
    h.update(repr(tuple(options)).encode())
    h.update(repr(tuple(flags)).encode())
    key = h.hexdigest()[:20]
    with _LOCK:
        if key in _LOADED:
            k = _LOADED[key]
            return Kernel(k.module, k.path, key, 0.0, k.cached)
        t0 = time.perf_counter()
        source = _fused_source(where, tuple(options), tuple(flags))
        stem = "".join(ch if ch.isalnum() else "_" for ch in fn.__name__)[:40]
        name = f"wpsim_kernel_{stem}_{key}"
        if where is None:
            module = types.ModuleType(name)
            module.__dict__["__wpsim_law__"] = fn
            code = source.replace("cache=True", "cache=False")
            exec(compile(code, f"<wpsim kernel {fn.__qualname__}>", "exec"), module.__dict__)
            path = None
        else:
            path = cache_dir() / f"{name}.py"
            _write_once(path, source)
            module = _load(name, path)
        cached = _compiled(module, ("run",), warm) if path is not None else False
        kernel = Kernel(module, path, key, time.perf_counter() - t0, cached)
        _LOADED[key] = kernel
        return kernel


def batched(warm: object) -> Kernel:
    """The compiled halves of the batched path (one module for every controller)."""
    key = _SOURCES_HASH[:20]
    with _LOCK:
        if "batched" + key in _LOADED:
            k = _LOADED["batched" + key]
            return Kernel(k.module, k.path, key, 0.0, k.cached)
        t0 = time.perf_counter()
        name = f"wpsim_kernel_batched_{key}"
        path = cache_dir() / f"{name}.py"
        _write_once(path, (_HERE / "template_batched.py").read_text())
        module = _load(name, path)
        cached = _compiled(module, ("start", "before", "after"), warm)
        kernel = Kernel(module, path, key, time.perf_counter() - t0, cached)
        _LOADED["batched" + key] = kernel
        return kernel
