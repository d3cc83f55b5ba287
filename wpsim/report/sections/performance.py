"""wpsim's own speed, from the performance page that the benchmark tooling writes
(``python -m bench.track page``): its manifest ``performance.json`` and the figure files it
lists, in one folder (default ``reports/performance/``, relative to the working directory).

The report does not run or import the benchmark tooling: it copies the listed figures into its
own figure folder and shows the manifest's summary, figures and tables. A missing or malformed
manifest (another format, a missing key, a listed file that is not there) makes the section a
notice that names the problem and the commands that write the page.

Manifest (format ``wpsim-performance/1``), every key required::

    {"format": "wpsim-performance/1", "machine": str, "timer": str, "runs": int,
     "latest_run": int, "commit": str, "date": ISO 8601 str, "summary": str,
     "figures": [{"stem": str, "files": [str, ...], "title": str, "caption": str}, ...],
     "tables": [{"title": str, "text": str}, ...],
     "commands": {"record": str, "page": str}}

A figure's ``files`` are plain file names in the manifest's folder and include
``<stem>.png`` and ``<stem>.svg`` (the report shows the PNG and links the SVG). Other keys are
ignored. A manifest with ``"runs": 0`` (no saved run; its run keys are null) is a notice too.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from wpsim.report.context import Context
from wpsim.report.model import FigureRef, Preformatted, Section

__all__ = [
    "DEFAULT_DIR",
    "FIGURES",
    "FORMAT",
    "MANIFEST",
    "Manifest",
    "ManifestError",
    "build",
    "read_manifest",
]

#: The stems the benchmark page writes today (removed from the report's figure folder before
#: each build, like every section's figures). A manifest may list others.
FIGURES: tuple[str, ...] = ("performance_history", "performance_scaling")

TITLE = "Performance of wpsim itself"
#: The manifest's file name and format.
MANIFEST = "performance.json"
FORMAT = "wpsim-performance/1"
#: Where ``python -m bench.track page`` writes the page, relative to the working directory.
DEFAULT_DIR = Path("reports") / "performance"
#: The commands that record benchmarks and write the page (named when there is no manifest).
RECORD_COMMAND = "nox -s bench"
PAGE_COMMAND = "python -m bench.track page"

_KEYS: dict[str, type | tuple[type, ...]] = {
    "format": str,
    "machine": str,
    "timer": str,
    "runs": int,
    "latest_run": int,
    "commit": str,
    "date": str,
    "summary": str,
    "figures": list,
    "tables": list,
    "commands": dict,
}
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


class ManifestError(ValueError):
    """The manifest is missing or malformed; the message names the problem."""


@dataclass(frozen=True, slots=True)
class Manifest:
    """A performance manifest, checked: every key of the format, and ``folder`` where it and
    its figure files are."""

    folder: Path
    data: dict[str, Any]

    @property
    def figures(self) -> list[dict[str, Any]]:
        return self.data["figures"]

    @property
    def command(self) -> str:
        """The commands that remake the page: record, then page."""
        c = self.data["commands"]
        return f"{c['record']} && {c['page']}"


def _check_figure(i: int, fig: object, folder: Path) -> None:
    where = f"figures[{i}]"
    if not isinstance(fig, dict):
        raise ManifestError(f"{where} is not an object")
    for key, kind in (("stem", str), ("files", list), ("title", str), ("caption", str)):
        if not isinstance(fig.get(key), kind):
            raise ManifestError(f"{where} lacks the {kind.__name__} {key!r}")
    stem, files = fig["stem"], fig["files"]
    if not _PLAIN_NAME.fullmatch(stem):
        raise ManifestError(f"{where}: stem {stem!r} is not a plain file name")
    for name in files:
        if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name):
            raise ManifestError(f"{where}: file {name!r} is not a plain file name")
        if not (folder / name).is_file():
            raise ManifestError(f"{where}: listed file {name} is not in {folder}")
    for ext in (".png", ".svg"):
        if f"{stem}{ext}" not in files:
            raise ManifestError(f"{where}: files lack {stem}{ext}")


def read_manifest(folder: Path) -> Manifest:
    """The manifest in ``folder``, checked against the format; ManifestError otherwise."""
    path = folder / MANIFEST
    if not path.is_file():
        raise ManifestError(f"no {path}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ManifestError(f"{path} is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{path} is not a JSON object")
    if data.get("format") != FORMAT:
        raise ManifestError(f"{path} has format {data.get('format')!r}, expected {FORMAT!r}")
    if data.get("runs") == 0:  # the page of an empty history: its run keys are null
        raise ManifestError(f"{path} holds no saved benchmark run")
    for key, kind in _KEYS.items():
        value = data.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ManifestError(f"{path} lacks the key {key!r} (or it is not a {kind.__name__})")
    try:
        datetime.fromisoformat(data["date"])
    except ValueError:
        raise ManifestError(f"{path}: date {data['date']!r} is not ISO 8601") from None
    for i, fig in enumerate(data["figures"]):
        try:
            _check_figure(i, fig, folder)
        except ManifestError as exc:
            raise ManifestError(f"{path}: {exc}") from None
    for i, table in enumerate(data["tables"]):
        if not isinstance(table, dict) or not all(
            isinstance(table.get(k), str) for k in ("title", "text")
        ):
            raise ManifestError(f"{path}: tables[{i}] lacks the string 'title' or 'text'")
    commands = data["commands"]
    if not all(isinstance(commands.get(k), str) for k in ("record", "page")):
        raise ManifestError(f"{path}: commands lacks the string 'record' or 'page'")
    return Manifest(folder, data)


def build(ctx: Context) -> Section | None:
    """The section, or None without a performance folder (a report built outside wpsim's
    checkout, whose benchmark page measures that checkout, not these logs)."""
    if ctx.performance_dir is None:
        return None
    ctx.note("reading the performance page")
    try:
        manifest = read_manifest(ctx.performance_dir)
        own = set(ctx.figure_stems) - set(FIGURES)
        for fig in manifest.figures:
            for name in fig["files"]:
                if Path(name).stem in own:
                    raise ManifestError(f"figure file {name} would replace one of the report's own")
    except ManifestError as exc:
        return Section(
            "performance",
            TITLE,
            missing=(
                f"the performance page: {exc} (record the benchmarks with `{RECORD_COMMAND}`, "
                f"then write the page with `{PAGE_COMMAND}`)",
            ),
            command=f"{RECORD_COMMAND} && {PAGE_COMMAND}",
        )
    figures = []
    for fig in manifest.figures:
        for name in fig["files"]:
            shutil.copyfile(manifest.folder / name, ctx.fig_dir / name)
        ctx.written.append(fig["stem"])
        figures.append(FigureRef(fig["stem"], fig["title"], fig["caption"]))
    d = manifest.data
    about = (
        f"Run {d['latest_run']} of {d['runs']} (commit {d['commit']}, {d['date']}) on "
        f"{d['machine']}, timer {d['timer']}; from {manifest.folder / MANIFEST}."
    )
    return Section(
        "performance",
        TITLE,
        paragraphs=(d["summary"], about),
        figures=tuple(figures),
        blocks=tuple(Preformatted(t["title"], t["text"]) for t in d["tables"]),
        command=manifest.command,
    )
