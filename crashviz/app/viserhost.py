"""A viser server with its console chatter on stderr (used by the app server and the replay
export; below both, so neither imports the other)."""

from __future__ import annotations

import contextlib
import sys


def viser_server(*, host: str = "127.0.0.1", port: int = 0, label: str | None = None):
    """A viser server whose start-up banner goes to stderr.

    viser 1.1.1 prints its banner to stdout even with ``verbose=False``; ``crashviz bench``
    prints JSON on stdout and ``crashviz view`` prints the URL there, so the banner must not.
    """
    import viser

    with contextlib.redirect_stdout(sys.stderr):
        return viser.ViserServer(host=host, port=port, label=label, verbose=False)


def stop_server(server) -> None:
    """Stop a viser server with its goodbye line on stderr (see :func:`viser_server`)."""
    with contextlib.redirect_stdout(sys.stderr):
        server.stop()
