"""One progress interface for every long job: sweeps, tunings, reports and the main job.

:class:`Progress` counts units of work done out of a total (``unit``: "runs" for a sweep,
"evaluations" for a tuning, "steps" for the main job), shows the rate of the work behind them
(robot-steps per second) and an ETA, and carries notes ("reading paper.mcap") for jobs whose
phases are not counted. Every job takes ``progress: Progress | None`` (None: silent): a job
(:func:`wpsim.sweep.run_sweep`, :func:`wpsim.tune.run.tune`, :func:`wpsim.mainjob.run`) sets
the total, updates it and closes it when done; a building block (:func:`wpsim.tune.mopso.minimize`)
leaves closing to its caller.

It draws only on a terminal (``stream.isatty()``) and is silent otherwise, so logs and pipes get
no carriage-return noise. Redraws are throttled (10 per second by default).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}"


class Progress:
    """Progress of ``total`` units of work.

    Args:
        total: units to do (runs, evaluations, steps, …); 0 if not known yet (set ``total``
            later).
        stream: where to draw (default stderr).
        enabled: draw or not; None draws only if ``stream`` is a terminal.
        label: text before the bar.
        unit: what is counted, plural ("runs", "evaluations").
        min_interval: seconds between redraws.
        clock: time source (seconds), for tests.
    """

    def __init__(
        self,
        total: int = 0,
        *,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        label: str = "sweep",
        unit: str = "runs",
        min_interval: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty()) if callable(isatty) else False
        self.enabled = enabled
        self.total = max(int(total), 0)
        self.label = label
        self.unit = unit
        self.min_interval = float(min_interval)
        self._clock = clock
        self._start = clock()
        self._last = -float("inf")
        self._width = 0
        self.done = 0
        self.robot_steps = 0
        self.fraction = 0.0
        self.message = ""

    @classmethod
    def quiet(cls) -> Progress:
        """A progress that never draws (what None means to a job)."""
        return cls(0, enabled=False)

    def update(
        self,
        done: int,
        robot_steps: int = 0,
        *,
        fraction: float | None = None,
        force: bool = False,
    ) -> None:
        """Record progress and redraw if due.

        Args:
            done: units finished.
            robot_steps: robot-steps simulated so far (0 if not counted).
            fraction: estimated share of the work done, in [0, 1] (default done / total);
                it drives the ETA.
            force: redraw now, whatever the throttle says.
        """
        self.done = int(done)
        self.robot_steps = int(robot_steps)
        if fraction is None:
            fraction = self.done / self.total if self.total else 1.0
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        self._maybe_draw(force)

    def note(self, message: str) -> None:
        """Show what the job is doing now ("reading paper.mcap"); drawn after the counts."""
        self.message = str(message)
        self._maybe_draw(True)

    def _maybe_draw(self, force: bool) -> None:
        if not self.enabled:
            return
        now = self._clock()
        if not force and now - self._last < self.min_interval:
            return
        self._last = now
        self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The progress line as it is drawn."""
        now = self._clock() if now is None else now
        elapsed = max(now - self._start, 1e-9)
        parts = [self.label]
        if self.total:
            width = 24
            filled = round(width * self.fraction)
            bar = "#" * filled + "-" * (width - filled)
            if self.fraction >= 1.0:
                eta = "0:00:00"
            elif self.fraction > 0.0:
                eta = _duration(elapsed * (1.0 - self.fraction) / self.fraction)
            else:
                eta = "?"
            parts.append(f"[{bar}] {self.done}/{self.total} {self.unit}")
            if self.robot_steps:
                parts.append(f"{self.robot_steps / elapsed / 1e6:.2f} M robot-steps/s")
            parts.append(f"ETA {eta}")
        else:
            parts.append(f"[{_duration(elapsed)}]")
        if self.message:
            parts.append(self.message)
        return parts[0] + " " + "  ".join(parts[1:])

    def _draw(self, now: float) -> None:
        text = self.line(now)
        pad = max(self._width - len(text), 0)
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def clear(self) -> None:
        """Erase the drawn line, so that other text can be printed to the terminal; the next
        update draws it again."""
        if not self.enabled or not self._width:
            return
        self.stream.write("\r" + " " * self._width + "\r")
        self.stream.flush()
        self._width = 0

    def close(self) -> None:
        """Draw the final state and end the line (nothing if disabled)."""
        if not self.enabled:
            return
        self._draw(self._clock())
        self.stream.write("\n")
        self.stream.flush()
