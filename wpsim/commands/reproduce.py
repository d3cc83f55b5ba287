"""``wpsim reproduce``: run the main job (``data/main.toml``): the sweeps, the tunings, the report.

Examples::

    wpsim reproduce                         # every step of data/main.toml, one per core at once
    wpsim reproduce --dry-run               # the commands, without running them
    wpsim reproduce --only report           # the report alone, from the logs already there
    wpsim reproduce --only "paper sweep,tune new" --jobs 1

Steps run on Dask (:mod:`wpsim.distributed`): each one task, started when the steps in its
``after`` are done, so steps that do not need each other run side by side (``--jobs`` /
``--workers``, default: the cores of this machine); ``--scheduler ADDRESS`` runs them on the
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
import os
import sys

from wpsim import digests, distributed, mainjob
from wpsim.cli import COMMANDS, UsageError, parse_error
from wpsim.progress import Progress


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _scheduler(text: str) -> str:
    try:
        return distributed.parse_scheduler(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="run the main job: the paper's sweeps and tunings, then the report",
        description="Run the steps of the main job (data/main.toml): each a wpsim command, the "
        "independent ones side by side, each one's output to data/runs/logs/<step>.log; print "
        "the wall time of every step.",
    )
    parser.add_argument(
        "file",
        nargs="?",
        default=mainjob.DEFAULT_FILE,
        metavar="MAIN.toml",
        help=f"the main-job file (default {mainjob.DEFAULT_FILE})",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--jobs",
        "--workers",
        dest="jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help=f"steps run at once, on a local Dask cluster (default: the cores of this machine, "
        f"{_cores()})",
    )
    where.add_argument(
        "--scheduler",
        type=_scheduler,
        default=None,
        metavar="ADDRESS",
        help="run the steps on the workers of the Dask cluster whose scheduler is at ADDRESS "
        "(tcp://host:8786); they need wpsim installed and this working directory at the same "
        "path (a shared filesystem)",
    )
    parser.add_argument(
        "--only",
        default=None,
        metavar="STEP[,STEP...]",
        help="run only these steps (the others are taken as done), e.g. --only report",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the steps' commands in file order and run nothing",
    )
    parser.add_argument(
        "--check",
        default=None,
        metavar="FILE",
        help="run nothing: digest the results on disk and compare them with FILE (a "
        f"{digests.DEFAULT_FILE} of another run); print 'same' or the tables that differ",
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: only on a terminal)",
    )
    parser.set_defaults(func=run)


def load(file: str) -> mainjob.MainJob:
    """The main job of ``file``, every step's arguments parsed by the real ``wpsim`` parser.
    Raises ValueError/UsageError (exit status 2) naming the file and the step."""
    job = mainjob.MainJob.from_toml(file, commands=COMMANDS)
    for step in job.steps:
        error = parse_error([*step.args, *step.inputs])
        if error is not None:
            raise UsageError(f"{file}: step {step.name!r}: {error}")
    return job


def _about() -> dict[str, str]:
    """What made a digests file (shown beside a difference, never compared)."""
    from wpsim.report.inputs import sha256
    from wpsim.report.reproducibility import git_commit, lock_file, versions

    lock = lock_file()
    have = versions()
    return {
        **{k: have[k] for k in ("python", "wpsim", "numpy", "numba", "polars") if k in have},
        "git commit": git_commit(),
        "lock file sha256": sha256(lock) if lock is not None else "none",
    }


def run(args: argparse.Namespace) -> int:
    job = load(args.file)
    if args.check is not None:  # a bad FILE: ValueError, exit status 2
        lines, same = digests.check(digests.job_files(job), args.check, about=_about())
        print("\n".join(lines))
        return 0 if same else 1
    only = None
    if args.only is not None:
        only = [name.strip() for name in args.only.split(",") if name.strip()]
        if not only:
            raise UsageError("--only: give one or more step names")
    steps = job.select(only)  # ValueError naming an unknown step
    if args.dry_run:
        for step in steps:
            after = [a for a in step.after if only is None or a in only]
            head = f"[{step.name}]" + (f" after: {', '.join(after)}" if after else "")
            print(f"{head}\n  {step.command}")
        return 0
    progress = Progress(0, enabled=args.progress, label="reproduce", unit="steps")
    engine = distributed.Engine(scheduler=args.scheduler)
    jobs = None if args.scheduler else args.jobs or _cores()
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
