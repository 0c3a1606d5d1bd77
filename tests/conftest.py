"""Shared test configuration: hypothesis profiles sized for a 2-core shared machine."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# numba compiles on first call, so per-example deadlines would be noise. CI runs a bigger, fixed
# sample (derandomize) so that a landing does not depend on the draw; local runs explore anew.
settings.register_profile(
    "default", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci",
    deadline=None,
    max_examples=300,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")
