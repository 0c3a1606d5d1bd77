"""The numerical kernels: whether they are compiled, compiling them, and running without them.

crashviz's kernels are numba functions with ``cache=True``. The first call in a process either
loads the machine code from numba's on-disk cache (a fraction of a second) or, on a fresh
install, compiles it (about 50-90 s on 2 cores, all of it before the first answer). Every kernel
is also an ordinary Python function (numba keeps it as ``py_func``). Interpreted, the same
arithmetic runs at once, only slower per call: one ``simulate`` of a library case takes about a
second. So a command never has to wait for the compiler:

* ``auto`` (the default): when every kernel is in the cache, the compiled kernels are used.
  When the cache is cold, the quick commands (one simulation, a validation, the app) run the
  interpreted kernels and start the compiler in a background process. Its cache serves the next
  command, and the app switches over when it is done. The batch commands (study, fit, bench,
  validation) compile first, with one line on stderr and a progress bar.
* ``compiled``: numba as it is: compile (or load) on the first call.
* ``interpreted``: the interpreted kernels only, and no background compile.

The mode is read from ``CRASHVIZ_KERNELS``. The interpreted kernels compute with the same
float64 operations as the compiled ones. The results agree to rounding: numba's ``np.sum`` adds
in order where numpy adds pairwise, and libm and LLVM may differ in the last bit of a sine.
``tests/test_kernels.py`` compares both on every library case. This module imports numba
(and the simulation) when imported: the commands import it inside ``run`` once their input is
checked, so ``crashviz --help`` stays fast.
"""

from __future__ import annotations

import fcntl
import importlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numba.core.registry import CPUDispatcher

from crashviz.analysis.study.simulation import simulate_rows
from crashviz.case.tools import load_case
from crashviz.core.resources import library_dir
from crashviz.model.impact import impact_batch
from crashviz.sim.simulate import warm_up

ENV = "CRASHVIZ_KERNELS"
MODES = ("auto", "compiled", "interpreted")

KERNEL_MODULES = (
    "crashviz.model.contact",
    "crashviz.model.impact",
    "crashviz.sim.motion",
    "crashviz.sim.brake",
    "crashviz.sim.kinematics",
    "crashviz.sim.sensor",
    "crashviz.sim.cms",
    "crashviz.sim.runout",
    "crashviz.sim.batch",
)
"""Every module that defines a numba kernel (``tests/test_kernels.py`` checks the list)."""

COMPILE_ESTIMATE_S = 60.0
"""What the first compile takes, for the progress bar before it has been timed on this machine
(50-95 s measured on 2 cores, idle to loaded)."""

_swapped: dict[tuple[str, str], Any] = {}
"""(module, name) -> the compiled dispatcher that :func:`interpret` replaced there."""
_lock = threading.Lock()


def mode() -> str:
    """The mode in ``CRASHVIZ_KERNELS`` (``auto`` when unset). Raises ValueError for any other
    value, naming the variable."""
    value = os.environ.get(ENV, "auto").strip() or "auto"
    if value not in MODES:
        raise ValueError(f"{ENV}={value!r}: must be one of {', '.join(MODES)}")
    return value


def kernel_modules() -> list[Any]:
    """The kernel modules, imported (decorating is cheap: numba compiles on the first call)."""
    return [importlib.import_module(name) for name in KERNEL_MODULES]


def dispatchers() -> Iterator[tuple[str, Any]]:
    """``("module.name", dispatcher)`` for every kernel defined in a kernel module."""
    kind = CPUDispatcher
    for mod in kernel_modules():
        for name, obj in list(vars(mod).items()):
            if isinstance(obj, kind) and obj.py_func.__module__ == mod.__name__:
                yield f"{mod.__name__}.{name}", obj
            elif (mod.__name__, name) in _swapped:  # interpreted now: report the dispatcher
                yield f"{mod.__name__}.{name}", _swapped[(mod.__name__, name)]


def _indexed(d: Any) -> bool:
    """Whether numba's cache index of ``d`` holds machine code for the current source (numba
    reads an index written for an older source as empty)."""
    return bool(d._cache._cache_file._load_index())


def cold_kernels() -> list[str]:
    """The kernels the cache lacks: of those :func:`compile_all` compiled last time (listed in
    the cache folder's ``crashviz-compile.json``), the ones numba's cache index has no machine
    code for now (for this source and numba version); every kernel without an index when
    nothing has been compiled. Kernels that only other kernels call (inlined, or compiled into
    their caller) have no index of their own and are not listed.

    If numba's cache layout cannot be read, this returns [] and numba decides at the first
    call, as in the ``compiled`` mode."""
    try:
        known = dict(dispatchers())
        record = _read_record()
        if record is None:
            return [name for name, d in known.items() if not _indexed(d)] or ["(no record)"]
        return [n for n in record.get("kernels", []) if n not in known or not _indexed(known[n])]
    except Exception:  # noqa: BLE001 - numba internals changed: let numba decide
        return []


def cache_dir() -> Path:
    """The folder numba caches crashviz's kernels in (it depends on ``NUMBA_CACHE_DIR`` and on
    whether the package folder is writable); the compile lock and timing live there too."""
    for _name, d in dispatchers():
        return Path(d._cache._cache_path)
    raise RuntimeError("no kernel found")  # pragma: no cover - KERNEL_MODULES define many


def interpreted() -> bool:
    """True while the interpreted kernels are in place."""
    return bool(_swapped)


def interpret() -> None:
    """Put every kernel's Python function in place of its dispatcher, in every crashviz module
    that holds one (so kernels calling kernels, and ``from ... import`` names, run interpreted
    too). Undone by :func:`use_compiled`."""
    kind = CPUDispatcher
    kernel_modules()
    with _lock:
        for modname, mod in list(sys.modules.items()):
            if mod is None or not (modname == "crashviz" or modname.startswith("crashviz.")):
                continue
            for name, obj in list(vars(mod).items()):
                if isinstance(obj, kind):
                    _swapped[(modname, name)] = obj
                    setattr(mod, name, obj.py_func)


def use_compiled() -> None:
    """Put the compiled dispatchers back (after :func:`interpret`)."""
    with _lock:
        for (modname, name), d in _swapped.items():
            setattr(sys.modules[modname], name, d)
        _swapped.clear()


def compile_all() -> float:
    """Compile every kernel (or load it from the cache) by running the workloads that call
    them: one CMS simulation with a run-out against a building, a gap search, a small batch of
    system variants and the batched impact model. Returns the seconds it took."""
    t0 = time.perf_counter()
    warm_up()
    case = load_case(library_dir() / "15_scp_farside_obstructed_slide_manual.toml")
    simulate_rows(case, [(s, {"latency": 0.1 * k}) for s in ("cms-1", "cms-2") for k in range(3)])
    for details in (False, True):
        impact_batch(
            mass=np.full((2, 2), 1500.0),
            yaw_inertia=2500.0,
            position=[[0.0, 0.0], [4.0, 1.0]],
            velocity=[[10.0, 0.0], [0.0, 5.0]],
            yaw_rate=0.0,
            poi=[2.0, 0.5],
            contact_plane_angle=0.3,
            restitution=0.1,
            friction=0.4,
            details=details,
        )
    return time.perf_counter() - t0


def _record_file() -> Path:
    return cache_dir() / "crashviz-compile.json"


def _read_record() -> dict[str, Any] | None:
    try:
        record = json.loads(_record_file().read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def last_compile_s() -> float:
    """How long the last full compile took on this machine, or :data:`COMPILE_ESTIMATE_S`."""
    try:
        return float((_read_record() or {})["seconds"])
    except (KeyError, TypeError, ValueError):
        return COMPILE_ESTIMATE_S


def _record(seconds: float) -> None:
    """Write what a compile did: its time and the kernels it put in the cache (the ones the
    commands call from Python; :func:`cold_kernels` checks these)."""
    entries = sorted(name for name, d in dispatchers() if _indexed(d))
    try:
        _record_file().write_text(json.dumps({"seconds": round(seconds, 1), "kernels": entries}))
    except OSError:
        pass


def compile_locked(*, wait: bool) -> float | None:
    """:func:`compile_all` under a file lock in the cache folder, so that two processes never
    compile at once. With ``wait=False`` returns None at once when another process holds the
    lock. Records the time it took for the next progress estimate."""
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "crashviz-compile.lock", "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            return None
        try:
            lock.truncate(0)  # the compiling process, for whoever wants to wait for or stop it
            lock.write(f"{os.getpid()}\n")
            lock.flush()
            if not cold_kernels():  # done meanwhile by the process that held the lock
                return 0.0
            seconds = compile_all()
            _record(seconds)
            return seconds
        finally:
            lock.truncate(0)
            fcntl.flock(lock, fcntl.LOCK_UN)


def start_background_compile() -> subprocess.Popen[bytes] | None:
    """Start ``crashviz compile --background`` as a detached, low-priority process (its own
    session, so Ctrl+C here does not stop it; it exits at once when another compile runs).
    Returns the process, or None when it could not be started."""
    env = dict(os.environ)
    env[ENV] = "compiled"
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "crashviz", "compile", "--background"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=lambda: os.nice(10),  # noqa: PLW1509 - only os.nice, before exec
        )
    except OSError:
        return None


def compile_with_progress(command: str, stream: Any = None) -> float:
    """Compile now, saying so once on ``stream`` (stderr) with a progress bar over the time the
    last compile took (an estimate: numba reports no progress of its own)."""
    stream = sys.stderr if stream is None else stream
    estimate = last_compile_s()
    print(
        f"crashviz {command}: compiling the simulation kernels, first run only, ~{estimate:.0f} s",
        file=stream,
        flush=True,
    )
    done = threading.Event()
    bar_thread = None
    if getattr(stream, "isatty", lambda: False)():
        bar_thread = threading.Thread(target=_progress, args=(estimate, done, stream), daemon=True)
        bar_thread.start()
    try:
        seconds = compile_locked(wait=True) or 0.0
    finally:
        done.set()
        if bar_thread is not None:
            bar_thread.join()
    return seconds


def _progress(estimate: float, done: threading.Event, stream: Any) -> None:
    from tqdm import tqdm  # the progress bar's package loads only when a compile is shown

    with tqdm(
        total=round(estimate),
        unit="s",
        desc="compiling",
        file=stream,
        bar_format="{desc}: {bar} {n:.0f}/{total:.0f} s (estimated)",
    ) as bar:
        t0 = time.monotonic()
        while not done.wait(0.5):
            bar.n = min(time.monotonic() - t0, estimate)
            bar.refresh()
        bar.n = bar.total
        bar.refresh()


def watch_background_compile(on_ready: Callable[[], None], poll_s: float = 2.0) -> None:
    """In a daemon thread: wait until the cache holds every kernel, then put the compiled
    kernels in place (:func:`use_compiled`) and call ``on_ready`` (the app loads them from the
    cache there, off the user's path)."""

    def watch() -> None:
        while cold_kernels():
            time.sleep(poll_s)
        use_compiled()
        on_ready()

    threading.Thread(target=watch, name="crashviz-kernels", daemon=True).start()


QUICK_COMMANDS = frozenset({"simulate", "validate", "view", "export", "cases", "impact"})
"""Commands that run a handful of simulations: interpreted while the cache is cold."""


def prepare(command: str, stream: Any = None) -> str:
    """Make the kernels ready for ``command`` as the mode says; returns what was done:
    ``"compiled"`` (the cache is warm, or the mode says compile on demand), ``"interpreted"``
    (cold cache, a quick command: interpreted now, the compiler in the background),
    ``"compiled-now"`` (cold cache, a batch command: compiled first)."""
    stream = sys.stderr if stream is None else stream
    m = mode()
    if m == "interpreted":
        interpret()
        return "interpreted"
    if m == "compiled" or not cold_kernels():
        return "compiled"
    if command in QUICK_COMMANDS:
        interpret()
        started = start_background_compile() is not None
        print(
            f"crashviz {command}: the simulation kernels are not compiled yet (first run only): "
            "this run uses their interpreted form (same results, slower per run)"
            + (
                f"; they are compiling in the background (~{last_compile_s():.0f} s) for the"
                " next run"
                if started
                else ""
            ),
            file=stream,
            flush=True,
        )
        return "interpreted"
    compile_with_progress(command, stream)
    return "compiled-now"
