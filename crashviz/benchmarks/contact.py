"""Speed of the geometric rule (crashviz.model.contact).

``contact_batch_per_s``: overlapping outline pairs per second through
:func:`crashviz.model.contact.geometric_contact_batch` (input validation included), random car-sized
poses that all overlap. ``contact_scalar_us``: microseconds for one pair through the scalar
:func:`crashviz.model.contact.geometric_contact`. Targets (issue 3): >= 200 thousand/s and <= 50 us.
"""

from __future__ import annotations

import math

import numpy as np

from crashviz.benchmarks import median_time
from crashviz.model.contact import (
    geometric_contact,
    geometric_contact_batch,
    outlines_overlap_batch,
)
from crashviz.model.vehicle import outline_world


def overlapping_pairs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n random pairs of car-sized outlines (B, 4, 2) that overlap (at least touch)."""
    rng = np.random.default_rng(seed)
    chunks1, chunks2, have = [], [], 0
    while have < n:
        m = 2 * (n - have) + 16
        length = rng.uniform(3.5, 5.5, (m, 2))
        width = rng.uniform(1.5, 2.0, (m, 2))
        front = 0.5 * length
        r = 3.0 * np.sqrt(rng.uniform(0.0, 1.0, m))
        phi = rng.uniform(-math.pi, math.pi, m)
        h = rng.uniform(-math.pi, math.pi, (m, 2))
        o1 = outline_world(length[:, 0], width[:, 0], front[:, 0], 0.0, 0.0, h[:, 0])
        o2 = outline_world(
            length[:, 1], width[:, 1], front[:, 1], r * np.cos(phi), r * np.sin(phi), h[:, 1]
        )
        keep = outlines_overlap_batch(o1, o2)
        chunks1.append(o1[keep])
        chunks2.append(o2[keep])
        have += int(keep.sum())
    return np.concatenate(chunks1)[:n], np.concatenate(chunks2)[:n]


def run(quick: bool = False) -> dict[str, float]:
    n = 20_000 if quick else 200_000
    repeats = 3 if quick else 7
    o1, o2 = overlapping_pairs(n)
    t_batch = median_time(lambda: geometric_contact_batch(o1, o2), repeats=repeats)
    a, b = o1[0].copy(), o2[0].copy()
    number = 200 if quick else 2000
    t_scalar = median_time(lambda: geometric_contact(a, b), repeats=repeats, number=number)
    return {
        "contact_batch_per_s": n / t_batch,
        "contact_scalar_us": t_scalar * 1e6,
    }
