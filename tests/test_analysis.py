"""wpsim.analysis: the turn-angle aggregation on hand-made logs whose numbers are checked by hand,
the statistics (Student-t quantiles, Wilson intervals), the scenario table and the CLI."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from tests.logs.conftest import TRACE_FLOATS, run_info, write_hand_log
from tests.trace_reference import recompute_metrics, turn_table_from_trace
from wpsim import analysis
from wpsim.cli import main
from wpsim.logs import open_log
from wpsim.metrics import METRIC_COLUMNS, RunMetrics


def test_t_quantiles_match_tables() -> None:
    """The intervals' t_{0.975, n−1} (scipy) are the standard tables' 97.5 % points; none for
    n < 2."""
    table = {  # degrees of freedom: Student-t 97.5 % point
        1: 12.706204736,
        2: 4.302652730,
        5: 2.570581836,
        10: 2.228138852,
        30: 2.042272456,
        1000: 1.962339,
    }
    got = analysis._t_table([1, *(df + 1 for df in table), 3, None])
    assert got["_n"].to_list() == sorted({1, 3, *(df + 1 for df in table)})
    t = dict(zip(got["_n"].to_list(), got["_t"].to_list(), strict=True))
    assert t[1] is None
    for df, value in table.items():
        assert t[df + 1] == pytest.approx(value, rel=1e-6)


def _wilson(k: int, n: int) -> tuple[float, float]:
    df = pl.DataFrame({"k": [k], "n": [n]})
    row = df.select(
        analysis._wilson(pl.col("k"), pl.col("n"), "low").alias("lo"),
        analysis._wilson(pl.col("k"), pl.col("n"), "high").alias("hi"),
    ).row(0)
    return row


def test_wilson_interval() -> None:
    # 1 of 2 and 8 of 10, by the closed form (z = 1.96) worked out by hand
    lo, hi = _wilson(1, 2)
    assert (lo, hi) == (pytest.approx(0.0945312, abs=1e-6), pytest.approx(0.9054688, abs=1e-6))
    lo, hi = _wilson(8, 10)
    assert (lo, hi) == (pytest.approx(0.4901625, abs=1e-6), pytest.approx(0.9433178, abs=1e-6))
    lo, hi = _wilson(0, 5)
    assert lo == pytest.approx(0.0, abs=1e-12)
    assert hi == pytest.approx(0.4344825, abs=1e-06)


def _records(steps: list[list[int]], values: dict[str, list[list[float]]]) -> list[dict]:
    """Per-step records from per-step lane lists and per-step per-lane values."""
    out = []
    for i, lanes in enumerate(steps):
        m = len(lanes)
        rec: dict = {"step": i, "robot": np.array(lanes, dtype=np.int64)}
        for name in TRACE_FLOATS:
            rec[name] = (
                np.array(values[name][i], dtype=np.float64) if name in values else (np.zeros(m))
            )
        rec["t"] = np.full(m, i * 0.01)
        rec["waypoint"] = np.array(values["waypoint"][i], dtype=np.int64)
        out.append(rec)
    return out


def _metrics(**cols: list) -> RunMetrics:
    n = len(next(iter(cols.values())))
    m = RunMetrics.empty(n)
    for name in METRIC_COLUMNS:
        if name in cols:
            getattr(m, name)[:] = cols[name]
        elif getattr(m, name).dtype == np.float64:
            getattr(m, name)[:] = 0.0
    return m


@pytest.fixture(scope="module")
def hand_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Three runs, known traces:

    run 0 (new): one 90° turn; steps waypoint 1,1,2,2,2,2; T 0,1,2,3,4,5; v 40,40,30,30,30,30.
        turn segment (waypoint 2): |T| 2,3,4,5 -> mean 3.5; |v − 40| = 10 -> 10. Arrived, 0.05 s.
    run 1 (new): same path; waypoint 1,2,2; T 0,−2,−4; v 40,20,30.
        segment: |T| 2,4 -> 3; |dv| 20,10 -> 15. Not arrived.
    run 2 (standard): two turns, +95° then −135°; waypoint 1,2,2,3,3,3,3; T 9,1,3,2,2,2,2;
        v 40 throughout. Turn 1 (95°): |T| 1,3 -> 2; turn 2 (135°): |T| 2,2,2,2 -> 2. Arrived.
    """
    path = str(tmp_path_factory.mktemp("hand") / "hand.mcap")
    wp = [[0, 0], [100, 0], [100, 100]]
    a = math.radians(95.0)
    p2 = np.array([[0.0, 0.0], [100.0, 0.0]])
    p2 = np.vstack([p2, p2[-1] + 100 * np.array([math.cos(a), math.sin(a)])])
    b = a - math.radians(135.0)
    p2 = np.vstack([p2, p2[-1] + 100 * np.array([math.cos(b), math.sin(b)])])
    infos_new = [run_info(0, 0, 0, wp), run_info(1, 0, 1, wp)]
    steps = [[0, 1], [0, 1], [0, 1], [0], [0], [0]]
    vals = {
        "waypoint": [[1, 1], [1, 2], [2, 2], [2], [2], [2]],
        "cross_track": [[0, 0], [1, -2], [2, -4], [3], [4], [5]],
        "v": [[40, 40], [40, 20], [30, 30], [30], [30], [30]],
    }
    met_new = _metrics(
        steps=[5, 2],
        arrived=[True, False],
        timed_out=[False, True],
        time_to_goal=[0.05, np.nan],
        mean_cross_track=[3.0, 3.0],
        max_cross_track=[5.0, 4.0],
        mean_velocity_error=[1.0, 2.0],
    )
    info_std = [
        run_info(
            2,
            1,
            0,
            p2,
            controller="standard",
            gain_names=["k1", "k2", "k3"],
            gains=[1.0, 2.0, 3.0],
            scenario="hand2",
        )
    ]
    steps2 = [[0]] * 7
    vals2 = {
        "waypoint": [[1], [2], [2], [3], [3], [3], [3]],
        "cross_track": [[9], [1], [3], [2], [2], [2], [2]],
        "v": [[40]] * 7,
    }
    met_std = _metrics(
        steps=[6],
        arrived=[True],
        timed_out=[False],
        time_to_goal=[0.06],
        mean_cross_track=[4.0],
        max_cross_track=[9.0],
        mean_velocity_error=[0.5],
    )
    write_hand_log(
        path,
        [
            (infos_new, _records(steps, vals), met_new, 0.01),
            (info_std, _records(steps2, vals2), met_std, 0.01),
        ],
    )
    return path


def test_turn_table_by_hand(hand_log: str) -> None:
    log = open_log(hand_log)
    table = analysis.turn_table(log.runs, log.legs(), bin_width=10.0)
    # the hand log's model is not ideal, so the tables name it (issue 13)
    assert table.columns == analysis.with_model_column(analysis.TURN_COLUMNS)
    rows = {(r["controller"], r["turn_lo"]): r for r in table.iter_rows(named=True)}
    assert set(rows) == {("new", 90.0), ("standard", 90.0), ("standard", 130.0)}

    new = rows[("new", 90.0)]
    assert new["turn_hi"] == 100.0
    assert (new["n_runs"], new["n_segments"], new["n_samples"]) == (2, 2, 6)  # first leg out
    assert new["mean_cross_track"] == pytest.approx(3.25)  # (3.5 + 3) / 2
    # two runs: too few for an interval (t_{.975,1} = 12.7 would reach below 0 mm)
    assert new["mean_cross_track_ci_low"] is None
    assert new["mean_cross_track_ci_high"] is None
    assert new["mean_velocity_error"] == pytest.approx(12.5)  # (10 + 15) / 2
    assert new["max_abs_cross_track"] == 5.0
    # [2,2,3,4,4,5] at 0.95·5 = 4.75, from the |T| histograms: within half a bin (2^-9)
    assert new["p95_abs_cross_track"] == pytest.approx(4.75, rel=2.0**-9)
    exact = turn_table_from_trace(log.runs, log.trace(), bin_width=10.0)
    assert exact.filter(pl.col("controller") == "new")["p95_abs_cross_track"].item() == 4.75
    assert exact.drop("p95_abs_cross_track").equals(table.drop("p95_abs_cross_track"))
    assert (new["n_arrived"], new["arrival_rate"]) == (1, 0.5)
    assert new["arrival_ci_low"] == pytest.approx(0.0945312, abs=1e-6)
    assert new["time_to_goal"] == pytest.approx(0.05)
    assert new["time_to_goal_ci_low"] is None  # one arrived run: no interval

    s95 = rows[("standard", 90.0)]  # the 95° turn: waypoint-2 steps only
    assert (s95["n_runs"], s95["n_samples"]) == (1, 2)
    assert s95["mean_cross_track"] == pytest.approx(2.0)
    assert s95["max_abs_cross_track"] == 3.0
    assert s95["mean_velocity_error"] == 0.0
    assert s95["mean_cross_track_ci_low"] is None
    s135 = rows[("standard", 130.0)]
    assert (s135["n_samples"], s135["mean_cross_track"]) == (4, pytest.approx(2.0))
    assert s135["time_to_goal"] == pytest.approx(0.06)


def test_intervals_respect_the_bounds() -> None:
    """Student-t over runs; a never-negative quantity whose t-interval would reach below 0 gets
    the log-scale interval x̄ ÷× exp(t s / (√n x̄)); fewer than 5 runs get none."""
    from scipy.stats import t

    df = pl.DataFrame(
        {
            "g": ["far from 0", "near 0", "signed", "four runs"],
            "n_runs": [10, 10, 10, 4],
            "n_arrived": [10, 10, 10, 4],
            "x": [5.0, 0.5, 0.5, 5.0],
            "x_sd": [1.0, 2.0, 2.0, 1.0],
            "x_min": [3.0, 0.0, -4.0, 3.0],
        },
        schema_overrides={"n_runs": pl.UInt32, "n_arrived": pl.UInt32},
    )
    out = analysis._finish(df, ["g", "x", "x_ci_low", "x_ci_high"], ["g"])
    rows = {r["g"]: r for r in out.iter_rows(named=True)}
    half = t.ppf(0.975, 9) * 1.0 / math.sqrt(10)
    assert rows["far from 0"]["x_ci_low"] == pytest.approx(5.0 - half, rel=1e-12)
    assert rows["far from 0"]["x_ci_high"] == pytest.approx(5.0 + half, rel=1e-12)
    factor = math.exp(t.ppf(0.975, 9) * 2.0 / math.sqrt(10) / 0.5)
    near = rows["near 0"]
    assert near["x_ci_low"] == pytest.approx(0.5 / factor, rel=1e-12)
    assert near["x_ci_high"] == pytest.approx(0.5 * factor, rel=1e-12)
    assert 0 < near["x_ci_low"] < 0.5 < near["x_ci_high"]
    signed = rows["signed"]  # a quantity that can be negative keeps the t-interval
    assert signed["x_ci_low"] == pytest.approx(0.5 - 2 * half, rel=1e-12)
    assert signed["x_ci_low"] < 0
    assert rows["four runs"]["x_ci_low"] is None
    assert rows["four runs"]["x_ci_high"] is None
    assert analysis.MIN_RUNS_FOR_INTERVAL == 5


def test_segments_are_averaged_per_run_first(tmp_path: Path) -> None:
    """A run with two turns in one bin counts once, as the mean of its two segment means."""
    path = str(tmp_path / "two.mcap")
    wp = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])  # two 90° turns
    infos = [run_info(0, 0, 0, wp)]
    turns = np.degrees(np.abs(infos[0]["turn_angles"]))
    assert ((turns >= 90) & (turns < 100)).all()
    vals = {  # turn 1: |T| 1 (one sample); turn 2: |T| 3,3,3 -> per-run mean (1 + 3)/2 = 2
        "waypoint": [[1], [2], [3], [3], [3]],
        "cross_track": [[0], [1], [3], [3], [3]],
        "v": [[40]] * 5,
    }
    write_hand_log(
        path,
        [
            (
                infos,
                _records([[0]] * 5, vals),
                _metrics(steps=[4], arrived=[True], timed_out=[False], time_to_goal=[0.04]),
                0.01,
            )
        ],
    )
    log = open_log(path)
    row = analysis.turn_table(log.runs, log.legs()).row(0, named=True)
    assert (row["n_runs"], row["n_segments"], row["n_samples"]) == (1, 2, 4)
    assert row["mean_cross_track"] == pytest.approx(2.0)  # not the pooled 10/4 = 2.5


def test_angular_effort_and_gain_sets_by_hand(tmp_path: Path) -> None:
    """Σ|Δω| per turn segment (the step into a segment counts for it), and a controller's gain
    sets are separate groups.

    Both runs: one 90° turn; waypoint 1,1,2,2; ω 0, 0.5, 0.2, 0.2.
    Turn segment (waypoint 2): |0.2 − 0.5| + |0.2 − 0.2| = 0.3 rad/s; first leg |0.5 − 0| = 0.5.
    Run 0 has gain set "default", run 1 "tuned" (and ω doubled: 0.6 per segment).
    """
    path = str(tmp_path / "effort.mcap")
    wp = [[0, 0], [100, 0], [100, 100]]
    infos = [
        run_info(0, 0, 0, wp, gain_set="default"),
        run_info(1, 0, 1, wp, gain_set="tuned", gains=[3.0, 4.0]),
    ]
    vals = {
        "waypoint": [[1, 1], [1, 1], [2, 2], [2, 2]],
        "omega": [[0.0, 0.0], [0.5, 1.0], [0.2, 0.4], [0.2, 0.4]],
        "v": [[40, 40]] * 4,
    }
    met = _metrics(
        steps=[3, 3],
        arrived=[True, True],
        timed_out=[False, False],
        time_to_goal=[0.03, 0.03],
        angular_effort=[0.8, 1.6],
    )
    write_hand_log(path, [(infos, _records([[0, 1]] * 4, vals), met, 0.01)])
    log = open_log(path)
    assert log.runs["gain_set"].to_list() == ["default", "tuned"]
    table = analysis.turn_table(log.runs, log.legs())
    got = {r["gain_set"]: r for r in table.iter_rows(named=True)}
    assert set(got) == {"default", "tuned"}
    assert got["default"]["n_runs"] == got["tuned"]["n_runs"] == 1
    assert got["default"]["angular_effort"] == pytest.approx(0.3)
    assert got["tuned"]["angular_effort"] == pytest.approx(0.6)
    # the segments plus the first leg add up to the run's Σ|Δω| (recomputed = logged)
    again = recompute_metrics(log.runs, log.trace())
    assert again["angular_effort"].to_list() == pytest.approx([0.8, 1.6])
    scen = analysis.scenario_table(log.runs)
    assert scen["gain_set"].to_list() == ["default", "tuned"]
    assert scen["angular_effort"].to_list() == pytest.approx([0.8, 1.6])


def test_scenario_table_by_hand(hand_log: str) -> None:
    log = open_log(hand_log)
    table = analysis.scenario_table(log.runs)
    assert table.columns == analysis.with_model_column(analysis.SCENARIO_COLUMNS)
    new = table.filter(pl.col("controller") == "new").row(0, named=True)
    assert (new["scenario"], new["n_runs"]) == ("hand", 2)
    assert new["mean_cross_track"] == 3.0
    assert new["mean_cross_track_ci_low"] is None  # two runs: too few for an interval
    assert new["mean_velocity_error"] == pytest.approx(1.5)
    assert new["max_cross_track"] == 5.0
    assert new["arrival_rate"] == 0.5
    assert new["time_to_goal"] == pytest.approx(0.05)


def test_aggregate_cli_writes_and_prints_the_tables(
    hand_log: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tables"
    assert main(["aggregate", hand_log, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3 complete runs from 1 log(s)" in printed
    assert "90-100" in printed
    assert "130-140" in printed
    turns = pl.read_parquet(out / "hand.turns.parquet")
    assert turns.equals(analysis.turn_table(open_log(hand_log).runs, open_log(hand_log).legs()))
    scen = pl.read_parquet(out / "hand.scenarios.parquet")
    assert scen["n_runs"].to_list() == [2, 1]
    md = (out / "hand.md").read_text()
    assert "| controller | gain_set | robot_model | turn_lo |" in md
    assert "active waypoint k+1" in md


def test_aggregate_of_two_logs_keeps_runs_apart(hand_log: str, tmp_path: Path, capsys) -> None:
    """The same log twice: every run counted twice (run ids are per file), same means."""
    out = tmp_path / "two"
    assert main(["aggregate", hand_log, hand_log, "--out", str(out)]) == 0
    turns = pl.read_parquet(out / "aggregate.turns.parquet")
    one = pl.read_parquet(out / "aggregate.scenarios.parquet")
    assert turns.filter(pl.col("controller") == "new")["n_runs"].item() == 4
    assert turns.filter(pl.col("controller") == "new")["mean_cross_track"].item() == 3.25
    assert one["n_runs"].to_list() == [4, 2]


def test_aggregate_cli_errors(tmp_path: Path, capsys) -> None:
    capsys.readouterr()
    assert main(["aggregate", str(tmp_path / "none.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
    for argv in (["aggregate"], ["aggregate", __file__, "--bin-width", "-3"]):
        with pytest.raises(SystemExit) as info:  # argparse's own errors: status 2, one line
            main(argv)
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1
        assert "wpsim aggregate: error:" in err


def test_bin_width_is_checked() -> None:
    runs = pl.DataFrame(schema={"run": pl.UInt32})
    with pytest.raises(ValueError, match="bin width"):
        analysis.segments(runs, bin_width=0.0)
