"""Forward-simulation benchmarks.

* ``simulate_ms``: one CMS simulation of 5 s (t = 0 .. 5 s on a synthetic crossing with a
  building, 10 ms frames, 145 rays, vehicle 1 equipped, trigger, braking, collision, impact and
  run-out), no replay recording. Target: <= 20 ms.
* ``simulate_record_ms``: the same with the replay time series recorded (what the app asks for).
* ``simulate_baseline_ms``: the baseline of the same scenario (no sensor).
* ``sensor_scan_ms``: the ray sensor alone, 500 frames x 145 rays against a vehicle and an occluder.
* ``simulate_library_serial_s``: every library case x (baseline, cms-1, cms-2) in one process via
  :func:`crashviz.sim.simulate.simulate_many` (scenarios built once, as a study does).
* ``simulate_library_ms_per_run``: the same per simulation.
* ``runout_ms``: the post-crash phase of one collision (four-tyre run-out to rest or the 10 s
  limit, secondary impacts included, with the error-controlled integration): the median over
  the library's baseline collisions of each collision's median time. ``runout_max_ms``: the
  slowest collision's.
"""

from __future__ import annotations

import math

import numpy as np

from crashviz.benchmarks import BenchError, median_time
from crashviz.case.tools import load_cases
from crashviz.core.params import PENETRATION_TIME
from crashviz.model.vehicle import Vehicle, outline_world
from crashviz.sim.motion import LineSegment, PathSpec, SpeedSpec, VehicleMotion
from crashviz.sim.sensor import SensorParams, cast_rays
from crashviz.sim.simulate import (
    Scenario,
    SimParams,
    scenario,
    simulate_many,
    simulate_scenario,
)
from crashviz.sim.stages import scenario_run_out
from crashviz.sim.systems import DEFAULT_STUDY as SYSTEMS


def _scenario():
    def veh(name, start, heading, speed):
        path = PathSpec(start, heading, [LineSegment(300.0)])
        motion = VehicleMotion.from_specs(path, SpeedSpec(speed))
        vehicle = Vehicle(name=name, mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8,
                          wheelbase=2.7, cog_to_front=2.0)  # fmt: skip
        return vehicle, motion

    # vehicle 1 at 14 m/s meets vehicle 2 at 12.5 m/s at t ~ 4.5 s; a building hides them from
    # each other until 3.84 s, when the CMS triggers at once; braking mitigates the crash
    building = np.array([[-30.0, -40.0], [-4.0, -40.0], [-4.0, -4.0], [-30.0, -4.0]])
    (a, ma), (b, mb) = veh("a", (-66.0, 0.0), 0.0, 14.0), veh("b", (0.0, -57.0), math.pi / 2, 12.5)
    return Scenario(
        "bench_crossing",
        (a, b),
        (ma, mb),
        (building,),
        0.1,
        0.4,
        0.8,
        PENETRATION_TIME,
        4.5,
    )


def run(quick: bool = False) -> dict[str, float]:
    repeats = 5 if quick else 15
    sc = _scenario()
    p = SimParams(horizon=5.0, record=False, sensor=SensorParams(rays=145))
    out: dict[str, float] = {}
    out["simulate_ms"] = 1e3 * median_time(
        lambda: simulate_scenario(sc, "cms-1", p), repeats=repeats
    )
    pr = SimParams(horizon=5.0, record=True)
    out["simulate_record_ms"] = 1e3 * median_time(
        lambda: simulate_scenario(sc, "cms-1", pr), repeats=repeats
    )
    out["simulate_baseline_ms"] = 1e3 * median_time(
        lambda: simulate_scenario(sc, "baseline", p), repeats=repeats
    )

    n = 500
    z = np.zeros(n)
    car = outline_world(4.5, 1.8, 2.0, z + 30.0, np.linspace(-40, 40, n), z + math.pi / 2)
    occ = np.array([[10.0, -10.0], [20.0, -10.0], [20.0, 10.0], [10.0, 10.0]])
    out["sensor_scan_ms"] = 1e3 * median_time(
        lambda: cast_rays(np.zeros((n, 2)), z, [car, occ]), repeats=repeats
    )

    try:
        cases = load_cases()
    except Exception as exc:  # noqa: BLE001 - any failure means nothing can be measured
        raise BenchError(f"simulate: the case library does not load: {exc}") from exc
    if not cases:
        raise BenchError("simulate: the case library is empty")
    scs = [scenario(c) for c in cases]
    fast = SimParams(record=False)
    jobs = [(s, system, fast) for s in scs for system in SYSTEMS]
    t = median_time(lambda: simulate_many(jobs), repeats=3 if quick else 5)
    out["simulate_library_serial_s"] = t
    out["simulate_library_ms_per_run"] = 1e3 * t / len(jobs)

    per_collision = []
    for s in scs:
        r = simulate_scenario(s, "baseline", fast)
        if r.runout is None or r.wheels is None:
            continue
        ro, wheels = r.runout, r.wheels

        def once(s=s, ro=ro, wheels=wheels):
            return scenario_run_out(s, ro.start, ro.t0, wheels, fast)

        per_collision.append(median_time(once, repeats=3 if quick else 7))
    if per_collision:
        out["runout_ms"] = 1e3 * float(np.median(per_collision))
        out["runout_max_ms"] = 1e3 * float(np.max(per_collision))
    return out
