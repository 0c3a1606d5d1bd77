"""Forward collision warning in vehicle 1 (``fcw-1``) or 2 (``fcw-2``): the same ray sensor as the
CMS, a warning when the TTC of the detected vehicle drops below the warning threshold, then the
driver: brake onset after the reaction time, build-up to the driver's deceleration (limited by
the road's grip), held to standstill. Defaults and their sources: :class:`FCWParams`.

Events: ``warning`` (the decision), then ``brake_start`` and ``brake_full`` of the driver.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

from msgspec import Meta

from crashviz.core.params import Component, SimParams, register_component
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.systems import register_per_vehicle
from crashviz.sim.systems.base import braked_profile, ray_sensor, ttc_below


class FCWParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Forward collision warning: warns when the TTC of a detected object drops below
    ``ttc_threshold``; the driver reacts after ``reaction_time`` and brakes, building up over
    ``buildup`` to ``deceleration`` (limited by the road's grip) and holding it to standstill.

    Literature defaults (all configurable):
    - ``ttc_threshold`` 2.1 s: the warning time NHTSA's NCAP forward collision warning test asks
      for in its lead-vehicle-stopped scenario (NHTSA, Forward Collision Warning System
      Confirmation Test, 2013).
    - ``reaction_time`` 1.25 s: brake reaction time to an unexpected but common signal (M. Green,
      "How long does it take to stop?", Transportation Human Factors 2(3), 2000: about 0.7 s
      expected, 1.25 s unexpected, 1.5 s surprise).
    - ``deceleration`` 6.5 m/s^2 and ``buildup`` 0.4 s: ordinary drivers in an emergency brake
      well below the grip of a dry road and reach their peak within a few tenths of a second
      (Kiefer et al., Development and validation of functional definitions and evaluation
      procedures for collision warning/avoidance systems, CAMP, DOT HS 808 964, 1999).
    """

    component: ClassVar[str] = "fcw"
    prefix: ClassVar[str] = "fcw_"
    title: ClassVar[str] = "FCW"

    ttc_threshold: Annotated[float, Meta(ge=0.0, description="warn when TTC < this [s]")] = 2.1
    reaction_time: Annotated[
        float, Meta(ge=0.0, description="warning to the driver's brake onset [s]")
    ] = 1.25
    buildup: Annotated[float, Meta(ge=0.0, description="driver's brake build-up time [s]")] = 0.4
    deceleration: Annotated[
        float, Meta(gt=0.0, description="driver's full brake deceleration [m/s^2]")
    ] = 6.5


register_component(FCWParams)


def driver_brake(
    profile: Any, t_warning: float, params: SimParams, road_friction: float
) -> BrakedProfile:
    """The driver's brake on top of the case's speed profile, ``reaction_time`` after the warning."""
    f = params.part("fcw")
    t_brake = t_warning + f.reaction_time
    return braked_profile(profile, t_brake, f.buildup, f.deceleration, road_friction)


FCW = register_per_vehicle(
    "fcw",
    "FCW",
    trigger_event="warning",
    sense=ray_sensor,
    decide=ttc_below(lambda p: p.part("fcw").ttc_threshold),
    intervene=driver_brake,
    parameters=("sensor", "fcw"),
)
