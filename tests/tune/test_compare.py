"""wpsim.tune.compare and ``wpsim tune --compare-algorithms`` / ``--preset``: the variants, the
scores (hypervolume and IGD in one normalisation per controller), the JSON file and the
command line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from wpsim import paths
from wpsim.cli import main
from wpsim.commands.tune import configs_from_args
from wpsim.tune.compare import (
    DEFAULT_VARIANTS,
    HV_REFERENCE,
    KIND,
    AlgorithmComparison,
    AlgorithmRun,
    Variant,
    compare_algorithms,
    parse_variants,
    read_comparison,
)
from wpsim.tune.config import DEFAULT_PARTICLES, TUNING_PRESETS, TuneConfig, TuneKeys
from wpsim.tune.indicators import hypervolume_2d, igd, non_dominated_mask
from wpsim.tune.mopso import ALGORITHM_LABELS, ALGORITHMS, DEFAULT_ALGORITHM
from wpsim.tune.run import remeasure_front, tune

SHORT = paths.turn(135.0, leg=100.0)


def test_every_algorithm_has_a_label_naming_its_paper() -> None:
    assert set(ALGORITHM_LABELS) == set(ALGORITHMS)
    assert "Coello Coello" in ALGORITHM_LABELS["mopso"]
    assert "Nebro" in ALGORITHM_LABELS["smpso"]
    assert ALGORITHM_LABELS["random"].startswith("random search")


def test_variants() -> None:
    assert parse_variants("mopso:100,smpso:1000,random") == (
        Variant("mopso", 100),
        Variant("smpso", 1000),
        Variant("random", 100),
    )
    assert parse_variants("omopso", particles=7) == (Variant("omopso", 7),)
    assert Variant(DEFAULT_ALGORITHM, DEFAULT_PARTICLES).is_default
    assert not Variant("mopso", DEFAULT_PARTICLES).is_default
    assert [v.algorithm for v in DEFAULT_VARIANTS] == [
        "mopso",
        "omopso",
        "smpso",
        "smpso",
        "random",
    ]
    for text, message in [
        ("pso", "unknown algorithm 'pso'"),
        ("mopso:x", "whole number"),
        ("mopso:0", "particles must be >= 1"),
        ("mopso,,smpso", "empty items"),
        ("mopso:10,mopso:10", "listed twice"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_variants(text)


def _run(controller: str, variant: Variant, seed: int, F: np.ndarray) -> AlgorithmRun:
    F = np.asarray(F, dtype=np.float64)
    return AlgorithmRun(
        controller, variant, seed, 100, 3, np.zeros((F.shape[0], 2)), F * 0.9, F, 1.5
    )


def test_scores_by_hand() -> None:
    """Two variants × two seeds of one controller: hypervolume and IGD after min-max
    normalisation over the non-dominated union of the re-measured fronts."""
    a, b = Variant("mopso", 10), Variant("random", 10)
    fronts = {
        (a, 0): [[1.0, 4.0], [2.0, 2.0], [4.0, 1.0]],
        (a, 1): [[1.0, 5.0], [3.0, 2.0]],
        (b, 0): [[2.0, 5.0], [6.0, 3.0], [np.nan, 1.0]],
        (b, 1): [[8.0, 8.0]],
    }
    cmp = AlgorithmComparison(
        runs=tuple(_run("new", v, s, F) for (v, s), F in fronts.items()),
        config={},
        validation_replicates=4,
    )
    union = np.array([r for F in fronts.values() for r in F if np.isfinite(r).all()])
    ref = union[non_dominated_mask(union)]
    lo, span = ref.min(axis=0), ref.max(axis=0) - ref.min(axis=0)
    table = cmp.table()
    assert [(r["algorithm"], r["seeds"]) for r in table] == [("mopso", [0, 1]), ("random", [0, 1])]
    for row, v in zip(table, (a, b), strict=True):
        want = [
            hypervolume_2d((np.array(fronts[(v, s)]) - lo) / span, HV_REFERENCE) for s in (0, 1)
        ]
        assert row["hv"] == pytest.approx(want, rel=1e-12)
        assert row["hv_mean"] == pytest.approx(np.mean(want))
        assert row["hv_sd"] == pytest.approx(np.std(want, ddof=1))
        d = [igd((np.array(fronts[(v, s)]) - lo) / span, (ref - lo) / span) for s in (0, 1)]
        assert row["igd_mean"] == pytest.approx(np.mean(d))
        assert row["scale_lo"] == lo.tolist()
        assert row["infeasible"] == pytest.approx(0.03)
        assert row["seconds"] == 1.5
    assert table[0]["union_hv"] == pytest.approx(hypervolume_2d((ref - lo) / span, HV_REFERENCE))
    assert [r["rank"] for r in table] == [1, 2]
    assert table[0]["hv_mean"] > table[1]["hv_mean"]
    assert table[1]["hv"][1] == 0.0  # (8, 8) is beyond 1.1 x the reference front's nadir
    text = cmp.text()
    assert "mopso 10" in text
    assert "reference front" in text


def test_a_comparison_tunes_like_tune_and_round_trips(tmp_path: Path) -> None:
    """Each run of the comparison is :func:`tune` of the same configuration, its front
    re-measured by :func:`remeasure_front`; the JSON file reads back to the same table."""
    base = TuneConfig(
        controller="new",
        evaluations=40,
        n_particles=20,
        paths=(SHORT,),
        validation_replicates=2,
        require_arrival=False,  # a few random gain vectors; some do not arrive in time
    )
    variants = (Variant("mopso", 20), Variant("random", 10))
    cmp = compare_algorithms(base, variants, (0, 1), controllers=("new", "standard"))
    assert [(r.controller, r.variant.label, r.seed) for r in cmp.runs] == [
        (c, v.label, s) for c in ("new", "standard") for v in variants for s in (0, 1)
    ]
    assert cmp.controllers == ("new", "standard")
    r = cmp.runs[1]
    alone = tune(
        TuneConfig(
            controller="new", evaluations=40, n_particles=20, algorithm="mopso", seed=1,
            paths=(SHORT,), validation_replicates=2, require_arrival=False,
        )
    )  # fmt: skip
    np.testing.assert_array_equal(r.front_F, alone.front_F)
    np.testing.assert_array_equal(r.remeasured_F, remeasure_front(alone))
    assert r.evaluations == 40
    path = cmp.write(tmp_path)
    data = json.loads(path.read_text())
    assert data["kind"] == KIND
    assert "controller" not in data["config"]
    back = read_comparison(path)
    assert back.path == str(path)
    assert back.table() == cmp.table()
    (tmp_path / "other.json").write_text('{"controller": "new"}')
    with pytest.raises(ValueError, match="not a comparison of optimisers"):
        read_comparison(tmp_path / "other.json")


def test_cli_compare_algorithms(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["tune", "--compare-algorithms", "mopso:10,random:10", "--seeds", "0,1",
         "--evaluations", "20", "--leg", "100", "--validation-replicates", "2",
         "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "new: 20 evaluations per tuning, seeds 0, 1" in out
    assert "mopso 10" in out
    assert "random 10" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["compare-algorithms.json"]
    cmp = read_comparison(tmp_path / "compare-algorithms.json")
    assert [r.seed for r in cmp.runs] == [0, 1, 0, 1]
    code = main(
        ["tune", "--compare-algorithms", "smpso:10", "--seeds", "3", "--evaluations", "20",
         "--leg", "100", "--validation-replicates", "2", "--json", "--no-log",
         "--out", str(tmp_path / "none")]
    )  # fmt: skip
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    assert record["table"][0]["algorithm"] == "smpso"
    assert record["table"][0]["seeds"] == [3]
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--compare-algorithms", "pso"], "unknown algorithm 'pso'"),
        (["--compare-algorithms", "--algorithm", "mopso"], "--algorithm does not apply"),
        (["--compare-algorithms", "mopso:10", "--evaluations", "0"], "--evaluations must be"),
        (["--preset", "fast"], "argument --preset: invalid choice"),
    ],
)
def test_bad_comparisons_exit_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(["tune", *argv, "--out", str(tmp_path)])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1, err
    assert message in err
    assert not any(tmp_path.iterdir())


def _configs(argv: list[str]) -> list[TuneConfig]:
    from wpsim.commands import build_parser

    return configs_from_args(build_parser().parse_args(["tune", *argv]))


def test_presets() -> None:
    """``--preset paper`` is the paper's optimiser (MOPSO, 100 particles, 5 000 evaluations);
    keys and flags given win over the preset; no preset is the default."""
    (paper,) = _configs(["--preset", "paper"])
    assert (paper.algorithm, paper.n_particles, paper.archive_size, paper.evaluations) == (
        "mopso", 100, 100, 5000,
    )  # fmt: skip
    (same,) = _configs(["--algorithm", "mopso", "--particles", "100"])
    assert dataclasses_equal(paper, same)
    (mixed,) = _configs(["--preset", "paper", "--particles", "50"])
    assert (mixed.algorithm, mixed.n_particles) == ("mopso", 50)
    (plain,) = _configs([])
    (default,) = _configs(["--preset", "default"])
    assert dataclasses_equal(plain, default)
    assert (plain.algorithm, plain.n_particles) == (DEFAULT_ALGORITHM, DEFAULT_PARTICLES)
    assert set(TUNING_PRESETS) == {"paper", "default"}
    keys = TuneKeys.from_mapping({"preset": "paper", "evaluations": 300})
    cfg = keys.config()
    assert (cfg.algorithm, cfg.n_particles, cfg.evaluations) == ("mopso", 100, 300)


def dataclasses_equal(a: TuneConfig, b: TuneConfig) -> bool:
    return a.to_dict() == b.to_dict() and math.isclose(a.evaluations, b.evaluations)


def test_the_tuning_text_names_the_algorithm(tmp_path: Path, capsys) -> None:
    code = main(
        ["tune", "--preset", "paper", "--evaluations", "20", "--particles", "10", "--leg", "100",
         "--validation-replicates", "2", "--no-log", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "MOPSO (Coello Coello, Pulido & Lechuga 2004), seed 0, 20 evaluations" in out
