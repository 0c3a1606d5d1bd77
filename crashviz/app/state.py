"""One browser tab's headless session: the open case and the owners of its state, wired.

:class:`AppState` is plain Python with no viser in it. The GUI (:mod:`crashviz.app.gui`) binds its
widgets to one ``AppState`` per browser tab and calls its methods on every user action; the tests
drive the same methods without a browser. It holds the case open (:class:`CollisionSetup`, the
facts) and one owner per piece of state, each the only place its values live:

- :class:`crashviz.app.explorer.Explorer`: the POI, contact plane, e and mu, and the impact at them;
- :class:`crashviz.app.editor.Editor`: the configuration (speeds, directions, masses, yaw
  inertias, poses), the recorded rest poses, the fit, the save and the post-crash phase;
- :class:`crashviz.app.replaymodel.ReplayModel`: the forward simulation's runs and the cursor;
- :class:`crashviz.app.sensitivity.SensitivityModel`: the POI sensitivity map's settings.

Owners read each other's values where they need them (the explorer's impact is at the editor's
configuration, the post-crash phase at the explorer's POI, plane, e and mu); nothing is copied
between them. :func:`reconstruction` composes the two into the
:class:`crashviz.analysis.reconstruct.Reconstruction` in force; every change reruns the impact and
the post-crash phase (:func:`crashviz.analysis.reconstruct.post_crash`). Readouts are functions of
this state (:func:`readouts`, :func:`explain`, :func:`replay_readouts`, :func:`replay_table`,
:func:`edits`), and every number in them comes from a core function.

User actions never raise: an owner refuses bad input with :class:`crashviz.app.checks.Refused`,
which becomes :attr:`AppState.message` with the previous valid state kept, so a drag to an absurd
place cannot stop the server.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

from crashviz.analysis import reconstruct
from crashviz.app.casedata import CollisionSetup, Vehicles, scenario_from_case, synthetic_poi_note
from crashviz.app.checks import Refused, check_finite, error_text
from crashviz.app.editor import FIT_NAMES, FIT_VARY, Editor, editor_readouts, loaded_reconstruction
from crashviz.app.explorer import Explorer, explain_readouts, explorer_readouts
from crashviz.app.replaymodel import ReplayModel, check_systems, delta_v_note
from crashviz.app.replaymodel import replay_readouts as _replay_readouts
from crashviz.app.replaymodel import replay_table as _replay_table
from crashviz.app.sensitivity import SensitivityMap, SensitivityModel
from crashviz.app.speedunit import SPEED_UNITS
from crashviz.case.schema import default_case_path
from crashviz.case.tools import load_case


@dataclass
class AppState:
    """One tab: the case open, its owners, the speed unit and the last message.

    Create it with :meth:`from_path` (never raises; a broken case ends up in :attr:`case_error`).
    ``explorer`` and ``editor`` exist while a case is loaded (:attr:`loaded`); ``replay`` and
    ``map`` always (the map's settings and :attr:`fit_vary` outlive a case, like the unit).
    :attr:`message` is the last action's error, or "".
    """

    case_path: Path | None = None
    case_error: str = ""
    message: str = ""
    speed_unit: str = "km/h"
    fit_vary: tuple[str, ...] = FIT_VARY
    """What *Fit to rest positions* varies (any of :data:`crashviz.app.editor.FIT_NAMES`)."""
    scenario: CollisionSetup | None = None
    explorer: Explorer | None = None
    editor: Editor | None = None
    replay: ReplayModel = field(default_factory=ReplayModel)
    map: SensitivityModel = field(default_factory=SensitivityModel)

    # ------------------------------------------------------------------ cases
    @classmethod
    def from_path(cls, path: str | Path | None = None) -> AppState:
        """Open a case file (``None``: the default case). Never raises."""
        state = cls()
        state.open_case(path)
        return state

    @property
    def loaded(self) -> bool:
        return self.explorer is not None

    def open_case(self, path: str | Path | None = None) -> bool:
        """User action: open a case file; returns whether it loaded.

        A broken file sets :attr:`case_error` (the GUI shows it once, next to the case controls)
        and changes nothing else: the case open before stays loaded, with its path, fields and
        drawing, so what the page shows always belongs to one case. Without a case open before
        (a broken file at start-up) nothing is loaded and the readouts say why.
        """
        p = Path(default_case_path() if path is None else path)
        try:
            case = load_case(p)
            scenario = scenario_from_case(case)
        except Exception as exc:  # noqa: BLE001 - every failure must reach the user, not the server
            self.case_error = error_text(exc)
            if self.loaded:
                return False
            self.case_path, self.message = p, ""
            return False
        rec, note = loaded_reconstruction(case, scenario.vehicles)
        self.case_path, self.case_error, self.scenario = p, "", scenario
        self.explorer = Explorer.opened(rec, scenario.vehicles)
        self.editor = Editor.opened(rec, scenario.vehicles)
        self.replay = ReplayModel()
        self.map.recentre(self.explorer.poi)
        self._recompute()
        self.message = self.message or note
        return True

    # ------------------------------------------------------------------ plumbing
    def _act(self, action: Callable[[Explorer, Editor], object], *, recompute: bool = True) -> bool:
        """Run one user action on the owners: a refusal becomes the message and changes
        nothing; a taken one reruns the impact and the post-crash phase. Returns whether it was
        taken."""
        ex, ed = self.explorer, self.editor
        if ex is None or ed is None:
            self.message = "No case loaded"
            return False
        try:
            action(ex, ed)
        except Refused as exc:
            self.message = str(exc)
            return False
        if recompute:
            self._recompute()
        else:
            self.message = ""
        return True

    def _recompute(self) -> None:
        ex, ed = self.explorer, self.editor
        assert ex is not None and ed is not None
        ex.recompute(ed.vehicles)
        ed.recompute(compose(ex, ed))
        self.message = ed.post_error or ex.error or ex.contact_error

    def _take(self, rec: reconstruct.Reconstruction) -> None:
        """A whole reconstruction in force (a fit, its undo): its configuration to the editor,
        its POI, plane, e and mu to the explorer."""
        assert self.explorer is not None and self.editor is not None
        self.editor.take(rec)
        self.explorer.take(rec)

    # ------------------------------------------------------------------ explorer actions
    def set_poi(self, x: float, y: float) -> bool:
        """User action: move the point of impact to ``(x, y)`` [m, ground frame], used exactly;
        refused (message, POI kept) unless finite and within
        :data:`crashviz.app.checks.POI_REACH` of the CoGs' midpoint."""
        return self._act(lambda ex, ed: ex.set_poi(x, y, ed.vehicles))

    def set_contact_plane_deg(self, angle_deg: float) -> bool:
        """User action: set the contact plane (tangent direction) [deg, CCW from +x]."""
        return self._act(lambda ex, ed: ex.set_contact_plane_deg(angle_deg))

    def set_pose(self, x: float, y: float, angle_rad: float) -> bool:
        """User action from the gizmo: POI [m] and contact plane [rad] in one step."""
        return self._act(lambda ex, ed: ex.set_pose(x, y, angle_rad, ed.vehicles))

    def set_restitution(self, e: float) -> bool:
        """User action: restitution coefficient (0 plastic .. 1 elastic)."""
        return self._act(lambda ex, ed: ex.set_restitution(e))

    def set_friction(self, mu: float) -> bool:
        """User action: inter-vehicle friction coefficient (0 .. 1.5)."""
        return self._act(lambda ex, ed: ex.set_friction(mu))

    def snap_geometric(self) -> bool:
        """User action: POI and contact plane from the geometric rule (overlap centroid)."""
        return self._act(lambda ex, ed: ex.snap_geometric())

    def snap_reconstruction(self) -> bool:
        """User action: back to the case as loaded: its configuration (speeds, directions,
        masses, yaw inertias, poses), its own POI and contact plane, its e and mu, its recorded
        rest poses; every edit and fit is undone."""

        def back(ex: Explorer, ed: Editor) -> None:
            ed.revert()
            ex.take(ed.loaded)

        return self._act(back)

    def set_speed_unit(self, unit: str) -> bool:
        """User action: show every speed in ``unit`` (one of
        :data:`crashviz.app.speedunit.SPEED_UNITS`); anything else is refused with a message and
        the unit in force stays. Only the text changes, no physics is rerun."""
        if unit not in SPEED_UNITS:
            self.message = f"Speed unit must be one of {', '.join(SPEED_UNITS)} (got {unit!r})"
            return False
        self.speed_unit = unit
        return True

    # ------------------------------------------------------------------ reconstruction actions
    def set_speed_kmh(self, i: int, v_kmh: float) -> bool:
        """User action: vehicle ``i``'s (0 or 1) pre-impact speed [km/h], direction kept."""
        return self.set_speed(i, v_kmh, "km/h")

    def set_speed(self, i: int, v: float, unit: str | None = None) -> bool:
        """User action: vehicle ``i``'s pre-impact speed in ``unit`` (default: the unit in force,
        :attr:`speed_unit`), direction kept; refused outside 0 .. 500 km/h."""
        u = self.speed_unit if unit is None else unit
        return self._act(lambda ex, ed: ed.set_speed(i, v, u))

    def set_direction_deg(self, i: int, d_deg: float) -> bool:
        """User action: vehicle ``i``'s direction of travel [deg, CCW from +x], speed kept."""
        return self._act(lambda ex, ed: ed.set_direction_deg(i, d_deg))

    def set_mass(self, i: int, m: float) -> bool:
        """User action: vehicle ``i``'s mass [kg], 0 < m <= 100 t."""
        return self._act(lambda ex, ed: ed.set_mass(i, m))

    def set_yaw_inertia(self, i: int, inertia: float) -> bool:
        """User action: vehicle ``i``'s yaw inertia [kg m^2], 0 < J <= 1e7."""
        return self._act(lambda ex, ed: ed.set_yaw_inertia(i, inertia))

    def set_vehicle_pose(self, i: int, x: float, y: float, heading_deg: float) -> bool:
        """User action: vehicle ``i``'s CoG position [m] and heading [deg] at the configuration
        (the velocity keeps its direction of travel); the CoG must lie within
        :data:`crashviz.app.checks.POI_REACH` of the POI. Unless the POI or plane were edited,
        they follow to what the post-crash phase (and the simulation) applies at the new poses:
        the case's recorded ones at its configuration, else the geometric rule's."""

        def move(ex: Explorer, ed: Editor) -> None:
            if not ed.set_vehicle_pose(i, x, y, heading_deg, ex.poi) or ex.edited & {
                "poi",
                "plane",
            }:
                return
            try:
                choice = reconstruct.applied_contact(compose(ex, ed))
            except Exception:  # noqa: BLE001 - keep the explorer's contact
                return
            if choice.poi is not None and choice.contact_plane_angle is not None:
                ex.follow(choice.poi, float(choice.contact_plane_angle))

        return self._act(move)

    def set_recorded_rest(self, i: int, x: float, y: float, heading_deg: float) -> bool:
        """User action: the rest pose recorded at the scene for vehicle ``i`` (0 or 1): CoG
        ``x``, ``y`` [m] and heading [deg], used exactly; the rest error, the fit and a saved
        case use it. Refused unless finite, the CoG within 1 km of the POI and the heading
        within +-3600 deg."""
        return self._act(lambda ex, ed: ed.set_recorded_rest(i, x, y, heading_deg, ex.poi))

    def clear_recorded_rest(self, i: int) -> bool:
        """User action: vehicle ``i`` has no recorded rest pose (the rest error and the fit
        leave it out)."""
        return self._act(lambda ex, ed: ed.clear_recorded_rest(i))

    def set_fit_vary(self, names: Iterable[str]) -> bool:
        """User action: what *Fit to rest positions* varies, any of
        :data:`crashviz.app.editor.FIT_NAMES` (an empty choice is taken; the fit then says to
        tick one)."""
        names = set(names)
        unknown = sorted(names - set(FIT_NAMES))
        if unknown:
            self.message = f"Fit: unknown quantity {unknown[0]!r} (known: {', '.join(FIT_NAMES)})"
            return False
        self.fit_vary = tuple(n for n in FIT_NAMES if n in names)
        return True

    def fit_rest(self) -> bool:
        """User action: fit the quantities of :attr:`fit_vary` so the run-out ends at the
        recorded rest poses (:func:`crashviz.analysis.reconstruct.fit`); :meth:`undo_fit` goes
        back."""
        return self._act(lambda ex, ed: ex.take(ed.fit(compose(ex, ed), self.fit_vary)))

    def undo_fit(self) -> bool:
        """User action: back to the reconstruction before the last fit."""
        return self._act(lambda ex, ed: ex.take(ed.undo_fit()))

    def save_case(self, path: str | Path | None = None) -> Path | None:
        """User action: write the reconstruction in force as a case file
        (:func:`crashviz.analysis.reconstruct.save_case`; it refuses to overwrite). ``path`` None
        or empty: a new file next to the case that was opened. Returns the path written, or
        None."""
        written: list[Path] = []
        self._act(
            lambda ex, ed: written.append(ed.save(compose(ex, ed), path, self.case_path)),
            recompute=False,
        )
        return written[0] if written else None

    # ------------------------------------------------------------------ sensitivity map
    def set_map_reference(self, reference: str) -> bool:
        """User action: colour the sensitivity map relative to the current result or the
        reconstruction's."""
        return self._setting(lambda: self.map.set_reference(reference))

    def set_map_vehicle(self, vehicle: int) -> bool:
        """User action: which vehicle's delta-v the sensitivity map shows (0 or 1)."""
        return self._setting(lambda: self.map.set_vehicle(vehicle))

    def recentre_map(self) -> bool:
        """User action: centre the sensitivity map's grid on the current POI."""
        return self._act(lambda ex, ed: self.map.recentre(ex.poi), recompute=False)

    def _setting(self, change: Callable[[], None]) -> bool:
        try:
            change()
        except Refused as exc:
            self.message = str(exc)
            return False
        return True

    def sensitivity_map(
        self,
        *,
        n: int | None = None,
        half_size: float | None = None,
        centre: tuple[float, float] | None = None,
    ) -> SensitivityMap | None:
        """The sensitivity map (:meth:`crashviz.app.sensitivity.SensitivityModel.grid`) on an
        ``n`` x ``n`` grid centred on ``centre`` [m] (default: the current POI; the GUI passes
        the map's centre, so its map stays anchored). None without a case or a reference; a
        failure becomes the message."""
        ex, ed = self.explorer, self.editor
        if ex is None or ed is None:
            return None
        try:
            return self.map.grid(ed.vehicles, ex, n=n, half_size=half_size, centre=centre)
        except Exception as exc:  # noqa: BLE001
            self.message = f"Sensitivity map failed: {error_text(exc)}"
            return None

    # ------------------------------------------------------------------ replay
    def ensure_replay(self) -> bool:
        """Run the forward simulation for every system once per case (lazily: the explorer
        does not need it). Returns whether runs are available; failures go to :attr:`message`."""
        if self.replay.runs:
            return True
        if self.editor is None:
            self.message = "Replay needs a case loaded from a case file"
            return False
        case = self.editor.loaded.case
        return self._replay(lambda: self.replay.ensure(case))

    def _replay(self, action: Callable[[], object]) -> bool:
        """A replay action: a refusal becomes the message, a taken one clears it."""
        try:
            action()
        except Refused as exc:
            self.message = str(exc)
            return False
        self.message = ""
        return True

    def select_replay_system(self, system: str, ghost: str | None = None) -> bool:
        """User action: the run to replay and, optionally, a second one drawn as a ghost
        (checked before the runs are simulated)."""
        return (
            self._replay(lambda: check_systems(system, ghost))
            and self.ensure_replay()
            and self._replay(lambda: self.replay.select(system, ghost))
        )

    def set_time(self, t: float) -> bool:
        """User action: move the replay cursor to ``t`` [s, case time axis] (clamped)."""
        return (
            self._replay(lambda: check_finite(("Time", t)))
            and self.ensure_replay()
            and self._replay(lambda: self.replay.set_time(t))
        )

    def set_replay_speed(self, speed: float) -> bool:
        """User action: playback speed (1 = real time), 0.05 .. 10."""
        return self._setting(lambda: self.replay.set_speed(speed))

    def advance(self, wall_dt: float) -> bool:
        """Advance the cursor by ``wall_dt`` [s] of wall time at the playback speed; returns
        whether the end was reached (playback then stops)."""
        done = [True]
        self._replay(lambda: done.__setitem__(0, self.replay.advance(wall_dt)))
        return done[0]


# ---------------------------------------------------------------------------------- readouts
def compose(ex: Explorer, ed: Editor) -> reconstruct.Reconstruction:
    """The reconstruction in force: the editor's configuration with the explorer's POI, plane,
    e and mu, and both owners' edit marks."""
    return replace(
        ed.loaded,
        vehicles=(ed.vehicles[0].vehicle, ed.vehicles[1].vehicle),
        states=(ed.vehicles[0].state, ed.vehicles[1].state),
        poi=ex.poi,
        contact_plane_angle=ex.contact_plane_angle,
        restitution=ex.restitution,
        friction=ex.friction,
        edited=ed.edited | ex.edited,
    )


def reconstruction(state: AppState) -> reconstruct.Reconstruction | None:
    """The reconstruction in force (None without a case)."""
    ex, ed = state.explorer, state.editor
    return None if ex is None or ed is None else compose(ex, ed)


def vehicles(state: AppState) -> Vehicles | None:
    """Both vehicles at the configuration in force (the editor's; None without a case)."""
    return None if state.editor is None else state.editor.vehicles


def edits(state: AppState) -> list[str]:
    """What differs from the case as it was opened: the reconstruction's edited and fitted
    quantities and entered rest poses (empty: nothing to lose by reopening)."""
    ex, ed = state.explorer, state.editor
    if ex is None or ed is None:
        return []
    return sorted(ed.edited | ex.edited) + (["recorded rest"] if ed.recorded_edited() else [])


def readouts(state: AppState) -> dict[str, str]:
    """The text of every explorer and reconstruction readout, keyed by name (the explorer's
    :func:`crashviz.app.explorer.explorer_readouts`, the editor's
    :func:`crashviz.app.editor.editor_readouts`, and ``title``, ``edited``, ``contact_note``);
    without a case only ``status``, saying why."""
    ex, ed, sc = state.explorer, state.editor, state.scenario
    if ex is None or ed is None or sc is None:
        return {"status": f"Case not loaded: {state.case_error}"}
    out = explorer_readouts(ex, ed.vehicles, state.speed_unit)
    out.update(editor_readouts(ed, state.speed_unit))
    out["title"] = sc.title
    out["edited"] = ", ".join(sorted(ed.edited | ex.edited))
    out["contact_note"] = synthetic_poi_note(ed.loaded.case)
    return out


def explain(state: AppState) -> dict[str, str]:
    """The Explain panel's lines (:func:`crashviz.app.explorer.explain_readouts`)."""
    return {} if state.explorer is None else explain_readouts(state.explorer, state.speed_unit)


def replay_readouts(state: AppState) -> dict[str, str]:
    """The replay's text at the cursor (:func:`crashviz.app.replaymodel.replay_readouts`), the
    delta-v note against the explorer's reconstruction."""
    ex, ed, sc = state.explorer, state.editor, state.scenario
    if ex is None or ed is None or sc is None:
        return {}
    names = [v.name for v in sc.vehicles]
    unit, loaded = state.speed_unit, ed.loaded
    return _replay_readouts(
        state.replay,
        names,
        unit,
        lambda run: delta_v_note(
            run, names, unit, ex.reference, loaded.poi, loaded.contact_plane_angle
        ),  # fmt: skip
    )


def replay_table(state: AppState) -> list[dict[str, str]]:
    """The baseline-vs-system table (:func:`crashviz.app.replaymodel.replay_table`)."""
    return _replay_table(state.replay, state.speed_unit)
