"""Scene drawing for the app: small functions that take a viser ``SceneApi`` and return handles.

Nothing here computes physics: the explorer scene draws what an :class:`~crashviz.app.state.AppState`
holds. Handles are created once per case and then updated in place (``handle.points = ...``),
which keeps a redraw to a handful of small messages while the POI is dragged.

Scales (documented in docs/app.md): velocity arrows are drawn as the distance covered in
:data:`ARROW_TIME` seconds; the impulse arrow as the delta-v it gives vehicle 1 over the same time,
so it is directly comparable with vehicle 1's velocity arrows.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely

from crashviz.app.carmesh import PART_NAMES, car_vertices, load_car_parts
from crashviz.app.speedunit import speed_value
from crashviz.app.state import AppState, SensitivityMap
from crashviz.htmltext import esc
from crashviz.units import kmh_to_ms

if TYPE_CHECKING:  # viser is imported by the app at run time; the scene only needs its types
    import viser

ARROW_TIME = 0.15
"""Velocity arrows show the distance travelled in this time [s] (13.9 m/s -> 2.1 m)."""

VEHICLE_COLOURS = ((31, 119, 180), (230, 120, 20))
"""Vehicle 1 blue, vehicle 2 orange (matplotlib tab10), used for every per-vehicle element."""

PRE_COLOURS = ((15, 60, 120), (150, 70, 0))
"""Darker shades for pre-crash velocity arrows (they lie over the translucent cars)."""

POST_COLOURS = ((0, 200, 230), (255, 215, 0))
"""Post-crash velocity arrows: cyan for vehicle 1, yellow for vehicle 2, each drawn over a black
rim (:data:`ARROW_RIM`) so it stands out against its own car (a light blue on the blue car did
not)."""

ARROW_RIM = (0, 0, 0)
"""Colour of the rim drawn under the post-crash arrows."""

ARROW_Z = 1.6
"""Height [m] of arrows, contact plane and gizmo: just above the roofs, so a top view shows them."""

PATH_Z = 0.06
"""Height [m] of the post-crash paths, rest outlines and impact markers: just above the road."""

RECORDED_COLOUR = (60, 60, 60)
"""Dashed dark grey: the rest outlines recorded at the scene (the simulated ones are solid, in
the vehicle's colour), so the rest-position error shows as the gap between the two."""

SECONDARY_COLOUR = (200, 30, 160)
"""Magenta crosses: the POIs of secondary impacts in the post-crash phase."""

IMPULSE_COLOUR = (120, 40, 200)
"""Violet: the impulse on vehicle 1. Not red or green: the POI gizmo's axes are red (along the
contact plane) and green (along the normal, where the impulse mostly points), and viser does not
let a gizmo be recoloured."""

PLANE_COLOUR = (0, 0, 0)
"""Black: the contact plane, drawn longer (:data:`PLANE_HALF` each side) than the gizmo's red
axis, so it shows beyond the gizmo in both directions."""

PLANE_HALF = 4.0
"""Half length [m] of the contact-plane line."""

OVERLAP_COLOUR = (0, 140, 90)
PART_COLOURS = {"wheels": (35, 35, 35), "headlights": (255, 250, 210), "taillights": (200, 20, 20)}
OCCLUDER_COLOURS = {
    "building": (150, 150, 160),
    "wall": (140, 120, 110),
    "vegetation": (90, 150, 80),
    "parked_vehicle": (150, 150, 150),
    "other": (150, 150, 160),
}
"""Occluder colours by the case schema's kinds (``crashviz.case.Occluder.kind``); parked
vehicles are drawn as cars (:func:`add_parked_car`) in this neutral grey."""

OCCLUDER_HEIGHTS = {"vegetation": 1.6, "wall": 2.0}
"""Heights [m] of the extruded occluders (4 m otherwise); parked cars use the car mesh."""

SCALE_BAR_COLOUR = (0, 0, 0)

GIZMO_SCALE = 2.5
"""Size of the POI gizmo (viser's transform-controls scale)."""

MAP_Z = 1.5
"""Height [m] of the sensitivity map: above the cars (their roofs are at
:data:`crashviz.app.carmesh.CAR_HEIGHT`), below the arrows; the car outlines are drawn over it."""

CONTOUR_COLOUR = (40, 40, 40)

_CAR_PARTS = None


def car_parts():
    """The car mesh parts, loaded once per process (they are read-only)."""
    global _CAR_PARTS
    if _CAR_PARTS is None:
        _CAR_PARTS = load_car_parts()
    return _CAR_PARTS


def yaw_wxyz(angle: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` [rad] about +z."""
    return (math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle))


def wxyz_yaw(wxyz) -> float:
    """Yaw [rad] of a quaternion: the heading its x axis takes in the ground plane."""
    w, x, y, z = (float(c) for c in wxyz)
    # First column of the rotation matrix, projected on the ground plane.
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    return math.atan2(r10, r00)


def add_car(
    scene: viser.SceneApi, name: str, vehicle, colour, *, opacity: float | None = None
) -> viser.FrameHandle:
    """One vehicle as a frame at its CoG holding the car parts; returns the frame handle."""
    frame = scene.add_frame(
        name,
        show_axes=False,
        position=(*vehicle.position, 0.0),
        wxyz=yaw_wxyz(vehicle.heading),
    )
    for part in PART_NAMES:
        mesh = car_parts()[part]
        scene.add_mesh_simple(
            f"{name}/{part}",
            vertices=car_vertices(mesh, vehicle.length, vehicle.width, vehicle.cog_to_front),
            faces=np.asarray(mesh.faces, dtype=np.uint32),
            color=colour if part == "body" else PART_COLOURS[part],
            opacity=opacity,
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
        )
    return frame


PANEL_PX = 400
"""Pixels of the canvas's right edge covered by the control panel (viser's floating panel at
``control_width="large"``: 24 em of 16 px, plus its margin); a top-down framing keeps what it
frames left of it."""


@dataclass(frozen=True)
class TopDownFrame:
    """A straight-down camera: it looks at ``look_at`` [m] from ``height`` [m] above the ground;
    ``px_per_m`` is the scale at the ground, ``half_size`` [m] the half width and half height of
    the ground seen by the whole canvas, ``visible`` the (x0, x1, y0, y1) [m] ground box left of
    the panel."""

    look_at: tuple[float, float]
    height: float
    px_per_m: float
    half_size: tuple[float, float]
    visible: tuple[float, float, float, float]

    @property
    def position(self) -> tuple[float, float, float]:
        """Camera position: above ``look_at``, a hair to -y so the screen's up stays +y
        (exactly overhead, viser's +z up direction would leave the roll undefined)."""
        x, y = self.look_at
        return (x, y - 1e-4 * self.height, self.height)


TOPDOWN_MAX_PX_PER_M = 45.0
"""The closest the top-down view comes [px per m of ground]: a 4.5 m car is about 200 px long
and 1080 px show 24 m of ground, so the road, the occluders and the cars' surroundings stay in
view round a small collision (at 80 px/m the 5 m sensitivity map filled most of the view)."""


def topdown_frame(
    points,
    *,
    image_size: tuple[int, int] = (1920, 1080),
    fov: float = math.radians(50.0),
    margin: float = 2.5,
    panel_px: int = PANEL_PX,
    max_px_per_m: float = TOPDOWN_MAX_PX_PER_M,
) -> TopDownFrame:
    """A top-down camera that frames ``points`` (N, 2) [m] with ``margin`` [m] all round in the
    part of an ``image_size`` (width, height) [px] canvas the panel leaves free.

    A pinhole camera of vertical field of view ``fov`` [rad] at height h shows the ground at
    f / h pixels per metre with f = (H / 2) / tan(fov / 2); the height is the smallest that fits
    the box of the points both across the free width (W - panel) and the height H, and never so
    low that the scale exceeds ``max_px_per_m`` (a single point would fill the screen). The
    look-at point is moved right by half the panel's width so the box sits in the middle of the
    free part. The replay can frame its vehicles and occluders with this too.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        pts = np.zeros((1, 2))
    w_px, h_px = (max(int(image_size[0]), 1), max(int(image_size[1]), 1))
    free = w_px - panel_px if w_px > 2 * panel_px else w_px
    shift_px = 0.5 * (w_px - free)
    focal = 0.5 * h_px / math.tan(0.5 * fov)
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    span = hi - lo
    height = max(focal * span[0] / free, focal * span[1] / h_px, focal / max_px_per_m)
    ppm = focal / height
    centre = 0.5 * (lo + hi)
    look = (float(centre[0] + shift_px / ppm), float(centre[1]))
    half = (0.5 * w_px / ppm, 0.5 * h_px / ppm)
    visible = (
        look[0] - half[0],
        look[0] - half[0] + free / ppm,
        look[1] - half[1],
        look[1] + half[1],
    )
    return TopDownFrame(look, float(height), float(ppm), half, visible)


def apply_topdown(camera, frame: TopDownFrame) -> None:
    """Point a viser camera (``client.camera``) straight down as ``frame`` says: position first,
    then look_at (in the other order the client keeps the orientation aimed from the old
    position)."""
    camera.up_direction = (0.0, 0.0, 1.0)
    camera.position = frame.position
    camera.look_at = (*frame.look_at, 0.0)


def scale_bar_length(visible_width: float) -> float:
    """A 1-2-5 bar length [m]: the largest that is at most a fifth of the visible width."""
    target = max(visible_width / 5.0, 1e-3)
    p = 10.0 ** math.floor(math.log10(target))
    return max(m * p for m in (1.0, 2.0, 5.0) if m * p <= target + 1e-12)


def scale_bar_segments(frame: TopDownFrame, z: float = 0.08) -> tuple[np.ndarray, float, tuple]:
    """Segments (3, 2, 3) of a scale bar (bar and two end ticks) in the lower left of the
    visible ground, its length [m] and the label position."""
    x0, x1, y0, y1 = frame.visible
    length = scale_bar_length(x1 - x0)
    pad = 0.06 * (y1 - y0)
    a = np.array([x0 + pad, y0 + pad])
    b = a + (length, 0.0)
    tick = 0.25 * pad
    seg = np.array(
        [[a, b], [a - (0, tick), a + (0, tick)], [b - (0, tick), b + (0, tick)]], dtype=float
    )
    seg3 = np.concatenate([seg, np.full((3, 2, 1), z)], axis=2).astype(np.float32)
    return seg3, length, (float(0.5 * (a[0] + b[0])), float(a[1] + tick), z)


def contour_segments(xs, ys, values, levels) -> np.ndarray:
    """Iso-lines of ``values[j, i]`` (at ``(xs[i], ys[j])``) at each level, by marching squares
    with linear interpolation along the cell edges: segments (N, 2, 2) [m]. Cells with a NaN
    corner are skipped; the two saddle cases join the corners' crossings pairwise."""
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    v = np.asarray(values, dtype=float)
    gx, gy = np.meshgrid(xs, ys)
    # cell corners counter-clockwise: (j, i), (j, i+1), (j+1, i+1), (j+1, i)
    cv = np.stack([v[:-1, :-1], v[:-1, 1:], v[1:, 1:], v[1:, :-1]], axis=-1)
    cx = np.stack([gx[:-1, :-1], gx[:-1, 1:], gx[1:, 1:], gx[1:, :-1]], axis=-1)
    cy = np.stack([gy[:-1, :-1], gy[:-1, 1:], gy[1:, 1:], gy[1:, :-1]], axis=-1)
    ok = np.all(np.isfinite(cv), axis=-1)
    out = []
    for level in levels:
        above = cv > level
        pts = []  # crossing point per edge (k -> k+1), NaN where the edge is not crossed
        for k in range(4):
            k2 = (k + 1) % 4
            va, vb = cv[..., k], cv[..., k2]
            crossed = ok & (above[..., k] != above[..., k2])
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(crossed, (level - va) / (vb - va), np.nan)
            pts.append(
                np.stack(
                    [
                        cx[..., k] + f * (cx[..., k2] - cx[..., k]),
                        cy[..., k] + f * (cy[..., k2] - cy[..., k]),
                    ],
                    axis=-1,
                )
            )
        e = np.stack(pts, axis=-2)  # (J, I, 4 edges, 2)
        has = np.isfinite(e[..., 0])
        n = has.sum(axis=-1)
        two = n == 2
        if np.any(two):
            idx = np.argsort(~has[two], axis=-1, kind="stable")[:, :2]
            sel = np.take_along_axis(e[two], idx[..., None], axis=1)
            out.append(sel)
        four = n == 4
        if np.any(four):
            q = e[four]
            out.append(np.stack([q[:, 0], q[:, 1]], axis=1))
            out.append(np.stack([q[:, 2], q[:, 3]], axis=1))
    if not out:
        return np.zeros((0, 2, 2))
    return np.concatenate(out, axis=0)


def contour_levels(lo: float, hi: float, max_lines: int = 12) -> tuple[np.ndarray, float]:
    """Contour levels at a 1-2-5 step [same unit as lo, hi] giving at most ``max_lines``."""
    span = max(float(hi) - float(lo), 1e-9)
    raw = span / max_lines
    p = 10.0 ** math.floor(math.log10(raw))
    step = next(m * p for m in (1.0, 2.0, 5.0, 10.0) if m * p >= raw - 1e-12)
    first = math.ceil(lo / step) * step
    return np.arange(first, hi + 1e-9, step), step


GRID_CELL_COLOUR = (200, 200, 200)
"""The ground grid's 1 m lines (light grey on the white background)."""
GRID_SECTION_COLOUR = (150, 150, 150)
"""The ground grid's 10 m lines."""


@dataclass
class GroundGrid:
    """The ground grid as two line-segment nodes (1 m cells, 10 m sections).

    Not viser's ``add_grid``: its grid is a full-screen fragment shader, and with software WebGL
    (headless browsers, remote desktops, a projector laptop without a GPU) one frame of it takes
    0.4-0.7 s at 1920 x 1080, which made every interaction and the browser tests crawl. Thin
    line segments cost a few ms.
    """

    name: str
    cells: viser.LineSegmentsHandle
    sections: viser.LineSegmentsHandle
    cell_color: tuple[int, int, int] = GRID_CELL_COLOUR
    section_color: tuple[int, int, int] = GRID_SECTION_COLOUR

    @property
    def visible(self) -> bool:
        return bool(self.cells.visible)

    @visible.setter
    def visible(self, v: bool) -> None:
        self.cells.visible = self.sections.visible = bool(v)

    def remove(self) -> None:
        self.cells.remove()
        self.sections.remove()


def grid_segments(
    centre: tuple[float, float],
    size: float,
    step: float,
    z: float,
    *,
    skip: float = 0.0,
    snap: float = 10.0,
) -> np.ndarray:
    """Segments (N, 2, 3) of a square grid of lines every ``step`` [m] over ``size`` [m]
    round ``centre`` (its corner snapped to whole ``snap`` metres, so cells and sections line
    up), leaving out the lines on multiples of ``skip``."""
    half = 0.5 * size
    lo = [math.floor((c - half) / snap) * snap for c in centre]
    n = int(round(size / step)) + 1
    segs = []
    for k in range(n):
        for axis in (0, 1):
            a = lo[axis] + k * step
            if skip and abs(a / skip - round(a / skip)) < 1e-9:
                continue
            o = lo[1 - axis]
            p, q = [a, o], [a, o + (n - 1) * step]
            if axis == 1:
                p, q = p[::-1], q[::-1]
            segs.append([[p[0], p[1], z], [q[0], q[1], z]])
    return np.asarray(segs, dtype=np.float32).reshape(-1, 2, 3)


def add_ground(
    scene: viser.SceneApi, centre: tuple[float, float], size: float = 80.0
) -> GroundGrid:
    """Ground grid (1 m cells, 10 m sections) centred on the collision, drawn as lines (see
    :class:`GroundGrid` for why not viser's grid)."""
    z = -0.005
    cells = scene.add_line_segments(
        "/ground/cells",
        grid_segments(centre, size, 1.0, z, skip=10.0),
        GRID_CELL_COLOUR,
        thickness=0.02,
    )
    sections = scene.add_line_segments(
        "/ground/sections",
        grid_segments(centre, size, 10.0, z),
        GRID_SECTION_COLOUR,
        thickness=0.05,
    )
    return GroundGrid("/ground", cells, sections)


def oriented_rectangle(polygon) -> tuple[float, float, float, float, float]:
    """(x, y, heading, length, width) of a car-like footprint: centre of the corners, heading of
    the longest edge, its length and the mean distance across (for the 4-corner polygons the
    case library gives parked vehicles; any polygon gets its longest-edge box)."""
    poly = np.asarray(polygon, dtype=float)
    edges = np.roll(poly, -1, axis=0) - poly
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    k = int(np.argmax(lengths))
    u = edges[k] / max(float(lengths[k]), 1e-9)
    w = np.array([-u[1], u[0]])
    c = poly.mean(axis=0)
    along = (poly - c) @ u
    across = (poly - c) @ w
    length = float(along.max() - along.min())
    width = float(across.max() - across.min())
    centre = c + u * 0.5 * (along.max() + along.min()) + w * 0.5 * (across.max() + across.min())
    return float(centre[0]), float(centre[1]), math.atan2(u[1], u[0]), length, width


@dataclass(frozen=True)
class _ParkedCar:
    """What :func:`add_car` reads of a vehicle, for a parked car fitted to its footprint."""

    position: tuple[float, float]
    heading: float
    length: float
    width: float
    cog_to_front: float


def add_parked_car(scene: viser.SceneApi, name: str, polygon) -> viser.FrameHandle:
    """A parked vehicle (occluder kind ``parked_vehicle``) as a grey car on its footprint."""
    x, y, h, length, width = oriented_rectangle(polygon)
    car = _ParkedCar((x, y), h, length, width, 0.5 * length)
    return add_car(scene, name, car, OCCLUDER_COLOURS["parked_vehicle"])


def add_occluders(
    scene: viser.SceneApi, occluders, prefix: str = "/world/occluders"
) -> list[viser.SceneNodeHandle]:
    """Occluders with their names: parked vehicles as grey cars on their footprints, the rest
    (buildings, walls, hedges) as extruded prisms. The explorer and the replay both draw the
    occluders through this function."""
    handles: list[viser.SceneNodeHandle] = []
    for k, (name, kind, polygon) in enumerate(occluders):
        poly = np.asarray(polygon, dtype=float)
        if kind in ("parked_vehicle", "vehicle"):
            handles.append(add_parked_car(scene, f"{prefix}/{k}", poly))
            height = 1.45
        else:
            height = OCCLUDER_HEIGHTS.get(kind, 4.0)
            v, f = _prism(poly, height)
            handles.append(
                scene.add_mesh_simple(
                    f"{prefix}/{k}",
                    vertices=v,
                    faces=f,
                    color=OCCLUDER_COLOURS.get(kind, (150, 150, 160)),
                    opacity=0.85,
                    flat_shading=True,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )
        c = poly.mean(axis=0)
        handles.append(
            scene.add_label(f"{prefix}/{k}_label", name, position=(c[0], c[1], height + 0.3))
        )
    return handles


def add_road(
    scene: viser.SceneApi, road, prefix: str = "/world/road"
) -> list[viser.SceneNodeHandle]:
    """Road geometry from the case, drawn as polylines and filled polygons when present.

    The case schema keeps ``road`` as optional drawing geometry; this accepts a mapping or object
    with ``polygons`` (filled asphalt) and ``lines`` (markings), each a list of ``[[x, y], ...]``,
    and ignores anything it does not recognise.
    """
    handles: list[viser.SceneNodeHandle] = []
    if road is None:
        return handles
    get = road.get if isinstance(road, dict) else (lambda k, d=None: getattr(road, k, d))
    for k, poly in enumerate(get("polygons", None) or ()):
        pts = _points_of(poly)
        if pts is None or len(pts) < 3:
            continue
        v = np.column_stack([pts, np.full(len(pts), 0.002)])
        faces = np.array([(0, i, i + 1) for i in range(1, len(pts) - 1)], dtype=np.uint32)
        handles.append(
            scene.add_mesh_simple(
                f"{prefix}/area{k}",
                vertices=v,
                faces=faces,
                color=(185, 185, 185),
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        )
    for k, line in enumerate(get("lines", None) or ()):
        pts = _points_of(line)
        if pts is None or len(pts) < 2:
            continue
        seg = np.stack([pts[:-1], pts[1:]], axis=1)
        seg3 = np.concatenate([seg, np.full((*seg.shape[:2], 1), 0.01)], axis=2)
        handles.append(
            scene.add_line_segments(f"{prefix}/line{k}", seg3, (250, 250, 250), thickness=0.15)
        )
    return handles


def _points_of(obj) -> np.ndarray | None:
    if isinstance(obj, dict):
        obj = obj.get("points", obj.get("polygon", obj.get("polyline")))
    elif hasattr(obj, "points"):
        obj = obj.points
    elif hasattr(obj, "polygon"):
        obj = obj.polygon
    try:
        pts = np.asarray(obj, dtype=float)
    except (TypeError, ValueError):
        return None
    return pts if pts.ndim == 2 and pts.shape[1] == 2 else None


def _prism(poly: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertical prism over a simple polygon, convex or not (an L-shaped building): the top is
    its constrained Delaunay triangulation, which stays inside the footprint."""
    n = len(poly)
    bottom = np.column_stack([poly, np.zeros(n)])
    top = np.column_stack([poly, np.full(n, height)])
    v = np.vstack([bottom, top])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, n + j), (i, n + j, n + i)]
    faces += [(n + a, n + b, n + c) for a, b, c in _triangles(poly)]
    return v, np.asarray(faces, dtype=np.uint32)


def _triangles(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles (vertex indices) covering a simple polygon (n, 2): shapely's constrained
    Delaunay triangulation, whose corners are the polygon's own vertices; a fan from vertex 0
    if the polygon is not valid (a fan covers a convex polygon, not a notch)."""
    n = len(poly)
    fan = [(0, i, i + 1) for i in range(1, n - 1)]
    shape = shapely.Polygon(poly)
    if n < 3 or not shape.is_valid:
        return fan
    index: dict[tuple[float, float], int] = {}
    for k, (x, y) in enumerate(np.asarray(poly, dtype=float)):
        index.setdefault((float(x), float(y)), k)
    out = []
    for tri in shapely.constrained_delaunay_triangles(shape).geoms:
        corners = [index.get((float(x), float(y)), -1) for x, y in tri.exterior.coords[:3]]
        if min(corners) < 0:
            return fan
        out.append((corners[0], corners[1], corners[2]))
    return out


def _segments3(pts: np.ndarray, z: float, *, closed: bool = False) -> np.ndarray:
    """Line segments (N, 2, 3) along a polyline (M, 2) at height ``z`` (closed: back to the
    first point); a single tiny segment for fewer than two points (viser needs one)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        c = pts[0] if len(pts) else np.zeros(2)
        pts = np.array([c, c + 1e-4])
    ends = np.roll(pts, -1, axis=0) if closed else pts[1:]
    starts = pts if closed else pts[:-1]
    seg = np.stack([starts, ends], axis=1)
    return np.concatenate([seg, np.full((*seg.shape[:2], 1), z)], axis=2).astype(np.float32)


def dashed_ring(corners: np.ndarray, z: float, dash: float = 0.35) -> np.ndarray:
    """Segments (N, 2, 3) of a dashed closed outline: each edge cut into dashes of about
    ``dash`` metres with equal gaps."""
    corners = np.asarray(corners, dtype=float)
    out = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        n = max(1, int(round(float(np.hypot(*(b - a))) / (2.0 * dash))))
        f = np.linspace(0.0, 1.0, 2 * n + 1)
        pts = a + f[:, None] * (b - a)
        out.append(np.stack([pts[0:-1:2], pts[1::2]], axis=1))
    seg = np.concatenate(out, axis=0)
    return np.concatenate([seg, np.full((*seg.shape[:2], 1), z)], axis=2).astype(np.float32)


def crosses(points, z: float, arm: float = 0.45) -> np.ndarray:
    """Segments (2 N, 2, 3) of an x-shaped marker at each point (N, 2)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    d1, d2 = np.array([arm, arm]), np.array([arm, -arm])
    seg = np.concatenate(
        [np.stack([pts - d1, pts + d1], axis=1), np.stack([pts - d2, pts + d2], axis=1)], axis=0
    )
    return np.concatenate([seg, np.full((*seg.shape[:2], 1), z)], axis=2).astype(np.float32)


def _arrows3(starts: np.ndarray, ends: np.ndarray, z: float) -> np.ndarray:
    pts = np.stack([starts, ends], axis=1)  # (N, 2, 2)
    out = np.concatenate([pts, np.full((*pts.shape[:2], 1), z)], axis=2)
    # A zero-length arrow makes the client's orientation degenerate; nudge it.
    same = np.all(np.abs(out[:, 1] - out[:, 0]) < 1e-6, axis=1)
    out[same, 1, 0] += 1e-4
    return out.astype(np.float32)


def flat_arrow(start, end, *, shaft: float, head: float, head_length: float) -> np.ndarray:
    """Vertices (7, 3) of a flat arrow from ``start`` to ``end`` (3-vectors at the same height):
    shaft quad (0-3) and head triangle (4-6), lying in the horizontal plane."""
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    d = end[:2] - start[:2]
    length = float(np.hypot(*d))
    u = d / length if length > 1e-9 else np.array([1.0, 0.0])
    w = np.array([-u[1], u[0]])  # left of the arrow
    hl = min(head_length, 0.6 * length) if length > 1e-9 else 0.0
    base = start[:2] + u * (length - hl)
    pts2 = np.array(
        [
            start[:2] - 0.5 * shaft * w,
            base - 0.5 * shaft * w,
            base + 0.5 * shaft * w,
            start[:2] + 0.5 * shaft * w,
            base - 0.5 * head * w,
            end[:2],
            base + 0.5 * head * w,
        ]
    )
    return np.column_stack([pts2, np.full(7, start[2])])


_ARROW_FACES = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]], dtype=np.uint32)


class FlatArrows:
    """Arrows drawn as flat double-sided meshes, one mesh per arrow.

    viser's ``add_arrows`` (instanced 3D cones and cylinders) costs software WebGL ~5x the frame
    time of the whole rest of the scene; flat arrows read as well from the usual top view and
    keep headless browsers (and the browser tests) responsive. ``points`` takes the same
    (N, 2, 3) start/end array as ``add_arrows``.
    """

    def __init__(
        self,
        scene: viser.SceneApi,
        name: str,
        colours,
        *,
        shaft: float,
        head: float,
        head_length: float,
    ):
        self.shape = (shaft, head, head_length)
        zero = np.zeros((7, 3))
        zero[:, 0] = np.arange(7) * 1e-4  # non-degenerate until the first update
        self.handles = [
            scene.add_mesh_simple(
                f"{name}/{k}",
                vertices=zero,
                faces=_ARROW_FACES,
                color=(int(col[0]), int(col[1]), int(col[2])),
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
            for k, col in enumerate(colours)
        ]

    @property
    def points(self):  # pragma: no cover - write-only in practice
        raise AttributeError("FlatArrows.points is write-only")

    @points.setter
    def points(self, pts: np.ndarray) -> None:
        shaft, head, hl = self.shape
        for h, (a, b) in zip(self.handles, np.asarray(pts, dtype=float), strict=True):
            h.vertices = flat_arrow(a, b, shaft=shaft, head=head, head_length=hl).astype(np.float32)

    @property
    def visible(self) -> bool:
        return self.handles[0].visible

    @visible.setter
    def visible(self, v: bool) -> None:
        for h in self.handles:
            h.visible = v

    def remove(self) -> None:
        for h in self.handles:
            h.remove()


@dataclass
class ExplorerScene:
    """Handles of the explorer's scene for one case; :meth:`update` redraws from a state."""

    scene: viser.SceneApi
    cars: list[viser.FrameHandle]
    labels: list[viser.LabelHandle]
    arrows_pre: FlatArrows
    arrows_post: FlatArrows
    impulse: FlatArrows
    plane: viser.LineSegmentsHandle
    overlap: viser.LineSegmentsHandle | None
    gizmo: viser.TransformControlsHandle
    world: list[viser.SceneNodeHandle]
    map_image: viser.ImageHandle | None = None
    paths: list[viser.LineSegmentsHandle] | None = None
    rest_outlines: list[viser.LineSegmentsHandle] | None = None
    recorded_outlines: list[viser.LineSegmentsHandle] | None = None
    secondary: viser.LineSegmentsHandle | None = None
    arrows_rim: FlatArrows | None = None
    outlines: list[viser.LineSegmentsHandle] | None = None
    contours: viser.LineSegmentsHandle | None = None
    scale_bar: viser.LineSegmentsHandle | None = None
    scale_label: viser.LabelHandle | None = None

    @classmethod
    def build(
        cls, scene: viser.SceneApi, state: AppState, *, prefix: str = "/explorer"
    ) -> ExplorerScene:
        sc = state.scenario
        assert sc is not None
        centre = state.poi
        world: list[Any] = [add_ground(scene, centre)]  # scene nodes and the GroundGrid
        world += add_road(scene, sc.road)
        world += add_occluders(scene, sc.occluders)
        cars = [
            add_car(scene, f"{prefix}/car{i + 1}", v, VEHICLE_COLOURS[i], opacity=0.6)
            for i, v in enumerate(sc.vehicles)
        ]
        labels = [
            scene.add_label(
                f"{prefix}/label{i + 1}",
                f"{i + 1}: {v.name}",
                position=label_position(state, i),
                anchor="bottom-center",
            )
            for i, v in enumerate(sc.vehicles)
        ]
        outlines = [
            scene.add_line_segments(
                f"{prefix}/outline{i + 1}",
                _segments3(v.outline(), OUTLINE_Z, closed=True),
                VEHICLE_COLOURS[i],
                thickness=0.06,
            )
            for i, v in enumerate(sc.vehicles)
        ]
        colours_pre = np.array(PRE_COLOURS, dtype=np.uint8)
        colours_post = np.array(POST_COLOURS, dtype=np.uint8)
        arrows_pre = FlatArrows(
            scene, f"{prefix}/velocity_pre", colours_pre, shaft=0.12, head=0.45, head_length=0.5
        )
        arrows_rim = FlatArrows(
            scene,
            f"{prefix}/velocity_post_rim",
            [ARROW_RIM, ARROW_RIM],
            shaft=0.16,
            head=0.5,
            head_length=0.52,
        )
        arrows_post = FlatArrows(
            scene, f"{prefix}/velocity_post", colours_post, shaft=0.08, head=0.35, head_length=0.4
        )
        impulse = FlatArrows(
            scene, f"{prefix}/impulse", [IMPULSE_COLOUR], shaft=0.14, head=0.5, head_length=0.5
        )
        plane = scene.add_line_segments(
            f"{prefix}/contact_plane", np.zeros((1, 2, 3), np.float32), PLANE_COLOUR, thickness=0.05
        )
        overlap = scene.add_line_segments(
            f"{prefix}/overlap",
            _segments3(np.zeros((0, 2)), ARROW_Z),
            OVERLAP_COLOUR,
            thickness=0.04,
        )
        dummy = _segments3(np.zeros((0, 2)), PATH_Z)
        paths = [
            scene.add_line_segments(
                f"{prefix}/path{i + 1}", dummy, VEHICLE_COLOURS[i], thickness=0.08
            )
            for i in range(2)
        ]
        rest_outlines = [
            scene.add_line_segments(
                f"{prefix}/rest{i + 1}", dummy, VEHICLE_COLOURS[i], thickness=0.1
            )
            for i in range(2)
        ]
        recorded_outlines = [
            scene.add_line_segments(
                f"{prefix}/recorded_rest{i + 1}", dummy, RECORDED_COLOUR, thickness=0.1
            )
            for i in range(2)
        ]
        secondary = scene.add_line_segments(
            f"{prefix}/secondary_impacts", dummy, SECONDARY_COLOUR, thickness=0.1
        )
        gizmo = scene.add_transform_controls(
            f"{prefix}/poi",
            scale=GIZMO_SCALE,
            active_axes=(True, True, False),
            depth_test=False,
            position=(*state.poi, ARROW_Z),
            wxyz=yaw_wxyz(state.contact_plane_angle),
        )
        out = cls(
            scene,
            cars,
            labels,
            arrows_pre,
            arrows_post,
            impulse,
            plane,
            overlap,
            gizmo,
            world,
            paths=paths,
            rest_outlines=rest_outlines,
            recorded_outlines=recorded_outlines,
            secondary=secondary,
            arrows_rim=arrows_rim,
            outlines=outlines,
        )
        out.update(state)
        return out

    def update(self, state: AppState, *, move_gizmo: bool = True) -> None:
        """Redraw arrows, impulse and contact plane from ``state`` (and the gizmo, unless the
        change came from the gizmo itself)."""
        sc = state.scenario
        if sc is None:
            return
        r = state.result
        cog = np.array([v.position for v in sc.vehicles])
        v_pre = np.array([v.velocity for v in sc.vehicles])
        self.arrows_pre.points = _arrows3(cog, cog + ARROW_TIME * v_pre, ARROW_Z)
        poi = np.asarray(state.poi, dtype=float)
        if r is not None:
            v_post = np.asarray(r.velocity_post, dtype=float)
            post = _arrows3(cog, cog + ARROW_TIME * v_post, ARROW_Z + 0.1)
            self.arrows_post.points = post
            if self.arrows_rim is not None:
                self.arrows_rim.points = rim_points(post, 0.08)
            dv1 = np.asarray(r.impulse, dtype=float) / sc.vehicles[0].mass
            self.impulse.points = _arrows3(
                poi[None], poi[None] + ARROW_TIME * dv1[None], ARROW_Z + 0.2
            )
        t = np.array(state.tangent())
        half = PLANE_HALF
        self.plane.points = np.array(
            [[[*(poi - half * t), ARROW_Z], [*(poi + half * t), ARROW_Z]]], dtype=np.float32
        )
        if move_gizmo:
            self.gizmo.position = (float(poi[0]), float(poi[1]), ARROW_Z)
            self.gizmo.wxyz = yaw_wxyz(state.contact_plane_angle)
        self._update_configuration(state)
        self._update_post_crash(state)

    def _update_configuration(self, state: AppState) -> None:
        """Cars, labels and the overlap follow edited poses (sent only when they change)."""
        sc = state.scenario
        assert sc is not None
        for i, v in enumerate(sc.vehicles):
            pose = (float(v.position[0]), float(v.position[1]), float(v.heading))
            if self._poses[i] != pose:
                self._poses[i] = pose
                self.cars[i].position = (pose[0], pose[1], 0.0)
                self.cars[i].wxyz = yaw_wxyz(pose[2])
                if self.outlines is not None:
                    self.outlines[i].points = _segments3(v.outline(), OUTLINE_Z, closed=True)
        poi = (float(state.poi[0]), float(state.poi[1]))
        for i in range(2):
            key = (self._poses[i], poi)
            if self._label_at[i] != key:
                self._label_at[i] = key
                self.labels[i].position = label_position(state, i)
        c = state.contact
        if c is not self._contact:
            self._contact = c
            ring = None
            if c is not None and getattr(c, "contact", False):
                ring = np.asarray(c.overlap, dtype=float)
            ok = ring is not None and ring.ndim == 2 and len(ring) >= 3
            if ok:
                assert self.overlap is not None and ring is not None
                self.overlap.points = _segments3(ring, ARROW_Z - 0.05, closed=True)
            self._shown["overlap"] = ok

    def _update_post_crash(self, state: AppState) -> None:
        """Paths to rest, rest outlines, recorded rest outlines and secondary impacts."""
        assert self.paths is not None and self.rest_outlines is not None
        assert self.recorded_outlines is not None and self.secondary is not None
        for i in range(2):
            path = state.path(i)
            self._shown[f"path{i}"] = len(path) >= 2
            if len(path) >= 2:
                self.paths[i].points = _segments3(path, PATH_Z)
            ring = state.rest_outline(i)
            self._shown[f"rest{i}"] = ring is not None
            if ring is not None:
                self.rest_outlines[i].points = _segments3(ring, PATH_Z + 0.01, closed=True)
            rec = state.recorded_outline(i)
            self._shown[f"recorded{i}"] = rec is not None
            if rec is not None and self._recorded_drawn[i] is not state.recorded:
                self.recorded_outlines[i].points = dashed_ring(rec, PATH_Z + 0.02)
                self._recorded_drawn[i] = state.recorded
        hits = state.secondary_impacts()
        self._shown["secondary"] = bool(hits)
        if hits:
            self.secondary.points = crosses([p for _, p, _ in hits], PATH_Z + 0.03)

    def _explorer_nodes(self) -> list[FlatArrows | viser.SceneNodeHandle]:
        """The nodes drawn for the explorer (one list for showing, hiding and removing)."""
        return [
            *self.cars,
            *self.labels,
            *(self.outlines or []),
            *([self.arrows_rim] if self.arrows_rim is not None else []),
            self.arrows_pre,
            self.arrows_post,
            self.impulse,
            self.plane,
            self.gizmo,
        ]

    def _post_crash_nodes(self) -> list[tuple[str, viser.SceneNodeHandle]]:
        """Nodes whose visibility also depends on their content (key in :attr:`_shown`)."""
        out: list[tuple[str, viser.SceneNodeHandle]] = []
        if self.overlap is not None:
            out.append(("overlap", self.overlap))
        for i in range(2):
            out += [
                (f"path{i}", (self.paths or [])[i]),
                (f"rest{i}", (self.rest_outlines or [])[i]),
                (f"recorded{i}", (self.recorded_outlines or [])[i]),
            ]
        if self.secondary is not None:
            out.append(("secondary", self.secondary))
        return out

    def set_visible(self, visible: bool) -> None:
        for h in self._explorer_nodes():
            h.visible = visible
        for key, node in self._post_crash_nodes():
            show = visible and self._shown.get(key, False)
            if node.visible != show:
                node.visible = show
        if self.map_image is not None:
            self.map_image.visible = visible and self._map_on
        if self.contours is not None:
            self.contours.visible = visible and self._map_on and self._contours_shown
        if self.scale_bar is not None and self.scale_label is not None:
            self.scale_bar.visible = self.scale_label.visible = visible and self._bar_on

    def set_scale_bar(self, frame: TopDownFrame | None, *, prefix: str = "/explorer") -> None:
        """Draw the scale bar for a top-down ``frame`` (lower left of the ground it shows), or
        hide it (``None``: the 3D view, where one length cannot fit every depth)."""
        self._bar_on = frame is not None
        if frame is None:
            if self.scale_bar is not None and self.scale_label is not None:
                self.scale_bar.visible = self.scale_label.visible = False
            return
        seg, length, at = scale_bar_segments(frame)
        text = f"{length:g} m"
        if self.scale_bar is None or self.scale_label is None:
            self.scale_bar = self.scene.add_line_segments(
                f"{prefix}/scale_bar", seg, SCALE_BAR_COLOUR, thickness=0.12
            )
            self.scale_label = self.scene.add_label(
                f"{prefix}/scale_bar_label", text, position=at, anchor="bottom-center"
            )
        else:
            self.scale_bar.points = seg
            self.scale_label.text = text
            self.scale_label.position = at
            self.scale_bar.visible = self.scale_label.visible = True
        self.scale_length = length

    scale_length: float = 0.0
    _bar_on: bool = False
    _contours_shown: bool = False
    _contour_src: object = None
    _label_at: list = dataclasses.field(default_factory=lambda: [None, None])
    _map_on: bool = False
    _poses: list = dataclasses.field(default_factory=lambda: [None, None])
    _contact: object = None
    _shown: dict = dataclasses.field(default_factory=dict)
    _recorded_drawn: list = dataclasses.field(default_factory=lambda: [None, None])

    def show_map(
        self, m: SensitivityMap | None, visible: bool, *, prefix: str = "/explorer"
    ) -> None:
        """Draw (or hide) the sensitivity map as a translucent image just above the roofs
        (:data:`MAP_Z`), with the cars' outlines over it and iso-lines of the delta-v (redone
        only when the grid changes, not when only the reference moves)."""
        self._map_on = visible and m is not None
        if m is None or not visible:
            if self.map_image is not None:
                self.map_image.visible = False
            if self.contours is not None:
                self.contours.visible = False
            return
        self._update_contours(m, prefix)
        img = map_image_rgba(m)
        x0, x1, y0, y1 = m.extent
        n = len(m.xs)
        # Grid values sit at cell centres; the image covers one cell more than the POI span.
        cell = (x1 - x0) / max(n - 1, 1)
        w = x1 - x0 + cell
        h = y1 - y0 + cell
        centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), MAP_Z)
        if self.map_image is None:
            self.map_image = self.scene.add_image(
                f"{prefix}/sensitivity_map",
                img,
                render_width=w,
                render_height=h,
                format="png",
                position=centre,
                cast_shadow=False,
                receive_shadow=False,
            )
        else:
            self.map_image.image = img
            self.map_image.render_width = w
            self.map_image.render_height = h
            self.map_image.position = centre
            self.map_image.visible = True

    def _update_contours(self, m: SensitivityMap, prefix: str) -> None:
        if m.delta_v_kmh is None or m.delta_v_kmh is self._contour_src:
            if self.contours is not None:
                self.contours.visible = self._contours_shown
            return
        self._contour_src = m.delta_v_kmh
        dv = np.where(m.separating, np.nan, m.delta_v_kmh)
        finite = dv[np.isfinite(dv)]
        seg2 = np.zeros((0, 2, 2))
        if finite.size:
            levels, self.contour_step = contour_levels(float(finite.min()), float(finite.max()))
            seg2 = contour_segments(m.xs, m.ys, dv, levels)
        self._contours_shown = len(seg2) > 0
        if not self._contours_shown:
            seg2 = np.zeros((1, 2, 2))
            seg2[0, 1, 0] = 1e-4
        seg = np.concatenate([seg2, np.full((*seg2.shape[:2], 1), MAP_Z + 0.01)], axis=2)
        seg = seg.astype(np.float32)
        if self.contours is None:
            self.contours = self.scene.add_line_segments(
                f"{prefix}/map_contours", seg, CONTOUR_COLOUR, thickness=0.03
            )
        else:
            self.contours.points = seg
        self.contours.visible = self._contours_shown

    contour_step: float = 0.0

    def remove(self) -> None:
        for h in [*self.world, *self._explorer_nodes()]:
            h.remove()
        for _, node in self._post_crash_nodes():
            node.remove()
        for extra in (self.map_image, self.contours, self.scale_bar, self.scale_label):
            if extra is not None:
                extra.remove()


OUTLINE_Z = MAP_Z + 0.03
"""Height [m] of the cars' outlines: just over the sensitivity map, so the cars show through
it."""


def label_position(state: AppState, i: int) -> tuple[float, float, float]:
    """Where vehicle ``i``'s name label goes: beyond its CoG on the side away from the POI
    (half a car length out), so labels never sit over the contact zone."""
    sc = state.scenario
    assert sc is not None
    v = sc.vehicles[i]
    c = np.asarray(v.position, dtype=float)
    d = c - np.asarray(state.poi, dtype=float)
    n = float(np.hypot(*d))
    u = d / n if n > 1e-6 else np.array([math.cos(v.heading), math.sin(v.heading)])
    p = c + 0.5 * v.length * u
    return (float(p[0]), float(p[1]), ARROW_Z + 0.4)


def rim_points(arrows: np.ndarray, lift: float) -> np.ndarray:
    """Start/end points (N, 2, 3) of the rims under ``arrows``: the same arrows a little longer
    at both ends and ``lift`` lower, so a dark border shows round each."""
    a = np.asarray(arrows, dtype=float).copy()
    d = a[:, 1, :2] - a[:, 0, :2]
    n = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    a[:, 0, :2] -= 0.06 * d / n
    a[:, 1, :2] += 0.1 * d / n
    a[:, :, 2] -= lift
    return a


MAP_ALPHA = 175
"""Opacity (0-255) of the sensitivity overlay, so the cars stay visible through it."""


def nice_limit(x: float) -> float:
    """Round a colour-scale limit [km/h] up to a readable number (at least 0.1); the ladder is
    fine (20.2 -> 25, not 50) so the scale does not wash the colours out."""
    x = max(float(x), 0.1)
    p = 10.0 ** math.floor(math.log10(x))
    for m in (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0):
        if x <= m * p + 1e-12:
            return m * p
    return 10.0 * p


def diverging_rgb(u: np.ndarray) -> np.ndarray:
    """Blue (u = -1) - white (0) - red (+1) colour ramp, u clipped to [-1, 1]; (..., 3) uint8."""
    u = np.clip(np.nan_to_num(u), -1.0, 1.0)[..., None]
    white = np.array([247.0, 247.0, 247.0])
    blue = np.array([33.0, 102.0, 172.0])
    red = np.array([178.0, 24.0, 43.0])
    rgb = np.where(u < 0, white + (-u) * (blue - white), white + u * (red - white))
    return rgb.astype(np.uint8)


def map_image_rgba(m: SensitivityMap) -> np.ndarray:
    """RGBA image of a sensitivity map; row j is ``ys[j]`` and column i is ``xs[i]``.

    viser lays an image in its local xy plane with row 0 at -y and column 0 at -x, so the grid
    goes in unflipped.
    """
    lim = nice_limit(m.limit_kmh)
    rgb = diverging_rgb(m.deviation_kmh / lim)
    alpha = np.full(rgb.shape[:2] + (1,), MAP_ALPHA, dtype=np.uint8)
    img = np.concatenate([rgb, alpha], axis=2)
    img[m.separating] = (128, 128, 128, 90)  # no momentum exchange: neutral grey
    return img


def legend_html(
    m: SensitivityMap | None, vehicle_name: str, *, contour_step: float = 0.0, unit: str = "km/h"
) -> str:
    """HTML colour bar for the map (GUI side), its speeds in ``unit`` (km/h or m/s, the app's
    speed unit; the map itself is made in km/h); the vehicle name comes from the case, so it
    is escaped (viser renders this HTML unsanitised). ``contour_step`` [km/h]: the spacing of the
    iso-lines drawn over the map (0: none)."""
    if m is None:
        return "<div style='font-size:0.8em'>No map</div>"
    f = speed_value(float(kmh_to_ms(1.0)), unit)  # km/h -> unit
    lim = nice_limit(m.limit_kmh)
    ref = "current result" if m.reference == "current" else "reconstruction"
    return (
        "<div style='font-size:0.8em;line-height:1.3'>"
        f"delta-v of <b>{esc(vehicle_name)}</b> minus the {ref} "
        f"({m.reference_kmh * f:.1f} {unit}), {unit}"
        "<div style='height:12px;margin:3px 0;border:1px solid #888;"
        "background:linear-gradient(to right,#2166ac,#f7f7f7,#b2182b)'></div>"
        "<div style='display:flex;justify-content:space-between'>"
        f"<span>-{lim * f:.4g}</span><span>0</span><span>+{lim * f:.4g}</span></div>"
        f"colours saturate beyond +-{lim * f:.4g} {unit} (95% of the grid); grey: no momentum "
        "exchange; "
        f"grid {len(m.xs)} x {len(m.ys)}, "
        f"{m.xs[-1] - m.xs[0]:.1f} m square centred at ({0.5 * (m.xs[0] + m.xs[-1]):.2f}, "
        f"{0.5 * (m.ys[0] + m.ys[-1]):.2f}) m (it stays there when the POI moves: "
        "<i>Re-centre map</i> moves it to the POI)"
        + (
            f"; dark lines: delta-v of {esc(vehicle_name)} every {contour_step * f:.4g} {unit}"
            if contour_step > 0
            else ""
        )
        + "</div>"
    )


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def _swatch(rgb, kind: str = "box", *, rim: bool = False) -> str:
    """A small inline-SVG sample: a filled box, a line, a dashed line, an arrow or a cross."""
    c = _hex(rgb)
    body = {
        "box": f"<rect x='2' y='3' width='20' height='10' fill='{c}' fill-opacity='0.6'/>",
        "line": f"<line x1='1' y1='8' x2='23' y2='8' stroke='{c}' stroke-width='3'/>",
        "thin": f"<line x1='1' y1='8' x2='23' y2='8' stroke='{c}' stroke-width='1.2'/>",
        "dash": (
            f"<line x1='1' y1='8' x2='23' y2='8' stroke='{c}' stroke-width='2.5' "
            "stroke-dasharray='4 3'/>"
        ),
        "outline": f"<rect x='2' y='3' width='20' height='10' fill='none' stroke='{c}' "
        "stroke-width='2'/>",
        "cross": f"<path d='M6 2 L18 14 M18 2 L6 14' stroke='{c}' stroke-width='2.5'/>",
        "arrow": (
            (
                "<path d='M1 6.5 H15 V3 L23 8 L15 13 V9.5 H1 Z' fill='#000' "
                "transform='translate(0 0) scale(1)' stroke='#000' stroke-width='2'/>"
                if rim
                else ""
            )
            + f"<path d='M1 6.5 H15 V3 L23 8 L15 13 V9.5 H1 Z' fill='{c}'/>"
        ),
        "ramp": (
            "<defs><linearGradient id='g'><stop offset='0' stop-color='#2166ac'/>"
            "<stop offset='0.5' stop-color='#f7f7f7'/><stop offset='1' stop-color='#b2182b'/>"
            "</linearGradient></defs><rect x='1' y='3' width='22' height='10' fill='url(#g)' "
            "stroke='#888' stroke-width='0.5'/>"
        ),
    }[kind]
    return f"<svg width='24' height='16' style='vertical-align:middle;flex-shrink:0'>{body}</svg>"


def legend_entries() -> list[tuple[str, str]]:
    """(sample SVG, meaning) of every colour and arrow the explorer draws, in drawing order."""
    v1, v2 = VEHICLE_COLOURS
    return [
        (_swatch(v1), "vehicle 1 (outline over the map)"),
        (_swatch(v2), "vehicle 2"),
        (_swatch(PRE_COLOURS[0], "arrow"), "pre-crash velocity, vehicle 1"),
        (_swatch(PRE_COLOURS[1], "arrow"), "pre-crash velocity, vehicle 2"),
        (_swatch(POST_COLOURS[0], "arrow", rim=True), "post-crash velocity, vehicle 1"),
        (_swatch(POST_COLOURS[1], "arrow", rim=True), "post-crash velocity, vehicle 2"),
        (_swatch(IMPULSE_COLOUR, "arrow"), "impulse on vehicle 1, at the POI"),
        (_swatch(PLANE_COLOUR, "line"), "contact plane (tangent t through the POI)"),
        (
            _swatch((200, 40, 40), "thin"),
            "POI gizmo: drag in the ground plane, ring turns the plane (red axis along t, green "
            "along n)",
        ),
        (_swatch(OVERLAP_COLOUR, "outline"), "overlap of the outlines (geometric rule)"),
        (_swatch(v1, "thin"), "post-crash CoG path to rest (vehicle colour)"),
        (_swatch(v1, "outline"), "simulated rest outline (vehicle colour, solid)"),
        (_swatch(RECORDED_COLOUR, "dash"), "recorded rest outline (dashed)"),
        (_swatch(SECONDARY_COLOUR, "cross"), "secondary impact (post-crash)"),
        (_swatch(OCCLUDER_COLOURS["parked_vehicle"]), "parked vehicle / occluder"),
        (_swatch((0, 0, 0), "ramp"), "sensitivity map: delta-v lower (blue) / higher (red)"),
        (_swatch(CONTOUR_COLOUR, "thin"), "map iso-lines of delta-v (step in the map legend)"),
        (_swatch(SCALE_BAR_COLOUR, "line"), "scale bar (top-down view)"),
    ]


def explorer_legend_html() -> str:
    """The explorer's legend as HTML for the panel (fixed text, nothing from the case)."""
    rows = "".join(
        f"<div style='display:flex;gap:6px;align-items:center'>{sw}<span>{text}</span></div>"
        for sw, text in legend_entries()
    )
    scale = (
        f"Arrows: velocity = distance covered in {ARROW_TIME:g} s; impulse = the delta-v it gives "
        "vehicle 1, same scale."
    )
    return (
        "<div style='font-size:0.78em;line-height:1.25;display:flex;flex-direction:column;gap:1px'>"
        f"{rows}<div style='margin-top:3px;color:#555'>{scale}</div></div>"
    )
