"""``crashviz simulate CASE``: forward-simulate one case with or without a CMS.

CASE is a case file (TOML or JSON) or the id of a case in the library (``cases/<id>.toml``).
``--system baseline`` drives the case's own pre-crash motion; ``cms-1`` / ``cms-2`` equip vehicle
1 / 2 with the collision mitigation system (ray sensor, TTC trigger, brake after latency and lag).

Settings, later ones winning: the defaults, the case's ``[simulation]`` table, ``--settings FILE``
(a TOML or JSON file holding a ``[simulation]`` table, or the table's keys at top level), then
the flags. Keys and units are in docs/simulation.md.

Output: a short text summary, or with ``--json`` the result object
``{"case", "system", "collision", "time", "impact", "impact_speeds", "events", "rest", ...}``.
``--trajectory FILE`` also writes the replay time series (``.npz`` for numpy arrays, anything
else JSON; format in docs/simulation.md). Bad input exits 2 naming the file and field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from crashviz.cli import UsageError

NAME = "simulate"
HELP = "forward-simulate a case: baseline or with a CMS in vehicle 1 or 2"
DESCRIPTION = (__doc__ or "").split("\n", 1)[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", metavar="CASE", help="case file (.toml/.json) or library case id")
    p.add_argument("--system", default="baseline", choices=("baseline", "cms-1", "cms-2"))
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--trajectory", metavar="FILE", help="write the replay time series (.npz or JSON)"
    )
    p.add_argument("--settings", metavar="FILE", help="TOML/JSON file with a [simulation] table")
    g = p.add_argument_group("simulation")
    g.add_argument("--dt", type=float, help="frame period [s] (default 0.01)")
    g.add_argument("--horizon", type=float, help="end time on the case axis [s]")
    g.add_argument(
        "--extra-time", type=float, help="default horizon = case collision + this [s] (3)"
    )
    g.add_argument("--runout-limit", type=float, help="longest post-crash run-out [s] (10)")
    g = p.add_argument_group("CMS")
    g.add_argument("--ttc-threshold", type=float, help="trigger when TTC < this [s] (1.8)")
    g.add_argument("--deceleration", type=float, help="full brake deceleration [m/s^2] (8)")
    g.add_argument("--latency", type=float, help="trigger to brake start [s] (0.1)")
    g.add_argument("--lag", type=float, help="brake build-up time [s] (0.26)")
    g = p.add_argument_group("sensor")
    g.add_argument("--rays", type=int, help="number of rays (145)")
    g.add_argument("--opening-deg", type=float, help="horizontal opening angle [deg] (145)")
    g.add_argument("--range", type=float, help="sensor range [m] (150)")
    g.add_argument("--mount", type=float, nargs=2, metavar=("X", "Y"),
                   help="mount point in the vehicle frame [m] (default: front centre)")  # fmt: skip
    g.add_argument("--yaw-deg", type=float, help="boresight relative to the heading [deg] (0)")


def _load_settings(path: str) -> dict[str, Any]:
    from crashviz.errors import InputError
    from crashviz.formats import read_table

    try:
        obj = read_table(path, what="settings")
    except InputError as exc:
        raise UsageError(str(exc)) from None
    table = obj.get("simulation", obj)
    if not isinstance(table, dict):
        raise UsageError(f"{path}: simulation: must be a table")
    return table


def _resolve_case(arg: str):
    from crashviz.case import library_dir
    from crashviz.casetools import CaseError, load_case

    p = Path(arg)
    if not p.exists() and p.suffix == "":
        for ext in (".toml", ".json"):
            cand = library_dir() / f"{arg}{ext}"
            if cand.exists():
                p = cand
                break
    if not p.exists():
        raise UsageError(f"{arg}: no such case file or library case id")
    try:
        return load_case(p), str(p)
    except CaseError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from crashviz.simulate import params_from_mapping, scenario, simulate_scenario
    from crashviz.units import rad

    case, where = _resolve_case(args.case)
    try:
        params = params_from_mapping(case.simulation, where=f"{where}: simulation")
        if args.settings:
            params = params_from_mapping(
                _load_settings(args.settings), params, where=f"{args.settings}: simulation"
            )
        top = {k: getattr(args, k) for k in ("dt", "horizon", "extra_time", "runout_limit")}
        cms = {k: getattr(args, k) for k in ("ttc_threshold", "deceleration", "latency", "lag")}
        sen: dict[str, Any] = {}
        if args.rays is not None:
            sen["rays"] = args.rays
        if args.opening_deg is not None:
            sen["opening"] = rad(args.opening_deg)
        if args.range is not None:
            sen["range"] = args.range
        if args.mount is not None:
            sen["mount"] = (args.mount[0], args.mount[1])
        if args.yaw_deg is not None:
            sen["yaw"] = rad(args.yaw_deg)
        for k, v in {**top, **cms}.items():
            if v is not None and not math.isfinite(v):
                raise ValueError(f"--{k.replace('_', '-')}: must be finite")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        params = replace(
            params,
            cms=replace(params.cms, **{k: v for k, v in cms.items() if v is not None}),
            sensor=replace(params.sensor, **sen),
            record=bool(args.trajectory),
            **{k: v for k, v in top.items() if v is not None},
        )
    except ValueError as exc:
        # the value objects name their fields (simulation.dt, cms.lag, sensor.rays): name the flag
        msg = str(exc)
        field = msg.split(":", 1)[0].rsplit(".", 1)[-1]
        flag = {"opening": "opening-deg", "yaw": "yaw-deg"}.get(field, field.replace("_", "-"))
        raise UsageError(f"--{flag}:{msg.split(':', 1)[1]}") from None
    result = simulate_scenario(scenario(case), args.system, params)
    if args.trajectory:
        _write_trajectory(args.trajectory, result)
    if args.json:
        print(json.dumps(_finite(result.to_dict()), indent=2))
    else:
        _print_summary(result)
    return 0


def _finite(obj):
    """JSON has no inf/NaN: write them as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _write_trajectory(path: str, result) -> None:
    import numpy as np

    from crashviz.simulate import trajectory_arrays

    arrays = trajectory_arrays(result)
    try:
        if path.endswith(".npz"):
            np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
        else:
            doc = {
                "format": "crashviz-trajectory",
                "version": 1,
                "case": result.case,
                "system": result.system,
                "events": [e.to_dict() for e in result.events],
                # 0.1 mm / 0.1 ms / 1e-4 rad resolution keeps the file small enough to replay
                **{
                    k: _finite((np.round(v, 4) if v.dtype.kind == "f" else v).tolist())
                    for k, v in arrays.items()
                },
            }
            Path(path).write_text(json.dumps(doc, separators=(",", ":")))
    except OSError as exc:
        raise UsageError(f"{path}: cannot write ({exc.strerror})") from None


def _print_summary(r) -> None:
    from crashviz.units import ms_to_kmh

    out = sys.stdout
    out.write(f"{r.case}  system {r.system}\n")
    for e in r.events:
        who = f"vehicle {e.vehicle}" if e.vehicle else "both"
        out.write(f"  t = {e.t:7.3f} s  {e.kind:<12} {who}\n")
    if not r.collision:
        out.write(f"  no collision until t = {r.horizon:.2f} s: avoided\n")
        return
    if r.impact is None:
        out.write(f"  contact at t = {r.time:.3f} s but no overlap after the penetration time\n")
        return
    v1, v2 = r.impact_speeds
    dv1, dv2 = r.impact.delta_v_abs
    kind = "sliding" if r.impact.sliding else "full"
    out.write(
        f"  collision at t = {r.time:.3f} s ({kind} impact)\n"
        f"  impact speeds {ms_to_kmh(v1):.1f} / {ms_to_kmh(v2):.1f} km/h, "
        f"delta-v {ms_to_kmh(dv1):.1f} / {ms_to_kmh(dv2):.1f} km/h\n"
    )
    for i, (x, y, h) in enumerate(r.rest):
        out.write(
            f"  rest vehicle {i + 1}: x {x:.2f} m, y {y:.2f} m, heading {math.degrees(h):.1f} deg\n"
        )
