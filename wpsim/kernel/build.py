"""Compiling the kernels: one cached module per robot model, every controller ready in seconds.

Design (issue 21). numba's on-disk cache (``cache=True``) keys a compiled function by its source
file's path, modification time and size. It does not see the functions it calls: a kernel that
took the control law as an argument or closed over it could not be cached, or would be served
stale after the law changed. So kernels are modules generated from templates into the kernel
cache directory, each named by a hash of everything its compiled code depends on (the kernel
sources, the laws' source files and qualified names, the types of their options, and the
wpsim, numba, numpy and Python versions): a changed law or a new wpsim gets a new file and a
fresh compilation; an unchanged one is found on disk and numba loads it.

- a **lane module** per robot model (:mod:`wpsim.kernel.template_lanes` with ``REAL`` False or
  True): every stage but the law, and the batched path's halves;
- a **fused kernel** per robot model and set of laws (:mod:`wpsim.kernel.template_fused`): phase A
  with the laws compiled in, dispatched by a run-time ``law_id``, and the loop over steps that
  calls the lane module's phases. The six built-in laws share one (``sim.builtin_laws``); a
  user's law has its own. The integrator, the odometry, fix and noise switches and the laws'
  options are run-time values, so no other variant is ever compiled.

Compile time is mostly numba's own (typing, and ``inline="always"``'s copy of each inlined
function's IR: measured with cProfile on the kernel before issue 21, 55 % of its compile time
went to ``copy.deepcopy``, 6 % to LLVM), so each stage is inlined once per module: the phases
are functions of their own, called once per tick, and the lane module's are compiled once per
machine and linked into every fused kernel from numba's cache.

Where: ``$WPSIM_KERNEL_CACHE`` if set, else ``$XDG_CACHE_HOME/wpsim/kernels``, else
``~/.cache/wpsim/kernels``; numba's ``.nbi``/``.nbc`` files go into its ``__pycache__``. Files
are created atomically (``os.link`` of a finished temporary file) and never rewritten (which
would change their modification time and invalidate numba's index). A lock file per module
(``fcntl.flock``) makes a second process that needs a kernel another is compiling wait, then
load it: no kernel is compiled twice on one machine at once. A law that cannot be imported by
name (defined in ``__main__`` without a file, in a function, or in a notebook) is compiled in
memory, uncached.

Measured: ``bench/bench_compile.py`` (docs/performance.md).
"""

from __future__ import annotations

import contextlib
import difflib
import fcntl
import hashlib
import importlib.util
import inspect
import logging
import os
import re
import sys
import tempfile
import threading
import time
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

import wpsim
from wpsim._types import F64

_HERE = Path(__file__).resolve().parent
#: Sources whose text enters every kernel's hash.
_KERNEL_SOURCES = (
    "records.py",
    "stages.py",
    "safety.py",
    "template_lanes.py",
    "template_fused.py",
)
_LOCK = threading.Lock()
_LOADED: dict[str, Kernel] = {}
#: The robot models a kernel is specialised for (the lane module's ``REAL``).
MODELS = ("ideal", "real")
#: Where a cold compile of a user's law is announced (``wpsim.cli`` shows it on a terminal).
log = logging.getLogger(__name__)
#: Wall time of a cold compile of a user's law, s, for the announcement: examples/my_law.py
#: under new names took 6.7 s and 7.2 s (``kernel.compile_seconds`` of ``wpsim run --json``,
#: lane modules already cached, as after the first wpsim command on a machine; a shared 2-core
#: machine at load 7), and issue 26 saw 14.9 s on a terminal: about 10 s.
COLD_COMPILE_SECONDS = 10


@dataclass(frozen=True, slots=True)
class Kernel:
    """A compiled kernel module.

    Attributes:
        module: the generated module (``run`` for a fused kernel; ``start``, ``before`` and
            ``after`` for the batched path: a lane module).
        path: its source file (None when compiled in memory).
        key: the hash in its name.
        compile_seconds: wall time to generate, import and compile (or load) it in this
            process, s (waiting for another process that compiles it included); 0 for later
            uses in the same process.
        cached: whether numba loaded every function from its on-disk cache (no compilation).
    """

    module: types.ModuleType
    path: Path | None
    key: str
    compile_seconds: float
    cached: bool


@dataclass(frozen=True, slots=True)
class Law:
    """A control law as a fused kernel compiles it: the function and the types of its
    ``law_options`` (bool, int or float; the values are run-time arguments)."""

    fn: types.FunctionType
    option_types: tuple[type, ...]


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


def option_types(options: tuple[object, ...]) -> tuple[type, ...]:
    """The kernel's type of each law option: bool, int or float."""
    out: list[type] = []
    for o in options:
        if isinstance(o, bool):
            out.append(bool)
        elif isinstance(o, int):
            out.append(int)
        elif isinstance(o, float) and np.isfinite(o):
            out.append(float)
        else:
            raise TypeError(f"law options must be finite bools, ints or floats, got {o!r}")
    return tuple(out)


def option_values(options: tuple[object, ...]) -> F64:
    """The run-time ``lopt`` array of a law's options (at least one entry)."""
    return np.array([float(o) for o in options] or [0.0], dtype=np.float64)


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


_CONVERT = {bool: "lopt[{i}] != 0.0", int: "int(lopt[{i}])", float: "lopt[{i}]"}


def _laws_block(laws: tuple[Law, ...], where: list[tuple[str, str] | None]) -> str:
    """The LAWS block of a fused kernel: each law imported (or injected) and compiled inline,
    and ``_call_law`` dispatching by ``law_id`` (the last law for any other id)."""
    lines = []
    for i, at in enumerate(where):
        if at is None:
            lines.append(f"_law_source_{i} = __wpsim_law_{i}__  # noqa: F821 (injected)")
        else:
            module, qualname = at
            top, _, rest = qualname.partition(".")
            tail = "".join(f".{part}" for part in rest.split(".")) if rest else ""
            lines.append(f"from {module} import {top} as _law_owner_{i}")
            lines.append(f"_law_source_{i} = _law_owner_{i}{tail}")
        lines.append(
            f"_law_{i} = (\n    _law_source_{i}\n"
            f"    if isinstance(_law_source_{i}, numba.core.dispatcher.Dispatcher)\n"
            f"    else numba.njit(inline='always')(_law_source_{i})\n)"
        )
    body = [
        "",
        "",
        "@numba.njit(inline='always')",
        "def _call_law(law_id, err, ref, gains, memory, lopt):",
    ]
    for i, law in enumerate(laws):
        args = "".join(", " + _CONVERT[t].format(i=j) for j, t in enumerate(law.option_types))
        call = f"_law_{i}(err, ref, gains, memory{args})"
        if i < len(laws) - 1:
            body.append(f"    if law_id == {i}:\n        return {call}")
        else:
            body.append(f"    return {call}")
    return "\n".join(lines + body) + "\n"


def _replace_block(text: str, marker: str, block: str) -> str:
    begin = f"# --- {marker}: the generator replaces this block ---"
    end = f"# --- end {marker} ---"
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    return f"{head}{begin}\n{block}\n{end}{tail}"


@contextlib.contextmanager
def _machine_lock(path: Path) -> Iterator[float]:
    """Hold an exclusive lock on ``path``'s ``.lock`` file (so that no kernel is compiled twice
    on one machine at once: a second process waits here, then loads what the first compiled).
    Yields the seconds waited."""
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(path.with_suffix(".lock"), "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield time.perf_counter() - t0
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _write_once(path: Path, text: str) -> None:
    """Create ``path`` with ``text`` unless it exists (atomic; never rewrites a file, which
    would change its modification time and so invalidate numba's index)."""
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


def _compiled(module: types.ModuleType, names: tuple[str, ...], warm: Callable) -> bool:
    """Compile (or load) the kernels by calling ``warm`` on dummy arguments; whether every one
    came from numba's cache."""
    warm(module)
    stats = [getattr(module, n).stats for n in names]
    return all(s.cache_misses == {} or not any(s.cache_misses.values()) for s in stats) and all(
        any(s.cache_hits.values()) for s in stats
    )


def _model(real: bool) -> str:
    return MODELS[1] if real else MODELS[0]


def lanes(real: bool) -> types.ModuleType:
    """The lane module of a robot model (imported, nothing compiled yet: its functions compile,
    or load from numba's cache, when a kernel that calls them does)."""
    model = _model(real)
    key = hashlib.sha256(f"{_SOURCES_HASH} lanes {model}".encode()).hexdigest()[:20]
    name = f"wpsim_kernel_lanes_{model}_{key}"
    with _LOCK:
        if name in sys.modules:
            return sys.modules[name]
        text = _replace_block(
            (_HERE / "template_lanes.py").read_text(), "MODEL", f"REAL = {bool(real)!r}"
        )
        path = cache_dir() / f"{name}.py"
        with _machine_lock(path):
            _write_once(path, text)
        return _load(name, path)


def batched(real: bool, warm: Callable) -> Kernel:
    """The batched path's compiled halves (``start``, ``before``, ``after``) of a robot model:
    its lane module, compiled or loaded; one for every batched controller."""
    module = lanes(real)
    key = module.__name__
    with _LOCK:
        if key in _LOADED:
            k = _LOADED[key]
            return Kernel(k.module, k.path, key, 0.0, k.cached)
    t0 = time.perf_counter()
    path = Path(module.__file__)
    with _machine_lock(path):
        cached = _compiled(module, ("start", "before", "after"), warm)
    kernel = Kernel(module, path, key, time.perf_counter() - t0, cached)
    with _LOCK:
        _LOADED[key] = kernel
    return kernel


def fused(laws: tuple[Law, ...], real: bool, warm: Callable, label: str = "laws") -> Kernel:
    """The fused kernel of ``laws`` (called by index, ``law_id``) for a robot model, compiled
    or loaded; ``warm(module)`` calls ``module.run`` once on dummy arguments of the real types.
    ``label`` names the generated file (its hash keeps it apart from any other)."""
    model = _model(real)
    where = [_importable(law.fn) for law in laws]
    h = hashlib.sha256(f"{_SOURCES_HASH} fused {model}".encode())
    for law, at in zip(laws, where, strict=True):
        if at is not None:
            src = inspect.getsourcefile(law.fn)
            h.update(Path(src).read_bytes() if src else law.fn.__code__.co_code)
            h.update(repr(at).encode())
        else:
            h.update(f"{law.fn.__module__}.{law.fn.__qualname__}:{id(law.fn)}".encode())
        h.update(repr(tuple(t.__name__ for t in law.option_types)).encode())
    key = h.hexdigest()[:20]
    with _LOCK:
        if key in _LOADED:
            k = _LOADED[key]
            return Kernel(k.module, k.path, key, 0.0, k.cached)
    t0 = time.perf_counter()
    lane_module = lanes(real)
    text = (_HERE / "template_fused.py").read_text()
    text = _replace_block(text, "LANES", f"import {lane_module.__name__} as lanes")
    text = _replace_block(text, "LAWS", _laws_block(laws, where))
    stem = "".join(ch if ch.isalnum() else "_" for ch in label)[:40]
    name = f"wpsim_kernel_{stem}_{model}_{key}"
    if label != "builtin":  # a user's law: numba's error becomes one line (ValueError)
        warm = _reporting(warm, laws)
    if any(at is None for at in where):  # not importable by name: compiled in memory, uncached
        module = types.ModuleType(name)
        for i, law in enumerate(laws):
            module.__dict__[f"__wpsim_law_{i}__"] = law.fn
        code = text.replace("cache=True", "cache=False")
        exec(compile(code, f"<wpsim kernel {label}>", "exec"), module.__dict__)
        log.info(f"compiling {label} (first use in this process, about {COLD_COMPILE_SECONDS} s)")
        warm(module)
        path, cached = None, False
    else:
        path = cache_dir() / f"{name}.py"
        with _machine_lock(path):
            _write_once(path, text)
            module = _load(name, path)
            if label != "builtin" and not any(path.parent.glob(f"__pycache__/{name}.*.nbi")):
                log.info(f"compiling {label} (first use, about {COLD_COMPILE_SECONDS} s)")
            cached = _compiled(module, ("run",), warm)
    kernel = Kernel(module, path, key, time.perf_counter() - t0, cached)
    with _LOCK:
        _LOADED[key] = kernel
    return kernel


def _reporting(warm: Callable, laws: tuple[Law, ...]) -> Callable:
    """``warm`` with numba's errors on ``laws`` turned into a ValueError of one line."""

    def checked(module: types.ModuleType) -> None:
        try:
            warm(module)
        except numba.core.errors.NumbaError as exc:
            raise ValueError(law_error(laws, exc)) from None

    return checked


def law_error(laws: tuple[Law, ...], exc: BaseException) -> str:
    """One line for a law numba cannot compile: the law, its file and line, numba's reason,
    and for an unknown attribute of ``err`` or ``ref`` their fields (:mod:`.records`)."""
    from wpsim.kernel.records import Err, Ref

    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    reason = next(
        (ln for ln in lines if not ln.startswith(("Failed in", "During:", "File ", "<source"))),
        lines[0] if lines else type(exc).__name__,
    )
    files = {Path(inspect.getsourcefile(law.fn) or "").name for law in laws}
    where = ""
    for ln in lines:
        m = re.match(r'File "([^"]+)", line (\d+)', ln)
        if m and Path(m.group(1)).name in files:
            where = f" ({Path(m.group(1)).name}, line {m.group(2)})"
            break
    names = ", ".join(law.fn.__name__ for law in laws)
    message = f"the law {names}{where} does not compile with numba: {reason}"
    m = re.search(r"Unknown attribute '(\w+)' of type (Err|Ref)\b", reason)
    if m:
        record = Err if m.group(2) == "Err" else Ref
        close = difflib.get_close_matches(m.group(1), record._fields, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        message = (
            f"the law {names}{where} reads {m.group(2).lower()}.{m.group(1)}, which does not "
            f"exist{hint}; err has {', '.join(Err._fields)}; ref has {', '.join(Ref._fields)} "
            "(wpsim/kernel/records.py)"
        )
    return message
