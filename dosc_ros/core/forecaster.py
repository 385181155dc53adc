"""Forecast of the lumped terms' unknown part over the prediction horizon.

The predictor's model of ``F_i = f_i + d_i`` is ``f_hat_i(x) + r_i``, with
``r = F_hat - f_hat(x_f)`` the part the model of ``f`` does not explain (mostly
the disturbance). Holding ``r`` constant over a horizon of 1-2 s is what limits
the predictor when ``d`` does not share the reference's period.
:class:`ARForecaster` forecasts ``r`` instead, per channel:

1. ``r`` is sampled every ``sample_period`` (0.1 s);
2. every ``refit_period`` an AR(p) model with a constant,
   ``r_k = c + a_1 r_{k-1} + ... + a_p r_{k-p}``, is fitted by ridge-regularised
   least squares to the samples of the last ``window`` seconds;
3. from each sample (a forecast origin) the model is iterated over the horizon,
   ``ceil(H / sample_period)`` samples ahead and a few more;
4. a back-test decides, per channel, whether the forecast is used: at each
   origin the forecast ``ceil(H / sample_period)`` samples ahead is kept, and
   when that sample arrives its squared error is compared with the constant
   hold's (the origin's value). The forecast is used only while its mean
   squared error over the last ``backtest_origins`` origins is below the hold's;
   otherwise the channel holds ``r`` constant, as without a forecaster;
5. the forecast is read between its samples by cubic (Catmull-Rom) interpolation, shifted
   so that it starts at the current (unsampled) estimate, and advanced by the
   observer's lag ``1 / l`` (``F_hat`` is ``F`` through ``l / (s + l)``, about
   ``F`` delayed by ``1 / l``), which adds about ``1 / l`` times its slope;
6. each new origin's forecast is cross-faded in: over the sample period after
   an origin the forecast read is ``(1 - lam) g_previous + lam g_new``, ``lam``
   rising linearly from 0 to 1, so that the forecast moves continuously in time.
   Successive origins' forecasts differ (a new sample, a refit), and a jump in
   the modelled residual over the whole horizon is a jump in the prediction,
   which the DSC's filters turn into a command spike.

It sees only the observer's estimates (admissible). Pure numpy.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class ARForecaster:
    """Per-channel ridge AR(p) forecaster of a sampled signal, with a back-test.

    Parameters
    ----------
    channels : int
        Number of channels (the plant order), >= 1.
    order : int
        AR order ``p >= 1``.
    window : float
        Length of the fitting window (s), > 0; it must hold more samples than
        ``order + 1``.
    sample_period : float
        Sampling period of the signal (s), > 0.
    refit_period : float
        Time between fits (s), ``>= sample_period``.
    ridge : float
        Ridge weight ``>= 0``, relative to the mean square of the lagged samples.
    backtest_origins : int
        Origins over which the forecast's and the hold's errors are compared, >= 1.
    lag : float
        Time (s) by which the forecast is advanced (the observer's lag ``1 / l``), >= 0.
    blend_time : float
        Time (s) over which a channel's weight moves linearly from the hold (0) to
        the forecast (1) when its back-test starts to pass, and back when it fails,
        >= 0 (0: switch at once). A switch is a jump in the modelled residual over
        the whole horizon, which the DSC's filters turn into a command spike.

    Raises
    ------
    ValueError
        Naming the argument that is out of range.
    """

    def __init__(self, channels: int, order: int = 6, window: float = 10.0,
                 sample_period: float = 0.1, refit_period: float = 0.1, ridge: float = 1e-8,
                 backtest_origins: int = 20, lag: float = 0.0, blend_time: float = 0.0):
        for name, value in (("channels", channels), ("order", order),
                            ("backtest_origins", backtest_origins)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"ARForecaster: {name} must be an integer >= 1, got {value!r}")
        for name, value in (("window", window), ("sample_period", sample_period),
                            ("refit_period", refit_period)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ARForecaster: {name} must be > 0, got {value!r}")
        for name, value in (("ridge", ridge), ("lag", lag), ("blend_time", blend_time)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ARForecaster: {name} must be >= 0, got {value!r}")
        if refit_period < sample_period * (1 - 1e-9):
            raise ValueError(f"ARForecaster: refit_period ({refit_period!r}) must be >= "
                             f"sample_period ({sample_period!r})")
        self.window_samples = int(round(window / sample_period))
        if self.window_samples < order + 2:
            raise ValueError(f"ARForecaster: window ({window!r} s) must hold more than "
                             f"order + 1 = {order + 1} samples of {sample_period!r} s")
        self.channels = int(channels)
        self.order = int(order)
        self.sample_period = float(sample_period)
        self.refit_every = max(1, int(round(refit_period / sample_period)))
        self.ridge = float(ridge)
        self.backtest_origins = int(backtest_origins)
        self.lag = float(lag)
        self.blend_time = float(blend_time)
        self.reset()

    def reset(self) -> None:
        """Forget every sample, fit and back-test."""
        self.samples = deque(maxlen=self.window_samples + self.order)
        self.count = 0                      # samples taken so far
        self.next_time = None               # time of the next sample
        self.coefficients = None            # (channels, order + 1): constant, a_1..a_p
        self.knot_time = None               # time of the forecast's first knot (the origin)
        self.knots = None                   # (knots, channels): the forecast at origin + j T
        self.previous = None                # (knot_time, knots) of the origin before, or None
        self.pending = deque()              # (target sample index, AR value, hold value)
        self.errors = deque(maxlen=self.backtest_origins)   # (AR sq. error, hold sq. error)
        self.active = np.zeros(self.channels, dtype=bool)
        self.weight = np.zeros(self.channels)   # 0: hold, 1: forecast (blended between)
        self.last_time = None

    def _blend(self, t: float) -> None:
        """Move each channel's weight towards its back-test's verdict over ``blend_time``."""
        target = self.active.astype(float)
        if self.blend_time == 0 or self.last_time is None:
            self.weight = target if self.blend_time == 0 else self.weight
        else:
            step = max(0.0, t - self.last_time) / self.blend_time
            self.weight = np.clip(target, self.weight - step, self.weight + step)
        self.last_time = t

    # -- sampling, fitting, back-test ------------------------------------------
    def observe(self, t: float, values, horizon: float, gain: float | None = None) -> bool:
        """Take ``values`` (one per channel) at time ``t`` if a sample is due.

        A sample is due at the first call at or after each multiple of
        ``sample_period`` (the first call starts the grid). ``horizon`` is the
        prediction horizon ``H`` at ``t`` (s, >= 0). ``gain``, the observer's gain
        now, is not used: the lag this model corrects is set at construction (the
        disturbance forecasters share this call). Returns whether a sample was
        taken (and a new forecast made).
        """
        if self.next_time is not None and t < self.next_time - 1e-9 * self.sample_period:
            self._blend(t)
            return False
        values = np.asarray(values, dtype=float)
        if values.shape != (self.channels,):
            raise ValueError(f"ARForecaster: values must have {self.channels} entries, "
                             f"got shape {values.shape}")
        self.next_time = (t if self.next_time is None else self.next_time) + self.sample_period
        index = self.count
        self.samples.append(values)
        self.count += 1
        self._score(index, values)
        self._blend(t)
        if self.count >= self.order + 2 and (self.coefficients is None
                                             or index % self.refit_every == 0):
            self._fit()
        ahead = max(1, int(math.ceil(horizon / self.sample_period - 1e-9)))
        if self.coefficients is None:
            self.knots = None
            return True
        self.previous = None if self.knots is None else (self.knot_time, self.knots)
        steps = int(math.ceil((horizon + self.lag) / self.sample_period - 1e-9)) + 3
        # Knot 0 is the previous sample, knot 1 this one (the origin), then the forecast.
        self.knot_time = t - self.sample_period
        self.knots = np.vstack([self.samples[-2], self._iterate(max(steps, ahead))])
        self.pending.append((index + ahead, self.knots[1 + ahead].copy(), values.copy()))
        return True

    def _score(self, index: int, actual: np.ndarray) -> None:
        """Close the back-test entries whose target is this sample; update ``active``."""
        for target, forecast, hold in self.pending:
            if target == index:
                self.errors.append(((forecast - actual) ** 2, (hold - actual) ** 2))
        self.pending = deque(entry for entry in self.pending if entry[0] > index)
        if len(self.errors) == self.backtest_origins:
            ar = np.mean([e[0] for e in self.errors], axis=0)
            hold = np.mean([e[1] for e in self.errors], axis=0)
            self.active = ar < hold
        else:
            self.active = np.zeros(self.channels, dtype=bool)

    def _fit(self) -> None:
        """Ridge least squares of every channel's AR(p) model on the window."""
        data = np.array(self.samples)                 # (samples, channels)
        p = self.order
        rows = data.shape[0] - p
        coefficients = np.empty((self.channels, p + 1))
        for ch in range(self.channels):
            y = data[p:, ch]
            lags = np.column_stack([data[p - j:p - j + rows, ch] for j in range(1, p + 1)])
            design = np.column_stack([np.ones(rows), lags])
            gram = design.T @ design
            scale = float(np.mean(np.diag(gram)[1:])) or 1.0
            penalty = self.ridge * scale * np.eye(p + 1)
            penalty[0, 0] = 0.0
            coefficients[ch] = np.linalg.solve(gram + penalty + 1e-12 * scale * np.eye(p + 1),
                                               design.T @ y)
        self.coefficients = coefficients

    def _iterate(self, steps: int) -> np.ndarray:
        """The forecast at the newest sample and ``steps`` samples ahead, ``(steps + 1, ch)``."""
        p = self.order
        history = np.array(list(self.samples)[-p:])[::-1].T.copy()    # (ch, p), newest first
        constant, weights = self.coefficients[:, 0], self.coefficients[:, 1:]
        out = np.empty((steps + 1, self.channels))
        out[0] = history[:, 0]
        for j in range(1, steps + 1):
            nxt = constant + np.einsum("ij,ij->i", weights, history)
            history = np.roll(history, 1, axis=1)
            history[:, 0] = nxt
            out[j] = nxt
        return out

    # -- reading the forecast ------------------------------------------------------
    @property
    def any_active(self) -> bool:
        """Whether any channel uses its forecast (otherwise every channel holds)."""
        return self.knots is not None and bool(self.weight.any())

    def forecast(self, t: float, times, current) -> np.ndarray:
        """``r`` at each of ``times`` (s, >= t), shape ``(len(times), channels)``.

        Channels whose forecast is in use: the interpolated forecast ``g``,
        shifted to start at ``current`` and advanced by the lag:
        ``current + w (g(s + lag) - g(t))``, ``w`` the channel's blend weight (1 once
        blended in). The others: ``current`` (the hold). Within a sample period of
        the newest origin ``g`` is cross-faded from the previous origin's forecast.
        """
        times = np.asarray(times, dtype=float)
        current = np.asarray(current, dtype=float)
        out = np.tile(current, (times.size, 1))
        if not self.any_active:
            return out
        active = np.flatnonzero(self.weight)
        read = np.concatenate([[t], times + self.lag])
        knots = self.knots
        # The newest origin is knot 1; its forecast takes over linearly over one period.
        fade = (t - self.knot_time) / self.sample_period - 1.0
        if self.previous is not None and fade < 1.0:
            fade = max(fade, 0.0)
            before_time, before = self.previous
            if abs(before_time + self.sample_period - self.knot_time) \
                    <= 1e-9 * self.sample_period:
                # The same grid one knot later: the cubic is linear in its knots, so one
                # interpolation of the mixed knots (the previous held past its last).
                aligned = before[np.minimum(np.arange(1, knots.shape[0] + 1),
                                            before.shape[0] - 1)]
                knots = fade * knots + (1.0 - fade) * aligned
            else:
                g = self._interpolate(read, active, before_time, before)
                fade_g = self._interpolate(read, active, self.knot_time, knots)
                out[:, active] += self.weight[active] * (
                    fade * (fade_g[1:] - fade_g[0]) + (1.0 - fade) * (g[1:] - g[0]))
                return out
        g = self._interpolate(read, active, self.knot_time, knots)
        out[:, active] += self.weight[active] * (g[1:] - g[0])
        return out

    def _interpolate(self, times: np.ndarray, columns: np.ndarray, knot_time: float,
                     knots: np.ndarray) -> np.ndarray:
        """Catmull-Rom cubic through ``knots`` (the first at ``knot_time``) at ``times``.

        Held beyond the last knot.
        """
        knots = knots[:, columns]
        last = knots.shape[0] - 1
        position = np.clip((times - knot_time) / self.sample_period, 0.0, last)
        i = np.minimum(np.floor(position).astype(int), max(last - 1, 0))
        u = (position - i)[:, None]
        p0 = knots[np.maximum(i - 1, 0)]
        p1, p2 = knots[i], knots[np.minimum(i + 1, last)]
        p3 = knots[np.minimum(i + 2, last)]
        return p1 + 0.5 * u * ((p2 - p0) + u * ((2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3)
                                                + u * (3.0 * (p1 - p2) + p3 - p0)))
