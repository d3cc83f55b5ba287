"""Per-run metrics: the paper's eq. 12 and 13, and more.

For a run with n posture updates there are n + 1 samples i = 0 … n (see :mod:`wpsim.sim`).

- ``mean_cross_track``: eq. 12, Σ_{i=0}^{n} |T_i| / n, mm (the paper's sum over n + 1 samples
  divided by n, as printed; n = 0 gives the single sample).
- ``mean_velocity_error``: eq. 13, Σ_{i=0}^{n} |v_i − v_r| / n, mm/s, with v_i the applied
  linear velocity (after soft limits and the wheel limit).
- ``max_cross_track``: max_i |T_i|, mm. ``rms_cross_track``: √(Σ T_i² / (n + 1)), mm.
- ``time_to_goal``: n·dt for a robot that arrived, s; NaN (null in polars) otherwise.
- ``arrived`` / ``timed_out``: separate outcome flags; exactly one is true.
- ``saturated_fraction``: share of the n + 1 samples at which any limit acted (v clipped to
  [v_min, v_max], ω clipped to ±ω_max, or a wheel clipped).
- ``angular_effort``: Σ_{i=1}^{n} |ω_i − ω_{i−1}|, rad/s, of the applied ω; it grows with
  chattering.
- ``steps``: n. ``waypoints_reached``: index of the active waypoint at the end.
- ``final_x``, ``final_y``, ``final_heading``: pose at the last sample (mm, mm, rad).

Safety metrics, on the true pose (definitions in :mod:`wpsim.kernel.safety`; corridor
half-width w = ``SimSettings.corridor``):

- ``max_path_deviation``: max_i d_i, d_i the distance to the nearest point of the whole
  polyline, mm. ``mean_path_deviation``: Σ_{i=0}^{n−1} d_i / n, its time average (d_0 for
  n = 0), mm.
- ``time_outside_corridor``: dt · #{i < n : d_i > w}, s (≤ n·dt).
  ``distance_outside_corridor``: Σ_{i<n, d_i > w} |p_{i+1} − p_i|, mm.
- ``max_corner_cut`` / ``max_overshoot``: the deepest excursion inside / outside a turn, over
  the run's turns, mm (NaN for a path without interior waypoints).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import polars as pl

from wpsim._types import F64, I64, B
from wpsim.paths import wrap_angle

#: Metric columns, their polars dtype and unit (documentation and schema for logs).
METRIC_COLUMNS: dict[str, tuple[type[pl.DataType], str]] = {
    "mean_cross_track": (pl.Float64, "mm (eq. 12)"),
    "mean_velocity_error": (pl.Float64, "mm/s (eq. 13)"),
    "max_cross_track": (pl.Float64, "mm"),
    "rms_cross_track": (pl.Float64, "mm"),
    "time_to_goal": (pl.Float64, "s, null if not arrived"),
    "arrived": (pl.Boolean, ""),
    "timed_out": (pl.Boolean, ""),
    "steps": (pl.Int64, "posture updates n"),
    "saturated_fraction": (pl.Float64, "fraction of samples"),
    "angular_effort": (pl.Float64, "rad/s, sum of |Δω|"),
    "waypoints_reached": (pl.Int64, "active waypoint index at the end"),
    "final_x": (pl.Float64, "mm"),
    "final_y": (pl.Float64, "mm"),
    "final_heading": (pl.Float64, "rad"),
    "max_path_deviation": (pl.Float64, "mm, to the whole polyline"),
    "mean_path_deviation": (pl.Float64, "mm, time average"),
    "time_outside_corridor": (pl.Float64, "s"),
    "distance_outside_corridor": (pl.Float64, "mm"),
    "max_corner_cut": (pl.Float64, "mm, inside a turn; null without turns"),
    "max_overshoot": (pl.Float64, "mm, outside a turn; null without turns"),
}
#: The safety metrics among them (:mod:`wpsim.kernel.safety`).
SAFETY_COLUMNS: tuple[str, ...] = (
    "max_path_deviation",
    "mean_path_deviation",
    "time_outside_corridor",
    "distance_outside_corridor",
    "max_corner_cut",
    "max_overshoot",
)


@dataclass(frozen=True, slots=True, eq=False)
class RunMetrics:
    """Metrics of N runs, each field an (N,) array (see the module docstring for units)."""

    mean_cross_track: F64
    mean_velocity_error: F64
    max_cross_track: F64
    rms_cross_track: F64
    time_to_goal: F64
    arrived: B
    timed_out: B
    steps: I64
    saturated_fraction: F64
    angular_effort: F64
    waypoints_reached: I64
    final_x: F64
    final_y: F64
    final_heading: F64
    max_path_deviation: F64
    mean_path_deviation: F64
    time_outside_corridor: F64
    distance_outside_corridor: F64
    max_corner_cut: F64
    max_overshoot: F64

    @classmethod
    def empty(cls, n: int) -> RunMetrics:
        kw = {}
        for f in fields(cls):
            dtype = METRIC_COLUMNS[f.name][0]
            if dtype == pl.Boolean:
                kw[f.name] = np.zeros(n, dtype=bool)
            elif dtype == pl.Int64:
                kw[f.name] = np.zeros(n, dtype=np.int64)
            else:
                kw[f.name] = np.full(n, np.nan)
        return cls(**kw)

    @classmethod
    def from_sums(cls, out_f: F64, out_i: I64, dt: float) -> RunMetrics:
        """Metrics of R runs from the simulator's per-run sums: ``out_f`` (R, 15) Σ|T|, ΣT²,
        max|T|, Σ|v − v_r|, saturated samples, Σ|Δω|, final x, y, θ, then the safety sums
        (max d, Σ_{i<n} d_i, samples and distance outside the corridor, corner cut, overshoot);
        ``out_i`` (R, 3) steps n, arrived (0/1), final waypoint (the layout of
        :mod:`wpsim.kernel.stages`)."""
        out = cls.empty(out_f.shape[0])
        out.store(
            np.arange(out_f.shape[0]),
            steps=out_i[:, 0],
            arrived=out_i[:, 1] != 0,
            sum_abs_t=out_f[:, 0],
            sum_sq_t=out_f[:, 1],
            max_abs_t=out_f[:, 2],
            sum_abs_dv=out_f[:, 3],
            sat_count=out_f[:, 4],
            effort=out_f[:, 5],
            x=out_f[:, 6],
            y=out_f[:, 7],
            heading=out_f[:, 8],
            waypoint=out_i[:, 2],
            dt=dt,
        )
        out.store_safety(
            np.arange(out_f.shape[0]),
            steps=out_i[:, 0],
            max_dev=out_f[:, 9],
            sum_dev=out_f[:, 10],
            out_samples=out_f[:, 11],
            out_distance=out_f[:, 12],
            corner_cut=out_f[:, 13],
            overshoot=out_f[:, 14],
            dt=dt,
        )
        return out

    def store_safety(
        self,
        r: I64,
        *,
        steps: int | I64,
        max_dev: F64,
        sum_dev: F64,
        out_samples: F64,
        out_distance: F64,
        corner_cut: F64,
        overshoot: F64,
        dt: float,
    ) -> None:
        """Write the safety metrics of runs ``r`` from the simulator's sums (module
        docstring)."""
        self.max_path_deviation[r] = max_dev
        self.mean_path_deviation[r] = np.where(
            np.asarray(steps) > 0, sum_dev / np.maximum(steps, 1), max_dev
        )
        self.time_outside_corridor[r] = np.multiply(out_samples, dt)
        self.distance_outside_corridor[r] = out_distance
        self.max_corner_cut[r] = corner_cut
        self.max_overshoot[r] = overshoot

    def store(
        self,
        r: I64,
        *,
        steps: int | I64,
        arrived: B,
        sum_abs_t: F64,
        sum_sq_t: F64,
        max_abs_t: F64,
        sum_abs_dv: F64,
        sat_count: F64,
        effort: F64,
        x: F64,
        y: F64,
        heading: F64,
        waypoint: I64,
        dt: float,
    ) -> None:
        """Write the finished runs ``r`` (robot indices) from the simulator's accumulators;
        ``steps`` is each run's n (or one n for all)."""
        n = np.maximum(steps, 1)
        samples = np.add(steps, 1)
        self.mean_cross_track[r] = sum_abs_t / n  # eq. 12
        self.mean_velocity_error[r] = sum_abs_dv / n  # eq. 13
        self.max_cross_track[r] = max_abs_t
        self.rms_cross_track[r] = np.sqrt(sum_sq_t / samples)
        self.time_to_goal[r] = np.where(arrived, np.multiply(steps, dt), np.nan)
        self.arrived[r] = arrived
        self.timed_out[r] = ~arrived
        self.steps[r] = steps
        self.saturated_fraction[r] = sat_count / samples
        self.angular_effort[r] = effort
        self.waypoints_reached[r] = waypoint
        self.final_x[r] = x
        self.final_y[r] = y
        self.final_heading[r] = wrap_angle(heading)

    def take(self, r: I64) -> RunMetrics:
        """The metrics of runs ``r`` only (a copy), in that order."""
        return RunMetrics(**{f.name: getattr(self, f.name)[r] for f in fields(self)})

    def __len__(self) -> int:
        return int(self.steps.shape[0])

    def row(self, j: int) -> dict[str, float | int | bool | None]:
        """Robot ``j``'s metrics as plain Python values (NaN time_to_goal becomes None)."""
        out: dict[str, float | int | bool | None] = {}
        for f in fields(self):
            val = getattr(self, f.name)[j].item()
            if isinstance(val, float) and np.isnan(val):
                val = None
            out[f.name] = val
        return out

    def to_polars(self) -> pl.DataFrame:
        """One row per run; ``time_to_goal`` is null where the robot did not arrive,
        ``max_corner_cut`` and ``max_overshoot`` where its path has no turn."""
        df = pl.DataFrame(
            {f.name: getattr(self, f.name) for f in fields(self)},
            schema={name: dt for name, (dt, _) in METRIC_COLUMNS.items()},
        )
        return df.with_columns(
            pl.col(c).fill_nan(None) for c in ("time_to_goal", "max_corner_cut", "max_overshoot")
        )


def from_trace(cross_track: F64, v: F64, omega: F64, *, v_ref: float) -> dict[str, float]:
    """Recompute eq. 12, eq. 13, max/RMS of T and the angular effort from one run's trace
    (arrays over its n + 1 samples). Used to check logs against the simulator."""
    n = max(cross_track.shape[0] - 1, 1)
    return {
        "mean_cross_track": float(np.abs(cross_track).sum() / n),
        "mean_velocity_error": float(np.abs(v - v_ref).sum() / n),
        "max_cross_track": float(np.abs(cross_track).max()),
        "rms_cross_track": float(np.sqrt(np.mean(cross_track**2))),
        "angular_effort": float(np.abs(np.diff(omega)).sum()),
    }
