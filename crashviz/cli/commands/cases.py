"""crashviz cases [--summary] [DIR]: list the cases of a folder (default: the shipped library).

--complete FILE computes a hand-written case's collision configuration; --import FILE.xosc turns
an ASAM OpenSCENARIO scenario (vehicles inline or from catalogs, placed by world, lane, road or
relative positions, moved by FollowTrajectoryAction and/or SpeedAction events) into a case with
its collision configuration computed the same way (docs/openscenario.md); both print the case or
write it with --out. With more than two vehicles, --vehicles NAME1,NAME2 picks the pair (default:
the first pair that touches). What crashviz cannot represent exits 2 with one line naming the
element and its line.

--summary prints the Table-1-like mix (full vs sliding x manual POI vs geometric rule) with full
vs sliding computed by the impact model on each case's own POI and contact plane, never read from
a label.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "cases"
HELP = "list the case library; --summary: full/sliding x manual/geometric mix computed with the impact model"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = __doc__


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "dir", nargs="?", default=None, help="folder of case files (default: the shipped cases/)"
    )
    p.add_argument("--summary", action="store_true", help="compute and print the Table-1-like mix")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--complete",
        metavar="FILE",
        default=None,
        help="compute a hand-written case's collision configuration (first contact + penetration) "
        "from its pre-crash motion and print the completed case (or write it with --out)",
    )
    p.add_argument(
        "--import",
        dest="import_file",
        metavar="FILE",
        default=None,
        help="turn a trajectory-based OpenSCENARIO file (.xosc) into a case, its collision "
        "configuration computed from the motion; print it (or write it with --out)",
    )
    p.add_argument(
        "--vehicles",
        metavar="NAME1,NAME2",
        default=None,
        help="with --import: the two vehicles (ScenarioObject names) to import; default: the "
        "first pair whose outlines touch",
    )
    p.add_argument(
        "--polyline",
        choices=("auto", "legs", "sampled", "clothoid"),
        default="auto",
        help="with --import: read trajectory polylines as straight legs, as sampled data "
        "(smoothed), or as crashviz's own clothoid vertices; auto (default) decides per "
        "trajectory (docs/openscenario.md)",
    )
    p.add_argument(
        "--out", default=None, help="with --complete or --import: write here (.toml or .json)"
    )


def run(args: argparse.Namespace) -> int:

    # the parser imports every command module for --help: the case tools load with the command
    from crashviz.case.schema import library_dir
    from crashviz.case.tools import (
        CaseError,
        format_mix,
        load_cases,
        mix_table,
        summary_rows,
    )
    from crashviz.cli.main import UsageError, one_line

    if args.complete and args.import_file:
        raise UsageError("--complete and --import: give one of them")
    if (args.vehicles is not None or args.polyline != "auto") and not args.import_file:
        raise UsageError("--vehicles and --polyline go with --import")
    if args.complete or args.import_file:
        return _complete(args)
    folder = Path(args.dir) if args.dir else library_dir()
    if folder.is_file():
        raise UsageError(f"{folder}: is a file, not a folder (crashviz validate checks one file)")
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder")
    try:
        cases = load_cases(folder)
    except CaseError as exc:
        raise UsageError(one_line(exc.messages)) from exc
    if not args.summary:
        if args.json:
            print(
                json.dumps(
                    [
                        {
                            "id": c.id,
                            "family": c.family,
                            "title": c.title,
                            "rule": c.collision.contact.rule,
                            "obstructed": bool(c.occluders),
                        }
                        for c in cases
                    ],
                    indent=2,
                )
            )
            return 0
        print(f"{'case':48} {'family':6} {'rule':9} {'sight':10} title")
        for c in cases:
            obst = "obstructed" if c.occluders else "open"
            print(f"{c.id:48} {c.family:6} {c.collision.contact.rule:9} {obst:10} {c.title}")
        print(f"{len(cases)} cases in {folder}")
        return 0
    rows = summary_rows(cases)
    table = mix_table(rows)
    if args.json:
        print(json.dumps({"cases": rows, "mix": table}, indent=2))
        return 0
    print(
        f"{len(rows)} cases in {folder}; full vs sliding computed with the impact model on each case's own POI/CP"
    )
    print()
    print(format_mix(table))
    print()
    print(f"{'case':48} {'rule':9} {'impact':8} {'dv1':>6} {'dv2':>6} {'mu':>5} {'dPOI':>6}")
    for r in rows:
        kind = "sliding" if r["sliding"] else "full"
        dpoi = "" if r["poi_distance_m"] is None else f"{r['poi_distance_m']:.2f}"
        print(
            f"{r['id']:48} {r['rule']:9} {kind:8} {r['delta_v_kmh'][0]:6.1f} {r['delta_v_kmh'][1]:6.1f} "
            f"{r['friction']:5.2f} {dpoi:>6}"
        )
    print(
        "dv in km/h (delta-v of vehicles 1 and 2), mu = inter-vehicle friction, dPOI = manual POI to geometric POI [m]"
    )
    return 0


def _complete(args: argparse.Namespace) -> int:

    from crashviz.case.schema import dumps_case, save_case
    from crashviz.case.tools import complete_case
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError, input_file, one_line, output_file
    from crashviz.core.errors import InputError
    from crashviz.core.formats import read_table
    from crashviz.io.openscenario import import_scenario

    flag = "--complete" if args.complete else "--import"
    src = input_file(args.complete or args.import_file, flag)
    if args.out:
        output_file(args.out, "--out")
        if Path(args.out).suffix.lower() not in (".toml", ".json"):
            raise UsageError(f"--out {args.out}: use a .toml or .json file name")
    kernels_for("cases")
    try:
        if args.complete:
            case = complete_case(read_table(src, what="case"), name=str(src))
        else:
            pair = None
            if args.vehicles is not None:
                names = tuple(n.strip() for n in args.vehicles.split(","))
                if len(names) != 2 or not all(names):
                    raise UsageError(f"--vehicles {args.vehicles}: give two names, NAME1,NAME2")
                pair = (names[0], names[1])
            case = import_scenario(src, vehicles=pair, polyline=args.polyline)
    except InputError as exc:
        raise UsageError(one_line(exc.messages)) from exc
    if args.out:
        save_case(case, args.out)
        c = case.collision
        print(
            f"{args.out}: first contact at t = {c.first_contact_time:.4f} s, collision configuration at {c.time:.4f} s"
        )
    else:
        print(dumps_case(case, "json" if args.json else "toml"), end="")
    return 0
