"""Hostile log files (issue 16): truncated, bit-flipped, with record lengths that lie (too long,
too short, huge), duplicated or reordered records, valid MCAP files with foreign channels, and
valid files whose messages are damaged inside their (recompressed) chunks. Every case must end
in a one-line :class:`~wpsim.logs.LogError` (exit status 2 at the CLI) or in tables read: never
another exception, a hang, or memory that grows with a lying length field.

The cases are seeded (``numpy.random.default_rng``): a few hundred in the test suite
(``WPSIM_FUZZ_CASES``, default 300), 10^4 or more in ``nox -s fuzz``, which also writes the count
of each mutation and outcome to ``WPSIM_FUZZ_REPORT`` (JSON).
"""

from __future__ import annotations

import collections
import json
import os
import resource
import signal
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from wpsim import analysis
from wpsim.cli import main
from wpsim.logs import LogError, open_log
from wpsim.logs.mcapio import MAGIC
from wpsim.sweep import SweepConfig, run_sweep

CASES = int(os.environ.get("WPSIM_FUZZ_CASES", "300"))
SEED = int(os.environ.get("WPSIM_FUZZ_SEED", "20261217"))
#: A case that takes longer than this is a hang, s.
TIMEOUT = 30
#: The peak memory the whole run may add to what it started with, bytes.
MEMORY_SLACK = 1 << 30


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Small wpsim logs to damage: a full trace, trace none, a decimated trace."""
    tmp = tmp_path_factory.mktemp("fuzz")
    out = {}
    for name, trace in (("full", "full"), ("none", "none"), ("every", "every:3")):
        cfg = SweepConfig(
            name=name,
            scenarios=("turn-135", "random"),
            seeds=(1,),
            controllers=("new", "stanley"),
            t_max=3.0,
            batch_size=2,
            trace=trace,
        )
        out[name] = Path(run_sweep(cfg, tmp / f"{name}.mcap").path).read_bytes()
    return out


# --------------------------------------------------------------------------- the structure


def _records(data: bytes) -> list[tuple[int, int]]:
    """(offset, total length) of the top-level records after the magic, as far as they parse."""
    out = []
    pos = len(MAGIC)
    while pos + 9 <= len(data):
        _op, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        out.append((pos, 9 + length))
        pos = end
    return out


def _messages(data: bytes) -> tuple[list, list, list, list]:
    """(schemas, channels, metadata, messages) of a valid file, with the official reader."""
    import io

    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    msgs = [
        (ch.id, m.log_time, bytes(m.data))
        for _s, ch, m in reader.iter_messages(log_time_order=False)
    ]
    meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
    return (
        list(summary.schemas.values()),  # type: ignore[union-attr]
        list(summary.channels.values()),  # type: ignore[union-attr]
        meta,
        msgs,
    )


def _rewrite(path: Path, schemas: list, channels: list, meta: list, msgs: list) -> None:
    """A structurally valid file (wpsim's writer: CRCs, indexes) holding these records."""
    from wpsim.logs.mcapio import McapWriter

    with McapWriter(path, chunk_size=1 << 14) as w:
        for name, values in meta:
            w.add_metadata(name, values)
        ids = {}
        for s in sorted(schemas, key=lambda s: s.id):
            ids[s.id] = w.register_schema(s.name, s.encoding, s.data)
        cids = {}
        for c in sorted(channels, key=lambda c: c.id):
            cids[c.id] = w.register_channel(
                c.topic, c.message_encoding, ids.get(c.schema_id, 0), dict(c.metadata)
            )
        last = 0
        for cid, t, payload in msgs:
            last = max(last, t)
            w.add_message(cids[cid], last, [payload])


# --------------------------------------------------------------------------- mutations


def _truncate(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    return data[: int(rng.integers(0, len(data)))]


def _flip(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 17))):
        i = int(rng.integers(0, len(out)))
        out[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(out)


_LIES = (0, 1, 8, 2**31, 2**40, 2**63 - 1, 2**64 - 1)


def _lying_length(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    """A record length (or a chunk's own sizes, or a length inside a record) that lies."""
    recs = _records(data)
    pos, length = recs[int(rng.integers(0, len(recs)))]
    out = bytearray(data)
    kind = int(rng.integers(0, 4))
    if kind == 0:  # the record's length: huge, too long, too short
        lie = (
            int(rng.choice(_LIES))
            if rng.random() < 0.5
            else length - 9 + int(rng.integers(-64, 65))
        )
        struct.pack_into("<Q", out, pos + 1, lie % 2**64)
    elif kind == 1 and data[pos] == 0x06 and length > 9 + 40:  # a chunk: sizes inside it
        field = int(rng.choice([9 + 16, 9 + 36 + 4]))  # uncompressed size / compression length
        if field == 9 + 16:
            struct.pack_into("<Q", out, pos + field, int(rng.choice(_LIES)) % 2**64)
        else:
            struct.pack_into("<I", out, pos + 9 + 28, int(rng.choice(_LIES)) % 2**32)
    else:  # any 4 or 8 bytes inside the record (string and map lengths, offsets, counts)
        at = pos + 9 + int(rng.integers(0, max(1, length - 9 - 8)))
        width = 8 if rng.random() < 0.5 else 4
        struct.pack_into(
            "<Q" if width == 8 else "<I", out, at, int(rng.choice(_LIES)) % 2 ** (8 * width)
        )
    return bytes(out)


def _duplicate(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    recs = _records(data)
    pos, length = recs[int(rng.integers(1, len(recs)))]
    at, _ = recs[int(rng.integers(1, len(recs)))]
    return data[:at] + data[pos : pos + length] + data[at:]


def _reorder(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    recs = _records(data)
    i, j = sorted(rng.choice(np.arange(1, len(recs)), 2, replace=False).tolist())
    (a, la), (b, lb) = recs[i], recs[j]
    return data[:a] + data[b : b + lb] + data[a + la : b] + data[a : a + la] + data[b + lb :]


def _foreign(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    """A valid MCAP file with foreign channels: alone, or added to a wpsim log, or one that
    claims wpsim's schema names with other data."""
    from mcap.records import Channel, Schema

    schemas, channels, meta, msgs = _messages(data)
    kind = int(rng.integers(0, 3))
    sid = max(s.id for s in schemas) + 1
    cid = max(c.id for c in channels) + 1
    if kind == 0:
        schemas, channels, msgs = [], [], []
    name = rng.choice(["acme.Telemetry", "wpsim.TraceBlock", "foxglove.PosesInFrame", ""])
    encoding = rng.choice(["jsonschema", "protobuf", "ros2msg", ""])
    schemas.append(Schema(id=sid, name=str(name), encoding=str(encoding), data=rng.bytes(20)))
    topic = str(rng.choice(["/acme", "/wpsim/trace", "/wpsim/run", "/wpsim/legs"]))
    channels.append(
        Channel(id=cid, schema_id=sid, topic=topic, message_encoding="json", metadata={})
    )
    msgs.append((cid, msgs[-1][1] if msgs else 0, rng.bytes(16)))
    path = tmp / "foreign.mcap"
    _rewrite(path, schemas, channels, meta, msgs)
    return path.read_bytes()


def _damaged_messages(data: bytes, rng: np.random.Generator, tmp: Path) -> bytes:
    """A structurally valid file (good CRCs, indexes, compression) whose wpsim messages are
    damaged: bytes flipped, cut, extended, lengths inside them that lie, messages duplicated or
    dropped, metadata changed; so the decoders of the messages themselves are reached."""
    schemas, channels, meta, msgs = _messages(data)
    msgs = list(msgs)
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(0, len(msgs)))
        cid, t, payload = msgs[i]
        p = bytearray(payload)
        kind = int(rng.integers(0, 7))
        if kind == 0 and p:
            for _ in range(int(rng.integers(1, 9))):
                j = int(rng.integers(0, len(p)))
                p[j] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:
            p = p[: int(rng.integers(0, len(p) + 1))]
        elif kind == 2:
            p += rng.bytes(int(rng.integers(1, 64)))
        elif kind == 3 and len(p) > 8:  # a varint length that lies
            j = int(rng.integers(0, len(p) - 8))
            p[j : j + 5] = bytes([0xFF, 0xFF, 0xFF, 0xFF, 0x0F])
        elif kind == 4:
            msgs.insert(i, (cid, t, bytes(p)))
        elif kind == 5 and len(msgs) > 1:
            del msgs[i]
            continue
        else:
            version = str(rng.choice(["1", "2", "3", "x"]))
            meta = [(n, {**v, "log_format": version}) for n, v in meta]
        msgs[i] = (cid, t, bytes(p))
    path = tmp / "damaged.mcap"
    _rewrite(path, schemas, channels, meta, msgs)
    return path.read_bytes()


MUTATIONS = {
    "truncate": _truncate,
    "flip": _flip,
    "lying_length": _lying_length,
    "duplicate": _duplicate,
    "reorder": _reorder,
    "foreign": _foreign,
    "damaged_messages": _damaged_messages,
}


# --------------------------------------------------------------------------- the oracle


class _Hang(Exception):
    pass


def _alarm(_signum: int, _frame: object) -> None:
    raise _Hang


def _read_everything(path: Path, recover: bool) -> None:
    """What a user does with a log: runs, legs, the per-turn and scenario tables, the whole trace
    and a projection of derived columns."""
    log = open_log(path, recover=recover)
    legs = log.legs()
    analysis.turn_table(log.runs, legs)
    analysis.scenario_table(log.runs)
    log.trace().collect()
    log.trace().select("run", "x_e", "cross_track", "theta_e").collect()


def _run_case(path: Path, recover: bool) -> str:
    """The outcome of reading a damaged file: "read", "LogError", or "FAIL <what>"."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT)
    try:
        _read_everything(path, recover)
    except LogError as exc:
        text = str(exc)
        if "\n" in text or str(path) not in text:
            return f"FAIL LogError not one line naming the file: {text[:300]!r}"
        return "LogError"
    except _Hang:
        return "FAIL hang"
    except Exception as exc:  # the failures being looked for
        return f"FAIL {type(exc).__name__}: {str(exc)[:300]}"
    finally:
        signal.alarm(0)
    return "read"


def test_hostile_files(bases: dict[str, bytes], tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(SEED)
    names = list(MUTATIONS)
    outcomes: collections.Counter[tuple[str, str]] = collections.Counter()
    failures: list[str] = []
    start_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    slowest = 0.0
    for case in range(CASES):
        kind = names[case % len(names)]
        base = list(bases)[int(rng.integers(0, len(bases)))]
        data = MUTATIONS[kind](bases[base], rng, tmp_path)
        path = tmp_path / f"case{case % 7}.mcap"
        path.write_bytes(data)
        recover = bool(rng.random() < 0.5)
        t = time.perf_counter()
        outcome = _run_case(path, recover)
        slowest = max(slowest, time.perf_counter() - t)
        outcomes[(kind, outcome.split(":")[0] if outcome.startswith("FAIL") else outcome)] += 1
        if outcome.startswith("FAIL"):
            failures.append(f"case {case} ({kind} of {base}, recover={recover}): {outcome}")
            (tmp_path / f"failure{len(failures)}.mcap").write_bytes(data)
        if case % 50 == 0:  # the command line: exit status 2 and one line, or 0
            capsys.readouterr()
            status = main(["aggregate", str(path), "--out", str(tmp_path / "agg")])
            err = capsys.readouterr().err
            if status not in (0, 2) or (status == 2 and err.count("\n") != 1):
                failures.append(f"case {case}: wpsim aggregate exited {status}: {err[:300]!r}")
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - start_rss
    summary = {
        "cases": CASES,
        "seed": SEED,
        "seconds": round(time.perf_counter() - t0, 1),
        "slowest_case_seconds": round(slowest, 2),
        "peak_memory_growth_bytes": int(grown),
        "outcomes": {f"{k} -> {o}": n for (k, o), n in sorted(outcomes.items())},
        "failures": failures[:50],
    }
    report = os.environ.get("WPSIM_FUZZ_REPORT")
    if report:
        Path(report).write_text(json.dumps(summary, indent=2))
    assert not failures, "\n".join(failures[:20])
    assert grown < MEMORY_SLACK, f"peak memory grew by {grown / 1e6:.0f} MB"
    assert sum(n for (_k, o), n in outcomes.items() if o == "LogError") > 0
