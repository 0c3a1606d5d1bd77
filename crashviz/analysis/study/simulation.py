"""Adapter between the study and the forward simulation (:mod:`crashviz.sim.simulate`).

Two jobs: apply a variant's *case variations* to a case (initial speed scaling, position jitter)
and turn one forward-simulation result into one row of the run table. The simulation itself
(sensor, CMS, collision detection, geometric rule, impact) is :mod:`crashviz.sim.simulate`'s; nothing
here re-implements it.

Case variations (documented in docs/study.md):

* ``speed_scale`` k: every vehicle's initial speed is multiplied by k; the speed profile's phases
  (their durations and accelerations) are kept, so a braking phase still brakes at the same rate.
* ``position_jitter_m`` sigma: each vehicle starts ``delta ~ N(0, sigma^2)`` metres further *back*
  along its own path (``delta < 0``: further ahead), drawn from the variant's seed, the case id and
  the vehicle index, so the same variant gives the same draw on every worker. Implemented on the
  path spec: a straight lead-in of length ``delta`` is prepended (or the first straight segment is
  shortened by ``|delta|``), so the vehicle follows the same path in space, ``delta`` metres
  earlier or later. This moves who arrives first at the conflict point, the dominant uncertainty of
  a junction reconstruction.

A varied case no longer satisfies the reconstruction's collision configuration; the forward
simulation finds its own collision (or none) for the baseline as for the system runs.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from typing import Any

import msgspec
import numpy as np

from crashviz.analysis.study.executor import StudyError
from crashviz.core import params as params_schema
from crashviz.core.units import deg
from crashviz.sim.batch import simulate_batch
from crashviz.sim.motion import LineSegment
from crashviz.sim.simulate import scenario, simulate


def jitter_draw(seed: int, case_id: str, sigma: float) -> tuple[float, float]:
    """The two vehicles' start shifts [m] of a jittered variant (deterministic)."""
    h = int.from_bytes(hashlib.sha1(case_id.encode()).digest()[:8], "little")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), h]))
    a, b = rng.normal(0.0, sigma, size=2)
    return float(a), float(b)


def _shift_path(path: Any, delta: float, where: str) -> Any:
    if delta == 0.0:
        return path
    h = path.heading
    sx, sy = path.start
    if delta > 0.0:
        start = (sx - delta * math.cos(h), sy - delta * math.sin(h))
        return msgspec.structs.replace(
            path, start=start, segments=[LineSegment(length=delta), *path.segments]
        )
    first = path.segments[0]
    if not isinstance(first, LineSegment) or first.length <= -delta:
        raise StudyError(
            f"{where}: position jitter of {delta:.3f} m needs a straight first path segment longer than {-delta:.3f} m"
        )
    start = (sx - delta * math.cos(h), sy - delta * math.sin(h))
    rest = [LineSegment(length=first.length + delta), *path.segments[1:]]
    return msgspec.structs.replace(path, start=start, segments=rest)


def vary_case(case: Any, params: Mapping[str, Any]) -> Any:
    """The case with a variant's case variations applied (the same case if there are none)."""
    k = float(params.get("speed_scale", 1.0))
    sigma = float(params.get("position_jitter_m", 0.0))
    if k == 1.0 and sigma == 0.0:
        return case
    shifts = jitter_draw(int(params.get("seed", 0)), case.id, sigma) if sigma > 0.0 else (0.0, 0.0)
    pre = []
    for i, p in enumerate(case.precrash):
        speed = (
            msgspec.structs.replace(p.speed, initial=p.speed.initial * k) if k != 1.0 else p.speed
        )
        path = _shift_path(p.path, shifts[i], f"{case.id}: precrash[{i}].path")
        pre.append(msgspec.structs.replace(p, speed=speed, path=path))
    return msgspec.structs.replace(case, precrash=pre)


def nominal_parameters() -> dict[str, Any]:
    """Every system parameter's default by component (generated from :mod:`crashviz.core.params`)."""
    return params_schema.nominal()


def sim_params(case: Any, params: Mapping[str, Any]) -> Any:
    """Simulation settings of a run: the case's own ``[simulation]`` table overlaid with the
    variant's system parameters and the study's ``contact`` mode (if the run has one); no
    replay recording (studies need only the result)."""
    base = params_schema.from_mapping(case.simulation, where=f"{case.id}: simulation")
    out = msgspec.structs.replace(params_schema.with_axes(base, params), record=False)
    contact = params.get("contact")
    if contact is not None:  # the study's contact mode (crashviz study --contact)
        out = msgspec.structs.replace(out, contact=contact)
    return out


def _f(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def result_row(res: Any) -> dict[str, Any]:
    """A :class:`crashviz.sim.simulate.SimResult` as table columns (see :mod:`crashviz.analysis.study.runs`)."""
    events: dict[str, float] = {}
    for e in res.events:
        events.setdefault(e.kind, e.t)  # first occurrence of each kind
    row: dict[str, Any] = {
        "collision": bool(res.collision),
        "collision_time": _f(res.time),
        "first_contact_time": _f(res.first_contact_time),
        "trigger_time": _f(res.trigger_time),
        "brake_time": _f(events.get("brake_start")),
        "brake_full_time": _f(events.get("brake_full")),
        "detected_time": _f(events.get("detected")),
    }
    imp = res.impact
    if res.collision and imp is not None:
        row.update(
            sliding=bool(imp.sliding),
            separating=bool(imp.separating),
            delta_v_1=_f(imp.delta_v_abs[0]),
            delta_v_2=_f(imp.delta_v_abs[1]),
            impact_speed_1=_f(res.impact_speeds[0]) if res.impact_speeds else None,
            impact_speed_2=_f(res.impact_speeds[1]) if res.impact_speeds else None,
            pdof_deg_1=_f(imp.pdof_deg[0]),
            pdof_deg_2=_f(imp.pdof_deg[1]),
            energy_loss=_f(imp.energy_loss),
            poi_x=_f(res.contact.poi[0]),
            poi_y=_f(res.contact.poi[1]),
            contact_plane_angle_deg=_f(deg(res.contact.contact_plane_angle)),
            contact_source=res.contact_source,
        )
    elif res.collision:
        # First contact, but the outlines no longer overlap after the penetration time (a graze
        # that separates within 30 ms): the geometric rule finds no overlap, the simulation
        # computes no impact. Momentum exchanged: none, so delta-v 0 -- the same outcome as a
        # contact whose POI velocities separate -- and the contact still counts (not avoided).
        row.update(
            sliding=False,
            separating=True,
            delta_v_1=0.0,
            delta_v_2=0.0,
            impact_speed_1=_f(res.impact_speeds[0]) if res.impact_speeds else None,
            impact_speed_2=_f(res.impact_speeds[1]) if res.impact_speeds else None,
        )
    else:
        row.update(
            sliding=None,
            separating=None,
            delta_v_1=None,
            delta_v_2=None,
            delta_v_total_1=None,
            delta_v_total_2=None,
            impacts=0,
            min_clearance_m=_f(res.clearance[0]) if res.clearance is not None else None,
            min_clearance_time=_f(res.clearance[1]) if res.clearance is not None else None,
        )
    if res.collision:
        total = res.delta_v_total()
        secondary = res.secondary
        rest = res.rest
        at_rest = res.runout.at_rest if res.runout is not None else (False, False)
        row.update(
            delta_v_total_1=_f(total[0]),
            delta_v_total_2=_f(total[1]),
            impacts=1 + len(secondary),
            vehicle_impacts=1 + sum(i.kind == "vehicle" for i in secondary),
            obstacle_impacts=sum(i.kind == "obstacle" for i in secondary),
            rest_x_1=_f(rest[0, 0]),
            rest_y_1=_f(rest[0, 1]),
            rest_heading_deg_1=_f(deg(rest[0, 2])),
            rest_x_2=_f(rest[1, 0]),
            rest_y_2=_f(rest[1, 1]),
            rest_heading_deg_2=_f(deg(rest[1, 2])),
            at_rest_1=bool(at_rest[0]),
            at_rest_2=bool(at_rest[1]),
        )
    return row


def simulate_row(case: Any, system: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """One forward simulation of a (possibly varied) case as a table row."""
    varied = vary_case(case, params)
    return result_row(simulate(varied, system, sim_params(case, params)))


def _variation(params: Mapping[str, Any]) -> tuple[float, float, int]:
    """What :func:`vary_case` reads from a variant: runs with equal values drive the same case."""
    sigma = float(params.get("position_jitter_m", 0.0))
    seed = int(params.get("seed", 0)) if sigma > 0.0 else 0
    return float(params.get("speed_scale", 1.0)), sigma, seed


_SETTINGS: dict[tuple[Any, ...], Any] = {}
_SETTINGS_MAX = 4096


def _run_params(case: Any, params: Mapping[str, Any]) -> Any:
    """:func:`sim_params`, built once per distinct (case settings, variant) in this process:
    the systems of a variant, and every case without a ``[simulation]`` table of its own,
    share it. Settings are immutable, so sharing one object is safe."""
    try:
        key = (msgspec.json.encode(case.simulation), tuple(sorted(params.items())))
        got = _SETTINGS.get(key)
    except TypeError:  # a value that cannot be a key: no sharing
        return sim_params(case, params)
    if got is None:
        if len(_SETTINGS) >= _SETTINGS_MAX:
            _SETTINGS.clear()
        got = _SETTINGS[key] = sim_params(case, params)
    return got


def simulate_rows(case: Any, runs: Sequence[tuple[str, Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """Rows of many ``(system, variant params)`` runs of one case, in order: the runs that share a
    case variation go to :func:`crashviz.sim.batch.simulate_batch` together. Each row equals
    :func:`simulate_row`'s for the same run (``tests/test_batch.py``)."""
    groups: dict[tuple[float, float, int], list[int]] = {}
    for i, (_, params) in enumerate(runs):
        groups.setdefault(_variation(params), []).append(i)
    out: list[dict[str, Any]] = [{} for _ in runs]
    for idx in groups.values():
        sc = scenario(vary_case(case, runs[idx[0]][1]))
        jobs = [(runs[i][0], _run_params(case, runs[i][1])) for i in idx]
        for i, res in zip(idx, simulate_batch(sc, jobs), strict=True):
            out[i] = result_row(res)
    return out
