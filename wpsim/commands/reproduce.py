"""``wpsim reproduce``: run the main job (``data/main.toml``): the sweeps, the tunings, the report.

Examples::

    wpsim reproduce                         # every step of data/main.toml, one per core at once
    wpsim reproduce --dry-run               # the commands, without running them
    wpsim reproduce --only report           # the report alone, from the logs already there
    wpsim reproduce --only "paper sweep,tune new" --jobs 1

Steps run on Dask (:mod:`wpsim.distributed`): each one task, started when the steps in its
``after`` are done, so steps that do not need each other run side by side (``--jobs``,
default: the cores of this machine); ``--scheduler ADDRESS`` runs them on the
workers of an existing Dask cluster (which need wpsim and this directory at the same path).
Each step's output goes to ``data/runs/logs/<step>.log``, and the last lines of a failed one
are shown. At the end, the wall time of every step, and the digests of the results
(:mod:`wpsim.digests`) in ``data/runs/digests.json`` (beside the logs directory). Exit status
0 when every step succeeded, 1 when one failed (the others are stopped), 2 for a bad main-job
file: every step's arguments are parsed by ``wpsim``'s own parser before anything runs. See
:mod:`wpsim.mainjob` for the file's format.

``wpsim reproduce --check FILE`` runs nothing: it digests the results on disk and compares
them with FILE (another machine's ``digests.json``, or ``data/reference/digests.json``); it
prints "same" or names the tables that differ (exit status 1), 2 for a bad FILE.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from wpsim import configfile, digests, distributed, mainjob
from wpsim.commands import _common
from wpsim.configfile import Key, positional, switch
from wpsim.options import PROGRESS
from wpsim.progress import Progress

HELP = "run the main job: the paper's sweeps and tunings, then the report"
DESCRIPTION = (
    "Run the steps of the main job (data/main.toml): each a wpsim command, the independent ones "
    "side by side, each one's output to data/runs/logs/<step>.log; print the wall time of every "
    "step."
)
FLAGS: tuple[Key, ...] = (
    positional(
        "file",
        "MAIN.toml",
        f"the main-job file (default {mainjob.DEFAULT_FILE})",
        default=mainjob.DEFAULT_FILE,
    ),
    Key(
        "steps run at once, on a local Dask cluster (default: the cores of this machine, "
        f"{distributed.cores()})",
        lambda v: configfile.whole(v, 1),
        flags=("--jobs",),
        dest="jobs",
        metavar="N",
        exclusive="where",
    ),
    Key(
        "run the steps on the workers of the Dask cluster whose scheduler is at ADDRESS "
        "(tcp://host:8786); they need wpsim installed and this working directory at the same "
        "path (a shared filesystem)",
        distributed.parse_scheduler,
        name="scheduler",
        metavar="ADDRESS",
        exclusive="where",
    ),
    Key(
        "run only these steps (the others are taken as done), e.g. --only report",
        name="only",
        metavar="STEP[,STEP...]",
    ),
    switch("dry-run", "print the steps' commands in file order and run nothing"),
    Key(
        "run nothing: digest the results on disk and compare them with FILE (a "
        f"{digests.DEFAULT_FILE} of another run); print 'same' or the tables that differ",
        name="check",
        metavar="FILE",
    ),
    PROGRESS,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def load(
    file: str, subcommands: Sequence[str], parse_error: Callable[[Sequence[str]], str | None]
) -> mainjob.MainJob:
    """The main job of ``file``, every step's arguments parsed by the real ``wpsim`` parser
    (``wpsim.commands.COMMANDS`` and ``parse_error``, which the parser hands each command).
    Raises ValueError/UsageError (exit status 2) naming the file and the step."""
    job = mainjob.MainJob.from_toml(file, commands=tuple(subcommands))
    for step in job.steps:
        error = parse_error([*step.args, *step.inputs])
        if error is not None:
            raise _common.UsageError(f"{file}: step {step.name!r}: {error}")
    return job


def _about() -> dict[str, str]:
    """What made a digests file (shown beside a difference, never compared)."""
    from wpsim.digests import file_sha256
    from wpsim.report.reproducibility import lock_file, versions
    from wpsim.sweep.provenance import git_commit

    lock = lock_file()
    have = versions()
    sha, dirty = git_commit()
    return {
        **{k: have[k] for k in ("python", "wpsim", "numpy", "numba", "polars") if k in have},
        "git commit": sha + ("+dirty" if dirty == "true" else ""),
        "lock file sha256": file_sha256(lock) if lock is not None else "none",
    }


def run(args: argparse.Namespace) -> int:
    job = load(args.file, args.subcommands, args.parse_error)
    if args.check is not None:  # a bad FILE: ValueError, exit status 2
        lines, same = digests.check(digests.job_files(job), args.check, about=_about())
        print("\n".join(lines))
        return 0 if same else 1
    only = None
    if args.only is not None:
        only = [name.strip() for name in args.only.split(",") if name.strip()]
        if not only:
            raise _common.UsageError("--only: give one or more step names")
    steps = job.select(only)  # ValueError naming an unknown step
    if args.dry_run:
        for step in steps:
            after = [a for a in step.after if only is None or a in only]
            head = f"[{step.name}]" + (f" after: {', '.join(after)}" if after else "")
            print(f"{head}\n  {step.command}")
        return 0
    progress = Progress(0, enabled=args.progress, label="reproduce", unit="steps")
    engine = distributed.Engine(scheduler=args.scheduler)
    jobs = None if args.scheduler else args.jobs or distributed.cores()
    python = None if args.scheduler else sys.executable  # on a cluster: each worker's own
    try:
        result = mainjob.run(
            job, jobs=jobs, engine=engine, only=only, progress=progress, python=python
        )
    except mainjob.StepFailed as exc:
        print(f"wpsim reproduce: error: {exc}", file=sys.stderr)
        return 1
    print(f"reproduce: {result.timings()}")
    found = digests.job_digests(digests.job_files(job))
    if found:
        digests.write(digests.job_file(job), found, about=_about())
        print(f"digests of {len(found)} result tables in {digests.job_file(job)}")
    return 0
