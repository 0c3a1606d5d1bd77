"""The explorer's plan and 3D views, the drag and replay coalescing, without a browser.

Expectations come from laws (a pinhole camera's projection written out here, a 24-bit depth
buffer's resolution, the framing's own definition) or from the state the scene draws, never
from a stored copy of the scene's output. The browser side (the page's own camera, label sizes
in pixels, readouts and frames per second) is tests/browser/test_plan_view_browser.py.
"""

from __future__ import annotations

import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from crashviz.app import scene as S
from crashviz.app.settle import MAP_SETTLE_S, Settle
from crashviz.app.state import AppState, readouts


@pytest.fixture(scope="module")
def server():
    from crashviz.app.viserhost import stop_server, viser_server

    srv = viser_server()
    yield srv
    stop_server(srv)


def look_at_pixels(points, position, look_at, size, fov) -> np.ndarray:
    """Pixels of ``points`` (N, 3) for a pinhole at ``position`` aimed at ``look_at``, +z up,
    vertical field of view ``fov``: written out independently of the scene module."""
    p = np.asarray(position, dtype=float)
    f = np.asarray(look_at, dtype=float) - p
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = np.asarray(points, dtype=float) - p
    z = v @ f
    assert np.all(z > 0)
    k = 0.5 * size[1] / math.tan(0.5 * fov)
    return np.column_stack([0.5 * size[0] + k * (v @ r) / z, 0.5 * size[1] - k * (v @ u) / z])


# ------------------------------------------------------------------------------ plan layers
def test_plan_layers_are_ordered_millimetres_apart_and_within_a_centimetre_of_the_ground():
    order = [
        "grid", "road", "road_lines", "occluder", "map", "contours", "path", "rest", "recorded",
        "secondary", "car", "outline", "overlap", "plane", "arrow_pre", "arrow_rim",
        "arrow_post", "impulse", "scale_bar", "gizmo", "label",
    ]  # fmt: skip
    z = [getattr(S.PLAN, k) for k in order]
    assert np.all(np.diff(z) >= S.PLAN_STEP - 1e-12), "layers out of order"
    # the flattened car's roof stays under its outline, the map under the car
    assert S.PLAN.car + S.CAR_HEIGHT * S.PLAN.car_scale() < S.PLAN.outline
    assert S.PLAN.map < S.PLAN.car
    assert S.PLAN_TOP <= 0.012 and S.PLAN.top() == S.PLAN_TOP
    assert S.SOLID.car_scale() == 1.0 and not S.SOLID.flat and S.PLAN.flat


@pytest.mark.parametrize("height", [8.0, 25.0, 60.0, 150.0])
def test_the_top_down_near_plane_lets_a_24_bit_depth_buffer_resolve_the_plans_layers(height):
    # reversed or not, a 24-bit fixed-point buffer resolves dz = d^2 / (near 2^24) at distance d
    near = S.topdown_near(height)
    assert near >= S.NEAR_MIN  # viser's background quad, 1 m in front, is clipped
    resolution = height**2 / (near * 2**24)
    assert resolution < 0.5 * S.PLAN_STEP
    if height <= 40.0:  # and with the user zoomed out 3 times from a usual framing
        assert (3 * height) ** 2 / (near * 2**24) < S.PLAN_STEP
    assert near <= 0.1 * height + S.NEAR_MIN  # zooming in 10 times clips nothing
    # viser's default near plane of 0.01 m could not
    assert height**2 / (0.01 * 2**24) > 0.5 * S.PLAN_STEP or height < 10


def test_contour_colour_is_no_other_elements():
    others = [
        *S.VEHICLE_COLOURS, *S.PRE_COLOURS, *S.POST_COLOURS, S.ARROW_RIM, S.RECORDED_COLOUR,
        S.SECONDARY_COLOUR, S.IMPULSE_COLOUR, S.PLANE_COLOUR, S.OVERLAP_COLOUR,
        *S.PART_COLOURS.values(), *S.OCCLUDER_COLOURS.values(), S.SCALE_BAR_COLOUR,
        S.GRID_CELL_COLOUR, S.GRID_SECTION_COLOUR, S.ROAD_COLOUR, S.ROAD_LINE_COLOUR,
        (128, 128, 128),  # the map's "no momentum exchange" grey
        (255, 0, 0), (0, 255, 0), (0, 0, 255),  # the gizmo's axes (viser's)
    ]  # fmt: skip
    ramp = S.diverging_rgb(np.linspace(-1.0, 1.0, 41))  # every colour the map itself shows
    d = np.linalg.norm(np.asarray([*others, *ramp], dtype=float) - S.CONTOUR_COLOUR, axis=1)
    assert d.min() > 60.0, d.min()


def test_simplified_paths_stay_within_their_tolerance_and_keep_their_ends():
    t = np.linspace(0.0, 1.0, 400)
    path = np.column_stack([12.0 * t, 3.0 * np.sin(2.5 * t) + 0.5 * t**3])
    out = S.simplify_polyline(path, 0.005)
    assert len(out) < 60 and np.allclose(out[[0, -1]], path[[0, -1]])
    line = shapely.LineString(out)
    assert max(line.distance(shapely.Point(p)) for p in path) <= 0.005 + 1e-9
    # marching-squares iso-lines join into polylines and lose only sub-centimetre detail
    xs = ys = np.linspace(-2.5, 2.5, 100)
    gx, gy = np.meshgrid(xs, ys)
    field = np.hypot(gx - 0.3, gy + 0.2)
    seg = S.contour_segments(xs, ys, field, [1.0, 2.0])
    simple = S.simplify_segments(seg, 0.01)
    assert len(simple) < 0.5 * len(seg)
    ends = simple.reshape(-1, 2)
    r = np.hypot(ends[:, 0] - 0.3, ends[:, 1] + 0.2)
    assert np.min(np.abs(r[:, None] - [1.0, 2.0]), axis=1).max() < 0.01


# ------------------------------------------------------------------------------ 3D framing
@pytest.mark.parametrize("fov_deg", [50.0, 75.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oblique_frame_shows_every_point_in_the_free_part_of_the_canvas(fov_deg, seed):
    rng = np.random.default_rng(seed)
    pts = np.column_stack(
        [rng.uniform(-15, 10, 60), rng.uniform(-25, 5, 60), rng.uniform(0, 1.6, 60)]
    )
    size, fov, margin = (1920, 1080), math.radians(fov_deg), 40.0
    f = S.oblique_frame(pts, image_size=size, fov=fov, margin_px=margin)
    px = look_at_pixels(pts, f.position, f.look_at, size, fov)
    free = size[0] - S.PANEL_PX
    assert px[:, 0].min() >= margin - 1e-6 and px[:, 0].max() <= free - margin + 1e-6
    assert px[:, 1].min() >= margin - 1e-6 and px[:, 1].max() <= size[1] - margin + 1e-6
    # as close as it can be: the points reach the margin on some side
    slack = min(
        px[:, 0].min() - margin, free - margin - px[:, 0].max(),
        px[:, 1].min() - margin, size[1] - margin - px[:, 1].max(),
    )  # fmt: skip
    assert slack < 1.0
    assert abs(f.look_at[2]) < 1e-9  # the orbit turns about a ground point
    d = np.subtract(f.position, f.look_at)
    assert np.allclose(
        d / np.linalg.norm(d), S.OBLIQUE_DIRECTION / np.linalg.norm(S.OBLIQUE_DIRECTION)
    )


# ------------------------------------------------------------------------------ the explorer scene
def test_views_move_every_node_between_the_plan_and_3d_and_light_them(server):
    from crashviz.app.gui import AppConfig, Session

    session = Session(server.gui, server.scene, AppConfig())
    try:
        ex = session.explorer
        assert ex.layers is S.PLAN  # the default view is Top-down
        assert S._LIGHTING[server.scene][0] is True
        session.set_view("3D")
        assert ex.layers is S.SOLID and S._LIGHTING[server.scene][0] is False
        assert ex.gizmo.position[2] == pytest.approx(S.SOLID.gizmo)
        assert ex.cars[0].parts[0].scale == (1.0, 1.0, 1.0)
        assert ex.outlines[0].position[2] == pytest.approx(S.SOLID.outline)
        assert not ex.scale_bar.visible
        session.set_view("Top-down")
        assert ex.layers is S.PLAN and S._LIGHTING[server.scene][0] is True
        nodes = [*ex.outlines, ex.plane, *ex.paths, *ex.rest_outlines, ex.secondary, ex.scale_bar]
        for h in nodes:
            assert 0.0 <= h.position[2] <= S.PLAN_TOP
            assert np.all(np.asarray(h.points)[..., 2] == 0.0)  # geometry at the node's z
        assert ex.gizmo.position[2] == pytest.approx(S.PLAN.gizmo)
        assert ex.cars[0].parts[0].scale[2] == pytest.approx(S.PLAN.car_scale())
        for o in ex.site.occluders:
            top = o.height * (
                o.node.parts[0].scale[2] if isinstance(o.node, S.Car) else o.node.scale[2]
            )
            assert top <= 0.0011
        # the plan's grid covers the framed ground, beyond the canvas on every side
        x0, x1, y0, y1 = ex.site.ground.extent()
        (cx, cy), (hw, hh) = session.frame.look_at, session.frame.half_size
        assert x0 <= cx - hw and x1 >= cx + hw and y0 <= cy - hh and y1 >= cy + hh
        assert (x1 - x0) < 2.0 * (2.0 * hw) + 20.0  # not the 80 m of the 3D view
    finally:
        session.close()


def test_a_drag_redraws_the_readouts_every_update_and_the_scene_once_it_settles(server):
    from crashviz.app.gui import AppConfig, Session

    session = Session(server.gui, server.scene, AppConfig())
    try:
        with session.lock:
            session.map_show.value = True
        ex, st = session.explorer, session.state
        image = ex.map_image.image.copy()
        x0, y0 = st.explorer.poi
        a = st.explorer.contact_plane_angle
        n = np.array([-math.sin(a), math.cos(a)])
        for k in range(1, 21):
            h = SimpleNamespace(position=(x0 + 0.02 * k * n[0], y0 + 0.02 * k * n[1], 0.0),
                                wxyz=S.yaw_wxyz(a))  # fmt: skip
            session._on_gizmo(h)
            assert readouts(st)["delta_v_1"] in session.readouts_md.content
        assert ex.skipped >= 15  # the scene followed at most once a second
        assert np.array_equal(ex.map_image.image, image)  # the map waits for the drag to end
        final = np.array(st.explorer.poi)
        assert wait(lambda: session.map_settle.runs >= 1, 5.0 + MAP_SETTLE_S)
        with session.lock:
            plane = np.asarray(ex.plane.points)[0, :, :2]
            assert np.allclose(plane.mean(axis=0), final, atol=1e-5)  # through the final POI
            assert not np.array_equal(ex.map_image.image, image)  # and the map redrawn
    finally:
        session.close()


def wait(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_settle_runs_once_after_a_burst_and_never_after_close():
    calls = []
    done = threading.Event()
    s = Settle(0.15, lambda: (calls.append(time.monotonic()), done.set()))
    t0 = time.monotonic()
    for _ in range(10):
        last = time.monotonic()
        s.poke()
        time.sleep(0.03)
    assert done.wait(2.0)
    assert len(calls) == 1 and calls[0] - last >= 0.14 and calls[0] - t0 >= 0.4
    s.poke()
    s.close()
    time.sleep(0.3)
    assert len(calls) == 1


# ------------------------------------------------------------------------------ replay
@pytest.fixture(scope="module")
def replay_state() -> AppState:
    s = AppState.from_path(None)
    assert s.ensure_replay()
    return s


def test_the_replay_opens_at_the_first_time_both_cars_are_drawn_large(replay_state):
    from crashviz.app.replay import REPLAY_MIN_CAR_PX, opening_time, replay_framing

    s = replay_state
    aspect, fov, h = 16.0 / 9.0, math.radians(50.0), 1080
    t = opening_time(s.replay, s.scenario, aspect=aspect, fov=fov, image_height=h)
    focal = 0.5 * h / math.tan(0.5 * fov)
    shortest = min(v.length for v in s.scenario.vehicles)

    def car_px(tk: float) -> float:
        return (
            shortest
            * focal
            / replay_framing(s.replay, s.scenario, tk, aspect=aspect, fov=fov).position[2]
        )

    run = s.replay.runs[s.replay.system]
    assert s.replay.start() < t < run.time  # before the impact, after the far-apart start
    assert car_px(t) >= REPLAY_MIN_CAR_PX
    assert car_px(t - 0.05) < REPLAY_MIN_CAR_PX
    assert car_px(s.replay.start()) < 0.5 * REPLAY_MIN_CAR_PX  # why it does not open at 0


def test_the_replay_ground_covers_what_the_following_camera_shows(replay_state, server):
    from crashviz.app.replay import ReplayScene, replay_framing, visible_box

    s = replay_state
    aspect, fov = 16.0 / 9.0, math.radians(50.0)
    rs = ReplayScene.build(
        server.scene, s.replay, s.scenario, prefix="/test_replay", aspect=aspect, fov=fov
    )
    try:
        x0, x1, y0, y1 = rs.ground.extent()
        for tk in np.arange(s.replay.start(), s.replay.end(), 0.25):
            bx0, bx1, by0, by1 = visible_box(
                replay_framing(s.replay, s.scenario, float(tk), aspect=aspect, fov=fov), aspect
            )
            assert x0 <= bx0 and bx1 <= x1 and y0 <= by0 and by1 <= y1, tk
        # ray nodes keep their size from frame to frame: updated in place, never rebuilt
        s.select_replay_system("cms-1")
        seen: dict[str, object] = {}
        for tk in np.arange(s.replay.start(), s.replay.start() + 2.0, 0.1):
            s.set_time(float(tk))
            rs.update(s.replay)
            for kind, h in (("rays", rs.rays), ("misses", rs.misses)):
                if h is not None:
                    assert seen.setdefault(kind, h) is h, f"{kind} rebuilt at t = {tk:.1f} s"
        assert seen, "no sensor rays drawn"
    finally:
        rs.remove()
        s.select_replay_system("baseline")
