"""The report's sections of issue 17: the sensitivity study of Table III and the comparison of
optimisers. Built from small logs made with the real machinery; every number they show is that
of wpsim.paper.sensitivity / wpsim.tune.compare on the same files; adding the sensitivity log
leaves Table III as it was."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import pytest

import wpsim.paper as paper
from wpsim import mainjob, paths
from wpsim.logs import read_runs
from wpsim.report import build as rb
from wpsim.report.build import build
from wpsim.report.inputs import load_inputs
from wpsim.report.sections import _steps
from wpsim.report.sections._tuned import tuning_algorithms
from wpsim.sweep import SweepConfig, run_sweep
from wpsim.tune.compare import AlgorithmComparison, Variant, compare_algorithms, read_comparison
from wpsim.tune.config import TuneConfig


def _table(page: str, key: str) -> list[list[str]]:
    m = re.search(rf'<table id="table-{re.escape(key)}">(.*?)</table>', page, re.S)
    assert m, f"no table {key!r} in the page"
    rows = re.findall(r"<tr>(.*?)</tr>", m.group(1), re.S)
    return [
        [html.unescape(c) for c in re.findall(r"<t[hd][^>]*>(.*?)</t[hd]>", r, re.S)] for r in rows
    ]


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("issue17")
    config = SweepConfig(
        name="table3-sensitivity",
        scenarios=("paper",),
        legs=(250.0, 500.0),
        tolerances=(5.0, 10.0),
        heading_offsets=(0.0, 1e-12, -1e-12, 1e-11, -1e-11, 1e-10, -1e-10, 1e-9, -1e-9),
        gains=tuple(
            (c, (paper.GAIN_READINGS["mm"][c], paper.GAIN_READINGS["m"][c]))
            for c in paper.CONTROLLERS
        ),
        t_max=130.0,
        trace=False,
        pose_rate=0.0,
    )
    out = {"sensitivity": Path(run_sweep(config, d / "table3-sensitivity.mcap").path)}
    base = TuneConfig(
        evaluations=40,
        n_particles=20,
        paths=(paths.turn(135.0, leg=100.0),),
        validation_replicates=2,
        require_arrival=False,
    )
    cmp = compare_algorithms(
        base, (Variant("mopso", 20), Variant("random", 20)), (0, 1), controllers=("new", "standard")
    )
    out["optimisers"] = cmp.write(d / "optimisers")
    return out


@pytest.fixture(scope="module")
def with_study(
    fixture_logs: dict[str, Path], study: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> rb.BuiltReport:
    out = tmp_path_factory.mktemp("report-issue17")
    return build(
        [*fixture_logs.values(), *study.values()],
        name="issue17",
        out_dir=out,
        performance_dir=out / "none",
    )


def test_the_sensitivity_log_is_kept_out_of_table3(
    fixture_logs: dict[str, Path], study: dict[str, Path], with_study: rb.BuiltReport, tmp_path
) -> None:
    inputs = load_inputs([*fixture_logs.values(), *study.values()])
    assert inputs.sensitivity is not None
    assert inputs.sensitivity.height == read_runs(study["sensitivity"]).height
    assert set(inputs.runs["log"].unique()) == {str(p) for p in fixture_logs.values()
                                                if p.suffix == ".mcap" and "tune" not in p.name
                                                and "robust" not in str(p)}  # fmt: skip
    assert not paper.several_settings(read_runs(fixture_logs["paper"]))
    assert paper.several_settings(read_runs(study["sensitivity"]))
    kinds = {f.path: f.kind for f in inputs.files}
    assert "sensitivity study" in kinds[str(study["sensitivity"])]
    assert kinds[str(study["optimisers"])] == "comparison of optimisers (JSON)"
    alone = build(list(fixture_logs.values()), name="alone", out_dir=tmp_path,
                  performance_dir=tmp_path / "none")  # fmt: skip
    page, base = with_study.html.read_text(), alone.html.read_text()
    assert _table(page, "table3") == _table(base, "table3")
    assert _table(page, "reductions") == _table(base, "reductions")
    n = read_runs(study["sensitivity"]).height
    assert f"(and {n} more of a sensitivity study of Table III)" in page


def test_the_sensitivity_section_shows_the_numbers_of_the_study(
    study: dict[str, Path], with_study: rb.BuiltReport
) -> None:
    s = paper.sensitivity(read_runs(study["sensitivity"]))
    page = with_study.html.read_text()
    best = _table(page, "sensitivity-best")
    header, body = best[0], best[1:]
    ranked = s.best(s.settings.height).unique(
        subset=["leg", "tolerance", "dt", "gains_read"], keep="first", maintain_order=True
    )
    top = ranked.row(0, named=True)
    assert body[0][header.index("factor")] == f"×{top['factor']:.2f}"
    assert body[0][header.index("within ×1.25")] == f"{top['within']} of 16"
    assert body[-1][0] == "wpsim's choices"
    default = s.setting(
        {"leg": 500.0, "tolerance": 10.0, "dt": 0.01, "spread": 1e-9, "gains_read": "mm"}
    )
    assert body[-1][header.index("factor")] == f"×{default['factor']:.2f}"
    numbers = _table(page, "sensitivity-numbers")[1:]
    near = s.closest_numbers()
    assert len(numbers) == near.height == 16
    assert [r[-1] for r in numbers] == ["yes" if m else "never" for m in near["matches"]]
    conclusion = _table(page, "sensitivity-conclusion")[1:]
    holds = [r for r in conclusion if r[0] == "gains read in"]
    for row in holds:
        part = s.settings.filter(s.settings["gains_read"] == row[1])
        assert row[3].startswith(f"{int(part['holds'].sum())} (")
    claims = _table(page, "sensitivity-claims")[1:]
    ok = s.claims().filter(s.claims()["all_arrived"])
    assert claims[0][2] == f"{ok['reduction_ct'].min():.1f}–{ok['reduction_ct'].max():.1f}"
    assert "sensitivity-fit" in with_study.report.figures()[0].stem or any(
        f.stem == "sensitivity-fit" for f in with_study.report.figures()
    )
    assert (with_study.html.parent / "figures" / "sensitivity-fit.png").exists()


def test_the_optimiser_section_shows_the_comparison(
    study: dict[str, Path], with_study: rb.BuiltReport
) -> None:
    cmp = read_comparison(study["optimisers"])
    rows = cmp.table()
    page = with_study.html.read_text()
    for ctrl in ("new", "standard"):
        shown = _table(page, f"optimisers-{ctrl}")
        header, body = shown[0], shown[1:]
        mine = [r for r in rows if r["controller"] == ctrl]
        assert [b[header.index("HV re-measured (mean ± sd)")] for b in body] == [
            f"{r['hv_mean']:.4f} ± {r['hv_sd']:.4f}" for r in mine
        ]
        assert [b[header.index("rank")] for b in body] == [str(r["rank"]) for r in mine]
        assert body[0][1].startswith("MOPSO (Coello Coello")
        assert body[1][0] == "random search, 40 samples"
    from wpsim.tune.config import DEFAULT_PARTICLES

    assert (
        f"wpsim tune</code> runs SMPSO (Nebro et al. 2009) with {DEFAULT_PARTICLES} particles"
        in page
    )


def test_without_the_new_inputs_the_sections_say_how_to_make_them(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    built = build(list(fixture_logs.values()), name="r", out_dir=tmp_path,
                  performance_dir=tmp_path / "none")  # fmt: skip
    by_key = {s.key: s for s in built.report.sections}
    assert "data/sweeps/table3-sensitivity.toml" in by_key["sensitivity"].missing[0]
    assert "--compare-algorithms" in by_key["optimisers"].missing[0]


def test_the_main_job_has_the_steps_the_sections_name() -> None:
    job = mainjob.MainJob.from_toml(mainjob.DEFAULT_FILE)
    sweep = job.step(_steps.SENSITIVITY)
    assert sweep.args[:2] == ("sweep", "data/sweeps/table3-sensitivity.toml")
    compare = job.step(_steps.COMPARE_OPTIMISERS)
    assert "--compare-algorithms" in compare.args
    from wpsim.report.jobs import main_job

    assert main_job().step(_steps.SENSITIVITY) == sweep.command.replace(" --force", "")
    report = job.report
    assert report is not None
    assert sweep.option("--out") in report.inputs
    assert compare.option("--out") + "/compare-algorithms.json" in report.inputs
    assert {_steps.SENSITIVITY, _steps.COMPARE_OPTIMISERS} <= set(report.after)


def test_tuned_gains_name_their_optimiser(tmp_path: Path) -> None:
    from types import SimpleNamespace

    summary = tmp_path / "tune-new-smpso-seed0.json"
    summary.write_text(json.dumps({"algorithm": "mopso", "n_particles": 100}))
    log = SimpleNamespace(
        path=str(tmp_path / "random.mcap"),
        metadata={"config_json": json.dumps({"tuned": [str(summary)]})},
    )
    assert tuning_algorithms([log], "x") == (
        "MOPSO (Coello Coello, Pulido & Lechuga 2004), 100 particles"
    )
    assert tuning_algorithms([], "x") == "x"
    bad = SimpleNamespace(path=log.path, metadata={"config_json": '{"tuned": ["/no/such"]}'})
    assert tuning_algorithms([bad], "fallback") == "fallback"


def test_a_comparison_table_needs_no_simulation() -> None:
    empty = AlgorithmComparison(runs=(), config={}, validation_replicates=1)
    assert empty.table() == []
