"""Scene drawing for the app: small functions that take a viser ``SceneApi`` and return handles.

Nothing here computes physics: the explorer scene draws what an :class:`~crashviz.app.state.AppState`
holds. Handles are created once per case and then updated in place (``handle.points = ...``;
viser sends a property only when its value changed), which keeps a redraw to a handful of small
messages while the POI is dragged.

Two views, two sets of heights (:class:`Layers`). *Top-down* is a plan: every element lies in the
ground plane, stacked by fractions of a millimetre (:data:`PLAN`: cars and buildings flattened to
slabs, the overlays on top in a fixed order, everything within :data:`PLAN_TOP` of the ground), so
a ground point and the overlay drawn at it land on the same pixel and the scale bar is exact. viser
1.1.1 has no orthographic camera and no render order for scene nodes, so the order is by these
small heights, with the camera's near plane set from its height (:data:`NEAR_FRACTION`) so the
depth buffer resolves them. *3D* (:data:`SOLID`) keeps the cars' and buildings' heights and lifts
the arrows, outlines and gizmo over the roofs. Each node's geometry lies at z = 0 in its own frame
and its height is its node position, so switching view moves nodes and sends no geometry.

Lines are drawn in screen pixels (:data:`LINE_PX`): viser draws world-unit lines twice (a core and
an alpha-blended antialiasing fringe) with a per-pixel ray-to-segment distance, which made them the
largest cost of a frame in software WebGL (headless browsers, projector laptops).

Scales (documented in docs/app.md): velocity arrows are drawn as the distance covered in
:data:`ARROW_TIME` seconds; the impulse arrow as the delta-v it gives vehicle 1 over the same time,
so it is directly comparable with vehicle 1's velocity arrows.
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely

from crashviz.app.carmesh import CAR_HEIGHT, PART_NAMES, car_vertices, load_car_parts
from crashviz.app.casedata import Vehicles
from crashviz.app.editor import (
    Editor,
    recorded_outline,
    rest_outline,
    run_out_path,
    secondary_impacts,
)
from crashviz.app.explorer import Explorer, tangent
from crashviz.app.sensitivity import SensitivityMap
from crashviz.app.speedunit import speed_value
from crashviz.app.state import AppState
from crashviz.core.htmltext import esc
from crashviz.core.units import kmh_to_ms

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
"""Occluder colours by the case schema's kinds (``crashviz.case.schema.Occluder.kind``); parked
vehicles are drawn as cars (:func:`add_parked_car`) in this neutral grey."""

OCCLUDER_HEIGHTS = {"vegetation": 1.6, "wall": 2.0}
"""Heights [m] of the extruded occluders (4 m otherwise); parked cars use the car mesh."""

PARKED_HEIGHT = 1.45
"""Height [m] of a parked car (where its name label goes in the 3D view)."""

ROAD_COLOUR = (185, 185, 185)
ROAD_LINE_COLOUR = (250, 250, 250)

SCALE_BAR_COLOUR = (0, 0, 0)

GIZMO_SCALE = 2.5
"""Size of the POI gizmo (viser's transform-controls scale)."""

DRAG_SCENE_INTERVAL = 1.0
"""While the POI gizmo is dragged, the scene (arrows, contact plane, paths, rest outlines)
follows it at most this often [s], and once more when it has been still for
:data:`crashviz.app.settle.MAP_SETTLE_S`; the readouts follow every update. In headless
Chromium with software WebGL each scene update during a drag delays the page's handling of the
next mouse move by about a frame or two: at 4 scene updates a second a drag gave 5 readouts a
second, at 1 about 9, with none 10 (see :meth:`ExplorerScene.update`)."""

CONTOUR_COLOUR = (110, 130, 0)
"""Olive: the sensitivity map's iso-lines. No other element is olive (the contact plane and the
rims are black, the recorded rest dark grey), so an iso-line cannot be taken for the contact
plane; it reads on the map's blue, white and red."""

LINE_PX = {
    "grid_cell": 1.0,
    "grid_section": 2.0,
    "road_line": 3.0,
    "outline": 3.0,
    "path": 2.5,
    "rest": 3.0,
    "recorded": 3.0,
    "secondary": 3.0,
    "overlap": 2.0,
    "plane": 3.0,
    "contour": 1.5,
    "scale_bar": 4.0,
}
"""Line widths [screen px] of the explorer's lines (viser ``thickness_units="screen"``)."""

LABEL_SCALE = 16.0 / 12.0
"""viser's screen-space labels are 12 px high at ``font_screen_scale`` 1; the scene's labels are
16 px (legible across a room at 1920 x 1080)."""

NEAR_FRACTION = 0.1
"""The top-down camera's near plane as a fraction of its height. A 24-bit depth buffer resolves
d^2 / (near 2^24) at distance d: with this the plan's layers (:data:`PLAN_STEP` apart) stay
resolved at any framed height up to 150 m and zoomed out 3 times from a 40 m one, and the user
can zoom in 10 times before the ground is clipped; viser's default 0.01 m resolves only about
5 mm at 30 m."""

NEAR_MIN = 1.05
"""The smallest near plane [m] of the top-down views: viser draws a full-screen background quad
1 m in front of the camera (for background images, which the app does not use); behind the near
plane it is clipped, which saves software WebGL about 50 ms a frame at 1920 x 1080."""

NEAR_3D = 0.1
"""Near plane [m] of the 3D view (its ground layers are centimetres apart)."""


def topdown_near(height: float) -> float:
    """Near plane [m] of a straight-down camera ``height`` [m] above the ground."""
    return max(NEAR_FRACTION * float(height), NEAR_MIN)


FLAT_AMBIENT = math.pi
"""Intensity of the plan's only light: three.js lights a surface with ambient intensity I at
I / pi of its colour, so pi shows every surface in exactly its colour (the legend's)."""

_LIGHTING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def set_lighting(scene: viser.SceneApi, flat: bool) -> None:
    """Light the scene for a plan (``flat``: one ambient light, no environment map, every
    surface its own colour) or for 3D (viser's two directional lights, without shadows, and its
    environment map). Sent only when it changes (a change recompiles the materials).

    A plan's surfaces all face up, so shading would only tint them; and in software WebGL the
    environment map's lookups and the shadow maps cost 100-150 ms a frame on a large surface
    (a building filling the replay's view), flat ambient light almost nothing.
    """
    state = _LIGHTING.get(scene)
    if state is not None and state[0] == flat:
        return
    if state is not None and state[1] is not None:
        state[1].remove()
    ambient = None
    if flat:
        scene.configure_default_lights(enabled=False, cast_shadow=False)
        scene.configure_environment_map(hdri=None)
        ambient = scene.add_light_ambient("/lighting/flat", intensity=FLAT_AMBIENT)
    else:
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(hdri="city")
    _LIGHTING[scene] = (flat, ambient)


def simplify_polyline(points, tolerance: float = 0.005) -> np.ndarray:
    """A polyline (N, 2) [m] with the points that deviate less than ``tolerance`` [m] from it
    dropped (Douglas-Peucker): a run-out path of 400 samples becomes a few dozen segments, and
    software WebGL pays per segment drawn."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 3:
        return pts
    line = shapely.LineString(pts).simplify(tolerance, preserve_topology=False)
    out = np.asarray(line.coords, dtype=float)
    return out if len(out) >= 2 else pts[[0, -1]]


def simplify_segments(segments, tolerance: float = 0.01) -> np.ndarray:
    """Segments (N, 2, 2) [m] joined into polylines where they meet and each simplified
    (:func:`simplify_polyline`); marching squares cuts an iso-line into one segment per cell."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if len(seg) == 0:
        return seg
    merged = shapely.line_merge(shapely.MultiLineString([s for s in seg]))
    parts = getattr(merged, "geoms", [merged])
    out = []
    for g in parts:
        p = simplify_polyline(np.asarray(g.coords, dtype=float), tolerance)
        out.append(np.stack([p[:-1], p[1:]], axis=1))
    return np.concatenate(out) if out else seg


PLAN_STEP = 0.0005
"""Height step [m] between two layers of the plan view."""

PLAN_SLAB = 0.001
"""Thickness [m] of the flattened cars in the plan view (buildings: half of it)."""


@dataclass(frozen=True)
class Layers:
    """Height [m] of each element of the explorer's scene (the base of its node), bottom to top,
    and the vertical scale of the cars and buildings (1: their true height)."""

    name: str
    grid: float
    road: float
    road_lines: float
    occluder: float
    map: float
    contours: float
    path: float
    rest: float
    recorded: float
    secondary: float
    car: float
    outline: float
    overlap: float
    plane: float
    arrow_pre: float
    arrow_rim: float
    arrow_post: float
    impulse: float
    scale_bar: float
    gizmo: float
    label: float
    flat: bool

    def car_scale(self) -> float:
        """Vertical scale of a car mesh (its unit mesh is :data:`CAR_HEIGHT` high)."""
        return PLAN_SLAB / CAR_HEIGHT if self.flat else 1.0

    def occluder_scale(self, height: float) -> float:
        """Vertical scale of an occluder prism ``height`` [m] high."""
        return 0.5 * PLAN_SLAB / max(height, 1e-6) if self.flat else 1.0

    def occluder_label(self, height: float) -> float:
        """Height [m] of an occluder's name label."""
        return self.label if self.flat else height + 0.3

    def top(self) -> float:
        """The highest point [m] of any element drawn with these layers (cars: their roof)."""
        tops = [getattr(self, f.name) for f in dataclasses.fields(self) if f.type == "float"]
        return max(max(tops), self.car + CAR_HEIGHT * self.car_scale())


def _plan_layers() -> Layers:
    order = (
        "grid road road_lines occluder map contours path rest recorded secondary car "
        "outline overlap plane arrow_pre arrow_rim arrow_post impulse scale_bar gizmo label"
    ).split()
    z = {name: k * PLAN_STEP for k, name in enumerate(order)}
    # the flattened car is PLAN_SLAB thick: the layers above it start over its roof
    lift = PLAN_SLAB
    for name in order[order.index("outline") :]:
        z[name] += lift
    return Layers(name="plan", flat=True, **z)


PLAN = _plan_layers()
"""The Top-down view's layers: grid, road, buildings (flattened), sensitivity map, iso-lines,
paths, rest outlines, recorded rest, secondary impacts, cars (flattened slabs), car outlines,
overlap, contact plane, arrows, scale bar, gizmo, labels: :data:`PLAN_STEP` apart, all within
:data:`PLAN_TOP` of the ground."""

PLAN_TOP = PLAN.top()
"""The highest element of the plan view [m] (about 11 mm)."""

SOLID = Layers(
    name="3d",
    grid=-0.005,
    road=0.002,
    road_lines=0.01,
    occluder=0.0,
    map=0.02,
    contours=0.025,
    path=0.06,
    rest=0.07,
    recorded=0.08,
    secondary=0.09,
    car=0.0,
    outline=1.53,
    overlap=1.55,
    plane=1.6,
    arrow_pre=1.6,
    arrow_rim=1.62,
    arrow_post=1.7,
    impulse=1.8,
    scale_bar=0.08,
    gizmo=1.6,
    label=2.0,
    flat=False,
)
"""The 3D view's layers: cars and buildings at their heights, the sensitivity map on the ground
under the cars, outlines, contact plane, arrows and gizmo just over the roofs (1.45 m)."""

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


class Car:
    """One drawn car: a frame at its CoG (``frame``) holding one mesh per part (``parts``).

    ``position``, ``wxyz``, ``visible``, ``name`` and ``remove`` are the frame's, so a car is
    moved like a frame; :meth:`set_layers` puts it on its layer and flattens it for the plan.
    """

    def __init__(self, frame: viser.FrameHandle, parts: list[viser.MeshHandle]) -> None:
        self.frame = frame
        self.parts = parts

    @property
    def name(self) -> str:
        return self.frame.name

    @property
    def position(self):
        return self.frame.position

    @position.setter
    def position(self, p) -> None:
        self.frame.position = p

    @property
    def wxyz(self):
        return self.frame.wxyz

    @wxyz.setter
    def wxyz(self, q) -> None:
        self.frame.wxyz = q

    @property
    def visible(self) -> bool:
        return bool(self.frame.visible)

    @visible.setter
    def visible(self, v: bool) -> None:
        self.frame.visible = bool(v)

    def set_pose(self, x: float, y: float, heading: float, z: float | None = None) -> None:
        """Move the car's CoG to (x, y) [m] and turn it to ``heading`` [rad] (its base height
        stays unless ``z`` is given)."""
        zz = float(self.frame.position[2]) if z is None else float(z)
        self.frame.position = (float(x), float(y), zz)
        self.frame.wxyz = yaw_wxyz(float(heading))

    def set_layers(self, base: float, scale: float) -> None:
        """Stand the car at height ``base`` [m] with its meshes scaled by ``scale`` vertically."""
        x, y = (float(c) for c in self.frame.position[:2])
        self.frame.position = (x, y, float(base))
        for part in self.parts:
            part.scale = (1.0, 1.0, float(scale))

    def remove(self) -> None:
        self.frame.remove()


def add_car(
    scene: viser.SceneApi,
    name: str,
    vehicle,
    colour,
    *,
    opacity: float | None = None,
    base: float = 0.0,
    scale: float = 1.0,
) -> Car:
    """One vehicle as a frame at its CoG holding the car parts (at height ``base`` [m], scaled
    vertically by ``scale``: 1 is the car's height, :meth:`Layers.car_scale` flattens it)."""
    frame = scene.add_frame(
        name,
        show_axes=False,
        position=(*vehicle.position, float(base)),
        wxyz=yaw_wxyz(vehicle.heading),
    )
    parts = []
    for part in PART_NAMES:
        mesh = car_parts()[part]
        parts.append(
            scene.add_mesh_simple(
                f"{name}/{part}",
                vertices=car_vertices(mesh, vehicle.length, vehicle.width, vehicle.cog_to_front),
                faces=np.asarray(mesh.faces, dtype=np.uint32),
                color=colour if part == "body" else PART_COLOURS[part],
                opacity=opacity,
                flat_shading=True,
                scale=(1.0, 1.0, float(scale)),
                cast_shadow=False,
                receive_shadow=False,
            )
        )
    return Car(frame, parts)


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
    """Point a viser camera (``client.camera``) straight down as ``frame`` says: near plane
    from the height (:func:`topdown_near`), position first, then look_at (in the other order
    the client keeps the orientation aimed from the old position)."""
    camera.up_direction = (0.0, 0.0, 1.0)
    camera.near = topdown_near(frame.height)
    camera.position = frame.position
    camera.look_at = (*frame.look_at, 0.0)


OBLIQUE_DIRECTION = (-0.15, -0.75, 0.6)
"""Direction (x, y, z) from the 3D view's look-at point to its camera: from -y, a little from -x,
about 38 deg above the ground."""


@dataclass(frozen=True)
class ObliqueFrame:
    """The 3D view's camera: ``position`` and ``look_at`` [m] (z up)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


def camera_axes(direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) unit vectors of a camera looking along ``-direction`` with +z up
    (viser's camera frame: x right, y down, z forward; here y is up on screen)."""
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    fwd = -u
    right = np.cross(fwd, np.array([0.0, 0.0, 1.0]))
    right = right / np.linalg.norm(right)
    up = np.cross(right, fwd)
    return right, up, fwd


def project_pinhole(points, position, direction, image_size, fov) -> np.ndarray:
    """Pixels (N, 2) and depths (N,) [px, px, m] of ``points`` (N, 3) seen from ``position``
    looking along ``-direction`` (+z up) by a pinhole of vertical ``fov`` [rad]."""
    right, up, fwd = camera_axes(direction)
    w, h = image_size
    focal = 0.5 * h / math.tan(0.5 * fov)
    v = np.asarray(points, dtype=float).reshape(-1, 3) - np.asarray(position, dtype=float)
    depth = v @ fwd
    with np.errstate(divide="ignore", invalid="ignore"):
        px = 0.5 * w + focal * (v @ right) / depth
        py = 0.5 * h - focal * (v @ up) / depth
    return np.column_stack([px, py, depth])


def oblique_frame(
    points,
    *,
    image_size: tuple[int, int] = (1920, 1080),
    fov: float = math.radians(50.0),
    panel_px: int = PANEL_PX,
    margin_px: float = 40.0,
    direction=OBLIQUE_DIRECTION,
) -> ObliqueFrame:
    """The 3D view's camera: looking along ``-direction`` at the ground centre of ``points``
    (N, 3) [m] (moved sideways only, to clear the panel), as close as it can be with every
    point at least ``margin_px`` inside the part of the canvas the panel leaves free; the
    look-at point (the orbit's pivot) is where the view axis meets the ground.

    With the orientation fixed, "point q is inside" is linear in the camera position: in the
    camera's axes (right, up, forward) = (a, b, c), q = (qr, qu, qf) shows at pixel offset
    F (qr - a) / (qf - c) from the centre, so for each forward coordinate c the admissible a
    is an interval, and the pinned b must lie in another; both widen as the camera backs off.
    The camera is the largest c that satisfies both (bisection), a the interval's midpoint.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    w, h = (max(int(image_size[0]), 1), max(int(image_size[1]), 1))
    free = w - panel_px if w > 2 * panel_px else w
    focal = 0.5 * h / math.tan(0.5 * fov)
    xl, xh = margin_px - 0.5 * w, free - margin_px - 0.5 * w  # px right of the centre
    yl, yh = margin_px - 0.5 * h, 0.5 * h - margin_px  # px above the centre
    right, up, fwd = camera_axes(direction)
    qr, qu, qf = pts @ right, pts @ up, pts @ fwd
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    middle = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    b = float(middle @ up)  # the view axis passes over the points' ground centre

    def a_interval(c: float) -> tuple[float, float] | None:
        z = qf - c
        if b < np.max(qu - yh * z / focal) or b > np.min(qu - yl * z / focal):
            return None
        a_lo, a_hi = float(np.max(qr - xh * z / focal)), float(np.min(qr - xl * z / focal))
        return (a_lo, a_hi) if a_lo <= a_hi else None

    c_hi = float(qf.min()) - 1.0  # at least 1 m in front of the nearest point
    c_lo = c_hi - 1.0
    while a_interval(c_lo) is None and c_hi - c_lo < 1e6:
        c_lo = c_hi - 2.0 * (c_hi - c_lo)
    if a_interval(c_hi) is not None:
        c_lo = c_hi
    for _ in range(60):
        mid = 0.5 * (c_lo + c_hi)
        c_lo, c_hi = (mid, c_hi) if a_interval(mid) is not None else (c_lo, mid)
    a_lo, a_hi = a_interval(c_lo) or (float(middle @ right),) * 2
    pos = 0.5 * (a_lo + a_hi) * right + b * up + c_lo * fwd
    t = -pos[2] / fwd[2] if fwd[2] < -1e-9 and pos[2] > 0 else 1.0
    look = pos + t * fwd
    return ObliqueFrame(
        (float(pos[0]), float(pos[1]), float(pos[2])),
        (float(look[0]), float(look[1]), float(look[2])),
    )


def apply_oblique(camera, frame: ObliqueFrame) -> None:
    """Point a viser camera as the 3D view's ``frame`` says (near plane :data:`NEAR_3D`)."""
    camera.up_direction = (0.0, 0.0, 1.0)
    camera.near = NEAR_3D
    camera.position = frame.position
    camera.look_at = frame.look_at


def scale_bar_length(visible_width: float) -> float:
    """A 1-2-5 bar length [m]: the largest that is at most a fifth of the visible width."""
    target = max(visible_width / 5.0, 1e-3)
    p = 10.0 ** math.floor(math.log10(target))
    return max(m * p for m in (1.0, 2.0, 5.0) if m * p <= target + 1e-12)


def scale_bar_segments(frame: TopDownFrame) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Segments (3, 2, 3) of a scale bar (bar and two end ticks, at z = 0) in the lower left of
    the visible ground, its length [m] and the (x, y) [m] of its label."""
    x0, x1, y0, y1 = frame.visible
    length = scale_bar_length(x1 - x0)
    pad = 0.06 * (y1 - y0)
    a = np.array([x0 + pad, y0 + pad])
    b = a + (length, 0.0)
    tick = 0.25 * pad
    seg = np.array(
        [[a, b], [a - (0, tick), a + (0, tick)], [b - (0, tick), b + (0, tick)]], dtype=float
    )
    seg3 = np.concatenate([seg, np.zeros((3, 2, 1))], axis=2).astype(np.float32)
    return seg3, length, (float(0.5 * (a[0] + b[0])), float(a[1] + tick))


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


GRID_MARGIN = 0.25
"""The plan's grid reaches this fraction of the view beyond each edge (room to pan a little)."""
GRID_3D = 80.0
"""Side [m] of the 3D view's grid."""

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
    screen-pixel line segments cost a few ms.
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

    def set_height(self, z: float) -> None:
        self.cells.position = self.sections.position = (0.0, 0.0, float(z))

    def cover(self, box: tuple[float, float, float, float]) -> None:
        """Redraw the grid over the ground box (x0, x1, y0, y1) [m], widened to whole 10 m
        sections. Software WebGL pays for every metre of line, visible or not: an 80 m grid
        under a plan that shows 35 m costs it 17 ms a frame, one just over the view 5 ms."""
        self.cells.points = grid_box_segments(box, 1.0, skip=10.0)
        self.sections.points = grid_box_segments(box, 10.0)

    def extent(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) [m] of the ground the grid covers."""
        p = np.asarray(self.sections.points, dtype=float)
        return (
            float(p[..., 0].min()),
            float(p[..., 0].max()),
            float(p[..., 1].min()),
            float(p[..., 1].max()),
        )

    def remove(self) -> None:
        self.cells.remove()
        self.sections.remove()


def grid_segments(
    centre: tuple[float, float],
    size: float,
    step: float,
    z: float = 0.0,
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


def grid_box_segments(
    box: tuple[float, float, float, float], step: float, *, skip: float = 0.0, snap: float = 10.0
) -> np.ndarray:
    """Segments (N, 2, 3) at z = 0 of the lines every ``step`` [m] across the box (x0, x1, y0,
    y1) [m] widened to multiples of ``snap`` [m], leaving out the lines on multiples of
    ``skip``."""
    x0, x1, y0, y1 = (float(v) for v in box)
    lo = (math.floor(x0 / snap) * snap, math.floor(y0 / snap) * snap)
    hi = (math.ceil(x1 / snap) * snap, math.ceil(y1 / snap) * snap)
    segs = []
    for axis in (0, 1):
        n = int(round((hi[axis] - lo[axis]) / step))
        for k in range(n + 1):
            a = lo[axis] + k * step
            if skip and abs(a / skip - round(a / skip)) < 1e-9:
                continue
            if axis == 0:
                segs.append([[a, lo[1], 0.0], [a, hi[1], 0.0]])
            else:
                segs.append([[lo[0], a, 0.0], [hi[0], a, 0.0]])
    return np.asarray(segs, dtype=np.float32).reshape(-1, 2, 3)


def add_lines(
    scene: viser.SceneApi,
    name: str,
    points: np.ndarray,
    colours,
    px: float,
    *,
    z: float = 0.0,
    visible: bool = True,
) -> viser.LineSegmentsHandle:
    """Line segments (N, 2, 3) ``px`` screen pixels wide, their node at height ``z`` [m]."""
    return scene.add_line_segments(
        name,
        np.asarray(points, dtype=np.float32),
        colours,
        thickness=float(px),
        thickness_units="screen",
        position=(0.0, 0.0, float(z)),
        visible=visible,
    )


def add_ground(
    scene: viser.SceneApi,
    centre: tuple[float, float],
    size: float = 80.0,
    *,
    z: float = SOLID.grid,
    name: str = "/ground",
) -> GroundGrid:
    """Ground grid (1 m cells, 10 m sections) of ``size`` [m] round ``centre``, its nodes at
    height ``z`` [m], drawn as screen-pixel lines (see :class:`GroundGrid` for why not viser's
    grid)."""
    cells = add_lines(
        scene,
        f"{name}/cells",
        grid_segments(centre, size, 1.0, skip=10.0),
        GRID_CELL_COLOUR,
        LINE_PX["grid_cell"],
        z=z,
    )
    sections = add_lines(
        scene,
        f"{name}/sections",
        grid_segments(centre, size, 10.0),
        GRID_SECTION_COLOUR,
        LINE_PX["grid_section"],
        z=z,
    )
    return GroundGrid(name, cells, sections)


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


def add_parked_car(scene: viser.SceneApi, name: str, polygon) -> Car:
    """A parked vehicle (occluder kind ``parked_vehicle``) as a grey car on its footprint."""
    x, y, h, length, width = oriented_rectangle(polygon)
    car = _ParkedCar((x, y), h, length, width, 0.5 * length)
    return add_car(scene, name, car, OCCLUDER_COLOURS["parked_vehicle"])


@dataclass
class Occluder:
    """One drawn occluder: its node (a :class:`Car` for a parked vehicle, else a prism mesh),
    its name label and its true height [m]."""

    node: Any
    label: viser.LabelHandle
    height: float
    centre: tuple[float, float]

    @property
    def visible(self) -> bool:
        return bool(self.node.visible)

    @visible.setter
    def visible(self, v: bool) -> None:
        self.node.visible = self.label.visible = bool(v)

    def set_layers(self, layers: Layers) -> None:
        if isinstance(self.node, Car):
            self.node.set_layers(layers.occluder, layers.car_scale())
        else:
            self.node.position = (0.0, 0.0, float(layers.occluder))
            self.node.scale = (1.0, 1.0, float(layers.occluder_scale(self.height)))
        self.label.position = (*self.centre, float(layers.occluder_label(self.height)))

    def remove(self) -> None:
        self.node.remove()
        self.label.remove()


def add_occluders(
    scene: viser.SceneApi,
    occluders,
    prefix: str = "/world/occluders",
    layers: Layers = SOLID,
) -> list[Occluder]:
    """Occluders with their names: parked vehicles as grey cars on their footprints, the rest
    (buildings, walls, hedges) as extruded prisms, on ``layers``. The explorer and the replay
    both draw the occluders through this function."""
    out: list[Occluder] = []
    for k, (name, kind, polygon) in enumerate(occluders):
        poly = np.asarray(polygon, dtype=float)
        node: Any
        if kind in ("parked_vehicle", "vehicle"):
            node = add_parked_car(scene, f"{prefix}/{k}", poly)
            height = PARKED_HEIGHT
        else:
            height = OCCLUDER_HEIGHTS.get(kind, 4.0)
            v, f = _prism(poly, height)
            node = scene.add_mesh_simple(
                f"{prefix}/{k}",
                vertices=v,
                faces=f,
                color=OCCLUDER_COLOURS.get(kind, (150, 150, 160)),
                flat_shading=True,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        c = poly.mean(axis=0)
        label = scene.add_label(
            f"{prefix}/{k}_label",
            name,
            position=(float(c[0]), float(c[1]), height + 0.3),
            font_screen_scale=LABEL_SCALE,
        )
        occ = Occluder(node, label, height, (float(c[0]), float(c[1])))
        occ.set_layers(layers)
        out.append(occ)
    return out


def road_nodes(
    scene: viser.SceneApi, road, prefix: str = "/world/road", layers: Layers = SOLID
) -> tuple[viser.MeshHandle | None, viser.LineSegmentsHandle | None]:
    """Road geometry from the case: every filled polygon in one mesh and every marking in one
    line node (one draw call each), or None where the case has none.

    The case schema keeps ``road`` as optional drawing geometry; this accepts a mapping or object
    with ``polygons`` (filled asphalt) and ``lines`` (markings), each a list of ``[[x, y], ...]``,
    and ignores anything it does not recognise.
    """
    if road is None:
        return None, None
    get = road.get if isinstance(road, dict) else (lambda k, d=None: getattr(road, k, d))
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for poly in get("polygons", None) or ():
        pts = _points_of(poly)
        if pts is None or len(pts) < 3:
            continue
        base = sum(len(v) for v in verts)
        verts.append(np.column_stack([pts, np.zeros(len(pts))]))
        faces.append(
            base + np.array([(0, i, i + 1) for i in range(1, len(pts) - 1)], dtype=np.uint32)
        )
    area = None
    if verts:
        area = scene.add_mesh_simple(
            f"{prefix}/area",
            vertices=np.concatenate(verts).astype(np.float32),
            faces=np.concatenate(faces).astype(np.uint32),
            color=ROAD_COLOUR,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
            position=(0.0, 0.0, layers.road),
        )
    segs = []
    for line in get("lines", None) or ():
        pts = _points_of(line)
        if pts is None or len(pts) < 2:
            continue
        segs.append(np.stack([pts[:-1], pts[1:]], axis=1))
    lines = None
    if segs:
        seg = np.concatenate(segs)
        seg3 = np.concatenate([seg, np.zeros((*seg.shape[:2], 1))], axis=2)
        lines = add_lines(
            scene,
            f"{prefix}/lines",
            seg3,
            ROAD_LINE_COLOUR,
            LINE_PX["road_line"],
            z=layers.road_lines,
        )
    return area, lines


def add_road(
    scene: viser.SceneApi, road, prefix: str = "/world/road", layers: Layers = SOLID
) -> list[viser.SceneNodeHandle]:
    """The road's nodes (:func:`road_nodes`) as a list (empty without road geometry)."""
    return [h for h in road_nodes(scene, road, prefix, layers) if h is not None]


@dataclass
class Site:
    """What stands on the ground of a case: the grid, the road and the occluders."""

    ground: GroundGrid
    road_area: viser.MeshHandle | None
    road_lines: viser.LineSegmentsHandle | None
    occluders: list[Occluder]

    @classmethod
    def build(
        cls, scene: viser.SceneApi, scenario, centre: tuple[float, float], layers: Layers
    ) -> Site:
        ground = add_ground(scene, centre, z=layers.grid)
        area, lines = road_nodes(scene, scenario.road, layers=layers)
        return cls(ground, area, lines, add_occluders(scene, scenario.occluders, layers=layers))

    def handles(self) -> list[Any]:
        """Every node: the grid, the road's nodes, and each occluder's node and label."""
        road = [h for h in (self.road_area, self.road_lines) if h is not None]
        return [self.ground, *road, *(h for o in self.occluders for h in (o.node, o.label))]

    def set_layers(self, layers: Layers) -> None:
        self.ground.set_height(layers.grid)
        if self.road_area is not None:
            self.road_area.position = (0.0, 0.0, layers.road)
        if self.road_lines is not None:
            self.road_lines.position = (0.0, 0.0, layers.road_lines)
        for o in self.occluders:
            o.set_layers(layers)

    def remove(self) -> None:
        for h in self.handles():
            h.remove()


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
    """Arrows drawn as flat double-sided meshes, one mesh per arrow, in the plane of their node
    (at height ``z`` [m]).

    viser's ``add_arrows`` (instanced 3D cones and cylinders) costs software WebGL ~5x the frame
    time of the whole rest of the scene; flat arrows read as well from the usual top view and
    keep headless browsers (and the browser tests) responsive. ``points`` takes the same
    (N, 2, 3) start/end array as ``add_arrows`` (its z is the arrow's height over the node).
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
        z: float = 0.0,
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
                position=(0.0, 0.0, float(z)),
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

    def set_height(self, z: float) -> None:
        for h in self.handles:
            h.position = (0.0, 0.0, float(z))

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


def _lift(handle, z: float) -> None:
    """Put a node whose geometry lies at z = 0 at height ``z`` [m]."""
    handle.position = (0.0, 0.0, float(z))


def _move_z(handle, z: float) -> None:
    """Keep a node's (x, y), change its height to ``z`` [m]."""
    x, y = (float(c) for c in handle.position[:2])
    handle.position = (x, y, float(z))


@dataclass
class ExplorerScene:
    """Handles of the explorer's scene for one case; :meth:`update` redraws from a state,
    :meth:`set_view` switches between the plan (:data:`PLAN`) and the 3D view (:data:`SOLID`)."""

    scene: viser.SceneApi
    site: Site
    cars: list[Car]
    labels: list[viser.LabelHandle]
    outlines: list[viser.LineSegmentsHandle]
    arrows_pre: FlatArrows
    arrows_rim: FlatArrows
    arrows_post: FlatArrows
    impulse: FlatArrows
    plane: viser.LineSegmentsHandle
    overlap: viser.LineSegmentsHandle
    paths: list[viser.LineSegmentsHandle]
    rest_outlines: list[viser.LineSegmentsHandle]
    recorded_outlines: list[viser.LineSegmentsHandle]
    secondary: viser.LineSegmentsHandle
    gizmo: viser.TransformControlsHandle
    layers: Layers = PLAN
    map_image: viser.ImageHandle | None = None
    contours: viser.LineSegmentsHandle | None = None
    scale_bar: viser.LineSegmentsHandle | None = None
    scale_label: viser.LabelHandle | None = None
    prefix: str = "/explorer"

    @property
    def world(self) -> list[Any]:
        """The site's nodes (grid, road, occluders and their labels)."""
        return self.site.handles()

    @classmethod
    def build(
        cls,
        scene: viser.SceneApi,
        state: AppState,
        *,
        prefix: str = "/explorer",
        layers: Layers = PLAN,
    ) -> ExplorerScene:
        sc, ex, ed = state.scenario, state.explorer, state.editor
        assert sc is not None and ex is not None and ed is not None
        L = layers
        set_lighting(scene, L.flat)
        site = Site.build(scene, sc, ex.poi, L)
        cars = [
            add_car(
                scene,
                f"{prefix}/car{i + 1}",
                v,
                VEHICLE_COLOURS[i],
                opacity=0.6,
                base=L.car,
                scale=L.car_scale(),
            )
            for i, v in enumerate(ed.vehicles)
        ]
        labels = [
            scene.add_label(
                f"{prefix}/label{i + 1}",
                f"{i + 1}: {v.name}",
                position=(*label_position(ed.vehicles, i), L.label),
                anchor="bottom-center",
                font_screen_scale=LABEL_SCALE,
            )
            for i, v in enumerate(ed.vehicles)
        ]
        outlines = [
            add_lines(
                scene,
                f"{prefix}/outline{i + 1}",
                _segments3(v.outline(), 0.0, closed=True),
                VEHICLE_COLOURS[i],
                LINE_PX["outline"],
                z=L.outline,
            )
            for i, v in enumerate(ed.vehicles)
        ]
        arrows_pre = FlatArrows(
            scene,
            f"{prefix}/velocity_pre",
            np.array(PRE_COLOURS, dtype=np.uint8),
            shaft=0.12,
            head=0.45,
            head_length=0.5,
            z=L.arrow_pre,
        )
        arrows_rim = FlatArrows(
            scene,
            f"{prefix}/velocity_post_rim",
            [ARROW_RIM, ARROW_RIM],
            shaft=0.16,
            head=0.5,
            head_length=0.52,
            z=L.arrow_rim,
        )
        arrows_post = FlatArrows(
            scene,
            f"{prefix}/velocity_post",
            np.array(POST_COLOURS, dtype=np.uint8),
            shaft=0.08,
            head=0.35,
            head_length=0.4,
            z=L.arrow_post,
        )
        impulse = FlatArrows(
            scene,
            f"{prefix}/impulse",
            [IMPULSE_COLOUR],
            shaft=0.14,
            head=0.5,
            head_length=0.5,
            z=L.impulse,
        )
        dummy = _segments3(np.zeros((0, 2)), 0.0)

        def lines(name: str, colour, key: str, z: float) -> viser.LineSegmentsHandle:
            return add_lines(scene, f"{prefix}/{name}", dummy, colour, LINE_PX[key], z=z)

        plane = lines("contact_plane", PLANE_COLOUR, "plane", L.plane)
        overlap = lines("overlap", OVERLAP_COLOUR, "overlap", L.overlap)
        paths = [lines(f"path{i + 1}", VEHICLE_COLOURS[i], "path", L.path) for i in range(2)]
        rest = [lines(f"rest{i + 1}", VEHICLE_COLOURS[i], "rest", L.rest) for i in range(2)]
        recorded = [
            lines(f"recorded_rest{i + 1}", RECORDED_COLOUR, "recorded", L.recorded)
            for i in range(2)
        ]
        secondary = lines("secondary_impacts", SECONDARY_COLOUR, "secondary", L.secondary)
        gizmo = scene.add_transform_controls(
            f"{prefix}/poi",
            scale=GIZMO_SCALE,
            active_axes=(True, True, False),
            depth_test=False,
            position=(*ex.poi, L.gizmo),
            wxyz=yaw_wxyz(ex.contact_plane_angle),
        )
        out = cls(
            scene,
            site,
            cars,
            labels,
            outlines,
            arrows_pre,
            arrows_rim,
            arrows_post,
            impulse,
            plane,
            overlap,
            paths,
            rest,
            recorded,
            secondary,
            gizmo,
            layers=L,
            prefix=prefix,
        )
        out.update(state)
        return out

    def update(self, state: AppState, *, move_gizmo: bool = True) -> None:
        """Redraw arrows, impulse, contact plane, outlines, paths and rest outlines from
        ``state``, and the gizmo unless the change came from the gizmo itself.

        ``move_gizmo=False`` is a gizmo drag: the gizmo moves in the browser on its own, and the
        rest follows at most every :data:`DRAG_SCENE_INTERVAL` (a scene update slows a
        software-rendered page's handling of the next mouse move more than anything else the
        server sends); the caller redraws once more when the drag has settled (the GUI's settle
        refresh, :mod:`crashviz.app.settle`, calls this with ``move_gizmo=True``).
        """
        ex, ed = state.explorer, state.editor
        if ex is None or ed is None:
            return
        now = time.monotonic()
        if not move_gizmo and now - self._drawn_at < DRAG_SCENE_INTERVAL:
            self.skipped += 1
            return
        self._drawn_at = now
        r = ex.result
        cog = np.array([v.position for v in ed.vehicles])
        v_pre = np.array([v.velocity for v in ed.vehicles])
        self.arrows_pre.points = _arrows3(cog, cog + ARROW_TIME * v_pre, 0.0)
        poi = np.asarray(ex.poi, dtype=float)
        if r is not None:
            v_post = np.asarray(r.velocity_post, dtype=float)
            post = _arrows3(cog, cog + ARROW_TIME * v_post, 0.0)
            self.arrows_post.points = post
            self.arrows_rim.points = rim_points(post)
            dv1 = np.asarray(r.impulse, dtype=float) / ed.vehicles[0].mass
            self.impulse.points = _arrows3(poi[None], poi[None] + ARROW_TIME * dv1[None], 0.0)
        t = np.array(tangent(ex))
        ends = np.array([poi - PLANE_HALF * t, poi + PLANE_HALF * t])
        self.plane.points = _segments3(ends, 0.0)
        self._drawn["plane"] = ends
        self._drawn["poi"] = poi[None] + GIZMO_SCALE * np.array(
            [[-0.7, -0.7], [0.7, -0.7], [0.7, 0.7], [-0.7, 0.7]]
        )
        if move_gizmo:
            self.gizmo.position = (float(poi[0]), float(poi[1]), self.layers.gizmo)
            self.gizmo.wxyz = yaw_wxyz(ex.contact_plane_angle)
        self._update_configuration(ex, ed)
        self._update_post_crash(ed)

    def _update_configuration(self, ex: Explorer, ed: Editor) -> None:
        """Cars, labels and the overlap follow edited poses (sent only when they change)."""
        for i, v in enumerate(ed.vehicles):
            pose = (float(v.position[0]), float(v.position[1]), float(v.heading))
            if self._poses[i] != pose:
                self._poses[i] = pose
                self.cars[i].set_pose(*pose)
                corners = np.asarray(v.outline(), dtype=float)
                self.outlines[i].points = _segments3(corners, 0.0, closed=True)
                self._drawn[f"outline{i}"] = corners
        for i in range(2):
            key = (self._poses[i], self._poses[1 - i])
            if self._label_at[i] != key:
                self._label_at[i] = key
                self.labels[i].position = (*label_position(ed.vehicles, i), self.layers.label)
        c = ex.contact
        if c is not self._contact:
            self._contact = c
            ring = None
            if c is not None and getattr(c, "contact", False):
                ring = np.asarray(c.overlap, dtype=float)
            ok = ring is not None and ring.ndim == 2 and len(ring) >= 3
            if ok:
                assert ring is not None
                self.overlap.points = _segments3(ring, 0.0, closed=True)
            self._shown["overlap"] = ok

    def _update_post_crash(self, ed: Editor) -> None:
        """Paths to rest, rest outlines, recorded rest outlines and secondary impacts."""
        for i in range(2):
            path = run_out_path(ed, i)
            self._shown[f"path{i}"] = len(path) >= 2
            drawn = simplify_polyline(path) if len(path) >= 2 else np.zeros((0, 2))
            self._drawn[f"path{i}"] = drawn
            if len(path) >= 2:
                self.paths[i].points = _segments3(drawn, 0.0)
            ring = rest_outline(ed, i)
            self._shown[f"rest{i}"] = ring is not None
            self._drawn[f"rest{i}"] = np.zeros((0, 2)) if ring is None else np.asarray(ring)
            if ring is not None:
                self.rest_outlines[i].points = _segments3(ring, 0.0, closed=True)
            rec = recorded_outline(ed, i)
            self._shown[f"recorded{i}"] = rec is not None
            self._drawn[f"recorded{i}"] = np.zeros((0, 2)) if rec is None else np.asarray(rec)
            if rec is not None and self._recorded_drawn[i] is not ed.recorded:
                self.recorded_outlines[i].points = dashed_ring(rec, 0.0)
                self._recorded_drawn[i] = ed.recorded
        hits = secondary_impacts(ed)
        self._shown["secondary"] = bool(hits)
        pts = np.array([p for _, p, _ in hits], dtype=float).reshape(-1, 2)
        self._drawn["secondary"] = pts
        if hits:
            self.secondary.points = crosses(pts, 0.0)

    # ------------------------------------------------------------------ views
    def set_view(self, frame: TopDownFrame | None) -> None:
        """The Top-down view (``frame``: its framing; the plan layers and a scale bar for that
        framing) or the 3D view (None: solid layers, no scale bar, since one length cannot fit
        every depth)."""
        layers = PLAN if frame is not None else SOLID
        if layers is not self.layers:
            self.set_layers(layers)
        set_lighting(self.scene, layers.flat)  # the replay may have changed it
        self.site.ground.cover(self.ground_box(frame))
        self.set_scale_bar(frame)

    def ground_box(self, frame: TopDownFrame | None) -> tuple[float, float, float, float]:
        """The ground (x0, x1, y0, y1) [m] the grid covers: in the plan, what the whole canvas
        shows with :data:`GRID_MARGIN` of it more on every side; in 3D, :data:`GRID_3D` round the
        middle of what the explorer draws."""
        if frame is not None:
            (x, y), (hw, hh) = frame.look_at, frame.half_size
            k = 1.0 + GRID_MARGIN
            return (x - k * hw, x + k * hw, y - k * hh, y + k * hh)
        pts = self.solid_points()
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        half = 0.5 * GRID_3D
        return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)

    def set_layers(self, layers: Layers) -> None:
        """Put every node at its height in ``layers`` (node positions only: no geometry)."""
        L = self.layers = layers
        set_lighting(self.scene, L.flat)
        self.site.set_layers(L)
        for car in self.cars:
            car.set_layers(L.car, L.car_scale())
        for label in self.labels:
            _move_z(label, L.label)
        for h in self.outlines:
            _lift(h, L.outline)
        self.arrows_pre.set_height(L.arrow_pre)
        self.arrows_rim.set_height(L.arrow_rim)
        self.arrows_post.set_height(L.arrow_post)
        self.impulse.set_height(L.impulse)
        _lift(self.plane, L.plane)
        _lift(self.overlap, L.overlap)
        for i in range(2):
            _lift(self.paths[i], L.path)
            _lift(self.rest_outlines[i], L.rest)
            _lift(self.recorded_outlines[i], L.recorded)
        _lift(self.secondary, L.secondary)
        _move_z(self.gizmo, L.gizmo)
        if self.map_image is not None:
            _move_z(self.map_image, L.map)
        if self.contours is not None:
            _lift(self.contours, L.contours)
        if self.scale_bar is not None and self.scale_label is not None:
            _lift(self.scale_bar, L.scale_bar)
            _move_z(self.scale_label, L.label)

    def solid_points(self) -> np.ndarray:
        """Every point (N, 3) [m] the 3D view must show: both cars (footprint and roof), the
        outlines, the paths to rest, the simulated and recorded rest outlines, the secondary
        impacts, the contact plane and the gizmo, at their 3D heights."""
        S = SOLID
        heights = {
            "outline": S.outline,
            "path": S.path,
            "rest": S.rest,
            "recorded": S.recorded,
            "secondary": S.secondary,
            "plane": S.plane,
            "poi": S.gizmo,
        }
        out = []
        for key, pts in self._drawn.items():
            pts = np.asarray(pts, dtype=float).reshape(-1, 2)
            kind = key.rstrip("01")
            if len(pts) == 0 or (kind != "outline" and not self._shown.get(key, True)):
                continue
            zs = (0.0, CAR_HEIGHT, S.outline) if kind == "outline" else (heights[kind],)
            out += [np.column_stack([pts, np.full(len(pts), z)]) for z in zs]
        return np.concatenate(out) if out else np.zeros((1, 3))

    def oblique(self, image_size: tuple[int, int], fov: float) -> ObliqueFrame:
        """The 3D view's camera framing :meth:`solid_points` in the free part of the canvas."""
        return oblique_frame(self.solid_points(), image_size=image_size, fov=fov)

    def _explorer_nodes(self) -> list[Car | FlatArrows | viser.SceneNodeHandle]:
        """The nodes drawn for the explorer (one list for showing, hiding and removing)."""
        return [
            *self.cars,
            *self.labels,
            *self.outlines,
            self.arrows_rim,
            self.arrows_pre,
            self.arrows_post,
            self.impulse,
            self.plane,
            self.gizmo,
        ]

    def _post_crash_nodes(self) -> list[tuple[str, viser.SceneNodeHandle]]:
        """Nodes whose visibility also depends on their content (key in :attr:`_shown`)."""
        out: list[tuple[str, viser.SceneNodeHandle]] = [("overlap", self.overlap)]
        for i in range(2):
            out += [
                (f"path{i}", self.paths[i]),
                (f"rest{i}", self.rest_outlines[i]),
                (f"recorded{i}", self.recorded_outlines[i]),
            ]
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

    def set_scale_bar(self, frame: TopDownFrame | None) -> None:
        """Draw the scale bar for a top-down ``frame`` (lower left of the ground it shows), or
        hide it (``None``: the 3D view, where one length cannot fit every depth)."""
        self._bar_on = frame is not None
        if frame is None:
            if self.scale_bar is not None and self.scale_label is not None:
                self.scale_bar.visible = self.scale_label.visible = False
            return
        seg, length, at = scale_bar_segments(frame)
        text = f"{length:g} m"
        label_at = (*at, self.layers.label)
        if self.scale_bar is None or self.scale_label is None:
            self.scale_bar = add_lines(
                self.scene,
                f"{self.prefix}/scale_bar",
                seg,
                SCALE_BAR_COLOUR,
                LINE_PX["scale_bar"],
                z=self.layers.scale_bar,
            )
            self.scale_label = self.scene.add_label(
                f"{self.prefix}/scale_bar_label",
                text,
                position=label_at,
                anchor="bottom-center",
                font_screen_scale=LABEL_SCALE,
            )
        else:
            self.scale_bar.points = seg
            self.scale_label.text = text
            self.scale_label.position = label_at
            self.scale_bar.visible = self.scale_label.visible = True
        self.scale_length = length

    scale_length: float = 0.0
    skipped: int = 0
    """Drag updates not drawn (:meth:`update`)."""
    _drawn_at: float = -math.inf
    _bar_on: bool = False
    _contours_shown: bool = False
    _contour_src: object = None
    _label_at: list = dataclasses.field(default_factory=lambda: [None, None])
    _map_on: bool = False
    _poses: list = dataclasses.field(default_factory=lambda: [None, None])
    _contact: object = None
    _shown: dict = dataclasses.field(default_factory=dict)
    _drawn: dict = dataclasses.field(default_factory=dict)
    _recorded_drawn: list = dataclasses.field(default_factory=lambda: [None, None])

    def show_map(self, m: SensitivityMap | None, visible: bool) -> None:
        """Draw (or hide) the sensitivity map as a translucent image on the ground, under the
        paths, the cars and their outlines (:attr:`Layers.map`), with iso-lines of the delta-v
        (redone only when the grid changes, not when only the reference moves)."""
        self._map_on = visible and m is not None
        if m is None or not visible:
            if self.map_image is not None:
                self.map_image.visible = False
            if self.contours is not None:
                self.contours.visible = False
            return
        self._update_contours(m)
        img = map_image_rgba(m)
        x0, x1, y0, y1 = m.extent
        n = len(m.xs)
        # Grid values sit at cell centres; the image covers one cell more than the POI span.
        cell = (x1 - x0) / max(n - 1, 1)
        w = x1 - x0 + cell
        h = y1 - y0 + cell
        centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), self.layers.map)
        if self.map_image is None:
            self.map_image = self.scene.add_image(
                f"{self.prefix}/sensitivity_map",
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

    def _update_contours(self, m: SensitivityMap) -> None:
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
            seg2 = simplify_segments(contour_segments(m.xs, m.ys, dv, levels))
        self._contours_shown = len(seg2) > 0
        if not self._contours_shown:
            seg2 = np.zeros((1, 2, 2))
            seg2[0, 1, 0] = 1e-4
        seg = np.concatenate([seg2, np.zeros((*seg2.shape[:2], 1))], axis=2).astype(np.float32)
        if self.contours is None:
            self.contours = add_lines(
                self.scene,
                f"{self.prefix}/map_contours",
                seg,
                CONTOUR_COLOUR,
                LINE_PX["contour"],
                z=self.layers.contours,
            )
        else:
            self.contours.points = seg
        self.contours.visible = self._contours_shown

    contour_step: float = 0.0

    def remove(self) -> None:
        self.site.remove()
        for h in self._explorer_nodes():
            h.remove()
        for _, node in self._post_crash_nodes():
            node.remove()
        for extra in (self.map_image, self.contours, self.scale_bar, self.scale_label):
            if extra is not None:
                extra.remove()


def label_position(vehicles: Vehicles, i: int) -> tuple[float, float]:
    """Where vehicle ``i``'s name label goes (x, y) [m]: beyond its CoG on the side away from
    the other vehicle (half a car length out), so labels never sit over the contact zone between
    them; it does not move while the POI is dragged."""
    v = vehicles[i]
    c = np.asarray(v.position, dtype=float)
    d = c - np.asarray(vehicles[1 - i].position, dtype=float)
    n = float(np.hypot(*d))
    u = d / n if n > 1e-6 else np.array([math.cos(v.heading), math.sin(v.heading)])
    p = c + 0.5 * v.length * u
    return (float(p[0]), float(p[1]))


def rim_points(arrows: np.ndarray) -> np.ndarray:
    """Start/end points (N, 2, 3) of the rims under ``arrows``: the same arrows a little longer
    at both ends (drawn a layer below them), so a dark border shows round each."""
    a = np.asarray(arrows, dtype=float).copy()
    d = a[:, 1, :2] - a[:, 0, :2]
    n = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    a[:, 0, :2] -= 0.06 * d / n
    a[:, 1, :2] += 0.1 * d / n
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
            f"; olive lines: delta-v of {esc(vehicle_name)} every {contour_step * f:.4g} {unit}"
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
        (_swatch(v1), "vehicle 1 (outline over the sensitivity map)"),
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
        (
            _swatch(CONTOUR_COLOUR, "thin"),
            "map iso-lines of delta-v, olive (step in the map legend)",
        ),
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
