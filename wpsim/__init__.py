"""wpsim: benchmark suite and experiment pipeline for waypoint-tracking controllers.

The simulator follows Fig. 4 of the paper in ``../shared/paper`` ("Development of Waypoint
Tracking Controller for Differential Drive Mobile Robot"). All lengths are in mm, velocities in
mm/s and rad/s, time in s, unless a docstring says otherwise.
"""

from __future__ import annotations

import os

# Results must not depend on the CPU (issue 22): numba's SVML (Intel's vector maths, used when
# the icc_rt package is installed) would vectorise the compiled loops of wpsim.kernel.fmath and
# round differently from libm's scalar functions. Set before numba is first imported.
os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")

__version__ = "0.1.0"

#: Names of this package that are loaded on first use (PEP 562), module -> name: ``import
#: wpsim`` stays light (no numba, polars or matplotlib), and ``wpsim.evaluate`` is there when
#: asked for. tests/test_layers.py allows these imports of higher layers from here and no other.
LAZY: dict[str, tuple[str, str]] = {"evaluate": ("wpsim.evaluation", "evaluate")}


def __getattr__(name: str) -> object:
    if name in LAZY:
        import importlib

        module, attr = LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'wpsim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *LAZY])
