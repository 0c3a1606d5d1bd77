"""Case files: the shipped library, the consistency of every case, round trips, broken files."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.case.schema import (
    DEFAULT_CASE_ID,
    CaseError,
    default_case_path,
    dumps_case,
    library_dir,
    save_case,
)
from crashviz.case.tools import (
    HEADING_TOL_DEG,
    POSITION_TOL,
    case_impact,
    collision_outlines,
    complete_case,
    load_case,
    load_cases,
    loads_case,
    validate_case,
    validate_file,
)
from crashviz.core.units import deg, wrap_angle

BROKEN = Path(__file__).parent / "data" / "broken_cases"
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def library():
    return load_cases()


def test_every_shipped_case_validates(library):
    files = sorted(library_dir().glob("*.toml"))
    assert len(files) >= 32
    for f in files:
        assert validate_file(f) == [], f
    assert len(library) == len(files)
    assert len({c.id for c in library}) == len(library)
    for f in files:
        assert load_case(f).id == f.stem  # file names are the ids


def test_precrash_motion_reaches_the_collision_configuration(library):
    for case in library:
        c = case.collision
        assert c.first_contact_time >= 5.0
        assert c.time == pytest.approx(c.first_contact_time + c.penetration_time, abs=1e-12)
        for i, m in enumerate(case.motions()):
            cv = c.vehicles[i]
            x, y, h = (float(a) for a in m.pose_at(c.time))
            assert math.hypot(x - cv.position[0], y - cv.position[1]) < POSITION_TOL, case.id
            assert abs(deg(wrap_angle(h - cv.heading))) < HEADING_TOL_DEG, case.id
            # the stored state is the first-contact state moved on at constant velocity and yaw rate
            x0, y0, h0, vx, vy, w = (float(a) for a in m.state_at(c.first_contact_time))
            dt = c.penetration_time
            np.testing.assert_allclose(cv.position, (x0 + vx * dt, y0 + vy * dt), atol=1e-9)
            np.testing.assert_allclose(
                [cv.heading, *cv.velocity, cv.yaw_rate], [h0 + w * dt, vx, vy, w], atol=1e-9
            )
            # paths reach >= 60 m past the collision so a simulation can drive through the junction
            assert m.path.length - float(m.distance_at(c.time)) >= 60.0, case.id


def test_first_contact_is_the_first_touch_checked_with_shapely(library):
    for case in library:
        motions = case.motions()
        t_fc = case.collision.first_contact_time

        def polys(t, case=case, motions=motions):
            """Both outlines at time ``t`` (a scalar or an array of times), as shapely
            polygons: one per time, built and tested against each other in one array call."""
            return [shapely.polygons(case.outline(i, *motions[i].pose_at(t))) for i in range(2)]

        ts = np.linspace(0.0, t_fc - 1e-4, 200)
        early = shapely.intersects(*polys(ts))
        assert not early.any(), (case.id, ts[early])
        a, b = polys(t_fc)
        assert a.distance(b) < 1e-6, case.id
        a, b = polys(t_fc + 1e-3)
        assert a.intersection(b).area > 0.0, case.id
        # overlap at the collision configuration (the geometric rule needs it)
        o1, o2 = collision_outlines(case)
        assert shapely.Polygon(o1).intersection(shapely.Polygon(o2)).area > 0.0


def test_library_mix_is_table_one_like_and_computed(library):
    from crashviz.model.contact import geometric_contact

    counts = {}
    for case in library:
        r = case_impact(case)
        assert not r.separating
        key = (case.collision.contact.rule, bool(r.sliding))
        counts[key] = counts.get(key, 0) + 1
        if case.collision.contact.rule == "manual":
            geo = geometric_contact(*collision_outlines(case))
            d = math.hypot(*(np.array(case.collision.contact.poi) - np.array(geo.poi)))
            assert 0.1 <= d <= 0.6, case.id
    full = counts.get(("manual", False), 0) + counts.get(("geometric", False), 0)
    sliding = counts.get(("manual", True), 0) + counts.get(("geometric", True), 0)
    assert 17 <= full <= 23 and 9 <= sliding <= 15, counts
    manual = counts.get(("manual", False), 0) + counts.get(("manual", True), 0)
    assert abs(manual - len(library) / 2) <= 3, counts
    assert {c.family for c in library} == {"tap", "scp"}
    assert any(c.occluders for c in library) and any(not c.occluders for c in library)


def test_default_case_is_an_obstructed_sliding_manual_crossing(library):
    path = default_case_path()
    assert path.is_file() and path.stem == DEFAULT_CASE_ID
    case = load_case(path)
    assert case.family == "scp" and case.occluders and case.collision.contact.rule == "manual"
    assert case_impact(case).sliding
    assert DEFAULT_CASE_ID in (library_dir() / "README.md").read_text()


def test_library_round_trips_losslessly_through_toml_and_json(library, tmp_path):
    for case in library:
        for fmt in ("toml", "json"):
            assert loads_case(dumps_case(case, fmt), fmt) == case
    save_case(library[0], tmp_path / "a.json")
    save_case(load_case(tmp_path / "a.json"), tmp_path / "a.toml")
    assert load_case(tmp_path / "a.toml") == library[0]


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=25, deadline=None)
@given(finite, finite, st.text(max_size=30))
def test_any_float_and_text_survive_the_toml_writer(x, y, text):
    case = load_case(default_case_path())
    occ = msgspec.structs.replace(
        case.occluders[0], name=text, polygon=[(x, y), (1.0, 2.0), (3.0, -1.0)]
    )
    case = msgspec.structs.replace(case, description=text, occluders=[occ, *case.occluders[1:]])
    for fmt in ("toml", "json"):
        back = msgspec.convert(msgspec.to_builtins(case), type(case))  # what the writer sees
        text_out = dumps_case(back, fmt)
        data = (
            msgspec.toml.decode(text_out.encode())
            if fmt == "toml"
            else msgspec.json.decode(text_out.encode())
        )
        assert msgspec.convert(data, type(case)) == case


def _expected(path: Path) -> list[str]:
    return [
        ln[len("# expect: ") :].strip()
        for ln in path.read_text().splitlines()
        if ln.startswith("# expect: ")
    ]


def test_broken_files_give_the_expected_messages():
    files = sorted(BROKEN.glob("*.toml")) + sorted(BROKEN.glob("*.json"))
    assert len(files) >= 20
    for f in files:
        problems = validate_file(f)
        expected = _expected(f) or [
            "vehicles[0].mass: must be > 0"
        ]  # the JSON file has no comments
        assert len(problems) == len(expected), (f.name, problems)
        for e in expected:
            assert any(e in p for p in problems), (f.name, e, problems)
        for p in problems:
            assert p.startswith(f"{f.name}: ") or f.name in p.split(": ")[0], p  # names the file
        with pytest.raises(CaseError):
            load_case(f)


def test_independent_problems_are_all_listed(tmp_path):
    from crashviz.case.schema import toml_dumps

    d = msgspec.to_builtins(load_case(default_case_path()))
    d["vehicles"][0]["foo"] = 1
    d["vehicles"][1]["wheelbase"] = "x"
    f = tmp_path / "x.toml"
    f.write_text(toml_dumps(d))
    problems = validate_file(f)
    # structure first: both structural problems (in different vehicles) are listed
    assert any("vehicles[0].foo: unknown field" in p for p in problems)
    assert any("vehicles[1].wheelbase: expected float, got str" in p for p in problems)
    d = msgspec.to_builtins(load_case(default_case_path()))
    d["vehicles"][0]["mass"] = -1.0
    d["collision"]["restitution"] = 2.0
    f.write_text(toml_dumps(d))
    problems = validate_file(f)
    assert len(problems) == 2
    assert any("vehicles[0].mass: must be > 0" in p for p in problems)
    assert any("collision.restitution: must be in [0, 1]" in p for p in problems)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "crashviz", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_validate_command_lists_every_broken_file_and_exits_2():
    r = _cli("validate", "cases", str(BROKEN))
    assert r.returncode == 2
    for f in BROKEN.glob("*.toml"):
        assert f.name in r.stdout
    assert "cases/01_tap_slide_geometric.toml: ok" in r.stdout
    ok = _cli("validate", "-q", "cases")
    assert ok.returncode == 0 and ok.stdout == ""
    missing = _cli("validate", "no/such/file.toml")
    assert missing.returncode == 2 and "no/such/file.toml" in missing.stderr


def test_cases_summary_command_prints_the_computed_mix(library):
    import json

    r = _cli("cases", "--summary", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["mix"]["sum"]["sum"] == len(library)
    by_id = {row["id"]: row for row in out["cases"]}
    for case in library[:5]:
        assert by_id[case.id]["sliding"] == bool(case_impact(case).sliding)
    text = _cli("cases", "--summary")
    assert "geometric rule" in text.stdout and "manual POI" in text.stdout
    assert _cli("cases", str(BROKEN)).returncode == 2


@pytest.mark.slow
def test_generator_is_deterministic_and_matches_the_committed_files():
    from crashviz.case.generate import (
        build_case,
        generate,
        library_slots,
        same_file,
        vehicle_catalogue,
    )

    files = generate()
    for name, text in files.items():
        assert same_file(name, (library_dir() / name).read_text(encoding="utf-8"), text), name
    cat = vehicle_catalogue()
    slot = library_slots()[3]
    assert build_case(slot, cat) == build_case(slot, cat)


def test_complete_case_recomputes_a_library_configuration():
    case = load_case(default_case_path())
    d = msgspec.to_builtins(case)
    for k in ("time", "first_contact_time", "vehicles"):
        d["collision"].pop(k)
    done = complete_case(d)
    assert done.collision.first_contact_time == pytest.approx(
        case.collision.first_contact_time, abs=1e-9
    )
    for a, b in zip(done.collision.vehicles, case.collision.vehicles, strict=True):
        np.testing.assert_allclose(
            [*a.position, a.heading, *a.velocity, a.yaw_rate],
            [*b.position, b.heading, *b.velocity, b.yaw_rate],
            atol=1e-8,
        )


@pytest.mark.slow
def test_the_hand_written_example_in_the_docs_completes_and_validates(tmp_path):
    doc = (ROOT / "docs" / "cases.md").read_text()
    block = doc.split("## Writing a case by hand")[1].split("```toml\n")[1].split("```")[0]
    case = complete_case(msgspec.toml.decode(block.encode()), name="docs/cases.md")
    assert validate_case(case) == []
    assert case.collision.first_contact_time > 5.0
    src = tmp_path / "hand.toml"
    src.write_text(block)
    out = tmp_path / "full.toml"
    r = _cli("cases", "--complete", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert load_case(out) == case
    # a case whose vehicles never meet cannot be completed
    never = block.replace("initial = 9.72", "initial = 0.0")
    src.write_text(never)
    r = _cli("cases", "--complete", str(src))
    assert r.returncode == 2 and "never touch" in r.stderr


def test_library_comparison_tolerates_last_digit_noise_and_nothing_else():
    from crashviz.case.generate import same_file

    name = "15_scp_farside_obstructed_slide_manual.toml"
    text = (library_dir() / name).read_text(encoding="utf-8")
    value = "road_friction = 0.77"
    assert value in text
    assert same_file(name, text, text.replace(value, "road_friction = 0.7700000000001"))
    assert not same_file(name, text, text.replace(value, "road_friction = 0.7701"))
    assert not same_file(name, text, text.replace('rule = "manual"', 'rule = "geometric"'))
    assert not same_file(name, text, text.replace("# Synthetic", "# synthetic", 1))
    assert not same_file("README.md", "a 0.77", "a 0.7700000000001")


def _with_occluder(tmp_path: Path, polygon, index: int = 0) -> Path:
    """The obstructed library case with occluder ``index`` replaced by ``polygon``."""
    from crashviz.case.schema import toml_dumps

    d = msgspec.to_builtins(
        load_case(library_dir() / "15_scp_farside_obstructed_slide_manual.toml")
    )
    assert len(d["occluders"]) > index
    d["occluders"][index]["polygon"] = [list(map(float, p)) for p in polygon]
    f = tmp_path / "x.toml"
    f.write_text(toml_dumps(d))
    return f


@pytest.mark.parametrize("orbit", [1, -1])
def test_non_convex_occluders_validate(tmp_path, orbit):
    """An L- or U-shaped building is a simple polygon: accepted (the run-out and the sensor
    handle non-convex occluders), in either orbit direction."""
    ell = [[-40, 30], [-30, 30], [-30, 34], [-36, 34], [-36, 40], [-40, 40]][::orbit]
    u = [[-40, 45], [-31, 45], [-31, 53], [-34, 53], [-34, 48], [-37, 48], [-37, 53], [-40, 53]]
    for poly in (ell, u[::orbit]):
        f = _with_occluder(tmp_path, poly)
        assert validate_file(f) == []
        assert not shapely.Polygon(poly).equals(shapely.Polygon(poly).convex_hull)


@pytest.mark.parametrize(
    ("polygon", "message"),
    [
        (
            [[-20, 20], [-18, 22], [-18, 20], [-20, 22]],
            "self-intersecting (edges meet at (-19, 21))",
        ),
        # a figure eight whose loops share a vertex
        (
            [[0, 0], [2, 0], [1, 1], [2, 2], [0, 2], [1, 1]],
            "self-intersecting (edges meet at (1, 1))",
        ),
        ([[0, 0], [1, 0], [0, 0], [1, 0]], "a polygon needs >= 3 distinct vertices, got 2"),
        ([[0, 0], [1, 0], [1, 0], [1, 0], [0, 0]], "a polygon needs >= 3 distinct vertices, got 2"),
        ([[0, 0], [1, 0], [2, 0]], "must have a positive area (the vertices lie on one line)"),
    ],
)
def test_bad_occluders_are_refused_naming_file_and_field(tmp_path, polygon, message):
    f = _with_occluder(tmp_path, polygon, index=1)
    assert validate_file(f) == [f"{f}: occluders[1].polygon: {message}"]
    r = _cli("validate", str(f))
    assert r.returncode == 2
    assert r.stdout.splitlines() == [f"{f}: occluders[1].polygon: {message}"]


def _with_segments(tmp_path: Path, edit) -> Path:
    """The default case with ``edit`` applied to vehicle 1's path segments (a list of dicts)."""
    from crashviz.case.schema import toml_dumps

    d = msgspec.to_builtins(load_case(default_case_path()))
    segs = d["precrash"][0]["path"]["segments"]
    edit(segs)
    f = tmp_path / "x.toml"
    f.write_text(toml_dumps(d))
    return f


def test_corners_validate_between_two_segments_and_round_trip(tmp_path):
    """A corner after the collision (the motion up to it unchanged) is a valid case: polyline
    legs as OpenSCENARIO means them; it round-trips through TOML as kind = "corner"."""

    def add(segs):
        line = {"kind": "line", "length": 5.0}
        segs.extend(
            [{"kind": "corner", "angle": -2.5}, line, {"kind": "corner", "angle": 0.3}, line]
        )

    f = _with_segments(tmp_path, add)
    assert 'kind = "corner"' in f.read_text()
    assert validate_file(f) == []
    case = load_case(f)
    assert [type(s).__name__ for s in case.precrash[0].path.segments][-4:] == [
        "CornerSegment", "LineSegment", "CornerSegment", "LineSegment"
    ]  # fmt: skip
    assert loads_case(dumps_case(case, "toml"), "toml") == case


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (lambda s: s.extend([{"kind": "corner", "angle": 3.2}, {"kind": "line", "length": 1.0}]),
         "segments[{n}].angle", "must be finite with |angle| < pi (less than a half turn)"),
        (lambda s: s.insert(0, {"kind": "corner", "angle": 0.1}),
         "segments[0]", "a path cannot start with a corner: turn its heading instead"),
        (lambda s: s.append({"kind": "corner", "angle": 0.1}),
         "segments[{n}]", "a path cannot end with a corner: it would turn nothing but the "
         "straight extension beyond the end"),
        (lambda s: s.extend([{"kind": "corner", "angle": 0.1}, {"kind": "corner", "angle": 0.2},
                             {"kind": "line", "length": 1.0}]),
         "segments[{m}]", "two corners in a row: merge them into one (add the angles)"),
    ],
)  # fmt: skip
def test_misplaced_or_half_turn_corners_are_refused(tmp_path, edit, field, message):
    n = len(load_case(default_case_path()).precrash[0].path.segments)
    f = _with_segments(tmp_path, edit)
    where = field.format(n=n, m=n + 1)
    assert f"{f}: precrash[0].path.{where}: {message}" in validate_file(f)
