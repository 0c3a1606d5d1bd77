"""Reconstruction: a case's collision configuration as an engineer edits it, the impact plus the
post-crash phase that follows from it, and the rest-position error against the scene.

A :class:`Reconstruction` is the collision configuration of a case (both vehicles' physical
parameters and their states at the configuration), the POI and contact plane, restitution and
friction. Every edit returns a new one (``with_speed``, ``with_pose`` ...) and remembers its name
in :attr:`Reconstruction.edited`. :func:`post_crash` runs the impact model at the configuration
and then the four-tyre run-out with secondary impacts (:mod:`crashviz.runout`) from it, on the
case's own configuration (not the one the forward simulation finds from the pre-crash motion).
:func:`rest_error` compares the rest poses with the ones recorded in the case
(``[[collision.vehicles]] rest = {position, heading}``).

Names of the quantities a fit may vary (:data:`VARY_NAMES`): ``speed1``, ``speed2`` (the
magnitudes of the pre-impact CoG velocities [m/s], directions kept), ``poi`` (x and y [m]),
``plane`` (contact-plane angle [rad]), ``restitution``, ``friction``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import msgspec
import numpy as np

from crashviz.case import Case, CollisionVehicle
from crashviz.casetools import resolve_contact
from crashviz.impact import ImpactResult, VehicleState, impact
from crashviz.runout import RunOut, WheelSetting, run_out
from crashviz.simulate import SimParams, params_from_mapping, scenario, wheel_settings
from crashviz.units import wrap_angle
from crashviz.vehicle import Vehicle

__all__ = [
    "VARY_NAMES",
    "PostCrash",
    "Reconstruction",
    "from_case",
    "post_crash",
    "recorded_rest",
    "rest_error",
]

VARY_NAMES = ("speed1", "speed2", "poi", "plane", "restitution", "friction")
"""The quantities a fit can vary (module docstring)."""


@dataclass(frozen=True)
class Reconstruction:
    """A collision configuration with its impact parameters (SI units, radians).

    ``vehicles`` and ``states`` are per vehicle (the configuration: position and heading after
    the penetration time, velocity and yaw rate of first contact); ``edited`` names what differs
    from the case as loaded (``speed1``, ``direction2``, ``mass1``, ``yaw_inertia2``, ``pose1``,
    ``poi``, ``plane``, ``restitution``, ``friction``)."""

    case: Case
    vehicles: tuple[Vehicle, Vehicle]
    states: tuple[CollisionVehicle, CollisionVehicle]
    poi: tuple[float, float]
    contact_plane_angle: float
    restitution: float
    friction: float
    edited: frozenset[str] = field(default_factory=frozenset)

    # ---------------------------------------------------------------- reading
    def speed(self, i: int) -> float:
        """Pre-impact CoG speed of vehicle i (0 or 1) [m/s]."""
        vx, vy = self.states[i].velocity
        return math.hypot(vx, vy)

    def direction(self, i: int) -> float:
        """Direction of travel of vehicle i [rad, CCW from +x] (its heading when at rest)."""
        vx, vy = self.states[i].velocity
        if vx == 0.0 and vy == 0.0:
            return float(self.states[i].heading)
        return math.atan2(vy, vx)

    def vehicle_states(self) -> tuple[VehicleState, VehicleState]:
        out = []
        for v, s in zip(self.vehicles, self.states, strict=True):
            out.append(
                VehicleState(
                    mass=v.mass,
                    yaw_inertia=v.yaw_inertia,
                    position=(s.position[0], s.position[1]),
                    heading=s.heading,
                    velocity=(s.velocity[0], s.velocity[1]),
                    yaw_rate=s.yaw_rate,
                )
            )
        return out[0], out[1]

    def outlines(self) -> tuple[np.ndarray, np.ndarray]:
        """Outline corners (4, 2) of both vehicles at the configuration [m]."""
        a, b = (
            v.outline(s.position[0], s.position[1], s.heading)
            for v, s in zip(self.vehicles, self.states, strict=True)
        )
        return a, b

    def value(self, name: str) -> Any:
        """The current value of a :data:`VARY_NAMES` quantity (SI; ``poi`` as ``[x, y]``)."""
        if name in ("speed1", "speed2"):
            return self.speed(int(name[-1]) - 1)
        if name == "poi":
            return [float(self.poi[0]), float(self.poi[1])]
        if name == "plane":
            return float(self.contact_plane_angle)
        if name == "restitution":
            return float(self.restitution)
        if name == "friction":
            return float(self.friction)
        raise ValueError(f"unknown quantity {name!r} (known: {', '.join(VARY_NAMES)})")

    # ---------------------------------------------------------------- edits
    def _state(self, i: int, **changes: Any) -> tuple[CollisionVehicle, CollisionVehicle]:
        states = list(self.states)
        states[i] = msgspec.structs.replace(states[i], **changes)
        return states[0], states[1]

    def _mark(self, *names: str) -> frozenset[str]:
        return self.edited | frozenset(names)

    def with_speed(self, i: int, speed: float) -> Reconstruction:
        """Vehicle i's pre-impact speed [m/s >= 0], its direction of travel kept."""
        if not (math.isfinite(speed) and speed >= 0.0):
            raise ValueError(f"speed of vehicle {i + 1}: must be a finite number >= 0")
        d = self.direction(i)
        v = (speed * math.cos(d), speed * math.sin(d))
        return replace(self, states=self._state(i, velocity=v), edited=self._mark(f"speed{i + 1}"))

    def with_direction(self, i: int, direction: float) -> Reconstruction:
        """Vehicle i's direction of travel [rad], its speed kept."""
        if not math.isfinite(direction):
            raise ValueError(f"direction of vehicle {i + 1}: must be a finite number")
        s = self.speed(i)
        v = (s * math.cos(direction), s * math.sin(direction))
        return replace(
            self, states=self._state(i, velocity=v), edited=self._mark(f"direction{i + 1}")
        )

    def with_mass(self, i: int, mass: float) -> Reconstruction:
        if not (math.isfinite(mass) and mass > 0.0):
            raise ValueError(f"mass of vehicle {i + 1}: must be a finite number > 0")
        vehicles = list(self.vehicles)
        vehicles[i] = msgspec.structs.replace(vehicles[i], mass=float(mass))
        return replace(self, vehicles=(vehicles[0], vehicles[1]), edited=self._mark(f"mass{i + 1}"))

    def with_yaw_inertia(self, i: int, inertia: float) -> Reconstruction:
        if not (math.isfinite(inertia) and inertia > 0.0):
            raise ValueError(f"yaw inertia of vehicle {i + 1}: must be a finite number > 0")
        vehicles = list(self.vehicles)
        vehicles[i] = msgspec.structs.replace(vehicles[i], yaw_inertia=float(inertia))
        return replace(
            self, vehicles=(vehicles[0], vehicles[1]), edited=self._mark(f"yaw_inertia{i + 1}")
        )

    def with_pose(self, i: int, x: float, y: float, heading: float) -> Reconstruction:
        """Vehicle i's CoG position [m] and heading [rad] at the configuration."""
        if not all(math.isfinite(a) for a in (x, y, heading)):
            raise ValueError(f"pose of vehicle {i + 1}: must be finite numbers")
        states = self._state(i, position=(float(x), float(y)), heading=float(heading))
        return replace(self, states=states, edited=self._mark(f"pose{i + 1}"))

    def with_contact(self, poi: tuple[float, float], angle: float) -> Reconstruction:
        if not all(math.isfinite(a) for a in (poi[0], poi[1], angle)):
            raise ValueError("POI and contact plane: must be finite numbers")
        marks = [n for n, changed in (("poi", tuple(poi) != tuple(self.poi)),
                                       ("plane", angle != self.contact_plane_angle)) if changed]  # fmt: skip
        return replace(
            self,
            poi=(float(poi[0]), float(poi[1])),
            contact_plane_angle=float(wrap_angle(angle)),
            edited=self._mark(*marks),
        )

    def with_restitution(self, e: float) -> Reconstruction:
        if not (math.isfinite(e) and 0.0 <= e <= 1.0):
            raise ValueError("restitution: must be between 0 and 1")
        return replace(self, restitution=float(e), edited=self._mark("restitution"))

    def with_friction(self, mu: float) -> Reconstruction:
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError("friction: must be a finite number >= 0")
        return replace(self, friction=float(mu), edited=self._mark("friction"))

    def with_value(self, name: str, value: Any) -> Reconstruction:
        """Set a :data:`VARY_NAMES` quantity (SI; ``poi`` as ``[x, y]``)."""
        if name in ("speed1", "speed2"):
            return self.with_speed(int(name[-1]) - 1, float(value))
        if name == "poi":
            return self.with_contact((float(value[0]), float(value[1])), self.contact_plane_angle)
        if name == "plane":
            return self.with_contact(self.poi, float(value))
        if name == "restitution":
            return self.with_restitution(float(value))
        if name == "friction":
            return self.with_friction(float(value))
        raise ValueError(f"unknown quantity {name!r} (known: {', '.join(VARY_NAMES)})")


def from_case(case: Case) -> Reconstruction:
    """The case's own reconstruction: its configuration, its POI and plane (the manual ones, or
    the geometric rule where the case used it), its restitution and friction."""
    poi, cpa = resolve_contact(case, "case")
    c = case.collision
    return Reconstruction(
        case=case,
        vehicles=(case.vehicles[0], case.vehicles[1]),
        states=(c.vehicles[0], c.vehicles[1]),
        poi=(float(poi[0]), float(poi[1])),
        contact_plane_angle=float(cpa),
        restitution=float(c.restitution),
        friction=float(c.friction),
    )


@dataclass(frozen=True, eq=False)
class PostCrash:
    """The impact at the configuration and the post-crash phase from it: ``impact``
    (:class:`crashviz.impact.ImpactResult`), ``runout`` (:class:`crashviz.runout.RunOut`; its
    ``impacts`` are the secondary ones), ``wheels`` the wheel settings it ran with, ``rest``
    (2, 3) the final poses."""

    impact: ImpactResult
    runout: RunOut
    wheels: tuple[WheelSetting, WheelSetting]

    @property
    def rest(self) -> np.ndarray:
        return self.runout.rest


def post_crash(
    rec: Reconstruction, params: SimParams | None = None, *, record: bool = True
) -> PostCrash:
    """Impact at ``rec``'s configuration, then both vehicles' run-out to rest with every
    secondary impact (the case's occluders, road friction, penetration time and wheel settings;
    ``params`` the simulation settings, default the case's ``[simulation]`` table)."""
    case = rec.case
    if params is None:  # the case's own settings
        params = msgspec.structs.replace(_case_params(case), record=record)
    c = case.collision
    res = impact(
        *rec.vehicle_states(),
        poi=rec.poi,
        contact_plane_angle=rec.contact_plane_angle,
        restitution=rec.restitution,
        friction=rec.friction,
    )
    sc = _scenario(case)
    wheels = wheel_settings(sc, float(c.first_contact_time), params)
    state = []
    for i, s in enumerate(rec.states):
        vx, vy = res.velocity_post[i]
        state.append([s.position[0], s.position[1], s.heading, vx, vy, res.yaw_rate_post[i]])
    ro = run_out(
        rec.vehicles,
        state,
        float(c.time),
        wheels=wheels,
        road_friction=float(c.road_friction),
        restitution=rec.restitution,
        friction=rec.friction,
        penetration_time=float(c.penetration_time),
        obstacles=sc.occluders,
        limit=params.runout_limit,
        params=params.runout,
        in_contact=True,
        record=record,
    )
    return PostCrash(res, ro, wheels)


def _case_params(case: Case) -> SimParams:
    return params_from_mapping(case.simulation, where=f"{case.id}: simulation")


_SCENARIOS: dict[int, Any] = {}


def _scenario(case: Case):
    """The case's :class:`crashviz.simulate.Scenario` (motions and occluders), built once."""
    key = id(case)
    hit = _SCENARIOS.get(key)
    if hit is None or hit[0] is not case:
        if len(_SCENARIOS) > 64:
            _SCENARIOS.clear()
        hit = (case, scenario(case))
        _SCENARIOS[key] = hit
    return hit[1]


def recorded_rest(case: Case) -> np.ndarray | None:
    """(2, 3) rest poses ``[x, y, heading]`` recorded in the case (a row of NaN for a vehicle
    without one), or None when the case records none."""
    rows = []
    for cv in case.collision.vehicles:
        r = cv.rest
        rows.append([math.nan] * 3 if r is None else [r.position[0], r.position[1], r.heading])
    out = np.array(rows, dtype=float)
    return None if np.isnan(out).all() else out


def rest_error(rest, recorded) -> tuple[np.ndarray, np.ndarray]:
    """Per vehicle, the distance [m] between simulated and recorded rest positions and the
    heading difference [deg, absolute, wrapped to [0, 180]]; NaN where nothing is recorded."""
    a = np.asarray(rest, dtype=float).reshape(2, 3)
    b = np.asarray(recorded, dtype=float).reshape(2, 3)
    dist = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    dh = np.abs(np.degrees(np.asarray(wrap_angle(a[:, 2] - b[:, 2]), dtype=float)))
    return dist, dh
