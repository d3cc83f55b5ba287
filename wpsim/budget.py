"""What a sweep or a tuning would cost, estimated from its configuration alone, and the limits
beyond which wpsim refuses to start one without ``--allow-large``.

A config such as ``seeds = "0:1000000000000"``, ``dt = 1e-9`` or a batch of 10^9 robots would
run for years, fill the disk or exhaust the memory; worse, it would fail only after hours. So
:meth:`wpsim.sweep.SweepConfig.cost` and :meth:`wpsim.tune.config.TuneConfig.cost` estimate

- **runs**: simulations;
- **robot-steps**: an upper bound, every run going on to its time limit (the given ``t-max``, or
  the default bound from the path's length: ``3 L / v_r + 20 s`` for a sweep, ``2 L / v_r`` for a
  tuning), i.e. ``ceil(t_max / dt) + 1`` samples per run. Robots that arrive stop earlier: the
  shipped random sweep simulates about a sixth of its bound;
- **log bytes**: from the log format's measured bytes per robot-step and per run (below), for
  the robot-steps bound;
- **peak memory**: the runs listed up front plus the largest batch simulated at once;

in arithmetic on counts and path-length bounds (no polyline of a random scenario is drawn, no
range of seeds is listed), so the estimate takes microseconds whatever the size. :meth:`Cost.check`
raises :class:`TooLarge`, a one-line ``ValueError``, when an estimate passes a limit of
:class:`Limits`, unless the config allows it.

The limits, chosen for the machine wpsim is developed on (2 cores, 24 GiB, a 252 GB disk), where
a sweep simulates 1-3 M robot-steps/s (logging included):

- robot-steps: 10^11, a day or more at that rate even when every robot arrives early;
- log: 200 GB, most of such a disk (the random sweep of the main job writes 3.3 GB);
- memory: the machine's physical memory (``os.sysconf``), measured at start.

The per-item constants are measurements (peak RSS by ``/usr/bin/time -f %M``, sizes of the
written files), rounded up:

- sweep log (format 2, ``bench/bench_logging.py``'s split by channel, the random sharp-turn sweep
  with every controller at the default zstd level): the trace 13.9 bytes per robot-step, the
  per-leg statistics 1.6 (logged whatever the trace setting), the Foxglove poses 25 bytes per
  pose sample; each run's info and metrics: 500 bytes;
- sweep memory: 1 kB per path and 0.5 kB per run listed (tracemalloc of ``SweepConfig.runs()``
  on 20 000 random polylines: 0.34 kB and 0.21 kB), 4 kB per lane of the largest batch (peak RSS
  of ``--seeds 0:131072 --batch-size 131072 --t-max 1`` minus ``--batch-size 4096``: 2.4 kB
  without the trace, 3.5 kB with it), 100 MB for the interpreter and libraries;
- tuning memory: 1 kB per lane of a swarm iteration's batch (peak RSS of ``wpsim tune
  --particles 200000`` minus ``--particles 50000``: 0.75 kB) and 1 kB per evaluation kept in the
  history (``--evaluations 400000``: 0.75 kB); tuning log: 100 bytes per evaluation (36 measured).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

__all__ = [
    "LOG_BYTES_PER_LEG_STEP",
    "LOG_BYTES_PER_POSE",
    "LOG_BYTES_PER_RUN",
    "LOG_BYTES_PER_TRACE_STEP",
    "Cost",
    "Limits",
    "TooLarge",
    "format_bytes",
    "machine_memory",
    "samples",
]

#: Sweep log bytes per robot-step with the full trace (see the module docstring).
LOG_BYTES_PER_TRACE_STEP = 15
#: Sweep log bytes per robot-step of the per-leg statistics (logged whatever the trace setting).
LOG_BYTES_PER_LEG_STEP = 2
#: Sweep log bytes per robot per pose sample of the Foxglove pose topics.
LOG_BYTES_PER_POSE = 26
#: Sweep log bytes of each run's info and metrics messages.
LOG_BYTES_PER_RUN = 500
#: Peak-memory terms of a sweep, bytes.
SWEEP_BYTES_BASE = 100_000_000
SWEEP_BYTES_PER_PATH = 1_000
SWEEP_BYTES_PER_RUN = 500
SWEEP_BYTES_PER_LANE = 4_000
#: Peak-memory terms and log size of a tuning, bytes.
TUNE_BYTES_PER_LANE = 1_000
TUNE_BYTES_PER_EVALUATION = 1_000
TUNE_LOG_BYTES_PER_EVALUATION = 100

#: Default limits (see the module docstring).
ROBOT_STEPS_LIMIT = 1e11
LOG_BYTES_LIMIT = 200e9


def machine_memory() -> int:
    """Physical memory of this machine, bytes (16 GiB where the system does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16 * 2**30


def samples(t_max: float, dt: float) -> float:
    """Upper bound on a run's samples (robot-steps): ``ceil(t_max / dt) + 1``; inf if that
    overflows."""
    ratio = t_max / dt
    if not math.isfinite(ratio):
        return math.inf
    return float(math.ceil(ratio - 1e-9) + 1)


@dataclass(frozen=True, slots=True)
class Limits:
    """Where :meth:`Cost.check` refuses: robot-steps (bound), log bytes, memory bytes."""

    robot_steps: float = ROBOT_STEPS_LIMIT
    log_bytes: float = LOG_BYTES_LIMIT
    memory_bytes: float = field(default_factory=lambda: float(machine_memory()))


#: The keys that drive each job's cost, for the message of :meth:`Cost.check`.
_KEYS = {
    "sweep": "seeds, scenarios, dt, t-max, heading-offsets, batch-size",
    "tuning": "evaluations, particles, n-paths, test-paths, replicates, dt, t-max",
}


class TooLarge(ValueError):
    """A config whose estimated cost passes a limit of :class:`Limits`."""


def _count(n: float) -> str:
    if not math.isfinite(n):
        return "an unbounded number of"
    return f"{n:,.0f}" if n < 1e7 else f"{n:.2g}"


def _bytes(n: float) -> str:
    if not math.isfinite(n):
        return "unbounded"
    for unit, size in (("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


#: ``n`` bytes in the largest unit (kB … EB) that keeps it at or above 1 ("2.88 TB").
format_bytes = _bytes


@dataclass(frozen=True, slots=True)
class Cost:
    """The estimated cost of a job (see the module docstring).

    Attributes:
        job: what is estimated ("sweep", "tuning").
        runs: simulations.
        robot_steps: upper bound on the robot-steps (samples) simulated.
        log_bytes: estimated size of the log written, bytes (for the robot-steps bound).
        memory_bytes: estimated peak memory, bytes.
        lanes: robots simulated at once in the largest batch.
    """

    job: str
    runs: float
    robot_steps: float
    log_bytes: float
    memory_bytes: float
    lanes: float

    def excess(self, limits: Limits | None = None) -> list[str]:
        """The limits passed, described ("up to 1e+13 robot-steps (limit 1e+11)"); [] if none."""
        lim = Limits() if limits is None else limits
        out = []
        if self.robot_steps > lim.robot_steps:
            out.append(
                f"up to {_count(self.robot_steps)} robot-steps (limit {lim.robot_steps:.0e})"
            )
        if self.log_bytes > lim.log_bytes:
            out.append(f"a log of up to {_bytes(self.log_bytes)} (limit {_bytes(lim.log_bytes)})")
        if self.memory_bytes > lim.memory_bytes:
            out.append(
                f"about {_bytes(self.memory_bytes)} of memory for {_count(self.runs)} runs, "
                f"{_count(self.lanes)} at once (limit {_bytes(lim.memory_bytes)}, this "
                "machine's memory)"
            )
        return out

    def describe(self) -> str:
        """Every estimate in one phrase."""
        return (
            f"{_count(self.runs)} runs, up to {_count(self.robot_steps)} robot-steps, a log of up "
            f"to {_bytes(self.log_bytes)}, about {_bytes(self.memory_bytes)} of memory"
        )

    def check(self, *, allowed: bool, limits: Limits | None = None) -> None:
        """Raise :class:`TooLarge` if an estimate passes a limit and ``allowed`` is False."""
        if allowed:
            return
        excess = self.excess(limits)
        if excess:
            raise TooLarge(
                f"this {self.job} is too large to start: {_count(self.runs)} runs would need "
                + "; ".join(excess)
                + f" (estimated from the config; check {_KEYS.get(self.job, 'it')}); pass "
                "--allow-large (key allow-large = true) to start it anyway"
            )
