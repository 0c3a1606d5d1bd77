"""Ray sensor: closest hit per ray against shapely, closed forms, occlusion by closest-hit-only."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.core.units import deg, rad
from crashviz.model.vehicle import outline_world
from crashviz.sim.batch import detection_kernel
from crashviz.sim.sensor import SensorParams, cast_rays, mount_point_world, scan_vehicle


def _shapely_closest(origin, angle, polygons, max_range):
    """Independent reference: intersect each ray segment with every polygon boundary."""
    o = np.asarray(origin, dtype=float)
    end = o + max_range * np.array([math.cos(angle), math.sin(angle)])
    ray = shapely.LineString([o, end])
    best, best_p = math.inf, -1
    for p, poly in enumerate(polygons):
        inter = ray.intersection(shapely.Polygon(poly).exterior)
        if inter.is_empty:
            continue
        d = shapely.Point(o).distance(inter)  # distance to the nearest intersection point
        if d < best:
            best, best_p = d, p
    return best, best_p


rect = st.tuples(
    st.floats(-60, 60),
    st.floats(-60, 60),
    st.floats(0.5, 8),
    st.floats(0.5, 8),
    st.floats(-math.pi, math.pi),
)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(rect, min_size=1, max_size=4),
    st.floats(-math.pi, math.pi),
    st.integers(3, 40),
    st.floats(0.2, 2 * math.pi),
)
def test_closest_hit_matches_shapely(rects, boresight, n_rays, opening):
    polys = [outline_world(l, w, 0.5 * l, x, y, h) for x, y, l, w, h in rects]
    origin = np.zeros((1, 2))
    # the sensor must not sit inside a polygon for the reference to be unambiguous
    if any(shapely.Polygon(p).buffer(1e-6).contains(shapely.Point(0, 0)) for p in polys):
        return
    params = SensorParams(rays=n_rays, opening_deg=deg(opening), range=70.0)
    scan = cast_rays(origin, np.array([boresight]), polys, params)
    for i, a in enumerate(scan.angle[0]):
        d_ref, p_ref = _shapely_closest((0, 0), a, polys, 70.0)
        if math.isinf(d_ref):
            assert scan.hit[0, i] == -1 and math.isinf(scan.distance[0, i])
        else:
            assert abs(scan.distance[0, i] - d_ref) < 1e-7
            # equal distances (a ray through a shared corner) may name either polygon
            if scan.hit[0, i] != p_ref:
                d_other, _ = _shapely_closest((0, 0), a, [polys[scan.hit[0, i]]], 70.0)
                assert abs(d_other - d_ref) < 1e-7


def test_wall_distance_closed_form():
    # a wall x = 10 across the whole fan: ray at angle a hits at 10 / cos(a)
    wall = np.array([[10.0, -100.0], [11.0, -100.0], [11.0, 100.0], [10.0, 100.0]])
    params = SensorParams(rays=145, opening_deg=145.0, range=150.0)
    scan = cast_rays(np.zeros((1, 2)), np.zeros(1), [wall], params)
    a = scan.angle[0]
    expect = 10.0 / np.cos(a)
    within = expect <= 150.0
    np.testing.assert_allclose(scan.distance[0, within], expect[within], rtol=0, atol=1e-9)
    assert np.all(scan.hit[0, within] == 0)
    # beyond range (steep rays reach the wall only after 150 m) nothing is reported
    assert np.all(scan.hit[0, ~within] == -1)


def test_rays_cover_the_opening_in_equal_steps():
    p = SensorParams(rays=145, opening_deg=145.0)
    off = p.ray_offsets()
    assert off[0] == -rad(72.5) and abs(off[-1] - rad(72.5)) < 1e-12
    np.testing.assert_allclose(np.diff(off), rad(145.0) / 144, atol=1e-12)


def test_object_beyond_range_is_not_detected():
    car = outline_world(4.0, 1.8, 2.0, 160.0, 0.0, 0.0)
    scan = cast_rays(np.zeros((1, 2)), np.zeros(1), [car], SensorParams(range=150.0))
    assert not scan.detected(1)[0, 0]
    scan = cast_rays(np.zeros((1, 2)), np.zeros(1), [car], SensorParams(range=170.0))
    assert scan.detected(1)[0, 0]


def test_object_behind_building_hidden_until_it_emerges():
    # sensor at the origin looking +x; a building occupies x in [10, 20], y in [-10, 10];
    # a car drives along x = 30 from y = -30 upward. The building's shadow at x = 30 covers
    # |y| <= 30 * 10 / 10 = 30 m minus the car's half length.
    building = np.array([[10.0, -10.0], [20.0, -10.0], [20.0, 10.0], [10.0, 10.0]])
    ys = np.linspace(-20.0, 60.0, 161)
    n = ys.size
    car = outline_world(4.0, 1.8, 2.0, np.full(n, 30.0), ys, np.full(n, math.pi / 2))
    params = SensorParams(rays=361, opening_deg=145.0, range=150.0)
    scan = cast_rays(np.zeros((n, 2)), np.zeros(n), [car, building], params)
    det = scan.detected(2)[:, 0]
    # the shadow lies between the rays through the building corners (10, -10) and (10, 10),
    # slopes -1 and 1; the car's near side is x = 29.1, its front (upper) corner leaves first
    m = 0.02  # margin of about one ray spacing in slope
    top, bottom = (ys + 2.0) / 29.1, (ys - 2.0) / 29.1
    hidden = (top < 1.0 - m) & (bottom > -1.0 + m)
    emerged = top > 1.0 + m
    assert hidden.sum() > 50 and emerged.sum() > 50
    assert not det[hidden].any()  # fully in the shadow: never detected
    assert det[emerged].all()
    assert scan.detected(2)[:, 1].all()  # the building itself is always seen


def test_mount_point_default_is_front_centre():
    m = mount_point_world(1.0, 2.0, math.pi / 2, 1.5)
    np.testing.assert_allclose(m, [1.0, 3.5], atol=1e-12)
    m = mount_point_world([0.0], [0.0], [0.0], 1.5, mount=(0.5, 0.3))
    np.testing.assert_allclose(m, [[0.5, 0.3]], atol=1e-12)


def test_scan_is_frame_independent_and_deterministic():
    # a batch of frames equals the frames scanned one by one, bit for bit
    rng = np.random.default_rng(3)
    n = 20
    x, y, h = rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-3, 3, n)
    other = outline_world(4.5, 1.8, 2.2, x + 15, y + rng.uniform(-5, 5, n), h)
    occ = np.array([[8.0, 3.0], [12.0, 3.0], [12.0, 9.0]])
    batch = scan_vehicle(x, y, h, 2.0, [other, occ])
    for k in range(n):
        one = scan_vehicle(x[k : k + 1], y[k : k + 1], h[k : k + 1], 2.0, [other[k : k + 1], occ])
        assert np.array_equal(one.distance[0], batch.distance[k])
        assert np.array_equal(one.hit[0], batch.hit[k])
    again = scan_vehicle(x, y, h, 2.0, [other, occ])
    assert np.array_equal(again.distance, batch.distance)


# ---------------------------------------------------------------------------------------------
# non-convex occluders (an L- or U-shaped building): rays into the notch
# ---------------------------------------------------------------------------------------------

L_SHAPE = np.array([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], dtype=float)
U_SHAPE = np.array([[0, 0], [9, 0], [9, 8], [6, 8], [6, 3], [3, 3], [3, 8], [0, 8]], dtype=float)


def _grazes_a_vertex(origin, angle, polygons, max_range, tol=1e-6):
    """Whether the ray passes within ``tol`` of a polygon vertex ahead of its origin: a touch
    at a corner or a ray along an edge, where the kernel and shapely may each round either way."""
    d = np.array([math.cos(angle), math.sin(angle)])
    for poly in polygons:
        rel = np.asarray(poly, dtype=float) - origin
        along = rel @ d
        across = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])
        if np.any((along > -tol) & (along < max_range + tol) & (across < tol)):
            return True
    return False


def _placed(shape, theta, tx, ty):
    c, s = math.cos(theta), math.sin(theta)
    return np.stack(
        [c * shape[:, 0] - s * shape[:, 1] + tx, s * shape[:, 0] + c * shape[:, 1] + ty], -1
    )


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["L", "U"]),
    st.booleans(),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-4, 14), st.floats(-4, 14)),
    st.floats(-math.pi, math.pi),
    st.integers(3, 60),
    st.floats(0.2, 2 * math.pi),
)
def test_non_convex_occluder_closest_hit_matches_shapely(shape, flip, theta, at, boresight, n, op):
    """Origins anywhere outside an L or U (in the notch too), any fan: shapely's nearest point of
    the ray on the polygon's boundary; a car beside it as a second polygon."""
    base = (L_SHAPE if shape == "L" else U_SHAPE)[:: -1 if flip else 1]
    occ = _placed(base, theta, 0.0, 0.0)
    origin = _placed(np.array([at], dtype=float), theta, 0.0, 0.0)[0]
    polys = [
        outline_world(4.5, 1.8, 3.4, *_placed(np.array([[6.5, 6.5]]), theta, 0, 0)[0], 0.3),
        occ,
    ]
    if any(shapely.Polygon(p).buffer(1e-6).contains(shapely.Point(origin)) for p in polys):
        return
    params = SensorParams(rays=n, opening_deg=deg(op), range=40.0)
    scan = cast_rays(origin[None], np.array([boresight]), polys, params)
    for i, a in enumerate(scan.angle[0]):
        if _grazes_a_vertex(origin, a, polys, 40.0):
            continue  # touching a corner or running along an edge: rounding decides either way
        d_ref, p_ref = _shapely_closest(origin, a, polys, 40.0)
        if math.isinf(d_ref):
            assert scan.hit[0, i] == -1
        else:
            assert abs(scan.distance[0, i] - d_ref) < 1e-7
            if scan.hit[0, i] != p_ref:
                d_other, _ = _shapely_closest(origin, a, [polys[scan.hit[0, i]]], 40.0)
                assert abs(d_other - d_ref) < 1e-7


def test_rays_into_the_notch_of_an_l():
    """From inside the notch, rays towards the inner corner hit the near walls (not the far
    outer walls a convex shortcut would report), at the closed-form distances."""
    origin = np.array([[7.0, 7.0]])
    params = SensorParams(rays=3, opening_deg=90.0, range=50.0)  # rays at -180, -135, -90 deg
    scan = cast_rays(origin, np.array([math.radians(-135.0)]), [L_SHAPE], params)
    # ray at -180 deg hits the wall x = 4 at 3 m; at -135 deg the corner (4, 4); at -90 deg y = 4
    assert np.allclose(scan.distance[0], [3.0, 3.0 * math.sqrt(2.0), 3.0], atol=1e-12)
    assert (scan.hit[0] == 0).all()
    # looking out of the notch (+45 deg) nothing is hit
    out = cast_rays(origin, np.array([math.radians(45.0)]), [L_SHAPE], params)
    assert (out.hit[0] == -1).all()


def test_batched_detection_with_non_convex_occluders_equals_the_full_scan():
    """crashviz.sim.batch's detection kernel (the other vehicle seen first by >= 1 ray) against the
    full scan, with an L and a U as occluders and origins and targets around and inside their
    notches."""

    rng = np.random.default_rng(3)
    occ = [L_SHAPE, U_SHAPE + [20.0, 0.0]]
    n = 400
    origin = rng.uniform([-5.0, -5.0], [32.0, 15.0], (n, 2))
    heading = rng.uniform(-math.pi, math.pi, n)
    tx, ty = rng.uniform([-5.0, -5.0], [32.0, 15.0], (n, 2)).T
    other = outline_world(4.5, 1.8, 3.4, tx, ty, rng.uniform(-math.pi, math.pi, n))
    inside = [
        any(shapely.Polygon(p).buffer(1e-6).contains(shapely.Point(o)) for p in [*occ, other[k]])
        for k, o in enumerate(origin)
    ]
    keep = ~np.array(inside)
    origin, heading, other = origin[keep], heading[keep], np.ascontiguousarray(other[keep])
    params = SensorParams(rays=61, opening_deg=145.0, range=40.0)
    full = cast_rays(origin, heading, [other, *occ], params).detected(1)[:, 0]
    offsets = params.ray_offsets()
    step = (offsets[-1] - offsets[0]) / (len(offsets) - 1)
    table = np.ascontiguousarray(np.concatenate(occ))
    det = detection_kernel(
        np.ascontiguousarray(origin[None]),
        np.zeros(1, dtype=np.int64),
        np.ascontiguousarray((heading + offsets[0])[None]),
        np.array([step]),
        np.array([len(offsets)], dtype=np.int64),
        np.array([40.0]),
        other,
        table,
        np.array([0, len(L_SHAPE)], dtype=np.int64),
        np.array([len(L_SHAPE), len(U_SHAPE)], dtype=np.int64),
    )[0]
    assert np.array_equal(det, full)
    assert 0.2 < full.mean() < 0.8  # both seen and hidden targets in the sample
