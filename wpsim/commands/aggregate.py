"""``wpsim aggregate``: turn sweep logs into tables of cross-track and velocity error.

Examples::

    wpsim aggregate data/runs/random-sharp.mcap
    wpsim aggregate data/runs/paper.mcap data/runs/random-sharp.mcap --out reports/tables
    wpsim aggregate data/runs/random-sharp.mcap.partial     # a sweep that was killed
    wpsim aggregate data/runs/random-sharp/                 # a sharded sweep (its directory)
    wpsim aggregate 'data/runs/random-sharp/shard-*.mcap'   # ... or a glob of its shards

Two tables (definitions in :mod:`wpsim.analysis`): per controller, gain set and turn-angle bin,
from the logs' per-leg statistics (``<stem>.turns.parquet``; the traces are not read, so a log
written with ``--trace none`` aggregates the same), and per controller, gain set and scenario,
from the per-run metrics (``<stem>.scenarios.parquet``); the safety metrics per turn and per
scenario (:mod:`wpsim.kernel.safety`) in ``<stem>.safety-turns.parquet`` and
``<stem>.safety-scenarios.parquet``; all also in ``<stem>.md``. ``<stem>`` is the log's name
without ``.mcap`` (a sharded sweep's: its directory's name; ``aggregate`` for several logs); the
files go next to the first log, or to ``--out``. A shard directory, or a quoted glob of shards,
is one sweep (:mod:`wpsim.logs.shards`); tables sort by run, so they are the same whether a
sweep was written as one file or as shards, in whatever partition.
An unfinished log (``.partial``, or with ``--recover`` a truncated one) is read up to its last
complete chunk; the command says how many complete runs it recovered and uses those.
"""

from __future__ import annotations

import argparse
import os
import sys

import polars as pl

from wpsim import analysis, configfile
from wpsim.commands import _common
from wpsim.configfile import Key, positional, switch
from wpsim.logs import shards
from wpsim.textformat import column_format, text_table

HELP = "tables of cross-track and velocity error per controller and turn angle"
DESCRIPTION = (
    "Read sweep logs (MCAP) and write, as Parquet and Markdown, the mean cross-track error "
    "(eq. 12) and velocity error (eq. 13) with 95 % intervals over runs, max and p95 of |T|, "
    "arrival rate and time to goal, per controller and turn-angle bin and per controller and "
    "scenario; print them."
)
FLAGS: tuple[Key, ...] = (
    positional(
        "files",
        "LOG",
        "sweep logs: .mcap files, shard directories of sharded sweeps, or quoted globs of "
        "shards ('DIR/shard-*.mcap')",
        nargs="+",
    ),
    Key("directory for the tables (default: next to the first log)", name="out", metavar="DIR"),
    switch(
        "recover",
        "read logs without a footer (a killed sweep, a truncated copy) up to their last "
        "complete chunk (always on for .partial files)",
    ),
    Key(
        f"turn-angle bin width, degrees (default {analysis.BIN_WIDTH:g})",
        configfile.positive,
        analysis.BIN_WIDTH,
        metavar="DEG",
        name="bin-width",
    ),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    configfile.add_flags(parser, FLAGS)


def _sweep_dir(path: str) -> str | None:
    """The directory of a sharded sweep given as its directory or a glob of its shards."""
    if not shards.is_sharded(path):
        return None
    path = os.path.normpath(path)
    return path if os.path.isdir(path) else os.path.dirname(path)


def _stem(path: str) -> str:
    sweep = _sweep_dir(path)
    if sweep is not None:
        return os.path.basename(os.path.abspath(sweep)) or "aggregate"
    name = os.path.basename(path)
    for suffix in (".partial", ".mcap"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name or "aggregate"


def _digits(fmt: str) -> int:
    """The significant digits of a column's format (".3g": 3)."""
    return int(fmt.strip(".g"))


def _ci(df: pl.DataFrame, name: str, fmt: str) -> list[str]:
    """Each value with its interval, in one number format for the column (an interval is left
    out below 5 runs, :data:`wpsim.analysis.MIN_RUNS_FOR_INTERVAL`)."""
    lows, highs = df[f"{name}_ci_low"], df[f"{name}_ci_high"]
    f = column_format(df[name], _digits(fmt))
    out = []
    for v, lo, hi in zip(df[name], lows, highs, strict=True):
        if v is None:
            out.append("-")
        elif lo is None:
            out.append(f(v))
        else:
            out.append(f"{f(v)} [{f(lo)}, {f(hi)}]")
    return out


def _arrival(df: pl.DataFrame) -> list[str]:
    return [
        f"{k}/{n} [{lo:.2f}, {hi:.2f}]"
        for k, n, lo, hi in zip(
            df["n_arrived"], df["n_runs"], df["arrival_ci_low"], df["arrival_ci_high"], strict=True
        )
    ]


def _fmt(values: pl.Series, fmt: str = ".3g") -> list[str]:
    f = column_format(values, _digits(fmt))
    return [f(v) for v in values]


#: The columns of the printed tables after controller, gains, turn or scenario and runs:
#: (header, column, how), ``how`` a format (".3g"), "ci:<format>" (the value and its 95 %
#: interval), "opt:<format>" ("-" where missing) or "arrival" (arrived/runs [Wilson]).
_TURN_COLUMNS = (
    ("mean |T| mm [95% CI]", "mean_cross_track", "ci:.3g"),
    ("mean |v-v_r| mm/s [95% CI]", "mean_velocity_error", "ci:.3g"),
    ("max |T|", "max_abs_cross_track", ".3g"),
    ("p95 |T|", "p95_abs_cross_track", ".3g"),
    ("sum |dω| rad/s [95% CI]", "angular_effort", "ci:.3g"),
    ("arrived [Wilson]", "", "arrival"),
    ("time to goal s [95% CI]", "time_to_goal", "ci:.4g"),
)
_SCENARIO_COLUMNS = (
    ("eq. 12 mm [95% CI]", "mean_cross_track", "ci:.3g"),
    ("eq. 13 mm/s [95% CI]", "mean_velocity_error", "ci:.3g"),
    ("run's max |T| mm [95% CI]", "mean_max_cross_track", "ci:.3g"),
    ("max |T|", "max_cross_track", ".3g"),
    ("sum |dω| rad/s [95% CI]", "angular_effort", "ci:.3g"),
    ("arrived [Wilson]", "", "arrival"),
    ("time to goal s [95% CI]", "time_to_goal", "ci:.4g"),
)
_OUTSIDE = (
    ("outside s [95% CI]", "time_outside_corridor", "ci:.3g"),
    ("outside mm [95% CI]", "distance_outside_corridor", "ci:.3g"),
)
_TURN_SAFETY_COLUMNS = (
    ("corner cut mm [95% CI]", "mean_corner_cut", "ci:.3g"),
    ("max cut", "max_corner_cut", "opt:.3g"),
    ("overshoot mm [95% CI]", "mean_overshoot", "ci:.3g"),
    ("max overshoot", "max_overshoot", "opt:.3g"),
    *_OUTSIDE,
)
_SCENARIO_SAFETY_COLUMNS = (
    ("mean deviation mm [95% CI]", "mean_path_deviation", "ci:.3g"),
    ("max deviation", "max_path_deviation", "opt:.3g"),
    *_OUTSIDE,
    ("max cut", "max_corner_cut", "opt:.3g"),
    ("max overshoot", "max_overshoot", "opt:.3g"),
)


def _text(df: pl.DataFrame, columns: tuple[tuple[str, str, str], ...]) -> str:
    """A table per controller, gain set and turn-angle bin (or scenario) as text."""
    if "scenario" in df.columns:
        what, keys = "scenario", list(df["scenario"])
    else:
        turns = zip(df["turn_lo"], df["turn_hi"], strict=True)
        what, keys = "turn (deg)", [f"{lo:g}-{hi:g}" for lo, hi in turns]
    cells = [df["controller"], df["gain_set"], keys, [str(n) for n in df["n_runs"]]]
    for _, column, how in columns:
        kind, _, fmt = how.rpartition(":")
        if how == "arrival":
            cells.append(_arrival(df))
        elif kind == "ci":
            cells.append(_ci(df, column, fmt))
        elif kind == "opt":
            cells.append(_fmt(df[column], fmt))
        else:
            cells.append(_fmt(df[column], fmt))
    header = ["controller", "gains", what, "runs", *(h for h, _, _ in columns)]
    return text_table(header, [list(r) for r in zip(*cells, strict=True)], align="lllr")


def _tuning_output(path: str) -> bool:
    """Whether ``path`` is what ``wpsim tune`` writes (its log or its JSON summary)."""
    if path.endswith(".json"):
        import json

        try:
            with open(path, encoding="utf-8") as fh:
                record = json.load(fh)
        except (OSError, ValueError):
            return False
        return isinstance(record, dict) and {"selected", "front"} <= set(record)
    from wpsim.logs.mcapio import open_mcap

    try:
        mcap = open_mcap(path, recover=True)
    except (OSError, ValueError):
        return False
    return any(c.topic.startswith("/tune/") for c in mcap.channels.values())


def run(args: argparse.Namespace) -> int:
    for f in args.files:
        if shards.is_sharded(f):
            continue  # a sharded sweep: its reader names what is wrong with it
        if not os.path.exists(f):
            raise _common.UsageError(f"log file {f!r} does not exist")
        if os.path.isfile(f) and _tuning_output(f):
            raise _common.UsageError(
                f"{f} is a tuning log (wpsim tune); aggregate reads sweep logs: show a tuning "
                f"with wpsim report {f}"
            )
    if args.out is not None and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise _common.UsageError(f"--out {args.out!r} exists and is not a directory")
    src = analysis.load(args.files, recover=args.recover)
    for note in src.recovered:
        print(note, file=sys.stderr)
    complete = src.runs.filter(pl.col("complete"))
    if complete.height == 0:
        raise _common.UsageError(
            "no complete run in " + ", ".join(args.files) + " (nothing to aggregate)"
        )
    turns = analysis.turn_table(src.runs, src.legs, bin_width=args.bin_width, safety=True)
    scen = analysis.scenario_table(src.runs, safety=True)
    # the tables of before the safety metrics, and the safety columns in files of their own
    # (with a robot_model column after gain_set when some run is not of the ideal model)
    model = ["robot_model"] if "robot_model" in turns.columns else []
    turn_keys = ["controller", "gain_set", *model, "turn_lo", "turn_hi", "n_runs"]
    scen_keys = ["controller", "gain_set", *model, "scenario", "n_runs"]
    turn_safety = turns.select(*turn_keys, *analysis.TURN_SAFETY_COLUMNS)
    scen_safety = scen.select(*scen_keys, *analysis.SCENARIO_SAFETY_COLUMNS)
    turns = turns.drop(analysis.TURN_SAFETY_COLUMNS)
    scen = scen.drop(analysis.SCENARIO_SAFETY_COLUMNS)
    stem = _stem(args.files[0]) if len(args.files) == 1 else "aggregate"
    first = _sweep_dir(args.files[0]) or args.files[0]
    out_dir = args.out if args.out is not None else os.path.dirname(first) or "."
    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, stem)
    turns.write_parquet(base + ".turns.parquet")
    scen.write_parquet(base + ".scenarios.parquet")
    turn_safety.write_parquet(base + ".safety-turns.parquet")
    scen_safety.write_parquet(base + ".safety-scenarios.parquet")
    md = [
        f"# Aggregate of {', '.join(os.path.basename(f) for f in args.files)}",
        "",
        *[f"- {note}" for note in src.notes],
        "",
        f"## Per controller, gain set and turn angle ({args.bin_width:g}° bins)",
        "",
        "Steps with active waypoint k+1 belong to the turn at waypoint k; the first leg belongs "
        "to no turn. Means of eq. 12/13 per run-segment and the angular effort Σ|Δω| per "
        "run-segment, averaged per run, then over runs with a 95 % t-interval; max and p95 of "
        "|T| over the pooled samples (p95 from the logged |T| histograms, within 0.2 %); "
        "arrival rate with a Wilson interval; time to goal over "
        "arrived runs. Gain sets: default, tuned (wpsim sweep --tuned) or custom. Units mm, "
        "mm/s, rad/s, s.",
        "",
        analysis.markdown(turns),
        "",
        "## Per controller, gain set and scenario (per-run metrics as logged)",
        "",
        analysis.markdown(scen),
        "",
        "Safety metrics (definitions in wpsim.kernel.safety; corridor half-width in the runs "
        "table, column corridor): per turn, the deepest corner cut and largest overshoot (mm) "
        "in the turn's neighbourhood, and the time (s) and distance (mm) outside the corridor "
        "of the turn segment, from the legs; per scenario, from the per-run metrics.",
        "",
        analysis.markdown(turn_safety),
        "",
        analysis.markdown(scen_safety),
        "",
    ]
    with open(base + ".md", "w") as fh:
        fh.write("\n".join(md))
    print(f"{complete.height} complete runs from {len(args.files)} log(s)\n")
    print(f"per controller, gain set and turn angle ({args.bin_width:g} degree bins):")
    print(_text(turns, _TURN_COLUMNS) if turns.height else "(no turn segments)")
    print("\nper controller, gain set and scenario (metrics per run, as logged):")
    print(_text(scen, _SCENARIO_COLUMNS))
    if turns.height:
        print("\nsafety per controller, gain set and turn angle (from the legs):")
        print(_text(turn_safety, _TURN_SAFETY_COLUMNS))
    print("\nsafety per controller, gain set and scenario (metrics per run, as logged):")
    print(_text(scen_safety, _SCENARIO_SAFETY_COLUMNS))
    print(
        f"\nwrote {base}.turns.parquet, {base}.scenarios.parquet, {base}.safety-turns.parquet, "
        f"{base}.safety-scenarios.parquet, {base}.md"
    )
    return 0
