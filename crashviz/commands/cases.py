"""crashviz cases [--summary] [DIR]: list the cases of a folder (default: the shipped library).

--summary prints the Table-1-like mix (full vs sliding x manual POI vs geometric rule) with full
vs sliding computed by the impact model on each case's own POI and contact plane, never read from
a label.
"""

from __future__ import annotations

import argparse
import json
import math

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
    p.add_argument("--out", default=None, help="with --complete: write here (.toml or .json)")


def summary_rows(cases) -> list[dict]:
    """Per case: id, family, rule, obstructed, sliding (computed with the impact model on the
    case's own POI/CP), delta-v [km/h] of both vehicles, impact speeds [km/h] and, for manual
    cases, the distance [m] between the manual POI and the geometric rule's POI."""
    from crashviz.case import case_impact, collision_outlines
    from crashviz.contact import geometric_contact
    from crashviz.units import ms_to_kmh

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


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from crashviz.case import CaseError, library_dir, load_cases
    from crashviz.cli import UsageError, one_line

    if args.complete:
        return _complete(args)
    folder = Path(args.dir) if args.dir else library_dir()
    if folder.is_file():
        raise UsageError(f"{folder}: is a file, not a folder (crashviz validate checks one file)")
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder")
    try:
        cases = load_cases(folder)
    except CaseError as exc:
        raise UsageError(one_line(exc.problems)) from exc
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
        for c in cases:
            obst = "obstructed" if c.occluders else "open"
            print(f"{c.id:48} {c.family:4} {c.collision.contact.rule:9} {obst:10} {c.title}")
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
    from pathlib import Path

    import msgspec

    from crashviz.case import CaseError, complete_case, dumps_case, save_case
    from crashviz.cli import UsageError, input_file, one_line, output_file

    src = input_file(args.complete, "--complete")
    if args.out:
        output_file(args.out, "--out")
    try:
        data = src.read_bytes()
    except OSError as exc:
        raise UsageError(f"{src}: cannot read: {exc.strerror or exc}") from exc
    try:
        raw = (
            msgspec.json.decode(data)
            if src.suffix.lower() == ".json"
            else msgspec.toml.decode(data)
        )
    except msgspec.DecodeError as exc:
        raise UsageError(
            f"{src}: not valid {src.suffix.lstrip('.').upper() or 'TOML'}: {exc}"
        ) from exc
    if not isinstance(raw, dict):
        raise UsageError(f"{src}: the top level must be a table / object")
    try:
        case = complete_case(raw, name=str(src))
    except CaseError as exc:
        raise UsageError(one_line(exc.problems)) from exc
    if args.out:
        if Path(args.out).suffix.lower() not in (".toml", ".json"):
            raise UsageError(f"--out {args.out}: use a .toml or .json file name")
        save_case(case, args.out)
        c = case.collision
        print(
            f"{args.out}: first contact at t = {c.first_contact_time:.4f} s, collision configuration at {c.time:.4f} s"
        )
    else:
        print(dumps_case(case, "json" if args.json else "toml"), end="")
    return 0
