"""The batched simulation (crashviz.sim.batch, through the study's batch runner) gives the rows the
one-at-a-time path gives: every column of the study row, for every library case, over a sweep
that varies the CMS, FCW and sensor parameters and the case (speed scale, position jitter)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crashviz.analysis.study import load_study_cases
from crashviz.analysis.study.runs import make_specs, run_spec, run_specs
from crashviz.analysis.study.sweep import NOMINAL, parse_sweep
from crashviz.case.schema import library_dir
from crashviz.core.params import SensorParams
from crashviz.sim.batch import detections, simulate_batch
from crashviz.sim.simulate import SimParams, scenario, simulate_scenario
from crashviz.sim.systems import SenseInput
from crashviz.sim.systems.base import ray_sensor

SYSTEMS = ("baseline", "cms-1", "cms-2", "fcw-1", "fcw-2")


@pytest.fixture(scope="module")
def library():
    return load_study_cases([library_dir()])


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= 1e-12 or (math.isnan(a) and math.isnan(b))
    return a == b


@pytest.mark.slow
def test_batched_rows_equal_one_at_a_time_rows_on_every_library_case(library):
    # 4 system-parameter variants (shared pre-crash motion, sensor configurations that differ)
    # plus 2 with a case variation each; grid points that repeat a sensor configuration or a
    # threshold exercise the sharing paths (same scan, same brake profile)
    variants = [
        *parse_sweep(
            {
                "mode": "random",
                "samples": 4,
                "seed": 11,
                "parameters": {
                    "ttc_threshold": {"min": 1.0, "max": 2.6},
                    "deceleration": {"min": 3.0, "max": 10.0},
                    "latency": [0.0, 0.1],
                    "rays": [1, 40, 145],
                    "opening_deg": {"min": 40, "max": 180},
                    "range": {"min": 15.0, "max": 150.0},
                    "fcw_ttc_threshold": {"min": 1.5, "max": 3.0},
                },
            }
        ),
        *parse_sweep(
            {"parameters": {"speed_scale": [0.93], "position_jitter_m": [0.4], "rays": [60]}}
        ),
        *parse_sweep({"parameters": {"ttc_threshold": [1.8], "deceleration": [8.0]}}),
    ]
    specs = make_specs(library, [NOMINAL, *variants], SYSTEMS)
    by_case: dict[str, list] = {}
    for s in specs:
        by_case.setdefault(s.case_id, []).append(s)
    cases = {c.id: c for c in library}
    differ = []
    outcomes = set()
    for cid, group in by_case.items():
        batched = run_specs(group, cases[cid])
        for spec, row in zip(group, batched, strict=True):
            single = run_spec(spec, cases[cid])
            assert set(row) == set(single), (spec.key, set(row) ^ set(single))
            bad = [k for k in single if not _same(row[k], single[k])]
            if bad:
                differ.append((spec.key, {k: (row[k], single[k]) for k in bad}))
            if spec.system != "sensitivity":
                outcomes.add((spec.system, row["collision"], row["trigger_time"] is not None))
    assert not differ, differ[:5]
    # the sweep is not vacuous: systems act and miss, runs collide and are avoided
    assert {("cms-1", False, True), ("cms-1", True, True), ("baseline", True, False)} <= outcomes
    assert any(s[0].startswith("fcw") and s[2] for s in outcomes)


def test_a_batch_with_replays_and_one_without_agree(library):
    # a run that asks for the replay goes through simulate_scenario; the others are batched
    case = library[0]
    sc = scenario(case)
    runs = [("cms-1", SimParams(record=False)), ("cms-1", SimParams(record=True))]
    a, b = simulate_batch(sc, runs)
    assert b.trajectory is not None and a.trajectory is None
    assert a.events == b.events and a.time == b.time and a.trigger_time == b.trigger_time
    assert a.delta_v() == b.delta_v()


def test_detection_kernel_is_the_full_scan_on_random_frames(library):
    # every sensor configuration and frame: the kernel's "seen" equals "a ray's first hit is the
    # other vehicle" of the full ray scan, on cases with and without occluders
    rng = np.random.default_rng(3)
    checked = 0
    for case in [c for c in library if c.occluders][:3] + library[:2]:
        sc = scenario(case)
        t = np.sort(rng.uniform(0.0, sc.collision_time, 300))
        st = np.stack([np.stack(m.state_at(t)) for m in sc.motions])
        other = sc.vehicles[1].outline(st[1, 0], st[1, 1], st[1, 2])
        for rays, opening, rng_m, yaw in ((145, 145.0, 150.0, 0.0), (7, 30.0, 40.0, 17.0)):
            sensor = SensorParams(rays=rays, opening_deg=opening, range=rng_m, yaw_deg=yaw)
            p = SimParams(sensor=sensor, record=False)
            full = ray_sensor(
                SenseInput(st[0, 0], st[0, 1], st[0, 2], sc.vehicles[0].cog_to_front, other,
                           sc.occluders), p,
            ).detected  # fmt: skip
            det = detections(sc, 0, st[0], other, [p])[0]
            np.testing.assert_array_equal(det, full)
            checked += int(full.sum())
    assert checked > 50  # the vehicle is really seen in many of those frames


def test_baseline_of_a_batch_is_the_one_at_a_time_baseline(library):
    case = library[5]
    sc = scenario(case)
    p = SimParams(record=False)
    [r] = simulate_batch(sc, [("baseline", p)])
    ref = simulate_scenario(sc, "baseline", p)
    assert r.to_dict() == ref.to_dict()
