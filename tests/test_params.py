"""The parameter schema: limits declared once and enforced everywhere they are generated."""

from __future__ import annotations

import pytest

import crashviz.sim.systems  # noqa: F401  (registers the systems' own parameter components)
from crashviz.analysis.report import parameter_rows
from crashviz.core import params
from crashviz.core.params import CMSParams, SensorParams, SimParams


def test_every_component_default_is_valid_and_every_limit_is_enforced_on_construction():
    for cls in params.components():
        cls()  # the declared defaults satisfy the declared limits
    with pytest.raises(ValueError, match=r"^cms\.lag: must be >= 0"):
        CMSParams(lag=-0.1)
    with pytest.raises(ValueError, match=r"^sensor\.rays: must be an integer"):
        SensorParams(rays=2.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^simulation\.dt: must be > 0"):
        SimParams(dt=0.0)


def test_a_simulation_table_lists_every_problem_with_its_field_path():
    table = {"dt": -1, "cms": {"lag": "x", "bogus": 1}, "fcw": {"reaction_time": -2.0}}
    got = dict(params.problems(table, "my.toml: simulation"))
    assert got["my.toml: simulation.dt"] == "must be > 0"
    assert got["my.toml: simulation.cms.lag"] == "must be a finite number"
    assert got["my.toml: simulation.cms.bogus"].startswith("unknown key (known: deceleration")
    assert got["my.toml: simulation.fcw.reaction_time"] == "must be >= 0"
    with pytest.raises(ValueError, match=r"simulation\.dt: must be > 0"):
        params.from_mapping(table)


def test_table_flags_and_axes_are_one_spelling():
    axes = params.sweep_axes()
    assert {"opening_deg", "rays", "ttc_threshold", "fcw_reaction_time"} <= set(axes)
    assert not set(params.DEPRECATED) & set(axes)
    assert params.DEPRECATED == {"opening_angle_deg": "opening_deg", "ray_count": "rays"}


def test_nominal_is_generated_from_the_declarations():
    n = params.nominal()
    assert n["cms"] == {"ttc_threshold": 1.8, "deceleration": 8.0, "latency": 0.1, "lag": 0.26}
    assert n["sensor"]["opening_deg"] == 145.0 and n["fcw"]["reaction_time"] == 1.25
    assert n["collision"] == {"penetration_time": params.PENETRATION_TIME}
    rows = parameter_rows()
    assert ("cms", "lag", "0.26 - brake build-up time [s]") in rows
