"""Study metrics: pure functions over the per-run table (no I/O, no simulation).

The table is a sequence of row mappings as written to ``runs.jsonl`` (see
:mod:`crashviz.analysis.study.runs` for the columns). Speeds in rows are m/s; the metrics report km/h
(converted with :mod:`crashviz.core.units`) because that is how the paper states its results.

Definitions (docs/study.md explains them with the paper's numbers):

* A *situation* is one system run: a case (in one parameter variant) with the CMS in vehicle 1
  (``cms-1``) or in vehicle 2 (``cms-2``). Each case gives two situations, as in the paper ("two new
  situations for each real accident"). Each situation is paired with the baseline run of the same
  case and variant.
* ``collisions`` counts the situations whose paired baseline collides (the accidents the system is
  asked to handle; a case variation can make a baseline miss). ``avoided`` counts those of them in
  which the system run has no collision; ``remaining = collisions - avoided``; ``sliding_remaining``
  counts remaining collisions whose impact is a sliding one; ``separating_remaining`` those whose
  contact exchanges no impulse (a graze whose POI velocities already separate: delta-v 0, still a
  contact, so not avoided).
* *Delta-v of a situation* (``aggregate="mean"``, the default): the mean of the two vehicles'
  delta-v magnitudes, i.e. both vehicles counted with equal weight -- the mean over situations is
  then the mean over all vehicles. ``aggregate="max"`` uses the larger of the two (the more severely
  loaded vehicle). An avoided situation counts as 0 in ``system_incl_avoided`` and is left out of
  ``system_excl_avoided``; the baseline mean is over the same situations as the system means.
* ``reduction_pct = 100 * (1 - system_incl_avoided / baseline)``.
* The effectivity numbers use the delta-v of the *first* impact (the paper's measure, and the
  one the injury risk curves were fitted to). ``mean_delta_v_total_kmh`` and
  ``reduction_total_pct`` are the same over the total delta-v (the magnitude of the vector sum
  over every impact of a vehicle, secondary impacts of the post-crash phase included), reported
  alongside; ``multi_impact_remaining`` counts remaining collisions with more than one impact.
* ``clearance_margin`` [m] (``--clearance-margin``, default 0): a system run without contact whose
  outlines came closer than the margin is a *near miss* and counts as a collision with delta-v 0
  (``near_miss_remaining``): plain rectangles without mirrors or bumpers, and a reconstruction
  with its own uncertainty, cannot resolve millimetres, so an avoidance by less than the margin
  is not claimed. ``per_accident`` counts accidents (cases) rather than situations: avoided by the
  system in vehicle 1, in vehicle 2, in either, in both. ``ci95`` (:func:`bootstrap_ci95`) gives
  accident-level bootstrap intervals of the headline numbers.
* Sensitivity: per case with a manual POI/CP, the manual reconstruction and the geometric rule are
  applied to the same collision configuration. Per case and vehicle: the POI distance and
  ``|dv_manual - dv_geometric|``. The full/sliding split follows the *manual* reconstruction's
  impact type (the reference simulation), because that is the accident as reconstructed; the
  geometric rule may change the type, which is reported separately (``type_changed``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from crashviz.core.units import ms_to_kmh
from crashviz.model.injury import DEFAULT_CURVES, classify_impact, expected_casualties
from crashviz.sim import systems

SYSTEMS: tuple[str, ...] = tuple(n for n in systems.DEFAULT_STUDY if systems.get(n).active)
"""The system runs paired by default (the paper's CMS in vehicle 1 and 2); ``baseline`` is the
reconstructed accident without a system."""

Aggregate = Literal["mean", "max"]

Row = Mapping[str, Any]


def _f(x: Any) -> float:
    """Row value -> float, with None/missing as NaN."""
    return float("nan") if x is None else float(x)


def situation_delta_v(dv1, dv2, aggregate: Aggregate = "mean") -> np.ndarray:
    """Delta-v of situations [same unit as input] from the two vehicles' delta-v magnitudes."""
    a = np.asarray(dv1, dtype=float)
    b = np.asarray(dv2, dtype=float)
    if aggregate == "mean":
        return 0.5 * (a + b)
    if aggregate == "max":
        return np.maximum(a, b)
    raise ValueError(f"aggregate: must be 'mean' or 'max', got {aggregate!r}")


def ecdf(values) -> tuple[np.ndarray, np.ndarray]:
    """Empirical CDF: sorted values and the fraction of values <= each (steps of 1/n)."""
    v = np.sort(np.asarray(values, dtype=float))
    return v, np.arange(1, v.size + 1) / max(v.size, 1)


@dataclass(frozen=True)
class Situation:
    """One system run paired with its baseline (speeds in m/s)."""

    variant: str
    case_id: str
    family: str
    system: str
    baseline_collision: bool
    collision: bool
    sliding: bool
    separating: bool
    baseline_dv: tuple[float, float]
    dv: tuple[float, float]
    baseline_pdof: tuple[float, float]
    pdof: tuple[float, float]
    baseline_dv_total: tuple[float, float] = (float("nan"), float("nan"))
    dv_total: tuple[float, float] = (float("nan"), float("nan"))
    impacts: int = 0
    clearance: float = float("nan")
    near_miss: bool = False


SITUATION_COLUMNS = (
    "key", "variant", "case_id", "system", "error", "family", "collision", "sliding",
    "separating", "delta_v_1", "delta_v_2", "pdof_deg_1", "pdof_deg_2", "delta_v_total_1",
    "delta_v_total_2", "impacts", "min_clearance_m",
)  # fmt: skip
"""The run-table columns :func:`pair_situations` reads (a reader of a large store can project
on them)."""


def pair_situations(
    rows: Iterable[Row],
    *,
    variant: str | None = None,
    systems: Iterable[str] = SYSTEMS,
    clearance_margin: float = 0.0,
) -> list[Situation]:
    """Pair each row of ``systems`` with the baseline row of the same case and variant.

    Rows with an ``error`` and system rows without a baseline are skipped (a half-finished sweep
    still gives metrics over what is complete). ``variant`` selects one variant (None: all).
    A system run without contact whose outlines came closer than ``clearance_margin`` [m] is a
    *near miss*: it counts as a collision (not avoided) with delta-v 0, like a graze (rows
    without ``min_clearance_m``, written before it existed, are never near misses).
    """
    base: dict[tuple[str, str], Row] = {}
    runs: list[Row] = []
    wanted = set(systems)
    for r in rows:
        if r.get("error") or (variant is not None and r.get("variant") != variant):
            continue
        if r.get("system") == "baseline":
            base[(r["variant"], r["case_id"])] = r
        elif r.get("system") in wanted:
            runs.append(r)
    out = []
    for r in sorted(runs, key=lambda r: (r["variant"], r["case_id"], r["system"])):
        b = base.get((r["variant"], r["case_id"]))
        if b is None:
            continue
        hit = bool(r["collision"])
        clearance = _f(r.get("min_clearance_m")) if not hit else 0.0
        near = (not hit) and clearance < clearance_margin  # NaN (unknown) compares False
        out.append(
            Situation(
                variant=r["variant"],
                case_id=r["case_id"],
                family=str(r.get("family") or "other"),
                system=r["system"],
                baseline_collision=bool(b["collision"]),
                collision=hit,
                sliding=bool(r.get("sliding")) if hit else False,
                separating=bool(r.get("separating")) if hit else False,
                baseline_dv=(_f(b.get("delta_v_1")), _f(b.get("delta_v_2"))),
                dv=(_f(r.get("delta_v_1")), _f(r.get("delta_v_2"))) if hit else (0.0, 0.0),
                baseline_pdof=(_f(b.get("pdof_deg_1")), _f(b.get("pdof_deg_2"))),
                pdof=(_f(r.get("pdof_deg_1")), _f(r.get("pdof_deg_2"))),
                baseline_dv_total=_total(b),
                dv_total=_total(r) if hit else (0.0, 0.0),
                impacts=int(r.get("impacts") or 0) if hit else 0,
                clearance=clearance,
                near_miss=near,
            )
        )
    return out


def _total(r: Row) -> tuple[float, float]:
    """Total delta-v over all impacts of a row (rows written before the post-crash phase
    existed have none: the first impact's then, which was all there was)."""
    a, b = r.get("delta_v_total_1"), r.get("delta_v_total_2")
    if a is None and b is None:
        return (_f(r.get("delta_v_1")), _f(r.get("delta_v_2")))
    return (_f(a), _f(b))


@dataclass(frozen=True)
class Effectivity:
    """Effectivity metrics of one set of situations (speeds in km/h)."""

    situations: int
    collisions: int
    avoided: int
    remaining: int
    sliding_remaining: int
    separating_remaining: int
    mean_delta_v_kmh: dict[str, float]
    reduction_pct: float
    aggregate: str
    mean_delta_v_total_kmh: dict[str, float] = field(default_factory=dict)
    reduction_total_pct: float = float("nan")
    multi_impact_remaining: int = 0
    near_miss_remaining: int = 0
    clearance_margin_m: float = 0.0
    per_accident: dict[str, Any] = field(default_factory=dict)
    casualties: dict[str, dict[str, float]] = field(default_factory=dict)
    by_system: dict[str, dict[str, float]] = field(default_factory=dict)
    by_family: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _nanmean(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else float("nan")


def _core(sits: Sequence[Situation], aggregate: Aggregate) -> dict[str, Any]:
    sits = [s for s in sits if s.baseline_collision]
    n = len(sits)
    hit = np.array([s.collision or s.near_miss for s in sits], dtype=bool)
    bdv = np.array([s.baseline_dv for s in sits], dtype=float).reshape(-1, 2)
    sdv = np.array([s.dv for s in sits], dtype=float).reshape(-1, 2)
    base = situation_delta_v(bdv[:, 0], bdv[:, 1], aggregate)
    sysv = situation_delta_v(sdv[:, 0], sdv[:, 1], aggregate)
    sysv = np.where(hit, sysv, 0.0)
    b = ms_to_kmh(_nanmean(base))
    incl = ms_to_kmh(_nanmean(sysv))
    excl = ms_to_kmh(_nanmean(sysv[hit]))
    btot = np.array([s.baseline_dv_total for s in sits], dtype=float).reshape(-1, 2)
    stot = np.array([s.dv_total for s in sits], dtype=float).reshape(-1, 2)
    base_t = situation_delta_v(btot[:, 0], btot[:, 1], aggregate)
    sys_t = np.where(hit, situation_delta_v(stot[:, 0], stot[:, 1], aggregate), 0.0)
    bt = ms_to_kmh(_nanmean(base_t))
    incl_t = ms_to_kmh(_nanmean(sys_t))
    return {
        "mean_delta_v_total_kmh": {
            "baseline": bt,
            "system_incl_avoided": incl_t,
            "system_excl_avoided": ms_to_kmh(_nanmean(sys_t[hit])),
        },
        "reduction_total_pct": 100.0 * (1.0 - incl_t / bt) if bt > 0 else float("nan"),
        "multi_impact_remaining": int(sum(s.impacts > 1 for s in sits if s.collision)),
        "near_miss_remaining": int(sum(s.near_miss for s in sits)),
        "situations": n,
        "collisions": n,
        "avoided": int(n - hit.sum()),
        "remaining": int(hit.sum()),
        "sliding_remaining": int(sum(s.sliding for s in sits if s.collision)),
        "separating_remaining": int(sum(s.separating for s in sits if s.collision)),
        "mean_delta_v_kmh": {
            "baseline": b,
            "system_incl_avoided": incl,
            "system_excl_avoided": excl,
        },
        "reduction_pct": 100.0 * (1.0 - incl / b) if b > 0 else float("nan"),
    }


def effectivity(
    situations: Sequence[Situation],
    *,
    aggregate: Aggregate = "mean",
    curves: tuple[str, ...] = DEFAULT_CURVES,
    clearance_margin: float = 0.0,
) -> Effectivity:
    """Effectivity metrics of paired situations (see the module docstring for definitions).

    ``situations`` counts all given situations; the rest only those whose baseline collides.
    Expected MAIS3+ casualties (one occupant per vehicle) are per situation: the baseline value is
    the expected number of MAIS3+ occupants of the accident, the system value that of the system
    run (0 if avoided), both summed over the situations.
    """
    core = _core(situations, aggregate)
    valid = [s for s in situations if s.baseline_collision]
    bdv = np.array([s.baseline_dv for s in valid]).reshape(-1, 2)
    # a near miss is counted as a collision with delta-v 0: no injury risk to add
    sdv = np.array(
        [s.dv if s.collision else (0.0, 0.0) if s.near_miss else (np.nan, np.nan) for s in valid]
    ).reshape(-1, 2)
    btype = classify_impact(np.array([s.baseline_pdof for s in valid]).reshape(-1, 2))
    stype = classify_impact(np.array([s.pdof for s in valid]).reshape(-1, 2))
    cb = expected_casualties(bdv, btype, curves)
    cs = expected_casualties(sdv, stype, curves)
    casualties = {
        k: {
            "baseline": cb[k],
            "system": cs[k],
            "reduction_pct": 100.0 * (1.0 - cs[k] / cb[k]) if cb[k] > 0 else float("nan"),
        }
        for k in curves
    }
    by_system = {}
    for name in sorted({s.system for s in valid}):
        c = _core([s for s in valid if s.system == name], aggregate)
        by_system[name] = {
            "collisions": c["collisions"],
            "avoided": c["avoided"],
            "sliding_remaining": c["sliding_remaining"],
            "mean_delta_v_system_incl_avoided_kmh": c["mean_delta_v_kmh"]["system_incl_avoided"],
            "reduction_pct": c["reduction_pct"],
        }
    by_family = {}
    for fam in sorted({s.family for s in valid}):
        c = _core([s for s in valid if s.family == fam], aggregate)
        by_family[fam] = {
            "collisions": c["collisions"],
            "avoided": c["avoided"],
            "avoided_share": c["avoided"] / c["collisions"] if c["collisions"] else float("nan"),
        }
    return Effectivity(
        situations=len(situations),
        collisions=core["collisions"],
        avoided=core["avoided"],
        remaining=core["remaining"],
        sliding_remaining=core["sliding_remaining"],
        separating_remaining=core["separating_remaining"],
        mean_delta_v_kmh=core["mean_delta_v_kmh"],
        reduction_pct=core["reduction_pct"],
        aggregate=aggregate,
        mean_delta_v_total_kmh=core["mean_delta_v_total_kmh"],
        reduction_total_pct=core["reduction_total_pct"],
        multi_impact_remaining=core["multi_impact_remaining"],
        near_miss_remaining=core["near_miss_remaining"],
        clearance_margin_m=float(clearance_margin),
        per_accident=per_accident(situations),
        casualties=casualties,
        by_system=by_system,
        by_family=by_family,
    )


def _accidents(situations: Sequence[Situation]) -> dict[tuple[str, str], list[Situation]]:
    """Situations grouped by accident (variant, case) -- only accidents whose baseline collides."""
    out: dict[tuple[str, str], list[Situation]] = {}
    for s in situations:
        if s.baseline_collision:
            out.setdefault((s.variant, s.case_id), []).append(s)
    return out


def per_accident(situations: Sequence[Situation]) -> dict[str, Any]:
    """Counts per accident (a case whose baseline collides) rather than per situation.

    ``avoided_by``: per system, the accidents that system avoids; ``avoided_by_either``: those
    at least one of the systems avoids (e.g. the CMS in vehicle 1 or in vehicle 2);
    ``avoided_by_both``: those every one of them avoids; ``avoided_by_none``: the rest. A near
    miss (see :func:`pair_situations`) does not avoid.
    """
    acc = _accidents(situations)
    names = sorted({s.system for sits in acc.values() for s in sits})

    def avoided(s: Situation) -> bool:
        return not (s.collision or s.near_miss)

    by = {
        n: sum(any(s.system == n and avoided(s) for s in sits) for sits in acc.values())
        for n in names
    }
    either = sum(any(avoided(s) for s in sits) for sits in acc.values())
    both = sum(
        all(any(s.system == n and avoided(s) for s in sits) for n in names) for sits in acc.values()
    )
    return {
        "accidents": len(acc),
        "systems": names,
        "avoided_by": by,
        "avoided_by_either": either,
        "avoided_by_both": both,
        "avoided_by_none": len(acc) - either,
    }


BOOTSTRAP_RESAMPLES = 2000
"""Default number of bootstrap resamples for :func:`bootstrap_ci95`."""


def bootstrap_ci95(
    situations: Sequence[Situation],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    aggregate: Aggregate = "mean",
) -> dict[str, Any]:
    """Percentile-bootstrap 95 % intervals of the headline effectivity numbers.

    The resampling unit is the *accident* (a case whose baseline collides, with all its
    situations), not the situation: the two situations of one accident share the same crash and
    are not independent, so resampling situations would understate the spread. Each of
    ``resamples`` replicates draws as many accidents as there are, with replacement
    (``numpy.random.default_rng(seed)``), and recomputes the avoided share, the mean delta-v of
    the baseline and of the system (including and excluding avoided situations) and the reduction
    exactly as :func:`effectivity` does; the interval is the 2.5-97.5 % percentile range. Keys:
    ``avoided_share`` [0-1], ``mean_delta_v_kmh_baseline``,
    ``mean_delta_v_kmh_system_incl_avoided``, ``mean_delta_v_kmh_system_excl_avoided`` [km/h],
    ``reduction_pct``, each ``[lo, hi]`` (None without accidents), plus ``resamples``, ``seed``,
    ``unit`` and ``accidents``.
    """
    acc = list(_accidents(situations).values())
    k = len(acc)
    meta = {"resamples": int(resamples), "seed": int(seed), "unit": "accident", "accidents": k}
    keys = (
        "avoided_share",
        "mean_delta_v_kmh_baseline",
        "mean_delta_v_kmh_system_incl_avoided",
        "mean_delta_v_kmh_system_excl_avoided",
        "reduction_pct",
    )
    if k == 0 or resamples < 1:
        return {**{key: None for key in keys}, **meta}
    # per accident: situations, collisions remaining, and the delta-v sums of _core
    n = np.zeros(k)
    rem = np.zeros(k)
    base = np.zeros(k)
    sys_sum = np.zeros(k)
    for j, sits in enumerate(acc):
        for s in sits:
            hit = s.collision or s.near_miss
            n[j] += 1
            rem[j] += hit
            base[j] += float(situation_delta_v(*s.baseline_dv, aggregate))
            sys_sum[j] += float(situation_delta_v(*s.dv, aggregate)) if hit else 0.0
    rng = np.random.default_rng(seed)
    w = rng.multinomial(k, np.full(k, 1.0 / k), size=int(resamples)).astype(float)  # (B, K)
    with np.errstate(invalid="ignore", divide="ignore"):
        tot = w @ n
        stats = {
            "avoided_share": 1.0 - (w @ rem) / tot,
            "mean_delta_v_kmh_baseline": ms_to_kmh((w @ base) / tot),
            "mean_delta_v_kmh_system_incl_avoided": ms_to_kmh((w @ sys_sum) / tot),
            "mean_delta_v_kmh_system_excl_avoided": ms_to_kmh((w @ sys_sum) / (w @ rem)),
            "reduction_pct": 100.0 * (1.0 - (w @ sys_sum) / (w @ base)),
        }
    out: dict[str, Any] = {}
    for key, v in stats.items():
        v = v[np.isfinite(v)]
        out[key] = [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] if v.size else None
    return {**out, **meta}


def clearance_table(situations: Sequence[Situation]) -> list[dict[str, Any]]:
    """Every situation the system avoided or nearly avoided (a near miss), closest first:
    ``case_id``, ``system``, ``variant``, ``min_clearance_m`` (None if unknown) and
    ``near_miss`` (counted as a collision under the margin)."""
    out = [
        {
            "case_id": s.case_id,
            "system": s.system,
            "variant": s.variant,
            "min_clearance_m": s.clearance if np.isfinite(s.clearance) else None,
            "near_miss": s.near_miss,
        }
        for s in situations
        if s.baseline_collision and not s.collision
    ]
    return sorted(out, key=lambda r: (r["min_clearance_m"] is None, r["min_clearance_m"] or 0.0))


def delta_v_cdfs(situations: Sequence[Situation]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-vehicle delta-v [km/h] CDFs: ``baseline`` and ``system`` (avoided vehicles at 0).

    Only situations whose baseline collides; both vehicles of each situation are samples.
    """
    valid = [s for s in situations if s.baseline_collision]
    b = ms_to_kmh(np.array([s.baseline_dv for s in valid], dtype=float).ravel())
    y = ms_to_kmh(
        np.array([s.dv if s.collision else (0.0, 0.0) for s in valid], dtype=float).ravel()
    )
    return {"baseline": ecdf(b), "system": ecdf(y)}


# --- sensitivity ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensitivityPoint:
    """One case and vehicle of the sensitivity study (m, m/s)."""

    case_id: str
    vehicle: int
    impact: str  # "full" | "sliding": the manual reconstruction's impact type
    poi_distance_m: float
    delta_v_manual: float
    delta_v_geometric: float
    type_changed: bool

    @property
    def abs_dev(self) -> float:
        return abs(self.delta_v_manual - self.delta_v_geometric)


def sensitivity_points(rows: Iterable[Row]) -> list[SensitivityPoint]:
    """Points of the sensitivity rows (``system == "sensitivity"``) of the table, two per case."""
    pts = []
    for r in rows:
        if r.get("system") != "sensitivity" or r.get("error"):
            continue
        impact = "sliding" if r["sliding_manual"] else "full"
        changed = bool(r["sliding_manual"]) != bool(r["sliding_geometric"])
        for i in (1, 2):
            pts.append(
                SensitivityPoint(
                    case_id=r["case_id"],
                    vehicle=i,
                    impact=impact,
                    poi_distance_m=_f(r["poi_distance_m"]),
                    delta_v_manual=_f(r[f"delta_v_manual_{i}"]),
                    delta_v_geometric=_f(r[f"delta_v_geometric_{i}"]),
                    type_changed=changed,
                )
            )
    return sorted(pts, key=lambda p: (p.case_id, p.vehicle))


def sensitivity(points: Sequence[SensitivityPoint]) -> dict[str, dict[str, float]]:
    """Averages and maxima split full/sliding (km/h, m).

    ``cases``: cases in the split; ``mean_poi_distance_m``: mean over cases (one distance per
    case); ``mean_abs_delta_v_dev_kmh`` / ``max_abs_delta_v_dev_kmh``: over cases and both vehicles
    (the points of the paper's Fig. 6). Empty splits give 0 cases and NaN values.
    """
    out: dict[str, dict[str, float]] = {}
    for split in ("full", "sliding"):
        pts = [p for p in points if p.impact == split]
        cases = sorted({p.case_id for p in pts})
        dist = {p.case_id: p.poi_distance_m for p in pts}
        dev = ms_to_kmh(np.array([p.abs_dev for p in pts], dtype=float))
        out[split] = {
            "cases": len(cases),
            "mean_poi_distance_m": float(np.mean([dist[c] for c in cases]))
            if cases
            else float("nan"),
            "mean_abs_delta_v_dev_kmh": float(dev.mean()) if dev.size else float("nan"),
            "max_abs_delta_v_dev_kmh": float(dev.max()) if dev.size else float("nan"),
            "type_changed": len({p.case_id for p in pts if p.type_changed}),
        }
    return out
