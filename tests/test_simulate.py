"""Forward simulation: baseline reproduces the library, brake timing and shape, occlusion,
avoidance with closed-form stopping, run-out laws, determinism, settings and CLI errors."""

from __future__ import annotations

import dataclasses
import json
import math

import msgspec
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.case.schema import library_dir
from crashviz.case.tools import case_impact, load_case
from crashviz.core.units import G
from crashviz.model.vehicle import Vehicle
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.cms import CMSParams, time_to_collision
from crashviz.sim.motion import LineSegment, PathSpec, SpeedProfile, SpeedSpec, VehicleMotion
from crashviz.sim.result import EVENT_KINDS
from crashviz.sim.sensor import SensorParams
from crashviz.sim.simulate import (
    SYSTEMS,
    Scenario,
    SimParams,
    params_from_mapping,
    simulate,
    simulate_many,
    trajectory_arrays,
)

LIBRARY = sorted(library_dir().glob("*.toml"))
FAST = SimParams(record=False)


def _events(r, kind):
    return [e for e in r.events if e.kind == kind]


# ------------------------------------------------------------------------------------------
# Synthetic scenarios (closed forms are easy on straight lines at constant speed)
# ------------------------------------------------------------------------------------------


def straight(name, start, heading, speed, length=4.5, width=1.8, cog_to_front=2.0):
    path = PathSpec(start, heading, [LineSegment(300.0)])
    vehicle = Vehicle(name=name, mass=1500.0, yaw_inertia=2500.0, length=length, width=width,
                      wheelbase=2.7, cog_to_front=cog_to_front)  # fmt: skip
    return vehicle, VehicleMotion.from_specs(path, SpeedSpec(speed))


def crossing(v1=14.0, v2=12.5, y2=-70.0, occluders=(), mu=0.8, collision_time=6.0):
    """Vehicle 1 drives +x along y = 0 from x = -80, vehicle 2 drives +y along x = 0."""
    (a, ma), (b, mb) = (
        straight("a", (-80.0, 0.0), 0.0, v1),
        straight("b", (0.0, y2), math.pi / 2, v2),
    )
    return Scenario(
        "crossing",
        (a, b),
        (ma, mb),
        tuple(np.asarray(o, dtype=float) for o in occluders),
        0.1, 0.4, mu, 0.03, collision_time,
    )  # fmt: skip


def test_baseline_crossing_first_contact_is_closed_form():
    # vehicle 1's front (x = -80 + 2 + 14 t) reaches vehicle 2's left side (x = -0.9) while
    # vehicle 2 covers y = 0: t = 77.1 / 14
    r = simulate(crossing(), "baseline", FAST)
    assert r.collision
    assert r.first_contact_time == pytest.approx(77.1 / 14.0, abs=1e-9)
    assert r.time == pytest.approx(r.first_contact_time + 0.03, abs=1e-12)
    assert r.impact_speeds == pytest.approx((14.0, 12.5))
    # momentum is conserved through the impact (equal masses: equal and opposite delta-v)
    dv = np.array(r.impact.delta_v)
    np.testing.assert_allclose(dv[0], -dv[1], atol=1e-9)


def test_contact_shorter_than_a_frame_is_found():
    # vehicle 1's front-left corner clips vehicle 2's rear-right corner for about 3 ms, strictly
    # between two 10 ms frames; the swept-TTC guard must find it, at the closed-form time
    from crashviz.sim.cms import contact_interval

    y2 = -65.47475
    sc = crossing(y2=y2)
    o1 = sc.vehicles[0].outline(-80.0, 0.0, 0.0)
    o2 = sc.vehicles[1].outline(0.0, y2, math.pi / 2)
    enter, leave = (
        float(x) for x in contact_interval(o1, np.array([14.0, 0.0]), o2, np.array([0.0, 12.5]))
    )
    assert 0.0 < leave - enter < 0.004
    assert math.floor(leave / 0.01) < enter / 0.01  # no frame inside the contact
    r = simulate(sc, "baseline", FAST)
    assert r.collision
    assert r.first_contact_time == pytest.approx(enter, abs=1e-9)
    # 30 ms later the corners are apart again: no overlap for the geometric rule, no impulse
    assert r.impact is None and not r.contact.contact
    assert r.to_dict()["impact"] is None


def test_a_motion_the_compiled_kinematics_cannot_pack_is_refused():
    # every stage runs the compiled motion (there is no numpy path): a motion object that is not
    # a path with a speed profile is refused with a message naming its type, not simulated
    class Drifting:
        def state_at(self, t):
            t = np.asarray(t, dtype=float)
            z = np.zeros_like(t)
            return t, z, z, z + 1.0, z, z

    sc = crossing()
    with pytest.raises(TypeError, match="Drifting"):
        simulate(dataclasses.replace(sc, motions=(Drifting(), sc.motions[1])), "baseline", FAST)


def test_no_conflict_means_no_collision():
    sc = crossing(y2=-300.0)  # vehicle 2 arrives far too late
    for system in SYSTEMS:
        r = simulate(sc, system, FAST)
        assert not r.collision and r.impact is None and r.time is None
        assert not _events(r, "collision")


def test_trigger_is_first_frame_with_ttc_below_threshold():
    # no occluder: both vehicles see each other; for constant-velocity straight motion the
    # simulation's TTC is the closed-form swept TTC of the outlines, so the trigger frame is
    # the first frame where that TTC < 1.8 s
    sc = crossing()
    r = simulate(sc, "cms-1", FAST)
    t = np.arange(0.0, 10.0, 0.01)
    x1, x2 = -80.0 + 14.0 * t, np.zeros_like(t)
    y1, y2 = np.zeros_like(t), -70.0 + 12.5 * t
    a = sc.vehicles[0].outline(x1, y1, np.zeros_like(t))
    b = sc.vehicles[1].outline(x2, y2, np.full_like(t, math.pi / 2))
    ttc = time_to_collision(a, np.array([14.0, 0.0]), b, np.array([0.0, 12.5]))
    k = int(np.argmax(ttc < 1.8))
    assert r.trigger_time == pytest.approx(t[k], abs=1e-9)


def test_brake_onset_is_trigger_plus_latency_and_full_after_lag():
    for latency, lag in [(0.1, 0.26), (0.3, 0.5), (0.0, 0.2)]:
        p = SimParams(record=False, cms=CMSParams(latency=latency, lag=lag))
        r = simulate(crossing(), "cms-1", p)
        (trig,) = _events(r, "triggered")
        (start,) = _events(r, "brake_start")
        (full,) = _events(r, "brake_full")
        assert start.t == pytest.approx(trig.t + latency, abs=1e-12)
        assert full.t == pytest.approx(start.t + lag, abs=1e-12)
        assert trig.vehicle == start.vehicle == full.vehicle == 1


def test_brake_build_up_shape_and_avoided_stop_position():
    # vehicle 1 equipped; vehicle 2 fast enough to be on collision course but the CMS stops
    # vehicle 1 before the junction: speed during the ramp is v0 - a t^2 / (2 lag), then linear;
    # stopping point closed form
    sc = crossing(v1=10.0, v2=8.0, y2=-62.0, mu=1.0, collision_time=7.7)
    p = SimParams(cms=CMSParams(latency=0.1, lag=0.3, deceleration=8.0))
    r = simulate(sc, "cms-1", p)
    assert r.trigger_time is not None
    assert not r.collision, "the CMS should avoid this slow crossing"
    tr = r.trajectory
    ts = r.trigger_time + 0.1
    tf = ts + 0.3
    a = 8.0
    t = tr.t[tr.phase == 0]
    v = tr.speed[tr.phase == 0, 0]
    ramp = (t > ts) & (t < tf)
    after = t >= tf
    np.testing.assert_allclose(v[t <= ts], 10.0, atol=1e-12)
    np.testing.assert_allclose(v[ramp], 10.0 - a * (t[ramp] - ts) ** 2 / (2 * 0.3), atol=1e-9)
    v_after = np.maximum(10.0 - a * 0.3 / 2 - a * (t[after] - tf), 0.0)
    np.testing.assert_allclose(v[after], v_after, atol=1e-9)
    # brake signal: 0, linear ramp, full
    b = tr.brake[tr.phase == 0]
    np.testing.assert_allclose(b[ramp], a * (t[ramp] - ts) / 0.3, atol=1e-9)
    assert np.all(b[t < ts] == 0.0) and np.all(b[after] == a)
    # stopping distance: ramp distance v0 lag - a lag^2 / 6, then v1^2 / (2 a)
    v1 = 10.0 - a * 0.3 / 2
    x_stop = -80.0 + 10.0 * ts + 10.0 * 0.3 - a * 0.3**2 / 6 + v1**2 / (2 * a)
    assert r.rest[0][0] == pytest.approx(x_stop, abs=1e-9)
    (rest,) = _events(r, "rest")
    assert rest.vehicle == 1
    assert rest.t == pytest.approx(tf + v1 / a, abs=1e-9)


def test_brake_limited_by_road_friction():
    sc = crossing(v1=10.0, v2=8.0, y2=-62.0, mu=0.3, collision_time=7.7)
    r = simulate(sc, "cms-1", SimParams(cms=CMSParams(latency=0.1, lag=0.0)))
    tr = r.trajectory
    ts = r.trigger_time + 0.1
    t, v = tr.t[tr.phase == 0], tr.speed[tr.phase == 0, 0]
    sel = (t > ts) & (v > 0)
    np.testing.assert_allclose(v[sel], 10.0 - 0.3 * G * (t[sel] - ts), atol=1e-9)


def test_occluded_vehicle_is_detected_only_when_it_emerges():
    # a building at the corner hides vehicle 2 from vehicle 1 until it nears the junction
    building = [[-30.0, -40.0], [-4.0, -40.0], [-4.0, -4.0], [-30.0, -4.0]]
    sc_open = crossing()
    sc_occ = crossing(occluders=[building])
    r_open = simulate(sc_open, "cms-1", FAST)
    r_occ = simulate(sc_occ, "cms-1", SimParams())
    first_open = _events(r_open, "detected")[0].t
    det = _events(r_occ, "detected")
    assert first_open == 0.0
    # independent line-of-sight check with shapely: at the frame of the first detection after
    # the building hid vehicle 2, some ray reaches vehicle 2 without crossing the building;
    # one frame earlier none does
    tr = r_occ.trajectory
    late = [e.t for e in det if e.t > 1.0]
    assert late, "vehicle 2 must re-emerge from behind the building"
    k = int(np.argmin(np.abs(tr.t - late[0])))
    bld = shapely.Polygon(building)

    def visible(k):
        o = tr.ray_origin[tr.sensor_frame[k]]
        x, y, h = tr.pose[k, 1]
        car = shapely.Polygon(sc_occ.vehicles[1].outline(x, y, h))
        ang = r_occ.trajectory.ray_end[tr.sensor_frame[k]] - o
        for d in ang:
            end = o + d / np.linalg.norm(d) * 150.0
            ray = shapely.LineString([o, end])
            hit_car = ray.intersection(car.exterior)
            if hit_car.is_empty:
                continue
            d_car = shapely.Point(o).distance(hit_car)
            hit_b = ray.intersection(bld.exterior)
            if hit_b.is_empty or shapely.Point(o).distance(hit_b) > d_car:
                return True
        return False

    assert visible(k)
    assert not visible(k - 1)
    assert tr.detected[tr.sensor_frame[k]] and not tr.detected[tr.sensor_frame[k - 1]]
    # hidden meanwhile: the CMS cannot trigger before it sees the vehicle again
    assert r_occ.trigger_time >= late[0]


def _sees_other(sc, tr, k, building):
    """Independent line-of-sight check with shapely: some ray of frame k reaches vehicle 2
    before it crosses the building (rays re-cast to 150 m along their recorded directions)."""
    o = tr.ray_origin[tr.sensor_frame[k]]
    car = shapely.Polygon(sc.vehicles[1].outline(*tr.pose[k, 1]))
    bld = shapely.Polygon(building)
    for d in tr.ray_end[tr.sensor_frame[k]] - o:
        ray = shapely.LineString([o, o + d / np.linalg.norm(d) * 150.0])
        hit_car = ray.intersection(car.exterior)
        if hit_car.is_empty:
            continue
        hit_b = ray.intersection(bld.exterior)
        d_car = shapely.Point(o).distance(hit_car)
        if hit_b.is_empty or shapely.Point(o).distance(hit_b) > d_car:
            return True
    return False


def test_lost_events_mark_where_the_occluder_hides_the_other_vehicle():
    # seen at the start, hidden by the corner building, seen again: detected, lost, detected
    building = [[-30.0, -40.0], [-4.0, -40.0], [-4.0, -4.0], [-30.0, -4.0]]
    sc = crossing(occluders=[building])
    r = simulate(sc, "cms-1", SimParams())
    seen = [e for e in r.events if e.kind in ("detected", "lost")]
    assert [e.kind for e in seen][:3] == ["detected", "lost", "detected"]
    # the log alternates (a vehicle is lost only after it was seen) and concerns vehicle 1
    assert all(a.kind != b.kind for a, b in zip(seen, seen[1:], strict=False))
    assert {e.vehicle for e in seen} == {1}
    tr = r.trajectory
    for e in _events(r, "lost"):
        k = int(np.argmin(np.abs(tr.t - e.t)))
        assert tr.t[k] == pytest.approx(e.t)
        assert not tr.detected[tr.sensor_frame[k]] and tr.detected[tr.sensor_frame[k - 1]]
        assert _sees_other(sc, tr, k - 1, building) and not _sees_other(sc, tr, k, building)
    # without the building nothing is ever lost before the trigger
    assert not _events(simulate(crossing(), "cms-1", FAST), "lost")


def test_only_detected_objects_trigger_the_cms():
    # a sensor pointing backwards never sees vehicle 2: no trigger, same crash as the baseline
    p = SimParams(record=False, sensor=SensorParams(yaw_deg=180.0))
    r = simulate(crossing(), "cms-1", p)
    base = simulate(crossing(), "baseline", FAST)
    assert r.trigger_time is None and not _events(r, "detected")
    assert r.collision and r.impact.delta_v_abs == base.impact.delta_v_abs


# ------------------------------------------------------------------------------------------
# Braked profile against an independent numerical integration
# ------------------------------------------------------------------------------------------


def _integrate(profile, t_start, lag, full, limit, t_end, h=1e-4):
    """Reference: explicit small-step integration of the defining ODE."""
    table = profile.phase_table()
    v = float(profile.speed_at(t_start))
    d = float(profile.distance_at(t_start))
    ts = [t_start]
    vs = [v]
    ds = [d]
    t = t_start
    while t < t_end - 1e-12:
        tm = t + 0.5 * h
        j = int(np.searchsorted(table["t_start"], tm, side="right") - 1)
        a_n = float(table["acceleration"][j])
        brk = full * min(max((tm - t_start) / lag, 0.0), 1.0) if lag > 0 else full
        a = min(a_n, max(a_n - brk, -limit))
        if v <= 0.0 and a <= 0.0:
            a = 0.0
        v_new = max(v + a * h, 0.0)
        d += 0.5 * (v + v_new) * h
        v = v_new
        t += h
        ts.append(t)
        vs.append(v)
        ds.append(d)
    return np.array(ts), np.array(vs), np.array(ds)


phase = st.tuples(st.floats(0.2, 2.0), st.floats(-6.0, 3.0))


@settings(max_examples=15, deadline=None)
@given(
    st.floats(2.0, 20.0),
    st.lists(phase, max_size=3),
    st.floats(0.5, 4.0),
    st.floats(0.0, 0.6),
    st.floats(2.0, 9.0),
    st.floats(0.2, 1.0),
)
def test_braked_profile_matches_numerical_integration(v0, phases, t_start, lag, decel, mu):
    prof = SpeedProfile(v0, phases)
    full = min(decel, mu * G)
    b = BrakedProfile(prof, t_start, lag, full, mu * G)
    ts, vs, ds = _integrate(prof, t_start, lag, full, mu * G, t_start + 4.0)
    np.testing.assert_allclose(b.speed_at(ts), vs, atol=2e-3)
    np.testing.assert_allclose(b.distance_at(ts), ds, atol=2e-3)
    # before the brake starts the profile is the case's own, bit for bit
    early = np.linspace(0.0, t_start, 7)
    assert np.array_equal(b.speed_at(early), prof.speed_at(early))
    assert np.array_equal(b.distance_at(early), prof.distance_at(early))
    # braking never makes the vehicle faster or further along than the case motion
    assert np.all(b.speed_at(ts) <= prof.speed_at(ts) + 1e-12)
    assert np.all(b.distance_at(ts) <= prof.distance_at(ts) + 1e-9)


# ------------------------------------------------------------------------------------------
# Run-out
# ------------------------------------------------------------------------------------------


# The run-out's laws are in tests/test_runout.py.


# ------------------------------------------------------------------------------------------
# The library
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", LIBRARY, ids=[p.stem for p in LIBRARY])
def test_baseline_reproduces_library_case(path):
    case = load_case(path)
    manual = case.collision.contact.rule == "manual"
    # contact mode rule: the geometric rule at the configuration the simulation finds
    r = simulate(case, "baseline", msgspec.structs.replace(FAST, contact="rule"))
    ref = case_impact(case, rule="geometric")
    assert r.collision and r.contact_source == "rule"
    assert r.first_contact_time == pytest.approx(case.collision.first_contact_time, abs=1e-9)
    assert r.time == pytest.approx(case.collision.time, abs=1e-9)
    np.testing.assert_allclose(r.impact.delta_v_abs, ref.delta_v_abs, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.array(r.impact.delta_v), np.array(ref.delta_v), atol=1e-6)
    # auto (the default) and case: the baseline's poses are the case's configuration, so a
    # manual case's recorded POI and plane apply (a geometric case has only the rule)
    own = case_impact(case, rule="case")
    for mode in ("auto", "case"):
        r = simulate(case, "baseline", msgspec.structs.replace(FAST, contact=mode))
        assert r.contact_source == ("case" if manual else "rule")
        np.testing.assert_allclose(r.impact.delta_v_abs, own.delta_v_abs, rtol=0, atol=1e-6)
        assert tuple(r.contact.poi) == pytest.approx(tuple(own.poi), abs=1e-9)


def test_library_is_present():
    assert len(LIBRARY) >= 10, f"expected the case library in {library_dir()}"


@pytest.mark.parametrize("path", LIBRARY[::4], ids=[p.stem for p in LIBRARY[::4]])
def test_library_cms_runs_have_consistent_event_logs(path):
    case = load_case(path)
    base = simulate(case, "baseline", FAST)
    lat, lag = CMSParams().latency, CMSParams().lag
    for system in ("cms-1", "cms-2"):
        r = simulate(case, system, FAST)
        kinds = [e.kind for e in r.events]
        assert set(kinds) <= set(EVENT_KINDS)
        times = [e.t for e in r.events]
        assert times == sorted(times)
        # one collision event per impact between the vehicles (the first and any secondary)
        n_vv = sum(i["kind"] == "vehicle" for i in r.impacts())
        assert kinds.count("collision") == sum(i["kind"] == "obstacle" for i in r.impacts()) + n_vv
        assert (n_vv > 0) == r.collision
        if r.trigger_time is not None:
            (trig,) = _events(r, "triggered")
            assert any(e.t <= trig.t for e in _events(r, "detected"))
            for e in _events(r, "brake_start"):
                assert e.t == pytest.approx(trig.t + lat, abs=1e-12)
            for e in _events(r, "brake_full"):
                assert e.t == pytest.approx(trig.t + lat + lag, abs=1e-12)
        else:
            # never triggered: the run is the baseline
            assert r.collision and r.impact.delta_v_abs == base.impact.delta_v_abs
        if r.collision:
            # a rest event after the collision for exactly the vehicles that came to rest
            rests = [e for e in _events(r, "rest") if e.t >= r.time]
            assert sorted(e.vehicle for e in rests) == [
                i + 1 for i in range(2) if r.runout.at_rest[i]
            ]


def test_determinism_bit_identical():
    case = load_case(LIBRARY[0]) if LIBRARY else None
    sc = case if case is not None else crossing()
    a = simulate(sc, "cms-1", SimParams())
    b = simulate(sc, "cms-1", SimParams())
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
    ta, tb = trajectory_arrays(a), trajectory_arrays(b)
    for k in ta:
        assert np.array_equal(ta[k], tb[k], equal_nan=True), k


def test_simulate_many_matches_single_runs():
    jobs = [(crossing(), s, None) for s in SYSTEMS]
    many = simulate_many(jobs)
    for (sc, s, _), r in zip(jobs, many, strict=True):
        one = simulate(sc, s, FAST)
        assert json.dumps(r.to_dict()) == json.dumps(one.to_dict())


# ------------------------------------------------------------------------------------------
# Settings and CLI
# ------------------------------------------------------------------------------------------


def test_settings_table_overlay_and_errors():
    p = params_from_mapping(
        {"dt": 0.005, "cms": {"latency": 0.2}, "sensor": {"rays": 31, "opening_deg": 90}}
    )
    assert p.dt == 0.005 and p.cms.latency == 0.2 and p.sensor.rays == 31
    assert p.sensor.opening == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match=r"x.toml: simulation.cms.lag: must be"):
        params_from_mapping({"cms": {"lag": -1.0}}, where="x.toml: simulation")
    with pytest.raises(ValueError, match=r"simulation.bogus: unknown key"):
        params_from_mapping({"bogus": 1})
    with pytest.raises(ValueError, match=r"simulation.dt: must be > 0"):
        params_from_mapping({"dt": 0.0})
    with pytest.raises(ValueError, match=r"simulation.sensor.rays: must be an integer"):
        params_from_mapping({"sensor": {"rays": 1.5}})


def test_cli_json_contract_and_trajectory(tmp_path, capsys):
    from crashviz.cli.main import main

    if not LIBRARY:
        pytest.skip("no library")
    out = tmp_path / "traj.json"
    assert main(["simulate", str(LIBRARY[0]), "--system", "cms-1", "--json",
                 "--trajectory", str(out)]) == 0  # fmt: skip
    doc = json.loads(capsys.readouterr().out)
    for key in ("case", "system", "collision", "time", "impact", "impact_speeds", "events", "rest"):
        assert key in doc
    assert doc["system"] == "cms-1" and len(doc["rest"]) == 2
    assert all(set(e) == {"t", "kind", "vehicle"} for e in doc["events"])
    if doc["collision"]:
        for key in ("poi", "contact_plane_angle", "overlap_area", "vehicles"):
            assert key in doc["impact"]
    traj = json.loads(out.read_text())
    n = len(traj["t"])
    assert len(traj["pose"]) == n and len(traj["sensor_frame"]) == n
    assert len(traj["ray_end"]) == len(traj["ray_hit"]) > 0


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from crashviz.cli.main import main

    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err
    if LIBRARY:
        assert main(["simulate", str(LIBRARY[0]), "--latency", "-1"]) == 2
        assert "latency" in capsys.readouterr().err
        bad = tmp_path / "s.toml"
        bad.write_text("[simulation]\ndt = -1\n")
        assert main(["simulate", str(LIBRARY[0]), "--settings", str(bad)]) == 2
        assert "s.toml: simulation.dt" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------
# Laws: vehicle-swap symmetry and frame invariance
# ------------------------------------------------------------------------------------------


def _swap(sc: Scenario) -> Scenario:
    from dataclasses import replace

    cc = sc.case_contact
    if cc is not None:  # the recorded configuration is swapped with the vehicles
        cc = replace(cc, poses=(cc.poses[1], cc.poses[0]))
    return replace(
        sc,
        vehicles=(sc.vehicles[1], sc.vehicles[0]),
        motions=(sc.motions[1], sc.motions[0]),
        case_contact=cc,
    )


def _moved(sc: Scenario, phi: float, dx: float, dy: float) -> Scenario:
    """The scenario rotated by phi about the origin and then shifted by (dx, dy)."""
    from dataclasses import replace

    import msgspec

    c, s = math.cos(phi), math.sin(phi)

    def pt(p):
        return (c * p[0] - s * p[1] + dx, s * p[0] + c * p[1] + dy)

    motions = []
    for m in sc.motions:
        spec = m.path.spec
        path = msgspec.structs.replace(spec, start=pt(spec.start), heading=spec.heading + phi)
        from crashviz.sim.motion import Path

        motions.append(VehicleMotion(Path(path), m.profile))
    occ = tuple(np.array([pt(p) for p in o]) for o in sc.occluders)
    return replace(sc, motions=tuple(motions), occluders=occ)


SAMPLE = LIBRARY[1::6]


@pytest.mark.parametrize("path", SAMPLE, ids=[p.stem for p in SAMPLE])
def test_swapping_the_vehicles_swaps_the_results(path):
    from crashviz.sim.simulate import scenario

    sc = scenario(load_case(path))
    for system, mirror in (("baseline", "baseline"), ("cms-1", "cms-2"), ("cms-2", "cms-1")):
        a = simulate(sc, system, FAST)
        b = simulate(_swap(sc), mirror, FAST)
        assert a.collision == b.collision
        assert a.trigger_time == b.trigger_time
        assert [e.kind for e in a.events if e.kind != "rest"] == [
            e.kind for e in b.events if e.kind != "rest"
        ]
        if a.collision:
            assert a.time == pytest.approx(b.time, abs=1e-9)
            np.testing.assert_allclose(a.delta_v(), b.delta_v()[::-1], atol=1e-6)
        np.testing.assert_allclose(a.rest, b.rest[::-1], atol=1e-6)


@settings(max_examples=6, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-500, 500), st.floats(-500, 500))
def test_results_do_not_depend_on_the_ground_frame(phi, dx, dy):
    sc = crossing(occluders=[[[-30.0, -40.0], [-4.0, -40.0], [-4.0, -4.0], [-30.0, -4.0]]])
    moved = _moved(sc, phi, dx, dy)
    for system in SYSTEMS:
        a = simulate(sc, system, FAST)
        b = simulate(moved, system, FAST)
        assert a.collision == b.collision
        assert a.trigger_time == pytest.approx(b.trigger_time) if a.trigger_time else True
        assert [e.kind for e in a.events] == [e.kind for e in b.events]
        np.testing.assert_allclose([e.t for e in a.events], [e.t for e in b.events], atol=1e-8)
        if a.collision:
            np.testing.assert_allclose(a.delta_v(), b.delta_v(), atol=1e-6)
        c, s = math.cos(phi), math.sin(phi)
        rx = c * a.rest[:, 0] - s * a.rest[:, 1] + dx
        ry = s * a.rest[:, 0] + c * a.rest[:, 1] + dy
        np.testing.assert_allclose(np.c_[rx, ry], b.rest[:, :2], atol=1e-6)
