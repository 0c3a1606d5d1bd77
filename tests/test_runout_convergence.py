"""The run-out as a reconstruction engineer reads it, checked by laws over the whole library:
rest poses and total delta-v that converge when the step is refined, every exchanged impulse
counted (momentum of the persistent contacts balances), no chattering impacts, vehicles that
come to rest, and a slow contact that keeps the tyres working."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from crashviz.case.tools import load_cases
from crashviz.core.params import RunOutParams
from crashviz.core.units import G
from crashviz.model.vehicle import Vehicle
from crashviz.sim.runout import MERGE_WINDOW, WheelSetting, run_out
from crashviz.sim.simulate import SimParams, simulate

SYSTEMS = ("baseline", "cms-1", "cms-2")
CASES = load_cases()


def _params(case, **runout) -> SimParams:
    from crashviz.sim.simulate import params_from_mapping

    base = params_from_mapping(case.simulation, where=case.id)
    if runout:
        base = msgspec.structs.replace(base, runout=msgspec.structs.replace(base.runout, **runout))
    return base


@pytest.fixture(scope="module")
def library_runs():
    """Every library case in the three study systems: the default run and one with both step
    bounds and the error tolerance halved (the collision runs only)."""
    out = []
    for case in CASES:
        p = _params(case)
        fine = _params(
            case,
            step=p.runout.step / 2,
            coarse_step=p.runout.coarse_step / 2,
            tolerance=p.runout.tolerance / 2,
        )
        for system in SYSTEMS:
            a = simulate(case, system, p)
            if not a.collision:
                continue
            out.append((case, system, a, simulate(case, system, fine)))
    assert len(out) >= 45
    return out


def _wrap_deg(a):
    return np.degrees(np.abs((np.asarray(a) + np.pi) % (2 * np.pi) - np.pi))


def test_rest_poses_and_total_delta_v_converge_under_step_refinement(library_runs):
    for case, system, a, b in library_runs:
        ra, rb = np.asarray(a.rest), np.asarray(b.rest)
        dpos = np.hypot(*(ra[:, :2] - rb[:, :2]).T)
        dh = _wrap_deg(ra[:, 2] - rb[:, 2])
        ddv = np.abs(np.subtract(a.delta_v_total(), b.delta_v_total()))
        where = f"{case.id} {system}"
        assert dpos.max() <= 0.05, f"{where}: rest pose moves {dpos.max():.3f} m"
        assert dh.max() <= 0.5, f"{where}: rest heading turns {dh.max():.2f} deg"
        assert ddv.max() <= 0.1, f"{where}: delta_v_total changes {ddv.max():.3f} m/s"
    # the median run converges far inside the bound (not only just inside it)
    med = np.median([np.hypot(*(np.asarray(a.rest)[:, :2] - np.asarray(b.rest)[:, :2]).T).max()
                     for _, _, a, b in library_runs])  # fmt: skip
    assert med < 0.005


def test_at_least_90_percent_of_library_collision_vehicles_come_to_rest(library_runs):
    flags = [f for _, _, a, _ in library_runs for f in a.runout.at_rest]
    assert sum(flags) >= 0.9 * len(flags)


def test_rest_is_null_exactly_for_a_vehicle_still_moving_at_the_limit(library_runs):
    case = CASES[0]
    rolling = _params(case, wheels1="rolling", wheels2="rolling")
    runs = [a for _, _, a, _ in library_runs[:6]] + [simulate(case, "baseline", rolling)]
    seen_moving = False
    for r in runs:
        d = r.to_dict()
        for i in range(2):
            if r.runout.at_rest[i]:
                assert d["rest"][i] == pytest.approx(list(r.rest[i]))
                assert d["at_limit"][i] is None
            else:
                seen_moving = True
                assert d["rest"][i] is None
                lim = d["at_limit"][i]
                assert lim["pose"] == pytest.approx(list(r.rest[i]))
                assert lim["speed"] > RunOutParams().rest_speed
                assert lim["t"] == pytest.approx(r.runout.t0 + rolling.runout_limit)
    assert seen_moving  # free-rolling wheels (rolling resistance only) reach the limit moving


def test_no_pair_lists_two_impacts_within_the_merge_window(library_runs):
    runs = [(c, s, a) for c, s, a, _ in library_runs]
    # locked wheels made case 24 list an "impact" on each of 12 consecutive steps before
    for case in CASES:
        if case.id.startswith("24"):
            p = _params(case, wheels1="locked", wheels2="locked")
            runs.append((case, "baseline locked", simulate(case, "baseline", p)))
    for case, system, r in runs:
        times: dict[tuple, list[float]] = {("vehicle", None): [float(r.time)]}
        for imp in r.secondary:
            key = (imp.kind, imp.obstacle if imp.kind == "obstacle" else None, imp.vehicles)
            key = (imp.kind, None) if imp.kind == "vehicle" else key
            times.setdefault(key, []).append(imp.t)
        for key, ts in times.items():
            gaps = np.diff(sorted(ts))
            assert (gaps >= MERGE_WINDOW - 1e-12).all(), f"{case.id} {system} {key}: {ts}"


def test_delta_v_total_counts_every_impulse(library_runs):
    for _case, _system, a, _ in library_runs:
        parts = np.asarray(a.impact.delta_v, dtype=float) if a.impact is not None else 0.0
        total = np.zeros((2, 2)) + parts
        for imp in a.secondary:
            for i, dv in zip(imp.vehicles, imp.delta_v, strict=True):
                total[i] += dv
        total += a.runout.persistent_delta_v
        assert a.delta_v_total() == pytest.approx(np.hypot(total[:, 0], total[:, 1]), abs=1e-12)
        d = a.to_dict()
        assert d["persistent_contact"]["count"] == a.runout.persistent_contacts


def test_persistent_contact_impulses_balance_between_the_vehicles(library_runs):
    """Where no occluder is touched, every persistent-contact impulse acts between the two
    vehicles: m1 dv1 + m2 dv2 = 0 summed over them (momentum of the exchange)."""
    checked = 0
    for case, system, a, _ in library_runs:
        ro = a.runout
        if ro.persistent_contacts == 0 or any(i.kind == "obstacle" for i in a.secondary):
            continue
        if case.occluders:
            continue  # an occluder may have taken persistent impulses too
        m = np.array([v.mass for v in case.vehicles])
        p = m[:, None] * ro.persistent_delta_v
        scale = float(np.abs(p).max())
        assert np.abs(p.sum(axis=0)).max() <= 1e-9 * scale, f"{case.id} {system}"
        checked += 1
    assert checked >= 3


def _car() -> Vehicle:
    return Vehicle(name="a", mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8,
                   wheelbase=2.7, cog_to_front=2.2)  # fmt: skip


def test_a_slow_contact_keeps_the_tyres_working():
    """A car sliding on locked wheels along a wall, drifting into it at 0.2 m/s (below the
    0.5 m/s impact threshold): no impact, and its speed keeps falling at mu g through the
    contact (before, the contact ran the 30 ms penetration phase at constant speed)."""
    mu, v0 = 0.8, 12.0
    wall = [(-50.0, 1.05), (80.0, 1.05), (80.0, 3.0), (-50.0, 3.0)]
    s0 = [0.0, 0.0, 0.0, v0, 0.2, 0.0]
    far = [1e4, 1e4, 0.0, 0.0, 0.0, 0.0]
    ro = run_out(
        (
            _car(),
            Vehicle(
                name="far",
                mass=1500.0,
                yaw_inertia=2500.0,
                length=4.5,
                width=1.8,
                wheelbase=2.7,
                cog_to_front=2.2,
            ),
        ),  # fmt: skip
        np.array([s0, far]),
        0.0,
        wheels=(WheelSetting.uniform("locked"), WheelSetting.uniform("locked")),
        road_friction=mu,
        restitution=0.1,
        friction=0.3,
        penetration_time=0.03,
        obstacles=[np.array(wall)],
        limit=5.0,
        in_contact=False,
        record=True,
    )
    assert ro.impacts == ()
    assert ro.persistent_contacts > 0
    # the touch: 0.15 m of gap at 0.2 m/s lateral
    t_touch = 0.15 / 0.2
    k = np.searchsorted(ro.t, t_touch)
    window = (ro.t > ro.t[k]) & (ro.t < ro.t[k] + 0.03)
    assert window.sum() >= 3
    slope = np.polyfit(ro.t[window], ro.speed[window, 0], 1)[0]
    assert -slope > 0.9 * mu * G
