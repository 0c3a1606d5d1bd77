"""Geometric ray sensor with sight occlusion (paper section "Sensor representation", Fig. 4).

Rays leave a mount point on the equipped vehicle horizontally, in equal angular steps that cover
the whole horizontal opening angle. Each ray reports only its closest intersection with the other
objects (other vehicles' outlines and static occluders such as buildings); an object counts as
detected in a frame when at least one ray hits it first and within range. Occlusion therefore
follows from closest-hit-only, exactly as the paper describes.

Defaults are the paper's example sensor, the Ibeo "ScaLa" LiDAR: 150 m range, 145 deg opening.

Everything is batch-first: a leading axis ``N`` of frames (time steps). The hot loop is one numba
kernel that culls each polygon to the rays inside its angular extent before testing edges, so a
5 s run at 10 ms with 145 rays costs about a millisecond. The ray arithmetic is three compiled
functions, :func:`polygon_bearings`, :func:`rays_in_view` and :func:`ray_hit_distance`: the
full scan (:func:`cast_rays`) and the batched detection of :mod:`crashviz.sim.batch` both call
them, so the two see the same hits, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from crashviz.core.params import SensorParams

# The sensor's parameters and their defaults are declared once, in crashviz.core.params.
_DEFAULT = SensorParams()


@dataclass(frozen=True)
class Scan:
    """Sensor output for N frames and R rays.

    ``distance`` (N, R) [m]: distance to the closest hit within range, ``inf`` for none.
    ``hit`` (N, R) int: index of the polygon hit first (into the polygon list given to
    :func:`cast_rays`), -1 for none. ``origin`` (N, 2) [m]; ``boresight`` (N,) and ``offsets``
    (R,) [rad]: ray r of frame n points at ``boresight[n] + offsets[r]`` (ground frame).
    """

    distance: np.ndarray
    hit: np.ndarray
    origin: np.ndarray
    boresight: np.ndarray
    offsets: np.ndarray
    range: float

    @property
    def angle(self) -> np.ndarray:
        """(N, R) ray angles [rad, ground frame]."""
        return self.boresight[:, None] + self.offsets[None, :]

    def frames(self, k0: int, k1: int) -> Scan:
        """Frames [k0, k1) of this scan."""
        return Scan(
            self.distance[k0:k1], self.hit[k0:k1], self.origin[k0:k1], self.boresight[k0:k1],
            self.offsets, self.range,
        )  # fmt: skip

    @staticmethod
    def concatenate(parts: list[Scan]) -> Scan:
        """Consecutive scans (same ray fan) as one."""
        if len(parts) == 1:
            return parts[0]
        return Scan(
            np.concatenate([p.distance for p in parts]),
            np.concatenate([p.hit for p in parts]),
            np.concatenate([p.origin for p in parts]),
            np.concatenate([p.boresight for p in parts]),
            parts[0].offsets,
            parts[0].range,
        )

    def detected(self, n_objects: int) -> np.ndarray:
        """(N, n_objects) bool: object p is detected in frame n when >= 1 ray hits it first."""
        out = np.zeros((self.hit.shape[0], n_objects), dtype=bool)
        for p in range(n_objects):
            out[:, p] = np.any(self.hit == p, axis=1)
        return out

    def end_points(self) -> np.ndarray:
        """(N, R, 2) ray end points [m]: the hit point, or the point at full range for a miss."""
        d = np.where(np.isfinite(self.distance), self.distance, self.range)
        # cos(b + o) = cos b cos o - sin b sin o: N + R trigonometric calls instead of N x R
        cb, sb = np.cos(self.boresight)[:, None], np.sin(self.boresight)[:, None]
        co, so = np.cos(self.offsets)[None, :], np.sin(self.offsets)[None, :]
        out = np.empty(d.shape + (2,))
        out[..., 0] = self.origin[:, None, 0] + d * (cb * co - sb * so)
        out[..., 1] = self.origin[:, None, 1] + d * (sb * co + cb * so)
        return out


def mount_point_world(
    x, y, heading, cog_to_front, mount: tuple[float, float] | None = None
) -> np.ndarray:
    """Sensor position in the ground frame [m], shape (N, 2), for CoG poses ``x, y, heading``."""
    mx, my = (float(cog_to_front), 0.0) if mount is None else (float(mount[0]), float(mount[1]))
    x, y, heading = (np.asarray(a, dtype=float) for a in (x, y, heading))
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([x + c * mx - s * my, y + s * mx + c * my], axis=-1)


def cast_rays(
    origin: np.ndarray,
    boresight: np.ndarray,
    polygons: list[np.ndarray],
    params: SensorParams = _DEFAULT,
) -> Scan:
    """Cast the ray fan of ``params`` from ``origin`` (N, 2) with boresight angles ``boresight``
    (N,) [rad, ground frame] against ``polygons``.

    Each polygon is an array of vertices [m], either (V, 2) (static, the same in every frame) or
    (N, V, 2) (moving). Polygons are closed implicitly; orientation does not matter. The returned
    ``hit`` indices refer to positions in ``polygons``.
    """
    origin = np.ascontiguousarray(origin, dtype=float).reshape(-1, 2)
    n = origin.shape[0]
    boresight = np.broadcast_to(np.asarray(boresight, dtype=float), (n,))
    offsets = params.ray_offsets()
    # Two vertex tables, moving (N, Vm, 2) and static (Vs, 2), with per-polygon start offsets:
    # static polygons (buildings) are never copied per frame.
    moving, static = [], []
    kind = np.zeros(len(polygons), dtype=np.int64)
    first = np.zeros(len(polygons), dtype=np.int64)
    count = np.zeros(len(polygons), dtype=np.int64)
    vm = vs = 0
    for i, poly in enumerate(polygons):
        p = np.asarray(poly, dtype=float)
        if p.ndim == 2 and p.shape[0] >= 2 and p.shape[1] == 2:
            kind[i], first[i], count[i] = 0, vs, p.shape[0]
            static.append(p)
            vs += p.shape[0]
        elif p.ndim == 3 and p.shape[0] == n and p.shape[1] >= 2 and p.shape[2] == 2:
            kind[i], first[i], count[i] = 1, vm, p.shape[1]
            moving.append(p)
            vm += p.shape[1]
        else:
            raise ValueError(f"polygon {i} of shape {p.shape} does not match {n} frames of (V, 2)")
    table_m = np.ascontiguousarray(
        np.concatenate(moving, axis=1) if moving else np.zeros((n, 0, 2))
    )
    table_s = np.ascontiguousarray(np.concatenate(static, axis=0) if static else np.zeros((0, 2)))
    a0 = boresight + offsets[0]
    step = (offsets[-1] - offsets[0]) / (len(offsets) - 1) if len(offsets) > 1 else 0.0
    dist, hit = _cast_kernel(
        origin, np.ascontiguousarray(a0), step, len(offsets), table_m, table_s, kind, first, count,
        float(params.range),
    )  # fmt: skip
    return Scan(
        distance=dist,
        hit=hit,
        origin=origin,
        boresight=np.ascontiguousarray(boresight),
        offsets=offsets,
        range=float(params.range),
    )


@njit(cache=True)
def polygon_bearings(vx, vy, nv, ang):
    """The per-origin geometry of a polygon for the ray culling: ``vx``, ``vy`` its ``nv``
    vertices relative to the ray origin; writes each vertex's bearing [rad] into ``ang`` and
    returns ``(near, longest)``, the nearest vertex's distance and the longest edge [m]."""
    near = np.inf
    longest = 0.0
    for k in range(nv):
        k2 = k + 1 if k + 1 < nv else 0
        near = min(near, math.hypot(vx[k], vy[k]))
        longest = max(longest, math.hypot(vx[k2] - vx[k], vy[k2] - vy[k]))
        ang[k] = math.atan2(vy[k], vx[k])
    return near, longest


@njit(cache=True)
def rays_in_view(ang, nv, near, longest, mid, step, n_rays, a0, max_range):
    """``(out_of_range, i0, i1)``: whether a polygon (:func:`polygon_bearings`' ``ang``, ``near``,
    ``longest``) is beyond ``max_range`` for every ray, else the rays ``i0..i1`` of the fan
    (first ray at ``a0``, ``n_rays`` at ``step``, middle ray at ``mid``) that can hit it.

    Out of range: every point of an edge is at least (nearest vertex - edge / 2) away. Angular
    culling: the polygon's vertex bearings relative to the fan's middle; when the polygon spans
    less than pi as seen from the origin, only the rays inside [lo, hi] (one ray of margin each
    side) can hit it, otherwise (it surrounds or straddles the rear) every ray is tested."""
    lo = np.inf
    hi = -np.inf
    for k in range(nv):
        rel = ang[k] - mid
        rel = (rel + math.pi) % (2.0 * math.pi) - math.pi
        lo = min(lo, rel)
        hi = max(hi, rel)
    if near - 0.5 * longest > max_range:
        return True, 0, -1
    i0 = 0
    i1 = n_rays - 1
    if hi - lo < math.pi and near > 1e-9 and step > 0.0:
        base = mid - a0  # angle of the middle ray above ray 0
        i0 = max(0, int(math.floor((lo + base) / step)) - 1)
        i1 = min(n_rays - 1, int(math.ceil((hi + base) / step)) + 1)
    return False, i0, i1


@njit(cache=True)
def ray_hit_distance(vx, vy, nv, dx, dy, max_range, best):
    """The closest hit distance [m] below ``best`` and within ``max_range`` of the ray from the
    origin in direction (``dx``, ``dy``) (unit) on a polygon (``nv`` vertices ``vx``, ``vy``
    relative to the origin, closed implicitly); ``best`` itself when it hits nothing closer. A
    ray parallel to an edge does not see that edge (a grazing ray)."""
    for k in range(nv):
        k2 = k + 1 if k + 1 < nv else 0
        ex = vx[k2] - vx[k]
        ey = vy[k2] - vy[k]
        denom = dx * ey - dy * ex
        if denom == 0.0:
            continue
        t = (vx[k] * ey - vy[k] * ex) / denom
        u = (vx[k] * dy - vy[k] * dx) / denom
        if t >= 0.0 and 0.0 <= u <= 1.0 and t <= max_range and t < best:
            best = t
    return best


@njit(cache=True)
def _cast_kernel(origin, a0, step, n_rays, table_m, table_s, kind, first, count, max_range):
    """Closest hit per ray. Rays of frame f have angles a0[f] + i * step, i = 0..n_rays-1.
    Polygon p has ``count[p]`` vertices from ``first[p]`` in the static (kind 0) or the moving
    (kind 1, per frame) vertex table. Each polygon is culled (:func:`rays_in_view`) before its
    edges are tested (:func:`ray_hit_distance`)."""
    n_frames = origin.shape[0]
    n_poly = kind.shape[0]
    dist = np.full((n_frames, n_rays), np.inf)
    hit = np.full((n_frames, n_rays), -1, dtype=np.int64)
    dx = np.empty(n_rays)
    dy = np.empty(n_rays)
    vx_ = np.empty(64)
    vy_ = np.empty(64)
    ang = np.empty(64)
    for f in range(n_frames):
        ox = origin[f, 0]
        oy = origin[f, 1]
        mid = a0[f] + 0.5 * step * (n_rays - 1)
        for i in range(n_rays):
            a = a0[f] + i * step
            dx[i] = math.cos(a)
            dy[i] = math.sin(a)
        for p in range(n_poly):
            nv = count[p]
            if nv > vx_.shape[0]:
                vx_ = np.empty(nv)
                vy_ = np.empty(nv)
                ang = np.empty(nv)
            for k in range(nv):
                if kind[p] == 0:
                    vx_[k] = table_s[first[p] + k, 0] - ox
                    vy_[k] = table_s[first[p] + k, 1] - oy
                else:
                    vx_[k] = table_m[f, first[p] + k, 0] - ox
                    vy_[k] = table_m[f, first[p] + k, 1] - oy
            near, longest = polygon_bearings(vx_, vy_, nv, ang)
            out, i0, i1 = rays_in_view(ang, nv, near, longest, mid, step, n_rays, a0[f], max_range)
            if out:
                continue
            for i in range(i0, i1 + 1):
                best = ray_hit_distance(vx_, vy_, nv, dx[i], dy[i], max_range, dist[f, i])
                if best < dist[f, i]:
                    dist[f, i] = best
                    hit[f, i] = p
    return dist, hit


def scan_vehicle(
    x, y, heading, cog_to_front, polygons: list[np.ndarray], params: SensorParams = _DEFAULT
) -> Scan:
    """Scan from a vehicle with CoG poses ``x, y, heading`` (N,) [m, rad]; see :func:`cast_rays`."""
    origin = mount_point_world(x, y, heading, cog_to_front, params.mount)
    return cast_rays(origin, np.asarray(heading, dtype=float), polygons, params)
