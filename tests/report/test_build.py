"""The report (wpsim.report.build and ``wpsim report``): built from fixture logs alone, every
image it references exists, its tables equal the aggregations of the logs, it escapes what it
reads, and it renders the parts it has when the inputs lack some."""

from __future__ import annotations

import hashlib
import html
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from tests.report.conftest import HOSTILE, HOSTILE_CONTROLLER
from wpsim.cli import main
from wpsim.logs import read_runs
from wpsim.paper import PAPER_TABLE3, table3
from wpsim.report import build as rb
from wpsim.report import reproducibility as rr
from wpsim.report.build import build
from wpsim.report.inputs import load_inputs


@pytest.fixture(scope="module")
def no_performance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder without a benchmark page (the tests do not depend on the working directory's
    reports/performance/; tests/report/test_performance.py covers the section)."""
    return tmp_path_factory.mktemp("no-performance")


@pytest.fixture(scope="module")
def full(
    fixture_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory, no_performance: Path
) -> rb.BuiltReport:
    out = tmp_path_factory.mktemp("report-full")
    return build(
        list(fixture_logs.values()), name="full", out_dir=out, performance_dir=no_performance
    )


def _html(built: rb.BuiltReport) -> str:
    return built.html.read_text(encoding="utf-8")


def _md(built: rb.BuiltReport) -> str:
    return built.markdown.read_text(encoding="utf-8")


def _md_prose(md: str) -> str:
    """Markdown without its fenced code blocks (whose content GitHub shows literally)."""
    return re.sub(r"^(`{3,})[^\n]*\n.*?^\1\s*$", "", md, flags=re.S | re.M)


def _html_table(page: str, key: str) -> list[list[str]]:
    """Cells (unescaped) of the HTML table with id table-<key>, header row first."""
    m = re.search(rf'<table id="table-{re.escape(key)}">(.*?)</table>', page, re.S)
    assert m, f"no table {key!r} in the page"
    rows = re.findall(r"<tr>(.*?)</tr>", m.group(1), re.S)
    return [
        [html.unescape(c) for c in re.findall(r"<t[hd][^>]*>(.*?)</t[hd]>", r, re.S)] for r in rows
    ]


# --------------------------------------------------------------------------- files


def test_writes_both_pages_and_every_referenced_image_exists(full: rb.BuiltReport) -> None:
    page, md = _html(full), _md(full)
    assert full.html == full.directory / "index.html"
    assert full.markdown == full.directory / "README.md"
    refs = re.findall(r'(?:src|href)="([^"#]+)"', page)
    refs += re.findall(r"(?<!\\)\]\(([^)\s]+)\)", _md_prose(md))  # links, not \[escaped\]
    assert refs, "the report references no figure"
    for ref in refs:
        assert not re.match(r"[a-z]+:", ref), f"non-relative reference {ref!r}"
        assert (full.directory / html.unescape(ref)).is_file(), ref
    for stem in full.figures:
        for ext in (".png", ".svg"):
            f = full.directory / "figures" / f"{stem}{ext}"
            assert f.stat().st_size > 1000, f
        assert f"figures/{stem}.png" in page
        assert f"figures/{stem}.png" in md
    assert (full.directory / "figures" / "fig7-complex.png").read_bytes()[
        :8
    ] == b"\x89PNG\r\n\x1a\n"
    assert (
        (full.directory / "figures" / "fig7-complex.svg")
        .read_text()[:200]
        .lstrip()
        .startswith("<?xml")
    )


def test_page_needs_no_network(full: rb.BuiltReport) -> None:
    page = _html(full)
    assert "<script" not in page.lower()
    assert not re.search(r"(?:src|href)=\"(?:https?:)?//", page)
    assert "@import" not in page
    assert "url(" not in page
    assert page.startswith("<!DOCTYPE html>")


def test_every_paper_figure_and_beyond_is_drawn(full: rb.BuiltReport) -> None:
    want = {
        "fig2-standard-turns",
        "fig5-pareto",
        "fig6-both-turns",
        "fig7-complex",
        "max-cross-track",
        "corner-zoom",
        "robust-tuning",
    }
    assert want <= set(full.figures)
    for f in full.report.figures():
        assert f.caption
        assert f.alt
    for s in full.report.sections:
        assert s.command, f"section {s.key} has no regeneration command"


def test_captions_say_what_was_run(full: rb.BuiltReport) -> None:
    caps = {f.stem: f.caption for f in full.report.figures()}
    for stem in ("fig2-standard-turns", "fig6-both-turns", "fig7-complex", "corner-zoom"):
        c = caps[stem]
        assert "dt 0.01 s" in c, c
        assert "d_T 10 mm" in c, c
        assert "k1 = " in c, c
    assert "turn-135" in caps["fig5-pareto"]
    assert "seed 0" in caps["fig5-pareto"]
    assert "seed 0, 1, 2" in caps["max-cross-track"]


# --------------------------------------------------------------------------- numbers


def test_table3_equals_the_aggregation_of_the_runs(
    full: rb.BuiltReport, fixture_logs: dict[str, Path]
) -> None:
    runs = read_runs(fixture_logs["paper"])
    shown = _html_table(_html(full), "table3")
    header, body = shown[0], shown[1:]
    assert len(body) == 8
    col = {h: i for i, h in enumerate(header)}
    labels = {"π/4": "turn-45", "π/2": "turn-90", "3π/4": "turn-135", "complex": "complex"}
    for row in body:
        scenario, controller = labels[row[0]], row[1]
        cell = runs.filter((pl.col("scenario") == scenario) & (pl.col("controller") == controller))
        assert cell.height == 2  # two start headings
        for m, short in (("mean_cross_track", "CT"), ("mean_velocity_error", "VE")):
            v = cell[m].to_numpy()
            assert (
                row[col[f"{short} ours ({'mm' if short == 'CT' else 'mm/s'})"]] == f"{v.mean():.2f}"
            )
            assert row[col[f"{short} min–max"]] == f"{v.min():.2f}–{v.max():.2f}"
            paper = PAPER_TABLE3[scenario][controller][0 if short == "CT" else 1]
            assert row[col[f"{short} paper"]] == f"{paper:.1f}"
        assert row[col["runs"]] == "2"
    # The table function itself, to full precision, against numpy.
    t = table3(runs)
    for r in t.iter_rows(named=True):
        cell = runs.filter(
            (pl.col("scenario") == r["scenario"]) & (pl.col("controller") == r["controller"])
        )
        assert r["mean_cross_track"] == pytest.approx(cell["mean_cross_track"].mean(), rel=1e-15)
        assert r["mean_velocity_error_max"] == cell["mean_velocity_error"].max()


def test_reductions_are_computed_from_our_numbers(full: rb.BuiltReport) -> None:
    t = table3(full_runs := load_inputs([full.report.reproducibility.inputs[0].path]).runs)
    assert full_runs.height
    cx = t.filter(pl.col("scenario") == "complex")
    shown = _html_table(_html(full), "reductions")[1:]
    for row, m in zip(shown, ("mean_cross_track", "mean_velocity_error"), strict=True):
        std = cx.filter(pl.col("controller") == "standard")[m][0]
        new = cx.filter(pl.col("controller") == "new")[m][0]
        assert row[3] == f"{100 * (std - new) / std:.1f} %"
        assert row[4] in ("19.5 %", "11 %")


def test_max_t_table_equals_the_runs(full: rb.BuiltReport, fixture_logs: dict[str, Path]) -> None:
    runs = read_runs(fixture_logs["random"]).filter(pl.col("seed").is_not_null())
    shown = _html_table(_html(full), "max-t")[1:]
    assert [r[0] for r in shown] == ["standard", "new", HOSTILE_CONTROLLER]
    for row in shown:
        v = runs.filter(pl.col("controller") == row[0])["max_cross_track"].to_numpy()
        assert row[1] == str(v.size) == "3"
        assert row[3] == f"{np.median(v):.2f}"
        assert row[4] == f"{np.quantile(v, 0.9):.2f}"
        assert row[5] == f"{v.max():.2f}"


def test_tuning_table_shows_point_a_of_the_logs(full: rb.BuiltReport) -> None:
    from wpsim.tune.log import read_tune_log

    shown = _html_table(_html(full), "tuning")
    header, body = shown[0], {r[0]: r[1:] for r in shown[1:]}
    assert header[1:] == ["standard", "new"]
    for j, name in enumerate(header[1:]):
        log = next(
            p
            for p in (i.path for i in full.report.reproducibility.inputs)
            if f"tune-{name}-" in str(p) and "robust" not in str(p)
        )
        front = read_tune_log(log)["/tune/front"]
        a = next(p for p in front if p["selected"])
        assert body["A as tuned: eq. 12 (mm) / eq. 13 (mm/s)"][j] == (
            f"{a['objectives'][0]:.2f} / {a['objectives'][1]:.2f}"
        )
        assert body["front size"][j] == str(len(front))


def test_reproducibility_block(full: rb.BuiltReport, fixture_logs: dict[str, Path]) -> None:
    r = full.report.reproducibility
    assert {"python", "numpy", "polars", "mcap", "matplotlib", "wpsim"} <= set(r.versions)
    lock = rr.lock_file()  # every pinned package listed, and the lock file's digest
    assert lock is not None
    assert set(rr.locked(lock)) <= set(r.versions)
    digest = hashlib.sha256(lock.read_bytes()).hexdigest()
    assert dict(r.lock)["lock file"] == f"{rr.LOCK_FILE} (sha256 {digest})"
    assert digest in _html(full)
    assert r.git_commit
    by_path = {i.path: i for i in r.inputs}
    for p in fixture_logs.values():
        entry = by_path[str(p)]
        assert entry.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
        assert entry.size == p.stat().st_size
    seeds = dict(r.seeds)
    assert seeds[f"{fixture_logs['random']}: random polylines"] == "0, 1, 2"
    page = _html(full)
    for i in r.inputs:
        assert i.sha256 in page
        assert i.sha256 in _md(full)
    assert "wpsim report --name full" in r.command
    assert any(cmd == "pytest" for *_, cmd in r.provenance)


def test_same_logs_give_the_same_pages(
    paper_only: rb.BuiltReport, fixture_logs: dict[str, Path], tmp_path: Path, no_performance: Path
) -> None:
    again = build(
        [fixture_logs["paper"]], name="paper-only", out_dir=tmp_path, performance_dir=no_performance
    )
    assert again.html.read_text() == _html(paper_only)
    assert again.markdown.read_text() == _md(paper_only)
    assert again.figures == paper_only.figures
    for stem in again.figures:
        for ext in (".svg", ".png"):
            a = (tmp_path / "figures" / f"{stem}{ext}").read_bytes()
            b = (paper_only.directory / "figures" / f"{stem}{ext}").read_bytes()
            assert a == b, f"{stem}{ext}"


# --------------------------------------------------------------------------- escaping


def test_a_hostile_scenario_name_is_escaped(full: rb.BuiltReport) -> None:
    page, md = _html(full), _md(full)
    assert "<img src=x" not in page
    assert html.escape(HOSTILE) in page  # shown, literally
    prose = _md_prose(md)
    assert not re.search(r"(?<!\\)<", prose), "an unescaped < in the Markdown"
    assert md_visible(HOSTILE) in prose
    assert HOSTILE in md  # inside a code block (a recorded command line), where it is literal
    assert HOSTILE not in prose


def _fences(md: str, lang: str) -> list[str]:
    return [m.group(2) for m in re.finditer(rf"^(`{{3,}}){lang}\n(.*?)\n\1$", md, re.S | re.M)]


@pytest.mark.parametrize("name", [HOSTILE, HOSTILE_CONTROLLER], ids=["scenario", "controller"])
def test_hostile_names_stay_text_in_html_and_markdown(full: rb.BuiltReport, name: str) -> None:
    """Issue 16: a scenario (CSV stem) or controller name with markup, a table pipe, backticks,
    a newline and a command substitution is shown literally: never markup in the HTML, never
    a broken table or markup in the Markdown."""
    page, md = _html(full), _md(full)
    assert "<script" not in page.lower()
    assert html.escape(name) in page
    prose = _md_prose(md)
    assert not re.search(r"(?<!\\)<", prose), "an unescaped < in the Markdown"
    assert md_visible(name) in prose
    for block in re.split(r"\n\s*\n", prose):  # every pipe table keeps its columns
        lines = block.strip().splitlines()
        if len(lines) < 2 or not re.fullmatch(r"\|(?:-+:?\|)+", lines[1]):
            continue
        columns = lines[1].count("|")
        for line in lines:
            if line.startswith("_"):  # the caption under the table
                break
            assert line.startswith("|"), line
            assert line.endswith("|"), line
            assert len(re.findall(r"(?<!\\)\|", line)) == columns, line


def test_commands_in_the_report_run_as_shown(full: rb.BuiltReport, tmp_path: Path) -> None:
    """Issue 16: every command the report prints (Markdown ``sh`` blocks, and the same in the
    HTML) runs in a shell with each hostile name as one argument: nothing is substituted or
    split, and nothing is executed (the names hold ``$(touch pwned…)``)."""
    md, page = _md(full), _html(full)
    blocks = _fences(md, "sh")
    shown = re.findall(r"<pre><code>(.*?)</code></pre>", page, re.S)
    html_blocks = [html.unescape(b) for b in shown]
    assert blocks
    assert all(b in html_blocks for b in blocks)
    # No command is found (PATH has nothing): bash's handler records each command's words instead.
    record = "command_not_found_handle() { printf '%s\\0' \"$@\" >> args; printf '\\n' >> args; }; "
    words = []
    for block in blocks:
        (tmp_path / "args").unlink(missing_ok=True)
        done = subprocess.run(
            ["/bin/bash", "-c", record + block],
            cwd=tmp_path,
            env={"PATH": "/nonexistent"},
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, (block, done.stderr)
        assert not list(tmp_path.glob("pwned*")), f"the shell ran a name's $(…): {block!r}"
        words += (tmp_path / "args").read_text().split("\0")
    assert any(HOSTILE in w and w.endswith(".csv") for w in words)  # the sweep's waypoints
    assert any(w.endswith(f"random {HOSTILE}.mcap") for w in words)  # the report's input


def test_hostile_names_draw_literally_in_figures() -> None:
    """A name with ``$…$`` is drawn as text, not parsed as mathtext (which would also fail on
    an unbalanced ``\\frac``): the report draws its figures with ``text.parse_math`` off."""
    from wpsim.report import figures as figs

    with figs.literal_text():
        fig, axes = figs.new_figure()
        ax = axes[0, 0]
        ax.plot([0, 1], [0, 1], label="$\\frac{a$ " + HOSTILE_CONTROLLER)
        ax.set_title(HOSTILE)
        legend = ax.legend()
    fig.canvas.draw()  # raises on mathtext that does not parse
    assert all(not t.get_parse_math() for t in (*legend.get_texts(), ax.title))


def md_visible(text: str) -> str:
    from wpsim.report.render import md_escape

    return md_escape(text)


# --------------------------------------------------------------------------- missing parts


@pytest.fixture(scope="module")
def paper_only(
    fixture_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory, no_performance: Path
) -> rb.BuiltReport:
    out = tmp_path_factory.mktemp("report-paper-only")
    return build(
        [fixture_logs["paper"]], name="paper-only", out_dir=out, performance_dir=no_performance
    )


def test_only_a_paper_sweep_renders_what_it_can(paper_only: rb.BuiltReport) -> None:
    built = paper_only
    assert {"fig2-standard-turns", "fig6-both-turns", "fig7-complex", "corner-zoom"} == set(
        built.figures
    ) - PERFORMANCE_STEMS
    missing = " ".join(built.report.missing)
    assert "tuning log of the standard controller" in missing
    assert "tuning log of the new controller" in missing
    assert "random sharp-turn polylines" in missing
    assert "robust tuning log" in missing
    assert "the performance page: no " in missing
    page = _html(built)
    assert page.count('class="missing"') >= 5
    assert "fig5-pareto" not in page
    assert "Table III" in page
    assert 'id="table-table3"' in page
    assert "> **Missing:**" in _md(built)
    for ref in re.findall(r'src="([^"]+)"', page):
        assert (built.directory / ref).is_file()


def test_one_controller_missing_in_the_paper_sweep(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    from wpsim.sweep import SweepConfig, run_sweep

    log = run_sweep(
        SweepConfig(scenarios=("turn-45", "turn-90"), controllers=("standard",), pose_rate=0.0),
        tmp_path / "std.mcap",
    ).path
    built = build([log], name="std", out_dir=tmp_path / "rep")
    missing = " ".join(built.report.missing)
    assert "turn-135/standard" in missing
    assert "complex/new" in missing
    assert "fig2-standard-turns" in built.figures  # two of the three turns
    assert "fig7-complex" not in built.figures
    shown = _html_table(_html(built), "table3")[1:]
    assert [r[:2] for r in shown] == [["π/4", "standard"], ["π/2", "standard"]]


def test_a_recovered_partial_sweep_is_said_so(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    data = fixture_logs["random"].read_bytes()
    partial = tmp_path / "random.mcap.partial"
    partial.write_bytes(data[: len(data) * 2 // 3])
    built = build([partial], name="partial", out_dir=tmp_path / "rep")
    assert "recovered" in " ".join(built.report.summary)
    assert built.report.reproducibility.inputs[0].kind == "sweep log (recovered)"


# --------------------------------------------------------------------------- errors and CLI


def test_bad_inputs_are_errors_before_any_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    out = tmp_path / "rep"
    with pytest.raises(ValueError, match=r"junk\.mcap"):
        build([junk], name="x", out_dir=out)
    with pytest.raises(FileNotFoundError, match=r"nope\.mcap"):
        build([tmp_path / "nope.mcap"], name="x", out_dir=out)
    with pytest.raises(ValueError, match="no input files"):
        build([], name="x", out_dir=out)
    with pytest.raises(ValueError, match="plain folder name"):
        build([junk], name="a/b", out_dir=out)
    assert not out.exists()


def test_cli_builds_the_report(
    fixture_logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = [str(fixture_logs["tune-new"]), str(fixture_logs["tune-standard"])]
    code = main(["report", "--name", "cli", "--out", str(tmp_path), *logs])
    out, err = capsys.readouterr()
    assert code == 0
    assert (tmp_path / "index.html").is_file()
    assert (tmp_path / "README.md").is_file()
    assert (tmp_path / "figures" / "fig5-pareto.png").is_file()
    assert "wrote" in out
    assert "missing (" in out
    assert "runs of the paper's trajectories" in out
    assert err == ""  # not a terminal: no progress


def test_cli_mistakes_are_one_line_with_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"x" * 64)
    assert main(["report", "--out", str(tmp_path / "r"), str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "junk.mcap" in err
    assert main(["report", "--out", str(tmp_path / "r"), str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err
    assert main(["report", "--name", "../x", str(junk)]) == 2


def test_default_folder_is_reports_name(
    fixture_logs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    shutil.copy(fixture_logs["tune-new"], tmp_path / "t.mcap")
    built = build(["t.mcap"], name="mine")
    assert built.html == Path("reports/mine/index.html")
    assert (tmp_path / "reports" / "mine" / "figures" / "fig5-pareto.svg").is_file()


def test_a_sweep_without_traces_gives_tables_not_trace_figures(tmp_path: Path) -> None:
    from tests.report.conftest import TINY_SPEC
    from wpsim.sweep import SweepConfig, run_sweep

    cfg = SweepConfig(
        scenarios=("turn-45", "random"), seeds=(0, 1), spec=TINY_SPEC, trace=False, pose_rate=0.0
    )
    log = run_sweep(cfg, tmp_path / "notrace.mcap").path
    built = build([log], name="nt", out_dir=tmp_path / "rep")
    missing = " ".join(built.report.missing)
    assert "turn-45/standard, turn-45/new (the sweep log has their runs but no trace" in missing
    # the per-turn errors come from the per-leg statistics, logged whatever the trace setting
    assert "logged without trace" not in missing
    assert "per-leg statistics" not in missing
    assert set(built.figures) - PERFORMANCE_STEMS == {
        "max-cross-track",
        "peers-turn-angle",
        "turn-angle-errors",
    }
    assert "table3" in built.report.tables()


def test_tuning_summaries_in_json_are_read_too(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    summaries = [fixture_logs[k].with_suffix(".json") for k in ("tune-standard", "tune-new")]
    built = build(summaries, name="json", out_dir=tmp_path)
    assert "fig5-pareto" in built.figures
    kinds = {i.kind for i in built.report.reproducibility.inputs}
    assert kinds == {"tuning summary (JSON)"}
    from_log = build(
        [fixture_logs["tune-standard"], fixture_logs["tune-new"]], name="j", out_dir=tmp_path / "l"
    )

    def cells(b: rb.BuiltReport) -> dict[str, tuple[str, ...]]:
        return {r[0]: r[1:] for r in b.report.tables()["tuning"].rows if r[0] != "log"}

    a, b = cells(built), cells(from_log)
    for key in ("point A gains", "A as tuned: eq. 12 (mm) / eq. 13 (mm/s)", "A re-measured"):
        assert a[key] == b[key]


def test_a_rebuild_removes_its_stale_figures_only(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    build([fixture_logs["tune-new"]], name="x", out_dir=tmp_path)
    mine = tmp_path / "figures" / "notes.png"
    mine.write_bytes(b"not ours")
    build([fixture_logs["paper"]], name="x", out_dir=tmp_path)
    assert not (tmp_path / "figures" / "fig5-pareto.png").exists()  # not in this build
    assert mine.read_bytes() == b"not ours"
    assert set(rb.FIGURE_STEMS) >= {p.stem for p in (tmp_path / "figures").glob("*.svg")}


#: The performance section's figures (copied from the benchmark page, not drawn from the logs).
PERFORMANCE_STEMS = {"performance_history", "performance_scaling"}


# --------------------------------------------------------------------------- peers


def test_peer_section_compares_default_and_tuned_gains(tmp_path: Path) -> None:
    """A random sweep of two controllers, one with tuned gains as well: one row per controller
    and gain set, equal to the aggregation of the runs, the per-turn rows and the figure."""
    from tests.report.conftest import TINY_SPEC
    from wpsim import analysis
    from wpsim.sweep import SweepConfig, TunedGains, run_sweep

    config = SweepConfig(
        name="peers",
        scenarios=("random",),
        seeds=tuple(range(5)),  # 5 runs per gain set: the fewest with an interval
        spec=TINY_SPEC,
        spec_name="tiny",
        controllers=("new", "stanley"),
        tuned=(TunedGains("stanley", (2.0, 1.0, 4.0), "tune-stanley.json"),),
        pose_rate=0.0,
    )
    log = run_sweep(config, tmp_path / "peers.mcap").path
    built = build([log], name="peers", out_dir=tmp_path / "report")
    page = _html(built)
    shown = _html_table(page, "peers")
    assert shown[0][:4] == ["controller", "gains", "gain values", "runs"]
    assert [r[:2] for r in shown[1:]] == [
        ["new", "default"],
        ["stanley", "default"],
        ["stanley", "tuned"],
    ]
    assert shown[3][2] == "k_e 2, k_s 1, k_h 4"
    want = analysis.scenario_table(read_runs(log))
    for row in shown[1:]:
        w = want.filter((pl.col("controller") == row[0]) & (pl.col("gain_set") == row[1]))
        assert row[3] == "5"
        assert row[4].startswith(f"{w['mean_cross_track'][0]:.2f} [")
        assert row[7] == f"{w['max_cross_track'][0]:.2f}"
        assert row[10].startswith(f"{w['angular_effort'][0]:.2f} [")
    bins = _html_table(page, "peers-turn-angle")[1:]
    assert {(r[0], r[1]) for r in bins} == {(r[0], r[1]) for r in shown[1:]}
    assert "peers-turn-angle" in built.figures
    (section,) = [s for s in built.report.sections if s.key == "peers"]
    assert not section.missing
    assert any("lowest eq. 12" in p for p in section.paragraphs)


def test_peer_section_says_when_no_gains_were_tuned(full: rb.BuiltReport) -> None:
    (section,) = [s for s in full.report.sections if s.key == "peers"]
    assert any("no random run has the gain set 'tuned'" in m for m in section.missing)
    assert section.tables  # the default gains are still compared
