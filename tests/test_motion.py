"""Laws of the analytic motion: paths (lines, arcs, clothoids, corners) and speed profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.sim.motion import (
    PHASE_COLUMNS,
    PIECE_COLUMNS,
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
    profile_at,
)

lengths = st.floats(0.5, 40.0)
radii = st.floats(3.0, 200.0).flatmap(lambda r: st.sampled_from([r, -r]))
curv = st.floats(-0.3, 0.3)
segment = st.one_of(
    lengths.map(LineSegment),
    st.tuples(lengths, radii).map(lambda a: ArcSegment(length=a[0], radius=a[1])),
    st.tuples(lengths, curv, curv).map(
        lambda a: ClothoidSegment(length=a[0], curvature_start=a[1], curvature_end=a[2])
    ),
)
paths = st.builds(
    lambda x, y, h, segs: PathSpec(start=(x, y), heading=h, segments=segs),
    st.floats(-100, 100),
    st.floats(-100, 100),
    st.floats(-math.pi, math.pi),
    st.lists(segment, min_size=1, max_size=5),
)


def test_clothoid_matches_fresnel_integrals():
    special = pytest.importorskip("scipy.special")
    length, k1 = 6.6, 1.0 / 9.0
    p = Path(PathSpec(start=(0.0, 0.0), heading=0.0, segments=[ClothoidSegment(length, 0.0, k1)]))
    s = np.linspace(0.0, length, 23)
    x, y, h = p.pose_at(s)
    a = k1 / length  # heading = a s^2 / 2
    scale = math.sqrt(math.pi / a)
    fs, fc = special.fresnel(s / scale)
    np.testing.assert_allclose(x, scale * fc, atol=1e-12)
    np.testing.assert_allclose(y, scale * fs, atol=1e-12)
    np.testing.assert_allclose(h, 0.5 * a * s**2, atol=1e-14)


def test_arc_lies_on_its_circle():
    r = -12.5  # right turn
    p = Path(PathSpec(start=(3.0, -2.0), heading=0.7, segments=[ArcSegment(length=30.0, radius=r)]))
    s = np.linspace(0.0, 30.0, 50)
    x, y, h = p.pose_at(s)
    centre = np.array([3.0, -2.0]) + r * np.array([-math.sin(0.7), math.cos(0.7)])
    np.testing.assert_allclose(np.hypot(x - centre[0], y - centre[1]), abs(r), atol=1e-12)
    np.testing.assert_allclose(h, 0.7 + s / r, atol=1e-12)
    np.testing.assert_allclose(p.curvature_at(s[:-1]), 1.0 / r)


@settings(max_examples=60, deadline=None)
@given(paths)
def test_path_is_unit_speed_and_tangent(spec):
    p = Path(spec)
    s = np.linspace(-5.0, p.length + 5.0, 301)
    eps = 1e-5
    x0, y0, h = p.pose_at(s)
    x1, y1, _ = p.pose_at(s + eps)
    xm, ym, _ = p.pose_at(s - eps)
    dx, dy = (x1 - xm) / (2 * eps), (y1 - ym) / (2 * eps)
    # |dp/ds| = 1 and dp/ds points along the heading, everywhere (also across segment joints)
    np.testing.assert_allclose(np.hypot(dx, dy), 1.0, atol=1e-6)
    np.testing.assert_allclose(dx, np.cos(h), atol=1e-5)
    np.testing.assert_allclose(dy, np.sin(h), atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(paths)
def test_path_is_continuous_at_joints_and_curvature_is_heading_rate(spec):
    p = Path(spec)
    joints = np.cumsum([seg.length for seg in spec.segments])[:-1]
    if len(joints):
        a = np.array(p.pose_at(joints - 1e-9))
        b = np.array(p.pose_at(joints + 1e-9))
        np.testing.assert_allclose(a, b, atol=1e-7)
    s = np.linspace(0.01, p.length - 0.01, 97)
    eps = 1e-6
    _, _, h1 = p.pose_at(s + eps)
    _, _, h0 = p.pose_at(s - eps)
    inner = (
        np.all(np.abs(s[:, None] - joints[None, :]) > 2 * eps, axis=1)
        if len(joints)
        else np.ones_like(s, bool)
    )
    np.testing.assert_allclose(((h1 - h0) / (2 * eps))[inner], p.curvature_at(s)[inner], atol=1e-5)


def test_corner_turns_the_heading_on_the_spot():
    # legs of 10 and 5 m with a left corner of 0.5 rad between, then a right corner and an arc
    spec = PathSpec(
        (1.0, 2.0),
        0.3,
        [LineSegment(10.0), CornerSegment(0.5), LineSegment(5.0), CornerSegment(-1.2),
         ArcSegment(4.0, 6.0)],
    )  # fmt: skip
    p = Path(spec)
    assert p.length == 19.0
    starts = p.packed()[:, PIECE_COLUMNS.index("s0")]
    assert np.all(np.diff([*starts, p.length]) > 0.0)  # no zero-length piece
    cx, cy = 1.0 + 10.0 * math.cos(0.3), 2.0 + 10.0 * math.sin(0.3)
    x, y, h = p.pose_at(np.array([10.0 - 1e-12, 10.0, 12.5, 15.0]))
    np.testing.assert_allclose(x, [cx, cx, cx + 2.5 * math.cos(0.8), cx + 5 * math.cos(0.8)])
    np.testing.assert_allclose(y, [cy, cy, cy + 2.5 * math.sin(0.8), cy + 5 * math.sin(0.8)])
    np.testing.assert_allclose(h, [0.3, 0.8, 0.8, 0.8 - 1.2])  # the turned heading on it
    assert np.all(p.curvature_at(np.array([5.0, 10.0, 12.5, 14.999])) == 0.0)
    np.testing.assert_allclose(p.curvature_at(17.0), 1.0 / 6.0)
    ex, ey, eh = p.end_pose
    assert eh == pytest.approx(0.8 - 1.2 + 4.0 / 6.0)
    # a corner at the end turns the straight extension; corners alone have no length
    tail = Path(PathSpec((0.0, 0.0), 0.0, [LineSegment(2.0), CornerSegment(0.5)]))
    assert tail.end_pose == pytest.approx((2.0, 0.0, 0.5))
    np.testing.assert_allclose(np.ravel(tail.pose_at(3.0)), [2 + math.cos(0.5), math.sin(0.5), 0.5])
    bare = Path(PathSpec((1.0, 1.0), 0.0, [CornerSegment(0.5)]))
    assert bare.length == 0.0
    np.testing.assert_allclose(
        np.ravel(bare.pose_at(2.0)), [1 + 2 * math.cos(0.5), 1 + 2 * math.sin(0.5), 0.5]
    )
    assert bare.curvature_at(1.0) == 0.0


@settings(max_examples=40, deadline=None)
@given(paths, st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=4))
def test_a_path_with_corners_is_its_pieces_laid_end_to_end(spec, angles):
    # corners after the first segments: each segment then starts where the one before ended,
    # turned by the corner; the same as evaluating each segment as a path of its own
    segs = list(spec.segments)
    for j, a in enumerate(angles[: len(segs) - 1]):
        segs.insert(2 * j + 1, CornerSegment(a))
    p = Path(PathSpec(spec.start, spec.heading, segs))
    x, y, h = float(spec.start[0]), float(spec.start[1]), float(spec.heading)
    s0 = 0.0
    for seg in segs:
        if isinstance(seg, CornerSegment):
            h += seg.angle
            continue
        alone = Path(PathSpec((x, y), h, [seg]))
        u = np.linspace(0.0, seg.length, 8)[1:-1]  # inside: s0 is a sum, rounded
        np.testing.assert_allclose(
            np.array(p.pose_at(s0 + u)), np.array(alone.pose_at(u)), atol=1e-9
        )
        x, y, h = alone.end_pose
        s0 += seg.length
    assert p.length == pytest.approx(s0)
    np.testing.assert_allclose(p.end_pose, (x, y, h), atol=1e-9)


def test_path_extends_straight_beyond_both_ends():
    spec = PathSpec(start=(1.0, 1.0), heading=0.0, segments=[ArcSegment(length=10.0, radius=10.0)])
    p = Path(spec)
    ex, ey, eh = p.end_pose
    x, y, h = p.pose_at(np.array([p.length + 7.0, -3.0]))
    np.testing.assert_allclose(
        [x[0], y[0], h[0]], [ex + 7 * math.cos(eh), ey + 7 * math.sin(eh), eh]
    )
    np.testing.assert_allclose([x[1], y[1], h[1]], [-2.0, 1.0, 0.0])
    assert p.curvature_at(p.length + 1.0) == 0.0


def test_pose_keeps_the_shape_of_s():
    p = Path(
        PathSpec(start=(0.0, 0.0), heading=0.0, segments=[LineSegment(5.0), ArcSegment(5.0, 4.0)])
    )
    x, y, h = p.pose_at(np.zeros((3, 4)))
    assert x.shape == y.shape == h.shape == (3, 4)


phases = st.lists(
    st.tuples(
        st.sampled_from(["constant", "accelerate", "brake"]),
        st.floats(0.1, 3.0),
        st.floats(0.2, 9.0),
    ),
    max_size=5,
)


def _speed_spec(v0, ph):
    out = []
    for kind, dur, a in ph:
        acc = {"constant": 0.0, "accelerate": a, "brake": -a}[kind]
        out.append(Phase(kind=kind, duration=dur, acceleration=acc))
    return SpeedSpec(initial=v0, phases=out)


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 30.0), phases)
def test_distance_is_the_integral_of_speed_and_speed_never_negative(v0, ph):
    prof = SpeedProfile.from_spec(_speed_spec(v0, ph))
    t = np.linspace(0.0, prof.end_time + 2.0, 4001)
    v = prof.speed_at(t)
    assert np.all(v >= 0.0)
    d = prof.distance_at(t)
    trapz = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    np.testing.assert_allclose(d, trapz, atol=1e-3 * (1 + t[-1]))
    assert np.all(np.diff(d) >= -1e-12)  # never moves backwards


@settings(max_examples=80, deadline=None)
@given(st.floats(0.5, 30.0), phases)
def test_acceleration_is_the_speed_rate(v0, ph):
    prof = SpeedProfile.from_spec(_speed_spec(v0, ph))
    t = np.linspace(0.0, prof.end_time + 1.0, 777) + 1.234e-4
    eps = 1e-6
    rate = (prof.speed_at(t + eps) - prof.speed_at(t - eps)) / (2 * eps)
    a = prof.acceleration_at(t)
    # away from phase boundaries and stops the finite difference equals the nominal acceleration
    table = prof.phase_table()
    far = np.all(np.abs(t[:, None] - table["t_start"][None, :]) > 1e-5, axis=1)
    moving = prof.speed_at(t - eps) > 0
    ok = far & moving
    np.testing.assert_allclose(rate[ok], a[ok], atol=1e-5)


def test_braking_to_a_stop_closed_form():
    prof = SpeedProfile.from_spec(
        SpeedSpec(
            initial=20.0,
            phases=[
                Phase(kind="constant", duration=1.0),
                Phase(kind="brake", duration=10.0, acceleration=-8.0),
            ],
        )
    )
    # stops 2.5 s into the brake phase after 20 + 20^2/16 = 45 m, and stays there
    np.testing.assert_allclose(prof.distance_at([1.0, 3.5, 9.0, 50.0]), [20.0, 45.0, 45.0, 45.0])
    np.testing.assert_allclose(prof.speed_at([0.5, 2.0, 3.5, 50.0]), [20.0, 12.0, 0.0, 0.0])
    assert prof.acceleration_at(5.0) == 0.0 and prof.acceleration_at(2.0) == -8.0


@settings(max_examples=80, deadline=None)
@given(
    st.floats(0.0, 30.0),
    phases,
    st.lists(st.floats(-2.0, 20.0), min_size=1, max_size=30),
)
def test_the_compiled_twin_is_the_numpy_profile_bit_for_bit(v0, ph, times):
    # profile_at (what the compiled kernels and the scalar lookups run) against speed_at,
    # distance_at and acceleration_at, on random profiles and at random times, phase starts
    # and stops included
    prof = SpeedProfile.from_spec(_speed_spec(v0, ph))
    table = prof.packed()
    assert table.shape == (len(prof.phase_table()["t_start"]), len(PHASE_COLUMNS))
    t = np.array([*times, *prof.phase_table()["t_start"], prof.end_time + 1.0])
    flat = table.reshape(-1)
    got = np.array([profile_at(flat, 0, len(table), prof.initial, x) for x in t])
    assert np.array_equal(got[:, 0], prof.speed_at(t))
    assert np.array_equal(got[:, 1], prof.distance_at(t))
    assert np.array_equal(got[:, 2], prof.acceleration_at(t))
    # and at an offset inside a larger array, as the kernels read it
    padded = np.concatenate([np.full(7, np.nan), flat])
    assert profile_at(padded, 7, len(table), prof.initial, t[0]) == tuple(got[0])
    for x, row in zip(t, got, strict=True):
        assert prof.speed_distance(x) == (row[0], row[1])
        assert prof.acceleration_scalar(x) == row[2]


def test_vehicle_motion_velocity_and_yaw_rate_are_derivatives():
    spec = PathSpec(
        start=(-50.0, -1.75),
        heading=0.0,
        segments=[
            LineSegment(40.0),
            ClothoidSegment(6.6, 1 / 1500, 1 / 9),
            ArcSegment(7.6, 9.0),
            LineSegment(50.0),
        ],
    )
    m = VehicleMotion.from_specs(
        spec, SpeedSpec(initial=12.0, phases=[Phase(kind="brake", duration=3.0, acceleration=-2.5)])
    )
    t = np.linspace(0.0, 8.0, 161) + 1e-3
    eps = 1e-6
    xa, ya, ha = m.pose_at(t + eps)
    xb, yb, hb = m.pose_at(t - eps)
    vel = m.velocity_at(t)
    np.testing.assert_allclose(vel[:, 0], (xa - xb) / (2 * eps), atol=1e-5)
    np.testing.assert_allclose(vel[:, 1], (ya - yb) / (2 * eps), atol=1e-5)
    np.testing.assert_allclose(m.yaw_rate_at(t), (ha - hb) / (2 * eps), atol=1e-4)
    x, y, h, vx, vy, w = m.state_at(t)
    np.testing.assert_allclose(np.stack([vx, vy], -1), vel)
    np.testing.assert_allclose(w, m.yaw_rate_at(t))
