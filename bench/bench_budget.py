"""How fast a config that would exhaust the machine is refused (wpsim.budget).

``bench_refusal``: ``wpsim sweep --scenarios random --seeds 0:1000000000000`` (a trillion runs),
called in this process through :func:`wpsim.cli.main`: the config is parsed, its cost estimated
from the counts alone, and the sweep refused in one line with exit status 2. That no work
starts is tested by tests/test_budget.py; the target here is the speed of the refusal: the
estimate is arithmetic on counts (microseconds), so a second is a bound, not a target, and a
refusal slower than :data:`BOUND_S` is a bug (the estimate enumerated something).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from wpsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
ARGV = ["sweep", "--scenarios", "random", "--seeds", "0:1000000000000", "--out", "/nonexistent/x"]
#: The refusal's bound, s (CPU time of the benchmarking process).
BOUND_S = 1.0


def _refuse() -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(ARGV)
    return code, err.getvalue()


def bench_refusal(benchmark, monkeypatch) -> None:
    benchmark.group = "budget"
    monkeypatch.chdir(ROOT)
    code, err = benchmark.pedantic(_refuse, rounds=5, iterations=1, warmup_rounds=1)
    assert code == 2
    assert err.count("\n") == 1
    assert "too large to start" in err
    if benchmark.stats is None:
        return
    benchmark.extra_info["seconds"] = benchmark.stats.stats.min
    assert benchmark.stats.stats.max < BOUND_S
