"""``wpsim report``: build a report (HTML and Markdown) from sweep and tuning logs alone.

Example::

    wpsim report --name paper data/runs/paper.mcap data/runs/random-sharp.mcap \\
        data/runs/tune-*.mcap

writes ``reports/paper/index.html``, ``reports/paper/README.md`` and their figures
(``reports/paper/figures/*.png`` and ``.svg``). Nothing is simulated: the report can be rebuilt
from log files someone else made. Parts whose data are not in the given logs are replaced by a
notice naming what is missing and the command that makes it.
"""

from __future__ import annotations

import argparse
import time

from wpsim import configfile
from wpsim.commands import _common
from wpsim.configfile import Key, positional
from wpsim.options import PROGRESS
from wpsim.progress import Progress

#: The report's sections, as ``wpsim report --help`` names them: the modules of
#: :data:`wpsim.report.sections.SECTIONS`, in order (importing them here would load matplotlib
#: for every command; tests/report/test_sections.py checks the two agree).
SECTION_NAMES = (
    "table3",
    "sensitivity",
    "fig2",
    "fig5",
    "optimisers",
    "fig6",
    "fig7",
    "turn_angle",
    "max_t",
    "peers",
    "realism",
    "zoom",
    "robust",
    "performance",
)


HELP = "build an HTML and Markdown report from sweep and tuning logs"
DESCRIPTION = (
    "Build reports/<name>/index.html and reports/<name>/README.md, with figures as PNG and "
    "SVG, from wpsim sweep logs (wpsim sweep) and tuning logs (wpsim tune), without simulating. "
    "Its sections, in order (one module each in wpsim/report/sections/): "
    + ", ".join(SECTION_NAMES)
    + ". A section whose logs are not given says which command makes them."
)
FLAGS: tuple[Key, ...] = (
    positional(
        "logs",
        "LOG",
        "sweep logs and tuning logs (.mcap; or the .json summary wpsim tune writes beside its "
        "log); a sweep's .partial file is read as recovered",
        nargs="+",
    ),
    Key("report name: the folder reports/<name>/ (default paper)", default="paper", name="name"),
    Key("write into DIR instead of reports/<name>/", name="out", metavar="DIR"),
    Key(
        "folder of the benchmark page (performance.json and its figures, written by python -m "
        "bench.track page) that the performance section shows (default reports/performance)",
        name="performance",
        metavar="DIR",
    ),
    PROGRESS,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def run(args: argparse.Namespace) -> int:
    from wpsim.report.build import build

    name = args.name
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise _common.UsageError(f"--name must be a plain folder name, got {name!r}")
    progress = Progress(label="report", enabled=args.progress)
    began = time.perf_counter()
    try:
        built = build(
            args.logs,
            name=name,
            out_dir=args.out,
            progress=progress,
            performance_dir=args.performance,
        )
    finally:
        progress.close()
    missing = built.report.missing
    print(
        f"wrote {built.html} and {built.markdown} ({len(built.figures)} figures, "
        f"{time.perf_counter() - began:.1f} s)"
    )
    if missing:
        print(f"missing ({len(missing)}):")
        for m in missing:
            print(f"  - {m}")
    return 0
