"""crashviz fit CASE: find the impact speeds (or other quantities) whose post-crash run-out ends
in the rest positions recorded at the scene.

CASE is a case file (TOML or JSON) or the id of a case in the library. The recorded rest poses
are the case's own ([[collision.vehicles]] rest = {position = [x, y], heading = rad}) or those of
--rest FILE, a JSON list with one entry per vehicle, null for a vehicle without one:

    [{"position": [x, y], "heading": rad}, null]

--vary names what the fit changes (default speed1,speed2): speed1, speed2 (pre-impact CoG
speeds, directions kept), poi (both coordinates), plane (contact-plane angle), restitution,
friction. --start sets initial values in SI units (m/s, m, rad), e.g.
--start speed1=14.5,speed2=11,poi=-2.5:-1.6 (poi as x:y); the default is the case's own.

The fit minimises the squared rest-position errors in metres (dx, dy per vehicle, and the
heading error times half the vehicle length) by least squares over the whole post-crash phase
(impact, run-out on four tyres, secondary impacts), from the start and the points of a box
around it, then refines the best; docs/simulation.md, "Fit to rest positions". --contact
chooses the first impact's POI and plane as crashviz simulate does (auto: the case's recorded
ones at the case's configuration, else the geometric rule; case; rule).

The fit has converged when every recorded vehicle's rest is within 0.1 m and 1 deg. Each fitted
value gets a standard deviation from the measurement error of the rest poses (--sigma-position,
--sigma-heading; default 0.2 m per coordinate and 2 deg), and values the rest poses cannot
determine are flagged as not identifiable.

Output: a table of start and fitted values with their standard deviations, the rest error per
vehicle and whether the fit converged, or with --json the object {"case", "vary", "start",
"fitted", "rest", "rest_error_m", "rest_error_deg", "converged", "evaluations", "tolerance",
"optimizer_status", "optimizer_message", "starts", "uncertainty", "measurement_error",
"identifiable", "condition_number", "identifiability_note", "contact", "impact"}. Bad input
exits 2 with one line naming the file and field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from crashviz.cli.commands import add_case_argument, kernels_for, load_case_file
from crashviz.cli.main import UsageError, case_argument, input_file

NAME = "fit"
HELP = "fit impact speeds (and more) to the recorded rest positions by least squares"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = (__doc__ or "").split("\n", 2)[2]

KNOWN = ("speed1", "speed2", "poi", "plane", "restitution", "friction")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_case_argument(p)
    p.add_argument(
        "--rest",
        metavar="FILE",
        help='JSON list of the recorded rest poses [{"position": [x, y], "heading": h}, ...] '
        "(overrides the case's)",
    )
    p.add_argument(
        "--vary",
        default="speed1,speed2",
        metavar="NAMES",
        help="comma-separated quantities to fit: speed1, speed2, poi, plane, restitution, "
        "friction (default speed1,speed2)",
    )
    p.add_argument(
        "--start",
        default="",
        metavar="NAME=VALUE,...",
        help="initial values in SI units, poi as x:y (default: the case's own)",
    )
    p.add_argument(
        "--contact",
        choices=("auto", "case", "rule"),
        default=None,
        help="POI and contact plane of the first impact: auto (the case's recorded ones at the "
        "case's configuration, the geometric rule elsewhere), case or rule (default: the "
        "case's [simulation] contact, else auto)",
    )
    p.add_argument(
        "--sigma-position",
        type=float,
        default=0.2,
        metavar="M",
        help="measurement error of a recorded rest coordinate [m] (default 0.2)",
    )
    p.add_argument(
        "--sigma-heading",
        type=float,
        default=2.0,
        metavar="DEG",
        help="measurement error of a recorded rest heading [deg] (default 2)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def parse_vary(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError("--vary: name at least one quantity")
    for n in names:
        if n not in KNOWN:
            raise UsageError(f"--vary {n}: unknown quantity (known: {', '.join(KNOWN)})")
    if len(set(names)) != len(names):
        raise UsageError(f"--vary {text}: a quantity is named twice")
    return names


def _number(text: str, where: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise UsageError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise UsageError(f"{where}: must be finite")
    return x


def parse_start(text: str, vary: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        name, eq, value = (a.strip() for a in item.partition("="))
        where = f"--start {name}"
        if not eq or not name:
            raise UsageError(f"--start {item}: expected NAME=VALUE")
        if name not in KNOWN:
            raise UsageError(f"{where}: unknown quantity (known: {', '.join(KNOWN)})")
        if name not in vary:
            raise UsageError(f"{where}: not varied (add it to --vary)")
        if name == "poi":
            parts = value.split(":")
            if len(parts) != 2:
                raise UsageError(f"{where}: expected x:y, got {value!r}")
            out[name] = [_number(parts[0], where), _number(parts[1], where)]
        else:
            out[name] = _number(value, where)
    return out


def _field_number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UsageError(f"{where}: must be a finite number, got {json.dumps(v)}")
    return float(v)


def load_rest(path: str):
    """The (2, 3) recorded rest poses of a --rest file (NaN rows for null entries)."""
    import numpy as np

    input_file(path, "--rest")
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as exc:
        raise UsageError(f"{path}: cannot read: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: malformed JSON: {exc}") from None
    if not isinstance(data, list) or len(data) != 2:
        raise UsageError(f"{path}: must be a JSON list of 2 entries (one per vehicle, or null)")
    rows = []
    for i, entry in enumerate(data):
        where = f"{path}: [{i}]"
        if entry is None:
            rows.append([math.nan] * 3)
            continue
        if not isinstance(entry, dict):
            raise UsageError(f"{where}: must be an object or null")
        extra = sorted(set(entry) - {"position", "heading"})
        if extra:
            raise UsageError(f"{where}.{extra[0]}: unknown key (allowed: heading, position)")
        for key in ("position", "heading"):
            if key not in entry:
                raise UsageError(f"{where}.{key}: missing")
        pos = entry["position"]
        if not isinstance(pos, list) or len(pos) != 2:
            raise UsageError(f"{where}.position: must be a list of 2 numbers")
        x, y = (_field_number(a, f"{where}.position[{j}]") for j, a in enumerate(pos))
        rows.append([x, y, _field_number(entry["heading"], f"{where}.heading")])
    out = np.array(rows, dtype=float)
    if np.isnan(out).all():
        raise UsageError(f"{path}: no rest position (both entries are null)")
    return out


def run(args: argparse.Namespace) -> int:
    from crashviz.analysis.reconstruct import fit, from_case, recorded_rest

    vary = parse_vary(args.vary)
    start = parse_start(args.start, vary)
    for flag, v in (("--sigma-position", args.sigma_position),
                    ("--sigma-heading", args.sigma_heading)):  # fmt: skip
        if not (math.isfinite(v) and v > 0.0):
            raise UsageError(f"{flag}: must be a finite number > 0 (got {v})")
    p = case_argument(args.case)
    case = load_case_file(p)
    if args.rest:
        recorded = load_rest(args.rest)
    else:
        recorded = recorded_rest(case)
        if recorded is None:
            raise UsageError(
                f"{p}: collision.vehicles[].rest: no recorded rest position (add one to the "
                "case or give --rest FILE)"
            )
    kernels_for("fit")
    try:
        result = fit(
            from_case(case),
            recorded,
            vary=vary,
            start=start,
            contact=args.contact,
            sigma=(args.sigma_position, args.sigma_heading),
        )
    except ValueError as exc:  # a start outside the bounds, or the case's settings
        msg = str(exc)
        raise UsageError(f"--{msg}" if msg.startswith("start: ") else f"{p}: {msg}") from None
    if args.json:
        print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        _print(result)
    return 0


def _value_text(name: str, v: Any) -> str:
    if name.startswith("speed"):
        return f"{v:8.3f} m/s {v * 3.6:6.1f} km/h"
    if name == "poi":
        return f"[{v[0]:.3f}, {v[1]:.3f}] m"
    if name == "plane":
        return f"{v:8.4f} rad {math.degrees(v):6.1f} deg"
    return f"{v:8.4f}"


def _sd_text(name: str, sd: Any) -> str:
    if sd is None:
        return "sd n/a"
    if name.startswith("speed"):
        return f"sd {sd:.3f} m/s"
    if name == "poi":
        return f"sd [{sd[0]:.3f}, {sd[1]:.3f}] m"
    if name == "plane":
        return f"sd {math.degrees(sd):.2f} deg"
    return f"sd {sd:.4f}"


def _print(r) -> None:

    out = sys.stdout
    out.write(f"{r.reconstruction.case.id}  fit to the recorded rest positions\n")
    for n in r.vary:
        flag = "" if r.identifiable.get(n, True) else "  NOT identifiable"
        out.write(
            f"  {n:<12} {_value_text(n, r.start[n]):>24}  ->  {_value_text(n, r.fitted[n])}"
            f"  ({_sd_text(n, r.sd.get(n))}){flag}\n"
        )
    for i, (dm, dd) in enumerate(zip(r.rest_error_m, r.rest_error_deg, strict=True)):
        x, y, h = r.rest[i]
        err = "not recorded" if math.isnan(dm) else f"error {dm:.3f} m, {dd:.2f} deg"
        out.write(
            f"  rest, vehicle {i + 1}: x {x:.2f} m, y {y:.2f} m, heading "
            f"{math.degrees(h):.1f} deg ({err})\n"
        )
    source = r.post.contact_source or "none"
    out.write(
        f"  contact {r.contact}: first impact POI and plane from the {source}; sd from "
        f"measurement errors {r.sigma[0]:g} m, {r.sigma[1]:g} deg\n"
    )
    if r.note:
        out.write(f"  {r.note}\n")
    state = r.verdict(3, 2)
    out.write(
        f"  {state} ({r.starts} starts, {r.evaluations} post-crash runs; optimizer: {r.message})\n"
    )
