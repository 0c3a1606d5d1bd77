"""A low-poly car mesh (built with trimesh) and its loader.

The mesh is normalised to a unit footprint: x in [-0.5, 0.5] (front at +x, ISO 8855), y in
[-0.5, 0.5], z in [0, 1] (ground to roof). The app scales it to each vehicle's length, width and
a nominal height, so one asset serves every case. The shape makes the front obvious from above
and from the side: a short low hood and a raked windscreen at the front, a taller boot at the
rear, white headlights at the front and red tail lights at the rear.

``assets/make_car.py`` writes the committed ``assets/car.glb`` from :func:`build_car_parts`;
:func:`load_car_parts` reads that file (shipped as package data); a file that lacks a part is
rebuilt in memory with a warning, a missing file is an incomplete install and raises.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from crashviz.core import resources

PART_NAMES = ("body", "wheels", "headlights", "taillights")
"""Geometry names inside ``car.glb``; the app draws each part with its own colour."""

CAR_HEIGHT = 1.45
"""Nominal roof height [m] the unit mesh is scaled to (vehicle data carry no height)."""


def asset_path() -> Path:
    """Path of the shipped ``car.glb`` (``assets/`` in the repository, package data installed)."""
    return resources.asset_path("car.glb")


def _side_profile() -> np.ndarray:
    """Side silhouette (x forward, z up) of the body, unit length, counter-clockwise."""
    # Points chosen by eye from a compact hatchback: bumper height 0.18, hood 0.45, roof 1.0.
    return np.array(
        [
            [-0.50, 0.16],  # rear bumper bottom
            [0.50, 0.16],  # front bumper bottom
            [0.50, 0.40],  # front bumper top
            [0.44, 0.47],  # nose
            [0.20, 0.52],  # hood rear edge (windscreen base)
            [0.04, 0.96],  # windscreen top
            [-0.28, 0.98],  # roof rear
            [-0.44, 0.70],  # rear window base
            [-0.50, 0.62],  # boot lid
        ]
    )


def _extrude_star_profile(profile: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Extrude an (x, z) silhouette along y into a closed mesh: (vertices, faces).

    The caps are fans from the centroid, which is valid because the silhouette is star-shaped
    about it (checked); that keeps trimesh's optional triangulation engines out of the way.
    """
    n = len(profile)
    kernel = profile.mean(axis=0)
    # Every fan triangle must turn counter-clockwise, else the centroid does not see the whole
    # outline and the cap would fold over itself.
    a = profile - kernel
    b = np.roll(profile, -1, axis=0) - kernel
    if np.any(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] <= 0.0):
        raise ValueError("car silhouette is not star-shaped about its centroid")
    half = 0.5 * width
    ring = np.vstack([profile, kernel[None, :]])  # index n is the cap centre
    left = np.column_stack([ring[:, 0], np.full(n + 1, half), ring[:, 1]])
    right = np.column_stack([ring[:, 0], np.full(n + 1, -half), ring[:, 1]])
    vertices = np.vstack([left, right])
    r = n + 1  # offset of the right-hand ring
    faces = []
    for i in range(n):
        j = (i + 1) % n
        # Profile is CCW in (x, z); seen from +y that is clockwise, so the left cap (normal +y)
        # takes (centre, j, i) and the right cap (normal -y) (centre, i, j).
        faces.append((n, j, i))
        faces.append((r + n, r + i, r + j))
        faces.append((i, j, r + j))
        faces.append((i, r + j, r + i))
    return vertices, np.asarray(faces, dtype=np.int64)


def build_car_parts():
    """The car as a dict of trimesh meshes keyed by :data:`PART_NAMES`, unit footprint."""
    import trimesh

    body = trimesh.Trimesh(*_extrude_star_profile(_side_profile(), width=0.92), process=True)

    # Wheels: radius 0.3 m on a nominal 4.4 m x 1.45 m car, expressed in unit coordinates.
    rx, rz = 0.30 / 4.4, 0.30 / CAR_HEIGHT
    wheels = []
    for x in (0.31, -0.31):
        for y in (0.40, -0.40):
            w = trimesh.creation.cylinder(radius=1.0, height=0.16, sections=12)
            w.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
            w.apply_scale([rx, 1.0, rz])
            w.apply_translation([x, y, rz])
            wheels.append(w)
    wheel_mesh = trimesh.util.concatenate(wheels)

    def lamp(x: float, y: float, z: float) -> trimesh.Trimesh:
        box = trimesh.creation.box(extents=[0.03, 0.18, 0.07])
        box.apply_translation([x, y, z])
        return box

    headlights = trimesh.util.concatenate([lamp(0.495, 0.32, 0.37), lamp(0.495, -0.32, 0.37)])
    taillights = trimesh.util.concatenate([lamp(-0.495, 0.34, 0.55), lamp(-0.495, -0.34, 0.55)])
    return {"body": body, "wheels": wheel_mesh, "headlights": headlights, "taillights": taillights}


def load_car_parts(path: Path | None = None):
    """Read the car parts from ``car.glb`` (:func:`asset_path` unless ``path`` is given).

    Raises :class:`crashviz.core.resources.MissingResource` when the file is absent; a file without
    every part in :data:`PART_NAMES` warns and builds the mesh in memory instead.
    """
    import trimesh

    path = asset_path() if path is None else path
    if not path.is_file():
        raise resources.MissingResource(f"{path}: car mesh missing")
    scene = trimesh.load(path, force="scene")
    # force="scene" always gives a Scene; trimesh annotates load() as any Geometry.
    assert isinstance(scene, trimesh.Scene)
    parts = {}
    for name in PART_NAMES:
        geom = scene.geometry.get(name)
        if geom is None:
            break
        # glTF is y-up; trimesh applies the node transforms in dump(), so read the
        # geometry through the scene graph to get back our z-up frame.
        transform, geom_name = scene.graph.get(name)
        mesh = scene.geometry[geom_name].copy()
        mesh.apply_transform(transform)
        parts[name] = mesh
    else:
        return parts
    warnings.warn(f"{path}: lacks car part {name!r}; building the mesh in memory", stacklevel=2)
    return build_car_parts()


def car_vertices(mesh, length: float, width: float, cog_to_front: float) -> np.ndarray:
    """Vertices [m] of one unit part scaled to a vehicle and placed with its CoG at the origin."""
    v = np.asarray(mesh.vertices, dtype=float) * np.array([length, width, CAR_HEIGHT])
    v[:, 0] += cog_to_front - 0.5 * length  # unit mesh is centred on the footprint centre
    return v
