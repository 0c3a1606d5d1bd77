"""crashviz validate PATH...: check case files and folders and list every problem found.

PATH is a case file (TOML or JSON), a folder of them, or the id of a case in the library.

Exit status 0 when every file is valid, 2 when any file is invalid (each problem on its own line
as "file: field path: rule").
"""

from __future__ import annotations

import argparse
import sys

NAME = "validate"
HELP = "check case files / folders (TOML or JSON); list every problem; exit 2 if any is invalid"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = __doc__


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="case files (.toml / .json), folders of them, or library case ids",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print only the problems")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from crashviz.case.tools import validate_paths
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError, case_argument

    paths: list[str] = []
    missing: list[str] = []
    for arg in args.paths:
        given = Path(arg)
        if given.exists():
            paths.append(arg)
        elif given.suffix == "" and given.name == arg:  # a bare name: a library case id
            try:
                paths.append(str(case_argument(arg, "PATH")))
            except UsageError as exc:
                missing.append(str(exc))
        else:
            missing.append(f"{arg}: no such file or folder")
    if missing:
        raise UsageError("; ".join(missing))
    kernels_for("validate")
    results = validate_paths(paths)
    if not results:
        raise UsageError("no case files (.toml / .json) found in " + ", ".join(args.paths))
    bad = 0
    for name, problems in results.items():
        if problems:
            bad += 1
            for p in problems:
                print(p)
        elif not args.quiet:
            print(f"{name}: ok")
    if bad:
        print(f"{bad} of {len(results)} case files invalid", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"{len(results)} case files valid")
    return 0
