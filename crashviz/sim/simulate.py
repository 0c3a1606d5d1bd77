"""Virtual forward simulation of a junction case with a collision mitigation system (CMS).

Paper sections "Virtual forward simulation", "Sensor representation" and "ADAS simulation": start
at the beginning of the case's pre-crash motion (>= 5 s before the crash), drive the same motion,
equip one vehicle with a CMS (``cms-1``: vehicle 1, ``cms-2``: vehicle 2; ``baseline``: none) and
find out whether the vehicles still collide and how hard.

The pipeline per frame (dt = 10 ms by default) is explicit::

    motion -> sensor (ray fan, closest hit) -> CMS (TTC of the outlines, trigger)
           -> brake actuator (latency, linear build-up, full deceleration) -> collision check

Motion is analytic (paths and speed profiles, :mod:`crashviz.sim.motion`; braking adds a closed-form
piecewise-polynomial speed profile, :class:`BrakedProfile`), so the stages run vectorized over
all frames instead of a Python loop per frame. That is exactly equivalent to stepping frame by
frame because the only feedback, the CMS trigger, is a one-shot latch: frames before the trigger
see the case's own motion; once it fires, the brake command is a fixed function of the trigger
time (the CMS brakes to standstill and never releases), so the rest of the run is known in closed
form and its frames are evaluated in one batch again.

Collision: the first frame whose outlines overlap (or, guarded by the swept TTC, a contact shorter
than a frame) is refined to the exact first contact by bisection
(:func:`crashviz.model.contact.first_contact_time`); both vehicles then move on for the penetration time
at constant CoG velocity and yaw rate (:func:`crashviz.model.contact.advance_pose`), POI and contact
plane come from :func:`choose_contact` (contact mode ``auto``: the case's recorded ones where the
collision poses are the case's configuration, the geometric rule elsewhere; ``case``, ``rule``),
and the impact model uses the case's restitution and friction. This
is the same procedure the case library's collision configurations were built with, so the
baseline reproduces each case's collision. Post-crash both vehicles run out to rest
(:mod:`crashviz.sim.runout`). No contact before the horizon means the collision was avoided.

The result is a :class:`SimResult` (event log, impact, rest poses, and the time series the app
replays); :meth:`SimResult.to_dict` is the JSON contract of ``crashviz simulate --json``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from crashviz.core import params as _params
from crashviz.core.params import CMSParams, RunOutParams, SensorParams, SimParams
from crashviz.core.units import wrap_angle
from crashviz.model.contact import (
    advance_pose,
    first_contact_time,
    geometric_contact,
    outline_distance_batch,
    outlines_overlap_batch,
)
from crashviz.model.impact import VehicleState, impact
from crashviz.model.vehicle import Vehicle
from crashviz.sim import kinematics, systems
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.cms import time_to_collision
from crashviz.sim.motion import LineSegment, PathSpec, SpeedSpec, VehicleMotion
from crashviz.sim.runout import Impact, RunOut, WheelSetting, run_out
from crashviz.sim.sensor import Scan
from crashviz.sim.systems import Intervention, SenseInput, SystemSpec

__all__ = [
    "EVENT_KINDS",
    "SYSTEMS",
    "BrakedProfile",
    "CMSParams",
    "Event",
    "Scenario",
    "SensorParams",
    "SimParams",
    "SimResult",
    "Trajectory",
    "assemble_result",
    "params_from_mapping",
    "scenario",
    "simulate",
    "simulate_many",
    "driver_deceleration",
    "min_clearance",
    "scenario_run_out",
    "simulate_scenario",
    "trajectory_arrays",
    "warm_up",
    "wheel_settings",
]

SYSTEMS: tuple[str, ...] = systems.names()
"""Every registered system (:mod:`crashviz.sim.systems`), baseline first."""
EVENT_KINDS = systems.EVENT_KINDS
"""Event kinds of the pipeline and the package's systems in the order events at equal times are
listed (plug-in systems add theirs after: :func:`crashviz.sim.systems.event_kinds`)."""
_CHUNK = 128  # frames scanned per sensor batch while a system is armed


# --------------------------------------------------------------------------------------------
# Scenario
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything the simulation needs from a case, in plain form (built by :func:`scenario`):
    the two vehicles (:class:`crashviz.model.vehicle.Vehicle`) with their analytic pre-crash motions
    (:class:`crashviz.sim.motion.VehicleMotion` or anything with ``state_at`` / ``path`` /
    ``profile``)."""

    id: str
    vehicles: tuple[Vehicle, Vehicle]
    motions: tuple[Any, Any]
    occluders: tuple[np.ndarray, ...]
    restitution: float
    friction: float
    road_friction: float
    penetration_time: float
    collision_time: float  # the case's own collision time [s], for the default horizon
    runout: tuple[Any, Any] | None = None  # the case's [[collision.runout]] (RunOutSetting)
    case_contact: CaseContact | None = None  # the case's configuration and recorded contact


def scenario(case) -> Scenario:
    """A :class:`Scenario` from a :class:`crashviz.case.schema.Case` (motions built once)."""
    c = case.collision
    return Scenario(
        id=case.id,
        vehicles=(case.vehicles[0], case.vehicles[1]),
        motions=(case.motion(0), case.motion(1)),
        occluders=tuple(np.asarray(o.polygon, dtype=float) for o in case.occluders),
        restitution=float(c.restitution),
        friction=float(c.friction),
        road_friction=float(c.road_friction),
        penetration_time=float(c.penetration_time),
        collision_time=float(c.time),
        runout=None if c.runout is None else (c.runout[0], c.runout[1]),
        case_contact=case_contact(case),
    )


# --------------------------------------------------------------------------------------------
# The first impact's POI and contact plane: one decision for the simulation and the
# reconstruction (crashviz.analysis.reconstruct.post_crash)
# --------------------------------------------------------------------------------------------

CONTACT_MODES = ("auto", "case", "rule")
"""Where the first impact's POI and contact plane come from (:func:`choose_contact`)."""
POSE_TOL = 1e-3
"""[m] A collision pose within this of the case's configuration is the case's pose."""
HEADING_TOL = 1e-4
"""[rad] A collision heading within this of the case's configuration is the case's heading."""


@dataclass(frozen=True)
class CaseContact:
    """A case's collision configuration (``poses`` (x, y, heading) of both vehicles) and its
    recorded contact: ``poi`` [m] and ``contact_plane_angle`` [rad] of a manual contact, None
    for a case that used the geometric rule (its recorded contact is the rule)."""

    poses: tuple[tuple[float, float, float], tuple[float, float, float]]
    poi: tuple[float, float] | None
    contact_plane_angle: float | None


def case_contact(case) -> CaseContact:
    """The :class:`CaseContact` of a :class:`crashviz.case.schema.Case`."""
    c = case.collision
    a, b = ((float(v.position[0]), float(v.position[1]), float(v.heading)) for v in c.vehicles)
    ct = c.contact
    if ct.rule == "manual" and ct.poi is not None and ct.contact_plane_angle is not None:
        return CaseContact((a, b), (float(ct.poi[0]), float(ct.poi[1])),
                           float(ct.contact_plane_angle))  # fmt: skip
    return CaseContact((a, b), None, None)


def at_case_configuration(poses, case: CaseContact) -> bool:
    """Whether both poses (x, y, heading) are the case's configuration: positions within
    :data:`POSE_TOL`, headings within :data:`HEADING_TOL` (wrapped)."""
    for p, q in zip(poses, case.poses, strict=True):
        if math.hypot(p[0] - q[0], p[1] - q[1]) > POSE_TOL:
            return False
        if abs(math.remainder(p[2] - q[2], math.tau)) > HEADING_TOL:
            return False
    return True


def carried_contact(poses, case: CaseContact) -> tuple[tuple[float, float], float]:
    """The case's recorded POI and plane carried rigidly with the vehicles to ``poses``: the POI
    in each vehicle's frame at the case configuration, mapped to its new pose, the midpoint of
    the two; the plane turned by the mean of the two heading changes."""
    assert case.poi is not None and case.contact_plane_angle is not None
    pts = []
    turns = []
    for p, q in zip(poses, case.poses, strict=True):
        dx, dy = case.poi[0] - q[0], case.poi[1] - q[1]
        c0, s0 = math.cos(q[2]), math.sin(q[2])
        lx, ly = c0 * dx + s0 * dy, -s0 * dx + c0 * dy  # the POI in the vehicle's frame
        c1, s1 = math.cos(p[2]), math.sin(p[2])
        pts.append((p[0] + c1 * lx - s1 * ly, p[1] + s1 * lx + c1 * ly))
        turns.append(math.remainder(p[2] - q[2], math.tau))
    poi = (0.5 * (pts[0][0] + pts[1][0]), 0.5 * (pts[0][1] + pts[1][1]))
    return poi, float(wrap_angle(case.contact_plane_angle + 0.5 * (turns[0] + turns[1])))


@dataclass(frozen=True)
class ContactChoice:
    """The first impact's contact: ``poi`` [m], ``contact_plane_angle`` [rad] (None without
    overlap), ``source`` (``"case"``, ``"rule"``, ``"case (carried)"`` or ``"edited"``) and
    ``rule``, the geometric rule's :class:`crashviz.model.contact.ContactResult` at the poses (its
    overlap decides whether there is an impact at all)."""

    poi: tuple[float, float] | None
    contact_plane_angle: float | None
    source: str
    rule: Any

    @property
    def result(self) -> Any:
        """The rule's :class:`~crashviz.model.contact.ContactResult` with the applied POI and plane."""
        if self.poi is None:
            return self.rule
        return dataclasses.replace(
            self.rule, poi=self.poi, contact_plane_angle=self.contact_plane_angle
        )


def choose_contact(
    vehicles, poses, case: CaseContact | None, mode: str = "auto", override=None
) -> ContactChoice:
    """The POI and contact plane of an impact of ``vehicles`` at ``poses`` ((x, y, heading) of
    both), the one decision the forward simulation and :func:`crashviz.analysis.reconstruct.post_crash`
    share (docs/simulation.md, "Collision", step 4).

    ``mode`` ``"rule"``: the geometric rule at the poses. ``"auto"``: the case's recorded
    (manual) POI and plane where the poses are the case's configuration
    (:func:`at_case_configuration`), the rule elsewhere. ``"case"``: the recorded ones, at the
    case's configuration as they are and elsewhere carried with the vehicles
    (:func:`carried_contact`, source ``"case (carried)"``). A case without a recorded contact
    (geometric rule) has the rule in every mode. ``override`` ``(poi, angle)``: an edited
    contact that wins over every mode (source ``"edited"``). The rule needs an overlap of the
    outlines: without one it gives no POI (no impact); a recorded or edited contact applies as
    given."""
    if mode not in CONTACT_MODES:
        raise ValueError(f"contact: must be one of {', '.join(CONTACT_MODES)}, got {mode!r}")
    rule = geometric_contact(vehicles[0].outline(*poses[0]), vehicles[1].outline(*poses[1]))
    if override is not None:
        (x, y), a = override
        return ContactChoice((float(x), float(y)), float(a), "edited", rule)
    if mode != "rule" and case is not None and case.poi is not None:
        assert case.contact_plane_angle is not None
        if at_case_configuration(poses, case):
            return ContactChoice(case.poi, case.contact_plane_angle, "case", rule)
        if mode == "case":
            poi, angle = carried_contact(poses, case)
            return ContactChoice(poi, angle, "case (carried)", rule)
    if not rule.contact or rule.poi is None or rule.contact_plane_angle is None:
        return ContactChoice(None, None, "rule", rule)
    return ContactChoice(rule.poi, rule.contact_plane_angle, "rule", rule)


def impact_at(sc: Scenario, cfg, mode: str = "auto", override=None) -> tuple[ContactChoice, Any]:
    """The first impact at the configuration ``cfg`` (x, y, heading, vx, vy, yaw rate per
    vehicle) of ``sc``'s vehicles: the contact (:func:`choose_contact`) and the impact model
    with the scenario's restitution and friction (None without overlap)."""
    poses = [(c[0], c[1], c[2]) for c in cfg]
    choice = choose_contact(sc.vehicles, poses, sc.case_contact, mode, override)
    res = None
    if choice.poi is not None and choice.contact_plane_angle is not None:
        v1, v2 = (
            VehicleState(
                mass=v.mass,
                yaw_inertia=v.yaw_inertia,
                position=(c[0], c[1]),
                heading=c[2],
                velocity=(c[3], c[4]),
                yaw_rate=c[5],
            )  # fmt: skip
            for v, c in zip(sc.vehicles, cfg, strict=True)
        )
        res = impact(
            v1, v2, poi=choice.poi, contact_plane_angle=choice.contact_plane_angle,
            restitution=sc.restitution, friction=sc.friction,
        )  # fmt: skip
    return choice, res


def run_out_after(
    sc: Scenario,
    cfg,
    res,
    t_imp: float,
    wheels: tuple[WheelSetting, WheelSetting],
    params: SimParams,
    *,
    record: bool | None = None,
) -> RunOut:
    """The post-crash phase after the first impact ``res`` at ``cfg`` (the configuration, as
    :func:`impact_at`) at ``t_imp`` [s]: the poses of ``cfg`` with the post-impact velocities
    and yaw rates (the pre-impact ones when ``res`` is None: no impulse exchanged), then
    :func:`scenario_run_out`. The one call the simulation and the reconstruction share."""
    if res is not None:
        vpost, wpost = res.velocity_post, res.yaw_rate_post
    else:
        vpost = ((cfg[0][3], cfg[0][4]), (cfg[1][3], cfg[1][4]))
        wpost = (cfg[0][5], cfg[1][5])
    state = [[*cfg[i][:3], vpost[i][0], vpost[i][1], wpost[i]] for i in range(2)]
    return scenario_run_out(sc, state, t_imp, wheels, params, record=record)


class _Motion:
    """A path with a (possibly braked) speed profile: the VehicleMotion interface we use."""

    def __init__(self, path, profile):
        self.path = path
        self.profile = profile

    def state_at(self, t):
        s = self.profile.distance_at(t)
        v = self.profile.speed_at(t)
        x, y, h = self.path.pose_at(s)
        return x, y, h, v * np.cos(h), v * np.sin(h), v * self.path.curvature_at(s)


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """One entry of the event log: time [s] on the case axis, kind (:data:`EVENT_KINDS`), and the
    vehicle it concerns as 1 or 2 (None for the collision, which concerns both)."""

    t: float
    kind: str
    vehicle: int | None

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "vehicle": self.vehicle}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The replay time series (all arrays; docs/simulation.md describes the file format).

    N frames: ``t`` (N,) [s]; ``phase`` (N,) int8: 0 pre-crash (the last pre-crash frame is the
    first contact), 1 collision configuration, 2 run-out; ``pose`` (N, 2, 3) [x, y, heading] of
    both vehicles; ``speed`` (N, 2) [m/s]; ``brake`` (N,) CMS brake deceleration [m/s^2] of the
    equipped vehicle (0 in the baseline, NaN after the impact); ``ttc`` (N,) swept TTC [s] of
    the two outlines (inf when not on collision course or after the impact); ``sensor_frame``
    (N,) row into the sensor arrays or -1. Sensor arrays, S rows (the pre-crash frames scanned,
    S = 0 in the baseline), R rays: ``ray_origin`` (S, 2), ``ray_end`` (S, R, 2) [m] (hit point
    or full range), ``ray_hit`` (S, R) int (-1 none, 0 the other vehicle, k >= 1 occluder
    k - 1), ``detected`` (S,) bool (the other vehicle).
    """

    t: np.ndarray
    phase: np.ndarray
    pose: np.ndarray
    speed: np.ndarray
    brake: np.ndarray
    ttc: np.ndarray
    sensor_frame: np.ndarray
    ray_origin: np.ndarray
    ray_end: np.ndarray
    ray_hit: np.ndarray
    detected: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class SimResult:
    """Outcome of one forward simulation (SI, case time axis).

    ``time``: the impact instant (first contact + penetration), None when avoided.
    ``impact``: :class:`crashviz.model.impact.ImpactResult` of the first impact or None; ``contact``:
    the geometric rule's :class:`crashviz.model.contact.ContactResult` at the collision configuration
    with the POI and plane that applied (:func:`choose_contact`); ``contact_source`` where they
    came from (``"case"``, ``"rule"``, ``"case (carried)"``; None when avoided).
    ``runout``: the post-crash phase (:class:`crashviz.sim.runout.RunOut`: its secondary impacts,
    persistent contacts and rest times) or None when avoided; ``wheels`` the wheel settings it ran
    with. ``rest`` (2, 3): rest poses after the run-out (or the poses at the run-out limit for a
    vehicle still moving, see ``runout.at_rest``), or the poses at the horizon when avoided.
    ``clearance``: when avoided, ``(distance [m], time [s])`` of the smallest gap between the two
    outlines over the run (:func:`min_clearance`); None after a collision.
    """

    case: str
    system: str
    collision: bool
    time: float | None
    first_contact_time: float | None
    impact: Any
    contact: Any
    impact_speeds: tuple[float, float] | None
    events: tuple[Event, ...]
    rest: np.ndarray
    trigger_time: float | None
    horizon: float
    trajectory: Trajectory | None = None
    runout: RunOut | None = None
    wheels: tuple[WheelSetting, WheelSetting] | None = None
    clearance: tuple[float, float] | None = None
    contact_source: str | None = None

    @property
    def secondary(self) -> tuple[Impact, ...]:
        """The impacts after the first one, in time order."""
        return () if self.runout is None else self.runout.impacts

    def impacts(self) -> list[dict[str, Any]]:
        """Every impact in time order (the first one, then the run-out's), as in the JSON
        contract: ``t``, ``kind``, ``vehicles`` (1 and/or 2), ``poi``, ``contact_plane_angle``,
        ``sliding``, ``delta_v`` (m/s per involved vehicle)."""
        out: list[dict[str, Any]] = []
        if self.impact is not None and self.time is not None:
            r = self.impact
            out.append(
                {
                    "t": float(self.time),
                    "kind": "vehicle",
                    "vehicles": [1, 2],
                    "poi": [float(self.contact.poi[0]), float(self.contact.poi[1])],
                    "contact_plane_angle": float(self.contact.contact_plane_angle),
                    "sliding": bool(r.sliding),
                    "delta_v": [float(r.delta_v_abs[0]), float(r.delta_v_abs[1])],
                    "delta_v_vector": [[float(a) for a in r.delta_v[i]] for i in range(2)],
                    "approach_speed": float(-r.rel_velocity_pre_tn[1]),
                    "overlap_area": float(self.contact.overlap_area),
                    "contact_source": self.contact_source,
                }
            )
        for imp in self.secondary:
            entry: dict[str, Any] = {
                "t": imp.t,
                "kind": imp.kind,
                "vehicles": [i + 1 for i in imp.vehicles],
                "poi": [imp.poi[0], imp.poi[1]],
                "contact_plane_angle": imp.contact_plane_angle,
                "sliding": imp.sliding,
                "delta_v": [math.hypot(*dv) for dv in imp.delta_v],
                "delta_v_vector": [[dv[0], dv[1]] for dv in imp.delta_v],
                "approach_speed": imp.approach_speed,
                "overlap_area": imp.overlap_area,
            }
            if imp.obstacle is not None:
                entry["obstacle"] = imp.obstacle
            out.append(entry)
        return out

    def delta_v_total_vector(self) -> np.ndarray:
        """(2, 2) vector sum [m/s] of each vehicle's delta-v over all its impacts and every
        persistent-contact impulse of the run-out (every impulse the vehicle exchanged)."""
        total = np.zeros((2, 2))
        if self.impact is not None:
            total += np.asarray(self.impact.delta_v, dtype=float)
        for imp in self.secondary:
            for i, dv in zip(imp.vehicles, imp.delta_v, strict=True):
                total[i] += dv
        if self.runout is not None:
            total += np.asarray(self.runout.persistent_delta_v, dtype=float)
        return total

    def delta_v_total(self) -> tuple[float, float]:
        """|sum of delta-v vectors| [m/s] over all impacts of each vehicle (0, 0 when avoided)."""
        t = self.delta_v_total_vector()
        return (float(math.hypot(*t[0])), float(math.hypot(*t[1])))

    def to_dict(self) -> dict[str, Any]:
        """The JSON contract of ``crashviz simulate --json``."""
        imp = None
        if self.impact is not None:
            imp = self.impact.to_dict()
            imp["poi"] = [float(self.contact.poi[0]), float(self.contact.poi[1])]
            imp["contact_plane_angle"] = float(self.contact.contact_plane_angle)
            imp["overlap_area"] = float(self.contact.overlap_area)
            imp["contact_rule_case"] = self.contact.case
            imp["contact_source"] = self.contact_source
        ro = self.runout
        return {
            "case": self.case,
            "system": self.system,
            "collision": self.collision,
            "time": self.time,
            "first_contact_time": self.first_contact_time,
            "trigger_time": self.trigger_time,
            "horizon": self.horizon,
            "impact": imp,
            "impact_speeds": None if self.impact_speeds is None else list(self.impact_speeds),
            "impacts": self.impacts(),
            "delta_v_total": list(self.delta_v_total()),
            "persistent_contact": None
            if ro is None
            else {
                "count": ro.persistent_contacts,
                "delta_v": [float(math.hypot(*ro.persistent_delta_v[i])) for i in range(2)],
            },
            "wheels": None if self.wheels is None else [w.describe() for w in self.wheels],
            "at_rest": None if ro is None else list(ro.at_rest),
            "at_limit": self.at_limit(),
            "min_clearance": None
            if self.clearance is None
            else {"distance": self.clearance[0], "time": self.clearance[1]},
            "events": [e.to_dict() for e in self.events],
            "rest": self.rest_poses(),
        }

    def rest_poses(self) -> list[list[float] | None]:
        """Per vehicle its rest pose ``[x, y, heading]``, or None for a vehicle that was still
        moving at the run-out limit (its pose is in :meth:`at_limit`). Without a collision the
        vehicles' final poses of the simulation (they stop or leave on their own motion)."""
        ro = self.runout
        rows = [[float(v) for v in row] for row in self.rest]
        if ro is None:
            return list(rows)
        return [row if ro.at_rest[i] else None for i, row in enumerate(rows)]

    def at_limit(self) -> list[dict[str, Any] | None] | None:
        """Per vehicle still moving when the run-out hit its limit: ``{"t", "pose", "speed",
        "yaw_rate"}`` (None for a vehicle at rest; None without a run-out)."""
        ro = self.runout
        if ro is None:
            return None
        out: list[dict[str, Any] | None] = []
        for i in range(2):
            if ro.at_rest[i]:
                out.append(None)
                continue
            v = ro.end_velocity
            out.append(
                {
                    "t": float(ro.t_end),
                    "pose": [float(a) for a in ro.rest[i]],
                    "speed": float(ro.end_speed[i]),
                    "yaw_rate": None if v is None else float(v[i, 2]),
                }
            )
        return out

    def delta_v(self) -> tuple[float, float]:
        """|delta-v| [m/s] of both vehicles in the first impact (0, 0 when avoided): what the
        effectivity numbers average (docs/study.md says why)."""
        if self.impact is None:
            return (0.0, 0.0)
        return self.impact.delta_v_abs


# --------------------------------------------------------------------------------------------
# The pipeline
# --------------------------------------------------------------------------------------------


def _states(motions, t):
    """Stage 1, motion: (2, 6, N) states (x, y, heading, vx, vy, yaw_rate) of both vehicles
    (compiled, :mod:`crashviz.sim.kinematics`, for the motions it can pack)."""
    t = np.asarray(t, dtype=float)
    out = np.empty((len(motions), 6, t.size))
    for i, m in enumerate(motions):
        packed = kinematics.packed_of(m)
        out[i] = np.stack(m.state_at(t)) if packed is None else kinematics.states(packed, t)
    return out


def _dims(v: Vehicle) -> np.ndarray:
    return _dims_of(v.length, v.width, v.cog_to_front)


@functools.lru_cache(maxsize=256)
def _dims_of(length: float, width: float, cog_to_front: float) -> np.ndarray:
    d = np.array([length, width, cog_to_front])
    d.setflags(write=False)
    return d


def _packed(sc: Scenario, motions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """``(motion1, motion2, dims1, dims2)`` for the compiled kernels of :mod:`crashviz.sim.kinematics`,
    or None when a motion cannot be packed or a body is not a :class:`Vehicle`."""
    v1, v2 = sc.vehicles
    if not (isinstance(v1, Vehicle) and isinstance(v2, Vehicle)):
        return None
    p1, p2 = kinematics.packed_of(motions[0]), kinematics.packed_of(motions[1])
    if p1 is None or p2 is None:
        return None
    return p1, p2, _dims(v1), _dims(v2)


def _outlines(sc: Scenario, st: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 2) outlines of both vehicles on states ``st`` (2, 6, N)."""
    v1, v2 = sc.vehicles
    if not (isinstance(v1, Vehicle) and isinstance(v2, Vehicle)):  # anything with outline()
        return v1.outline(st[0, 0], st[0, 1], st[0, 2]), v2.outline(st[1, 0], st[1, 1], st[1, 2])
    return kinematics.outlines(_dims(v1), st[0]), kinematics.outlines(_dims(v2), st[1])


def _overlap(o1, o2) -> np.ndarray:
    """(N,) bool: outlines overlap or touch (the contact module's test, as the case library)."""
    return outlines_overlap_batch(o1.reshape(-1, 4, 2), o2.reshape(-1, 4, 2))


@dataclass(eq=False)
class _Frames:
    """Per-frame signals of both vehicles on the frame times ``t``: states, outlines, whether the
    outlines overlap, and the swept TTC between them (symmetric in the two vehicles)."""

    t: np.ndarray
    st: np.ndarray
    o1: np.ndarray
    o2: np.ndarray
    over: np.ndarray
    ttc: np.ndarray

    @classmethod
    def evaluate(cls, sc: Scenario, motions, t: np.ndarray) -> _Frames:
        packed = _packed(sc, motions)
        if packed is not None:
            return cls(t, *kinematics.frames(*packed, t))
        st = _states(motions, t)
        o1, o2 = _outlines(sc, st)
        over = _overlap(o1, o2)
        ttc = time_to_collision(o1, st[0, 3:5].T, o2, st[1, 3:5].T)
        return cls(t, st, o1, o2, over, ttc)

    def splice(self, k: int, later: _Frames) -> _Frames:
        """Frames [0, k) of self followed by ``later`` (the frames from k on)."""
        return _Frames(
            self.t,
            np.concatenate([self.st[:, :, :k], later.st], axis=2),
            np.concatenate([self.o1[:k], later.o1]),
            np.concatenate([self.o2[:k], later.o2]),
            np.concatenate([self.over[:k], later.over]),
            np.concatenate([self.ttc[:k], later.ttc]),
        )


def _contact_bracket(sc, motions, fr: _Frames, dt: float) -> tuple[float, float] | None:
    """Stage 5, collision check: (t_free, t_overlap) around the first contact, or None."""
    n = len(fr.t)
    if n == 0:
        return None
    k_over = int(fr.over.argmax())
    if not fr.over[k_over]:
        k_over = n
    # a contact shorter than a frame (a grazing corner) can fall between two free frames: the
    # swept TTC under the frame's velocities flags those steps, which are then sub-sampled
    guard = np.flatnonzero((fr.ttc[:k_over] > 0.0) & (fr.ttc[:k_over] < dt))
    for k in guard:
        if k + 1 >= n or k + 1 == k_over:
            continue
        sub = fr.t[k] + dt * np.arange(1, 16) / 16.0
        hit = _overlap(*_outlines(sc, _states(motions, sub)))
        if hit.any():
            j = int(np.argmax(hit))
            return (float(fr.t[k]) if j == 0 else float(sub[j - 1])), float(sub[j])
    if k_over == n:
        return None
    if k_over == 0:
        return float(fr.t[0]), float(fr.t[0])
    return float(fr.t[k_over - 1]), float(fr.t[k_over])


def _refine_contact(sc, motions, t_lo: float, t_hi: float, tol: float = 1e-10) -> float:
    """Exact first contact in (t_lo, t_hi]: a vectorized 512-way section search (bisection
    generalised to 511 interior points per round, three rounds take a 10 ms frame below 1e-10 s)
    narrows the bracket, then :func:`crashviz.model.contact.first_contact_time` (the library's
    bisection) checks it and finishes to ``tol``. Same assumption as bisection: one transition
    from free to overlapping inside the bracket. Motions :mod:`crashviz.sim.kinematics` can pack
    take its compiled search (64-way rounds scanned in order, then the same bisection)."""
    packed = _packed(sc, motions)
    if packed is not None:
        return kinematics.refine_contact(*packed, t_lo, t_hi, tol)
    lo, hi = t_lo, t_hi
    frac = np.arange(1, 512) / 512.0
    while hi - lo > tol:
        ts = lo + (hi - lo) * frac
        ts = ts[(ts > lo) & (ts < hi)]
        if ts.size == 0:
            break  # float resolution reached
        hit = _overlap(*_outlines(sc, _states(motions, ts)))
        if hit.any():
            j = int(np.argmax(hit))
            lo, hi = (lo if j == 0 else float(ts[j - 1])), float(ts[j])
        else:
            lo = float(ts[-1])

    def overlaps(tt: float) -> bool:
        return bool(_overlap(*_outlines(sc, _states(motions, np.array([tt]))))[0])

    return float(first_contact_time(overlaps, lo, hi, tol=tol))


def _sense_input(sc: Scenario, eq: int, fr: _Frames, k0: int, k1: int) -> SenseInput:
    st = fr.st[:, :, k0:k1]
    other = fr.o2[k0:k1] if eq == 0 else fr.o1[k0:k1]
    return SenseInput(
        st[eq, 0], st[eq, 1], st[eq, 2], sc.vehicles[eq].cog_to_front, other, sc.occluders
    )


def _sense(sc: Scenario, spec: SystemSpec, fr: _Frames, k0: int, k1: int, params: SimParams):
    """Stage 2 (sense) on frames [k0, k1): the equipped vehicle's scan and its detections."""
    assert spec.sense is not None and spec.vehicle is not None
    return spec.sense(_sense_input(sc, spec.vehicle, fr, k0, k1), params)


@dataclass(eq=False)
class _Run:
    """The state of one run as the stages fill it in (internal to :func:`simulate_scenario`)."""

    motions: list[Any]
    fr: _Frames
    bracket: tuple[float, float] | None
    t_act: float | None = None
    braked: Intervention | None = None
    scan: list[Scan] | None = None
    det: np.ndarray | None = None


def _decision_end(t: np.ndarray, bracket: tuple[float, float] | None) -> int:
    """Frames [0, k) are before the first contact: the ones a system can decide on."""
    n = len(t)
    return n if bracket is None else max(int(np.searchsorted(t, bracket[1], side="left")), 1)


def _sense_and_decide(sc: Scenario, spec: SystemSpec, run: _Run, params: SimParams) -> int:
    """Stages 2-3 (sense, decide) on the decision frames, in chunks so that no frame after the
    act is scanned for the decision; returns the frame of the act or -1."""
    assert spec.decide is not None
    k_dec = _decision_end(run.fr.t, run.bracket)
    k_t = -1
    parts: list[Scan] = []
    dets: list[np.ndarray] = []
    k0 = 0
    while k0 < k_dec and k_t < 0:
        k1 = min(k0 + _CHUNK, k_dec)
        d = _sense(sc, spec, run.fr, k0, k1, params)
        parts.append(d.scan)
        dets.append(d.detected)
        k = spec.decide(run.fr.ttc[k0:k1], d, params)
        k_t = k0 + k if k >= 0 else -1
        k0 = k1
    run.scan = parts
    run.det = np.concatenate(dets)
    return k_t


def _intervene(
    sc: Scenario,
    spec: SystemSpec,
    run: _Run,
    k_t: int,
    params: SimParams,
    braked: Intervention | None = None,
) -> None:
    """Stage 4 (intervene): the latch fires at frame ``k_t``; the equipped vehicle's motion is
    closed-form from there on, so the later frames are evaluated again in one batch.
    ``braked``: the system's profile for this act when the caller already has it."""
    assert spec.intervene is not None and spec.vehicle is not None and run.det is not None
    eq = spec.vehicle
    t = run.fr.t
    run.t_act = float(t[k_t])
    if braked is None:
        braked = spec.intervene(run.motions[eq].profile, run.t_act, params, sc.road_friction)
    # isinstance of a protocol is slow (per run): the package's own brake model is checked first
    if type(braked) is not BrakedProfile and not isinstance(braked, Intervention):
        raise TypeError(
            f"system {spec.name}: intervene gave a {type(braked).__name__}, not an Intervention"
        )
    run.braked = braked
    run.motions = list(run.motions)
    run.motions[eq] = _Motion(run.motions[eq].path, run.braked)
    j = k_t + 1
    packed = _packed(sc, run.motions)
    if packed is not None:
        # frames before j are the case's own; the other vehicle drives on unchanged, so its
        # frames are known; and nothing reads the frames after the first contact, so their
        # evaluation stops there
        fr = run.fr
        base = (fr.st, fr.o1, fr.o2, fr.over, fr.ttc)
        run.fr = _Frames(
            t,
            *kinematics.frames(*packed, t, base=base, start=j, fixed=1 - eq, stop_at_overlap=True),
        )
    else:
        run.fr = run.fr.splice(j, _Frames.evaluate(sc, run.motions, t[j:]))
    run.bracket = _contact_bracket(sc, run.motions, run.fr, params.dt)
    run.det = run.det[:j]  # the latched system no longer decides: the log ends at the act
    if params.record and run.scan is not None:
        # the replay shows the sensor up to the contact; the log does not depend on it
        k_end = _decision_end(t, run.bracket)
        run.scan = _first_frames(run.scan, j)
        if k_end > j:
            run.scan.append(_sense(sc, spec, run.fr, j, k_end, params).scan)


@dataclass(frozen=True, eq=False)
class _Collision:
    """Stage 5 (collision): exact first contact, the configuration after the penetration time
    (x, y, heading, vx, vy, yaw rate per vehicle), the contact that applied (its ``result``
    the rule's ContactResult with the applied POI and plane) and the impact."""

    t_fc: float
    t_imp: float
    cfg: list[tuple[float, ...]]
    contact: Any
    result: Any
    speeds: tuple[float, float]
    contact_source: str = "rule"


def _collide(sc: Scenario, run: _Run, mode: str = "auto") -> _Collision | None:
    if run.bracket is None:
        return None
    t_lo, t_hi = run.bracket
    t_fc = _refine_contact(sc, run.motions, t_lo, t_hi) if t_hi > t_lo else t_hi
    s_fc = _states(run.motions, np.array([t_fc]))[:, :, 0]
    cfg = []
    for i in range(2):
        x, y, h, vx, vy, w = (float(a) for a in s_fc[i])
        cfg.append((*advance_pose(x, y, h, vx, vy, w, sc.penetration_time), vx, vy, w))
    choice, res = impact_at(sc, cfg, mode)
    speeds = (math.hypot(cfg[0][3], cfg[0][4]), math.hypot(cfg[1][3], cfg[1][4]))
    return _Collision(
        t_fc, t_fc + sc.penetration_time, cfg, choice.result, res, speeds, choice.source
    )


def _system_events(spec: SystemSpec, run: _Run, t_end_pre: float) -> list[Event]:
    """Detections of the equipped vehicle (rising edges, ``detected``; falling edges, ``lost``:
    the first frame the sensor no longer sees the other vehicle, hidden by an occluder, out of
    range or out of the field of view), its act (``spec.trigger_event``), and the brake's start,
    full deceleration and rest."""
    events: list[Event] = []
    who = None if spec.vehicle is None else spec.vehicle + 1
    t = run.fr.t
    det = run.det
    if det is not None and len(det):
        # edges: where the detection changes (and frame 0 if it detects), rising ones
        # detected, falling ones lost
        change = (np.flatnonzero(det[1:] != det[:-1]) + 1).tolist()
        if det[0]:
            change.insert(0, 0)
        for k in change:
            events.append(Event(float(t[k]), "detected" if det[k] else "lost", who))
    braked = run.braked
    if braked is not None and run.t_act is not None:
        events.append(Event(run.t_act, spec.trigger_event, who))
        if braked.t_start <= t_end_pre:
            events.append(Event(braked.t_start, "brake_start", who))
        t_full = braked.t_start + braked.lag
        if t_full <= t_end_pre and braked.full > 0.0:
            events.append(Event(t_full, "brake_full", who))
        if braked.rest_time <= t_end_pre:
            events.append(Event(float(braked.rest_time), "rest", who))
    return events


def driver_deceleration(sc: Scenario, i: int, t: float) -> float:
    """The deceleration [m/s^2 >= 0] vehicle i's own speed profile brakes at at time ``t`` [s]
    (0 when it does not brake, or when its motion has no speed profile)."""
    profile = getattr(sc.motions[i], "profile", None)
    fast = getattr(profile, "acceleration_scalar", None)
    if fast is not None:
        return max(-fast(t), 0.0)
    acc = getattr(profile, "acceleration_at", None)
    return 0.0 if acc is None else max(-float(np.asarray(acc(np.array([t])))[0]), 0.0)


def _precrash_wheels(sc: Scenario, braked: Intervention | None, equipped: int | None, i: int,
                     t: float, rp: RunOutParams) -> WheelSetting:  # fmt: skip
    """Default wheels of vehicle i from its state at the impact: a system that acted keeps
    braking (it never releases; its full deceleration, or the driver's if harder), a driver who
    brakes at the impact keeps braking at that deceleration, otherwise the wheels roll until the
    driver brakes, ``rp.reaction_time`` after the impact at ``rp.driver_deceleration`` (limited
    by the road's grip in the tyre model)."""
    driver = driver_deceleration(sc, i, t)
    if equipped == i and braked is not None and braked.full > 0.0:
        return WheelSetting.uniform("braked", max(braked.full, driver))
    if driver > 1e-9:
        return WheelSetting.uniform("braked", driver)
    return WheelSetting(
        ("rolling",) * 4,
        0.0,
        then=("braked",) * 4,
        then_deceleration=float(rp.driver_deceleration),
        after=float(rp.reaction_time),
    )


def _wheels(
    sc: Scenario, run: _Run, spec: SystemSpec, t: float, params: SimParams
) -> tuple[WheelSetting, WheelSetting]:
    return wheel_settings(sc, t, params, braked=run.braked, equipped=spec.vehicle)


def wheel_settings(
    sc: Scenario,
    t: float,
    params: SimParams | None = None,
    *,
    braked: Intervention | None = None,
    equipped: int | None = None,
) -> tuple[WheelSetting, WheelSetting]:
    """Wheel settings of both vehicles for a run-out from an impact at first contact ``t`` [s]:
    per run (``params.runout``) over the case's ``[[collision.runout]]`` over the default from
    the pre-crash state (``braked``: the profile of the ``equipped`` vehicle's system, if it
    acted)."""
    params = SimParams() if params is None else params
    out = []
    rp = params.runout
    for i in range(2):
        setting = _precrash_wheels(sc, braked, equipped, i, t, rp)
        # a braked-wheel deceleration to fall back on: the pre-crash one, else the driver's
        # post-crash braking of the default
        fallback = setting.deceleration if setting.deceleration > 0.0 else setting.then_deceleration
        own = None if sc.runout is None else sc.runout[i]
        if own is not None and own.wheels != "pre-crash":
            states = (own.wheels,) * 4 if isinstance(own.wheels, str) else tuple(own.wheels)
            dec = own.deceleration if own.deceleration is not None else fallback
            setting = WheelSetting(states, float(dec))  # type: ignore[arg-type]
        per_run = rp.wheels1 if i == 0 else rp.wheels2
        dec_run = rp.deceleration1 if i == 0 else rp.deceleration2
        if per_run != "case":
            setting = WheelSetting.uniform(per_run, fallback)
        if dec_run is not None:
            setting = dataclasses.replace(
                setting,
                deceleration=float(dec_run),
                then_deceleration=float(dec_run) if setting.then is not None else 0.0,
            )
        if "braked" in setting.states and setting.deceleration <= 0.0:
            raise ValueError(
                f"runout.deceleration{i + 1}: braked wheels of vehicle {i + 1} need a "
                "deceleration > 0 (the pre-crash state gives none)"
            )
        out.append(setting)
    return out[0], out[1]


def scenario_run_out(
    sc: Scenario,
    state,
    t0: float,
    wheels: tuple[WheelSetting, WheelSetting],
    params: SimParams,
    *,
    record: bool | None = None,
) -> RunOut:
    """The post-crash phase of ``sc``'s vehicles from ``state`` (2, 6) at ``t0`` [s], right
    after an impact between them: the scenario's vehicles, road friction, restitution,
    friction, penetration time and occluders, ``params``' run-out settings and limit (and its
    ``record`` unless given)."""
    return run_out(
        sc.vehicles,
        state,
        t0,
        wheels=wheels,
        road_friction=sc.road_friction,
        restitution=sc.restitution,
        friction=sc.friction,
        penetration_time=sc.penetration_time,
        obstacles=sc.occluders,
        limit=params.runout_limit,
        params=params.runout,
        in_contact=True,
        record=params.record if record is None else record,
    )


def _run_out(
    sc: Scenario, col: _Collision, params: SimParams, wheels: tuple[WheelSetting, WheelSetting]
) -> tuple[RunOut, list[Event]]:
    """Stage 6 (post-crash): both vehicles from the impact to rest on their tyres, with every
    further contact resolved (:mod:`crashviz.sim.runout`, through :func:`run_out_after`); their
    ``rest`` events."""
    runout = run_out_after(sc, col.cfg, col.result, col.t_imp, wheels, params)
    events = [
        Event(float(runout.rest_time[i]), "rest", i + 1)
        for i in range(2)
        if math.isfinite(runout.rest_time[i])
    ]
    events.extend(
        Event(imp.t, "collision", None) for imp in runout.impacts if imp.kind == "vehicle"
    )
    events.extend(
        Event(imp.t, "collision", imp.vehicles[0] + 1)
        for imp in runout.impacts
        if imp.kind == "obstacle"
    )
    return runout, events


def min_clearance(sc: Scenario, motions, fr: _Frames, sub: int = 64) -> tuple[float, float]:
    """``(distance [m], time [s])``: the smallest gap between the two outlines over the frames
    of a run without contact. The frame with the smallest gap is refined on ``sub`` sub-steps on
    each side (frame step / 64: at 10 ms frames and 20 m/s closing speed the refined minimum is
    within about 0.1 mm of the continuous one, the gap being smooth near a minimum)."""
    packed = _packed(sc, motions)
    if packed is not None:
        return kinematics.min_clearance(*packed, fr.t, fr.o1, fr.o2, fr.over, sub)
    d = outline_distance_batch(fr.o1, fr.o2)
    k = int(np.argmin(d))
    t = fr.t
    lo = float(t[max(k - 1, 0)])
    hi = float(t[min(k + 1, len(t) - 1)])
    if hi > lo:
        ts = np.linspace(lo, hi, 2 * sub + 1)
        o1, o2 = _outlines(sc, _states(motions, ts))
        ds = outline_distance_batch(o1.reshape(-1, 4, 2), o2.reshape(-1, 4, 2))
        j = int(np.argmin(ds))
        if ds[j] < d[k]:
            return float(ds[j]), float(ts[j])
    return float(d[k]), float(t[k])


def simulate_scenario(sc: Scenario, system: str, params: SimParams | None = None) -> SimResult:
    """Run one forward simulation of ``sc`` with ``system`` (a name in :mod:`crashviz.sim.systems`).

    Stages: 1 motion and 5 collision check on the case's own motion at every frame; with a
    system, 2 sense and 3 decide on the frames before the first contact, 4 intervene once it
    acts (and 1 and 5 again on the frames after); then 5 collision (first contact, penetration,
    geometric rule, impact) and 6 run-out.
    """
    params = SimParams() if params is None else params
    spec = systems.get(system)
    dt = params.dt
    horizon = (
        params.horizon if params.horizon is not None else sc.collision_time + params.extra_time
    )
    n = int(math.floor(horizon / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    motions = list(sc.motions)
    fr = _Frames.evaluate(sc, motions, t)
    run = _Run(motions, fr, _contact_bracket(sc, motions, fr, dt))
    if spec.active:
        k_t = _sense_and_decide(sc, spec, run, params)
        if k_t >= 0:
            _intervene(sc, spec, run, k_t, params)

    col = _collide(sc, run, params.contact)
    runout = None
    wheels = None
    clearance = None
    rest_events: list[Event] = []
    if col is not None:
        wheels = _wheels(sc, run, spec, col.t_fc, params)
        runout, rest_events = _run_out(sc, col, params, wheels)
        rest = runout.rest
    else:
        rest = run.fr.st[:, :3, -1].copy()
        clearance = min_clearance(sc, run.motions, run.fr)
    traj = _trajectory(run, params, col, runout) if params.record else None
    return assemble_result(
        sc, system, run, col, horizon, rest_events, rest, runout, wheels, clearance, traj
    )


def assemble_result(
    sc: Scenario,
    system: str,
    run: _Run,
    col: _Collision | None,
    horizon: float,
    rest_events: list[Event],
    rest: np.ndarray,
    runout: RunOut | None,
    wheels: tuple[WheelSetting, WheelSetting] | None,
    clearance: tuple[float, float] | None,
    trajectory: Trajectory | None = None,
) -> SimResult:
    """The :class:`SimResult` of a finished run: the event log (the system's events up to the
    first contact, the collision, the run-out's events, in time order) and every field. The one
    assembly :func:`simulate_scenario` and the batched path (:mod:`crashviz.sim.batch`) share."""
    events = _system_events(systems.get(system), run, col.t_fc if col is not None else horizon)
    if col is not None:
        events.append(Event(float(col.t_imp), "collision", None))
        events.extend(rest_events)
    order = systems.event_order()
    events.sort(key=lambda e: (e.t, order[e.kind], e.vehicle or 0))
    return SimResult(
        case=sc.id,
        system=system,
        collision=col is not None,
        time=None if col is None else float(col.t_imp),
        first_contact_time=None if col is None else col.t_fc,
        impact=None if col is None else col.result,
        contact=None if col is None else col.contact,
        impact_speeds=None if col is None else col.speeds,
        events=tuple(events),
        rest=rest,
        trigger_time=run.t_act,
        horizon=float(horizon),
        trajectory=trajectory,
        runout=runout,
        wheels=wheels,
        clearance=clearance,
        contact_source=None if col is None else col.contact_source,
    )


def _first_frames(parts, k):
    """The first k frames of consecutive scan parts, as a list of parts."""
    out, n = [], 0
    for p in parts:
        if n >= k:
            break
        m = len(p.hit)
        out.append(p if n + m <= k else p.frames(0, k - n))
        n += m
    return out


def _trajectory(
    run: _Run, params: SimParams, col: _Collision | None, runout: RunOut | None
) -> Trajectory:
    """Assemble the replay series: pre-crash frames (t < first contact), first contact, the
    collision configuration, then the run-out at dt until both vehicles rest (or the limit)."""
    dt = params.dt
    fr, motions, braked, scan = run.fr, run.motions, run.braked, run.scan
    t_fc = None if col is None else col.t_fc
    t_imp = None if col is None else col.t_imp
    cfg = None if col is None else col.cfg
    t, st = fr.t, fr.st
    if t_fc is not None:
        k_pre = int(np.searchsorted(t, t_fc, side="left"))
        t_pre = np.append(t[:k_pre], t_fc)
        st_pre = np.concatenate([st[:, :, :k_pre], _states(motions, np.array([t_fc]))], axis=2)
        ttc_pre = np.append(fr.ttc[:k_pre], 0.0)
    else:
        k_pre = len(t)
        t_pre, st_pre, ttc_pre = t, st, fr.ttc
    pose = [np.moveaxis(st_pre[:, :3], 2, 0)]
    speed = [np.hypot(st_pre[:, 3], st_pre[:, 4]).T]
    phase = [np.zeros(len(t_pre), np.int8)]
    times = [t_pre]
    if cfg is not None and runout is not None and t_imp is not None:
        pose.append(np.array([[c[0], c[1], c[2]] for c in cfg])[None])
        speed.append(np.array([[math.hypot(c[3], c[4]) for c in cfg]]))
        phase.append(np.ones(1, np.int8))
        times.append(np.array([t_imp]))
        t_rest = runout.t_end
        tr = t_imp + dt * np.arange(1, int(math.floor((t_rest - t_imp) / dt + 1e-9)) + 1)
        # the configuration of every secondary impact is a frame of its own
        tr = np.union1d(tr, [imp.t for imp in runout.impacts])
        if len(tr) == 0 or tr[-1] < t_rest:
            tr = np.append(tr, t_rest)
        pos, h, sp = runout.state_at(tr)
        pose.append(np.concatenate([pos, h[..., None]], axis=-1))
        speed.append(sp)
        phase.append(np.full(len(tr), 2, np.int8))
        times.append(tr)
    tt = np.concatenate(times)
    brake = np.zeros(len(tt))
    if braked is not None:
        brake[: len(t_pre)] = braked.commanded(t_pre)
        brake[len(t_pre) :] = np.nan  # no system state after the impact
    sensor_frame = np.full(len(tt), -1, dtype=np.int64)
    r = params.sensor.rays
    if scan is not None:
        joined = Scan.concatenate(scan)
        m = min(len(joined.hit), k_pre)
        sensor_frame[:m] = np.arange(m)
        ray_origin, ray_end, ray_hit = joined.origin[:m], joined.end_points()[:m], joined.hit[:m]
        det_s = np.any(ray_hit == 0, axis=1)
    else:
        m = 0
        ray_origin, ray_end = np.zeros((0, 2)), np.zeros((0, r, 2))
        ray_hit, det_s = np.zeros((0, r), np.int64), np.zeros(0, bool)
    ttc = np.full(len(tt), np.inf)
    ttc[: len(t_pre)] = ttc_pre
    return Trajectory(
        t=tt,
        phase=np.concatenate(phase),
        pose=np.concatenate(pose),
        speed=np.concatenate(speed),
        brake=brake,
        ttc=ttc,
        sensor_frame=sensor_frame,
        ray_origin=ray_origin,
        ray_end=ray_end,
        ray_hit=ray_hit,
        detected=det_s,
    )


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------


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
    """The replay time series of ``result`` as numpy arrays (see :class:`Trajectory`)."""
    if result.trajectory is None:
        raise ValueError("trajectory: the simulation ran with record=False")
    return result.trajectory.arrays()


@dataclass(frozen=True)
class _Bodies:
    """The part of a :class:`Scenario` the contact search reads (vehicles with ``outline``)."""

    vehicles: tuple[Any, ...]


def first_contact_bracket(
    vehicles: Iterable[Any], motions, t_end: float, dt: float
) -> tuple[float, float] | None:
    """``(t_free, t_overlap)`` around the first contact of two vehicles (anything with
    ``outline(x, y, heading)``) on their motions, by the simulation's own search: overlap on the
    frames ``0, dt, ...`` below ``t_end`` with the swept-TTC guard for grazes shorter than a
    frame. None if the outlines never touch, or already touch at t = 0. The bracket holds one
    transition from free to overlapping (refine it with
    :func:`crashviz.model.contact.first_contact_time`)."""
    sc: Any = _Bodies(tuple(vehicles))
    t = np.arange(0.0, t_end, dt)
    fr = _Frames.evaluate(sc, motions, t)
    br = _contact_bracket(sc, motions, fr, dt)
    if br is None or br[1] <= float(t[0]):
        return None
    return br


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
    fr = _Frames.evaluate(sc, list(motions), np.arange(100) * 0.01)
    min_clearance(sc, list(motions), fr)
    return time.perf_counter() - t0
