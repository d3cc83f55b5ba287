"""Configs that would exhaust the machine (wpsim.budget): refused before any work, in one line
with exit status 2, from an estimate computed from the config alone; ordinary configs pass, and
the estimate bounds what a sweep or a tuning really does."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from wpsim import budget, paths
from wpsim.cli import main
from wpsim.commands.sweep import load_config
from wpsim.mainjob import MainJob
from wpsim.sweep import SweepConfig, run_sweep
from wpsim.tune.config import TuneConfig, TuneKeys
from wpsim.tune.run import tune

ROOT = Path(__file__).resolve().parents[1]

#: The issue's examples and their kin, as command lines: each must be refused.
HUGE = [
    "sweep --scenarios random --seeds 0:1000000000000",
    "sweep data/sweeps/paper.toml --dt 1e-9",
    # a batch of 10^9: harmless with a few runs, but 5 million runs at once need ~28 GB
    "sweep --scenarios random --seeds 0:5000000 --controllers new --no-trace --t-max 0.05 "
    "--batch-size 1000000000",
    "sweep data/sweeps/random-sharp.toml --seeds 0:100000",  # a log of up to 1 TB (trace on)
    "sweep --scenarios paper --t-max 1e9",
    "tune --particles 1000000000",
    "tune --evaluations 1000000000000",
    "tune --dt 1e-9",
    "tune --scenario random --n-paths 1000000000000",
    "tune --scenario random --test-paths 1000000000000",
]


@pytest.fixture(autouse=True)
def _no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """No random polyline may be drawn and no simulation may start."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("work started before the cost was checked")

    monkeypatch.setattr(paths, "random_polylines", refuse)
    monkeypatch.setattr("wpsim.sweep.run.simulate", refuse)
    monkeypatch.setattr("wpsim.tune.objective.simulate", refuse)


@pytest.mark.parametrize("command", HUGE)
def test_huge_configs_are_refused_in_one_line(
    command: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)
    argv = shlex.split(command)
    # No work starts (_no_work refuses it); how fast the refusal is: bench/bench_budget.py.
    assert main([*argv, "--out", "/nonexistent/out"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith(f"wpsim {argv[0]}: error: this ")
    assert "too large to start" in err
    assert "--allow-large" in err


def test_the_estimates_name_the_limits_passed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    trillion = load_config(None, ["--scenarios", "random", "--seeds", "0:1000000000000"])
    assert len(trillion.seeds) == 10**12
    cost = trillion.cost()
    assert cost.runs == 2 * 10**12
    assert len(cost.excess()) == 3  # robot-steps, log and memory
    tiny_dt = load_config("data/sweeps/paper.toml", ["--dt", "1e-9"]).cost()
    assert "robot-steps" in tiny_dt.excess()[0]
    assert tiny_dt.runs == 72  # the paper sweep's runs: their length, not their count
    batch = load_config(
        None,
        ["--scenarios", "random", "--seeds", "0:5000000", "--controllers", "new",
         "--no-trace", "--t-max", "0.05", "--batch-size", "1000000000"],
    )  # fmt: skip
    (excess,) = batch.cost().excess()
    assert "memory" in excess
    small_batch = SweepConfig(
        scenarios=batch.scenarios,
        seeds=batch.seeds,
        controllers=batch.controllers,
        trace=False,
        t_max=0.05,
    )
    assert small_batch.cost().excess() == []  # the default batch size fits


def test_allow_large_lets_them_through(tmp_path: Path) -> None:
    flags = ["--scenarios", "random", "--seeds", "0:1000000000000"]
    with pytest.raises(budget.TooLarge):
        load_config(None, flags).check_cost()
    allowed = load_config(None, [*flags, "--allow-large"])
    assert allowed.allow_large
    assert allowed.check_cost().runs == 2 * 10**12
    file = tmp_path / "huge.toml"
    file.write_text('scenarios = ["random"]\nseeds = "0:1000000000000"\nallow-large = true\n')
    assert SweepConfig.from_toml(file).check_cost().runs == 2 * 10**12
    # written back: the range stays a range
    assert 'seeds = "0:1000000000000"' in allowed.to_toml()
    again = tmp_path / "again.toml"
    again.write_text(allowed.to_toml())
    assert SweepConfig.from_toml(again) == allowed
    keys = TuneKeys(particles=10**9, allow_large=True)
    assert keys.config().allow_large
    huge = TuneConfig(n_particles=10**9)
    with pytest.raises(budget.TooLarge, match="memory"):
        huge.resolve()


def _summaries(directory: Path, names: list[str]) -> dict[str, str]:
    """Tuning summaries (the fields `wpsim sweep --tuned` reads) with each controller's
    default gains, by the file names the main job gives them."""
    from wpsim import controllers

    out = {}
    for name in names:
        c = controllers.get(name)
        file = directory / f"tune-{name}-smpso-seed0.json"
        gains = dict(zip(c.gain_names, (float(g) for g in c.default_gains), strict=True))
        file.write_text(
            json.dumps({"controller": c.name, "gain_names": list(c.gain_names),
                        "selected": {"gains": gains}})
        )  # fmt: skip
        out[f"data/runs/peers/tune-{name}-smpso-seed0.json"] = str(file)
    return out


def test_ordinary_configs_pass(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The shipped sweep files, every sweep and tuning of the main job, the tuning defaults."""
    monkeypatch.undo()  # the main job's tunings draw their random polylines
    monkeypatch.chdir(ROOT)
    for file in sorted((ROOT / "data" / "sweeps").glob("*.toml")):
        assert SweepConfig.from_toml(file).cost().excess() == [], file.name
    from wpsim.commands import sweep as sweep_cmd
    from wpsim.commands import tune as tune_cmd

    job = MainJob.from_toml(ROOT / "data" / "main.toml")
    checked = 0
    for step in job.steps:
        if step.subcommand == "sweep":
            args = list(step.args[1:])
            if "--tuned" in args:  # the peer tunings' summaries, stood in for
                i = args.index("--tuned") + 1
                stand_in = _summaries(tmp_path, [f.split("tune-")[1][:-17] for f in
                                                 args[i].split(",")])  # fmt: skip
                # by file name: the realistic tunings' summaries are in another directory
                args[i] = ",".join(
                    stand_in[f"data/runs/peers/{f.rsplit('/', 1)[1]}"] for f in args[i].split(",")
                )
            config = load_config(None, args)
            cost = config.check_cost()
            assert cost.runs == config.n_runs
            checked += 1
        elif step.subcommand == "tune":
            from wpsim.commands import build_parser

            args = build_parser().parse_args(list(step.args))
            for config in tune_cmd.configs_from_args(args):  # resolve() checks the cost
                assert config.cost().excess() == []
            checked += 1
    assert checked == len(job.steps) - 1  # all but the report
    assert sweep_cmd  # imported for its parser above
    assert TuneConfig().cost().excess() == []
    assert SweepConfig().cost().excess() == []


def test_the_estimate_bounds_a_real_sweep_and_tuning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.undo()  # simulate for real
    config = SweepConfig(
        scenarios=("turn-90", "random"),
        seeds=(0, 1, 2),
        controllers=("standard", "new"),
        heading_offsets=(0.0, 0.1),
        batch_size=5,
    )
    cost = config.cost()
    result = run_sweep(config, tmp_path / "s.mcap")
    assert cost.runs == result.runs == config.n_runs == 16
    assert result.robot_steps <= cost.robot_steps
    assert cost.lanes == 5
    tuning = TuneConfig(
        evaluations=30, n_particles=10, paths=(paths.turn(135.0, leg=100.0),),
        validation_replicates=2, replicates=2,
    )  # fmt: skip
    done = tune(tuning)
    runs = done.pareto.n_evaluations * done.evaluations.runs + 2 * done.reference.runs
    assert tuning.cost().runs == runs
    assert int(done.evaluations.max_steps.max()) + 1 <= tuning.cost().robot_steps / runs
