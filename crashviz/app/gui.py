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
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crashviz.analysis import kernels
from crashviz.app.casedata import shown_path
from crashviz.app.checks import LIMITS
from crashviz.app.editor import FIT_NAMES, recorded_outline, rest_outline
from crashviz.app.replay import ReplayPanel
from crashviz.app.scene import (
    IMPULSE_COLOUR,
    POST_COLOURS,
    PRE_COLOURS,
    ExplorerScene,
    TopDownFrame,
    apply_oblique,
    apply_topdown,
    explorer_legend_html,
    legend_html,
    topdown_frame,
    wxyz_yaw,
)
from crashviz.app.settle import MAP_SETTLE_S, Settle
from crashviz.app.speedunit import SPEED_UNITS, speed_value
from crashviz.app.state import AppState, edits, explain, readouts, reconstruction
from crashviz.case.schema import case_files, library_dir
from crashviz.core.htmltext import esc
from crashviz.core.resources import MissingResource
from crashviz.core.units import deg, wrap_angle

READOUT_ROWS = (
    ("Delta-v", "delta_v"),
    ("Post-crash", "post"),
    ("Delta-v long / lat", "delta_v_axes"),
    ("vs reconstruction", "deviation"),
    ("PDOF", "pdof"),
)
"""Rows of the explorer's readout table, the key ones (delta-v, post-crash speed) first: the
table opens the panel. *Delta-v long / lat* is the delta-v in the vehicle's own axes (ISO 8855:
+ forward / + to the left; a frontal hit gives a negative longitudinal value), see
:func:`crashviz.app.explorer.delta_v_vehicle_axes`."""

PANEL_FONT_PX = 16
"""Smallest font size [CSS px] of the panel's text, readouts and fields: readable from the back
of a room on a projected 1920 x 1080 page (viser's own is 11-13 px)."""

PANEL_CSS = f"""
:root {{
  --mantine-font-size-xs: {PANEL_FONT_PX}px;
  --mantine-font-size-sm: {PANEL_FONT_PX}px;
  --mantine-font-size-md: calc({PANEL_FONT_PX}px / 0.875);
}}
.crashviz-html, .crashviz-html * {{ font-size: {PANEL_FONT_PX}px !important; }}
.mantine-Slider-markLabel {{ font-size: {PANEL_FONT_PX}px !important; }}
"""
"""The panel's style sheet (viser 1.1.1 has no font-size setting: ``configure_theme`` sets
colours, width and layout only). Fields and buttons use Mantine's ``xs`` size, markdown ``sm``;
labels and folder titles are 0.875 em of the body's ``md``, hence ``md`` = 16 px / 0.875. The
HTML blocks (momentum diagram, legends) are wrapped in ``crashviz-html``
(:func:`html_block`), whose inline sizes (0.8 em, SVG labels) it overrides; the slider's end
marks are 0.6 rem inline. Shipped as a ``<style>`` element in an HTML element of the panel
(:meth:`Session._build_gui`), so it lives and goes with the tab's GUI."""

VIEWS = ("Top-down", "3D")
"""The explorer's camera views; the first is the default."""

REVERT_S = 1.5
"""Seconds a refused entry stays in its field before the field shows the value in force again:
viser's text field reports every keystroke, so "-" or "1e" on the way to "-2" or "1e-3" must not
be wiped out under the user's fingers; the message next to the field appears at once."""

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def parse_number(text: str) -> tuple[float | None, str]:
    """``(value, "")`` for a plain decimal number (``1.5``, ``-2``, ``1e-3``), else
    ``(None, why)``: text, ``1.2.3``, an empty box, NaN, inf and anything that overflows are
    refused (no silent rewriting; range checks are the state's)."""
    t = str(text).strip()
    if not t:
        return None, "empty: type a number"
    if not _NUMBER.fullmatch(t):
        return None, f"{t!r} is not a number"
    v = float(t)
    if not math.isfinite(v):
        return None, f"{t!r} is not a finite number"
    return v, ""


def html_block(html: str) -> str:
    """An HTML element's content in the panel's text size (:data:`PANEL_CSS`)."""
    return f"<div class='crashviz-html'>{html}</div>"


def number_text(v: float, digits: int) -> str:
    """A value as the field shows it: rounded to ``digits`` decimals for display, no trailing
    zeros, no "-0"."""
    t = f"{round(float(v), digits) + 0.0:.{digits}f}"
    if "." in t:
        t = t.rstrip("0").rstrip(".")
    return "0" if t in ("-0", "") else t


class _NotedField:
    """A field with a note right under it: the value in force, the refused entry and the timer
    that shows the value in force again (:data:`REVERT_S`). Subclasses say how the field shows
    a value (:meth:`put`) and what it holds now (:meth:`typed`)."""

    label: str
    handle: Any

    def __init__(self, gui) -> None:
        self.note = gui.add_markdown("", visible=False)
        self.in_force: float | None = None
        self.rejected: str | None = None
        self.timer: threading.Timer | None = None

    def put(self, v: float) -> None:
        raise NotImplementedError

    def blank(self) -> None:
        """Show that no value is in force (a text field empties; a slider keeps its place)."""

    def restore(self) -> None:
        """Show the value in force again (or that there is none)."""
        if self.in_force is None:
            self.blank()
        else:
            self.put(self.in_force)

    def typed(self) -> str:
        return str(self.handle.value)

    def shown(self, v: float) -> str:
        return f"{v:g}"

    @property
    def value(self) -> float | None:
        return self.in_force

    def on_update(self, cb) -> None:
        self.handle.on_update(cb)

    def show(self, v: float) -> None:
        """Server side: show the value in force (only when it changed, so an entry being typed
        that already gives that value is left alone; a new value in force ends a refusal)."""
        v = float(v)
        if self.in_force is not None and v == self.in_force:
            return
        self.in_force = v
        self.rejected = None
        self.put(v)
        if self.note.visible:
            self.note.visible = False

    def refuse(self, text: str, why: str) -> None:
        shown = "-" if self.in_force is None else self.shown(self.in_force)
        self.rejected = text
        self.note.content = (
            f"<span style='color:#b00020'>Not taken: {esc(why)}. In force: {shown}</span>"
        )
        self.note.visible = True

    def accept(self, v: float) -> None:
        self.in_force = float(v)
        self.rejected = None
        if self.note.visible:
            self.note.visible = False

    def cancel(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def settle(self) -> None:
        """The note's cause is gone (the user did something else): hide the note and, where the
        field still holds the refused entry, show the value in force (server side)."""
        self.cancel()
        if self.rejected is not None and self.typed() == self.rejected:
            self.restore()
        self.rejected = None
        if self.note.visible:
            self.note.visible = False


class NumberField(_NotedField):
    """A number typed into a viser text field and parsed on the server.

    viser's number field (Mantine's NumberInput) rewrites keystrokes in the browser before the
    server sees them (``1e9`` arrives as 19, ``1.2.3`` as 1.23, decimals beyond its precision are
    cut), so the server could not refuse what the user meant. This field sends the text as typed;
    :class:`Session` parses it (:func:`parse_number`), hands the number unchanged to the state,
    and shows a refusal in the note right under the field. :attr:`value` is the value in force;
    assigning it types a value as a user would (the tests and the benchmark do that).
    """

    def __init__(self, gui, label: str, digits: int, hint: str | None = None) -> None:
        self.label = label
        self.digits = digits
        self.handle = gui.add_text(label, initial_value="", hint=hint)
        super().__init__(gui)

    @property
    def value(self) -> float | None:
        return self.in_force

    @value.setter
    def value(self, typed) -> None:
        self.handle.value = str(typed)

    def put(self, v: float) -> None:
        self.handle.value = number_text(v, self.digits)

    def shown(self, v: float) -> str:
        return number_text(v, self.digits)

    def blank(self) -> None:
        if self.handle.value != "":
            self.handle.value = ""

    def clear(self) -> None:
        """Server side: no value in force (an empty field, e.g. no recorded rest pose); a
        refused entry and its note stay until they are settled."""
        self.in_force = None
        if self.rejected is None:
            self.blank()


class SliderField(_NotedField):
    """A viser slider whose number box is checked on the server like a :class:`NumberField`.

    viser's slider has a number box next to it that takes any number typed (Mantine rewrites
    the keystrokes there too: ``1e9`` arrives as 19) and sends it although it lies outside the
    slider's range. The value arrives as a number, never as text, so the server refuses it when
    it is not a finite number or the state refuses it (out of :data:`crashviz.app.state.LIMITS`,
    which the slider spans), with the same note under the slider, and shows the value in force
    again after :data:`REVERT_S`.
    """

    def __init__(self, gui, label: str, limits: tuple[float, float], step: float) -> None:
        self.label = label
        lo, hi = limits
        self.handle = gui.add_slider(label, min=lo, max=hi, step=step, initial_value=lo)
        super().__init__(gui)

    def put(self, v: float) -> None:
        self.handle.value = float(v)

    def typed(self) -> str:
        return self.shown(self.handle.value)

    def shown(self, v) -> str:
        try:
            return f"{float(v):g}"
        except (TypeError, ValueError):
            return str(v)


def slider_number(value) -> tuple[float | None, str]:
    """``(value, "")`` for a finite number from a slider, else ``(None, why)``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None, f"{value!r} is not a number"
    if not math.isfinite(v):
        return None, f"{value!r} is not a finite number"
    return v, ""


@dataclass
class AppConfig:
    """What every session starts from: the case to open and the cases offered in the dropdown."""

    initial_case: Path | None = None
    library: dict[str, Path] = field(default_factory=dict)
    export_dir: Path = field(default_factory=Path.cwd)


def _same_file(a: str | Path, b: str | Path) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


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


def kernel_note(interpreted: bool) -> str:
    """What the readouts add while the kernels run interpreted (a cold numba cache on the first
    start, :mod:`crashviz.analysis.kernels`): the numbers are the same, each update takes longer."""
    if not interpreted:
        return ""
    return (
        "\n\n_First start: the simulation kernels are compiling in the background (about a "
        "minute, once). Until then each update runs them interpreted: the same numbers, "
        "slower._"
    )


def readouts_markdown(state: AppState) -> str:
    """The explorer readouts as one markdown block (what the page shows, word for word).

    viser renders markdown with raw HTML enabled, so text from the case (vehicle names, titles,
    validation messages quoting the file) goes through :func:`crashviz.core.htmltext.esc`.
    """
    if not state.loaded:
        # the error itself is shown once, next to the case controls
        return "_No case loaded: open a case file (the error is shown under the case controls)._"
    r = readouts(state)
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
        lines += ["", f"Energy lost: {r['energy']}", "", f"Impulse P: {r['impulse']}"]
    if state.message:
        lines += ["", f"> {esc(state.message)}"]
    return "\n".join(lines)


CONFIG_FIELDS = (
    # (key, label, display decimals): one field per vehicle, label "<Label> <1|2> [unit]"
    ("speed", "Speed {k} [{unit}]", 3),
    ("direction", "Direction {k} [deg]", 3),
    ("mass", "Mass {k} [kg]", 3),
    ("yaw_inertia", "Yaw inertia {k} [kg m^2]", 3),
    ("x", "x {k} [m]", 4),
    ("y", "y {k} [m]", 4),
    ("heading", "Heading {k} [deg]", 3),
)
"""The *Collision configuration* fields of vehicle k (1 or 2); the speed's unit follows
*Speed unit*."""


def config_values(state: AppState, i: int) -> dict[str, float]:
    """The values in force the configuration fields of vehicle ``i`` show (the reconstruction;
    the speed in :attr:`AppState.speed_unit`); the fields round them for display only."""
    rec = reconstruction(state)
    if rec is None:
        return {}
    st = rec.states[i]
    return {
        "speed": speed_value(rec.speed(i), state.speed_unit),
        "direction": float(deg(rec.direction(i))),
        "mass": float(rec.vehicles[i].mass),
        "yaw_inertia": float(rec.vehicles[i].yaw_inertia),
        "x": float(st.position[0]),
        "y": float(st.position[1]),
        "heading": float(deg(wrap_angle(st.heading))),
    }


REST_FIELDS = (
    ("rest_x", "Rest x {k} [m]", 4),
    ("rest_y", "Rest y {k} [m]", 4),
    ("rest_heading", "Rest heading {k} [deg]", 3),
)
"""The *Recorded rest* fields of vehicle k: the rest pose recorded at the scene (CoG and
heading), empty when none is recorded."""


def rest_values(state: AppState, i: int) -> dict[str, float]:
    """The recorded rest pose of vehicle ``i`` as its fields show it (heading in degrees,
    wrapped); empty when the vehicle has none."""
    r = None if state.editor is None else state.editor.recorded
    if r is None or not np.all(np.isfinite(r[i])):
        return {}
    return {
        "rest_x": float(r[i, 0]),
        "rest_y": float(r[i, 1]),
        "rest_heading": float(deg(wrap_angle(float(r[i, 2])))),
    }


def case_field_text(path: str | Path, library: dict[str, Path]) -> str:
    """What *Case file* shows for a case the user did not type: the path relative to the
    working folder when it lies in it (:func:`crashviz.app.state.shown_path`), else the file
    name of a library case (what the *Case* dropdown shows; *Open* finds it by that name), else
    the path."""
    shown = shown_path(path)
    if not Path(shown).is_absolute():
        return shown
    p = Path(path)
    q = library.get(p.name)
    if q is not None and Path(q).resolve() == p.resolve():
        return p.name
    return shown


def facts_markdown(state: AppState) -> str:
    """The facts of the case (title, names, masses, pre-impact speeds and directions) as they
    are in force; edited values also show the case's own."""
    if not state.loaded:
        return ""
    r = readouts(state)
    sc = state.scenario
    case_id = f" ({esc(sc.case_id)})" if sc is not None else ""
    lines = [f"**{esc(r.get('title', ''))}**{case_id}", ""]
    lines += ["| | 1 | 2 |", "|---|---|---|"]
    lines.append(f"| Vehicle | {esc(r.get('name_1', ''))} | {esc(r.get('name_2', ''))} |")
    for label, key in (("Mass", "mass"), ("Speed", "speed"), ("Direction", "direction")):
        lines.append(f"| {label} | {r.get(key + '_1', '-')} | {r.get(key + '_2', '-')} |")
    if r.get("contact_note"):
        lines += ["", f"_{esc(r['contact_note'])}_"]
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
    if state.editor is None:
        return ""
    r = readouts(state)
    recorded = state.editor.recorded
    lines = [f"**Post-crash phase** {esc(r.get('postcrash', ''))}", ""]
    if "rest_1" in r:
        lines += ["| | 1 | 2 |", "|---|---|---|"]
        lines.append(f"| Rest | {r['rest_1']} | {r['rest_2']} |")
        if recorded is not None:
            lines.append(f"| Recorded rest | {r['recorded_1']} | {r['recorded_2']} |")
            lines.append(f"| Rest error | {r['rest_error_1']} | {r['rest_error_2']} |")
        lines += ["", f"Secondary impacts: {esc(r.get('secondary', 'none'))}"]
        if recorded is None:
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
    e = explain(state)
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


def frame_points(state: AppState) -> np.ndarray:
    """The ground points [m] (N, 2) the explorer's default camera frames: both outlines at the
    configuration and the POI; for a case that records rest poses also the simulated and
    recorded rest outlines, so the rest error is in view."""
    ex, ed = state.explorer, state.editor
    if ex is None or ed is None:
        return np.zeros((1, 2))
    pts = [np.asarray(ex.poi, dtype=float)[None]]
    pts += [v.outline() for v in ed.vehicles]
    if ed.recorded is not None:
        for i in range(2):
            for ring in (rest_outline(ed, i), recorded_outline(ed, i)):
                if ring is not None:
                    pts.append(np.asarray(ring, dtype=float))
    return np.concatenate(pts, axis=0)


MIN_CAR_PX = 150.0
"""The shortest a car may be drawn [px per 1920 px of canvas width] when the top-down view also
frames the simulated rest poses (issue 13: cars at least about 150 px long at 1920 px)."""


def explorer_frame(state: AppState, image_size: tuple[int, int], fov: float) -> TopDownFrame:
    """The explorer's top-down framing: :func:`frame_points`, and the simulated rest outlines
    too (the run-out in view) unless that would draw a car shorter than :data:`MIN_CAR_PX`."""
    core = frame_points(state)
    frame = topdown_frame(core, image_size=image_size, fov=fov)
    ed = state.editor
    rests = [rest_outline(ed, i) for i in range(2)] if ed is not None else []
    rests = [np.asarray(r, dtype=float) for r in rests if r is not None]
    if ed is None or not rests:
        return frame
    wide = topdown_frame(np.concatenate([core, *rests]), image_size=image_size, fov=fov)
    shortest = min(v.length for v in ed.vehicles) * wide.px_per_m
    return wide if shortest >= MIN_CAR_PX * image_size[0] / 1920.0 else frame


@dataclass(frozen=True)
class MomentumDiagram:
    """The momentum balance of the impact [N s], as the diagram draws it.

    ``p_pre[i]`` = m_i v_i, ``p_post[i]`` = m_i v_i' (ground frame), ``impulse`` = P on vehicle 1.
    The pre chain is O -> p1 -> p1 + p2, the post chain O -> p1' -> p1' + p2', the impulse goes
    from the tip of p1 to the tip of p1' (p1 + P = p1'). Momentum is conserved when both chains
    end at the same point (:meth:`closure`).
    """

    p_pre: np.ndarray
    p_post: np.ndarray
    impulse: np.ndarray

    def segments(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every arrow of the diagram as (tail, tip) [N s], tip to tail as drawn."""
        o = np.zeros(2)
        p1, p2 = self.p_pre
        q1, q2 = self.p_post
        return {
            "p1": (o, p1),
            "p2": (p1, p1 + p2),
            "p1'": (o, q1),
            "p2'": (q1, q1 + q2),
            "P": (p1, p1 + self.impulse),
        }

    def closure(self) -> float:
        """|(p1 + p2) - (p1' + p2')| [N s] between the two chains' ends as drawn."""
        seg = self.segments()
        return float(np.hypot(*(seg["p2"][1] - seg["p2'"][1])))


def momentum_diagram(state: AppState) -> MomentumDiagram | None:
    """The momentum vectors of the current result (None without one)."""
    ex, ed = state.explorer, state.editor
    r = None if ex is None else ex.result
    if r is None or ed is None:
        return None
    m = np.array([v.mass for v in ed.vehicles], dtype=float)[:, None]
    v_pre = np.array([v.velocity for v in ed.vehicles], dtype=float)
    v_post = np.asarray(r.velocity_post, dtype=float)
    return MomentumDiagram(m * v_pre, m * v_post, np.asarray(r.impulse, dtype=float))


def _nice_step(x: float) -> float:
    p = 10.0 ** math.floor(math.log10(max(x, 1e-9)))
    return max(k * p for k in (1.0, 2.0, 5.0) if k * p <= x + 1e-12)


DIAGRAM_FONT_PX = 14
"""Font size [px] of the momentum diagram's labels and scale (legible across a room)."""


def momentum_svg(d: MomentumDiagram | None, width: int = 330, height: int = 250) -> str:
    """The diagram as inline SVG: x right, y up as in the top-down view, one scale for every
    arrow (a scale bar in N s), pre-crash momenta in the dark vehicle colours, post-crash ones in
    the light colours, the impulse in the scene's impulse colour."""
    if d is None:
        return "<div style='font-size:0.8em'>No impact computed.</div>"
    seg = d.segments()
    pts = np.array([p for ab in seg.values() for p in ab])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 24.0
    span = np.maximum(hi - lo, 1e-9)
    k = min((width - 2 * pad) / span[0], (height - 2 * pad - 18) / span[1])

    def xy(p) -> tuple[float, float]:
        x = pad + (p[0] - lo[0]) * k + 0.5 * ((width - 2 * pad) - span[0] * k)
        y = height - pad - 18 - (p[1] - lo[1]) * k
        return round(float(x), 2), round(float(y), 2)

    def hexc(c) -> str:
        return "#{:02x}{:02x}{:02x}".format(*c)

    style = {
        "p1": (hexc(PRE_COLOURS[0]), 3.0, ""),
        "p2": (hexc(PRE_COLOURS[1]), 3.0, ""),
        "p1'": (hexc(POST_COLOURS[0]), 2.5, "6 3"),
        "p2'": (hexc(POST_COLOURS[1]), 2.5, "6 3"),
        "P": (hexc(IMPULSE_COLOUR), 3.0, ""),
    }
    parts = [
        f"<svg width='{width}' height='{height}' viewBox='0 0 {width} {height}' "
        "style='background:#fafafa;border:1px solid #ddd' data-diagram='momentum'>",
        "<defs>",
    ]
    markers = {}
    for n, (name, (c, _, _)) in enumerate(style.items()):
        mid = markers[name] = f"momentum-head-{n}"
        parts.append(
            f"<marker id='{mid}' viewBox='0 0 10 10' refX='9' refY='5' markerWidth='6' "
            f"markerHeight='6' orient='auto'><path d='M0 0 L10 5 L0 10 z' fill='{c}'/></marker>"
        )
    parts.append("</defs>")
    for name, (a, b) in seg.items():
        c, w, dash = style[name]
        mid = markers[name]
        (x1, y1), (x2, y2) = xy(a), xy(b)
        dash_attr = f" stroke-dasharray='{dash}'" if dash else ""
        parts.append(
            f"<line data-name=\"{name}\" x1='{x1}' y1='{y1}' x2='{x2}' y2='{y2}' stroke='{c}' "
            f"stroke-width='{w}'{dash_attr} marker-end='url(#{mid})'/>"
        )
        lx, ly = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
        parts.append(
            f"<text x='{lx + 4:.1f}' y='{ly - 4:.1f}' font-size='{DIAGRAM_FONT_PX}' fill='{c}' "
            f"stroke='#fafafa' stroke-width='3' paint-order='stroke'>{name}</text>"
        )
    ox, oy = xy(np.zeros(2))
    parts.append(f"<circle cx='{ox}' cy='{oy}' r='3' fill='#000'/>")
    step = _nice_step(0.3 * max(span))
    bar = step * k
    parts.append(
        f"<line x1='{pad}' y1='{height - 10}' x2='{pad + bar:.1f}' y2='{height - 10}' "
        "stroke='#000' stroke-width='2'/>"
        f"<text x='{pad + bar + 6:.1f}' y='{height - 6}' font-size='{DIAGRAM_FONT_PX}'>{step:g} N s</text>"
    )
    parts.append("</svg>")
    return "".join(parts)


def momentum_html(state: AppState) -> str:
    """The momentum panel: the diagram and the numbers it is drawn from."""
    d = momentum_diagram(state)
    if d is None:
        return momentum_svg(None)
    seg = d.segments()
    total_pre = seg["p2"][1]
    gap = d.closure()
    rows = "".join(
        f"<tr><td>{name}</td><td>{float(np.hypot(*(b - a))):.0f} N s</td></tr>"
        for name, (a, b) in seg.items()
    )
    return (
        "<div style='font-size:0.8em;line-height:1.3'>"
        f"{momentum_svg(d)}"
        "<div>p1 + p2 (solid) and p1' + p2' (dashed) end at the same point: "
        f"|p1 + p2| = {float(np.hypot(*total_pre)):.0f} N s, gap {gap:.2g} N s. "
        "The impulse P on vehicle 1 joins the tips of p1 and p1' (p1 + P = p1'); vehicle 2 "
        "receives -P.</div>"
        f"<table>{rows}</table></div>"
    )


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
        self.view = VIEWS[0]
        self.frame: TopDownFrame | None = None
        self._camera_known = False
        self.explorer: ExplorerScene | None = None
        self.state = AppState.from_path(config.initial_case)
        self._case_given: tuple[Path, str] | None = (
            None
            if config.initial_case is None
            else (Path(config.initial_case), str(config.initial_case))
        )
        """The case file as the user gave it (on the command line or typed into *Case file*)
        and the text given, shown as long as that case is open."""
        self.open_note = ""
        """What *Open case file* says when it opened nothing (cleared by the next action)."""
        self.last_update_ms = 0.0
        self.last_map_ms = 0.0
        self.map_settle = Settle(MAP_SETTLE_S, lambda: self._run(lambda: None))
        self._build_gui()
        self.replay = ReplayPanel(self)
        self._rebuild_scene()
        self.refresh()
        if client is not None:
            client.camera.on_update(self._on_camera)

    # ------------------------------------------------------------------ layout
    def _build_gui(self) -> None:
        gui = self.gui
        # the key readouts open the panel: on screen without scrolling, also at 150 % zoom
        self.readouts_md = gui.add_markdown("")
        options = list(self.config.library) or ["(no cases found)"]
        initial = self._initial_option(options)
        self.case_dropdown = gui.add_dropdown("Case", options, initial_value=initial)
        self.case_path_text = gui.add_text("Case file", initial_value=self._case_text())
        self.open_button = gui.add_button("Open case file")
        self.case_error_md = gui.add_markdown("", visible=False)
        self.mode_buttons = gui.add_button_group("View", ("Explorer", "Replay"))
        self.camera_buttons = gui.add_button_group(
            "Camera", VIEWS, hint="Top-down: plan view with a scale bar; 3D: oblique view"
        )
        self.unit_dropdown = gui.add_dropdown(
            "Speed unit", SPEED_UNITS, initial_value=self.state.speed_unit
        )
        self.facts_md = gui.add_markdown("")

        self.explorer_folder = gui.add_folder("Explorer")
        with self.explorer_folder:
            self.poi_x = NumberField(gui, "POI x [m]", 4)
            self.poi_y = NumberField(gui, "POI y [m]", 4)
            self.cp_deg = NumberField(gui, "Contact plane [deg]", 3)
            self.restitution = SliderField(gui, "Restitution", LIMITS["restitution"], 0.01)
            self.friction = SliderField(gui, "Friction", LIMITS["friction"], 0.01)
            self.geo_button = gui.add_button(
                "Geometric rule",
                hint="POI = centroid of the overlap, plane through the edge crossings",
            )
            self.rec_button = gui.add_button(
                "Reconstruction",
                hint="Back to the case as loaded: its configuration, POI, plane, e and mu, "
                "and its recorded rest poses",
            )
        self.momentum_folder = gui.add_folder("Momentum (p1 + p2 = p1' + p2')")
        with self.momentum_folder:
            self.momentum_html = gui.add_html("")
        self.legend_folder = gui.add_folder("Legend")
        with self.legend_folder:
            self.legend_html = gui.add_html(html_block(explorer_legend_html()))
        self.config_folder = gui.add_folder("Collision configuration")
        with self.config_folder:
            self.config_fields: list[dict[str, NumberField]] = []
            self.rest_fields: list[dict[str, NumberField]] = []
            self.rest_clear_buttons = []
            for i in range(2):
                with gui.add_folder(f"Vehicle {i + 1}"):
                    self.config_fields.append(
                        {
                            key: NumberField(
                                gui, label.format(k=i + 1, unit=self.state.speed_unit), digits
                            )
                            for key, label, digits in CONFIG_FIELDS
                        }
                    )
                    self.rest_fields.append(
                        {
                            key: NumberField(gui, label.format(k=i + 1), digits)
                            for key, label, digits in REST_FIELDS
                        }
                    )
                    self.rest_clear_buttons.append(
                        gui.add_button(
                            f"Clear rest {i + 1}",
                            hint="No rest pose recorded for this vehicle (the rest error and "
                            "the fit leave it out)",
                        )
                    )
            with gui.add_folder("Fit varies"):
                self.fit_checks = {
                    name: gui.add_checkbox(label, initial_value=name in self.state.fit_vary)
                    for name, label in FIT_NAMES.items()
                }
            self.fit_button = gui.add_button(
                "Fit to rest positions",
                hint="Vary what is ticked under Fit varies so the run-out ends at the recorded "
                "rest poses",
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
            self.map_show = gui.add_checkbox("Show map", initial_value=False)
            self.map_vehicle = gui.add_dropdown(
                "Map vehicle", ("vehicle 1", "vehicle 2"), initial_value="vehicle 1"
            )
            self.map_reference = gui.add_dropdown(
                "Map reference", ("current", "reconstruction"), initial_value="current"
            )
            self.recentre_button = gui.add_button(
                "Re-centre map", hint="Centre the map's grid on the current POI"
            )
            self.map_legend = gui.add_html("")
        # the panel's type size: a style sheet, so it is last (no empty row at the top)
        self.style_html = gui.add_html(f"<style>{PANEL_CSS}</style>")

        self.case_dropdown.on_update(self._guarded(self._on_case_dropdown))
        self.open_button.on_click(lambda _e: self._user(self._open_typed))
        self.mode_buttons.on_click(lambda e: self._user(lambda: self.set_mode(e.target.value)))
        self.camera_buttons.on_click(lambda e: self._user(lambda: self.set_view(e.target.value)))
        self.unit_dropdown.on_update(
            self._guarded(lambda: self.set_speed_unit(self.unit_dropdown.value))
        )
        st = self.state_proxy

        def poi_at(k: int, v: float) -> bool:
            ex = st().explorer
            if ex is None:
                return False  # no case loaded: no POI to move
            xy = list(ex.poi)
            xy[k] = v
            return st().set_poi(*xy)

        self._bind_number(self.poi_x, lambda v: poi_at(0, v))
        self._bind_number(self.poi_y, lambda v: poi_at(1, v))
        self._bind_number(self.cp_deg, lambda v: st().set_contact_plane_deg(v))
        self._bind_slider(self.restitution, lambda v: st().set_restitution(v))
        self._bind_slider(self.friction, lambda v: st().set_friction(v))
        self.geo_button.on_click(lambda _e: self._user(lambda: self.state.snap_geometric()))
        self.rec_button.on_click(lambda _e: self._user(lambda: self.state.snap_reconstruction()))
        for i, fields in enumerate(self.config_fields):
            self._bind_config(i, fields)
        for i, fields in enumerate(self.rest_fields):
            self._bind_rest(i, fields)
        for i, button in enumerate(self.rest_clear_buttons):
            button.on_click(lambda _e, i=i: self._user(lambda: self.state.clear_recorded_rest(i)))
        for check in self.fit_checks.values():
            check.on_update(self._guarded(self._on_fit_checks))
        self.fit_button.on_click(lambda _e: self._user(lambda: self.state.fit_rest()))
        self.undo_fit_button.on_click(lambda _e: self._user(lambda: self.state.undo_fit()))
        self.save_button.on_click(lambda _e: self._user(self._save))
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
        self.recentre_button.on_click(lambda _e: self._user(lambda: self.state.recentre_map()))

    def state_proxy(self) -> AppState:
        """The state in force (a callable, so bindings made once follow a replaced state)."""
        return self.state

    def number_fields(self) -> list[NumberField]:
        return [
            self.poi_x,
            self.poi_y,
            self.cp_deg,
            *(f for d in self.config_fields for f in d.values()),
            *(f for d in self.rest_fields for f in d.values()),
        ]

    def noted_fields(self) -> list[_NotedField]:
        """Every field with a *Not taken* note: the number fields and both sliders."""
        return [*self.number_fields(), self.restitution, self.friction]

    def _bind_number(self, f: NumberField, apply: Callable[[float], bool]) -> None:
        """A typed text goes through :func:`parse_number` and then, unchanged, to ``apply`` (a
        state action returning whether it took the value); a refusal is shown next to the field
        and, after :data:`REVERT_S` without a new keystroke, the field shows the value in force."""
        self._bind_field(f, apply, lambda: parse_number(str(f.handle.value)))

    def _bind_slider(self, f: SliderField, apply: Callable[[float], bool]) -> None:
        """A slider (dragged, or a number typed into its box) goes to ``apply`` like a typed
        number: refused with the same note unless finite and taken by the state."""
        self._bind_field(f, apply, lambda: slider_number(f.handle.value))

    def _bind_field(
        self,
        f: _NotedField,
        apply: Callable[[float], bool],
        parse: Callable[[], tuple[float | None, str]],
    ) -> None:
        def entered() -> None:
            text = f.typed()
            f.cancel()
            value, why = parse()
            if value is not None:
                if apply(value):
                    f.accept(value)
                    return
                why = self.state.message or "refused"
            f.refuse(text, why)
            f.timer = threading.Timer(REVERT_S, self._revert, args=(f, text))
            f.timer.daemon = True
            f.timer.start()

        f.on_update(self._guarded(entered, source=f))

    def _revert(self, f: _NotedField, text: str) -> None:
        with self.lock:
            if f.rejected != text or f.typed() != text:
                return  # typed on since, or the value in force changed meanwhile
            self._syncing = True
            try:
                f.restore()
            finally:
                self._syncing = False

    def _bind_config(self, i: int, f: dict[str, NumberField]) -> None:
        st = self.state_proxy

        def pose(key: str) -> Callable[[float], bool]:
            def apply(v: float) -> bool:
                x, y, h = (v if k == key else f[k].in_force for k in ("x", "y", "heading"))
                if x is None or y is None or h is None:
                    return False  # no case loaded: nothing in force to combine with
                return st().set_vehicle_pose(i, x, y, h)

            return apply

        actions: dict[str, Callable[[float], bool]] = {
            "speed": lambda v: st().set_speed(i, v),
            "direction": lambda v: st().set_direction_deg(i, v),
            "mass": lambda v: st().set_mass(i, v),
            "yaw_inertia": lambda v: st().set_yaw_inertia(i, v),
            "x": pose("x"),
            "y": pose("y"),
            "heading": pose("heading"),
        }
        for key, action in actions.items():
            self._bind_number(f[key], action)

    def _bind_rest(self, i: int, f: dict[str, NumberField]) -> None:
        """*Rest x/y/heading k*: one typed value with the other two in force; for a vehicle
        without a recorded rest pose the other two start from its simulated rest pose."""
        st = self.state_proxy
        keys = ("rest_x", "rest_y", "rest_heading")

        def place(key: str) -> Callable[[float], bool]:
            def apply(v: float) -> bool:
                vals = [v if k == key else f[k].in_force for k in keys]
                ed = st().editor
                post = None if ed is None else ed.post
                if any(a is None for a in vals) and post is not None:
                    rx, ry, rh = (float(a) for a in post.rest[i])
                    start = (rx, ry, float(deg(wrap_angle(rh))))
                    vals = [s0 if a is None else a for a, s0 in zip(vals, start, strict=True)]
                x, y, h = vals
                if x is None or y is None or h is None:
                    st().message = "Recorded rest: no run-out to start from; open a case first"
                    return False
                return st().set_recorded_rest(i, x, y, h)

            return apply

        for key in keys:
            self._bind_number(f[key], place(key))

    def _on_fit_checks(self) -> None:
        self.state.set_fit_vary(n for n, c in self.fit_checks.items() if c.value)

    def _save(self) -> None:
        self.state.save_case(self.save_path_text.value)

    def _initial_option(self, options: list[str]) -> str:
        p = self.state.case_path
        if p is not None:
            return self._option_for(p, options)
        return options[0]

    def _option_for(self, p: Path, options: list[str] | None = None) -> str:
        """The dropdown option of case file ``p`` (added to the dropdown when it is not in the
        library, so the dropdown always names the case that is open)."""
        for name, path in self.config.library.items():
            if Path(path).resolve() == Path(p).resolve():
                return name
        name = Path(p).name
        if name in self.config.library:
            name = str(p)
        self.config.library[name] = Path(p)
        if options is not None:
            options.append(name)
        elif hasattr(self, "case_dropdown"):
            self.case_dropdown.options = (*self.case_dropdown.options, name)
        return name

    # ------------------------------------------------------------------ event plumbing
    def _guarded(self, action: Callable[[], object], *, source: _NotedField | None = None):
        """An ``on_update`` callback that ignores the server's own assignments (a user action,
        :meth:`_user`; ``source``: the field it comes from)."""

        def cb(_event) -> None:
            if self._syncing:
                return
            self._user(action, source=source)

        return cb

    def _user(
        self,
        action: Callable[[], object],
        *,
        source: _NotedField | None = None,
        move_gizmo: bool = True,
        with_map: bool = True,
    ) -> None:
        """A user action: the notes answering an earlier one are stale now (their cause is
        gone), except the note of the field typed in (``source``); then :meth:`_run`."""
        with self.lock:
            self._syncing = True
            try:
                for f in self.noted_fields():
                    if f is not source and (f.note.visible or f.rejected is not None):
                        f.settle()
            finally:
                self._syncing = False
            self.open_note = ""
            self._run(action, move_gizmo=move_gizmo, with_map=with_map)

    def _run(
        self, action: Callable[[], object], *, move_gizmo: bool = True, with_map: bool = True
    ) -> None:
        """Apply one user action and redraw; nothing a user does may escape as an exception."""
        with self.lock:
            try:
                action()
            except Exception as exc:  # noqa: BLE001 - keep the server alive, show the error
                self.state.message = f"Internal error: {exc}"
            self.refresh(move_gizmo=move_gizmo, with_map=with_map)

    def _on_gizmo(self, handle) -> None:
        if self._syncing:
            return
        x, y = float(handle.position[0]), float(handle.position[1])
        angle = wxyz_yaw(handle.wxyz)
        # the map follows once the gizmo is still (crashviz.app.settle), not on every update
        self._user(lambda: self.state.set_pose(x, y, angle), move_gizmo=False, with_map=False)
        self.map_settle.poke()

    def _on_camera(self, _camera) -> None:
        """The browser's first camera report brings the canvas size and field of view: frame
        the default view once with them (later reports are the user's own moves)."""
        if self._camera_known:
            return
        self._camera_known = True
        with self.lock:
            if self.mode == "Explorer" and self.state.loaded:
                self.apply_camera()

    def _on_case_dropdown(self) -> None:
        path = self.config.library.get(self.case_dropdown.value)
        if path is not None:
            self._open(path)

    def _typed_case_path(self, text: str) -> Path:
        """The file *Case file* names: the path as typed (relative to the working folder), or,
        for a bare file name that is no file there, the library case of that name (what the
        *Case* dropdown lists and *Case file* shows for a library case)."""
        p = Path(text).expanduser()
        if not p.exists() and p.name == text and text in self.config.library:
            return Path(self.config.library[text])
        return p

    def _open_typed(self) -> None:
        """*Open case file*: open what *Case file* names. An empty field, or the case already
        open while it has edits, opens nothing and says so: a click must not drop the edits
        (*Reconstruction* goes back to the case as loaded)."""
        text = str(self.case_path_text.value).strip()
        changed = edits(self.state)
        kept = f" Your edits ({', '.join(changed)}) stay." if changed else ""
        if not text:
            self.open_note = (
                "Case file is empty: type the path of a case file (or choose a case under "
                f"Case). Nothing was opened.{kept}"
            )
            return
        p = self._typed_case_path(text)
        current = self.state.case_path
        same = current is not None and _same_file(p, current)
        if same and self.state.loaded and changed:
            self.open_note = (
                f"{text} is the case already open: not reopened, so your edits "
                f"({', '.join(changed)}) stay. Reconstruction goes back to the case as loaded."
            )
            return
        self._open(p, given=text)
        if same and self.state.loaded and not self.state.case_error:
            self.open_note = f"Read {text} again from disk (it had no edits)."

    def _open(self, path, *, given: str | None = None) -> None:
        """Open a case; the dropdown and *Case file* follow the case in force either way (a
        broken file leaves the case open before loaded, and both fields back on it).
        ``given``: the text the user typed for it (shown while it is open)."""
        ok = self.state.open_case(Path(path))
        if ok:
            self._case_given = None if given is None else (Path(path), given)
            self._rebuild_scene()
        self._sync_case_controls()

    def _case_text(self) -> str:
        """What *Case file* shows for the case in force: the path as the user gave it, or
        :func:`case_field_text`."""
        p = self.state.case_path
        if p is None:
            return ""
        if self._case_given is not None and _same_file(self._case_given[0], p):
            return self._case_given[1]
        return case_field_text(p, self.config.library)

    def _sync_case_controls(self) -> None:
        p = self.state.case_path
        if p is None:
            return
        self._syncing = True
        try:
            if self.state.loaded:
                name = self._option_for(p)
                if self.case_dropdown.value != name:
                    self.case_dropdown.value = name
            text = self._case_text()
            if self.case_path_text.value != text:
                self.case_path_text.value = text
        finally:
            self._syncing = False

    def set_mode(self, mode: str) -> None:
        """Switch the scene and panels between the explorer and the replay."""
        self.mode = "Replay" if mode == "Replay" else "Explorer"
        self.replay.set_active(self.mode == "Replay")
        for folder in (self.momentum_folder, self.legend_folder, self.readouts_md):
            folder.visible = self.mode == "Explorer"
        if self.mode == "Explorer":
            self.apply_camera()

    def set_view(self, view: str) -> None:
        """User action: the explorer's camera, "Top-down" (plan view framing both vehicles,
        with a scale bar) or "3D"; pressing a view again re-frames it."""
        if view not in VIEWS:
            self.state.message = f"Camera must be one of {', '.join(VIEWS)} (got {view!r})"
            return
        self.view = view
        if self.mode == "Replay":
            self.set_mode("Explorer")
        else:
            self.apply_camera()

    def set_speed_unit(self, unit: str) -> None:
        """User action: the unit of every speed on screen; the speed fields follow."""
        if not self.state.set_speed_unit(unit):
            self._syncing = True
            try:
                self.unit_dropdown.value = self.state.speed_unit
            finally:
                self._syncing = False
            return
        for k, fields in enumerate(self.config_fields, 1):
            fields["speed"].handle.label = f"Speed {k} [{unit}]"
            fields["speed"].in_force = None  # re-shown in the new unit
        # the map legend follows in refresh_map, which every action runs

    def camera_size(self) -> tuple[tuple[int, int], float]:
        """The canvas size [px] and vertical field of view [rad] the browser reported (1920 x
        1080 and 50 deg, viser's default, before the first report)."""
        cam = self.client.camera if self.client is not None else None
        try:
            assert cam is not None
            return (int(cam.image_width), int(cam.image_height)), float(cam.fov)
        except (AssertionError, AttributeError, TypeError, ValueError):
            return (1920, 1080), math.radians(50.0)

    def apply_camera(self) -> None:
        """Point the explorer's camera as :attr:`view` says and draw or hide the scale bar."""
        if not self.state.loaded:
            return
        size, fov = self.camera_size()
        self.frame = explorer_frame(self.state, size, fov)
        if self.explorer is not None:
            self.explorer.set_view(self.frame if self.view == "Top-down" else None)
            self.explorer.set_visible(self.mode == "Explorer")
        if self.client is None:
            return
        cam = self.client.camera
        if self.view == "Top-down":
            apply_topdown(cam, self.frame)
        elif self.explorer is not None:
            apply_oblique(cam, self.explorer.oblique(size, fov))

    # ------------------------------------------------------------------ drawing
    def _rebuild_scene(self) -> None:
        # every case change comes through here, so the tab title follows the open case
        if self.client is not None:
            show_title(self.client, page_title(self.state))
        if self.explorer is not None:
            self.explorer.remove()
            self.explorer = None
        self.replay.clear()
        for f in self.noted_fields():
            f.cancel()
            f.in_force = None
        if not self.state.loaded:
            return
        self.explorer = ExplorerScene.build(self.scene, self.state)
        self.explorer.gizmo.on_update(lambda event: self._on_gizmo(event.target))
        self.replay.load_case()
        if self.mode == "Replay":
            # the new case's replay, not an empty one (set_active builds it)
            self.replay.set_active(True)
        else:
            self.apply_camera()

    def refresh(self, *, move_gizmo: bool = True, with_map: bool = True) -> None:
        """Push the state into every widget and the scene (server side, timed)."""
        t0 = time.perf_counter()
        s = self.state
        self._syncing = True
        try:
            self.case_error_md.visible = bool(s.case_error or self.open_note)
            if s.case_error:
                kept = (
                    f" The case shown is still {esc(s.scenario.case_id)}."
                    if s.scenario is not None
                    else ""
                )
                self.case_error_md.content = f"**Case error:** {esc(s.case_error)}{kept}"
            elif self.open_note:
                self.case_error_md.content = (
                    f"<span style='color:#b00020'>{esc(self.open_note)}</span>"
                )
            else:
                self.case_error_md.content = ""
            ex = s.explorer
            if ex is not None:
                self.poi_x.show(ex.poi[0])
                self.poi_y.show(ex.poi[1])
                self.cp_deg.show(float(deg(ex.contact_plane_angle)))
                self.restitution.show(ex.restitution)
                self.friction.show(ex.friction)
                for i, fields in enumerate(self.config_fields):
                    for key, value in config_values(s, i).items():
                        fields[key].show(value)
                for i, fields in enumerate(self.rest_fields):
                    rest = rest_values(s, i)
                    for key, f in fields.items():
                        if key in rest:
                            f.show(rest[key])
                        else:
                            f.clear()
                    if self.rest_clear_buttons[i].disabled != (not rest):
                        self.rest_clear_buttons[i].disabled = not rest
            for name, check in self.fit_checks.items():
                ticked = name in s.fit_vary
                if check.value != ticked:
                    check.value = ticked
            self.readouts_md.content = readouts_markdown(s) + kernel_note(kernels.interpreted())
            self.facts_md.content = facts_markdown(s)
            self.postcrash_md.content = postcrash_markdown(s)
            self.explain_md.content = explain_markdown(s)
            self.momentum_html.content = html_block(momentum_html(s))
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
        unit = self.state.speed_unit
        if self.explorer is None or not self.state.loaded:
            self.map_legend.content = html_block(legend_html(None, "", unit=unit))
            return
        show = bool(self.map_show.value) and self.mode == "Explorer"
        m = self.state.sensitivity_map(centre=self.state.map.centre) if show else None
        self.explorer.show_map(m, show)
        sc = self.state.scenario
        assert sc is not None  # loaded, checked above
        name = sc.vehicles[self.state.map.vehicle].name
        self.map_legend.content = (
            html_block(legend_html(m, name, contour_step=self.explorer.contour_step, unit=unit))
            if show
            else ""
        )

    def close(self) -> None:
        self.map_settle.close()
        for f in self.noted_fields():
            f.cancel()
        self.replay.stop()
