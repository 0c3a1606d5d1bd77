"""Virtual forward simulation of a junction case with a collision mitigation system (CMS).

Paper sections "Virtual forward simulation", "Sensor representation" and "ADAS simulation": start
at the beginning of the case's pre-crash motion (>= 5 s before the crash), drive the same motion,
equip one vehicle with a CMS (``cms-1``: vehicle 1, ``cms-2``: vehicle 2; ``baseline``: none) and
find out whether the vehicles still collide and how hard.

The pipeline per frame (dt = 10 ms by default) is explicit::

    motion -> sensor (ray fan, closest hit) -> CMS (TTC of the outlines, trigger)
           -> brake actuator (latency, linear build-up, full deceleration) -> collision check

Motion is analytic (paths and speed profiles, :mod:`crashviz.sim.motion`; braking adds a
closed-form piecewise-polynomial speed profile, :class:`crashviz.sim.brake.BrakedProfile`), so the
stages run vectorized over all frames instead of a Python loop per frame. That is exactly
equivalent to stepping frame by frame because the only feedback, the CMS trigger, is a one-shot
latch: frames before the trigger see the case's own motion; once it fires, the brake command is a
fixed function of the trigger time (the CMS brakes to standstill and never releases), so the rest
of the run is known in closed form and its frames are evaluated in one batch again.

Collision: the first frame whose outlines overlap (or, guarded by the swept TTC, a contact shorter
than a frame) is refined to the exact first contact (:func:`crashviz.sim.stages.refine_contact`: a
section search, then the bisection of :func:`crashviz.model.contact.first_contact_time`); both
vehicles then move on for the penetration time at constant CoG velocity and yaw rate
(:func:`crashviz.model.contact.advance_pose`), POI and contact plane come from
:func:`crashviz.sim.stages.choose_contact` (contact mode ``auto``: the case's recorded ones where
the collision poses are the case's configuration, the geometric rule elsewhere; ``case``,
``rule``), and the impact model uses the case's restitution and friction. This is the same
procedure the case library's collision configurations were built with, so the baseline
reproduces each case's collision. Post-crash both vehicles run out to rest
(:mod:`crashviz.sim.runout`). No contact before the horizon means the collision was avoided.

This module is the simulation's face: the entry points (:func:`simulate`,
:func:`simulate_scenario`, :func:`simulate_many`, :func:`warm_up`) composing the stages of
:mod:`crashviz.sim.stages`, with the scenario (:mod:`crashviz.sim.scenario`) and the result
(:mod:`crashviz.sim.result`: a :class:`~crashviz.sim.result.SimResult` with the event log,
impact, rest poses and the time series the app replays;
:meth:`~crashviz.sim.result.SimResult.to_dict` is the JSON contract of
``crashviz simulate --json``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import msgspec
import numpy as np

from crashviz.core import params as _params
from crashviz.core.params import SimParams
from crashviz.model.vehicle import Vehicle
from crashviz.sim import stages, systems
from crashviz.sim.motion import LineSegment, PathSpec, SpeedSpec, VehicleMotion
from crashviz.sim.result import SimResult
from crashviz.sim.scenario import Scenario, scenario

__all__ = [
    "SYSTEMS",
    "Scenario",
    "SimParams",
    "SimResult",
    "params_from_mapping",
    "scenario",
    "simulate",
    "simulate_many",
    "simulate_scenario",
    "trajectory_arrays",
    "warm_up",
]

SYSTEMS: tuple[str, ...] = systems.names()
"""Every registered system (:mod:`crashviz.sim.systems`), baseline first."""


def simulate_scenario(sc: Scenario, system: str, params: SimParams | None = None) -> SimResult:
    """Run one forward simulation of ``sc`` with ``system`` (a name in :mod:`crashviz.sim.systems`).

    Stages (:mod:`crashviz.sim.stages`): 1 motion and 2 collision check on the case's own motion
    at every frame; with a system, 3 sense and decide on the frames before the first contact, 4
    intervene once it acts (and 1 and 2 again on the frames after); then 5 collision (first
    contact, penetration, contact, impact) and 6 run-out; the replay series when
    ``params.record``, and the result.
    """
    params = SimParams() if params is None else params
    spec = systems.get(system)
    t_end = stages.horizon(sc, params)
    run = stages.start(sc, stages.frame_times(t_end, params.dt), params.dt)
    if spec.active:
        k_t = stages.sense_and_decide(sc, spec, run, params)
        if k_t >= 0:
            stages.intervene(sc, spec, run, k_t, params)
    outcome = stages.finish(sc, spec, run, params)
    traj = stages.trajectory(run, params, outcome.col, outcome.runout) if params.record else None
    return stages.assemble_result(sc, system, run, outcome, t_end, traj)


def params_from_mapping(
    table: Mapping[str, Any] | None, base: SimParams | None = None, where: str = "simulation"
) -> SimParams:
    """Overlay a ``[simulation]`` table onto ``base`` (:func:`crashviz.core.params.from_mapping`: the
    keys and their rules are the ones :mod:`crashviz.core.params` declares)."""
    return _params.from_mapping(table, base, where)


def simulate(case, system: str = "baseline", params: SimParams | None = None) -> SimResult:
    """Forward-simulate a :class:`crashviz.case.schema.Case` (or a :class:`Scenario`).

    ``params`` None means the defaults overlaid with the case's own ``[simulation]`` table.
    """
    sc = case if isinstance(case, Scenario) else scenario(case)
    if params is None:
        table = None if isinstance(case, Scenario) else case.simulation
        params = params_from_mapping(table, where=f"{sc.id}: simulation")
    return simulate_scenario(sc, system, params)


def simulate_many(
    jobs: Iterable[tuple[Any, str, SimParams | None]], *, workers: int = 1
) -> list[SimResult]:
    """Simulate many ``(case_or_scenario, system, params)`` jobs; results in job order.

    Scenarios are built once per distinct case object. ``workers > 1`` uses a process pool
    (results are bit-identical to the serial run: each job is deterministic and independent).
    Trajectories are dropped unless a job's params ask for ``record=True`` explicitly.
    """
    jobs = list(jobs)
    cache: dict[int, Scenario] = {}
    prepared = []
    for case, system, params in jobs:
        sc = cache.get(id(case))
        if sc is None:
            sc = case if isinstance(case, Scenario) else scenario(case)
            cache[id(case)] = sc
        if params is None:
            table = None if isinstance(case, Scenario) else case.simulation
            params = msgspec.structs.replace(
                params_from_mapping(table, where=f"{sc.id}: simulation"), record=False
            )
        prepared.append((sc, system, params))
    if workers <= 1 or len(prepared) < 2:
        return [simulate_scenario(*p) for p in prepared]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        chunks = max(1, len(prepared) // (4 * workers))
        return list(pool.map(_run_job, prepared, chunksize=chunks))


def _run_job(job) -> SimResult:
    return simulate_scenario(*job)


def trajectory_arrays(result: SimResult) -> dict[str, np.ndarray]:
    """The replay time series of ``result`` as numpy arrays (see
    :class:`crashviz.sim.result.Trajectory`)."""
    if result.trajectory is None:
        raise ValueError("trajectory: the simulation ran with record=False")
    return result.trajectory.arrays()


def warm_up() -> float:
    """Compile, or load from numba's on-disk cache, every kernel a simulation uses (motion,
    sensor, CMS, contact search, geometric rule, impact model, run-out with an obstacle, the
    smallest gap) by running one small CMS simulation and one gap search; returns the seconds
    it took. On a fresh install compiling takes tens
    of seconds, once: ``crashviz view`` calls this before it serves, so no user action waits for
    the compiler."""
    t0 = time.perf_counter()
    vehicle = Vehicle(name="warm-up", mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8,
                      wheelbase=2.7, cog_to_front=2.0)  # fmt: skip
    paths = (
        PathSpec((-66.0, 0.0), 0.0, [LineSegment(300.0)]),
        PathSpec((0.0, -57.0), 0.5 * math.pi, [LineSegment(300.0)]),
    )
    motions = (
        VehicleMotion.from_specs(paths[0], SpeedSpec(14.0)),
        VehicleMotion.from_specs(paths[1], SpeedSpec(12.5)),
    )
    building = np.array([[-30.0, -40.0], [-4.0, -40.0], [-4.0, -4.0], [-30.0, -4.0]])
    sc = Scenario("warm-up", (vehicle, vehicle), motions, (building,), 0.1, 0.4, 0.8, 0.03, 4.5)
    simulate_scenario(sc, "cms-1", SimParams(horizon=5.0))  # collides: contact search, run-out
    # the smallest gap of a run without contact (the first second: the cars are far apart)
    fr = stages.frames(sc.vehicles, list(motions), np.arange(100) * 0.01)
    stages.min_clearance(sc.vehicles, list(motions), fr)
    return time.perf_counter() - t0
