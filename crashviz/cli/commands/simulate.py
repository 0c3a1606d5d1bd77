"""crashviz simulate CASE: forward-simulate one case with or without a CMS.

CASE is a case file (TOML or JSON) or the id of a case in the library (cases/<id>.toml).
--system baseline drives the case's own pre-crash motion; cms-1 / cms-2 equip vehicle 1 / 2 with
the collision mitigation system (ray sensor, TTC trigger, brake after latency and lag); fcw-1 /
fcw-2 with a forward collision warning (the driver brakes after a reaction time). The systems are
the registry's (crashviz/sim/systems/).

Settings, later ones winning: the defaults, the case's [simulation] table, --settings FILE (a
TOML or JSON file holding a [simulation] table, or the table's keys at top level), then the
flags. Keys and units are in docs/simulation.md. --contact auto (default) takes the first
impact's POI and contact plane from the case's recorded (manual) contact where the simulated
collision poses are the case's configuration and from the geometric rule elsewhere; rule
always the geometric rule; case the recorded contact, carried with the vehicles to a changed
configuration. impact.contact_source in the JSON says which applied.

Output: a short text summary, or with --json the result object
{"case", "system", "collision", "time", "impact", "impact_speeds", "impacts", "delta_v_total",
"events", "rest", ...}.
--trajectory FILE also writes the replay time series (.npz for numpy arrays, anything else
JSON; format in docs/simulation.md). --openscenario FILE writes the run as ASAM OpenSCENARIO 1.2
(one trajectory vertex per replay frame: pre-crash motion with the system's braking, collision
and run-out; plus FILE with suffix .xodr for the road lines), so it replays in esmini
(docs/openscenario.md). Bad input exits 2 naming the file and field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import msgspec

from crashviz.cli import flags
from crashviz.cli.commands import add_case_argument, kernels_for, load_case_file
from crashviz.cli.main import (
    UsageError,
    case_argument,
    input_file,
    output_file,
    write_error,
)
from crashviz.sim.systems import names as system_names

NAME = "simulate"
HELP = "forward-simulate a case: baseline or with a CMS in vehicle 1 or 2"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = (__doc__ or "").split("\n", 1)[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_case_argument(p)
    p.add_argument(
        "--system",
        default="baseline",
        choices=system_names(),
        help="baseline (the case's own motion) or a system and the vehicle carrying it: cms-1 / "
        "cms-2 the CMS, fcw-1 / fcw-2 the forward collision warning (default baseline)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--trajectory", metavar="FILE", help="write the replay time series (.npz or JSON)"
    )
    p.add_argument(
        "--openscenario",
        metavar="FILE",
        help="write the simulated run as OpenSCENARIO 1.2 (.xosc; road lines to FILE.xodr)",
    )
    p.add_argument("--settings", metavar="FILE", help="TOML/JSON file with a [simulation] table")
    # one flag per parameter, generated from the one schema (crashviz.core.params)
    flags.add_flags(p)


def _load_settings(path: str) -> dict[str, Any]:
    from crashviz.core.errors import InputError
    from crashviz.core.formats import read_table

    input_file(path, "--settings")
    try:
        obj = read_table(path, what="settings")
    except InputError as exc:
        raise UsageError(str(exc)) from None
    table = obj.get("simulation", obj)
    if not isinstance(table, dict):
        raise UsageError(f"{path}: simulation: must be a table")
    return table


def run(args: argparse.Namespace) -> int:
    from crashviz.sim.simulate import params_from_mapping, scenario, simulate_scenario

    path = case_argument(args.case)
    case = load_case_file(path)
    if args.trajectory:
        output_file(args.trajectory, "--trajectory")
    if args.openscenario:
        output_file(args.openscenario, "--openscenario")
        if Path(args.openscenario).suffix.lower() != ".xosc":
            raise UsageError(f"--openscenario {args.openscenario}: use a .xosc file name")
        road = Path(args.openscenario).with_suffix(".xodr")  # written beside it for road lines
        if road.is_dir():
            raise UsageError(f"--openscenario {args.openscenario}: {road} is a folder, not a file")
    try:
        params = params_from_mapping(case.simulation, where=f"{path}: simulation")
        if args.settings:
            params = params_from_mapping(
                _load_settings(args.settings), params, where=f"{args.settings}: simulation"
            )
        params = flags.flag_values(args, params)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    params = msgspec.structs.replace(params, record=bool(args.trajectory or args.openscenario))
    kernels_for("simulate")
    result = simulate_scenario(scenario(case), args.system, params)
    if args.trajectory:
        _write_trajectory(args.trajectory, result)
    if args.openscenario:
        _write_openscenario(args.openscenario, case, result)
    if args.json:
        print(json.dumps(finite_json(result.to_dict()), indent=2))
    else:
        _print_summary(result)
    return 0


def finite_json(obj):
    """JSON has no inf/NaN: write them as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj


def _write_trajectory(path: str, result) -> None:
    import numpy as np

    from crashviz.sim.simulate import trajectory_arrays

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
                    k: finite_json((np.round(v, 4) if v.dtype.kind == "f" else v).tolist())
                    for k, v in arrays.items()
                },
            }
            Path(path).write_text(json.dumps(doc, separators=(",", ":")))
    except OSError as exc:
        raise write_error(exc, "--trajectory", path) from None


def _write_openscenario(path: str, case, result) -> None:
    from crashviz.io.openscenario import export_run

    try:
        files = export_run(case, result, path)
    except OSError as exc:
        raise write_error(exc, "--openscenario", path) from None
    print(f"wrote {', '.join(str(f) for f in files)}", file=sys.stderr)


_SOURCE_TEXT = {
    "case": "case's recorded contact (the collision poses are the case's configuration)",
    "rule": "geometric rule at the collision configuration",
    "case (carried)": "case's recorded contact carried with the vehicles to the new configuration",
}


def _print_summary(r) -> None:
    from crashviz.core.units import ms_to_kmh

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
        f"  POI and contact plane from the {_SOURCE_TEXT.get(r.contact_source, r.contact_source)}"
        "\n"
    )
    for imp in r.secondary:
        who = "vehicles 1 and 2" if imp.kind == "vehicle" else f"vehicle {imp.vehicles[0] + 1}"
        what = "" if imp.obstacle is None else f" with obstacle {imp.obstacle}"
        dv = " / ".join(f"{ms_to_kmh(math.hypot(*d)):.1f}" for d in imp.delta_v)
        out.write(f"  secondary impact at t = {imp.t:.3f} s: {who}{what}, delta-v {dv} km/h\n")
    ro = r.runout
    if ro is not None and ro.persistent_contacts:
        dv = " / ".join(f"{ms_to_kmh(math.hypot(*d)):.1f}" for d in ro.persistent_delta_v)
        out.write(f"  persistent contact: {ro.persistent_contacts} impulses, delta-v {dv} km/h\n")
    if r.secondary or (ro is not None and ro.persistent_contacts):
        t1, t2 = r.delta_v_total()
        out.write(f"  total delta-v {ms_to_kmh(t1):.1f} / {ms_to_kmh(t2):.1f} km/h\n")
    at_rest = r.runout.at_rest if r.runout is not None else (True, True)
    for i, (x, y, h) in enumerate(r.rest):
        where = "rest" if at_rest[i] else "still moving at the run-out limit"
        how = f" (wheels {r.wheels[i].describe()})" if r.wheels is not None else ""
        out.write(
            f"  {where}, vehicle {i + 1}: x {x:.2f} m, y {y:.2f} m, heading "
            f"{math.degrees(h):.1f} deg{how}\n"
        )
