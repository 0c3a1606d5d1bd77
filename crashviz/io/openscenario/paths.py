"""Trajectory polylines (OpenSCENARIO ``Polyline`` vertices, or dense samples) to crashviz motion.

:func:`polyline_motion` turns vertex positions, optional vertex headings and optional vertex
times into the case-schema dicts of a pre-crash path (``line`` / ``arc`` / ``clothoid`` /
``corner`` segments, :mod:`crashviz.sim.motion`) and speed profile (constant-acceleration phases).
Pure numpy / scipy (scipy imported by the sampled fit only): the importer
(``crashviz.io.openscenario``) reads the file and wraps the ``ValueError`` this module raises for
degenerate input with the element and its line.

Three ways to read the vertices (``mode``):

``"legs"``
    What the ASAM OpenSCENARIO standard means by a polyline: straight legs between consecutive
    distinct vertices and a ``corner`` segment (the heading turns on the spot) at each vertex
    where the direction changes. The file's vertex headings are then not the path tangent; a
    note says how far they differ. With times the vehicle passes every vertex at its time (to
    rounding). crashviz's speed cannot jump, unlike the standard's linear-in-time interpolation,
    so each leg gets two constant-acceleration halves between *vertex speeds* that cover the
    leg exactly: at an inner vertex the mean of the two adjacent legs' mean speeds, capped at
    twice the smaller of them (so the speed in the middle of a leg never goes below 0); at the
    ends the first / last leg's mean speed; 0 at a stop. A *stop* is a repeated vertex (the same
    position at two or more times): the vehicle arrives at speed 0 at the first of those times
    and stands still until the last. Legs driven at one constant speed give exactly that speed.
    The distance along the path differs from linear-in-time interpolation by at most a quarter
    of a leg (reached only by a leg entered at twice its mean speed that ends in a stop; 0 for
    legs at one speed); the note gives the largest difference for the file.

``"sampled"``
    Dense samples of a smooth motion (a simulation's or a data logger's output, e.g. 100 Hz
    with positions rounded to 1 cm). The path is a least-squares fit of a *curvature spline*:
    curvature continuous and piecewise linear in arc length (so exactly a chain of clothoid
    segments, G2 continuous), with knots adapted to the data (spans of 4 m halved where a
    sample is farther than half the tolerance from the fit, down to 0.5 m). Position noise
    averages out instead of turning into curvature. With times, the distance along the path
    over time is a least-squares quadratic spline constrained to never decrease (knots every
    0.5 s, halved down to 0.125 s where the distance is off by more than half the tolerance):
    its second derivative is piecewise constant, i.e. exactly crashviz's constant-acceleration
    phases, and its speed is continuous and >= 0. A continuous speed cannot follow a jump of
    acceleration (the onset of braking, a standstill): it misses by about jump x span / 8,
    0.09 m/s for 6 m/s^2 over 0.125 s. The path is cut to the fitted distances at the first
    and last sample time (the data's end is kept: a crash re-simulation collides where its data
    ends) and goes on 1 mm along its last clothoid, so that the curvature at the last sample is
    the curve's. On a 100 Hz trajectory rounded to 1 cm (tests/test_openscenario_paths.py:
    straight, clothoid, arc, braking at 6 m/s^2) the fit is within 0.2-0.75 cm of the truth at
    every sample time, its speed within 0.04 m/s (0.13 m/s at a standstill) and its curvature
    within 0.003 1/m of the truth's.

``"clothoid"``
    G1 clothoids through each pair of consecutive vertex poses (Hermite interpolation, Newton
    on the chord angle), merged into line / arc / clothoid segments, and one constant-
    acceleration piece per interval (two halves reaching the local parabolas' vertex speeds
    where that is not exact, or where a repeated vertex is reached at speed). Exact for
    crashviz's own exports, whose vertices sit at every segment end and phase change. A vertex
    repeated at one time with two headings is a corner.

``"auto"`` (the default) picks ``"clothoid"`` only when the caller says the file was written by
crashviz (``written_by_crashviz=True``). Otherwise it takes ``"sampled"`` when the samples are
dense (at least :data:`DENSE_MIN_VERTICES` vertices, consecutive ones at most
:data:`DENSE_SPACING` apart) *and* the fit stays within ``tolerance`` of every sample (at the
sample times, when timed) with ``|curvature| <= 2 1/m`` everywhere; else ``"legs"``, with a note
why the samples were not smoothed.

Degenerate input (fewer than two vertices, a NaN, decreasing times, two distinct positions at one
time, times that do not start at 0, a polyline that never moves, or legs that turn straight
back) raises ``ValueError`` with a one-line message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = [
    "DENSE_MIN_VERTICES",
    "DENSE_SPACING",
    "MAX_CURVATURE",
    "SAMPLED_TOLERANCE",
    "PolylineMotion",
    "polyline_motion",
]

Mode = Literal["auto", "legs", "sampled", "clothoid"]

SAMPLED_TOLERANCE = 0.02
"""m: the largest distance a ``"sampled"`` fit may keep from any sample (at the sample's time,
when timed) for ``"auto"`` to take it. 1 cm rounding alone moves a sample up to 0.71 cm."""

MAX_CURVATURE = 2.0
"""1/m: crashviz's curvature limit (radius >= 0.5 m, crashviz.case.schema)."""

DENSE_MIN_VERTICES = 10
DENSE_SPACING = 2.0
"""m: samples are dense when there are at least DENSE_MIN_VERTICES of them and consecutive ones
are at most this far apart."""

_SAME = 1e-9  # m: positions closer than this are one vertex (a stop, or a duplicate)
_STRAIGHT = 1e-12  # rad: a smaller turn at a vertex is no corner (the legs merge)
_HEADING_NOTE = math.radians(0.5)  # the file's headings differ from the legs by more: noted

# sampled fit
_SPAN_START = 4.0  # m: initial knot spacing of the curvature spline
_SPAN_MIN = 0.5  # m: spans are not halved below this
_THIN = 0.5  # m: spacing of the samples whose chords give the first guess of the heading
_TIME_SPAN_START = 0.5  # s: initial knot spacing of the distance-over-time spline
_TIME_SPAN_MIN = 0.125  # s
_K_SNAP = 1e-7  # 1/m: a smaller fitted curvature at a knot is 0 (exact straight data -> line)
_ROUNDS = 7  # refinement rounds (each halves the spans that miss)
_END_MARGIN = 1e-3  # m: the path goes on this far along its last clothoid past the last sample

# merging (clothoid mode and phases)
_REST_CHORD = 1e-9  # m: a shorter interval is standstill
_TINY_CHORD = 1e-3  # m: a shorter interval is not fitted (merged into its neighbour)
_K_TOL = 1e-6  # 1/m: curvature continuity when merging intervals into one segment
_RATE_TOL = 1e-6  # 1/m^2: equal curvature rate when merging
_A_TOL = 1e-6  # m/s^2: equal acceleration when merging pieces into one phase
_A_ZERO = 1e-9  # m/s^2: a smaller merged acceleration is a constant-speed phase

_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)  # the curvature spline's spans
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
_HX, _HW = np.polynomial.legendre.leggauss(32)  # the G1 Hermite clothoids
_HX = 0.5 * (_HX + 1.0)
_HW = 0.5 * _HW


@dataclass
class PolylineMotion:
    """A trajectory as case-schema dicts.

    ``path``: ``{"start": [x, y], "heading": h, "segments": [...]}``; ``speed``:
    ``{"initial": v0, "phases": [{"kind", "duration", "acceleration"}, ...]}`` or None for
    untimed vertices; ``kind``: how the vertices were read (``"legs"``, ``"sampled"`` or
    ``"clothoid"``); ``notes``: one-line facts for the case's provenance."""

    path: dict[str, Any]
    speed: dict[str, Any] | None
    kind: Literal["legs", "sampled", "clothoid"]
    notes: list[str] = field(default_factory=list)


def polyline_motion(
    x,
    y,
    h,
    t,
    *,
    mode: Mode = "auto",
    tolerance: float = SAMPLED_TOLERANCE,
    written_by_crashviz: bool = False,
) -> PolylineMotion:
    """The path (and, with times, the speed) of a trajectory polyline; see the module docstring.

    ``x``, ``y``: vertex positions [m]; ``h``: the vertex headings the file gives [rad] or None;
    ``t``: vertex times [s] on the simulation time axis (starting at 0) or None; ``mode``:
    ``"auto"``, ``"legs"``, ``"sampled"`` or ``"clothoid"``; ``tolerance`` [m]: what a sampled
    fit may deviate from the samples; ``written_by_crashviz``: the file is a crashviz export
    (``"auto"`` then reads it as ``"clothoid"``). Raises ``ValueError`` for degenerate input."""
    if mode not in ("auto", "legs", "sampled", "clothoid"):
        raise ValueError(f"unknown polyline mode {mode!r} (auto, legs, sampled or clothoid)")
    try:
        tol = float(tolerance)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"the tolerance must be a positive number of metres, got {tolerance!r}")
    xa, ya, ha, ta = _checked(x, y, h, t)
    if mode == "legs":
        return _legs(xa, ya, ha, ta)
    if mode == "clothoid" or (mode == "auto" and written_by_crashviz):
        return _clothoid(xa, ya, ha, ta)
    if mode == "sampled":
        return _sampled(xa, ya, ha, ta, tol).motion
    if not _dense(xa, ya):
        return _legs(xa, ya, ha, ta)
    try:
        fit = _sampled(xa, ya, ha, ta, tol)
    except ValueError as e:
        why = str(e)
    else:
        if fit.fits:
            return fit.motion
        why = fit.why
    try:
        legs = _legs(xa, ya, ha, ta)
    except ValueError as e:
        raise ValueError(f"{e} (and as sampled data: {why})") from None
    legs.notes.append(f"not smoothed as sampled data: {why}")
    return legs


# --------------------------------------------------------------------------------------------
# Input
# --------------------------------------------------------------------------------------------


def _array(v, name: str, n: int | None) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"vertex {name} values are not numbers") from None
    if a.ndim != 1:
        raise ValueError(f"vertex {name} values must be one list, got an array of shape {a.shape}")
    if n is not None and len(a) != n:
        raise ValueError(f"{len(a)} vertex {name} values for {n} vertices")
    bad = np.flatnonzero(~np.isfinite(a))
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"vertex {i + 1} of {len(a)}: {name} is not a finite number ({a[i]})")
    return a


def _checked(x, y, h, t):
    xa = _array(x, "x", None)
    n = len(xa)
    if n < 2:
        raise ValueError(f"a polyline needs at least two vertices, got {n}")
    ya = _array(y, "y", n)
    ha = None if h is None else np.unwrap(_array(h, "heading", n))
    ta = None if t is None else _array(t, "time", n)
    gap = np.hypot(np.diff(xa), np.diff(ya))
    if not np.any(gap > _SAME):
        raise ValueError(
            f"the trajectory does not move: all {n} vertices at ({xa[0]:g}, {ya[0]:g})"
        )
    if ta is not None:
        if abs(ta[0]) > 1e-9:
            raise ValueError(
                f"the vertex times start at {ta[0]:g} s; crashviz's motion starts at t = 0"
            )
        dt = np.diff(ta)
        back = np.flatnonzero(dt < 0.0)
        if len(back):
            i = int(back[0])
            raise ValueError(
                f"vertex times must not decrease: vertex {i + 2} at {ta[i + 1]:g} s comes after "
                f"vertex {i + 1} at {ta[i]:g} s"
            )
        jump = np.flatnonzero((dt == 0.0) & (gap > _SAME))
        if len(jump):
            i = int(jump[0])
            raise ValueError(
                f"vertices {i + 1} and {i + 2} are {gap[i]:.6g} m apart at the same time "
                f"{ta[i]:g} s (an infinite speed)"
            )
        ta = ta - ta[0]
    return xa, ya, ha, ta


def _dense(x: np.ndarray, y: np.ndarray) -> bool:
    step = np.hypot(np.diff(x), np.diff(y))
    return len(x) >= DENSE_MIN_VERTICES and float(step.max()) <= DENSE_SPACING


def _wrap(a):
    """Angle(s) into (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def _groups(x: np.ndarray, y: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [first, last] of runs of consecutive vertices at one position."""
    moved = np.hypot(np.diff(x), np.diff(y)) > _SAME
    starts = [0, *(np.flatnonzero(moved) + 1).tolist()]
    ends = [s - 1 for s in starts[1:]] + [len(x) - 1]
    return list(zip(starts, ends, strict=True))


def _count(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _range_text(v: np.ndarray, unit: str) -> str:
    lo, hi = float(np.min(v)), float(np.max(v))
    return f"{lo:.2g} {unit}" if f"{lo:.2g}" == f"{hi:.2g}" else f"{lo:.2g}-{hi:.2g} {unit}"


def _deg_list(angles: list[float], limit: int = 8) -> str:
    text = ", ".join(f"{math.degrees(a):+.3g}" for a in angles[:limit])
    return text + (f", ... ({len(angles) - limit} more)" if len(angles) > limit else "")


# --------------------------------------------------------------------------------------------
# Speed phases from constant-acceleration pieces
# --------------------------------------------------------------------------------------------


def _phases(v0: float, pieces: list[tuple[float, float, float]]) -> dict[str, Any]:
    """The speed dict of pieces ``(duration, acceleration, distance)``: equal consecutive
    accelerations merged, each run's acceleration recomputed from its own distance and the speed
    the profile has at its start (so the distances add up exactly), standstill kept at 0."""
    runs: list[list[float]] = []  # [duration, acceleration of the first piece, distance]
    for dt, a, dist in pieces:
        if dt <= 0.0:
            continue
        if runs and abs(a - runs[-1][1]) < _A_TOL:
            runs[-1][0] += dt
            runs[-1][2] += dist
        else:
            runs.append([dt, a, dist])
    phases = []
    v = max(float(v0), 0.0)
    for dt, _, dist in runs:
        a = 2.0 * (dist - v * dt) / (dt * dt)
        if abs(a) < _A_ZERO or (v == 0.0 and dist <= 0.0):
            a = 0.0
        if v + a * dt < 0.0:  # rounding at a standstill
            a = -v / dt
        kind = "constant" if a == 0.0 else ("accelerate" if a > 0.0 else "brake")
        phases.append({"kind": kind, "duration": float(dt), "acceleration": float(a)})
        v = max(v + a * dt, 0.0)
    return {"initial": max(float(v0), 0.0), "phases": phases}


def _halves(dt: float, ds: float, va: float, vb: float) -> list[tuple[float, float, float]]:
    """Two constant-acceleration halves over ``dt`` from speed ``va`` to ``vb`` covering ``ds``
    exactly (the middle speed is ``2 ds / dt - (va + vb) / 2``, >= 0 when va, vb <= 2 ds / dt);
    a standstill when ``ds`` is 0."""
    if ds <= 0.0:
        return [(dt, 0.0, 0.0)]
    tau = 0.5 * dt
    vm = max(ds / tau - 0.5 * (va + vb), 0.0)
    d1 = 0.5 * tau * (va + vm)
    return [(tau, (vm - va) / tau, d1), (tau, (vb - vm) / tau, ds - d1)]


def _capped(v: np.ndarray, dt: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """Vertex speeds made >= 0, 0 next to a standstill interval, and at most twice the mean speed
    of each adjacent moving interval (so no half of :func:`_halves` runs backwards)."""
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    still = ds <= 0.0
    cap = np.where(still, 0.0, 2.0 * ds / np.where(dt > 0.0, dt, 1.0))
    v[:-1] = np.minimum(v[:-1], cap)
    v[1:] = np.minimum(v[1:], cap)
    return v


# --------------------------------------------------------------------------------------------
# Legs: straight legs and corners
# --------------------------------------------------------------------------------------------


def _legs(x, y, h, t) -> PolylineMotion:
    groups = _groups(x, y)
    px = np.array([x[a] for a, _ in groups])
    py = np.array([y[a] for a, _ in groups])
    lx, ly = np.diff(px), np.diff(py)
    length = np.hypot(lx, ly)
    direction = np.arctan2(ly, lx)
    turn = _wrap(np.diff(direction))
    back = np.flatnonzero(np.abs(turn) >= np.pi - 1e-12)
    if len(back):
        k = int(back[0]) + 1
        raise ValueError(
            f"the polyline turns straight back at vertex {groups[k][0] + 1} (a 180 deg corner); "
            "crashviz's vehicles do not reverse"
        )
    segments: list[dict[str, Any]] = [{"kind": "line", "length": float(length[0])}]
    corners: list[float] = []
    for k in range(1, len(length)):
        a = float(turn[k - 1])
        if abs(a) > _STRAIGHT:
            segments.append({"kind": "corner", "angle": a})
            segments.append({"kind": "line", "length": float(length[k])})
            corners.append(a)
        else:
            segments[-1]["length"] += float(length[k])
    n = len(x)
    total = float(length.sum())
    what = _count(len(corners), "corner")
    if corners:
        what += f" ({_deg_list(corners)} deg, left +)"
    notes = [f"polyline of {n} vertices: straight legs ({total:.6g} m), {what}"]
    if h is not None:
        notes.extend(_legs_heading_note(h, groups, direction))
    path = {
        "start": [float(px[0]), float(py[0])],
        "heading": float(direction[0]),
        "segments": segments,
    }
    speed = None
    if t is not None:
        speed, note = _legs_speed(t, groups, length)
        notes.append(note)
    return PolylineMotion(path, speed, "legs", notes)


def _legs_heading_note(h: np.ndarray, groups, direction: np.ndarray) -> list[str]:
    worst, where = 0.0, 0
    for k, (a, b) in enumerate(groups):
        legs = [direction[j] for j in (k - 1, k) if 0 <= j < len(direction)]
        for i in range(a, b + 1):
            dev = min(abs(float(_wrap(h[i] - d))) for d in legs)
            if dev > worst:
                worst, where = dev, i
    if worst <= _HEADING_NOTE:
        return []
    return [
        f"the file's vertex headings differ from the legs' directions by up to "
        f"{math.degrees(worst):.3g} deg (vertex {where + 1}); the path follows the legs"
    ]


def _legs_speed(t: np.ndarray, groups, length: np.ndarray) -> tuple[dict[str, Any], str]:
    """Speed phases through the vertices at their times (module docstring: vertex speeds from
    the adjacent legs' mean speeds, two halves per leg, standstill at a repeated vertex)."""
    t_in = np.array([t[a] for a, _ in groups])
    t_out = np.array([t[b] for _, b in groups])
    dt = t_in[1:] - t_out[:-1]  # > 0: equal times at distinct positions were refused
    mean = length / dt
    stop = t_out > t_in
    m = len(groups)
    v = np.empty(m)
    v[0] = mean[0]
    v[-1] = mean[-1]
    if m > 2:
        v[1:-1] = np.minimum(0.5 * (mean[:-1] + mean[1:]), 2.0 * np.minimum(mean[:-1], mean[1:]))
    v[stop] = 0.0
    pieces: list[tuple[float, float, float]] = []
    worst, where = 0.0, 0
    for k in range(m):
        if stop[k]:
            pieces.append((float(t_out[k] - t_in[k]), 0.0, 0.0))
        if k < m - 1:
            halves = _halves(float(dt[k]), float(length[k]), float(v[k]), float(v[k + 1]))
            pieces.extend(halves)
            dev = _deviation_from_linear(halves, float(v[k]), float(mean[k]))
            if dev > worst:
                worst, where = dev, k
    speed = _phases(float(v[0]), pieces)
    stops = int(stop.sum())
    note = (
        "timed polyline: passes every vertex at its time; speeds continuous (vertex speeds from "
        "the adjacent legs' mean speeds, two constant-acceleration halves per leg)"
        + (f", {_count(stops, 'stop')} at repeated vertices" if stops else "")
        + (
            f"; at most {worst * 100:.1f} cm from linear-in-time interpolation (between vertices "
            f"{groups[where][1] + 1} and {groups[where + 1][0] + 1})"
            if worst >= 5e-4
            else "; the same as linear-in-time interpolation (to 0.5 mm)"
        )
    )
    return speed, note


def _deviation_from_linear(halves, v0: float, mean: float) -> float:
    """Largest |distance - mean speed x time| over a leg driven by ``halves``."""
    worst, d, tt, v = 0.0, 0.0, 0.0, v0
    u = np.linspace(0.0, 1.0, 33)
    for dur, a, dist in halves:
        tau = u * dur
        worst = max(worst, float(np.max(np.abs(d + v * tau + 0.5 * a * tau * tau
                                                - mean * (tt + tau)))))  # fmt: skip
        d, tt, v = d + dist, tt + dur, v + a * dur
    return worst


# --------------------------------------------------------------------------------------------
# Clothoid: G1 Hermite clothoid through each pair of vertex poses (crashviz's own exports)
# --------------------------------------------------------------------------------------------


def _clothoid_integrals(a: np.ndarray, dh: np.ndarray):
    """I = int_0^1 (cos th, sin th) du with th(u) = a u + (dh - a) u^2, and dI/da."""
    u = _HX[None, :]
    th = a[:, None] * u + (dh - a)[:, None] * u * u
    c, s = np.cos(th), np.sin(th)
    du = u - u * u
    return c @ _HW, s @ _HW, (-s * du) @ _HW, (c * du) @ _HW


def _fit_intervals(x, y, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per interval between vertices: length, start and end curvature of the clothoid that
    leaves (x_i, y_i) at heading h_i and arrives at (x_i+1, y_i+1) at heading h_i+1 (length 0
    and NaN curvatures where the vertices coincide, NaN curvatures for a chord under 1 mm)."""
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


def _clothoid_segments(length, k0, k1, dh) -> tuple[list[dict[str, Any]], float]:
    """Intervals merged into line / arc / clothoid segments (continuous curvature and equal
    rate; an unfitted tiny interval joins the segment it sits in); a zero-length interval whose
    heading changes is a corner. Returns the segments and the heading turned before the first
    segment (a corner at the start, which the path's start heading takes instead)."""
    runs: list[list[Any]] = []  # [length, k_start, k_end, rate, dh] or ["corner", angle]
    for L, a, b, d in zip(
        *(np.asarray(v, dtype=float).tolist() for v in (length, k0, k1, dh)), strict=True
    ):
        if L <= 0.0:
            if abs(d) > _STRAIGHT:  # the heading turns on the spot (a corner at a stop)
                if runs and runs[-1][0] == "corner":
                    runs[-1][1] += d
                else:
                    runs.append(["corner", d])
            continue
        last = runs[-1] if runs and runs[-1][0] != "corner" else None
        if math.isnan(a):
            if last is not None:
                last[0] += L
                last[4] += d
            else:
                runs.append([L, d / L, d / L, 0.0, d])
            continue
        rate = (b - a) / L
        if last is not None and abs(a - last[2]) < _K_TOL and abs(rate - last[3]) < _RATE_TOL:
            last[0] += L
            last[2] = b
            last[4] += d
        else:
            runs.append([L, a, b, rate, d])
    lead = 0.0
    while runs and runs[0][0] == "corner":
        lead += runs.pop(0)[1]
    while runs and runs[-1][0] == "corner":
        runs.pop()  # turns nothing but the straight extension beyond the end
    out: list[dict[str, Any]] = []
    for run in runs:
        if run[0] == "corner":
            out.append({"kind": "corner", "angle": float(_wrap(run[1]))})
            continue
        L, ks, ke, _, d = run
        if abs(d) < 1e-9 and max(abs(ks), abs(ke)) < _K_TOL:
            out.append({"kind": "line", "length": L})
        elif abs(ke - ks) < _K_TOL:
            out.append({"kind": "arc", "length": L, "radius": L / d})
        else:  # keep the rate, match the heading change exactly
            mean, half = d / L, 0.5 * (ke - ks)
            out.append({"kind": "clothoid", "length": L, "curvature_start": mean - half,
                        "curvature_end": mean + half})  # fmt: skip
    return out, lead


def _tangents(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Headings of a polyline of distinct consecutive vertices without them: the tangents of the
    circle through each vertex and its neighbours (exact on lines and arcs); the end vertices
    use the end circles."""
    n = len(x)
    ax, ay = np.diff(x), np.diff(y)
    d = np.arctan2(ay, ax)
    if n == 2:
        return np.array([d[0], d[0]])
    a, b = np.hypot(ax, ay), np.hypot(x[2:] - x[:-2], y[2:] - y[:-2])
    cross = ax[:-1] * ay[1:] - ay[:-1] * ax[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.nan_to_num(2.0 * cross / (a[:-1] * a[1:] * b))  # Menger curvature
    half0 = np.arcsin(np.clip(0.5 * kappa * a[:-1], -1.0, 1.0))  # half the arc p0-p1 turns
    half1 = np.arcsin(np.clip(0.5 * kappa * a[1:], -1.0, 1.0))
    h = np.empty(n)
    h[1:-1] = d[:-1] + half0
    h[0] = d[0] - half0[0]
    h[-1] = d[-1] + half1[-1]
    return np.unwrap(h)


def _quad_slope(t: np.ndarray, s: np.ndarray, a, b, c, at) -> np.ndarray:
    """Slope at ``t[at]`` of the parabola through the samples ``a``, ``b``, ``c`` (index arrays)."""
    ta, tb, tc, tk = t[a], t[b], t[c], t[at]
    return (
        s[a] * (2 * tk - tb - tc) / ((ta - tb) * (ta - tc))
        + s[b] * (2 * tk - ta - tc) / ((tb - ta) * (tb - tc))
        + s[c] * (2 * tk - ta - tb) / ((tc - ta) * (tc - tb))
    )


def _pieces_exact(t, ds, v0: float):
    """One constant-acceleration piece per interval, each covering its distance exactly from
    the speed the previous one reached (exact when the acceleration only changes at vertices;
    a stop inside an interval holds at rest). Returns the pieces and the vertex speeds, or None
    when a standstill interval is reached at speed (one piece cannot stop on the spot)."""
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
        elif s <= 0.0:
            return None
        else:  # stops inside the interval after covering s
            t_stop = 2.0 * s / v
            pieces.append((t_stop, -v / t_stop, s))
            pieces.append((dt - t_stop, 0.0, 0.0))
            v = 0.0
        speeds.append(v)
    return pieces, np.array(speeds)


def _pieces_smooth(t, ds, v0: float) -> list[tuple[float, float, float]]:
    """Two constant-acceleration halves per interval, reaching the vertex speeds of the local
    parabolas through the samples (capped: :func:`_capped`) and covering each interval's
    distance exactly (for timing whose acceleration changes between vertices)."""
    s = np.concatenate([[0.0], np.cumsum(ds)])
    n = len(t)
    v = np.empty(n)
    v[0] = v0
    if n >= 3:
        k = np.arange(1, n - 1)
        v[1:-1] = _quad_slope(t, s, k - 1, k, k + 1, k)
        v[-1] = _quad_slope(t, s, np.array([n - 3]), np.array([n - 2]), np.array([n - 1]),
                            np.array([n - 1]))[0]  # fmt: skip
    else:
        v[-1] = ds[0] / (t[1] - t[0])
    dt = np.diff(t)
    v = _capped(v, dt, ds)
    pieces = []
    for i in range(n - 1):
        pieces.extend(_halves(float(dt[i]), float(ds[i]), float(v[i]), float(v[i + 1])))
    return pieces


def _clothoid_speed(t: np.ndarray, ds: np.ndarray) -> dict[str, Any]:
    """Speed phases through the timed vertices, equal consecutive accelerations merged.

    The speed at t = 0 comes from the first two intervals at one acceleration (exact for
    piecewise-constant acceleration). If the exact per-interval pieces agree at every inner
    vertex with the parabola through that vertex and its two neighbours on one side, the
    acceleration changes only at vertices and they are exact; otherwise (timing that accelerates
    smoothly, or a stop reached at speed) two halves per interval."""
    keep = np.concatenate([[True], np.diff(t) > 0.0])  # a corner's two vertices share a time
    cut = np.flatnonzero(keep)
    ds = np.add.reduceat(np.asarray(ds, dtype=float), cut[:-1])  # intervals between kept ones
    t = t[keep]
    s = np.cumsum(ds)
    if ds[0] <= 0.0:
        v0 = 0.0
    elif len(t) > 2 and ds[1] > 0.0:
        v0 = (s[0] * t[2] ** 2 - s[1] * t[1] ** 2) / (t[1] * t[2] * (t[2] - t[1]))
        v0 = min(max(v0, 0.0), 2.0 * ds[0] / t[1])
    else:
        v0 = float(ds[0] / t[1])
    got = _pieces_exact(t, ds, v0)
    n = len(t)
    if got is not None and n >= 4 and all(p[0] > 0 for p in got[0]):
        pieces, speeds = got
        sc = np.concatenate([[0.0], s])
        k = np.arange(2, n - 2)
        left = _quad_slope(t, sc, k - 2, k - 1, k, k)
        right = _quad_slope(t, sc, k, k + 1, k + 2, k)
        tol = 1e-6 * np.maximum(1.0, np.abs(speeds[k]))
        exact = (np.abs(left - speeds[k]) < tol) | (np.abs(right - speeds[k]) < tol)
        if not np.all(exact):
            got = None
    pieces = got[0] if got is not None else _pieces_smooth(t, ds, v0)
    return _phases(v0, pieces)


def _clothoid(x, y, h, t) -> PolylineMotion:
    if t is None:  # untimed: repeated points carry nothing
        moving = np.concatenate([[True], np.hypot(np.diff(x), np.diff(y)) > _SAME])
        x, y = x[moving], y[moving]
        h = None if h is None else h[moving]
    if h is None:
        groups = _groups(x, y)
        first = np.array([a for a, _ in groups])
        th = _tangents(x[first], y[first])
        h = np.concatenate([np.full(b - a + 1, th[k]) for k, (a, b) in enumerate(groups)])
    length, k0, k1 = _fit_intervals(x, y, h)
    segments, lead = _clothoid_segments(length, k0, k1, np.diff(h))
    path = {"start": [float(x[0]), float(y[0])], "heading": float(h[0] + lead),
            "segments": segments}  # fmt: skip
    kinds = [s["kind"] for s in segments]
    counts = ", ".join(_count(kinds.count(k), k) for k in ("line", "arc", "clothoid", "corner")
                       if k in kinds)  # fmt: skip
    notes = [
        f"polyline of {len(x)} vertices read as crashviz's own export: a G1 clothoid through "
        f"each pair of vertex poses ({_count(len(segments), 'segment')}: {counts})"
    ]
    speed = None if t is None else _clothoid_speed(t, length)
    return PolylineMotion(path, speed, "clothoid", notes)


# --------------------------------------------------------------------------------------------
# Sampled: a least-squares curvature spline and a monotone distance-over-time spline
# --------------------------------------------------------------------------------------------


def _spline_eval(p: np.ndarray, knots: np.ndarray, s: np.ndarray, jac: bool = False):
    """Pose (x, y, heading) at arc lengths ``s`` of the curvature spline with parameters
    ``p = [x0, y0, h0, k_0 .. k_M]`` (curvature k_j at ``knots[j]``, linear between; beyond the
    ends the end spans' clothoids go on). Positions by Gauss-Legendre quadrature.

    ``jac=True`` adds the Jacobians of x and y with respect to ``p`` (rows per point): with
    ``theta(s) = h0 + sum_j k_j Phi_j(s)``, ``Phi_j`` the integral of the hat function of knot
    j, ``d(x, y)/dk_j = int_0^s (-sin theta, cos theta) Phi_j ds``, which is exact per span
    (Phi_j is the hat's full area behind it, a quadratic inside it, 0 before it)."""
    k = p[3:]
    dk = np.diff(knots)
    rate = np.diff(k) / dk
    th = p[2] + np.concatenate([[0.0], np.cumsum(dk * 0.5 * (k[:-1] + k[1:]))])
    su = dk[:, None] * _GL_X[None, :]
    sang = th[:-1, None] + k[:-1, None] * su + 0.5 * rate[:, None] * su * su
    sw = dk[:, None] * _GL_W[None, :]
    kx = np.concatenate([[0.0], np.cumsum((np.cos(sang) * sw).sum(axis=1))])
    ky = np.concatenate([[0.0], np.cumsum((np.sin(sang) * sw).sum(axis=1))])
    j = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(dk) - 1)
    u = s - knots[j]
    tau = u[:, None] * _GL_X[None, :]
    ang = th[j, None] + k[j, None] * tau + 0.5 * rate[j, None] * tau * tau
    w = u[:, None] * _GL_W[None, :]
    x = p[0] + kx[j] + (np.cos(ang) * w).sum(axis=1)
    y = p[1] + ky[j] + (np.sin(ang) * w).sum(axis=1)
    heading = th[j] + k[j] * u + 0.5 * rate[j] * u * u
    if not jac:
        return x, y, heading
    m = len(dk)
    area = 0.5 * (np.concatenate([[0.0], dk]) + np.concatenate([dk, [0.0]]))  # of each hat
    left = 0.5 * np.concatenate([[0.0], dk])  # the hat's rising half
    cols = np.arange(m + 1)

    def parts(a, ww, uu, span_len):
        """int N, int N (u - u^2 / 2 D), int N u^2 / 2 D over [0, u] (per row)."""
        nx, ny = -np.sin(a) * ww, np.cos(a) * ww
        fb = uu * uu / (2.0 * span_len[:, None])
        fa = uu - fb
        return [(v.sum(axis=1), (v * fa).sum(axis=1), (v * fb).sum(axis=1)) for v in (nx, ny)]

    full = parts(sang, sw, su, dk)
    part = parts(ang, w, tau, dk[j])
    out = []
    for c, (g, qa, qb) in enumerate(full):
        span = np.where(cols[None, :] < np.arange(m)[:, None], area[None, :] * g[:, None], 0.0)
        span[np.arange(m), np.arange(m)] += left[:-1] * g + qa
        span[np.arange(m), np.arange(1, m + 1)] += qb
        before = np.concatenate([np.zeros((1, m + 1)), np.cumsum(span, axis=0)])[j]
        gp, qap, qbp = part[c]
        before += np.where(cols[None, :] < j[:, None], area[None, :] * gp[:, None], 0.0)
        rows = np.arange(len(s))
        before[rows, j] += left[j] * gp + qap
        before[rows, j + 1] += qbp
        out.append(before)
    n = len(s)
    jx = np.column_stack([np.ones(n), np.zeros(n), -(y - p[1]), out[0]])
    jy = np.column_stack([np.zeros(n), np.ones(n), x - p[0], out[1]])
    return x, y, heading, jx, jy


def _curvature(p: np.ndarray, knots: np.ndarray, s) -> np.ndarray:
    """Curvature of the spline at ``s`` (linear in each span, the end spans extrapolated)."""
    k = p[3:]
    s = np.asarray(s, dtype=float)
    j = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
    return k[j] + (k[j + 1] - k[j]) * (s - knots[j]) / (knots[j + 1] - knots[j])


def _project(p, knots, s, px, py):
    """Arc lengths of the points' feet on the spline, refined from ``s`` (Newton steps along
    the tangent; the curve has unit speed)."""
    for _ in range(4):
        x, y, h = _spline_eval(p, knots, s)
        step = (px - x) * np.cos(h) + (py - y) * np.sin(h)
        s = s + step
        if float(np.max(np.abs(step))) < 1e-9:
            break
    return s


def _first_guess(px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc-length guesses of the points, knots, and spline parameters from the chord directions
    of samples thinned to about ``_THIN`` apart (heading as a least-squares quadratic spline in
    arc length, whose derivative is the curvature at the knots)."""
    from scipy.interpolate import BSpline

    n = len(px)
    kept = [0]
    for i in range(1, n):
        if math.hypot(px[i] - px[kept[-1]], py[i] - py[kept[-1]]) >= _THIN:
            kept.append(i)
    if kept[-1] != n - 1:
        if len(kept) > 1 and math.hypot(px[-1] - px[kept[-1]], py[-1] - py[kept[-1]]) < _THIN / 2:
            kept[-1] = n - 1
        else:
            kept.append(n - 1)
    kept_a = np.array(kept)
    cx, cy = np.diff(px[kept_a]), np.diff(py[kept_a])
    chord = np.hypot(cx, cy)
    uk = np.concatenate([[0.0], np.cumsum(chord)])
    s = np.interp(np.arange(n), kept_a, uk)
    total = float(uk[-1])
    knots = np.linspace(0.0, total, max(1, math.ceil(total / _SPAN_START)) + 1)
    mid = 0.5 * (uk[:-1] + uk[1:])
    direction = np.unwrap(np.arctan2(cy, cx))
    tk = np.concatenate([[knots[0]] * 2, knots, [knots[-1]] * 2])
    basis = BSpline.design_matrix(np.clip(mid, knots[0], knots[-1]), tk, 2).toarray()
    coef = np.linalg.lstsq(basis, direction, rcond=None)[0]
    heading = BSpline(tk, coef, 2)
    k = heading.derivative()(knots)
    p = np.concatenate([[0.0, 0.0, float(heading(0.0))], k])
    x, y, _ = _spline_eval(p, knots, s)
    p[0], p[1] = float(np.mean(px - x)), float(np.mean(py - y))
    return s, knots, p


def _gauss_newton(p, knots, s, px, py, steps: int = 12):
    """Least-squares spline parameters for the points at fixed arc lengths ``s`` (Gauss-Newton
    with the exact Jacobian, step halving when the sum of squares would grow)."""
    import scipy.linalg  # scipy only where a sampled fit runs (crashviz's lazy-import rule)

    def cost(q):
        x, y, _ = _spline_eval(q, knots, s)
        return float(np.sum((x - px) ** 2 + (y - py) ** 2))

    now = cost(p)
    for _ in range(steps):
        x, y, _, jx, jy = _spline_eval(p, knots, s, jac=True)
        jm = np.concatenate([jx, jy])
        scale = np.sqrt(np.sum(jm * jm, axis=0))
        scale[scale == 0.0] = 1.0
        js = jm / scale
        rhs = -np.concatenate([x - px, y - py])
        try:  # normal equations: small and fast; the iteration absorbs their rounding
            step = scipy.linalg.cho_solve(scipy.linalg.cho_factor(js.T @ js), js.T @ rhs)
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(js, rhs, rcond=None)[0]
        step /= scale
        for _half in range(20):
            trial = cost(p + step)
            if trial <= now:
                break
            step *= 0.5
        else:
            break
        p = p + step
        small = now - trial <= 1e-9 * max(now, 1e-300)
        now = trial
        if small or float(np.max(np.abs(step[3:]), initial=0.0)) < 1e-12:
            break
    return p


def _fit_path(px, py, tolerance: float):
    """The curvature spline through the points: knots, parameters, arc lengths of the points'
    feet, and the number of spans."""
    s, knots, p = _first_guess(px, py)

    for _ in range(_ROUNDS):
        for _inner in range(4):
            p = _gauss_newton(p, knots, s, px, py)
            s_new = _project(p, knots, s, px, py)
            moved = float(np.max(np.abs(s_new - s)))
            s = s_new
            if moved < 1e-6:
                break
        x, y, _ = _spline_eval(p, knots, s)
        miss = np.hypot(px - x, py - y)
        span = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
        worst = np.zeros(len(knots) - 1)
        np.maximum.at(worst, span, miss)
        split = (worst > 0.5 * tolerance) & (np.diff(knots) >= 2.0 * _SPAN_MIN)
        if not np.any(split):
            break
        mids = 0.5 * (knots[:-1] + knots[1:])[split]
        new = np.sort(np.concatenate([knots, mids]))
        p = np.concatenate([p[:3], _curvature(p, knots, new)])
        knots = new
    return knots, p, s


def _distance_fit(t: np.ndarray, s: np.ndarray, tolerance: float):
    """Least-squares quadratic spline of distance over time whose derivative (the speed) is
    >= 0: coefficients nondecreasing (exact for a quadratic B-spline, whose derivative is the
    linear spline of the coefficient differences). Knots halved where it misses by more than
    half the tolerance. Returns the spline and its knots."""
    from scipy.interpolate import BSpline
    from scipy.optimize import lsq_linear

    t_end = float(t[-1])
    knots = np.linspace(0.0, t_end, max(1, math.ceil(t_end / _TIME_SPAN_START - 1e-9)) + 1)
    spline = None
    for _ in range(_ROUNDS):
        tk = np.concatenate([[0.0] * 2, knots, [t_end] * 2])
        basis = BSpline.design_matrix(t, tk, 2).toarray()
        m = basis.shape[1]
        cum = np.tril(np.ones((m, m)))  # c = cum @ z, z[1:] >= 0: nondecreasing coefficients
        lower = np.concatenate([[-np.inf], np.zeros(m - 1)])
        z = lsq_linear(basis @ cum, s, bounds=(lower, np.inf), method="bvls").x
        spline = BSpline(tk, cum @ z, 2)
        miss = np.abs(spline(t) - s)
        span = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        worst = np.zeros(len(knots) - 1)
        np.maximum.at(worst, span, miss)
        count = np.bincount(span, minlength=len(knots) - 1)
        split = (
            (worst > 0.5 * tolerance)
            & (np.diff(knots) >= 2.0 * _TIME_SPAN_MIN - 1e-12)
            & (count >= 6)
        )
        if not np.any(split):
            break
        knots = np.sort(np.concatenate([knots, 0.5 * (knots[:-1] + knots[1:])[split]]))
    assert spline is not None
    return spline, knots


def _spline_segments(p, knots, a: float, b: float):
    """The path dict of the spline between arc lengths ``a`` and ``b`` (curvatures under
    ``_K_SNAP`` made 0), the parameters of that very curve, the largest |curvature| on it and
    the number of segments."""
    p = p.copy()
    p[3:][np.abs(p[3:]) < _K_SNAP] = 0.0
    inner = knots[(knots > a + 1e-9) & (knots < b - 1e-9)]  # no sliver of a segment at an end
    cuts = np.concatenate([[a], inner, [b]])
    kc = _curvature(p, knots, cuts)
    kc[np.abs(kc) < _K_SNAP] = 0.0
    x0, y0, h0 = _spline_eval(p, knots, np.array([a]))
    segs: list[dict[str, Any]] = []
    runs: list[list[float]] = []  # [length, k_start, k_end]
    for L, ks, ke in zip(np.diff(cuts).tolist(), kc[:-1].tolist(), kc[1:].tolist(), strict=True):
        if L <= 0.0:
            continue
        if runs:
            r = runs[-1]
            if abs((ke - ks) / L - (r[2] - r[1]) / r[0]) <= 1e-12 * max(1.0, abs(ke), abs(ks)):
                r[0] += L
                r[2] = ke
                continue
        runs.append([L, ks, ke])
    for L, ks, ke in runs:
        if ks == 0.0 and ke == 0.0:
            segs.append({"kind": "line", "length": L})
        elif ks == ke:
            segs.append({"kind": "arc", "length": L, "radius": 1.0 / ks})
        else:
            segs.append({"kind": "clothoid", "length": L, "curvature_start": ks,
                         "curvature_end": ke})  # fmt: skip
    path = {"start": [float(x0[0]), float(y0[0])], "heading": float(h0[0]), "segments": segs}
    return path, p, float(np.max(np.abs(kc))), len(segs)


@dataclass
class _SampledFit:
    motion: PolylineMotion
    fits: bool
    why: str


def _sampled(x, y, h, t, tolerance: float) -> _SampledFit:
    n = len(x)
    # the path fit sees each position once per run of repeats (a standstill is one point)
    groups = _groups(x, y)
    first = np.array([a for a, _ in groups])
    ox, oy = float(x[0]), float(y[0])  # local origin: conditioning
    px, py = x[first] - ox, y[first] - oy
    if len(first) < 3:
        raise ValueError(f"{len(first)} distinct positions are too few to smooth as samples")
    knots, p, s_pts = _fit_path(px, py, tolerance)
    s_all = np.repeat(s_pts, [b - a + 1 for a, b in groups])
    notes: list[str] = []
    speed = None
    if t is not None:
        spline, tknots = _distance_fit(t, s_all, tolerance)
        a, b = float(spline(0.0)), float(spline(t[-1]))
        s_at = spline(t)
    else:
        a, b = float(s_pts[0]), float(s_pts[-1])
        s_at = np.clip(s_all, min(a, b), max(a, b))
    if not b > a:
        raise ValueError("the samples do not move along a path (the fitted distance is 0)")
    # a little past the end, so that the curvature (the yaw rate) at the last sample is the
    # curve's rather than the straight extension's when rounding puts the vehicle beyond b
    path, p, k_max, n_seg = _spline_segments(p, knots, a, b + _END_MARGIN)
    xs, ys, hs = _spline_eval(p, knots, s_at)
    miss = np.hypot(x - ox - xs, y - oy - ys)
    worst = float(miss.max())
    path["start"] = [path["start"][0] + ox, path["start"][1] + oy]
    span_text = _range_text(np.diff(knots), "m")
    rate = ""
    if t is not None:
        dt = np.diff(t)
        dt = dt[dt > 0.0]
        if len(dt):
            rate = f" at {1.0 / float(np.median(dt)):.3g} Hz"
    notes.append(
        f"sampled path: {n} samples{rate} smoothed within {tolerance * 100:.3g} cm (max deviation "
        f"{worst * 100:.2g} cm{' at the sample times' if t is not None else ''}), "
        f"{_count(n_seg, 'segment')} "
        f"(curvature spline, knots every {span_text}), max curvature {k_max:.2g} 1/m"
    )
    if t is not None:
        pieces = []
        for t0, t1 in zip(tknots[:-1].tolist(), tknots[1:].tolist(), strict=True):
            mid = 0.5 * (t0 + t1)
            pieces.append((t1 - t0, float(spline(mid, 2)), float(spline(t1) - spline(t0))))
        speed = _phases(float(spline(0.0, 1)), pieces)
        tsp = np.diff(tknots)
        notes.append(
            f"speed: least-squares distance over time, speed continuous and >= 0, "
            f"{_count(len(speed['phases']), 'constant-acceleration phase')} (knots every "
            f"{_range_text(tsp, 's')}), ends at the last sample at {t[-1]:.6g} s"
        )
    if h is not None:
        dev = np.abs(_wrap(h - hs))
        if float(dev.max()) > _HEADING_NOTE:
            notes.append(
                f"the file's headings differ from the path tangent by up to "
                f"{math.degrees(float(dev.max())):.3g} deg (yaw, not the direction of travel; "
                "not used)"
            )
    why = []
    if worst > tolerance:
        why.append(f"the smoothed path misses a sample by {worst * 100:.3g} cm "
                   f"(> {tolerance * 100:.3g} cm)")  # fmt: skip
    if k_max > MAX_CURVATURE:
        why.append(f"its curvature reaches {k_max:.3g} 1/m (> {MAX_CURVATURE:g})")
    if why:
        notes.append("beyond the sampled fit's limits: " + "; ".join(why))
    motion = PolylineMotion(path, speed, "sampled", notes)
    return _SampledFit(motion, not why, "; ".join(why))
