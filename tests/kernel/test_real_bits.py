"""Issue 21: the kernel rewrite keeps the realistic model's results, bit for bit.

``real_digests.json`` holds the SHA-256 (first 128 bits) and dtype of every metric and trace
column of :func:`tests.kernel.real_reference.outputs` for the standard and new laws (both
integrators under the realistic preset, and the new law without fixes, without noise and on the
true pose with motor lag: each a compile-time variant before the rewrite, a run-time switch
after), computed at 0c7fe5b, the last commit before the rewrite (it has the EKF's full G), with::

    git worktree add /tmp/old 0c7fe5b
    cd /tmp/old && WPSIM_REF_CONTROLLERS=standard,new \\
        python tests/kernel/real_reference.py /tmp/real_old.npz

and then hashed (see :func:`tests.kernel.test_ideal_bits.digest`).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.kernel import real_reference
from tests.kernel.test_ideal_bits import digest

DIGESTS = Path(__file__).with_name("real_digests.json")


def test_realistic_is_bit_identical_to_before_the_rewrite(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WPSIM_REF_CONTROLLERS", "standard,new")
    expected = json.loads(DIGESTS.read_text())
    got = {k: digest(v) for k, v in real_reference.outputs().items()}
    assert set(got) == set(expected)
    assert sorted(k for k in expected if got[k] != expected[k]) == []
