"""Sharded sweep logs: one MCAP shard per task in a directory, read back as one sweep.

A sweep whose output is a directory (``wpsim sweep … --out DIR``; anything not ending in
``.mcap``) writes, whoever runs its tasks (this process or the workers of a Dask cluster)::

    DIR/manifest.json          the sweep: name, runs, shards expected, the shards completed,
                               complete (true once every shard is), metadata (as in each shard)
    DIR/shard-000000.mcap      batch 0's runs: an ordinary wpsim sweep log (format 2: trace,
                               legs, metrics, ordered log times on its own time line from 0)
    DIR/shard-000001.mcap      …

Crash safety is that of one file, per shard: a task writes its shard under a name of its own
attempt, ``shard-<i>.mcap.<attempt>.partial`` while it writes (the :class:`~wpsim.logs.SweepLog`
rule), renamed ``shard-<i>.mcap.<attempt>`` when complete and then ``shard-<i>.mcap``
(:func:`promote`; a rename is atomic, so a final name only ever holds a complete shard, and a
task re-run after its worker died never writes into the leftover of the attempt that died).
The manifest is rewritten atomically (``manifest.json.partial``, fsync, rename) as shards
complete, at most once a second, and at the end with ``complete = true``; a finished sweep's
leftover attempts are removed.

Reading (:func:`open_shards`, reached through :func:`wpsim.logs.open_log` for a directory or a
glob such as ``'DIR/shard-*.mcap'``): the shards listed by a complete manifest, as one
:class:`ShardedLog` whose runs table is sorted by run (run ids are global across shards, and
each run is in exactly one shard), whose legs are every shard's (:meth:`ShardedLog.legs`) and
whose trace is every shard's. The runs' windows (``log_start``, ``log_end``) are put on one
time line, shard k after shard k − 1 by the rule batch k follows batch k − 1 in one file, so
the runs table is the one-file sweep's bit for bit. An unfinished sweep (killed client) is
refused unless ``recover``: then every complete shard on disk is read, and for a task without
one, its attempt with the most data, recovered up to its last complete chunk; no partial shard
counts as complete.

On a cluster, DIR must be a path that every worker reaches at the same name: a shared
filesystem (NFS, Lustre, GPFS, CephFS, a Kubernetes ReadWriteMany volume) mounted alike on the
client and the workers. A worker checks that it sees this sweep's manifest before it writes
(:func:`check_directory`), so a directory local to the client fails the first task in one line
instead of scattering shards over the workers' disks.
"""

from __future__ import annotations

import glob as _glob
import hashlib
import json
import os
import re
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import polars as pl

from wpsim.logs.mcapio import LogError
from wpsim.logs.reader import RUNS_SCHEMA, TRACE_SCHEMA, Legs, Log, OpenedLog, open_file
from wpsim.logs.writer import NS, PARTIAL_SUFFIX

__all__ = [
    "FORMAT",
    "MANIFEST",
    "ManifestWriter",
    "ShardedLog",
    "attempt_path",
    "check_directory",
    "is_shard_output",
    "is_sharded",
    "open_shards",
    "promote",
    "shard_files",
    "shard_name",
]

#: Name of the manifest in a shard directory.
MANIFEST = "manifest.json"
#: The manifest's ``format``.
FORMAT = "wpsim-sweep-shards"
VERSION = 1
#: Seconds between rewrites of the manifest while shards complete.
MANIFEST_EVERY = 1.0
_FINAL = re.compile(r"^shard-(\d{6,})\.mcap$")
_ATTEMPT = re.compile(r"^shard-(\d{6,})\.mcap\.([0-9a-f]{12})(\.partial)?$")


def shard_name(index: int) -> str:
    """The file name of shard ``index`` (``shard-000042.mcap``)."""
    return f"shard-{index:06d}.mcap"


def is_shard_output(out: str | os.PathLike[str]) -> bool:
    """A sweep's ``out`` is a shard directory unless it names one ``.mcap`` file."""
    return not os.fspath(out).endswith(".mcap")


def is_sharded(path: str | os.PathLike[str]) -> bool:
    """``path`` is read as a sharded sweep: a directory, or a glob pattern (``*?[``) that is not
    itself an existing file's name."""
    path = os.fspath(path)
    return os.path.isdir(path) or (not os.path.exists(path) and _glob.has_magic(path))


# --------------------------------------------------------------------------- writing


def attempt_path(directory: str, index: int) -> str:
    """Where one attempt at shard ``index`` writes (``shard-<i>.mcap.<attempt>``; the
    :class:`~wpsim.logs.SweepLog` writes it as ``….partial`` first)."""
    return os.path.join(directory, f"{shard_name(index)}.{uuid.uuid4().hex[:12]}")


def promote(written: str, directory: str, index: int) -> str:
    """Rename a complete attempt to shard ``index``'s final name (atomic: a reader sees the
    old file, none, or this one); its path."""
    final = os.path.join(directory, shard_name(index))
    os.replace(written, final)
    return final


def _read_json(path: str) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: not a readable shard manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise LogError(f"{path}: not a wpsim shard manifest (format is not {FORMAT!r})")
    return data


def _write_json(path: str, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` atomically: ``path.partial``, fsync, rename, fsync the
    directory."""
    tmp = path + PARTIAL_SUFFIX
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1, sort_keys=True)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    try:
        fd = os.open(os.path.dirname(path) or ".", os.O_RDONLY)
    except OSError:  # pragma: no cover - a filesystem without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _ours(name: str) -> bool:
    return bool(
        name in (MANIFEST, MANIFEST + PARTIAL_SUFFIX) or _FINAL.match(name) or _ATTEMPT.match(name)
    )


def check_directory(directory: str, token: str) -> None:
    """Raise ValueError unless ``directory`` holds the manifest of the sweep ``token`` (run by
    a task before it writes: on a cluster, the directory must be shared by every worker)."""
    import socket

    manifest = os.path.join(directory, MANIFEST)
    try:
        found = _read_json(manifest).get("token")
    except LogError:
        found = None
    if found != token:
        raise ValueError(
            f"the shard directory {directory} is not this sweep's on {socket.gethostname()} "
            f"(no manifest of it there): on a cluster, --out must be a directory on a "
            "filesystem that every worker mounts at the same path"
        )


@dataclass
class ManifestWriter:
    """The manifest of a sweep being written (see the module docstring).

    Use :meth:`start`, then :meth:`add` as each shard completes and :meth:`finish` at the
    end. ``token`` identifies the sweep (workers check it, :func:`check_directory`).
    """

    directory: str
    data: dict[str, Any]
    token: str
    _written: float = 0.0
    _shards: dict[int, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def start(
        cls,
        directory: str,
        *,
        name: str,
        shards: int,
        runs: int,
        metadata: dict[str, str],
        overwrite: bool = False,
    ) -> ManifestWriter:
        """Prepare ``directory`` for a new sweep and write its first manifest.

        A new or empty directory is used as is; one holding a finished sweep is cleared of it
        (the new sweep replaces it, as a new ``.mcap`` file replaces an old one); one holding
        an unfinished sweep is cleared only with ``overwrite`` (it may be the only copy of the
        runs that did complete). Files wpsim did not write are never removed.

        Raises:
            FileExistsError: an unfinished sweep is there and ``overwrite`` is False.
            ValueError: ``directory`` is a file, or holds files that are not a wpsim sweep's.
        """
        directory = os.path.abspath(directory)
        if os.path.exists(directory) and not os.path.isdir(directory):
            raise ValueError(f"out: {directory} is a file; a shard directory was expected")
        os.makedirs(directory, exist_ok=True)
        names = sorted(os.listdir(directory))
        foreign = [n for n in names if not _ours(n)]
        if foreign:
            raise ValueError(
                f"out: {directory} holds files that are not a wpsim sweep's shards "
                f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); give a new or "
                "empty directory"
            )
        if names:
            finished = False
            if MANIFEST in names:
                try:
                    finished = bool(_read_json(os.path.join(directory, MANIFEST)).get("complete"))
                except LogError:
                    finished = False
            if not finished and not overwrite:
                raise FileExistsError(
                    f"{directory} holds an unfinished sweep (interrupted?); read it with "
                    "'wpsim aggregate --recover', or remove it, or pass --force to overwrite it"
                )
            for n in names:
                os.remove(os.path.join(directory, n))
        token = uuid.uuid4().hex
        data = {
            "format": FORMAT,
            "version": VERSION,
            "token": token,
            "name": name,
            "runs": int(runs),
            "shards_expected": int(shards),
            "complete": False,
            "shards": [],
            "metadata": dict(metadata),
        }
        writer = cls(directory, data, token)
        writer._write()
        return writer

    def add(self, index: int, file: str, runs: int, size: int) -> None:
        """Shard ``index`` (``file`` in the directory, ``runs`` runs, ``size`` bytes) is
        complete; the manifest is rewritten at most every :data:`MANIFEST_EVERY` s."""
        self._shards[int(index)] = {
            "index": int(index),
            "file": file,
            "runs": int(runs),
            "bytes": int(size),
        }
        if time.monotonic() - self._written >= MANIFEST_EVERY:
            self._write()

    def finish(self) -> str:
        """Every shard is complete: the final manifest (``complete = true``), and leftover
        attempts of tasks whose worker died removed. Returns the manifest's path.

        Raises:
            LogError: a shard expected is missing (a bug: the engine returned without it).
        """
        expected = self.data["shards_expected"]
        missing = sorted(set(range(expected)) - set(self._shards))
        if missing:
            raise LogError(f"{self.directory}: shard {missing[0]} of {expected} was not written")
        self.data["complete"] = True
        path = self._write()
        for name in os.listdir(self.directory):
            if _ATTEMPT.match(name):
                os.remove(os.path.join(self.directory, name))
        return path

    def _write(self) -> str:
        self.data["shards"] = [self._shards[i] for i in sorted(self._shards)]
        path = os.path.join(self.directory, MANIFEST)
        _write_json(path, self.data)
        self._written = time.monotonic()
        return path


# --------------------------------------------------------------------------- reading


def _recovered_files(directory: str, names: Sequence[str]) -> list[str]:
    """Every complete shard on disk, and for each task without one its attempt with the most
    data (a complete attempt before a ``.partial`` one)."""
    finals: dict[int, str] = {}
    attempts: dict[int, list[tuple[bool, int, str]]] = {}
    for n in names:
        path = os.path.join(directory, n)
        m = _FINAL.match(n)
        if m:
            finals[int(m.group(1))] = path
            continue
        m = _ATTEMPT.match(n)
        if m:
            complete = m.group(3) is None
            attempts.setdefault(int(m.group(1)), []).append((complete, os.path.getsize(path), path))
    files = dict(finals)
    for index, found in attempts.items():
        if index not in files:
            files[index] = max(found)[2]
    return [files[i] for i in sorted(files)]


def shard_files(
    path: str | os.PathLike[str], *, recover: bool = False
) -> tuple[list[str], str | None]:
    """The shard files of the sharded sweep ``path`` (directory or glob), in shard order, and
    for an unfinished one the problem (None when complete).

    Raises:
        LogError: no manifest (a directory) or no match (a glob); an unfinished sweep without
            ``recover``; a shard the manifest lists that is not there.
    """
    path = os.fspath(path)
    if not os.path.isdir(path):
        files = sorted(_glob.glob(path))
        if not files:
            raise LogError(f"{path}: no file matches this pattern")
        return files, None
    names = sorted(os.listdir(path))
    manifest_path = os.path.join(path, MANIFEST)
    if MANIFEST not in names:
        if not recover or not any(_FINAL.match(n) or _ATTEMPT.match(n) for n in names):
            raise LogError(
                f"{path} is a directory but not a wpsim shard directory (no {MANIFEST}); "
                "give an .mcap log or the directory of a sharded sweep"
            )
        files = _recovered_files(path, names)
        return files, f"no {MANIFEST} (the sweep's client was killed before writing it)"
    data = _read_json(manifest_path)
    listed = [os.path.join(path, s["file"]) for s in data.get("shards", [])]
    expected = int(data.get("shards_expected", len(listed)))
    if data.get("complete"):
        for f in listed:
            if not os.path.isfile(f):
                raise LogError(f"{path}: shard {os.path.basename(f)} of the manifest is missing")
        return listed, None
    problem = f"unfinished sweep: {len(listed)} of {expected} shards listed complete"
    if not recover:
        raise LogError(
            f"{path}: {problem} (killed or still running?); read what it holds with "
            "--recover (wpsim aggregate --recover, open_log(..., recover=True))"
        )
    return _recovered_files(path, names), problem


@dataclass(eq=False)
class ShardedLog(OpenedLog):
    """A sharded sweep opened as one log (:func:`open_shards`); the same attributes as
    :class:`wpsim.logs.Log`.

    Attributes:
        path: the shard directory or glob.
        complete: every shard was written (a complete manifest, or every file of a glob
            complete).
        problem: for an unfinished sweep, what is missing.
        metadata: the sweep's ``wpsim`` metadata (the manifest's; the first shard's for a glob).
        runs: the runs table of every shard, sorted by run (run ids are global).
        shards: the shards, each a :class:`wpsim.logs.Log`, in shard order.
    """

    shards: list[Log]
    _legs: Legs | None = field(default=None, repr=False)

    def describe(self) -> str:
        """One line: the sweep and how many complete runs it holds (and why, if recovered)."""
        k = len(self.shards)
        if self.complete:
            return f"{self.path}: {self.n_complete} runs in {k} shard(s)"
        return (
            f"{self.path}: recovered {self.n_complete} complete runs of {self.n_runs} started "
            f"from {k} shard(s) ({self.problem})"
        )

    @property
    def trace_mode(self) -> str:
        """How the trace was logged: ``full``, ``every:K`` or ``none`` (the sweep's, as every
        shard's)."""
        if "trace" in self.metadata:
            return self.metadata["trace"]
        return self.shards[0].trace_mode if self.shards else "full"

    @property
    def trace_schema(self) -> dict[str, pl.DataType]:
        """The trace table's columns: the union of the shards' (:attr:`wpsim.logs.Log.
        trace_schema`), in first-seen order."""
        schema: dict[str, pl.DataType] = dict(TRACE_SCHEMA)
        for s in self.shards:
            for name, dtype in s.trace_schema.items():
                schema.setdefault(name, dtype)
        return schema

    def legs(self) -> Legs:
        """The per-leg statistics of every shard as one :class:`wpsim.logs.Legs` (rows sorted
        by run, then leg; each shard's histograms follow the previous shard's), read once."""
        if self._legs is None:
            merged = Legs.concat([(i, s.legs()) for i, s in enumerate(self.shards)])
            table = merged.table.drop("source", strict=False).sort(
                "run", "leg", maintain_order=True
            )
            names = sorted({k for s in self.shards for k in s.legs().extra})
            extra = {k: table[k].to_numpy() for k in names if k in table.columns}
            self._legs = Legs(table, merged.hist_bin, merged.hist_count, merged.hist_bits, extra)
        return self._legs

    def trace(self) -> pl.LazyFrame:
        """The trace table of every shard (shard order, then each shard's logged order; see
        :meth:`wpsim.logs.Log.trace`), lazily; empty for a sweep logged with trace ``none``."""
        schema = self.trace_schema
        if not self.shards:
            return pl.LazyFrame(schema=schema)
        parts = []
        for s in self.shards:
            lf = s.trace()
            missing = [c for c in schema if c not in s.trace_schema]
            if missing:  # a shard whose robot models log fewer columns: nulls there
                lf = lf.with_columns(pl.lit(None, dtype=schema[c]).alias(c) for c in missing)
            parts.append(lf.select(list(schema)))
        return pl.concat(parts, how="vertical")

    def __iter__(self) -> Iterator[Log]:
        return iter(self.shards)


def _last_time(log: Log) -> int:
    """The latest log time in a shard, ns (its chunks' message end times)."""
    return max((int(c.end) for c in log._mcap.chunks), default=0)


def _origins(logs: Sequence[Log]) -> list[int]:
    """Where each shard starts on the sweep's time line, ns: shard 0 at 0, shard k at the next
    whole second after shard k − 1's last message, the rule by which batch k follows batch
    k − 1 in one file (:mod:`wpsim.logs.writer`), so that a sweep's runs table is the same bit
    for bit, ``log_start``/``log_end`` included, as one file or as shards."""
    out, origin = [], 0
    for i in range(len(logs)):
        if i:
            origin = ((origin + _last_time(logs[i - 1])) // NS + 1) * NS
        out.append(origin)
    return out


def _shifted(origin: int) -> list[pl.Expr]:
    return [(pl.col(c) + origin).alias(c) for c in ("log_start", "log_end")]


def open_shards(path: str | os.PathLike[str], *, recover: bool = False) -> ShardedLog:
    """Open the sharded sweep ``path`` (a shard directory, or a glob of shard files) as one log.

    Raises:
        LogError: not a shard directory, no match, an unfinished sweep without ``recover``, a
            bad shard (naming it), or a run in two shards.
    """
    path = os.fspath(path)
    files, problem = shard_files(path, recover=recover)
    logs = []
    skipped = []
    for f in files:
        try:
            logs.append(open_file(f, recover=recover))
        except LogError:
            # an attempt killed before it wrote a readable chunk holds no run: left out
            if not (recover and _ATTEMPT.match(os.path.basename(f))):
                raise
            skipped.append(os.path.basename(f))
    if skipped:
        note = f"{len(skipped)} attempt(s) with nothing readable left out: {', '.join(skipped[:3])}"
        problem = f"{problem}; {note}" if problem else note
    complete = problem is None and all(s.complete for s in logs)
    if problem is None and not complete:
        bad = [os.path.basename(s.path) for s in logs if not s.complete]
        problem = f"{len(bad)} shard(s) unfinished: {', '.join(bad[:3])}"
    if logs:
        origins = _origins(logs)
        runs = pl.concat(
            [s.runs.with_columns(_shifted(o)) for s, o in zip(logs, origins, strict=True)],
            how="vertical",
        ).sort("run")
    else:
        runs = pl.DataFrame(schema=RUNS_SCHEMA)
    twice = runs.filter(pl.col("run").is_duplicated())
    if twice.height:
        run = int(twice["run"][0])
        where = [os.path.basename(s.path) for s in logs if (s.runs["run"] == run).any()]
        raise LogError(f"{path}: run {run} is in two shards ({', '.join(where[:2])})")
    metadata: dict[str, str] = {}
    if os.path.isdir(path) and os.path.exists(os.path.join(path, MANIFEST)):
        metadata = dict(_read_json(os.path.join(path, MANIFEST)).get("metadata") or {})
    elif logs:
        metadata = {k: v for k, v in logs[0].metadata.items() if k != "shard"}
    return ShardedLog(path, complete, problem, metadata, runs, logs)


def total_bytes(path: str | os.PathLike[str]) -> int:
    """Bytes of the shard files of a complete sharded sweep (and its manifest)."""
    files, _ = shard_files(path, recover=True)
    size = sum(os.path.getsize(f) for f in files)
    manifest = os.path.join(os.fspath(path), MANIFEST)
    return size + (os.path.getsize(manifest) if os.path.isfile(manifest) else 0)


def sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of the shard files' bytes, in shard order (the manifest, which holds a random
    token, left out)."""
    h = hashlib.sha256()
    files, _ = shard_files(path, recover=True)
    for f in files:
        with open(f, "rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()
