"""A user's own controller as one batched numpy call per step (for code numba cannot compile).

Run it from the repository root (the directory that holds ``examples/``)::

    wpsim run --controller examples.my_batched:CrossTrack --scenario turn --turn-deg 135
    wpsim evaluate examples.my_batched:CrossTrack --out reports/example-batched

The second gives it a scorecard beside the six built-ins (docs/evaluate.md); as it is eq. 8, it
ranks exactly where ``new`` does.

When to use the batched interface. Only when the control law cannot be compiled by numba: it
calls into another library, walks Python objects, or is being prototyped in a notebook. The law
gets the whole batch at once (N robots, (N,) arrays) and must not loop over robots; a branch
becomes a mask and ``np.where``. wpsim compiles everything around it (selector, errors, limits,
wheels, metrics, posture; :mod:`wpsim.kernel.template_lanes`) and calls it once per step
(under a robot model with a control period, once per step for the robots at a control update). Cost,
measured for this eq. 8 (``bench/bench_sim.py::bench_simulator[batched-N]``): 26 µs per step at
N = 1 (numpy's and Python's per-call overhead), 85 ns per robot-step at N = 1024 and 31 ns at
N = 16 384, against 0.3 µs per step, 19 ns and 21 ns for the same law compiled
(``wpsim.controllers.CrossTrack``, ``bench_simulator[fused-1-N]``). Prefer a scalar law
(``examples/my_law.py``) whenever you can.

This is the paper's eq. 8 as wpsim implemented it in numpy before the compiled kernel; it gives
the same numbers as the built-in ``new`` controller, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpsim.controllers import Command, Reference
from wpsim.errors import TrackingError


@dataclass(frozen=True, slots=True)
class CrossTrack:
    """The paper's eq. 8 on (N,) arrays: v = v_r cos θ_e, ω = ω_r + v_r (k1 T + k2 sin θ_e).

    Gains ``k1`` (1/mm²) and ``k2`` (1/mm), the paper's point "A" by default."""

    name: str = "new_batched"
    gain_names: tuple[str, ...] = ("k1", "k2")
    default_gains: tuple[float, ...] = (1.51, 45.84)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 50.0), (0.0, 50.0))
    memory_size: int = 0

    def command(
        self, err: TrackingError, ref: Reference, gains: np.ndarray, memory: np.ndarray
    ) -> Command:
        r = ref.robot
        k1, k2 = gains[:, 0], gains[:, 1]
        v = r.v_ref * err.cos_theta_e  # eq. 8, first row
        omega = k1 * err.cross_track  # eq. 8, second row
        omega += k2 * err.sin_theta_e
        omega *= r.v_ref
        if r.omega_ref:
            omega += r.omega_ref
        return Command(v, omega)
