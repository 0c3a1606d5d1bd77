"""crashviz export CASE --format openscenario --out DIR: write a case for other tools.

CASE is a case file (TOML or JSON) or the id of a case in the library. The openscenario format
writes DIR/<id>.xosc (ASAM OpenSCENARIO 1.2: both vehicles as Vehicle entities with their CoG as
reference point, the occluders as MiscObjects, and each pre-crash motion from t = 0 to the
collision configuration as a FollowTrajectoryAction along a timed polyline) and, when the case
has road lines, DIR/<id>.xodr (ASAM OpenDRIVE 1.7). Vertices come every --spacing seconds plus
at every phase change, standstill and segment end of the motion. --validate checks the files
against the ASAM XSDs (needs xmlschema and scenariogeneration, the test extra). Mapping and
replay in esmini: docs/openscenario.md. Bad input exits 2 naming the file and field.
"""

from __future__ import annotations

import argparse

from crashviz.cli.commands import add_case_argument, kernels_for, load_case_file

NAME = "export"
HELP = "write a case as ASAM OpenSCENARIO 1.2 (.xosc) with its road as OpenDRIVE 1.7 (.xodr)"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = (__doc__ or "").split("\n", 1)[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_case_argument(p)
    p.add_argument(
        "--format",
        default="openscenario",
        choices=["openscenario"],
        help="output format (default openscenario: .xosc plus .xodr for road lines)",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="folder to write into (created)")
    p.add_argument(
        "--spacing",
        type=float,
        default=0.05,
        metavar="S",
        help="seconds between trajectory vertices, besides the motion's own knots (default 0.05)",
    )
    p.add_argument(
        "--validate",
        action="store_true",
        help="validate the written files against the ASAM XSDs (exit 1 if one is invalid)",
    )


def run(args: argparse.Namespace) -> int:
    import sys

    from crashviz.cli.main import UsageError, case_argument, output_dir, write_error
    from crashviz.io.openscenario import export_case, validate_file

    path = case_argument(args.case)
    if not args.spacing > 0.0:
        raise UsageError(f"--spacing {args.spacing}: must be > 0")
    case = load_case_file(path)
    out = output_dir(args.out, files=[f"{case.id}.xosc", f"{case.id}.xodr"])
    kernels_for("export")
    try:
        files = export_case(case, out, spacing=args.spacing)
    except OSError as exc:
        raise write_error(exc, "--out", args.out) from None
    bad = 0
    for f in files:
        if args.validate:
            try:
                problems = validate_file(f)
            except (ImportError, FileNotFoundError) as exc:
                raise UsageError(f"--validate: {exc}") from None
            for p in problems:
                print(p, file=sys.stderr)
            bad += bool(problems)
            print(f"{f}: {'invalid' if problems else 'valid'}")
        else:
            print(f)
    return 1 if bad else 0
