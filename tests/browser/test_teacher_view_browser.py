"""The view a teacher projects, in headless Chromium against the real app server (in this
process, so a test can also read the session it drives): the top-down framing and its scale, the
legend and the momentum diagram, the speed-unit switch, and one test per defect of issue 13 that
would have caught it (case path and dropdown, replay after a case switch, parked vehicles, typed
numbers, the case title, a broken case). Expected numbers come from the core modules.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from crashviz.app.scene import PANEL_PX
from crashviz.case.schema import default_case_path
from crashviz.case.tools import load_case, resolve_contact
from crashviz.core.units import ms_to_kmh
from tests.browser.conftest import (
    expected_delta_v_row,
    field_input,
    label_locator,
    open_session,
    quat_matrix,
    type_number,
    wait_text,
    wait_until,
)

pytestmark = pytest.mark.browser

OTHER_CASE = "19_scp_nearside_obstructed_slide_geometric.toml"
"""A library case with parked vehicles, other than the default."""


@pytest.fixture
def tab(app, browser_context):
    """``tab(width, height) -> (page, session)``: a new tab on the app, explorer built."""
    pages = []

    def factory(width: int = 1400, height: int = 900):
        page = browser_context.new_page()
        pages.append(page)
        page.set_viewport_size({"width": width, "height": height})
        return page, open_session(app, page)

    yield factory
    for page in pages:
        page.close()


def choose(page, label: str, option: str) -> None:
    box = page.get_by_label(label, exact=True)
    box.scroll_into_view_if_needed()
    box.click(force=True)  # the panel re-renders while the page settles
    page.get_by_role("option", name=option, exact=True).click()


def project(cam, box, pts) -> np.ndarray:
    """Page pixels of ground points (N, 3) through the camera the browser reports (pinhole of
    vertical field of view ``fov`` over the canvas height, viser's camera frame: x right, y down,
    z forward)."""
    rot = quat_matrix(cam.wxyz)
    pos = np.asarray(cam.position, dtype=float)
    focal = 0.5 * box["height"] / math.tan(0.5 * cam.fov)
    c = (np.asarray(pts, dtype=float) - pos) @ rot  # rows: rot.T @ (p - pos)
    return np.column_stack(
        [
            box["x"] + 0.5 * box["width"] + focal * c[:, 0] / c[:, 2],
            box["y"] + 0.5 * box["height"] + focal * c[:, 1] / c[:, 2],
        ]
    )


# ------------------------------------------------------------------------------------ views
@pytest.mark.slow
def test_top_down_default_frames_both_cars_at_least_150_px_long(tab, img_dir, dismiss):
    page, session = tab(1920, 1080)
    cam = session.client.camera
    # the browser reports the 1920 x 1080 canvas, and the session frames with it
    assert wait_until(lambda: cam.image_width == 1920 and session._camera_known)
    assert wait_until(lambda: quat_matrix(cam.wxyz)[2, 2] < -0.999), "camera not looking down"
    frame = session.frame
    assert wait_until(lambda: np.allclose(cam.position, frame.position, atol=1e-3))
    box = page.locator("canvas").first.bounding_box()
    assert box is not None and box["width"] == 1920
    sc = session.state.scenario
    lengths = []
    for v in sc.vehicles:
        ring = np.column_stack([v.outline(), np.zeros(4)])
        px = project(cam, box, ring)
        # corners are front-right, front-left, rear-left, rear-right: length along 0 -> 3
        lengths.append(float(np.hypot(*(px[0] - px[3]))))
        assert px[:, 0].min() > 0 and px[:, 0].max() < box["width"] - PANEL_PX
        assert px[:, 1].min() > 0 and px[:, 1].max() < box["height"]
    print(f"car lengths on screen: {lengths[0]:.0f} px, {lengths[1]:.0f} px")
    assert min(lengths) >= 150.0
    # the camera geometry the frame was made with says the same: length * f / h
    f = 0.5 * 1080 / math.tan(0.5 * cam.fov)
    assert lengths[0] == pytest.approx(sc.vehicles[0].length * f / frame.height, rel=0.02)

    # the scale bar's label, and the 3D view switches it off
    bar = session.explorer.scale_length
    assert bar in (1.0, 2.0, 5.0, 10.0) and session.explorer.scale_bar.visible
    page.get_by_role("button", name="3D", exact=True).click()
    assert wait_until(lambda: quat_matrix(cam.wxyz)[2, 2] > -0.95), "3D view not applied"
    assert wait_until(lambda: not session.explorer.scale_bar.visible)
    page.get_by_role("button", name="Top-down", exact=True).click()
    assert wait_until(lambda: quat_matrix(cam.wxyz)[2, 2] < -0.999)

    # the README's picture: top-down, legend and momentum diagram in view
    for folder in ("Collision configuration", "Explain (eqs 15-25)", "POI sensitivity map"):
        page.get_by_text(folder, exact=True).click()
    page.get_by_text("Legend", exact=True).scroll_into_view_if_needed()
    wait_text(page, "impulse on vehicle 1, at the POI")
    assert page.locator("svg[data-diagram='momentum']").is_visible()
    page.wait_for_timeout(2500)  # let the scene settle
    dismiss(page)
    page.wait_for_timeout(500)
    page.screenshot(path=str(img_dir / "explorer.png"))


def test_legend_names_every_element_and_the_momentum_diagram_closes(tab):
    page, session = tab()
    body = page.inner_text("body")
    for words in (
        "vehicle 1",
        "vehicle 2",
        "POI gizmo",
        "contact plane",
        "impulse on vehicle 1",
        "pre-crash velocity",
        "post-crash velocity",
        "post-crash CoG path",
        "simulated rest outline",
        "recorded rest outline",
        "secondary impact",
        "sensitivity map",
    ):
        assert words in body, words
    # the diagram in the page: both chains end in the same pixel, the impulse joins p1 and p1'
    lines = {
        ln.get_attribute("data-name"): [
            float(ln.get_attribute(a)) for a in ("x1", "y1", "x2", "y2")
        ]
        for ln in page.locator("svg[data-diagram='momentum'] line[data-name]").all()
    }
    assert set(lines) == {"p1", "p2", "p1'", "p2'", "P"}
    assert lines["p2"][2:] == pytest.approx(lines["p2'"][2:], abs=0.02)
    assert lines["P"][:2] == pytest.approx(lines["p1"][2:], abs=0.02)
    assert lines["P"][2:] == pytest.approx(lines["p1'"][2:], abs=0.02)
    # the impulse in N s and the delta-v in the vehicle's axes are shown
    r = session.state.explorer.result
    wait_text(page, f"{math.hypot(*r.impulse):.0f} N s on vehicle 1")
    assert "Delta-v long / lat" in page.inner_text("body")


def test_speed_unit_switch_changes_every_explorer_speed(tab):
    page, session = tab()
    case = load_case(default_case_path())
    poi = resolve_contact(case)[0]
    wait_text(page, expected_delta_v_row(poi, case))
    choose(page, "Speed unit", "m/s")
    wait_text(page, expected_delta_v_row(poi, case, "m/s"))
    speed = math.hypot(*case.collision.vehicles[0].velocity)
    wait_text(page, f"{speed:.1f} m/s")  # the facts
    page.get_by_text("Collision configuration", exact=True).click()
    assert wait_until(lambda: label_locator(page, "Speed 1 [m/s]").count() == 1)
    assert float(field_input(page, "Speed 1 [m/s]").input_value()) == pytest.approx(speed, abs=1e-3)
    body = page.inner_text("body")
    assert "km/h" not in body.split("Momentum")[0].split("Explorer", 1)[-1]


# ------------------------------------------------------------------------------------ defects
def test_case_file_follows_the_dropdown_and_opens_the_chosen_case(tab):
    page, session = tab()
    other = load_case(session.config.library[OTHER_CASE])
    choose(page, "Case", OTHER_CASE)
    wait_text(page, other.title)
    box = page.locator(
        "xpath=//label[text()='Case file']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
        "//input"
    )
    assert wait_until(lambda: box.input_value().endswith(OTHER_CASE)), box.input_value()
    page.get_by_role("button", name="Open case file").click()
    assert wait_until(lambda: session.state.scenario.case_id == other.id)
    page.wait_for_timeout(500)
    assert session.state.scenario.case_id == other.id  # not the old case again
    wait_text(page, other.title)


def test_a_case_switch_in_replay_shows_the_new_cases_replay(tab):
    page, session = tab()
    page.get_by_role("button", name="Replay", exact=True).click()
    page.get_by_label("System", exact=True).wait_for()
    assert wait_until(lambda: session.replay.scene_handles is not None, 60)
    choose(page, "Case", OTHER_CASE)
    other = load_case(session.config.library[OTHER_CASE])
    assert wait_until(lambda: session.state.scenario.case_id == other.id)
    assert wait_until(
        lambda: session.replay.scene_handles is not None and session.state.replay.runs, 90
    )
    assert session.mode == "Replay"
    assert "No replay yet" not in page.inner_text("body")
    names = [v.name for v in session.state.scenario.vehicles]
    for name in names:
        wait_text(page, name)


def test_parked_vehicles_are_drawn_as_cars_on_their_footprints(tab):
    page, session = tab()
    choose(page, "Case", OTHER_CASE)
    case = load_case(session.config.library[OTHER_CASE])
    assert wait_until(lambda: session.state.scenario.case_id == case.id and session.explorer)
    parked = [o for o in case.occluders if o.kind == "parked_vehicle"]
    assert parked
    with session.lock:  # the scene as built for the new case, not half-way through a rebuild
        frames = {h.name: h for h in session.explorer.world if hasattr(h, "wxyz")}
    for k, occ in enumerate(case.occluders):
        if occ.kind != "parked_vehicle":
            continue
        poly = np.asarray(occ.polygon, dtype=float)
        frame = next(h for name, h in frames.items() if name.endswith(f"/occluders/{k}"))
        # a car frame at the footprint's centre, turned along its long side
        assert np.allclose(frame.position[:2], poly.mean(axis=0), atol=1e-6)
        edge = poly[1] - poly[0] if np.hypot(*(poly[1] - poly[0])) > 3 else poly[2] - poly[1]
        heading = 2.0 * math.atan2(frame.wxyz[3], frame.wxyz[0])
        cross = math.cos(heading) * edge[1] - math.sin(heading) * edge[0]
        assert abs(cross) / np.hypot(*edge) < 1e-6


def test_typed_numbers_are_refused_with_a_message_or_used_exactly(tab):
    page, session = tab()
    case = load_case(default_case_path())
    poi = resolve_contact(case)[0]
    row = expected_delta_v_row(poi, case)
    wait_text(page, row)
    box = field_input(page, "POI x [m]")
    shown = box.input_value()
    # each refusal is waited for by its own words: the previous entry's "Not taken" note may
    # still be on the page when the next one is typed
    for bad, why in (
        ("1e9", "within 1000 m"),
        ("abc", "'abc' is not a number"),
        ("1.2.3", "'1.2.3' is not a number"),
    ):
        type_number(page, "POI x [m]", bad)
        wait_text(page, why)
        assert "Not taken" in page.inner_text("body")
        assert row in page.inner_text("body")  # the delta-v readout is unchanged
        assert session.state.explorer.poi[0] == poi[0]
        # the field shows the value in force again
        assert wait_until(lambda: box.input_value() == shown), box.input_value()
    for bad, why in (("", "empty: type a number"), ("nan", "'nan' is not a number")):
        type_number(page, "POI x [m]", bad)
        wait_text(page, why)
        assert wait_until(lambda: box.input_value() == shown)
        assert session.state.explorer.poi[0] == poi[0]
    x = 1.23456
    type_number(page, "POI x [m]", x)
    wait_text(page, expected_delta_v_row((x, poi[1]), case))
    assert session.state.explorer.poi[0] == x  # exactly what was typed, not 1.23 or 1.2346
    assert box.input_value() == "1.23456"
    assert wait_until(lambda: "Not taken" not in page.inner_text("body"))


def test_the_page_shows_the_case_title_speeds_and_masses(tab):
    page, _ = tab()
    case = load_case(default_case_path())
    wait_text(page, case.title)
    for v, st in zip(case.vehicles, case.collision.vehicles, strict=True):
        wait_text(page, f"{v.mass:.0f} kg")
        wait_text(page, f"{round(float(ms_to_kmh(math.hypot(*st.velocity))), 1):.1f} km/h")
    # in the default layout the title is on screen, not folded away
    assert page.get_by_text(case.title, exact=False).first.is_visible()


def test_a_broken_case_keeps_the_open_one_and_shows_the_error_once(tab, tmp_path):
    page, session = tab()
    case = load_case(default_case_path())
    bad = tmp_path / "broken_teacher.toml"
    bad.write_text(default_case_path().read_text().replace("mass = ", "mass = -", 1))
    box = page.locator(
        "xpath=//label[text()='Case file']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
        "//input"
    )
    box.fill(str(bad))
    box.press("Tab")
    assert wait_until(lambda: session.case_path_text.value == str(bad))
    page.get_by_role("button", name="Open case file").click()
    wait_text(page, "Case error")
    body = page.inner_text("body")
    assert len(re.findall(re.escape("broken_teacher.toml:"), body)) == 1, body
    assert f"The case shown is still {case.id}" in body
    # the old case stays loaded and drawn, dropdown and fields on it
    assert session.state.loaded and session.explorer is not None
    assert session.state.scenario.case_id == case.id
    wait_text(page, case.title)
    # back on the case in force, shown relative to the working folder (no machine path)
    assert wait_until(lambda: Path(box.input_value()).resolve() == default_case_path().resolve()), (
        box.input_value(),
        str(default_case_path()),
    )
    assert not Path(box.input_value()).is_absolute()
    assert "Delta-v" in page.inner_text("body")
