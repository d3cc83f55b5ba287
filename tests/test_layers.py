"""Imports run one way: core → logs → experiments → report → command line.

Every module of ``wpsim`` is assigned a layer by :data:`LAYERS` (by its dotted name or the package
it lives in); the test reads every module's source, collects every ``import`` and ``from … import``
(module-level and inside functions alike) of a ``wpsim`` module, and fails on one that reaches a
higher layer, naming the file, the line and both layers. A new module must be given a layer here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import wpsim

PACKAGE = Path(wpsim.__file__).resolve().parent

#: Layer of each module or package, lowest first. A module's layer is that of the longest
#: matching prefix of its dotted name.
LAYERS: dict[str, int] = {
    # core: robot, errors, paths, sim, metrics, controllers and what they share
    "wpsim": 0,
    "wpsim._types": 0,
    "wpsim.defaults": 0,
    "wpsim.robot": 0,
    "wpsim.realism": 0,
    "wpsim.errors": 0,
    "wpsim.paths": 0,
    "wpsim.sim": 0,
    "wpsim.kernel": 0,
    "wpsim.metrics": 0,
    "wpsim.safety": 0,
    "wpsim.controllers": 0,
    "wpsim.progress": 0,
    "wpsim.textformat": 0,
    "wpsim.configfile": 0,
    "wpsim.budget": 0,
    "wpsim.ordered": 0,
    # logs
    "wpsim.logs": 1,
    # experiments
    "wpsim.sweep": 2,
    "wpsim.paper": 2,
    "wpsim.tune": 2,
    "wpsim.analysis": 2,
    "wpsim.mainjob": 2,
    "wpsim.distributed": 2,
    "wpsim.digests": 2,
    # report
    "wpsim.report": 3,
    # command line
    "wpsim.cli": 4,
    "wpsim.commands": 4,
    "wpsim.__main__": 4,
}
NAMES = ("core", "logs", "experiments", "report", "command line")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(name: str) -> int | None:
    best = None
    for prefix in LAYERS:
        if (name == prefix or name.startswith(prefix + ".")) and (
            best is None or len(prefix) > len(best)
        ):
            best = prefix
    if best == "wpsim" and name != "wpsim":
        return None  # a top-level module with no layer of its own
    return None if best is None else LAYERS[best]


def _imports(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, imported wpsim module) of every import in ``source``, relative ones resolved."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            found.append((node.lineno, target))
            # `from wpsim import sweep` imports the module wpsim.sweep
            found += [(node.lineno, f"{target}.{a.name}") for a in node.names]
    return [(line, name) for line, name in found if name == "wpsim" or name.startswith("wpsim.")]


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_layer() -> None:
    missing = [_module_name(p) for p in MODULES if _layer(_module_name(p)) is None]
    assert not missing, f"give these modules a layer in tests/test_layers.py: {missing}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_imports_run_one_way(path: Path) -> None:
    module = _module_name(path)
    mine = _layer(module)
    assert mine is not None
    upward = []
    source = path.read_text(encoding="utf-8")
    for line, name in _imports(source, module, path.name == "__init__.py"):
        theirs = _layer(name)
        if theirs is None:  # `from wpsim import __version__` and the like
            continue
        if theirs > mine:
            upward.append(
                f"{path.relative_to(PACKAGE.parent)}:{line} ({NAMES[mine]}) imports {name} "
                f"({NAMES[theirs]})"
            )
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_checker_sees_upward_and_relative_imports() -> None:
    """The checker itself: a core module importing the report, directly or relatively."""
    found = _imports(
        "from wpsim.report import build\nfrom ..report import figures\n", "wpsim.sim.x", False
    )
    names = [n for _, n in found]
    assert "wpsim.report.build" in names
    assert "wpsim.report.figures" in names
    assert all(_layer(n) == 3 for n in names if n.startswith("wpsim.report"))


def test_subcommands_do_not_import_each_other() -> None:
    """A subcommand module imports only the shared ``wpsim.commands._common``, never another
    subcommand (what the options of several commands share lives there)."""
    crossing = []
    for path in sorted((PACKAGE / "commands").glob("*.py")):
        module = _module_name(path)
        for line, name in _imports(path.read_text(encoding="utf-8"), module, False):
            sibling = name.startswith("wpsim.commands.") and name != module
            if sibling and name != "wpsim.commands._common":
                crossing.append(f"{path.name}:{line} imports {name}")
    assert not crossing, "subcommands importing subcommands:\n" + "\n".join(crossing)
