"""The wheel's package list names every package of the source tree (it is explicit because the
case library and the assets are mapped into the package from the top of the repository)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_in_the_wheel():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "crashviz").rglob("__init__.py")
    }
    assert found <= listed, f"missing from pyproject's packages: {sorted(found - listed)}"
    mapped = {name: ROOT / folder for name, folder in cfg["package-dir"].items()}
    assert all((path / "__init__.py").is_file() for path in mapped.values())
    assert listed == found | set(mapped)


def test_package_data_covers_the_library_and_the_mesh():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    data = cfg["package-data"]
    lib = ROOT / "cases"
    patterns = data["crashviz.library"]
    for f in lib.rglob("*"):
        if f.is_file() and f.suffix != ".py" and "__pycache__" not in f.parts:
            rel = f.relative_to(lib)
            assert any(rel.match(p) for p in patterns), f"{rel}: not shipped"
    assert (ROOT / "assets" / "car.glb").is_file() and "*.glb" in data["crashviz.assets"]


def test_package_data_covers_the_validation_set():
    # crashviz.analysis.validation reads crash_tests.toml through importlib.resources: a wheel without it
    # would fail `crashviz validation`
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = cfg["package-data"]["crashviz.analysis.validation"]
    folder = ROOT / "crashviz" / "analysis" / "validation"
    data = [f for f in folder.rglob("*") if f.is_file() and f.suffix not in (".py", ".pyc")]
    assert any(f.name == "crash_tests.toml" for f in data)
    for f in data:
        rel = f.relative_to(folder)
        assert any(rel.match(p) for p in patterns), f"{rel}: not shipped"
