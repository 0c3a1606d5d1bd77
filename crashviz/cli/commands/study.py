"""``crashviz study``: effectivity and sensitivity study over cases, systems and parameter sweeps."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from crashviz.sim.systems import DEFAULT_STUDY, parse_list
from crashviz.sim.systems import names as system_names

NAME = "study"
HELP = "effectivity + sensitivity study (and parameter sweeps) -> summary.json, runs.parquet, figures, report.html"
DESCRIPTION = """\
Run the paper's two studies on a set of cases and write the results to --out:

  effectivity: every case as baseline, with the CMS in vehicle 1 and with the CMS in vehicle 2
               (forward simulation; --contact picks the first impact's POI rule); avoided k of n, mean delta-v baseline vs
               system (incl./excl. avoided), reduction, sliding collisions, delta-v CDFs and
               expected MAIS3+ casualties under several injury-risk curves
  sensitivity: every case with a manual POI/CP, manual vs geometric rule (the layout of the
  paper's Fig. 6; the library's manual POIs are synthetic perturbations of the rule); the
  summary's poi_uncertainty measures how much the POI choice matters on every case

Outputs: summary.json, runs.parquet/ (streamed, one row per run; --store jsonl: runs.jsonl),
with --csv / --jsonl also runs.csv / runs.jsonl, figures/*.png|svg, report.html
(self-contained). Rerunning into the same --out resumes an interrupted study: runs already in
the store are not redone.

--sweep FILE (TOML or JSON) adds a grid or seeded random sample of CMS / sensor parameters and
case variations; each variant is a full effectivity study (format: docs/study.md).
--scheduler tcp://host:8786 runs on a Dask distributed cluster instead of local processes.

CASES are case files, folders of them, or ids of library cases; --library adds the whole shipped
library (32 synthetic junction cases).

Examples:  crashviz study --library --out results/
           crashviz study my_case.toml other/ 15_scp_farside_obstructed_slide_manual --out r/
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "cases",
        nargs="*",
        metavar="CASES",
        help="case files, folders of *.toml / *.json, or library case ids",
    )
    p.add_argument("--library", action="store_true", help="study the shipped case library")
    p.add_argument(
        "--systems",
        default=",".join(DEFAULT_STUDY),
        metavar="LIST",
        help=(
            f"comma-separated systems to run (known: {', '.join(system_names())}; default "
            f"{','.join(DEFAULT_STUDY)}, the paper's; the baseline is always run)"
        ),
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output folder (created; reused to resume)"
    )
    p.add_argument("--sweep", metavar="FILE", help="parameter sweep file (TOML or JSON)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask distributed scheduler address, e.g. tcp://127.0.0.1:8786",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: all cores; 1 = in-process)",
    )
    p.add_argument(
        "--contact",
        choices=("auto", "case", "rule"),
        default="auto",
        help="POI and contact plane of each run's first impact: auto (the case's recorded ones "
        "where the run's collision poses are the case's configuration, the geometric rule "
        "elsewhere), case (recorded, carried with the vehicles) or rule (default auto; a "
        "case's own [simulation] contact wins over auto)",
    )
    p.add_argument(
        "--clearance-margin",
        type=float,
        default=0.0,
        metavar="M",
        help=(
            "count system runs whose outlines came closer than M metres as collisions (near "
            "misses, delta-v 0), not as avoided (default 0)"
        ),
    )
    p.add_argument(
        "--poi-samples",
        type=int,
        default=1000,
        metavar="N",
        help="POI-uncertainty draws per case (default 1000)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=2000,
        metavar="N",
        help="bootstrap resamples for the 95 %% intervals of the effectivity (default 2000)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the POI-uncertainty draws and the bootstrap (default 0)",
    )
    p.add_argument(
        "--store",
        choices=("parquet", "jsonl"),
        default="parquet",
        help=(
            "where runs stream as they finish: runs.parquet/ (default; Parquet parts, bounded "
            "memory, for sweeps of millions of runs) or runs.jsonl (JSON lines)"
        ),
    )
    p.add_argument(
        "--csv", action="store_true", help="also write runs.csv at the end (small studies)"
    )
    p.add_argument(
        "--jsonl",
        action="store_true",
        help="also write runs.jsonl at the end when the store is Parquet (small studies)",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress report on stderr (default: a bar with runs/s and ETA on a terminal, "
        "one summary line otherwise)",
    )


def run(args: argparse.Namespace) -> int:
    from crashviz.analysis.report import write_report
    from crashviz.analysis.study import StudyError, run_study
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError, case_argument, input_file, output_dir
    from crashviz.core.resources import library_dir

    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers: must be >= 1")
    if not (math.isfinite(args.clearance_margin) and args.clearance_margin >= 0.0):
        raise UsageError(
            f"--clearance-margin: must be a finite number >= 0 (got {args.clearance_margin})"
        )
    if args.poi_samples < 1:
        raise UsageError(f"--poi-samples: must be >= 1 (got {args.poi_samples})")
    if args.bootstrap < 1:
        raise UsageError(f"--bootstrap: must be >= 1 (got {args.bootstrap})")
    if not args.cases and not args.library:
        raise UsageError(
            "no cases: give case files, folders or library case ids, or --library for the "
            "shipped library (e.g. crashviz study --library --out results/)"
        )
    # a folder stays a folder (all its cases); anything else is one case file or a library id
    paths = [a if Path(a).is_dir() else str(case_argument(a, "CASES")) for a in args.cases]
    if args.library:
        paths.append(str(library_dir()))
    try:
        study_systems = parse_list(args.systems)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.sweep:
        input_file(args.sweep, "--sweep")
    # last of the checks, first of the work: a study runs for minutes before it writes its
    # figures and report, so every entry it writes into --out is checked here
    jsonl = args.store == "jsonl" or args.jsonl
    output_dir(
        args.out,
        "--out",
        files=["summary.json", "report.html"] + ["runs.csv"] * args.csv + ["runs.jsonl"] * jsonl,
        folders=["figures"] + ["runs.parquet"] * (args.store == "parquet"),
    )
    kernels_for("study")
    try:
        summary = run_study(
            paths,
            args.out,
            sweep=args.sweep,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=False if args.no_progress else ("bar" if sys.stderr.isatty() else "line"),
            store=args.store,
            tables=[t for t, on in (("csv", args.csv), ("jsonl", args.jsonl)) if on],
            study_systems=study_systems,
            report=write_report,
            clearance_margin=args.clearance_margin,
            poi_samples=args.poi_samples,
            bootstrap=args.bootstrap,
            seed=args.seed,
            contact=args.contact,
        )
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    e = summary["effectivity"]
    m = e["mean_delta_v_kmh"]

    def f(x):
        return "n/a" if x is None else f"{x:.1f}"

    ci = e.get("ci95") or {}
    share = ci.get("avoided_share")
    ci_text = (
        ""
        if not share
        else f" (95 % CI of the avoided share {100 * share[0]:.0f}-{100 * share[1]:.0f} %)"
    )
    near = (
        f", {e['near_miss_remaining']} near misses within {args.clearance_margin:g} m counted as collisions"
        if args.clearance_margin > 0
        else ""
    )
    print(
        f"{summary['cases']} cases, {summary['situations']} situations: avoided {e['avoided']} of "
        f"{e['collisions']}{ci_text}{near}; mean delta-v {f(m['baseline'])} -> {f(m['system_incl_avoided'])} km/h "
        f"(excl. avoided {f(m['system_excl_avoided'])}), reduction {f(e['reduction_pct'])} %; "
        f"{e['sliding_remaining']} remaining collisions slide. Results in {args.out}/",
        file=sys.stderr,
    )
    if summary.get("failed_runs"):
        first = (summary.get("errors") or ["?"])[0]
        print(
            f"warning: {summary['failed_runs']} runs failed (column 'error' of the run table); first: {first}",
            file=sys.stderr,
        )
        return 1
    return 0
