"""Batched forward simulation: many runs (systems x parameter variants) of one scenario in one call.

:func:`simulate_batch` gives, for every ``(system, params)`` run of one
:class:`crashviz.sim.simulate.Scenario`, the :class:`crashviz.sim.simulate.SimResult` that
:func:`crashviz.sim.simulate.simulate_scenario` gives for it (the tests compare them as study rows,
column by column, over every library case). It runs the same stages with the same functions, but
does each piece of work once for all the runs that share it:

* **Pre-crash frames.** The case's own motion, its outlines, overlaps, swept TTC and contact
  bracket depend only on the frame grid (``dt``, horizon): evaluated once per grid.
* **The baseline collision.** A run whose system never acts before the first contact drives the
  case's own motion: its first contact, impact, run-out (per run-out setting) and clearance are
  the baseline's, computed once.
* **The sensor.** The decision needs only whether the other vehicle is seen in a frame, not the
  whole ray scan. One numba kernel (:func:`_detect_kernel`) computes that for every sensor
  configuration of the batch (a configuration axis: rays, opening, range, yaw, mount) over the
  decision frames. It skips frames where the other vehicle is out of range or outside the
  opening angle without casting a ray, casts only the rays inside the vehicle's angular extent,
  tests an occluder only on the rays inside its extent, and stops at the first ray that sees the
  vehicle. Each ray uses the arithmetic of :func:`crashviz.sim.sensor.cast_rays`' kernel, so the
  detections are the full scan's, bit for bit (the full scan is still what a replay records).
* **The decision.** With the TTC-threshold decide stage (:class:`crashviz.sim.systems.base.TTCBelow`,
  CMS and FCW) the trigger frames of all variants come out of one kernel over (variant, frame).
* **The intervention.** Runs whose brake profile is the same (same trigger frame, start, lag,
  deceleration, limit) share the braked frames, the collision and the run-out.

What stays per run is the braked motion after a distinct trigger, its collision and run-out. A
run that asks for the replay (``params.record``) or a system whose stages this module does not
know goes through :func:`crashviz.sim.simulate.simulate_scenario` unchanged.

Coupling: this module uses the pipeline's stage functions from :mod:`crashviz.sim.simulate`
(``_Frames``, ``_Run``, ``_contact_bracket``, ``_intervene``, ``_collide``, ``_system_events``,
``_run_out``, ...) and mirrors :func:`~crashviz.sim.simulate.simulate_scenario`'s assembly of the
result; ``tests/test_batch.py`` checks the two paths agree on every column of the study row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
from numba import njit

from crashviz.core.params import SimParams
from crashviz.sim import systems
from crashviz.sim.sensor import mount_point_world
from crashviz.sim.simulate import (
    Event,
    Scenario,
    SimResult,
    _collide,
    _contact_bracket,
    _decision_end,
    _Frames,
    _intervene,
    _Run,
    _run_out,
    assemble_result,
    min_clearance,
    simulate_scenario,
    wheel_settings,
)
from crashviz.sim.systems.base import TTCBelow, ray_sensor

__all__ = ["batchable", "simulate_batch"]


def batchable(system: str, params: SimParams) -> bool:
    """Whether :func:`simulate_batch` runs ``(system, params)`` itself (otherwise it hands the run
    to :func:`crashviz.sim.simulate.simulate_scenario`): no replay, and a system that is the baseline
    or senses with the ray sensor and decides on a TTC threshold."""
    if params.record:
        return False
    spec = systems.get(system)
    if not spec.active:
        return True
    return spec.sense is ray_sensor and isinstance(spec.decide, TTCBelow)


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _geometry(vx_, vy_, nv, ang):
    """The per-origin part of :func:`crashviz.sim.sensor._cast_kernel`'s culling for one polygon
    (vertices relative to the ray origin): each vertex's bearing into ``ang``, and ``(near,
    longest)``, the nearest vertex distance and the longest edge."""
    near = np.inf
    longest = 0.0
    for k in range(nv):
        k2 = k + 1 if k + 1 < nv else 0
        near = min(near, math.hypot(vx_[k], vy_[k]))
        longest = max(longest, math.hypot(vx_[k2] - vx_[k], vy_[k2] - vy_[k]))
        ang[k] = math.atan2(vy_[k], vx_[k])
    return near, longest


@njit(cache=True)
def _cull(ang, nv, near, longest, mid, step, n_rays, a0f, max_range):
    """The angular and range culling of :func:`crashviz.sim.sensor._cast_kernel` for one polygon
    and one sensor configuration, from :func:`_geometry`'s values: ``(skip, i0, i1)``."""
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
        base = mid - a0f
        i0 = max(0, int(math.floor((lo + base) / step)) - 1)
        i1 = min(n_rays - 1, int(math.ceil((hi + base) / step)) + 1)
    return False, i0, i1


@njit(cache=True)
def _ray_hits_before(vx_, vy_, nv, dxi, dyi, max_range, best):
    """The smallest hit distance below ``best`` of a ray (direction dxi, dyi) on a polygon, with
    :func:`crashviz.sim.sensor._cast_kernel`'s test; ``best`` itself when there is none."""
    for k in range(nv):
        k2 = k + 1 if k + 1 < nv else 0
        ex = vx_[k2] - vx_[k]
        ey = vy_[k2] - vy_[k]
        denom = dxi * ey - dyi * ex
        if denom == 0.0:
            continue
        t = (vx_[k] * ey - vy_[k] * ex) / denom
        u = (vx_[k] * dyi - vy_[k] * dxi) / denom
        if t >= 0.0 and 0.0 <= u <= 1.0 and t <= max_range and t < best:
            best = t
    return best


@njit(cache=True)
def _detect_kernel(
    uorigin, origin_of, a0, step, n_rays, max_range, other, table_s, first, count
):  # fmt: skip
    """(C, N) bool: whether the other vehicle (outline ``other`` (N, 4, 2)) is hit first by at
    least one ray of sensor configuration c in frame n (origins ``uorigin[origin_of[c]]``
    (U, N, 2): configurations with one mount share them; first-ray angles a0 (C, N), ray step,
    ray count and range per configuration; occluders as a static vertex table with per-polygon
    ``first``/``count``). Same ray arithmetic as the full scan; a frame stops at its first
    seeing ray. The geometry that depends only on the origin (relative vertices, bearings,
    nearest vertex, longest edge) is computed once per origin and frame."""
    n_cfg, n_frames = a0.shape
    n_org = uorigin.shape[0]
    n_occ = first.shape[0]
    det = np.zeros((n_cfg, n_frames), dtype=np.bool_)
    nv0 = other.shape[1]
    vx0 = np.empty(nv0)
    vy0 = np.empty(nv0)
    ang0 = np.empty(nv0)
    vmax = 4
    for p in range(n_occ):
        vmax = max(vmax, count[p])
    m_occ = max(n_occ, 1)
    ox_ = np.empty((m_occ, vmax))
    oy_ = np.empty((m_occ, vmax))
    oang = np.empty((m_occ, vmax))
    onear = np.empty(m_occ)
    olong = np.empty(m_occ)
    skip = np.zeros(m_occ, dtype=np.bool_)
    lo_ = np.zeros(m_occ, dtype=np.int64)
    hi_ = np.zeros(m_occ, dtype=np.int64)
    for f in range(n_frames):
        for u in range(n_org):
            ox = uorigin[u, f, 0]
            oy = uorigin[u, f, 1]
            for k in range(nv0):
                vx0[k] = other[f, k, 0] - ox
                vy0[k] = other[f, k, 1] - oy
            near0, long0 = _geometry(vx0, vy0, nv0, ang0)
            for p in range(n_occ):
                for k in range(count[p]):
                    ox_[p, k] = table_s[first[p] + k, 0] - ox
                    oy_[p, k] = table_s[first[p] + k, 1] - oy
                onear[p], olong[p] = _geometry(ox_[p], oy_[p], count[p], oang[p])
            for c in range(n_cfg):
                if origin_of[c] != u:
                    continue
                nr = n_rays[c]
                st = step[c]
                rng = max_range[c]
                a0f = a0[c, f]
                mid = a0f + 0.5 * st * (nr - 1)
                out, i0, i1 = _cull(ang0, nv0, near0, long0, mid, st, nr, a0f, rng)
                if out or i1 < i0:
                    continue  # out of range or outside the opening angle: no ray cast
                for p in range(n_occ):
                    sk, j0, j1 = _cull(oang[p], count[p], onear[p], olong[p], mid, st, nr, a0f,
                                       rng)  # fmt: skip
                    skip[p] = sk
                    lo_[p] = j0
                    hi_[p] = j1
                for i in range(i0, i1 + 1):
                    a = a0f + i * st
                    dxi = math.cos(a)
                    dyi = math.sin(a)
                    best = _ray_hits_before(vx0, vy0, nv0, dxi, dyi, rng, np.inf)
                    if not best < np.inf:
                        continue
                    seen = True
                    for p in range(n_occ):
                        if skip[p] or i < lo_[p] or i > hi_[p]:
                            continue
                        if _ray_hits_before(ox_[p], oy_[p], count[p], dxi, dyi, rng, best) < best:
                            seen = False  # an occluder is hit first on this ray
                            break
                    if seen:
                        det[c, f] = True
                        break
    return det


@njit(cache=True)
def _first_triggers(det, ttc, cfg, threshold):
    """(V,) first frame at which variant v (sensor configuration ``cfg[v]``) detects the other
    vehicle at a TTC below ``threshold[v]``, -1 for none (:func:`crashviz.sim.cms.first_trigger` per
    variant)."""
    n_var = cfg.shape[0]
    out = np.full(n_var, -1, dtype=np.int64)
    for v in range(n_var):
        c = cfg[v]
        thr = threshold[v]
        for k in range(ttc.shape[0]):
            if det[c, k] and ttc[k] < thr:
                out[v] = k
                break
    return out


# --------------------------------------------------------------------------------------------
# The batch
# --------------------------------------------------------------------------------------------


@dataclass(eq=False)
class _Grid:
    """The case's own motion on one frame grid: what every run on that grid starts from."""

    horizon: float
    motions: list[Any]
    fr: _Frames
    bracket: tuple[float, float] | None
    k_dec: int


@dataclass(eq=False)
class _Physics:
    """The part of a result that does not depend on the system's detections: the run's frames
    and motions, brake, collision, wheels, run-out, rest and clearance."""

    run: _Run
    col: Any
    wheels: Any
    runout: Any
    rest_events: list[Event]
    rest: np.ndarray
    clearance: tuple[float, float] | None


def _horizon(sc: Scenario, p: SimParams) -> float:
    return p.horizon if p.horizon is not None else sc.collision_time + p.extra_time


def _runout_key(p: SimParams) -> tuple[Any, ...]:
    """What the collision and the run-out read from the settings (the contact mode too)."""
    return (p.runout_limit, msgspec.json.encode(p.runout), p.contact)


def _sensor_key(p: SimParams) -> bytes:
    return msgspec.json.encode(p.sensor)


class _Batch:
    def __init__(self, sc: Scenario):
        self.sc = sc
        self.grids: dict[tuple[float, float], _Grid] = {}
        self.base: dict[tuple[Any, ...], _Physics] = {}
        self.braked: dict[tuple[Any, ...], _Physics] = {}

    def grid(self, p: SimParams) -> _Grid:
        horizon = _horizon(self.sc, p)
        key = (p.dt, horizon)
        g = self.grids.get(key)
        if g is None:
            n = int(math.floor(horizon / p.dt + 1e-9)) + 1
            t = np.arange(n) * p.dt
            motions = list(self.sc.motions)
            fr = _Frames.evaluate(self.sc, motions, t)
            bracket = _contact_bracket(self.sc, motions, fr, p.dt)
            g = _Grid(horizon, motions, fr, bracket, _decision_end(t, bracket))
            self.grids[key] = g
        return g

    def physics(self, run: _Run, spec, p: SimParams) -> _Physics:
        """Stages 5-6 on a run whose frames are final (simulate_scenario's tail)."""
        col = _collide(self.sc, run, p.contact)
        wheels = runout = clearance = None
        rest_events: list[Event] = []
        if col is not None:
            wheels = wheel_settings(self.sc, col.t_fc, p, braked=run.braked, equipped=spec.vehicle)
            runout, rest_events = _run_out(self.sc, col, p, wheels)
            rest = runout.rest
        else:
            rest = run.fr.st[:, :3, -1].copy()
            clearance = min_clearance(self.sc, run.motions, run.fr)
        return _Physics(run, col, wheels, runout, rest_events, rest, clearance)

    def baseline(self, g: _Grid, p: SimParams) -> _Physics:
        key = (id(g), *_runout_key(p))
        ph = self.base.get(key)
        if ph is None:
            ph = self.physics(_Run(g.motions, g.fr, g.bracket), systems.get("baseline"), p)
            self.base[key] = ph
        return ph

    def result(self, system: str, p: SimParams, ph: _Physics, det: np.ndarray | None):
        """Assemble the SimResult with :func:`crashviz.sim.simulate.assemble_result`, the
        assembly :func:`crashviz.sim.simulate.simulate_scenario` uses."""
        run = ph.run
        if det is not None:
            run = _Run(run.motions, run.fr, run.bracket, run.t_act, run.braked, None, det)
        return assemble_result(
            self.sc,
            system,
            run,
            ph.col,
            _horizon(self.sc, p),
            list(ph.rest_events),
            ph.rest.copy(),
            ph.runout,
            ph.wheels,
            ph.clearance,
        )

    def detections(self, g: _Grid, eq: int, configs: list[SimParams]) -> np.ndarray:
        """(C, k_dec) detections of the other vehicle by vehicle ``eq``'s sensor in each
        configuration over the decision frames (origins and first-ray angles by the scan's own
        numpy expressions, so they are the scan's values)."""
        sc, fr, k = self.sc, g.fr, g.k_dec
        st = fr.st[eq]
        other = np.ascontiguousarray(fr.o2[:k] if eq == 0 else fr.o1[:k])
        n_cfg = len(configs)
        origin_of = np.empty(n_cfg, dtype=np.int64)
        a0 = np.empty((n_cfg, k))
        step = np.empty(n_cfg)
        n_rays = np.empty(n_cfg, dtype=np.int64)
        rng = np.empty(n_cfg)
        origins: dict[Any, int] = {}  # configurations with one mount share the origins
        uorigin: list[np.ndarray] = []
        for c, p in enumerate(configs):
            s = p.sensor
            offsets = s.ray_offsets()
            mkey = None if s.mount is None else tuple(s.mount)
            u = origins.get(mkey)
            if u is None:
                # numpy's elementwise arithmetic does not depend on the array's length, so one
                # call gives the origins the scan computes chunk by chunk, bit for bit
                o = mount_point_world(st[0, :k], st[1, :k], st[2, :k], sc.vehicles[eq].cog_to_front,
                                      s.mount)  # fmt: skip
                u = origins[mkey] = len(uorigin)
                uorigin.append(o)
            origin_of[c] = u
            a0[c] = st[2, :k] + offsets[0]
            step[c] = (offsets[-1] - offsets[0]) / (len(offsets) - 1) if len(offsets) > 1 else 0.0
            n_rays[c] = len(offsets)
            rng[c] = float(s.range)
        occ = [np.asarray(o, dtype=float) for o in sc.occluders]
        first = np.zeros(len(occ), dtype=np.int64)
        count = np.zeros(len(occ), dtype=np.int64)
        acc = 0
        for i, o in enumerate(occ):
            first[i], count[i] = acc, o.shape[0]
            acc += o.shape[0]
        table = np.ascontiguousarray(np.concatenate(occ) if occ else np.zeros((0, 2)))
        uo = np.ascontiguousarray(np.stack(uorigin)) if uorigin else np.zeros((0, k, 2))
        return _detect_kernel(uo, origin_of, a0, step, n_rays, rng, other, table, first, count)


def simulate_batch(sc: Scenario, runs: Sequence[tuple[str, SimParams]]) -> list[SimResult]:
    """One :class:`~crashviz.sim.simulate.SimResult` per ``(system, params)`` run of ``sc``, in
    order: the results :func:`crashviz.sim.simulate.simulate_scenario` gives, computed with the
    sharing the module docstring describes."""
    b = _Batch(sc)
    out: list[SimResult | None] = [None] * len(runs)
    # active runs grouped by (grid, equipped vehicle): one detection kernel call per group
    groups: dict[tuple[int, int], list[int]] = {}
    grids: list[_Grid | None] = [None] * len(runs)
    for i, (system, p) in enumerate(runs):
        if not batchable(system, p):
            out[i] = simulate_scenario(sc, system, p)
            continue
        g = b.grid(p)
        grids[i] = g
        spec = systems.get(system)
        if not spec.active:
            out[i] = b.result(system, p, b.baseline(g, p), None)
            continue
        assert spec.vehicle is not None
        groups.setdefault((id(g), spec.vehicle), []).append(i)
    for (_, eq), idx in groups.items():
        grid = grids[idx[0]]
        assert grid is not None
        g = grid
        cfg_of: dict[bytes, int] = {}
        configs: list[SimParams] = []
        cfg = np.empty(len(idx), dtype=np.int64)
        thr = np.empty(len(idx))
        for j, i in enumerate(idx):
            system, p = runs[i]
            key = _sensor_key(p)
            if key not in cfg_of:
                cfg_of[key] = len(configs)
                configs.append(p)
            cfg[j] = cfg_of[key]
            decide = systems.get(system).decide
            assert isinstance(decide, TTCBelow)
            thr[j] = float(decide.threshold(p))
        det = b.detections(g, eq, configs)
        ttc = np.ascontiguousarray(g.fr.ttc[: g.k_dec])
        k_act = _first_triggers(det, ttc, cfg, thr)
        for j, i in enumerate(idx):
            system, p = runs[i]
            d = det[cfg[j]]
            k_t = int(k_act[j])
            if k_t < 0:  # never acts before the contact: the case's own motion
                out[i] = b.result(system, p, b.baseline(g, p), d)
                continue
            spec = systems.get(system)
            assert spec.intervene is not None
            bp = spec.intervene(g.motions[eq].profile, float(g.fr.t[k_t]), p, sc.road_friction)
            bkey = (id(g), eq, k_t, bp.t_start, bp.lag, bp.full, bp.limit, *_runout_key(p))
            ph = b.braked.get(bkey)
            if ph is None:
                run = _Run(list(g.motions), g.fr, g.bracket, det=d)
                _intervene(sc, spec, run, k_t, p, bp)
                ph = b.physics(run, spec, p)
                b.braked[bkey] = ph
            out[i] = b.result(system, p, ph, d[: k_t + 1])
    assert all(r is not None for r in out)
    return out  # type: ignore[return-value]
