"""One error type for bad input files: every problem as ``file: field.path: rule``.

Case files, sweep files, settings files and impact requests are all checked field by field; a
:class:`Problem` keeps the three parts apart (the app and the tests can read them) and
:class:`InputError` carries every problem found, so a user fixes a file in one round.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

__all__ = ["InputError", "Problem"]


@dataclass(frozen=True)
class Problem:
    """One broken rule: the ``file`` (display name, may be empty), the ``path`` of the field
    (``vehicles[0].mass``; empty for the whole file) and the ``rule`` it breaks."""

    path: str
    rule: str
    file: str = ""

    def __str__(self) -> str:
        return ": ".join(p for p in (self.file, self.path, self.rule) if p)

    def in_file(self, file: str) -> Problem:
        return replace(self, file=file)


class InputError(ValueError):
    """An input file (or request) breaks its schema; ``problems`` lists every problem found and
    ``str()`` is one ``file: field.path: rule`` line per problem."""

    def __init__(self, problems: str | Problem | Iterable[str | Problem]):
        if isinstance(problems, str | Problem):
            problems = [problems]
        self.problems: list[Problem] = [
            p if isinstance(p, Problem) else Problem("", p) for p in problems
        ]
        super().__init__("\n".join(self.messages))

    @property
    def messages(self) -> list[str]:
        return [str(p) for p in self.problems]
