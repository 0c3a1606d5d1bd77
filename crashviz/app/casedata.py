"""The case as the app opened it: its facts, and the per-vehicle view every owner reads.

:class:`CollisionSetup` is what does not change while a case is open (id, title, the vehicles at
the configuration as loaded, occluders, road); the configuration in force is the reconstruction
editor's (:attr:`crashviz.app.editor.Editor.vehicles`), the POI, plane, e and mu the explorer's
(:class:`crashviz.app.explorer.Explorer`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crashviz.case.schema import CollisionVehicle
from crashviz.model.impact import VehicleState
from crashviz.model.vehicle import Vehicle


def shown_path(p: str | Path) -> str:
    """A path as the page shows it: relative to the working folder when it lies in it, else as
    it is (so a screenshot or a projected page does not show where the machine keeps things)."""
    path = Path(p)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(path)


@dataclass(frozen=True)
class VehicleInfo:
    """One vehicle as the app uses it: the vehicle (:class:`crashviz.model.vehicle.Vehicle`, the one
    vehicle type with the physical parameters [SI]), its state at the collision configuration and
    the name shown."""

    vehicle: Vehicle
    state: CollisionVehicle
    name: str

    # the parameters and the state read through, so the app has one copy of each number
    mass = property(lambda self: self.vehicle.mass)
    yaw_inertia = property(lambda self: self.vehicle.yaw_inertia)
    length = property(lambda self: self.vehicle.length)
    width = property(lambda self: self.vehicle.width)
    cog_to_front = property(lambda self: self.vehicle.cog_to_front)
    position = property(lambda self: self.state.position)
    heading = property(lambda self: self.state.heading)
    velocity = property(lambda self: self.state.velocity)
    yaw_rate = property(lambda self: self.state.yaw_rate)

    def outline(self) -> np.ndarray:
        """Outline corners [m] at the collision configuration, (4, 2), counter-clockwise."""
        return self.vehicle.outline(*self.state.position, self.state.heading)

    def vehicle_state(self) -> VehicleState:
        return VehicleState.at(self.vehicle, self.state)


Vehicles = tuple[VehicleInfo, VehicleInfo]
"""Both vehicles of a configuration."""


@dataclass(frozen=True)
class CollisionSetup:
    """The facts of an opened case (SI units, radians): id, title, the vehicles at the collision
    configuration as loaded (names, dimensions; the replay draws these), occluders and road."""

    case_id: str
    title: str
    vehicles: Vehicles
    occluders: tuple[tuple[str, str, np.ndarray], ...] = ()
    road: Any = None


def scenario_from_case(case: Any) -> CollisionSetup:
    """Build a :class:`CollisionSetup` from a loaded :class:`crashviz.case.schema.Case`."""
    col = case.collision
    vehicles = []
    for i, (veh, st) in enumerate(zip(case.vehicles, col.vehicles, strict=True)):
        vehicles.append(VehicleInfo(veh, st, str(veh.name or f"vehicle {i + 1}")))
    occluders = []
    for k, occ in enumerate(getattr(case, "occluders", None) or ()):
        occluders.append(
            (
                str(getattr(occ, "name", "") or f"occluder {k + 1}"),
                str(getattr(occ, "kind", "") or "building"),
                np.asarray(occ.polygon, dtype=float),
            )
        )
    return CollisionSetup(
        case_id=str(getattr(case, "id", "") or "case"),
        title=str(getattr(case, "title", "") or getattr(case, "id", "") or "case"),
        vehicles=(vehicles[0], vehicles[1]),
        occluders=tuple(occluders),
        road=getattr(case, "road", None),
    )


SYNTHETIC_POI_NOTE = (
    "Manual POI: a synthetic perturbation of the geometric rule's, not a reconstructionist's "
    "placement (see cases/README.md)."
)
"""What the facts say for a case whose manual POI its provenance marks as synthetic."""


def synthetic_poi_note(case: Any) -> str:
    """:data:`SYNTHETIC_POI_NOTE` for a case whose contact rule is ``manual`` and whose
    provenance ``contact`` text starts with "SYNTHETIC" (the case library's manual POIs), else
    ""."""
    try:
        rule = case.collision.contact.rule
        text = str(case.provenance.get("contact", ""))
    except AttributeError:
        return ""
    return SYNTHETIC_POI_NOTE if rule == "manual" and text.startswith("SYNTHETIC") else ""
