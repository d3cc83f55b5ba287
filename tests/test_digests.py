"""Digests of the main job's results (wpsim.digests, ``wpsim reproduce`` and its ``--check``):
equal tables give equal digests, a changed cell changes the digest, ``--check`` prints "same"
or names the tables that differ."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wpsim import digests
from wpsim.mainjob import MainJob

ROOT = Path(__file__).resolve().parents[1]


def _table() -> pl.DataFrame:
    rng = np.random.default_rng(5)
    n = 50
    return pl.DataFrame(
        {
            "run": np.arange(n, dtype=np.uint32),
            "controller": rng.choice(["new", "standard", "stanley"], n),
            "mean_cross_track": rng.standard_normal(n) * 3.0,
            "time_to_goal": pl.Series(rng.random(n) * 30.0).scatter([3, 7], None),
            "arrived": rng.random(n) < 0.8,
            "gains": [list(rng.random(int(k))) for k in rng.integers(0, 4, n)],
            "batch": rng.integers(0, 4, n).astype(np.uint32),  # the sweep's partition
            "log_start": rng.integers(0, 10**9, n),
        }
    )


def test_equal_tables_give_equal_digests_in_any_row_or_column_order() -> None:
    df = _table()
    d = digests.frame_digest(df)
    assert len(d) == 64
    assert digests.frame_digest(df.clone()) == d
    shuffled = df.sample(fraction=1.0, shuffle=True, seed=1).select(reversed(df.columns))
    assert digests.frame_digest(shuffled) == d
    # where a run sits in the log (batch, time window) is not a result
    moved = df.with_columns(pl.col("batch").reverse(), pl.col("log_start") + 7)
    assert digests.frame_digest(moved) == d


def _one_ulp(df: pl.DataFrame, row: int) -> pl.DataFrame:
    v = df["mean_cross_track"].to_numpy().copy()
    v[row] = np.nextafter(v[row], np.inf)
    return df.with_columns(pl.Series("mean_cross_track", v))


def _set(df: pl.DataFrame, column: str, row: int, value: object) -> pl.DataFrame:
    values = df[column].to_list()
    values[row] = value
    return df.with_columns(pl.Series(column, values, dtype=df.schema[column]))


@pytest.mark.parametrize(
    "change",
    [
        lambda df: _one_ulp(df, 17),
        lambda df: _set(df, "time_to_goal", 3, 1.0),  # a null becomes a value
        lambda df: _set(df, "time_to_goal", 4, None),  # a value becomes a null
        lambda df: _set(df, "controller", 9, "rpp"),
        lambda df: _set(df, "arrived", 11, not df["arrived"][11]),
        lambda df: _set(df, "run", 12, 999),
    ],
    ids=["float-ulp", "null-to-value", "value-to-null", "string", "bool", "integer"],
)
def test_a_changed_cell_changes_the_digest(change: object) -> None:
    df = _table()
    changed = change(df)  # type: ignore[operator]
    assert not changed.equals(df)
    assert digests.frame_digest(changed) != digests.frame_digest(df)


def test_a_changed_list_element_or_column_changes_the_digest() -> None:
    df = _table()
    d = digests.frame_digest(df)
    gains = df["gains"].to_list()
    gains[20] = [*gains[20], 0.5]
    assert digests.frame_digest(df.with_columns(pl.Series("gains", gains))) != d
    gains = df["gains"].to_list()
    i = next(i for i, g in enumerate(gains) if g)
    gains[i] = [-g for g in gains[i]]
    assert digests.frame_digest(df.with_columns(pl.Series("gains", gains))) != d
    assert digests.frame_digest(df.rename({"arrived": "arrival"})) != d
    assert digests.frame_digest(df.head(49)) != d
    # -0.0 and 0.0 are different bits; every NaN is the same
    zero = df.with_columns(pl.lit(0.0).alias("z"))
    assert digests.frame_digest(zero) != digests.frame_digest(zero.with_columns(z=pl.lit(-0.0)))
    nan = np.frombuffer(np.array([0x7FF8000000000001], dtype=np.uint64).tobytes(), np.float64)
    one, other = zero.with_columns(z=pl.lit(float("nan"))), zero.with_columns(z=pl.lit(nan[0]))
    assert digests.frame_digest(one) == digests.frame_digest(other)


def test_json_digests_leave_out_timings_and_see_every_float_bit() -> None:
    summary = {
        "front": [{"gains": {"k1": 0.25, "k2": 19.5}, "objectives": {"ct": 3.5}}],
        "selected": {"index": 0},
        "timings_s": {"total": 12.0},
        "evaluations_per_s": 80.0,
    }
    d = digests.json_digest(summary)
    later = json.loads(json.dumps(summary)) | {"timings_s": {"total": 99.0}}
    assert digests.json_digest(later) == d
    assert digests.json_digest(dict(reversed(list(summary.items())))) == d
    nudged = json.loads(json.dumps(summary))
    nudged["front"][0]["gains"]["k1"] = float(np.nextafter(0.25, 1.0))
    assert digests.json_digest(nudged) != d


def test_compare_names_what_differs() -> None:
    a = {"x: runs": "1" * 64, "x: turns": "2" * 64, "t: A": "3" * 64}
    same = digests.compare(a, dict(a))
    assert same.equal
    assert same.lines("ref.json") == ["same: all 3 digests match ref.json"]
    b = {"x: runs": "1" * 64, "x: turns": "f" * 64, "u: A": "3" * 64}
    diff = digests.compare(a, b)
    assert not diff.equal
    assert diff.differ == ("x: turns",)
    assert diff.only_theirs == ("u: A",)
    assert diff.only_mine == ("t: A",)
    assert "differ from ref.json: x: turns" in diff.lines("ref.json")


def test_job_files_name_every_result_of_the_main_job() -> None:
    job = MainJob.from_toml(ROOT / "data" / "main.toml")
    files = digests.job_files(job)
    assert len(files) == len(set(files))
    assert job.report is not None
    assert set(job.report.inputs) <= set(files)
    assert "data/runs/peers/tune-new-smpso-seed0.json" in files  # the random sweep's --tuned
    assert "data/runs/tune-new-smpso-seed0.json" not in files  # the same tuning as its .mcap log
    assert digests.job_file(job) == digests.DEFAULT_FILE  # beside the steps' logs directory


def _wpsim(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "wpsim", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


@pytest.fixture(scope="module")
def small_job(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small main job run by ``wpsim reproduce``: Table III's sweep at one start heading and
    a 40-evaluation tuning, in a directory of its own."""
    top = tmp_path_factory.mktemp("job")
    (top / "data" / "sweeps").mkdir(parents=True)
    (top / "data" / "sweeps" / "paper.toml").write_text(
        'scenarios = ["paper"]\ncontrollers = ["standard", "new"]\n'
        "[gains]\nstandard = [0.03, 7.13, 7.02]\nnew = [1.51, 45.84]\n"
    )
    (top / "data" / "main.toml").write_text(
        'logs = "data/runs/logs"\n'
        '[[step]]\nname = "paper sweep"\n'
        'args = ["sweep", "data/sweeps/paper.toml", "--out", "data/runs/paper.mcap"]\n'
        '[[step]]\nname = "tune new"\n'
        'args = ["tune", "--controller", "new", "--evaluations", "40", "--particles", "10",'
        ' "--validation-replicates", "2", "--out", "data/runs"]\n'
    )
    done = _wpsim(top, "reproduce", "--jobs", "1")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"in {digests.DEFAULT_FILE}" in done.stdout
    return top


def test_reproduce_writes_a_digest_per_result_table(small_job: Path) -> None:
    found, about = digests.read(str(small_job / digests.DEFAULT_FILE))
    assert set(found) == {
        *(f"data/runs/paper.mcap: {t}" for t in ("runs", "scenarios", "turns", "table3")),
        "data/runs/tune-new-smpso-seed0.json: front",
        "data/runs/tune-new-smpso-seed0.json: A",
    }
    assert about["wpsim"]
    text = (small_job / digests.DEFAULT_FILE).read_text()
    assert str(small_job) not in text  # no absolute paths


def test_check_prints_same_or_names_the_tables_that_differ(small_job: Path) -> None:
    mine = small_job / digests.DEFAULT_FILE
    same = _wpsim(small_job, "reproduce", "--check", str(mine))
    assert (same.returncode, same.stderr) == (0, "")
    assert same.stdout.startswith("same: all 6 digests match")
    body = json.loads(mine.read_text())
    body["digests"]["data/runs/paper.mcap: table3"] = "0" * 64
    body["about"]["numpy"] = "0.0"
    other = small_job / "other.json"
    other.write_text(json.dumps(body))
    diff = _wpsim(small_job, "reproduce", "--check", str(other))
    assert diff.returncode == 1
    assert f"differ from {other}: data/runs/paper.mcap: table3\n" in diff.stdout
    assert "5 of 6 shared digests match" in diff.stdout
    assert "numpy 0.0 there" in diff.stdout


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (None, "No such file"),
        ("{not json", "is not JSON"),
        ('{"format": "other"}', "format 'other'"),
        ('{"format": "wpsim-digests-1", "digests": {"a": "b"}}', "sha256 hex digests"),
    ],
)
def test_a_bad_check_file_is_one_line_exit_2(
    small_job: Path, content: str | None, needle: str
) -> None:
    bad = small_job / "bad.json"
    bad.unlink(missing_ok=True)
    if content is not None:
        bad.write_text(content)
    out = _wpsim(small_job, "reproduce", "--check", str(bad))
    assert out.returncode == 2
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1
    assert needle in out.stderr
