"""Speed and latency measurements behind ``crashviz bench`` and ``benchmarks/``.

Each module here defines ``run(quick: bool = False) -> dict[str, float]``; ``crashviz bench``
merges their dictionaries into one JSON object. Benchmarks report; they never fail CI.
Figures are medians over repeats, measured in one process so ratios are comparable. A figure
that cannot be measured (no case library, a case that does not load) raises :class:`BenchError`
instead of reporting a zero for work that never ran; ``crashviz bench`` then exits 1 saying why.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

MODULES = ("startup", "impact", "contact", "simulate", "app", "study")
"""In run order: the start-up figures first, while no kernel of this process is compiled yet
and the machine is not busy with the other benchmarks."""


class BenchError(RuntimeError):
    """A benchmark could not measure what it reports (the message says why)."""


def median_time(fn: Callable[[], object], *, repeats: int = 7, number: int = 1) -> float:
    """Median wall time [s] of ``number`` calls of ``fn`` over ``repeats`` repeats, per call."""
    fn()  # warm-up (JIT compilation, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)
