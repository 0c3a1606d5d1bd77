"""Catalogs: ``CatalogReference`` resolved through the scenario's ``CatalogLocations``.

A location is a ``Directory path`` relative to the scenario file's folder (absolute paths are
used as they are). As the standard defines it, the path names a folder whose ``.xosc`` files
hold ``Catalog`` elements; openPASS writes the path of the catalog *file* itself, and that is
read too. An entry is looked up by the ``Catalog name`` (``catalogName``) and the entry's
``name`` (``entryName``); its ``ParameterDeclarations`` give defaults that the reference's
``ParameterAssignments`` replace (the assigned values are resolved where the reference stands).
Each reference gets its own copy of the entry, so one entry can serve two vehicles.
"""

from __future__ import annotations

from pathlib import Path as FsPath

from crashviz.io.openscenario.expressions import Scope, declared_name
from crashviz.io.openscenario.xmltree import Node, assign_scopes, clone, error, parse_file

__all__ = ["Catalogs"]

LOCATION_TAGS = (
    "VehicleCatalog",
    "ControllerCatalog",
    "PedestrianCatalog",
    "MiscObjectCatalog",
    "EnvironmentCatalog",
    "ManeuverCatalog",
    "TrajectoryCatalog",
    "RouteCatalog",
)


class Catalogs:
    """The catalogs a scenario's ``CatalogLocations`` point to, read on first use."""

    def __init__(self, root: Node, scenario: FsPath):
        self.base = scenario.parent
        self.locations: dict[str, tuple[Node, list[FsPath]]] = {}
        loc = root.first("CatalogLocations")
        if loc is not None:
            for kind in loc.children:
                directory = kind.first("Directory")
                if directory is None:
                    raise error(kind, "missing <Directory path=...>")
                raw = directory.text("path")
                path = FsPath(raw)
                if not path.is_absolute():
                    path = self.base / path
                self.locations.setdefault(kind.tag, (directory, []))[1].append(path)
        self._files: dict[FsPath, Node] = {}

    def _catalog_files(self, directory: Node, path: FsPath) -> list[FsPath]:
        if path.is_file():
            return [path]
        if path.is_dir():
            return sorted(p for p in path.iterdir() if p.suffix.lower() == ".xosc" and p.is_file())
        raise error(directory, f"path: {path}: no such catalog folder or file")

    def _catalog(self, file: FsPath) -> Node:
        if file not in self._files:
            self._files[file] = parse_file(file, "catalog")
        return self._files[file]

    def resolve(self, ref: Node, kind: str) -> Node:
        """The entry a ``CatalogReference`` names, its parameters assigned; ``kind`` is the
        location tag (``VehicleCatalog``, ``TrajectoryCatalog``, ...) to search."""
        name, entry = ref.text("catalogName"), ref.text("entryName")
        if not name or not entry:
            raise error(ref, "needs catalogName and entryName")
        if kind not in self.locations:
            raise error(ref, f"catalog {name!r}: the scenario's CatalogLocations has no <{kind}>")
        directory, paths = self.locations[kind]
        searched: list[str] = []
        found_catalog = False
        for path in paths:
            for file in self._catalog_files(directory, path):
                root = self._catalog(file)
                for catalog in root.all("Catalog"):
                    if catalog.attrib.get("name") != name:
                        continue
                    found_catalog = True
                    for item in catalog.children:
                        if item.attrib.get("name") == entry:
                            return self._instance(ref, root, item)
                searched.append(str(file))
        where = ", ".join(searched) or ", ".join(str(p) for p in paths)
        if not found_catalog:
            raise error(ref, f"no catalog named {name!r} in {where}")
        raise error(ref, f"catalog {name!r} has no entry {entry!r} (searched {where})")

    def _instance(self, ref: Node, root: Node, item: Node) -> Node:
        overrides: dict[str, str] = {}
        assign = ref.first("ParameterAssignments")
        for a in assign.all("ParameterAssignment") if assign is not None else []:
            if "parameterRef" not in a.attrib or "value" not in a.attrib:
                raise error(a, "needs parameterRef and value")
            overrides[declared_name(a.attrib["parameterRef"])] = a.text("value")
        copy = clone(item)
        file_scope: Scope | None = None
        if root.first("ParameterDeclarations") is not None:
            holder = clone(root)
            holder.children = [c for c in holder.children if c.tag == "ParameterDeclarations"]
            assign_scopes(holder, None)
            file_scope = holder.scope
        assign_scopes(copy, file_scope, overrides)
        return copy
