"""What a report holds, independent of its format: sections of text, tables and figures.

Every string here is *plain text*: the renderers (:mod:`wpsim.report.render`) escape all of it
for HTML and Markdown, so a scenario name or a controller name read from a log can never inject
markup. Numbers are already formatted (with their units in the header or caption).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Table:
    """A table of formatted cells.

    Attributes:
        header: column titles (with units).
        rows: one tuple of cells per row, each as long as ``header``.
        align: one letter per column, ``l`` or ``r`` (missing ones are ``l``).
        caption: what the table shows and how it was made.
        key: a stable identifier (the HTML element id, the tests' handle).
        title: a heading of its own, above it (for a section of several tables).
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    align: str = ""
    caption: str = ""
    key: str = ""
    title: str = ""

    def __post_init__(self) -> None:
        for i, row in enumerate(self.rows):
            if len(row) != len(self.header):
                raise ValueError(
                    f"table {self.key or self.caption[:30]!r}: row {i} has {len(row)} cells, "
                    f"the header {len(self.header)}"
                )


@dataclass(frozen=True, slots=True)
class FigureRef:
    """A figure saved as ``<stem>.png`` and ``<stem>.svg`` in the report's figure folder.

    Attributes:
        stem: file name without extension (also the HTML id).
        alt: short text alternative.
        caption: what was run (scenario geometry, dt, tolerance, gains, seed).
    """

    stem: str
    alt: str
    caption: str


@dataclass(frozen=True, slots=True)
class Preformatted:
    """Text shown as it is, in a fixed-width block (a table another tool printed).

    Attributes:
        title: what the block shows.
        text: the lines, as printed.
    """

    title: str
    text: str


@dataclass(frozen=True, slots=True)
class Section:
    """One item of the report.

    Attributes:
        key: stable identifier (HTML anchor).
        title: heading.
        paragraphs: text before the tables and figures.
        tables, figures: the content.
        blocks: preformatted text, after the figures.
        command: the shell command that regenerates the inputs of this item.
        missing: what could not be shown and why (rendered as a visible notice).
        notes: text after the content.
        verdicts: the section's findings in a line each, computed from the data, for the
            report's summary at the top (:attr:`Report.glance`).
    """

    key: str
    title: str
    paragraphs: tuple[str, ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[FigureRef, ...] = ()
    blocks: tuple[Preformatted, ...] = ()
    command: str = ""
    missing: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    verdicts: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class InputFile:
    """An input log: its path as given, the kind recognised, size in bytes, sha256, and a
    one-line description of what it holds (runs, scenarios, controllers)."""

    path: str
    kind: str
    size: int
    sha256: str
    contents: str = ""


@dataclass(frozen=True, slots=True)
class Reproducibility:
    """Versions, commit, seeds and input hashes.

    Attributes:
        versions: package -> version string of the running environment (python and every
            package the lock file pins).
        git_commit: the working tree's commit (with "+dirty" if modified), or "unknown".
        lock: (what, value) rows of the lock file: its path and sha256, and whether the
            environment matches it.
        seeds: what -> seed, as read from the logs.
        inputs: every input file with its sha256.
        command: the command that rebuilds this report from the same files.
        provenance: per input log (file, wpsim version, git commit, command line) as the log
            itself records them (the software that wrote the data).
        configs: per sweep log (file, its configuration as TOML).
    """

    versions: dict[str, str]
    git_commit: str
    seeds: tuple[tuple[str, str], ...]
    inputs: tuple[InputFile, ...]
    command: str
    provenance: tuple[tuple[str, str, str, str], ...] = ()
    configs: tuple[tuple[str, str], ...] = ()
    lock: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class Report:
    """A whole report.

    Attributes:
        name: the report's name (folder ``reports/<name>/``).
        title: page title.
        summary: opening paragraphs.
        sections: the items, in order.
        reproducibility: the reproducibility block.
        missing: report-wide list of what is missing (shown per section; ``wpsim report``
            prints it).
        glance: the summary at the top, a line each: the sections' verdicts, then what is
            missing in one short list.
    """

    name: str
    title: str
    summary: tuple[str, ...]
    sections: tuple[Section, ...]
    reproducibility: Reproducibility
    missing: tuple[str, ...] = field(default=())
    glance: tuple[str, ...] = field(default=())

    def figures(self) -> list[FigureRef]:
        return [f for s in self.sections for f in s.figures]

    def tables(self) -> dict[str, Table]:
        return {t.key: t for s in self.sections for t in s.tables if t.key}
