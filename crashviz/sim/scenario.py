"""The scenario of a forward simulation: everything the pipeline needs from a case, in plain form.

:func:`scenario` builds a :class:`Scenario` from a :class:`crashviz.case.schema.Case` once (the
motions are evaluators, built once and shared by every run of the case); the pipeline
(:mod:`crashviz.sim.stages`) reads only the scenario, never the case.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crashviz.model.vehicle import Vehicle

__all__ = ["CaseContact", "Scenario", "case_contact", "scenario"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything the simulation needs from a case, in plain form (built by :func:`scenario`):
    the two vehicles (:class:`crashviz.model.vehicle.Vehicle`) with their analytic pre-crash motions
    (:class:`crashviz.sim.motion.VehicleMotion`: a ``path`` and a ``profile`` that
    :func:`crashviz.sim.kinematics.pack` packs, the motion the compiled stages evaluate), the
    occluders, the case's collision constants and its recorded contact (:class:`CaseContact`,
    what :func:`crashviz.sim.stages.choose_contact` compares a collision with)."""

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
