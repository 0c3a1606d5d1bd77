"""The geometric rule for a vehicle against any simple polygon (crashviz.model.contact.contact_polygon,
overlap_polygon): non-convex static obstacles such as an L- or U-shaped building.

Independent checks: against L- and U-shaped polygons (either orbit direction, anywhere, any
orientation) the overlap test agrees with shapely's ``intersects`` and the overlap area and POI
(centroid) with ``shapely.intersection``; for convex polygons both functions give exactly what the
convex ones give, and the general path (forced) gives the convex rule's area, POI and plane; a car
across both prongs of a U gets the plane along its struck face by symmetry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given
from hypothesis import strategies as st
from numba import njit

from crashviz.model.contact import (
    CASE_NAMES,
    _contact_general,
    _overlap_general,
    contact_convex,
    contact_polygon,
    is_convex,
    overlap_convex,
    overlap_polygon,
)
from crashviz.model.vehicle import outline_world

L_SHAPE = np.array([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], dtype=float)
U_SHAPE = np.array([[0, 0], [9, 0], [9, 8], [6, 8], [6, 3], [3, 3], [3, 8], [0, 8]], dtype=float)
SHAPES = {"L": L_SHAPE, "U": U_SHAPE}


# The njit function below is compiled on its first call in each process (cache=False): with
# pytest-xdist (--dist loadgroup) one worker runs this whole module, so it is compiled once.
pytestmark = pytest.mark.xdist_group("contact-polygon")


@njit(cache=False)
def _from_njit(a, p, fout, iout):
    """Both entry points called from other njit code (as the run-out calls them)."""
    contact_polygon(a, p, fout, iout)
    return overlap_polygon(a, p)


def polygon_rule(a: np.ndarray, p: np.ndarray):
    fout = np.full(4, np.nan)
    iout = np.full(4, -1, dtype=np.int64)
    ov = _from_njit(np.ascontiguousarray(a), np.ascontiguousarray(p), fout, iout)
    return fout, iout, bool(ov)


def convex_rule(a: np.ndarray, p: np.ndarray):
    fout = np.full(4, np.nan)
    iout = np.full(4, -1, dtype=np.int64)
    contact_convex(np.ascontiguousarray(a), np.ascontiguousarray(p), fout, iout)
    return fout, iout, bool(overlap_convex(np.ascontiguousarray(a), np.ascontiguousarray(p)))


def general_rule(a: np.ndarray, p: np.ndarray):
    """The non-convex path, also on convex input (no dispatch)."""
    fout = np.full(4, np.nan)
    iout = np.full(4, -1, dtype=np.int64)
    _contact_general(np.ascontiguousarray(a), np.ascontiguousarray(p), fout, iout)
    return fout, iout, bool(_overlap_general(np.ascontiguousarray(a), np.ascontiguousarray(p)))


def rigid(points, theta: float, tx: float, ty: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    p = np.asarray(points, dtype=float)
    return np.stack([c * p[:, 0] - s * p[:, 1] + tx, s * p[:, 0] + c * p[:, 1] + ty], -1)


def angle_diff(a: float, b: float) -> float:
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def shapely_reference(a: np.ndarray, p: np.ndarray) -> np.recarray:
    """shapely's answers for the pairs ``a[k]``, ``p[k]`` (stacked outlines, ``(n, m, 2)``): one
    record per pair with ``intersects``, the ``gap`` between them, the overlap ``area`` and its
    centroid ``cx, cy`` (NaN without an overlap), each from one vectorised shapely call."""
    sa, sp = shapely.polygons(a), shapely.polygons(p)
    inter = shapely.intersection(sa, sp)
    centroid = shapely.centroid(inter)
    solid = ~shapely.is_empty(centroid)
    c = np.full((len(inter), 2), np.nan)
    c[solid] = shapely.get_coordinates(centroid[solid])
    return np.rec.fromarrays(
        [shapely.intersects(sa, sp), shapely.distance(sa, sp), shapely.area(inter), *c.T],
        names="intersects,gap,area,cx,cy",
    )


def check_against_shapely(fout, iout, ov, ref) -> bool:
    """Assert the rule's result equals shapely's (``ref``: the pair's record of
    :func:`shapely_reference`); True when the overlap had an area."""
    if ref.gap > 1e-6 or ref.area > 1e-6:  # away from touching, where tolerances decide
        assert ov == bool(ref.intersects) == bool(iout[0])
    if ref.area <= 1e-6:
        return False
    assert CASE_NAMES[iout[1]] != "none"
    assert abs(fout[3] - ref.area) <= 1e-9 * max(ref.area, 1.0)
    scale = max(math.sqrt(ref.area), 1.0)
    assert math.hypot(fout[0] - ref.cx, fout[1] - ref.cy) <= 1e-9 * scale
    return True


# ---------------------------------------------------------------------------------------------
# non-convex polygons against shapely
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", ["L", "U"])
def test_car_against_non_convex_polygons_matches_shapely(shape: str) -> None:
    """Random placements of a car over an L or U (random pose of the building, either orbit
    direction, far from the origin): shapely's intersects, area and centroid."""
    rng = np.random.default_rng(23 if shape == "L" else 24)
    base = SHAPES[shape]
    assert not is_convex(base) and not is_convex(base[::-1])
    with_area = 0
    wrong_before = 0  # placements the convex separating-axis test got wrong
    cases: set[str] = set()
    cars, buildings = [], []
    for trial in range(1500):
        theta = rng.uniform(-math.pi, math.pi)
        off = rng.uniform(-1e3, 1e3, 2)
        buildings.append(rigid(base if trial % 2 else base[::-1], theta, *off))
        local = rng.uniform([-2.0, -2.0], [12.0, 12.0])
        x, y = rigid(local[None], theta, *off)[0]
        cars.append(outline_world(4.5, 1.8, 3.4, x, y, rng.uniform(-math.pi, math.pi)))
    refs = shapely_reference(np.array(cars), np.array(buildings))
    for a, p, ref in zip(cars, buildings, refs, strict=True):
        fout, iout, ov = polygon_rule(a, p)
        if check_against_shapely(fout, iout, ov, ref):
            with_area += 1
            cases.add(CASE_NAMES[iout[1]])
        if not overlap_convex(a, p) and ref.area > 1e-6:
            wrong_before += 1
    assert with_area > 300
    assert wrong_before > 0  # the sample contains the placements the issue is about
    assert "crossings" in cases


@given(
    shape=st.sampled_from(["L", "U"]),
    flip=st.booleans(),
    x=st.floats(-3.0, 13.0),
    y=st.floats(-3.0, 13.0),
    heading=st.floats(-math.pi, math.pi),
    theta=st.floats(-math.pi, math.pi),
)
def test_non_convex_law_matches_shapely(shape, flip, x, y, heading, theta):
    base = SHAPES[shape][::-1] if flip else SHAPES[shape]
    p = rigid(base, theta, 0.0, 0.0)
    cx, cy = rigid(np.array([[x, y]]), theta, 0.0, 0.0)[0]
    a = outline_world(4.5, 1.8, 3.4, cx, cy, heading)
    fout, iout, ov = polygon_rule(a, p)
    check_against_shapely(fout, iout, ov, shapely_reference(a[None], p[None])[0])


def test_car_across_both_prongs_of_a_u():
    """The car's side lies across both prong tips: the overlap is two rectangles joined by a
    bridge; by symmetry the POI is midway and the plane runs along the car's struck side."""
    a = outline_world(4.5, 1.8, 2.25, 4.5, 8.5, 0.0)  # x 2.25..6.75, y 7.6..9.4
    for p in (U_SHAPE, U_SHAPE[::-1], np.roll(U_SHAPE, 3, axis=0)):
        fout, iout, ov = polygon_rule(a, p)
        assert ov and iout[0] == 1
        assert CASE_NAMES[iout[1]] == "crossings"
        assert fout[3] == pytest.approx(2 * 0.75 * 0.4, abs=1e-12)
        assert fout[0] == pytest.approx(4.5, abs=1e-12)
        assert fout[1] == pytest.approx(7.8, abs=1e-12)
        assert angle_diff(fout[2], 0.0) <= 1e-12
        assert iout[3] >= 4  # the four points where the outlines cross


def test_car_in_the_notch_of_an_l_overlaps():
    """The issue's case: a car nosing into the inner corner of an L overlaps the building."""
    a = outline_world(4.5, 1.8, 3.4, 5.0, 5.0, math.radians(225.0))  # nose towards (4, 4)
    sa, sp = shapely.Polygon(a), shapely.Polygon(L_SHAPE)
    inter = sa.intersection(sp)
    assert inter.area > 1.0
    fout, iout, ov = polygon_rule(a, L_SHAPE)
    assert ov and iout[0] == 1
    assert fout[3] == pytest.approx(inter.area, rel=1e-9)
    assert math.hypot(fout[0] - inter.centroid.x, fout[1] - inter.centroid.y) <= 1e-9
    # the overlap has two crossing points, symmetric about the notch's diagonal: the plane is
    # perpendicular to the car's heading
    assert CASE_NAMES[iout[1]] == "crossings"
    assert angle_diff(fout[2], math.radians(135.0)) <= 1e-9


def test_car_inside_and_around():
    """Containment both ways, with and without touching, and separation."""
    a = outline_world(4.5, 1.8, 3.4, 2.0, 1.5, 0.0)  # inside the L's lower arm
    fout, iout, ov = polygon_rule(a, L_SHAPE)
    assert ov and fout[3] == pytest.approx(4.5 * 1.8, rel=1e-12)
    assert CASE_NAMES[iout[1]] == "contained"  # nearest side: the bottom, y = 0
    assert angle_diff(fout[2], 0.0) <= 1e-12
    big = outline_world(40.0, 30.0, 20.0, 5.0, 5.0, 0.3)  # the "car" covers the whole L
    fout, iout, ov = polygon_rule(big, L_SHAPE)
    assert ov and fout[3] == pytest.approx(64.0, rel=1e-12)
    far = outline_world(4.5, 1.8, 3.4, 8.0, 8.0, 0.0)  # in the notch, clear of the walls
    fout, iout, ov = polygon_rule(far, L_SHAPE)
    assert not ov and iout[0] == 0 and not fout.any()
    touch = outline_world(4.5, 1.8, 3.4, 7.0, 4.9, 0.0)  # side resting on the arm's top, y = 4
    fout, iout, ov = polygon_rule(touch, L_SHAPE)
    assert ov and iout[0] == 1 and fout[3] == 0.0
    assert CASE_NAMES[iout[1]] == "shared_edge" and angle_diff(fout[2], 0.0) <= 1e-12


# ---------------------------------------------------------------------------------------------
# convex polygons: the convex functions' results
# ---------------------------------------------------------------------------------------------


def random_convex(rng: np.random.Generator) -> np.ndarray:
    pts = rng.normal(size=(int(rng.integers(3, 16)), 2)) * rng.uniform(0.5, 4.0, 2)
    h = shapely.convex_hull(shapely.multipoints(pts))
    p = np.asarray(h.exterior.coords)[:-1]
    return p if rng.uniform() < 0.5 else p[::-1].copy()


def car_and_convex_polygons(seed: int, n: int = 1500):
    """``(car outline, convex polygon)`` pairs: random hulls near a car turned at random."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        p = random_convex(rng)
        if len(p) < 3:
            continue
        p = p + rng.uniform(-3.0, 3.0, 2)
        yield outline_world(4.5, 1.8, 3.4, 0.0, 0.0, rng.uniform(-math.pi, math.pi)), p


def test_convex_polygons_give_the_convex_functions_results_bit_for_bit():
    contacts = 0
    for a, p in car_and_convex_polygons(7):
        assert is_convex(p)
        f1, i1, o1 = polygon_rule(a, p)
        f2, i2, o2 = convex_rule(a, p)
        assert o1 == o2
        assert f1.tobytes() == f2.tobytes() and np.array_equal(i1, i2)
        contacts += int(i1[0])
    assert contacts > 500


def test_general_path_on_convex_polygons_gives_the_convex_rule():
    """The non-convex path, forced on convex input: same overlap answer away from touching, area
    and POI to 1e-9, the same plane where both use the crossings."""
    same_plane = 0
    for a, p in car_and_convex_polygons(8):
        fg, ig, og = general_rule(a, p)
        fc, ic, oc = convex_rule(a, p)
        sa, sp = shapely.Polygon(a), shapely.Polygon(p)
        if sa.distance(sp) > 1e-6 or sa.intersection(sp).area > 1e-6:
            assert og == oc == bool(ig[0]) == bool(ic[0])
        if fc[3] > 1e-6:
            assert abs(fg[3] - fc[3]) <= 1e-9 * max(fc[3], 1.0)
            assert math.hypot(fg[0] - fc[0], fg[1] - fc[1]) <= 1e-9
            if ig[1] == ic[1] == CASE_NAMES.index("crossings"):
                same_plane += 1
                assert angle_diff(fg[2], fc[2]) <= 1e-9
    assert same_plane > 300


def test_is_convex():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert is_convex(sq) and is_convex(sq[::-1])
    assert not is_convex(L_SHAPE) and not is_convex(U_SHAPE[::-1])
    bowtie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    assert not is_convex(bowtie)
    assert not is_convex(np.array([[0, 0], [1, 0], [1, 0], [0, 1]], dtype=float))


@given(
    x=st.floats(-4.0, 4.0),
    y=st.floats(-4.0, 4.0),
    heading=st.floats(-math.pi, math.pi),
    n=st.integers(3, 12),
    r=st.floats(0.3, 4.0),
    phase=st.floats(-math.pi, math.pi),
)
def test_overlap_polygon_equals_overlap_convex_for_convex(x, y, heading, n, r, phase):
    ang = phase + 2.0 * math.pi * np.arange(n) / n
    p = np.stack([r * np.cos(ang), 0.6 * r * np.sin(ang)], -1)
    assume(is_convex(p))
    a = outline_world(4.5, 1.8, 3.4, x, y, heading)
    assert bool(overlap_polygon(a, p)) == bool(overlap_convex(a, p))
    assert bool(overlap_polygon(a, p[::-1].copy())) == bool(overlap_convex(a, p[::-1].copy()))


def test_contact_into_a_reused_workspace_equals_the_allocating_rule():
    """The run-out's preallocated path gives bit-identical results, call after call."""
    from crashviz.model.contact import contact_convex, contact_convex_into, contact_workspace

    rng = np.random.default_rng(7)
    work = contact_workspace(4, 4)
    base = np.array([[2.2, 0.9], [-2.3, 0.9], [-2.3, -0.9], [2.2, -0.9]])
    for _ in range(200):
        a, b = rng.uniform(-np.pi, np.pi, 2)
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        A = base @ np.array([[ca, sa], [-sa, ca]])
        B = base @ np.array([[cb, sb], [-sb, cb]]) + rng.uniform(-4.0, 4.0, 2)
        f1, i1 = np.zeros(4), np.zeros(4, dtype=np.int64)
        f2, i2 = np.zeros(4), np.zeros(4, dtype=np.int64)
        contact_convex(A, B, f1, i1)
        contact_convex_into(A, B, f2, i2, work)
        assert np.array_equal(f1, f2) and np.array_equal(i1, i2)
