"""The report's figures, each a function that draws on a matplotlib ``Axes`` it is given.

Nothing here simulates, reads a file or creates a figure except :func:`new_figure`,
:func:`new_mosaic`, :func:`save` and :func:`save_as`: data come in as polars frames of the log
readers' columns (or numpy arrays), and every function returns the ``Axes`` it drew on. Units
are the paper preset's: x, y and the cross-track error T in mm, v in mm/s, ω in rad/s, t in s,
turn angles in degrees.

Trace frames (one robot's run, sorted by step) need the columns of
:data:`wpsim.sim.TRACE_FIELDS` that a figure uses: ``x``, ``y`` (paths), ``t`` and
``cross_track`` (eq. 9), ``v`` / ``omega`` (applied, after the limits) or ``v_cmd`` /
``omega_cmd`` (the control law's output).

Figures of the paper: :func:`trajectories` (Fig. 2, 6 and 7 (a)), :func:`pareto_fronts`
(Fig. 5), :func:`time_series` (Fig. 7 (b)–(d)). Beyond the paper: :func:`error_vs_turn_angle`,
:func:`max_cross_track_distribution`, :func:`corner_zoom`, :func:`gain_comparison`, and
:func:`one_run` (``wpsim run --plot``).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib as mpl
import numpy as np
import numpy.typing as npt
import polars as pl
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from wpsim.kernel import fmath

__all__ = [
    "CONTROLLER_COLORS",
    "color",
    "corner_zoom",
    "error_vs_turn_angle",
    "gain_comparison",
    "gain_sets_vs_turn_angle",
    "log_scale",
    "max_cross_track_distribution",
    "new_figure",
    "new_mosaic",
    "one_run",
    "pareto_fronts",
    "save",
    "save_as",
    "time_series",
    "trajectories",
]

#: Colour of each built-in controller, the same in every figure (ColorBrewer Dark2; the paper's
#: two laws a colour-blind safe pair).
CONTROLLER_COLORS: dict[str, str] = {
    "standard": "#d95f02",
    "new": "#1b9e77",
    "switching": "#7570b3",
    "pure_pursuit": "#e7298a",
    "rpp": "#66a61e",
    "stanley": "#e6ab02",
}
_OTHER_COLORS = ("#a6761d", "#666666", "#1f78b4", "#b15928", "#6a3d9a", "#000000")
#: Line style of each gain set (:attr:`wpsim.sweep.RunSpec.gain_set`) in the peer figures.
GAIN_SET_STYLES: dict[str, str] = {"default": "--", "tuned": "-"}
#: Drawing of the reference waypoint path.
_PATH_STYLE = {"color": "0.15", "linestyle": "--", "linewidth": 1.0, "marker": "o", "ms": 3.5}
#: Fixed style for every figure (no dependence on the user's matplotlibrc).
_RC = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "savefig.dpi": 110,
    "svg.hashsalt": "wpsim-report",  # stable ids inside the SVG: same data, same bytes
    "svg.fonttype": "path",  # text as paths: the SVG needs no font installed
    "text.parse_math": False,  # names from logs ("$x$") are drawn as written, never as math
}


def literal_text() -> contextlib.AbstractContextManager[None]:
    """A context in which every text created is drawn as written: ``$…$`` in a scenario or
    controller name read from a log is not mathtext (which would render it as math, or fail on
    it). The report draws all its figures inside it (text objects take the setting when they
    are created, so :func:`new_figure`'s own context is not enough for labels and legends)."""
    return mpl.rc_context({"text.parse_math": False})


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _log_tick(value: float, axis: object) -> str:
    """A log axis's tick label as plain text ("10³", "200"), never mathtext: the report draws
    every text with ``text.parse_math`` off (so that a name read from a log stays literal),
    which would print matplotlib's own "$\\mathdefault{10^{3}}$" labels as written. Decades are
    labelled; the ticks between them too when the axis spans less than two decades."""
    if not (value > 0 and math.isfinite(value)):
        return ""
    exp = math.log10(value)
    if abs(exp - round(exp)) < 1e-9:
        e = round(exp)
        return "1" if e == 0 else "10" if e == 1 else "10" + str(e).translate(_SUPERSCRIPT)
    lo, hi = axis.get_view_interval()  # type: ignore[attr-defined]
    if lo > 0 and hi > 0 and math.log10(max(lo, hi) / min(lo, hi)) < 2:
        return f"{value:g}"
    return ""


def log_scale(ax: Axes, which: str = "y") -> Axes:
    """Put ``ax``'s ``which`` axis ("x" or "y") on a log scale with plain-text tick labels
    (:func:`_log_tick`)."""
    from matplotlib.ticker import FuncFormatter

    axis = ax.yaxis if which == "y" else ax.xaxis
    (ax.set_yscale if which == "y" else ax.set_xscale)("log")
    formatter = FuncFormatter(lambda v, _pos: _log_tick(v, axis))
    axis.set_major_formatter(formatter)
    axis.set_minor_formatter(formatter)
    return ax


def color(controller: str, index: int = 0) -> str:
    """The colour of ``controller``: fixed for the built-in controllers, else from a cycle by
    ``index`` (its position among the controllers shown)."""
    return CONTROLLER_COLORS.get(controller, _OTHER_COLORS[index % len(_OTHER_COLORS)])


def new_figure(ncols: int = 1, nrows: int = 1, *, width: float = 6.4, height: float = 4.0):
    """A figure with an (nrows, ncols) grid of Axes (sizes in inches), without pyplot (so no
    GUI backend and no global figure registry). Returns ``(fig, axes)`` with ``axes`` a 2-D
    object array."""
    with mpl.rc_context(_RC):
        fig = Figure(figsize=(width, height), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def new_mosaic(layout: list[list[str]], *, width: float = 9.0, height: float = 5.0):
    """A figure with Axes laid out by name as :meth:`matplotlib.figure.Figure.subplot_mosaic`
    does (``[["path", "ct"], ["path", "omega"]]``); returns ``(fig, axes by name)``."""
    with mpl.rc_context(_RC):
        fig = Figure(figsize=(width, height), layout="constrained")
        axes = fig.subplot_mosaic(layout)
    return fig, axes


def save_as(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path``, as PNG or SVG by its suffix (``.png``, ``.svg``), with no
    creation date (the same figure gives the same bytes)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg"):
        raise ValueError(f"{path}: expected a .png or .svg file")
    metadata = {"Software": None} if fmt == "png" else {"Date": None, "Creator": None}
    with mpl.rc_context(_RC):
        fig.savefig(path, format=fmt, metadata=metadata)
    return path


def save(fig: Figure, directory: str | Path, stem: str) -> tuple[Path, Path]:
    """Write ``fig`` as ``<directory>/<stem>.png`` and ``.svg``; return the two paths.

    The files carry no creation date, so the same figure gives the same bytes."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    png, svg = directory / f"{stem}.png", directory / f"{stem}.svg"
    with mpl.rc_context(_RC):
        fig.savefig(png, format="png", metadata={"Software": None})
        # The layout is fixed now: the SVG reuses it instead of solving it again.
        fig.set_layout_engine("none")
        fig.savefig(svg, format="svg", metadata={"Date": None, "Creator": None})
    return png, svg


#: Legend positions tried, in order of preference: (column, row) of a third of the axes.
_CORNERS = {
    "upper right": (2, 2),
    "upper left": (0, 2),
    "lower left": (0, 0),
    "lower right": (2, 0),
    "center right": (2, 1),
    "center left": (0, 1),
    "upper center": (1, 2),
    "lower center": (1, 0),
}


def _annotate(
    ax: Axes,
    xlabel: str | None,
    ylabel: str,
    title: str | None,
    legend: bool = True,
    **kw: object,
) -> Axes:
    """Axis labels (x only if given), the title if any and (with ``legend``) the legend."""
    if xlabel is not None:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if legend:
        _legend(ax, framealpha=0.85, **kw)
    return ax


def _legend(ax: Axes, **kw: object) -> None:
    """A legend where it covers the fewest data points of ``ax``: a corner, else a side.

    matplotlib's ``loc="best"`` tests every vertex of every line, which costs seconds for
    traces of 10⁴ samples; this counts at most 2 000 points per line in each box of a 3 × 3
    grid over the axes (lines with few vertices are sampled along their segments)."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    counts = dict.fromkeys(_CORNERS, 0)
    for line in ax.get_lines():
        if line.get_transform() is not ax.transData:  # e.g. axhline: x in axes fractions
            continue
        xy = np.asarray(line.get_xydata(), dtype=np.float64)
        if xy.ndim != 2 or xy.shape[0] == 0:
            continue
        xy = xy[:: max(1, xy.shape[0] // 2000)]
        xy = xy[np.isfinite(xy).all(axis=1)]
        if 1 < xy.shape[0] < 200:  # few vertices: sample the segments between them too
            s = np.linspace(0.0, xy.shape[0] - 1.0, 200)
            xy = np.column_stack([np.interp(s, np.arange(xy.shape[0]), xy[:, j]) for j in range(2)])
        u = (xy[:, 0] - x0) / ((x1 - x0) or 1.0)
        v = (xy[:, 1] - y0) / ((y1 - y0) or 1.0)
        cu, cv = np.floor(u * 3), np.floor(v * 3)
        for name, (col, row) in _CORNERS.items():
            counts[name] += int(np.count_nonzero((cu == col) & (cv == row)))
    best = min(_CORNERS, key=lambda name: counts[name])  # ties: the first, upper right
    ax.legend(loc=best, **kw)  # type: ignore[arg-type]


def _xy(frame: pl.DataFrame, *cols: str) -> list[np.ndarray]:
    missing = [c for c in cols if c not in frame.columns]
    if missing:
        raise ValueError(
            f"trace frame lacks the column(s) {', '.join(missing)}; has {', '.join(frame.columns)}"
        )
    return [frame[c].to_numpy() for c in cols]


def _waypoints(waypoints: npt.ArrayLike) -> np.ndarray:
    wp = np.asarray(waypoints, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
        raise ValueError(f"waypoints must be an (M, 2) array with M >= 2, got shape {wp.shape}")
    return wp


def trajectories(
    ax: Axes,
    waypoints: npt.ArrayLike,
    traces: Mapping[str, pl.DataFrame],
    *,
    title: str | None = None,
    tolerance: float | None = None,
    legend: bool = True,
) -> Axes:
    """The waypoint path and the robot's path under each controller (paper Fig. 2, 6, 7 (a)).

    Args:
        ax: where to draw; its aspect is set equal (x and y in mm).
        waypoints: (M, 2) reference waypoints, mm.
        traces: controller (legend label) -> trace frame with ``x``, ``y`` (mm), in step order.
        title: axes title.
        tolerance: d_T of eq. 11, mm; if given, a circle of that radius is drawn at each
            interior and the last waypoint.
        legend: draw a legend.
    """
    wp = _waypoints(waypoints)
    ax.plot(wp[:, 0], wp[:, 1], label="waypoints", zorder=1, **_PATH_STYLE)
    if tolerance is not None and tolerance > 0:
        for p in wp[1:]:
            ax.add_patch(Circle(p, tolerance, fill=False, lw=0.5, color="0.5", zorder=1))
    for i, (label, frame) in enumerate(traces.items()):
        x, y = _xy(frame, "x", "y")
        ax.plot(x, y, color=color(label, i), lw=1.3, label=label, zorder=2)
        if x.size:
            ax.plot(x[-1], y[-1], marker="x", color=color(label, i), ms=5, zorder=3)
    ax.set_aspect("equal", adjustable="datalim")
    return _annotate(ax, "x (mm)", "y (mm)", title, legend)


def time_series(
    ax: Axes,
    traces: Mapping[str, pl.DataFrame],
    column: str,
    *,
    ylabel: str,
    title: str | None = None,
    reference: float | None = None,
    smooth: int | None = None,
    legend: bool = True,
) -> Axes:
    """``column`` against time t (s) for each controller (paper Fig. 7 (b)–(d)).

    Args:
        traces: controller -> trace frame with ``t`` (s) and ``column``.
        column: e.g. ``cross_track`` (eq. 9, mm), ``v`` (mm/s), ``omega`` (rad/s).
        ylabel: the y label, with its unit.
        reference: a value drawn as a thin horizontal line (e.g. v_r, or 0).
        smooth: if given, a window in samples: the centred running mean over the window is
            drawn as a line and the running min–max as a band (for chattering signals, whose
            every sample would fill the plot), both at every (smooth // 10)-th sample.
    """
    for i, (label, frame) in enumerate(traces.items()):
        t, y = _xy(frame, "t", column)
        c = color(label, i)
        if smooth is not None and smooth > 1 and y.size >= smooth:
            win = np.lib.stride_tricks.sliding_window_view(y, smooth)
            lo = (smooth - 1) // 2
            # Window statistics change little from one sample to the next: draw every
            # (smooth // 10)-th (and the last), which keeps the SVG small.
            keep = np.unique(np.r_[0 : win.shape[0] : max(1, smooth // 10), win.shape[0] - 1])
            tw = t[lo : lo + win.shape[0]][keep]
            w_lo, w_hi = win.min(axis=1)[keep], win.max(axis=1)[keep]
            ax.fill_between(tw, w_lo, w_hi, color=c, alpha=0.2, lw=0)
            mean = win.mean(axis=1)[keep]
            ax.plot(tw, mean, color=c, lw=1.3, label=f"{label} (mean; band: range)")
        else:
            ax.plot(t, y, color=c, lw=0.9, label=label)
    if reference is not None:
        ax.axhline(reference, color="0.3", lw=0.7, ls=":", zorder=0)
    return _annotate(ax, "t (s)", ylabel, title, legend and bool(traces))


def one_run(
    axes: Mapping[str, Axes],
    waypoints: npt.ArrayLike,
    trace: pl.DataFrame,
    *,
    label: str,
    tolerance: float | None = None,
    title: str | None = None,
) -> Mapping[str, Axes]:
    """One run (``wpsim run --plot``): on ``axes["path"]`` the waypoints, their tolerance
    circles and the robot's true path (and, when the trace has ``est_x``, ``est_y``, the pose
    the controller estimated, as under the realistic robot model); on ``axes["cross_track"]``
    the cross-track error T (eq. 9, mm) and on ``axes["omega"]`` the applied ω (rad/s), both
    against t (s).

    Args:
        trace: the run's trace frame (``t``, ``x``, ``y``, ``cross_track``, ``omega``; sorted by
            step).
        label: the controller's name (the true path's legend and colour).
    """
    paths = {label: trace}
    if "est_x" in trace.columns:
        estimated = trace.select(pl.col("est_x").alias("x"), pl.col("est_y").alias("y"))
        paths["estimated pose"] = estimated
    trajectories(axes["path"], waypoints, paths, title=title, tolerance=tolerance)
    series = {label: trace}
    time_series(axes["cross_track"], series, "cross_track", ylabel="T (mm), eq. 9", reference=0.0)
    time_series(axes["omega"], series, "omega", ylabel="ω applied (rad/s)", reference=0.0)
    for name in ("cross_track", "omega"):
        legend = axes[name].get_legend()
        if legend is not None:
            legend.remove()
    return axes


def pareto_fronts(
    ax: Axes,
    fronts: Mapping[str, npt.ArrayLike],
    *,
    point_a: Mapping[str, npt.ArrayLike] | None = None,
    evaluations: Mapping[str, npt.ArrayLike] | None = None,
    references: Mapping[str, npt.ArrayLike] | None = None,
    origin: bool = False,
    title: str | None = None,
    labels: Sequence[str] = (
        "mean cross-track error, eq. 12 (mm)",
        "mean velocity error, eq. 13 (mm/s)",
    ),
) -> Axes:
    """Pareto fronts of the tuning, one per controller, with point A marked (paper Fig. 5).

    Args:
        fronts: controller -> (F, 2) objectives of its non-dominated set: eq. 12 (mm), eq. 13
            (mm/s).
        point_a: controller -> (2,) objectives of its chosen point "A".
        evaluations: controller -> (E, 2) objectives of every evaluation, drawn faintly
            (non-finite rows are skipped). The view is fitted to the fronts, not to these.
        references: controller -> (2,) objectives of reference gains (e.g. the paper's
            point A), drawn as diamonds.
        origin: include the origin in the view (to compare distances to it, as the paper
            does with its Fig. 5).
        labels: axis labels (x, y).
    """
    point_a = point_a or {}
    references = references or {}
    xs, ys = [], []
    for i, (name, F) in enumerate(fronts.items()):
        F = np.asarray(F, dtype=np.float64).reshape(-1, 2)
        F = F[np.isfinite(F).all(axis=1)]
        order = np.argsort(F[:, 0], kind="stable")
        F = F[order]
        c = color(name, i)
        if evaluations is not None and name in evaluations:
            E = np.asarray(evaluations[name], dtype=np.float64).reshape(-1, 2)
            E = E[np.isfinite(E).all(axis=1)]
            ax.scatter(E[:, 0], E[:, 1], s=5, color=c, alpha=0.3, lw=0, rasterized=True)
        ax.plot(F[:, 0], F[:, 1], "o-", color=c, ms=3, lw=0.8, label=f"{name}: front ({len(F)})")
        xs.append(F[:, 0])
        ys.append(F[:, 1])
        if name in point_a:
            a = np.asarray(point_a[name], dtype=np.float64).ravel()
            ax.plot(a[0], a[1], marker="*", ms=13, color=c, mec="black", mew=0.7, ls="none")
            ax.annotate(
                f"A ({name})",
                (a[0], a[1]),
                xytext=(6, 6),
                textcoords="offset points",
                fontsize=8,
            )
            xs.append(a[:1])
            ys.append(a[1:2])
        if name in references:
            r = np.asarray(references[name], dtype=np.float64).ravel()
            if np.isfinite(r).all():
                ax.plot(
                    r[0],
                    r[1],
                    marker="D",
                    ms=7,
                    color="white",
                    mec=c,
                    mew=1.6,
                    ls="none",
                    label=f"{name}: default gains",
                )
                xs.append(r[:1])
                ys.append(r[1:2])
    if xs:
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        if x.size:
            x_lo = 0.0 if origin else float(x.min())
            y_lo = 0.0 if origin else float(y.min())
            ax.set_xlim(*_padded(x_lo, float(x.max())))
            ax.set_ylim(*_padded(y_lo, float(y.max())))
    return _annotate(ax, labels[0], labels[1], title, bool(fronts))


def _padded(lo: float, hi: float, pad: float = 0.08) -> tuple[float, float]:
    """The range [lo, hi] widened by ``pad`` of its span on each side (never below 0, since
    both objectives are non-negative errors, unless the data are)."""
    span = hi - lo if hi > lo else max(abs(hi), 1.0) * 0.5
    low = lo - pad * span
    return (max(low, 0.0) if lo >= 0 else low), hi + pad * span


def error_vs_turn_angle(
    ax: Axes,
    table: pl.DataFrame,
    *,
    x: str,
    y: str,
    lo: str,
    hi: str,
    ylabel: str,
    title: str | None = None,
    controller: str = "controller",
) -> Axes:
    """A per-controller error against turn angle, with a confidence band.

    Args:
        table: one row per (controller, turn-angle bin), e.g. from :mod:`wpsim.analysis`;
            ``x`` the bin's centre (degrees), ``y`` the mean, ``lo`` / ``hi`` the band
            (e.g. a 95 % confidence interval). Rows with a null ``y`` are skipped.
        controller: column naming the controller.
    """
    for i, name in enumerate(table[controller].unique(maintain_order=True).to_list()):
        part = table.filter((pl.col(controller) == name) & pl.col(y).is_not_null()).sort(x)
        xv, yv, lv, hv = (part[c].to_numpy().astype(np.float64) for c in (x, y, lo, hi))
        c = color(name, i)
        ax.fill_between(xv, lv, hv, color=c, alpha=0.25, lw=0)
        ax.plot(xv, yv, "o-", color=c, ms=3, lw=1.1, label=name)
    return _annotate(ax, "turn angle (degrees)", ylabel, title)


def gain_sets_vs_turn_angle(
    ax: Axes,
    table: pl.DataFrame,
    *,
    x: str,
    y: str,
    ylabel: str,
    lo: str | None = None,
    hi: str | None = None,
    title: str | None = None,
    legend: bool = True,
) -> Axes:
    """Every (controller, gain set) of ``table`` against turn angle: one colour per controller,
    dashed for its default gains and solid for its tuned ones (:data:`GAIN_SET_STYLES`; other
    gain sets dotted), with a band from ``lo`` / ``hi`` if given (e.g. a 95 % confidence
    interval).

    Args:
        table: one row per (controller, gain_set, turn-angle bin); ``x`` the bin's centre
            (degrees), ``y`` the value. Rows with a null ``y`` are skipped.
    """
    names = table["controller"].unique(maintain_order=True).to_list()
    for i, name in enumerate(names):
        c = color(name, i)
        mine = table.filter(pl.col("controller") == name)
        for gain_set in mine["gain_set"].unique(maintain_order=True).to_list():
            part = mine.filter((pl.col("gain_set") == gain_set) & pl.col(y).is_not_null()).sort(x)
            xv, yv = (part[col].to_numpy().astype(np.float64) for col in (x, y))
            if lo is not None and hi is not None:
                lv, hv = (part[col].to_numpy().astype(np.float64) for col in (lo, hi))
                ax.fill_between(xv, lv, hv, color=c, alpha=0.15, lw=0)
            ax.plot(
                xv,
                yv,
                ls=GAIN_SET_STYLES.get(gain_set, ":"),
                marker="o",
                color=c,
                ms=2.5,
                lw=1.1,
                label=f"{name} ({gain_set})",
            )
    return _annotate(ax, "turn angle (degrees)", ylabel, title, legend, ncols=2)


def max_cross_track_distribution(
    ax: Axes,
    runs: pl.DataFrame,
    *,
    column: str = "max_cross_track",
    controller: str = "controller",
    bins: int = 40,
    title: str | None = None,
) -> Axes:
    """Distribution of max |T| (mm) per controller: step histograms on shared bins, with the
    median marked by a vertical line.

    Args:
        runs: one row per run with ``controller`` and ``column`` (mm).
        bins: number of bins spanning all controllers' finite values.
    """
    finite = runs.filter(pl.col(column).is_not_null() & pl.col(column).is_finite())
    values = finite[column].to_numpy()
    if values.size == 0:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        return ax
    edges = np.histogram_bin_edges(values, bins=bins)
    for i, name in enumerate(finite[controller].unique(maintain_order=True).to_list()):
        v = finite.filter(pl.col(controller) == name)[column].to_numpy()
        c = color(name, i)
        counts, _ = np.histogram(v, bins=edges)
        med = float(np.median(v))
        ax.stairs(counts, edges, fill=True, alpha=0.25, color=c)
        ax.stairs(counts, edges, color=c, lw=1.2, label=f"{name} (median {med:.1f} mm)")

        ax.axvline(med, color=c, lw=1.0, ls="--")
    return _annotate(ax, "max |T| over a run (mm)", "runs", title)


def corner_zoom(
    ax: Axes,
    waypoints: npt.ArrayLike,
    traces: Mapping[str, pl.DataFrame],
    *,
    corner: int,
    radius: float,
    tolerance: float | None = None,
    title: str | None = None,
) -> Axes:
    """A close view of waypoint ``corner`` of the path: a square window around everything the
    robots' paths do within ``radius`` mm of the corner (and the corner itself), with the
    waypoint's tolerance circle (d_T, mm) if given."""
    wp = _waypoints(waypoints)
    if not 0 <= corner < wp.shape[0]:
        raise ValueError(f"corner must index one of the {wp.shape[0]} waypoints, got {corner}")
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0 mm, got {radius}")
    trajectories(ax, wp, traces, tolerance=tolerance, legend=False)
    c = wp[corner]
    pts = [c[None, :] + np.array([[-1.0, -1.0], [1.0, 1.0]]) * (tolerance or 0.0)]
    for frame in traces.values():
        x, y = _xy(frame, "x", "y")
        xy = np.column_stack([x, y])
        pts.append(xy[fmath.hypot(*(xy - c).T) <= radius])
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    mid = (lo + hi) / 2
    half = 0.55 * float(max(hi - lo)) or radius
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    _legend(ax, framealpha=0.85)
    if title:
        ax.set_title(title)
    return ax


def gain_comparison(
    ax: Axes,
    table: pl.DataFrame,
    *,
    group: str,
    metric: str,
    lo: str | None = None,
    hi: str | None = None,
    ylabel: str,
    title: str | None = None,
    controller: str = "controller",
) -> Axes:
    """Grouped bars: ``metric`` for each ``group`` (e.g. which gains: "paper A", "tuned on the
    3π/4 turn", "robust") and each controller, with optional error bars from ``lo`` / ``hi``.

    Args:
        table: one row per (controller, group).
    """
    groups = table[group].unique(maintain_order=True).to_list()
    names = table[controller].unique(maintain_order=True).to_list()
    width = 0.8 / max(len(names), 1)
    pos = np.arange(len(groups), dtype=np.float64)
    for i, name in enumerate(names):
        part = table.filter(pl.col(controller) == name)
        vals, err_lo, err_hi = [], [], []
        for g in groups:
            row = part.filter(pl.col(group) == g)
            v = float(row[metric][0]) if len(row) and row[metric][0] is not None else np.nan
            vals.append(v)
            if lo is not None and hi is not None and len(row):
                err_lo.append(v - float(row[lo][0]))
                err_hi.append(float(row[hi][0]) - v)
        yerr = np.array([err_lo, err_hi]) if err_lo else None
        ax.bar(
            pos + (i - (len(names) - 1) / 2) * width,
            vals,
            width,
            yerr=yerr,
            color=color(name, i),
            label=name,
            capsize=2,
            error_kw={"lw": 0.8},
        )
    ax.set_xticks(pos, groups)
    return _annotate(ax, None, ylabel, title)
