"""Effectivity and sensitivity studies over many cases, systems and parameter variants.

:func:`run_study` is the whole pipeline behind ``crashviz study``: load cases, expand the sweep
into run specs, execute them (resumably, locally or on Dask), compute the metrics and write
``summary.json``, ``runs.csv``, ``runs.jsonl``, the figures and ``report.html``.

Submodules: :mod:`.metrics` (pure functions over the run table), :mod:`.executor` (run specs,
streaming, resuming, pools), :mod:`.sweep` (sweep files), :mod:`.runs` (the row of one run),
:mod:`.simulation` (adapter to the forward simulation and the case variations).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from crashviz import systems
from crashviz.case import case_files
from crashviz.casetools import CaseError, load_case
from crashviz.study.executor import RunSpec, StudyError, execute, read_rows, write_atomic
from crashviz.study.metrics import (
    BOOTSTRAP_RESAMPLES,
    SYSTEMS,
    bootstrap_ci95,
    clearance_table,
    effectivity,
    pair_situations,
    sensitivity,
    sensitivity_points,
)
from crashviz.study.runs import make_specs, run_spec
from crashviz.study.simulation import nominal_parameters
from crashviz.study.sweep import NOMINAL, Variant, load_sweep
from crashviz.study.uncertainty import DEFAULT_PLANE_RANGE_DEG, DEFAULT_SAMPLES, poi_uncertainty

__all__ = [
    "RunSpec",
    "StudyError",
    "build_summary",
    "load_study_cases",
    "run_study",
    "write_runs_csv",
]

ReportWriter = Callable[[Path, dict[str, Any], list[dict[str, Any]], list[Any]], Any]
"""Writes a study's figures and report (``out_dir, summary, rows, cases``)."""

FIRST_COLUMNS = ("key", "variant", "case_id", "family", "system", "error")


def load_study_cases(paths: Sequence[str | Path]) -> list[Any]:
    """Cases of files and folders (folders: every *.toml / *.json inside), validated, sorted by id.

    Raises :class:`StudyError` listing every invalid file's problems, or a duplicate id.
    """
    files = case_files(paths)
    if not files:
        raise StudyError(f"{', '.join(map(str, paths))}: no case files (*.toml, *.json) found")
    cases: list[Any] = []
    problems: list[str] = []
    seen: dict[str, Path] = {}
    for f in files:
        if not Path(f).exists():
            problems.append(f"{f}: no such file or folder")
            continue
        try:
            c = load_case(f)
        except CaseError as exc:
            problems.extend(exc.messages)
            continue
        if c.id in seen:
            problems.append(f"{f}: id: {c.id!r} is also the id of {seen[c.id]}")
            continue
        seen[c.id] = f
        cases.append(c)
    if problems:
        raise StudyError("\n".join(problems))
    return sorted(cases, key=lambda c: c.id)


def _clean(x: Any) -> Any:
    """NaN -> None recursively, so summary.json is strict JSON."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def _effectivity_block(
    rows: Sequence[Mapping[str, Any]],
    systems_: Sequence[str] = SYSTEMS,
    clearance_margin: float = 0.0,
) -> dict[str, Any]:
    sits = pair_situations(rows, systems=systems_, clearance_margin=clearance_margin)
    return effectivity(sits, clearance_margin=clearance_margin).to_dict()


def _family_systems(study_systems: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """The active systems of a study grouped by family (``cms``: cms-1, cms-2), in order."""
    out: dict[str, tuple[str, ...]] = {}
    for fam in systems.families(list(study_systems)):
        out[fam] = tuple(n for n in study_systems if systems.get(n).family == fam)
    return out


def build_summary(
    rows: Sequence[Mapping[str, Any]],
    cases: Sequence[Any],
    variants: Sequence[Variant] = (NOMINAL,),
    study_systems: Sequence[str] = systems.DEFAULT_STUDY,
    *,
    clearance_margin: float = 0.0,
    poi_samples: int = DEFAULT_SAMPLES,
    poi_plane_range_deg: float = DEFAULT_PLANE_RANGE_DEG,
    bootstrap: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> dict[str, Any]:
    """The summary.json document (the contract keys plus details) from the run table.

    ``effectivity`` is over the first system family of ``study_systems`` (the paper's CMS by
    default); with more than one family, ``effectivity_by_family`` has the same block for each.
    ``effectivity.ci95`` holds accident-level bootstrap intervals (``bootstrap`` resamples,
    ``seed``); ``clearance`` lists every avoided situation's closest approach, and runs closer
    than ``clearance_margin`` [m] count as collisions; ``poi_uncertainty`` is
    :func:`crashviz.study.uncertainty.poi_uncertainty` over the cases (``poi_samples`` draws
    per case, planes within +-``poi_plane_range_deg``, ``seed``).
    """
    # Group once: a sweep of V variants then costs O(rows), not O(V x rows).
    by_variant: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_variant.setdefault(str(r.get("variant")), []).append(r)
    fams = _family_systems(study_systems)
    headline = next(iter(fams.values()), SYSTEMS)
    nominal_rows = by_variant.get(NOMINAL.name, [])
    nominal = _effectivity_block(nominal_rows, headline, clearance_margin)
    nominal_sits = pair_situations(
        nominal_rows, systems=headline, clearance_margin=clearance_margin
    )
    nominal["ci95"] = bootstrap_ci95(nominal_sits, resamples=bootstrap, seed=seed)
    sens = sensitivity(sensitivity_points(rows))
    failed = [r for r in rows if r.get("error")]
    summary: dict[str, Any] = {
        "cases": len(cases),
        "situations": nominal["situations"],
        "runs": len(rows),
        "failed_runs": len(failed),
        "effectivity": nominal,
        "sensitivity": sens,
        "poi_uncertainty": poi_uncertainty(
            cases, samples=poi_samples, plane_range_deg=poi_plane_range_deg, seed=seed
        ),
        "clearance": {
            "margin_m": float(clearance_margin),
            "avoided": clearance_table(nominal_sits),
        },
        "parameters": nominal_parameters(),
        "definitions": {
            "situation": "one system run (CMS in vehicle 1 or in vehicle 2) of one case, paired with the case's baseline",
            "collisions": "situations whose baseline collides (the accidents the system must handle)",
            "delta_v_of_situation": "mean of the two vehicles' delta-v magnitudes (both vehicles counted equally)",
            "delta_v": "of the first impact (the effectivity numbers; the injury curves are fitted to it)",
            "delta_v_total": "magnitude of the vector sum of a vehicle's delta-v over all its impacts, secondary ones of the post-crash phase included (reported alongside)",
            "system_incl_avoided": "avoided situations count as 0 km/h",
            "reduction_pct": "100 * (1 - system_incl_avoided / baseline)",
            "sensitivity": "the library's manual POIs are SYNTHETIC: the geometric rule's POI moved 0.1-0.6 m in a random direction and its plane turned by up to 8 deg (crashviz.casegen); manual-vs-rule deviations therefore measure that perturbation, not a reconstruction error (poi_uncertainty is the measure of the rule's sensitivity)",
            "sensitivity_split": "by the impact type of the case's own (manual) POI/CP (full or sliding)",
            "near_miss": "a system run without contact whose outlines came closer than clearance.margin_m: counted as a collision with delta-v 0 (not avoided)",
            "ci95": "percentile bootstrap over accidents (cases whose baseline collides, each with all its situations), resampled with replacement",
            "per_accident": "accidents = cases whose baseline collides; avoided by the system in each vehicle, in either, in both",
            "casualties": "expected MAIS3+ occupants, one occupant per vehicle, summed over situations; avoided = 0",
            "separating_remaining": "remaining contacts without impulse (grazes): delta-v 0, counted as contacts, not avoided",
        },
    }
    summary["systems"] = list(study_systems)
    if len(fams) > 1:
        summary["effectivity_by_family"] = {
            fam: _effectivity_block(nominal_rows, names, clearance_margin)
            for fam, names in fams.items()
        }
    if failed:
        summary["errors"] = sorted({f"{r['key']}: {r['error']}" for r in failed})[:50]
    sweep = [v for v in variants if v.name != NOMINAL.name]
    if sweep:
        summary["sweep"] = [
            {
                "variant": v.name,
                "params": dict(v.params),
                "effectivity": {
                    k: val
                    for k, val in _effectivity_block(
                        by_variant.get(v.name, []), headline, clearance_margin
                    ).items()
                    if k
                    in (
                        "situations",
                        "collisions",
                        "avoided",
                        "remaining",
                        "sliding_remaining",
                        "mean_delta_v_kmh",
                        "reduction_pct",
                        "mean_delta_v_total_kmh",
                        "reduction_total_pct",
                        "casualties",
                        "near_miss_remaining",
                    )
                },
            }
            for v in sweep
        ]
    return _clean(summary)


def write_runs_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """The run table as CSV (atomically): fixed first columns, then the rest alphabetically."""
    cols = list(FIRST_COLUMNS)
    extra = sorted({k for r in rows for k in r} - set(cols))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols + extra, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols + extra})
    write_atomic(path, buf.getvalue())


def run_study(
    case_paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    sweep: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    report: ReportWriter | None = None,
    pool: Any = None,
    study_systems: Sequence[str] = systems.DEFAULT_STUDY,
    clearance_margin: float = 0.0,
    poi_samples: int = DEFAULT_SAMPLES,
    bootstrap: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> dict[str, Any]:
    """Run the study and write its outputs to ``out_dir``; returns the summary.

    ``report`` writes the figures and report.html (:func:`crashviz.report.write_report`; the
    report layer sits above the study, so the caller passes it in). Rerunning into the same
    ``out_dir`` resumes: runs already in ``runs.jsonl`` are not redone.
    """
    out = Path(out_dir)
    cases = load_study_cases(case_paths)
    variants = [NOMINAL, *(load_sweep(sweep) if sweep else [])]
    specs = make_specs(cases, variants, study_systems)
    rows = execute(
        specs,
        {c.id: c for c in cases},
        out / "runs.jsonl",
        runner=run_spec,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        pool=pool,
    )
    summary = build_summary(
        rows,
        cases,
        variants,
        study_systems,
        clearance_margin=clearance_margin,
        poi_samples=poi_samples,
        bootstrap=bootstrap,
        seed=seed,
    )
    write_runs_csv(out / "runs.csv", rows)
    if report is not None:
        report(out, summary, rows, cases)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def load_runs(out_dir: str | Path) -> list[dict[str, Any]]:
    """Rows of a study's ``runs.jsonl`` (for notebooks and the app)."""
    return list(read_rows(Path(out_dir) / "runs.jsonl").values())
