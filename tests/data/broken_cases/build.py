"""Rebuild the broken-case corpus: each file breaks one rule of a valid library case.

Run from the repository root: ``python tests/data/broken_cases/build.py``. Each file starts with
``# expect: <message>`` lines; tests/test_case.py checks that validation reports exactly those
problems (as substrings), naming the file. The breaks are edits of the library case's data (not
of its text), so the corpus survives a regenerated library.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path

import msgspec

from crashviz.case.schema import dumps_case, library_dir, toml_dumps
from crashviz.case.tools import load_case

HERE = Path(__file__).resolve().parent
BASE = "15_scp_farside_obstructed_slide_manual"  # manual contact, occluders, profile phases
GEOMETRIC_KIND = ("scp", "geometric")  # a straight-path, constant-speed geometric case
TAP = "05_tap_slide_manual"  # has arcs and clothoids


def raw(case_id: str) -> dict:
    return msgspec.to_builtins(load_case(library_dir() / f"{case_id}.toml"))


def constant_straight_geometric() -> str:
    for f in sorted(library_dir().glob("*.toml")):
        c = load_case(f)
        if (
            (c.family, c.collision.contact.rule) == GEOMETRIC_KIND
            and all(not p.speed.phases for p in c.precrash)
            and all(p.path.segments[0].length > 3.0 * p.speed.initial for p in c.precrash)
        ):
            return c.id
    raise RuntimeError("no constant-speed straight geometric crossing case in the library")


def shifted_start(d: dict, dt: float) -> dict:
    """Cut the first ``dt`` seconds of pre-crash motion off (constant speeds, straight lead-ins),
    so that first contact comes less than 5 s after the start."""
    d = copy.deepcopy(d)
    for pc in d["precrash"]:
        dist = pc["speed"]["initial"] * dt
        h = pc["path"]["heading"]
        x, y = pc["path"]["start"]
        pc["path"]["start"] = [x + dist * math.cos(h), y + dist * math.sin(h)]
        pc["path"]["segments"][0]["length"] -= dist
    d["collision"]["time"] -= dt
    d["collision"]["first_contact_time"] -= dt
    return d


def edit(d: dict, fn: Callable[[dict], None]) -> dict:
    d = copy.deepcopy(d)
    fn(d)
    return d


def second_precrash_phase_kind(d: dict) -> None:
    phases = d["precrash"][1]["speed"]["phases"] or d["precrash"][0]["speed"]["phases"]
    ph = next(p for p in phases if p["acceleration"] != 0.0)
    ph["kind"] = "constant"


def corpus() -> dict[str, tuple[list[str], str]]:
    b = raw(BASE)
    geo_id = constant_straight_geometric()
    g = raw(geo_id)
    t = raw(TAP)
    out: dict[str, tuple[list[str], str]] = {}

    def add(name: str, expect: str, data: dict | str) -> None:
        out[name] = ([expect], data if isinstance(data, str) else toml_dumps(data))

    def veh(i, key, value):
        return lambda d: d["vehicles"][i].__setitem__(key, value)

    def col(key, value):
        return lambda d: d["collision"].__setitem__(key, value)

    L0 = b["vehicles"][0]["length"]
    add("negative_mass.toml", "vehicles[0].mass: must be > 0", edit(b, veh(0, "mass", -1000.0)))
    add("nan_mass.toml", "vehicles[0].mass: must be finite", edit(b, veh(0, "mass", math.nan)))
    add(
        "missing_yaw_inertia.toml",
        "vehicles[0].yaw_inertia: missing required field",
        edit(b, lambda d: d["vehicles"][0].pop("yaw_inertia")),
    )
    add(
        "unknown_vehicle_key.toml",
        "vehicles[1].colour: unknown field",
        edit(b, veh(1, "colour", "red")),
    )
    add(
        "width_is_text.toml",
        "vehicles[0].width: expected float, got str",
        edit(b, veh(0, "width", "wide")),
    )
    add(
        "cog_outside_vehicle.toml",
        "vehicles[0].cog_to_front: must be < length",
        edit(b, veh(0, "cog_to_front", L0 + 0.1)),
    )
    add(
        "wheelbase_too_long.toml",
        "vehicles[0].wheelbase: must be < length",
        edit(b, veh(0, "wheelbase", L0 + 0.4)),
    )
    add(
        "three_vehicles.toml",
        "vehicles: must list exactly 2 vehicles, got 3",
        edit(b, lambda d: d["vehicles"].append(dict(d["vehicles"][0]))),
    )
    add(
        "restitution_above_one.toml",
        "collision.restitution: must be in [0, 1]",
        edit(b, col("restitution", 1.5)),
    )
    add(
        "negative_friction.toml", "collision.friction: must be >= 0", edit(b, col("friction", -0.2))
    )
    add(
        "zero_road_friction.toml",
        "collision.road_friction: must be in (0, 1.5]",
        edit(b, col("road_friction", 0.0)),
    )
    add(
        "time_not_fc_plus_penetration.toml",
        "collision.time: must equal first_contact_time + penetration_time",
        edit(b, col("penetration_time", 0.05)),
    )
    add(
        "manual_without_poi.toml",
        'collision.contact.poi: required when rule = "manual"',
        edit(b, lambda d: d["collision"]["contact"].pop("poi")),
    )
    add(
        "geometric_with_poi.toml",
        'collision.contact.poi: must be omitted when rule = "geometric"',
        edit(g, lambda d: d["collision"]["contact"].__setitem__("poi", [0.0, 0.0])),
    )
    add(
        "unknown_rule.toml",
        "collision.contact.rule: invalid value 'guess'",
        edit(b, lambda d: d["collision"]["contact"].__setitem__("rule", "guess")),
    )
    add(
        "unknown_family.toml",
        "family: invalid value 'roundabout'",
        edit(b, lambda d: d.__setitem__("family", "roundabout")),
    )

    def move(d):
        p = d["collision"]["vehicles"][0]["position"]
        d["collision"]["vehicles"][0]["position"] = [p[0], p[1] + 0.5]

    add(
        "position_off.toml",
        "collision.vehicles[0].position: the pre-crash motion is at",
        edit(b, move),
    )

    def turn(d):
        d["collision"]["vehicles"][0]["heading"] += math.radians(1.0)

    add(
        "heading_off.toml",
        "collision.vehicles[0].heading: the pre-crash motion has heading",
        edit(b, turn),
    )
    add(
        "short_precrash.toml", "collision.first_contact_time: must be >= 5 s", shifted_start(g, 2.0)
    )
    add(
        "phase_kind_sign.toml",
        'acceleration: must be 0 for kind = "constant"',
        edit(b, second_precrash_phase_kind),
    )
    add(
        "unknown_segment_kind.toml",
        "precrash[0].path.segments[0].kind: invalid value 'spline'",
        edit(b, lambda d: d["precrash"][0]["path"]["segments"][0].__setitem__("kind", "spline")),
    )

    def tiny_arc(d):
        seg = next(s for s in d["precrash"][0]["path"]["segments"] if s["kind"] == "arc")
        seg["radius"] = 0.1

    add(
        "tiny_arc_radius.toml",
        "precrash[0].path.segments[2].radius: must be at least 0.5 m",
        edit(t, tiny_arc),
    )
    add(
        "negative_segment_length.toml",
        "precrash[1].path.segments[1].length: must be > 0",
        edit(g, lambda d: d["precrash"][1]["path"]["segments"][1].__setitem__("length", -5.0)),
    )
    add(
        "occluder_two_points.toml",
        "occluders[0].polygon: a polygon needs >= 3 distinct vertices, got 2",
        edit(b, lambda d: d["occluders"][0].__setitem__("polygon", [[0.0, 0.0], [1.0, 0.0]])),
    )
    add(
        "occluder_bow_tie.toml",
        "occluders[0].polygon: self-intersecting",
        edit(
            b,
            lambda d: d["occluders"][0].__setitem__(
                "polygon", [[-20.0, 20.0], [-18.0, 22.0], [-18.0, 20.0], [-20.0, 22.0]]
            ),
        ),
    )
    add(
        "simulation_unknown_key.toml",
        "simulation.brake: unknown key",
        edit(b, lambda d: d.__setitem__("simulation", {"brake": 8.0})),
    )
    add(
        "not_toml.toml",
        "not valid TOML",
        toml_dumps(b).replace("schema = 1\n", "schema = = 1\n", 1),
    )
    return out


def main() -> None:
    for old in [*HERE.glob("*.toml"), *HERE.glob("*.json")]:
        old.unlink()
    for name, (expect, text) in corpus().items():
        header = "".join(f"# expect: {e}\n" for e in expect)
        (HERE / name).write_text(header + text, encoding="utf-8")
    # one JSON file (JSON has no comments: the test expects the negative-mass message)
    case = load_case(library_dir() / f"{BASE}.toml")
    case = msgspec.structs.replace(
        case, vehicles=[msgspec.structs.replace(case.vehicles[0], mass=-1000.0), case.vehicles[1]]
    )
    (HERE / "negative_mass.json").write_text(dumps_case(case, "json"), encoding="utf-8")


if __name__ == "__main__":
    main()
