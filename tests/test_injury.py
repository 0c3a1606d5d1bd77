from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from crashviz.core.units import MPH, kmh_to_ms
from crashviz.model.injury import CURVES, classify_impact, expected_casualties


def test_stated_50_kmh_risks_of_the_published_curves():
    # The coefficients' transcription (from Wang, DOT HS 813 219, and Malliaris et al., SAE
    # 970393) states: at 50 km/h delta-v the curves give MAIS3+ risks from about 0.13 (NHTSA
    # all) to 0.52 (Malliaris Zero).
    dv = kmh_to_ms(50.0)
    assert round(CURVES["nhtsa_all"].risk(dv), 2) == 0.13
    assert round(CURVES["malliaris_zero"].risk(dv), 2) == 0.52


def test_risk_matches_logistic_written_out_in_mph():
    # 30 mph is exactly 30 * 0.44704 m/s; the logit is b0 + 30 b1 in the published unit.
    for curve in CURVES.values():
        z = curve.b0 + curve.b1 * 30.0
        assert math.isclose(curve.risk(30.0 * MPH), 1.0 / (1.0 + math.exp(-z)), rel_tol=1e-12)


def test_malliaris_one_side_and_rear_terms():
    c = CURVES["malliaris_one"]
    dv = 20.0 * MPH
    z = -5.820 + 0.202 * 20.0
    assert math.isclose(c.risk(dv, "frontal"), 1 / (1 + math.exp(-z)), rel_tol=1e-12)
    assert math.isclose(c.risk(dv, "side"), 1 / (1 + math.exp(-(z + 0.556))), rel_tol=1e-12)
    assert math.isclose(c.risk(dv, "rear"), 1 / (1 + math.exp(-(z - 2.170))), rel_tol=1e-12)
    # curves without covariates ignore the impact type
    n = CURVES["nhtsa_all"]
    assert n.risk(dv, "side") == n.risk(dv, "frontal")


@given(st.floats(0.0, 80.0), st.floats(0.0, 80.0))
def test_risk_is_monotone_in_delta_v_and_a_probability(a, b):
    lo, hi = sorted((a, b))
    for curve in CURVES.values():
        p_lo, p_hi = curve.risk(lo), curve.risk(hi)
        assert 0.0 <= p_lo <= p_hi <= 1.0


def test_avoided_vehicle_has_zero_risk_and_casualties_add_up():
    dv = np.array([kmh_to_ms(50.0), np.nan, kmh_to_ms(50.0)])
    out = expected_casualties(dv, curves=("nhtsa_all", "malliaris_zero"))
    assert math.isclose(out["nhtsa_all"], 2 * CURVES["nhtsa_all"].risk(kmh_to_ms(50.0)))
    assert math.isclose(out["malliaris_zero"], 2 * CURVES["malliaris_zero"].risk(kmh_to_ms(50.0)))


def test_extreme_delta_v_stays_finite():
    assert CURVES["nhtsa_all"].risk(1e6) == 1.0
    assert CURVES["nhtsa_all"].risk(-1e6) == 0.0


def test_classify_impact_sectors():
    got = classify_impact([0.0, 30.0, -44.0, 90.0, -100.0, 150.0, -170.0, 180.0, 400.0])
    assert list(got) == [
        "frontal",
        "frontal",
        "frontal",
        "side",
        "side",
        "rear",
        "rear",
        "rear",
        "frontal",
    ]
