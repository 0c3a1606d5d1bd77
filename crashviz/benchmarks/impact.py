"""Impact-model speed: batch throughput on one core and the scalar (GUI) path latency."""

from __future__ import annotations

import numpy as np

from crashviz.benchmarks import median_time
from crashviz.model.impact import VehicleState, impact, impact_batch


def random_batch(n: int, seed: int = 0) -> dict:
    """Random but plausible impacts (masses, inertias, speeds of junction crashes)."""
    rng = np.random.default_rng(seed)
    return dict(
        mass=rng.uniform(800, 2500, (n, 2)),
        yaw_inertia=rng.uniform(1000, 4500, (n, 2)),
        position=rng.normal(0, 2, (n, 2, 2)),
        velocity=rng.normal(0, 15, (n, 2, 2)),
        yaw_rate=rng.normal(0, 0.5, (n, 2)),
        poi=rng.normal(0, 1, (n, 2)),
        contact_plane_angle=rng.uniform(-np.pi, np.pi, n),
        restitution=rng.uniform(0.0, 0.3, n),
        friction=rng.uniform(0.2, 0.8, n),
    )


def run(quick: bool = False) -> dict[str, float]:
    n = 200_000 if quick else 1_000_000
    kw = random_batch(n)
    t_batch = median_time(lambda: impact_batch(**kw), repeats=5 if quick else 9)
    v1 = VehicleState(1500.0, 2500.0, (0.0, 0.0), 0.0, (15.0, 0.0), 0.1)
    v2 = VehicleState(1200.0, 2000.0, (3.5, -1.5), 1.57, (0.0, 10.0), 0.0)
    number = 2_000 if quick else 10_000

    def scalar():
        for _ in range(number):
            impact(v1, v2, poi=(2.0, -0.5), contact_plane_angle=0.2, restitution=0.1, friction=0.5)

    t_scalar = median_time(scalar, repeats=5 if quick else 9) / number
    return {
        "impact_batch_size": n,
        "impact_batch_per_s": n / t_batch,
        "impact_scalar_us": t_scalar * 1e6,
    }
