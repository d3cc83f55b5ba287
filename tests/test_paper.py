"""The Table III reproduction (wpsim.paper) and ``wpsim paper``."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal

import wpsim.paper as paper
from wpsim import paths
from wpsim.cli import main
from wpsim.controllers import CrossTrack, Standard, get
from wpsim.errors import Pose
from wpsim.robot import PAPER
from wpsim.sim import SimSettings, simulate

CONTROLLERS = {"standard": Standard(), "new": CrossTrack()}


@pytest.fixture(scope="module")
def rep() -> paper.Reproduction:
    return paper.reproduce_table3(dts=(0.01,), perturbations=2)


# --------------------------------------------------------------------------- reproduction


def test_table_has_eight_rows_in_table_order(rep: paper.Reproduction) -> None:
    t = rep.table
    assert t.height == 8
    names = [p.name for p in paths.paper_scenarios()]
    assert t["scenario"].to_list() == [n for n in names for _ in range(2)]
    assert t["controller"].to_list() == ["standard", "new"] * 4
    assert t["label"].to_list()[::2] == ["π/4", "π/2", "3π/4", "complex"]
    assert (t["n_runs"] == 3).all()
    assert rep.runs_per_cell == 3
    assert rep.runs.height == 8 * 3


def test_default_leg_gives_the_paper_scenarios() -> None:
    for ours, ref in zip(paper.scenarios(), paths.paper_scenarios(), strict=True):
        assert ours.name == ref.name
        np.testing.assert_array_equal(ours.waypoints, ref.waypoints)


def test_nominal_values_equal_simulate(rep: paper.Reproduction) -> None:
    """The unperturbed runs are plain simulate() calls with the paper's gains and defaults."""
    scen = paths.paper_scenarios()
    for name, ctrl in CONTROLLERS.items():
        res = simulate(scen, ctrl, paper.PAPER_GAINS[name], settings=SimSettings(dt=0.01))
        rows = rep.table.filter(pl.col("controller") == name)
        assert rows["scenario"].to_list() == [p.name for p in scen]
        for metric in paper.METRICS:
            got = rows[f"{metric}_nominal"].to_numpy()
            np.testing.assert_array_equal(got, getattr(res.run, metric))


def test_perturbed_run_equals_simulate(rep: paper.Reproduction) -> None:
    """A perturbed run is simulate() from the start heading plus the offset."""
    offset = rep.offsets[2]
    assert offset != 0.0
    poly = paths.turn(45.0)
    start = Pose(np.array([0.0]), np.array([0.0]), np.array([0.0 + offset]))
    res = simulate(poly, CrossTrack(), paper.PAPER_GAINS["new"], start=start)
    row = rep.runs.filter(
        (pl.col("scenario") == "turn-45")
        & (pl.col("controller") == "new")
        & (pl.col("heading_offset") == offset)
    )
    assert row.height == 1
    for metric in paper.METRICS:
        assert row[metric][0] == getattr(res.run, metric)[0]


def test_aggregates_are_those_of_the_runs(rep: paper.Reproduction) -> None:
    for r in rep.table.iter_rows(named=True):
        runs = rep.runs.filter(
            (pl.col("scenario") == r["scenario"]) & (pl.col("controller") == r["controller"])
        )
        assert runs.height == r["n_runs"]
        assert r["n_arrived"] == runs["arrived"].sum()
        for m in paper.METRICS:
            vals = runs[m].to_numpy()
            assert r[m] == pytest.approx(vals.mean(), rel=1e-12)
            assert (r[f"{m}_min"], r[f"{m}_max"]) == (vals.min(), vals.max())
            assert r[f"{m}_min"] <= r[m] <= r[f"{m}_max"]
            paper_value = paper.PAPER_TABLE3[r["scenario"]][r["controller"]]
            assert r[f"paper_{m}"] == paper_value[list(paper.METRICS).index(m)]


def test_one_table3_for_simulated_and_logged_runs(rep: paper.Reproduction) -> None:
    """reproduce_table3's table is table3 of its runs plus its own columns; table3 leaves out
    other scenarios and controllers and keeps Table III's order whatever the runs' order."""
    shared = paper.table3(rep.runs)
    assert_frame_equal(shared, rep.table.select(shared.columns), check_exact=True)
    extra = rep.runs.with_columns(pl.lit("stanley").alias("controller")).head(5)
    other = pl.concat([rep.runs.reverse(), extra, rep.runs.with_columns(scenario=pl.lit("x"))])
    for seed in range(3):  # the same runs in another order: the same bits (wpsim.ordered)
        again = paper.table3(other.sample(fraction=1.0, shuffle=True, seed=seed))
        assert_frame_equal(again, shared, check_exact=True)


def test_verdict_is_that_of_the_table(rep: paper.Reproduction) -> None:
    t = rep.table
    std, new = t.filter(pl.col("controller") == "standard"), t.filter(pl.col("controller") == "new")
    expected = all((new[m] < std[m]).all() for m in paper.METRICS)
    assert rep.verdict.holds is expected
    assert len(rep.verdict.comparisons) == 8


def test_the_papers_headline_holds_at_the_defaults() -> None:
    """The paper's conclusion, from simulate() and the trace alone (not wpsim.paper): on each of
    the four trajectories of Table III, at wpsim's defaults (dt = 10 ms, d_T = 10 mm, the
    paper's robot and gains), the new controller has the lower eq. 12 (mean |T|) and the lower
    eq. 13 (mean |v − v_r|); both arrive. Each metric is also recomputed from its definition
    on the trace, Σ_{i=0}^{n} |·| / n."""
    scenarios = paths.paper_scenarios()
    assert [p.name for p in scenarios] == ["turn-45", "turn-90", "turn-135", "complex"]
    values = {}
    for name in ("standard", "new"):
        res = simulate(scenarios, get(name), trace=True)
        assert res.trace is not None
        assert res.run.arrived.all(), name
        eq12, eq13 = [], []
        for j in range(len(scenarios)):
            tr = res.trace.for_robot(j)
            n = int(res.run.steps[j])
            eq12.append(np.abs(tr["cross_track"]).sum() / n)
            eq13.append(np.abs(tr["v"] - PAPER.v_ref).sum() / n)
        np.testing.assert_allclose(eq12, res.run.mean_cross_track, rtol=1e-12)
        np.testing.assert_allclose(eq13, res.run.mean_velocity_error, rtol=1e-12)
        values[name] = (np.array(eq12), np.array(eq13))
    for metric, (new, std) in zip(
        ("eq. 12", "eq. 13"), zip(values["new"], values["standard"], strict=True), strict=True
    ):
        for scenario, a, b in zip(scenarios, new, std, strict=True):
            assert a < b, f"{metric} on {scenario.name}: new {a:.4g} >= standard {b:.4g}"


def test_settings_are_recorded(rep: paper.Reproduction) -> None:
    assert rep.dts == (0.01,)
    assert rep.settings.dt == 0.01
    assert rep.leg == 500.0
    assert rep.gains["new"] == {"k1": 1.51, "k2": 45.84}
    assert rep.gains["standard"] == {"k1": 0.03, "k2": 7.13, "k3": 7.02}
    length = {p.name: p.length for p in paths.paper_scenarios()}
    for name, t_max in rep.t_max.items():
        assert t_max == pytest.approx(3.0 * length[name] / 40.0 + 20.0)


def test_heading_offsets() -> None:
    off = paper.heading_offsets(8)
    assert off.shape == (9,)
    assert off[0] == 0.0
    np.testing.assert_allclose(np.sort(np.abs(off[1:])), np.repeat([1e-12, 1e-11, 1e-10, 1e-9], 2))
    assert off[1:].sum() == pytest.approx(0.0, abs=1e-24)  # symmetric
    assert np.unique(off).size == 9
    assert paper.heading_offsets(0).tolist() == [0.0]
    assert paper.heading_offsets(3).shape == (4,)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dts": ()},
        {"dts": (0.01, -0.01)},
        {"dts": (0.01, float("nan"))},
        {"perturbations": -1},
        {"perturbations": 1.5},
        {"leg": 0.0},
        {"settings": SimSettings(), "dts": (0.0,)},
    ],
)
def test_bad_arguments_raise_before_simulating(
    kwargs: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_simulation(*args: object, **kw: object) -> None:
        raise AssertionError("simulated before checking the arguments")

    monkeypatch.setattr(paper, "simulate", no_simulation)
    with pytest.raises(ValueError):  # noqa: PT011 - each case has its own message
        paper.reproduce_table3(**kwargs)


# --------------------------------------------------------------------------- verdict


def _table(cells: dict[str, dict[str, tuple[float, float, float]]]) -> pl.DataFrame:
    """A hand-made table: scenario -> controller -> (value, half range) for both metrics
    (cross-track value, velocity value, half range)."""
    rows = []
    for scenario, by_ctrl in cells.items():
        for controller, (ct, ve, half) in by_ctrl.items():
            rows.append(
                {
                    "scenario": scenario,
                    "controller": controller,
                    "mean_cross_track": ct,
                    "mean_cross_track_min": ct - half,
                    "mean_cross_track_max": ct + half,
                    "mean_velocity_error": ve,
                    "mean_velocity_error_min": ve - half,
                    "mean_velocity_error_max": ve + half,
                }
            )
    return pl.DataFrame(rows)


def test_verdict_holds_and_is_robust() -> None:
    t = _table(
        {
            "turn-45": {"standard": (3.0, 5.0, 0.1), "new": (1.0, 1.0, 0.1)},
            "complex": {"standard": (10.0, 8.0, 0.1), "new": (8.0, 6.0, 0.1)},
        }
    )
    v = paper.check_conclusion(t)
    assert v.holds
    assert v.robust
    assert v.failures == ()
    assert v.reduction("complex", "mean_cross_track") == pytest.approx(20.0)
    assert v.reduction("complex", "mean_velocity_error") == pytest.approx(25.0)
    text = "\n".join(v.lines())
    assert "REPRODUCED" in text
    assert "NOT REPRODUCED" not in text
    assert "cross-track 20.0 %" in text
    assert "velocity 25.0 %" in text
    assert "19.5 %" in text  # the paper's claim, and from its Table III
    assert "11.4 % from its Table III" in text


def test_verdict_fails_when_new_is_worse_somewhere() -> None:
    t = _table(
        {
            "turn-45": {"standard": (3.0, 5.0, 0.1), "new": (1.0, 1.0, 0.1)},
            "turn-90": {"standard": (3.0, 5.0, 0.1), "new": (1.0, 5.5, 0.1)},
        }
    )
    v = paper.check_conclusion(t)
    assert not v.holds
    assert not v.robust
    assert [(c.scenario, c.metric) for c in v.failures] == [("turn-90", "mean_velocity_error")]
    (fail,) = v.failures
    assert (fail.standard, fail.new) == (5.0, 5.5)
    text = "\n".join(v.lines())
    assert "NOT REPRODUCED" in text
    assert "new 5.5" in text
    assert "standard 5" in text
    assert v.reduction("complex", "mean_cross_track") is None


def test_verdict_holds_on_means_but_ranges_overlap() -> None:
    t = _table({"turn-135": {"standard": (3.0, 5.0, 0.5), "new": (2.8, 3.0, 0.5)}})
    v = paper.check_conclusion(t)
    assert v.holds
    assert not v.robust
    assert [c.metric for c in v.overlaps] == ["mean_cross_track"]
    assert "overlap" in "\n".join(v.lines())


def test_verdict_ties_do_not_count_as_lower() -> None:
    t = _table({"turn-45": {"standard": (2.0, 2.0, 0.0), "new": (2.0, 1.0, 0.0)}})
    assert not paper.check_conclusion(t).holds


def test_verdict_needs_the_columns() -> None:
    t = _table({"turn-45": {"standard": (2.0, 2.0, 0.0), "new": (1.0, 1.0, 0.0)}})
    with pytest.raises(ValueError, match="mean_velocity_error_max"):
        paper.check_conclusion(t.drop("mean_velocity_error_max"))


def test_verdict_notes_timeouts() -> None:
    t = _table({"turn-45": {"standard": (2.0, 2.0, 0.0), "new": (1.0, 1.0, 0.0)}})
    t = t.with_columns(n_runs=pl.lit(3), n_arrived=pl.Series([3, 2]))
    v = paper.check_conclusion(t)
    assert not v.all_arrived
    assert "timed out" in "\n".join(v.lines())


# --------------------------------------------------------------------------- command


def test_paper_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["paper", "--dt", "0.04,0.02", "--perturbations", "1", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    assert len(doc["table"]) == 8
    assert doc["settings"]["dt"] == [0.04, 0.02]
    assert doc["settings"]["runs_per_cell"] == 4
    assert all(row["n_runs"] == 4 for row in doc["table"])
    assert len(doc["by_dt"]) == 16
    assert doc["verdict"]["holds"] == all(c["new_lower"] for c in doc["verdict"]["comparisons"])
    assert set(doc["verdict"]["complex_reduction_percent"]["paper_claim"].values()) == {19.5, 11.0}
    # The same numbers as the library gives for the same settings.
    lib = paper.reproduce_table3(dts=(0.04, 0.02), perturbations=1)
    for row, ref in zip(doc["table"], lib.table.iter_rows(named=True), strict=True):
        for m in paper.METRICS:  # the runs are equal; a mean may differ in its last bit
            assert row[m] == pytest.approx(ref[m], rel=1e-12)
            assert (row[f"{m}_min"], row[f"{m}_max"]) == (ref[f"{m}_min"], ref[f"{m}_max"])


def test_paper_command_text(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["paper", "--dt", "0.02", "--perturbations", "0", "--tolerance", "8"])
    out, err = capsys.readouterr()
    assert code == 0, err
    for needle in (
        "dt: 0.02 s",
        "tolerance d_T: 8 mm",
        "turn legs: 500 mm",
        "integrator: euler",
        "t_max: auto",
        "eq. 12 mean cross-track error, mm",
        "eq. 13 mean velocity error, mm/s",
        "Paper's conclusion",
        "Complex trajectory, reduction",
    ):
        assert needle in out
    # every paper value appears in its row
    for scenario, label in paper.PAPER_LABELS.items():
        for controller in ("standard", "new"):
            line = next(ln for ln in out.splitlines() if ln.split()[:2] == [label, controller])
            ct, ve = paper.PAPER_TABLE3[scenario][controller]
            assert f"{ct:.2f}" in line
            assert f"{ve:.2f}" in line


def test_paper_command_markdown(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["paper", "--dt", "0.02", "--perturbations", "0", "--markdown"])
    out, _ = capsys.readouterr()
    assert code == 0
    table_rows = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert len(table_rows) == 1 + 8


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--perturbations", "-1"], "--perturbations"),
        (["--perturbations", "x"], "--perturbations"),
        (["--dt", "0.01,0"], "--dt"),
        (["--dt", "0.01,"], "--dt"),
        (["--tolerance", "-1"], "--tolerance"),
        (["--leg", "0"], "--leg"),
        (["--json", "--markdown"], "--markdown"),
    ],
)
def test_paper_command_bad_input(
    argv: list[str],
    needle: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_simulation(*args: object, **kw: object) -> None:
        raise AssertionError("simulated before checking the arguments")

    monkeypatch.setattr(paper, "simulate", no_simulation)
    try:
        code = main(["paper", *argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1
    assert "Traceback" not in err
    assert needle in err
