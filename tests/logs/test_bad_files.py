"""Bad files get a clear error naming the file and the problem: not MCAP, corrupted, truncated,
a schema wpsim does not know, an MCAP file that is not a wpsim log."""

from __future__ import annotations

from pathlib import Path

import pytest

from wpsim.cli import main
from wpsim.logs import LogError, open_log
from wpsim.logs.mcapio import open_mcap


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


def test_not_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("x,y\n0,0\n")
    with pytest.raises(LogError, match="not an MCAP file") as info:
        open_log(bad)
    assert str(bad) in str(info.value)
    _one_line_error(capsys, ["aggregate", str(bad)], str(bad), "not an MCAP file")


def test_empty_file(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match=r"empty\.mcap: not an MCAP file \(an empty file\)"):
        open_log(empty)


def test_missing_file_and_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(capsys, ["aggregate", str(tmp_path / "nope.mcap")], "does not exist")
    _one_line_error(capsys, ["aggregate", str(tmp_path)], "is a directory")


def test_truncated_file(small_log: str, tmp_path: Path, capsys) -> None:
    data = Path(small_log).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="truncated or unfinished MCAP file"):
        open_log(cut)
    _one_line_error(capsys, ["aggregate", str(cut)], str(cut), "truncated", "--recover")
    assert main(["aggregate", str(cut), "--recover", "--out", str(tmp_path / "a")]) == 0


def _chunk_payload(path: str) -> tuple[int, int]:
    mf = open_mcap(path)
    big = max(mf.chunks, key=lambda c: c.compressed_size)
    return big.data_offset, big.compressed_size


def test_corrupted_chunk(small_log: str, tmp_path: Path, capsys) -> None:
    data = bytearray(Path(small_log).read_bytes())
    offset, size = _chunk_payload(small_log)
    for i in range(offset + size // 3, offset + size // 3 + 64):
        data[i] ^= 0x5A
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    log = open_log(bad)  # the runs are in other (small) chunks
    with pytest.raises(LogError, match=r"flipped\.mcap: corrupted: the chunk at byte \d+"):
        log.trace().collect()
    # the per-turn tables read the legs, not the trace: a damaged legs chunk stops them
    assert main(["aggregate", str(bad), "--out", str(tmp_path / "agg")]) == 0
    mf = open_mcap(small_log)
    legs = next(cid for cid, ch in mf.channels.items() if ch.topic == "/wpsim/legs")
    chunk = max((c for c in mf.chunks if c.channels == {legs}), key=lambda c: c.compressed_size)
    data = bytearray(Path(small_log).read_bytes())
    for i in range(chunk.data_offset + 20, chunk.data_offset + 40):
        data[i] ^= 0x5A
    bad_legs = tmp_path / "legs.mcap"
    bad_legs.write_bytes(bytes(data))
    _one_line_error(capsys, ["aggregate", str(bad_legs)], str(bad_legs), "corrupted")


def test_corrupted_summary(small_log: str, tmp_path: Path) -> None:
    data = bytearray(Path(small_log).read_bytes())
    data[-60] ^= 0xFF  # inside the summary offsets, covered by the summary CRC
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupted: the summary section fails its CRC check"):
        open_log(bad)


def test_corrupted_footer(small_log: str, tmp_path: Path) -> None:
    data = bytearray(Path(small_log).read_bytes())
    data[-8 - 29 + 9 : -8 - 29 + 17] = (10**12).to_bytes(8, "little")  # summary_start
    bad = tmp_path / "footer.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupted: the footer points outside the file"):
        open_log(bad)


def _foreign_mcap(path: Path, schema_name: str, encoding: str, topic: str) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(schema_name, encoding, b'{"type": "object"}')
        cid = w.register_channel(topic, "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()


def test_unknown_schema(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "foreign.mcap"
    _foreign_mcap(bad, "acme.Telemetry", "jsonschema", "/acme")
    with pytest.raises(LogError, match=r"schema 'acme\.Telemetry' .* that wpsim does not know"):
        open_log(bad)
    _one_line_error(capsys, ["aggregate", str(bad)], str(bad), "acme.Telemetry", "does not know")


def test_known_name_but_other_schema(tmp_path: Path) -> None:
    bad = tmp_path / "other.mcap"
    _foreign_mcap(bad, "wpsim.TraceBlock", "protobuf", "/wpsim/trace")
    with pytest.raises(LogError, match="is not the one this wpsim version writes"):
        open_log(bad)


def test_mcap_without_wpsim_channels(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "empty-sweep.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.finish()
    with pytest.raises(LogError, match="not a wpsim sweep log"):
        open_log(path)
