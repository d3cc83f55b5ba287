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

from wpsim.options import DT, INTEGRATOR, T_MAX, TOLERANCE
from wpsim.sim import SimSettings

__all__ = ["SETTINGS", "UsageError", "settings_from_args"]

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
