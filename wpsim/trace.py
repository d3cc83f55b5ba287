"""The trace schema: every per-step column of a simulation, declared once (issue 24).

The kernel writes the *kernel* columns into the rows of its trace buffer (:data:`KERNEL_ROWS`,
the ``T_*`` rows of :mod:`wpsim.kernel.stages`); :func:`derive` turns a block of those rows into
the columns a trace sink gets (:data:`wpsim.sim.TRACE_FIELDS`, and under a robot model other
than ideal :data:`wpsim.sim.REALISM_TRACE_FIELDS`); :mod:`wpsim.logs.schemas` says which of them
a log stores and which its reader recomputes (``stored``). Every number derived here comes from
libm (:mod:`wpsim.kernel.fmath`), so it has the same bits on every CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpsim.errors import heading_error
from wpsim.kernel import stages as st
from wpsim.paths import wrap_angle


@dataclass(frozen=True, slots=True)
class Column:
    """One trace column.

    Attributes:
        name: its name in a trace, a log and the reader's table.
        unit: unit and meaning.
        realistic: only under a robot model other than ideal.
        stored: an ideal model's log stores it (else the reader recomputes it from the stored
            ones, bit for bit as the simulator computed it).
        integer: int64 (the others are float64).
    """

    name: str
    unit: str
    realistic: bool = False
    stored: bool = False
    integer: bool = False


#: Every trace column, in the order a trace holds them (the realistic model's last).
COLUMNS: tuple[Column, ...] = (
    Column("t", "s"),
    Column("x", "mm", stored=True),
    Column("y", "mm", stored=True),
    Column("heading", "rad, wrapped to [-pi, pi)", stored=True),
    Column("v_cmd", "mm/s, controller output before limits", stored=True),
    Column("omega_cmd", "rad/s, controller output before limits", stored=True),
    Column("v", "mm/s, applied after soft limits and wheel limit"),
    Column("omega", "rad/s, applied after soft limits and wheel limit"),
    Column("wheel_right", "rad/s, the paper's omega_1 (eq. 7), after the wheel limit"),
    Column("wheel_left", "rad/s, the paper's omega_2 (eq. 7), after the wheel limit"),
    Column("x_e", "mm, eq. 3"),
    Column("y_e", "mm, eq. 3"),
    Column("theta_e", "rad, eq. 3/4"),
    Column("cross_track", "mm, eq. 9"),
    Column("waypoint", "active waypoint index k", stored=True, integer=True),
    Column(
        "wheel_right_delivered",
        "rad/s, right wheel speed the motor delivered (after lag and limits)",
        realistic=True,
    ),
    Column(
        "wheel_left_delivered",
        "rad/s, left wheel speed the motor delivered (after lag and limits)",
        realistic=True,
    ),
    Column("est_x", "mm, the estimated pose the controller sees (odometry, EKF)", realistic=True),
    Column("est_y", "mm, the estimated pose the controller sees", realistic=True),
    Column("est_heading", "rad, wrapped to [-pi, pi), the estimated heading", realistic=True),
)
BY_NAME = {c.name: c for c in COLUMNS}

#: The kernel's trace rows by the name the engine hands on (raw headings, not yet wrapped).
KERNEL_ROWS: dict[str, int] = {
    "x": st.T_X,
    "y": st.T_Y,
    "heading_raw": st.T_TH,
    "v_cmd": st.T_V_CMD,
    "omega_cmd": st.T_W_CMD,
    "v": st.T_V,
    "omega": st.T_W,
    "wheel_right": st.T_WR,
    "wheel_left": st.T_WL,
    "x_e": st.T_XE,
    "y_e": st.T_YE,
    "cross_track": st.T_CROSS,
}
#: The kernel's extra trace rows under a robot model other than ideal.
KERNEL_ROWS_REALISTIC: dict[str, int] = {
    "wheel_right_delivered": st.T_WRD,
    "wheel_left_delivered": st.T_WLD,
    "est_x": st.T_XH,
    "est_y": st.T_YH,
    "est_heading_raw": st.T_THH,
}


def fields(realistic: bool = False) -> dict[str, str]:
    """The float columns a trace sink gets (all but ``waypoint``), with their units."""
    return {c.name: c.unit for c in COLUMNS if not c.integer and (realistic or not c.realistic)}


#: The kernel rows each derived column is computed from (the others are kernel rows).
_DERIVED_FROM: dict[str, tuple[str, ...]] = {
    "t": (),
    "heading": ("heading_raw",),
    "theta_e": ("x_e", "y_e"),
    "est_heading": ("est_heading_raw",),
}


def kernel_rows(wanted: frozenset[str] | None) -> frozenset[str] | None:
    """The kernel rows (:data:`KERNEL_ROWS` names) that :func:`derive` needs for the trace
    columns ``wanted`` (None: every column, every row)."""
    if wanted is None:
        return None
    out: set[str] = set()
    for name in wanted:
        out.update(_DERIVED_FROM.get(name, (name,)))
    out.discard("waypoint")
    return frozenset(out)


def derive(
    step: np.ndarray,
    raw: dict[str, np.ndarray],
    dt: float,
    wanted: frozenset[str] | None = None,
) -> dict[str, np.ndarray]:
    """The trace columns of a block of kernel rows ``raw`` (by :data:`KERNEL_ROWS` names) at
    steps ``step``: t = i·dt, the wrapped headings and θ_e added, in :data:`COLUMNS`' order;
    only the columns ``wanted`` when given (and ``waypoint``)."""
    out: dict[str, np.ndarray] = {}
    for c in COLUMNS:
        if wanted is not None and c.name not in wanted and c.name != "waypoint":
            continue
        if c.name == "t":
            out["t"] = step * dt
        elif c.name == "heading":
            out["heading"] = wrap_angle(raw["heading_raw"])
        elif c.name == "theta_e":
            out["theta_e"] = heading_error(raw["x_e"], raw["y_e"])  # eq. 3, 4
        elif c.name == "est_heading":
            if "est_heading_raw" in raw:
                out["est_heading"] = wrap_angle(raw["est_heading_raw"])
        elif c.name in raw:
            out[c.name] = raw[c.name]
        elif c.name == "waypoint":
            out["waypoint"] = raw["waypoint"]
    return out
