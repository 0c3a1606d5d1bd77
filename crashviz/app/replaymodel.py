"""The replay model: the forward simulation's runs of the open case and the replay cursor.

:class:`ReplayModel` owns one run per system of :mod:`crashviz.sim.systems` (computed on first
use: the explorer does not need them), which run is shown (and which as a ghost), the cursor time
and the playback speed. Its readouts (:func:`replay_readouts`, :func:`replay_table`) are
functions of that state; :mod:`crashviz.app.replay` draws it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crashviz.app.checks import Refused, check_finite, error_text
from crashviz.app.speedunit import speed_text
from crashviz.core.units import deg, wrap_angle
from crashviz.sim import systems
from crashviz.sim.simulate import simulate

SYSTEMS = systems.names()
"""Replay systems (the registry's, :mod:`crashviz.sim.systems`): the original accident and every
system in vehicle 1 or in vehicle 2."""

SYSTEM_LABELS = {
    name: ("Baseline" if not systems.get(name).active else systems.get(name).label)
    for name in SYSTEMS
}


def check_systems(system: str, ghost: str | None = None) -> None:
    """Refuse a system (or ghost) that is not one of :data:`SYSTEMS`."""
    if system not in SYSTEMS or (ghost is not None and ghost not in SYSTEMS):
        raise Refused(f"Unknown system {system!r} / {ghost!r} (known: {', '.join(SYSTEMS)})")


@dataclass
class ReplayModel:
    """The runs (``runs``: system -> :class:`crashviz.sim.simulate.SimResult`, empty until
    :meth:`ensure`), the run replayed (``system``), the one drawn as a ghost, the cursor
    ``time`` [s, case time axis], the playback ``speed`` (1 = real time) and whether it plays."""

    runs: dict[str, Any] = field(default_factory=dict)
    system: str = "baseline"
    ghost: str | None = None
    time: float = 0.0
    speed: float = 1.0
    playing: bool = False

    def ensure(self, case: Any) -> bool:
        """Run the forward simulation of ``case`` for every system once (the cursor then at
        the start); returns whether they were run now (False: they were there)."""
        if self.runs:
            return False
        try:
            runs = {system: simulate(case, system) for system in SYSTEMS}
        except Exception as exc:  # noqa: BLE001
            raise Refused(f"Forward simulation failed: {error_text(exc)}") from exc
        if any(r.trajectory is None for r in runs.values()):
            raise Refused("Forward simulation returned no trajectory to replay")
        self.runs = runs
        self.system, self.ghost, self.speed, self.playing = "baseline", None, 1.0, False
        self.time = self.start()
        return True

    def start(self) -> float:
        return min((float(r.trajectory.t[0]) for r in self.runs.values()), default=0.0)

    def end(self) -> float:
        return max((float(r.trajectory.t[-1]) for r in self.runs.values()), default=0.0)

    def select(self, system: str, ghost: str | None = None) -> None:
        """The run to replay and, optionally, a second one drawn as a ghost."""
        check_systems(system, ghost)
        self.system = system
        self.ghost = None if ghost == system else ghost

    def set_time(self, t: float) -> None:
        """The cursor at ``t`` [s] (clamped to the runs)."""
        check_finite(("Time", t))
        self.time = float(min(max(float(t), self.start()), self.end()))

    def set_speed(self, speed: float) -> None:
        """Playback speed (1 = real time), clamped to 0.05 .. 10."""
        check_finite(("Speed", speed))
        self.speed = float(min(max(float(speed), 0.05), 10.0))

    def advance(self, wall_dt: float) -> bool:
        """Move the cursor by ``wall_dt`` [s] of wall time at the playback speed; returns
        whether the end was reached (playback then stops)."""
        if not self.runs:
            return True
        self.set_time(self.time + wall_dt * self.speed)
        done = self.time >= self.end()
        if done:
            self.playing = False
        return done

    def frame(self, system: str | None = None) -> int:
        """Index of the trajectory frame shown at the cursor for ``system`` (default: primary)."""
        t = self.runs[system or self.system].trajectory.t
        k = int(np.searchsorted(t, self.time + 1e-9, side="right")) - 1
        return min(max(k, 0), len(t) - 1)


# ---------------------------------------------------------------------------------- readouts
def replay_readouts(
    rp: ReplayModel, names: list[str], unit: str, note: Callable[[Any], str] | None = None
) -> dict[str, str]:
    """The replay's text at the cursor: the system, time, speeds, the system's sensor and brake
    state, the outcome (and, from the impact on, its delta-v with ``note(run)``, why it differs
    from the explorer's), the event log so far; every speed in ``unit``. Empty without runs."""
    if not rp.runs:
        return {}
    run = rp.runs[rp.system]
    tr = run.trajectory
    k = rp.frame()
    out: dict[str, str] = {}
    out["system"] = SYSTEM_LABELS[rp.system] + (
        f" (ghost: {SYSTEM_LABELS[rp.ghost]})" if rp.ghost else ""
    )
    out["time"] = f"t = {float(tr.t[k]):.2f} s"
    out["speeds"] = ", ".join(
        f"{names[i]} {speed_text(float(tr.speed[k, i]), unit)}" for i in range(2)
    )
    spec = systems.get(rp.system)
    equipped = spec.vehicle
    if equipped is None:
        out["sensor"] = out["brake"] = ""
        out["cms"] = "No CMS (baseline)"
    else:
        out["sensor"] = _sensor_text(tr, k)
        out["brake"] = _brake_text(run, k, equipped)
        acted = "warned" if spec.trigger_event == "warning" else spec.trigger_event
        trig = "" if run.trigger_time is None else f", {acted} at {run.trigger_time:.2f} s"
        who = spec.family.upper()
        out["cms"] = f"{who} in {names[equipped]}: {out['sensor']}; {out['brake']}{trig}"
    out["dv_note"] = ""
    if not run.collision:
        out["outcome"] = "Collision avoided"
    elif run.time is not None and float(tr.t[k]) >= run.time - 1e-9:
        r = run.impact
        dv = ", ".join(f"{names[i]} {speed_text(r.delta_v_abs[i], unit)}" for i in range(2))
        kind = "sliding" if r.sliding else "full"
        out["outcome"] = (
            f"Impact at {run.time:.2f} s: delta-v {dv} ({kind}, {r.energy_loss / 1000.0:.1f} kJ lost)"
        )
        out["dv_note"] = "" if note is None else note(run)
    else:
        out["outcome"] = f"Impact ahead at {run.time:.2f} s"
    passed = [e for e in run.events if e.t <= float(tr.t[k]) + 1e-9]
    out["events"] = (
        ", ".join(
            f"{e.kind}{'' if e.vehicle is None else ' ' + str(e.vehicle)} {e.t:.2f} s"
            for e in passed
        )
        or "none yet"
    )
    return out


def delta_v_note(
    run: Any, names: list[str], unit: str, reference: Any, poi: tuple[float, float], angle: float
) -> str:
    """Where the replay's delta-v comes from and how it compares with the explorer's
    ``reference`` (the impact at the case's reconstructed configuration, POI ``poi`` [m] and
    plane ``angle`` [rad]): the simulation takes the POI and plane of
    :func:`crashviz.sim.stages.choose_contact` at its own first-contact configuration (first
    contact + the penetration time): the case's recorded ones where that is the case's
    configuration (then it is the explorer's impact), the geometric rule elsewhere; both
    numbers, in ``unit``."""
    if reference is None or run.contact is None:
        return ""
    cp, ca = run.contact.poi, run.contact.contact_plane_angle
    where = (
        ""
        if cp is None or ca is None
        else (f" (POI ({cp[0]:.2f}, {cp[1]:.2f}) m, plane {float(deg(ca)):.1f} deg)")
    )
    sim = ", ".join(f"{names[i]} {speed_text(run.impact.delta_v_abs[i], unit)}" for i in range(2))
    exp = ", ".join(f"{names[i]} {speed_text(reference.delta_v_abs[i], unit)}" for i in range(2))
    source = getattr(run, "contact_source", None)
    if source == "case":
        why = (
            f"from the case's recorded POI and plane{where}: the simulation's collision "
            "poses are the case's configuration, so it is the explorer's impact"
        )
    elif source == "case (carried)":
        why = (
            f"from the case's recorded POI and plane carried with the vehicles to the "
            f"simulation's own first-contact configuration (first contact + penetration "
            f"time){where}"
        )
    else:
        why = (
            f"from the geometric rule at the simulation's own first-contact configuration "
            f"(first contact + penetration time){where}"
        )
    return (
        f"Delta-v of the simulation: {sim}, {why}. "
        f"Explorer (case configuration, POI ({poi[0]:.2f}, {poi[1]:.2f}) m, plane "
        f"{float(deg(wrap_angle(angle))):.1f} deg): {exp}."
    )


def replay_table(rp: ReplayModel, unit: str) -> list[dict[str, str]]:
    """The baseline-vs-system table of the case: one row per replay system with the outcome
    (collision or avoided), the impact speeds and the delta-v per vehicle (in ``unit``; "-"
    when avoided). Empty before the runs exist."""
    rows = []
    for system in SYSTEMS:
        run = rp.runs.get(system)
        if run is None:
            continue
        hit = run.collision and run.impact is not None and run.impact_speeds is not None
        row = {
            "system": system,
            "label": SYSTEM_LABELS[system],
            "outcome": f"collision at {run.time:.2f} s" if run.collision else "avoided",
        }
        for i in range(2):
            row[f"speed_{i + 1}"] = speed_text(run.impact_speeds[i], unit) if hit else "-"
            row[f"delta_v_{i + 1}"] = speed_text(run.impact.delta_v_abs[i], unit) if hit else "-"
        rows.append(row)
    return rows


def _sensor_text(tr: Any, k: int) -> str:
    """What the equipped vehicle's sensor reports at frame ``k``. The TTC the CMS acts on is
    the swept TTC of the true outlines (ground truth), and only for a detected object: before
    detection (or after the object is lost) the system sees no TTC, so the page says so and
    names the ground-truth TTC as such."""
    sf = int(tr.sensor_frame[k])
    if sf < 0:
        return "no sensor scan (from first contact on)"
    ttc = float(tr.ttc[k])
    if bool(tr.detected[sf]):
        if not math.isfinite(ttc):
            return "detected yes, not on collision course (ground truth, from the true states)"
        return f"detected yes, TTC {ttc:.2f} s (ground truth, from the true states)"
    gt = f"ground-truth TTC {ttc:.2f} s" if math.isfinite(ttc) else "not on collision course"
    return f"detected no: the system sees no TTC ({gt})"


def _brake_text(run: Any, k: int, equipped: int) -> str:
    """The system's brake at frame ``k``. The impact frame (the collision configuration) shows
    the brake as simulated up to the impact: the command at first contact (the trajectory's
    brake is NaN from the configuration on, as the system no longer acts after the impact);
    run-out frames name the wheel setting the equipped vehicle runs out with."""
    tr = run.trajectory
    phase = int(tr.phase[k])
    if phase == 0:
        b = float(tr.brake[k])
        return f"braking {b:.1f} m/s^2" if b > 0.0 else "not braking"
    pre = np.flatnonzero(np.asarray(tr.phase) == 0)
    b = float(tr.brake[int(pre[-1])]) if len(pre) else 0.0
    at = f"braking {b:.1f} m/s^2 at the impact" if b > 0.0 else "not braking at the impact"
    if phase == 1 or run.wheels is None:
        return at
    return f"{at}; run-out: {run.wheels[equipped].describe()}"
