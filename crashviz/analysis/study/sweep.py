"""Parameter sweeps: a grid or a seeded random sample of CMS, sensor and case-variation parameters.

Each variant is a full effectivity study (every case x baseline, CMS in vehicle 1, CMS in vehicle
2). A sweep file is TOML or JSON::

    mode = "grid"            # "grid" (Cartesian product) or "random" (seeded sample)
    samples = 200            # random: number of variants
    seed = 1                 # random sampling and position jitter
    repeats = 1              # variants per grid point / sample, each with its own jitter draw

    [parameters]             # grid: a value or a list of values
    ttc_threshold = [1.2, 1.8, 2.4]
    speed_scale = [0.9, 1.0, 1.1]
    # random: a value, a list (uniform choice), {min, max} (uniform) or {mean, std} (normal)
    latency = {min = 0.0, max = 0.3}

System parameters have the names :mod:`crashviz.core.params` declares (the same as the case's
``[simulation]`` keys and the command-line flags): ``ttc_threshold``, ``deceleration``,
``latency``, ``lag`` (CMS); ``rays``, ``opening_deg``, ``range``, ``yaw_deg`` (sensor);
``fcw_ttc_threshold``, ``fcw_reaction_time``, ``fcw_buildup``, ``fcw_deceleration`` (FCW).
``opening_angle_deg`` and ``ray_count`` are old spellings, accepted for one more release with a
warning. Case variations: ``speed_scale`` [-] (factor on every vehicle's initial speed) and
``position_jitter_m`` [m] (standard deviation of a normal shift of each vehicle's start along its
own path, drawn per variant, case and vehicle from the seed). Parameters not
given keep the case's or the system's defaults.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import crashviz.sim.systems  # noqa: F401  (registers the systems and their parameter components)
from crashviz.analysis.study.executor import StudyError
from crashviz.core import params as params_schema
from crashviz.core.errors import InputError
from crashviz.core.formats import read_table

CASE_PARAMETERS: dict[str, tuple[type, Any, str]] = {
    "speed_scale": (float, lambda v: v > 0, "> 0"),
    "position_jitter_m": (float, lambda v: v >= 0, ">= 0 m"),
}
"""Case variations (not system parameters, so not in :mod:`crashviz.core.params`): name -> (kind,
check, description of the check)."""


def _axis(name: str) -> tuple[type, Any, str]:
    cls, f = params_schema.sweep_axes()[name]
    kind = int if params_schema.is_int(f) else float
    return (
        kind,
        lambda v: params_schema.axis_problem(name, v) is None,
        params_schema.axis_rule(name),
    )


# name -> (kind, check, description of the check): the system parameters come from the one
# schema (crashviz.core.params), so a sweep axis has the same name as the case key and the flag
PARAMETERS: dict[str, tuple[type, Any, str]] = {
    **{name: _axis(name) for name in params_schema.sweep_axes()},
    **CASE_PARAMETERS,
}
SYSTEM_PARAMETERS = tuple(params_schema.sweep_axes())


@dataclass(frozen=True)
class Variant:
    """One parameter variant: ``name`` (``nominal`` or ``v00042``), sorted ``params`` pairs.

    ``seed`` (only with position jitter) makes the jitter draw reproducible and part of the key.
    """

    name: str
    params: tuple[tuple[str, Any], ...]

    def get(self, key: str, default: Any = None) -> Any:
        return dict(self.params).get(key, default)


NOMINAL = Variant("nominal", ())


def _spec(name: str) -> tuple[type, Any, str]:
    """Kind, check and rule of parameter ``name`` (an old spelling finds its new name's)."""
    return PARAMETERS[params_schema.DEPRECATED.get(name, name)]


def _check_value(src: str, name: str, value: Any) -> Any:
    kind, ok, what = _spec(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StudyError(f"{src}: parameters.{name}: must be a number, got {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise StudyError(f"{src}: parameters.{name}: must be an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise StudyError(f"{src}: parameters.{name}: must be finite")
    if not ok(value):
        raise StudyError(f"{src}: parameters.{name}: must be {what}, got {value!r}")
    return value


def _int(src: str, doc: Mapping[str, Any], key: str, default: int, lo: int) -> int:
    v = doc.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise StudyError(f"{src}: {key}: must be an integer >= {lo}, got {v!r}")
    return v


def load_sweep(path: str | Path) -> list[Variant]:
    """Variants of a sweep file (TOML or JSON); errors name the file and the field."""
    src = str(path)
    try:
        doc = read_table(path, what="sweep")
    except InputError as exc:
        raise StudyError(exc.problems) from None
    return parse_sweep(doc, src)


def parse_sweep(doc: Mapping[str, Any], src: str = "sweep") -> list[Variant]:
    """Variants of a parsed sweep document (see the module docstring for the format)."""
    if not isinstance(doc, Mapping):
        raise StudyError(f"{src}: must be a table")
    known = {"mode", "samples", "seed", "repeats", "parameters"}
    for k in doc:
        if k not in known:
            raise StudyError(f"{src}: {k}: unknown key (known: {', '.join(sorted(known))})")
    mode = doc.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise StudyError(f"{src}: mode: must be 'grid' or 'random', got {mode!r}")
    seed = _int(src, doc, "seed", 0, 0)
    repeats = _int(src, doc, "repeats", 1, 1)
    params = doc.get("parameters", {})
    if not isinstance(params, Mapping) or not params:
        raise StudyError(f"{src}: parameters: must be a non-empty table")
    for name in params:
        if name not in PARAMETERS and name not in params_schema.DEPRECATED:
            raise StudyError(
                f"{src}: parameters.{name}: unknown parameter (known: {', '.join(PARAMETERS)})"
            )
    names = sorted(params)
    rng = np.random.default_rng(seed)
    points: list[dict[str, Any]] = []
    if mode == "grid":
        if "samples" in doc:
            raise StudyError(f"{src}: samples: only for mode = 'random'")
        axes = []
        for name in names:
            v = params[name]
            values = v if isinstance(v, list) else [v]
            if not values:
                raise StudyError(f"{src}: parameters.{name}: empty list")
            axes.append([_check_value(src, name, x) for x in values])
        points = [dict(zip(names, combo, strict=True)) for combo in itertools.product(*axes)]
    else:
        samples = _int(src, doc, "samples", 0, 1)
        draws = {name: _sampler(src, name, params[name]) for name in names}
        for _ in range(samples):
            points.append({name: draws[name](rng) for name in names})
    # one spelling from here on: an old name is accepted (with a warning) and stored as the new one
    canonical = {n: params_schema.canonical_axis(n, f"{src}: parameters") for n in names}
    variants: list[Variant] = []
    for i, p in enumerate(points):
        for r in range(repeats):
            q = {canonical[k]: v for k, v in p.items()}
            if q.get("position_jitter_m", 0.0) > 0.0:
                # One seed per variant so jitter draws differ between variants but not between runs.
                q["seed"] = int(np.random.SeedSequence([seed, i, r]).generate_state(1)[0])
            variants.append(Variant(f"v{len(variants):05d}", tuple(sorted(q.items()))))
    return variants


def _sampler(src: str, name: str, spec: Any):
    kind, ok, _ = _spec(name)
    if isinstance(spec, list):
        values = [_check_value(src, name, x) for x in spec]
        if not values:
            raise StudyError(f"{src}: parameters.{name}: empty list")
        return lambda rng: values[int(rng.integers(len(values)))]
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys == {"min", "max"}:
            lo, hi = (_check_value(src, name, spec[k]) for k in ("min", "max"))
            if hi < lo:
                raise StudyError(f"{src}: parameters.{name}.max: must be >= min")
            if kind is int:
                return lambda rng: int(rng.integers(lo, hi + 1))
            return lambda rng: float(rng.uniform(lo, hi))
        if keys == {"mean", "std"}:
            mean = _check_value(src, name, spec["mean"])
            std = float(spec["std"])
            if not std >= 0:
                raise StudyError(f"{src}: parameters.{name}.std: must be >= 0")

            def normal(rng):
                # Resample until the value is valid (a truncated normal): a negative latency is not a system.
                for _ in range(1000):
                    x = rng.normal(mean, std)
                    x = round(x) if kind is int else float(x)
                    if ok(x):
                        return x
                raise StudyError(
                    f"{src}: parameters.{name}: normal draws keep leaving the valid range"
                )

            return normal
        raise StudyError(f"{src}: parameters.{name}: a table must be {{min, max}} or {{mean, std}}")
    value = _check_value(src, name, spec)
    return lambda rng: value
