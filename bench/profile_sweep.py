"""Where a sweep's CPU goes, by thread: the measurement behind docs/performance.md's tables.

    python -m bench.profile_sweep [--trace none|full|every:K] [--pose-rate HZ] [--paths N]

Sweeps ``data/sweeps/random-sharp.toml``'s first N polylines (default 4 000) with the new law at
the paper's point A to a temporary ``.mcap`` file, after a warm-up sweep of 8 polylines (so
the kernels are loaded and nothing is compiled while it is timed), then prints the sweep's
robot-steps/s, its wall and CPU seconds and bytes per run, and the CPU of each thread, grouped
by the thread's name (``wpsim-sweep-*``: the simulation, one kernel thread per batch in flight
and the calls it makes to the log; ``wpsim-batch*``: each batch's clock, trace encoding, poses
and leg summaries; ``wpsim-log``: the messages played into the file; ``wpsim-zstd``:
compression and CRC; ``wpsim-mcap-writer``: the writes), in µs per run.

Run it under ``taskset -c 0`` to see the same work on one core, and under
``py-spy record --format raw -t`` for the functions inside each thread. Development tooling: it
measures, it asserts nothing, and ``nox -s bench`` does not run it.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import os
import re
import tempfile
import threading
import time

#: CPU seconds of each finished thread, by its name without the trailing counter.
CPU: collections.Counter[str] = collections.Counter()


def _count_thread_cpu() -> None:
    """Make every thread started from now on add its CPU time to :data:`CPU` when it ends."""
    run = threading.Thread.run

    def counted(self: threading.Thread) -> None:
        try:
            run(self)
        finally:
            CPU[re.sub(r"[-_]?\d+(_\d+)?$", "", self.name)] += time.thread_time()

    threading.Thread.run = counted  # type: ignore[method-assign]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trace", default="none", help="trace mode (default none)")
    parser.add_argument("--pose-rate", type=float, default=10.0, help="Hz (default 10)")
    parser.add_argument("--paths", type=int, default=4000, help="polylines (default 4000)")
    args = parser.parse_args(argv)
    _count_thread_cpu()
    from wpsim.sweep import SweepConfig, run_sweep

    base = SweepConfig.from_toml("data/sweeps/random-sharp.toml")
    cfg = dataclasses.replace(
        base,
        name="profile",
        controllers=("new",),
        gains=tuple(g for g in base.gains if g[0] == "new"),  # the paper's point A
        trace=args.trace,
        pose_rate=args.pose_rate,
    )
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(dataclasses.replace(cfg, seeds=range(8)), os.path.join(tmp, "warm.mcap"))
        CPU.clear()
        main0 = time.thread_time()
        t0, cpu0 = time.perf_counter(), time.process_time()
        swept = dataclasses.replace(cfg, seeds=range(args.paths))
        r = run_sweep(swept, os.path.join(tmp, "profile.mcap"))
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        CPU["main"] += time.thread_time() - main0
    print(
        f"--trace {args.trace} --pose-rate {args.pose_rate:g}: {r.runs} runs, "
        f"{r.robot_steps / wall / 1e6:.2f} M robot-steps/s, wall {wall:.2f} s, CPU {cpu:.2f} s "
        f"({cpu / r.runs * 1e6:.0f} µs per run), {r.bytes / r.runs:.0f} bytes per run"
    )
    for name, seconds in CPU.most_common():
        print(f"  {name:20s} {seconds:6.2f} s CPU  {seconds / r.runs * 1e6:7.1f} µs per run")


if __name__ == "__main__":
    main()
