"""Kernel compilation (issue 21): each specialisation cold (a fresh process, an empty kernel
cache) and warm (a second fresh process that loads it from the cache), and every built-in
controller under both robot models in one process.

A specialisation is a robot model's lane module plus one fused kernel (the six built-in laws,
dispatched by law id, or a user's law) or the batched path's halves (:mod:`wpsim.kernel.build`).
Each case runs ``wpsim.sim.simulate`` once per controller and model in a subprocess and records
``cold_s`` and ``warm_s`` (the wall time of the subprocess to its last result: interpreter,
imports, compilation or loading, one short run each), ``cold_compile_s``/``warm_compile_s`` (the
part that ``SimResult.compile_seconds`` reports) and, as the machine's reference measured in the
same session, ``reference_s``: a fresh process that imports wpsim and compiles one small numba
function (``cold_ratio`` = cold_s / reference_s).

Targets (issue 21, a quiet 2-core machine): every built-in controller under both robot models
ready in ≤ 60 s in one process, and in ≤ 5 s in a second process (case ``all-builtins``).

Under ``--benchmark-disable`` (the test suite) a case checks only that a second process loads
what a first one compiled into the shared kernel cache, which costs seconds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import pytest

from wpsim.controllers import BUILTIN

#: Each case: (controllers, robot models).
CASES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "builtin-ideal": (("new",), ("ideal",)),
    "builtin-realistic": (("new",), ("realistic",)),
    "user-law-ideal": (("examples.my_law:LineOfSight",), ("ideal",)),
    "batched-ideal": (("examples.my_batched:CrossTrack",), ("ideal",)),
    "batched-realistic": (("examples.my_batched:CrossTrack",), ("realistic",)),
    "all-builtins": (tuple(BUILTIN), ("ideal", "realistic")),
}

_PROBE = """
import json, sys, time
t0 = time.perf_counter()
from wpsim import controllers, paths, sim
runs = []
for model in json.loads(sys.argv[2]):
    for name in json.loads(sys.argv[1]):
        r = sim.simulate(paths.turn(135.0), controllers.get(name), robot_model=model)
        runs.append([name, model, r.compile_seconds, r.compiled_from_cache])
print(json.dumps({"total_s": time.perf_counter() - t0, "runs": runs}))
"""

_REFERENCE = """
import time
t0 = time.perf_counter()
import math
import numba
import wpsim

@numba.njit(cache=False)
def f(a):
    s = 0.0
    for i in range(a.shape[0]):
        s += math.sin(a[i]) * math.sqrt(abs(a[i]))
    return s

import numpy as np
f(np.ones(3))
print(time.perf_counter() - t0)
"""


def _run(code: str, cache: str, *args: str) -> str:
    env = {**os.environ, "WPSIM_KERNEL_CACHE": cache}
    out = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),  # examples/ importable
    )
    return out.stdout


def _probe(cache: str, names: tuple[str, ...], models: tuple[str, ...]) -> dict:
    return json.loads(_run(_PROBE, cache, json.dumps(names), json.dumps(models)))


@pytest.fixture(scope="session")
def reference_s() -> float:
    """Seconds for a fresh process to import wpsim and compile one small numba function (min of
    3), this session: the machine's speed at compiling."""
    with tempfile.TemporaryDirectory() as cache:
        return min(float(_run(_REFERENCE, cache)) for _ in range(3))


@pytest.mark.parametrize("case", list(CASES))
def bench_compile(benchmark, case: str, request: pytest.FixtureRequest) -> None:
    benchmark.group = "kernel compilation"
    names, models = CASES[case]
    if benchmark.disabled:
        # the suite's check: a second process loads what the first put in the shared cache
        if case != "builtin-ideal":
            pytest.skip("run by nox -s bench (a cold compilation costs tens of seconds)")
        from wpsim.kernel.build import cache_dir

        shared = str(cache_dir())
        _probe(shared, names, models)
        second = _probe(shared, names, models)
        assert all(cached for _n, _m, _s, cached in second["runs"]), second
        benchmark.pedantic(lambda: None, rounds=1, iterations=1)
        return
    reference = request.getfixturevalue("reference_s")
    with tempfile.TemporaryDirectory() as cache:

        def cold() -> dict:
            for entry in os.listdir(cache):
                subprocess.run(["rm", "-rf", os.path.join(cache, entry)], check=True)
            return _probe(cache, names, models)

        first = benchmark.pedantic(cold, rounds=1, iterations=1)
        second = _probe(cache, names, models)
        files = sorted(e for e in os.listdir(cache) if e.endswith(".py"))
    # a wrong answer fails: the first process compiled, the second loaded everything
    assert not all(cached for _n, _m, _s, cached in first["runs"])
    assert all(cached for _n, _m, _s, cached in second["runs"]), second
    info = benchmark.extra_info
    info["controllers"] = list(names)
    info["robot_models"] = list(models)
    info["cold_s"] = first["total_s"]
    info["warm_s"] = second["total_s"]
    info["cold_compile_s"] = sum(s for _n, _m, s, _c in first["runs"])
    info["warm_compile_s"] = sum(s for _n, _m, s, _c in second["runs"])
    info["kernel_modules"] = files
    info["reference_s"] = reference
    info["cold_ratio"] = first["total_s"] / reference
    info["warm_ratio"] = second["total_s"] / reference
