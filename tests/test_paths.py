"""wpsim.paths: validation, geometry (eq. 10 headings, turn angles), scenarios, the seeded
random generator and the CSV reader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wpsim import defaults
from wpsim.paths import (
    ANY_TURN,
    SHARP,
    PathBatch,
    Polyline,
    RandomPolylineSpec,
    check_reachable,
    complex_trajectory,
    paper_scenarios,
    random_polylines,
    read_waypoints,
    read_waypoints_csv,
    turn,
)

# --------------------------------------------------------------------------- bad input


def test_fewer_than_two_waypoints() -> None:
    with pytest.raises(ValueError, match=r"needs at least 2 waypoints, got 1"):
        Polyline(np.array([[0.0, 0.0]]))


def test_waypoints_must_be_m_by_2() -> None:
    with pytest.raises(ValueError, match=r"waypoints must have shape \(M, 2\), got \(3, 3\)"):
        Polyline(np.zeros((3, 3)))


def test_equal_consecutive_waypoints_are_named() -> None:
    wp = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(ValueError, match=r"waypoints 1 and 2 are equal \(1, 0\)"):
        Polyline(wp, name="p")


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (math.nan, r"waypoint 2 has a non-finite y coordinate \(nan\)"),
        (math.inf, r"waypoint 2 has a non-finite y coordinate \(inf\)"),
    ],
)
def test_non_finite_waypoint_is_named(bad: float, match: str) -> None:
    wp = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, bad]])
    with pytest.raises(ValueError, match=match):
        Polyline(wp)


def test_polyline_copies_and_freezes_its_waypoints() -> None:
    src = np.array([[0.0, 0.0], [1.0, 0.0]])
    p = Polyline(src)
    src[1, 0] = 5.0
    assert p.waypoints[1, 0] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        p.waypoints[0, 0] = 1.0


# --------------------------------------------------------------------------- geometry


def test_segment_headings_eq10_all_quadrants() -> None:
    wp = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [-1.0, 1.0], [0.0, 0.0]])
    p = Polyline(wp)
    expected = [math.pi / 4, 3 * math.pi / 4, -3 * math.pi / 4, -math.pi / 4]
    np.testing.assert_allclose(p.segment_headings, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p.segment_lengths, [math.sqrt(2)] * 4, rtol=1e-15)
    assert p.length == pytest.approx(4 * math.sqrt(2), rel=1e-15)


def test_turn_angles_signs_and_wrapping() -> None:
    p = Polyline(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.0]]))
    np.testing.assert_allclose(p.turn_angles, [math.pi / 2, -math.pi / 2], atol=1e-15)
    # across the ±π seam: from heading π − atan(0.001) to −3π/4 is a LEFT turn of
    # π/4 + atan(0.001), not −7π/4 + …
    seam = Polyline(np.array([[0.0, 0.0], [-1.0, 0.001], [-2.0, -0.999]]))
    assert seam.turn_angles[0] == pytest.approx(math.pi / 4 + math.atan(0.001), abs=1e-14)
    # a U-turn is +π (the range is (−π, π])
    uturn = Polyline(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]))
    np.testing.assert_array_equal(uturn.turn_angles, [math.pi, math.pi])


@pytest.mark.parametrize("deg", [0.0, 45.0, 90.0, 135.0, 170.0])
def test_turn_scenario(deg: float) -> None:
    p = turn(deg)
    assert p.n_waypoints == 3
    np.testing.assert_allclose(p.segment_lengths, [defaults.TURN_LEG] * 2, rtol=1e-15)
    assert p.turn_angles[0] == pytest.approx(math.radians(deg), abs=1e-15)
    assert p.segment_headings[0] == 0.0  # first leg along +x


@pytest.mark.parametrize(
    ("deg", "leg", "match"),
    [
        (180.0, 500.0, r"turn angle must be in \[0, 180\)"),
        (-1.0, 500.0, r"turn angle must be in \[0, 180\)"),
        (math.nan, 500.0, r"turn angle"),
        (90.0, 0.0, r"leg length must be > 0 mm"),
    ],
)
def test_turn_scenario_bad_input(deg: float, leg: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        turn(deg, leg=leg)


def test_paper_scenarios_turns() -> None:
    s = paper_scenarios()
    assert len(s) == 4
    for p, quarter in zip(s[:3], (1, 2, 3), strict=True):
        np.testing.assert_allclose(np.abs(p.turn_angles), [quarter * math.pi / 4], atol=1e-15)
    assert s[3].name == "complex"


def test_complex_trajectory_turns_match_its_docstring() -> None:
    p = complex_trajectory()
    expected = [150.0, -90.0, 7.5, *([15.0] * 11), 7.5, -135.0, 60.0, 140.0]
    np.testing.assert_allclose(np.degrees(p.turn_angles), expected, atol=1e-9)
    assert p.n_waypoints == len(expected) + 2
    # the arc's chords lie on a 300 mm circle: each chord is 2 R sin(7.5°)
    np.testing.assert_allclose(
        p.segment_lengths[3:15], 2 * 300.0 * math.sin(math.radians(7.5)), rtol=1e-12
    )
    sharp = np.abs(np.degrees(p.turn_angles)) > defaults.SHARP_TURN_DEG
    assert sharp.sum() == 3  # 150°, 135°, 140°


@given(
    angle=st.floats(-math.pi, math.pi),
    dx=st.floats(-1e3, 1e3),
    dy=st.floats(-1e3, 1e3),
    mirror=st.booleans(),
)
def test_transformed_is_a_rigid_motion(angle: float, dx: float, dy: float, mirror: bool) -> None:
    p = complex_trajectory()
    q = p.transformed(angle=angle, offset=(dx, dy), mirror=mirror)
    np.testing.assert_allclose(q.segment_lengths, p.segment_lengths, rtol=1e-12)
    sign = -1.0 if mirror else 1.0
    np.testing.assert_allclose(q.turn_angles, sign * p.turn_angles, atol=1e-12)
    # the first waypoint (the origin) goes to the offset; the first heading to ±0 + angle
    np.testing.assert_allclose(q.waypoints[0], [dx, dy], atol=1e-12)
    h = q.segment_headings[0] - angle
    assert math.remainder(h, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_path_batch_padding() -> None:
    a = Polyline(np.array([[0.0, 0.0], [0.0, 3.0]]))
    b = turn(90.0, leg=2.0)
    batch = PathBatch.from_polylines([a, b])
    assert batch.xy.shape == (2, 3, 2)
    np.testing.assert_array_equal(batch.count, [2, 3])
    np.testing.assert_array_equal(batch.xy[0, 2], [0.0, 3.0])  # padding repeats the last
    # seg_cos/sin[k] is the direction of segment k−1 → k (eq. 10); column 0 repeats column 1
    np.testing.assert_allclose(batch.seg_cos[0], [0.0, 0.0, 0.0], atol=1e-16)
    np.testing.assert_allclose(batch.seg_sin[0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(batch.seg_cos[1], [1.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(batch.seg_sin[1], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(batch.length, [3.0, 4.0])
    with pytest.raises(ValueError, match="need at least one polyline"):
        PathBatch.from_polylines([])
    with pytest.raises(TypeError, match="path 1 must be a Polyline"):
        PathBatch.from_polylines([a, "b"])  # type: ignore[list-item]


# --------------------------------------------------------------------------- random generator


@st.composite
def specs(draw: st.DrawFn) -> RandomPolylineSpec:
    lo = draw(st.integers(2, 8))
    hi = draw(st.integers(lo, 10))
    l_lo = draw(st.floats(1.0, 500.0))
    l_hi = draw(st.floats(l_lo, 1000.0))
    t_lo = draw(st.floats(0.0, 179.0))
    t_hi = draw(st.floats(t_lo, 179.9))
    return RandomPolylineSpec(
        n_waypoints=(lo, hi), segment_length=(l_lo, l_hi), turn_deg=(t_lo, t_hi)
    )


@given(spec=specs(), seed=st.integers(0, 2**32 - 1))
def test_random_polylines_respect_the_spec(spec: RandomPolylineSpec, seed: int) -> None:
    out = random_polylines(8, np.random.default_rng(seed), spec)
    assert len(out) == 8
    for p in out:
        assert spec.n_waypoints[0] <= p.n_waypoints <= spec.n_waypoints[1]
        lengths = p.segment_lengths
        lo, hi = spec.segment_length
        assert np.all(lengths >= lo * (1 - 1e-12))
        assert np.all(lengths <= hi * (1 + 1e-12))
        turns = np.degrees(np.abs(p.turn_angles))
        assert np.all(turns >= spec.turn_deg[0] - 1e-9)
        assert np.all(turns <= spec.turn_deg[1] + 1e-9)
        np.testing.assert_array_equal(p.waypoints[0], [0.0, 0.0])
        assert p.segment_headings[0] == 0.0


def test_random_polylines_turn_both_ways() -> None:
    turns = np.concatenate([p.turn_angles for p in random_polylines(50, np.random.default_rng(1))])
    assert (turns > 0).any()
    assert (turns < 0).any()
    assert np.all(np.abs(np.degrees(turns)) >= SHARP.turn_deg[0] - 1e-9)


@pytest.mark.parametrize("spec", [SHARP, ANY_TURN])
def test_random_polylines_same_seed_same_bytes(spec: RandomPolylineSpec) -> None:
    a = random_polylines(20, np.random.default_rng(1234), spec)
    b = random_polylines(20, np.random.default_rng(1234), spec)
    c = random_polylines(20, np.random.default_rng(1235), spec)
    assert [p.waypoints.tobytes() for p in a] == [p.waypoints.tobytes() for p in b]
    assert [p.waypoints.tobytes() for p in a] != [p.waypoints.tobytes() for p in c]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_waypoints": (1, 4)}, r"n_waypoints must satisfy 2 <= min <= max"),
        ({"n_waypoints": (5, 4)}, r"n_waypoints must satisfy"),
        ({"segment_length": (0.0, 4.0)}, r"segment_length must satisfy 0 < min <= max \(mm\)"),
        ({"segment_length": (5.0, math.inf)}, r"segment_length must satisfy"),
        ({"turn_deg": (10.0, 180.0)}, r"turn_deg must satisfy 0 <= min <= max < 180"),
        ({"turn_deg": (-1.0, 10.0)}, r"turn_deg must satisfy"),
    ],
)
def test_bad_random_spec(kwargs: dict[str, tuple[float, float]], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RandomPolylineSpec(**kwargs)  # type: ignore[arg-type]


def test_random_polylines_negative_count() -> None:
    with pytest.raises(ValueError, match=r"n must be >= 0, got -1"):
        random_polylines(-1, np.random.default_rng(0))


# --------------------------------------------------------------------------- CSV


def _write(tmp_path: Path, text: str, encoding: str = "utf-8") -> str:
    path = tmp_path / "wp.csv"
    path.write_text(text, encoding=encoding)
    return str(path)


def test_read_csv_bom_extra_columns_and_units(tmp_path: Path) -> None:
    # Excel's UTF-8 byte-order mark, a heading column and a name column: read past, and said
    read = read_waypoints(_write(tmp_path, "x,theta,y,name\n0,0,0,a\n100,1.57,0,b\n", "utf-8-sig"))
    np.testing.assert_array_equal(read.polyline.waypoints, [[0.0, 0.0], [100.0, 0.0]])
    assert read.ignored == ("theta", "name")
    assert any("'theta', 'name'" in n for n in read.notes())
    # a header's unit, or the caller's, scales to mm; the two must agree
    metres = read_waypoints(_write(tmp_path, "X_m, Y_m\n0,0\n0.25,0.5\n"))
    np.testing.assert_array_equal(metres.polyline.waypoints, [[0.0, 0.0], [250.0, 500.0]])
    assert (metres.unit, metres.unit_from) == ("m", "header")
    given = read_waypoints(_write(tmp_path, "x,y\n0,0\n0.25,0.5\n"), units="m")
    np.testing.assert_array_equal(given.polyline.waypoints, metres.polyline.waypoints)
    with pytest.raises(ValueError, match=r"the header says m, but the units given are mm"):
        read_waypoints(_write(tmp_path, "x_m,y_m\n0,0\n1,0\n"), units="mm")


def test_a_path_within_the_tolerance_is_refused(tmp_path: Path) -> None:
    tiny = read_waypoints_csv(_write(tmp_path, "x,y\n0,0\n0.5,0\n0.5,0.4\n"))  # metres as mm
    with pytest.raises(ValueError, match=r"every waypoint lies within the tolerance d_T = 10 mm"):
        check_reachable(tiny, 10.0)
    check_reachable(tiny, 0.5)  # a tolerance below its farthest waypoint (0.64 mm): a real run


def test_read_csv(tmp_path: Path) -> None:
    p = read_waypoints_csv(_write(tmp_path, "x,y\n0,0\n100.5,0\n\n100.5,-20\n"))
    np.testing.assert_array_equal(p.waypoints, [[0.0, 0.0], [100.5, 0.0], [100.5, -20.0]])
    # the header is case- and space-insensitive
    q = read_waypoints_csv(_write(tmp_path, " X , Y \n0,0\n1,1\n"))
    assert q.n_waypoints == 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"empty file; expected a header line 'x,y'"),
        ("a,b\n0,0\n1,1\n", r"line 1: expected a header naming the columns x and y .*'a,b'"),
        ("x,z\n0,0\n", r"line 1: expected a header naming the columns x and y"),
        ("x,x,y\n0,0,0\n", r"line 1: two x columns"),
        ("x_m,y_mm\n0,0\n", r"line 1: x and y in different units"),
        ("x,y\n0,0\n1,zz\n", r"line 3: x and y must be numbers, got '1,zz'"),
        ("x,y\n0,0\n1,2,3\n", r"line 3: expected 2 fields like the header \(x,y\), got 3"),
        ("x,y\n0\n", r"line 2: expected 2 fields like the header \(x,y\), got 1"),
        ("x,y\n0,0\n", r"needs at least 2 waypoints, got 1"),
        ("x,y\n", r"needs at least 2 waypoints, got 0"),
        ("x,y\n0,0\n1,0\n1,0\n", r"waypoints 1 and 2 are equal"),
        ("x,y\n0,0\nnan,0\n", r"waypoint 1 has a non-finite x coordinate"),
    ],
)
def test_read_csv_bad_input(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match) as info:
        read_waypoints_csv(path)
    assert "\n" not in str(info.value)
