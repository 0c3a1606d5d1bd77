"""Batched forward simulation: many runs (systems x parameter variants) of one scenario in one call.

:func:`simulate_batch` gives, for every ``(system, params)`` run of one
:class:`crashviz.sim.scenario.Scenario`, the :class:`crashviz.sim.result.SimResult` that
:func:`crashviz.sim.simulate.simulate_scenario` gives for it (the tests compare them as study rows,
column by column, over every library case). It runs the same stages with the same functions, but
does each piece of work once for all the runs that share it:

* **Pre-crash frames.** The case's own motion, its outlines, overlaps, swept TTC and contact
  bracket depend only on the frame grid (``dt``, horizon): evaluated once per grid.
* **The baseline collision.** A run whose system never acts before the first contact drives the
  case's own motion: its first contact, impact, run-out (per run-out setting) and clearance are
  the baseline's, computed once.
* **The sensor.** The decision needs only whether the other vehicle is seen in a frame, not the
  whole ray scan. One numba kernel (:func:`detection_kernel`) computes that for every sensor
  configuration of the batch (a configuration axis: rays, opening, range, yaw, mount) over the
  decision frames. It skips frames where the other vehicle is out of range or outside the
  opening angle without casting a ray, casts only the rays inside the vehicle's angular extent,
  tests an occluder only on the rays inside its extent, and stops at the first ray that sees the
  vehicle. Each ray runs the full scan's own compiled functions
  (:func:`crashviz.sim.sensor.polygon_bearings`, :func:`~crashviz.sim.sensor.rays_in_view`,
  :func:`~crashviz.sim.sensor.ray_hit_distance`), so the detections are the full scan's, bit
  for bit (the full scan is still what a replay records).
* **The decision.** With the TTC-threshold decide stage (:class:`crashviz.sim.systems.base.TTCBelow`,
  CMS and FCW) the trigger frames of all variants come out of one kernel over (variant, frame).
* **The intervention.** Runs whose brake profile is the same (same trigger frame, start, lag,
  deceleration, limit) share the braked frames, the collision and the run-out.

What stays per run is the braked motion after a distinct trigger, its collision and run-out. A
run that asks for the replay (``params.record``) or a system whose stages this module does not
know goes through :func:`crashviz.sim.simulate.simulate_scenario` unchanged.

Coupling: this module composes the pipeline's public stages (:mod:`crashviz.sim.stages`:
:func:`~crashviz.sim.stages.start`, :func:`~crashviz.sim.stages.intervene`,
:func:`~crashviz.sim.stages.finish`, :func:`~crashviz.sim.stages.assemble_result`, ...) as
:func:`~crashviz.sim.simulate.simulate_scenario` does; ``tests/test_batch.py`` checks the two
paths agree on every column of the study row.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
from numba import njit

from crashviz.core.params import SimParams
from crashviz.sim import stages, systems
from crashviz.sim.result import SimResult
from crashviz.sim.scenario import Scenario
from crashviz.sim.sensor import mount_point_world, polygon_bearings, ray_hit_distance, rays_in_view
from crashviz.sim.simulate import simulate_scenario
from crashviz.sim.stages import Outcome, Run
from crashviz.sim.systems.base import TTCBelow, ray_sensor

__all__ = ["batchable", "detection_kernel", "detections", "simulate_batch"]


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
def detection_kernel(
    uorigin, origin_of, a0, step, n_rays, max_range, other, table_s, first, count
):  # fmt: skip
    """(C, N) bool: whether the other vehicle (outline ``other`` (N, 4, 2)) is hit first by at
    least one ray of sensor configuration c in frame n (origins ``uorigin[origin_of[c]]``
    (U, N, 2): configurations with one mount share them; first-ray angles a0 (C, N), ray step,
    ray count and range per configuration; occluders as a static vertex table with per-polygon
    ``first``/``count``). The full scan's ray functions (:mod:`crashviz.sim.sensor`); a frame
    stops at its first seeing ray. The geometry that depends only on the origin (relative
    vertices, bearings, nearest vertex, longest edge) is computed once per origin and frame."""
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
            near0, long0 = polygon_bearings(vx0, vy0, nv0, ang0)
            for p in range(n_occ):
                for k in range(count[p]):
                    ox_[p, k] = table_s[first[p] + k, 0] - ox
                    oy_[p, k] = table_s[first[p] + k, 1] - oy
                onear[p], olong[p] = polygon_bearings(ox_[p], oy_[p], count[p], oang[p])
            for c in range(n_cfg):
                if origin_of[c] != u:
                    continue
                nr = n_rays[c]
                st = step[c]
                rng = max_range[c]
                a0f = a0[c, f]
                mid = a0f + 0.5 * st * (nr - 1)
                out, i0, i1 = rays_in_view(ang0, nv0, near0, long0, mid, st, nr, a0f, rng)
                if out or i1 < i0:
                    continue  # out of range or outside the opening angle: no ray cast
                for p in range(n_occ):
                    sk, j0, j1 = rays_in_view(oang[p], count[p], onear[p], olong[p], mid, st, nr,
                                              a0f, rng)  # fmt: skip
                    skip[p] = sk
                    lo_[p] = j0
                    hi_[p] = j1
                for i in range(i0, i1 + 1):
                    a = a0f + i * st
                    dxi = math.cos(a)
                    dyi = math.sin(a)
                    best = ray_hit_distance(vx0, vy0, nv0, dxi, dyi, rng, np.inf)
                    if not best < np.inf:
                        continue
                    seen = True
                    for p in range(n_occ):
                        if skip[p] or i < lo_[p] or i > hi_[p]:
                            continue
                        if ray_hit_distance(ox_[p], oy_[p], count[p], dxi, dyi, rng, best) < best:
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
    """The case's own motion on one frame grid: what every run on that grid starts from (the
    :func:`crashviz.sim.stages.start` run, shared, never changed) and its decision frames."""

    horizon: float
    start: Run
    k_dec: int


@dataclass(eq=False)
class _Physics:
    """The part of a result that does not depend on the system's detections: the run (frames,
    motions, brake) and its :class:`crashviz.sim.stages.Outcome`."""

    run: Run
    outcome: Outcome


def _runout_key(p: SimParams) -> tuple[Any, ...]:
    """What the collision and the run-out read from the settings (the contact mode too)."""
    return (p.runout_limit, msgspec.json.encode(p.runout), p.contact)


def _sensor_key(p: SimParams) -> bytes:
    return msgspec.json.encode(p.sensor)


def detections(
    sc: Scenario, eq: int, st: np.ndarray, other: np.ndarray, configs: list[SimParams]
) -> np.ndarray:
    """(C, N) whether vehicle ``eq``'s sensor, in each of the sensor configurations of
    ``configs``, sees the other vehicle (outlines ``other`` (N, 4, 2)) first with at least one
    ray, from the states ``st`` (6, N) of vehicle ``eq`` with ``sc``'s occluders: the full scan's
    ``detected``, by :func:`detection_kernel` (origins and first-ray angles by the scan's own
    numpy expressions, so they are the scan's values)."""
    k = other.shape[0]
    other = np.ascontiguousarray(other)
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
    return detection_kernel(uo, origin_of, a0, step, n_rays, rng, other, table, first, count)


class _Batch:
    def __init__(self, sc: Scenario):
        self.sc = sc
        self.grids: dict[tuple[float, float], _Grid] = {}
        self.base: dict[tuple[Any, ...], _Physics] = {}
        self.braked: dict[tuple[Any, ...], _Physics] = {}

    def grid(self, p: SimParams) -> _Grid:
        t_end = stages.horizon(self.sc, p)
        key = (p.dt, t_end)
        g = self.grids.get(key)
        if g is None:
            run = stages.start(self.sc, stages.frame_times(t_end, p.dt), p.dt)
            g = _Grid(t_end, run, stages.decision_end(run.fr.t, run.bracket))
            self.grids[key] = g
        return g

    def baseline(self, g: _Grid, p: SimParams) -> _Physics:
        """The case's own motion to its end (stages 5-6), shared by every run on the grid that
        does not act before the contact."""
        key = (id(g), *_runout_key(p))
        ph = self.base.get(key)
        if ph is None:
            ph = _Physics(g.start, stages.finish(self.sc, systems.get("baseline"), g.start, p))
            self.base[key] = ph
        return ph

    def result(self, system: str, p: SimParams, ph: _Physics, det: np.ndarray | None):
        """Assemble the SimResult with :func:`crashviz.sim.stages.assemble_result`, the
        assembly :func:`crashviz.sim.simulate.simulate_scenario` uses (with this run's
        detections, and its own copies of what results would otherwise share)."""
        run = ph.run
        if det is not None:
            run = dataclasses.replace(run, scan=None, det=det)
        o = ph.outcome
        outcome = dataclasses.replace(o, rest_events=list(o.rest_events), rest=o.rest.copy())
        return stages.assemble_result(self.sc, system, run, outcome, stages.horizon(self.sc, p))


def simulate_batch(sc: Scenario, runs: Sequence[tuple[str, SimParams]]) -> list[SimResult]:
    """One :class:`~crashviz.sim.result.SimResult` per ``(system, params)`` run of ``sc``, in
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
        fr = g.start.fr
        other = fr.o2[: g.k_dec] if eq == 0 else fr.o1[: g.k_dec]
        det = detections(sc, eq, fr.st[eq], other, configs)
        ttc = np.ascontiguousarray(fr.ttc[: g.k_dec])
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
            bp = spec.intervene(g.start.motions[eq].profile, float(fr.t[k_t]), p, sc.road_friction)
            bkey = (id(g), eq, k_t, bp.t_start, bp.lag, bp.full, bp.limit, *_runout_key(p))
            ph = b.braked.get(bkey)
            if ph is None:
                run = dataclasses.replace(g.start, det=d)  # intervene changes its copy
                stages.intervene(sc, spec, run, k_t, p, bp)
                ph = _Physics(run, stages.finish(sc, spec, run, p))
                b.braked[bkey] = ph
            out[i] = b.result(system, p, ph, d[: k_t + 1])
    assert all(r is not None for r in out)
    return out  # type: ignore[return-value]
