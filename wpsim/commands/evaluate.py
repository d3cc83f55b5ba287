"""``wpsim evaluate``: a scorecard for any controller in one command.

Examples::

    wpsim evaluate examples.my_law:LineOfSight --out reports/example
    wpsim evaluate mypkg.laws:MyLaw,examples.my_law:LineOfSight --tune
    wpsim evaluate new --suite data/suites/v1.toml

Runs the named controllers (built-in names or import paths ``module:Class``) on a versioned
benchmark suite (``data/suites/<NAME>.toml``, default v1) beside the six built-ins, whose
results are made once per suite and wpsim and then reused from ``data/runs/suites/``, and
writes ``<out>/index.html`` and ``<out>/README.md`` (figures in ``<out>/figures/``, the
controllers' logs in ``<out>/runs/``): rankings per metric with 95 % intervals under the ideal
and the realistic robot, error against turn angle, chattering, the worst runs drawn, a verdict
in words and what to cite. :func:`wpsim.evaluation.evaluate` in Python; docs/evaluate.md.

Exit status 0 when every controller has results everywhere, 1 when one failed somewhere (it
raised, returned a non-finite command, never arrived, or its tuning failed: the card says so
and names the runs), 2 for a usage error (before any work).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time

from wpsim import configfile
from wpsim.commands import _common
from wpsim.configfile import Key, positional, switch
from wpsim.options import PROGRESS

HELP = "evaluate controllers on a versioned benchmark suite and write their scorecard"
DESCRIPTION = (
    "Run controllers (built-in names or module:Class) on a versioned benchmark suite beside "
    "the six built-ins (their results made once per suite and wpsim, then reused from "
    "data/runs/suites/), and write a scorecard, HTML and Markdown, built from the logs alone: "
    "a ranking per metric (eq. 12, |T| per distance travelled, eq. 13, max |T|, arrival rate, "
    "time to goal, corner cut, overshoot, time outside the corridor, angular effort, "
    "saturation of omega) with 95 % intervals under the ideal and the realistic robot, error "
    "against turn angle, chattering, the worst runs drawn, a verdict in words and what to "
    "cite. Units: mm, mm/s, rad/s, s."
)
EPILOG = (
    "Exit status: 0 when every controller has results everywhere; 1 when one failed somewhere "
    "(the card names the runs and the reason); 2 for a usage error. docs/evaluate.md"
)
_DEFAULT_OUT = os.path.join("reports", "evaluate")
FLAGS: tuple[Key, ...] = (
    positional(
        "controllers",
        "CONTROLLER[,CONTROLLER...]",
        "controllers to evaluate: built-in names (standard, new, switching, pure_pursuit, rpp, "
        "stanley) or import paths module:Class, comma-separated",
        nargs=None,
    ),
    switch(
        "tune",
        "tune each controller on the suite's training polylines first (SMPSO on eq. 12 and "
        "eq. 13) and rank every controller at its tuned gains (the built-ins' tuned on the same "
        "set); default: at their default gains",
    ),
    Key(
        "the suite: a name in data/suites/ (here, else in wpsim's checkout) or a suite file "
        "FILE.toml (default v1)",
        name="suite",
        default="v1",
        metavar="NAME|FILE.toml",
    ),
    Key(
        f"write the card into DIR (default {_DEFAULT_OUT})",
        name="out",
        default=_DEFAULT_OUT,
        metavar="DIR",
    ),
    Key(
        "where the built-ins' results are kept, one directory per suite version and key "
        "(default data/runs/suites)",
        name="results",
        default=os.path.join("data", "runs", "suites"),
        metavar="DIR",
    ),
    switch("force", "replace the card of an earlier evaluation in --out (default: refuse)"),
    PROGRESS,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def run(args: argparse.Namespace) -> int:
    from wpsim.evaluation import evaluate

    try:
        names = configfile.names(args.controllers)
    except ValueError as exc:
        raise _common.UsageError(f"CONTROLLER: {exc}") from None
    _common.refuse_overwrite(
        [os.path.join(args.out, n) for n in ("index.html", "README.md", "runs")],
        bool(args.force),
    )
    began = time.perf_counter()
    cpu = time.process_time()
    card = evaluate(
        names,
        suite=args.suite,
        tune=bool(args.tune),
        out=args.out,
        results=args.results,
        force=True,  # refused above unless --force
        progress=args.progress,
        command=shlex.join(["wpsim", *sys.argv[1:]]) if sys.argv[1:2] == ["evaluate"] else "",
    )
    made = "made" if card.builtins.made else "reused"
    print(
        f"wrote {card.html} and {card.markdown} ({len(card.figures) // 2} figures): suite "
        f"{card.suite.label} (sha256 {card.suite.digest[:16]}), built-ins' results {made} "
        f"({card.builtins.directory})"
    )
    for line in card.verdicts:
        print(f"  - {line}")
    print(
        f"{time.perf_counter() - began:.1f} s wall, {time.process_time() - cpu:.1f} s CPU "
        "(this process)"
    )
    return 0 if card.ok else 1
