"""The stages of the forward simulation, as public functions on one run state (:class:`Run`).

:func:`crashviz.sim.simulate.simulate_scenario` composes them for one run, and
:mod:`crashviz.sim.batch` composes the same functions for many runs that share work; there is no
second copy of any stage. In pipeline order (docs/simulation.md describes each):

1. motion, frame by frame: :func:`frame_times`, :func:`frames` (states, outlines, overlap and
   swept TTC of both vehicles, compiled in :mod:`crashviz.sim.kinematics`);
2. collision check: :func:`contact_bracket`, the first frame step with a contact (with the
   swept-TTC guard for grazes shorter than a frame), and :func:`decision_end`, the frames a
   system can decide on;
3. sense and decide: :func:`sense_and_decide` (the system's sensor and decision, chunk by chunk
   until it acts);
4. intervene: :func:`intervene` (the one-shot latch: the equipped vehicle's braked motion is
   closed-form from the act on, its frames are evaluated again in one batch);
5. collision: :func:`collide` (exact first contact :func:`refine_contact`, the penetration time,
   the contact :func:`choose_contact` and the impact :func:`impact_at`);
6. run-out: :func:`finish` (the collision, the wheels :func:`wheel_settings`, the post-crash
   phase :func:`run_out_to_rest`, or the smallest gap :func:`min_clearance` of an avoided run);
7. the result: :func:`trajectory` (the replay series) and :func:`assemble_result`.

The first-contact search is one: :func:`contact_bracket` then :func:`refine_contact`
(:func:`first_contact_bracket` runs the bracket for the case tools, which finish with
:func:`crashviz.model.contact.first_contact_time`, the bisection :func:`refine_contact` ends with).
The motions must be ones :func:`crashviz.sim.kinematics.pack` packs (every
:class:`crashviz.sim.motion.VehicleMotion`, braked or not): every stage runs the compiled kernels.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from crashviz.core.params import RunOutParams, SimParams
from crashviz.core.units import wrap_angle
from crashviz.model.contact import advance_pose, geometric_contact, outlines_overlap_batch
from crashviz.model.impact import VehicleState, impact
from crashviz.model.vehicle import Vehicle
from crashviz.sim import kinematics, systems
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.result import Event, SimResult, Trajectory
from crashviz.sim.runout import RunOut, WheelSetting, run_out
from crashviz.sim.scenario import CaseContact, Scenario
from crashviz.sim.sensor import Scan
from crashviz.sim.systems import Intervention, SenseInput, SystemSpec

__all__ = [
    "CHUNK",
    "CONTACT_MODES",
    "HEADING_TOL",
    "POSE_TOL",
    "Collision",
    "ContactChoice",
    "Frames",
    "Outcome",
    "PathMotion",
    "Run",
    "assemble_result",
    "at_case_configuration",
    "carried_contact",
    "choose_contact",
    "collide",
    "contact_bracket",
    "decision_end",
    "driver_deceleration",
    "finish",
    "first_contact_bracket",
    "frame_times",
    "frames",
    "horizon",
    "impact_at",
    "intervene",
    "min_clearance",
    "packed",
    "refine_contact",
    "run_out_after",
    "run_out_to_rest",
    "scenario_run_out",
    "sense",
    "sense_and_decide",
    "start",
    "states",
    "system_events",
    "trajectory",
    "wheel_settings",
]

CHUNK = 128
"""Frames scanned per sensor batch while a system is armed (no frame after the act is scanned
for the decision)."""


# --------------------------------------------------------------------------------------------
# Stage 1: motion, frame by frame
# --------------------------------------------------------------------------------------------


class PathMotion:
    """A path with a (possibly braked) speed profile: the motion interface the stages use
    (``path``, ``profile``, ``state_at``), as :class:`crashviz.sim.motion.VehicleMotion` has."""

    def __init__(self, path, profile):
        self.path = path
        self.profile = profile

    def state_at(self, t):
        s = self.profile.distance_at(t)
        v = self.profile.speed_at(t)
        x, y, h = self.path.pose_at(s)
        return x, y, h, v * np.cos(h), v * np.sin(h), v * self.path.curvature_at(s)


def horizon(sc: Scenario, params: SimParams) -> float:
    """The run's end [s]: ``params.horizon``, else the case's collision time plus
    ``params.extra_time``."""
    return params.horizon if params.horizon is not None else sc.collision_time + params.extra_time


def frame_times(t_end: float, dt: float) -> np.ndarray:
    """The frame times ``0, dt, ...`` up to and including ``t_end`` [s] (to 1e-9 frames)."""
    n = int(math.floor(t_end / dt + 1e-9)) + 1
    return np.arange(n) * dt


def _packed_motion(m: Any) -> np.ndarray:
    p = kinematics.packed_of(m)
    if p is None:
        raise TypeError(
            f"{type(m).__name__}: the simulation runs motions crashviz.sim.kinematics packs "
            "(a crashviz.sim.motion.Path with a SpeedProfile, braked or not)"
        )
    return p


def states(motions, t) -> np.ndarray:
    """(2, 6, N) states (x, y, heading, vx, vy, yaw_rate) of both vehicles at times ``t``
    (compiled, :func:`crashviz.sim.kinematics.states`)."""
    t = np.asarray(t, dtype=float)
    out = np.empty((len(motions), 6, t.size))
    for i, m in enumerate(motions):
        out[i] = kinematics.states(_packed_motion(m), t)
    return out


@functools.lru_cache(maxsize=256)
def _dims_of(length: float, width: float, cog_to_front: float) -> np.ndarray:
    d = np.array([length, width, cog_to_front])
    d.setflags(write=False)
    return d


def _dims(v: Vehicle) -> np.ndarray:
    return _dims_of(v.length, v.width, v.cog_to_front)


def packed(vehicles, motions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(motion1, motion2, dims1, dims2)``, the arguments of the compiled kernels of
    :mod:`crashviz.sim.kinematics` for two vehicles (:class:`crashviz.model.vehicle.Vehicle`) on
    their motions (TypeError for a motion it cannot pack)."""
    v1, v2 = vehicles
    return _packed_motion(motions[0]), _packed_motion(motions[1]), _dims(v1), _dims(v2)


def _overlap_at(vehicles, motions, t) -> np.ndarray:
    """(N,) bool: the outlines overlap or touch at times ``t`` (the contact module's test, as
    the case library)."""
    st = states(motions, t)
    o1 = kinematics.outlines(_dims(vehicles[0]), st[0])
    o2 = kinematics.outlines(_dims(vehicles[1]), st[1])
    return outlines_overlap_batch(o1.reshape(-1, 4, 2), o2.reshape(-1, 4, 2))


@dataclass(eq=False)
class Frames:
    """Per-frame signals of both vehicles on the frame times ``t``: states ``st`` (2, 6, N),
    outlines ``o1``, ``o2`` (N, 4, 2), whether the outlines overlap ``over`` (N,), and the swept
    TTC ``ttc`` (N,) between them (symmetric in the two vehicles)."""

    t: np.ndarray
    st: np.ndarray
    o1: np.ndarray
    o2: np.ndarray
    over: np.ndarray
    ttc: np.ndarray


def frames(vehicles, motions, t: np.ndarray) -> Frames:
    """Stage 1, motion: the :class:`Frames` of ``vehicles`` on ``motions`` at the times ``t``."""
    return Frames(t, *kinematics.frames(*packed(vehicles, motions), t))


# --------------------------------------------------------------------------------------------
# Stage 2: collision check (the first-contact search)
# --------------------------------------------------------------------------------------------


def contact_bracket(vehicles, motions, fr: Frames, dt: float) -> tuple[float, float] | None:
    """Stage 2, collision check: ``(t_free, t_overlap)`` around the first contact on the frames
    ``fr``, or None. A contact shorter than a frame (a grazing corner) can fall between two free
    frames: the swept TTC under the frame's velocities flags those steps, which are then
    sub-sampled at dt / 16. ``(t0, t0)`` when the outlines already touch at the first frame."""
    n = len(fr.t)
    if n == 0:
        return None
    k_over = int(fr.over.argmax())
    if not fr.over[k_over]:
        k_over = n
    guard = np.flatnonzero((fr.ttc[:k_over] > 0.0) & (fr.ttc[:k_over] < dt))
    for k in guard:
        if k + 1 >= n or k + 1 == k_over:
            continue
        sub = fr.t[k] + dt * np.arange(1, 16) / 16.0
        hit = _overlap_at(vehicles, motions, sub)
        if hit.any():
            j = int(np.argmax(hit))
            return (float(fr.t[k]) if j == 0 else float(sub[j - 1])), float(sub[j])
    if k_over == n:
        return None
    if k_over == 0:
        return float(fr.t[0]), float(fr.t[0])
    return float(fr.t[k_over - 1]), float(fr.t[k_over])


def refine_contact(vehicles, motions, t_lo: float, t_hi: float, tol: float = 1e-10) -> float:
    """The exact first contact [s] in ``(t_lo, t_hi]`` (a :func:`contact_bracket`): the compiled
    section search of :func:`crashviz.sim.kinematics.refine_contact` (64-way rounds scanned in
    time order), then the bisection of :func:`crashviz.model.contact.first_contact_time` to
    ``tol``. One transition from free to overlapping inside the bracket, as for bisection."""
    return kinematics.refine_contact(*packed(vehicles, motions), t_lo, t_hi, tol)


def first_contact_bracket(
    vehicles: Iterable[Vehicle], motions, t_end: float, dt: float
) -> tuple[float, float] | None:
    """``(t_free, t_overlap)`` around the first contact of two vehicles on their motions, by the
    simulation's own search (:func:`frames` on ``0, dt, ...`` below ``t_end``, then
    :func:`contact_bracket`). None if the outlines never touch, or already touch at t = 0. The
    bracket holds one transition from free to overlapping (refine it with
    :func:`refine_contact`, or with :func:`crashviz.model.contact.first_contact_time` as the case
    tools do)."""
    vehicles = tuple(vehicles)
    t = np.arange(0.0, t_end, dt)
    br = contact_bracket(vehicles, motions, frames(vehicles, motions, t), dt)
    if br is None or br[1] <= float(t[0]):
        return None
    return br


def decision_end(t: np.ndarray, bracket: tuple[float, float] | None) -> int:
    """Frames [0, k) are before the first contact: the ones a system can decide on."""
    n = len(t)
    return n if bracket is None else max(int(np.searchsorted(t, bracket[1], side="left")), 1)


# --------------------------------------------------------------------------------------------
# The run state, stages 3-4: sense and decide, intervene
# --------------------------------------------------------------------------------------------


@dataclass(eq=False)
class Run:
    """The state of one run as the stages fill it in: the motions (the equipped vehicle's braked
    once the system acts), the frames and the first-contact bracket on them, the act's time
    ``t_act`` and brake profile ``braked``, the sensor scan parts (for the replay) and the
    detections ``det`` the event log reads."""

    motions: list[Any]
    fr: Frames
    bracket: tuple[float, float] | None
    t_act: float | None = None
    braked: Intervention | None = None
    scan: list[Scan] | None = None
    det: np.ndarray | None = None


def start(sc: Scenario, t: np.ndarray, dt: float) -> Run:
    """Stages 1-2 on the case's own motion: the :class:`Run` every system starts from."""
    motions = list(sc.motions)
    fr = frames(sc.vehicles, motions, t)
    return Run(motions, fr, contact_bracket(sc.vehicles, motions, fr, dt))


def _sense_input(sc: Scenario, eq: int, fr: Frames, k0: int, k1: int) -> SenseInput:
    st = fr.st[:, :, k0:k1]
    other = fr.o2[k0:k1] if eq == 0 else fr.o1[k0:k1]
    return SenseInput(
        st[eq, 0], st[eq, 1], st[eq, 2], sc.vehicles[eq].cog_to_front, other, sc.occluders
    )


def sense(sc: Scenario, spec: SystemSpec, fr: Frames, k0: int, k1: int, params: SimParams):
    """Stage 3 (sense) on frames [k0, k1): the equipped vehicle's scan and its detections."""
    assert spec.sense is not None and spec.vehicle is not None
    return spec.sense(_sense_input(sc, spec.vehicle, fr, k0, k1), params)


def sense_and_decide(sc: Scenario, spec: SystemSpec, run: Run, params: SimParams) -> int:
    """Stage 3 (sense, decide) on the decision frames, in chunks of :data:`CHUNK` so that no
    frame after the act is scanned for the decision; fills ``run.scan`` and ``run.det`` and
    returns the frame of the act or -1."""
    assert spec.decide is not None
    k_dec = decision_end(run.fr.t, run.bracket)
    k_t = -1
    parts: list[Scan] = []
    dets: list[np.ndarray] = []
    k0 = 0
    while k0 < k_dec and k_t < 0:
        k1 = min(k0 + CHUNK, k_dec)
        d = sense(sc, spec, run.fr, k0, k1, params)
        parts.append(d.scan)
        dets.append(d.detected)
        k = spec.decide(run.fr.ttc[k0:k1], d, params)
        k_t = k0 + k if k >= 0 else -1
        k0 = k1
    run.scan = parts
    run.det = np.concatenate(dets)
    return k_t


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


def intervene(
    sc: Scenario,
    spec: SystemSpec,
    run: Run,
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
    if type(braked) is not BrakedProfile:  # the one brake model the compiled motion evaluates
        raise systems.StageError(
            f"system {spec.name}: intervene gave a {type(braked).__name__}, not a braked profile "
            "(crashviz.sim.systems.braked_profile)"
        )
    run.braked = braked
    run.motions = list(run.motions)
    run.motions[eq] = PathMotion(run.motions[eq].path, run.braked)
    j = k_t + 1
    # frames before j are the case's own; the other vehicle drives on unchanged, so its frames
    # are known; and nothing reads the frames after the first contact, so their evaluation
    # stops there
    fr = run.fr
    base = (fr.st, fr.o1, fr.o2, fr.over, fr.ttc)
    later = kinematics.frames(
        *packed(sc.vehicles, run.motions), t, base=base, start=j, fixed=1 - eq, stop_at_overlap=True
    )
    run.fr = Frames(t, *later)
    run.bracket = contact_bracket(sc.vehicles, run.motions, run.fr, params.dt)
    run.det = run.det[:j]  # the latched system no longer decides: the log ends at the act
    if params.record and run.scan is not None:
        # the replay shows the sensor up to the contact; the log does not depend on it
        k_end = decision_end(t, run.bracket)
        run.scan = _first_frames(run.scan, j)
        if k_end > j:
            run.scan.append(sense(sc, spec, run.fr, j, k_end, params).scan)


# --------------------------------------------------------------------------------------------
# Stage 5: collision (the first impact's POI and contact plane are one decision for the
# simulation and the reconstruction, crashviz.analysis.reconstruct.post_crash)
# --------------------------------------------------------------------------------------------


CONTACT_MODES = ("auto", "case", "rule")
"""Where the first impact's POI and contact plane come from (:func:`choose_contact`)."""
POSE_TOL = 1e-3
"""[m] A collision pose within this of the case's configuration is the case's pose."""
HEADING_TOL = 1e-4
"""[rad] A collision heading within this of the case's configuration is the case's heading."""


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


@dataclass(frozen=True, eq=False)
class Collision:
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


def collide(sc: Scenario, run: Run, mode: str = "auto") -> Collision | None:
    """Stage 5 (collision): the :class:`Collision` of the run (None without contact before the
    horizon), with the contact mode ``mode`` (:func:`choose_contact`)."""
    if run.bracket is None:
        return None
    t_lo, t_hi = run.bracket
    t_fc = refine_contact(sc.vehicles, run.motions, t_lo, t_hi) if t_hi > t_lo else t_hi
    s_fc = states(run.motions, np.array([t_fc]))[:, :, 0]
    cfg = []
    for i in range(2):
        x, y, h, vx, vy, w = (float(a) for a in s_fc[i])
        cfg.append((*advance_pose(x, y, h, vx, vy, w, sc.penetration_time), vx, vy, w))
    choice, res = impact_at(sc, cfg, mode)
    speeds = (math.hypot(cfg[0][3], cfg[0][4]), math.hypot(cfg[1][3], cfg[1][4]))
    return Collision(
        t_fc, t_fc + sc.penetration_time, cfg, choice.result, res, speeds, choice.source
    )


# --------------------------------------------------------------------------------------------
# Stage 6: run-out
# --------------------------------------------------------------------------------------------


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


def run_out_to_rest(
    sc: Scenario, col: Collision, params: SimParams, wheels: tuple[WheelSetting, WheelSetting]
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


def min_clearance(vehicles, motions, fr: Frames, sub: int = 64) -> tuple[float, float]:
    """``(distance [m], time [s])``: the smallest gap between the two outlines over the frames
    of a run without contact. The frame with the smallest gap is refined on ``sub`` sub-steps on
    each side (frame step / 64: at 10 ms frames and 20 m/s closing speed the refined minimum is
    within about 0.1 mm of the continuous one, the gap being smooth near a minimum); compiled,
    :func:`crashviz.sim.kinematics.min_clearance`."""
    return kinematics.min_clearance(*packed(vehicles, motions), fr.t, fr.o1, fr.o2, fr.over, sub)


@dataclass(frozen=True, eq=False)
class Outcome:
    """What a run's frames lead to, stages 5-6: the collision (None when avoided), the wheels
    and run-out after it with the run-out's events, the rest poses (2, 3) (the poses at the
    horizon when avoided) and, when avoided, the smallest gap ``(distance, time)``."""

    col: Collision | None
    wheels: tuple[WheelSetting, WheelSetting] | None
    runout: RunOut | None
    rest_events: list[Event]
    rest: np.ndarray
    clearance: tuple[float, float] | None


def finish(sc: Scenario, spec: SystemSpec, run: Run, params: SimParams) -> Outcome:
    """Stages 5-6 on a run whose frames are final: the collision (:func:`collide`), then the
    wheels (:func:`wheel_settings`, the system's brake profile for its vehicle) and the run-out
    to rest (:func:`run_out_to_rest`); without a collision the poses at the horizon and the
    smallest gap (:func:`min_clearance`)."""
    col = collide(sc, run, params.contact)
    if col is None:
        rest = run.fr.st[:, :3, -1].copy()
        clearance = min_clearance(sc.vehicles, run.motions, run.fr)
        return Outcome(None, None, None, [], rest, clearance)
    wheels = wheel_settings(sc, col.t_fc, params, braked=run.braked, equipped=spec.vehicle)
    runout, rest_events = run_out_to_rest(sc, col, params, wheels)
    return Outcome(col, wheels, runout, rest_events, runout.rest, None)


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------


def system_events(spec: SystemSpec, run: Run, t_end_pre: float) -> list[Event]:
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


def trajectory(
    run: Run, params: SimParams, col: Collision | None, runout: RunOut | None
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
        st_pre = np.concatenate([st[:, :, :k_pre], states(motions, np.array([t_fc]))], axis=2)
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


def assemble_result(
    sc: Scenario,
    system: str,
    run: Run,
    outcome: Outcome,
    t_end: float,
    trajectory: Trajectory | None = None,
) -> SimResult:
    """The :class:`crashviz.sim.result.SimResult` of a finished run: the event log (the system's
    events up to the first contact, the collision, the run-out's events, in time order) and
    every field (``t_end``: the run's :func:`horizon`). The one assembly
    :func:`crashviz.sim.simulate.simulate_scenario` and the batched path
    (:mod:`crashviz.sim.batch`) share."""
    col = outcome.col
    events = system_events(systems.get(system), run, col.t_fc if col is not None else t_end)
    if col is not None:
        events.append(Event(float(col.t_imp), "collision", None))
        events.extend(outcome.rest_events)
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
        rest=outcome.rest,
        trigger_time=run.t_act,
        horizon=float(t_end),
        trajectory=trajectory,
        runout=outcome.runout,
        wheels=outcome.wheels,
        clearance=outcome.clearance,
        contact_source=None if col is None else col.contact_source,
    )
