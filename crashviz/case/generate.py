"""Deterministic generator of the junction case library (``python -m crashviz.case.generate``).

The library is synthetic: every case is built from public scenario geometry (Euro NCAP CCFtap and
CCCscp, see cases/README.md for every number and its source), public vehicle data
(cases/sources/vehicles.csv) and seeded random draws. No case is a real accident record.

How one case is built (the same for every family):

1. Draw the scenario parameters from the family's ranges with a per-slot seeded generator.
2. Build both CoG paths in the road frame (junction centre at the origin, main road along x,
   right-hand traffic, lane width 3.5 m) and both speed profiles.
3. *Design contact*: solve for the arc lengths at which a chosen point of the striking vehicle
   (its front, with a lateral offset) meets a chosen point of the struck vehicle (its side at a
   fraction of its length behind its front, or its front), then place each path's start so that
   both vehicles reach these arc lengths at the design time (>= 5.6 s).
4. First contact ``t_fc`` with :func:`crashviz.model.contact.first_contact_time` on the pre-crash
   motion (overlap grid at 5 ms to find the first overlapping step, then bisection, as the forward
   simulation does), then both poses advanced by the penetration time (30 ms) with
   :func:`crashviz.model.contact.advance_pose` at the CoG velocities and yaw rates of ``t_fc``.
5. The contact rule: geometric, or a SYNTHETIC "manual" POI 0.1-0.6 m from the geometric POI with
   the contact plane turned by up to 8 deg (a random perturbation of the rule standing in for a
   reconstructionist's hand placement; labelled synthetic in every case file).
6. Full vs sliding is *computed* with :func:`crashviz.model.impact.impact` on the case's own POI and
   contact plane. Each slot of the library asks for one (family, obstruction, rule, full/sliding)
   combination in the proportions of the paper's Table 1; the slot's generator keeps drawing
   until the computed class matches (the number of draws is recorded in the provenance).

Run ``python -m crashviz.case.generate`` to rewrite cases/*.toml and cases/README.md (``--check``
compares instead of writing).
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path as FsPath
from typing import Any

import msgspec
import numpy as np
import shapely
from numpy.random import Generator

from crashviz.case.schema import (
    DEFAULT_CASE_ID,
    Case,
    Collision,
    Contact,
    Occluder,
    Precrash,
    RestPose,
    Road,
    RoadLine,
    Vehicle,
    dumps_case,
    library_dir,
)
from crashviz.case.tools import (
    HEADING_TOL_DEG,
    POSITION_TOL,
    case_impact,
    collision_from_motion,
    collision_outlines,
    format_mix,
    mix_table,
    summary_rows,
    validate_case,
)
from crashviz.core.params import PENETRATION_TIME
from crashviz.core.resources import require_source_tree
from crashviz.core.units import G, deg, kmh_to_ms, ms_to_kmh, rad, wrap_angle
from crashviz.model.contact import geometric_contact
from crashviz.model.vehicle import outline_world
from crashviz.sim.motion import (
    ArcSegment,
    ClothoidSegment,
    LineSegment,
    PathSpec,
    Phase,
    SpeedSpec,
    VehicleMotion,
)
from crashviz.sim.simulate import simulate

SEED = 20240917
"""Base seed of the library; slot k uses ``np.random.default_rng([SEED, k])``."""

LANE = 3.5  # m, Euro NCAP CCFtap / CCCscp lane width
CORNER_RADIUS = (
    8.0  # m, Euro NCAP CCFtap corner radius (also gives the 23 m CCCscp intersection: 7 + 2 x 8)
)
PENETRATION = (
    PENETRATION_TIME  # s, paper: penetration depth 30 ms (declared in crashviz.core.params)
)
MIN_DELTA_V = float(kmh_to_ms(10.0))  # m/s: in-depth databases hold injury crashes, not scrapes

REST_CASES = (
    "04_tap_slide_geometric",
    "21_scp_nearside_full_manual",
    "24_scp_nearside_obstructed_full_manual",
    "31_scp_farside_obstructed_full_geometric",
)
"""Cases that record rest poses (two geometric, two manual-contact; 24 and 31 with occluders), so
``crashviz fit <id>`` works out of the box: SYNTHETIC, simulated by crashviz (:func:`with_rest`)."""
REST_NOISE_M = 0.05  # m: standard deviation of the noise on each recorded rest coordinate
REST_NOISE_DEG = 0.5  # deg: standard deviation of the noise on each recorded rest heading
RUN_OUT = 120.0  # m of path after the manoeuvre (>= 60 m beyond the collision)

# Euro NCAP CCFtap ego turn (rating code 2026): arc radius R2 per ego speed, clothoid from
# R1 = 1500 m. The source gives the clothoid angle as 20.6-21.8 deg and the arc angle as
# 46.4-48.8 deg without pairing them to speeds; we pair them in order so that every turn is 90 deg.
TAP_TURNS = {  # ego speed km/h: (R2 m, clothoid angle deg, arc angle deg)
    10: (9.0, 20.6, 48.8),
    15: (11.75, 21.2, 47.6),
    20: (14.75, 21.8, 46.4),
}
TAP_R1 = 1500.0
NCAP_TARGET = (4.023, 1.712)  # m, Euro NCAP target vehicle length x width
OBSTRUCTION_VEHICLES = ((4.418, 1.82), (4.316, 1.79))  # m, Euro NCAP CCCscp parked vehicles

VEHICLE_CSV = library_dir() / "sources" / "vehicles.csv"
CARS = ("honda_accord_1997", "ford_fusion_2008", "bmw_320i", "ford_taurus_2007")
"""Passenger cars (the others are SUVs) used for the mass-per-footprint estimate."""


# --------------------------------------------------------------------------------------------
# Vehicles
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleEntry:
    key: str
    vehicle: Vehicle
    source: str


def _num(s: str) -> float | None:
    return float(s) if s.strip() else None


def _vehicle_rows(csv_path: FsPath) -> tuple[list[dict[str, str]], dict[str, dict[str, Any]]]:
    with open(csv_path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    # value None where the source has no number (typed Any: the ratios below use complete rows only)
    num: dict[str, dict[str, Any]] = {
        r["key"]: {k: _num(r[k]) for k in r if k.endswith(("_kg", "_kgm2", "_m"))} for r in rows
    }
    return rows, num


@functools.lru_cache(maxsize=4)
def vehicle_ratios(csv_path: FsPath = VEHICLE_CSV) -> tuple[float, float, float]:
    """Ratios found in the vehicle table (cases/sources/vehicles.csv, SAE 2006-01-0908 data):
    CoG-to-front-axle / wheelbase (0.478), front overhang beyond the axle / (length -
    wheelbase), and measured yaw inertia / that of a uniform rectangle m (L^2 + W^2) / 12; each
    the mean over the rows that have both values."""
    _, num = _vehicle_rows(csv_path)
    complete = [k for k, r in num.items() if r["cog_to_front_m"] and r["cog_to_front_axle_m"]]
    overhang_ratio = float(
        np.mean(
            [
                (num[k]["cog_to_front_m"] - num[k]["cog_to_front_axle_m"])
                / (num[k]["length_m"] - num[k]["wheelbase_m"])
                for k in complete
            ]
        )
    )
    with_axle = [k for k, r in num.items() if r["cog_to_front_axle_m"]]
    axle_ratio = float(
        np.mean([num[k]["cog_to_front_axle_m"] / num[k]["wheelbase_m"] for k in with_axle])
    )
    with_inertia = [k for k, r in num.items() if r["yaw_inertia_kgm2"]]
    inertia_ratio = float(
        np.mean(
            [
                num[k]["yaw_inertia_kgm2"]
                / (num[k]["mass_kg"] * (num[k]["length_m"] ** 2 + num[k]["width_m"] ** 2) / 12.0)
                for k in with_inertia
            ]
        )
    )
    return axle_ratio, overhang_ratio, inertia_ratio


def vehicle_catalogue(csv_path: FsPath = VEHICLE_CSV) -> dict[str, VehicleEntry]:
    """The vehicles of vehicles.csv plus a Euro NCAP target-sized car, with documented estimates.

    Estimates where the source lacks a value (ratios of the vehicles that have both values):
    - cog_to_front = CoG-to-front-axle + front overhang, the overhang being the mean fraction of
      (length - wheelbase) found in the complete rows;
    - CoG-to-front-axle = mean fraction of the wheelbase found in the complete rows;
    - yaw inertia = k m (L^2 + W^2) / 12 with k the mean ratio of the measured yaw inertia to that
      of a uniform rectangle of the same mass and footprint.
    """
    rows, num = _vehicle_rows(csv_path)
    axle_ratio, overhang_ratio, inertia_ratio = vehicle_ratios(csv_path)
    out: dict[str, VehicleEntry] = {}
    for r in rows:
        n = num[r["key"]]
        notes = []
        axle = n["cog_to_front_axle_m"]
        if axle is None:
            axle = axle_ratio * n["wheelbase_m"]
            notes.append(f"CoG-to-front-axle estimated as {axle_ratio:.3f} x wheelbase")
        ctf = n["cog_to_front_m"]
        if ctf is None:
            ctf = axle + overhang_ratio * (n["length_m"] - n["wheelbase_m"])
            notes.append(
                f"cog_to_front estimated as CoG-to-front-axle + {overhang_ratio:.3f} x (length - wheelbase)"
            )
        inertia = n["yaw_inertia_kgm2"]
        if inertia is None:
            inertia = inertia_ratio * n["mass_kg"] * (n["length_m"] ** 2 + n["width_m"] ** 2) / 12.0
            notes.append(f"yaw inertia estimated as {inertia_ratio:.3f} x m (L^2 + W^2) / 12")
        v = Vehicle(
            name=r["name"],
            mass=float(n["mass_kg"]),
            yaw_inertia=round(float(inertia), 1),
            length=float(n["length_m"]),
            width=float(n["width_m"]),
            wheelbase=float(n["wheelbase_m"]),
            cog_to_front=round(float(ctf), 4),
        )
        src = r["source"] + (f" ({r['note']})" if r["note"] else "")
        if notes:
            src += "; estimates from the complete rows of the same table: " + "; ".join(notes)
        out[r["key"]] = VehicleEntry(r["key"], v, src)

    # Euro NCAP target-sized compact car: dimensions from the protocol, the rest estimated.
    length, width = NCAP_TARGET
    density = float(
        np.mean([num[k]["mass_kg"] / (num[k]["length_m"] * num[k]["width_m"]) for k in CARS])
    )
    wb_ratio = float(np.mean([num[k]["wheelbase_m"] / num[k]["length_m"] for k in CARS]))
    mass = round(density * length * width, 0)
    wheelbase = round(wb_ratio * length, 3)
    axle = axle_ratio * wheelbase
    ctf = axle + overhang_ratio * (length - wheelbase)
    inertia = inertia_ratio * mass * (length**2 + width**2) / 12.0
    out["ncap_target_car"] = VehicleEntry(
        "ncap_target_car",
        Vehicle(
            name="Compact car of Euro NCAP target size",
            mass=float(mass),
            yaw_inertia=round(float(inertia), 1),
            length=length,
            width=width,
            wheelbase=wheelbase,
            cog_to_front=round(float(ctf), 4),
        ),
        "length x width of the Euro NCAP target vehicle (4.023 x 1.712 m); mass from the mean mass "
        f"per footprint of the passenger cars in vehicles.csv ({density:.1f} kg/m^2), wheelbase "
        f"{wb_ratio:.3f} x length, CoG-to-front-axle {axle_ratio:.3f} x wheelbase, front overhang "
        f"{overhang_ratio:.3f} x (length - wheelbase), yaw inertia {inertia_ratio:.3f} x m (L^2+W^2)/12",
    )
    return out


# --------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------


def _left(h: float) -> np.ndarray:
    return np.array([-math.sin(h), math.cos(h)])


def _dir(h: float) -> np.ndarray:
    return np.array([math.cos(h), math.sin(h)])


def _fillet(
    p: np.ndarray, ua: np.ndarray, ub: np.ndarray, r: float, n: int = 12
) -> list[list[float]]:
    """Kerb corner: an arc of radius r tangent to the rays p + s ua and p + s ub (s >= 0)."""
    theta = math.acos(max(-1.0, min(1.0, float(ua @ ub))))
    d = r / math.tan(theta / 2.0)
    ta, tb = p + d * ua, p + d * ub
    bis = (ua + ub) / np.linalg.norm(ua + ub)
    c = p + bis * (r / math.sin(theta / 2.0))
    a0 = math.atan2(*(ta - c)[::-1])
    a1 = math.atan2(*(tb - c)[::-1])
    da = wrap_angle(a1 - a0)
    return [
        [
            round(float(c[0] + r * math.cos(a0 + da * i / n)), 4),
            round(float(c[1] + r * math.sin(a0 + da * i / n)), 4),
        ]
        for i in range(n + 1)
    ]


def _line_intersection(p1, d1, p2, d2) -> np.ndarray:
    a = np.array([d1, -d2]).T
    s = np.linalg.solve(a, p2 - p1)
    return p1 + s[0] * d1


def junction_road(crossing_heading: float, arm: float = 60.0) -> Road:
    """Drawing geometry of a four-arm junction: main road along x, crossing road along
    ``crossing_heading`` through the origin, one 3.5 m lane per direction, 8 m kerb corners."""
    lines: list[RoadLine] = []
    ex, dx = np.array([1.0, 0.0]), _dir(crossing_heading)
    nx, nd = _left(0.0), _left(crossing_heading)
    for sa in (1.0, -1.0):  # arm of the main road: +x or -x
        for sb in (1.0, -1.0):  # arm of the crossing road
            ua, ub = sa * ex, sb * dx
            # the kerb pair bounding the quadrant between these two arms
            ka = nx * (LANE * (1 if (ub @ nx) > 0 else -1))
            kb = nd * (LANE * (1 if (ua @ nd) > 0 else -1))
            p = _line_intersection(ka, ex, kb, dx)
            arc = _fillet(p, ua, ub, CORNER_RADIUS)
            start = p + ua * (arm - float(p @ ua))
            end = p + ub * (arm - float(p @ ub))
            pts = [
                [round(float(start[0]), 4), round(float(start[1]), 4)],
                *arc,
                [round(float(end[0]), 4), round(float(end[1]), 4)],
            ]
            lines.append(RoadLine(kind="kerb", points=[(q[0], q[1]) for q in pts]))
    for h in (0.0, crossing_heading):
        d = _dir(h)
        for sgn in (1.0, -1.0):
            a = d * sgn * (LANE + CORNER_RADIUS)
            b = d * sgn * arm
            lines.append(
                RoadLine(
                    kind="centre_line",
                    points=[
                        (round(float(a[0]), 4), round(float(a[1]), 4)),
                        (round(float(b[0]), 4), round(float(b[1]), 4)),
                    ],
                )
            )
    return Road(lane_width=LANE, lines=lines)


def _rect(
    center: np.ndarray, heading: float, length: float, width: float
) -> list[tuple[float, float]]:
    o = outline_world(length, width, length / 2.0, center[0], center[1], heading)
    return [(round(float(x), 4), round(float(y), 4)) for x, y in o]


# --------------------------------------------------------------------------------------------
# Paths, profiles and contact design
# --------------------------------------------------------------------------------------------

LEAD_IN = 400.0  # m of straight lead-in in the reference path (trimmed to the real start)


@dataclass(frozen=True)
class RefPath:
    """A reference path: ``LEAD_IN`` m of straight line ending at ``anchor`` (the start of the
    manoeuvre), then ``tail`` segments. Arc lengths are measured from the reference start."""

    start: tuple[float, float]
    heading: float
    tail: tuple

    def spec(self) -> PathSpec:
        return PathSpec(
            start=self.start, heading=self.heading, segments=[LineSegment(LEAD_IN), *self.tail]
        )

    def trimmed(self, s_start: float) -> PathSpec:
        """The same path starting at reference arc length ``s_start`` (on the lead-in)."""
        assert 0.0 <= s_start < LEAD_IN
        h = self.heading
        p = np.array(self.start) + s_start * _dir(h)
        return PathSpec(
            start=(float(p[0]), float(p[1])),
            heading=h,
            segments=[LineSegment(LEAD_IN - s_start), *self.tail],
        )


def straight_ref(point_on_lane: np.ndarray, heading: float, before: float) -> RefPath:
    """Straight path along ``heading`` whose manoeuvre anchor is ``before`` m ahead of the point."""
    anchor = point_on_lane - before * _dir(heading)
    start = anchor - LEAD_IN * _dir(heading)
    return RefPath(
        (float(start[0]), float(start[1])), heading, (LineSegment(RUN_OUT + before + 80.0),)
    )


def tap_ref(v_turn_kmh: int) -> tuple[RefPath, float]:
    """Ego left turn from the eastbound lane into the northbound lane (Euro NCAP CCFtap)."""
    r2, clo_deg, arc_deg = TAP_TURNS[v_turn_kmh]
    k0, k1 = 1.0 / TAP_R1, 1.0 / r2
    lc = 2.0 * rad(clo_deg) / (k0 + k1)
    la = r2 * rad(arc_deg)
    tail = (
        ClothoidSegment(length=lc, curvature_start=k0, curvature_end=k1),
        ArcSegment(length=la, radius=r2),
        ClothoidSegment(length=lc, curvature_start=k1, curvature_end=k0),
        LineSegment(RUN_OUT),
    )
    probe = VehicleMotion.from_specs(
        PathSpec(start=(0.0, 0.0), heading=0.0, segments=list(tail[:3])), SpeedSpec(initial=1.0)
    )
    dx = probe.path.end_pose[0]
    x_turn = LANE / 2.0 - dx  # so that the turn ends on the centre of the northbound lane
    start = (x_turn - LEAD_IN, -LANE / 2.0)
    return RefPath(start, 0.0, tail), x_turn


def _world_point(motion_path, s: float, local: tuple[float, float]) -> np.ndarray:
    x, y, h = (float(a) for a in motion_path.pose_at(s))
    return np.array([x, y]) + local[0] * _dir(h) + local[1] * _left(h)


def design_meeting(
    moving, local_moving, line_ref: RefPath, local_line, s_range: tuple[float, float]
) -> tuple[float, float] | None:
    """Arc lengths (s_moving, s_line) at which the moving vehicle's local point coincides with the
    straight-path vehicle's local point (both local points in their vehicle frames [m]).

    ``moving`` is a :class:`crashviz.sim.motion.Path`; ``line_ref`` the straight reference path.
    Solves the lateral condition by bisection on the first sign change in ``s_range``."""
    o = np.array(line_ref.start)
    d = _dir(line_ref.heading)
    n = _left(line_ref.heading)

    def lateral(s: float) -> float:
        return float((_world_point(moving, s, local_moving) - o) @ n) - local_line[1]

    grid = np.linspace(s_range[0], s_range[1], 400)
    vals = np.array([lateral(s) for s in grid])
    sign = np.nonzero(np.diff(np.sign(vals)) != 0)[0]
    if len(sign) == 0:
        return None
    lo, hi = grid[sign[0]], grid[sign[0] + 1]
    flo = vals[sign[0]]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        fm = lateral(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    s_m = 0.5 * (lo + hi)
    a = float((_world_point(moving, s_m, local_moving) - o) @ d)
    return s_m, a - local_line[0]


def speed_profile(
    rng, kind: str, v_kmh: float, t_design: float, road_mu: float, v_to_kmh: float | None = None
) -> SpeedSpec:
    """A pre-crash speed profile of one of the kinds ``constant``, ``late_brake``, ``accelerate``,
    ``slow_to`` (brake to ``v_to_kmh`` some seconds before the design time, then constant)."""
    v = float(kmh_to_ms(v_kmh))
    if kind == "constant":
        return SpeedSpec(initial=v, phases=[])
    if kind == "late_brake":
        # driver reaction shortly before the crash: brake onset 0.3-1.0 s before the design time
        # (EDR data: onset at TTC 1.1-1.4 s, mean 0.52 g; SAE 2011-01-0576), limited by the road.
        onset = t_design - float(rng.uniform(0.3, 1.0))
        a = -min(float(rng.uniform(0.4, 0.7)) * G, 0.95 * road_mu * G)
        return SpeedSpec(
            initial=v,
            phases=[
                Phase(kind="constant", duration=round(onset, 3)),
                Phase(kind="brake", duration=round(v / -a + 0.5, 3), acceleration=round(a, 3)),
            ],
        )
    if kind == "accelerate":
        # moving off after slowing for the junction: 1.0-2.0 m/s^2 from a lower speed
        a = float(rng.uniform(1.0, 2.0))
        v0 = max(v - a * float(rng.uniform(2.0, 4.0)), kmh_to_ms(5.0))
        dur = (v - v0) / a
        return SpeedSpec(
            initial=v0,
            phases=[Phase(kind="accelerate", duration=round(dur, 4), acceleration=round(a, 3))],
        )
    if kind == "slow_to":
        assert v_to_kmh is not None
        vt = float(kmh_to_ms(v_to_kmh))
        a = -float(rng.uniform(1.5, 3.0))
        dur = (vt - v) / a
        start = float(rng.uniform(0.5, 1.5))
        return SpeedSpec(
            initial=v,
            phases=[
                Phase(kind="constant", duration=round(start, 3)),
                Phase(kind="brake", duration=round(dur, 4), acceleration=round(a, 3)),
            ],
        )
    raise ValueError(kind)


# --------------------------------------------------------------------------------------------
# Building one case
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Slot:
    index: int
    family: str  # "tap" | "scp"
    variant: str  # tap: "" ; scp: "nearside"/"farside"
    obstruction: str  # "none" | "parked" | "building" | "parked+building"
    rule: str  # "manual" | "geometric"
    sliding: bool

    @property
    def case_id(self) -> str:
        parts = [f"{self.index + 1:02d}", self.family]
        if self.variant:
            parts.append(self.variant)
        if self.obstruction != "none":
            parts.append("obstructed")
        parts.append("slide" if self.sliding else "full")
        parts.append(self.rule)
        return "_".join(parts)


@dataclass
class Draft:
    """Everything drawn for one attempt, before the collision configuration is computed."""

    vehicles: list[VehicleEntry]
    paths: list[PathSpec]
    speeds: list[SpeedSpec]
    occluders: list[Occluder]
    road: Road
    restitution: float
    friction: float
    road_friction: float
    t_design: float
    notes: dict[str, str]
    title: str
    description: str


def _draw_common(rng: Generator) -> tuple[float, float, float, float]:
    e = round(float(np.clip(rng.normal(0.1, 0.03), 0.05, 0.2)), 3)  # SAE 931842: about 0.1
    mu = round(float(rng.uniform(0.2, 0.75)), 2)
    mu_road = round(float(rng.uniform(0.65, 0.9)), 2)
    t_design = round(float(rng.uniform(5.8, 7.5)), 2)
    return e, mu, mu_road, t_design


@dataclass(frozen=True)
class Meeting:
    """The design contact, as :func:`design_meeting` solves it: ``moving_point`` of vehicle
    ``moving`` (searched along its possibly curved path) meets ``line_point`` of the other vehicle
    (on its straight path). Points are in the vehicle frames [m]; ``s_range`` is the arc-length
    window searched on the moving path."""

    moving: int  # 0 or 1
    moving_point: tuple[float, float]
    line_point: tuple[float, float]
    s_range: tuple[float, float]


@dataclass(frozen=True)
class Layout:
    """What a family contributes to a draft: its reference paths, speed profiles, design contact,
    road and texts. Everything the shared :func:`draft_case` does around it is the same for all
    families."""

    refs: tuple[RefPath, RefPath]
    speeds: tuple[SpeedSpec, SpeedSpec]
    meeting: Meeting
    crossing_heading: float  # of the junction's crossing road (drawing geometry)
    title: str
    description: str
    notes: dict[str, str]
    # drawn only after both paths are placed: a failed placement must not consume these draws,
    # or the library (one sequential generator per slot) would change
    occluders: Callable[[Generator], list[Occluder]] | None = None


FamilyLayout = Callable[[Slot, Generator, list[VehicleEntry], float, float], Layout]
"""A family's layout, drawn from ``(slot, rng, vehicles, t_design, road_mu)``."""


def draft_case(slot: Slot, rng: Generator, cat: dict[str, VehicleEntry]) -> Draft | None:
    """One attempt at a case of the slot's family: two vehicles and the common parameters, the
    family's layout (:data:`LAYOUTS`), then both paths trimmed to meet at the design time. None when
    the design contact has no solution or a path would start outside its lead-in."""
    keys = sorted(cat)
    k1, k2 = rng.choice(keys, size=2, replace=False)
    veh = [cat[str(k1)], cat[str(k2)]]
    e, mu, mu_road, t_design = _draw_common(rng)
    lay = LAYOUTS[slot.family](slot, rng, veh, t_design, mu_road)
    paths = _place_paths(lay, t_design)
    if paths is None:
        return None
    return Draft(
        vehicles=veh,
        paths=paths,
        speeds=list(lay.speeds),
        occluders=lay.occluders(rng) if lay.occluders is not None else [],
        road=junction_road(lay.crossing_heading),
        restitution=e,
        friction=mu,
        road_friction=mu_road,
        t_design=t_design,
        notes=lay.notes,
        title=lay.title,
        description=lay.description,
    )


def _place_paths(lay: Layout, t_design: float) -> list[PathSpec] | None:
    """Both reference paths trimmed so that each vehicle is at its design-contact arc length at
    ``t_design``; None if the contact has no solution or a start falls outside the lead-in."""
    m = lay.meeting
    moving = VehicleMotion.from_specs(lay.refs[m.moving].spec(), lay.speeds[m.moving]).path
    sol = design_meeting(moving, m.moving_point, lay.refs[1 - m.moving], m.line_point, m.s_range)
    if sol is None:
        return None
    s_design = sol if m.moving == 0 else sol[::-1]
    paths = []
    for ref, s_des, spd in zip(lay.refs, s_design, lay.speeds, strict=True):
        d = float(VehicleMotion.from_specs(ref.spec(), spd).distance_at(t_design))
        s0 = s_des - d
        if not 0.0 <= s0 < LEAD_IN:
            return None
        paths.append(ref.trimmed(s0))
    return paths


SCP_OBSTRUCTION_TEXT = {
    "parked": "Two parked vehicles block",
    "building": "A corner building blocks",
    "parked+building": "Two parked vehicles and a corner building block",
}


def scp_layout(
    slot: Slot, rng: Generator, veh: list[VehicleEntry], t_design: float, mu_road: float
) -> Layout:
    """Straight crossing paths (Euro NCAP CCCscp): vehicle 2 crosses from the right (nearside) or
    the left (farside); either vehicle's front strikes the other's side."""
    angle = float(rng.choice([90.0, 90.0, 90.0, 75.0, 80.0, 100.0, 105.0]))
    alpha = rad(angle)
    # target heading: nearside target comes from the ego's right (moves to +y), farside from the left
    h2 = alpha if slot.variant == "nearside" else alpha - math.pi
    grid = [20, 30, 40, 50, 60]
    v1 = float(rng.choice(grid + [70]))
    v2 = float(rng.choice(grid + [70]))
    kinds = ["constant", "constant", "late_brake", "accelerate"]
    kind1, kind2 = str(rng.choice(kinds)), str(rng.choice(kinds))
    speed1 = speed_profile(rng, kind1, v1, t_design, mu_road)
    speed2 = speed_profile(rng, kind2, v2, t_design, mu_road)
    ego_striker = bool(rng.random() < 0.7)
    # where on the struck side: Euro NCAP uses about 1/4 of its length behind its front
    frac = float(rng.uniform(0.1, 0.75))
    lat = float(rng.uniform(-0.35, 0.35))

    # lanes: ego eastbound at y = -1.75; target in its right-hand lane of the crossing road
    refs = (
        straight_ref(np.array([0.0, -LANE / 2.0]), 0.0, 0.0),
        straight_ref(-_left(h2) * (LANE / 2.0), h2, 0.0),
    )
    headings = (0.0, h2)
    # one set-up for both directions of the strike: the striker's front meets the struck side
    k = 0 if ego_striker else 1  # index of the striker
    striker, struck = veh[k].vehicle, veh[1 - k].vehicle
    # struck side: the side of the struck vehicle that faces where the striker comes from
    side = 1.0 if (_left(headings[1 - k]) @ _dir(headings[k] + math.pi)) > 0 else -1.0
    meeting = Meeting(
        moving=k,
        moving_point=(striker.cog_to_front, lat * striker.width),
        line_point=(struck.cog_to_front - frac * struck.length, side * struck.width / 2.0),
        s_range=(LEAD_IN - 30.0, LEAD_IN + 30.0),
    )
    how = (
        f"vehicle {k + 1}'s front ({lat:+.2f} of its width off centre) strikes vehicle {2 - k}'s "
        f"side {frac:.2f} of its length behind its front"
    )

    obstructed = slot.obstruction != "none"
    side_txt = (
        "from the right (nearside)" if slot.variant == "nearside" else "from the left (farside)"
    )
    title = f"Straight crossing paths, {angle:.0f} deg, target {side_txt}" + (
        ", sight obstructed" if obstructed else ""
    )
    desc = (
        f"Vehicle 1 ({veh[0].vehicle.name}) goes straight east at {v1:.0f} km/h ({kind1}); vehicle 2 "
        f"({veh[1].vehicle.name}) crosses {side_txt} at {v2:.0f} km/h ({kind2}) on a road at {angle:.0f} deg. "
        f"Designed contact: {how}."
        + (
            f" {SCP_OBSTRUCTION_TEXT[slot.obstruction]} the view between the approaches."
            if obstructed
            else ""
        )
    )
    notes = {
        "geometry": "Euro NCAP CCCscp (rating code 2026 / public OpenSCENARIO encoding): lane width 3.5 m, 90 deg crossing (plus skewed variants), 8 m kerb corners (23 m intersection), nearside/farside approach",
        "speeds": f"Euro NCAP CCCscp speed grid 20-60 km/h in 10 km/h steps (70 extended): {v1:.0f} and {v2:.0f} km/h before the profile phases",
        "impact_location": "Euro NCAP CCCscp synchronises the ego front centre on the target side about 1/4 of its length behind its front; here varied (fraction and lateral offset drawn)",
    }
    if obstructed:
        notes["occluders"] = (
            "Euro NCAP CCCscp obstructed variant: parked vehicles 4.418 x 1.82 m and 4.316 x 1.79 m; their placement (parking strip beside the target's arm) is ours"
        )
    return Layout(
        refs=refs,
        speeds=(speed1, speed2),
        meeting=meeting,
        crossing_heading=alpha,
        title=title,
        description=desc,
        notes=notes,
        occluders=partial(scp_occluders, slot.obstruction, h2) if obstructed else None,
    )


def scp_occluders(kind: str, h2: float, rng: Generator) -> list[Occluder]:
    """Sight obstructions in the quadrant between vehicle 1's approach (from -x) and vehicle 2's
    approach (heading ``h2``): the two Euro NCAP parked obstruction vehicles in a parking strip
    beside vehicle 2's arm just past the kerb corner, and/or a corner building whose walls are set
    back 1.5-4 m from the kerbs (rounded concentrically with the 8 m kerb corner)."""
    ua = np.array([-1.0, 0.0])  # vehicle 1's arm, pointing away from the junction
    ub = -_dir(h2)  # vehicle 2's arm
    na = np.array([0.0, 1.0 if ub[1] > 0 else -1.0])  # main-road kerb normal towards the quadrant
    nb = _left(h2) * (1.0 if (_left(h2) @ ua) > 0 else -1.0)  # crossing-road kerb normal
    p = _line_intersection(na * LANE, ua, nb * LANE, ub)  # kerb corner
    theta = math.acos(float(np.clip(ua @ ub, -1.0, 1.0)))
    tangent = CORNER_RADIUS / math.tan(theta / 2.0)  # kerb corner to the arc's tangent points
    out: list[Occluder] = []
    parked = "parked" in kind
    if parked:
        along = float(p @ ub) + tangent + float(rng.uniform(0.3, 1.5))
        for j, (length, width) in enumerate(OBSTRUCTION_VEHICLES):
            c = ub * (along + length / 2.0) + nb * (LANE + 0.3 + width / 2.0)
            out.append(
                Occluder(
                    name=f"parked vehicle {j + 1} ({length} x {width} m)",
                    kind="parked_vehicle",
                    polygon=_rect(c, h2, length, width),
                )
            )
            along += length + float(rng.uniform(0.8, 1.5))
    if "building" in kind:
        # the road area (both carriageways and the rounded corner), grown by the setback
        setback = float(rng.uniform(2.6, 4.0) if parked else rng.uniform(1.5, 4.0))
        far = 200.0
        main = shapely.Polygon([(-far, -LANE), (far, -LANE), (far, LANE), (-far, LANE)])
        d2 = _dir(h2)
        n2 = _left(h2)
        cross = shapely.Polygon(
            [
                tuple(-far * d2 - LANE * n2),
                tuple(far * d2 - LANE * n2),
                tuple(far * d2 + LANE * n2),
                tuple(-far * d2 + LANE * n2),
            ]
        )
        corner = shapely.Polygon([tuple(p), *[tuple(q) for q in _fillet(p, ua, ub, CORNER_RADIUS)]])
        road = shapely.union_all([main, cross, corner.buffer(0)])
        block = shapely.Polygon(
            [tuple(p), tuple(p + 30.0 * ua), tuple(p + 30.0 * ua + 30.0 * ub), tuple(p + 30.0 * ub)]
        )
        building = block.difference(road.buffer(setback, quad_segs=4))
        if isinstance(building, shapely.MultiPolygon):
            building = max(building.geoms, key=lambda g: g.area)
        building = shapely.simplify(building, 0.05)
        pts = [
            (round(float(x), 4), round(float(y), 4)) for x, y in list(building.exterior.coords)[:-1]
        ]
        if _signed_area(pts) < 0:
            pts = pts[::-1]
        out.append(
            Occluder(
                name=f"corner building ({setback:.1f} m from the kerbs)",
                kind="building",
                polygon=pts,
            )
        )
    return out


def _signed_area(pts) -> float:
    a = 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        a += x0 * y1 - x1 * y0
    return 0.5 * a


def tap_layout(
    slot: Slot, rng: Generator, veh: list[VehicleEntry], t_design: float, mu_road: float
) -> Layout:
    """Turn across path (Euro NCAP CCFtap): vehicle 1 turns left across the path of the oncoming
    vehicle 2; front to either side, or front to front."""
    v_turn = int(rng.choice(list(TAP_TURNS)))
    v_tgt = float(rng.choice([30, 45, 60, 45, 60, 80]))
    ref1, _ = tap_ref(v_turn)
    # ego: constant turning speed, or slowing from 30-40 km/h for the turn
    if rng.random() < 0.5:
        speed1 = SpeedSpec(initial=float(kmh_to_ms(v_turn)), phases=[])
        kind1 = f"constant {v_turn} km/h"
    else:
        v_app = float(rng.choice([30, 35, 40]))
        speed1 = speed_profile(rng, "slow_to", v_app, t_design, mu_road, v_to_kmh=v_turn)
        kind1 = f"slowing from {v_app:.0f} to {v_turn} km/h"
    kind2 = str(rng.choice(["constant", "constant", "late_brake"]))
    speed2 = speed_profile(rng, kind2, v_tgt, t_design, mu_road)
    ref2 = straight_ref(np.array([0.0, LANE / 2.0]), math.pi, 0.0)
    a, b = veh[0].vehicle, veh[1].vehicle
    mode = str(rng.choice(["ego_front_to_side", "target_front_to_side", "front_to_front"]))
    frac = float(rng.uniform(0.1, 0.6))
    lat = float(rng.uniform(-0.35, 0.35))
    # the searched (moving) point is always on vehicle 1: only its path curves
    if mode == "ego_front_to_side":
        moving_point = (a.cog_to_front, lat * a.width)
        # the target's left side faces south
        line_point = (b.cog_to_front - frac * b.length, b.width / 2.0)
        how = f"the turning vehicle 1's front strikes vehicle 2's left side {frac:.2f} of its length behind its front"
    elif mode == "front_to_front":
        moving_point = (a.cog_to_front, lat * a.width)
        line_point = (b.cog_to_front, float(rng.uniform(0.0, 0.45)) * b.width)
        how = "the turning vehicle 1's front meets vehicle 2's front, offset towards vehicle 2's left front corner"
    else:
        # the straight-going vehicle 2's front strikes the right side of the turning vehicle 1
        moving_point = (a.cog_to_front - frac * a.length, -a.width / 2.0)
        line_point = (b.cog_to_front, lat * b.width)
        how = f"vehicle 2's front strikes the turning vehicle 1's right side {frac:.2f} of its length behind its front"

    title = f"Turn across path: vehicle 1 turns left at {v_turn} km/h, oncoming vehicle 2 at {v_tgt:.0f} km/h"
    desc = (
        f"Vehicle 1 ({a.name}, {kind1}) turns left from the eastbound lane across the path of the oncoming "
        f"vehicle 2 ({b.name}, {v_tgt:.0f} km/h, {kind2}). Designed contact: {how}."
    )
    r2, clo, arc = TAP_TURNS[v_turn]
    notes = {
        "geometry": f"Euro NCAP CCFtap (rating code 2026 / public OpenSCENARIO encoding): ego turn clothoid from R1 = 1500 m, arc R2 = {r2} m for {v_turn} km/h, clothoid angle {clo} deg, arc angle {arc} deg (pairing within the published ranges is ours), lane width 3.5 m, corner radius 8 m",
        "speeds": f"Euro NCAP CCFtap: ego 10/15/20 km/h, target 30/45/60 km/h (80 extended); here ego {v_turn} km/h in the turn, target {v_tgt:.0f} km/h before its profile phases",
        "impact_location": "Euro NCAP synchronises the impact assuming the ego hits the target at about 45 deg; here the contact points are drawn (front-to-side either way, or front-to-front)",
    }
    return Layout(
        refs=(ref1, ref2),
        speeds=(speed1, speed2),
        meeting=Meeting(0, moving_point, line_point, (LEAD_IN, LEAD_IN + 30.0)),
        crossing_heading=math.pi / 2.0,
        title=title,
        description=desc,
        notes=notes,
    )


LAYOUTS: dict[str, FamilyLayout] = {"scp": scp_layout, "tap": tap_layout}
"""The family layouts :func:`draft_case` dispatches on (``Slot.family``)."""


def _plain(case: Case) -> Case:
    """The same case with numpy scalars turned into Python floats (what a file load gives)."""

    def hook(o):
        if isinstance(o, np.floating | np.integer):
            return o.item()
        raise TypeError(type(o))

    return msgspec.convert(msgspec.to_builtins(case, enc_hook=hook), Case)


def build_case(slot: Slot, cat: dict[str, VehicleEntry], max_draws: int = 600) -> tuple[Case, int]:
    """Draw until the computed class matches the slot; returns (case, number of draws)."""
    rng = np.random.default_rng([SEED, slot.index])
    for draw in range(1, max_draws + 1):
        draft = draft_case(slot, rng, cat)
        if draft is None:
            continue
        vehicles = [v.vehicle for v in draft.vehicles]
        motions = [
            VehicleMotion.from_specs(p, s) for p, s in zip(draft.paths, draft.speeds, strict=True)
        ]
        cfg = collision_from_motion(vehicles, motions, draft.t_design + 0.5, PENETRATION)
        if cfg is None:
            continue
        t_fc, states = cfg
        if t_fc < 5.05:
            continue
        o1, o2 = (
            outline_world(v.length, v.width, v.cog_to_front, *s.position, s.heading)
            for v, s in zip(vehicles, states, strict=True)
        )
        geo = geometric_contact(o1, o2)
        if not geo.contact or geo.overlap_area <= 0.0:
            continue
        assert geo.poi is not None and geo.contact_plane_angle is not None
        if slot.rule == "manual":
            # a synthetic stand-in for a hand placement: 0.1-0.6 m from the geometric POI, plane
            # turned by up to 8 deg (the paper's manual POIs were on average 0.21-0.26 m from the
            # rule's); labelled SYNTHETIC in the case file, it measures nothing about the rule
            r = float(rng.uniform(0.1, 0.6))
            phi = float(rng.uniform(-math.pi, math.pi))
            poi = (
                round(geo.poi[0] + r * math.cos(phi), 4),
                round(geo.poi[1] + r * math.sin(phi), 4),
            )
            if not 0.1 <= math.hypot(poi[0] - geo.poi[0], poi[1] - geo.poi[1]) <= 0.6:
                continue
            cpa = round(
                float(wrap_angle(geo.contact_plane_angle + rad(float(rng.uniform(-8.0, 8.0))))), 5
            )
            contact = Contact(rule="manual", poi=poi, contact_plane_angle=cpa)
        else:
            contact = Contact(rule="geometric")
        collision = Collision(
            time=t_fc + PENETRATION,
            first_contact_time=t_fc,
            penetration_time=PENETRATION,
            restitution=draft.restitution,
            friction=draft.friction,
            road_friction=draft.road_friction,
            contact=contact,
            vehicles=states,
        )
        provenance = {
            "nature": "Synthetic reconstruction generated by crashviz.case.generate from public scenario geometry; not a real accident record",
            "generator": f"crashviz.case.generate seed {SEED}, slot {slot.index}, accepted draw {draw}",
            "vehicles[0]": draft.vehicles[0].source,
            "vehicles[1]": draft.vehicles[1].source,
            **draft.notes,
            "restitution": "about 0.1 in medium/high speed vehicle collisions (SAE 931842); 0.09-0.15 in 35+35 mph oblique tests; drawn Normal(0.1, 0.03) on [0.05, 0.2]",
            "friction": "inter-vehicle friction drawn on [0.2, 0.75]; frontal-oblique tests needed a tangential/normal impulse ratio of 0.40-0.51 to stop sliding, so lower values slide",
            "road_friction": "drawn on [0.65, 0.9] (PC-Crash real-crash study, J. Adv. Transp. 2021, 4430730: Normal(0.65, 0.1) on [0.3, 0.9])",
            "collision": "first contact by bisection on the pre-crash motion (crashviz.model.contact.first_contact_time), then 30 ms penetration at constant velocity and yaw rate (crashviz.model.contact.advance_pose)",
            "contact": (
                "SYNTHETIC manual POI and contact plane, not a reconstructionist's placement: the geometric rule's result moved by 0.1-0.6 m in a random direction and turned by up to 8 deg, kept when it gives this slot's impact type (it may lie outside the overlap)"
                if slot.rule == "manual"
                else "the reconstruction used the geometric rule (centroid of the overlap, plane through the outline crossings)"
            ),
        }
        case = Case(
            id=slot.case_id,
            title=draft.title,
            description=draft.description,
            family=slot.family,  # type: ignore[arg-type]
            provenance=provenance,
            vehicles=vehicles,
            collision=collision,
            precrash=[
                Precrash(path=p, speed=s) for p, s in zip(draft.paths, draft.speeds, strict=True)
            ],
            occluders=draft.occluders,
            road=draft.road,
        )
        case = _plain(case)
        res = case_impact(case)
        if res.separating or res.sliding != slot.sliding:
            continue
        if max(res.delta_v_abs) < MIN_DELTA_V:
            continue
        if validate_case(case):
            continue
        return case, draw
    raise RuntimeError(f"slot {slot.index} ({slot.case_id}): no matching case in {max_draws} draws")


# --------------------------------------------------------------------------------------------
# The library
# --------------------------------------------------------------------------------------------


def library_slots() -> list[Slot]:
    """32 slots in the proportions of the paper's Table 1 (full 20 / sliding 12; geometric
    9 full + 7 sliding, manual 11 full + 5 sliding): turn across path 14, crossing paths 18."""
    spec: list[tuple[str, str, str, str, bool]] = []
    # turn across path: 7 sliding (4 geometric, 3 manual), 7 full (3 geometric, 4 manual)
    spec += [("tap", "", "none", "geometric", True)] * 4 + [("tap", "", "none", "manual", True)] * 3
    spec += [("tap", "", "none", "geometric", False)] * 3 + [
        ("tap", "", "none", "manual", False)
    ] * 4
    # crossing paths: 5 sliding (3 geometric, 2 manual), 13 full (6 geometric, 7 manual)
    spec += [
        ("scp", "farside", "parked+building", "manual", True),  # the default case
        ("scp", "nearside", "building", "manual", True),
        ("scp", "nearside", "none", "geometric", True),
        ("scp", "farside", "none", "geometric", True),
        ("scp", "nearside", "parked", "geometric", True),
    ]
    spec += [
        ("scp", "nearside", "none", "geometric", False),
        ("scp", "nearside", "none", "manual", False),
        ("scp", "nearside", "none", "manual", False),
        ("scp", "nearside", "parked", "geometric", False),
        ("scp", "nearside", "parked", "manual", False),
        ("scp", "nearside", "building", "geometric", False),
        ("scp", "farside", "none", "geometric", False),
        ("scp", "farside", "none", "manual", False),
        ("scp", "farside", "none", "manual", False),
        ("scp", "farside", "parked", "geometric", False),
        ("scp", "farside", "parked", "manual", False),
        ("scp", "farside", "building", "geometric", False),
        ("scp", "farside", "parked+building", "manual", False),
    ]
    return [Slot(i, *s) for i, s in enumerate(spec)]


def _inside_convex(point, poly) -> bool:
    """Whether a point lies in (or on) a convex polygon of either orientation."""
    p = np.asarray(poly, dtype=float)
    if len(p) < 3:
        return False
    e = np.roll(p, -1, axis=0) - p
    r = np.asarray(point, dtype=float) - p
    cross = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
    return bool(np.all(cross >= -1e-9) or np.all(cross <= 1e-9))


def with_rest(case: Case, slot_index: int) -> Case:
    """``case`` with SYNTHETIC rest poses: the baseline forward simulation
    (:func:`crashviz.sim.simulate.simulate`, the case's own settings, default contact mode) at the
    case's stated speeds, each vehicle's rest pose plus Gaussian noise (:data:`REST_NOISE_M`
    per coordinate, :data:`REST_NOISE_DEG` on the heading) from a generator seeded with the
    library seed and the slot. A vehicle still moving at the run-out limit records none."""
    res = simulate(case, "baseline")
    if res.runout is None:
        raise RuntimeError(f"{case.id}: the baseline does not collide, so it has no rest poses")
    rng = np.random.default_rng([SEED, slot_index, 1])
    noise = rng.normal(0.0, 1.0, size=(2, 3)) * [REST_NOISE_M, REST_NOISE_M, rad(REST_NOISE_DEG)]
    vehicles = []
    recorded = []
    for i, cv in enumerate(case.collision.vehicles):
        if not res.runout.at_rest[i]:
            vehicles.append(cv)
            continue
        x, y, h = (float(a) for a in res.rest[i] + noise[i])
        rest = RestPose(position=(x, y), heading=float(wrap_angle(h)))
        vehicles.append(msgspec.structs.replace(cv, rest=rest))
        recorded.append(i + 1)
    if not recorded:
        raise RuntimeError(f"{case.id}: no vehicle comes to rest within the run-out limit")
    missing = [i + 1 for i in range(2) if i + 1 not in recorded]
    provenance = dict(case.provenance)
    provenance["rest"] = (
        "SYNTHETIC rest poses, not measured at a scene: the rest poses of crashviz's own baseline "
        "simulation (crashviz.sim.simulate, the case's settings, contact mode auto) at the stated "
        f"speeds, plus Gaussian noise of {REST_NOISE_M:g} m per coordinate and "
        f"{REST_NOISE_DEG:g} deg on the heading (seed {SEED}, slot {slot_index}); written by "
        "crashviz.case.generate"
        + (
            f"; vehicle {missing[0]} was still moving at the run-out limit and records none"
            if missing
            else ""
        )
    )
    col = msgspec.structs.replace(case.collision, vehicles=vehicles)
    return msgspec.structs.replace(case, collision=col, provenance=provenance)


def _header(case: Case, draws: int) -> str:
    c = case.collision
    v = [math.hypot(*cv.velocity) for cv in c.vehicles]
    lines = [
        f"# {case.id}: {case.title}",
        "# Synthetic reconstruction generated by `python -m crashviz.case.generate` (do not edit by hand:",
        "# regenerate). Built from public scenario geometry (see cases/README.md); not a real accident.",
        "# Units: m, s, kg, rad, m/s. Angles counter-clockwise from +x (east); junction centre at the origin.",
        f"# First contact at t = {c.first_contact_time:.3f} s; speeds then {ms_to_kmh(v[0]):.1f} and "
        f"{ms_to_kmh(v[1]):.1f} km/h; headings {deg(c.vehicles[0].heading):.1f} and {deg(c.vehicles[1].heading):.1f} deg.",
    ]
    if c.contact.rule == "manual":
        lines.append(
            "# Contact: a SYNTHETIC 'manual' POI/plane (the geometric rule's, randomly perturbed), not a hand reconstruction."
        )
    if any(cv.rest is not None for cv in c.vehicles):
        lines.append(
            f"# Rest poses: SYNTHETIC, simulated by crashviz (baseline at the stated speeds) plus Gaussian noise {REST_NOISE_M:g} m / {REST_NOISE_DEG:g} deg; not measured."
        )
    lines.append("")
    return "\n".join(lines)


def generate(out_dir: FsPath | None = None) -> dict[str, str]:
    """All library files as {file name: text} (the cases and their README)."""
    cat = vehicle_catalogue()
    files: dict[str, str] = {}
    rows = []
    for slot in library_slots():
        case, draws = build_case(slot, cat)
        if case.id in REST_CASES:
            case = with_rest(case, slot.index)
        files[f"{case.id}.toml"] = _header(case, draws) + dumps_case(case, "toml")
        rows.append((case, draws))
    ids = [c.id for c, _ in rows]
    if not set(REST_CASES) <= set(ids):
        raise RuntimeError(f"REST_CASES {sorted(set(REST_CASES) - set(ids))} not in the library")
    if DEFAULT_CASE_ID not in ids:
        raise RuntimeError(f"DEFAULT_CASE_ID {DEFAULT_CASE_ID!r} is not in the generated library")
    cases = [c for c, _ in rows]
    files["README.md"] = library_readme(cases, summary_rows(cases), cat)
    return files


def library_readme(cases: list[Case], rows: list[dict], cat: dict[str, VehicleEntry]) -> str:
    """cases/README.md: how the library was built, its sources, and the computed mix."""
    table = format_mix(mix_table(rows))
    by_id = {r["id"]: r for r in rows}
    manual = [r["poi_distance_m"] for r in rows if r["poi_distance_m"] is not None]
    rest_list = ", ".join(
        "`{}` ({})".format(
            c.id,
            "vehicles 1 and 2"
            if all(cv.rest is not None for cv in c.collision.vehicles)
            else f"vehicle {next(i + 1 for i, cv in enumerate(c.collision.vehicles) if cv.rest)}",
        )
        for c in cases
        if any(cv.rest is not None for cv in c.collision.vehicles)
    )
    lines = [
        README_HEAD.format(
            seed=SEED,
            n=len(cases),
            table=table,
            default=DEFAULT_CASE_ID,
            rest_list=rest_list,
            noise_m=REST_NOISE_M,
            noise_deg=REST_NOISE_DEG,
            tolerances=f"{POSITION_TOL * 100:g} cm, {HEADING_TOL_DEG:g} deg",
        )
    ]
    outside, flipped = [], []
    for c in cases:
        if c.collision.contact.rule != "manual":
            continue
        geo = geometric_contact(*collision_outlines(c))
        assert c.collision.contact.poi is not None  # manual contacts carry their POI
        if not _inside_convex(c.collision.contact.poi, geo.overlap):
            outside.append(c.id)
        if bool(case_impact(c).sliding) != bool(case_impact(c, rule="geometric").sliding):
            flipped.append(c.id)
    lines.append(
        f"Manual POIs lie {min(manual):.2f}-{max(manual):.2f} m from the geometric rule's POI "
        f"(mean {np.mean(manual):.2f} m). {len(outside)} of the {len(manual)} lie outside the "
        f"overlap of the outlines; in {len(flipped)} ({', '.join(f'`{i}`' for i in flipped) or 'none'}) "
        "the perturbation changes the impact type from the rule's."
    )
    lines.append("")
    lines.append("## Vehicles")
    lines.append("")
    lines.append(
        "| key | name | mass kg | yaw inertia kg m^2 | L x W m | wheelbase m | cog_to_front m | source / estimate |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    for key, e in cat.items():
        v = e.vehicle
        lines.append(
            f"| {key} | {v.name} | {v.mass:g} | {v.yaw_inertia:g} | {v.length:g} x {v.width:g} | {v.wheelbase:g} | {v.cog_to_front:g} | {e.source} |"
        )
    lines.append("")
    lines.append("## Cases")
    lines.append("")
    lines.append(
        "| case | family | obstructed | rule | impact (computed) | speeds at contact km/h | delta-v km/h | mu | title |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        r = by_id[c.id]
        lines.append(
            f"| [{c.id}]({c.id}.toml) | {c.family} | {'yes' if r['obstructed'] else 'no'} | {r['rule']} | "
            f"{'sliding' if r['sliding'] else 'full'} | {r['impact_speed_kmh'][0]:.0f} / {r['impact_speed_kmh'][1]:.0f} | "
            f"{r['delta_v_kmh'][0]:.1f} / {r['delta_v_kmh'][1]:.1f} | {r['friction']:.2f} | {c.title} |"
        )
    lines.append("")
    return "\n".join(lines)


README_HEAD = """# The crashviz junction case library

**These cases are synthetic reconstructions, not real accident records.** The paper's 32 cases
come from a private in-depth database (CEDATU); crashviz cannot ship those, so this library rebuilds
the *kind* of case the paper studied (two-vehicle junction collisions, reconstructed with a
collision configuration, pre-crash motion and a POI/contact plane) from public scenario geometry,
public vehicle data and seeded random draws. Every file is generated by
`python -m crashviz.case.generate` (seed {seed}; `--check` verifies that the committed files are what the
generator produces) and every number in a case has its source in the case's `[provenance]` table.

{n} cases. Full vs sliding below is **computed** with the impact model (`crashviz.model.impact.impact`)
on each case's own POI and contact plane (`crashviz cases --summary` recomputes it):

```
{table}
```

The paper's Table 1 has full 20 / sliding 12; geometric rule 9 full + 7 sliding, manual POI
11 full + 5 sliding. The generator asks for exactly these proportions slot by slot and keeps
drawing each slot's parameters (seeded) until the computed class matches; the accepted draw is
recorded in each case's provenance (`generator`).

## How a case is built

1. Road frame: junction centre at the origin, main road along +x (east), right-hand traffic, one
   3.5 m lane per direction (Euro NCAP lane width), kerb corners of 8 m radius (Euro NCAP CCFtap
   corner radius; with the 7 m carriageway this gives the 23 m CCCscp intersection length).
   Vehicle 1 always approaches on the main road heading east (y = -1.75 m).
2. Paths of the CoG: straight lanes, and for the turning vehicle the Euro NCAP CCFtap turn (see
   below); speed profiles of constant, accelerating and braking phases (:mod:`crashviz.sim.motion`).
3. A *design contact* (which point of the striking vehicle meets which point of the struck one)
   fixes where both vehicles are at a design time of 5.8-7.5 s; each path's start is placed so
   that its speed profile brings the vehicle there at that time.
4. First contact is found on the pre-crash motion exactly as the forward simulation finds it:
   overlap test on a 5 ms grid, then bisection with `crashviz.model.contact.first_contact_time`
   (outlines from `crashviz.model.vehicle.outline_world`). Both poses are then advanced by the
   penetration time of 30 ms (paper) with `crashviz.model.contact.advance_pose` at the CoG velocities
   and yaw rates of first contact. The file stores that configuration, `first_contact_time` and
   `time = first_contact_time + 0.03`. `crashviz validate` re-checks that the pre-crash motion
   reaches the stored configuration ({tolerances}) and that the outlines first touch at
   `first_contact_time`.
5. Contact rule: `geometric` (the reconstruction used the paper's rule: centroid of the overlap,
   plane through the outline crossings) or `manual`. **The library's manual POIs are synthetic:**
   no reconstructionist placed them. Each is the rule's POI moved by 0.1-0.6 m in a random
   direction with the plane turned by up to 8 deg (sized after the paper's manual POIs, 0.21-0.26
   m from the rule's on average), kept when it gives the slot's impact type. A "manual vs
   geometric" comparison on this library (the study's `sensitivity`, the report's scatter)
   therefore measures this perturbation rule, not the error of the geometric rule that the
   paper's Fig. 6 measures against real reconstructions; the study's `poi_uncertainty` (POIs
   drawn over the whole overlap) is the honest measure of how much the POI choice matters.
6. Impact parameters: restitution Normal(0.1, 0.03) on [0.05, 0.2] (about 0.1 in medium and high
   speed vehicle collisions, SAE 931842; 0.09-0.15 in 35+35 mph oblique tests); inter-vehicle
   friction uniform on [0.2, 0.75] (frontal-oblique tests needed a tangential/normal impulse ratio
   of 0.40-0.51 to stop sliding, so lower values let oblique impacts slide); road friction uniform
   on [0.65, 0.9] (PC-Crash real-crash study, J. Adv. Transp. 2021, 4430730, Table 4:
   Normal(0.65, 0.1) on [0.3, 0.9]).

Every path continues at least 60 m beyond the collision (and straight beyond its end), and every
speed profile holds its last speed after its last phase, so a forward simulation in which a
vehicle passes through the junction still has a path.

## Rest poses (synthetic)

Four cases record rest poses (`[[collision.vehicles]] rest = {{position, heading}}`) so that
`crashviz fit <id>` works out of the box: {rest_list}. **These rest poses were not measured at a
scene.** The generator simulates each case's baseline with crashviz itself
(`crashviz.sim.simulate.simulate`, the case's own settings, contact mode `auto`) at the case's
stated speeds, takes each vehicle's rest pose and adds Gaussian noise of {noise_m:g} m per
coordinate and {noise_deg:g} deg on the heading (seeded with the library seed and the slot, so
the noise is fixed). A vehicle still moving at the run-out limit records no rest pose. The
case's `[provenance]` `rest` entry and a comment at the top of its file say so. A fit to them
checks that crashviz's fit recovers crashviz's own speeds; it says nothing about real
rest positions. Whenever the run-out model changes, regenerate the library
(`python -m crashviz.case.generate`) so that the rest poses follow it.

## Families

**tap: turn across path (Euro NCAP CCFtap).** Vehicle 1 turns left from the eastbound lane into
the northbound lane across the path of the oncoming vehicle 2 (westbound, y = +1.75 m). The turn
is the protocol's: clothoid from R1 = 1500 m to the arc radius R2 = 9 / 11.75 / 14.75 m for
10 / 15 / 20 km/h, the arc, and the mirror clothoid; the protocol gives the clothoid angle as
20.6-21.8 deg and the arc angle as 46.4-48.8 deg, which we pair in order (10 km/h: 20.6 + 48.8 +
20.6 = 90 deg; 15 km/h: 21.2 / 47.6; 20 km/h: 21.8 / 46.4). Turning speed 10-20 km/h (constant,
or slowing from 30-40 km/h before the turn); oncoming speed 30 / 45 / 60 km/h (80 extended),
constant or with late braking. Contact: the turning vehicle's front into the oncoming vehicle's
left side, the oncoming vehicle's front into the turning vehicle's right side, or front to front
(the protocol synchronises the impact assuming the ego hits the target at about 45 deg).

**scp: straight crossing paths (Euro NCAP CCCscp), nearside and farside.** Vehicle 2 crosses from
the right (nearside) or from the left (farside) on a road at 90 deg (or skewed 75-105 deg). Speeds
from the protocol grid 20-60 km/h in 10 km/h steps (70 extended), with constant, accelerating or
late-braking profiles (brake onset 0.3-1.0 s before the design time at 0.4-0.7 g, limited by the
road friction; real drivers braked at 0.52 g on average with onset at TTC 1.1-1.4 s, SAE
2011-01-0576). Contact: the striking front (with a lateral offset) on the struck side at a drawn
fraction of its length behind its front (the protocol uses about 1/4). *Obstructed* cases put
sight obstructions in the quadrant between the two approaches: the protocol's two parked
obstruction vehicles (4.418 x 1.82 m and 4.316 x 1.79 m) in a parking strip beside vehicle 2's
arm just past the kerb corner, a corner building whose walls stand 1.5-4 m from the kerbs
(rounded with the kerb corner), or both; their placement is ours. They hide each vehicle from the
other's sensor until late, the closer to the kerb the later.

## Vehicles and estimates

From `sources/vehicles.csv` (a copy of the public vehicle table: SAE 2006-01-0908 data as
transcribed in the public pycrash repository, IIHS test CF11002, CommonRoad vehicle model 2, NHTSA
test 7292). Where a row lacks a value the generator estimates it from the rows that have it:
cog_to_front = CoG-to-front-axle + front overhang with the overhang the mean fraction of
(length - wheelbase); CoG-to-front-axle the mean fraction of the wheelbase; yaw inertia
k m (L^2 + W^2) / 12 with k the mean ratio of measured inertias to a uniform rectangle's. A compact
car of the Euro NCAP target's size (4.023 x 1.712 m) gets its mass from the passenger cars' mean
mass per footprint. The table below lists every value and its basis.

## The default case

`{default}` (what `crashviz view` opens without an argument): a straight-crossing farside case
with the two parked obstruction vehicles and a corner building, a (synthetic) manual POI that
differs from the geometric rule, and a *sliding* impact. It shows everything at once: the sensor's view is blocked until late, the CMS has
little time, and the impact is the kind whose delta-v depends most on the POI and contact plane
(paper: up to 27 km/h for a 45 cm change in sliding impacts), so dragging the POI in the explorer
moves the result visibly.

## Editing

The files are plain TOML (units: m, s, kg, rad, m/s; schema in docs/cases.md). Edit the generator
and regenerate rather than editing a generated file; a hand-written case can live anywhere and is
checked with `crashviz validate FILE`.

"""


FLOAT_TOLERANCE = 1e-9
"""Relative (and absolute, in SI units) tolerance of :func:`same_file` for numbers in a case."""


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if not isinstance(a, int | float) or not isinstance(b, int | float):
            return False
        return math.isclose(a, b, rel_tol=FLOAT_TOLERANCE, abs_tol=FLOAT_TOLERANCE)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def same_file(name: str, committed: str, generated: str) -> bool:
    """Whether a committed library file is what the generator produces.

    Text files must match exactly. A case file (TOML) must match in every comment line, key and
    string exactly and in every number to :data:`FLOAT_TOLERANCE`: the generator's floating-point
    results can differ in the last digits between CPUs (vectorised sums in numpy and numba follow
    the instruction set), about 1e-13 m here, and that is not a different library.
    """
    if committed == generated:
        return True
    if not name.endswith(".toml"):
        return False

    def comments(text: str) -> list[str]:
        return [ln for ln in text.splitlines() if ln.startswith("#")]

    if comments(committed) != comments(generated):
        return False
    try:
        a = msgspec.toml.decode(committed.encode())
        b = msgspec.toml.decode(generated.encode())
    except msgspec.DecodeError:
        return False
    return _same_value(a, b)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m crashviz.case.generate", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "--out",
        type=FsPath,
        default=None,
        help="output folder (default: cases/ of the source tree)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="compare with the folder instead of writing (exit 1 if different)",
    )
    args = p.parse_args(argv)
    # the library is written into (or checked against) the source tree's cases/, never into an
    # installed package
    out = args.out or require_source_tree("python -m crashviz.case.generate") / "cases"
    files = generate()
    if args.check:
        diff = [
            n
            for n, t in files.items()
            if not (out / n).is_file() or not same_file(n, (out / n).read_text(encoding="utf-8"), t)
        ]
        for n in diff:
            sys.stderr.write(f"differs: {out / n}\n")
        return 1 if diff else 0
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*.toml"):
        if stale.name not in files:
            stale.unlink()
    for n, t in files.items():
        (out / n).write_text(t, encoding="utf-8")
    sys.stderr.write(f"wrote {len(files)} files to {out}\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
