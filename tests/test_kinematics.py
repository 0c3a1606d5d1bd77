"""The compiled motion (crashviz.sim.kinematics) against the numpy evaluators it replaces in the
simulation's hot path, and its first-contact search against shapely."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.analysis.study import load_study_cases
from crashviz.case.schema import library_dir
from crashviz.model.contact import REL_TOL
from crashviz.model.vehicle import Vehicle, outline_world
from crashviz.sim import kinematics
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.motion import (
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
)
from crashviz.sim.stages import PathMotion


def _numpy_states(m, t):
    return np.stack(m.state_at(t))


@pytest.fixture(scope="module")
def library():
    return load_study_cases([library_dir()])


def test_every_library_motion_matches_the_numpy_evaluators(library):
    # before the path starts, through it, past its end; the case's own speed profile and the
    # same profile braked (ramp, friction limit, standstill)
    t = np.linspace(-1.0, 14.0, 1501)
    for case in library:
        for i in range(2):
            m = case.motion(i)
            for motion in (m, PathMotion(m.path, BrakedProfile(m.profile, 2.5, 0.2, 8.0, 7.5))):
                packed = kinematics.packed_of(motion)
                assert packed is not None
                got = kinematics.states(packed, t)
                ref = _numpy_states(motion, t)
                assert np.allclose(got, ref, rtol=0.0, atol=1e-12), (case.id, i)


segments = st.one_of(
    st.builds(LineSegment, st.floats(1.0, 40.0)),
    st.builds(
        ArcSegment,
        st.floats(1.0, 30.0),
        st.one_of(st.floats(8.0, 200.0), st.floats(-200.0, -8.0)),
    ),
    st.builds(ClothoidSegment, st.floats(2.0, 30.0), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
    st.builds(CornerSegment, st.floats(-3.0, 3.0)),
)
phases = st.lists(
    st.tuples(
        st.sampled_from(["constant", "accelerate", "brake"]),
        st.floats(0.1, 3.0),
        st.floats(0.2, 6.0),
    ),  # fmt: skip
    max_size=4,
)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(segments, min_size=1, max_size=5).filter(
        lambda segs: any(not isinstance(seg, CornerSegment) for seg in segs)
    ),
    st.floats(0.0, 25.0),
    phases,
    st.floats(0.0, 6.0),
    st.floats(0.0, 0.5),
    st.one_of(st.just(0.0), st.floats(0.5, 10.0)),
)
def test_random_motions_match_the_numpy_evaluators(segs, v0, ph, t_on, lag, full):
    path = PathSpec((3.0, -2.0), 0.7, segs)
    spec = SpeedSpec(
        v0,
        [
            Phase(k, d, 0.0 if k == "constant" else (a if k == "accelerate" else -a))
            for k, d, a in ph
        ],
    )
    m = VehicleMotion(Path(path), SpeedProfile.from_spec(spec))
    t = np.linspace(-0.5, 12.0, 400)
    for motion in (m, PathMotion(m.path, BrakedProfile(m.profile, t_on, lag, full, 7.8))):
        got = kinematics.states(kinematics.packed_of(motion), t)
        ref = _numpy_states(motion, t)
        scale = max(1.0, float(np.max(np.abs(ref))))
        assert np.allclose(got, ref, rtol=0.0, atol=1e-12 * scale)


def test_a_path_with_corners_packs_the_evaluator_s_own_pieces():
    # straight legs with corners (an OpenSCENARIO polyline), a corner between curved segments,
    # and times that put the vehicle exactly on each corner, between, and past the end
    spec = PathSpec(
        (3.0, -2.0),
        0.7,
        [
            LineSegment(10.0),
            CornerSegment(0.8),
            LineSegment(12.0),
            CornerSegment(-1.9),
            ArcSegment(6.0, -9.0),
            CornerSegment(0.4),
            ClothoidSegment(8.0, 0.05, -0.1),
            LineSegment(5.0),
        ],
    )
    m = VehicleMotion(Path(spec), SpeedProfile.from_spec(SpeedSpec(10.0)))
    starts = m.path.packed()[:, PIECE_COLUMNS.index("s0")]
    assert np.all(np.diff([*starts, m.path.length]) > 0.0)  # a corner adds no (zero-length) piece
    assert {10.0, 22.0, 28.0} <= set(starts.tolist())  # the next one starts on it
    corners = np.array([1.0, 2.2, 2.8])  # s = 10, 22 and 28 m at 10 m/s
    t = np.concatenate([corners, corners - 1e-9, corners + 1e-9, np.linspace(-0.5, 5.0, 301)])
    got = kinematics.states(kinematics.packed_of(m), t)
    ref = _numpy_states(m, t)
    assert np.allclose(got, ref, rtol=0.0, atol=1e-12 * max(1.0, float(np.max(np.abs(ref)))))
    # on a corner the pose has the turned heading, as Path.pose_at says
    np.testing.assert_allclose(
        got[2, :3], [0.7 + 0.8, 0.7 + 0.8 - 1.9, 0.7 + 0.8 - 1.9 - 6 / 9 + 0.4]
    )


def test_motions_it_cannot_pack_are_left_to_their_own_evaluator():
    class Other:
        path = None
        profile = None

    assert kinematics.packed_of(Other()) is None
    m = VehicleMotion.from_specs(PathSpec((0.0, 0.0), 0.0, [LineSegment(10.0)]), SpeedSpec(5.0))

    class Profile(SpeedProfile):  # a profile of another kind: its own evaluator, not packed
        pass

    assert kinematics.pack(m.path, Profile(5.0, [])) is None
    assert kinematics.pack(m.path, BrakedProfile(Profile(5.0, []), 1.0, 0.1, 5.0, 7.0)) is None
    assert kinematics.pack(m.path, m.profile) is not None
    corners_only = Path(PathSpec((0.0, 0.0), 0.0, [CornerSegment(0.5)]))
    assert kinematics.pack(corners_only, m.profile) is None


def test_outlines_are_outline_world():
    rng = np.random.default_rng(3)
    st_ = rng.normal(0.0, 10.0, (6, 200))
    dim = np.array([4.6, 1.8, 2.1])
    got = kinematics.outlines(dim, st_)
    ref = outline_world(4.6, 1.8, 2.1, st_[0], st_[1], st_[2])
    assert np.allclose(got, ref, rtol=0.0, atol=1e-12)


def _poly(v, m, tt):
    x, y, h = (float(a) for a in m.state_at(float(tt))[:3])
    return shapely.Polygon(v.outline(x, y, h))


def _polys(v, m, ts):
    """Vehicle ``v``'s outlines on motion ``m`` at the times ``ts``, one shapely polygon each
    (the same corners as :func:`_poly` at each time, built in one array operation)."""
    x, y, h = m.state_at(np.asarray(ts, dtype=float))[:3]
    return shapely.polygons(v.outline(x, y, h))


def _first_touch_shapely(v1, v2, m1, m2, ts) -> int | None:
    """The index of the first of the times ``ts`` at which shapely sees the outlines intersect
    (None: at none of them)."""
    hits = shapely.intersects(_polys(v1, m1, ts), _polys(v2, m2, ts))
    return int(np.argmax(hits)) if hits.any() else None


def _touch_time_shapely(v1, v2, m1, m2, lo, hi, n=20001):
    """The first of n grid times in [lo, hi] at which shapely sees the outlines intersect."""
    ts = np.linspace(lo, hi, n)
    k = _first_touch_shapely(v1, v2, m1, m2, ts)
    return math.nan if k is None else float(ts[k])


@pytest.mark.parametrize("y2", [-50.0, -53.0, -55.0])  # corner hits a side, fronts, a graze
def test_first_contact_is_where_shapely_first_sees_the_outlines_touch(y2):
    car = Vehicle(name="car", mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8,
                  wheelbase=2.7, cog_to_front=2.0)  # fmt: skip
    m1 = VehicleMotion.from_specs(
        PathSpec((-66.0, 0.0), 0.0, [LineSegment(200.0)]), SpeedSpec(14.0)
    )
    m2 = VehicleMotion.from_specs(
        PathSpec((0.0, y2), 0.5 * math.pi, [ArcSegment(30.0, 200.0), LineSegment(100.0)]),
        SpeedSpec(12.5, [Phase("brake", 1.0, -1.0)]),
    )
    dims = [np.array([v.length, v.width, v.cog_to_front]) for v in (car, car)]
    p1, p2 = kinematics.packed_of(m1), kinematics.packed_of(m2)
    # a coarse bracket from shapely, then the compiled search inside it
    grid = np.arange(0.0, 10.0, 0.01)
    hit = _first_touch_shapely(car, car, m1, m2, grid)
    assert hit is not None and hit > 0
    lo, hi = float(grid[hit - 1]), float(grid[hit])
    t_fc = kinematics.refine_contact(p1, p2, dims[0], dims[1], lo, hi, tol=1e-10)
    assert lo < t_fc <= hi
    # shapely on a 0.5 us grid agrees to its resolution
    t_ref = _touch_time_shapely(car, car, m1, m2, lo, hi)
    assert abs(t_fc - t_ref) <= (hi - lo) / 20000 + 1e-9
    # touching at the answer within the contact test's tolerance (REL_TOL x the longest edge,
    # a few nm here), apart 10 ns earlier (about 0.1 um at these closing speeds)
    a, b = _poly(car, m1, t_fc), _poly(car, m2, t_fc)
    assert a.distance(b) <= REL_TOL * car.length + 1e-12
    a, b = _poly(car, m1, t_fc - 1e-8), _poly(car, m2, t_fc - 1e-8)
    assert not a.intersects(b) and a.distance(b) > REL_TOL * car.length


def test_refine_rejects_a_bracket_that_does_not_hold_a_contact():
    car = Vehicle(name="car", mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8,
                  wheelbase=2.7, cog_to_front=2.0)  # fmt: skip
    dim = np.array([car.length, car.width, car.cog_to_front])
    m1 = VehicleMotion.from_specs(PathSpec((0.0, 0.0), 0.0, [LineSegment(50.0)]), SpeedSpec(0.0))
    m2 = VehicleMotion.from_specs(PathSpec((0.0, 30.0), 0.0, [LineSegment(50.0)]), SpeedSpec(0.0))
    p1, p2 = kinematics.packed_of(m1), kinematics.packed_of(m2)
    with pytest.raises(ValueError, match="free at"):
        kinematics.refine_contact(p1, p2, dim, dim, 0.0, 1.0)


def _clearance_by_full_scan(sc, motions, t, sub=64):
    """The smallest gap by measuring every frame with contact.outline_distance_batch, then the
    sub-steps around the smallest (the procedure min_clearance documents), in numpy."""
    from crashviz.model.contact import outline_distance_batch

    st = np.stack([np.stack(m.state_at(t)) for m in motions])
    o1, o2 = (sc.vehicles[i].outline(st[i, 0], st[i, 1], st[i, 2]) for i in range(2))
    d = outline_distance_batch(o1, o2)
    k = int(np.argmin(d))
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
    ts = np.linspace(lo, hi, 2 * sub + 1)
    st = np.stack([np.stack(m.state_at(ts)) for m in motions])
    q1, q2 = (sc.vehicles[i].outline(st[i, 0], st[i, 1], st[i, 2]) for i in range(2))
    ds = outline_distance_batch(q1, q2)
    j = int(np.argmin(ds))
    return (float(ds[j]), float(ts[j])) if ds[j] < d[k] else (float(d[k]), float(t[k]))


@pytest.mark.slow
def test_smallest_gap_equals_the_full_scan_on_avoided_library_runs(library):
    from crashviz.core.params import SimParams
    from crashviz.sim import systems
    from crashviz.sim.simulate import scenario, simulate_scenario

    checked = 0
    for case in library[::3]:
        sc = scenario(case)
        for system in ("cms-1", "cms-2"):
            r = simulate_scenario(sc, system)
            if r.collision:
                continue
            # the run's own motion: the equipped vehicle braked by its system from the trigger
            spec = systems.get(system)
            motions = list(sc.motions)
            eq = spec.vehicle
            braked = spec.intervene(motions[eq].profile, r.trigger_time, SimParams(),
                                    sc.road_friction)  # fmt: skip
            motions[eq] = PathMotion(motions[eq].path, braked)
            t = np.arange(int(r.horizon / 0.01 + 1e-9) + 1) * 0.01
            fr = kinematics.frames(
                *(kinematics.packed_of(m) for m in motions),
                *(np.array([v.length, v.width, v.cog_to_front]) for v in sc.vehicles),
                t,
            )
            got = kinematics.min_clearance(
                *(kinematics.packed_of(m) for m in motions),
                *(np.array([v.length, v.width, v.cog_to_front]) for v in sc.vehicles),
                t, fr[1], fr[2], fr[3],
            )  # fmt: skip
            ref = _clearance_by_full_scan(sc, motions, t)
            assert got[0] == pytest.approx(ref[0], abs=1e-12)
            assert got[1] == pytest.approx(ref[1], abs=1e-12)
            # and it is the simulation's own figure for the run
            assert got[0] == pytest.approx(r.clearance[0], abs=1e-12)
            checked += 1
    assert checked >= 3
