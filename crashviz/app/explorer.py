"""The explorer: the one owner of the POI, the contact plane, e and mu, and the impact at them.

:class:`Explorer` holds the four impact parameters the user moves (POI [m], plane [rad],
restitution, friction), which of them differ from the case as loaded, and what follows from them
at the configuration in force (read from the reconstruction editor, never copied): the impact
(:func:`crashviz.model.impact.impact`), the geometric rule's contact
(:func:`crashviz.model.contact.geometric_contact`) and the reconstruction's impact it is compared
with. Its readouts (:func:`explorer_readouts`, :func:`explain_readouts`,
:func:`delta_v_vehicle_axes`) are functions of that state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crashviz.analysis import reconstruct
from crashviz.app.casedata import Vehicles
from crashviz.app.checks import (
    LIMITS,
    Refused,
    check_finite,
    check_near,
    check_range,
    error_text,
)
from crashviz.app.speedunit import speed_text, speed_value
from crashviz.core.units import deg, rad, wrap_angle
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import impact

CONTACT_EDITS = frozenset({"poi", "plane", "restitution", "friction"})
"""The :attr:`crashviz.analysis.reconstruct.Reconstruction.edited` names the explorer owns."""


def cog_midpoint(vehicles: Vehicles) -> tuple[float, float]:
    """The midpoint [m] of the two CoGs: the POI may lie within :data:`crashviz.app.checks.POI_REACH` of it."""
    c = 0.5 * (np.asarray(vehicles[0].position) + np.asarray(vehicles[1].position))
    return float(c[0]), float(c[1])


def check_poi(x: float, y: float, vehicles: Vehicles) -> None:
    """Refuse a POI that is not finite or lies farther than :data:`crashviz.app.checks.POI_REACH` from the CoGs'
    midpoint (a typing slip, not a crash)."""
    check_finite(("POI x", x), ("POI y", y))
    check_near(("POI x", "POI y"), (x, y), cog_midpoint(vehicles), "the vehicles")


def impact_of(vehicles: Vehicles, poi, angle: float, e: float, mu: float):
    """The impact model at a configuration with one POI, plane, e and mu."""
    return impact(
        vehicles[0].vehicle_state(),
        vehicles[1].vehicle_state(),
        poi=poi,
        contact_plane_angle=angle,
        restitution=e,
        friction=mu,
    )


def _outline_key(vehicles: Vehicles) -> tuple:
    return tuple(
        (tuple(v.position), v.heading, v.length, v.width, v.cog_to_front) for v in vehicles
    )


@dataclass
class Explorer:
    """POI [m], contact plane [rad], restitution and friction, and the impact at them.

    ``edited`` names which of them differ from the case as loaded (:data:`CONTACT_EDITS`; a fit
    that varied them marks them too). ``result`` is the impact at the configuration in force
    (``None`` with ``error`` saying why), ``reference`` the reconstruction's as loaded, ``contact``
    the geometric rule's at the configuration in force (recomputed when the outlines move).
    """

    poi: tuple[float, float]
    contact_plane_angle: float
    restitution: float
    friction: float
    edited: frozenset[str] = frozenset()
    reference: Any = None
    result: Any = None
    contact: Any = None
    error: str = ""
    contact_error: str = ""
    _contact_at: tuple | None = field(default=None, repr=False)

    @classmethod
    def opened(cls, rec: reconstruct.Reconstruction, vehicles: Vehicles) -> Explorer:
        """The explorer of a case as loaded: the reconstruction's own POI, plane, e and mu."""
        ex = cls((float(rec.poi[0]), float(rec.poi[1])), float(rec.contact_plane_angle),
                 float(rec.restitution), float(rec.friction))  # fmt: skip
        try:
            ex.reference = impact_of(vehicles, ex.poi, ex.contact_plane_angle, ex.restitution,
                                     ex.friction)  # fmt: skip
        except Exception:  # noqa: BLE001 - no reference: the deviation reads "-"
            ex.reference = None
        ex.recompute(vehicles)
        return ex

    # ------------------------------------------------------------------ actions
    def set_poi(self, x: float, y: float, vehicles: Vehicles) -> None:
        """The POI at ``(x, y)`` [m, ground frame], used exactly; refused unless finite and
        within :data:`crashviz.app.checks.POI_REACH` of the CoGs' midpoint."""
        check_poi(x, y, vehicles)
        self._set_contact((float(x), float(y)), self.contact_plane_angle)

    def set_contact_plane_deg(self, angle_deg: float) -> None:
        """The contact plane (tangent direction) [deg, CCW from +x], wrapped."""
        check_finite(("Contact plane", angle_deg))
        check_range("Contact plane [deg]", angle_deg, *LIMITS["angle"])
        self._set_contact(self.poi, float(wrap_angle(rad(float(angle_deg)))))

    def set_pose(self, x: float, y: float, angle_rad: float, vehicles: Vehicles) -> None:
        """POI [m] and contact plane [rad] in one step (the gizmo)."""
        check_finite(("POI x", x), ("POI y", y), ("Contact plane", angle_rad))
        check_poi(x, y, vehicles)
        self._set_contact((float(x), float(y)), float(wrap_angle(float(angle_rad))))

    def set_restitution(self, e: float) -> None:
        """Restitution coefficient (0 plastic .. 1 elastic, :data:`LIMITS`)."""
        check_finite(("Restitution", e))
        check_range("Restitution", e, *LIMITS["restitution"])
        if float(e) != self.restitution:
            self.edited |= {"restitution"}
        self.restitution = float(e)

    def set_friction(self, mu: float) -> None:
        """Inter-vehicle friction coefficient (0 .. 1.5, :data:`LIMITS`)."""
        check_finite(("Friction", mu))
        check_range("Friction", mu, *LIMITS["friction"])
        if float(mu) != self.friction:
            self.edited |= {"friction"}
        self.friction = float(mu)

    def snap_geometric(self) -> None:
        """POI and contact plane from the geometric rule (overlap centroid)."""
        c = self.contact
        if c is None or not getattr(c, "contact", False) or c.poi is None:
            raise Refused(
                "Geometric rule: the outlines do not overlap at the collision configuration"
            )
        self._set_contact((float(c.poi[0]), float(c.poi[1])),
                          float(wrap_angle(float(c.contact_plane_angle))))  # fmt: skip

    def follow(self, poi: tuple[float, float], angle: float) -> None:
        """The POI and plane the configuration in force applies (the post-crash phase's and the
        simulation's choice after a pose edit): not an edit of the explorer's."""
        self.poi = (float(poi[0]), float(poi[1]))
        self.contact_plane_angle = float(angle)

    def take(self, rec: reconstruct.Reconstruction) -> None:
        """A reconstruction's POI, plane, e and mu and their edit marks (a fit, its undo, the
        case as loaded)."""
        self.poi = (float(rec.poi[0]), float(rec.poi[1]))
        self.contact_plane_angle = float(rec.contact_plane_angle)
        self.restitution = float(rec.restitution)
        self.friction = float(rec.friction)
        self.edited = frozenset(rec.edited & CONTACT_EDITS)

    def _set_contact(self, poi: tuple[float, float], angle: float) -> None:
        marks = {n for n, changed in (("poi", poi != self.poi),
                                       ("plane", angle != self.contact_plane_angle)) if changed}  # fmt: skip
        self.edited |= marks
        self.poi, self.contact_plane_angle = poi, angle

    # ------------------------------------------------------------------ derived
    def recompute(self, vehicles: Vehicles) -> None:
        """The impact at the configuration ``vehicles`` (the editor's), and the geometric
        rule's contact when the outlines moved."""
        key = _outline_key(vehicles)
        if key != self._contact_at:
            self._contact_at = key
            self.contact_error = ""
            try:
                self.contact = geometric_contact(vehicles[0].outline(), vehicles[1].outline())
            except Exception as exc:  # noqa: BLE001 - a failing rule must not stop the app
                self.contact = None
                self.contact_error = f"Geometric rule unavailable: {error_text(exc)}"
        self.error = ""
        try:
            self.result = impact_of(vehicles, self.poi, self.contact_plane_angle,
                                    self.restitution, self.friction)  # fmt: skip
        except Exception as exc:  # noqa: BLE001
            self.result = None
            self.error = f"Impact model failed: {error_text(exc)}"


# ---------------------------------------------------------------------------------- readouts
def tangent(ex: Explorer) -> tuple[float, float]:
    """Unit vector along the contact plane."""
    return (math.cos(ex.contact_plane_angle), math.sin(ex.contact_plane_angle))


def _r1(x: float) -> float:
    """Round to 0.1 without a printed minus sign on zero (-0.04 -> 0.0)."""
    return round(float(x), 1) + 0.0


def heading_deg(vx: float, vy: float) -> float:
    """Direction [deg] of a velocity."""
    return float(deg(math.atan2(vy, vx)))


def inside_convex(point: tuple[float, float], corners: np.ndarray) -> bool:
    """Whether a point lies inside (or on) a counter-clockwise convex polygon."""
    p = np.asarray(point, dtype=float)
    a = corners
    b = np.roll(corners, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (p[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[0] - a[:, 0])
    return bool(np.all(cross >= -1e-12))


def delta_v_vehicle_axes(ex: Explorer, vehicles: Vehicles, i: int) -> tuple[float, float]:
    """Vehicle ``i``'s delta-v [m/s] in its own axes at the configuration (ISO 8855):
    (longitudinal, lateral) = ((v' - v) . x_i, (v' - v) . y_i) with x_i the heading and y_i
    to the left; a frontal impact gives a negative longitudinal delta-v, a hit from the
    right (pushing the car to its left) a positive lateral one. (0, 0) without a result."""
    r = ex.result
    if r is None:
        return 0.0, 0.0
    v = vehicles[i]
    dv = np.asarray(r.velocity_post[i], dtype=float) - np.asarray(v.velocity, dtype=float)
    c, s_ = math.cos(v.heading), math.sin(v.heading)
    return float(dv[0] * c + dv[1] * s_), float(-dv[0] * s_ + dv[1] * c)


def explorer_readouts(ex: Explorer, vehicles: Vehicles, unit: str) -> dict[str, str]:
    """The explorer's text, keyed ``poi``, ``poi_note``, ``status``, ``delta_v_1``,
    ``delta_v_axes_1``, ``post_1``, ``pdof_1`` (and ``_2``), ``energy``, ``impulse``,
    ``deviation_1``, ``deviation_2``; every speed in ``unit``."""

    def speed(v_ms: float, signed: bool = False) -> str:
        return speed_text(float(v_ms), unit, signed=signed)

    out: dict[str, str] = {}
    out["poi"] = (
        f"POI ({ex.poi[0]:.2f}, {ex.poi[1]:.2f}) m, contact plane "
        f"{float(deg(ex.contact_plane_angle)):.1f} deg, "
        f"e = {ex.restitution:.2f}, mu = {ex.friction:.2f}"
    )
    inside = [inside_convex(ex.poi, v.outline()) for v in vehicles]
    out["poi_note"] = (
        ""
        if any(inside)
        else "POI lies outside both vehicle outlines (a lever arm the crash cannot have)"
    )
    r = ex.result
    if r is None:
        out["status"] = "No result: " + (ex.error or "impact model unavailable")
        return out
    if r.separating:
        out["status"] = "No momentum exchange: the contact points separate along the normal"
    else:
        out["status"] = (
            "Sliding impact (friction limit reached)"
            if r.sliding
            else "Full impact (common velocity at the POI)"
        )
    for i in range(2):
        k = i + 1
        out[f"delta_v_{k}"] = speed(r.delta_v_abs[i])
        lon, lat = delta_v_vehicle_axes(ex, vehicles, i)
        out[f"delta_v_axes_{k}"] = f"{speed(lon, True)} / {speed(lat, True)}"
        vx, vy = r.velocity_post[i]
        out[f"post_{k}"] = (
            f"{speed(math.hypot(vx, vy))} at {heading_deg(vx, vy):.0f} deg, "
            f"yaw rate {deg(r.yaw_rate_post[i]):.1f} deg/s"
        )
        pd = r.pdof_deg[i]
        out[f"pdof_{k}"] = "-" if not math.isfinite(pd) else f"{pd:.0f} deg ({r.clock[i]} o'clock)"
    out["energy"] = f"{_r1(r.energy_loss / 1000.0):.1f} kJ"
    px, py = (float(a) for a in r.impulse)
    t_imp, n_imp = (float(a) for a in r.impulse_tn)
    out["impulse"] = (
        f"{math.hypot(px, py):.0f} N s on vehicle 1 (T = {t_imp:.0f} N s along the plane, "
        f"N = {n_imp:.0f} N s normal; vehicle 2 receives -P)"
    )
    ref = ex.reference
    for i in range(2):
        out[f"deviation_{i + 1}"] = (
            "-" if ref is None else speed(r.delta_v_abs[i] - ref.delta_v_abs[i], True)
        )
    return out


def explain_readouts(ex: Explorer, unit: str) -> dict[str, str]:
    """The Explain panel's lines: the paper's intermediate quantities of :attr:`Explorer.result`
    (empty without one); speeds in ``unit``, in km/h also in m/s (the unit the equations'
    impulses [N s] and c1-c3 [1/kg] give)."""
    r = ex.result
    if r is None:
        return {}

    def v(v_ms: float) -> str:
        x = float(v_ms)
        if unit == "m/s":
            return f"{x:.3f} m/s"
        return f"{speed_value(x, unit):.3f} {unit} ({x:.3f} m/s)"

    vT, vN = r.rel_velocity_pre_tn
    c1, c2, c3 = r.c
    tf, nf = r.full_tn
    tc, nc = r.compression_tn
    t, n = r.impulse_tn
    (t1, n1), (t2, n2) = r.cog_tn
    out = {
        "cog_tn": f"t1 = {t1:.3f} m, n1 = {n1:.3f} m, t2 = {t2:.3f} m, n2 = {n2:.3f} m (Fig. 1)",
        "vT": f"vT = {v(vT)} (eqs 5-8: relative tangential velocity at the POI)",
        "vN": f"vN = {v(vN)} (eqs 5-8: relative normal velocity; < 0 approaching)",
        "c1": f"c1 = {c1:.4e} 1/kg (eq 17)",
        "c2": f"c2 = {c2:.4e} 1/kg (eq 18)",
        "c3": f"c3 = {c3:.4e} 1/kg (eq 19)",
        "T_C": f"T_C = {tf:.1f} N s (eq 20, full impact)",
        "N_C": f"N_C = {nf:.1f} N s (eq 21, full impact)",
    }
    if r.separating:
        out["sliding_test"] = "vN >= 0: the contact separates, no momentum exchange"
    else:
        lim = ex.friction * abs(nf)
        verdict = (
            "> so sliding: eqs 24-25 replace eq 20"
            if abs(tf) > lim
            else "<= so full impact: eqs 20-21 hold"
        )
        out["sliding_test"] = f"|T_C| = {abs(tf):.1f} N s {verdict} (mu |N_C| = {lim:.1f} N s)"
    out["compression"] = f"compression impulse used: T_C = {tc:.1f} N s, N_C = {nc:.1f} N s"
    out["T"] = f"T = (1 + e) T_C = {t:.1f} N s (eq 22)"
    out["N"] = f"N = (1 + e) N_C = {n:.1f} N s (eq 23)"
    vtp, vnp = r.rel_velocity_post_tn
    out["post"] = f"v'T = {v(vtp)}, v'N = {v(vnp)} (eqs 15-16 with T, N)"
    return out
