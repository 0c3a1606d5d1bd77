"""Run many (case, system, parameter variant) simulations and stream one row per run to disk.

* :class:`RunSpec` names one run; its ``key`` is stable across processes and restarts (a hash of
  the case id, the case content digest, the system and the variant's parameters), so a restarted
  sweep recognises the runs it already has.
* :func:`execute` runs the specs that are not yet in the run store (:mod:`crashviz.analysis.study.store`:
  a Parquet folder by default, JSON lines on request), on a local process pool (both cores by
  default) or on a Dask distributed cluster when a scheduler address is given, and appends the
  rows of each finished task to the store, so a killed sweep loses at most the runs in flight
  and in the store's buffer. On restart the stored keys are read and only the missing specs run;
  rows are deduplicated by key.
* Work is shipped in tasks of many runs because one simulation takes milliseconds and per-task
  overhead would otherwise matter, on a pool and on Dask. On the batched path
  (:func:`crashviz.analysis.study.runs.run_specs`) a task is a block of up to
  :data:`MAX_BATCH_VARIANTS` variants of one case, every system (about 100 runs, a fraction of
  a second to a few seconds of work): the batched simulation shares work between the variants
  of a case, and a Dask scheduler handling thousands of tasks per second is then nowhere near
  the bottleneck (docs/study.md). Cases travel with the tasks (pickled ``Case`` values, scattered
  once per Dask worker), so Dask workers need no shared files. So do the system plug-ins this
  process loaded (:func:`crashviz.sim.systems.loaded`; a file plug-in travels as its source
  text): a worker that lacks them loads them before it runs a task
  (:func:`crashviz.sim.systems.ensure`).

Final files are written with :func:`write_atomic` (temp file in the same directory + ``os.replace``)
so a reader never sees a half-written ``summary.json`` or ``runs.csv``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crashviz import __version__

# the file helpers live in crashviz.analysis.study.store; imported from here by earlier code and tests
from crashviz.analysis.study.store import (  # noqa: F401
    StudyError,
    jsonable,
    open_store,
    present_flags,
    read_rows,
    row_line,
    rows_by_key,
    write_atomic,
)
from crashviz.sim import systems

Row = dict[str, Any]


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run: case ``case_id`` (content digest ``case_digest``), ``system`` in baseline | cms-1 |
    cms-2 | sensitivity, parameter variant ``variant`` with its ``params`` (sorted name/value pairs,
    SI units; empty = the case's own settings)."""

    case_id: str
    case_digest: str
    system: str
    variant: str
    params: tuple[tuple[str, Any], ...] = ()
    key: str = field(init=False)

    def __post_init__(self) -> None:
        blob = json.dumps(
            {
                # A new crashviz version may simulate differently: its runs are new runs.
                "crashviz": __version__,
                "case": self.case_id,
                "digest": self.case_digest,
                "system": self.system,
                "params": [list(p) for p in self.params],
            },
            sort_keys=True,
            separators=(",", ":"),
        )
        h = hashlib.sha1(blob.encode()).hexdigest()[:12]
        object.__setattr__(self, "key", f"{self.variant}/{self.case_id}/{self.system}/{h}")

    @property
    def param_dict(self) -> dict[str, Any]:
        return dict(self.params)


Runner = Callable[[RunSpec, Any], Row]
BatchRunner = Callable[[Sequence[RunSpec], Any], list[Row]]
"""Runs many specs of one case at once (:func:`crashviz.analysis.study.runs.run_specs`)."""


def _finish(row: Row, spec: RunSpec) -> Row:
    row.setdefault("error", None)
    row.update(key=spec.key, case_id=spec.case_id, system=spec.system, variant=spec.variant)
    return row


def run_chunk(
    specs: Sequence[RunSpec],
    cases: Mapping[str, Any],
    runner: Runner,
    batch: BatchRunner | None = None,
    plugins: Sequence[systems.Plugin] = (),
) -> list[Row]:
    """Run specs in this process; a run that raises becomes a row with ``error`` set.

    Catching per run keeps one bad variant (say, a case variation that puts a vehicle off its
    path) from taking down a million-run sweep; the error is in the table for the user to see.
    With ``batch``, the specs of each case go to it together (the batched simulation); if that
    raises, those specs run one by one through ``runner`` so each error lands on its own run.
    ``plugins``: the system plug-ins of the process that handed out the work, loaded here first
    if this process lacks them (a worker); if one fails, every run's row carries the error.
    """
    try:
        systems.ensure(plugins)
    except systems.PluginError as exc:
        return [_finish({"error": _error_text(exc)}, spec) for spec in specs]
    out: list[Any] = []
    groups: dict[str, list[RunSpec]] = {}
    if batch is not None:
        for spec in specs:
            groups.setdefault(spec.case_id, []).append(spec)
    else:
        groups = {"": list(specs)}
    for group in groups.values():
        if batch is not None:
            try:
                rows = batch(group, cases[group[0].case_id])
            except Exception:  # noqa: BLE001 - rerun one by one to attribute the error
                rows = None
            if rows is not None:
                out.extend(_finish(r, s) for r, s in zip(rows, group, strict=True))
                continue
        for spec in group:
            try:
                row = runner(spec, cases[spec.case_id])
            except Exception as exc:  # noqa: BLE001 - reported in the row, see docstring
                row = {"error": _error_text(exc)}
            out.append(_finish(row, spec))
    return out


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _error_text(exc: BaseException, limit: int = 300) -> str:
    """One readable line for the table: type, first line of the message (no terminal colours)."""
    msg = _ANSI.sub("", str(exc)).strip().splitlines()
    text = f"{type(exc).__name__}: {msg[0] if msg else ''}".rstrip(": ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _chunks(items: Sequence[RunSpec], workers: int, max_chunk: int) -> list[list[RunSpec]]:
    # ~4 chunks per worker balance the load; a cap bounds what a kill can lose.
    size = max(1, min(max_chunk, math.ceil(len(items) / max(1, 4 * workers))))
    return [list(items[i : i + size]) for i in range(0, len(items), size)]


MAX_BATCH_VARIANTS = 32
"""Variants of one case per task on the batched path (x the systems: about 100 runs)."""


def batch_chunks(
    items: Sequence[RunSpec], workers: int, max_variants: int = MAX_BATCH_VARIANTS
) -> list[list[RunSpec]]:
    """Tasks of the batched path: the runs of one case in a block of consecutive variants.

    The block holds at most ``max_variants`` variants and is smaller when that would leave fewer
    than about four tasks per worker. Tasks go out block by block (every case of variants 0-31,
    then of 32-63, ...), so rows of one variant land close together in the store, and the
    summary's per-variant reads touch few parts.
    """
    order: dict[str, int] = {}
    cases: dict[str, None] = {}
    for s in items:
        order.setdefault(s.variant, len(order))
        cases.setdefault(s.case_id, None)
    n_var, n_case = max(1, len(order)), max(1, len(cases))
    size = max(1, min(max_variants, (n_var * n_case) // max(1, 4 * workers)))
    groups: dict[tuple[int, str], list[RunSpec]] = {}
    for s in items:
        groups.setdefault((order[s.variant] // size, s.case_id), []).append(s)
    return list(groups.values())


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def execute(
    specs: Sequence[RunSpec],
    cases: Mapping[str, Any],
    runs_path: Path,
    *,
    runner: Runner,
    batch: BatchRunner | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | str = True,
    max_chunk: int = 64,
    pool: Any = None,
    collect: bool = True,
    store_options: Mapping[str, Any] | None = None,
) -> list[Row] | None:
    """Run every spec not already in the run store ``runs_path``; return the rows of all specs,
    in spec order (``collect=False``: return None and keep no row in memory).

    ``runs_path``: a ``.parquet`` folder (:class:`crashviz.analysis.study.store.ParquetStore`) or a
    ``.jsonl`` file. ``runner`` runs one spec; ``batch`` (optional) runs many specs of one case
    at once, and then tasks are blocks of variants of one case (:func:`batch_chunks`).
    ``workers``: local processes (default: all cores; 1 runs in this process, no pool).
    ``scheduler``: a Dask distributed scheduler address (``tcp://host:8786``); when given, work
    goes to that cluster instead of local processes. ``pool``: an existing
    ``concurrent.futures.Executor`` to reuse (benchmarks), overriding ``workers``.
    ``progress``: True or ``"bar"`` a progress bar (runs/s, ETA) on stderr, ``"line"`` one
    summary line at the end, False nothing.
    Rows stream to the store as tasks finish; rows of other keys already in it are kept there
    but not returned.
    """
    store = open_store(runs_path, **dict(store_options or {}))
    store.open()
    try:
        index: dict[str, int] = {}
        for s in specs:
            index.setdefault(s.key, len(index))
        pending = present_flags(store, index)  # 1: stored (or queued below)
        todo: list[RunSpec] = []
        for s in specs:  # each missing key once, in spec order
            i = index[s.key]
            if not pending[i]:
                pending[i] = 1
                todo.append(s)
        del index, pending
        if todo:
            bar = _progress(len(todo), progress)

            def emit(rows: Sequence[Row]) -> None:
                store.append(rows)
                bar.update(len(rows))

            if pool is not None:
                n = getattr(pool, "_max_workers", 2)
            else:
                n = workers or default_workers()

            def chunks(n_workers: int) -> list[list[RunSpec]]:
                if batch is not None:
                    return batch_chunks(todo, n_workers)
                return _chunks(todo, n_workers, max_chunk)

            try:
                if scheduler:
                    _run_dask(todo, cases, runner, batch, scheduler, chunks, emit)
                elif pool is not None:
                    _run_pool(pool, cases, runner, batch, chunks(n), emit)
                elif n <= 1 or len(todo) <= 1:
                    for chunk in chunks(1):
                        emit(run_chunk(chunk, cases, runner, batch))
                else:
                    ex = ProcessPoolExecutor(max_workers=n)
                    try:
                        _run_pool(ex, cases, runner, batch, chunks(n), emit)
                    except BaseException:
                        # Ctrl-C or a failure: drop the queued chunks instead of waiting for
                        # them; what finished is already on disk and a rerun resumes.
                        ex.shutdown(wait=False, cancel_futures=True)
                        raise
                    ex.shutdown(wait=True)
            finally:
                store.close()
                bar.close()
        compact = getattr(store, "compact", None)
        if compact is not None:  # every run is stored: few large files open fast
            compact()
    finally:
        store.close()
    if not collect:
        return None
    have = rows_by_key(store, (s.key for s in specs))
    return [jsonable(have[s.key]) if s.key in have else None for s in specs]  # type: ignore[misc]


class _Line:
    """The non-terminal progress report: one line when the runs are done."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.n, self.enabled = total, 0, enabled
        self.t0 = time.perf_counter()

    def update(self, k: int) -> None:
        self.n += k

    def close(self) -> None:
        if self.enabled:
            dt = max(time.perf_counter() - self.t0, 1e-9)
            print(
                f"crashviz study: {self.n} of {self.total} runs in {dt:.1f} s "
                f"({self.n / dt:.0f} runs/s)",
                file=sys.stderr,
            )
            self.enabled = False


def _progress(total: int, mode: bool | str):
    if mode is True or mode == "bar":
        from tqdm import tqdm

        return tqdm(
            total=total,
            unit="run",
            file=sys.stderr,
            dynamic_ncols=True,
            leave=False,
            smoothing=0.1,
        )
    return _Line(total, mode == "line")


IN_FLIGHT_PER_WORKER = 4
"""Tasks kept submitted per worker: enough to keep every worker busy, few enough that the driver
holds only a bounded number of tasks and results (a finished task's rows are written and
dropped before the next task goes out)."""


def _run_pool(ex, cases, runner, batch, chunks, emit) -> None:
    plugins = systems.loaded()
    it = iter(chunks)
    window = IN_FLIGHT_PER_WORKER * max(1, getattr(ex, "_max_workers", 2))
    pending: set[Any] = set()

    def submit_next() -> None:
        chunk = next(it, None)
        if chunk is not None:
            sub = {s.case_id: cases[s.case_id] for s in chunk}
            pending.add(ex.submit(run_chunk, chunk, sub, runner, batch, plugins))

    for _ in range(window):
        submit_next()
    while pending:
        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        for fut in finished:
            pending.discard(fut)
            emit(fut.result())
            submit_next()


def _run_dask(todo, cases, runner, batch, address, chunks, emit) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - distributed is a dependency
        raise StudyError(f"--scheduler: dask.distributed is not installed ({exc})") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise StudyError(f"--scheduler: cannot connect to {address} ({exc})") from None
    try:
        n = max(1, sum(client.nthreads().values()))
        plugins = systems.loaded()
        # One copy of the cases per worker instead of one per task.
        [shared] = client.scatter([dict(cases)], broadcast=True, hash=False)
        # A task whose worker dies is rerun elsewhere by the scheduler (its result was never
        # delivered, so nothing is written twice); allow a few such losses per task.
        it = iter(chunks(n))
        running = as_completed()

        def submit_next() -> None:
            chunk = next(it, None)
            if chunk is not None:
                running.add(
                    client.submit(
                        run_chunk, chunk, shared, runner, batch, plugins, pure=False, retries=3
                    )
                )

        # a bounded window of tasks in flight: the cluster holds no more results than that
        for _ in range(IN_FLIGHT_PER_WORKER * n):
            submit_next()
        for fut in running:
            emit(fut.result())
            fut.release()
            submit_next()
    finally:
        client.close()
