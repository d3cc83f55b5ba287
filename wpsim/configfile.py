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

import argparse
import dataclasses
import functools
import json
import math
import os
import tomllib
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self, TypeVar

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
    ``{ latency = 0, slip-sigma = 0.1 }``, or the flag's text ``latency=0,slip-sigma=0.1``) as
    (field name, value) pairs, each value parsed by :func:`wpsim.realism.parse_value`."""
    from wpsim.realism import PARAMETERS, parse_value

    if isinstance(value, str):
        items = [item.partition("=") for item in value.split(",")]
        bad = next((k for k, sep, _ in items if not sep), None)
        if bad is not None:
            raise ValueError(f"expected KEY=VALUE, got {bad!r}")
        value = {k.strip(): v.strip() for k, _, v in items}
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


# --------------------------------------------------------------------------- declared keys


@dataclass(frozen=True, slots=True)
class Key:
    """One option, declared once: a key of a config file and the flag of a command.

    From a list of keys, :func:`add_flags` makes a parser's flags and :class:`Keys` reads a
    file, reads the flags and lays them over the file: the key ``pose-rate`` is the flag
    ``--pose-rate`` and the attribute ``pose_rate`` (its ``dest``), and the same :attr:`parse`
    reads the file's value and the flag's text.

    Attributes:
        help: the flag's help text: what it is, its unit and its default.
        parse: the value parser (of this module: a file's value or a flag's text, ValueError);
            None: a string, one of :attr:`choices` if given.
        default: the value when the key is not given.
        metavar, choices, action, nargs, const: the flag's, for argparse (with ``choices``
            the file's value must be one of them, and argparse words the flag's error).
        group: the title of the flag's group in ``--help``, or (title, description); None:
            the parser's own options.
        exclusive: keys that share it are mutually exclusive flags, a file gives at most one
            of them, and a flag among them replaces the file's whole set.
        file: a key of the config file too (False: a flag only, such as ``--force``).
        name: the key (set from the field name when it is a field of a :class:`Keys` class).
        flags: the flag's strings when not ``--<name>`` (a positional argument: its name).
        dest: the attribute (set from the name).
        build: for a field of a config class, the key's value (given or default) to the
            field's (e.g. files to what they hold).
        write: the field's value to the key's in a config file (default: tuples as lists).
        record: in the configuration a log records: "always", "changed" (only when not the
            default) or "never" (where the work goes, not what it is).
    """

    help: str
    parse: Callable[[object], Any] | None = None
    default: Any = None
    metavar: str | None = None
    choices: Sequence[str] | None = None
    group: str | tuple[str, str] | None = None
    exclusive: str | None = None
    action: Any = None
    nargs: str | None = None
    const: Any = None
    file: bool = True
    name: str = ""
    flags: tuple[str, ...] = ()
    dest: str = ""
    build: Callable[[Any], Any] | None = None
    write: Callable[[Any], Any] | None = None
    record: str = "always"

    def __post_init__(self) -> None:
        if self.name and not self.dest:
            object.__setattr__(self, "dest", self.name.replace("-", "_"))

    @property
    def parser(self) -> Callable[[object], Any]:
        """:attr:`parse`, else a string (one of :attr:`choices` if given)."""
        if self.parse is not None:
            return self.parse
        return text if self.choices is None else choice(self.choices)

    def resolved(self, field_name: str) -> Key:
        """This key as the field ``field_name`` of a class declares it (its name unless the
        key has one, and the dest of the name)."""
        name = self.name or field_name.replace("_", "-")
        return dataclasses.replace(self, name=name, dest=name.replace("-", "_"))

    def add_to(self, parser: Any, *, given: bool) -> None:
        """Add the flag to ``parser`` (a parser or a group); its default is None if ``given``
        (a config file fills what the flags leave out), else :attr:`default`."""
        flags = self.flags or (f"--{self.name}",)
        options: dict[str, Any] = {"help": self.help, "default": None if given else self.default}
        if flags[0].startswith("-"):
            options["dest"] = self.dest
        switch = self.action in ("store_true", "store_const", argparse.BooleanOptionalAction)
        if self.choices is not None:
            options["choices"] = self.choices
        elif not switch:
            options["type"] = arg_type(self.parser, self.dest or self.name)
        for name in ("metavar", "action", "nargs", "const"):
            if getattr(self, name) is not None:
                options[name] = getattr(self, name)
        parser.add_argument(*flags, **options)


def switch(name: str, help: str, **options: Any) -> Key:
    """A flag that is a switch (``--name``: True, else False), not a key of a file."""
    return Key(help, name=name, action="store_true", default=False, file=False, **options)


def positional(name: str, metavar: str, help: str, nargs: str = "?", default: Any = None) -> Key:
    """A positional argument (not a key of a file)."""
    return Key(help, default=default, flags=(name,), nargs=nargs, metavar=metavar, file=False)


def check_applies(given: object, dests: Iterable[str], owner: str, chosen: str = "") -> None:
    """ValueError if a flag of ``dests`` is given (not None as an attribute of ``given``):
    it applies only to ``owner`` (``--spec applies only to --scenario random, not to
    --scenario turn``), not to what was ``chosen``."""
    flags = [f"--{d.replace('_', '-')}" for d in dests if getattr(given, d) is not None]
    if flags:
        verb = "applies" if len(flags) == 1 else "apply"
        but = f", not to {chosen}" if chosen else ""
        raise ValueError(f"{', '.join(flags)} {verb} only to {owner}{but}")


def key(default: Any = dataclasses.MISSING, help: str = "", **options: Any) -> Any:
    """A field of a :class:`Keys` class: None unless given, its :class:`Key` in the metadata
    (``like=KEY``: that key, with the options given changed)."""
    return dataclasses.field(default=None, metadata={"keys": (_key(default, help, options),)})


def option(default: Any, help: str = "", *, keys: tuple[Key, ...] = (), **options: Any) -> Any:
    """A field of a config class that is also a key (:func:`keys_of` makes its keys class;
    ``like=KEY`` as for :func:`key`). With ``keys``, the field is made from several keys by
    the class itself (not by :func:`built` and :func:`options_of`)."""
    own = keys or (_key(default, help, options),)
    return dataclasses.field(default=default, metadata={"keys": own, "by_hand": bool(keys)})


def _key(default: Any, help: str, options: dict[str, Any]) -> Key:
    like = options.pop("like", None)
    if help:
        options["help"] = help
    if default is not dataclasses.MISSING:
        options["default"] = default
    return Key(**options) if like is None else dataclasses.replace(like, **options)


def declared(cls: type) -> tuple[Key, ...]:
    """The keys declared by the fields of the dataclass ``cls``, in their order."""
    return tuple(k for _, k in _fields(cls))


@functools.cache
def _fields(cls: type) -> tuple[tuple[str | None, Key], ...]:
    """(attribute, key) of each key of ``cls``; the attribute is None for a key of a field
    made by hand."""
    out: list[tuple[str | None, Key]] = []
    for f in dataclasses.fields(cls):
        keys = f.metadata.get("keys", ())
        if f.metadata.get("by_hand"):
            out += [(None, k.resolved(k.name)) for k in keys]
        else:
            out += [(f.name, k.resolved(f.name)) for k in keys]
    return tuple(out)


def add_flags(parser: argparse.ArgumentParser, keys: Iterable[Key], *, given: bool = False) -> None:
    """Add the flags of ``keys`` in order, each to its group (made on first use), the keys
    sharing :attr:`Key.exclusive` in one mutually exclusive group."""
    groups: dict[object, Any] = {}
    for k in keys:
        where: Any = parser
        if k.group is not None:
            if k.group not in groups:
                title = (k.group,) if isinstance(k.group, str) else k.group
                groups[k.group] = parser.add_argument_group(*title)
            where = groups[k.group]
        if k.exclusive is not None:
            if (k.group, k.exclusive) not in groups:
                groups[k.group, k.exclusive] = where.add_mutually_exclusive_group()
            where = groups[k.group, k.exclusive]
        k.add_to(where, given=given)


def inserted(keys: Iterable[Key], after: Mapping[str, tuple[Key, ...]]) -> tuple[Key, ...]:
    """``keys`` with the keys ``after[dest]`` inserted after the key ``dest`` (a command's own
    flags among those of its config file)."""
    return tuple(item for k in keys for item in (k, *after.get(k.dest, ())))


def arg_type(parse: Callable[[object], T], name: str) -> Callable[[str], T]:
    """argparse ``type=`` from a value parser of this module: a flag accepts what the matching
    file key accepts, and its ValueError becomes argparse's ``argument --flag: message``."""

    def convert(value: str) -> T:
        try:
            return parse(value)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name
    return convert


class Keys:
    """Base of a frozen dataclass whose fields are the keys of a config file (None: not
    given), each declared once by :func:`key` (or made by :func:`keys_of` from a config
    class's :func:`option` fields). It reads a file (:meth:`from_mapping`, :meth:`from_toml`)
    and the flags (:meth:`from_args`), and lays one over the other (:meth:`merged`)."""

    __slots__ = ()
    #: What the file is called in messages.
    FILE: ClassVar[str] = "config file"

    @classmethod
    def flags(cls) -> tuple[Key, ...]:
        """Every key, in the order of the fields (of ``--help``)."""
        return declared(cls)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The keys a file may hold."""
        return tuple(k.name for k in declared(cls) if k.file)

    @classmethod
    def _sets(cls) -> dict[str, list[str]]:
        """The dests of each :attr:`Key.exclusive` set of keys."""
        sets: dict[str, list[str]] = {}
        for k in declared(cls):
            if k.exclusive is not None and k.file:
                sets.setdefault(k.exclusive, []).append(k.dest)
        return sets

    @classmethod
    def from_mapping(cls, table: Mapping[str, object], *, source: str = "") -> Self:
        """The keys of ``table`` (a parsed file), each checked; ``source`` names the file in
        errors. Raises ValueError for an unknown key (listing the keys), a bad value (naming
        the file and the key) or two keys of an exclusive set."""
        t = Table(table, cls.keys(), source)
        keys = cls(**{k.dest: t.get(k.name, k.parser) for k in declared(cls) if k.file})
        for members in cls._sets().values():
            given = [m.replace("_", "-") for m in members if getattr(keys, m) is not None]
            if len(given) > 1:
                where = f"{source}: " if source else ""
                raise ValueError(f"{where}give at most one of the keys {', '.join(given)}")
        return keys

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Self:
        """The keys of the file ``path`` (see :meth:`from_mapping`)."""
        return cls.from_mapping(read_toml(path, cls.FILE), source=os.fspath(path))

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> Self:
        """The flags given (not None); a repeated flag (``action="append"``) gives the items
        of all its values."""
        values = {}
        for k in declared(cls):
            value = getattr(args, k.dest, None)
            if k.action == "append" and value is not None:
                value = tuple(item for part in value for item in part)
            values[k.dest] = value
        return cls(**values)

    def merged(self, over: Self) -> Self:
        """These keys with those given in ``over`` laid on top; a key of an exclusive set
        given in ``over`` replaces the whole set (one engine, one training set: the last)."""
        values = {
            k.dest: getattr(self, k.dest)
            if getattr(over, k.dest) is None
            else getattr(over, k.dest)
            for k in declared(type(self))
        }
        for members in self._sets().values():
            if any(getattr(over, m) is not None for m in members):
                values.update({m: getattr(over, m) for m in members})
        return type(self)(**values)

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """The value of each key (by dest) when it is not given."""
        return dict(_defaults(cls))

    def value(self, dest: str) -> Any:
        """The key's value: given, or its default."""
        given = getattr(self, dest)
        return _defaults(type(self))[dest] if given is None else given


@functools.cache
def _defaults(cls: type) -> dict[str, Any]:
    return {k.dest: k.default for k in declared(cls)}


def keys_of(config: type, name: str, base: type = Keys) -> type:
    """The :class:`Keys` class of the config class ``config``: one field (None unless given)
    per :func:`option` of ``config``."""
    fields = [
        (k.dest, Any, dataclasses.field(default=None, metadata={"keys": (k,)}))
        for k in declared(config)
    ]
    return dataclasses.make_dataclass(name, fields, bases=(base,), frozen=True, slots=True)


def options_of(
    config: object,
    *,
    record: bool = False,
    order: Sequence[str] = (),
    extra: Mapping[str, object] | None = None,
) -> dict[str, object]:
    """The value of each :func:`option` of ``config`` as a config file writes it, by key: the
    keys named in ``order`` first, then the others in field order; None left out, with
    ``record`` the keys a log does not record, and a key recorded when "changed" left out at
    its default."""
    out: dict[str, object] = {}
    for attr, k in _fields(type(config)):
        if attr is None or (record and k.record == "never"):
            continue
        value = _written(k, getattr(config, attr))
        if value is not None and (k.record != "changed" or value != _written(k, k.default)):
            out[k.name] = value
    out.update(extra or {})
    first = {name: out.pop(name) for name in order if name in out}
    return first | out


def _written(k: Key, value: object) -> object:
    if value is not None and k.write is not None:
        return k.write(value)
    return list(value) if isinstance(value, tuple) else value


def built(config: type, keys: Keys, **given: object) -> dict[str, object]:
    """The fields of ``config`` from ``keys``: each key's value (given or default) through
    its :attr:`Key.build`, by attribute (the fields made by hand left out); ``given``
    replaces some."""
    out = {}
    for attr, k in _fields(config):
        if attr is not None:
            value = keys.value(k.dest)
            out[attr] = value if k.build is None else k.build(value)
    return out | given


def toml_value(value: object) -> str:
    """``value`` (bool, int, float, str, list, dict) written as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else "inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")
