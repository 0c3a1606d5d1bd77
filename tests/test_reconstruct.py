"""The editable reconstruction (edits, post-crash phase, rest error) and saving an edited one as
a new case that passes the full validation."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from crashviz.analysis.reconstruct import (
    case_data,
    fit,
    from_case,
    post_crash,
    recorded_rest,
    rest_error,
    save_case,
)
from crashviz.case.schema import RestPose
from crashviz.case.tools import load_case, validate_file
from crashviz.core.resources import library_dir

DEFAULT = "15_scp_farside_obstructed_slide_manual"
GEOMETRIC_TAP = "01_tap_slide_geometric"  # vehicle 1 turns (yaw rate at first contact)
BRAKING = "20_scp_nearside_full_geometric"  # vehicle 1 brakes at first contact


def library(case_id: str = DEFAULT):
    return load_case(library_dir() / f"{case_id}.toml")


# --------------------------------------------------------------------------------------------
# Reconstruction edits, post-crash phase, rest error
# --------------------------------------------------------------------------------------------


def test_with_speed_keeps_the_direction_and_marks_the_edit():
    rec = from_case(library())
    d = rec.direction(0)
    r = rec.with_speed(0, 20.0)
    assert r.speed(0) == pytest.approx(20.0, rel=1e-12)
    assert r.direction(0) == pytest.approx(d, abs=1e-12)
    assert r.states[1] == rec.states[1] and r.edited == {"speed1"}
    assert rec.edited == frozenset()  # the original is unchanged
    with pytest.raises(ValueError, match="speed of vehicle 1"):
        rec.with_speed(0, -1.0)


def test_with_direction_keeps_the_speed():
    rec = from_case(library())
    r = rec.with_direction(1, rec.direction(1) + 0.2)
    assert r.speed(1) == pytest.approx(rec.speed(1), rel=1e-12)
    assert r.direction(1) == pytest.approx(rec.direction(1) + 0.2)
    assert r.edited == {"direction2"}


def test_post_crash_is_deterministic():
    rec = from_case(library()).with_speed(1, 15.0)
    a = post_crash(rec, record=False)
    b = post_crash(rec, record=False)
    assert np.array_equal(a.rest, b.rest)
    assert np.array_equal(a.impact.velocity_post, b.impact.velocity_post)
    c = post_crash(rec)  # recording the trajectories does not change the result
    assert np.allclose(c.rest, a.rest, atol=1e-12)


def test_rest_error_wraps_headings():
    a = np.array([[0.0, 0.0, math.pi - 0.01], [1.0, 1.0, 0.0]])
    b = np.array([[3.0, 4.0, -math.pi + 0.01], [1.0, 1.0, 2 * math.pi + math.radians(5)]])
    dist, dh = rest_error(a, b)
    assert dist == pytest.approx([5.0, 0.0])
    assert dh == pytest.approx([math.degrees(0.02), 5.0])
    b[1] = np.nan
    dist, dh = rest_error(a, b)
    assert math.isnan(dist[1]) and math.isnan(dh[1])


def test_recorded_rest_reads_the_case():
    case = library()
    assert recorded_rest(case) is None
    cv = msgspec.structs.replace(
        case.collision.vehicles[1], rest=RestPose(position=(1.0, 2.0), heading=0.5)
    )
    col = msgspec.structs.replace(case.collision, vehicles=[case.collision.vehicles[0], cv])
    got = recorded_rest(msgspec.structs.replace(case, collision=col))
    assert got is not None
    assert np.isnan(got[0]).all() and got[1].tolist() == [1.0, 2.0, 0.5]


# --------------------------------------------------------------------------------------------
# Save as a new case
# --------------------------------------------------------------------------------------------


def test_save_mass_and_speed_edit_is_a_valid_case(tmp_path):
    rec = from_case(library())
    edited = rec.with_mass(0, 1650.0).with_speed(0, 1.1 * rec.speed(0))
    path, notes = save_case(edited, tmp_path / "my_edit.toml")
    assert validate_file(path) == []
    saved = load_case(path)
    assert saved.id == "my_edit"
    assert [v.mass for v in saved.vehicles] == [1650.0, rec.vehicles[1].mass]
    vx, vy = saved.collision.vehicles[0].velocity
    assert math.hypot(vx, vy) == pytest.approx(edited.speed(0), rel=1e-6)
    assert saved.collision.contact == rec.case.collision.contact  # manual POI kept
    prov = " ".join(saved.provenance.values())
    assert "mass1 = 1650 kg" in prov and "speed1" in prov and DEFAULT in prov
    assert "straight" in saved.provenance["precrash"]
    assert any("saved configuration" in n and "mm" in n for n in notes)
    assert saved.precrash[1] == rec.case.precrash[1]  # the unedited vehicle keeps its motion
    assert saved.precrash[0] != rec.case.precrash[0]


def test_mass_only_edit_keeps_the_motion_and_configuration(tmp_path):
    rec = from_case(library())
    path, notes = save_case(rec.with_yaw_inertia(1, 2000.0), tmp_path / "inertia.toml")
    saved = load_case(path)
    assert saved.precrash == rec.case.precrash
    assert saved.collision.vehicles == rec.case.collision.vehicles
    assert saved.collision.first_contact_time == rec.case.collision.first_contact_time
    assert saved.vehicles[1].yaw_inertia == 2000.0 and notes == []


def test_save_refuses_to_overwrite(tmp_path):
    rec = from_case(library()).with_mass(0, 1500.0)
    target = tmp_path / "taken.toml"
    target.write_text("keep me")
    with pytest.raises(FileExistsError, match="exists"):
        save_case(rec, target)
    assert target.read_text() == "keep me"
    save_case(rec, target, overwrite=True)
    assert validate_file(target) == []


def test_contact_rule_follows_the_edits():
    rec = from_case(library(GEOMETRIC_TAP))
    data, _ = case_data(rec.with_restitution(0.2))
    assert data["collision"]["contact"] == {"rule": "geometric"}
    assert data["collision"]["restitution"] == 0.2 and data["id"] == f"{GEOMETRIC_TAP}_edited"
    moved = (rec.poi[0] + 0.1, rec.poi[1])
    data, _ = case_data(rec.with_contact(moved, rec.contact_plane_angle))
    ct = data["collision"]["contact"]
    assert ct["rule"] == "manual" and ct["poi"] == list(moved)
    assert ct["contact_plane_angle"] == rec.contact_plane_angle


def test_turning_vehicle_keeps_its_yaw_rate_and_recorded_rest_is_kept(tmp_path):
    case = library(GEOMETRIC_TAP)
    cv = msgspec.structs.replace(
        case.collision.vehicles[0], rest=RestPose(position=(-7.0, -2.0), heading=3.0)
    )
    col = msgspec.structs.replace(case.collision, vehicles=[cv, case.collision.vehicles[1]])
    rec = from_case(msgspec.structs.replace(case, collision=col))
    assert rec.states[0].yaw_rate != 0.0
    path, notes = save_case(rec.with_speed(0, 1.1 * rec.speed(0)), tmp_path / "tap.toml")
    saved = load_case(path)
    s = saved.collision.vehicles[0]
    assert s.yaw_rate == pytest.approx(rec.states[0].yaw_rate, rel=1e-9)
    assert s.rest == cv.rest
    assert [type(seg).__name__ for seg in saved.precrash[0].path.segments] == [
        "LineSegment",
        "ArcSegment",
    ]
    assert not any("sideslip" in n for n in notes)


def test_sideslip_cannot_be_saved_and_says_so(tmp_path):
    rec = from_case(library())
    x, y = rec.states[0].position
    slipped = rec.with_pose(0, x, y, rec.states[0].heading + math.radians(3.0))
    path, notes = save_case(slipped, tmp_path / "slip.toml")
    assert any("sideslip" in n and "3.00 deg" in n for n in notes)
    saved = load_case(path)
    h = saved.collision.vehicles[0].heading
    assert abs(math.degrees(h - rec.states[0].heading)) < 0.1  # follows the path


def test_braking_vehicle_keeps_braked_wheels(tmp_path):
    rec = from_case(library(BRAKING))
    before = post_crash(rec, record=False).wheels[0]
    assert "braked" in before.states
    path, notes = save_case(rec.with_speed(0, 1.05 * rec.speed(0)), tmp_path / "brk.toml")
    saved = load_case(path)
    assert saved.collision.runout is not None
    assert saved.collision.runout[0].wheels == "braked"
    assert post_crash(from_case(saved), record=False).wheels[0] == before
    assert any("braked wheels" in n for n in notes)


def test_a_fit_saves_as_a_case_that_says_it_was_fitted(tmp_path):
    case = library()
    rec = from_case(case)
    target = post_crash(rec.with_speed(1, 0.95 * rec.speed(1)), record=False).rest
    r = fit(rec, target, vary=["speed2"])
    path, _ = save_case(r.reconstruction, tmp_path / "fitted.json", fitted=r.vary)
    assert validate_file(path) == []
    prov = load_case(path).provenance
    assert "fitted to the recorded rest positions" in prov["fitted"] and "edited" not in prov


@pytest.mark.parametrize("case_id", [DEFAULT, GEOMETRIC_TAP, BRAKING])
def test_a_speed_edit_saves_its_configuration_exactly_and_reopens_to_the_same_rest(
    tmp_path, case_id
):
    # issue 26: the configuration recomputed from the rebuilt approaches moved the poses by
    # mm, and a rest pose moves up to 0.3 m per mm of the configuration
    rec = from_case(library(case_id))
    edited = rec.with_speed(0, 1.04 * rec.speed(0)).with_speed(1, 0.97 * rec.speed(1))
    path, notes = save_case(edited, tmp_path / "exact.toml", fitted=["speed1", "speed2"])
    assert validate_file(path) == []
    saved = load_case(path)
    for s, e in zip(saved.collision.vehicles, edited.states, strict=True):
        assert (s.position, s.heading, s.velocity, s.yaw_rate) == (
            e.position,
            e.heading,
            e.velocity,
            e.yaw_rate,
        )
    dist, dh = rest_error(
        post_crash(from_case(saved), record=False).rest, post_crash(edited, record=False).rest
    )
    assert dist.max() <= 1e-3 and dh.max() <= 0.01
    assert any("as edited, exactly" in n for n in notes)
    assert any("ends at the edited rest poses" in n for n in notes)
    c = saved.collision
    assert c.time == pytest.approx(c.first_contact_time + c.penetration_time, abs=1e-9)


def test_a_moved_vehicle_of_a_manual_case_saves_the_contact_the_run_out_applies(tmp_path):
    rec = from_case(library())
    x, y = rec.states[0].position
    moved = rec.with_pose(0, x + 0.2, y, rec.states[0].heading)
    path, notes = save_case(moved, tmp_path / "moved.toml")
    saved = load_case(path)
    # away from the case's configuration the run-out applies the geometric rule: so does the
    # saved case, and it reopens to the same rest
    assert post_crash(moved, record=False).contact.source == "rule"
    assert saved.collision.contact.rule == "geometric"
    dist, _ = rest_error(
        post_crash(from_case(saved), record=False).rest, post_crash(moved, record=False).rest
    )
    assert dist.max() <= 1e-3
    assert any("geometric rule" in n for n in notes)


def test_entered_rest_poses_are_saved_and_named_in_the_provenance(tmp_path):
    rec = from_case(library())
    rest = np.array([[1.5, -8.25, 2.5], [np.nan, np.nan, np.nan]])
    path, _ = save_case(rec.with_mass(0, 1700.0), tmp_path / "rest.toml", rest=rest)
    saved = load_case(path)
    r = saved.collision.vehicles[0].rest
    assert r == RestPose(position=(1.5, -8.25), heading=2.5)
    assert saved.collision.vehicles[1].rest is None
    assert np.array_equal(recorded_rest(saved), rest, equal_nan=True)
    assert "entered in crashviz" in saved.provenance["rest"]
    with pytest.raises(ValueError, match="rest of vehicle 2"):
        case_data(rec, rest=[[1.0, 2.0, 0.0], [1.0, np.inf, 0.0]])
    # without rest= the case's own are kept, and nothing is said about them
    data, _ = case_data(rec.with_mass(0, 1700.0))
    assert "rest" not in data["provenance"]
