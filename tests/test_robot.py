"""wpsim.robot: Table II preset, eq. 5 and eq. 7, the wheel convention, parameter validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wpsim.robot import PAPER, Robot


def test_paper_preset_is_table_ii() -> None:
    assert PAPER.wheel_track == 54.0  # w_T, mm
    assert PAPER.wheel_diameter == 40.0  # d_w, mm
    assert PAPER.v_ref == 40.0  # mm/s
    assert PAPER.omega_ref == 0.0
    assert (PAPER.v_min, PAPER.v_max) == (0.0, 80.0)
    assert PAPER.omega_max == 0.75
    # Not in the paper: just below what v_max and ω_max together ask of the outer wheel.
    outer = (2 * PAPER.v_max + PAPER.wheel_track * PAPER.omega_max) / PAPER.wheel_diameter
    assert PAPER.wheel_speed_max == 5.0 < outer


def test_wheel_radius_is_derived() -> None:
    assert PAPER.wheel_radius == 20.0
    assert dataclasses.replace(PAPER, wheel_diameter=60.0).wheel_radius == 30.0


@pytest.mark.parametrize(
    ("v", "omega", "right", "left"),
    [
        (40.0, 0.0, 2.0, 2.0),  # 2·40/40
        (0.0, 1.0, 1.35, -1.35),  # ±54·1/40: turning in place
        (80.0, 0.75, 5.0125, 2.9875),  # (160 ± 40.5)/40
        (-20.0, -0.5, -1.675, -0.325),  # (−40 ∓ 27)/40
    ],
)
def test_eq7_body_to_wheels_hand_values(v: float, omega: float, right: float, left: float) -> None:
    wr, wl = PAPER.body_to_wheels(np.array([v]), np.array([omega]))
    assert wr[0] == pytest.approx(right, rel=1e-15)
    assert wl[0] == pytest.approx(left, rel=1e-15)


@pytest.mark.parametrize(
    ("right", "left", "v", "omega"),
    [
        (3.0, 1.0, 40.0, 40.0 / 54.0),  # v = 40·4/4, ω = 40·2/(2·54)
        (2.0, 2.0, 40.0, 0.0),
        (1.0, -1.0, 0.0, 40.0 / 54.0),
    ],
)
def test_eq5_wheels_to_body_hand_values(right: float, left: float, v: float, omega: float) -> None:
    v_out, w_out = PAPER.wheels_to_body(np.array([right]), np.array([left]))
    assert v_out[0] == pytest.approx(v, rel=1e-15, abs=1e-15)
    assert w_out[0] == pytest.approx(omega, rel=1e-15, abs=1e-15)


def test_wheel_convention_positive_omega_means_right_wheel_faster() -> None:
    wr, wl = PAPER.body_to_wheels(np.array([10.0]), np.array([0.3]))
    assert wr[0] > wl[0]
    _, omega = PAPER.wheels_to_body(np.array([2.0]), np.array([1.0]))
    assert omega[0] > 0  # counter-clockwise when the right wheel is faster


@given(
    v=st.floats(-200, 200),
    omega=st.floats(-5, 5),
    track=st.floats(10, 500),
    diameter=st.floats(5, 200),
)
def test_eq7_then_eq5_round_trip(v: float, omega: float, track: float, diameter: float) -> None:
    robot = dataclasses.replace(PAPER, wheel_track=track, wheel_diameter=diameter)
    wr, wl = robot.body_to_wheels(np.array([v]), np.array([omega]))
    v2, w2 = robot.wheels_to_body(wr, wl)
    # A handful of roundings each way: relative to the magnitudes that were combined.
    assert v2[0] == pytest.approx(v, abs=1e-13 * (abs(v) + track * abs(omega)))
    assert w2[0] == pytest.approx(omega, abs=1e-13 * (abs(omega) + abs(v) / track))


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("wheel_track", 0.0, r"wheel_track must be > 0 mm"),
        ("wheel_diameter", -1.0, r"wheel_diameter must be > 0 mm"),
        ("omega_max", -0.1, r"omega_max must be >= 0 \(a limit\)"),
        ("wheel_speed_max", -1.0, r"wheel_speed_max must be >= 0 \(a limit\)"),
        ("v_max", -1.0, r"v_max must be >= 0"),
        ("v_ref", math.nan, r"v_ref must be a finite number"),
        ("omega_ref", math.inf, r"omega_ref must be a finite number"),
    ],
)
def test_bad_robot_parameters(field: str, value: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(PAPER, **{field: value})


def test_v_min_above_v_max_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"v_min \(90.0 mm/s\) must not exceed robot.v_max"):
        dataclasses.replace(PAPER, v_min=90.0)


def test_robot_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.v_ref = 1.0  # type: ignore[misc]
    assert isinstance(PAPER, Robot)


# --------------------------------------------------------------------------- presets, files


def test_turtlebot3_preset_is_robotis_burger() -> None:
    """The values ROBOTIS publishes (docs/robots.md cites each file and line)."""
    from wpsim.robot import PRESETS, REALISTIC_OVERRIDES, TURTLEBOT3_BURGER, top_speed

    assert PRESETS["turtlebot3"] is TURTLEBOT3_BURGER
    assert TURTLEBOT3_BURGER.wheel_track == 160.0  # separation: 0.160 m
    assert TURTLEBOT3_BURGER.wheel_radius == 33.0  # radius: 0.033 m
    assert (TURTLEBOT3_BURGER.v_max, TURTLEBOT3_BURGER.omega_max) == (220.0, 2.84)
    assert TURTLEBOT3_BURGER.wheel_speed_max == pytest.approx(61 * 2 * math.pi / 60)  # 61 rpm
    # the firmware's own top speed, the wheel at 61 rpm: 210.8 mm/s, below the teleop's 220
    assert top_speed(TURTLEBOT3_BURGER) == pytest.approx(33.0 * 2 * math.pi * 61 / 60)
    model = dict(REALISTIC_OVERRIDES["turtlebot3"])
    assert model["encoder_ticks"] == 4096  # 0.087890625 degrees per tick
    assert model["wheel_accel_max"] == pytest.approx(2500.0 / 33.0)  # 2.5 m/s^2 at the rim


def test_a_robot_from_a_name_a_file_a_table_or_overrides(tmp_path) -> None:
    from wpsim.robot import PARAMETERS, TURTLEBOT3_BURGER, parse_robot, table_of

    assert parse_robot("paper").robot == PAPER
    assert parse_robot("paper").is_paper
    assert parse_robot("paper,v-ref=60").robot == dataclasses.replace(PAPER, v_ref=60.0)
    file = tmp_path / "mine.toml"
    file.write_text(
        'preset = "turtlebot3"\nwheel-radius = 35\n[realistic]\nlatency = 0\n', encoding="utf-8"
    )
    mine = parse_robot(str(file))
    assert mine.robot == dataclasses.replace(TURTLEBOT3_BURGER, wheel_diameter=70.0)
    assert dict(mine.realistic)["latency"] == 0.0  # the file's
    assert dict(mine.realistic)["encoder_ticks"] == 4096  # the preset's
    assert not mine.is_paper
    again = parse_robot(table_of(mine))  # a table round-trips
    assert (again.robot, dict(again.realistic)) == (mine.robot, dict(mine.realistic))
    assert {p.key for p in PARAMETERS} <= set(table_of(mine))


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("tb3", r"unknown robot 'tb3'; choose a preset \(paper, turtlebot3\)"),
        ("nowhere.toml", r"robot file 'nowhere.toml' does not exist"),
        ("paper,v-ref", r"expected NAME\|FILE.toml\[,KEY=VALUE...\]"),
        ("paper,vref=3", r"unknown key 'vref'"),
        ("paper,v-ref=fast", r"v-ref: expected a number \(mm/s\)"),
        ("paper,v-ref=500", r"v-ref \(500 mm/s\) must lie within v-min ... v-max"),
        ("paper,v-ref=0", r"v-ref must be > 0 mm/s"),
        ("paper,omega-max=0", r"omega-max must be > 0 rad/s"),
        ("paper,wheel-track=-5", r"wheel-track must be > 0 mm"),
        ("paper,wheel-speed-max=1", r"below the 2 rad/s that v-ref 40 mm/s asks of each wheel"),
        ({"wheel-diameter": 40, "wheel-radius": 20}, r"not both"),
        ({"preset": "nao"}, r"preset: expected one of paper, turtlebot3"),
        ({"realistic": {"latency": -1}}, r"realistic: latency must be a finite number >= 0 s"),
        ({"realistic": {"lag": 1}}, r"unknown robot-model parameter 'lag'"),
        (3, r"expected a preset"),
    ],
)
def test_bad_robots_are_one_line_with_units(value: object, match: str) -> None:
    from wpsim.robot import parse_robot

    with pytest.raises(ValueError, match=match) as info:
        parse_robot(value)
    assert "\n" not in str(info.value)


def test_a_step_that_crosses_the_tolerance_circle_is_refused() -> None:
    from wpsim.robot import check_step

    check_step(PAPER, 0.25, 10.0)  # 80 mm/s x 0.25 s = 20 mm: just across 2 d_T
    with pytest.raises(ValueError, match=r"moves up to 20.8 mm .* more than the 20 mm"):
        check_step(PAPER, 0.26, 10.0)
    with pytest.raises(ValueError, match=r"control period 0.3 s is too long"):
        check_step(PAPER, 0.01, 10.0, period=0.3)  # the selector runs every control period


def test_sweep_files_hold_a_robot_table_that_reads_back(tmp_path) -> None:
    """A ``[robot]`` table in a sweep file: the log's configuration writes the robot as its
    table and the realistic model in ``realism``, and reads back as the same sweep."""
    import tomllib

    from wpsim.sweep import SweepConfig

    file = tmp_path / "tb.toml"
    file.write_text(
        'scenarios = ["turn-90"]\ncontrollers = ["new"]\nrobot-models = ["ideal", "realistic"]\n'
        '[robot]\npreset = "turtlebot3"\nwheel-track = 150\n[robot.realistic]\nlatency = 0\n',
        encoding="utf-8",
    )
    config = SweepConfig.from_toml(file)
    assert config.robot.wheel_track == 150.0
    assert dict(config.realism)["latency"] == 0.0
    assert dict(config.realism)["encoder_ticks"] == 4096
    again = SweepConfig.from_mapping(tomllib.loads(config.to_toml()), name=config.name)
    assert again == config
    plain = SweepConfig.from_mapping({"robot": "turtlebot3", "scenarios": ["turn-90"]})
    assert plain.to_options()["robot"] == "turtlebot3"  # a preset is written by its name
    assert plain.realism == ()  # the ideal model alone: no realistic overrides
