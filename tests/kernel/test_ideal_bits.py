"""Issue 13: the ideal robot model gives the bits of the simulator before the realism stages.

``ideal_digests.json`` holds the SHA-256 (first 128 bits) and dtype of every metric and trace
column of :func:`tests.kernel.ideal_reference.outputs` (every built-in controller, both
integrators, the paper's scenarios and six random sharp-turn polylines), computed on main at
37f6f6d, before the realism stages and the unrolled-Taylor kernel (9246f92), with::

    git archive 37f6f6d | tar -x -C /tmp/wpsim_main
    PYTHONPATH=/tmp/wpsim_main python tests/kernel/ideal_reference.py /tmp/ideal_main.npz

and then hashed (see :func:`digest`). The safety metrics (:data:`wpsim.metrics.SAFETY_COLUMNS`)
came later and have no digest: they are new outputs, checked in tests/test_safety.py; every
output that existed then must still be there, with the same bits.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from tests.kernel.ideal_reference import outputs
from wpsim.metrics import SAFETY_COLUMNS
from wpsim.realism import IDEAL
from wpsim.sim import simulate

DIGESTS = Path(__file__).with_name("ideal_digests.json")


def digest(a: np.ndarray) -> str:
    return f"{a.dtype.str}:{hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:32]}"


def test_ideal_is_bit_identical_to_before() -> None:
    expected = json.loads(DIGESTS.read_text())
    got = {k: digest(v) for k, v in outputs().items()}
    assert set(expected) <= set(got), sorted(set(expected) - set(got))
    assert {k.rsplit("/", 1)[1] for k in set(got) - set(expected)} <= set(SAFETY_COLUMNS)
    differing = sorted(k for k in expected if got[k] != expected[k])
    assert differing == []


def test_ideal_by_name_and_by_value() -> None:
    from wpsim import paths
    from wpsim.controllers import get

    base = simulate(paths.turn(135.0), get("new"), trace=True)
    for model in ("ideal", IDEAL, IDEAL.replace(noise_seed=9)):
        res = simulate(paths.turn(135.0), get("new"), trace=True, robot_model=model)
        assert res.run.to_polars().equals(base.run.to_polars())
        assert res.trace is not None
        assert base.trace is not None
        assert res.trace.to_polars().equals(base.trace.to_polars())
        assert "est_x" not in res.trace.columns
