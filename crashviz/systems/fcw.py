"""Forward collision warning in vehicle 1 (``fcw-1``) or 2 (``fcw-2``): the same ray sensor as the
CMS, a warning when the TTC of the detected vehicle drops below the warning threshold, then the
driver: brake onset after the reaction time, build-up to the driver's deceleration (limited by
the road's grip), held to standstill. Defaults and their sources: :class:`crashviz.params.FCWParams`.

Events: ``warning`` (the decision), then ``brake_start`` and ``brake_full`` of the driver.
"""

from __future__ import annotations

from typing import Any

from crashviz.brake import BrakedProfile
from crashviz.params import SimParams
from crashviz.systems import register_per_vehicle
from crashviz.systems.base import ray_sensor, ttc_below
from crashviz.units import G


def driver_brake(
    profile: Any, t_warning: float, params: SimParams, road_friction: float
) -> BrakedProfile:
    """The driver's brake on top of the case's speed profile, ``reaction_time`` after the warning."""
    f = params.fcw
    return BrakedProfile(
        profile,
        t_warning + f.reaction_time,
        f.buildup,
        f.full_deceleration(road_friction),
        road_friction * G,
    )


FCW = register_per_vehicle(
    "fcw",
    "FCW",
    trigger_event="warning",
    sense=ray_sensor,
    decide=ttc_below(lambda p: p.fcw.ttc_threshold),
    intervene=driver_brake,
    parameters=("sensor", "fcw"),
)
