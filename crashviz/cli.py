"""The ``crashviz`` command: one subcommand per module in :mod:`crashviz.commands`.

Each command module defines ``NAME``, ``HELP`` and ``add_arguments(parser)`` and ``run(args) -> int``.
Command modules import their heavy dependencies inside ``run`` so that ``crashviz --help`` and
``crashviz impact`` start fast.

Exit status: 0 success, 2 bad input (one line on stderr naming the file and field), 1 other failure.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from crashviz import __version__

COMMANDS = ("impact", "bench", "validate", "cases", "simulate", "study", "view")


class UsageError(Exception):
    """Bad input from the user: reported as one line on stderr with exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crashviz",
        description=(
            "Crash-severity analysis for prospective safety studies: the momentum impact model "
            "(Kudlich/Slibar), the geometric point-of-impact rule, forward simulation of junction "
            "accidents with a collision mitigation system, effectivity and sensitivity studies, "
            "and an interactive browser app."
        ),
        epilog="Run 'crashviz COMMAND --help' for the options of one command. Units are SI.",
    )
    parser.add_argument("--version", action="version", version=f"crashviz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"crashviz.commands.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not there yet
            if exc.name != f"crashviz.commands.{name}":
                raise
            continue
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"crashviz {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
