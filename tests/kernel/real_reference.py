"""Write the realistic model's outputs: every built-in controller under the realistic preset with
both integrators, and the new law under variants that switch the odometry, the fixes and the
noise on and off (each a compile-time variant of the kernel before issue 21), metrics and full
traces.

``python tests/kernel/real_reference.py OUT.npz`` writes them with whatever wpsim is first on
``sys.path`` (issue 21: run it on the commit before the kernel rewrite to get the reference).
``WPSIM_REF_CONTROLLERS=standard,new`` limits the controllers (each compiled twice, and three
more variants, by a kernel before issue 21).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from wpsim import paths
from wpsim.controllers import available, get
from wpsim.realism import REALISTIC
from wpsim.sim import SimSettings, simulate

#: (label, model) of the variants run with the new law.
VARIANTS = (
    ("no-fixes", REALISTIC.replace(fix_rate=0.0)),
    (
        "no-noise",
        REALISTIC.replace(wheel_scale_sigma=0.0, slip_sigma=0.0, fix_rate=0.0),
    ),
    (
        "true-pose",
        REALISTIC.replace(
            estimator="true",
            fix_rate=0.0,
            encoder_ticks=0,
            wheel_scale_sigma=0.0,
            slip_sigma=0.0,
            motor_tau=0.05,
            deadband=0.2,
        ),
    ),
)


def _add(out: dict[str, np.ndarray], tag: str, res: object) -> None:
    for col in res.metrics.columns:  # type: ignore[attr-defined]
        if col in ("controller", "path"):
            continue
        out[f"{tag}/m/{col}"] = res.metrics[col].to_numpy()  # type: ignore[attr-defined]
    for col, val in res.trace.to_polars().to_dict(as_series=False).items():  # type: ignore[attr-defined]
        out[f"{tag}/t/{col}"] = np.asarray(val)


def outputs() -> dict[str, np.ndarray]:
    polys = [*paths.paper_scenarios(), paths.turn(135.0)]
    polys += paths.random_polylines(4, np.random.default_rng(11))
    out: dict[str, np.ndarray] = {}
    names = os.environ.get("WPSIM_REF_CONTROLLERS")
    for name in names.split(",") if names else available():
        for integ in ("euler", "exact"):
            res = simulate(
                polys,
                get(name),
                settings=SimSettings(integrator=integ),
                trace=True,
                robot_model=REALISTIC,
            )
            _add(out, f"{name}/{integ}", res)
    for label, model in VARIANTS:
        res = simulate(polys, get("new"), trace=True, robot_model=model)
        _add(out, f"new/{label}", res)
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **outputs())
