"""Positions: every ``Position`` kind crashviz reads, as a world pose of the reference point.

- ``WorldPosition`` (x, y, h; h missing = None, the caller decides);
- ``RelativeWorldPosition`` (dx, dy in world axes from an entity's position) and
  ``RelativeObjectPosition`` (dx, dy in the entity's own axes: x forward, y left);
- ``LanePosition`` (roadId, laneId, s, offset), ``RoadPosition`` (roadId, s, t),
  ``RelativeLanePosition`` (entityRef, dLane, ds, offset) and ``RelativeRoadPosition``
  (entityRef, ds, dt), through the scenario's OpenDRIVE file
  (:mod:`crashviz.openscenario.opendrive`).

Orientation: an ``Orientation`` child of type ``absolute`` gives the heading ``h``; of type
``relative`` (the default type) ``h`` is added to the reference direction: the road's reference
line for road and lane positions, the entity's heading for relative positions. Without an
``Orientation`` a lane or road position faces its lane's driving direction (as esmini places
it) and a relative position takes the entity's heading.

Relative positions are resolved against the entity's pose at t = 0 (its ``Init`` position), so
they are read in ``Init`` only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, TypeVar

from crashviz.openscenario.xmltree import Node, ScenarioError, error

if TYPE_CHECKING:
    from crashviz.openscenario.opendrive import RoadNetwork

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
            from crashviz.openscenario.opendrive import read_opendrive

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

    def _road_pose(self, p: Node) -> Pose:
        net = self.network(p)
        tag = p.tag
        if tag == "LanePosition":
            road, lane = p.text("roadId"), self._lane_id(p, "laneId")
            s, offset = self.num(p, "s"), self.num(p, "offset", 0.0)
        elif tag == "RoadPosition":
            road, s, t = p.text("roadId"), self.num(p, "s"), self.num(p, "t")
            x, y, href = self._road(p, lambda: net.road_pose(road, s, t))
            loc = self._road(p, lambda: net.locate(x, y, road))
            drive = self._road(p, lambda: net.driving_heading(road, loc.lane_id or -1, s))
            h = self._orientation(p, href)
            return x, y, drive if h is None else h
        else:  # relative to an entity's road coordinates at t = 0
            ex, ey, _ = self.entity_pose(p, p.text("entityRef"))
            loc = self._road(p, lambda: net.locate(ex, ey))
            road = loc.road_id
            if tag == "RelativeRoadPosition":
                s, t = loc.s + self.num(p, "ds"), loc.t + self.num(p, "dt")
                x, y, href = self._road(p, lambda: net.road_pose(road, s, t))
                h = self._orientation(p, href)
                inside = self._road(p, lambda: net.locate(x, y, road))
                drive = self._road(p, lambda: net.driving_heading(road, inside.lane_id or -1, s))
                return x, y, drive if h is None else h
            d_lane = self._lane_id(p, "dLane")
            lane = loc.lane_id
            for _ in range(abs(d_lane)):  # lane 0 (the centre lane) is not counted
                lane += 1 if d_lane > 0 else -1
                if lane == 0:
                    lane += 1 if d_lane > 0 else -1
            s = loc.s + self.num(p, "ds", 0.0)
            offset = self.num(p, "offset", 0.0)
        x, y, href = self._road(p, lambda: net.lane_pose(road, lane, s, offset))
        h = self._orientation(p, href)
        if h is None:
            h = self._road(p, lambda: net.driving_heading(road, lane, s))
        return x, y, h
