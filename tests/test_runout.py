"""The post-crash phase by laws and independent checks: tyre run-out against closed forms,
energy and momentum, secondary impacts (vehicle-vehicle and vehicle-obstacle), the chattering
guard, and no library run ending with the vehicles inside each other (checked with shapely)."""

from __future__ import annotations

import json
import math

import msgspec
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.case.schema import library_dir
from crashviz.case.tools import load_case, validate_file
from crashviz.core.params import RunOutParams
from crashviz.core.units import G
from crashviz.model.vehicle import Vehicle
from crashviz.sim.motion import LineSegment, PathSpec, SpeedSpec, VehicleMotion
from crashviz.sim.runout import WheelSetting, run_out, wheel_layout
from crashviz.sim.simulate import SYSTEMS, Scenario, SimParams, scenario, simulate

LIBRARY = sorted(library_dir().glob("*.toml"))


def car(name="a", **kw) -> Vehicle:
    base = dict(mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8, wheelbase=2.7,
                cog_to_front=2.2)  # fmt: skip
    base.update(kw)
    return Vehicle(name=name, **base)  # type: ignore[arg-type]


FAR = np.array([1e4, 1e4, 0.0, 0.0, 0.0, 0.0])  # a second vehicle far away, at rest


def alone(vehicle, state, wheels, mu=0.7, limit=20.0, params=None, obstacles=()):
    """Run one vehicle out (the other one parked far away)."""
    return run_out(
        (vehicle, car("far")),
        np.stack([np.asarray(state, dtype=float), FAR]),
        0.0,
        wheels=(wheels, WheelSetting.uniform("locked")),
        road_friction=mu,
        restitution=0.1,
        friction=0.3,
        penetration_time=0.03,
        obstacles=obstacles,
        limit=limit,
        params=params,
        in_contact=False,
        record=True,
    )


def energy(vehicles, ro):
    """Kinetic energy (T,) of both vehicles along a recorded run-out."""
    e = np.zeros(len(ro.t))
    for i, v in enumerate(vehicles):
        e += 0.5 * v.mass * ro.speed[:, i] ** 2 + 0.5 * v.yaw_inertia * ro.yaw_rate[:, i] ** 2
    return e


# ------------------------------------------------------------------------------------------
# Tyres: closed forms
# ------------------------------------------------------------------------------------------


def test_wheel_layout_static_loads_follow_the_cog():
    v = car(cog_to_front_axle=1.2)
    pos, load = wheel_layout(v)
    assert load.sum() == pytest.approx(v.mass * G)
    # moments of the loads about the CoG balance (static equilibrium in pitch)
    assert float((load * pos[:, 0]).sum()) == pytest.approx(0.0, abs=1e-9)
    assert pos[0, 0] == pytest.approx(1.2) and pos[2, 0] == pytest.approx(1.2 - 2.7)
    # defaults: wheelbase centred in the outline, track 0.85 of the width
    pos, _ = wheel_layout(car())
    assert pos[0, 0] == pytest.approx(2.2 - 0.5 * (4.5 - 2.7))
    assert pos[0, 1] - pos[1, 1] == pytest.approx(0.85 * 1.8)


@settings(max_examples=15, deadline=None)
@given(st.floats(3.0, 30.0), st.floats(-math.pi, math.pi), st.floats(0.3, 1.0))
def test_locked_vehicle_slides_straight_at_mu_g(v0, heading, mu):
    s0 = [0.0, 0.0, heading, v0 * math.cos(heading), v0 * math.sin(heading), 0.0]
    ro = alone(car(), s0, WheelSetting.uniform("locked"), mu=mu)
    assert ro.at_rest[0]
    dist = math.hypot(ro.rest[0, 0], ro.rest[0, 1])
    assert dist == pytest.approx(v0 * v0 / (2 * mu * G), rel=2e-3)
    # straight along the initial velocity, heading unchanged
    assert abs(-math.sin(heading) * ro.rest[0, 0] + math.cos(heading) * ro.rest[0, 1]) < 1e-6
    assert ro.rest[0, 2] == pytest.approx(heading, abs=1e-9)
    # deceleration mu g while sliding (speed linear in time)
    moving = ro.speed[:, 0] > 1.0
    slope = np.polyfit(ro.t[moving], ro.speed[moving, 0], 1)[0]
    assert -slope == pytest.approx(mu * G, rel=2e-3)
    # it stops once slower than the rest speed, within a step of the closed form (the error
    # control's step, at most the coarse step, far from any contact)
    p = RunOutParams()
    assert ro.rest_time[0] == pytest.approx(
        (v0 - p.rest_speed) / (mu * G), abs=p.coarse_step + 1e-3 * v0 / (mu * G)
    )


def test_rolling_vehicle_keeps_its_heading_with_rolling_resistance():
    heading = 0.4
    v0 = 15.0
    p = RunOutParams()
    s0 = [1.0, 2.0, heading, v0 * math.cos(heading), v0 * math.sin(heading), 0.0]
    ro = alone(car(), s0, WheelSetting.uniform("rolling"), limit=5.0)
    assert not ro.at_rest[0]
    assert np.allclose(ro.pose[:, 0, 2], heading, atol=1e-9)
    slope = np.polyfit(ro.t, ro.speed[:, 0], 1)[0]
    assert -slope == pytest.approx(p.rolling_resistance * G, rel=1e-3)
    # straight line through the start along the heading
    d = ro.pose[:, 0, :2] - np.array([1.0, 2.0])
    assert np.max(np.abs(-math.sin(heading) * d[:, 0] + math.cos(heading) * d[:, 1])) < 1e-6


def test_braked_vehicle_decelerates_at_the_commanded_deceleration():
    ro = alone(car(), [0, 0, 0, 20.0, 0, 0], WheelSetting.uniform("braked", 4.0), mu=0.8)
    assert ro.rest[0, 0] == pytest.approx(400.0 / 8.0, rel=2e-3)
    # a command beyond the grip is limited to mu g
    ro = alone(car(), [0, 0, 0, 20.0, 0, 0], WheelSetting.uniform("braked", 12.0), mu=0.5)
    assert ro.rest[0, 0] == pytest.approx(400.0 / (2 * 0.5 * G), rel=2e-3)


def test_rolling_tyres_stop_a_sideways_slide_and_keep_the_car_rolling():
    # sliding sideways at 10 m/s: the lateral tyre force (up to mu N) takes the lateral speed
    # out at mu g; the longitudinal speed is kept (rolling resistance only)
    ro = alone(car(), [0, 0, 0, 10.0, 5.0, 0], WheelSetting.uniform("rolling"), mu=0.8, limit=3)
    k = np.searchsorted(ro.t, 0.2)
    vy = np.gradient(ro.pose[:, 0, 1], ro.t)
    assert abs(vy[-1]) < 0.05
    assert (vy[2] - vy[k]) / (ro.t[k] - ro.t[2]) == pytest.approx(0.8 * G, rel=0.02)
    assert ro.speed[-1, 0] == pytest.approx(10.0 - 0.015 * G * 3, abs=0.05)


def test_spinning_locked_vehicle_against_closed_form():
    # symmetric layout (front and rear axle equally far from the CoG): pure rotation, each wheel
    # slides at w r with friction mu N: alpha = mu m G r / I
    v = car(cog_to_front_axle=1.35)
    pos, _ = wheel_layout(v)
    r = math.hypot(pos[0, 0], pos[0, 1])
    mu, w0 = 0.7, 3.0
    alpha = mu * v.mass * G * r / v.yaw_inertia
    ro = alone(v, [0, 0, 0.2, 0, 0, w0], WheelSetting.uniform("locked"), mu=mu)
    assert ro.rest[0, 2] - 0.2 == pytest.approx(w0 * w0 / (2 * alpha), rel=2e-3)
    p = RunOutParams()  # it stops once below the rest yaw rate, within a step
    assert ro.rest_time[0] == pytest.approx((w0 - p.rest_yaw_rate) / alpha, abs=p.step + 1e-4)
    assert np.hypot(*ro.rest[0, :2]) < 1e-9


def test_spinning_locked_vehicle_initial_yaw_deceleration_for_its_layout():
    # asymmetric layout: alpha0 = mu sum(N_i |r_i|) / I at the start
    v = car(cog_to_front_axle=1.1)
    pos, load = wheel_layout(v)
    mu, w0 = 0.8, 2.0
    alpha = mu * float((load * np.hypot(pos[:, 0], pos[:, 1])).sum()) / v.yaw_inertia
    ro = alone(v, [0, 0, 0, 0, 0, w0], WheelSetting.uniform("locked"), mu=mu)
    k = 5
    measured = (ro.yaw_rate[0, 0] - ro.yaw_rate[k, 0]) / (ro.t[k] - ro.t[0])
    assert measured == pytest.approx(alpha, rel=2e-3)


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-20, 20), st.floats(-20, 20), st.floats(-3, 3),
    st.sampled_from(["locked", "rolling", "braked"]), st.sampled_from(["locked", "rolling"]),
    st.floats(0.3, 1.0), st.floats(-1.0, 1.0),
)  # fmt: skip
def test_kinetic_energy_never_increases(vx, vy, w, w1, w2, mu, dy):
    # two vehicles close together with random velocities: tyres, contacts and impacts may
    # only ever take energy out
    vehicles = (car("a"), car("b", mass=1100.0, yaw_inertia=1700.0, length=4.0, width=1.7))
    state = np.array([[0, 0, 0.1, vx, vy, w], [0, 2.4 + dy, 1.2, -vy, vx, -w]])
    ro = run_out(
        vehicles, state, 0.0,
        wheels=(WheelSetting.uniform(w1, 5.0), WheelSetting.uniform(w2)),
        road_friction=mu, restitution=0.3, friction=0.5, penetration_time=0.03,
        limit=4.0, in_contact=False, record=True,
    )  # fmt: skip
    e = energy(vehicles, ro)
    assert np.all(np.diff(e) <= 1e-9 * max(e[0], 1.0))


# ------------------------------------------------------------------------------------------
# Secondary impacts
# ------------------------------------------------------------------------------------------


def _line(start, heading, speed):
    return VehicleMotion.from_specs(
        PathSpec(start, heading, [LineSegment(300.0)]), SpeedSpec(speed)
    )


def _locked(params: SimParams) -> SimParams:
    ro = msgspec.structs.replace(params.runout, wheels1="locked", wheels2="locked")
    return msgspec.structs.replace(params, runout=ro)


def glancing() -> Scenario:
    """Offset head-on: the left front corners meet (0.3 m overlap of the widths), both cars spin
    and their rears swing into each other."""
    return Scenario(
        "glancing", (car("a"), car("b")),
        (_line((-60.0, 0.0), 0.0, 15.0), _line((60.0, 1.5), math.pi, 15.0)),
        (), 0.1, 0.5, 0.8, 0.03, 4.0,
    )  # fmt: skip


def test_glancing_impact_whose_yaw_brings_the_rears_together_gives_a_second_impact():
    r = simulate(glancing(), "baseline", _locked(SimParams()))
    impacts = r.impacts()
    assert len(impacts) >= 2
    first, second = impacts[0], impacts[1]
    assert first["t"] == r.time and second["t"] > first["t"]
    assert second["kind"] == "vehicle" and second["vehicles"] == [1, 2]
    # the second contact is between the rears: behind both rear axles in the vehicle frames
    pos, heading, _ = r.runout.state_at([second["t"]])
    for i in range(2):
        c, s = math.cos(heading[0, i]), math.sin(heading[0, i])
        d = np.array(second["poi"]) - pos[0, i]
        assert c * d[0] + s * d[1] < -1.35
    # momentum is conserved in every vehicle-vehicle impact
    for imp in impacts:
        dv = np.array(imp["delta_v_vector"])
        np.testing.assert_allclose(1500.0 * dv[0] + 1500.0 * dv[1], 0.0, atol=1e-9)
    # total delta-v is the magnitude of the vector sum
    tot = np.sum([np.array(i["delta_v_vector"]) for i in impacts], axis=0)
    assert r.to_dict()["delta_v_total"] == pytest.approx(list(np.hypot(tot[:, 0], tot[:, 1])))


def test_vehicle_into_a_wall_square_on_is_the_fixed_obstacle_closed_form():
    # a locked car slides 3 m to a wall square on: speed at the wall sqrt(v0^2 - 2 mu g d);
    # a centred full impact with an immovable body gives delta-v (1 + e) v and no yaw
    v0, mu, e = 12.0, 0.7, 0.1
    front = 2.2
    wall = np.array(
        [[5.0 + front, -5.0], [6.0 + front, -5.0], [6.0 + front, 5.0], [5.0 + front, 5.0]]
    )
    ro = run_out(
        (car(), car("far")), np.stack([[0, 0, 0, v0, 0, 0], FAR]), 0.0,
        wheels=(WheelSetting.uniform("locked"), WheelSetting.uniform("locked")),
        road_friction=mu, restitution=e, friction=0.3, penetration_time=0.03,
        obstacles=(wall,), limit=5.0, in_contact=False, record=True,
    )  # fmt: skip
    assert len(ro.impacts) == 1
    imp = ro.impacts[0]
    assert imp.kind == "obstacle" and imp.vehicles == (0,) and imp.obstacle == 0
    v_touch = math.sqrt(v0 * v0 - 2 * mu * G * 5.0)
    assert imp.delta_v[0][0] == pytest.approx(-(1 + e) * v_touch, rel=2e-3)
    assert imp.delta_v[0][1] == pytest.approx(0.0, abs=1e-9)
    assert imp.delta_yaw_rate[0] == pytest.approx(0.0, abs=1e-9)
    # it bounces back and never ends up inside the wall
    car_rest = shapely.Polygon(car().outline(*ro.rest[0]))
    assert car_rest.intersection(shapely.Polygon(wall)).area <= imp.overlap_area + 1e-9


def test_persistent_contact_is_not_an_impact_per_step():
    # vehicle 1 rolls at 0.3 m/s (below the approach-speed threshold) against vehicle 2 at rest:
    # persistent contact impulses, no listed impact, and no interpenetration beyond the start
    vehicles = (car("a"), car("b"))
    state = np.array([[0.0, 0.0, 0.0, 0.3, 0.0, 0.0], [4.5 - 0.0005, 0.0, 0.0, 0.0, 0.0, 0.0]])
    ro = run_out(
        vehicles, state, 0.0,
        wheels=(WheelSetting.uniform("rolling"), WheelSetting.uniform("locked")),
        road_friction=0.8, restitution=0.1, friction=0.3, penetration_time=0.03,
        limit=3.0, in_contact=False, record=True,
    )  # fmt: skip
    assert ro.impacts == ()
    assert ro.persistent_contacts > 0
    # momentum conserved by the contact impulses
    np.testing.assert_allclose(
        vehicles[0].mass * ro.persistent_delta_v[0] + vehicles[1].mass * ro.persistent_delta_v[1],
        0.0, atol=1e-9,
    )  # fmt: skip
    a = shapely.Polygon(vehicles[0].outline(*ro.rest[0]))
    b = shapely.Polygon(vehicles[1].outline(*ro.rest[1]))
    assert a.intersection(b).area < 0.3 * 1.8 * 0.03 + 1e-6


def test_vehicles_at_rest_touching_stop_at_once():
    state = np.array([[0.0, 0.0, 0.0, 0, 0, 0], [4.5, 0.0, 0.0, 0, 0, 0]])
    ro = run_out(
        (car("a"), car("b")), state, 0.0,
        wheels=(WheelSetting.uniform("rolling"), WheelSetting.uniform("rolling")),
        road_friction=0.8, restitution=0.1, friction=0.3, penetration_time=0.03,
        limit=3.0, in_contact=True,
    )  # fmt: skip
    assert ro.impacts == () and ro.persistent_contacts == 0 and ro.t_end == 0.0


# ------------------------------------------------------------------------------------------
# The library: every run ends with the vehicles apart
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", LIBRARY, ids=[p.stem for p in LIBRARY])
def test_library_runs_end_without_interpenetration(path):
    case = load_case(path)
    sc = scenario(case)
    for system in SYSTEMS[:3]:
        r = simulate(case, system, SimParams(record=False))
        if not r.collision:
            continue
        out = [shapely.Polygon(v.outline(*r.rest[i])) for i, v in enumerate(sc.vehicles)]
        impacts = r.impacts()
        last = [i["overlap_area"] for i in impacts if i["kind"] == "vehicle"][-1]
        assert out[0].intersection(out[1]).area <= last + 1e-6, system
        for k, poly in enumerate(sc.occluders):
            hit = [i["overlap_area"] for i in impacts if i.get("obstacle") == k]
            for i in range(2):
                area = out[i].intersection(shapely.Polygon(poly)).area
                assert area <= (hit[-1] if hit else 0.0) + 1e-6, (system, k, i)
        # the JSON contract: impacts in time order, the first one is `impact`
        d = json.loads(json.dumps(r.to_dict()))
        assert d["impacts"][0]["t"] == d["time"]
        assert d["impacts"][0]["poi"] == d["impact"]["poi"]
        assert [i["t"] for i in d["impacts"]] == sorted(i["t"] for i in d["impacts"])
        for imp in d["impacts"]:
            assert set(imp) >= {"t", "kind", "vehicles", "poi", "contact_plane_angle",
                                "sliding", "delta_v"}  # fmt: skip
            assert len(imp["delta_v"]) == len(imp["vehicles"])
        assert len(d["delta_v_total"]) == 2 and len(d["rest"]) == 2


def test_case_file_wheel_settings_are_read_and_used(tmp_path):
    # [[collision.runout]] in a case file: loads, validates and sets the wheels of the run-out
    src = LIBRARY[0].read_text(encoding="utf-8")
    text = src + (
        '\n[[collision.runout]]\nwheels = "locked"\n\n'
        '[[collision.runout]]\nwheels = ["rolling", "locked", "rolling", "rolling"]\n'
    )
    path = tmp_path / "with_wheels.toml"
    path.write_text(text, encoding="utf-8")
    case = load_case(path)
    r = simulate(case, "baseline", SimParams(record=False))
    assert r.wheels is not None
    assert r.wheels[0].states == ("locked",) * 4
    assert r.wheels[1].states == ("rolling", "locked", "rolling", "rolling")
    # a braked wheel needs a deceleration: the file names the field
    bad = tmp_path / "bad.toml"
    bad.write_text(src + '\n[[collision.runout]]\nwheels = "braked"\n\n[[collision.runout]]\n')
    problems = validate_file(bad)
    assert any("collision.runout[0].deceleration" in p for p in problems)
