"""Trajectory polylines to crashviz motion (crashviz.io.openscenario.paths), against geometry and
known ground truths: straight legs with corners, timed legs and stops, a 100 Hz crash trajectory
rounded to 1 cm, crashviz's own exports, and degenerate input."""

from __future__ import annotations

import math
import warnings

import msgspec
import numpy as np
import pytest

from crashviz.case.schema import _path_problems, _speed_problems, library_dir
from crashviz.case.tools import load_case
from crashviz.io.openscenario import case_times
from crashviz.io.openscenario.paths import MAX_CURVATURE, SAMPLED_TOLERANCE, polyline_motion
from crashviz.sim.motion import (
    ArcSegment,
    ClothoidSegment,
    CornerSegment,
    LineSegment,
    Path,
    PathSpec,
    Phase,
    SpeedProfile,
    SpeedSpec,
    VehicleMotion,
)

# the reported polyline: 5 vertices, legs of 49 m in all, corners of 45, 90 and 45 deg (left)
LEGS = np.array([10.0, 12.0, 15.0, 12.0])
DIRECTIONS = np.radians([0.0, 45.0, 135.0, 180.0])
VX = np.concatenate([[0.0], np.cumsum(LEGS * np.cos(DIRECTIONS))]) + 100.0
VY = np.concatenate([[0.0], np.cumsum(LEGS * np.sin(DIRECTIONS))]) - 20.0
S_VERTEX = np.concatenate([[0.0], np.cumsum(LEGS)])


def _motion(r) -> VehicleMotion:
    """The result's dicts decoded and validated the way crashviz.case.schema does it."""
    path = msgspec.convert(r.path, PathSpec)
    problems: list = []
    assert _path_problems(path, "path", problems), problems
    speed = None
    if r.speed is not None:
        speed = msgspec.convert(r.speed, SpeedSpec)
        assert _speed_problems(speed, "speed", problems), problems
    profile = SpeedProfile.from_spec(speed) if speed is not None else SpeedProfile(1.0, [])
    return VehicleMotion(Path(path), profile)


def test_a_polyline_is_straight_legs_with_corners():
    r = polyline_motion(VX, VY, None, None)
    assert r.kind == "legs" and r.speed is None
    m = _motion(r)
    assert abs(m.path.length - 49.0) < 1e-9  # not 239 m of loops
    x, y, h = m.path.pose_at(S_VERTEX)
    np.testing.assert_allclose(x, VX, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, VY, rtol=0, atol=1e-9)
    # on every leg the heading is the leg's direction and the path is straight
    for k in range(4):
        u = S_VERTEX[k] + LEGS[k] * np.linspace(0.01, 0.99, 9)
        _, _, hk = m.path.pose_at(u)
        np.testing.assert_allclose(hk, DIRECTIONS[k], rtol=0, atol=1e-12)
        assert np.all(m.path.curvature_at(u) == 0.0)
    corners = [s.angle for s in m.path.spec.segments if isinstance(s, CornerSegment)]
    np.testing.assert_allclose(corners, np.radians([45.0, 90.0, 45.0]), rtol=0, atol=1e-12)
    assert "5 vertices" in r.notes[0] and "3 corners (+45, +90, +45 deg" in r.notes[0]


def test_file_headings_that_are_not_the_legs_directions_are_noted_not_used():
    # a tool that writes the bisector of the corners as the vertex heading
    h = np.radians([0.0, 22.5, 90.0, 157.5, 180.0])
    r = polyline_motion(VX, VY, h, None)
    assert r.path == polyline_motion(VX, VY, None, None).path
    assert any("differ from the legs' directions by up to 45 deg" in n for n in r.notes)
    exact = polyline_motion(VX, VY, np.radians([0.0, 45.0, 135.0, 180.0, 180.0]), None)
    assert not any("differ" in n for n in exact.notes)  # incoming or outgoing leg: agrees


def test_the_timed_polyline_at_8_m_s_is_exactly_8_m_s_and_on_time():
    t = S_VERTEX / 8.0
    r = polyline_motion(VX, VY, None, t)
    assert r.speed is not None and r.speed["initial"] == 8.0  # not 56 m/s
    assert all(p["acceleration"] == 0.0 for p in r.speed["phases"])
    m = _motion(r)
    tt = np.linspace(0.0, t[-1], 301)
    assert np.all(m.speed_at(tt) == 8.0)
    x, y, _ = m.pose_at(t)
    np.testing.assert_allclose(x, VX, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, VY, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_timed_legs_pass_every_vertex_at_its_time(seed):
    """Any timing: on time at every vertex, speed continuous (the profile's own law) and >= 0,
    and within a quarter of each leg of linear-in-time interpolation (the stated bound)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    step = rng.uniform(0.5, 30.0, n - 1)
    turn = np.cumsum(rng.uniform(-2.5, 2.5, n - 1))
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(turn))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(turn))])
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 4.0, n - 1))])
    r = polyline_motion(x, y, None, t, mode="legs")
    m = _motion(r)
    px, py, _ = m.pose_at(t)
    np.testing.assert_allclose(px, x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(py, y, rtol=0, atol=1e-8)
    tt = np.linspace(0.0, t[-1], 4001)
    assert np.all(m.speed_at(tt) >= 0.0)
    s = m.distance_at(tt)
    s_lin = np.interp(tt, t, np.concatenate([[0.0], np.cumsum(step)]))
    leg = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, n - 2)
    assert np.all(np.abs(s - s_lin) <= 0.25 * step[leg] + 1e-9)


def test_a_repeated_vertex_is_a_stop():
    # stop at the start, at vertex 2 (three times: several repeats in a row), and at the end
    x = np.array([VX[0], VX[0], VX[1], VX[2], VX[2], VX[2], VX[3], VX[4], VX[4]])
    y = np.array([VY[0], VY[0], VY[1], VY[2], VY[2], VY[2], VY[3], VY[4], VY[4]])
    t = np.array([0.0, 1.0, 2.5, 4.0, 5.0, 6.5, 8.0, 9.5, 11.0])
    for mode in ("legs", "auto", "clothoid"):
        r = polyline_motion(x, y, None, t, mode=mode)
        m = _motion(r)
        if mode != "clothoid":
            assert abs(m.path.length - 49.0) < 1e-9
        for a, b in ((0.0, 1.0), (4.0, 6.5), (9.5, 11.0)):
            tt = np.linspace(a, b, 21)
            assert np.all(m.speed_at(tt) == 0.0), (mode, a, b)
            d = m.distance_at(tt)
            assert np.ptp(d) == 0.0, (mode, a, b)
        px, py, _ = m.pose_at(t)
        np.testing.assert_allclose(px, x, rtol=0, atol=1e-8)
        np.testing.assert_allclose(py, y, rtol=0, atol=1e-8)
        assert np.all(m.speed_at(np.linspace(0.0, 11.0, 2001)) >= 0.0)
    assert any("3 stops at repeated vertices" in n for n in polyline_motion(x, y, None, t).notes)


def _crash_truth(stop: bool) -> VehicleMotion:
    """A crash re-simulation's vehicle: straight, a clothoid into an arc, braking at 6 m/s^2
    from 1.37 s (between any knots); either still moving at 3.2 m/s at the end of the data
    (5 s) or, from a lower speed, at a standstill from 3.55 s on."""
    path = PathSpec(
        (-40.0, 12.0),
        -0.4,
        [LineSegment(30.0), ClothoidSegment(25.0, 0.0, 0.04), ArcSegment(60.0, 25.0)],
    )
    v0 = 13.1 if stop else 25.0
    speed = SpeedSpec(v0, [Phase("constant", 1.37), Phase("brake", 3.63, -6.0)])
    return VehicleMotion.from_specs(path, speed)


@pytest.mark.parametrize("stop", [False, True])
def test_a_100_hz_crash_trajectory_rounded_to_1_cm_is_smoothed_within_the_tolerance(stop):
    truth = _crash_truth(stop)
    t = np.arange(501) / 100.0
    x, y, h = truth.pose_at(t)
    xr, yr, hr = np.round(x, 2), np.round(y, 2), np.round(h, 3)
    r = polyline_motion(xr, yr, hr, t)
    assert r.kind == "sampled", r.notes
    m = _motion(r)
    # positions: within the tolerance of the samples and, tighter, of the truth
    fx, fy, fh = m.pose_at(t)
    assert np.max(np.hypot(fx - xr, fy - yr)) <= SAMPLED_TOLERANCE
    assert np.max(np.hypot(fx - x, fy - y)) <= 0.01
    assert np.max(np.abs(fh - h)) <= math.radians(0.5)
    # speed: a continuous piecewise-linear speed misses the jump of acceleration at the onset
    # of braking (and at the standstill) by about jump x span / 8 = 6 x 0.125 / 8 = 0.09 m/s
    tt = np.linspace(0.0, 5.0, 5001)
    assert np.max(np.abs(m.speed_at(tt) - truth.speed_at(tt))) <= 0.15
    assert np.all(m.speed_at(tt) >= 0.0)
    # curvature: no spurious curvature, never beyond the truth's by more than 0.01 1/m
    s = np.linspace(0.0, m.path.length, 4001)
    k_truth = float(np.max(np.abs(truth.path.curvature_at(np.linspace(0.0, 115.0, 4001)))))
    k_fit = np.abs(m.path.curvature_at(s))
    assert np.max(k_fit) <= k_truth + 0.01 and np.max(k_fit) <= MAX_CURVATURE
    on_the_line = m.distance_at(tt) < truth.distance_at(tt)[truth.distance_at(tt) < 25.0][-1]
    assert np.max(np.abs(m.path.curvature_at(m.distance_at(tt)[on_the_line]))) <= 0.01
    # the data's end is kept: where and when the last sample is, the path ends (a crash)
    end = np.array(m.path.end_pose[:2])
    assert np.hypot(*(end - [xr[-1], yr[-1]])) <= SAMPLED_TOLERANCE
    assert np.hypot(fx[-1] - xr[-1], fy[-1] - yr[-1]) <= SAMPLED_TOLERANCE
    assert m.path.length - float(m.distance_at(5.0)) <= 1.001e-3
    assert "sampled path: 501 samples at 100 Hz smoothed within 2 cm" in r.notes[0]


def test_auto_reads_the_file_by_what_it_is():
    # sparse vertices: legs
    assert polyline_motion(VX, VY, None, S_VERTEX / 8.0).kind == "legs"
    # the written_by_crashviz flag: clothoids through the vertex poses
    assert polyline_motion(VX, VY, None, None, written_by_crashviz=True).kind == "clothoid"
    # dense samples of a vehicle following legs with a right angle, linear in time: no smooth
    # path goes round the corner within 2 cm at |curvature| <= 2 1/m, so legs, with the reason
    t = np.arange(401) / 100.0
    s = 10.0 * t
    x, y = np.minimum(s, 20.0), np.maximum(s - 20.0, 0.0)
    r = polyline_motion(x, y, None, t)
    assert r.kind == "legs"
    assert [seg["kind"] for seg in r.path["segments"]] == ["line", "corner", "line"]
    assert r.speed == {"initial": 10.0, "phases": [r.speed["phases"][0]]}
    assert r.speed["phases"][0]["acceleration"] == 0.0
    assert "not smoothed as sampled data: the smoothed path misses a sample" in r.notes[-1]


def test_crashviz_s_own_export_comes_back_exactly():
    case = load_case(library_dir() / "05_tap_slide_manual.toml")  # lines, arcs, clothoids
    for i in range(2):
        t = case_times(case, i)
        truth = case.motion(i)
        x, y, h = truth.pose_at(t)
        r = polyline_motion(x, y, h, t, written_by_crashviz=True)
        assert r.kind == "clothoid"
        m = _motion(r)
        tt = np.linspace(0.0, t[-1], 1001)[:-1]
        np.testing.assert_allclose(np.stack(m.state_at(tt)), np.stack(truth.state_at(tt)),
                                   rtol=0, atol=1e-8)  # fmt: skip


def test_clothoid_mode_takes_a_corner_given_as_two_vertices_at_one_time():
    spec = PathSpec(
        (0.0, 0.0), 0.2, [LineSegment(20.0), CornerSegment(0.7), ArcSegment(15.0, 30.0)]
    )
    truth = VehicleMotion.from_specs(spec, SpeedSpec(10.0))
    t = np.linspace(0.0, 3.5, 36)
    x, y, h = truth.pose_at(t)
    k = 20  # t = 2 s, on the corner: the vertex twice, with the headings before and after
    x, y, t = np.insert(x, k, x[k]), np.insert(y, k, y[k]), np.insert(t, k, t[k])
    h = np.insert(h, k, 0.2)
    r = polyline_motion(x, y, h, t, mode="clothoid")
    assert [seg["kind"] for seg in r.path["segments"]] == ["line", "corner", "arc"]
    m = _motion(r)
    tt = np.linspace(0.0, 3.49, 200)
    np.testing.assert_allclose(np.stack(m.state_at(tt)), np.stack(truth.state_at(tt)),
                               rtol=0, atol=1e-8)  # fmt: skip


BAD = [
    (([0.0, 0.0], [1.0, 1.0], None, None), "does not move: all 2 vertices at (0, 1)"),
    (([3.0] * 5, [1.0] * 5, None, [0, 1, 2, 3, 4]), "does not move: all 5 vertices"),
    (([0.0, 1.0, 2.0], [0.0] * 3, None, [0.0, 2.0, 1.0]), "vertex times must not decrease"),
    (([0.0, 1.0], [0.0, 0.0], None, [0.0, 0.0]), "1 m apart at the same time 0 s"),
    (([0.0, math.nan], [0.0, 1.0], None, None), "vertex 2 of 2: x is not a finite number"),
    (([0.0, 1.0], [0.0, math.inf], None, None), "vertex 2 of 2: y is not a finite number"),
    (([0.0, 1.0], [0.0, 1.0], [0.0, math.nan], None), "heading is not a finite number"),
    (([0.0, 1.0], [0.0, 1.0], None, [math.nan, 1.0]), "time is not a finite number"),
    (([1.0], [1.0], None, None), "at least two vertices, got 1"),
    (([0.0, 1.0, 2.0], [0.0, 1.0], None, None), "2 vertex y values for 3 vertices"),
    (([0.0, 1.0], [0.0, 1.0], None, [2.0, 3.0]), "start at 2 s; crashviz's motion starts at t = 0"),
    (([0.0, 5.0, 1.0], [0.0, 0.0, 0.0], None, None), "turns straight back at vertex 2"),
]


@pytest.mark.parametrize("mode", ["auto", "legs", "sampled", "clothoid"])
@pytest.mark.parametrize(("args", "message"), BAD)
def test_degenerate_input_is_a_one_line_value_error(mode, args, message):
    if "turns straight back" in message and mode in ("clothoid", "sampled"):
        pytest.skip("a clothoid or a smooth curve can turn round (straight legs cannot)")
    x, y, h, t = args
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warnings either
        with pytest.raises(ValueError) as err:
            polyline_motion(x, y, h, t, mode=mode)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_bad_arguments_are_value_errors():
    with pytest.raises(ValueError, match="unknown polyline mode 'spline'"):
        polyline_motion(VX, VY, None, None, mode="spline")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tolerance must be a positive number"):
        polyline_motion(VX, VY, None, None, tolerance=0.0)
