"""The report's opening paragraphs: what it compares and from which inputs."""

from __future__ import annotations

from wpsim.report.inputs import CONTROLLER_ORDER, Inputs
from wpsim.report.tables import controller_rank
from wpsim.report.text import short_list

__all__ = ["summary"]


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
