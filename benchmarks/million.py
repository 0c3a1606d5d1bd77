"""A one-off measurement, not part of CI or ``crashviz bench``: a one-million-run speed-varied
sweep over the case library into the Parquet store, measured to the end.

    PYTHONPATH=. python benchmarks/million.py OUT_DIR [--variants N] [--workers N]
                                              [--kill-after S]

The sweep varies the initial speeds (``speed_scale`` 0.8-1.2, so every variant drives its own
motion) together with the CMS and sensor parameters, as an effectivity study's sensitivity sweep
would. 32 cases x 3 systems x (10417 variants + the nominal) + the sensitivity runs is
1,000,128 runs or a little more.

``crashviz study`` runs in a child process, as a user runs it. After ``--kill-after`` seconds
(default 120) the whole process group gets SIGKILL, with no chance to clean up. Then the same
command runs again and resumes to the end. Prints one JSON object:
- the rows stored before the kill, and what the rerun ran;
- each phase's wall time and runs/s;
- the driver's peak memory (``VmHWM`` of the study process, polled from /proc: the pool
  workers are separate processes and not counted);
- the Parquet files after the kill and after the final compaction;
- how long the compacted store takes to open (``ParquetStore.dataset()``) and to list its
  keys, in this process;
- the summary's run counts.
Rerunning into the same OUT_DIR resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from crashviz.analysis.study.store import ParquetStore


def _hwm_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _run(cmd: list[str], kill_after: float | None) -> dict[str, float | bool | None]:
    """Run the study; poll the driver's peak RSS; SIGKILL its group after ``kill_after`` s."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL)
    peak = 0.0
    killed = False
    while proc.poll() is None:
        hwm = _hwm_mib(proc.pid)
        if hwm is not None:
            peak = max(peak, hwm)
        if kill_after is not None and time.perf_counter() - t0 >= kill_after:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            killed = True
            break
        time.sleep(0.5)
    return {
        "seconds": round(time.perf_counter() - t0, 1),
        "driver_peak_rss_mib": round(peak, 1),
        "killed": killed,
        "returncode": proc.returncode,
    }


def _count(runs: Path) -> int:
    d = ParquetStore(runs).dataset()
    return 0 if d is None else d.count_rows()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--variants", type=int, default=10417)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--kill-after", type=float, default=120.0)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = out / "sweep.json"
    sweep.write_text(
        json.dumps(
            {
                "mode": "random",
                "samples": a.variants,
                "seed": 7,
                "parameters": {
                    "speed_scale": {"min": 0.8, "max": 1.2},
                    "ttc_threshold": {"min": 1.0, "max": 2.5},
                    "deceleration": {"min": 4.0, "max": 10.0},
                    "latency": {"min": 0.0, "max": 0.3},
                },
            }
        )
    )
    cmd = [sys.executable, "-m", "crashviz", "study", "--library", "--out", str(out / "study"),
           "--sweep", str(sweep), "--poi-samples", "100"]  # fmt: skip
    if a.workers:
        cmd += ["--workers", str(a.workers)]
    runs = out / "study" / "runs.parquet"
    result: dict[str, object] = {"command": " ".join(cmd[1:])}
    have = _count(runs) if runs.is_dir() else 0
    if have == 0 and a.kill_after > 0:
        first = _run(cmd, a.kill_after)
        result["before_kill"] = {**first, "rows_stored": _count(runs)}
    parts_before = len(ParquetStore(runs).parts())
    second = _run(cmd, None)
    if second["returncode"] != 0:
        print(json.dumps({**result, "resume": second}), file=sys.stderr)
        return 1
    summary = json.loads((out / "study" / "summary.json").read_text())
    stored_before = result.get("before_kill", {}).get("rows_stored", have)  # type: ignore[union-attr]
    ran = summary["runs"] - int(stored_before)
    result["resume"] = {
        **second,
        "runs": ran,
        "runs_per_s": round(ran / float(second["seconds"]), 1),
    }
    t0 = time.perf_counter()
    store = ParquetStore(runs)
    dataset = store.dataset()
    open_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    keys = store.keys()
    keys_s = time.perf_counter() - t0
    result["store"] = {
        "files_after_kill": parts_before,
        "files": len(store.parts()),
        "rows": 0 if dataset is None else dataset.count_rows(),
        "distinct_keys": len(keys),
        "open_s": round(open_s, 3),
        "keys_s": round(keys_s, 2),
    }
    result["summary"] = {"runs": summary["runs"], "failed_runs": summary["failed_runs"]}
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
