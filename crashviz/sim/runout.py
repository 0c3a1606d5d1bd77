"""Post-crash phase: both vehicles run out to rest on four tyres, and every further contact is an
impact of its own.

Vehicle model (documented choices; docs/simulation.md has the sketch):

- Each vehicle is a planar rigid body (mass, yaw inertia about the CoG) on four tyre contacts
  at the wheel centres: front axle ``a = cog_to_front_axle`` ahead of the CoG, rear axle
  ``b = wheelbase - a`` behind it, each wheel ``track / 2`` to the side. The static load split
  follows from the CoG position, ``N_front = m G b / (2 L)`` per front wheel and
  ``N_rear = m G a / (2 L)`` per rear wheel; no load transfer. Wheels are not steered after the
  impact (each wheel's longitudinal axis is the vehicle's heading).
- A wheel is in one of three states (:data:`WHEEL_STATES`):

  ``locked``
      Coulomb friction ``mu_road N`` against the wheel's sliding velocity (any direction).
  ``rolling``
      Longitudinal rolling resistance ``c_rr N`` (:attr:`RunOutParams.rolling_resistance`); a
      lateral force from the slip angle ``alpha ~ v_lat / |v_long|`` with a linear cornering
      stiffness per unit load (:attr:`RunOutParams.cornering_stiffness`) up to ``mu_road N``;
      longitudinal and lateral force together never leave the friction circle ``mu_road N``.
  ``braked``
      A rolling wheel with a longitudinal brake force ``N d / G`` for the vehicle deceleration
      ``d`` (so four braked wheels decelerate the vehicle at ``d``, an ABS-like brake that keeps
      lateral grip), again inside the friction circle.

- Integration: linearly implicit (semi-implicit) Euler as the base step. Every tyre force is
  written as ``-d v_wheel`` with a non-negative damping ``d`` (``d = mu N / |v|`` for Coulomb
  friction, regularised below :data:`SLIP_SPEED`, taken at a predicted end-of-step velocity
  where a wheel slides), and the new velocity solves ``(M + h K) v' = M v`` with
  ``K = sum J^T D J`` symmetric positive semi-definite; the pose moves with the mean of the start
  and end velocities. So a force can never reverse a motion within a step (no chattering around
  standstill). Each step is taken once whole and once as two halves (step doubling): their
  difference is the error estimate that sets the step (at most
  :attr:`RunOutParams.tolerance`, 1 mm, per step; velocity errors weighted by
  :data:`ERROR_TIME`), and the result is their Richardson extrapolation (second order), except
  where that would raise the kinetic energy above the start of the step or the step ends at rest
  (then the two halves: the energy of each vehicle never increases between impacts). Steps are
  at most :attr:`RunOutParams.coarse_step` (10 ms) far from contacts and at most
  :attr:`RunOutParams.step` (0.4 ms) while a contact is ongoing or could start within a longer
  step (the outlines' gap is below how far they can move in it). A vehicle is at rest once its
  CoG speed is below :attr:`RunOutParams.rest_speed` and its yaw rate below
  :attr:`RunOutParams.rest_yaw_rate`; it stays there until something hits it. The run-out ends
  when both rest or at the limit (``SimParams.runout_limit``).
- Wheel switches: a :class:`WheelSetting` may change its wheels at a time after the impact (the
  default for a driver who was not braking: rolling, then braked after the post-crash reaction
  time); no step crosses that instant.

Secondary impacts: after every step the outlines of the two vehicles, and of each vehicle and
each static obstacle (a case's occluders: buildings, parked vehicles, walls; any simple polygon), are
tested for overlap. A new contact (the bodies were apart one step earlier) is handled like the
first impact of the simulation: the first touch is found by bisection inside the step, the
touching bodies move on for the penetration time at constant velocity and yaw rate (the other
vehicle keeps running out), the geometric rule gives POI and contact plane, and the impact model
exchanges the impulse with the case's restitution and inter-vehicle friction (the fixed-obstacle
branch, infinite mass, for an obstacle). While two bodies stay overlapping, the rule is applied
again at every step; a contact whose POIs separate exchanges nothing.

Guard against chattering: a contact whose normal approach speed at the POI is below
:attr:`RunOutParams.min_approach_speed` (0.5 m/s), or that comes within :data:`MERGE_WINDOW`
(50 ms) of the pair's last listed impact (the first impact of the simulation included), is a
persistent contact, not an impact: it is resolved by the same impact model, perfectly plastic
(restitution 0, same friction), so the bodies cannot move into each other, but it is not listed.
Two vehicles resting, pushing or grinding against each other therefore exchange contact impulses
step by step (counted, and their delta-v summed, in :attr:`RunOut.persistent_delta_v`, which is
part of a run's total delta-v), never an impact per step. A new contact is probed first: only
one fast enough to be an impact gets the penetration phase (tyres off, constant velocity); a
slower one is an ongoing contact from the touch on, resolved step by step with the tyres working.
Ongoing contacts are resolved on the velocities the tyres have just produced, at the poses of the
start of the step, so pushing vehicles do not sink into each other.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from crashviz.core.params import RunOutParams
from crashviz.core.units import G
from crashviz.model.contact import (
    contact_convex_into,
    contact_polygon,
    contact_workspace,
    overlap_convex,
    overlap_polygon,
)
from crashviz.model.impact import COL, solve_one
from crashviz.model.vehicle import outline_local

__all__ = [
    "LOCKED",
    "ROLLING",
    "BRAKED",
    "WHEEL_STATES",
    "SLIP_SPEED",
    "TRACK_RATIO",
    "Impact",
    "RunOut",
    "WheelSetting",
    "run_out",
    "wheel_layout",
]

LOCKED, ROLLING, BRAKED = 0, 1, 2
WHEEL_STATES = ("locked", "rolling", "braked")
"""Names of the wheel states, indexed by :data:`LOCKED`, :data:`ROLLING`, :data:`BRAKED`."""

SLIP_SPEED = 0.01
"""Sliding speed [m/s] below which Coulomb friction is regularised to a linear law (a numerical
guard only: it is below the rest speed, so a vehicle stops before the regularisation matters)."""

TRACK_RATIO = 0.85
"""Default track width as a fraction of the outline width when a vehicle gives none (our
estimate: passenger cars have a track of about 85 % of their body width, e.g. 1.53 m on 1.80 m)."""

FRONT_OVERHANG_SHARE = 0.5
"""Default share of (length - wheelbase) ahead of the front axle when a vehicle gives no
``cog_to_front_axle``: the wheelbase centred in the outline (the passenger cars of the case
library's vehicle table have a mean share of 0.487)."""

MAX_IMPACTS = 64
"""Most listed impacts one run-out holds; more stop the run-out with a warning flag."""

MERGE_WINDOW = 0.05
"""Time [s] after a listed impact of a pair (the first impact of the simulation included) within
which every further exchange of that pair is part of the same collision, not a new impact: it is
resolved as a persistent contact (plastic, counted in :attr:`RunOut.persistent_delta_v`). It stops
the re-resolution of a rotating contact from listing an "impact" per step (chattering). 50 ms is
about the duration of a car-to-car crash pulse (the paper's model takes it as instantaneous; the
penetration phase it replaces is 30 ms)."""

ERROR_TIME = 1.0
"""Time scale [s] that turns a velocity error of a step into a position error in the step control
(a velocity error ``dv`` moves the rest pose by about ``dv`` times the time left to rest, which is
of the order of a second after a junction crash)."""

MIN_STEP = 1e-5
"""Smallest step [s] the error control takes (a guard: never reached on the library)."""

CONTACT_TOLERANCE_FACTOR = 10.0
"""A contact step (an ongoing contact exchanging impulses) is accepted when the difference of the
whole step and its two halves is below this factor times :attr:`RunOutParams.tolerance`: the
plastic contact impulses are not smooth in the step, and the factor keeps the contact phases at
a cost close to the fixed-step scheme while the library's rest poses still converge to
millimetres (docs/simulation.md)."""

# Output layout of one listed impact (rows of the kernel's impact buffer)
_I_FIELDS = (
    "t", "kind", "i", "j", "poi_x", "poi_y", "angle", "sliding",
    "dvx_i", "dvy_i", "dvx_j", "dvy_j", "dw_i", "dw_j", "area", "approach", "case",
)  # fmt: skip
_IC = {name: k for k, name in enumerate(_I_FIELDS)}
_NI = len(_I_FIELDS)


# --------------------------------------------------------------------------------------------
# Vehicle layout and wheel settings
# --------------------------------------------------------------------------------------------


def wheel_layout(vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Wheel centres in the vehicle frame (4, 2) [m], order front-left, front-right, rear-left,
    rear-right, and their static loads (4,) [N] from the CoG position (no load transfer)."""
    a = getattr(vehicle, "cog_to_front_axle", None)
    if a is None:
        a = vehicle.cog_to_front - FRONT_OVERHANG_SHARE * (vehicle.length - vehicle.wheelbase)
    track = getattr(vehicle, "track", None)
    if track is None:
        track = TRACK_RATIO * vehicle.width
    L = float(vehicle.wheelbase)
    a = float(a)
    b = L - a
    if not (0.0 < a < L):
        raise ValueError(
            f"{vehicle.name}: CoG-to-front-axle {a:.3f} m must lie inside the wheelbase {L} m"
        )
    half = 0.5 * float(track)
    pos = np.array([[a, half], [a, -half], [-b, half], [-b, -half]])
    w = float(vehicle.mass) * G
    load = np.array([w * b / (2 * L), w * b / (2 * L), w * a / (2 * L), w * a / (2 * L)])
    return pos, load


@dataclass(frozen=True)
class WheelSetting:
    """The state of each wheel of one vehicle during the run-out: ``states`` (4,) names from
    :data:`WHEEL_STATES` (front-left, front-right, rear-left, rear-right) and the vehicle
    deceleration [m/s^2] that braked wheels ask for; optionally a switch ``after`` seconds from
    the start of the run-out (the impact) to the states ``then`` at ``then_deceleration`` (e.g.
    the driver brakes after a reaction time)."""

    states: tuple[str, str, str, str]
    deceleration: float = 0.0
    then: tuple[str, str, str, str] | None = None
    then_deceleration: float = 0.0
    after: float = math.inf

    @classmethod
    def uniform(cls, state: str, deceleration: float = 0.0) -> WheelSetting:
        return cls((state, state, state, state), float(deceleration))

    def codes(self) -> np.ndarray:
        return np.array([WHEEL_STATES.index(s) for s in self.states], dtype=np.int64)

    def then_codes(self) -> np.ndarray:
        states = self.states if self.then is None else self.then
        return np.array([WHEEL_STATES.index(s) for s in states], dtype=np.int64)

    @staticmethod
    def _text(states: tuple[str, ...], deceleration: float) -> str:
        first = states[0]
        text = first if all(s == first for s in states) else "/".join(states)
        if "braked" in states:
            text += f" at {deceleration:g} m/s^2"
        return text

    def describe(self) -> str:
        text = self._text(self.states, self.deceleration)
        if self.then is not None and math.isfinite(self.after):
            text += f", {self._text(self.then, self.then_deceleration)} after {self.after:g} s"
        return text


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _solve_velocity(c, s, vx, vy, w, ux0, uy0, w0, h, m, inertia, wp, load, mode, dec, mu, crr, kc):
    """New velocity (vx', vy', w') from ``(M + h K) v' = M v0`` with the tyre damping K taken at
    the velocity (vx, vy, w) and heading psi, and whether any wheel slides (locked, or its force
    at the friction limit)."""
    k00 = 0.0
    k01 = 0.0
    k02 = 0.0
    k11 = 0.0
    k12 = 0.0
    k22 = 0.0
    sliding = False
    for i in range(4):
        rx = c * wp[i, 0] - s * wp[i, 1]
        ry = s * wp[i, 0] + c * wp[i, 1]
        ux = vx - w * ry
        uy = vy + w * rx
        u = c * ux + s * uy  # longitudinal wheel velocity
        lat = -s * ux + c * uy  # lateral wheel velocity
        n = load[i]
        fmax = mu * n
        if mode[i] == 0:  # locked: isotropic Coulomb friction
            dl = fmax / max(math.hypot(u, lat), SLIP_SPEED)
            dt = dl
            sliding = True
        else:
            inv_au = 1.0 / max(abs(u), SLIP_SPEED)
            if mode[i] == 2:
                fx = min(dec[i] * n / G, fmax)
                sliding = True  # a constant brake force is Coulomb-like: predictor needed
            else:
                fx = crr * n
            dl = fx * inv_au
            dt = kc * n * inv_au
            sat = fmax / max(abs(lat), SLIP_SPEED)
            if sat < dt:
                dt = sat
                sliding = True
            fl = dl * abs(u)
            ft = dt * abs(lat)
            f2 = fl * fl + ft * ft
            if f2 > fmax * fmax:
                sc = fmax / math.sqrt(f2)
                dl *= sc
                dt *= sc
                sliding = True
        # Jacobian rows of the wheel point's long/lat velocity w.r.t. (vx, vy, w)
        jl0 = c
        jl1 = s
        jl2 = -c * ry + s * rx
        jt0 = -s
        jt1 = c
        jt2 = s * ry + c * rx
        k00 += dl * jl0 * jl0 + dt * jt0 * jt0
        k01 += dl * jl0 * jl1 + dt * jt0 * jt1
        k02 += dl * jl0 * jl2 + dt * jt0 * jt2
        k11 += dl * jl1 * jl1 + dt * jt1 * jt1
        k12 += dl * jl1 * jl2 + dt * jt1 * jt2
        k22 += dl * jl2 * jl2 + dt * jt2 * jt2
    a00 = m + h * k00
    a01 = h * k01
    a02 = h * k02
    a11 = m + h * k11
    a12 = h * k12
    a22 = inertia + h * k22
    b0 = m * ux0
    b1 = m * uy0
    b2 = inertia * w0
    # symmetric 3x3 solve (Cramer's rule on the cofactors)
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    return (
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
        sliding,
    )


@njit(cache=True, inline="always")
def _velocities(src, dst, h, m, inertia, wp, load, mode, dec, mu, crr, kc):
    """One step of one vehicle: ``src`` -> ``dst`` (x, y, psi, vx, vy, w).

    Velocities: linearly implicit Euler with the tyre forces as ``-d v``. Where a wheel slides
    (Coulomb friction, ``d = mu N / |v|``) the damping is taken at a predicted end-of-step
    velocity (a first solve with the start velocity's damping), so sliding decelerates at
    ``mu G`` instead of ``mu G |v'| / |v|``; rolling wheels below the friction limit need no
    second solve (their damping hardly changes within a step). Returns whether a wheel slides.
    Only the velocities are stepped (the pose is copied): contacts are resolved on them first,
    then :func:`_move` moves the pose with the mean of the start and end velocities (exact for
    constant deceleration)."""
    vx = src[3]
    vy = src[4]
    w = src[5]
    c = math.cos(src[2])
    s = math.sin(src[2])
    nvx, nvy, nw, sliding = _solve_velocity(c, s, vx, vy, w, vx, vy, w, h, m, inertia, wp,
                                            load, mode, dec, mu, crr, kc)  # fmt: skip
    if sliding:
        nvx, nvy, nw, _ = _solve_velocity(c, s, nvx, nvy, nw, vx, vy, w, h, m, inertia, wp,
                                          load, mode, dec, mu, crr, kc)  # fmt: skip
    dst[0] = src[0]
    dst[1] = src[1]
    dst[2] = src[2]
    dst[3] = nvx
    dst[4] = nvy
    dst[5] = nw
    return sliding


@njit(cache=True)
def _step(src, dst, h, m, inertia, wp, load, mode, dec, mu, crr, kc):
    """A whole step of one vehicle: :func:`_velocities`, then :func:`_move`."""
    sliding = _velocities(src, dst, h, m, inertia, wp, load, mode, dec, mu, crr, kc)
    _move(src, dst, h)
    return sliding


@njit(cache=True, inline="always")
def _move(src, dst, h):
    """Pose of ``dst`` from the pose of ``src`` moved by ``h`` at the mean of both velocities."""
    dst[0] = src[0] + 0.5 * h * (src[3] + dst[3])
    dst[1] = src[1] + 0.5 * h * (src[4] + dst[4])
    dst[2] = src[2] + 0.5 * h * (src[5] + dst[5])


@njit(cache=True)
def _place(local, st, out):
    """World outline (4, 2) of a vehicle frame outline ``local`` at state ``st``."""
    c = math.cos(st[2])
    s = math.sin(st[2])
    for k in range(4):
        out[k, 0] = st[0] + c * local[k, 0] - s * local[k, 1]
        out[k, 1] = st[1] + s * local[k, 0] + c * local[k, 1]


@njit(cache=True)
def _advance(st, step_of, i, h, m, inertia, wp, load, mode, dec, mu, crr, kc, radius, tmp, full,
             half, two):  # fmt: skip
    """Move vehicle i's state ``st[i]`` on by ``step_of`` seconds of run-out (extrapolated steps
    of at most h, :func:`_rich_step`)."""
    left = step_of
    while left > 1e-15:
        hh = min(h, left)
        tmp[:] = st[i]
        _rich_step(tmp, st[i], hh, m[i], inertia[i], wp[i], load[i], mode[i], dec[i], mu, crr, kc,
                   radius[i], 0.0, 0.0, full, half, two)  # fmt: skip
        left -= hh


@njit(cache=True)
def _record(rec, n_rec, t, st):
    if n_rec < rec.shape[0]:
        rec[n_rec, 0] = t
        for q in range(2):
            rec[n_rec, 1 + 3 * q] = st[q, 0]
            rec[n_rec, 2 + 3 * q] = st[q, 1]
            rec[n_rec, 3 + 3 * q] = st[q, 2]
            rec[n_rec, 7 + q] = math.hypot(st[q, 3], st[q, 4])
            rec[n_rec, 9 + q] = st[q, 5]
        return n_rec + 1
    return n_rec


@njit(cache=True)
def _gap(P, Q):
    """A lower bound [m] of the distance between convex polygons P and Q (the largest
    separation of their projections on the edge normals of both; <= 0 when they overlap)."""
    best = -np.inf
    for side in range(2):
        X = P if side == 0 else Q
        n = X.shape[0]
        for k in range(n):
            j = (k + 1) % n
            nx = X[k, 1] - X[j, 1]
            ny = X[j, 0] - X[k, 0]
            L = math.hypot(nx, ny)
            if L == 0.0:
                continue
            lo_p = np.inf
            hi_p = -np.inf
            for i in range(P.shape[0]):
                d = P[i, 0] * nx + P[i, 1] * ny
                lo_p = min(lo_p, d)
                hi_p = max(hi_p, d)
            lo_q = np.inf
            hi_q = -np.inf
            for i in range(Q.shape[0]):
                d = Q[i, 0] * nx + Q[i, 1] * ny
                lo_q = min(lo_q, d)
                hi_q = max(hi_q, d)
            g = max(lo_q - hi_p, lo_p - hi_q) / L
            if g > best:
                best = g
    return best


@njit(cache=True)
def _pair_bodies(p, n_obs):
    """(vehicle i, vehicle 1 or obstacle index j, is_vehicle_pair) of pair p."""
    if p == 0:
        return 0, 1, True
    return (p - 1) // n_obs, (p - 1) % n_obs, False


@njit(cache=True, inline="always")
def _pair_contact(p, st, m, inertia, local, obs, obs_n, obs_c, e, mu_ic, A, B, fout, iout, cw):
    """The geometric rule and the impact model for pair p at the current configuration, without
    applying anything: ``(approach, r)`` with ``approach`` the normal approach speed at the POI
    [m/s] (-1 without contact or when the POI already separates) and ``r`` the impact model's
    result tuple."""
    i, j, vv = _pair_bodies(p, obs.shape[0])
    _place(local[i], st[i], A)
    if vv:
        _place(local[1], st[1], B)
        contact_convex_into(A, B, fout, iout, cw)
    else:
        contact_polygon(A, obs[j, : obs_n[j]], fout, iout)
    if vv:
        m2, i2 = m[1], inertia[1]
        x2, y2, vx2, vy2, w2 = st[1, 0], st[1, 1], st[1, 3], st[1, 4], st[1, 5]
    else:
        m2, i2 = np.inf, np.inf
        x2, y2, vx2, vy2, w2 = obs_c[j, 0], obs_c[j, 1], 0.0, 0.0, 0.0
    r = solve_one(m[i], inertia[i], st[i, 0], st[i, 1], st[i, 3], st[i, 4], st[i, 5],
              m2, i2, x2, y2, vx2, vy2, w2, fout[0], fout[1], fout[2], e, mu_ic)  # fmt: skip
    if iout[0] == 0 or r[COL.separating] != 0.0:
        return -1.0, r
    return -r[COL.vN], r


@njit(cache=True)
def _resolve(p, t, st, m, inertia, local, obs, obs_n, obs_c, e, mu_ic, v_min, A, B, fout, iout, cw,
             resting, rest_t, imp, n_imp, persistent_dv, last_t):  # fmt: skip
    """The geometric rule and the impact model for pair p at the current configuration.

    A contact is a listed impact when its normal approach speed at the POI reaches ``v_min``
    and the pair's last listed impact (``last_t[p]``) is at least :data:`MERGE_WINDOW` ago;
    otherwise it is a persistent contact, resolved perfectly plastic (restitution 0).

    Returns (code, n_imp): code 0 nothing exchanged (no contact or separating), 1 a persistent
    contact impulse, 2 a listed impact, 3 the impact buffer is full."""
    i, j, vv = _pair_bodies(p, obs.shape[0])
    approach, r = _pair_contact(p, st, m, inertia, local, obs, obs_n, obs_c, e, mu_ic, A, B,
                                fout, iout, cw)  # fmt: skip
    if approach < 0.0:
        return 0, n_imp
    listed = approach >= v_min and t - last_t[p] >= MERGE_WINDOW
    if listed and n_imp >= imp.shape[0]:
        return 3, n_imp
    if not listed and e != 0.0:
        approach, r = _pair_contact(p, st, m, inertia, local, obs, obs_n, obs_c, 0.0, mu_ic, A,
                                    B, fout, iout, cw)  # fmt: skip
        if approach < 0.0:
            return 0, n_imp
    st[i, 3] += r[COL.dvx1]
    st[i, 4] += r[COL.dvy1]
    st[i, 5] += r[COL.dw1]
    resting[i] = False
    rest_t[i] = np.nan
    if vv:
        st[1, 3] += r[COL.dvx2]
        st[1, 4] += r[COL.dvy2]
        st[1, 5] += r[COL.dw2]
        resting[1] = False
        rest_t[1] = np.nan
    if not listed:
        persistent_dv[i, 0] += r[COL.dvx1]
        persistent_dv[i, 1] += r[COL.dvy1]
        if vv:
            persistent_dv[1, 0] += r[COL.dvx2]
            persistent_dv[1, 1] += r[COL.dvy2]
        return 1, n_imp
    last_t[p] = t
    row = imp[n_imp]
    row[0] = t
    row[1] = 0.0 if vv else 1.0
    row[2] = i
    row[3] = j
    row[4] = fout[0]
    row[5] = fout[1]
    row[6] = fout[2]
    row[7] = r[COL.sliding]
    row[8] = r[COL.dvx1]
    row[9] = r[COL.dvy1]
    row[10] = r[COL.dvx2] if vv else 0.0
    row[11] = r[COL.dvy2] if vv else 0.0
    row[12] = r[COL.dw1]
    row[13] = r[COL.dw2] if vv else 0.0
    row[14] = fout[3]
    row[15] = approach
    row[16] = iout[1]
    return 2, n_imp + 1


@njit(cache=True)
def _overlapping(p, st, local, radius, obs, obs_n, obs_c, obs_r, A, B):
    """Whether the bodies of pair p overlap (bounding circles first)."""
    i, j, vv = _pair_bodies(p, obs.shape[0])
    if vv:
        dx = st[0, 0] - st[1, 0]
        dy = st[0, 1] - st[1, 1]
        if dx * dx + dy * dy > (radius[0] + radius[1] + 1e-3) ** 2:
            return False
        _place(local[0], st[0], A)
        _place(local[1], st[1], B)
        return overlap_convex(A, B)
    dx = st[i, 0] - obs_c[j, 0]
    dy = st[i, 1] - obs_c[j, 1]
    if dx * dx + dy * dy > (radius[i] + obs_r[j] + 1e-3) ** 2:
        return False
    _place(local[i], st[i], A)
    return overlap_polygon(A, obs[j, : obs_n[j]])


@njit(cache=True, inline="always")
def _safe_pairs(st, ep, safe, resting, local, radius, obs, obs_n, obs_c, obs_r, h_coarse, A, B):
    """Mark in ``safe`` the pairs that cannot touch within a coarse step; True if a coarse step
    is allowed by the contacts (no ongoing contact, every pair safe)."""
    n_obs = obs.shape[0]
    n_pairs = ep.shape[0]
    ok = True
    # a pair is safe when it cannot touch within a coarse step (bounding circles, then the
    # outlines' gap, against how far its bodies can move in that time)
    for p in range(n_pairs):
        safe[p] = False
        if ep[p]:
            ok = False
            continue
        i, j, vv = _pair_bodies(p, n_obs)
        if vv:
            if resting[0] and resting[1]:
                safe[p] = True
                continue
            dx = st[0, 0] - st[1, 0]
            dy = st[0, 1] - st[1, 1]
            reach = radius[0] + radius[1]
            sweep = 0.0
            for q in range(2):
                if not resting[q]:
                    sweep += math.hypot(st[q, 3], st[q, 4]) + abs(st[q, 5]) * radius[q]
        else:
            if resting[i]:
                safe[p] = True
                continue
            dx = st[i, 0] - obs_c[j, 0]
            dy = st[i, 1] - obs_c[j, 1]
            reach = radius[i] + obs_r[j]
            sweep = math.hypot(st[i, 3], st[i, 4]) + abs(st[i, 5]) * radius[i]
        margin = sweep * h_coarse + 0.05
        reach += margin
        if dx * dx + dy * dy >= reach * reach:
            safe[p] = True
            continue
        _place(local[i], st[i], A)
        if vv:
            _place(local[1], st[1], B)
            g = _gap(A, B)
        else:
            g = _gap(A, obs[j, : obs_n[j]])
        if g >= margin:
            safe[p] = True
        else:
            ok = False
    return ok


@njit(cache=True)
def _first_touch(fresh, moved, prev, tmp, hh, m, inertia, wp, load, mode, dec, mu, crr, kc,
                 radius, local, obs, obs_n, A, B, full, half, two):  # fmt: skip
    """(pair, time into the step) of the earliest new contact among the ``fresh`` pairs."""
    n_obs = obs.shape[0]
    n_pairs = fresh.shape[0]
    # the earliest new contact: first touch by bisection inside the step (the sub-step
    # from the start state, as the step itself but without the step's contact impulses)
    best = -1
    best_s = hh
    for p in range(n_pairs):
        if not fresh[p]:
            continue
        i, j, vv = _pair_bodies(p, n_obs)
        lo = 0.0
        hi = hh
        for _ in range(60):
            if hi - lo <= 1e-10:
                break
            mid = 0.5 * (lo + hi)
            for q in range(2):
                if not moved[q]:
                    tmp[:] = prev[q]
                else:
                    _rich_step(prev[q], tmp, mid, m[q], inertia[q], wp[q], load[q], mode[q],
                               dec[q], mu, crr, kc, radius[q], 0.0, 0.0, full, half,
                               two)  # fmt: skip
                if vv:
                    _place(local[q], tmp, A if q == 0 else B)
                elif q == i:
                    _place(local[q], tmp, A)
            hit = overlap_convex(A, B) if vv else overlap_polygon(A, obs[j, : obs_n[j]])
            if hit:
                hi = mid
            else:
                lo = mid
        if best < 0 or hi < best_s:
            best = p
            best_s = hi
    return best, best_s


@njit(cache=True, inline="always")
def _at_rest(x, v_rest, w_rest):
    return math.hypot(x[3], x[4]) < v_rest and abs(x[5]) < w_rest


@njit(cache=True, inline="always")
def _stop(st, moved, resting, rest_t, t, v_rest, w_rest):
    """Every vehicle that moved and is now below the rest thresholds stops at ``t``."""
    for i in range(2):
        if moved[i] and _at_rest(st[i], v_rest, w_rest):
            resting[i] = True
            st[i, 3] = 0.0
            st[i, 4] = 0.0
            st[i, 5] = 0.0
            rest_t[i] = t


@njit(cache=True)
def _rich_step(src, dst, hh, m, inertia, wp, load, mode, dec, mu, crr, kc, radius, v_rest,
               w_rest, full, half, two):  # fmt: skip
    """One vehicle by ``hh`` from ``src`` to ``dst`` (x, y, psi, vx, vy, w), with an error
    estimate (step doubling).

    The step is taken once whole (``full``) and once as two halves (``two``); their difference
    estimates the local error of the halves (the scheme is first order). ``dst`` is the
    Richardson extrapolation ``2 two - full`` (second order), unless that would raise the
    vehicle's kinetic energy above its start value or the halves already end at rest (the stop
    is not smooth): then the halves themselves. Returns the error estimate [m]: the larger of the
    pose difference (CoG distance plus the heading difference times the outline radius) and
    :data:`ERROR_TIME` times the velocity difference (CoG plus yaw rate times the radius)."""
    _step(src, full, hh, m, inertia, wp, load, mode, dec, mu, crr, kc)
    _step(src, half, 0.5 * hh, m, inertia, wp, load, mode, dec, mu, crr, kc)
    _step(half, two, 0.5 * hh, m, inertia, wp, load, mode, dec, mu, crr, kc)
    e_pos = math.hypot(two[0] - full[0], two[1] - full[1]) + radius * abs(two[2] - full[2])
    e_vel = math.hypot(two[3] - full[3], two[4] - full[4]) + radius * abs(two[5] - full[5])
    e0 = m * (src[3] ** 2 + src[4] ** 2) + inertia * src[5] ** 2
    for k in range(6):
        dst[k] = 2.0 * two[k] - full[k]
    e1 = m * (dst[3] ** 2 + dst[4] ** 2) + inertia * dst[5] ** 2
    if e1 > e0 or _at_rest(two, v_rest, w_rest):
        dst[:] = two
    return max(e_pos, ERROR_TIME * e_vel)


@njit(cache=True)
def _free_step(prev, st, moved, hh, m, inertia, wp, load, mode, dec, mu, crr, kc, radius,
               v_rest, w_rest, full, half, two):  # fmt: skip
    """Both vehicles by ``hh`` (:func:`_rich_step` for each moving one; ``st`` keeps the others
    as they are). Returns the larger error estimate."""
    err = 0.0
    for i in range(2):
        if moved[i]:
            err = max(err, _rich_step(prev[i], st[i], hh, m[i], inertia[i], wp[i], load[i],
                                      mode[i], dec[i], mu, crr, kc, radius[i], v_rest, w_rest,
                                      full, half, two))  # fmt: skip
    return err


@njit(cache=True)
def _ongoing(p0, st, hh, t, ep, m, inertia, local, obs, obs_n, obs_c, e, mu_ic, v_min, A, B,
             fout, iout, cw, resting, rest_t, imp, n_imp, persistent_dv, last_t, tyre):  # fmt: skip
    """The ongoing contacts of one contact step: ``st`` holds the tyre step from the poses of
    ``p0`` (poses and velocities at the end of the step); every ongoing pair is resolved at the
    start poses on those velocities, then the poses move on by half the step times the velocity
    change. Returns ``(n_imp, persistent impulses, status)`` (status 1: impact buffer full)."""
    n_pers = 0
    status = 0
    for i in range(2):
        tyre[i, :] = st[i]
        st[i, 0] = p0[i, 0]
        st[i, 1] = p0[i, 1]
        st[i, 2] = p0[i, 2]
    for p in range(ep.shape[0]):
        if ep[p]:
            code, n_imp = _resolve(p, t, st, m, inertia, local, obs, obs_n, obs_c, e, mu_ic,
                                   v_min, A, B, fout, iout, cw, resting, rest_t, imp, n_imp,
                                   persistent_dv, last_t)  # fmt: skip
            if code == 1:
                n_pers += 1
            elif code == 3:
                status = 1
    for i in range(2):
        for k in range(3):
            st[i, k] = tyre[i, k] + 0.5 * hh * (st[i, 3 + k] - tyre[i, 3 + k])
    return n_imp, n_pers, status


@njit(cache=True)
def _contact_trial(prev, st, moved, hh, t, ep, resting, rest_t, last_t, m, inertia, wp, load,
                   mode, dec, mu, crr, kc, radius, v_rest, w_rest, local, obs, obs_n, obs_c, e,
                   mu_ic, v_min, A, B, fout, iout, cw, full, half, two, tyre, imp_s, sA, sH, sC,
                   pA, pC, rA, rC, rtA, rtC, lA, moved2):  # fmt: skip
    """A contact step of ``hh`` taken whole (``sA``, ``pA``: its persistent-contact delta-v) and
    as two halves (``sC``, ``pC``, ``rC``/``rtC`` the rest flags after it) on scratch copies;
    ``st`` holds the tyre step of ``hh`` from ``prev``. Returns ``(event, err, n_persistent)``:
    ``event`` when a listed impact (or a full impact buffer) happens in either, ``err`` the
    difference of the two (the measure of :func:`_free_step`), ``n_persistent`` the halves'
    persistent-contact impulses, ``idle`` when the whole step exchanged nothing (then ``sA`` is
    the step and no halves are taken)."""
    sA[:, :] = st
    rA[:] = resting
    rtA[:] = rest_t
    lA[:] = last_t
    pA[:, :] = 0.0
    nA, _pa, statA = _ongoing(prev, sA, hh, t, ep, m, inertia, local, obs, obs_n, obs_c, e,
                              mu_ic, v_min, A, B, fout, iout, cw, rA, rtA, imp_s, 0, pA, lA,
                              tyre)  # fmt: skip
    if nA != 0 or statA != 0:
        return True, 0.0, 0, False
    if _pa == 0:  # nothing exchanged: the step is the tyre step (already second order)
        return False, 0.0, 0, True
    sH[:, :] = prev
    _free_step(prev, sH, moved, 0.5 * hh, m, inertia, wp, load, mode, dec, mu, crr, kc, radius,
               v_rest, w_rest, full, half, two)  # fmt: skip
    rC[:] = resting
    rtC[:] = rest_t
    lA[:] = last_t
    pC[:, :] = 0.0
    nC, pc1, statC = _ongoing(prev, sH, 0.5 * hh, t, ep, m, inertia, local, obs, obs_n, obs_c, e,
                              mu_ic, v_min, A, B, fout, iout, cw, rC, rtC, imp_s, 0, pC, lA,
                              tyre)  # fmt: skip
    if nC != 0 or statC != 0:
        return True, 0.0, 0, False
    for i in range(2):
        moved2[i] = moved[i] or sH[i, 3] != 0.0 or sH[i, 4] != 0.0 or sH[i, 5] != 0.0
    sC[:, :] = sH
    _free_step(sH, sC, moved2, 0.5 * hh, m, inertia, wp, load, mode, dec, mu, crr, kc, radius,
               v_rest, w_rest, full, half, two)  # fmt: skip
    nC, pc2, statC = _ongoing(sH, sC, 0.5 * hh, t + 0.5 * hh, ep, m, inertia, local, obs, obs_n,
                              obs_c, e, mu_ic, v_min, A, B, fout, iout, cw, rC, rtC, imp_s, 0, pC,
                              lA, tyre)  # fmt: skip
    if nC != 0 or statC != 0:
        return True, 0.0, 0, False
    err = 0.0
    for i in range(2):
        r = radius[i]
        e_pos = math.hypot(sC[i, 0] - sA[i, 0], sC[i, 1] - sA[i, 1]) + r * abs(sC[i, 2] - sA[i, 2])
        e_vel = math.hypot(sC[i, 3] - sA[i, 3], sC[i, 4] - sA[i, 4]) + r * abs(sC[i, 5] - sA[i, 5])
        err = max(err, e_pos, ERROR_TIME * e_vel)
    return False, err, pc1 + pc2, False


@njit(cache=True)
def _onset(s, prev, pp, moved, pp_moved, h_last, t_prev, ep, last_t, sb, m, inertia, wp, load,
           mode, dec, mu, crr, kc, radius, local, obs, obs_n, obs_c, e, mu_ic, v_min, A, B, fout,
           iout, cw, full, half, two):  # fmt: skip
    """Whether a listed impact of an ongoing pair has begun ``s`` seconds after the start of this
    step (``s < 0``: into the last step, a pure tyre step from ``pp``); writes the state there
    (tyre steps only) to ``sb``."""
    for q in range(2):
        if s < 0.0:
            mv = pp_moved[q]
            dt = h_last + s
            if mv and dt > 0.0:
                _rich_step(pp[q], sb[q], dt, m[q], inertia[q], wp[q], load[q], mode[q], dec[q],
                           mu, crr, kc, radius[q], 0.0, 0.0, full, half, two)  # fmt: skip
            else:
                sb[q, :] = pp[q]
        else:
            if moved[q] and s > 0.0:
                _rich_step(prev[q], sb[q], s, m[q], inertia[q], wp[q], load[q], mode[q], dec[q],
                           mu, crr, kc, radius[q], 0.0, 0.0, full, half, two)  # fmt: skip
            else:
                sb[q, :] = prev[q]
    t = t_prev + s
    for p in range(ep.shape[0]):
        if ep[p] and t - last_t[p] >= MERGE_WINDOW:
            approach, _r = _pair_contact(p, sb, m, inertia, local, obs, obs_n, obs_c, e, mu_ic,
                                         A, B, fout, iout, cw)  # fmt: skip
            if approach >= v_min:
                return True
    return False


@njit(cache=True)
def _kernel(
    st, t0, t_end, m, inertia, wp, load, mode, dec, sw_t, mode2, dec2, local, radius,
    obs, obs_n, obs_c, obs_r, mu, e, mu_ic, pen, h, h_coarse, tol, crr, kc, v_rest, w_rest,
    v_min, contact0, record, rec, imp, persistent_dv, counts, rest_t,
):  # fmt: skip
    """The run-out loop. ``st`` (2, 6) is updated in place to the final state.

    Two kinds of step:

    - *free* steps, when no contact is ongoing and none can start within the step (every pair's
      gap exceeds how far its bodies can move in it): step doubling with Richardson
      extrapolation (:func:`_free_step`) and an error control that keeps the estimate below
      ``tol`` [m] per step, the step at most ``h_coarse``;
    - *contact* steps of ``h`` otherwise: tyre forces give the new velocities; every ongoing
      contact (the pair overlapped at the end of the last step) is resolved on them; the poses
      move; new contacts are found (first touch by bisection; a contact fast enough to be an
      impact gets the penetration and the impact, a slower one becomes an ongoing contact
      resolved by the next steps with the tyres working).

    After every step vehicles below the rest thresholds stop. At ``sw_t[i]`` (absolute time,
    ``inf``: never) vehicle i's wheels switch to ``mode2[i]``/``dec2[i]`` (e.g. the driver
    brakes after a reaction time); no step crosses that instant.

    Writes ``rec`` rows ``[t, x1, y1, psi1, x2, y2, psi2, speed1, speed2, w1, w2]`` (when
    ``record``), ``imp`` rows in the layout of ``_I_FIELDS``, ``persistent_dv`` (2, 2) summed
    persistent-contact delta-v, ``counts = [n_rec, n_imp, n_persistent, status, n_free,
    n_contact, n_rejected]`` (status 1: impact buffer full) and ``rest_t`` (2,) the time each
    vehicle came to rest (NaN: not at rest at the end).
    """
    n_obs = obs.shape[0]
    n_pairs = 1 + 2 * n_obs
    ep = np.zeros(n_pairs, dtype=np.bool_)
    last_t = np.full(n_pairs, -np.inf)
    resting = np.zeros(2, dtype=np.bool_)
    moved = np.zeros(2, dtype=np.bool_)
    switched = np.zeros(2, dtype=np.bool_)
    fresh = np.zeros(n_pairs, dtype=np.bool_)
    safe = np.zeros(n_pairs, dtype=np.bool_)
    prev = np.empty((2, 6))
    probe = np.empty((2, 6))
    tyre = np.empty((2, 6))
    sA = np.empty((2, 6))
    sH = np.empty((2, 6))
    sC = np.empty((2, 6))
    pA = np.zeros((2, 2))
    pC = np.zeros((2, 2))
    rA = np.zeros(2, dtype=np.bool_)
    rC = np.zeros(2, dtype=np.bool_)
    rtA = np.zeros(2)
    rtC = np.zeros(2)
    lA = np.zeros(n_pairs)
    moved2 = np.zeros(2, dtype=np.bool_)
    imp_s = np.zeros_like(imp)
    pp = np.empty((2, 6))  # start of the last step, when it was a pure tyre step
    pp_rest = np.zeros(2, dtype=np.bool_)
    pp_rest_t = np.zeros(2)
    pp_moved = np.zeros(2, dtype=np.bool_)
    sb = np.empty((2, 6))
    last_pure = False
    h_last = 0.0
    n_onset = 0
    start_rest = np.zeros(2, dtype=np.bool_)
    start_rest_t = np.zeros(2)
    start_moved = np.zeros(2, dtype=np.bool_)
    tmp = np.empty(6)
    full = np.empty(6)
    half = np.empty(6)
    two = np.empty(6)
    A = np.empty((4, 2))
    B = np.empty((4, 2))
    fout = np.zeros(4)
    iout = np.zeros(4, dtype=np.int64)
    cw = contact_workspace(4, 4)
    counts[:] = 0
    n_rec = counts[0]  # read from the array: not typed as literals (one compilation each)
    n_imp = counts[1]
    n_pers = counts[2]
    status = counts[3]
    n_free = counts[4]
    n_contact = counts[5]
    n_rej = counts[6]
    rest_t[0] = np.nan
    rest_t[1] = np.nan
    t = t0
    if record:
        n_rec = _record(rec, n_rec, t, st)
    for i in range(2):
        if _at_rest(st[i], v_rest, w_rest):
            resting[i] = True
            st[i, 3] = 0.0
            st[i, 4] = 0.0
            st[i, 5] = 0.0
            rest_t[i] = t
    for p in range(n_pairs):
        # the two vehicles right after their first impact, or anything touching at the start:
        # ongoing contacts, not new ones
        if p == 0:
            ep[p] = contact0 or _overlapping(p, st, local, radius, obs, obs_n, obs_c, obs_r, A, B)
            if contact0:
                last_t[p] = t0  # the first impact: the merge window starts there
        else:
            ep[p] = _overlapping(p, st, local, radius, obs, obs_n, obs_c, obs_r, A, B)

    h_free = h
    while t < t_end - 1e-12 and not (resting[0] and resting[1]) and status == 0:
        # wheel switches due now; no step crosses the next one
        limit = t_end - t
        for i in range(2):
            if not switched[i]:
                if t >= sw_t[i] - 1e-12:
                    switched[i] = True
                    for k in range(4):
                        mode[i, k] = mode2[i, k]
                        dec[i, k] = dec2[i, k]
                else:
                    limit = min(limit, sw_t[i] - t)
        for i in range(2):
            prev[i, :] = st[i]
            moved[i] = not resting[i]
            start_rest[i] = resting[i]
            start_rest_t[i] = rest_t[i]
            start_moved[i] = moved[i]
        h_try = min(h_free, h_coarse, limit)
        if ep.any():
            # an ongoing contact: never a free step; the pairs' flags for the contact step
            free = False
            if h_try > h:
                h_try = min(h, limit)
            _safe_pairs(st, ep, safe, resting, local, radius, obs, obs_n, obs_c, obs_r, h_try,
                        A, B)  # fmt: skip
        else:
            free = _safe_pairs(st, ep, safe, resting, local, radius, obs, obs_n, obs_c, obs_r,
                               h_try, A, B)  # fmt: skip
            if not free and h_try > h:
                h_try = min(h, limit)
                free = _safe_pairs(st, ep, safe, resting, local, radius, obs, obs_n, obs_c,
                                   obs_r, h_try, A, B)  # fmt: skip
        # tyre forces: step doubling with extrapolation and error control (poses and
        # velocities of the moving vehicles, no contact impulses yet)
        if not free:
            h_try = min(h_free, h, limit)
        rejected = False
        contact = not free and ep.any()
        event = False
        idle = False
        n_trial = 0
        while True:
            err = _free_step(prev, st, moved, h_try, m, inertia, wp, load, mode, dec, mu, crr,
                             kc, radius, v_rest, w_rest, full, half, two)  # fmt: skip
            if err > tol and h_try > MIN_STEP:
                n_rej += 1
                rejected = True
                h_try = max(MIN_STEP, h_try * max(0.2, 0.9 * math.sqrt(tol / err)))
                continue
            if not contact:
                break
            # ongoing contacts: the same step taken whole and as two halves, their difference
            # the error of the contact step
            event, err_c, n_trial, idle = _contact_trial(
                prev, st, moved, h_try, t, ep, resting, rest_t, last_t, m, inertia, wp, load,
                mode, dec, mu, crr, kc, radius, v_rest, w_rest, local, obs, obs_n, obs_c, e,
                mu_ic, v_min, A, B, fout, iout, cw, full, half, two, tyre, imp_s, sA, sH, sC, pA, pC,
                rA, rC, rtA, rtC, lA, moved2,
            )  # fmt: skip
            if event or err_c <= CONTACT_TOLERANCE_FACTOR * tol or h_try <= MIN_STEP:
                err = max(err, err_c / CONTACT_TOLERANCE_FACTOR)
                break
            n_rej += 1
            rejected = True
            h_try = max(
                MIN_STEP, h_try * max(0.2, 0.9 * math.sqrt(CONTACT_TOLERANCE_FACTOR * tol / err_c))
            )
        grow = 2.0 if err <= 0.0 else min(2.0, max(0.2, 0.9 * math.sqrt(tol / err)))
        if rejected:
            grow = min(grow, 1.0)
        h_free = max(MIN_STEP, h_try * grow)
        hh = h_try
        t_prev = t
        t += hh
        if free:  # no contact to resolve or look for (every pair is safe)
            n_free += 1
            _stop(st, moved, resting, rest_t, t, v_rest, w_rest)
            if record:
                n_rec = _record(rec, n_rec, t, st)
            last_pure = True
            h_last = hh
            pp[:, :] = prev
            pp_rest[:] = start_rest
            pp_rest_t[:] = start_rest_t
            pp_moved[:] = start_moved
            continue
        n_contact += 1
        # ongoing contacts: resolved at the start-of-step poses on the velocities the tyres
        # have just produced; the poses then move on by the mean of the velocity change. The
        # result is the extrapolation of the whole step and the two halves (second order, as
        # the free steps), unless a listed impact happens in either (an event, not a smooth
        # force: then the step is taken once, as it is) or the extrapolation would raise the
        # kinetic energy (then the halves)
        if contact and idle:
            for i in range(2):
                st[i, :] = sA[i]
                resting[i] = rA[i]
                rest_t[i] = rtA[i]
        elif contact and not event:
            e0 = 0.0
            e1 = 0.0
            for i in range(2):
                e0 += m[i] * (prev[i, 3] ** 2 + prev[i, 4] ** 2) + inertia[i] * prev[i, 5] ** 2
                for k in range(6):
                    tmp[k] = 2.0 * sC[i, k] - sA[i, k]
                e1 += m[i] * (tmp[3] ** 2 + tmp[4] ** 2) + inertia[i] * tmp[5] ** 2
            extrapolate = e1 <= e0
            for i in range(2):
                for k in range(6):
                    st[i, k] = 2.0 * sC[i, k] - sA[i, k] if extrapolate else sC[i, k]
                for k in range(2):
                    if extrapolate:
                        persistent_dv[i, k] += 2.0 * pC[i, k] - pA[i, k]
                    else:
                        persistent_dv[i, k] += pC[i, k]
                resting[i] = rC[i]
                rest_t[i] = rtC[i]
                moved[i] = moved2[i] or not rC[i]
            n_pers += n_trial
        elif contact and status == 0:
            # a listed impact within an ongoing contact: find when it starts (bisection over
            # this step and, when that was a pure tyre step, the last one) and take it there
            lo = -h_last if last_pure else 0.0
            hi = hh
            if _onset(hi, prev, pp, moved, pp_moved, h_last, t_prev, ep, last_t, sb, m, inertia,
                      wp, load, mode, dec, mu, crr, kc, radius, local, obs, obs_n, obs_c, e,
                      mu_ic, v_min, A, B, fout, iout, cw, full, half, two):  # fmt: skip
                for _ in range(60):
                    if hi - lo <= 1e-9:
                        break
                    mid = 0.5 * (lo + hi)
                    if _onset(mid, prev, pp, moved, pp_moved, h_last, t_prev, ep, last_t, sb, m,
                              inertia, wp, load, mode, dec, mu, crr, kc, radius, local, obs,
                              obs_n, obs_c, e, mu_ic, v_min, A, B, fout, iout, cw, full, half,
                              two):  # fmt: skip
                        hi = mid
                    else:
                        lo = mid
                _onset(hi, prev, pp, moved, pp_moved, h_last, t_prev, ep, last_t, sb, m, inertia,
                       wp, load, mode, dec, mu, crr, kc, radius, local, obs, obs_n, obs_c, e,
                       mu_ic, v_min, A, B, fout, iout, cw, full, half, two)  # fmt: skip
                st[:, :] = sb
                t = t_prev + hi
                if hi < 0.0:  # back into the last step
                    resting[:] = pp_rest
                    rest_t[:] = pp_rest_t
                    moved[:] = pp_moved
                for p in range(n_pairs):
                    if ep[p]:
                        code, n_imp = _resolve(p, t, st, m, inertia, local, obs, obs_n, obs_c, e,
                                               mu_ic, v_min, A, B, fout, iout, cw, resting, rest_t,
                                               imp, n_imp, persistent_dv, last_t)  # fmt: skip
                        if code == 1:
                            n_pers += 1
                        elif code == 3:
                            status = 1
                last_pure = False
                n_onset += 1
                if record:
                    n_rec = _record(rec, n_rec, t, st)
                continue
            n_imp, pers, status = _ongoing(prev, st, hh, t_prev, ep, m, inertia, local, obs,
                                           obs_n, obs_c, e, mu_ic, v_min, A, B, fout, iout, cw,
                                           resting, rest_t, imp, n_imp, persistent_dv, last_t,
                                           tyre)  # fmt: skip
            n_pers += pers
            for i in range(2):
                if not moved[i] and (st[i, 3] != 0.0 or st[i, 4] != 0.0 or st[i, 5] != 0.0):
                    moved[i] = True  # set moving by the contact at the start of this step
        _stop(st, moved, resting, rest_t, t, v_rest, w_rest)
        # 5. overlap tests: ongoing contacts that ended, new ones
        any_fresh = False
        for p in range(n_pairs):
            fresh[p] = False
            i, j, vv = _pair_bodies(p, n_obs)
            if (vv and resting[0] and resting[1] and not moved[0] and not moved[1]) or (
                not vv and not moved[i]
            ):
                continue
            if safe[p]:  # could not touch within this step (checked at its start)
                ep[p] = False
                continue
            ov = _overlapping(p, st, local, radius, obs, obs_n, obs_c, obs_r, A, B)
            if not ov:
                ep[p] = False
            elif not ep[p]:
                fresh[p] = True
                any_fresh = True
        if any_fresh:
            best, best_s = _first_touch(fresh, moved, prev, tmp, hh, m, inertia, wp, load, mode,
                                        dec, mu, crr, kc, radius, local, obs, obs_n, A, B, full,
                                        half, two)  # fmt: skip
            # everything back to the first touch
            for q in range(2):
                if moved[q]:
                    _rich_step(prev[q], st[q], best_s, m[q], inertia[q], wp[q], load[q], mode[q],
                               dec[q], mu, crr, kc, radius[q], 0.0, 0.0, full, half,
                               two)  # fmt: skip
                    resting[q] = False  # had it come to rest in this step, not any more
                    rest_t[q] = np.nan
            t = t_prev + best_s
            i, j, vv = _pair_bodies(best, n_obs)
            ep[best] = True
            # is it an impact? The touching bodies after the penetration time at constant
            # velocity, probed without changing anything: a contact slower than v_min (or within
            # the merge window of the pair's last impact) is not, and it does not get the
            # penetration phase (tyres off): it is an ongoing contact from the touch on
            for q in range(2):
                probe[q, :] = st[q]
                if q == i or vv:
                    probe[q, 0] += st[q, 3] * pen
                    probe[q, 1] += st[q, 4] * pen
                    probe[q, 2] += st[q, 5] * pen
            approach, _r = _pair_contact(best, probe, m, inertia, local, obs, obs_n, obs_c, e,
                                         mu_ic, A, B, fout, iout, cw)  # fmt: skip
            if approach >= v_min and t + pen - last_t[best] >= MERGE_WINDOW:
                # penetration: the touching bodies at constant velocity, the other one runs out
                for q in range(2):
                    if q == i or vv:
                        st[q, 0] = probe[q, 0]
                        st[q, 1] = probe[q, 1]
                        st[q, 2] = probe[q, 2]
                    elif not resting[q]:
                        _advance(st, pen, q, h, m, inertia, wp, load, mode, dec, mu, crr, kc,
                                 radius, tmp, full, half, two)  # fmt: skip
                t += pen
                code, n_imp = _resolve(best, t, st, m, inertia, local, obs, obs_n, obs_c, e,
                                       mu_ic, v_min, A, B, fout, iout, cw, resting, rest_t, imp,
                                       n_imp, persistent_dv, last_t)  # fmt: skip
                if code == 1:
                    n_pers += 1
                elif code == 3:
                    status = 1
        if record:
            n_rec = _record(rec, n_rec, t, st)
        # a pure tyre step (nothing exchanged, no new contact) can be looked back into
        last_pure = (not contact or idle) and not any_fresh
        if last_pure:
            h_last = hh
            pp[:, :] = prev
            pp_rest[:] = start_rest
            pp_rest_t[:] = start_rest_t
            pp_moved[:] = start_moved
    counts[0] = n_rec
    counts[1] = n_imp
    counts[2] = n_pers
    counts[3] = status
    counts[4] = n_free
    counts[5] = n_contact
    counts[6] = n_rej
    return t


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Impact:
    """One listed impact of the run-out (a secondary impact).

    ``kind`` ``"vehicle"`` (``vehicles`` = (0, 1)) or ``"obstacle"`` (``vehicles`` = (i,),
    ``obstacle`` the occluder's index); ``poi`` [m], ``contact_plane_angle`` [rad]; ``delta_v``
    one (dvx, dvy) [m/s] per involved vehicle, ``delta_yaw_rate`` likewise [rad/s];
    ``approach_speed`` [m/s] the normal approach speed at the POI; ``overlap_area`` [m^2] at the
    impact configuration; ``rule`` the index of the contact-plane rule
    (:data:`crashviz.model.contact.CASE_NAMES`)."""

    t: float
    kind: str
    vehicles: tuple[int, ...]
    obstacle: int | None
    poi: tuple[float, float]
    contact_plane_angle: float
    sliding: bool
    delta_v: tuple[tuple[float, float], ...]
    delta_yaw_rate: tuple[float, ...]
    approach_speed: float
    overlap_area: float
    rule: int


@dataclass(frozen=True, eq=False)
class RunOut:
    """The post-crash phase of both vehicles from ``t0`` and state ``start`` (2, 6).

    ``rest`` (2, 3) final poses ``[x, y, heading]`` (at rest, or at the limit), ``rest_time``
    (2,) when each came to rest (NaN: still moving at the limit), ``impacts`` the listed impacts
    in time order, ``persistent_contacts`` how many persistent-contact impulses were exchanged and
    ``persistent_delta_v`` (2, 2) their summed delta-v per vehicle [m/s]; ``t_end`` the end of the
    run-out; ``truncated`` True when more than :data:`MAX_IMPACTS` impacts stopped it;
    ``end_velocity`` (2, 3) ``[vx, vy, yaw_rate]`` at the end (zero for a vehicle at rest);
    ``steps`` (free steps, contact steps, rejected free steps) of the integration. With
    recording: ``t`` (T,), ``pose`` (T, 2, 3), ``speed`` (T, 2), ``yaw_rate`` (T, 2) at every
    integration step (and at the configuration of every new contact).
    """

    t0: float
    start: np.ndarray
    t_end: float
    rest: np.ndarray
    rest_time: np.ndarray
    impacts: tuple[Impact, ...]
    persistent_contacts: int
    persistent_delta_v: np.ndarray
    truncated: bool
    end_velocity: np.ndarray | None = None
    steps: tuple[int, int, int] = (0, 0, 0)
    t: np.ndarray | None = None
    pose: np.ndarray | None = None
    speed: np.ndarray | None = None
    yaw_rate: np.ndarray | None = None

    @property
    def end_speed(self) -> tuple[float, float]:
        """CoG speed [m/s] of each vehicle at the end of the run-out (0 at rest)."""
        v = self.end_velocity
        if v is None:
            return (0.0, 0.0)
        return (float(math.hypot(v[0, 0], v[0, 1])), float(math.hypot(v[1, 0], v[1, 1])))

    @property
    def at_rest(self) -> tuple[bool, bool]:
        return (bool(np.isfinite(self.rest_time[0])), bool(np.isfinite(self.rest_time[1])))

    def state_at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(position (T, 2, 2), heading (T, 2), speed (T, 2))`` at times ``t`` by linear
        interpolation of the recorded steps (requires a recorded run-out)."""
        if self.t is None or self.pose is None or self.speed is None:
            raise ValueError("run-out: not recorded")
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        pose = np.empty((len(tq), 2, 3))
        speed = np.empty((len(tq), 2))
        for i in range(2):
            for k in range(3):
                pose[:, i, k] = np.interp(tq, self.t, self.pose[:, i, k])
            speed[:, i] = np.interp(tq, self.t, self.speed[:, i])
        return pose[:, :, :2], pose[:, :, 2], speed


def _bodies(key) -> tuple[np.ndarray, ...]:
    """The kernel's arrays for two vehicles and the obstacles (``key`` from :func:`run_out`)."""
    vehicles, obstacles = key
    layouts = [wheel_layout(v) for v in vehicles]
    wp = np.ascontiguousarray(np.stack([lay[0] for lay in layouts]))
    load = np.ascontiguousarray(np.stack([lay[1] for lay in layouts]))
    local = np.ascontiguousarray(
        np.stack([outline_local(v.length, v.width, v.cog_to_front) for v in vehicles])
    )
    radius = np.sqrt((local**2).sum(axis=-1)).max(axis=-1)
    polys = [np.frombuffer(raw, dtype=float).reshape(shape) for shape, raw in obstacles]
    vmax = max([len(o) for o in polys], default=3)
    obs = np.zeros((len(polys), vmax, 2))
    obs_n = np.zeros(len(polys), dtype=np.int64)
    obs_c = np.zeros((len(polys), 2))
    obs_r = np.zeros(len(polys))
    for k, o in enumerate(polys):
        obs[k, : len(o)] = o
        obs_n[k] = len(o)
        obs_c[k] = o.mean(axis=0)
        obs_r[k] = float(np.sqrt(((o - obs_c[k]) ** 2).sum(axis=1)).max())
    mass = np.array([float(v.mass) for v in vehicles])
    inertia = np.array([float(v.yaw_inertia) for v in vehicles])
    # shared between runs through the cache: the kernel only reads them (they stay writeable
    # because numba compiles read-only arrays as a type of their own, a second compilation of
    # the geometric rule)
    return (mass, inertia, wp, load, local, radius, obs, obs_n, obs_c, obs_r)


_bodies_cached = functools.lru_cache(maxsize=256)(_bodies)


def run_out(
    vehicles,
    state,
    t0: float,
    *,
    wheels: tuple[WheelSetting, WheelSetting],
    road_friction: float,
    restitution: float,
    friction: float,
    penetration_time: float,
    obstacles=(),
    limit: float = 10.0,
    params: RunOutParams | None = None,
    in_contact: bool = True,
    record: bool = False,
) -> RunOut:
    """Run both vehicles out from ``state`` (2, 6) ``[x, y, heading, vx, vy, yaw_rate]`` at time
    ``t0`` [s] for at most ``limit`` seconds. ``vehicles``: two objects with the
    :class:`crashviz.model.vehicle.Vehicle` fields; ``obstacles``: simple polygons (n, 2) [m], convex or not;
    ``in_contact``: the vehicles start in contact (right after their first impact), so their
    overlap is an ongoing contact, not a new one."""
    p = RunOutParams() if params is None else params
    st = np.array(state, dtype=float).reshape(2, 6)
    start = st.copy()
    polys = tuple(np.asarray(o, dtype=float).reshape(-1, 2) for o in obstacles)
    key = (tuple(vehicles), tuple((o.shape, o.tobytes()) for o in polys))
    try:
        bodies = _bodies_cached(key)
    except TypeError:  # vehicles that cannot be hashed: prepare them every time
        bodies = _bodies(key)
    mass, inertia, wp, load, local, radius, obs, obs_n, obs_c, obs_r = bodies
    mode = np.stack([w.codes() for w in wheels])
    dec = np.array([[w.deceleration] * 4 for w in wheels], dtype=float)
    mode2 = np.stack([w.then_codes() for w in wheels])
    dec2 = np.array(
        [[w.deceleration if w.then is None else w.then_deceleration] * 4 for w in wheels],
        dtype=float,
    )
    sw_t = np.array(
        [float(t0) + w.after if w.then is not None else math.inf for w in wheels], dtype=float
    )
    n_steps = int(math.ceil(limit / min(p.step, MIN_STEP * 100))) + 2
    rec = np.zeros((n_steps + 2 * MAX_IMPACTS + 2048 if record else 1, 11))
    imp = np.zeros((MAX_IMPACTS, _NI))
    persistent_dv = np.zeros((2, 2))
    counts = np.zeros(7, dtype=np.int64)
    rest_t = np.zeros(2)
    t_end = _kernel(
        st, float(t0), float(t0) + float(limit), mass, inertia, wp, load, mode, dec, sw_t,
        mode2, dec2, local, radius, obs, obs_n, obs_c, obs_r, float(road_friction),
        float(restitution), float(friction), float(penetration_time), p.step,
        max(p.coarse_step, p.step), p.tolerance, p.rolling_resistance,
        p.cornering_stiffness, p.rest_speed, p.rest_yaw_rate, p.min_approach_speed,
        bool(in_contact), bool(record), rec, imp, persistent_dv, counts, rest_t,
    )  # fmt: skip
    impacts = tuple(_impact(row) for row in imp[: counts[1]])
    t = pose = speed = yaw_rate = None
    if record:
        rows = rec[: counts[0]]
        t = rows[:, 0].copy()
        pose = np.stack([rows[:, 1:4], rows[:, 4:7]], axis=1)
        speed = rows[:, 7:9].copy()
        yaw_rate = rows[:, 9:11].copy()
    return RunOut(
        t0=float(t0),
        start=start,
        t_end=float(t_end),
        rest=st[:, :3].copy(),
        rest_time=rest_t.copy(),
        impacts=impacts,
        persistent_contacts=int(counts[2]),
        persistent_delta_v=persistent_dv,
        truncated=bool(counts[3]),
        end_velocity=st[:, 3:].copy(),
        steps=(int(counts[4]), int(counts[5]), int(counts[6])),
        t=t,
        pose=pose,
        speed=speed,
        yaw_rate=yaw_rate,
    )


def _impact(row: np.ndarray) -> Impact:
    vehicle = row[1] == 0.0
    i = int(row[2])
    dvi = (float(row[8]), float(row[9]))
    if vehicle:
        return Impact(
            t=float(row[0]),
            kind="vehicle",
            vehicles=(0, 1),
            obstacle=None,
            poi=(float(row[4]), float(row[5])),
            contact_plane_angle=float(row[6]),
            sliding=bool(row[7]),
            delta_v=(dvi, (float(row[10]), float(row[11]))),
            delta_yaw_rate=(float(row[12]), float(row[13])),
            approach_speed=float(row[15]),
            overlap_area=float(row[14]),
            rule=int(row[16]),
        )
    return Impact(
        t=float(row[0]),
        kind="obstacle",
        vehicles=(i,),
        obstacle=int(row[3]),
        poi=(float(row[4]), float(row[5])),
        contact_plane_angle=float(row[6]),
        sliding=bool(row[7]),
        delta_v=(dvi,),
        delta_yaw_rate=(float(row[12]),),
        approach_speed=float(row[15]),
        overlap_area=float(row[14]),
        rule=int(row[16]),
    )
