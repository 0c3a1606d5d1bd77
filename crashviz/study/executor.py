"""Run many (case, system, parameter variant) simulations and stream one row per run to disk.

* :class:`RunSpec` names one run; its ``key`` is stable across processes and restarts (a hash of
  the case id, the case content digest, the system and the variant's parameters), so a restarted
  sweep recognises the runs it already has.
* :func:`execute` runs the specs that are not yet in the JSON-lines file, on a local process pool
  (both cores by default) or on a Dask distributed cluster when a scheduler address is given, and
  appends each finished row to the file immediately (one ``write`` + ``flush`` per row), so a
  killed sweep loses at most the runs in flight. On restart a truncated last line (the process
  was killed mid-write) is cut off and redone; rows are deduplicated by key.
* Work is shipped in chunks of specs (one task per chunk) because one simulation takes well under
  a millisecond of compute and per-task overhead would otherwise dominate, on a pool and on Dask.
  Cases travel with the tasks (pickled ``Case`` values), so Dask workers need no shared files.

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
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crashviz import __version__
from crashviz.errors import InputError

Row = dict[str, Any]


class StudyError(InputError):
    """A study input or output file is unusable (message names the file)."""


@dataclass(frozen=True)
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


def _jsonable(x: Any) -> Any:
    """Row value -> JSON value; NaN and inf become null (JSON has no NaN)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and callable(x.item):  # numpy scalar
        return _jsonable(x.item())
    return x


def row_line(row: Mapping[str, Any]) -> str:
    """One JSON-lines record (no newline) of a row."""
    return json.dumps(_jsonable(dict(row)), separators=(",", ":"), allow_nan=False)


def read_rows(path: Path, *, repair: bool = False) -> dict[str, Row]:
    """Rows of a JSON-lines run file by key (first occurrence wins).

    A last line without its newline is a write cut short by a kill: it is ignored and, with
    ``repair``, cut off the file so appending continues on a clean line boundary. A malformed line
    anywhere else is corruption, not an interruption, and raises :class:`StudyError`.
    """
    path = Path(path)
    if not path.exists():
        return {}
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if repair and end < len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
    rows: dict[str, Row] = {}
    for i, line in enumerate(data[:end].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            key = row["key"]
        except (ValueError, KeyError, TypeError) as exc:
            raise StudyError(f"{path}: line {i}: not a run row ({exc})") from None
        rows.setdefault(key, row)
    return rows


def write_atomic(path: Path, text: str | bytes) -> None:
    """Write a file so readers see either the old or the complete new content."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


Runner = Callable[[RunSpec, Any], Row]


def run_chunk(specs: Sequence[RunSpec], cases: Mapping[str, Any], runner: Runner) -> list[Row]:
    """Run specs in this process; a run that raises becomes a row with ``error`` set.

    Catching per run keeps one bad variant (say, a case variation that puts a vehicle off its
    path) from taking down a million-run sweep; the error is in the table for the user to see.
    """
    out = []
    for spec in specs:
        try:
            row = runner(spec, cases[spec.case_id])
            row.setdefault("error", None)
        except Exception as exc:  # noqa: BLE001 - reported in the row, see docstring
            row = {"error": _error_text(exc)}
        row.update(
            key=spec.key,
            case_id=spec.case_id,
            system=spec.system,
            variant=spec.variant,
        )
        out.append(row)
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


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def execute(
    specs: Sequence[RunSpec],
    cases: Mapping[str, Any],
    runs_path: Path,
    *,
    runner: Runner,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    max_chunk: int = 64,
    pool: Any = None,
) -> list[Row]:
    """Run every spec not already in ``runs_path``; return the rows of all specs, in spec order.

    ``workers``: local processes (default: all cores; 1 runs in this process, no pool).
    ``scheduler``: a Dask distributed scheduler address (``tcp://host:8786``); when given, work
    goes to that cluster instead of local processes. ``pool``: an existing
    ``concurrent.futures.Executor`` to reuse (benchmarks), overriding ``workers``.
    Rows stream to ``runs_path`` as chunks finish; rows of other keys already in the file are kept
    in the file but not returned.
    """
    runs_path = Path(runs_path)
    runs_path.parent.mkdir(parents=True, exist_ok=True)
    done = read_rows(runs_path, repair=True)
    todo: list[RunSpec] = []
    queued: set[str] = set()
    for s in specs:  # each missing key once, in spec order
        if s.key not in done and s.key not in queued:
            queued.add(s.key)
            todo.append(s)
    if todo:
        with open(runs_path, "a", encoding="utf-8") as sink:
            bar = _progress(len(todo), progress)

            def emit(rows: Iterable[Row]) -> None:
                for row in rows:
                    sink.write(row_line(row) + "\n")
                    sink.flush()
                    done[row["key"]] = row
                    bar.update(1)

            try:
                if scheduler:
                    _run_dask(todo, cases, runner, scheduler, max_chunk, emit)
                elif pool is not None:
                    _run_pool(
                        pool, todo, cases, runner, getattr(pool, "_max_workers", 2), max_chunk, emit
                    )
                else:
                    n = workers or default_workers()
                    if n <= 1 or len(todo) <= 1:
                        for chunk in _chunks(todo, 1, max_chunk):
                            emit(run_chunk(chunk, cases, runner))
                    else:
                        ex = ProcessPoolExecutor(max_workers=n)
                        try:
                            _run_pool(ex, todo, cases, runner, n, max_chunk, emit)
                        except BaseException:
                            # Ctrl-C or a failure: drop the queued chunks instead of waiting for
                            # them; what finished is already on disk and a rerun resumes.
                            ex.shutdown(wait=False, cancel_futures=True)
                            raise
                        ex.shutdown(wait=True)
            finally:
                bar.close()
    return [_jsonable(done[s.key]) if s.key in done else None for s in specs]  # type: ignore[misc]


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="run",
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
        leave=False,
    )


def _run_pool(ex, todo, cases, runner, n, max_chunk, emit) -> None:
    futs = []
    for chunk in _chunks(todo, n, max_chunk):
        sub = {s.case_id: cases[s.case_id] for s in chunk}
        futs.append(ex.submit(run_chunk, chunk, sub, runner))
    for fut in as_completed(futs):
        emit(fut.result())


def _run_dask(todo, cases, runner, address, max_chunk, emit) -> None:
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
        # One copy of the cases per worker instead of one per task.
        [shared] = client.scatter([dict(cases)], broadcast=True, hash=False)
        futs = [
            client.submit(run_chunk, chunk, shared, runner, pure=False)
            for chunk in _chunks(todo, n, max_chunk)
        ]
        for fut in as_completed(futs):
            emit(fut.result())
    finally:
        client.close()
