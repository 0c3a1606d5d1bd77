"""Subcommands of the ``crashviz`` command (see :mod:`crashviz.cli.main`), and what the commands that
take one case share: its ``CASE`` argument and how it is loaded."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from crashviz.case.schema import Case


def add_case_argument(p: argparse.ArgumentParser) -> None:
    """The ``CASE`` positional argument of a command that works on one case."""
    p.add_argument("case", metavar="CASE", help="case file (.toml/.json) or library case id")


def load_case_file(path: Path) -> Case:
    """Load and validate the case file a ``CASE`` argument named (resolved by
    :func:`crashviz.cli.main.case_argument`); an invalid case is a :class:`crashviz.cli.main.UsageError` of
    one line naming the file and field."""
    from crashviz.case.tools import CaseError, load_case
    from crashviz.cli.main import UsageError, one_line

    try:
        return load_case(path)
    except CaseError as exc:
        raise UsageError(one_line(exc.messages)) from None


def kernels_for(command: str) -> str:
    """Ready the numerical kernels for ``command`` (:func:`crashviz.analysis.kernels.prepare`: on a cold
    numba cache a quick command runs them interpreted while they compile in the background, a
    batch command compiles first and says so on stderr). Commands call this after checking their
    input, so a mistake is reported at once, not after a compile. A bad ``CRASHVIZ_KERNELS`` is
    a :class:`crashviz.cli.main.UsageError`."""
    from crashviz.analysis import kernels
    from crashviz.cli.main import UsageError

    try:
        return kernels.prepare(command)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
