"""``wpsim sweep``: simulate scenarios × controllers × gains (× seeds, legs, dts, tolerances,
heading offsets, robot models) and log every run to one MCAP file.

Examples::

    wpsim sweep data/sweeps/paper.toml
    wpsim sweep data/sweeps/random-sharp.toml --seeds 0:200 --out /tmp/quick.mcap
    wpsim sweep --scenarios turn-135 --controllers new --gains new=1.51,45.84 --gains new=2,40

The flags are the keys of :class:`wpsim.sweep.SweepConfig` (a sweep file's keys), with
``--force``, ``--plan``, ``--progress`` and ``--no-trace``; a flag overrides the file's key
(:meth:`wpsim.sweep.SweepKeys.merged`). Sweep files, the log (written as ``<out>.partial``,
renamed when complete) and the cost estimate (``--allow-large``): docs/logs.md; where it runs
(``--workers``, ``--scheduler``, a shard directory): docs/cluster.md.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from wpsim import configfile
from wpsim.commands import _common
from wpsim.configfile import Key, positional, switch
from wpsim.options import PROGRESS, in_group
from wpsim.progress import Progress
from wpsim.robot import parse_robot
from wpsim.sweep import SweepConfig, SweepKeys, run_sweep
from wpsim.sweep.plan import describe_plan

HELP = "simulate many runs and log them all to one MCAP file"
DESCRIPTION = (
    "Simulate scenarios x controllers x gain sets (x seeds of random polylines, leg lengths, "
    "time steps, tolerances, start-heading offsets) in batches and log every run — its "
    "configuration, per-step trace (see --trace), per-leg statistics and metrics — to one MCAP "
    "file, with Foxglove topics. A sweep file (TOML) uses the flag names as keys; flags "
    "override it."
)

_FILE = positional("config", "SWEEP.toml", "sweep file; its keys are the flags below (without --)")
#: The flags that are not keys of a sweep file, after the key they follow in ``--help``.
_FLAGS_ONLY = {
    "trace": (
        Key(
            "--trace none",
            flags=("--no-trace",),
            dest="trace",
            action="store_const",
            const="none",
            group="output",
            file=False,
        ),
    ),
    "zstd_level": (
        switch(
            "force",
            "overwrite an existing log <out> (default: refuse), and <out>.partial left by an "
            "interrupted sweep",
            group="output",
        ),
        switch(
            "plan",
            "print the plan (shards, runs, robot-steps, estimated time and bytes) and exit "
            "without simulating",
            group="output",
        ),
        *in_group((PROGRESS,), "output"),
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``wpsim sweep``: the keys of :class:`SweepConfig` and ``--force``,
    ``--progress``; every default is None (given or not is what counts)."""
    keys = configfile.inserted(SweepKeys.flags(), _FLAGS_ONLY)
    configfile.add_flags(parser, (_FILE, *keys), given=True)


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """The sweep of ``wpsim sweep [SWEEP.toml] FLAGS``: the file's keys, the flags on top."""
    flags = SweepKeys.from_args(args)
    if args.config is None:
        return flags.config()
    stem = os.path.splitext(os.path.basename(args.config))[0]
    return SweepKeys.from_toml(args.config).merged(flags).config(default_name=stem)


def load_config(file: str | None, argv: list[str] | None = None) -> SweepConfig:
    """The config ``wpsim sweep [file] *argv`` would run (for scripts and tests)."""
    parser = argparse.ArgumentParser(prog="wpsim sweep", exit_on_error=False)
    add_arguments(parser)
    return config_from_args(parser.parse_args([*([file] if file else []), *(argv or [])]))


def _command_line(args: argparse.Namespace) -> str:
    """An equivalent ``wpsim sweep`` command for what was given on the command line."""
    words = ["wpsim", "sweep"]
    if args.config is not None:
        words.append(args.config)
    words += SweepKeys.from_args(args).to_argv()
    if args.force:
        words.append("--force")
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.plan:
        _, lines = describe_plan(config, workers=config.workers)
        print("\n".join(lines))
        return 0
    at_defaults = [
        c for c in config.controllers if any(g == "default" for g, _ in config.gain_sets(c))
    ]
    _common.warn_default_gains(args, parse_robot(config.robot), at_defaults)
    out = config.output
    _common.refuse_overwrite([out], bool(args.force))
    config.check_cost()  # a refusal before any note (run_sweep checks it again, for scripts)
    if not out.endswith(".mcap") and config.engine.automatic:
        _common.note(
            args,
            f"--out {out} does not end in .mcap, so the sweep writes a shard directory {out}/ "
            "(one MCAP shard per task and a manifest.json; wpsim aggregate and wpsim report read "
            f"it as one sweep); give --out {out}.mcap for one file",
        )
    progress = Progress(0, enabled=args.progress, label=f"sweep {config.name}")
    try:
        result = run_sweep(
            config,
            out,
            metadata={"command_line": _command_line(args), "argv": shlex.join(sys.argv)},
            progress=progress,
            overwrite_partial=bool(args.force),
        )
    except FileExistsError as exc:
        raise _common.UsageError(str(exc)) from None
    rate = result.robot_steps / max(result.seconds, 1e-9)
    where = f" in {result.shards} shards ({result.engine})" if result.shards else ""
    print(
        f"wrote {result.path}{where}: {result.runs} runs ({result.arrived} arrived), "
        f"{result.robot_steps:,} robot-steps in {result.seconds:.1f} s "
        f"({rate / 1e6:.2f} M robot-steps/s), {result.bytes / 1e6:.1f} MB "
        f"({result.bytes / max(result.robot_steps, 1):.1f} bytes per robot-step)"
    )
    return 0
