"""wpsim.metrics: eq. 12, eq. 13 and the other per-run metrics on tiny hand-checked runs, the
sampling convention (n + 1 samples, divided by n), recomputation from a trace, conversions."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import polylines, pose
from tests.reference import ScalarState, simulate_one
from wpsim.controllers import Command, get
from wpsim.metrics import METRIC_COLUMNS, RunMetrics, from_trace
from wpsim.paths import Polyline
from wpsim.robot import PAPER
from wpsim.sim import SimSettings, simulate


@dataclass(frozen=True)
class Constant:
    """Commands a constant v and an ω that flips sign every step (memory[0] counts steps)."""

    v: float
    omega: float
    name: str = "constant"
    gain_names: tuple[str, ...] = ()
    default_gains: tuple[float, ...] = ()
    gain_bounds: tuple[tuple[float, float], ...] = ()
    memory_size: int = 1
    alternate: bool = False

    def command(self, err: object, ref: object, gains: np.ndarray, memory: np.ndarray) -> Command:
        sign = np.where(memory[0] % 2 == 0, 1.0, -1.0) if self.alternate else 1.0
        memory[0] += 1.0
        n = memory.shape[1]
        return Command(np.full(n, self.v), self.omega * sign * np.ones(n))

    def law(self, s: ScalarState, gains: object, memory: list[float]) -> tuple[float, float]:
        sign = (1.0 if memory[0] % 2 == 0 else -1.0) if self.alternate else 1.0
        memory[0] += 1.0
        return self.v, self.omega * sign


STRAIGHT = Polyline(np.array([[0.0, 0.0], [2000.0, 0.0]]), name="straight")
# dt = 0.1 s and t_max = 0.3 s: n = 3 posture updates, 4 samples i = 0 … 3.
HAND = SimSettings(dt=0.1, t_max=0.3)


def _run(ctrl: Constant, start: tuple[float, float, float]) -> dict[str, object]:
    res = simulate(STRAIGHT, ctrl, start=pose(start), settings=HAND)
    row = res.run.row(0)
    ref = simulate_one(STRAIGHT, ctrl.law, (), dt=0.1, t_max=0.3, start=start, memory_size=1)
    for name, value in ref.metrics().items():  # the reference agrees on the hand-checked runs
        if isinstance(value, float) and math.isnan(value):
            assert row[name] is None
        else:
            assert row[name] == pytest.approx(value, rel=1e-14, abs=1e-14), name
    return row


def test_eq12_eq13_hand_checked_constant_run() -> None:
    # 3 mm left of the x axis (T = −3 at every sample), v = 20 mm/s, ω = 0
    row = _run(Constant(20.0, 0.0), (0.0, 3.0, 0.0))
    assert row["steps"] == 3
    assert row["mean_cross_track"] == pytest.approx(4 * 3.0 / 3, rel=1e-15)  # 4 samples / n = 3
    assert row["mean_velocity_error"] == pytest.approx(4 * 20.0 / 3, rel=1e-15)
    assert row["max_cross_track"] == 3.0
    assert row["rms_cross_track"] == pytest.approx(3.0, rel=1e-15)
    assert row["angular_effort"] == 0.0
    assert row["saturated_fraction"] == 0.0
    assert row["final_x"] == pytest.approx(3 * 0.1 * 20.0, rel=1e-15)
    assert (row["final_y"], row["final_heading"]) == (3.0, 0.0)
    assert row["time_to_goal"] is None
    assert (row["arrived"], row["timed_out"], row["waypoints_reached"]) == (False, True, 1)


def test_eq12_hand_checked_drifting_run() -> None:
    # heading −0.1 rad: y_i = 3 − 2 i sin(0.1) (Euler steps of v dt = 2 mm), T_i = −y_i
    row = _run(Constant(20.0, 0.0), (0.0, 3.0, -0.1))
    s = math.sin(0.1)
    ys = [3.0 - 2.0 * i * s for i in range(4)]
    assert row["mean_cross_track"] == pytest.approx(sum(ys) / 3, rel=1e-14)
    assert row["max_cross_track"] == 3.0
    assert row["rms_cross_track"] == pytest.approx(math.sqrt(sum(y * y for y in ys) / 4), rel=1e-14)
    assert row["final_y"] == pytest.approx(ys[-1], rel=1e-14)


def test_soft_limit_counts_as_saturated() -> None:
    # v = 100 mm/s is clipped to v_max = 80: every sample saturated, eq. 13 uses the applied v
    row = _run(Constant(100.0, 0.0), (0.0, 0.0, 0.0))
    assert row["saturated_fraction"] == 1.0
    assert row["mean_velocity_error"] == pytest.approx(4 * 40.0 / 3, rel=1e-15)
    assert row["final_x"] == pytest.approx(3 * 0.1 * 80.0, rel=1e-15)


def test_wheel_limit_clips_and_eq5_gives_the_applied_velocities() -> None:
    # v = 80, ω = 0.75: eq. 7 gives 5.0125 and 2.9875 rad/s; the right wheel is clipped to 5
    row = _run(Constant(80.0, 0.75), (0.0, 0.0, 0.0))
    v = PAPER.wheel_diameter * (5.0 + 2.9875) / 4  # eq. 5: 79.875 mm/s
    w = PAPER.wheel_diameter * (5.0 - 2.9875) / (2 * PAPER.wheel_track)  # 0.745370… rad/s
    assert row["saturated_fraction"] == 1.0
    assert row["mean_velocity_error"] == pytest.approx(4 * abs(v - 40.0) / 3, rel=1e-13)
    assert row["final_heading"] == pytest.approx(3 * 0.1 * w, rel=1e-13)
    assert row["angular_effort"] == 0.0


def test_angular_effort_hand_checked() -> None:
    # turning in place with ω = +0.5, −0.5, +0.5, −0.5: Σ_{i=1}^{3} |ω_i − ω_{i−1}| = 3 × 1.0
    row = _run(Constant(0.0, 0.5, alternate=True), (0.0, 3.0, 0.0))
    assert row["angular_effort"] == pytest.approx(3.0, rel=1e-15)
    assert row["final_heading"] == pytest.approx(0.05, rel=1e-13)
    assert (row["final_x"], row["final_y"]) == (0.0, 3.0)
    assert row["mean_velocity_error"] == pytest.approx(4 * 40.0 / 3, rel=1e-15)
    assert row["saturated_fraction"] == 0.0  # v = 0 = v_min is not clipped


@pytest.mark.parametrize("name", ["standard", "new"])
@given(
    path=polylines(n_waypoints=(2, 4), segment_length=(20.0, 200.0)),
    t_max=st.floats(0.05, 10.0),
)
def test_metrics_recomputed_from_the_trace(name: str, path: Polyline, t_max: float) -> None:
    """``from_trace`` over the n + 1 recorded samples gives the run's metrics. The two sum in
    different orders (numpy's pairwise sum against the simulator's running sums); for ≤ 1000
    non-negative terms the difference is below 1000 · 1.1e-16 relative, so 1e-12."""
    res = simulate(path, get(name), settings=SimSettings(t_max=t_max), trace=True)
    assert res.trace is not None
    tr = res.trace.for_robot(0)
    assert tr["step"].size == res.run.steps[0] + 1
    again = from_trace(tr["cross_track"], tr["v"], tr["omega"], v_ref=PAPER.v_ref)
    for key, value in again.items():
        assert value == pytest.approx(getattr(res.run, key)[0], rel=1e-12, abs=1e-12), key
    if res.run.arrived[0]:
        assert res.run.time_to_goal[0] == pytest.approx(tr["t"][-1], rel=1e-15)


def test_row_and_polars_conversion() -> None:
    paths = [Polyline(np.array([[0.0, 0.0], [30.0, 0.0]])), STRAIGHT]
    res = simulate(paths, get("new"), settings=SimSettings(t_max=5.0))
    run = res.run
    assert len(run) == 2
    assert run.arrived.tolist() == [True, False]
    assert run.row(1)["time_to_goal"] is None
    assert run.row(0)["time_to_goal"] == pytest.approx(run.steps[0] * 0.01)
    assert isinstance(run.row(0)["steps"], int)
    assert isinstance(run.row(0)["arrived"], bool)
    df = run.to_polars()
    assert df.columns == list(METRIC_COLUMNS)
    assert {c: df.schema[c] for c in df.columns} == {c: d for c, (d, _) in METRIC_COLUMNS.items()}
    assert df["time_to_goal"].null_count() == 1
    assert df["time_to_goal"].is_nan().sum() == 0
    assert res.metrics.select(pl.col("controller")).to_series().to_list() == ["new", "new"]


def test_empty_metrics() -> None:
    m = RunMetrics.empty(3)
    assert len(m) == 3
    assert m.steps.dtype == np.int64
    assert m.arrived.dtype == bool
    assert np.isnan(m.mean_cross_track).all()
