"""Reproduction of the paper's Table III and a check of its conclusion.

The paper runs its four trajectories (turns of π/4, π/2 and 3π/4, and a complex trajectory) with
the standard controller (eq. 6, gains k1 = 0.03, k2 = 7.13, k3 = 7.02) and the new controller
(eq. 8, k1 = 1.51, k2 = 45.84), and reports the mean cross-track error (eq. 12, mm) and the mean
velocity tracking error (eq. 13, mm/s) of each run. It concludes that the new controller lowers
both errors on every trajectory, by 19.5 % (cross-track) and 11 % (velocity) on the complex one.

With the paper's gains both laws saturate the angular velocity and chatter at dt = 10 ms, so a
run's eq. 12/13 values move by percents under a change of the start heading as small as 1e-12 rad.
A single run is therefore not a fair number: :func:`reproduce_table3` runs every (trajectory,
controller) cell from the nominal start heading and from ``perturbations`` start headings offset
by ±1e-12 … ±1e-9 rad (:func:`heading_offsets`), at each of the time steps ``dts``, and reports
the mean and the min–max range over those runs. All runs of one controller at one time step are a
single batched :func:`~wpsim.sim.simulate` call.

:func:`table3` is the one Table III aggregation (mean, min–max and the paper's value per
trajectory and controller) of runs from any source: the runs :func:`reproduce_table3` simulates
(``wpsim paper``) or the runs of a sweep log (the report). :func:`check_conclusion` states
whether the paper's conclusion holds for a table of that form.

:func:`sensitivity` is Table III over a box of the choices the paper leaves free (leg length,
waypoint tolerance, time step, start-heading spread, the gains' units), from the runs of a
sweep such as ``data/sweeps/table3-sensitivity.toml``: the fit of each setting to the paper's
16 numbers, the numbers that never match, the complex trajectory's reductions against the
claimed 19.5 % and 11 %, and where the paper's conclusion holds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import polars as pl

from wpsim import defaults, ordered, paths
from wpsim._types import F64
from wpsim.controllers import CrossTrack, Standard
from wpsim.errors import Pose
from wpsim.kernel import fmath
from wpsim.paths import PathBatch, Polyline
from wpsim.robot import PAPER, Robot
from wpsim.sim import SimSettings, simulate

__all__ = [
    "CLAIM_POINTS",
    "CONTROLLERS",
    "GAIN_LENGTH_POWERS",
    "GAIN_READINGS",
    "MATCH_FACTOR",
    "METRICS",
    "PAPER_GAINS",
    "PAPER_LABELS",
    "PAPER_REDUCTIONS",
    "PAPER_TABLE3",
    "SETTING_AXES",
    "SPREAD_DECADES",
    "Comparison",
    "Reproduction",
    "Sensitivity",
    "Verdict",
    "check_conclusion",
    "gain_reading",
    "gains_in_mm",
    "heading_offsets",
    "in_spread",
    "paper_reduction",
    "reproduce_table3",
    "scenarios",
    "sensitivity",
    "sensitivity_runs",
    "several_settings",
    "spread_levels",
    "table3",
]

#: The two errors of Table III: column name -> unit.
METRICS: dict[str, str] = {"mean_cross_track": "mm", "mean_velocity_error": "mm/s"}
#: Controller names, in Table III's order.
CONTROLLERS: tuple[str, ...] = ("standard", "new")

#: The paper's gains (point "A" of Fig. 5), used for every run: controller -> (k1, k2[, k3]).
PAPER_GAINS: dict[str, tuple[float, ...]] = {"standard": (0.03, 7.13, 7.02), "new": (1.51, 45.84)}
#: The paper's Table III: scenario -> controller -> (eq. 12 mm, eq. 13 mm/s).
PAPER_TABLE3: dict[str, dict[str, tuple[float, float]]] = {
    "turn-45": {"standard": (2.3, 3.9), "new": (1.4, 0.4)},
    "turn-90": {"standard": (3.6, 4.9), "new": (2.8, 2.9)},
    "turn-135": {"standard": (8.3, 11.3), "new": (5.3, 8.9)},
    "complex": {"standard": (8.2, 8.8), "new": (6.6, 7.8)},
}
#: Table III's row labels.
PAPER_LABELS: dict[str, str] = {
    "turn-45": "π/4",
    "turn-90": "π/2",
    "turn-135": "3π/4",
    "complex": "complex",
}
#: The paper's claimed reductions by the new controller on the complex trajectory, % (Sec. IV).
PAPER_REDUCTIONS: dict[str, float] = {"mean_cross_track": 19.5, "mean_velocity_error": 11.0}

#: Smallest and largest start-heading offset, rad.
OFFSET_RANGE: tuple[float, float] = (1e-12, 1e-9)


def scenarios(leg: float = defaults.TURN_LEG) -> list[Polyline]:
    """The paper's four trajectories: turns of 45°, 90°, 135° with legs of ``leg`` mm, and the
    complex trajectory. With the default leg these are :func:`wpsim.paths.paper_scenarios`."""
    return [paths.turn(t, leg=leg) for t in defaults.PAPER_TURNS_DEG] + [paths.complex_trajectory()]


def heading_offsets(perturbations: int) -> F64:
    """(perturbations + 1,) start-heading offsets, rad: 0 (the nominal run) first, then
    +m₁, −m₁, +m₂, −m₂, … with magnitudes m geometrically spaced over :data:`OFFSET_RANGE`,
    cut to ``perturbations`` values. E.g. 8 gives 0, ±1e-12, ±1e-11, ±1e-10, ±1e-9."""
    if isinstance(perturbations, bool) or not isinstance(perturbations, int | np.integer):
        raise ValueError(f"perturbations must be a whole number >= 0, got {perturbations!r}")
    if perturbations < 0:
        raise ValueError(f"perturbations must be >= 0, got {perturbations}")
    mags = np.geomspace(*OFFSET_RANGE, num=math.ceil(perturbations / 2)) if perturbations else []
    signed = np.ravel(np.column_stack([mags, np.negative(mags)])) if perturbations else []
    return np.concatenate([[0.0], np.asarray(signed, dtype=np.float64)[:perturbations]])


# --------------------------------------------------------------------------- verdict


@dataclass(frozen=True, slots=True)
class Comparison:
    """One trajectory, one error: the standard against the new controller.

    Attributes:
        scenario: trajectory name (a key of :data:`PAPER_TABLE3`).
        metric: "mean_cross_track" (eq. 12, mm) or "mean_velocity_error" (eq. 13, mm/s).
        standard, new: mean of the metric over each controller's runs.
        standard_min, standard_max, new_min, new_max: range over the runs.
    """

    scenario: str
    metric: str
    standard: float
    new: float
    standard_min: float
    standard_max: float
    new_min: float
    new_max: float

    @property
    def new_lower(self) -> bool:
        """The new controller's mean is below the standard's (the paper's claim)."""
        return self.new < self.standard

    @property
    def separated(self) -> bool:
        """Every run of the new controller is below every run of the standard one."""
        return self.new_max < self.standard_min

    @property
    def reduction(self) -> float | None:
        """Reduction of the mean by the new controller, % of the standard's mean; None when the
        standard controller's mean is 0, where a reduction is undefined."""
        if self.standard == 0:
            return None
        return 100.0 * (self.standard - self.new) / self.standard

    def describe(self) -> str:
        unit = METRICS[self.metric]
        eq = "eq. 12" if self.metric == "mean_cross_track" else "eq. 13"
        return (
            f"{PAPER_LABELS.get(self.scenario, self.scenario)} {eq}: new {self.new:.3g} "
            f"[{self.new_min:.3g}–{self.new_max:.3g}] vs standard {self.standard:.3g} "
            f"[{self.standard_min:.3g}–{self.standard_max:.3g}] {unit}"
        )


@dataclass(frozen=True, slots=True)
class Verdict:
    """Whether the paper's conclusion holds: the new controller lower in both errors (eq. 12
    and 13) on every trajectory.

    Attributes:
        comparisons: one per (trajectory, metric), in table order.
        all_arrived: every run reached its last waypoint (False: some timed out).
    """

    comparisons: tuple[Comparison, ...]
    all_arrived: bool = True

    @property
    def holds(self) -> bool:
        """The conclusion holds on the means: new < standard in every comparison."""
        return bool(self.comparisons) and all(c.new_lower for c in self.comparisons)

    @property
    def robust(self) -> bool:
        """It holds run by run: the new controller's worst run beats the standard's best run
        in every comparison (the chattering spread does not blur it)."""
        return bool(self.comparisons) and all(c.separated for c in self.comparisons)

    @property
    def failures(self) -> tuple[Comparison, ...]:
        """Comparisons where the new controller's mean is not lower."""
        return tuple(c for c in self.comparisons if not c.new_lower)

    @property
    def overlaps(self) -> tuple[Comparison, ...]:
        """Comparisons where the mean is lower but the two ranges overlap."""
        return tuple(c for c in self.comparisons if c.new_lower and not c.separated)

    def reduction(self, scenario: str, metric: str) -> float | None:
        """Our reduction (%) of ``metric`` on ``scenario``, or None if it is not in the table."""
        for c in self.comparisons:
            if c.scenario == scenario and c.metric == metric:
                return c.reduction
        return None

    def lines(self) -> list[str]:
        """The verdict in plain sentences, with the numbers."""
        n_traj = len({c.scenario for c in self.comparisons})
        claim = (
            "Paper's conclusion: the new controller has lower mean cross-track error (eq. 12) "
            "and lower mean velocity error (eq. 13) on every trajectory."
        )
        out = [claim]
        if not self.comparisons:
            return [*out, "Not checked: the table has no trajectory with both controllers."]
        if self.holds:
            out.append(
                f"REPRODUCED: on all {n_traj} trajectories the new controller's mean is lower in "
                "both errors."
            )
            if self.robust:
                out.append(
                    "It also holds run by run: the new controller's worst run is better than "
                    "the standard controller's best run in every comparison."
                )
            else:
                out.append("But the ranges over the runs overlap in:")
                out.extend(f"  {c.describe()}" for c in self.overlaps)
        else:
            k = len(self.failures)
            out.append(
                f"NOT REPRODUCED: the new controller's mean is not lower in {k} of "
                f"{len(self.comparisons)} comparisons:"
            )
            out.extend(f"  {c.describe()}" for c in self.failures)
        if not self.all_arrived:
            out.append("Warning: some runs timed out; their errors cover only part of the path.")
        ct = self.reduction("complex", "mean_cross_track")
        ve = self.reduction("complex", "mean_velocity_error")
        if ct is not None and ve is not None:
            p_ct = paper_reduction("mean_cross_track")
            p_ve = paper_reduction("mean_velocity_error")
            out.append(
                f"Complex trajectory, reduction by the new controller (of the means): "
                f"cross-track {ct:.1f} % (paper: {PAPER_REDUCTIONS['mean_cross_track']:g} %; "
                f"{p_ct:.1f} % from its Table III), velocity {ve:.1f} % (paper: "
                f"{PAPER_REDUCTIONS['mean_velocity_error']:g} %; {p_ve:.1f} % from its Table III)."
            )
            r_ct = ct / PAPER_REDUCTIONS["mean_cross_track"]
            r_ve = ve / PAPER_REDUCTIONS["mean_velocity_error"]
            out.append(
                f"Our reductions are {r_ct:.2f} (cross-track) and {r_ve:.2f} (velocity) times "
                "the paper's claimed ones."
            )
        return out


def paper_reduction(metric: str) -> float:
    """The reduction (%) of ``metric`` by the new controller on the complex trajectory that the
    paper's own Table III gives: (standard − new) / standard."""
    col = list(METRICS).index(metric)
    std, new = PAPER_TABLE3["complex"]["standard"][col], PAPER_TABLE3["complex"]["new"][col]
    return 100.0 * (std - new) / std


def check_conclusion(table: pl.DataFrame) -> Verdict:
    """Check the paper's conclusion on ``table``.

    ``table`` needs the columns ``scenario``, ``controller`` (with rows "standard" and "new"
    per scenario), and for each metric of :data:`METRICS` the mean and its ``_min`` and ``_max``
    (e.g. ``mean_cross_track``, ``mean_cross_track_min``, ``mean_cross_track_max``); an
    ``n_arrived`` and ``n_runs`` pair, if present, feeds ``all_arrived``. A scenario that lacks
    one of the controllers is skipped.
    """
    needed = ["scenario", "controller"]
    for m in METRICS:
        needed += [m, f"{m}_min", f"{m}_max"]
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise ValueError(f"table lacks the column(s) {', '.join(missing)}")
    comparisons = []
    for scenario in table["scenario"].unique(maintain_order=True).to_list():
        rows = {r["controller"]: r for r in table.filter(pl.col("scenario") == scenario).to_dicts()}
        if "standard" not in rows or "new" not in rows:
            continue
        s, n = rows["standard"], rows["new"]
        for m in METRICS:
            comparisons.append(
                Comparison(
                    scenario=scenario,
                    metric=m,
                    standard=float(s[m]),
                    new=float(n[m]),
                    standard_min=float(s[f"{m}_min"]),
                    standard_max=float(s[f"{m}_max"]),
                    new_min=float(n[f"{m}_min"]),
                    new_max=float(n[f"{m}_max"]),
                )
            )
    all_arrived = True
    if "n_arrived" in table.columns and "n_runs" in table.columns:
        all_arrived = bool((table["n_arrived"] == table["n_runs"]).all())
    return Verdict(tuple(comparisons), all_arrived)


# --------------------------------------------------------------------------- Table III


def table3(runs: pl.DataFrame, *, extra: Sequence[pl.Expr] = ()) -> pl.DataFrame:
    """Table III from runs: the one aggregation behind ``wpsim paper`` (runs it simulates) and
    the report (runs read from sweep logs).

    Args:
        runs: one row per run with ``scenario``, ``controller``, ``arrived`` and the metrics of
            :data:`METRICS` (eq. 12 mm, eq. 13 mm/s); rows of other scenarios or controllers
            than Table III's are left out.
        extra: more aggregations over each cell's runs (polars expressions, each aliased).

    Returns:
        One row per (scenario, controller) present, in Table III's order: ``scenario``,
        ``label`` (the paper's row label), ``controller``; for each metric ``m`` the mean over
        the cell's runs, ``m_min``, ``m_max`` and Table III's value ``paper_m``; the ``extra``
        columns; ``n_arrived`` and ``n_runs``. The runs of a cell differ in start heading
        (perturbations) and maybe dt.
    """
    part = runs.lazy().filter(
        pl.col("scenario").is_in(list(PAPER_TABLE3)) & pl.col("controller").is_in(list(CONTROLLERS))
    )
    paper_rows = [(sc, c, *PAPER_TABLE3[sc][c]) for sc in PAPER_TABLE3 for c in CONTROLLERS]
    paper = pl.LazyFrame(
        paper_rows,
        schema=["scenario", "controller", *(f"paper_{m}" for m in METRICS)],
        orient="row",
    )
    aggs = [
        e
        for m in METRICS
        for e in (
            ordered.mean(m, ordered=False).alias(m),  # whatever the runs' order
            pl.col(m).min().alias(f"{m}_min"),
            pl.col(m).max().alias(f"{m}_max"),
        )
    ]
    sorder = {s: i for i, s in enumerate(PAPER_TABLE3)}
    corder = {c: i for i, c in enumerate(CONTROLLERS)}
    return (
        part.group_by("scenario", "controller")
        .agg(
            *aggs,
            *extra,
            pl.col("arrived").sum().cast(pl.Int64).alias("n_arrived"),
            pl.len().cast(pl.Int64).alias("n_runs"),
        )
        .join(paper, on=["scenario", "controller"], how="left")
        .with_columns(
            pl.col("scenario").replace_strict(PAPER_LABELS).alias("label"),
            pl.col("scenario").replace_strict(sorder, return_dtype=pl.Int64).alias("_s"),
            pl.col("controller").replace_strict(corder, return_dtype=pl.Int64).alias("_c"),
        )
        .sort("_s", "_c")
        .select(
            "scenario",
            "label",
            "controller",
            *[c for m in METRICS for c in (m, f"{m}_min", f"{m}_max", f"paper_{m}")],
            *(e.meta.output_name() for e in extra),
            "n_arrived",
            "n_runs",
        )
        .collect()
    )


# --------------------------------------------------------------------------- reproduction


@dataclass(frozen=True, slots=True, eq=False)
class Reproduction:
    """What :func:`reproduce_table3` returns.

    Attributes:
        table: 8 rows (4 trajectories × 2 controllers, Table III's order) with the columns
            ``scenario``, ``label`` (the paper's row label), ``controller``; for each metric of
            :data:`METRICS` the mean over the runs, ``_min``, ``_max``, ``_nominal`` (the run
            from the unperturbed start at ``dts[0]``) and the paper's value ``paper_<metric>``;
            ``saturated_fraction`` and ``angular_effort`` (means, see :mod:`wpsim.metrics`),
            ``n_arrived`` and ``n_runs``.
        runs: one row per run: ``scenario``, ``controller``, ``dt`` (s), ``heading_offset``
            (rad) and every metric of :class:`~wpsim.metrics.RunMetrics`.
        verdict: :func:`check_conclusion` of ``table``.
        settings: the settings shared by all runs (its ``dt`` is ``dts[0]``).
        dts: the time steps, s.
        offsets: (P + 1,) start-heading offsets, rad (:func:`heading_offsets`).
        leg: leg length of the turn trajectories, mm.
        robot: the robot (the paper's, Table II).
        gains: controller -> gain name -> value (the paper's point A).
        t_max: scenario -> time limit of its runs, s.
    """

    table: pl.DataFrame
    runs: pl.DataFrame
    verdict: Verdict
    settings: SimSettings
    dts: tuple[float, ...]
    offsets: F64
    leg: float
    robot: Robot
    gains: dict[str, dict[str, float]]
    t_max: dict[str, float]

    @property
    def runs_per_cell(self) -> int:
        return len(self.dts) * int(self.offsets.shape[0])


def reproduce_table3(
    *,
    settings: SimSettings | None = None,
    dts: Sequence[float] | None = None,
    perturbations: int = 8,
    leg: float = defaults.TURN_LEG,
    robot: Robot = PAPER,
) -> Reproduction:
    """Run the paper's four trajectories with both controllers and the paper's gains.

    Args:
        settings: tolerance d_T (mm), t_max (s or None for the default bound) and integrator;
            its dt (s) is used when ``dts`` is None.
        dts: time steps to run, s; each gives one batched simulation per controller.
        perturbations: number of perturbed start headings per cell and dt, besides the nominal
            one (:func:`heading_offsets`).
        leg: leg length of the turn trajectories, mm.
        robot: robot parameters.

    Returns:
        A :class:`Reproduction`; its ``table`` has len(dts) × (perturbations + 1) runs per cell.

    Raises:
        ValueError: for bad settings, time steps, perturbations or leg, before any simulation.
    """
    settings = SimSettings() if settings is None else settings
    dts = (settings.dt,) if dts is None else tuple(float(d) for d in dts)
    if not dts:
        raise ValueError("dts must hold at least one time step")
    per_dt = [dataclasses.replace(settings, dt=d) for d in dts]  # validates each dt
    offsets = heading_offsets(perturbations)
    polylines = scenarios(leg)
    names = [p.name for p in polylines]
    if set(names) != set(PAPER_TABLE3):
        raise AssertionError(f"scenario names {names} do not match Table III's")
    controllers = {"standard": Standard(), "new": CrossTrack()}
    runs = _simulate_cells(polylines, controllers, per_dt, offsets, robot)
    nominal = (pl.col("heading_offset") == 0.0) & (pl.col("dt") == dts[0])
    table = table3(
        runs,
        extra=[
            *(pl.col(m).filter(nominal).first().alias(f"{m}_nominal") for m in METRICS),
            ordered.mean("saturated_fraction", ordered=False).alias("saturated_fraction"),
            ordered.mean("angular_effort", ordered=False).alias("angular_effort"),
        ],
    ).select(
        "scenario",
        "label",
        "controller",
        *[c for m in METRICS for c in (m, f"{m}_min", f"{m}_max", f"{m}_nominal", f"paper_{m}")],
        "saturated_fraction",
        "angular_effort",
        "n_arrived",
        "n_runs",
    )
    t_max = {
        p.name: (float(settings.t_max) if settings.t_max is not None else _auto_t_max(p, robot))
        for p in polylines
    }
    return Reproduction(
        table=table,
        runs=runs,
        verdict=check_conclusion(table),
        settings=per_dt[0],
        dts=dts,
        offsets=offsets,
        leg=float(leg),
        robot=robot,
        gains={
            c: dict(zip(controllers[c].gain_names, PAPER_GAINS[c], strict=True))
            for c in CONTROLLERS
        },
        t_max=t_max,
    )


def _simulate_cells(
    polylines: Sequence[Polyline],
    controllers: dict[str, Standard | CrossTrack],
    per_dt: Sequence[SimSettings],
    offsets: F64,
    robot: Robot,
) -> pl.DataFrame:
    """Every run of the reproduction: one batched :func:`~wpsim.sim.simulate` call per
    (settings, controller), one lane per (scenario, start-heading offset). Returns the runs'
    metrics with ``scenario``, ``controller``, ``dt`` (s) and ``heading_offset`` (rad)."""
    # The nominal heading is the simulator's default start (facing waypoint 1).
    batch = PathBatch.from_polylines(polylines)
    n_off = offsets.shape[0]
    rows = np.repeat(np.arange(len(polylines)), n_off)
    heading0 = fmath.arctan2(batch.seg_sin[rows, 1], batch.seg_cos[rows, 1])
    lane_offset = np.tile(offsets, len(polylines))  # as given; heading0 + offset rounds
    start = Pose(batch.xy[rows, 0, 0].copy(), batch.xy[rows, 0, 1].copy(), heading0 + lane_offset)
    frames = []
    for s in per_dt:
        for name in CONTROLLERS:
            result = simulate(
                polylines,
                controllers[name],
                np.array(PAPER_GAINS[name]),
                robot=robot,
                settings=s,
                start=start,
                path_index=rows,
            )
            frames.append(
                result.metrics.rename({"path": "scenario"})
                .insert_column(2, pl.Series("dt", np.full(rows.shape[0], s.dt)))
                .insert_column(3, pl.Series("heading_offset", lane_offset))
            )
    return pl.concat(frames)


def _auto_t_max(path: Polyline, robot: Robot) -> float:
    """The simulator's default time limit for ``path``, s (see :class:`~wpsim.sim.SimSettings`)."""
    return defaults.TIME_FACTOR * path.length / robot.v_ref + defaults.TIME_SLACK


# --------------------------------------------------------------------------- sensitivity

#: Each gain's power of length p, per controller: the gain's unit is 1/length^p (times 1/s for
#: the standard law's k1). From eq. 6, v = v_r cos θ_e + k1 x_e makes k1 1/s, and in
#: ω = ω_r + k2 v_r y_e + k3 v_r sin θ_e (rad/s, v_r in length/s, y_e a length) k2 is
#: 1/length² and k3 1/length; from eq. 8, ω = ω_r + k1 v_r T + k2 v_r sin θ_e makes k1
#: 1/length² and k2 1/length.
GAIN_LENGTH_POWERS: dict[str, tuple[int, ...]] = {"standard": (0, 2, 1), "new": (2, 1)}


def gains_in_mm(controller: str, gains: Sequence[float]) -> tuple[float, ...]:
    """Gains given per metre (``gains`` of ``controller``, in its gain order) in wpsim's mm
    units: a gain of g per m^p is g · 10^(−3p) per mm^p, p from :data:`GAIN_LENGTH_POWERS`."""
    powers = GAIN_LENGTH_POWERS[controller]
    if len(gains) != len(powers):
        raise ValueError(f"{controller} takes {len(powers)} gains, got {len(gains)}")
    return tuple(float(g) * 10.0 ** (-3 * p) for g, p in zip(gains, powers, strict=True))


#: The paper's point A read two ways: "mm" = as wpsim reads them (lengths in mm, as Table II's
#: units suggest), "m" = as if they were per metre (converted to mm units by :func:`gains_in_mm`).
GAIN_READINGS: dict[str, dict[str, tuple[float, ...]]] = {
    "mm": PAPER_GAINS,
    "m": {c: gains_in_mm(c, g) for c, g in PAPER_GAINS.items()},
}

#: The free choices a sensitivity study varies: the columns of :attr:`Sensitivity.settings`
#: that make a setting. ``leg`` mm (turns; the complex trajectory has none), ``tolerance`` d_T
#: mm, ``dt`` s, ``spread`` rad (the starts a cell averages, :func:`spread_levels`) and
#: ``gains_read`` (a key of :data:`GAIN_READINGS`).
SETTING_AXES: tuple[str, ...] = ("leg", "tolerance", "dt", "spread", "gains_read")
#: A number "matches" the paper's when it lies within this factor of it (either way). The
#: paper prints two significant digits; 1.25 is the rounding of its smallest value (0.4) and
#: then some.
MATCH_FACTOR = 1.25
#: A setting reproduces a claimed reduction (Sec. IV: 19.5 % and 11 %) when within this many
#: percentage points of it. One unit of the last digit of the complex trajectory's values in
#: Table III moves its reductions by 1.1–1.5 points.
CLAIM_POINTS = 2.5
#: The decades below a spread s whose starts a cell at spread s averages: 0, ±s·10^-k, k = 0…3.
SPREAD_DECADES = 3
#: Relative tolerance when matching start-heading magnitudes: a start heading h0 + offset loses
#: the offset's digits below ulp(h0) (~2e-16 rad), i.e. 2e-4 of an offset of 1e-12 rad.
_REL = 1e-3


def gain_reading(controller: str, gains: Sequence[float]) -> str | None:
    """The key of :data:`GAIN_READINGS` whose gains of ``controller`` equal ``gains`` (to a
    relative 1e-9), or None."""
    for key, table in GAIN_READINGS.items():
        want = table.get(controller)
        if (
            want is not None
            and len(want) == len(gains)
            and all(math.isclose(a, b, rel_tol=1e-9) for a, b in zip(want, gains, strict=True))
        ):
            return key
    return None


def spread_levels(offsets: np.ndarray) -> list[float]:
    """The start-heading spreads (rad) that the offsets ``offsets`` (rad) support, smallest
    first: 0 (the unperturbed start alone, if present) and every magnitude s among the offsets
    such that ±s·10^-k (k = 0 … :data:`SPREAD_DECADES`) and 0 are all present. The starts of a
    cell at spread s are those (:func:`in_spread`); at s = 1e-9 they are the 9 starts of
    :func:`heading_offsets` (8)."""
    off = np.asarray(offsets, dtype=np.float64)
    if off.size == 0 or not (off == 0).any():
        return []
    pos = np.unique(off[off > 0])
    neg = np.unique(-off[off < 0])

    def present(values: np.ndarray, m: float) -> bool:
        return bool(np.any(np.abs(values - m) <= _REL * m))

    both = [float(f"{m:.3g}") for m in pos if present(neg, m)]
    both = sorted(set(both))
    levels = [0.0]
    for s in both:
        if all(
            present(pos, s * 10.0**-k) and present(neg, s * 10.0**-k)
            for k in range(1, SPREAD_DECADES + 1)
        ):
            levels.append(s)
    return levels


def in_spread(offsets: np.ndarray, spread: float) -> np.ndarray:
    """(n,) bool: which start-heading offsets (rad) a cell at ``spread`` averages: 0 and,
    for a spread s > 0, ±s·10^-k (k = 0 … :data:`SPREAD_DECADES`)."""
    off = np.abs(np.asarray(offsets, dtype=np.float64))
    keep = off == 0
    if spread > 0:
        for k in range(SPREAD_DECADES + 1):
            m = spread * 10.0**-k
            keep |= np.abs(off - m) <= _REL * m
    return keep


def sensitivity_runs(runs: pl.DataFrame) -> pl.DataFrame:
    """The runs of Table III's trajectories and controllers at one of the readings of the
    paper's gains (:data:`GAIN_READINGS`), with the free choices as columns: ``leg`` (mm, the
    first segment of a turn; null for the complex trajectory), ``heading_offset`` (rad, the
    start heading minus the first segment's, wrapped to [−π, π)) and ``gains_read``. Needs the
    columns of a sweep log's runs table (:func:`wpsim.logs.read_runs`)."""
    part = runs.filter(
        pl.col("scenario").is_in(list(PAPER_TABLE3)) & pl.col("controller").is_in(list(CONTROLLERS))
    )
    if part.height == 0:
        return part.with_columns(
            pl.lit(None, pl.Float64).alias("leg"),
            pl.lit(None, pl.Float64).alias("heading_offset"),
            pl.lit(None, pl.String).alias("gains_read"),
        )
    dx = pl.col("waypoints_x").list.get(1) - pl.col("waypoints_x").list.get(0)
    dy = pl.col("waypoints_y").list.get(1) - pl.col("waypoints_y").list.get(0)
    part = part.with_columns(
        pl.when(pl.col("scenario") != "complex")
        .then((dx * dx + dy * dy).sqrt())
        .otherwise(None)
        .alias("leg"),
        pl.arctan2(dy, dx).alias("_h0"),
        pl.col("gains").list.eval(pl.element().cast(pl.String)).list.join(",").alias("_gk"),
    )
    raw = part["start_heading"].to_numpy() - part["_h0"].to_numpy()
    # wrapped only where needed: wrapping adds π and so rounds a tiny offset to ulp(π)
    offset = np.where(np.abs(raw) < np.pi, raw, paths.wrap_angle(raw))
    keys = part.select("controller", "gains", "_gk").unique(subset=["controller", "_gk"])
    reading = pl.DataFrame(
        {
            "controller": keys["controller"],
            "_gk": keys["_gk"],
            "gains_read": [
                gain_reading(c, g) for c, g in zip(keys["controller"], keys["gains"], strict=True)
            ],
        },
        schema={"controller": pl.String, "_gk": pl.String, "gains_read": pl.String},
    )
    return (
        part.with_columns(pl.Series("heading_offset", offset, dtype=pl.Float64))
        .join(reading, on=["controller", "_gk"], how="left")
        .filter(pl.col("gains_read").is_not_null())
        .drop("_h0", "_gk")
    )


def several_settings(runs: pl.DataFrame) -> bool:
    """Whether the runs of Table III's trajectories and controllers in ``runs`` (a runs
    table) span more than one turn leg or waypoint tolerance: then they are a sensitivity
    study (:func:`sensitivity`), not one Table III (:func:`table3`, which averages a cell over
    start headings and time steps only)."""
    part = runs.filter(
        pl.col("scenario").is_in(list(PAPER_TABLE3)) & pl.col("controller").is_in(list(CONTROLLERS))
    )
    if part.height == 0:
        return False
    turns = part.filter(pl.col("scenario") != "complex")
    dx = pl.col("waypoints_x").list.get(1) - pl.col("waypoints_x").list.get(0)
    dy = pl.col("waypoints_y").list.get(1) - pl.col("waypoints_y").list.get(0)
    legs = (
        turns.select((dx * dx + dy * dy).sqrt().round(9).n_unique()).item() if turns.height else 0
    )
    return legs > 1 or part["tolerance"].n_unique() > 1


@dataclass(frozen=True, slots=True, eq=False)
class Sensitivity:
    """Table III over a box of free choices (:func:`sensitivity`). A *setting* is one value of
    each of :data:`SETTING_AXES`; its 16 *numbers* are the 8 cells (4 trajectories × 2
    controllers) × eq. 12 (mm) and eq. 13 (mm/s), each the mean over the cell's runs.

    Attributes:
        numbers: one row per (setting, scenario, controller, metric): ``value`` (mean), ``lo``
            and ``hi`` (range over the cell's runs), ``paper`` (Table III), ``log_ratio``
            (ln(value / paper); null unless both > 0), ``n_runs``, ``n_arrived``.
        settings: one row per setting with all 16 numbers: the axes; ``residual`` = the fit,
            √(mean over the 16 numbers of ln(value / paper)²); ``factor`` = e^residual, the
            typical factor between ours and the paper's; ``within`` = how many of the 16 are
            within :data:`MATCH_FACTOR` of the paper's; ``holds`` = the paper's conclusion (new
            below standard in both errors on all 4 trajectories, means); ``n_lower`` = of the 8
            comparisons, how many have new below standard; ``reduction_ct`` and
            ``reduction_ve`` = the complex trajectory's reductions by the new controller, %;
            ``all_arrived`` = every run of the setting reached its goal; ``n_runs``.
        comparisons: one row per (setting, scenario, metric): ``standard``, ``new`` (means)
            and ``new_lower``.
        axes: the values of each axis present, sorted (``leg``: turns' legs only).
    """

    numbers: pl.DataFrame
    settings: pl.DataFrame
    comparisons: pl.DataFrame
    axes: dict[str, tuple[object, ...]]

    def best(self, n: int = 5, *, arrived_only: bool = True) -> pl.DataFrame:
        """The ``n`` settings of least residual (those where every run arrived, unless
        ``arrived_only`` is False)."""
        s = self.settings.filter(pl.col("all_arrived")) if arrived_only else self.settings
        return s.sort("residual", *SETTING_AXES, nulls_last=True).head(n)

    def setting(self, values: Mapping[str, object]) -> dict[str, object] | None:
        """The row of :attr:`settings` (as a dict) whose axes equal ``values`` (one value per
        axis of :data:`SETTING_AXES`; floats matched to a relative 1e-9), or None."""
        missing = [a for a in SETTING_AXES if a not in values]
        if missing:
            raise ValueError(f"setting: give every axis; missing {', '.join(missing)}")
        cond = pl.lit(True)
        for a in SETTING_AXES:
            v = values[a]
            if isinstance(v, float):
                cond &= (pl.col(a) - v).abs() <= 1e-9 * max(abs(v), 1e-300)
            else:
                cond &= pl.col(a) == v
        rows = self.settings.filter(cond)
        return rows.row(0, named=True) if rows.height else None

    def cell_table(self, row: dict[str, object]) -> pl.DataFrame:
        """The 16 numbers of the setting ``row`` (a row of :attr:`settings`), in Table III's
        order: scenario, controller, metric, value, lo, hi, paper, log_ratio."""
        cond = pl.lit(True)
        for a in SETTING_AXES:
            cond &= pl.col(a).is_null() if row[a] is None else pl.col(a) == row[a]
        return _table_order(self.numbers.filter(cond))

    def closest_numbers(self) -> pl.DataFrame:
        """For each of the 16 numbers: the paper's value, the range of ours over the box
        (``box_min``, ``box_max``), the setting whose value is nearest the paper's in ratio
        (its axes and ``ratio`` = ours / paper) and ``matches``: within :data:`MATCH_FACTOR`
        somewhere in the box. Settings where some run did not arrive are left out."""
        ok = self.settings.filter(pl.col("all_arrived")).select(SETTING_AXES)
        nums = self.numbers.join(ok, on=list(SETTING_AXES), how="semi", nulls_equal=True)
        keys = ["scenario", "controller", "metric"]
        nearest = (
            nums.filter(pl.col("log_ratio").is_not_null())
            .sort(pl.col("log_ratio").abs(), *SETTING_AXES, nulls_last=True)
            .group_by(keys, maintain_order=True)
            .first()
            .select(*keys, *SETTING_AXES, pl.col("log_ratio").exp().alias("ratio"))
        )
        spans = nums.group_by(keys).agg(
            pl.col("paper").first(),
            pl.col("value").min().alias("box_min"),
            pl.col("value").max().alias("box_max"),
        )
        out = spans.join(nearest, on=keys, how="left").with_columns(
            (
                pl.col("ratio").is_not_null()
                & (pl.col("ratio").log().abs() <= math.log(MATCH_FACTOR) + 1e-12)
            ).alias("matches")
        )
        return _table_order(out)

    def claims(self) -> pl.DataFrame:
        """The complex trajectory's reductions by the new controller (one row per setting
        without the leg, which the complex trajectory does not have), each with ``distance``
        = √((ct − 19.5)² + (ve − 11)²) percentage points from the paper's claims (Sec. IV) and
        ``reproduces`` = both within :data:`CLAIM_POINTS`; nearest first."""
        axes = [a for a in SETTING_AXES if a != "leg"]
        ct, ve = PAPER_REDUCTIONS["mean_cross_track"], PAPER_REDUCTIONS["mean_velocity_error"]
        return (
            self.settings.group_by(axes)
            .agg(
                pl.col("reduction_ct").first(),
                pl.col("reduction_ve").first(),
                pl.col("complex_arrived").first().alias("all_arrived"),
            )
            .with_columns(
                ((pl.col("reduction_ct") - ct) ** 2 + (pl.col("reduction_ve") - ve) ** 2)
                .sqrt()
                .alias("distance"),
                (
                    ((pl.col("reduction_ct") - ct).abs() <= CLAIM_POINTS)
                    & ((pl.col("reduction_ve") - ve).abs() <= CLAIM_POINTS)
                ).alias("reproduces"),
            )
            .sort("distance", *axes, nulls_last=True)
        )

    def conclusion_by_axis(self) -> pl.DataFrame:
        """Per axis and value: ``settings``, ``holds`` (how many of them the paper's conclusion
        holds in), ``timed_out`` (settings with a run that did not arrive), ``best_factor``
        (the least e^residual with that value), and ``fails`` (the comparisons that fail in
        some setting with that value, most often first, "π/4 eq. 13 (12)")."""
        frames = []
        fails = self.comparisons.filter(~pl.col("new_lower"))
        for axis in SETTING_AXES:
            per = (
                self.settings.group_by(axis)
                .agg(
                    pl.len().alias("settings"),
                    pl.col("holds").sum().cast(pl.Int64).alias("holds"),
                    (~pl.col("all_arrived")).sum().cast(pl.Int64).alias("timed_out"),
                    pl.col("factor").min().alias("best_factor"),
                )
                .sort(axis)
            )
            counts = (
                fails.group_by(axis, "scenario", "metric")
                .len()
                .sort("len", "scenario", "metric", descending=[True, False, False])
                .with_columns(
                    (
                        pl.col("scenario").replace_strict(PAPER_LABELS)
                        + pl.lit(" ")
                        + pl.col("metric").replace_strict(
                            {"mean_cross_track": "eq. 12", "mean_velocity_error": "eq. 13"}
                        )
                        + pl.lit(" (")
                        + pl.col("len").cast(pl.String)
                        + pl.lit(")")
                    ).alias("_f")
                )
                .group_by(axis, maintain_order=True)
                .agg(pl.col("_f").str.join(", ").alias("fails"))
            )
            per = per.join(counts, on=axis, how="left", nulls_equal=True).with_columns(
                pl.col("fails").fill_null("")
            )
            frames.append(
                per.select(
                    pl.lit(axis).alias("axis"),
                    pl.col(axis).cast(pl.String).alias("value"),
                    pl.col(axis).cast(pl.Float64, strict=False).alias("_sort"),
                    "settings",
                    "holds",
                    "timed_out",
                    "best_factor",
                    "fails",
                )
            )
        return pl.concat(frames).drop("_sort")

    def failing_comparisons(self) -> pl.DataFrame:
        """How many settings each (scenario, metric) comparison fails in (new not below
        standard), most first."""
        return (
            self.comparisons.group_by("scenario", "metric")
            .agg((~pl.col("new_lower")).sum().cast(pl.Int64).alias("fails"), pl.len())
            .filter(pl.col("fails") > 0)
            .sort("fails", "scenario", "metric", descending=[True, False, False])
        )


def _table_order(df: pl.DataFrame) -> pl.DataFrame:
    """``df`` sorted in Table III's order (scenario, controller, metric)."""
    s = {k: i for i, k in enumerate(PAPER_TABLE3)}
    c = {k: i for i, k in enumerate(CONTROLLERS)}
    m = {k: i for i, k in enumerate(METRICS)}
    return (
        df.with_columns(
            pl.col("scenario").replace_strict(s, return_dtype=pl.Int64).alias("_s"),
            pl.col("controller").replace_strict(c, return_dtype=pl.Int64).alias("_c"),
            pl.col("metric").replace_strict(m, return_dtype=pl.Int64).alias("_m"),
        )
        .sort("_s", "_c", "_m")
        .drop("_s", "_c", "_m")
    )


def _sensitivity_cells(
    part: pl.DataFrame, offsets: np.ndarray, levels: Sequence[float]
) -> pl.DataFrame:
    """One row per Table III cell and setting (spread included): each metric's mean, min and max
    over the cell's runs, its run and arrival counts. The complex trajectory has no leg: its
    cells are repeated for every leg found."""
    frames = []
    for s in levels:
        mask = in_spread(offsets, s)
        frames.append(part.filter(pl.Series(mask)).with_columns(pl.lit(s).alias("spread")))
    long = pl.concat(frames)
    legs = sorted(v for v in long["leg"].unique().to_list() if v is not None)
    cells = long.group_by(
        "scenario", "controller", "gains_read", "leg", "tolerance", "dt", "spread"
    ).agg(
        *[
            e
            for m in METRICS
            for e in (
                ordered.mean(m, ordered=False).alias(f"{m}"),
                pl.col(m).min().alias(f"{m}_lo"),
                pl.col(m).max().alias(f"{m}_hi"),
            )
        ],
        pl.len().cast(pl.Int64).alias("n_runs"),
        pl.col("arrived").sum().cast(pl.Int64).alias("n_arrived"),
    )
    if legs:  # the complex trajectory's cells stand for every leg
        shared = cells.filter(pl.col("leg").is_null()).drop("leg")
        shared = shared.join(pl.DataFrame({"leg": legs}), how="cross")
        cells = pl.concat([cells.filter(pl.col("leg").is_not_null()), shared.select(cells.columns)])
    return cells


def _sensitivity_numbers(cells: pl.DataFrame) -> pl.DataFrame:
    """``cells`` in long form, one row per number (metric) beside the paper's value and the log
    of their ratio (null where either is not positive)."""
    metrics = list(METRICS)
    paper = pl.DataFrame(
        [
            (sc, c, m, PAPER_TABLE3[sc][c][j])
            for sc in PAPER_TABLE3
            for c in CONTROLLERS
            for j, m in enumerate(metrics)
        ],
        schema=["scenario", "controller", "metric", "paper"],
        orient="row",
    )
    keys = ["scenario", "controller", *SETTING_AXES]
    numbers = pl.concat(
        [
            cells.select(
                *keys,
                pl.lit(m).alias("metric"),
                pl.col(m).alias("value"),
                pl.col(f"{m}_lo").alias("lo"),
                pl.col(f"{m}_hi").alias("hi"),
                "n_runs",
                "n_arrived",
            )
            for m in metrics
        ]
    ).join(paper, on=["scenario", "controller", "metric"], how="left")
    return numbers.with_columns(
        pl.when((pl.col("value") > 0) & (pl.col("paper") > 0))
        .then((pl.col("value") / pl.col("paper")).log())
        .otherwise(None)
        .alias("log_ratio")
    )


def _sensitivity_comparisons(numbers: pl.DataFrame) -> pl.DataFrame:
    """Per setting, trajectory and metric: the standard and new laws' values and whether the new
    one is lower (the paper's conclusion), with the run and arrival counts (``_runs``,
    ``_arr``)."""
    return (
        numbers.group_by(*SETTING_AXES, "scenario", "metric")
        .agg(
            pl.col("value").filter(pl.col("controller") == "standard").first().alias("standard"),
            pl.col("value").filter(pl.col("controller") == "new").first().alias("new"),
            pl.col("n_arrived").sum().alias("_arr"),
            pl.col("n_runs").sum().alias("_runs"),
        )
        .filter(pl.col("standard").is_not_null() & pl.col("new").is_not_null())
        .with_columns((pl.col("new") < pl.col("standard")).alias("new_lower"))
    )


def _complex_reductions(comparisons: pl.DataFrame) -> pl.DataFrame:
    """Per setting: the complex trajectory's reductions of eq. 12 and eq. 13 by the new law (%,
    the paper's 19.5 and 11) and whether all its runs arrived."""
    complex_ = comparisons.filter(pl.col("scenario") == "complex")
    return (
        complex_.with_columns(
            (100.0 * (pl.col("standard") - pl.col("new")) / pl.col("standard")).alias("_red")
        )
        .group_by(list(SETTING_AXES))
        .agg(
            pl.col("_red")
            .filter(pl.col("metric") == "mean_cross_track")
            .first()
            .alias("reduction_ct"),
            pl.col("_red")
            .filter(pl.col("metric") == "mean_velocity_error")
            .first()
            .alias("reduction_ve"),
            (pl.col("_arr") == pl.col("_runs")).all().alias("complex_arrived"),
        )
    )


def _sensitivity_settings(numbers: pl.DataFrame, comparisons: pl.DataFrame) -> pl.DataFrame:
    """One row per setting with all of Table III's numbers: the fit (residual: RMS of the log
    ratios; factor: its exp), the numbers within :data:`MATCH_FACTOR`, arrival, the paper's
    conclusion and the complex trajectory's reductions."""
    axes = list(SETTING_AXES)
    n_numbers = len(PAPER_TABLE3) * len(CONTROLLERS) * len(METRICS)
    log_match = math.log(MATCH_FACTOR) + 1e-12
    return (
        numbers.group_by(axes)
        .agg(
            pl.len().alias("n_numbers"),
            ordered.mean(pl.col("log_ratio") ** 2, ordered=False).sqrt().alias("residual"),
            pl.col("log_ratio").null_count().alias("_bad"),
            (pl.col("log_ratio").abs() <= log_match).sum().cast(pl.Int64).alias("within"),
            (pl.col("n_arrived") == pl.col("n_runs")).all().alias("all_arrived"),
            # each cell appears once per metric: half the sum is the setting's runs
            (pl.col("n_runs").sum() // 2).cast(pl.Int64).alias("n_runs"),
        )
        .filter(pl.col("n_numbers") == n_numbers)
        .with_columns(
            pl.when(pl.col("_bad") == 0)
            .then(pl.col("residual"))
            .otherwise(float("inf"))
            .alias("residual")
        )
        .join(
            comparisons.group_by(axes).agg(
                pl.col("new_lower").all().alias("holds"),
                pl.col("new_lower").sum().cast(pl.Int64).alias("n_lower"),
            ),
            on=axes,
            how="left",
            nulls_equal=True,
        )
        .join(_complex_reductions(comparisons), on=axes, how="left", nulls_equal=True)
        .with_columns(pl.col("residual").exp().alias("factor"))
        .drop("_bad", "n_numbers")
        .sort(*axes)
    )


def sensitivity(runs: pl.DataFrame) -> Sensitivity:
    """Table III at every setting of the free choices found in ``runs`` (a sweep log's runs
    table; see ``data/sweeps/table3-sensitivity.toml``): the 16 numbers per setting, the fit to
    the paper's values, the paper's conclusion and the complex trajectory's reductions.

    A cell of a setting is the mean over its runs: the runs of that trajectory, controller,
    reading of the gains, leg (turns), tolerance and dt whose start-heading offset is one of
    the starts of the setting's spread (:func:`in_spread`). The complex trajectory has no leg:
    its cells are shared by every leg. A setting needs all 8 cells.

    Raises:
        ValueError: ``runs`` hold no run of Table III's trajectories at the paper's gains
            (read in mm or m), or no spread level (no run from the unperturbed start).
    """
    part = sensitivity_runs(runs)
    if part.height == 0:
        raise ValueError(
            "no runs of Table III's trajectories with the paper's gains (read in mm or m)"
        )
    offsets = part["heading_offset"].to_numpy()
    levels = spread_levels(offsets)
    if not levels:
        raise ValueError("no run starts from the unperturbed heading: no spread level")
    numbers = _sensitivity_numbers(_sensitivity_cells(part, offsets, levels))
    axes = list(SETTING_AXES)
    comparisons = _sensitivity_comparisons(numbers)
    settings = _sensitivity_settings(numbers, comparisons)
    kept = settings.select(axes)
    numbers = numbers.join(kept, on=axes, how="semi", nulls_equal=True)
    comparisons = comparisons.join(kept, on=axes, how="semi", nulls_equal=True).drop(
        "_arr", "_runs"
    )
    values = {
        a: tuple(sorted(v for v in settings[a].unique().to_list() if v is not None)) for a in axes
    }
    return Sensitivity(numbers=numbers, settings=settings, comparisons=comparisons, axes=values)
