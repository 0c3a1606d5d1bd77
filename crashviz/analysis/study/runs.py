"""Run specs of a study and the function that turns one spec into one table row.

Systems of a study: ``baseline`` (the case without a CMS), ``cms-1`` / ``cms-2`` (the CMS in
vehicle 1 / vehicle 2) -- all three through the forward simulation -- and ``sensitivity`` (only
for cases whose reconstruction placed the POI/CP by hand, only in the nominal variant): the impact
model on the case's collision configuration with the manual POI/CP and with the geometric rule.

Row columns (speeds m/s, times s on the case time axis, angles deg only where named ``_deg``):

* all rows: ``key, variant, case_id, family, system, error`` (``error`` is None or a message)
* simulation rows: ``collision`` (bool), ``sliding``, ``separating``, ``delta_v_1/2``,
  ``impact_speed_1/2``, ``pdof_deg_1/2``, ``energy_loss`` [J], ``poi_x/poi_y`` [m],
  ``contact_plane_angle_deg``, ``contact_source`` (``case``, ``rule``, ``case (carried)``: where
  the first impact's POI/CP came from), ``collision_time``, ``trigger_time``, ``brake_time``,
  ``min_clearance_m`` / ``min_clearance_time`` (runs without collision: the smallest gap between
  the outlines [m] and when [s]; None after a collision), plus the variant's parameters as
  ``p_<name>`` columns
* sensitivity rows: ``sliding_manual``, ``sliding_geometric``, ``poi_distance_m``,
  ``delta_v_manual_1/2``, ``delta_v_geometric_1/2``, ``contact_plane_dev_deg``
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import Any

import msgspec
import numpy as np

from crashviz.analysis.study.executor import RunSpec
from crashviz.analysis.study.simulation import simulate_row, simulate_rows
from crashviz.analysis.study.sweep import NOMINAL, Variant
from crashviz.case.tools import case_impact
from crashviz.core.units import deg, wrap_angle
from crashviz.sim import systems

SIMULATED = systems.DEFAULT_STUDY
"""The systems a study runs by default (names from :mod:`crashviz.sim.systems`)."""


def case_digest(case: Any) -> str:
    """Content hash of a case: a changed case file gives new run keys (and fresh runs)."""
    return hashlib.sha1(msgspec.json.encode(case)).hexdigest()[:12]


def has_manual_contact(case: Any) -> bool:
    return case.collision.contact.rule == "manual"


def make_specs(
    cases: Sequence[Any],
    variants: Sequence[Variant] = (NOMINAL,),
    systems_: Sequence[str] = SIMULATED,
    *,
    contact: str = "auto",
) -> list[RunSpec]:
    """Every run of a study: per variant, per case, each of ``systems_`` (default the paper's
    baseline + cms-1 + cms-2); plus one sensitivity
    run per manual-contact case (the sensitivity is a property of the reconstruction, not of a
    system variant). ``NOMINAL`` is always included so the summary's headline numbers exist.
    ``contact`` other than ``auto`` is added to every simulated run's parameters."""
    if NOMINAL not in variants:
        variants = [NOMINAL, *variants]
    digests = {c.id: case_digest(c) for c in cases}
    specs = []
    for v in variants:
        for c in cases:
            params = v.params
            if contact != "auto":
                params = tuple(sorted((*params, ("contact", contact))))
            for system in systems_:
                specs.append(RunSpec(c.id, digests[c.id], system, v.name, params))
    for c in cases:
        if has_manual_contact(c):
            specs.append(RunSpec(c.id, digests[c.id], "sensitivity", NOMINAL.name))
    return specs


def _num(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def sensitivity_row(case: Any) -> dict[str, Any]:
    """Manual vs geometric POI/CP on the case's collision configuration (paper: reference vs test
    simulations)."""
    ref = case_impact(case, rule="case")
    geo = case_impact(case, rule="geometric")
    d = float(np.hypot(ref.poi[0] - geo.poi[0], ref.poi[1] - geo.poi[1]))
    # The contact plane is a line: t and -t are the same plane, so compare modulo 180 deg.
    dcp = abs(deg(wrap_angle(2.0 * (geo.contact_plane_angle - ref.contact_plane_angle)))) / 2.0
    return {
        "family": case.family,
        "sliding_manual": bool(ref.sliding),
        "sliding_geometric": bool(geo.sliding),
        "poi_distance_m": d,
        "delta_v_manual_1": float(ref.delta_v_abs[0]),
        "delta_v_manual_2": float(ref.delta_v_abs[1]),
        "delta_v_geometric_1": float(geo.delta_v_abs[0]),
        "delta_v_geometric_2": float(geo.delta_v_abs[1]),
        "contact_plane_dev_deg": dcp,
    }


def run_spec(spec: RunSpec, case: Any) -> dict[str, Any]:
    """One row of the table for one spec (see the module docstring for the columns)."""
    if spec.system == "sensitivity":
        return sensitivity_row(case)
    row = simulate_row(case, spec.system, spec.param_dict)
    row["family"] = case.family
    for k, v in spec.params:
        row[f"p_{k}"] = v
    return row


def run_specs(specs: Sequence[RunSpec], case: Any) -> list[dict[str, Any]]:
    """The rows of many specs of one case, in order (the executor's batched runner): the
    simulation runs through :func:`crashviz.analysis.study.simulation.simulate_rows` (the batched
    simulation), the sensitivity runs through :func:`run_spec`. Each row equals
    :func:`run_spec`'s."""
    sims = [i for i, s in enumerate(specs) if s.system != "sensitivity"]
    rows = simulate_rows(case, [(specs[i].system, specs[i].param_dict) for i in sims])
    out: list[dict[str, Any]] = [{} for _ in specs]
    for i, row in zip(sims, rows, strict=True):
        row["family"] = case.family
        for k, v in specs[i].params:
            row[f"p_{k}"] = v
        out[i] = row
    for i, s in enumerate(specs):
        if s.system == "sensitivity":
            out[i] = run_spec(s, case)
    return out
