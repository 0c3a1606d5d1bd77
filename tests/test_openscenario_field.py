"""OpenSCENARIO files as other tools write them: scenariogeneration's writer, and XML written
here by hand as the ASAM standard and openPASS define it (no file copied from elsewhere).

Covered: parameter declarations with and without ``$``; the ASAM expression grammar, evaluated
only where crashviz reads; vehicle catalogs in a folder (the standard) and in a file (openPASS),
with parameter assignments; the rear-axle reference point and where the CoG goes; openPASS's
``Mass`` / ``MomentInertiaYaw`` properties; three vehicles (the first pair that touches, or
``--vehicles``); a scenario whose vehicles never touch; triggers on another element's end;
declared-only controllers. Every refusal is exit 2 with one line naming file, line and element.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy import special

from crashviz.case.generate import vehicle_ratios
from crashviz.io.openscenario import import_scenario, scenario_data, validate_file
from crashviz.io.openscenario.expressions import ExpressionError, Scope, evaluate, resolve
from crashviz.sim.simulate import simulate
from tests.helpers import run_cli

xosc = pytest.importorskip("scenariogeneration.xosc")

WHEELBASE = 2.7
BOX_X = 1.35  # scenariogeneration's car: box centre 1.35 m ahead of the rear axle


def line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def car(name: str, mass=None) -> xosc.Vehicle:
    bb = xosc.BoundingBox(1.8, 4.5, 1.5, BOX_X, 0.0, 0.75)
    front = xosc.Axle(0.5, 0.65, 1.55, WHEELBASE, 0.325)
    rear = xosc.Axle(0.0, 0.65, 1.55, 0.0, 0.325)
    return xosc.Vehicle(name, xosc.VehicleCategory.car, bb, front, rear, 70, 10, 10, mass=mass)


def time_trigger(name: str, t: float) -> xosc.ValueTrigger:
    return xosc.ValueTrigger(
        name, 0, xosc.ConditionEdge.none, xosc.SimulationTimeCondition(t, xosc.Rule.greaterOrEqual)
    )


# the standard layout: A from the west along y = -1.75 at 12 m/s, B from the south along
# x = 1.75 at 9 m/s; their reference points reach the junction at about t = 6.7 s
START = {
    "A": ((-80.0, -1.75, 0.0), 12.0),
    "B": ((1.75, -60.0, math.pi / 2), 9.0),
    "C": ((-80.0, 40.0, 0.0), 12.0),  # far to the north: never near the others
}


def write_scenario(
    path: Path,
    entities: dict[str, object],
    *,
    catalog: xosc.Catalog | None = None,
    params: xosc.ParameterDeclarations | None = None,
    events=(),
    speeds: dict[str, object] | None = None,
    controllers: dict[str, xosc.Controller] | None = None,
) -> str:
    """A junction crossing: ``entities`` maps a name to a Vehicle or a CatalogReference;
    ``events`` are (name, actor, action, trigger) added to one act."""
    ents = xosc.Entities()
    for name, obj in entities.items():
        if controllers and name in controllers:
            ents.add_scenario_object(name, obj, controllers[name])
        else:
            ents.add_scenario_object(name, obj)
    init = xosc.Init()
    step = xosc.TransitionDynamics(xosc.DynamicsShapes.step, xosc.DynamicsDimension.time, 0)
    for name in entities:
        (x, y, h), v = START[name]
        init.add_init_action(name, xosc.TeleportAction(xosc.WorldPosition(x, y, 0, h)))
        speed = (speeds or {}).get(name, v)
        init.add_init_action(name, xosc.AbsoluteSpeedAction(speed, step))
    act = xosc.Act("crossing", time_trigger("go", 0.0))
    for ev_name, actor, action, trigger in events:
        group = xosc.ManeuverGroup(f"{ev_name} group")
        group.add_actor(actor)
        man = xosc.Maneuver(f"{ev_name} maneuver")
        ev = xosc.Event(ev_name, xosc.Priority.override)
        ev.add_action(f"{ev_name} action", action)
        ev.add_trigger(trigger)
        man.add_event(ev)
        group.add_maneuver(man)
        act.add_maneuver_group(group)
    if not events:  # an act needs a maneuver group
        group = xosc.ManeuverGroup("idle")
        group.add_actor(next(iter(entities)))
        act.add_maneuver_group(group)
    story = xosc.Story("story")
    story.add_act(act)
    stop = xosc.ValueTrigger(
        "stop", 0, xosc.ConditionEdge.rising,
        xosc.SimulationTimeCondition(20.0, xosc.Rule.greaterThan), "stop",
    )  # fmt: skip
    board = xosc.StoryBoard(init, stop)
    board.add_story(story)
    scenario = xosc.Scenario(
        "crossing", "scenariogeneration", params or xosc.ParameterDeclarations(), ents, board,
        xosc.RoadNetwork(), catalog or xosc.Catalog(), osc_minor_version=2,
    )  # fmt: skip
    scenario.write_xml(str(path))
    return path.read_text(encoding="utf-8")


# --------------------------------------------------------------------------------------------
# Expressions: the ASAM grammar, checked against Python's own arithmetic
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("expr", "python"),
    [
        ("1 + 2 * 3", 1 + 2 * 3),
        ("(1 + 2) * 3", (1 + 2) * 3),
        ("-2 * 3 + 10 / 4", -2 * 3 + 10 / 4),
        ("7 % 3 + 2", 7 % 3 + 2),
        ("$a * $b - 1.5e1", 2.5 * -4.0 - 15.0),
        ("pow($a, 2) + sqrt(16) + abs($b)", 2.5**2 + 4.0 + 4.0),
        ("round(2.5) + round(-2.5) + floor(-1.5) + ceil(1.2)", 3 - 3 - 2 + 2),
        ("max($a, $b) + min($a, $b) + sign($b)", 2.5 - 4.0 - 1.0),
        ("sin(0.5) + cos(0.5) + tan(0.3) + asin(0.2) + acos(0.2) + atan(2)",
         math.sin(0.5) + math.cos(0.5) + math.tan(0.3) + math.asin(0.2) + math.acos(0.2)
         + math.atan(2)),
        ("1 < 2 and 3 >= 3", 1.0),
        ("1 == 2 or not 0", 1.0),
        ("2 + 3 > 4 and $a != $b", 1.0),
        ("true + true", 2.0),
    ],
)  # fmt: skip
def test_expressions_follow_the_asam_grammar(expr, python):
    scope = Scope({"a": "2.5", "b": "-4"})
    assert evaluate(expr, scope.lookup) == pytest.approx(python, rel=1e-15)


@pytest.mark.parametrize(
    ("expr", "words"),
    [("1 / 0", "division"), ("nope(1)", "unknown name"), ("1 +", "expected"),
     ("$missing + 1", "no parameter $missing"), ("pow(1)", "takes 2"), ("2 3", "unexpected")],
)  # fmt: skip
def test_bad_expressions_say_why(expr, words):
    with pytest.raises(ExpressionError, match=re.escape(words)):
        evaluate(expr, Scope({}).lookup)


def test_declarations_resolve_in_their_own_scope_and_nest():
    outer = Scope({"v": "10", "twice": "${$v * 2}"})
    inner = Scope({"v": "1"}, outer)  # shadows v, but 'twice' was declared outside
    assert resolve("$twice", inner) == "20.0"
    assert resolve("${$v + $twice}", inner) == "21.0"
    with pytest.raises(ExpressionError, match="refers to itself"):
        resolve("$x", Scope({"x": "${$x + 1}"}))


# --------------------------------------------------------------------------------------------
# Parameters as files write them
# --------------------------------------------------------------------------------------------


def _with_dollar_declarations(text: str) -> str:
    return re.sub(r'(<ParameterDeclaration name=")([A-Za-z])', r"\1$\2", text)


@pytest.mark.parametrize("dollar", [False, True], ids=["name", "$name"])
def test_parameter_declarations_with_or_without_dollar(tmp_path, dollar):
    params = xosc.ParameterDeclarations()
    params.add_parameter(xosc.Parameter("SpeedA", xosc.ParameterType.double, "12.0"))
    params.add_parameter(xosc.Parameter("Owner", xosc.ParameterType.string, "A"))
    src = tmp_path / "params.xosc"
    text = write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)}, params=params,
                          speeds={"A": "$SpeedA"})  # fmt: skip
    if dollar:  # as the ASAM examples write it
        text = _with_dollar_declarations(text)
        assert 'name="$SpeedA"' in text
    text = text.replace('entityRef="A"', 'entityRef="$Owner"')
    src.write_text(text, encoding="utf-8")
    data = scenario_data(src)
    assert data["precrash"][0]["speed"]["initial"] == 12.0


def test_expressions_are_evaluated_only_where_crashviz_reads(tmp_path, capsys):
    params = xosc.ParameterDeclarations()
    params.add_parameter(xosc.Parameter("V", xosc.ParameterType.double, "6"))
    src = tmp_path / "expr.xosc"
    text = write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)}, params=params,
                          speeds={"A": "${$V * 2}"})  # fmt: skip
    # an expression crashviz cannot evaluate, in an attribute it never reads (esmini's cut-in
    # has one in a Condition name): no harm
    text = text.replace('<Condition name="go"', '<Condition name="${$Unknown + 1}"', 1)
    src.write_text(text, encoding="utf-8")
    assert scenario_data(src)["precrash"][0]["speed"]["initial"] == 12.0
    # the same expression where crashviz reads it: one line naming the element and attribute
    bad = text.replace('value="${$V * 2}"', 'value="${$Unknown + 1}"', 1)
    src.write_text(bad, encoding="utf-8")
    code, out, err = run_cli(capsys, "cases", "--import", str(src))
    line = line_of(bad, '${$Unknown + 1}"')
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"{src}: line {line}: <AbsoluteTargetSpeed>: value: no parameter $Unknown" in err


# --------------------------------------------------------------------------------------------
# Catalogs: a folder (the standard), a file (openPASS); assignments; missing ones
# --------------------------------------------------------------------------------------------


def _vehicle_catalog(path: Path, name: str = "VehicleCatalog") -> None:
    veh = car("sedan", mass="$Mass")
    veh.add_parameter(xosc.Parameter("Mass", xosc.ParameterType.double, "1500"))
    cf = xosc.CatalogFile()
    cf.create_catalog(str(path), name, "vehicles", "scenariogeneration")
    cf.add_to_catalog(veh)
    cf.dump()


def _catalog_scenario(tmp_path: Path, location: str) -> Path:
    cat = xosc.Catalog()
    cat.add_catalog("VehicleCatalog", location)
    ref_a = xosc.CatalogReference("VehicleCatalog", "sedan")
    ref_a.add_parameter_assignment("Mass", 1234)
    ref_b = xosc.CatalogReference("VehicleCatalog", "sedan")  # the entry's default mass
    src = tmp_path / "cat.xosc"
    write_scenario(src, {"A": ref_a, "B": ref_b}, catalog=cat)
    return src


def test_vehicle_catalog_in_a_folder_with_parameter_assignments(tmp_path):
    folder = tmp_path / "Catalogs" / "Vehicles"
    folder.mkdir(parents=True)
    _vehicle_catalog(folder / "VehicleCatalog.xosc")
    src = _catalog_scenario(tmp_path, "Catalogs/Vehicles")
    assert validate_file(src) == []
    data = scenario_data(src)
    assert [v["mass"] for v in data["vehicles"]] == [1234.0, 1500.0]
    assert data["vehicles"][0]["name"] == "sedan"


def test_vehicle_catalog_given_as_a_file_as_openpass_writes_it(tmp_path):
    # openPASS: CatalogLocations/VehicleCatalog/Directory path names the catalog file; its
    # vehicles carry Mass and MomentInertiaYaw as properties and no mass attribute
    (tmp_path / "VehicleModelsCatalog.xosc").write_text(
        """<?xml version="1.0"?>
<OpenSCENARIO>
  <FileHeader revMajor="1" revMinor="0" date="2020-06-26T00:17:00" description="vehicle models"
              author="a test"/>
  <Catalog name="VehicleCatalog">
    <Vehicle name="car_one" vehicleCategory="car">
      <Properties>
        <Property name="AirDragCoefficient" value="0.3"/>
        <Property name="Mass" value="1320.0"/>
        <Property name="MomentInertiaYaw" value="2100.0"/>
        <Property name="SteeringRatio" value="15.0"/>
      </Properties>
      <BoundingBox><Center x="1.285" y="0.0" z="0.7"/>
        <Dimensions width="1.77" length="4.0" height="1.4"/></BoundingBox>
      <Performance maxSpeed="44.4" maxAcceleration="10.0" maxDeceleration="9.8"/>
      <Axles>
        <FrontAxle maxSteering="0.5" wheelDiameter="0.7" trackWidth="1.57" positionX="2.57"
                   positionZ="0.35"/>
        <RearAxle maxSteering="0.0" wheelDiameter="0.7" trackWidth="1.57" positionX="0.0"
                  positionZ="0.35"/>
      </Axles>
    </Vehicle>
  </Catalog>
</OpenSCENARIO>
""",
        encoding="utf-8",
    )
    cat = xosc.Catalog()
    cat.add_catalog("VehicleCatalog", "VehicleModelsCatalog.xosc")
    src = tmp_path / "pcm.xosc"
    refs = {n: xosc.CatalogReference("VehicleCatalog", "car_one") for n in ("A", "B")}
    write_scenario(src, refs, catalog=cat)
    data = scenario_data(src)
    v = data["vehicles"][0]
    assert v["mass"] == 1320.0 and v["yaw_inertia"] == 2100.0
    assert "Mass property" in data["provenance"]["vehicles[0]"]
    assert v["wheelbase"] == pytest.approx(2.57)


@pytest.mark.parametrize("timed", [False, True])
def test_a_cornered_polyline_comes_in_as_straight_legs(tmp_path, timed):
    # five vertices with 45, 90, 45 deg corners: 10 + 10 sqrt(2) ... legs (reference point)
    pts = [(-80.0, -1.75), (-60.0, -1.75), (-50.0, 8.25), (-60.0, 18.25), (-80.0, 18.25)]
    legs = [math.dist(p, q) for p, q in zip(pts, pts[1:], strict=False)]
    times = np.concatenate([[0.0], np.cumsum(legs) / 8.0])  # 8 m/s along the legs
    poly = xosc.Polyline(times.tolist(), [xosc.WorldPosition(x, y, 0, 0) for x, y in pts])
    traj = xosc.Trajectory("B legs", False)
    traj.add_shape(poly)
    follow = xosc.FollowTrajectoryAction(traj, xosc.FollowingMode.position,
                                         xosc.ReferenceContext.absolute, 1, 0)  # fmt: skip
    src = tmp_path / "legs.xosc"
    text = write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)}, speeds={"B": 8.0},
                          events=[("B drives", "B", follow, time_trigger("t0", 0.0))])  # fmt: skip
    if not timed:  # the same polyline without vertex times, the speed from Init
        text = re.sub(r'(<Vertex) time="[^"]*"', r"\1", text)
        text = re.sub(r"<Timing [^>]*/>", "", text)
        src.write_text(text, encoding="utf-8")
    data = scenario_data(src, vehicles=("B", "A"))
    path = data["precrash"][0]["path"]
    kinds = [seg["kind"] for seg in path["segments"]]
    corners = [math.degrees(seg["angle"]) for seg in path["segments"] if seg["kind"] == "corner"]
    # the CoG's legs turn by the reference legs' angles in sum; each corner within a few
    # degrees of the file's (the CoG vertices are the reference vertices moved d along the
    # path's direction there, so the CoG legs are not quite parallel to the reference legs)
    assert sum(corners) == pytest.approx(180.0, abs=1.0)
    assert corners == pytest.approx([45.0, 90.0, 45.0], abs=5.0)
    assert kinds[:7] == ["line", "corner", "line", "corner", "line", "corner", "line"]
    # the CoG's legs: the reference point's, each end moved d along the heading there (the
    # file writes h = 0 at every vertex: the path's direction is used instead), so each leg is
    # within 2 d (1 - cos(corner / 2)) of its reference leg: 68.3 m of legs, no loops
    d = (1 - vehicle_ratios()[0]) * WHEELBASE
    lines = [seg["length"] for seg in path["segments"][:7] if seg["kind"] == "line"]
    for got, leg in zip(lines[:3], legs[:3], strict=True):
        assert abs(got - leg) < 2 * d * (1 - math.cos(math.radians(45))) + 1e-9
    assert "vertex headings differ" in data["provenance"]["vehicles[0]"]
    if timed:  # 8 m/s along the reference legs: about 8 m/s along the CoG's
        speed = data["precrash"][0]["speed"]
        assert speed["initial"] == pytest.approx(8.0, abs=0.5)
        assert all(abs(p["acceleration"]) < 3.0 for p in speed["phases"])


def test_a_trajectory_from_a_catalog_is_the_inline_one(tmp_path):
    # A's timed polyline inline, then the same Trajectory moved into a TrajectoryCatalog file
    ts = np.arange(0.0, 11.0, 1.0)
    poly = xosc.Polyline(ts.tolist(), [xosc.WorldPosition(-80.0 + 12.0 * t, -1.75, 0, 0)
                                       for t in ts])  # fmt: skip
    traj = xosc.Trajectory("A path", False)
    traj.add_shape(poly)
    follow = xosc.FollowTrajectoryAction(
        traj, xosc.FollowingMode.position, xosc.ReferenceContext.absolute, 1, 0
    )
    inline = tmp_path / "inline.xosc"
    text = write_scenario(inline, {"A": car("A", 1400), "B": car("B", 1200)},
                          events=[("A drives", "A", follow, time_trigger("t0", 0.0))])  # fmt: skip
    element = re.search(r"<Trajectory .*?</Trajectory>", text, re.S).group(0)
    (tmp_path / "trajectories").mkdir()
    (tmp_path / "trajectories" / "paths.xosc").write_text(
        '<?xml version="1.0"?>\n<OpenSCENARIO><FileHeader revMajor="1" revMinor="2" '
        'date="2024-01-01T00:00:00" description="paths" author="a test"/>'
        f'<Catalog name="TrajectoryCatalog">{element}</Catalog></OpenSCENARIO>\n',
        encoding="utf-8",
    )
    ref = text.replace(element, '<CatalogReference catalogName="TrajectoryCatalog" '
                       'entryName="A path"/>')  # fmt: skip
    ref = re.sub(r"<CatalogLocations\s*/>|<CatalogLocations>\s*</CatalogLocations>",
                 '<CatalogLocations><TrajectoryCatalog><Directory path="trajectories"/>'
                 "</TrajectoryCatalog></CatalogLocations>", ref)  # fmt: skip
    assert "TrajectoryCatalog" in ref and "<Trajectory " not in ref
    from_catalog = tmp_path / "catalog.xosc"
    from_catalog.write_text(ref, encoding="utf-8")
    assert validate_file(from_catalog) == []
    assert scenario_data(from_catalog)["precrash"] == scenario_data(inline)["precrash"]


@pytest.mark.parametrize("what", ["folder", "entry", "catalog name"])
def test_a_missing_catalog_or_entry_names_the_path_and_the_entry(tmp_path, capsys, what):
    folder = tmp_path / "Catalogs" / "Vehicles"
    folder.mkdir(parents=True)
    _vehicle_catalog(folder / "VehicleCatalog.xosc", "Other" if what == "catalog name" else
                     "VehicleCatalog")  # fmt: skip
    src = _catalog_scenario(
        tmp_path, "Catalogs/Nowhere" if what == "folder" else "Catalogs/Vehicles"
    )
    text = src.read_text(encoding="utf-8")
    if what == "entry":
        text = text.replace('entryName="sedan"', 'entryName="coupe"', 1)
        src.write_text(text, encoding="utf-8")
    code, out, err = run_cli(capsys, "cases", "--import", str(src))
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    if what == "folder":
        assert f"<Directory>: path: {tmp_path / 'Catalogs' / 'Nowhere'}" in err
    elif what == "entry":
        assert "has no entry 'coupe'" in err and "VehicleCatalog.xosc" in err
        line = line_of(text, 'entryName="coupe"')
        assert f"line {line}: <CatalogReference>" in err
    else:
        assert "no catalog named 'VehicleCatalog'" in err and "VehicleCatalog.xosc" in err


# --------------------------------------------------------------------------------------------
# The vehicle: the rear-axle reference point and the CoG
# --------------------------------------------------------------------------------------------


def test_a_rear_axle_referenced_car_comes_in_with_its_cog_between_the_axles(tmp_path):
    # scenariogeneration's car: box centre 1.35 m, axles at 0 and 2.7 m (refused before as
    # "cog_to_front_axle outside the wheelbase")
    src = tmp_path / "car.xosc"
    write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)})
    case = import_scenario(src)
    ratio = vehicle_ratios()[0]
    for v in case.vehicles:
        assert v.wheelbase == pytest.approx(WHEELBASE)
        assert v.cog_to_front_axle == pytest.approx(ratio * WHEELBASE)
        # the outline: the box's front is BOX_X + 2.25 ahead of the rear axle, the CoG
        # (1 - ratio) * wheelbase ahead of it
        assert v.cog_to_front == pytest.approx(BOX_X + 2.25 - (1 - ratio) * WHEELBASE)
        # the static front-axle share of the weight is that of the table's cars, not 1-6 %
        front_share = (v.wheelbase - v.cog_to_front_axle) / v.wheelbase
        assert 0.45 < front_share < 0.6
    # the CoG starts (1 - ratio) * wheelbase ahead of the file's position, along the heading
    (x, y, h), _ = START["A"]
    x0, y0, _ = case.motion(0).pose_at(0.0)
    assert float(x0) == pytest.approx(x + (1 - ratio) * WHEELBASE) and float(y0) == pytest.approx(y)
    assert "0.478 of the wheelbase" in case.provenance["vehicles[0]"]


# --------------------------------------------------------------------------------------------
# Road positions through a written OpenDRIVE road
# --------------------------------------------------------------------------------------------


def crossing_roads(path: Path) -> None:
    """Two straight roads of 200 m written by scenariogeneration: road 1 along +x from
    (-100, 0), road 2 along +y from (0, -100); one 3.5 m lane each side."""
    xodr = pytest.importorskip("scenariogeneration.xodr")
    odr = xodr.OpenDrive("crossing")
    for rid, (x, y, h) in ((1, (-100.0, 0.0, 0.0)), (2, (0.0, -100.0, math.pi / 2))):
        section = xodr.LaneSection(0, xodr.Lane(a=0))
        section.add_left_lane(xodr.Lane(a=3.5))
        section.add_right_lane(xodr.Lane(a=3.5))
        lanes = xodr.Lanes()
        lanes.add_lanesection(section)
        plan = xodr.PlanView(x, y, h)
        plan.add_geometry(xodr.Line(200.0))
        odr.add_road(xodr.Road(rid, plan, lanes))
    odr.adjust_roads_and_lanes()
    odr.write_xml(str(path))


def test_lane_and_road_positions_on_a_written_road(tmp_path):
    crossing_roads(tmp_path / "crossing.xodr")
    src = tmp_path / "lanes.xosc"
    text = write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200), "C": car("C", 1300)})
    # A on road 1, lane -1 at s = 20: (-80, -1.75) facing +x; B on road 2 by s = 40, t = -1.75:
    # (1.75, -60) facing +y (a road position faces along s); C on road 1, lane 1 (the left
    # lane, driven against s in right-hand traffic) at s = 190: (90, 1.75) facing -x
    placements = {
        "A": '<LanePosition roadId="1" laneId="-1" s="20" offset="0" />',
        "B": '<RoadPosition roadId="2" s="40" t="-1.75" />',
        "C": '<LanePosition roadId="1" laneId="1" s="190" offset="0" />',
    }
    for name, pos in placements.items():
        text = re.sub(
            rf'(<Private entityRef="{name}">\s*<PrivateAction>\s*<TeleportAction>\s*<Position>)'
            r"\s*<WorldPosition [^>]*/>",
            lambda m, pos=pos: m.group(1) + pos, text, count=1,
        )  # fmt: skip
    text = text.replace("<RoadNetwork/>", '<RoadNetwork><LogicFile filepath="crossing.xodr"/>'
                        "</RoadNetwork>").replace("<RoadNetwork />", '<RoadNetwork><LogicFile '
                        'filepath="crossing.xodr"/></RoadNetwork>')  # fmt: skip
    src.write_text(text, encoding="utf-8")
    assert "LanePosition" in text and "crossing.xodr" in text
    assert validate_file(src) == []
    data = scenario_data(src)
    d = (1 - vehicle_ratios()[0]) * WHEELBASE  # the CoG ahead of the reference point
    starts = {n: data["precrash"][i]["path"] for i, n in enumerate(("A", "B"))}
    assert starts["A"]["start"] == pytest.approx([-80.0 + d, -1.75], abs=1e-9)
    assert starts["A"]["heading"] == pytest.approx(0.0, abs=1e-12)
    assert starts["B"]["start"] == pytest.approx([1.75, -60.0 + d], abs=1e-9)
    assert starts["B"]["heading"] == pytest.approx(math.pi / 2, abs=1e-12)
    # C is not in the pair (A and B touch first) but came in through its lane position
    case = import_scenario(src)
    assert "'C' not imported" in case.provenance["entities"]
    only_c = scenario_data(src, vehicles=("C", "A"))
    c = only_c["precrash"][0]["path"]
    assert c["start"] == pytest.approx([90.0 - d, 1.75], abs=1e-9)
    assert math.cos(c["heading"]) == pytest.approx(-1.0, abs=1e-12)


def test_a_road_position_off_the_road_network_names_the_road(tmp_path, capsys):
    crossing_roads(tmp_path / "crossing.xodr")
    src = tmp_path / "bad.xosc"
    text = write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)})
    text = re.sub(r"<WorldPosition [^>]*/>", '<LanePosition roadId="7" laneId="-1" s="20" '
                  'offset="0" />', text, count=1)  # fmt: skip
    text = text.replace("<RoadNetwork/>", '<RoadNetwork><LogicFile filepath="crossing.xodr"/>'
                        "</RoadNetwork>").replace("<RoadNetwork />", '<RoadNetwork><LogicFile '
                        'filepath="crossing.xodr"/></RoadNetwork>')  # fmt: skip
    src.write_text(text, encoding="utf-8")
    code, out, err = run_cli(capsys, "cases", "--import", str(src))
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"line {line_of(text, '<LanePosition')}: <LanePosition>" in err and "7" in err


# --------------------------------------------------------------------------------------------
# Scope: more than two vehicles, no touch, triggers, controllers
# --------------------------------------------------------------------------------------------


def test_three_vehicles_the_first_pair_that_touches_or_the_named_pair(tmp_path, capsys):
    src = tmp_path / "three.xosc"
    write_scenario(src, {"A": car("A", 1400), "C": car("C", 1300), "B": car("B", 1200)})
    case = import_scenario(src)
    assert [v.mass for v in case.vehicles] == [1400.0, 1200.0]  # A and B touch; C never does
    assert "'C' not imported" in case.provenance["entities"]
    code, out, err = run_cli(capsys, "cases", "--import", str(src), "--vehicles", "A,C")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    m = re.search(r"never touch between t = 0 and 60 s: their smallest gap is ([\d.]+) m at "
                  r"t = ([\d.]+) s", err)  # fmt: skip
    assert m, err
    # C runs parallel to A, 41.75 m to the north: the outlines' gap is that less the width
    assert float(m.group(1)) == pytest.approx(41.75 - 1.8, abs=1e-6)
    code, _, err = run_cli(capsys, "cases", "--import", str(src), "--vehicles", "A,D")
    assert code == 2 and "name two of the scenario's vehicles (A, C, B)" in err


def test_a_trigger_on_the_end_of_another_event(tmp_path):
    # B brakes from 9 to 5 m/s at 2 m/s^2 when A's speed change (12 -> 10 m/s over 1 s,
    # starting at 1 s) has ended: at t = 2 s, on the open-loop timeline
    slow_a = xosc.AbsoluteSpeedAction(10.0, xosc.TransitionDynamics(
        xosc.DynamicsShapes.linear, xosc.DynamicsDimension.time, 1.0))  # fmt: skip
    slow_b = xosc.AbsoluteSpeedAction(5.0, xosc.TransitionDynamics(
        xosc.DynamicsShapes.linear, xosc.DynamicsDimension.rate, 2.0))  # fmt: skip
    after_a = xosc.ValueTrigger(
        "after A", 0, xosc.ConditionEdge.none,
        xosc.StoryboardElementStateCondition(xosc.StoryboardElementType.event, "A slows",
                                             xosc.StoryboardElementState.endTransition),
    )  # fmt: skip
    src = tmp_path / "after.xosc"
    write_scenario(
        src, {"A": car("A", 1400), "B": car("B", 1200)},
        events=[("A slows", "A", slow_a, time_trigger("t1", 1.0)),
                ("B brakes", "B", slow_b, after_a)],
    )  # fmt: skip
    assert validate_file(src) == []
    data = scenario_data(src)
    phases = data["precrash"][1]["speed"]["phases"]
    assert phases[0] == {"kind": "constant", "duration": 2.0, "acceleration": 0.0}
    assert phases[1]["acceleration"] == pytest.approx(-2.0)
    assert phases[1]["duration"] == pytest.approx(2.0)


def test_a_trigger_on_a_travelled_distance(tmp_path):
    # B brakes from 9 to 5 m/s at 2 m/s^2 once A (12 m/s) has travelled 30 m: at t = 2.5 s
    slow_b = xosc.AbsoluteSpeedAction(5.0, xosc.TransitionDynamics(
        xosc.DynamicsShapes.linear, xosc.DynamicsDimension.rate, 2.0))  # fmt: skip
    trig = xosc.EntityTrigger("30 m", 0, xosc.ConditionEdge.rising,
                              xosc.TraveledDistanceCondition(30.0), "A")  # fmt: skip
    src = tmp_path / "dist.xosc"
    write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)},
                   events=[("B brakes", "B", slow_b, trig)])  # fmt: skip
    assert validate_file(src) == []
    phases = scenario_data(src)["precrash"][1]["speed"]["phases"]
    assert phases[0]["kind"] == "constant"
    assert phases[0]["duration"] == pytest.approx(2.5, abs=1e-9)


def test_a_controller_that_only_declares_driver_properties_is_noted(tmp_path):
    props = xosc.Properties()
    props.add_property("AgentProfile", "MiddleClassCarAgent")
    ctrl = xosc.Controller("driver", props)
    src = tmp_path / "ctrl.xosc"
    write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)}, controllers={"A": ctrl})
    case = import_scenario(src)
    note = case.provenance["vehicles[0]"]
    assert "controller 'driver' (AgentProfile=MiddleClassCarAgent) declared and not used" in note


def test_a_crash_sooner_than_5_s_gets_a_lead_in(tmp_path):
    # the same crossing 2 s closer to the junction: first contact before 5 s; the case starts
    # 5 s before it, both motions extended back at their start speed, and the provenance says so
    src = tmp_path / "soon.xosc"
    write_scenario(src, {"A": car("A", 1400), "B": car("B", 1200)})
    far = import_scenario(src)
    text = src.read_text(encoding="utf-8")
    text = text.replace('x="-80.0"', 'x="-56.0"').replace('y="-60.0"', 'y="-42.0"')
    src.write_text(text, encoding="utf-8")
    near = import_scenario(src)
    assert near.collision.first_contact_time == pytest.approx(5.0, abs=1e-3)
    assert "extended" in near.provenance["lead_in"]
    # the same crash: the configuration at first contact is the same as the far start's
    for u, w in zip(far.collision.vehicles, near.collision.vehicles, strict=True):
        assert math.dist(u.position, w.position) < 1e-6 and u.heading == pytest.approx(w.heading)


# --------------------------------------------------------------------------------------------
# A crash re-simulation: two timed polylines at 100 Hz, positions rounded to 1 cm
# --------------------------------------------------------------------------------------------

BOX = (BOX_X, 4.5, 1.8)  # box centre ahead of the rear axle, length, width (scenariogeneration car)


def _truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rear-axle poses (x, y, h) of the two cars, in closed form (Fresnel integrals for the
    clothoid). A: along y = -1.75 from x = -58 at 14 m/s, braking at 6 m/s^2 from t = 3 s.
    B: north along x = 1.75 at 8 m/s from y = -40; from y = -10 a left turn: a clothoid of
    10 m into a circle of radius 15 m."""
    tb = np.clip(t - 3.0, 0.0, 14.0 / 6.0)
    sa = 14.0 * np.minimum(t, 3.0) + 14.0 * tb - 3.0 * tb**2
    a = np.stack([-58.0 + sa, np.full_like(t, -1.75), np.zeros_like(t)], axis=1)
    sb = 8.0 * t
    radius, spiral = 15.0, 10.0
    scale = math.sqrt(math.pi * spiral * radius)
    u = np.clip(sb - 30.0, 0.0, spiral)
    fs, fc = special.fresnel(u / scale)
    x, y, h = 1.75 - scale * fs, -10.0 + scale * fc, math.pi / 2 + u**2 / (2 * spiral * radius)
    straight = sb < 30.0
    x, y = np.where(straight, 1.75, x), np.where(straight, -40.0 + sb, y)
    # the circle after the clothoid
    fs1, fc1 = special.fresnel(spiral / scale)
    x1, y1, h1 = 1.75 - scale * fs1, -10.0 + scale * fc1, math.pi / 2 + spiral / (2 * radius)
    cx, cy = x1 - radius * math.sin(h1), y1 + radius * math.cos(h1)
    phi = np.maximum(sb - 30.0 - spiral, 0.0) / radius
    on_arc = sb > 30.0 + spiral
    x = np.where(on_arc, cx + radius * np.sin(h1 + phi), x)
    y = np.where(on_arc, cy - radius * np.cos(h1 + phi), y)
    h = np.where(on_arc, h1 + phi, h)
    return a, np.stack([x, y, h], axis=1)


def _cog_curvature(truth, d: float, t: np.ndarray) -> np.ndarray:
    """|curvature| of the CoG's path (d ahead of the rear axle), by finite differences of the
    exact poses on a 1 ms grid."""
    fine = np.arange(t[0], t[-1], 0.001)
    poses = truth(fine)
    x = poses[:, 0] + d * np.cos(poses[:, 2])
    y = poses[:, 1] + d * np.sin(poses[:, 2])
    dx, dy = np.gradient(x, fine), np.gradient(y, fine)
    ddx, ddy = np.gradient(dx, fine), np.gradient(dy, fine)
    return np.abs(dx * ddy - dy * ddx) / np.maximum(np.hypot(dx, dy), 1e-9) ** 3


def _boxes(pose: np.ndarray):
    cx, length, width = BOX
    x, y, h = pose
    local = [(cx + length / 2, -width / 2), (cx + length / 2, width / 2),
             (cx - length / 2, width / 2), (cx - length / 2, -width / 2)]  # fmt: skip
    return shapely.Polygon(
        [(x + u * math.cos(h) - v * math.sin(h), y + u * math.sin(h) + v * math.cos(h))
         for u, v in local]
    )  # fmt: skip


def _truth_contact() -> float:
    """First contact of the two boxes: the first touch on a 1 ms grid, then bisection."""
    grid = np.arange(0.0, 8.0, 0.001)
    ga, gb = _truth(grid)
    k = next(k for k in range(len(grid)) if _boxes(ga[k]).intersects(_boxes(gb[k])))
    assert k > 0
    lo, hi = grid[k - 1], grid[k]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        a, b = _truth(np.array([mid]))
        lo, hi = (lo, mid) if _boxes(a[0]).intersects(_boxes(b[0])) else (mid, hi)
    return float(hi)


def test_a_100_hz_crash_resimulation_collides_where_its_data_ends(tmp_path):
    t_contact = _truth_contact()
    t = np.round(np.arange(0.0, t_contact + 0.005, 0.01), 10)  # 100 Hz up to the contact
    truth_a, truth_b = _truth(t)
    ents = {"A": car("A", 1400), "B": car("B", 1200)}
    events = []
    for name, truth in (("A", truth_a), ("B", truth_b)):
        verts = [xosc.WorldPosition(round(x, 2), round(y, 2), 0, round(h, 2))
                 for x, y, h in truth]  # fmt: skip  # 1 cm and 0.01 rad, as recorded data
        traj = xosc.Trajectory(f"{name} recorded", False)
        traj.add_shape(xosc.Polyline(t.tolist(), verts))
        follow = xosc.FollowTrajectoryAction(
            traj, xosc.FollowingMode.position, xosc.ReferenceContext.absolute, 1, 0
        )
        events.append((f"{name} replay", name, follow, time_trigger(f"{name} t", 0.0)))
    src = tmp_path / "resim.xosc"
    write_scenario(src, ents, events=events)
    text = src.read_text(encoding="utf-8")
    for name, truth in (("A", truth_a), ("B", truth_b)):  # Init places them where data starts
        x, y, h = truth[0]
        (sx, sy, sh), _ = START[name]
        text = text.replace(f'x="{sx}" y="{sy}" z="0" h="{sh}"', f'x="{x}" y="{y}" z="0" h="{h}"')
    src.write_text(text, encoding="utf-8")
    case = import_scenario(src)
    lead = 0.0  # a lead-in if the contact came before 5 s: the provenance says how long
    if t_contact < 5.0:
        lead = float(re.search(r"extended ([\d.]+) s", case.provenance["lead_in"]).group(1))
    # it collides where its data ends: first contact within 20 ms of the recorded contact
    assert abs(case.collision.first_contact_time - lead - t_contact) < 0.02
    # and follows the data: the CoG (d ahead of the recorded rear axle) within 2 cm of the
    # truth at every sample, the speed within 0.2 m/s, no curvature beyond the CoG's own
    d = (1 - vehicle_ratios()[0]) * WHEELBASE
    for i, truth in enumerate((truth_a, truth_b)):
        m = case.motion(i)
        x, y, h = m.pose_at(t + lead)
        cog = truth[:, :2] + d * np.column_stack([np.cos(truth[:, 2]), np.sin(truth[:, 2])])
        assert np.hypot(x - cog[:, 0], y - cog[:, 1]).max() < 0.02, i
        kappa = np.abs(m.path.curvature_at(m.distance_at(t + lead)))
        true_kappa = _cog_curvature(lambda tt, i=i: _truth(tt)[i], d, t)
        assert kappa.max() < 1.1 * true_kappa.max() + 0.01, (i, kappa.max(), true_kappa.max())
    speed_a = case.motion(0).speed_at(t + lead)
    true_a = np.maximum(np.where(t < 3.0, 14.0, 14.0 - 6.0 * (t - 3.0)), 0.0)
    err = np.abs(speed_a - true_a)[(t > 0.3) & (t < t_contact - 0.3)]
    calm = (np.abs(t - 3.0) > 0.5)[(t > 0.3) & (t < t_contact - 0.3)]
    # where the deceleration jumps by 6 m/s^2 the fitted speed rounds the kink: about
    # jump x knot span / 8 (0.47 s knots: 0.35 m/s at most); elsewhere within 0.1 m/s
    assert err.max() < 0.35 and err[calm].max() < 0.1, (err.max(), err[calm].max())
    assert "sampled" in case.provenance["vehicles[0]"]
    # and a CMS can brake on it
    assert simulate(case, "cms-1").trigger_time is not None


def test_an_unreadable_file_gives_one_line(tmp_path, capsys):
    src = tmp_path / "empty.xosc"
    src.write_bytes(b"\x00\x01 not xml")
    code, out, err = run_cli(capsys, "cases", "--import", str(src))
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "not well-formed XML" in err
