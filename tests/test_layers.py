"""Imports run one way: core → logs → experiments → report → command line.

Every module of ``wpsim`` is assigned a layer by :data:`LAYERS` (by its dotted name or the package
it lives in); the test reads every module's source, collects every ``import`` and ``from … import``
(module-level and inside functions alike) of a ``wpsim`` module, and fails on one that reaches a
higher layer, naming the file, the line and both layers. A new module must be given a layer here.

No import cycle either, within a layer too: the same imports (those under ``TYPE_CHECKING`` and
through ``importlib.import_module`` with a literal name included) make a graph of the modules,
and :func:`test_no_import_cycles` fails on any cycle of it (graphlib), naming its modules and the
line of each import.
"""

from __future__ import annotations

import ast
import graphlib
import itertools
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
    "wpsim.legs": 0,
    "wpsim.controllers": 0,
    "wpsim.progress": 0,
    "wpsim.textformat": 0,
    "wpsim.trace": 0,
    "wpsim.configfile": 0,
    "wpsim.options": 0,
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
    "wpsim.evaluation.suite": 2,
    "wpsim.evaluation.runs": 2,
    # report
    "wpsim.report": 3,
    "wpsim.evaluation": 3,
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


MODULES = sorted(PACKAGE.rglob("*.py"))
#: Every wpsim module's dotted name.
MODULE_NAMES = frozenset(_module_name(p) for p in MODULES)


def _dynamic(node: ast.AST) -> str | None:
    """The literal name, or the literal start of an f-string name, given to
    ``importlib.import_module`` (None for any other call)."""
    if not (isinstance(node, ast.Call) and node.args):
        return None
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
    if name != "import_module":
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
        return str(arg.values[0].value) + "*"  # f"wpsim.commands.{name}": any such module
    return None


def _imports(
    source: str, module: str, is_package: bool, modules: frozenset[str] = MODULE_NAMES
) -> list[tuple[int, str]]:
    """(line, wpsim module) of every import in ``source``: at module level, inside functions
    and under ``TYPE_CHECKING`` alike, relative ones resolved; ``from X import y`` imports the
    module X.y where there is one, else X; ``importlib.import_module`` with a literal name
    imports that module, with an f-string every module whose name starts as its literal part.
    A package's ``__init__``, which Python runs before any module of the package, is counted
    only where it is imported itself (``from wpsim.logs import open_log``)."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            subs = [f"{target}.{a.name}" for a in node.names]
            found += [(node.lineno, m) for m in subs if m in modules]
            if any(m not in modules for m in subs):  # a name defined in X itself
                found.append((node.lineno, target))
        elif (name := _dynamic(node)) is not None:
            if name.endswith("*"):
                found += [(node.lineno, m) for m in sorted(modules) if m.startswith(name[:-1])]
            else:
                found.append((node.lineno, name))
    return [(line, name) for line, name in found if name == "wpsim" or name.startswith("wpsim.")]


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, dict[str, int]]:
    """module -> {wpsim module it imports: line of the first such import}, from ``sources``
    (module -> (its source, whether it is a package's ``__init__``)); imports of modules
    outside ``sources`` and of the module itself are left out."""
    names = frozenset(sources)
    graph: dict[str, dict[str, int]] = {}
    for module, (source, is_package) in sources.items():
        edges: dict[str, int] = {}
        for line, name in _imports(source, module, is_package, names):
            if name in names and name != module:
                edges.setdefault(name, line)
        graph[module] = edges
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Cycles of ``graph`` (each a list of modules, the first repeated at the end, each
    importing the next), found by graphlib one at a time: after each, its first import is
    taken out and the search repeated, so every cycle's modules are named at least once."""
    left = {m: dict(edges) for m, edges in graph.items()}
    cycles = []
    while True:
        # graphlib's predecessors: module m comes after what it imports
        try:
            graphlib.TopologicalSorter({m: set(e) for m, e in left.items()}).prepare()
        except graphlib.CycleError as exc:
            cycle = list(reversed(exc.args[1]))  # importer first
            cycles.append(cycle)
            del left[cycle[0]][cycle[1]]
            continue
        return cycles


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
        if path.name == "__init__.py":  # the parser, which loads every subcommand
            continue
        module = _module_name(path)
        for line, name in _imports(path.read_text(encoding="utf-8"), module, False):
            sibling = name.startswith("wpsim.commands.") and name != module
            if sibling and name != "wpsim.commands._common":
                crossing.append(f"{path.name}:{line} imports {name}")
    assert not crossing, "subcommands importing subcommands:\n" + "\n".join(crossing)


def _describe(cycle: list[str], graph: dict[str, dict[str, int]]) -> str:
    return (
        " -> ".join(f"{a} (line {graph[a][b]})" for a, b in itertools.pairwise(cycle))
        + f" -> {cycle[-1]}"
    )


def test_no_import_cycles() -> None:
    """No two wpsim modules import each other, directly or around a longer loop, counting
    imports inside functions (an import that only runs later is still a dependency both
    ways: whatever is shared belongs in a module both can import)."""
    graph = import_graph(
        {_module_name(p): (p.read_text(encoding="utf-8"), p.name == "__init__.py") for p in MODULES}
    )
    cycles = import_cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(_describe(c, graph) for c in cycles)


def test_the_checker_sees_cycles_through_functions_and_importlib() -> None:
    """The cycle check itself: an import inside a function, one under TYPE_CHECKING and one
    through importlib each close a cycle, named in import order; one way is no cycle."""
    sources = {
        "wpsim.a": ("from wpsim import b\n", False),
        "wpsim.b": ("def f():\n    from wpsim.a import x\n", False),
        "wpsim.p": ("import importlib\nimportlib.import_module(f'wpsim.q.{n}')\n", True),
        "wpsim.q.r": ("from wpsim.p import thing\n", False),
        "wpsim.s": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import wpsim.t\n",
            False,
        ),
        "wpsim.t": ("from wpsim import s\n", False),
        "wpsim.u": ("from wpsim import a, b\n", False),
    }
    graph = import_graph(sources)
    assert graph["wpsim.b"] == {"wpsim.a": 2}
    assert graph["wpsim.p"] == {"wpsim.q.r": 2}
    cycles = import_cycles(graph)
    assert sorted(sorted(set(c)) for c in cycles) == [
        ["wpsim.a", "wpsim.b"],
        ["wpsim.p", "wpsim.q.r"],
        ["wpsim.s", "wpsim.t"],
    ]
    for c in cycles:
        assert c[0] == c[-1]
        assert all(b in graph[a] for a, b in itertools.pairwise(c))
    assert "wpsim.b (line 2) -> wpsim.a" in "".join(_describe(c, graph) for c in cycles)
    del sources["wpsim.b"], sources["wpsim.q.r"], sources["wpsim.t"]
    assert import_cycles(import_graph(sources)) == []
