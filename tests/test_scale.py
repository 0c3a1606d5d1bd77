"""Sweeps at scale: the Parquet run store survives a SIGKILL of the study, and a sweep on a real
Dask cluster (a `dask scheduler` and two `dask worker` processes on 127.0.0.1) survives losing a
worker, with exactly the table the local pool produces."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.dataset as ds
import pytest
from test_study import tbone_case  # noqa: E402  (the study tests' synthetic cases)

from crashviz.analysis.study import build_summary, load_study_cases, summary_from_store
from crashviz.analysis.study.executor import execute
from crashviz.analysis.study.runs import make_specs, run_spec, run_specs
from crashviz.analysis.study.store import ParquetStore
from crashviz.analysis.study.sweep import NOMINAL, load_sweep, parse_sweep
from crashviz.case.schema import save_case  # noqa: E402
from crashviz.sim.simulate import warm_up

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cases")
    save_case(tbone_case("tb_geo"), d / "tb_geo.toml")
    save_case(tbone_case("tb_manual", manual=((0.5, -0.8), 0.0)), d / "tb_manual.toml")
    save_case(
        tbone_case("tb_full", v1=14.0, v2=11.0, offset=1.0, friction=1.2, family="tap"),
        d / "tb_full.toml",
    )
    return d


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def _stored(path: Path) -> list[dict]:
    parts = sorted(path.glob("part-*.parquet"))
    return ParquetStore(path).rows() if parts else []


def _count(path: Path) -> int:
    parts = [str(p) for p in sorted(path.glob("part-*.parquet"))]
    return ds.dataset(parts, format="parquet").count_rows() if parts else 0


@pytest.mark.slow
def test_sigkilled_study_resumes_on_the_parquet_store(case_dir, tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'mode = "random"\nsamples = 24\nseed = 5\n[parameters]\n'
        "ttc_threshold = {min = 1.0, max = 2.5}\nlatency = [0.0, 0.1, 0.2]\n"
        "speed_scale = {min = 0.9, max = 1.1}\n"
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "crashviz", "study", str(case_dir), "--out", str(out),
           "--sweep", str(sweep), "--workers", "2", "--poi-samples", "20",
           "--bootstrap", "50"]  # fmt: skip
    # parts every 0.05 s, so several land before the kill (the default is 2 s)
    env = {**_env(), "CRASHVIZ_STORE_FLUSH_SECONDS": "0.05"}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
    runs = out / "runs.parquet"
    total = (24 + 1) * 3 * 3 + 1  # variants x cases x systems + the manual case's sensitivity
    while proc.poll() is None:
        if runs.is_dir() and _count(runs) >= 30:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep finished before it could be killed; make it bigger"
    os.killpg(proc.pid, signal.SIGKILL)  # the study and its pool workers, no chance to clean up
    proc.wait()
    before = {r["key"]: r for r in _stored(runs)}
    assert len(list(runs.glob("part-*.parquet"))) >= 2
    assert 30 <= len(before) < total and not (out / "summary.json").exists()
    done = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "runs in" in done.stderr  # not a terminal: the one-line summary
    rows = ParquetStore(runs).rows()
    keys = [r["key"] for r in ds.dataset(str(runs), format="parquet").to_table(["key"]).to_pylist()]
    assert len(keys) == len(set(keys)) == total  # nothing lost, nothing duplicated
    after = {r["key"]: r for r in rows}

    def values(r: dict) -> dict:  # a column absent from the parts read then is null
        return {k: v for k, v in r.items() if v is not None}

    # finished runs were not redone: the rerun ran only the missing ones, and the stored rows
    # are unchanged; the finished study compacted its parts into one file
    todo = total - len(before)
    assert f"crashviz study: {todo} of {todo} runs in" in done.stderr
    assert all(values(after[k]) == values(v) for k, v in before.items())
    assert len(list(runs.glob("part-*.parquet"))) == 1
    assert not list(runs.glob(".*.tmp"))
    # the summary computed from the store equals the one computed from the rows in memory
    cases = load_study_cases([case_dir])
    variants = [NOMINAL, *load_sweep(sweep)]
    specs = make_specs(cases, variants)
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == total and len(s["sweep"]) == 24
    opts = {"poi_samples": 20, "bootstrap": 50}
    assert s == build_summary([after[x.key] for x in specs], cases, variants, **opts)
    again, _ = summary_from_store(ParquetStore(runs), specs, cases, variants, **opts)
    assert json.loads(json.dumps(again)) == s


def _scheduler_address(path: Path, timeout: float = 60.0) -> str:
    """The address of the dask scheduler that writes ``path`` (``--scheduler-file``). It binds
    port 0, so the kernel picks a free port: test processes running side by side (pytest-xdist)
    never race for one."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            return json.loads(path.read_text())["address"]
        except (OSError, ValueError, KeyError):  # not written yet, or half written
            time.sleep(0.05)
    raise TimeoutError(f"the dask scheduler wrote no address to {path}")


@pytest.mark.slow
def test_dask_sweep_survives_a_killed_worker(case_dir, tmp_path):
    from distributed import Client

    cases = load_study_cases([case_dir])
    by = {c.id: c for c in cases}
    variants = [NOMINAL, *parse_sweep({"mode": "random", "samples": 30, "seed": 2, "parameters": {
        "ttc_threshold": {"min": 1.0, "max": 2.5}, "deceleration": {"min": 4.0, "max": 10.0},
        "speed_scale": {"min": 0.9, "max": 1.1}}})]  # fmt: skip
    specs = make_specs(cases, variants)
    local = execute(specs, by, tmp_path / "local.parquet", runner=run_spec, batch=run_specs,
                    workers=2, progress=False)  # fmt: skip
    assert local is not None and all(r is not None and r["error"] is None for r in local)

    env = _env()
    procs: list[subprocess.Popen] = []
    log = tmp_path / "dask.log"
    sink = open(log, "w")  # noqa: SIM115 - closed in finally
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
             "--port", "0", "--scheduler-file", str(tmp_path / "scheduler.json"),
             "--no-dashboard"],
            env=env, stdout=sink, stderr=sink, start_new_session=True))  # fmt: skip
        addr = _scheduler_address(tmp_path / "scheduler.json")
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", addr, "--nthreads", "1",
                 "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard", "--no-nanny"],
                env=env, stdout=sink, stderr=sink, start_new_session=True))  # fmt: skip
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
            # compile the kernels on both workers before the sweep (numba's first use)
            c.run(warm_up)
            workers = sorted(c.scheduler_info()["workers"])
            victim_pid = c.run(os.getpid, workers=[workers[0]])[workers[0]]
        assert victim_pid in {p.pid for p in procs[1:]}

        out = tmp_path / "dask.parquet"
        runner = subprocess.Popen(
            [sys.executable, "-c", _DRIVER, str(case_dir), str(out), addr],
            env={**env, "CRASHVIZ_STORE_FLUSH_SECONDS": "0.05"}, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)  # fmt: skip
        # kill one worker process once the sweep has results on disk, mid-sweep
        while runner.poll() is None:
            if out.is_dir() and _count(out) >= 20:
                break
            time.sleep(0.01)
        assert runner.poll() is None, "the sweep finished before a worker could be killed"
        os.kill(victim_pid, signal.SIGKILL)
        stdout, stderr = runner.communicate(timeout=300)
        assert runner.returncode == 0, stderr
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        sink.close()
    assert next(p for p in procs if p.pid == victim_pid).returncode == -signal.SIGKILL
    dask_rows = ParquetStore(out).rows()
    keys = [r["key"] for r in ds.dataset(str(out), format="parquet").to_table(["key"]).to_pylist()]
    assert len(keys) == len(set(keys)) == len(specs)  # nothing lost, nothing written twice
    got = {r["key"]: r for r in dask_rows}
    assert [got[s.key] for s in specs] == local  # the same table, value for value


_DRIVER = """
import sys
from crashviz.analysis.study import load_study_cases
from crashviz.analysis.study.executor import execute
from crashviz.analysis.study.runs import make_specs, run_spec, run_specs
from crashviz.analysis.study.sweep import NOMINAL, parse_sweep
cases = load_study_cases([sys.argv[1]])
variants = [NOMINAL, *parse_sweep({"mode": "random", "samples": 30, "seed": 2, "parameters": {
    "ttc_threshold": {"min": 1.0, "max": 2.5}, "deceleration": {"min": 4.0, "max": 10.0},
    "speed_scale": {"min": 0.9, "max": 1.1}}})]
execute(make_specs(cases, variants), {c.id: c for c in cases}, sys.argv[2], runner=run_spec,
        batch=run_specs, scheduler=sys.argv[3], progress=False, collect=False)
"""


def _rows(n: int, start: int = 0, extra: bool = False) -> list[dict]:
    out = []
    for i in range(start, start + n):
        r = {"key": f"k{i:06d}", "variant": f"v{i % 7}", "dv": 0.5 * i, "hit": i % 2 == 0}
        if extra:
            r["p_latency"] = 0.01 * i  # a column only some parts have
        out.append(r)
    return out


def test_compaction_keeps_every_row_in_order_in_few_files(tmp_path):
    path = tmp_path / "runs.parquet"
    store = ParquetStore(path, flush_rows=100, flush_seconds=1e9)
    store.open()
    for start in range(0, 950, 100):  # a part per append of 100 rows or more
        store.append(_rows(min(100, 950 - start), start))
    store.append(_rows(430, 950, extra=True))
    store.append(_rows(5, 100))  # keys written twice (a resumed run): the first one wins
    store.close()
    assert len(store.parts()) == 11
    before = store.rows()
    assert store.compact(rows_per_file=500) == 3  # 1385 rows
    names = sorted(p.name for p in path.iterdir())
    assert len(names) == 3 and all(n.startswith("part-c") for n in names)
    after = ParquetStore(path).rows()
    assert after == before
    assert [r["key"] for r in after] == [f"k{i:06d}" for i in range(1380)]
    assert after[0]["p_latency"] is None and after[1000]["p_latency"] == 10.0
    assert ParquetStore(path).compact() == 1  # compacting again merges the three into one
    assert ParquetStore(path).rows() == before


def test_compaction_killed_before_the_old_parts_go_reads_the_same(tmp_path, monkeypatch):
    """Killed between writing the new files and deleting the old parts: both are there, the
    store reads the same rows, and the next compaction cleans up."""
    path = tmp_path / "runs.parquet"
    store = ParquetStore(path, flush_rows=100, flush_seconds=1e9)
    store.open()
    for start in range(0, 450, 150):
        store.append(_rows(150, start))
    store.close()
    assert len(store.parts()) == 3
    before = store.rows()
    real_unlink = Path.unlink

    def die(self, missing_ok=False):
        if self.name.startswith("part-") and not self.name.startswith("part-c"):
            raise KeyboardInterrupt  # the kill, at the first old part
        return real_unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", die)
    with pytest.raises(KeyboardInterrupt):
        store.compact(rows_per_file=1000)
    monkeypatch.setattr(Path, "unlink", real_unlink)
    assert ParquetStore(path).rows() == before
    assert ParquetStore(path).compact() == 1
    assert ParquetStore(path).rows() == before
    assert not list(path.glob(".*.tmp"))
