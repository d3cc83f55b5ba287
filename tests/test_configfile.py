"""wpsim.configfile's declared keys: one declaration gives the file's key, the flag, the merge of
the two and the default, and a file and a flag say the same thing about a value."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import ClassVar

import pytest

from wpsim import configfile
from wpsim.commands import build_parser
from wpsim.configfile import key
from wpsim.sweep import SweepKeys
from wpsim.tune.config import TuneKeys


@dataclass(frozen=True, slots=True)
class _Keys(configfile.Keys):
    FILE: ClassVar[str] = "test file"

    count: int | None = key(3, "a count", parse=lambda v: configfile.whole(v, 1), metavar="N")
    mode: str | None = key("a", "a mode", choices=("a", "b"))
    here: str | None = key(None, "one place", exclusive="where")
    there: str | None = key(None, "the other place", exclusive="where")
    items: tuple[str, ...] | None = key((), "items", parse=configfile.names, action="append")


def _flags(argv: list[str]) -> _Keys:
    parser = argparse.ArgumentParser(exit_on_error=False)
    configfile.add_flags(parser, _Keys.flags(), given=True)
    return _Keys.from_args(parser.parse_args(argv))


def test_a_file_and_flags_read_the_same_declaration() -> None:
    file = _Keys.from_mapping({"count": "4", "mode": "b", "here": "x"}, source="t.toml")
    assert (file.count, file.mode, file.here) == (4, "b", "x")
    assert _flags(["--count", "4", "--mode", "b", "--here", "x"]) == file
    assert _Keys().value("count") == 3  # the default, when not given
    assert _Keys.defaults() == {"count": 3, "mode": "a", "here": None, "there": None, "items": ()}
    # a repeated flag gives the items of all its values
    assert _flags(["--items", "a,b", "--items", "c"]).items == ("a", "b", "c")


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"size": 1}, "t.toml: unknown key 'size'; the keys are: count, here, items, mode, there"),
        ({"count": 0}, "t.toml: key 'count': must be >= 1, got 0"),
        ({"mode": "c"}, "t.toml: key 'mode': 'c' is not one of a, b"),
        ({"here": "x", "there": "y"}, "t.toml: give at most one of the keys here, there"),
    ],
)
def test_a_bad_file_is_one_message_naming_the_key(table: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _Keys.from_mapping(table, source="t.toml")


def test_a_bad_flag_says_what_the_file_would() -> None:
    with pytest.raises(argparse.ArgumentError, match="must be >= 1, got 0"):
        _flags(["--count", "0"])
    with pytest.raises(argparse.ArgumentError, match="not allowed with argument --here"):
        _flags(["--here", "x", "--there", "y"])


def test_flags_over_a_file_replace_an_exclusive_set_as_a_whole() -> None:
    file = _Keys.from_mapping({"count": 4, "here": "x"})
    merged = file.merged(_flags(["--there", "y"]))
    assert (merged.count, merged.here, merged.there) == (4, None, "y")
    assert file.merged(_Keys()) == file


@pytest.mark.parametrize(
    ("command", "keys", "flags_only"),
    [
        ("sweep", SweepKeys, {"config", "force", "plan", "progress"}),
        (
            "tune",
            TuneKeys,
            {"config", "compare", "seeds", "compare_algorithms", "no_log", "json", "rows"}
            | {"plan", "progress", "force"},
        ),
    ],
)
def test_every_key_is_a_flag_and_every_flag_but_the_command_s_a_key(
    command: str, keys: type[configfile.Keys], flags_only: set[str]
) -> None:
    args = build_parser().parse_args([command])
    dests = set(vars(args)) - {"command", "func", "subcommands", "parse_error"}  # the parser's
    assert dests - flags_only == {k.dest for k in keys.flags()}
    assert set(keys.keys()) == {k.name for k in keys.flags()}
