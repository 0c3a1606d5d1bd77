"""Validation against real crash tests: published analyses run through crashviz's impact model.

The validation set (``crash_tests.toml`` in this package, every number as published with its
source) holds

- 21 IIHS small-overlap frontal barrier tests with MEASURED delta-v and yaw-rate change
  (Beauchamp et al., SAE 2019-01-0418), and
- four NHTSA oblique vehicle-to-vehicle tests (4363, 4364, 4438, 4474) with the inputs and the
  published planar impact-mechanics results of Rose, Fenton, Beauchamp, "Restitution Modeling for
  Crush Analysis: Theory and Validation", SAE 2006-01-0908,

both as transcribed in the public repository joe-cormier/pycrash (folder
``projects/validation impact momentum/``). docs/validation.md explains the set, the conventions
and the deviations.

Units: the file keeps the published units (the suffix of each key); :func:`_si` converts them, the
one place that does. Frame: the sources use SAE (x forward, y right, angles clockwise seen from
above); crashviz uses x forward, y left, counter-clockwise, so :func:`_from_sae` negates every
angle (y -> -y), the one conversion. :func:`sign_convention_check` shows why all angles of a test
must be read in one sense.

How each test is run:

Barrier tests (``kind = "barrier"``): the vehicle (CoG at the origin, heading 0) at its impact
speed into :meth:`VehicleState.fixed`; POI at ``d1`` and ``phi`` in the vehicle frame; impact-plane
normal at ``gamma`` from the vehicle's x axis (in the sense of ``phi``); restitution = COR. Two
friction variants give the impulse ratio ``mu %`` of a critical ratio:

- ``"ks_critical"``: of the Kudlich-Slibar critical ratio ``|T|/N`` of the full impact
  (:attr:`ImpactResult.full_tn`); 100 % is crashviz's full impact, which also reverses the
  tangential relative velocity by the restitution;
- ``"brach_critical"``: of Brach's critical ratio (:func:`brach_critical_ratio`: the ratio that
  leaves no tangential relative velocity after the whole impact when restitution acts on the
  normal only). Below the Kudlich-Slibar ratio crashviz's sliding branch is Brach's model (same
  ``T = sigma mu N`` and ``N = -(1 + e) v_N / (c2 - sigma mu c3)``), so this variant runs the
  analysts' model with their fitted parameters.

Mass and yaw inertia are published for the Ford Fusion only; every barrier test uses them (the
output says so in ``inputs.mass_properties``).

Vehicle tests (``kind = "vehicle"``): both vehicles with the published masses, yaw inertias,
headings and speeds, each CoG placed so that its impact centre (``cg_ic``, ``theta``) is the
origin, the published normal, restitution = COR; variants ``"full"`` (no friction limit) and
``"critical_ratio"`` (friction = |published critical impulse ratio|), and ``"geometric"``: the
geometric rule (:func:`crashviz.model.contact.geometric_contact`) on the two outline rectangles at that
configuration, its POI and plane next to the analysts' and the delta-v they give.

The two rows that say how good the model is (:data:`ROWS`, the first lines of the summary):

- ``"rerun"``, the re-run with the analysts' fitted parameters: barrier ``"brach_critical"``,
  vehicle ``"critical_ratio"``. Restitution and impulse ratio are the published ones, which the
  analysts fitted to the outcome, so it is a consistency check of the model, not a prediction.
- ``"prediction"``, crashviz's own friction limit: every test with the published geometry,
  speeds, masses and restitution, but instead of the published impulse ratio (barrier ``mu %``,
  vehicle critical impulse ratio) the inter-vehicle friction ``friction`` (default
  :data:`PREDICTION_FRICTION`) in crashviz's model: the full Kudlich-Slibar impact where it does
  not need more than that friction, the sliding branch where it does. The published impulse
  ratio is not read.

Public API: :func:`run_validation` (the rows), :func:`validation_summary` (mean / max absolute
deviations), :func:`load_crash_tests` (the data, in SI), :func:`format_table` (the text of
``crashviz validation``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crashviz.core.errors import InputError, Problem
from crashviz.core.formats import read_table
from crashviz.core.resources import package_dir
from crashviz.core.units import FT, INCH, LB, MPH, SLUG_FT2, deg, ms_to_kmh, ms_to_mph, rad
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import ImpactResult, VehicleState, impact
from crashviz.model.vehicle import Vehicle, outline_world

__all__ = [
    "PREDICTION_FRICTION",
    "ROWS",
    "BarrierTest",
    "CrashTests",
    "Source",
    "VehicleTest",
    "brach_critical_ratio",
    "data_file",
    "format_table",
    "load_crash_tests",
    "markdown_tables",
    "run_validation",
    "sign_convention_check",
    "validation_summary",
]

DATA_FILE = "crash_tests.toml"

PREDICTION_FRICTION = 0.5
"""Inter-vehicle friction of the ``prediction`` row by default: the value crashviz uses where a
file states none (``crashviz.io.openscenario.IMPORT_DEFAULTS``, the example case of docs/cases.md).
``crashviz validation --friction MU`` states another one."""

ROWS: dict[str, dict[str, Any]] = {
    "rerun": {
        "label": "re-run with the analysts' fitted parameters",
        "variants": {"barrier": "brach_critical", "vehicle": "critical_ratio"},
        "from_publication": [
            "impact speeds",
            "impact geometry (barrier: d1, phi, gamma; vehicle: impact centres, headings, normal)",
            "masses and yaw inertias (barrier: the Ford Fusion's for every test)",
            "restitution (COR, fitted by the analysts)",
            "impulse ratio (barrier: mu % of Brach's critical ratio; vehicle: the published "
            "critical impulse ratio as friction), fitted by the analysts",
        ],
        "from_crashviz": ["the impact model (its sliding branch is Brach's model)"],
        "means": "a consistency check: crashviz reproduces the analysts' fit, not a prediction",
    },
    "prediction": {
        "label": "prediction with crashviz's own friction limit",
        "variants": {"barrier": "prediction", "vehicle": "prediction"},
        "from_publication": [
            "impact speeds",
            "impact geometry (barrier: d1, phi, gamma; vehicle: impact centres, headings, normal)",
            "masses and yaw inertias (barrier: the Ford Fusion's for every test)",
            "restitution (COR, fitted by the analysts)",
        ],
        "from_crashviz": [
            f"the inter-vehicle friction (stated: 'friction', default {PREDICTION_FRICTION:g})",
            "the friction limit of crashviz's model: the full Kudlich-Slibar impact where its "
            "|T|/N stays within that friction, the sliding branch (|T| = friction N) where not",
        ],
        "not_used": ["the published impulse ratio (barrier mu %, vehicle critical impulse ratio)"],
        "means": "the published impulse ratio replaced by crashviz's friction model; geometry and "
        "restitution are still the analysts' fitted ones",
    },
}
"""The two headline rows of the validation: label, the variant that is the row per test kind,
and which inputs come from the publication and which from crashviz."""

# Published unit of a key, by suffix, and its SI factor (longest suffix first: "_deg_s" before
# "_deg"). The one table of the conversion.
_UNITS: tuple[tuple[str, float], ...] = (
    ("_slug_ft2", SLUG_FT2),  # slug ft^2 -> kg m^2
    ("_deg_s", rad(1.0)),  # deg/s -> rad/s
    ("_deg", rad(1.0)),  # deg -> rad
    ("_fps", FT),  # ft/s -> m/s
    ("_mph", MPH),  # mph -> m/s
    ("_ft", FT),  # ft -> m
    ("_in", INCH),  # in -> m
    ("_lb", LB),  # weight in pounds -> mass in kg (weight / g)
    ("_pct", 0.01),  # % -> fraction
)


def _si(key: str, value: float) -> float:
    """``value`` of the data-file key ``key`` in SI, by the unit suffix of the key.

    The one place where published units become SI. A key without a unit suffix is
    dimensionless (restitution, impulse ratio) and passes unchanged.
    """
    return float(value) * _unit(key)[1]


def _unit(key: str) -> tuple[str, float]:
    """The data-file key ``key`` without its unit suffix, and the suffix's SI factor (1.0 for a
    dimensionless key)."""
    for suffix, factor in _UNITS:
        if key.endswith(suffix):
            return key[: -len(suffix)], factor
    return key, 1.0


# A field whose name is not its key's stem: a weight in pounds is read as a mass ("_lb" above).
_FIELD_NAMES = {"weight": "mass"}


def _si_fields(values: dict[str, float], keys: tuple[str, ...]) -> dict[str, Any]:
    """The SI values of the data-file keys ``keys`` of ``values``, by the name of the field that
    holds each: the key without its unit suffix (``d1_ft`` -> ``d1``), see :data:`_FIELD_NAMES`.

    The one conversion of a table's published numbers into the fields of its dataclass.
    """
    fields: dict[str, Any] = {}
    for key in keys:
        stem = _unit(key)[0]
        fields[_FIELD_NAMES.get(stem, stem)] = _si(key, values[key])
    return fields


def _from_sae(angle: float) -> float:
    """An angle of the SAE frame (clockwise seen from above, y right) in crashviz's frame
    (counter-clockwise, y left) [rad]: the one frame conversion (y -> -y negates every angle)."""
    return -angle


# --------------------------------------------------------------------------------------------
# The data file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Source:
    """A publication (``citation``) and where its numbers were transcribed (``transcription``)."""

    key: str
    citation: str
    transcription: str


@dataclass(frozen=True)
class BarrierTest:
    """One IIHS small-overlap barrier test, SI (published values in ``published``)."""

    id: str
    vehicle: str
    barrier: str
    restitution: float
    impulse_ratio: float  # fraction of the critical ratio
    d1: float  # m
    phi: float  # rad, SAE sense
    gamma: float  # rad, SAE sense
    speed: float  # m/s
    source: str
    published: dict[str, float]  # the row's numbers in published units (keys carry them)


@dataclass(frozen=True)
class VehicleTest:
    """One NHTSA vehicle-to-vehicle test, SI; per-vehicle tuples are (vehicle 1, vehicle 2)."""

    id: str
    vehicles: tuple[Vehicle, Vehicle]
    cg_ic: tuple[float, float]  # m
    theta: tuple[float, float]  # rad, SAE sense
    heading: tuple[float, float]  # rad, SAE sense
    speed: tuple[float, float]  # m/s
    normal: float  # rad, SAE sense
    restitution: float
    critical_impulse_ratio: float
    source: str
    published: dict[str, Any]


@dataclass(frozen=True)
class CrashTests:
    """The validation set: sources, barrier tests (with the mass properties they share),
    vehicles (crashviz's :class:`~crashviz.model.vehicle.Vehicle`, by the data file's key, and
    the source of each) and vehicle-to-vehicle tests."""

    sources: dict[str, Source]
    barrier_mass: float
    barrier_yaw_inertia: float
    barrier_mass_vehicle: str
    barrier_mass_source: str
    barrier: tuple[BarrierTest, ...]
    vehicles: dict[str, Vehicle]
    vehicle_sources: dict[str, str]
    vehicle_tests: tuple[VehicleTest, ...]


def data_file() -> Path:
    """The shipped validation data file (package data of :mod:`crashviz.analysis.validation`)."""
    return package_dir("crashviz.analysis.validation") / DATA_FILE


class _Reader:
    """Field access that collects ``file: field.path: rule`` problems instead of failing on the
    first one."""

    def __init__(self, name: str):
        self.name = name
        self.problems: list[Problem] = []

    def bad(self, path: str, rule: str) -> None:
        self.problems.append(Problem(path, rule, self.name))

    def table(self, obj: Any, key: str, path: str) -> dict[str, Any]:
        v = obj.get(key) if isinstance(obj, dict) else None
        if not isinstance(v, dict):
            self.bad(f"{path}{key}", "missing" if v is None else "must be a table")
            return {}
        return v

    def tables(self, obj: dict[str, Any], key: str, path: str) -> list[dict[str, Any]]:
        v = obj.get(key)
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v) or not v:
            self.bad(f"{path}{key}", "missing" if v is None else "must be a list of tables")
            return []
        return v

    def text(self, obj: dict[str, Any], key: str, path: str) -> str:
        v = obj.get(key)
        if not isinstance(v, str) or not v.strip():
            self.bad(f"{path}{key}", "missing" if v is None else "must be a non-empty string")
            return ""
        return v

    def number(self, obj: dict[str, Any], key: str, path: str) -> float:
        v = obj.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.bad(
                f"{path}{key}", "missing" if v is None else f"must be a finite number, got {v!r}"
            )
            return math.nan
        return float(v)

    def positive(self, obj: dict[str, Any], key: str, path: str) -> float:
        v = self.number(obj, key, path)
        if math.isfinite(v) and v <= 0.0:
            self.bad(f"{path}{key}", f"must be > 0, got {v!r}")
        return v

    def pair(self, obj: dict[str, Any], key: str, path: str) -> tuple[float, float]:
        v = obj.get(key)
        if not isinstance(v, list) or len(v) != 2:
            self.bad(f"{path}{key}", "missing" if v is None else "must be a list of 2 numbers")
            return (math.nan, math.nan)
        a, b = (self.number({f"{key}[{j}]": v[j]}, f"{key}[{j}]", path) for j in range(2))
        return (a, b)

    def source(self, obj: dict[str, Any], path: str, sources: dict[str, Any]) -> str:
        s = self.text(obj, "source", path)
        if s and s not in sources:
            self.bad(f"{path}source", f"unknown source {s!r} (one of {sorted(sources)})")
        return s


# The inputs of a barrier test (its fields in SI), then its published results.
_BARRIER_INPUTS = ("restitution", "impulse_ratio_pct", "d1_ft", "phi_deg", "gamma_deg", "speed_fps")
_BARRIER_NUMBERS = (
    *_BARRIER_INPUTS,
    "delta_v_x_fps",
    "delta_v_y_fps",
    "delta_v_fps",
    "yaw_rate_change_deg_s",
)
_VEHICLE_NUMBERS = (
    "weight_lb",
    "yaw_inertia_slug_ft2",
    "length_in",
    "width_in",
    "wheelbase_in",
    "cog_to_front_axle_in",
    "cog_to_rear_axle_in",
    "track_in",
    "front_overhang_in",
)
_TEST_PAIRS = (
    "cg_ic_ft",
    "theta_deg",
    "heading_deg",
    "speed_mph",
    "delta_v_mph",
    "yaw_rate_change_deg_s",
)


def load_crash_tests(path: str | Path | None = None) -> CrashTests:
    """The validation set in SI (default: the shipped :func:`data_file`).

    Raises :class:`crashviz.core.errors.InputError` listing every problem as ``file: field: rule``
    (missing or non-numeric fields, unknown sources or vehicles).
    """
    path = data_file() if path is None else Path(path)
    name = str(path)
    raw = read_table(path, name=name, what="validation data")
    r = _Reader(name)
    src_raw = r.table(raw, "sources", "")
    sources = {}
    for key, s in src_raw.items():
        if not isinstance(s, dict):
            r.bad(f"sources.{key}", "must be a table")
            continue
        sources[key] = Source(
            key,
            r.text(s, "citation", f"sources.{key}."),
            r.text(s, "transcription", f"sources.{key}."),
        )
    bar = r.table(raw, "barrier", "")
    mp = r.table(bar, "mass_properties", "barrier.")
    mp_path = "barrier.mass_properties."
    mass = _si("weight_lb", r.positive(mp, "weight_lb", mp_path))
    inertia = _si("yaw_inertia_slug_ft2", r.positive(mp, "yaw_inertia_slug_ft2", mp_path))
    mp_vehicle = r.text(mp, "vehicle", mp_path)
    mp_source = r.source(mp, mp_path, sources)
    barrier = []
    for i, t in enumerate(r.tables(bar, "tests", "barrier.")):
        p = f"barrier.tests[{i}]."
        pub = {k: r.number(t, k, p) for k in _BARRIER_NUMBERS}
        for k in ("d1_ft", "speed_fps"):
            if math.isfinite(pub[k]) and pub[k] <= 0.0:
                r.bad(p + k, f"must be > 0, got {pub[k]!r}")
        barrier.append(
            BarrierTest(
                id=r.text(t, "id", p),
                vehicle=r.text(t, "vehicle", p),
                barrier=r.text(t, "barrier", p),
                **_si_fields(pub, _BARRIER_INPUTS),
                source=r.source(t, p, sources),
                published=pub,
            )
        )
    vehicles: dict[str, Vehicle] = {}
    vehicle_sources: dict[str, str] = {}
    for i, v in enumerate(r.tables(raw, "vehicles", "")):
        p = f"vehicles[{i}]."
        # every published number is checked; the CoG-rear axle distance is the wheelbase's
        # rest and the outline needs no more
        f = _si_fields({k: r.positive(v, k, p) for k in _VEHICLE_NUMBERS}, _VEHICLE_NUMBERS)
        key = r.text(v, "key", p)
        vehicles[key] = Vehicle(
            name=r.text(v, "name", p),
            mass=f["mass"],
            yaw_inertia=f["yaw_inertia"],
            length=f["length"],
            width=f["width"],
            wheelbase=f["wheelbase"],
            # the front of the outline: CoG-front axle plus front overhang
            cog_to_front=f["cog_to_front_axle"] + f["front_overhang"],
            cog_to_front_axle=f["cog_to_front_axle"],
            track=f["track"],
        )
        vehicle_sources[key] = r.source(v, p, sources)
    tests = []
    for i, t in enumerate(r.tables(raw, "vehicle_tests", "")):
        p = f"vehicle_tests[{i}]."
        keys = t.get("vehicles")
        pair_specs: list[Vehicle] = []
        if not isinstance(keys, list) or len(keys) != 2:
            r.bad(p + "vehicles", "must be a list of 2 vehicle keys")
        else:
            for j, k in enumerate(keys):
                if k not in vehicles:
                    r.bad(f"{p}vehicles[{j}]", f"unknown vehicle {k!r} (one of {sorted(vehicles)})")
                else:
                    pair_specs.append(vehicles[k])
        pairs = {k: r.pair(t, k, p) for k in _TEST_PAIRS}
        for k in ("cg_ic_ft", "speed_mph"):
            if any(math.isfinite(x) and x <= 0.0 for x in pairs[k]):
                r.bad(p + k, "must be > 0")
        scalars = {
            k: r.number(t, k, p) for k in ("normal_deg", "restitution", "critical_impulse_ratio")
        }
        outputs: dict[str, Any] = {
            k: list(pairs[k]) for k in ("delta_v_mph", "yaw_rate_change_deg_s")
        }
        outputs.update(scalars)
        if len(pair_specs) != 2:
            continue
        tests.append(
            VehicleTest(
                id=r.text(t, "id", p),
                vehicles=(pair_specs[0], pair_specs[1]),
                cg_ic=_si_pair("cg_ic_ft", pairs),
                theta=_si_pair("theta_deg", pairs),
                heading=_si_pair("heading_deg", pairs),
                speed=_si_pair("speed_mph", pairs),
                normal=_si("normal_deg", scalars["normal_deg"]),
                restitution=_si("restitution", scalars["restitution"]),
                critical_impulse_ratio=scalars["critical_impulse_ratio"],
                source=r.source(t, p, sources),
                published=outputs,
            )
        )
    ids: tuple[tuple[str, list[str]], ...] = (
        ("barrier.tests", [b.id for b in barrier]),
        ("vehicle_tests", [v.id for v in tests]),
    )
    for kind, names in ids:
        seen: set[str] = set()
        for i, test_id in enumerate(names):
            if test_id in seen:
                r.bad(f"{kind}[{i}].id", f"duplicate id {test_id!r}")
            seen.add(test_id)
    if r.problems:
        raise InputError(r.problems)
    return CrashTests(
        sources=sources,
        barrier_mass=mass,
        barrier_yaw_inertia=inertia,
        barrier_mass_vehicle=mp_vehicle,
        barrier_mass_source=mp_source,
        barrier=tuple(barrier),
        vehicles=vehicles,
        vehicle_sources=vehicle_sources,
        vehicle_tests=tuple(tests),
    )


def _si_pair(key: str, pairs: dict[str, tuple[float, float]]) -> tuple[float, float]:
    a, b = pairs[key]
    return (_si(key, a), _si(key, b))


# --------------------------------------------------------------------------------------------
# The physics set-up
# --------------------------------------------------------------------------------------------


def brach_critical_ratio(result: ImpactResult) -> float:
    """Brach's critical impulse ratio ``T / N`` (signed, crashviz's POI frame) of an impact.

    Brach's planar impact mechanics applies restitution to the normal only,
    ``v'_N = -e v_N``, and the critical ratio is the ``mu = T / N`` that leaves no tangential
    relative velocity after the impact, ``v'_T = 0``. With eqs 15-16 of the paper
    (``v'_T = v_T + c1 T - c3 N``, ``v'_N = v_N - c3 T + c2 N``) and ``T = mu N``:
    ``N = -(1 + e) v_N / (c2 - mu c3)`` and ``mu = (v_T c2 + (1 + e) v_N c3) / (v_T c3 + (1 + e)
    v_N c1)``. For ``e = 0`` it equals the Kudlich-Slibar ratio ``T_full / N_full``.
    """
    c1, c2, c3 = result.c
    vt, vn = result.rel_velocity_pre_tn
    e = result.restitution
    return (vt * c2 + (1.0 + e) * vn * c3) / (vt * c3 + (1.0 + e) * vn * c1)


def _ks_critical_ratio(result: ImpactResult) -> float:
    """``|T| / N`` of the full impact (the friction at which crashviz starts to slide)."""
    t, n = result.full_tn
    return abs(t) / n


def _barrier_states(t: BarrierTest, mass: float, inertia: float, sign: float = 1.0):
    """Vehicle, barrier, POI and contact-plane angle of a barrier test in crashviz's frame.

    ``sign = -1`` mirrors the test (for the symmetry check): every angle changes sense.
    """
    phi = sign * _from_sae(t.phi)
    normal = sign * _from_sae(t.gamma)  # the impact-plane normal, from the vehicle's x axis
    poi = (t.d1 * math.cos(phi), t.d1 * math.sin(phi))
    car = VehicleState(mass, inertia, (0.0, 0.0), 0.0, (t.speed, 0.0), 0.0)
    return car, VehicleState.fixed(poi), poi, normal - 0.5 * math.pi


def _vehicle_states(t: VehicleTest, signs: tuple[float, float, float] = (1.0, 1.0, 1.0)):
    """Both vehicles, POI (the origin) and contact-plane angle of an NHTSA test.

    Each CoG sits so that its impact centre, ``cg_ic`` at ``theta`` in its vehicle frame, is the
    origin. ``signs`` (theta, heading, normal) read those angles in the SAE sense (+1) or the
    opposite (-1): only for :func:`sign_convention_check`; every run uses (1, 1, 1).
    """
    st, sh, sn = signs
    states = []
    for i, spec in enumerate(t.vehicles):
        psi = sh * _from_sae(t.heading[i])
        th = st * _from_sae(t.theta[i])
        lx, ly = t.cg_ic[i] * math.cos(th), t.cg_ic[i] * math.sin(th)
        c, s = math.cos(psi), math.sin(psi)
        cog = (-(c * lx - s * ly), -(s * lx + c * ly))
        v = (t.speed[i] * c, t.speed[i] * s)
        states.append(VehicleState(spec.mass, spec.yaw_inertia, cog, psi, v, 0.0))
    normal = sn * _from_sae(t.normal)
    return states[0], states[1], (0.0, 0.0), normal - 0.5 * math.pi


def _run(v1, v2, poi, plane, e, friction) -> ImpactResult:
    return impact(v1, v2, poi=poi, contact_plane_angle=plane, restitution=e, friction=friction)


def _angle_diff_deg(a: float, b: float) -> float:
    """a - b for two line directions [deg], wrapped to (-90, 90]."""
    d = (a - b + 90.0) % 180.0 - 90.0
    return 90.0 if d == -90.0 else d


# --------------------------------------------------------------------------------------------
# Rows
# --------------------------------------------------------------------------------------------


def _speeds(v: float, prefix: str = "delta_v") -> dict[str, float]:
    """A speed [m/s] in m/s, km/h, mph and ft/s, keys named by unit."""
    return {
        f"{prefix}_m_s": v,
        f"{prefix}_kmh": float(ms_to_kmh(v)),
        f"{prefix}_mph": float(ms_to_mph(v)),
        f"{prefix}_fps": v / FT,
    }


def _barrier_result(res: ImpactResult, friction: float, ks: float, brach: float) -> dict:
    dvx, dvy = res.delta_v[0]
    dw = res.delta_omega[0]
    t, n = res.impulse_tn
    return {
        "friction": friction if math.isfinite(friction) else None,
        "sliding": res.sliding,
        "impulse_ratio": t / n,
        "critical_ratio_ks": ks,
        "critical_ratio_brach": brach,
        **_speeds(res.delta_v_abs[0]),
        **_speeds(abs(dvx), "delta_v_x"),
        **_speeds(abs(dvy), "delta_v_y"),
        "delta_v_vector_m_s": [dvx, dvy],
        "yaw_rate_change_deg_s": abs(deg(dw)),
        "yaw_rate_change_ccw_deg_s": deg(dw),
        "impulse_n_s": list(res.impulse),
    }


def _barrier_row(t: BarrierTest, data: CrashTests, friction: float) -> dict:
    car, wall, poi, plane = _barrier_states(t, data.barrier_mass, data.barrier_yaw_inertia)
    full = _run(car, wall, poi, plane, t.restitution, math.inf)
    ks = _ks_critical_ratio(full)
    brach = abs(brach_critical_ratio(full))
    variants = {}
    for name, crit in (("ks_critical", ks), ("brach_critical", brach)):
        mu = t.impulse_ratio * crit
        variants[name] = _barrier_result(
            _run(car, wall, poi, plane, t.restitution, mu), mu, ks, brach
        )
    # crashviz's own friction limit: the published mu % is not read
    variants["prediction"] = _barrier_result(
        _run(car, wall, poi, plane, t.restitution, friction), friction, ks, brach
    )
    p = t.published
    hyp = math.hypot(p["delta_v_x_fps"], p["delta_v_y_fps"])
    published = {
        "measured": True,
        "delta_v_x_fps": p["delta_v_x_fps"],
        "delta_v_y_fps": p["delta_v_y_fps"],
        "delta_v_fps": p["delta_v_fps"],
        "delta_v_hypot_fps": hyp,
        "delta_v_x_kmh": float(ms_to_kmh(_si("_fps", p["delta_v_x_fps"]))),
        "delta_v_y_kmh": float(ms_to_kmh(_si("_fps", p["delta_v_y_fps"]))),
        "delta_v_kmh": float(ms_to_kmh(_si("_fps", p["delta_v_fps"]))),
        "delta_v_hypot_kmh": float(ms_to_kmh(_si("_fps", hyp))),
        "delta_v_mph": float(ms_to_mph(_si("_fps", p["delta_v_fps"]))),
        "delta_v_hypot_mph": float(ms_to_mph(_si("_fps", hyp))),
        "yaw_rate_change_deg_s": p["yaw_rate_change_deg_s"],
    }
    deviation = {}
    for name, c in variants.items():
        deviation[name] = {
            "delta_v_kmh": c["delta_v_kmh"] - published["delta_v_hypot_kmh"],
            "delta_v_m_s": c["delta_v_m_s"] - _si("_fps", hyp),
            "delta_v_listed_kmh": c["delta_v_kmh"] - published["delta_v_kmh"],
            "delta_v_x_kmh": c["delta_v_x_kmh"] - published["delta_v_x_kmh"],
            "delta_v_y_kmh": c["delta_v_y_kmh"] - published["delta_v_y_kmh"],
            "delta_v_fps": c["delta_v_fps"] - hyp,
            "yaw_rate_change_deg_s": c["yaw_rate_change_deg_s"] - p["yaw_rate_change_deg_s"],
        }
    return {
        "test": t.id,
        "kind": "barrier",
        "title": f"{t.vehicle} into {t.barrier}",
        "source": _cite(data, t.source),
        "inputs": {
            "restitution": t.restitution,
            "impulse_ratio_pct": p["impulse_ratio_pct"],
            "d1_m": t.d1,
            "phi_deg": p["phi_deg"],
            "gamma_deg": p["gamma_deg"],
            **_speeds(t.speed, "speed"),
            "mass_kg": data.barrier_mass,
            "yaw_inertia_kg_m2": data.barrier_yaw_inertia,
            "mass_properties": (
                "published" if t.vehicle == data.barrier_mass_vehicle else "assumed"
            )
            + f": {data.barrier_mass_vehicle}'s (the only ones published)",
            "poi_m": list(poi),
            "contact_plane_angle_deg": deg(plane),
        },
        "published": published,
        "crashviz": variants,
        "deviation": deviation,
    }


def _vehicle_result(res: ImpactResult, friction: float) -> dict:
    t, n = res.impulse_tn
    vehicles = []
    for i in range(2):
        dw = res.delta_omega[i]
        vehicles.append(
            {
                **_speeds(res.delta_v_abs[i]),
                "yaw_rate_change_deg_s": abs(deg(dw)),
                "yaw_rate_change_ccw_deg_s": deg(dw),
            }
        )
    return {
        "friction": friction if math.isfinite(friction) else None,
        "sliding": res.sliding,
        "separating": res.separating,
        "impulse_ratio": t / n if n else None,
        "critical_ratio_ks": _ks_critical_ratio(res) if not res.separating else None,
        "critical_ratio_brach": brach_critical_ratio(res) if not res.separating else None,
        "impulse_n_s": list(res.impulse),
        "vehicles": vehicles,
    }


def _vehicle_deviation(c: dict, published: dict) -> dict:
    return {
        "vehicles": [
            {
                "delta_v_kmh": cv["delta_v_kmh"] - pv["delta_v_kmh"],
                "delta_v_m_s": cv["delta_v_m_s"] - pv["delta_v_m_s"],
                "delta_v_mph": cv["delta_v_mph"] - pv["delta_v_mph"],
                "yaw_rate_change_deg_s": cv["yaw_rate_change_deg_s"] - pv["yaw_rate_change_deg_s"],
            }
            for cv, pv in zip(c["vehicles"], published["vehicles"], strict=True)
        ]
    }


def _geometric(t: VehicleTest, v1: VehicleState, v2: VehicleState, poi, plane) -> dict:
    outlines = [
        outline_world(s.length, s.width, s.cog_to_front, st.position[0], st.position[1], st.heading)
        for s, st in zip(t.vehicles, (v1, v2), strict=True)
    ]
    g = geometric_contact(outlines[0], outlines[1])
    out: dict[str, Any] = {
        "outlines": "rectangles: length x width, front at CoG-front axle + front overhang",
        "contact": g.contact,
        "overlap_area_m2": g.overlap_area,
        "rule": g.case,
        "published_poi_m": list(poi),
        "published_normal_deg": deg(t.normal),
    }
    if g.poi is None or g.contact_plane_angle is None:
        out.update(
            poi_m=None,
            poi_distance_m=None,
            normal_deg=None,
            plane_angle_difference_deg=None,
            full=None,
            critical_ratio=None,
            note="the undeformed outlines do not overlap at the published configuration: "
            "the geometric rule gives no POI",
        )
        return out
    # the rule's normal in the published (SAE, clockwise) sense, as the line direction nearest
    # to the published normal (a normal and its opposite are the same plane)
    diff = _angle_diff_deg(deg(-(g.contact_plane_angle + 0.5 * math.pi)), deg(t.normal))
    out.update(
        poi_m=list(g.poi),
        poi_distance_m=math.hypot(g.poi[0] - poi[0], g.poi[1] - poi[1]),
        normal_deg=deg(t.normal) + diff,
        plane_angle_difference_deg=diff,
        note="undeformed outlines at the published (crushed) impact configuration: they overlap "
        "by the crush, and the rule's POI is the centroid of that overlap",
    )
    full = _run(v1, v2, g.poi, g.contact_plane_angle, t.restitution, math.inf)
    out["full"] = _vehicle_result(full, math.inf)
    # the analysts' method at the rule's configuration: friction = Brach's critical ratio there
    # (the published ratio belongs to the published plane)
    mu = abs(brach_critical_ratio(full)) if not full.separating else 0.0
    res = _run(v1, v2, g.poi, g.contact_plane_angle, t.restitution, mu)
    out["critical_ratio"] = _vehicle_result(res, mu)
    return out


def _vehicle_row(t: VehicleTest, data: CrashTests, friction: float) -> dict:
    v1, v2, poi, plane = _vehicle_states(t)
    p = t.published
    published = {
        "measured": False,
        "critical_impulse_ratio": t.critical_impulse_ratio,
        "restitution": t.restitution,
        "vehicles": [
            {
                "name": t.vehicles[i].name,
                **_speeds(_si("delta_v_mph", p["delta_v_mph"][i])),
                "yaw_rate_change_deg_s": p["yaw_rate_change_deg_s"][i],
            }
            for i in range(2)
        ],
    }
    variants: dict[str, Any] = {}
    for name, mu in (("full", math.inf), ("critical_ratio", abs(t.critical_impulse_ratio))):
        variants[name] = _vehicle_result(_run(v1, v2, poi, plane, t.restitution, mu), mu)
    # crashviz's own friction limit: the published critical impulse ratio is not read
    variants["prediction"] = _vehicle_result(
        _run(v1, v2, poi, plane, t.restitution, friction), friction
    )
    geo = _geometric(t, v1, v2, poi, plane)
    variants["geometric"] = geo
    deviation: dict[str, Any] = {
        name: _vehicle_deviation(variants[name], published)
        for name in ("full", "critical_ratio", "prediction")
    }
    for name in ("full", "critical_ratio"):
        deviation[f"geometric_{name}"] = (
            _vehicle_deviation(geo[name], published) if geo[name] is not None else None
        )
    deviation["poi_distance_m"] = geo["poi_distance_m"]
    deviation["plane_angle_difference_deg"] = geo["plane_angle_difference_deg"]
    return {
        "test": t.id,
        "kind": "vehicle",
        "title": f"NHTSA {t.id}: {t.vehicles[0].name} / {t.vehicles[1].name}",
        "source": _cite(data, t.source),
        "inputs": {
            "restitution": t.restitution,
            "critical_impulse_ratio": t.critical_impulse_ratio,
            "normal_deg": p["normal_deg"],
            "contact_plane_angle_deg": deg(plane),
            "poi_m": list(poi),
            "vehicles": [
                {
                    "name": spec.name,
                    "mass_kg": spec.mass,
                    "yaw_inertia_kg_m2": spec.yaw_inertia,
                    "position_m": list(st.position),
                    "heading_deg": deg(st.heading),
                    **_speeds(t.speed[i], "speed"),
                }
                for i, (spec, st) in enumerate(zip(t.vehicles, (v1, v2), strict=True))
            ],
        },
        "published": published,
        "crashviz": variants,
        "deviation": deviation,
    }


def _cite(data: CrashTests, key: str) -> str:
    s = data.sources[key]
    return f"{s.citation}; transcribed in {s.transcription}"


def run_validation(
    data: CrashTests | None = None, friction: float = PREDICTION_FRICTION
) -> list[dict]:
    """Every test of the validation set through crashviz's impact model: one JSON-ready dict per
    test (21 barrier tests, then 4 vehicle tests), a few milliseconds in all.

    ``friction`` [-] (>= 0, ``inf`` = no limit) is the inter-vehicle friction of the
    ``prediction`` variant (:data:`ROWS`); no other variant depends on it.

    Row keys: ``test`` (id), ``kind`` (``"barrier"`` | ``"vehicle"``), ``title``, ``source``
    (citation and transcription), ``inputs`` (the set-up, SI plus published units),
    ``published``, ``crashviz`` (one block per variant) and ``deviation`` (crashviz minus
    published, per variant). Key names carry their unit (``_m_s``, ``_kmh``, ``_mph``, ``_fps``,
    ``_deg_s``, ``_deg``, ``_m``, ``_m2``, ``_kg``, ``_kg_m2``, ``_n_s``); the full list is in
    docs/validation.md. Barrier delta-v components are unsigned (x rearward, y lateral) as the
    published ones; ``delta_v_vector_m_s`` and ``yaw_rate_change_ccw_deg_s`` are crashviz's
    signed values (x forward, y left, counter-clockwise).
    """
    data = load_crash_tests() if data is None else data
    if not friction >= 0.0:
        raise InputError([Problem("friction", f"must be >= 0, got {friction!r}")])
    rows = [_barrier_row(t, data, friction) for t in data.barrier]
    rows += [_vehicle_row(t, data, friction) for t in data.vehicle_tests]
    return rows


# --------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------


def _stats(values: list[float]) -> dict[str, float | int | None]:
    a = np.abs(np.asarray(values, dtype=float))
    if a.size == 0:
        return {"n": 0, "mean_abs": None, "max_abs": None}
    return {"n": int(a.size), "mean_abs": float(a.mean()), "max_abs": float(a.max())}


_BARRIER_VARIANTS = ("ks_critical", "brach_critical", "prediction")
_VEHICLE_VARIANTS = (
    "full",
    "critical_ratio",
    "geometric_full",
    "geometric_critical_ratio",
    "prediction",
)
_TARGETS = {
    "barrier": "measured delta-v (IIHS, SAE 2019-01-0418)",
    "vehicle": "the analysts' impact-mechanics delta-v (NHTSA, SAE 2006-01-0908; not measured)",
}


def validation_summary(rows: list[dict]) -> dict:
    """Mean and max absolute deviations per kind and variant, and the two headline rows.

    ``{"barrier": {variant: {quantity: {"n", "mean_abs", "max_abs"}}}, "vehicle": {variant:
    {...}}, "geometric_poi": {"poi_distance_m": {...}, "plane_angle_difference_deg": {...}},
    "rerun": {...}, "prediction": {...}}``. Barrier quantities: ``delta_v_kmh`` and
    ``delta_v_m_s`` (against hypot(dvx, dvy)), ``delta_v_listed_kmh`` (against the listed dv),
    ``delta_v_x_kmh``, ``delta_v_y_kmh``, ``yaw_rate_change_deg_s``; vehicle quantities (over
    both vehicles of every test): ``delta_v_kmh``, ``delta_v_m_s``, ``delta_v_mph``,
    ``yaw_rate_change_deg_s``.

    ``rerun`` and ``prediction`` are :data:`ROWS` with, per group (``"barrier"``,
    ``"vehicle"``), the ``variant``, the ``target`` compared with and the statistics of
    ``delta_v_kmh``, ``delta_v_m_s`` and ``yaw_rate_change_deg_s`` (the variant's, above);
    ``prediction`` also has the ``friction`` of its runs (null: no limit, as in the rows). The groups are not pooled: one is
    compared with measurements, the other with a model's results.
    """
    out: dict[str, Any] = {"barrier": {}, "vehicle": {}, "geometric_poi": {}}
    bars = [r for r in rows if r["kind"] == "barrier"]
    for variant in _BARRIER_VARIANTS:
        devs = [r["deviation"][variant] for r in bars]
        out["barrier"][variant] = {
            q: _stats([d[q] for d in devs])
            for q in (
                "delta_v_kmh",
                "delta_v_m_s",
                "delta_v_listed_kmh",
                "delta_v_x_kmh",
                "delta_v_y_kmh",
                "yaw_rate_change_deg_s",
            )
        }
    vehs = [r for r in rows if r["kind"] == "vehicle"]
    for variant in _VEHICLE_VARIANTS:
        per = [
            v for r in vehs if r["deviation"][variant] for v in r["deviation"][variant]["vehicles"]
        ]
        out["vehicle"][variant] = {
            q: _stats([v[q] for v in per])
            for q in ("delta_v_kmh", "delta_v_m_s", "delta_v_mph", "yaw_rate_change_deg_s")
        }
    frictions = {r["crashviz"]["prediction"]["friction"] for r in rows}
    for key, spec in ROWS.items():
        block: dict[str, Any] = {k: v for k, v in spec.items() if k != "variants"}
        if key == "prediction":
            block["friction"] = frictions.pop() if len(frictions) == 1 else None
        for kind, group in (("barrier", bars), ("vehicle", vehs)):
            if not group:
                continue
            variant = spec["variants"][kind]
            block[kind] = {
                "variant": variant,
                "target": _TARGETS[kind],
                **{
                    q: out[kind][variant][q]
                    for q in ("delta_v_kmh", "delta_v_m_s", "yaw_rate_change_deg_s")
                },
            }
        out[key] = block
    for q in ("poi_distance_m", "plane_angle_difference_deg"):
        out["geometric_poi"][q] = _stats(
            [r["deviation"][q] for r in vehs if r["deviation"][q] is not None]
        )
    return out


# --------------------------------------------------------------------------------------------
# The frame inference, checked
# --------------------------------------------------------------------------------------------


def sign_convention_check(data: CrashTests | None = None) -> list[dict]:
    """The NHTSA tests under every reading of the senses of theta, heading and normal.

    Reading all three in one sense (+1, +1, +1; its mirror image -1, -1, -1 gives the same
    magnitudes) is the one the data file states. For each reading and test: whether the contact
    approaches, Brach's critical ratio of that configuration (to compare with the published
    one) and the delta-v [mph] with friction = |published critical ratio|. A reading that mixes
    senses gives a separating contact or ratios and delta-v far from the published ones
    (tests/test_validation.py checks it; docs/validation.md lists it).
    """
    data = load_crash_tests() if data is None else data
    out = []
    for signs in ((1.0, 1.0, 1.0), (1.0, 1.0, -1.0), (1.0, -1.0, 1.0), (-1.0, 1.0, 1.0)):
        for t in data.vehicle_tests:
            v1, v2, poi, plane = _vehicle_states(t, signs)
            full = _run(v1, v2, poi, plane, t.restitution, math.inf)
            row: dict[str, Any] = {
                "signs": list(signs),
                "test": t.id,
                "separating": full.separating,
                "published_critical_ratio": t.critical_impulse_ratio,
                "critical_ratio_brach": None,
                "delta_v_mph": None,
            }
            if not full.separating:
                res = _run(v1, v2, poi, plane, t.restitution, abs(t.critical_impulse_ratio))
                row["critical_ratio_brach"] = brach_critical_ratio(full)
                row["delta_v_mph"] = [float(ms_to_mph(x)) for x in res.delta_v_abs]
            out.append(row)
    return out


# --------------------------------------------------------------------------------------------
# Text
# --------------------------------------------------------------------------------------------


def _f(x: float | None, spec: str = "6.1f") -> str:
    return "-" if x is None else format(x, spec)


def _mu(friction: float | None) -> str:
    """A friction of the JSON (null = no limit) as text."""
    return "no limit" if friction is None else format(friction, "g")


def _deviation_cells(g: dict) -> tuple[str, str, str]:
    """A group's mean / max |deviation| as printed: delta-v in km/h and m/s, yaw rate in deg/s."""
    kmh, ms, dw = g["delta_v_kmh"], g["delta_v_m_s"], g["yaw_rate_change_deg_s"]
    return (
        f"{_f(kmh['mean_abs'], '.1f')} / {_f(kmh['max_abs'], '.1f')}",
        f"{_f(ms['mean_abs'], '.2f')} / {_f(ms['max_abs'], '.2f')}",
        f"{_f(dw['mean_abs'], '.1f')} / {_f(dw['max_abs'], '.1f')}",
    )


def _deviation_groups(row: dict):
    """``(kind, group, cells)`` for each group ("barrier", "vehicle") a summary row holds, the
    cells as :func:`_deviation_cells` prints them (the text and the markdown rows share this)."""
    for kind in ("barrier", "vehicle"):
        g = row.get(kind)
        if g is not None:
            yield kind, g, _deviation_cells(g)


def _headline_lines(summary: dict) -> list[str]:
    """The two rows of :data:`ROWS`: what each uses, then mean / max |deviation| per group."""
    lines: list[str] = []
    for n, key in enumerate(("rerun", "prediction")):
        b = summary[key]
        mu = f" (friction {_mu(b.get('friction'))})" if key == "prediction" else ""
        lines.append(f"({'ab'[n]}) {b['label']}{mu}: {b['means']}")
        lines.append("    from the publication: " + "; ".join(b["from_publication"]))
        lines.append("    from crashviz: " + "; ".join(b["from_crashviz"]))
        if b.get("not_used"):
            lines.append("    not used: " + "; ".join(b["not_used"]))
        for kind, g, (kmh, ms, dw) in _deviation_groups(b):
            lines.append(
                f"    {kind:7} ({g['variant']}) vs {g['target']}: dv {kmh} km/h = {ms} m/s, "
                f"dw {dw} deg/s (mean / max, n = {g['delta_v_kmh']['n']})"
            )
    return [*lines, ""]


def format_table(rows: list[dict], summary: dict | None = None) -> str:
    """The readable text of ``crashviz validation``: one block per test, then the summary."""
    summary = validation_summary(rows) if summary is None else summary
    lines: list[str] = []
    bars = [r for r in rows if r["kind"] == "barrier"]
    vehs = [r for r in rows if r["kind"] == "vehicle"]
    if bars:
        lines += [
            "A. IIHS small-overlap barrier tests: MEASURED delta-v (Beauchamp et al., SAE 2019-01-0418)",
            "   crashviz: fixed barrier, the Ford Fusion's mass properties for every vehicle;",
            "   ks = mu % of the Kudlich-Slibar critical ratio, brach = mu % of Brach's critical ratio",
            "   (both the published mu %); pred = friction mu (crashviz's, mu % not read)",
            "   delta-v in km/h (|dvx| rearward, |dvy| lateral, dv), yaw-rate change |dw| in deg/s;",
            "   published dv: listed / hypot(dvx, dvy)",
            "",
            f"{'test':8} {'COR':>5} {'mu%':>5} {'':6} {'dvx':>6} {'dvy':>6} {'dv':>13} {'dw':>6}"
            f"   {'deviation dv':>12} {'dw':>6}",
        ]
        for r in bars:
            p = r["published"]
            i = r["inputs"]
            lines.append(
                f"{r['test']:8} {i['restitution']:5.3f} {i['impulse_ratio_pct']:5.1f} {'meas.':6} "
                f"{p['delta_v_x_kmh']:6.1f} {p['delta_v_y_kmh']:6.1f} "
                f"{p['delta_v_kmh']:6.1f}/{p['delta_v_hypot_kmh']:<6.1f} "
                f"{p['yaw_rate_change_deg_s']:6.1f}"
            )
            for v, label in (
                ("ks_critical", "ks"),
                ("brach_critical", "brach"),
                ("prediction", "pred"),
            ):
                c = r["crashviz"][v]
                d = r["deviation"][v]
                lines.append(
                    f"{'':20} {label:6} {c['delta_v_x_kmh']:6.1f} {c['delta_v_y_kmh']:6.1f} "
                    f"{c['delta_v_kmh']:13.1f} {c['yaw_rate_change_deg_s']:6.1f}"
                    f"   {d['delta_v_kmh']:+12.1f} {d['yaw_rate_change_deg_s']:+6.1f}"
                )
        lines.append("")
    if vehs:
        lines += [
            "B. NHTSA vehicle-to-vehicle tests: the analysts' impact-mechanics results (Rose et al., SAE 2006-01-0908)",
            "   published = planar impact mechanics with the impulse ratio at its critical value (not measured);",
            "   full = crashviz full impact; crit = friction |published critical ratio|;",
            "   pred = friction mu (crashviz's, the published ratio not read);",
            "   geo = the geometric rule's POI and plane on the undeformed outlines (full / crit)",
            "   delta-v in km/h, |yaw-rate change| in deg/s, per vehicle 1 / vehicle 2",
            "",
            f"{'test':6} {'':10} {'dv1':>6} {'dw1':>6} {'dv2':>6} {'dw2':>6}"
            f"   {'dev dv1':>7} {'dw1':>6} {'dv2':>6} {'dw2':>6}",
        ]
        for r in vehs:
            pv = r["published"]["vehicles"]
            lines.append(
                f"{r['test']:6} {'published':10} {pv[0]['delta_v_kmh']:6.1f} "
                f"{pv[0]['yaw_rate_change_deg_s']:6.1f} {pv[1]['delta_v_kmh']:6.1f} "
                f"{pv[1]['yaw_rate_change_deg_s']:6.1f}"
            )
            geo = r["crashviz"]["geometric"]
            blocks = (
                ("full", r["crashviz"]["full"], r["deviation"]["full"]),
                ("crit", r["crashviz"]["critical_ratio"], r["deviation"]["critical_ratio"]),
                ("pred", r["crashviz"]["prediction"], r["deviation"]["prediction"]),
                ("geo full", geo["full"], r["deviation"]["geometric_full"]),
                ("geo crit", geo["critical_ratio"], r["deviation"]["geometric_critical_ratio"]),
            )
            for label, c, d in blocks:
                if c is None:
                    lines.append(f"{'':6} {label:10} (no POI: {geo['note']})")
                    continue
                cv, dv = c["vehicles"], d["vehicles"]
                lines.append(
                    f"{'':6} {label:10} {cv[0]['delta_v_kmh']:6.1f} {cv[0]['yaw_rate_change_deg_s']:6.1f} "
                    f"{cv[1]['delta_v_kmh']:6.1f} {cv[1]['yaw_rate_change_deg_s']:6.1f}"
                    f"   {dv[0]['delta_v_kmh']:+7.1f} {dv[0]['yaw_rate_change_deg_s']:+6.1f} "
                    f"{dv[1]['delta_v_kmh']:+6.1f} {dv[1]['yaw_rate_change_deg_s']:+6.1f}"
                    + ("  (sliding)" if c["sliding"] else "")
                )
            if geo["poi_m"] is not None:
                lines.append(
                    f"{'':6} geometric POI {_f(geo['poi_distance_m'], '.2f')} m from the analysts' impact "
                    f"centre, normal {geo['normal_deg']:.1f} deg vs published {geo['published_normal_deg']:.1f} deg "
                    f"({geo['plane_angle_difference_deg']:+.1f}), overlap {geo['overlap_area_m2']:.2f} m^2"
                )
        lines.append("")
    lines += _headline_lines(summary)
    lines.append("Summary: mean / max absolute deviation")
    for variant, qs in summary["barrier"].items():
        lines.append(
            f"  barrier {variant:24} dv {_f(qs['delta_v_kmh']['mean_abs'], '.1f')} / "
            f"{_f(qs['delta_v_kmh']['max_abs'], '.1f')} km/h, dw "
            f"{_f(qs['yaw_rate_change_deg_s']['mean_abs'], '.1f')} / "
            f"{_f(qs['yaw_rate_change_deg_s']['max_abs'], '.1f')} deg/s  (n = {qs['delta_v_kmh']['n']})"
        )
    for variant, qs in summary["vehicle"].items():
        lines.append(
            f"  vehicle {variant:24} dv {_f(qs['delta_v_kmh']['mean_abs'], '.1f')} / "
            f"{_f(qs['delta_v_kmh']['max_abs'], '.1f')} km/h, dw "
            f"{_f(qs['yaw_rate_change_deg_s']['mean_abs'], '.1f')} / "
            f"{_f(qs['yaw_rate_change_deg_s']['max_abs'], '.1f')} deg/s  (n = {qs['delta_v_kmh']['n']})"
        )
    g = summary["geometric_poi"]
    if g["poi_distance_m"]["n"]:
        lines.append(
            f"  geometric POI vs impact centre: {g['poi_distance_m']['mean_abs']:.2f} / "
            f"{g['poi_distance_m']['max_abs']:.2f} m, plane "
            f"{g['plane_angle_difference_deg']['mean_abs']:.1f} / "
            f"{g['plane_angle_difference_deg']['max_abs']:.1f} deg"
        )
    return "\n".join(lines)


def markdown_tables(rows: list[dict], summary: dict | None = None) -> str:
    """The deviation tables of docs/validation.md (``crashviz validation --markdown``).

    Deviations are crashviz minus published: delta-v in km/h, yaw-rate change in deg/s.
    """
    summary = validation_summary(rows) if summary is None else summary
    out = ["The two rows (mean / max absolute deviation):", ""]
    out += [
        "| row | friction | group | compared with | n | dv km/h | dv m/s | dw deg/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key in ("rerun", "prediction"):
        b = summary[key]
        mu = "published impulse ratio" if key == "rerun" else _mu(b.get("friction"))
        for kind, g, (kmh, ms, dw) in _deviation_groups(b):
            out.append(
                f"| {b['label']} | {mu} | {kind} ({g['variant']}) | {g['target']} "
                f"| {g['delta_v_kmh']['n']} | {kmh} | {ms} | {dw} |"
            )
    out += [
        "",
        "Barrier tests (published = measured; dv against hypot(dvx, dvy), dv listed = against "
        "the listed dv):",
        "",
        "| test | COR | mu % | measured dv km/h | dw deg/s | ks: dv dev | ks: dw dev "
        "| brach: dv dev | brach: dv listed dev | brach: dw dev | pred: dv dev | pred: dw dev |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["kind"] != "barrier":
            continue
        i, p, d = r["inputs"], r["published"], r["deviation"]
        ks, br, pr = d["ks_critical"], d["brach_critical"], d["prediction"]
        out.append(
            f"| {r['test']} | {i['restitution']:.3f} | {i['impulse_ratio_pct']:.1f} "
            f"| {p['delta_v_hypot_kmh']:.1f} | {p['yaw_rate_change_deg_s']:.1f} "
            f"| {ks['delta_v_kmh']:+.1f} | {ks['yaw_rate_change_deg_s']:+.1f} "
            f"| {br['delta_v_kmh']:+.1f} | {br['delta_v_listed_kmh']:+.1f} "
            f"| {br['yaw_rate_change_deg_s']:+.1f} "
            f"| {pr['delta_v_kmh']:+.1f} | {pr['yaw_rate_change_deg_s']:+.1f} |"
        )
    out += [
        "",
        "Vehicle-to-vehicle tests (published = the analysts' impact mechanics; per vehicle 1 / 2):",
        "",
        "| test | published dv km/h | published dw deg/s | full: dv dev | full: dw dev "
        "| crit: dv dev | crit: dw dev | geo full: dv dev | geo full: dw dev "
        "| geo crit: dv dev | geo crit: dw dev | pred: dv dev | pred: dw dev "
        "| POI distance m | plane diff deg |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def pair(d: dict | None, q: str) -> str:
        if d is None:
            return "-"
        a, b = (v[q] for v in d["vehicles"])
        return f"{a:+.1f} / {b:+.1f}"

    for r in rows:
        if r["kind"] != "vehicle":
            continue
        pv, d = r["published"]["vehicles"], r["deviation"]
        out.append(
            f"| {r['test']} | {pv[0]['delta_v_kmh']:.1f} / {pv[1]['delta_v_kmh']:.1f} "
            f"| {pv[0]['yaw_rate_change_deg_s']:.0f} / {pv[1]['yaw_rate_change_deg_s']:.0f} "
            + " ".join(
                f"| {pair(d[v], 'delta_v_kmh')} | {pair(d[v], 'yaw_rate_change_deg_s')}"
                for v in (
                    "full",
                    "critical_ratio",
                    "geometric_full",
                    "geometric_critical_ratio",
                    "prediction",
                )
            )
            + f" | {_f(d['poi_distance_m'], '.2f')} | {_f(d['plane_angle_difference_deg'], '+.1f')} |"
        )
    out += [
        "",
        "Summary (mean / max absolute deviation):",
        "",
        "| kind | variant | n | dv km/h | dw deg/s |",
        "|---|---|---|---|---|",
    ]
    for kind in ("barrier", "vehicle"):
        for variant, qs in summary[kind].items():
            dv, dw = qs["delta_v_kmh"], qs["yaw_rate_change_deg_s"]
            out.append(
                f"| {kind} | {variant} | {dv['n']} | {_f(dv['mean_abs'], '.1f')} / "
                f"{_f(dv['max_abs'], '.1f')} | {_f(dw['mean_abs'], '.1f')} / "
                f"{_f(dw['max_abs'], '.1f')} |"
            )
    g = summary["geometric_poi"]
    if g["poi_distance_m"]["n"]:
        out += [
            "",
            f"Geometric POI to the analysts' impact centre: {g['poi_distance_m']['mean_abs']:.2f} / "
            f"{g['poi_distance_m']['max_abs']:.2f} m (mean / max); plane angle "
            f"{g['plane_angle_difference_deg']['mean_abs']:.1f} / "
            f"{g['plane_angle_difference_deg']['max_abs']:.1f} deg.",
        ]
    return "\n".join(out)
