"""POI uncertainty: how much each vehicle's delta-v depends on where in the overlap the POI lies.

The paper's Fig. 6 compares manual reconstructions with the geometric rule. The case library has
no manual reconstructions (its "manual" POIs are synthetic perturbations of the rule, see
cases/README.md), so a library version of Fig. 6 measures the generator's noise, not the rule's
error. What can be measured honestly on any case is the spread the choice of POI and contact plane
allows: for every case, POIs drawn **uniformly from the overlap polygon** of the two outlines at
the case's collision configuration (the region a reconstruction engineer would choose from) and
contact-plane angles drawn **uniformly within +-``plane_range_deg``** (default 15 deg) of the
geometric rule's, each draw run through the impact model (the batch kernel) with the case's
restitution and friction.

Per case: each vehicle's delta-v median and 5-95 % range [km/h], the rule's own delta-v, the
share of draws whose impact type (full / sliding) differs from the rule's, and the share that
separate (no impulse). Per impact type (the rule's): the mean and the maximum width of the 5-95 %
range over cases and vehicles. The draws are seeded per case (from ``seed`` and the case id), so
a case's numbers do not depend on which other cases a study holds.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from crashviz.case.tools import case_impact, collision_outlines, impact_states
from crashviz.core.units import ms_to_kmh, rad
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import impact_batch

DEFAULT_SAMPLES = 1000
"""Draws per case."""

DEFAULT_PLANE_RANGE_DEG = 15.0
"""Half-width of the contact-plane angle range around the rule's [deg]."""


def uniform_in_polygon(poly: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniformly distributed in a convex polygon (k, 2), k >= 3: a fan of triangles
    from vertex 0, a triangle chosen with probability proportional to its area, then a uniform
    point in it (the reflected unit-square construction)."""
    p0 = poly[0]
    a = poly[1:-1] - p0
    b = poly[2:] - p0
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    if not np.isfinite(area).all() or area.sum() <= 0.0:
        raise ValueError("polygon: zero area, no interior to sample")
    tri = rng.choice(len(area), size=n, p=area / area.sum())
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1.0
    u[flip] = 1.0 - u[flip]
    return p0 + u[:, :1] * a[tri] + u[:, 1:] * b[tri]


def case_seed(seed: int, case_id: str) -> int:
    """The per-case seed: ``seed`` combined with a CRC-32 of the case id (stable across runs and
    Python versions, unlike ``hash``)."""
    return (int(seed) * 1_000_003 + zlib.crc32(case_id.encode())) % 2**32


def case_uncertainty(
    case: Any,
    *,
    samples: int = DEFAULT_SAMPLES,
    plane_range_deg: float = DEFAULT_PLANE_RANGE_DEG,
    seed: int = 0,
) -> dict[str, Any]:
    """The POI-uncertainty entry of one case (see the module docstring; speeds km/h).

    Keys: ``case_id``, ``family``, ``impact`` (the rule's type, ``"full"``/``"sliding"``, or
    ``"none"`` when the outlines do not overlap with area), ``samples``, ``overlap_area_m2``,
    ``rule_delta_v_kmh`` [v1, v2], ``median_kmh``, ``p05_kmh``, ``p95_kmh``, ``width_kmh`` (p95 -
    p05) per vehicle, ``type_changed_share`` and ``separating_share`` [0-1].
    """
    o1, o2 = collision_outlines(case)
    geo = geometric_contact(o1, o2)
    entry: dict[str, Any] = {"case_id": case.id, "family": case.family, "samples": 0}
    if not geo.contact or geo.overlap_area <= 0.0 or geo.contact_plane_angle is None:
        return {**entry, "impact": "none", "overlap_area_m2": float(geo.overlap_area)}
    rule = case_impact(case, rule="geometric")
    rng = np.random.default_rng(case_seed(seed, case.id))
    poi = uniform_in_polygon(np.asarray(geo.overlap, dtype=float), samples, rng)
    theta = geo.contact_plane_angle + rad(plane_range_deg) * rng.uniform(-1.0, 1.0, samples)
    v1, v2 = impact_states(case)
    c = case.collision
    res = impact_batch(
        mass=np.tile([v1.mass, v2.mass], (samples, 1)),
        yaw_inertia=[v1.yaw_inertia, v2.yaw_inertia],
        position=[v1.position, v2.position],
        velocity=[v1.velocity, v2.velocity],
        yaw_rate=[v1.yaw_rate, v2.yaw_rate],
        poi=poi,
        contact_plane_angle=theta,
        restitution=c.restitution,
        friction=c.friction,
    )
    dv = ms_to_kmh(res.delta_v_abs)  # (samples, 2)
    p05, med, p95 = np.percentile(dv, [5.0, 50.0, 95.0], axis=0)
    return {
        **entry,
        "impact": "sliding" if rule.sliding else "full",
        "samples": int(samples),
        "overlap_area_m2": float(geo.overlap_area),
        "rule_delta_v_kmh": [float(ms_to_kmh(v)) for v in rule.delta_v_abs],
        "median_kmh": med.tolist(),
        "p05_kmh": p05.tolist(),
        "p95_kmh": p95.tolist(),
        "width_kmh": (p95 - p05).tolist(),
        "type_changed_share": float(np.mean(res.sliding != bool(rule.sliding))),
        "separating_share": float(np.mean(res.separating)),
    }


def poi_uncertainty(
    cases: Sequence[Any],
    *,
    samples: int = DEFAULT_SAMPLES,
    plane_range_deg: float = DEFAULT_PLANE_RANGE_DEG,
    seed: int = 0,
) -> dict[str, Any]:
    """``summary.json``'s ``poi_uncertainty``: ``{"full": {...}, "sliding": {...}, "per_case":
    [...], "method": {...}}``. Per impact type: ``cases``, ``mean_width_kmh`` and
    ``max_width_kmh`` (of the 5-95 % range, over cases and both vehicles) and
    ``mean_type_changed_share``; NaN/0 for an empty type."""
    per_case = [
        case_uncertainty(c, samples=samples, plane_range_deg=plane_range_deg, seed=seed)
        for c in cases
    ]
    out: dict[str, Any] = {}
    for kind in ("full", "sliding"):
        sel = [p for p in per_case if p["impact"] == kind]
        widths = np.array([w for p in sel for w in p["width_kmh"]], dtype=float)
        out[kind] = {
            "cases": len(sel),
            "mean_width_kmh": float(widths.mean()) if widths.size else float("nan"),
            "max_width_kmh": float(widths.max()) if widths.size else float("nan"),
            "mean_type_changed_share": float(np.mean([p["type_changed_share"] for p in sel]))
            if sel
            else float("nan"),
        }
    out["per_case"] = per_case
    out["method"] = {
        "poi": "uniform over the overlap polygon at the case's collision configuration",
        "contact_plane": f"uniform within +-{plane_range_deg:g} deg of the geometric rule's",
        "samples_per_case": int(samples),
        "seed": int(seed),
        "range": "5-95 % of each vehicle's delta-v over the draws",
        "impact_type": "the geometric rule's at the case's configuration",
    }
    return out
