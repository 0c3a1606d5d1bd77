"""Drag the POI gizmo with real mouse moves in headless Chromium and check the page follows.

The app runs in this process (``crashviz.app.server.serve``) so the test can reach the tab's
camera through viser's client handle: it puts the camera in a known, nearly top-down pose, reads
back the pose the browser reports, and projects the gizmo's translation handle to the screen with
that pose (OpenCV pinhole convention, which is viser's). The expected readout comes from the core
model, not from the page.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.browser.conftest import field_input, quat_matrix, wait_until

pytestmark = pytest.mark.browser

GIZMO_SCALE = 2.5
"""The explorer's gizmo scale [m] (``ExplorerScene.build``): its arrows are this long."""

GRAB = 0.44
"""Where the normal-axis arrow is grabbed, as a fraction of its length: past the plane slider
(a square around 0.24 of the scale) and inside the rotation arc (radius 0.65 of the scale)."""

DRAG = 0.8
"""How far [m] the POI is dragged along the contact-plane normal."""


def _wait(cond, timeout: float = 15.0) -> bool:
    """Poll ``cond`` until it holds (True) or ``timeout`` [s] passes (False); an error raises."""
    return wait_until(cond, timeout, retry_errors=False)


def test_dragging_the_gizmo_moves_the_poi_and_the_delta_v(app, browser_context, delta_v_row):
    page = browser_context.new_page()
    try:
        page.goto(app.url)
        page.wait_for_function("() => !document.body.innerText.includes('Connecting...')")
        field_input(page, "POI x [m]").wait_for()
        page.wait_for_function("() => document.body.innerText.includes('Delta-v')")
        assert _wait(lambda: len(app.sessions) == 1), "no session for the tab"
        (session,) = app.sessions.values()
        state = session.state
        poi0 = tuple(state.explorer.poi)
        a = state.explorer.contact_plane_angle
        normal = np.array([-math.sin(a), math.cos(a)])  # the gizmo's local y axis
        start_row = delta_v_row(poi0)
        page.wait_for_function("t => document.body.innerText.includes(t)", arg=start_row)

        # Camera straight above the POI (a hair off vertical so "up" stays defined), close
        # enough that the gizmo spans a few hundred pixels. Position first, then look_at: in
        # the other order the client keeps the orientation aimed from the old position.
        cam = session.client.camera
        stamp = cam.update_timestamp
        top_down = (poi0[0], poi0[1] - 0.01, 7.0)
        cam.position = top_down
        cam.look_at = (poi0[0], poi0[1], 0.0)
        # The browser reports its camera back once it has applied the pose; project with
        # what it reports, not with what was asked for.
        assert _wait(lambda: cam.update_timestamp > stamp + 1e-6), "the browser sent no camera"
        assert _wait(
            lambda: (
                np.allclose(cam.position, top_down, atol=1e-3)
                and quat_matrix(cam.wxyz)[2, 2] < -0.999
            )
        ), f"camera not top-down: position {cam.position}, wxyz {cam.wxyz}"
        page.wait_for_timeout(500)  # a rendered frame with the new pose

        box = page.locator("canvas").first.bounding_box()
        assert box is not None
        rot = quat_matrix(cam.wxyz)
        pos = np.asarray(cam.position, dtype=float)
        focal = 0.5 * box["height"] / math.tan(0.5 * cam.fov)
        gizmo_z = float(session.explorer.gizmo.position[2])  # on the ground in the plan view

        def screen(s: float) -> tuple[float, float]:
            """Page pixel of the point ``s`` metres along the gizmo's normal axis."""
            p = np.array([poi0[0] + s * normal[0], poi0[1] + s * normal[1], gizmo_z])
            c = rot.T @ (p - pos)  # camera frame: x right, y down, z forward
            return (
                box["x"] + 0.5 * box["width"] + focal * c[0] / c[2],
                box["y"] + 0.5 * box["height"] + focal * c[1] / c[2],
            )

        grab = screen(GRAB * GIZMO_SCALE)
        drop = screen(GRAB * GIZMO_SCALE + DRAG)
        # Nothing in the page (labels, notices, panel) may sit over the grab point.
        tag = page.evaluate("([x, y]) => document.elementFromPoint(x, y).tagName", list(grab))
        assert tag == "CANVAS", f"{tag} covers the gizmo handle at {grab}"

        page.mouse.move(*grab)
        page.wait_for_timeout(300)  # hover: the handle highlights before the press
        page.mouse.down()
        page.mouse.move(*drop, steps=6)
        page.wait_for_timeout(300)
        page.mouse.up()

        expected = (float(poi0[0] + DRAG * normal[0]), float(poi0[1] + DRAG * normal[1]))
        assert _wait(lambda: math.dist(state.explorer.poi, expected) < 0.05), (
            f"dragged POI {state.explorer.poi} is not the expected {expected} (start {poi0})"
        )
        # The page shows the dragged POI and the core model's delta-v for it.
        box_x = field_input(page, "POI x [m]")
        assert _wait(lambda: abs(float(box_x.input_value()) - expected[0]) < 0.06), (
            f"POI x field shows {box_x.input_value()}, expected {expected[0]:.2f}"
        )
        assert abs(float(box_x.input_value()) - poi0[0]) > 0.5
        page.wait_for_timeout(500)  # drag throttling: let the final update land
        with session.lock:
            final = tuple(state.explorer.poi)
        row = delta_v_row(final)
        assert row != start_row
        page.wait_for_function("t => document.body.innerText.includes(t)", arg=row)
    finally:
        page.close()
