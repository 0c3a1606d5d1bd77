"""Validation of .xosc and .xodr files against the ASAM XSDs (test-time dependencies).

Uses ``xmlschema`` with the XSDs that the ``scenariogeneration`` distribution installs
(``schemas/OpenSCENARIO_1_2.xsd``, ``schemas/opendrive_17_core.xsd``), both in the ``test`` extra.
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path as FsPath
from typing import Any

__all__ = ["SCHEMAS", "schema_file", "validate_file"]

SCHEMAS = {
    "OpenSCENARIO": "schemas/OpenSCENARIO_1_2.xsd",
    "OpenDRIVE": "schemas/opendrive_17_core.xsd",
}


def schema_file(root_tag: str) -> FsPath:
    """The ASAM XSD for a document root (``OpenSCENARIO`` 1.2 or ``OpenDRIVE`` 1.7) as the
    ``scenariogeneration`` distribution installs it (a top-level ``schemas/`` data folder, not
    inside the package, so it is located through the distribution's file list)."""
    try:
        dist = importlib.metadata.distribution("scenariogeneration")
    except importlib.metadata.PackageNotFoundError:
        raise FileNotFoundError(
            "the ASAM XSDs come with scenariogeneration: pip install 'crashviz[test]'"
        ) from None
    rel = SCHEMAS[root_tag]
    listed = {str(f) for f in dist.files or ()}
    path = FsPath(str(dist.locate_file(rel)))
    if rel not in listed or not path.is_file():
        raise FileNotFoundError(f"{rel}: not in the installed scenariogeneration")
    return path


_SCHEMA_CACHE: dict[str, Any] = {}


def validate_file(path: FsPath | str) -> list[str]:
    """Every XSD violation of an .xosc (OpenSCENARIO 1.2) or .xodr (OpenDRIVE 1.7) file, as
    ``file: line N: reason`` ([] if valid). Needs ``xmlschema`` and ``scenariogeneration``."""
    import xmlschema  # heavy, and only the validation needs it

    path = FsPath(path)
    tag = ET.parse(path).getroot().tag
    if tag not in SCHEMAS:
        return [f"{path}: root element <{tag}> is neither OpenSCENARIO nor OpenDRIVE"]
    if tag not in _SCHEMA_CACHE:
        _SCHEMA_CACHE[tag] = xmlschema.XMLSchema(str(schema_file(tag)))
    out = []
    for err in _SCHEMA_CACHE[tag].iter_errors(str(path)):
        line = getattr(err, "sourceline", None)
        where = f"line {line}: " if line else ""
        out.append(f"{path}: {where}{err.path}: {err.reason}")
    return out


# --------------------------------------------------------------------------------------------
# Import: an expat tree with line numbers and resolved parameters
# --------------------------------------------------------------------------------------------
