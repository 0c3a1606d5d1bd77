"""The typed stages of a system, what an intervention gives the pipeline, and the stages
several systems share."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from crashviz.core.params import SimParams
from crashviz.core.units import G
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.cms import first_trigger
from crashviz.sim.sensor import Scan, scan_vehicle


@dataclass(frozen=True, eq=False)
class SenseInput:
    """What the sensor stage sees on frames [k0, k1): the equipped vehicle's CoG poses ``x, y,
    heading`` (n,) and its ``cog_to_front`` [m], the other vehicle's outline (n, 4, 2) and the
    static occluders (each (V, 2)). Object 0 of a scan is the other vehicle, k >= 1 occluder k-1."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    cog_to_front: float
    other: np.ndarray
    occluders: tuple[np.ndarray, ...]


@dataclass(frozen=True, eq=False)
class Detections:
    """Output of the sense stage on n frames: the ray ``scan`` and ``detected`` (n,) bool, whether
    the other vehicle is seen."""

    scan: Scan
    detected: np.ndarray


class StageError(TypeError):
    """A system's stage gave something the pipeline cannot run (e.g. an intervention that is not
    a braked profile); ``str()`` is one line naming the system. The CLI prints it as it is."""


@runtime_checkable
class Intervention(Protocol):
    """What the pipeline reads from an intervention stage's result: the equipped vehicle's speed
    profile from the act on, and the brake's phases.

    - ``speed_at(t)`` [m/s] and ``distance_at(t)`` [m along the path] at times ``t`` [s] (any
      shape): the vehicle's motion; before ``t_start`` they must be the case's own profile.
    - ``t_start`` [s]: the event ``brake_start``; ``lag`` [s]: ``brake_full`` at ``t_start +
      lag`` (logged when ``full`` > 0); ``full`` [m/s^2]: the full deceleration, which also
      brakes the vehicle's wheels after a crash; ``limit`` [m/s^2]: the road's grip limit;
      ``rest_time`` [s]: the event ``rest`` (inf if the vehicle never stops).
    - ``commanded(t)`` [m/s^2]: the brake's own deceleration, the replay's brake trace.

    :func:`braked_profile` (the package's one brake model, :class:`BrakedProfile`) builds the
    one the pipeline runs: the motion after the act is evaluated by the compiled kernels, which
    know that model's closed form, so another implementation is refused by the intervene stage
    (a TypeError naming the system). The batched study
    (:mod:`crashviz.sim.batch`) shares one simulation among the variants whose interventions have
    equal ``t_start``, ``lag``, ``full`` and ``limit`` at the same act frame, so an intervention
    must be determined by those values and the case's profile."""

    t_start: float
    lag: float
    full: float
    limit: float
    rest_time: float

    def speed_at(self, t: Any) -> np.ndarray: ...

    def distance_at(self, t: Any) -> np.ndarray: ...

    def commanded(self, t: Any) -> np.ndarray: ...


def braked_profile(
    profile: Any, t_start: float, lag: float, deceleration: float, road_friction: float
) -> BrakedProfile:
    """The package's brake model on top of the speed ``profile``: from ``t_start`` [s] the brake
    builds up linearly over ``lag`` [s] to ``deceleration`` [m/s^2], limited by the road's grip
    (``road_friction * G``), and holds it to standstill (:class:`BrakedProfile` says how it adds
    to what the driver does)."""
    limit = road_friction * G
    return BrakedProfile(profile, t_start, lag, min(deceleration, limit), limit)


SenseFn = Callable[[SenseInput, SimParams], Detections]
DecideFn = Callable[[np.ndarray, Detections, SimParams], int]
InterveneFn = Callable[[Any, float, SimParams, float], Intervention]


@dataclass(frozen=True, eq=False)
class SystemSpec:
    """One system: ``name`` as typed by users, ``label`` for people, the equipped ``vehicle``
    (0-based; None: no system, the baseline), the event its decision logs (``trigger_event``,
    e.g. ``triggered`` or ``warning``) and its three stages:

    - ``sense(inp, params) -> Detections`` on a block of frames;
    - ``decide(ttc, detections, params) -> k``: index of the first frame of the block at which the
      system acts, -1 for none (a one-shot latch: the simulation stops deciding after it);
    - ``intervene(profile, t_act, params, road_friction) -> Intervention``: the equipped
      vehicle's new speed profile from the act at ``t_act`` [s] on (closed form, so the rest of
      the run is evaluated in one batch), e.g. :func:`braked_profile`.

    ``family`` groups the variants of one system (``cms`` for ``cms-1`` and ``cms-2``): a study
    reports effectivity per family. ``parameters`` names the params components the system reads.
    """

    name: str
    label: str
    vehicle: int | None
    family: str = ""
    trigger_event: str = "triggered"
    sense: SenseFn | None = None
    decide: DecideFn | None = None
    intervene: InterveneFn | None = None
    parameters: tuple[str, ...] = field(default_factory=tuple)

    @property
    def active(self) -> bool:
        """Whether the system acts at all (False for the baseline)."""
        return self.vehicle is not None


def ray_sensor(inp: SenseInput, params: SimParams) -> Detections:
    """The paper's sensor stage: the ray fan of ``params.sensor`` from the equipped vehicle,
    closest hit only, so occluders block the view of the other vehicle."""
    scan = scan_vehicle(
        inp.x, inp.y, inp.heading, inp.cog_to_front, [inp.other, *inp.occluders], params.sensor
    )
    return Detections(scan, np.any(scan.hit == 0, axis=1))


@dataclass(frozen=True, eq=False)
class TTCBelow:
    """The decide stage :func:`ttc_below` builds. Its ``threshold`` is public so that the batched
    simulation (:mod:`crashviz.sim.batch`) can decide many variants at once over the same frames."""

    threshold: Callable[[SimParams], float]

    def __call__(self, ttc: np.ndarray, det: Detections, params: SimParams) -> int:
        return first_trigger(ttc, det.detected, self.threshold(params))


def ttc_below(threshold: Callable[[SimParams], float]) -> DecideFn:
    """A decide stage: act at the first frame with the other vehicle detected at a TTC below
    ``threshold(params)`` [s]."""
    return TTCBelow(threshold)
