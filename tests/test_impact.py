"""The momentum impact model checked by physical laws and closed forms, not by snapshots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from crashviz.model.impact import VehicleState, impact, impact_batch, kinetic_energy, pdof_to_clock

# ---------------------------------------------------------------- strategies

masses = st.floats(500.0, 5000.0)
inertias = st.floats(300.0, 12000.0)
coords = st.floats(-3.0, 3.0)
speeds = st.floats(-40.0, 40.0)
yaws = st.floats(-2.0, 2.0)
angles = st.floats(-math.pi, math.pi)


@st.composite
def vehicles(draw):
    return VehicleState(
        draw(masses),
        draw(inertias),
        (draw(coords), draw(coords)),
        draw(angles),
        (draw(speeds), draw(speeds)),
        draw(yaws),
    )


RESTITUTIONS = st.floats(0.0, 1.0)
FRICTIONS = st.floats(0.0, 1.5)


@st.composite
def scenes(draw, restitution=RESTITUTIONS, friction=FRICTIONS):
    v1 = draw(vehicles())
    v2 = draw(vehicles())
    poi = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    return (
        v1,
        v2,
        dict(
            poi=poi,
            contact_plane_angle=draw(angles),
            restitution=draw(restitution),
            friction=draw(friction),
        ),
    )


def cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def momentum(vs, vels):
    return np.sum([v.mass * np.asarray(u) for v, u in zip(vs, vels, strict=True)], axis=0)


def angular_momentum(vs, vels, yaw_rates, about=(0.0, 0.0)):
    total = 0.0
    for v, u, w in zip(vs, vels, yaw_rates, strict=True):
        r = np.subtract(v.position, about)
        total += v.yaw_inertia * w + v.mass * cross(r, u)
    return total


def energy(vs, vels, yaw_rates):
    return sum(
        float(kinetic_energy(v.mass, v.yaw_inertia, u, w))
        for v, u, w in zip(vs, vels, yaw_rates, strict=True)
    )


def near_threshold(r, mu):
    """True when the sliding test |T_C| > mu N_C is too close to call in floating point."""
    t_full, n_full = r.full_tn
    return abs(abs(t_full) - mu * n_full) <= 1e-9 * (1.0 + abs(t_full) + abs(mu * n_full))


def decidable(r):
    """Away from the model's two discontinuities: which side of the plane each CoG is on
    (n1 = n2) and grazing (v_N = 0). There a rotated copy may round to the other branch."""
    (t1, n1), (t2, n2) = r.cog_tn
    vt, vn = r.rel_velocity_pre_tn
    return abs(n1 - n2) > 1e-6 and abs(vn) > 1e-6 * (1 + abs(vt))


def scale(v1, v2):
    """A magnitude for tolerances: the largest momentum / energy in the scene."""
    p = max(v1.mass * math.hypot(*v1.velocity), v2.mass * math.hypot(*v2.velocity), 1.0)
    e = max(energy([v1, v2], [v1.velocity, v2.velocity], [v1.yaw_rate, v2.yaw_rate]), 1.0)
    return p, e


# ---------------------------------------------------------------- conservation laws


@given(scenes())
def test_linear_momentum_is_conserved(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    p_scale, _ = scale(v1, v2)
    before = momentum([v1, v2], [v1.velocity, v2.velocity])
    after = momentum([v1, v2], r.velocity_post)
    assert np.allclose(before, after, atol=1e-9 * p_scale, rtol=0)


@given(scenes(), st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
def test_angular_momentum_about_any_fixed_point_is_conserved(scene, about):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    before = angular_momentum(
        [v1, v2], [v1.velocity, v2.velocity], [v1.yaw_rate, v2.yaw_rate], about
    )
    after = angular_momentum([v1, v2], r.velocity_post, r.yaw_rate_post, about)
    p_scale, _ = scale(v1, v2)
    assert after == pytest.approx(before, abs=1e-8 * p_scale * 60)


@given(scenes())
def test_energy_is_never_created_and_loss_matches_kinetic_energies(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    _, e_scale = scale(v1, v2)
    before = energy([v1, v2], [v1.velocity, v2.velocity], [v1.yaw_rate, v2.yaw_rate])
    after = energy([v1, v2], r.velocity_post, r.yaw_rate_post)
    assert after <= before + 1e-9 * e_scale
    # the reported loss (computed from POI quantities) equals the loss of kinetic energy
    assert r.energy_loss == pytest.approx(before - after, abs=1e-9 * e_scale)


@given(scenes(friction=st.floats(0.0, 0.3)))
def test_energy_never_created_in_sliding_impacts(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    assume(r.sliding)
    _, e_scale = scale(v1, v2)
    before = energy([v1, v2], [v1.velocity, v2.velocity], [v1.yaw_rate, v2.yaw_rate])
    after = energy([v1, v2], r.velocity_post, r.yaw_rate_post)
    assert after <= before + 1e-9 * e_scale


# ---------------------------------------------------------------- closed forms


@pytest.mark.parametrize("e", [0.0, 0.3, 1.0])
def test_central_collinear_impact_matches_the_closed_form(e):
    m1, m2, u1, u2 = 1500.0, 1000.0, 20.0, -5.0
    v1 = VehicleState(m1, 2500.0, (-2.0, 0.0), 0.0, (u1, 0.0), 0.0)
    v2 = VehicleState(m2, 1800.0, (2.5, 0.0), math.pi, (u2, 0.0), 0.0)
    # contact plane perpendicular to the line of centres: tangent along y
    r = impact(v1, v2, poi=(0.3, 0.0), contact_plane_angle=math.pi / 2, restitution=e, friction=0.4)
    w1 = (m1 * u1 + m2 * u2 - m2 * e * (u1 - u2)) / (m1 + m2)
    w2 = (m1 * u1 + m2 * u2 + m1 * e * (u1 - u2)) / (m1 + m2)
    assert r.velocity_post[0] == pytest.approx((w1, 0.0), abs=1e-12)
    assert r.velocity_post[1] == pytest.approx((w2, 0.0), abs=1e-12)
    assert r.yaw_rate_post == pytest.approx((0.0, 0.0), abs=1e-12)
    assert not r.sliding and not r.separating
    if e == 0.0:
        assert r.velocity_post[0][0] == pytest.approx(r.velocity_post[1][0], abs=1e-12)
    if e == 1.0:
        ke = 0.5 * m1 * u1**2 + 0.5 * m2 * u2**2
        assert r.energy_loss == pytest.approx(0.0, abs=1e-9 * ke)
    # frontal impact for vehicle 1 (12 o'clock), vehicle 2 heading pi is hit in its front too
    assert r.clock == (12, 12)


@given(scenes(friction=st.just(1e9)))
def test_full_impact_reverses_the_relative_poi_velocity_by_restitution(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    assume(not r.separating)
    e = kw["restitution"]
    vt, vn = r.rel_velocity_pre_tn
    # even mu = 1e9 slides in a grazing contact whose normal approach is ~0: then skip
    assert r.sliding == (abs(r.full_tn[0]) > kw["friction"] * r.full_tn[1])
    assume(not r.sliding)
    assert r.rel_velocity_post_tn[0] == pytest.approx(-e * vt, abs=1e-7 * (1 + abs(vt) + abs(vn)))
    assert r.rel_velocity_post_tn[1] == pytest.approx(-e * vn, abs=1e-7 * (1 + abs(vt) + abs(vn)))


@given(scenes(friction=st.floats(0.0, 0.5)))
def test_sliding_impact_stops_normal_approach_and_friction_opposes_the_slip(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    assume(r.sliding)
    vt, vn = r.rel_velocity_pre_tn
    tc, nc = r.compression_tn
    c1, c2, c3 = r.c
    mu = kw["friction"]
    assert nc > 0  # compressive
    assert abs(tc) == pytest.approx(mu * nc, rel=1e-12, abs=1e-12)
    # end of compression: normal relative velocity zero (eq 16) ...
    vn_c = vn - c3 * tc + c2 * nc
    assert vn_c == pytest.approx(0.0, abs=1e-9 * (1 + abs(vn) + abs(vt)))
    # ... and tangential slip remains, opposed by the friction impulse (never driven by it)
    vt_c = vt + c1 * tc - c3 * nc
    assert tc * vt_c <= 1e-9 * (1 + abs(tc * vt))
    # restitution acts on the normal component like in the full impact
    assert r.rel_velocity_post_tn[1] == pytest.approx(
        -kw["restitution"] * vn, abs=1e-7 * (1 + abs(vn) + abs(vt))
    )


def test_sliding_signs_worked_by_hand():
    """Two equal point-like bodies (CoGs on the normal through the POI, so c3 = 0).

    m = 1000 kg, I = 1000 kg m^2, CoGs at n = +1 and n = -1 on the normal through the POI:
    t1 = t2 = 0, n1 = 1, n2 = -1, so c1 = 2/1000 + 2/1000 = 0.004, c2 = 0.002, c3 = 0.
    Relative velocity v_T = +10 (vehicle 1 slides towards +t), v_N = -4 (approaching).
    Full impact: T_C = v_T c2 / (-c1 c2) = -10/0.004 = -2500, N_C = -v_N/c2 = 2000.
    With mu = 0.5: |T_C| = 2500 > mu N_C = 1000, so it slides; sigma = sign(T_C) = -1,
    N_C = -v_N / (c2 - sigma mu c3) = 4/0.002 = 2000, T_C = -0.5 * 2000 = -1000 (opposes +t slip).
    With e = 0: T = -1000, N = 2000 on vehicle 1: delta-v1 = (-1, +2) m/s in (t, n) and the
    yaw change of vehicle 1 is (T n1 - N t1)/I = -1000 * 1 / 1000 = -1 rad/s.
    """
    v1 = VehicleState(1000.0, 1000.0, (0.0, 1.0), 0.0, (5.0, -2.0), 0.0)
    v2 = VehicleState(1000.0, 1000.0, (0.0, -1.0), 0.0, (-5.0, 2.0), 0.0)
    r = impact(v1, v2, poi=(0.0, 0.0), contact_plane_angle=0.0, restitution=0.0, friction=0.5)
    assert r.c == pytest.approx((0.004, 0.002, 0.0))
    assert r.rel_velocity_pre_tn == pytest.approx((10.0, -4.0))
    assert r.full_tn == pytest.approx((-2500.0, 2000.0))
    assert r.sliding
    assert r.compression_tn == pytest.approx((-1000.0, 2000.0))
    assert r.delta_v[0] == pytest.approx((-1.0, 2.0))
    assert r.delta_v[1] == pytest.approx((1.0, -2.0))
    assert r.delta_omega[0] == pytest.approx(-1.0)
    assert r.delta_omega[1] == pytest.approx(-1.0)  # (-T n2 + N t2)/I = -(-1000)(-1)/1000
    # the same scene with the tangent reversed (angle + pi) gives identical physics
    r2 = impact(v1, v2, poi=(0.0, 0.0), contact_plane_angle=math.pi, restitution=0.0, friction=0.5)
    assert np.allclose(r2.delta_v, r.delta_v, atol=1e-12)


# ---------------------------------------------------------------- invariance and symmetry


def rotate(p, a, about=(0.0, 0.0)):
    c, s = math.cos(a), math.sin(a)
    x, y = p[0] - about[0], p[1] - about[1]
    return (about[0] + c * x - s * y, about[1] + s * x + c * y)


@given(scenes(), angles, st.tuples(st.floats(-100, 100), st.floats(-100, 100)))
def test_rotating_and_translating_the_scene_rotates_the_result(scene, a, shift):
    v1, v2, kw = scene

    def move(v):
        p = rotate(v.position, a)
        return VehicleState(
            v.mass, v.yaw_inertia, (p[0] + shift[0], p[1] + shift[1]), v.heading + a,
            rotate(v.velocity, a), v.yaw_rate,
        )  # fmt: skip

    r = impact(v1, v2, **kw)
    assume(decidable(r))
    p = rotate(kw["poi"], a)
    kw2 = dict(
        kw,
        poi=(p[0] + shift[0], p[1] + shift[1]),
        contact_plane_angle=kw["contact_plane_angle"] + a,
    )
    r2 = impact(move(v1), move(v2), **kw2)
    tol = 1e-7 * (1 + max(abs(x) for x in (*v1.velocity, *v2.velocity)))
    assert r2.sliding == r.sliding or near_threshold(r, kw["friction"])
    for i in range(2):
        assert np.allclose(r2.delta_v[i], rotate(r.delta_v[i], a), atol=tol)
        assert r2.delta_omega[i] == pytest.approx(r.delta_omega[i], abs=tol)
        if not r.separating and r.delta_v_abs[i] > 1e-6:
            d = (r2.pdof_deg[i] - r.pdof_deg[i] + 180) % 360 - 180
            assert abs(d) < 1e-6


@given(scenes())
def test_swapping_vehicles_swaps_results_and_negates_the_impulse(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    assume(decidable(r))
    s = impact(v2, v1, **kw)
    tol = 1e-9 * (1 + max(abs(x) for x in (*v1.velocity, *v2.velocity)))
    assert s.separating == r.separating
    assert np.allclose(s.delta_v[0], r.delta_v[1], atol=tol)
    assert np.allclose(s.delta_v[1], r.delta_v[0], atol=tol)
    assert s.delta_omega == pytest.approx(r.delta_omega[::-1], abs=tol)
    assert np.allclose(
        s.impulse, -np.asarray(r.impulse), atol=1e-9 * (1 + abs(r.impulse[0]) + abs(r.impulse[1]))
    )


@given(scenes())
def test_result_does_not_depend_on_tangent_direction(scene):
    v1, v2, kw = scene
    r = impact(v1, v2, **kw)
    assume(decidable(r))
    s = impact(v1, v2, **dict(kw, contact_plane_angle=kw["contact_plane_angle"] + math.pi))
    tol = 1e-9 * (1 + max(abs(x) for x in (*v1.velocity, *v2.velocity)))
    assert s.sliding == r.sliding or near_threshold(r, kw["friction"])
    assert s.separating == r.separating
    assert np.allclose(s.delta_v, r.delta_v, atol=tol)
    assert np.allclose(
        s.impulse, r.impulse, atol=1e-9 * (1 + abs(r.impulse[0]) + abs(r.impulse[1]))
    )


# ---------------------------------------------------------------- branches and limits


@given(scenes(friction=st.just(0.0)), st.floats(0.0, 1.0))
def test_results_are_continuous_as_friction_crosses_the_sliding_threshold(scene, _unused):
    v1, v2, kw = scene
    r0 = impact(v1, v2, **kw)
    assume(not r0.separating)
    t_full, n_full = r0.full_tn
    assume(n_full > 1e-6 and abs(t_full) > 1e-6)
    mu_star = abs(t_full) / n_full
    assume(mu_star < 50)
    # A grazing approach (normal approach speed ~1e-12 of the sliding speed) is continuous too,
    # but its transition is only resolved by friction steps below 1e-13: leave it out.
    v_t, v_n = r0.rel_velocity_pre_tn
    assume(abs(v_n) > 1e-6 * (1.0 + abs(v_t)))

    def gap(eps: float) -> float:
        below = impact(v1, v2, **dict(kw, friction=mu_star * (1 - eps)))
        above = impact(v1, v2, **dict(kw, friction=mu_star * (1 + eps)))
        assert below.sliding and not above.sliding
        return max(
            float(np.max(np.abs(np.subtract(below.delta_v, above.delta_v)))),
            float(np.max(np.abs(np.subtract(below.delta_omega, above.delta_omega)))),
        )

    r = impact(v1, v2, **dict(kw, friction=mu_star))
    tol = 1e-5 * (1 + max(r.delta_v_abs))
    # Continuous: the jump across mu* vanishes with the step. Near c2 = sigma mu c3 the sliding
    # branch is steep (N_C = -v_N / (c2 - sigma mu c3)), so a 1e-9 step can still move delta-v
    # by more than tol; then a 1000 x smaller step must shrink the jump about 1000 x.
    g = gap(1e-9)
    assert g <= tol or gap(1e-12) <= max(1e-2 * g, 1e-3 * tol)


@given(scenes(), st.floats(0.0, 2.0 * math.pi))
def test_fixed_obstacle_is_the_limit_of_a_very_heavy_very_inert_vehicle(scene, heading):
    v1, v2, kw = scene
    wall = VehicleState.fixed(v2.position, heading)
    heavy = VehicleState(1e13, 1e15, v2.position, heading, (0.0, 0.0), 0.0)
    r_wall = impact(v1, wall, **kw)
    r_heavy = impact(v1, heavy, **kw)
    assert r_wall.separating == r_heavy.separating
    tol = 1e-6 * (1 + math.hypot(*v1.velocity) + abs(v1.yaw_rate))
    assert np.allclose(r_wall.delta_v[0], r_heavy.delta_v[0], atol=tol)
    assert r_wall.delta_omega[0] == pytest.approx(r_heavy.delta_omega[0], abs=tol)
    assert r_wall.delta_v[1] == (0.0, 0.0) and r_wall.delta_omega[1] == 0.0
    assert r_wall.velocity_post[1] == (0.0, 0.0)


def test_head_on_into_a_wall_with_restitution_bounces_back():
    car = VehicleState(1200.0, 1800.0, (-2.0, 0.0), 0.0, (10.0, 0.0), 0.0)
    wall = VehicleState.fixed((1.0, 0.0))
    r = impact(
        car, wall, poi=(0.0, 0.0), contact_plane_angle=math.pi / 2, restitution=0.2, friction=0.5
    )
    assert r.velocity_post[0] == pytest.approx((-2.0, 0.0))
    assert r.energy_loss == pytest.approx(0.5 * 1200 * (100 - 4))
    assert r.clock[0] == 12


def poi_velocity(v, poi):
    """Ground-frame velocity of the material point of v at the POI: v_cog + w x (poi - cog)."""
    rx, ry = poi[0] - v.position[0], poi[1] - v.position[1]
    return (v.velocity[0] - v.yaw_rate * ry, v.velocity[1] + v.yaw_rate * rx)


@given(scenes())
def test_contacts_separating_along_the_normal_exchange_no_momentum(scene):
    v1, v2, kw = scene
    # independent of the model: which side of the plane vehicle 1 is on, and the POI velocities
    a = kw["contact_plane_angle"]
    n = (-math.sin(a), math.cos(a))
    side = (v1.position[0] - v2.position[0]) * n[0] + (v1.position[1] - v2.position[1]) * n[1]
    u1, u2 = poi_velocity(v1, kw["poi"]), poi_velocity(v2, kw["poi"])
    closing = -math.copysign(1.0, side) * ((u1[0] - u2[0]) * n[0] + (u1[1] - u2[1]) * n[1])
    assume(abs(side) > 1e-6 and abs(closing) > 1e-6)
    r = impact(v1, v2, **kw)
    assert r.separating == (closing < 0)
    if closing < 0:
        assert r.impulse == (0.0, 0.0) and r.impulse_tn == (0.0, 0.0)
        assert r.velocity_post == (tuple(v1.velocity), tuple(v2.velocity))
        assert r.energy_loss == 0.0
        assert math.isnan(r.pdof_deg[0]) and r.clock == (0, 0)
    else:
        assert r.impulse_tn[1] > 0  # compressive along the oriented normal


def test_receding_vehicles_are_reported_as_separating():
    v1 = VehicleState(1500.0, 2500.0, (-2.0, 0.0), 0.0, (-3.0, 0.0), 0.0)
    v2 = VehicleState(1500.0, 2500.0, (2.0, 0.0), 0.0, (3.0, 0.0), 0.0)
    r = impact(
        v1, v2, poi=(0.0, 0.0), contact_plane_angle=math.pi / 2, restitution=0.1, friction=0.5
    )
    assert r.separating and r.delta_v_abs == (0.0, 0.0)


def test_pdof_and_clock_for_side_and_rear_impacts():
    # vehicle 2 (heading +y) strikes vehicle 1 (heading +x) on its left side
    v1 = VehicleState(1500.0, 2500.0, (0.0, 0.0), 0.0, (0.0, 0.0), 0.0)
    v2 = VehicleState(1500.0, 2500.0, (0.0, 3.0), -math.pi / 2, (0.0, -10.0), 0.0)
    r = impact(v1, v2, poi=(0.0, 0.9), contact_plane_angle=0.0, restitution=0.1, friction=0.5)
    assert r.pdof_deg[0] == pytest.approx(90.0)
    assert r.clock == (9, 12)
    assert pdof_to_clock(-90.0) == 3 and pdof_to_clock(180.0) == 6 and pdof_to_clock(15.1) == 11


# ---------------------------------------------------------------- batch path


def test_batch_equals_scalar_elementwise():
    rng = np.random.default_rng(7)
    b = 400
    mass = rng.uniform(800, 2500, (b, 2))
    inertia = rng.uniform(1000, 4000, (b, 2))
    mass[::17, 1] = np.inf  # some fixed obstacles
    inertia[::17, 1] = np.inf
    pos = rng.normal(0, 2, (b, 2, 2))
    heading = rng.uniform(-3, 3, (b, 2))
    vel = rng.normal(0, 15, (b, 2, 2))
    vel[::17, 1] = 0.0
    w = rng.normal(0, 0.5, (b, 2))
    w[::17, 1] = 0.0
    poi = rng.normal(0, 1, (b, 2))
    ang = rng.uniform(-3, 3, b)
    e = rng.uniform(0, 1, b)
    mu = rng.uniform(0, 1, b)
    res = impact_batch(mass=mass, yaw_inertia=inertia, position=pos, velocity=vel, yaw_rate=w,
                       poi=poi, contact_plane_angle=ang, restitution=e, friction=mu, details=True)  # fmt: skip
    assert res.sliding.any() and (~res.sliding).any() and res.separating.any()
    pd = res.pdof_deg(heading)
    for i in range(b):
        vs = [
            VehicleState(
                mass[i, k],
                inertia[i, k],
                tuple(pos[i, k]),
                heading[i, k],
                tuple(vel[i, k]),
                w[i, k],
            )
            for k in range(2)
        ]
        r = impact(
            vs[0],
            vs[1],
            poi=tuple(poi[i]),
            contact_plane_angle=ang[i],
            restitution=e[i],
            friction=mu[i],
        )
        assert res.sliding[i] == r.sliding and res.separating[i] == r.separating
        assert np.array_equal(res.delta_v[i], np.asarray(r.delta_v))
        assert np.array_equal(res.yaw_rate_post[i], np.asarray(r.yaw_rate_post))
        assert np.array_equal(res.c[i], np.asarray(r.c))
        assert np.array_equal(res.compression_tn[i], np.asarray(r.compression_tn))
        assert res.energy_loss[i] == r.energy_loss
        assert np.allclose(pd[i], r.pdof_deg, equal_nan=True, atol=1e-9)
