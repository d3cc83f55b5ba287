"""The report's layout: the section registry, the main job's facts (wpsim.report.jobs), progress
notes, and imports that run one way (the report reads the experiments layer, never the command
line or the benchmark tooling)."""

from __future__ import annotations

import ast
import io
import json
import shlex
from pathlib import Path
from types import SimpleNamespace

import pytest

import wpsim
from wpsim.progress import Progress
from wpsim.report import jobs
from wpsim.report.build import build
from wpsim.report.sections import FIGURE_STEMS, SECTIONS

PACKAGE = Path(wpsim.__file__).parent


def test_registry_lists_each_section_once_with_its_figures(
    fixture_logs: dict[str, Path], tmp_path: Path
) -> None:
    assert len(FIGURE_STEMS) == len(set(FIGURE_STEMS))
    for module in SECTIONS:
        assert callable(module.build)
        assert isinstance(module.FIGURES, tuple)
    built = build(
        list(fixture_logs.values()), name="r", out_dir=tmp_path, performance_dir=tmp_path / "no"
    )
    keys = [s.key for s in built.report.sections]
    assert len(keys) == len(SECTIONS) == len(set(keys))
    for module, section in zip(SECTIONS, built.report.sections, strict=True):
        assert {f.stem for f in section.figures} <= set(module.FIGURES), section.key


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def _bad(imported: set[str], forbidden: tuple[str, ...]) -> set[str]:
    return {m for m in imported if any(m == f or m.startswith(f + ".") for f in forbidden)}


@pytest.mark.parametrize("path", sorted((PACKAGE / "report").rglob("*.py")), ids=lambda p: p.name)
def test_the_report_imports_no_command_line_nor_benchmark_tooling(path: Path) -> None:
    assert not _bad(_imports(path), ("wpsim.commands", "wpsim.cli", "wpsim.perf", "bench"))


@pytest.mark.parametrize("name", ["paper.py", "analysis.py"])
def test_the_experiments_import_no_report_nor_command_line(name: str) -> None:
    forbidden = ("wpsim.report", "wpsim.commands", "wpsim.cli", "wpsim.perf", "bench")
    assert not _bad(_imports(PACKAGE / name), forbidden)


def test_progress_gets_a_note_per_phase(fixture_logs: dict[str, Path], tmp_path: Path) -> None:
    stream = io.StringIO()
    progress = Progress(stream=stream, enabled=True, label="report", min_interval=0.0)
    build([fixture_logs["paper"]], name="p", out_dir=tmp_path, progress=progress)
    shown = stream.getvalue()
    assert f"reading {fixture_logs['paper']}" in shown
    assert "drawing fig7-complex" in shown
    assert "writing index.html and README.md" in shown


# --------------------------------------------------------------------------- main-job facts


def _sweep(tmp_path: Path, tuned: list[str]) -> SimpleNamespace:
    """A stand-in for a sweep log: its path and the metadata a sweep writes."""
    log = tmp_path / "data" / "runs" / "random.mcap"
    log.parent.mkdir(parents=True, exist_ok=True)
    meta = {"config_json": json.dumps({"tuned": tuned}), "command_line": "wpsim sweep x.toml"}
    return SimpleNamespace(path=str(log), metadata=meta)


def _summary(path: Path, n_paths: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"controller": "new", "n_paths": n_paths}), encoding="utf-8")


def test_peer_tuning_paths_are_read_from_the_summaries_the_sweep_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path.parent)  # not the project's root: found from the log
    names = ["data/runs/peers/tune-a.json", "data/runs/peers/tune-b.json"]
    log = _sweep(tmp_path, names)
    assert jobs.peer_tuning_paths([log], 99) == "99"  # not found: the main job's count
    _summary(tmp_path / names[0], 8)
    assert jobs.peer_tuning_paths([log], 99) == "99"  # one of them still missing
    _summary(tmp_path / names[1], 8)
    assert jobs.peer_tuning_paths([log], 99) == "8"  # found next to the log's project root
    _summary(tmp_path / names[1], 16)
    assert jobs.peer_tuning_paths([log], 99) == "8–16"
    assert jobs.peer_tuning_paths([_sweep(tmp_path, [])], 99) == "99"


def test_a_logs_own_command_wins_over_the_main_jobs(tmp_path: Path) -> None:
    log = _sweep(tmp_path, [])
    assert jobs.recorded_command([log], "default") == "wpsim sweep x.toml"
    assert jobs.recorded_command([SimpleNamespace(metadata={})], "default") == "default"
    assert jobs.recorded_command([], "default") == "default"


def test_main_job_commands_come_from_data_main_toml() -> None:
    from wpsim import mainjob

    job = jobs.main_job()  # data/main.toml of the checkout (pytest runs from its top)
    steps = mainjob.MainJob.from_toml(mainjob.DEFAULT_FILE)

    def shown(name: str) -> str:  # as the report prints it: no --force
        return steps.step(name).command.replace(" --force", "")

    assert job.tune_for("new") == shown("tune new")
    assert job.tune_for("new") == "wpsim tune --controller new --out data/runs"
    assert job.robust_tune == shown("robust tuning")
    assert job.sweep_paper == shown("paper sweep")  # the sweep file is here: as written
    assert str(job.peer_tune_paths) == steps.step("tune new (peers)").option("--n-paths")
    assert f"--n-paths {job.peer_tune_paths} " in job.peer_tune_for("stanley")
    assert "{controller}" not in job.peer_tune_for("stanley")
    assert job.peer_tune_for("rpp") == shown("tune rpp (peers)")
    assert job.reproduce == "nox -s reproduce"


def test_built_in_main_job_is_data_main_toml_as_flags() -> None:
    """Outside a checkout the report prints :data:`jobs.BUILT_IN`: the main job's steps with
    every sweep file turned into the flags it holds, which must stay what data/main.toml says
    and give the same sweep."""
    from wpsim import mainjob
    from wpsim.commands import parse_error
    from wpsim.commands.sweep import load_config

    steps = mainjob.MainJob.from_toml(mainjob.DEFAULT_FILE)
    for name, command in jobs.BUILT_IN.items():
        step = steps.step(name)
        assert command == jobs.runnable(step, ".", flags=True), name
        argv = shlex.split(command)[1:]
        assert parse_error(argv) is None, name
        if step.subcommand == "sweep":  # the same sweep, without the file (tuned: by name)
            args = [a for a in step.args[2:] if a != "--force"]
            file_keys = load_config(step.args[1], _untuned(args)).to_options(record=True)
            flag_keys = load_config(None, _untuned(argv[1:])).to_options(record=True)
            assert flag_keys == file_keys, name
    job = jobs.main_job(None)
    assert job.reproduce is None  # no main job to run outside a checkout
    assert job.peer_tune_paths == int(steps.step("tune new (peers)").option("--n-paths"))
    assert "wpsim checkout" not in " ".join(job.commands.values())


def _untuned(argv: list[str]) -> list[str]:
    """``argv`` without ``--tuned FILES`` (summaries that only the main job's tunings make)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--tuned":
            skip = True
        else:
            out.append(a)
    return out


def test_report_help_names_every_section_in_order() -> None:
    """``wpsim report --help`` lists the registry's sections, in the report's order."""
    from wpsim.commands.report import SECTION_NAMES
    from wpsim.report.sections import SECTIONS

    assert tuple(m.__name__.rsplit(".", 1)[1] for m in SECTIONS) == SECTION_NAMES
