"""Safety metrics (wpsim.kernel.safety): hand-built cases with known answers, an independent
numpy oracle on traces, batch = single runs, the legs channel against the run metrics, the CLI.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import spec_polylines
from wpsim import controllers
from wpsim.cli import main
from wpsim.controllers import Command, Reference
from wpsim.errors import Pose, TrackingError
from wpsim.kernel import safety as ks
from wpsim.metrics import SAFETY_COLUMNS
from wpsim.paths import SHARP, PathBatch, Polyline, random_polylines
from wpsim.sim import SimSettings, simulate


@dataclass(frozen=True, slots=True)
class Constant:
    """A batched controller that always commands (v, ω) = its gains (mm/s, rad/s)."""

    name: str = "constant"
    gain_names: tuple[str, ...] = ("v", "omega")
    default_gains: tuple[float, ...] = (40.0, 0.0)
    gain_bounds: tuple[tuple[float, float], ...] = ((0.0, 100.0), (-1.0, 1.0))
    memory_size: int = 0

    def command(
        self, err: TrackingError, ref: Reference, gains: np.ndarray, memory: np.ndarray
    ) -> Command:
        return Command(gains[:, 0].copy(), gains[:, 1].copy())


def drive(path: Polyline, x0: float, y0: float, heading: float, t_max: float, **kw: float):
    """One robot driving straight at 40 mm/s from (x0, y0) along ``heading`` for t_max s."""
    settings = SimSettings(t_max=t_max, **kw)
    start = Pose(np.array([x0]), np.array([y0]), np.array([heading]))
    return simulate(path, Constant(), settings=settings, start=start, trace=True)


# --------------------------------------------------------------------------- the oracle


def distances(wp: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
    """(R,) distance of each point to the polyline ``wp`` (M, 2) by brute force over every
    segment, with the nearest segment's index j (1-based), signed side and foot position."""
    a, b = wp[:-1], wp[1:]
    u = b - a
    length = np.hypot(u[:, 0], u[:, 1])
    u = u / length[:, None]
    ex = x[:, None] - a[None, :, 0]
    ey = y[:, None] - a[None, :, 1]
    along = ex * u[None, :, 0] + ey * u[None, :, 1]
    side = u[None, :, 0] * ey - u[None, :, 1] * ex
    t = np.clip(along, 0.0, length[None, :])
    qx = a[None, :, 0] + t * u[None, :, 0]
    qy = a[None, :, 1] + t * u[None, :, 1]
    d = np.hypot(x[:, None] - qx, y[:, None] - qy)
    j = np.argmin(d, axis=1)
    r = np.arange(x.shape[0])
    return d[r, j], j + 1, side[r, j], along[r, j], length[j], u


def oracle(wp: np.ndarray, x: np.ndarray, y: np.ndarray, dt: float, w: float) -> dict:
    """The run metrics of the module docstring of wpsim.kernel.safety, from the samples."""
    d, j, side, along, length, u = distances(wp, x, y)
    n = x.shape[0] - 1
    out = d[:-1] > w
    step = np.hypot(np.diff(x), np.diff(y))
    m = wp.shape[0]
    cut = np.zeros(m)
    over = np.zeros(m)
    zone = np.where(2 * along > length, j, j - 1)
    for i in range(x.shape[0]):
        z = zone[i]
        if not (1 <= z <= m - 2) or d[i] <= 1e-9:
            continue
        turn = u[z - 1, 0] * u[z, 1] - u[z - 1, 1] * u[z, 0]
        corner = along[i] <= 1e-9 or along[i] >= length[i] - 1e-9
        s = side[i] if turn >= 0 else -side[i]
        if corner or s < 0:
            over[z] = max(over[z], d[i])
        else:
            cut[z] = max(cut[z], d[i])
    return {
        "max_path_deviation": d.max(),
        "mean_path_deviation": d[:-1].mean() if n else d[0],
        "time_outside_corridor": out.sum() * dt,
        "distance_outside_corridor": step[out].sum(),
        "max_corner_cut": cut.max() if m > 2 else math.nan,
        "max_overshoot": over.max() if m > 2 else math.nan,
        "per_sample": d,
    }


# --------------------------------------------------------------------------- known answers


def test_straight_offset_line() -> None:
    """Driving parallel to a straight path 7 mm to its left: the deviation is 7 mm at every
    sample, and every step is outside a 5 mm corridor and inside a 10 mm one."""
    path = Polyline(np.array([[0.0, 0.0], [2000.0, 0.0]]))
    for w, outside in ((5.0, True), (10.0, False)):
        r = drive(path, 0.0, 7.0, 0.0, t_max=10.0, corridor=w)
        m = r.run.row(0)
        n = m["steps"]
        assert n == 1000
        assert m["max_path_deviation"] == 7.0
        assert m["mean_path_deviation"] == pytest.approx(7.0, abs=1e-12)
        assert m["time_outside_corridor"] == pytest.approx(n * 0.01 if outside else 0.0)
        assert m["distance_outside_corridor"] == pytest.approx(400.0 if outside else 0.0)
        assert m["max_corner_cut"] is None  # no turn
        assert m["max_overshoot"] is None


def test_corridor_time_of_a_slanted_line() -> None:
    """A robot leaving a straight path at slope 1/10 (0.4 mm of y per 0.01 s step) leaves a
    5.02 mm corridor after sample 125: steps 126 … n − 1 are outside."""
    path = Polyline(np.array([[0.0, 0.0], [3000.0, 0.0]]))
    r = drive(path, 0.0, 0.0, math.asin(0.1), t_max=20.0, corridor=5.02)
    m = r.run.row(0)
    n = m["steps"]
    assert n == 2000
    assert m["time_outside_corridor"] == pytest.approx((n - 126) * 0.01, rel=1e-12)
    assert m["distance_outside_corridor"] == pytest.approx((n - 126) * 0.4, rel=1e-9)
    assert m["max_path_deviation"] == pytest.approx(n * 0.04, rel=1e-9)
    assert m["mean_path_deviation"] == pytest.approx((n - 1) / 2 * 0.04, rel=1e-9)


SQUARE = Polyline(np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0]]))  # a left turn of 90°


def test_square_corner_cut() -> None:
    """A chord from (800, 0) at 45° towards (1000, 200) cuts the corner; its deepest point,
    (900, 100), is 100 mm inside both legs. Stopped before it reaches the second leg."""
    r = drive(SQUARE, 800.0, 0.0, math.pi / 4, t_max=6.5)
    m = r.run.row(0)
    s = np.arange(m["steps"] + 1) * 0.4 / math.sqrt(2)  # the samples' offsets along x and y
    assert s[-1] < 200
    expect = np.minimum(s, 200 - s).max()
    assert expect == pytest.approx(100.0, abs=0.3)
    assert m["max_corner_cut"] == pytest.approx(expect, abs=1e-9)
    assert m["max_overshoot"] == 0.0
    assert m["max_path_deviation"] == pytest.approx(expect, abs=1e-9)


def test_square_corner_cut_mirrored() -> None:
    """The same corner turning right (y mirrored): the cut is still on the inside."""
    path = Polyline(SQUARE.waypoints * np.array([1.0, -1.0]))
    r = drive(path, 800.0, 0.0, -math.pi / 4, t_max=6.5)
    assert r.run.row(0)["max_corner_cut"] == pytest.approx(
        drive(SQUARE, 800.0, 0.0, math.pi / 4, t_max=6.5).run.row(0)["max_corner_cut"],
        abs=1e-9,
    )
    assert r.run.row(0)["max_overshoot"] == 0.0


def test_overshoot_past_the_corner() -> None:
    """Driving straight on past a left corner: 100 mm beyond it (nearest point: the corner)
    is an overshoot of 100 mm, and nothing is cut."""
    r = drive(SQUARE, 900.0, 0.0, 0.0, t_max=5.0)
    m = r.run.row(0)
    x = r.trace["x"][-1]
    assert x == pytest.approx(1100.0)
    assert m["max_overshoot"] == pytest.approx(x - 1000.0, abs=1e-9)
    assert m["max_corner_cut"] == 0.0


def test_overshoot_outside_the_second_leg() -> None:
    """A robot beside the second leg, 30 mm outside it (x = 1030), near the corner: overshoot
    30 mm; the same distance on the inside (x = 970) is a cut."""
    for x0, key in ((1030.0, "max_overshoot"), (970.0, "max_corner_cut")):
        r = drive(SQUARE, x0, 100.0, math.pi / 2, t_max=5.0)
        m = r.run.row(0)
        assert m[key] == pytest.approx(30.0, abs=1e-9)
        other = "max_corner_cut" if key == "max_overshoot" else "max_overshoot"
        assert m[other] == 0.0


# --------------------------------------------------------------------------- the oracle


def _paths(seed: int, n: int) -> list[Polyline]:
    return random_polylines(n, np.random.default_rng(seed))


@pytest.mark.parametrize("name", ["standard", "new"])
def test_matches_the_oracle_on_random_sharp_paths(name: str) -> None:
    paths = _paths(3, 12)
    r = simulate(paths, controllers.get(name), settings=SimSettings(corridor=8.0), trace=True)
    for j, path in enumerate(paths):
        t = r.trace.for_robot(j)
        want = oracle(path.waypoints, t["x"], t["y"], 0.01, 8.0)
        got = r.run.row(j)
        for key in SAFETY_COLUMNS:
            assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-9), (j, key)


@pytest.mark.parametrize("name", ["standard", "new", "pure_pursuit"])
@given(
    paths=st.lists(spec_polylines(SHARP), min_size=1, max_size=4),
    corridor=st.floats(0.0, 60.0),
)
def test_properties(name: str, paths: list[Polyline], corridor: float) -> None:
    """max ≥ mean ≥ 0; the deviation is at most the distance to the active segment; the time
    outside is at most the run time; the distance outside at most the distance travelled."""
    r = simulate(paths, controllers.get(name), settings=SimSettings(corridor=corridor), trace=True)
    for j, path in enumerate(paths):
        m = r.run.row(j)
        t = r.trace.for_robot(j)
        assert m["max_path_deviation"] >= m["mean_path_deviation"] >= 0.0
        wp = path.waypoints
        k = t["waypoint"]
        active = np.empty(k.shape[0])  # distance to the active segment k − 1 → k
        for kk in np.unique(k):
            on = k == kk
            active[on] = distances(wp[kk - 1 : kk + 1], t["x"][on], t["y"][on])[0]
        assert m["max_path_deviation"] <= active.max() + 1e-12
        assert m["mean_path_deviation"] <= (active[:-1].mean() if m["steps"] else active[0]) + 1e-9
        assert m["time_outside_corridor"] <= m["steps"] * 0.01 + 1e-12
        travelled = np.hypot(np.diff(t["x"]), np.diff(t["y"])).sum()
        assert m["distance_outside_corridor"] <= travelled * (1 + 1e-12)
        assert m["max_corner_cut"] <= m["max_path_deviation"]
        assert m["max_overshoot"] <= m["max_path_deviation"]


def test_window_search_is_exact() -> None:
    """The windowed search gives the same distance, bit for bit, as a scan of every segment
    (bound < 0 forces the scan) at every sample of a run."""
    paths = _paths(11, 6)
    r = simulate(paths, controllers.get("standard"), trace=True)
    batch = PathBatch.from_polylines(paths)
    for j in range(len(paths)):
        t = r.trace.for_robot(j)
        last = int(batch.count[j]) - 1
        near, bound, xr, yr = 1, -1.0, 0.0, 0.0
        worst = 0.0
        scans = 0
        for x, y in zip(t["x"], t["y"], strict=True):
            d, *_rest, near2, bound2, xr2, yr2 = ks.nearest(
                batch.xy, batch.seg_cos, batch.seg_sin, j, last, x, y, near, bound, xr, yr
            )
            full = ks.nearest(
                batch.xy, batch.seg_cos, batch.seg_sin, j, last, x, y, 1, -1.0, 0.0, 0.0
            )[0]
            assert d == full
            scans += bound2 != bound or xr2 != xr
            near, bound, xr, yr = near2, bound2, xr2, yr2
            worst = max(worst, d)
        assert worst == r.run.row(j)["max_path_deviation"]
        assert scans < len(t["x"]) / 10  # the window does the work


def test_batch_equals_single_runs() -> None:
    paths = _paths(5, 6)
    for name in ("new", "standard"):
        c = controllers.get(name)
        batch = simulate(paths, c, lanes=4)
        for j, path in enumerate(paths):
            one = simulate(path, c)
            for key in SAFETY_COLUMNS:
                a, b = getattr(batch.run, key)[j], getattr(one.run, key)[0]
                assert a == b or (math.isnan(a) and math.isnan(b)), (name, j, key)


def test_batched_engine_equals_fused() -> None:
    """The batched path (a batched command) gives the fused kernel's safety metrics."""
    from examples.my_batched import CrossTrack

    paths = _paths(6, 4)
    fused = simulate(paths, controllers.get("new"))
    batched = simulate(paths, CrossTrack())
    for key in SAFETY_COLUMNS:
        np.testing.assert_array_equal(getattr(fused.run, key), getattr(batched.run, key))


def test_corridor_setting_is_checked() -> None:
    for bad in (-1.0, math.nan, math.inf, "5"):
        with pytest.raises(ValueError, match="corridor"):
            SimSettings(corridor=bad)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the legs channel


@pytest.fixture(scope="module")
def sweep_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    from wpsim.sweep import SweepConfig, run_sweep

    config = SweepConfig(
        name="safety",
        scenarios=("turn-135", "random"),
        seeds=tuple(range(6)),
        controllers=("standard", "new"),
        t_max=40.0,
        batch_size=4,
        trace="none",
        corridor=6.0,
    )
    out = tmp_path_factory.mktemp("safety") / "safety.mcap"
    run_sweep(config, out, metadata={"command_line": "test"})
    return str(out)


def test_legs_carry_the_run_metrics(sweep_log: str) -> None:
    """Max over a run's legs (turns) = the run's max, bit for bit; the legs' sums add up to
    the run's (to rounding: the additions are grouped by leg)."""
    from wpsim.logs import open_log

    log = open_log(sweep_log)
    runs = log.runs.filter(pl.col("arrived"))
    assert runs.height > 0
    legs = log.legs().table
    per = legs.group_by("run").agg(
        pl.col("max_path_deviation").max().alias("l_max"),
        pl.col("corner_cut").max().alias("l_cut"),
        pl.col("overshoot").max().alias("l_over"),
        pl.col("sum_path_deviation").sum().alias("l_sum"),
        pl.col("samples_outside_corridor").sum().alias("l_out"),
        pl.col("distance_outside_corridor").sum().alias("l_dist"),
    )
    j = runs.join(per, on="run", how="inner")
    assert j.height == runs.height
    assert (j["l_max"] == j["max_path_deviation"]).all()
    assert (j["l_cut"] == j["max_corner_cut"]).all()
    assert (j["l_over"] == j["max_overshoot"]).all()
    np.testing.assert_allclose(j["l_out"] * j["dt"], j["time_outside_corridor"], rtol=1e-12)
    np.testing.assert_allclose(j["l_sum"] / j["steps"], j["mean_path_deviation"], rtol=1e-12)
    np.testing.assert_allclose(j["l_dist"], j["distance_outside_corridor"], rtol=1e-12, atol=1e-9)
    assert legs.filter(pl.col("leg") == 0)["corner_cut"].is_nan().all()
    assert (log.runs["corridor"] == 6.0).all()


def test_aggregation_reports_safety_per_turn(sweep_log: str) -> None:
    from wpsim import analysis

    src = analysis.load([sweep_log])
    table = analysis.turn_table(src.runs, src.legs, safety=True)
    for name in ("max_corner_cut", "max_overshoot", "time_outside_corridor"):
        assert name in table.columns
    # the 135° turn's group: its max cut is the largest of its runs' (one turn each)
    turn = src.runs.filter(pl.col("scenario") == "turn-135")
    row = table.filter((pl.col("turn_lo") <= 135) & (pl.col("turn_hi") > 135))
    for c in ("standard", "new"):
        want = turn.filter(pl.col("controller") == c)["max_corner_cut"].max()
        got = row.filter(pl.col("controller") == c)["max_corner_cut"].max()
        assert got >= want
    scen = analysis.scenario_table(src.runs, safety=True)
    assert list(scen.columns[-len(analysis.SCENARIO_SAFETY_COLUMNS) :]) == list(
        analysis.SCENARIO_SAFETY_COLUMNS
    )
    assert list(analysis.scenario_table(src.runs).columns) == list(analysis.SCENARIO_COLUMNS)
    big = scen.filter(pl.col("scenario") == "turn-135")
    for c in ("standard", "new"):
        runs = turn.filter(pl.col("controller") == c)
        got = big.filter(pl.col("controller") == c)
        assert got["max_overshoot"].item() == runs["max_overshoot"].max()
        assert got["time_outside_corridor"].item() == pytest.approx(
            runs["time_outside_corridor"].mean()
        )


# --------------------------------------------------------------------------- the CLI


def test_run_json_has_the_keys(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", "--scenario", "turn", "--turn-deg", "135", "--corridor", "3", "--json"])
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    for key in SAFETY_COLUMNS:
        assert key in record
        assert record["units"][key]
    assert record["settings"]["corridor"] == 3.0
    assert record["time_outside_corridor"] > 0


def test_run_text_shows_them(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--scenario", "turn", "--turn-deg", "135"]) == 0
    out = capsys.readouterr().out
    for key in SAFETY_COLUMNS:
        assert key in out


@pytest.mark.parametrize("bad", ["-1", "nan", "inf", "wide"])
def test_bad_corridor_is_a_one_line_error(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--scenario", "turn", "--corridor", bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "--corridor" in err[0]
