"""The panel for a room (issue 26), in headless Chromium against the real app: type size,
the key readouts in view at 150 % zoom, slider boxes that refuse, the unit switch over the whole
page, notes that go with their cause, *Open* that keeps edits, recorded rest poses typed in, and
no machine path in *Case file*.

The app runs in this process (``crashviz.app.server.serve``) so a test can read the session it
drives; the *Case file* test uses the real ``crashviz view`` in a folder of its own. Expected
numbers come from the core model.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from crashviz.analysis import reconstruct
from crashviz.app.gui import PANEL_FONT_PX
from crashviz.app.state import reconstruction
from crashviz.case.schema import default_case_path
from crashviz.case.tools import load_case, resolve_contact
from tests.browser.conftest import (
    expected_delta_v_row,
    field_input,
    label_locator,
    open_session,
    type_number,
    wait_gone,
    wait_text,
    wait_until,
)

pytestmark = pytest.mark.browser

PANEL_JS = """() => {
  const label = [...document.querySelectorAll('label')]
    .find((l) => l.textContent.trim() === 'Case file');
  return label.closest("[data-testid='floating-panel']") || label.closest('.mantine-Paper-root');
}"""

FONT_SIZES_JS = """(panel) => {
  const out = [];
  const seen = (el) => {
    const r = el.getBoundingClientRect();
    return r.width > 0 && r.height > 0 && getComputedStyle(el).visibility !== 'hidden';
  };
  const walker = document.createTreeWalker(panel, NodeFilter.SHOW_TEXT);
  let n;
  while ((n = walker.nextNode())) {
    const text = n.textContent.trim();
    if (!text || !seen(n.parentElement)) continue;
    out.push([parseFloat(getComputedStyle(n.parentElement).fontSize), text.slice(0, 40)]);
  }
  for (const el of panel.querySelectorAll('input')) {
    if (el.type !== 'hidden' && seen(el)) {
      out.push([parseFloat(getComputedStyle(el).fontSize), 'input ' + el.value.slice(0, 30)]);
    }
  }
  return out;
}"""


@pytest.fixture
def tab(app, browser):
    """``tab(width, height, scale) -> (page, session)``: a tab on the app in a fresh browser
    context of that viewport [CSS px] and device scale factor (1.5 at 1280 x 720 is a
    1920 x 1080 screen at 150 % browser zoom)."""
    contexts = []

    def factory(width: int = 1920, height: int = 1080, scale: float = 1.0):
        ctx = browser.new_context(
            viewport={"width": width, "height": height}, device_scale_factor=scale
        )
        ctx.set_default_timeout(30_000)
        contexts.append(ctx)
        page = ctx.new_page()
        return page, open_session(app, page)

    yield factory
    for ctx in contexts:
        ctx.close()


def slider_box(page, label: str):
    """The number box of the slider labelled ``label``."""
    return (
        label_locator(page, label)
        .locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
        .locator("input.mantine-NumberInput-input")
    )


def reconstruction_row(unit: str = "km/h") -> str:
    case = load_case(default_case_path())
    return expected_delta_v_row(resolve_contact(case)[0], case, unit)


# ------------------------------------------------------------------------------ type size
def test_panel_text_readouts_and_fields_are_16_px_at_1920x1080(tab):
    page, _ = tab(1920, 1080)
    panel = page.evaluate_handle(PANEL_JS)
    sizes = page.evaluate(FONT_SIZES_JS, panel)
    small = [(fs, t) for fs, t in sizes if fs < PANEL_FONT_PX - 0.01]
    if small:
        # once in a CI run (not reproduced since) four 8.3 px "local" texts were there for a
        # moment: say what they were, and measure again once the page has settled; what is
        # still small then fails
        print(f"small text while the page settles: {small[:10]}")
        page.wait_for_timeout(3000)
        sizes = page.evaluate(FONT_SIZES_JS, panel)
        small = [(fs, t) for fs, t in sizes if fs < PANEL_FONT_PX - 0.01]
    hist: dict[float, int] = {}
    for fs, _ in sizes:
        hist[round(fs, 2)] = hist.get(round(fs, 2), 0) + 1
    print(f"panel font sizes [px: count] at 1920 x 1080: {dict(sorted(hist.items()))}")
    assert len(sizes) > 100  # the whole panel was measured, not an empty box
    assert not small, small[:10]
    # the readouts themselves, by name
    for text in ("Delta-v", "Post-crash", "POI x [m]", "Friction"):
        fs = page.evaluate(
            """t => { const el = [...document.querySelectorAll('td, label')]
                  .find((e) => e.textContent.trim() === t);
                  return parseFloat(getComputedStyle(el).fontSize); }""",
            text,
        )
        assert fs >= PANEL_FONT_PX, (text, fs)


def test_key_readouts_are_in_view_without_scrolling_at_150_percent_zoom(tab):
    page, _ = tab(1280, 720, 1.5)  # 1920 x 1080 at 150 %
    wait_text(page, reconstruction_row())
    height = page.evaluate("() => window.innerHeight")
    assert height == 720
    for row in ("Delta-v", "Post-crash"):
        box = page.locator(f"xpath=//tr[td[normalize-space(.)='{row}']]").bounding_box()
        assert box is not None
        print(f"{row} row at 150 %: top {box['y']:.0f} px, bottom {box['y'] + box['height']:.0f}"
              f" px of {height} px")  # fmt: skip
        assert 0 <= box["y"] and box["y"] + box["height"] <= height, (row, box)
    # the panel was not scrolled to get there
    assert page.evaluate(
        """(panel) => [...panel.querySelectorAll('.mantine-ScrollArea-viewport')]
              .every((v) => v.scrollTop === 0)""",
        page.evaluate_handle(PANEL_JS),
    )


# ------------------------------------------------------------------------------ inputs
def test_the_friction_box_refuses_what_the_slider_cannot_take(tab):
    page, session = tab(1400, 900)
    state = session.state
    box = slider_box(page, "Friction")
    box.click()
    box.press("Control+a")
    box.press_sequentially("1e9")  # Mantine drops the "e": the server gets 1, then 19
    box.press("Enter")
    wait_text(page, "Not taken: Friction must be between 0 and 1.5 (got 19)")
    mu = state.explorer.friction
    assert 0.0 <= mu <= 1.5
    # the readouts are the model's at the friction in force, and the box shows it again
    case = load_case(default_case_path())
    poi = resolve_contact(case)[0]
    from crashviz.case.tools import impact_states
    from crashviz.model.impact import impact

    r = impact(*impact_states(case), poi=poi, contact_plane_angle=state.explorer.contact_plane_angle,
               restitution=case.collision.restitution, friction=mu)  # fmt: skip
    assert state.explorer.result.delta_v_abs == pytest.approx(r.delta_v_abs, rel=1e-12)
    assert wait_until(lambda: float(box.input_value()) == pytest.approx(mu, abs=0.005))
    # the note goes with its cause: the next action elsewhere
    page.get_by_role("button", name="Reconstruction").click()
    wait_gone(page, "Not taken")
    assert state.explorer.friction == case.collision.friction


def test_not_taken_notes_clear_after_reconstruction(tab):
    page, session = tab(1400, 900)
    type_number(page, "POI x [m]", "abc")
    wait_text(page, "Not taken: 'abc' is not a number")
    type_number(page, "Mass 1 [kg]", "-5")
    wait_text(page, "Not taken: mass of vehicle 1")
    page.get_by_role("button", name="Reconstruction").click()
    wait_gone(page, "Not taken")
    assert field_input(page, "POI x [m]").input_value() != "abc"


def test_the_unit_switch_covers_every_speed_on_the_page_with_the_map_legend(tab):
    page, _ = tab(1400, 900)
    box = page.get_by_label("Show map")  # off by default: its legend is drawn once it is shown
    box.wait_for(state="attached")
    box.scroll_into_view_if_needed()
    box.check(force=True)
    wait_text(page, "delta-v of")  # the map legend is drawn
    assert "km/h" in page.inner_text("body")
    box = page.get_by_label("Speed unit", exact=True)
    box.click(force=True)
    page.get_by_role("option", name="m/s", exact=True).click()
    wait_text(page, reconstruction_row("m/s"))
    wait_gone(page, "km/h")  # facts, readouts, explain, fields, map legend: every speed
    body = page.inner_text("body")
    assert "m/s), m/s" in body  # the legend's reference delta-v and its scale


def test_open_with_an_empty_case_file_keeps_the_edits(tab):
    page, session = tab(1400, 900)
    type_number(page, "Speed 1 [km/h]", "57")
    wait_text(page, "57.0 km/h")
    box = field_input(page, "Case file")
    box.fill("")
    box.press("Tab")
    assert wait_until(lambda: session.case_path_text.value == "")
    page.get_by_role("button", name="Open case file").click()
    wait_text(page, "Case file is empty")
    assert "speed1" in page.inner_text("body")
    assert reconstruction(session.state).edited == {"speed1"}
    assert "57.0 km/h" in page.inner_text("body")  # the edit is still in force


def test_recorded_rest_poses_typed_in_are_drawn_and_give_the_rest_error(tab):
    page, session = tab(1400, 900)
    state = session.state
    assert state.editor.recorded is None  # the default case records none
    target = (2.5, -9.0, 150.0)
    for label, value in zip(("Rest x 1 [m]", "Rest y 1 [m]", "Rest heading 1 [deg]"), target,
                            strict=True):  # fmt: skip
        type_number(page, label, value)
    wait_text(page, "Recorded rest")
    assert wait_until(
        lambda: state.editor.recorded is not None and state.editor.recorded[0, 2] != 0.0
    )
    assert np.allclose(
        state.editor.recorded[0], (2.5, -9.0, math.radians(150.0)), rtol=0, atol=1e-12
    )
    dist, dh = reconstruct.rest_error(state.editor.post.rest, state.editor.recorded)
    wait_text(page, f"{dist[0]:.2f} m, {dh[0]:.1f} deg")
    assert wait_until(lambda: session.explorer.recorded_outlines[0].visible)
    page.get_by_role("button", name="Clear rest 1").click()
    wait_gone(page, "Recorded rest")
    assert state.editor.recorded is None


def test_case_file_shows_no_machine_path(open_tab):
    page = open_tab()  # the real `crashviz view`, started in a folder of its own
    value = field_input(page, "Case file").input_value()
    # the library is not in the server's working folder: its case shows by its file name
    assert value == default_case_path().name, value
    assert not Path(value).is_absolute() and str(Path.home()) not in value
    page.get_by_role("button", name="Open case file").click()  # opens that case again
    wait_text(page, "again from disk")
    assert field_input(page, "Case file").input_value() == value


# ------------------------------------------------------------------------------ screenshots
@pytest.mark.slow
def test_screenshots_at_1920x1080_of_the_explorer_the_fit_panel_and_the_replay(tab, img_dir):
    """The three pictures of the panel at 1920 x 1080 (docs/img/*-1920.png with
    ``CRASHVIZ_UPDATE_SCREENSHOTS=1``): the explorer as it opens (readouts first), the fit panel
    after *Fit to rest positions* on a library case with recorded rest positions, and the replay
    of the default case."""
    from tests.browser.conftest import dismiss_notices

    page, session = tab(1920, 1080)
    page.wait_for_timeout(2000)  # let the scene settle
    dismiss_notices(page)
    page.wait_for_timeout(300)
    assert page.get_by_text("Delta-v", exact=True).first.is_visible()
    page.screenshot(path=str(img_dir / "explorer-1920.png"))

    rest_case = Path(session.state.case_path).parent / "04_tap_slide_geometric.toml"
    box = field_input(page, "Case file")
    box.fill(str(rest_case))
    box.press("Tab")
    page.get_by_role("button", name="Open case file").click()
    wait_text(page, "Rest error")
    button = page.get_by_role("button", name="Fit to rest positions")
    button.scroll_into_view_if_needed()
    button.click()
    assert wait_until(lambda: session.state.editor.fit_result is not None, timeout=120.0)
    page.get_by_text("Rest error", exact=True).first.scroll_into_view_if_needed()
    page.wait_for_timeout(2000)
    dismiss_notices(page)
    page.wait_for_timeout(300)
    page.screenshot(path=str(img_dir / "fit-1920.png"))

    page, _ = tab(1920, 1080)  # the replay of the default case (its building occludes)
    dismiss_notices(page)
    page.get_by_role("button", name="Replay", exact=True).click(timeout=60_000)
    page.get_by_label("System", exact=True).wait_for()
    wait_text(page, "Impact ahead", timeout=60_000)
    page.wait_for_timeout(2500)
    dismiss_notices(page)
    page.wait_for_timeout(300)
    page.screenshot(path=str(img_dir / "replay-1920.png"))
