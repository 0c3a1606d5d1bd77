"""The result of a forward simulation: the event log, the replay series and the outcome, with their
JSON (:meth:`SimResult.to_dict` is the contract of ``crashviz simulate --json``).

:mod:`crashviz.sim.stages` fills these in (:func:`crashviz.sim.stages.assemble_result`);
nothing here runs a stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from crashviz.sim import systems
from crashviz.sim.runout import Impact, RunOut, WheelSetting

__all__ = ["EVENT_KINDS", "Event", "SimResult", "Trajectory"]

EVENT_KINDS = systems.EVENT_KINDS
"""Event kinds of the pipeline and the package's systems in the order events at equal times are
listed (plug-in systems add theirs after: :func:`crashviz.sim.systems.event_kinds`)."""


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
    ``impact``: :class:`crashviz.model.impact.ImpactResult` of the first impact or None;
    ``contact``: the geometric rule's :class:`crashviz.model.contact.ContactResult` at the
    collision configuration with the POI and plane that applied
    (:func:`crashviz.sim.stages.choose_contact`); ``contact_source`` where they came from
    (``"case"``, ``"rule"``, ``"case (carried)"``; None when avoided).
    ``runout``: the post-crash phase (:class:`crashviz.sim.runout.RunOut`: its secondary impacts,
    persistent contacts and rest times) or None when avoided; ``wheels`` the wheel settings it ran
    with. ``rest`` (2, 3): rest poses after the run-out (or the poses at the run-out limit for a
    vehicle still moving, see ``runout.at_rest``), or the poses at the horizon when avoided.
    ``clearance``: when avoided, ``(distance [m], time [s])`` of the smallest gap between the two
    outlines over the run (:func:`crashviz.sim.stages.min_clearance`); None after a collision.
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
