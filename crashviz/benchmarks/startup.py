"""Start-up: what a fresh process costs before its first answer (:mod:`crashviz.analysis.kernels`).

Each figure is one fresh ``python -m crashviz`` process, timed from its start to its answer:

- ``cold_start_s``: ``simulate`` of the default case with ``--json`` on an empty numba cache (a
  new ``NUMBA_CACHE_DIR``), the first command after an install. The kernels run interpreted,
  and a compile starts in the background.
- ``background_compile_s``: how long that background compile took to fill the cache (the
  compiler's own time, written to the cache folder). It is measured only in a full run; a quick
  run stops it.
- ``warm_start_s``: the same command on the filled cache. A quick run uses the package's
  own cache.
- ``view_ready_s``: ``view --port 0`` on an empty cache, until its page answers an HTTP request.
  ``view_ready_warm_s``: the same on a warm cache. Neither counts a browser's own page load.
- ``compiled_command_s``: ``simulate`` with ``CRASHVIZ_KERNELS=compiled`` on an empty cache:
  what the first command cost before the interpreted start (it compiles in the foreground).
  It is measured only in a full run.

The timing is wall time on a shared machine. It says what a user waits, not what the CPU did.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from crashviz.benchmarks import BenchError

DEFAULT = "15_scp_farside_obstructed_slide_manual"


def _env(cache: Path | None, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CRASHVIZ_KERNELS"}
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    env.update(extra)
    return env


def _simulate(env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "crashviz", "simulate", DEFAULT, "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    seconds = time.perf_counter() - t0
    if r.returncode != 0 or not json.loads(r.stdout).get("collision"):
        raise BenchError(f"startup: simulate failed: {r.stderr.strip()[-300:]}")
    return seconds


def _lock_pid(cache: Path) -> int | None:
    for lock in cache.rglob("crashviz-compile.lock"):
        text = lock.read_text().strip()
        if text:
            return int(text)
    return None


def _wait_compiled(cache: Path, timeout: float = 900.0) -> float:
    """Wait until the background compile in ``cache`` is done; its own time."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for f in cache.rglob("crashviz-compile.json"):
            if _lock_pid(cache) is None:
                return float(json.loads(f.read_text())["seconds"])
        time.sleep(0.5)
    raise BenchError("startup: the background compile did not finish in 15 minutes")


def _stop_compile(cache: Path, grace: float = 20.0) -> None:
    """Stop the background compile started in ``cache`` (waits for it to start, then kills)."""
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline:
        pid = _lock_pid(cache)
        if pid is not None:
            try:
                os.kill(pid, 9)
            except ProcessLookupError:
                pass
            return
        time.sleep(0.2)


def _view_ready(env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    p = subprocess.Popen(
        [sys.executable, "-m", "crashviz", "view", "--port", "0"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        url = None
        assert p.stdout is not None
        for line in p.stdout:
            if "serving at" in line:
                url = line.split("serving at", 1)[1].split()[0]
                break
        if url is None:
            raise BenchError("startup: crashviz view printed no URL")
        while True:
            try:
                with urllib.request.urlopen(url, timeout=5.0) as r:
                    if r.status == 200:
                        break
            except OSError:
                time.sleep(0.05)
            if time.perf_counter() - t0 > 300.0:
                raise BenchError("startup: crashviz view did not answer in 5 minutes")
        return time.perf_counter() - t0
    finally:
        p.terminate()
        try:
            p.wait(10.0)
        except subprocess.TimeoutExpired:
            p.kill()


def run(quick: bool = False) -> dict[str, float]:
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="crashviz-bench-cache-") as tmp:
        cold = Path(tmp) / "cold"
        cold.mkdir()
        out["cold_start_s"] = _simulate(_env(cold))
        if quick:
            _stop_compile(cold)
            out["warm_start_s"] = _simulate(_env(None))
        else:
            out["background_compile_s"] = _wait_compiled(cold)
            out["warm_start_s"] = _simulate(_env(cold))
        view_cold = Path(tmp) / "view"
        view_cold.mkdir()
        out["view_ready_s"] = _view_ready(_env(view_cold))
        _stop_compile(view_cold)
        out["view_ready_warm_s"] = _view_ready(_env(None if quick else cold))
        if not quick:
            fg = Path(tmp) / "foreground"
            fg.mkdir()
            out["compiled_command_s"] = _simulate(_env(fg, CRASHVIZ_KERNELS="compiled"))
    return {k: round(v, 2) for k, v in out.items()}
