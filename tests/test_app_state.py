"""The app's headless state and its GUI binding, driven without a browser.

Every expectation comes from an independent call of a core function (impact, impact_batch,
geometric_contact, simulate) or from a law (the sensitivity map is zero at its own centre), never
from a stored copy of the app's own output.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from crashviz.app.editor import (
    fit_text,
    recorded_outline,
    rest_outline,
    run_out_path,
    secondary_impacts,
)
from crashviz.app.explorer import delta_v_vehicle_axes
from crashviz.app.replaymodel import SYSTEMS
from crashviz.app.state import AppState, edits, explain, readouts, reconstruction, replay_readouts
from crashviz.case.schema import default_case_path, library_dir
from crashviz.case.tools import collision_outlines, load_case, resolve_contact
from crashviz.core.units import ms_to_kmh, rad
from crashviz.model.contact import geometric_contact
from crashviz.model.impact import VehicleState, impact
from tests.helpers import write_rest_case


@pytest.fixture(scope="module")
def default_state() -> AppState:
    s = AppState.from_path(None)
    assert s.loaded, s.case_error
    return s


def fresh() -> AppState:
    return AppState.from_path(None)


def core_impact(state: AppState, poi, angle, e=None, mu=None):
    """The impact model called directly on the case file's data (not through the state)."""
    case = load_case(state.case_path)
    states = [
        VehicleState(
            v.mass, v.yaw_inertia, tuple(cv.position), cv.heading, tuple(cv.velocity), cv.yaw_rate
        )
        for v, cv in zip(case.vehicles, case.collision.vehicles, strict=True)
    ]
    return impact(
        *states,
        poi=poi,
        contact_plane_angle=angle,
        restitution=case.collision.restitution if e is None else e,
        friction=case.collision.friction if mu is None else mu,
    )


def kmh_text(v_ms: float) -> str:
    return f"{ms_to_kmh(v_ms):.1f} km/h"


# ---------------------------------------------------------------------------------- opening cases
def test_no_argument_opens_the_default_case(default_state):
    assert default_state.case_path == default_case_path()
    assert default_state.scenario.case_id == load_case(default_case_path()).id


def test_broken_case_file_becomes_a_message_naming_file_and_field(tmp_path):
    text = default_case_path().read_text()
    bad = tmp_path / "broken.toml"
    # Break the first vehicle's mass: the validator must name the file and the field.
    bad.write_text(text.replace("mass = ", "mass = -", 1))
    s = AppState.from_path(bad)
    assert not s.loaded
    assert "broken.toml" in s.case_error and "mass" in s.case_error
    assert s.case_error in readouts(s)["status"]
    # Actions on a broken state are harmless, and a good case recovers the state.
    s.set_poi(1.0, 2.0)
    s.snap_geometric()
    assert s.sensitivity_map() is None
    assert s.open_case(default_case_path())
    assert s.loaded and s.case_error == ""


def test_missing_case_file_is_a_message_not_an_exception(tmp_path):
    s = AppState.from_path(tmp_path / "nope.toml")
    assert not s.loaded and "nope.toml" in s.case_error


# ---------------------------------------------------------------------------------- explorer
def test_initial_poi_and_readouts_are_the_reconstruction(default_state):
    s = default_state
    case = load_case(s.case_path)
    ct = case.collision.contact
    if ct.rule == "manual":
        assert s.explorer.poi == pytest.approx(tuple(ct.poi))
        assert s.explorer.contact_plane_angle == pytest.approx(ct.contact_plane_angle)
    r = core_impact(s, s.explorer.poi, s.explorer.contact_plane_angle)
    assert readouts(s)["delta_v_1"] == kmh_text(r.delta_v_abs[0])
    assert readouts(s)["delta_v_2"] == kmh_text(r.delta_v_abs[1])
    assert readouts(s)["deviation_1"] == "+0.0 km/h"


def test_moving_the_poi_changes_delta_v_as_the_core_model_says():
    s = fresh()
    before = readouts(s)["delta_v_1"]
    x, y = s.explorer.poi[0] + 0.6, s.explorer.poi[1] - 0.4
    s.set_poi(x, y)
    r = core_impact(s, (x, y), s.explorer.contact_plane_angle)
    assert readouts(s)["delta_v_1"] == kmh_text(r.delta_v_abs[0])
    assert readouts(s)["delta_v_1"] != before
    ref = core_impact(s, *_reconstruction(s))
    expected = ms_to_kmh(r.delta_v_abs[1] - ref.delta_v_abs[1])
    assert readouts(s)["deviation_2"] == f"{expected:+.1f} km/h"


def _reconstruction(s: AppState):
    case = load_case(s.case_path)
    return resolve_contact(case)


def test_contact_plane_in_degrees_restitution_and_friction_reach_the_model():
    s = fresh()
    s.set_contact_plane_deg(30.0)
    s.set_restitution(0.4)
    s.set_friction(0.9)
    r = core_impact(s, s.explorer.poi, rad(30.0), e=0.4, mu=0.9)
    assert s.explorer.contact_plane_angle == pytest.approx(rad(30.0))
    assert s.explorer.result.delta_v_abs == pytest.approx(r.delta_v_abs)
    assert readouts(s)["energy"] == f"{round(r.energy_loss / 1000.0, 1) + 0.0:.1f} kJ"


def test_out_of_range_parameters_are_refused_with_a_message():
    s = fresh()
    e0, mu0 = s.explorer.restitution, s.explorer.friction
    s.set_restitution(1.5)
    assert "Restitution" in s.message and s.explorer.restitution == e0
    s.set_friction(-0.1)
    assert "Friction" in s.message and s.explorer.friction == mu0
    s.set_poi(float("nan"), 0.0)
    assert "POI x" in s.message
    s.set_contact_plane_deg(float("inf"))
    assert "Contact plane" in s.message


def test_geometric_rule_button_uses_the_contact_module_and_reconstruction_restores():
    s = fresh()
    case = load_case(s.case_path)
    c = geometric_contact(*collision_outlines(case))
    s.set_poi(s.explorer.poi[0] + 1.0, s.explorer.poi[1] + 1.0)
    s.set_friction(1.2)
    s.snap_geometric()
    assert s.explorer.poi == pytest.approx(tuple(c.poi))
    assert s.explorer.contact_plane_angle == pytest.approx(c.contact_plane_angle)
    s.snap_reconstruction()
    poi, cpa = _reconstruction(s)
    assert s.explorer.poi == pytest.approx(poi) and s.explorer.contact_plane_angle == pytest.approx(
        cpa
    )
    assert s.explorer.friction == case.collision.friction
    assert readouts(s)["deviation_1"] == "+0.0 km/h"


@settings(max_examples=60)
@given(
    x=st.floats(-1e4, 1e4),
    y=st.floats(-1e4, 1e4),
    angle=st.floats(-720.0, 720.0),
)
def test_any_poi_and_plane_give_a_consistent_readout_never_an_exception(default_state, x, y, angle):
    s = default_state
    s.set_poi(x, y)
    s.set_contact_plane_deg(angle)
    assert s.message == ""
    r = core_impact(s, (x, y), rad(angle), e=s.explorer.restitution, mu=s.explorer.friction)
    separating = "No momentum exchange" in readouts(s)["status"]
    assert separating == r.separating
    if r.separating:
        assert readouts(s)["delta_v_1"] == "0.0 km/h"
    s.snap_reconstruction()


def test_separating_contact_reads_no_momentum_exchange():
    s = fresh()
    # Find a plane at which the contact separates, with the core model as the oracle.
    for a in np.arange(-180.0, 180.0, 5.0):
        if core_impact(
            s, s.explorer.poi, rad(a), e=s.explorer.restitution, mu=s.explorer.friction
        ).separating:
            break
    else:
        pytest.fail("no separating plane found for the default case")
    s.set_contact_plane_deg(float(a))
    assert readouts(s)["status"].startswith("No momentum exchange")
    assert readouts(s)["energy"] == "0.0 kJ"
    assert explain(s)["sliding_test"].startswith("vN >= 0")


def test_far_away_poi_is_flagged_outside_the_outlines():
    s = fresh()
    s.set_poi(s.explorer.poi[0] + 500.0, s.explorer.poi[1] - 500.0)
    assert "outside both vehicle outlines" in readouts(s)["poi_note"]
    s.snap_reconstruction()
    assert readouts(s)["poi_note"] == ""


def test_explain_panel_numbers_are_the_models_intermediates(default_state):
    s = default_state
    s.snap_reconstruction()
    r = core_impact(s, s.explorer.poi, s.explorer.contact_plane_angle)
    c1, c2, c3 = r.c
    assert explain(s)["c1"].startswith(f"c1 = {c1:.4e}") and "(eq 17)" in explain(s)["c1"]
    assert f"{c3:.4e}" in explain(s)["c3"] and "(eq 19)" in explain(s)["c3"]
    vT, vN = r.rel_velocity_pre_tn
    # in the unit in force, and in m/s (the unit of the equations' c1-c3 [1/kg] times N s)
    assert explain(s)["vT"].startswith(f"vT = {ms_to_kmh(vT):.3f} km/h ({vT:.3f} m/s)")
    assert explain(s)["vN"].startswith(f"vN = {ms_to_kmh(vN):.3f} km/h ({vN:.3f} m/s)")
    T, N = r.impulse_tn
    assert f"T = (1 + e) T_C = {T:.1f}" in explain(s)["T"] and "(eq 22)" in explain(s)["T"]
    assert f"{N:.1f}" in explain(s)["N"] and "(eq 23)" in explain(s)["N"]
    tf, nf = r.full_tn
    sliding_claimed = "so sliding" in explain(s)["sliding_test"]
    assert sliding_claimed == (abs(tf) > s.explorer.friction * abs(nf))
    assert sliding_claimed == r.sliding


# ---------------------------------------------------------------------------------- sensitivity map
def test_sensitivity_map_is_zero_at_its_centre_and_matches_scalar_impacts():
    s = fresh()
    m = s.sensitivity_map(n=21, half_size=2.0)
    assert m.deviation_kmh.shape == (21, 21)
    assert m.xs[10] == pytest.approx(s.explorer.poi[0]) and m.ys[10] == pytest.approx(
        s.explorer.poi[1]
    )
    assert m.deviation_kmh[10, 10] == pytest.approx(0.0, abs=1e-9)
    ref = s.explorer.result.delta_v_abs[0]
    rng = np.random.default_rng(7)
    for j, i in rng.integers(0, 21, size=(6, 2)):
        r = core_impact(
            s,
            (m.xs[i], m.ys[j]),
            s.explorer.contact_plane_angle,
            e=s.explorer.restitution,
            mu=s.explorer.friction,
        )
        assert m.deviation_kmh[j, i] == pytest.approx(ms_to_kmh(r.delta_v_abs[0] - ref), abs=1e-6)
        assert bool(m.separating[j, i]) == r.separating
    contacting = np.abs(m.deviation_kmh[~m.separating])
    assert m.limit_kmh == pytest.approx(np.percentile(contacting, 95.0))
    assert 0.0 < m.limit_kmh <= contacting.max()


def test_sensitivity_map_relative_to_the_reconstruction_and_other_vehicle():
    s = fresh()
    s.set_poi(s.explorer.poi[0] + 0.5, s.explorer.poi[1])
    s.set_map_reference("reconstruction")
    s.set_map_vehicle(1)
    m = s.sensitivity_map(n=11, half_size=1.0)
    # The centre is the current POI: its deviation is current minus reconstruction, vehicle 2.
    expected = ms_to_kmh(s.explorer.result.delta_v_abs[1] - s.explorer.reference.delta_v_abs[1])
    assert m.deviation_kmh[5, 5] == pytest.approx(expected, abs=1e-9)
    s.set_map_vehicle(5)
    assert "Map vehicle" in s.message and s.map.vehicle == 1


def test_map_image_rows_follow_y_and_columns_follow_x():
    from crashviz.app.scene import map_image_rgba
    from crashviz.app.sensitivity import SensitivityMap

    xs = np.linspace(0.0, 1.0, 4)
    ys = np.linspace(0.0, 1.0, 3)
    dev = np.zeros((3, 4))
    dev[2, 3] = 5.0  # largest x, largest y: red
    dev[0, 0] = -5.0  # smallest x, smallest y: blue
    m = SensitivityMap(xs, ys, dev, np.zeros((3, 4), bool), 0, "current", 10.0, 5.0)
    img = map_image_rgba(m)
    assert img.shape == (3, 4, 4)
    assert img[2, 3, 0] > 150 and img[2, 3, 2] < 80  # red at row 2 (viser: rows grow toward +y)
    assert img[0, 0, 2] > 150 and img[0, 0, 0] < 80  # blue at row 0


# ---------------------------------------------------------------------------------- replay
@pytest.fixture(scope="module")
def replay_state() -> AppState:
    s = AppState.from_path(None)
    assert s.ensure_replay(), s.message
    return s


def test_replay_runs_are_the_forward_simulation(replay_state):
    from crashviz.sim.simulate import simulate

    case = load_case(replay_state.case_path)
    for system in SYSTEMS:
        direct = simulate(case, system)
        run = replay_state.replay.runs[system]
        assert run.collision == direct.collision
        np.testing.assert_allclose(run.trajectory.pose, direct.trajectory.pose)


def test_replay_time_is_clamped_and_impact_readouts_appear_at_the_impact(replay_state):
    s = replay_state
    s.select_replay_system("baseline")
    run = s.replay.runs["baseline"]
    assert run.collision
    s.set_time(-100.0)
    assert s.replay.time == s.replay.start()
    s.set_time(run.time - 0.5)
    assert replay_readouts(s)["outcome"].startswith("Impact ahead")
    s.set_time(run.time + 0.05)
    dv = run.impact.delta_v_abs
    assert kmh_text(dv[0]) in replay_readouts(s)["outcome"]
    assert kmh_text(dv[1]) in replay_readouts(s)["outcome"]
    s.set_time(1e9)
    assert s.replay.time == s.replay.end()


def test_replay_cms_readouts_follow_the_trajectory(replay_state):
    s = replay_state
    s.select_replay_system("cms-1", ghost="baseline")
    assert s.replay.ghost == "baseline"
    run = s.replay.runs["cms-1"]
    tr = run.trajectory
    k = int(np.flatnonzero(tr.brake > 0.0)[0]) if np.any(tr.brake > 0.0) else len(tr.t) // 2
    s.set_time(float(tr.t[k]))
    assert s.replay.frame() == k
    assert ("braking" in replay_readouts(s)["cms"]) == (tr.brake[k] > 0.0)
    sf = int(tr.sensor_frame[k])
    if sf >= 0:
        assert ("detected yes" in replay_readouts(s)["cms"]) == bool(tr.detected[sf])
    s.select_replay_system("nope")
    assert "Unknown system" in s.message


def test_ray_colours_mark_vehicle_hits_and_occluded_rays(replay_state):
    from crashviz.app.replay import RAY_COLOURS, ray_segments

    run = replay_state.replay.runs["cms-1"]
    tr = run.trajectory
    frames = [k for k in range(len(tr.t)) if tr.sensor_frame[k] >= 0]
    assert frames
    saw_occluder = False
    for k in frames[:: max(1, len(frames) // 40)]:
        pts, colours = ray_segments(run, k)
        hit = tr.ray_hit[tr.sensor_frame[k]]
        red = np.all(colours[:, 0] == RAY_COLOURS["vehicle"], axis=1)
        grey = np.all(colours[:, 0] == RAY_COLOURS["occluder"], axis=1)
        assert np.array_equal(red, hit == 0) and np.array_equal(grey, hit >= 1)
        np.testing.assert_allclose(pts[:, 1, :2], tr.ray_end[tr.sensor_frame[k]], atol=1e-5)
        saw_occluder |= bool(np.any(hit >= 1))
    assert saw_occluder, "the default case is an obstructed one: some rays must end on an occluder"


def test_playback_advances_at_the_chosen_speed_and_stops_at_the_end(replay_state):
    s = replay_state
    s.select_replay_system("baseline")
    s.set_time(s.replay.start())
    s.set_replay_speed(2.0)
    s.replay.playing = True
    done = s.advance(0.25)
    assert s.replay.time == pytest.approx(s.replay.start() + 0.5)
    assert not done
    while not s.advance(1.0):
        pass
    assert s.replay.time == s.replay.end() and not s.replay.playing
    s.set_replay_speed(1.0)


def test_export_is_one_self_contained_html_file(replay_state):
    from crashviz.app.replay import export_html

    s = replay_state
    s.select_replay_system("cms-2", ghost="baseline")
    html = export_html(s, fps=5.0)
    assert html.lstrip().lower().startswith("<!doctype html>")
    assert "__VISER_EMBED_DATA__" in html
    # Offline: no external scripts, styles or fetches of the recording.
    assert "<script src=" not in html and '<link rel="stylesheet" href="http' not in html
    assert "playbackPath" not in html


# ---------------------------------------------------------------------------------- GUI binding
@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_gui_fields_gizmo_and_readouts_stay_in_sync(server):
    from crashviz.app.gui import AppConfig, Session
    from crashviz.app.scene import yaw_wxyz

    session = Session(server.gui, server.scene, AppConfig())
    s = session.state
    x0 = s.explorer.poi[0]
    # A user typing into "POI x [m]" (viser runs the callbacks on assignment too).
    session.poi_x.value = x0 + 0.5
    assert s.explorer.poi[0] == pytest.approx(x0 + 0.5)
    assert session.explorer.gizmo.position[0] == pytest.approx(x0 + 0.5)
    assert readouts(s)["delta_v_1"] in session.readouts_md.content

    # A gizmo drag: position and yaw go to the state and back into the fields.
    class Drag:
        position = (1.25, -0.75, 1.6)
        wxyz = yaw_wxyz(rad(40.0))

    session._on_gizmo(Drag)
    assert s.explorer.poi == pytest.approx((1.25, -0.75))
    assert session.poi_x.value == pytest.approx(1.25) and session.poi_y.value == pytest.approx(
        -0.75
    )
    assert session.cp_deg.value == pytest.approx(40.0)
    r = core_impact(s, (1.25, -0.75), rad(40.0), e=s.explorer.restitution, mu=s.explorer.friction)
    assert kmh_text(r.delta_v_abs[0]) in session.readouts_md.content

    session.close()


def test_gui_shows_a_broken_case_instead_of_stopping(server, tmp_path):
    from crashviz.app.gui import AppConfig, Session

    bad = tmp_path / "bad.toml"
    bad.write_text("this is not toml = = =")
    session = Session(server.gui, server.scene, AppConfig(initial_case=bad))
    assert session.case_error_md.visible and "bad.toml" in session.case_error_md.content
    assert session.explorer is None
    session.case_path_text.value = str(default_case_path())
    session._open(session.case_path_text.value)
    session.refresh()
    assert session.explorer is not None and not session.case_error_md.visible
    session.close()


def test_view_defaults_to_loopback_and_rejects_a_bad_port():
    from crashviz.cli.main import build_parser, main

    args = build_parser().parse_args(["view"])
    assert args.host == "127.0.0.1" and args.case is None
    assert main(["view", "--port", "70000"]) == 2


def test_serve_binds_loopback_and_lists_the_library():
    from crashviz.app.server import serve

    app = serve(None, port=0)
    try:
        assert app.server.get_host() == "127.0.0.1"
        assert app.url.startswith("http://127.0.0.1:")
        names = set(app.config.library)
        assert {p.name for p in Path(library_dir()).glob("*.toml")} <= names
    finally:
        app.stop()


# ---------------------------------------------------------------------------------- car asset
def test_committed_car_asset_is_the_generator_output_with_a_visible_front():
    from crashviz.app.carmesh import asset_path, build_car_parts, load_car_parts

    assert asset_path().is_file()
    loaded, built = load_car_parts(), build_car_parts()
    for name, mesh in built.items():
        np.testing.assert_allclose(
            np.sort(loaded[name].vertices, axis=0), np.sort(mesh.vertices, axis=0), atol=1e-5
        )
        assert loaded[name].is_watertight
    # Front (+x): headlights there, tail lights at the rear, and the hood is lower than the boot.
    assert loaded["headlights"].bounds[0, 0] > 0.4 and loaded["taillights"].bounds[1, 0] < -0.4
    body = loaded["body"].vertices
    front_top = body[body[:, 0] > 0.4, 2].max()
    rear_top = body[body[:, 0] < -0.4, 2].max()
    assert front_top < rear_top
    assert math.isclose(loaded["body"].bounds[1, 0] - loaded["body"].bounds[0, 0], 1.0)


# ---------------------------------------------------------------------------------- scene helpers
@given(st.floats(-math.pi + 1e-9, math.pi))
def test_gizmo_yaw_round_trips_through_the_quaternion(angle):
    from crashviz.app.scene import wxyz_yaw, yaw_wxyz

    assert wxyz_yaw(yaw_wxyz(angle)) == pytest.approx(angle, abs=1e-9)


@given(
    st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
)
def test_flat_arrow_runs_from_start_to_tip_with_symmetric_head(a, b):
    from crashviz.app.scene import flat_arrow

    start, end = np.array([*a, 1.0]), np.array([*b, 1.0])
    v = flat_arrow(start, end, shaft=0.1, head=0.4, head_length=0.5)
    assert np.allclose(v[:, 2], 1.0)
    assert np.allclose(v[5], end)  # the tip
    assert np.allclose(0.5 * (v[0] + v[3]), start)  # shaft starts at the start point
    assert np.allclose(0.5 * (v[4] + v[6]), 0.5 * (v[1] + v[2]))  # head base on the shaft end
    d = np.linalg.norm(end[:2] - start[:2])
    if d > 1e-6:
        assert np.linalg.norm(v[4, :2] - v[6, :2]) == pytest.approx(0.4)


def test_case_dropdown_switches_cases_and_export_button_writes_html(server, tmp_path):
    from crashviz.app.gui import AppConfig, Session, library_cases

    lib = library_cases()
    session = Session(server.gui, server.scene, AppConfig(library=lib, export_dir=tmp_path))
    other = next(name for name, p in lib.items() if p.resolve() != default_case_path().resolve())
    session.case_dropdown.value = other  # what a user's pick sends
    assert session.state.case_path == lib[other]
    assert session.state.scenario.case_id == load_case(lib[other]).id
    assert session.explorer is not None
    session.set_mode("Replay")
    assert session.replay.scene_handles is not None and session.state.replay.runs
    session.replay._export(None)
    written = list(tmp_path.glob("crashviz-replay-*.html"))
    assert len(written) == 1 and "__VISER_EMBED_DATA__" in written[0].read_text()
    assert str(written[0]) in session.replay.export_info.content
    session.close()


@given(st.floats(1e-3, 1e4))
def test_colour_limit_rounds_up_by_at_most_half(x):
    from crashviz.app.scene import nice_limit

    lim = nice_limit(x)
    assert lim >= max(x, 0.1) - 1e-12
    assert lim <= 1.5 * max(x, 0.1) + 1e-12


def test_case_text_in_the_app_panels_is_escaped(tmp_path):
    # viser renders markdown and HTML panels unsanitised: a vehicle name from the case must
    # arrive as text, not as an element
    import msgspec

    from crashviz.app.gui import page_title, readouts_markdown
    from crashviz.app.state import AppState
    from crashviz.case.schema import default_case_path, load_case, save_case

    bad = "<img src=x onerror=alert(2)>"
    case = load_case(default_case_path())
    vehicles = [msgspec.structs.replace(case.vehicles[0], name=bad), *case.vehicles[1:]]
    path = tmp_path / "xss_app.toml"
    save_case(msgspec.structs.replace(case, id="xss_app", vehicles=vehicles), path)
    state = AppState.from_path(path)
    md = readouts_markdown(state)
    assert "<img" not in md and "&lt;img src=x onerror=alert(2)&gt;" in md
    assert page_title(state) == "crashviz \u2014 xss_app"


# ---------------------------------------------------------------------------------- reconstruction
def impact_with(state: AppState, *, speed=None, direction=None, mass=None, inertia=None, pose=None):
    """The impact model on the case file's configuration with per-vehicle overrides
    ({i: value}; speed [m/s], direction [rad], pose (x, y, heading [rad])), the state's POI,
    plane, e and mu."""
    case = load_case(state.case_path)
    states = []
    for i, (v, cv) in enumerate(zip(case.vehicles, case.collision.vehicles, strict=True)):
        vx, vy = cv.velocity
        s = (speed or {}).get(i, math.hypot(vx, vy))
        d = (direction or {}).get(i, math.atan2(vy, vx))
        x, y, h = (pose or {}).get(i, (*cv.position, cv.heading))
        states.append(
            VehicleState(
                (mass or {}).get(i, v.mass),
                (inertia or {}).get(i, v.yaw_inertia),
                (x, y),
                h,
                (s * math.cos(d), s * math.sin(d)),
                cv.yaw_rate,
            )
        )
    return impact(
        *states,
        poi=state.explorer.poi,
        contact_plane_angle=state.explorer.contact_plane_angle,
        restitution=state.explorer.restitution,
        friction=state.explorer.friction,
    )


def test_speed_edit_changes_delta_v_to_the_impact_models_value():
    from crashviz.core.units import kmh_to_ms

    s = fresh()
    before = readouts(s)["delta_v_1"]
    s.set_speed_kmh(0, 62.0)
    r = impact_with(s, speed={0: kmh_to_ms(62.0)})
    assert readouts(s)["delta_v_1"] == kmh_text(r.delta_v_abs[0]) != before
    assert readouts(s)["delta_v_2"] == kmh_text(r.delta_v_abs[1])
    assert readouts(s)["speed_1"] == "62.0 km/h" and "speed1" in readouts(s)["edited"]
    # the deviation is still against the case as loaded
    ref = core_impact(s, *_reconstruction(s))
    assert (
        readouts(s)["deviation_1"]
        == f"{ms_to_kmh(r.delta_v_abs[0] - ref.delta_v_abs[0]):+.1f} km/h"
    )


def test_direction_mass_inertia_and_pose_edits_reach_the_impact_and_the_run_out():
    from crashviz.analysis import reconstruct

    s = fresh()
    case = load_case(s.case_path)
    x, y = case.collision.vehicles[0].position
    s.set_direction_deg(1, -70.0)
    s.set_mass(0, 1800.0)
    s.set_yaw_inertia(1, 4000.0)
    s.set_vehicle_pose(0, x - 0.1, y + 0.05, 2.0)
    assert s.message == ""
    r = impact_with(
        s,
        direction={1: rad(-70.0)},
        mass={0: 1800.0},
        inertia={1: 4000.0},
        pose={0: (x - 0.1, y + 0.05, rad(2.0))},
    )
    assert s.explorer.result.delta_v_abs == pytest.approx(r.delta_v_abs, rel=1e-9)
    assert readouts(s)["mass_1"] == "1800 kg" and readouts(s)["direction_2"] == "-70.0 deg"
    # the run-out is the reconstruction module's at the same configuration
    rec = (
        reconstruct.from_case(case)
        .with_direction(1, rad(-70.0))
        .with_mass(0, 1800.0)
        .with_yaw_inertia(1, 4000.0)
        .with_pose(0, x - 0.1, y + 0.05, rad(2.0))
    )
    np.testing.assert_allclose(s.editor.post.rest, reconstruct.post_crash(rec).rest, atol=1e-9)
    # the outlines moved with the pose: the geometric rule sees the new overlap
    c = geometric_contact(*(v.outline() for v in s.editor.vehicles))
    assert s.explorer.contact.poi == pytest.approx(tuple(c.poi))
    # away from the case's configuration the explorer (like the simulation, contact mode auto)
    # applies the geometric rule, not the case's recorded POI
    assert s.explorer.poi == pytest.approx(tuple(c.poi)) and s.editor.post.contact_source == "rule"
    assert s.explorer.contact_plane_angle == pytest.approx(c.contact_plane_angle)


def test_post_crash_paths_rest_and_secondary_impacts_are_the_run_outs():
    from crashviz.analysis import reconstruct

    # the library case whose run-out has the most secondary impacts
    path = library_dir() / "09_tap_full_geometric.toml"
    s = AppState.from_path(path)
    ro = reconstruct.post_crash(reconstruct.from_case(load_case(path))).runout
    assert ro.impacts
    for i in range(2):
        p = run_out_path(s.editor, i)
        assert 2 <= len(p) <= 400
        np.testing.assert_allclose(p[0], ro.pose[0, i, :2])
        np.testing.assert_allclose(p[-1], ro.rest[i, :2])
        word = "at rest" if ro.at_rest[i] else "still moving"
        assert readouts(s)[f"rest_{i + 1}"].startswith(word)
        assert f"({ro.rest[i, 0]:.2f}, {ro.rest[i, 1]:.2f}) m" in readouts(s)[f"rest_{i + 1}"]
        corners = rest_outline(s.editor, i)
        assert corners.mean(axis=0) == pytest.approx(ro.rest[i, :2], abs=1.0)
    hits = secondary_impacts(s.editor)
    assert [(t, p, k) for t, p, k in hits] == [
        (im.t, (im.poi[0], im.poi[1]), im.kind) for im in ro.impacts
    ]
    im = ro.impacts[0]
    assert f"POI ({im.poi[0]:.2f}, {im.poi[1]:.2f}) m" in readouts(s)["secondary"]
    assert (
        readouts(s)["rest_error_1"] == "no recorded rest" and recorded_outline(s.editor, 0) is None
    )


def test_rest_error_readout_for_a_case_with_recorded_rest(tmp_path):
    from crashviz.analysis import reconstruct

    path = write_rest_case(tmp_path)
    s = AppState.from_path(path)
    assert s.loaded, s.case_error
    case = load_case(path)
    recorded = reconstruct.recorded_rest(case)
    dist, dh = reconstruct.rest_error(
        reconstruct.post_crash(reconstruct.from_case(case)).rest, recorded
    )
    for i in range(2):
        assert readouts(s)[f"rest_error_{i + 1}"] == f"{dist[i]:.2f} m, {dh[i]:.1f} deg"
        assert dist[i] > 0.1  # the case's own speeds do not end at the recorded rest
        assert recorded_outline(s.editor, i).mean(axis=0) == pytest.approx(recorded[i, :2], abs=1.0)


def test_fit_to_rest_positions_and_undo_restores(tmp_path):
    s = AppState.from_path(write_rest_case(tmp_path))
    before = dict(readouts(s))
    rec0 = reconstruction(s)
    s.fit_rest()
    assert s.message == "" and s.editor.fit_result is not None
    fitted = s.editor.fit_result.fitted
    assert reconstruction(s).speed(0) == pytest.approx(fitted["speed1"])
    assert readouts(s)["speed_1"] == kmh_text(fitted["speed1"])
    for i in range(2):
        m, d = s.editor.fit_result.rest_error_m[i], s.editor.fit_result.rest_error_deg[i]
        assert readouts(s)[f"rest_error_{i + 1}"] == f"{m:.2f} m, {d:.1f} deg"
    assert "Fitted speed 1 =" in readouts(s)["fit"]
    # the fit found (close to) the speeds the rest poses were made with
    assert fitted["speed1"] == pytest.approx(1.04 * rec0.speed(0), rel=0.02)
    s.undo_fit()
    assert reconstruction(s) == rec0
    assert {k: v for k, v in readouts(s).items() if k != "fit"} == {
        k: v for k, v in before.items() if k != "fit"
    }
    assert readouts(s)["fit"].startswith("Fit undone")
    s.undo_fit()
    assert "no fit to undo" in s.message and reconstruction(s) == rec0


def test_fit_without_recorded_rest_says_so():
    s = fresh()
    rec = reconstruction(s)
    s.fit_rest()
    assert "records no rest positions" in s.message and reconstruction(s) == rec


def test_save_writes_a_valid_case_next_to_the_opened_one_and_never_overwrites(tmp_path):
    from crashviz.case.tools import validate_file

    path = write_rest_case(tmp_path)
    s = AppState.from_path(path)
    s.set_speed_kmh(0, 55.0)
    first = s.save_case()
    assert first == tmp_path / "rest_recorded_reconstruction.toml" and s.message == ""
    assert validate_file(first) == [] and str(first) in readouts(s)["save"]
    saved = load_case(first)
    assert math.hypot(*saved.collision.vehicles[0].velocity) == pytest.approx(
        reconstruction(s).speed(0)
    )
    second = s.save_case("")  # empty = next to the case again, a new name
    assert second == tmp_path / "rest_recorded_reconstruction_2.toml"
    text = first.read_text()
    assert s.save_case(first) is None and "exists" in s.message
    assert first.read_text() == text
    assert s.save_case(tmp_path / "no_such_dir" / "x.toml") is None and "Save failed" in s.message


def test_bad_configuration_values_keep_the_old_ones_with_a_message():
    s = fresh()
    before, rec = dict(readouts(s)), reconstruction(s)
    for action, word in (
        (lambda: s.set_mass(0, -1.0), "mass"),
        (lambda: s.set_mass(1, float("nan")), "Mass"),
        (lambda: s.set_yaw_inertia(1, 0.0), "yaw inertia"),
        (lambda: s.set_speed_kmh(0, -5.0), "speed"),
        (lambda: s.set_speed_kmh(0, "fast"), "Speed"),
        (lambda: s.set_speed_kmh(2, 50.0), "Vehicle"),
        (lambda: s.set_direction_deg(1, float("inf")), "Direction"),
        (lambda: s.set_vehicle_pose(0, 0.0, float("nan"), 0.0), "y of vehicle 1"),
    ):
        action()
        assert word in s.message, s.message
        assert reconstruction(s) == rec and readouts(s) == before


def test_reconstruction_button_undoes_every_edit_and_fit(tmp_path):
    s = AppState.from_path(write_rest_case(tmp_path))
    before, rec0 = dict(readouts(s)), reconstruction(s)
    s.set_speed_kmh(1, 40.0)
    s.set_mass(0, 1500.0)
    s.set_poi(s.explorer.poi[0] + 0.3, s.explorer.poi[1])
    s.fit_rest()
    s.snap_reconstruction()
    assert reconstruction(s) == rec0 and readouts(s) == before and readouts(s)["edited"] == ""


def test_gui_configuration_fields_edit_the_reconstruction_and_refuse_bad_values(server, tmp_path):
    from crashviz.app.gui import AppConfig, Session, postcrash_markdown
    from crashviz.case.tools import validate_file

    session = Session(server.gui, server.scene, AppConfig(initial_case=write_rest_case(tmp_path)))
    s = session.state
    fields = session.config_fields[0]
    fields["speed"].value = 57.0  # a user typing into "Speed 1 [km/h]"
    assert readouts(s)["speed_1"] == "57.0 km/h"
    assert readouts(s)["delta_v_1"] in session.readouts_md.content
    assert readouts(s)["rest_error_1"] in session.postcrash_md.content
    assert "57.0 km/h" in session.facts_md.content
    mass = fields["mass"].value
    fields["mass"].value = -3.0
    assert fields["mass"].value == mass  # back to the value in force
    assert "mass of vehicle 1" in postcrash_markdown(s)
    session._run(s.fit_rest)  # what "Fit to rest positions" runs
    assert "Fitted speed 1" in session.postcrash_md.content
    assert fields["speed"].value == pytest.approx(ms_to_kmh(reconstruction(s).speed(0)), abs=1e-3)
    session.save_path_text.value = str(tmp_path / "from_gui.toml")
    session._run(session._save)
    assert validate_file(tmp_path / "from_gui.toml") == []
    assert "from_gui.toml" in session.postcrash_md.content
    # the replay hides the configuration with the other explorer panels, and its drawings
    session.set_mode("Replay")
    session.refresh()
    assert not session.config_folder.visible and not session.explorer.paths[0].visible
    session.set_mode("Explorer")
    session.refresh()
    assert session.config_folder.visible and session.explorer.paths[0].visible
    session.close()


# ------------------------------------------------------------------------ teacher view (issue 13)
@pytest.mark.parametrize(
    "text",
    ["1.5", "-2", "+3", ".5", "5.", "1e-3", "-7.25E+2", "1e9", "  4.125  ", "0", "-0.0"],
)
def test_parse_number_takes_plain_decimals_exactly(text):
    from crashviz.app.gui import parse_number

    value, why = parse_number(text)
    assert why == "" and value == float(text.strip())


@pytest.mark.parametrize(
    "text", ["", "   ", "abc", "1.2.3", "nan", "NaN", "inf", "-inf", "1e999", "1,5", "0x10", "1e"]
)
def test_parse_number_refuses_what_is_not_a_finite_number(text):
    from crashviz.app.gui import parse_number

    value, why = parse_number(text)
    assert value is None and why


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_parse_number_round_trips_every_finite_float(x):
    from crashviz.app.gui import parse_number

    assert parse_number(repr(x)) == (x, "")


def test_number_field_refuses_typed_text_and_keeps_the_value_in_force(server):
    from crashviz.app.gui import AppConfig, Session

    session = Session(server.gui, server.scene, AppConfig())
    s = session.state
    poi, dv = s.explorer.poi, readouts(s)["delta_v_1"]
    for bad, why in (("1e9", "within"), ("abc", "not a number")):
        session.poi_x.value = bad  # typed into "POI x [m]"
        assert s.explorer.poi == poi and readouts(s)["delta_v_1"] == dv
        assert session.poi_x.note.visible and why in session.poi_x.note.content
    session.poi_x.value = "1.23456"
    assert s.explorer.poi == (1.23456, poi[1]) and not session.poi_x.note.visible
    session.close()


def test_speed_unit_switch_changes_the_text_not_the_physics():
    s = fresh()
    r = s.explorer.result
    kmh = readouts(s)["delta_v_1"]
    assert s.set_speed_unit("m/s")
    assert s.explorer.result is r  # nothing rerun
    assert readouts(s)["delta_v_1"] == f"{round(float(r.delta_v_abs[0]), 1):.1f} m/s"
    v = math.hypot(*load_case(s.case_path).collision.vehicles[0].velocity)
    assert readouts(s)["speed_1"] == f"{round(v, 1):.1f} m/s"
    assert not s.set_speed_unit("mph") and "mph" in s.message
    assert s.speed_unit == "m/s"
    assert s.set_speed_unit("km/h") and readouts(s)["delta_v_1"] == kmh


def test_speed_fields_follow_the_unit_switch(server):
    from crashviz.app.gui import AppConfig, Session

    session = Session(server.gui, server.scene, AppConfig())
    v = math.hypot(*load_case(session.state.case_path).collision.vehicles[0].velocity)
    session._run(lambda: session.set_speed_unit("m/s"))
    f = session.config_fields[0]["speed"]
    assert f.handle.label == "Speed 1 [m/s]" and f.value == pytest.approx(v, abs=1e-12)
    f.value = 10.0  # typed in m/s
    assert reconstruction(session.state).speed(0) == pytest.approx(10.0)
    session.close()


@pytest.mark.parametrize("dx", [-0.6, 0.0, 0.45])
def test_momentum_diagram_chains_close_and_the_impulse_joins_p1_to_p1_post(dx):
    from crashviz.app.gui import momentum_diagram, momentum_svg

    s = fresh()
    assert s.set_poi(s.explorer.poi[0] + dx, s.explorer.poi[1] - 0.5 * dx)
    d = momentum_diagram(s)
    seg = d.segments()
    case = load_case(s.case_path)
    m = [v.mass for v in case.vehicles]
    p_pre = [m[i] * np.asarray(case.collision.vehicles[i].velocity) for i in range(2)]
    np.testing.assert_allclose(seg["p1"][1] - seg["p1"][0], p_pre[0])
    np.testing.assert_allclose(seg["p2"][1] - seg["p2"][0], p_pre[1])
    scale = np.hypot(*p_pre[0]) + np.hypot(*p_pre[1])
    # momentum is conserved: the two chains end in the same point
    np.testing.assert_allclose(seg["p2"][1], seg["p2'"][1], atol=1e-9 * scale)
    assert d.closure() < 1e-9 * scale
    # p1 + P = p1', with P the core model's impulse
    r = core_impact(
        s,
        s.explorer.poi,
        s.explorer.contact_plane_angle,
        e=s.explorer.restitution,
        mu=s.explorer.friction,
    )
    np.testing.assert_allclose(seg["P"][1] - seg["P"][0], r.impulse, rtol=1e-9)
    np.testing.assert_allclose(seg["P"][1], seg["p1'"][1], atol=1e-9 * scale)
    # and as drawn: the pixel ends of the SVG's lines meet the same way
    import re

    lines = {
        n: np.array([float(v) for v in xs])
        for n, *xs in re.findall(
            r"data-name=\"([^\"]+)\" x1='([-\d.]+)' y1='([-\d.]+)' x2='([-\d.]+)' y2='([-\d.]+)'",
            momentum_svg(d),
        )
    }
    assert set(lines) == {"p1", "p2", "p1'", "p2'", "P"}
    np.testing.assert_allclose(lines["p2"][2:], lines["p2'"][2:], atol=0.02)
    np.testing.assert_allclose(lines["P"][:2], lines["p1"][2:], atol=0.02)
    np.testing.assert_allclose(lines["P"][2:], lines["p1'"][2:], atol=0.02)


@pytest.mark.parametrize("case_name", ["05_tap_slide_manual.toml", None])
def test_delta_v_in_vehicle_axes_is_the_ground_delta_v_turned_by_the_heading(case_name):
    s = AppState.from_path(None if case_name is None else library_dir() / case_name)
    case = load_case(s.case_path)
    r = core_impact(
        s,
        s.explorer.poi,
        s.explorer.contact_plane_angle,
        e=s.explorer.restitution,
        mu=s.explorer.friction,
    )
    for i in range(2):
        lon, lat = delta_v_vehicle_axes(s.explorer, s.editor.vehicles, i)
        # the norm is the core model's delta-v
        assert math.hypot(lon, lat) == pytest.approx(r.delta_v_abs[i], rel=1e-9)
        # turning (lon, lat) by the heading gives the ground-frame delta-v back
        h = case.collision.vehicles[i].heading
        ground = np.array(
            [lon * math.cos(h) - lat * math.sin(h), lon * math.sin(h) + lat * math.cos(h)]
        )
        dv = np.asarray(r.velocity_post[i]) - np.asarray(case.collision.vehicles[i].velocity)
        np.testing.assert_allclose(ground, dv, atol=1e-9 * (1 + np.hypot(*dv)))


def _pinhole(frame, pts, size, fov):
    """Pixels of ground points seen by a camera at ``frame.position`` looking straight down
    (screen up = +y): the pinhole law, independent of how the frame was computed."""
    w, h = size
    f = 0.5 * h / math.tan(0.5 * fov)
    cx, cy, cz = frame.position
    p = np.asarray(pts, dtype=float)
    return np.column_stack([0.5 * w + f * (p[:, 0] - cx) / cz, 0.5 * h - f * (p[:, 1] - cy) / cz])


@pytest.mark.parametrize("size", [(1920, 1080), (1400, 900), (1280, 1024)])
def test_topdown_frame_puts_both_cars_and_their_rest_in_the_free_part_of_the_canvas(size):
    from crashviz.app.gui import explorer_frame
    from crashviz.app.scene import PANEL_PX

    s = fresh()
    fov = math.radians(50.0)
    frame = explorer_frame(s, size, fov)
    rests = [rest_outline(s.editor, i) for i in range(2)]
    for ring in [v.outline() for v in s.editor.vehicles] + rests:
        px = _pinhole(frame, ring, size, fov)
        assert px[:, 0].min() > 0 and px[:, 0].max() < size[0] - PANEL_PX
        assert px[:, 1].min() > 0 and px[:, 1].max() < size[1]
    for v in s.editor.vehicles:
        px = _pinhole(frame, v.outline(), size, fov)
        assert px[:, 0].min() > 0 and px[:, 0].max() < size[0] - PANEL_PX
        assert px[:, 1].min() > 0 and px[:, 1].max() < size[1]
        # corners front-right, front-left, rear-left, rear-right: length along 0 -> 3
        length = float(np.hypot(*(px[0] - px[3])))
        assert length == pytest.approx(v.length * frame.px_per_m, rel=1e-6)
        if size == (1920, 1080):
            assert length >= 150.0  # issue 13: cars at least ~150 px long at 1920 px


def test_topdown_frame_fits_a_wide_layout_and_never_zooms_past_its_limit():
    from crashviz.app.scene import TOPDOWN_MAX_PX_PER_M, topdown_frame

    fov = math.radians(50.0)
    pts = np.array([[-40.0, -2.0], [40.0, 3.0]])
    frame = topdown_frame(pts, image_size=(1920, 1080), fov=fov, margin=1.0, panel_px=400)
    px = _pinhole(frame, pts, (1920, 1080), fov)
    assert px[:, 0].min() > 0 and px[:, 0].max() < 1520 + 1e-6
    # the span fills the free width (it is the binding side)
    assert px[:, 0].max() - px[:, 0].min() == pytest.approx(80.0 / 82.0 * 1520, rel=1e-6)
    single = topdown_frame(np.zeros((1, 2)), image_size=(1920, 1080), fov=fov)
    assert single.px_per_m == pytest.approx(TOPDOWN_MAX_PX_PER_M)


def test_contour_segments_lie_on_their_level_of_a_linear_field():
    from crashviz.app.scene import contour_segments

    xs, ys = np.linspace(-2, 2, 41), np.linspace(-1, 3, 31)
    gx, gy = np.meshgrid(xs, ys)
    field = 2.0 * gx - 0.5 * gy  # planar: marching squares is exact on it
    levels = [-3.0, 0.0, 1.7]
    seg = contour_segments(xs, ys, field, levels)
    vals = 2.0 * seg[..., 0] - 0.5 * seg[..., 1]
    assert len(seg) > 0
    assert np.all(np.min(np.abs(vals[..., None] - np.array(levels)), axis=-1) < 1e-9)
    # a NaN corner drops its cells and nothing else breaks
    field[10, 10] = np.nan
    assert len(contour_segments(xs, ys, field, levels)) <= len(seg)


def test_facts_call_the_librarys_manual_poi_a_synthetic_perturbation():
    from crashviz.app.casedata import SYNTHETIC_POI_NOTE
    from crashviz.app.gui import facts_markdown

    manual = AppState.from_path(library_dir() / "05_tap_slide_manual.toml")
    case = load_case(manual.case_path)
    assert case.collision.contact.rule == "manual"
    assert case.provenance["contact"].startswith("SYNTHETIC")
    assert "synthetic perturbation" in facts_markdown(manual)
    assert readouts(manual)["edited"] == ""  # opening a case edits nothing
    geometric = AppState.from_path(
        library_dir() / "19_scp_nearside_obstructed_slide_geometric.toml"
    )
    assert load_case(geometric.case_path).collision.contact.rule != "manual"
    assert SYNTHETIC_POI_NOTE not in facts_markdown(geometric)


@pytest.mark.parametrize("orbit", [1, -1])
def test_prism_top_of_a_non_convex_building_stays_in_its_footprint(orbit):
    """The extruded top of an L or U (drawn by the app) covers the footprint exactly: its
    triangles' areas add up to the polygon's and none covers the notch (a fan from vertex 0
    would for the U)."""
    from crashviz.app.scene import _prism

    ell = np.array([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], dtype=float)
    u = np.array([[0, 0], [9, 0], [9, 8], [6, 8], [6, 3], [3, 3], [3, 8], [0, 8]], dtype=float)
    for poly in (ell[::orbit], u[::orbit], np.roll(u, 2, axis=0)[::orbit]):
        v, f = _prism(poly, 4.0)
        top = [tri for tri in f if (v[tri, 2] == 4.0).all()]
        assert len(top) == len(poly) - 2
        foot = shapely.Polygon(poly)
        total = 0.0
        for tri in top:
            t = shapely.Polygon(v[tri, :2])
            total += t.area
            assert foot.buffer(1e-9).contains(t)
        assert total == pytest.approx(foot.area, rel=1e-12)
        assert len(f) == 2 * len(poly) + len(top)  # the side walls as before


# ---------------------------------------------------------------------------- panel (issue 26)
def test_a_fit_saved_from_the_app_reopens_to_the_rest_poses_shown(tmp_path):
    # the saved case's configuration moved by mm before, and the rest 0.1-1 m with it
    s = AppState.from_path(write_rest_case(tmp_path))
    s.fit_rest()
    assert s.editor.fit_result is not None and s.message == ""
    shown = s.editor.post.rest.copy()
    saved = s.save_case(tmp_path / "fitted.toml")
    assert saved is not None, s.message
    again = AppState.from_path(saved)
    assert again.loaded, again.case_error
    dist = np.hypot(*(again.editor.post.rest[:, :2] - shown[:, :2]).T)
    assert dist.max() <= 1e-3, dist
    assert np.abs(again.editor.post.rest[:, 2] - shown[:, 2]).max() <= 1e-4
    for i in range(2):  # the fitted speeds at full precision
        assert reconstruction(again).speed(i) == pytest.approx(
            reconstruction(s).speed(i), rel=1e-12
        )
    assert "ends at the edited rest poses" in readouts(s)["save"]
    # the recorded rest poses went with it, and the rest error reads the same
    assert np.array_equal(again.editor.recorded, s.editor.recorded)
    for i in (1, 2):
        assert readouts(again)[f"rest_error_{i}"] == readouts(s)[f"rest_error_{i}"]


def test_rest_poses_typed_in_the_app_are_the_fits_target_and_are_saved(tmp_path):
    from crashviz.analysis import reconstruct

    s = AppState.from_path(write_rest_case(tmp_path))
    target = s.editor.recorded.copy()
    case = tmp_path / "no_rest.toml"
    assert s.clear_recorded_rest(0) and s.clear_recorded_rest(1)
    assert s.editor.recorded is None and "recorded rest" in edits(s)
    assert s.save_case(case) is not None
    t = AppState.from_path(case)
    assert t.editor.recorded is None and edits(t) == []
    t.fit_rest()
    assert "records no rest positions" in t.message
    for i in range(2):
        x, y, h = target[i]
        assert t.set_recorded_rest(i, x, y, math.degrees(h))
    assert np.allclose(t.editor.recorded, target, rtol=0, atol=1e-12)
    dist, _ = reconstruct.rest_error(t.editor.post.rest, t.editor.recorded)
    assert readouts(t)["rest_error_1"] == f"{dist[0]:.2f} m, {_[0]:.1f} deg"
    assert fit_text(t.editor, t.speed_unit) == ""  # the "Not fitted" of before has lost its cause
    assert not t.set_recorded_rest(0, float("nan"), 0.0, 0.0) and "Rest x" in t.message
    assert not t.set_recorded_rest(1, 0.0, 5e3, 0.0) and "Rest y" in t.message
    assert np.allclose(t.editor.recorded, target, rtol=0, atol=1e-12)
    out = t.save_case(tmp_path / "typed_rest.toml")
    assert out is not None
    saved = load_case(out)
    assert np.array_equal(reconstruct.recorded_rest(saved), t.editor.recorded)
    assert "entered in crashviz" in saved.provenance["rest"]
    t.snap_reconstruction()  # back to the case as loaded: no rest poses
    assert t.editor.recorded is None


def test_the_fit_varies_what_the_user_ticks(tmp_path):
    s = AppState.from_path(write_rest_case(tmp_path))
    assert s.fit_vary == ("speed1", "speed2")
    assert s.set_fit_vary(["speed2", "friction"])
    assert s.fit_vary == ("speed2", "friction")  # in the fit's order
    rec0 = reconstruction(s)
    s.fit_rest()
    assert s.editor.fit_result is not None and s.editor.fit_result.vary == ("speed2", "friction")
    assert reconstruction(s).speed(0) == rec0.speed(0)  # not ticked: kept
    assert "friction =" in fit_text(s.editor, s.speed_unit) and "speed 2 =" in fit_text(
        s.editor, s.speed_unit
    )
    assert s.set_fit_vary([])
    s.fit_rest()
    assert "tick at least one" in s.message
    assert not s.set_fit_vary(["mass1"]) and "unknown quantity" in s.message


def test_a_fit_of_poi_and_friction_moves_the_explorers_values_and_undo_moves_them_back(tmp_path):
    # the explorer is the one owner of POI, plane, e and mu: a fit that varies them changes what
    # the explorer holds and the impact it shows, and its undo gives them back
    s = AppState.from_path(write_rest_case(tmp_path))
    poi0, mu0 = s.explorer.poi, s.explorer.friction
    assert s.set_fit_vary(["poi", "friction"])
    s.fit_rest()
    assert s.message == "", s.message
    fitted = s.editor.fit_result.fitted
    assert s.explorer.poi == pytest.approx(tuple(fitted["poi"]))
    assert s.explorer.friction == pytest.approx(fitted["friction"])
    assert {"poi", "friction"} <= set(edits(s))
    r = core_impact(s, s.explorer.poi, s.explorer.contact_plane_angle, mu=s.explorer.friction)
    assert readouts(s)["delta_v_1"] == kmh_text(r.delta_v_abs[0])
    s.undo_fit()
    assert s.explorer.poi == poi0 and s.explorer.friction == mu0 and edits(s) == []


def test_restitution_and_friction_refuse_values_outside_their_sliders():
    from crashviz.app.checks import LIMITS

    s = fresh()
    mu = s.explorer.friction
    assert not s.set_friction(19.0) and "Friction must be between 0 and 1.5" in s.message
    assert not s.set_friction(float("inf")) and s.explorer.friction == mu
    assert s.set_friction(LIMITS["friction"][1]) and s.explorer.friction == 1.5
    assert not s.set_restitution(1.01) and s.set_restitution(0.0)


def test_slider_boxes_refuse_with_the_note_and_the_note_goes_with_its_cause(server, monkeypatch):
    import crashviz.app.gui as gui

    monkeypatch.setattr(gui, "REVERT_S", 0.05)
    session = gui.Session(server.gui, server.scene, gui.AppConfig())
    s = session.state
    mu, dv = s.explorer.friction, readouts(s)["delta_v_1"]
    f = session.friction
    f.handle.value = 19.0  # what the box sends for a typed "1e9"
    assert s.explorer.friction == mu and readouts(s)["delta_v_1"] == dv
    assert (
        f.note.visible and "Not taken" in f.note.content and f"In force: {mu:g}" in f.note.content
    )
    assert wait_for(lambda: f.handle.value == mu)  # the slider shows the value in force again
    f.handle.value = 0.6
    assert s.explorer.friction == 0.6 and not f.note.visible
    # a refused typed number: its note stays while it is the last thing done ...
    session.poi_x.value = "abc"
    assert session.poi_x.note.visible
    session.poi_x.value = "1e9"
    assert session.poi_x.note.visible and "within" in session.poi_x.note.content
    # ... and goes with the next action elsewhere (here Reconstruction), text back in force
    session._user(s.snap_reconstruction)
    assert not session.poi_x.note.visible
    assert session.poi_x.handle.value == gui.number_text(s.explorer.poi[0], 4)
    f.handle.value = -1.0
    assert f.note.visible
    session._user(lambda: session.set_view("3D"))
    assert not f.note.visible and f.handle.value == s.explorer.friction
    session.close()


def wait_for(cond, timeout: float = 5.0) -> bool:
    import time

    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def test_open_with_an_empty_or_unchanged_path_says_so_and_keeps_the_edits(server, tmp_path):
    from crashviz.app.gui import AppConfig, Session

    path = write_rest_case(tmp_path)
    session = Session(server.gui, server.scene, AppConfig(initial_case=path))
    s = session.state
    assert session.case_path_text.value == str(path)  # as given
    s.set_speed_kmh(0, 47.0)
    rec = reconstruction(s)
    session.case_path_text.value = ""
    session._user(session._open_typed)
    assert reconstruction(s) == rec and s.case_path == path  # not the default case
    assert session.case_error_md.visible and "empty" in session.case_error_md.content
    assert "speed1" in session.case_error_md.content
    session.case_path_text.value = str(path)
    session._user(session._open_typed)
    assert reconstruction(session.state) == rec and "already open" in session.case_error_md.content
    session._user(session.state.snap_reconstruction)  # the note goes with the next action
    assert not session.case_error_md.visible
    # without edits the same path reads the file again (it may have changed on disk)
    session._user(session._open_typed)
    assert (
        reconstruction(session.state) != rec and "again from disk" in session.case_error_md.content
    )
    session.close()


def test_case_file_shows_the_path_as_given_or_relative_never_the_machines(
    server, tmp_path, monkeypatch
):
    from crashviz.app.gui import AppConfig, Session, library_cases

    lib = library_cases()
    name = default_case_path().name
    monkeypatch.chdir(default_case_path().parent.parent)  # a source checkout's root
    session = Session(server.gui, server.scene, AppConfig(library=dict(lib)))
    assert session.case_path_text.value == f"cases/{name}"
    session.close()
    monkeypatch.chdir(tmp_path)  # the library is not under the working folder
    session = Session(server.gui, server.scene, AppConfig(library=dict(lib)))
    assert session.case_path_text.value == name  # the dropdown's name, no machine path
    other = sorted(set(lib) - {name})[0]
    session.case_dropdown.value = other
    assert session.state.case_path.name == other and session.case_path_text.value == other
    session.case_path_text.value = name  # a library name opens the library case
    session._user(session._open_typed)
    assert session.state.case_path.name == name and session.state.loaded
    (tmp_path / "mine.toml").write_text(default_case_path().read_text())
    session.case_path_text.value = "mine.toml"
    session._user(session._open_typed)
    assert session.state.case_path == Path("mine.toml")
    assert session.case_path_text.value == "mine.toml"  # as typed
    session.close()


def test_the_unit_switch_covers_every_speed_in_the_panel_and_the_map_legend(server):
    from crashviz.app.gui import AppConfig, Session

    session = Session(server.gui, server.scene, AppConfig())
    session.map_show.value = True  # the map is off by default; its legend is empty until shown
    session._user(lambda: None)
    assert "km/h" in session.map_legend.content
    session._user(lambda: session.set_speed_unit("m/s"))
    texts = {
        "readouts": session.readouts_md.content,
        "facts": session.facts_md.content,
        "post-crash": session.postcrash_md.content,
        "explain": session.explain_md.content,
        "map legend": session.map_legend.content,
    }
    for where, text in texts.items():
        assert "km/h" not in text, where
    assert "m/s" in texts["map legend"] and "m/s" in texts["explain"]
    m = session.state.sensitivity_map(centre=session.state.map.centre)
    assert f"({m.reference_kmh / 3.6:.1f} m/s)" in texts["map legend"]
    session.close()
