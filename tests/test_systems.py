"""Systems as plug-ins: the registry, and the forward collision warning built from its stages."""

from __future__ import annotations

import msgspec
import pytest

from crashviz.case.tools import load_case
from crashviz.cli.main import main
from crashviz.core.params import SimParams, with_part
from crashviz.core.resources import library_dir
from crashviz.sim import systems
from crashviz.sim.simulate import simulate
from crashviz.sim.systems.fcw import FCWParams

DEFAULT = "15_scp_farside_obstructed_slide_manual"


@pytest.fixture(scope="module")
def case():
    return load_case(library_dir() / f"{DEFAULT}.toml")


def test_registry_names_and_equipped_vehicles():
    assert systems.names() == ("baseline", "cms-1", "cms-2", "fcw-1", "fcw-2")
    assert [systems.equipped(n) for n in systems.names()] == [None, 0, 1, 0, 1]
    assert systems.DEFAULT_STUDY == ("baseline", "cms-1", "cms-2")
    with pytest.raises(ValueError, match="must be one of baseline, cms-1"):
        systems.get("aeb-1")


def test_system_list_adds_the_baseline_and_rejects_unknown_names():
    assert systems.parse_list("fcw-1,cms-2") == ("baseline", "fcw-1", "cms-2")
    with pytest.raises(ValueError, match="unknown system 'cms-3'"):
        systems.parse_list("cms-1,cms-3")


@pytest.mark.parametrize("vehicle", [1, 2])
def test_fcw_with_the_cms_timing_reproduces_the_cms_run(case, vehicle):
    # the FCW is the CMS's sense and decide stages with a driver as the actuator: with the
    # driver reacting like the CMS brake (threshold, delay, build-up, level) both runs coincide
    base = SimParams()
    c = base.cms
    fcw = FCWParams(ttc_threshold=c.ttc_threshold, reaction_time=c.latency, buildup=c.lag,
                    deceleration=c.deceleration)  # fmt: skip
    p = msgspec.structs.replace(with_part(base, fcw), record=False)
    a = simulate(case, f"cms-{vehicle}", p)
    b = simulate(case, f"fcw-{vehicle}", p)
    assert a.trigger_time == b.trigger_time and a.collision == b.collision
    assert [(e.t, e.kind) for e in a.events] == [
        (e.t, "triggered" if e.kind == "warning" else e.kind) for e in b.events
    ]
    assert (a.rest == b.rest).all()


def test_fcw_warns_then_the_driver_brakes_after_the_reaction_time(case):
    fcw = FCWParams(ttc_threshold=4.0, reaction_time=0.8, buildup=0.3)
    p = msgspec.structs.replace(with_part(SimParams(), fcw), record=False)
    r = simulate(case, "fcw-1", p)
    kinds = {e.kind: e.t for e in r.events if e.vehicle == 1}
    assert "warning" in kinds and "triggered" not in kinds
    assert kinds["warning"] == r.trigger_time
    assert kinds["brake_start"] == pytest.approx(kinds["warning"] + 0.8, abs=1e-12)
    assert kinds["brake_full"] == pytest.approx(kinds["brake_start"] + 0.3, abs=1e-12)
    # the warning is the system's, not the driver's: a slower driver is warned at the same time
    later = simulate(case, "fcw-1", with_part(p, FCWParams(
        ttc_threshold=4.0, reaction_time=1.6, buildup=0.3)))  # fmt: skip
    assert later.trigger_time == r.trigger_time


def test_study_runs_the_fcw_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["study", DEFAULT, "--out", str(out), "--workers", "1", "--no-progress",
                 "--systems", "baseline,cms-1,cms-2,fcw-1,fcw-2", "--jsonl"])  # fmt: skip
    assert code == 0
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["systems"] == ["baseline", "cms-1", "cms-2", "fcw-1", "fcw-2"]
    assert set(s["effectivity_by_family"]) == {"cms", "fcw"}
    # the bootstrap intervals are computed for the headline family only
    assert s["effectivity_by_family"]["cms"] == {
        k: v for k, v in s["effectivity"].items() if k != "ci95"
    }
    assert s["effectivity_by_family"]["fcw"]["situations"] == 2
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert {r["system"] for r in rows} >= {"fcw-1", "fcw-2"}


def test_study_with_an_unknown_system_is_a_usage_error(tmp_path, capsys):
    code = main(["study", DEFAULT, "--out", str(tmp_path / "r"), "--systems", "cms-1,aeb-2"])
    assert code == 2 and "unknown system 'aeb-2'" in capsys.readouterr().err


def test_app_replay_offers_and_plays_the_fcw():
    from crashviz.app.replaymodel import SYSTEM_LABELS
    from crashviz.app.state import AppState, replay_readouts

    s = AppState.from_path(None)
    assert s.ensure_replay(), s.message
    assert SYSTEM_LABELS["fcw-1"] == "FCW in vehicle 1" and "fcw-2" in s.replay.runs
    s.select_replay_system("fcw-1")
    run = s.replay.runs["fcw-1"]
    assert run.trigger_time is not None and any(e.kind == "warning" for e in run.events)
    s.set_time(run.trigger_time + 0.05)
    text = replay_readouts(s)["cms"]
    assert text.startswith("FCW in ") and f"warned at {run.trigger_time:.2f} s" in text


PLUGIN = """
from typing import Annotated, ClassVar
from msgspec import Meta
from crashviz.sim.brake import BrakedProfile
from crashviz.core.params import Component, register_component
from crashviz.sim.systems import register_per_vehicle
from crashviz.sim.systems.base import ray_sensor, ttc_below
from crashviz.core.units import G

class LateParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    component: ClassVar[str] = "late"
    prefix: ClassVar[str] = "late_"
    delay: Annotated[float, Meta(ge=0.0, description="trigger to brake [s]")] = 0.5

register_component(LateParams)

def brake(profile, t, params, mu):
    return BrakedProfile(profile, t + params.part("late").delay, 0.2, 8.0, mu * G)

register_per_vehicle("late", "Late brake", trigger_event="triggered", sense=ray_sensor,
                     decide=ttc_below(lambda p: p.cms.ttc_threshold), intervene=brake)

import sys
from crashviz.cli.main import main
sys.exit(main(["simulate", "%s", "--system", "late-1", "--late-delay", "0.7", "--json"]))
"""


def test_a_new_system_is_one_module_the_cli_learns_it_with_its_flags(tmp_path):
    # a toy system written as a user would: one module, registered, and nothing else edited
    import json
    import subprocess
    import sys

    script = tmp_path / "late_brake.py"
    script.write_text(PLUGIN % DEFAULT)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    kinds = {e["kind"]: e["t"] for e in out["events"] if e["vehicle"] == 1}
    assert out["system"] == "late-1"
    assert kinds["brake_start"] == pytest.approx(kinds["triggered"] + 0.7, abs=1e-9)
