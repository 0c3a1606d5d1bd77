"""`crashviz impact`: the JSON contract, its errors and the geometric option."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys

import pytest

from crashviz.cli.main import main
from crashviz.model.impact import VehicleState, impact

BASE = {
    "vehicles": [
        {"mass": 1500, "yaw_inertia": 2500, "position": [0, 0], "heading": 0,
         "velocity": [15, 0], "yaw_rate": 0},
        {"mass": 1200, "yaw_inertia": 2000, "position": [3.5, -1.5], "heading": 1.5708,
         "velocity": [0, 10], "yaw_rate": 0.1},
    ],
    "poi": [2.0, -0.5], "contact_plane_angle": 0.3, "restitution": 0.1, "friction": 0.5,
}  # fmt: skip
GEOMETRY = [
    {"length": 4.5, "width": 1.8, "cog_to_front": 2.2},
    {"length": 4.2, "width": 1.7, "cog_to_front": 2.0},
]


def run(tmp_path, capsys, payload, raw=None):
    f = tmp_path / "in.json"
    f.write_text(raw if raw is not None else json.dumps(payload))
    code = main(["impact", str(f)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_contract_keys_and_values_match_the_model(tmp_path, capsys):
    code, out, err = run(tmp_path, capsys, BASE)
    assert code == 0 and err == ""
    (res,) = json.loads(out)
    for key in (
        "sliding",
        "separating",
        "poi",
        "contact_plane_angle",
        "impulse",
        "energy_loss",
        "vehicles",
    ):
        assert key in res
    for v in res["vehicles"]:
        for key in ("velocity_post", "yaw_rate_post", "delta_v", "delta_v_abs", "pdof_deg"):
            assert key in v
    vs = [VehicleState(d["mass"], d["yaw_inertia"], tuple(d["position"]), d["heading"],
                       tuple(d["velocity"]), d["yaw_rate"]) for d in BASE["vehicles"]]  # fmt: skip
    r = impact(
        vs[0], vs[1], poi=(2.0, -0.5), contact_plane_angle=0.3, restitution=0.1, friction=0.5
    )
    assert res["vehicles"][1]["delta_v_abs"] == r.delta_v_abs[1]
    assert res["impulse"] == list(r.impulse)


def test_list_input_gives_a_list_and_a_fixed_obstacle_is_accepted(tmp_path, capsys):
    wall = copy.deepcopy(BASE)
    wall["vehicles"][1] = {"fixed": True, "position": [3.5, -1.5], "heading": 0.0}
    code, out, _ = run(tmp_path, capsys, [BASE, wall])
    assert code == 0
    res = json.loads(out)
    assert len(res) == 2
    assert res[1]["vehicles"][1]["delta_v_abs"] == 0.0
    assert res[1]["vehicles"][0]["delta_v_abs"] > 0.0


def _broken(path, value):
    d = copy.deepcopy(BASE)
    obj = d
    for k in path[:-1]:
        obj = obj[k]
    if value is KeyError:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return d


@pytest.mark.parametrize(
    "payload, field, rule",
    [
        (_broken(["vehicles", 1, "mass"], -3), "vehicles[1].mass", "must be > 0"),
        (_broken(["vehicles", 0, "yaw_inertia"], 0), "vehicles[0].yaw_inertia", "must be > 0"),
        (_broken(["vehicles", 0, "mass"], KeyError), "vehicles[0].mass", "missing"),
        (_broken(["vehicles", 0, "mass"], "heavy"), "vehicles[0].mass", "must be a number"),
        (_broken(["restitution"], 1.5), "restitution", "must be in [0, 1]"),
        (_broken(["friction"], -0.1), "friction", "must be >= 0"),
        (_broken(["poi"], [1.0]), "poi", "must be a list of 2 numbers"),
        (_broken(["vehicles"], [BASE["vehicles"][0]]), "vehicles", "must be a list of 2"),
        (
            _broken(["vehicles", 1, "velocity"], [1, 2, 3]),
            "vehicles[1].velocity",
            "must be a list of 2",
        ),
        (_broken(["vehicles", 1, "masss"], 3), "vehicles[1].masss", "unknown key"),
        (_broken(["contact_plane_angle"], True), "contact_plane_angle", "must be a number"),
    ],
)
def test_bad_input_exits_2_with_one_line_naming_the_field(tmp_path, capsys, payload, field, rule):
    code, out, err = run(tmp_path, capsys, payload)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and f"{field}: {rule}" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "raw, expect",
    [
        ('{"vehicles": [1', "malformed JSON"),
        (
            json.dumps(BASE).replace('"friction": 0.5', '"friction": NaN'),
            "friction: must be finite",
        ),
        (
            json.dumps(BASE).replace('"yaw_rate": 0.1', '"yaw_rate": Infinity'),
            "vehicles[1].yaw_rate: must be finite",
        ),
        ("[" + json.dumps(BASE) + ", 3]", "[1]: must be a JSON object"),
    ],
)
def test_malformed_and_non_finite_input_is_rejected(tmp_path, capsys, raw, expect):
    code, out, err = run(tmp_path, capsys, None, raw=raw)
    assert code == 2 and out == "" and expect in err


def geometric(dx):
    d = copy.deepcopy(BASE)
    del d["contact_plane_angle"]
    d["poi"] = "geometric"
    d["penetration_time"] = 0.03
    for v, g in zip(d["vehicles"], GEOMETRY, strict=True):
        v.update(g)
    d["vehicles"][1]["position"] = [3.2 + dx, -1.8]
    return d


def test_geometric_poi_reports_the_rule_and_matches_the_contact_module(tmp_path, capsys):
    from crashviz.model.contact import advance_pose, geometric_contact
    from crashviz.model.vehicle import outline_world

    code, out, _ = run(tmp_path, capsys, geometric(0.0))
    assert code == 0
    (res,) = json.loads(out)
    assert res["contact"] is True and res["overlap_area"] > 0
    # independent recomputation: advance 30 ms, then the rule
    outlines = []
    for v, g in zip(BASE["vehicles"], GEOMETRY, strict=True):
        pos = [3.2, -1.8] if v is BASE["vehicles"][1] else v["position"]
        x, y, h = advance_pose(pos[0], pos[1], v["heading"], *v["velocity"], v["yaw_rate"], 0.03)
        outlines.append(outline_world(g["length"], g["width"], g["cog_to_front"], x, y, h))
    c = geometric_contact(*outlines)
    assert res["poi"] == pytest.approx(list(c.poi), abs=1e-12)
    assert res["contact_plane_angle"] == pytest.approx(c.contact_plane_angle, abs=1e-12)


def test_geometric_without_overlap_single_exits_2_list_reports_contact_false(tmp_path, capsys):
    code, out, err = run(tmp_path, capsys, geometric(30.0))
    assert code == 2 and out == "" and "no contact" in err
    code, out, _ = run(tmp_path, capsys, [geometric(30.0), geometric(0.0)])
    assert code == 0
    res = json.loads(out)
    assert res[0]["contact"] is False and res[1]["contact"] is True
    assert math.isfinite(res[1]["vehicles"][0]["delta_v_abs"])


def test_geometric_rejects_a_contact_plane_angle_and_needs_dimensions(tmp_path, capsys):
    d = geometric(0.0)
    d["contact_plane_angle"] = 0.1
    code, _, err = run(tmp_path, capsys, d)
    assert code == 2 and "contact_plane_angle: must be left out" in err
    d = geometric(0.0)
    del d["vehicles"][0]["width"]
    code, _, err = run(tmp_path, capsys, d)
    assert code == 2 and "vehicles[0].width: missing" in err


def test_console_script_reads_stdin():
    p = subprocess.run(
        [sys.executable, "-m", "crashviz", "impact", "-"],
        input=json.dumps(BASE), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)[0]["vehicles"][0]["delta_v_abs"] > 0
