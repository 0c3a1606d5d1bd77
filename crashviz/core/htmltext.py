"""The one escape path for HTML that crashviz writes (the study report, the app's HTML panels).

Text from cases (titles, ids, vehicle names), sweep files, paths and error messages is never
trusted as HTML: :func:`esc` escapes it. HTML that crashviz itself writes is wrapped in
:class:`Markup`, which :func:`esc` passes through unchanged, so a builder can call :func:`esc` on
every value it puts into a page without double-escaping its own markup.
"""

from __future__ import annotations

import html
from typing import Any


class Markup(str):
    """HTML written by crashviz itself (trusted): :func:`esc` passes it through unchanged."""


def esc(x: Any) -> Markup:
    """``x`` as HTML: :class:`Markup` unchanged, anything else escaped as text (quotes too, so
    the result is also safe inside an attribute value)."""
    if isinstance(x, Markup):
        return x
    return Markup(html.escape(str(x), quote=True))
