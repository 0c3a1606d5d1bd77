"""The package as a user installs it: build the wheel, install it (with its dependencies) into a
fresh virtual environment outside the repository, and use it from an unrelated folder.

This is the check an editable install cannot make: the case library, the car mesh and
everything else found at run time must come from inside the installed package. The environment
has no access to the source tree (no system site-packages, no PYTHONPATH), so a file that the
wheel forgot cannot be found by accident.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import urllib.request
import venv
from pathlib import Path

import pytest

from tests.browser.conftest import REPO, ViewServer, _open_app

DEFAULT_CASE_ID = "15_scp_farside_obstructed_slide_manual"
OTHER_CASE_ID = "01_tap_slide_geometric"

# One xdist worker runs the whole module (--dist loadgroup), so the wheel and its venv are built
# once; the other worker meanwhile runs the rest of the suite.
pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(900),
    pytest.mark.xdist_group("installed-wheel"),
]


def _clean_env() -> dict[str, str]:
    """Our environment without anything that could point Python at the source tree (scripts/test
    sets NUMBA_CACHE_DIR to the checkout's .numba-cache/: the installed package caches its
    kernels beside itself, as a user's does)."""
    return {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "NUMBA_CACHE_DIR")
    }


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """A fresh venv with the wheel built from this checkout; returns its python and a work dir."""
    root = tmp_path_factory.mktemp("wheel")
    dist = root / "dist"
    env = _clean_env()
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(REPO)],
        check=True,
        env=env,
        cwd=root,
    )
    wheels = sorted(dist.glob("crashviz-*.whl"))
    assert len(wheels) == 1, wheels
    venv.EnvBuilder(with_pip=True, system_site_packages=False).create(root / "venv")
    python = str(root / "venv" / "bin" / "python")
    subprocess.run(
        [python, "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheels[0])],
        check=True,
        env=env,
        cwd=root,
    )
    work = root / "work"
    work.mkdir()
    return {"python": python, "crashviz": str(root / "venv" / "bin" / "crashviz"),
            "work": work, "env": env}  # fmt: skip


def _run(installed: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [installed["crashviz"], *args],
        capture_output=True,
        text=True,
        cwd=installed["work"],
        env=installed["env"],
        timeout=600,
    )


def test_installed_package_is_the_wheel_not_the_checkout(installed):
    out = subprocess.run(
        [installed["python"], "-c",
         "import crashviz, crashviz.core.resources as r; print(crashviz.__file__); print(r.library_dir())"],
        capture_output=True, text=True, cwd=installed["work"], env=installed["env"], check=True,
    ).stdout.split()  # fmt: skip
    venv_dir = str(Path(installed["python"]).parent.parent)
    assert all(p.startswith(venv_dir) for p in out), out
    assert not any(p.startswith(str(REPO)) for p in out), out


def test_installed_cases_lists_the_library(installed):
    r = _run(installed, "cases", "--json")
    assert r.returncode == 0, r.stderr
    ids = [c["id"] for c in json.loads(r.stdout)]
    assert len(ids) == 32 and DEFAULT_CASE_ID in ids


def test_installed_simulate_by_library_id(installed):
    r = _run(installed, "simulate", DEFAULT_CASE_ID, "--system", "cms-1", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["case"] == DEFAULT_CASE_ID and out["system"] == "cms-1"
    assert any(e["kind"] == "triggered" for e in out["events"])


def test_installed_study_on_two_library_cases(installed):
    out_dir = installed["work"] / "study"
    r = _run(installed, "study", OTHER_CASE_ID, DEFAULT_CASE_ID, "--out", str(out_dir),
             "--workers", "1")  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["cases"] == 2 and summary["situations"] == 4
    assert DEFAULT_CASE_ID in (out_dir / "report.html").read_text()


def test_installed_typo_in_case_id_is_one_line_with_a_suggestion(installed):
    r = _run(installed, "simulate", DEFAULT_CASE_ID[:-2], "--system", "cms-1")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert f"did you mean {DEFAULT_CASE_ID}" in r.stderr


def test_installed_view_serves_the_default_case(installed, browser_context):
    server = ViewServer([], python=installed["python"], env=installed["env"])
    try:
        with urllib.request.urlopen(server.url, timeout=30) as resp:
            assert resp.status == 200
        page = _open_app(browser_context, server.url)
        body = page.inner_text("body")
        # _open_app waited for the explorer's delta-v readout: a case is loaded; the title says which
        assert DEFAULT_CASE_ID in page.title() and "Delta-v" in body
        assert "Case error" not in body and "cannot read" not in body
        page.close()
    finally:
        server.stop()
    err = server.proc.stderr.read() if server.proc.stderr else ""
    assert "Traceback" not in err, err


def test_installed_generator_says_it_needs_the_source_tree(installed):
    r = subprocess.run(
        [installed["python"], "-m", "crashviz.case.generate"],
        capture_output=True, text=True, cwd=installed["work"], env=installed["env"], timeout=300,
    )  # fmt: skip
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "needs the crashviz source tree" in r.stderr
