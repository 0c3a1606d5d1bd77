"""Collision mitigation system (paper, "ADAS simulation") in vehicle 1 (``cms-1``) or 2 (``cms-2``):
ray sensor -> TTC below the threshold -> brake after the latency, built up over the lag to the
full deceleration (limited by the road's grip), held to standstill."""

from __future__ import annotations

from typing import Any

from crashviz.core.params import SimParams
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.systems import register_per_vehicle
from crashviz.sim.systems.base import braked_profile, ray_sensor, ttc_below


def brake(profile: Any, t_trigger: float, params: SimParams, road_friction: float) -> BrakedProfile:
    """The CMS brake on top of the case's speed profile from ``t_trigger`` + latency on."""
    c = params.cms
    return braked_profile(profile, t_trigger + c.latency, c.lag, c.deceleration, road_friction)


CMS = register_per_vehicle(
    "cms",
    "CMS",
    trigger_event="triggered",
    sense=ray_sensor,
    decide=ttc_below(lambda p: p.cms.ttc_threshold),
    intervene=brake,
    parameters=("sensor", "cms"),
)
