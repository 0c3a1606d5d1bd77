"""``crashviz study``: effectivity and sensitivity study over cases, systems and parameter sweeps."""

from __future__ import annotations

import argparse
import sys

NAME = "study"
HELP = "effectivity + sensitivity study (and parameter sweeps) -> summary.json, runs.csv, figures, report.html"
DESCRIPTION = """\
Run the paper's two studies on a set of cases and write the results to --out:

  effectivity: every case as baseline, with the CMS in vehicle 1 and with the CMS in vehicle 2
               (forward simulation, geometric POI rule); avoided k of n, mean delta-v baseline vs
               system (incl./excl. avoided), reduction, sliding collisions, delta-v CDFs and
               expected MAIS3+ casualties under several injury-risk curves
  sensitivity: every case with a manual POI/CP, manual vs geometric rule (paper Fig. 6)

Outputs: summary.json, runs.jsonl (streamed, one row per run), runs.csv, figures/*.png|svg,
report.html (self-contained). Rerunning into the same --out resumes an interrupted study: runs
already in runs.jsonl are not redone.

--sweep FILE (TOML or JSON) adds a grid or seeded random sample of CMS / sensor parameters and
case variations; each variant is a full effectivity study (format: docs/study.md).
--scheduler tcp://host:8786 runs on a Dask distributed cluster instead of local processes.

Example:  crashviz study cases/ --out results/
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "cases", nargs="+", metavar="CASES", help="case files or folders of *.toml / *.json"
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
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from crashviz.cli import UsageError
    from crashviz.report import write_report
    from crashviz.study import StudyError, run_study

    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers: must be >= 1")
    try:
        summary = run_study(
            args.cases,
            args.out,
            sweep=args.sweep,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress and sys.stderr.isatty(),
            report=write_report,
        )
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    e = summary["effectivity"]
    m = e["mean_delta_v_kmh"]

    def f(x):
        return "n/a" if x is None else f"{x:.1f}"

    print(
        f"{summary['cases']} cases, {summary['situations']} situations: avoided {e['avoided']} of "
        f"{e['collisions']}; mean delta-v {f(m['baseline'])} -> {f(m['system_incl_avoided'])} km/h "
        f"(excl. avoided {f(m['system_excl_avoided'])}), reduction {f(e['reduction_pct'])} %; "
        f"{e['sliding_remaining']} remaining collisions slide. Results in {args.out}/",
        file=sys.stderr,
    )
    if summary.get("failed_runs"):
        first = (summary.get("errors") or ["?"])[0]
        print(
            f"warning: {summary['failed_runs']} runs failed (column 'error' of runs.csv); first: {first}",
            file=sys.stderr,
        )
        return 1
    return 0
