"""``crashviz bench``: run the benchmarks and print one JSON object of figures."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys

NAME = "bench"
HELP = "measure speed (impacts/s, contact rule, simulation, study) and print JSON"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from crashviz.benchmarks import MODULES

    p.add_argument(
        "--only",
        default="",
        metavar="NAMES",
        help=f"comma-separated subset of: {', '.join(MODULES)} (default: all)",
    )
    p.add_argument("--quick", action="store_true", help="smaller sizes and fewer repeats")


def run(args: argparse.Namespace) -> int:
    from crashviz.benchmarks import MODULES, BenchError
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError

    wanted = [m for m in (args.only.split(",") if args.only else MODULES) if m]
    out: dict[str, object] = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }
    unknown = [m for m in wanted if m not in MODULES]
    if unknown:
        raise UsageError(f"--only: unknown benchmark {unknown[0]!r} (known: {', '.join(MODULES)})")
    kernels_for("bench")
    for name in wanted:
        module = importlib.import_module(f"crashviz.benchmarks.{name}")
        try:
            out.update(module.run(quick=args.quick))
        except BenchError as exc:
            # no figure rather than a zero for work that never ran
            print(f"crashviz bench: {exc}; nothing printed", file=sys.stderr)
            return 1
        print(f"bench {name}: done", file=sys.stderr)
    print(json.dumps(out, indent=2))
    return 0
