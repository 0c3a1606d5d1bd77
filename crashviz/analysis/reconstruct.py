"""Reconstruction: a case's collision configuration as an engineer edits it, the impact plus the
post-crash phase that follows from it, and the rest-position error against the scene.

A :class:`Reconstruction` is the collision configuration of a case (both vehicles' physical
parameters and their states at the configuration), the POI and contact plane, restitution and
friction. Every edit returns a new one (``with_speed``, ``with_pose`` ...) and remembers its name
in :attr:`Reconstruction.edited`. :func:`post_crash` runs the impact model at the configuration
and then the four-tyre run-out with secondary impacts (:mod:`crashviz.sim.runout`) from it, on the
case's own configuration (not the one the forward simulation finds from the pre-crash motion).
:func:`rest_error` compares the rest poses with the ones recorded in the case
(``[[collision.vehicles]] rest = {position, heading}``).

Names of the quantities a fit may vary (:data:`VARY_NAMES`): ``speed1``, ``speed2`` (the
magnitudes of the pre-impact CoG velocities [m/s], directions kept), ``poi`` (x and y [m]),
``plane`` (contact-plane angle [rad]), ``restitution``, ``friction``.

:func:`fit` varies some of them until the rest poses of :func:`post_crash` match the recorded
ones (least squares, residuals in metres; docs/simulation.md, "Fit to rest positions").
:func:`case_data` / :func:`save_case` write an edited or fitted reconstruction as a new, valid
case file: the pre-crash motion of every vehicle whose speed, direction or pose changed is
replaced by a straight constant-speed approach that reaches the edited configuration, and the
configuration is recomputed from it (:func:`crashviz.case.tools.collision_from_motion`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from crashviz.case.schema import (
    MIN_PRECRASH,
    Case,
    CollisionVehicle,
    Contact,
    Precrash,
    RestPose,
    RunOutSetting,
)
from crashviz.case.schema import save_case as write_case
from crashviz.case.tools import (
    HEADING_TOL_DEG,
    POSITION_TOL,
    collision_from_motion,
    resolve_contact,
    validate_case,
    validate_file,
)
from crashviz.core.params import SimParams
from crashviz.core.units import wrap_angle
from crashviz.model.impact import ImpactResult, VehicleState
from crashviz.model.vehicle import Vehicle
from crashviz.sim.motion import ArcSegment, LineSegment, PathSpec, Segment, SpeedSpec
from crashviz.sim.runout import RunOut, WheelSetting
from crashviz.sim.scenario import scenario
from crashviz.sim.simulate import params_from_mapping
from crashviz.sim.stages import (
    ContactChoice,
    choose_contact,
    driver_deceleration,
    impact_at,
    run_out_after,
    wheel_settings,
)

__all__ = [
    "VARY_NAMES",
    "FitResult",
    "applied_contact",
    "PostCrash",
    "Reconstruction",
    "case_data",
    "fit",
    "from_case",
    "post_crash",
    "recorded_rest",
    "rest_error",
    "save_case",
]

VARY_NAMES = ("speed1", "speed2", "poi", "plane", "restitution", "friction")
"""The quantities a fit can vary (module docstring)."""


@dataclass(frozen=True)
class Reconstruction:
    """A collision configuration with its impact parameters (SI units, radians).

    ``vehicles`` and ``states`` are per vehicle (the configuration: position and heading after
    the penetration time, velocity and yaw rate of first contact); ``edited`` names what differs
    from the case as loaded (``speed1``, ``direction2``, ``mass1``, ``yaw_inertia2``, ``pose1``,
    ``poi``, ``plane``, ``restitution``, ``friction``)."""

    case: Case
    vehicles: tuple[Vehicle, Vehicle]
    states: tuple[CollisionVehicle, CollisionVehicle]
    poi: tuple[float, float]
    contact_plane_angle: float
    restitution: float
    friction: float
    edited: frozenset[str] = field(default_factory=frozenset)

    # ---------------------------------------------------------------- reading
    def speed(self, i: int) -> float:
        """Pre-impact CoG speed of vehicle i (0 or 1) [m/s]."""
        vx, vy = self.states[i].velocity
        return math.hypot(vx, vy)

    def direction(self, i: int) -> float:
        """Direction of travel of vehicle i [rad, CCW from +x] (its heading when at rest)."""
        vx, vy = self.states[i].velocity
        if vx == 0.0 and vy == 0.0:
            return float(self.states[i].heading)
        return math.atan2(vy, vx)

    def vehicle_states(self) -> tuple[VehicleState, VehicleState]:
        return (
            VehicleState.at(self.vehicles[0], self.states[0]),
            VehicleState.at(self.vehicles[1], self.states[1]),
        )

    def outlines(self) -> tuple[np.ndarray, np.ndarray]:
        """Outline corners (4, 2) of both vehicles at the configuration [m]."""
        a, b = (
            v.outline(s.position[0], s.position[1], s.heading)
            for v, s in zip(self.vehicles, self.states, strict=True)
        )
        return a, b

    def value(self, name: str) -> Any:
        """The current value of a :data:`VARY_NAMES` quantity (SI; ``poi`` as ``[x, y]``)."""
        if name in ("speed1", "speed2"):
            return self.speed(int(name[-1]) - 1)
        if name == "poi":
            return [float(self.poi[0]), float(self.poi[1])]
        if name == "plane":
            return float(self.contact_plane_angle)
        if name == "restitution":
            return float(self.restitution)
        if name == "friction":
            return float(self.friction)
        raise ValueError(f"unknown quantity {name!r} (known: {', '.join(VARY_NAMES)})")

    # ---------------------------------------------------------------- edits
    def _state(self, i: int, **changes: Any) -> tuple[CollisionVehicle, CollisionVehicle]:
        states = list(self.states)
        states[i] = msgspec.structs.replace(states[i], **changes)
        return states[0], states[1]

    def _mark(self, *names: str) -> frozenset[str]:
        return self.edited | frozenset(names)

    def with_speed(self, i: int, speed: float) -> Reconstruction:
        """Vehicle i's pre-impact speed [m/s >= 0], its direction of travel kept."""
        if not (math.isfinite(speed) and speed >= 0.0):
            raise ValueError(f"speed of vehicle {i + 1}: must be a finite number >= 0")
        d = self.direction(i)
        v = (speed * math.cos(d), speed * math.sin(d))
        return replace(self, states=self._state(i, velocity=v), edited=self._mark(f"speed{i + 1}"))

    def with_direction(self, i: int, direction: float) -> Reconstruction:
        """Vehicle i's direction of travel [rad], its speed kept."""
        if not math.isfinite(direction):
            raise ValueError(f"direction of vehicle {i + 1}: must be a finite number")
        s = self.speed(i)
        v = (s * math.cos(direction), s * math.sin(direction))
        return replace(
            self, states=self._state(i, velocity=v), edited=self._mark(f"direction{i + 1}")
        )

    def with_mass(self, i: int, mass: float) -> Reconstruction:
        if not (math.isfinite(mass) and mass > 0.0):
            raise ValueError(f"mass of vehicle {i + 1}: must be a finite number > 0")
        vehicles = list(self.vehicles)
        vehicles[i] = msgspec.structs.replace(vehicles[i], mass=float(mass))
        return replace(self, vehicles=(vehicles[0], vehicles[1]), edited=self._mark(f"mass{i + 1}"))

    def with_yaw_inertia(self, i: int, inertia: float) -> Reconstruction:
        if not (math.isfinite(inertia) and inertia > 0.0):
            raise ValueError(f"yaw inertia of vehicle {i + 1}: must be a finite number > 0")
        vehicles = list(self.vehicles)
        vehicles[i] = msgspec.structs.replace(vehicles[i], yaw_inertia=float(inertia))
        return replace(
            self, vehicles=(vehicles[0], vehicles[1]), edited=self._mark(f"yaw_inertia{i + 1}")
        )

    def with_pose(self, i: int, x: float, y: float, heading: float) -> Reconstruction:
        """Vehicle i's CoG position [m] and heading [rad] at the configuration."""
        if not all(math.isfinite(a) for a in (x, y, heading)):
            raise ValueError(f"pose of vehicle {i + 1}: must be finite numbers")
        states = self._state(i, position=(float(x), float(y)), heading=float(heading))
        return replace(self, states=states, edited=self._mark(f"pose{i + 1}"))

    def with_contact(self, poi: tuple[float, float], angle: float) -> Reconstruction:
        if not all(math.isfinite(a) for a in (poi[0], poi[1], angle)):
            raise ValueError("POI and contact plane: must be finite numbers")
        marks = [n for n, changed in (("poi", tuple(poi) != tuple(self.poi)),
                                       ("plane", angle != self.contact_plane_angle)) if changed]  # fmt: skip
        return replace(
            self,
            poi=(float(poi[0]), float(poi[1])),
            contact_plane_angle=float(wrap_angle(angle)),
            edited=self._mark(*marks),
        )

    def with_restitution(self, e: float) -> Reconstruction:
        if not (math.isfinite(e) and 0.0 <= e <= 1.0):
            raise ValueError("restitution: must be between 0 and 1")
        return replace(self, restitution=float(e), edited=self._mark("restitution"))

    def with_friction(self, mu: float) -> Reconstruction:
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError("friction: must be a finite number >= 0")
        return replace(self, friction=float(mu), edited=self._mark("friction"))

    def with_value(self, name: str, value: Any) -> Reconstruction:
        """Set a :data:`VARY_NAMES` quantity (SI; ``poi`` as ``[x, y]``)."""
        if name in ("speed1", "speed2"):
            return self.with_speed(int(name[-1]) - 1, float(value))
        if name == "poi":
            return self.with_contact((float(value[0]), float(value[1])), self.contact_plane_angle)
        if name == "plane":
            return self.with_contact(self.poi, float(value))
        if name == "restitution":
            return self.with_restitution(float(value))
        if name == "friction":
            return self.with_friction(float(value))
        raise ValueError(f"unknown quantity {name!r} (known: {', '.join(VARY_NAMES)})")


def from_case(case: Case) -> Reconstruction:
    """The case's own reconstruction: its configuration, its POI and plane (the manual ones, or
    the geometric rule where the case used it), its restitution and friction."""
    poi, cpa = resolve_contact(case, "case")
    c = case.collision
    return Reconstruction(
        case=case,
        vehicles=(case.vehicles[0], case.vehicles[1]),
        states=(c.vehicles[0], c.vehicles[1]),
        poi=(float(poi[0]), float(poi[1])),
        contact_plane_angle=float(cpa),
        restitution=float(c.restitution),
        friction=float(c.friction),
    )


@dataclass(frozen=True, eq=False)
class PostCrash:
    """The impact at the configuration and the post-crash phase from it: ``impact``
    (:class:`crashviz.model.impact.ImpactResult`, None when the geometric rule applied and the
    outlines do not overlap), ``runout`` (:class:`crashviz.sim.runout.RunOut`; its ``impacts`` are
    the secondary ones), ``wheels`` the wheel settings it ran with, ``contact`` the
    :class:`crashviz.sim.stages.ContactChoice` that applied (POI, plane and their ``source``),
    ``rest`` (2, 3) the final poses."""

    impact: ImpactResult | None
    runout: RunOut
    wheels: tuple[WheelSetting, WheelSetting]
    contact: ContactChoice | None = None

    @property
    def rest(self) -> np.ndarray:
        return self.runout.rest

    @property
    def contact_source(self) -> str | None:
        """``"case"``, ``"rule"``, ``"case (carried)"`` or ``"edited"``."""
        return None if self.contact is None else self.contact.source


def _override(rec: Reconstruction) -> tuple[tuple[float, float], float] | None:
    """The reconstruction's own POI and plane where they were edited (by hand or by a fit that
    varies them): they win over every contact mode."""
    if rec.edited & {"poi", "plane"}:
        return (float(rec.poi[0]), float(rec.poi[1])), float(rec.contact_plane_angle)
    return None


def _configuration(rec: Reconstruction) -> list[tuple[float, ...]]:
    return [
        (s.position[0], s.position[1], s.heading, s.velocity[0], s.velocity[1], s.yaw_rate)
        for s in rec.states
    ]


def applied_contact(rec: Reconstruction, contact: str = "auto") -> ContactChoice:
    """The POI and plane :func:`post_crash` applies to ``rec`` in contact mode ``contact``
    (:func:`crashviz.sim.stages.choose_contact`, the forward simulation's decision)."""
    poses = [(c[0], c[1], c[2]) for c in _configuration(rec)]
    sc = _scenario(rec.case)
    return choose_contact(rec.vehicles, poses, sc.case_contact, contact, _override(rec))


def post_crash(
    rec: Reconstruction,
    params: SimParams | None = None,
    *,
    record: bool = True,
    contact: str | None = None,
) -> PostCrash:
    """Impact at ``rec``'s configuration, then both vehicles' run-out to rest with every
    secondary impact (the case's occluders, road friction, penetration time and wheel settings;
    ``params`` the simulation settings, default the case's ``[simulation]`` table).

    The POI and plane come from :func:`crashviz.sim.stages.choose_contact` in mode ``contact``
    (``auto``, ``case``, ``rule``; default ``params.contact``), with the reconstruction's own
    where they were edited. The impact is :func:`crashviz.sim.stages.impact_at` and the run-out
    :func:`crashviz.sim.stages.run_out_after` from ``collision.time`` with the wheels of
    :func:`crashviz.sim.stages.wheel_settings` at ``collision.first_contact_time``: the calls the
    forward simulation makes, so the baseline of a case and this at the case's own
    configuration run the same impact and the same run-out."""
    case = rec.case
    if params is None:  # the case's own settings
        params = msgspec.structs.replace(_case_params(case), record=record)
    mode = params.contact if contact is None else contact
    c = case.collision
    sc = _scenario(case)
    # the case's scenario with the edited vehicles and impact parameters
    edited = replace(sc, vehicles=rec.vehicles, restitution=rec.restitution, friction=rec.friction)
    cfg = _configuration(rec)
    choice, res = impact_at(edited, cfg, mode, _override(rec))
    wheels = wheel_settings(sc, float(c.first_contact_time), params)
    ro = run_out_after(edited, cfg, res, float(c.time), wheels, params, record=record)
    return PostCrash(res, ro, wheels, choice)


def _case_params(case: Case) -> SimParams:
    return params_from_mapping(case.simulation, where=f"{case.id}: simulation")


_SCENARIOS: dict[int, Any] = {}


def _scenario(case: Case):
    """The case's :class:`crashviz.sim.scenario.Scenario` (motions and occluders), built once."""
    key = id(case)
    hit = _SCENARIOS.get(key)
    if hit is None or hit[0] is not case:
        if len(_SCENARIOS) > 64:
            _SCENARIOS.clear()
        hit = (case, scenario(case))
        _SCENARIOS[key] = hit
    return hit[1]


def recorded_rest(case: Case) -> np.ndarray | None:
    """(2, 3) rest poses ``[x, y, heading]`` recorded in the case (a row of NaN for a vehicle
    without one), or None when the case records none."""
    rows = []
    for cv in case.collision.vehicles:
        r = cv.rest
        rows.append([math.nan] * 3 if r is None else [r.position[0], r.position[1], r.heading])
    out = np.array(rows, dtype=float)
    return None if np.isnan(out).all() else out


def rest_error(rest, recorded) -> tuple[np.ndarray, np.ndarray]:
    """Per vehicle, the distance [m] between simulated and recorded rest positions and the
    heading difference [deg, absolute, wrapped to [0, 180]]; NaN where nothing is recorded."""
    a = np.asarray(rest, dtype=float).reshape(2, 3)
    b = np.asarray(recorded, dtype=float).reshape(2, 3)
    dist = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    dh = np.abs(np.degrees(np.asarray(wrap_angle(a[:, 2] - b[:, 2]), dtype=float)))
    return dist, dh


# --------------------------------------------------------------------------------------------
# Fit to the recorded rest positions
# --------------------------------------------------------------------------------------------

# Per quantity: its number of entries and the scale [SI] of one unit of the solver's variable
# (the solver works on (value - start) / scale, so its finite-difference step of DIFF_STEP units
# is 0.01 m/s, 5 mm, 1 mrad or 0.001).
_SCALE = {
    "speed1": 1.0,
    "speed2": 1.0,
    "poi": 0.5,
    "plane": 0.1,
    "restitution": 0.1,
    "friction": 0.1,
}
_BOUNDS = {
    "speed1": (0.0, math.inf),
    "speed2": (0.0, math.inf),
    "poi": (-math.inf, math.inf),
    "plane": (-math.inf, math.inf),
    "restitution": (0.0, 1.0),
    "friction": (0.0, math.inf),
}
DIFF_STEP = 0.01
"""Finite-difference step of the fit in scaled units (see ``_SCALE``)."""
MAX_STEPS = 100
"""At most this many solver evaluations in the final refinement (the Jacobian's are not
counted)."""
START_STEPS = 4
"""Solver evaluations of each short local solve from one of the starts."""
_SPREAD = {
    "speed1": 0.3,
    "speed2": 0.3,
    "poi": 0.5,
    "plane": 0.1,
    "restitution": 0.1,
    "friction": 0.2,
}
"""Half-width of the box of starts around the given start: a fraction (0.3: +-30 %) of a speed
(at least 3 m/s), metres for the POI, radians for the plane, absolute for e and mu."""
TOLERANCE_M = 0.1
"""[m] A fit converged when every recorded vehicle's rest position is within this ..."""
TOLERANCE_DEG = 1.0
"""[deg] ... and its rest heading within this."""
SIGMA_M = 0.2
"""[m] Default measurement error (standard deviation) of a recorded rest position coordinate."""
SIGMA_DEG = 2.0
"""[deg] Default measurement error (standard deviation) of a recorded rest heading."""
COND_LIMIT = 1e8
"""Normalised J^T W J above this condition number: the fitted values are not identifiable."""
_SD_LIMIT = {
    "speed1": 10.0,
    "speed2": 10.0,
    "poi": 5.0,
    "plane": 1.0,
    "restitution": 1.0,
    "friction": 1.0,
}
"""A standard deviation above this (SI) says the rest poses do not determine the value."""


@dataclass(frozen=True, eq=False)
class FitResult:
    """The outcome of :func:`fit` (SI: m/s, m, rad; ``poi`` as ``[x, y]``).

    ``start`` and ``fitted`` map each varied name to its value before and after the fit;
    ``reconstruction`` is the fitted :class:`Reconstruction` (its ``edited`` names the varied
    quantities), ``post`` its :class:`PostCrash`; ``rest_error_m`` / ``rest_error_deg`` per
    vehicle (NaN where nothing is recorded); ``converged`` whether every recorded vehicle's
    rest error is within the tolerance (:data:`TOLERANCE_M`, :data:`TOLERANCE_DEG`), whatever
    the optimizer says (``optimizer_status``, ``message``: scipy's); ``evaluations`` the
    post-crash runs it took (every start, the refinement, the Jacobians); ``starts`` how many
    starts were solved; ``sd`` the standard deviation of each fitted value from the stated
    measurement errors ``sigma`` ((m, deg); None where not identifiable), ``identifiable`` per
    name, ``condition`` the condition number of the normalised J^T W J, ``note`` what is not
    identifiable and why ("" when all are); ``contact`` the contact mode."""

    vary: tuple[str, ...]
    start: dict[str, Any]
    fitted: dict[str, Any]
    recorded: np.ndarray
    reconstruction: Reconstruction
    post: PostCrash
    rest_error_m: tuple[float, float]
    rest_error_deg: tuple[float, float]
    converged: bool
    evaluations: int
    message: str = ""
    optimizer_status: int = 0
    starts: int = 1
    sd: dict[str, Any] = field(default_factory=dict)
    identifiable: dict[str, bool] = field(default_factory=dict)
    condition: float = math.nan
    note: str = ""
    sigma: tuple[float, float] = (SIGMA_M, SIGMA_DEG)
    contact: str = "auto"

    @property
    def rest(self) -> np.ndarray:
        """(2, 3) rest poses ``[x, y, heading]`` at the fit."""
        return self.post.rest

    def verdict(self, digits_m: int = 2, digits_deg: int = 1) -> str:
        """ "converged", or "NOT converged: residual X m / Y deg exceeds tolerance ..." (the
        largest rest error of a recorded vehicle), as the CLI and the app print it."""
        if self.converged:
            return "converged"
        dm = max((m for m in self.rest_error_m if math.isfinite(m)), default=0.0)
        dd = max((d for d in self.rest_error_deg if math.isfinite(d)), default=0.0)
        return (
            f"NOT converged: residual {dm:.{digits_m}f} m / {dd:.{digits_deg}f} deg exceeds "
            f"tolerance {TOLERANCE_M:g} m / {TOLERANCE_DEG:g} deg"
        )

    def to_dict(self) -> dict[str, Any]:
        """``{"case", "vary", "start", "fitted", "rest", "rest_error_m", "rest_error_deg",
        "converged", "evaluations", "tolerance", "optimizer_status", "optimizer_message",
        "starts", "uncertainty", "measurement_error", "identifiable", "condition_number",
        "identifiability_note", "contact", "impact"}`` (JSON-ready; NaN as None)."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        imp = self.post.impact
        choice = self.post.contact
        return {
            "case": self.reconstruction.case.id,
            "vary": list(self.vary),
            "start": _plain(self.start),
            "fitted": _plain(self.fitted),
            "rest": [[float(a) for a in row] for row in self.rest],
            "rest_error_m": [num(x) for x in self.rest_error_m],
            "rest_error_deg": [num(x) for x in self.rest_error_deg],
            "converged": bool(self.converged),
            "evaluations": int(self.evaluations),
            "tolerance": {"position_m": TOLERANCE_M, "heading_deg": TOLERANCE_DEG},
            "optimizer_status": int(self.optimizer_status),
            "optimizer_message": self.message,
            "starts": int(self.starts),
            "uncertainty": {
                n: None
                if v is None
                else ([float(a) for a in v] if isinstance(v, list) else float(v))
                for n, v in self.sd.items()
            },  # fmt: skip
            "measurement_error": {"position_m": self.sigma[0], "heading_deg": self.sigma[1]},
            "identifiable": dict(self.identifiable),
            "condition_number": num(self.condition),
            "identifiability_note": self.note,
            "contact": self.contact,
            "impact": {
                "contact_source": None if choice is None else choice.source,
                "poi": None
                if choice is None or choice.poi is None
                else [float(choice.poi[0]), float(choice.poi[1])],
                "contact_plane_angle": None
                if choice is None or choice.contact_plane_angle is None
                else float(choice.contact_plane_angle),
                "delta_v": None if imp is None else [float(v) for v in imp.delta_v_abs],
                "sliding": None if imp is None else bool(imp.sliding),
            },
        }


def _plain(values: Mapping[str, Any]) -> dict[str, Any]:
    return {
        k: [float(a) for a in v] if isinstance(v, list | tuple) else float(v)
        for k, v in values.items()
    }


def _check_vary(vary: Iterable[str]) -> tuple[str, ...]:
    names = tuple(vary)
    for n in names:
        if n not in VARY_NAMES:
            raise ValueError(f"vary: unknown quantity {n!r} (known: {', '.join(VARY_NAMES)})")
    if not names:
        raise ValueError("vary: name at least one quantity")
    if len(set(names)) != len(names):
        raise ValueError(f"vary: a quantity is named twice ({', '.join(names)})")
    return names


def _start_values(rec: Reconstruction, names: tuple[str, ...], start) -> dict[str, Any]:
    out = {n: rec.value(n) for n in names}
    for n, v in (start or {}).items():
        if n not in names:
            raise ValueError(f"start: {n!r} is not varied (vary: {', '.join(names)})")
        if n == "poi":
            try:
                x, y = (float(a) for a in v)
            except (TypeError, ValueError):
                raise ValueError("start: poi must be two numbers [x, y]") from None
            out[n] = [x, y]
        else:
            out[n] = float(v)
        flat = np.atleast_1d(np.asarray(out[n], dtype=float))
        lo, hi = _BOUNDS[n]
        if not np.isfinite(flat).all() or (flat < lo).any() or (flat > hi).any():
            raise ValueError(f"start: {n} = {v} is outside [{lo:g}, {hi:g}]")
    return out


def _recorded_array(rec: Reconstruction, recorded) -> np.ndarray:
    if recorded is None:
        recorded = recorded_rest(rec.case)
        if recorded is None:
            raise ValueError(
                f"{rec.case.id}: collision.vehicles[].rest: no rest position recorded to fit to"
            )
    try:
        arr = np.array(recorded, dtype=float).reshape(2, 3)
    except ValueError:
        raise ValueError("recorded: must be 2 rows of [x, y, heading]") from None
    if np.isnan(arr[:, :2]).all():
        raise ValueError("recorded: no rest position recorded to fit to (every row is NaN)")
    if np.isinf(arr).any():
        raise ValueError("recorded: must be finite numbers or NaN")
    return arr


def _start_points(z_box: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Starts in the solver's variables: the given start (0) first, then for up to 2 scalars
    the 3 x 3 (or 3) grid on the box ``+-z_box`` around it, for more the 2 m points of the
    box's faces on each axis; every start clipped to the bounds."""
    m = len(z_box)
    if m <= 2:
        grids = np.meshgrid(*[np.array([0.0, -1.0, 1.0])] * m, indexing="ij")
        pts = np.stack([g.ravel() for g in grids], axis=1) * z_box
    else:
        pts = np.zeros((2 * m + 1, m))
        for j in range(m):
            pts[1 + 2 * j, j] = -z_box[j]
            pts[2 + 2 * j, j] = z_box[j]
    out: list[np.ndarray] = []
    for p in np.clip(pts, lo, hi):  # a start clipped onto another is solved once
        if not any(np.array_equal(p, q) for q in out):
            out.append(p)
    return np.array(out)


def fit(
    rec: Reconstruction,
    recorded=None,
    vary: Iterable[str] = ("speed1", "speed2"),
    start: Mapping[str, Any] | None = None,
    params: SimParams | None = None,
    *,
    contact: str | None = None,
    sigma: tuple[float, float] = (SIGMA_M, SIGMA_DEG),
) -> FitResult:
    """The values of the ``vary`` quantities (:data:`VARY_NAMES`) whose post-crash rest poses
    (:func:`post_crash`) best match ``recorded``, by ``scipy.optimize.least_squares`` from
    several starts.

    ``recorded``: (2, 3) ``[x, y, heading]`` per vehicle [m, m, rad]; a row of NaN is a
    vehicle without a recorded rest (its residuals are left out; a NaN heading leaves out only
    the heading). Default: the case's own (:func:`recorded_rest`).

    Residuals, per recorded vehicle i: ``dx``, ``dy`` [m] between simulated and recorded CoG,
    and ``(L_i / 2) * wrap(dh)`` with the heading error wrapped to (-pi, pi] and ``L_i`` the
    vehicle's length, so a heading error counts like the displacement of the vehicle's ends
    (1 deg on a 4.5 m car = 3.9 cm). The solver minimises their sum of squares.

    ``start``: initial values by name (SI; ``poi`` as ``[x, y]``), default ``rec``'s own.
    Bounds: speeds >= 0, restitution in [0, 1], friction >= 0. Starts: the given one and the
    points of a box around it (:data:`_SPREAD`; 9 starts for two quantities), each a short
    local solve of :data:`START_STEPS` evaluations; the best is refined (at most
    :data:`MAX_STEPS`). Trust-region reflective with a two-point finite-difference Jacobian;
    each quantity is scaled (1 m/s, 0.5 m, 0.1 rad, 0.1) and differenced with a step of 1 % of
    its scale. ``params``: the simulation settings (default the case's; the fit itself runs
    without recording the trajectories); ``contact``: the contact mode of :func:`post_crash`
    (default ``params.contact``).

    ``converged``: every recorded vehicle within :data:`TOLERANCE_M` and
    :data:`TOLERANCE_DEG`. Uncertainty: with J the central-difference Jacobian of the rest
    poses (x, y [m], heading [rad]) at the fit and W the inverse squared measurement errors
    ``sigma`` = (m per coordinate, deg), covariance (J^T W J)^-1 and a standard deviation per
    fitted value; a value is not identifiable when its column of J is zero, when the normalised
    J^T W J has a condition number above :data:`COND_LIMIT` (the values in its weakest
    direction), or when its standard deviation exceeds :data:`_SD_LIMIT`.

    Raises ValueError (one line) for an unknown name, a start outside the bounds, nothing
    recorded, or a measurement error that is not a positive number.
    """
    from scipy.optimize import least_squares

    names = _check_vary(vary)
    target = _recorded_array(rec, recorded)
    x0 = _start_values(rec, names, start)
    sig_m, sig_deg = (float(a) for a in sigma)
    if not (math.isfinite(sig_m) and sig_m > 0.0 and math.isfinite(sig_deg) and sig_deg > 0.0):
        raise ValueError(f"sigma: measurement errors must be finite numbers > 0, got {sigma}")
    base = _case_params(rec.case) if params is None else params
    mode = base.contact if contact is None else contact
    quick = msgspec.structs.replace(base, record=False)
    half = np.array([0.5 * v.length for v in rec.vehicles])
    mask = np.isfinite(target).ravel()

    layout: list[tuple[str, int]] = [(n, 2 if n == "poi" else 1) for n in names]
    z_start = np.concatenate([np.atleast_1d(np.asarray(x0[n], dtype=float)) for n in names])
    scale = np.concatenate([np.full(k, _SCALE[n]) for n, k in layout])
    lo = np.concatenate([np.full(k, _BOUNDS[n][0]) for n, k in layout])
    hi = np.concatenate([np.full(k, _BOUNDS[n][1]) for n, k in layout])
    spread = np.concatenate([np.full(k, _SPREAD[n]) for n, k in layout])
    is_speed = np.concatenate([np.full(k, n.startswith("speed")) for n, k in layout])
    box = np.where(is_speed, np.maximum(spread * np.abs(z_start), 3.0), spread)
    z_lo, z_hi = (lo - z_start) / scale, (hi - z_start) / scale

    def values(z: np.ndarray) -> dict[str, Any]:
        x = np.clip(z_start + scale * z, lo, hi)
        out: dict[str, Any] = {}
        j = 0
        for n, k in layout:
            out[n] = [float(x[j]), float(x[j + 1])] if k == 2 else float(x[j])
            j += k
        return out

    def apply(vals: Mapping[str, Any]) -> Reconstruction:
        r = rec
        for n in names:
            r = r.with_value(n, vals[n])
        return r

    count = [0]

    def rest_at(z: np.ndarray) -> np.ndarray:
        count[0] += 1
        return post_crash(apply(values(z)), quick, record=False, contact=mode).rest

    def residuals(z: np.ndarray) -> np.ndarray:
        d = rest_at(z) - target
        d[:, 2] = np.asarray(wrap_angle(d[:, 2]), dtype=float) * half
        return d.ravel()[mask]

    solve = {
        "method": "trf",
        "jac": "2-point",
        "diff_step": DIFF_STEP,
        "x_scale": 1.0,
        "xtol": 1e-8,
        "ftol": 1e-10,
        "gtol": 1e-10,
    }
    bounds = (z_lo, z_hi)
    starts = _start_points(box / scale, z_lo, z_hi)
    best_z, best_cost = starts[0], math.inf
    for z0 in starts:
        short = least_squares(residuals, z0, bounds=bounds, max_nfev=START_STEPS, **solve)
        if short.cost < best_cost:
            best_z, best_cost = short.x, float(short.cost)
    sol = least_squares(residuals, best_z, bounds=bounds, max_nfev=MAX_STEPS, **solve)
    fitted = values(sol.x)
    best = apply(fitted)
    post = (
        post_crash(best, params, contact=mode)
        if params is not None
        else (post_crash(best, contact=mode))
    )
    dist, dh = rest_error(post.rest, target)
    dist = np.where(np.isnan(target[:, :2]).any(axis=1), np.nan, dist)
    pos_ok = [not math.isfinite(d) or d <= TOLERANCE_M for d in dist]
    head_ok = [not math.isfinite(h) or h <= TOLERANCE_DEG for h in dh]
    converged = all(pos_ok) and all(head_ok)

    sd, ident, cond, note = _uncertainty(
        rest_at, sol.x, layout, scale, z_lo, z_hi, mask, (sig_m, math.radians(sig_deg))
    )
    return FitResult(
        vary=names,
        start=x0,
        fitted=fitted,
        recorded=target,
        reconstruction=best,
        post=post,
        rest_error_m=(float(dist[0]), float(dist[1])),
        rest_error_deg=(float(dh[0]), float(dh[1])),
        converged=bool(converged),
        evaluations=count[0],
        message=str(sol.message),
        optimizer_status=int(sol.status),
        starts=len(starts),
        sd=sd,
        identifiable=ident,
        condition=cond,
        note=note,
        sigma=(sig_m, sig_deg),
        contact=mode,
    )


def _uncertainty(
    rest_at: Any,
    z: np.ndarray,
    layout: list[tuple[str, int]],
    scale: np.ndarray,
    z_lo: np.ndarray,
    z_hi: np.ndarray,
    mask: np.ndarray,
    sigma: tuple[float, float],
) -> tuple[dict[str, Any], dict[str, bool], float, str]:
    """Standard deviations, identifiability per name, condition number and a note, from the
    central-difference Jacobian of the rest poses at the solution ``z`` (fit's docstring)."""
    m = len(z)
    rows = []
    h = DIFF_STEP
    for j in range(m):
        zp, zm = z.copy(), z.copy()
        zp[j] = min(z[j] + h, z_hi[j])
        zm[j] = max(z[j] - h, z_lo[j])
        a, b = rest_at(zp), rest_at(zm)
        d = a - b
        d[:, 2] = np.asarray(wrap_angle(d[:, 2]), dtype=float)
        rows.append(d.ravel()[mask] / ((zp[j] - zm[j]) * scale[j]))  # per SI unit
    jac = np.array(rows).T  # (residuals, m)
    w = np.tile(np.array([1.0 / sigma[0] ** 2] * 2 + [1.0 / sigma[1] ** 2]), 2)[mask]
    a = jac.T @ (w[:, None] * jac)
    diag = np.diag(a).copy()
    zero = diag <= 1e-12 * max(float(diag.max()), 1e-300)
    ok = ~zero
    cov = np.full((m, m), np.nan)
    cond = math.inf
    weak = np.zeros(m, dtype=bool)
    if ok.any():
        sub = a[np.ix_(ok, ok)]
        dn = np.sqrt(np.diag(sub))
        norm = sub / np.outer(dn, dn)
        ev, vec = np.linalg.eigh(norm)
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf
        if cond <= COND_LIMIT:
            cov[np.ix_(ok, ok)] = np.linalg.inv(norm) / np.outer(dn, dn)
        else:
            idx = np.flatnonzero(ok)
            weak[idx[np.abs(vec[:, 0]) > 0.1]] = True
    sd_flat = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sd: dict[str, Any] = {}
    ident: dict[str, bool] = {}
    why: list[str] = []
    j = 0
    for n, k in layout:
        part = sd_flat[j : j + k]
        good = bool(np.all(np.isfinite(part)) and not zero[j : j + k].any()
                    and not weak[j : j + k].any() and np.all(part <= _SD_LIMIT[n]))  # fmt: skip
        ident[n] = good
        if not np.all(np.isfinite(part)):
            sd[n] = None
        else:
            sd[n] = [float(a) for a in part] if k == 2 else float(part[0])
        if zero[j : j + k].any():
            why.append(f"{n} does not move the rest poses (zero column of J)")
        elif weak[j : j + k].any():
            why.append(f"{n} is in the weakest direction of J^T W J (condition number "
                       f"{cond:.3g} > {COND_LIMIT:g})")  # fmt: skip
        elif not good:
            why.append(f"{n}: standard deviation above {_SD_LIMIT[n]:g} (SI)")
        j += k
    note = ""
    if why:
        note = "not identifiable from the recorded rest poses: " + "; ".join(why)
    return sd, ident, cond, note


# --------------------------------------------------------------------------------------------
# Save an edited reconstruction as a new case
# --------------------------------------------------------------------------------------------

APPROACH_AFTER = 1.0  # s: the rebuilt path runs on this long after the configuration
ARC_BEFORE = 0.5  # s: a turning vehicle's final arc starts this long before first contact
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def _motion_names(i: int) -> tuple[str, str, str]:
    return f"speed{i + 1}", f"direction{i + 1}", f"pose{i + 1}"


def _approach(state: CollisionVehicle, t_cfg: float, pen: float) -> tuple[Precrash, float]:
    """A constant-speed pre-crash motion along the direction of travel that is at ``state``'s
    position at ``t_cfg`` [s]: a straight line, and for a turning vehicle (yaw rate != 0) a
    final arc at the yaw rate's curvature from ``ARC_BEFORE`` s before first contact
    (``t_cfg - pen``) on. Returns the motion and the heading it has at ``t_cfg``."""
    vx, vy = state.velocity
    v = math.hypot(vx, vy)
    x, y = state.position
    if v == 0.0:  # a standing vehicle stands at its configuration pose
        path = PathSpec(start=(x, y), heading=state.heading, segments=[LineSegment(length=1.0)])
        return Precrash(path=path, speed=SpeedSpec(initial=0.0)), float(state.heading)
    d = math.atan2(vy, vx)  # direction of travel at first contact
    k = state.yaw_rate / v  # curvature of the path that turns at the yaw rate
    segments: list[Segment]
    if abs(k) < 1e-9 or abs(1.0 / k) < 0.5:
        k = 0.0
        h_cfg = d
        start = (x - v * t_cfg * math.cos(d), y - v * t_cfg * math.sin(d))
        segments = [LineSegment(length=v * (t_cfg + APPROACH_AFTER))]
        heading0 = d
    else:
        h_cfg = d + state.yaw_rate * pen  # the arc turns on during the penetration time
        t_arc = t_cfg - pen - ARC_BEFORE  # the arc starts here
        h_arc = h_cfg - k * v * (t_cfg - t_arc)
        ax = x - (math.sin(h_cfg) - math.sin(h_arc)) / k  # start of the arc (chord formula)
        ay = y + (math.cos(h_cfg) - math.cos(h_arc)) / k
        start = (ax - v * t_arc * math.cos(h_arc), ay - v * t_arc * math.sin(h_arc))
        segments = [
            LineSegment(length=v * t_arc),
            ArcSegment(length=v * (t_cfg - t_arc + APPROACH_AFTER), radius=1.0 / k),
        ]
        heading0 = h_arc
    path = PathSpec(start=(float(start[0]), float(start[1])), heading=heading0, segments=segments)
    return Precrash(path=path, speed=SpeedSpec(initial=v)), h_cfg


def _fmt_value(name: str, value: Any) -> str:
    if name.startswith("speed"):
        return f"{name} = {value:.4g} m/s ({value * 3.6:.4g} km/h)"
    if name == "poi":
        return f"poi = [{value[0]:.4g}, {value[1]:.4g}] m"
    if name == "plane":
        return f"plane = {math.degrees(value):.4g} deg"
    return f"{name} = {value:.4g}"


def _edit_text(rec: Reconstruction, name: str) -> str:
    """``name = value (was old)`` for one edited quantity of ``rec`` against its case."""
    i = int(name[-1]) - 1 if name[-1] in "12" else -1
    if name in VARY_NAMES:
        was = _fmt_value(name, from_case(rec.case).value(name)).split(" = ", 1)[1]
        return f"{_fmt_value(name, rec.value(name))} (was {was})"
    if name.startswith("mass"):
        return f"{name} = {rec.vehicles[i].mass:.6g} kg (was {rec.case.vehicles[i].mass:.6g})"
    if name.startswith("yaw_inertia"):
        return (
            f"{name} = {rec.vehicles[i].yaw_inertia:.6g} kg m^2 "
            f"(was {rec.case.vehicles[i].yaw_inertia:.6g})"
        )
    if name.startswith("direction"):
        return f"{name} = {math.degrees(rec.direction(i)):.4g} deg"
    if name.startswith("pose"):
        s = rec.states[i]
        return (
            f"{name} = [{s.position[0]:.4g}, {s.position[1]:.4g}] m, "
            f"{math.degrees(s.heading):.4g} deg"
        )
    return name


REPRODUCE_M = 1e-3
"""[m] A saved case reproduces the edited reconstruction when its run-out ends within this of the
edited rest positions ..."""
REPRODUCE_DEG = 0.01
"""[deg] ... and within this of the edited rest headings."""


@dataclass(frozen=True)
class _Written:
    """One way to write the edited configuration into a case: ``kind`` (``"unchanged"``,
    ``"exact, penetration time"``, ``"exact"``, ``"recomputed"``), the collision times [s] and
    the two states."""

    kind: str
    time: float
    first_contact_time: float
    penetration_time: float
    states: list[CollisionVehicle]


def _rest_poses(col: Any, rest: Any) -> tuple[list[RestPose | None], bool]:
    """The rest poses to record per vehicle (``rest`` (2, 3) ``[x, y, heading]``, a row of NaN
    for none; None: the case's own) and whether they differ from the case's own."""
    own = [cv.rest for cv in col.vehicles]
    if rest is None:
        return own, False
    arr = np.asarray(rest, dtype=float).reshape(2, 3)
    out: list[RestPose | None] = []
    for i, row in enumerate(arr):
        if np.isnan(row).all():
            out.append(None)
        elif np.isfinite(row).all():
            out.append(RestPose(position=(float(row[0]), float(row[1])), heading=float(row[2])))
        else:
            raise ValueError(
                f"rest of vehicle {i + 1}: x, y and heading must be finite numbers (or none)"
            )
    return out, out != own


def _rest_text(r: RestPose | None) -> str:
    if r is None:
        return "none"
    return (
        f"position [{r.position[0]:.6g}, {r.position[1]:.6g}] m, heading "
        f"{math.degrees(r.heading):.6g} deg"
    )


def _rest_of(rec: Reconstruction) -> np.ndarray | None:
    """The rest poses of ``rec``'s post-crash phase (None if it cannot be run)."""
    try:
        return post_crash(rec, record=False).rest
    except Exception:  # noqa: BLE001 - nothing to compare with; the save goes on
        return None


def _rest_shift(case: Case, target: np.ndarray | None) -> tuple[float, float] | None:
    """How far [m, deg] (the larger vehicle's) the run-out of ``case`` ends from ``target``;
    None without a target, inf when the case's run-out fails."""
    if target is None:
        return None
    try:
        rest = post_crash(from_case(case), record=False).rest
    except Exception:  # noqa: BLE001 - a case that cannot run out reproduces nothing
        return math.inf, math.inf
    dist, dh = rest_error(rest, target)
    return float(np.max(dist)), float(np.max(dh))


def case_data(
    rec: Reconstruction,
    *,
    fitted: Iterable[str] = (),
    note: str = "",
    case_id: str | None = None,
    rest: Any = None,
) -> tuple[dict[str, Any], list[str]]:
    """The edited reconstruction as a new valid case (the decoded file, a dict) and notes.

    ``fitted`` names the quantities a fit found (the rest of ``rec.edited`` was edited by hand);
    ``note`` is added to the provenance; ``case_id`` default ``<id>_edited``; ``rest``: the rest
    poses to record, (2, 3) ``[x, y, heading]`` [m, m, rad] per vehicle with a row of NaN for a
    vehicle without one (default: the case's own; entered ones are named in the provenance).

    Masses, inertias, POI, plane, restitution, friction, speeds and poses are written at full
    float precision (an edited POI or plane makes the contact ``rule = "manual"``; an unedited
    geometric case stays geometric). Every vehicle whose speed, direction or pose was edited
    gets a new pre-crash motion, a constant-speed approach along its direction of travel
    (straight; a vehicle that turns at first contact keeps its yaw rate on a final arc) that is
    at the edited configuration at ``collision.time``, and first contact is recomputed from the
    motion (:func:`crashviz.case.tools.collision_from_motion`).

    A case's configuration is its first contact plus the penetration time, and at the edited
    speeds the approaches first touch a little earlier or later than the case's own did (a
    1 ms shift moves a 50 km/h car 14 mm, and a rest pose can move 0.3 m per mm of the
    configuration). So that the saved case reopens to the run-out the editor showed, the
    configuration is written as edited, exactly, in the first of these that makes a valid case
    whose post-crash run-out ends within :data:`REPRODUCE_M` and :data:`REPRODUCE_DEG` of the
    edited one: (1) the penetration time set to the time from the recomputed first contact to
    the edited configuration (then motion, configuration and the forward simulation agree
    exactly), (2) the case's penetration time with the configuration within the case format's
    tolerance of the motion (:data:`crashviz.case.tools.POSITION_TOL`), (3) the configuration
    recomputed from the motion (first contact + penetration time). If none reproduces the
    run-out, the valid one that comes closest is written. The notes and the provenance say
    which, by how much the configuration moved and how far the saved run-out ends from the
    edited one.

    A pre-crash path cannot hold a heading that differs from the direction of travel, so such a
    sideslip is dropped (the saved heading follows the path; the notes say so). A vehicle that
    braked at first contact and ran out with its pre-crash wheels keeps braked wheels at that
    deceleration (written as its ``[[collision.runout]]`` entry). A manual POI and plane carried
    with moved vehicles (how the post-crash phase applies them away from the case's
    configuration) are written as the manual contact of the moved configuration.

    Raises ValueError (one line) if the result would not be a valid case."""
    case = rec.case
    fitted_names = frozenset(fitted)
    names = rec.edited | fitted_names
    new_id = f"{case.id}_edited" if case_id is None else case_id
    if not _ID.fullmatch(new_id):
        raise ValueError(f"id {new_id!r}: must be letters, digits, '_', '-', '.'")
    c = case.collision
    notes: list[str] = []
    rests, rest_changed = _rest_poses(c, rest)

    def with_rest(states: Iterable[CollisionVehicle]) -> list[CollisionVehicle]:
        return [msgspec.structs.replace(s, rest=r) for s, r in zip(states, rests, strict=True)]

    contact = c.contact
    if names & {"poi", "plane"}:
        contact = Contact(rule="manual", poi=rec.poi, contact_plane_angle=rec.contact_plane_angle)

    rebuilt = [i for i in range(2) if names & set(_motion_names(i))]
    precrash = list(case.precrash)
    t_cfg, pen = float(c.time), float(c.penetration_time)
    runout = None if c.runout is None else list(c.runout)
    written: list[_Written]
    if not rebuilt:
        written = [
            _Written("unchanged", t_cfg, float(c.first_contact_time), pen, with_rest(c.vehicles))
        ]
    else:
        t_fc = float(c.first_contact_time)
        path_heading = {}
        for i in rebuilt:
            precrash[i], path_heading[i] = _approach(rec.states[i], t_cfg, pen)
            own = None if runout is None else runout[i]
            braking = driver_deceleration(_scenario(case), i, t_fc)
            if braking > 1e-9 and (own is None or own.wheels == "pre-crash"):
                runout = runout or [RunOutSetting(), RunOutSetting()]
                runout[i] = RunOutSetting(wheels="braked", deceleration=braking)
                notes.append(
                    f"vehicle {i + 1}: the new approach does not brake, so its run-out keeps "
                    f"the braked wheels of the old one ({braking:.3g} m/s^2) as "
                    f"collision.runout[{i}]"
                )
        moved = any(f"pose{i + 1}" in names for i in range(2))
        if moved and contact is c.contact and contact.rule == "manual":
            # away from the case's configuration the post-crash phase does not apply the
            # manual POI as it is: write what it applies, so the saved case applies the same
            choice = applied_contact(rec, _case_params(case).contact)
            if choice.source == "rule":
                contact = Contact(rule="geometric")
                notes.append(
                    "contact: at the moved configuration the post-crash phase applies the "
                    'geometric rule, so the saved case says rule = "geometric"'
                )
            elif (
                choice.source == "case (carried)"
                and choice.poi is not None
                and choice.contact_plane_angle is not None
            ):
                contact = Contact(
                    rule="manual",
                    poi=(float(choice.poi[0]), float(choice.poi[1])),
                    contact_plane_angle=float(choice.contact_plane_angle),
                )
                notes.append(
                    "contact: the case's POI and plane carried with the moved vehicles (as the "
                    "post-crash phase applies them) are the manual contact of the saved "
                    "configuration"
                )
        motions = [p.motion() for p in precrash]
        found = collision_from_motion(list(rec.vehicles), motions, t_cfg + APPROACH_AFTER, pen)
        if found is None:
            raise ValueError(
                "precrash: the rebuilt approaches never bring the outlines into contact"
            )
        t_fc, new_states = found
        if t_fc < MIN_PRECRASH:
            raise ValueError(
                f"collision.first_contact_time: the rebuilt approaches touch at {t_fc:.3f} s, "
                f"before the {MIN_PRECRASH:g} s of pre-crash motion a case needs"
            )
        for i in rebuilt:
            slip = math.degrees(float(wrap_angle(rec.states[i].heading - path_heading[i])))
            if abs(slip) > HEADING_TOL_DEG:
                notes.append(
                    f"vehicle {i + 1}: the edited heading is {slip:.2f} deg off the direction "
                    "of travel (sideslip), which a pre-crash path cannot represent; the saved "
                    "heading follows the path"
                )
        exact = with_rest(rec.states)
        written = [
            _Written("exact, penetration time", t_cfg, t_fc, t_cfg - t_fc, exact),
            _Written("exact", t_fc + pen, t_fc, pen, exact),
            _Written("recomputed", t_fc + pen, t_fc, pen, with_rest(new_states)),
        ]

    def build(w: _Written, provenance: dict[str, str]) -> Case:
        collision = msgspec.structs.replace(
            c,
            time=w.time,
            first_contact_time=w.first_contact_time,
            penetration_time=w.penetration_time,
            restitution=float(rec.restitution),
            friction=float(rec.friction),
            contact=contact,
            vehicles=w.states,
            runout=runout,
        )
        return msgspec.structs.replace(
            case,
            id=new_id,
            title=case.title if case.title.endswith("(edited)") else f"{case.title} (edited)",
            provenance=provenance,
            vehicles=list(rec.vehicles),
            collision=collision,
            precrash=precrash,
        )

    target = _rest_of(rec)
    chosen: tuple[_Written, tuple[float, float] | None] | None = None
    closest: tuple[_Written, tuple[float, float]] | None = None
    first_problem = None
    for w in written:
        trial = build(w, dict(case.provenance))
        problems = validate_case(trial)
        if problems:
            first_problem = first_problem or problems[0]
            continue
        shift = _rest_shift(trial, target)
        if shift is None or (shift[0] <= REPRODUCE_M and shift[1] <= REPRODUCE_DEG):
            chosen = (w, shift)
            break
        if closest is None or shift[0] < closest[1][0]:
            closest = (w, shift)
    if chosen is None:
        if closest is None:
            raise ValueError(f"the saved case would be invalid: {first_problem}")
        chosen = closest
    w, shift = chosen

    if rebuilt and w.kind == "recomputed":
        for i in range(2):
            s_new, s_ed = w.states[i], rec.states[i]
            dp = 1e3 * math.hypot(
                s_new.position[0] - s_ed.position[0], s_new.position[1] - s_ed.position[1]
            )
            dh = math.degrees(abs(float(wrap_angle(s_new.heading - s_ed.heading))))
            dv = math.hypot(
                s_new.velocity[0] - s_ed.velocity[0], s_new.velocity[1] - s_ed.velocity[1]
            )
            dw = abs(s_new.yaw_rate - s_ed.yaw_rate)
            notes.append(
                f"vehicle {i + 1}: saved configuration {dp:.1f} mm and {dh:.2f} deg from the "
                f"edited one (velocity {dv:.2g} m/s, yaw rate {dw:.2g} rad/s), first contact "
                f"recomputed at {w.first_contact_time:.4f} s"
            )
    if rebuilt:
        if w.kind == "exact, penetration time":
            notes.append(
                "saved configuration as edited, exactly (0 mm, 0 deg), first contact "
                f"recomputed at {w.first_contact_time:.4f} s: the penetration time is "
                f"{1e3 * w.penetration_time:.2f} ms (was {1e3 * pen:.2f} ms), the time the "
                "rebuilt approaches take from first contact to the edited configuration"
            )
        elif w.kind == "exact":
            off = max(
                math.hypot(*(np.asarray(m.pose_at(w.time)[:2], dtype=float) - s.position))
                for m, s in zip(motions, w.states, strict=True)
            )
            notes.append(
                "saved configuration as edited, exactly (0 mm, 0 deg), first contact "
                f"recomputed at {w.first_contact_time:.4f} s: the rebuilt approaches pass "
                f"{1e3 * off:.1f} mm from it at collision.time (the case format allows "
                f"{1e3 * POSITION_TOL:g} mm)"
            )
        else:
            notes.append(
                "saved configuration recomputed from the rebuilt approaches (first contact + "
                f"penetration time): the edited one does not make a valid case ({first_problem})"
                if first_problem is not None
                else "saved configuration recomputed from the rebuilt approaches (first contact "
                "+ penetration time): it comes closest to the edited run-out"
            )
        for i in rebuilt:
            notes.append(
                f"vehicle {i + 1}: pre-crash motion replaced by a constant-speed approach along "
                "its direction of travel"
                + (
                    " (straight, then an arc at its yaw rate)"
                    if len(precrash[i].path.segments) > 1
                    else " (straight line)"
                )
            )
    if shift is not None:
        dm, dd = shift
        if dm <= REPRODUCE_M and dd <= REPRODUCE_DEG:
            if rebuilt:
                notes.append(
                    f"the saved case's run-out ends at the edited rest poses (within "
                    f"{1e3 * dm:.2g} mm and {dd:.2g} deg)"
                )
        else:
            notes.append(
                f"the saved case's run-out ends up to {dm:.3f} m and {dd:.2f} deg from the "
                "edited rest poses"
            )

    provenance = dict(case.provenance)
    provenance["edited_from"] = f"case {case.id}, edited in crashviz"
    hand = sorted(rec.edited - fitted_names)
    if hand:
        provenance["edited"] = "; ".join(_edit_text(rec, n) for n in hand) + " (edited by hand)"
    if fitted_names:
        provenance["fitted"] = (
            "; ".join(_fmt_value(n, rec.value(n)) for n in sorted(fitted_names) if n in VARY_NAMES)
            + ": fitted to the recorded rest positions (crashviz.analysis.reconstruct.fit)"
        )
    if rebuilt:
        for key, marks in (
            ("precrash", ("pre-crash motion replaced",)),
            ("collision", ("saved configuration", "saved case's run-out", "contact:")),
        ):
            text = "; ".join(n for n in notes if any(m in n for m in marks))
            before = provenance.get(key)
            provenance[key] = f"{before}; after the edit: {text}" if before else text
    if rest_changed:
        provenance["rest"] = (
            "; ".join(f"vehicle {i + 1}: {_rest_text(r)}" for i, r in enumerate(rests))
            + " (rest poses entered in crashviz)"
        )
    if note:
        provenance["note"] = note
    new = build(w, provenance)
    problems = validate_case(new)
    if problems:
        raise ValueError(f"the saved case would be invalid: {problems[0]}")
    return _without_none(msgspec.to_builtins(new)), notes


def _without_none(obj: Any) -> Any:
    """A decoded file's dict as a file holds it: optional fields that are None left out, arrays
    as lists."""
    if isinstance(obj, dict):
        return {k: _without_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_without_none(v) for v in obj]
    return obj


def save_case(
    rec: Reconstruction,
    path: Path | str,
    *,
    fitted: Iterable[str] = (),
    note: str = "",
    overwrite: bool = False,
    rest: Any = None,
) -> tuple[Path, list[str]]:
    """Write :func:`case_data` as a new case file (.toml or .json by the suffix; the id is the
    file name's stem when that is a valid id, else ``<id>_edited``) and return its path and the
    notes (``rest``: the rest poses to record, as :func:`case_data` takes them). Refuses
    (FileExistsError) to replace an existing file unless ``overwrite``; the written file passes
    :func:`crashviz.case.tools.validate_file` (ValueError otherwise)."""
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p}: exists (pass overwrite=True to replace it)")
    stem = p.stem
    case_id = stem if _ID.fullmatch(stem) and stem != rec.case.id else None
    data, notes = case_data(rec, fitted=fitted, note=note, case_id=case_id, rest=rest)
    write_case(msgspec.convert(data, Case), p)
    problems = validate_file(p)
    if problems:
        p.unlink()
        raise ValueError(f"the saved case would be invalid: {problems[0]}")
    return p, notes
