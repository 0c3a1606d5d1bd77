"""Start the app: a viser server whose every browser tab gets its own :class:`Session`."""

from __future__ import annotations

import threading
from pathlib import Path

from crashviz.app.gui import AppConfig, Session, library_cases
from crashviz.app.viserhost import stop_server, viser_server

__all__ = ["App", "serve", "stop_server", "viser_server"]


class App:
    """The running app: the viser server and the live sessions keyed by client id."""

    def __init__(self, server, config: AppConfig) -> None:
        self.server = server
        self.config = config
        self.sessions: dict[int, Session] = {}
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.server.get_port()}"

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            s.close()
        stop_server(self.server)


def serve(case: str | Path | None = None, *, host: str = "127.0.0.1", port: int = 8080) -> App:
    """Start the app server (returns at once; the server runs in its own threads).

    ``case`` is a case file to open in every new tab (``None``: the default case). A broken case
    does not stop the server: each tab shows its validation error.
    """
    config = AppConfig(initial_case=None if case is None else Path(case), library=library_cases())
    server = viser_server(host=host, port=port, label="crashviz")
    server.gui.configure_theme(show_share_button=False, control_width="large", show_logo=False)
    app = App(server, config)

    @server.on_client_connect
    def _connect(client) -> None:
        client.scene.set_up_direction("+z")
        session = Session(client.gui, client.scene, config, client=client)
        with app._lock:
            app.sessions[client.client_id] = session

    @server.on_client_disconnect
    def _disconnect(client) -> None:
        with app._lock:
            session = app.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    return app
