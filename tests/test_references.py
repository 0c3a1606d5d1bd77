"""Every reference in the repository resolves inside the repository.

Three sources of references are walked: the Markdown files (links, images, and file paths named in
the text), the ``--help`` texts of every ``crashviz`` subcommand, and the docstrings of the
``crashviz`` package. A path that names a repository file must exist; a path that leaves the
repository (absolute, ``../``, or the ``shared/`` folder a clone does not have) always fails.

The tests read the source tree next to this file, not an installed copy: docs, cases and scripts
are not in the wheel, and a reference must hold in a clone.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
from pathlib import Path

import pytest

from crashviz.cli.main import build_parser

REPO = Path(__file__).resolve().parents[1]

# Folders that are build output, caches or local results, never part of a clone.
_SKIP_DIRS = {
    ".git",
    "__pycache__",
    ".pytest_cache",
    ".ruff_cache",
    ".mypy_cache",
    ".hypothesis",
    ".venv",
    ".numba-cache",
    "build",
    "dist",
    "results",
}
# First path components that name something in the repository: a path starting with one of them
# is a claim about a repository file and must resolve.
_REPO_TOP = {p.name for p in REPO.iterdir() if p.name not in _SKIP_DIRS}
# Paths outside the repository that are fine to name: system executables, not files of ours.
_SYSTEM_PREFIXES = ("/usr/bin/",)
_URL = re.compile(r"[a-z][a-z0-9+.-]*://\S+")
_TOKEN = re.compile(r"(?<![\w./-])[\w./-]*[\w/]")
_OUTSIDE = re.compile(r"(?<![\w.])(?:shared/|/work/|/home/|/root/|/tmp/|/mnt/)")
_UP = re.compile(r"(?<![\w./-])(?:\.\./)+[\w./-]*")


def _leaves(base: Path, rel: str) -> bool:
    """Whether ``rel`` (relative to folder ``base``) resolves to a place outside the repository."""
    return REPO.resolve() not in (base / rel).resolve().parents


_EXTENSIONS = (".md", ".py", ".toml", ".json", ".csv", ".glb", ".png", ".svg", ".html")


def _walk(suffixes: tuple[str, ...] | None = None) -> list[Path]:
    out = []
    for root, dirs, files in os.walk(REPO):
        dirs[:] = sorted(d for d in dirs if d not in _SKIP_DIRS and not d.endswith(".egg-info"))
        for f in sorted(files):
            p = Path(root) / f
            if f in _SKIP_DIRS:  # a worktree's .git is a file naming the main checkout
                continue
            if suffixes is None or p.suffix in suffixes:
                out.append(p)
    return out


def _text_files() -> list[Path]:
    out = []
    for p in _walk():
        data = p.read_bytes()
        if b"\0" in data:
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        out.append(p)
    return out


def _rel(p: Path) -> str:
    return p.relative_to(REPO).as_posix()


def path_problems(text: str, base: Path) -> list[str]:
    """Problems with the file paths named in ``text`` (found in a file in folder ``base``).

    A token counts as a repository path when its first component is a top-level entry of the
    repository (``docs/...``, ``cases/...``, ``crashviz/...``) or when it is a Markdown file name;
    those must exist (relative to ``base`` or the repository root). Bare names such as
    ``summary.json`` or ``server.py`` name outputs or siblings in context and are not checked.
    """
    problems = []
    text = _URL.sub(" ", text)
    for m in _OUTSIDE.finditer(text):
        problems.append(f"points outside the repository: {text[m.start() : m.start() + 40]!r}")
    for m in _UP.finditer(text):
        if _leaves(base, m.group(0)):
            problems.append(f"leaves the repository: {m.group(0)}")
    for m in _TOKEN.finditer(text):
        tok = m.group(0)
        nxt = text[m.end() : m.end() + 1]
        if nxt in "*<{[":  # a pattern such as figures/*.png or cases/<id>.toml, not a file
            continue
        if tok.startswith("/"):
            if "/" in tok[1:] and not tok.startswith(_SYSTEM_PREFIXES):
                problems.append(f"absolute path: {tok}")
            continue
        tok = tok.removeprefix("./")
        if tok.startswith("../"):
            if not _leaves(base, tok) and not (base / tok).exists():
                problems.append(f"no such file: {tok}")
            continue
        first = tok.split("/", 1)[0]
        is_repo_path = "/" in tok and first in _REPO_TOP
        if not (is_repo_path or tok.endswith(".md")):
            continue
        if tok.endswith(".") or not (is_repo_path or tok.endswith(_EXTENSIONS)):
            continue
        if not ((base / tok).exists() or (REPO / tok).exists()):
            problems.append(f"no such file: {tok}")
    return problems


# --- Markdown ---------------------------------------------------------------------------------

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REFDEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    h = re.sub(r"[`*_]", "", heading.strip().lower())
    h = re.sub(r"[^\w\- ]", "", h)
    return h.replace(" ", "-")


def _anchors(md: Path) -> set[str]:
    text = _FENCE.sub("", md.read_text(encoding="utf-8"))
    return {_slug(h) for h in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.M)}


def link_problems(md: Path, root: Path = REPO) -> list[str]:
    """Problems with the relative links and images of one Markdown file in tree ``root``."""
    text = _FENCE.sub("", md.read_text(encoding="utf-8"))
    text = re.sub(r"`[^`\n]*`", "", text)  # code spans are not links
    problems = []
    for target in [*_LINK.findall(text), *_REFDEF.findall(text)]:
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        dest = (md.parent / path).resolve() if path else md
        if root.resolve() not in dest.parents:
            problems.append(f"link leaves the repository: {target}")
            continue
        if not dest.exists():
            problems.append(f"broken link: {target}")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            problems.append(f"no heading for anchor: {target}")
    return problems


MARKDOWN = _walk((".md",))
_MD_NAMES = {p.name for p in MARKDOWN}


def test_the_repository_has_its_markdown_files():
    # guards the walk itself: an empty walk would make every test below pass vacuously
    names = {_rel(p) for p in MARKDOWN}
    assert {"README.md", "docs/study.md", "cases/README.md", "benchmarks/README.md"} <= names


@pytest.mark.parametrize("md", MARKDOWN, ids=_rel)
def test_markdown_links_resolve(md):
    assert link_problems(md) == []


@pytest.mark.parametrize("md", MARKDOWN, ids=_rel)
def test_paths_named_in_markdown_exist(md):
    assert path_problems(md.read_text(encoding="utf-8"), md.parent) == []


# --- help texts and docstrings ----------------------------------------------------------------


def all_parsers() -> dict[str, argparse.ArgumentParser]:
    """The top-level parser and every subcommand's parser, keyed by the command line."""
    top = build_parser()
    out = {"crashviz": top}
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, p in action.choices.items():
                out[f"crashviz {name}"] = p
    return out


def test_every_command_has_a_parser():
    from crashviz.cli.main import COMMANDS

    assert set(all_parsers()) == {"crashviz"} | {f"crashviz {c}" for c in COMMANDS}


@pytest.mark.parametrize("command", sorted(all_parsers()))
def test_paths_named_in_help_texts_exist(command):
    assert path_problems(all_parsers()[command].format_help(), REPO) == []


def _docstrings(py: Path) -> list[tuple[int, str]]:
    """Module, class and function docstrings and attribute docstrings (every bare string
    statement) of one source file."""
    tree = ast.parse(py.read_text(encoding="utf-8"))
    return [
        (node.lineno, node.value.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
    ]


SOURCES = [p for p in _walk((".py",)) if _rel(p).startswith("crashviz/")]


@pytest.mark.parametrize("py", SOURCES, ids=_rel)
def test_paths_named_in_docstrings_exist(py):
    problems = [
        f"line {line}: {p}" for line, doc in _docstrings(py) for p in path_problems(doc, REPO)
    ]
    assert problems == []


# --- nothing anywhere points outside the repository -------------------------------------------

# scripts/test belongs to the CI part of the same issue (another change): its reference to a style
# guide outside the repository is fixed there, so it is the one known exception here.
# This file names outside paths on purpose, as inputs of the self-check below.
_SELF = Path(__file__).resolve()


def test_no_file_points_outside_the_repository():
    problems = []
    for p in _text_files():
        if p.resolve() == _SELF:
            continue
        text = _URL.sub(" ", p.read_text(encoding="utf-8"))
        for m in _OUTSIDE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            problems.append(f"{_rel(p)}:{line}: {text[m.start() : m.start() + 40]!r}")
        for m in _UP.finditer(text):
            if _leaves(p.parent, m.group(0)):
                line = text.count("\n", 0, m.start()) + 1
                problems.append(f"{_rel(p)}:{line}: leaves the repository: {m.group(0)}")
        # Markdown file names must exist next to the file or at the root: 'see STYLE.md' in a
        # comment is as much a dangling reference as a broken link
        for m in re.finditer(r"(?<![\w./-])[\w./-]*\w\.md\b", text):
            tok = m.group(0)
            if "/" not in tok and tok in _MD_NAMES:
                continue  # a file name used in code, e.g. ROOT / "docs" / "cases.md"
            if not ((p.parent / tok).exists() or (REPO / tok).exists()):
                line = text.count("\n", 0, m.start()) + 1
                problems.append(f"{_rel(p)}:{line}: no such file {tok}")
    assert problems == []


def test_the_checks_catch_what_they_are_for(tmp_path):
    # the helpers themselves, on inputs with known answers (a vacuous regex would pass the tests
    # above on any tree)
    assert path_problems("see docs/nope.md and docs/study.md", REPO) == [
        "no such file: docs/nope.md"
    ]
    assert path_problems("the paper in shared/paper.md", REPO)
    assert path_problems("open /work/main/x.py", REPO)
    assert path_problems("see ../../elsewhere/notes.txt", REPO / "docs")
    assert path_problems("see ../README.md", REPO / "docs") == []
    assert (
        path_problems("figures/*.png, summary.json, /usr/bin/chromium, https://x.org/a.md", REPO)
        == []
    )
    md = tmp_path / "x.md"
    md.write_text("[a](missing.md) [b](x.md#top) ![c](../outside.png)\n\n# Top\n")
    probs = link_problems(md, root=tmp_path)
    assert any("missing.md" in p for p in probs) and any("outside.png" in p for p in probs)
    assert not any("x.md#top" in p for p in probs)
