"""Studies that say what they measure: closest approach and the clearance margin, POI uncertainty
over the overlap, accident-level bootstrap intervals, per-accident counts, and the library's
manual POIs labelled as the synthetic perturbations they are."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from crashviz.analysis.study import build_summary
from crashviz.analysis.study.metrics import (
    Situation,
    bootstrap_ci95,
    effectivity,
    pair_situations,
    per_accident,
)
from crashviz.analysis.study.uncertainty import (
    case_uncertainty,
    poi_uncertainty,
    uniform_in_polygon,
)
from crashviz.case.tools import collision_outlines, load_case, load_cases
from crashviz.core.resources import library_dir
from crashviz.core.units import ms_to_kmh
from crashviz.model.contact import geometric_contact, outline_distance_batch
from crashviz.model.vehicle import outline_world
from crashviz.sim.simulate import simulate

# ----------------------------------------------------------------------------- closest approach

rects = st.tuples(
    st.floats(2.0, 5.0),  # length
    st.floats(1.4, 2.0),  # width
    st.floats(-6.0, 6.0),
    st.floats(-6.0, 6.0),
    st.floats(-math.pi, math.pi),
)


@given(rects, rects)
def test_outline_distance_is_shapelys_distance(a, b):
    oa = outline_world(a[0], a[1], 0.5 * a[0], a[2], a[3], a[4])
    ob = outline_world(b[0], b[1], 0.5 * b[0], b[2], b[3], b[4])
    d = float(outline_distance_batch(oa[None], ob[None])[0])
    expect = shapely.Polygon(oa).distance(shapely.Polygon(ob))
    assert d == pytest.approx(expect, abs=1e-9)


def _library_case(prefix: str):
    return load_case(next(library_dir().glob(f"{prefix}*.toml")))


def test_an_avoided_run_reports_its_closest_approach_which_no_frame_undercuts():
    # case 13 with the CMS in vehicle 1: avoided, with millimetres to spare (the example)
    case = _library_case("13_")
    res = simulate(case, "cms-1")
    assert not res.collision and res.clearance is not None
    d, t = res.clearance
    assert 0.0 < d < 0.05
    # the reported gap is the true gap between the outlines at the reported time (shapely)
    traj = res.trajectory
    assert traj is not None
    arr = traj.arrays()
    times = np.asarray(arr["t"])
    poses = np.asarray(arr["pose"])  # (N, 2, 3)
    gaps = []
    for k in range(len(times)):
        o = [
            outline_world(v.length, v.width, v.cog_to_front, *poses[k, i])
            for i, v in enumerate(case.vehicles)
        ]
        gaps.append(shapely.Polygon(o[0]).distance(shapely.Polygon(o[1])))
    assert min(gaps) >= d - 1e-9  # no recorded frame comes closer than the reported minimum
    assert min(gaps) - d < 0.02  # and the refinement only improves on the frames a little
    assert times[0] - 1e-9 <= t <= times[-1] + 1e-9
    assert res.to_dict()["min_clearance"] == {"distance": d, "time": t}
    assert simulate(case, "baseline").clearance is None  # a collision has no clearance


# ------------------------------------------------------------------------------ clearance margin


def _sit(case_id, system, hit, dv=(10.0, 10.0), clearance=float("nan"), near=False):
    return Situation(
        variant="nominal",
        case_id=case_id,
        family="tap",
        system=system,
        baseline_collision=True,
        collision=hit,
        sliding=False,
        separating=False,
        baseline_dv=(10.0, 10.0),
        dv=dv if hit else (0.0, 0.0),
        baseline_pdof=(0.0, 0.0),
        pdof=(0.0, 0.0),
        clearance=clearance,
        near_miss=near,
    )


def _rows(clearance: float):
    base = {"variant": "nominal", "case_id": "a", "family": "tap", "error": None}
    return [
        {**base, "system": "baseline", "collision": True, "delta_v_1": 10.0, "delta_v_2": 8.0},
        {**base, "system": "cms-1", "collision": False, "min_clearance_m": clearance},
        {**base, "system": "cms-2", "collision": True, "delta_v_1": 4.0, "delta_v_2": 2.0},
    ]


def test_a_run_closer_than_the_margin_counts_as_a_collision_with_no_delta_v():
    rows = _rows(0.01)
    plain = effectivity(pair_situations(rows))
    strict = effectivity(pair_situations(rows, clearance_margin=0.05), clearance_margin=0.05)
    assert (plain.avoided, plain.near_miss_remaining) == (1, 0)
    assert (strict.avoided, strict.remaining, strict.near_miss_remaining) == (0, 2, 1)
    # incl. avoided: a near miss adds 0 like an avoided run; excl. avoided it now counts as 0
    m_plain, m_strict = plain.mean_delta_v_kmh, strict.mean_delta_v_kmh
    assert m_strict["system_incl_avoided"] == pytest.approx(m_plain["system_incl_avoided"])
    assert m_strict["system_excl_avoided"] == pytest.approx(ms_to_kmh(3.0) / 2)
    # a run farther than the margin stays avoided; a run without the column is never a near miss
    assert effectivity(pair_situations(_rows(0.2), clearance_margin=0.05)).avoided == 1
    no_col = [{k: v for k, v in r.items() if k != "min_clearance_m"} for r in rows]
    assert effectivity(pair_situations(no_col, clearance_margin=0.05)).avoided == 1


def test_the_clearance_margin_flag_is_checked():
    out = subprocess.run(
        [sys.executable, "-m", "crashviz", "study", "--library", "--out", "/nonexistent/x",
         "--clearance-margin", "-1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2 and "--clearance-margin" in out.stderr


# ----------------------------------------------------------------------------- per accident


def test_per_accident_counts_either_and_both():
    sits = [
        _sit("a", "cms-1", False), _sit("a", "cms-2", False),  # both avoid
        _sit("b", "cms-1", False), _sit("b", "cms-2", True),   # only v1's
        _sit("c", "cms-1", True), _sit("c", "cms-2", False),   # only v2's
        _sit("d", "cms-1", True), _sit("d", "cms-2", True),    # neither
        _sit("e", "cms-1", False, near=True), _sit("e", "cms-2", True),  # a near miss: neither
    ]  # fmt: skip
    a = per_accident(sits)
    assert a["accidents"] == 5
    assert a["avoided_by"] == {"cms-1": 2, "cms-2": 2}
    assert (a["avoided_by_either"], a["avoided_by_both"], a["avoided_by_none"]) == (3, 1, 2)


# ----------------------------------------------------------------------------- bootstrap


def test_bootstrap_of_identical_accidents_collapses_to_the_point_value():
    sits = [_sit(f"c{k}", "cms-1", True, dv=(4.0, 6.0)) for k in range(12)]
    ci = bootstrap_ci95(sits, resamples=300, seed=1)
    e = effectivity(sits)
    assert ci["avoided_share"] == [0.0, 0.0]
    lo, hi = ci["mean_delta_v_kmh_system_incl_avoided"]
    assert lo == pytest.approx(e.mean_delta_v_kmh["system_incl_avoided"])
    assert hi == pytest.approx(lo)
    assert ci["reduction_pct"] == pytest.approx([e.reduction_pct] * 2)


def test_bootstrap_interval_of_a_share_has_the_binomial_width():
    # K accidents, one situation each, a share p avoided: the bootstrap standard error of the
    # share is sqrt(p (1 - p) / K), so the 95 % interval spans about 2 x 1.96 of it
    k, p = 400, 0.3
    sits = [_sit(f"c{j}", "cms-1", j >= p * k) for j in range(k)]
    ci = bootstrap_ci95(sits, resamples=4000, seed=3)
    lo, hi = ci["avoided_share"]
    se = math.sqrt(p * (1 - p) / k)
    assert lo < p < hi
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)


def test_bootstrap_resamples_accidents_not_situations():
    # two situations per accident that always agree: resampling accidents (K = 50) gives the
    # width of 50 draws, not of 100 independent ones
    k, p = 50, 0.5
    sits = [_sit(f"c{j}", s, j >= p * k) for j in range(k) for s in ("cms-1", "cms-2")]
    lo, hi = bootstrap_ci95(sits, resamples=4000, seed=5)["avoided_share"]
    se_acc = math.sqrt(p * (1 - p) / k)
    assert hi - lo == pytest.approx(2 * 1.96 * se_acc, rel=0.2)


# --------------------------------------------------------------------------- POI uncertainty


def test_uniform_points_fill_the_polygon_evenly():
    poly = np.array([[0.0, 0.0], [3.0, 0.0], [4.0, 1.0], [1.0, 2.5], [-0.5, 1.0]])
    n = 20000
    pts = uniform_in_polygon(poly, n, np.random.default_rng(7))
    shape = shapely.Polygon(poly)
    assert shapely.contains_xy(shape.buffer(1e-9), pts[:, 0], pts[:, 1]).all()
    c = shape.centroid
    # the sample mean of a uniform distribution is the centroid, within a few standard errors
    spread = np.std(pts, axis=0) / math.sqrt(n)
    assert abs(pts[:, 0].mean() - c.x) < 5 * spread[0]
    assert abs(pts[:, 1].mean() - c.y) < 5 * spread[1]
    # equal areas get equal shares: the half-plane x < centroid-area-bisector is about half
    left = shapely.Polygon(poly).intersection(shapely.box(-10, -10, c.x, 10)).area / shape.area
    assert np.mean(pts[:, 0] < c.x) == pytest.approx(left, abs=0.02)


def test_poi_uncertainty_of_a_case_is_seeded_ordered_and_consistent():
    case = _library_case("15_")
    a = case_uncertainty(case, samples=400, seed=0)
    assert a == case_uncertainty(case, samples=400, seed=0)
    assert a != case_uncertainty(case, samples=400, seed=1)
    for i in (0, 1):
        assert a["p05_kmh"][i] <= a["median_kmh"][i] <= a["p95_kmh"][i]
        assert a["width_kmh"][i] == pytest.approx(a["p95_kmh"][i] - a["p05_kmh"][i])
    assert 0.0 <= a["type_changed_share"] <= 1.0
    geo = geometric_contact(*collision_outlines(case))
    assert a["overlap_area_m2"] == pytest.approx(geo.overlap_area)


def test_poi_uncertainty_summary_aggregates_its_cases():
    cases = load_cases()[:6]
    u = poi_uncertainty(cases, samples=200)
    assert set(u) >= {"full", "sliding", "per_case", "method"}
    # a case's numbers do not depend on which other cases are in the study
    assert u["per_case"][3] == case_uncertainty(cases[3], samples=200)
    for kind in ("full", "sliding"):
        sel = [p for p in u["per_case"] if p["impact"] == kind]
        widths = [w for p in sel for w in p["width_kmh"]]
        assert u[kind]["cases"] == len(sel)
        if widths:
            assert u[kind]["mean_width_kmh"] == pytest.approx(np.mean(widths))
            assert u[kind]["max_width_kmh"] == pytest.approx(max(widths))


def test_summary_has_the_contract_keys():
    rows = _rows(0.3)
    cases = [_library_case("15_")]
    s = build_summary(rows, cases, poi_samples=50, bootstrap=100)
    ci = s["effectivity"]["ci95"]
    for key in ("avoided_share", "mean_delta_v_kmh_system_incl_avoided", "reduction_pct"):
        assert len(ci[key]) == 2 and ci[key][0] <= ci[key][1]
    assert set(s["poi_uncertainty"]) >= {"full", "sliding", "per_case"}
    assert s["clearance"]["avoided"][0]["min_clearance_m"] == pytest.approx(0.3)
    json.dumps(s, allow_nan=False)  # strict JSON


# ------------------------------------------------------------------------------ labelling


def test_every_manual_library_poi_is_labelled_synthetic():
    for case in load_cases():
        if case.collision.contact.rule != "manual":
            continue
        assert case.provenance["contact"].startswith("SYNTHETIC"), case.id
        path = library_dir() / f"{case.id}.toml"
        assert "SYNTHETIC 'manual' POI" in path.read_text(encoding="utf-8"), case.id


def test_no_document_compares_the_perturbed_pois_with_the_papers_fig6():
    from crashviz.core.resources import source_tree

    root = source_tree()
    if root is None:
        pytest.skip("not a source checkout")
    readme = (root / "README.md").read_text(encoding="utf-8")
    assert "| sensitivity, full" not in readme and "| sensitivity, sliding" not in readme
    assert "synthetic" in (root / "cases" / "README.md").read_text(encoding="utf-8").lower()


def test_report_shows_intervals_uncertainty_clearance_and_validation(tmp_path):
    import re

    from crashviz.analysis.report import write_report
    from crashviz.analysis.validation import run_validation

    rows = _rows(0.3)
    cases = [_library_case("15_")]
    summary = build_summary(rows, cases, poi_samples=50, bootstrap=200)
    write_report(tmp_path, summary, rows, cases)
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert (tmp_path / "figures" / "poi_uncertainty.svg").is_file()
    lo, hi = summary["effectivity"]["ci95"]["avoided_share"]
    assert f"{100 * lo:.0f}&ndash;{100 * hi:.0f} %" in page
    section = page[page.index("<h2>Clearance of the avoided situations</h2>") :]
    assert "<td>300</td>" in section.split("</table>")[0]  # 0.3 m, in mm
    assert "<h2>POI uncertainty</h2>" in page
    assert "synthetic perturbations" in page
    # the validation section lists every published test (21 barrier, 4 x 2 vehicles)
    val = page[page.index("<h2>Validation against real crash tests</h2>") :]
    per_test = val.split("<table")[2].split("</table>")[0]
    assert len(re.findall("<tr>", per_test)) == 1 + 21 + 8
    assert len(run_validation()) == 25
