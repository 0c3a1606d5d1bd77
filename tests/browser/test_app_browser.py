"""The real app in headless Chromium: type a POI, see delta-v change; play the replay to the
impact; two tabs at once; a broken case in the GUI; screenshots for the README.

Expected numbers come from the core model called in this process, not from the page.
"""

from __future__ import annotations

import pytest

from crashviz.case.schema import default_case_path
from crashviz.case.tools import load_case, resolve_contact
from tests.browser.conftest import field_input, type_number, wait_text

pytestmark = pytest.mark.browser


def open_case_file(page, path) -> None:
    """Type ``path`` into *Case file* and press *Open case file*, as a user does."""
    box = field_input(page, "Case file")
    box.fill(str(path))
    box.press("Tab")
    page.wait_for_timeout(500)  # let the typed path reach the server before the click
    page.get_by_role("button", name="Open case file").click()


def set_number(page, label: str, value: float) -> None:
    type_number(page, label, value)


def reconstruction_poi():
    return resolve_contact(load_case(default_case_path()))[0]


def test_typing_poi_x_changes_the_delta_v_readout(open_tab, img_dir, dismiss, delta_v_row):
    page = open_tab()
    poi = reconstruction_poi()
    wait_text(page, delta_v_row(poi))
    new_x = round(poi[0] + 0.8, 2)
    assert delta_v_row((new_x, poi[1])) != delta_v_row(poi)
    set_number(page, "POI x [m]", new_x)
    wait_text(page, delta_v_row((new_x, poi[1])))
    # docs/img/explorer.png is taken by test_teacher_view_browser.py (top-down, 1920 x 1080)


def test_replay_plays_to_the_impact(open_tab, img_dir, dismiss):
    page = open_tab()
    page.get_by_role("button", name="Replay", exact=True).click()
    page.get_by_label("System", exact=True).wait_for()
    wait_text(page, "Impact ahead")
    boxes = page.locator("input.mantine-NumberInput-input")  # the Time [s] and Speed slider boxes
    boxes.nth(1).fill("3")
    boxes.nth(1).press("Enter")
    page.get_by_role("button", name="Play", exact=True).click()
    case = load_case(default_case_path())
    # The baseline reproduces the case: the impact readout appears at the case's collision time.
    wait_text(page, "Impact at", timeout=30_000)
    body = page.inner_text("body")
    assert "Collision avoided" not in body
    assert f"Impact at {case.collision.time:.2f} s" in body

    # CMS in vehicle 1 with the baseline as a ghost, shortly after the CMS triggered.
    page.get_by_label("System", exact=True).click()
    page.get_by_role("option", name="CMS in vehicle 1").click()
    page.get_by_label("Ghost", exact=True).click()
    page.get_by_role("option", name="Baseline").click()
    # two replays with the sensor scan: as long as the first one may take on a cold machine
    wait_text(page, "ghost: Baseline", timeout=30_000)
    from crashviz.sim.simulate import simulate

    run = simulate(case, "cms-1")
    assert run.trigger_time is not None
    t_show = round(run.trigger_time + 0.3, 2)
    boxes.nth(0).fill(f"{t_show:.2f}")
    boxes.nth(0).press("Enter")
    wait_text(page, f"t = {t_show:.2f} s")
    wait_text(page, "braking")
    page.wait_for_timeout(1500)
    dismiss(page)
    page.screenshot(path=str(img_dir / "replay.png"))


def test_two_tabs_work_independently_and_a_broken_case_is_shown(open_tab, tmp_path, delta_v_row):
    a, b = open_tab(), open_tab()
    poi = reconstruction_poi()
    y = round(poi[1] - 0.7, 2)
    set_number(a, "POI y [m]", y)
    wait_text(a, delta_v_row((poi[0], y)))
    # Tab b has its own state: still at the reconstruction.
    assert delta_v_row(poi) in b.inner_text("body")
    # A broken case file opened in tab b shows its validation error; the server keeps serving a.
    bad = tmp_path / "broken_case.toml"
    bad.write_text(default_case_path().read_text().replace("mass = ", "mass = -", 1))
    open_case_file(b, bad)
    wait_text(b, "Case error")
    assert "broken_case.toml" in b.inner_text("body") and "mass" in b.inner_text("body")
    x = round(poi[0] + 0.3, 2)
    set_number(a, "POI x [m]", x)
    wait_text(a, delta_v_row((x, y)))


def test_the_page_title_names_crashviz_and_follows_the_open_case(open_tab):
    page = open_tab()
    default_id = load_case(default_case_path()).id
    page.wait_for_function("id => document.title.includes(id)", arg=default_id)
    assert "crashviz" in page.title() and default_id in page.title()
    # opening another library case retitles the tab
    other = sorted(
        p for p in default_case_path().parent.glob("*.toml") if p != default_case_path()
    )[0]
    other_id = load_case(other).id
    open_case_file(page, other)
    page.wait_for_function("id => document.title.includes(id)", arg=other_id)
    assert "crashviz" in page.title() and default_id not in page.title()


def test_the_url_line_says_how_to_stop_the_server(view_server):
    assert "Ctrl+C" in view_server.url_line and "stop" in view_server.url_line
