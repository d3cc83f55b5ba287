"""Issue 21: the fused kernel and the batched path run the same stages, written once.

The batched eq. 8 of ``examples/my_batched.py`` gives the built-in ``new`` law's numbers bit for
bit on both paths, under the ideal robot and under the realistic one (where the batched
controller is called only for the robots at a control update).
"""

from __future__ import annotations

import numpy as np
import pytest

from examples.my_batched import CrossTrack as BatchedCrossTrack
from wpsim import paths
from wpsim.controllers import get
from wpsim.sim import SimSettings, simulate


@pytest.mark.parametrize("robot_model", ["ideal", "realistic"])
@pytest.mark.parametrize("integrator", ["euler", "exact"])
def test_batched_equals_fused(robot_model: str, integrator: str) -> None:
    polys = [*paths.paper_scenarios(), *paths.random_polylines(5, np.random.default_rng(21))]
    settings = SimSettings(integrator=integrator)
    fused = simulate(polys, get("new"), settings=settings, trace=True, robot_model=robot_model)
    batched = simulate(
        polys, BatchedCrossTrack(), settings=settings, trace=True, robot_model=robot_model
    )
    assert fused.engine == "fused"
    assert batched.engine == "batched"
    assert batched.metrics.drop("controller").equals(fused.metrics.drop("controller"))
    assert fused.trace is not None
    assert batched.trace is not None
    assert batched.trace.to_polars().equals(fused.trace.to_polars())
