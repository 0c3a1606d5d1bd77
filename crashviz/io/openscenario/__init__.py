"""ASAM OpenSCENARIO 1.x in and out: cases and simulated runs as trajectory-based scenarios.

Modules:

- :mod:`~crashviz.io.openscenario.writer`: export (:func:`export_case`, :func:`export_run`):
  ``<id>.xosc`` (OpenSCENARIO 1.2) and ``<id>.xodr`` (OpenDRIVE 1.7) for the road lines; the
  entity's position is the rear-axle centre, as the standard defines the reference point;
- :mod:`~crashviz.io.openscenario.mapping`: import (:func:`import_scenario`,
  :func:`scenario_data`): entities, storyboard, triggers on the open-loop timeline, the
  vehicle's CoG from its reference point;
- :mod:`~crashviz.io.openscenario.xmltree` (an expat tree that knows lines and parameter scopes),
  :mod:`~crashviz.io.openscenario.expressions` (parameters and ``${...}`` expressions, evaluated
  only in attributes crashviz reads), :mod:`~crashviz.io.openscenario.catalogs`
  (``CatalogReference``), :mod:`~crashviz.io.openscenario.positions` and
  :mod:`~crashviz.io.openscenario.opendrive` (world, lane, road and relative positions),
  :mod:`~crashviz.io.openscenario.paths` (polylines as straight legs, sampled data smoothed,
  clothoids), :mod:`~crashviz.io.openscenario.schema` (XSD validation, test-time).

Frames: OpenSCENARIO's world frame is crashviz's ground frame (x, y, z up; heading ``h``
counter-clockwise from +x, radians; SI units). What crashviz cannot represent raises
:class:`ScenarioError` naming the file, the element and its line (``file.xosc: line 12:
<LanePosition>: ...``). docs/openscenario.md has the element-by-element mapping and what
esmini and CARLA do with an export.
"""

from __future__ import annotations

from crashviz.io.openscenario.mapping import (
    IMPORT_DEFAULTS,
    import_scenario,
    read_scenario,
    scenario_data,
)
from crashviz.io.openscenario.schema import schema_file, validate_file
from crashviz.io.openscenario.writer import (
    DEFAULT_SPACING,
    case_times,
    export_case,
    export_run,
    opendrive_xml,
    reference_offset,
    scenario_xml,
)
from crashviz.io.openscenario.xmltree import ScenarioError

__all__ = [
    "DEFAULT_SPACING",
    "IMPORT_DEFAULTS",
    "ScenarioError",
    "case_times",
    "export_case",
    "export_run",
    "import_scenario",
    "opendrive_xml",
    "read_scenario",
    "reference_offset",
    "scenario_data",
    "scenario_xml",
    "schema_file",
    "validate_file",
]
