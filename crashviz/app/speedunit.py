"""The unit every speed readout of the app is shown in (km/h or m/s), chosen by the user.

Speeds are held in m/s everywhere; this module only formats them. Both the explorer and the
replay read :attr:`crashviz.app.state.AppState.speed_unit` and format through :func:`speed_text`,
so one switch changes every speed on screen.
"""

from __future__ import annotations

from crashviz.core.units import ms_to_kmh

SPEED_UNITS = ("km/h", "m/s")
"""The units a speed readout can be shown in; the first is the default."""


def speed_value(v_ms: float, unit: str = "km/h") -> float:
    """A speed [m/s] in ``unit`` (one of :data:`SPEED_UNITS`)."""
    if unit == "km/h":
        return float(ms_to_kmh(v_ms))
    if unit == "m/s":
        return float(v_ms)
    raise ValueError(f"speed unit must be one of {', '.join(SPEED_UNITS)} (got {unit!r})")


def speed_text(v_ms: float, unit: str = "km/h", *, signed: bool = False, digits: int = 1) -> str:
    """A speed [m/s] as text in ``unit``, rounded to ``digits`` decimals for display only
    (no minus sign on a rounded zero), e.g. ``"29.7 km/h"`` or ``"+8.3 m/s"``."""
    v = round(speed_value(v_ms, unit), digits) + 0.0
    return f"{v:+.{digits}f} {unit}" if signed else f"{v:.{digits}f} {unit}"
