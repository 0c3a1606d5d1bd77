"""App latency: server-side recompute + redraw of one explorer change, and of the POI map.

A :class:`crashviz.app.gui.Session` is bound to a real viser server's broadcast GUI and scene
(no browser: what is timed is the server's work, which is what has to keep up with viser's
~20 gizmo updates per second). Each repeat moves the POI to a new place, so nothing is cached.

- ``explorer_update_ms``: state action (impact model and the post-crash phase to rest with its
  secondary impacts, :func:`crashviz.reconstruct.post_crash`) + every field, readout, explain
  text, arrow, contact plane, gizmo, path, rest outline and impact marker update; target
  <= 30 ms.
- ``explorer_speed_edit_ms``: the same for a *Speed 1 [km/h]* change (a new configuration).
- ``sensitivity_map_ms``: the 100 x 100 POI grid through ``impact_batch``, colouring, PNG encoding
  and the image update; target < 100 ms.
- ``sensitivity_batch_ms``: the model part of that alone.
- ``replay_frame_ms``: one replay frame (cars, ghost, rays, readouts) while playing.
"""

from __future__ import annotations

import itertools

from crashviz.app.gui import AppConfig, Session
from crashviz.app.viserhost import stop_server, viser_server
from crashviz.benchmarks import BenchError, median_time


def run(quick: bool = False) -> dict[str, float]:
    repeats = 5 if quick else 21
    server = viser_server()
    try:
        session = Session(server.gui, server.scene, AppConfig())
        state = session.state
        if not state.loaded:
            raise BenchError(f"app: the default case did not load: {state.case_error}")
        x0, y0 = state.poi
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

        def map_update() -> None:
            dx, dy = next(offsets)
            state.poi = (x0 + dx, y0 + dy)
            session.refresh_map()

        def batch_only() -> None:
            state.sensitivity_map()

        if state.post is None:
            raise BenchError(f"app: no post-crash phase on the default case: {state.message}")
        out = {
            "explorer_update_ms": 1000.0 * median_time(explorer_update, repeats=repeats),
            "explorer_speed_edit_ms": 1000.0 * median_time(speed_edit, repeats=repeats),
            "sensitivity_map_ms": 1000.0 * median_time(map_update, repeats=repeats),
            "sensitivity_batch_ms": 1000.0 * median_time(batch_only, repeats=repeats),
        }
        session.set_mode("Replay")
        if not state.replay_runs:
            raise BenchError("app: the replay has no simulated runs to play")
        times = itertools.cycle(
            list(state.replay_runs[state.replay.system].trajectory.t[:: max(1, 10)])
        )

        def replay_frame() -> None:
            with session.lock:
                state.set_time(float(next(times)))
                session.refresh()

        out["replay_frame_ms"] = 1000.0 * median_time(replay_frame, repeats=repeats)
        session.close()
        return out
    finally:
        stop_server(server)
