from __future__ import annotations

import json
import math
import re

import pytest

from crashviz.analysis.study.metrics import (
    delta_v_cdfs,
    effectivity,
    pair_situations,
    sensitivity,
    sensitivity_points,
)
from crashviz.core.units import KMH
from crashviz.model.injury import CURVES


def _row(
    case, system, collision, dv=(None, None), sliding=False, family="tap", pdof=(0.0, 90.0), **kw
):
    return {
        "variant": "nominal",
        "case_id": case,
        "family": family,
        "system": system,
        "collision": collision,
        "sliding": sliding if collision else None,
        "delta_v_1": dv[0],
        "delta_v_2": dv[1],
        "pdof_deg_1": pdof[0] if collision else None,
        "pdof_deg_2": pdof[1] if collision else None,
        **kw,
    }


# Hand-computed table (speeds in m/s). Situation delta-v = mean of the two vehicles:
#   A: baseline (10, 6) -> 8; cms-1 avoided -> 0; cms-2 (4, 2) -> 3, sliding
#   B: baseline (5, 3) -> 4;  cms-1 (2, 2) -> 2, full;  cms-2 avoided -> 0
#   C: baseline misses (a case variation made it a near miss): its two situations are not collisions
TABLE = [
    _row("A", "baseline", True, (10.0, 6.0)),
    _row("A", "cms-1", False),
    _row("A", "cms-2", True, (4.0, 2.0), sliding=True),
    _row("B", "baseline", True, (5.0, 3.0), family="scp"),
    _row("B", "cms-1", True, (2.0, 2.0), family="scp", separating=True),
    _row("B", "cms-2", False, family="scp"),
    _row("C", "baseline", False),
    _row("C", "cms-1", False),
    _row("C", "cms-2", False),
    _row("D", "baseline", True, (9.0, 9.0), error="ValueError: boom"),  # failed runs are ignored
    _row("D", "cms-1", False),
]


def test_effectivity_counts_and_means_on_a_hand_computed_table():
    eff = effectivity(pair_situations(TABLE))
    assert (eff.situations, eff.collisions, eff.avoided, eff.remaining) == (6, 4, 2, 2)
    assert eff.sliding_remaining == 1 and eff.separating_remaining == 1
    m = eff.mean_delta_v_kmh
    assert m["baseline"] == pytest.approx(6.0 / KMH)  # (8 + 8 + 4 + 4) / 4
    assert m["system_incl_avoided"] == pytest.approx(1.25 / KMH)  # (0 + 3 + 2 + 0) / 4
    assert m["system_excl_avoided"] == pytest.approx(2.5 / KMH)  # (3 + 2) / 2
    assert eff.reduction_pct == pytest.approx(100.0 * (1.0 - 1.25 / 6.0))
    assert eff.by_family["tap"] == {"collisions": 2, "avoided": 1, "avoided_share": 0.5}
    assert (
        eff.by_system["cms-1"]["avoided"] == 1 and eff.by_system["cms-2"]["sliding_remaining"] == 1
    )


def test_effectivity_with_the_max_of_the_two_vehicles():
    eff = effectivity(pair_situations(TABLE), aggregate="max")
    m = eff.mean_delta_v_kmh
    assert m["baseline"] == pytest.approx(7.5 / KMH)  # (10 + 10 + 5 + 5) / 4
    assert m["system_incl_avoided"] == pytest.approx(1.5 / KMH)  # (0 + 4 + 2 + 0) / 4
    assert m["system_excl_avoided"] == pytest.approx(3.0 / KMH)


def test_expected_casualties_sum_vehicle_risks_and_avoided_count_zero():
    eff = effectivity(pair_situations(TABLE), curves=("nhtsa_all", "malliaris_one"))
    n = CURVES["nhtsa_all"]
    # each baseline is paired with two situations; vehicle 1 has pdof 0 (frontal), 2 has 90 (side)
    base = 2 * (n.risk(10.0) + n.risk(6.0) + n.risk(5.0) + n.risk(3.0))
    syst = n.risk(4.0) + n.risk(2.0) + n.risk(2.0) + n.risk(2.0)
    got = eff.casualties["nhtsa_all"]
    assert got["baseline"] == pytest.approx(base)
    assert got["system"] == pytest.approx(syst)
    assert got["reduction_pct"] == pytest.approx(100 * (1 - syst / base))
    m = CURVES["malliaris_one"]
    side = 2 * (
        m.risk(10.0, "frontal") + m.risk(6.0, "side") + m.risk(5.0, "frontal") + m.risk(3.0, "side")
    )
    assert eff.casualties["malliaris_one"]["baseline"] == pytest.approx(side)


def test_delta_v_cdfs_are_per_vehicle_with_avoided_at_zero():
    cdf = delta_v_cdfs(pair_situations(TABLE))
    x, y = cdf["system"]
    assert list(x * KMH) == pytest.approx([0, 0, 0, 0, 2, 2, 2, 4])
    assert y[-1] == 1.0 and y[0] == pytest.approx(1 / 8)
    xb, _ = cdf["baseline"]
    assert list(xb * KMH) == pytest.approx(sorted([10, 6, 10, 6, 5, 3, 5, 3]))


def _sens(case, sliding_manual, sliding_geometric, dist, manual, geometric):
    return {
        "variant": "reference",
        "case_id": case,
        "system": "sensitivity",
        "sliding_manual": sliding_manual,
        "sliding_geometric": sliding_geometric,
        "poi_distance_m": dist,
        "delta_v_manual_1": manual[0],
        "delta_v_manual_2": manual[1],
        "delta_v_geometric_1": geometric[0],
        "delta_v_geometric_2": geometric[1],
    }


def test_sensitivity_split_follows_the_manual_impact_type():
    rows = [
        _sens("S1", False, False, 0.3, (10.0, 5.0), (9.0, 6.5)),  # devs 1.0, 1.5
        _sens("S2", False, True, 0.1, (4.0, 4.0), (4.0, 2.0)),  # devs 0.0, 2.0 (geometric slides)
        _sens("S3", True, False, 0.5, (8.0, 1.0), (1.0, 8.0)),  # devs 7.0, 7.0
        *TABLE,  # other rows are not sensitivity rows
    ]
    s = sensitivity(sensitivity_points(rows))
    assert s["full"]["cases"] == 2 and s["sliding"]["cases"] == 1
    assert s["full"]["mean_poi_distance_m"] == pytest.approx(0.2)
    assert s["full"]["mean_abs_delta_v_dev_kmh"] == pytest.approx(1.125 / KMH)
    assert s["full"]["max_abs_delta_v_dev_kmh"] == pytest.approx(2.0 / KMH)
    assert s["full"]["type_changed"] == 1
    assert s["sliding"]["mean_poi_distance_m"] == pytest.approx(0.5)
    assert s["sliding"]["mean_abs_delta_v_dev_kmh"] == pytest.approx(7.0 / KMH)
    assert s["sliding"]["max_abs_delta_v_dev_kmh"] == pytest.approx(7.0 / KMH)


def test_empty_sensitivity_split_is_nan_not_an_error():
    s = sensitivity([])
    assert s["full"]["cases"] == 0 and math.isnan(s["sliding"]["mean_poi_distance_m"])


# --- sweeps ----------------------------------------------------------------------------------------

from crashviz.analysis.study.executor import StudyError  # noqa: E402
from crashviz.analysis.study.sweep import load_sweep, parse_sweep  # noqa: E402


def test_grid_sweep_is_the_cartesian_product():
    vs = parse_sweep(
        {"parameters": {"ttc_threshold": [1.2, 1.8], "speed_scale": [0.9, 1.0, 1.1], "lag": 0.2}}
    )
    assert len(vs) == 6
    combos = {(v.get("ttc_threshold"), v.get("speed_scale"), v.get("lag")) for v in vs}
    assert combos == {(t, s, 0.2) for t in (1.2, 1.8) for s in (0.9, 1.0, 1.1)}
    assert len({v.name for v in vs}) == 6


def test_random_sweep_is_seeded_and_in_range(tmp_path):
    doc = {
        "mode": "random",
        "samples": 50,
        "seed": 7,
        "parameters": {
            "latency": {"min": 0.0, "max": 0.3},
            "rays": {"min": 10, "max": 20},
            "deceleration": {"mean": 8.0, "std": 3.0},
            "range": [50.0, 150.0],
        },
    }
    a, b = parse_sweep(doc), parse_sweep(doc)
    assert a == b
    assert a != parse_sweep({**doc, "seed": 8})
    for v in a:
        assert 0.0 <= v.get("latency") <= 0.3
        assert isinstance(v.get("rays"), int) and 10 <= v.get("rays") <= 20
        assert v.get("deceleration") > 0 and v.get("range") in (50.0, 150.0)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(doc))
    assert load_sweep(p) == a


def test_old_sweep_spellings_are_accepted_with_a_warning_and_stored_as_the_one_name():
    new = parse_sweep({"parameters": {"rays": [10, 20], "opening_deg": 90.0}})
    with pytest.warns(FutureWarning, match="ray_count: deprecated spelling, use rays"):
        old = parse_sweep({"parameters": {"ray_count": [10, 20], "opening_angle_deg": 90.0}})
    assert old == new
    assert [v.get("rays") for v in old] == [10, 20] and old[0].get("ray_count") is None


def test_sweep_axes_are_the_case_keys_and_the_flags():
    # one spelling per parameter: every sweep axis is a [simulation] key and a simulate flag
    from crashviz.cli.main import build_parser
    from crashviz.core import params

    sim = build_parser()._subparsers._group_actions[0].choices["simulate"]  # type: ignore[union-attr]
    flags = {o for a in sim._actions for o in a.option_strings}
    for name, (cls, f) in params.sweep_axes().items():
        assert "--" + name.replace("_", "-") in flags, name
        default = getattr(params.SimParams().part(cls.component), f.name)
        if default is None:
            value = 1.0
        else:
            value = default + 1 if isinstance(default, int) else default * 0.5 + 0.25
            if params.axis_problem(name, value) is not None:  # beyond a declared upper limit
                value = default * 0.5
            if value == default:
                value = default * 0.5 + 0.3
        via_table = params.from_mapping({cls.component: {f.name: value}}).part(cls.component)
        via_axis = params.with_axes(params.SimParams(), {name: value}).part(cls.component)
        # the sweep axis and the [simulation] key set the same field of the same component
        assert via_table == via_axis != cls() and getattr(via_axis, f.name) == value


def test_position_jitter_gets_a_distinct_seed_per_repeat():
    vs = parse_sweep({"repeats": 3, "parameters": {"position_jitter_m": 0.5}})
    assert len(vs) == 3 and len({v.get("seed") for v in vs}) == 3


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"parameters": {"ttc": [1.0]}}, "parameters.ttc: unknown parameter"),
        ({"parameters": {"deceleration": [-1.0]}}, "parameters.deceleration: must be > 0"),
        ({"parameters": {"ray_count": 2.5}}, "parameters.ray_count: must be an integer"),
        ({"mode": "lhs", "parameters": {"lag": 0.1}}, "mode: must be 'grid' or 'random'"),
        ({"mode": "random", "parameters": {"lag": 0.1}}, "samples: must be an integer >= 1"),
        ({"parameters": {}}, "parameters: must be a non-empty table"),
        ({"parameters": {"lag": 0.1}, "sample": 3}, "sample: unknown key"),
    ],
)
def test_bad_sweep_files_name_the_field(tmp_path, doc, message):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(StudyError, match="^" + re.escape(str(p)) + f": {message}"):
        load_sweep(p)


def test_toml_sweep_file_and_its_syntax_errors(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        'mode = "grid"\n[parameters]\nttc_threshold = [1.5, 1.8]\nopening_angle_deg = 90\n'
    )
    assert [v.get("ttc_threshold") for v in load_sweep(p)] == [1.5, 1.8]
    p.write_text("mode = grid\n")
    with pytest.raises(StudyError, match="^" + re.escape(str(p)) + ": not valid TOML"):
        load_sweep(p)


# --- pipeline on real cases ---------------------------------------------------------------------
# Small T-bone (SCP) cases built here, not taken from the library, so these tests do not depend on
# which cases the library ships. Vehicle 2 drives +y into the right side of vehicle 1 (+x).

import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from crashviz.analysis.study import build_summary, load_study_cases  # noqa: E402
from crashviz.analysis.study.executor import execute, read_rows, row_line  # noqa: E402
from crashviz.analysis.study.runs import make_specs, run_spec  # noqa: E402
from crashviz.analysis.study.simulation import jitter_draw, vary_case  # noqa: E402
from crashviz.analysis.study.sweep import NOMINAL  # noqa: E402
from crashviz.case.schema import save_case  # noqa: E402
from crashviz.case.tools import case_impact, loads_case  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def tbone_case(
    case_id="tb",
    *,
    v1=12.0,
    v2=9.0,
    offset=0.4,
    t_fc=6.0,
    manual=None,
    family="scp",
    restitution=0.1,
    friction=0.5,
):
    """A valid case: constant speeds, first contact at ``t_fc`` with vehicle 1's CoG at
    x = -offset; ``manual`` = ((poi_x, poi_y), cp_angle) makes the contact rule manual."""
    L, W, d = 4.5, 1.8, 2.0
    veh = {
        "mass": 1400.0,
        "yaw_inertia": 2200.0,
        "length": L,
        "width": W,
        "wheelbase": 2.7,
        "cog_to_front": d,
    }
    pen = 0.03
    y20 = -W / 2 - d - v2 * t_fc
    x10 = -offset - v1 * t_fc
    tc = t_fc + pen
    contact = {"rule": "geometric"}
    if manual is not None:
        contact = {"rule": "manual", "poi": list(manual[0]), "contact_plane_angle": manual[1]}
    doc = {
        "id": case_id,
        "title": f"T-bone {case_id}",
        "family": family,
        "vehicles": [dict(veh, name="A"), dict(veh, name="B")],
        "collision": {
            "time": tc, "first_contact_time": t_fc, "penetration_time": pen,
            "restitution": restitution, "friction": friction, "road_friction": 0.8, "contact": contact,
            "vehicles": [
                {"position": [x10 + v1 * tc, 0.0], "heading": 0.0, "velocity": [v1, 0.0]},
                {"position": [0.0, y20 + v2 * tc], "heading": math.pi / 2, "velocity": [0.0, v2]},
            ],
        },
        "precrash": [
            {"path": {"start": [x10, 0.0], "heading": 0.0, "segments": [{"kind": "line", "length": v1 * tc + 80}]},
             "speed": {"initial": v1}},
            {"path": {"start": [0.0, y20], "heading": math.pi / 2, "segments": [{"kind": "line", "length": v2 * tc + 80}]},
             "speed": {"initial": v2}},
        ],
    }  # fmt: skip
    return loads_case(json.dumps(doc), "json", f"{case_id}.json")


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cases")
    save_case(tbone_case("tb_geo"), d / "tb_geo.toml")
    save_case(tbone_case("tb_manual", manual=((0.5, -0.8), 0.0)), d / "tb_manual.toml")
    # a full (non-sliding) impact: high friction keeps the tangential impulse inside the cone
    save_case(
        tbone_case(
            "tb_full",
            v1=14.0,
            v2=11.0,
            offset=1.0,
            friction=1.2,
            manual=((0.3, -0.6), 0.1),
            family="tap",
        ),
        d / "tb_full.toml",
    )
    return d


def test_library_style_study_writes_the_contract(case_dir, tmp_path):
    from crashviz.cli.main import main

    out = tmp_path / "out"
    assert main(["study", str(case_dir), "--out", str(out), "--workers", "1", "--no-progress",
                 "--csv", "--jsonl"]) == 0  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert s["cases"] == 3 and s["situations"] == 6
    e = s["effectivity"]
    assert set(e["mean_delta_v_kmh"]) == {"baseline", "system_incl_avoided", "system_excl_avoided"}
    for k in ("avoided", "collisions", "reduction_pct", "sliding_remaining"):
        assert k in e
    for split in ("full", "sliding"):
        assert set(s["sensitivity"][split]) >= {
            "cases",
            "mean_poi_distance_m",
            "mean_abs_delta_v_dev_kmh",
            "max_abs_delta_v_dev_kmh",
        }
    # the baseline reproduces each case's collision with the case's own contact (contact mode
    # auto: the baseline's poses are the case's configuration; independent path: the case's
    # own collision configuration through crashviz.case.tools.case_impact)
    cases = load_study_cases([case_dir])
    expect = np.mean([np.mean(case_impact(c).delta_v_abs) for c in cases])
    assert e["mean_delta_v_kmh"]["baseline"] == pytest.approx(expect / KMH, rel=1e-6)
    # ... and with --contact rule, with the geometric rule in every run
    out_rule = tmp_path / "out_rule"
    assert main(["study", str(case_dir), "--out", str(out_rule), "--workers", "1",
                 "--no-progress", "--contact", "rule", "--jsonl"]) == 0  # fmt: skip
    s_rule = json.loads((out_rule / "summary.json").read_text())
    expect = np.mean([np.mean(case_impact(c, rule="geometric").delta_v_abs) for c in cases])
    got = s_rule["effectivity"]["mean_delta_v_kmh"]["baseline"]
    assert got == pytest.approx(expect / KMH, rel=1e-6)
    rows = [json.loads(line) for line in (out_rule / "runs.jsonl").read_text().splitlines()]
    sims = [r for r in rows if r["system"] != "sensitivity" and r["collision"]]
    assert sims and all(r["contact_source"] == "rule" and r["p_contact"] == "rule" for r in sims)
    # sensitivity cases split by the manual reconstruction's type
    manual = [c for c in cases if c.collision.contact.rule == "manual"]
    n_slide = sum(case_impact(c).sliding for c in manual)
    assert s["sensitivity"]["sliding"]["cases"] == n_slide
    assert s["sensitivity"]["full"]["cases"] == len(manual) - n_slide
    # table: one row per run in both files, same keys
    lines = (out / "runs.jsonl").read_text().splitlines()
    csv_rows = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == len(csv_rows) - 1 == 3 * 3 + len(manual)
    for name in ("fig6_sensitivity", "delta_v_cdf", "avoided_by_family"):
        assert (out / "figures" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
        assert "<svg" in (out / "figures" / f"{name}.svg").read_text()
    page = (out / "report.html").read_text()
    assert page.count("<svg") >= 3
    assert not re.search(
        r"""(src|href)=["'](?!#)""", page
    )  # self-contained: only in-page references
    for words in ("TTC definition", "Brake model", "POI and contact plane rule", "31.8"):
        assert words in page


def test_manual_poi_equal_to_the_geometric_one_gives_zero_deviation():
    geo = case_impact(tbone_case("g"), rule="geometric")
    same = tbone_case("m", manual=(geo.poi, geo.contact_plane_angle))
    row = run_spec(make_specs([same])[-1], same)
    assert row["poi_distance_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["delta_v_manual_1"] == pytest.approx(row["delta_v_geometric_1"], abs=1e-9)


def test_speed_scale_and_position_jitter_move_the_vehicles_along_their_paths():
    c = tbone_case("j")
    v = vary_case(c, {"speed_scale": 1.25, "position_jitter_m": 0.7, "seed": 3})
    d1, d2 = jitter_draw(3, "j", 0.7)
    assert d1 != 0.0 and d2 != 0.0
    t = np.linspace(0.0, 8.0, 17)
    for i, delta in enumerate((d1, d2)):
        m0, m1 = c.motion(i), v.motion(i)
        assert float(m1.speed_at(0.0)) == pytest.approx(1.25 * float(m0.speed_at(0.0)))
        # the varied vehicle at distance s is where the original was at s - delta, on the same line
        s = m1.distance_at(t)
        np.testing.assert_allclose(
            np.stack(m1.pose_at(t)), np.stack(m0.path.pose_at(s - delta)), atol=1e-9
        )
    assert vary_case(c, {}) is c


def test_dask_cluster_gives_the_same_table_as_local_processes(case_dir, tmp_path):
    from distributed import LocalCluster

    from crashviz.analysis.study.sweep import parse_sweep

    cases = load_study_cases([case_dir])
    variants = [
        NOMINAL,
        *parse_sweep({"parameters": {"ttc_threshold": [1.0, 2.2], "speed_scale": [1.0, 1.2]}}),
    ]
    specs = make_specs(cases, variants)
    by = {c.id: c for c in cases}
    local = execute(specs, by, tmp_path / "local.jsonl", runner=run_spec, workers=2, progress=False)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        dask = execute(
            specs,
            by,
            tmp_path / "dask.jsonl",
            runner=run_spec,
            scheduler=cluster.scheduler_address,
            progress=False,
        )
    assert len(local) == len(specs) and all(r["error"] is None for r in local)
    assert [row_line(r) for r in dask] == [row_line(r) for r in local]
    # the variants really differ (a sweep that changes nothing would make this test vacuous)
    assert (
        len(
            {
                row_line(
                    {
                        k: v
                        for k, v in r.items()
                        if k not in ("key", "variant") and not k.startswith("p_")
                    }
                )
                for r in local
            }
        )
        > len(cases) * 3
    )


def test_truncated_last_line_is_redone_and_a_corrupt_line_is_an_error(case_dir, tmp_path):
    cases = load_study_cases([case_dir])
    specs = make_specs(cases)
    by = {c.id: c for c in cases}
    runs = tmp_path / "runs.jsonl"
    full = execute(specs, by, runs, runner=run_spec, workers=1, progress=False)
    data = runs.read_bytes()
    last_start = data.rstrip(b"\n").rfind(b"\n") + 1
    runs.write_bytes(data[: last_start + (len(data) - last_start) // 2])  # killed mid-write
    again = execute(specs, by, runs, runner=run_spec, workers=1, progress=False)
    assert again == full
    lines = runs.read_text().splitlines()
    assert len(lines) == len(specs) == len({json.loads(x)["key"] for x in lines})
    runs.write_text(lines[0] + "\n{not json\n" + "\n".join(lines[1:]) + "\n")
    with pytest.raises(StudyError, match=r"runs.jsonl: line 2: not a run row"):
        read_rows(runs)


@pytest.mark.slow
def test_killed_sweep_resumes_without_losing_or_duplicating_runs(case_dir, tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'mode = "random"\nsamples = 24\nseed = 5\n[parameters]\nttc_threshold = {min = 1.0, max = 2.5}\nlatency = [0.0, 0.1, 0.2]\n'
    )
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "crashviz",
        "study",
        str(case_dir),
        "--out",
        str(out),
        "--sweep",
        str(sweep),
        "--workers",
        "2",
        "--no-progress",
        "--store",
        "jsonl",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.exists() and runs.read_bytes().count(b"\n") >= 10:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be killed; make it bigger"
    os.killpg(proc.pid, signal.SIGKILL)  # the study and its pool workers, no chance to clean up
    proc.wait()
    n_before = len(read_rows(runs))
    total = (24 + 1) * 3 * 3 + 2  # variants x cases x systems + sensitivity runs of 2 manual cases
    assert 10 <= n_before < total and not (out / "summary.json").exists()
    before = read_rows(runs)
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = [json.loads(x) for x in runs.read_text().splitlines()]
    keys = [r["key"] for r in lines]
    assert len(keys) == len(set(keys)) == total  # nothing lost, nothing duplicated
    after = {r["key"]: r for r in lines}
    assert all(after[k] == v for k, v in before.items())  # finished runs were not redone
    # resumed rows are right: recompute a few directly
    cases = {c.id: c for c in load_study_cases([case_dir])}
    from crashviz.analysis.study.sweep import load_sweep

    specs = {s.key: s for s in make_specs(list(cases.values()), [NOMINAL, *load_sweep(sweep)])}
    for k in sorted(set(after) - set(before))[:: max(1, (total - n_before) // 5)]:
        s = specs[k]
        fresh = json.loads(
            row_line(
                {
                    **run_spec(s, cases[s.case_id]),
                    "error": None,
                    "key": s.key,
                    "case_id": s.case_id,
                    "system": s.system,
                    "variant": s.variant,
                }
            )
        )
        assert fresh == after[k]
    s = json.loads((out / "summary.json").read_text())
    assert len(s["sweep"]) == 24 and s["runs"] == total
    assert s == build_summary(
        [after[k] for k in specs], list(cases.values()), [NOMINAL, *load_sweep(sweep)]
    )


def test_a_graze_without_overlap_after_penetration_counts_as_a_contact_with_zero_delta_v():
    from types import SimpleNamespace

    from crashviz.analysis.study.simulation import result_row

    graze = SimpleNamespace(collision=True, time=7.0, first_contact_time=6.97, trigger_time=5.5, events=(),
                            impact=None, contact=None, impact_speeds=(6.0, 7.0), secondary=(),
                            runout=None, rest=np.zeros((2, 3)),
                            delta_v_total=lambda: (0.0, 0.0))  # fmt: skip
    row = result_row(graze)
    assert (
        row["collision"]
        and row["separating"]
        and (row["delta_v_1"], row["delta_v_2"]) == (0.0, 0.0)
    )
    sits = pair_situations(
        [_row("G", "baseline", True, (5.0, 5.0)), {**_row("G", "cms-1", True), **row}]
    )
    eff = effectivity(sits)
    assert (eff.avoided, eff.remaining, eff.separating_remaining) == (0, 1, 1)
    assert eff.mean_delta_v_kmh["system_excl_avoided"] == 0.0


def test_a_failing_run_becomes_one_readable_error_row():
    from crashviz.analysis.study.executor import run_chunk

    def boom(spec, case):
        raise ValueError("\x1b[1mbad\x1b[0m value\nlong traceback-ish detail")

    spec = make_specs([tbone_case("e")])[0]
    (row,) = run_chunk([spec], {"e": None}, boom)
    assert row["error"] == "ValueError: bad value" and row["key"] == spec.key


# --- laws of the metrics on random tables -------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_dv = st.floats(0.0, 40.0, allow_nan=False)
_outcome = st.one_of(st.none(), st.tuples(_dv, _dv, st.booleans()))  # None = avoided


@st.composite
def _tables(draw):
    rows = []
    for i in range(draw(st.integers(1, 8))):
        case = f"c{i}"
        fam = draw(st.sampled_from(["tap", "scp"]))
        b1, b2 = draw(_dv), draw(_dv)
        rows.append(_row(case, "baseline", True, (b1, b2), family=fam))
        for system in ("cms-1", "cms-2"):
            o = draw(_outcome)
            if o is None:
                rows.append(_row(case, system, False, family=fam))
            else:
                rows.append(_row(case, system, True, (o[0], o[1]), sliding=o[2], family=fam))
    return rows


@settings(max_examples=60, deadline=None)
@given(_tables(), st.randoms(use_true_random=False))
def test_metric_identities_hold_on_any_table(rows, rnd):
    eff = effectivity(pair_situations(rows))
    m = eff.mean_delta_v_kmh
    assert eff.avoided + eff.remaining == eff.collisions == eff.situations
    assert 0 <= eff.sliding_remaining <= eff.remaining
    # incl. avoided (as 0) is the excl. mean diluted by the avoided share
    if eff.remaining:
        assert m["system_incl_avoided"] * eff.collisions == pytest.approx(
            m["system_excl_avoided"] * eff.remaining
        )
    else:
        assert m["system_incl_avoided"] == 0.0 and math.isnan(m["system_excl_avoided"])
    # the max of two vehicles is never below their mean
    mx = effectivity(pair_situations(rows), aggregate="max").mean_delta_v_kmh
    assert mx["baseline"] >= m["baseline"] - 1e-9
    # row order does not matter
    shuffled = list(rows)
    rnd.shuffle(shuffled)
    assert json.dumps(effectivity(pair_situations(shuffled)).to_dict()) == json.dumps(
        eff.to_dict()
    )  # NaN-safe
    # per-family and per-system counts add up to the total
    assert sum(v["avoided"] for v in eff.by_family.values()) == eff.avoided
    assert sum(v["collisions"] for v in eff.by_system.values()) == eff.collisions
