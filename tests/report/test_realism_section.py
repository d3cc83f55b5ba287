"""The report's section under a realistic robot (wpsim.report.sections.realism), from small
logs made with the real sweep and tuning machinery: its tables hold what the runs say, its text
follows from them, and without its inputs it names the commands that make them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wpsim.logs import open_log
from wpsim.paper import check_conclusion, table3
from wpsim.realism import REALISTIC
from wpsim.report.build import build
from wpsim.report.inputs import load_inputs
from wpsim.report.sections import SECTIONS, realism
from wpsim.sweep import SweepConfig, TunedGains, run_sweep
from wpsim.tune.run import TuneConfig, tune

from .conftest import TINY_SPEC


@pytest.fixture(scope="module")
def realism_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("realism-logs")
    out: dict[str, Path] = {}
    paper = SweepConfig(
        name="paper-realism",
        scenarios=("paper",),
        heading_offsets=(0.0, 1e-9),
        robot_models=("ideal", "realistic"),
        legs=(150.0,),
        pose_rate=0.0,
    )
    out["paper"] = Path(run_sweep(paper, d / "paper-realism.mcap").path)
    res = tune(
        TuneConfig(
            controller="new",
            evaluations=40,
            n_particles=20,
            validation_replicates=2,
            robot_model=REALISTIC,
            noise_replicates=2,
            require_arrival=False,
        )
    )
    written = res.write(d / "realism")
    out["tune"] = written["summary"]
    base = {
        "scenarios": ("random",),
        "controllers": ("standard", "new"),
        "seeds": (0, 1, 2),
        "spec": TINY_SPEC,
        "spec_name": "tiny",
        "robot_models": ("ideal", "realistic"),
        "trace": "none",
        "pose_rate": 0.0,
        "t_max": 40.0,
    }
    ideal_a = TunedGains("new", (1.0, 30.0), "ideal-tuning.json")
    rnd = SweepConfig(name="random-realism", tuned=(ideal_a,), **base)
    out["random"] = Path(run_sweep(rnd, d / "random-realism.mcap").path)
    real_a = TunedGains("new", tuple(res.a_gains.tolist()), str(written["summary"]))
    rt = SweepConfig(name="random-realism-rtuned", controllers=("new",), tuned=(real_a,), **{
        k: v for k, v in base.items() if k != "controllers"
    })  # fmt: skip
    out["rtuned"] = Path(run_sweep(rt, d / "random-realism-rtuned.mcap").path)
    return out


def _section(paths: list[Path], tmp_path: Path):
    built = build(paths, name="r", out_dir=tmp_path, performance_dir=tmp_path / "none")
    return next(s for s in built.report.sections if s.key == "realism")


def test_registered_after_peers() -> None:
    names = [m.__name__.rsplit(".", 1)[1] for m in SECTIONS]
    assert names.index("realism") == names.index("peers") + 1


def test_missing_without_realistic_runs(fixture_logs: dict[str, Path], tmp_path: Path) -> None:
    section = _section([fixture_logs["paper"]], tmp_path)
    assert section.missing
    assert "paper-realism.toml" in section.missing[0]
    assert "random-sharp-realism.toml" in section.missing[0]
    assert not section.tables


def test_realism_logs_stay_out_of_the_paper_sections(realism_logs: dict[str, Path]) -> None:
    inputs = load_inputs([realism_logs["paper"], realism_logs["random"], realism_logs["tune"]])
    assert inputs.runs.height == 0
    assert inputs.tunes == []  # the realistic tuning is not the paper's (fig. 5, robust)
    assert [t.controller for t in inputs.realism_tunes] == ["new"]
    assert inputs.realism is not None
    assert set(inputs.realism["robot_model"].unique()) == {"ideal", "realistic"}


@pytest.fixture(scope="module")
def section(realism_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    return _section(list(realism_logs.values()), tmp_path_factory.mktemp("report"))


def _table(section, key: str):
    return next(t for t in section.tables if t.key == key)


def test_table3_side_by_side_and_the_verdicts(section, realism_logs: dict[str, Path]) -> None:
    runs = open_log(realism_logs["paper"]).runs
    t = _table(section, "realism-table3")
    assert len(t.rows) == 8  # four trajectories x two controllers
    for model in ("ideal", "realistic"):
        ref = table3(runs.filter(pl.col("robot_model") == model))
        holds = check_conclusion(ref).holds
        said = [p for p in section.paragraphs if p.startswith(f"Under the {model} model")]
        assert len(said) == 1
        assert ("conclusion holds" in said[0]) == holds
    ideal = table3(runs.filter(pl.col("robot_model") == "ideal"))
    real = table3(runs.filter(pl.col("robot_model") == "realistic"))
    row = t.rows[0]
    i_ct, r_ct = ideal["mean_cross_track"][0], real["mean_cross_track"][0]
    assert row[2] == f"{i_ct:.2f}"
    assert row[3] == f"{r_ct:.2f}"
    assert row[4] == f"{r_ct / i_ct:.2f}×"


def test_wheel_accelerations_respect_the_limit(section) -> None:
    t = _table(section, "realism-wheel-acceleration")
    assert {r[2] for r in t.rows} == {"ideal", "realistic"}
    for r in t.rows:
        delivered_max = float(r[6])
        if r[2] == "realistic":
            assert delivered_max <= REALISTIC.wheel_accel_max + 0.1
        else:
            assert r[3] == r[5]  # ideal: delivered is commanded
    # the paper's laws chatter: their commanded accelerations pass the motors' limit
    assert max(float(r[4]) for r in t.rows) > REALISTIC.wheel_accel_max


def test_random_table_ratios_and_rankings(section, realism_logs: dict[str, Path]) -> None:
    t = _table(section, "realism-random")
    runs = open_log(realism_logs["random"]).runs
    std = runs.filter((pl.col("controller") == "standard") & (pl.col("gain_set") == "default"))
    i = std.filter(pl.col("robot_model") == "ideal")["mean_cross_track"].mean()
    r = std.filter(pl.col("robot_model") == "realistic")["mean_cross_track"].mean()
    row = next(x for x in t.rows if x[:3] == ("standard", "default", "realistic"))
    assert row[4] == f"{r:.2f}"
    assert row[9] == f"{r / i:.2f}×"
    labels = {x[1] for x in t.rows}
    assert labels == {"default", "tuned (ideal)", "tuned (realistic)"}
    # the realistic-tuned log adds its tuned runs only (not its default ones a second time)
    n_default = sum(int(x[3]) for x in t.rows if x[1] == "default")
    assert n_default == runs.filter(pl.col("gain_set") == "default").height
    assert any(p.startswith("Ranking by eq. 12 at default gains") for p in section.paragraphs)
    assert any(p.startswith("Degradation at default gains") for p in section.paragraphs)


def test_per_turn_table_and_cross_tuning(section) -> None:
    turn = _table(section, "realism-turn-angle")
    assert turn.rows
    for r in turn.rows:
        if r[3] != "–" and r[4] != "–" and float(r[3]) > 0:
            assert math.isclose(float(r[5].rstrip("×")), float(r[4]) / float(r[3]), abs_tol=0.02)
    cross = _table(section, "realism-tunings")
    got = {(r[1], r[3]) for r in cross.rows if r[0] == "new"}
    for label in ("default", "tuned (ideal)", "tuned (realistic)"):
        for model in ("ideal", "realistic"):
            assert (label, model) in got
    said = [p for p in section.paragraphs if p.startswith("new under the realistic model")]
    assert len(said) == 1
    row_i = next(r for r in cross.rows if r[1:4:2] == ("tuned (ideal)", "realistic"))
    row_t = next(r for r in cross.rows if r[1:4:2] == ("tuned (realistic)", "realistic"))
    both = float(row_t[4]) < float(row_i[4]) and float(row_t[5]) < float(row_i[5])
    assert ("better in both" in said[0]) == both or "neither" in said[0]


def test_gain_labels() -> None:
    runs = pl.DataFrame(
        {
            "controller": ["new", "new", "new", "new"],
            "gain_set": ["default", "tuned", "tuned", "default"],
            "gains": [[1.51, 45.84], [1.0, 30.0], [0.5, 20.0], [1.51, 45.84]],
            "log": ["a", "a", "b", "b"],
            "robot_model": ["ideal"] * 4,
        }
    )
    out = realism.gain_labels(runs, {"new": np.array([0.5, 20.0])})
    assert out["gains_label"].to_list() == ["default", "tuned (ideal)", "tuned (realistic)"]
    assert out["log"].to_list() == ["a", "a", "b"]
