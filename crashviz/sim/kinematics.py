"""Compiled motion: the pre-crash (and braked) vehicle motion, outlines and first contact in numba.

The forward simulation evaluates the two vehicles' motions thousands of times per run: every
frame, the frames again after a system brakes, the section search for the exact first contact and
the sub-steps of the smallest gap. :mod:`crashviz.sim.motion` and :mod:`crashviz.sim.brake` define that
motion with numpy (any array shape, any caller); this module evaluates the same formulas in
compiled loops over one flat array per motion, so a call costs microseconds instead of the
hundreds numpy's per-call overhead adds to small arrays.

A motion is *packed* (:func:`pack`) into one float64 array::

    [0] pieces P  [1] phases Q  [2] brake pieces B (0: no brake)  [3] path length
    [4:7] start x, y, heading  [7:10] end x, y, heading  [10] initial speed  [11] brake start
    then P x 6 (s0, x0, y0, h0, k0, dk), Q x 4 (t0, v0, d0, a), B x 6 (k, v, d, alpha, beta, stop)

with exactly the tables :meth:`crashviz.sim.motion.Path.packed`,
:meth:`crashviz.sim.motion.SpeedProfile.packed` and :meth:`crashviz.sim.brake.BrakedProfile.packed`
return (a corner of the path is no piece: the next piece starts with the turned heading, and the
end pose has it). The speed profiles are evaluated by their compiled twins beside their numpy
originals (:func:`crashviz.sim.motion.profile_at`, :func:`crashviz.sim.brake.braked_at`); the path
here, with the evaluator's own formulas (the chord formula for lines and arcs, 16-point
Gauss-Legendre quadrature for clothoid pieces, the straight extensions beyond the path's ends);
the results agree with the numpy evaluators to rounding (``tests/test_kinematics.py`` checks
1e-12 on every library case). The simulation uses this
module for every motion it can pack and the numpy evaluators for anything else (a motion object
of another type), so the one-at-a-time and the batched paths run the same arithmetic.
"""

from __future__ import annotations

import math
import weakref
from typing import Any

import numpy as np
from numba import njit

from crashviz.model.contact import overlap_convex_into, pair_distance
from crashviz.sim.brake import BrakedProfile, braked_at
from crashviz.sim.cms import contact_interval_batch
from crashviz.sim.motion import GL_NODES, GL_WEIGHTS, Path, SpeedProfile, profile_at, search_right

__all__ = ["frames", "min_clearance", "outlines", "pack", "packed_of", "refine_contact", "states"]

_HEADER = 12
_P = 6
_Q = 4
_B = 6


def pack(path: Any, profile: Any) -> np.ndarray | None:
    """The packed array of a motion on ``path`` (:class:`crashviz.sim.motion.Path`) with ``profile``
    (:class:`crashviz.sim.motion.SpeedProfile`, or :class:`crashviz.sim.brake.BrakedProfile` on one),
    or None for anything else (and for a path without pieces: corners only, no length)."""
    if type(path) is not Path:
        return None
    pieces = path.packed()
    if not len(pieces):
        return None
    braked = None
    nominal = profile
    if type(profile) is BrakedProfile:
        braked, nominal = profile, profile.nominal
    if type(nominal) is not SpeedProfile:
        return None
    phases = nominal.packed()
    n_p = len(pieces)
    n_q = len(phases)
    n_b = 0 if braked is None else len(braked.packed())
    head = np.zeros(_HEADER)
    head[0], head[1], head[2] = n_p, n_q, n_b
    head[3] = path.length
    head[4], head[5], head[6] = path.spec.start[0], path.spec.start[1], path.spec.heading
    head[7], head[8], head[9] = path.end_pose
    head[10] = nominal.initial
    head[11] = -np.inf if braked is None else braked.t_start
    parts = [head, pieces.reshape(-1), phases.reshape(-1)]
    if braked is not None:
        parts.append(braked.packed().reshape(-1))
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


_PACKED: weakref.WeakKeyDictionary[Any, np.ndarray | None] = weakref.WeakKeyDictionary()
""":func:`packed_of`'s cache: motion object -> its packed array (or None), while it lives."""


def packed_of(motion: Any) -> np.ndarray | None:
    """The packed array of a motion object (``path`` and ``profile`` attributes), None when it
    cannot be packed; cached per object while it lives (for objects that take weak references
    and hash by identity; others are packed on every call)."""
    try:
        return _PACKED[motion]
    except (KeyError, TypeError):
        pass
    path = getattr(motion, "path", None)
    profile = getattr(motion, "profile", None)
    arr = None if path is None or profile is None else pack(path, profile)
    try:
        _PACKED[motion] = arr
    except TypeError:
        pass
    return arr


@njit(cache=True)
def _profile(m, t):
    """(distance, speed) at time t: the compiled twins of SpeedProfile's and BrakedProfile's
    evaluators on the packed tables."""
    n_p = int(m[0])
    n_q = int(m[1])
    n_b = int(m[2])
    if n_b > 0 and t > m[11]:
        v, d = braked_at(m, _HEADER + _P * n_p + _Q * n_q, n_b, t)
        return d, v
    v, d, _ = profile_at(m, _HEADER + _P * n_p, n_q, m[10], t)
    return d, v


@njit(cache=True)
def _pose(m, s, glx, glw):
    """(x, y, heading, curvature) at arc length s: Path.pose_at and curvature_at."""
    n_p = int(m[0])
    length = m[3]
    if s < 0.0:
        h = m[6]
        return m[4] + s * math.cos(h), m[5] + s * math.sin(h), h, 0.0
    if s > length:
        u = s - length
        h = m[9]
        return m[7] + u * math.cos(h), m[8] + u * math.sin(h), h, 0.0
    i = search_right(m, _HEADER, _P, n_p, s)
    r = _HEADER + _P * i
    u = s - m[r]
    x0 = m[r + 1]
    y0 = m[r + 2]
    h0 = m[r + 3]
    k0 = m[r + 4]
    dk = m[r + 5]
    heading = h0 + k0 * u + 0.5 * dk * u * u
    if dk != 0.0:
        sx = 0.0
        sy = 0.0
        for j in range(glx.shape[0]):
            tau = u * glx[j]
            th = h0 + k0 * tau + 0.5 * dk * tau * tau
            sx += math.cos(th) * glw[j]
            sy += math.sin(th) * glw[j]
        dx = u * sx
        dy = u * sy
    else:
        # np.sinc(x) = sin(pi x) / (pi x), with x = 0 replaced by 1e-20 (numpy's own rule)
        xs = k0 * u / (2.0 * math.pi)
        yv = math.pi * (xs if xs != 0.0 else 1.0e-20)
        chord = u * (math.sin(yv) / yv)
        mid = h0 + 0.5 * k0 * u
        dx = chord * math.cos(mid)
        dy = chord * math.sin(mid)
    return x0 + dx, y0 + dy, heading, k0 + dk * u


@njit(cache=True)
def _state(m, t, glx, glw, out, j):
    d, v = _profile(m, t)
    x, y, h, k = _pose(m, d, glx, glw)
    out[0, j] = x
    out[1, j] = y
    out[2, j] = h
    out[3, j] = v * math.cos(h)
    out[4, j] = v * math.sin(h)
    out[5, j] = v * k


@njit(cache=True)
def _states_kernel(m, t, glx, glw):
    out = np.empty((6, t.shape[0]))
    for j in range(t.shape[0]):
        _state(m, t[j], glx, glw, out, j)
    return out


def states(packed: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(6, N) ``x, y, heading, vx, vy, yaw_rate`` of a packed motion at times ``t`` (N,):
    :meth:`crashviz.sim.motion.VehicleMotion.state_at`'s values."""
    return _states_kernel(
        packed, np.ascontiguousarray(t, dtype=np.float64).ravel(), GL_NODES, GL_WEIGHTS
    )


@njit(cache=True, inline="always")
def _corners(dim, x, y, h, o, b):
    """Outline corners (crashviz.model.vehicle.outline_world) of a vehicle with dim = (length, width,
    cog_to_front) at pose (x, y, h) into o[b] (4, 2)."""
    d = dim[2]
    rear = d - dim[0]
    half = 0.5 * dim[1]
    c = math.cos(h)
    s = math.sin(h)
    lx0 = d
    ly0 = -half
    o[b, 0, 0] = x + c * lx0 - s * ly0
    o[b, 0, 1] = y + s * lx0 + c * ly0
    ly1 = half
    o[b, 1, 0] = x + c * lx0 - s * ly1
    o[b, 1, 1] = y + s * lx0 + c * ly1
    o[b, 2, 0] = x + c * rear - s * ly1
    o[b, 2, 1] = y + s * rear + c * ly1
    o[b, 3, 0] = x + c * rear - s * ly0
    o[b, 3, 1] = y + s * rear + c * ly0


@njit(cache=True)
def _outline_kernel(dim, st):
    n = st.shape[1]
    o = np.empty((n, 4, 2))
    for b in range(n):
        _corners(dim, st[0, b], st[1, b], st[2, b], o, b)
    return o


def outlines(dim: np.ndarray, st: np.ndarray) -> np.ndarray:
    """(N, 4, 2) outline corners of a vehicle (``dim`` = length, width, cog_to_front [m]) on the
    states ``st`` (6, N) (or (3+, N)): :func:`crashviz.model.vehicle.outline_world`'s corners."""
    return _outline_kernel(dim, st)


@njit(cache=True)
def _overlap_at(m1, m2, d1, d2, t, glx, glw, st, o1, o2, A, B):
    _state(m1, t, glx, glw, st, 0)
    _state(m2, t, glx, glw, st, 1)
    _corners(d1, st[0, 0], st[1, 0], st[2, 0], o1, 0)
    _corners(d2, st[0, 1], st[1, 1], st[2, 1], o2, 0)
    return overlap_convex_into(o1[0], o2[0], A, B)


@njit(cache=True)
def _refine_kernel(m1, m2, d1, d2, t_lo, t_hi, tol, ways, glx, glw):
    st = np.empty((6, 2))
    o1 = np.empty((1, 4, 2))
    o2 = np.empty((1, 4, 2))
    A = np.empty((4, 2))
    B = np.empty((4, 2))
    lo = t_lo
    hi = t_hi
    # section search: the first overlapping one of ways - 1 interior points per round
    while hi - lo > tol:
        span = hi - lo
        last_free = lo
        hit = hi
        found = False
        moved = False
        for k in range(1, ways):
            tk = lo + span * (k / ways)
            if not (tk > lo and tk < hi):
                continue
            moved = True
            if _overlap_at(m1, m2, d1, d2, tk, glx, glw, st, o1, o2, A, B):
                hit = tk
                found = True
                break
            last_free = tk
        if not moved:
            break  # float resolution reached
        lo = last_free
        if found:
            hi = hit
    # the contact module's bisection check and finish (first_contact_time)
    if _overlap_at(m1, m2, d1, d2, lo, glx, glw, st, o1, o2, A, B):
        return np.nan  # overlapping at the free end: more than one transition
    if not _overlap_at(m1, m2, d1, d2, hi, glx, glw, st, o1, o2, A, B):
        return np.nan
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if _overlap_at(m1, m2, d1, d2, mid, glx, glw, st, o1, o2, A, B):
            hi = mid
        else:
            lo = mid
    return hi


def refine_contact(
    m1: np.ndarray,
    m2: np.ndarray,
    dim1: np.ndarray,
    dim2: np.ndarray,
    t_lo: float,
    t_hi: float,
    tol: float = 1e-10,
    ways: int = 64,
) -> float:
    """Exact first contact [s] in ``(t_lo, t_hi]`` of two packed motions with outlines ``dim1``,
    ``dim2`` (length, width, cog_to_front): a ``ways``-way section search (each round scans its
    interior points in time order and keeps the first overlapping one, so a 10 ms bracket is
    below 1e-10 s after five rounds of 64), then the bisection of
    :func:`crashviz.model.contact.first_contact_time` to ``tol``. The outlines must be free at ``t_lo``
    and overlap at ``t_hi`` (ValueError otherwise)."""
    t = _refine_kernel(m1, m2, dim1, dim2, float(t_lo), float(t_hi), float(tol), int(ways),
                       GL_NODES, GL_WEIGHTS)  # fmt: skip
    if not math.isfinite(t):
        raise ValueError(
            f"refine_contact: the outlines must be free at {t_lo} and overlap at {t_hi}"
        )
    return float(t)


@njit(cache=True)
def _frames_kernel(m1, m2, d1, d2, t, j0, glx, glw, fixed, b_st, b_o1, b_o2, b_over, b_ttc, stop):
    n = t.shape[0]
    st = np.full((2, 6, n), np.nan)
    o1 = np.full((n, 4, 2), np.nan)
    o2 = np.full((n, 4, 2), np.nan)
    over = np.zeros(n, dtype=np.bool_)
    ttc = np.full(n, np.inf)
    for j in range(j0):  # the base frames before j0, as they are
        st[:, :, j] = b_st[:, :, j]
        o1[j] = b_o1[j]
        o2[j] = b_o2[j]
        over[j] = b_over[j]
        ttc[j] = b_ttc[j]
    w = np.empty((n, 2))
    A = np.empty((4, 2))
    B = np.empty((4, 2))
    s1 = st[0]
    s2 = st[1]
    m = n
    for j in range(j0, n):
        if fixed == 0:
            s1[:, j] = b_st[0, :, j]
            o1[j] = b_o1[j]
        else:
            _state(m1, t[j], glx, glw, s1, j)
            _corners(d1, s1[0, j], s1[1, j], s1[2, j], o1, j)
        if fixed == 1:
            s2[:, j] = b_st[1, :, j]
            o2[j] = b_o2[j]
        else:
            _state(m2, t[j], glx, glw, s2, j)
            _corners(d2, s2[0, j], s2[1, j], s2[2, j], o2, j)
        over[j] = overlap_convex_into(o1[j], o2[j], A, B)
        w[j, 0] = s2[3, j] - s1[3, j]  # vehicle 2's velocity relative to vehicle 1's
        w[j, 1] = s2[4, j] - s1[4, j]
        if stop and over[j]:
            m = j + 1
            break
    enter, leave = contact_interval_batch(o1[j0:m], o2[j0:m], w[j0:m])
    for j in range(j0, m):
        e = enter[j - j0]
        x = leave[j - j0]
        if e <= x and x >= 0.0:
            ttc[j] = e if e > 0.0 else 0.0
    return st, o1, o2, over, ttc


_NO_ST = np.zeros((2, 6, 0))
_NO_O = np.zeros((0, 4, 2))
_NO_B = np.zeros(0, dtype=np.bool_)
_NO_T = np.zeros(0)


def frames(
    m1: np.ndarray,
    m2: np.ndarray,
    dim1: np.ndarray,
    dim2: np.ndarray,
    t: np.ndarray,
    *,
    base: tuple[np.ndarray, ...] | None = None,
    start: int = 0,
    fixed: int | None = None,
    stop_at_overlap: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both vehicles on the frame times ``t`` (N,) in one pass: states (2, 6, N), outlines
    (N, 4, 2) each, whether they overlap or touch (the separating-axis test of
    :func:`crashviz.model.contact.outlines_overlap_batch`) and the swept TTC of
    :func:`crashviz.sim.cms.time_to_collision` (0 when overlapping, inf when never touching).

    ``base = (states, outlines1, outlines2, overlap, ttc)``: frames on the same times computed
    by this function; frames before ``start`` are taken from it as they are, and with ``fixed =
    i`` vehicle i's frames from ``start`` on too (it drives on unchanged), so only the other
    vehicle is evaluated there. ``stop_at_overlap``: nothing after the first overlapping frame
    from ``start`` on is evaluated (states and outlines NaN, no overlap, TTC inf), for a
    caller that reads only the frames up to the first contact."""
    t = np.ascontiguousarray(t, dtype=np.float64).ravel()
    if base is None:
        b: tuple[np.ndarray, ...] = (_NO_ST, _NO_O, _NO_O, _NO_B, _NO_T)
        start, fixed = 0, None
    else:
        b = tuple(np.ascontiguousarray(x) for x in base)
    return _frames_kernel(  # type: ignore[no-any-return, call-arg]
        m1, m2, dim1, dim2, t, int(start), GL_NODES, GL_WEIGHTS, -1 if fixed is None else int(fixed),
        *b, bool(stop_at_overlap),
    )  # fmt: skip


@njit(cache=True)
def _clearance_kernel(m1, m2, d1, d2, t, o1, o2, over, sub, glx, glw):
    n = t.shape[0]
    # every corner of an outline lies within its diagonal of its first corner, so the first
    # corners' distance minus both diagonals is a lower bound of a frame's gap. The frame with
    # the smallest bound gives an upper bound of the minimum; only frames whose bound does not
    # exceed it can hold the minimum, and only those are measured (the minimum and its first
    # index are those of the full scan)
    reach = math.hypot(d1[0], d1[1]) + math.hypot(d2[0], d2[1])
    lb = np.empty(n)
    j_best = 0
    for j in range(n):
        if over[j]:
            lb[j] = 0.0
        else:
            c = math.hypot(o1[j, 0, 0] - o2[j, 0, 0], o1[j, 0, 1] - o2[j, 0, 1])
            lb[j] = c - reach
        if lb[j] < lb[j_best]:
            j_best = j
    upper = 0.0 if over[j_best] else pair_distance(o1, o2, j_best)
    cut = upper * (1.0 + 1e-9) + 1e-9
    k = 0
    dk = np.inf
    for j in range(n):
        if lb[j] > cut:
            continue
        dj = 0.0 if over[j] else pair_distance(o1, o2, j)
        if dj < dk:
            dk = dj
            k = j
    lo = t[max(k - 1, 0)]
    hi = t[min(k + 1, n - 1)]
    if not hi > lo:
        return dk, t[k]
    # np.linspace(lo, hi, 2 sub + 1): i * step + lo, the last point hi exactly
    num = 2 * sub + 1
    step = (hi - lo) / (num - 1)
    st = np.empty((6, 2))
    q1 = np.empty((1, 4, 2))
    q2 = np.empty((1, 4, 2))
    A = np.empty((4, 2))
    B = np.empty((4, 2))
    best = np.inf
    t_best = lo
    for i in range(num):
        ti = hi if i == num - 1 else i * step + lo
        _state(m1, ti, glx, glw, st, 0)
        _state(m2, ti, glx, glw, st, 1)
        _corners(d1, st[0, 0], st[1, 0], st[2, 0], q1, 0)
        _corners(d2, st[0, 1], st[1, 1], st[2, 1], q2, 0)
        di = 0.0 if overlap_convex_into(q1[0], q2[0], A, B) else pair_distance(q1, q2, 0)
        if di < best:
            best = di
            t_best = ti
    if best < dk:
        return best, t_best
    return dk, t[k]


def min_clearance(
    m1: np.ndarray,
    m2: np.ndarray,
    dim1: np.ndarray,
    dim2: np.ndarray,
    t: np.ndarray,
    o1: np.ndarray,
    o2: np.ndarray,
    over: np.ndarray,
    sub: int = 64,
) -> tuple[float, float]:
    """``(distance, time)`` of the smallest gap between the outlines over frames ``t`` with
    outlines ``o1``, ``o2`` and overlap flags ``over`` (distance 0 where they overlap), the frame
    with the smallest gap refined on ``sub`` sub-steps each side: the procedure and arithmetic
    of :func:`crashviz.sim.stages.min_clearance` in one compiled pass."""
    d, tt = _clearance_kernel(m1, m2, dim1, dim2, t, o1, o2, over, int(sub), GL_NODES, GL_WEIGHTS)
    return float(d), float(tt)
