"""File formats of tables (cases, sweeps, settings): a registry keyed by file suffix.

Every reader of "TOML or JSON by suffix" goes through :func:`read_table`; an import format
(another tool's case export) plugs in with :func:`register` and every command can read it.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from crashviz.core.errors import InputError, Problem

__all__ = ["Format", "FORMATS", "format_of", "read_table", "decode_table", "register", "toml_dumps"]


@dataclass(frozen=True)
class Format:
    """``name`` (as in "not valid TOML"), ``decode`` (bytes -> builtins) and ``encode``
    (builtins -> text; None for an import-only format)."""

    name: str
    decode: Callable[[bytes], Any]
    encode: Callable[[Any], str] | None = None


FORMATS: dict[str, Format] = {}
"""Registered formats by lower-case suffix (".toml")."""


def register(suffix: str, fmt: Format) -> None:
    FORMATS[suffix.lower()] = fmt


def _json_text(obj: Any) -> str:
    return msgspec.json.format(msgspec.json.encode(obj), indent=2).decode() + "\n"


# --------------------------------------------------------------------------------------------
# A small TOML writer (the standard library reads TOML but does not write it)
# --------------------------------------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest repr round-trips exactly
    if isinstance(v, str):
        # JSON escapes are valid TOML basic-string escapes; TOML also forbids a raw DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_scalar(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit_table(d: dict, prefix: list[str], lines: list[str]) -> None:
    for k, v in d.items():
        if v is None:
            continue
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_scalar(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            name = prefix + [_key(k)]
            lines.append("")
            lines.append(f"[{'.'.join(name)}]")
            _emit_table(v, name, lines)
        elif _is_table_array(v):
            name = prefix + [_key(k)]
            for item in v:
                lines.append("")
                lines.append(f"[[{'.'.join(name)}]]")
                _emit_table(item, name, lines)


def toml_dumps(d: dict) -> str:
    """TOML text for a dict of str/int/float/bool, lists and nested dicts (None values omitted)."""
    lines: list[str] = []
    _emit_table(d, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


register(".toml", Format("TOML", msgspec.toml.decode, toml_dumps))
register(".json", Format("JSON", msgspec.json.decode, _json_text))


def format_of(path: str | Path, what: str = "file") -> Format:
    """The format of ``path`` by its suffix; :class:`InputError` naming the file otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        known = " or ".join(sorted(FORMATS))
        raise InputError(Problem("", f"unknown {what} format {suffix!r} (use {known})", str(path)))
    return FORMATS[suffix]


def decode_table(data: bytes, fmt: Format, name: str) -> dict[str, Any]:
    """Decoded top-level table; :class:`InputError` naming ``name`` if it is not valid."""
    try:
        raw = fmt.decode(data)
    except (msgspec.DecodeError, UnicodeDecodeError) as exc:
        raise InputError(Problem("", f"not valid {fmt.name}: {exc}", name)) from None
    if not isinstance(raw, dict):
        raise InputError(Problem("", "the top level must be a table / object", name))
    return raw


def read_table(path: str | Path, *, name: str | None = None, what: str = "file") -> dict[str, Any]:
    """The top-level table of a TOML or JSON file (by suffix) as builtins.

    Raises :class:`InputError` naming the file (``name``, default the path) when it cannot be
    read, has an unknown suffix, is not valid or does not hold a table.
    """
    name = str(path) if name is None else name
    fmt = format_of(path, what)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(Problem("", f"cannot read: {exc.strerror or exc}", name)) from None
    return decode_table(data, fmt, name)
