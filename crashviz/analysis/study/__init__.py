"""Effectivity and sensitivity studies over many cases, systems and parameter variants.

:func:`run_study` is the whole pipeline behind ``crashviz study``: load cases, expand the sweep
into run specs, execute them (resumably, locally or on Dask), compute the metrics and write
``summary.json``, the run store (``runs.parquet/``, or ``runs.jsonl``), on request ``runs.csv`` /
``runs.jsonl``, the figures and ``report.html``. The summary is computed from the store without
loading it whole (:func:`summary_from_store`).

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

from crashviz.analysis.study.executor import RunSpec, StudyError, execute, write_atomic
from crashviz.analysis.study.metrics import (
    BOOTSTRAP_RESAMPLES,
    SITUATION_COLUMNS,
    SYSTEMS,
    bootstrap_ci95,
    clearance_table,
    effectivity,
    pair_situations,
    sensitivity,
    sensitivity_points,
)
from crashviz.analysis.study.runs import make_specs, run_spec, run_specs
from crashviz.analysis.study.simulation import nominal_parameters
from crashviz.analysis.study.store import JsonlStore, Store, open_store, rows_by_key, write_jsonl
from crashviz.analysis.study.sweep import NOMINAL, Variant, load_sweep
from crashviz.analysis.study.uncertainty import (
    DEFAULT_PLANE_RANGE_DEG,
    DEFAULT_SAMPLES,
    poi_uncertainty,
)
from crashviz.case.schema import case_files
from crashviz.case.tools import CaseError, load_case
from crashviz.sim import systems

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
    :func:`crashviz.analysis.study.uncertainty.poi_uncertainty` over the cases (``poi_samples`` draws
    per case, planes within +-``poi_plane_range_deg``, ``seed``).
    """
    # Group once: a sweep of V variants then costs O(rows), not O(V x rows).
    by_variant: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_variant.setdefault(str(r.get("variant")), []).append(r)
    headline = _headline(study_systems)
    sweep = {
        v.name: _effectivity_block(by_variant.get(v.name, []), headline, clearance_margin)
        for v in variants
        if v.name != NOMINAL.name
    }
    return _summary(
        by_variant.get(NOMINAL.name, []),
        len(rows),
        [r for r in rows if r.get("error")],
        sweep,
        cases,
        variants,
        study_systems,
        clearance_margin=clearance_margin,
        poi_samples=poi_samples,
        poi_plane_range_deg=poi_plane_range_deg,
        bootstrap=bootstrap,
        seed=seed,
    )


def _headline(study_systems: Sequence[str]) -> tuple[str, ...]:
    return next(iter(_family_systems(study_systems).values()), SYSTEMS)


SWEEP_KEYS = (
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
"""The effectivity keys each sweep variant reports in ``summary.json``."""


def _summary(
    nominal_rows: Sequence[Mapping[str, Any]],
    n_runs: int,
    failed: Sequence[Mapping[str, Any]],
    sweep_effectivity: Mapping[str, Mapping[str, Any]],
    cases: Sequence[Any],
    variants: Sequence[Variant],
    study_systems: Sequence[str],
    *,
    clearance_margin: float,
    poi_samples: int,
    poi_plane_range_deg: float,
    bootstrap: int,
    seed: int,
) -> dict[str, Any]:
    """The summary from the nominal rows (and the sensitivity rows, which are nominal), the run
    and failure counts and each sweep variant's effectivity block."""
    fams = _family_systems(study_systems)
    headline = _headline(study_systems)
    nominal = _effectivity_block(nominal_rows, headline, clearance_margin)
    nominal_sits = pair_situations(
        nominal_rows, systems=headline, clearance_margin=clearance_margin
    )
    nominal["ci95"] = bootstrap_ci95(nominal_sits, resamples=bootstrap, seed=seed)
    sens = sensitivity(sensitivity_points(nominal_rows))
    summary: dict[str, Any] = {
        "cases": len(cases),
        "situations": nominal["situations"],
        "runs": n_runs,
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
            "delta_v_total": "magnitude of the vector sum of a vehicle's delta-v over every impulse it exchanged: its impacts, the secondary ones of the post-crash phase, and the persistent-contact impulses (reported alongside)",
            "system_incl_avoided": "avoided situations count as 0 km/h",
            "reduction_pct": "100 * (1 - system_incl_avoided / baseline)",
            "sensitivity": "the library's manual POIs are SYNTHETIC: the geometric rule's POI moved 0.1-0.6 m in a random direction and its plane turned by up to 8 deg (crashviz.case.generate); manual-vs-rule deviations therefore measure that perturbation, not a reconstruction error (poi_uncertainty is the measure of the rule's sensitivity)",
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
                    k: val for k, val in sweep_effectivity[v.name].items() if k in SWEEP_KEYS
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


SUMMARY_VARIANT_BLOCK = 256
"""Sweep variants read from the Parquet store per scan when building the summary."""


def summary_from_store(
    store: Store,
    specs: Sequence[RunSpec],
    cases: Sequence[Any],
    variants: Sequence[Variant] = (NOMINAL,),
    study_systems: Sequence[str] = systems.DEFAULT_STUDY,
    **options: Any,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary (:func:`build_summary`'s) and the nominal rows (what the report draws),
    computed from a run store without loading it whole: one projected scan for the run and
    failure counts, then the nominal rows, then the sweep variants a block of
    :data:`SUMMARY_VARIANT_BLOCK` at a time. Rows of keys not in ``specs`` (an edited case, an
    older crashviz) are ignored. A JSON-lines store is small by nature: it is read whole."""
    if isinstance(store, JsonlStore):
        have = rows_by_key(store, [s.key for s in specs])
        rows = [have[s.key] for s in specs if s.key in have]
        summary = build_summary(rows, cases, variants, study_systems, **options)
        return summary, [r for r in rows if r.get("variant") == NOMINAL.name]
    import pyarrow as pa
    import pyarrow.dataset as ds

    # one flag per spec instead of a set of the stored keys' strings (a million keys read back
    # from the store would be a second million strings in memory)
    index: dict[str, int] = {}
    for spec in specs:
        index.setdefault(spec.key, len(index))
    seen = bytearray(len(index))
    n_runs = 0
    failed: list[dict[str, Any]] = []
    for b in store.batches(["key", "error"]):
        names = b.schema.names
        ks = b.column(names.index("key")).to_pylist()
        errs = b.column(names.index("error")).to_pylist() if "error" in names else [None] * len(ks)
        for k, e in zip(ks, errs, strict=True):
            i = index.get(k)
            if i is not None and not seen[i]:
                seen[i] = 1
                n_runs += 1
                if e:
                    failed.append({"key": k, "error": e})
    del seen

    def rows_of(
        names: Sequence[str], columns: Sequence[str] | None = None
    ) -> dict[str, list[dict[str, Any]]]:
        where = ds.field("variant").isin(pa.array(list(names), type=pa.string()))
        out: dict[str, list[dict[str, Any]]] = {}
        for r in store.rows(where, columns):
            if r["key"] in index:
                out.setdefault(r["variant"], []).append(r)
        return out

    nominal_rows = rows_of([NOMINAL.name]).get(NOMINAL.name, [])
    margin = float(options.get("clearance_margin", 0.0))
    headline = _headline(study_systems)
    names = [v.name for v in variants if v.name != NOMINAL.name]
    sweep: dict[str, Any] = {}
    for i in range(0, len(names), SUMMARY_VARIANT_BLOCK):
        block = names[i : i + SUMMARY_VARIANT_BLOCK]
        got = rows_of(block, SITUATION_COLUMNS)  # the sweep needs only what pairing reads
        for name in block:
            sweep[name] = _effectivity_block(got.get(name, []), headline, margin)
    summary = _summary(
        nominal_rows,
        n_runs,
        failed,
        sweep,
        cases,
        variants,
        study_systems,
        clearance_margin=margin,
        poi_samples=int(options.get("poi_samples", DEFAULT_SAMPLES)),
        poi_plane_range_deg=float(options.get("poi_plane_range_deg", DEFAULT_PLANE_RANGE_DEG)),
        bootstrap=int(options.get("bootstrap", BOOTSTRAP_RESAMPLES)),
        seed=int(options.get("seed", 0)),
    )
    return summary, nominal_rows


def run_study(
    case_paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    sweep: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | str = True,
    report: ReportWriter | None = None,
    pool: Any = None,
    study_systems: Sequence[str] = systems.DEFAULT_STUDY,
    clearance_margin: float = 0.0,
    poi_samples: int = DEFAULT_SAMPLES,
    bootstrap: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    store: str = "parquet",
    tables: Sequence[str] = (),
    store_options: Mapping[str, Any] | None = None,
    contact: str = "auto",
) -> dict[str, Any]:
    """Run the study and write its outputs to ``out_dir``; returns the summary.

    ``contact``: the contact mode of every simulated run (:func:`crashviz.sim.simulate.
    choose_contact`; ``auto``, ``case`` or ``rule``). Other than ``auto`` it becomes a
    parameter of each run (column ``p_contact``, and part of the run's key).

    ``store``: where runs stream, ``"parquet"`` (``runs.parquet/``, the default) or ``"jsonl"``
    (``runs.jsonl``). ``tables``: extra copies of the run table written at the end, in spec
    order, for small studies: ``"csv"`` (``runs.csv``), ``"jsonl"`` (``runs.jsonl``, when the
    store is Parquet). ``report`` writes the figures and report.html
    (:func:`crashviz.analysis.report.write_report`; the report layer sits above the study, so the caller
    passes it in). Rerunning into the same ``out_dir`` resumes: runs already in the store are
    not redone.
    """
    if store not in STORES:
        raise StudyError(f"store: must be one of {', '.join(STORES)}, got {store!r}")
    for t in tables:
        if t not in ("csv", "jsonl"):
            raise StudyError(f"tables: must be csv or jsonl, got {t!r}")
    out = Path(out_dir)
    cases = load_study_cases(case_paths)
    variants = [NOMINAL, *(load_sweep(sweep) if sweep else [])]
    if contact not in ("auto", "case", "rule"):
        raise StudyError(f"contact: must be auto, case or rule, got {contact!r}")
    specs = make_specs(cases, variants, study_systems, contact=contact)
    runs_path = out / STORES[store]
    execute(
        specs,
        {c.id: c for c in cases},
        runs_path,
        runner=run_spec,
        batch=run_specs,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        pool=pool,
        collect=False,
        store_options=store_options,
    )
    st = open_store(runs_path)
    summary, nominal_rows = summary_from_store(
        st,
        specs,
        cases,
        variants,
        study_systems,
        clearance_margin=clearance_margin,
        poi_samples=poi_samples,
        bootstrap=bootstrap,
        seed=seed,
    )
    if tables:
        have = rows_by_key(st, [s.key for s in specs])
        rows = [have[s.key] for s in specs if s.key in have]
        if "csv" in tables:
            write_runs_csv(out / "runs.csv", rows)
        if "jsonl" in tables and store != "jsonl":
            write_jsonl(out / "runs.jsonl", rows)
        del rows, have
    if report is not None:
        report(out, summary, nominal_rows, cases)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


STORES = {"parquet": "runs.parquet", "jsonl": "runs.jsonl"}
"""Run stores of a study by name, and their file (folder) in the output folder."""


def load_runs(out_dir: str | Path) -> list[dict[str, Any]]:
    """Rows of a study's run store, ``runs.parquet`` or ``runs.jsonl`` (for notebooks and the
    app; the whole table in memory)."""
    out = Path(out_dir)
    for name in STORES.values():
        if (out / name).exists():
            return open_store(out / name).rows()
    raise StudyError(f"{out}: no run store ({', '.join(STORES.values())})")
