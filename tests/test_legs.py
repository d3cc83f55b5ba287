"""Issue 23: the per-leg statistics of a sweep computed in the kernel, as it computes the run
sums (and the |T| histograms from the bins the kernel keeps of every sample), equal those
measured on the trace rows (what the log did before), bit for bit; a log's content does not
depend on which of the two computes them, and its time line is the kernel's own clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as hst

from wpsim import controllers, paths
from wpsim.kernel import stages as st
from wpsim.kernel.engine import parameters
from wpsim.legs import ClosedLegs, LegStatistics, leg_columns, leg_histograms
from wpsim.logs import codec
from wpsim.robot import PAPER
from wpsim.sim import LegHandover, SimSettings, simulate
from wpsim.sweep import SweepConfig, run_sweep
from wpsim.sweep import run as sweep_run


def _row_legs(res, polys, model: str, settings: SimSettings) -> tuple:
    """The LegSummaries columns and |T| histograms of a simulation measured on its trace rows
    (the log's way)."""
    tr = res.trace
    par = parameters(PAPER, settings.dt, settings.tolerance, settings.integrator == "exact")
    stats = LegStatistics(
        [p.waypoints for p in polys], par, ideal=model == "ideal", corridor=settings.corridor
    )
    closed = ClosedLegs()
    order, seg_lane, seg_start = codec.group_by_key(tr.robot)
    closed.add(stats.add(order, seg_lane, seg_start, seg_lane, tr.step, dict(tr.columns)))
    lanes = np.arange(len(polys))
    legs, safety = stats.close(lanes, lanes)
    closed.add(legs)
    cols, sizes, bins, counts, extra = closed.take(lanes, safety)
    return cols, extra, (sizes, bins, counts)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool((a.view(np.uint64) == b.view(np.uint64)).all())


@pytest.mark.parametrize("robot_model", ["ideal", "realistic"])
@pytest.mark.parametrize("integrator", ["euler", "exact"])
def test_kernel_legs_equal_the_rows_bit_for_bit(robot_model: str, integrator: str) -> None:
    polys = [*paths.paper_scenarios(), *paths.random_polylines(8, np.random.default_rng(23))]
    settings = SimSettings(t_max=25.0, integrator=integrator)
    for name in controllers.available():
        res = simulate(
            polys,
            controllers.get(name),
            settings=settings,
            trace=True,
            legs=True,
            robot_model=robot_model,
        )
        assert res.legs is not None
        assert res.legs.shape == (len(polys), max(p.n_waypoints for p in polys), st.N_LEG)
        want_cols, want_extra, want_hist = _row_legs(res, polys, robot_model, settings)
        cols, extra = leg_columns(np.arange(len(polys)), res.legs)
        assert res.leg_bins is not None
        n_legs = (res.legs[:, :, st.LG_SAMPLES] > 0).sum(axis=1)
        hist = leg_histograms(
            np.concatenate(res.leg_bins),
            [b.size for b in res.leg_bins],
            n_legs,
            cols["samples"],
        )
        for got, want in zip(hist, want_hist, strict=True):
            assert np.array_equal(np.asarray(got, np.int64), np.asarray(want, np.int64)), name
        assert set(cols) == set(want_cols)
        assert set(extra) == set(want_extra)
        for key in cols:
            assert _same_bits(cols[key], want_cols[key]), (name, key)
        for key in extra:
            assert _same_bits(extra[key], want_extra[key]), (name, key)
        # the legs partition the run: their samples add up to its samples
        per_run = res.legs[:, :, st.LG_SAMPLES].sum(axis=1)
        assert (per_run == res.run.steps + 1).all()


def test_legs_streamed_equal_legs_kept() -> None:
    """The hand-overs of a streamed simulation (small lanes, frequent reports, a bin store that
    must grow) hold each run's sums, bins and start tick once, before its completion."""
    polys = paths.random_polylines(30, np.random.default_rng(2))
    kept = simulate(polys, controllers.get("new"), legs=True, lanes=4)
    got: dict[int, tuple] = {}

    def receive(h: LegHandover) -> None:
        ends = np.cumsum(h.counts)
        for j, r in enumerate(h.robots.tolist()):
            assert r not in got
            got[r] = (h.sums[j], h.bins[ends[j] - h.counts[j] : ends[j]], h.start[j], h.tick)

    done: list[int] = []

    def complete(robots: np.ndarray, metrics: object) -> None:
        assert all(r in got for r in robots.tolist())  # the legs come first
        done.extend(robots.tolist())

    simulate(
        polys,
        controllers.get("new"),
        legs=receive,
        lanes=4,
        on_complete=complete,
        report_every=16,
    )
    assert sorted(got) == sorted(done) == list(range(30))
    assert kept.legs is not None
    assert kept.leg_bins is not None
    assert np.array_equal(np.stack([got[r][0] for r in range(30)]), kept.legs)
    for r in range(30):
        assert np.array_equal(got[r][1], kept.leg_bins[r])
        assert got[r][1].size == kept.run.steps[r] + 1
        assert got[r][2] <= got[r][3]  # it started before the kernel's last tick


CASES = {
    "full": {"controllers": ("new", "pure_pursuit"), "batch_size": 7},
    "every": {"controllers": ("new", "rpp"), "trace": "every:5"},
    "none": {"controllers": ("stanley",), "trace": "none"},
    "none-no-poses": {"controllers": ("new",), "trace": "none", "pose_rate": 0.0},
    "realistic": {"controllers": ("standard",), "robot_models": ("ideal", "realistic")},
}


def _legs_table(log: object) -> pl.DataFrame:
    """A log's legs with each leg's histogram, sorted by run and leg."""
    legs = log.legs()  # type: ignore[attr-defined]
    t = legs.table
    start = t["hist_start"].to_numpy().astype(np.int64)
    size = t["hist_size"].to_numpy().astype(np.int64)
    bins = [legs.hist_bin[a : a + n].tolist() for a, n in zip(start, size, strict=True)]
    counts = [legs.hist_count[a : a + n].tolist() for a, n in zip(start, size, strict=True)]
    return (
        t.drop("hist_start")
        .with_columns(pl.Series("bins", bins), pl.Series("counts", counts))
        .sort("run", "leg")
    )


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_logs_content_does_not_depend_on_who_computes_the_legs(
    tmp_path: Path, case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same runs, legs (histograms included), trace and tables; each run's window starts
    at its tick on the kernel's clock, which the rows' clock (the log's, from the rows alone)
    places at most one tick early."""
    from wpsim import analysis
    from wpsim.logs import open_log

    cfg = SweepConfig(
        name=case,
        scenarios=("turn-135", "random"),
        seeds=range(8),
        t_max=12.0,
        **CASES[case],  # type: ignore[arg-type]
    )
    meta = {"git_commit": "test", "git_dirty": "test"}
    kernel = open_log(run_sweep(cfg, tmp_path / "kernel.mcap", metadata=meta).path)
    monkeypatch.setattr(sweep_run, "KERNEL_LEGS", False)
    rows = open_log(run_sweep(cfg, tmp_path / "rows.mcap", metadata=meta).path)
    window = ["log_start", "log_end"]
    a, b = kernel.runs.sort("run"), rows.runs.sort("run")
    assert a.drop(window).equals(b.drop(window))
    late = a["log_start"].to_numpy() - b["log_start"].to_numpy()
    tick = np.round(a["dt"].to_numpy() * 1e9).astype(np.int64)
    assert ((late == 0) | (late == tick)).all()
    assert np.array_equal(
        a["log_end"].to_numpy() - a["log_start"].to_numpy(),
        b["log_end"].to_numpy() - b["log_start"].to_numpy(),
    )
    assert _legs_table(kernel).equals(_legs_table(rows))
    trace_a = kernel.trace().sort("run", "step").collect()
    assert trace_a.equals(rows.trace().sort("run", "step").collect())
    assert analysis.turn_table(a, kernel.legs()).equals(analysis.turn_table(b, rows.legs()))
    assert analysis.scenario_table(a).equals(analysis.scenario_table(b))


def _ticks_numpy(start_tick: np.ndarray, tick: int, run: np.ndarray, step: np.ndarray):
    """The hand-over clock as the log computed it with numpy before issue 23."""
    start = start_tick[run]
    new = start < 0
    if new.any():
        known = np.where(new, -1, start + step)
        latest = np.maximum.accumulate(np.maximum(known, tick))
        lanes, first = np.unique(run[new], return_index=True)
        idx = np.flatnonzero(new)[first]
        start_tick[lanes] = latest[idx] - step[idx]
    ticks = start_tick[run] + step
    return ticks, max(tick, int(ticks.max()))


@given(hst.integers(0, 2**32 - 1), hst.integers(1, 12), hst.integers(1, 6))
def test_row_ticks_equal_the_numpy_clock(seed: int, lanes: int, handovers: int) -> None:
    """Continuous batching's rows (lanes in order within a tick, runs starting in refilled
    lanes), cut into hand-overs: the compiled clock gives every row the tick the numpy one did."""
    rng = np.random.default_rng(seed)
    n_runs = lanes * 4
    length = rng.integers(1, 30, n_runs)
    queue = list(range(n_runs))
    lane_run = [queue.pop(0) for _ in range(lanes)]
    lane_step = [0] * lanes
    rows: list[tuple[int, int]] = []
    while any(r is not None for r in lane_run):
        for j in range(lanes):
            r = lane_run[j]
            if r is None:
                continue
            rows.append((r, lane_step[j]))
            lane_step[j] += 1
            if lane_step[j] == length[r]:
                lane_run[j] = queue.pop(0) if queue else None
                lane_step[j] = 0
    run = np.array([r for r, _ in rows], np.int64)
    step = np.array([s for _, s in rows], np.int64)
    cuts = np.sort(rng.choice(np.arange(1, len(rows)), min(handovers, len(rows) - 1), False))
    a, b = np.full(n_runs, -1, np.int64), np.full(n_runs, -1, np.int64)
    ta = tb = 0
    for part in np.split(np.arange(len(rows)), cuts):
        want, ta = _ticks_numpy(a, ta, run[part], step[part])
        got, tb = codec.row_ticks(run[part], step[part], b, tb)
        assert np.array_equal(got, want)
        assert ta == tb
    assert np.array_equal(a, b)


@given(
    hst.lists(hst.lists(hst.integers(0, st.N_HIST - 1), min_size=0, max_size=300), max_size=12),
    hst.integers(1, 4),
)
def test_leg_histograms_count_every_bin_in_order(legs_bins: list[list[int]], per_run: int) -> None:
    """Each leg's (bin, count) pairs, in bin order, are numpy's unique counts of its samples,
    whatever bins it holds (all 64 bits of a bitmap word, the first and the last bin)."""
    from wpsim.legs import _lowest_bit

    runs = [legs_bins[i : i + per_run] for i in range(0, len(legs_bins), per_run)]
    bins = np.array([b for run in runs for leg in run for b in leg], dtype=np.uint16)
    counts = np.array([sum(len(leg) for leg in run) for run in runs], dtype=np.int64)
    n_legs = np.array([len(run) for run in runs], dtype=np.int64)
    samples = np.array([len(leg) for run in runs for leg in run], dtype=np.int64)
    sizes, out_bins, out_counts = leg_histograms(bins, counts, n_legs, samples)
    at = 0
    for k, leg in enumerate(b for run in runs for b in run):
        want_bins, want_counts = np.unique(np.array(leg, dtype=np.int64), return_counts=True)
        assert sizes[k] == want_bins.size
        assert out_bins[at : at + sizes[k]].tolist() == (want_bins + st.HIST_BASE).tolist()
        assert out_counts[at : at + sizes[k]].tolist() == want_counts.tolist()
        at += sizes[k]
    assert at == out_bins.size
    for i in range(64):  # the lowest set bit of a word, for every bit
        assert _lowest_bit(np.uint64((1 << 64) - (1 << i))) == i
