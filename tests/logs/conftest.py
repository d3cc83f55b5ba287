"""Shared fixtures of the log tests: a small sweep written once per session."""

from __future__ import annotations

import numpy as np
import pytest

from wpsim.logs import SweepLog
from wpsim.metrics import RunMetrics
from wpsim.sweep import SweepConfig, run_sweep


@pytest.fixture(scope="session")
def small_config() -> SweepConfig:
    """Three batches: turn-90 and three random polylines, two controllers, batch size 4."""
    return SweepConfig(
        name="small",
        scenarios=("turn-90", "random"),
        seeds=(0, 1, 2),
        controllers=("standard", "new"),
        t_max=15.0,
        batch_size=3,
    )


@pytest.fixture(scope="session")
def small_log(tmp_path_factory: pytest.TempPathFactory, small_config: SweepConfig) -> str:
    """The small sweep's log file (complete)."""
    out = tmp_path_factory.mktemp("logs") / "small.mcap"
    run_sweep(small_config, out, metadata={"command_line": "test"})
    return str(out)


#: The robot model of hand-made logs: not "ideal", so every trace column is stored as given and
#: the legs are measured on the given T, v and ω (the reader recomputes nothing).
HAND_MODEL = "recorded"


def run_info(run: int, batch: int, lane: int, waypoints: np.ndarray, **extra: object) -> dict:
    """A wpsim.RunInfo dict for hand-made logs (controller "new", dt 0.01 s, v_ref 40 mm/s, the
    paper's robot under the :data:`HAND_MODEL` model)."""
    from wpsim.logs import robot_fields
    from wpsim.paths import Polyline
    from wpsim.robot import PAPER

    poly = Polyline(np.asarray(waypoints, dtype=np.float64))
    info: dict[str, object] = {
        "run": run,
        "batch": batch,
        "lane": lane,
        "scenario": "hand",
        "path": f"hand-{run}",
        "controller": "new",
        "gain_names": ["k1", "k2"],
        "gains": [1.0, 2.0],
        "gain_set": "custom",
        "has_seed": False,
        "seed": 0,
        "waypoints_x": poly.waypoints[:, 0],
        "waypoints_y": poly.waypoints[:, 1],
        "turn_angles": poly.turn_angles,
        "path_length": poly.length,
        "start_x": 0.0,
        "start_y": 0.0,
        "start_heading": 0.0,
        "dt": 0.01,
        "tolerance": 10.0,
        "t_max": 100.0,
        "integrator": "euler",
        **robot_fields(PAPER, HAND_MODEL),
    }
    info.update(extra)
    return info


TRACE_FLOATS = (
    "x",
    "y",
    "heading",
    "v_cmd",
    "omega_cmd",
    "v",
    "omega",
    "wheel_right",
    "wheel_left",
    "x_e",
    "y_e",
    "theta_e",
    "cross_track",
)


def write_hand_log(
    path: str,
    batches: list[tuple[list[dict], list[dict[str, np.ndarray]], RunMetrics, float]],
    *,
    block_rows: int = 36_000,
    chunk_size: int = 8 << 20,
    pose_rate: float = 10.0,
) -> None:
    """Write a log from hand-made data: per batch the RunInfo dicts, the per-step records
    (``step``, ``robot`` lane indices, and the trace fields), the metrics and dt."""
    with SweepLog(
        path,
        metadata={"test": "hand"},
        block_rows=block_rows,
        chunk_size=chunk_size,
        pose_rate=pose_rate,
    ) as log:
        for b, (infos, records, metrics, dt) in enumerate(batches):
            sink = log.begin_batch(b, infos, controller=str(infos[0]["controller"]), dt=dt)
            for rec in records:
                fields = {k: v for k, v in rec.items() if k not in ("step", "robot")}
                robot = np.asarray(rec["robot"], dtype=np.int64)
                step = np.full(robot.shape[0], int(rec["step"]), np.int64)
                sink.record_rows(robot, step, fields)
            log.end_batch(sink, metrics, dt=dt)
