"""Every library result is the one the code gave before the restructuring into packages by layer.

``tests/data/library_simulate_before.json`` holds ``SimResult.to_dict()`` (the JSON of
``crashviz simulate CASE --system S --json``) for every library case and every registered system,
written by the code of commit 9405a56 (before issue 24's restructuring: modules side by side in
``crashviz/``). The restructuring moves code and makes its stages public; it must not change a
single result. The comparison is exact for strings, integers and booleans and to 1e-12 relative
(1e-12 absolute near zero) for floats: the same arithmetic in the same order gives the same bits,
and the margin only absorbs a reordered sum, never a changed formula.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from crashviz.case.tools import load_case
from crashviz.cli.commands.simulate import finite_json
from crashviz.core.resources import library_dir
from crashviz.sim import systems
from crashviz.sim.simulate import params_from_mapping, scenario, simulate_scenario

BEFORE = Path(__file__).parent / "data" / "library_simulate_before.json"


def _differences(a, b, path: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))} differ"]
        return [d for k in a for d in _differences(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [
            d
            for i, (u, v) in enumerate(zip(a, b, strict=True))
            for d in _differences(u, v, f"{path}[{i}]")
        ]
    if (
        isinstance(a, float)
        and isinstance(b, float)
        and not (isinstance(a, bool) or isinstance(b, bool))
    ):
        return (
            [] if math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12) else [f"{path}: {a!r} != {b!r}"]
        )
    if isinstance(a, float) and isinstance(b, int) and not isinstance(b, bool):
        return (
            [] if math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12) else [f"{path}: {a!r} != {b!r}"]
        )
    return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} != {b!r}"]


BEFORE_RESULTS: dict = json.loads(BEFORE.read_text(encoding="utf-8"))
CASES = sorted({key.split("/")[0] for key in BEFORE_RESULTS})


def test_the_recorded_results_cover_the_whole_library_and_every_system():
    assert CASES == sorted(p.stem for p in library_dir().glob("*.toml"))
    assert {key.split("/")[1] for key in BEFORE_RESULTS} == set(systems.names())


@pytest.mark.parametrize("case_id", CASES)
def test_every_system_on_the_case_gives_the_result_from_before_the_restructuring(case_id):
    case = load_case(library_dir() / f"{case_id}.toml")
    params = params_from_mapping(case.simulation, where=case_id)
    sc = scenario(case)
    problems = []
    for system in sorted(systems.names()):
        now = finite_json(simulate_scenario(sc, system, params).to_dict())
        problems += _differences(now, BEFORE_RESULTS[f"{case_id}/{system}"], f"{case_id}/{system}")
    assert problems == []
