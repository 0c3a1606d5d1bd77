"""crashviz impact FILE: the impact model on JSON input (a contract other tools rely on).

Input: one object or a list of objects (FILE - reads stdin):

    {"vehicles": [V, V], "poi": [x, y], "contact_plane_angle": rad,
     "restitution": e, "friction": mu}
    V = {"mass": kg, "yaw_inertia": kg m^2, "position": [x, y], "heading": rad,
         "velocity": [vx, vy], "yaw_rate": rad/s}
     or {"fixed": true, "position": [x, y], "heading": rad}      (immovable obstacle)

With "poi": "geometric" the point of impact and contact plane come from the geometric rule
(paper eqs 26-28): every vehicle object then also needs "length", "width", "cog_to_front" [m],
"contact_plane_angle" is left out, and the optional "penetration_time": s first advances both
vehicles at constant CoG velocity and yaw rate (the paper uses 0.03 s).

Output: a JSON list with one result object per input object (keys in docs/impact.md).
Bad input exits 2 with one line on stderr naming the field; nothing goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from crashviz.cli.main import UsageError, input_file
from crashviz.core.errors import InputError, Problem

NAME = "impact"
HELP = "run the momentum impact model on JSON input and print JSON results"
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = (__doc__ or "").split("\n", 1)[1]

_VEHICLE_KEYS = {"mass", "yaw_inertia", "position", "heading", "velocity", "yaw_rate"}
_GEOMETRY_KEYS = {"length", "width", "cog_to_front"}
_LABEL_KEYS = {"id", "name"}
_FIXED_KEYS = {"fixed", "position", "heading"}
_TOP_KEYS = {"vehicles", "poi", "contact_plane_angle", "restitution", "friction"}
_TOP_OPTIONAL = {"penetration_time", "id", "name"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="JSON file with one object or a list; - for stdin")
    p.add_argument("--indent", type=int, default=2, help="JSON indentation (0 for one line)")


class _Bad(InputError):
    """A bad field of an impact request (the one input error type, one problem)."""

    def __init__(self, path: str, rule: str):
        super().__init__(Problem(path, rule))


def _finite(v: Any, path: str) -> float:
    """A JSON number that is finite (booleans are not numbers), else _Bad naming ``path``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Bad(path, f"must be a number, got {json.dumps(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise _Bad(path, "must be finite")
    return x


def _number(obj: dict, key: str, path: str) -> float:
    if key not in obj:
        raise _Bad(f"{path}{key}", "missing")
    return _finite(obj[key], f"{path}{key}")


def _pair(obj: dict, key: str, path: str) -> tuple[float, float]:
    if key not in obj:
        raise _Bad(f"{path}{key}", "missing")
    v = obj[key]
    if not isinstance(v, list) or len(v) != 2:
        raise _Bad(f"{path}{key}", f"must be a list of 2 numbers, got {json.dumps(v)}")
    return (_finite(v[0], f"{path}{key}[0]"), _finite(v[1], f"{path}{key}[1]"))


def _unknown(obj: dict, allowed: set[str], path: str) -> None:
    extra = sorted(set(obj) - allowed)
    if extra:
        raise _Bad(f"{path}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _vehicle(obj: Any, path: str, geometric: bool):
    """Parse one vehicle object -> (VehicleState, (length, width, cog_to_front) | None)."""
    from crashviz.model.impact import VehicleState

    if not isinstance(obj, dict):
        raise _Bad(path.rstrip("."), "must be an object")
    geometry = None
    if obj.get("fixed", False) is not False:
        if obj["fixed"] is not True:
            raise _Bad(f"{path}fixed", "must be true or false")
        _unknown(obj, _FIXED_KEYS | _GEOMETRY_KEYS | _LABEL_KEYS, path)
        state = VehicleState.fixed(_pair(obj, "position", path), _number(obj, "heading", path))
    else:
        _unknown(obj, _VEHICLE_KEYS | _GEOMETRY_KEYS | _LABEL_KEYS | {"fixed"}, path)
        mass = _number(obj, "mass", path)
        if mass <= 0:
            raise _Bad(f"{path}mass", "must be > 0")
        inertia = _number(obj, "yaw_inertia", path)
        if inertia <= 0:
            raise _Bad(f"{path}yaw_inertia", "must be > 0")
        state = VehicleState(
            mass,
            inertia,
            _pair(obj, "position", path),
            _number(obj, "heading", path),
            _pair(obj, "velocity", path),
            _number(obj, "yaw_rate", path),
        )
    if geometric:
        length = _number(obj, "length", path)
        width = _number(obj, "width", path)
        d = _number(obj, "cog_to_front", path)
        if length <= 0:
            raise _Bad(f"{path}length", "must be > 0")
        if width <= 0:
            raise _Bad(f"{path}width", "must be > 0")
        if not 0 < d < length:
            raise _Bad(f"{path}cog_to_front", "must be > 0 and < length")
        geometry = (length, width, d)
    return state, geometry


def parse_request(obj: Any, path: str = "") -> dict:
    """Validate one input object; returns the parsed pieces (raises _Bad naming the field)."""
    if not isinstance(obj, dict):
        raise _Bad(path.rstrip(".") or "input", "must be a JSON object")
    geometric = obj.get("poi") == "geometric"
    allowed = _TOP_KEYS | _TOP_OPTIONAL
    if geometric:
        allowed = allowed - {"contact_plane_angle"}
        if "contact_plane_angle" in obj:
            raise _Bad(f"{path}contact_plane_angle", 'must be left out with "poi": "geometric"')
    _unknown(obj, allowed, path)
    if "vehicles" not in obj:
        raise _Bad(f"{path}vehicles", "missing")
    vs = obj["vehicles"]
    if not isinstance(vs, list) or len(vs) != 2:
        raise _Bad(f"{path}vehicles", "must be a list of 2 vehicle objects")
    parsed = [_vehicle(v, f"{path}vehicles[{i}].", geometric) for i, v in enumerate(vs)]
    if parsed[0][0].is_fixed and parsed[1][0].is_fixed:
        raise _Bad(f"{path}vehicles", "at most one vehicle may be fixed")
    e = _number(obj, "restitution", path)
    if not 0.0 <= e <= 1.0:
        raise _Bad(f"{path}restitution", "must be in [0, 1]")
    mu = _number(obj, "friction", path)
    if mu < 0:
        raise _Bad(f"{path}friction", "must be >= 0")
    req: dict[str, Any] = {
        "states": [p[0] for p in parsed],
        "geometry": [p[1] for p in parsed],
        "restitution": e,
        "friction": mu,
        "geometric": geometric,
        "id": obj.get("id"),
    }
    if geometric:
        pt = _number(obj, "penetration_time", path) if "penetration_time" in obj else 0.0
        req["penetration_time"] = pt
        if pt < 0:
            raise _Bad(f"{path}penetration_time", "must be >= 0")
    else:
        if "penetration_time" in obj:
            raise _Bad(f"{path}penetration_time", 'only allowed with "poi": "geometric"')
        if isinstance(obj.get("poi"), str):
            raise _Bad(f"{path}poi", 'must be [x, y] or "geometric"')
        req["poi"] = _pair(obj, "poi", path)
        req["contact_plane_angle"] = _number(obj, "contact_plane_angle", path)
    return req


def evaluate(req: dict) -> dict:
    """Compute one parsed request -> the output object of the contract."""
    from crashviz.model.impact import VehicleState, impact

    states = list(req["states"])
    extra: dict[str, Any] = {}
    if req["geometric"]:
        from crashviz.model.contact import advance_pose, geometric_contact
        from crashviz.model.vehicle import outline_world

        dt = req["penetration_time"]
        outlines = []
        for i, (s, g) in enumerate(zip(states, req["geometry"], strict=True)):
            if dt > 0 and not s.is_fixed:
                x, y, h = advance_pose(
                    s.position[0], s.position[1], s.heading, s.velocity[0], s.velocity[1],
                    s.yaw_rate, dt,
                )  # fmt: skip
                s = VehicleState(s.mass, s.yaw_inertia, (float(x), float(y)), float(h),
                                 s.velocity, s.yaw_rate)  # fmt: skip
                states[i] = s
            outlines.append(
                outline_world(g[0], g[1], g[2], s.position[0], s.position[1], s.heading)
            )
        c = geometric_contact(outlines[0], outlines[1])
        if not c.contact or c.poi is None or c.contact_plane_angle is None:
            out: dict[str, Any] = {"contact": False, "overlap_area": 0.0}
            if req["id"] is not None:
                out["id"] = req["id"]
            return out
        poi = (float(c.poi[0]), float(c.poi[1]))
        angle = float(c.contact_plane_angle)
        extra = {
            "contact": True,
            "overlap_area": float(c.overlap_area),
            "contact_rule_case": c.case,
            "penetration_time": dt,
            "positions": [list(s.position) for s in states],
            "headings": [s.heading for s in states],
        }
    else:
        poi = req["poi"]
        angle = req["contact_plane_angle"]
    r = impact(
        states[0], states[1], poi=poi, contact_plane_angle=angle,
        restitution=req["restitution"], friction=req["friction"],
    )  # fmt: skip
    out = r.to_dict()
    out.update(extra)
    if req["id"] is not None:
        out["id"] = req["id"]
    return out


def run(args: argparse.Namespace) -> int:
    from crashviz.cli.commands import kernels_for

    name = "<stdin>" if args.file == "-" else args.file
    if args.file != "-":
        input_file(args.file, "FILE")
    try:
        text = sys.stdin.read() if args.file == "-" else open(args.file, encoding="utf-8").read()
    except OSError as exc:
        raise UsageError(f"{name}: cannot read: {exc.strerror}") from None
    try:
        # NaN and Infinity parse as floats so that the field check below can name the field
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(
            f"{name}: malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    single = not isinstance(data, list)
    items = [data] if single else data
    try:
        reqs = [parse_request(o, "" if single else f"[{i}].") for i, o in enumerate(items)]
    except _Bad as exc:
        raise UsageError("\n".join(str(p.in_file(name)) for p in exc.problems)) from None
    kernels_for("impact")
    results = [evaluate(r) for r in reqs]
    if single and results[0].get("contact") is False:
        raise UsageError(
            f"{name}: no contact: the vehicle outlines do not overlap (geometric rule)"
        )
    print(json.dumps(results, indent=args.indent or None, allow_nan=False))
    return 0
