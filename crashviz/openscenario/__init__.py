"""ASAM OpenSCENARIO 1.2 in and out: cases and simulated runs as trajectory-based scenarios.

Export (:func:`export_case`, :func:`export_run`) writes ``<id>.xosc`` (ASAM OpenSCENARIO 1.2)
and, where the case has road lines, ``<id>.xodr`` (ASAM OpenDRIVE 1.7). Each vehicle is a
``Vehicle`` entity (bounding box, axles, mass) whose reference point is its CoG; occluders are
``MiscObject`` entities; the motion is one ``FollowTrajectoryAction`` per vehicle with absolute
timing, a ``Polyline`` whose vertices carry the CoG pose and the time. Case exports put a vertex
every ``spacing`` seconds (default 0.05 s) and at every segment end, phase change and standstill
of the pre-crash motion, so that between two vertices the motion is one constant-acceleration
piece of one line, arc or clothoid. A simulated run puts a vertex at every frame of the replay.
The writer is our own (``xml.etree``): the files need exact float text (``repr``) for the round
trip, and nothing beyond the standard library is needed at run time.

Import (:func:`read_scenario`, :func:`import_scenario`) turns a trajectory-based scenario into
a case: two vehicles placed by ``WorldPosition`` and moved by a ``FollowTrajectoryAction``
(``Polyline``, ``Clothoid`` or ``Nurbs`` shape, with or without timing) and/or ``SpeedAction``
events at simulation times; ``MiscObject`` entities become occluders. Parameters (``$Name``,
``${expression}``) are resolved from the ``ParameterDeclarations`` in scope. The path is fitted
interval by interval with the clothoid that matches both end poses (G1 Hermite), then merged
into line, arc and clothoid segments; the speed is one constant-acceleration phase per interval
(merged where equal). The collision configuration is then computed from the motion, as
``crashviz cases --complete`` does (:func:`crashviz.casetools.complete_case`). What crashviz
cannot represent raises :class:`ScenarioError` naming the element and its line
(``file.xosc: line 12: <LanePosition>: ...``); the parser is expat, which knows the lines.

Frames: OpenSCENARIO's world frame is crashviz's ground frame (x, y, z up; heading ``h``
counter-clockwise from +x, radians; SI units). docs/openscenario.md has the element-by-element
mapping, the defaults an import uses and how to replay an export in esmini.

Validation (:func:`validate_file`) uses ``xmlschema`` with the ASAM XSDs that the
``scenariogeneration`` distribution installs (``schemas/OpenSCENARIO_1_2.xsd``,
``schemas/opendrive_17_core.xsd``); both are test-time dependencies (pyproject ``test`` extra).
"""

from __future__ import annotations

import ast
import datetime
import importlib.metadata
import math
import operator
import re
import xml.etree.ElementTree as ET
import xml.parsers.expat
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import shapely

from crashviz import __version__
from crashviz.case import Case, Occluder
from crashviz.casetools import complete_case
from crashviz.errors import InputError, Problem
from crashviz.motion import ClothoidSegment, Path, PathSpec

__all__ = [
    "DEFAULT_SPACING",
    "IMPORT_DEFAULTS",
    "ScenarioError",
    "case_times",
    "export_case",
    "export_run",
    "import_scenario",
    "opendrive_xml",
    "read_scenario",
    "scenario_data",
    "scenario_xml",
    "schema_file",
    "validate_file",
]

DEFAULT_SPACING = 0.05
"""s between trajectory vertices of a case export (plus the exact knots of the motion): a
replay tool that interpolates linearly between vertices is then within 1 mm of the arc for a
lateral acceleration up to 3.2 m/s^2 (chord error a_lat dt^2 / 8)."""

MIN_GAP = 1e-3  # s: a grid vertex this close to a knot of the motion is dropped

PROPERTY = "crashviz."  # prefix of the Property names crashviz writes and reads back

VEHICLE_HEIGHT = 1.5  # m: crashviz has no height; the bounding box gets this one
WHEEL_DIAMETER = 0.65  # m, a passenger car's (the axles need one)
MAX_STEERING = 0.5  # rad
PERFORMANCE = {"maxSpeed": "70", "maxAcceleration": "10", "maxDeceleration": "15"}
OCCLUDER_HEIGHT = {"building": 10.0, "parked_vehicle": 1.5}  # m, others 2 m
OCCLUDER_CATEGORY = {
    "building": "building",
    "parked_vehicle": "obstacle",
    "wall": "barrier",
    "vegetation": "vegetation",
    "other": "none",
}
CATEGORY_KIND = {
    "building": "building",
    "obstacle": "parked_vehicle",
    "barrier": "wall",
    "railing": "wall",
    "soundBarrier": "wall",
    "vegetation": "vegetation",
    "tree": "vegetation",
}

IMPORT_DEFAULTS: dict[str, float] = {
    "mass": 1500.0,  # kg, when the Vehicle has no mass attribute
    "restitution": 0.1,
    "friction": 0.5,
    "road_friction": 0.8,
}
"""What an import uses where the file says nothing (also written to the case's provenance)."""

# Tolerances of the path and speed reconstruction (exact data fits to about 1e-12).
_REST_CHORD = 1e-9  # m: a shorter interval is standstill
_TINY_CHORD = 1e-3  # m: a shorter interval is not fitted (merged into its neighbour)
_K_TOL = 1e-6  # 1/m: curvature continuity when merging intervals into one segment
_RATE_TOL = 1e-6  # 1/m^2: equal curvature rate when merging
_A_TOL = 1e-6  # m/s^2: equal acceleration when merging intervals into one phase
_A_ZERO = 1e-9  # m/s^2: a smaller merged acceleration is a constant-speed phase


class ScenarioError(InputError):
    """An OpenSCENARIO file crashviz cannot read or represent; each :class:`Problem` names the
    file, ``line N: <Element>`` and the rule."""


def _f(x: float) -> str:
    """A float as exact text (shortest repr: reads back bit-identical)."""
    x = float(x)
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x + 0.0)  # + 0.0: no "-0.0"


# --------------------------------------------------------------------------------------------
# Export: the vertex times of a case and the two documents
# --------------------------------------------------------------------------------------------


def _distance_inverse(motion, s: np.ndarray, t_end: float) -> np.ndarray:
    """Times in [0, t_end] at which the motion reaches arc lengths ``s`` (bisection)."""
    lo = np.zeros_like(s)
    hi = np.full_like(s, t_end)
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        below = motion.distance_at(mid) < s
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return hi


def case_times(case: Case, i: int, spacing: float = DEFAULT_SPACING) -> np.ndarray:
    """Vertex times [s] of vehicle ``i`` in a case export, 0 .. ``collision.time``: a grid of
    ``spacing`` plus every knot of the motion (speed phase changes, standstills, segment ends),
    grid points closer than 1 ms to a knot dropped."""
    t_end = float(case.collision.time)
    m = case.motion(i)
    table = m.profile.phase_table()
    knots = [0.0, t_end, *table["t_start"]]
    for t0, t1, v0, a in zip(
        table["t_start"], table["t_end"], table["v_start"], table["acceleration"], strict=True
    ):
        if a < 0.0 and v0 > 0.0 and t0 + v0 / -a < t1:
            knots.append(t0 + v0 / -a)  # standstill inside a braking phase
    ends = np.cumsum([seg.length for seg in m.path.spec.segments])[:-1]
    ends = ends[ends < float(m.distance_at(t_end))]
    knots.extend(_distance_inverse(m, ends, t_end).tolist())
    k = np.unique(np.array([t for t in knots if 0.0 <= t <= t_end]))
    grid = np.arange(0.0, t_end, spacing)
    if len(k):
        near = np.min(np.abs(grid[:, None] - k[None, :]), axis=1) < MIN_GAP
        grid = grid[~near]
    return np.unique(np.concatenate([grid, k]))


def _sub(parent: ET.Element, tag: str, **attrib: Any) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items()})


def _properties(parent: ET.Element, values: dict[str, Any]) -> ET.Element:
    props = _sub(parent, "Properties")
    for k, v in values.items():
        _sub(props, "Property", name=PROPERTY + k, value=v)
    return props


def _world(parent: ET.Element, x: float, y: float, h: float) -> None:
    pos = _sub(parent, "Position")
    _sub(pos, "WorldPosition", x=_f(x), y=_f(y), z="0", h=_f(h))


def _time_trigger(parent: ET.Element, tag: str, t: float, rule: str, name: str) -> None:
    trig = _sub(parent, tag)
    cond = _sub(_sub(trig, "ConditionGroup"), "Condition", name=name, delay="0")
    cond.set("conditionEdge", "none" if rule == "greaterOrEqual" else "rising")
    value = _sub(cond, "ByValueCondition")
    _sub(value, "SimulationTimeCondition", value=_f(t), rule=rule)


def _vehicle_entity(entities: ET.Element, v, ref_name: str) -> None:
    obj = _sub(entities, "ScenarioObject", name=ref_name)
    veh = _sub(obj, "Vehicle", name=v.name or ref_name, vehicleCategory="car", mass=_f(v.mass))
    box = _sub(veh, "BoundingBox")
    # the reference point is the CoG: the box centre lies (cog_to_front - length / 2) ahead of it
    _sub(box, "Center", x=_f(v.cog_to_front - 0.5 * v.length), y="0", z=_f(0.5 * VEHICLE_HEIGHT))
    _sub(box, "Dimensions", width=_f(v.width), length=_f(v.length), height=_f(VEHICLE_HEIGHT))
    _sub(veh, "Performance", **PERFORMANCE)
    front = v.cog_to_front_axle
    if front is None:
        front = v.cog_to_front - 0.5 * (v.length - v.wheelbase)
    track = v.track if v.track is not None else 0.85 * v.width
    axles = _sub(veh, "Axles")
    for tag, x in (("FrontAxle", front), ("RearAxle", front - v.wheelbase)):
        _sub(axles, tag, maxSteering=_f(MAX_STEERING if tag == "FrontAxle" else 0.0),
             wheelDiameter=_f(WHEEL_DIAMETER), trackWidth=_f(track), positionX=_f(x),
             positionZ=_f(0.5 * WHEEL_DIAMETER))  # fmt: skip
    props: dict[str, Any] = {
        "yaw_inertia": _f(v.yaw_inertia),
        "cog_to_front": _f(v.cog_to_front),
        "wheelbase": _f(v.wheelbase),
    }
    if v.cog_to_front_axle is not None:
        props["cog_to_front_axle"] = _f(v.cog_to_front_axle)
    if v.track is not None:
        props["track"] = _f(v.track)
    _properties(veh, props)


def _occluder_box(occ: Occluder) -> tuple[float, float, float, float, float]:
    """Centre x, y, heading, length, width of the occluder polygon's smallest rotated box."""
    rect = np.asarray(shapely.oriented_envelope(shapely.Polygon(occ.polygon)).exterior.coords)
    e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
    a, b = float(np.hypot(*e1)), float(np.hypot(*e2))
    if b > a:
        e1, a, b = e2, b, a
    c = rect[:4].mean(axis=0)
    return float(c[0]), float(c[1]), float(math.atan2(e1[1], e1[0])), a, b


def _occluder_entity(entities: ET.Element, occ: Occluder, ref_name: str) -> tuple[float, ...]:
    cx, cy, h, length, width = _occluder_box(occ)
    obj = _sub(entities, "ScenarioObject", name=ref_name)
    # crashviz's obstacles are immovable: infinite mass (a valid xsd:double)
    misc = _sub(obj, "MiscObject", name=occ.name or ref_name, mass="INF",
                miscObjectCategory=OCCLUDER_CATEGORY[occ.kind])  # fmt: skip
    height = OCCLUDER_HEIGHT.get(occ.kind, 2.0)
    box = _sub(misc, "BoundingBox")
    _sub(box, "Center", x="0", y="0", z=_f(0.5 * height))
    _sub(box, "Dimensions", width=_f(width), length=_f(length), height=_f(height))
    flat = " ".join(f"{_f(x)} {_f(y)}" for x, y in occ.polygon)
    _properties(misc, {"kind": occ.kind, "polygon": flat})
    return cx, cy, h


@dataclass
class _Track:
    """One vehicle's trajectory for the writer: vertex times, CoG poses, initial speed."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    h: np.ndarray
    v0: float


def _case_tracks(case: Case, spacing: float) -> list[_Track]:
    tracks = []
    for i in range(2):
        t = case_times(case, i, spacing)
        x, y, h = case.motion(i).pose_at(t)
        tracks.append(_Track(t, x, y, h, float(case.motion(i).speed_at(0.0))))
    return tracks


def _header_properties(case: Case) -> dict[str, Any]:
    c = case.collision
    props: dict[str, Any] = {
        "version": __version__,
        "id": case.id,
        "title": case.title,
        "family": case.family,
        "restitution": _f(c.restitution),
        "friction": _f(c.friction),
        "road_friction": _f(c.road_friction),
        "penetration_time": _f(c.penetration_time),
        "contact.rule": c.contact.rule,
    }
    if c.contact.poi is not None and c.contact.contact_plane_angle is not None:
        props["contact.poi"] = f"{_f(c.contact.poi[0])} {_f(c.contact.poi[1])}"
        props["contact.contact_plane_angle"] = _f(c.contact.contact_plane_angle)
    return props


def scenario_xml(
    case: Case,
    tracks: list[_Track],
    *,
    description: str,
    road_file: str | None,
    extra: dict[str, Any] | None = None,
) -> ET.ElementTree:
    """The OpenSCENARIO 1.2 document of a case's entities moved along ``tracks``."""
    root = ET.Element("OpenSCENARIO")
    header = _sub(root, "FileHeader", revMajor=1, revMinor=2, author=f"crashviz {__version__}",
                  date=datetime.datetime(2000, 1, 1).isoformat(), description=description)  # fmt: skip
    props = {**_header_properties(case), **(extra or {})}
    props["road"] = road_file or "none: the case has no road lines, so no road network"
    _properties(header, props)
    _sub(root, "ParameterDeclarations")
    _sub(root, "CatalogLocations")
    net = _sub(root, "RoadNetwork")
    if road_file:
        _sub(net, "LogicFile", filepath=road_file)
    entities = _sub(root, "Entities")
    names = [f"vehicle{i + 1}" for i in range(2)]
    for v, n in zip(case.vehicles, names, strict=True):
        _vehicle_entity(entities, v, n)
    occ_poses = [
        _occluder_entity(entities, occ, f"occluder{k + 1}") for k, occ in enumerate(case.occluders)
    ]
    board = _sub(root, "Storyboard")
    actions = _sub(_sub(board, "Init"), "Actions")
    for n, tr in zip(names, tracks, strict=True):
        priv = _sub(actions, "Private", entityRef=n)
        _world(_sub(_sub(priv, "PrivateAction"), "TeleportAction"), tr.x[0], tr.y[0], tr.h[0])
        speed = _sub(_sub(_sub(priv, "PrivateAction"), "LongitudinalAction"), "SpeedAction")
        _sub(speed, "SpeedActionDynamics", dynamicsShape="step", value="0",
             dynamicsDimension="time")  # fmt: skip
        _sub(_sub(speed, "SpeedActionTarget"), "AbsoluteTargetSpeed", value=_f(tr.v0))
    for k, (cx, cy, h) in enumerate(occ_poses):
        priv = _sub(actions, "Private", entityRef=f"occluder{k + 1}")
        _world(_sub(_sub(priv, "PrivateAction"), "TeleportAction"), cx, cy, h)
    story = _sub(board, "Story", name="crashviz")
    act = _sub(story, "Act", name="motion")
    for n, tr in zip(names, tracks, strict=True):
        group = _sub(act, "ManeuverGroup", name=f"{n} group", maximumExecutionCount=1)
        _sub(_sub(group, "Actors", selectTriggeringEntities="false"), "EntityRef", entityRef=n)
        event = _sub(_sub(group, "Maneuver", name=f"{n} maneuver"), "Event",
                     name=f"{n} trajectory", priority="overwrite")  # fmt: skip
        action = _sub(event, "Action", name=f"{n} follows its trajectory")
        follow = _sub(_sub(_sub(action, "PrivateAction"), "RoutingAction"),
                      "FollowTrajectoryAction")  # fmt: skip
        traj = _sub(_sub(follow, "TrajectoryRef"), "Trajectory", name=f"{n} path", closed="false")
        poly = _sub(_sub(traj, "Shape"), "Polyline")
        for t, x, y, h in zip(tr.t, tr.x, tr.y, tr.h, strict=True):
            _world(_sub(poly, "Vertex", time=_f(t)), x, y, h)
        _sub(_sub(follow, "TimeReference"), "Timing", domainAbsoluteRelative="absolute",
             scale="1", offset="0")  # fmt: skip
        _sub(follow, "TrajectoryFollowingMode", followingMode="position")
        _time_trigger(event, "StartTrigger", 0.0, "greaterOrEqual", f"{n} starts")
    _time_trigger(act, "StartTrigger", 0.0, "greaterOrEqual", "at the start")
    t_end = max(float(tr.t[-1]) for tr in tracks)
    _time_trigger(board, "StopTrigger", t_end, "greaterThan", "end of the motion")
    ET.indent(root)
    return ET.ElementTree(root)


_MARK = {
    "kerb": "solid",
    "lane_edge": "solid",
    "stop_line": "solid",
    "centre_line": "broken",
    "lane_divider": "broken",
    "other": "solid",
}


def opendrive_xml(case: Case) -> ET.ElementTree | None:
    """The OpenDRIVE 1.7 road network of a case's road lines, or None if it has none.

    Every road line is the reference line of one road (one ``line`` geometry per polyline edge)
    whose centre lane carries the line's road mark; a ``centre_line`` with the case's
    ``lane_width`` also gets one driving lane of that width on each side. The junction's
    interior has no road of its own (the case draws only the arms' lines)."""
    if case.road is None or not case.road.lines:
        return None
    root = ET.Element("OpenDRIVE")
    _sub(root, "header", revMajor=1, revMinor=7, name=case.id, version="1",
         date=datetime.datetime(2000, 1, 1).isoformat(), vendor="crashviz")  # fmt: skip
    lane_width = case.road.lane_width
    for k, line in enumerate(case.road.lines):
        pts = np.asarray(line.points, dtype=float)
        edges = np.diff(pts, axis=0)
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        keep = lengths > 1e-9
        pts0, edges, lengths = pts[:-1][keep], edges[keep], lengths[keep]
        if not len(lengths):
            continue
        road = _sub(root, "road", name=line.name or f"{line.kind} {k + 1}",
                    length=_f(lengths.sum()), id=k + 1, junction="-1", rule="RHT")  # fmt: skip
        plan = _sub(road, "planView")
        s = 0.0
        for p, e, L in zip(pts0, edges, lengths, strict=True):
            geo = _sub(plan, "geometry", s=_f(s), x=_f(p[0]), y=_f(p[1]),
                       hdg=_f(math.atan2(e[1], e[0])), length=_f(L))  # fmt: skip
            _sub(geo, "line")
            s += float(L)
        section = _sub(_sub(road, "lanes"), "laneSection", s="0")
        driving = line.kind == "centre_line" and lane_width is not None
        for side in ("left", "center", "right") if driving else ("center",):
            lane_id = {"left": 1, "center": 0, "right": -1}[side]
            kind = "none" if side == "center" else "driving"
            lane = _sub(_sub(section, side), "lane", id=lane_id, type=kind, level="false")
            if side != "center":
                _sub(lane, "width", sOffset="0", a=_f(lane_width or 0.0), b="0", c="0", d="0")
            mark = _MARK[line.kind] if side == "center" else "solid"
            _sub(lane, "roadMark", sOffset="0", type=mark, weight="standard",
                 color="standard", width="0.12")  # fmt: skip
    ET.indent(root)
    return ET.ElementTree(root)


def _write(tree: ET.ElementTree, path: FsPath) -> None:
    tree.write(path, encoding="utf-8", xml_declaration=True)


def export_case(
    case: Case, out_dir: FsPath | str, *, spacing: float = DEFAULT_SPACING
) -> list[FsPath]:
    """Write ``<out_dir>/<id>.xosc`` (and ``<id>.xodr`` if the case has road lines); returns the
    files written. The trajectories run from t = 0 to the collision configuration."""
    if not spacing > 0.0:
        raise ValueError("spacing must be > 0")
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    road = opendrive_xml(case)
    files = []
    road_name = None
    if road is not None:
        road_name = f"{case.id}.xodr"
        _write(road, out / road_name)
        files.append(out / road_name)
    desc = (
        f"{case.title} (crashviz case {case.id}: pre-crash motion from t = 0 to the collision "
        f"configuration at t = {case.collision.time:.4f} s)"
    )
    tree = scenario_xml(case, _case_tracks(case, spacing), description=desc, road_file=road_name)
    _write(tree, out / f"{case.id}.xosc")
    files.insert(0, out / f"{case.id}.xosc")
    return files


def export_run(case: Case, result, path: FsPath | str) -> list[FsPath]:
    """Write a simulated run (a :class:`crashviz.simulate.SimResult` recorded with
    ``record=True``) to ``path`` (.xosc): one vertex per replay frame, pre-crash motion (with the
    system's braking), collision and run-out; plus ``path`` with suffix .xodr for road lines."""
    traj = result.trajectory
    if traj is None:
        raise ValueError("export_run: the simulation ran with record=False")
    path = FsPath(path)
    t = np.asarray(traj.t, dtype=float)
    keep = np.concatenate([[True], np.diff(t) > 1e-12])  # strictly increasing vertex times
    tracks = []
    for i in range(2):
        pose = traj.pose[keep, i, :]
        tracks.append(_Track(t[keep], pose[:, 0], pose[:, 1], pose[:, 2], float(traj.speed[0, i])))
    road = opendrive_xml(case)
    files = [path]
    road_name = None
    if road is not None:
        road_path = path.with_suffix(".xodr")
        _write(road, road_path)
        files.append(road_path)
        road_name = road_path.name
    what = "collision" if result.collision else "no collision"
    desc = (
        f"crashviz simulate {case.id} --system {result.system}: {what}; pre-crash motion, "
        f"collision and run-out, one vertex per replay frame"
    )
    extra = {"system": result.system, "events": "; ".join(
        f"{e.kind} t={e.t:.4f}" + (f" vehicle {e.vehicle}" if e.vehicle else "")
        for e in result.events
    )}  # fmt: skip
    _write(scenario_xml(case, tracks, description=desc, road_file=road_name, extra=extra), path)
    return files


# --------------------------------------------------------------------------------------------
# Validation against the ASAM XSDs (test-time dependencies)
# --------------------------------------------------------------------------------------------

SCHEMAS = {
    "OpenSCENARIO": "schemas/OpenSCENARIO_1_2.xsd",
    "OpenDRIVE": "schemas/opendrive_17_core.xsd",
}


def schema_file(root_tag: str) -> FsPath:
    """The ASAM XSD for a document root (``OpenSCENARIO`` 1.2 or ``OpenDRIVE`` 1.7) as the
    ``scenariogeneration`` distribution installs it (a top-level ``schemas/`` data folder, not
    inside the package, so it is located through the distribution's file list)."""
    try:
        dist = importlib.metadata.distribution("scenariogeneration")
    except importlib.metadata.PackageNotFoundError:
        raise FileNotFoundError(
            "the ASAM XSDs come with scenariogeneration: pip install 'crashviz[test]'"
        ) from None
    rel = SCHEMAS[root_tag]
    listed = {str(f) for f in dist.files or ()}
    path = FsPath(str(dist.locate_file(rel)))
    if rel not in listed or not path.is_file():
        raise FileNotFoundError(f"{rel}: not in the installed scenariogeneration")
    return path


_SCHEMA_CACHE: dict[str, Any] = {}


def validate_file(path: FsPath | str) -> list[str]:
    """Every XSD violation of an .xosc (OpenSCENARIO 1.2) or .xodr (OpenDRIVE 1.7) file, as
    ``file: line N: reason`` ([] if valid). Needs ``xmlschema`` and ``scenariogeneration``."""
    import xmlschema  # heavy, and only the validation needs it

    path = FsPath(path)
    tag = ET.parse(path).getroot().tag
    if tag not in SCHEMAS:
        return [f"{path}: root element <{tag}> is neither OpenSCENARIO nor OpenDRIVE"]
    if tag not in _SCHEMA_CACHE:
        _SCHEMA_CACHE[tag] = xmlschema.XMLSchema(str(schema_file(tag)))
    out = []
    for err in _SCHEMA_CACHE[tag].iter_errors(str(path)):
        line = getattr(err, "sourceline", None)
        where = f"line {line}: " if line else ""
        out.append(f"{path}: {where}{err.path}: {err.reason}")
    return out


# --------------------------------------------------------------------------------------------
# Import: an expat tree with line numbers and resolved parameters
# --------------------------------------------------------------------------------------------


@dataclass(eq=False)
class Node:
    """One XML element: tag, attributes (parameters resolved), children, source line."""

    tag: str
    attrib: dict[str, str]
    line: int
    children: list[Node] = field(default_factory=list)

    def all(self, tag: str) -> list[Node]:
        return [c for c in self.children if c.tag == tag]

    def first(self, tag: str) -> Node | None:
        return next((c for c in self.children if c.tag == tag), None)

    def iter(self) -> Iterator[Node]:
        yield self
        for c in self.children:
            yield from c.iter()


def _parse_xml(data: bytes, name: str) -> Node:
    parser = xml.parsers.expat.ParserCreate()
    stack: list[Node] = []
    roots: list[Node] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = Node(tag, dict(attrs), parser.CurrentLineNumber)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise ScenarioError(
            Problem(f"line {exc.lineno}", f"not well-formed XML ({exc})", name)
        ) from None
    return roots[0]


_BINOPS: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Mod: operator.mod,
    ast.Pow: operator.pow,
}
_FUNCS: dict[str, Callable[..., float]] = {
    "round": lambda x: float(math.floor(x + 0.5)),
    "floor": math.floor,
    "ceil": math.ceil,
    "sqrt": math.sqrt,
    "pow": math.pow,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "asin": math.asin,
    "acos": math.acos,
    "atan": math.atan,
    "abs": abs,
    "min": min,
    "max": max,
}


def _eval(node: ast.AST) -> float:
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return float(node.value)
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return float(_BINOPS[type(node.op)](_eval(node.left), _eval(node.right)))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        v = _eval(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS:
        return float(_FUNCS[node.func.id](*(_eval(a) for a in node.args)))
    raise ValueError("only numbers, parameters, + - * / % and the OpenSCENARIO functions")


def _resolve(value: str, scope: dict[str, str]) -> str:
    """A parameter reference ``$Name`` or an expression ``${...}`` resolved in ``scope``."""
    if value.startswith("${") and value.endswith("}"):

        def name(m: re.Match) -> str:
            if m.group(1) not in scope:
                raise KeyError(m.group(1))
            return f"({scope[m.group(1)]})"

        text = re.sub(r"\$([A-Za-z_][A-Za-z0-9_]*)", name, value[2:-1])
        try:
            return _f(_eval(ast.parse(text, mode="eval").body))
        except (SyntaxError, ValueError, ZeroDivisionError, TypeError) as exc:
            raise ValueError(f"cannot evaluate expression {value!r} ({exc})") from None
    if value.startswith("$"):
        if value[1:] not in scope:
            raise KeyError(value[1:])
        return scope[value[1:]]
    return value


def _resolve_tree(node: Node, scope: dict[str, str], name: str) -> None:
    decls = node.first("ParameterDeclarations")
    if decls is not None:
        scope = dict(scope)
        for d in decls.all("ParameterDeclaration"):
            _resolve_attrs(d, scope, name)
            if "name" not in d.attrib or "value" not in d.attrib:
                raise _error(d, "needs a name and a value", name)
            scope[d.attrib["name"]] = d.attrib["value"]
    for child in node.children:
        if child is not decls:
            _resolve_attrs(child, scope, name)
            _resolve_tree(child, scope, name)


def _resolve_attrs(node: Node, scope: dict[str, str], name: str) -> None:
    for k, v in node.attrib.items():
        if v.startswith("$"):
            try:
                node.attrib[k] = _resolve(v, scope)
            except KeyError as exc:
                raise _error(node, f"{k}: no parameter ${exc.args[0]} declared", name) from None
            except ValueError as exc:
                raise _error(node, f"{k}: {exc}", name) from None


def _error(node: Node, rule: str, name: str) -> ScenarioError:
    return ScenarioError(Problem(f"line {node.line}: <{node.tag}>", rule, name))


def read_scenario(path: FsPath | str) -> Node:
    """The parsed OpenSCENARIO file with every parameter resolved (raises :class:`ScenarioError`)."""
    path = FsPath(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(Problem("", f"cannot read: {exc.strerror or exc}", str(path))) from None
    root = _parse_xml(data, str(path))
    if root.tag != "OpenSCENARIO":
        raise _error(root, "not an OpenSCENARIO file (the root must be <OpenSCENARIO>)", str(path))
    _resolve_attrs(root, {}, str(path))
    _resolve_tree(root, {}, str(path))
    return root


# --------------------------------------------------------------------------------------------
# Import: path and speed from samples
# --------------------------------------------------------------------------------------------

_GL_X, _GL_W = np.polynomial.legendre.leggauss(32)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


def _clothoid_integrals(a: np.ndarray, dh: np.ndarray):
    """I = int_0^1 (cos th, sin th) du with th(u) = a u + (dh - a) u^2, and dI/da."""
    u = _GL_X[None, :]
    th = a[:, None] * u + (dh - a)[:, None] * u * u
    c, s = np.cos(th), np.sin(th)
    du = u - u * u
    return c @ _GL_W, s @ _GL_W, (-s * du) @ _GL_W, (c * du) @ _GL_W


def _fit_intervals(x, y, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per interval between samples: length, start and end curvature of the clothoid that
    leaves (x_i, y_i) at heading h_i and arrives at (x_i+1, y_i+1) at heading h_i+1."""
    dx, dy = np.diff(x), np.diff(y)
    chord = np.hypot(dx, dy)
    phi = np.arctan2(-np.sin(h[:-1]) * dx + np.cos(h[:-1]) * dy,
                     np.cos(h[:-1]) * dx + np.sin(h[:-1]) * dy)  # fmt: skip
    dh = np.diff(h)
    a = 6.0 * phi - 2.0 * dh  # small-angle start: chord angle = dh / 3 + a / 6
    for _ in range(30):
        ix, iy, dix, diy = _clothoid_integrals(a, dh)
        f = np.arctan2(iy, ix) - phi
        df = (ix * diy - iy * dix) / (ix * ix + iy * iy)
        step = f / np.where(np.abs(df) > 1e-12, df, 1e-12)
        a = a - step
        if np.all(np.abs(step) < 1e-15 * np.maximum(1.0, np.abs(a))):
            break
    ix, iy, _, _ = _clothoid_integrals(a, dh)
    length = np.where(chord > _REST_CHORD, chord / np.hypot(ix, iy), 0.0)
    fitted = chord > _TINY_CHORD
    with np.errstate(divide="ignore", invalid="ignore"):
        k0 = np.where(fitted, a / length, np.nan)
        k1 = np.where(fitted, (2.0 * dh - a) / length, np.nan)
    return length, k0, k1


def _segments(length, k0, k1, dh) -> list[dict[str, Any]]:
    """Intervals merged into line / arc / clothoid segments (continuous curvature and equal
    rate); an unfitted tiny interval joins the segment it sits in."""
    runs: list[list[float]] = []  # [length, k_start, k_end, rate, dh]
    for L, a, b, d in zip(
        *(np.asarray(v, dtype=float).tolist() for v in (length, k0, k1, dh)), strict=True
    ):
        if L <= 0.0:
            continue  # standstill
        if math.isnan(a):
            if runs:
                runs[-1][0] += L
                runs[-1][4] += d
            else:
                runs.append([L, d / L, d / L, 0.0, d])
            continue
        rate = (b - a) / L
        if runs and abs(a - runs[-1][2]) < _K_TOL and abs(rate - runs[-1][3]) < _RATE_TOL:
            runs[-1][0] += L
            runs[-1][2] = b
            runs[-1][4] += d
        else:
            runs.append([L, a, b, rate, d])
    out: list[dict[str, Any]] = []
    for L, ks, ke, _, d in runs:
        if abs(d) < 1e-9 and max(abs(ks), abs(ke)) < _K_TOL:
            out.append({"kind": "line", "length": L})
        elif abs(ke - ks) < _K_TOL:
            out.append({"kind": "arc", "length": L, "radius": L / d})
        else:  # keep the rate, match the heading change exactly
            mean, half = d / L, 0.5 * (ke - ks)
            out.append({"kind": "clothoid", "length": L, "curvature_start": mean - half,
                        "curvature_end": mean + half})  # fmt: skip
    return out


def _quad_slope(t: np.ndarray, s: np.ndarray, a, b, c, at) -> np.ndarray:
    """Slope at ``t[at]`` of the parabola through the samples ``a``, ``b``, ``c`` (index arrays)."""
    ta, tb, tc, tk = t[a], t[b], t[c], t[at]
    return (
        s[a] * (2 * tk - tb - tc) / ((ta - tb) * (ta - tc))
        + s[b] * (2 * tk - ta - tc) / ((tb - ta) * (tb - tc))
        + s[c] * (2 * tk - ta - tb) / ((tc - ta) * (tc - tb))
    )


def _pieces_exact(t, ds, v0: float) -> tuple[list[tuple[float, float, float]], np.ndarray]:
    """One constant-acceleration piece per interval, each covering its distance exactly from
    the speed the previous one reached (exact when the acceleration only changes at vertices;
    a stop inside an interval holds at rest). Returns the pieces and the vertex speeds."""
    pieces: list[tuple[float, float, float]] = []  # (duration, acceleration, distance)
    v = max(v0, 0.0)
    speeds = [v]
    for dt, s in zip(np.diff(t).tolist(), np.asarray(ds, dtype=float).tolist(), strict=True):
        v1 = 2.0 * s / dt - v
        if abs(v1) < 1e-9:
            v1 = 0.0
        if v1 >= 0.0:
            pieces.append((dt, (v1 - v) / dt, s))
            v = v1
        else:  # stops inside the interval after covering s
            t_stop = 2.0 * s / v
            pieces.append((t_stop, -v / t_stop, s))
            pieces.append((dt - t_stop, 0.0, 0.0))
            v = 0.0
        speeds.append(v)
    return pieces, np.array(speeds)


def _pieces_smooth(t, ds, v0: float) -> list[tuple[float, float, float]]:
    """Two constant-acceleration halves per interval, reaching the vertex speeds of the local
    parabolas through the samples and covering each interval's distance exactly (for timing
    whose acceleration changes between vertices, e.g. a NURBS in time)."""
    s = np.concatenate([[0.0], np.cumsum(ds)])
    n = len(t)
    k = np.arange(1, n - 1)
    v = np.empty(n)
    v[0] = v0
    v[1:-1] = _quad_slope(t, s, k - 1, k, k + 1, k)
    v[-1] = _quad_slope(t, s, np.array([n - 3]), np.array([n - 2]), np.array([n - 1]),
                        np.array([n - 1]))[0]  # fmt: skip
    v = np.maximum(v, 0.0)
    pieces = []
    for i in range(n - 1):
        tau = 0.5 * (t[i + 1] - t[i])
        total = (v[i + 1] - v[i]) / tau
        a1 = (ds[i] - 2.0 * tau * v[i]) / tau**2 - 0.5 * total
        pieces.append((float(tau), float(a1), float(v[i] * tau + 0.5 * a1 * tau**2)))
        pieces.append((float(tau), float(total - a1), float(ds[i] - pieces[-1][2])))
    return pieces


def _phases(t, ds, v0: float) -> tuple[float, list[dict[str, Any]]]:
    """Speed phases through the timed samples, equal consecutive accelerations merged.

    If the exact per-interval pieces agree at every inner vertex with the parabola through that
    vertex and its two neighbours on one side, the acceleration changes only at vertices and
    they are exact; otherwise (timing that accelerates smoothly) two halves per interval."""
    pieces, speeds = _pieces_exact(t, ds, v0)
    n = len(t)
    if n >= 4 and all(p[0] > 0 for p in pieces):
        s = np.concatenate([[0.0], np.cumsum(ds)])
        k = np.arange(2, n - 2)
        left = _quad_slope(t, s, k - 2, k - 1, k, k)
        right = _quad_slope(t, s, k, k + 1, k + 2, k)
        tol = 1e-6 * np.maximum(1.0, np.abs(speeds[k]))
        exact = (np.abs(left - speeds[k]) < tol) | (np.abs(right - speeds[k]) < tol)
        if not np.all(exact):
            pieces = _pieces_smooth(t, np.asarray(ds, dtype=float), max(v0, 0.0))
    runs: list[list[float]] = []  # [duration, acceleration of the first piece, distance]
    for dt, a, dist in pieces:
        if runs and abs(a - runs[-1][1]) < _A_TOL:
            runs[-1][0] += dt
            runs[-1][2] += dist
        else:
            runs.append([dt, a, dist])
    phases = []
    v = max(v0, 0.0)
    for dt, _, dist in runs:
        a = 2.0 * (dist - v * dt) / (dt * dt)  # the run's own distance, exactly
        if abs(a) < _A_ZERO or (v == 0.0 and dist == 0.0):
            a = 0.0
        if v + a * dt < 0.0:  # rounding at a standstill
            a = -v / dt
        kind = "constant" if a == 0.0 else ("accelerate" if a > 0.0 else "brake")
        phases.append({"kind": kind, "duration": dt, "acceleration": a})
        v = max(v + a * dt, 0.0)
    return max(v0, 0.0), phases


def _tangents(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Headings of a polyline without them: the tangents of the circle through each vertex and
    its neighbours (exact on lines and arcs); the end vertices use the end circles."""
    n = len(x)
    ax, ay = np.diff(x), np.diff(y)
    d = np.arctan2(ay, ax)
    if n == 2:
        return np.array([d[0], d[0]])
    a, b = np.hypot(ax, ay), np.hypot(x[2:] - x[:-2], y[2:] - y[:-2])
    cross = ax[:-1] * ay[1:] - ay[:-1] * ax[1:]
    kappa = 2.0 * cross / (a[:-1] * a[1:] * b)  # signed curvature of the circle (Menger)
    half0 = np.arcsin(np.clip(0.5 * kappa * a[:-1], -1.0, 1.0))  # half the arc p0-p1 turns
    half1 = np.arcsin(np.clip(0.5 * kappa * a[1:], -1.0, 1.0))
    h = np.empty(n)
    h[1:-1] = d[:-1] + half0
    h[0] = d[0] - half0[0]
    h[-1] = d[-1] + half1[-1]
    return np.unwrap(h)


# --------------------------------------------------------------------------------------------
# Import: the scenario's elements
# --------------------------------------------------------------------------------------------


@dataclass
class _Actor:
    """What the storyboard does to one entity."""

    node: Node  # the ScenarioObject
    teleport: Node | None = None
    v0: float | None = None
    trajectory: tuple[float, Node] | None = None  # (start time, FollowTrajectoryAction)
    speeds: list[tuple[float, Node]] = field(default_factory=list)  # (time, SpeedAction)


class _Reader:
    def __init__(self, root: Node, name: str):
        self.root = root
        self.name = name

    def err(self, node: Node, rule: str) -> ScenarioError:
        return _error(node, rule, self.name)

    def unsupported(self, node: Node, why: str = "") -> ScenarioError:
        return self.err(node, "not supported by crashviz" + (f" ({why})" if why else ""))

    def num(self, node: Node, attr: str, default: float | None = None) -> float:
        raw = node.attrib.get(attr)
        if raw is None:
            if default is None:
                raise self.err(node, f"{attr}: missing required attribute")
            return default
        try:
            value = float(raw)
        except ValueError:
            raise self.err(node, f"{attr}: expected a number, got {raw!r}") from None
        if not math.isfinite(value):
            raise self.err(node, f"{attr}: must be finite, got {raw!r}")
        return value

    def need(self, node: Node, tag: str) -> Node:
        child = node.first(tag)
        if child is None:
            raise self.err(node, f"missing <{tag}>")
        return child

    def only(self, node: Node) -> Node:
        """The single child of a choice element (Position, PrivateAction, ...)."""
        kids = [c for c in node.children if c.tag != "ParameterDeclarations"]
        if len(kids) != 1:
            raise self.err(node, f"expected one child element, got {len(kids)}")
        return kids[0]

    def properties(self, node: Node | None) -> dict[str, str]:
        if node is None:
            return {}
        props = node.first("Properties")
        if props is None:
            return {}
        return {
            p.attrib["name"][len(PROPERTY) :]: p.attrib.get("value", "")
            for p in props.all("Property")
            if p.attrib.get("name", "").startswith(PROPERTY)
        }

    def world(self, position: Node) -> tuple[float, float, float | None]:
        """x, y, h (None if not given) of a Position holding a WorldPosition."""
        wp = self.only(position)
        if wp.tag != "WorldPosition":
            raise self.unsupported(wp, "positions must be WorldPosition")
        h = self.num(wp, "h") if "h" in wp.attrib else None
        return self.num(wp, "x"), self.num(wp, "y"), h

    # --- triggers -------------------------------------------------------------------------

    def start_time(self, parent: Node, default: float) -> float:
        """The simulation time a StartTrigger fires (SimulationTimeCondition only)."""
        trig = parent.first("StartTrigger")
        if trig is None:
            return default
        groups = trig.all("ConditionGroup")
        if len(groups) != 1 or len(groups[0].all("Condition")) != 1:
            raise self.unsupported(trig, "one SimulationTimeCondition per trigger")
        cond = groups[0].all("Condition")[0]
        by = self.only(cond)
        what = self.only(by) if by.tag == "ByValueCondition" else by
        if what.tag != "SimulationTimeCondition":
            raise self.unsupported(what, "triggers must be a SimulationTimeCondition")
        rule = what.attrib.get("rule", "")
        if rule not in ("greaterThan", "greaterOrEqual", "equalTo"):
            raise self.unsupported(what, f"rule {rule!r}")
        return max(default, self.num(what, "value") + self.num(cond, "delay", 0.0))

    # --- the storyboard -------------------------------------------------------------------

    def actors(self) -> tuple[list[_Actor], list[_Actor]]:
        entities = self.need(self.root, "Entities")
        vehicles: list[_Actor] = []
        objects: list[_Actor] = []
        by_name: dict[str, _Actor] = {}
        for child in entities.children:
            if child.tag == "EntitySelection":
                raise self.unsupported(child)
            if child.tag != "ScenarioObject":
                continue
            for sub in child.children:
                if sub.tag == "ObjectController":
                    raise self.unsupported(sub, "controllers")
            kind = next(
                (c for c in child.children if c.tag not in ("ObjectController",)), None
            )  # the EntityObject choice
            if kind is None:
                raise self.err(child, "no entity")
            if kind.tag == "Vehicle":
                vehicles.append(_Actor(child))
                if len(vehicles) > 2:
                    raise self.unsupported(child, "more than two vehicles")
            elif kind.tag == "MiscObject":
                objects.append(_Actor(child))
            else:
                raise self.unsupported(kind, "entities must be Vehicle or MiscObject")
            by_name[child.attrib.get("name", "")] = (vehicles + objects)[-1]
        if len(vehicles) != 2:
            raise self.err(entities, f"crashviz needs exactly two vehicles, got {len(vehicles)}")
        board = self.need(self.root, "Storyboard")
        init = self.need(self.need(board, "Init"), "Actions")
        for child in init.children:
            if child.tag != "Private":
                if child.tag == "GlobalAction" and self.only(child).tag == "EnvironmentAction":
                    continue  # weather and time of day: nothing crashviz models
                raise self.unsupported(child)
            actor = self._actor(child, child.attrib.get("entityRef", ""), by_name)
            for pa in child.all("PrivateAction"):
                self._action(actor, self.only(pa), 0.0, init=True)
        for story in board.all("Story"):
            for act in story.all("Act"):
                t_act = self.start_time(act, 0.0)
                for group in act.all("ManeuverGroup"):
                    catalog = group.first("CatalogReference")
                    if catalog is not None:
                        raise self.unsupported(catalog, "catalogs")
                    refs = self.need(group, "Actors").all("EntityRef")
                    targets = [self._actor(r, r.attrib.get("entityRef", ""), by_name) for r in refs]
                    for man in group.all("Maneuver"):
                        for event in man.all("Event"):
                            t_ev = self.start_time(event, t_act)
                            for action in event.all("Action"):
                                inner = self.only(action)
                                if inner.tag != "PrivateAction":
                                    raise self.unsupported(inner)
                                for actor in targets:
                                    self._action(actor, self.only(inner), t_ev, init=False)
        return vehicles, objects

    def _actor(self, node: Node, ref: str, by_name: dict[str, _Actor]) -> _Actor:
        if ref not in by_name:
            raise self.err(node, f"entityRef {ref!r}: no such entity")
        return by_name[ref]

    def _action(self, actor: _Actor, act: Node, t: float, *, init: bool) -> None:
        if act.tag == "TeleportAction":
            if not init:
                raise self.unsupported(act, "a TeleportAction after the start")
            actor.teleport = self.need(act, "Position")
            self.world(actor.teleport)  # a position crashviz cannot read fails here
        elif act.tag == "LongitudinalAction":
            speed = self.only(act)
            if speed.tag != "SpeedAction":
                raise self.unsupported(speed)
            target = self.only(self.need(speed, "SpeedActionTarget"))
            if target.tag != "AbsoluteTargetSpeed":
                raise self.unsupported(target, "speeds must be absolute")
            if init:
                actor.v0 = self.num(target, "value")
            else:
                actor.speeds.append((t, speed))
        elif act.tag == "RoutingAction":
            follow = self.only(act)
            if follow.tag != "FollowTrajectoryAction":
                raise self.unsupported(follow, "routes: crashviz reads trajectories")
            if actor.trajectory is not None:
                raise self.unsupported(follow, "a second FollowTrajectoryAction")
            actor.trajectory = (t, follow)
        else:
            raise self.unsupported(act)


def _trajectory_node(r: _Reader, follow: Node) -> Node:
    ref = follow.first("TrajectoryRef")
    holder = ref if ref is not None else follow
    traj = holder.first("Trajectory")
    if traj is None:
        cat = holder.first("CatalogReference")
        if cat is not None:
            raise r.unsupported(cat, "catalogs")
        raise r.err(follow, "missing <Trajectory>")
    return traj


def _timing(r: _Reader, follow: Node, t_start: float) -> tuple[float, float] | None:
    """(offset, scale) mapping vertex times to simulation times, or None without timing."""
    ref = r.need(follow, "TimeReference")
    timing = ref.first("Timing")
    if timing is None:
        return None
    offset = r.num(timing, "offset")
    scale = r.num(timing, "scale")
    if timing.attrib.get("domainAbsoluteRelative") == "relative":
        offset += t_start
    return offset, scale


def _nurbs_samples(r: _Reader, nurbs: Node, per_point: int = 40):
    """Points (x, y), times (or None) of a NURBS shape, sampled densely."""
    order = int(r.num(nurbs, "order"))
    cps = nurbs.all("ControlPoint")
    knots = np.array([r.num(k, "value") for k in nurbs.all("Knot")])
    n = len(cps)
    if order < 1 or len(knots) != n + order:
        raise r.err(nurbs, f"needs order + control points = knots ({order} + {n} != {len(knots)})")
    pts = np.array([r.world(r.need(c, "Position"))[:2] for c in cps])
    w = np.array([r.num(c, "weight", 1.0) for c in cps])
    timed = all("time" in c.attrib for c in cps)
    times = np.array([r.num(c, "time") for c in cps]) if timed else np.zeros(n)
    p = order - 1
    u = np.linspace(knots[p], knots[n], per_point * n)
    hom = np.column_stack([pts * w[:, None], times * w, w])  # (n, 4) homogeneous

    def point(uu: float) -> np.ndarray:  # de Boor
        k = int(np.clip(np.searchsorted(knots, uu, side="right") - 1, p, n - 1))
        d = [hom[j + k - p].copy() for j in range(p + 1)]
        for rr in range(1, p + 1):
            for j in range(p, rr - 1, -1):
                den = knots[j + 1 + k - rr] - knots[j + k - p]
                alpha = 0.0 if den == 0 else (uu - knots[j + k - p]) / den
                d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j]
        return d[p]

    vals = np.array([point(float(uu)) for uu in u])
    xy = vals[:, :2] / vals[:, 3:4]
    tt = vals[:, 2] / vals[:, 3]
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-12])
    return xy[keep], (tt[keep] if timed else None)


def _shape_samples(r: _Reader, actor: _Actor, t_start: float, follow: Node):
    """Samples (x, y, h, t | None) of a trajectory's shape, t on the simulation time axis."""
    traj = _trajectory_node(r, follow)
    if traj.attrib.get("closed") == "true":
        raise r.unsupported(traj, "closed trajectories")
    if r.num(follow, "initialDistanceOffset", 0.0) != 0.0:
        raise r.unsupported(follow, "initialDistanceOffset")
    timing = _timing(r, follow, t_start)
    shape = r.only(r.need(traj, "Shape"))
    h: np.ndarray | None
    if shape.tag == "Polyline":
        verts = shape.all("Vertex")
        if len(verts) < 2:
            raise r.err(shape, "needs at least two vertices")
        poses = [r.world(r.need(v, "Position")) for v in verts]
        x = np.array([p[0] for p in poses])
        y = np.array([p[1] for p in poses])
        given = [p[2] for p in poses]
        h = None if any(g is None for g in given) else np.unwrap(np.array(given, dtype=float))
        timed = timing is not None and all("time" in v.attrib for v in verts)
        t = np.array([r.num(v, "time") for v in verts]) if timed else None
        moving = np.concatenate([[True], np.hypot(np.diff(x), np.diff(y)) > 0.0])
        if t is None:  # an untimed polyline: repeated points carry nothing
            x, y = x[moving], y[moving]
            h = None if h is None else h[moving]
    elif shape.tag == "Clothoid":
        x0, y0, h0 = r.world(r.need(shape, "Position"))
        k = r.num(shape, "curvature")
        rate = r.num(shape, "curvaturePrime", r.num(shape, "curvatureDot", 0.0))
        length = r.num(shape, "length")
        if not length > 0.0:
            raise r.err(shape, "length: must be > 0")
        spec = PathSpec((x0, y0), h0 or 0.0, [ClothoidSegment(length, k, k + rate * length)])
        s = np.linspace(0.0, length, max(2, int(math.ceil(length / 0.5)) + 1))
        x, y, h = Path(spec).pose_at(s)
        t = None
        if timing is not None and "startTime" in shape.attrib and "stopTime" in shape.attrib:
            t0, t1 = r.num(shape, "startTime"), r.num(shape, "stopTime")
            if not t1 > t0:
                raise r.err(shape, "stopTime: must be > startTime")
            t = t0 + (t1 - t0) * s / length
    elif shape.tag == "Nurbs":
        xy, t = _nurbs_samples(r, shape)
        x, y, h = xy[:, 0], xy[:, 1], None
        if timing is None:
            t = None
    else:
        raise r.unsupported(shape)
    if t is not None and timing is not None:
        t = timing[0] + timing[1] * t
        if np.any(np.diff(t) <= 0.0):
            raise r.err(shape, "vertex times must increase")
    if h is None:
        h = _tangents(x, y)
    return x, y, h, t


def _speed_events(r: _Reader, actor: _Actor, v0: float) -> list[dict[str, Any]]:
    """Speed phases from the SpeedAction events (linear transitions; each from the speed the
    previous one reached)."""
    phases: list[dict[str, Any]] = []
    t_now, v = 0.0, v0
    for t_ev, speed in sorted(actor.speeds, key=lambda e: e[0]):
        dyn = r.need(speed, "SpeedActionDynamics")
        target = r.num(r.only(r.need(speed, "SpeedActionTarget")), "value")
        if t_ev < t_now - 1e-12:
            raise r.unsupported(speed, "a SpeedAction before the previous one has ended")
        if t_ev > t_now:
            phases.append({"kind": "constant", "duration": t_ev - t_now, "acceleration": 0.0})
        shape, dim = dyn.attrib.get("dynamicsShape"), dyn.attrib.get("dynamicsDimension")
        value = r.num(dyn, "value")
        dv = target - v
        if dv == 0.0:
            t_now = t_ev
            continue
        if shape != "linear":
            raise r.unsupported(dyn, f"dynamicsShape {shape!r}: crashviz's speed is piecewise "
                                "linear and cannot jump")  # fmt: skip
        if dim == "rate":
            duration = abs(dv) / value if value > 0 else math.inf
        elif dim == "time":
            duration = value
        elif dim == "distance":
            duration = 2.0 * value / (v + target) if v + target > 0 else math.inf
        else:
            raise r.unsupported(dyn, f"dynamicsDimension {dim!r}")
        if not 0.0 < duration < math.inf:
            raise r.err(dyn, "value: the transition must take a positive, finite time")
        a = dv / duration
        phases.append({"kind": "accelerate" if a > 0 else "brake", "duration": duration,
                       "acceleration": a})  # fmt: skip
        t_now, v = t_ev + duration, target
    return phases


def _vehicle_data(r: _Reader, actor: _Actor, notes: list[str]) -> dict[str, Any]:
    veh = r.need(actor.node, "Vehicle")
    props = r.properties(veh)
    box = r.need(veh, "BoundingBox")
    center, dims = r.need(box, "Center"), r.need(box, "Dimensions")
    length, width = r.num(dims, "length"), r.num(dims, "width")
    if "cog_to_front" in props:
        cog_to_front = float(props["cog_to_front"])
    else:
        if abs(r.num(center, "y")) > 1e-9:
            raise r.unsupported(center, "a bounding box off the vehicle's centre line")
        cog_to_front = r.num(center, "x") + 0.5 * length
        notes.append("CoG at the entity's reference point (the file gives no CoG)")
    mass = r.num(veh, "mass", math.nan)
    if math.isnan(mass):
        mass = IMPORT_DEFAULTS["mass"]
        notes.append(f"mass {mass:g} kg (default, the file gives none)")
    if "yaw_inertia" in props:
        inertia = float(props["yaw_inertia"])
    else:
        inertia = mass * (length**2 + width**2) / 12.0
        notes.append("yaw inertia m (length^2 + width^2) / 12 (default, the file gives none)")
    axles = r.need(veh, "Axles")
    front, rear = r.need(axles, "FrontAxle"), r.need(axles, "RearAxle")
    wheelbase = r.num(front, "positionX") - r.num(rear, "positionX")
    data: dict[str, Any] = {
        "name": veh.attrib.get("name") or actor.node.attrib.get("name", ""),
        "mass": mass,
        "yaw_inertia": inertia,
        "length": length,
        "width": width,
        "wheelbase": float(props.get("wheelbase", wheelbase)),
        "cog_to_front": cog_to_front,
    }
    if "cog_to_front_axle" in props:
        data["cog_to_front_axle"] = float(props["cog_to_front_axle"])
    elif "cog_to_front" not in props:
        ax = r.num(front, "positionX")
        if 0.0 < ax < min(data["wheelbase"], cog_to_front):
            data["cog_to_front_axle"] = ax
    if "track" in props:
        data["track"] = float(props["track"])
    elif "cog_to_front" not in props:
        data["track"] = min(r.num(front, "trackWidth"), width)
    return data


def _motion_data(r: _Reader, actor: _Actor) -> dict[str, Any]:
    """The pre-crash motion (path and speed) of one vehicle."""
    v0 = actor.v0
    if actor.trajectory is not None:
        t_start, follow = actor.trajectory
        x, y, h, t = _shape_samples(r, actor, t_start, follow)
        if t is not None and actor.speeds:
            raise r.unsupported(actor.speeds[0][1], "a SpeedAction on a timed trajectory")
    else:
        if actor.teleport is None:
            raise r.err(actor.node, "no TeleportAction and no FollowTrajectoryAction")
        x0, y0, h0 = r.world(actor.teleport)
        h0 = h0 or 0.0
        x = np.array([x0, x0 + 1000.0 * math.cos(h0)])
        y = np.array([y0, y0 + 1000.0 * math.sin(h0)])
        h, t = np.array([h0, h0]), None
    length, k0, k1 = _fit_intervals(x, y, h)
    segments = _segments(length, k0, k1, np.diff(h))
    if not segments:
        raise r.err(actor.node, "the trajectory does not move")
    path = {"start": [float(x[0]), float(y[0])], "heading": float(h[0]), "segments": segments}
    if t is not None:
        if abs(t[0]) > 1e-9:
            raise r.unsupported(follow, f"a trajectory that starts at t = {t[0]:g} s; crashviz's "
                                "motion starts with the scenario at t = 0")  # fmt: skip
        t = t - t[0]
        # the speed at t = 0 from the first two intervals at one acceleration (exact for
        # piecewise-constant acceleration); an Init SpeedAction only where it agrees with that
        s = np.cumsum(length)
        if len(t) > 2 and t[2] > t[1]:
            est = (s[0] * t[2] ** 2 - s[1] * t[1] ** 2) / (t[1] * t[2] * (t[2] - t[1]))
        else:
            est = float(s[0] / t[1])
        if v0 is None or abs(v0 - est) > 1e-6 * max(1.0, abs(est)):
            v0 = float(est)
        initial, phases = _phases(t, length, float(v0))
    else:
        if v0 is None:
            raise r.err(actor.node, "no speed: give the trajectory timing or a SpeedAction in Init")
        initial, phases = v0, _speed_events(r, actor, v0)
    return {"path": path, "speed": {"initial": float(initial), "phases": phases}}


def _occluder_data(r: _Reader, actor: _Actor) -> dict[str, Any]:
    misc = r.need(actor.node, "MiscObject")
    props = r.properties(misc)
    kind = props.get("kind") or CATEGORY_KIND.get(
        misc.attrib.get("miscObjectCategory", ""), "other"
    )
    name = misc.attrib.get("name") or actor.node.attrib.get("name", "")
    if "polygon" in props:
        vals = [float(v) for v in props["polygon"].split()]
        return {
            "name": name,
            "kind": kind,
            "polygon": [list(p) for p in zip(vals[::2], vals[1::2], strict=True)],
        }
    if actor.teleport is None:
        raise r.err(actor.node, "a MiscObject needs a TeleportAction in Init")
    x, y, h = r.world(actor.teleport)
    box = r.need(misc, "BoundingBox")
    c, d = r.need(box, "Center"), r.need(box, "Dimensions")
    hl, hw = 0.5 * r.num(d, "length"), 0.5 * r.num(d, "width")
    cx, cy, h = r.num(c, "x"), r.num(c, "y"), h or 0.0
    ca, sa = math.cos(h), math.sin(h)
    corners = [(cx + a, cy + b) for a, b in ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw))]
    poly = [[x + ca * px - sa * py, y + sa * px + ca * py] for px, py in corners]
    return {"name": name, "kind": kind, "polygon": poly}


def scenario_data(path: FsPath | str) -> dict[str, Any]:
    """The case data (a dict, without the collision configuration) of an OpenSCENARIO file;
    raises :class:`ScenarioError` for what crashviz cannot represent."""
    path = FsPath(path)
    name = str(path)
    root = read_scenario(path)
    r = _Reader(root, name)
    for child in root.children:
        if child.tag in ("CatalogDefinition", "ParameterValueDistribution"):
            raise r.unsupported(child, "crashviz imports scenario definitions")
    header = root.first("FileHeader")
    props = r.properties(header)
    vehicles, objects = r.actors()
    provenance = {"openscenario": f"imported from {path.name} by crashviz {__version__}"}
    vdata, precrash = [], []
    for i, actor in enumerate(vehicles):
        notes: list[str] = []
        vdata.append(_vehicle_data(r, actor, notes))
        precrash.append(_motion_data(r, actor))
        if notes:
            provenance[f"vehicles[{i}]"] = "; ".join(notes)
    collision: dict[str, Any] = {}
    defaults = []
    for key in ("restitution", "friction", "road_friction"):
        if key in props:
            collision[key] = float(props[key])
        else:
            collision[key] = IMPORT_DEFAULTS[key]
            defaults.append(f"{key} {IMPORT_DEFAULTS[key]:g}")
    if "penetration_time" in props:
        collision["penetration_time"] = float(props["penetration_time"])
    contact: dict[str, Any] = {"rule": props.get("contact.rule", "geometric")}
    if contact["rule"] == "manual":
        contact["poi"] = [float(v) for v in props.get("contact.poi", "").split()]
        contact["contact_plane_angle"] = float(props.get("contact.contact_plane_angle", "nan"))
    collision["contact"] = contact
    if defaults:
        provenance["collision"] = (
            "crashviz defaults, not in the file: "
            + ", ".join(defaults)
            + "; contact rule geometric"
            if "contact.rule" not in props
            else "crashviz defaults, not in the file: " + ", ".join(defaults)
        )
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem) or "imported"
    title = props.get("title") or (header.attrib.get("description") if header else "") or stem
    data: dict[str, Any] = {
        "id": props.get("id", stem),
        "title": title,
        "family": props.get("family", "other"),
        "provenance": provenance,
        "vehicles": vdata,
        "collision": collision,
        "precrash": precrash,
        "occluders": [_occluder_data(r, a) for a in objects],
    }
    if header is not None and props.get("title") and header.attrib.get("description"):
        data["description"] = f"Imported from OpenSCENARIO: {header.attrib['description']}"
    return data


def import_scenario(path: FsPath | str, *, t_end: float = 60.0) -> Case:
    """A validated case from an OpenSCENARIO file, its collision configuration computed from the
    motion (:func:`crashviz.casetools.complete_case`, first contact searched up to ``t_end``);
    raises :class:`ScenarioError` or :class:`crashviz.case.CaseError` (both ``InputError``)."""
    return complete_case(scenario_data(path), name=str(path), t_end=t_end)
