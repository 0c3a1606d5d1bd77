"""Package data: the case library and the run-time assets, found the way an installed package
finds them.

Both live at the top of the repository (``cases/``, ``assets/``) and ship inside the wheel and the
sdist as the packages ``crashviz.library`` and ``crashviz.assets`` (``pyproject.toml`` maps the
folders). They are located with :mod:`importlib.resources`, never through a path next to
``site-packages`` or the working directory, so ``crashviz cases`` works from any folder after a
plain ``pip install``. From a zipped install the folder is extracted once per process to a
temporary directory (what :func:`importlib.resources.as_file` does), because the case loader, the
viser mesh loader and ``glob`` want real files.
"""

from __future__ import annotations

import atexit
import contextlib
from importlib import resources
from pathlib import Path

LIBRARY_PACKAGE = "crashviz.library"
ASSETS_PACKAGE = "crashviz.assets"

_extracted: dict[str, Path] = {}
_stack = contextlib.ExitStack()
atexit.register(_stack.close)


class MissingResource(FileNotFoundError):
    """A file the installed package should carry is absent (a broken or partial install)."""


def package_dir(package: str) -> Path:
    """A real folder holding the files of data package ``package``."""
    if package in _extracted:
        return _extracted[package]
    try:
        root = resources.files(package)
    except ModuleNotFoundError as exc:
        raise MissingResource(
            f"{package}: not installed with crashviz (reinstall the package: pip install crashviz)"
        ) from exc
    if isinstance(root, Path):
        path = root
    else:  # a zipped install: extract the folder once for this process
        path = Path(_stack.enter_context(resources.as_file(root)))
    _extracted[package] = path
    return path


def library_dir() -> Path:
    """The shipped case library (``cases/`` in the repository; the package ``crashviz.library``
    when installed)."""
    return package_dir(LIBRARY_PACKAGE)


def asset_path(name: str) -> Path:
    """Path of the shipped asset ``name`` (e.g. ``car.glb``); :class:`MissingResource` if the
    install lacks it."""
    path = package_dir(ASSETS_PACKAGE) / name
    if not path.is_file():
        raise MissingResource(f"{name}: asset missing from the crashviz install ({path})")
    return path


def source_tree() -> Path | None:
    """The repository root when crashviz runs from a source checkout (editable install or
    ``PYTHONPATH``), else None: developer tools that write into ``cases/`` or ``assets/`` need it."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "cases").is_dir():
        return root
    return None


def require_source_tree(tool: str) -> Path:
    """:func:`source_tree` or a one-line :class:`SystemExit` saying ``tool`` needs a checkout."""
    root = source_tree()
    if root is None:
        raise SystemExit(
            f"{tool}: needs the crashviz source tree (a clone of the repository); "
            "this is an installed package"
        )
    return root
