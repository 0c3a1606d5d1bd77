"""The momentum-based impact model (Kudlich/Slibar, as in PC-Crash), paper eqs 5-25.

Two planar rigid bodies exchange an impulse ``P = T t + N n`` at the point of impact (POI) in an
infinitely short crash. ``t`` is the contact-plane tangent (angle ``contact_plane_angle``, CCW from
+x), ``n`` the normal. ``T`` and ``N`` act on vehicle 1; vehicle 2 receives ``-P``.

Frames and signs (docs/conventions.md has the sketch):

- ``t_i, n_i`` are the coordinates of vehicle i's CoG in the POI frame (paper Fig. 1):
  ``t_i = (cog_i - poi) . t``, ``n_i = (cog_i - poi) . n``.
- The normal is oriented from vehicle 2's side of the contact plane to vehicle 1's side,
  ``n_1 - n_2 >= 0``, so an approaching contact has ``v_N < 0`` and a compressive ``N_C > 0``.
  The caller may pass either tangent direction: where the rule needs it the model turns the POI
  frame by pi (``t`` and ``n`` together, so it stays right-handed as eqs 13-14 assume), so no result
  depends on ``t`` versus ``-t``; the ``tangent`` and ``normal`` reported are the ones used. When
  both CoGs are equally far from the plane (``n_1 = n_2``, e.g. a POI on the line through both
  CoGs parallel to the plane) the side is undecidable and the frame is oriented so the contact
  counts as approaching.
- A contact whose POIs separate along the normal (``v_N >= 0``) exchanges no momentum: the result
  says ``separating`` and every impulse is exactly zero.

Full impact (eqs 20-23): the compression impulse makes both relative POI velocities zero.

Sliding impact (replaces eqs 24-25 as printed; derived from eqs 15-16): if the full-impact solution
needs ``|T_C| > mu N_C``, the tangential impulse is limited to the friction cone,
``T_C = sigma mu N_C`` with ``sigma = sign(T_C_full)``, and compression ends at ``v'_N = 0``; eq. 16
then gives ``N_C = -v_N / (c2 - sigma mu c3)``. Sign rule and why: along the line ``v'_N = 0`` the
end-of-compression slip is ``v'_T = (T - T_C_full) (c1 c2 - c3^2) / c2``, which has the sign of
``-sigma`` at the cone boundary, so friction opposes the tangential slip that remains at the end
of compression (the slip the model resolves). With ``c3 = 0`` this is the textbook rule
``sigma = -sign(v_T)``. ``c2 - sigma mu c3 > 0`` always holds in the sliding branch (otherwise the
full solution would lie inside the cone), and the two branches meet continuously at
``|T_C_full| = mu N_C_full``. Restitution scales both components (eqs 22-23). Energy is never
created for ``0 <= e <= 1``: the change is ``(1+e) T_C v'_T + (1+e)(e-1)/2 P_C^T K P_C <= 0``.

An immovable obstacle (wall, pole) has infinite mass and yaw inertia: the model works with inverse
masses, which are then zero.

Two paths share one formula: :func:`_solve` (numba-compiled) is called per element by the batch
kernel and, through :func:`solve_one`, by the scalar :func:`impact` and the run-out. Its output
row is read by name through one column table, :data:`COL`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from crashviz.core.units import deg, ms_to_kmh

__all__ = [
    "COL",
    "ImpactColumns",
    "solve_one",
    "VehicleState",
    "ImpactResult",
    "ImpactBatch",
    "impact",
    "impact_batch",
    "pdof_to_clock",
    "kinetic_energy",
]


class ImpactColumns(NamedTuple):
    """The column of each quantity in the impact kernel's output row (:func:`solve_one`, the
    batch kernel's detail rows), in row order; :data:`COL` holds the indices. Names and frames
    as in the module docstring (the POI frame as used, after any turn by pi); impulses on
    vehicle 1 [N s], velocities [m/s], yaw rates [rad/s], energy [J]."""

    separating: int  # 1.0 when the POIs separate along the normal (no impulse), else 0.0
    sliding: int  # 1.0 when friction limits the compression impulse, else 0.0
    normal_sign: int  # -1.0 when the POI frame was turned by pi to orient the normal, else 1.0
    c1: int  # eqs 17-19
    c2: int
    c3: int
    t1: int  # CoG coordinates in the POI frame (paper Fig. 1)
    n1: int
    t2: int
    n2: int
    vT: int  # relative POI velocity before the impact, eqs 5-8
    vN: int
    T_full: int  # full-impact compression impulse, eqs 20-21
    N_full: int
    T_C: int  # compression impulse used (full, or limited by friction)
    N_C: int
    T: int  # whole impulse, eqs 22-23
    N: int
    Px: int  # whole impulse in the ground frame
    Py: int
    vT_post: int  # relative POI velocity after the impact, eqs 15-16
    vN_post: int
    dvx1: int  # velocity changes of the CoGs, eqs 9-12
    dvy1: int
    dvx2: int
    dvy2: int
    dw1: int  # yaw-rate changes, eqs 13-14
    dw2: int
    energy_loss: int
    tx: int  # contact-plane tangent and normal used
    ty: int
    nx: int
    ny: int


COL = ImpactColumns(*range(len(ImpactColumns._fields)))
"""Index of each named quantity in an impact output row: ``row[COL.vN]`` (also in compiled
code: numba reads this tuple as constants). The one column table of the scalar path, the batch
path and the run-out."""
_NOUT = len(COL)


@njit(cache=True, inline="always", error_model="numpy")
def _solve(m1, I1, x1, y1, vx1, vy1, w1, m2, I2, x2, y2, vx2, vy2, w2, px, py, th, e, mu):
    """One impact; returns the row whose columns :data:`COL` names. ``inf`` mass = immovable."""
    im1 = 1.0 / m1
    iI1 = 1.0 / I1
    im2 = 1.0 / m2
    iI2 = 1.0 / I2
    tx = math.cos(th)
    ty = math.sin(th)
    nx = -ty
    ny = tx
    # CoG coordinates in the POI frame (paper Fig. 1)
    rx1 = x1 - px
    ry1 = y1 - py
    rx2 = x2 - px
    ry2 = y2 - py
    t1 = rx1 * tx + ry1 * ty
    n1 = rx1 * nx + ry1 * ny
    t2 = rx2 * tx + ry2 * ty
    n2 = rx2 * nx + ry2 * ny
    # POI velocities, eqs 5-8 (v_T = v_Tcog + w n_i, v_N = v_Ncog - w t_i)
    vT = (vx1 * tx + vy1 * ty + w1 * n1) - (vx2 * tx + vy2 * ty + w2 * n2)
    vN = (vx1 * nx + vy1 * ny - w1 * t1) - (vx2 * nx + vy2 * ny - w2 * t2)
    # orient n from vehicle 2's side to vehicle 1's side (module docstring)
    sgn = 1.0
    dn = n1 - n2
    if dn < 0.0 or (dn == 0.0 and vN > 0.0):
        # turn the whole POI frame by pi (t and n together) so it stays right-handed,
        # as eqs 13-14 assume
        sgn = -1.0
        t1 = -t1
        n1 = -n1
        t2 = -t2
        n2 = -n2
        vT = -vT
        vN = -vN
        tx = -tx
        ty = -ty
        nx = -nx
        ny = -ny
    # eqs 17-19
    c1 = im1 + im2 + n1 * n1 * iI1 + n2 * n2 * iI2
    c2 = im1 + im2 + t1 * t1 * iI1 + t2 * t2 * iI2
    c3 = t1 * n1 * iI1 + t2 * n2 * iI2
    den = c3 * c3 - c1 * c2
    # eqs 20-21, full impact
    Tf = (vN * c3 + vT * c2) / den
    Nf = (vN * c1 + vT * c3) / den
    # grazing within rounding (|v_N| below 1e-12 of the slip) counts as separating, so that the
    # last bit of cos/sin of the plane angle can never create an impulse
    separating = vN >= -1e-12 * abs(vT)
    sliding = False
    TC = 0.0
    NC = 0.0
    if not separating:
        if abs(Tf) > mu * Nf:
            # friction-limited compression (derived from eqs 15-16, module docstring)
            sliding = True
            sigma = 1.0 if Tf > 0.0 else -1.0
            NC = -vN / (c2 - sigma * mu * c3)
            TC = sigma * mu * NC
        else:
            TC = Tf
            NC = Nf
    # eqs 22-23
    T = TC * (1.0 + e)
    N = NC * (1.0 + e)
    Px = T * tx + N * nx
    Py = T * ty + N * ny
    # eqs 15-16 after the whole impact
    vTp = vT + c1 * T - c3 * N
    vNp = vN - c3 * T + c2 * N
    # kinetic energy lost = -(work of P over the mean relative POI velocity)
    loss = -(T * vT + N * vN + 0.5 * (c1 * T * T - 2.0 * c3 * T * N + c2 * N * N))
    # eqs 9-14
    # (two tuples: CPython builds one literal of more than 30 items in a way numba cannot type)
    head = (
        1.0 if separating else 0.0,
        1.0 if sliding else 0.0,
        sgn,
        c1,
        c2,
        c3,
        t1,
        n1,
        t2,
        n2,
        vT,
        vN,
        Tf,
        Nf,
        TC,
        NC,
    )
    tail = (
        T, N, Px, Py, vTp, vNp,
        Px * im1, Py * im1, -Px * im2, -Py * im2,
        (T * n1 - N * t1) * iI1, (-T * n2 + N * t2) * iI2, loss,
        tx, ty, nx, ny,
    )  # fmt: skip
    return head + tail


class _MainColumns(NamedTuple):
    """The compact batch output: what studies need, 11 floats (and 2 flags) per impact (less
    memory traffic is most of the batch speed: the kernel is bound by writing its output)."""

    T: int
    N: int
    Px: int
    Py: int
    dvx1: int
    dvy1: int
    dvx2: int
    dvy2: int
    dw1: int
    dw2: int
    energy_loss: int


_MAIN = _MainColumns(*range(len(_MainColumns._fields)))


@njit(cache=True, error_model="numpy")
def _solve_batch(
    mass, inertia, position, velocity, yaw_rate, poi, theta, e, mu, main, flags, detail
):
    with_detail = detail.shape[0] > 0
    for i in range(main.shape[0]):
        r = _solve(
            mass[i, 0], inertia[i, 0], position[i, 0, 0], position[i, 0, 1],
            velocity[i, 0, 0], velocity[i, 0, 1], yaw_rate[i, 0],
            mass[i, 1], inertia[i, 1], position[i, 1, 0], position[i, 1, 1],
            velocity[i, 1, 0], velocity[i, 1, 1], yaw_rate[i, 1],
            poi[i, 0], poi[i, 1], theta[i], e[i], mu[i],
        )  # fmt: skip
        flags[i, 0] = r[COL.separating] != 0.0
        flags[i, 1] = r[COL.sliding] != 0.0
        main[i, _MAIN.T] = r[COL.T]
        main[i, _MAIN.N] = r[COL.N]
        main[i, _MAIN.Px] = r[COL.Px]
        main[i, _MAIN.Py] = r[COL.Py]
        main[i, _MAIN.dvx1] = r[COL.dvx1]
        main[i, _MAIN.dvy1] = r[COL.dvy1]
        main[i, _MAIN.dvx2] = r[COL.dvx2]
        main[i, _MAIN.dvy2] = r[COL.dvy2]
        main[i, _MAIN.dw1] = r[COL.dw1]
        main[i, _MAIN.dw2] = r[COL.dw2]
        main[i, _MAIN.energy_loss] = r[COL.energy_loss]
        if with_detail:
            for j in range(_NOUT):
                detail[i, j] = r[j]


@njit(cache=True, error_model="numpy")
def solve_one(m1, I1, x1, y1, vx1, vy1, w1, m2, I2, x2, y2, vx2, vy2, w2, px, py, th, e, mu):
    """One impact, compiled (callable from Python and from other ``@njit`` code): vehicle i's
    mass, yaw inertia (``inf`` for an immovable obstacle), CoG x, y, velocity x, y and yaw rate,
    the POI x, y, the contact-plane angle, restitution and friction, all SI floats. Returns the
    output row (a tuple of floats) whose columns :data:`COL` names."""
    return _solve(m1, I1, x1, y1, vx1, vy1, w1, m2, I2, x2, y2, vx2, vy2, w2, px, py, th, e, mu)


def pdof_to_clock(pdof_deg):
    """Clock position (1..12) of a principal direction of force [deg, CCW from the heading].

    12 o'clock is a force coming from straight ahead, 3 from the right, 9 from the left, 6 from
    behind (SAE J224 collision deformation classification). Works on floats and arrays; NaN -> 0.
    """
    a = np.asarray(pdof_deg, dtype=float)
    with np.errstate(invalid="ignore"):
        h = np.remainder(np.round(-a / 30.0), 12.0)
        h = np.where(h == 0.0, 12.0, h)
    h = np.where(np.isfinite(a), h, 0.0).astype(int)
    return int(h) if h.ndim == 0 else h


def _pdof_deg(fx, fy, heading):
    """Direction the force on a vehicle comes from, in degrees CCW from its heading, (-180, 180].

    0 is a frontal impact (force pointing rearward), +90 a hit on the left side. NaN for no force.
    """
    fx = np.asarray(fx, dtype=float)
    fy = np.asarray(fy, dtype=float)
    ang = np.arctan2(-fy, -fx) - np.asarray(heading, dtype=float)
    d = np.remainder(deg(ang) + 180.0, 360.0) - 180.0
    d = np.where(d == -180.0, 180.0, d)
    return np.where((fx == 0.0) & (fy == 0.0), np.nan, d)


@dataclass(frozen=True)
class VehicleState:
    """One vehicle's state at the collision configuration.

    mass [kg], yaw_inertia [kg m^2] (both ``inf`` for an immovable obstacle), position of the CoG
    [m, ground frame], heading [rad, CCW from +x], velocity of the CoG [m/s, ground frame, side-slip
    allowed], yaw_rate [rad/s, CCW positive].
    """

    mass: float
    yaw_inertia: float
    position: tuple[float, float]
    heading: float
    velocity: tuple[float, float]
    yaw_rate: float

    @staticmethod
    def at(vehicle, state) -> VehicleState:
        """The state of ``vehicle`` (anything with ``mass`` and ``yaw_inertia``) in ``state``
        (anything with ``position``, ``heading``, ``velocity``, ``yaw_rate``, e.g. a case's
        collision vehicle)."""
        p, v = state.position, state.velocity
        return VehicleState(
            mass=vehicle.mass,
            yaw_inertia=vehicle.yaw_inertia,
            position=(p[0], p[1]),
            heading=state.heading,
            velocity=(v[0], v[1]),
            yaw_rate=state.yaw_rate,
        )

    @staticmethod
    def fixed(position: tuple[float, float], heading: float = 0.0) -> VehicleState:
        """An immovable obstacle (wall, pole): infinite mass and yaw inertia, at rest."""
        x, y = position
        return VehicleState(math.inf, math.inf, (float(x), float(y)), heading, (0.0, 0.0), 0.0)

    @property
    def is_fixed(self) -> bool:
        return math.isinf(self.mass)


def kinetic_energy(mass, yaw_inertia, velocity, yaw_rate):
    """Translational + rotational kinetic energy [J]; an immovable body (inf mass) has none."""
    mass = np.asarray(mass, dtype=float)
    inertia = np.asarray(yaw_inertia, dtype=float)
    v = np.asarray(velocity, dtype=float)
    w = np.asarray(yaw_rate, dtype=float)
    v2 = np.sum(v * v, axis=-1)
    with np.errstate(invalid="ignore"):
        e = 0.5 * mass * v2 + 0.5 * inertia * w * w
    return np.where(np.isinf(mass), 0.0, e)


class ImpactResult(NamedTuple):
    """Result of one impact. SI units; impulses on vehicle 1 in N s; tuples are (vehicle 1, 2).

    Immutable (a NamedTuple: cheaper to build than a frozen dataclass on the live GUI path).
    """

    separating: bool
    sliding: bool
    poi: tuple[float, float]
    contact_plane_angle: float
    tangent: tuple[float, float]
    normal: tuple[float, float]
    impulse: tuple[float, float]
    impulse_tn: tuple[float, float]
    compression_tn: tuple[float, float]
    full_tn: tuple[float, float]
    c: tuple[float, float, float]
    cog_tn: tuple[tuple[float, float], tuple[float, float]]
    rel_velocity_pre_tn: tuple[float, float]
    rel_velocity_post_tn: tuple[float, float]
    energy_loss: float
    velocity_post: tuple[tuple[float, float], tuple[float, float]]
    yaw_rate_post: tuple[float, float]
    delta_v: tuple[tuple[float, float], tuple[float, float]]
    delta_v_abs: tuple[float, float]
    delta_omega: tuple[float, float]
    pdof_deg: tuple[float, float]
    clock: tuple[int, int]
    restitution: float
    friction: float

    def to_dict(self) -> dict:
        """The JSON interchange shape of ``crashviz impact`` (a contract: keys are kept)."""

        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        vehicles = []
        for i in range(2):
            vehicles.append(
                {
                    "velocity_post": list(self.velocity_post[i]),
                    "yaw_rate_post": self.yaw_rate_post[i],
                    "delta_v": list(self.delta_v[i]),
                    "delta_v_abs": self.delta_v_abs[i],
                    "delta_v_kmh": _kmh(self.delta_v_abs[i]),
                    "delta_yaw_rate": self.delta_omega[i],
                    "pdof_deg": num(self.pdof_deg[i]),
                    "clock": self.clock[i] if self.clock[i] else None,
                }
            )
        return {
            "sliding": self.sliding,
            "separating": self.separating,
            "poi": list(self.poi),
            "contact_plane_angle": self.contact_plane_angle,
            "impulse": list(self.impulse),
            "impulse_tn": list(self.impulse_tn),
            "compression_impulse_tn": list(self.compression_tn),
            "normal": list(self.normal),
            "relative_velocity_pre_tn": list(self.rel_velocity_pre_tn),
            "relative_velocity_post_tn": list(self.rel_velocity_post_tn),
            "energy_loss": self.energy_loss,
            "restitution": self.restitution,
            "friction": self.friction,
            "vehicles": vehicles,
        }


def _kmh(v: float) -> float:
    return float(ms_to_kmh(v))


def impact(
    v1: VehicleState,
    v2: VehicleState,
    *,
    poi: tuple[float, float],
    contact_plane_angle: float,
    restitution: float,
    friction: float,
) -> ImpactResult:
    """One impact (the scalar path, a few microseconds). See the module docstring for signs."""
    p1 = v1.position
    p2 = v2.position
    u1 = v1.velocity
    u2 = v2.velocity
    o = solve_one(
        float(v1.mass), float(v1.yaw_inertia), float(p1[0]), float(p1[1]),
        float(u1[0]), float(u1[1]), float(v1.yaw_rate),
        float(v2.mass), float(v2.yaw_inertia), float(p2[0]), float(p2[1]),
        float(u2[0]), float(u2[1]), float(v2.yaw_rate),
        float(poi[0]), float(poi[1]), float(contact_plane_angle),
        float(restitution), float(friction),
    )  # fmt: skip
    k = COL
    px, py = o[k.Px], o[k.Py]
    separating = o[k.separating] != 0.0
    if separating:
        pd1 = pd2 = math.nan
    else:
        pd1 = _pdof_scalar(-px, -py, v1.heading)
        pd2 = _pdof_scalar(px, py, v2.heading)
    dv1 = (o[k.dvx1], o[k.dvy1])
    dv2 = (o[k.dvx2], o[k.dvy2])
    dw = (o[k.dw1], o[k.dw2])
    return ImpactResult(
        separating=separating,
        sliding=o[k.sliding] != 0.0,
        poi=(float(poi[0]), float(poi[1])),
        contact_plane_angle=float(contact_plane_angle),
        tangent=(o[k.tx], o[k.ty]),
        normal=(o[k.nx], o[k.ny]),
        impulse=(px, py),
        impulse_tn=(o[k.T], o[k.N]),
        compression_tn=(o[k.T_C], o[k.N_C]),
        full_tn=(o[k.T_full], o[k.N_full]),
        c=(o[k.c1], o[k.c2], o[k.c3]),
        cog_tn=((o[k.t1], o[k.n1]), (o[k.t2], o[k.n2])),
        rel_velocity_pre_tn=(o[k.vT], o[k.vN]),
        rel_velocity_post_tn=(o[k.vT_post], o[k.vN_post]),
        energy_loss=o[k.energy_loss],
        velocity_post=((u1[0] + dv1[0], u1[1] + dv1[1]), (u2[0] + dv2[0], u2[1] + dv2[1])),
        yaw_rate_post=(v1.yaw_rate + dw[0], v2.yaw_rate + dw[1]),
        delta_v=(dv1, dv2),
        delta_v_abs=(math.hypot(*dv1), math.hypot(*dv2)),
        delta_omega=dw,
        pdof_deg=(pd1, pd2),
        clock=(_clock_scalar(pd1), _clock_scalar(pd2)),
        restitution=float(restitution),
        friction=float(friction),
    )


def _pdof_scalar(fx_from: float, fy_from: float, heading: float) -> float:
    """Angle [deg] of the direction a force comes from (given as the vector -F), CCW from heading."""
    d = math.degrees(math.atan2(fy_from, fx_from) - heading)
    d = math.fmod(d + 180.0, 360.0)
    if d <= 0.0:
        d += 360.0
    return d - 180.0


def _clock_scalar(pdof: float) -> int:
    if not math.isfinite(pdof):
        return 0
    h = round(-pdof / 30.0) % 12
    return 12 if h == 0 else int(h)


@dataclass(frozen=True)
class ImpactBatch:
    """Results of a batch of impacts: the fields of :class:`ImpactResult` as arrays, leading axis B.

    Per-vehicle fields have shape (B, 2) or (B, 2, 2) (vehicle axis second). The intermediate
    quantities of the paper (``c``, ``cog_tn``, relative velocities, ``compression_tn``,
    ``full_tn``, ``tangent``, ``normal``) are filled only with ``impact_batch(..., details=True)``
    and are ``None`` otherwise: the compact output keeps large batches memory-bound-cheap.
    """

    separating: np.ndarray
    sliding: np.ndarray
    impulse: np.ndarray
    impulse_tn: np.ndarray
    energy_loss: np.ndarray
    delta_v: np.ndarray
    delta_omega: np.ndarray
    velocity_pre: np.ndarray
    yaw_rate_pre: np.ndarray
    tangent: np.ndarray | None = None
    normal: np.ndarray | None = None
    compression_tn: np.ndarray | None = None
    full_tn: np.ndarray | None = None
    c: np.ndarray | None = None
    cog_tn: np.ndarray | None = None
    rel_velocity_pre_tn: np.ndarray | None = None
    rel_velocity_post_tn: np.ndarray | None = None

    @property
    def delta_v_abs(self) -> np.ndarray:
        """|delta-v| per vehicle [m/s], shape (B, 2)."""
        return np.hypot(self.delta_v[..., 0], self.delta_v[..., 1])

    @property
    def velocity_post(self) -> np.ndarray:
        """Post-crash CoG velocities [m/s], (B, 2, 2) (computed on access)."""
        return self.velocity_pre + self.delta_v

    @property
    def yaw_rate_post(self) -> np.ndarray:
        """Post-crash yaw rates [rad/s], (B, 2) (computed on access)."""
        return self.yaw_rate_pre + self.delta_omega

    def pdof_deg(self, heading) -> np.ndarray:
        """Principal direction of force per vehicle [deg CCW from heading], (B, 2); NaN if none."""
        h = np.broadcast_to(np.asarray(heading, dtype=float), self.delta_v.shape[:2])
        p = self.impulse
        return np.stack(
            [_pdof_deg(p[:, 0], p[:, 1], h[:, 0]), _pdof_deg(-p[:, 0], -p[:, 1], h[:, 1])], axis=1
        )

    def __len__(self) -> int:
        return self.separating.shape[0]


def impact_batch(
    *,
    mass,
    yaw_inertia,
    position,
    velocity,
    yaw_rate,
    poi,
    contact_plane_angle,
    restitution,
    friction,
    details: bool = False,
) -> ImpactBatch:
    """A batch of impacts (numba kernel, one core).

    Shapes: mass, yaw_inertia, yaw_rate (B, 2); position, velocity (B, 2, 2) [vehicle, xy];
    poi (B, 2); contact_plane_angle, restitution, friction (B,) or scalars. ``inf`` mass and
    inertia mark an immovable obstacle. Inputs are not validated here (this is the hot path);
    :mod:`crashviz.cli.commands.impact` validates user input.
    """

    # contiguous, writable float64 copies of broadcast inputs: one kernel signature whatever
    # the caller passes, so the compile (crashviz.analysis.kernels.compile_all) covers every caller
    def full(x, shape):
        return np.require(np.broadcast_to(np.asarray(x, dtype=float), shape), None, ("C", "W"))

    mass = np.require(np.asarray(mass, dtype=float), None, ("C", "W"))
    b = mass.shape[0]
    inertia = full(yaw_inertia, (b, 2))
    position = full(position, (b, 2, 2))
    velocity = full(velocity, (b, 2, 2))
    yaw_rate = full(yaw_rate, (b, 2))
    poi = full(poi, (b, 2))
    theta = full(contact_plane_angle, (b,))
    e = full(restitution, (b,))
    mu = full(friction, (b,))
    main = np.empty((b, len(_MAIN)))
    flags = np.empty((b, 2), dtype=np.bool_)
    detail = np.empty((b if details else 0, _NOUT))
    _solve_batch(
        mass, inertia, position, velocity, yaw_rate, poi, theta, e, mu, main, flags, detail
    )
    M = _MAIN
    dv = main[:, M.dvx1 : M.dvy2 + 1].reshape(b, 2, 2)
    dw = main[:, M.dw1 : M.dw2 + 1]
    extra = {}
    if details:
        C = COL
        extra = dict(
            tangent=detail[:, C.tx : C.ty + 1],
            normal=detail[:, C.nx : C.ny + 1],
            compression_tn=detail[:, C.T_C : C.N_C + 1],
            full_tn=detail[:, C.T_full : C.N_full + 1],
            c=detail[:, C.c1 : C.c3 + 1],
            cog_tn=detail[:, C.t1 : C.n2 + 1].reshape(b, 2, 2),
            rel_velocity_pre_tn=detail[:, C.vT : C.vN + 1],
            rel_velocity_post_tn=detail[:, C.vT_post : C.vN_post + 1],
        )
    return ImpactBatch(
        separating=flags[:, 0],
        sliding=flags[:, 1],
        impulse=main[:, M.Px : M.Py + 1],
        impulse_tn=main[:, M.T : M.N + 1],
        energy_loss=main[:, M.energy_loss],
        delta_v=dv,
        delta_omega=dw,
        velocity_pre=velocity,
        yaw_rate_pre=yaw_rate,
        **extra,
    )
