"""The replay's readouts, table, camera framing, plot markers and export, headless.

Every expected number comes from an independent path: the case's motions, the contact and
impact model called directly, a pinhole projection written here, the speed derivative of the
trajectory; never from a stored copy of the app's own output.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import shapely

from crashviz.app.replay import (
    EVENT_MARKERS,
    PANEL_INSET,
    RAY_COLOURS,
    RAY_THICKNESS,
    export_html,
    framed_points,
    marker_times,
    plot_series,
    replay_framing,
    replay_markdown,
    table_markdown,
)
from crashviz.app.speedunit import speed_text
from crashviz.app.state import AppState, readouts, replay_readouts, replay_table
from crashviz.case.tools import impact_states, load_case, resolve_contact
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import impact
from crashviz.sim.cms import time_to_collision

PAPER_SYSTEMS = ("baseline", "cms-1", "cms-2")


@pytest.fixture(scope="module")
def state() -> AppState:
    s = AppState.from_path(None)
    assert s.ensure_replay(), s.message
    return s


@pytest.fixture(scope="module")
def case(state):
    return load_case(state.case_path)


def _frame(run, t: float) -> int:
    return int(np.argmin(np.abs(run.trajectory.t - t)))


# ------------------------------------------------------------------------------------- TTC
def test_ttc_is_the_systems_only_for_a_detected_object_and_otherwise_ground_truth(state, case):
    for system in ("cms-1", "cms-2"):
        state.select_replay_system(system)
        run = state.replay.runs[system]
        tr = run.trajectory
        # the default case is obstructed: 2 s before the impact (or the trigger) nothing is seen
        t = (run.time if run.time is not None else run.trigger_time) - 2.0
        state.set_time(t)
        k = state.replay.frame()
        assert not tr.detected[tr.sensor_frame[k]]
        text = replay_readouts(state)["sensor"]
        assert text.startswith("detected no") and "sees no TTC" in text
        # the TTC quoted is the ground truth: the swept TTC of the true outlines, computed here
        # from the case's own motions (before the trigger the run drives them unchanged)
        st = [case.motion(i).state_at(np.array([tr.t[k]])) for i in range(2)]
        outl = [
            case.vehicles[i].outline(st[i][0], st[i][1], st[i][2]).reshape(1, 4, 2)
            for i in range(2)
        ]
        vel = [np.array([[float(st[i][3][0]), float(st[i][4][0])]]) for i in range(2)]
        ttc = float(time_to_collision(outl[0], vel[0], outl[1], vel[1])[0])
        assert f"ground-truth TTC {ttc:.2f} s" in text
        assert not re.search(r"(?<!ground-truth )TTC \d", text)
        # once detected the TTC is the one the system acts on, still named ground truth
        det = next(e.t for e in run.events if e.kind == "detected" and e.t > t)
        state.set_time(det)
        text = replay_readouts(state)["sensor"]
        assert text.startswith("detected yes, TTC ") and "ground truth" in text


# ------------------------------------------------------------------------------------ brake
def test_cms2_impact_frame_shows_the_brake_as_simulated(state):
    state.select_replay_system("cms-2")
    run = state.replay.runs["cms-2"]
    tr = run.trajectory
    assert run.collision and run.trigger_time is not None
    state.set_time(run.time)
    k = state.replay.frame()
    assert tr.phase[k] == 1  # the collision configuration frame, whose brake is NaN
    assert math.isnan(tr.brake[k])
    text = replay_readouts(state)["brake"]
    m = re.match(r"braking (\d+\.\d) m/s\^2 at the impact", text)
    assert m, text
    # law: just before first contact vehicle 2 slows down at the brake deceleration quoted
    pre = np.flatnonzero(tr.phase == 0)[-12:-2]
    rate = -np.diff(tr.speed[pre, 1]) / np.diff(tr.t[pre])
    np.testing.assert_allclose(rate, float(m.group(1)), atol=0.06)
    assert "not braking" not in replay_readouts(state)["cms"]
    # after the impact: the run-out's wheels, still with the brake at the impact
    state.set_time(run.time + 0.3)
    assert replay_readouts(state)["brake"].startswith(text)
    assert "run-out: " in replay_readouts(state)["brake"]


# ----------------------------------------------------------------------------------- events
def test_replay_events_list_detected_and_lost(state):
    state.select_replay_system("cms-1")
    run = state.replay.runs["cms-1"]
    kinds = [e.kind for e in run.events if e.kind in ("detected", "lost")]
    assert kinds[:3] == ["detected", "lost", "detected"]
    lost = next(e for e in run.events if e.kind == "lost")
    state.set_time(lost.t + 0.01)
    assert f"lost 1 {lost.t:.2f} s" in replay_readouts(state)["events"]
    assert "lost 1" in replay_markdown(state)


# ---------------------------------------------------------------------------------- delta-v
def test_delta_v_note_quotes_what_each_path_computes(state, case):
    names = [v.name for v in state.scenario.vehicles]
    c = case.collision
    # the explorer's path: the case's reconstructed configuration with its recorded POI/plane
    poi, cpa = resolve_contact(case)
    exp = impact(*impact_states(case), poi=poi, contact_plane_angle=cpa,
                 restitution=c.restitution, friction=c.friction)  # fmt: skip
    exp_txt = [speed_text(v) for v in exp.delta_v_abs]
    assert readouts(state)["delta_v_1"] == exp_txt[0]  # the explorer's own readout

    # baseline: its collision poses are the case's configuration, so (contact mode auto) the
    # simulation applies the case's recorded POI and plane: the explorer's impact
    state.select_replay_system("baseline")
    run = state.replay.runs["baseline"]
    state.set_time(run.time)
    note = replay_readouts(state)["dv_note"]
    sim_part, exp_part = note.split("Explorer (case configuration")
    for i in range(2):
        assert f"{names[i]} {exp_txt[i]}" in sim_part
        assert f"{names[i]} {exp_txt[i]}" in exp_part
    assert "recorded POI and plane" in sim_part and "geometric rule" not in sim_part

    # CMS in vehicle 2 changes the crash: the geometric rule at the simulation's own collision
    # configuration (the run's configuration frame), evaluated here independently
    state.select_replay_system("cms-2")
    run = state.replay.runs["cms-2"]
    state.set_time(run.time)
    note = replay_readouts(state)["dv_note"]
    tr = run.trajectory
    pose = tr.pose[int(np.flatnonzero(tr.phase == 1)[0])]
    con = geometric_contact(*(case.vehicles[i].outline(*pose[i]) for i in range(2)))
    sim_part, exp_part = note.split("Explorer (case configuration")
    assert "geometric rule" in sim_part and "first-contact configuration" in sim_part
    assert np.allclose(run.contact.poi, con.poi, atol=1e-12)
    assert run.contact_source == "rule"
    sim_txt = [speed_text(v) for v in run.impact.delta_v_abs]
    assert sim_txt != exp_txt
    for i in range(2):
        assert f"{names[i]} {sim_txt[i]}" in sim_part
        assert f"{names[i]} {exp_txt[i]}" in exp_part


# ------------------------------------------------------------------------------------ table
def test_baseline_vs_system_table_matches_each_run(state):
    rows = {r["system"]: r for r in replay_table(state)}
    assert set(PAPER_SYSTEMS) <= set(rows)
    for system in PAPER_SYSTEMS:
        run, row = state.replay.runs[system], rows[system]
        if not run.collision:
            assert row["outcome"] == "avoided" and row["delta_v_1"] == "-"
            continue
        assert row["outcome"] == f"collision at {run.time:.2f} s"
        for i in range(2):
            assert row[f"speed_{i + 1}"] == speed_text(run.impact_speeds[i])
            assert row[f"delta_v_{i + 1}"] == speed_text(run.impact.delta_v_abs[i])
    assert "| CMS in vehicle 1 | avoided |" in table_markdown(state)


def test_every_replay_speed_follows_the_unit(state):
    state.select_replay_system("baseline")
    run = state.replay.runs["baseline"]
    state.set_time(run.time)
    assert "km/h" in replay_readouts(state)["speeds"]
    state.speed_unit = "m/s"
    try:
        md = replay_markdown(state)  # refresh() renders this: a function of the unit in force
        r = replay_readouts(state)
        assert "km/h" not in r["speeds"] + r["outcome"] + r["dv_note"]
        assert speed_text(run.impact.delta_v_abs[0], "m/s") in r["outcome"]
        assert "km/h" not in md and "m/s" in md
        assert "km/h" not in table_markdown(state)
        data = plot_series(run, run.time, "m/s")
        k = _frame(run, run.time - 1.0)
        j = int(np.argmin(np.abs(data[0] - run.trajectory.t[k])))
        assert data[1][j] == pytest.approx(run.trajectory.speed[k, 0])
        from crashviz.app.replay import plot_config

        series, axes, _ = plot_config(state)
        assert "[m/s]" in series[1]["label"] and axes[1]["label"] == "m/s"
    finally:
        state.speed_unit = "km/h"
    assert "km/h" in replay_markdown(state)


# ----------------------------------------------------------------------------------- camera
def _project(framing, aspect, pts3):
    """Independent pinhole camera: NDC (x, y) of world points, camera at framing.position
    looking at framing.look_at with +y as the screen's up hint."""
    eye, target = np.asarray(framing.position), np.asarray(framing.look_at)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = np.asarray(pts3) - eye
    z = rel @ fwd
    assert np.all(z > 0)
    f = 1.0 / math.tan(0.5 * framing.fov)
    return np.c_[f / aspect * (rel @ right) / z, f * (rel @ up) / z]


@pytest.mark.parametrize("system", PAPER_SYSTEMS)
@pytest.mark.parametrize("aspect", [1400 / 900, 1920 / 1080, 1.0])
def test_camera_frames_both_vehicles_and_the_occluder_two_seconds_before_impact(
    state, system, aspect
):
    state.select_replay_system(system)
    run = state.replay.runs[system]
    t = (run.time if run.time is not None else run.trigger_time + 1.0) - 2.0
    fr = replay_framing(state.replay, state.scenario, t, aspect=aspect, fov=math.radians(50.0))
    # straight down (the tilt is below a degree)
    d = np.subtract(fr.look_at, fr.position)
    assert math.degrees(math.acos(-d[2] / np.linalg.norm(d))) < 1.0
    tr = run.trajectory
    k = _frame(run, t)
    x_free = 1.0 - 2.0 * PANEL_INSET  # right edge of the part the panel leaves free, in NDC
    for i, v in enumerate(state.scenario.vehicles):
        o = v.vehicle.outline(*tr.pose[k, i])
        for z in (0.0, 1.6):  # the car's footprint and its roof
            ndc = _project(fr, aspect, np.c_[o, np.full(4, z)])
            assert np.all(np.abs(ndc[:, 1]) <= 1.0) and np.all(ndc[:, 0] >= -1.0)
            assert np.all(ndc[:, 0] <= x_free), (system, i, ndc)
    # the occluder blocks the sight line between the vehicles now, and the part of it between
    # them is in view
    o1, o2 = (v.vehicle.outline(*tr.pose[k, i]) for i, v in enumerate(state.scenario.vehicles))
    sight = shapely.LineString([o1.mean(axis=0), o2.mean(axis=0)])
    blocking = [
        occ for occ in state.scenario.occluders if shapely.Polygon(occ[2]).intersects(sight)
    ]
    assert blocking, "the default case's occluder hides vehicle 2 at impact - 2 s"
    for occ in blocking:
        part = shapely.Polygon(occ[2]).intersection(sight.buffer(1.0))
        ring = np.asarray(part.exterior.coords)
        ndc = _project(fr, aspect, np.c_[ring, np.zeros(len(ring))])
        assert np.all(np.abs(ndc) <= 1.0) and np.all(ndc[:, 0] <= x_free)
    assert (
        len(framed_points(state.replay, state.scenario, t)) > 8
    )  # outlines plus the occluder part


# ------------------------------------------------------------------------------------- plot
def test_plot_has_the_time_cursor_and_a_marker_at_every_event(state):
    state.select_replay_system("cms-2")
    run = state.replay.runs["cms-2"]
    cursor = run.time - 1.234
    data = plot_series(run, cursor)
    x = data[0]
    assert np.all(np.diff(x) > 0)  # uPlot's x must increase strictly
    assert len(data) == 5 + len(EVENT_MARKERS) + 1
    marks = marker_times(run)
    want = {
        "detected": [e.t for e in run.events if e.kind == "detected"],
        "lost": [e.t for e in run.events if e.kind == "lost"],
        "act": [run.trigger_time],
        "brake_start": [e.t for e in run.events if e.kind == "brake_start"],
        "collision": [run.time],
    }
    for j, (key, _, _) in enumerate(EVENT_MARKERS):
        series = data[5 + j]
        np.testing.assert_allclose(x[series == 1.0], want[key], atol=1e-9)
        assert set(np.unique(series)) <= {0.0, 1.0}
        np.testing.assert_allclose(marks[key], want[key])
    np.testing.assert_allclose(x[data[-1] == 1.0], [cursor], atol=1e-9)
    # the speed series are the trajectory's (interpolated only at the marker samples)
    t = run.trajectory.t
    on_frame = np.isin(x, t)
    assert on_frame.sum() > 300
    k = np.searchsorted(t, x[on_frame])
    np.testing.assert_allclose(data[1][on_frame], 3.6 * run.trajectory.speed[k, 0])
    np.testing.assert_allclose(data[2][on_frame], 3.6 * run.trajectory.speed[k, 1])


# ------------------------------------------------------------------------------------- rays
def test_rays_that_hit_nothing_are_fainter_than_the_grid_and_look_different():
    from crashviz.app.scene import add_ground
    from crashviz.app.viserhost import stop_server, viser_server

    server = viser_server()
    try:
        grid = add_ground(server.scene, (0.0, 0.0))
        cell = np.asarray(grid.cell_color, dtype=float)
    finally:
        stop_server(server)
    white = np.array([255.0, 255.0, 255.0])  # the scene's background
    miss = np.asarray(RAY_COLOURS["none"], dtype=float)
    assert np.linalg.norm(white - miss) < 0.7 * np.linalg.norm(white - cell)  # fainter
    assert miss[2] - miss[0] > 15 and abs(cell[2] - cell[0]) < 5  # blue, the grid is grey
    assert RAY_THICKNESS["none"] < 0.5 * RAY_THICKNESS["hit"]


# ----------------------------------------------------------------------------------- export
def test_export_carries_the_readouts_the_table_and_the_plot(state):
    state.select_replay_system("cms-2", ghost="baseline")
    run = state.replay.runs["cms-2"]
    state.set_time(run.time + 0.1)
    html = export_html(state, fps=2.0)
    panel = html[html.index("<div id='crashviz-readouts'") :]
    for text in ("Baseline vs system", "CMS in vehicle 2", "braking", "Explorer (case config"):
        assert text in panel
    for row in replay_table(state):
        assert f"<td>{row['label']}</td><td>{row['outcome']}</td>" in panel
    svg = panel[panel.index("<svg") : panel.index("</svg>")]
    for label in ("speed [km/h]", "brake start", "impact", "triggered"):
        assert label in svg
    lost = next(e for e in run.events if e.kind == "lost")
    assert f"lost 2 {lost.t:.2f} s" in panel
