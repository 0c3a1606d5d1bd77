"""The reconstruction in the real app, in headless Chromium: type a speed and see the core model's
delta-v; open a case with recorded rest poses and see the rest error; fit; save the edited case
and have ``crashviz validate`` accept it; a screenshot for docs/app.md.

Expected numbers come from the core modules called in this process, not from the page.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from crashviz.analysis import reconstruct
from crashviz.case.schema import default_case_path
from crashviz.case.tools import impact_states, load_case, resolve_contact
from crashviz.core.units import kmh_to_ms, ms_to_kmh
from crashviz.model.impact import VehicleState
from tests.browser.conftest import expected_delta_v_row, field_input, type_number, wait_text
from tests.helpers import write_rest_case

pytestmark = pytest.mark.browser


def set_number(page, label: str, value: float) -> None:
    type_number(page, label, value)


def fill_text(page, label: str, text: str) -> None:
    """Type into a viser text field (its label does not point at its input: find it by row)."""
    box = field_input(page, label)
    box.fill(text)
    box.press("Tab")
    page.wait_for_timeout(500)  # let the typed text reach the server before a click


def open_case_file(page, path) -> None:
    fill_text(page, "Case file", str(path))
    page.get_by_role("button", name="Open case file").click()


def delta_v_row_at_speed(speed_kmh: float) -> str:
    """The delta-v row for the default case with vehicle 1 at ``speed_kmh`` (direction kept)."""
    case = load_case(default_case_path())
    poi, _ = resolve_contact(case)
    s1, s2 = impact_states(case)
    vx, vy = s1.velocity
    f = kmh_to_ms(speed_kmh) / math.hypot(vx, vy)
    s1 = VehicleState(
        s1.mass, s1.yaw_inertia, s1.position, s1.heading, (f * vx, f * vy), s1.yaw_rate
    )
    return expected_delta_v_row(poi, case, states=(s1, s2))


def test_typing_a_speed_changes_the_delta_v_readout_to_the_models_value(open_tab, delta_v_row):
    page = open_tab()
    poi = resolve_contact(load_case(default_case_path()))[0]
    wait_text(page, delta_v_row(poi))
    latency_ms = []
    for speed in (61.5, 44.0, 57.5):  # the first edit also warms the page up
        expected = delta_v_row_at_speed(speed)
        assert expected not in page.inner_text("body")
        t0 = time.perf_counter()
        set_number(page, "Speed 1 [km/h]", speed)
        wait_text(page, expected)
        latency_ms.append(1000.0 * (time.perf_counter() - t0))
        assert f"{speed:.1f} km/h" in page.inner_text("body")  # the facts show the speed in force
    print(f"typed speed -> delta-v readout: {', '.join(f'{t:.0f}' for t in latency_ms)} ms")


def test_recorded_rest_error_fit_and_save_as_a_valid_case(open_tab, tmp_path, img_dir, dismiss):
    path = write_rest_case(tmp_path)
    case = load_case(path)
    recorded = reconstruct.recorded_rest(case)
    dist, dh = reconstruct.rest_error(
        reconstruct.post_crash(reconstruct.from_case(case)).rest, recorded
    )
    page = open_tab()
    open_case_file(page, path)
    wait_text(page, "Rest error")
    body = page.inner_text("body")
    for i in range(2):
        assert f"{dist[i]:.2f} m, {dh[i]:.1f} deg" in body

    # the screenshot for docs/app.md: paths to rest, simulated and recorded rest outlines
    page.get_by_text("Rest error", exact=True).scroll_into_view_if_needed()
    page.wait_for_timeout(2500)  # let the scene settle
    dismiss(page)
    page.wait_for_timeout(800)  # the notice can come back once, after the case change
    dismiss(page)
    page.wait_for_timeout(500)
    page.screenshot(path=str(img_dir / "reconstruction.png"))

    fit = reconstruct.fit(reconstruct.from_case(case), recorded)
    page.get_by_role("button", name="Fit to rest positions").click()
    wait_text(page, f"Fitted speed 1 = {ms_to_kmh(fit.fitted['speed1']):.1f} km/h", 60_000)
    wait_text(page, f"speed 2 = {ms_to_kmh(fit.fitted['speed2']):.1f} km/h")

    target = tmp_path / "saved_from_browser.toml"
    fill_text(page, "Save to", str(target))
    page.get_by_role("button", name="Save as case").click()
    wait_text(page, f"Saved {target}")
    done = subprocess.run(
        [sys.executable, "-m", "crashviz", "validate", str(target)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    # the saved case carries the fitted speeds (the fit run here gives the same)
    saved = load_case(target)
    for i in range(2):
        speed = math.hypot(*saved.collision.vehicles[i].velocity)
        assert speed == pytest.approx(fit.fitted[f"speed{i + 1}"], rel=1e-6)
