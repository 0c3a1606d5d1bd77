"""Unit conversions and physical constants: the one place they live.

Inside crashviz everything is SI (m, s, kg, rad, m/s). km/h, mph and degrees appear only at the
edges (GUI, reports, CLI flags named ``*_kmh`` / ``*_deg``) and are converted with these helpers.
"""

from __future__ import annotations

import math

import numpy as np

G = 9.80665
"""Standard gravity [m/s^2] (CGPM 1901)."""

KMH = 1.0 / 3.6
"""One km/h in m/s."""

MPH = 0.44704
"""One mile per hour in m/s (exact, international mile)."""

# US customary units of published crash tests (crashviz.analysis.validation reads them; exact definitions
# of the international yard and pound, 1959, and the standard acceleration of gravity):
FT = 0.3048
"""One foot in m (exact)."""

INCH = 0.0254
"""One inch in m (exact)."""

LB = 0.45359237
"""One pound (mass) in kg (exact); a weight in pounds-force is this mass in pounds."""

LBF = LB * G
"""One pound-force in N (the weight of one pound under standard gravity, exact)."""

SLUG_FT2 = LBF / FT * FT * FT
"""One slug ft^2 (yaw inertia; slug = lbf s^2 / ft) in kg m^2."""


def kmh_to_ms(v_kmh):
    """km/h -> m/s (works on floats and numpy arrays)."""
    return v_kmh * KMH


def ms_to_kmh(v_ms):
    """m/s -> km/h (works on floats and numpy arrays)."""
    return v_ms / KMH


def ms_to_mph(v_ms):
    """m/s -> mph (works on floats and numpy arrays)."""
    return v_ms / MPH


def deg(rad):
    """Radians -> degrees."""
    return rad * (180.0 / math.pi)


def rad(degrees):
    """Degrees -> radians."""
    return degrees * (math.pi / 180.0)


def wrap_angle(a):
    """Wrap an angle [rad] to (-pi, pi] (floats and numpy arrays)."""
    w = np.remainder(np.asarray(a, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    w = np.where(w == -math.pi, math.pi, w)
    return float(w) if np.ndim(w) == 0 else w
