"""CMS: TTC of translating outlines against closed forms and brute force, trigger, brake shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.core.units import G
from crashviz.model.vehicle import outline_world
from crashviz.sim.cms import (
    CMSParams,
    brake_deceleration,
    contact_interval,
    first_trigger,
    time_to_collision,
)


def box(x, y, length=4.0, width=2.0, heading=0.0):
    return outline_world(length, width, 0.5 * length, x, y, heading)


def test_head_on_ttc_is_gap_over_closing_speed():
    a, b = box(0, 0), box(20, 0.5, heading=math.pi)
    ttc = time_to_collision(a, np.array([10.0, 0]), b, np.array([-6.0, 0]))
    assert ttc == pytest.approx((20.0 - 4.0) / 16.0, abs=1e-12)


def test_crossing_paths_ttc_closed_form():
    # vehicle 1 along +x, vehicle 2 along +y (axis-aligned rectangles): overlap needs both the
    # x and the y projections to overlap; each is an interval in t.
    a = box(-30.0, 0.0, 4.0, 1.8)  # x in [-32, -28], y in [-0.9, 0.9]
    b = box(0.0, -25.0, 4.5, 1.8, heading=math.pi / 2)  # x in [-0.9, 0.9], y in [-27.25, -22.75]
    v1, v2 = 12.0, 10.0
    tx = ((-0.9 + 28.0) / v1, (0.9 + 32.0) / v1)
    ty = ((-0.9 + 22.75) / v2, (0.9 + 27.25) / v2)
    enter, leave = max(tx[0], ty[0]), min(tx[1], ty[1])
    assert enter < leave
    ttc = time_to_collision(a, np.array([v1, 0.0]), b, np.array([0.0, v2]))
    assert ttc == pytest.approx(enter, abs=1e-12)
    e, lv = contact_interval(a, np.array([v1, 0.0]), b, np.array([0.0, v2]))
    assert lv == pytest.approx(leave, abs=1e-12)
    # vehicle 2 slower: it passes behind vehicle 1 -> no collision
    assert np.isinf(time_to_collision(a, np.array([v1, 0.0]), b, np.array([0.0, 2.0])))


def test_overlapping_outlines_have_zero_ttc_and_diverging_ones_infinite():
    assert time_to_collision(box(0, 0), np.zeros(2), box(1, 0.5), np.zeros(2)) == 0.0
    assert np.isinf(
        time_to_collision(box(0, 0), np.array([-5.0, 0]), box(10, 0), np.array([5.0, 0]))
    )
    assert np.isinf(time_to_collision(box(0, 0), np.zeros(2), box(10, 0), np.zeros(2)))


pose = st.tuples(
    st.floats(-30, 30),
    st.floats(-30, 30),
    st.floats(-math.pi, math.pi),
    st.floats(-15, 15),
    st.floats(-15, 15),
)


@settings(max_examples=60, deadline=None)
@given(pose, pose)
def test_ttc_matches_brute_force_sampling(p1, p2):
    o1 = box(p1[0], p1[1], 4.5, 1.8, p1[2])
    o2 = box(p2[0], p2[1], 4.0, 1.7, p2[2])
    v1, v2 = np.array(p1[3:]), np.array(p2[3:])
    ttc = float(time_to_collision(o1, v1, o2, v2))
    ts = np.linspace(0.0, 10.0, 2001)
    g1 = shapely.polygons(o1[None] + ts[:, None, None] * v1)
    g2 = shapely.polygons(o2[None] + ts[:, None, None] * v2)
    hits = shapely.intersects(g1, g2)
    dt = ts[1] - ts[0]
    if hits.any():
        t_first = ts[np.argmax(hits)]
        assert t_first - dt - 1e-9 <= ttc <= t_first + 1e-9
    else:
        # only a contact shorter than one sample (a grazing corner) may hide between samples
        if ttc <= 10.0:
            e, leave = contact_interval(o1, v1, o2, v2)
            assert float(leave) - float(e) < dt + 1e-9
    if 0 < ttc < 20.0:  # beyond that, float resolution of t * v is no test of the TTC
        # at the TTC the outlines touch: shapely sees (almost) no gap, and a moment before a gap
        a = shapely.Polygon(o1 + ttc * v1)
        b = shapely.Polygon(o2 + ttc * v2)
        assert a.distance(b) < 1e-7
        before = max(ttc - 1e-3, 0.0)
        if ttc > 1e-3:
            assert not shapely.Polygon(o1 + before * v1).intersects(
                shapely.Polygon(o2 + before * v2)
            )


def test_ttc_is_batchwise():
    a = np.stack([box(0, 0), box(0, 0)])
    b = np.stack([box(20, 0), box(20, 10)])
    v = np.array([[10.0, 0.0], [10.0, 0.0]])
    ttc = time_to_collision(a, v, b, np.zeros((2, 2)))
    assert ttc[0] == pytest.approx(1.6) and np.isinf(ttc[1])


def test_only_detected_objects_trigger():
    ttc = np.array([3.0, 1.7, 1.5, 1.0])
    assert first_trigger(ttc, np.array([True, False, True, True]), 1.8) == 2
    assert first_trigger(ttc, np.zeros(4, bool), 1.8) == -1
    assert first_trigger(ttc, np.ones(4, bool), 1.8) == 1


def test_brake_ramp_shape():
    p = CMSParams(latency=0.2, lag=0.3, deceleration=8.0)
    full = p.full_deceleration(1.0)
    t = np.array([0.0, 1.0, 1.2, 1.35, 1.5, 1.8, 5.0])
    a = brake_deceleration(t, 1.0, p, full)
    np.testing.assert_allclose(a, [0, 0, 0, 4.0, 8.0, 8.0, 8.0], atol=1e-12)
    # linear in between: equal increments
    tt = np.linspace(1.2, 1.5, 7)
    assert np.allclose(np.diff(brake_deceleration(tt, 1.0, p, full)), 8.0 / 6)


def test_full_deceleration_limited_by_road_friction():
    p = CMSParams(deceleration=8.0)
    assert p.full_deceleration(1.0) == 8.0
    assert p.full_deceleration(0.5) == pytest.approx(0.5 * G)


def test_zero_lag_is_a_step():
    p = CMSParams(latency=0.1, lag=0.0)
    a = brake_deceleration(np.array([0.05, 0.0999, 0.1, 0.2]), 0.0, p, 8.0)
    np.testing.assert_array_equal(a, [0, 0, 8.0, 8.0])


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="cms.latency"):
        CMSParams(latency=-0.1)
