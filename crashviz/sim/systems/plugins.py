"""Loading system plug-ins from outside the package, and the record of what a process loaded.

A plug-in is a Python module that registers systems (and, if it has any, their parameter
components) when it is imported, like the package's own :mod:`crashviz.sim.systems.cms`. It
comes from one of two places:

- a module file, ``crashviz --plugin FILE.py COMMAND ...`` (:func:`load_file`);
- an installed distribution's entry point in the group :data:`ENTRY_POINT_GROUP`
  (``crashviz.systems``), naming the module to import (:func:`load_installed`).

Every load is recorded (:func:`loaded`), so that a process that hands runs to other processes
(the study's local pool, a Dask cluster) can make them load the same plug-ins first
(:func:`ensure`): a worker learns a file plug-in from its source text, not its path, so a worker
on another machine needs no copy of the file. Loading a plug-in a process already has is a no-op.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import re
import sys
import traceback
import types
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "ENTRY_POINT_GROUP",
    "Plugin",
    "PluginError",
    "ensure",
    "load_file",
    "load_installed",
    "loaded",
]

ENTRY_POINT_GROUP = "crashviz.systems"
"""The entry-point group of installed system plug-ins: each entry names a module to import."""


class PluginError(Exception):
    """A plug-in that cannot be loaded; ``str()`` is one line naming it and the error."""


@dataclass(frozen=True)
class Plugin:
    """One loaded plug-in. ``module``: its name in :data:`sys.modules`; ``origin``: where it came
    from, for messages (the file, or ``entry point NAME = VALUE``); ``source``: a file plug-in's
    text (None for an entry point); ``entry_point``: an entry point's ``(name, value)``."""

    module: str
    origin: str
    source: str | None = None
    entry_point: tuple[str, str] | None = None

    @property
    def key(self) -> str:
        """What identifies the plug-in across processes: its module, or its entry point."""
        return self.module if self.entry_point is None else "=".join(self.entry_point)


_LOADED: dict[str, Plugin] = {}


def loaded() -> tuple[Plugin, ...]:
    """Every plug-in this process loaded, in load order."""
    return tuple(_LOADED.values())


def _module_name(path: Path, source: str) -> str:
    """The module name of a file plug-in: its stem and a digest of its text, the same in every
    process that loads that text (a worker unpickles the plug-in's objects by this name), and
    different for two files of one stem."""
    stem = re.sub(r"\W", "_", path.stem)
    return f"crashviz_plugin_{stem}_{hashlib.sha1(source.encode()).hexdigest()[:10]}"


def _where(exc: BaseException, filename: str) -> str:
    """``, line N`` of the innermost frame of the traceback that ran in ``filename``."""
    if isinstance(exc, SyntaxError) and exc.filename == filename and exc.lineno:
        return f", line {exc.lineno}"
    lines = [f.lineno for f in traceback.extract_tb(exc.__traceback__) if f.filename == filename]
    return f", line {lines[-1]}" if lines else ""


def _message(exc: BaseException) -> str:
    text = exc.msg if isinstance(exc, SyntaxError) else str(exc)
    first = text.strip().splitlines()[0] if text.strip() else ""
    return f"{type(exc).__name__}: {first}".rstrip(": ")


def _execute(plugin: Plugin, filename: str) -> None:
    """Run a file plug-in's source as module ``plugin.module`` (in :data:`sys.modules` while it
    runs, as an import does, and removed again if it fails)."""
    assert plugin.source is not None
    module = types.ModuleType(plugin.module)
    module.__file__ = filename
    sys.modules[plugin.module] = module
    try:
        exec(compile(plugin.source, filename, "exec"), module.__dict__)  # noqa: S102 - a plug-in
    except Exception as exc:
        del sys.modules[plugin.module]
        raise PluginError(f"{filename}{_where(exc, filename)}: {_message(exc)}") from exc
    _LOADED[plugin.key] = plugin


def load_file(path: str | Path) -> Plugin:
    """Import the plug-in module file ``path`` (once per process: a file already loaded, or one
    with the same text, is not run again). PluginError names the file, and the line where a
    problem is in it."""
    p = Path(path)
    try:
        source = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PluginError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise PluginError(f"{path}: is a folder, not a module file") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise PluginError(f"{path}: cannot read ({reason})") from None
    plugin = Plugin(_module_name(p, source), str(path), source=source)
    if plugin.key not in _LOADED:
        _execute(plugin, str(path))
    return _LOADED[plugin.key]


def _load_entry_point(ep: importlib.metadata.EntryPoint) -> Plugin:
    plugin = Plugin(
        ep.module, f"entry point {ep.name} = {ep.value}", entry_point=(ep.name, ep.value)
    )
    if plugin.key in _LOADED:
        return _LOADED[plugin.key]
    try:
        ep.load()
    except Exception as exc:
        dist = getattr(ep, "dist", None)
        by = f" of {dist.name}" if dist is not None else ""
        raise PluginError(f"{plugin.origin}{by}: {_message(exc)}") from exc
    _LOADED[plugin.key] = plugin
    return plugin


@functools.cache
def load_installed() -> tuple[Plugin, ...]:
    """Import every installed plug-in (entry points of :data:`ENTRY_POINT_GROUP`), in the order
    :mod:`importlib.metadata` lists them; PluginError names the entry point that fails. The
    installed distributions are read once per process (a scan of them takes tens of ms)."""
    return tuple(
        _load_entry_point(ep) for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    )


def ensure(plugins: Iterable[Plugin]) -> None:
    """Load the ``plugins`` (another process's :func:`loaded`) that this process has not loaded:
    a worker calls this before it runs the work it was handed."""
    for plugin in plugins:
        if plugin.key in _LOADED:
            continue
        if plugin.entry_point is not None:
            name, value = plugin.entry_point
            _load_entry_point(importlib.metadata.EntryPoint(name, value, ENTRY_POINT_GROUP))
        else:
            _execute(plugin, plugin.origin)
