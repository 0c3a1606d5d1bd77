"""Pre-crash motion: paths of lines, arcs, clothoids and corners, and phase-wise speed profiles.

Everything here is analytic and vectorized: ``pose_at(s)`` and ``speed_at(t)`` accept numpy arrays
of any shape and never step in time. A :class:`VehicleMotion` couples a :class:`Path` (the CoG
trajectory, arc length ``s`` in m) with a :class:`SpeedProfile` (speed in m/s over case time ``t``
in s): the vehicle is at ``s(t) = distance_at(t)`` with heading equal to the path tangent (no side
slip), so the CoG velocity is ``v(t) (cos h, sin h)`` and the yaw rate ``v(t) kappa(s(t))``.
A corner (a polyline vertex) turns the heading at one point without moving: there the heading
jumps and the yaw rate has no finite value (``yaw_rate_at`` gives the curvature of the piece the
vehicle is on, 0 on straight legs).

Two layers:

- *Specs* (msgspec Structs, the case-file schema): :class:`PathSpec` (start point, start heading,
  list of :class:`LineSegment` / :class:`ArcSegment` / :class:`ClothoidSegment` /
  :class:`CornerSegment`) and
  :class:`SpeedSpec` (initial speed, list of :class:`Phase`). Lengths in m, angles in rad,
  curvatures in 1/m (positive = turning left, counter-clockwise), speeds in m/s, accelerations in
  m/s^2, durations in s.
- *Evaluators* (plain classes with precomputed arrays): :class:`Path`, :class:`SpeedProfile`,
  :class:`VehicleMotion`, built with ``from_spec``.

Conventions beyond the ends: a path continues as a straight line along its end tangent for
``s > length`` (and backwards along its start tangent for ``s < 0``), so a vehicle that passes
through the junction in a forward simulation always has somewhere to go. A speed profile keeps the
speed it has at the end of its last phase (acceleration 0) and, for ``t < 0``, the initial speed.
Speed never goes below zero: a braking phase that reaches standstill holds the vehicle at rest for
the rest of that phase (a later accelerating phase starts it again).

Clothoids (linear curvature in ``s``) have no elementary closed form; their positions come from
16-point Gauss-Legendre quadrature of the tangent over internal pieces of at most 0.25 rad of
heading change, which is exact to rounding for these smooth integrands (tests compare with
scipy's Fresnel integrals). Lines and arcs use the exact chord formula. A corner adds no piece:
the next piece starts with the turned heading.

For the forward simulation (extra braking along the same path): :meth:`SpeedProfile.acceleration_at`
gives the case's own (nominal) longitudinal acceleration at any time, :meth:`SpeedProfile.phase_table`
the per-phase start times, start speeds, start distances and accelerations, and
:meth:`Path.pose_at` / :meth:`Path.curvature_at` evaluate the path at any arc length, so a
simulation can integrate its own speed (nominal acceleration minus brake deceleration, limited by
road friction, never below zero) and place the vehicle on the unchanged path. The one brake
model on a speed profile is :class:`crashviz.sim.brake.BrakedProfile`.

Two execution models, one set of formulas: the evaluators here are numpy (any array shape).
The simulation's hot path evaluates the same motion in compiled loops
(:mod:`crashviz.sim.kinematics`) on the tables :meth:`Path.packed` and
:meth:`SpeedProfile.packed` return; the speed profile's compiled twin, :func:`profile_at`,
sits beside its numpy original here (``tests/test_motion.py`` checks the two bit for bit on
random profiles), and :data:`GL_NODES` / :data:`GL_WEIGHTS` are the quadrature both use.
"""

from __future__ import annotations

import functools
from typing import Literal

import msgspec
import numpy as np
from numba import njit

__all__ = [
    "LineSegment",
    "ArcSegment",
    "ClothoidSegment",
    "CornerSegment",
    "Segment",
    "PathSpec",
    "Phase",
    "SpeedSpec",
    "Path",
    "SpeedProfile",
    "VehicleMotion",
    "GL_NODES",
    "GL_WEIGHTS",
    "PIECE_COLUMNS",
    "PHASE_COLUMNS",
    "profile_at",
    "search_right",
]


# --------------------------------------------------------------------------------------------
# Specs (schema)
# --------------------------------------------------------------------------------------------


class LineSegment(
    msgspec.Struct, tag="line", tag_field="kind", forbid_unknown_fields=True, frozen=True
):
    """Straight segment of ``length`` [m]."""

    length: float


class ArcSegment(
    msgspec.Struct, tag="arc", tag_field="kind", forbid_unknown_fields=True, frozen=True
):
    """Circular arc of ``length`` [m] and signed ``radius`` [m]: positive turns left (CCW)."""

    length: float
    radius: float


class ClothoidSegment(
    msgspec.Struct, tag="clothoid", tag_field="kind", forbid_unknown_fields=True, frozen=True
):
    """Clothoid of ``length`` [m] whose curvature [1/m] varies linearly from start to end.

    Signed curvature: positive turns left. A curvature of 0 is a straight tangent.
    """

    length: float
    curvature_start: float
    curvature_end: float


class CornerSegment(
    msgspec.Struct, tag="corner", tag_field="kind", forbid_unknown_fields=True, frozen=True
):
    """A corner: the heading turns by ``angle`` [rad] (signed, positive = left, CCW) at this
    point of the path. Zero length: the position is continuous, the heading jumps.

    What a polyline of straight legs needs at its vertices (ASAM OpenSCENARIO's polylines).
    At the corner's own arc length the pose has the turned heading; the heading before the turn
    is the limit from below. Case validation wants ``|angle| < pi`` and a segment of positive
    length on both sides (docs/cases.md).
    """

    angle: float

    @property
    def length(self) -> float:
        """0 m: a corner takes no arc length (so code summing ``seg.length`` needs no case)."""
        return 0.0


Segment = LineSegment | ArcSegment | ClothoidSegment | CornerSegment


class PathSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A CoG path: start point ``[x, y]`` [m], start ``heading`` [rad], then segments in order.

    Position is continuous by construction (each segment starts where the previous one ends).
    Heading is continuous too (each segment starts tangent to the previous one) except at a
    :class:`CornerSegment`, where it turns by the corner's angle.
    """

    start: tuple[float, float]
    heading: float
    segments: list[Segment]


PhaseKind = Literal["constant", "accelerate", "brake"]


class Phase(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """One phase of a speed profile: ``duration`` [s] at constant ``acceleration`` [m/s^2].

    ``kind`` states the intent and is checked against the sign: ``constant`` needs acceleration 0,
    ``accelerate`` > 0, ``brake`` < 0 (a deceleration of 6 m/s^2 is written ``acceleration = -6``).
    """

    kind: PhaseKind
    duration: float
    acceleration: float = 0.0


class SpeedSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A speed profile: ``initial`` speed [m/s] at t = 0, then phases in order.

    After the last phase the speed stays constant.
    """

    initial: float
    phases: list[Phase] = msgspec.field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Path evaluator
# --------------------------------------------------------------------------------------------

_GL = np.polynomial.legendre.leggauss(16)
GL_NODES = 0.5 * (_GL[0] + 1.0)
"""16 Gauss-Legendre nodes on [0, 1] for the clothoid tangent integral (numpy and compiled)."""
GL_WEIGHTS = 0.5 * _GL[1]
"""The weights of :data:`GL_NODES` (they sum to 1)."""
_CLOTHOID_MAX_TURN = 0.25  # rad of heading change per internal piece (keeps quadrature exact)

PIECE_COLUMNS = ("s0", "x0", "y0", "h0", "k0", "dk")
"""Columns of :meth:`Path.packed`, per piece: start arc length [m], start position x, y [m],
start heading [rad], start curvature [1/m], curvature rate [1/m^2] (0 except on clothoids)."""


def _chord(u: np.ndarray, k: np.ndarray, h0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement after arc length ``u`` on a constant-curvature segment (k may be 0)."""
    # chord length 2 sin(k u / 2) / k = u sinc(k u / 2 pi) is exact and stable as k -> 0
    chord = u * np.sinc(k * u / (2.0 * np.pi))
    mid = h0 + 0.5 * k * u
    return chord * np.cos(mid), chord * np.sin(mid)


class Path:
    """Evaluator of a :class:`PathSpec`: pose and curvature at arc length ``s`` [m], vectorized.

    Internally the path is a table of pieces (start arc length, start pose, start curvature,
    curvature rate). Clothoids are split into pieces of at most 0.25 rad of heading change. A
    corner adds no (zero-length) piece: it turns the start heading of the next piece, and of
    ``end_pose`` when it comes last.
    """

    def __init__(self, spec: PathSpec):
        self.spec = spec
        s0: list[float] = []
        x0: list[float] = []
        y0: list[float] = []
        h0: list[float] = []
        k0: list[float] = []
        dk: list[float] = []
        length: list[float] = []
        x, y = float(spec.start[0]), float(spec.start[1])
        h = float(spec.heading)
        s = 0.0
        for seg in spec.segments:
            if isinstance(seg, CornerSegment):
                h += float(seg.angle)
                continue
            if isinstance(seg, LineSegment):
                pieces = [(seg.length, 0.0, 0.0)]
            elif isinstance(seg, ArcSegment):
                pieces = [(seg.length, 1.0 / seg.radius, 0.0)]
            else:
                rate = (seg.curvature_end - seg.curvature_start) / seg.length
                turn = abs(seg.length * 0.5 * (seg.curvature_start + seg.curvature_end))
                turn = max(
                    turn, abs(seg.curvature_start) * seg.length, abs(seg.curvature_end) * seg.length
                )
                n = max(1, int(np.ceil(turn / _CLOTHOID_MAX_TURN)))
                piece = seg.length / n
                pieces = [(piece, seg.curvature_start + rate * piece * i, rate) for i in range(n)]
            for plen, pk0, pdk in pieces:
                s0.append(s)
                x0.append(x)
                y0.append(y)
                h0.append(h)
                k0.append(pk0)
                dk.append(pdk)
                length.append(plen)
                ex, ey, eh = self._piece_pose(
                    np.array([plen]), np.array([x]), np.array([y]), np.array([h]),
                    np.array([pk0]), np.array([pdk]),
                )  # fmt: skip
                x, y, h = float(ex[0]), float(ey[0]), float(eh[0])
                s += plen
        self.length = s
        """Total arc length [m] of the described segments."""
        self.end_pose = (x, y, h)
        """Pose (x, y, heading) at the end of the last segment."""
        self._s0 = np.array(s0)
        self._x0 = np.array(x0)
        self._y0 = np.array(y0)
        self._h0 = np.array(h0)
        self._k0 = np.array(k0)
        self._dk = np.array(dk)
        self._len = np.array(length)

    @classmethod
    def from_spec(cls, spec: PathSpec) -> Path:
        return cls(spec)

    def packed(self) -> np.ndarray:
        """The piece table the compiled kernels (:mod:`crashviz.sim.kinematics`) evaluate:
        float64 (pieces, 6), C order, columns :data:`PIECE_COLUMNS`, one row per piece in order
        of arc length. A corner has no row (the next piece starts with the turned heading), so
        a path of corners only has none. Built once per path, read-only."""
        return self._packed

    @functools.cached_property
    def _packed(self) -> np.ndarray:
        table = np.stack([self._s0, self._x0, self._y0, self._h0, self._k0, self._dk], axis=1)
        table.setflags(write=False)
        return table

    @staticmethod
    def _piece_pose(u, x0, y0, h0, k0, dk):
        """Pose after arc length ``u`` [m] into pieces with the given start values (1-D arrays)."""
        heading = h0 + k0 * u + 0.5 * dk * u * u
        dx, dy = _chord(u, k0, h0)
        clo = dk != 0.0
        if np.any(clo):
            uc = u[clo][:, None]
            tau = uc * GL_NODES[None, :]
            th = h0[clo][:, None] + k0[clo][:, None] * tau + 0.5 * dk[clo][:, None] * tau * tau
            dx = dx.copy()
            dy = dy.copy()
            dx[clo] = uc[:, 0] * (np.cos(th) @ GL_WEIGHTS)
            dy[clo] = uc[:, 0] * (np.sin(th) @ GL_WEIGHTS)
        return x0 + dx, y0 + dy, heading

    def _locate(self, s: np.ndarray):
        """Piece index and offset for arc lengths s (flat), with straight extensions at the ends."""
        idx = np.searchsorted(self._s0, s, side="right") - 1
        idx = np.clip(idx, 0, len(self._s0) - 1)
        u = s - self._s0[idx]
        return idx, u

    def pose_at(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CoG pose at arc length ``s`` [m] (any shape): ``(x, y, heading)`` [m, m, rad].

        Beyond the ends the path continues straight along the end tangents.
        """
        s = np.asarray(s, dtype=float)
        shape = s.shape
        flat = s.reshape(-1)
        x = np.empty_like(flat)
        y = np.empty_like(flat)
        h = np.empty_like(flat)
        before = flat < 0.0
        # a path of corners only has no pieces: from s = 0 on, it is its end extension
        after = flat > self.length if len(self._s0) else ~before
        inside = ~(before | after)
        if np.any(inside):
            idx, u = self._locate(flat[inside])
            xi, yi, hi = self._piece_pose(
                u, self._x0[idx], self._y0[idx], self._h0[idx], self._k0[idx], self._dk[idx]
            )
            x[inside], y[inside], h[inside] = xi, yi, hi
        if np.any(before):
            u = flat[before]
            hs = float(self.spec.heading)
            x[before] = self.spec.start[0] + u * np.cos(hs)
            y[before] = self.spec.start[1] + u * np.sin(hs)
            h[before] = hs
        if np.any(after):
            u = flat[after] - self.length
            ex, ey, eh = self.end_pose
            x[after] = ex + u * np.cos(eh)
            y[after] = ey + u * np.sin(eh)
            h[after] = eh
        return x.reshape(shape), y.reshape(shape), h.reshape(shape)

    def curvature_at(self, s) -> np.ndarray:
        """Signed curvature [1/m] at arc length ``s`` (0 on the straight extensions and on
        lines; a corner's turn is a jump of heading, not a curvature, so it adds nothing here)."""
        s = np.asarray(s, dtype=float)
        flat = s.reshape(-1)
        if not len(self._s0):
            return np.zeros(s.shape)
        idx, u = self._locate(flat)
        k = self._k0[idx] + self._dk[idx] * u
        k = np.where((flat < 0.0) | (flat > self.length), 0.0, k)
        return k.reshape(s.shape)


# --------------------------------------------------------------------------------------------
# Speed profile evaluator
# --------------------------------------------------------------------------------------------

PHASE_COLUMNS = ("t_start", "v_start", "d_start", "acceleration")
"""Columns of :meth:`SpeedProfile.packed`, per phase: start time [s], speed [m/s] and distance
since t = 0 [m] at the start, acceleration [m/s^2]."""


class SpeedProfile:
    """Evaluator of a :class:`SpeedSpec`: speed, distance and acceleration at time ``t`` [s].

    Piecewise constant acceleration, speed clamped at zero (a vehicle that brakes to a stop stays
    at rest until an accelerating phase). Vectorized over ``t``.
    """

    def __init__(self, initial: float, phases: list[tuple[float, float]]):
        """``initial`` speed [m/s]; ``phases`` as ``(duration [s], acceleration [m/s^2])``."""
        self.initial = float(initial)
        t0 = [0.0]
        v0 = [self.initial]
        d0 = [0.0]
        acc = []
        for duration, a in phases:
            acc.append(float(a))
            v, d = self._advance(v0[-1], d0[-1], float(a), float(duration))
            t0.append(t0[-1] + float(duration))
            v0.append(v)
            d0.append(d)
        acc.append(0.0)  # open-ended final phase: constant speed
        self._t0 = np.array(t0)
        self._v0 = np.array(v0)
        self._d0 = np.array(d0)
        self._a = np.array(acc)

    @classmethod
    def from_spec(cls, spec: SpeedSpec) -> SpeedProfile:
        return cls(spec.initial, [(p.duration, p.acceleration) for p in spec.phases])

    @staticmethod
    def _advance(v: float, d: float, a: float, tau: float) -> tuple[float, float]:
        if a < 0.0 and v + a * tau < 0.0:
            t_stop = v / -a
            return 0.0, d + v * t_stop + 0.5 * a * t_stop * t_stop
        return v + a * tau, d + v * tau + 0.5 * a * tau * tau

    @property
    def end_time(self) -> float:
        """Time [s] at which the last described phase ends (constant speed afterwards)."""
        return float(self._t0[-1])

    def phase_table(self) -> dict[str, np.ndarray]:
        """Per-phase arrays: ``t_start`` [s], ``t_end`` [s] (inf for the open final phase),
        ``v_start`` [m/s], ``d_start`` [m] (distance travelled since t = 0) and ``acceleration``
        [m/s^2]. The last row is the open-ended constant-speed phase after the described ones."""
        t_end = np.append(self._t0[1:], np.inf)
        return {
            "t_start": self._t0.copy(),
            "t_end": t_end,
            "v_start": self._v0.copy(),
            "d_start": self._d0.copy(),
            "acceleration": self._a.copy(),
        }

    def _phase(self, t: np.ndarray):
        # clip by minimum/maximum: the same index, without np.clip's overhead on scalars
        i = np.minimum(np.maximum(np.searchsorted(self._t0, t, side="right") - 1, 0),
                       len(self._t0) - 1)  # fmt: skip
        tau = np.maximum(t - self._t0[i], 0.0)
        return i, tau

    def speed_at(self, t) -> np.ndarray:
        """Speed [m/s] at time ``t`` [s] (any shape); the initial speed for t < 0."""
        t = np.asarray(t, dtype=float)
        i, tau = self._phase(t)
        v = np.maximum(self._v0[i] + self._a[i] * tau, 0.0)
        return v

    def distance_at(self, t) -> np.ndarray:
        """Distance travelled [m] since t = 0 (negative for t < 0, at the initial speed)."""
        t = np.asarray(t, dtype=float)
        i, tau = self._phase(t)
        v0 = self._v0[i]
        a = self._a[i]
        # time until standstill inside this phase (inf when not braking to a stop); the
        # divisor is -a > 0 or 1, never 0
        t_stop = np.where(a < 0.0, v0 / np.where(a < 0.0, -a, 1.0), np.inf)
        tt = np.minimum(tau, t_stop)
        d = self._d0[i] + v0 * tt + 0.5 * a * tt * tt
        return np.where(t < 0.0, self.initial * t, d)

    def acceleration_at(self, t) -> np.ndarray:
        """Nominal longitudinal acceleration [m/s^2] at time ``t`` (0 while at rest)."""
        t = np.asarray(t, dtype=float)
        i, tau = self._phase(t)
        a = self._a[i]
        moving = (self._v0[i] + a * tau > 0.0) | (a > 0.0)
        return np.where((t < 0.0) | ~moving, 0.0, a)

    def packed(self) -> np.ndarray:
        """The phase table the compiled twin :func:`profile_at` (and :mod:`crashviz.sim.kinematics`)
        evaluates: float64 (phases, 4), C order, columns :data:`PHASE_COLUMNS`, the rows of
        :meth:`phase_table` (the last one the open constant-speed phase). Built once per
        profile, read-only."""
        return self._packed

    @functools.cached_property
    def _packed(self) -> np.ndarray:
        table = np.stack([self._t0, self._v0, self._d0, self._a], axis=1)
        table.setflags(write=False)
        return table

    def phase_lists(self) -> tuple[list[float], list[float]]:
        """``phase_table()``'s ``t_start`` and ``acceleration`` as lists of floats, for the brake
        model's knots (cached; do not modify)."""
        return self._lists

    @functools.cached_property
    def _lists(self) -> tuple[list[float], list[float]]:
        return self._t0.tolist(), self._a.tolist()

    def speed_distance(self, t: float) -> tuple[float, float]:
        """``(speed_at(t), distance_at(t))`` for one time ``t`` [s], bit for bit, by the compiled
        twin :func:`profile_at` (no numpy per-call overhead: the brake model asks once per act)."""
        v, d, _ = profile_at(self._flat, 0, len(self._t0), self.initial, float(t))
        return v, d

    def acceleration_scalar(self, t: float) -> float:
        """:meth:`acceleration_at` for one time ``t`` [s], bit for bit, by :func:`profile_at`."""
        return profile_at(self._flat, 0, len(self._t0), self.initial, float(t))[2]  # type: ignore[no-any-return]

    @functools.cached_property
    def _flat(self) -> np.ndarray:
        return self._packed.reshape(-1)


@njit(cache=True, inline="always")
def search_right(arr, base, stride, n, x):
    """``clip(searchsorted(column, x, side='right') - 1, 0, n - 1)`` on the strided column
    ``arr[base::stride][:n]`` (sorted): the row of a piece table that holds ``x``, compiled."""
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) >> 1
        if x < arr[base + mid * stride]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    if i < 0:
        i = 0
    if i > n - 1:
        i = n - 1
    return i


@njit(cache=True, inline="always")
def profile_at(table, base, n, initial, t):
    """``(speed, distance, acceleration)`` at one time ``t`` [s] of the speed profile whose
    :meth:`SpeedProfile.packed` rows (n of them, row-major) start at ``table[base]``, with
    ``initial`` speed [m/s]: the compiled twin of :meth:`SpeedProfile.speed_at`,
    :meth:`~SpeedProfile.distance_at` and :meth:`~SpeedProfile.acceleration_at`, the same
    float64 operations in the same order (so the same bits)."""
    r = base + 4 * search_right(table, base, 4, n, t)
    tau = t - table[r]
    if tau < 0.0:
        tau = 0.0
    v0 = table[r + 1]
    a = table[r + 3]
    v = v0 + a * tau
    if v < 0.0:
        v = 0.0
    t_stop = v0 / -a if a < 0.0 else np.inf
    tt = tau if tau < t_stop else t_stop
    d = table[r + 2] + v0 * tt + 0.5 * a * tt * tt
    if t < 0.0:
        d = initial * t
    moving = (v0 + a * tau > 0.0) or (a > 0.0)
    acc = 0.0 if (t < 0.0 or not moving) else a
    return v, d, acc


# --------------------------------------------------------------------------------------------
# Vehicle motion
# --------------------------------------------------------------------------------------------


class VehicleMotion:
    """A vehicle's CoG moving along a :class:`Path` with a :class:`SpeedProfile` (no side slip)."""

    def __init__(self, path: Path, profile: SpeedProfile):
        self.path = path
        self.profile = profile

    @classmethod
    def from_specs(cls, path: PathSpec, speed: SpeedSpec) -> VehicleMotion:
        return cls(Path(path), SpeedProfile.from_spec(speed))

    def distance_at(self, t) -> np.ndarray:
        """Arc length [m] along the path at time ``t`` [s]."""
        return self.profile.distance_at(t)

    def speed_at(self, t) -> np.ndarray:
        """Speed [m/s] at time ``t`` [s]."""
        return self.profile.speed_at(t)

    def pose_at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CoG pose ``(x, y, heading)`` [m, m, rad] at time ``t`` [s] (any shape)."""
        return self.path.pose_at(self.profile.distance_at(t))

    def velocity_at(self, t) -> np.ndarray:
        """CoG velocity [m/s] in the ground frame, shape ``t.shape + (2,)``."""
        v = self.profile.speed_at(t)
        _, _, h = self.path.pose_at(self.profile.distance_at(t))
        return np.stack([v * np.cos(h), v * np.sin(h)], axis=-1)

    def yaw_rate_at(self, t) -> np.ndarray:
        """Yaw rate [rad/s] = speed x path curvature at time ``t`` [s]."""
        return self.profile.speed_at(t) * self.path.curvature_at(self.profile.distance_at(t))

    def state_at(
        self, t
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, heading, vx, vy, yaw_rate)`` at time ``t`` in one evaluation."""
        s = self.profile.distance_at(t)
        v = self.profile.speed_at(t)
        x, y, h = self.path.pose_at(s)
        return x, y, h, v * np.cos(h), v * np.sin(h), v * self.path.curvature_at(s)
