"""crashviz validate PATH...: check case files and folders and list every problem found.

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
    p.add_argument("paths", nargs="+", help="case files (.toml / .json) or folders of them")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the problems")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from crashviz.casetools import validate_paths
    from crashviz.cli import UsageError

    missing = [p for p in args.paths if not Path(p).exists()]
    if missing:
        raise UsageError("; ".join(f"{p}: no such file or folder" for p in missing))
    results = validate_paths(args.paths)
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
