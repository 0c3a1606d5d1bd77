"""Export: cases and simulated runs as ASAM OpenSCENARIO 1.2 trajectory scenarios.

:func:`export_case` and :func:`export_run` write ``<id>.xosc`` and, where the case has road
lines, ``<id>.xodr`` (ASAM OpenDRIVE 1.7). Each vehicle is a ``Vehicle`` entity whose position is
its reference point as the standard defines it: the centre of the rear axle (``RearAxle
positionX = 0``; the front axle at the wheelbase, the bounding box centre relative to the rear
axle). The CoG lies ``crashviz.cog_x`` metres ahead of it (a ``Property``, with the other
crashviz vehicle data), so an importer that reads the properties gets the case back exactly and
one that does not (esmini, CARLA) still draws the box where crashviz's outline is. Occluders are
``MiscObject`` entities; the motion is one ``FollowTrajectoryAction`` per vehicle with absolute
timing, a ``Polyline`` whose vertices carry the reference-point pose and the time. Case exports
put a vertex every ``spacing`` seconds (default 0.05 s) and at every segment end, phase change
and standstill of the pre-crash motion; a simulated run puts a vertex at every replay frame. The
writer is our own (``xml.etree``): the files need exact float text (``repr``) for the round trip.
"""

from __future__ import annotations

import datetime
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import shapely

from crashviz import __version__
from crashviz.case.schema import Case, Occluder
from crashviz.io.openscenario.expressions import number_text as _f
from crashviz.sim.motion import CornerSegment

__all__ = [
    "DEFAULT_SPACING",
    "PROPERTY",
    "case_times",
    "export_case",
    "export_run",
    "opendrive_xml",
    "reference_offset",
    "scenario_xml",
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


def front_axle(v) -> float:
    """m from the CoG forward to the front axle: the vehicle's own, or the wheelbase centred in
    the outline (crashviz's run-out default)."""
    if v.cog_to_front_axle is not None:
        return float(v.cog_to_front_axle)
    return float(v.cog_to_front - 0.5 * (v.length - v.wheelbase))


def reference_offset(v) -> float:
    """m the CoG lies ahead of the OpenSCENARIO reference point, the rear-axle centre."""
    return float(v.wheelbase) - front_axle(v)


def _vehicle_entity(entities: ET.Element, v, ref_name: str) -> None:
    obj = _sub(entities, "ScenarioObject", name=ref_name)
    veh = _sub(obj, "Vehicle", name=v.name or ref_name, vehicleCategory="car", mass=_f(v.mass))
    box = _sub(veh, "BoundingBox")
    d = reference_offset(v)
    # relative to the rear-axle centre: the box centre lies d + cog_to_front - length / 2 ahead
    _sub(box, "Center", x=_f(d + v.cog_to_front - 0.5 * v.length), y="0",
         z=_f(0.5 * VEHICLE_HEIGHT))  # fmt: skip
    _sub(box, "Dimensions", width=_f(v.width), length=_f(v.length), height=_f(VEHICLE_HEIGHT))
    _sub(veh, "Performance", **PERFORMANCE)
    track = v.track if v.track is not None else 0.85 * v.width
    axles = _sub(veh, "Axles")
    for tag, x in (("FrontAxle", float(v.wheelbase)), ("RearAxle", 0.0)):
        _sub(axles, tag, maxSteering=_f(MAX_STEERING if tag == "FrontAxle" else 0.0),
             wheelDiameter=_f(WHEEL_DIAMETER), trackWidth=_f(track), positionX=_f(x),
             positionZ=_f(0.5 * WHEEL_DIAMETER))  # fmt: skip
    props: dict[str, Any] = {
        "cog_x": _f(d),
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
    """One vehicle's trajectory for the writer: vertex times, reference-point (rear-axle
    centre) poses, initial speed."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    h: np.ndarray
    v0: float


def _reference_track(v, t, x, y, h, v0: float) -> _Track:
    """A track of CoG poses moved back to the rear-axle centre (a rigid-body shift)."""
    d = reference_offset(v)
    x, y, h = (np.asarray(a, dtype=float) for a in (x, y, h))
    return _Track(t, x - d * np.cos(h), y - d * np.sin(h), h, v0)


def _corner_vertices(case: Case, i: int, t, x, y, h):
    """A corner of the path written as the same vertex twice, at one time, with the heading
    before and after the turn (so that an importer that joins vertex poses keeps the corner)."""
    m = case.motion(i)
    s_end, corners = 0.0, []
    for seg in m.path.spec.segments:
        if isinstance(seg, CornerSegment):
            corners.append((s_end, float(seg.angle)))
        s_end += float(seg.length)
    t_end = float(case.collision.time)
    for s_c, angle in corners:
        if s_c > float(m.distance_at(t_end)):
            continue
        t_c = float(_distance_inverse(m, np.array([s_c]), t_end)[0])
        k = int(np.argmin(np.abs(t - t_c)))
        if abs(t[k] - t_c) > MIN_GAP:
            continue
        t = np.insert(t, k, t[k])
        x, y = np.insert(x, k, x[k]), np.insert(y, k, y[k])
        h = np.insert(h, k, h[k] - angle)
    return t, x, y, h


def _case_tracks(case: Case, spacing: float) -> list[_Track]:
    tracks = []
    for i in range(2):
        t = case_times(case, i, spacing)
        x, y, h = case.motion(i).pose_at(t)
        t, x, y, h = _corner_vertices(case, i, t, x, y, h)
        tracks.append(
            _reference_track(case.vehicles[i], t, x, y, h, float(case.motion(i).speed_at(0.0)))
        )
    return tracks


def _header_properties(case: Case) -> dict[str, Any]:
    c = case.collision
    props: dict[str, Any] = {
        "version": __version__,
        "reference": "rear_axle",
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
    """Write a simulated run (a :class:`crashviz.sim.simulate.SimResult` recorded with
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
        tracks.append(
            _reference_track(case.vehicles[i], t[keep], pose[:, 0], pose[:, 1], pose[:, 2],
                             float(traj.speed[0, i]))
        )  # fmt: skip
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
