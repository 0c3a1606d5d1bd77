"""Virtual forward simulation of a junction case with a collision mitigation system (CMS).

Paper sections "Virtual forward simulation", "Sensor representation" and "ADAS simulation": start
at the beginning of the case's pre-crash motion (>= 5 s before the crash), drive the same motion,
equip one vehicle with a CMS (``cms-1``: vehicle 1, ``cms-2``: vehicle 2; ``baseline``: none) and
find out whether the vehicles still collide and how hard.

The pipeline per frame (dt = 10 ms by default) is explicit::

    motion -> sensor (ray fan, closest hit) -> CMS (TTC of the outlines, trigger)
           -> brake actuator (latency, linear build-up, full deceleration) -> collision check

Motion is analytic (paths and speed profiles, :mod:`crashviz.motion`; braking adds a closed-form
piecewise-polynomial speed profile, :class:`BrakedProfile`), so the stages run vectorized over
all frames instead of a Python loop per frame. That is exactly equivalent to stepping frame by
frame because the only feedback, the CMS trigger, is a one-shot latch: frames before the trigger
see the case's own motion; once it fires, the brake command is a fixed function of the trigger
time (the CMS brakes to standstill and never releases), so the rest of the run is known in closed
form and its frames are evaluated in one batch again.

Collision: the first frame whose outlines overlap (or, guarded by the swept TTC, a contact shorter
than a frame) is refined to the exact first contact by bisection
(:func:`crashviz.contact.first_contact_time`); both vehicles then move on for the penetration time
at constant CoG velocity and yaw rate (:func:`crashviz.contact.advance_pose`), the geometric rule
places POI and contact plane, and the impact model uses the case's restitution and friction. This
is the same procedure the case library's collision configurations were built with, so the
baseline reproduces each case's collision. Post-crash both vehicles run out to rest
(:mod:`crashviz.runout`). No contact before the horizon means the collision was avoided.

The result is a :class:`SimResult` (event log, impact, rest poses, and the time series the app
replays); :meth:`SimResult.to_dict` is the JSON contract of ``crashviz simulate --json``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from crashviz.cms import CMSParams, brake_deceleration, first_trigger, time_to_collision
from crashviz.runout import RunOut
from crashviz.sensor import SensorParams, scan_vehicle
from crashviz.units import G
from crashviz.vehicle import outline_world

System = Literal["baseline", "cms-1", "cms-2"]
SYSTEMS: tuple[str, ...] = ("baseline", "cms-1", "cms-2")
EVENT_KINDS = ("detected", "triggered", "brake_start", "brake_full", "collision", "rest")
_CHUNK = 128  # frames scanned per sensor batch while the CMS is armed


# --------------------------------------------------------------------------------------------
# Parameters and scenario
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimParams:
    """Forward-simulation settings (SI).

    ``dt`` [s]: sensor/CMS frame period and collision-check step. ``horizon`` [s]: end of the
    simulation on the case time axis; ``None`` means the case's collision time plus
    ``extra_time`` (a braked vehicle reaches the conflict zone later, so we look past the
    original crash). ``runout_limit`` [s]: longest post-crash run-out. ``record``: build the
    replay time series (off for studies, where only the result matters).
    """

    dt: float = 0.01
    horizon: float | None = None
    extra_time: float = 3.0
    runout_limit: float = 10.0
    sensor: SensorParams = field(default_factory=SensorParams)
    cms: CMSParams = field(default_factory=CMSParams)
    record: bool = True

    def __post_init__(self) -> None:
        if not (self.dt > 0.0 and math.isfinite(self.dt)):
            raise ValueError("simulation.dt: must be > 0")
        if self.horizon is not None and not (self.horizon > 0.0):
            raise ValueError("simulation.horizon: must be > 0")
        if not (self.extra_time >= 0.0):
            raise ValueError("simulation.extra_time: must be >= 0")
        if not (self.runout_limit >= 0.0):
            raise ValueError("simulation.runout_limit: must be >= 0")


@dataclass(frozen=True, eq=False)
class SimVehicle:
    """One vehicle of a scenario: parameters (kg, kg m^2, m) and its analytic pre-crash motion."""

    name: str
    mass: float
    yaw_inertia: float
    length: float
    width: float
    wheelbase: float
    cog_to_front: float
    motion: Any  # crashviz.motion.VehicleMotion (or anything with state_at / path / profile)

    def outline(self, x, y, heading) -> np.ndarray:
        return outline_world(self.length, self.width, self.cog_to_front, x, y, heading)


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything the simulation needs from a case, in plain form (built by :func:`scenario`)."""

    id: str
    vehicles: tuple[SimVehicle, SimVehicle]
    occluders: tuple[np.ndarray, ...]
    restitution: float
    friction: float
    road_friction: float
    penetration_time: float
    collision_time: float  # the case's own collision time [s], for the default horizon


def scenario(case) -> Scenario:
    """A :class:`Scenario` from a :class:`crashviz.case.Case` (motions built once)."""
    c = case.collision
    vehicles = tuple(
        SimVehicle(
            name=v.name,
            mass=float(v.mass),
            yaw_inertia=float(v.yaw_inertia),
            length=float(v.length),
            width=float(v.width),
            wheelbase=float(v.wheelbase),
            cog_to_front=float(v.cog_to_front),
            motion=case.motion(i),
        )
        for i, v in enumerate(case.vehicles)
    )
    return Scenario(
        id=case.id,
        vehicles=vehicles,  # type: ignore[arg-type]
        occluders=tuple(np.asarray(o.polygon, dtype=float) for o in case.occluders),
        restitution=float(c.restitution),
        friction=float(c.friction),
        road_friction=float(c.road_friction),
        penetration_time=float(c.penetration_time),
        collision_time=float(c.time),
    )


# --------------------------------------------------------------------------------------------
# Braked speed profile (closed form)
# --------------------------------------------------------------------------------------------


class BrakedProfile:
    """The case's speed profile plus the CMS brake, in closed form.

    Longitudinal acceleration after the brake starts at ``t_start`` [s]::

        a(t) = min(a_case(t), max(a_case(t) - a_brake(t), -a_limit))

    with ``a_brake`` rising linearly from 0 to ``full`` over ``lag`` [s] and held, and ``a_limit =
    mu_road * G``: the CMS deceleration adds to what the driver does, the total never exceeds the
    road's grip (unless the case itself already brakes harder), and speed never goes below zero
    (a stopped vehicle stays at rest while the total acceleration is <= 0). Between knots (case
    phase starts, brake start and full, the instants the friction limit starts to bind) the
    acceleration is linear in t, so speed and distance are exact quadratics and cubics.
    Before ``t_start`` every value is the case profile's own (bit for bit).
    """

    def __init__(self, nominal, t_start: float, lag: float, full: float, limit: float):
        self.nominal = nominal
        self.t_start = float(t_start)
        self.lag = float(lag)
        self.full = float(full)
        self.limit = float(limit)
        table = nominal.phase_table()
        phase_t = table["t_start"]
        phase_a = table["acceleration"]
        t_full = self.t_start + self.lag
        knots = {self.t_start}
        if self.lag > 0.0:
            knots.add(t_full)
        knots.update(float(t) for t in phase_t if t > self.t_start)
        if self.lag > 0.0 and self.full > 0.0:
            # where a_case - a_brake(t) reaches -limit inside the ramp
            for a_n in set(float(a) for a in phase_a):
                tc = self.t_start + self.lag * (a_n + self.limit) / self.full
                if self.t_start < tc < t_full:
                    knots.add(tc)
        ks = sorted(knots)
        self._k = np.array(ks)
        n = len(ks)
        self._v = np.zeros(n)
        self._d = np.zeros(n)
        self._alpha = np.zeros(n)
        self._beta = np.zeros(n)
        self._stop = np.full(n, np.inf)  # duration into the piece after which speed is 0
        v = float(nominal.speed_at(self.t_start))
        d = float(nominal.distance_at(self.t_start))
        last_stop: float | None = self.t_start if v <= 0.0 else None
        for i, k0 in enumerate(ks):
            k1 = ks[i + 1] if i + 1 < n else math.inf
            mid = k0 + (0.5 * (k1 - k0) if math.isfinite(k1) else 1.0)
            j = int(np.clip(np.searchsorted(phase_t, mid, side="right") - 1, 0, len(phase_a) - 1))
            alpha, beta = self._regime(float(phase_a[j]), k0, mid, t_full)
            self._v[i], self._d[i], self._alpha[i], self._beta[i] = v, d, alpha, beta
            tau_stop = self._stop_duration(v, alpha, beta)
            self._stop[i] = tau_stop
            length = k1 - k0
            tau = min(length, tau_stop)
            if math.isinf(tau):
                last_stop = None  # the last piece never stops (only with full = 0)
                break
            if tau_stop > 0.0 or v > 0.0:  # moving in this piece
                last_stop = k0 + tau_stop if tau_stop <= length else None
            d = d + v * tau + 0.5 * alpha * tau * tau + beta * tau**3 / 6.0
            v = 0.0 if tau_stop <= length else max(v + alpha * tau + 0.5 * beta * tau * tau, 0.0)
        self.rest_time = math.inf if last_stop is None else float(last_stop)
        """Time [s] from which the vehicle stays at rest (inf if it never stops)."""

    def _regime(self, a_n: float, k0: float, mid: float, t_full: float) -> tuple[float, float]:
        """Acceleration a(k0 + tau) = alpha + beta * tau on the piece starting at k0."""
        if a_n <= -self.limit:
            return a_n, 0.0
        if self.lag > 0.0 and mid < t_full:
            brk_mid = self.full * (mid - self.t_start) / self.lag
            if a_n - brk_mid < -self.limit:
                return -self.limit, 0.0
            slope = self.full / self.lag
            return a_n - slope * (k0 - self.t_start), -slope
        return max(a_n - self.full, -self.limit), 0.0

    @staticmethod
    def _stop_duration(v: float, alpha: float, beta: float) -> float:
        """First tau > 0 with v + alpha tau + beta tau^2 / 2 = 0 (inf if none); 0 when at rest
        and not accelerating."""
        if v <= 0.0 and alpha <= 0.0:
            return 0.0
        if beta == 0.0:
            return -v / alpha if alpha < 0.0 else math.inf
        disc = alpha * alpha - 2.0 * beta * v  # beta < 0, v >= 0 -> disc >= alpha^2
        return (-alpha - math.sqrt(disc)) / beta

    def _eval(self, t):
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self._k, t, side="right") - 1, 0, len(self._k) - 1)
        tau = np.clip(t - self._k[i], 0.0, self._stop[i])
        v0, a, b = self._v[i], self._alpha[i], self._beta[i]
        v = np.maximum(v0 + a * tau + 0.5 * b * tau * tau, 0.0)
        d = self._d[i] + v0 * tau + 0.5 * a * tau * tau + b * tau**3 / 6.0
        return t, v, d

    def speed_at(self, t) -> np.ndarray:
        """Speed [m/s] at time ``t`` [s] (any shape)."""
        t, v, _ = self._eval(t)
        return np.where(t <= self.t_start, self.nominal.speed_at(t), v)

    def distance_at(self, t) -> np.ndarray:
        """Distance [m] along the path since t = 0 at time ``t`` [s] (any shape)."""
        t, _, d = self._eval(t)
        return np.where(t <= self.t_start, self.nominal.distance_at(t), d)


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
    ``impact``: :class:`crashviz.impact.ImpactResult` or None; ``contact``: the geometric rule's
    :class:`crashviz.contact.ContactResult` at the collision configuration.
    ``rest`` (2, 3): rest poses after the run-out, or the poses at the horizon when avoided.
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

    def to_dict(self) -> dict[str, Any]:
        """The JSON contract of ``crashviz simulate --json``."""
        imp = None
        if self.impact is not None:
            imp = self.impact.to_dict()
            imp["poi"] = [float(self.contact.poi[0]), float(self.contact.poi[1])]
            imp["contact_plane_angle"] = float(self.contact.contact_plane_angle)
            imp["overlap_area"] = float(self.contact.overlap_area)
            imp["contact_rule_case"] = self.contact.case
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
            "events": [e.to_dict() for e in self.events],
            "rest": [[float(v) for v in row] for row in self.rest],
        }

    def delta_v(self) -> tuple[float, float]:
        """|delta-v| [m/s] of both vehicles (0, 0 when avoided): what studies average."""
        if self.impact is None:
            return (0.0, 0.0)
        return self.impact.delta_v_abs


# --------------------------------------------------------------------------------------------
# The pipeline
# --------------------------------------------------------------------------------------------


def _states(motions, t):
    """Stage 1, motion: (2, 6, N) states (x, y, heading, vx, vy, yaw_rate) of both vehicles."""
    return np.stack([np.stack(m.state_at(t)) for m in motions])


def _outlines(sc: Scenario, st: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (
        sc.vehicles[0].outline(st[0, 0], st[0, 1], st[0, 2]),
        sc.vehicles[1].outline(st[1, 0], st[1, 1], st[1, 2]),
    )


def _overlap(o1, o2) -> np.ndarray:
    """(N,) bool: outlines overlap or touch (the contact module's test, as the case library)."""
    from crashviz.contact import outlines_overlap_batch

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
    k_over = int(np.argmax(fr.over)) if fr.over.any() else n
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
    narrows the bracket, then :func:`crashviz.contact.first_contact_time` (the library's
    bisection) checks it and finishes to ``tol``. Same assumption as bisection: one transition
    from free to overlapping inside the bracket."""
    from crashviz.contact import first_contact_time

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


def _sense(sc: Scenario, eq: int, fr: _Frames, k0: int, k1: int, params: SimParams):
    """Stages 2-3 on frames [k0, k1): the equipped vehicle's scan and whether it detects the
    other vehicle (object 0; occluder k is object k + 1)."""
    st = fr.st[:, :, k0:k1]
    other = fr.o2[k0:k1] if eq == 0 else fr.o1[k0:k1]
    veh = sc.vehicles[eq]
    scan = scan_vehicle(
        st[eq, 0], st[eq, 1], st[eq, 2], veh.cog_to_front, [other, *sc.occluders], params.sensor
    )
    return scan, np.any(scan.hit == 0, axis=1)


def simulate_scenario(sc: Scenario, system: str, params: SimParams = SimParams()) -> SimResult:
    """Run one forward simulation of ``sc`` with ``system`` in :data:`SYSTEMS`."""
    from crashviz.contact import advance_pose, geometric_contact
    from crashviz.impact import VehicleState, impact

    if system not in SYSTEMS:
        raise ValueError(f"system: must be one of {', '.join(SYSTEMS)}, got {system!r}")
    eq = None if system == "baseline" else int(system[-1]) - 1
    dt = params.dt
    horizon = (
        params.horizon if params.horizon is not None else sc.collision_time + params.extra_time
    )
    n = int(math.floor(horizon / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    motions = [v.motion for v in sc.vehicles]

    # stage 1 (motion) and 5 (collision check) on the case's own motion, every frame
    fr = _Frames.evaluate(sc, motions, t)
    br = _contact_bracket(sc, motions, fr, dt)
    t_trigger = None
    braked = None
    scan = det = None
    if eq is not None:
        # stages 2-3 (sensor, CMS) on the decision frames, those before the first contact, in
        # chunks so that no frame after the trigger is scanned for the decision
        k_dec = n if br is None else max(int(np.searchsorted(t, br[1], side="left")), 1)
        k_t = -1
        parts, dets = [], []
        k0 = 0
        while k0 < k_dec and k_t < 0:
            k1 = min(k0 + _CHUNK, k_dec)
            part, d = _sense(sc, eq, fr, k0, k1, params)
            parts.append(part)
            dets.append(d)
            k = first_trigger(fr.ttc[k0:k1], d, params.cms.ttc_threshold)
            k_t = k0 + k if k >= 0 else -1
            k0 = k1
        scan = parts
        det = np.concatenate(dets)
        if k_t >= 0:
            # stage 4 (brake): the latch fires; the braked motion is closed-form from here on
            t_trigger = float(t[k_t])
            braked = BrakedProfile(
                motions[eq].profile,
                t_trigger + params.cms.latency,
                params.cms.lag,
                params.cms.full_deceleration(sc.road_friction),
                sc.road_friction * G,
            )
            motions = list(motions)
            motions[eq] = _Motion(motions[eq].path, braked)
            j = k_t + 1
            fr = fr.splice(j, _Frames.evaluate(sc, motions, t[j:]))
            br = _contact_bracket(sc, motions, fr, dt)
            det = det[:j]  # the latched CMS no longer decides: the log ends at the trigger
            if params.record:
                # the replay shows the sensor up to the contact; the log does not depend on it
                k_end = n if br is None else max(int(np.searchsorted(t, br[1], side="left")), 1)
                scan = _first_frames(scan, j)
                if k_end > j:
                    scan.append(_sense(sc, eq, fr, j, k_end, params)[0])

    # collision: exact first contact, penetration, geometric rule, impact model
    collided = br is not None
    t_fc = t_imp = None
    res = contact = cfg = None
    speeds = None
    if br is not None:
        t_lo, t_hi = br
        t_fc = _refine_contact(sc, motions, t_lo, t_hi) if t_hi > t_lo else t_hi
        s_fc = _states(motions, np.array([t_fc]))[:, :, 0]
        cfg = []
        for i in range(2):
            x, y, h, vx, vy, w = (float(a) for a in s_fc[i])
            cfg.append((*advance_pose(x, y, h, vx, vy, w, sc.penetration_time), vx, vy, w))
        t_imp = t_fc + sc.penetration_time
        contact = geometric_contact(
            sc.vehicles[0].outline(*cfg[0][:3]), sc.vehicles[1].outline(*cfg[1][:3])
        )
        if contact.contact and contact.poi is not None and contact.contact_plane_angle is not None:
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
                v1, v2, poi=contact.poi, contact_plane_angle=contact.contact_plane_angle,
                restitution=sc.restitution, friction=sc.friction,
            )  # fmt: skip
        speeds = (math.hypot(cfg[0][3], cfg[0][4]), math.hypot(cfg[1][3], cfg[1][4]))

    # event log
    events: list[Event] = []
    t_end_pre = t_fc if t_fc is not None else horizon
    who = None if eq is None else eq + 1
    if det is not None and len(det):
        rising = np.flatnonzero(det & ~np.concatenate([[False], det[:-1]]))
        events.extend(Event(float(t[k]), "detected", who) for k in rising)
    if braked is not None and t_trigger is not None:
        events.append(Event(t_trigger, "triggered", who))
        if braked.t_start <= t_end_pre:
            events.append(Event(braked.t_start, "brake_start", who))
        t_full = braked.t_start + braked.lag
        if t_full <= t_end_pre and braked.full > 0.0:
            events.append(Event(t_full, "brake_full", who))
        if braked.rest_time <= t_end_pre:
            events.append(Event(float(braked.rest_time), "rest", who))
    runout = None
    if cfg is not None and t_imp is not None:
        events.append(Event(float(t_imp), "collision", None))
        if res is not None:
            vpost, wpost = res.velocity_post, res.yaw_rate_post
        else:  # touching without overlap after the penetration time: no impulse exchanged
            vpost = ((cfg[0][3], cfg[0][4]), (cfg[1][3], cfg[1][4]))
            wpost = (cfg[0][5], cfg[1][5])
        v = sc.vehicles
        runout = RunOut.start(
            t_imp,
            [cfg[0][:2], cfg[1][:2]],
            [cfg[0][2], cfg[1][2]],
            vpost,
            wpost,
            [v[0].mass, v[1].mass],
            [v[0].yaw_inertia, v[1].yaw_inertia],
            [v[0].wheelbase, v[1].wheelbase],
            sc.road_friction,
        )
        t_limit = t_imp + params.runout_limit
        rest_t = runout.rest_time()
        for i in range(2):
            if rest_t[i] <= t_limit:
                events.append(Event(float(rest_t[i]), "rest", i + 1))
        rest = runout.rest_pose(t_limit)
    else:
        rest = fr.st[:, :3, -1].copy()
    events.sort(key=lambda e: (e.t, EVENT_KINDS.index(e.kind), e.vehicle or 0))

    traj = None
    if params.record:
        traj = _trajectory(motions, fr, braked, params, scan, det, t_fc, t_imp, cfg, runout)
    return SimResult(
        case=sc.id,
        system=system,
        collision=collided,
        time=None if t_imp is None else float(t_imp),
        first_contact_time=t_fc,
        impact=res,
        contact=contact,
        impact_speeds=speeds,
        events=tuple(events),
        rest=rest,
        trigger_time=t_trigger,
        horizon=float(horizon),
        trajectory=traj,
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


def _trajectory(motions, fr, braked, params, scan, det, t_fc, t_imp, cfg, runout) -> Trajectory:
    """Assemble the replay series: pre-crash frames (t < first contact), first contact, the
    collision configuration, then the run-out at dt until both vehicles rest (or the limit)."""
    dt = params.dt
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
    if cfg is not None and runout is not None:
        pose.append(np.array([[c[0], c[1], c[2]] for c in cfg])[None])
        speed.append(np.array([[math.hypot(c[3], c[4]) for c in cfg]]))
        phase.append(np.ones(1, np.int8))
        times.append(np.array([t_imp]))
        t_rest = float(min(runout.rest_time().max(), t_imp + params.runout_limit))
        tr = t_imp + dt * np.arange(1, int(math.floor((t_rest - t_imp) / dt)) + 1)
        if len(tr) == 0 or tr[-1] < t_rest:
            tr = np.append(tr, t_rest)
        pos, h, _, _, sp = runout.state_at(tr)
        pose.append(np.concatenate([pos, h[..., None]], axis=-1))
        speed.append(sp)
        phase.append(np.full(len(tr), 2, np.int8))
        times.append(tr)
    tt = np.concatenate(times)
    brake = np.zeros(len(tt))
    if braked is not None:
        brake[: len(t_pre)] = brake_deceleration(
            t_pre, braked.t_start - params.cms.latency, params.cms, braked.full
        )
        brake[len(t_pre) :] = np.nan  # no CMS state after the impact
    sensor_frame = np.full(len(tt), -1, dtype=np.int64)
    r = params.sensor.rays
    if scan is not None:
        from crashviz.sensor import Scan

        scan = Scan.concatenate(scan)
        m = min(len(scan.hit), k_pre)
        sensor_frame[:m] = np.arange(m)
        ray_origin, ray_end, ray_hit = scan.origin[:m], scan.end_points()[:m], scan.hit[:m]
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
    table: Mapping[str, Any] | None, base: SimParams = SimParams(), where: str = "simulation"
) -> SimParams:
    """Overlay a ``[simulation]`` table onto ``base``. Keys: ``dt``, ``horizon``, ``extra_time``,
    ``runout_limit``, ``[simulation.cms]`` (``ttc_threshold``, ``deceleration``, ``latency``,
    ``lag``) and ``[simulation.sensor]`` (``rays``, ``opening_deg``, ``range``, ``mount``,
    ``yaw_deg``). Raises ValueError naming ``where.key`` for unknown keys or bad values."""
    from crashviz.units import rad

    if not table:
        return base
    top = {"dt", "horizon", "extra_time", "runout_limit", "cms", "sensor"}
    for k in table:
        if k not in top:
            raise ValueError(f"{where}.{k}: unknown key (known: {', '.join(sorted(top))})")
    kw: dict[str, Any] = {}
    for k in ("dt", "horizon", "extra_time", "runout_limit"):
        if k in table:
            kw[k] = _num(table[k], f"{where}.{k}")
    cms = base.cms
    if "cms" in table:
        sub = _table(table["cms"], f"{where}.cms")
        known = {"ttc_threshold", "deceleration", "latency", "lag"}
        for k in sub:
            if k not in known:
                raise ValueError(
                    f"{where}.cms.{k}: unknown key (known: {', '.join(sorted(known))})"
                )
        try:
            cms = replace(cms, **{k: _num(v, f"{where}.cms.{k}") for k, v in sub.items()})
        except ValueError as exc:
            raise ValueError(f"{where}.{exc}") from None
    sensor = base.sensor
    if "sensor" in table:
        sub = _table(table["sensor"], f"{where}.sensor")
        known = {"rays", "opening_deg", "range", "mount", "yaw_deg"}
        skw: dict[str, Any] = {}
        for k, v in sub.items():
            if k not in known:
                raise ValueError(
                    f"{where}.sensor.{k}: unknown key (known: {', '.join(sorted(known))})"
                )
            if k == "rays":
                if not isinstance(v, int) or isinstance(v, bool):
                    raise ValueError(f"{where}.sensor.rays: must be an integer")
                skw["rays"] = v
            elif k == "opening_deg":
                skw["opening"] = rad(_num(v, f"{where}.sensor.opening_deg"))
            elif k == "yaw_deg":
                skw["yaw"] = rad(_num(v, f"{where}.sensor.yaw_deg"))
            elif k == "range":
                skw["range"] = _num(v, f"{where}.sensor.range")
            else:
                if not (isinstance(v, list | tuple) and len(v) == 2):
                    raise ValueError(f"{where}.sensor.mount: must be [x, y] in the vehicle frame")
                skw["mount"] = (
                    _num(v[0], f"{where}.sensor.mount[0]"),
                    _num(v[1], f"{where}.sensor.mount[1]"),
                )
        try:
            sensor = replace(sensor, **skw)
        except ValueError as exc:
            raise ValueError(f"{where}.{exc}") from None
    try:
        return replace(base, cms=cms, sensor=sensor, **kw)
    except ValueError as exc:
        raise ValueError(str(exc).replace("simulation.", f"{where}.", 1)) from None


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}: must be a finite number")
    return float(v)


def _table(v: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise ValueError(f"{where}: must be a table")
    return v


def simulate(case, system: str = "baseline", params: SimParams | None = None) -> SimResult:
    """Forward-simulate a :class:`crashviz.case.Case` (or a :class:`Scenario`).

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
            params = replace(params_from_mapping(table, where=f"{sc.id}: simulation"), record=False)
        prepared.append((sc, system, params))
    if workers <= 1 or len(prepared) < 2:
        return [simulate_scenario(*p) for p in prepared]
    from concurrent.futures import ProcessPoolExecutor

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
    :func:`crashviz.contact.first_contact_time`)."""
    sc: Any = _Bodies(tuple(vehicles))
    t = np.arange(0.0, t_end, dt)
    fr = _Frames.evaluate(sc, motions, t)
    br = _contact_bracket(sc, motions, fr, dt)
    if br is None or br[1] <= float(t[0]):
        return None
    return br
