"""Polylines, the paper's scenarios and a seeded generator of random sharp-turn polylines.

Geometry: x east, y north, mm. Headings and turn angles in rad, counter-clockwise positive. The
*turn angle* at an interior waypoint k is the signed change of direction from segment k−1→k to
segment k→k+1, in (−π, π]: 0 is straight on, ±π a U-turn, positive a left turn. The paper's
"turning angle of 3π/4" is a turn of magnitude 3π/4.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wpsim import defaults
from wpsim._types import F64, I64
from wpsim.kernel import fmath


def wrap_angle(a: F64) -> F64:
    """Angles wrapped to [−π, π), rad (exact arithmetic: the same bits on every CPU). The
    remainder of a + π just below 2π, less π, can round to +π: that value becomes −π
    (:func:`wpsim.kernel.fmath.wrap_angle`)."""
    return fmath.wrap_angle(a)


@dataclass(frozen=True, slots=True, eq=False)
class Polyline:
    """A waypoint path q_w0 … q_wn (paper Fig. 1).

    Attributes:
        waypoints: (M, 2) float64, mm, M ≥ 2, finite, no two consecutive points equal.
        name: a label used in tables and logs.
    """

    waypoints: F64
    name: str = "polyline"

    def __post_init__(self) -> None:
        wp = np.array(self.waypoints, dtype=np.float64, copy=True)
        if wp.ndim != 2 or wp.shape[1] != 2:
            raise ValueError(
                f"polyline {self.name!r}: waypoints must have shape (M, 2), got {wp.shape}"
            )
        if wp.shape[0] < 2:
            raise ValueError(
                f"polyline {self.name!r}: needs at least 2 waypoints, got {wp.shape[0]}"
            )
        bad = ~np.isfinite(wp)
        if bad.any():
            k, c = np.argwhere(bad)[0]
            raise ValueError(
                f"polyline {self.name!r}: waypoint {k} has a non-finite {'xy'[c]} "
                f"coordinate ({wp[k, c]})"
            )
        same = np.all(wp[1:] == wp[:-1], axis=1)
        if same.any():
            k = int(np.argmax(same))
            raise ValueError(
                f"polyline {self.name!r}: waypoints {k} and {k + 1} are equal "
                f"({wp[k, 0]:g}, {wp[k, 1]:g}); the segment direction φ (eq. 10) is undefined"
            )
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints", wp)

    @property
    def n_waypoints(self) -> int:
        return int(self.waypoints.shape[0])

    @property
    def segment_headings(self) -> F64:
        """(M−1,) direction φ of each segment k→k+1 (eq. 10 with atan2), rad."""
        d = np.diff(self.waypoints, axis=0)
        return fmath.arctan2(d[:, 1], d[:, 0])

    @property
    def segment_lengths(self) -> F64:
        """(M−1,) segment lengths, mm."""
        return fmath.hypot(*np.diff(self.waypoints, axis=0).T)

    @property
    def length(self) -> float:
        """Total path length, mm."""
        return float(self.segment_lengths.sum())

    @property
    def turn_angles(self) -> F64:
        """(M−2,) signed turn angle at each interior waypoint, rad, in (−π, π]."""
        h = self.segment_headings
        t = wrap_angle(np.diff(h))
        return np.where(t == -np.pi, np.pi, t)

    def transformed(self, *, angle: float, offset: tuple[float, float], mirror: bool) -> Polyline:
        """The polyline mirrored (y → −y, first), rotated by ``angle`` rad and translated (mm)."""
        wp = self.waypoints * (np.array([1.0, -1.0]) if mirror else 1.0)
        c, s = math.cos(angle), math.sin(angle)
        x, y = wp[:, 0], wp[:, 1]  # rotated elementwise: a matrix product would go to BLAS,
        rotated = np.stack([x * c - y * s, x * s + y * c], axis=1)  # whose kernel is the CPU's
        return Polyline(rotated + np.asarray(offset, dtype=np.float64), name=self.name)


@dataclass(frozen=True, slots=True, eq=False)
class PathBatch:
    """P polylines padded to a common length, for the batched simulator.

    Attributes:
        xy: (P, M_max, 2) waypoints, mm; rows past a path's end repeat its last waypoint.
        count: (P,) number of waypoints per path.
        seg_cos, seg_sin: (P, M_max) cos φ and sin φ of the segment ending at waypoint k
            (eq. 10); column 0 repeats column 1.
        length: (P,) path length, mm.
        polylines: the source polylines.
    """

    xy: F64
    count: I64
    seg_cos: F64
    seg_sin: F64
    length: F64
    polylines: tuple[Polyline, ...] = field(repr=False)

    @classmethod
    def from_polylines(cls, polylines: Sequence[Polyline]) -> PathBatch:
        if len(polylines) == 0:
            raise ValueError("need at least one polyline")
        for i, p in enumerate(polylines):
            if not isinstance(p, Polyline):
                raise TypeError(f"path {i} must be a Polyline, got {type(p).__name__}")
        m = max(p.n_waypoints for p in polylines)
        n = len(polylines)
        xy = np.empty((n, m, 2))
        count = np.empty(n, dtype=np.int64)
        for i, p in enumerate(polylines):
            k = p.n_waypoints
            xy[i, :k] = p.waypoints
            xy[i, k:] = p.waypoints[-1]
            count[i] = k
        length = np.array([p.length for p in polylines])
        return cls.from_arrays(xy, count, length, tuple(polylines))

    @classmethod
    def from_arrays(
        cls, xy: F64, count: I64, length: F64, polylines: tuple[Polyline, ...] = ()
    ) -> PathBatch:
        """The batch of padded waypoints ``xy`` (P, M, 2) mm, ``count`` (P,) and ``length``
        (P,) mm: the segment directions (eq. 10) computed here, for every path at once."""
        n, m = count.shape[0], xy.shape[1]
        d = np.diff(xy, axis=1)
        norm = fmath.hypot(d[..., 0], d[..., 1])
        norm[norm == 0] = 1.0  # padding: direction is never used there
        seg_cos = np.empty((n, m))
        seg_sin = np.empty((n, m))
        seg_cos[:, 1:] = d[..., 0] / norm
        seg_sin[:, 1:] = d[..., 1] / norm
        seg_cos[:, 0] = seg_cos[:, 1]
        seg_sin[:, 0] = seg_sin[:, 1]
        # Padding columns (past the last waypoint) keep the last segment's direction.
        past = np.arange(m)[None, :] >= count[:, None]
        rows = np.arange(n)
        seg_cos[past] = np.repeat(seg_cos[rows, count - 1], m - count)
        seg_sin[past] = np.repeat(seg_sin[rows, count - 1], m - count)
        return cls(xy, count, seg_cos, seg_sin, length, polylines)


# --------------------------------------------------------------------------- scenarios


def turn(turn_deg: float, *, leg: float = defaults.TURN_LEG) -> Polyline:
    """The paper's turn trajectory (Fig. 2, 6): a leg along +x, a turn of ``turn_deg`` degrees
    to the left, then a second leg of the same length (mm)."""
    if not math.isfinite(turn_deg) or not 0 <= turn_deg < 180:
        raise ValueError(f"turn angle must be in [0, 180) degrees, got {turn_deg}")
    if not math.isfinite(leg) or leg <= 0:
        raise ValueError(f"leg length must be > 0 mm, got {leg}")
    a = math.radians(turn_deg)
    wp = [(0.0, 0.0), (leg, 0.0), (leg + leg * math.cos(a), leg * math.sin(a))]
    return Polyline(np.array(wp), name=f"turn-{turn_deg:g}")


def complex_trajectory() -> Polyline:
    """A complex trajectory in the spirit of the paper's Fig. 7, mm.

    It holds, in order: a straight leg; a sharp left turn of 150°; a regular right turn of 90°;
    a circular-arc section (radius 300 mm, 180° left, sampled every 15°); a sharp right turn of
    135°; a regular left turn of 60°; and a final sharp left turn of 140°.
    """
    pts = [np.array([0.0, 0.0])]
    heading = 0.0

    def go(length: float) -> None:
        pts.append(pts[-1] + length * np.array([math.cos(heading), math.sin(heading)]))

    go(600.0)
    heading += math.radians(150)
    go(450.0)
    heading -= math.radians(90)
    go(400.0)
    # Circular arc: chords of a 300 mm radius circle, turning left by 15° at each vertex.
    radius, step = 300.0, math.radians(15)
    chord = 2 * radius * math.sin(step / 2)
    heading += step / 2
    for _ in range(12):
        go(chord)
        heading += step
    heading -= step / 2
    go(350.0)
    heading -= math.radians(135)
    go(450.0)
    heading += math.radians(60)
    go(400.0)
    heading += math.radians(140)
    go(500.0)
    return Polyline(np.array(pts), name="complex")


def paper_scenarios() -> list[Polyline]:
    """The paper's four trajectories of Table III: turns of π/4, π/2, 3π/4 and the complex one."""
    return [turn(t) for t in defaults.PAPER_TURNS_DEG] + [complex_trajectory()]


@dataclass(frozen=True, slots=True)
class RandomPolylineSpec:
    """Distribution of random polylines.

    Attributes:
        n_waypoints: inclusive range (min, max) of the number of waypoints, ≥ 3.
        segment_length: range (min, max) of segment lengths, mm, uniform.
        turn_deg: range (min, max) of the turn magnitude, degrees, uniform, in [0, 180).
            Each turn's sign (left/right) is random.
    """

    n_waypoints: tuple[int, int] = (3, 6)
    segment_length: tuple[float, float] = (200.0, 600.0)
    turn_deg: tuple[float, float] = (120.0, 170.0)

    def __post_init__(self) -> None:
        lo, hi = self.n_waypoints
        if not (2 <= lo <= hi):
            raise ValueError(f"n_waypoints must satisfy 2 <= min <= max, got {self.n_waypoints}")
        lo, hi = self.segment_length
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(
                f"segment_length must satisfy 0 < min <= max (mm), got {self.segment_length}"
            )
        lo, hi = self.turn_deg
        if not (0 <= lo <= hi < 180):
            raise ValueError(f"turn_deg must satisfy 0 <= min <= max < 180, got {self.turn_deg}")


#: Turns sharper than 2π/3, up to near U-turns.
SHARP = RandomPolylineSpec()
#: Any turn, from straight on to near U-turns.
ANY_TURN = RandomPolylineSpec(turn_deg=(0.0, 170.0))


def random_polylines(
    n: int, rng: np.random.Generator, spec: RandomPolylineSpec = SHARP
) -> list[Polyline]:
    """``n`` random polylines starting at the origin heading along +x, drawn from ``spec``.

    The same generator state gives the same polylines, bit for bit.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    out = []
    for i in range(n):
        m = int(rng.integers(spec.n_waypoints[0], spec.n_waypoints[1] + 1))
        lengths = rng.uniform(*spec.segment_length, size=m - 1)
        turns = np.radians(rng.uniform(*spec.turn_deg, size=m - 2))
        turns *= rng.choice(np.array([-1.0, 1.0]), size=m - 2)
        heading = np.concatenate([[0.0], np.cumsum(turns)])
        steps = lengths[:, None] * np.stack([fmath.cos(heading), fmath.sin(heading)], axis=1)
        wp = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        out.append(Polyline(wp, name=f"random-{i}"))
    return out


#: Units a waypoint file may be in (its header ``x_m,y_m`` or ``--units``), in mm per unit.
UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_COLUMN = re.compile(r"^([xy])(?:\s*[_\[(]\s*(mm|cm|m)\s*[\])]?)?$")


@dataclass(frozen=True, slots=True, eq=False)
class WaypointFile:
    """A waypoint file as read (:func:`read_waypoints`).

    Attributes:
        polyline: its waypoints, mm.
        unit: the unit of the file's numbers ("mm", "cm" or "m").
        unit_from: where the unit came from: "header", "given" (``--units``) or "default".
        ignored: the columns besides x and y that were read past (a heading, a name, ...).
    """

    polyline: Polyline
    unit: str
    unit_from: str
    ignored: tuple[str, ...]

    def notes(self) -> list[str]:
        """What the reader did that the user may not expect, one sentence each."""
        out = []
        if self.ignored:
            cols = ", ".join(repr(c) for c in self.ignored)
            out.append(f"{self.polyline.name}: ignored the column(s) {cols} (x and y are read)")
        if self.unit != "mm":
            out.append(f"{self.polyline.name}: read in {self.unit}, converted to mm")
        return out


def read_waypoints(path: str, units: str | None = None) -> WaypointFile:
    """Read a CSV file of waypoints, one per line, under a header that names the columns ``x``
    and ``y`` (case and spaces ignored), each optionally with its unit (``x_m,y_m``, ``x_mm``,
    ``x (cm)``); other columns (a heading ``theta``, a name) are read past and listed in
    :attr:`WaypointFile.ignored`. A byte-order mark (as Excel writes) is skipped.

    Args:
        path: the file.
        units: the unit of the numbers ("mm", "cm", "m") when the header does not say; None
            for mm. A header's unit and a different ``units`` are an error.

    Raises:
        ValueError: one line naming the file, the line and the problem.
    """
    import csv

    if units is not None and units not in UNITS:
        raise ValueError(f"units: expected one of {', '.join(UNITS)}, got {units!r}")
    with open(path, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path}: empty file; expected a header line 'x,y'") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not a text file (UTF-8); expected CSV 'x,y'") from None
        columns: dict[str, int] = {}
        header_units: set[str] = set()
        for i, name in enumerate(header):
            m = _COLUMN.match(name.strip().lower())
            if m is None:
                continue
            if m.group(1) in columns:
                raise ValueError(f"{path}: line 1: two {m.group(1)} columns: {','.join(header)!r}")
            columns[m.group(1)] = i
            header_units.add(m.group(2) or "")
        if set(columns) != {"x", "y"}:
            raise ValueError(
                f"{path}: line 1: expected a header naming the columns x and y (e.g. 'x,y' in mm, "
                f"or 'x_m,y_m'), got {','.join(header)!r}"
            )
        if len(header_units) > 1:
            raise ValueError(f"{path}: line 1: x and y in different units: {','.join(header)!r}")
        (said,) = header_units
        if said and units is not None and said != units:
            raise ValueError(f"{path}: the header says {said}, but the units given are {units}")
        unit = said or units or "mm"
        unit_from = "header" if said else ("given" if units is not None else "default")
        ignored = tuple(h.strip() for i, h in enumerate(header) if i not in columns.values())
        ix, iy = columns["x"], columns["y"]
        rows = []
        try:
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(header):
                    raise ValueError(
                        f"{path}: line {lineno}: expected {len(header)} fields like the header "
                        f"({','.join(header)}), got {len(row)}"
                    )
                try:
                    rows.append((float(row[ix]), float(row[iy])))
                except ValueError:
                    raise ValueError(
                        f"{path}: line {lineno}: x and y must be numbers, got {','.join(row)!r}"
                    ) from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not a text file (UTF-8); expected CSV 'x,y'") from None
    xy = np.array(rows, dtype=np.float64).reshape(-1, 2) * UNITS[unit]
    return WaypointFile(Polyline(xy, name=path), unit, unit_from, ignored)


def read_waypoints_csv(path: str, units: str | None = None) -> Polyline:
    """The waypoints (mm) of the CSV file ``path`` (:func:`read_waypoints`)."""
    return read_waypoints(path, units).polyline


def check_reachable(polyline: Polyline, tolerance: float) -> None:
    """ValueError (one line) if a run on ``polyline`` cannot mean anything: every waypoint lies
    within the waypoint tolerance d_T (mm, eq. 11) of the first, so the robot arrives at t = 0
    (a path shorter than d_T is one such; so is a file in metres read as mm)."""
    wp = polyline.waypoints
    far = float(np.max(fmath.hypot(wp[:, 0] - wp[0, 0], wp[:, 1] - wp[0, 1])))
    if far <= tolerance:
        raise ValueError(
            f"path {polyline.name!r}: every waypoint lies within the tolerance d_T = "
            f"{tolerance:g} mm of the start (farthest {far:.4g} mm; length {polyline.length:.4g} "
            "mm), so the robot arrives at once; lengths are in mm (a file in metres: header "
            "x_m,y_m or --units m)"
        )
