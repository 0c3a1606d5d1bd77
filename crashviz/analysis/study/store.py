"""Run stores: where a study streams its rows as runs finish, and reads them back.

* :class:`ParquetStore` (the default, ``runs.parquet/``): a folder of Parquet part files, one row
  group each. Rows are buffered and written as one part when the buffer holds ``flush_rows`` rows
  or ``flush_seconds`` have passed since the last part; a part is written to a temporary name,
  fsynced and renamed, so a part is either complete or absent. A killed study therefore loses at
  most the rows of its buffer (those runs are redone on restart), never a finished part, and
  never leaves half a part behind (a left-over temporary file is deleted on open). Reading uses
  ``pyarrow.dataset`` over the folder with column projection and filters (by variant, by key),
  so the summary reads one block of variants at a time and never the whole table.
* :class:`JsonlStore` (``runs.jsonl``, on request): one JSON line per row, written and flushed
  per batch of rows, for small studies and for tools that want text
  (:func:`crashviz.analysis.study.executor.read_rows` describes its repair rule).

Why pyarrow's dataset API: pyarrow is the Parquet writer anyway, and its scanner streams record
batches with projection and predicate push-down (row-group statistics skip parts whose variant
range is outside the block asked for). DuckDB and polars would add a second engine for the same
scans, and neither is installed here.

Column types of a part are inferred from the row values (bool, int64, float64, string; a column
whose values are all None in a part is a null column there, a text one for the key columns);
the dataset schema is the union of the parts' schemas, so a column that only some runs have
(sensitivity columns, ``p_<name>``) is null elsewhere.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from crashviz.core.errors import InputError

Row = dict[str, Any]


class StudyError(InputError):
    """A study input or output file is unusable (message names the file)."""


def jsonable(x: Any) -> Any:
    """Row value -> JSON value; NaN and inf become null (JSON has no NaN)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if hasattr(x, "item") and callable(x.item):  # numpy scalar
        return jsonable(x.item())
    return x


def row_line(row: Mapping[str, Any]) -> str:
    """One JSON-lines record (no newline) of a row."""
    return json.dumps(jsonable(dict(row)), separators=(",", ":"), allow_nan=False)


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


def current_umask() -> int:
    """The process's umask, from Linux's ``status`` file of the process (procfs) where there is one; elsewhere by
    setting it and setting it back, which races with threads creating files meanwhile."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str | bytes) -> None:
    """Write a file so readers see either the old or the complete new content.

    The file gets the mode any newly created file gets, ``0o666`` less the umask:
    :func:`tempfile.mkstemp` creates the temporary file ``0o600`` (private, for a temporary),
    and ``os.replace`` would carry that mode over to the result. A failure names ``path``, not
    the temporary file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)  # a failure here names the folder
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~current_umask())
            f.write(text.encode() if isinstance(text, str) else text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise


FLUSH_ROWS = 4096
"""Rows per Parquet part (at most; a part is also written every ``FLUSH_SECONDS``)."""
FLUSH_SECONDS = 2.0
"""Longest time rows wait in the buffer: what a kill can cost, in run time (the environment
variable ``CRASHVIZ_STORE_FLUSH_SECONDS`` overrides it, for tests that kill a study)."""


COMPACT_ROWS = 262_144
"""Rows per file after :meth:`ParquetStore.compact` (a million-run store is 4 files)."""
COMPACT_GROUP_ROWS = 65_536
"""Rows per row group in a compacted file (what a filtered scan reads or skips at once)."""
_TEXT = ("key", "variant", "case_id", "family", "system", "error")


def _kind(values: Iterable[Any]) -> str | None:
    kinds = set()
    for v in values:
        if v is None:
            continue
        if isinstance(v, bool):
            kinds.add("bool")
        elif isinstance(v, int):
            kinds.add("int64")
        elif isinstance(v, float):
            kinds.add("float64")
        else:
            kinds.add("string")
    if not kinds:
        return None
    if len(kinds) == 1:
        return kinds.pop()
    if kinds <= {"int64", "float64"}:
        return "float64"
    return "string"


class ParquetStore:
    """The Parquet run store in folder ``path`` (see the module docstring)."""

    suffix = ".parquet"

    def __init__(
        self,
        path: str | Path,
        *,
        flush_rows: int = FLUSH_ROWS,
        flush_seconds: float | None = None,
    ):
        self.path = Path(path)
        self.flush_rows = int(flush_rows)
        if flush_seconds is None:
            flush_seconds = float(os.environ.get("CRASHVIZ_STORE_FLUSH_SECONDS", FLUSH_SECONDS))
        self.flush_seconds = float(flush_seconds)
        self._buf: list[Row] = []
        self._last = time.monotonic()
        self._session = f"{time.time_ns():x}-{os.getpid()}"
        self._parts = 0

    # -- writing -------------------------------------------------------------------------------

    def open(self) -> None:
        """Create the folder and remove temporary files a killed writer left behind."""
        if self.path.exists() and not self.path.is_dir():
            raise StudyError(f"{self.path}: must be a folder of Parquet parts")
        self.path.mkdir(parents=True, exist_ok=True)
        for tmp in self.path.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)

    def append(self, rows: Iterable[Row]) -> None:
        self._buf.extend(rows)
        if len(self._buf) >= self.flush_rows or (
            self._buf and time.monotonic() - self._last >= self.flush_seconds
        ):
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one part (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self._last = time.monotonic()
        if not self._buf:
            return
        rows, self._buf = self._buf, []
        cols: dict[str, list[Any]] = {}
        for r in rows:
            for k in r:
                cols.setdefault(k, [])
        fields, arrays = [], []
        for name in cols:
            values = [r.get(name) for r in rows]
            kind = _kind(values)
            if kind is None:  # all None here: a null column, typed by the parts that have values
                kind = "string" if name in _TEXT else "null"
            if kind == "string":
                values = [None if v is None else str(v) for v in values]
            elif kind == "float64":
                values = [None if v is None else float(v) for v in values]
            fields.append(pa.field(name, getattr(pa, {"bool": "bool_"}.get(kind, kind))()))
            arrays.append(pa.array(values, type=fields[-1].type))
        table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
        name = f"part-{self._session}-{self._parts:05d}.parquet"
        self._parts += 1
        tmp = self.path / f".{name}.tmp"
        with open(tmp, "wb") as f:
            pq.write_table(table, f, row_group_size=len(rows))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path / name)
        dfd = os.open(self.path, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)

    def close(self) -> None:
        self.flush()

    def compact(self, rows_per_file: int = COMPACT_ROWS) -> int:
        """Rewrite the parts as few files of ``rows_per_file`` rows (row groups of
        :data:`COMPACT_GROUP_ROWS`), in part order, under the unified schema; returns the number
        of files now. A study writes a part every few seconds, so a long one leaves hundreds,
        and opening the store reads every part's schema; compacted, a million-run store opens
        in a fraction of a second.

        Crash-safe like the parts: each new file is written to a temporary name, fsynced and
        renamed, and the old parts are deleted only after every new file is in place. A kill in
        between leaves old and new files side by side: the same rows twice, which readers take
        once (the first occurrence of a key wins, and the rows are equal)."""
        import pyarrow.dataset as ds
        import pyarrow.parquet as pq

        self.flush()
        parts = self.parts()
        if len(parts) <= 1:
            return len(parts)
        d = self.dataset()
        assert d is not None
        schema = d.schema
        session = f"c{time.time_ns():x}-{os.getpid()}"
        written: list[Path] = []
        writer = None
        tmp: Path | None = None
        in_file = 0

        def finish() -> None:
            nonlocal writer, tmp
            if writer is None or tmp is None:
                return
            writer.close()
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            final = self.path / tmp.name[1:-4]  # ".part-....parquet.tmp" -> "part-....parquet"
            os.replace(tmp, final)
            written.append(final)
            writer, tmp = None, None

        try:
            for part in parts:  # in part order, so the first occurrence of a key stays first
                table = ds.dataset([str(part)], schema=schema, format="parquet").to_table()
                start = 0
                while start < table.num_rows:
                    if writer is None:
                        tmp = self.path / f".part-{session}-{len(written):05d}.parquet.tmp"
                        writer = pq.ParquetWriter(tmp, schema)
                        in_file = 0
                    take = min(table.num_rows - start, rows_per_file - in_file)
                    writer.write_table(table.slice(start, take), row_group_size=COMPACT_GROUP_ROWS)
                    start += take
                    in_file += take
                    if in_file >= rows_per_file:
                        finish()
            finish()
        except BaseException:
            if writer is not None:
                writer.close()
            if tmp is not None:
                tmp.unlink(missing_ok=True)
            raise
        dfd = os.open(self.path, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
        for part in parts:
            part.unlink(missing_ok=True)
        return len(written)

    # -- reading -------------------------------------------------------------------------------

    def parts(self) -> list[Path]:
        return sorted(self.path.glob("part-*.parquet")) if self.path.is_dir() else []

    def dataset(self):
        """The parts as one ``pyarrow.dataset.Dataset`` (schemas unified), or None if empty."""
        import pyarrow as pa
        import pyarrow.dataset as ds
        import pyarrow.parquet as pq

        parts = self.parts()
        if not parts:
            return None
        schema = pa.unify_schemas([pq.read_schema(p) for p in parts], promote_options="permissive")
        return ds.dataset([str(p) for p in parts], schema=schema, format="parquet")

    def columns(self) -> list[str]:
        d = self.dataset()
        return [] if d is None else list(d.schema.names)

    def batches(
        self, columns: Sequence[str] | None = None, where: Any = None, batch_size: int = 65536
    ) -> Iterator[Any]:
        """``pyarrow.RecordBatch`` es of the store (``columns`` projected, filter ``where``)."""
        d = self.dataset()
        if d is None:
            return
        cols = None if columns is None else [c for c in columns if c in d.schema.names]
        yield from d.to_batches(columns=cols, filter=where, batch_size=batch_size)

    def keys(self) -> set[str]:
        """Keys of every stored row."""
        out: set[str] = set()
        for b in self.batches(["key"]):
            out.update(b.column(0).to_pylist())
        return out

    def rows(self, where: Any = None, columns: Sequence[str] | None = None) -> list[Row]:
        """Rows matching ``where`` as dicts (first occurrence of a key wins; null -> None)."""
        out: dict[str, Row] = {}
        for b in self.batches(columns, where):
            for r in b.to_pylist():
                out.setdefault(r["key"], r)
        return list(out.values())


class JsonlStore:
    """The JSON-lines run store ``path`` (one row per line)."""

    suffix = ".jsonl"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._sink: Any = None

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        read_rows(self.path, repair=True)  # cut a line a kill left half-written
        self._sink = open(self.path, "a", encoding="utf-8")

    def append(self, rows: Iterable[Row]) -> None:
        self._sink.write("".join(row_line(r) + "\n" for r in rows))
        self._sink.flush()

    def close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None

    def keys(self) -> set[str]:
        return set(read_rows(self.path))

    def rows(self, where: Any = None, columns: Sequence[str] | None = None) -> list[Row]:
        if where is not None:
            raise ValueError("JsonlStore.rows: no filters (read everything)")
        return list(read_rows(self.path).values())


Store = ParquetStore | JsonlStore


def present_flags(store: Store, index: Mapping[str, int]) -> bytearray:
    """One byte per key of ``index`` (key -> position): 1 where the store holds a row of that
    key. Reads the stored keys batch by batch and keeps none of them (a million stored keys
    would otherwise be a million strings in memory next to the run specs' own)."""
    flags = bytearray(len(index))
    if isinstance(store, ParquetStore):
        for b in store.batches(["key"]):
            for k in b.column(0).to_pylist():
                i = index.get(k)
                if i is not None:
                    flags[i] = 1
    else:
        for k in store.keys():
            i = index.get(k)
            if i is not None:
                flags[i] = 1
    return flags


def open_store(path: str | Path, **options: Any) -> Store:
    """The store for ``path`` by its suffix: ``.parquet`` (a folder) or ``.jsonl``."""
    p = Path(path)
    if p.suffix == ".parquet":
        return ParquetStore(p, **options)
    if p.suffix == ".jsonl":
        return JsonlStore(p)
    raise StudyError(f"{p}: unknown run store (use a .parquet folder or a .jsonl file)")


def rows_by_key(store: Store, keys: Iterable[str]) -> dict[str, Row]:
    """Stored rows of ``keys`` (for small studies: everything asked for is loaded)."""
    wanted = list(dict.fromkeys(keys))
    if isinstance(store, JsonlStore):
        have = read_rows(store.path)
        return {k: have[k] for k in wanted if k in have}
    import pyarrow as pa
    import pyarrow.dataset as ds

    where = ds.field("key").isin(pa.array(wanted, type=pa.string()))
    return {r["key"]: r for r in store.rows(where)}


def write_jsonl(path: Path, rows: Iterable[Mapping[str, Any]]) -> None:
    """A run table as JSON lines (atomically)."""
    write_atomic(path, "".join(row_line(r) + "\n" for r in rows))
