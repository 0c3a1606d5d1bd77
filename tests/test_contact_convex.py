"""The geometric rule for convex polygons (crashviz.model.contact.contact_convex, overlap_convex).

Independent checks: for two quadrilaterals the njit entry points equal the quadrilateral batch
kernel bit for bit; against a vehicle outline, convex n-gons (3..16 vertices) give shapely's
intersection area and centroid; swapping the arguments and moving the whole scene rigidly change
the result as the rule says; invalid polygons are rejected with the argument named.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

from crashviz.model.contact import (
    CASE_NAMES,
    contact_convex,
    geometric_contact,
    geometric_contact_batch,
    outlines_overlap,
    outlines_overlap_batch,
    overlap_convex,
)
from crashviz.model.vehicle import outline_world

# The njit function below is compiled on its first call in each process (cache=False): with
# pytest-xdist (--dist loadgroup) one worker runs this whole module, so it is compiled once.
pytestmark = pytest.mark.xdist_group("contact-convex")


@njit(cache=False)
def _pairs_convex(o1, o2, fout, iout, ov):
    """contact_convex / overlap_convex called from other njit code, one pair at a time."""
    for b in range(o1.shape[0]):
        contact_convex(o1[b], o2[b], fout[b], iout[b])
        ov[b] = overlap_convex(o1[b], o2[b])


def run_convex(o1: np.ndarray, o2: np.ndarray):
    n = o1.shape[0]
    fout = np.full((n, 4), np.nan)
    iout = np.full((n, 4), -1, dtype=np.int64)
    ov = np.zeros(n, dtype=np.bool_)
    _pairs_convex(np.ascontiguousarray(o1), np.ascontiguousarray(o2), fout, iout, ov)
    return fout, iout, ov


def bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes()


def rigid(points, theta: float, tx: float, ty: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    p = np.asarray(points, dtype=float)
    return np.stack([c * p[..., 0] - s * p[..., 1] + tx, s * p[..., 0] + c * p[..., 1] + ty], -1)


def regular(n: int, radius: float, theta: float, cx: float, cy: float) -> np.ndarray:
    a = theta + 2.0 * math.pi * np.arange(n) / n
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], -1)


def hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise, no collinear vertices) by shapely."""
    h = shapely.convex_hull(shapely.multipoints(points))
    return np.asarray(h.exterior.coords)[:-1]


def angle_diff(a: float, b: float) -> float:
    """Difference of two line directions modulo pi, in [0, pi/2]."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def car(x=0.0, y=0.0, heading=0.0) -> np.ndarray:
    return outline_world(4.5, 1.8, 3.4, x, y, heading)


def random_quads(rng: np.random.Generator, n: int):
    """Car-sized pairs, most overlapping, plus grid poses (collinear edges, exact touching)."""
    length = rng.uniform(3.0, 6.0, (n, 2))
    width = rng.uniform(1.4, 2.2, (n, 2))
    h = rng.uniform(-math.pi, math.pi, (n, 2))
    r = 4.0 * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(-math.pi, math.pi, n)
    x0 = rng.uniform(-1e3, 1e3, n)
    o1 = outline_world(length[:, 0], width[:, 0], 0.5 * length[:, 0], x0, 0.0, h[:, 0])
    o2 = outline_world(
        length[:, 1],
        width[:, 1],
        0.5 * length[:, 1],
        x0 + r * np.cos(phi),
        r * np.sin(phi),
        h[:, 1],
    )
    m = n // 2
    lg = rng.choice([2.0, 4.0], (m, 2))
    wg = rng.choice([1.0, 2.0], (m, 2))
    hg = rng.integers(-4, 4, (m, 2)) * (math.pi / 4)
    g1 = outline_world(lg[:, 0], wg[:, 0], 0.5 * lg[:, 0], 0.0, 0.0, hg[:, 0])
    g2 = outline_world(
        lg[:, 1],
        wg[:, 1],
        0.5 * lg[:, 1],
        rng.integers(-12, 13, m) * 0.25,
        rng.integers(-12, 13, m) * 0.25,
        hg[:, 1],
    )
    return np.concatenate([o1, g1]), np.concatenate([o2, g2])


# ---------------------------------------------------------------------------------------------
# (a) quadrilaterals: bit for bit the batch kernel
# ---------------------------------------------------------------------------------------------


def test_quads_from_njit_equal_the_batch_kernel_bit_for_bit():
    o1, o2 = random_quads(np.random.default_rng(11), 6000)
    cb = geometric_contact_batch(o1, o2)
    fout, iout, ov = run_convex(o1, o2)
    assert bits(fout[:, :2]) == bits(cb.poi)
    assert bits(fout[:, 2]) == bits(cb.contact_plane_angle)
    assert bits(fout[:, 3]) == bits(cb.overlap_area)
    assert np.array_equal(iout[:, 0], cb.contact.astype(np.int64))
    assert np.array_equal(iout[:, 1], cb.case.astype(np.int64))
    assert np.array_equal(iout[:, 2], cb.overlap_count)
    assert np.array_equal(iout[:, 3], cb.crossing_count)
    assert np.array_equal(ov, outlines_overlap_batch(o1, o2))
    # the sample covers the usual and the degenerate rules
    assert {"none", "crossings", "shared_edge", "contained"} <= {CASE_NAMES[c] for c in cb.case}


def test_quads_scalar_api_equals_the_batch_kernel_bit_for_bit():
    o1, o2 = random_quads(np.random.default_rng(12), 400)
    cb = geometric_contact_batch(o1, o2)
    ov = outlines_overlap_batch(o1, o2)
    for i in range(len(o1)):
        c = geometric_contact(o1[i], o2[i])
        e = cb.result(i)
        assert (c.contact, c.case) == (e.contact, e.case)
        assert bits(c.poi or (0.0, 0.0)) == bits(e.poi or (0.0, 0.0))
        assert bits(c.contact_plane_angle or 0.0) == bits(e.contact_plane_angle or 0.0)
        assert bits(c.overlap_area) == bits(e.overlap_area)
        assert bits(c.overlap) == bits(e.overlap) and bits(c.crossings) == bits(e.crossings)
        assert outlines_overlap(o1[i], o2[i]) == bool(ov[i])


# ---------------------------------------------------------------------------------------------
# (b) a vehicle outline against convex n-gons: shapely
# ---------------------------------------------------------------------------------------------


def random_ngon(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    cx, cy = rng.uniform(-3.5, 3.5), rng.uniform(-2.5, 2.5)
    if kind == "regular":
        p = regular(n, rng.uniform(0.5, 4.0), rng.uniform(-math.pi, math.pi), cx, cy)
        p[:, 0] = cx + rng.uniform(0.4, 2.5) * (p[:, 0] - cx)  # stretched: still convex
        return rigid(p - [cx, cy], rng.uniform(-math.pi, math.pi), cx, cy)
    while True:
        p = hull(rng.normal(size=(4 * n, 2)) * rng.uniform(0.5, 3.0, 2) + [cx, cy])
        if len(p) >= 3:
            return p


@pytest.mark.parametrize("kind", ["regular", "hull"])
def test_vehicle_against_ngons_matches_shapely(kind):
    rng = np.random.default_rng(5 if kind == "regular" else 6)
    tested = 0
    for trial in range(1200):
        n = 3 + trial % 14
        poly = random_ngon(rng, n, kind)
        a = car(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi))
        if trial % 2:
            a, poly = poly, a  # the polygon as the first argument as well
        sa, sb = shapely.Polygon(a), shapely.Polygon(poly)
        inter = sa.intersection(sb)
        c = geometric_contact(a, poly)
        dist = sa.boundary.distance(sb.boundary)
        if dist > 1e-6 or inter.area > 1e-6:  # away from touching
            assert c.contact == sa.intersects(sb) == outlines_overlap(a, poly)
        if inter.area > 1e-6:
            tested += 1
            assert c.case != "none"
            assert abs(c.overlap_area - inter.area) <= 1e-9 * inter.area
            scale = math.sqrt(inter.area)
            assert c.poi is not None
            assert math.hypot(c.poi[0] - inter.centroid.x, c.poi[1] - inter.centroid.y) <= (
                1e-9 * scale
            )
            # the overlap polygon is the intersection and has at most nA + nB vertices
            assert len(c.overlap) <= len(a) + len(poly)
            assert abs(shapely.Polygon(c.overlap).area - inter.area) <= 1e-9 * inter.area
            # crossing points lie on both boundaries
            for p in c.crossings:
                pt = shapely.Point(p)
                assert sa.boundary.distance(pt) <= 1e-9 and sb.boundary.distance(pt) <= 1e-9
            if c.case == "crossings" and len(c.crossings) == 2:
                q = c.crossings
                assert (
                    angle_diff(
                        c.contact_plane_angle, math.atan2(q[1, 1] - q[0, 1], q[1, 0] - q[0, 0])
                    )
                    <= 1e-9
                )
    assert tested > 500


def test_njit_convex_equals_scalar_api_for_ngons():
    rng = np.random.default_rng(8)
    for n in range(3, 17):
        poly = random_ngon(rng, n, "hull" if n % 2 else "regular")
        a = car(0.3, -0.2, 0.7)
        c = geometric_contact(a, poly)
        fout, iout, ov = run_convex(a[None], poly[None])
        assert bool(iout[0, 0]) == c.contact and CASE_NAMES[iout[0, 1]] == c.case
        if c.contact:
            assert bits(fout[0, :2]) == bits(c.poi) and fout[0, 2] == c.contact_plane_angle
            assert fout[0, 3] == c.overlap_area
            assert (iout[0, 2], iout[0, 3]) == (len(c.overlap), len(c.crossings))
        assert bool(ov[0]) == outlines_overlap(a, poly)


def test_library_building_against_a_car():
    """A 12-gon building (regular, radius 5 m) struck by a car's front corner."""
    building = regular(12, 5.0, 0.0, 0.0, 0.0)
    a = car(-5.0 - 3.4 + 0.3, 0.0, 0.0)  # front 0.3 m into the building's flat side at x = -5
    c = geometric_contact(a, building)
    inter = shapely.Polygon(a).intersection(shapely.Polygon(building))
    assert c.case == "crossings" and abs(c.overlap_area - inter.area) <= 1e-9 * inter.area
    assert abs(c.poi[0] - inter.centroid.x) <= 1e-9 and abs(c.poi[1] - inter.centroid.y) <= 1e-9
    assert outlines_overlap(a, building) and overlap_convex(a, building)
    apart = car(-5.0 - 3.4 - 0.3, 0.0, 0.0)
    assert not outlines_overlap(apart, building)
    assert geometric_contact(apart, building).case == "none"


# ---------------------------------------------------------------------------------------------
# (c) symmetry and (d) invariance under rigid motions
# ---------------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(3, 16),
    radius=st.floats(0.5, 4.0),
    spin=st.floats(-math.pi, math.pi),
    px=st.floats(-4.0, 4.0),
    py=st.floats(-3.0, 3.0),
    heading=st.floats(-math.pi, math.pi),
    motion=st.tuples(st.floats(-math.pi, math.pi), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
)
def test_swap_and_rigid_motion(n, radius, spin, px, py, heading, motion):
    a = car(0.0, 0.0, heading)
    poly = regular(n, radius, spin, px, py)
    c = geometric_contact(a, poly)
    assume(c.contact and c.overlap_area > 1e-6)
    scale = max(4.5, radius)
    # (c) swapping the arguments: same POI and plane (all rules but the last resort are symmetric)
    s = geometric_contact(poly, a)
    assert s.contact and abs(s.overlap_area - c.overlap_area) <= 1e-9 * c.overlap_area
    assert math.hypot(s.poi[0] - c.poi[0], s.poi[1] - c.poi[1]) <= 1e-9 * scale
    if c.case != "outline1_axis":
        assert s.case == c.case
        assert angle_diff(s.contact_plane_angle, c.contact_plane_angle) <= 1e-7
    # (d) a rigid motion of the scene moves the POI and turns the plane with it
    theta, tx, ty = motion
    m = geometric_contact(rigid(a, theta, tx, ty), rigid(poly, theta, tx, ty))
    assert m.contact and abs(m.overlap_area - c.overlap_area) <= 1e-9 * c.overlap_area
    moved = rigid(np.array(c.poi), theta, tx, ty)
    assert math.hypot(m.poi[0] - moved[0], m.poi[1] - moved[1]) <= 1e-9 * (scale + 1e3)
    if c.case not in ("outline1_axis", "centre_line", "overlap_axis"):
        assert m.case == c.case
    assert angle_diff(m.contact_plane_angle, c.contact_plane_angle + theta) <= 1e-6
    assert overlap_convex(rigid(a, theta, tx, ty), rigid(poly, theta, tx, ty))


def test_swap_on_a_square_obstacle_with_shared_edge_and_containment():
    a = car(0.0, 0.0, 0.0)  # x in [-1.1, 3.4], y in [-0.9, 0.9]
    # an octagon lying against the car's right side with zero area: shared edge
    octagon = regular(8, 1.0, math.pi / 8, 0.0, -0.9 - math.cos(math.pi / 8))
    for x, y in ((a, octagon), (octagon, a)):
        c = geometric_contact(x, y)
        assert c.contact and c.case == "shared_edge" and c.overlap_area == 0.0
        assert angle_diff(c.contact_plane_angle, 0.0) <= 1e-9
    # a small hexagon inside the car, nearer the front edge: contained, the front edge's plane
    hexagon = regular(6, 0.2, 0.3, 3.0, 0.1)
    for x, y in ((a, hexagon), (hexagon, a)):
        c = geometric_contact(x, y)
        assert c.case == "contained"
        assert angle_diff(c.contact_plane_angle, math.pi / 2) <= 1e-9
        assert abs(c.overlap_area - shapely.Polygon(hexagon).area) <= 1e-12


# ---------------------------------------------------------------------------------------------
# (e) validation
# ---------------------------------------------------------------------------------------------


def test_invalid_polygons_are_rejected_with_the_argument_named():
    a = car()
    star = regular(5, 1.0, 0.0, 0.0, 0.0)[[0, 2, 4, 1, 3]]  # a pentagram: every turn the same way
    dent = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 0.5], [0.0, 2.0]])
    for bad in (star, dent):
        with pytest.raises(ValueError, match=r"outline2\[0\]: outline must be a convex polygon"):
            geometric_contact(a, bad)
        with pytest.raises(ValueError, match=r"outline1\[0\]: outline must be a convex polygon"):
            outlines_overlap(bad, a)
    for few in (np.zeros((2, 2)), np.zeros((0, 2)), np.zeros((5, 3)), np.zeros(6)):
        with pytest.raises(ValueError, match=r"outline1: expected shape \(n, 2\) with n >= 3"):
            geometric_contact(few, a)
        with pytest.raises(ValueError, match=r"outline2: expected shape \(n, 2\) with n >= 3"):
            outlines_overlap(a, few)
    hexagon = regular(6, 1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"outline2\[0\]: outline has two coincident corners"):
        geometric_contact(a, hexagon[[0, 1, 1, 2, 3, 4, 5]])
    with pytest.raises(ValueError, match=r"outline1\[0\]: corner coordinates must be finite"):
        geometric_contact(np.where(hexagon == hexagon[2], np.inf, hexagon), a)
    # a triangle and a 16-gon, either orbit direction, are valid
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert geometric_contact(tri[::-1], regular(16, 0.5, 0.1, 0.2, 0.2)).contact
    # the quadrilateral batch API still takes quadrilaterals only
    with pytest.raises(ValueError, match=r"outline2: expected shape \(B, 4, 2\)"):
        geometric_contact_batch(a[None], hexagon[None])
