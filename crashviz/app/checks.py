"""What a typed value must be before the app takes it, and how a refusal travels.

Every owner of app state (:mod:`crashviz.app.explorer`, :mod:`crashviz.app.editor`,
:mod:`crashviz.app.sensitivity`, :mod:`crashviz.app.replaymodel`) checks the values of its own
actions with these functions and raises :class:`Refused`; the session
(:class:`crashviz.app.state.AppState`) turns it into its message and keeps the state in force,
so a user action never raises.
"""

from __future__ import annotations

import math

from crashviz.core.units import kmh_to_ms

POI_REACH = 1000.0
"""How far [m] the POI may lie from the midpoint of the two CoGs (and a CoG from the POI). A POI
far outside the outlines is allowed (and flagged: it shows what a long lever arm does), but one
beyond a kilometre is a typing slip (``1e9``), not a crash: it is refused with a message."""

LIMITS = {
    "speed": (0.0, float(kmh_to_ms(500.0))),  # [m/s]: 0 .. 500 km/h
    "mass": (0.0, 1.0e5),  # [kg]: > 0 .. 100 t
    "yaw_inertia": (0.0, 1.0e7),  # [kg m^2]: > 0
    "angle": (-3600.0, 3600.0),  # [deg]: any angle, wrapped; ten turns bound a typing slip
    "restitution": (0.0, 1.0),  # plastic .. elastic
    "friction": (0.0, 1.5),  # inter-vehicle friction: 1.5 is beyond any sheet metal on metal
}
"""The range a typed value must lie in (open at 0 for mass and inertia, closed elsewhere); the
*Restitution* and *Friction* sliders span theirs."""


class Refused(ValueError):
    """A user action not taken; the text says why, in the words the page shows."""


def check_finite(*pairs: tuple[str, object]) -> None:
    """Refuse unless every ``(name, value)`` is a finite number."""
    for name, value in pairs:
        try:
            ok = math.isfinite(float(value))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise Refused(f"{name} must be a finite number (got {value!r})")


def check_range(name: str, value: float, lo: float, hi: float) -> None:
    """Refuse unless ``lo <= value <= hi``."""
    if not lo <= float(value) <= hi:
        raise Refused(f"{name} must be between {lo:g} and {hi:g} (got {float(value):g})")


def check_vehicle(i: object) -> None:
    """Refuse a vehicle index other than 0 or 1."""
    if i not in (0, 1):
        raise Refused(f"Vehicle must be 0 or 1 (got {i!r})")


def check_near(names: tuple[str, str], xy: tuple[float, float], centre: tuple[float, float],
               what: str) -> None:  # fmt: skip
    """Refuse a point ``xy`` [m] farther than :data:`POI_REACH` from ``centre`` along x or y
    (``names``: how the page calls its x and y, ``what``: the centre)."""
    for name, value, c in zip(names, xy, centre, strict=True):
        check_range(f"{name} [m] (within {POI_REACH:g} m of {what})", value, c - POI_REACH,
                    c + POI_REACH)  # fmt: skip


def error_text(exc: BaseException) -> str:
    """An exception as one message: its text (its first line when long), or its type's name."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0] if len(text) > 400 else text
