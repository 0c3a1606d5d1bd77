"""Write ``assets/car.glb``, the low-poly car the app draws (run: python assets/make_car.py).

The geometry is defined in :mod:`crashviz.app.carmesh` (unit footprint, front at +x, z up);
this script only exports it so the committed asset and the code cannot drift apart silently
(``tests/test_app_state.py`` checks the file against the generator).
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from crashviz.app.carmesh import build_car_parts
from crashviz.core.resources import require_source_tree

COLOURS = {
    "body": (170, 170, 180, 255),
    "wheels": (30, 30, 30, 255),
    "headlights": (255, 250, 220, 255),
    "taillights": (200, 20, 20, 255),
}


def main(out: Path | None = None) -> None:
    """Write the mesh to ``out`` (default: ``assets/car.glb`` of the source tree; an installed
    package has no source tree, and the shipped mesh is not rewritten)."""
    if out is None:
        out = require_source_tree("assets/make_car.py") / "assets" / "car.glb"
    scene = trimesh.Scene()
    for name, mesh in build_car_parts().items():
        mesh.visual.face_colors = COLOURS[name]
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    out.write_bytes(scene.export(file_type="glb"))


if __name__ == "__main__":
    main()
