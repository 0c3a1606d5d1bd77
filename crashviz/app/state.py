"""The app's headless state: case, POI and contact plane, parameters, results and every readout.

:class:`AppState` is plain Python with no viser in it. The GUI (:mod:`crashviz.app.gui`) binds its
widgets to one ``AppState`` per browser tab and calls its methods on every user action; the tests
drive the same methods without a browser. Every number shown comes from a core function
(:func:`crashviz.impact.impact`, :func:`crashviz.impact.impact_batch`,
:func:`crashviz.contact.geometric_contact`, the forward simulation).

User actions never raise: bad input or a failing core call becomes :attr:`AppState.message` and
the previous valid state is kept, so a drag to an absurd place cannot stop the server.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from crashviz import systems
from crashviz.case import CollisionVehicle, default_case_path
from crashviz.casetools import load_case
from crashviz.contact import geometric_contact
from crashviz.impact import VehicleState, impact, impact_batch
from crashviz.simulate import simulate
from crashviz.units import deg, ms_to_kmh, rad, wrap_angle
from crashviz.vehicle import Vehicle

SYSTEMS = systems.names()
"""Replay systems (the registry's, :mod:`crashviz.systems`): the original accident and every
system in vehicle 1 or in vehicle 2."""

SYSTEM_LABELS = {
    name: ("Baseline" if not systems.get(name).active else systems.get(name).label)
    for name in SYSTEMS
}

MapReference = Literal["current", "reconstruction"]


@dataclass(frozen=True)
class VehicleInfo:
    """One vehicle as the app uses it: the vehicle (:class:`crashviz.vehicle.Vehicle`, the one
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
        return VehicleState(
            mass=self.mass,
            yaw_inertia=self.yaw_inertia,
            position=self.position,
            heading=self.heading,
            velocity=self.velocity,
            yaw_rate=self.yaw_rate,
        )


@dataclass(frozen=True)
class CollisionSetup:
    """The collision configuration of a case as the explorer uses it (SI units, radians).

    ``poi`` / ``contact_plane_angle`` are the reconstruction's own choice (a manual POI in the case
    file, or the geometric rule when the case asks for it); ``None`` when neither is available.
    """

    case_id: str
    title: str
    vehicles: tuple[VehicleInfo, VehicleInfo]
    restitution: float
    friction: float
    poi: tuple[float, float] | None
    contact_plane_angle: float | None
    rule: str
    occluders: tuple[tuple[str, str, np.ndarray], ...] = ()
    road: Any = None


def scenario_from_case(case: Any) -> CollisionSetup:
    """Build a :class:`CollisionSetup` from a loaded :class:`crashviz.case.Case`."""
    col = case.collision
    vehicles = []
    for i, (veh, st) in enumerate(zip(case.vehicles, col.vehicles, strict=True)):
        vehicles.append(VehicleInfo(veh, st, str(veh.name or f"vehicle {i + 1}")))
    contact = getattr(col, "contact", None)
    rule = str(getattr(contact, "rule", "manual") if contact is not None else "manual")
    poi = getattr(contact, "poi", None) if contact is not None else None
    cpa = getattr(contact, "contact_plane_angle", None) if contact is not None else None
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
        restitution=float(col.restitution),
        friction=float(col.friction),
        poi=None if poi is None else (float(poi[0]), float(poi[1])),
        contact_plane_angle=None if cpa is None else float(cpa),
        rule=rule,
        occluders=tuple(occluders),
        road=getattr(case, "road", None),
    )


@dataclass(frozen=True)
class SensitivityMap:
    """delta-v deviation over a square grid of POIs around a centre, same contact plane.

    ``deviation_kmh[j, i]`` belongs to the POI ``(xs[i], ys[j])``: the grid POI's delta-v minus the
    reference delta-v [km/h] for ``vehicle`` (0 or 1). ``separating[j, i]`` marks POIs at which the
    contact separates (no momentum exchange; their deviation is ``-reference``). ``limit_kmh`` is
    the colour-scale limit: the 95th percentile of |deviation| over the contacting POIs.
    """

    xs: np.ndarray
    ys: np.ndarray
    deviation_kmh: np.ndarray
    separating: np.ndarray
    vehicle: int
    reference: MapReference
    reference_kmh: float
    limit_kmh: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the grid POIs."""
        return float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1])


@dataclass
class ReplayView:
    """The replay selection and the cursor: which runs are shown and at which time [s]."""

    system: str = "baseline"
    ghost: str | None = None
    time: float = 0.0
    speed: float = 1.0
    playing: bool = False


def _r1(x: float) -> float:
    """Round to 0.1 without a printed minus sign on zero (-0.04 -> 0.0)."""
    return round(float(x), 1) + 0.0


def _fmt_kmh(v_ms: float) -> str:
    return f"{_r1(ms_to_kmh(v_ms)):.1f} km/h"


def _fmt_signed_kmh(v_ms: float) -> str:
    return f"{_r1(ms_to_kmh(v_ms)):+.1f} km/h"


def _heading_deg(vx: float, vy: float) -> float:
    return float(deg(math.atan2(vy, vx)))


def _inside_convex(point: tuple[float, float], corners: np.ndarray) -> bool:
    """Whether a point lies inside (or on) a counter-clockwise convex polygon."""
    p = np.asarray(point, dtype=float)
    a = corners
    b = np.roll(corners, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (p[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[0] - a[:, 0])
    return bool(np.all(cross >= -1e-12))


@dataclass
class AppState:
    """Everything one browser tab shows, as plain data, plus one method per user action.

    Create it with :meth:`from_path` (never raises; a broken case ends up in :attr:`case_error`)
    or :meth:`from_scenario`. After any action the public attributes describe the new state:
    :attr:`result` (the :class:`crashviz.impact.ImpactResult` at the current POI and plane),
    :attr:`reference` (the reconstruction's result), :attr:`readouts` and :attr:`explain` (the
    text of every readout, keyed by name) and :attr:`message` (the last error, or "").
    """

    scenario: CollisionSetup | None = None
    case_path: Path | None = None
    case_error: str = ""
    message: str = ""
    poi: tuple[float, float] = (0.0, 0.0)
    contact_plane_angle: float = 0.0
    restitution: float = 0.0
    friction: float = 0.0
    result: Any = None
    reference: Any = None
    contact: Any = None
    readouts: dict[str, str] = field(default_factory=dict)
    explain: dict[str, str] = field(default_factory=dict)
    map_reference: MapReference = "current"
    map_vehicle: int = 0
    map_half_size: float = 2.5
    map_resolution: int = 100
    replay: ReplayView = field(default_factory=ReplayView)
    replay_runs: dict[str, Any] = field(default_factory=dict)
    replay_readouts: dict[str, str] = field(default_factory=dict)
    _case_obj: Any = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_scenario(cls, scenario: CollisionSetup, *, case: Any = None) -> AppState:
        state = cls()
        state._set_scenario(scenario, case)
        return state

    @classmethod
    def from_path(cls, path: str | Path | None = None) -> AppState:
        """Open a case file (``None``: the default case). Never raises."""
        state = cls()
        state.open_case(path)
        return state

    def open_case(self, path: str | Path | None = None) -> bool:
        """User action: open a case file. A broken file sets :attr:`case_error` and clears the
        scenario (the GUI shows the error in place of the scene); returns whether it loaded."""
        try:
            p = Path(default_case_path() if path is None else path)
            self.case_path = p
            case = load_case(p)
            scenario = scenario_from_case(case)
        except Exception as exc:  # noqa: BLE001 - every failure must reach the user, not the server
            self.scenario = None
            self._case_obj = None
            self.result = self.reference = self.contact = None
            self.replay_runs = {}
            self.case_error = _error_text(exc)
            self.message = self.case_error
            self.readouts = {"status": f"Case not loaded: {self.case_error}"}
            self.explain = {}
            self.replay_readouts = {}
            return False
        self._set_scenario(scenario, case)
        return True

    def _set_scenario(self, scenario: CollisionSetup, case: Any = None) -> None:
        self.scenario = scenario
        self._case_obj = case
        self.case_error = ""
        self.message = ""
        self.replay_runs = {}
        self.replay = ReplayView()
        self.replay_readouts = {}
        self.restitution = scenario.restitution
        self.friction = scenario.friction
        self.contact = self._geometric_contact()
        poi, cpa = self._reconstruction_poi_plane()
        self.poi, self.contact_plane_angle = poi, cpa
        self.reference = self._safe_impact(poi, cpa, scenario.restitution, scenario.friction)
        self._recompute()

    # ------------------------------------------------------------------ explorer actions
    def set_poi(self, x: float, y: float) -> None:
        """User action: move the point of impact to ``(x, y)`` [m, ground frame]."""
        if not self._check_finite(("POI x", x), ("POI y", y)):
            return
        self.poi = (float(x), float(y))
        self._recompute()

    def set_contact_plane_deg(self, angle_deg: float) -> None:
        """User action: set the contact plane (tangent direction) [deg, CCW from +x]."""
        if not self._check_finite(("Contact plane", angle_deg)):
            return
        self.contact_plane_angle = float(wrap_angle(rad(float(angle_deg))))
        self._recompute()

    def set_pose(self, x: float, y: float, angle_rad: float) -> None:
        """User action from the gizmo: POI [m] and contact plane [rad] in one step."""
        if not self._check_finite(("POI x", x), ("POI y", y), ("Contact plane", angle_rad)):
            return
        self.poi = (float(x), float(y))
        self.contact_plane_angle = float(wrap_angle(float(angle_rad)))
        self._recompute()

    def set_restitution(self, e: float) -> None:
        """User action: restitution coefficient (0 plastic .. 1 elastic)."""
        if not self._check_finite(("Restitution", e)):
            return
        if not 0.0 <= e <= 1.0:
            self.message = f"Restitution must be between 0 and 1 (got {e:g})"
            return
        self.restitution = float(e)
        self._recompute()

    def set_friction(self, mu: float) -> None:
        """User action: inter-vehicle friction coefficient (>= 0)."""
        if not self._check_finite(("Friction", mu)):
            return
        if mu < 0.0:
            self.message = f"Friction must be >= 0 (got {mu:g})"
            return
        self.friction = float(mu)
        self._recompute()

    def snap_geometric(self) -> None:
        """User action: POI and contact plane from the geometric rule (overlap centroid)."""
        if self.scenario is None:
            return
        c = self.contact
        if c is None or not getattr(c, "contact", False) or c.poi is None:
            self.message = (
                "Geometric rule: the outlines do not overlap at the collision configuration"
            )
            return
        self.poi = (float(c.poi[0]), float(c.poi[1]))
        self.contact_plane_angle = float(wrap_angle(float(c.contact_plane_angle)))
        self._recompute()

    def snap_reconstruction(self) -> None:
        """User action: back to the case's own POI and contact plane (and its e and mu)."""
        if self.scenario is None:
            return
        self.poi, self.contact_plane_angle = self._reconstruction_poi_plane()
        self.restitution = self.scenario.restitution
        self.friction = self.scenario.friction
        self._recompute()

    def set_map_reference(self, reference: str) -> None:
        """User action: colour the sensitivity map relative to the current result or the
        reconstruction's."""
        if reference not in ("current", "reconstruction"):
            self.message = (
                f"Map reference must be 'current' or 'reconstruction' (got {reference!r})"
            )
            return
        self.map_reference = reference  # type: ignore[assignment]

    def set_map_vehicle(self, vehicle: int) -> None:
        """User action: which vehicle's delta-v the sensitivity map shows (0 or 1)."""
        if vehicle not in (0, 1):
            self.message = f"Map vehicle must be 0 or 1 (got {vehicle!r})"
            return
        self.map_vehicle = int(vehicle)

    # ------------------------------------------------------------------ derived data
    @property
    def contact_plane_deg(self) -> float:
        return float(deg(self.contact_plane_angle))

    @property
    def loaded(self) -> bool:
        return self.scenario is not None

    def tangent(self) -> tuple[float, float]:
        return (math.cos(self.contact_plane_angle), math.sin(self.contact_plane_angle))

    def sensitivity_map(
        self, *, n: int | None = None, half_size: float | None = None
    ) -> SensitivityMap | None:
        """delta-v deviation on an ``n`` x ``n`` grid of POIs centred on the current POI.

        Same contact plane, restitution and friction; one :func:`crashviz.impact.impact_batch`
        call. Returns ``None`` when no case is loaded or the reference has no value.
        """
        sc = self.scenario
        if sc is None:
            return None
        n = self.map_resolution if n is None else int(n)
        h = self.map_half_size if half_size is None else float(half_size)
        ref = self.result if self.map_reference == "current" else self.reference
        if ref is None:
            return None
        try:
            xs = self.poi[0] + np.linspace(-h, h, n)
            ys = self.poi[1] + np.linspace(-h, h, n)
            gx, gy = np.meshgrid(xs, ys)  # [j, i] -> (xs[i], ys[j])
            b = n * n
            v1, v2 = sc.vehicles
            batch = impact_batch(
                mass=np.broadcast_to([v1.mass, v2.mass], (b, 2)),
                yaw_inertia=np.broadcast_to([v1.yaw_inertia, v2.yaw_inertia], (b, 2)),
                position=np.broadcast_to([v1.position, v2.position], (b, 2, 2)),
                velocity=np.broadcast_to([v1.velocity, v2.velocity], (b, 2, 2)),
                yaw_rate=np.broadcast_to([v1.yaw_rate, v2.yaw_rate], (b, 2)),
                poi=np.stack([gx.ravel(), gy.ravel()], axis=1),
                contact_plane_angle=self.contact_plane_angle,
                restitution=self.restitution,
                friction=self.friction,
            )
        except Exception as exc:  # noqa: BLE001
            self.message = f"Sensitivity map failed: {_error_text(exc)}"
            return None
        k = self.map_vehicle
        ref_dv = float(ref.delta_v_abs[k])
        dev = ms_to_kmh(batch.delta_v_abs[:, k] - ref_dv).reshape(n, n)
        finite = np.abs(dev[np.isfinite(dev) & ~batch.separating.reshape(n, n)])
        # The colour scale spans the 95th percentile of |deviation| over contacting POIs: a few
        # extreme lever arms at the grid's corners would otherwise wash out the structure.
        limit = float(np.percentile(finite, 95.0)) if finite.size else 0.0
        return SensitivityMap(
            xs=xs,
            ys=ys,
            deviation_kmh=dev,
            separating=batch.separating.reshape(n, n),
            vehicle=k,
            reference=self.map_reference,
            reference_kmh=float(ms_to_kmh(ref_dv)),
            limit_kmh=limit,
        )

    # ------------------------------------------------------------------ internals
    def _check_finite(self, *pairs: tuple[str, float]) -> bool:
        for name, value in pairs:
            try:
                ok = math.isfinite(float(value))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                self.message = f"{name} must be a finite number (got {value!r})"
                return False
        return True

    def _geometric_contact(self):
        sc = self.scenario
        if sc is None:
            return None
        try:
            return geometric_contact(sc.vehicles[0].outline(), sc.vehicles[1].outline())
        except Exception as exc:  # noqa: BLE001 - a missing or failing rule must not stop the app
            self.message = f"Geometric rule unavailable: {_error_text(exc)}"
            return None

    def _reconstruction_poi_plane(self) -> tuple[tuple[float, float], float]:
        """The case's own POI and plane; the geometric rule when the case asks for it or gives
        none; as a last resort the midpoint of the CoGs with the plane across their line."""
        sc = self.scenario
        assert sc is not None
        if sc.rule != "geometric" and sc.poi is not None and sc.contact_plane_angle is not None:
            return sc.poi, float(wrap_angle(sc.contact_plane_angle))
        c = self.contact
        if c is not None and getattr(c, "contact", False) and c.poi is not None:
            return (float(c.poi[0]), float(c.poi[1])), float(wrap_angle(c.contact_plane_angle))
        p1 = np.asarray(sc.vehicles[0].position)
        p2 = np.asarray(sc.vehicles[1].position)
        mid = 0.5 * (p1 + p2)
        d = p1 - p2
        angle = math.atan2(d[1], d[0]) + 0.5 * math.pi
        self.message = "No POI in the case and the outlines do not overlap: using the CoG midpoint"
        return (float(mid[0]), float(mid[1])), float(wrap_angle(angle))

    def _safe_impact(self, poi, cpa, e, mu):
        sc = self.scenario
        if sc is None:
            return None
        try:
            return impact(
                sc.vehicles[0].vehicle_state(),
                sc.vehicles[1].vehicle_state(),
                poi=poi,
                contact_plane_angle=cpa,
                restitution=e,
                friction=mu,
            )
        except Exception as exc:  # noqa: BLE001
            self.message = f"Impact model failed: {_error_text(exc)}"
            return None

    def _recompute(self) -> None:
        self.message = ""
        if self.scenario is None:
            return
        self.result = self._safe_impact(
            self.poi, self.contact_plane_angle, self.restitution, self.friction
        )
        self.readouts = self._make_readouts()
        self.explain = self._make_explain()

    def _make_readouts(self) -> dict[str, str]:
        sc = self.scenario
        r = self.result
        out: dict[str, str] = {}
        assert sc is not None
        out["case"] = f"{sc.title} ({sc.case_id})"
        out["poi"] = (
            f"POI ({self.poi[0]:.2f}, {self.poi[1]:.2f}) m, contact plane {self.contact_plane_deg:.1f} deg, "
            f"e = {self.restitution:.2f}, mu = {self.friction:.2f}"
        )
        inside = [_inside_convex(self.poi, v.outline()) for v in sc.vehicles]
        out["poi_note"] = (
            ""
            if any(inside)
            else "POI lies outside both vehicle outlines (a lever arm the crash cannot have)"
        )
        if r is None:
            out["status"] = "No result: " + (self.message or "impact model unavailable")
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
            out[f"delta_v_{k}"] = _fmt_kmh(r.delta_v_abs[i])
            vx, vy = r.velocity_post[i]
            out[f"post_{k}"] = (
                f"{_fmt_kmh(math.hypot(vx, vy))} at {_heading_deg(vx, vy):.0f} deg, "
                f"yaw rate {deg(r.yaw_rate_post[i]):.1f} deg/s"
            )
            pd = r.pdof_deg[i]
            out[f"pdof_{k}"] = (
                "-" if not math.isfinite(pd) else f"{pd:.0f} deg ({r.clock[i]} o'clock)"
            )
        out["energy"] = f"{_r1(r.energy_loss / 1000.0):.1f} kJ"
        ref = self.reference
        if ref is None:
            out["deviation_1"] = out["deviation_2"] = "-"
        else:
            for i in range(2):
                out[f"deviation_{i + 1}"] = _fmt_signed_kmh(r.delta_v_abs[i] - ref.delta_v_abs[i])
        return out

    def _make_explain(self) -> dict[str, str]:
        r = self.result
        if r is None:
            return {}
        vT, vN = r.rel_velocity_pre_tn
        c1, c2, c3 = r.c
        tf, nf = r.full_tn
        tc, nc = r.compression_tn
        t, n = r.impulse_tn
        (t1, n1), (t2, n2) = r.cog_tn
        mu = self.friction
        out = {
            "cog_tn": f"t1 = {t1:.3f} m, n1 = {n1:.3f} m, t2 = {t2:.3f} m, n2 = {n2:.3f} m (Fig. 1)",
            "vT": f"vT = {vT:.3f} m/s (eqs 5-8: relative tangential velocity at the POI)",
            "vN": f"vN = {vN:.3f} m/s (eqs 5-8: relative normal velocity; < 0 approaching)",
            "c1": f"c1 = {c1:.4e} 1/kg (eq 17)",
            "c2": f"c2 = {c2:.4e} 1/kg (eq 18)",
            "c3": f"c3 = {c3:.4e} 1/kg (eq 19)",
            "T_C": f"T_C = {tf:.1f} N s (eq 20, full impact)",
            "N_C": f"N_C = {nf:.1f} N s (eq 21, full impact)",
        }
        if r.separating:
            out["sliding_test"] = "vN >= 0: the contact separates, no momentum exchange"
        else:
            lim = mu * abs(nf)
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
        out["post"] = f"v'T = {vtp:.3f} m/s, v'N = {vnp:.3f} m/s (eqs 15-16 with T, N)"
        return out

    # ------------------------------------------------------------------ replay
    def replay_available(self) -> bool:
        return bool(self.replay_runs)

    def ensure_replay(self) -> bool:
        """Run the forward simulation for every system once per case (lazily: the explorer does
        not need it). Returns whether runs are available; failures go to :attr:`message`."""
        if self.replay_runs:
            return True
        if self._case_obj is None:
            self.message = "Replay needs a case loaded from a case file"
            return False
        try:
            runs = {system: simulate(self._case_obj, system) for system in SYSTEMS}
        except Exception as exc:  # noqa: BLE001
            self.message = f"Forward simulation failed: {_error_text(exc)}"
            return False
        if any(r.trajectory is None for r in runs.values()):
            self.message = "Forward simulation returned no trajectory to replay"
            return False
        self.replay_runs = runs
        self.replay = ReplayView(time=self.replay_start())
        self._replay_recompute()
        return True

    def replay_start(self) -> float:
        return (
            min(float(r.trajectory.t[0]) for r in self.replay_runs.values())
            if self.replay_runs
            else 0.0
        )

    def replay_end(self) -> float:
        return (
            max(float(r.trajectory.t[-1]) for r in self.replay_runs.values())
            if self.replay_runs
            else 0.0
        )

    def select_replay_system(self, system: str, ghost: str | None = None) -> None:
        """User action: the run to replay and, optionally, a second one drawn as a ghost."""
        if system not in SYSTEMS or (ghost is not None and ghost not in SYSTEMS):
            self.message = f"Unknown system {system!r} / {ghost!r} (known: {', '.join(SYSTEMS)})"
            return
        if not self.ensure_replay():
            return
        self.replay.system = system
        self.replay.ghost = None if ghost == system else ghost
        self._replay_recompute()

    def set_time(self, t: float) -> None:
        """User action: move the replay cursor to ``t`` [s, case time axis] (clamped)."""
        if not self._check_finite(("Time", t)):
            return
        if not self.ensure_replay():
            return
        self.replay.time = float(min(max(float(t), self.replay_start()), self.replay_end()))
        self._replay_recompute()

    def set_replay_speed(self, speed: float) -> None:
        """User action: playback speed (1 = real time), 0.05 .. 10."""
        if not self._check_finite(("Speed", speed)):
            return
        self.replay.speed = float(min(max(float(speed), 0.05), 10.0))

    def advance(self, wall_dt: float) -> bool:
        """Advance the cursor by ``wall_dt`` [s] of wall time at the playback speed; returns
        whether the end was reached (playback then stops)."""
        if not self.replay_runs:
            return True
        end = self.replay_end()
        self.set_time(self.replay.time + wall_dt * self.replay.speed)
        done = self.replay.time >= end
        if done:
            self.replay.playing = False
        return done

    def replay_frame(self, system: str | None = None) -> int:
        """Index of the trajectory frame shown at the cursor for ``system`` (default: primary)."""
        run = self.replay_runs[system or self.replay.system]
        t = run.trajectory.t
        k = int(np.searchsorted(t, self.replay.time + 1e-9, side="right")) - 1
        return min(max(k, 0), len(t) - 1)

    def _replay_recompute(self) -> None:
        self.message = ""
        self.replay_readouts = self._make_replay_readouts()

    def _make_replay_readouts(self) -> dict[str, str]:
        if not self.replay_runs or self.scenario is None:
            return {}
        view = self.replay
        run = self.replay_runs[view.system]
        tr = run.trajectory
        k = self.replay_frame()
        names = [v.name for v in self.scenario.vehicles]
        out: dict[str, str] = {}
        out["system"] = SYSTEM_LABELS[view.system] + (
            f" (ghost: {SYSTEM_LABELS[view.ghost]})" if view.ghost else ""
        )
        out["time"] = f"t = {float(tr.t[k]):.2f} s"
        out["speeds"] = ", ".join(f"{names[i]} {_fmt_kmh(float(tr.speed[k, i]))}" for i in range(2))
        spec = systems.get(view.system)
        equipped = spec.vehicle
        if equipped is None:
            out["cms"] = "No CMS (baseline)"
        else:
            sf = int(tr.sensor_frame[k])
            if sf >= 0:
                ttc = float(tr.ttc[sf])
                ttc_txt = f"{ttc:.2f} s" if math.isfinite(ttc) else "none (not on collision course)"
                det = "yes" if bool(tr.detected[sf]) else "no"
            else:
                ttc_txt, det = "-", "-"
            b = float(tr.brake[k])
            brake = f"braking {b:.1f} m/s^2" if b > 0.0 else "not braking"
            acted = "warned" if spec.trigger_event == "warning" else spec.trigger_event
            trig = "" if run.trigger_time is None else f", {acted} at {run.trigger_time:.2f} s"
            who = spec.family.upper()
            out["cms"] = f"{who} in {names[equipped]}: TTC {ttc_txt}, detected {det}, {brake}{trig}"
        if not run.collision:
            out["outcome"] = "Collision avoided"
        elif run.time is not None and float(tr.t[k]) >= run.time - 1e-9:
            r = run.impact
            dv = ", ".join(f"{names[i]} {_fmt_kmh(r.delta_v_abs[i])}" for i in range(2))
            kind = "sliding" if r.sliding else "full"
            out["outcome"] = (
                f"Impact at {run.time:.2f} s: delta-v {dv} ({kind}, {r.energy_loss / 1000.0:.1f} kJ lost)"
            )
        else:
            out["outcome"] = f"Impact ahead at {run.time:.2f} s"
        passed = [e for e in run.events if e.t <= float(tr.t[k]) + 1e-9]
        out["events"] = (
            ", ".join(
                f"{e.kind}{'' if e.vehicle is None else ' ' + str(e.vehicle)} {e.t:.2f} s"
                for e in passed
            )
            or "none yet"
        )
        return out


def _error_text(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0] if len(text) > 400 else text


def outlines(state: AppState) -> Sequence[np.ndarray]:
    """Both vehicles' outlines at the collision configuration (empty without a case)."""
    if state.scenario is None:
        return ()
    return tuple(v.outline() for v in state.scenario.vehicles)
