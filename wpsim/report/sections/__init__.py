"""The report's sections, one module each, in the order the report shows them.

Each module exposes ``build(ctx: Context) -> Section`` (:class:`wpsim.report.context.Context`,
:class:`wpsim.report.model.Section`) and ``FIGURES``, the stems of the figures it may write
(``figures/<stem>.png`` and ``.svg``). A section selects its data from the context, draws its
figures (:mod:`wpsim.report.figures`) and writes its captions next to the data they describe;
when its data are not in the inputs it returns a section with ``missing`` set instead.

Modules whose name starts with ``_`` hold what several sections share.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from wpsim.report.context import Context
from wpsim.report.model import Section
from wpsim.report.sections import (
    fig2,
    fig5,
    fig6,
    fig7,
    max_t,
    optimisers,
    peers,
    performance,
    realism,
    robust,
    sensitivity,
    table3,
    turn_angle,
    zoom,
)

__all__ = ["FIGURE_STEMS", "SECTIONS", "SectionModule"]


class SectionModule(Protocol):
    """What a section module provides."""

    FIGURES: tuple[str, ...]
    build: Callable[[Context], Section | None]


#: The sections, in the report's order.
SECTIONS: tuple[SectionModule, ...] = (
    table3,
    sensitivity,
    fig2,
    fig5,
    optimisers,
    fig6,
    fig7,
    turn_angle,
    max_t,
    peers,
    realism,
    zoom,
    robust,
    performance,
)

#: Every figure a report can hold (the sections' FIGURES, in order).
FIGURE_STEMS: tuple[str, ...] = tuple(stem for s in SECTIONS for stem in s.FIGURES)
