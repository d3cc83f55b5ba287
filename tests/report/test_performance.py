"""The report's performance section (wpsim.report.sections.performance): it shows the benchmark
page's manifest (performance.json) and copies its figures, and a missing or malformed manifest
is a one-line notice naming the problem and the commands, with nothing copied."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path
from typing import Any

import pytest

from wpsim.cli import main
from wpsim.report.build import BuiltReport, build
from wpsim.report.model import Section
from wpsim.report.sections import performance

#: A 1×1 PNG and a tiny SVG: the section copies files, it does not read them.
PNG = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR4nGNgYPgPAAEDAQAIicLsAAAAAElFTkSuQmCC"
)
SVG = b'<?xml version="1.0"?><svg xmlns="http://www.w3.org/2000/svg" width="1" height="1"/>'

TABLE_TEXT = "group        robot-steps/s\nsim          1.23e+07\nlogging      4.56e+06"


def _manifest() -> dict[str, Any]:
    return {
        "format": "wpsim-performance/1",
        "machine": "test-machine (2 cores)",
        "timer": "process_time",
        "runs": 4,
        "latest_run": 4,
        "commit": "abc1234",
        "date": "2025-01-02T03:04:05+00:00",
        "summary": "The simulator runs 12.3 M robot-steps/s, 1.05× the previous run.",
        "figures": [
            {
                "stem": "performance_history",
                "files": ["performance_history.png", "performance_history.svg"],
                "title": "Throughput history",
                "caption": "Throughput of each benchmark group over the saved runs.",
            },
            {
                "stem": "bench_extra",
                "files": ["bench_extra.png", "bench_extra.svg"],
                "title": "Another figure",
                "caption": "A figure the page lists beyond today's two.",
            },
        ],
        "tables": [{"title": "Latest run: throughput", "text": TABLE_TEXT}],
        "commands": {"record": "nox -s bench", "page": "python -m bench.track page"},
        "comparison": None,  # a key the report does not know: ignored
    }


def _page(folder: Path, manifest: dict[str, Any] | None = None) -> Path:
    """A benchmark page in ``folder``: the manifest and every file it lists."""
    folder.mkdir(parents=True, exist_ok=True)
    manifest = _manifest() if manifest is None else manifest
    for fig in manifest["figures"]:
        for name in fig["files"]:
            (folder / name).write_bytes(PNG if name.endswith(".png") else SVG)
    (folder / "performance.json").write_text(json.dumps(manifest), encoding="utf-8")
    return folder


def _section(built: BuiltReport) -> Section:
    (section,) = [s for s in built.report.sections if s.key == "performance"]
    return section


@pytest.fixture(scope="module")
def shown(fixture_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> BuiltReport:
    page = _page(tmp_path_factory.mktemp("perf-page"))
    out = tmp_path_factory.mktemp("perf-report")
    return build([fixture_logs["tune-new"]], name="perf", out_dir=out, performance_dir=page)


def test_the_manifest_is_shown_and_its_figures_copied(shown: BuiltReport) -> None:
    section = _section(shown)
    assert not section.missing
    assert section.paragraphs[0] == _manifest()["summary"]
    assert "Run 4 of 4 (commit abc1234, 2025-01-02T03:04:05+00:00)" in section.paragraphs[1]
    assert [f.stem for f in section.figures] == ["performance_history", "bench_extra"]
    assert [f.caption for f in section.figures] == [f["caption"] for f in _manifest()["figures"]]
    assert {"performance_history", "bench_extra"} <= set(shown.figures)
    for stem in ("performance_history", "bench_extra"):
        assert (shown.directory / "figures" / f"{stem}.png").read_bytes() == PNG
        assert (shown.directory / "figures" / f"{stem}.svg").read_bytes() == SVG
    assert section.command == "nox -s bench && python -m bench.track page"
    md = shown.markdown.read_text(encoding="utf-8")
    assert "**Latest run: throughput**" in md
    assert "```text\n" + TABLE_TEXT + "\n```" in md
    page = shown.html.read_text(encoding="utf-8")
    assert "<pre><code>" + TABLE_TEXT + "</code></pre>" in page
    for ref in re.findall(r'(?:src|href)="(figures/[^"]+)"', page):
        assert (shown.directory / ref).is_file(), ref


def _without(key: str) -> dict[str, Any]:
    m = _manifest()
    del m[key]
    return m


def _with(**changes: Any) -> dict[str, Any]:
    return {**_manifest(), **changes}


def _figure(**changes: Any) -> dict[str, Any]:
    m = _manifest()
    m["figures"] = [{**m["figures"][0], **changes}]
    return m


@pytest.mark.parametrize(
    ("manifest", "problem"),
    [
        (_with(format="wpsim-performance/2"), "has format 'wpsim-performance/2'"),
        (_without("format"), "has format None"),
        (_without("summary"), "lacks the key 'summary'"),
        (_with(runs="four"), "lacks the key 'runs'"),
        (_with(date="yesterday"), "is not ISO 8601"),
        (_with(runs=0, latest_run=None, commit=None, figures=[]), "holds no saved benchmark run"),
        (_with(commands={"record": "nox -s bench"}), "commands lacks the string"),
        (_with(tables=[{"title": "t"}]), "tables[0] lacks"),
        (_figure(files=["performance_history.png"]), "files lack performance_history.svg"),
        (_figure(files=["../x.png"]), "is not a plain file name"),
        (_figure(stem="fig5-pareto", files=["fig5-pareto.png", "fig5-pareto.svg"]), "report's own"),
    ],
)
def test_a_malformed_manifest_is_a_notice(
    manifest: dict[str, Any], problem: str, fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    page = tmp_path / "page"
    page.mkdir()
    (page / "performance.json").write_text(json.dumps(manifest), encoding="utf-8")
    names = ["performance_history.png", "performance_history.svg"]
    names += [n for f in manifest.get("figures", []) for n in f["files"] if "/" not in n]
    for name in names:  # every plain file listed is there: the problem is the one named
        (page / name).write_bytes(PNG)
    built = build(
        [fixture_logs["tune-new"]], name="bad", out_dir=tmp_path / "out", performance_dir=page
    )
    _check_notice(built, problem)


def test_a_listed_file_that_is_missing_is_a_notice(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    page = _page(tmp_path / "page")
    (page / "bench_extra.svg").unlink()
    built = build(
        [fixture_logs["tune-new"]], name="bad", out_dir=tmp_path / "out", performance_dir=page
    )
    _check_notice(built, "listed file bench_extra.svg is not in")


def test_a_manifest_that_is_not_json_is_a_notice(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    page = tmp_path / "page"
    page.mkdir()
    (page / "performance.json").write_text("{not json", encoding="utf-8")
    built = build(
        [fixture_logs["tune-new"]], name="bad", out_dir=tmp_path / "out", performance_dir=page
    )
    _check_notice(built, "is not JSON")


def _check_notice(built: BuiltReport, problem: str) -> None:
    section = _section(built)
    assert not section.figures
    assert not section.paragraphs
    (notice,) = section.missing
    assert "\n" not in notice
    assert problem in notice, notice
    assert "`nox -s bench`" in notice
    assert "`python -m bench.track page`" in notice
    assert notice in built.report.missing
    files = list((built.directory / "figures").iterdir())
    assert not any(p.name.startswith(("performance_", "bench_")) for p in files), files
    assert all(p.read_bytes() != PNG for p in files), "a page file was copied"


def test_default_folder_is_reports_performance_of_wpsims_checkout(
    fixture_logs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    built = build([fixture_logs["tune-new"]], name="o", out_dir=tmp_path / "o")
    assert "performance" not in {s.key for s in built.report.sections}  # not wpsim's checkout
    from wpsim.report import jobs

    monkeypatch.setattr(jobs, "in_checkout", lambda: True)  # now it is
    built = build([fixture_logs["tune-new"]], name="a", out_dir=tmp_path / "a")
    assert "no reports/performance/performance.json" in _section(built).missing[0]
    _page(tmp_path / "reports" / "performance")
    built = build([fixture_logs["tune-new"]], name="b", out_dir=tmp_path / "b")
    assert not _section(built).missing
    assert (tmp_path / "b" / "figures" / "bench_extra.svg").is_file()


def test_cli_takes_the_folder(
    fixture_logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    page = _page(tmp_path / "bench-page")
    out = tmp_path / "out"
    argv = ["report", "--out", str(out), "--performance", str(page), str(fixture_logs["tune-new"])]
    assert main(argv) == 0
    assert "performance page" not in capsys.readouterr().out
    assert (out / "figures" / "performance_history.png").read_bytes() == PNG


def test_read_manifest_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(performance.ManifestError, match=r"no .*performance\.json"):
        performance.read_manifest(tmp_path)
    m = performance.read_manifest(_page(tmp_path / "ok"))
    assert m.command == "nox -s bench && python -m bench.track page"
