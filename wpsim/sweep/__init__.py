"""Sweeps: many runs, simulated in batches and logged to one MCAP file.

A sweep is the product scenarios (× seeds for random polylines, × leg lengths for the turn
trajectories) × controllers × gain sets × time steps × waypoint tolerances × start-heading
offsets (× robot models). Its modules, one job each:

- :mod:`~wpsim.sweep.config`: :class:`SweepConfig`, whose fields declare the keys of a sweep
  file and the flags of ``wpsim sweep`` once; it reads itself from a sweep file
  (:meth:`SweepConfig.from_toml`), checks itself, and writes itself back
  (:meth:`SweepConfig.to_toml`);
  :class:`SweepKeys` are the keys as given (a file, the flags, the one over the other).
  :mod:`~wpsim.sweep.keys` parses the values that need more than a number or a name.
- :mod:`~wpsim.sweep.plan`: what it runs (:meth:`SweepConfig.runs`, with their ids) and costs
  (:meth:`SweepConfig.cost`, :mod:`wpsim.budget`), and its batches (:func:`plan`: runs
  sharing a controller, a time step and a tolerance, at most ``batch_size`` and about
  :data:`TASK_SECONDS` of work, fixed by the sweep file alone).
- :mod:`~wpsim.sweep.run`: :func:`run_sweep` simulates them, one :func:`wpsim.sim.simulate`
  call per batch, and logs everything with :class:`wpsim.logs.SweepLog`: into one ``.mcap``
  file in this process, or as one shard per batch into a directory (:mod:`wpsim.logs.shards`),
  in this process or on a Dask cluster (:mod:`wpsim.distributed`, keys ``workers`` and
  ``scheduler``). Runs, numbers and tables are the same bit for bit whichever way.
- :mod:`~wpsim.sweep.provenance`: what the log records of where it comes from, and the source
  tree's :func:`git_commit`.
"""

from wpsim.sweep.config import DEFAULT_BATCH_SIZE, SCENARIOS, SweepConfig, SweepKeys, to_toml
from wpsim.sweep.keys import Seeds, TunedGains, engine_keys, parse_seeds, random_spec, read_tuned
from wpsim.sweep.plan import (
    POSE_S_PER_SAMPLE,
    SIM_S_PER_STEP,
    SIM_THREADS,
    TASK_SECONDS,
    TRACE_S_PER_STEP,
    RunSpec,
    batches,
    in_process_seconds,
    plan,
    seconds_per_step,
    task_size,
)
from wpsim.sweep.provenance import git_commit, provenance
from wpsim.sweep.run import ShardDone, ShardTask, SweepResult, run_shard, run_sweep

__all__ = [
    "DEFAULT_BATCH_SIZE",
    "POSE_S_PER_SAMPLE",
    "SCENARIOS",
    "SIM_S_PER_STEP",
    "SIM_THREADS",
    "TASK_SECONDS",
    "TRACE_S_PER_STEP",
    "RunSpec",
    "Seeds",
    "ShardDone",
    "ShardTask",
    "SweepConfig",
    "SweepKeys",
    "SweepResult",
    "TunedGains",
    "batches",
    "engine_keys",
    "git_commit",
    "in_process_seconds",
    "parse_seeds",
    "plan",
    "provenance",
    "random_spec",
    "read_tuned",
    "run_shard",
    "run_sweep",
    "seconds_per_step",
    "task_size",
    "to_toml",
]
