"""``wpsim evaluate``: the suite (its digest, held-out set, errors), the built-ins' results
(made once, reused), misbehaving controllers (each failure named, no one else's results
touched), the scorecard's numbers (the trace metrics, the intervals, a batched eq. 8 equal to
the built-in one), the command line, and ``import wpsim`` staying light.

Every evaluation here runs the tiny suite ``tests/suites/tiny.toml`` (20 runs per controller
and gain set), the misbehaving controllers are batched (``tests/evaluate_controllers.py``: no
kernel to compile), and the built-ins' results are made once per module (``results``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from tests.evaluate_controllers import BAD_FROM
from wpsim import analysis
from wpsim.cli import main
from wpsim.evaluation import Scorecard, evaluate
from wpsim.evaluation.runs import (
    Evaluated,
    builtin_results,
    key_sources,
    results_key,
)
from wpsim.evaluation.suite import PUBLISHED, Suite, load_suite

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "tests" / "suites" / "tiny.toml"
GOOD = "examples.my_batched:CrossTrack"  # the paper's eq. 8 in numpy, as "new_batched"
RAISING = "tests.evaluate_controllers:Raising"
NOT_FINITE = "tests.evaluate_controllers:NotFinite"
STUCK = "tests.evaluate_controllers:Stuck"


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results root holding the tiny suite's built-ins' results, made once."""
    root = tmp_path_factory.mktemp("results")
    made = builtin_results(load_suite(TINY), root=root)
    assert made.made
    return root


@pytest.fixture(scope="module")
def misbehaving(results: Path, tmp_path_factory: pytest.TempPathFactory) -> Scorecard:
    out = tmp_path_factory.mktemp("card") / "bad"
    return evaluate([GOOD, RAISING, NOT_FINITE, STUCK], suite=TINY, out=out, results=results)


@pytest.fixture(scope="module")
def alone(results: Path, tmp_path_factory: pytest.TempPathFactory) -> Scorecard:
    out = tmp_path_factory.mktemp("card") / "good"
    return evaluate([GOOD], suite=TINY, out=out, results=results)


def _bad_paths(suite: Suite, part: str) -> set[str]:
    """The paths of ``part`` on which a robot reaches waypoint BAD_FROM (4 waypoints or more)."""
    config = suite.sweep(part, ("new",))
    return {p.name for _, p, _ in config.polylines() if len(p.waypoints) > BAD_FROM}


# --------------------------------------------------------------------------- the suite


def test_published_suites_match_their_pinned_digests() -> None:
    """Any change to a published suite file changes its digest: make a new version instead."""
    for version, digest in PUBLISHED.items():
        suite = load_suite(version)
        assert suite.version == version
        assert suite.digest == digest, f"data/suites/{version}.toml changed: give it a new version"
        assert suite.label == version


def test_v1_holds_what_the_issue_asks() -> None:
    suite = load_suite("v1")
    test = suite.sweep("test", ("new",))
    paper = suite.sweep("paper", ("new",))
    assert suite.robot_models == ("ideal", "realistic")
    assert {s for s, _, _ in paper.polylines()} == {"turn-45", "turn-90", "turn-135", "complex"}
    assert 200 <= len(test.seeds) <= 500  # "a few hundred"
    assert test.corridor > 0
    # held out: no test polyline is a training one, nor the first polyline of the main job's
    # tunings (path seeds 0, 1 and 1000 draw their first polyline as default_rng(seed) does)
    assert not set(test.seeds) & {0, 1, 1000}
    train = {p.waypoints.tobytes() for p in suite.training_paths()}
    assert not any(p.waypoints.tobytes() in train for _, p, _ in test.polylines())


def test_digest_is_of_the_content_not_the_spelling(tmp_path: Path) -> None:
    text = TINY.read_text()
    base = load_suite(TINY).digest
    respelt = tmp_path / "respelt.toml"
    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    respelt.write_text(
        "\n".join(lines)
        .replace("corridor = 20.0", "corridor = 20")
        .replace('description = "the test suite\'s own"', 'description = "another description"')
    )
    assert load_suite(respelt).digest == base
    for old, new in (
        ('seeds = "500:506"', 'seeds = "500:507"'),
        ("tolerance = 10.0", "tolerance = 8.0"),
        ('robot = "paper"', 'robot = "paper,v-ref=30"'),
        ("evaluations = 20", "evaluations = 30"),
    ):
        changed = tmp_path / "changed.toml"
        assert old in text
        changed.write_text(text.replace(old, new))
        assert load_suite(changed).digest != base, new


def test_a_changed_published_suite_says_so(tmp_path: Path) -> None:
    claim = tmp_path / "claims-v1.toml"
    v1 = (REPO / "data" / "suites" / "v1.toml").read_text()
    claim.write_text(v1.replace('seeds = "10000:10300"', 'seeds = "10000:10299"'))
    suite = load_suite(claim)
    assert suite.version == "v1"
    assert suite.label == "v1 (modified)"


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ('seeds = "600:602"', 'seeds = "500:502"', "held out"),
        ("corridor = 20.0", "corridr = 20.0", "unknown key 'corridr'"),
        ("evaluations = 20", "evaluations = -3", "evaluations"),
        ('suite = "tiny"', 'suite = ""', "key 'suite'"),
        ("[paper]\n", "[papers]\n", "unknown key 'papers'"),
    ],
)
def test_a_bad_suite_is_one_line(tmp_path: Path, old: str, new: str, needle: str) -> None:
    bad = tmp_path / "bad.toml"
    text = TINY.read_text()
    assert old in text
    bad.write_text(text.replace(old, new))
    with pytest.raises(ValueError, match=r"\S") as info:
        load_suite(bad)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- the results


def test_the_builtins_results_are_reused(results: Path) -> None:
    suite = load_suite(TINY)
    again = builtin_results(suite, root=results)
    assert not again.made
    assert again.directory.name.endswith(results_key(suite)[:16])
    assert {Path(p).name for p in again.logs} == {"paper.mcap", "test.mcap"}
    assert len(again.tuned) == 6
    manifest = json.loads((again.directory / "manifest.json").read_text())
    assert manifest["suite_digest"] == suite.digest


def test_the_key_covers_what_makes_the_numbers() -> None:
    names = {p.relative_to(REPO / "wpsim").as_posix() for p in key_sources()}
    made = ("sim.py", "kernel/stages.py", "controllers/kanayama.py", "realism.py")
    made += ("logs/writer.py", "sweep/run.py", "tune/run.py", "evaluation/suite.py")
    for name in made:
        assert name in names
    for reads in ("report/scorecard.py", "commands/evaluate.py", "analysis.py", "cli.py"):
        assert reads not in names


def test_misbehaving_controllers_are_named_and_contained(
    misbehaving: Scorecard, alone: Scorecard
) -> None:
    card, suite = misbehaving, misbehaving.suite
    assert not card.ok
    f = card.failures
    for name, kind, reason in (
        ("raising", "raised", "ZeroDivisionError: waypoint 3 is too far"),
        ("not_finite", "non-finite command", "non-finite command"),
    ):
        for part in ("paper", "test"):
            for model in suite.robot_models:
                mine = f.filter(
                    (pl.col("controller") == name)
                    & (pl.col("part") == part)
                    & (pl.col("robot_model") == model)
                )
                assert set(mine["kind"]) == {kind}
                # exactly the runs that reach waypoint 3, each with its reason
                assert set(mine["path"]) == _bad_paths(suite, part), (name, part, model)
                assert all(reason in r for r in mine["reason"])
    stuck = f.filter(pl.col("controller") == "stuck")
    assert set(stuck["kind"]) == {"never arrives"}
    for (part, model), rows in stuck.group_by("part", "robot_model"):
        every = suite.sweep(part, ("new",), robot_models=(model,)).n_runs
        assert set(rows["n_runs"]) == {every}  # all of them, each named
        assert rows.height == every
    # no result, no rank: a robot that never moves has eq. 12 = 0, which must not win
    ranked = set(card.rankings["controller"])
    assert not ranked & {"stuck", "raising", "not_finite"}
    # everyone else's results are those of an evaluation without the misbehaving ones
    keep = ~pl.col("controller").is_in(["raising", "not_finite", "stuck"])
    cols = ["metric", "robot_model", "controller", "value", "ci_low", "ci_high", "rank", "diff"]
    mine = card.rankings.filter(keep).select(cols).sort(cols[:3])
    theirs = alone.rankings.select(cols).sort(cols[:3])
    assert mine.equals(theirs)
    text = card.markdown.read_text()
    for needle in ("## Failures", "raised", "never arrives", "non-finite command"):
        assert needle in text
    assert any(v.startswith("stuck never arrives") for v in card.verdicts)
    assert any("raising raised (ZeroDivisionError" in v for v in card.verdicts)


def test_a_tuning_that_fails_gets_a_card(results: Path, tmp_path: Path) -> None:
    card = evaluate([STUCK], suite=TINY, tune=True, out=tmp_path / "card", results=results)
    (record,) = card.evaluated
    assert [f.kind for f in record.failures] == ["tuning failed"]
    assert "no feasible gain vector" in record.failures[0].reason
    assert record.logs == ()
    assert "tuning on the training set failed" in card.markdown.read_text()
    assert Evaluated.read(tmp_path / "card" / "runs" / "stuck" / "evaluation.json") == record


# --------------------------------------------------------------------------- the numbers


def test_batched_eq8_scores_as_the_builtin_new(alone: Scorecard) -> None:
    """examples/my_batched.py is eq. 8 in numpy: under either robot model (the suite's common
    noise: the same noise for every controller on a path) its every run equals the built-in
    new's on the same polyline, bit for bit, so the card pairs and ranks them as one."""
    runs = alone.runs.filter(pl.col("gain_set") == "default")
    cols = ["mean_cross_track", "distance_cross_track", "omega_saturation", "max_overshoot"]
    key = ["robot_model", "path", "start_heading"]
    a = runs.filter(pl.col("controller") == "new_batched").sort(key)
    b = runs.filter(pl.col("controller") == "new").sort(key)
    assert a.height == b.height == load_suite(TINY).runs_per_controller()
    assert a.select(key + cols).equals(b.select(key + cols))
    r = alone.rankings
    mine = r.filter(pl.col("controller") == "new_batched").sort("robot_model", "metric")
    new = r.filter(pl.col("controller") == "new").sort("robot_model", "metric")
    assert mine["rank"].to_list() == new["rank"].to_list()


def test_trace_metrics_known_answers() -> None:
    """Run 0 drives 10 mm per sample along x with |T| = 0, 1, 2, 3; run 1 turns in place for
    two samples (no distance) with |T| = 8, then drives 10 mm with |T| 8 -> 0."""
    trace = pl.DataFrame(
        {
            "run": [0, 0, 0, 0, 1, 1, 1, 1],
            "step": [0, 1, 2, 3, 0, 1, 2, 3],
            "x": [0.0, 10.0, 20.0, 30.0, 0.0, 0.0, 0.0, 10.0],
            "y": [0.0] * 8,
            "cross_track": [0.0, -1.0, 2.0, -3.0, 8.0, 8.0, 8.0, 0.0],
            "omega_cmd": [0.0, 0.75, -0.8, 0.1, 5.0, -5.0, 0.0, 0.0],
        }
    ).with_columns(pl.col("run").cast(pl.UInt32))
    runs = pl.DataFrame(
        {"run": [0, 1], "omega_max": [0.75, 0.75], "complete": [True, True]}
    ).with_columns(pl.col("run").cast(pl.UInt32))
    got = analysis.trace_metrics(runs, trace.lazy()).sort("run")
    assert got["distance_travelled"].to_list() == [30.0, 10.0]
    # run 0: trapezoids (0.5 + 1.5 + 2.5) x 10 mm over 30 mm; run 1: (8 + 0) / 2 over 10 mm
    assert got["distance_cross_track"].to_list() == pytest.approx([1.5, 4.0], abs=1e-12)
    assert got["omega_saturation"].to_list() == [0.5, 0.5]  # |ω| >= ω_max on 2 of 4
    # eq. 12's time average of run 1 is 24 / 3 = 8 mm: turning in place at T = 8 counts
    assert got["trace_samples"].to_list() == [4, 4]


def test_run_means_give_the_tables_intervals(alone: Scorecard) -> None:
    """analysis.run_means and analysis.scenario_table agree on the same runs."""
    runs = alone.runs.filter(pl.col("part") == "test")
    keys = ["controller", "gain_set", "robot_model", "scenario"]
    mine = analysis.run_means(runs, keys, ["mean_cross_track", "angular_effort"]).sort(keys)
    table = analysis.scenario_table(runs).sort(keys)
    for c in ("mean_cross_track", "angular_effort"):
        for s in ("", "_ci_low", "_ci_high"):
            assert mine[c + s].to_list() == pytest.approx(table[c + s].to_list(), rel=1e-12)
    assert mine["arrival_rate"].to_list() == table["arrival_rate"].to_list()


def test_only_a_metric_constant_by_construction_goes_unranked(alone: Scorecard) -> None:
    """Pure pursuit commands v = v_r, so under the ideal robot its eq. 13 is 0 in every run:
    marked, not ranked, and nobody's "vs best". Under the realistic robot the actuators make
    it non-zero, and it is ranked there (the check is per robot model). A metric that is 0 in
    every run because the controller is good (never outside the corridor) is a result: ranked."""
    r = alone.rankings
    assert set(r.filter("constant")["metric"]) == {"mean_velocity_error"}
    pp = r.filter(
        (pl.col("controller") == "pure_pursuit") & (pl.col("metric") == "mean_velocity_error")
    )
    ideal = pp.filter(pl.col("robot_model") == "ideal").row(0, named=True)
    real = pp.filter(pl.col("robot_model") == "realistic").row(0, named=True)
    assert ideal["constant"]
    assert ideal["value"] == 0.0
    assert ideal["rank"] is None
    assert not real["constant"]
    assert real["value"] > 0.0
    assert real["rank"] is not None
    best = r.filter((pl.col("metric") == "mean_velocity_error") & (pl.col("rank") == 1))
    assert "pure_pursuit" not in best.filter(pl.col("robot_model") == "ideal")["controller"]
    unranked = r.filter(
        ~pl.col("constant") & pl.col("rank").is_null() & pl.col("value").is_not_null()
    )
    assert unranked.height == 0


def test_the_card_shows_every_metric(alone: Scorecard) -> None:
    from wpsim.report.render import md_escape
    from wpsim.report.scorecard import METRICS

    text = alone.markdown.read_text()
    html = alone.html.read_text()
    for m in METRICS:
        assert f'id="table-rank-{m.column}"' in html
        assert f"### {md_escape(m.label)}" in text
    for needle in ("What to cite", alone.suite.digest, "requirements/lock.txt", "Chattering"):
        assert needle in text
    assert all(p.is_file() for p in alone.figures)
    assert {p.stem for p in alone.figures} >= {"turn-angle", "worst-new_batched"}


# --------------------------------------------------------------------------- command line


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_exit_status_says_a_controller_failed(
    results: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "card"
    base = ["evaluate", "--suite", str(TINY), "--results", str(results), "--out", str(out)]
    code, stdout, err = _cli([*base, RAISING], capsys)
    assert code == 1, err
    assert "raising raised" in stdout
    assert (out / "index.html").is_file()
    code, stdout, err = _cli([*base, RAISING], capsys)  # an existing card is never replaced
    assert code == 2
    assert err.count("\n") == 1
    assert "--force" in err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["nosuch"], "unknown controller 'nosuch'"),
        (["new", "--suite", "nosuch"], "no suite 'nosuch'"),
        (["tests.evaluate_controllers:Nothing"], "Nothing"),
        (["new,new"], "listed twice"),
    ],
)
def test_cli_usage_errors_are_one_line(
    argv: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _cli(["evaluate", *argv, "--out", str(tmp_path / "c")], capsys)
    assert code == 2
    assert err.count("\n") == 1, err
    assert needle in err
    assert not (tmp_path / "c").exists()


def test_import_wpsim_stays_light() -> None:
    """``wpsim.evaluate`` is exported lazily: ``import wpsim`` loads no numba, polars,
    matplotlib or evaluation module; the name loads them on first use."""
    code = (
        "import sys, wpsim\n"
        "heavy = [m for m in ('numba', 'polars', 'matplotlib', 'wpsim.evaluation') "
        "if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "from wpsim.evaluation import evaluate\n"
        "assert wpsim.evaluate is evaluate\n"
        "assert 'evaluate' in dir(wpsim)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr


def test_the_example_script_names_a_command_that_exists() -> None:
    """examples/ ends with wpsim evaluate: the example's command parses."""
    from wpsim.commands import parse_error

    text = (REPO / "examples" / "my_law.py").read_text()
    line = next(ln.strip() for ln in text.splitlines() if ln.strip().startswith("wpsim evaluate"))
    assert parse_error(line.split()[1:]) is None
