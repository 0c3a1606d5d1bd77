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

Parameters (SI; degrees only where the name says ``_deg``): ``ttc_threshold`` [s],
``deceleration`` [m/s^2], ``latency`` [s], ``lag`` [s] (CMS); ``opening_angle_deg`` [deg],
``range`` [m], ``ray_count`` [-] (sensor); ``speed_scale`` [-] (factor on every vehicle's initial
speed) and ``position_jitter_m`` [m] (standard deviation of a normal shift of each vehicle's
start along its own path, drawn per variant, case and vehicle from the seed). Parameters not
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

from crashviz.errors import InputError
from crashviz.formats import read_table
from crashviz.study.executor import StudyError

# name -> (kind, check, description of the check)
PARAMETERS: dict[str, tuple[type, Any, str]] = {
    "ttc_threshold": (float, lambda v: v >= 0, ">= 0 s"),
    "deceleration": (float, lambda v: v > 0, "> 0 m/s^2"),
    "latency": (float, lambda v: v >= 0, ">= 0 s"),
    "lag": (float, lambda v: v >= 0, ">= 0 s"),
    "opening_angle_deg": (float, lambda v: 0 <= v <= 360, "in [0, 360] deg"),
    "range": (float, lambda v: v > 0, "> 0 m"),
    "ray_count": (int, lambda v: v >= 1, ">= 1"),
    "speed_scale": (float, lambda v: v > 0, "> 0"),
    "position_jitter_m": (float, lambda v: v >= 0, ">= 0 m"),
}
CMS_PARAMETERS = ("ttc_threshold", "deceleration", "latency", "lag")
SENSOR_PARAMETERS = ("opening_angle_deg", "range", "ray_count")
CASE_PARAMETERS = ("speed_scale", "position_jitter_m")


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


def _check_value(src: str, name: str, value: Any) -> Any:
    kind, ok, what = PARAMETERS[name]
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
        if name not in PARAMETERS:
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
    variants: list[Variant] = []
    for i, p in enumerate(points):
        for r in range(repeats):
            q = dict(p)
            if q.get("position_jitter_m", 0.0) > 0.0:
                # One seed per variant so jitter draws differ between variants but not between runs.
                q["seed"] = int(np.random.SeedSequence([seed, i, r]).generate_state(1)[0])
            variants.append(Variant(f"v{len(variants):05d}", tuple(sorted(q.items()))))
    return variants


def _sampler(src: str, name: str, spec: Any):
    kind = PARAMETERS[name][0]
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
                    if PARAMETERS[name][1](x):
                        return x
                raise StudyError(
                    f"{src}: parameters.{name}: normal draws keep leaving the valid range"
                )

            return normal
        raise StudyError(f"{src}: parameters.{name}: a table must be {{min, max}} or {{mean, std}}")
    value = _check_value(src, name, spec)
    return lambda rng: value
