"""Replay: baseline versus CMS runs of the forward simulation, in the scene and as offline HTML.

The runs come from :func:`crashviz.simulate.simulate` through :meth:`AppState.ensure_replay`; this
module only draws them. :class:`ReplayScene` draws one frame (vehicles, ghost, sensor rays) into
any viser ``SceneApi``; :class:`ReplayPanel` is the GUI of one session; :func:`export_html`
records the replay with viser's scene serializer into one self-contained HTML file.

Ray colours: red rays end on the other vehicle (a detection), dark grey rays end on an occluder
(sight blocked), light rays hit nothing within range.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from crashviz import systems
from crashviz.app.scene import (
    VEHICLE_COLOURS,
    add_car,
    add_ground,
    add_occluders,
    add_road,
    yaw_wxyz,
)
from crashviz.app.state import SYSTEM_LABELS, SYSTEMS, AppState
from crashviz.app.viserhost import stop_server, viser_server
from crashviz.htmltext import esc
from crashviz.units import ms_to_kmh

if TYPE_CHECKING:
    import viser

RAY_COLOURS = {
    "vehicle": (220, 30, 30),
    "occluder": (70, 70, 70),
    "none": (170, 200, 230),
}
GHOST_OPACITY = 0.3
FRAME_INTERVAL = 0.05
"""Wall-clock seconds between replay frames while playing (viser shows about 20 updates/s)."""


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
    pts[:, :, 2] = 0.6
    colours = np.empty((r, 3), dtype=np.uint8)
    colours[hit == 0] = RAY_COLOURS["vehicle"]
    colours[hit >= 1] = RAY_COLOURS["occluder"]
    colours[hit < 0] = RAY_COLOURS["none"]
    return pts, np.repeat(colours[:, None, :], 2, axis=1)


def equipped_vehicle(system: str) -> int | None:
    return systems.equipped(system)


@dataclass
class ReplayScene:
    """Scene handles of a replay: the primary run's cars, the ghost run's cars and the rays."""

    scene: viser.SceneApi
    cars: list[viser.FrameHandle]
    ghost_cars: list[viser.FrameHandle]
    rays: viser.LineSegmentsHandle | None
    paths: list[viser.SceneNodeHandle]
    labels: list[viser.LabelHandle]

    @classmethod
    def build(
        cls, scene: viser.SceneApi, state: AppState, *, prefix: str = "/replay", world: bool = False
    ) -> ReplayScene:
        sc = state.scenario
        assert sc is not None
        extra: list = []
        if world:
            extra += add_road(scene, sc.road, prefix=f"{prefix}/road")
            extra += add_occluders(scene, sc.occluders, prefix=f"{prefix}/occluders")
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
                position=(0.0, 0.0, 2.0),
                anchor="bottom-center",
            )
            for i, v in enumerate(sc.vehicles)
        ]
        out = cls(scene, cars, ghost, None, extra, labels)
        out.update(state)
        return out

    def update(self, state: AppState) -> None:
        if not state.replay_runs:
            return
        view = state.replay
        run = state.replay_runs[view.system]
        k = state.replay_frame(view.system)
        pose = run.trajectory.pose[k]
        for i, car in enumerate(self.cars):
            car.position = (float(pose[i, 0]), float(pose[i, 1]), 0.0)
            car.wxyz = yaw_wxyz(float(pose[i, 2]))
            self.labels[i].position = (float(pose[i, 0]), float(pose[i, 1]), 2.0)
        if view.ghost is not None:
            g = state.replay_runs[view.ghost]
            kg = state.replay_frame(view.ghost)
            gpose = g.trajectory.pose[kg]
            for i, car in enumerate(self.ghost_cars):
                car.visible = True
                car.position = (float(gpose[i, 0]), float(gpose[i, 1]), 0.0)
                car.wxyz = yaw_wxyz(float(gpose[i, 2]))
        else:
            for car in self.ghost_cars:
                car.visible = False
        seg = ray_segments(run, k)
        if seg is None:
            if self.rays is not None:
                self.rays.visible = False
        elif self.rays is None or len(self.rays.points) != len(seg[0]):
            if self.rays is not None:
                self.rays.remove()
            self.rays = self.scene.add_line_segments("/replay/rays", seg[0], seg[1], thickness=0.04)
        else:
            self.rays.points = seg[0]
            self.rays.colors = seg[1]
            self.rays.visible = True

    def set_visible(self, visible: bool, state: AppState) -> None:
        for h in (*self.cars, *self.labels, *self.paths):
            h.visible = visible
        for h in self.ghost_cars:
            h.visible = visible and state.replay.ghost is not None
        if self.rays is not None:
            self.rays.visible = visible and self.rays.visible

    def remove(self) -> None:
        for h in (*self.cars, *self.ghost_cars, *self.paths, *self.labels):
            h.remove()
        if self.rays is not None:
            self.rays.remove()


def plot_data(run) -> tuple[np.ndarray, ...]:
    """uPlot series of one run: time [s], speed of both vehicles [km/h], deceleration of both
    [m/s^2] (minus the time derivative of speed within each phase; the collision's jump in speed
    is not a deceleration and is left out)."""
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
    return (t, ms_to_kmh(speed[:, 0]), ms_to_kmh(speed[:, 1]), decel[:, 0], decel[:, 1])


def replay_markdown(state: AppState) -> str:
    r = state.replay_readouts
    if not r:
        return f"_{esc(state.message or 'No replay yet.')}_"
    lines = [
        f"**{r['system']}** - {r['time']}",
        "",
        f"Speeds: {r['speeds']}",
        "",
        r["cms"],
        "",
        f"**{r['outcome']}**",
        "",
        f"Events: {r['events']}",
    ]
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
            self.info = gui.add_markdown("")
            self.plot_holder = gui.add_markdown("")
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

    @property
    def state(self) -> AppState:
        return self.session.state

    # ------------------------------------------------------------------ actions
    def _on_system(self) -> None:
        ghost = None if self.ghost.value == "none" else self._system_of[self.ghost.value]
        self.state.select_replay_system(self._system_of[self.system.value], ghost)
        self._update_plot()

    def _jump_to_impact(self) -> None:
        run = self.state.replay_runs.get(self.state.replay.system)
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
        if s.replay.time >= s.replay_end() - 1e-9:
            s.set_time(s.replay_start())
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
        last = time.perf_counter()
        while not stop.wait(FRAME_INTERVAL):
            now = time.perf_counter()
            dt, last = now - last, now
            done = False

            def step(dt: float = dt) -> None:
                nonlocal done
                done = self.state.advance(dt)

            if stop.is_set():
                return
            self.session._run(step)
            if done or not self.state.replay.playing:
                break
        if stop is self._stop:  # not superseded by a newer playback
            self.state.replay.playing = False
            self.play.label = "Play"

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

    def set_active(self, active: bool) -> None:
        s = self.session
        self.folder.visible = active
        for f in (s.explorer_folder, s.config_folder, s.explain_folder, s.map_folder):
            f.visible = not active
        if active and s.state.loaded and s.state.ensure_replay():
            self.time.min = round(s.state.replay_start(), 2)
            self.time.max = round(s.state.replay_end(), 2)
            if self.scene_handles is None:
                self.scene_handles = ReplayScene.build(s.scene, s.state)
                self._update_plot()
        if self.scene_handles is not None:
            self.scene_handles.set_visible(active, s.state)
        client = s.client
        if client is not None and s.state.loaded:
            # The replay covers tens of metres before the junction: step back; the explorer
            # looks closely at the contact.
            fx, fy = _focus_point(s.state) if active else s.state.poi
            back, up = (28.0, 30.0) if active else (7.0, 15.0)
            client.camera.look_at = (fx, fy, 0.0)
            client.camera.position = (fx - 0.2 * back, fy - back, up)
        if not active and s.state.replay.playing:
            self.toggle_play()

    def refresh(self) -> None:
        """Push the replay state into the widgets and the scene."""
        s = self.state
        self.info.content = replay_markdown(s)
        if s.replay_runs:
            self.time.value = round(s.replay.time, 2)
        if self.scene_handles is not None and self.session.mode == "Replay":
            self.scene_handles.update(s)

    def _update_plot(self) -> None:
        s = self.state
        if not s.replay_runs:
            return
        import viser.uplot as uplot

        assert s.scenario is not None  # replay runs exist only for a loaded case
        data = plot_data(s.replay_runs[s.replay.system])
        names = [v.name for v in s.scenario.vehicles]
        c1 = "#{:02x}{:02x}{:02x}".format(*VEHICLE_COLOURS[0])
        c2 = "#{:02x}{:02x}{:02x}".format(*VEHICLE_COLOURS[1])
        series = (
            uplot.Series(label="t [s]"),
            uplot.Series(label=f"{names[0]} speed [km/h]", stroke=c1, width=2, scale="kmh"),
            uplot.Series(label=f"{names[1]} speed [km/h]", stroke=c2, width=2, scale="kmh"),
            uplot.Series(
                label=f"{names[0]} decel [m/s^2]", stroke=c1, width=1, dash=(4.0, 3.0), scale="ms2"
            ),
            uplot.Series(
                label=f"{names[1]} decel [m/s^2]", stroke=c2, width=1, dash=(4.0, 3.0), scale="ms2"
            ),
        )
        axes = (
            uplot.Axis(),
            uplot.Axis(scale="kmh", label="km/h"),
            uplot.Axis(scale="ms2", label="m/s^2", side=1, grid=uplot.Axis_Grid(show=False)),
        )
        scales = {"x": uplot.Scale(time=False), "kmh": uplot.Scale(), "ms2": uplot.Scale()}
        if self.plot is not None:
            self.plot.data = data
            self.plot.series = series
            return
        with self.folder:
            self.plot = self.session.gui.add_uplot(
                data,
                series,
                axes=axes,
                scales=scales,
                title="Speed and deceleration",
                aspect=1.6,
                order=self.plot_holder.order,
            )

    def stop(self) -> None:
        self._stop.set()
        self.state.replay.playing = False


def _focus_point(state: AppState) -> tuple[float, float]:
    """Where a replay camera looks: the collision point of the case (its POI)."""
    return (float(state.poi[0]), float(state.poi[1]))


def export_html(state: AppState, *, fps: float = 20.0) -> str:
    """The current replay (primary run, ghost if selected) as one self-contained HTML string.

    A private viser server on a free loopback port holds only the replay scene; its scene
    serializer records one pose update per frame with ``insert_sleep`` between frames, and
    ``as_html`` embeds the recording and viser's client into one file that plays offline.
    """
    assert state.replay_runs and state.scenario is not None
    view = state.replay
    server = viser_server()
    try:
        server.scene.set_up_direction("+z")
        run = state.replay_runs[view.system]
        t = run.trajectory.t
        centre = tuple(np.mean(run.trajectory.pose[:, :, :2].reshape(-1, 2), axis=0))
        add_ground(server.scene, (float(centre[0]), float(centre[1])), size=120.0)
        focus = _focus_point(state)
        server.initial_camera.position = (focus[0] - 6.0, focus[1] - 30.0, 35.0)
        server.initial_camera.look_at = (focus[0], focus[1], 0.0)
        # A copy of the state so the export's cursor does not move the user's replay.
        shadow = AppState(
            scenario=state.scenario,
            replay=type(view)(system=view.system, ghost=view.ghost, time=float(t[0])),
            replay_runs=state.replay_runs,
        )
        rs = ReplayScene.build(server.scene, shadow, world=True)
        server.scene.add_label(
            "/replay/title",
            f"{state.scenario.title}: {SYSTEM_LABELS[view.system]}"
            + (f" (ghost: {SYSTEM_LABELS[view.ghost]})" if view.ghost else ""),
            position=(float(centre[0]), float(centre[1]), 6.0),
        )
        serializer = server.get_scene_serializer()
        step = 1.0 / fps
        for tk in np.arange(float(t[0]), float(t[-1]) + 1e-9, step):
            shadow.replay.time = float(tk)
            rs.update(shadow)
            serializer.insert_sleep(step)
        return serializer.as_html()
    finally:
        stop_server(server)
