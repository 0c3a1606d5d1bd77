"""The POI sensitivity map: delta-v over a grid of POIs around a centre, and its settings.

:class:`SensitivityModel` owns what the *POI sensitivity map* panel sets (reference, vehicle,
grid centre and size) and the last grid computed; :meth:`SensitivityModel.grid` reads the POI,
plane, e, mu and results from the explorer and the configuration from the editor, and computes
the grid with one :func:`crashviz.model.impact.impact_batch` call, reused while its inputs stay
the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from crashviz.app.casedata import Vehicles
from crashviz.app.checks import Refused
from crashviz.app.explorer import Explorer
from crashviz.core.units import ms_to_kmh
from crashviz.model.impact import impact_batch

MapReference = Literal["current", "reconstruction"]


@dataclass(frozen=True)
class SensitivityMap:
    """delta-v deviation over a square grid of POIs around a centre, same contact plane.

    ``deviation_kmh[j, i]`` belongs to the POI ``(xs[i], ys[j])``: the grid POI's delta-v minus the
    reference delta-v [km/h] for ``vehicle`` (0 or 1). ``separating[j, i]`` marks POIs at which the
    contact separates (no momentum exchange; their deviation is ``-reference``). ``limit_kmh`` is
    the colour-scale limit: the 95th percentile of |deviation| over the contacting POIs.
    """

    xs: np.ndarray
    ys: np.ndarray
    deviation_kmh: np.ndarray
    separating: np.ndarray
    vehicle: int
    reference: MapReference
    reference_kmh: float
    limit_kmh: float
    delta_v_kmh: np.ndarray | None = None
    """The grid's own delta-v [km/h] of ``vehicle`` (deviation + reference); the same array
    object as long as the grid's inputs do not change, so a drawing can redo its contours only
    when the grid changes."""

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the grid POIs."""
        return float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1])


@dataclass
class SensitivityModel:
    """The map's settings: colour relative to the ``current`` result or the
    ``reconstruction``'s, which ``vehicle``'s delta-v (0 or 1), the grid's ``half_size`` [m] and
    ``resolution`` (POIs per side) and its ``centre`` [m] (the reconstruction's POI when a case
    opens, the current POI after a re-centre: the map does not follow every POI move)."""

    reference: MapReference = "current"
    vehicle: int = 0
    half_size: float = 2.5
    resolution: int = 100
    centre: tuple[float, float] | None = None
    _cache: tuple[Any, Any] | None = field(default=None, repr=False)

    def set_reference(self, reference: str) -> None:
        if reference not in ("current", "reconstruction"):
            raise Refused(
                f"Map reference must be 'current' or 'reconstruction' (got {reference!r})"
            )
        self.reference = reference  # type: ignore[assignment]

    def set_vehicle(self, vehicle: int) -> None:
        if vehicle not in (0, 1):
            raise Refused(f"Map vehicle must be 0 or 1 (got {vehicle!r})")
        self.vehicle = int(vehicle)

    def recentre(self, poi: tuple[float, float]) -> None:
        """A new case, or *Re-centre map*: the grid around ``poi`` [m]."""
        self.centre = (float(poi[0]), float(poi[1]))

    def grid(
        self,
        vehicles: Vehicles,
        ex: Explorer,
        *,
        n: int | None = None,
        half_size: float | None = None,
        centre: tuple[float, float] | None = None,
    ) -> SensitivityMap | None:
        """delta-v deviation on an ``n`` x ``n`` grid of POIs centred on ``centre`` [m] (default:
        the explorer's POI), at the explorer's plane, e and mu and the configuration
        ``vehicles``; None when the reference has no value. The batch is reused while the grid's
        inputs (centre, plane, e, mu, configuration, vehicle) stay the same: a POI move then only
        shifts the reference."""
        n = self.resolution if n is None else int(n)
        h = self.half_size if half_size is None else float(half_size)
        ref = ex.result if self.reference == "current" else ex.reference
        if ref is None:
            return None
        centre = ex.poi if centre is None else (float(centre[0]), float(centre[1]))
        k = self.vehicle
        key = (centre, n, h, ex.contact_plane_angle, ex.restitution, ex.friction, k,
               tuple((v.vehicle, v.state) for v in vehicles))  # fmt: skip
        if self._cache is not None and self._cache[0] == key:
            xs, ys, dv_kmh, separating = self._cache[1]
        else:
            xs = centre[0] + np.linspace(-h, h, n)
            ys = centre[1] + np.linspace(-h, h, n)
            gx, gy = np.meshgrid(xs, ys)  # [j, i] -> (xs[i], ys[j])
            b = n * n
            v1, v2 = vehicles
            batch = impact_batch(
                mass=np.broadcast_to([v1.mass, v2.mass], (b, 2)),
                yaw_inertia=np.broadcast_to([v1.yaw_inertia, v2.yaw_inertia], (b, 2)),
                position=np.broadcast_to([v1.position, v2.position], (b, 2, 2)),
                velocity=np.broadcast_to([v1.velocity, v2.velocity], (b, 2, 2)),
                yaw_rate=np.broadcast_to([v1.yaw_rate, v2.yaw_rate], (b, 2)),
                poi=np.stack([gx.ravel(), gy.ravel()], axis=1),
                contact_plane_angle=ex.contact_plane_angle,
                restitution=ex.restitution,
                friction=ex.friction,
            )
            dv_kmh = ms_to_kmh(batch.delta_v_abs[:, k]).reshape(n, n)
            separating = batch.separating.reshape(n, n)
            self._cache = (key, (xs, ys, dv_kmh, separating))
        ref_kmh = float(ms_to_kmh(float(ref.delta_v_abs[k])))
        dev = dv_kmh - ref_kmh
        finite = np.abs(dev[np.isfinite(dev) & ~separating])
        # The colour scale spans the 95th percentile of |deviation| over contacting POIs: a few
        # extreme lever arms at the grid's corners would otherwise wash out the structure.
        limit = float(np.percentile(finite, 95.0)) if finite.size else 0.0
        return SensitivityMap(
            xs=xs,
            ys=ys,
            deviation_kmh=dev,
            separating=separating,
            vehicle=k,
            reference=self.reference,
            reference_kmh=ref_kmh,
            limit_kmh=limit,
            delta_v_kmh=dv_kmh,
        )
