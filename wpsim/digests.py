"""Digests of the main job's results: one sha256 per result table, so that two machines can
tell at once whether they got the same numbers.

``wpsim reproduce`` writes :data:`DEFAULT_FILE` (``data/runs/digests.json``) at the end of a
run; ``wpsim reproduce --check FILE`` digests the outputs on disk again and names the tables
that differ from another machine's file (:func:`compare`).

What is digested (:func:`file_tables`), per output file of the main job (:func:`job_files`):

- a sweep log (``.mcap``, or a sharded sweep's directory): ``runs``, its runs table (inputs and
  metrics of every run); ``scenarios`` and ``turns``, the tables of ``wpsim aggregate``
  (:func:`wpsim.analysis.scenario_table`, :func:`wpsim.analysis.turn_table`, safety columns
  included); and where it holds the paper's trajectories, ``table3`` (:func:`wpsim.paper.table3`)
  or, for a sensitivity study, ``sensitivity`` (the settings of :func:`wpsim.paper.sensitivity`);
- a tuning (its ``.json`` summary, or the summary inside its ``.mcap`` log): ``front`` (the
  Pareto front: gains and objectives) and ``A`` (point A: its gains and objectives as tuned,
  re-measured on the training paths and on the test paths);
- a comparison of optimisers (``compare-algorithms.json``): ``comparison``.

A table's digest is the sha256 of a canonical serialisation (:func:`frame_digest`): columns in
name order, rows sorted by every column that is not a list or struct, each value by its exact
bits (float64 little-endian, one NaN; integers as 64-bit; strings as UTF-8 with their length;
lists by their lengths and then their values; a null mask per column). A JSON document's is the
sha256 of its keys sorted, every float written as its hex bits (:func:`json_digest`). Never
digested: wall times (:data:`EXCLUDED_KEYS`), file names and log layout (:data:`EXCLUDED_COLUMNS`:
the log index, batch and lane, the time windows on the log's time line), host names.

Experiments layer: it reads logs (:mod:`wpsim.logs`) and computes the experiments' tables.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

if TYPE_CHECKING:
    from wpsim.mainjob import MainJob

__all__ = [
    "DEFAULT_FILE",
    "EXCLUDED_COLUMNS",
    "EXCLUDED_KEYS",
    "FORMAT",
    "Comparison",
    "check",
    "compare",
    "file_sha256",
    "file_tables",
    "frame_digest",
    "job_digests",
    "job_file",
    "job_files",
    "json_digest",
    "read",
    "write",
]

#: Where ``wpsim reproduce`` writes the digests of the shipped main job's run (relative to the
#: repository's top): :func:`job_file` of ``data/main.toml``.
DEFAULT_FILE = "data/runs/digests.json"
#: The ``format`` field of a digests file.
FORMAT = "wpsim-digests-1"
#: Columns of a table never digested: which log a run came from and where it sits in it (the
#: shards, batches and lanes of a sweep's partition, its window on the log's time line).
EXCLUDED_COLUMNS = frozenset({"source", "log", "batch", "lane", "log_start", "log_end"})
#: Keys of a JSON document never digested: wall times and speeds.
EXCLUDED_KEYS = frozenset({"timings_s", "evaluations_per_s", "seconds", "host", "hostname"})
#: Flags of a main-job step whose values are output files or lists of them (comma-separated).
_FILE_FLAGS = ("--out", "--tuned")


# --------------------------------------------------------------------------- canonical bytes


def _update_series(h: Any, s: pl.Series) -> None:
    """Feed ``s``'s values to the hash ``h``: a type tag, the null mask, then the values."""
    dtype = s.dtype
    nulls = s.is_null().to_numpy()
    h.update(nulls.astype(np.uint8).tobytes())
    if dtype.is_float():
        a = s.cast(pl.Float64).fill_null(0.0).to_numpy().astype("<f8", copy=True)
        a[np.isnan(a)] = np.nan  # one NaN
        h.update(b"f8" + a.tobytes())
    elif dtype == pl.Boolean:
        h.update(b"b1" + s.fill_null(False).to_numpy().astype(np.uint8).tobytes())
    elif dtype.is_integer():
        kind = "<i8" if dtype.is_signed_integer() else "<u8"
        h.update(kind.encode() + s.fill_null(0).to_numpy().astype(kind).tobytes())
    elif isinstance(dtype, (pl.List, pl.Array)):
        lengths = s.list.len().fill_null(0).to_numpy().astype("<i8")
        h.update(b"l8" + lengths.tobytes())
        inner = s.filter(pl.Series(lengths > 0)).explode() if lengths.any() else None
        if inner is not None:
            _update_series(h, inner)
    elif isinstance(dtype, pl.Struct):
        h.update(b"st")
        for field in s.struct.fields:
            h.update(field.encode() + b"\0")
            _update_series(h, s.struct.field(field))
    elif dtype.is_temporal():
        _update_series(h, s.to_physical())
    else:  # strings, categoricals, enums, anything else: as text
        h.update(b"s8")
        for v in s.cast(pl.String).fill_null("").to_list():
            b = v.encode("utf-8")
            h.update(len(b).to_bytes(8, "little") + b)


def _nested(dtype: pl.DataType) -> bool:
    return isinstance(dtype, (pl.List, pl.Array, pl.Struct))


def frame_digest(df: pl.DataFrame, *, exclude: Iterable[str] = EXCLUDED_COLUMNS) -> str:
    """The sha256 (hex) of ``df``'s canonical serialisation: the columns not in ``exclude``, in
    name order; rows sorted by every column that is not a list or struct (ties keep ``df``'s
    order); each value by its exact bits (module docstring). Equal tables, in any row or column
    order, give equal digests; any changed cell changes it."""
    drop = set(exclude)
    columns = sorted(c for c in df.columns if c not in drop)
    flat = [c for c in columns if not _nested(df.schema[c])]
    table = df.select(columns)
    if flat and table.height:
        table = table.sort(flat, nulls_last=True, maintain_order=True)
    h = hashlib.sha256(f"{FORMAT} rows {table.height}\n".encode())
    for c in columns:
        h.update(c.encode("utf-8") + b"\0")
        _update_series(h, table[c])
    return h.hexdigest()


def _canonical(value: Any) -> Any:
    """``value`` (parsed JSON) without :data:`EXCLUDED_KEYS`, every float as its hex bits."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in value.items() if k not in EXCLUDED_KEYS}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, float):
        return {"f8": value.hex()}
    return value


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The sha256 (hex) of a file's bytes (the inputs a report or a scorecard lists)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def json_digest(value: Any) -> str:
    """The sha256 (hex) of a JSON value: keys sorted, :data:`EXCLUDED_KEYS` left out, floats
    by their exact bits; a float and the int of the same value differ."""
    text = json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(f"{FORMAT} json\n{text}".encode()).hexdigest()


# --------------------------------------------------------------------------- the job's tables


def _tune_summary(path: str) -> dict[str, Any] | None:
    """The summary of a tuning (its .json, or the /tune/summary of its .mcap), else None."""
    if path.endswith(".json"):
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) and "front" in data else None
    from wpsim.tune.log import read_tune_log

    try:
        topics = read_tune_log(path)
    except Exception:  # not a tuning log (a sweep log has no /tune/config)
        return None
    if not topics.get("/tune/config"):
        return None
    summary = topics.get("/tune/summary") or []
    if not summary:
        raise ValueError(f"{path}: a tuning log without its summary (an unfinished tuning?)")
    return summary[0]


def _sweep_tables(path: str) -> dict[str, pl.DataFrame]:
    from wpsim import analysis, paper

    src = analysis.load([path])
    runs = src.runs
    out = {"runs": runs, "scenarios": analysis.scenario_table(runs, safety=True)}
    if src.legs is not None:
        out["turns"] = analysis.turn_table(runs, src.legs, safety=True)
    complete = runs.filter(pl.col("complete"))
    mine = complete.filter(
        pl.col("scenario").is_in(list(paper.PAPER_TABLE3))
        & pl.col("controller").is_in(list(paper.CONTROLLERS))
    )
    if mine.height:
        if paper.several_settings(complete):
            out["sensitivity"] = paper.sensitivity(complete).settings
        else:
            for model in mine["robot_model"].unique().sort().to_list():
                name = "table3" if model == "ideal" else f"table3 ({model})"
                out[name] = paper.table3(complete.filter(pl.col("robot_model") == model))
    return out


def file_tables(path: str) -> dict[str, str]:
    """Table name -> digest of one output file of the main job (module docstring: which
    tables). Raises ValueError for a file that is neither a sweep log, a tuning nor a
    comparison of optimisers."""
    from wpsim.tune.compare import is_comparison

    if path.endswith(".json"):
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        if is_comparison(data):
            return {"comparison": json_digest(data)}
    summary = _tune_summary(path)
    if summary is not None:
        point = {k: summary.get(k) for k in ("selected", "validation", "test")}
        return {"front": json_digest(summary.get("front")), "A": json_digest(point)}
    if path.endswith(".json"):
        raise ValueError(f"{path}: neither a tuning summary nor a comparison of optimisers")
    return {name: frame_digest(t) for name, t in _sweep_tables(path).items()}


def job_files(job: MainJob) -> list[str]:
    """The main job's result files, each once: the report's inputs, then in file order every
    file a step names with ``--out`` or ``--tuned``, and the summary each tuning step writes
    (``<--out>/tune-<controller>-seed<seed>.json``)."""
    from wpsim.tune.config import DEFAULT_OUT, TUNING_PRESETS
    from wpsim.tune.run import default_stem

    out = list(job.report.inputs if job.report is not None else ())

    def add(f: str) -> None:
        f = f.strip()
        twin = f[: -len(".json")] + ".mcap" if f.endswith(".json") else None
        if f.endswith((".mcap", ".json")) and f not in out and twin not in out:
            out.append(f)  # a tuning's .json beside its .mcap log is the same tuning

    for step in job.steps:
        for flag in _FILE_FLAGS:
            for f in (step.option(flag) or "").split(","):
                add(f)
        if step.subcommand == "tune" and not {"--compare", "--seeds"} & set(step.args):
            controller = step.option("--controller") or "new"
            seed = int(step.option("--seed") or 0)
            where = step.option("--out") or DEFAULT_OUT
            algorithm = step.option("--algorithm") or str(
                TUNING_PRESETS[step.option("--preset") or "default"]["algorithm"]
            )
            add(os.path.join(where, default_stem(controller, seed, algorithm) + ".json"))
    return out


def job_file(job: MainJob) -> str:
    """Where ``wpsim reproduce`` writes ``job``'s digests: ``digests.json`` beside its logs
    directory (``data/runs/digests.json`` for ``logs = "data/runs/logs"``)."""
    return os.path.join(os.path.dirname(os.path.normpath(job.logs)), "digests.json")


def job_digests(files: Sequence[str]) -> dict[str, str]:
    """``"<file>: <table>"`` -> digest for each of ``files`` that exists (see
    :func:`file_tables`), in ``files``' order."""
    out: dict[str, str] = {}
    for f in files:
        if not os.path.exists(f):
            continue
        for name, digest in file_tables(f).items():
            out[f"{f}: {name}"] = digest
    return out


# --------------------------------------------------------------------------- the file


def write(path: str, digests: Mapping[str, str], *, about: Mapping[str, str]) -> None:
    """Write a digests file: ``format``, ``about`` (what made it: versions, commit, lock file;
    shown, never compared) and ``digests`` (name -> sha256)."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    body = {"format": FORMAT, "about": dict(about), "digests": dict(digests)}
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(body, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


def read(path: str) -> tuple[dict[str, str], dict[str, str]]:
    """(digests, about) of a digests file. Raises ValueError in one line naming the file and
    what is wrong with it."""
    try:
        with open(path, encoding="utf-8") as fh:
            body = json.load(fh)
    except OSError as exc:
        raise ValueError(f"digests file {path!r}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"digests file {path!r} is not JSON ({exc})") from None
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        got = body.get("format") if isinstance(body, dict) else type(body).__name__
        raise ValueError(f"digests file {path!r}: format {got!r}, expected {FORMAT!r}")
    digests, about = body.get("digests"), body.get("about", {})
    if not isinstance(digests, dict) or not all(
        isinstance(k, str) and isinstance(v, str) and len(v) == 64 for k, v in digests.items()
    ):
        raise ValueError(f"digests file {path!r}: 'digests' must map names to sha256 hex digests")
    if not isinstance(about, dict):
        raise ValueError(f"digests file {path!r}: 'about' must be a table")
    return digests, {str(k): str(v) for k, v in about.items()}


@dataclass(frozen=True, slots=True)
class Comparison:
    """Two sets of digests side by side: names whose digests differ, and names only one has."""

    differ: tuple[str, ...]
    only_mine: tuple[str, ...]
    only_theirs: tuple[str, ...]
    same: int

    @property
    def equal(self) -> bool:
        return not (self.differ or self.only_mine or self.only_theirs)

    def lines(self, theirs: str) -> list[str]:
        """What to print: "same: …" or one line per kind of difference."""
        if self.equal:
            return [f"same: all {self.same} digests match {theirs}"]
        out = []
        if self.differ:
            out.append(f"differ from {theirs}: {', '.join(self.differ)}")
        if self.only_theirs:
            out.append(f"missing here (in {theirs} only): {', '.join(self.only_theirs)}")
        if self.only_mine:
            out.append(f"not in {theirs}: {', '.join(self.only_mine)}")
        out.append(f"{self.same} of {self.same + len(self.differ)} shared digests match")
        return out


def compare(mine: Mapping[str, str], theirs: Mapping[str, str]) -> Comparison:
    """Compare two name -> digest maps (names in ``theirs``' order, then ``mine``'s)."""
    differ = tuple(k for k in theirs if k in mine and mine[k] != theirs[k])
    return Comparison(
        differ=differ,
        only_mine=tuple(k for k in mine if k not in theirs),
        only_theirs=tuple(k for k in theirs if k not in mine),
        same=sum(1 for k in theirs if k in mine and mine[k] == theirs[k]),
    )


def check(files: Sequence[str], theirs: str, *, about: Mapping[str, str]) -> tuple[list[str], bool]:
    """Digest ``files`` (:func:`job_digests`) and compare them with the digests file
    ``theirs``: the lines to print ("same: …", or what differs and, if the ``about`` of the
    two runs differ, how) and whether all are the same. ValueError for a bad file."""
    digests, made = read(theirs)
    result = compare(job_digests(files), digests)
    lines = result.lines(theirs)
    moved = [f"{k} {made[k]} there, {v} here" for k, v in about.items() if made.get(k, v) != v]
    if moved and not result.equal:
        lines.append(f"made with: {'; '.join(moved)}")
    return lines, result.equal
