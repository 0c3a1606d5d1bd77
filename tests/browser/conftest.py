"""Real-browser fixtures: the real ``crashviz view`` on a free loopback port, driven by Playwright
with Debian's Chromium (``/usr/bin/chromium``, installed by ``scripts/test``; ``playwright install``
is never used, so the tests run offline against the system browser).

Without Chromium the browser tests skip, except when ``CRASHVIZ_REQUIRE_BROWSER=1`` (CI and
``scripts/test`` set it): then a missing browser is a failure.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("CRASHVIZ_CHROMIUM", "/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[2]
IMG_DIR = REPO / "docs" / "img"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]


def _browser_missing_reason() -> str | None:
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        return f"Chromium not found at {CHROMIUM}"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Python playwright is not installed"
    return None


def pytest_collection_modifyitems(config, items):
    reason = _browser_missing_reason()
    browser_items = [it for it in items if "tests/browser" in str(it.fspath).replace(os.sep, "/")]
    for it in browser_items:
        it.add_marker(pytest.mark.browser)
    if reason is None:
        return
    if os.environ.get("CRASHVIZ_REQUIRE_BROWSER") == "1":
        for it in browser_items:
            it.user_properties.append(("browser_missing", reason))
        return
    for it in browser_items:
        it.add_marker(pytest.mark.skip(reason=f"{reason} (set CRASHVIZ_REQUIRE_BROWSER=1 to fail)"))


def pytest_runtest_setup(item):
    for key, reason in item.user_properties:
        if key == "browser_missing":
            pytest.fail(f"CRASHVIZ_REQUIRE_BROWSER=1 but {reason}", pytrace=False)


class ViewServer:
    """A running ``crashviz view`` subprocess and its URL (``python``: the interpreter to run it
    with, e.g. a fresh virtual environment's; ``env``: its environment, default ours)."""

    def __init__(
        self, args: list[str], *, python: str = sys.executable, env: dict | None = None
    ) -> None:
        self.proc = subprocess.Popen(
            [python, "-m", "crashviz", "view", *args, "--port", "0"],
            cwd=tempfile.mkdtemp(prefix="crashviz-view-"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"},
        )
        self.url = self._read_url()

    def _read_url(self) -> str:
        deadline = time.monotonic() + 60.0
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            m = re.search(r"serving at (http://\S+)", line)
            if m:
                self.url_line = line.strip()
                return m.group(1)
        err = self.proc.stderr.read() if self.proc.poll() is not None else ""
        raise RuntimeError(f"crashviz view printed no URL: {err}")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="session")
def view_server():
    # Compile the kernels here first: on a fresh clone (an empty numba cache) the server and
    # this process would otherwise compile the same kernels at the same time on two cores,
    # next to a software-rendering browser; after this the server loads them from the cache.
    from crashviz.sim.simulate import warm_up

    warm_up()
    server = ViewServer([])
    yield server
    server.stop()
    assert server.proc.returncode is not None


@pytest.fixture(scope="session")
def browser():
    """One headless Chromium for the whole run (starting it is the slow part)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def browser_context(browser):
    """A fresh browser context per test (no cookies, storage or tabs carried over from another
    test), closed afterwards."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.set_default_timeout(30_000)
    yield ctx
    ctx.close()


@pytest.fixture
def open_tab(view_server, browser_context):
    """Factory: a new tab on the app, connected and with the explorer built; closed afterwards."""
    pages = []

    def factory():
        page = _open_app(browser_context, view_server.url)
        pages.append(page)
        return page

    yield factory
    for page in pages:
        page.close()


@pytest.fixture(scope="session")
def img_dir(tmp_path_factory) -> Path:
    """Where the tests save their screenshots: the README's docs/img/ when
    CRASHVIZ_UPDATE_SCREENSHOTS=1, else a temporary folder (so a test run leaves the tree clean)."""
    if os.environ.get("CRASHVIZ_UPDATE_SCREENSHOTS") == "1":
        IMG_DIR.mkdir(parents=True, exist_ok=True)
        return IMG_DIR
    return tmp_path_factory.mktemp("screenshots")


@pytest.fixture
def dismiss():
    return dismiss_notices


def _open_app(context, url: str):
    page = context.new_page()
    page.goto(url)
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')")
    field_input(page, "POI x [m]").wait_for()
    page.wait_for_function("() => document.body.innerText.includes('Delta-v')")
    return page


def field_input(page, label: str):
    """The input of the panel row labelled ``label`` (viser's text fields, which the app's number
    fields are, have a label that does not point at their input: find it by its row)."""
    return (
        label_locator(page, label)
        .locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
        .locator("input")
        .first
    )


def label_locator(page, label: str):
    """The panel label whose text is exactly ``label`` (by XPath: Playwright's CSS
    ``:text-is()`` finds no label with a "/" in it, such as "Speed 1 [m/s]")."""
    assert "'" not in label
    return page.locator(f"xpath=//label[normalize-space(.)='{label}']")


def type_number(page, label: str, text) -> None:
    """Type ``text`` into the field labelled ``label`` and press Enter, as a user does."""
    box = field_input(page, label)
    box.fill(f"{text}")
    box.press("Enter")


@pytest.fixture(scope="module")
def app():
    """The real app served in this process (``crashviz.app.server.serve``) on a free port, one
    per test module, so a test can read the session its tab drives."""
    from crashviz.app.server import serve

    a = serve(port=0)
    yield a
    a.stop()


def open_session(app, page):
    """Load the in-process ``app`` in ``page``, wait until the explorer is built, and return the
    session the tab opened (the one new in ``app.sessions``)."""
    before = set(app.sessions)
    page.goto(app.url)
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')")
    field_input(page, "POI x [m]").wait_for(timeout=60_000)
    wait_text(page, "Delta-v")
    assert wait_until(lambda: set(app.sessions) - before), "no session for the tab"
    (cid,) = set(app.sessions) - before
    return app.sessions[cid]


def wait_text(page, text: str, timeout: float = 30_000) -> None:
    """Wait until the page's text contains ``text`` [timeout in ms]."""
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, timeout=timeout)


def wait_gone(page, text: str, timeout: float = 30_000) -> None:
    """Wait until the page's text no longer contains ``text`` [timeout in ms]."""
    page.wait_for_function("t => !document.body.innerText.includes(t)", arg=text, timeout=timeout)


def wait_until(cond, timeout: float = 30.0, *, retry_errors: bool = True) -> bool:
    """Poll ``cond`` until it holds (True) or ``timeout`` [s] passes (False). An exception of
    ``cond`` is a state in flux, tried again, unless ``retry_errors`` is False (then it raises)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if cond():
                return True
        except Exception:  # noqa: BLE001 - a state in flux; try again
            if not retry_errors:
                raise
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)


def quat_matrix(wxyz) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), as viser reports a camera's
    orientation."""
    w, x, y, z = (float(c) for c in wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def dismiss_notices(page) -> None:
    """Close the headless 'Software WebGL rendering detected' notice before screenshots."""
    for _ in range(3):
        close = page.locator(".mantine-Notification-closeButton")
        if close.count() == 0:
            return
        try:
            close.first.click(timeout=1000)
        except Exception:  # noqa: BLE001 - a notice that vanished on its own is fine
            return


def expected_delta_v_row(poi, case=None, unit: str = "km/h", states=None) -> str:
    """The page's delta-v table row (innerText) for a POI on ``case`` (default: the default
    case) in ``unit`` ("km/h" or "m/s"), computed with the core model directly (so the browser
    tests check the page against the model, not itself). ``states``: the two vehicle states to
    collide instead of the case's own (:func:`crashviz.case.tools.impact_states`)."""
    from crashviz.case.schema import default_case_path
    from crashviz.case.tools import impact_states, load_case, resolve_contact
    from crashviz.core.units import ms_to_kmh
    from crashviz.model.impact import impact

    if case is None:
        case = load_case(default_case_path())
    _, cpa = resolve_contact(case)
    c = case.collision
    r = impact(
        *(impact_states(case) if states is None else states),
        poi=poi,
        contact_plane_angle=cpa,
        restitution=c.restitution,
        friction=c.friction,
    )
    f = ms_to_kmh if unit == "km/h" else (lambda v: v)
    a, b = (round(float(f(v)), 1) + 0.0 for v in r.delta_v_abs)
    return f"Delta-v\t{a:.1f} {unit}\t{b:.1f} {unit}"


@pytest.fixture(scope="session")
def delta_v_row():
    """``delta_v_row(poi) -> str``: the expected delta-v readout row for a POI."""
    return expected_delta_v_row
