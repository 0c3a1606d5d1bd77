"""Systems as plug-ins: the registry every part of crashviz learns the system names from, and
everything a system module needs, importable from here.

A system is a :class:`~crashviz.sim.systems.base.SystemSpec`: its name (``cms-1``), a label for
people, the vehicle that carries it (0-based, None for the baseline), the kind of event its
decision logs and three typed stages,

    sense (ray scan of the equipped vehicle -> detections)
    -> decide (detections and TTC -> the frame the system acts, or none)
    -> intervene (the equipped vehicle's speed profile -> an :class:`Intervention`)

which :func:`crashviz.sim.simulate.simulate_scenario` runs in that order. The CLI (``--system``), the
study (``--systems``), the sweep, the report and the app take their system names, equipped
vehicles and event kinds from here.

A system of this package is one module in it that calls :func:`register` (or
:func:`register_per_vehicle`), plus its name in :data:`MODULES`. A system from outside is a
plug-in: a module that does the same with the names below (:func:`register`, the stages
:func:`ray_sensor` and :func:`ttc_below`, :class:`Component` and :func:`register_component` for
its parameters, :func:`braked_profile`, :mod:`units <crashviz.core.units>`), loaded by
``crashviz --plugin FILE.py`` or installed with an entry point in the group ``crashviz.systems``
(:mod:`crashviz.sim.systems.plugins`; docs/plugins.md).
"""

from __future__ import annotations

import importlib
from typing import Any

from crashviz.core import units
from crashviz.core.params import Component, SimParams, register_component
from crashviz.core.units import G
from crashviz.sim.brake import BrakedProfile
from crashviz.sim.systems.base import (
    Detections,
    Intervention,
    SenseInput,
    StageError,
    SystemSpec,
    TTCBelow,
    braked_profile,
    ray_sensor,
    ttc_below,
)
from crashviz.sim.systems.plugins import (
    ENTRY_POINT_GROUP,
    Plugin,
    PluginError,
    ensure,
    load_file,
    load_installed,
    loaded,
)

__all__ = [
    "DEFAULT_STUDY",
    "ENTRY_POINT_GROUP",
    "EVENT_KINDS",
    "StageError",
    "G",
    "MODULES",
    "BrakedProfile",
    "Component",
    "Detections",
    "Intervention",
    "Plugin",
    "PluginError",
    "SenseInput",
    "SimParams",
    "SystemSpec",
    "TTCBelow",
    "braked_profile",
    "ensure",
    "equipped",
    "event_kinds",
    "event_order",
    "families",
    "get",
    "load_file",
    "load_installed",
    "loaded",
    "names",
    "parse_list",
    "ray_sensor",
    "register",
    "register_component",
    "register_per_vehicle",
    "ttc_below",
    "units",
]

_REGISTRY: dict[str, SystemSpec] = {}
_ORDER: dict[str, int] = {}  # event_order(), rebuilt after a registration

_SENSOR_EVENTS = ("detected", "lost")
"""The pipeline's events before a decision: the equipped vehicle's sensor sees the other one."""
_LATER_EVENTS = ("brake_start", "brake_full", "collision", "rest")
"""The pipeline's events after a decision: the intervention's brake, the crash, the rest."""

MODULES = ("baseline", "cms", "fcw")
"""The system modules of this package, imported once (each registers its systems)."""

DEFAULT_STUDY = ("baseline", "cms-1", "cms-2")
"""The systems a study runs unless told otherwise: the paper's three."""


def register(spec: SystemSpec) -> SystemSpec:
    """Add ``spec`` to the registry: its name must be new, and the event its decision logs is a
    kind of its own or another system's, not one of the pipeline's (``detected``, ``rest``, ...).
    A new kind joins the event order (:func:`event_kinds`)."""
    if spec.name in _REGISTRY:
        raise ValueError(f"system {spec.name!r} is registered twice")
    pipeline = _SENSOR_EVENTS + _LATER_EVENTS
    if spec.active and (not spec.trigger_event or spec.trigger_event in pipeline):
        raise ValueError(
            f"system {spec.name!r}: trigger_event {spec.trigger_event!r} must name the event of "
            f"its decision, not one of the pipeline's ({', '.join(pipeline)})"
        )
    _REGISTRY[spec.name] = spec
    _ORDER.clear()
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


def _decisions(specs: Any) -> tuple[str, ...]:
    return tuple(dict.fromkeys(s.trigger_event for s in specs if s.active))


def event_kinds() -> tuple[str, ...]:
    """Every event kind, in the order events at equal times are listed: :data:`EVENT_KINDS` (the
    pipeline's and the package's systems'), then the decision events that plug-in systems bring
    (``warning-haptic``), in the order they were registered."""
    ours = [s for s in _REGISTRY.values() if s.name in _BUILT_IN]
    first = (*_SENSOR_EVENTS, *_decisions(ours), *_LATER_EVENTS)
    return first + tuple(k for k in _decisions(_REGISTRY.values()) if k not in first)


def event_order() -> dict[str, int]:
    """Each event kind's place in :func:`event_kinds`: the event log's sort key at equal times."""
    if not _ORDER:
        _ORDER.update((k, i) for i, k in enumerate(event_kinds()))
    return _ORDER


# Importing the package registers every system of the package (and the parameter components
# they bring), so whoever imports crashviz.sim.systems sees them all: the CLI, the study, the
# sweep, the app. Plug-ins add theirs when they are loaded (load_file, load_installed).
_BUILT_IN: tuple[str, ...] = ()
for _module in MODULES:
    importlib.import_module(f"crashviz.sim.systems.{_module}")
_BUILT_IN = names()

EVENT_KINDS: tuple[str, ...] = event_kinds()
"""The event kinds of the pipeline and the package's systems, in the order events at equal
times are listed: ``detected``, ``lost``, the decisions (``triggered``, ``warning``),
``brake_start``, ``brake_full``, ``collision``, ``rest``. Plug-ins add theirs after
(:func:`event_kinds`)."""
