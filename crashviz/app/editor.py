"""The reconstruction editor: the one owner of the collision configuration and what follows it.

:class:`Editor` holds the configuration in force (both vehicles' masses, yaw inertias, poses,
speeds and directions, with which of them were edited), the rest poses recorded at the scene, the
fit to them (:func:`crashviz.analysis.reconstruct.fit`) with its undo, the last save
(:func:`crashviz.analysis.reconstruct.save_case`) and the post-crash phase
(:func:`crashviz.analysis.reconstruct.post_crash`) of the reconstruction in force. The POI, plane,
e and mu of that reconstruction are the explorer's (:class:`crashviz.app.explorer.Explorer`): the
session composes the two into one :class:`crashviz.analysis.reconstruct.Reconstruction` when a
fit, a save or the post-crash phase needs it, and a fit's result is split back between them.
Its readouts (:func:`editor_readouts`, :func:`run_out_path`, :func:`rest_outline`,
:func:`recorded_outline`, :func:`secondary_impacts`) are functions of that state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from crashviz.analysis import reconstruct
from crashviz.app.casedata import VehicleInfo, Vehicles, shown_path
from crashviz.app.checks import (
    LIMITS,
    Refused,
    check_finite,
    check_near,
    check_range,
    check_vehicle,
    error_text,
)
from crashviz.app.explorer import CONTACT_EDITS, heading_deg
from crashviz.app.speedunit import SPEED_UNITS, speed_text
from crashviz.core.units import deg, kmh_to_ms, rad, wrap_angle
from crashviz.model.contact import geometric_contact

FIT_VARY = ("speed1", "speed2")
"""What *Fit to rest positions* varies by default (both pre-impact speeds, directions kept);
the user may tick any of :data:`FIT_NAMES`."""

FIT_NAMES = {
    "speed1": "Speed 1",
    "speed2": "Speed 2",
    "poi": "POI",
    "plane": "Contact plane",
    "restitution": "Restitution",
    "friction": "Friction",
}
"""The quantities the fit can vary (:data:`crashviz.analysis.reconstruct.VARY_NAMES`) and their names
in the panel."""
assert tuple(FIT_NAMES) == reconstruct.VARY_NAMES

MIDPOINT_NOTE = "No POI in the case and the outlines do not overlap: using the CoG midpoint"
"""What the page says when a case gives no POI and the geometric rule finds none."""


def loaded_reconstruction(case: Any, vehicles: Vehicles) -> tuple[reconstruct.Reconstruction, str]:
    """The case's :class:`crashviz.analysis.reconstruct.Reconstruction` (its own POI and plane)
    and "", or, when the case has none the rule can find, one at the geometric rule's contact of
    the loaded outlines or, as a last resort, at the CoGs' midpoint with the plane across their
    line, and the note saying so."""
    try:
        return reconstruct.from_case(case), ""
    except Exception:  # noqa: BLE001 - no POI the rule finds: the app's own choice
        pass
    note = ""
    try:
        c = geometric_contact(vehicles[0].outline(), vehicles[1].outline())
    except Exception:  # noqa: BLE001 - a failing rule: the midpoint below
        c = None
    if c is not None and getattr(c, "contact", False) and c.poi is not None:
        poi, angle = (float(c.poi[0]), float(c.poi[1])), float(wrap_angle(c.contact_plane_angle))
    else:
        p1, p2 = (np.asarray(v.position, dtype=float) for v in vehicles)
        mid, d = 0.5 * (p1 + p2), p1 - p2
        poi = (float(mid[0]), float(mid[1]))
        angle = float(wrap_angle(math.atan2(d[1], d[0]) + 0.5 * math.pi))
        note = MIDPOINT_NOTE
    rec = reconstruct.Reconstruction(
        case=case,
        vehicles=(vehicles[0].vehicle, vehicles[1].vehicle),
        states=(vehicles[0].state, vehicles[1].state),
        poi=poi,
        contact_plane_angle=angle,
        restitution=float(case.collision.restitution),
        friction=float(case.collision.friction),
    )
    return rec, note


def check_pose(
    i: int, x: float, y: float, heading_deg: float, poi: tuple[float, float], *, rest: bool
) -> None:
    """Refuse (:class:`Refused`, naming the field) a pose of vehicle ``i`` that is not finite,
    whose heading is beyond the angle limits or whose CoG is out of reach of ``poi``: the
    configuration's pose, or with ``rest`` the rest pose recorded at the scene."""
    k = i + 1
    p = "Rest " if rest else ""
    name_x, name_y = f"{p}x of vehicle {k}", f"{p}y of vehicle {k}"
    name_h = f"Rest heading of vehicle {k}" if rest else f"Heading of vehicle {k}"
    check_vehicle(i)
    check_finite((name_x, x), (name_y, y), (name_h, heading_deg))
    check_range(f"{name_h} [deg]", heading_deg, *LIMITS["angle"])
    check_near((name_x, name_y), (x, y), poi, "the POI")


@dataclass
class Editor:
    """The configuration in force, the recorded rest poses, the fit, the save and the post-crash
    phase of one opened case.

    ``loaded`` is the case's reconstruction as opened (what *Reconstruction* goes back to);
    ``vehicles`` the configuration in force and ``edited`` which of its quantities differ from
    the case (``speed1``, ``direction2``, ``mass1``, ``yaw_inertia2``, ``pose1`` ...).
    ``recorded`` (2, 3) holds the rest poses ``[x, y, heading]`` [m, m, rad] the run-out is
    compared with (a row of NaN for a vehicle without one; None when there are none): the
    case's own when it opens, then as entered. ``fit_status`` is "", ``"fitted"``,
    ``"undone"`` or why the last fit did not run.
    """

    loaded: reconstruct.Reconstruction
    vehicles: Vehicles
    edited: frozenset[str] = frozenset()
    recorded: np.ndarray | None = None
    recorded_loaded: np.ndarray | None = None
    fit_result: reconstruct.FitResult | None = None
    fit_status: str = ""
    fit_undone: reconstruct.FitResult | None = None
    fitted: tuple[str, ...] = ()
    save_text: str = ""
    saved_path: Path | None = None
    post: reconstruct.PostCrash | None = None
    rest_errors: tuple[np.ndarray, np.ndarray] | None = None
    post_error: str = ""
    _undo: list[Any] = field(default_factory=list, repr=False)

    @classmethod
    def opened(cls, rec: reconstruct.Reconstruction, vehicles: Vehicles) -> Editor:
        """The editor of a case as loaded (``vehicles``: its configuration with the names)."""
        recorded = reconstruct.recorded_rest(rec.case)
        return cls(rec, vehicles, recorded=recorded, recorded_loaded=recorded)

    # ------------------------------------------------------------------ configuration edits
    def set_speed(self, i: int, v: float, unit: str) -> None:
        """Vehicle ``i``'s pre-impact speed in ``unit``, direction kept; refused outside
        0 .. 500 km/h."""
        name = f"Speed of vehicle {i + 1}"
        check_vehicle(i)
        check_finite((name, v))
        if unit not in SPEED_UNITS:
            raise Refused(f"Speed unit must be one of {', '.join(SPEED_UNITS)} (got {unit!r})")
        v_ms = float(kmh_to_ms(float(v))) if unit == "km/h" else float(v)
        hi = LIMITS["speed"][1]  # below 0 the reconstruction refuses it, with its own words
        if v_ms > hi:
            raise Refused(
                f"{name} must be at most {speed_text(hi, unit, digits=0)} (got {float(v):g} {unit})"
            )
        self._edit(lambda r: r.with_speed(i, v_ms))

    def set_direction_deg(self, i: int, d_deg: float) -> None:
        """Vehicle ``i``'s direction of travel [deg, CCW from +x], speed kept."""
        name = f"Direction of vehicle {i + 1}"
        check_vehicle(i)
        check_finite((name, d_deg))
        check_range(name + " [deg]", d_deg, *LIMITS["angle"])
        self._edit(lambda r: r.with_direction(i, float(rad(float(d_deg)))))

    def set_mass(self, i: int, m: float) -> None:
        """Vehicle ``i``'s mass [kg], 0 < m <= 100 t."""
        name = f"Mass of vehicle {i + 1}"
        check_vehicle(i)
        check_finite((name, m))
        if float(m) > LIMITS["mass"][1]:
            raise Refused(f"{name} must be at most {LIMITS['mass'][1]:g} kg (got {float(m):g})")
        self._edit(lambda r: r.with_mass(i, float(m)))

    def set_yaw_inertia(self, i: int, inertia: float) -> None:
        """Vehicle ``i``'s yaw inertia [kg m^2], 0 < J <= 1e7."""
        name = f"Yaw inertia of vehicle {i + 1}"
        check_vehicle(i)
        check_finite((name, inertia))
        if float(inertia) > LIMITS["yaw_inertia"][1]:
            raise Refused(
                f"{name} must be at most {LIMITS['yaw_inertia'][1]:g} kg m^2 "
                f"(got {float(inertia):g})"
            )
        self._edit(lambda r: r.with_yaw_inertia(i, float(inertia)))

    def set_vehicle_pose(
        self, i: int, x: float, y: float, heading_deg: float, poi: tuple[float, float]
    ) -> bool:
        """Vehicle ``i``'s CoG position [m] and heading [deg] at the configuration (the velocity
        keeps its direction of travel); the CoG must lie within
        :data:`crashviz.app.checks.POI_REACH` of ``poi``. Returns whether the outline moved."""
        check_pose(i, x, y, heading_deg, poi, rest=False)
        before = self.vehicles[i].state
        self._edit(
            lambda r: r.with_pose(i, float(x), float(y), float(wrap_angle(rad(heading_deg))))
        )
        after = self.vehicles[i].state
        return tuple(after.position) != tuple(before.position) or after.heading != before.heading

    def _config(self) -> reconstruct.Reconstruction:
        """The configuration in force as a reconstruction to edit (its POI, plane, e and mu the
        case's: a configuration edit neither reads nor changes them)."""
        return replace(
            self.loaded,
            vehicles=(self.vehicles[0].vehicle, self.vehicles[1].vehicle),
            states=(self.vehicles[0].state, self.vehicles[1].state),
            edited=self.edited,
        )

    def _edit(
        self, change: Callable[[reconstruct.Reconstruction], reconstruct.Reconstruction]
    ) -> None:
        try:
            rec = change(self._config())
        except Exception as exc:  # noqa: BLE001 - the reconstruction's own words
            raise Refused(error_text(exc)) from exc
        self.take(rec)

    def take(self, rec: reconstruct.Reconstruction) -> None:
        """A reconstruction's configuration and its edit marks (an edit, a fit, its undo, the
        case as loaded)."""
        self.vehicles = (
            VehicleInfo(rec.vehicles[0], rec.states[0], self.vehicles[0].name),
            VehicleInfo(rec.vehicles[1], rec.states[1], self.vehicles[1].name),
        )
        self.edited = frozenset(rec.edited - CONTACT_EDITS)

    def revert(self) -> None:
        """Back to the case as loaded: its configuration and recorded rest poses; every edit
        and fit is forgotten."""
        self.take(self.loaded)
        self.recorded = self.recorded_loaded
        self._undo.clear()
        self.fitted, self.fit_result, self.fit_status, self.fit_undone = (), None, "", None

    # ------------------------------------------------------------------ recorded rest
    def set_recorded_rest(
        self, i: int, x: float, y: float, heading_deg: float, poi: tuple[float, float]
    ) -> None:
        """The rest pose recorded at the scene for vehicle ``i``: CoG ``x``, ``y`` [m] and
        heading [deg], used exactly; refused unless finite, the CoG within
        :data:`crashviz.app.checks.POI_REACH` of ``poi`` and the heading within +-3600 deg."""
        check_pose(i, x, y, heading_deg, poi, rest=True)
        rec = np.full((2, 3), np.nan) if self.recorded is None else self.recorded.copy()
        rec[i] = (float(x), float(y), float(rad(float(heading_deg))))
        self._set_recorded(rec)

    def clear_recorded_rest(self, i: int) -> None:
        """Vehicle ``i`` has no recorded rest pose (the rest error and the fit leave it out)."""
        check_vehicle(i)
        if self.recorded is None or not np.isfinite(self.recorded[i]).any():
            raise Refused(f"Vehicle {i + 1} has no recorded rest pose to clear")
        rec = self.recorded.copy()
        rec[i] = np.nan
        self._set_recorded(None if np.isnan(rec).all() else rec)

    def _set_recorded(self, recorded: np.ndarray | None) -> None:
        self.recorded = recorded
        if self.fit_status.startswith("Not fitted"):
            self.fit_status = ""  # its cause (no recorded rest) has changed

    def recorded_edited(self) -> bool:
        """Whether the recorded rest poses differ from the case's."""
        a, b = self.recorded, self.recorded_loaded
        if a is None or b is None:
            return (a is None) != (b is None)
        return not np.array_equal(a, b, equal_nan=True)

    # ------------------------------------------------------------------ fit and save
    def fit(
        self, rec: reconstruct.Reconstruction, vary: tuple[str, ...]
    ) -> reconstruct.Reconstruction:
        """Fit ``vary`` of the reconstruction in force ``rec`` so the run-out ends at the
        recorded rest poses; returns the fitted reconstruction (its configuration is taken here,
        its POI, plane, e and mu go to the explorer) and keeps ``rec`` for :meth:`undo_fit`."""
        if self.recorded is None:
            self.fit_status = "Not fitted: the case records no rest positions"
            raise Refused(
                "Fit: the case records no rest positions and none were typed (Rest x, y, heading "
                "under Collision configuration, or [[collision.vehicles]] rest = {position, "
                "heading} in the case), so there is nothing to fit to"
            )
        if not vary:
            self.fit_status = "Not fitted: nothing ticked to vary"
            raise Refused("Fit: tick at least one quantity to vary")
        try:
            result = reconstruct.fit(rec, self.recorded, vary=vary)
        except Exception as exc:  # noqa: BLE001
            raise Refused(f"Fit failed: {error_text(exc)}") from exc
        self._undo.append((rec, self.fitted, self.fit_result))
        self.fit_result, self.fit_status = result, "fitted"
        self.fitted = tuple(result.fitted)
        self.take(result.reconstruction)
        return result.reconstruction

    def undo_fit(self) -> reconstruct.Reconstruction:
        """Back to the reconstruction before the last fit; returns it (the explorer takes its
        POI, plane, e and mu)."""
        if not self._undo:
            raise Refused("Undo fit: no fit to undo")
        before, self.fitted, previous = self._undo.pop()
        self.fit_undone, self.fit_result, self.fit_status = self.fit_result, previous, "undone"
        self.take(before)
        return before

    def save(
        self, rec: reconstruct.Reconstruction, path: str | Path | None, case_path: Path | None
    ) -> Path:
        """Write the reconstruction in force ``rec`` as a case file (it refuses to overwrite);
        ``path`` None or empty: a new file next to ``case_path``. Returns the path written."""
        try:
            text = "" if path is None else str(path).strip()
            target = Path(text).expanduser() if text else default_save_path(case_path)
            rest = np.full((2, 3), np.nan) if self.recorded is None else self.recorded
            written, notes = reconstruct.save_case(rec, target, fitted=self.fitted, rest=rest)
        except Exception as exc:  # noqa: BLE001
            self.save_text = f"Save failed: {error_text(exc)}"
            raise Refused(self.save_text) from exc
        self.saved_path = Path(written)
        note = "; ".join(str(n) for n in notes)
        where = text if text else shown_path(written)
        self.save_text = f"Saved {where}" + (f" ({note})" if note else "")
        return self.saved_path

    # ------------------------------------------------------------------ post-crash phase
    def recompute(self, rec: reconstruct.Reconstruction) -> None:
        """The post-crash phase of the reconstruction in force ``rec`` and its rest error."""
        self.post = self.rest_errors = None
        self.post_error = ""
        try:
            self.post = reconstruct.post_crash(rec, record=True)
        except Exception as exc:  # noqa: BLE001
            self.post_error = f"Post-crash phase failed: {error_text(exc)}"
            return
        if self.recorded is not None:
            self.rest_errors = reconstruct.rest_error(self.post.rest, self.recorded)


def default_save_path(case_path: Path | None) -> Path:
    """A case file name next to the opened case that does not exist yet
    (``NAME_reconstruction.toml``, then ``NAME_reconstruction_2.toml`` ...)."""
    base = case_path if case_path is not None else Path.cwd() / "case.toml"
    suffix = base.suffix if base.suffix in (".toml", ".json") else ".toml"
    stem = base.stem
    for k in range(1, 10_000):
        name = f"{stem}_reconstruction{'' if k == 1 else f'_{k}'}{suffix}"
        candidate = base.parent / name
        if not candidate.exists():
            return candidate
    raise FileExistsError(f"{base.parent}: no free file name for {stem}_reconstruction")


# ---------------------------------------------------------------------------------- readouts
def run_out_path(ed: Editor, i: int, max_points: int = 400) -> np.ndarray:
    """Vehicle ``i``'s CoG path [m] from the configuration to rest, (N, 2), at most
    ``max_points`` points (every k-th recorded step, always the first and last)."""
    post = ed.post
    if post is None or post.runout.pose is None:
        return np.zeros((0, 2))
    xy = np.asarray(post.runout.pose[:, i, :2], dtype=float)
    if len(xy) > max_points:
        idx = np.unique(np.r_[np.linspace(0, len(xy) - 1, max_points).astype(int), len(xy) - 1])
        xy = xy[idx]
    return xy


def rest_outline(ed: Editor, i: int) -> np.ndarray | None:
    """Vehicle ``i``'s outline (4, 2) at its simulated rest pose (None without a run-out)."""
    if ed.post is None:
        return None
    x, y, h = (float(a) for a in ed.post.rest[i])
    return ed.vehicles[i].vehicle.outline(x, y, h)


def recorded_outline(ed: Editor, i: int) -> np.ndarray | None:
    """Vehicle ``i``'s outline (4, 2) at its recorded rest pose (None if none)."""
    rec = ed.recorded
    if rec is None or not np.all(np.isfinite(rec[i])):
        return None
    return ed.vehicles[i].vehicle.outline(float(rec[i, 0]), float(rec[i, 1]), float(rec[i, 2]))


def secondary_impacts(ed: Editor) -> list[tuple[float, tuple[float, float], str]]:
    """``(t [s], POI [m], kind)`` of every secondary impact of the post-crash phase."""
    if ed.post is None:
        return []
    return [
        (float(im.t), (float(im.poi[0]), float(im.poi[1])), str(im.kind))
        for im in ed.post.runout.impacts
    ]


def fit_line(result: reconstruct.FitResult, unit: str = "km/h") -> str:
    """One line about a fit: what was fitted to which value, the rest error per vehicle left,
    whether the solver converged and how many post-crash runs it took."""
    parts = []
    for name, value in result.fitted.items():
        if name in ("speed1", "speed2"):
            parts.append(f"speed {name[-1]} = {speed_text(float(value), unit)}")
        elif name == "plane":
            parts.append(f"plane = {float(deg(float(value))):.1f} deg")
        elif name == "poi":
            parts.append(f"POI = ({float(value[0]):.2f}, {float(value[1]):.2f}) m")
        else:
            parts.append(f"{name} = {float(value):.3g}")
    errs = ", ".join(
        f"{k}: {m:.2f} m, {d:.1f} deg"
        for k, (m, d) in enumerate(zip(result.rest_error_m, result.rest_error_deg, strict=True), 1)
        if math.isfinite(m)
    )
    conv = result.verdict()
    weak = [n for n, ok in result.identifiable.items() if not ok]
    if weak:
        conv += f"; not identifiable: {', '.join(weak)}"
    return (
        f"Fitted {', '.join(parts)}; rest error {errs or '-'} "
        f"({conv}, {result.starts} starts, {result.evaluations} evaluations)"
    )


def fit_text(ed: Editor, unit: str) -> str:
    """What the panel says about the last fit, speeds in ``unit``."""
    if ed.fit_status == "fitted" and ed.fit_result is not None:
        return fit_line(ed.fit_result, unit)
    if ed.fit_status == "undone":
        return f"Fit undone ({fit_line(ed.fit_undone, unit)})" if ed.fit_undone else "Fit undone"
    return ed.fit_status


def _pose_text(x: float, y: float, h: float) -> str:
    return f"({x:.2f}, {y:.2f}) m, heading {float(deg(wrap_angle(h))):.1f} deg"


def editor_readouts(ed: Editor, unit: str) -> dict[str, str]:
    """The configuration in force, the post-crash phase and the rest error, keyed ``name_1``,
    ``mass_1``, ``speed_1``, ``direction_1``, ``yaw_inertia_1``, ``pose_1``, ``case_1``,
    ``rest_1``, ``recorded_1``, ``rest_error_1`` (and ``_2``), ``postcrash``, ``secondary``,
    ``fit``, ``save``; speeds in ``unit``."""
    out: dict[str, str] = {}
    rec0 = ed.loaded
    for i in range(2):
        k = i + 1
        v = ed.vehicles[i]
        out[f"name_{k}"] = v.name
        out[f"mass_{k}"] = f"{v.mass:.0f} kg"
        out[f"yaw_inertia_{k}"] = f"{v.yaw_inertia:.0f} kg m^2"
        speed = math.hypot(*v.velocity)
        direction = (
            float(deg(v.heading)) if speed == 0.0 else heading_deg(v.velocity[0], v.velocity[1])
        )
        out[f"speed_{k}"] = speed_text(speed, unit)
        out[f"direction_{k}"] = f"{direction:.1f} deg"
        out[f"pose_{k}"] = (
            f"({v.position[0]:.2f}, {v.position[1]:.2f}) m, heading {deg(v.heading):.1f} deg"
        )
        out[f"case_{k}"] = (
            f"{rec0.vehicles[i].mass:.0f} kg, {speed_text(rec0.speed(i), unit)} at "
            f"{float(deg(rec0.direction(i))):.1f} deg"
        )
    post = ed.post
    if post is None:
        out["postcrash"] = "No post-crash phase: " + (ed.post_error or "run-out unavailable")
    else:
        ro = post.runout
        out["postcrash"] = f"Run-out from {ro.t0:.2f} s to {ro.t_end:.2f} s"
        for i in range(2):
            where = _pose_text(*(float(a) for a in ro.rest[i]))
            out[f"rest_{i + 1}"] = (
                f"at rest at {where} after {ro.rest_time[i] - ro.t0:.2f} s"
                if ro.at_rest[i]
                else f"still moving at the end of the run-out, at {where}"
            )
        hits = secondary_impacts(ed)
        out["secondary"] = (
            "; ".join(
                f"{kind} at {t - ro.t0:.2f} s, POI ({p[0]:.2f}, {p[1]:.2f}) m"
                for t, p, kind in hits
            )
            or "none"
        )
    recorded = ed.recorded
    for i in range(2):
        k = i + 1
        if recorded is None or not np.all(np.isfinite(recorded[i])):
            out[f"recorded_{k}"] = "-"
            out[f"rest_error_{k}"] = "no recorded rest"
            continue
        out[f"recorded_{k}"] = _pose_text(*(float(a) for a in recorded[i]))
        if ed.rest_errors is None:
            out[f"rest_error_{k}"] = "-"
        else:
            dist, dh = ed.rest_errors
            out[f"rest_error_{k}"] = f"{float(dist[i]):.2f} m, {float(dh[i]):.1f} deg"
    out["fit"] = fit_text(ed, unit)
    out["save"] = ed.save_text
    return out
