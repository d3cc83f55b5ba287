"""The log writers' worker thread (:class:`wpsim.logs.mcapio.SerialWorker`): calls run in
submission order, the caller waits once ``depth`` calls are queued, the first error is kept
(the calls after it skipped) and raised by the writer's next call naming its file, and what is
queued is run on close."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from wpsim.logs.mcapio import McapWriter, SerialWorker


def test_calls_run_in_order_and_close_runs_what_is_queued() -> None:
    worker = SerialWorker("test-order", 3)
    seen: list[int] = []
    for i in range(50):
        worker.submit(lambda i=i: (time.sleep(0.001 * (i % 3)), seen.append(i)))
    worker.close()
    assert seen == list(range(50))


def test_the_caller_waits_when_depth_calls_are_queued() -> None:
    worker = SerialWorker("test-depth", 2)
    gate = threading.Event()
    worker.submit(gate.wait)  # running
    worker.submit(lambda: None)  # queued: 2 in flight
    done = threading.Event()

    def third() -> None:
        worker.submit(lambda: None)
        done.set()

    t = threading.Thread(target=third)
    t.start()
    assert not done.wait(0.2)  # blocked until a call finishes
    gate.set()
    assert done.wait(5.0)
    t.join()
    worker.drain()
    worker.close()


def test_the_first_error_is_kept_and_later_calls_are_skipped() -> None:
    worker = SerialWorker("test-error", 4)
    ran: list[str] = []

    def fail() -> None:
        raise OSError("disk full")

    worker.submit(ran.append, "before")
    worker.submit(fail)
    worker.submit(ran.append, "after")
    worker.drain()
    assert ran == ["before"]
    error = worker.take_error()
    assert isinstance(error, OSError)
    assert str(error) == "disk full"
    assert worker.take_error() is None  # handed over once
    worker.submit(ran.append, "again")
    worker.close()
    assert ran == ["before", "again"]


def test_a_failed_write_is_raised_by_the_writers_next_call(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    w = McapWriter(path)
    sid = w.register_schema("s", "protobuf", b"")
    cid = w.register_channel("/t", "protobuf", sid)
    w.add_message(cid, 0, [b"1"])
    w.flush()

    def broken(data: object) -> None:
        raise OSError("no space left on device")

    w._write = broken  # type: ignore[method-assign]  # every later write fails
    w.add_message(cid, 1, [b"2"])
    w.close_chunk()
    w._worker.drain()
    with pytest.raises(OSError, match=rf"{path}: writing failed: no space left on device"):
        w.add_metadata("m", {"k": "v"})
    w.close()


def test_a_failure_on_the_log_thread_is_raised_by_the_sweep_logs_next_call(
    tmp_path: Path,
) -> None:
    """A run the log thread cannot encode (a gain that is not a number) fails there; the sweep's
    next call raises it, naming the partial file, and the file keeps what came before."""
    from tests.logs.conftest import run_info
    from wpsim.logs import SweepLog, open_log

    path = tmp_path / "s.mcap"
    log = SweepLog(path, metadata={"command_line": "test"}, pose_rate=0.0)
    bad = run_info(0, 0, 0, [[0.0, 0.0], [100.0, 0.0]], gains=["one", "two"])
    log.begin_batch(0, [bad], controller="new", dt=0.01)
    with pytest.raises(RuntimeError, match=rf"{path}\.partial: writing the log failed"):
        log._drain()
    log.abort()
    assert open_log(f"{path}.partial").n_runs == 0
