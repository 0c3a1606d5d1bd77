"""Case files: schema, loading, saving and validation (TOML by hand, JSON by machine, one schema).

A case is one two-vehicle junction collision as a reconstruction would describe it:

- ``vehicles``: the two vehicles' parameters (SI: kg, kg m^2, m);
- ``collision``: the *collision configuration*, i.e. the poses at which the impact is evaluated
  (first contact plus the penetration time), the CoG velocities and yaw rates at first contact,
  restitution, inter-vehicle friction, road friction, and the contact rule (the reconstruction's
  own POI and contact plane when it placed them by hand, or ``rule = "geometric"``);
- ``precrash``: for each vehicle a path and a speed profile (:mod:`crashviz.motion`) that lead
  exactly to the collision configuration; t = 0 is the start of the pre-crash motion and first
  contact happens at ``collision.first_contact_time >= 5 s``;
- ``occluders`` (static polygons that block the sensor's sight), ``road`` (drawing only) and an
  optional free ``simulation`` table read by the forward simulation.

Units (schema docs in docs/cases.md): positions and lengths m, angles rad (counter-clockwise from
+x), speeds m/s, yaw rates rad/s, accelerations m/s^2, times s, masses kg, inertias kg m^2.

Every problem is reported as ``<file>: <field path>: <rule>``, e.g.
``my_case.toml: vehicles[0].mass: must be > 0``; :func:`validate_file` lists all problems it finds
(structure first; the semantic rules run once the structure is sound).
"""

from __future__ import annotations

import json
import math
import re
import types
import typing
from collections.abc import Iterable
from pathlib import Path as FsPath
from typing import Any, Literal

import msgspec
import numpy as np

from crashviz.motion import (
    ArcSegment,
    ClothoidSegment,
    PathSpec,
    SpeedSpec,
    VehicleMotion,
)
from crashviz.resources import library_dir
from crashviz.units import deg, wrap_angle
from crashviz.vehicle import Vehicle

__all__ = [
    "Case",
    "CaseError",
    "Collision",
    "CollisionVehicle",
    "Contact",
    "Occluder",
    "Precrash",
    "Road",
    "RoadLine",
    "Vehicle",
    "DEFAULT_CASE_ID",
    "case_impact",
    "collision_from_motion",
    "collision_outlines",
    "complete_case",
    "default_case_path",
    "dumps_case",
    "library_dir",
    "load_case",
    "load_cases",
    "loads_case",
    "resolve_contact",
    "save_case",
    "validate_case",
    "validate_file",
    "validate_paths",
]

SCHEMA_VERSION = 1

DEFAULT_CASE_ID = "15_scp_farside_obstructed_slide_manual"
"""The case ``crashviz view`` opens without an argument (cases/README.md says why)."""

# Tolerances of the consistency rules (the acceptance: 1 cm, 0.1 deg).
POSITION_TOL = 0.01  # m
HEADING_TOL_DEG = 0.1  # deg
VELOCITY_TOL = 0.01  # m/s
YAW_RATE_TOL = 0.01  # rad/s
TOUCH_TOL = 1e-3  # m: outlines at first contact must be this close
MIN_PRECRASH = (
    5.0  # s of pre-crash motion before first contact (paper: simulations start 5 s before)
)


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


class CollisionVehicle(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One vehicle in the collision configuration: CoG ``position`` [m], ``heading`` [rad], CoG
    ``velocity`` [m/s] (ground frame) and ``yaw_rate`` [rad/s] at first contact."""

    position: tuple[float, float]
    heading: float
    velocity: tuple[float, float]
    yaw_rate: float = 0.0


class Contact(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Point of impact and contact plane.

    ``rule = "manual"``: the reconstruction placed ``poi`` [m] and ``contact_plane_angle`` [rad]
    by hand (both required). ``rule = "geometric"``: both are computed from the outlines at the
    collision configuration (crashviz.contact) and must be omitted.
    """

    rule: Literal["manual", "geometric"]
    poi: tuple[float, float] | None = None
    contact_plane_angle: float | None = None


class Collision(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The collision configuration (first contact + penetration) and the impact parameters.

    ``time`` [s] = ``first_contact_time`` + ``penetration_time`` on the case time axis;
    ``restitution`` [-] in [0, 1], ``friction`` [-] between the vehicles, ``road_friction`` [-]
    between tyres and road.
    """

    time: float
    first_contact_time: float
    penetration_time: float = 0.03
    restitution: float
    friction: float
    road_friction: float
    contact: Contact
    vehicles: list[CollisionVehicle]


class Precrash(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Pre-crash motion of one vehicle: its CoG path and its speed profile from t = 0."""

    path: PathSpec
    speed: SpeedSpec

    def motion(self) -> VehicleMotion:
        """The analytic motion evaluator (see :class:`crashviz.motion.VehicleMotion`)."""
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
        from crashviz.vehicle import outline_world

        v = self.vehicles[i]
        return outline_world(v.length, v.width, v.cog_to_front, x, y, heading)


class CaseError(ValueError):
    """A case file breaks the schema or a rule; ``problems`` lists every message found."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


# --------------------------------------------------------------------------------------------
# Library locations
# --------------------------------------------------------------------------------------------


def default_case_path() -> FsPath:
    """Path of the default case (the most instructive one, see cases/README.md)."""
    return library_dir() / f"{DEFAULT_CASE_ID}.toml"


# --------------------------------------------------------------------------------------------
# Structural checking with every problem listed
# --------------------------------------------------------------------------------------------

_AT = re.compile(r"^(.*) - at `\$(.*)`$")


def _fmt_path(path: str) -> str:
    return path[1:] if path.startswith(".") else path


def _msgspec_problem(exc: Exception, path: str) -> str:
    msg = str(exc)
    m = _AT.match(msg)
    sub = ""
    if m:
        msg, sub = m.group(1), m.group(2)
    full = _fmt_path(path + sub)
    m2 = re.match(r"Object contains unknown field `(.*)`", msg)
    if m2:
        return f"{_fmt_path(full + '.' + m2.group(1))}: unknown field"
    m2 = re.match(r"Object missing required field `(.*)`", msg)
    if m2:
        return f"{_fmt_path(full + '.' + m2.group(1))}: missing required field"
    m2 = re.match(r"Invalid enum value (.*)", msg)
    if m2:
        return f"{full or '(top level)'}: invalid value {m2.group(1)}"
    msg = msg[:1].lower() + msg[1:]
    return f"{full or '(top level)'}: {msg.replace('`', '')}"


def _config(cls: type) -> Any:
    return cls.__struct_config__  # type: ignore[attr-defined]


def _struct_types(tp) -> list[type]:
    """Struct classes inside a (possibly Optional / union) annotation."""
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return [tp]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [t for a in typing.get_args(tp) for t in _struct_types(a)]
    return []


def _check_structure(raw: Any, tp: Any, path: str, out: list[str]) -> None:
    """Append one message per structural problem (recursing so that independent problems in
    different fields are all reported, where msgspec alone stops at the first)."""
    try:
        msgspec.convert(raw, tp)
        return
    except msgspec.ValidationError as exc:
        first = exc
    structs = _struct_types(tp)
    if isinstance(raw, dict) and structs:
        cls = structs[0]
        if len(structs) > 1:  # tagged union: pick the class by its tag
            tag_field = _config(structs[0]).tag_field
            match = [s for s in structs if _config(s).tag == raw.get(tag_field)]
            if not match:
                out.append(_msgspec_problem(first, path))
                return
            cls = match[0]
        fields = msgspec.structs.fields(cls)
        names = {f.encode_name for f in fields}
        tag_field = _config(cls).tag_field
        for key in raw:
            if key not in names and key != tag_field:
                out.append(f"{_fmt_path(f'{path}.{key}')}: unknown field")
        for f in fields:
            sub = f"{path}.{f.encode_name}"
            if f.encode_name not in raw:
                if f.default is msgspec.NODEFAULT and f.default_factory is msgspec.NODEFAULT:
                    out.append(f"{_fmt_path(sub)}: missing required field")
                continue
            _check_structure(raw[f.encode_name], f.type, sub, out)
        return
    if isinstance(raw, list) and typing.get_origin(tp) is list:
        (item,) = typing.get_args(tp)
        for i, v in enumerate(raw):
            _check_structure(v, item, f"{path}[{i}]", out)
        return
    out.append(_msgspec_problem(first, path))


# --------------------------------------------------------------------------------------------
# Semantic rules
# --------------------------------------------------------------------------------------------


def _finite_walk(obj: Any, path: str, out: list[str]) -> None:
    if isinstance(obj, float):
        if not math.isfinite(obj):
            out.append(f"{_fmt_path(path)}: must be finite")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _finite_walk(v, f"{path}.{k}", out)
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _finite_walk(v, f"{path}[{i}]", out)


def _polygon_problems(points: list[tuple[float, float]], path: str, out: list[str]) -> None:
    import shapely

    if len(points) < 3:
        out.append(f"{path}: a polygon needs >= 3 points, got {len(points)}")
        return
    poly = shapely.Polygon(points)
    if not poly.is_valid:
        out.append(f"{path}: must be a simple polygon ({shapely.is_valid_reason(poly)})")
    elif poly.area <= 0.0:
        out.append(f"{path}: must have a positive area")


def validate_case(case: Case) -> list[str]:
    """Every semantic problem of a structurally valid case, as ``field path: rule`` strings."""
    out: list[str] = []
    _finite_walk(msgspec.to_builtins(case), "", out)
    if out:
        return out  # the geometric rules below need finite numbers

    if case.schema != SCHEMA_VERSION:
        out.append(
            f"schema: unsupported version {case.schema} (this crashviz reads {SCHEMA_VERSION})"
        )
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", case.id):
        out.append("id: must be non-empty letters, digits, '_', '-', '.'")
    if not case.title.strip():
        out.append("title: must not be empty")

    if len(case.vehicles) != 2:
        out.append(f"vehicles: must list exactly 2 vehicles, got {len(case.vehicles)}")
    for i, v in enumerate(case.vehicles):
        p = f"vehicles[{i}]"
        for name in ("mass", "yaw_inertia", "length", "width", "wheelbase", "cog_to_front"):
            if getattr(v, name) <= 0.0:
                out.append(f"{p}.{name}: must be > 0")
        if v.length > 0 and v.cog_to_front >= v.length:
            out.append(f"{p}.cog_to_front: must be < length ({v.length} m)")
        if v.length > 0 and v.wheelbase >= v.length:
            out.append(f"{p}.wheelbase: must be < length ({v.length} m)")

    c = case.collision
    if c.penetration_time < 0.0:
        out.append("collision.penetration_time: must be >= 0")
    if c.first_contact_time < MIN_PRECRASH:
        out.append(
            f"collision.first_contact_time: must be >= {MIN_PRECRASH:g} s "
            "(the pre-crash motion starts at t = 0 and must cover at least 5 s)"
        )
    if abs(c.time - (c.first_contact_time + c.penetration_time)) > 1e-9:
        out.append(
            "collision.time: must equal first_contact_time + penetration_time "
            f"(= {c.first_contact_time + c.penetration_time!r} s)"
        )
    if not 0.0 <= c.restitution <= 1.0:
        out.append("collision.restitution: must be in [0, 1]")
    if c.friction < 0.0:
        out.append("collision.friction: must be >= 0")
    if not 0.0 < c.road_friction <= 1.5:
        out.append("collision.road_friction: must be in (0, 1.5]")
    if c.contact.rule == "manual":
        if c.contact.poi is None:
            out.append('collision.contact.poi: required when rule = "manual"')
        if c.contact.contact_plane_angle is None:
            out.append('collision.contact.contact_plane_angle: required when rule = "manual"')
    else:
        if c.contact.poi is not None:
            out.append(
                'collision.contact.poi: must be omitted when rule = "geometric" (computed from the outlines)'
            )
        if c.contact.contact_plane_angle is not None:
            out.append(
                'collision.contact.contact_plane_angle: must be omitted when rule = "geometric" '
                "(computed from the outlines)"
            )
    if len(c.vehicles) != 2:
        out.append(f"collision.vehicles: must list exactly 2 vehicles, got {len(c.vehicles)}")
    if len(case.precrash) != 2:
        out.append(f"precrash: must list exactly 2 vehicles, got {len(case.precrash)}")

    motion_ok = True
    for i, pc in enumerate(case.precrash):
        p = f"precrash[{i}]"
        if not pc.path.segments:
            out.append(f"{p}.path.segments: must have at least one segment")
            motion_ok = False
        for j, seg in enumerate(pc.path.segments):
            sp = f"{p}.path.segments[{j}]"
            if seg.length <= 0.0:
                out.append(f"{sp}.length: must be > 0")
                motion_ok = False
            if isinstance(seg, ArcSegment) and abs(seg.radius) < 0.5:
                out.append(
                    f"{sp}.radius: must be at least 0.5 m in magnitude (sign = turn direction)"
                )
                motion_ok = False
            if (
                isinstance(seg, ClothoidSegment)
                and max(abs(seg.curvature_start), abs(seg.curvature_end)) > 2.0
            ):
                out.append(f"{sp}: curvature must be within +-2 1/m (radius >= 0.5 m)")
                motion_ok = False
        if pc.speed.initial < 0.0:
            out.append(f"{p}.speed.initial: must be >= 0")
            motion_ok = False
        for j, ph in enumerate(pc.speed.phases):
            sp = f"{p}.speed.phases[{j}]"
            if ph.duration <= 0.0:
                out.append(f"{sp}.duration: must be > 0")
                motion_ok = False
            rule = {
                "constant": (ph.acceleration == 0.0, 'must be 0 for kind = "constant"'),
                "accelerate": (ph.acceleration > 0.0, 'must be > 0 for kind = "accelerate"'),
                "brake": (
                    ph.acceleration < 0.0,
                    'must be < 0 for kind = "brake" (a deceleration is negative)',
                ),
            }
            ok, msg = rule[ph.kind]
            if not ok:
                out.append(f"{sp}.acceleration: {msg}")
                motion_ok = False

    for i, occ in enumerate(case.occluders):
        _polygon_problems(occ.polygon, f"occluders[{i}].polygon", out)
    if case.road is not None:
        if case.road.lane_width is not None and case.road.lane_width <= 0.0:
            out.append("road.lane_width: must be > 0")
        for i, line in enumerate(case.road.lines):
            if len(line.points) < 2:
                out.append(
                    f"road.lines[{i}].points: a polyline needs >= 2 points, got {len(line.points)}"
                )

    if case.simulation:
        out.extend(_simulation_problems(case.simulation))

    # The consistency rules need a usable motion and outline; other problems do not stop them.
    shapes_ok = all(0.0 < v.cog_to_front < v.length and v.width > 0.0 for v in case.vehicles)
    counts_ok = len(case.vehicles) == len(case.precrash) == len(c.vehicles) == 2
    if not (motion_ok and shapes_ok and counts_ok):
        return out
    out.extend(_consistency_problems(case))
    return out


def _simulation_problems(table: dict[str, Any]) -> list[str]:
    """The ``[simulation]`` table is read by the forward simulation; ask it what it rejects."""
    try:
        from crashviz.simulate import params_from_mapping
    except ImportError:  # no simulation module: the table cannot be checked here
        return []
    try:
        params_from_mapping(table)
    except ValueError as exc:
        return [str(exc)]
    return []


def _consistency_problems(case: Case) -> list[str]:
    """The pre-crash motion must lead to the collision configuration, and first contact must be
    the first touch of the two outlines."""
    import shapely

    out: list[str] = []
    c = case.collision
    motions = case.motions()
    for i, (m, cv) in enumerate(zip(motions, c.vehicles, strict=True)):
        p = f"collision.vehicles[{i}]"
        s_col = float(m.distance_at(c.time))
        if s_col > m.path.length + 1e-9:
            out.append(
                f"precrash[{i}].path: ends after {m.path.length:.3f} m but the vehicle reaches the "
                f"collision at {s_col:.3f} m (the path must cover the pre-crash motion)"
            )
        x, y, h = (float(a) for a in m.pose_at(c.time))
        d = math.hypot(x - cv.position[0], y - cv.position[1])
        if d > POSITION_TOL:
            out.append(
                f"{p}.position: the pre-crash motion is at [{x:.3f}, {y:.3f}] at collision.time, "
                f"{d:.3f} m away (must be within {POSITION_TOL} m)"
            )
        dh = abs(deg(wrap_angle(h - cv.heading)))
        if dh > HEADING_TOL_DEG:
            out.append(
                f"{p}.heading: the pre-crash motion has heading {h:.5f} rad at collision.time, "
                f"{dh:.3f} deg away (must be within {HEADING_TOL_DEG} deg)"
            )
        vx, vy = (float(a) for a in m.velocity_at(c.first_contact_time))
        dv = math.hypot(vx - cv.velocity[0], vy - cv.velocity[1])
        if dv > VELOCITY_TOL:
            out.append(
                f"{p}.velocity: the pre-crash motion has [{vx:.3f}, {vy:.3f}] m/s at "
                f"first_contact_time, {dv:.3f} m/s away (must be within {VELOCITY_TOL} m/s)"
            )
        w = float(m.yaw_rate_at(c.first_contact_time))
        if abs(w - cv.yaw_rate) > YAW_RATE_TOL:
            out.append(
                f"{p}.yaw_rate: the pre-crash motion has {w:.4f} rad/s at first_contact_time "
                f"(must be within {YAW_RATE_TOL} rad/s)"
            )

    # Outlines: apart before first contact, touching at it, overlapping at the configuration.
    def polys(t):
        states = [m.pose_at(t) for m in motions]
        return [shapely.polygons(case.outline(i, *states[i])) for i in range(2)]

    t_fc = c.first_contact_time
    times = np.append(np.arange(0.0, t_fc - 1e-3, 0.02), t_fc - 1e-3)
    a, b = polys(times)
    hit = np.nonzero(shapely.intersects(a, b))[0]
    if len(hit):
        out.append(
            f"collision.first_contact_time: the outlines already overlap at t = {times[hit[0]]:.3f} s "
            "(first contact must be the first touch of the two outlines)"
        )
    a, b = polys(t_fc)
    gap = a.distance(b)
    if gap > TOUCH_TOL:
        out.append(
            f"collision.first_contact_time: the outlines are {gap:.3f} m apart at first contact "
            f"(must touch within {TOUCH_TOL} m)"
        )
    if c.contact.rule == "geometric" and c.penetration_time > 0.0:
        cfg = [
            shapely.Polygon(case.outline(i, *cv.position, cv.heading))
            for i, cv in enumerate(c.vehicles)
        ]
        if cfg[0].intersection(cfg[1]).area <= 0.0:
            out.append(
                "collision.vehicles: the outlines do not overlap at the collision configuration, "
                "so the geometric rule has no overlap to place the POI in"
            )
    return out


# --------------------------------------------------------------------------------------------
# Load / save
# --------------------------------------------------------------------------------------------


def _decode_raw(data: bytes | str, fmt: str) -> Any:
    if isinstance(data, str):
        data = data.encode()
    if fmt == "toml":
        return msgspec.toml.decode(data)
    return msgspec.json.decode(data)


def _format_of(path: FsPath | str) -> str:
    suffix = FsPath(path).suffix.lower()
    if suffix == ".toml":
        return "toml"
    if suffix == ".json":
        return "json"
    raise CaseError([f"{path}: unknown case format {suffix!r} (use .toml or .json)"])


def _parse(data: bytes | str, fmt: str, name: str) -> tuple[Case | None, list[str]]:
    try:
        raw = _decode_raw(data, fmt)
    except (msgspec.DecodeError, UnicodeDecodeError) as exc:
        return None, [f"{name}: not valid {fmt.upper()}: {exc}"]
    if not isinstance(raw, dict):
        return None, [f"{name}: the top level must be a table / object"]
    problems: list[str] = []
    _check_structure(raw, Case, "", problems)
    if problems:
        return None, [f"{name}: {p}" for p in problems]
    case = msgspec.convert(raw, Case)
    return case, [f"{name}: {p}" for p in validate_case(case)]


def _display(path: FsPath | str) -> str:
    p = FsPath(path)
    try:
        return str(p.resolve().relative_to(FsPath.cwd().resolve()))
    except ValueError:
        return str(path)


def validate_file(path: FsPath | str) -> list[str]:
    """Every problem of one case file, each prefixed with the file name ([] if valid)."""
    name = _display(path)
    try:
        fmt = _format_of(path)
    except CaseError as exc:
        return exc.problems
    try:
        data = FsPath(path).read_bytes()
    except OSError as exc:
        return [f"{name}: cannot read: {exc.strerror or exc}"]
    return _parse(data, fmt, name)[1]


def case_files(paths: Iterable[FsPath | str]) -> list[FsPath]:
    """Case files named by ``paths``: files as given, folders expanded to their *.toml / *.json."""
    files: list[FsPath] = []
    for p in paths:
        p = FsPath(p)
        if p.is_dir():
            files.extend(sorted(q for q in p.iterdir() if q.suffix.lower() in (".toml", ".json")))
        else:
            files.append(p)
    return files


def validate_paths(paths: Iterable[FsPath | str]) -> dict[str, list[str]]:
    """Problems per file for files and folders (folders: every *.toml and *.json inside)."""
    return {_display(f): validate_file(f) for f in case_files(paths)}


def loads_case(data: bytes | str, fmt: Literal["toml", "json"], name: str = "<case>") -> Case:
    """Parse and validate a case from text; raises :class:`CaseError` listing every problem."""
    case, problems = _parse(data, fmt, name)
    if problems or case is None:
        raise CaseError(problems)
    return case


def load_case(path: FsPath | str) -> Case:
    """Load and validate a case file (.toml or .json); raises :class:`CaseError`."""
    name = _display(path)
    fmt = _format_of(path)
    try:
        data = FsPath(path).read_bytes()
    except OSError as exc:
        raise CaseError([f"{name}: cannot read: {exc.strerror or exc}"]) from exc
    return loads_case(data, fmt, name)  # type: ignore[arg-type]


def load_cases(directory: FsPath | str | None = None) -> list[Case]:
    """All cases of a folder (default: the shipped library), sorted by id; raises
    :class:`CaseError` listing the problems of every invalid file."""
    directory = library_dir() if directory is None else FsPath(directory)
    cases: list[Case] = []
    problems: list[str] = []
    for f in case_files([directory]):
        try:
            cases.append(load_case(f))
        except CaseError as exc:
            problems.extend(exc.problems)
    if problems:
        raise CaseError(problems)
    return sorted(cases, key=lambda c: c.id)


def dumps_case(case: Case, fmt: Literal["toml", "json"] = "toml") -> str:
    """Case as TOML or JSON text; loading it back gives an equal Case (floats as shortest repr)."""
    if fmt == "json":
        return msgspec.json.format(msgspec.json.encode(case), indent=2).decode() + "\n"
    return toml_dumps(msgspec.to_builtins(case))


def save_case(case: Case, path: FsPath | str) -> None:
    """Write a case; the format follows the suffix (.toml or .json)."""
    fmt = _format_of(path)
    FsPath(path).write_text(dumps_case(case, fmt), encoding="utf-8")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# A small TOML writer (the standard library reads TOML but does not write it)
# --------------------------------------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest repr round-trips exactly
    if isinstance(v, str):
        # JSON escapes are valid TOML basic-string escapes; TOML also forbids a raw DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_scalar(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit_table(d: dict, prefix: list[str], lines: list[str]) -> None:
    for k, v in d.items():
        if v is None:
            continue
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_scalar(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            name = prefix + [_key(k)]
            lines.append("")
            lines.append(f"[{'.'.join(name)}]")
            _emit_table(v, name, lines)
        elif _is_table_array(v):
            name = prefix + [_key(k)]
            for item in v:
                lines.append("")
                lines.append(f"[[{'.'.join(name)}]]")
                _emit_table(item, name, lines)


def toml_dumps(d: dict) -> str:
    """TOML text for a dict of str/int/float/bool, lists and nested dicts (None values omitted)."""
    lines: list[str] = []
    _emit_table(d, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


# --------------------------------------------------------------------------------------------
# Physics helpers on a case
# --------------------------------------------------------------------------------------------


GRID_DT = 0.005  # s: overlap grid before the bisection for first contact


def collision_from_motion(
    vehicles: list[Vehicle], motions, t_end: float, penetration_time: float = 0.03
) -> tuple[float, list[CollisionVehicle]] | None:
    """First contact and the collision configuration from the pre-crash motion, by the forward
    simulation's procedure: overlap test on a 5 ms grid from t = 0 to ``t_end`` [s], bisection
    (:func:`crashviz.contact.first_contact_time`) in the first overlapping step, then both poses
    moved on by ``penetration_time`` [s] with :func:`crashviz.contact.advance_pose` at the CoG
    velocities and yaw rates of first contact. Returns ``(t_fc, [state1, state2])`` (velocities
    and yaw rates are those of first contact), or None if the outlines never touch (or already
    touch at t = 0)."""
    from crashviz.contact import (
        advance_pose,
        first_contact_time,
        outlines_overlap,
        outlines_overlap_batch,
    )
    from crashviz.vehicle import outline_world

    t = np.arange(0.0, t_end, GRID_DT)
    outl = []
    for v, m in zip(vehicles, motions, strict=True):
        x, y, h = m.pose_at(t)
        outl.append(outline_world(v.length, v.width, v.cog_to_front, x, y, h))
    hit = outlines_overlap_batch(outl[0], outl[1])
    if not hit.any() or hit[0]:
        return None
    k = int(np.argmax(hit))

    def overlaps(tt: float) -> bool:
        o = []
        for v, m in zip(vehicles, motions, strict=True):
            x, y, h = (float(a) for a in m.pose_at(tt))
            o.append(outline_world(v.length, v.width, v.cog_to_front, x, y, h))
        return outlines_overlap(o[0], o[1])

    t_fc = float(first_contact_time(overlaps, float(t[k - 1]), float(t[k])))
    states = []
    for m in motions:
        x, y, h, vx, vy, w = (float(a) for a in m.state_at(t_fc))
        x2, y2, h2 = advance_pose(x, y, h, vx, vy, w, penetration_time)
        states.append(
            CollisionVehicle(
                position=(float(x2), float(y2)), heading=float(h2), velocity=(vx, vy), yaw_rate=w
            )
        )
    return t_fc, states


def complete_case(data: dict[str, Any], *, name: str = "<case>", t_end: float = 60.0) -> Case:
    """A hand-written case with its collision configuration computed from its pre-crash motion.

    ``data`` is the decoded file (a dict). ``collision.time``, ``collision.first_contact_time``
    and ``collision.vehicles`` may be missing; they are (re)computed with
    :func:`collision_from_motion` (searching t = 0 .. ``t_end`` s) and the result is validated.
    Raises :class:`CaseError` naming ``name`` and the fields.
    """
    import copy

    data = copy.deepcopy(data)
    col = data.setdefault("collision", {})
    if isinstance(col, dict):
        col.setdefault("time", 0.0)
        col.setdefault("first_contact_time", 0.0)
        col["vehicles"] = [{"position": [0.0, 0.0], "heading": 0.0, "velocity": [0.0, 0.0]}] * 2
    problems: list[str] = []
    _check_structure(data, Case, "", problems)
    if problems:
        raise CaseError([f"{name}: {p}" for p in problems])
    case = msgspec.convert(data, Case)
    if len(case.vehicles) != 2 or len(case.precrash) != 2:
        raise CaseError([f"{name}: vehicles, precrash: must list exactly 2 vehicles each"])
    pen = case.collision.penetration_time
    found = collision_from_motion(case.vehicles, list(case.motions()), t_end, pen)
    if found is None:
        raise CaseError(
            [
                f"{name}: precrash: the outlines never touch between t = 0 and {t_end:g} s (or touch at t = 0)"
            ]
        )
    t_fc, states = found
    case = msgspec.structs.replace(
        case,
        collision=msgspec.structs.replace(
            case.collision, time=t_fc + pen, first_contact_time=t_fc, vehicles=states
        ),
    )
    problems = validate_case(case)
    if problems:
        raise CaseError([f"{name}: {p}" for p in problems])
    return case


def collision_outlines(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Outlines (4, 2) [m] of both vehicles at the collision configuration."""
    a, b = (
        case.outline(i, *cv.position, cv.heading) for i, cv in enumerate(case.collision.vehicles)
    )
    return a, b


def resolve_contact(
    case: Case, rule: Literal["case", "geometric"] = "case"
) -> tuple[tuple[float, float], float]:
    """POI [m] and contact plane angle [rad] at the collision configuration: the case's own
    (``rule="case"``: the manual ones, or the geometric rule when the case used it) or always the
    geometric rule (``rule="geometric"``, what the forward simulation uses)."""
    ct = case.collision.contact
    if rule == "case" and ct.rule == "manual":
        if ct.poi is None or ct.contact_plane_angle is None:
            raise CaseError([f"{case.id}: collision.contact: manual rule without poi / plane"])
        return (float(ct.poi[0]), float(ct.poi[1])), float(ct.contact_plane_angle)
    from crashviz.contact import geometric_contact

    res = geometric_contact(*collision_outlines(case))
    if not res.contact or res.poi is None or res.contact_plane_angle is None:
        raise CaseError(
            [f"{case.id}: collision.vehicles: no overlap at the collision configuration"]
        )
    return (float(res.poi[0]), float(res.poi[1])), float(res.contact_plane_angle)


def impact_states(case: Case):
    """The two :class:`crashviz.impact.VehicleState` of the collision configuration."""
    from crashviz.impact import VehicleState

    return tuple(
        VehicleState(
            mass=v.mass,
            yaw_inertia=v.yaw_inertia,
            position=(cv.position[0], cv.position[1]),
            heading=cv.heading,
            velocity=(cv.velocity[0], cv.velocity[1]),
            yaw_rate=cv.yaw_rate,
        )
        for v, cv in zip(case.vehicles, case.collision.vehicles, strict=True)
    )


def case_impact(case: Case, *, rule: Literal["case", "geometric"] = "case"):
    """The impact model on the case's collision configuration with its own POI/CP (``rule="case"``)
    or with the geometric rule (``rule="geometric"``, what the forward simulation uses)."""
    from crashviz.impact import impact

    poi, cpa = resolve_contact(case, rule)
    v1, v2 = impact_states(case)
    c = case.collision
    return impact(
        v1, v2, poi=poi, contact_plane_angle=cpa, restitution=c.restitution, friction=c.friction
    )
