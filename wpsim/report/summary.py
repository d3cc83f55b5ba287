"""The report's opening: the summary at a glance (:func:`glance`: the sections' verdicts, then
what is missing in one short list) and the paragraphs on what it compares and from which
inputs (:func:`summary`)."""

from __future__ import annotations

from collections.abc import Sequence

from wpsim.report.inputs import CONTROLLER_ORDER, Inputs
from wpsim.report.model import Section
from wpsim.report.tables import controller_rank
from wpsim.report.text import short_list

__all__ = ["glance", "summary"]


def summary(inputs: Inputs) -> tuple[str, ...]:
    """The controllers, how many logs and runs, the units; then the inputs' own notes (a
    recovered sweep, …)."""
    rank = controller_rank()
    shown = sorted(inputs.runs["controller"].unique(), key=lambda c: (rank.get(c, len(rank)), c))
    others = [c for c in shown if c not in CONTROLLER_ORDER]
    return (
        "A benchmark report of waypoint-tracking controllers for a differential-drive robot: the "
        "paper's standard controller (Kanayama, eq. 6) and its new cross-track controller "
        "(eq. 8)" + (f", beside {short_list(others)}" if others else "") + ", rebuilt from "
        f"{len(inputs.sweeps)} sweep log(s) with {inputs.runs.height} complete runs"
        + (
            f" (and {inputs.sensitivity.height} more of a sensitivity study of Table III)"
            if inputs.sensitivity is not None
            else ""
        )
        + f" and {len(inputs.tunes)} tuning log(s), without simulating anything. Units: mm, "
        "mm/s, rad/s, s.",
        *inputs.notes,
    )


def _label(item: str) -> str:
    """The short name of a missing item: its text before the first ": " or " (" (the rest,
    with the command that makes it, is in its section)."""
    cuts = [i for i in (item.find(": "), item.find(" (")) if i > 0]
    return item[: min(cuts)] if cuts else item


def glance(sections: Sequence[Section]) -> tuple[str, ...]:
    """The report's summary at the top, computed from the data: every section's verdicts
    (:attr:`Section.verdicts`), then what is missing as one short list (each section says
    which command makes it)."""
    lines = [v for s in sections for v in s.verdicts]
    missing = list(dict.fromkeys(_label(m) for s in sections for m in s.missing))
    if not lines:
        lines.append("No finding: these inputs hold none of the runs a verdict is made of.")
    if missing:
        lines.append(
            "Not in these inputs (each section says which command makes it): "
            + "; ".join(missing)
            + "."
        )
    return tuple(lines)
