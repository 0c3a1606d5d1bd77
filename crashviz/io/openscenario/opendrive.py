"""ASAM OpenDRIVE road networks in 2-D: road reference lines, lanes, and the inverse (x, y) -> lane.

The OpenSCENARIO importer resolves ``LanePosition``, ``RoadPosition``, ``RelativeLanePosition``
and ``RelativeRoadPosition`` with this reader: :func:`read_opendrive` parses an ``.xodr`` file
(expat, so every element keeps its line), :class:`RoadNetwork` evaluates poses. Written from the
ASAM definitions below; only the standard library, numpy and scipy are used.

Frames and units: the inertial frame is OpenDRIVE's x/y plane (metres); a heading is measured
counter-clockwise from +x, in radians, and every heading returned is wrapped to [-pi, pi). The
reference-line frame is (s, t): s the arc length along the road's reference line from its start
(m), t the lateral coordinate, positive to the left of the reference line (m). Elevation,
superelevation, lane height and road shape are ignored (the problem is 2-D).

What the standards say, and what is implemented
-----------------------------------------------
ASAM OpenDRIVE 1.7 (quotes from the specification and from the annotations of the 1.7 XSD that
scenariogeneration installs; section numbers are those of the current edition of the
specification, which the 1.6/1.7 documents may number differently):

* ``<road id length junction rule>``: ``length`` is the length of the reference line in the xy
  plane. ``rule``: "Basic rule for using the road; RHT=right-hand traffic, LHT=left-hand
  traffic. When this attribute is missing, RHT is assumed." Lanes with negative ids lie to the
  right of the centre lane (-t), positive ids to the left (+t); in RHT the right lanes are driven
  in the direction of increasing s, the left lanes against it, and LHT swaps the two
  (:meth:`RoadNetwork.driving_heading`).
* ``<planView>``, "Geometry" chapter: each ``<geometry s x y hdg length>`` starts at inertial
  (x, y) with heading ``hdg`` at reference-line coordinate ``s`` and covers ``length`` metres of
  arc. ``<line/>``; ``<arc curvature>`` (constant curvature, 1/m, positive = turning left);
  ``<spiral curvStart curvEnd>`` (curvature linear in arc length; its position is the integral of
  (cos, sin) of the heading, done here by composite 16-point Gauss-Legendre quadrature on pieces
  that turn at most 0.2 rad: about 1e-12 m; the tests check 1e-9 m against Fresnel integrals
  and quad); ``<poly3 a b c d>`` ("Cubic polynom",
  deprecated but read): v(u) = a + b u + c u^2 + d u^3 in a local u/v frame whose origin is
  (x, y) and whose u axis points along ``hdg``; ``<paramPoly3 aU..dU aV..dV pRange>``
  (section 9.6 "Parametric cubic curve"): u(p), v(p) cubic in the same local frame; ``pRange``:
  "Case arcLength: p in [0, @length of <geometry>]; Case normalized: p in [0, 1]" (required in
  1.7; a missing ``pRange`` is read as ``normalized``, as esmini's reader does). Because s is arc
  length by definition, both cubic kinds are evaluated at true arc length: the length integral of
  |(u'(p), v'(p))| is tabulated (Gauss-Legendre) and inverted by Newton's method; the heading is
  hdg + atan2(v'(p), u'(p)). A paramPoly3
  whose curve length over its p range differs from ``@length`` by more than 1 % is refused (its
  s would not be arc length); within that, the cubic is followed (extrapolated if need be) to
  exactly ``@length`` metres.
* Section 11.4 "Lane offset": ``<laneOffset s a b c d>`` shifts the centre lane by
  offset(ds) = a + b ds + c ds^2 + d ds^3, ds = s - @s, each record valid until the next. Before
  the first record (or without any) the offset is 0.
* Section 11.3 "Lane sections": ``<laneSection s>`` records in ascending s, each valid until the
  next; each holds one ``<center>`` lane (id 0, no width) and ``<left>`` / ``<right>`` lanes
  numbered 1, 2, ... outwards without gaps. A section starting exactly at s belongs to s. The
  ``singleSide`` variant is refused.
* Section 11.6.1 "Lane width": ``<width sOffset a b c d>``, width(ds) = a + b ds + c ds^2 +
  d ds^3 with ds = s - s_section - @sOffset ("s-coordinate of start position of the <width>
  element, relative to the position of the preceding <laneSection> element"), each record valid
  until the next. Before the first record of a lane its first width value holds.
* Section 11.6.2 "Lane border": "Lane width and lane border elements are mutually exclusive
  within the same lane group. If both width and lane border elements are present ..., the
  application shall use the information from the <width> elements." So a lane with both uses its
  widths; a lane with ``<border>`` records only is refused with a clear error.
* ``<header>`` is optional here; a header ``<offset>`` that moves the network is refused (not
  supported), a zero one is accepted. Junctions, links, objects, signals, road marks are ignored.

ASAM OpenSCENARIO 1.2 model documentation (LanePosition, RoadPosition, Orientation):

* LanePosition: position "defined in terms of the road segment (roadId), the lane (laneId) of
  the road, the distance (s) along the road's reference line, and the lateral offset to the
  lane's center line along the normal to the road's reference line"; ``offset`` positive "in the
  direction of the t-axis" (missing = 0). So the lane centre is on the normal of the reference
  line at s, and :meth:`RoadNetwork.lane_pose` returns it with the reference-line heading (not
  the tangent of the lane's centre line, which differs where widths or the lane offset vary).
* Orientation of a LanePosition / RoadPosition: "The absolute reference context refers to the
  orientation with respect to the World coordinate system. Only the Heading angle at the target
  position can be arbitrarily specified on the (X,Y)-plane counting from the X-axis." "The
  relative reference context refers to the orientation with respect to the (s,t)-coordinate
  system of the target lane [RoadPosition: road] that is considered a reference orientation";
  for RoadPosition the heading is counted "from the tangent to the road s-axis at the point with
  the target s-coordinate". The Orientation class: "Heading=0 means the Heading is aligned with
  the direction of the reference lane or road s-axis". A missing Orientation "is interpreted as
  the relative reference context with Heading=Pitch=Roll=0" (RoadPosition, 1.2 and the current
  edition; the 1.1 text said "(heading=0, pitch=0, roll=0, type='absolute')"). Within an
  Orientation a missing ``h`` is 0 and a missing ``type`` is relative (Orientation class,
  current edition).
* esmini (``OSCPositionLane`` / ``OSCPositionRoad`` in its ScenarioEngine) reads "relative" for
  a LanePosition as relative to the lane's driving direction: for a lane driven against s (left
  lanes in RHT, right lanes in LHT, and lane 0) it adds pi; a missing Orientation or a missing h
  gives h = 0 in that sense, i.e. the vehicle faces its lane's traffic. For a RoadPosition (and
  RelativeRoadPosition) relative stays relative to the s axis, no turn.

:meth:`RoadNetwork.orientation_heading` implements this: absolute -> h; relative or missing ->
s-axis heading + h for road positions, and for lane positions the lane's driving direction + h
(esmini's reading, which scenarios are authored and replayed against; the literal text counts
from the s axis whichever side the lane is on, which would put a vehicle on a left lane of an RHT
road facing against its traffic). Lane 0 is taken along s (it has no direction of its own).

Inverse (:meth:`RoadNetwork.locate`): the nearest foot point on each road's reference line is
found by sampling and refined with Brent's method on (q - P(s)) . T(s) = 0; a road whose lanes
contain the point wins over one whose lanes don't, then the smaller distance to the reference
line. The lane is the one whose span [inner border, outer border] contains t (the inner lane on
a shared border); beyond the outermost lane the outermost lane is reported, with an offset larger
than half its width; t exactly on the centre lane (t == lane offset) is lane 0, and so is any t on
a side that has no lanes. So ``lane_pose(road_id, lane_id, s, offset)`` always gives the point
back (distance 0 when the foot point is inside [0, length]).

Errors are :class:`OpenDriveError` (an ``InputError``), one line each:
``file.xodr: line 12: <road id="3">: lane -5 does not exist (lanes -2..2 at s = 12.5)``.
s outside [0, length] is refused beyond :data:`S_TOLERANCE` (1e-6 m) and clamped within it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crashviz.core.errors import InputError, Problem
from crashviz.io.openscenario.xmltree import Node as _Node
from crashviz.io.openscenario.xmltree import parse_xml

__all__ = [
    "CONTINUITY_TOLERANCE",
    "PARAM_LENGTH_TOLERANCE",
    "S_TOLERANCE",
    "Location",
    "OpenDriveError",
    "Road",
    "RoadNetwork",
    "read_opendrive",
]

S_TOLERANCE = 1e-6
"""m: an s this far outside [0, length] is clamped onto the road; farther is an error."""

CONTINUITY_TOLERANCE = 1e-3
"""m: the largest gap or overlap between consecutive ``<geometry>`` records, and between the end
of the plan view and the road's ``length``, that is accepted."""

PARAM_LENGTH_TOLERANCE = 0.01
"""Relative: a paramPoly3 whose curve length over its p range differs more from ``@length`` is
refused."""

Array = NDArray[np.float64]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_X = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W = 0.5 * _GL_W
_MAX_TURN = 0.2  # rad: a spiral quadrature piece turns at most this much
_SAMPLE_STEP = 0.5  # m: reference-line samples for locate
_SAMPLE_TURN = 0.05  # rad: ... and at most this turn between samples
_NUMBER = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*")
_INTEGER = re.compile(r"\s*[+-]?\d+\s*")
_ADDITIONAL = {"userData", "include", "dataQuality"}  # g_additionalData: allowed anywhere


class OpenDriveError(InputError):
    """An OpenDRIVE file (or a query on it) crashviz cannot read or answer; each
    :class:`~crashviz.core.errors.Problem` names the file, ``line N: <element>`` and the rule."""


def _wrap(a: Any) -> Any:
    """Angle(s) wrapped to [-pi, pi) (rad)."""
    return (np.asarray(a, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def _fmt(x: float) -> str:
    return f"{x:.10g}"


# --------------------------------------------------------------------------------------------
# XML: the package's expat tree (crashviz.io.openscenario.xmltree), with line numbers
# --------------------------------------------------------------------------------------------


def _label(node: _Node) -> str:
    """``<tag>``, or ``<tag id="...">`` for an element with an id."""
    if "id" in node.attrib:
        return f'<{node.tag} id="{node.attrib["id"]}">'
    return f"<{node.tag}>"


class _Reader:
    """Attribute access that raises one-line :class:`OpenDriveError` messages."""

    def __init__(self, name: str):
        self.name = name

    def err(self, node: _Node, rule: str) -> OpenDriveError:
        return OpenDriveError(Problem(f"line {node.line}: {_label(node)}", rule, self.name))

    def num(self, node: _Node, attr: str, default: float | None = None) -> float:
        raw = node.attrib.get(attr)
        if raw is None:
            if default is None:
                raise self.err(node, f"{attr}: missing required attribute")
            return default
        if not _NUMBER.fullmatch(raw):
            raise self.err(node, f"{attr}: expected a number, got {raw!r}")
        value = float(raw)
        if not math.isfinite(value):
            raise self.err(node, f"{attr}: must be finite, got {raw!r}")
        return value

    def integer(self, node: _Node, attr: str) -> int:
        raw = node.attrib.get(attr)
        if raw is None:
            raise self.err(node, f"{attr}: missing required attribute")
        if not _INTEGER.fullmatch(raw):
            raise self.err(node, f"{attr}: expected an integer, got {raw!r}")
        return int(raw)

    def text(self, node: _Node, attr: str) -> str:
        raw = node.attrib.get(attr)
        if raw is None:
            raise self.err(node, f"{attr}: missing required attribute")
        return raw

    def need(self, node: _Node, tag: str) -> _Node:
        child = node.first(tag)
        if child is None:
            raise self.err(node, f"missing <{tag}>")
        return child


# --------------------------------------------------------------------------------------------
# Plan view geometries
# --------------------------------------------------------------------------------------------


class _Geometry:
    """One ``<geometry>`` record: start ``s0`` (m), start point ``x0, y0`` (m), start heading
    ``hdg`` (rad), ``length`` (m); subclasses give the curve in the local frame."""

    kind = ""

    def __init__(self, s0: float, x0: float, y0: float, hdg: float, length: float, line: int):
        self.s0, self.x0, self.y0, self.hdg, self.length, self.line = s0, x0, y0, hdg, length, line

    def local(self, ds: Array) -> tuple[Array, Array, Array]:
        """u, v (m) in the frame at (x0, y0) rotated by hdg, and the heading relative to hdg (rad),
        at arc length ``ds`` (m) from the start."""
        raise NotImplementedError

    def world(self, ds: Array) -> tuple[Array, Array, Array]:
        """x, y (m) and heading (rad, not wrapped) at arc length ``ds`` from the start."""
        u, v, h = self.local(ds)
        c, s = math.cos(self.hdg), math.sin(self.hdg)
        return self.x0 + c * u - s * v, self.y0 + s * u + c * v, self.hdg + h


class _Line(_Geometry):
    kind = "line"

    def local(self, ds: Array) -> tuple[Array, Array, Array]:
        return ds.copy(), np.zeros_like(ds), np.zeros_like(ds)


class _Arc(_Geometry):
    kind = "arc"

    def __init__(self, *args: Any, curvature: float):
        super().__init__(*args)
        self.k = curvature  # 1/m

    def local(self, ds: Array) -> tuple[Array, Array, Array]:
        h = self.k * ds
        chord = ds * np.sinc(h / (2.0 * math.pi))  # 2 sin(h/2) / k, exact as k -> 0
        return chord * np.cos(0.5 * h), chord * np.sin(0.5 * h), h


class _Spiral(_Geometry):
    """Curvature k0 + dk * ds (1/m); heading k0 ds + dk ds^2 / 2; position by composite
    Gauss-Legendre quadrature from the nearest tabulated piece start."""

    kind = "spiral"

    def __init__(self, *args: Any, curv_start: float, curv_end: float):
        super().__init__(*args)
        self.k0 = curv_start
        self.dk = (curv_end - curv_start) / self.length
        turn = abs(curv_start) * self.length + 0.5 * abs(self.dk) * self.length**2
        n = max(1, math.ceil(turn / _MAX_TURN))
        self.breaks = np.linspace(0.0, self.length, n + 1)
        du, dv = self._integrate(self.breaks[:-1], self.breaks[1:])
        self.cu = np.concatenate([[0.0], np.cumsum(du)])
        self.cv = np.concatenate([[0.0], np.cumsum(dv)])

    def _theta(self, s: Array) -> Array:
        return self.k0 * s + 0.5 * self.dk * s * s

    def _integrate(self, a: Array, b: Array) -> tuple[Array, Array]:
        span = b - a
        th = self._theta(a[:, None] + span[:, None] * _GL_X[None, :])
        w = span[:, None] * _GL_W[None, :]
        return (np.cos(th) * w).sum(axis=1), (np.sin(th) * w).sum(axis=1)

    def local(self, ds: Array) -> tuple[Array, Array, Array]:
        k = np.clip(np.searchsorted(self.breaks, ds, side="right") - 1, 0, len(self.breaks) - 2)
        du, dv = self._integrate(self.breaks[k], ds)
        return self.cu[k] + du, self.cv[k] + dv, self._theta(ds)


class _Cubic(_Geometry):
    """A parametric cubic u(p), v(p) (poly3: u = p), evaluated at true arc length: the length
    integral is tabulated on pieces of p and inverted by Newton's method."""

    def __init__(
        self,
        *args: Any,
        kind: str,
        cu: tuple[float, ...],
        cv: tuple[float, ...],
        p_max: float,
        pieces: int,
    ):
        super().__init__(*args)
        self.kind = kind
        self.cu = np.asarray(cu, dtype=float)  # a, b, c, d
        self.cv = np.asarray(cv, dtype=float)
        self.p_max = p_max
        self.pb = np.linspace(0.0, p_max, pieces + 1)
        seg = self._arc(self.pb[:-1], self.pb[1:])
        self.lb = np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def curve_length(self) -> float:
        """Arc length (m) of the curve over p in [0, p_max]."""
        return float(self.lb[-1])

    @staticmethod
    def _poly(c: Array, p: Array) -> Array:
        return c[0] + p * (c[1] + p * (c[2] + p * c[3]))

    @staticmethod
    def _dpoly(c: Array, p: Array) -> Array:
        return c[1] + p * (2.0 * c[2] + p * 3.0 * c[3])

    def _speed(self, p: Array) -> Array:
        return np.hypot(self._dpoly(self.cu, p), self._dpoly(self.cv, p))

    def _arc(self, a: Array, b: Array) -> Array:
        span = b - a
        sp = self._speed(a[:, None] + span[:, None] * _GL_X[None, :])
        return (sp * (span[:, None] * _GL_W[None, :])).sum(axis=1)

    def param(self, ds: Array) -> Array:
        """p at arc length ``ds`` (m) from the start (beyond the table: the cubic extrapolated)."""
        k = np.clip(np.searchsorted(self.lb, ds, side="right") - 1, 0, len(self.pb) - 2)
        p0, l0 = self.pb[k], self.lb[k]
        dl = self.lb[k + 1] - l0
        frac = np.where(dl > 0.0, (ds - l0) / np.where(dl > 0.0, dl, 1.0), 0.0)
        p = p0 + frac * (self.pb[k + 1] - p0)
        for _ in range(30):
            step = (l0 + self._arc(p0, p) - ds) / np.maximum(self._speed(p), 1e-300)
            p = p - step
            if np.all(np.abs(step) <= 1e-14 * max(1.0, self.p_max)):
                break
        return p

    def local(self, ds: Array) -> tuple[Array, Array, Array]:
        p = self.param(ds)
        h = np.arctan2(self._dpoly(self.cv, p), self._dpoly(self.cu, p))
        return self._poly(self.cu, p), self._poly(self.cv, p), h


# --------------------------------------------------------------------------------------------
# Lanes
# --------------------------------------------------------------------------------------------


def _cubic_records(starts: Array, coef: Array, ds: Array) -> Array:
    """Piecewise cubic records a + b x + c x^2 + d x^3, x = ds - start of the record in force
    (before the first record: the first record's value at its start)."""
    k = np.clip(np.searchsorted(starts, ds, side="right") - 1, 0, len(starts) - 1)
    x = np.maximum(ds - starts[k], 0.0)
    a, b, c, d = coef[k].T
    return a + x * (b + x * (c + x * d))


@dataclass(eq=False)
class _Lane:
    id: int
    type: str
    line: int
    w_start: Array  # sOffset of each width record (m, from the section start)
    w_coef: Array  # (n, 4): a (m), b (1), c (1/m), d (1/m^2)

    def width(self, ds: Array) -> Array:
        """Width (m) at ``ds`` metres past the section start."""
        return _cubic_records(self.w_start, self.w_coef, ds)


@dataclass(eq=False)
class _Section:
    s: float
    line: int
    left: list[_Lane]  # ids 1, 2, ... (inside out)
    right: list[_Lane]  # ids -1, -2, ...

    @property
    def span(self) -> str:
        return f"{-len(self.right)}..{len(self.left)}"


# --------------------------------------------------------------------------------------------
# Roads
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Location:
    """Where a point lies on a road: ``road_id``; ``s`` (m) along and ``t`` (m, +left) across the
    reference line; ``lane_id`` of the lane whose span holds t (0 on the centre line, or on a
    side without lanes; the outermost lane beyond the road's edge); ``offset`` (m, +t) from that
    lane's centre (from the centre lane for lane 0); ``heading`` of the reference line at s (rad,
    CCW from +x); ``distance`` (m) from the point to ``road_pose(road_id, s, t)``: 0 unless the
    nearest reference-line point is an end of the road."""

    road_id: str
    s: float
    t: float
    lane_id: int
    offset: float
    heading: float
    distance: float


class Road:
    """One ``<road>``: reference line (``geometries``), lane offset records and lane sections.

    ``length`` (m), ``rule`` ("RHT" or "LHT"), ``junction`` (its id, "-1" if none), ``name``,
    ``line`` (its XML line). The vectorized evaluators take arrays of s (m)."""

    def __init__(
        self,
        *,
        file: str,
        id: str,
        name: str,
        length: float,
        junction: str,
        rule: str,
        line: int,
        geometries: list[_Geometry],
        offsets: tuple[Array, Array],
        sections: list[_Section],
    ):
        self.file, self.id, self.name, self.length = file, id, name, length
        self.junction, self.rule, self.line = junction, rule, line
        self.geometries = geometries
        self._g_start = np.array([g.s0 for g in geometries])
        self._o_start, self._o_coef = offsets
        self.sections = sections
        self._sec_start = np.array([sec.s for sec in sections])
        self._samples: tuple[Array, Array, Array, Array] | None = None

    # --- errors -------------------------------------------------------------------------------

    def error(self, rule: str) -> OpenDriveError:
        """A one-line error naming this road's element and line."""
        return OpenDriveError(Problem(f'line {self.line}: <road id="{self.id}">', rule, self.file))

    def check_s(self, s: ArrayLike) -> Array:
        """s (m) as a float array, clamped onto [0, length] within :data:`S_TOLERANCE`; an s
        farther outside (or not finite) raises :class:`OpenDriveError`."""
        arr = np.atleast_1d(np.asarray(s, dtype=float))
        bad = ~np.isfinite(arr) | (arr < -S_TOLERANCE) | (arr > self.length + S_TOLERANCE)
        if bad.any():
            v = float(arr[bad][0])
            raise self.error(
                f"s = {_fmt(v)} m is outside the road (0..{_fmt(self.length)} m, "
                f"tolerance {S_TOLERANCE:g} m)"
            )
        return np.clip(arr, 0.0, self.length)

    # --- reference line -----------------------------------------------------------------------

    def reference(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        """x, y (m) and heading (rad, CCW from +x, wrapped) of the reference line at each s."""
        s = self.check_s(s)
        x, y, h = np.empty_like(s), np.empty_like(s), np.empty_like(s)
        idx = np.clip(np.searchsorted(self._g_start, s, side="right") - 1, 0, None)
        for i in np.unique(idx):
            m = idx == i
            g = self.geometries[i]
            x[m], y[m], h[m] = g.world(s[m] - g.s0)
        return x, y, _wrap(h)

    def pose(self, s: ArrayLike, t: ArrayLike = 0.0) -> tuple[Array, Array, Array]:
        """x, y (m) of the point (s, t) and the reference-line heading (rad) there."""
        x, y, h = self.reference(s)
        t = np.broadcast_to(np.asarray(t, dtype=float), x.shape)
        return x - t * np.sin(h), y + t * np.cos(h), h

    # --- lanes --------------------------------------------------------------------------------

    def lane_offset(self, s: ArrayLike) -> Array:
        """t (m) of the centre lane (the ``<laneOffset>`` records; 0 before the first)."""
        s = self.check_s(s)
        if not len(self._o_start):
            return np.zeros_like(s)
        out = _cubic_records(self._o_start, self._o_coef, s)
        return np.where(s < self._o_start[0], 0.0, out)

    def section_index(self, s: Array) -> Array:
        return np.clip(np.searchsorted(self._sec_start, s, side="right") - 1, 0, None)

    def lane_t(self, lane_id: int, s: ArrayLike) -> Array:
        """t (m) of the centre of lane ``lane_id`` at each s (the centre lane: the lane offset)."""
        s = self.check_s(s)
        t = self.lane_offset(s)
        idx = self.section_index(s)
        for i in np.unique(idx):
            m = idx == i
            sec = self.sections[i]
            lanes = sec.left if lane_id > 0 else sec.right
            if abs(lane_id) > len(lanes):
                raise self.error(
                    f"lane {lane_id} does not exist (lanes {sec.span} at s = {_fmt(s[m][0])})"
                )
            if lane_id == 0:
                continue
            ds = s[m] - sec.s
            inner = np.zeros_like(ds)
            for lane in lanes[: abs(lane_id) - 1]:
                inner += lane.width(ds)
            half = 0.5 * lanes[abs(lane_id) - 1].width(ds)
            t[m] += np.sign(lane_id) * (inner + half)
        return t

    def cross_section(self, s: float) -> tuple[float, list[tuple[int, float, float]]]:
        """At one s: the centre lane's t and, for each lane, (id, inner t, outer t) in metres."""
        sa = self.check_s(s)
        tc = float(self.lane_offset(sa)[0])
        sec = self.sections[int(self.section_index(sa)[0])]
        ds = sa - sec.s
        out = []
        for sign, lanes in ((1, sec.left), (-1, sec.right)):
            inner = tc
            for lane in lanes:
                outer = inner + sign * float(lane.width(ds)[0])
                out.append((lane.id, inner, outer))
                inner = outer
        return tc, out

    def lane_at(self, s: float, t: float) -> tuple[int, float]:
        """(lane id, offset from its centre in m) of the lane whose span holds t at s."""
        tc, spans = self.cross_section(s)
        if t == tc:
            return 0, 0.0
        sign = 1 if t > tc else -1
        side = [sp for sp in spans if (sp[0] > 0) == (sign > 0)]
        if not side:
            return 0, t - tc
        for lane_id, inner, outer in side:
            if sign * t <= sign * outer:
                return lane_id, t - 0.5 * (inner + outer)
        lane_id, inner, outer = side[-1]
        return lane_id, t - 0.5 * (inner + outer)

    def edges(self, s: float) -> tuple[float, float]:
        """t (m) of the road's right and left edges (outermost lane borders) at s."""
        tc, spans = self.cross_section(s)
        ts = [tc] + [sp[2] for sp in spans]
        return min(ts), max(ts)

    # --- inverse ------------------------------------------------------------------------------

    def samples(self) -> tuple[Array, Array, Array, Array]:
        """Reference-line samples (s, x, y, heading) dense enough to bracket every foot point."""
        if self._samples is None:
            parts = []
            for g in self.geometries:
                probe = np.linspace(0.0, g.length, 65)
                turn = float(np.abs(np.diff(g.world(probe)[2])).sum())
                n = max(8, math.ceil(g.length / _SAMPLE_STEP), math.ceil(turn / _SAMPLE_TURN))
                parts.append(g.s0 + np.linspace(0.0, g.length, min(n, 200_000) + 1))
            s = np.unique(np.clip(np.concatenate(parts + [np.array([self.length])]), 0, None))
            s = s[s <= self.length]
            x, y, h = self.reference(s)
            self._samples = (s, x, y, h)
        return self._samples

    def foot_points(self, x: float, y: float) -> list[tuple[float, float, float]]:
        """Local minima of the distance from (x, y) to the reference line: (s, t, remainder),
        the remainder being the component along the tangent (0 except at the road's ends)."""
        from scipy.optimize import brentq  # lazy, as elsewhere in crashviz: scipy is heavy

        s, px, py, h = self.samples()
        f = (x - px) * np.cos(h) + (y - py) * np.sin(h)  # -1/2 d|q - P|^2 / ds

        def along(si: float) -> float:
            qx, qy, qh = self.reference(si)
            return float((x - qx[0]) * math.cos(qh[0]) + (y - qy[0]) * math.sin(qh[0]))

        found = []
        for i in np.nonzero((f[:-1] > 0.0) & (f[1:] <= 0.0))[0]:
            found.append(float(brentq(along, s[i], s[i + 1], xtol=1e-13)))
        if f[0] <= 0.0:
            found.append(0.0)
        if f[-1] >= 0.0:
            found.append(self.length)
        out = []
        for si in found:
            qx, qy, qh = self.reference(si)
            dx, dy = x - float(qx[0]), y - float(qy[0])
            c, sn = math.cos(qh[0]), math.sin(qh[0])
            out.append((si, -dx * sn + dy * c, dx * c + dy * sn))
        return out


# --------------------------------------------------------------------------------------------
# Network
# --------------------------------------------------------------------------------------------


class RoadNetwork:
    """The roads of one OpenDRIVE file (``roads`` by id) and the poses on them.

    Every method raises :class:`OpenDriveError` (one line: file, line and element, why) for an
    unknown road or lane or an s outside the road."""

    def __init__(self, roads: dict[str, Road], file: str, line: int, header: dict[str, str]):
        self.roads = roads
        self.file = file
        self.line = line  # of <OpenDRIVE>
        self.header = header

    def road(self, road_id: str) -> Road:
        """The road with this id (raises :class:`OpenDriveError` naming the known ids)."""
        road = self.roads.get(str(road_id))
        if road is None:
            known = ", ".join(f'"{k}"' for k in self.roads)
            raise OpenDriveError(
                Problem(
                    f"line {self.line}: <OpenDRIVE>",
                    f'no road with id "{road_id}" (roads: {known})',
                    self.file,
                )
            )
        return road

    def road_pose(self, road_id: str, s: float, t: float = 0.0) -> tuple[float, float, float]:
        """x, y (m) of road coordinate (s, t) (t positive to the left of the reference line) and
        the heading of the reference line at s (rad, CCW from +x)."""
        x, y, h = self.road(road_id).pose(s, t)
        return float(x[0]), float(y[0]), float(h[0])

    def lane_t(self, road_id: str, lane_id: int, s: float) -> float:
        """t (m) of the centre of lane ``lane_id`` at s (lane 0: the centre lane, i.e. the lane
        offset)."""
        return float(self.road(road_id).lane_t(int(lane_id), s)[0])

    def lane_pose(
        self, road_id: str, lane_id: int, s: float, offset: float = 0.0
    ) -> tuple[float, float, float]:
        """x, y (m) of the centre of lane ``lane_id`` at s moved ``offset`` metres along +t (to the
        left of the reference line, whichever side the lane is on), and the reference-line heading
        at s (rad)."""
        road = self.road(road_id)
        t = road.lane_t(int(lane_id), s) + offset
        x, y, h = road.pose(s, t)
        return float(x[0]), float(y[0]), float(h[0])

    def driving_heading(self, road_id: str, lane_id: int, s: float) -> float:
        """Heading (rad) of traffic in lane ``lane_id`` at s: the reference-line heading for a
        right lane (id < 0) of an RHT road or a left lane (id > 0) of an LHT road, that + pi for
        the other side. Lane 0 (no traffic of its own) gets the reference-line heading."""
        road = self.road(road_id)
        road.lane_t(int(lane_id), s)  # the lane must exist there
        h = float(road.reference(s)[2][0])
        against = (lane_id > 0) if road.rule == "RHT" else (lane_id < 0)
        return float(_wrap(h + math.pi)) if against else h

    def orientation_heading(
        self,
        road_id: str,
        s: float,
        *,
        lane_id: int | None = None,
        h: float | None = None,
        context: str | None = None,
    ) -> float:
        """World heading (rad) of an OpenSCENARIO Lane/RoadPosition's ``<Orientation h type>``.

        ``context`` is the Orientation's ``type`` ("absolute" or "relative"; None when the type
        or the whole Orientation is missing: relative), ``h`` its heading (None: 0). Absolute:
        h. Relative: h added to the lane's :meth:`driving_heading` for a lane position
        (``lane_id`` given; esmini's reading, see the module docstring) or to the reference-line
        heading for a road position (``lane_id`` None)."""
        hh = 0.0 if h is None else float(h)
        if context not in (None, "absolute", "relative"):
            raise ValueError(f"Orientation type must be absolute or relative, got {context!r}")
        if context == "absolute":
            return float(_wrap(hh))
        if lane_id is None:
            base = float(self.road(road_id).reference(s)[2][0])
        else:
            base = self.driving_heading(road_id, lane_id, s)
        return float(_wrap(base + hh))

    def locate(self, x: float, y: float, road_id: str | None = None) -> Location:
        """The road coordinates of the point (x, y) (m): on the given road, or on the road whose
        lanes contain it (nearest reference line first; if no road's lanes contain it, the nearest
        reference line). See :class:`Location` for the fields and the module docstring for the
        lane rule."""
        roads = [self.road(road_id)] if road_id is not None else list(self.roads.values())
        best: tuple[tuple[int, float], Road, float, float, float] | None = None
        for road in roads:
            for s, t, rem in road.foot_points(float(x), float(y)):
                right, left = road.edges(s)
                inside = abs(rem) <= 1e-6 and right - 1e-9 <= t <= left + 1e-9
                key = (0 if inside else 1, math.hypot(t, rem))
                if best is None or key < best[0]:
                    best = (key, road, s, t, rem)
        assert best is not None  # every road has at least one end point candidate
        _, road, s, t, rem = best
        lane_id, offset = road.lane_at(s, t)
        heading = float(road.reference(s)[2][0])
        return Location(road.id, s, t, lane_id, offset, heading, abs(rem))


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _geometry(r: _Reader, node: _Node) -> _Geometry:
    args = (
        r.num(node, "s"),
        r.num(node, "x"),
        r.num(node, "y"),
        r.num(node, "hdg"),
        r.num(node, "length"),
        node.line,
    )
    if args[0] < 0:
        raise r.err(node, f"s: must be >= 0, got {_fmt(args[0])}")
    length = args[4]
    if length <= 0:
        raise r.err(node, f"length: must be > 0, got {_fmt(length)}")
    kinds = [c for c in node.children if c.tag not in _ADDITIONAL]
    if len(kinds) != 1:
        raise r.err(
            node,
            f"expected one of <line>, <arc>, <spiral>, <poly3>, <paramPoly3>, got {len(kinds)} "
            "elements",
        )
    k = kinds[0]
    pieces = min(4096, max(16, math.ceil(length / 2.0)))
    if k.tag == "line":
        return _Line(*args)
    if k.tag == "arc":
        return _Arc(*args, curvature=r.num(k, "curvature"))
    if k.tag == "spiral":
        return _Spiral(*args, curv_start=r.num(k, "curvStart"), curv_end=r.num(k, "curvEnd"))
    if k.tag == "poly3":
        cv = tuple(r.num(k, n) for n in "abcd")
        # sqrt(1 + v'^2) >= 1, so the curve reaches its length by u = length
        return _Cubic(*args, kind="poly3", cu=(0.0, 1.0, 0.0, 0.0), cv=cv, p_max=length,
                      pieces=pieces)  # fmt: skip
    if k.tag == "paramPoly3":
        cu = tuple(r.num(k, n + "U") for n in "abcd")
        cv = tuple(r.num(k, n + "V") for n in "abcd")
        prange = k.attrib.get("pRange", "normalized")
        if prange not in ("normalized", "arcLength"):
            raise r.err(k, f"pRange: must be normalized or arcLength, got {prange!r}")
        p_max = 1.0 if prange == "normalized" else length
        g = _Cubic(*args, kind="paramPoly3", cu=cu, cv=cv, p_max=p_max, pieces=pieces)
        if abs(g.curve_length - length) > PARAM_LENGTH_TOLERANCE * length:
            raise r.err(
                k,
                f"the curve is {_fmt(g.curve_length)} m long for p in [0, {_fmt(p_max)}] but the "
                f"<geometry> length is {_fmt(length)} m (more than "
                f"{PARAM_LENGTH_TOLERANCE:.0%} apart)",
            )
        return g
    raise r.err(
        k, "unsupported geometry (supported: <line>, <arc>, <spiral>, <poly3>, <paramPoly3>)"
    )


def _plan_view(r: _Reader, road_node: _Node, length: float) -> list[_Geometry]:
    plan = r.need(road_node, "planView")
    nodes = plan.all("geometry")
    if not nodes:
        raise r.err(plan, "no <geometry>")
    geoms = [_geometry(r, n) for n in nodes]
    if geoms[0].s0 > CONTINUITY_TOLERANCE:
        raise r.err(nodes[0], f"the first geometry must start at s = 0, not {_fmt(geoms[0].s0)}")
    for prev, g, n in zip(geoms, geoms[1:], nodes[1:], strict=False):
        end = prev.s0 + prev.length
        if abs(g.s0 - end) > CONTINUITY_TOLERANCE:
            raise r.err(
                n,
                f"s = {_fmt(g.s0)} m but the previous geometry ends at s = {_fmt(end)} m "
                f"(geometries must be in ascending s without gaps beyond "
                f"{CONTINUITY_TOLERANCE:g} m)",
            )
    end = geoms[-1].s0 + geoms[-1].length
    if abs(end - length) > CONTINUITY_TOLERANCE:
        raise r.err(
            road_node,
            f"the planView ends at s = {_fmt(end)} m but the road's length is {_fmt(length)} m",
        )
    return geoms


def _records(r: _Reader, nodes: list[_Node], key: str) -> tuple[Array, Array]:
    starts: list[float] = []
    coef: list[list[float]] = []
    for n in nodes:
        s0 = r.num(n, key)
        if s0 < 0:
            raise r.err(n, f"{key}: must be >= 0, got {_fmt(s0)}")
        if starts and s0 < starts[-1]:
            raise r.err(n, f"{key} = {_fmt(s0)}: records must be in ascending {key}")
        starts.append(s0)
        coef.append([r.num(n, c) for c in "abcd"])
    return np.array(starts, dtype=float), np.array(coef, dtype=float).reshape(-1, 4)


def _lanes_of(r: _Reader, group: _Node | None, sign: int) -> list[_Lane]:
    if group is None:
        return []
    lanes = []
    for n in group.all("lane"):
        lane_id = r.integer(n, "id")
        if np.sign(lane_id) != sign:
            side = "left (ids > 0)" if sign > 0 else "right (ids < 0)"
            raise r.err(n, f"a lane in <{group.tag}> must be on the {side}")
        widths = n.all("width")
        if not widths:
            if n.all("border"):
                raise r.err(
                    n,
                    "lane <border> records are not supported (give the lane <width> records)",
                )
            raise r.err(n, "no <width> record")
        w_start, w_coef = _records(r, widths, "sOffset")
        lanes.append(_Lane(lane_id, n.attrib.get("type", "none"), n.line, w_start, w_coef))
    lanes.sort(key=lambda lane: abs(lane.id))
    ids = [abs(lane.id) for lane in lanes]
    if ids != list(range(1, len(lanes) + 1)):
        got = ", ".join(str(lane.id) for lane in lanes)
        want = f"{sign}..{sign * len(lanes)}"
        raise r.err(group, f"lanes must be numbered {want} without gaps or repeats, got {got}")
    return lanes


def _section(r: _Reader, node: _Node) -> _Section:
    s0 = r.num(node, "s")
    if s0 < 0:
        raise r.err(node, f"s: must be >= 0, got {_fmt(s0)}")
    if node.attrib.get("singleSide", "false") == "true":
        raise r.err(node, 'singleSide="true" lane sections are not supported')
    center = r.need(node, "center")
    cl = center.all("lane")
    if len(cl) != 1:
        raise r.err(center, f"must hold exactly one <lane> (id 0), got {len(cl)}")
    if r.integer(cl[0], "id") != 0:
        raise r.err(cl[0], "the centre lane must have id 0")
    if cl[0].all("width") or cl[0].all("border"):
        raise r.err(cl[0], "the centre lane has no width (no <width> or <border> records)")
    left = _lanes_of(r, node.first("left"), 1)
    right = _lanes_of(r, node.first("right"), -1)
    return _Section(s0, node.line, left, right)


def _road(r: _Reader, node: _Node) -> Road:
    road_id = r.text(node, "id")
    length = r.num(node, "length")
    if length <= 0:
        raise r.err(node, f"length: must be > 0, got {_fmt(length)}")
    rule = node.attrib.get("rule", "RHT")
    if rule not in ("RHT", "LHT"):
        raise r.err(node, f"rule: must be RHT or LHT, got {rule!r}")
    geoms = _plan_view(r, node, length)
    lanes = r.need(node, "lanes")
    offsets = _records(r, lanes.all("laneOffset"), "s")
    sec_nodes = lanes.all("laneSection")
    if not sec_nodes:
        raise r.err(lanes, "no <laneSection>")
    sections = [_section(r, n) for n in sec_nodes]
    if sections[0].s > CONTINUITY_TOLERANCE:
        raise r.err(sec_nodes[0], f"the first lane section must start at s = 0, not "
                    f"{_fmt(sections[0].s)}")  # fmt: skip
    sections[0].s = 0.0
    for prev, sec, n in zip(sections, sections[1:], sec_nodes[1:], strict=False):
        if sec.s <= prev.s:
            raise r.err(n, f"s = {_fmt(sec.s)}: lane sections must be in ascending s")
        if sec.s > length + S_TOLERANCE:
            raise r.err(n, f"s = {_fmt(sec.s)} m is beyond the road's length {_fmt(length)} m")
    return Road(
        file=r.name,
        id=road_id,
        name=node.attrib.get("name", ""),
        length=length,
        junction=node.attrib.get("junction", "-1"),
        rule=rule,
        line=node.line,
        geometries=geoms,
        offsets=offsets,
        sections=sections,
    )


def read_opendrive(path: str | Path) -> RoadNetwork:
    """The road network of an OpenDRIVE file (raises :class:`OpenDriveError`, one line per
    problem, for a file that cannot be read, is not XML, or holds what this reader refuses)."""
    path = Path(path)
    name = str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise OpenDriveError(Problem("", f"cannot read: {exc.strerror or exc}", name)) from None
    root = parse_xml(data, name, OpenDriveError)
    r = _Reader(name)
    if root.tag != "OpenDRIVE":
        raise r.err(root, "not an OpenDRIVE file (the root must be <OpenDRIVE>)")
    header = root.first("header")
    if header is not None:
        off = header.first("offset")
        if off is not None and any(r.num(off, k, 0.0) != 0.0 for k in ("x", "y", "z", "hdg")):
            raise r.err(off, "a header <offset> that moves the network is not supported")
    roads: dict[str, Road] = {}
    nodes = root.all("road")
    if not nodes:
        raise r.err(root, "no <road>")
    for n in nodes:
        road = _road(r, n)
        if road.id in roads:
            raise r.err(n, f'another road (line {roads[road.id].line}) has id "{road.id}"')
        roads[road.id] = road
    return RoadNetwork(roads, name, root.line, dict(header.attrib) if header is not None else {})
