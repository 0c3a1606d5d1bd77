"""OpenSCENARIO in and out: every library export validates against the ASAM XSDs and imports
back to the same motion (sampled at 100 Hz against the case's own analytic motion) and collision
configuration; a simulated run exports frame by frame and validates; a scenario written by a
third-party tool (scenariogeneration) imports, validates and simulates; what crashviz cannot
represent exits 2 with one line naming the element and its line."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import msgspec
import numpy as np
import pytest

from crashviz.case.generate import vehicle_ratios
from crashviz.case.schema import Precrash, library_dir
from crashviz.case.tools import complete_case, load_case, load_cases
from crashviz.io.openscenario import (
    export_case,
    export_run,
    import_scenario,
    reference_offset,
    scenario_data,
    schema_file,
    validate_file,
)
from crashviz.sim.simulate import SimParams, simulate
from tests.helpers import run_cli

xosc = pytest.importorskip("scenariogeneration.xosc")

DEFAULT = "15_scp_farside_obstructed_slide_manual"


@pytest.fixture(scope="module")
def library():
    return load_cases()


@pytest.fixture(scope="module")
def exports(library, tmp_path_factory):
    out = tmp_path_factory.mktemp("osc")
    return {case.id: export_case(case, out) for case in library}


# --------------------------------------------------------------------------------------------
# Export: valid by the standard
# --------------------------------------------------------------------------------------------


def test_the_schemas_are_the_asam_ones_from_the_installed_package():
    osc = schema_file("OpenSCENARIO").read_text(encoding="utf-8")
    odr = schema_file("OpenDRIVE").read_text(encoding="utf-8")
    assert "ASAM OpenSCENARIO V1.2.0" in osc
    assert "ASAM OpenDRIVE V1.7.0" in odr
    repo = Path(__file__).resolve().parents[1]
    for tag in ("OpenSCENARIO", "OpenDRIVE"):  # read from the installed package, not a copy here
        assert not schema_file(tag).resolve().is_relative_to(repo)


def test_every_library_export_validates_against_the_asam_xsds(library, exports):
    problems = [p for files in exports.values() for f in files for p in validate_file(f)]
    assert problems == []
    with_road = [c.id for c in library if c.road is not None and c.road.lines]
    assert with_road, "no library case has road lines: the .xodr path would go untested"
    for c in library:
        suffixes = [f.suffix for f in exports[c.id]]
        assert suffixes == ([".xosc", ".xodr"] if c.id in with_road else [".xosc"])


def test_the_validator_rejects_a_broken_file(exports, tmp_path):
    # the judge must be able to fail: a Vehicle without its required BoundingBox
    xosc_file = exports[DEFAULT][0]
    text = re.sub(r"<BoundingBox>.*?</BoundingBox>", "", xosc_file.read_text(), count=1, flags=re.S)
    bad = tmp_path / "bad.xosc"
    bad.write_text(text)
    assert any("BoundingBox" in p for p in validate_file(bad))


def test_export_writes_the_entities_and_the_motion_as_the_standard_says(library, exports):
    case = next(c for c in library if c.id == DEFAULT)
    root = ET.parse(exports[DEFAULT][0]).getroot()
    assert root.find("FileHeader").attrib["revMajor"] == "1"
    assert root.find("FileHeader").attrib["revMinor"] == "2"
    objs = root.findall("Entities/ScenarioObject")
    vehicles = [o.find("Vehicle") for o in objs if o.find("Vehicle") is not None]
    assert len(vehicles) == 2 and len(objs) == 2 + len(case.occluders)
    for v, cv in zip(vehicles, case.vehicles, strict=True):
        dims = v.find("BoundingBox/Dimensions")
        assert float(dims.attrib["length"]) == cv.length
        assert float(v.attrib["mass"]) == cv.mass
        # the reference point is the rear-axle centre (ASAM: RearAxle positionX = 0, >= 0)
        assert float(v.find("Axles/RearAxle").attrib["positionX"]) == 0.0
        assert float(v.find("Axles/FrontAxle").attrib["positionX"]) == cv.wheelbase
    for poly in root.iter("Polyline"):
        verts = poly.findall("Vertex")
        t = np.array([float(v.attrib["time"]) for v in verts])
        assert t[0] == 0.0 and t[-1] == case.collision.time and np.all(np.diff(t) > 0)
        assert np.diff(t).max() <= 0.05 + 1e-9


def _standard_boxes(xosc_file: Path, t_query: float) -> list[np.ndarray]:
    """Each vehicle's bounding box at ``t_query`` as the standard defines it, from the file
    alone: the vertex pose (the reference point, linear between vertices) and BoundingBox
    Center/Dimensions in the entity's frame; corners counter-clockwise from front right."""
    root = ET.parse(xosc_file).getroot()
    boxes = {}
    for obj in root.findall("Entities/ScenarioObject"):
        veh = obj.find("Vehicle")
        if veh is not None:
            c, d = veh.find("BoundingBox/Center"), veh.find("BoundingBox/Dimensions")
            boxes[obj.attrib["name"]] = (float(c.attrib["x"]), float(c.attrib["y"]),
                                         float(d.attrib["length"]), float(d.attrib["width"]))  # fmt: skip
    out = []
    for group in root.iter("ManeuverGroup"):
        name = group.find("Actors/EntityRef").attrib["entityRef"]
        verts = group.findall(".//Polyline/Vertex")
        t = np.array([float(v.attrib["time"]) for v in verts])
        wp = [v.find("Position/WorldPosition").attrib for v in verts]
        x, y, h = (np.interp(t_query, t, [float(p[k]) for p in wp]) for k in ("x", "y", "h"))
        cx, cy, length, width = boxes[name]
        local = np.array([[cx + length / 2, cy - width / 2], [cx + length / 2, cy + width / 2],
                          [cx - length / 2, cy + width / 2], [cx - length / 2, cy - width / 2]])  # fmt: skip
        rot = np.array([[math.cos(h), -math.sin(h)], [math.sin(h), math.cos(h)]])
        out.append(local @ rot.T + [x, y])
    return out


def test_the_exported_boxes_lie_on_crashviz_outlines_at_first_contact(library, exports):
    # a reader that places the box by the standard's reference point (esmini, CARLA) draws it on
    # crashviz's outline: at the collision configuration (a vertex) to the written floats'
    # rounding, and at first contact (between vertices, linear interpolation) within 5 mm
    worst = {"vertex": 0.0, "first contact": 0.0}
    for case in library:
        for what, t in (("vertex", case.collision.time),
                        ("first contact", case.collision.first_contact_time)):  # fmt: skip
            for i, box in enumerate(_standard_boxes(exports[case.id][0], t)):
                x, y, h = (float(a) for a in case.motion(i).pose_at(t))
                outline = np.asarray(case.outline(i, x, y, h))[:4]
                worst[what] = max(worst[what], float(np.abs(box - outline).max()))
    assert worst["vertex"] < 1e-9, worst
    assert worst["first contact"] < 5e-3, worst


# --------------------------------------------------------------------------------------------
# Round trip: export then import reproduces the motion and the collision configuration
# --------------------------------------------------------------------------------------------


def test_round_trip_of_every_library_case(library, exports):
    worst_pos, worst_deg = 0.0, 0.0
    for case in library:
        back = import_scenario(exports[case.id][0])
        t = np.arange(0.0, case.collision.time, 0.01)  # 100 Hz, between the vertices too
        for i in range(2):
            a = np.array(case.motion(i).pose_at(t))
            b = np.array(back.motion(i).pose_at(t))
            worst_pos = max(worst_pos, float(np.hypot(*(a[:2] - b[:2])).max()))
            worst_deg = max(worst_deg, float(np.degrees(np.abs(a[2] - b[2])).max()))
        c, d = case.collision, back.collision
        assert d.first_contact_time == pytest.approx(c.first_contact_time, abs=1e-6), case.id
        assert d.time == pytest.approx(c.time, abs=1e-6), case.id
        for u, w in zip(c.vehicles, d.vehicles, strict=True):
            assert math.dist(u.position, w.position) < 1e-3, case.id
            assert abs(math.degrees(u.heading - w.heading)) < 0.1, case.id
            assert math.dist(u.velocity, w.velocity) < 1e-3, case.id
            assert abs(u.yaw_rate - w.yaw_rate) < 1e-3, case.id
        assert d.contact == c.contact, case.id
        assert (d.restitution, d.friction, d.road_friction) == (
            c.restitution,
            c.friction,
            c.road_friction,
        )
        assert back.vehicles == case.vehicles, case.id
        assert [o.polygon for o in back.occluders] == [o.polygon for o in case.occluders]
        assert back.id == case.id and back.family == case.family
    assert worst_pos < 1e-3 and worst_deg < 0.1, (worst_pos, worst_deg)


# --------------------------------------------------------------------------------------------
# A simulated run (CMS braking, collision, run-out) as a replayable scenario
# --------------------------------------------------------------------------------------------


def test_a_path_with_a_corner_exports_and_imports_back(tmp_path):
    # a corner (polyline legs, as a file from another tool brings them) is written as one
    # vertex twice at one time, with the headings before and after the turn, and comes back
    case = load_case(library_dir() / "02_tap_slide_geometric.toml")
    data = msgspec.to_builtins(case)
    segs = data["precrash"][1]["path"]["segments"]
    first = segs[0]["length"]
    segs[:1] = [{"kind": "line", "length": 20.0}, {"kind": "corner", "angle": 0.01},
                {"kind": "line", "length": first - 20.0}]  # fmt: skip
    cornered = complete_case(data, name="cornered")
    files = export_case(cornered, tmp_path)
    assert validate_file(files[0]) == []
    back = import_scenario(files[0])
    kinds = [seg["kind"] for seg in msgspec.to_builtins(back.precrash[1].path)["segments"]]
    assert "corner" in kinds
    t = np.arange(0.0, cornered.collision.time, 0.01)
    a, b = np.array(cornered.motion(1).pose_at(t)), np.array(back.motion(1).pose_at(t))
    assert np.hypot(*(a[:2] - b[:2])).max() < 1e-9
    # the heading too, but at the corner itself (a sample on it may fall on either side of the
    # turn in the two motions: its arc length agrees only to rounding)
    s_b = np.asarray(back.motion(1).distance_at(t))
    away = np.abs(s_b - 20.0) > 1e-6
    assert (~away).sum() <= 1
    assert np.abs(a[2] - b[2])[away].max() < 1e-9


def test_simulated_run_exports_frame_by_frame_and_validates(tmp_path):
    # vehicle 1 carries the CMS, brakes, and still collides: braking, collision and run-out
    case = load_case(library_dir() / "02_tap_slide_geometric.toml")
    result = simulate(case, "cms-1", SimParams(record=True))
    kinds = [e.kind for e in result.events]
    assert "brake_full" in kinds and result.collision
    files = export_run(case, result, tmp_path / "run.xosc")
    assert [f.suffix for f in files] == [".xosc", ".xodr"][
        : 1 + bool(case.road and case.road.lines)
    ]
    assert [p for f in files for p in validate_file(f)] == []
    tr = result.trajectory
    keep = np.concatenate([[True], np.diff(tr.t) > 1e-12])
    polys = list(ET.parse(files[0]).getroot().iter("Polyline"))
    assert len(polys) == 2
    for i, poly in enumerate(polys):
        verts = poly.findall("Vertex")
        t = np.array([float(v.attrib["time"]) for v in verts])
        wp = [v.find("Position/WorldPosition").attrib for v in verts]
        xyh = np.array([[float(p["x"]), float(p["y"]), float(p["h"])] for p in wp])
        np.testing.assert_array_equal(t, tr.t[keep])
        # the vertices carry the rear-axle centre: the CoG lies cog_x ahead along the heading
        d = reference_offset(case.vehicles[i])
        cog = xyh[:, :2] + d * np.column_stack([np.cos(xyh[:, 2]), np.sin(xyh[:, 2])])
        np.testing.assert_allclose(cog, tr.pose[keep, i, :2], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(xyh[:, 2], tr.pose[keep, i, 2])
        if i == 0:  # the CMS braking is in the file: the vertices' own speed drops at the
            # full CMS deceleration, min(8 m/s^2, mu g), between brake_full and first contact
            speed = np.hypot(*np.diff(xyh[:, :2], axis=0).T) / np.diff(t)
            mid = 0.5 * (t[1:] + t[:-1])
            full = next(e.t for e in result.events if e.kind == "brake_full")
            win = (mid > full + 0.02) & (mid < result.first_contact_time - 0.02)
            assert win.sum() >= 5
            slope = np.polyfit(mid[win], speed[win], 1)[0]
            assert slope == pytest.approx(
                -min(8.0, case.collision.road_friction * 9.80665), abs=0.05
            )
        # and the run-out to rest is there: the last vertex is the rest pose (of the CoG, d
        # ahead of the rear-axle centre the vertex carries)
        np.testing.assert_allclose(cog[-1], result.rest[i][:2], rtol=0, atol=1e-9)
        assert xyh[-1, 2] == result.rest[i][2]


def test_cli_simulate_writes_openscenario_and_keeps_json(capsys, tmp_path):
    out = tmp_path / "run.xosc"
    code, stdout, err = run_cli(
        capsys, "simulate", DEFAULT, "--system", "cms-2", "--json", "--openscenario", str(out)
    )
    assert code == 0 and out.is_file() and out.with_suffix(".xodr").is_file()
    assert '"system": "cms-2"' in stdout and str(out) in err
    code, _, err = run_cli(capsys, "simulate", DEFAULT, "--openscenario", str(tmp_path / "r.txt"))
    assert code == 2 and "--openscenario" in err and ".xosc" in err


def test_cli_export(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "export", DEFAULT, "--format", "openscenario", "--out",
                           str(tmp_path / "x"), "--validate")  # fmt: skip
    assert code == 0 and out.count(": valid") == 2
    code, _, err = run_cli(capsys, "export", DEFAULT, "--out", str(tmp_path), "--spacing", "0")
    assert code == 2 and "--spacing" in err
    code, _, err = run_cli(capsys, "export", "15_scp_farside", "--out", str(tmp_path))
    assert code == 2 and "did you mean" in err
    code, _, err = run_cli(capsys, "export", DEFAULT, "--format", "xml", "--out", str(tmp_path))
    assert code == 2 and "--format" in err.strip().splitlines()[-1]


# --------------------------------------------------------------------------------------------
# A third-party scenario: written with scenariogeneration
# --------------------------------------------------------------------------------------------

BOX_X = 1.3  # m: box centre ahead of the reference point (a rear-axle-referenced car)


def third_party(path, *, nurbs_b: bool = False) -> None:
    """A junction crossing by scenariogeneration: car A on a timed polyline along y = -1.75 at
    $SpeedA; car B from the south on a gentle clothoid (no timing) at $SpeedB, slowing from
    10 to 8 m/s at 1 m/s^2 from t = 2 s by a SpeedAction event (or, with nurbs_b, along a
    timed quarter-circle NURBS)."""
    params = xosc.ParameterDeclarations()
    params.add_parameter(xosc.Parameter("SpeedA", xosc.ParameterType.double, "12.0"))
    params.add_parameter(xosc.Parameter("SpeedB", xosc.ParameterType.double, "10.0"))
    bb = xosc.BoundingBox(1.8, 4.5, 1.5, BOX_X, 0.0, 0.75)
    front, rear = xosc.Axle(0.5, 0.65, 1.55, 2.7, 0.325), xosc.Axle(0.0, 0.65, 1.55, 0.0, 0.325)
    ents = xosc.Entities()
    for name, mass in (("carA", 1400), ("carB", 1200)):
        veh = xosc.Vehicle(name, xosc.VehicleCategory.car, bb, front, rear, 70, 10, 10, mass=mass)
        ents.add_scenario_object(name, veh)
    init = xosc.Init()
    ts = np.arange(0.0, 11.0, 1.0)
    poly = xosc.Polyline(
        ts.tolist(), [xosc.WorldPosition(-80.0 + 12.0 * t, -1.75, 0, 0) for t in ts]
    )
    traj_a = xosc.Trajectory("A path", False)
    traj_a.add_shape(poly)
    step = xosc.TransitionDynamics(xosc.DynamicsShapes.step, xosc.DynamicsDimension.time, 0)
    init.add_init_action("carA", xosc.TeleportAction(xosc.WorldPosition(-80.0, -1.75, 0, 0)))
    init.add_init_action("carA", xosc.AbsoluteSpeedAction("$SpeedA", step))
    init.add_init_action("carB", xosc.TeleportAction(xosc.WorldPosition(1.75, -60, 0, math.pi / 2)))
    init.add_init_action("carB", xosc.AbsoluteSpeedAction("$SpeedB", step))
    follow_a = xosc.FollowTrajectoryAction(
        traj_a, xosc.FollowingMode.position, xosc.ReferenceContext.absolute, 1, 0
    )
    traj_b = xosc.Trajectory("B path", False)
    if nurbs_b:  # a quarter circle of radius 30 m about (31.75, -60), timed 0 .. 4 s
        nurbs = xosc.Nurbs(3)
        for (px, py), w, t in (((1.75, -60), 1, 0.0), ((1.75, -30), math.sqrt(0.5), 2.0),
                               ((31.75, -30), 1, 4.0)):  # fmt: skip
            nurbs.add_control_point(xosc.ControlPoint(xosc.WorldPosition(px, py), t, w))
        nurbs.add_knots([0, 0, 0, 1, 1, 1])
        traj_b.add_shape(nurbs)
        follow_b = xosc.FollowTrajectoryAction(
            traj_b, xosc.FollowingMode.position, xosc.ReferenceContext.absolute, 1, 0
        )
    else:
        traj_b.add_shape(
            xosc.Clothoid(0.001, 0.0, 120.0, xosc.WorldPosition(1.75, -60, 0, math.pi / 2))
        )
        follow_b = xosc.FollowTrajectoryAction(traj_b, xosc.FollowingMode.position)
    act = xosc.Act(
        "crossing",
        xosc.ValueTrigger(
            "go", 0, xosc.ConditionEdge.none,
            xosc.SimulationTimeCondition(0, xosc.Rule.greaterOrEqual),
        ),
    )  # fmt: skip
    for name, actions, t_start in (("carA", [follow_a], 0.0), ("carB", [follow_b], 0.0)):
        group = xosc.ManeuverGroup(f"{name} group")
        group.add_actor(name)
        man = xosc.Maneuver(f"{name} maneuver")
        for k, action in enumerate(actions):
            ev = xosc.Event(f"{name} event {k}", xosc.Priority.override)
            ev.add_action(f"{name} action {k}", action)
            ev.add_trigger(
                xosc.ValueTrigger(
                    "t", 0, xosc.ConditionEdge.none,
                    xosc.SimulationTimeCondition(t_start, xosc.Rule.greaterOrEqual),
                )
            )  # fmt: skip
            man.add_event(ev)
        if name == "carB" and not nurbs_b:
            ev = xosc.Event("carB slows", xosc.Priority.parallel)
            ev.add_action("slow", xosc.AbsoluteSpeedAction(8.0, xosc.TransitionDynamics(
                xosc.DynamicsShapes.linear, xosc.DynamicsDimension.rate, 1.0)))  # fmt: skip
            ev.add_trigger(
                xosc.ValueTrigger(
                    "t2", 0, xosc.ConditionEdge.none,
                    xosc.SimulationTimeCondition(2.0, xosc.Rule.greaterThan),
                )
            )  # fmt: skip
            man.add_event(ev)
        group.add_maneuver(man)
        act.add_maneuver_group(group)
    story = xosc.Story("story")
    story.add_act(act)
    board = xosc.StoryBoard(
        init,
        xosc.ValueTrigger(
            "stop", 0, xosc.ConditionEdge.rising,
            xosc.SimulationTimeCondition(12, xosc.Rule.greaterThan), "stop",
        ),
    )  # fmt: skip
    board.add_story(story)
    scenario = xosc.Scenario(
        "crossing", "a third party", params, ents, board, xosc.RoadNetwork(), xosc.Catalog(),
        osc_minor_version=2,
    )  # fmt: skip
    scenario.write_xml(str(path))


def test_third_party_scenario_imports_validates_and_simulates(tmp_path, capsys):
    src = tmp_path / "crossing.xosc"
    third_party(src)
    assert validate_file(src) == []
    assert "$SpeedA" in src.read_text()  # the parameters are references in the file
    case = import_scenario(src)
    a, b = case.motions()
    # the file's positions are the rear-axle centres (the standard's reference point); it gives
    # no CoG, so crashviz puts it at its documented 0.478 of the wheelbase behind the front
    # axle: d ahead of the reference point along the heading
    d = 2.7 - vehicle_ratios()[0] * 2.7
    # car A: the imported motion passes through every vertex (moved by d) at its time
    ts = np.arange(0.0, 11.0, 1.0)
    x, y, h = a.pose_at(ts)
    np.testing.assert_allclose(x, -80.0 + d + 12.0 * ts, atol=1e-9)
    np.testing.assert_allclose(y, -1.75, atol=1e-9)
    assert float(a.speed_at(3.3)) == pytest.approx(12.0, abs=1e-9)
    # car B: the reference point on the circle of radius 1000 m (curvature 0.001) tangent to
    # its start pose, so the CoG on the concentric circle through the point d ahead of it
    t = np.arange(0.0, case.collision.time, 0.01)
    xb, yb, _ = b.pose_at(t)
    centre = np.array([1.75 - 1000.0, -60.0])
    np.testing.assert_allclose(np.hypot(xb - centre[0], yb - centre[1]), math.hypot(1000.0, d),
                               atol=1e-6)  # fmt: skip
    # its speed: $SpeedB, then 1 m/s^2 from t = 2 s down to 8 m/s (reached at 4 s)
    assert float(b.speed_at(1.0)) == pytest.approx(10.0, abs=1e-9)
    assert float(b.speed_at(3.0)) == pytest.approx(9.0, abs=1e-9)
    assert float(b.speed_at(5.0)) == pytest.approx(8.0, abs=1e-9)
    # the box front: BOX_X + length / 2 ahead of the reference point, so that less d of the CoG
    assert case.vehicles[0].cog_to_front == pytest.approx(BOX_X + 2.25 - d)
    assert case.vehicles[0].cog_to_front_axle == pytest.approx(2.7 - d)
    assert case.vehicles[1].mass == 1200.0
    assert "yaw inertia" in case.provenance["vehicles[0]"]
    assert "restitution" in case.provenance["collision"]
    assert case.collision.first_contact_time >= 5.0
    # it simulates: the baseline reproduces the collision, a CMS in car A changes it
    out = tmp_path / "crossing.toml"
    code, _, err = run_cli(capsys, "cases", "--import", str(src), "--out", str(out))
    assert code == 0, err
    base = simulate(load_case(out), "baseline")
    assert base.collision
    assert base.first_contact_time == pytest.approx(case.collision.first_contact_time, abs=1e-6)
    cms = simulate(load_case(out), "cms-1")
    assert cms.trigger_time is not None


def test_nurbs_trajectory_imports_on_its_circle(tmp_path):
    src = tmp_path / "nurbs.xosc"
    third_party(src, nurbs_b=True)
    assert validate_file(src) == []
    data = scenario_data(src)
    motion = msgspec.convert(data["precrash"][1], Precrash).motion()
    t = np.arange(0.0, 4.0, 0.01)
    x, y, h = motion.pose_at(t)
    # the rear-axle centre on the circle of radius 30 m, the CoG d ahead of it: on the
    # concentric circle of radius hypot(30, d), leading the reference point by atan(d / 30)
    d = 2.7 - vehicle_ratios()[0] * 2.7
    np.testing.assert_allclose(np.hypot(x - 31.75, y + 60.0), math.hypot(30.0, d), atol=1e-3)
    # heading along the CoG's circle (counter-clockwise from +x, turning right: clockwise)
    np.testing.assert_allclose(h, np.arctan2(-(x - 31.75), y + 60.0), atol=np.radians(0.1))
    # the control points' times: the reference point at the end point at t = 4 s (heading +x)
    # and at the middle of the arc at 2 s
    end = motion.pose_at(4.0)
    assert math.dist((float(end[0]), float(end[1])), (31.75 + d, -30.0)) < 1e-3
    mid = motion.pose_at(2.0)
    assert math.atan2(float(mid[1]) + 60.0, float(mid[0]) - 31.75) == pytest.approx(
        3 * math.pi / 4 - math.atan(d / 30.0), abs=1e-3
    )


# --------------------------------------------------------------------------------------------
# What crashviz cannot represent: exit 2, one line, the element and its line
# --------------------------------------------------------------------------------------------


def _after(text: str, anchor: str, insert: str) -> str:
    i = text.index(anchor) + len(anchor)
    return text[:i] + insert + text[i:]


def _mutations(text: str) -> dict[str, tuple[str, str]]:
    """name -> (mutated text, the inserted element's tag)."""
    private = '\n<Private entityRef="vehicle1"><PrivateAction>{}</PrivateAction></Private>'
    first_obj = re.search(r"<ScenarioObject .*?</ScenarioObject>", text, re.S).group(0)
    third = first_obj.replace('name="vehicle1"', 'name="vehicle3"', 1)
    trig = re.compile(r"<ByValueCondition>\s*<SimulationTimeCondition[^>]*/>\s*</ByValueCondition>")
    return {
        "lane position without a road": (
            re.sub(
                r"<WorldPosition [^>]*/>",
                '<LanePosition roadId="1" laneId="-1" s="5" offset="0" />',
                re.sub(r"<LogicFile [^>]*/>", "", text),
                count=1,
            ),  # fmt: skip
            "LanePosition",
        ),
        "route": (
            _after(
                text,
                "<Actions>",
                private.format("<RoutingAction><AssignRouteAction /></RoutingAction>"),
            ),  # fmt: skip
            "AssignRouteAction",
        ),
        "synchronize": (
            _after(text, "<Actions>", private.format("<SynchronizeAction />")),
            "SynchronizeAction",
        ),
        "activated controller": (
            _after(
                text,
                "<Actions>",
                private.format(
                    '<ControllerAction><ActivateControllerAction lateral="true" '
                    'longitudinal="true" /></ControllerAction>'
                ),
            ),  # fmt: skip
            "ActivateControllerAction",
        ),
        "third vehicle without motion": (
            _after(text, "<Entities>", "\n" + third),
            "ScenarioObject",
        ),
        "entity trigger": (trig.sub("<ByEntityCondition />", text, count=1), "ByEntityCondition"),
        "unknown parameter": (re.sub(r'mass="[^"]*"', 'mass="$Heavy"', text, count=1), "Vehicle"),
    }


def _line_of(text: str, tag: str, nth: int = 0) -> int:
    starts = [m.start() for m in re.finditer(rf"<{tag}[ />]", text)]
    return text[: starts[nth]].count("\n") + 1


@pytest.mark.parametrize(
    "name",
    ["lane position without a road", "route", "synchronize", "activated controller",
     "third vehicle without motion", "entity trigger", "unknown parameter"],
)  # fmt: skip
def test_unsupported_elements_exit_2_naming_element_and_line(capsys, exports, tmp_path, name):
    text = exports[DEFAULT][0].read_text(encoding="utf-8")
    mutated, tag = _mutations(text)[name]
    src = tmp_path / "bad.xosc"
    src.write_text(mutated, encoding="utf-8")
    code, out, err = run_cli(capsys, "cases", "--import", str(src))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and out == ""
    nth = 0
    if name == "third vehicle without motion":  # the first ScenarioObject: vehicle3
        assert "vehicle3" in lines[0] and "no TeleportAction" in lines[0]
    expect = f"{src}: line {_line_of(mutated, tag, nth)}: <{tag}>"
    assert lines[0].startswith(f"crashviz cases: {expect}"), (lines[0], expect)


def test_malformed_xml_names_the_line(capsys, exports, tmp_path):
    text = exports[DEFAULT][0].read_text(encoding="utf-8").splitlines()
    src = tmp_path / "cut.xosc"
    src.write_text("\n".join(text[:40]) + "\n<Oops\n", encoding="utf-8")
    code, _, err = run_cli(capsys, "cases", "--import", str(src))
    assert code == 2 and re.search(rf"{src}: line 4[12]: not well-formed XML", err), err


def test_parameters_and_expressions_resolve(exports, tmp_path):
    text = exports[DEFAULT][0].read_text(encoding="utf-8")
    v0 = re.search(r'<AbsoluteTargetSpeed value="([^"]+)"', text).group(1)
    text = text.replace(
        "<ParameterDeclarations />",
        f'<ParameterDeclarations><ParameterDeclaration name="V" parameterType="double" '
        f'value="{v0}" /><ParameterDeclaration name="Twice" parameterType="double" '
        f'value="${{$V * 2}}" /></ParameterDeclarations>',
        1,
    )
    text = text.replace(
        f'<AbsoluteTargetSpeed value="{v0}"', '<AbsoluteTargetSpeed value="${$Twice / 2}"', 1
    )
    src = tmp_path / "params.xosc"
    src.write_text(text, encoding="utf-8")
    assert validate_file(src) == []
    data = scenario_data(src)
    assert data["precrash"][0]["speed"]["initial"] == pytest.approx(float(v0), rel=1e-15)
