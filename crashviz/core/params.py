"""Every simulation parameter, declared once: one frozen msgspec Struct per component.

A component (sensor, CMS, FCW, simulation) is a :class:`Component` whose fields carry their
default, their limits and a description with the unit in ``msgspec.Meta``. Everything else is
generated from that one declaration, so a parameter has one spelling and one home:

- the case's ``[simulation]`` table (``[simulation.sensor]``, ``[simulation.cms]``, and one
  sub-table per registered component, e.g. ``[simulation.fcw]``): :func:`from_mapping`, errors
  as ``where.key: rule``;
- the sweep axes: :func:`sweep_axes` (``ttc_threshold``, ``opening_deg``, ``fcw_reaction_time``);
- the command-line flags with their help and default (``--ttc-threshold``, ``--opening-deg``,
  ``--fcw-reaction-time``): built from these declarations by :mod:`crashviz.cli.flags`;
- :func:`nominal`, every value by component, for ``summary.json`` and the report's assumptions
  (:func:`crashviz.analysis.report.parameter_rows`).

A system that brings its own parameters (the FCW's driver) declares its component in its own
module and registers it (:func:`register_component`), so adding a system touches no file here.

The name of a parameter is its field name, prefixed with the component's ``prefix`` where two
components share a field name (the FCW's ``ttc_threshold`` is ``fcw_ttc_threshold`` on the
command line and in sweeps). Old spellings (``opening_angle_deg``, ``ray_count`` in sweep files)
are accepted for one release with a deprecation warning (:data:`DEPRECATED`).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

import msgspec
import numpy as np
from msgspec import Meta
from msgspec import inspect as mi

from crashviz.core.units import G, rad

# --------------------------------------------------------------------------------------------
# Constants that are not parameters of a component but are shared by several of them
# --------------------------------------------------------------------------------------------

PENETRATION_TIME = 0.03
"""Default penetration time [s] after first contact before the geometric rule is applied (the
paper's 30 ms); a case stores its own value in ``collision.penetration_time``."""


class Component(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of the parameter components: constructing one checks every declared limit, so a
    value object that exists is valid (errors name ``component.field``)."""

    component: ClassVar[str] = ""
    """Name of the component: its sub-table in ``[simulation]`` and its word in messages."""
    prefix: ClassVar[str] = ""
    """Prefix of its parameters' names on the command line and in sweeps."""
    title: ClassVar[str] = ""
    """Heading of its group of command-line flags (default: ``component``)."""

    def __post_init__(self) -> None:
        for f in _fields(type(self)):
            if f.name in _NESTED.get(type(self), {}) or (type(self), f.name) in _INTERNAL:
                continue
            problem = value_problem(getattr(self, f.name), f.type)
            if problem is not None:
                raise ValueError(f"{self.component}.{f.name}: {problem}")


# --------------------------------------------------------------------------------------------
# The components
# --------------------------------------------------------------------------------------------


class SensorParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Ray sensor (paper, "Sensor representation"): ``rays`` rays spread evenly over the opening
    angle, closest hit only (so occluders block), up to ``range``. ``mount`` is the mount point
    in the vehicle frame (ISO 8855, m from the CoG; None: the front centre ``(cog_to_front, 0)``)
    and ``yaw_deg`` the boresight relative to the heading.

    Sources: range 150 m and opening 145 deg are the Ibeo ScaLa the paper uses (its ref. [21]);
    the ray count, one per degree of the opening, is ours (the paper gives none).
    """

    component: ClassVar[str] = "sensor"

    rays: Annotated[int, Meta(ge=1, le=100_000, description="number of rays")] = 145
    opening_deg: Annotated[
        float, Meta(ge=0.0, le=360.0, description="horizontal opening angle [deg]")
    ] = 145.0
    range: Annotated[float, Meta(gt=0.0, description="sensor range [m]")] = 150.0
    mount: (
        Annotated[
            tuple[float, float],
            Meta(description="mount point X Y in the vehicle frame [m] (default: front centre)"),
        ]
        | None
    ) = None
    yaw_deg: Annotated[float, Meta(description="boresight relative to the heading [deg]")] = 0.0

    @property
    def opening(self) -> float:
        """Opening angle [rad]."""
        return rad(self.opening_deg)

    @property
    def yaw(self) -> float:
        """Boresight relative to the heading [rad]."""
        return rad(self.yaw_deg)

    def ray_offsets(self) -> np.ndarray:
        """Ray angles relative to the vehicle heading [rad], shape (rays,), ascending (CCW)."""
        if self.rays == 1:
            return np.array([self.yaw])
        return self.yaw + np.linspace(-0.5 * self.opening, 0.5 * self.opening, self.rays)


class CMSParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Collision mitigation system (paper, "ADAS simulation"): triggers when the TTC of a detected
    object drops below ``ttc_threshold`` and brakes with ``deceleration`` after ``latency``,
    built up linearly over ``lag``; the brake never exceeds the road's grip.

    Sources: threshold and deceleration from the paper. Latency 0.1 s: the application time of
    hydraulic brakes is usually below 0.1 s (Limpert, Motor Vehicle Accident Reconstruction and
    Cause Analysis, 3rd ed., sec. 20-3); sensing and decision time is inside the 10 ms frame.
    Lag 0.26 s: EEC Directive 71/320 allows 0.36 s of brake response plus build-up time for M1
    cars (Bosch, Automotive Brake Systems, 1995, p. 18), reached 0.36 s after the trigger.
    """

    component: ClassVar[str] = "cms"
    title: ClassVar[str] = "CMS"

    ttc_threshold: Annotated[float, Meta(ge=0.0, description="trigger when TTC < this [s]")] = 1.8
    deceleration: Annotated[float, Meta(gt=0.0, description="full brake deceleration [m/s^2]")] = (
        8.0
    )
    latency: Annotated[float, Meta(ge=0.0, description="trigger to brake start [s]")] = 0.1
    lag: Annotated[float, Meta(ge=0.0, description="brake build-up time [s]")] = 0.26

    def full_deceleration(self, road_friction: float) -> float:
        """Reachable full deceleration [m/s^2]: the request limited by the road, ``mu_road * G``."""
        return min(self.deceleration, road_friction * G)


WHEEL_CHOICES = ("case", "locked", "rolling", "braked")
"""Per-run wheel settings of the run-out: ``case`` keeps the case's ``[[collision.runout]]`` (or
the default from the pre-crash state), the others set all four wheels of that vehicle."""


class RunOutParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Post-crash run-out on four tyres (:mod:`crashviz.sim.runout` documents the model).

    Sources: rolling resistance 0.015, the upper end of passenger-car tyres on asphalt
    (0.010-0.015; Wong, Theory of Ground Vehicles, 4th ed., ch. 1); cornering stiffness per unit
    load 11.5 per rad, i.e. 0.2 per degree, the typical cornering coefficient of passenger-car
    tyres (Gillespie, Fundamentals of Vehicle Dynamics, 1992, ch. 6). Step, rest thresholds and
    the approach-speed threshold are numerical choices of ours (docs/simulation.md).
    """

    component: ClassVar[str] = "runout"
    prefix: ClassVar[str] = "runout_"
    title: ClassVar[str] = "run-out"

    step: Annotated[
        float,
        Meta(
            gt=0.0,
            le=0.05,
            description="longest run-out step while a contact is ongoing or could start [s]",
        ),
    ] = 0.002
    coarse_step: Annotated[
        float,
        Meta(gt=0.0, le=0.1, description="longest run-out step far from contacts [s]"),
    ] = 0.01
    tolerance: Annotated[
        float,
        Meta(gt=0.0, le=0.01, description="run-out error tolerance per free step [m]"),
    ] = 1e-3
    rolling_resistance: Annotated[
        float, Meta(ge=0.0, le=0.5, description="rolling resistance coefficient of a rolling wheel")
    ] = 0.015
    cornering_stiffness: Annotated[
        float, Meta(gt=0.0, description="tyre cornering stiffness per unit load [1/rad]")
    ] = 11.5
    rest_speed: Annotated[float, Meta(gt=0.0, description="at rest below this CoG speed [m/s]")] = (
        0.05
    )
    rest_yaw_rate: Annotated[
        float, Meta(gt=0.0, description="at rest below this yaw rate [rad/s]")
    ] = 0.02
    min_approach_speed: Annotated[
        float,
        Meta(ge=0.0, description="slower contacts are persistent contacts, not impacts [m/s]"),
    ] = 0.5
    reaction_time: Annotated[
        float,
        Meta(
            ge=0.0,
            description="default post-crash wheels: a driver who was not braking brakes after "
            "this time from the impact [s]",
        ),
    ] = 1.5
    driver_deceleration: Annotated[
        float,
        Meta(
            gt=0.0,
            description="default post-crash wheels: the deceleration that driver brakes at [m/s^2]",
        ),
    ] = 6.5
    wheels1: Annotated[
        Literal["case", "locked", "rolling", "braked"],
        Meta(description="vehicle 1 wheels: case, locked, rolling or braked"),
    ] = "case"
    wheels2: Annotated[
        Literal["case", "locked", "rolling", "braked"],
        Meta(description="vehicle 2 wheels: case, locked, rolling or braked"),
    ] = "case"
    deceleration1: (
        Annotated[float, Meta(ge=0.0, description="vehicle 1 braked-wheel deceleration [m/s^2]")]
        | None
    ) = None
    deceleration2: (
        Annotated[float, Meta(ge=0.0, description="vehicle 2 braked-wheel deceleration [m/s^2]")]
        | None
    ) = None


class SimParams(Component, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Forward-simulation settings (SI) with the system components.

    ``dt``: sensor/system frame period and collision-check step. ``horizon``: end of the
    simulation on the case time axis; None means the case's collision time plus ``extra_time``
    (a braked vehicle reaches the conflict zone later, so we look past the original crash).
    ``runout_limit``: longest post-crash run-out. ``contact``: where the first impact's POI and
    contact plane come from (:func:`crashviz.sim.stages.choose_contact`). ``record``: build the
    replay time series (off for studies, where only the result matters; not a user parameter).
    ``plugged``: the values of components that system modules register
    (:func:`register_component`), read with :meth:`part`; only the ones a run sets are stored.
    """

    component: ClassVar[str] = "simulation"

    dt: Annotated[float, Meta(gt=0.0, description="frame period [s]")] = 0.01
    horizon: Annotated[float, Meta(gt=0.0, description="end time on the case axis [s]")] | None = (
        None
    )
    extra_time: Annotated[
        float, Meta(ge=0.0, description="default horizon = case collision + this [s]")
    ] = 3.0
    runout_limit: Annotated[float, Meta(ge=0.0, description="longest post-crash run-out [s]")] = (
        10.0
    )
    contact: Annotated[
        Literal["auto", "case", "rule"],
        Meta(
            description="POI and contact plane of the first impact: auto (the case's recorded "
            "ones where the collision poses are the case's configuration, the geometric rule "
            "elsewhere), case (the recorded ones, carried with the vehicles) or rule (the "
            "geometric rule)"
        ),
    ] = "auto"
    sensor: SensorParams = msgspec.field(default_factory=SensorParams)
    cms: CMSParams = msgspec.field(default_factory=CMSParams)
    runout: RunOutParams = msgspec.field(default_factory=RunOutParams)
    plugged: dict[str, Any] = msgspec.field(default_factory=dict)
    record: bool = True

    def part(self, name: str) -> Any:
        """Component ``name``: ``sensor``, ``cms`` or one a system module registered
        (:func:`register_component`; its defaults unless this run sets it)."""
        if name in _NESTED[SimParams]:
            return getattr(self, name)
        found = self.plugged.get(name)
        return found if found is not None else _PLUGGED[name]()


_NESTED: dict[type, dict[str, type[Component]]] = {
    SimParams: {"sensor": SensorParams, "cms": CMSParams, "runout": RunOutParams}
}
_INTERNAL = {(SimParams, "record"), (SimParams, "plugged")}  # fields that are not parameters
_PLUGGED: dict[str, type[Component]] = {}


def register_component(cls: type[Component]) -> type[Component]:
    """Make a system's own component (e.g. the FCW's) part of the schema: its sub-table of
    ``[simulation]``, its flags, sweep axes and assumptions text, like the built-in ones."""
    name = cls.component
    if not name or name in _NESTED[SimParams] or name in _PLUGGED or name in ("simulation",):
        raise ValueError(f"parameter component {name!r} is registered twice or has no name")
    _PLUGGED[name] = cls
    sweep_axes.cache_clear()
    return cls


def components() -> tuple[type[Component], ...]:
    """Every component, in the order flags, axes and assumptions are listed (the registered
    ones after the built-in ones; import :mod:`crashviz.sim.systems` to have them all)."""
    return (SimParams, SensorParams, CMSParams, RunOutParams, *_PLUGGED.values())


def with_part(params: SimParams, part: Component) -> SimParams:
    """``params`` with component ``part`` (built-in or registered) replaced."""
    name = part.component
    if name in _NESTED[SimParams]:
        return msgspec.structs.replace(params, **{name: part})
    return msgspec.structs.replace(params, plugged={**params.plugged, name: part})


def _sub(cls: type[Component]) -> dict[str, type[Component]]:
    """Sub-components of ``cls`` by name (the built-in ones and, for the simulation, the
    registered ones)."""
    nested = _NESTED.get(cls, {})
    return {**nested, **_PLUGGED} if cls is SimParams else nested


DEPRECATED: dict[str, str] = {"opening_angle_deg": "opening_deg", "ray_count": "rays"}
"""Old sweep-axis spellings -> their one name (accepted for one release, with a warning)."""


# --------------------------------------------------------------------------------------------
# Type information and checks (structured: from msgspec's type info, never from message text)
# --------------------------------------------------------------------------------------------


@functools.cache
def _fields(cls: type) -> tuple[mi.Field, ...]:
    # cached: type_info is costly, and every construction checks its fields (studies build
    # parameter objects per run)
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    return info.fields


@functools.cache
def parameters(cls: type[Component]) -> tuple[mi.Field, ...]:
    """The user parameters of a component (nested components and internal fields left out)."""
    nested = _NESTED.get(cls, {})
    return tuple(f for f in _fields(cls) if f.name not in nested and (cls, f.name) not in _INTERNAL)


def unwrap(t: Any) -> Any:
    """The type behind msgspec's ``Metadata`` (which carries the description) and ``X | None``."""
    if isinstance(t, mi.Metadata):
        t = t.type
    if isinstance(t, mi.UnionType):
        real = [unwrap(x) for x in t.types if not isinstance(x, mi.NoneType)]
        return real[0] if len(real) == 1 else t
    return t


def _optional(t: Any) -> bool:
    t = t.type if isinstance(t, mi.Metadata) else t
    return isinstance(t, mi.UnionType) and any(isinstance(x, mi.NoneType) for x in t.types)


def _bounds(t: Any) -> str:
    parts = []
    for attr, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        v = getattr(t, attr, None)
        if v is not None:
            parts.append(f"{op} {v:g}")
    return " and ".join(parts)


def value_problem(value: Any, t: Any) -> str | None:
    """None if ``value`` fits the type info ``t``, else the rule it breaks."""
    if value is None:
        return None if _optional(t) else "must be given"
    t = unwrap(t)
    if isinstance(t, mi.BoolType):
        return None if isinstance(value, bool) else "must be true or false"
    if isinstance(t, mi.LiteralType):
        return None if value in t.values else "must be one of " + ", ".join(map(str, t.values))
    if isinstance(t, mi.IntType):
        if isinstance(value, bool) or not isinstance(value, int):
            return "must be an integer"
    elif isinstance(t, mi.FloatType):
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be a finite number"
        if not math.isfinite(value):
            return "must be a finite number"
    elif isinstance(t, mi.TupleType):
        if not isinstance(value, list | tuple) or len(value) != len(t.item_types):
            return f"must be a list of {len(t.item_types)} numbers"
        for v, it in zip(value, t.item_types, strict=True):
            if value_problem(v, it) is not None:
                return f"must be a list of {len(t.item_types)} finite numbers"
        return None
    else:
        return None
    for attr, ok in (
        ("ge", lambda b: value >= b),
        ("gt", lambda b: value > b),
        ("le", lambda b: value <= b),
        ("lt", lambda b: value < b),
    ):
        b = getattr(t, attr, None)
        if b is not None and not ok(b):
            return f"must be {_bounds(t)}"
    return None


def coerce(value: Any, t: Any) -> Any:
    """The checked value in the field's Python type (ints given for floats become floats)."""
    if value is None:
        return None
    t = unwrap(t)
    if isinstance(t, mi.FloatType):
        return float(value)
    if isinstance(t, mi.TupleType):
        return tuple(float(v) for v in value)
    return value


def is_int(f: mi.Field) -> bool:
    """Whether parameter ``f`` takes integers."""
    return isinstance(unwrap(f.type), mi.IntType)


def description(f: mi.Field) -> str:
    """The field's declared description (with its unit)."""
    t = f.type
    if isinstance(t, mi.UnionType):
        t = next(x for x in t.types if not isinstance(x, mi.NoneType))
    if isinstance(t, mi.Metadata) and t.extra_json_schema:
        return str(t.extra_json_schema.get("description", f.name))
    return f.name


# --------------------------------------------------------------------------------------------
# Generated: the case's [simulation] table
# --------------------------------------------------------------------------------------------


def from_mapping(
    table: Mapping[str, Any] | None,
    base: SimParams | None = None,
    where: str = "simulation",
) -> SimParams:
    """Overlay a ``[simulation]`` table onto ``base`` (default :class:`SimParams`); sub-tables
    ``sensor``, ``cms``, ``fcw``. Raises ValueError naming ``where.key`` for an unknown key or a
    value that breaks its declared rule."""
    base = SimParams() if base is None else base
    if not table:
        return base
    return _overlay(SimParams, base, table, where)


def _overlay(cls: type[Component], base: Component, table: Mapping[str, Any], where: str) -> Any:
    if not isinstance(table, Mapping):
        raise ValueError(f"{where}: must be a table")
    nested = _sub(cls)
    fields = {f.name: f for f in parameters(cls)}
    known = sorted([*fields, *nested])
    changes: dict[str, Any] = {}
    for key, value in table.items():
        if key in nested:
            assert isinstance(base, SimParams)
            part = _overlay(nested[key], base.part(key), value, f"{where}.{key}")
            if key in _PLUGGED:
                changes["plugged"] = {**changes.get("plugged", base.plugged), key: part}
            else:
                changes[key] = part
            continue
        f = fields.get(key)
        if f is None:
            raise ValueError(f"{where}.{key}: unknown key (known: {', '.join(known)})")
        problem = value_problem(value, f.type)
        if problem is not None:
            raise ValueError(f"{where}.{key}: {problem}")
        changes[key] = coerce(value, f.type)
    return msgspec.structs.replace(base, **changes)


def problems(table: Any, where: str = "simulation") -> list[tuple[str, str]]:
    """Every problem of a ``[simulation]`` table as (field path, rule) pairs, all of them, not
    the first (for case validation)."""
    out: list[tuple[str, str]] = []
    _problems(SimParams, table, where, out)
    return out


def _problems(cls: type[Component], table: Any, where: str, out: list[tuple[str, str]]) -> None:
    if not isinstance(table, Mapping):
        out.append((where, "must be a table"))
        return
    nested = _sub(cls)
    fields = {f.name: f for f in parameters(cls)}
    known = sorted([*fields, *nested])
    for key, value in table.items():
        if key in nested:
            _problems(nested[key], value, f"{where}.{key}", out)
        elif key not in fields:
            out.append((f"{where}.{key}", f"unknown key (known: {', '.join(known)})"))
        else:
            problem = value_problem(value, fields[key].type)
            if problem is not None:
                out.append((f"{where}.{key}", problem))


# --------------------------------------------------------------------------------------------
# Generated: sweep axes
# --------------------------------------------------------------------------------------------


@functools.cache
def sweep_axes() -> dict[str, tuple[type[Component], mi.Field]]:
    """Sweepable scalar parameters by their one name (``prefix + field``): numbers only."""
    axes: dict[str, tuple[type[Component], mi.Field]] = {}
    for cls in components()[1:]:
        for f in parameters(cls):
            if isinstance(unwrap(f.type), mi.IntType | mi.FloatType):
                axes[cls.prefix + f.name] = (cls, f)
    return axes


def axis_problem(name: str, value: Any) -> str | None:
    """The rule a sweep value of axis ``name`` breaks, or None."""
    _, f = sweep_axes()[name]
    return value_problem(value, f.type)


def axis_rule(name: str) -> str:
    """The declared limits of sweep axis ``name`` as text (e.g. ``>= 0``)."""
    _, f = sweep_axes()[name]
    return _bounds(unwrap(f.type)) or "a number"


def canonical_axis(name: str, where: str) -> str:
    """A sweep axis name in its one spelling; an old spelling warns once per use."""
    new = DEPRECATED.get(name)
    if new is None:
        return name
    warnings.warn(
        f"{where}.{name}: deprecated spelling, use {new} (accepted for one more release)",
        FutureWarning,
        stacklevel=3,
    )
    return new


def with_axes(base: SimParams, values: Mapping[str, Any]) -> SimParams:
    """``base`` with the sweep-axis values in ``values`` (unknown names are left to the caller)."""
    axes = sweep_axes()
    by_component: dict[type[Component], dict[str, Any]] = {}
    for name, value in values.items():
        if name in axes:
            cls, f = axes[name]
            by_component.setdefault(cls, {})[f.name] = coerce(value, f.type)
    for cls, kw in by_component.items():
        base = with_part(base, msgspec.structs.replace(base.part(cls.component), **kw))
    return base


# --------------------------------------------------------------------------------------------
# Generated: what the report and summary.json say was assumed
# --------------------------------------------------------------------------------------------


def nominal(params: SimParams | None = None) -> dict[str, dict[str, Any]]:
    """Every parameter's value by component (the defaults unless ``params`` is given)."""
    params = SimParams() if params is None else params
    out: dict[str, dict[str, Any]] = {}
    for cls in components():
        obj = params if cls is SimParams else params.part(cls.component)
        out[cls.component] = {f.name: getattr(obj, f.name) for f in parameters(cls)}
    out["collision"] = {"penetration_time": PENETRATION_TIME}
    return out
