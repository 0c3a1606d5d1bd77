"""TEMPORARY: clothoid-only polyline fitting (replaced by the paths module being written)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Tolerances of the path and speed reconstruction (exact data fits to about 1e-12).
_REST_CHORD = 1e-9  # m: a shorter interval is standstill
_TINY_CHORD = 1e-3  # m: a shorter interval is not fitted (merged into its neighbour)
_K_TOL = 1e-6  # 1/m: curvature continuity when merging intervals into one segment
_RATE_TOL = 1e-6  # 1/m^2: equal curvature rate when merging
_A_TOL = 1e-6  # m/s^2: equal acceleration when merging intervals into one phase
_A_ZERO = 1e-9  # m/s^2: a smaller merged acceleration is a constant-speed phase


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
class PolylineMotion:
    path: dict[str, Any]
    speed: dict[str, Any] | None
    kind: str
    notes: list[str] = field(default_factory=list)


def polyline_motion(x, y, h, t, *, mode="auto", tolerance=0.02, written_by_crashviz=False):
    if h is None:
        h = _tangents(x, y)
    length, k0, k1 = _fit_intervals(x, y, h)
    segments = _segments(length, k0, k1, np.diff(h))
    if not segments:
        raise ValueError("the trajectory does not move")
    path = {"start": [float(x[0]), float(y[0])], "heading": float(h[0]), "segments": segments}
    speed = None
    if t is not None:
        s = np.cumsum(length)
        if len(t) > 2 and t[2] > t[1]:
            est = (s[0] * t[2] ** 2 - s[1] * t[1] ** 2) / (t[1] * t[2] * (t[2] - t[1]))
        else:
            est = float(s[0] / t[1])
        initial, phases = _phases(t, length, float(est))
        speed = {"initial": float(initial), "phases": phases}
    return PolylineMotion(path, speed, "clothoid")
