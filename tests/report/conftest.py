"""Fixture logs for the report tests, made with the real sweep and tuning machinery on tiny
inputs in a temporary directory: a paper sweep (the four trajectories, both controllers, two
start headings), a random sweep (three short sharp-turn polylines and a CSV path with a
hostile name), tuning logs of both controllers (a few dozen evaluations) and one robust tuning
(two training and two test polylines)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

from wpsim import paths
from wpsim.paths import Polyline, RandomPolylineSpec
from wpsim.sim import SimSettings
from wpsim.sweep import SweepConfig, run_sweep
from wpsim.tune.run import TuneConfig, tune

#: A scenario name (a CSV stem) that would break HTML, Markdown, a shell command line or
#: matplotlib's mathtext if it were not escaped: markup, a table pipe, backticks, a newline, a
#: command substitution and dollar signs.
HOSTILE = (
    "<img src=x onerror=alert(1)><script>alert(2)<\\script>&amp;|*_[a](b)`c`\n$(touch pwned)$x$"
)

#: A controller name that would break the same things (a user's controller names itself).
HOSTILE_CONTROLLER = "evil<script>alert(3)|`x`\n$(touch pwned-controller)"

_EVIL_MODULE = f"""
from dataclasses import dataclass

from wpsim.controllers import Command


@dataclass(frozen=True)
class Evil:
    name: str = {HOSTILE_CONTROLLER!r}
    gain_names: tuple = ("k1", "k2")
    default_gains: tuple = (1.51, 45.84)
    gain_bounds: tuple = ((0.0, 50.0), (0.0, 50.0))
    memory_size: int = 0

    def command(self, err, ref, gains, memory):  # eq. 8 on the batch
        r = ref.robot
        omega = (gains[:, 0] * err.cross_track + gains[:, 1] * err.sin_theta_e) * r.v_ref
        return Command(r.v_ref * err.cos_theta_e, omega)
"""

#: Short random polylines: 3–4 waypoints, 60–120 mm segments, sharp turns.
TINY_SPEC = RandomPolylineSpec(
    n_waypoints=(3, 4), segment_length=(60.0, 120.0), turn_deg=(120.0, 170.0)
)


@pytest.fixture(scope="session")
def fixture_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("report-logs")
    out: dict[str, Path] = {}
    paper = SweepConfig(
        name="paper",
        scenarios=("paper",),
        heading_offsets=(0.0, 1e-9),
        pose_rate=0.0,
    )
    out["paper"] = Path(run_sweep(paper, d / "paper.mcap", metadata={"command": "pytest"}).path)
    hostile_csv = d / f"{HOSTILE}.csv"
    hostile_csv.write_text("x,y\n0,0\n100,0\n40,60\n")
    (d / "wpsim_test_evil.py").write_text(_EVIL_MODULE)
    sys.path.insert(0, str(d))  # the import path below resolves there (for this session)
    rnd = SweepConfig(
        name="random-tiny",
        scenarios=("random",),
        controllers=("standard", "new", "wpsim_test_evil:Evil"),
        waypoints=(str(hostile_csv),),
        seeds=(0, 1, 2),
        spec=TINY_SPEC,
        spec_name="tiny",
        pose_rate=0.0,
    )
    # the log's own name is hostile too, and the sweep records the command line that made it,
    # as `wpsim sweep` does (shell-quoted): both reach the report's commands
    log = d / f"random {HOSTILE}.mcap"
    command = shlex.join(["wpsim", "sweep", "--waypoints", str(hostile_csv), "--out", str(log)])
    out["random"] = Path(run_sweep(rnd, log, metadata={"command_line": command}).path)
    for c in ("standard", "new"):
        res = tune(
            TuneConfig(controller=c, evaluations=40, n_particles=20, validation_replicates=2)
        )
        out[f"tune-{c}"] = res.write(d / "tune")["log"]
    rng = np.random.default_rng(5)
    train = tuple(
        Polyline(p.waypoints, name=f"train-{i}")
        for i, p in enumerate(paths.random_polylines(2, rng, TINY_SPEC))
    )
    test = tuple(
        Polyline(p.waypoints, name=f"test-{i}")
        for i, p in enumerate(paths.random_polylines(2, rng, TINY_SPEC))
    )
    robust = TuneConfig(
        controller="new",
        evaluations=40,
        n_particles=20,
        settings=SimSettings(t_max=40.0),  # the default 2 L / v_r is tight on 100 mm legs
        paths=train,
        test_paths=test,
        scenario="random (2 tiny polylines)",
        validation_replicates=2,
    )
    out["robust"] = tune(robust).write(d / "robust")["log"]
    return out
