"""The one brake model: a linear build-up to a held deceleration, added to a speed profile in
closed form.

Used by every system that brakes (the CMS after its latency, the driver after an FCW warning
and their reaction time): the brake starts at ``t_start``, its deceleration rises linearly over
``lag`` to ``full`` and is held to standstill, and the total never exceeds the road's grip.

Two execution models, one set of formulas: :class:`BrakedProfile` evaluates with numpy (any
array shape); its compiled twin :func:`braked_at`, beside it here, evaluates the same pieces
(:meth:`BrakedProfile.packed`) in the compiled kernels of :mod:`crashviz.sim.kinematics`.
"""

from __future__ import annotations

import bisect
import functools
import math

import numpy as np
from numba import njit

from crashviz.sim.motion import search_right

BRAKE_COLUMNS = ("t_start", "v_start", "d_start", "alpha", "beta", "stop")
"""Columns of :meth:`BrakedProfile.packed`, per piece: start time [s], speed [m/s] and distance
since t = 0 [m] at the start, acceleration ``alpha + beta tau`` [m/s^2, m/s^3] at ``tau`` s into
the piece, and the time [s] into the piece after which the vehicle is at rest (inf if never)."""


def ramp(t, t_start: float, lag: float, full: float) -> np.ndarray:
    """Commanded brake deceleration [m/s^2] (>= 0) at times ``t`` [s]: zero until ``t_start``,
    a linear ramp over ``lag`` to ``full``, then held."""
    t = np.asarray(t, dtype=float)
    if lag > 0.0:
        frac = np.clip((t - t_start) / lag, 0.0, 1.0)
    else:
        frac = (t >= t_start).astype(float)
    return full * frac


class BrakedProfile:
    """The case's speed profile plus the CMS brake, in closed form.

    Longitudinal acceleration after the brake starts at ``t_start`` [s]::

        a(t) = min(a_case(t), max(a_case(t) - a_brake(t), -a_limit))

    with ``a_brake`` rising linearly from 0 to ``full`` over ``lag`` [s] and held, and ``a_limit =
    mu_road * G``: the CMS deceleration adds to what the driver does, the total never exceeds the
    road's grip (unless the case itself already brakes harder), and speed never goes below zero
    (a stopped vehicle stays at rest while the total acceleration is <= 0). Between knots (case
    phase starts, brake start and full, the instants the friction limit starts to bind) the
    acceleration is linear in t, so speed and distance are exact quadratics and cubics.
    Before ``t_start`` every value is the case profile's own (bit for bit).
    """

    def __init__(self, nominal, t_start: float, lag: float, full: float, limit: float):
        self.nominal = nominal
        self.t_start = float(t_start)
        self.lag = float(lag)
        self.full = float(full)
        self.limit = float(limit)
        lists = getattr(nominal, "phase_lists", None)
        if lists is not None:
            phase_t, phase_a = lists()
        else:
            table = nominal.phase_table()
            phase_t = [float(x) for x in table["t_start"]]
            phase_a = [float(x) for x in table["acceleration"]]
        t_full = self.t_start + self.lag
        knots = {self.t_start}
        if self.lag > 0.0:
            knots.add(t_full)
        knots.update(float(t) for t in phase_t if t > self.t_start)
        if self.lag > 0.0 and self.full > 0.0:
            # where a_case - a_brake(t) reaches -limit inside the ramp
            for a_n in set(float(a) for a in phase_a):
                tc = self.t_start + self.lag * (a_n + self.limit) / self.full
                if self.t_start < tc < t_full:
                    knots.add(tc)
        ks = sorted(knots)
        n = len(ks)
        vs = [0.0] * n
        ds = [0.0] * n
        alphas = [0.0] * n
        betas = [0.0] * n
        stops = [math.inf] * n  # duration into the piece after which speed is 0
        fast = getattr(nominal, "speed_distance", None)
        if fast is not None:
            v, d = fast(self.t_start)
        else:
            v = float(nominal.speed_at(self.t_start))
            d = float(nominal.distance_at(self.t_start))
        last_stop: float | None = self.t_start if v <= 0.0 else None
        for i, k0 in enumerate(ks):
            k1 = ks[i + 1] if i + 1 < n else math.inf
            mid = k0 + (0.5 * (k1 - k0) if math.isfinite(k1) else 1.0)
            j = min(max(bisect.bisect_right(phase_t, mid) - 1, 0), len(phase_a) - 1)
            alpha, beta = self._regime(phase_a[j], k0, mid, t_full)
            vs[i], ds[i], alphas[i], betas[i] = v, d, alpha, beta
            tau_stop = self._stop_duration(v, alpha, beta)
            stops[i] = tau_stop
            length = k1 - k0
            tau = min(length, tau_stop)
            if math.isinf(tau):
                last_stop = None  # the last piece never stops (only with full = 0)
                break
            if tau_stop > 0.0 or v > 0.0:  # moving in this piece
                last_stop = k0 + tau_stop if tau_stop <= length else None
            d = d + v * tau + 0.5 * alpha * tau * tau + beta * tau**3 / 6.0
            v = 0.0 if tau_stop <= length else max(v + alpha * tau + 0.5 * beta * tau * tau, 0.0)
        self._k = np.array(ks)
        self._v = np.array(vs)
        self._d = np.array(ds)
        self._alpha = np.array(alphas)
        self._beta = np.array(betas)
        self._stop = np.array(stops)
        self.rest_time = math.inf if last_stop is None else float(last_stop)
        """Time [s] from which the vehicle stays at rest (inf if it never stops)."""

    def _regime(self, a_n: float, k0: float, mid: float, t_full: float) -> tuple[float, float]:
        """Acceleration a(k0 + tau) = alpha + beta * tau on the piece starting at k0."""
        if a_n <= -self.limit:
            return a_n, 0.0
        if self.lag > 0.0 and mid < t_full:
            brk_mid = self.full * (mid - self.t_start) / self.lag
            if a_n - brk_mid < -self.limit:
                return -self.limit, 0.0
            slope = self.full / self.lag
            return a_n - slope * (k0 - self.t_start), -slope
        return max(a_n - self.full, -self.limit), 0.0

    @staticmethod
    def _stop_duration(v: float, alpha: float, beta: float) -> float:
        """First tau > 0 with v + alpha tau + beta tau^2 / 2 = 0 (inf if none); 0 when at rest
        and not accelerating."""
        if v <= 0.0 and alpha <= 0.0:
            return 0.0
        if beta == 0.0:
            return -v / alpha if alpha < 0.0 else math.inf
        disc = alpha * alpha - 2.0 * beta * v  # beta < 0, v >= 0 -> disc >= alpha^2
        return (-alpha - math.sqrt(disc)) / beta

    def packed(self) -> np.ndarray:
        """The piece table the compiled twin :func:`braked_at` (and
        :mod:`crashviz.sim.kinematics`) evaluates: float64 (pieces, 6), C order, columns
        :data:`BRAKE_COLUMNS`, from the brake start on. Built once per profile, read-only."""
        return self._packed

    @functools.cached_property
    def _packed(self) -> np.ndarray:
        table = np.stack([self._k, self._v, self._d, self._alpha, self._beta, self._stop], axis=1)
        table.setflags(write=False)
        return table

    def _eval(self, t):
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self._k, t, side="right") - 1, 0, len(self._k) - 1)
        tau = np.clip(t - self._k[i], 0.0, self._stop[i])
        v0, a, b = self._v[i], self._alpha[i], self._beta[i]
        v = np.maximum(v0 + a * tau + 0.5 * b * tau * tau, 0.0)
        d = self._d[i] + v0 * tau + 0.5 * a * tau * tau + b * tau**3 / 6.0
        return t, v, d

    def speed_at(self, t) -> np.ndarray:
        """Speed [m/s] at time ``t`` [s] (any shape)."""
        t, v, _ = self._eval(t)
        return np.where(t <= self.t_start, self.nominal.speed_at(t), v)

    def distance_at(self, t) -> np.ndarray:
        """Distance [m] along the path since t = 0 at time ``t`` [s] (any shape)."""
        t, _, d = self._eval(t)
        return np.where(t <= self.t_start, self.nominal.distance_at(t), d)

    def commanded(self, t) -> np.ndarray:
        """The brake's own deceleration [m/s^2] at ``t`` (before the road's limit): :func:`ramp`."""
        return ramp(t, self.t_start, self.lag, self.full)


@njit(cache=True, inline="always")
def braked_at(table, base, n, t):
    """``(speed, distance)`` at one time ``t`` [s] after the brake start on the
    :meth:`BrakedProfile.packed` rows (n of them, row-major) that start at ``table[base]``: the
    compiled twin of :meth:`BrakedProfile.speed_at` and :meth:`~BrakedProfile.distance_at` for
    ``t > t_start`` (before it both are the case profile's own), the same float64 formulas."""
    r = base + 6 * search_right(table, base, 6, n, t)
    tau = t - table[r]
    if tau < 0.0:
        tau = 0.0
    stop = table[r + 5]
    if tau > stop:
        tau = stop
    v0 = table[r + 1]
    a = table[r + 3]
    b = table[r + 4]
    v = v0 + a * tau + 0.5 * b * tau * tau
    if v < 0.0:
        v = 0.0
    d = table[r + 2] + v0 * tau + 0.5 * a * tau * tau + b * tau**3 / 6.0
    return v, d
