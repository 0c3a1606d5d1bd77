"""The command-line flags of the simulation parameters, generated from their one declaration.

:mod:`crashviz.core.params` declares every parameter once (default, limits, description with the
unit); this module turns those declarations into argparse flags, one argument group per
component and one flag per parameter (``--ttc-threshold``, ``--opening-deg``,
``--fcw-reaction-time``: the field name, with the component's prefix where two components share
a name), and reads the given flags back into a :class:`~crashviz.core.params.SimParams`.
"""

from __future__ import annotations

import argparse
from typing import Any

import msgspec
from msgspec import inspect as mi

from crashviz.core import params

__all__ = ["add_flags", "flag_values"]


def _flag(cls: type[params.Component], f: mi.Field) -> str:
    return "--" + (cls.prefix + f.name).replace("_", "-")


def add_flags(parser: argparse.ArgumentParser) -> None:
    """One argument group per component, one flag per parameter, help with the default."""
    for cls in params.components():
        g = parser.add_argument_group(cls.title or cls.component)
        for f in params.parameters(cls):
            t = params.unwrap(f.type)
            dest = cls.component + "." + f.name
            default = f.default if f.default is not msgspec.NODEFAULT else None
            text = params.description(f)
            if default is not None and "(default" not in text:
                shown = f"{default:g}" if isinstance(default, int | float) else str(default)
                text += f" (default {shown})"
            if isinstance(t, mi.LiteralType):
                g.add_argument(
                    _flag(cls, f),
                    dest=dest,
                    choices=list(t.values),
                    help=text,
                )
            elif isinstance(t, mi.TupleType):
                g.add_argument(
                    _flag(cls, f),
                    dest=dest,
                    type=float,
                    nargs=len(t.item_types),
                    metavar=("X", "Y"),
                    help=text,
                )
            else:
                kind = int if isinstance(t, mi.IntType) else float
                g.add_argument(
                    _flag(cls, f), dest=dest, type=kind, metavar=f.name.upper(), help=text
                )


def flag_values(args: argparse.Namespace, base: params.SimParams) -> params.SimParams:
    """``base`` with every flag of :func:`add_flags` that was given; ValueError names the flag."""
    changes: dict[str, dict[str, Any]] = {}
    for cls in params.components():
        for f in params.parameters(cls):
            value = getattr(args, cls.component + "." + f.name, None)
            if value is None:
                continue
            problem = params.value_problem(
                list(value) if isinstance(value, list) else value, f.type
            )
            if problem is not None:
                raise ValueError(f"{_flag(cls, f)}: {problem}")
            changes.setdefault(cls.component, {})[f.name] = params.coerce(value, f.type)
    out = msgspec.structs.replace(base, **changes.pop("simulation", {}))
    for name, kw in changes.items():
        out = params.with_part(out, msgspec.structs.replace(out.part(name), **kw))
    return out
