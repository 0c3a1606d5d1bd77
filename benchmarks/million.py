"""A one-off measurement, not part of CI or ``crashviz bench``: the driver's peak memory and the
throughput of a 1,000,000-run sweep over the case library into the Parquet store.

    PYTHONPATH=. python benchmarks/million.py OUT_DIR [--variants N] [--workers N]

Prints one JSON object: runs, seconds, runs/s, the driver's peak RSS (``ru_maxrss`` of this
process; the pool workers are separate processes and not counted) and the summary's time. The
sweep varies the CMS and sensor parameters (no case variation), as a system assessment would;
32 cases x 3 systems x 10417 variants + the nominal runs = 1,000,128 runs. Rerunning into the same
OUT_DIR resumes.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

from crashviz.case import library_dir
from crashviz.study import run_study


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--variants", type=int, default=10417)
    ap.add_argument("--workers", type=int, default=None)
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
                    "ttc_threshold": {"min": 1.0, "max": 2.5},
                    "deceleration": {"min": 4.0, "max": 10.0},
                    "latency": {"min": 0.0, "max": 0.3},
                    "rays": {"min": 30, "max": 145},
                },
            }
        )
    )
    t0 = time.perf_counter()
    summary = run_study(
        [library_dir()], out, sweep=sweep, workers=a.workers, progress="line", poi_samples=100
    )
    dt = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "runs": summary["runs"],
                "failed_runs": summary["failed_runs"],
                "seconds": round(dt, 1),
                "runs_per_s": round(summary["runs"] / dt, 1),
                "driver_peak_rss_mib": round(peak_kib / 1024, 1),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
