"""Injury-risk curves: probability of a MAIS3+ injury as a function of delta-v.

Every curve is a logistic model ``P = 1 / (1 + exp(-(b0 + b1 * dv + covariates)))`` with ``dv`` in
the unit the coefficients were published in (all curves here: mph). Inputs are delta-v in m/s (SI,
as everywhere in crashviz); the conversion happens here and only here, through
:func:`crashviz.core.units.ms_to_mph`.

Sources of the coefficients (transcribed from public code that quotes the reports; consult the
reports before publishing):

* J.-S. Wang, "MAIS(05/08) Injury Probability Curves as Functions of Delta V", NHTSA report
  DOT HS 813 219 (2022): Table A-3 (all crashes), Table A-6 (frontal), Table A-9 (rear-end).
  The report has no side-impact curve.
* M. Malliaris, K. Digges, J. DeBlois, "Relationships Between Crash Casualties and Crash
  Attributes", SAE 970393 (1997): model "Zero" (delta-v only) and model "One" (delta-v plus a side
  and a rear indicator).

Junction crashes are mostly side impacts, for which only Malliaris "One" has a term, so the study
reports expected casualties under several curves rather than pretending one is right.

Casualty convention (documented in docs/study.md): one occupant per vehicle, the risk of a
vehicle that does not collide (an avoided situation) is 0 -- not ``P(dv = 0)``, which is a
property of the regression's intercept and not of a crash that did not happen.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from crashviz.core.units import ms_to_mph

ImpactType = Literal["frontal", "side", "rear"]
IMPACT_TYPES: tuple[str, ...] = ("frontal", "side", "rear")


@dataclass(frozen=True)
class InjuryCurve:
    """One published logistic MAIS3+ risk curve.

    ``b0`` is dimensionless, ``b1`` is per ``unit`` of delta-v (only ``"mph"`` occurs in the
    published curves used here). ``side`` and ``rear`` are additive logit terms applied when the
    vehicle's impact is classified as a side or rear impact (0 for curves without covariates).
    """

    key: str
    label: str
    b0: float
    b1: float
    unit: Literal["mph"]
    source: str
    side: float = 0.0
    rear: float = 0.0

    def logit(self, delta_v_ms, impact_type=None) -> np.ndarray:
        """Linear predictor for delta-v [m/s] (array) and optional impact types (array of str)."""
        dv = ms_to_mph(np.asarray(delta_v_ms, dtype=float))
        z = self.b0 + self.b1 * dv
        if impact_type is not None and (self.side or self.rear):
            kind = np.asarray(impact_type)
            z = (
                z
                + np.where(kind == "side", self.side, 0.0)
                + np.where(kind == "rear", self.rear, 0.0)
            )
        return z

    def risk(self, delta_v_ms, impact_type=None) -> np.ndarray | float:
        """P(MAIS3+) for delta-v [m/s]; NaN delta-v (no collision) gives risk 0."""
        dv = np.asarray(delta_v_ms, dtype=float)
        z = self.logit(np.nan_to_num(dv, nan=0.0), impact_type)
        # 1/(1+exp(-z)) written to stay finite for large |z|
        p = np.where(
            z >= 0,
            1.0 / (1.0 + np.exp(-np.abs(z))),
            np.exp(-np.abs(z)) / (1.0 + np.exp(-np.abs(z))),
        )
        p = np.where(np.isnan(dv), 0.0, p)
        return float(p) if p.ndim == 0 else p


_NHTSA = "Wang, NHTSA report DOT HS 813 219 (2022)"
_MALLIARIS = "Malliaris, Digges, DeBlois, SAE 970393 (1997)"

CURVES: Mapping[str, InjuryCurve] = {
    c.key: c
    for c in (
        InjuryCurve(
            "nhtsa_all", "NHTSA, all crashes", -6.9540, 0.1637, "mph", f"{_NHTSA}, Table A-3"
        ),
        InjuryCurve(
            "nhtsa_frontal",
            "NHTSA, frontal crashes",
            -6.9774,
            0.1620,
            "mph",
            f"{_NHTSA}, Table A-6",
        ),
        InjuryCurve(
            "nhtsa_rear", "NHTSA, rear-end crashes", -8.0329, 0.1793, "mph", f"{_NHTSA}, Table A-9"
        ),
        InjuryCurve("malliaris_zero", 'Malliaris "Zero"', -5.450, 0.178, "mph", _MALLIARIS),
        InjuryCurve(
            "malliaris_one",
            'Malliaris "One" (side/rear terms)',
            -5.820,
            0.202,
            "mph",
            _MALLIARIS,
            side=0.556,
            rear=-2.170,
        ),
    )
}
"""The published curves listed in the module docstring, keyed by a short identifier."""

DEFAULT_CURVES: tuple[str, ...] = ("nhtsa_all", "malliaris_zero", "malliaris_one")
"""Curves reported by the study: the least and most pessimistic delta-v-only curves and the one
curve with a side-impact term (junction crashes are mostly side impacts)."""


def classify_impact(pdof_deg) -> np.ndarray:
    """Impact type of a vehicle from its principal direction of force [deg].

    ``pdof_deg`` is the direction the force comes *from*, in the vehicle frame (ISO 8855, CCW,
    0 = from straight ahead, i.e. a frontal impact). Sectors of 90 deg: |pdof| <= 45 frontal,
    |pdof| >= 135 rear, otherwise side -- the usual clock-sector split (11-1 o'clock frontal,
    5-7 rear). NaN (no collision) classifies as "frontal", which has no covariate; its risk is 0
    anyway.
    """
    a = np.abs((np.asarray(pdof_deg, dtype=float) + 180.0) % 360.0 - 180.0)
    a = np.nan_to_num(a, nan=0.0)
    return np.where(a <= 45.0, "frontal", np.where(a >= 135.0, "rear", "side"))


def expected_casualties(
    delta_v_ms,
    impact_type=None,
    curves: tuple[str, ...] = DEFAULT_CURVES,
) -> dict[str, float]:
    """Expected number of MAIS3+ injured occupants, one occupant per vehicle.

    ``delta_v_ms``: array of vehicle delta-v [m/s] (any shape; NaN = vehicle not in a collision,
    risk 0). ``impact_type``: same shape, "frontal" | "side" | "rear" (only curves with covariates
    use it). Returns ``{curve key: sum of risks}``.
    """
    dv = np.asarray(delta_v_ms, dtype=float)
    out: dict[str, float] = {}
    for key in curves:
        out[key] = float(np.sum(CURVES[key].risk(dv, impact_type)))
    return out
