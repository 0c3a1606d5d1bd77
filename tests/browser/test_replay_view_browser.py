"""The replay defects of issue 13, in the real app in headless Chromium: both vehicles and the
occluder in view 2 s before the impact (read from the browser's own camera), the TTC labelled as
ground truth before detection, detected / lost events, the brake at the CMS-2 impact frame, the
delta-v explanation; and the replay screenshot for the README (top-down).

Expected numbers come from the simulation and the impact model called in this process.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from crashviz.case.schema import default_case_path
from crashviz.case.tools import impact_states, load_case, resolve_contact
from crashviz.core.units import ms_to_kmh
from crashviz.model.impact import impact
from crashviz.sim.simulate import simulate
from tests.browser.conftest import wait_text

pytestmark = pytest.mark.browser

CAMERA_JS = """() => {
  const m = window.__viserMutable;
  const cam = m.camera;
  cam.updateMatrixWorld();
  const get = (n) => {
    const o = m.nodeRefFromName[n];
    if (!o) return null;
    o.updateMatrixWorld(true);
    return Array.from(o.matrixWorld.elements);
  };
  const c = m.canvas.getBoundingClientRect();
  return {view: Array.from(cam.matrixWorldInverse.elements),
          proj: Array.from(cam.projectionMatrix.elements),
          car1: get('/replay/car1'), car2: get('/replay/car2'),
          canvas: [c.left, c.top, c.width, c.height]};
}"""


def kmh(v: float) -> str:
    return f"{round(float(ms_to_kmh(v)), 1) + 0.0:.1f} km/h"


@pytest.fixture(scope="module")
def case():
    return load_case(default_case_path())


@pytest.fixture(scope="module")
def runs(case):
    return {s: simulate(case, s) for s in ("baseline", "cms-1", "cms-2")}


def open_replay(open_tab, dismiss):
    page = open_tab()
    dismiss(page)  # a notice over the panel would swallow the click
    page.get_by_role("button", name="Replay", exact=True).click(timeout=60_000)
    page.get_by_label("System", exact=True).wait_for()
    wait_text(page, "Impact ahead", timeout=60_000)
    return page


def choose(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def set_time(page, t: float) -> None:
    box = page.locator("input.mantine-NumberInput-input").nth(0)  # the Time [s] slider box
    box.fill(f"{t:.2f}")
    box.press("Enter")
    wait_text(page, f"t = {t:.2f} s")


def _mat(elements) -> np.ndarray:
    return np.asarray(elements, dtype=float).reshape(4, 4).T  # three.js is column-major


def _yaw(x: float, y: float, h: float) -> np.ndarray:
    c, s = np.cos(h), np.sin(h)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _pixels(cam, m_three, local: np.ndarray) -> np.ndarray:
    """Page pixels (n, 2) of points given in a node's frame, through the browser's camera."""
    p = np.c_[local, np.ones(len(local))] @ (_mat(cam["proj"]) @ _mat(cam["view"]) @ m_three).T
    assert np.all(p[:, 3] > 0)
    ndc = p[:, :2] / p[:, 3:4]
    left, top, w, h = cam["canvas"]
    return np.c_[left + 0.5 * (ndc[:, 0] + 1) * w, top + 0.5 * (1 - ndc[:, 1]) * h]


@pytest.mark.parametrize("system", ["Baseline", "CMS in vehicle 1", "CMS in vehicle 2"])
def test_both_vehicles_and_the_occluder_are_in_view_two_seconds_before_impact(
    open_tab, dismiss, case, runs, system
):
    page = open_replay(open_tab, dismiss)
    name = {"Baseline": "baseline", "CMS in vehicle 1": "cms-1", "CMS in vehicle 2": "cms-2"}
    run = runs[name[system]]
    if system != "Baseline":
        choose(page, "System", system)
        wait_text(page, system)
    t_ref = run.time if run.time is not None else run.trigger_time + 1.0
    t_show = round(t_ref - 2.0, 2)
    set_time(page, t_show)
    page.wait_for_timeout(2500)  # the camera message and the render
    cam = page.evaluate(CAMERA_JS)
    assert cam["car1"] is not None and cam["car2"] is not None
    panel_left = page.get_by_label("System", exact=True).bounding_box()["x"]
    left, top, w, h = cam["canvas"]
    tr = run.trajectory
    k = int(np.searchsorted(tr.t, t_show + 1e-9, side="right")) - 1
    for i, v in enumerate(case.vehicles):
        front, rear = v.cog_to_front, v.cog_to_front - v.length
        box = np.array(
            [
                [x, y, z]
                for x in (front, rear)
                for y in (-v.width / 2, v.width / 2)
                for z in (0, 1.5)
            ]
        )
        px = _pixels(cam, _mat(cam[f"car{i + 1}"]), box)
        assert np.all(px[:, 0] >= left) and np.all(px[:, 0] <= panel_left), (i, px)
        assert np.all(px[:, 1] >= top) and np.all(px[:, 1] <= top + h), (i, px)
    # the browser's world transform, from car 1's node and its pose in the simulation
    t_w = _mat(cam["car1"]) @ np.linalg.inv(_yaw(*tr.pose[k, 0]))
    c1, c2 = tr.pose[k, 0, :2], tr.pose[k, 1, :2]
    sight = shapely.LineString([c1, c2])
    blocking = [o for o in case.occluders if shapely.Polygon(o.polygon).intersects(sight)]
    assert blocking, "vehicle 2 is hidden behind the occluder 2 s before the impact"
    for occ in blocking:
        part = shapely.Polygon(occ.polygon).intersection(sight.buffer(1.0))
        ring = np.asarray(part.exterior.coords)
        px = _pixels(cam, t_w, np.c_[ring, np.zeros(len(ring))])
        assert np.all(px[:, 0] >= left) and np.all(px[:, 0] <= panel_left)
        assert np.all(px[:, 1] >= top) and np.all(px[:, 1] <= top + h)


def test_replay_readouts_ttc_events_brake_and_delta_v_note(open_tab, img_dir, dismiss, case, runs):
    page = open_replay(open_tab, dismiss)
    # baseline at the impact: the simulation's delta-v with the explorer's, and where it comes
    # from (its collision poses are the case's configuration: the case's recorded POI/plane)
    base = runs["baseline"]
    page.get_by_role("button", name="Jump to impact").click()
    wait_text(page, "Explorer (case configuration")
    poi, cpa = resolve_contact(case)
    c = case.collision
    exp = impact(*impact_states(case), poi=poi, contact_plane_angle=cpa,
                 restitution=c.restitution, friction=c.friction)  # fmt: skip
    body = page.inner_text("body")
    note = body[body.index("Delta-v of the simulation") :]
    note = note[: note.index("Events:")]
    sim_part, exp_part = note.split("Explorer (case configuration")
    for i, v in enumerate(case.vehicles):
        assert f"{v.name} {kmh(base.impact.delta_v_abs[i])}" in sim_part
        assert f"{v.name} {kmh(exp.delta_v_abs[i])}" in exp_part
    assert "recorded POI and plane" in sim_part
    for i, v in enumerate(case.vehicles):
        assert f"{v.name} {kmh(exp.delta_v_abs[i])}" in sim_part
    # the table of the three systems
    assert "Baseline vs system" in body and "avoided" in body

    # CMS in vehicle 2, 2 s before its impact: not detected, so no TTC of the system
    cms2 = runs["cms-2"]
    choose(page, "System", "CMS in vehicle 2")
    wait_text(page, "CMS in vehicle 2")
    set_time(page, round(cms2.time - 2.0, 2))
    wait_text(page, "detected no: the system sees no TTC (ground-truth TTC")
    body = page.inner_text("body")
    assert "TTC 1." not in body.replace("ground-truth TTC 1.", "")
    lost = next(e for e in cms2.events if e.kind == "lost")
    assert f"detected 2 0.00 s, lost 2 {lost.t:.2f} s" in body

    # the impact frame says what the simulation did: braking at the full deceleration
    page.get_by_role("button", name="Jump to impact").click()
    tr = cms2.trajectory
    b = float(tr.brake[np.flatnonzero(tr.phase == 0)[-1]])
    assert b > 0.0
    wait_text(page, f"braking {b:.1f} m/s^2 at the impact")
    assert "not braking" not in page.inner_text("body")

    # the README picture: the baseline 2 s before the impact, top-down, occluder in view
    choose(page, "System", "Baseline")
    wait_text(page, "Impact at")
    set_time(page, round(base.time - 2.0, 2))
    page.wait_for_timeout(2500)
    dismiss(page)
    page.screenshot(path=str(img_dir / "replay.png"))
