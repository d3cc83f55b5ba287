"""Write (or compare with) the ideal model's outputs: every built-in controller, both
integrators, the paper's scenarios and random sharp turns, metrics and full traces.

``python tests/kernel/ideal_reference.py OUT.npz`` writes them with whatever wpsim is first on
``sys.path`` (run it on main's tree to get the reference of issue 13's "ideal is bit-identical").
"""

from __future__ import annotations

import sys

import numpy as np

from wpsim import paths
from wpsim.controllers import available, get
from wpsim.sim import SimSettings, simulate


def outputs() -> dict[str, np.ndarray]:
    polys = [*paths.paper_scenarios(), paths.turn(135.0)]
    polys += paths.random_polylines(6, np.random.default_rng(7))
    out: dict[str, np.ndarray] = {}
    for name in available():
        for integ in ("euler", "exact"):
            res = simulate(polys, get(name), settings=SimSettings(integrator=integ), trace=True)
            tag = f"{name}/{integ}"
            for col in res.metrics.columns:
                if col in ("controller", "path"):
                    continue
                out[f"{tag}/m/{col}"] = res.metrics[col].to_numpy()
            assert res.trace is not None
            for col, val in res.trace.to_polars().to_dict(as_series=False).items():
                out[f"{tag}/t/{col}"] = np.asarray(val)
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **outputs())
