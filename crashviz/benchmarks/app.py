"""App latency: server-side recompute + redraw of one explorer change, and of the POI map.

A :class:`crashviz.app.gui.Session` is bound to a real viser server's broadcast GUI and scene
(no browser: what is timed is the server's work, which is what has to keep up with viser's
~20 gizmo updates per second). Each repeat moves the POI to a new place, so nothing is cached.

- ``explorer_update_ms``: state action (impact model and the post-crash phase to rest with its
  secondary impacts, :func:`crashviz.analysis.reconstruct.post_crash`) + every field, readout, explain
  text, arrow, contact plane, gizmo, path, rest outline and impact marker update; target
  <= 30 ms.
- ``explorer_speed_edit_ms``: the same for a *Speed 1 [km/h]* change (a new configuration).
- ``sensitivity_map_ms``: the 100 x 100 POI grid through ``impact_batch``, colouring, PNG encoding
  and the image update; target < 100 ms.
- ``sensitivity_batch_ms``: the model part of that alone.
- ``replay_frame_ms``: one replay frame with the whole panel (cars, ghost, rays, readouts, plot):
  a time-slider move.
- ``drag_update_ms``: one POI gizmo update as a drag delivers it (``Session._on_gizmo``) with the
  sensitivity map on: impact model, run-out, readouts and fields; the scene at most once a second
  and the map once the drag has settled (:mod:`crashviz.app.settle`), so this is what the server
  spends per update while the gizmo moves. The browser's side (readouts per second, the replay's
  frames per second in headless Chromium with software WebGL) needs a browser:
  ``tests/browser/test_plan_view_browser.py`` measures and reports those.
- ``drag_settle_ms``: the refresh that follows when the drag settles (scene, map recomputed and
  redrawn).
- ``replay_tick_ms``: the mean server cost of one playback tick over 3 s of playing at
  :data:`crashviz.app.replay.FRAME_INTERVAL` (cars, rays, labels and camera every tick, the panel
  every :data:`crashviz.app.replay.PANEL_INTERVAL`).
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from types import SimpleNamespace

from crashviz.app.gui import AppConfig, Session
from crashviz.app.replay import FRAME_INTERVAL, PANEL_INTERVAL
from crashviz.app.scene import yaw_wxyz
from crashviz.app.viserhost import stop_server, viser_server
from crashviz.benchmarks import BenchError, median_time


def run(quick: bool = False) -> dict[str, float]:
    repeats = 5 if quick else 21
    server = viser_server()
    try:
        session = Session(server.gui, server.scene, AppConfig())
        state = session.state
        ex, ed = state.explorer, state.editor
        if ex is None or ed is None:
            raise BenchError(f"app: the default case did not load: {state.case_error}")
        x0, y0 = ex.poi
        offsets = itertools.cycle([(dx * 0.05, dy * 0.05) for dx in range(-5, 6) for dy in (-1, 1)])

        def explorer_update() -> None:
            # One "POI x" change as the GUI handles it, with the map switched off so the figure
            # is the explorer's own work (the map is timed separately below).
            dx, dy = next(offsets)
            with session.lock:
                state.set_poi(x0 + dx, y0 + dy)
                session.refresh(with_map=False)

        speeds = itertools.cycle([45.0 + 0.5 * k for k in range(21)])

        def speed_edit() -> None:
            with session.lock:
                state.set_speed_kmh(0, next(speeds))
                session.refresh(with_map=False)

        # The map stays centred where it was drawn while the POI moves (and is cached on its
        # inputs), so a POI move alone would time a cache hit: each repeat turns the contact
        # plane by a new small angle, which the map's cache key holds, so it is recomputed.
        plane0 = ex.contact_plane_angle
        turns = itertools.cycle([1e-4 * k for k in range(1, 22)])

        def map_update() -> None:
            dx, dy = next(offsets)
            ex.poi = (x0 + dx, y0 + dy)
            ex.contact_plane_angle = plane0 + next(turns)
            session.refresh_map()

        def timed_map() -> float:
            with session.lock:
                session.map_show.value = True  # off by default; a user ticking *Show map*
            try:
                return 1000.0 * median_time(map_update, repeats=repeats)
            finally:
                with session.lock:
                    session.map_show.value = False

        def batch_only() -> None:
            ex.contact_plane_angle = plane0 + next(turns)
            state.sensitivity_map()

        if ed.post is None:
            raise BenchError(f"app: no post-crash phase on the default case: {state.message}")
        out = {
            "explorer_update_ms": 1000.0 * median_time(explorer_update, repeats=repeats),
            "explorer_speed_edit_ms": 1000.0 * median_time(speed_edit, repeats=repeats),
            "sensitivity_map_ms": timed_map(),
            "sensitivity_batch_ms": 1000.0 * median_time(batch_only, repeats=repeats),
        }
        ex.contact_plane_angle = plane0
        out.update(_drag(session, repeats))
        session.set_mode("Replay")
        if not state.replay.runs:
            raise BenchError("app: the replay has no simulated runs to play")
        times = itertools.cycle(list(state.replay.runs[state.replay.system].trajectory.t[::10]))

        def replay_frame() -> None:
            with session.lock:
                state.set_time(float(next(times)))
                session.refresh()

        out["replay_frame_ms"] = 1000.0 * median_time(replay_frame, repeats=repeats)
        out["replay_tick_ms"] = _replay_ticks(session)
        session.close()
        return out
    finally:
        stop_server(server)


def _drag(session: Session, repeats: int) -> dict[str, float]:
    """``drag_update_ms`` and ``drag_settle_ms``: a drag of the POI gizmo along the contact
    plane's normal with the sensitivity map on, one update per call as viser delivers them."""
    ex = session.state.explorer
    with session.lock:
        session.map_show.value = True  # a user ticking *Show map* (the callback redraws)
    if ex is None or session.explorer is None or session.explorer.map_image is None:
        raise BenchError("app: the sensitivity map did not draw")
    x0, y0 = ex.poi
    angle = ex.contact_plane_angle
    steps = itertools.cycle(
        [0.02 * k for k in range(-10, 11)] + [0.02 * k for k in range(9, -10, -1)]
    )
    nx, ny = -math.sin(angle), math.cos(angle)

    def drag_update() -> None:
        s = next(steps)
        handle = SimpleNamespace(position=(x0 + s * nx, y0 + s * ny, 0.0), wxyz=yaw_wxyz(angle))
        session._on_gizmo(handle)

    def settle() -> None:
        drag_update()
        session._run(lambda: None)  # what the settle refresh runs

    out = {
        "drag_update_ms": 1000.0 * median_time(drag_update, repeats=max(repeats, 41)),
        "drag_settle_ms": 1000.0 * median_time(settle, repeats=repeats),
    }
    session.map_settle.close()
    with session.lock:
        session.map_show.value = False
    return out


def _replay_ticks(session: Session, seconds: float = 3.0) -> float:
    """Mean server cost [ms] of a playback tick (``ReplayPanel._frame``) over ``seconds`` of
    replay time from the replay's start, the panel every PANEL_INTERVAL as while playing."""
    panel = session.replay
    state = session.state
    state.set_time(state.replay.start())
    state.replay.playing = True
    every = max(1, round(PANEL_INTERVAL / FRAME_INTERVAL))
    times = []
    for k in range(int(seconds / FRAME_INTERVAL)):
        t0 = time.perf_counter()
        go_on = panel._frame(FRAME_INTERVAL, k % every == 0)
        times.append(time.perf_counter() - t0)
        if not go_on:
            break
    state.replay.playing = False
    return 1000.0 * statistics.fmean(times)
