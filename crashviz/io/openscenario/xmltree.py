"""An expat element tree that knows each element's file, line and parameter scope.

Attributes are kept as written; :meth:`Node.get` resolves a parameter reference or an expression
(:mod:`crashviz.io.openscenario.expressions`) when crashviz reads the attribute, so what crashviz
never reads is never evaluated. Errors name the file, the element's line and the element:
``file.xosc: line 12: <LanePosition>: why``.
"""

from __future__ import annotations

import copy
import xml.parsers.expat
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path as FsPath

from crashviz.core.errors import InputError, Problem
from crashviz.io.openscenario.expressions import ExpressionError, Scope, declared_name, resolve

__all__ = ["Node", "ScenarioError", "assign_scopes", "clone", "error", "parse_file", "parse_xml"]


class ScenarioError(InputError):
    """An OpenSCENARIO file crashviz cannot read or represent; each :class:`Problem` names the
    file, ``line N: <Element>`` and the rule."""


@dataclass(eq=False)
class Node:
    """One XML element: tag, attributes as written, children, file and line, parameter scope."""

    tag: str
    attrib: dict[str, str]
    line: int
    source: str
    children: list[Node] = field(default_factory=list)
    scope: Scope | None = None

    def all(self, tag: str) -> list[Node]:
        return [c for c in self.children if c.tag == tag]

    def first(self, tag: str) -> Node | None:
        return next((c for c in self.children if c.tag == tag), None)

    def iter(self) -> Iterator[Node]:
        yield self
        for c in self.children:
            yield from c.iter()

    def has(self, key: str) -> bool:
        return key in self.attrib

    def get(self, key: str, default: str | None = None) -> str | None:
        """The attribute's value with parameters and expressions resolved (``default`` if the
        attribute is absent); raises :class:`ScenarioError` naming the element and attribute."""
        raw = self.attrib.get(key)
        if raw is None:
            return default
        if not raw.startswith("$"):
            return raw
        try:
            return resolve(raw, self.scope or Scope())
        except ExpressionError as exc:
            raise error(self, f"{key}: {exc}") from None

    def text(self, key: str, default: str = "") -> str:
        value = self.get(key)
        return default if value is None else value


def error(node: Node, rule: str) -> ScenarioError:
    return ScenarioError(Problem(f"line {node.line}: <{node.tag}>", rule, node.source))


def parse_xml(data: bytes, name: str, error_class: type[InputError] | None = None) -> Node:
    """The root element of an XML document (raises ``error_class``, by default
    :class:`ScenarioError`, if it is not well formed)."""
    parser = xml.parsers.expat.ParserCreate()
    stack: list[Node] = []
    roots: list[Node] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = Node(tag, dict(attrs), parser.CurrentLineNumber, name)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise (error_class or ScenarioError)(
            Problem(f"line {exc.lineno}", f"not well-formed XML ({exc})", name)
        ) from None
    return roots[0]


def parse_file(path: FsPath | str, what: str = "file") -> Node:
    """Parse a file; an unreadable file is a :class:`ScenarioError` naming it."""
    path = FsPath(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(
            Problem("", f"cannot read the {what}: {exc.strerror or exc}", str(path))
        ) from None
    return parse_xml(data, str(path))


def _declarations(node: Node) -> dict[str, str] | None:
    decls = node.first("ParameterDeclarations")
    if decls is None:
        return None
    values: dict[str, str] = {}
    for d in decls.all("ParameterDeclaration"):
        if "name" not in d.attrib or "value" not in d.attrib:
            raise error(d, "needs a name and a value")
        values[declared_name(d.attrib["name"])] = d.attrib["value"]
    return values


def assign_scopes(node: Node, scope: Scope | None, overrides: dict[str, str] | None = None) -> None:
    """Give ``node`` and its subtree their parameter scopes: an element with
    ``ParameterDeclarations`` opens a scope over ``scope`` for itself and its children;
    ``overrides`` (already resolved values, a catalog reference's ``ParameterAssignments``)
    replace declared defaults of ``node``'s own declarations."""
    values = _declarations(node)
    if values is not None or overrides:
        values = dict(values or {})
        if overrides:
            unknown = sorted(set(overrides) - set(values))
            if unknown:
                raise error(node, f"no parameter ${unknown[0]} declared to assign")
            values.update(overrides)
        scope = Scope(values, scope)
    node.scope = scope
    for child in node.children:
        assign_scopes(child, scope)


def clone(node: Node) -> Node:
    """A deep copy of a subtree (a catalog entry used twice gets two scopes)."""
    return copy.deepcopy(node)
