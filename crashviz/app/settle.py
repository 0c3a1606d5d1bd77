"""Run an action once a burst of events has settled (a drag, a run of keystrokes).

The explorer uses it to keep the sensitivity map's recompute and redraw off the drag path: every
gizmo update pokes it, and the map follows once the gizmo has been still for
:data:`MAP_SETTLE_S`. One waiting thread per instance, started on the first poke; a poke during
the wait moves the deadline (latest wins), so a drag of any length costs one map update.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

MAP_SETTLE_S = 0.3
"""Seconds the POI gizmo must be still before the sensitivity map follows it."""


class Settle:
    """Call ``action`` (in a background thread) ``delay`` seconds after the last :meth:`poke`.

    ``action`` must do its own locking and catch its own errors; an exception it lets through
    is swallowed so the waiting thread survives for the next burst.
    """

    def __init__(self, delay: float, action: Callable[[], object]) -> None:
        self.delay = float(delay)
        self.action = action
        self._due: float | None = None
        self._closed = False
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self.runs = 0
        """How many times ``action`` ran (for tests and benchmarks)."""

    def poke(self) -> None:
        """(Re)start the wait: ``action`` runs ``delay`` seconds from now unless poked again."""
        with self._cv:
            if self._closed:
                return
            self._due = time.monotonic() + self.delay
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._wait, daemon=True, name="crashviz-settle"
                )
                self._thread.start()
            self._cv.notify()

    @property
    def pending(self) -> bool:
        """Whether a poke is waiting to run ``action``."""
        return self._due is not None

    def close(self) -> None:
        """Drop a pending run and stop the thread."""
        with self._cv:
            self._closed = True
            self._due = None
            self._cv.notify()

    def _wait(self) -> None:
        while True:
            with self._cv:
                while not self._closed:
                    now = time.monotonic()
                    if self._due is not None and self._due <= now:
                        break
                    self._cv.wait(None if self._due is None else self._due - now)
                if self._closed:
                    return
                self._due = None
            try:
                self.action()
            except Exception:  # noqa: BLE001 - the action reports its own errors
                pass
            self.runs += 1
