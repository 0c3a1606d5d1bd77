"""The fit to recorded rest positions, on the real post-crash physics: a library case whose
wheels lock after the impact, with the rest poses its own run-out produces recorded in the case,
must give its speeds back from a wrong start; and ``crashviz fit`` (JSON contract, exit 2 on bad
input)."""

from __future__ import annotations

import json
import math

import msgspec
import numpy as np
import pytest

from crashviz.analysis.reconstruct import fit, from_case, post_crash, recorded_rest
from crashviz.case.schema import RestPose, RunOutSetting, save_case
from crashviz.case.tools import load_case, validate_file
from crashviz.cli.main import main
from crashviz.core.resources import library_dir

DEFAULT = "15_scp_farside_obstructed_slide_manual"
CONTRACT = {
    "case",
    "vary",
    "start",
    "fitted",
    "rest",
    "rest_error_m",
    "rest_error_deg",
    "converged",
    "evaluations",
}
ADDED = {
    "tolerance",
    "optimizer_status",
    "optimizer_message",
    "starts",
    "uncertainty",
    "measurement_error",
    "identifiable",
    "condition_number",
    "identifiability_note",
    "contact",
    "impact",
}
SHIPPED = (
    "04_tap_slide_geometric",
    "21_scp_nearside_full_manual",
    "24_scp_nearside_obstructed_full_manual",
    "31_scp_farside_obstructed_full_geometric",
)


def locked_case_with_rest(case_id: str = DEFAULT):
    """The library case with locked wheels after the impact and the rest poses of its own
    post-crash phase recorded as the scene's."""
    case = load_case(library_dir() / f"{case_id}.toml")
    col = msgspec.structs.replace(case.collision, runout=[RunOutSetting(wheels="locked")] * 2)
    case = msgspec.structs.replace(case, collision=col)
    rest = post_crash(from_case(case), record=False).rest
    vehicles = [
        msgspec.structs.replace(
            cv, rest=RestPose(position=(float(r[0]), float(r[1])), heading=float(r[2]))
        )
        for cv, r in zip(case.collision.vehicles, rest, strict=True)
    ]
    col = msgspec.structs.replace(case.collision, vehicles=vehicles)
    return msgspec.structs.replace(case, collision=col), rest


@pytest.fixture(scope="module")
def scene():
    return locked_case_with_rest()


@pytest.fixture(scope="module")
def scene_file(scene, tmp_path_factory):
    path = tmp_path_factory.mktemp("fit") / "scene.toml"
    save_case(scene[0], path)
    assert validate_file(path) == []
    return path


def test_fit_recovers_the_speeds_from_a_wrong_start(scene):
    case, rest = scene
    rec = from_case(case)
    true = (rec.speed(0), rec.speed(1))
    start = {"speed1": 1.2 * true[0], "speed2": 0.85 * true[1]}
    assert np.allclose(recorded_rest(case), rest)
    r = fit(rec, recorded_rest(case), start=start)
    assert r.converged
    assert r.start == start
    for i, name in enumerate(("speed1", "speed2")):
        assert abs(r.fitted[name] - true[i]) < 0.01 * true[i], (name, r.fitted, true)
        assert r.reconstruction.speed(i) == pytest.approx(r.fitted[name])
    assert max(r.rest_error_m) < 0.05
    assert np.allclose(r.rest[:, :2], rest[:, :2], atol=0.05)
    assert r.evaluations < 200  # 9 short starts, the refinement and the Jacobian of the sd
    assert r.reconstruction.edited == {"speed1", "speed2"}
    assert set(r.to_dict()) == CONTRACT | ADDED


def test_fit_defaults_to_the_case_rest_and_leaves_out_an_unrecorded_vehicle(scene):
    case, rest = scene
    rec = from_case(case)
    only1 = rest.copy()
    only1[1] = np.nan
    r = fit(rec, only1, vary=["speed1"], start={"speed1": 0.9 * rec.speed(0)})
    assert r.fitted["speed1"] == pytest.approx(rec.speed(0), rel=0.01)
    assert math.isnan(r.rest_error_m[1]) and math.isnan(r.rest_error_deg[1])
    d = r.to_dict()
    assert d["rest_error_m"][1] is None and d["rest_error_deg"][1] is None
    json.dumps(d, allow_nan=False)
    # without ``recorded`` the case's own rest poses are the target (already a perfect fit)
    r0 = fit(rec)
    assert max(r0.rest_error_m) < 1e-6 and r0.converged


def test_fit_poi_and_restitution_keep_their_bounds(scene):
    case, rest = scene
    rec = from_case(case)
    r = fit(rec, rest, vary=("restitution", "poi"), start={"restitution": 0.0})
    assert 0.0 <= r.fitted["restitution"] <= 1.0
    assert len(r.fitted["poi"]) == 2
    assert r.to_dict()["fitted"]["poi"] == r.fitted["poi"]


def test_fit_bad_input_raises_one_line(scene):
    case, rest = scene
    rec = from_case(case)
    with pytest.raises(ValueError, match="unknown quantity 'speed3'"):
        fit(rec, rest, vary=("speed3",))
    with pytest.raises(ValueError, match="no rest position"):
        fit(rec, np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="no rest position recorded"):
        fit(from_case(load_case(library_dir() / f"{DEFAULT}.toml")))
    with pytest.raises(ValueError, match="not varied"):
        fit(rec, rest, start={"friction": 0.3})
    with pytest.raises(ValueError, match="outside"):
        fit(rec, rest, vary=("restitution",), start={"restitution": 1.5})


# --------------------------------------------------------------------------------------------
# crashviz fit
# --------------------------------------------------------------------------------------------


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(["fit", *argv])
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out.out, out.err


def test_cli_json_is_the_contract(capsys, scene, scene_file):
    case, rest = scene
    rec = from_case(case)
    start = f"speed1={1.2 * rec.speed(0)},speed2={0.85 * rec.speed(1)}"
    code, out, err = run_cli(capsys, str(scene_file), "--start", start, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert set(d) == CONTRACT | ADDED  # every old key kept
    assert d["tolerance"] == {"position_m": 0.1, "heading_deg": 1.0}
    assert set(d["uncertainty"]) == set(d["identifiable"]) == {"speed1", "speed2"}
    assert d["impact"]["contact_source"] == "case" and d["contact"] == "auto"
    assert d["starts"] == 9 and isinstance(d["optimizer_status"], int)
    assert d["case"] == case.id and d["vary"] == ["speed1", "speed2"]
    assert d["fitted"]["speed1"] == pytest.approx(rec.speed(0), rel=0.01)
    assert d["fitted"]["speed2"] == pytest.approx(rec.speed(1), rel=0.01)
    assert np.allclose(d["rest"], rest, atol=0.05) and d["converged"] is True
    assert isinstance(d["evaluations"], int)


def test_cli_text_and_rest_file(capsys, tmp_path, scene):
    _, rest = scene
    f = tmp_path / "rest.json"
    f.write_text(json.dumps([{"position": list(rest[0, :2]), "heading": rest[0, 2]}, None]))
    # the library case records no rest: --rest supplies it (vehicle 2 not recorded)
    code, out, err = run_cli(capsys, DEFAULT, "--rest", str(f), "--vary", "speed1")
    assert code == 0, err
    assert "speed1" in out and "km/h" in out and "not recorded" in out
    assert "converged" in out and "post-crash runs" in out


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        ((DEFAULT,), "collision.vehicles[].rest: no recorded rest position"),
        (("SCENE", "--vary", "speed1,mass1"), "--vary mass1: unknown quantity"),
        (("SCENE", "--start", "speed1"), "--start speed1: expected NAME=VALUE"),
        (("SCENE", "--start", "speed1=fast"), "--start speed1: 'fast' is not a number"),
        (("SCENE", "--start", "poi=1"), "--start poi: not varied"),
        (("SCENE", "--vary", "poi", "--start", "poi=1"), "--start poi: expected x:y"),
        (("SCENE", "--vary", "restitution", "--start", "restitution=2"), "--start: restitution"),
        (("SCENE", "--rest", "REST"), "REST: [1].heading: missing"),
        (("SCENE", "--rest", "BADJSON"), "BADJSON: malformed JSON"),
        (("SCENE", "--rest", "NOFILE"), "--rest NOFILE: no such file"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(capsys, tmp_path, scene_file, argv, expect):
    rest = tmp_path / "rest.json"
    rest.write_text('[{"position": [1, 2], "heading": 0}, {"position": [3, 4]}]')
    bad = tmp_path / "bad.json"
    bad.write_text("[{")
    subs = {
        "SCENE": str(scene_file),
        "REST": str(rest),
        "BADJSON": str(bad),
        "NOFILE": str(tmp_path / "none.json"),
    }
    argv = tuple(subs.get(a, a) for a in argv)
    for k, v in subs.items():
        expect = expect.replace(k, v)
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and expect in err, err


# ------------------------------------------------------------------ issue 23: a truthful fit
def _library(case_id):
    return load_case(library_dir() / f"{case_id}.toml")


def _simulated_rest(case, mode):
    """The rest poses of the forward simulation's baseline at the case's speeds."""
    from crashviz.sim.simulate import SimParams, simulate

    r = simulate(case, "baseline", SimParams(record=False, contact=mode))
    rest = r.rest.copy()
    rest[~np.asarray(r.runout.at_rest)] = np.nan  # a vehicle still moving has no rest pose
    return rest, r


@pytest.mark.parametrize(
    ("case_id", "mode"),
    [
        ("21_scp_nearside_full_manual", "auto"),
        ("21_scp_nearside_full_manual", "rule"),
        ("04_tap_slide_geometric", "case"),
        ("04_tap_slide_geometric", "rule"),
    ],
)
def test_simulate_then_fit_recovers_the_speeds(case_id, mode):
    case = _library(case_id)
    rest, sim = _simulated_rest(case, mode)
    rec = from_case(case)
    true = (rec.speed(0), rec.speed(1))
    start = {"speed1": 1.2 * true[0], "speed2": 0.8 * true[1]}
    r = fit(rec, rest, start=start, contact=mode)
    assert r.converged and r.contact == mode
    assert r.post.contact_source == sim.contact_source
    for i, name in enumerate(("speed1", "speed2")):
        assert r.fitted[name] == pytest.approx(true[i], rel=0.01), (name, r.fitted, true)
    assert r.starts == 9 and r.evaluations > r.starts


def test_a_far_start_recovers_or_says_not_converged():
    case = _library("04_tap_slide_geometric")
    rec = from_case(case)
    rest, _ = _simulated_rest(case, "auto")
    true = (rec.speed(0), rec.speed(1))
    r = fit(rec, rest, start={"speed1": 1.3 * true[0], "speed2": 0.75 * true[1]})
    recovered = all(
        abs(r.fitted[n] / true[i] - 1.0) < 0.01 for i, n in enumerate(("speed1", "speed2"))
    )
    assert r.converged == (max(r.rest_error_m) <= 0.1 and max(r.rest_error_deg) <= 1.0)
    assert recovered or not r.converged


def test_an_impossible_target_is_not_converged(capsys, tmp_path):
    case = _library("04_tap_slide_geometric")
    rest, _ = _simulated_rest(case, "auto")
    far = rest.copy()
    far[:, :2] += 200.0  # 200 m from anywhere the run-out can end at these headings
    r = fit(from_case(case), far)
    assert not r.converged and r.to_dict()["converged"] is False
    assert min(r.rest_error_m) > 0.1
    f = tmp_path / "far.json"
    f.write_text(json.dumps([{"position": list(p[:2]), "heading": p[2]} for p in far]))
    code, out, err = run_cli(capsys, "04_tap_slide_geometric", "--rest", str(f))
    assert code == 0, err
    assert "NOT converged: residual" in out and "exceeds tolerance 0.1 m / 1 deg" in out


@pytest.mark.parametrize("case_id", SHIPPED)
def test_crashviz_fit_works_on_each_shipped_case(capsys, case_id):
    case = _library(case_id)
    assert recorded_rest(case) is not None
    assert "SYNTHETIC" in case.provenance["rest"]
    code, out, err = run_cli(capsys, case_id, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["case"] == case_id and d["converged"] is True
    assert all(d["identifiable"].values()) and d["identifiability_note"] == ""


@pytest.mark.slow
def test_uncertainty_scales_with_the_measurement_error():
    case = _library("21_scp_nearside_full_manual")
    rec = from_case(case)
    a = fit(rec, sigma=(0.2, 2.0))
    b = fit(rec, sigma=(0.1, 1.0))
    c = fit(rec, sigma=(0.02, 2.0))  # a more precise position alone shrinks it too
    assert a.fitted == b.fitted == c.fitted  # the errors weigh the covariance, not the fit
    for n in ("speed1", "speed2"):
        assert b.sd[n] == pytest.approx(0.5 * a.sd[n], rel=1e-9)  # sd is linear in the error
        assert 0.0 < c.sd[n] < a.sd[n]
    assert b.to_dict()["measurement_error"] == {"position_m": 0.1, "heading_deg": 1.0}


def test_more_unknowns_than_rest_numbers_are_not_identifiable():
    # one recorded vehicle gives three numbers; four unknowns cannot all be determined
    case = _library("24_scp_nearside_obstructed_full_manual")
    rest = recorded_rest(case)
    rest[1] = np.nan  # only vehicle 1's rest pose is known
    assert np.isfinite(rest[0]).all()
    r = fit(from_case(case), rest, vary=("speed1", "speed2", "restitution", "friction"))
    assert not all(r.identifiable.values())
    assert r.note.startswith("not identifiable from the recorded rest poses")
    assert r.condition > 1e8
    for n, ok in r.identifiable.items():
        if not ok:
            assert n in r.note
