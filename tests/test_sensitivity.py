"""wpsim.paper's sensitivity study of Table III (issue 17): the gains read in metres, the
start-heading spreads, and :func:`wpsim.paper.sensitivity` against Table III computed the
ordinary way on the same runs; and the shipped sweep file."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import wpsim.paper as paper
from wpsim import paths
from wpsim.controllers import CrossTrack, Standard
from wpsim.logs import read_runs
from wpsim.robot import PAPER
from wpsim.sim import SimSettings, simulate
from wpsim.sweep import SweepConfig, run_sweep

ROOT = Path(__file__).resolve().parents[1]
CHATTER = (1e-12, 1e-11, 1e-10, 1e-9, 1e-8)


def test_gains_in_metres_follow_the_units_of_eq_6_and_eq_8() -> None:
    assert paper.gains_in_mm("standard", (0.03, 7.13, 7.02)) == pytest.approx(
        (0.03, 7.13e-6, 7.02e-3), rel=1e-15
    )
    assert paper.gains_in_mm("new", (1.51, 45.84)) == pytest.approx((1.51e-6, 0.04584), rel=1e-15)
    assert paper.GAIN_READINGS["mm"] == paper.PAPER_GAINS
    assert paper.gain_reading("new", (1.51, 45.84)) == "mm"
    assert paper.gain_reading("new", (1.51e-6, 0.04584)) == "m"
    assert paper.gain_reading("standard", (0.03, 7.13e-6, 7.02e-3)) == "m"
    assert paper.gain_reading("new", (1.5, 45.84)) is None
    with pytest.raises(ValueError, match="takes 2 gains"):
        paper.gains_in_mm("new", (1.0,))


@pytest.mark.parametrize(
    ("name", "ctrl", "gains"),
    [
        ("standard", Standard(), (0.03, 7.13, 7.02)),
        ("new", CrossTrack(), (1.51, 10.0)),
    ],
)
def test_a_robot_in_metres_with_gains_per_metre_is_the_robot_in_mm(name, ctrl, gains) -> None:
    """The conversion is the one the laws imply: the paper's robot and turn written in metres,
    with gains per metre, moves exactly as in mm with :func:`gains_in_mm` (lengths × 1000),
    until float rounding flips a waypoint switch (eq. 11) — here the whole run for eq. 6, the
    first leg for eq. 8."""
    metres = dataclasses.replace(
        PAPER, wheel_track=0.054, wheel_diameter=0.040, v_ref=0.040, v_max=0.080
    )
    a = simulate(
        [paths.turn(135.0, leg=0.5)],
        ctrl,
        np.array([gains]),
        robot=metres,
        settings=SimSettings(tolerance=0.01),
        trace=True,
    )
    b = simulate(
        [paths.turn(135.0, leg=500.0)],
        ctrl,
        np.array([paper.gains_in_mm(name, gains)]),
        robot=PAPER,
        settings=SimSettings(tolerance=10.0),
        trace=True,
    )
    ta, tb = a.trace.to_polars(), b.trace.to_polars()
    first = (ta["waypoint"] == 1).to_numpy() & (tb["waypoint"].head(ta.height) == 1).to_numpy()
    n = int(np.argmin(first)) if not first.all() else ta.height
    assert n > 1000
    for col, scale in (("x", 1e3), ("y", 1e3), ("v", 1e3), ("omega", 1.0), ("cross_track", 1e3)):
        np.testing.assert_allclose(
            ta[col].to_numpy()[:n] * scale, tb[col].to_numpy()[:n], rtol=1e-9, atol=1e-9
        )
    if name == "standard":
        ra, rb = a.run.row(0), b.run.row(0)
        assert ra["steps"] == rb["steps"]
        assert 1e3 * ra["mean_cross_track"] == pytest.approx(rb["mean_cross_track"], rel=1e-9)
        assert 1e3 * ra["mean_velocity_error"] == pytest.approx(rb["mean_velocity_error"], rel=1e-9)


def test_spread_levels_and_their_starts() -> None:
    nine = paper.heading_offsets(8)  # the starts of the main Table III
    assert paper.spread_levels(nine) == [0.0, 1e-9]
    assert paper.in_spread(nine, 1e-9).all()
    assert paper.in_spread(nine, 0.0).tolist() == [True] + [False] * 8
    many = np.array([0.0, *[s * m for m in 10.0 ** np.arange(-12, 0) for s in (1, -1)]])
    levels = paper.spread_levels(many)
    assert levels == [0.0, *[float(f"{v:.3g}") for v in 10.0 ** np.arange(-9, 0)]]
    pick = paper.in_spread(many, 1e-3)
    assert sorted(np.abs(many[pick]).tolist()) == pytest.approx(
        [0.0, 1e-6, 1e-6, 1e-5, 1e-5, 1e-4, 1e-4, 1e-3, 1e-3]
    )
    # a spread needs both signs of its four decades and the unperturbed start
    assert paper.spread_levels(np.array([1e-9, -1e-9, 1e-10, -1e-10])) == []
    assert paper.spread_levels(np.array([0.0, 1e-9, 1e-10, 1e-11, 1e-12])) == [0.0]
    # offsets read back from a start heading h0 + offset keep 3 digits
    h0 = 0.7
    assert paper.spread_levels((h0 + nine) - h0) == [0.0, 1e-9]


@pytest.fixture(scope="module")
def box(tmp_path_factory: pytest.TempPathFactory) -> pl.DataFrame:
    """A small box: 2 legs × 2 tolerances × 1 dt × 11 starts × both readings of the gains."""
    config = SweepConfig(
        scenarios=("paper",),
        legs=(250.0, 500.0),
        tolerances=(5.0, 10.0),
        heading_offsets=(0.0, *[s * m for m in CHATTER for s in (1, -1)]),
        gains=tuple(
            (c, (paper.GAIN_READINGS["mm"][c], paper.GAIN_READINGS["m"][c]))
            for c in paper.CONTROLLERS
        ),
        t_max=130.0,
        trace=False,
        pose_rate=0.0,
    )
    out = tmp_path_factory.mktemp("box") / "box.mcap"
    run_sweep(config, out)
    return read_runs(out)


def _cell_runs(runs: pl.DataFrame, leg: float, tol: float, reading: str, spread: float):
    part = paper.sensitivity_runs(runs)
    keep = paper.in_spread(part["heading_offset"].to_numpy(), spread)
    return part.filter(
        pl.Series(keep)
        & (pl.col("leg").is_null() | (pl.col("leg") == leg))
        & (pl.col("tolerance") == tol)
        & (pl.col("gains_read") == reading)
    )


def test_sensitivity_runs_know_each_runs_choices(box: pl.DataFrame) -> None:
    part = paper.sensitivity_runs(box)
    assert part.height == box.height
    turns = part.filter(pl.col("scenario") != "complex")
    assert sorted(turns["leg"].unique().to_list()) == [250.0, 500.0]
    assert (turns["path_length"] == 2 * turns["leg"]).all()
    assert (
        part.filter(pl.col("scenario") == "complex")["leg"].null_count()
        == 1 * part.filter(pl.col("scenario") == "complex").height
    )
    assert sorted(part["gains_read"].unique().to_list()) == ["m", "mm"]
    assert sorted(set(np.abs(part["heading_offset"].to_numpy()).tolist())) == [0.0, *CHATTER]


def test_every_setting_is_table3_of_its_runs(box: pl.DataFrame) -> None:
    """Each setting's 16 numbers, fit, verdict and reductions are those of Table III
    (:func:`wpsim.paper.table3`, :func:`wpsim.paper.check_conclusion`) of its runs."""
    s = paper.sensitivity(box)
    assert s.axes == {
        "leg": (250.0, 500.0),
        "tolerance": (5.0, 10.0),
        "dt": (0.01,),
        "spread": (0.0, 1e-9, 1e-8),
        "gains_read": ("m", "mm"),
    }
    assert s.settings.height == 2 * 2 * 1 * 3 * 2
    for row in s.settings.iter_rows(named=True):
        runs = _cell_runs(box, row["leg"], row["tolerance"], row["gains_read"], row["spread"])
        t = paper.table3(runs)
        assert t.height == 8
        cells = s.cell_table(row)
        want = pl.concat(
            [
                t.select("scenario", "controller", pl.lit(m).alias("metric"), pl.col(m).alias("v"))
                for m in paper.METRICS
            ]
        )
        got = cells.join(want, on=["scenario", "controller", "metric"])
        assert got.height == 16
        np.testing.assert_allclose(got["value"], got["v"], rtol=1e-12)
        ratios = np.log(cells["value"].to_numpy() / cells["paper"].to_numpy())
        assert row["residual"] == pytest.approx(math.sqrt(np.mean(ratios**2)), rel=1e-12)
        assert row["within"] == int((np.abs(ratios) <= math.log(paper.MATCH_FACTOR)).sum())
        verdict = paper.check_conclusion(t)
        assert row["holds"] == verdict.holds
        assert row["reduction_ct"] == pytest.approx(
            verdict.reduction("complex", "mean_cross_track"), rel=1e-12
        )
        assert row["reduction_ve"] == pytest.approx(
            verdict.reduction("complex", "mean_velocity_error"), rel=1e-12
        )
        assert row["all_arrived"] == bool(t["n_arrived"].sum() == t["n_runs"].sum())
        assert row["n_runs"] == t["n_runs"].sum()


def test_the_complex_trajectory_is_shared_by_every_leg(box: pl.DataFrame) -> None:
    s = paper.sensitivity(box)
    cx = s.numbers.filter(pl.col("scenario") == "complex")
    per = cx.group_by("controller", "metric", "tolerance", "dt", "spread", "gains_read").agg(
        pl.col("value").n_unique().alias("k"), pl.col("leg").n_unique().alias("legs")
    )
    assert (per["k"] == 1).all()
    assert (per["legs"] == 2).all()


def test_summaries_are_those_of_the_settings(box: pl.DataFrame) -> None:
    s = paper.sensitivity(box)
    ok = s.settings.filter(pl.col("all_arrived"))
    best = s.best(3)
    assert best["residual"].to_list() == sorted(ok["residual"].to_list())[:3]
    near = s.closest_numbers()
    assert near.height == 16
    nums = s.numbers.join(ok.select(paper.SETTING_AXES), on=list(paper.SETTING_AXES), how="semi")
    for r in near.iter_rows(named=True):
        mine = nums.filter(
            (pl.col("scenario") == r["scenario"])
            & (pl.col("controller") == r["controller"])
            & (pl.col("metric") == r["metric"])
        )
        assert abs(math.log(r["ratio"])) == pytest.approx(mine["log_ratio"].abs().min(), rel=1e-12)
        assert r["box_min"] == mine["value"].min()
        assert r["matches"] == (abs(math.log(r["ratio"])) <= math.log(paper.MATCH_FACTOR))
    claims = s.claims()
    assert claims.height == s.settings.height // 2  # the leg does not touch the complex trajectory
    d = claims.row(0, named=True)
    assert d["distance"] == pytest.approx(
        math.hypot(d["reduction_ct"] - 19.5, d["reduction_ve"] - 11.0)
    )
    assert claims["distance"].is_sorted()
    by_axis = s.conclusion_by_axis()
    for axis in paper.SETTING_AXES:
        part = by_axis.filter(pl.col("axis") == axis)
        assert part["settings"].sum() == s.settings.height
        assert part["holds"].sum() == s.settings["holds"].sum()
    fails = s.failing_comparisons()
    assert fails["fails"].sum() == (~s.comparisons["new_lower"]).sum()


def test_the_setting_of_the_main_table_is_the_main_table(box: pl.DataFrame) -> None:
    """wpsim's own choices (leg 500 mm, d_T 10 mm, dt 10 ms, the 9 starts of the paper sweep,
    the gains in mm) pick out Table III as the report shows it."""
    from wpsim import defaults

    s = paper.sensitivity(box)
    row = s.setting(
        {
            "leg": defaults.TURN_LEG,
            "tolerance": defaults.TOLERANCE,
            "dt": defaults.DT,
            "spread": paper.OFFSET_RANGE[1],
            "gains_read": "mm",
        }
    )
    assert row is not None
    part = paper.sensitivity_runs(box)
    main = part.filter(
        (pl.col("leg").is_null() | (pl.col("leg") == 500.0))
        & (pl.col("tolerance") == 10.0)
        & (pl.col("gains_read") == "mm")
        & (pl.col("heading_offset").abs() <= 1e-9)
    )
    t = paper.table3(main)
    assert t["n_runs"].to_list() == [9] * 8
    cells = s.cell_table(row)
    for m in paper.METRICS:
        got = cells.filter(pl.col("metric") == m)["value"].to_numpy()
        np.testing.assert_allclose(got, t[m].to_numpy(), rtol=1e-12)
    assert paper.check_conclusion(t).holds == row["holds"]
    assert (
        s.setting({"leg": 1.0, "tolerance": 10.0, "dt": 0.01, "spread": 0.0, "gains_read": "m"})
        is None
    )
    with pytest.raises(ValueError, match="missing leg"):
        s.setting({"tolerance": 10.0})


def test_no_runs_of_the_paper_is_an_error() -> None:
    from wpsim.logs import RUNS_SCHEMA

    with pytest.raises(ValueError, match="no runs of Table III"):
        paper.sensitivity(pl.DataFrame(schema=RUNS_SCHEMA))


def test_the_shipped_sweep_file() -> None:
    """data/sweeps/table3-sensitivity.toml spans the box of issue 17 with both readings of the
    paper's gains, metrics only."""
    config = SweepConfig.from_toml(ROOT / "data" / "sweeps" / "table3-sensitivity.toml")
    assert config.scenarios == ("paper",)
    assert (min(config.legs), max(config.legs)) == (100.0, 1000.0)
    assert (min(config.tolerances), max(config.tolerances)) == (1.0, 30.0)
    assert (min(config.dts), max(config.dts)) == (0.001, 0.02)
    assert paper.spread_levels(np.array(config.heading_offsets))[:2] == [0.0, 1e-9]
    assert config.trace == "none"
    assert config.pose_rate == 0.0
    for c in paper.CONTROLLERS:
        readings = {paper.gain_reading(c, g) for _, g in config.gain_sets(c)}
        assert readings == {"mm", "m"}
    assert config.n_runs == 22 * 4 * 5 * 6 * 25
