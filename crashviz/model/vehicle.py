"""Vehicle parameters and the outline rectangle of paper Fig. 2.

The outline is a rectangle in the vehicle frame (ISO 8855: x forward, y left): front corners
``cog_to_front`` ahead of the CoG, rear corners ``length - cog_to_front`` behind it, ``width / 2``
to each side. Corners are returned counter-clockwise starting at the front-right corner.
"""

from __future__ import annotations

import functools

import msgspec
import numpy as np


def outline_local(length, width, cog_to_front) -> np.ndarray:
    """Outline corners in the vehicle frame [m], shape (..., 4, 2), counter-clockwise.

    Order: front-right, front-left, rear-left, rear-right.
    """
    length = np.asarray(length, dtype=float)
    width = np.asarray(width, dtype=float)
    d = np.asarray(cog_to_front, dtype=float)
    length, width, d = np.broadcast_arrays(length, width, d)
    rear = d - length
    half = 0.5 * width
    xs = np.stack([d, d, rear, rear], axis=-1)
    ys = np.stack([-half, half, half, -half], axis=-1)
    return np.stack([xs, ys], axis=-1)


@functools.lru_cache(maxsize=256)
def _local_scalar(length: float, width: float, cog_to_front: float) -> np.ndarray:
    """:func:`outline_local` of one vehicle, computed once per dimensions (read-only)."""
    local = outline_local(length, width, cog_to_front)
    local.setflags(write=False)
    return local


def outline_world(length, width, cog_to_front, x, y, heading) -> np.ndarray:
    """Outline corners in the ground frame [m], shape (..., 4, 2), counter-clockwise.

    ``x, y`` is the CoG position [m] and ``heading`` the yaw angle [rad], counter-clockwise from +x.
    All arguments broadcast against each other (a leading batch axis is the usual case).
    """
    if np.ndim(length) == 0 and np.ndim(width) == 0 and np.ndim(cog_to_front) == 0:
        local = _local_scalar(float(length), float(width), float(cog_to_front))
        if type(x) is float and type(y) is float and type(heading) is float:
            # one pose: the same arithmetic on scalars, without the array machinery
            c0 = np.cos(np.float64(heading))
            s0 = np.sin(np.float64(heading))
            out = np.empty((4, 2))
            for k in range(4):
                lx0 = local[k, 0]
                ly0 = local[k, 1]
                out[k, 0] = x + c0 * lx0 - s0 * ly0
                out[k, 1] = y + s0 * lx0 + c0 * ly0
            return out
    else:
        local = outline_local(length, width, cog_to_front)
    x, y, heading = (np.asarray(a, dtype=float) for a in (x, y, heading))
    c = np.cos(heading)[..., None]
    s = np.sin(heading)[..., None]
    lx = local[..., 0]
    ly = local[..., 1]
    wx = x[..., None] + c * lx - s * ly
    wy = y[..., None] + s * lx + c * ly
    return np.stack([wx, wy], axis=-1)


class Vehicle(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One vehicle's physical parameters, the one vehicle type of the case, the simulation and the
    app: mass [kg], yaw inertia about the CoG [kg m^2], outline length and width [m], wheelbase
    [m], and ``cog_to_front`` [m], the distance from the CoG to the front of the outline (paper
    Fig. 2: ``d``).

    Optional, for the post-crash run-out on four tyres (:mod:`crashviz.sim.runout`):
    ``cog_to_front_axle`` [m] (default: the wheelbase centred in the outline) and ``track`` [m]
    (default: 0.85 of the width)."""

    name: str
    mass: float
    yaw_inertia: float
    length: float
    width: float
    wheelbase: float
    cog_to_front: float
    cog_to_front_axle: float | None = None
    track: float | None = None

    def outline(self, x, y, heading) -> np.ndarray:
        """Outline corners [m] at CoG ``x, y`` and ``heading`` (broadcast), (..., 4, 2)."""
        return outline_world(self.length, self.width, self.cog_to_front, x, y, heading)
