"""Collision mitigation system (CMS): TTC prediction, trigger and brake actuator.

Paper section "ADAS simulation": the CMS estimates whether another object is on collision course
under the assumption of constant velocity and velocity direction of both vehicles, triggers a
braking manoeuvre when the time to collision (TTC) drops below 1.8 s, and brakes with 8 m/s^2
after a system latency and a lag (build-up) time. The paper gives no values for latency and lag;
our defaults and their sources are in :class:`CMSParams`.

TTC uses the vehicles' outlines, not points: the earliest time the two rectangles, each translated
with its own constant CoG velocity (headings frozen), touch. Because both outlines are convex and
only translate, they overlap at time t iff their projections overlap on every edge normal of both
(separating-axis theorem); on each axis the overlap times form one interval that is linear in t,
so the TTC is the closed-form intersection of those intervals (a swept separating-axis test).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crashviz.core.params import CMSParams
from crashviz.sim.brake import ramp


def contact_interval(
    outline1: np.ndarray, velocity1: np.ndarray, outline2: np.ndarray, velocity2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Time interval [t_enter, t_exit] [s] during which two translating convex outlines overlap.

    ``outline*`` (..., V, 2) [m] at t = 0, ``velocity*`` (..., 2) [m/s], constant; leading axes
    broadcast. Negative times are in the past. Empty intervals (never touching) have
    t_enter > t_exit (or t_enter = inf). Touching counts as overlap.
    """
    o1 = np.asarray(outline1, dtype=float)
    o2 = np.asarray(outline2, dtype=float)
    w = np.asarray(velocity2, dtype=float) - np.asarray(velocity1, dtype=float)  # 2 relative to 1
    lead = np.broadcast_shapes(o1.shape[:-2], o2.shape[:-2], w.shape[:-1])
    o1 = np.ascontiguousarray(np.broadcast_to(o1, lead + o1.shape[-2:])).reshape(-1, *o1.shape[-2:])
    o2 = np.ascontiguousarray(np.broadcast_to(o2, lead + o2.shape[-2:])).reshape(-1, *o2.shape[-2:])
    w = np.ascontiguousarray(np.broadcast_to(w, lead + (2,))).reshape(-1, 2)
    enter, leave = contact_interval_batch(o1, o2, w)
    return enter.reshape(lead), leave.reshape(lead)


@njit(cache=True, inline="always")
def _projection(outlines, k, nx, ny):
    """(min, max) of outline k's corners projected on the axis (nx, ny)."""
    lo = np.inf
    hi = -np.inf
    for v in range(outlines.shape[1]):
        p = nx * outlines[k, v, 0] + ny * outlines[k, v, 1]
        lo = min(lo, p)
        hi = max(hi, p)
    return lo, hi


@njit(cache=True)
def contact_interval_batch(o1, o2, w):
    """:func:`contact_interval` on flat batches, compiled (callable from other ``@njit`` code):
    outlines ``o1`` (B, nA, 2), ``o2`` (B, nB, 2) [m] and the velocity ``w`` (B, 2) [m/s] of
    outline 2 relative to outline 1; returns ``(t_enter, t_exit)`` (B,) [s].

    Swept SAT: on each edge normal n of either outline, the projections overlap while
    lo <= t (w . n) <= hi; intersect those time intervals over all normals."""
    b = o1.shape[0]
    enter = np.full(b, -np.inf)
    leave = np.full(b, np.inf)
    for k in range(b):
        for which in range(2):
            src = o1 if which == 0 else o2
            nv = src.shape[1]
            for e in range(nv):
                e2 = e + 1 if e + 1 < nv else 0
                nx = -(src[k, e2, 1] - src[k, e, 1])
                ny = src[k, e2, 0] - src[k, e, 0]
                norm = math.hypot(nx, ny)
                if norm == 0.0:
                    continue
                nx /= norm
                ny /= norm
                a_min, a_max = _projection(o1, k, nx, ny)
                b_min, b_max = _projection(o2, k, nx, ny)
                lo = a_min - b_max
                hi = a_max - b_min
                wn = nx * w[k, 0] + ny * w[k, 1]
                if wn == 0.0:
                    if lo > 0.0 or hi < 0.0:
                        enter[k] = np.inf  # separated on this axis forever
                        leave[k] = -np.inf
                    continue
                ta = lo / wn
                tb = hi / wn
                enter[k] = max(enter[k], min(ta, tb))
                leave[k] = min(leave[k], max(ta, tb))
    return enter, leave


def time_to_collision(
    outline1: np.ndarray, velocity1: np.ndarray, outline2: np.ndarray, velocity2: np.ndarray
) -> np.ndarray:
    """TTC [s] of two outlines moving with constant velocity and heading, shape (...,).

    0 when they already overlap, ``inf`` when they never touch in the future.
    """
    enter, leave = contact_interval(outline1, velocity1, outline2, velocity2)
    hit = (enter <= leave) & (leave >= 0.0)
    return np.where(hit, np.maximum(enter, 0.0), np.inf)


def first_trigger(ttc: np.ndarray, detected: np.ndarray, threshold: float) -> int:
    """Index of the first frame with a detected object at TTC < threshold, or -1.

    ``ttc`` and ``detected`` are (N,) or (N, objects); only detected objects count.
    """
    ttc = np.asarray(ttc, dtype=float)
    detected = np.asarray(detected, dtype=bool)
    fire = np.asarray(detected & (ttc < threshold))
    idx = np.flatnonzero(fire.any(axis=1) if fire.ndim == 2 else fire)
    return int(idx[0]) if idx.size else -1


def brake_deceleration(t, t_trigger: float, params: CMSParams, full: float) -> np.ndarray:
    """CMS brake deceleration [m/s^2] (>= 0) at times ``t`` [s] after a trigger at ``t_trigger``:
    the one brake model (:func:`crashviz.sim.brake.ramp`) started ``latency`` after the trigger.
    ``full`` is :meth:`CMSParams.full_deceleration`."""
    return ramp(t, t_trigger + params.latency, params.lag, full)
