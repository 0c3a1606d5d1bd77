"""The kernels' two forms (crashviz.analysis.kernels): the interpreted form computes what the compiled
one does, a cold cache never makes a quick command wait for the compiler, and the compile step
covers every kernel."""

from __future__ import annotations

import ast
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from crashviz.analysis import kernels
from crashviz.analysis.study.simulation import simulate_rows
from crashviz.case.tools import load_case
from crashviz.core.resources import library_dir
from crashviz.sim.simulate import SimParams, scenario, simulate_scenario

REPO = Path(__file__).resolve().parent.parent
DEFAULT = "15_scp_farside_obstructed_slide_manual"


def _close(a, b, path="", rel=1e-9, abs_=1e-9) -> list[str]:
    """Where two JSON-like values differ beyond rounding (floats) or at all (the rest)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{path}: keys {sorted(a)} != {sorted(b)}"]
        return [d for k in a for d in _close(a[k], b[k], f"{path}.{k}", rel, abs_)]
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [
            d
            for i, (u, v) in enumerate(zip(a, b, strict=True))
            for d in _close(u, v, f"{path}[{i}]", rel, abs_)
        ]
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return []
        return [] if math.isclose(a, b, rel_tol=rel, abs_tol=abs_) else [f"{path}: {a} != {b}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _run(args, env=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "crashviz", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=timeout,
        cwd=REPO,
    )


@pytest.fixture(scope="module")
def compiled():
    """Every kernel compiled (or loaded) in this process, and the cache on disk warm."""
    kernels.compile_all()
    yield


def test_the_kernel_module_list_names_every_module_that_defines_a_kernel():
    found = set()
    for py in (REPO / "crashviz").rglob("*.py"):
        tree = ast.parse(py.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                for d in node.decorator_list:
                    f = d.func if isinstance(d, ast.Call) else d
                    if isinstance(f, ast.Name) and f.id in ("njit", "jit"):
                        rel = py.relative_to(REPO).with_suffix("")
                        found.add(".".join(rel.parts))
    assert found == set(kernels.KERNEL_MODULES)


WORKLOADS = """
import sys
from crashviz.analysis import kernels
from crashviz.app.state import AppState
from crashviz.case.tools import load_case
from crashviz.analysis.reconstruct import fit, from_case, recorded_rest
from crashviz.core.resources import library_dir
from crashviz.sim.simulate import SimParams, scenario, simulate_scenario
from crashviz.analysis.study.simulation import simulate_rows
from crashviz.analysis.validation import run_validation

for name in ("04_tap_slide_geometric", "15_scp_farside_obstructed_slide_manual",
             "21_scp_nearside_full_manual"):
    case = load_case(library_dir() / f"{name}.toml")
    for system in ("baseline", "cms-1", "cms-2", "fcw-1"):
        simulate_scenario(scenario(case), system, SimParams())
    simulate_rows(case, [("cms-1", {"latency": 0.2, "speed_scale": 0.9}), ("cms-2", {})])
case = load_case(library_dir() / "04_tap_slide_geometric.toml")
fit(from_case(case), recorded_rest(case), vary=("speed1", "speed2"))
state = AppState.from_path(None)
state.sensitivity_map(centre=state.map.centre)
run_validation()
misses = sorted(n for n, d in kernels.dispatchers() if sum(d.stats.cache_misses.values()))
print("\\n".join(misses))
"""


def test_compile_all_leaves_nothing_for_the_commands_to_compile(compiled):
    """After :func:`crashviz.analysis.kernels.compile_all`, what the commands run (simulations of every
    system, a batch, a fit, the app's state and map, the validation) compiles nothing: every
    kernel they call comes from the cache, so a warm cache is warm for all of them."""
    kernels.compile_locked(wait=True)
    r = subprocess.run([sys.executable, "-c", WORKLOADS], capture_output=True, text=True,
                       timeout=600, cwd=REPO, env={**os.environ, kernels.ENV: "compiled"})  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == []
    assert kernels.cold_kernels() == []


def test_interpret_swaps_every_kernel_everywhere_and_use_compiled_puts_them_back(compiled):
    from numba.core.registry import CPUDispatcher

    import crashviz.sim.runout as runout
    import crashviz.sim.simulate as simulate

    before = {name: d for name, d in kernels.dispatchers()}
    kernels.interpret()
    try:
        assert kernels.interpreted()
        for modname, mod in list(sys.modules.items()):
            if modname.startswith("crashviz"):
                held = [n for n, o in vars(mod).items() if isinstance(o, CPUDispatcher)]
                assert held == [], modname
        assert not isinstance(runout.solve_one, CPUDispatcher)  # imported from impact
        assert simulate.__name__  # the pipeline module itself holds no kernel
    finally:
        kernels.use_compiled()
    assert not kernels.interpreted()
    assert {name: d for name, d in kernels.dispatchers()} == before
    assert isinstance(runout.solve_one, CPUDispatcher)


def _library():
    return sorted(p for p in library_dir().glob("*.toml"))


@pytest.mark.slow
def test_interpreted_simulation_equals_the_compiled_one_on_every_library_case(compiled):
    """The interpreted kernels run the same float64 arithmetic: every library case simulates
    (baseline and CMS in vehicle 1) to the same result, to rounding."""
    cases = [load_case(p) for p in _library()]
    params = SimParams()
    runs = [(c, s) for c in cases for s in ("baseline", "cms-1")]
    want = [simulate_scenario(scenario(c), s, params).to_dict() for c, s in runs]
    kernels.interpret()
    try:
        got = [simulate_scenario(scenario(c), s, params).to_dict() for c, s in runs]
    finally:
        kernels.use_compiled()
    problems = []
    for (c, s), w, g in zip(runs, want, got, strict=True):
        problems += [f"{c.id} {s}{d}" for d in _close(w, g)]
    assert problems == []


def test_interpreted_batch_equals_the_compiled_batch(compiled):
    case = load_case(library_dir() / f"{DEFAULT}.toml")
    runs = [(s, {"latency": 0.05 * k, "speed_scale": 1.0 + 0.02 * k}) for s in ("cms-1", "cms-2")
            for k in range(3)]  # fmt: skip
    want = simulate_rows(case, runs)
    kernels.interpret()
    try:
        got = simulate_rows(case, runs)
    finally:
        kernels.use_compiled()
    assert _close(want, got) == []


def test_the_app_switches_to_the_compiled_kernels_when_the_cache_is_warm(compiled):
    kernels.interpret()
    ready = threading.Event()
    try:
        kernels.watch_background_compile(ready.set, poll_s=0.05)
        assert ready.wait(30.0)
        assert not kernels.interpreted()
    finally:
        kernels.use_compiled()


def test_a_bad_mode_is_one_line_naming_the_variable():
    r = _run(["simulate", DEFAULT], env={kernels.ENV: "fast"})
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "crashviz simulate: CRASHVIZ_KERNELS='fast': must be one of auto, compiled, interpreted"
    ]


def test_with_a_warm_cache_a_command_says_nothing_about_kernels(compiled):
    r = _run(["simulate", DEFAULT, "--json"])
    assert r.returncode == 0, r.stderr
    assert "kernels" not in r.stderr
    assert r.stderr == ""


def test_interpreted_mode_compiles_nothing(tmp_path):
    """CRASHVIZ_KERNELS=interpreted on an empty cache: the result comes without numba writing
    one cache file (nothing was compiled) and without a background compile."""
    r = _run(["simulate", DEFAULT, "--json"],
             env={"NUMBA_CACHE_DIR": str(tmp_path), kernels.ENV: "interpreted"})  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["collision"] is True
    assert [p for p in tmp_path.rglob("*") if p.suffix in (".nbi", ".nbc")] == []
    assert not list(tmp_path.rglob("crashviz-compile.lock"))


def test_a_cold_cache_answers_at_once_interpreted_and_compiles_in_the_background(
    compiled, tmp_path
):
    """The first command on an empty cache: the same result as the compiled kernels give, one
    notice on stderr, and a detached compile started (stopped here, it would take a minute)."""
    warm = _run(["simulate", DEFAULT, "--json"])
    cold = _run(["simulate", DEFAULT, "--json"], env={"NUMBA_CACHE_DIR": str(tmp_path)})
    assert cold.returncode == 0, cold.stderr
    lines = cold.stderr.strip().splitlines()
    assert len(lines) == 1 and "not compiled yet (first run only)" in lines[0], cold.stderr
    assert "compiling in the background" in lines[0]
    assert _close(json.loads(warm.stdout), json.loads(cold.stdout)) == []
    # the background compile holds the lock and wrote its process id there
    pid = None
    deadline = time.monotonic() + 60.0
    while pid is None and time.monotonic() < deadline:
        for lock in tmp_path.rglob("crashviz-compile.lock"):
            text = lock.read_text().strip()
            pid = int(text) if text else None
        time.sleep(0.1)
    assert pid is not None, "no background compile started"
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:  # already done
        pass


def test_compile_check_reports_a_cold_cache(tmp_path):
    r = _run(["compile", "--check"], env={"NUMBA_CACHE_DIR": str(tmp_path)})
    assert r.returncode == 1
    assert "not compiled: crashviz.sim.runout." in r.stdout
    assert "kernels not compiled" in r.stdout.splitlines()[-1]


def test_compile_check_reports_a_warm_cache(compiled):
    r = _run(["compile", "--check"])
    assert r.returncode == 0, r.stdout
    assert r.stdout.strip().endswith("every kernel compiled")
