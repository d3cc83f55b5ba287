"""Count the suite's items and the property items among them (tests/README.md, "Counting").

    python tests/count_properties.py [PYTEST_ARGS...]

Collects with ``pytest --collect-only`` (tests/ and bench/, as a bare pytest would) and counts
the items whose test function Hypothesis drives (``is_hypothesis_test``: the items that
tests/conftest.py marks ``property``). Prints one line: items, property items and their share,
and the same for test functions (parametrized cases counted once).
"""

from __future__ import annotations

import sys

import pytest


class _Items:
    """A pytest plugin that keeps the collected items."""

    def __init__(self) -> None:
        self.items: list[pytest.Item] = []

    def pytest_collection_modifyitems(self, items: list[pytest.Item]) -> None:
        self.items = list(items)


def main(argv: list[str]) -> int:
    got = _Items()
    code = pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider", *argv], plugins=[got])
    prop = [i for i in got.items if getattr(getattr(i, "obj", None), "is_hypothesis_test", False)]
    marked = [i for i in got.items if i.get_closest_marker("property") is not None]
    assert len(marked) == len(prop), "every Hypothesis test carries the property marker"
    funcs = {i.nodeid.split("[")[0] for i in got.items}
    pfuncs = {i.nodeid.split("[")[0] for i in prop}
    share = 100 * len(prop) / max(len(got.items), 1)
    print(
        f"items {len(got.items)}, property items {len(prop)} ({share:.1f} %); "
        f"test functions {len(funcs)}, property functions {len(pfuncs)}"
    )
    return int(code)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
