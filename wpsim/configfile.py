"""Reading configuration files: TOML tables whose keys are checked one by one.

The sweep file (:class:`wpsim.sweep.SweepConfig`), the tuning file
(:class:`wpsim.tune.config.TuneConfig`) and the main-job file (:mod:`wpsim.mainjob`) are TOML.
Their keys are the long flags of the matching command without the dashes, so each value is
accepted in the forms a flag's text and a TOML value naturally take: a list is a TOML array or a
comma-separated string (``dt = [0.005, 0.01]`` or ``dt = "0.005,0.01"``), a number is a TOML
number or its text.

Every parser here takes the raw value and returns a typed one, or raises ``ValueError`` with a
message that reads after ``key 'dt': `` (:meth:`Table.get` adds the file and the key). The
command line uses the same parsers as argparse ``type=`` functions, so a flag and a key accept
the same values and say the same thing about a bad one.

A core-level helper: it imports nothing from wpsim.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import TypeVar

__all__ = [
    "Table",
    "boolean",
    "choice",
    "finite",
    "floats",
    "names",
    "nonnegative",
    "positive",
    "positive_floats",
    "read_toml",
    "text",
    "whole",
]

T = TypeVar("T")


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, object]:
    """The table of the TOML file ``path``; ``what`` names the file in errors ("sweep file").

    Raises:
        ValueError: the file is missing, a directory, or not valid TOML (one line, naming it).
    """
    file = os.fspath(path)
    if not os.path.exists(file):
        raise ValueError(f"{what} {file!r} does not exist")
    if os.path.isdir(file):
        raise ValueError(f"{what} {file!r} is a directory")
    try:
        with open(file, "rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{file}: not valid TOML: {exc}") from None


class Table:
    """A TOML table read key by key, with errors naming the file and the key.

    Args:
        table: the parsed TOML (or any mapping of key to raw value).
        known: every key the table may hold; any other key is an error listing them.
        source: the file, for messages ("" for none).
    """

    def __init__(self, table: Mapping[str, object], known: Collection[str], source: str) -> None:
        self.source = source
        self._table = table
        where = f"{source}: " if source else ""
        for key in table:
            if key not in known:
                raise ValueError(
                    f"{where}unknown key {key!r}; the keys are: {', '.join(sorted(known))}"
                )

    def error(self, key: str, message: str) -> ValueError:
        """A ValueError naming the file and ``key``."""
        where = f"{self.source}: " if self.source else ""
        return ValueError(f"{where}key {key!r}: {message}")

    def get(self, key: str, parse: Callable[[object], T]) -> T | None:
        """``parse(value)`` of ``key``, or None if the table does not hold it."""
        if key not in self._table:
            return None
        try:
            return parse(self._table[key])
        except (ValueError, TypeError) as exc:
            raise self.error(key, str(exc)) from None


# --------------------------------------------------------------------------- value parsers


def _items(value: object) -> list[object]:
    """A list value's items: a TOML array, a comma-separated string, or one plain value."""
    if isinstance(value, list | tuple):
        if any(isinstance(v, list | tuple | dict) for v in value):
            raise ValueError(f"expected a list of plain values, got {value!r}")
        return list(value)
    if isinstance(value, str):
        fields = [f.strip() for f in value.split(",")]
        if any(not f for f in fields):
            raise ValueError(f"expected comma-separated values without empty fields, got {value!r}")
        return list(fields)
    if isinstance(value, dict):
        raise ValueError(f"expected a list or a value, got a table {value!r}")
    return [value]


def _number(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ValueError(f"expected a number, got {value!r}")
    try:
        number = float(value)
    except (ValueError, OverflowError):
        raise ValueError(f"expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"must be finite, got {value!r}")
    return number


def text(value: object) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ValueError(f"expected a string, got {value!r}")
    return value


def names(value: object) -> tuple[str, ...]:
    """Names: a list of strings or a comma-separated string; an empty list is ``()``."""
    if isinstance(value, list | tuple) and not value:
        return ()
    items: list[object] = value.split(",") if isinstance(value, str) else _items(value)
    if not items or any(not isinstance(v, str) or not v.strip() for v in items):
        raise ValueError(f"expected comma-separated names, got {value!r}")
    return tuple(str(v).strip() for v in items)


def boolean(value: object) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise ValueError(f"expected true or false, got {value!r}")
    return value


def finite(value: object) -> float:
    """A finite number."""
    return _number(value)


def positive(value: object) -> float:
    """A finite number > 0."""
    number = _number(value)
    if number <= 0:
        raise ValueError(f"must be a finite number > 0, got {value!r}")
    return number


def nonnegative(value: object) -> float:
    """A finite number >= 0."""
    number = _number(value)
    if number < 0:
        raise ValueError(f"must be >= 0, got {value!r}")
    return number


def whole(value: object, minimum: int | None = None) -> int:
    """A whole number (an integer or its text; not 2.0), at least ``minimum`` if given."""
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ValueError(f"expected a whole number, got {value!r}")
    try:
        number = int(value)
    except ValueError:
        raise ValueError(f"expected a whole number, got {value!r}") from None
    if minimum is not None and number < minimum:
        raise ValueError(f"must be >= {minimum}, got {number}")
    return number


def floats(value: object, count: int | None = None) -> tuple[float, ...]:
    """Finite numbers: a list or a comma-separated string (exactly ``count`` if given)."""
    items = _items(value)
    if count is not None and len(items) != count:
        raise ValueError(f"expected {count} comma-separated numbers, got {len(items)} in {value!r}")
    out = []
    for i, v in enumerate(items):
        try:
            out.append(_number(v))
        except ValueError as exc:
            raise ValueError(f"field {i + 1}: {exc}") from None
    return tuple(out)


def positive_floats(value: object) -> tuple[float, ...]:
    """Finite numbers, each > 0."""
    values = floats(value)
    for i, v in enumerate(values):
        if v <= 0:
            raise ValueError(f"field {i + 1} must be > 0, got {v:g} in {value!r}")
    return values


def choice(options: Sequence[str] | Collection[str]) -> Callable[[object], str]:
    """A parser accepting one of ``options``."""

    def parse(value: object) -> str:
        if not isinstance(value, str) or value not in options:
            raise ValueError(f"{value!r} is not one of {', '.join(map(str, options))}")
        return value

    return parse


def realism_table(value: object) -> tuple[tuple[str, object], ...]:
    """A table of robot-model parameters (keys :attr:`wpsim.realism.Parameter.key`, e.g.
    ``{ latency = 0, slip-sigma = 0.1 }``) as (field name, value) pairs, each value parsed by
    :func:`wpsim.realism.parse_value`."""
    from wpsim.realism import PARAMETERS, parse_value

    if not isinstance(value, Mapping):
        raise ValueError(f"expected a table of robot-model parameters, got {value!r}")
    by_key = {p.key: p.name for p in PARAMETERS}
    out = []
    for key, v in value.items():
        if key not in by_key:
            raise ValueError(f"unknown robot-model parameter {key!r}; choose {', '.join(by_key)}")
        try:
            out.append((by_key[key], parse_value(by_key[key], v)))
        except ValueError as exc:
            raise ValueError(f"{key}: {exc}") from None
    return tuple(out)
