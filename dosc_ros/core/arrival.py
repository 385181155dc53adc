"""When a command arrives, and what has already been committed to arrive before it.

A command issued at ``t`` reaches the plant at the arrival time ``sigma(t)``,
the solution of ``sigma - tau(sigma) = t`` (unique when ``dtau/dt < 1``).
Every torque the plant receives over ``[t, sigma(t))`` was commanded before
``t``: :class:`CommittedInput` keeps the controller's own record of ``D(v)``
and returns, for the actuator's zero-order hold on the sample grid, the exact
average of that torque over any sub-interval of the horizon.
"""

from __future__ import annotations

import math

import numpy as np

from .delay import ConstantDelay, SinusoidalDelay


def delay_values(delay, times: np.ndarray) -> np.ndarray:
    """``tau`` at each of ``times`` (vectorised for the known delay types)."""
    times = np.asarray(times, dtype=float)
    if isinstance(delay, ConstantDelay):
        return np.full(times.shape, float(delay.value))
    if isinstance(delay, SinusoidalDelay):
        return delay.offset + delay.amplitude * np.sin(delay.frequency * times)
    return np.array([delay(float(s)) for s in times.ravel()]).reshape(times.shape)


def arrival_time(delay, t: float, tol: float = 1e-12, max_iter: int = 500) -> float:
    """The arrival time ``sigma`` of a command issued at ``t``: ``sigma - tau(sigma) = t``.

    Fixed-point iteration ``sigma <- t + tau(sigma)`` from ``t + tau(t)``; it
    contracts with factor ``max |dtau/dt| < 1``.

    Raises
    ------
    ValueError
        If ``t`` is not finite or the iteration has not converged to ``tol``
        within ``max_iter`` steps (a delay whose rate reaches 1).
    """
    if not math.isfinite(t):
        raise ValueError(f"arrival_time: t must be finite, got {t!r}")
    if isinstance(delay, ConstantDelay):
        return t + delay.value
    sigma = t + delay(t)
    for _ in range(max_iter):
        nxt = t + delay(sigma)
        if abs(nxt - sigma) <= tol * max(1.0, abs(nxt)):
            return nxt
        sigma = nxt
    raise ValueError(f"arrival_time: sigma - tau(sigma) = {t!r} did not converge in {max_iter} "
                     "iterations (dtau/dt must stay below 1)")


def arrival_rate(delay, sigma: float) -> float:
    """``dsigma/dt = 1 / (1 - tau'(sigma))``."""
    rate = delay.rate(sigma)
    if not rate < 1:
        raise ValueError(f"arrival_rate: dtau/dt = {rate!r} at {sigma!r} must be < 1")
    return 1.0 / (1.0 - rate)


class CommittedInput:
    """The controller's record of ``D(v_k)`` and the torque it commits the plant to.

    The actuator applies, over each sample ``[t_m, t_m + dt)``, the recorded
    signal at ``t_m - tau(t_m)`` (linear interpolation between recorded
    samples, 0 before the first, the last value after it), so the torque over
    the prediction horizon is piecewise constant on the sample grid and known.

    Parameters
    ----------
    delay : delay object
        ``tau(t)`` with ``max_value``.
    dt : float
        The actuator's sample period (s), > 0.
    """

    def __init__(self, delay, dt: float):
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"CommittedInput: dt must be > 0, got {dt!r}")
        self.delay = delay
        self.dt = float(dt)
        self._keep = float(delay.max_value) + 1.0 + 4 * self.dt
        self.reset()

    def reset(self) -> None:
        """Forget every recorded command."""
        self._times = np.empty(4096)
        self._values = np.empty(4096)
        self._size = 0
        self._cache_first, self._cache = 0, np.zeros(0)   # final torques by sample index

    def record(self, t: float, value: float) -> None:
        """Append ``D(v)`` commanded at ``t`` (strictly after the last recorded time)."""
        size = self._size
        if size and t <= self._times[size - 1]:
            raise ValueError(f"CommittedInput: time {t!r} is not after the last one "
                             f"{self._times[size - 1]!r}")
        if size == self._times.size:
            # Drop what no release can reach any more, then grow if still full.
            first = int(np.searchsorted(self._times[:size], t - self._keep)) - 1
            if first > 0:
                self._times[:size - first] = self._times[first:size]
                self._values[:size - first] = self._values[first:size]
                size -= first
            if size == self._times.size:
                self._times = np.concatenate([self._times, np.empty(size)])
                self._values = np.concatenate([self._values, np.empty(size)])
        self._times[size] = t
        self._values[size] = value
        self._size = size + 1

    def values_at(self, release_times) -> np.ndarray:
        """The recorded signal at ``release_times`` (the actuator's interpolation rule)."""
        size = self._size
        s = np.asarray(release_times, dtype=float)
        if size == 0:
            return np.zeros(s.shape)
        return np.interp(s, self._times[:size], self._values[:size], left=0.0)

    def released(self, t: float) -> float:
        """The torque the actuator applies at sample time ``t``: the record at ``t - tau(t)``."""
        return float(self.values_at(t - self.delay(t)))

    def sample_torques(self, t: float, count: int) -> np.ndarray:
        """The torques ``U_j`` held over ``[t + j dt, t + (j + 1) dt)``, ``j < count``.

        A torque whose release time is not after the newest record cannot change
        any more; those are cached by sample index, so on the sample grid each
        call computes only the few torques that are new or still open.
        """
        first = int(round(t / self.dt))
        if abs(t - first * self.dt) > 1e-9 * self.dt + 1e-12:
            return self._compute_torques(t + self._offsets(count)[:count])
        lo, cache = self._cache_first, self._cache
        if first < lo or first > lo + cache.size:
            lo, cache = first, np.zeros(0)
        cache = cache[first - lo:]
        known = min(cache.size, count)
        if known == count:
            self._cache_first, self._cache = first, cache
            return cache[:count]
        grid = (first + known + np.arange(count - known)) * self.dt
        fresh, release = self._compute_torques(grid, with_release=True)
        last = self._times[self._size - 1] if self._size else -math.inf
        final = int(np.searchsorted(release, last, side="right"))
        out = np.concatenate([cache[:known], fresh])
        self._cache_first, self._cache = first, out[:known + final]
        return out

    def _compute_torques(self, grid: np.ndarray, with_release: bool = False):
        if isinstance(self.delay, ConstantDelay):
            release = grid - self.delay.value
        else:
            release = grid - delay_values(self.delay, grid)
        values = self.values_at(release)
        return (values, release) if with_release else values

    def _offsets(self, count: int) -> np.ndarray:
        """``dt * arange(count + 1)`` (cached: the horizon rarely changes length)."""
        cached = getattr(self, "_offset_cache", None)
        if cached is None or cached.size < count + 1:
            cached = self.dt * np.arange(count + 1)
            self._offset_cache = cached
        return cached[:count + 1]

    def step_averages(self, t: float, horizon: float, steps: int) -> np.ndarray:
        """Exact averages of the committed torque over ``steps`` equal steps of ``[t, t + H]``.

        The torque is piecewise constant on the sample grid, so its integral is
        piecewise linear and interpolating it at the step ends is exact.
        """
        if steps < 1:
            return np.zeros(0)
        h = horizon / steps
        count = max(1, int(math.ceil(horizon / self.dt - 1e-9)))
        integral = np.empty(count + 1)
        integral[0] = 0.0
        np.cumsum(self.sample_torques(t, count), out=integral[1:])
        integral *= self.dt
        ends = np.interp(h * np.arange(steps + 1), self._offsets(count), integral)
        return np.diff(ends) / h
