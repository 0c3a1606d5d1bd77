"""The app's headless state: case, POI and contact plane, parameters, results and every readout.

:class:`AppState` is plain Python with no viser in it. The GUI (:mod:`crashviz.app.gui`) binds its
widgets to one ``AppState`` per browser tab and calls its methods on every user action; the tests
drive the same methods without a browser. Every number shown comes from a core function
(:func:`crashviz.model.impact.impact`, :func:`crashviz.model.impact.impact_batch`,
:func:`crashviz.model.contact.geometric_contact`, the forward simulation).

The collision configuration is a :class:`crashviz.analysis.reconstruct.Reconstruction` (speeds, directions,
masses, yaw inertias, poses, POI, plane, e, mu); every change reruns the impact and the post-crash
phase (:func:`crashviz.analysis.reconstruct.post_crash`): paths to rest, rest poses, secondary impacts and,
where the case records rest poses, the rest-position error.

User actions never raise: bad input or a failing core call becomes :attr:`AppState.message` and
the previous valid state is kept, so a drag to an absurd place cannot stop the server.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from crashviz.analysis import reconstruct
from crashviz.app.speedunit import SPEED_UNITS, speed_text, speed_value
from crashviz.case.schema import CollisionVehicle, default_case_path
from crashviz.case.tools import load_case
from crashviz.core.units import deg, kmh_to_ms, ms_to_kmh, rad, wrap_angle
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import VehicleState, impact, impact_batch
from crashviz.model.vehicle import Vehicle
from crashviz.sim import systems
from crashviz.sim.simulate import simulate

SYSTEMS = systems.names()
"""Replay systems (the registry's, :mod:`crashviz.sim.systems`): the original accident and every
system in vehicle 1 or in vehicle 2."""

SYSTEM_LABELS = {
    name: ("Baseline" if not systems.get(name).active else systems.get(name).label)
    for name in SYSTEMS
}

MapReference = Literal["current", "reconstruction"]

POI_REACH = 1000.0
"""How far [m] the POI may lie from the midpoint of the two CoGs (and a CoG from the POI). A POI
far outside the outlines is allowed (and flagged: it shows what a long lever arm does), but one
beyond a kilometre is a typing slip (``1e9``), not a crash: it is refused with a message."""

LIMITS = {
    "speed": (0.0, float(kmh_to_ms(500.0))),  # [m/s]: 0 .. 500 km/h
    "mass": (0.0, 1.0e5),  # [kg]: > 0 .. 100 t
    "yaw_inertia": (0.0, 1.0e7),  # [kg m^2]: > 0
    "angle": (-3600.0, 3600.0),  # [deg]: any angle, wrapped; ten turns bound a typing slip
    "restitution": (0.0, 1.0),  # plastic .. elastic
    "friction": (0.0, 1.5),  # inter-vehicle friction: 1.5 is beyond any sheet metal on metal
}
"""The range a typed value must lie in (open at 0 for mass and inertia, closed elsewhere); the
*Restitution* and *Friction* sliders span theirs."""

FIT_VARY = ("speed1", "speed2")
"""What *Fit to rest positions* varies by default (both pre-impact speeds, directions kept);
the user may tick any of :data:`FIT_NAMES`."""

FIT_NAMES = {
    "speed1": "Speed 1",
    "speed2": "Speed 2",
    "poi": "POI",
    "plane": "Contact plane",
    "restitution": "Restitution",
    "friction": "Friction",
}
"""The quantities the fit can vary (:data:`crashviz.analysis.reconstruct.VARY_NAMES`) and their names
in the panel."""
assert tuple(FIT_NAMES) == reconstruct.VARY_NAMES


def shown_path(p: str | Path) -> str:
    """A path as the page shows it: relative to the working folder when it lies in it, else as
    it is (so a screenshot or a projected page does not show where the machine keeps things)."""
    path = Path(p)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(path)


@dataclass(frozen=True)
class VehicleInfo:
    """One vehicle as the app uses it: the vehicle (:class:`crashviz.model.vehicle.Vehicle`, the one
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
        return VehicleState.at(self.vehicle, self.state)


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
    """Build a :class:`CollisionSetup` from a loaded :class:`crashviz.case.schema.Case`."""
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
    delta_v_kmh: np.ndarray | None = None
    """The grid's own delta-v [km/h] of ``vehicle`` (deviation + reference); the same array
    object as long as the grid's inputs do not change, so a drawing can redo its contours only
    when the grid changes."""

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
    :attr:`result` (the :class:`crashviz.model.impact.ImpactResult` at the current POI and plane),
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
    speed_unit: str = "km/h"
    map_reference: MapReference = "current"
    map_vehicle: int = 0
    map_half_size: float = 2.5
    map_resolution: int = 100
    map_centre: tuple[float, float] | None = None
    """Centre [m] of the sensitivity map's grid: the reconstruction's POI when a case opens, the
    current POI after :meth:`recentre_map`; the map does not follow every POI move."""
    replay: ReplayView = field(default_factory=ReplayView)
    replay_runs: dict[str, Any] = field(default_factory=dict)
    replay_readouts: dict[str, str] = field(default_factory=dict)
    rec: reconstruct.Reconstruction | None = None
    post: reconstruct.PostCrash | None = None
    recorded: np.ndarray | None = None
    """(2, 3) rest poses ``[x, y, heading]`` [m, m, rad] the run-out is compared with (a row of
    NaN for a vehicle without one): the case's own when it opens, then as entered
    (:meth:`set_recorded_rest`); None when there are none."""
    rest_errors: tuple[np.ndarray, np.ndarray] | None = None
    fit_vary: tuple[str, ...] = FIT_VARY
    fit_result: reconstruct.FitResult | None = None
    fit_text: str = ""
    save_text: str = ""
    saved_path: Path | None = None
    _case_obj: Any = None
    _rec_loaded: reconstruct.Reconstruction | None = None
    _recorded_loaded: np.ndarray | None = None
    _fit_undo: list[Any] = field(default_factory=list)
    _fitted: tuple[str, ...] = ()
    _map_cache: tuple[Any, Any] | None = None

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
        """User action: open a case file; returns whether it loaded.

        A broken file sets :attr:`case_error` (the GUI shows it once, next to the case controls)
        and changes nothing else: the case open before stays loaded, with its path, fields and
        drawing, so what the page shows always belongs to one case. Without a case open before
        (a broken file at start-up) nothing is loaded and the readouts say why.
        """
        try:
            p = Path(default_case_path() if path is None else path)
            case = load_case(p)
            scenario = scenario_from_case(case)
        except Exception as exc:  # noqa: BLE001 - every failure must reach the user, not the server
            self.case_error = _error_text(exc)
            if self.scenario is not None:
                return False
            self.case_path = Path(default_case_path() if path is None else path)
            self._case_obj = None
            self.result = self.reference = self.contact = None
            self.rec = self.post = self._rec_loaded = None
            self.recorded = self.rest_errors = self._recorded_loaded = None
            self.replay_runs = {}
            self.message = ""
            self.readouts = {"status": f"Case not loaded: {self.case_error}"}
            self.explain = {}
            self.replay_readouts = {}
            return False
        self.case_path = p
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
        self.map_centre = (float(poi[0]), float(poi[1]))
        self._map_cache = None
        self.reference = self._safe_impact(poi, cpa, scenario.restitution, scenario.friction)
        self._fit_undo, self._fitted = [], ()
        self.fit_result, self.fit_text, self.save_text, self.saved_path = None, "", "", None
        self.rec = self._rec_loaded = self._make_reconstruction(case)
        if (
            self.rec is not None
            and abs(float(wrap_angle(self.rec.contact_plane_angle - cpa))) < 1e-9
            and tuple(self.rec.poi) == tuple(poi)
        ):
            # the case's own angle, not its wrapped copy one ulp off ("Edited: plane" on open)
            self.contact_plane_angle = float(self.rec.contact_plane_angle)
        self.recorded = None if case is None else reconstruct.recorded_rest(case)
        self._recorded_loaded = self.recorded
        note = self.message
        self._recompute()
        if note and not self.message:
            self.message = note  # e.g. the CoG-midpoint fallback of the POI

    def _make_reconstruction(self, case: Any) -> reconstruct.Reconstruction | None:
        """The case's :class:`crashviz.analysis.reconstruct.Reconstruction` (its own POI and plane; the
        app's fallback POI when the case has none the rule can find); None without a case."""
        if case is None:
            return None
        try:
            return reconstruct.from_case(case)
        except Exception:  # noqa: BLE001 - no POI the rule finds: use the app's choice
            pass
        try:
            return reconstruct.Reconstruction(
                case=case,
                vehicles=(case.vehicles[0], case.vehicles[1]),
                states=(case.collision.vehicles[0], case.collision.vehicles[1]),
                poi=(float(self.poi[0]), float(self.poi[1])),
                contact_plane_angle=float(self.contact_plane_angle),
                restitution=float(self.restitution),
                friction=float(self.friction),
            )
        except Exception as exc:  # noqa: BLE001
            self.message = f"Reconstruction unavailable: {_error_text(exc)}"
            return None

    # ------------------------------------------------------------------ explorer actions
    def set_poi(self, x: float, y: float) -> bool:
        """User action: move the point of impact to ``(x, y)`` [m, ground frame], used exactly;
        refused (message, POI kept) unless finite and within :data:`POI_REACH` of the CoGs'
        midpoint. Returns whether it was taken."""
        if not self._check_finite(("POI x", x), ("POI y", y)) or not self._check_poi(x, y):
            return False
        self.poi = (float(x), float(y))
        self._recompute()
        return True

    def set_contact_plane_deg(self, angle_deg: float) -> bool:
        """User action: set the contact plane (tangent direction) [deg, CCW from +x]."""
        if not self._check_finite(("Contact plane", angle_deg)) or not self._check_range(
            "Contact plane [deg]", angle_deg, *LIMITS["angle"]
        ):
            return False
        self.contact_plane_angle = float(wrap_angle(rad(float(angle_deg))))
        self._recompute()
        return True

    def set_pose(self, x: float, y: float, angle_rad: float) -> bool:
        """User action from the gizmo: POI [m] and contact plane [rad] in one step."""
        if not self._check_finite(("POI x", x), ("POI y", y), ("Contact plane", angle_rad)):
            return False
        if not self._check_poi(x, y):
            return False
        self.poi = (float(x), float(y))
        self.contact_plane_angle = float(wrap_angle(float(angle_rad)))
        self._recompute()
        return True

    def set_speed_unit(self, unit: str) -> bool:
        """User action: show every speed in ``unit`` (one of
        :data:`crashviz.app.speedunit.SPEED_UNITS`); anything else is refused with a message and
        the unit in force stays. Only the text changes, no physics is rerun."""
        if unit not in SPEED_UNITS:
            self.message = f"Speed unit must be one of {', '.join(SPEED_UNITS)} (got {unit!r})"
            return False
        self.speed_unit = unit
        if self.fit_result is not None and self.fit_text.startswith("Fitted"):
            self.fit_text = _fit_text(self.fit_result, unit)
        if self.scenario is not None and self.readouts.get("status") is not None:
            keep = self.message
            self.readouts = self._make_readouts()
            self.readouts.update(self._make_reconstruction_readouts())
            self.message = keep
        if self.replay_runs:
            self.replay_readouts = self._make_replay_readouts()
        self.explain = self._make_explain()
        return True

    def poi_limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((x_min, x_max), (y_min, y_max)) [m]: where the POI may be typed or dragged."""
        sc = self.scenario
        if sc is None:
            return (-POI_REACH, POI_REACH), (-POI_REACH, POI_REACH)
        c = 0.5 * (np.asarray(sc.vehicles[0].position) + np.asarray(sc.vehicles[1].position))
        return (
            (float(c[0]) - POI_REACH, float(c[0]) + POI_REACH),
            (float(c[1]) - POI_REACH, float(c[1]) + POI_REACH),
        )

    def set_restitution(self, e: float) -> bool:
        """User action: restitution coefficient (0 plastic .. 1 elastic); returns whether it
        was taken (refused with a message when not a finite number in :data:`LIMITS`)."""
        if not self._check_finite(("Restitution", e)) or not self._check_range(
            "Restitution", e, *LIMITS["restitution"]
        ):
            return False
        self.restitution = float(e)
        self._recompute()
        return True

    def set_friction(self, mu: float) -> bool:
        """User action: inter-vehicle friction coefficient (0 .. 1.5, :data:`LIMITS`); returns
        whether it was taken."""
        if not self._check_finite(("Friction", mu)) or not self._check_range(
            "Friction", mu, *LIMITS["friction"]
        ):
            return False
        self.friction = float(mu)
        self._recompute()
        return True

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
        """User action: back to the case as loaded: its configuration (speeds, directions,
        masses, yaw inertias, poses), its own POI and contact plane, its e and mu; every edit and
        fit is undone."""
        if self.scenario is None:
            return
        self.recorded = self._recorded_loaded
        if self._rec_loaded is not None:
            self._fit_undo, self._fitted = [], ()
            self.fit_result, self.fit_text = None, ""
            self._set_rec(self._rec_loaded)
            return
        self.poi, self.contact_plane_angle = self._reconstruction_poi_plane()
        self.restitution = self.scenario.restitution
        self.friction = self.scenario.friction
        self._recompute()

    # ------------------------------------------------------------------ reconstruction actions
    def set_speed_kmh(self, i: int, v_kmh: float) -> bool:
        """User action: vehicle ``i``'s (0 or 1) pre-impact speed [km/h], direction kept."""
        return self.set_speed(i, v_kmh, "km/h")

    def set_speed(self, i: int, v: float, unit: str | None = None) -> bool:
        """User action: vehicle ``i``'s pre-impact speed in ``unit`` (default: the unit in force,
        :attr:`speed_unit`), direction kept; refused outside 0 .. 500 km/h."""
        unit = self.speed_unit if unit is None else unit
        name = f"Speed of vehicle {i + 1}"
        if not (self._check_vehicle(i) and self._check_finite((name, v))):
            return False
        if unit not in SPEED_UNITS:
            self.message = f"Speed unit must be one of {', '.join(SPEED_UNITS)} (got {unit!r})"
            return False
        v_ms = float(kmh_to_ms(float(v))) if unit == "km/h" else float(v)
        hi = LIMITS["speed"][1]  # below 0 the reconstruction refuses it, with its own words
        if v_ms > hi:
            self.message = (
                f"{name} must be at most {speed_text(hi, unit, digits=0)} (got {float(v):g} {unit})"
            )
            return False
        return self._edit(lambda r: r.with_speed(i, v_ms))

    def set_direction_deg(self, i: int, d_deg: float) -> bool:
        """User action: vehicle ``i``'s direction of travel [deg, CCW from +x], speed kept."""
        name = f"Direction of vehicle {i + 1}"
        if not (
            self._check_vehicle(i)
            and self._check_finite((name, d_deg))
            and self._check_range(name + " [deg]", d_deg, *LIMITS["angle"])
        ):
            return False
        return self._edit(lambda r: r.with_direction(i, float(rad(float(d_deg)))))

    def set_mass(self, i: int, m: float) -> bool:
        """User action: vehicle ``i``'s mass [kg], 0 < m <= 100 t."""
        name = f"Mass of vehicle {i + 1}"
        if not (self._check_vehicle(i) and self._check_finite((name, m))):
            return False
        if float(m) > LIMITS["mass"][1]:
            self.message = f"{name} must be at most {LIMITS['mass'][1]:g} kg (got {float(m):g})"
            return False
        return self._edit(lambda r: r.with_mass(i, float(m)))

    def set_yaw_inertia(self, i: int, inertia: float) -> bool:
        """User action: vehicle ``i``'s yaw inertia [kg m^2], 0 < J <= 1e7."""
        name = f"Yaw inertia of vehicle {i + 1}"
        if not (self._check_vehicle(i) and self._check_finite((name, inertia))):
            return False
        if float(inertia) > LIMITS["yaw_inertia"][1]:
            self.message = (
                f"{name} must be at most {LIMITS['yaw_inertia'][1]:g} kg m^2 "
                f"(got {float(inertia):g})"
            )
            return False
        return self._edit(lambda r: r.with_yaw_inertia(i, float(inertia)))

    def set_vehicle_pose(self, i: int, x: float, y: float, heading_deg: float) -> bool:
        """User action: vehicle ``i``'s CoG position [m] and heading [deg] at the configuration
        (the velocity keeps its direction of travel; the POI stays where it is); the CoG must lie
        within :data:`POI_REACH` of the POI."""
        k = i + 1
        if not (
            self._check_vehicle(i)
            and self._check_finite(
                (f"x of vehicle {k}", x),
                (f"y of vehicle {k}", y),
                (f"Heading of vehicle {k}", heading_deg),
            )
            and self._check_range(f"Heading of vehicle {k} [deg]", heading_deg, *LIMITS["angle"])
        ):
            return False
        px, py = self.poi
        for name, value, centre in ((f"x of vehicle {k}", x, px), (f"y of vehicle {k}", y, py)):
            lo, hi = centre - POI_REACH, centre + POI_REACH
            if not self._check_range(
                f"{name} [m] (within {POI_REACH:g} m of the POI)", value, lo, hi
            ):
                return False
        return self._edit(
            lambda r: r.with_pose(i, float(x), float(y), float(wrap_angle(rad(heading_deg))))
        )

    def set_recorded_rest(self, i: int, x: float, y: float, heading_deg: float) -> bool:
        """User action: the rest pose recorded at the scene for vehicle ``i`` (0 or 1): CoG
        ``x``, ``y`` [m] and heading [deg], used exactly; the rest error, the fit and a saved
        case use it. Refused (message, pose kept) unless finite, the CoG within
        :data:`POI_REACH` of the POI and the heading within +-3600 deg."""
        k = i + 1
        if not (
            self._check_vehicle(i)
            and self._check_finite(
                (f"Rest x of vehicle {k}", x),
                (f"Rest y of vehicle {k}", y),
                (f"Rest heading of vehicle {k}", heading_deg),
            )
            and self._check_range(
                f"Rest heading of vehicle {k} [deg]", heading_deg, *LIMITS["angle"]
            )  # fmt: skip
        ):
            return False
        px, py = self.poi
        for name, value, centre in ((f"Rest x of vehicle {k}", x, px),
                                    (f"Rest y of vehicle {k}", y, py)):  # fmt: skip
            if not self._check_range(
                f"{name} [m] (within {POI_REACH:g} m of the POI)",
                value,
                centre - POI_REACH,
                centre + POI_REACH,
            ):
                return False
        rec = np.full((2, 3), np.nan) if self.recorded is None else self.recorded.copy()
        rec[i] = (float(x), float(y), float(rad(float(heading_deg))))
        self._set_recorded(rec)
        return True

    def clear_recorded_rest(self, i: int) -> bool:
        """User action: vehicle ``i`` has no recorded rest pose (the rest error and the fit
        leave it out)."""
        if not self._check_vehicle(i):
            return False
        if self.recorded is None or not np.isfinite(self.recorded[i]).any():
            self.message = f"Vehicle {i + 1} has no recorded rest pose to clear"
            return False
        rec = self.recorded.copy()
        rec[i] = np.nan
        self._set_recorded(None if np.isnan(rec).all() else rec)
        return True

    def _set_recorded(self, recorded: np.ndarray | None) -> None:
        self.recorded = recorded
        if self.fit_text.startswith("Not fitted"):
            self.fit_text = ""  # its cause (no recorded rest) has changed
        self._recompute()

    def set_fit_vary(self, names: Iterable[str]) -> bool:
        """User action: what *Fit to rest positions* varies, any of :data:`FIT_NAMES` (an empty
        choice is taken; the fit then says to tick one)."""
        chosen = tuple(n for n in FIT_NAMES if n in set(names))
        unknown = sorted(set(names) - set(FIT_NAMES))
        if unknown:
            self.message = f"Fit: unknown quantity {unknown[0]!r} (known: {', '.join(FIT_NAMES)})"
            return False
        self.fit_vary = chosen
        return True

    def edits(self) -> list[str]:
        """What differs from the case as it was opened: the reconstruction's edited and fitted
        quantities and entered rest poses (empty: nothing to lose by reopening)."""
        out = sorted(self.rec.edited) if self.rec is not None else []
        a, b = self.recorded, self._recorded_loaded
        if (a is None) != (b is None) or (
            a is not None and b is not None and not np.array_equal(a, b, equal_nan=True)
        ):
            out.append("recorded rest")
        return out

    def fit_rest(self) -> None:
        """User action: fit the quantities of :attr:`fit_vary` so the run-out ends at the
        recorded rest poses (:func:`crashviz.analysis.reconstruct.fit`); :meth:`undo_fit` goes back."""
        if self.rec is None:
            self.message = "Fit: no reconstruction (open a case file first)"
            return
        if self.recorded is None:
            self.message = (
                "Fit: the case records no rest positions and none were typed (Rest x, y, heading "
                "under Collision configuration, or [[collision.vehicles]] rest = {position, "
                "heading} in the case), so there is nothing to fit to"
            )
            self.fit_text = "Not fitted: the case records no rest positions"
            return
        if not self.fit_vary:
            self.message = "Fit: tick at least one quantity to vary"
            self.fit_text = "Not fitted: nothing ticked to vary"
            return
        before = self.rec
        try:
            result = reconstruct.fit(before, self.recorded, vary=self.fit_vary)
        except Exception as exc:  # noqa: BLE001
            self.message = f"Fit failed: {_error_text(exc)}"
            return
        self._fit_undo.append((before, self._fitted, self.fit_result, self.fit_text))
        self.fit_result = result
        self._fitted = tuple(result.fitted)
        self.fit_text = _fit_text(result, self.speed_unit)
        self._set_rec(result.reconstruction)

    def undo_fit(self) -> None:
        """User action: back to the reconstruction before the last fit."""
        if not self._fit_undo:
            self.message = "Undo fit: no fit to undo"
            return
        undone = self.fit_text
        before, self._fitted, self.fit_result, _ = self._fit_undo.pop()
        self.fit_text = f"Fit undone ({undone})" if undone else "Fit undone"
        self._set_rec(before)

    def save_case(self, path: str | Path | None = None) -> Path | None:
        """User action: write the current reconstruction as a case file
        (:func:`crashviz.analysis.reconstruct.save_case`; it refuses to overwrite). ``path`` None or
        empty: a new file next to the case that was opened. Returns the path written, or None."""
        if self.rec is None:
            self.message = "Save: no reconstruction (open a case file first)"
            return None
        try:
            text = "" if path is None else str(path).strip()
            target = Path(text).expanduser() if text else self.default_save_path()
            rest = np.full((2, 3), np.nan) if self.recorded is None else self.recorded
            written, notes = reconstruct.save_case(self.rec, target, fitted=self._fitted, rest=rest)
        except Exception as exc:  # noqa: BLE001
            self.message = f"Save failed: {_error_text(exc)}"
            self.save_text = self.readouts["save"] = self.message
            return None
        self.saved_path = Path(written)
        note = "; ".join(str(n) for n in notes)
        where = text if text else shown_path(written)
        self.save_text = f"Saved {where}" + (f" ({note})" if note else "")
        self.readouts["save"] = self.save_text
        self.message = ""
        return self.saved_path

    def default_save_path(self) -> Path:
        """A case file name next to the opened case that does not exist yet
        (``NAME_reconstruction.toml``, then ``NAME_reconstruction_2.toml`` ...)."""
        base = self.case_path if self.case_path is not None else Path.cwd() / "case.toml"
        suffix = base.suffix if base.suffix in (".toml", ".json") else ".toml"
        stem = base.stem
        for k in range(1, 10_000):
            name = f"{stem}_reconstruction{'' if k == 1 else f'_{k}'}{suffix}"
            candidate = base.parent / name
            if not candidate.exists():
                return candidate
        raise FileExistsError(f"{base.parent}: no free file name for {stem}_reconstruction")

    def set_map_reference(self, reference: str) -> None:
        """User action: colour the sensitivity map relative to the current result or the
        reconstruction's."""
        if reference not in ("current", "reconstruction"):
            self.message = (
                f"Map reference must be 'current' or 'reconstruction' (got {reference!r})"
            )
            return
        self.map_reference = reference  # type: ignore[assignment]

    def recentre_map(self) -> None:
        """User action: centre the sensitivity map's grid on the current POI."""
        if self.scenario is None:
            return
        self.map_centre = (float(self.poi[0]), float(self.poi[1]))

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
        self,
        *,
        n: int | None = None,
        half_size: float | None = None,
        centre: tuple[float, float] | None = None,
    ) -> SensitivityMap | None:
        """delta-v deviation on an ``n`` x ``n`` grid of POIs centred on ``centre`` [m] (default:
        the current POI; the GUI passes :attr:`map_centre`, so its map stays anchored).

        Same contact plane, restitution and friction; one :func:`crashviz.model.impact.impact_batch`
        call, reused while the grid's inputs (centre, plane, e, mu, configuration, vehicle) stay
        the same: a POI move then only shifts the reference. Returns ``None`` when no case is
        loaded or the reference has no value.
        """
        sc = self.scenario
        if sc is None:
            return None
        n = self.map_resolution if n is None else int(n)
        h = self.map_half_size if half_size is None else float(half_size)
        ref = self.result if self.map_reference == "current" else self.reference
        if ref is None:
            return None
        centre = self.poi if centre is None else (float(centre[0]), float(centre[1]))
        k = self.map_vehicle
        key = (
            centre,
            n,
            h,
            self.contact_plane_angle,
            self.restitution,
            self.friction,
            k,
            tuple((v.vehicle, v.state) for v in sc.vehicles),
        )
        if self._map_cache is not None and self._map_cache[0] == key:
            xs, ys, dv_kmh, separating = self._map_cache[1]
        else:
            try:
                xs = centre[0] + np.linspace(-h, h, n)
                ys = centre[1] + np.linspace(-h, h, n)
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
            dv_kmh = ms_to_kmh(batch.delta_v_abs[:, k]).reshape(n, n)
            separating = batch.separating.reshape(n, n)
            self._map_cache = (key, (xs, ys, dv_kmh, separating))
        ref_kmh = float(ms_to_kmh(float(ref.delta_v_abs[k])))
        dev = dv_kmh - ref_kmh
        finite = np.abs(dev[np.isfinite(dev) & ~separating])
        # The colour scale spans the 95th percentile of |deviation| over contacting POIs: a few
        # extreme lever arms at the grid's corners would otherwise wash out the structure.
        limit = float(np.percentile(finite, 95.0)) if finite.size else 0.0
        return SensitivityMap(
            xs=xs,
            ys=ys,
            deviation_kmh=dev,
            separating=separating,
            vehicle=k,
            reference=self.map_reference,
            reference_kmh=ref_kmh,
            limit_kmh=limit,
            delta_v_kmh=dv_kmh,
        )

    # ------------------------------------------------------------------ internals
    def _check_vehicle(self, i: Any) -> bool:
        if self.scenario is None:
            self.message = "No case loaded"
            return False
        if self.rec is None:
            self.message = "Editing the configuration needs a case loaded from a case file"
            return False
        if i not in (0, 1):
            self.message = f"Vehicle must be 0 or 1 (got {i!r})"
            return False
        return True

    def _edit(
        self, change: Callable[[reconstruct.Reconstruction], reconstruct.Reconstruction]
    ) -> bool:
        """Apply one edit of the reconstruction; a refused value becomes the message and the
        reconstruction in force stays. Returns whether it was taken."""
        if self.rec is None:  # checked by _check_vehicle; kept for the type checker
            return False
        try:
            rec = change(self.rec)
        except Exception as exc:  # noqa: BLE001
            self.message = _error_text(exc)
            return False
        self._set_rec(rec)
        return True

    def _set_rec(self, rec: reconstruct.Reconstruction) -> None:
        """Make ``rec`` the reconstruction in force: vehicles, POI, plane, e and mu follow it."""
        sc = self.scenario
        assert sc is not None
        moved = any(
            tuple(a.position) != tuple(b.position) or a.heading != b.heading
            for a, b in zip(rec.states, (v.state for v in sc.vehicles), strict=True)
        )
        vehicles = tuple(
            VehicleInfo(v, st, info.name)
            for v, st, info in zip(rec.vehicles, rec.states, sc.vehicles, strict=True)
        )
        self.scenario = replace(sc, vehicles=(vehicles[0], vehicles[1]))
        self.rec = rec
        self.poi = (float(rec.poi[0]), float(rec.poi[1]))
        self.contact_plane_angle = float(rec.contact_plane_angle)
        self.restitution = float(rec.restitution)
        self.friction = float(rec.friction)
        if moved:
            self.contact = self._geometric_contact()
            if not rec.edited & {"poi", "plane"}:
                # the POI and plane the post-crash phase (and the simulation) apply at these
                # poses: the case's recorded ones at its configuration, else the rule's
                try:
                    choice = reconstruct.applied_contact(rec)
                except Exception:  # noqa: BLE001 - keep the reconstruction's own contact
                    choice = None
                if choice is not None and choice.poi is not None:
                    assert choice.contact_plane_angle is not None
                    rec = replace(rec, poi=choice.poi,
                                  contact_plane_angle=float(choice.contact_plane_angle))  # fmt: skip
                    self.rec = rec
                    self.poi = (float(rec.poi[0]), float(rec.poi[1]))
                    self.contact_plane_angle = float(rec.contact_plane_angle)
        self._recompute()

    def _sync_rec(self) -> None:
        """Carry the explorer's POI, plane, e and mu into the reconstruction (edits marked only
        where a value changed)."""
        rec = self.rec
        if rec is None:
            return
        try:
            if tuple(rec.poi) != tuple(self.poi) or rec.contact_plane_angle != (
                self.contact_plane_angle
            ):
                rec = rec.with_contact(self.poi, self.contact_plane_angle)
            if rec.restitution != self.restitution:
                rec = rec.with_restitution(self.restitution)
            if rec.friction != self.friction:
                rec = rec.with_friction(self.friction)
        except Exception as exc:  # noqa: BLE001
            self.message = _error_text(exc)
            return
        self.rec = rec

    def _post_crash(self) -> None:
        self.post = self.rest_errors = None
        if self.rec is None:
            return
        try:
            self.post = reconstruct.post_crash(self.rec, record=True)
        except Exception as exc:  # noqa: BLE001
            self.message = f"Post-crash phase failed: {_error_text(exc)}"
            return
        if self.recorded is not None:
            self.rest_errors = reconstruct.rest_error(self.post.rest, self.recorded)

    def path(self, i: int, max_points: int = 400) -> np.ndarray:
        """Vehicle ``i``'s CoG path [m] from the configuration to rest, (N, 2), at most
        ``max_points`` points (every k-th recorded step, always the first and last)."""
        post = self.post
        if post is None or post.runout.pose is None:
            return np.zeros((0, 2))
        xy = np.asarray(post.runout.pose[:, i, :2], dtype=float)
        if len(xy) > max_points:
            idx = np.unique(np.r_[np.linspace(0, len(xy) - 1, max_points).astype(int), len(xy) - 1])
            xy = xy[idx]
        return xy

    def rest_outline(self, i: int) -> np.ndarray | None:
        """Vehicle ``i``'s outline (4, 2) at its simulated rest pose (None without a run-out)."""
        if self.post is None or self.scenario is None:
            return None
        x, y, h = (float(a) for a in self.post.rest[i])
        return self.scenario.vehicles[i].vehicle.outline(x, y, h)

    def recorded_outline(self, i: int) -> np.ndarray | None:
        """Vehicle ``i``'s outline (4, 2) at the rest pose the case records (None if none)."""
        rec = self.recorded
        if rec is None or self.scenario is None or not np.all(np.isfinite(rec[i])):
            return None
        return self.scenario.vehicles[i].vehicle.outline(
            float(rec[i, 0]), float(rec[i, 1]), float(rec[i, 2])
        )

    def secondary_impacts(self) -> list[tuple[float, tuple[float, float], str]]:
        """``(t [s], POI [m], kind)`` of every secondary impact of the post-crash phase."""
        if self.post is None:
            return []
        return [
            (float(im.t), (float(im.poi[0]), float(im.poi[1])), str(im.kind))
            for im in self.post.runout.impacts
        ]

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

    def _check_range(self, name: str, value: float, lo: float, hi: float) -> bool:
        if not lo <= float(value) <= hi:
            self.message = f"{name} must be between {lo:g} and {hi:g} (got {float(value):g})"
            return False
        return True

    def _check_poi(self, x: float, y: float) -> bool:
        (x0, x1), (y0, y1) = self.poi_limits()
        where = f"(within {POI_REACH:g} m of the vehicles)"
        return self._check_range(f"POI x [m] {where}", x, x0, x1) and self._check_range(
            f"POI y [m] {where}", y, y0, y1
        )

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
        self._sync_rec()
        self.result = self._safe_impact(
            self.poi, self.contact_plane_angle, self.restitution, self.friction
        )
        self._post_crash()
        self.readouts = self._make_readouts()
        self.readouts.update(self._make_reconstruction_readouts())
        self.explain = self._make_explain()

    def _make_reconstruction_readouts(self) -> dict[str, str]:
        """The case facts, the configuration in force, the post-crash phase and the rest
        error, keyed ``title``, ``name_1``, ``mass_1``, ``speed_1``, ``direction_1``,
        ``yaw_inertia_1``, ``pose_1``, ``rest_1``, ``recorded_1``, ``rest_error_1`` (and ``_2``),
        ``secondary``, ``edited``, ``fit``, ``save``."""
        sc = self.scenario
        assert sc is not None
        out: dict[str, str] = {"title": sc.title}
        rec, rec0 = self.rec, self._rec_loaded
        for i in range(2):
            k = i + 1
            v = sc.vehicles[i]
            out[f"name_{k}"] = v.name
            out[f"mass_{k}"] = f"{v.mass:.0f} kg"
            out[f"yaw_inertia_{k}"] = f"{v.yaw_inertia:.0f} kg m^2"
            speed = math.hypot(*v.velocity)
            direction = (
                float(deg(v.heading))
                if speed == 0.0
                else _heading_deg(v.velocity[0], v.velocity[1])
            )
            out[f"speed_{k}"] = self._speed(speed)
            out[f"direction_{k}"] = f"{direction:.1f} deg"
            out[f"pose_{k}"] = (
                f"({v.position[0]:.2f}, {v.position[1]:.2f}) m, heading {deg(v.heading):.1f} deg"
            )
            if rec0 is not None:
                v0 = rec0.vehicles[i]
                case_facts = (
                    f"{v0.mass:.0f} kg, {self._speed(rec0.speed(i))} at "
                    f"{float(deg(rec0.direction(i))):.1f} deg"
                )
                out[f"case_{k}"] = case_facts
        out["edited"] = ", ".join(sorted(rec.edited)) if rec is not None and rec.edited else ""
        out["contact_note"] = synthetic_poi_note(self._case_obj)
        post = self.post
        if rec is None:
            out["postcrash"] = "No post-crash phase (needs a case loaded from a case file)"
        elif post is None:
            out["postcrash"] = "No post-crash phase: " + (self.message or "run-out unavailable")
        else:
            ro = post.runout
            out["postcrash"] = f"Run-out from {ro.t0:.2f} s to {ro.t_end:.2f} s"
            for i in range(2):
                k = i + 1
                x, y, h = (float(a) for a in ro.rest[i])
                where = f"({x:.2f}, {y:.2f}) m, heading {float(deg(wrap_angle(h))):.1f} deg"
                if ro.at_rest[i]:
                    out[f"rest_{k}"] = f"at rest at {where} after {ro.rest_time[i] - ro.t0:.2f} s"
                else:
                    out[f"rest_{k}"] = f"still moving at the end of the run-out, at {where}"
            hits = self.secondary_impacts()
            out["secondary"] = (
                "; ".join(
                    f"{kind} at {t - ro.t0:.2f} s, POI ({p[0]:.2f}, {p[1]:.2f}) m"
                    for t, p, kind in hits
                )
                if hits
                else "none"
            )
        recorded = self.recorded
        for i in range(2):
            k = i + 1
            if recorded is None or not np.all(np.isfinite(recorded[i])):
                out[f"recorded_{k}"] = "-"
                out[f"rest_error_{k}"] = "no recorded rest"
                continue
            x, y, h = (float(a) for a in recorded[i])
            out[f"recorded_{k}"] = (
                f"({x:.2f}, {y:.2f}) m, heading {float(deg(wrap_angle(h))):.1f} deg"
            )
            if self.rest_errors is None:
                out[f"rest_error_{k}"] = "-"
            else:
                dist, dh = self.rest_errors
                out[f"rest_error_{k}"] = f"{float(dist[i]):.2f} m, {float(dh[i]):.1f} deg"
        out["fit"] = self.fit_text
        out["save"] = self.save_text
        return out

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
            out[f"delta_v_{k}"] = self._speed(r.delta_v_abs[i])
            lon, lat = self.delta_v_vehicle_axes(i)
            out[f"delta_v_axes_{k}"] = (
                f"{self._speed(lon, signed=True)} / {self._speed(lat, signed=True)}"
            )
            vx, vy = r.velocity_post[i]
            out[f"post_{k}"] = (
                f"{self._speed(math.hypot(vx, vy))} at {_heading_deg(vx, vy):.0f} deg, "
                f"yaw rate {deg(r.yaw_rate_post[i]):.1f} deg/s"
            )
            pd = r.pdof_deg[i]
            out[f"pdof_{k}"] = (
                "-" if not math.isfinite(pd) else f"{pd:.0f} deg ({r.clock[i]} o'clock)"
            )
        out["energy"] = f"{_r1(r.energy_loss / 1000.0):.1f} kJ"
        px, py = (float(a) for a in r.impulse)
        t_imp, n_imp = (float(a) for a in r.impulse_tn)
        out["impulse"] = (
            f"{math.hypot(px, py):.0f} N s on vehicle 1 (T = {t_imp:.0f} N s along the plane, "
            f"N = {n_imp:.0f} N s normal; vehicle 2 receives -P)"
        )
        ref = self.reference
        if ref is None:
            out["deviation_1"] = out["deviation_2"] = "-"
        else:
            for i in range(2):
                out[f"deviation_{i + 1}"] = self._speed(
                    r.delta_v_abs[i] - ref.delta_v_abs[i], signed=True
                )
        return out

    def _speed(self, v_ms: float, *, signed: bool = False) -> str:
        """A speed [m/s] as text in the unit in force (every explorer speed readout)."""
        return speed_text(float(v_ms), self.speed_unit, signed=signed)

    def _explain_speed(self, v_ms: float) -> str:
        """A speed of the Explain panel in the unit in force, 3 decimals; in km/h also in m/s,
        the unit the equations' impulses [N s] and c1-c3 [1/kg] give."""
        v = float(v_ms)
        if self.speed_unit == "m/s":
            return f"{v:.3f} m/s"
        return f"{speed_value(v, self.speed_unit):.3f} {self.speed_unit} ({v:.3f} m/s)"

    def delta_v_vehicle_axes(self, i: int) -> tuple[float, float]:
        """Vehicle ``i``'s delta-v [m/s] in its own axes at the configuration (ISO 8855):
        (longitudinal, lateral) = ((v' - v) . x_i, (v' - v) . y_i) with x_i the heading and y_i
        to the left; a frontal impact gives a negative longitudinal delta-v, a hit from the
        right (pushing the car to its left) a positive lateral one. (0, 0) without a result."""
        r, sc = self.result, self.scenario
        if r is None or sc is None:
            return 0.0, 0.0
        v = sc.vehicles[i]
        dv = np.asarray(r.velocity_post[i], dtype=float) - np.asarray(v.velocity, dtype=float)
        c, s_ = math.cos(v.heading), math.sin(v.heading)
        return float(dv[0] * c + dv[1] * s_), float(-dv[0] * s_ + dv[1] * c)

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
            "vT": f"vT = {self._explain_speed(vT)} (eqs 5-8: relative tangential velocity at "
            "the POI)",
            "vN": f"vN = {self._explain_speed(vN)} (eqs 5-8: relative normal velocity; < 0 "
            "approaching)",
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
        out["post"] = (
            f"v'T = {self._explain_speed(vtp)}, v'N = {self._explain_speed(vnp)} (eqs 15-16 "
            "with T, N)"
        )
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

    def sync_replay_readouts(self) -> None:
        """Recompute the replay readouts if :attr:`speed_unit` changed since they were made
        (the unit switch need not know about the replay)."""
        if self.replay_readouts and self.replay_readouts.get("unit") != self.speed_unit:
            self.replay_readouts = self._make_replay_readouts()

    def _make_replay_readouts(self) -> dict[str, str]:
        """The replay's text at the cursor: time, speeds, the system's sensor and brake state,
        the outcome (and, from the impact on, its delta-v with the note why it differs from the
        explorer's), the event log so far. Every speed is in :attr:`speed_unit`."""
        if not self.replay_runs or self.scenario is None:
            return {}
        view = self.replay
        run = self.replay_runs[view.system]
        tr = run.trajectory
        k = self.replay_frame()
        unit = self.speed_unit
        names = [v.name for v in self.scenario.vehicles]
        out: dict[str, str] = {"unit": unit}
        out["system"] = SYSTEM_LABELS[view.system] + (
            f" (ghost: {SYSTEM_LABELS[view.ghost]})" if view.ghost else ""
        )
        out["time"] = f"t = {float(tr.t[k]):.2f} s"
        out["speeds"] = ", ".join(
            f"{names[i]} {speed_text(float(tr.speed[k, i]), unit)}" for i in range(2)
        )
        spec = systems.get(view.system)
        equipped = spec.vehicle
        if equipped is None:
            out["sensor"] = out["brake"] = ""
            out["cms"] = "No CMS (baseline)"
        else:
            out["sensor"] = _sensor_text(tr, k)
            out["brake"] = _brake_text(run, k, equipped)
            acted = "warned" if spec.trigger_event == "warning" else spec.trigger_event
            trig = "" if run.trigger_time is None else f", {acted} at {run.trigger_time:.2f} s"
            who = spec.family.upper()
            out["cms"] = f"{who} in {names[equipped]}: {out['sensor']}; {out['brake']}{trig}"
        out["dv_note"] = ""
        if not run.collision:
            out["outcome"] = "Collision avoided"
        elif run.time is not None and float(tr.t[k]) >= run.time - 1e-9:
            r = run.impact
            dv = ", ".join(f"{names[i]} {speed_text(r.delta_v_abs[i], unit)}" for i in range(2))
            kind = "sliding" if r.sliding else "full"
            out["outcome"] = (
                f"Impact at {run.time:.2f} s: delta-v {dv} ({kind}, {r.energy_loss / 1000.0:.1f} kJ lost)"
            )
            out["dv_note"] = self._delta_v_note(run)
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

    def _delta_v_note(self, run: Any) -> str:
        """Where the replay's delta-v comes from and how it compares with the explorer's: the
        simulation takes the POI and plane of :func:`crashviz.sim.simulate.choose_contact` at its
        own first-contact configuration (first contact + the penetration time): the case's
        recorded ones where that is the case's configuration (then it is the explorer's
        impact), the geometric rule elsewhere; the explorer evaluates the case's reconstructed
        configuration; both numbers, in the unit."""
        ref = self.reference
        if self.scenario is None or ref is None or run.contact is None:
            return ""
        unit = self.speed_unit
        names = [v.name for v in self.scenario.vehicles]
        poi = run.contact.poi
        cpa = run.contact.contact_plane_angle
        where = (
            ""
            if poi is None or cpa is None
            else (f" (POI ({poi[0]:.2f}, {poi[1]:.2f}) m, plane {float(deg(cpa)):.1f} deg)")
        )
        rp, rc = self._reconstruction_poi_plane()
        sim = ", ".join(
            f"{names[i]} {speed_text(run.impact.delta_v_abs[i], unit)}" for i in range(2)
        )
        exp = ", ".join(f"{names[i]} {speed_text(ref.delta_v_abs[i], unit)}" for i in range(2))
        source = getattr(run, "contact_source", None)
        if source == "case":
            why = (
                f"from the case's recorded POI and plane{where}: the simulation's collision "
                "poses are the case's configuration, so it is the explorer's impact"
            )
        elif source == "case (carried)":
            why = (
                f"from the case's recorded POI and plane carried with the vehicles to the "
                f"simulation's own first-contact configuration (first contact + penetration "
                f"time){where}"
            )
        else:
            why = (
                f"from the geometric rule at the simulation's own first-contact configuration "
                f"(first contact + penetration time){where}"
            )
        return (
            f"Delta-v of the simulation: {sim}, {why}. "
            f"Explorer (case configuration, POI ({rp[0]:.2f}, {rp[1]:.2f}) m, plane "
            f"{float(deg(rc)):.1f} deg): {exp}."
        )

    def replay_table(self) -> list[dict[str, str]]:
        """The baseline-vs-system table of the case: one row per replay system with the outcome
        (collision or avoided), the impact speeds and the delta-v per vehicle (in
        :attr:`speed_unit`; "-" when avoided). Empty before the replay runs exist."""
        rows = []
        unit = self.speed_unit
        for system in SYSTEMS:
            run = self.replay_runs.get(system)
            if run is None:
                continue
            hit = run.collision and run.impact is not None and run.impact_speeds is not None
            row = {
                "system": system,
                "label": SYSTEM_LABELS[system],
                "outcome": f"collision at {run.time:.2f} s" if run.collision else "avoided",
            }
            for i in range(2):
                row[f"speed_{i + 1}"] = speed_text(run.impact_speeds[i], unit) if hit else "-"
                row[f"delta_v_{i + 1}"] = (
                    speed_text(run.impact.delta_v_abs[i], unit) if hit else "-"
                )
            rows.append(row)
        return rows


def _sensor_text(tr: Any, k: int) -> str:
    """What the equipped vehicle's sensor reports at frame ``k``. The TTC the CMS acts on is
    the swept TTC of the true outlines (ground truth), and only for a detected object: before
    detection (or after the object is lost) the system sees no TTC, so the page says so and
    names the ground-truth TTC as such."""
    sf = int(tr.sensor_frame[k])
    if sf < 0:
        return "no sensor scan (from first contact on)"
    ttc = float(tr.ttc[k])
    if bool(tr.detected[sf]):
        if not math.isfinite(ttc):
            return "detected yes, not on collision course (ground truth, from the true states)"
        return f"detected yes, TTC {ttc:.2f} s (ground truth, from the true states)"
    gt = f"ground-truth TTC {ttc:.2f} s" if math.isfinite(ttc) else "not on collision course"
    return f"detected no: the system sees no TTC ({gt})"


def _brake_text(run: Any, k: int, equipped: int) -> str:
    """The system's brake at frame ``k``. The impact frame (the collision configuration) shows
    the brake as simulated up to the impact: the command at first contact (the trajectory's
    brake is NaN from the configuration on, as the system no longer acts after the impact);
    run-out frames name the wheel setting the equipped vehicle runs out with."""
    tr = run.trajectory
    phase = int(tr.phase[k])
    if phase == 0:
        b = float(tr.brake[k])
        return f"braking {b:.1f} m/s^2" if b > 0.0 else "not braking"
    pre = np.flatnonzero(np.asarray(tr.phase) == 0)
    b = float(tr.brake[int(pre[-1])]) if len(pre) else 0.0
    at = f"braking {b:.1f} m/s^2 at the impact" if b > 0.0 else "not braking at the impact"
    if phase == 1 or run.wheels is None:
        return at
    return f"{at}; run-out: {run.wheels[equipped].describe()}"


def _fit_text(result: reconstruct.FitResult, unit: str = "km/h") -> str:
    """One line about a fit: what was fitted to which value, the rest error per vehicle left,
    whether the solver converged and how many post-crash runs it took."""
    parts = []
    for name, value in result.fitted.items():
        if name in ("speed1", "speed2"):
            parts.append(f"speed {name[-1]} = {speed_text(float(value), unit)}")
        elif name == "plane":
            parts.append(f"plane = {float(deg(float(value))):.1f} deg")
        elif name == "poi":
            parts.append(f"POI = ({float(value[0]):.2f}, {float(value[1]):.2f}) m")
        else:
            parts.append(f"{name} = {float(value):.3g}")
    errs = ", ".join(
        f"{k}: {m:.2f} m, {d:.1f} deg"
        for k, (m, d) in enumerate(zip(result.rest_error_m, result.rest_error_deg, strict=True), 1)
        if math.isfinite(m)
    )
    conv = result.verdict()
    weak = [n for n, ok in result.identifiable.items() if not ok]
    if weak:
        conv += f"; not identifiable: {', '.join(weak)}"
    return (
        f"Fitted {', '.join(parts)}; rest error {errs or '-'} "
        f"({conv}, {result.starts} starts, {result.evaluations} evaluations)"
    )


SYNTHETIC_POI_NOTE = (
    "Manual POI: a synthetic perturbation of the geometric rule's, not a reconstructionist's "
    "placement (see cases/README.md)."
)
"""What the facts say for a case whose manual POI its provenance marks as synthetic."""


def synthetic_poi_note(case: Any) -> str:
    """:data:`SYNTHETIC_POI_NOTE` for a case whose contact rule is ``manual`` and whose
    provenance ``contact`` text starts with "SYNTHETIC" (the case library's manual POIs), else
    ""."""
    try:
        rule = case.collision.contact.rule
        text = str(case.provenance.get("contact", ""))
    except AttributeError:
        return ""
    return SYNTHETIC_POI_NOTE if rule == "manual" and text.startswith("SYNTHETIC") else ""


def _error_text(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0] if len(text) > 400 else text


def outlines(state: AppState) -> Sequence[np.ndarray]:
    """Both vehicles' outlines at the collision configuration (empty without a case)."""
    if state.scenario is None:
        return ()
    return tuple(v.outline() for v in state.scenario.vehicles)
