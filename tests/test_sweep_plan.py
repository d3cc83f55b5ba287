"""Issue 23: a sweep planned lazily (a product of axes cut into shards, each an index range)
and expanded batch by batch into arrays gives exactly the runs of the listed plan
(``SweepConfig.runs``, ``plan``): the same ids, polylines (random ones drawn for a whole range
of seeds at once, the bits of ``numpy.random.default_rng``), gains, settings and RunInfo
messages."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hst

from wpsim import controllers, defaults, paths
from wpsim.kernel import fmath
from wpsim.logs import protobuf as pb
from wpsim.logs import robot_fields, schemas
from wpsim.sweep import SweepConfig, plan
from wpsim.sweep.batch import expand
from wpsim.sweep.draw import random_waypoints
from wpsim.sweep.plan import Plan, batches_of

SPECS = (
    paths.SHARP,
    paths.ANY_TURN,
    paths.RandomPolylineSpec(n_waypoints=(2, 12), segment_length=(1.0, 1.0), turn_deg=(0.0, 179.0)),
    paths.RandomPolylineSpec(n_waypoints=(5, 5)),
)


@pytest.mark.parametrize("spec", SPECS)
def test_random_waypoints_are_numpys_bit_for_bit(spec: paths.RandomPolylineSpec) -> None:
    seeds = np.array([*range(2000), 2**32 - 1, 2**32, 2**32 + 5, 2**50, 2**63 - 1], dtype=np.uint64)
    xy, count = random_waypoints(seeds, spec)
    for i, seed in enumerate(seeds.tolist()):
        (want,) = paths.random_polylines(1, np.random.default_rng(seed), spec)
        k = want.n_waypoints
        assert count[i] == k
        assert np.array_equal(xy[i, :k].view(np.uint64), want.waypoints.view(np.uint64))
        assert (xy[i, k:] == want.waypoints[-1]).all()  # padded as PathBatch pads


@given(hst.integers(0, 2**64 - 1))
def test_random_waypoints_of_any_seed(seed: int) -> None:
    xy, count = random_waypoints(np.array([seed], dtype=np.uint64), paths.SHARP)
    (want,) = paths.random_polylines(1, np.random.default_rng(seed), paths.SHARP)
    assert np.array_equal(xy[0, : count[0]], want.waypoints)


CONFIGS = {
    "axes": SweepConfig(
        scenarios=("paper", "random", "turn-60"),
        seeds=(5, 9, 11, 40),
        controllers=("new", "standard"),
        gains=(("new", ((1.51, 45.84), (1.0, 2.0))),),
        dts=(0.01, 0.02),
        tolerances=(10.0, 5.0),
        heading_offsets=(0.0, 0.1, -0.1),
        legs=(500.0, 250.0),
        batch_size=7,
        robot_models=("ideal", "realistic"),
    ),
    "common-noise": SweepConfig(
        scenarios=("random", "turn-60"),
        seeds=(5, 9),
        controllers=("new", "standard"),
        gains=(("new", ((1.51, 45.84), (1.0, 2.0))),),
        dts=(0.01, 0.02),
        tolerances=(10.0, 5.0),
        heading_offsets=(0.0, 0.1),
        batch_size=5,
        robot_models=("realistic", "ideal"),
        common_noise=True,
    ),
    "random-sharp": SweepConfig.from_toml("data/sweeps/random-sharp.toml"),
    "sensitivity": SweepConfig.from_toml("data/sweeps/table3-sensitivity.toml"),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_lazy_plan_equals_the_listed_plan(name: str) -> None:
    cfg = CONFIGS[name]
    lazy = Plan(cfg)
    listed = plan(cfg)
    assert lazy.n_shards == len(listed)
    assert lazy.n_runs == cfg.n_runs == sum(len(b) for b in listed)
    robot = cfg.robot
    for b, runs in enumerate(listed):
        batch = expand(cfg, lazy, lazy.shard(b))
        assert batch.run.tolist() == [r.run for r in runs]
        assert batch.noise.tolist() == [r.noise_id for r in runs]
        assert batch.gain_set.tolist() == [r.gain_set for r in runs]
        assert np.array_equal(batch.gains, np.array([r.gains for r in runs]))
        assert batch.offset.tolist() == [r.heading_offset for r in runs]
        assert {r.controller for r in runs} == {batch.controller}
        assert {(r.dt, r.tolerance, r.robot_model) for r in runs} == {
            (batch.dt, batch.tolerance, batch.model)
        }
        if b % 7:  # (the RunInfo of every 7th batch: enough to cover each kind)
            continue
        names = batch.paths.name[batch.path].tolist()
        assert names == [r.polyline.name for r in runs]
        for j, r in enumerate(runs):
            p = batch.path[j]
            k = batch.paths.count[p]
            assert np.array_equal(batch.paths.xy[p, :k], r.polyline.waypoints)
        table = batch_run_table(batch, robot)
        want = run_table_reference(cfg, runs, b, robot)
        assert [table[i] for i in range(batch.n)] == want


def run_table_reference(cfg: SweepConfig, runs: list, b: int, robot: object) -> list[bytes]:
    """The RunInfo messages of listed runs, built run by run as the sweep built them before
    issue 23 (a dict per run, :func:`wpsim.logs.protobuf.encode`)."""
    out = []
    for lane, r in enumerate(runs):
        ctrl = controllers.get(r.controller)
        settings = cfg.settings(r.dt, r.tolerance)
        wp = r.polyline.waypoints
        dx, dy = wp[1] - wp[0]
        norm = fmath.hypot(dx, dy)
        heading = float(fmath.arctan2(dy / norm, dx / norm)) + r.heading_offset
        if settings.t_max is None:
            t_max = defaults.TIME_FACTOR * r.polyline.length / robot.v_ref + defaults.TIME_SLACK  # type: ignore[attr-defined]
        else:
            t_max = settings.t_max
        info = {
            "run": r.run,
            "batch": b,
            "lane": lane,
            "scenario": r.scenario,
            "path": r.polyline.name,
            "controller": ctrl.name,
            "gain_names": list(ctrl.gain_names),
            "gains": list(r.gains),
            "gain_set": r.gain_set,
            "has_seed": r.seed is not None,
            "seed": 0 if r.seed is None else r.seed,
            "waypoints_x": wp[:, 0],
            "waypoints_y": wp[:, 1],
            "turn_angles": r.polyline.turn_angles,
            "path_length": r.polyline.length,
            "start_x": float(wp[0, 0]),
            "start_y": float(wp[0, 1]),
            "start_heading": heading,
            "dt": settings.dt,
            "tolerance": settings.tolerance,
            "t_max": float(t_max),
            "integrator": settings.integrator,
            "corridor": settings.corridor,
            "v_ref": robot.v_ref,  # type: ignore[attr-defined]
            **robot_fields(robot, r.robot_model.label, r.robot_model),
        }
        out.append(pb.encode(schemas.RUN_INFO, info))
    return out


def batch_run_table(batch, robot) -> pb.Ragged:
    paths_ = batch.paths.path_batch()
    start = batch.start(paths_)
    return batch.run_table(paths_, start, robot, batch.t_max(paths_, robot)).encoded()


def test_a_shard_is_found_by_arithmetic_alone() -> None:
    """10^8 runs planned in well under a second: no run listed, no polyline drawn."""
    cfg = SweepConfig(scenarios=("random",), seeds=range(10**8), controllers=("new",))
    t0 = time.process_time()
    lazy = Plan(cfg)
    last = lazy.shard(lazy.n_shards - 1)
    spent = time.process_time() - t0
    assert lazy.n_runs == 10**8
    assert last.hi == lazy.groups[-1].size
    assert sum(1 for _ in lazy.shards(0, 1000)) == 1000
    assert spent < 5.0  # (a correctness guard against listing, not a speed target)


@given(hst.integers(1, 10**9), hst.integers(1, 10**6))
def test_batches_cover_a_group(size: int, per: int) -> None:
    """The cut of a group into batches (as Plan.shard cuts it): every batch non-empty, at most
    ``per`` runs unless the group is cut for the second core, sizes differing by at most one,
    every run covered. The bounds are checked at the batches' ends only (k may be 10^9)."""
    k = batches_of(size, per)
    assert -(-size // per) <= k <= size
    if size >= 2048:
        assert k >= 2

    def bound(i: int) -> int:
        return round(i * size / k)

    probe = sorted({*range(min(k, 50) + 1), *range(max(0, k - 50), k + 1)})
    bounds = [bound(i) for i in probe]
    assert bounds[0] == 0
    assert bounds[-1] == size
    sizes = [bound(i + 1) - bound(i) for i in probe if i < k]
    assert min(sizes) > 0
    assert max(sizes) - min(sizes) <= 1
    assert max(sizes) <= max(per, -(-size // k))


def test_many_messages_encode_as_one_by_one() -> None:
    from tests.logs.conftest import run_info

    rng = np.random.default_rng(0)
    infos = []
    for i in range(40):
        wp = np.cumsum(rng.uniform(-300, 300, (int(rng.integers(2, 7)), 2)), axis=0)
        info = run_info(
            i * 1000003,
            7,
            i,
            wp,
            path=f"random-seed{i * 13}é",
            gain_set=["default", "tuned", "custom 2"][i % 3],
            seed=int(rng.integers(0, 2**63)),
            has_seed=bool(i % 2),
        )
        info["corridor"] = 20.0
        infos.append(info)
    from wpsim.logs import RunTable

    table = RunTable.from_dicts(infos).encoded()
    assert [table[i] for i in range(len(infos))] == [pb.encode(schemas.RUN_INFO, i) for i in infos]


def test_plan_flag_prints_the_plan_without_simulating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``wpsim sweep FILE --seeds 0:1000000 --workers 2 --plan``: shards, runs, robot-steps,
    time and bytes, nothing written (issue 23's show)."""
    from wpsim.cli import main

    out = tmp_path / "never"
    argv = ["sweep", "data/sweeps/random-sharp.toml", "--seeds", "0:1000000", "--workers", "2"]
    assert main([*argv, "--out", str(out), "--plan"]) == 0
    text = capsys.readouterr().out
    assert "6,000,000 runs in" in text
    for word in ("robot-steps: up to", "estimated time:", "on 2 worker(s)", "estimated log:"):
        assert word in text
    assert "refused without --allow-large" in text
    assert not out.exists()


def test_tune_plan_flag_prints_the_cost_without_simulating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from wpsim.cli import main

    out = tmp_path / "never"
    assert main(["tune", "--controller", "new", "--seed", "0", "--out", str(out), "--plan"]) == 0
    text = capsys.readouterr().out
    assert "tune new seed 0: 5,000 evaluations (50 iterations of 100)" in text
    assert "robot-steps" in text
    assert "nothing simulated" in text
    assert not out.exists()
