"""Positions: every ``Position`` kind crashviz reads, as a world pose of the reference point.

- ``WorldPosition`` (x, y, h; h missing = None, the caller decides);
- ``RelativeWorldPosition`` (dx, dy in world axes from an entity's position) and
  ``RelativeObjectPosition`` (dx, dy in the entity's own axes: x forward, y left);
- ``LanePosition`` (roadId, laneId, s, offset), ``RoadPosition`` (roadId, s, t),
  ``RelativeLanePosition`` (entityRef, dLane, ds, offset) and ``RelativeRoadPosition``
  (entityRef, ds, dt), through the scenario's OpenDRIVE file
  (:mod:`crashviz.io.openscenario.opendrive`).

Orientation: an ``Orientation`` child of type ``absolute`` gives the heading ``h``; of type
``relative`` (the default type, and what a missing ``Orientation`` means) ``h`` is added to the
reference direction: a lane's driving direction for lane positions (as esmini reads it: a left
lane of a right-hand-traffic road faces against the reference line), the reference line for road
positions, the entity's heading for relative world and object positions
(:meth:`crashviz.io.openscenario.opendrive.RoadNetwork.orientation_heading`).

Relative positions are resolved against the entity's pose at t = 0 (its ``Init`` position), so
they are read in ``Init`` only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import TypeVar

from crashviz.io.openscenario.opendrive import RoadNetwork, read_opendrive
from crashviz.io.openscenario.xmltree import Node, ScenarioError, error

__all__ = ["Positions"]

Pose = tuple[float, float, float | None]
T = TypeVar("T")

ROAD_KINDS = ("LanePosition", "RoadPosition", "RelativeLanePosition", "RelativeRoadPosition")


class Positions:
    """Resolves ``Position`` elements of one scenario.

    ``road_file``: the OpenDRIVE file (``RoadNetwork/LogicFile``), read on first use;
    ``entity_pose(name)``: an entity's reference-point pose at t = 0.
    """

    def __init__(
        self,
        num: Callable[..., float],
        road_file: tuple[Node, FsPath] | None,
        entity_pose: Callable[[Node, str], tuple[float, float, float]],
    ):
        self.num = num
        self.road_file = road_file
        self.entity_pose = entity_pose
        self._network: RoadNetwork | None = None

    def network(self, node: Node) -> RoadNetwork:
        if self._network is None:
            if self.road_file is None:
                raise error(node, "a road position needs the scenario's OpenDRIVE file "
                            "(RoadNetwork/LogicFile), and the scenario names none")  # fmt: skip
            logic, path = self.road_file
            try:
                self._network = read_opendrive(path)
            except ScenarioError:
                raise
            except Exception as exc:  # an InputError of the road reader, already one line
                messages = getattr(exc, "messages", None)
                why = "; ".join(messages) if messages else str(exc)
                raise error(logic, f"filepath: {why}") from None
        return self._network

    def _orientation(self, pos: Node, reference: float) -> float | None:
        o = pos.first("Orientation")
        if o is None:
            return None
        h = self.num(o, "h", 0.0)
        kind = o.text("type", "relative")
        if kind == "absolute":
            return h
        if kind == "relative":
            return reference + h
        raise error(o, f"type: {kind!r} is neither 'relative' nor 'absolute'")

    def _road(self, node: Node, call: Callable[[], T]) -> T:
        try:
            return call()
        except ScenarioError:
            raise
        except (KeyError, ValueError, IndexError) as exc:
            raise error(node, str(exc.args[0] if exc.args else exc)) from None
        except Exception as exc:
            messages = getattr(exc, "messages", None)
            if messages is None:
                raise
            raise error(node, "; ".join(messages)) from None

    def pose(self, position: Node, *, relative_ok: bool = True) -> Pose:
        """x, y, h (None if the position leaves the heading open) of a ``Position``."""
        kids = [c for c in position.children]
        if len(kids) != 1:
            raise error(position, f"expected one position element, got {len(kids)}")
        p = kids[0]
        tag = p.tag
        if tag == "WorldPosition":
            h = self.num(p, "h") if p.has("h") else None
            return self.num(p, "x"), self.num(p, "y"), h
        if tag.startswith("Relative") and not relative_ok:
            raise error(p, "crashviz resolves relative positions against the entities' "
                        "positions at t = 0, so only in Init")  # fmt: skip
        if tag in ("RelativeWorldPosition", "RelativeObjectPosition"):
            ex, ey, eh = self.entity_pose(p, p.text("entityRef"))
            dx, dy = self.num(p, "dx"), self.num(p, "dy")
            if tag == "RelativeObjectPosition":
                dx, dy = (
                    dx * math.cos(eh) - dy * math.sin(eh),
                    dx * math.sin(eh) + dy * math.cos(eh),
                )
            h = self._orientation(p, eh)
            return ex + dx, ey + dy, eh if h is None else h
        if tag in ROAD_KINDS:
            return self._road_pose(p)
        raise error(p, "not supported by crashviz (positions: World, Lane, Road and the "
                    "Relative World/Object/Lane/Road kinds)")  # fmt: skip

    def _lane_id(self, p: Node, attr: str) -> int:
        raw = p.text(attr)
        try:
            return int(float(raw))
        except ValueError:
            raise error(p, f"{attr}: expected a lane number, got {raw!r}") from None

    def _heading(self, p: Node, net: RoadNetwork, road: str, s: float, lane: int | None) -> float:
        o = p.first("Orientation")
        h = self.num(o, "h", 0.0) if o is not None else None
        kind = o.get("type") if o is not None else None
        return self._road(p, lambda: net.orientation_heading(road, s, lane_id=lane, h=h,
                                                             context=kind))  # fmt: skip

    def _road_pose(self, p: Node) -> Pose:
        net = self.network(p)
        tag = p.tag
        if tag in ("RoadPosition", "RelativeRoadPosition"):
            if tag == "RoadPosition":
                road, s, t = p.text("roadId"), self.num(p, "s"), self.num(p, "t")
            else:  # relative to the entity's road coordinates at t = 0
                ex, ey, _ = self.entity_pose(p, p.text("entityRef"))
                loc = self._road(p, lambda: net.locate(ex, ey))
                road, s, t = loc.road_id, loc.s + self.num(p, "ds"), loc.t + self.num(p, "dt")
            x, y, _ = self._road(p, lambda: net.road_pose(road, s, t))
            return x, y, self._heading(p, net, road, s, None)
        if tag == "LanePosition":
            road, lane = p.text("roadId"), self._lane_id(p, "laneId")
            s = self.num(p, "s")
        else:  # RelativeLanePosition: lanes counted from the entity's, lane 0 skipped
            ex, ey, _ = self.entity_pose(p, p.text("entityRef"))
            loc = self._road(p, lambda: net.locate(ex, ey))
            road, lane = loc.road_id, loc.lane_id
            d_lane = self._lane_id(p, "dLane")
            for _ in range(abs(d_lane)):
                lane += 1 if d_lane > 0 else -1
                if lane == 0:
                    lane += 1 if d_lane > 0 else -1
            if p.has("dsLane"):
                raise error(p, "dsLane: not supported by crashviz (give ds)")
            s = loc.s + self.num(p, "ds", 0.0)
        offset = self.num(p, "offset", 0.0)
        x, y, _ = self._road(p, lambda: net.lane_pose(road, lane, s, offset))
        return x, y, self._heading(p, net, road, s, lane)
