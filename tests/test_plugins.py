"""System plug-ins from outside the package: a module file given with ``crashviz --plugin`` and an
installed distribution's entry point bring a system, its event kind and its parameters to
simulate, the study (in worker processes too), the report and the app.

Every test that loads a plug-in does it in a fresh process: the registry is per process, and
this one's must stay the package's own (tests/test_systems.py checks it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from crashviz.core.resources import library_dir
from crashviz.sim import systems
from crashviz.sim.systems import SystemSpec, register
from tests.helpers import run_cli

CASE = "15_scp_farside_obstructed_slide_manual"
OTHER = "17_scp_nearside_slide_geometric"

# a user's system, written against the public module only: a haptic warning (an event kind of
# its own), then the driver brakes after a reaction time (a parameter of its own)
HAPTIC = '''
"""A haptic warning: the ray sensor, a pulse when the TTC drops below its threshold, then the
driver brakes after a reaction time."""

from typing import Annotated, ClassVar

from msgspec import Meta

from crashviz.sim.systems import (
    Component,
    braked_profile,
    ray_sensor,
    register_component,
    register_per_vehicle,
    ttc_below,
)


class HapticParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    component: ClassVar[str] = "haptic"
    prefix: ClassVar[str] = "haptic_"
    title: ClassVar[str] = "haptic warning"

    ttc_threshold: Annotated[float, Meta(ge=0.0, description="pulse when TTC < this [s]")] = 2.5
    reaction_time: Annotated[float, Meta(ge=0.0, description="pulse to brake onset [s]")] = 0.6


register_component(HapticParams)


def driver_brake(profile, t_pulse, params, road_friction):
    h = params.part("haptic")
    return braked_profile(profile, t_pulse + h.reaction_time, 0.3, 7.0, road_friction)


register_per_vehicle(
    "haptic",
    "Haptic warning",
    trigger_event="warning-haptic",
    sense=ray_sensor,
    decide=ttc_below(lambda p: p.part("haptic").ttc_threshold),
    intervene=driver_brake,
    parameters=("sensor", "haptic"),
)
'''


def crashviz(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m crashviz ARGV`` in a fresh process."""
    return subprocess.run([sys.executable, "-m", "crashviz", *argv], capture_output=True,
                          text=True, timeout=600, env=env)  # fmt: skip


def python(script: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True,
                          timeout=600)  # fmt: skip


@pytest.fixture
def plugin(tmp_path) -> Path:
    p = tmp_path / "haptic.py"
    p.write_text(HAPTIC)
    return p


def assert_in_event_order(events: list[dict]) -> None:
    """Time order, and at equal times the registry's order: the package's kinds, then the
    plug-in's."""
    kinds = (*systems.EVENT_KINDS, "warning-haptic")
    keys = [(e["t"], kinds.index(e["kind"]), e["vehicle"] or 0) for e in events]
    assert keys == sorted(keys)


def test_a_plugin_file_brings_its_system_event_kind_and_flags(plugin):
    r = crashviz("--plugin", str(plugin), "simulate", CASE, "--system", "haptic-1",
                 "--haptic-reaction-time", "0.9", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["system"] == "haptic-1"
    ev = [e for e in out["events"] if e["vehicle"] == 1]
    kinds = {e["kind"]: e["t"] for e in ev}
    assert kinds["warning-haptic"] == out["trigger_time"]
    assert kinds["brake_start"] == pytest.approx(kinds["warning-haptic"] + 0.9, abs=1e-9)
    # the pulse comes when the sensor sees the other car again: one frame, two events, in order
    assert [e["kind"] for e in ev if e["t"] == kinds["warning-haptic"]] == [
        "detected",
        "warning-haptic",
    ]
    assert_in_event_order(out["events"])


def test_a_plugin_parameter_is_a_case_setting_too(plugin, tmp_path):
    case = tmp_path / f"{CASE}.toml"
    text = (library_dir() / f"{CASE}.toml").read_text()
    case.write_text(text + "\n[simulation.haptic]\nreaction_time = 0.4\n")
    r = crashviz("--plugin", str(plugin), "simulate", str(case), "--system", "haptic-2", "--json")
    assert r.returncode == 0, r.stderr
    kinds = {e["kind"]: e["t"] for e in json.loads(r.stdout)["events"] if e["vehicle"] == 2}
    assert kinds["brake_start"] == pytest.approx(kinds["warning-haptic"] + 0.4, abs=1e-9)
    # without the plug-in the setting is an unknown key, said in one line
    r = crashviz("simulate", str(case), "--json")
    assert r.returncode == 2 and "simulation.haptic: unknown key" in r.stderr


def test_a_study_runs_a_plugin_system_on_worker_processes(plugin, tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('mode = "grid"\n[parameters]\nhaptic_reaction_time = [0.3, 0.5]\n')
    out = tmp_path / "r"
    r = crashviz("--plugin", str(plugin), "study", CASE, OTHER, "--systems", "haptic-1,haptic-2",
                 "--sweep", str(sweep), "--out", str(out), "--workers", "2", "--no-progress",
                 "--jsonl", "--poi-samples", "20", "--bootstrap", "20")  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    sims = [row for row in rows if row["system"] != "sensitivity"]
    assert not [row["error"] for row in rows if row["error"]]
    assert {row["system"] for row in sims} == {"baseline", "haptic-1", "haptic-2"}
    assert len(sims) == 3 * 2 * 3  # (nominal + 2 variants) x 2 cases x 3 systems
    acted = [row for row in sims if row["system"] != "baseline" and row["brake_time"] is not None]
    assert {row["variant"] for row in acted} == {"nominal", "v00000", "v00001"}
    for row in acted:  # each variant's own reaction time (the nominal: the plug-in's default)
        delay = row["p_haptic_reaction_time"] if row["variant"] != "nominal" else 0.6
        assert row["brake_time"] - row["trigger_time"] == pytest.approx(delay, abs=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["systems"] == ["baseline", "haptic-1", "haptic-2"]
    assert summary["parameters"]["haptic"] == {"ttc_threshold": 2.5, "reaction_time": 0.6}
    report = (out / "report.html").read_text()
    assert "Haptic warning in vehicle 1" in report


SPAWNED = """
import json, sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from crashviz.analysis.study import run_study
from crashviz.core.resources import library_dir
from crashviz.sim import systems

if __name__ == "__main__":
    systems.load_file(sys.argv[1])
    case = str(library_dir() / "%s.toml")
    # spawned workers start without the plug-in: the executor hands it to them
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        run_study([case], sys.argv[2], pool=pool, progress=False, store="jsonl",
                  study_systems=("baseline", "haptic-1"), poi_samples=20, bootstrap=20)
"""


def test_workers_without_the_plugin_load_it_from_its_source(plugin, tmp_path):
    script = tmp_path / "spawned.py"
    script.write_text(SPAWNED % CASE)
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, str(script), str(plugin), str(out)], capture_output=True,
                       text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = {
        row["system"]: row for row in map(json.loads, (out / "runs.jsonl").read_text().splitlines())
    }
    assert rows["haptic-1"]["error"] is None and rows["haptic-1"]["trigger_time"] is not None


def test_an_installed_plugin_is_found_through_its_entry_point(tmp_path):
    site = tmp_path / "site"
    (site / "haptic_warning").mkdir(parents=True)
    (site / "haptic_warning" / "__init__.py").write_text(HAPTIC)
    info = site / "haptic_warning-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: haptic-warning\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[crashviz.systems]\nhaptic = haptic_warning\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), *sys.path])}
    r = crashviz("simulate", CASE, "--system", "haptic-2", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert any(e["kind"] == "warning-haptic" for e in json.loads(r.stdout)["events"])
    # an installed plug-in that fails is one line naming its entry point
    (site / "haptic_warning" / "__init__.py").write_text("import no_such_module_here\n")
    r = crashviz("cases", env=env)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "crashviz: plug-in entry point haptic = haptic_warning of haptic-warning: "
        "ModuleNotFoundError: No module named 'no_such_module_here'"
    ]


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("def f(:\n    pass\n", ", line 1: SyntaxError: invalid syntax"),
        (
            "x = 1\n\ndef f():\n    return y\n\nf()\n",
            ", line 4: NameError: name 'y' is not defined",
        ),
        (None, ": no such file"),
    ],
)
def test_a_plugin_file_that_fails_is_one_line_and_exit_2(capsys, tmp_path, text, problem):
    p = tmp_path / "broken.py"
    if text is not None:
        p.write_text(text)
    code, out, err = run_cli(capsys, "--plugin", str(p), "cases")
    assert code == 2 and out == ""
    assert err == f"crashviz: plug-in {p}{problem}\n"


def test_plugin_options_go_before_the_command(capsys, plugin):
    code, _, err = run_cli(capsys, "cases", "--plugin", str(plugin))
    assert code == 2 and "unrecognized arguments: --plugin" in err
    assert "haptic-1" not in systems.names()


VIEW = """
import sys, time

from crashviz.cli.main import main

sleep = time.sleep
def stop(seconds):  # the view command waits for Ctrl+C in a sleep of an hour: press it
    if seconds >= 3600:
        raise KeyboardInterrupt
    sleep(seconds)
time.sleep = stop
assert main(["--plugin", sys.argv[1], "view", "--port", "0"]) == 0

# the app the command served is the one a page gets: it offers and replays the plug-in
from crashviz.app.replaymodel import SYSTEM_LABELS
from crashviz.app.state import AppState, replay_readouts

s = AppState.from_path(None)
assert s.ensure_replay(), s.message
s.select_replay_system("haptic-2")
run = s.replay.runs["haptic-2"]
assert any(e.kind == "warning-haptic" for e in run.events)
s.set_time(run.trigger_time + 0.05)
print(SYSTEM_LABELS["haptic-2"], "|", run.trigger_time, "|", replay_readouts(s)["cms"])
"""


def test_the_app_offers_plugin_systems(plugin):
    r = python(VIEW, str(plugin))
    assert r.returncode == 0, r.stderr
    assert "serving at http" in r.stdout
    label, _, readout = r.stdout.strip().splitlines()[-1].partition(" | ")
    t_act, _, readout = readout.partition(" | ")
    assert label == "Haptic warning in vehicle 2"
    assert f"warning-haptic at {float(t_act):.2f} s" in readout


NOT_AN_INTERVENTION = HAPTIC.replace(
    "    return braked_profile(profile, t_pulse + h.reaction_time, 0.3, 7.0, road_friction)",
    "    return t_pulse + h.reaction_time",
)


def test_an_intervention_that_is_not_one_is_named(tmp_path):
    p = tmp_path / "wrong.py"
    p.write_text(NOT_AN_INTERVENTION)
    r = crashviz("--plugin", str(p), "simulate", CASE, "--system", "haptic-1", "--json")
    assert r.returncode != 0
    assert "system haptic-1: intervene gave a float, not a braked profile" in r.stderr


OWN_PROFILE = (
    HAPTIC
    + '''

class Delayed:
    """An intervention of its own (not the package's brake model): the braked profile, delegated."""

    def __init__(self, braked):
        self.braked = braked
        for name in ("t_start", "lag", "full", "limit", "rest_time"):
            setattr(self, name, getattr(braked, name))

    def speed_at(self, t):
        return self.braked.speed_at(t)

    def distance_at(self, t):
        return self.braked.distance_at(t)

    def commanded(self, t):
        return self.braked.commanded(t)


register_per_vehicle(
    "own",
    "Own profile",
    trigger_event="warning-haptic",
    sense=ray_sensor,
    decide=ttc_below(lambda p: p.part("haptic").ttc_threshold),
    intervene=lambda *a: Delayed(driver_brake(*a)),
)
'''
)


def test_an_intervention_of_its_own_is_refused_with_one_line(tmp_path):
    # the compiled motion evaluates the package's brake model only: an object of its own that
    # has every attribute of the protocol is still named, with where to get a braked profile
    p = tmp_path / "own.py"
    p.write_text(OWN_PROFILE)
    r = crashviz("--plugin", str(p), "simulate", CASE, "--system", "own-1", "--json")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "system own-1: intervene gave a Delayed, not a braked profile" in r.stderr


def test_a_decision_cannot_log_a_pipeline_event():
    with pytest.raises(ValueError, match="trigger_event 'collision' must name the event"):
        register(SystemSpec(name="odd-1", label="odd", vehicle=0, trigger_event="collision"))
    assert "odd-1" not in systems.names()


def test_the_package_event_order_is_the_recorded_one():
    assert systems.event_kinds() == systems.EVENT_KINDS == (
        "detected", "lost", "triggered", "warning", "brake_start", "brake_full", "collision",
        "rest",
    )  # fmt: skip
