"""Laws of the one brake model (crashviz.sim.brake.BrakedProfile) against closed forms: the
speed lost to a step and to a linear ramp, the friction cap, standstill, continuity, the
deceleration law, and its compiled twin against the numpy evaluator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.sim.brake import BRAKE_COLUMNS, BrakedProfile, braked_at, ramp
from crashviz.sim.motion import SpeedProfile

NO_LIMIT = math.inf


def test_a_step_brake_loses_speed_linearly_and_stops_after_v_over_a():
    prof = SpeedProfile(15.0, [])
    step = BrakedProfile(prof, 2.0, 0.0, 6.0, NO_LIMIT)
    t = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    np.testing.assert_allclose(step.speed_at(t), [15.0, 15.0, 9.0, 3.0, 0.0], rtol=0, atol=1e-12)
    # 30 m before the brake, then v^2 / (2 a)
    assert float(step.distance_at(10.0)) == pytest.approx(30.0 + 15.0**2 / 12.0, abs=1e-12)
    assert step.rest_time == pytest.approx(2.0 + 15.0 / 6.0, abs=1e-12)


def test_a_linear_ramp_loses_half_its_full_deceleration_times_the_lag():
    prof = SpeedProfile(15.0, [])
    b = BrakedProfile(prof, 1.0, 0.4, 8.0, NO_LIMIT)
    # speed lost during the ramp: 8 x 0.4 / 2 = 1.6 m/s, then 8 m/s^2 held
    assert float(b.speed_at(1.4)) == pytest.approx(15.0 - 1.6, abs=1e-12)
    assert float(b.speed_at(2.4)) == pytest.approx(15.0 - 1.6 - 8.0, abs=1e-12)
    # cubic distance during the ramp: 15 tau - (8 / 0.4) tau^3 / 6 after 15 m at 15 m/s
    for tau in (0.1, 0.3, 0.4):
        want = 15.0 * (1.0 + tau) - 20.0 * tau**3 / 6.0
        assert float(b.distance_at(1.0 + tau)) == pytest.approx(want, abs=1e-12)
    assert b.rest_time == pytest.approx(1.4 + (15.0 - 1.6) / 8.0, abs=1e-12)
    # the brake's own command is the ramp
    np.testing.assert_array_equal(
        b.commanded([0.5, 1.2, 3.0]), ramp([0.5, 1.2, 3.0], 1.0, 0.4, 8.0)
    )


def test_the_road_caps_the_total_deceleration():
    prof = SpeedProfile(15.0, [])
    capped = BrakedProfile(prof, 0.0, 0.0, 12.0, 7.0)
    assert float(capped.speed_at(1.0)) == pytest.approx(8.0, abs=1e-12)
    # a ramp of 20 m/s^3 meets a cap of 6 m/s^2 after 0.3 s: 0.9 m/s lost on the ramp, then 6
    b = BrakedProfile(prof, 1.0, 0.5, 10.0, 6.0)
    assert float(b.speed_at(1.3)) == pytest.approx(15.0 - 0.9, abs=1e-12)
    assert float(b.speed_at(1.5)) == pytest.approx(15.0 - 0.9 - 6.0 * 0.2, abs=1e-12)
    assert b.rest_time == pytest.approx(1.3 + (15.0 - 0.9) / 6.0, abs=1e-12)


def test_a_case_that_brakes_harder_than_the_cap_keeps_its_own_deceleration():
    prof = SpeedProfile(20.0, [(5.0, -8.0)])
    b = BrakedProfile(prof, 0.5, 0.2, 5.0, 6.0)
    t = np.linspace(0.0, 4.0, 41)
    np.testing.assert_allclose(b.speed_at(t), prof.speed_at(t), rtol=0, atol=1e-12)
    assert b.rest_time == pytest.approx(2.5, abs=1e-12)


# (duration [s], acceleration [m/s^2]): constant, accelerating or braking phases
phases = st.lists(
    st.tuples(
        st.floats(0.2, 3.0),
        st.one_of(st.just(0.0), st.floats(0.2, 3.0), st.floats(-6.0, -0.2)),
    ),
    max_size=4,
)
brakes = st.tuples(
    st.floats(0.0, 6.0),  # t_start
    st.one_of(st.just(0.0), st.floats(0.05, 0.8)),  # lag
    st.one_of(st.just(0.0), st.floats(0.5, 10.0)),  # full
    st.floats(2.0, 9.81),  # limit
)


def _knots(prof, b):
    """Every instant the acceleration may jump: phase starts, brake start and full, where the
    cap starts to bind, and every stop (of the case profile and of the braked one)."""
    table = prof.phase_table()
    k = [b.t_start, b.t_start + b.lag, b.rest_time, *table["t_start"]]
    if b.full > 0.0:
        k += [b.t_start + b.lag * (a + b.limit) / b.full for a in table["acceleration"]]
    for t0, v0, a in zip(table["t_start"], table["v_start"], table["acceleration"], strict=True):
        if a < 0.0:
            k.append(t0 + v0 / -a)
    pieces = b.packed()
    k += list(pieces[:, BRAKE_COLUMNS.index("t_start")] + pieces[:, BRAKE_COLUMNS.index("stop")])
    return np.array([x for x in k if math.isfinite(x)])


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 25.0), phases, brakes)
def test_braked_motion_is_continuous_decelerates_by_the_law_and_stays_at_rest(v0, ph, brake):
    t_start, lag, full, limit = brake
    prof = SpeedProfile(v0, ph)
    b = BrakedProfile(prof, t_start, lag, full, limit)
    t = np.linspace(0.0, t_start + 8.0, 2001) + 1.234e-4
    v = b.speed_at(t)
    d = b.distance_at(t)
    assert np.all(v >= 0.0) and np.all(np.diff(d) >= -1e-12)
    # continuity: no jump of speed or distance at any knot
    knots = _knots(prof, b)
    eps = 1e-9
    for k in knots:
        assert abs(float(b.speed_at(k + eps) - b.speed_at(k - eps))) < 1e-6
        assert abs(float(b.distance_at(k + eps) - b.distance_at(k - eps))) < 1e-6
    # the deceleration law away from knots while moving: dv/dt = min(a_case, max(a_case -
    # a_brake, -limit)) after the brake starts, the case's own acceleration before
    h = 1e-6
    far = np.all(np.abs(t[:, None] - knots[None, :]) > 1e-4, axis=1)
    moving = b.speed_at(t - h) > 1e-9
    a_case = prof.acceleration_at(t)
    law = np.where(
        t > t_start,
        np.minimum(a_case, np.maximum(a_case - ramp(t, t_start, lag, full), -limit)),
        a_case,
    )
    rate = (b.speed_at(t + h) - b.speed_at(t - h)) / (2 * h)
    ok = far & moving
    np.testing.assert_allclose(rate[ok], law[ok], atol=1e-4)
    # distance is the integral of speed
    drate = (b.distance_at(t + h) - b.distance_at(t - h)) / (2 * h)
    np.testing.assert_allclose(drate, v, atol=1e-4)
    # before the brake starts the case profile's own, bit for bit
    early = t[t <= t_start]
    assert np.array_equal(b.speed_at(early), prof.speed_at(early))
    assert np.array_equal(b.distance_at(early), prof.distance_at(early))
    # standstill: at rest from rest_time on (to rounding at that instant), where it stopped
    if math.isfinite(b.rest_time):
        late = np.linspace(b.rest_time, b.rest_time + 5.0, 11)
        assert np.all(b.speed_at(late) <= 1e-12)
        np.testing.assert_allclose(b.distance_at(late), b.distance_at(b.rest_time), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 25.0), phases, brakes, st.lists(st.floats(-1.0, 20.0), max_size=20))
def test_the_compiled_twin_is_the_numpy_braked_profile_bit_for_bit(v0, ph, brake, times):
    prof = SpeedProfile(v0, ph)
    b = BrakedProfile(prof, *brake)
    table = b.packed()
    assert table.shape[1] == len(BRAKE_COLUMNS)
    t = np.array([*times, *table[:, 0], b.t_start + 10.0])
    t = t[t > b.t_start]  # before the brake the case profile's own (profile_at's test)
    got = np.array([braked_at(table.reshape(-1), 0, len(table), x) for x in t]).reshape(-1, 2)
    # the same float64 operations in the same order: the same bits
    assert np.array_equal(got[:, 0], b.speed_at(t))
    assert np.array_equal(got[:, 1], b.distance_at(t))
