"""The main job, described once as data (``data/main.toml``), and its runner.

The main job is the set of ``wpsim`` commands behind the paper's results: the sweeps, the
tunings and the report. ``data/main.toml`` lists them as steps::

    logs = "data/runs/logs"            # where each step's output goes (<logs>/<step>.log)

    [[step]]
    name = "paper sweep"               # unique
    args = ["sweep", "data/sweeps/paper.toml", "--out", "data/runs/paper.mcap"]
    after = []                         # the steps whose output this one reads

    [[step]]
    name = "report"
    args = ["report", "--name", "paper"]
    inputs = ["data/runs/paper.mcap"]  # files appended to args at the start (those that exist)
    after = ["paper sweep"]

:meth:`MainJob.from_toml` reads and checks it (one-line ValueErrors: unknown keys, duplicate
names, an ``after`` naming no step, a cycle, an unknown subcommand); :func:`run` executes the
steps as ``python -m wpsim`` subprocesses, each a Dask task depending on the tasks of its
``after`` steps (:mod:`wpsim.distributed`), so the independent ones run side by side.
``wpsim reproduce`` (:mod:`wpsim.commands.reproduce`) is its command line; ``nox -s
reproduce`` calls that.

What other code may rely on (the report's captions quote the main job through it):

- ``job.step(name)`` is the :class:`Step` named ``name``; ``step.args`` its ``wpsim`` arguments
  (``args[0]`` the subcommand), ``step.command`` the shell-quoted command line
  (``wpsim sweep data/sweeps/paper.toml ...``, inputs included), ``step.option("--out")`` the
  value of one of its flags;
- ``job.report`` is the step that runs ``wpsim report`` (None if there is none; its
  ``inputs`` the logs it reads);
- ``job.steps`` lists every step in file order.

Experiments layer: it imports nothing from the report or the command line (the known
subcommands are passed in).
"""

from __future__ import annotations

import contextlib
import graphlib
import os
import queue
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

from wpsim import configfile
from wpsim.progress import Progress

if TYPE_CHECKING:
    from wpsim.distributed import Engine

__all__ = [
    "DEFAULT_FILE",
    "JobResult",
    "MainJob",
    "Step",
    "StepFailed",
    "StepResult",
    "run",
]

#: The main job of this repository, relative to its top directory.
DEFAULT_FILE = "data/main.toml"
#: Lines of a failed step's output shown.
TAIL_LINES = 20


def _strings(value: object) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"expected a list of strings, got {value!r}")
    return tuple(value)


@dataclass(frozen=True, slots=True)
class Step:
    """One ``wpsim`` command of the main job.

    Attributes:
        name: unique name ("paper sweep").
        args: the arguments of ``wpsim``; ``args[0]`` is the subcommand.
        after: names of the steps that must finish before this one starts.
        inputs: files appended to ``args`` when the step starts, those that exist then (the
            logs a report reads).
    """

    name: str
    args: tuple[str, ...]
    after: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()

    @property
    def subcommand(self) -> str:
        """The ``wpsim`` subcommand ("sweep", "tune", "report", …)."""
        return self.args[0]

    @property
    def command(self) -> str:
        """The step as a shell command line: ``wpsim`` with its arguments and inputs, quoted."""
        return shlex.join(["wpsim", *self.args, *self.inputs])

    def option(self, flag: str) -> str | None:
        """The value of ``flag`` (``--out``) in :attr:`args`, given as ``--out X`` or
        ``--out=X``; the last one if repeated; None if absent."""
        value = None
        for i, arg in enumerate(self.args):
            if arg == flag and i + 1 < len(self.args):
                value = self.args[i + 1]
            elif arg.startswith(flag + "="):
                value = arg[len(flag) + 1 :]
        return value

    def argv(self) -> tuple[str, ...]:
        """The arguments to run now: :attr:`args` and the :attr:`inputs` that exist."""
        return (*self.args, *(f for f in self.inputs if os.path.exists(f)))

    @property
    def slug(self) -> str:
        """The name made file-safe, for the step's log ("tune rpp (peers)" -> "tune-rpp-peers")."""
        return re.sub(r"[^A-Za-z0-9_.]+", "-", self.name).strip("-") or "step"


@dataclass(frozen=True, slots=True)
class MainJob:
    """The main job: its steps (file order) and where their output goes.

    Attributes:
        steps: every step, in the file's order (which is also the order in which steps that
            are ready start).
        logs: directory of the steps' output (``<logs>/<step slug>.log``).
        source: the file it was read from ("" if none).
    """

    steps: tuple[Step, ...]
    logs: str = "data/runs/logs"
    source: str = ""

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        if not self.steps:
            raise ValueError(f"{where}no steps ([[step]] tables)")
        seen: set[str] = set()
        for s in self.steps:
            if s.name in seen:
                raise ValueError(f"{where}two steps are named {s.name!r}")
            seen.add(s.name)
            if not s.args:
                raise ValueError(f"{where}step {s.name!r}: args is empty (give the subcommand)")
        slugs = [s.slug for s in self.steps]
        if len(set(slugs)) != len(slugs):
            raise ValueError(f"{where}two step names give the same log file name: {slugs}")
        for s in self.steps:
            for a in s.after:
                if a == s.name:
                    raise ValueError(f"{where}step {s.name!r}: after names the step itself")
                if a not in seen:
                    raise ValueError(
                        f"{where}step {s.name!r}: after: no step is named {a!r}; the steps "
                        f"are: {', '.join(self.names)}"
                    )
        cycle = self._cycle()
        if cycle:
            raise ValueError(f"{where}the steps' after form a cycle: {' -> '.join(cycle)}")
        reports = [s.name for s in self.steps if s.subcommand == "report"]
        if len(reports) > 1:
            raise ValueError(f"{where}more than one report step: {', '.join(reports)}")

    def _cycle(self) -> list[str]:
        """A cycle of ``after`` edges (names, first repeated at the end), or [].

        graphlib's search walks each node's successors in the order they were added, from the
        nodes in the order they were first added: with an edge from each step to the steps it
        runs after, in file order, it finds the cycle a depth-first walk of the file finds."""
        graph = graphlib.TopologicalSorter()
        for s in self.steps:
            graph.add(s.name)
        for s in self.steps:
            for dep in s.after:
                graph.add(dep, s.name)  # an edge s -> dep: s runs after dep
        try:
            graph.prepare()
        except graphlib.CycleError as exc:
            return list(exc.args[1])
        return []

    # ----------------------------------------------------------------------- reading

    @classmethod
    def from_mapping(
        cls,
        table: Mapping[str, object],
        *,
        source: str = "",
        commands: Collection[str] | None = None,
    ) -> MainJob:
        """The main job of a parsed main-job file. ``commands``: the known ``wpsim``
        subcommands (each step's must be one); None leaves them unchecked."""
        where = f"{source}: " if source else ""
        top = configfile.Table(table, ("logs", "step"), source)
        logs = top.get("logs", configfile.text)
        raw = table.get("step", [])
        if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
            raise ValueError(f"{where}step: expected [[step]] tables")
        steps = []
        for i, entry in enumerate(raw):
            label = f"{source}: step {i + 1}" if source else f"step {i + 1}"
            if isinstance(entry.get("name"), str):
                label = f"{where}step {entry['name']!r}"
            t = configfile.Table(entry, ("name", "args", "after", "inputs"), label)
            name = t.get("name", configfile.text)
            args = t.get("args", _strings)
            if name is None or args is None:
                missing = "name" if name is None else "args"
                raise ValueError(f"{label}: needs {missing}")
            if not name.strip():
                raise ValueError(f"{label}: the name is empty")
            if commands is not None and args and args[0] not in commands:
                raise ValueError(
                    f"{label}: unknown wpsim subcommand {args[0]!r}; the subcommands are: "
                    f"{', '.join(commands)}"
                )
            steps.append(
                Step(
                    name=name,
                    args=args,
                    after=t.get("after", configfile.names) or (),
                    inputs=t.get("inputs", _strings) or (),
                )
            )
        return cls(
            steps=tuple(steps),
            logs="data/runs/logs" if logs is None else logs,
            source=source,
        )

    @classmethod
    def from_toml(
        cls, path: str | os.PathLike[str] = DEFAULT_FILE, *, commands: Collection[str] | None = None
    ) -> MainJob:
        """The main job of the file ``path`` (default ``data/main.toml``), checked (see the
        module docstring). Raises ValueError in one line naming the file and the problem."""
        table = configfile.read_toml(path, "main-job file")
        return cls.from_mapping(table, source=os.fspath(path), commands=commands)

    # ----------------------------------------------------------------------- queries

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.steps)

    def step(self, name: str) -> Step:
        """The step named ``name``. Raises ValueError listing the steps."""
        for s in self.steps:
            if s.name == name:
                return s
        raise ValueError(f"no step is named {name!r}; the steps are: {', '.join(self.names)}")

    @property
    def report(self) -> Step | None:
        """The step that runs ``wpsim report``, if any."""
        return next((s for s in self.steps if s.subcommand == "report"), None)

    def log_file(self, step: Step) -> str:
        """Where ``step``'s output goes."""
        return os.path.join(self.logs, f"{step.slug}.log")

    def select(self, only: Sequence[str] | None) -> tuple[Step, ...]:
        """The steps named in ``only`` (all if None), in file order. Steps left out are taken
        as done: a selected step does not wait for them."""
        if only is None:
            return self.steps
        for name in only:
            self.step(name)  # ValueError naming an unknown step
        return tuple(s for s in self.steps if s.name in set(only))


# --------------------------------------------------------------------------- running


class StepFailed(Exception):
    """A step of the main job ended with a non-zero exit status (or could not start)."""

    def __init__(self, step: str, message: str) -> None:
        super().__init__(f"step {step!r} {message}")
        self.step = step

    def __reduce__(self) -> tuple[object, ...]:  # raised on a Dask worker, re-raised here
        return (_step_failed, (self.step, str(self)))


def _step_failed(step: str, text: str) -> StepFailed:
    err = StepFailed(step, "")
    err.args = (text,)
    return err


@dataclass(frozen=True, slots=True)
class StepResult:
    """One step run: its name, exit status, start and end (s since the job began), log file."""

    name: str
    returncode: int
    start: float
    end: float
    log: str

    @property
    def seconds(self) -> float:
        return self.end - self.start


@dataclass(frozen=True, slots=True)
class JobResult:
    """What :func:`run` did: the steps in the order they finished, and the wall time (s)."""

    steps: tuple[StepResult, ...]
    seconds: float

    def timings(self) -> str:
        """``"paper sweep 4.0 s, …; total 173.2 s (wall clock)"``."""
        each = ", ".join(f"{r.name} {r.seconds:.1f} s" for r in self.steps)
        return f"{each}; total {self.seconds:.1f} s (wall clock)"


def _tail(file: str, lines: int = TAIL_LINES) -> list[str]:
    try:
        with open(file, encoding="utf-8", errors="replace") as fh:
            return fh.read().splitlines()[-lines:]
    except OSError:
        return []


#: Dask topic of the steps' start and end events (worker -> this process).
_TOPIC = "wpsim-mainjob"
#: Seconds a step has to stop after SIGTERM before SIGKILL.
STOP_GRACE = 30.0


@dataclass(frozen=True, slots=True)
class _StepTask:
    """What a Dask worker needs to run one step (:func:`_run_step`)."""

    name: str
    argv: tuple[str, ...]
    inputs: tuple[str, ...]
    log: str
    python: str | None
    cwd: str
    job: str  # the job's token: its stop event and its events' tag
    poll: float


def _run_step(task: _StepTask, *_after: object) -> tuple[str, int, float, float, str]:
    """On a Dask worker: run one step as ``python -m wpsim ARGS`` (after its ``after`` steps,
    whose results are ``_after``), its output to its log; stop it (SIGTERM, then SIGKILL after
    :data:`STOP_GRACE` s) when the job's stop event is set. Returns (name, 0, start, end, log)
    in epoch seconds; raises :class:`StepFailed` for a non-zero exit status."""
    from distributed import Event, get_worker

    worker = get_worker()

    def tell(kind: str, **more: object) -> None:
        worker.log_event(_TOPIC, {"job": task.job, "kind": kind, "step": task.name, **more})

    present = [f for f in task.inputs if os.path.exists(os.path.join(task.cwd, f))]
    if task.inputs and not present:
        raise StepFailed(
            task.name,
            f"cannot start: none of its inputs exist ({', '.join(task.inputs)}); run the "
            "steps that write them first",
        )
    missing = [f for f in task.inputs if f not in present]
    if missing:
        tell("note", text=f"note: {task.name}: inputs missing, left out: {', '.join(missing)}")
    argv = (*task.argv, *present)
    command = shlex.join(["wpsim", *argv])
    stop = Event(f"wpsim-stop-{task.job}")
    start = time.time()
    os.makedirs(os.path.dirname(task.log) or ".", exist_ok=True)
    with open(task.log, "w", encoding="utf-8") as handle:
        handle.write(f"$ {command}\n")
        handle.flush()
        proc = subprocess.Popen(
            [task.python or sys.executable, "-m", "wpsim", *argv],
            stdout=handle,
            stderr=subprocess.STDOUT,
            env={**os.environ, "MPLBACKEND": "Agg"},
            cwd=task.cwd,
        )
        tell("start", command=command, time=start)
        try:
            while proc.poll() is None:
                if stop.is_set():
                    proc.terminate()
                    try:
                        proc.wait(timeout=STOP_GRACE)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                    break
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=task.poll)
        finally:
            if proc.poll() is None:
                proc.kill()
            rc = proc.wait()
            end = time.time()
            tell("end", returncode=rc, time=end)
    if rc != 0:
        raise StepFailed(task.name, f"failed (exit status {rc}); its output: {task.log}")
    return task.name, rc, start, end, task.log


def run(
    job: MainJob,
    *,
    jobs: int | None = None,
    engine: Engine | None = None,
    only: Sequence[str] | None = None,
    progress: Progress | None = None,
    out: TextIO | None = None,
    python: str | None = sys.executable,
    poll: float = 0.05,
    kernels: Sequence[str] = ("ideal", "realistic"),
) -> JobResult:
    """Run the main job's steps (those named in ``only``, or all) as ``python -m wpsim``
    subprocesses on Dask (:mod:`wpsim.distributed`): each step is one task that depends on the
    tasks of its ``after`` steps, so Dask starts it once they are done; among steps ready at
    once, the earlier in the file starts first (task priority). Each step's output goes to
    :meth:`MainJob.log_file`; ``out`` (default stdout) gets one line when a step starts and
    one when it ends.

    Where: ``engine.scheduler`` runs the steps on that cluster's workers (which need wpsim,
    this working directory at the same path and ``python``: None for each worker's own);
    otherwise a local cluster of ``jobs`` (else ``engine.workers``, else one per core) worker
    threads of this process, each step at most ``jobs`` at once (a step is its own process).

    On a failure the other running steps are stopped (SIGTERM, SIGKILL after
    :data:`STOP_GRACE` s), the steps not started are cancelled, the failed step's last lines
    are written to ``out`` and :class:`StepFailed` is raised; an interrupt stops every step.
    ``progress`` counts steps. Before the steps start, on this machine, the built-in
    controllers' kernels of the robot models ``kernels`` are compiled (or loaded), one process
    per model at once, so that the steps only load them. Environment of the steps: this one
    with ``MPLBACKEND=Agg``.
    """
    import uuid

    from distributed import Event, as_completed

    from wpsim import distributed

    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    engine = distributed.Engine() if engine is None else engine
    steps = job.select(only)
    progress = Progress.quiet() if progress is None else progress
    progress.total = len(steps)
    out = sys.stdout if out is None else out
    os.makedirs(job.logs, exist_ok=True)
    token = uuid.uuid4().hex
    began = time.time()
    report = _Report(token, out, progress)
    n_workers = jobs or engine.workers or distributed.cores()
    if engine.scheduler is None and python is not None and kernels:
        _prepare_kernels(python, out, tuple(kernels))
    local = distributed.Engine(workers=n_workers) if engine.scheduler is None else engine
    with distributed.open_client(local, processes=False, threads_per_worker=n_workers) as client:
        client.subscribe_topic(_TOPIC, report.on_event)
        stop = Event(f"wpsim-stop-{token}", client=client)
        futures = _submit(client, job, steps, token, python, poll)
        ready = as_completed(list(futures.values()), loop=client.loop, raise_errors=False)
        try:
            progress.update(0, force=True)
            finished = _collect(job, futures, ready, report, stop, began, poll)
        except BaseException:
            client.cancel(list(futures.values()), force=True)
            _stop(stop, report.running, report.drain)
            raise
        finally:
            progress.note("")
            progress.close()
    return JobResult(tuple(finished), time.time() - began)


def _prepare_kernels(python: str, out: TextIO, models: tuple[str, ...]) -> None:
    """Compile (or load) the built-in controllers' kernels of the robot ``models``, one process
    per model at once, before the steps start: the steps then load them from the kernel cache
    instead of each compiling (or waiting on) them. A failure here is the first step's to
    report, so it is only noted."""
    t0 = time.perf_counter()
    code = "import sys; from wpsim.sim import prepare_kernels; prepare_kernels(sys.argv[1:])"
    procs = [
        subprocess.Popen(
            [python, "-c", code, m], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        for m in models
    ]
    failed = [m for m, p in zip(models, procs, strict=True) if p.wait() != 0]
    note = f" ({', '.join(failed)} failed: the steps will say why)" if failed else ""
    out.write(f"kernels ready in {time.perf_counter() - t0:.1f} s{note}\n")
    out.flush()


class _Report:
    """What :func:`run` writes while the steps run: a line to ``out`` when a step starts (from
    the workers' events on :data:`_TOPIC`, tagged with the job's ``token``), one when it ends,
    and the running steps' names on ``progress``'s line."""

    def __init__(self, token: str, out: TextIO, progress: Progress) -> None:
        self.token = token
        self.out = out
        self.progress = progress
        self.events: queue.Queue[dict[str, object]] = queue.Queue()
        self.running: dict[str, float] = {}  # step name -> its start, epoch seconds

    def say(self, line: str) -> None:
        self.progress.clear()
        self.out.write(line + "\n")
        self.out.flush()
        self.progress.note(", ".join(self.running))

    def drain(self) -> None:
        """Report the events received so far (in this thread; :meth:`on_event` only queues)."""
        while True:
            try:
                msg = self.events.get_nowait()
            except queue.Empty:
                return
            name = str(msg["step"])
            if msg["kind"] == "start":
                self.running[name] = float(msg["time"])  # type: ignore[arg-type]
                self.say(f"start: {name}: {msg['command']}")
            elif msg["kind"] == "end":
                self.running.pop(name, None)
            else:
                self.say(str(msg["text"]))

    def on_event(self, event: tuple[float, dict[str, object]]) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("job") == self.token:
            self.events.put(msg)


def _submit(
    client: object,
    job: MainJob,
    steps: Sequence[Step],
    token: str,
    python: str | None,
    poll: float,
) -> dict[str, object]:
    """One Dask task per step, depending on the tasks of its ``after`` steps among ``steps``
    (the others are taken as done); the earlier in the file, the higher its priority. Returns
    the futures by step name."""
    selected = {s.name for s in steps}
    futures: dict[str, object] = {}
    for i, step in enumerate(steps):
        task = _StepTask(
            step.name,
            step.args,
            step.inputs,
            os.path.abspath(job.log_file(step)),
            python,
            os.getcwd(),
            token,
            poll,
        )
        deps = [futures[a] for a in step.after if a in selected]
        futures[step.name] = client.submit(  # type: ignore[attr-defined]
            _run_step,
            task,
            *deps,
            key=f"wpsim-step-{token}-{i}",
            priority=len(steps) - i,
            pure=False,
            retries=0,
        )
    return futures


def _collect(
    job: MainJob,
    futures: dict[str, object],
    ready: object,
    report: _Report,
    stop: object,
    began: float,
    poll: float,
) -> list[StepResult]:
    """Wait for every step's future (``ready``: their ``as_completed``), reporting as they end;
    times relative to ``began``. On a :class:`StepFailed`, stops the running steps, writes the
    failed step's last lines and re-raises."""
    names = {f.key: name for name, f in futures.items()}  # type: ignore[attr-defined]
    left = set(futures)
    finished: list[StepResult] = []
    while left:
        batch = ready.next_batch(block=False)  # type: ignore[attr-defined]
        report.drain()
        if not batch:
            time.sleep(poll)
            continue
        for f in batch:
            name = names[f.key]
            left.discard(name)
            try:
                _, rc, start, end, log = f.result()
            except StepFailed as exc:
                report.drain()
                _stop(stop, report.running, report.drain)
                log = job.log_file(job.step(exc.step))
                lines = _tail(log)
                report.say(f"{exc.step}: last {len(lines)} lines of {log}:")
                for line in lines:
                    report.say(f"  {line}")
                raise
            report.drain()
            report.running.pop(name, None)
            result = StepResult(name, rc, start - began, end - began, log)
            finished.append(result)
            report.progress.update(len(finished), force=True)
            report.say(f"done: {name} in {result.seconds:.1f} s")
    return finished


def _stop(stop: object, running: dict[str, float], drain: object) -> None:
    """Tell every running step to stop, and wait (bounded) for them to end."""
    stop.set()  # type: ignore[attr-defined]
    deadline = time.monotonic() + STOP_GRACE + 10.0
    while running and time.monotonic() < deadline:
        time.sleep(0.05)
        drain()  # type: ignore[operator]
