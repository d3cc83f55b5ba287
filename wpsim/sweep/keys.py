"""The values of a sweep's keys that need more than a parser of :mod:`wpsim.configfile`:
seeds (a range kept lazy), tuning summaries (``tuned``), gain tables, the random-polyline
distribution, the robot and the robot-model overrides, and the engine keys ``workers`` and
``scheduler`` (shared with the tuning file)."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from wpsim import configfile, controllers, distributed
from wpsim.configfile import Key
from wpsim.options import RANDOM_SPECS
from wpsim.paths import RandomPolylineSpec
from wpsim.realism import PARAMETERS as REALISM_PARAMETERS
from wpsim.realism import REALISTIC
from wpsim.robot import PARAMETERS as ROBOT_PARAMETERS
from wpsim.robot import REALISTIC_OVERRIDES, Platform, Robot, label

__all__ = [
    "SEEDS_SYNTAX",
    "WHERE",
    "Seeds",
    "TunedGains",
    "canonical_seeds",
    "engine_keys",
    "every_controller",
    "gain_table",
    "grouped",
    "one_or_list",
    "parse_seeds",
    "random_spec",
    "read_tuned",
    "realism_written",
    "robot_realism",
    "robot_written",
    "seeds_written",
]


@dataclass(frozen=True, slots=True)
class TunedGains:
    """Point A of a tuning summary (``wpsim tune``'s JSON): ``controller``, ``gains`` in the
    controller's order, and the ``source`` file."""

    controller: str
    gains: tuple[float, ...]
    source: str


def read_tuned(file: str) -> TunedGains:
    """Point A of the tuning summary ``file`` (written by ``wpsim tune``).

    Raises:
        ValueError: the file is missing, not JSON, or not a tuning summary; the message names
            the file and the field.
    """
    if not os.path.isfile(file):
        raise ValueError(f"tuned: file {file!r} does not exist (wpsim tune writes it)")
    try:
        with open(file, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"tuned: {file}: not a JSON tuning summary ({exc})") from None
    try:
        name = data["controller"]
        names = data["gain_names"]
        chosen = data["selected"]["gains"]
        gains = tuple(float(chosen[n]) for n in names)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"tuned: {file}: not a tuning summary of wpsim tune (needs controller, gain_names "
            f"and selected.gains; problem with {exc})"
        ) from None
    if not isinstance(name, str) or not all(math.isfinite(g) for g in gains):
        raise ValueError(f"tuned: {file}: point A has non-finite gains {list(gains)}")
    return TunedGains(name, gains, file)


#: Seeds of the random scenario: a range (``seeds = "0:1000"``, listed lazily) or a tuple.
Seeds = range | tuple[int, ...]
#: Seed lists longer than this are written to TOML as ``"START:STOP"`` (a range) or in full.
_SEEDS_LISTED = 100_000


def canonical_seeds(seeds: Sequence[int]) -> Seeds:
    """``seeds`` as a range if they are consecutive and ascending (so that a list and the range
    it spells compare equal), else as a tuple. A range of step 1 is never listed."""
    if isinstance(seeds, range):
        if seeds.step == 1 or len(seeds) <= 1:
            return range(seeds.start, seeds.start + len(seeds)) if len(seeds) else ()
        if len(seeds) > _SEEDS_LISTED:
            raise ValueError("seeds: a range with a step other than 1 is not supported")
    out = tuple(int(s) for s in seeds)
    if out and all(b == a + 1 for a, b in itertools.pairwise(out)):
        return range(out[0], out[-1] + 1)
    return out


#: The one syntax of seeds on every command and in every file (``wpsim sweep --seeds``, the
#: sweep file's ``seeds``, ``wpsim tune --seeds``): a range or a list.
SEEDS_SYNTAX = "START:STOP with STOP excluded, or S1,S2,..."


def parse_seeds(value: object) -> Seeds:
    """Seeds from ``START:STOP`` (STOP excluded), comma-separated integers, a TOML array of
    integers or one integer (:data:`SEEDS_SYNTAX`). A range stays a range
    (``"0:1000000000000"`` costs nothing)."""
    usage = f"expected seeds as {SEEDS_SYNTAX}, got {value!r}"
    dash = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", value) if isinstance(value, str) else None
    if dash is not None:
        lo, hi = int(dash.group(1)), int(dash.group(2))
        raise ValueError(f"{usage}: write {lo}:{hi + 1} for the seeds {lo} to {hi}")
    if isinstance(value, list | tuple):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise ValueError(usage)
        return canonical_seeds(value)
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ValueError(usage)
    text = str(value).strip()
    try:
        if ":" in text:
            lo, hi = (int(v) for v in text.split(":"))
            bounds: tuple[int, int] | None = (lo, hi)
        else:
            bounds = None
            listed = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(usage) from None
    if bounds is None:
        return canonical_seeds(listed)
    if bounds[1] <= bounds[0]:
        raise ValueError(f"seed range {text!r} is empty (STOP <= START)")
    return range(*bounds)


def seeds_written(seeds: Seeds) -> object:
    """Seeds as a sweep file writes them: listed, or ``"START:STOP"`` for a long range."""
    if isinstance(seeds, range) and len(seeds) > _SEEDS_LISTED:
        return f"{seeds.start}:{seeds.stop}"
    return list(seeds)


def gain_table(value: object) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """(controller, gains) pairs: a sweep file's ``[gains]`` table (controller = one gain list
    or a list of them), or one ``CONTROLLER=G1,G2,...`` (the flag's text)."""
    if isinstance(value, str):
        name, sep, gains = value.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"expected CONTROLLER=G1,G2,... (e.g. new=1.51,45.84), got {value!r}")
        return ((name.strip(), configfile.floats(gains)),)
    if not isinstance(value, dict):
        raise ValueError("expected a table: controller = [g1, g2, ...] or [[...], [...]]")
    out = []
    for name, sets in value.items():
        if not isinstance(sets, list) or not sets:
            raise ValueError(f"{name}: expected a list of numbers or of lists")
        for g in sets if isinstance(sets[0], list) else [sets]:
            if not isinstance(g, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in g
            ):
                raise ValueError(f"{name}: expected lists of numbers, got {g!r}")
            out.append((str(name), tuple(float(v) for v in g)))
    return tuple(out)


def grouped(pairs: Sequence[tuple[str, tuple[float, ...]]]) -> tuple[Any, ...]:
    """(controller, gain sets) from (controller, gains) pairs, in the order given."""
    grouped: dict[str, list[tuple[float, ...]]] = {}
    for name, g in pairs:
        grouped.setdefault(name, []).append(g)
    return tuple((k, tuple(v)) for k, v in grouped.items())


def every_controller(names: tuple[str, ...]) -> tuple[str, ...]:
    """Controller names, ``all`` standing for every built-in and entry point."""
    if "all" not in names:
        return names
    if len(names) > 1:
        raise ValueError("controllers: 'all' stands alone (it is every built-in controller)")
    return tuple(controllers.available())


def random_spec(
    name: str | None,
    n_waypoints: tuple[float, ...] | None = None,
    segment_length: tuple[float, ...] | None = None,
    turn_range: tuple[float, ...] | None = None,
) -> tuple[RandomPolylineSpec, str]:
    """The distribution of random polylines: the preset ``name`` (default ``sharp``) with the
    given (min, max) ranges replaced, and how it was chosen (``"sharp"``, ``"sharp
    (modified)"``). Raises ValueError naming the bad range."""
    base_name = name or "sharp"
    base = RANDOM_SPECS[base_name]
    n_wp = base.n_waypoints
    if n_waypoints is not None:
        lo, hi = n_waypoints
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"n-waypoints must be whole numbers, got {lo:g},{hi:g}")
        n_wp = (int(lo), int(hi))
    seg = base.segment_length if segment_length is None else segment_length
    turn = base.turn_deg if turn_range is None else turn_range
    try:
        spec = RandomPolylineSpec(
            n_waypoints=n_wp,
            segment_length=(float(seg[0]), float(seg[1])),
            turn_deg=(float(turn[0]), float(turn[1])),
        )
    except ValueError as exc:
        raise ValueError(f"random scenario: {exc}") from None
    return spec, base_name if spec == base else f"{base_name} (modified)"


def one_or_list(values: tuple[float, ...]) -> object:
    """One value as a number (the file format before ``leg`` and ``tolerance`` were lists,
    and what a log of such a sweep records), several as a list."""
    return values[0] if len(values) == 1 else list(values)


def realism_written(pairs: tuple[tuple[str, object], ...]) -> dict[str, object]:
    """Robot-model overrides as the sweep file's table (the every-step control period, None,
    as "none")."""
    keys = {p.name: p.key for p in REALISM_PARAMETERS}
    return {keys[k]: "none" if v is None else v for k, v in pairs}


def robot_written(robot: Robot) -> object:
    """The robot as a sweep or tuning file writes it: a preset's name, else the table of its
    body parameters (its realistic model is in the ``realism`` key, :func:`robot_realism`)."""
    name = label(robot)
    if name != "custom":
        return name
    return {p.key: getattr(robot, p.name) for p in ROBOT_PARAMETERS}


def robot_realism(
    platform: Platform, given: tuple[tuple[str, object], ...]
) -> tuple[tuple[str, object], ...]:
    """The robot-model overrides of every model but ideal: the platform's realistic model
    with ``given`` (the ``realism`` key) on top, as (field, value) pairs. Reading back what a
    file writes (the robot as :func:`robot_written` names it, these overrides as ``realism``)
    gives them again: a preset's own overrides that the platform does not have are pinned to
    the realistic preset's values."""
    mine = dict(platform.realistic) | dict(given)
    written = dict(REALISTIC_OVERRIDES.get(label(platform.robot), ()))
    pinned = {k: getattr(REALISTIC, k) for k in written if k not in mine}
    return tuple((mine | pinned).items())


#: Where the work runs (:mod:`wpsim.distributed`): the group of ``--workers`` and
#: ``--scheduler`` in ``--help``.
WHERE = "where it runs (default: every core of this machine, the fastest way)"


def engine_keys(job: str, scheduler_note: str = "") -> tuple[Key, Key]:
    """The keys ``workers`` and ``scheduler`` of ``job`` (its words in the help), one or the
    other: a local Dask cluster of N worker processes, or the Dask cluster at an address."""
    where = dict(group=WHERE, exclusive="engine", record="never")
    return (
        Key(
            f"run the {job} on a local Dask cluster of N worker processes",
            distributed.parse_workers,
            metavar="N",
            name="workers",
            **where,
        ),
        Key(
            f"run the {job} on the Dask cluster whose scheduler is at ADDRESS "
            f"(tcp://host:8786); its workers need wpsim installed{scheduler_note}",
            distributed.parse_scheduler,
            metavar="ADDRESS",
            name="scheduler",
            **where,
        ),
    )
