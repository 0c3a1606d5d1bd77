"""Study benchmarks: the whole library study and sweep throughput.

* ``library_study_s``: wall time [s] of the library study -- every case x (baseline, CMS in
  vehicle 1, CMS in vehicle 2) plus the sensitivity runs, streamed to a fresh ``runs.jsonl``,
  metrics and ``summary.json`` -- on a warm pool of all cores (the pool is created once, as in a
  long-lived service or a sweep; pool start-up is reported separately). Target: <= 2 s on 2 cores.
* ``library_study_serial_s``: the same in one process (no pool).
* ``library_study_report_s``: figures and report.html for that study (matplotlib).
* ``poi_uncertainty_s``: the summary's POI uncertainty alone (1000 draws per library case
  through the batch impact kernel; part of ``library_study_s``). Target: well under 1 s.
* ``bootstrap_ci_s``: the summary's bootstrap intervals alone (2000 resamples of the accidents).
* ``pool_startup_s``: creating the process pool and running one trivial task on each worker.
* ``sweep_sims_per_s``: forward simulations per second in a sweep of a system assessment over
  the library (random CMS and sensor parameters: TTC threshold, deceleration, latency, ray
  count; 64 variants x 32 cases x 3 systems = 6144 runs), batched (:mod:`crashviz.sim.batch`), pool
  of all cores, end to end: tasks, rows streamed to a fresh Parquet store, store closed. Every
  variant drives the case's own motion, so the batch shares the pre-crash frames, the baseline
  and the sensor geometry. Target: >= 2000 /s on 2 cores. ``sweep_system_sims_per_s`` is the
  same figure under its earlier name.
* ``sweep_single_sims_per_s``: the same sweep one simulation per call (the path before the
  batched simulation), same pool and store; ``sweep_batch_ratio`` = batched / one at a time,
  measured in the same run.
* ``sweep_varied_sims_per_s`` (and ``_single_``, ``_batch_ratio``): a sweep with a case
  variation (speed scaling, with TTC threshold, deceleration and ray count; 16 variants, 1536
  runs): every variant drives its own motion, so only the three systems of one variant share
  work. This was ``sweep_sims_per_s`` before the system-assessment sweep took the name.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from crashviz.analysis.report import write_report
from crashviz.analysis.study import build_summary, load_study_cases, run_study
from crashviz.analysis.study.executor import execute, write_atomic
from crashviz.analysis.study.metrics import bootstrap_ci95, pair_situations
from crashviz.analysis.study.runs import make_specs, run_spec, run_specs
from crashviz.analysis.study.sweep import NOMINAL, parse_sweep
from crashviz.analysis.study.uncertainty import poi_uncertainty
from crashviz.benchmarks import BenchError, median_time
from crashviz.case.schema import library_dir


def _noop(x: int) -> int:
    return x


def run(quick: bool = False) -> dict[str, float]:
    lib = library_dir()
    try:
        cases = load_study_cases([lib])
    except Exception as exc:  # noqa: BLE001 - any failure means nothing can be measured
        raise BenchError(f"study: the case library in {lib} does not load: {exc}") from exc
    by = {c.id: c for c in cases}
    workers = os.cpu_count() or 1
    specs = make_specs(cases)
    repeats = 3 if quick else 7
    out: dict[str, float] = {
        "study_library_cases": float(len(cases)),
        "study_library_runs": float(len(specs)),
    }

    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(max_workers=workers)
    list(pool.map(_noop, range(workers)))
    out["pool_startup_s"] = time.perf_counter() - t0

    with tempfile.TemporaryDirectory() as tmp, pool:
        n = [0]

        def study(p=pool) -> None:
            n[0] += 1
            d = Path(tmp) / f"lib{n[0]}"
            rows = execute(
                specs, by, d / "runs.jsonl", runner=run_spec, pool=p, workers=1, progress=False
            )
            assert rows is not None  # collected (the default)
            summary = build_summary(rows, cases)
            write_atomic(d / "summary.json", json.dumps(summary))

        out["library_study_s"] = median_time(study, repeats=repeats)
        out["poi_uncertainty_s"] = median_time(lambda: poi_uncertainty(cases), repeats=repeats)
        done = execute(
            specs, by, Path(tmp) / "ci" / "runs.jsonl", runner=run_spec, pool=pool, workers=1,
            progress=False,
        )  # fmt: skip
        assert done is not None
        rows = list(done)
        sits = pair_situations([r for r in rows if r.get("variant") == NOMINAL.name])
        out["bootstrap_ci_s"] = median_time(lambda: bootstrap_ci95(sits), repeats=repeats)
        out["library_study_serial_s"] = median_time(
            lambda: study(None), repeats=max(1, repeats // 2)
        )

        def report() -> None:
            n[0] += 1
            run_study(
                [lib], Path(tmp) / f"rep{n[0]}", pool=pool, progress=False, report=write_report
            )

        t_full = median_time(report, repeats=max(1, repeats // 2))
        out["library_study_report_s"] = max(0.0, t_full - out["library_study_s"])

        def sweep_specs_of(parameters: dict, samples: int) -> list:
            variants = parse_sweep(
                {"mode": "random", "samples": samples, "seed": 1, "parameters": parameters}
            )
            return [s for s in make_specs(cases, variants) if s.variant != NOMINAL.name]

        # a system assessment: CMS and sensor parameters, every variant on the case's own motion
        system_specs = sweep_specs_of(
            {
                "ttc_threshold": {"min": 1.0, "max": 2.5},
                "deceleration": {"min": 4.0, "max": 10.0},
                "latency": {"min": 0.0, "max": 0.3},
                "rays": {"min": 30, "max": 145},
            },
            16 if quick else 64,
        )
        # with a case variation: every variant drives its own motion (only the systems of one
        # variant share it)
        varied_specs = sweep_specs_of(
            {
                "ttc_threshold": {"min": 1.0, "max": 2.5},
                "deceleration": {"min": 4.0, "max": 10.0},
                "rays": {"min": 30, "max": 145},
                "speed_scale": {"min": 0.9, "max": 1.1},
            },
            4 if quick else 16,
        )

        def sweep(specs_, batched: bool) -> None:
            # end to end: tasks on the pool, rows streamed to a fresh Parquet store, closed
            n[0] += 1
            execute(
                specs_,
                by,
                Path(tmp) / f"sw{n[0]}.parquet",
                runner=run_spec,
                batch=run_specs if batched else None,
                pool=pool,
                progress=False,
                collect=False,
            )

        # one untimed pass of each path: every worker has loaded its compiled kernels
        sweep(varied_specs, True)
        sweep(varied_specs, False)
        reps = 1 if quick else 3
        for key, specs_ in (("sweep", system_specs), ("sweep_varied", varied_specs)):

            def batched(s: list = specs_) -> None:
                sweep(s, True)

            def single(s: list = specs_) -> None:
                sweep(s, False)

            t_batch = median_time(batched, repeats=reps)
            t_single = median_time(single, repeats=max(1, reps - 1))
            out[f"{key}_runs"] = float(len(specs_))
            out[f"{key}_sims_per_s"] = len(specs_) / t_batch
            out[f"{key}_single_sims_per_s"] = len(specs_) / t_single
            out[f"{key}_batch_ratio"] = t_single / t_batch
        out["sweep_system_sims_per_s"] = out["sweep_sims_per_s"]
    return out
