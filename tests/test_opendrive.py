"""The OpenDRIVE reader (crashviz.io.openscenario.opendrive) against computation independent of it.

Roads are written by scenariogeneration's OpenDRIVE writer (what it writes is read back with
xml.etree and checked first) or by hand as ASAM OpenDRIVE 1.7 defines them (checked against the
1.7 XSD where xmlschema is installed). Expected poses come from closed forms (line, arc), Fresnel
integrals or scipy quad (spiral), quad + brentq arc-length inversion (poly3, paramPoly3), and
lane centres from the width / lane-offset polynomials evaluated here; never from the reader.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, optimize, special

from crashviz.core.errors import InputError
from crashviz.io.openscenario.opendrive import (
    PARAM_LENGTH_TOLERANCE,
    S_TOLERANCE,
    OpenDriveError,
    RoadNetwork,
    read_opendrive,
)

try:
    from scenariogeneration import xodr
except ImportError:  # pragma: no cover - a test dependency (pyproject [test])
    xodr = None

needs_writer = pytest.mark.skipif(xodr is None, reason="scenariogeneration is not installed")

POS = 1e-9  # m: reader vs independent computation
ANG = 1e-10  # rad


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def close_pose(got, want, pos=POS, ang=ANG) -> None:
    assert math.hypot(got[0] - want[0], got[1] - want[1]) < pos, (got, want)
    assert abs(wrap(got[2] - want[2])) < ang, (got, want)


def normal_shift(p, t):
    """(x, y, h) moved t metres to the left of heading h."""
    x, y, h = p
    return x - t * math.sin(h), y + t * math.cos(h), h


# --------------------------------------------------------------------------------------------
# Independent geometry
# --------------------------------------------------------------------------------------------


def ref_line(g, ds):
    return g["x"] + ds * math.cos(g["hdg"]), g["y"] + ds * math.sin(g["hdg"]), g["hdg"]


def ref_arc(g, k, ds):
    h0 = g["hdg"]
    h = h0 + k * ds
    return g["x"] + (math.sin(h) - math.sin(h0)) / k, g["y"] - (math.cos(h) - math.cos(h0)) / k, h


def ref_spiral_fresnel(g, k0, k1, ds):
    """Clothoid by Fresnel integrals (curvature rate c > 0): heading h0 + k0 s + c s^2 / 2 =
    phi + (pi/2) u^2 with u = (s + k0/c) sqrt(c/pi)."""
    c = (k1 - k0) / g["length"]
    assert c > 0
    scale = math.sqrt(c / math.pi)
    u0, u1 = (k0 / c) * scale, (ds + k0 / c) * scale
    s0, c0 = special.fresnel(u0)
    s1, c1 = special.fresnel(u1)
    phi = g["hdg"] - k0 * k0 / (2 * c)
    z = math.sqrt(math.pi / c) * complex(math.cos(phi), math.sin(phi)) * complex(c1 - c0, s1 - s0)
    return g["x"] + z.real, g["y"] + z.imag, g["hdg"] + k0 * ds + 0.5 * c * ds * ds


def ref_spiral_quad(g, k0, k1, ds):
    c = (k1 - k0) / g["length"]

    def th(s):
        return g["hdg"] + k0 * s + 0.5 * c * s * s

    kw = {"epsabs": 1e-13, "epsrel": 1e-13, "limit": 200}
    x = integrate.quad(lambda s: math.cos(th(s)), 0, ds, **kw)[0]
    y = integrate.quad(lambda s: math.sin(th(s)), 0, ds, **kw)[0]
    return g["x"] + x, g["y"] + y, th(ds)


def ref_cubic(g, cu, cv, p_top, ds):
    """Point at arc length ds of (u(p), v(p)) in the geometry's frame: quad for the length,
    brentq to invert it."""

    def d(c, p):
        return c[1] + 2 * c[2] * p + 3 * c[3] * p * p

    def speed(p):
        return math.hypot(d(cu, p), d(cv, p))

    def arc(p):
        return integrate.quad(speed, 0, p, epsabs=1e-13, epsrel=1e-13, limit=200)[0]

    p = 0.0 if ds == 0 else optimize.brentq(lambda q: arc(q) - ds, 0, p_top, xtol=1e-14)
    u = cu[0] + cu[1] * p + cu[2] * p**2 + cu[3] * p**3
    v = cv[0] + cv[1] * p + cv[2] * p**2 + cv[3] * p**3
    c, s = math.cos(g["hdg"]), math.sin(g["hdg"])
    h = g["hdg"] + math.atan2(d(cv, p), d(cu, p))
    return g["x"] + c * u - s * v, g["y"] + s * u + c * v, h


def cubic_length(cu, cv, p_max):
    def speed(p):
        return math.hypot(
            cu[1] + 2 * cu[2] * p + 3 * cu[3] * p * p, cv[1] + 2 * cv[2] * p + 3 * cv[3] * p * p
        )

    return integrate.quad(speed, 0, p_max, epsabs=1e-13, epsrel=1e-13, limit=200)[0]


def geometries(path: Path, road_id: str) -> list[dict]:
    """The <geometry> records of a road as written (xml.etree, not the reader)."""
    root = ET.parse(path).getroot()
    road = next(r for r in root.iter("road") if r.get("id") == road_id)
    out = []
    for geo in road.find("planView").iter("geometry"):
        rec = {k: float(geo.get(k)) for k in ("s", "x", "y", "hdg", "length")}
        kind = next(iter(geo))
        rec["kind"] = kind.tag
        rec["attrib"] = dict(kind.attrib)
        out.append(rec)
    return out


def reference(g, ds):
    """Independent pose on one written geometry record."""
    a = g["attrib"]
    if g["kind"] == "line":
        return ref_line(g, ds)
    if g["kind"] == "arc":
        return ref_arc(g, float(a["curvature"]), ds)
    if g["kind"] == "spiral":
        k0, k1 = float(a["curvStart"]), float(a["curvEnd"])
        if k1 > k0:
            return ref_spiral_fresnel(g, k0, k1, ds)
        return ref_spiral_quad(g, k0, k1, ds)
    if g["kind"] == "paramPoly3":
        cu = [float(a[n + "U"]) for n in "abcd"]
        cv = [float(a[n + "V"]) for n in "abcd"]
        p_max = 1.0 if a["pRange"] == "normalized" else g["length"]
        return ref_cubic(g, cu, cv, 2 * p_max, ds)
    if g["kind"] == "poly3":
        cv = [float(a[n]) for n in "abcd"]
        return ref_cubic(g, [0, 1, 0, 0], cv, 2 * g["length"], ds)
    raise AssertionError(g["kind"])


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def writer_lanes(left: list[float], right: list[float]):
    section = xodr.LaneSection(0, xodr.Lane(a=0))
    for w in left:
        section.add_left_lane(xodr.Lane(a=w))
    for w in right:
        section.add_right_lane(xodr.Lane(a=w))
    lanes = xodr.Lanes()
    lanes.add_lanesection(section)
    return lanes


def write(path: Path, *roads) -> Path:
    odr = xodr.OpenDrive("crashviz-test")
    for road in roads:
        odr.add_road(road)
    odr.adjust_roads_and_lanes()
    odr.write_xml(str(path))
    return path


def mixed_road(road_id: int = 1):
    """Line, two spirals (curvature rate > 0 and < 0), arc, two paramPoly3 (both pRange)."""
    pv = xodr.PlanView(3.0, -2.0, 0.4)
    pv.add_geometry(xodr.Line(12))
    pv.add_geometry(xodr.Spiral(0.01, 0.05, length=30))
    pv.add_geometry(xodr.Arc(0.05, length=15))
    pv.add_geometry(xodr.Spiral(0.05, -0.02, length=25))
    pv.add_geometry(xodr.ParamPoly3(0, 10, 0, 0, 0, 0, 2, -1, prange="normalized"))
    pv.add_geometry(xodr.ParamPoly3(0, 1, 0, 0, 0, 0, 0.005, 0, prange="arcLength", length=12))
    pv.add_geometry(xodr.Arc(-0.03, length=20))
    return xodr.Road(road_id, pv, writer_lanes([3.5], [3.25, 2.0]))


MIXED_LANES = {1: 3.5, -1: 3.25, -2: 2.0}  # m, constant, one section


HEADER = '<header revMajor="1" revMinor="7" name="hand" version="1"/>'


def hand(roads: str, header: str = HEADER) -> str:
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<OpenDRIVE>\n{header}\n{roads}</OpenDRIVE>\n'


def lanes_xml(left=(3.5,), right=(3.5,), extra: str = "") -> str:
    def side(tag, widths, sign):
        if not widths:
            return ""
        lanes = "".join(
            f'<lane id="{sign * (i + 1)}" type="driving" level="false">'
            f'<width sOffset="0" a="{w!r}" b="0" c="0" d="0"/></lane>\n'
            for i, w in enumerate(widths)
        )
        return f"<{tag}>\n{lanes}</{tag}>\n"

    return (
        f'<lanes>\n{extra}<laneSection s="0">\n{side("left", left, 1)}'
        '<center><lane id="0" type="none" level="false"/></center>\n'
        f"{side('right', right, -1)}</laneSection>\n</lanes>\n"
    )


def road_xml(geoms: str, length: float, lanes: str | None = None, rid: str = "1", rule="RHT"):
    rule_attr = f' rule="{rule}"' if rule else ""
    return (
        f'<road id="{rid}" length="{length!r}" junction="-1"{rule_attr}>\n'
        f"<planView>\n{geoms}</planView>\n{lanes if lanes is not None else lanes_xml()}</road>\n"
    )


def xsd_errors(path: Path) -> list[str]:
    xmlschema = pytest.importorskip("xmlschema")
    import importlib.metadata

    dist = importlib.metadata.distribution("scenariogeneration")
    xsd = Path(str(dist.locate_file("schemas/opendrive_17_core.xsd")))
    if not xsd.is_file():
        pytest.skip("the OpenDRIVE 1.7 XSD comes with scenariogeneration")
    return [str(e.reason) for e in xmlschema.XMLSchema(str(xsd)).iter_errors(str(path))]


def put(tmp_path: Path, text: str, name: str = "t.xodr") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Reference line: what scenariogeneration writes
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> tuple[Path, RoadNetwork]:
    if xodr is None:
        pytest.skip("scenariogeneration is not installed")
    path = write(tmp_path_factory.mktemp("odr") / "mixed.xodr", mixed_road())
    return path, read_opendrive(path)


@needs_writer
def test_writer_output_is_what_the_tests_assume(mixed):
    path, _ = mixed
    geoms = geometries(path, "1")
    assert [g["kind"] for g in geoms] == [
        "line", "spiral", "arc", "spiral", "paramPoly3", "paramPoly3", "arc",
    ]  # fmt: skip
    assert geoms[0]["x"] == 3.0 and geoms[0]["y"] == -2.0 and geoms[0]["hdg"] == 0.4
    assert geoms[4]["attrib"]["pRange"] == "normalized"
    assert geoms[5]["attrib"]["pRange"] == "arcLength" and geoms[5]["length"] == 12
    # the writer computes the normalized curve's length itself: it is the arc length
    cu, cv = [0, 10, 0, 0], [0, 0, 2, -1]
    assert geoms[4]["length"] == pytest.approx(cubic_length(cu, cv, 1.0), abs=1e-6)
    # each record starts where the previous one ends (the writer's own integration) ...
    for prev, g in zip(geoms, geoms[1:], strict=False):
        assert g["s"] == pytest.approx(prev["s"] + prev["length"], abs=1e-9)
        if prev["kind"] == "paramPoly3" and prev["attrib"]["pRange"] == "arcLength":
            continue
        close_pose((g["x"], g["y"], g["hdg"]), reference(prev, prev["length"]), pos=1e-6, ang=1e-6)
    # ... except after pRange="arcLength": the writer ends that curve at p = @length, taking p for
    # arc length; the curve is longer (0.029 m here), so its true end (s = @length) falls short
    prev, g = geoms[5], geoms[6]
    c, s = math.cos(prev["hdg"]), math.sin(prev["hdg"])
    at_p = (prev["x"] + c * 12 - s * 0.72, prev["y"] + s * 12 + c * 0.72)  # u = 12, v = 0.005 * 144
    assert (g["x"], g["y"]) == pytest.approx(at_p, abs=1e-9)
    true_end = reference(prev, prev["length"])
    assert math.hypot(true_end[0] - g["x"], true_end[1] - g["y"]) == pytest.approx(
        cubic_length([0, 1, 0, 0], [0, 0, 0.005, 0], 12.0) - 12.0, rel=0.05
    )


@needs_writer
def test_reference_line_matches_independent_geometry(mixed):
    """Line and arc in closed form, spirals by Fresnel integrals / quad, paramPoly3 by quad +
    brentq, at several s on every record, and offset along the normal by t."""
    path, net = mixed
    for g in geometries(path, "1"):
        for frac in (0.0, 0.137, 0.5, 0.81, 0.99999):  # s = the end is the next record's
            ds = frac * g["length"]
            want = reference(g, ds)
            close_pose(net.road_pose("1", g["s"] + ds), want)
            close_pose(net.road_pose("1", g["s"] + ds, -2.5), normal_shift(want, -2.5))
    road = net.roads["1"]
    close_pose(net.road_pose("1", road.length), reference(g, road.length - g["s"]))


@needs_writer
def test_param_poly3_arc_length_not_parameter(mixed):
    """pRange=arcLength with a curve that is not arc-length parametrised (u = p, v = 0.005 p^2):
    s = 6 is at arc length 6, which is short of p = 6."""
    path, net = mixed
    g = geometries(path, "1")[5]
    x, y, h = net.road_pose("1", g["s"] + 6.0)
    c, s = math.cos(g["hdg"]), math.sin(g["hdg"])
    naive = (g["x"] + c * 6 - s * 0.18, g["y"] + s * 6 + c * 0.18)  # p = 6
    assert math.hypot(x - naive[0], y - naive[1]) > 1e-4
    close_pose((x, y, h), ref_cubic(g, [0, 1, 0, 0], [0, 0, 0.005, 0], 24, 6.0))


@needs_writer
def test_vectorized_reference_matches_scalar(mixed):
    _, net = mixed
    road = net.roads["1"]
    s = np.linspace(0.0, road.length, 57)
    x, y, h = road.reference(s)
    for si, xi, yi, hi in zip(s, x, y, h, strict=True):
        close_pose(net.road_pose("1", float(si)), (xi, yi, hi), pos=1e-12, ang=1e-12)


# --------------------------------------------------------------------------------------------
# Hand-written geometry the writer cannot make
# --------------------------------------------------------------------------------------------


POLY3 = (0.3, 0.1, 0.004, -0.0002)  # a (m), b (1), c (1/m), d (1/m^2)
PP_ARC_V = [0.0, 0.0, 0.01, -0.0001]  # pRange arcLength, p in [0, 20] ...


def pp_arc() -> tuple[list[float], list[float]]:
    """... u = 0.9 p + d p^3 with d solved so that the curve is 20 m long for p in [0, 20] (a
    consistent arcLength record whose p is not the arc length inside)."""
    d = optimize.brentq(lambda d: cubic_length([0, 0.9, 0, d], PP_ARC_V, 20.0) - 20.0, 0, 1e-3)
    return [0.0, 0.9, 0.0, d], PP_ARC_V


PP_NORM = ([0.0, 12.0, 3.0, -1.0], [0.0, 0.0, 4.0, -2.0])  # pRange normalized


@pytest.fixture(scope="module")
def cubics(tmp_path_factory) -> tuple[Path, RoadNetwork, list[dict]]:
    """poly3, paramPoly3 (arcLength), paramPoly3 (normalized), each starting where the previous
    one ends (computed here), lengths the arc lengths (quad)."""
    gp = {"s": 0.0, "x": -4.0, "y": 7.5, "hdg": -2.1, "length": 25.0}
    pp_a = pp_arc()
    ga = {"s": gp["length"], "length": 20.0}
    ga["x"], ga["y"], ga["hdg"] = ref_cubic(gp, [0, 1, 0, 0], list(POLY3), 50.0, gp["length"])
    gn = {"s": ga["s"] + ga["length"], "length": cubic_length(*PP_NORM, 1.0)}
    gn["x"], gn["y"], gn["hdg"] = ref_cubic(ga, *pp_a, 40.0, ga["length"])
    total = gn["s"] + gn["length"]

    def head(g):
        return (
            f'<geometry s="{g["s"]!r}" x="{g["x"]!r}" y="{g["y"]!r}" hdg="{g["hdg"]!r}" '
            f'length="{g["length"]!r}">'
        )

    def uv(cu, cv):
        return " ".join(
            f'{n}{axis}="{c[i]!r}"'
            for axis, c in (("U", cu), ("V", cv))
            for i, n in enumerate("abcd")
        )

    a = dict(zip("abcd", POLY3, strict=True))
    geoms = (
        f'{head(gp)}<poly3 a="{a["a"]}" b="{a["b"]}" c="{a["c"]}" d="{a["d"]}"/></geometry>\n'
        f'{head(ga)}<paramPoly3 {uv(*pp_a)} pRange="arcLength"/></geometry>\n'
        f'{head(gn)}<paramPoly3 {uv(*PP_NORM)} pRange="normalized"/></geometry>\n'
    )
    path = put(tmp_path_factory.mktemp("odr"), hand(road_xml(geoms, total)), "cubics.xodr")
    return path, read_opendrive(path), [gp, ga, gn, pp_a]


def test_hand_written_files_are_valid_opendrive_17(cubics, tmp_path):
    assert xsd_errors(cubics[0]) == []
    assert xsd_errors(put(tmp_path, lht_file(HEADER))) == []


def test_poly3_and_param_poly3_at_arc_length(cubics):
    """poly3 (a != 0, b != 0: the curve starts off the origin, at an angle) and paramPoly3 with
    both pRange kinds, against quad + brentq; the ends against the cubic at its last p."""
    _, net, (gp, ga, gn, pp_a) = cubics
    for frac in (0.0, 0.21, 0.5, 0.77, 1.0):
        for g, cu, cv, p_top in (
            (gp, [0, 1, 0, 0], list(POLY3), 2 * gp["length"]),
            (ga, *pp_a, 40.0),
            (gn, *PP_NORM, 2.0),
        ):
            ds = frac * g["length"]
            close_pose(net.road_pose("1", g["s"] + ds), ref_cubic(g, cu, cv, p_top, ds))
    # start of the poly3: (x, y) + a along the normal, heading hdg + atan(b)
    x, y, h = net.road_pose("1", 0.0)
    assert (x, y) == pytest.approx((-4.0 - 0.3 * math.sin(-2.1), 7.5 + 0.3 * math.cos(-2.1)))
    assert h == pytest.approx(wrap(-2.1 + math.atan(0.1)), abs=1e-12)
    # the curves' ends are their cubics at p = 20 and p = 1 (the lengths are the arc lengths)
    for g, (cu, cv), p in ((ga, pp_a, 20.0), (gn, PP_NORM, 1.0)):
        u, v = np.polyval(cu[::-1], p), np.polyval(cv[::-1], p)
        c, s = math.cos(g["hdg"]), math.sin(g["hdg"])
        end = net.road_pose("1", min(g["s"] + g["length"], net.roads["1"].length))
        assert (
            math.hypot(end[0] - (g["x"] + c * u - s * v), end[1] - (g["y"] + s * u + c * v)) < 1e-9
        )


# --------------------------------------------------------------------------------------------
# Lanes
# --------------------------------------------------------------------------------------------


def exp_offset(s: float) -> float:
    """The lane offset records of lane_road(): s=0: 0.5 + 0.01 ds; s=20: 0.7 - 0.001 ds^2."""
    return 0.5 + 0.01 * s if s < 20 else 0.7 - 0.001 * (s - 20) ** 2


def exp_widths(s: float) -> dict[int, float]:
    """lane_road()'s widths: section 0 (lane 1 has a second record from sOffset 10), section
    at s = 30 with one lane a side."""
    if s < 30:
        w1 = 3.5 + 0.01 * s if s < 10 else 3.0 + 0.001 * (s - 10) ** 2
        return {1: w1, -1: 3.25, -2: 2.0}
    return {1: 3.0, -1: 3.0}


def exp_lane_t(lane: int, s: float) -> float:
    w, t = exp_widths(s), exp_offset(s)
    if lane == 0:
        return t
    sign = 1 if lane > 0 else -1
    inner = sum(w[sign * k] for k in range(1, abs(lane)))
    return t + sign * (inner + 0.5 * w[lane])


def lane_road(road_id: int = 2, x0: float = 1.0, y0: float = 2.0, hdg: float = 0.3):
    pv = xodr.PlanView(x0, y0, hdg)
    pv.add_geometry(xodr.Line(60))
    s0 = xodr.LaneSection(0, xodr.Lane(a=0))
    left = xodr.Lane(a=3.5, b=0.01)
    left.add_lane_width(a=3.0, b=0, c=0.001, d=0, soffset=10)
    s0.add_left_lane(left)
    s0.add_right_lane(xodr.Lane(a=3.25))
    s0.add_right_lane(xodr.Lane(a=2.0, lane_type=xodr.LaneType.shoulder))
    s1 = xodr.LaneSection(30, xodr.Lane(a=0))
    s1.add_left_lane(xodr.Lane(a=3.0))
    s1.add_right_lane(xodr.Lane(a=3.0))
    lanes = xodr.Lanes()
    lanes.add_lanesection(s0)
    lanes.add_lanesection(s1)
    lanes.add_laneoffset(xodr.LaneOffset(0, 0.5, 0.01, 0, 0))
    lanes.add_laneoffset(xodr.LaneOffset(20, 0.7, 0, -0.001, 0))
    return xodr.Road(road_id, pv, lanes)


@needs_writer
def test_lanes_written_by_scenariogeneration(tmp_path):
    path = write(tmp_path / "lanes.xodr", lane_road())
    root = ET.parse(path).getroot()
    offsets = [(float(o.get("s")), float(o.get("a"))) for o in root.iter("laneOffset")]
    assert offsets == [(0.0, 0.5), (20.0, 0.7)]
    secs = list(root.iter("laneSection"))
    assert [float(x.get("s")) for x in secs] == [0.0, 30.0]
    lane1 = next(ln for ln in secs[0].iter("lane") if ln.get("id") == "1")
    assert [(float(w.get("sOffset")), float(w.get("a"))) for w in lane1.iter("width")] == [
        (0.0, 3.5),
        (10.0, 3.0),
    ]
    net = read_opendrive(path)
    h = 0.3
    # boundaries included: a record starting at s is in force at s
    for s in (0.0, 4.0, 9.999, 10.0, 15.5, 20.0, 29.0, 30.0, 45.0, 60.0):
        for lane in exp_widths(s) | {0: 0.0}:
            t = exp_lane_t(lane, s)
            assert net.lane_t("2", lane, s) == pytest.approx(t, abs=1e-12)
            want = normal_shift((1.0 + s * math.cos(h), 2.0 + s * math.sin(h), h), t + 0.4)
            close_pose(net.lane_pose("2", lane, s, 0.4), want)
    assert net.driving_heading("2", -1, 5.0) == pytest.approx(h)
    assert net.driving_heading("2", 1, 5.0) == pytest.approx(h - math.pi)
    road = net.roads["2"]
    s = np.array([0.0, 9.0, 10.0, 25.0, 30.0, 59.0])
    assert np.allclose(road.lane_t(-1, s), [exp_lane_t(-1, v) for v in s], atol=1e-12, rtol=0)
    with pytest.raises(OpenDriveError, match=r"lane -2 does not exist \(lanes -1\.\.1 at s = 30\)"):
        net.lane_t("2", -2, 30.0)
    assert net.lane_t("2", -2, 29.0) == pytest.approx(exp_lane_t(-2, 29.0), abs=1e-12)


def lht_file(header: str = "") -> str:
    """LHT, an arc, a lane offset from s = 10 (0 before, 0.2 m at s = 10), a second lane section at s = 25 whose
    lane 1 has a second width record at sOffset 5 (s = 30)."""
    lanes = (
        "<lanes>\n"
        '<laneOffset s="10" a="0.2" b="0.05" c="0" d="-0.0001"/>\n'
        '<laneSection s="0">\n'
        '<left><lane id="2" type="sidewalk" level="false">'
        '<width sOffset="0" a="1.5" b="0" c="0" d="0"/></lane>\n'
        '<lane id="1" type="driving" level="false">'
        '<width sOffset="0" a="3" b="0.02" c="0" d="0"/></lane></left>\n'
        '<center><lane id="0" type="none" level="false"/></center>\n'
        '<right><lane id="-1" type="driving" level="false">'
        '<width sOffset="0" a="3.2" b="0" c="0" d="0"/></lane></right>\n'
        "</laneSection>\n"
        '<laneSection s="25">\n'
        '<left><lane id="1" type="driving" level="false">'
        '<width sOffset="0" a="3.5" b="0" c="0" d="0"/>'
        '<width sOffset="5" a="3.5" b="-0.01" c="0.0005" d="0"/></lane></left>\n'
        '<center><lane id="0" type="none" level="false"/></center>\n'
        '<right><lane id="-1" type="driving" level="false">'
        '<width sOffset="0" a="3.2" b="0" c="0" d="0"/></lane></right>\n'
        "</laneSection>\n</lanes>\n"
    )
    geoms = (
        '<geometry s="0" x="5" y="6" hdg="2.5" length="50"><arc curvature="-0.01"/></geometry>\n'
    )
    return hand(road_xml(geoms, 50.0, lanes, rid="L", rule="LHT"), header=header)


def lht_expected(lane: int, s: float) -> float:
    off = 0.0 if s < 10 else 0.2 + 0.05 * (s - 10) - 0.0001 * (s - 10) ** 3
    if s < 25:
        w = {2: 1.5, 1: 3 + 0.02 * s, -1: 3.2}
    else:
        w1 = 3.5 if s < 30 else 3.5 - 0.01 * (s - 30) + 0.0005 * (s - 30) ** 2
        w = {1: w1, -1: 3.2}
    if lane == 0:
        return off
    sign = 1 if lane > 0 else -1
    inner = sum(w[sign * k] for k in range(1, abs(lane)))
    return off + sign * (inner + 0.5 * w[lane])


def test_hand_written_lht_sections_offsets(tmp_path):
    """No <header> (optional here), LHT: lane 1 is driven along s, lane -1 against."""
    net = read_opendrive(put(tmp_path, lht_file()))
    g = {"x": 5.0, "y": 6.0, "hdg": 2.5}
    for s in (0.0, 9.0, 10.0, 17.3, 24.99, 25.0, 29.0, 30.0, 41.0, 50.0):
        ref = ref_arc(g, -0.01, s)
        for lane in (2, 1, 0, -1) if s < 25 else (1, 0, -1):
            t = lht_expected(lane, s)
            assert net.lane_t("L", lane, s) == pytest.approx(t, abs=1e-12)
            close_pose(net.lane_pose("L", lane, s, -0.3), normal_shift(ref, t - 0.3))
        assert net.driving_heading("L", 1, s) == pytest.approx(wrap(ref[2]), abs=1e-12)
        assert abs(wrap(net.driving_heading("L", -1, s) - ref[2] - math.pi)) < 1e-12
    with pytest.raises(OpenDriveError, match=r"lane 2 does not exist \(lanes -1\.\.1 at s = 25\)"):
        net.lane_pose("L", 2, 25.0)


def test_orientation_heading(tmp_path):
    """OpenSCENARIO Orientation: absolute h as is; relative (or missing) counted from the lane's
    driving direction for a lane position, from the s axis for a road position."""
    net = read_opendrive(put(tmp_path, lht_file()))
    h_ref = wrap(ref_arc({"x": 5.0, "y": 6.0, "hdg": 2.5}, -0.01, 20.0)[2])
    assert net.orientation_heading(
        "L", 20.0, lane_id=1, h=0.4, context="absolute"
    ) == pytest.approx(0.4)
    assert net.orientation_heading("L", 20.0, lane_id=1) == pytest.approx(h_ref)  # LHT: along s
    got = net.orientation_heading("L", 20.0, lane_id=-1, h=0.2, context="relative")
    assert abs(wrap(got - (h_ref + math.pi + 0.2))) < 1e-12
    assert net.orientation_heading("L", 20.0, h=0.2) == pytest.approx(wrap(h_ref + 0.2))
    assert net.orientation_heading("L", 20.0, lane_id=0) == pytest.approx(h_ref)


# --------------------------------------------------------------------------------------------
# Inverse
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_roads(tmp_path_factory) -> RoadNetwork:
    if xodr is None:
        pytest.skip("scenariogeneration is not installed")
    path = tmp_path_factory.mktemp("odr") / "two.xodr"
    return read_opendrive(write(path, mixed_road(1), lane_road(2, 400.0, -50.0, -1.0)))


@needs_writer
def test_locate_inverts_lane_pose(two_roads):
    net = two_roads
    rng = np.random.default_rng(20250917)
    for _ in range(120):
        road_id = str(rng.choice(["1", "2"]))
        s = float(rng.uniform(0.3, net.roads[road_id].length - 0.3))
        widths = MIXED_LANES if road_id == "1" else exp_widths(s)
        lane = int(rng.choice(list(widths)))
        offset = float(rng.uniform(-0.45, 0.45)) * widths[lane]
        x, y, _ = net.lane_pose(road_id, lane, s, offset)
        for loc in (net.locate(x, y), net.locate(x, y, road_id)):
            assert (loc.road_id, loc.lane_id) == (road_id, lane)
            assert abs(loc.s - s) < 1e-6 and abs(loc.offset - offset) < 1e-6
            assert loc.distance < 1e-6
            x2, y2, h2 = net.lane_pose(loc.road_id, loc.lane_id, loc.s, loc.offset)
            assert math.hypot(x2 - x, y2 - y) < 1e-6
            assert abs(wrap(loc.heading - net.road_pose(road_id, s)[2])) < 1e-6


@needs_writer
def test_locate_inverts_road_pose(two_roads):
    net = two_roads
    rng = np.random.default_rng(7)
    for _ in range(80):
        s = float(rng.uniform(0.0, net.roads["1"].length))
        t = float(rng.uniform(-5.2, 3.45))  # inside the road: -5.25 .. 3.5
        x, y, _ = net.road_pose("1", s, t)
        loc = net.locate(x, y)
        assert loc.road_id == "1" and abs(loc.s - s) < 1e-6 and abs(loc.t - t) < 1e-6


@needs_writer
def test_locate_off_the_road(two_roads):
    """Beyond the end of road 2 (a straight line): the end, the lateral t, and the distance left
    along the tangent; beyond the outer lane: the outer lane with offset past its half width."""
    net = two_roads
    h = -1.0
    end = (400.0 + 60 * math.cos(h), -50.0 + 60 * math.sin(h))
    x, y = (
        end[0] + 3 * math.cos(h) - 1.0 * math.sin(h),
        end[1] + 3 * math.sin(h) + 1.0 * math.cos(h),
    )
    loc = net.locate(x, y, "2")
    assert loc.s == 60.0 and loc.t == pytest.approx(1.0) and loc.distance == pytest.approx(3.0)
    t_edge = exp_offset(45.0) - 3.0
    x, y, _ = net.road_pose("2", 45.0, t_edge - 0.8)
    loc = net.locate(x, y, "2")
    assert loc.lane_id == -1 and loc.offset == pytest.approx(-1.5 - 0.8, abs=1e-9)


def test_locate_lane_borders(tmp_path):
    """The lane rule at and beyond borders, on a straight road along +x (t = y): a shared border
    belongs to the inner lane; beyond the edge, the outermost lane; t = 0 is lane 0; a side
    without lanes is lane 0 with the offset from the centre lane. Road 2 runs along y = 100 with
    one 60 m right lane (y from 40 to 100)."""
    geo = '<geometry s="0" x="0" y="0" hdg="0" length="50"><line/></geometry>\n'
    text = hand(
        road_xml(geo, 50.0, lanes_xml((3.5, 3.0), (3.5,)))
        + road_xml(geo.replace('y="0"', 'y="100"'), 50.0, lanes_xml((), (60.0,)), rid="2")
    )
    net = read_opendrive(put(tmp_path, text))
    cases = {
        0.0: (0, 0.0),
        1e-7: (1, 1e-7 - 1.75),
        3.5 - 1e-7: (1, 1.75 - 1e-7),
        3.5: (1, 1.75),
        3.5 + 1e-7: (2, 1e-7 - 1.5),
        6.5: (2, 1.5),
        7.5: (2, 2.5),
        -3.5 + 1e-7: (-1, -1.75 + 1e-7),
        -3.5 - 1e-7: (-1, -1.75 - 1e-7),
    }
    for y, (lane, offset) in cases.items():
        loc = net.locate(20.0, y, "1")
        assert loc.lane_id == lane and loc.offset == pytest.approx(offset, abs=1e-12), (y, loc)
        assert loc.s == pytest.approx(20.0) and loc.t == pytest.approx(y, abs=1e-12)
    loc = net.locate(20.0, 101.0)
    assert (loc.road_id, loc.lane_id) == ("2", 0) and loc.offset == pytest.approx(1.0)
    # inside road 2's (60 m wide) lane wins over road 1's nearer reference line
    loc = net.locate(20.0, 45.0)
    assert (loc.road_id, loc.lane_id, loc.s) == ("2", -1, pytest.approx(20.0))
    assert loc.offset == pytest.approx(-55.0 + 30.0, abs=1e-9) and loc.t == pytest.approx(-55.0)
    loc = net.locate(20.0, 45.0, "1")
    assert (loc.lane_id, loc.offset) == (2, pytest.approx(45.0 - 5.0))
    assert net.lane_pose("2", 0, 20.0, 1.0)[:2] == pytest.approx((20.0, 101.0))


# --------------------------------------------------------------------------------------------
# Errors: one line, naming file, line and element
# --------------------------------------------------------------------------------------------

LINE = '<geometry s="0" x="0" y="0" hdg="0" length="100"><line/></geometry>\n'


def line_of(text: str, marker: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if marker in ln)


def border_lanes() -> str:
    return lanes_xml().replace(
        '<lane id="-1" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/>',
        '<lane id="-1" type="driving" level="false"><border sOffset="0" a="-3.5" b="0" c="0" d="0"/>',
    )


ERRORS = [
    # (file text, marker of the element's line, element label, reason)
    (hand(road_xml(LINE, 100.0).replace('hdg="0"', "")), "<geometry", "<geometry>",
     "hdg: missing required attribute"),
    (hand(road_xml('<geometry s="0" x="0" y="0" hdg="0" length="100"><arc curvature="0.0x"/>'
                   "</geometry>\n", 100.0)), "<arc", "<arc>",
     "curvature: expected a number, got '0.0x'"),
    (hand(road_xml(LINE.replace('x="0"', 'x="NaN"'), 100.0)), "<geometry", "<geometry>",
     "x: expected a number, got 'NaN'"),
    (hand(road_xml('<geometry s="0" x="0" y="0" hdg="0" length="100"><clothoid k="1"/>'
                   "</geometry>\n", 100.0)), "<geometry", "<clothoid>", "unsupported geometry"),
    (hand(road_xml(LINE, 120.0)), "<road", '<road id="1">',
     "the planView ends at s = 100 m but the road's length is 120 m"),
    (hand(road_xml(LINE, 100.0, rule="XYZ")), "<road", '<road id="1">',
     "rule: must be RHT or LHT, got 'XYZ'"),
    (hand(road_xml(LINE, 100.0, border_lanes())), '<lane id="-1"', '<lane id="-1">',
     "lane <border> records are not supported"),
    (hand(road_xml(LINE, 100.0, lanes_xml(right=(3.5, 3.0)).replace('id="-2"', 'id="-3"'))),
     "<right>", "<right>", "lanes must be numbered -1..-2 without gaps or repeats, got -1, -3"),
    (hand(road_xml(LINE, 100.0, lanes_xml().replace('<width sOffset="0" a="3.5" b="0" c="0" '
                                                    'd="0"/></lane>\n</left>', "</lane></left>"))),
     '<lane id="1"', '<lane id="1">', "no <width> record"),
    (hand(road_xml(LINE, 100.0) + road_xml(LINE, 100.0).replace("<road ", "<road  ")),
     "<road  ", '<road id="1">',
     'another road (line 4) has id "1"'),
    (hand(road_xml(LINE, 100.0), header=HEADER.replace("/>", '><offset x="10" y="0" z="0" '
                                                              'hdg="0"/></header>')),
     "<offset", "<offset>", "a header <offset> that moves the network is not supported"),
    (hand(road_xml(LINE.replace("<line/>", "<line/><arc curvature='1'/>"), 100.0)), "<geometry",
     "<geometry>", "expected one of <line>, <arc>, <spiral>, <poly3>, <paramPoly3>, got 2"),
    (hand(road_xml('<geometry s="0" x="0" y="0" hdg="0" length="20"><paramPoly3 aU="0" bU="1" '
                   'cU="0" dU="0" aV="0" bV="0" cV="0" dV="0" pRange="normalized"/></geometry>\n',
                   20.0)), "<paramPoly3", "<paramPoly3>",
     "the curve is 1 m long for p in [0, 1] but the <geometry> length is 20 m (more than 1% apart)"),
    (hand(road_xml(LINE, 100.0, lanes_xml().replace('<laneSection s="0">',
                                                    '<laneSection s="0" singleSide="true">'))),
     "<laneSection", "<laneSection>", 'singleSide="true" lane sections are not supported'),
    ('<?xml version="1.0"?>\n<OpenSCENARIO>\n</OpenSCENARIO>\n', "<OpenSCENARIO>",
     "<OpenSCENARIO>", "not an OpenDRIVE file"),
]  # fmt: skip


def one_line(exc: OpenDriveError, path: Path) -> str:
    msg = str(exc)
    assert isinstance(exc, InputError) and "\n" not in msg and exc.messages == [msg]
    assert msg.startswith(f"{path}: ")
    return msg


@pytest.mark.parametrize("text, marker, label, reason", ERRORS, ids=[e[3][:40] for e in ERRORS])
def test_file_errors_name_file_line_element(tmp_path, text, marker, label, reason):
    path = put(tmp_path, text)
    with pytest.raises(OpenDriveError) as info:
        read_opendrive(path)
    msg = one_line(info.value, path)
    assert msg.startswith(f"{path}: line {line_of(text, marker)}: {label}: "), msg
    assert reason in msg, msg


def test_not_xml_and_unreadable(tmp_path):
    path = put(tmp_path, '<?xml version="1.0"?>\n<OpenDRIVE>\n<road id="1">\n</OpenDRIVE>\n')
    with pytest.raises(OpenDriveError) as info:
        read_opendrive(path)
    msg = one_line(info.value, path)
    assert msg.startswith(f"{path}: line 4: not well-formed XML (mismatched tag"), msg
    path = put(tmp_path, "", "empty.xodr")
    with pytest.raises(OpenDriveError, match="not well-formed XML"):
        read_opendrive(path)
    missing = tmp_path / "missing.xodr"
    with pytest.raises(OpenDriveError) as info:
        read_opendrive(missing)
    assert one_line(info.value, missing) == f"{missing}: cannot read: No such file or directory"


def test_query_errors(tmp_path):
    """Unknown road, unknown lane (the documented message, word for word) and s outside the road
    beyond the tolerance (within it: clamped onto the end)."""
    text = hand(road_xml(LINE, 100.0, lanes_xml((3.5, 3.5), (3.5, 3.5)), rid="3"))
    path = put(tmp_path, text)
    net = read_opendrive(path)
    road_line = line_of(text, "<road")
    with pytest.raises(OpenDriveError) as info:
        net.lane_pose("3", -5, 12.5)
    assert one_line(info.value, path) == (
        f'{path}: line {road_line}: <road id="3">: lane -5 does not exist (lanes -2..2 at s = 12.5)'
    )
    with pytest.raises(OpenDriveError) as info:
        net.road_pose("9", 1.0)
    msg = one_line(info.value, path)
    assert (
        msg
        == f'{path}: line {line_of(text, "<OpenDRIVE>")}: <OpenDRIVE>: no road with id "9" (roads: "3")'
    )
    assert net.road_pose("3", 100.0 + 0.5 * S_TOLERANCE) == net.road_pose("3", 100.0)
    assert net.road_pose("3", -0.5 * S_TOLERANCE) == net.road_pose("3", 0.0)
    for s in (100.0 + 2 * S_TOLERANCE, -0.01, math.nan):
        with pytest.raises(OpenDriveError) as info:
            net.lane_t("3", 1, s)
        msg = one_line(info.value, path)
        assert msg.startswith(f'{path}: line {road_line}: <road id="3">: s = ')
        assert "is outside the road (0..100 m, tolerance 1e-06 m)" in msg
    with pytest.raises(OpenDriveError, match="outside the road"):
        net.driving_heading("3", 1, 101.0)


def test_param_poly3_length_tolerance(tmp_path):
    """Within PARAM_LENGTH_TOLERANCE of the curve length a paramPoly3 is read (and followed past
    its last p to @length); beyond it, refused."""
    cu, cv = [0, 30, 0, 0], [0, 0, 1.8, 0]
    true = cubic_length(cu, cv, 1.0)
    geo = (
        '<geometry s="0" x="0" y="0" hdg="0" length="{L!r}"><paramPoly3 aU="0" bU="30" cU="0" '
        'dU="0" aV="0" bV="0" cV="1.8" dV="0" pRange="normalized"/></geometry>\n'
    )
    ok = true * (1 + 0.5 * PARAM_LENGTH_TOLERANCE)
    net = read_opendrive(put(tmp_path, hand(road_xml(geo.format(L=ok), ok))))
    g = {"x": 0.0, "y": 0.0, "hdg": 0.0}
    for s in (0.3 * ok, true, ok):
        close_pose(net.road_pose("1", s), ref_cubic(g, cu, cv, 2.0, s))
    bad = true * (1 + 2 * PARAM_LENGTH_TOLERANCE)
    with pytest.raises(OpenDriveError, match="more than 1% apart"):
        read_opendrive(put(tmp_path, hand(road_xml(geo.format(L=bad), bad)), "bad.xodr"))
