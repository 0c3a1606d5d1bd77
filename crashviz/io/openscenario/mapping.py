"""Import: an OpenSCENARIO 1.x scenario as a crashviz case.

What comes in (docs/openscenario.md has the element-by-element table):

- entities: ``Vehicle`` (inline or by ``CatalogReference``) and ``MiscObject`` (occluders);
  with more than two vehicles the pair is chosen by ``vehicles=(name1, name2)`` or, by default,
  the first pair whose outlines touch (the others are named in the provenance);
- the vehicle as the standard defines it: its position is the rear-axle centre and its bounding
  box and axles are relative to that point; crashviz's motion is that of the CoG, placed from
  the file's ``crashviz.*`` properties, or else at 0.478 of the wheelbase behind the front axle
  (the mean of crashviz's vehicle table, SAE 2006-01-0908 data); mass from ``Vehicle@mass`` or
  openPASS's ``Mass`` property, yaw inertia from ``MomentInertiaYaw`` or the table's ratio;
- the motion: ``TeleportAction`` + ``SpeedAction`` events, or a ``FollowTrajectoryAction``
  (``Polyline`` with straight legs, dense sampled polylines smoothed within a stated tolerance,
  ``Clothoid``, ``Nurbs``; timed or not) (:mod:`crashviz.io.openscenario.paths`);
- positions: world, lane, road and relative ones (:mod:`crashviz.io.openscenario.positions`);
- start triggers: ``SimulationTimeCondition`` and ``StoryboardElementStateCondition`` (start or
  end of another storyboard element), combined as the standard does (condition groups OR,
  conditions AND, delays), evaluated on the open-loop timeline;
- controllers that only declare driver properties are accepted with a note (crashviz drives
  the vehicle by the file's motion); a controller that is activated is refused.

Everything else is refused with a :class:`ScenarioError` naming the element, its line and why.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import shapely

from crashviz import __version__
from crashviz.case.generate import vehicle_ratios
from crashviz.case.schema import MIN_PRECRASH, Case, CaseError, convert_case
from crashviz.case.tools import collision_from_motion, complete_case
from crashviz.core.errors import Problem
from crashviz.io.openscenario import paths as pathfit
from crashviz.io.openscenario.catalogs import Catalogs
from crashviz.io.openscenario.positions import Positions
from crashviz.io.openscenario.writer import PROPERTY
from crashviz.io.openscenario.xmltree import Node, ScenarioError, assign_scopes, error, parse_file
from crashviz.sim.motion import ClothoidSegment, Path, PathSpec, SpeedProfile

__all__ = ["IMPORT_DEFAULTS", "import_scenario", "read_scenario", "scenario_data"]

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
    "mass": 1500.0,  # kg, when the Vehicle has no mass attribute and no Mass property
    "restitution": 0.1,
    "friction": 0.5,
    "road_friction": 0.8,
}
"""What an import uses where the file says nothing (also written to the case's provenance)."""

TRIGGERS = (
    "crashviz evaluates SimulationTimeCondition, StoryboardElementStateCondition and "
    "TraveledDistanceCondition triggers, on the open-loop timeline"
)
EXTENSION_S = 1.0  # s of travel: how far a trajectory's path goes on on its end curvature
EXTENSION_MIN = 2.0  # m
HEADING_AGREE = math.radians(10.0)  # a file's vertex heading is the car's if this close
TANGENT_WINDOW = 0.5  # m each side: the heading of a vertex without one, for the CoG shift


def read_scenario(path: FsPath | str) -> Node:
    """The parsed OpenSCENARIO file, parameter scopes assigned (values resolve when read)."""
    root = parse_file(path, "scenario")
    if root.tag != "OpenSCENARIO":
        raise error(root, "not an OpenSCENARIO file (the root must be <OpenSCENARIO>)")
    assign_scopes(root, None)
    return root


def _tangents(x: np.ndarray, y: np.ndarray, window: float = TANGENT_WINDOW) -> np.ndarray:
    """Headings of vertices that carry none: the slope at each vertex of the parabola in arc
    length through the points about ``window`` metres of path before and after it (its
    neighbours where the legs are longer; at the ends the two points after or before), so that
    1 cm rounding of dense samples moves a heading by about 0.01 rad, not 0.1; exact on lines,
    within (window kappa)^2 / 6 rad on arcs."""
    n = len(x)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    if n < 2 or s[-1] <= 0.0:
        return np.zeros_like(x)
    if n == 2:
        return np.full(n, math.atan2(y[1] - y[0], x[1] - x[0]))
    i = np.arange(n)
    lo = np.clip(np.minimum(np.searchsorted(s, s - window, side="right") - 1, i - 1), 0, n - 1)
    hi = np.clip(np.maximum(np.searchsorted(s, s + window, side="left"), i + 1), 0, n - 1)
    # three distinct nodes a < b < c around each vertex (shifted inwards at the ends)
    a = np.where(i == 0, 0, np.where(i == n - 1, np.minimum(lo, n - 3), lo))
    c = np.where(i == n - 1, n - 1, np.where(i == 0, np.maximum(hi, 2), hi))
    b = np.where(
        i == 0,
        np.maximum(1, (a + c) // 2),
        np.where(i == n - 1, np.minimum(n - 2, (a + c) // 2), i),
    )
    b = np.clip(b, a + 1, c - 1)
    sa, sb, sc, sk = s[a], s[b], s[c], s

    def slope(f: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return (
                f[a] * (2 * sk - sb - sc) / ((sa - sb) * (sa - sc))
                + f[b] * (2 * sk - sa - sc) / ((sb - sa) * (sb - sc))
                + f[c] * (2 * sk - sa - sb) / ((sc - sa) * (sc - sb))
            )

    dx, dy = slope(x), slope(y)
    chord = np.arctan2(y[c] - y[a], x[c] - x[a])
    h = np.where(np.isfinite(dx) & np.isfinite(dy), np.arctan2(dy, dx), chord)
    # an end vertex whose leg is longer than the window: that leg's direction (a polyline of
    # straight legs starts and ends along its legs)
    if s[1] - s[0] >= window:
        h[0] = math.atan2(y[1] - y[0], x[1] - x[0])
    if s[-1] - s[-2] >= window:
        h[-1] = math.atan2(y[-1] - y[-2], x[-1] - x[-2])
    return np.unwrap(h)


@dataclass
class _Actor:
    """One entity and what the storyboard does to it."""

    node: Node  # the ScenarioObject
    entity: Node  # the Vehicle / MiscObject (a catalog entry resolved)
    name: str
    teleport: Node | None = None
    v0: float | None = None
    trajectory: tuple[float, Node] | None = None  # (start time, FollowTrajectoryAction)
    speeds: list[tuple[float, Node]] = field(default_factory=list)  # (time, SpeedAction)
    notes: list[str] = field(default_factory=list)
    offset: float = 0.0  # m: the CoG ahead of the reference point


@dataclass
class _Element:
    """A storyboard element on the open-loop timeline."""

    kind: str  # "act", "maneuverGroup", "maneuver", "event", "action"
    node: Node
    parent: _Element | None
    children: list[_Element] = field(default_factory=list)
    start: float | None = None
    end: float | None = None
    busy: bool = False


class _Reader:
    def __init__(self, root: Node, path: FsPath, *, polyline: pathfit.Mode = "auto"):
        self.root = root
        self.path = path
        self.polyline = polyline
        self.catalogs = Catalogs(root, path)
        header = root.first("FileHeader")
        self.header = header
        self.by_crashviz = bool(self.properties(header)) or (
            header is not None and header.text("author").startswith("crashviz")
        )
        net = root.first("RoadNetwork")
        logic = net.first("LogicFile") if net is not None else None
        road = None
        if logic is not None and logic.text("filepath"):
            file = FsPath(logic.text("filepath"))
            road = (logic, file if file.is_absolute() else path.parent / file)
        self.positions = Positions(self.num, road, self._entity_pose)
        self.actors_by_name: dict[str, _Actor] = {}
        self.elements: dict[str, list[_Element]] = {}

    # --- attributes -----------------------------------------------------------------------

    def err(self, node: Node, rule: str) -> ScenarioError:
        return error(node, rule)

    def unsupported(self, node: Node, why: str = "") -> ScenarioError:
        return error(node, "not supported by crashviz" + (f" ({why})" if why else ""))

    def num(self, node: Node, attr: str, default: float | None = None) -> float:
        raw = node.get(attr)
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
        """The single child of a choice element (PrivateAction, ...)."""
        kids = [c for c in node.children if c.tag != "ParameterDeclarations"]
        if len(kids) != 1:
            raise self.err(node, f"expected one child element, got {len(kids)}")
        return kids[0]

    def all_properties(self, node: Node | None) -> dict[str, tuple[Node, str]]:
        if node is None:
            return {}
        props = node.first("Properties")
        if props is None:
            return {}
        return {p.text("name"): (p, p.text("value")) for p in props.all("Property")}

    def properties(self, node: Node | None) -> dict[str, str]:
        """The ``crashviz.*`` properties of an element, prefix removed."""
        return {
            k[len(PROPERTY) :]: v
            for k, (_, v) in self.all_properties(node).items()
            if k.startswith(PROPERTY)
        }

    def prop_num(self, node: Node, name: str) -> float | None:
        props = self.all_properties(node)
        if name not in props:
            return None
        p, raw = props[name]
        try:
            value = float(raw)
        except ValueError:
            raise self.err(p, f"value: {name} must be a number, got {raw!r}") from None
        if not math.isfinite(value):
            raise self.err(p, f"value: {name} must be finite, got {raw!r}")
        return value

    def pose(self, position: Node, *, init: bool = True) -> tuple[float, float, float | None]:
        return self.positions.pose(position, relative_ok=init)

    def _entity_pose(self, node: Node, name: str) -> tuple[float, float, float]:
        actor = self.actors_by_name.get(name)
        if actor is None:
            raise self.err(node, f"entityRef {name!r}: no such entity")
        if actor.teleport is None:
            raise self.err(node, f"entityRef {name!r}: that entity has no position in Init")
        x, y, h = self.pose(actor.teleport)
        return x, y, h or 0.0

    # --- entities -------------------------------------------------------------------------

    def entities(self) -> tuple[list[_Actor], list[_Actor]]:
        ents = self.need(self.root, "Entities")
        vehicles: list[_Actor] = []
        objects: list[_Actor] = []
        for child in ents.children:
            if child.tag == "EntitySelection":
                continue  # a named group; crashviz addresses entities by name
            if child.tag != "ScenarioObject":
                continue
            name = child.text("name")
            kind = next((c for c in child.children if c.tag != "ObjectController"), None)
            if kind is None:
                raise self.err(child, "no entity")
            if kind.tag == "CatalogReference":
                kind = self._catalog_entity(kind)
            actor = _Actor(child, kind, name)
            for sub in child.all("ObjectController"):
                self._controller(actor, sub)
            if kind.tag == "Vehicle":
                vehicles.append(actor)
            elif kind.tag == "MiscObject":
                objects.append(actor)
            elif kind.tag == "Pedestrian":
                actor.notes.append("a pedestrian: not part of crashviz's vehicle-vehicle model")
            else:
                raise self.unsupported(kind, "entities must be Vehicle or MiscObject")
            self.actors_by_name[name] = actor
        return vehicles, objects

    def _catalog_entity(self, ref: Node) -> Node:
        name = ref.text("catalogName")
        last: ScenarioError | None = None
        for kind in ("VehicleCatalog", "MiscObjectCatalog", "PedestrianCatalog"):
            if kind in self.catalogs.locations:
                try:
                    return self.catalogs.resolve(ref, kind)
                except ScenarioError as exc:  # not in this kind's files: try the next kind
                    if "no catalog named" not in str(exc):
                        raise
                    last = exc
        if last is not None:
            raise last
        raise self.err(ref, f"catalog {name!r}: the scenario's CatalogLocations name no "
                       "Vehicle, MiscObject or Pedestrian catalog")  # fmt: skip

    def _controller(self, actor: _Actor, oc: Node) -> None:
        ctrl = oc.first("Controller")
        if ctrl is None:
            ref = oc.first("CatalogReference")
            if ref is None:
                return
            ctrl = self.catalogs.resolve(ref, "ControllerCatalog")
        props = {k: v for k, (_, v) in self.all_properties(ctrl).items()}
        label = ctrl.text("name") or "controller"
        shown = ", ".join(f"{k}={v}" for k, v in sorted(props.items())[:4])
        actor.notes.append(
            f"controller {label!r} ({shown or 'no properties'}) declared and not used: crashviz "
            "moves the vehicle by the scenario's actions"
        )

    # --- the timeline ---------------------------------------------------------------------

    def _index(self, node: Node, kind: str, parent: _Element | None) -> _Element:
        el = _Element(kind, node, parent)
        if parent is not None:
            parent.children.append(el)
        self.elements.setdefault(node.text("name"), []).append(el)
        return el

    def start_of(self, el: _Element) -> float:
        if el.start is None:
            if el.busy:
                raise self.err(el.node, "its start trigger depends on itself")
            el.busy = True
            try:
                base = 0.0 if el.parent is None else self.start_of(el.parent)
                trig = el.node.first("StartTrigger")
                if el.kind in ("act", "event") and trig is not None:
                    el.start = max(base, self.trigger_time(trig))
                else:
                    el.start = base
            finally:
                el.busy = False
        return el.start

    def end_of(self, el: _Element) -> float:
        if el.end is None:
            if el.kind == "action":
                el.end = self.start_of(el) + self.duration(el)
            elif not el.children:
                el.end = self.start_of(el)
            else:
                el.end = max(self.end_of(c) for c in el.children)
        return el.end

    def duration(self, el: _Element) -> float:
        """How long an action runs on the open-loop timeline (inf if it never ends)."""
        inner = self.only(el.node)
        if inner.tag != "PrivateAction":
            return 0.0
        act = self.only(inner)
        if act.tag == "LongitudinalAction":
            speed = self.only(act)
            if speed.tag == "SpeedAction":
                dyn = self.need(speed, "SpeedActionDynamics")
                dim, value = dyn.text("dynamicsDimension"), self.num(dyn, "value")
                if dyn.text("dynamicsShape") == "step" or value == 0.0:
                    return 0.0
                if dim == "time":
                    return value
        if act.tag == "RoutingAction":
            follow = self.only(act)
            if follow.tag == "FollowTrajectoryAction":
                start = self.start_of(el)
                timing = self._timing(follow, start)
                shape = self.only(self.need(self._trajectory_node(follow), "Shape"))
                verts = shape.all("Vertex") if shape.tag == "Polyline" else []
                if timing is not None and verts and all(v.has("time") for v in verts):
                    return timing[0] + timing[1] * self.num(verts[-1], "time") - start
        raise self.unsupported(
            el.node, "a trigger waits for the end of this action, whose duration crashviz does "
            "not know on the open-loop timeline"
        )  # fmt: skip

    def trigger_time(self, trig: Node) -> float:
        """The simulation time a trigger fires: condition groups are OR, conditions AND."""
        groups = trig.all("ConditionGroup")
        if not groups:
            raise self.err(trig, "a trigger needs a ConditionGroup")
        return min(max(self._condition(c) for c in g.all("Condition")) for g in groups)

    def _condition(self, cond: Node) -> float:
        delay = self.num(cond, "delay", 0.0)
        by = self.only(cond)
        if by.tag == "ByEntityCondition":
            return self._entity_condition(by) + delay
        if by.tag != "ByValueCondition":
            raise self.unsupported(by, TRIGGERS)
        what = self.only(by)
        if what.tag == "SimulationTimeCondition":
            rule = what.text("rule")
            if rule not in ("greaterThan", "greaterOrEqual", "equalTo"):
                raise self.unsupported(what, f"rule {rule!r}: the trigger would fire at t = 0 "
                                       "or never")  # fmt: skip
            return self.num(what, "value") + delay
        if what.tag == "StoryboardElementStateCondition":
            ref = what.text("storyboardElementRef")
            state = what.text("state")
            found = self.elements.get(ref, [])
            if len(found) != 1:
                raise self.err(what, f"storyboardElementRef: {ref!r} names "
                               f"{len(found)} storyboard elements, expected one")  # fmt: skip
            el = found[0]
            if state in ("startTransition", "runningState"):
                return self.start_of(el) + delay
            if state in ("endTransition", "completeState", "stopTransition"):
                t = self.end_of(el)
                if not math.isfinite(t):
                    raise self.unsupported(what, f"{ref!r} never ends on the open-loop timeline")
                return t + delay
            raise self.unsupported(what, f"state {state!r}")
        raise self.unsupported(what, TRIGGERS)

    def _entity_condition(self, by: Node) -> float:
        """A ``TraveledDistanceCondition``: when the triggering entities (any or all) have
        travelled ``value`` metres since the start, by their open-loop speed."""
        ents = self.need(by, "TriggeringEntities")
        rule = ents.text("triggeringEntitiesRule", "any")
        cond = self.only(self.need(by, "EntityCondition"))
        if cond.tag != "TraveledDistanceCondition":
            raise self.unsupported(cond, TRIGGERS)
        value = self.num(cond, "value")
        refs = ents.all("EntityRef")
        if not refs:
            raise self.err(ents, "no EntityRef")
        times = [self._travel_time(r, self._actor(r, r.text("entityRef")), value) for r in refs]
        t = min(times) if rule == "any" else max(times)
        if not math.isfinite(t):
            raise self.unsupported(cond, f"the entity never travels {value:g} m on the "
                                   "open-loop timeline")  # fmt: skip
        return t

    def _travel_time(self, node: Node, actor: _Actor, value: float) -> float:
        if actor.trajectory is not None:
            raise self.unsupported(node, "a distance trigger on an entity that follows a "
                                   "trajectory")  # fmt: skip
        if actor.v0 is None:
            raise self.err(node, f"entityRef {actor.name!r}: no speed in Init")
        speeds = []
        for els in self.elements.values():
            for el in els:
                if el.kind != "action" or not self._targets(el, actor):
                    continue
                inner = self.only(el.node)
                act = self.only(inner) if inner.tag == "PrivateAction" else None
                if act is None or act.tag != "LongitudinalAction":
                    continue
                try:
                    speeds.append((self.start_of(el), self.only(act)))
                except ScenarioError as exc:
                    if "depends on itself" not in str(exc):
                        raise
                    # the event waits for this very distance: it starts after it
        probe = _Actor(actor.node, actor.entity, actor.name, v0=actor.v0, speeds=speeds)
        phases = _speed_events(self, probe, actor.v0)
        prof = SpeedProfile(actor.v0, [(p["duration"], p["acceleration"]) for p in phases])
        t_hi = max(60.0, prof.end_time + 60.0)
        if float(prof.distance_at(t_hi)) < value:
            return math.inf
        lo, hi = 0.0, t_hi
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if float(prof.distance_at(mid)) < value else (lo, mid)
        return hi

    def _targets(self, el: _Element, actor: _Actor) -> bool:
        group = el
        while group.parent is not None and group.kind != "maneuverGroup":
            group = group.parent
        actors = group.node.first("Actors")
        return actors is not None and any(
            r.text("entityRef") == actor.name for r in actors.all("EntityRef")
        )

    # --- the storyboard -------------------------------------------------------------------

    def storyboard(self) -> None:
        board = self.need(self.root, "Storyboard")
        init = self.need(self.need(board, "Init"), "Actions")
        for child in init.children:
            if child.tag != "Private":
                if child.tag == "GlobalAction":
                    continue  # environment, traffic, parameters: nothing crashviz models
                if child.tag == "UserDefinedAction":
                    continue
                raise self.unsupported(child)
            actor = self._actor(child, child.text("entityRef"))
            for pa in child.all("PrivateAction"):
                self._init_action(actor, self.only(pa))
        acts: list[_Element] = []
        for story in board.all("Story"):
            for act in story.all("Act"):
                a = self._index(act, "act", None)
                acts.append(a)
                for group in act.all("ManeuverGroup"):
                    g = self._index(group, "maneuverGroup", a)
                    mans = list(group.all("Maneuver"))
                    for ref in group.all("CatalogReference"):
                        mans.append(self.catalogs.resolve(ref, "ManeuverCatalog"))
                    for man in mans:
                        m = self._index(man, "maneuver", g)
                        for event in man.all("Event"):
                            e = self._index(event, "event", m)
                            for action in event.all("Action"):
                                self._index(action, "action", e)
        for a in acts:
            for g in a.children:
                refs = self.need(g.node, "Actors").all("EntityRef")
                targets = [self._actor(r, r.text("entityRef")) for r in refs]
                for m in g.children:
                    for e in m.children:
                        t_ev = self.start_of(e)
                        for step in e.children:
                            inner = self.only(step.node)
                            if inner.tag == "GlobalAction" or inner.tag == "UserDefinedAction":
                                continue
                            if inner.tag != "PrivateAction":
                                raise self.unsupported(inner)
                            for actor in targets:
                                self._action(actor, self.only(inner), t_ev)

    def _actor(self, node: Node, ref: str) -> _Actor:
        if ref not in self.actors_by_name:
            raise self.err(node, f"entityRef {ref!r}: no such entity")
        return self.actors_by_name[ref]

    def _init_action(self, actor: _Actor, act: Node) -> None:
        if act.tag == "TeleportAction":
            actor.teleport = self.need(act, "Position")
            self.pose(actor.teleport)  # a position crashviz cannot read fails here
        elif act.tag == "LongitudinalAction":
            speed = self.only(act)
            if speed.tag != "SpeedAction":
                raise self.unsupported(speed)
            target = self.only(self.need(speed, "SpeedActionTarget"))
            if target.tag != "AbsoluteTargetSpeed":
                raise self.unsupported(target, "speeds in Init must be absolute")
            actor.v0 = self.num(target, "value")
        elif act.tag == "RoutingAction":
            self._action(actor, act, 0.0)
        elif act.tag == "ControllerAction":
            self._controller_action(actor, act)
        elif act.tag in ("VisibilityAction", "AppearanceAction"):
            actor.notes.append(f"<{act.tag}> in Init ignored (nothing crashviz models)")
        else:
            raise self.unsupported(act)

    def _controller_action(self, actor: _Actor, act: Node) -> None:
        inner = self.only(act)
        if inner.tag in ("ActivateControllerAction",) or (
            inner.tag == "AssignControllerAction" and inner.first("Controller") is not None
        ):
            raise self.unsupported(inner, "a controller that drives the vehicle: crashviz "
                                   "moves it by the scenario's open-loop actions")  # fmt: skip
        raise self.unsupported(inner)

    def _action(self, actor: _Actor, act: Node, t: float) -> None:
        if act.tag == "TeleportAction":
            raise self.unsupported(act, "a TeleportAction after the start")
        if act.tag == "LongitudinalAction":
            speed = self.only(act)
            if speed.tag != "SpeedAction":
                raise self.unsupported(speed)
            target = self.only(self.need(speed, "SpeedActionTarget"))
            if target.tag != "AbsoluteTargetSpeed":
                raise self.unsupported(target, "speeds must be absolute")
            actor.speeds.append((t, speed))
        elif act.tag == "RoutingAction":
            follow = self.only(act)
            if follow.tag != "FollowTrajectoryAction":
                raise self.unsupported(follow, "routes: crashviz reads trajectories")
            if actor.trajectory is not None:
                raise self.unsupported(follow, "a second FollowTrajectoryAction")
            actor.trajectory = (t, follow)
        elif act.tag == "ControllerAction":
            self._controller_action(actor, act)
        else:
            raise self.unsupported(act)

    # --- trajectories ---------------------------------------------------------------------

    def _trajectory_node(self, follow: Node) -> Node:
        ref = follow.first("TrajectoryRef")
        holder = ref if ref is not None else follow
        traj = holder.first("Trajectory")
        if traj is None:
            cat = holder.first("CatalogReference")
            if cat is not None:
                return self.catalogs.resolve(cat, "TrajectoryCatalog")
            raise self.err(follow, "missing <Trajectory>")
        return traj

    def _timing(self, follow: Node, t_start: float) -> tuple[float, float] | None:
        """(offset, scale) mapping vertex times to simulation times, or None without timing."""
        ref = self.need(follow, "TimeReference")
        timing = ref.first("Timing")
        if timing is None:
            return None
        offset = self.num(timing, "offset")
        scale = self.num(timing, "scale")
        if timing.text("domainAbsoluteRelative") == "relative":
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
    pts = np.array([r.pose(r.need(c, "Position"), init=False)[:2] for c in cps])
    w = np.array([r.num(c, "weight", 1.0) for c in cps])
    timed = all(c.has("time") for c in cps)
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


def _shape_samples(r: _Reader, t_start: float, follow: Node):
    """Samples (x, y, h | None, t | None, kind) of a trajectory's shape (reference point), t
    on the simulation time axis; kind is the shape's tag."""
    traj = r._trajectory_node(follow)
    if traj.text("closed") == "true":
        raise r.unsupported(traj, "closed trajectories")
    if r.num(follow, "initialDistanceOffset", 0.0) != 0.0:
        raise r.unsupported(follow, "initialDistanceOffset")
    timing = r._timing(follow, t_start)
    shape = r.only(r.need(traj, "Shape"))
    h: np.ndarray | None
    if shape.tag == "Polyline":
        verts = shape.all("Vertex")
        if len(verts) < 2:
            raise r.err(shape, "needs at least two vertices")
        poses = [r.pose(r.need(v, "Position"), init=False) for v in verts]
        x = np.array([p[0] for p in poses])
        y = np.array([p[1] for p in poses])
        given = [p[2] for p in poses]
        h = None if any(g is None for g in given) else np.unwrap(np.array(given, dtype=float))
        timed = timing is not None and all(v.has("time") for v in verts)
        t = np.array([r.num(v, "time") for v in verts]) if timed else None
        if t is None:  # an untimed polyline: repeated points carry nothing
            moving = np.concatenate([[True], np.hypot(np.diff(x), np.diff(y)) > 0.0])
            x, y = x[moving], y[moving]
            h = None if h is None else h[moving]
    elif shape.tag == "Clothoid":
        x0, y0, h0 = r.pose(r.need(shape, "Position"), init=False)
        k = r.num(shape, "curvature")
        rate = r.num(shape, "curvaturePrime", r.num(shape, "curvatureDot", 0.0))
        length = r.num(shape, "length")
        if not length > 0.0:
            raise r.err(shape, "length: must be > 0")
        spec = PathSpec((x0, y0), h0 or 0.0, [ClothoidSegment(length, k, k + rate * length)])
        s = np.linspace(0.0, length, max(2, int(math.ceil(length / 0.5)) + 1))
        x, y, h = Path(spec).pose_at(s)
        t = None
        if timing is not None and shape.has("startTime") and shape.has("stopTime"):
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
        if np.any(np.diff(t) < 0.0):
            raise r.err(shape, "vertex times must not decrease")
    return x, y, h, t, shape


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
        shape, dim = dyn.text("dynamicsShape"), dyn.text("dynamicsDimension")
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


def _vehicle_data(r: _Reader, actor: _Actor) -> dict[str, Any]:
    """The crashviz vehicle of a ``Vehicle`` entity; sets ``actor.offset`` (CoG ahead of the
    reference point) and adds notes for every default."""
    veh, notes = actor.entity, actor.notes
    props = r.properties(veh)
    box = r.need(veh, "BoundingBox")
    center, dims = r.need(box, "Center"), r.need(box, "Dimensions")
    length, width = r.num(dims, "length"), r.num(dims, "width")
    if abs(r.num(center, "y", 0.0)) > 1e-9:
        raise r.unsupported(center, "a bounding box off the vehicle's centre line")
    cx = r.num(center, "x")
    axles = r.need(veh, "Axles")
    front, rear = r.need(axles, "FrontAxle"), r.need(axles, "RearAxle")
    fx, rx = r.num(front, "positionX"), r.num(rear, "positionX")
    axle_ratio, _, inertia_ratio = vehicle_ratios()
    data: dict[str, Any] = {"name": veh.text("name") or actor.name, "length": length,
                            "width": width}  # fmt: skip
    if "cog_x" in props or "cog_to_front" in props:  # written by crashviz
        d = float(props.get("cog_x", "0"))  # files before the rear-axle reference: CoG there
        data["cog_to_front"] = float(props["cog_to_front"])
        data["wheelbase"] = float(props.get("wheelbase", fx - rx))
        for key in ("cog_to_front_axle", "track"):
            if key in props:
                data[key] = float(props[key])
    else:
        wheelbase = fx - rx
        if not wheelbase > 0.0:
            raise r.err(front, f"positionX: the front axle ({fx:g} m) must lie ahead of the "
                        f"rear axle ({rx:g} m)")  # fmt: skip
        to_axle = axle_ratio * wheelbase
        d = fx - to_axle  # the CoG in the reference frame (the rear-axle centre)
        data["wheelbase"] = wheelbase
        data["cog_to_front_axle"] = to_axle
        data["cog_to_front"] = cx + 0.5 * length - d
        data["track"] = min(r.num(front, "trackWidth", 0.85 * width), width)
        notes.append(
            f"CoG {d:.3f} m ahead of the reference point, at {axle_ratio:.3f} of the wheelbase "
            "behind the front axle (the mean of crashviz's vehicle table, SAE 2006-01-0908; the "
            "file gives no CoG)"
        )
        if abs(rx) > 1e-9:
            notes.append(f"the reference point lies {-rx:g} m ahead of the rear axle "
                         "(RearAxle positionX)")  # fmt: skip
    mass = r.num(veh, "mass", math.nan)
    if math.isnan(mass):
        found = r.prop_num(veh, "Mass")
        if found is not None:
            mass = found
            notes.append("mass from the Mass property")
        else:
            mass = IMPORT_DEFAULTS["mass"]
            notes.append(f"mass {mass:g} kg (default, the file gives none)")
    data["mass"] = mass
    if "yaw_inertia" in props:
        data["yaw_inertia"] = float(props["yaw_inertia"])
    else:
        found = r.prop_num(veh, "MomentInertiaYaw")
        if found is not None and found > 0.0:
            data["yaw_inertia"] = found
            notes.append("yaw inertia from the MomentInertiaYaw property")
        else:
            data["yaw_inertia"] = inertia_ratio * mass * (length**2 + width**2) / 12.0
            notes.append(f"yaw inertia {inertia_ratio:.3f} m (length^2 + width^2) / 12 (the "
                         "ratio of crashviz's vehicle table; the file gives none)")  # fmt: skip
    actor.offset = d
    return data


def _end_curvature(segments: list[dict[str, Any]]) -> float:
    for seg in reversed(segments):
        if seg["kind"] == "arc":
            return 1.0 / float(seg["radius"])
        if seg["kind"] == "clothoid":
            return float(seg["curvature_end"])
        if seg["kind"] == "line":
            return 0.0
    return 0.0


def _extend(path: dict[str, Any], speed: dict[str, Any] | None, notes: list[str]) -> None:
    """A trajectory's path continued on its end curvature for ``EXTENSION_S`` of travel at the
    end speed (at least ``EXTENSION_MIN`` m), then straight as every path: a recording that
    ends at the crash keeps turning through the 30 ms of penetration as it turned into it."""
    k = _end_curvature(path["segments"])
    v_end = float(speed["initial"]) if speed else 0.0
    if speed:
        v_end = max(0.0, v_end + sum(p["duration"] * p["acceleration"] for p in speed["phases"]))
    length = max(EXTENSION_MIN, EXTENSION_S * v_end)
    if abs(k) < 1e-9:
        last = path["segments"][-1]
        if last["kind"] == "line":
            last["length"] = float(last["length"]) + length
        else:
            path["segments"].append({"kind": "line", "length": length})
        notes.append("the path goes on straight beyond the trajectory's end")
        return
    length = min(length, 0.5 * math.pi / abs(k))  # at most a quarter turn
    path["segments"].append({"kind": "arc", "length": length, "radius": 1.0 / k})
    notes.append(f"the path goes on {length:.1f} m beyond the trajectory's end on its end "
                 f"curvature ({k:.4f} 1/m), then straight")  # fmt: skip


def _shift_headings(x, y, h, notes: list[str]) -> np.ndarray:
    """The headings by which vertices move from the reference point to the CoG: the file's
    where they agree with the path's direction (:func:`_tangents`) within
    ``HEADING_AGREE``, else the path's (a file that writes h = 0 everywhere, or a polyline of
    straight legs whose vertex headings are those of one leg)."""
    est = _tangents(x, y)
    if h is None:
        return est
    off = np.abs((np.asarray(h) - est + math.pi) % (2 * math.pi) - math.pi) > HEADING_AGREE
    moving = np.concatenate([np.hypot(np.diff(x), np.diff(y)) > 0.0, [True]])
    off &= moving
    if np.any(off):
        notes.append(f"{int(off.sum())} of {len(x)} vertex headings differ from the path's "
                     f"direction by more than {math.degrees(HEADING_AGREE):g} deg: the CoG is "
                     "placed along the path's direction there")  # fmt: skip
    return np.where(off, est, h)


def _to_cog(x, y, h, d: float):
    """Reference-point samples moved forward by ``d`` along their headings (a rigid shift)."""
    if d == 0.0:
        return x, y
    return x + d * np.cos(h), y + d * np.sin(h)


def _motion_data(r: _Reader, actor: _Actor) -> dict[str, Any]:
    """The pre-crash motion (path and speed) of one vehicle's CoG."""
    v0 = actor.v0
    d = actor.offset
    if actor.trajectory is not None:
        t_start, follow = actor.trajectory
        x, y, h, t, shape = _shape_samples(r, t_start, follow)
        if t is not None and actor.speeds:
            raise r.unsupported(actor.speeds[0][1], "a SpeedAction on a timed trajectory")
        if t is not None:
            if abs(t[0]) > 1e-9:
                raise r.unsupported(follow, f"a trajectory that starts at t = {t[0]:g} s; "
                                    "crashviz's motion starts with the scenario at t = 0")  # fmt: skip
            t = t - t[0]
        h_shift = _shift_headings(x, y, h, actor.notes) if d != 0.0 else h
        cx, cy = _to_cog(x, y, h_shift, d)
        mode: pathfit.Mode = r.polyline if shape.tag == "Polyline" else "clothoid"
        try:
            fit = pathfit.polyline_motion(
                cx, cy, h if (d == 0.0 or r.by_crashviz) else None, t, mode=mode,
                written_by_crashviz=r.by_crashviz or shape.tag != "Polyline",
            )  # fmt: skip
        except ValueError as exc:
            raise r.err(shape, str(exc)) from None
        actor.notes.extend(fit.notes)
        path, speed = fit.path, fit.speed
        _extend(path, speed, actor.notes)
        if speed is not None and v0 is not None:
            if abs(v0 - speed["initial"]) > 0.05 * max(1.0, abs(speed["initial"])):
                actor.notes.append(f"the Init speed {v0:g} m/s differs from the trajectory's "
                                   f"timing ({speed['initial']:.3f} m/s): the timing is used")  # fmt: skip
        if speed is None:
            if v0 is None:
                raise r.err(actor.node, "no speed: give the trajectory timing or a SpeedAction "
                            "in Init")  # fmt: skip
            speed = {"initial": float(v0), "phases": _speed_events(r, actor, v0)}
    else:
        if actor.teleport is None:
            raise r.err(actor.node, f"{actor.name}: no TeleportAction and no "
                        "FollowTrajectoryAction" + (" (choose the pair with --vehicles)"
                                                    if len(r.actors_by_name) > 2 else ""))  # fmt: skip
        x0, y0, h0 = r.pose(actor.teleport)
        h0 = h0 or 0.0
        x0, y0 = x0 + d * math.cos(h0), y0 + d * math.sin(h0)
        path = {"start": [float(x0), float(y0)], "heading": float(h0),
                "segments": [{"kind": "line", "length": 1000.0}]}  # fmt: skip
        if v0 is None:
            raise r.err(actor.node, "no speed: give the trajectory timing or a SpeedAction in Init")
        speed = {"initial": float(v0), "phases": _speed_events(r, actor, v0)}
    return {"path": path, "speed": speed}


def _occluder_data(r: _Reader, actor: _Actor) -> dict[str, Any]:
    misc = actor.entity
    props = r.properties(misc)
    kind = props.get("kind") or CATEGORY_KIND.get(misc.text("miscObjectCategory"), "other")
    name = misc.text("name") or actor.name
    if "polygon" in props:
        vals = [float(v) for v in props["polygon"].split()]
        return {
            "name": name,
            "kind": kind,
            "polygon": [list(p) for p in zip(vals[::2], vals[1::2], strict=True)],
        }
    if actor.teleport is None:
        raise r.err(actor.node, "a MiscObject needs a TeleportAction in Init")
    x, y, h = r.pose(actor.teleport)
    box = r.need(misc, "BoundingBox")
    c, dm = r.need(box, "Center"), r.need(box, "Dimensions")
    hl, hw = 0.5 * r.num(dm, "length"), 0.5 * r.num(dm, "width")
    cx, cy, h = r.num(c, "x"), r.num(c, "y"), h or 0.0
    ca, sa = math.cos(h), math.sin(h)
    corners = [(cx + a, cy + b) for a, b in ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw))]
    poly = [[x + ca * px - sa * py, y + sa * px + ca * py] for px, py in corners]
    return {"name": name, "kind": kind, "polygon": poly}


def _collision_settings(r: _Reader, props: dict[str, str], provenance: dict[str, str]):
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
        provenance["collision"] = "crashviz defaults, not in the file: " + ", ".join(defaults)
        if "contact.rule" not in props:
            provenance["collision"] += "; contact rule geometric"
    return collision


def scenario_data(
    path: FsPath | str,
    *,
    vehicles: tuple[str, str] | None = None,
    polyline: pathfit.Mode = "auto",
    t_end: float = 60.0,
) -> dict[str, Any]:
    """The case data (a dict, without the collision configuration) of an OpenSCENARIO file;
    raises :class:`ScenarioError` for what crashviz cannot represent. ``vehicles`` names the
    two vehicles (by ScenarioObject name) where the file has more; by default the first pair
    whose outlines touch before ``t_end``. ``polyline``: how polylines are read (``auto``,
    ``legs``, ``sampled``, ``clothoid``; :func:`crashviz.io.openscenario.paths.polyline_motion`)."""
    path = FsPath(path)
    root = read_scenario(path)
    for child in root.children:
        if child.tag in ("CatalogDefinition", "ParameterValueDistribution", "Catalog"):
            raise error(child, "not supported by crashviz (crashviz imports scenario "
                        "definitions, not catalogs or distributions)")  # fmt: skip
    r = _Reader(root, path, polyline=polyline)
    props = r.properties(r.header)
    cars, objects = r.entities()
    r.storyboard()
    names = [a.name for a in cars]
    if vehicles is not None:
        missing = [n for n in vehicles if n not in names]
        if missing or len(set(vehicles)) != 2:
            raise ScenarioError(Problem("--vehicles", f"{','.join(vehicles)}: name two of the "
                                        f"scenario's vehicles ({', '.join(names)})",
                                        str(path)))  # fmt: skip
        chosen = [next(a for a in cars if a.name == n) for n in vehicles]
    elif len(cars) < 2:
        raise error(r.need(root, "Entities"), f"crashviz needs two vehicles, the scenario has "
                    f"{len(cars)}")  # fmt: skip
    else:
        chosen = cars
    built = {}
    for a in chosen:
        built[a.name] = (_vehicle_data(r, a), _motion_data(r, a))
    provenance: dict[str, str] = {
        "openscenario": f"imported from {path.name} by crashviz {__version__}"
    }
    collision = _collision_settings(r, props, provenance)
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem) or "imported"
    header = r.header
    title = props.get("title") or (header.text("description") if header else "") or stem
    data: dict[str, Any] = {
        "id": props.get("id", stem),
        "title": title,
        "family": props.get("family", "other"),
        "provenance": provenance,
        "vehicles": [],
        "collision": collision,
        "precrash": [],
        "occluders": [_occluder_data(r, a) for a in objects],
    }
    if header is not None and props.get("title") and header.text("description"):
        data["description"] = f"Imported from OpenSCENARIO: {header.text('description')}"
    pair = [a.name for a in chosen]
    if len(chosen) > 2:
        pair = _first_pair(data, built, [a.name for a in chosen], t_end, path)
    others = [n for n in names if n not in pair]
    for i, n in enumerate(pair):
        v, m = built[n]
        data["vehicles"].append(v)
        data["precrash"].append(m)
        notes = next(a for a in chosen if a.name == n).notes
        provenance[f"vehicles[{i}]"] = "; ".join([f"entity {n!r}", *notes])
    if others:
        provenance["entities"] = (
            f"vehicles {', '.join(repr(o) for o in others)} not imported (crashviz models one "
            f"vehicle pair: {pair[0]!r} and {pair[1]!r}"
            + (", the first pair to touch)" if vehicles is None else ", chosen by --vehicles)")
        )
    return data


def _with_lead_in(data: dict[str, Any], lead: float) -> dict[str, Any]:
    """Every vehicle's motion extended ``lead`` seconds back in time: straight along its start
    heading at its start speed (case time = scenario time + ``lead``)."""
    out = copy.deepcopy(data)
    for pre in out["precrash"]:
        path, speed = pre["path"], pre["speed"]
        back = float(speed["initial"]) * lead
        h = float(path["heading"])
        x, y = path["start"]
        path["start"] = [x - back * math.cos(h), y - back * math.sin(h)]
        if back > 0.0:
            path["segments"] = [{"kind": "line", "length": back}, *path["segments"]]
        speed["phases"] = [{"kind": "constant", "duration": lead, "acceleration": 0.0},
                           *speed["phases"]]  # fmt: skip
    return out


def _complete(data: dict[str, Any], name: str, t_end: float) -> Case:
    """:func:`crashviz.case.tools.complete_case`, with a lead-in where the scenario's first
    contact comes sooner than the 5 s a case needs before it (the paper's simulations start 5 s
    before the crash): the motions are extended back in time so that first contact falls at
    5 s, and the provenance says by how much."""
    try:
        return complete_case(data, name=name, t_end=t_end)
    except CaseError as exc:
        if not any("first_contact_time: must be >=" in m for m in exc.messages):
            raise
    found = _first_contact(data, t_end)
    if found is None:
        raise CaseError(Problem("precrash", "no first contact", name))
    lead = math.ceil((MIN_PRECRASH - found + 1e-9) * 1000.0) / 1000.0
    data = _with_lead_in(data, lead)
    data["provenance"]["lead_in"] = (
        f"the scenario's first contact is at t = {found:.3f} s; crashviz starts 5 s before it, "
        f"so every vehicle's motion is extended {lead:.3f} s back in time at its start speed "
        f"and heading (case time = scenario time + {lead:.3f} s)"
    )
    return complete_case(data, name=name, t_end=t_end + lead)


def _first_contact(data: dict[str, Any], t_end: float) -> float | None:
    case = _placeholder_case(data)
    if case is None:
        return None
    found = collision_from_motion(list(case.vehicles), list(case.motions()), t_end)
    return None if found is None else found[0]


def _placeholder_case(data: dict[str, Any]):
    raw = copy.deepcopy(data)
    raw["collision"].update(
        time=0.0, first_contact_time=0.0,
        vehicles=[{"position": [0.0, 0.0], "heading": 0.0, "velocity": [0.0, 0.0]}] * 2,
    )  # fmt: skip
    case, _ = convert_case(raw)
    return case


def _pair_data(data: dict[str, Any], built, a: str, b: str) -> dict[str, Any]:
    out = copy.deepcopy(data)
    out["vehicles"] = [built[a][0], built[b][0]]
    out["precrash"] = [built[a][1], built[b][1]]
    return out


def _first_pair(data, built, names: list[str], t_end: float, path: FsPath) -> list[str]:
    """The pair of vehicles whose outlines touch first."""
    best: tuple[float, list[str]] | None = None
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            t = _first_contact(_pair_data(data, built, a, b), t_end)
            if t is None:
                continue
            if best is None or t < best[0]:
                best = (t, [a, b])
    if best is None:
        raise ScenarioError(Problem("Entities", f"no two of the vehicles ({', '.join(names)}) "
                                    f"touch between t = 0 and {t_end:g} s", str(path)))  # fmt: skip
    return best[1]


def smallest_gap(data: dict[str, Any], t_end: float, dt: float = 0.05) -> tuple[float, float]:
    """(gap [m], t [s]): the two vehicles' smallest outline distance on a ``dt`` grid."""
    case = _placeholder_case(data)
    if case is None:
        return math.nan, math.nan
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    polys = []
    for i in range(2):
        x, y, h = case.motion(i).pose_at(t)
        polys.append(shapely.polygons([case.outline(i, *p) for p in zip(x, y, h, strict=True)]))
    gaps = shapely.distance(polys[0], polys[1])
    k = int(np.argmin(gaps))
    return float(gaps[k]), float(t[k])


def import_scenario(
    path: FsPath | str,
    *,
    t_end: float = 60.0,
    vehicles: tuple[str, str] | None = None,
    polyline: pathfit.Mode = "auto",
) -> Case:
    """A validated case from an OpenSCENARIO file, its collision configuration computed from the
    motion (:func:`crashviz.case.tools.complete_case`, first contact searched up to ``t_end``);
    raises :class:`ScenarioError` or :class:`crashviz.case.schema.CaseError` (both ``InputError``). A
    scenario whose vehicles never touch is refused with their smallest gap and when."""
    try:
        data = scenario_data(path, vehicles=vehicles, polyline=polyline, t_end=t_end)
    except (ArithmeticError, LookupError, TypeError, ValueError, RecursionError) as exc:
        if isinstance(exc, ScenarioError | CaseError):
            raise
        raise ScenarioError(Problem("", f"crashviz could not read this scenario ({type(exc).__name__}: "
                                    f"{exc}); that is a crashviz defect: please report it with the file",
                                    str(path))) from exc  # fmt: skip
    try:
        return _complete(data, str(path), t_end)
    except CaseError as exc:
        if not any("never touch" in m for m in exc.messages):
            raise
        gap, when = smallest_gap(data, t_end)
        names = " and ".join(repr(v["name"]) for v in data["vehicles"])
        raise ScenarioError(
            Problem(
                "",
                f"the vehicles {names} never touch between t = 0 and {t_end:g} s: "
                f"their smallest gap is {gap:.2f} m at t = {when:.2f} s; crashviz imports "
                "collisions",
                str(path),
            )  # fmt: skip
        ) from None
