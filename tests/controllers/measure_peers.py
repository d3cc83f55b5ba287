"""Measure every controller with its defaults on 1 000 random sharp-turn polylines.

Run from the repository root::

    python -m tests.controllers.measure_peers            # markdown table on stdout
    python -m tests.controllers.measure_peers --n 200    # fewer polylines

Paths: ``wpsim.paths.random_polylines(n, np.random.default_rng(seed), paths.SHARP)`` (turns of
120–170°, 200–600 mm segments, 3–6 waypoints). One :func:`wpsim.sim.simulate` call per
controller with all polylines as one batch; the paper's robot (Table II), dt = 10 ms, d_T = 10 mm,
the default time bound. Columns are means over the robots: eq. 12 (mm), eq. 13 (mm/s), max |T|
(mm), angular effort Σ|Δω| (rad/s); the time to goal is averaged over the robots that arrived.
Not a test (pytest does not collect it); the numbers go into docs/controllers.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wpsim import paths, sim
from wpsim.controllers import PurePursuit, RegulatedPurePursuit, get


def controllers() -> list[object]:
    return [
        get("standard"),
        get("new"),
        get("switching"),
        get("pure_pursuit"),
        get("rpp"),
        get("stanley"),
        PurePursuit(velocity_scaled=True),
        PurePursuit(through_waypoints=False),
        RegulatedPurePursuit(velocity_scaled=True),
        RegulatedPurePursuit(use_rotate_to_heading=False),
        get("examples.my_controller:LineOfSight"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="number of polylines (1000)")
    parser.add_argument("--seed", type=int, default=0, help="generator seed (0)")
    args = parser.parse_args(argv)
    polylines = paths.random_polylines(args.n, np.random.default_rng(args.seed), paths.SHARP)
    print(
        f"{args.n} polylines, random_polylines({args.n}, default_rng({args.seed}), SHARP); "
        "means over robots (time to goal: over the robots that arrived)\n"
    )
    print(
        "| controller | gains | eq. 12 mean abs(T) mm | eq. 13 mean abs(v − v_r) mm/s "
        "| max abs(T) mm | arrived | time to goal s | angular effort rad/s | wall s |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for ctrl in controllers():
        t0 = time.perf_counter()
        run = sim.simulate(polylines, ctrl).run
        wall = time.perf_counter() - t0
        gains = ", ".join(
            f"{n}={g:g}" for n, g in zip(ctrl.gain_names, ctrl.default_gains, strict=True)
        )
        ttg = float(np.nanmean(run.time_to_goal)) if run.arrived.any() else float("nan")
        print(
            f"| {ctrl.name} | {gains} | {run.mean_cross_track.mean():.2f} "
            f"| {run.mean_velocity_error.mean():.2f} | {run.max_cross_track.mean():.1f} "
            f"| {run.arrived.mean():.1%} | {ttg:.1f} | {run.angular_effort.mean():.1f} "
            f"| {wall:.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
