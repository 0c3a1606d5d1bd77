"""Case tools: the physics on a case (above the simulation layer, below the app and the CLI).

The schema (:mod:`crashviz.case.schema`) only holds and checks data; this module evaluates a case:

- the full validation :func:`validate_case` = the schema rules plus the consistency rules (the
  pre-crash motion must lead to the collision configuration; first contact must be the first
  touch of the outlines) and the ``[simulation]`` table as the simulation reads it; the loaders
  :func:`load_case`, :func:`loads_case`, :func:`load_cases`, :func:`validate_file`,
  :func:`validate_paths` are :mod:`crashviz.case.schema`'s with this validation;
- :func:`collision_from_motion` (first contact by the simulation's own search,
  :func:`crashviz.sim.stages.first_contact_bracket`) and :func:`complete_case` for hand-written cases;
- the impact on the case's collision configuration: :func:`resolve_contact`,
  :func:`impact_states`, :func:`collision_outlines`, :func:`case_impact`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from pathlib import Path as FsPath
from typing import Any, Literal

import msgspec
import numpy as np
import shapely

from crashviz.case import schema
from crashviz.case.schema import Case, CaseError, CollisionVehicle, Problem, Vehicle, convert_case
from crashviz.core import params as params_schema
from crashviz.core.params import PENETRATION_TIME
from crashviz.core.units import deg, ms_to_kmh, wrap_angle
from crashviz.model.contact import (
    advance_pose,
    first_contact_time,
    geometric_contact,
    outlines_overlap,
)
from crashviz.model.impact import ImpactResult, VehicleState, impact
from crashviz.sim.stages import first_contact_bracket

__all__ = [
    "CaseError",
    "case_impact",
    "collision_from_motion",
    "collision_outlines",
    "complete_case",
    "format_mix",
    "mix_table",
    "summary_rows",
    "impact_states",
    "load_case",
    "load_cases",
    "loads_case",
    "resolve_contact",
    "validate_case",
    "validate_file",
    "validate_paths",
]

# Tolerances of the consistency rules (the acceptance: 1 cm, 0.1 deg), defined here
# only: the reconstruction, the library README the generator writes and the tests import them.
POSITION_TOL = 0.01  # m
HEADING_TOL_DEG = 0.1  # deg
VELOCITY_TOL = 0.01  # m/s
YAW_RATE_TOL = 0.01  # rad/s
TOUCH_TOL = 1e-3  # m: outlines at first contact must be this close


# --------------------------------------------------------------------------------------------
# Full validation and the loaders with it
# --------------------------------------------------------------------------------------------


def validate_case(case: Case) -> list[Problem]:
    """Every problem of a structurally valid case: the schema's field rules, the
    ``[simulation]`` table, then (if the motion and outlines can be evaluated) the consistency
    of the pre-crash motion with the collision configuration."""
    out = schema.schema_problems(case)
    if any(p.rule == "must be finite" for p in out):
        return out  # the rules below need finite numbers
    if case.simulation:
        out.extend(_simulation_problems(case.simulation))
    if schema.physics_ready(case):
        out.extend(_consistency_problems(case))
    return out


def validate_file(path: FsPath | str) -> list[str]:
    """Every problem of one case file as ``file: field.path: rule`` ([] if valid)."""
    return schema.validate_file(path, validate_case)


def validate_paths(paths: Iterable[FsPath | str]) -> dict[str, list[str]]:
    """Problems per file for files and folders (folders: every *.toml and *.json inside)."""
    return schema.validate_paths(paths, validate_case)


def loads_case(data: bytes | str, fmt: Literal["toml", "json"], name: str = "<case>") -> Case:
    """Parse and fully validate a case from text; raises :class:`CaseError`."""
    return schema.loads_case(data, fmt, name, validate_case)


def load_case(path: FsPath | str) -> Case:
    """Load and fully validate a case file (.toml or .json); raises :class:`CaseError`."""
    return schema.load_case(path, validate_case)


def load_cases(directory: FsPath | str | None = None) -> list[Case]:
    """All cases of a folder (default: the shipped library), fully validated, sorted by id."""
    return schema.load_cases(directory, validate_case)


def _simulation_problems(table: dict[str, Any]) -> list[Problem]:
    """Every problem of the ``[simulation]`` table, by the rules the parameter schema declares
    (the ones the forward simulation reads it with)."""
    return [Problem(path, rule) for path, rule in params_schema.problems(table)]


def _consistency_problems(case: Case) -> list[Problem]:
    """The pre-crash motion must lead to the collision configuration, and first contact must be
    the first touch of the two outlines."""
    out: list[Problem] = []
    c = case.collision
    motions = case.motions()
    for i, (m, cv) in enumerate(zip(motions, c.vehicles, strict=True)):
        p = f"collision.vehicles[{i}]"
        s_col = float(m.distance_at(c.time))
        if s_col > m.path.length + 1e-9:
            out.append(
                Problem(
                    f"precrash[{i}].path",
                    f"ends after {m.path.length:.3f} m but the vehicle reaches the "
                    f"collision at {s_col:.3f} m (the path must cover the pre-crash motion)",
                )
            )
        x, y, h = (float(a) for a in m.pose_at(c.time))
        d = math.hypot(x - cv.position[0], y - cv.position[1])
        if d > POSITION_TOL:
            out.append(
                Problem(
                    f"{p}.position",
                    f"the pre-crash motion is at [{x:.3f}, {y:.3f}] at collision.time, "
                    f"{d:.3f} m away (must be within {POSITION_TOL} m)",
                )
            )
        dh = abs(deg(wrap_angle(h - cv.heading)))
        if dh > HEADING_TOL_DEG:
            out.append(
                Problem(
                    f"{p}.heading",
                    f"the pre-crash motion has heading {h:.5f} rad at collision.time, "
                    f"{dh:.3f} deg away (must be within {HEADING_TOL_DEG} deg)",
                )
            )
        vx, vy = (float(a) for a in m.velocity_at(c.first_contact_time))
        dv = math.hypot(vx - cv.velocity[0], vy - cv.velocity[1])
        if dv > VELOCITY_TOL:
            out.append(
                Problem(
                    f"{p}.velocity",
                    f"the pre-crash motion has [{vx:.3f}, {vy:.3f}] m/s at "
                    f"first_contact_time, {dv:.3f} m/s away (must be within {VELOCITY_TOL} m/s)",
                )
            )
        w = float(m.yaw_rate_at(c.first_contact_time))
        if abs(w - cv.yaw_rate) > YAW_RATE_TOL:
            out.append(
                Problem(
                    f"{p}.yaw_rate",
                    f"the pre-crash motion has {w:.4f} rad/s at first_contact_time "
                    f"(must be within {YAW_RATE_TOL} rad/s)",
                )
            )

    # Outlines: apart before first contact, touching at it, overlapping at the configuration.
    def polys(t):
        states = [m.pose_at(t) for m in motions]
        return [shapely.polygons(case.outline(i, *states[i])) for i in range(2)]

    t_fc = c.first_contact_time
    times = np.append(np.arange(0.0, t_fc - 1e-3, 0.02), t_fc - 1e-3)
    a, b = polys(times)
    hit = np.nonzero(shapely.intersects(a, b))[0]
    if len(hit):
        out.append(
            Problem(
                "collision.first_contact_time",
                f"the outlines already overlap at t = {times[hit[0]]:.3f} s "
                "(first contact must be the first touch of the two outlines)",
            )
        )
    a, b = polys(t_fc)
    gap = a.distance(b)
    if gap > TOUCH_TOL:
        out.append(
            Problem(
                "collision.first_contact_time",
                f"the outlines are {gap:.3f} m apart at first contact "
                f"(must touch within {TOUCH_TOL} m)",
            )
        )
    if c.contact.rule == "geometric" and c.penetration_time > 0.0:
        cfg = [
            shapely.Polygon(case.outline(i, *cv.position, cv.heading))
            for i, cv in enumerate(c.vehicles)
        ]
        if cfg[0].intersection(cfg[1]).area <= 0.0:
            out.append(
                Problem(
                    "collision.vehicles",
                    "the outlines do not overlap at the collision configuration, "
                    "so the geometric rule has no overlap to place the POI in",
                )
            )
    return out


# --------------------------------------------------------------------------------------------
# Physics helpers on a case
# --------------------------------------------------------------------------------------------


GRID_DT = 0.005  # s: frame step of the first-contact search for the case tools


def collision_from_motion(
    vehicles: list[Vehicle], motions, t_end: float, penetration_time: float = PENETRATION_TIME
) -> tuple[float, list[CollisionVehicle]] | None:
    """First contact and the collision configuration from the pre-crash motion, by the forward
    simulation's procedure: :func:`crashviz.sim.stages.first_contact_bracket` on a 5 ms grid from
    t = 0 to ``t_end`` [s] (with its guard for grazes shorter than a frame), bisection
    (:func:`crashviz.model.contact.first_contact_time`) in the bracket, then both poses moved on
    by ``penetration_time`` [s] with :func:`crashviz.model.contact.advance_pose` at the CoG velocities
    and yaw rates of first contact. Returns ``(t_fc, [state1, state2])`` (velocities and yaw
    rates are those of first contact), or None if the outlines never touch (or already touch at
    t = 0)."""
    br = first_contact_bracket(vehicles, motions, t_end, GRID_DT)
    if br is None:
        return None

    def overlaps(tt: float) -> bool:
        o = [
            v.outline(*(float(a) for a in m.pose_at(tt)))
            for v, m in zip(vehicles, motions, strict=True)
        ]
        return outlines_overlap(o[0], o[1])

    # the contact module's bisection from the bracket (the simulation's own refinement adds a
    # section search first, which would move the library's first contacts by up to 4e-11 s)
    t_fc = float(first_contact_time(overlaps, *br))
    states = []
    for m in motions:
        x, y, h, vx, vy, w = (float(a) for a in m.state_at(t_fc))
        x2, y2, h2 = advance_pose(x, y, h, vx, vy, w, penetration_time)
        states.append(
            CollisionVehicle(
                position=(float(x2), float(y2)), heading=float(h2), velocity=(vx, vy), yaw_rate=w
            )
        )
    return t_fc, states


def complete_case(data: dict[str, Any], *, name: str = "<case>", t_end: float = 60.0) -> Case:
    """A hand-written case with its collision configuration computed from its pre-crash motion.

    ``data`` is the decoded file (a dict). ``collision.time``, ``collision.first_contact_time``
    and ``collision.vehicles`` may be missing; they are (re)computed with
    :func:`collision_from_motion` (searching t = 0 .. ``t_end`` s) and the result is validated.
    Raises :class:`CaseError` naming ``name`` and the fields.
    """
    data = copy.deepcopy(data)
    col = data.setdefault("collision", {})
    if isinstance(col, dict):
        col.setdefault("time", 0.0)
        col.setdefault("first_contact_time", 0.0)
        col["vehicles"] = [{"position": [0.0, 0.0], "heading": 0.0, "velocity": [0.0, 0.0]}] * 2
    case, problems = convert_case(data)
    if case is None:
        raise CaseError([p.in_file(name) for p in problems])
    if len(case.vehicles) != 2 or len(case.precrash) != 2:
        raise CaseError(Problem("vehicles, precrash", "must list exactly 2 vehicles each", name))
    pen = case.collision.penetration_time
    found = collision_from_motion(case.vehicles, list(case.motions()), t_end, pen)
    if found is None:
        raise CaseError(
            Problem(
                "precrash",
                f"the outlines never touch between t = 0 and {t_end:g} s (or touch at t = 0)",
                name,
            )
        )
    t_fc, states = found
    case = msgspec.structs.replace(
        case,
        collision=msgspec.structs.replace(
            case.collision, time=t_fc + pen, first_contact_time=t_fc, vehicles=states
        ),
    )
    problems = validate_case(case)
    if problems:
        raise CaseError([p.in_file(name) for p in problems])
    return case


def collision_outlines(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Outlines (4, 2) [m] of both vehicles at the collision configuration."""
    a, b = (
        case.outline(i, *cv.position, cv.heading) for i, cv in enumerate(case.collision.vehicles)
    )
    return a, b


def resolve_contact(
    case: Case, rule: Literal["case", "geometric"] = "case"
) -> tuple[tuple[float, float], float]:
    """POI [m] and contact plane angle [rad] at the collision configuration: the case's own
    (``rule="case"``: the manual ones, or the geometric rule when the case used it) or always the
    geometric rule (``rule="geometric"``, what the forward simulation uses)."""
    ct = case.collision.contact
    if rule == "case" and ct.rule == "manual":
        if ct.poi is None or ct.contact_plane_angle is None:
            raise CaseError(
                Problem("collision.contact", "manual rule without poi / plane", case.id)
            )
        return (float(ct.poi[0]), float(ct.poi[1])), float(ct.contact_plane_angle)
    res = geometric_contact(*collision_outlines(case))
    if not res.contact or res.poi is None or res.contact_plane_angle is None:
        raise CaseError(
            Problem("collision.vehicles", "no overlap at the collision configuration", case.id)
        )
    return (float(res.poi[0]), float(res.poi[1])), float(res.contact_plane_angle)


def impact_states(case: Case) -> tuple[VehicleState, VehicleState]:
    """The two :class:`crashviz.model.impact.VehicleState` of the collision configuration."""
    v1, v2 = (
        VehicleState.at(v, cv) for v, cv in zip(case.vehicles, case.collision.vehicles, strict=True)
    )
    return v1, v2


def case_impact(case: Case, *, rule: Literal["case", "geometric"] = "case") -> ImpactResult:
    """The impact model on the case's collision configuration with its own POI/CP (``rule="case"``)
    or with the geometric rule (``rule="geometric"``, what the forward simulation uses)."""
    poi, cpa = resolve_contact(case, rule)
    v1, v2 = impact_states(case)
    c = case.collision
    return impact(
        v1, v2, poi=poi, contact_plane_angle=cpa, restitution=c.restitution, friction=c.friction
    )


# --------------------------------------------------------------------------------------------
# The library's mix (crashviz cases --summary and cases/README.md)
# --------------------------------------------------------------------------------------------


def summary_rows(cases) -> list[dict]:
    """Per case: id, family, rule, obstructed, sliding (computed with the impact model on the
    case's own POI/CP), delta-v [km/h] of both vehicles, impact speeds [km/h] and, for manual
    cases, the distance [m] between the manual POI and the geometric rule's POI."""
    rows = []
    for case in cases:
        r = case_impact(case)
        geo = geometric_contact(*collision_outlines(case))
        ct = case.collision.contact
        d = None
        if ct.rule == "manual" and geo.poi is not None:
            d = math.hypot(ct.poi[0] - geo.poi[0], ct.poi[1] - geo.poi[1])
        rows.append(
            {
                "id": case.id,
                "family": case.family,
                "rule": ct.rule,
                "obstructed": bool(case.occluders),
                "sliding": bool(r.sliding),
                "separating": bool(r.separating),
                "delta_v_kmh": [float(ms_to_kmh(v)) for v in r.delta_v_abs],
                "impact_speed_kmh": [
                    float(ms_to_kmh(math.hypot(*cv.velocity))) for cv in case.collision.vehicles
                ],
                "poi_distance_m": d,
                "friction": case.collision.friction,
            }
        )
    return rows


def mix_table(rows: list[dict]) -> dict[str, dict[str, int]]:
    """{"geometric"|"manual"|"sum": {"full", "sliding", "sum"}} counts."""
    table = {k: {"full": 0, "sliding": 0, "sum": 0} for k in ("geometric", "manual", "sum")}
    for r in rows:
        col = "sliding" if r["sliding"] else "full"
        for k in (r["rule"], "sum"):
            table[k][col] += 1
            table[k]["sum"] += 1
    return table


def format_mix(table: dict[str, dict[str, int]]) -> str:
    lines = [f"{'':16}{'full':>8}{'sliding':>9}{'sum':>6}"]
    for k, label in (("geometric", "geometric rule"), ("manual", "manual POI"), ("sum", "sum")):
        t = table[k]
        lines.append(f"{label:16}{t['full']:>8}{t['sliding']:>9}{t['sum']:>6}")
    return "\n".join(lines)
