"""No data lost: a sweep killed with SIGKILL leaves ``<out>.partial`` whose completed chunks are
all readable; truncating a complete file anywhere loses only what follows the cut."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wpsim.cli import main
from wpsim.logs import LogError, open_log, partial_path
from wpsim.logs.mcapio import open_mcap
from wpsim.logs.writer import KILL_AFTER_RUNS_ENV
from wpsim.sweep import SweepConfig, run_sweep

#: The sweep kills itself right after this many runs are in the file (the writer's test hook).
KILL_AFTER = 20


def test_sigkill_mid_sweep_leaves_a_recoverable_partial_file(tmp_path, capsys) -> None:
    """The sweep SIGKILLs itself (``wpsim.logs.writer.KILL_AFTER_RUNS_ENV``) right after its
    20th run's metrics reach the OS, in its third batch of 8: a deterministic point, with
    trace rows, legs and poses of runs in flight written after the last complete run."""
    out = tmp_path / "killed.mcap"
    partial = partial_path(out)
    cmd = [
        sys.executable,
        "-m",
        "wpsim",
        "sweep",
        "--scenarios",
        "random",
        "--seeds",
        "0:64",
        "--controllers",
        "new",
        "--batch-size",
        "8",
        "--t-max",
        "40",
        "--out",
        str(out),
    ]
    env = {**os.environ, KILL_AFTER_RUNS_ENV: str(KILL_AFTER)}
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert not out.exists(), "the final name appears only once the file is complete"

    copy = tmp_path / "copy.mcap"  # the same bytes under a normal name: refused...
    copy.write_bytes(Path(partial).read_bytes())
    with pytest.raises(LogError, match="truncated or unfinished"):
        open_log(copy)
    assert open_log(copy, recover=True).n_complete == KILL_AFTER  # ...unless asked to recover
    log = open_log(partial)
    assert not log.complete
    assert log.n_complete == KILL_AFTER  # every run written before the kill, and no other
    assert KILL_AFTER < log.n_runs < 64  # the runs of the batch in flight were started
    complete = log.runs.filter(pl.col("complete"))
    # every complete run has its full trace: n + 1 samples
    counts = (
        log.trace()
        .group_by("run")
        .agg(pl.len().alias("rows"))
        .collect()
        .join(complete.select("run", "steps"), on="run", how="inner")
    )
    assert counts.height == complete.height
    assert (counts["rows"] == counts["steps"] + 1).all()
    # and its metrics are those of an uninterrupted sweep of the same runs
    ids = complete["run"].to_list()
    again = run_sweep(
        SweepConfig(
            name="again",
            scenarios=("random",),
            seeds=tuple(ids),
            controllers=("new",),
            batch_size=8,
            t_max=40.0,
            trace=False,
            pose_rate=0.0,
        ),
        tmp_path / "again.mcap",
    )
    ref = open_log(again.path).runs
    assert ref["mean_cross_track"].to_list() == complete.sort("run")["mean_cross_track"].to_list()

    # wpsim aggregate reports what it recovered, and uses it
    capsys.readouterr()
    assert main(["aggregate", str(partial), "--out", str(tmp_path / "agg")]) == 0
    err = capsys.readouterr().err
    assert f"recovered {log.n_complete} complete runs of {log.n_runs} started" in err
    scen = pl.read_parquet(tmp_path / "agg" / "killed.scenarios.parquet")
    assert scen["n_runs"].sum() == log.n_complete


def test_truncation_anywhere_keeps_every_complete_chunk(tmp_path) -> None:
    cfg = SweepConfig(
        name="t",
        scenarios=("random",),
        seeds=tuple(range(12)),
        controllers=("new",),
        batch_size=4,
        t_max=10.0,
    )
    full = run_sweep(cfg, tmp_path / "full.mcap").path
    data = Path(full).read_bytes()
    ref = open_log(full)
    n_rows = ref.trace().select(pl.len()).collect().item()
    previous = -1
    recovered = []
    head = tmp_path / "head.mcap"  # cut before the first channel: nothing to recover
    head.write_bytes(data[:20])
    with pytest.raises(LogError, match="not a wpsim sweep log"):
        open_log(head, recover=True)
    first_chunk = open_mcap(full).chunks[0].offset  # before it: metadata, schemas, channels
    for cut in np.linspace(first_chunk + 1, len(data) - 1, 12).astype(int):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        with pytest.raises(LogError, match="truncated or unfinished") as info:
            open_log(part)
        assert str(part) in str(info.value)
        log = open_log(part, recover=True)
        assert log.n_complete >= previous, "a longer prefix never loses runs"
        previous = log.n_complete
        recovered.append(previous)
        runs = log.runs.filter(pl.col("complete"))
        want = ref.runs.filter(pl.col("run").is_in(runs["run"].to_list()))
        assert runs.drop("complete").equals(want.drop("complete"))
        rows = log.trace().select(pl.len()).collect().item()
        assert rows <= n_rows
    assert recovered[0] < ref.n_runs, "an early cut loses the runs after it"
    assert recovered[-1] == ref.n_runs, "a cut in the summary loses no run"


def test_a_leftover_partial_file_is_not_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "x.mcap"
    open(partial_path(out), "wb").close()
    args = [
        "sweep",
        "--scenarios",
        "turn-45",
        "--controllers",
        "new",
        "--t-max",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "x.mcap.partial exists" in err
    assert main([*args, "--force"]) == 0
    assert out.exists()
    assert not os.path.exists(partial_path(out))
