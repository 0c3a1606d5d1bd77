"""Replay: baseline versus CMS runs of the forward simulation, in the scene and as offline HTML.

The runs and the cursor are the replay model's (:class:`crashviz.app.replaymodel.ReplayModel`,
runs from :func:`crashviz.sim.simulate.simulate`); this module only draws them.
:class:`ReplayScene` draws one frame (vehicles, ghost, sensor rays) into any viser ``SceneApi``;
:class:`ReplayPanel` is the GUI of one session; :func:`export_html` records the replay with
viser's scene serializer into one self-contained HTML file.

Ray colours: red rays end on the other vehicle (a detection), dark grey rays end on an occluder
(sight blocked); rays that hit nothing within range are thin and pale blue, fainter than the
ground grid's lines, so they cannot be taken for it.

The camera (:func:`replay_framing`, a pure function of the replay model, the case and the
viewport) looks straight down and frames both vehicles and the part of every occluder that lies
between them at the cursor's time, so a sight obstruction is always in view; *Camera follows*
keeps it doing so as the time moves. The plot (:func:`plot_series`) carries the time cursor and one marker series per
event kind (detected, lost, the system's act, brake start, impact).
"""

from __future__ import annotations

import io
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from crashviz.app.casedata import CollisionSetup
from crashviz.app.replaymodel import SYSTEM_LABELS, SYSTEMS, ReplayModel
from crashviz.app.scene import (
    LABEL_SCALE,
    VEHICLE_COLOURS,
    Car,
    GroundGrid,
    add_car,
    add_ground,
    add_lines,
    add_occluders,
    add_road,
    set_lighting,
    topdown_near,
)
from crashviz.app.speedunit import speed_value
from crashviz.app.state import AppState, replay_readouts, replay_table
from crashviz.app.viserhost import stop_server, viser_server
from crashviz.core.htmltext import esc
from crashviz.sim import systems

if TYPE_CHECKING:
    import viser

RAY_COLOURS = {
    "vehicle": (220, 30, 30),
    "occluder": (70, 70, 70),
    "none": (222, 233, 246),
}
"""Rays by what they hit first; ``none`` is paler than the ground grid's cell lines (viser's
default (200, 200, 200) on white) and blue, not grey."""
RAY_THICKNESS = {"hit": 2.5, "none": 1.0}
"""Line width [screen px]: rays that end on something, rays that hit nothing."""
PANEL_INSET = 0.3
"""Fraction of the canvas width, on the right, that the camera keeps free for viser's control
panel floating over the scene."""
FRAME_MARGIN = 0.15
"""Relative margin around what the replay camera frames."""
FRAME_MIN = 24.0
"""Smallest ground extent [m] the replay camera frames (both vehicles in contact are not
filled into the whole screen)."""
OCCLUDER_REACH = 4.0
"""How far [m] around the hull of the two vehicles an occluder counts as between them."""
CAMERA_TILT = 0.01
"""Horizontal offset of the camera per metre of height: a straight-down view, tilted just
enough that the orbit controls keep +y as the screen's up."""
EVENT_MARKERS = (
    ("detected", "detected", "#2ca02c"),
    ("lost", "lost", "#9467bd"),
    ("act", "system acts", "#d62728"),
    ("brake_start", "brake start", "#8c564b"),
    ("collision", "impact", "#111111"),
)
"""Plot marker series: (key, label, colour); ``act`` is the system's decision event
(``triggered`` or ``warning``), ``collision`` the first impact."""
CURSOR_COLOUR = "#555555"
PLOT_POINTS = 700
"""At most about this many frames go into the plot (decimated; phase changes and markers kept)."""
GHOST_OPACITY = 0.3
FRAME_INTERVAL = 1.0 / 30.0
"""Wall-clock seconds between replay frames while playing (30 a second: only the cars, the
labels, the rays and the camera move, a few small messages)."""
PANEL_INTERVAL = 0.25
"""While playing, the panel (readouts, time slider, plot, table) follows the cursor at most this
often [s]; the scene and the camera every frame. A panel update re-renders markdown and the plot
in the browser, which at 20 per second held a software-rendered page to 4 frames/s."""
REPLAY_MIN_CAR_PX = 120.0
"""The replay opens at the earliest time at which its top-down framing draws each car at least
this long [px] (both cars at 50 km/h are some 100 m apart at the start of a run: framed whole,
each is a 20 px dash)."""
CELL_MIN_PX = 30.0
"""The replay ground's 1 m cells are drawn only while they are at least this far apart [px]
(closer than the opening framing's; farther out only the 10 m sections: software WebGL pays for
each long line, and the replay is for watching, not for reading positions off the grid)."""
GROUND_MAX = 400.0
"""Largest side [m] of the replay's ground grid."""
RAY_Z = 0.6
"""Height [m] of the sensor rays."""
LABEL_Z = 2.0
"""Height [m] of the replay's vehicle labels."""


def ray_segments(run, k: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Sensor rays of frame ``k`` as line segments (R, 2, 3) and per-endpoint colours (R, 2, 3);
    None when the frame has no sensor scan (baseline, or after the collision)."""
    tr = run.trajectory
    if tr.sensor_frame.size == 0 or tr.ray_end.size == 0:
        return None
    sf = int(tr.sensor_frame[k])
    if sf < 0:
        return None
    origin = np.asarray(tr.ray_origin[sf], dtype=float)
    ends = np.asarray(tr.ray_end[sf], dtype=float)
    hit = np.asarray(tr.ray_hit[sf])
    r = len(ends)
    pts = np.zeros((r, 2, 3), dtype=np.float32)
    pts[:, 0, :2] = origin
    pts[:, 1, :2] = ends
    pts[:, :, 2] = RAY_Z
    colours = np.empty((r, 3), dtype=np.uint8)
    colours[hit == 0] = RAY_COLOURS["vehicle"]
    colours[hit >= 1] = RAY_COLOURS["occluder"]
    colours[hit < 0] = RAY_COLOURS["none"]
    return pts, np.repeat(colours[:, None, :], 2, axis=1)


def equipped_vehicle(system: str) -> int | None:
    return systems.equipped(system)


def visible_box(f: Framing, aspect: float) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m]: the ground a straight-down framing shows in a viewport of
    ``aspect`` (width / height)."""
    hh = f.position[2] * math.tan(0.5 * f.fov)
    hw = hh * aspect
    x, y = f.look_at[0], f.look_at[1]
    return (x - hw, x + hw, y - hh, y + hh)


def replay_ground(
    rp: ReplayModel, sc: CollisionSetup, *, aspect: float, fov: float, step: float = 0.5
) -> tuple[tuple[float, float], float]:
    """Centre and side [m] of a square ground grid covering all the ground the replay's camera
    shows while following any run (its framing every ``step`` seconds, ghost-free), at most
    :data:`GROUND_MAX` on a side."""
    assert rp.runs
    boxes = []
    for system, run in rp.runs.items():
        shadow = ReplayModel(runs=rp.runs, system=system)
        t = run.trajectory.t
        for tk in np.arange(float(t[0]), float(t[-1]) + step, step):
            boxes.append(
                visible_box(replay_framing(shadow, sc, float(tk), aspect=aspect, fov=fov), aspect)
            )
    b = np.asarray(boxes, dtype=float)
    lo = np.array([b[:, 0].min(), b[:, 2].min()])
    hi = np.array([b[:, 1].max(), b[:, 3].max()])
    size = float(min(max(hi - lo) + 20.0, GROUND_MAX))  # + the grid's 10 m corner snap
    centre = 0.5 * (lo + hi)
    return (float(centre[0]), float(centre[1])), size


def opening_time(
    rp: ReplayModel,
    sc: CollisionSetup,
    *,
    aspect: float,
    fov: float,
    image_height: int,
    min_px: float = REPLAY_MIN_CAR_PX,
    step: float = 0.05,
) -> float:
    """The earliest cursor time [s] at which :func:`replay_framing` draws each car at least
    ``min_px`` long on a canvas ``image_height`` [px] tall; the first impact of the primary run
    (its end when it has none) if no earlier time does."""
    run = rp.runs[rp.system]
    t = run.trajectory.t
    last = float(run.time) if run.time is not None else float(t[-1])
    focal = 0.5 * image_height / math.tan(0.5 * fov)
    shortest = min(v.length for v in sc.vehicles)
    for tk in np.arange(float(t[0]), last + 1e-9, step):
        f = replay_framing(rp, sc, float(tk), aspect=aspect, fov=fov)
        if shortest * focal / f.position[2] >= min_px:
            return float(tk)
    return last


@dataclass
class ReplayScene:
    """Scene handles of a replay: its ground, the primary run's cars, the ghost run's cars and
    the rays; :meth:`update` sends only what the frame changes."""

    scene: viser.SceneApi
    cars: list[Car]
    ghost_cars: list[Car]
    rays: viser.LineSegmentsHandle | None
    paths: list
    labels: list[viser.LabelHandle]
    misses: viser.LineSegmentsHandle | None = None
    prefix: str = "/replay"
    ground: GroundGrid | None = None
    _frame_key: tuple | None = None

    @classmethod
    def build(
        cls,
        scene: viser.SceneApi,
        rp: ReplayModel,
        sc: CollisionSetup,
        *,
        prefix: str = "/replay",
        world: bool = False,
        aspect: float = 16.0 / 9.0,
        fov: float = math.radians(50.0),
    ) -> ReplayScene:
        """The replay's nodes; ``world``: also the road and the occluders (the app shares the
        explorer's). The ground grid covers what the following camera shows
        (:func:`replay_ground` for a viewport of ``aspect`` and vertical ``fov`` [rad])."""
        extra: list = []
        if world:
            extra += add_road(scene, sc.road, prefix=f"{prefix}/road")
            extra += add_occluders(scene, sc.occluders, prefix=f"{prefix}/occluders")
        centre, size = replay_ground(rp, sc, aspect=aspect, fov=fov)
        ground = add_ground(scene, centre, size, name=f"{prefix}/ground")
        cars = [
            add_car(scene, f"{prefix}/car{i + 1}", v, VEHICLE_COLOURS[i])
            for i, v in enumerate(sc.vehicles)
        ]
        ghost = [
            add_car(scene, f"{prefix}/ghost{i + 1}", v, VEHICLE_COLOURS[i], opacity=GHOST_OPACITY)
            for i, v in enumerate(sc.vehicles)
        ]
        labels = [
            scene.add_label(
                f"{prefix}/label{i + 1}",
                f"{i + 1}: {v.name}",
                position=(0.0, 0.0, LABEL_Z),
                anchor="bottom-center",
                font_screen_scale=LABEL_SCALE,
            )
            for i, v in enumerate(sc.vehicles)
        ]
        out = cls(scene, cars, ghost, None, extra, labels, None, prefix, ground)
        out.update(rp)
        return out

    def update(self, rp: ReplayModel) -> None:
        """Draw the frame at the cursor (nothing is sent when the frame shown is the same)."""
        if not rp.runs:
            return
        run = rp.runs[rp.system]
        k = rp.frame(rp.system)
        kg = rp.frame(rp.ghost) if rp.ghost is not None else None
        key = (rp.system, rp.ghost, k, kg)
        if key == self._frame_key:
            return
        self._frame_key = key
        pose = run.trajectory.pose[k]
        for i, car in enumerate(self.cars):
            car.set_pose(float(pose[i, 0]), float(pose[i, 1]), float(pose[i, 2]))
            self.labels[i].position = (float(pose[i, 0]), float(pose[i, 1]), LABEL_Z)
        if rp.ghost is not None and kg is not None:
            gpose = rp.runs[rp.ghost].trajectory.pose[kg]
            for i, car in enumerate(self.ghost_cars):
                car.visible = True
                car.set_pose(float(gpose[i, 0]), float(gpose[i, 1]), float(gpose[i, 2]))
        else:
            for car in self.ghost_cars:
                car.visible = False
        seg = ray_segments(run, k)
        if seg is None:
            for h in (self.rays, self.misses):
                if h is not None:
                    h.visible = False
            return
        pts, colours = seg
        miss = np.all(colours[:, 0] == RAY_COLOURS["none"], axis=1)
        self.rays = self._set_rays(self.rays, "rays", pts, colours, ~miss, "hit")
        self.misses = self._set_rays(self.misses, "misses", pts, colours, miss, "none")

    def _set_rays(self, handle, name: str, pts, colours, keep: np.ndarray, kind: str):
        """One line-segments node of all R rays' slots (rays that hit something, or rays that
        hit nothing): the slots of the other kind repeat one of this kind's rays, so the node
        keeps its size from frame to frame and is updated in place, never rebuilt."""
        if not np.any(keep):
            if handle is not None:
                handle.visible = False
            return handle
        first = int(np.argmax(keep))
        idx = np.where(keep, np.arange(len(keep)), first)
        p, c = pts[idx], colours[idx]
        if handle is None or len(handle.points) != len(p):
            if handle is not None:
                handle.remove()
            return add_lines(self.scene, f"{self.prefix}/{name}", p, c, RAY_THICKNESS[kind], z=0.0)
        handle.points = p
        handle.colors = c
        handle.visible = True
        return handle

    def set_visible(self, visible: bool, rp: ReplayModel) -> None:
        self._frame_key = None  # the next update redraws (and shows the rays again)
        for h in (*self.cars, *self.labels, *self.paths):
            h.visible = visible
        if self.ground is not None:
            self.ground.visible = visible
        for h in self.ghost_cars:
            h.visible = visible and rp.ghost is not None
        for rh in (self.rays, self.misses):
            if rh is not None:
                rh.visible = visible and rh.visible

    def remove(self) -> None:
        for h in (*self.cars, *self.ghost_cars, *self.paths, *self.labels):
            h.remove()
        if self.ground is not None:
            self.ground.remove()
        for rh in (self.rays, self.misses):
            if rh is not None:
                rh.remove()


def plot_data(run, unit: str = "km/h") -> tuple[np.ndarray, ...]:
    """uPlot series of one run on its frames: time [s], speed of both vehicles [``unit``],
    deceleration of both [m/s^2] (minus the time derivative of speed within each phase; the
    collision's jump in speed is not a deceleration and is left out)."""
    tr = run.trajectory
    t = np.asarray(tr.t, dtype=float)
    speed = np.asarray(tr.speed, dtype=float)
    decel = np.zeros_like(speed)
    phase = np.asarray(tr.phase)
    for ph in np.unique(phase):
        idx = np.flatnonzero(phase == ph)
        if len(idx) >= 2:
            decel[idx] = -np.gradient(speed[idx], t[idx], axis=0)
    decel = np.clip(decel, -20.0, 20.0)
    factor = speed_value(1.0, unit)
    return (t, factor * speed[:, 0], factor * speed[:, 1], decel[:, 0], decel[:, 1])


def marker_times(run) -> dict[str, list[float]]:
    """Times [s] of the plot's event markers (keys of :data:`EVENT_MARKERS`): the run's
    ``detected`` / ``lost`` events, its system's act, ``brake_start`` and the first impact."""
    act = systems.get(run.system).trigger_event
    out: dict[str, list[float]] = {key: [] for key, _, _ in EVENT_MARKERS}
    for e in run.events:
        key = "act" if e.kind == act else e.kind
        if key == "collision":
            if run.time is not None and abs(e.t - run.time) < 1e-9:
                out[key].append(float(e.t))
        elif key in out:
            out[key].append(float(e.t))
    return out


def plot_series(run, cursor: float, unit: str = "km/h") -> tuple[np.ndarray, ...]:
    """The replay plot's data: :func:`plot_data` (decimated to about :data:`PLOT_POINTS` frames,
    phase changes kept) plus one 0/1 series per event marker and one for the time cursor.

    uPlot takes no gaps in numeric arrays and needs strictly increasing x, so a marker at time
    ``te`` is three samples ``te - eps, te, te + eps`` with 0, 1, 0 (a vertical line on a scale
    from 0 to 1) and the other series are interpolated there."""
    t, *ys = plot_data(run, unit)
    n = len(t)
    step = max(1, int(math.ceil(n / PLOT_POINTS)))
    keep = np.zeros(n, bool)
    keep[::step] = True
    keep[-1] = True
    change = np.flatnonzero(np.diff(np.asarray(run.trajectory.phase)) != 0)
    keep[change] = keep[change + 1] = True
    marks = marker_times(run)
    eps = 1e-6
    spikes = sorted({*(x for v in marks.values() for x in v), float(cursor)})
    extra = np.array([x + d for x in spikes for d in (-eps, 0.0, eps)])
    x = np.union1d(t[keep], extra)
    cols = [np.interp(x, t, y) for y in ys]
    # a value exactly at the impact frame is the configuration's, not a blend across the jump
    for i, y in enumerate(ys):
        exact = np.searchsorted(t, x)
        hit = (exact < n) & (t[np.minimum(exact, n - 1)] == x)
        cols[i][hit] = y[exact[hit]]

    def spike_series(times: list[float]) -> np.ndarray:
        out = np.zeros(len(x))
        for te in times:
            out[np.abs(x - te) < 0.5 * eps] = 1.0
        return out

    markers = [spike_series(marks[key]) for key, _, _ in EVENT_MARKERS]
    return (x, *cols, *markers, spike_series([float(cursor)]))


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def plot_config(state: AppState) -> tuple[tuple, tuple, dict]:
    """uPlot series, axes and scales of the replay plot in :attr:`AppState.speed_unit`."""
    import viser.uplot as uplot

    assert state.scenario is not None
    unit = state.speed_unit
    names = [esc(v.name) for v in state.scenario.vehicles]
    c1, c2 = _hex(VEHICLE_COLOURS[0]), _hex(VEHICLE_COLOURS[1])
    act = systems.get(state.replay.system).trigger_event
    no_points = uplot.Series_Points(show=False)
    series = [
        uplot.Series(label="t [s]"),
        uplot.Series(label=f"{names[0]} speed [{unit}]", stroke=c1, width=2, scale="v"),
        uplot.Series(label=f"{names[1]} speed [{unit}]", stroke=c2, width=2, scale="v"),
        uplot.Series(
            label=f"{names[0]} decel [m/s^2]", stroke=c1, width=1, dash=(4.0, 3.0), scale="ms2"
        ),
        uplot.Series(
            label=f"{names[1]} decel [m/s^2]", stroke=c2, width=1, dash=(4.0, 3.0), scale="ms2"
        ),
    ]
    for key, label, colour in EVENT_MARKERS:
        text = act if key == "act" and state.replay.system != "baseline" else label
        series.append(
            uplot.Series(
                label=f"| {text}", stroke=colour, width=1.5, scale="mark", points=no_points
            )
        )
    series.append(
        uplot.Series(
            label="| time cursor",
            stroke=CURSOR_COLOUR,
            width=2,
            dash=(2.0, 2.0),
            scale="mark",
            points=no_points,
        )  # fmt: skip
    )
    axes = (
        uplot.Axis(label="t [s]"),
        uplot.Axis(scale="v", label=unit),
        uplot.Axis(scale="ms2", label="m/s^2", side=1, grid=uplot.Axis_Grid(show=False)),
    )
    scales = {
        "x": uplot.Scale(time=False),
        "v": uplot.Scale(),
        "ms2": uplot.Scale(),
        "mark": uplot.Scale(range=(0.0, 1.0)),
    }
    return tuple(series), axes, scales


# ---------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class Framing:
    """A straight-down camera: ``position`` and ``look_at`` [m] (z up), the vertical ``fov``
    [rad], and the ground box (``lo``, ``hi``) it was computed to show."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    fov: float
    lo: tuple[float, float]
    hi: tuple[float, float]


def occluders_between(outlines, occluders) -> list[np.ndarray]:
    """The parts (exterior rings, (V, 2)) of the occluders that lie between the vehicles: their
    intersection with the convex hull of all outlines grown by :data:`OCCLUDER_REACH`."""
    hull = shapely.MultiPoint(np.concatenate([np.asarray(o) for o in outlines])).convex_hull
    zone = hull.buffer(OCCLUDER_REACH)
    out = []
    for poly in occluders:
        part = shapely.Polygon(np.asarray(poly, dtype=float)).intersection(zone)
        for g in getattr(part, "geoms", [part]):
            if isinstance(g, shapely.Polygon) and not g.is_empty:
                out.append(np.asarray(g.exterior.coords, dtype=float))
    return out


def framed_points(rp: ReplayModel, sc: CollisionSetup, t: float | Sequence[float]) -> np.ndarray:
    """Ground points (n, 2) [m] the replay camera must show at time ``t`` (or at each of
    several times): both vehicles' outlines in the primary run (and the ghost run) and the
    occluder parts between them."""
    assert rp.runs
    runs = [rp.system] + ([rp.ghost] if rp.ghost else [])
    pts = []
    for tk in np.atleast_1d(np.asarray(t, dtype=float)):
        outlines = []
        for system in runs:
            tr = rp.runs[system].trajectory
            k = int(np.searchsorted(tr.t, tk + 1e-9, side="right")) - 1
            k = min(max(k, 0), len(tr.t) - 1)
            for i, v in enumerate(sc.vehicles):
                outlines.append(v.vehicle.outline(*(float(a) for a in tr.pose[k, i])))
        pts += outlines + occluders_between(outlines, [occ[2] for occ in sc.occluders])
    return np.concatenate(pts)


def replay_framing(
    rp: ReplayModel,
    sc: CollisionSetup,
    t: float | Sequence[float],
    *,
    aspect: float,
    fov: float,
    inset: float = PANEL_INSET,
    margin: float = FRAME_MARGIN,
    min_size: float = FRAME_MIN,
) -> Framing:
    """The straight-down camera that shows :func:`framed_points` at time ``t`` in a viewport
    of ``aspect`` (width / height) and vertical ``fov`` [rad], keeping the right ``inset`` of
    the width free (the control panel), with ``margin`` around and at least ``min_size`` m."""
    pts = framed_points(rp, sc, t)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), 0.5 * min_size) * (1.0 + margin)
    tan = math.tan(0.5 * fov)
    usable = max(1.0 - inset, 0.1)
    height = max(half[1] / tan, half[0] / (tan * aspect * usable))
    # the box is centred in the free part of the screen: shift the view right by the inset
    shift = height * tan * aspect * inset
    x0, y0 = float(centre[0] + shift), float(centre[1])
    return Framing(
        position=(x0, float(y0 - CAMERA_TILT * height), float(height)),
        look_at=(x0, y0, 0.0),
        fov=float(fov),
        lo=(float(lo[0]), float(lo[1])),
        hi=(float(hi[0]), float(hi[1])),
    )


def apply_framing(client, framing: Framing) -> bool:
    """Point a viser client's camera as ``framing`` says; False (nothing sent) while the
    client has not reported its camera yet."""
    try:
        client.camera.near = topdown_near(framing.position[2])
        client.camera.position = framing.position
        client.camera.look_at = framing.look_at
    except AssertionError:  # viser: the client's camera state is not known yet
        return False
    return True


# ---------------------------------------------------------------------------------- readouts
def table_markdown(state: AppState) -> str:
    """The baseline-vs-system table of the case (:func:`crashviz.app.state.replay_table`) as
    markdown."""
    rows = replay_table(state)
    if not rows or state.scenario is None:
        return ""
    n1, n2 = (esc(v.name) for v in state.scenario.vehicles)
    head = (
        "| System | Outcome | Impact speed 1 | Impact speed 2 | Delta-v 1 | Delta-v 2 |\n"
        "|---|---|---|---|---|---|"
    )
    body = [
        f"| {r['label']} | {r['outcome']} | {r['speed_1']} | {r['speed_2']} | "
        f"{r['delta_v_1']} | {r['delta_v_2']} |"
        for r in rows
    ]
    return "\n".join(
        [f"**Baseline vs system** (1: {n1}, 2: {n2}; delta-v of the first impact)", "", head, *body]
    )


def replay_markdown(state: AppState) -> str:
    """The replay readouts at the cursor as markdown (names escaped: viser renders raw HTML)."""
    r = replay_readouts(state)
    if not r:
        return f"_{esc(state.message or 'No replay yet.')}_"
    lines = [
        f"**{esc(r['system'])}** - {r['time']}",
        "",
        f"Speeds: {esc(r['speeds'])}",
        "",
        esc(r["cms"]),
        "",
        f"**{esc(r['outcome'])}**",
        "",
    ]
    if r.get("dv_note"):
        lines += [f"_{esc(r['dv_note'])}_", ""]
    lines.append(f"Events: {esc(r['events'])}")
    return "\n".join(lines)


class ReplayPanel:
    """Replay controls and scene of one session."""

    def __init__(self, session) -> None:
        self.session = session
        self.scene_handles: ReplayScene | None = None
        self.plot = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        gui = session.gui
        self.folder = gui.add_folder("Replay", visible=False)
        labels = [SYSTEM_LABELS[s] for s in SYSTEMS]
        self._system_of = {SYSTEM_LABELS[s]: s for s in SYSTEMS}
        with self.folder:
            self.system = gui.add_dropdown("System", labels, initial_value=labels[0])
            self.ghost = gui.add_dropdown("Ghost", ["none", *labels], initial_value="none")
            self.time = gui.add_slider("Time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0)
            self.play = gui.add_button("Play")
            self.speed = gui.add_slider("Speed", min=0.1, max=3.0, step=0.1, initial_value=1.0)
            self.to_impact = gui.add_button("Jump to impact")
            self.follow = gui.add_checkbox(
                "Camera follows",
                initial_value=True,
                hint="Top-down view that keeps both vehicles and the occluder between them in view",
            )
            self.info = gui.add_markdown("")
            self.plot_holder = gui.add_markdown("")
            self.table = gui.add_markdown("")
            self.export = gui.add_button(
                "Export", hint="Write this replay as one offline HTML file"
            )
            self.export_info = gui.add_markdown("")
        g = session._guarded
        self.system.on_update(g(self._on_system))
        self.ghost.on_update(g(self._on_system))
        self.time.on_update(g(lambda: self.state.set_time(self.time.value)))
        self.speed.on_update(g(lambda: self.state.set_replay_speed(self.speed.value)))
        self.play.on_click(lambda _e: self.toggle_play())
        self.to_impact.on_click(lambda _e: session._run(self._jump_to_impact))
        self.export.on_click(lambda e: self._export(e.client))
        self.follow.on_update(g(lambda: None))
        self._framed: Framing | None = None
        self._plot_key: tuple | None = None

    @property
    def state(self) -> AppState:
        return self.session.state

    # ------------------------------------------------------------------ actions
    def _on_system(self) -> None:
        ghost = None if self.ghost.value == "none" else self._system_of[self.ghost.value]
        self.state.select_replay_system(self._system_of[self.system.value], ghost)
        self._update_plot()

    def _jump_to_impact(self) -> None:
        run = self.state.replay.runs.get(self.state.replay.system)
        if run is not None and run.time is not None:
            self.state.set_time(run.time)
        elif run is not None:
            self.state.message = "No impact in this run: the collision was avoided"

    def toggle_play(self) -> None:
        s = self.state
        if s.replay.playing:
            s.replay.playing = False
            self._stop.set()
            self.play.label = "Play"
            return
        if not s.ensure_replay():
            self.session._run(lambda: None)
            return
        if s.replay.time >= s.replay.end() - 1e-9:
            s.set_time(s.replay.start())
        s.replay.playing = True
        self.play.label = "Pause"
        # A fresh event per playback: a paused loop that has not woken up yet must not resume.
        self._stop.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._play_loop, args=(self._stop,), daemon=True, name="crashviz-replay"
        )
        self._thread.start()

    def _play_loop(self, stop: threading.Event) -> None:
        """Advance the cursor on a :data:`FRAME_INTERVAL` clock (by the wall time that really
        passed, so a slow frame skips ahead instead of slowing the replay down): every tick
        moves the scene and the camera, the panel follows every :data:`PANEL_INTERVAL`."""
        last = time.perf_counter()
        panel_at = last
        tick = last
        while True:
            tick += FRAME_INTERVAL
            if stop.wait(max(0.0, tick - time.perf_counter())):
                break
            now = time.perf_counter()
            tick = max(tick, now - FRAME_INTERVAL)  # after a long frame, do not race to catch up
            dt, last = now - last, now
            with_panel = now - panel_at >= PANEL_INTERVAL
            if with_panel:
                panel_at = now
            if not self._frame(dt, with_panel) or not self.state.replay.playing:
                break
        if stop is self._stop:  # not superseded by a newer playback
            self.state.replay.playing = False
            self.play.label = "Play"
            self.session._run(lambda: None)  # the panel at the time it stopped

    def _frame(self, dt: float, with_panel: bool) -> bool:
        """One playback tick: advance by ``dt`` [s] of wall time and draw; the whole panel too
        when ``with_panel`` or at the end. Returns whether to go on; never raises (an error
        becomes the state's message and stops the playback)."""
        s = self.session
        with s.lock:
            try:
                done = self.state.advance(dt)
                if with_panel or done:
                    s.refresh()
                elif self.scene_handles is not None and s.mode == "Replay":
                    self.scene_handles.update(self.state.replay)
                    if self.follow.value:
                        self.frame_camera()
                return not done
            except Exception as exc:  # noqa: BLE001 - keep the server alive, show the error
                self.state.message = f"Internal error: {exc}"
                s.refresh()
                return False

    def _export(self, client) -> None:
        s = self.state
        if not s.ensure_replay():
            self.export_info.content = f"Export failed: {esc(s.message)}"
            return
        try:
            html = export_html(s)
        except Exception as exc:  # noqa: BLE001
            self.export_info.content = f"Export failed: {esc(exc)}"
            return
        assert s.scenario is not None  # replay runs exist only for a loaded case
        name = f"crashviz-replay-{s.scenario.case_id}-{s.replay.system}.html"
        path = self.session.config.export_dir / name
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(html, encoding="utf-8")
            where = f"Wrote {path} ({len(html) / 1e6:.1f} MB)"
        except OSError as exc:
            where = f"Could not write {path}: {exc}"
        if client is not None:
            client.send_file_download(name, html.encode("utf-8"))
        self.export_info.content = esc(where)  # the path is text (markdown renders raw HTML)
        self.last_export = path

    # ------------------------------------------------------------------ drawing
    def load_case(self) -> None:
        """A new case is open: forget the old replay (runs are computed on first use)."""
        self.clear()

    def clear(self) -> None:
        self.stop()
        if self.scene_handles is not None:
            self.scene_handles.remove()
            self.scene_handles = None
        if self.plot is not None:
            self.plot.remove()
            self.plot = None
        self._plot_key = None
        self._framed = None

    def set_active(self, active: bool) -> None:
        s = self.session
        self.folder.visible = active
        for f in (s.explorer_folder, s.config_folder, s.explain_folder, s.map_folder):
            f.visible = not active
        sc, rp = s.state.scenario, s.state.replay
        if active and sc is not None and s.state.ensure_replay():
            self.time.min = round(rp.start(), 2)
            self.time.max = round(rp.end(), 2)
            if self.scene_handles is None:
                aspect, fov, height = self.viewport()
                # a new case's replay opens with both cars framed large enough to see
                s.state.set_time(opening_time(rp, sc, aspect=aspect, fov=fov, image_height=height))
                self.scene_handles = ReplayScene.build(s.scene, rp, sc, aspect=aspect, fov=fov)
                self._update_plot()
        if self.scene_handles is not None:
            self.scene_handles.set_visible(active, rp)
        if s.explorer is not None:  # the replay draws its own, larger ground
            s.explorer.site.ground.visible = not (active and self.scene_handles is not None)
        if active:  # a top-down view: flat light (the explorer sets its own when it is back)
            set_lighting(s.scene, True)
        self._framed = None
        if active:
            self.frame_camera()
        if not active and s.state.replay.playing:
            self.toggle_play()

    def viewport(self) -> tuple[float, float, int]:
        """Aspect (width / height), vertical field of view [rad] and height [px] of the tab's
        canvas (16:9, 50 deg and 1080 px before the browser has reported its camera)."""
        client = self.session.client
        try:
            cam = client.camera
            return float(cam.aspect), float(cam.fov), int(cam.image_height)
        except (AssertionError, AttributeError, TypeError, ValueError):
            return 16.0 / 9.0, math.radians(50.0), 1080

    def frame_camera(self) -> Framing | None:
        """Point the tab's camera at the replay (:func:`replay_framing` at the cursor, for the
        tab's own viewport; the ground's 1 m cells only while :data:`CELL_MIN_PX` apart);
        returns the framing applied, or None."""
        s = self.session
        client = s.client
        sc, rp = s.state.scenario, s.state.replay
        if client is None or sc is None or not rp.runs:
            return None
        try:
            aspect, fov = float(client.camera.aspect), float(client.camera.fov)
        except AssertionError:  # the client has not reported its camera yet
            return None
        framing = replay_framing(rp, sc, rp.time, aspect=aspect, fov=fov)
        handles = self.scene_handles
        if handles is not None and handles.ground is not None:
            _, _, height = self.viewport()
            ppm = 0.5 * height / (math.tan(0.5 * fov) * framing.position[2])
            handles.ground.cells.visible = ppm >= CELL_MIN_PX
        old = self._framed
        if old is not None and np.allclose(old.position, framing.position, atol=0.05):
            return old
        if apply_framing(client, framing):
            self._framed = framing
            return framing
        return None

    def refresh(self) -> None:
        """Push the replay state into the widgets and the scene."""
        s = self.state
        self.info.content = replay_markdown(s)
        self.table.content = table_markdown(s)
        if s.replay.runs:
            self.time.value = round(s.replay.time, 2)
        if self.scene_handles is not None and self.session.mode == "Replay":
            self.scene_handles.update(s.replay)
            self._update_plot()
            if self.follow.value:
                self.frame_camera()

    def _update_plot(self) -> None:
        """Draw or update the plot: data with the cursor at the replay time, series and axes
        in the speed unit (sent only when something changed)."""
        s = self.state
        if not s.replay.runs or s.scenario is None:
            return
        run = s.replay.runs[s.replay.system]
        key = (s.replay.system, s.speed_unit, round(s.replay.time, 3))
        if key == self._plot_key and self.plot is not None:
            return
        data = plot_series(run, s.replay.time, s.speed_unit)
        series, axes, scales = plot_config(s)
        if self.plot is not None:
            if self._plot_key is None or self._plot_key[:2] != key[:2]:
                self.plot.series = series
                self.plot.axes = axes
            self.plot.data = data
            self._plot_key = key
            return
        with self.folder:
            self.plot = self.session.gui.add_uplot(
                data,
                series,
                axes=axes,
                scales=scales,
                title="Speed and deceleration (| markers: events, dashed grey: now)",
                aspect=1.4,
                order=self.plot_holder.order,
            )
        self._plot_key = key

    def stop(self) -> None:
        self._stop.set()
        self.state.replay.playing = False


def plot_svg(state: AppState, system: str | None = None) -> str:
    """Speed [speed unit] and deceleration [m/s^2] against time of a run, with its event
    markers, as an inline SVG (matplotlib, no pyplot state)."""
    from matplotlib.figure import Figure

    assert state.scenario is not None
    run = state.replay.runs[system or state.replay.system]
    unit = state.speed_unit
    t, v1, v2, d1, d2 = plot_data(run, unit)
    names = [v.name for v in state.scenario.vehicles]
    fig = Figure(figsize=(7.0, 3.4))
    ax = fig.add_subplot()
    c = [tuple(x / 255.0 for x in col) for col in VEHICLE_COLOURS]
    ax.plot(t, v1, color=c[0], lw=2, label=f"{names[0]} speed")
    ax.plot(t, v2, color=c[1], lw=2, label=f"{names[1]} speed")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"speed [{unit}]")
    ax2 = ax.twinx()
    ax2.plot(t, d1, color=c[0], lw=1, ls="--", label=f"{names[0]} decel")
    ax2.plot(t, d2, color=c[1], lw=1, ls="--", label=f"{names[1]} decel")
    ax2.set_ylabel("deceleration [m/s^2]")
    act = systems.get(run.system).trigger_event
    for key, label, colour in EVENT_MARKERS:
        for k, te in enumerate(marker_times(run)[key]):
            text = act if key == "act" else label
            ax.axvline(te, color=colour, lw=1.2, label=f"| {text}" if k == 0 else None)
    ax.set_title(f"{SYSTEM_LABELS[run.system]}: speed and deceleration")
    lines = ax.get_legend_handles_labels()
    more = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="lower left")
    fig.tight_layout()
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    text = buf.getvalue()
    return text[text.index("<svg") :]


def readouts_html(state: AppState) -> str:
    """The replay panel's readouts (at the cursor), the event log, the delta-v note and the
    baseline-vs-system table as one HTML block (every text escaped)."""
    r = replay_readouts(state)
    assert state.scenario is not None
    run = state.replay.runs[state.replay.system]
    n1, n2 = (esc(v.name) for v in state.scenario.vehicles)
    parts = [
        f"<h3>{esc(state.scenario.title)}</h3>",
        f"<p><b>{esc(r.get('system', ''))}</b> - readouts at {esc(r.get('time', ''))}</p>",
        f"<p>Speeds: {esc(r.get('speeds', ''))}</p>",
        f"<p>{esc(r.get('cms', ''))}</p>",
        f"<p><b>{esc(r.get('outcome', ''))}</b></p>",
    ]
    if r.get("dv_note"):
        parts.append(f"<p><i>{esc(r['dv_note'])}</i></p>")
    log = ", ".join(
        f"{e.kind}{'' if e.vehicle is None else ' ' + str(e.vehicle)} {e.t:.2f} s"
        for e in run.events
    )
    parts.append(f"<p>Events (whole run): {esc(log or 'none')}</p>")
    rows = "".join(
        "<tr>"
        + "".join(
            f"<td>{esc(row[k])}</td>"
            for k in ("label", "outcome", "speed_1", "speed_2", "delta_v_1", "delta_v_2")
        )
        + "</tr>"
        for row in replay_table(state)
    )
    parts.append(
        f"<p><b>Baseline vs system</b> (1: {n1}, 2: {n2}; delta-v of the first impact)</p>"
        "<table border='1' cellspacing='0' cellpadding='3'><tr><th>System</th><th>Outcome</th>"
        "<th>Impact speed 1</th><th>Impact speed 2</th><th>Delta-v 1</th><th>Delta-v 2</th>"
        f"</tr>{rows}</table>"
    )
    return "\n".join(parts)


def _export_overlay(state: AppState) -> str:
    """The readouts and the plot as a fixed panel over the right of the exported page (the
    part :data:`PANEL_INSET` keeps free of the scene)."""
    return (
        "<div id='crashviz-readouts' style='position:fixed;top:0;right:0;bottom:0;"
        f"width:{100 * PANEL_INSET:.0f}%;overflow:auto;z-index:1000;padding:8px;"
        "background:rgba(255,255,255,0.94);font:13px sans-serif;color:#222'>"
        f"{readouts_html(state)}<div id='crashviz-plot'>{plot_svg(state)}</div></div>"
    )


def export_html(state: AppState, *, fps: float = 20.0) -> str:
    """The current replay (primary run, ghost if selected) as one self-contained HTML string.

    A private viser server on a free loopback port holds only the replay scene; its scene
    serializer records one pose update per frame with ``insert_sleep`` between frames, and
    ``as_html`` embeds the recording and viser's client into one file that plays offline.
    """
    sc, view = state.scenario, state.replay
    assert view.runs and sc is not None
    server = viser_server()
    try:
        server.scene.set_up_direction("+z")
        run = view.runs[view.system]
        t = run.trajectory.t
        centre = tuple(np.mean(run.trajectory.pose[:, :, :2].reshape(-1, 2), axis=0))
        # A fixed top-down view (an export cannot follow): the vehicles and the occluder
        # between them over the last seconds before the impact (or the closest approach).
        t_ref = run.time if run.time is not None else float(t[-1])
        times = np.linspace(max(float(t[0]), t_ref - 3.0), t_ref, 7)
        framing = replay_framing(
            view, sc, times.tolist(), aspect=16.0 / 9.0, fov=server.initial_camera.fov
        )
        server.initial_camera.near = topdown_near(framing.position[2])
        set_lighting(server.scene, True)
        server.initial_camera.position = framing.position
        server.initial_camera.look_at = framing.look_at
        # A copy of the replay so the export's cursor does not move the user's.
        shadow = ReplayModel(runs=view.runs, system=view.system, ghost=view.ghost, time=float(t[0]))
        rs = ReplayScene.build(
            server.scene, shadow, sc, world=True, aspect=16.0 / 9.0, fov=server.initial_camera.fov
        )
        server.scene.add_label(
            "/replay/title",
            f"{sc.title}: {SYSTEM_LABELS[view.system]}"
            + (f" (ghost: {SYSTEM_LABELS[view.ghost]})" if view.ghost else ""),
            position=(float(centre[0]), float(centre[1]), 6.0),
            font_screen_scale=LABEL_SCALE,
        )
        serializer = server.get_scene_serializer()
        step = 1.0 / fps
        for tk in np.arange(float(t[0]), float(t[-1]) + 1e-9, step):
            shadow.time = float(tk)
            rs.update(shadow)
            serializer.insert_sleep(step)
        html = serializer.as_html()
    finally:
        stop_server(server)
    body = html.find("<body")
    at = html.index(">", body) + 1 if body >= 0 else len(html)
    return html[:at] + _export_overlay(state) + html[at:]
