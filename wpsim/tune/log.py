"""The tuning log: every evaluation, the Pareto front and point "A" of a tuning run, in MCAP.

One MCAP file per tuning run, written with the ``mcap`` package (chunked, zstd, with a summary
section and message indexes), JSON messages on channels with ``jsonschema`` schemas:

==================  ===========================================  ================================
topic               one message per                              log_time (integer)
==================  ===========================================  ================================
``/tune/config``    run: controller, gain names and bounds,      0
                    paths, settings, optimiser parameters
``/tune/evaluation`` evaluation, in evaluation order: index,     evaluation index (0 … E−1)
                    swarm iteration, gains, objectives (eq. 12
                    mm, eq. 13 mm/s; null when infeasible),
                    spread, arrived fraction, diverged, steps
``/tune/front``     point of the final front, sorted by eq. 12:  E (the number of evaluations)
                    rank, gains, objectives, ``selected``
``/tune/summary``   run: the JSON summary (point A, test-set      E
                    objectives, timings, counts)
==================  ===========================================  ================================

Log times are evaluation indices, never the wall clock (publish_time = log_time). The file is
written to ``<name>.partial`` beside the target and renamed when complete, so a file with the final
name is always a whole log. :func:`read_tune_log` reads one back into plain Python lists.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PARTIAL_SUFFIX", "SCHEMAS", "TOPICS", "read_tune_log", "write_tune_log"]

#: Suffix of a log while it is being written (as for the sweep logs of :mod:`wpsim.logs`).
PARTIAL_SUFFIX = ".partial"

_NUM = {"type": ["number", "null"]}
_NUMS = {"type": "array", "items": _NUM}

#: jsonschema of each topic's messages.
SCHEMAS: dict[str, dict[str, Any]] = {
    "/tune/config": {
        "title": "wpsim.tune.Config",
        "type": "object",
        "properties": {
            "controller": {"type": "string"},
            "gain_names": {"type": "array", "items": {"type": "string"}},
            "bounds": {"type": "array", "items": _NUMS},
            "objectives": {"type": "array", "items": {"type": "string"}},
            "units": {"type": "object"},
        },
        "required": ["controller", "gain_names", "bounds", "objectives"],
    },
    "/tune/evaluation": {
        "title": "wpsim.tune.Evaluation",
        "type": "object",
        "properties": {
            "index": {"type": "integer"},
            "iteration": {"type": "integer"},
            "gains": _NUMS,
            "objectives": _NUMS,
            "spread": _NUMS,
            "finite": {"type": "boolean"},
            "arrived_fraction": {"type": "number"},
            "diverged": {"type": "boolean"},
            "max_steps": {"type": "integer"},
        },
        "required": ["index", "iteration", "gains", "objectives", "finite"],
    },
    "/tune/front": {
        "title": "wpsim.tune.FrontPoint",
        "type": "object",
        "properties": {
            "rank": {"type": "integer"},
            "gains": _NUMS,
            "objectives": _NUMS,
            "selected": {"type": "boolean"},
        },
        "required": ["rank", "gains", "objectives", "selected"],
    },
    "/tune/summary": {"title": "wpsim.tune.Summary", "type": "object"},
}
#: The topics, in the order they are registered.
TOPICS: tuple[str, ...] = tuple(SCHEMAS)


def _clean(value: Any) -> Any:
    """JSON-ready copy: numpy scalars and arrays to Python, NaN/inf to None."""
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def _nan_to_none(rows: list[list[float]]) -> list[list[float | None]]:
    return [[v if math.isfinite(v) else None for v in row] for row in rows]


def write_tune_log(
    path: str | os.PathLike[str],
    *,
    config: Mapping[str, Any],
    history_X: np.ndarray,
    history_F: np.ndarray,
    iteration: np.ndarray,
    spread: np.ndarray,
    arrived_fraction: np.ndarray,
    diverged: np.ndarray,
    max_steps: np.ndarray,
    front_X: np.ndarray,
    front_F: np.ndarray,
    selected: int,
    summary: Mapping[str, Any],
) -> Path:
    """Write a tuning run's log to ``path`` (an ``.mcap`` file; parent directories created).

    Args:
        config: the run's configuration (``/tune/config``); JSON-able after NaN → null.
        history_X: ``(E, K)`` gains of every evaluation, in evaluation order.
        history_F: ``(E, 2)`` their objectives (eq. 12 mm, eq. 13 mm/s), NaN when infeasible.
        iteration: ``(E,)`` swarm iteration (batch) of each evaluation.
        spread: ``(E, 2)`` standard deviation over each evaluation's runs.
        arrived_fraction: ``(E,)`` share of each evaluation's runs that arrived.
        diverged: ``(E,)`` bool, a run of the evaluation had a non-finite command.
        max_steps: ``(E,)`` longest run of each evaluation, steps.
        front_X, front_F: ``(A, K)`` and ``(A, 2)``, the final front.
        selected: row of point "A" in the front.
        summary: the run's JSON summary (``/tune/summary``).

    Returns:
        The path written.
    """
    from mcap.writer import CompressionType, Writer

    target = Path(path)
    e = int(np.shape(history_X)[0])
    _check_rows(
        e,
        history_F=history_F,
        iteration=iteration,
        spread=spread,
        arrived_fraction=arrived_fraction,
        diverged=diverged,
        max_steps=max_steps,
    )
    if not 0 <= selected < np.shape(front_X)[0]:
        raise ValueError(
            f"selected must index the {np.shape(front_X)[0]} front rows, got {selected}"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + PARTIAL_SUFFIX)
    with open(part, "wb") as fh:
        # the data section's CRC too (DataEnd), as every wpsim log has it: doctor checks it
        writer = Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="", library="wpsim.tune.log")
        channels = {}
        for topic, schema in SCHEMAS.items():
            sid = writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            channels[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )

        def put(topic: str, t: int, seq: int, message: Mapping[str, Any]) -> None:
            data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
            writer.add_message(channels[topic], log_time=t, publish_time=t, data=data, sequence=seq)

        put("/tune/config", 0, 0, _clean(config))
        evaluations = _evaluation_messages(
            history_X, history_F, iteration, spread, arrived_fraction, diverged, max_steps
        )
        for i, message in enumerate(evaluations):
            put("/tune/evaluation", i, i, message)
        for rank, message in enumerate(_front_messages(front_X, front_F, selected)):
            put("/tune/front", e, rank, message)
        put("/tune/summary", e, 0, _clean(summary))
        writer.finish()
    os.replace(part, target)
    return target


def _check_rows(e: int, **arrays: np.ndarray) -> None:
    """ValueError unless every per-evaluation array has ``e`` rows (those of history_X)."""
    bad = {k: np.shape(v)[0] for k, v in arrays.items() if np.shape(v)[0] != e}
    if bad:
        raise ValueError(
            f"every per-evaluation array must have {e} rows like history_X; got "
            + ", ".join(f"{k} {v}" for k, v in bad.items())
        )


def _evaluation_messages(
    history_X: np.ndarray,
    history_F: np.ndarray,
    iteration: np.ndarray,
    spread: np.ndarray,
    arrived_fraction: np.ndarray,
    diverged: np.ndarray,
    max_steps: np.ndarray,
) -> list[dict[str, Any]]:
    """The ``/tune/evaluation`` messages, one per row (arguments as :func:`write_tune_log`'s)."""
    gains = np.asarray(history_X, dtype=np.float64).tolist()
    objectives = _nan_to_none(np.asarray(history_F, dtype=np.float64).tolist())
    spreads = _nan_to_none(np.asarray(spread, dtype=np.float64).tolist())
    finite = np.isfinite(np.asarray(history_F)).all(axis=1).tolist()
    it = np.asarray(iteration).tolist()
    arr = np.asarray(arrived_fraction, dtype=np.float64).tolist()
    div = np.asarray(diverged, dtype=bool).tolist()
    steps = np.asarray(max_steps).tolist()
    return [
        {
            "index": i,
            "iteration": it[i],
            "gains": gains[i],
            "objectives": objectives[i],
            "spread": spreads[i],
            "finite": finite[i],
            "arrived_fraction": arr[i],
            "diverged": div[i],
            "max_steps": steps[i],
        }
        for i in range(len(gains))
    ]


def _front_messages(
    front_X: np.ndarray, front_F: np.ndarray, selected: int
) -> list[dict[str, Any]]:
    """The ``/tune/front`` messages, one per front row (``rank``), point A ``selected``."""
    fX = np.asarray(front_X, dtype=np.float64).tolist()
    fF = _nan_to_none(np.asarray(front_F, dtype=np.float64).tolist())
    return [
        {"rank": rank, "gains": g, "objectives": f, "selected": rank == selected}
        for rank, (g, f) in enumerate(zip(fX, fF, strict=True))
    ]


def read_tune_log(path: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """Every message of a tuning log, decoded: topic -> list of messages in log order."""
    from mcap.reader import make_reader

    out: dict[str, list[dict[str, Any]]] = {topic: [] for topic in TOPICS}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out
