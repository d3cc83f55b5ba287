"""Sweeps and tunings on Dask (wpsim.distributed, wpsim.logs.shards): the same runs, numbers and
tables bit for bit in-process, on one worker or on two; a worker killed mid-task has its task
re-run and the sweep keeps every run exactly once; an unreachable scheduler and a worker without
the user's controller are one-line errors; a tuning's front does not depend on where it ran."""

from __future__ import annotations

import json
import os
import signal
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wpsim import analysis
from wpsim.cli import main
from wpsim.distributed import Engine, split, sweep_choice
from wpsim.logs import LOG_FORMAT, LogError, doctor, open_log, read_runs, scan_trace
from wpsim.logs.shards import MANIFEST, ShardedLog, check_directory, shard_name
from wpsim.sweep import SweepConfig, SweepKeys, plan, run_sweep
from wpsim.tune.config import TuneKeys

#: A small sweep with a trace and several batches (so several shards): random sharp-turn
#: polylines, both laws of the paper, two start headings.
SMALL = {
    "scenarios": ("random",),
    "seeds": range(0, 24),
    "controllers": ("new", "standard"),
    "heading_offsets": (0.0, 1e-9),
    "batch_size": 16,
    "t_max": 30.0,
}


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


def _tables(path: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    src = analysis.load([path])
    return analysis.turn_table(src.runs, src.legs), analysis.scenario_table(src.runs)


# --------------------------------------------------------------------------- engine and keys


def test_engine_keys_flags_and_choice(tmp_path: Path) -> None:
    assert Engine().automatic
    assert Engine(workers=3).describe() == "a local Dask cluster of 3 worker process(es)"
    with pytest.raises(ValueError, match="one or the other"):
        Engine(workers=2, scheduler="tcp://h:8786")
    with pytest.raises(ValueError, match="worker processes >= 1"):
        Engine(workers=0)
    file = tmp_path / "s.toml"
    file.write_text('scenarios = ["turn-90"]\nworkers = 2\n')
    keys = SweepKeys.from_toml(file)
    assert keys.workers == 2
    # a flag choosing the other engine replaces the file's
    over = keys.merged(SweepKeys(scheduler="tcp://127.0.0.1:8786"))
    assert (over.workers, over.scheduler) == (None, "tcp://127.0.0.1:8786")
    cfg = keys.config(default_name="s")
    assert cfg.engine == Engine(workers=2)
    assert cfg.output == os.path.join("data", "runs", "s")  # a cluster writes a directory
    assert (
        SweepConfig.from_mapping(dict(__import__("tomllib").loads(cfg.to_toml())), name="s") == cfg
    )  # round trip with the engine keys
    assert "workers" not in json.loads(_provenance(cfg)["config_json"])  # where, not what
    file.write_text('scenarios = ["turn-90"]\nworkers = 0\n')
    with pytest.raises(ValueError, match="workers"):
        SweepKeys.from_toml(file)
    assert TuneKeys.from_mapping({"scheduler": "tcp://a:1"}).config().engine.scheduler == (
        "tcp://a:1"
    )

    # automatic: one .mcap file in-process; a directory to a cluster only when it pays
    def auto(seconds: float, *, sharded: bool = True, logged: bool = True, n: int = 2) -> object:
        return sweep_choice(
            Engine(), sharded=sharded, logged=logged, in_process_seconds=seconds, n_cores=n
        )

    assert auto(1e6, sharded=False).in_process
    assert auto(1.0).in_process
    assert auto(600.0, logged=False).in_process
    far = auto(600.0)
    assert not far.in_process
    assert far.engine == Engine(workers=2)
    assert auto(600.0, n=1).in_process
    assert [(s.start, s.stop) for s in split(10, 3)] == [(0, 3), (3, 7), (7, 10)]
    assert len(split(2, 5)) == 2


def _provenance(cfg: SweepConfig) -> dict[str, str]:
    from wpsim.sweep import provenance

    return provenance(cfg)


def test_batches_depend_on_the_sweep_file_alone() -> None:
    cfg = SweepConfig(**SMALL)  # type: ignore[arg-type]
    groups = plan(cfg)
    assert [len(g) for g in groups] == [16, 16, 16, 16, 16, 16]
    assert sorted(r.run for g in groups for r in g) == list(range(cfg.n_runs))
    for g in groups:
        assert len({(r.controller, r.dt) for r in g}) == 1
    # a long sweep with a trace is cut to ~2 s of work per batch, below batch-size
    big = SweepConfig.from_toml(Path(__file__).parents[1] / "data" / "sweeps" / "random-sharp.toml")
    from wpsim.sweep import task_size

    assert 100 <= task_size(big) < big.batch_size


# --------------------------------------------------------------------------- determinism


def test_same_runs_and_tables_in_process_on_one_worker_and_on_two(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = SweepConfig(**SMALL)  # type: ignore[arg-type]
    one = run_sweep(cfg, tmp_path / "one.mcap")
    here = run_sweep(cfg, tmp_path / "here")  # a shard directory, written in-process
    w1 = run_sweep(cfg, tmp_path / "w1", engine=Engine(workers=1))
    w2 = run_sweep(cfg, tmp_path / "w2", engine=Engine(workers=2))
    assert (one.shards, here.shards, w1.shards, w2.shards) == (0, 6, 6, 6)
    assert here.engine == "in-process"
    assert "2 worker" in w2.engine
    ref_runs = read_runs(one.path)
    ref_trace = scan_trace(one.path).sort("run", "step").collect()
    ref_tables = _tables(one.path)
    ref_legs = open_log(one.path).legs()
    for r in (here, w1, w2):
        log = open_log(r.path)
        assert isinstance(log, ShardedLog)
        assert log.complete
        assert len(log.shards) == 6
        # batch, lane and the window on the time line (log_start, log_end) included
        assert log.runs.equals(ref_runs), r.path
        legs = log.legs()  # every shard's legs, as one log's
        assert legs.table.drop("hist_start").equals(
            ref_legs.table.sort("run", "leg").drop("hist_start")
        ), r.path
        for row_a, row_b in zip(
            legs.table.sort("run", "leg").iter_rows(named=True),
            ref_legs.table.sort("run", "leg").iter_rows(named=True),
            strict=True,
        ):
            a = slice(row_a["hist_start"], row_a["hist_start"] + row_a["hist_size"])
            b = slice(row_b["hist_start"], row_b["hist_start"] + row_b["hist_size"])
            assert np.array_equal(legs.hist_bin[a], ref_legs.hist_bin[b])
            assert np.array_equal(legs.hist_count[a], ref_legs.hist_count[b])
        assert log.trace_mode == "full"
        for shard in log.shards:  # each shard is a valid, ordered format-2 log of its own
            assert shard.metadata["log_format"] == str(LOG_FORMAT)
            diag = doctor.examine(shard.path)
            assert diag.ok, (shard.path, diag.errors[:3], diag.warnings[:3])
        assert log.trace().sort("run", "step").collect().equals(ref_trace), r.path
        turns, scen = _tables(r.path)
        assert turns.equals(ref_tables[0]), r.path
        assert scen.equals(ref_tables[1]), r.path
        assert r.robot_steps == one.robot_steps
        assert r.arrived == one.arrived
    manifest = json.loads((tmp_path / "w2" / MANIFEST).read_text())
    assert manifest["complete"]
    assert len(manifest["shards"]) == 6
    assert sum(s["runs"] for s in manifest["shards"]) == cfg.n_runs
    assert sorted(os.listdir(tmp_path / "w2")) == [MANIFEST, *(shard_name(i) for i in range(6))]
    # the command line: wpsim aggregate of the directory, and of a glob, gives the same tables
    # as of the file, bit for bit
    for i, source in enumerate([one.path, w2.path, str(tmp_path / "w2" / "shard-*.mcap")]):
        assert main(["aggregate", source, "--out", str(tmp_path / f"agg{i}")]) == 0
    for kind in ("turns", "scenarios"):
        frames = [
            pl.read_parquet(next((tmp_path / f"agg{i}").glob(f"*.{kind}.parquet")))
            for i in range(3)
        ]
        assert frames[0].equals(frames[1]), kind
        assert frames[0].equals(frames[2]), kind
    assert f"{cfg.n_runs} complete runs from 1 log(s)" in capsys.readouterr().out


def test_tables_do_not_depend_on_how_the_shards_are_given(tmp_path: Path) -> None:
    """Shards passed as separate logs (a shell-expanded glob) give the tables of the whole
    sweep too: tables sort by run, and trace sums are exact."""
    cfg = SweepConfig(**SMALL)  # type: ignore[arg-type]
    d = run_sweep(cfg, tmp_path / "d").path
    files = sorted(str(p) for p in Path(d).glob("shard-*.mcap"))
    whole = _tables(d)
    src = analysis.load(files[::-1])  # even in another order
    assert analysis.scenario_table(src.runs).equals(whole[1])
    assert analysis.turn_table(src.runs, src.legs).equals(whole[0])


# --------------------------------------------------------------------------- shard directories


def test_shard_directory_rules(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = SweepConfig(**{**SMALL, "seeds": range(0, 8), "trace": False, "pose_rate": 0.0})  # type: ignore[arg-type]
    out = tmp_path / "sweep"
    run_sweep(cfg, out)
    # a finished sweep's directory is replaced by the next sweep (as a file would be)
    again = run_sweep(cfg, out)
    assert open_log(again.path).runs.equals(read_runs(out))
    # a task checks that it sees this sweep's manifest (a directory every worker shares)
    with pytest.raises(ValueError, match="every worker mounts at the same path"):
        check_directory(str(out), "not-this-sweep")
    # an unfinished sweep: refused, read with recover, kept unless --force
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["complete"] = False
    manifest["shards"] = manifest["shards"][:1]
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / (shard_name(1) + ".0123456789ab.partial")).write_bytes(b"")  # a dead attempt
    os.remove(out / shard_name(1))
    with pytest.raises(LogError, match="unfinished sweep: 1 of 2 shards"):
        open_log(out)
    with pytest.raises(FileExistsError, match="unfinished sweep"):
        run_sweep(cfg, out)
    _one_line_error(
        capsys,
        ["aggregate", str(out)],
        "unfinished sweep",
        "--recover",
    )
    # recovered: the complete shard; the dead attempt holds nothing readable and is left out
    rec = open_log(out, recover=True)
    assert not rec.complete
    assert rec.n_complete == len(plan(cfg)[0])
    assert "recovered" in rec.describe()
    assert "nothing readable" in rec.describe()
    run_sweep(cfg, out, overwrite_partial=True)
    assert open_log(out).complete
    # not ours: never cleared
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a wpsim sweep's shards"):
        run_sweep(cfg, other)
    with pytest.raises(LogError, match="is a directory but not a wpsim shard directory"):
        open_log(other)
    with pytest.raises(LogError, match="no file matches"):
        open_log(tmp_path / "nothing-*.mcap")
    # a cluster needs a directory
    _one_line_error(
        capsys,
        ["sweep", "--scenarios", "turn-90", "--out", str(tmp_path / "x.mcap"), "--workers", "2"],
        "one .mcap file",
        "--out DIR",
    )


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs two cores to pin two workers",
)
def test_local_workers_are_pinned_to_a_core_each() -> None:
    """Every thread of each worker process on a core of its own, the cores this process may
    use; threads a task starts later inherit it."""
    from distributed import Client

    from wpsim.distributed import local_cluster

    def affinity() -> list[list[int]]:
        import threading as th

        later: list[set[int]] = []  # a thread started after the pinning, from its inside
        started = th.Thread(target=lambda: later.append(os.sched_getaffinity(0)))
        started.start()
        started.join()
        cores = {tuple(sorted(os.sched_getaffinity(int(t)))) for t in os.listdir("/proc/self/task")}
        cores.add(tuple(sorted(later[0])))
        return [list(c) for c in sorted(cores)]

    cluster = local_cluster(2)
    try:
        with Client(cluster, set_as_default=False) as client:
            seen = client.run(affinity)
    finally:
        cluster.close()
    assert all(len(c) == 1 and len(c[0]) == 1 for c in seen.values()), seen
    cores = sorted(c[0][0] for c in seen.values())
    assert len(set(cores)) == 2
    assert set(cores) <= os.sched_getaffinity(0)


def test_local_clusters_run_quiet() -> None:
    """wpsim's LocalClusters run without Dask's 10 ms profiler in the worker processes and
    with the slower health checks of :data:`wpsim.distributed.QUIET_CLUSTER` in the scheduler
    and the workers (what a sweep's CPU per run measured); the settings reach the spawned
    worker processes, not only this one."""
    from distributed import Client

    from wpsim.distributed import local_cluster

    def periodic(dask_worker) -> dict[str, float]:  # type: ignore[no-untyped-def]
        return {k: pc.callback_time for k, pc in dask_worker.periodic_callbacks.items()}

    cluster = local_cluster(1)
    try:
        with Client(cluster, set_as_default=False) as client:
            seen = list(client.run(periodic).values())
        scheduler = {k: pc.callback_time for k, pc in cluster.scheduler.periodic_callbacks.items()}
    finally:
        cluster.close()
    assert len(seen) == 1
    (worker,) = seen
    assert "profile" not in worker, worker
    assert "profile-cycle" not in worker, worker
    assert worker["monitor"] >= 2000, worker
    assert worker["memory_monitor"] >= 1000, worker
    assert worker["tick"] >= 1000, worker
    assert scheduler["tick"] >= 1000, scheduler
    assert scheduler["monitor"] >= 2000, scheduler


# --------------------------------------------------------------------------- faults


def test_a_worker_killed_mid_task_has_its_task_rerun(tmp_path: Path) -> None:
    """A real LocalCluster; a worker process is killed (SIGKILL) while it writes a shard. The
    scheduler re-runs the task; the sweep has every run exactly once, no partial shard is read
    as complete, and its numbers are those of an in-process sweep."""
    from distributed import Client

    from wpsim.distributed import local_cluster

    cfg = SweepConfig(  # four tasks of ~1 s each
        scenarios=("random",),
        seeds=range(0, 2000),
        controllers=("new",),
        t_max=40.0,
        pose_rate=0.0,
        batch_size=500,
    )
    assert len(plan(cfg)) == 4
    out = tmp_path / "faulty"
    cluster = local_cluster(2)
    client = Client(cluster, set_as_default=False)
    result: dict[str, object] = {}

    def sweep() -> None:
        try:
            result["sweep"] = run_sweep(
                cfg, out, engine=Engine(scheduler=cluster.scheduler_address)
            )
        except BaseException as exc:  # pragma: no cover - reported below
            result["error"] = exc

    worker = threading.Thread(target=sweep)
    try:
        pids = client.run(os.getpid)
        worker.start()
        deadline = time.monotonic() + 120
        victim = None
        while victim is None:  # a worker writing a shard: its task has a .partial attempt
            assert time.monotonic() < deadline, "no task started"
            assert worker.is_alive(), result
            writing = {int(p.name[6:12]) for p in out.glob("shard-*.partial")}
            for w, keys in client.processing().items():
                mine = {int(str(k).rsplit("-", 1)[1]) for k in keys} & writing
                if mine:
                    victim, shard = w, min(mine)
                    break
            else:
                time.sleep(0.01)
        os.kill(pids[victim], signal.SIGKILL)
        # killed mid-task: its attempt is left unfinished and the shard has no final file, so
        # the directory is not read as a complete sweep
        assert list(out.glob(f"{shard_name(shard)}.*.partial"))
        assert not (out / shard_name(shard)).exists()
        with pytest.raises(LogError, match="unfinished sweep"):
            open_log(out)
        worker.join(300)
        assert not worker.is_alive()
        assert "error" not in result, result.get("error")
        # the nanny restarted the killed worker: a new process
        assert set(client.run(os.getpid).values()) != set(pids.values())
    finally:
        client.close()
        cluster.close()
    log = open_log(out)
    assert log.complete
    assert (out / shard_name(shard)).exists()  # its task was re-run
    runs = log.runs
    assert runs["run"].to_list() == list(range(cfg.n_runs))  # every run exactly once
    assert runs["complete"].all()
    assert not list(out.glob("*.partial")), "leftover attempts are removed when complete"
    ref = run_sweep(cfg, tmp_path / "ref.mcap")
    assert runs.equals(read_runs(ref.path))


def test_unreachable_scheduler_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t0 = time.monotonic()
    _one_line_error(
        capsys,
        [
            "sweep",
            "--scenarios",
            "turn-90",
            "--out",
            str(tmp_path / "d"),
            "--scheduler",
            "tcp://127.0.0.1:9",
        ],
        "cannot reach the Dask scheduler at tcp://127.0.0.1:9",
    )
    assert time.monotonic() - t0 < 60  # a timeout, not a hang


USER_CONTROLLER = """
    from wpsim.controllers import Command

    class Ctrl:
        name = "mine"
        gain_names = ("k",)
        default_gains = (1.0,)
        gain_bounds = ((0.0, 2.0),)
        memory_size = 0

        def command(self, err, ref, gains, memory):
            return Command(ref.robot.v_ref * err.cos_theta_e, gains[:, 0] * err.sin_theta_e)
"""


def test_a_worker_without_the_users_controller_is_one_line_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A cluster started by hand (``dask scheduler``, ``dask worker``) whose worker lacks the
    user's module, importable here (sys.path) but not in the worker's process."""
    import subprocess

    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "wpsim_user_dask.py").write_text(textwrap.dedent(USER_CONTROLLER))
    monkeypatch.syspath_prepend(str(mods))
    file = tmp_path / "scheduler.json"
    # the worker imports the wpsim under test (a PYTHONPATH such as a worktree's) but never the
    # user's module
    env = dict(os.environ)
    keep = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != str(mods)]
    env["PYTHONPATH"] = os.pathsep.join(keep)
    dask = [sys.executable, "-m", "dask"]
    procs = [
        subprocess.Popen(
            [*dask, "scheduler", "--scheduler-file", str(file), "--port", "0", "--no-dashboard"],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [*dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                cwd=tmp_path,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        argv = ["sweep", "--scenarios", "turn-90", "--out", str(tmp_path / "d")]
        _one_line_error(
            capsys,
            [*argv, "--controllers", "wpsim_user_dask:Ctrl", "--scheduler", address],
            "cannot run the job: controller 'wpsim_user_dask:Ctrl'",
            "install the controller's module on every worker",
        )
        assert not (tmp_path / "d").exists() or not list((tmp_path / "d").glob("shard-*"))
        # the same cluster runs a sweep of the built-in controllers
        assert main([*argv, "--force", "--scheduler", address]) == 0
        assert open_log(tmp_path / "d").complete
    finally:
        for p in procs[::-1]:
            p.terminate()
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:  # pragma: no cover
                p.kill()
                p.wait()
        sys.modules.pop("wpsim_user_dask", None)


# --------------------------------------------------------------------------- tuning


def test_a_tuning_gets_the_same_front_in_process_and_distributed() -> None:
    from wpsim.tune.run import tune

    keys = TuneKeys(controller="new", evaluations=160, particles=40, scenario="random", n_paths=2)
    here = tune(keys.config())
    there = tune(keys.merged(TuneKeys(workers=2)).config())
    assert np.array_equal(here.front_X, there.front_X)
    assert np.array_equal(here.front_F, there.front_F)
    assert np.array_equal(here.pareto.history_F, there.pareto.history_F, equal_nan=True)
    assert here.summary(timings=False) == there.summary(timings=False)


def test_the_report_reads_a_shard_directory_as_one_sweep(tmp_path: Path) -> None:
    from wpsim.report.inputs import load_inputs

    cfg = SweepConfig(**{**SMALL, "seeds": range(0, 8), "pose_rate": 0.0})  # type: ignore[arg-type]
    d = run_sweep(cfg, tmp_path / "d").path
    inputs = load_inputs([d])
    (only,) = inputs.files
    assert only.kind == "sweep log"
    assert only.size == sum(f.stat().st_size for f in Path(d).iterdir())
    assert inputs.runs.height == cfg.n_runs
    assert inputs.runs.drop("log").equals(read_runs(d))
