"""The validation set of real crash tests (crashviz.analysis.validation, crashviz validation).

The data: all 25 tests, a source for every table and row, the unit conversion against independent
constants, bad input named by file and field. The physics by laws: impulse and momentum of the
barrier runs, conservation in the car-to-car runs, mirror symmetry of the frame conversion, and
Brach's model (which the sliding branch must equal below the critical ratio) by an independent
vector implementation. The frame inference of the data file is checked against the published
critical impulse ratios, not assumed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from crashviz.analysis.validation import (
    PREDICTION_FRICTION,
    ROWS,
    _barrier_states,
    _from_sae,
    _geometric,
    _si,
    _vehicle_states,
    brach_critical_ratio,
    data_file,
    load_crash_tests,
    markdown_tables,
    run_validation,
    sign_convention_check,
    validation_summary,
)
from crashviz.cli.main import main
from crashviz.core import units
from crashviz.core.errors import InputError
from crashviz.io.openscenario import IMPORT_DEFAULTS
from crashviz.model.impact import impact
from crashviz.model.vehicle import outline_world

# The 25 tests as listed in the two papers (typed here, not read from the data file).
IIHS = {
    "CF10017", "CF10023", "CF11016", "CF10020", "CF10028", "CF11002", "CF11004", "CF11012",
    "CF11013", "CEN1212", "CEN1204", "CF10001", "CEN1205", "CF10005", "CF10024", "CF11005",
    "CF11014", "CF10002", "CEN1203", "CF11011", "CF11015",
}  # fmt: skip
NHTSA = {"4363", "4364", "4438", "4474"}


@pytest.fixture(scope="module")
def data():
    return load_crash_tests()


@pytest.fixture(scope="module")
def rows(data):
    return run_validation(data)


# --------------------------------------------------------------------------------------------
# The data
# --------------------------------------------------------------------------------------------


def test_all_25_tests_are_present(data, rows):
    assert {t.id for t in data.barrier} == IIHS
    assert {t.id for t in data.vehicle_tests} == NHTSA
    assert [r["test"] for r in rows] == [t.id for t in data.barrier] + [
        t.id for t in data.vehicle_tests
    ]
    assert {r["kind"] for r in rows if r["test"] in IIHS} == {"barrier"}
    assert {r["kind"] for r in rows if r["test"] in NHTSA} == {"vehicle"}


def test_every_table_and_row_names_a_cited_source():
    raw = tomllib.loads(data_file().read_text())
    sources = raw["sources"]
    assert "2019-01-0418" in sources["beauchamp2019"]["citation"]
    assert "2006-01-0908" in sources["rose2006"]["citation"]
    for s in sources.values():
        assert "joe-cormier/pycrash" in s["transcription"]
    items = [raw["barrier"], raw["barrier"]["mass_properties"], *raw["barrier"]["tests"]]
    items += [*raw["vehicles"], *raw["vehicle_tests"]]
    for item in items:
        assert item["source"] in sources, item
    # every number of a row is in a key that names its unit (or is dimensionless)
    dimensionless = {"restitution", "critical_impulse_ratio"}
    for t in [*raw["barrier"]["tests"], *raw["vehicles"], *raw["vehicle_tests"]]:
        for k, v in t.items():
            if isinstance(v, int | float) or isinstance(v, list) and k != "vehicles":
                assert k in dimensionless or any(
                    k.endswith(s)
                    for s in (
                        "_ft",
                        "_in",
                        "_fps",
                        "_mph",
                        "_deg",
                        "_deg_s",
                        "_lb",
                        "_slug_ft2",
                        "_pct",
                    )
                ), k


def test_the_repository_copy_is_the_shipped_one():
    # the package data the wheel ships (pyproject package-data) is the file the loader reads
    assert data_file().name == "crash_tests.toml" and data_file().is_file()


def test_unit_constants_against_independent_definitions():
    # international yard and pound (1959), statute mile, standard gravity 32.174 ft/s^2
    assert units.FT * 3 == pytest.approx(0.9144, abs=1e-15)
    assert units.INCH * 12 == pytest.approx(units.FT, abs=1e-15)
    assert units.MPH == pytest.approx(5280 * units.FT / 3600, rel=1e-15)
    assert units.LBF == pytest.approx(4.4482216152605, rel=1e-15)  # NIST SP 811
    assert units.SLUG_FT2 == pytest.approx(1.3558179483314, rel=1e-12)  # NIST: 1.355818 kg m^2
    assert units.LBF / units.FT == pytest.approx(14.593902937, rel=1e-10)  # one slug in kg
    # the data file's rule "mass = weight / g, g = 32.174 ft/s^2" agrees to 2e-6
    slug_mass = 3574.2 / 32.174 * (units.LBF / units.FT)
    assert _si("weight_lb", 3574.2) == pytest.approx(slug_mass, rel=2e-6)
    assert _si("speed_fps", 58.69) == pytest.approx(58.69 * 0.3048, rel=1e-15)
    assert _si("speed_mph", 35.0) == pytest.approx(35 * 1609.344 / 3600, rel=1e-15)
    assert _si("yaw_rate_change_deg_s", 180.0) == pytest.approx(math.pi, rel=1e-15)
    assert _si("impulse_ratio_pct", 97.5) == pytest.approx(0.975)
    assert _si("restitution", 0.15) == 0.15
    assert _from_sae(math.radians(30.0)) == pytest.approx(-math.radians(30.0))


def test_published_units_survive_into_the_rows(rows):
    r = next(r for r in rows if r["test"] == "CF10024")
    p = r["published"]
    # listed dv is not hypot(dvx, dvy) for this test (the data file's note): both reported
    assert p["delta_v_fps"] == 51.1
    assert p["delta_v_hypot_fps"] == pytest.approx(math.hypot(54.38, 9.01))
    assert p["delta_v_kmh"] == pytest.approx(51.1 * 0.3048 * 3.6)
    v = next(r for r in rows if r["test"] == "4363")
    assert v["published"]["vehicles"][0]["delta_v_mph"] == pytest.approx(39.5)
    assert v["published"]["vehicles"][0]["delta_v_kmh"] == pytest.approx(39.5 * 1.609344)


def _write(tmp_path, text):
    p = tmp_path / "tests.toml"
    p.write_text(text)
    return p


def test_bad_data_names_the_file_and_the_field(tmp_path):
    text = data_file().read_text()
    bad = text.replace("d1_ft = 4.6\n", 'd1_ft = "4.6"\n', 1).replace(
        'vehicles = ["HondaAccord", "ChevyBlazer"]', 'vehicles = ["HondaAccord", "Blazer"]'
    )
    p = _write(tmp_path, bad.replace('source = "rose2006"\n', 'source = "rose"\n', 1))
    with pytest.raises(InputError) as exc:
        load_crash_tests(p)
    msgs = exc.value.messages
    assert all(m.startswith(str(p)) for m in msgs)
    assert any("barrier.tests[0].d1_ft: must be a finite number" in m for m in msgs), msgs
    assert any("vehicle_tests[0].vehicles[1]: unknown vehicle 'Blazer'" in m for m in msgs), msgs
    assert any("vehicles[0].source: unknown source 'rose'" in m for m in msgs), msgs
    p = _write(tmp_path, text.replace("cg_ic_ft = [2.6, 5.7]", "cg_ic_ft = [2.6]"))
    with pytest.raises(InputError, match=r"vehicle_tests\[0\]\.cg_ic_ft: must be a list of 2"):
        load_crash_tests(p)
    p = _write(tmp_path, text.replace("speed_fps = 58.69\n", "speed_fps = -58.69\n", 1))
    with pytest.raises(InputError, match=r"barrier\.tests\[0\]\.speed_fps: must be > 0"):
        load_crash_tests(p)


# --------------------------------------------------------------------------------------------
# Laws: barrier
# --------------------------------------------------------------------------------------------


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def test_barrier_impulse_is_the_momentum_change_and_the_barrier_gets_nothing(data, rows):
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    for t, r in zip(data.barrier, rows, strict=False):
        car, wall, poi, plane = _barrier_states(t, m, inertia)
        for variant in ("ks_critical", "brach_critical"):
            c = r["crashviz"][variant]
            res = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=c["friction"],
            )  # fmt: skip
            p = np.array(res.impulse)
            np.testing.assert_allclose(m * np.array(res.delta_v[0]), p, rtol=1e-12)
            # angular impulse about the CoG: I dw = r x P
            assert inertia * res.delta_omega[0] == pytest.approx(_cross(poi, p), rel=1e-12)
            assert res.delta_v[1] == (0.0, 0.0) and res.delta_omega[1] == 0.0
            assert c["delta_v_m_s"] == pytest.approx(math.hypot(*res.delta_v[0]))
            # friction = mu % of the critical ratio that names the variant
            crit = c["critical_ratio_ks" if variant == "ks_critical" else "critical_ratio_brach"]
            assert c["friction"] == pytest.approx(t.impulse_ratio * crit)
            # a compressive impulse that stops the car rather than accelerating it
            assert res.impulse_tn[1] > 0 and res.delta_v[0][0] < 0


def test_barrier_at_100_pct_of_the_ks_ratio_is_the_full_impact(data, rows):
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    for t, r in zip(data.barrier, rows, strict=False):
        if t.impulse_ratio != 1.0:
            continue
        car, wall, poi, plane = _barrier_states(t, m, inertia)
        full = impact(
            car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
            friction=math.inf,
        )  # fmt: skip
        c = r["crashviz"]["ks_critical"]
        np.testing.assert_allclose(c["delta_v_vector_m_s"], full.delta_v[0], rtol=1e-9, atol=1e-12)
        # the full impact against a fixed barrier leaves the POI with -e times its velocity
        vt, vn = full.rel_velocity_pre_tn
        np.testing.assert_allclose(
            full.rel_velocity_post_tn, (-t.restitution * vt, -t.restitution * vn), atol=1e-9
        )


def _brach_vector(bodies, poi, normal_angle, e, mu):
    """Independent Brach impact in vector form: impulse P = N (n + mu t) on body 1, -P on body 2,
    N from the normal restitution v'_n = -e v_n; returns (dv1, dw1, dv2, dw2, v'_t) and the
    normal response per unit N (the denominator of N, for the root search).

    ``bodies``: [(inverse mass, inverse yaw inertia, cog, velocity, yaw rate)] x 2; n is the unit
    vector at ``normal_angle`` (either direction), t is n turned by -90 deg."""
    n = np.array([math.cos(normal_angle), math.sin(normal_angle)])
    t = np.array([n[1], -n[0]])

    def poi_velocity(b):
        _, _, cog, v, w = b
        r = np.asarray(poi) - cog
        return np.asarray(v) + w * np.array([-r[1], r[0]])

    def response(b, p):
        im, iI, cog, _, _ = b
        r = np.asarray(poi) - cog
        dv = im * p
        dw = iI * _cross(r, p)
        return dv, dw, dv + dw * np.array([-r[1], r[0]])

    u = poi_velocity(bodies[0]) - poi_velocity(bodies[1])
    if u @ n > 0:  # orient n so the contact approaches
        n, t = -n, -t
    d = n + mu * t
    _, _, a1 = response(bodies[0], d)
    _, _, a2 = response(bodies[1], -d)
    big_n = -(1 + e) * (u @ n) / ((a1 - a2) @ n)
    dv1, dw1, _ = response(bodies[0], big_n * d)
    dv2, dw2, _ = response(bodies[1], -big_n * d)
    u_post = u + big_n * (a1 - a2)
    return dv1, dw1, dv2, dw2, u_post @ t, (a1 - a2) @ n


def _root(f, g, lo=-10.0, hi=10.0, n=801):
    """The root of f on [lo, hi] where g (f's denominator) keeps its sign: scan, then bisect."""
    xs = np.linspace(lo, hi, n)
    fs = [f(x) for x in xs]
    gs = [g(x) for x in xs]
    roots = []
    for i in range(n - 1):
        if fs[i] == 0.0 or (fs[i] > 0) != (fs[i + 1] > 0) and (gs[i] > 0) == (gs[i + 1] > 0):
            a, b, fa = xs[i], xs[i + 1], fs[i]
            for _ in range(100):
                mid = 0.5 * (a + b)
                if (f(mid) > 0) == (fa > 0):
                    a, fa = mid, f(mid)
                else:
                    b = mid
            roots.append(0.5 * (a + b))
    assert len(roots) == 1, roots
    return roots[0]


def test_brach_variant_equals_an_independent_brach_model(data, rows):
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    for t, r in zip(data.barrier, rows, strict=False):
        car, wall, poi, plane = _barrier_states(t, m, inertia)
        bodies = [
            (1 / m, 1 / inertia, np.zeros(2), car.velocity, 0.0),
            (0.0, 0.0, np.array(poi), (0.0, 0.0), 0.0),
        ]
        normal = plane + 0.5 * math.pi
        c = r["crashviz"]["brach_critical"]
        # the critical ratio: the mu with no tangential slip left (sign as crashviz's T / N)
        args = (bodies, poi, normal, t.restitution)
        mu0 = _root(
            lambda x, a=args: _brach_vector(*a, x)[4], lambda x, a=args: _brach_vector(*a, x)[5]
        )
        assert abs(mu0) == pytest.approx(c["critical_ratio_brach"], rel=1e-9)
        full = impact(
            car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
            friction=math.inf,
        )  # fmt: skip
        assert brach_critical_ratio(full) == pytest.approx(math.copysign(abs(mu0), full.full_tn[0]))
        # below the KS ratio the sliding branch is Brach's model; at e = 0 and 100 % the two
        # ratios are one and either branch gives the same (the branches meet continuously)
        assert c["sliding"] or (t.restitution == 0 and t.impulse_ratio == 1), t.id
        dv1, dw1, *_ = _brach_vector(
            bodies, poi, normal, t.restitution, math.copysign(c["friction"], full.full_tn[0])
        )
        np.testing.assert_allclose(c["delta_v_vector_m_s"], dv1, rtol=1e-9)
        assert math.radians(c["yaw_rate_change_ccw_deg_s"]) == pytest.approx(dw1, rel=1e-9)
    # with e = 0 the two critical ratios are one (Brach and Kudlich-Slibar coincide)
    for r in rows:
        if r["kind"] == "barrier" and r["inputs"]["restitution"] == 0:
            c = r["crashviz"]["ks_critical"]
            assert c["critical_ratio_ks"] == pytest.approx(c["critical_ratio_brach"], rel=1e-12)


def test_barrier_mirror_image_mirrors_the_delta_v(data):
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    for t in data.barrier:
        out = []
        for sign in (1.0, -1.0):
            car, wall, poi, plane = _barrier_states(t, m, inertia, sign)
            full = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=math.inf,
            )  # fmt: skip
            mu = t.impulse_ratio * abs(brach_critical_ratio(full))
            res = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=mu,
            )  # fmt: skip
            out.append((res.delta_v[0], res.delta_omega[0]))
        (a, wa), (b, wb) = out
        assert b[0] == pytest.approx(a[0], rel=1e-12) and b[1] == pytest.approx(-a[1], rel=1e-12)
        assert wb == pytest.approx(-wa, rel=1e-12)


def test_barrier_gamma_is_read_as_the_normal_in_the_sense_of_phi(data, rows):
    # The data file reads gamma as the impact-plane normal, in the sense of phi. The published
    # delta-v of the tests with restitution (where the analysts' fitted model and the plane
    # matter most) decide between that reading and the others: check, do not assume.
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    tests = [t for t in data.barrier if t.restitution > 0 or t.impulse_ratio < 1]

    def mean_dev(plane_of):
        devs = []
        for t in tests:
            car, wall, poi, _ = _barrier_states(t, m, inertia)
            plane = plane_of(t)
            full = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=math.inf,
            )  # fmt: skip
            if full.separating:
                return math.inf
            mu = t.impulse_ratio * abs(brach_critical_ratio(full))
            res = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=mu,
            )  # fmt: skip
            devs.append(abs(res.delta_v_abs[0] / units.FT - math.hypot(
                t.published["delta_v_x_fps"], t.published["delta_v_y_fps"])))  # fmt: skip
        return float(np.mean(devs))

    chosen = mean_dev(lambda t: _from_sae(t.gamma) - 0.5 * math.pi)
    others = [
        mean_dev(lambda t: _from_sae(t.gamma)),  # gamma as the tangent
        mean_dev(lambda t: -_from_sae(t.gamma)),  # the tangent, opposite sense
        mean_dev(lambda t: -_from_sae(t.gamma) - 0.5 * math.pi),  # the normal, opposite sense
    ]
    assert chosen < 0.5 * min(others), (chosen, others)


# --------------------------------------------------------------------------------------------
# Laws: vehicle to vehicle
# --------------------------------------------------------------------------------------------


def _momenta(states, dv, dw):
    p = np.zeros(2)
    h = 0.0
    for s, d, w in zip(states, dv, dw, strict=True):
        v = np.array(s.velocity) + np.array(d)
        p += s.mass * v
        h += s.mass * _cross(s.position, v) + s.yaw_inertia * (s.yaw_rate + w)
    return p, h


def test_vehicle_runs_conserve_momentum_and_angular_momentum(data):
    for t in data.vehicle_tests:
        v1, v2, poi, plane = _vehicle_states(t)
        p0, h0 = _momenta((v1, v2), [(0, 0), (0, 0)], [0, 0])
        for mu in (math.inf, abs(t.critical_impulse_ratio)):
            res = impact(
                v1, v2, poi=poi, contact_plane_angle=plane, restitution=t.restitution, friction=mu
            )
            p1, h1 = _momenta((v1, v2), res.delta_v, res.delta_omega)
            scale = np.linalg.norm(p0)
            np.testing.assert_allclose(p1, p0, atol=1e-12 * scale)
            assert h1 == pytest.approx(h0, abs=1e-12 * scale * 5)
            assert res.energy_loss >= 0.0


def test_vehicle_mirror_image_mirrors_the_delta_v(data):
    for t in data.vehicle_tests:
        out = []
        for s in (1.0, -1.0):
            v1, v2, poi, plane = _vehicle_states(t, (s, s, s))
            out.append(
                impact(
                    v1,
                    v2,
                    poi=poi,
                    contact_plane_angle=plane,
                    restitution=t.restitution,
                    friction=abs(t.critical_impulse_ratio),
                )  # fmt: skip
            )
        a, b = out
        for i in range(2):
            assert b.delta_v[i][0] == pytest.approx(a.delta_v[i][0], rel=1e-9)
            assert b.delta_v[i][1] == pytest.approx(-a.delta_v[i][1], rel=1e-9)
            assert b.delta_omega[i] == pytest.approx(-a.delta_omega[i], rel=1e-9)


def test_the_frame_inference_reproduces_the_published_critical_ratios(data):
    # The data file infers that every angle of a test is in one (the SAE, clockwise) sense.
    # Check: that reading alone reproduces the analysts' critical impulse ratios (published to
    # two decimals), in sign too; every mixed reading misses them.
    check = sign_convention_check(data)
    one_sense = [c for c in check if c["signs"] == [1.0, 1.0, 1.0]]
    mixed = [c for c in check if c["signs"] != [1.0, 1.0, 1.0]]
    assert len(one_sense) == 4 and len(mixed) == 12
    for c in one_sense:
        assert not c["separating"]
        # the sign agrees as well (crashviz's T / N with its POI frame of docs/conventions.md)
        assert c["critical_ratio_brach"] == pytest.approx(c["published_critical_ratio"], abs=0.01)
    for c in mixed:
        assert (
            c["separating"]
            or abs(abs(c["critical_ratio_brach"]) - abs(c["published_critical_ratio"])) > 0.2
        )


def test_critical_ratio_variant_is_brachs_model_and_lands_on_the_published_results(data, rows):
    # Friction at the published critical ratio puts crashviz in its sliding branch, which is
    # Brach's model (T = mu N, normal restitution): the analysts' model with their inputs. So the
    # published results must come back up to the rounding of those inputs (ratios to 0.01,
    # lengths to 0.1 ft, angles to 0.1 deg): a loose sanity bound, not a fit.
    for t in data.vehicle_tests:
        r = next(r for r in rows if r["test"] == t.id)
        c = r["crashviz"]["critical_ratio"]
        assert c["sliding"]
        v1, v2, poi, plane = _vehicle_states(t)
        bodies = [
            (1 / s.mass, 1 / s.yaw_inertia, np.array(s.position), s.velocity, 0.0) for s in (v1, v2)
        ]
        full = impact(
            v1, v2, poi=poi, contact_plane_angle=plane, restitution=t.restitution, friction=math.inf
        )
        mu = math.copysign(abs(t.critical_impulse_ratio), full.full_tn[0])
        dv1, dw1, dv2, dw2, *_ = _brach_vector(
            bodies, poi, plane + 0.5 * math.pi, t.restitution, mu
        )
        for i, (dv, dw) in enumerate(((dv1, dw1), (dv2, dw2))):
            assert c["vehicles"][i]["delta_v_m_s"] == pytest.approx(np.hypot(*dv), rel=1e-9)
            assert math.radians(c["vehicles"][i]["yaw_rate_change_ccw_deg_s"]) == pytest.approx(
                dw, rel=1e-9
            )
        for d in r["deviation"]["critical_ratio"]["vehicles"]:
            assert abs(d["delta_v_kmh"]) < 0.5 and abs(d["yaw_rate_change_deg_s"]) < 3.0
        # and the full impact, which also reverses the tangential slip by e, lies further off
        full_dev = r["deviation"]["full"]["vehicles"]
        assert max(abs(d["delta_v_kmh"]) for d in full_dev) > 0.5


def _inside(point, outline):
    poly = np.asarray(outline)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        if _cross(b - a, np.asarray(point) - a) < -1e-12:
            return False
    return True


def test_geometric_poi_lies_in_both_outlines(data, rows):
    for t in data.vehicle_tests:
        r = next(r for r in rows if r["test"] == t.id)
        geo = r["crashviz"]["geometric"]
        v1, v2, *_ = _vehicle_states(t)
        assert geo["contact"] and geo["overlap_area_m2"] > 0
        for spec, s in zip(t.vehicles, (v1, v2), strict=True):
            o = outline_world(spec.length, spec.width, spec.cog_to_front, *s.position, s.heading)
            assert _inside(geo["poi_m"], o)
        assert geo["poi_distance_m"] == pytest.approx(math.hypot(*geo["poi_m"]))
        assert -90.0 < geo["plane_angle_difference_deg"] <= 90.0


def test_geometric_rule_without_overlap_says_so(data):
    t = dataclasses.replace(data.vehicle_tests[0], cg_ic=(20.0, 20.0))
    v1, v2, poi, plane = _vehicle_states(t)
    geo = _geometric(t, v1, v2, poi, plane)
    assert geo["contact"] is False and geo["poi_m"] is None and geo["full"] is None
    assert "do not overlap" in geo["note"]


# --------------------------------------------------------------------------------------------
# The two rows: re-run with the analysts' fit, prediction with crashviz's friction limit
# --------------------------------------------------------------------------------------------


def _refitted(data, factor):
    """The data with every published impulse ratio (barrier mu %, vehicle critical ratio) scaled
    by ``factor``; nothing else changed."""
    barrier = tuple(
        dataclasses.replace(
            t,
            impulse_ratio=t.impulse_ratio * factor,
            published={
                **t.published,
                "impulse_ratio_pct": t.published["impulse_ratio_pct"] * factor,
            },
        )
        for t in data.barrier
    )
    vehicle_tests = tuple(
        dataclasses.replace(t, critical_impulse_ratio=t.critical_impulse_ratio * factor)
        for t in data.vehicle_tests
    )
    return dataclasses.replace(data, barrier=barrier, vehicle_tests=vehicle_tests)


def test_the_prediction_does_not_read_the_published_impulse_ratio(data, rows):
    # a law: whatever impulse ratio the analysts published, the prediction row is the same; the
    # rows that use it (the re-run, and ks_critical, which is mu % of crashviz's own critical
    # ratio) move with it
    for factor in (0.6, 0.8):  # below 1: every ks_critical run slides, so each must move
        other = run_validation(_refitted(data, factor))
        s, so = validation_summary(rows), validation_summary(other)
        for r, o in zip(rows, other, strict=True):
            assert o["crashviz"]["prediction"] == r["crashviz"]["prediction"]
            assert o["deviation"]["prediction"] == r["deviation"]["prediction"]
        assert so["prediction"] == s["prediction"]
        for kind in ("barrier", "vehicle"):
            assert so["rerun"][kind]["delta_v_kmh"] != s["rerun"][kind]["delta_v_kmh"]
        moved = [
            o["crashviz"]["ks_critical"]["delta_v_m_s"]
            != r["crashviz"]["ks_critical"]["delta_v_m_s"]
            for r, o in zip(rows, other, strict=True)
            if r["kind"] == "barrier"
        ]
        assert all(moved)


def test_the_prediction_is_crashvizs_model_at_the_stated_friction(data):
    m, inertia = data.barrier_mass, data.barrier_yaw_inertia
    assert PREDICTION_FRICTION == IMPORT_DEFAULTS["friction"]  # crashviz's default, not a new one
    for mu in (0.3, PREDICTION_FRICTION, 2.5, math.inf):
        rows = run_validation(data, friction=mu)
        for t, r in zip(data.barrier, rows, strict=False):
            c = r["crashviz"]["prediction"]
            car, wall, poi, plane = _barrier_states(t, m, inertia)
            res = impact(
                car, wall, poi=poi, contact_plane_angle=plane, restitution=t.restitution,
                friction=mu,
            )  # fmt: skip
            np.testing.assert_allclose(c["delta_v_vector_m_s"], res.delta_v[0], rtol=1e-12)
            assert c["friction"] == (None if mu == math.inf else mu)
            # the friction limit binds exactly where the full impact needs more than mu
            assert c["sliding"] == (c["critical_ratio_ks"] > mu)
            if c["sliding"]:
                assert abs(c["impulse_ratio"]) == pytest.approx(mu, rel=1e-9)
        for t, r in zip(data.vehicle_tests, rows[len(data.barrier) :], strict=True):
            v1, v2, poi, plane = _vehicle_states(t)
            res = impact(
                v1, v2, poi=poi, contact_plane_angle=plane, restitution=t.restitution, friction=mu
            )
            for i in range(2):
                got = r["crashviz"]["prediction"]["vehicles"][i]["delta_v_m_s"]
                assert got == pytest.approx(res.delta_v_abs[i], rel=1e-12)
            if mu == math.inf:
                assert r["crashviz"]["prediction"] == r["crashviz"]["full"]
    # no other variant depends on the stated friction
    a, b = run_validation(data, friction=0.3), run_validation(data, friction=math.inf)
    for ra, rb in zip(a, b, strict=True):
        assert {k: v for k, v in ra["crashviz"].items() if k != "prediction"} == {
            k: v for k, v in rb["crashviz"].items() if k != "prediction"
        }
    with pytest.raises(InputError, match="friction"):
        run_validation(data, friction=-0.1)
    with pytest.raises(InputError, match="friction"):
        run_validation(data, friction=math.nan)


def test_the_two_rows_summarise_their_per_test_deviations(rows):
    s = validation_summary(rows)
    assert s["prediction"]["friction"] == PREDICTION_FRICTION
    for key in ("rerun", "prediction"):
        b = s[key]
        assert b["label"] == ROWS[key]["label"] and b["from_publication"] and b["from_crashviz"]
        for kind, n in (("barrier", 21), ("vehicle", 8)):
            variant = ROWS[key]["variants"][kind]
            assert b[kind]["variant"] == variant
            if kind == "barrier":
                per = [r["deviation"][variant] for r in rows if r["kind"] == kind]
            else:
                per = [
                    v
                    for r in rows
                    if r["kind"] == kind
                    for v in r["deviation"][variant]["vehicles"]
                ]
            for q in ("delta_v_kmh", "delta_v_m_s", "yaw_rate_change_deg_s"):
                a = np.abs([d[q] for d in per])
                assert b[kind][q] == {
                    "n": n,
                    "mean_abs": pytest.approx(a.mean()),
                    "max_abs": pytest.approx(a.max()),
                }
            # the same deviations in both units
            assert b[kind]["delta_v_m_s"]["max_abs"] * 3.6 == pytest.approx(
                b[kind]["delta_v_kmh"]["max_abs"]
            )
    # the prediction's inputs say what it does not read, and it is not the re-run
    assert "impulse ratio" in " ".join(s["prediction"]["not_used"])
    assert not any("impulse ratio" in x for x in s["prediction"]["from_publication"])
    assert any("impulse ratio" in x for x in s["rerun"]["from_publication"])


def test_the_text_leads_the_summary_with_both_rows(capsys):
    assert main(["validation", "--friction", "0.3"]) == 0
    out = capsys.readouterr().out
    summary = out[out.index("(a) re-run with the analysts' fitted parameters") :]
    assert "(b) prediction with crashviz's own friction limit (friction 0.3)" in summary
    assert summary.index("(b)") < summary.index("Summary: mean / max")
    s = validation_summary(run_validation(friction=0.3))
    dv = s["prediction"]["barrier"]["delta_v_kmh"]
    assert f"dv {dv['mean_abs']:.1f} / {dv['max_abs']:.1f} km/h" in summary
    assert main(["validation", "--friction", "inf"]) == 0
    assert "(friction no limit)" in capsys.readouterr().out
    assert main(["validation", "--friction", "-1"]) == 2
    assert "--friction -1: must be >= 0" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# Contracts: JSON and CLI
# --------------------------------------------------------------------------------------------

ROW_KEYS = {"test", "kind", "title", "source", "inputs", "published", "crashviz", "deviation"}
BARRIER_RESULT = {
    "friction", "sliding", "impulse_ratio", "critical_ratio_ks", "critical_ratio_brach",
    "delta_v_m_s", "delta_v_kmh", "delta_v_mph", "delta_v_fps", "delta_v_x_kmh", "delta_v_y_kmh",
    "delta_v_x_fps", "delta_v_y_fps", "delta_v_vector_m_s", "yaw_rate_change_deg_s",
    "yaw_rate_change_ccw_deg_s", "impulse_n_s",
}  # fmt: skip
VEHICLE_VALUES = {
    "delta_v_m_s", "delta_v_kmh", "delta_v_mph", "delta_v_fps", "yaw_rate_change_deg_s",
    "yaw_rate_change_ccw_deg_s",
}  # fmt: skip


def test_json_contract(rows):
    json.dumps(rows, allow_nan=False)
    for r in rows:
        assert set(r) == ROW_KEYS
        if r["kind"] == "barrier":
            assert set(r["crashviz"]) == {"ks_critical", "brach_critical", "prediction"}
            for c in r["crashviz"].values():
                assert BARRIER_RESULT <= set(c)
            assert {"delta_v_kmh", "delta_v_hypot_kmh", "yaw_rate_change_deg_s"} <= set(
                r["published"]
            )
            assert set(r["deviation"]) == {"ks_critical", "brach_critical", "prediction"}
            assert (
                "mass_properties" in r["inputs"] and "Ford Fusion" in r["inputs"]["mass_properties"]
            )
        else:
            assert set(r["crashviz"]) == {"full", "critical_ratio", "geometric", "prediction"}
            for c in (
                r["crashviz"]["full"],
                r["crashviz"]["critical_ratio"],
                r["crashviz"]["prediction"],
            ):
                assert all(VEHICLE_VALUES <= set(v) for v in c["vehicles"])
            assert {"poi_distance_m", "plane_angle_difference_deg", "geometric_full"} <= set(
                r["deviation"]
            )
            assert r["published"]["measured"] is False


def test_summary_aggregates_the_rows(rows):
    s = validation_summary(rows)
    assert set(s) == {"barrier", "vehicle", "geometric_poi", "rerun", "prediction"}
    devs = [r["deviation"]["brach_critical"]["delta_v_kmh"] for r in rows if r["kind"] == "barrier"]
    q = s["barrier"]["brach_critical"]["delta_v_kmh"]
    assert q["n"] == 21
    assert q["mean_abs"] == pytest.approx(np.mean(np.abs(devs)))
    assert q["max_abs"] == pytest.approx(np.max(np.abs(devs)))
    assert s["vehicle"]["critical_ratio"]["delta_v_kmh"]["n"] == 8


def test_cli_prints_the_table_and_json(capsys):
    assert main(["validation"]) == 0
    out = capsys.readouterr().out
    assert all(i in out for i in IIHS | NHTSA) and "Summary" in out
    assert main(["validation", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 25 and {r["test"] for r in rows} == IIHS | NHTSA
    assert main(["validation", "--json-summary"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads(json.dumps(validation_summary(rows)))


def test_the_docs_tables_are_the_commands_output(rows):
    # docs/validation.md's deviation tables are generated (crashviz validation --markdown), never
    # typed: they must be the current output
    text = (Path(__file__).resolve().parents[1] / "docs" / "validation.md").read_text()
    begin, end = "<!-- validation-tables:begin -->\n", "\n<!-- validation-tables:end -->"
    block = text[text.index(begin) + len(begin) : text.index(end)]
    assert block == markdown_tables(rows)


def test_the_docs_numbers_of_the_two_rows_are_the_commands(rows):
    # the typed table of docs/validation.md's "two rows" section: every number as printed
    text = (Path(__file__).resolve().parents[1] / "docs" / "validation.md").read_text()
    section = text[text.index("## The two rows") : text.index("## The tests and what")]
    s = validation_summary(rows)
    for key, label in (("rerun", "(a) re-run"), ("prediction", "(b) prediction")):
        line = next(x for x in section.splitlines() if x.startswith(f"| {label}"))
        for kind in ("barrier", "vehicle"):
            kmh, ms = s[key][kind]["delta_v_kmh"], s[key][kind]["delta_v_m_s"]
            assert (
                f"{kmh['mean_abs']:.1f} / {kmh['max_abs']:.1f} km/h = "
                f"{ms['mean_abs']:.2f} / {ms['max_abs']:.2f} m/s"
            ) in line
