"""The viser GUI: one :class:`Session` per browser tab, bound to its own :class:`AppState`.

Each tab gets its own state, GUI and scene (viser's client-scoped ``client.gui`` /
``client.scene``), so two tabs explore independently and a slow tab never blocks another.
Widgets only translate user input into :class:`AppState` method calls and redraw from the state;
all numbers come from the state's readouts.

Echo guard: viser calls a widget's ``on_update`` callbacks also when the server assigns
``handle.value``; :attr:`Session._syncing` marks those assignments so the fields, the gizmo and
the state cannot chase each other.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crashviz.app.replay import ReplayPanel
from crashviz.app.scene import ExplorerScene, legend_html, wxyz_yaw
from crashviz.app.state import AppState
from crashviz.case import case_files, library_dir
from crashviz.htmltext import esc
from crashviz.resources import MissingResource
from crashviz.units import deg, ms_to_kmh, wrap_angle

READOUT_ROWS = (
    ("Delta-v", "delta_v"),
    ("vs reconstruction", "deviation"),
    ("Post-crash", "post"),
    ("PDOF", "pdof"),
)


@dataclass
class AppConfig:
    """What every session starts from: the case to open and the cases offered in the dropdown."""

    initial_case: Path | None = None
    library: dict[str, Path] = field(default_factory=dict)
    export_dir: Path = field(default_factory=Path.cwd)


def library_cases() -> dict[str, Path]:
    """Case files of the shipped library keyed by file name (empty if the install lacks it: the
    dropdown is optional, the app is not)."""
    try:
        d = library_dir()
    except MissingResource:
        return {}
    return {p.name: p for p in case_files([d]) if p.is_file()}


def page_title(state: AppState) -> str:
    """The browser tab's title: "crashviz" and the open case's id (just "crashviz" without one)."""
    sc = state.scenario
    return f"crashviz \u2014 {sc.case_id}" if state.loaded and sc is not None else "crashviz"


def show_title(client, title: str) -> None:
    """Put ``title`` in one tab's title bar and panel label.

    viser 1.1.1 has no API for the document title (its page says "Viser"), so the title is set by
    the client-side script message viser itself uses to ship plotly.js; ``json.dumps`` makes the
    title a JavaScript string literal, so a case id cannot inject code.
    """
    from viser._messages import RunJavascriptMessage

    client.gui.set_panel_label(title)
    client.gui._websock_interface.queue_message(
        RunJavascriptMessage(source=f"document.title = {json.dumps(title)};")
    )


def readouts_markdown(state: AppState) -> str:
    """The explorer readouts as one markdown block (what the page shows, word for word).

    viser renders markdown with raw HTML enabled, so text from the case (vehicle names, titles,
    validation messages quoting the file) goes through :func:`crashviz.htmltext.esc`.
    """
    r = state.readouts
    if not state.loaded:
        return f"**Case error**\n\n{esc(r.get('status', state.case_error))}"
    lines = [f"**{esc(r.get('status', ''))}**", ""]
    if r.get("poi_note"):
        lines += [f"_{esc(r['poi_note'])}_", ""]
    assert state.scenario is not None  # loaded
    if "delta_v_1" in r:
        n1, n2 = (esc(v.name) for v in state.scenario.vehicles)
        lines += [
            f"| | 1: {n1} | 2: {n2} |",
            "|---|---|---|",
        ]
        for label, key in READOUT_ROWS:
            lines.append(f"| {label} | {r[key + '_1']} | {r[key + '_2']} |")
        lines += ["", f"Energy lost: {r['energy']}"]
    if state.message:
        lines += ["", f"> {esc(state.message)}"]
    return "\n".join(lines)


CONFIG_FIELDS = (
    # (key, label, step): one number field per vehicle, label "<Label> <1|2> [unit]"
    ("speed", "Speed {k} [km/h]", 0.1),
    ("direction", "Direction {k} [deg]", 0.1),
    ("mass", "Mass {k} [kg]", 1.0),
    ("yaw_inertia", "Yaw inertia {k} [kg m^2]", 1.0),
    ("x", "x {k} [m]", 0.01),
    ("y", "y {k} [m]", 0.01),
    ("heading", "Heading {k} [deg]", 0.1),
)
"""The *Collision configuration* fields of vehicle k (1 or 2)."""


def config_values(state: AppState, i: int) -> dict[str, float]:
    """The values the configuration fields of vehicle ``i`` show (the reconstruction in force)."""
    rec = state.rec
    if rec is None:
        return {}
    st = rec.states[i]
    return {
        "speed": round(float(ms_to_kmh(rec.speed(i))), 3),
        "direction": round(float(deg(rec.direction(i))), 3),
        "mass": round(float(rec.vehicles[i].mass), 3),
        "yaw_inertia": round(float(rec.vehicles[i].yaw_inertia), 3),
        "x": round(float(st.position[0]), 4),
        "y": round(float(st.position[1]), 4),
        "heading": round(float(deg(wrap_angle(st.heading))), 3),
    }


def facts_markdown(state: AppState) -> str:
    """The facts of the case (title, names, masses, pre-impact speeds and directions) as they
    are in force; edited values also show the case's own."""
    if not state.loaded:
        return ""
    r = state.readouts
    lines = [f"**{esc(r.get('title', ''))}**", ""]
    lines += ["| | 1 | 2 |", "|---|---|---|"]
    lines.append(f"| Vehicle | {esc(r.get('name_1', ''))} | {esc(r.get('name_2', ''))} |")
    for label, key in (("Mass", "mass"), ("Speed", "speed"), ("Direction", "direction")):
        lines.append(f"| {label} | {r.get(key + '_1', '-')} | {r.get(key + '_2', '-')} |")
    if r.get("edited"):
        lines += [
            "",
            f"_Edited: {esc(r['edited'])}. Case: 1 {esc(r.get('case_1', ''))}; "
            f"2 {esc(r.get('case_2', ''))}_",
        ]
    return "\n".join(lines)


def postcrash_markdown(state: AppState) -> str:
    """The post-crash phase: rest poses, recorded rest and rest error, secondary impacts, the
    last fit and save, and the message of a refused value."""
    if not state.loaded:
        return ""
    r = state.readouts
    lines = [f"**Post-crash phase** {esc(r.get('postcrash', ''))}", ""]
    if "rest_1" in r:
        lines += ["| | 1 | 2 |", "|---|---|---|"]
        lines.append(f"| Rest | {r['rest_1']} | {r['rest_2']} |")
        if state.recorded is not None:
            lines.append(f"| Recorded rest | {r['recorded_1']} | {r['recorded_2']} |")
            lines.append(f"| Rest error | {r['rest_error_1']} | {r['rest_error_2']} |")
        lines += ["", f"Secondary impacts: {esc(r.get('secondary', 'none'))}"]
        if state.recorded is None:
            lines += ["", "_The case records no rest positions._"]
    if r.get("fit"):
        lines += ["", esc(r["fit"])]
    if r.get("save"):
        lines += ["", esc(r["save"])]
    if state.message:
        lines += ["", f"> {esc(state.message)}"]
    return "\n".join(lines)


def explain_markdown(state: AppState) -> str:
    """The Explain panel: the paper's intermediate quantities with the current numbers."""
    e = state.explain
    if not e:
        return "_No impact computed._"
    keys = (
        "cog_tn",
        "vT",
        "vN",
        "c1",
        "c2",
        "c3",
        "T_C",
        "N_C",
        "sliding_test",
        "compression",
        "T",
        "N",
        "post",
    )
    body = "\n".join(f"- {e[k]}" for k in keys if k in e)
    return (
        "Eqs 15-16: v'T = vT + c1 T - c3 N, v'N = vN - c3 T + c2 N. Full impact: v'T = v'N = 0 at "
        "the end of compression (eqs 20-21). Sliding if |T_C| > mu |N_C|: then T_C = +-mu N_C "
        "(eq 24, sign opposing the slip) and N_C from v'N = 0 (eq 25).\n\n" + body
    )


def camera_frame(state: AppState) -> tuple[tuple[float, float], float]:
    """Where a tab's camera looks when a case opens and from how high [m]: the POI from 15 m;
    for a case that records rest poses, the centre of the POI, the configuration, the simulated
    and the recorded rest poses, high enough to see them all (at most 80 m), so the rest error
    is in view."""
    poi = (float(state.poi[0]), float(state.poi[1]))
    if state.recorded is None:
        return poi, 15.0
    pts = [np.asarray(poi, dtype=float)]
    sc = state.scenario
    if sc is not None:
        pts += [np.asarray(v.position, dtype=float) for v in sc.vehicles]
    if state.post is not None:
        pts += list(np.asarray(state.post.rest, dtype=float)[:, :2])
    pts += [r[:2] for r in np.asarray(state.recorded, dtype=float) if np.isfinite(r[:2]).all()]
    xy = np.array(pts)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    height = float(np.clip(0.75 * float(np.max(hi - lo)) + 8.0, 15.0, 80.0))
    centre = 0.5 * (lo + hi)
    return (float(centre[0]), float(centre[1])), height


class Session:
    """One tab's GUI and scene bound to one :class:`AppState`.

    ``gui`` and ``scene`` are viser ``GuiApi`` / ``SceneApi`` objects (``client.gui`` /
    ``client.scene`` in the app, ``server.gui`` / ``server.scene`` in the benchmark).
    """

    def __init__(self, gui, scene, config: AppConfig, *, client=None) -> None:
        self.gui = gui
        self.scene = scene
        self.client = client
        self.config = config
        self.lock = threading.RLock()
        self._syncing = False
        self.mode = "Explorer"
        self.explorer: ExplorerScene | None = None
        self.state = AppState.from_path(config.initial_case)
        self.last_update_ms = 0.0
        self.last_map_ms = 0.0
        self._build_gui()
        self.replay = ReplayPanel(self)
        self._rebuild_scene()
        self.refresh()

    # ------------------------------------------------------------------ layout
    def _build_gui(self) -> None:
        gui = self.gui
        options = list(self.config.library) or ["(no cases found)"]
        initial = self._initial_option(options)
        self.case_dropdown = gui.add_dropdown("Case", options, initial_value=initial)
        self.case_path_text = gui.add_text(
            "Case file", initial_value=str(self.state.case_path or "")
        )
        self.open_button = gui.add_button("Open case file")
        self.case_error_md = gui.add_markdown("", visible=False)
        self.mode_buttons = gui.add_button_group("View", ("Explorer", "Replay"))

        self.explorer_folder = gui.add_folder("Explorer")
        with self.explorer_folder:
            self.poi_x = gui.add_number("POI x [m]", initial_value=0.0, step=0.01)
            self.poi_y = gui.add_number("POI y [m]", initial_value=0.0, step=0.01)
            self.cp_deg = gui.add_number("Contact plane [deg]", initial_value=0.0, step=0.1)
            self.restitution = gui.add_slider(
                "Restitution", min=0.0, max=1.0, step=0.01, initial_value=0.0
            )
            self.friction = gui.add_slider(
                "Friction", min=0.0, max=1.5, step=0.01, initial_value=0.0
            )
            self.geo_button = gui.add_button(
                "Geometric rule",
                hint="POI = centroid of the overlap, plane through the edge crossings",
            )
            self.rec_button = gui.add_button(
                "Reconstruction",
                hint="Back to the case as loaded: its configuration, POI, plane, e and mu",
            )
            self.readouts_md = gui.add_markdown("")
        self.config_folder = gui.add_folder("Collision configuration")
        with self.config_folder:
            self.facts_md = gui.add_markdown("")
            self.config_fields: list[dict] = []
            for i in range(2):
                with gui.add_folder(f"Vehicle {i + 1}"):
                    self.config_fields.append(
                        {
                            key: gui.add_number(label.format(k=i + 1), initial_value=0.0, step=step)
                            for key, label, step in CONFIG_FIELDS
                        }
                    )
            self.fit_button = gui.add_button(
                "Fit to rest positions",
                hint="Vary both pre-impact speeds so the run-out ends at the recorded rest poses",
            )
            self.undo_fit_button = gui.add_button("Undo fit")
            self.save_path_text = gui.add_text("Save to", initial_value="")
            self.save_button = gui.add_button(
                "Save as case", hint="Empty path: a new file next to the opened case"
            )
            self.postcrash_md = gui.add_markdown("")
        self.explain_folder = gui.add_folder("Explain (eqs 15-25)")
        with self.explain_folder:
            self.explain_md = gui.add_markdown("")
        self.map_folder = gui.add_folder("POI sensitivity map")
        with self.map_folder:
            self.map_show = gui.add_checkbox("Show map", initial_value=True)
            self.map_vehicle = gui.add_dropdown(
                "Map vehicle", ("vehicle 1", "vehicle 2"), initial_value="vehicle 1"
            )
            self.map_reference = gui.add_dropdown(
                "Map reference", ("current", "reconstruction"), initial_value="current"
            )
            self.map_legend = gui.add_html("")

        self.case_dropdown.on_update(self._guarded(self._on_case_dropdown))
        self.open_button.on_click(
            lambda _e: self._run(lambda: self._open(self.case_path_text.value))
        )
        self.mode_buttons.on_click(lambda e: self._run(lambda: self.set_mode(e.target.value)))
        self.poi_x.on_update(
            self._guarded(lambda: self.state.set_poi(self.poi_x.value, self.state.poi[1]))
        )
        self.poi_y.on_update(
            self._guarded(lambda: self.state.set_poi(self.state.poi[0], self.poi_y.value))
        )
        self.cp_deg.on_update(
            self._guarded(lambda: self.state.set_contact_plane_deg(self.cp_deg.value))
        )
        self.restitution.on_update(
            self._guarded(lambda: self.state.set_restitution(self.restitution.value))
        )
        self.friction.on_update(self._guarded(lambda: self.state.set_friction(self.friction.value)))
        self.geo_button.on_click(lambda _e: self._run(self.state.snap_geometric))
        self.rec_button.on_click(lambda _e: self._run(self.state.snap_reconstruction))
        for i, fields in enumerate(self.config_fields):
            self._bind_config(i, fields)
        self.fit_button.on_click(lambda _e: self._run(self.state.fit_rest))
        self.undo_fit_button.on_click(lambda _e: self._run(self.state.undo_fit))
        self.save_button.on_click(lambda _e: self._run(self._save))
        self.map_show.on_update(self._guarded(lambda: None))
        self.map_vehicle.on_update(
            self._guarded(
                lambda: self.state.set_map_vehicle(
                    0 if self.map_vehicle.value == "vehicle 1" else 1
                )
            )
        )
        self.map_reference.on_update(
            self._guarded(lambda: self.state.set_map_reference(self.map_reference.value))
        )

    def _bind_config(self, i: int, f: dict) -> None:
        st = self.state

        def pose() -> None:
            st.set_vehicle_pose(i, f["x"].value, f["y"].value, f["heading"].value)

        actions = {
            "speed": lambda: st.set_speed_kmh(i, f["speed"].value),
            "direction": lambda: st.set_direction_deg(i, f["direction"].value),
            "mass": lambda: st.set_mass(i, f["mass"].value),
            "yaw_inertia": lambda: st.set_yaw_inertia(i, f["yaw_inertia"].value),
            "x": pose,
            "y": pose,
            "heading": pose,
        }
        for key, action in actions.items():
            f[key].on_update(self._guarded(action))

    def _save(self) -> None:
        self.state.save_case(self.save_path_text.value)

    def _initial_option(self, options: list[str]) -> str:
        p = self.state.case_path
        if p is not None:
            for name, path in self.config.library.items():
                if Path(path).resolve() == p.resolve():
                    return name
            if p.name not in options:
                # An explicit path outside the library: offer it in the dropdown too.
                self.config.library[p.name] = p
                options.append(p.name)
            return p.name
        return options[0]

    # ------------------------------------------------------------------ event plumbing
    def _guarded(self, action: Callable[[], None]):
        """An ``on_update`` callback that ignores the server's own assignments."""

        def cb(_event) -> None:
            if self._syncing:
                return
            self._run(action)

        return cb

    def _run(self, action: Callable[[], None], *, move_gizmo: bool = True) -> None:
        """Apply one user action and redraw; nothing a user does may escape as an exception."""
        with self.lock:
            try:
                action()
            except Exception as exc:  # noqa: BLE001 - keep the server alive, show the error
                self.state.message = f"Internal error: {exc}"
            self.refresh(move_gizmo=move_gizmo)

    def _on_gizmo(self, handle) -> None:
        if self._syncing:
            return
        x, y = float(handle.position[0]), float(handle.position[1])
        angle = wxyz_yaw(handle.wxyz)
        self._run(lambda: self.state.set_pose(x, y, angle), move_gizmo=False)

    def _on_case_dropdown(self) -> None:
        path = self.config.library.get(self.case_dropdown.value)
        if path is not None:
            self._open(path)

    def _open(self, path) -> None:
        text = str(path).strip()
        self.state.open_case(Path(text) if text else None)
        self._rebuild_scene()

    def set_mode(self, mode: str) -> None:
        """Switch the scene and panels between the explorer and the replay."""
        self.mode = "Replay" if mode == "Replay" else "Explorer"
        self.replay.set_active(self.mode == "Replay")

    # ------------------------------------------------------------------ drawing
    def _rebuild_scene(self) -> None:
        # every case change comes through here, so the tab title follows the open case
        if self.client is not None:
            show_title(self.client, page_title(self.state))
        if self.explorer is not None:
            self.explorer.remove()
            self.explorer = None
        self.replay.clear()
        if not self.state.loaded:
            return
        self.explorer = ExplorerScene.build(self.scene, self.state)
        self.explorer.gizmo.on_update(lambda event: self._on_gizmo(event.target))
        self.replay.load_case()
        if self.client is not None:
            (cx, cy), d = camera_frame(self.state)
            self.client.camera.position = (cx - 1.0, cy - 7.0 * d / 15.0, d)
            self.client.camera.look_at = (cx, cy, 0.0)

    def refresh(self, *, move_gizmo: bool = True, with_map: bool = True) -> None:
        """Push the state into every widget and the scene (server side, timed)."""
        t0 = time.perf_counter()
        s = self.state
        self._syncing = True
        try:
            self.case_error_md.visible = bool(s.case_error)
            self.case_error_md.content = (
                f"**Case error:** {esc(s.case_error)}" if s.case_error else ""
            )
            if s.loaded:
                self.poi_x.value = round(s.poi[0], 4)
                self.poi_y.value = round(s.poi[1], 4)
                self.cp_deg.value = round(float(deg(s.contact_plane_angle)), 3)
                self.restitution.value = s.restitution
                self.friction.value = s.friction
                for i, fields in enumerate(self.config_fields):
                    for key, value in config_values(s, i).items():
                        if fields[key].value != value:
                            fields[key].value = value
            self.readouts_md.content = readouts_markdown(s)
            self.facts_md.content = facts_markdown(s)
            self.postcrash_md.content = postcrash_markdown(s)
            self.explain_md.content = explain_markdown(s)
            if self.explorer is not None:
                self.explorer.update(s, move_gizmo=move_gizmo)
                self.explorer.set_visible(self.mode == "Explorer")
            self.replay.refresh()
        finally:
            self._syncing = False
        t1 = time.perf_counter()
        self.last_update_ms = 1000.0 * (t1 - t0)
        if with_map:
            self.refresh_map()
        self.last_map_ms = 1000.0 * (time.perf_counter() - t1)

    def refresh_map(self) -> None:
        if self.mode != "Explorer":
            return
        if self.explorer is None or not self.state.loaded:
            self.map_legend.content = legend_html(None, "")
            return
        show = bool(self.map_show.value) and self.mode == "Explorer"
        m = self.state.sensitivity_map() if show else None
        self.explorer.show_map(m, show)
        sc = self.state.scenario
        assert sc is not None  # loaded, checked above
        name = sc.vehicles[self.state.map_vehicle].name
        self.map_legend.content = legend_html(m, name) if show else ""

    def close(self) -> None:
        self.replay.stop()
