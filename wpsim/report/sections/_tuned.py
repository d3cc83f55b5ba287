"""Which optimiser made the tuned gains of a sweep: the ``algorithm`` and ``n_particles`` of the
tuning summaries (JSON) that the sweep's configuration names (``tuned``), as text."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from wpsim.report.jobs import _find
from wpsim.tune.mopso import ALGORITHM_LABELS

__all__ = ["tuning_algorithms"]


def tuning_algorithms(sweeps: Sequence[Any], default: str) -> str:
    """ "SMPSO (Nebro et al. 2009), 200 particles" — every (algorithm, swarm size) of the
    tuning summaries that ``sweeps``' configurations name, joined with "; "; ``default`` when a
    summary is not found or records neither."""
    found: dict[str, None] = {}
    for log in sweeps:
        try:
            config = json.loads((getattr(log, "metadata", {}) or {}).get("config_json") or "{}")
        except json.JSONDecodeError:
            return default
        for source in config.get("tuned") or ():
            path = _find(str(source), log.path)
            try:
                data = json.loads(path.read_text(encoding="utf-8")) if path else None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                data = None
            if not isinstance(data, dict) or not isinstance(data.get("algorithm"), str):
                return default
            name = ALGORITHM_LABELS.get(data["algorithm"], data["algorithm"])
            p = data.get("n_particles")
            found[f"{name}, {p} particles" if isinstance(p, int) else name] = None
    return "; ".join(found) if found else default
