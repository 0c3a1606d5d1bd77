"""The ``crashviz`` command: one subcommand per module in :mod:`crashviz.cli.commands`.

Each command module defines ``NAME``, ``HELP`` and ``add_arguments(parser)`` and ``run(args) -> int``.
Command modules import their heavy dependencies inside ``run`` so that ``crashviz --help`` and
``crashviz impact`` start fast.

Plug-ins (docs/plugins.md): the installed ones (entry points ``crashviz.systems``) and the module
files given with ``crashviz --plugin FILE.py COMMAND ...`` are loaded before the parser is built,
so their systems, parameter flags and event kinds are there for every command.

Exit status: 0 success, 2 bad input (one line on stderr naming the file and field), 1 other failure.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import NoReturn

from crashviz import __version__
from crashviz.case.schema import case_files
from crashviz.core.formats import FORMATS
from crashviz.core.resources import library_dir
from crashviz.sim import systems

COMMANDS = (
    "impact",
    "bench",
    "validate",
    "cases",
    "simulate",
    "fit",
    "study",
    "view",
    "validation",
    "export",
    "compile",
)


class UsageError(Exception):
    """Bad input from the user: reported as one line on stderr with exit status 2."""


# --------------------------------------------------------------------------------------------
# Arguments every command checks the same way (one line, exit 2, naming the flag or file)
# --------------------------------------------------------------------------------------------


def library_files() -> dict[str, Path]:
    """The shipped library's case files by id (file stem), sorted (:func:`case_files` decides
    which files of the folder are cases)."""
    return {p.stem: p for p in case_files([library_dir()])}


def library_ids() -> list[str]:
    """Ids of the shipped library's cases, sorted."""
    return list(library_files())


def library_case(case_id: str) -> Path | None:
    """The library file of ``case_id`` or None."""
    return library_files().get(case_id)


def _suggest(word: str, choices: list[str]) -> str:
    """' (did you mean a, b?)' with the closest choices, or a pointer to the full list."""
    close = difflib.get_close_matches(word, choices, n=3, cutoff=0.5)
    if not close:  # ids start with a number: a bare prefix like "15" should find its case
        close = [c for c in choices if c.startswith(word)][:3]
    if close:
        return f" (did you mean {', '.join(close)}?)"
    return " ('crashviz cases' lists the library)"


def case_argument(arg: str, flag: str = "CASE") -> Path:
    """A case given on the command line: a case file, or the id of a library case.

    Raises :class:`UsageError` for a folder, a missing file, or an unknown id (with the closest
    library ids suggested).
    """
    p = Path(arg)
    if p.is_dir():
        raise UsageError(f"{arg}: is a folder ({flag} takes one case file or a library case id)")
    if p.is_file():
        return p
    found = library_case(arg) if p.suffix == "" and p.name == arg else None
    if found is not None:
        return found
    if p.suffix.lower() in FORMATS or p.name != arg:
        raise UsageError(f"{arg}: no such case file")
    raise UsageError(f"{arg}: no such case file or library case id{_suggest(arg, library_ids())}")


def input_file(arg: str, flag: str) -> Path:
    """An existing file given with ``flag``; a folder or a missing path is a usage error."""
    p = Path(arg)
    if p.is_dir():
        raise UsageError(f"{flag} {arg}: is a folder, not a file")
    if not p.is_file():
        raise UsageError(f"{flag} {arg}: no such file")
    return p


# Outputs are checked before the work starts (a study may run for minutes before it writes its
# report), so a path that cannot be written is one line naming it, never a traceback at the end.
# What the checks cannot foresee (a full disk, a file replaced meanwhile) still reaches the user
# as one line: :func:`write_error` for the commands, and :func:`main`'s last resort.


def os_reason(exc: OSError) -> str:
    """The operating system's reason of a failed file operation ("Permission denied")."""
    return exc.strerror or str(exc)


def _not_a_folder(arg: str, flag: str, p: Path) -> None:
    """The first existing ancestor of ``p`` must be a folder (``a/b`` with ``a`` a file is not)."""
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{flag} {arg}: {parent} is a file, not a folder")
            return


def _probe(folder: Path) -> str | None:
    """Why a file cannot be created in the existing ``folder``, or None when it can. Creates and
    removes an unnamed temporary file: the one check that agrees with the write itself (for
    root, read-only mounts, ACLs and pseudo file systems like /proc alike)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return os_reason(exc)
    return None


def output_file(arg: str, flag: str) -> Path:
    """A file to write with ``flag``: not a folder, its folder must exist and take a new file,
    and an existing file must be writable."""
    p = Path(arg)
    if p.is_dir():
        raise UsageError(f"{flag} {arg}: is a folder, not a file")
    _not_a_folder(arg, flag, p)
    if not p.parent.is_dir():
        raise UsageError(f"{flag} {arg}: folder {p.parent} does not exist")
    reason = _probe(p.parent)
    if reason is not None:
        raise UsageError(f"{flag} {arg}: cannot write into folder {p.parent} ({reason})")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{flag} {arg}: cannot write (Permission denied)")
    return p


def one_line(problems: list[str]) -> str:
    """The first problem of a list, with how many more there are (a user error is one line)."""
    if len(problems) <= 1:
        return problems[0] if problems else "invalid"
    return f"{problems[0]} (and {len(problems) - 1} more: 'crashviz validate' lists them all)"


def output_dir(
    arg: str, flag: str = "--out", *, files: Iterable[str] = (), folders: Iterable[str] = ()
) -> Path:
    """A folder to write into with ``flag`` (created later, by the command's writer): it must not
    be a file, nor lie under one, and it (or, if it does not exist yet, its nearest existing
    ancestor) must take a new file. ``files`` and ``folders`` name the entries the command writes
    in it: an existing entry of the other kind (a folder where summary.json goes) is refused too.
    Nothing is created, so a mistake found later in the arguments leaves no empty folder."""
    p = Path(arg)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{flag} {arg}: is a file, not a folder")
    _not_a_folder(arg, flag, p)
    for name in files:
        if (p / name).is_dir():
            raise UsageError(f"{flag} {arg}: {p / name} is a folder, not a file")
    for name in folders:
        if (p / name).exists() and not (p / name).is_dir():
            raise UsageError(f"{flag} {arg}: {p / name} is a file, not a folder")
    existing = next(a for a in (p, *p.parents) if a.exists())
    reason = _probe(existing)
    if reason is not None:
        what = "write into the folder" if existing == p else f"create it in {existing}"
        raise UsageError(f"{flag} {arg}: cannot {what} ({reason})")
    return p


def write_error(exc: OSError, flag: str, arg: str) -> UsageError:
    """A write under ``flag arg`` that failed as one line: the path that failed and the reason."""
    failed = exc.filename2 if exc.filename2 is not None else exc.filename
    where = "" if failed is None or str(failed) == str(arg) else f" {failed}"
    return UsageError(f"{flag} {arg}: cannot write{where} ({os_reason(exc)})")


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error: ``crashviz study: the following arguments are required:
    --out (see crashviz study --help)`` and exit 2, instead of the usage block (25 lines for
    ``crashviz study``) above the one line that says what is wrong. Subparsers are of the same
    class (argparse makes them with ``type(self)``), so every command reports this way."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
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
    parser.add_argument(
        "--plugin",
        action="append",
        metavar="FILE",
        help="load a system plug-in module file before the command (repeatable; docs/plugins.md)",
    )
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", help="one of these (default: print this help):"
    )
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"crashviz.cli.commands.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not there yet
            if exc.name != f"crashviz.cli.commands.{name}":
                raise
            continue
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def plugin_files(argv: list[str]) -> list[str]:
    """The files of the ``--plugin FILE`` (or ``--plugin=FILE``) options before the command: the
    parser's flags depend on them, so they are read before it is built (a ``--plugin`` without a
    file is left to the parser to report)."""
    files = []
    i = 0
    while i < len(argv) and argv[i].startswith("-"):
        if argv[i] == "--plugin" and i + 1 < len(argv):
            files.append(argv[i + 1])
            i += 1
        elif argv[i].startswith("--plugin="):
            files.append(argv[i].partition("=")[2])
        i += 1
    return files


def load_plugins(files: Iterable[str]) -> None:
    """Load the installed plug-ins, then the plug-in ``files`` (in order); PluginError names the
    one that fails."""
    systems.load_installed()
    for f in files:
        systems.load_file(f)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        load_plugins(plugin_files(argv))
    except systems.PluginError as exc:
        print(f"crashviz: plug-in {exc}", file=sys.stderr)
        return 2
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # said by the command they were given to (argparse says it at the top level)
        getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except (UsageError, systems.StageError) as exc:
        print(f"crashviz {args.command}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # the last resort for a file operation no check foresaw (the commands check their
        # outputs first): the path and the reason on one line, not a traceback
        failed = exc.filename2 if exc.filename2 is not None else exc.filename
        if failed is None:
            raise
        print(f"crashviz {args.command}: {failed}: {os_reason(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
