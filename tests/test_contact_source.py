"""One impact source (issue 23, item 1): the forward simulation and the reconstruction's
post-crash phase take the first impact's POI and contact plane from one decision
(:func:`crashviz.sim.stages.choose_contact`), so at a case's own configuration they run the same
impact and the same run-out; ``--contact rule`` is the geometric rule; ``case`` carries the
recorded contact rigidly with the vehicles."""

from __future__ import annotations

import json
import math

import msgspec
import numpy as np
import pytest

from crashviz.analysis.reconstruct import from_case, post_crash
from crashviz.analysis.study.simulation import simulate_row
from crashviz.case.tools import case_impact, load_case
from crashviz.cli.main import main
from crashviz.core.resources import library_dir
from crashviz.model.contact import geometric_contact
from crashviz.sim.scenario import case_contact
from crashviz.sim.simulate import SimParams, simulate
from crashviz.sim.stages import HEADING_TOL, POSE_TOL, choose_contact

LIBRARY = sorted(library_dir().glob("*.toml"))
MANUAL = [p for p in LIBRARY if load_case(p).collision.contact.rule == "manual"]
FAST = SimParams(record=False)


def test_the_library_has_manual_contact_cases():
    assert len(MANUAL) == 16


@pytest.mark.parametrize("path", MANUAL, ids=[p.stem for p in MANUAL])
def test_baseline_and_post_crash_apply_the_same_impact_and_run_out(path):
    case = load_case(path)
    sim = simulate(case, "baseline", FAST)
    post = post_crash(from_case(case), record=False)
    assert sim.contact_source == post.contact_source == "case"
    # the same recorded POI and plane ...
    ct = case.collision.contact
    assert tuple(sim.contact.poi) == tuple(ct.poi) == tuple(post.contact.poi)
    assert sim.contact.contact_plane_angle == ct.contact_plane_angle
    # ... the same first impact: the two inputs differ only by how closely the simulation
    # reproduces the stored configuration (first contact to ~4e-11 s)
    np.testing.assert_allclose(sim.impact.delta_v_abs, post.impact.delta_v_abs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(
        sim.impact.delta_v_abs, case_impact(case).delta_v_abs, rtol=0, atol=1e-8
    )
    # ... and the same run-out: wheel settings and rest poses
    assert [w.describe() for w in sim.wheels] == [w.describe() for w in post.wheels]
    np.testing.assert_allclose(sim.rest, post.rest, rtol=0, atol=1e-6)


@pytest.mark.parametrize("path", MANUAL[::5], ids=[p.stem for p in MANUAL[::5]])
def test_contact_rule_is_the_geometric_rule_in_both_paths(path):
    case = load_case(path)
    geo = case_impact(case, rule="geometric")
    sim = simulate(case, "baseline", msgspec.structs.replace(FAST, contact="rule"))
    post = post_crash(from_case(case), record=False, contact="rule")
    assert sim.contact_source == post.contact_source == "rule"
    np.testing.assert_allclose(sim.impact.delta_v_abs, geo.delta_v_abs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(post.impact.delta_v_abs, geo.delta_v_abs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sim.rest, post.rest, rtol=0, atol=1e-6)
    # the recorded contact is not the rule's: the mode matters on these cases
    assert np.max(np.abs(np.subtract(geo.delta_v_abs, case_impact(case).delta_v_abs))) > 1e-3


def test_a_geometric_case_has_only_the_rule():
    case = load_case(library_dir() / "04_tap_slide_geometric.toml")
    geo = case_impact(case, rule="geometric")
    for mode in ("auto", "case", "rule"):
        sim = simulate(case, "baseline", msgspec.structs.replace(FAST, contact=mode))
        assert sim.contact_source == "rule"
        np.testing.assert_allclose(sim.impact.delta_v_abs, geo.delta_v_abs, atol=1e-8)


def _rigid(poses, phi, centre, shift):
    """Both poses turned by phi about ``centre`` and shifted by ``shift``."""
    c, s = math.cos(phi), math.sin(phi)
    out = []
    for x, y, h in poses:
        dx, dy = x - centre[0], y - centre[1]
        out.append((centre[0] + c * dx - s * dy + shift[0],
                    centre[1] + s * dx + c * dy + shift[1], h + phi))  # fmt: skip
    return out


def test_case_mode_carries_the_recorded_contact_rigidly_with_the_vehicles():
    case = load_case(MANUAL[0])
    cc = case_contact(case)
    poi, cpa = cc.poi, cc.contact_plane_angle
    phi, centre, shift = 0.3, (2.0, -1.0), (0.7, 1.9)
    moved = _rigid(cc.poses, phi, centre, shift)
    ch = choose_contact(case.vehicles, moved, cc, "case")
    assert ch.source == "case (carried)"
    # one rigid motion of both vehicles moves the POI by that motion and turns the plane by phi
    (expect,) = _rigid([(poi[0], poi[1], cpa)], phi, centre, shift)
    assert ch.poi == pytest.approx(expect[:2], abs=1e-12)
    assert math.remainder(ch.contact_plane_angle - (cpa + phi), 2 * math.pi) == pytest.approx(
        0.0, abs=1e-12
    )
    # auto at the same poses: the geometric rule there; rule: the same
    rule = geometric_contact(*(v.outline(*p) for v, p in zip(case.vehicles, moved, strict=True)))
    for mode in ("auto", "rule"):
        ch = choose_contact(case.vehicles, moved, cc, mode)
        assert ch.source == "rule" and ch.poi == pytest.approx(rule.poi, abs=1e-12)


def test_auto_decides_by_the_pose_tolerance():
    case = load_case(MANUAL[0])
    cc = case_contact(case)
    (x1, y1, h1), p2 = cc.poses
    inside = [(x1 + 0.5 * POSE_TOL, y1, h1 + 0.5 * HEADING_TOL), p2]
    assert choose_contact(case.vehicles, inside, cc, "auto").source == "case"
    for outside in ([(x1 + 2 * POSE_TOL, y1, h1), p2], [(x1, y1, h1 + 2 * HEADING_TOL), p2]):
        assert choose_contact(case.vehicles, outside, cc, "auto").source == "rule"
    # a pose edit in the reconstruction leaves the case's configuration too
    rec = from_case(case).with_pose(0, x1 + 0.1, y1, h1)
    assert post_crash(rec, record=False).contact_source == "rule"
    assert post_crash(rec, record=False, contact="case").contact_source == "case (carried)"
    # an edited POI wins over every mode
    rec = from_case(case).with_contact((cc.poi[0] + 0.2, cc.poi[1]), cc.contact_plane_angle)
    assert post_crash(rec, record=False, contact="rule").contact_source == "edited"


def test_a_system_that_changes_the_crash_gets_the_rule_in_auto():
    case = load_case(library_dir() / "15_scp_farside_obstructed_slide_manual.toml")
    r = simulate(case, "cms-2")  # braking vehicle 2 moves the collision
    assert r.collision and r.contact_source == "rule"
    tr = r.trajectory
    pose = tr.pose[int(np.flatnonzero(tr.phase == 1)[0])]  # the collision configuration
    rule = geometric_contact(*(case.vehicles[i].outline(*pose[i]) for i in range(2)))
    assert tuple(r.contact.poi) == pytest.approx(tuple(rule.poi), abs=1e-12)
    c = msgspec.structs.replace(FAST, contact="case")
    carried = simulate(case, "cms-2", c)
    assert carried.contact_source == "case (carried)"
    assert tuple(carried.contact.poi) != pytest.approx(tuple(rule.poi), abs=1e-3)


def test_study_rows_carry_the_contact_source():
    case = load_case(MANUAL[0])
    assert simulate_row(case, "baseline", {})["contact_source"] == "case"
    assert simulate_row(case, "baseline", {"contact": "rule"})["contact_source"] == "rule"


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_simulate_prints_the_contact_source(capsys):
    case = load_case(MANUAL[0])
    geo = case_impact(case, rule="geometric")
    for mode, source, ref in (("auto", "case", case_impact(case)), ("rule", "rule", geo)):
        code, out, err = run_cli(capsys, "simulate", str(MANUAL[0]), "--contact", mode, "--json")
        assert code == 0, err
        d = json.loads(out)
        assert d["impact"]["contact_source"] == source
        assert d["impacts"][0]["contact_source"] == source
        dv = [v["delta_v_abs"] for v in d["impact"]["vehicles"]]
        assert dv == pytest.approx(list(ref.delta_v_abs), abs=1e-8)
    code, out, err = run_cli(capsys, "simulate", str(MANUAL[0]), "--contact", "rule")
    assert code == 0 and "POI and contact plane from the geometric rule" in out
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(MANUAL[0]), "--contact", "sometimes"])
    assert exc.value.code == 2 and "--contact" in capsys.readouterr().err
