"""The baseline: the accident as reconstructed, no system in either vehicle."""

from __future__ import annotations

from crashviz.systems import register
from crashviz.systems.base import SystemSpec

BASELINE = register(
    SystemSpec(name="baseline", label="Baseline (no system)", vehicle=None, family="baseline")
)
