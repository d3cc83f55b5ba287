"""What the subcommands share: :class:`UsageError`, and one run's simulation settings
(``wpsim run``, ``wpsim paper``).

Flags are declared once as :class:`wpsim.configfile.Key` (shared ones in :mod:`wpsim.options`,
a sweep's and a tuning's as the fields of :class:`wpsim.sweep.SweepConfig` and
:class:`wpsim.tune.config.TuneKeys`) and added by :func:`wpsim.configfile.add_flags`. A user's
mistake is reported before any simulation starts: a malformed value by the flag's parser
(argparse prints ``wpsim CMD: error: argument --dt: …`` and exits with status 2), a mistake
that needs more context (a gain count that does not match the controller, an option that does
not apply to the chosen scenario) by :class:`UsageError` or ``ValueError``, which
:func:`wpsim.cli.main` prints as one line with exit status 2. Units on the command line are
the paper preset's: mm, mm/s, rad (start heading), rad/s, s; turn angles are in degrees.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence

from wpsim.options import DT, INTEGRATOR, T_MAX, TOLERANCE
from wpsim.robot import Platform
from wpsim.sim import SimSettings

__all__ = [
    "SETTINGS",
    "UsageError",
    "note",
    "refuse_overwrite",
    "settings_from_args",
    "warn",
    "warn_default_gains",
]

#: One run's settings: ``--dt`` (s), ``--tolerance`` (mm), ``--t-max`` (s, None for the
#: simulator's bound), ``--integrator``.
SETTINGS = (DT, TOLERANCE, T_MAX, INTEGRATOR)


class UsageError(Exception):
    """A mistake in what the user asked for; reported in one line with exit status 2."""


def settings_from_args(args: argparse.Namespace, *, dt: float | None = None) -> SimSettings:
    """The :class:`SimSettings` of the flags :data:`SETTINGS`; ``dt`` (s) overrides
    ``args.dt`` (needed when ``--dt`` is a list)."""
    step = args.dt if dt is None else dt
    if isinstance(step, tuple):
        raise TypeError("args.dt is a list of time steps; pass dt= explicitly")
    return SimSettings(
        dt=float(step),
        tolerance=float(args.tolerance),
        t_max=None if args.t_max is None else float(args.t_max),
        integrator=args.integrator,
    )


def warn(args: argparse.Namespace, message: str) -> None:
    """Print ``wpsim COMMAND: warning: message`` on stderr (the work goes on)."""
    print(f"wpsim {args.command}: warning: {message}", file=sys.stderr)


def note(args: argparse.Namespace, message: str) -> None:
    """Print ``wpsim COMMAND: note: message`` on stderr (what the command did that a user may
    not expect)."""
    print(f"wpsim {args.command}: note: {message}", file=sys.stderr)


def default_gains_warning(platform: Platform, controllers: Sequence[str]) -> str | None:
    """Why the default gains of ``controllers`` may not suit ``platform`` (None on the paper's
    robot, or with no controller at its default gains): every controller's defaults are
    tuned for Table II's robot, in mm (the paper's k2 is in 1/mm^2, k3 in 1/mm)."""
    if platform.is_paper or not controllers:
        return None
    which = ", ".join(controllers)
    return (
        f"the default gains of {which} are tuned for the paper's robot (Table II: w_T 54 mm, "
        f"v_r 40 mm/s; gains in mm units, such as k2 in 1/mm^2); robot {platform.name} is "
        f"another robot: tune them for it (wpsim tune --robot {platform.spec or platform.name} "
        f"--controller {controllers[0]})"
    )


def warn_default_gains(
    args: argparse.Namespace, platform: Platform, controllers: Sequence[str]
) -> None:
    """:func:`warn` :func:`default_gains_warning`, if any."""
    message = default_gains_warning(platform, controllers)
    if message is not None:
        warn(args, message)


def refuse_overwrite(outputs: Iterable[str | os.PathLike[str]], force: bool) -> None:
    """UsageError naming the first of ``outputs`` (files or directories a command would write)
    that exists, unless ``force``: no command overwrites a result without being asked."""
    if force:
        return
    for out in outputs:
        if os.path.isdir(out) and not os.listdir(out):
            continue  # an empty directory made for the output holds nothing to lose
        if os.path.lexists(out):
            kind = "directory" if os.path.isdir(out) else "file"
            raise UsageError(
                f"{os.fspath(out)} exists (a {kind} of an earlier run); give --force to "
                "overwrite it, or another --out"
            )
