"""Systems as plug-ins: the registry every part of crashviz learns the system names from.

A system is a :class:`~crashviz.sim.systems.base.SystemSpec`: its name (``cms-1``), a label for
people, the vehicle that carries it (0-based, None for the baseline) and three typed stages,

    sense (ray scan of the equipped vehicle -> detections)
    -> decide (detections and TTC -> the frame the system acts, or none)
    -> intervene (the equipped vehicle's speed profile -> its new speed profile)

which :func:`crashviz.sim.simulate.simulate_scenario` runs in that order. The CLI (``--system``), the
study (``--systems``), the sweep, the report and the app take their system names and equipped
vehicles from here. A new system is one module in this package that calls :func:`register` (or
:func:`register_per_vehicle`), plus its name in :data:`MODULES`.
"""

from __future__ import annotations

import importlib
from typing import Any

from crashviz.sim.systems.base import Detections, SenseInput, SystemSpec

__all__ = [
    "DEFAULT_STUDY",
    "MODULES",
    "Detections",
    "SenseInput",
    "SystemSpec",
    "equipped",
    "families",
    "get",
    "names",
    "parse_list",
    "register",
    "register_per_vehicle",
    "trigger_events",
]

_REGISTRY: dict[str, SystemSpec] = {}

MODULES = ("baseline", "cms", "fcw")
"""The system modules of this package, imported once (each registers its systems)."""

DEFAULT_STUDY = ("baseline", "cms-1", "cms-2")
"""The systems a study runs unless told otherwise: the paper's three."""


def register(spec: SystemSpec) -> SystemSpec:
    """Add ``spec`` to the registry (its name must be new)."""
    if spec.name in _REGISTRY:
        raise ValueError(f"system {spec.name!r} is registered twice")
    _REGISTRY[spec.name] = spec
    return spec


def register_per_vehicle(family: str, label: str, **spec: Any) -> tuple[SystemSpec, SystemSpec]:
    """Register ``family`` in each vehicle: ``<family>-1`` ("<label> in vehicle 1") and
    ``<family>-2``; ``spec`` holds the remaining :class:`SystemSpec` fields (the stages)."""
    return (
        register(SystemSpec(name=f"{family}-1", label=f"{label} in vehicle 1", vehicle=0,
                            family=family, **spec)),
        register(SystemSpec(name=f"{family}-2", label=f"{label} in vehicle 2", vehicle=1,
                            family=family, **spec)),
    )  # fmt: skip


def names() -> tuple[str, ...]:
    """Every registered system name, baseline first, in registration order."""
    return tuple(_REGISTRY)


def get(name: str) -> SystemSpec:
    """The system called ``name``; ValueError listing the known names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"system: must be one of {', '.join(_REGISTRY)}, got {name!r}") from None


def families(names_: tuple[str, ...] | list[str]) -> list[str]:
    """The system families of ``names_`` (baseline left out), in order of first appearance."""
    out: list[str] = []
    for n in names_:
        fam = get(n).family
        if get(n).active and fam not in out:
            out.append(fam)
    return out


def parse_list(text: str, where: str = "--systems") -> tuple[str, ...]:
    """Comma-separated system names, checked against the registry; the baseline is added first
    when missing (every system run is paired with it). ValueError names the unknown one."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"{where}: give at least one system (known: {', '.join(names())})")
    for it in items:
        if it not in names():
            raise ValueError(f"{where}: unknown system {it!r} (known: {', '.join(names())})")
    if "baseline" not in items:
        items.insert(0, "baseline")
    return tuple(dict.fromkeys(items))


def equipped(name: str) -> int | None:
    """0-based index of the vehicle that carries system ``name`` (None for the baseline)."""
    return get(name).vehicle


def trigger_events() -> tuple[str, ...]:
    """The events the systems' decisions log (``triggered``, ``warning``), in registry order."""
    return tuple(dict.fromkeys(s.trigger_event for s in _REGISTRY.values() if s.active))


# Importing the package registers every system (and the parameter components they bring), so
# whoever imports crashviz.sim.systems sees them all: the CLI, the study, the sweep, the app.
for _module in MODULES:
    importlib.import_module(f"crashviz.sim.systems.{_module}")
