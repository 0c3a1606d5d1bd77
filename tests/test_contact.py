"""The geometric rule (crashviz.model.contact) against shapely, closed forms, symmetry and invariance.

Every degenerate configuration listed in the module docstring has a test here, also after an
arbitrary rigid motion of the scene (so the tolerances, not exact zeros, carry the decisions).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from crashviz.model.contact import (
    CASE_NAMES,
    PENETRATION_TIME,
    REL_TOL,
    advance_pose,
    first_contact_time,
    geometric_contact,
    geometric_contact_batch,
    outlines_overlap,
    outlines_overlap_batch,
)
from crashviz.model.vehicle import outline_world

TOL = 1e-9  # the acceptance tolerance [m]


def rect(x0, x1, y0, y1) -> np.ndarray:
    """Axis-aligned rectangle in outline_world corner order (FR, FL, RL, RR for heading 0)."""
    return np.array([[x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=float)


def angle_diff(a: float, b: float) -> float:
    """Difference of two line directions modulo pi, in [0, pi/2]."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def rigid(points: np.ndarray, theta: float, tx: float, ty: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    p = np.asarray(points, dtype=float)
    return np.stack([c * p[..., 0] - s * p[..., 1] + tx, s * p[..., 0] + c * p[..., 1] + ty], -1)


def random_pairs(rng: np.random.Generator, n: int, spread: float = 5.0):
    """n pairs of car-sized outlines, the second placed near the first (most of them overlap)."""
    length = rng.uniform(3.0, 6.0, (n, 2))
    width = rng.uniform(1.4, 2.2, (n, 2))
    front = rng.uniform(0.35, 0.65, (n, 2)) * length
    x1 = rng.uniform(-50, 50, n)
    y1 = rng.uniform(-50, 50, n)
    r = spread * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(-math.pi, math.pi, n)
    heading = rng.uniform(-math.pi, math.pi, (n, 2))
    o1 = outline_world(length[:, 0], width[:, 0], front[:, 0], x1, y1, heading[:, 0])
    o2 = outline_world(
        length[:, 1],
        width[:, 1],
        front[:, 1],
        x1 + r * np.cos(phi),
        y1 + r * np.sin(phi),
        heading[:, 1],
    )
    return o1, o2


def principal_angle(points: np.ndarray) -> float:
    """Orthogonal-regression line direction through points, via SVD (independent of the kernel)."""
    p = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(p)
    a = math.atan2(vt[0, 1], vt[0, 0])
    return a


# ---------------------------------------------------------------- shapely cross-checks


def test_overlap_area_and_centroid_agree_with_shapely_on_random_poses():
    rng = np.random.default_rng(20261214)
    o1, o2 = random_pairs(rng, 3000)
    cb = geometric_contact_batch(o1, o2)
    p1 = shapely.polygons(o1)
    p2 = shapely.polygons(o2)
    inter = shapely.intersection(p1, p2)
    area = shapely.area(inter)
    assert np.abs(cb.overlap_area - area).max() <= TOL
    solid = area > 1e-6  # the centroid of a vanishing sliver is ill-conditioned in any code
    assert solid.sum() > 1500
    cent = shapely.get_coordinates(shapely.centroid(inter[solid]))
    assert np.abs(cb.poi[solid] - cent).max() <= TOL
    # the reported overlap polygon is the intersection itself
    for i in np.flatnonzero(solid)[:300]:
        poly = shapely.Polygon(cb.overlap[i, : cb.overlap_count[i]])
        assert abs(shapely.area(shapely.symmetric_difference(poly, inter[i]))) <= TOL


def test_contact_flag_agrees_with_shapely_away_from_touching():
    rng = np.random.default_rng(7)
    o1, o2 = random_pairs(rng, 3000, spread=8.0)
    cb = geometric_contact_batch(o1, o2)
    p1, p2 = shapely.polygons(o1), shapely.polygons(o2)
    dist = shapely.distance(p1, p2)
    area = shapely.area(shapely.intersection(p1, p2))
    clear = (dist > 1e-7) | (area > 1e-7)
    assert (~cb.contact[clear]).sum() > 300 and cb.contact[clear].sum() > 300
    np.testing.assert_array_equal(cb.contact[clear], area[clear] > 0)
    np.testing.assert_array_equal(outlines_overlap_batch(o1, o2)[clear], area[clear] > 0)


def test_crossings_and_plane_agree_with_shapely_boundary_intersection():
    rng = np.random.default_rng(11)
    o1, o2 = random_pairs(rng, 2000)
    cb = geometric_contact_batch(o1, o2)
    b1 = shapely.get_exterior_ring(shapely.polygons(o1))
    b2 = shapely.get_exterior_ring(shapely.polygons(o2))
    pts = shapely.intersection(b1, b2)
    checked = 0
    for i in np.flatnonzero(cb.overlap_area > 1e-6):
        ref = shapely.get_coordinates(pts[i])
        ours = cb.crossings[i, : cb.crossing_count[i]]
        assert len(ours) == len(ref)
        if len(ref) == 0:
            continue
        # same point sets (order free)
        d = np.linalg.norm(ours[:, None, :] - ref[None, :, :], axis=-1)
        assert d.min(axis=1).max() <= TOL
        if CASE_NAMES[cb.case[i]] == "crossings":
            spread = np.ptp(ref, axis=0).max()
            # the direction through points a distance s apart carries ~1e-15 * L / s of rounding
            assert angle_diff(cb.contact_plane_angle[i], principal_angle(ref)) <= 1e-12 / spread
            checked += 1
    assert checked > 1000


def test_corner_penetrating_a_side_gives_that_side_and_the_triangle_centroid():
    # Paper Fig. 3: one corner of vehicle 1 inside vehicle 2's flank. The overlap is a triangle
    # with its base on the flank, so the plane is the flank and the POI sits at depth/3.
    rng = np.random.default_rng(3)
    side = rect(-3.0, 3.0, -2.0, 0.0)  # struck flank is y = 0
    for _ in range(200):
        beta = rng.uniform(math.radians(10), math.radians(80))
        depth = rng.uniform(0.01, 0.3)
        x0 = rng.uniform(-1.0, 1.0)
        # a 4 m x 1.8 m rectangle rotated so that its lowest corner is at (x0, -depth)
        local = rect(0.0, 4.0, 0.0, 1.8)
        o = rigid(local, beta, 0.0, 0.0)
        low = o[np.argmin(o[:, 1])]
        o = o - low + [x0, -depth]
        theta = rng.uniform(-math.pi, math.pi)
        t = rng.uniform(-100, 100, 2)
        c = geometric_contact(rigid(o, theta, *t), rigid(side, theta, *t))
        assert c.case == "crossings"
        assert angle_diff(c.contact_plane_angle, theta) <= 1e-10
        poi_back = rigid(np.array(c.poi) - t, -theta, 0.0, 0.0)
        assert abs(poi_back[1] + depth / 3.0) <= TOL


# ---------------------------------------------------------------- laws (hypothesis)

# Poses mix free floats with values on a grid (lengths and positions in quarter metres, headings
# in multiples of 45 deg), so collinear edges, coincident corners and touching outlines come up.
grid = st.integers(-20, 20).map(lambda k: 0.25 * k)
pose = st.tuples(
    st.one_of(st.floats(3.0, 6.0), st.sampled_from([3.0, 4.0, 4.5, 5.0])),  # length
    st.one_of(st.floats(1.4, 2.2), st.sampled_from([1.5, 1.75, 2.0])),  # width
    st.one_of(st.floats(0.35, 0.65), st.just(0.5)),  # cog_to_front / length
    st.one_of(st.floats(-5.0, 5.0), grid),  # x
    st.one_of(st.floats(-5.0, 5.0), grid),  # y
    st.one_of(
        st.floats(-math.pi, math.pi), st.integers(-3, 4).map(lambda k: k * math.pi / 4)
    ),  # heading
)


def outline_of(p) -> np.ndarray:
    length, width, f, x, y, h = p
    return outline_world(length, width, f * length, x, y, h)


@settings(max_examples=200, deadline=None)
@given(pose, pose)
# identical outlines, one turned by 1 nrad: corners within the tolerance of the other outline must
# not enlarge the overlap (found by hypothesis when the clip itself used the tolerance)
@example(p1=(3.0, 2.0, 0.5, 0.0, 0.0, 0.0), p2=(3.0, 2.0, 0.5, 0.0, 0.0, 1e-09))
def test_overlap_agrees_with_shapely_on_generated_poses(p1, p2):
    a, b = outline_of(p1), outline_of(p2)
    c = geometric_contact(a, b)
    inter = shapely.Polygon(a).intersection(shapely.Polygon(b))
    assert abs(c.overlap_area - inter.area) <= TOL
    if inter.area > 1e-6:
        assert c.contact
        np.testing.assert_allclose(c.poi, (inter.centroid.x, inter.centroid.y), rtol=0, atol=TOL)
    if shapely.Polygon(a).distance(shapely.Polygon(b)) > 1e-7:
        assert not c.contact and c.poi is None


@settings(max_examples=150, deadline=None)
@given(
    pose,
    pose,
    st.floats(-math.pi, math.pi),
    st.floats(-1000.0, 1000.0),
    st.floats(-1000.0, 1000.0),
)
def test_poi_and_plane_move_with_the_scene(p1, p2, theta, tx, ty):
    a, b = outline_of(p1), outline_of(p2)
    c0 = geometric_contact(a, b)
    c1 = geometric_contact(rigid(a, theta, tx, ty), rigid(b, theta, tx, ty))
    assert c0.contact == c1.contact
    if not c0.contact:
        assert c1.poi is None and c1.contact_plane_angle is None
        return
    assert abs(c0.overlap_area - c1.overlap_area) <= TOL
    assume(c0.overlap_area > 1e-6)
    np.testing.assert_allclose(rigid(np.array(c0.poi), theta, tx, ty), c1.poi, rtol=0, atol=TOL)
    assert c0.case == c1.case
    assert angle_diff(c0.contact_plane_angle + theta, c1.contact_plane_angle) <= 1e-7


@settings(max_examples=150, deadline=None)
@given(pose, pose)
def test_swapping_the_outlines_changes_nothing(p1, p2):
    a, b = outline_of(p1), outline_of(p2)
    c12 = geometric_contact(a, b)
    c21 = geometric_contact(b, a)
    assert c12.contact == c21.contact
    assert abs(c12.overlap_area - c21.overlap_area) <= TOL
    if not c12.contact:
        return
    np.testing.assert_allclose(c12.poi, c21.poi, rtol=0, atol=TOL)
    assume(c12.overlap_area > 1e-6)
    assert c12.case == c21.case
    if c12.case != "outline1_axis":  # the documented last resort is vehicle 1's axis
        assert angle_diff(c12.contact_plane_angle, c21.contact_plane_angle) <= 1e-7


@settings(max_examples=100, deadline=None)
@given(pose, pose)
def test_outputs_are_finite_and_in_range(p1, p2):
    cb = geometric_contact_batch(outline_of(p1), outline_of(p2))
    for arr in (cb.poi, cb.contact_plane_angle, cb.overlap_area, cb.overlap, cb.crossings):
        assert np.isfinite(arr).all()
    a = cb.contact_plane_angle[0]
    assert -math.pi / 2 < a <= math.pi / 2
    assert cb.overlap_area[0] >= 0.0
    assert cb.contact[0] == outlines_overlap(outline_of(p1), outline_of(p2)) or (
        geometric_contact(outline_of(p1), outline_of(p2)).overlap_area == 0.0
    )


def test_batch_equals_scalar():
    rng = np.random.default_rng(5)
    o1, o2 = random_pairs(rng, 300, spread=7.0)
    cb = geometric_contact_batch(o1, o2)
    assert 50 < cb.contact.sum() < 300
    for i in range(300):
        c = geometric_contact(o1[i], o2[i])
        r = cb.result(i)
        assert c.contact == r.contact and c.case == r.case == cb.case_names[i]
        assert c.poi == r.poi and c.contact_plane_angle == r.contact_plane_angle
        assert c.overlap_area == r.overlap_area
        np.testing.assert_array_equal(c.overlap, r.overlap)
        np.testing.assert_array_equal(c.crossings, r.crossings)
    np.testing.assert_array_equal(
        outlines_overlap_batch(o1, o2),
        [outlines_overlap(a, b) for a, b in zip(o1, o2, strict=True)],
    )


def test_batch_of_one_broadcasts_against_a_batch():
    rng = np.random.default_rng(9)
    o1, o2 = random_pairs(rng, 20)
    cb = geometric_contact_batch(o1[0], o2)
    ref = geometric_contact_batch(np.repeat(o1[:1], 20, axis=0), o2)
    np.testing.assert_array_equal(cb.poi, ref.poi)


# ---------------------------------------------------------------- degenerate cases

# Each configuration is also checked after these rigid motions: the decisions must survive the
# rounding that an arbitrary rotation and a far-away origin introduce.
MOTIONS = [(0.0, 0.0, 0.0), (0.7, 123.4, -56.7), (-2.3, -1e3, 2e3), (math.pi / 2, 0.5, 0.25)]


def check(a, b, *, case, poi, angle, area, motion):
    theta, tx, ty = motion
    c = geometric_contact(rigid(a, theta, tx, ty), rigid(b, theta, tx, ty))
    assert c.contact
    assert c.case == case
    assert abs(c.overlap_area - area) <= TOL
    np.testing.assert_allclose(c.poi, rigid(np.array(poi, float), theta, tx, ty), rtol=0, atol=TOL)
    assert angle_diff(c.contact_plane_angle, angle + theta) <= 1e-9
    assert -math.pi / 2 < c.contact_plane_angle <= math.pi / 2
    # symmetric under swapping (the rule used here is never the vehicle-1 last resort)
    s = geometric_contact(rigid(b, theta, tx, ty), rigid(a, theta, tx, ty))
    assert s.case == case
    np.testing.assert_allclose(s.poi, c.poi, rtol=0, atol=TOL)
    assert angle_diff(s.contact_plane_angle, c.contact_plane_angle) <= 1e-9
    return c


A = rect(0.0, 4.0, 0.0, 2.0)


@pytest.mark.parametrize("motion", MOTIONS)
def test_no_overlap_is_a_clear_no_contact(motion):
    b = rect(4.5, 8.0, 0.0, 2.0)
    a2, b2 = rigid(A, *motion), rigid(b, *motion)
    c = geometric_contact(a2, b2)
    assert not c.contact and c.case == "none"
    assert c.poi is None and c.contact_plane_angle is None and c.overlap_area == 0.0
    assert c.overlap.shape == (0, 2) and c.crossings.shape == (0, 2)
    assert c.to_dict() == {
        "contact": False,
        "poi": None,
        "contact_plane_angle": None,
        "overlap_area": 0.0,
        "case": "none",
    }
    assert not outlines_overlap(a2, b2)
    cb = geometric_contact_batch(np.stack([a2, a2]), np.stack([b2, a2]))
    assert cb.contact.tolist() == [False, True]
    for arr in (cb.poi, cb.contact_plane_angle, cb.overlap_area, cb.overlap, cb.crossings):
        assert np.isfinite(arr).all()
    assert cb.poi[0].tolist() == [0.0, 0.0] and cb.contact_plane_angle[0] == 0.0


@pytest.mark.parametrize("motion", MOTIONS)
def test_one_outline_inside_the_other_uses_the_nearest_side_of_the_outer(motion):
    inner = rect(1.0, 2.0, 0.3, 1.0)  # nearest side of A is the bottom, y = 0
    check(A, inner, case="contained", poi=(1.5, 0.65), angle=0.0, area=0.7, motion=motion)
    inner = rect(3.2, 3.6, 0.5, 1.5)  # nearest side of A is the front, x = 4
    check(A, inner, case="contained", poi=(3.4, 1.0), angle=math.pi / 2, area=0.4, motion=motion)


@pytest.mark.parametrize("motion", MOTIONS)
def test_contained_with_two_sides_equally_near_falls_through_instead_of_picking_one(motion):
    # Inner centre (5, 1) is 1 m from both the front (x = 6) and the bottom (y = 0) of the outer:
    # picking either side would depend on the orientation of the scene (hypothesis found this).
    outer = rect(0.0, 6.0, 0.0, 2.2)
    inner = rect(3.0, 5.0, 0.4, 1.6)  # centre (4, 1): bottom 1 m, top 1.2 m, front 2 m: no tie
    check(outer, inner, case="contained", poi=(4.0, 1.0), angle=0.0, area=2.4, motion=motion)
    inner = rect(4.4, 5.6, 0.2, 1.8)  # 1.2 x 1.6, centre (5, 1): front and bottom both 1 m
    check(
        outer,
        inner,
        case="overlap_axis",
        poi=(5.0, 1.0),
        angle=math.pi / 2,
        area=1.92,
        motion=motion,
    )
    inner = rect(4.2, 5.8, 0.2, 1.8)  # a square there: isotropic too, so the centre line
    centre_dir = math.atan2(1.0 - 1.1, 5.0 - 3.0) + math.pi / 2
    check(
        outer, inner, case="centre_line", poi=(5.0, 1.0), angle=centre_dir, area=2.56, motion=motion
    )


@pytest.mark.parametrize("motion", MOTIONS)
def test_identical_squares_have_no_longest_side_and_use_vehicle_1_axis(motion):
    sq = rect(0.0, 2.0, 0.0, 2.0)
    c = geometric_contact(rigid(sq, *motion), rigid(sq, *motion))
    assert c.case == "outline1_axis" and c.overlap_area == pytest.approx(4.0, abs=TOL)
    assert angle_diff(c.contact_plane_angle, math.pi / 2 + motion[0]) <= 1e-9


@pytest.mark.parametrize("motion", MOTIONS)
def test_touching_edges_give_the_middle_of_the_touching_segment(motion):
    b = rect(4.0, 8.0, 0.5, 2.5)  # touches A's front along x = 4, y in [0.5, 2]
    c = check(A, b, case="shared_edge", poi=(4.0, 1.25), angle=math.pi / 2, area=0.0, motion=motion)
    assert c.overlap_area == 0.0 and len(c.overlap) == 2
    assert outlines_overlap(rigid(A, *motion), rigid(b, *motion))  # touching counts as overlap


@pytest.mark.parametrize("motion", MOTIONS)
def test_a_corner_touching_a_side_is_a_single_crossing_on_that_side(motion):
    diamond = np.array([[2.0, 0.0], [1.5, -0.5], [2.0, -1.0], [2.5, -0.5]])  # below A, tip on y=0
    check(A, diamond, case="single_crossing", poi=(2.0, 0.0), angle=0.0, area=0.0, motion=motion)


@pytest.mark.parametrize("motion", MOTIONS)
def test_corner_to_corner_touch_uses_the_perpendicular_to_the_centre_line(motion):
    b = rect(4.0, 8.0, 2.0, 4.0)  # touches A only at (4, 2); centres (2, 1) and (6, 3)
    expected = math.atan2(4.0, -2.0)  # perpendicular to (4, 2)
    check(A, b, case="centre_line", poi=(4.0, 2.0), angle=expected, area=0.0, motion=motion)


@pytest.mark.parametrize("motion", MOTIONS)
def test_a_single_crossing_from_inside_uses_the_struck_side(motion):
    diamond = np.array([[2.0, 0.0], [2.5, 0.5], [2.0, 1.0], [1.5, 0.5]])  # inside A, tip on y=0
    c = check(
        A, diamond, case="single_crossing", poi=(2.0, 0.5), angle=0.0, area=0.5, motion=motion
    )
    assert len(c.crossings) == 1


@pytest.mark.parametrize("motion", MOTIONS)
def test_coincident_vertices_count_once_as_a_crossing(motion):
    # b shares its corner (4, 0) with A's front-right corner and leaves A through the top at (3, 2)
    b = np.array([[4.0, 0.0], [7.0, 3.0], [5.5, 4.5], [2.5, 1.5]])
    pa, pb = shapely.Polygon(A), shapely.Polygon(b)
    inter = pa.intersection(pb)
    c = check(
        A,
        b,
        case="crossings",
        poi=(inter.centroid.x, inter.centroid.y),
        angle=math.atan2(2.0, -1.0),
        area=inter.area,
        motion=motion,
    )
    assert len(c.crossings) == 2 and len(c.overlap) == 4


@pytest.mark.parametrize("motion", MOTIONS)
def test_aligned_rear_end_with_collinear_sides_gives_a_plane_across_the_vehicles(motion):
    b = rect(3.0, 7.0, 0.0, 2.0)  # same width, sides collinear: overlap [3, 4] x [0, 2]
    c = check(A, b, case="crossings", poi=(3.5, 1.0), angle=math.pi / 2, area=2.0, motion=motion)
    assert len(c.crossings) == 4  # all four overlap corners lie on both boundaries


@pytest.mark.parametrize("motion", MOTIONS)
def test_one_collinear_side_counts_as_one_crossing_at_its_middle(motion):
    b = rect(3.0, 7.0, 0.0, 1.5)  # bottom sides collinear; A's front crosses b's top at (4, 1.5)
    # crossing points: middle of the shared stretch (3.5, 0) and the proper crossing (4, 1.5)
    check(
        A, b, case="crossings", poi=(3.5, 0.75), angle=math.atan2(1.5, 0.5), area=1.5, motion=motion
    )


@pytest.mark.parametrize("motion", MOTIONS)
def test_small_outline_lying_against_a_side_uses_that_side(motion):
    b = rect(1.0, 2.0, 0.0, 1.0)  # inside A, sharing part of A's bottom side
    check(A, b, case="shared_edge", poi=(1.5, 0.5), angle=0.0, area=1.0, motion=motion)


@pytest.mark.parametrize("motion", MOTIONS)
def test_identical_outlines_use_the_long_side(motion):
    check(A, A.copy(), case="shared_edge", poi=(2.0, 1.0), angle=0.0, area=8.0, motion=motion)


@pytest.mark.parametrize("motion", MOTIONS)
def test_isotropic_crossings_fall_back_to_the_overlap_axis(motion):
    # a "+" of a 4x2 and a 1.6x4 rectangle: crossings are a 1.6 x 2 rectangle's corners... which
    # have a direction (y); make them a square instead with a 2-wide b, then the overlap is a
    # square too, and an off-centre b gives the centre-line rule.
    b = rect(-1.0, 1.0, -2.0, 2.0) + [2.3, 1.0]  # overlap [1.3, 3.3] x [0, 2]: a square
    check(A, b, case="centre_line", poi=(2.3, 1.0), angle=math.pi / 2, area=4.0, motion=motion)
    b = rect(-0.8, 0.8, -2.0, 2.0) + [2.0, 1.0]  # crossings 1.6 x 2 rectangle: direction y
    check(A, b, case="crossings", poi=(2.0, 1.0), angle=math.pi / 2, area=3.2, motion=motion)


def kite_through_square_crossings() -> np.ndarray:
    """A convex quadrilateral crossing A' = [-2, 2] x [-1, 1] exactly at (+-1, +-1)."""
    r, l = np.array([1.8, 0.0]), np.array([-1.3, 0.0])
    # top vertex: line from r through (1, 1) meets line from l through (-1, 1)
    s = (r[0] - l[0]) / (0.8 + 0.3)
    top = r + s * np.array([-0.8, 1.0])
    return np.array([r, top, l, top * [1.0, -1.0]])


@pytest.mark.parametrize("motion", MOTIONS)
def test_isotropic_crossings_with_an_elongated_overlap_use_the_overlap_axis(motion):
    a = rect(-2.0, 2.0, -1.0, 1.0)
    b = kite_through_square_crossings()  # crossings: the corners of a square, no direction
    inter = shapely.Polygon(a).intersection(shapely.Polygon(b))
    # The overlap is mirror-symmetric about the x axis, so its principal axis is x or y; which
    # one follows from second moments of a grid of points inside it (independent of the kernel).
    g = np.linspace(-2.0, 2.0, 401)
    gx, gy = np.meshgrid(g, g)
    inside = shapely.contains_xy(inter, gx, gy)
    px, py = gx[inside] - inter.centroid.x, gy[inside] - inter.centroid.y
    expected = 0.0 if (px * px).mean() > (py * py).mean() else math.pi / 2
    c = check(
        a,
        b,
        case="overlap_axis",
        poi=(inter.centroid.x, inter.centroid.y),
        angle=expected,
        area=inter.area,
        motion=motion,
    )
    assert len(c.crossings) == 4


@pytest.mark.parametrize("motion", MOTIONS)
def test_concentric_isotropic_overlap_falls_back_to_vehicle_1_axis(motion):
    a = rect(-2.0, 2.0, -1.0, 1.0)
    b = rect(-1.0, 1.0, -2.0, 2.0)  # a centred "+": square crossings, square overlap
    theta = motion[0]
    c = geometric_contact(rigid(a, *motion), rigid(b, *motion))
    assert c.case == "outline1_axis"
    # vehicle 1's front edge (first two corners) is vertical before the motion
    assert angle_diff(c.contact_plane_angle, math.pi / 2 + theta) <= 1e-9
    # the octagon of a square and the same square turned 45 degrees: 8 crossings, no direction
    sq = rect(-1.0, 1.0, -1.0, 1.0)
    c = geometric_contact(rigid(sq, *motion), rigid(rigid(sq, math.pi / 4, 0.0, 0.0), *motion))
    assert c.case == "outline1_axis" and len(c.crossings) == 8


def test_shapes_that_are_not_convex_outlines_are_rejected_with_the_argument_named():
    with pytest.raises(ValueError, match=r"outline1: expected shape"):
        geometric_contact(np.zeros((2, 2)), A)
    with pytest.raises(ValueError, match=r"outline2\[0\]: corner coordinates must be finite"):
        geometric_contact(A, np.full((4, 2), np.nan))
    with pytest.raises(ValueError, match=r"outline1\[0\]: outline has two coincident corners"):
        geometric_contact(rect(0, 0, 0, 2), A)  # zero length
    with pytest.raises(ValueError, match=r"outline1\[0\]: outline must be a convex"):
        geometric_contact(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]), A)
    bowtie = A[[0, 2, 1, 3]]
    with pytest.raises(ValueError, match=r"outline2\[1\]: outline must be a convex"):
        geometric_contact_batch(np.stack([A, A]), np.stack([A, bowtie]))
    with pytest.raises(ValueError, match=r"batch size"):
        geometric_contact_batch(np.stack([A, A]), np.stack([A, A, A]))


def test_clockwise_outlines_give_the_same_result():
    b = rigid(rect(0.0, 4.5, 0.0, 1.8), 0.4, 3.0, -0.5)
    c = geometric_contact(A, b)
    r = geometric_contact(A[::-1], b[::-1])
    assert c.case == r.case
    np.testing.assert_allclose(r.poi, c.poi, atol=TOL)
    assert angle_diff(r.contact_plane_angle, c.contact_plane_angle) <= 1e-12


# ---------------------------------------------------------------- penetration and first contact


def test_advance_pose_is_constant_velocity_and_yaw_rate():
    x, y, h = advance_pose(1.0, 2.0, 0.3, 10.0, -4.0, 0.5, 0.2)
    assert (x, y, h) == pytest.approx((3.0, 1.2, 0.4), abs=1e-15)
    assert advance_pose(0.0, 0.0, 0.0, 1.0, 2.0, 3.0) == pytest.approx(
        (PENETRATION_TIME, 2 * PENETRATION_TIME, 3 * PENETRATION_TIME)
    )
    # composition law and broadcasting over a batch
    xs = np.array([0.0, 1.0, -2.0])
    p1 = advance_pose(*advance_pose(xs, xs, xs, 3.0, -1.0, 0.7, 0.01), 3.0, -1.0, 0.7, 0.02)
    p2 = advance_pose(xs, xs, xs, 3.0, -1.0, 0.7, 0.03)
    np.testing.assert_allclose(np.array(p1), np.array(p2), atol=1e-15)


def test_first_contact_time_matches_the_closed_form_for_a_straight_approach():
    dims = (4.0, 1.8, 2.0)  # length, width, cog_to_front: rear overhang 2 m
    still = outline_world(*dims, 0.0, 0.3, 0.0)  # its rear at x = -2

    def overlaps(t: float) -> bool:
        x, y, h = advance_pose(-10.0, 0.0, 0.0, 5.0, 0.0, 0.0, t)  # front starts at x = -8
        return outlines_overlap(outline_world(*dims, x, y, h), still)

    t = first_contact_time(overlaps, 0.0, 2.0)
    # outlines closer than the geometric tolerance (REL_TOL x longest edge) already touch, which
    # at 5 m/s moves first contact earlier by at most that distance / 5 m/s
    early = REL_TOL * 4.0 / 5.0
    assert -early - 2e-10 <= t - 6.0 / 5.0 <= 2e-10


def test_first_contact_time_brackets_the_transition_with_rotation():
    dims = (4.5, 1.8, 2.2)
    still = outline_world(*dims, 0.0, 0.0, math.pi / 2)

    def overlaps(t: float) -> bool:
        x, y, h = advance_pose(-12.0, 1.0, 0.2, 8.0, 0.5, -0.4, t)
        return outlines_overlap(outline_world(*dims, x, y, h), still)

    tol = 1e-10
    t = first_contact_time(overlaps, 0.0, 1.5, tol=tol)
    assert overlaps(t) and not overlaps(t - 2 * tol)
    # after the penetration time the rule finds a real overlap
    x, y, h = advance_pose(-12.0, 1.0, 0.2, 8.0, 0.5, -0.4, t + PENETRATION_TIME)
    c = geometric_contact(outline_world(*dims, x, y, h), still)
    assert c.contact and c.overlap_area > 0.0


def test_first_contact_time_rejects_a_bad_bracket():
    with pytest.raises(ValueError, match="already overlap"):
        first_contact_time(lambda t: True, 0.0, 1.0)
    with pytest.raises(ValueError, match="do not overlap"):
        first_contact_time(lambda t: False, 0.0, 1.0)
    with pytest.raises(ValueError, match="greater than"):
        first_contact_time(lambda t: t > 0.5, 1.0, 0.0)
