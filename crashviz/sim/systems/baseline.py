"""The baseline: the accident as reconstructed, no system in either vehicle."""

from __future__ import annotations

from crashviz.sim.systems import register
from crashviz.sim.systems.base import SystemSpec

BASELINE = register(
    SystemSpec(name="baseline", label="Baseline (no system)", vehicle=None, family="baseline")
)
