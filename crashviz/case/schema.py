"""Case files: schema, loading, saving and validation (TOML by hand, JSON by machine, one schema).

A case is one two-vehicle junction collision as a reconstruction would describe it:

- ``vehicles``: the two vehicles' parameters (SI: kg, kg m^2, m);
- ``collision``: the *collision configuration*, i.e. the poses at which the impact is evaluated
  (first contact plus the penetration time), the CoG velocities and yaw rates at first contact,
  restitution, inter-vehicle friction, road friction, and the contact rule (the reconstruction's
  own POI and contact plane when it placed them by hand, or ``rule = "geometric"``);
- ``precrash``: for each vehicle a path and a speed profile (:mod:`crashviz.sim.motion`) that lead
  exactly to the collision configuration; t = 0 is the start of the pre-crash motion and first
  contact happens at ``collision.first_contact_time >= 5 s``;
- ``occluders`` (static polygons that block the sensor's sight), ``road`` (drawing only) and an
  optional free ``simulation`` table read by the forward simulation.

Units (schema docs in docs/cases.md): positions and lengths m, angles rad (counter-clockwise from
+x), speeds m/s, yaw rates rad/s, accelerations m/s^2, times s, masses kg, inertias kg m^2.

Every problem is reported as ``<file>: <field path>: <rule>`` (:class:`crashviz.core.errors.Problem`),
e.g. ``my_case.toml: vehicles[0].mass: must be > 0``; :func:`validate_file` lists all problems it
finds (structure first; the semantic rules run once the structure is sound).

This module is the schema: data and field rules, no physics. The loaders here check the schema
(``rules=schema_problems``); :mod:`crashviz.case.tools` has the same loaders with the full
validation (the pre-crash motion must lead to the collision configuration, the ``[simulation]``
table must be one the simulation reads): use those to load a case for analysis.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Iterable
from pathlib import Path as FsPath
from typing import Any, Literal

import msgspec
import msgspec.inspect as mi
import numpy as np
import shapely

from crashviz.core.errors import InputError, Problem
from crashviz.core.formats import FORMATS, Format, decode_table, format_of, toml_dumps
from crashviz.core.params import PENETRATION_TIME
from crashviz.core.resources import library_dir
from crashviz.model.vehicle import Vehicle, outline_world
from crashviz.sim.motion import (
    ArcSegment,
    ClothoidSegment,
    CornerSegment,
    PathSpec,
    SpeedSpec,
    VehicleMotion,
)

__all__ = [
    "Case",
    "CaseError",
    "Collision",
    "CollisionVehicle",
    "Contact",
    "Occluder",
    "Precrash",
    "Problem",
    "Road",
    "RoadLine",
    "Rules",
    "Vehicle",
    "DEFAULT_CASE_ID",
    "case_files",
    "convert_case",
    "default_case_path",
    "dumps_case",
    "library_dir",
    "load_case",
    "load_cases",
    "loads_case",
    "parse_case",
    "physics_ready",
    "save_case",
    "schema_problems",
    "structure_problems",
    "toml_dumps",
    "validate_file",
    "validate_paths",
]

SCHEMA_VERSION = 1

DEFAULT_CASE_ID = "15_scp_farside_obstructed_slide_manual"
"""The case ``crashviz view`` opens without an argument (cases/README.md says why)."""

MIN_PRECRASH = (
    5.0  # s of pre-crash motion before first contact (paper: simulations start 5 s before)
)


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


class RestPose(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A rest position recorded at the scene: CoG ``position`` [m] and ``heading`` [rad]."""

    position: tuple[float, float]
    heading: float


class CollisionVehicle(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One vehicle in the collision configuration: CoG ``position`` [m], ``heading`` [rad], CoG
    ``velocity`` [m/s] (ground frame) and ``yaw_rate`` [rad/s] at first contact; optionally the
    ``rest`` pose recorded at the scene (what a reconstruction's run-out should end in)."""

    position: tuple[float, float]
    heading: float
    velocity: tuple[float, float]
    yaw_rate: float = 0.0
    rest: RestPose | None = None


class Contact(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Point of impact and contact plane.

    ``rule = "manual"``: the reconstruction placed ``poi`` [m] and ``contact_plane_angle`` [rad]
    by hand (both required). ``rule = "geometric"``: both are computed from the outlines at the
    collision configuration (crashviz.model.contact) and must be omitted.
    """

    rule: Literal["manual", "geometric"]
    poi: tuple[float, float] | None = None
    contact_plane_angle: float | None = None


WheelName = Literal["locked", "rolling", "braked"]


class RunOutSetting(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The wheels of one vehicle after the impact (``[[collision.runout]]``, one per vehicle).

    ``wheels``: ``"pre-crash"`` (default: braked at the deceleration the driver or the system
    commanded at the impact, else rolling until the driver brakes after the post-crash reaction
    time), one state for all four wheels, or a list of four
    ``[front-left, front-right, rear-left, rear-right]`` (:mod:`crashviz.sim.runout`).
    ``deceleration`` [m/s^2]: what braked wheels ask for (required with ``"braked"``).
    """

    wheels: Literal["pre-crash", "locked", "rolling", "braked"] | list[WheelName] = "pre-crash"
    deceleration: float | None = None


class Collision(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The collision configuration (first contact + penetration) and the impact parameters.

    ``time`` [s] = ``first_contact_time`` + ``penetration_time`` on the case time axis;
    ``restitution`` [-] in [0, 1], ``friction`` [-] between the vehicles, ``road_friction`` [-]
    between tyres and road.
    """

    time: float
    first_contact_time: float
    penetration_time: float = PENETRATION_TIME
    restitution: float
    friction: float
    road_friction: float
    contact: Contact
    vehicles: list[CollisionVehicle]
    runout: list[RunOutSetting] | None = None


class Precrash(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Pre-crash motion of one vehicle: its CoG path and its speed profile from t = 0."""

    path: PathSpec
    speed: SpeedSpec

    def motion(self) -> VehicleMotion:
        """The analytic motion evaluator (see :class:`crashviz.sim.motion.VehicleMotion`)."""
        return VehicleMotion.from_specs(self.path, self.speed)


class Occluder(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A static object that blocks sight: a simple polygon ``[[x, y], ...]`` [m] (>= 3 points)."""

    name: str
    kind: Literal["building", "parked_vehicle", "wall", "vegetation", "other"] = "other"
    polygon: list[tuple[float, float]]


class RoadLine(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A polyline for drawing the road ``[[x, y], ...]`` [m] (>= 2 points)."""

    kind: Literal["kerb", "lane_edge", "centre_line", "lane_divider", "stop_line", "other"]
    points: list[tuple[float, float]]
    name: str = ""


class Road(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Road geometry for drawing only (never used by the physics)."""

    lane_width: float | None = None
    lines: list[RoadLine] = msgspec.field(default_factory=list)


class Case(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One junction collision case. See the module docstring and docs/cases.md."""

    schema: int = SCHEMA_VERSION
    id: str
    title: str
    description: str = ""
    family: Literal["tap", "scp", "other"] = "other"
    provenance: dict[str, str] = msgspec.field(default_factory=dict)
    vehicles: list[Vehicle]
    collision: Collision
    precrash: list[Precrash]
    occluders: list[Occluder] = msgspec.field(default_factory=list)
    road: Road | None = None
    simulation: dict[str, Any] | None = None

    def motion(self, i: int) -> VehicleMotion:
        """Pre-crash motion evaluator of vehicle ``i``."""
        return self.precrash[i].motion()

    def motions(self) -> tuple[VehicleMotion, VehicleMotion]:
        return self.precrash[0].motion(), self.precrash[1].motion()

    def outline(self, i: int, x, y, heading) -> np.ndarray:
        """Outline corners [m] of vehicle ``i`` at the given pose(s), shape (..., 4, 2)."""
        v = self.vehicles[i]
        return outline_world(v.length, v.width, v.cog_to_front, x, y, heading)


class CaseError(InputError):
    """A case file breaks the schema or a rule; ``problems`` lists every :class:`Problem` found
    (the one input error type, :class:`crashviz.core.errors.InputError`, named for cases)."""


# --------------------------------------------------------------------------------------------
# Library locations
# --------------------------------------------------------------------------------------------


def default_case_path() -> FsPath:
    """Path of the default case (the most instructive one, see cases/README.md)."""
    return library_dir() / f"{DEFAULT_CASE_ID}.toml"


# --------------------------------------------------------------------------------------------
# Structural checking with every problem listed
# --------------------------------------------------------------------------------------------
#
# The decoded file (builtins) is walked along msgspec's type information of :class:`Case`, so
# every problem's field path comes from the walk itself (msgspec alone stops at the first
# problem, and its messages would have to be parsed for the path).


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _type_name(t: mi.Type) -> str:
    """The JSON-ish name of a type, as msgspec's own messages spell it."""
    if isinstance(t, mi.UnionType):
        return " | ".join(_type_name(a) for a in t.types)
    if isinstance(t, mi.LiteralType):
        return _value_name(t.values[0])
    names: list[tuple[type, str]] = [
        (mi.FloatType, "float"),
        (mi.IntType, "int"),
        (mi.StrType, "str"),
        (mi.BoolType, "bool"),
        (mi.NoneType, "null"),
        (mi.ListType, "array"),
        (mi.TupleType, "array"),
        (mi.DictType, "object"),
        (mi.StructType, "object"),
    ]
    return next((n for cls, n in names if isinstance(t, cls)), type(t).__name__)


def _value_name(v: Any) -> str:
    if v is None:
        return "null"
    for cls, n in ((bool, "bool"), (int, "int"), (float, "float"), (str, "str")):
        if isinstance(v, cls):
            return n
    if isinstance(v, list | tuple):
        return "array"
    if isinstance(v, dict):
        return "object"
    return type(v).__name__


def _leaf_ok(raw: Any, t: mi.Type) -> bool:
    if isinstance(t, mi.FloatType):
        return isinstance(raw, int | float) and not isinstance(raw, bool)
    if isinstance(t, mi.IntType):
        return isinstance(raw, int) and not isinstance(raw, bool)
    if isinstance(t, mi.StrType):
        return isinstance(raw, str)
    if isinstance(t, mi.BoolType):
        return isinstance(raw, bool)
    if isinstance(t, mi.NoneType):
        return raw is None
    return isinstance(t, mi.AnyType)


def _check_struct(raw: dict, t: mi.StructType, path: str, out: list[Problem]) -> None:
    names = {f.encode_name for f in t.fields}
    if t.forbid_unknown_fields:
        for key in raw:
            if key not in names and key != t.tag_field:
                out.append(Problem(_join(path, key), "unknown field"))
    for f in t.fields:
        sub = _join(path, f.encode_name)
        if f.encode_name not in raw:
            if f.required:
                out.append(Problem(sub, "missing required field"))
            continue
        _check_structure(raw[f.encode_name], f.type, sub, out)


def _check_union(raw: Any, t: mi.UnionType, path: str, out: list[Problem]) -> bool:
    """Check a union member chosen by the value; False if no member fits its kind."""
    if raw is None and any(isinstance(a, mi.NoneType) for a in t.types):
        return True
    structs = [a for a in t.types if isinstance(a, mi.StructType)]
    if structs and isinstance(raw, dict):
        tag_field = structs[0].tag_field
        if len(structs) > 1 and tag_field is not None:  # tagged union: the tag picks the class
            if tag_field not in raw:
                out.append(Problem(_join(path, tag_field), "missing required field"))
                return True
            match = [s for s in structs if s.tag == raw[tag_field]]
            if not match:
                out.append(Problem(_join(path, tag_field), f"invalid value {raw[tag_field]!r}"))
                return True
            structs = match
        _check_struct(raw, structs[0], path, out)
        return True
    others = [a for a in t.types if not isinstance(a, mi.NoneType)]
    if len(others) == 1 and not isinstance(others[0], mi.StructType):
        before = len(out)
        _check_structure(raw, others[0], path, out)
        # a wrong kind of value names the whole union, as msgspec does ("array | null")
        where = path or "(top level)"
        if (
            len(out) == before + 1
            and out[-1].rule.startswith("expected ")
            and out[-1].path == where
        ):
            out[-1] = Problem(where, _expected(t, raw))
        return True
    for a in others:  # a literal or an array member of the value's kind checks the value
        same_kind = (
            isinstance(a, mi.LiteralType)
            and not isinstance(raw, bool)
            and isinstance(raw, type(a.values[0]))
        ) or (isinstance(a, mi.ListType | mi.TupleType) and isinstance(raw, list | tuple))
        if same_kind:
            _check_structure(raw, a, path, out)
            return True
    return any(_leaf_ok(raw, a) for a in others)


def _expected(t: mi.Type, raw: Any) -> str:
    return f"expected {_type_name(t)}, got {_value_name(raw)}"


def _check_structure(raw: Any, t: mi.Type, path: str, out: list[Problem]) -> None:
    """Append one :class:`Problem` per structural problem of ``raw`` against the type ``t``
    (recursing, so that independent problems in different fields are all reported)."""
    where = path or "(top level)"
    if isinstance(t, mi.UnionType):
        if not _check_union(raw, t, path, out):
            out.append(Problem(where, _expected(t, raw)))
    elif isinstance(t, mi.StructType):
        if isinstance(raw, dict):
            _check_struct(raw, t, path, out)
        else:
            out.append(Problem(where, _expected(t, raw)))
    elif isinstance(t, mi.ListType):
        if isinstance(raw, list):
            for i, v in enumerate(raw):
                _check_structure(v, t.item_type, f"{path}[{i}]", out)
        else:
            out.append(Problem(where, _expected(t, raw)))
    elif isinstance(t, mi.TupleType):
        if not isinstance(raw, list | tuple):
            out.append(Problem(where, _expected(t, raw)))
        elif len(raw) != len(t.item_types):
            out.append(
                Problem(where, f"expected array of length {len(t.item_types)}, got {len(raw)}")
            )
        else:
            for i, (v, it) in enumerate(zip(raw, t.item_types, strict=True)):
                _check_structure(v, it, f"{path}[{i}]", out)
    elif isinstance(t, mi.DictType):
        if isinstance(raw, dict):
            for k, v in raw.items():
                _check_structure(k, t.key_type, path, out)
                _check_structure(v, t.value_type, _join(path, str(k)), out)
        else:
            out.append(Problem(where, _expected(t, raw)))
    elif isinstance(t, mi.LiteralType):
        if raw not in t.values or type(raw) is not type(t.values[0]):
            if isinstance(raw, type(t.values[0])) and not isinstance(raw, bool):
                out.append(Problem(where, f"invalid value {raw!r}"))
            else:
                out.append(Problem(where, _expected(t, raw)))
    elif not _leaf_ok(raw, t):
        out.append(Problem(where, _expected(t, raw)))


@functools.cache
def _case_type_info() -> Any:
    """The schema's type information (computed once: msgspec builds it anew on every call)."""
    return mi.type_info(Case)


def structure_problems(raw: dict[str, Any]) -> list[Problem]:
    """Every structural problem of a decoded case file ([] if msgspec can convert it)."""
    out: list[Problem] = []
    _check_structure(raw, _case_type_info(), "", out)
    return out


def convert_case(raw: dict[str, Any]) -> tuple[Case | None, list[Problem]]:
    """The :class:`Case` of a decoded file, or the structural problems that prevent it."""
    problems = structure_problems(raw)
    if problems:
        return None, problems
    try:
        return msgspec.convert(raw, Case), []
    except msgspec.ValidationError as exc:  # a rule the walk above does not know: say it whole
        return None, [Problem("(top level)", str(exc))]


# --------------------------------------------------------------------------------------------
# Semantic rules of the schema (field values; no physics: see crashviz.case.tools for the rules
# that compare the pre-crash motion with the collision configuration)
# --------------------------------------------------------------------------------------------


def _finite_walk(obj: Any, path: str, out: list[Problem]) -> None:
    if isinstance(obj, float):
        if not math.isfinite(obj):
            out.append(Problem(path, "must be finite"))
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _finite_walk(v, _join(path, k), out)
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _finite_walk(v, f"{path}[{i}]", out)


def _polygon_problems(points: list[tuple[float, float]], path: str, out: list[Problem]) -> None:
    """A simple polygon, convex or not (an L-shaped building is fine): >= 3 distinct vertices,
    no self-intersection, positive area."""
    distinct = len({(float(x), float(y)) for x, y in points})
    if distinct < 3:
        out.append(Problem(path, f"a polygon needs >= 3 distinct vertices, got {distinct}"))
        return
    poly = shapely.Polygon(points)
    if poly.convex_hull.area <= 0.0:
        out.append(Problem(path, "must have a positive area (the vertices lie on one line)"))
    elif not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        if "Self-intersection" in reason:
            at = reason[reason.find("[") + 1 : reason.find("]")].split()
            where = f" (edges meet at ({', '.join(at)}))" if len(at) == 2 else ""
            out.append(Problem(path, f"self-intersecting{where}"))
        else:
            out.append(Problem(path, f"must be a simple polygon ({reason})"))
    elif poly.area <= 0.0:
        out.append(Problem(path, "must have a positive area"))


def _header_problems(case: Case, out: list[Problem]) -> None:
    if case.schema != SCHEMA_VERSION:
        out.append(
            Problem(
                "schema",
                f"unsupported version {case.schema} (this crashviz reads {SCHEMA_VERSION})",
            )
        )
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", case.id):
        out.append(Problem("id", "must be non-empty letters, digits, '_', '-', '.'"))
    if not case.title.strip():
        out.append(Problem("title", "must not be empty"))


def _vehicle_problems(case: Case, out: list[Problem]) -> None:
    if len(case.vehicles) != 2:
        out.append(Problem("vehicles", f"must list exactly 2 vehicles, got {len(case.vehicles)}"))
    for i, v in enumerate(case.vehicles):
        p = f"vehicles[{i}]"
        for name in ("mass", "yaw_inertia", "length", "width", "wheelbase", "cog_to_front"):
            if getattr(v, name) <= 0.0:
                out.append(Problem(f"{p}.{name}", "must be > 0"))
        if v.length > 0 and v.cog_to_front >= v.length:
            out.append(Problem(f"{p}.cog_to_front", f"must be < length ({v.length} m)"))
        if v.length > 0 and v.wheelbase >= v.length:
            out.append(Problem(f"{p}.wheelbase", f"must be < length ({v.length} m)"))
        if v.track is not None and not 0.0 < v.track <= v.width:
            out.append(Problem(f"{p}.track", f"must be > 0 and <= width ({v.width} m)"))
        if v.wheelbase > 0 and v.length > v.wheelbase and 0 < v.cog_to_front < v.length:
            axle = v.cog_to_front_axle
            if axle is None:
                default = v.cog_to_front - 0.5 * (v.length - v.wheelbase)
                if not 0.0 < default < v.wheelbase:
                    out.append(
                        Problem(
                            f"{p}.cog_to_front_axle",
                            f"required: the default (wheelbase centred in the outline) puts "
                            f"the front axle {default:.3f} m ahead of the CoG, outside the "
                            f"wheelbase",
                        )
                    )
            elif not 0.0 < axle < min(v.wheelbase, v.cog_to_front):
                out.append(
                    Problem(
                        f"{p}.cog_to_front_axle",
                        f"must be > 0 and < wheelbase ({v.wheelbase} m) and < cog_to_front",
                    )
                )


def _collision_problems(case: Case, out: list[Problem]) -> None:
    c = case.collision
    if c.penetration_time < 0.0:
        out.append(Problem("collision.penetration_time", "must be >= 0"))
    if c.first_contact_time < MIN_PRECRASH:
        out.append(
            Problem(
                "collision.first_contact_time",
                f"must be >= {MIN_PRECRASH:g} s "
                "(the pre-crash motion starts at t = 0 and must cover at least 5 s)",
            )
        )
    if abs(c.time - (c.first_contact_time + c.penetration_time)) > 1e-9:
        out.append(
            Problem(
                "collision.time",
                "must equal first_contact_time + penetration_time "
                f"(= {c.first_contact_time + c.penetration_time!r} s)",
            )
        )
    if not 0.0 <= c.restitution <= 1.0:
        out.append(Problem("collision.restitution", "must be in [0, 1]"))
    if c.friction < 0.0:
        out.append(Problem("collision.friction", "must be >= 0"))
    if not 0.0 < c.road_friction <= 1.5:
        out.append(Problem("collision.road_friction", "must be in (0, 1.5]"))
    _contact_problems(c.contact, out)
    _runout_problems(c.runout, out)
    if len(c.vehicles) != 2:
        out.append(
            Problem("collision.vehicles", f"must list exactly 2 vehicles, got {len(c.vehicles)}")
        )


def _runout_problems(runout: list[RunOutSetting] | None, out: list[Problem]) -> None:
    if runout is None:
        return
    if len(runout) != 2:
        out.append(Problem("collision.runout", f"must list exactly 2 vehicles, got {len(runout)}"))
    for i, r in enumerate(runout):
        p = f"collision.runout[{i}]"
        if isinstance(r.wheels, list) and len(r.wheels) != 4:
            out.append(Problem(f"{p}.wheels", "must be one state or a list of 4 (FL, FR, RL, RR)"))
        braked = r.wheels == "braked" or (isinstance(r.wheels, list) and "braked" in r.wheels)
        if r.deceleration is not None and not 0.0 <= r.deceleration <= 15.0:
            out.append(Problem(f"{p}.deceleration", "must be in [0, 15] m/s^2"))
        elif braked and r.deceleration is None:
            out.append(Problem(f"{p}.deceleration", "required for braked wheels"))


def _contact_problems(ct: Contact, out: list[Problem]) -> None:
    fields = {"poi": ct.poi, "contact_plane_angle": ct.contact_plane_angle}
    for name, value in fields.items():
        if ct.rule == "manual" and value is None:
            out.append(Problem(f"collision.contact.{name}", 'required when rule = "manual"'))
        elif ct.rule == "geometric" and value is not None:
            out.append(
                Problem(
                    f"collision.contact.{name}",
                    'must be omitted when rule = "geometric" (computed from the outlines)',
                )
            )


def _path_problems(path: PathSpec, p: str, out: list[Problem]) -> bool:
    """Problems of one pre-crash path; True if it can be evaluated."""
    ok = True
    if not path.segments:
        out.append(Problem(f"{p}.segments", "must have at least one segment"))
        ok = False
    for j, seg in enumerate(path.segments):
        sp = f"{p}.segments[{j}]"
        if isinstance(seg, CornerSegment):
            ok &= _corner_problems(path, j, sp, out)
            continue
        if seg.length <= 0.0:
            out.append(Problem(f"{sp}.length", "must be > 0"))
            ok = False
        if isinstance(seg, ArcSegment) and abs(seg.radius) < 0.5:
            out.append(
                Problem(
                    f"{sp}.radius", "must be at least 0.5 m in magnitude (sign = turn direction)"
                )
            )
            ok = False
        if (
            isinstance(seg, ClothoidSegment)
            and max(abs(seg.curvature_start), abs(seg.curvature_end)) > 2.0
        ):
            out.append(Problem(sp, "curvature must be within +-2 1/m (radius >= 0.5 m)"))
            ok = False
    return ok


def _corner_problems(path: PathSpec, j: int, sp: str, out: list[Problem]) -> bool:
    """Problems of the corner ``path.segments[j]``: a turn of less than half a turn, between two
    segments of positive length (a first corner is the start heading, a last one would turn
    only the straight extension, and two in a row are one corner)."""
    seg = path.segments[j]
    assert isinstance(seg, CornerSegment)
    ok = True
    if not abs(seg.angle) < math.pi:  # also catches NaN
        out.append(
            Problem(f"{sp}.angle", "must be finite with |angle| < pi (less than a half turn)")
        )
        ok = False
    if j == 0:
        out.append(Problem(sp, "a path cannot start with a corner: turn its heading instead"))
        ok = False
    elif j == len(path.segments) - 1:
        out.append(Problem(sp, "a path cannot end with a corner: it would turn nothing but the "
                           "straight extension beyond the end"))  # fmt: skip
        ok = False
    elif isinstance(path.segments[j - 1], CornerSegment):
        out.append(Problem(sp, "two corners in a row: merge them into one (add the angles)"))
        ok = False
    return ok


_PHASE_RULES = {
    "constant": (lambda a: a == 0.0, 'must be 0 for kind = "constant"'),
    "accelerate": (lambda a: a > 0.0, 'must be > 0 for kind = "accelerate"'),
    "brake": (lambda a: a < 0.0, 'must be < 0 for kind = "brake" (a deceleration is negative)'),
}


def _speed_problems(speed: SpeedSpec, p: str, out: list[Problem]) -> bool:
    """Problems of one speed profile; True if it can be evaluated."""
    ok = True
    if speed.initial < 0.0:
        out.append(Problem(f"{p}.initial", "must be >= 0"))
        ok = False
    for j, ph in enumerate(speed.phases):
        sp = f"{p}.phases[{j}]"
        if ph.duration <= 0.0:
            out.append(Problem(f"{sp}.duration", "must be > 0"))
            ok = False
        fits, msg = _PHASE_RULES[ph.kind]
        if not fits(ph.acceleration):
            out.append(Problem(f"{sp}.acceleration", msg))
            ok = False
    return ok


def _precrash_problems(case: Case, out: list[Problem]) -> bool:
    """Problems of the pre-crash motion; True if every motion can be evaluated."""
    if len(case.precrash) != 2:
        out.append(Problem("precrash", f"must list exactly 2 vehicles, got {len(case.precrash)}"))
    ok = True
    for i, pc in enumerate(case.precrash):
        ok &= _path_problems(pc.path, f"precrash[{i}].path", out)
        ok &= _speed_problems(pc.speed, f"precrash[{i}].speed", out)
    return ok


def _scenery_problems(case: Case, out: list[Problem]) -> None:
    for i, occ in enumerate(case.occluders):
        _polygon_problems(occ.polygon, f"occluders[{i}].polygon", out)
    if case.road is not None:
        if case.road.lane_width is not None and case.road.lane_width <= 0.0:
            out.append(Problem("road.lane_width", "must be > 0"))
        for i, line in enumerate(case.road.lines):
            if len(line.points) < 2:
                out.append(
                    Problem(
                        f"road.lines[{i}].points",
                        f"a polyline needs >= 2 points, got {len(line.points)}",
                    )
                )


def schema_problems(case: Case) -> list[Problem]:
    """Every problem of the field values of a structurally valid case (no physics: the rules
    that evaluate the motion against the collision configuration are
    :func:`crashviz.case.tools.validate_case`, which runs these first)."""
    out: list[Problem] = []
    _finite_walk(msgspec.to_builtins(case), "", out)
    if out:
        return out  # the rules below need finite numbers
    _header_problems(case, out)
    _vehicle_problems(case, out)
    _collision_problems(case, out)
    _precrash_problems(case, out)
    _scenery_problems(case, out)
    return out


def physics_ready(case: Case) -> bool:
    """True if the motion and the outlines can be evaluated (the consistency rules need that;
    other problems do not stop them)."""
    motion_ok = _precrash_problems(case, [])
    shapes_ok = all(0.0 < v.cog_to_front < v.length and v.width > 0.0 for v in case.vehicles)
    counts_ok = len(case.vehicles) == len(case.precrash) == len(case.collision.vehicles) == 2
    return motion_ok and shapes_ok and counts_ok


Rules = Callable[[Case], list[Problem]]
"""A validation of a converted case: the schema's own (:func:`schema_problems`) or the full one
with the physics consistency (:func:`crashviz.case.tools.validate_case`)."""


# --------------------------------------------------------------------------------------------
# Load / save
# --------------------------------------------------------------------------------------------


def _format(fmt: str | Format) -> Format:
    return fmt if isinstance(fmt, Format) else FORMATS[f".{fmt}"]


def parse_case(
    data: bytes | str, fmt: str | Format, name: str, rules: Rules = schema_problems
) -> tuple[Case | None, list[Problem]]:
    """The case of a file's content and every problem found (each naming ``name``)."""
    if isinstance(data, str):
        data = data.encode()
    try:
        raw = decode_table(data, _format(fmt), name)
    except InputError as exc:
        return None, exc.problems
    case, problems = convert_case(raw)
    if case is not None:
        problems = rules(case)
    return case, [p.in_file(name) for p in problems]


def _display(path: FsPath | str) -> str:
    p = FsPath(path)
    try:
        return str(p.resolve().relative_to(FsPath.cwd().resolve()))
    except ValueError:
        return str(path)


def _read(path: FsPath | str, name: str) -> tuple[bytes, Format]:
    try:
        fmt = format_of(path, "case")
    except InputError as exc:
        raise CaseError(exc.problems) from None
    try:
        return FsPath(path).read_bytes(), fmt
    except OSError as exc:
        raise CaseError(Problem("", f"cannot read: {exc.strerror or exc}", name)) from None


def validate_file(path: FsPath | str, rules: Rules = schema_problems) -> list[str]:
    """Every problem of one case file as ``file: field.path: rule`` ([] if valid)."""
    name = _display(path)
    try:
        data, fmt = _read(path, name)
    except CaseError as exc:
        return exc.messages
    return [str(p) for p in parse_case(data, fmt, name, rules)[1]]


def case_files(paths: Iterable[FsPath | str]) -> list[FsPath]:
    """Case files named by ``paths``: files as given, folders expanded to their *.toml / *.json."""
    files: list[FsPath] = []
    for p in paths:
        p = FsPath(p)
        if p.is_dir():
            files.extend(sorted(q for q in p.iterdir() if q.suffix.lower() in FORMATS))
        else:
            files.append(p)
    return files


def validate_paths(
    paths: Iterable[FsPath | str], rules: Rules = schema_problems
) -> dict[str, list[str]]:
    """Problems per file for files and folders (folders: every *.toml and *.json inside)."""
    return {_display(f): validate_file(f, rules) for f in case_files(paths)}


def loads_case(
    data: bytes | str,
    fmt: Literal["toml", "json"],
    name: str = "<case>",
    rules: Rules = schema_problems,
) -> Case:
    """Parse and validate a case from text; raises :class:`CaseError` listing every problem."""
    case, problems = parse_case(data, fmt, name, rules)
    if problems or case is None:
        raise CaseError(problems)
    return case


def load_case(path: FsPath | str, rules: Rules = schema_problems) -> Case:
    """Load and validate a case file (.toml or .json); raises :class:`CaseError`."""
    name = _display(path)
    data, fmt = _read(path, name)
    case, problems = parse_case(data, fmt, name, rules)
    if problems or case is None:
        raise CaseError(problems)
    return case


def load_cases(directory: FsPath | str | None = None, rules: Rules = schema_problems) -> list[Case]:
    """All cases of a folder (default: the shipped library), sorted by id; raises
    :class:`CaseError` listing the problems of every invalid file."""
    directory = library_dir() if directory is None else FsPath(directory)
    cases: list[Case] = []
    problems: list[Problem] = []
    for f in case_files([directory]):
        try:
            cases.append(load_case(f, rules))
        except CaseError as exc:
            problems.extend(exc.problems)
    if problems:
        raise CaseError(problems)
    return sorted(cases, key=lambda c: c.id)


def dumps_case(case: Case, fmt: Literal["toml", "json"] = "toml") -> str:
    """Case as TOML or JSON text; loading it back gives an equal Case (floats as shortest repr)."""
    encode = _format(fmt).encode
    assert encode is not None
    return encode(msgspec.to_builtins(case))


def save_case(case: Case, path: FsPath | str) -> None:
    """Write a case; the format follows the suffix (.toml or .json)."""
    try:
        fmt = format_of(path, "case")
    except InputError as exc:
        raise CaseError(exc.problems) from None
    assert fmt.encode is not None
    FsPath(path).write_text(fmt.encode(msgspec.to_builtins(case)), encoding="utf-8")
