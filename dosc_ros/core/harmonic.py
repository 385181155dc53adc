"""Forecast of the lumped terms' unknown part by a declared sum of sinusoids.

Where a plant's disturbances are known to be sums of sinusoids of known
frequencies, with unknown amplitudes and phases (the exosystem of output
regulation), the residual ``r_i`` of channel ``i`` is modelled as

    d_i(t) = sum_j (a_ij cos w_ij t + b_ij sin w_ij t)     (w_ij = 0: a constant a_ij)

and its coefficients are fitted online to the observer's residual. The
residual is ``d`` seen through the observer's first-order filter
``l / (s + l)``, so the fit is to the regressors through the same filter, with
the same gain at each sample (the observer's start-up gain as well), plus one
regressor for the filter's unknown initial state (``e^(-int l dt)``): the fit
then has no lag to correct, and the forecast is the model's ``d`` itself,
unfiltered. It is a declared basis for ``d``, as a user may declare one for
``f``: it sees only the observer's estimates (admissible) and knows only the
frequencies.

A sample whose residual is off the fit by more than ``gate`` (after ``warmup``
seconds) is left out of the fit and counted: where the plant moves faster than a
sample resolves (Example 1's ``x3`` snaps by 13 in 1 ms when a torque of
``5 10^4`` arrives) the observer's estimate and the model's filtered ``f`` take
different averages over the step, the residual is off by 10^2-10^4 for a few
``1 / l``, and one such sample would set the coefficients of nearly collinear low
frequencies to values that forecast hundreds. Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np


class HarmonicForecaster:
    """Per-channel least squares of a declared sum of sinusoids through the observer's lag.

    Parameters
    ----------
    frequencies : sequence of sequences of float
        Per channel ``i`` (the plant order of them), the angular frequencies
        ``w_ij`` (rad/s, >= 0, finite) of its model; 0 is a constant term. A
        channel with none is held (its forecast is the current residual).
    forgetting_time : float
        Time constant (s) of the least squares' exponential forgetting, > 0;
        ``math.inf`` keeps every sample.
    ridge : float
        Ridge weight ``>= 0``, relative to the mean diagonal of each channel's Gram
        matrix (it picks the smallest coefficients among fits that are equally
        good, as with nearly collinear low frequencies over a short record).
    gate : float
        A sample of a channel whose residual differs from the fit's (filtered) value
        by more than this is left out of that channel's fit and counted in
        ``rejected``, > 0; ``math.inf``: every finite sample is taken (a non-finite
        one never is).
    warmup : float
        Seconds from the first sample before the gate applies (the fit starts from
        nothing), >= 0.

    Raises
    ------
    ValueError
        Naming the argument that is out of range.
    """

    def __init__(self, frequencies, forgetting_time: float = 10.0, ridge: float = 1e-9,
                 gate: float = math.inf, warmup: float = 0.1):
        try:
            channels = [[float(w) for w in ch] for ch in frequencies]
        except TypeError as exc:
            raise ValueError("HarmonicForecaster: frequencies must be one sequence of "
                             f"frequencies per channel, got {frequencies!r}") from exc
        if not channels:
            raise ValueError("HarmonicForecaster: frequencies must have one entry per "
                             "channel, got none")
        for i, ch in enumerate(channels):
            for w in ch:
                if not (math.isfinite(w) and w >= 0):
                    raise ValueError(f"HarmonicForecaster: frequencies of channel {i + 1} "
                                     f"must be finite and >= 0, got {w!r}")
            if len(set(ch)) != len(ch):
                raise ValueError(f"HarmonicForecaster: frequencies of channel {i + 1} "
                                 f"repeat a frequency: {ch!r}")
        if not (forgetting_time > 0):       # inf is allowed: no forgetting
            raise ValueError("HarmonicForecaster: forgetting_time must be > 0, "
                             f"got {forgetting_time!r}")
        if not (math.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"HarmonicForecaster: ridge must be >= 0, got {ridge!r}")
        if not (gate > 0):                  # inf is allowed: no gate
            raise ValueError(f"HarmonicForecaster: gate must be > 0, got {gate!r}")
        if not (math.isfinite(warmup) and warmup >= 0):
            raise ValueError(f"HarmonicForecaster: warmup must be >= 0, got {warmup!r}")
        self.gate = float(gate)
        self.warmup = float(warmup)
        self.frequencies = channels
        self.channels = len(channels)
        self.forgetting_time = float(forgetting_time)
        self.ridge = float(ridge)
        self.modelled = np.array([bool(ch) for ch in channels])
        self.sizes = [2 * len(ch) - ch.count(0.0) for ch in channels]   # regressors each
        self.reset()

    def reset(self) -> None:
        """Forget every sample and fit."""
        self.last_time = None
        self.start_time = None
        self.rejected = np.zeros(self.channels, dtype=int)   # samples the gate left out
        self.gain = None                    # the observer's gain over the coming interval
        self.filtered = None                # per channel: the regressors through the filter
        self.decay = 1.0                    # the filter's initial-state regressor
        self.gram = [None] * self.channels
        self.moment = [None] * self.channels
        self.solution = [None] * self.channels   # coefficients and the decay's weight

    def regressors(self, channel: int, times) -> np.ndarray:
        """The model's regressors of ``channel`` at ``times``, shape ``(len(times), m)``.

        Per frequency ``w > 0`` the pair ``cos w t, sin w t``; ``w = 0``: the constant 1.
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        columns = []
        for w in self.frequencies[channel]:
            if w == 0.0:
                columns.append(np.ones_like(times))
            else:
                columns += [np.cos(w * times), np.sin(w * times)]
        if not columns:
            return np.empty((times.size, 0))
        return np.column_stack(columns)

    # -- sampling and fitting --------------------------------------------------
    def observe(self, t: float, values, horizon: float, gain: float | None = None) -> bool:
        """Take the residual ``values`` (one per channel) at sample time ``t``.

        ``gain`` is the observer's gain ``l`` over the interval that starts at ``t``
        (1/s, > 0; required); the regressors' filter steps over each interval with
        the gain given at its start, by forward Euler on the regressors at the
        interval's midpoint (the observer's estimate moves by Euler on the lumped
        term averaged over the step). ``horizon`` is unused (the model is a function
        of time). Each channel's fit is made again at every sample its gate lets in.
        Returns True.
        """
        values = np.asarray(values, dtype=float)
        if values.shape != (self.channels,):
            raise ValueError(f"HarmonicForecaster: values must have {self.channels} entries, "
                             f"got shape {values.shape}")
        if gain is None or not (math.isfinite(gain) and gain > 0):
            raise ValueError(f"HarmonicForecaster: gain must be > 0, got {gain!r}")
        if self.last_time is None:
            # The filter starts at 0 (F_hat = 0 at the first sample); its initial mismatch
            # with the residual is the decay regressor's.
            self.filtered = [np.zeros(size) for size in self.sizes]
            self.decay = 1.0
            self.start_time = float(t)
        else:
            h = t - self.last_time
            if not h > 0:
                raise ValueError(f"HarmonicForecaster: samples must move forward in time, "
                                 f"got t = {t!r} after {self.last_time!r}")
            step = h * self.gain
            middle = self.last_time + 0.5 * h
            for i in range(self.channels):
                phi = self.regressors(i, [middle])[0]
                self.filtered[i] = self.filtered[i] + step * (phi - self.filtered[i])
            self.decay *= 1.0 - step
            forget = math.exp(-h / self.forgetting_time)
            for i in range(self.channels):
                if self.gram[i] is not None:
                    self.gram[i] *= forget
                    self.moment[i] *= forget
        self.gain = float(gain)
        self.last_time = float(t)
        gated = t - self.start_time >= self.warmup
        for i in np.flatnonzero(self.modelled):
            psi = np.append(self.filtered[i], self.decay)
            if not math.isfinite(values[i]) or (gated and self.gram[i] is not None and abs(
                    values[i] - psi @ self.solution[i]) > self.gate):
                self.rejected[i] += 1
                continue
            if self.gram[i] is None:
                self.gram[i] = np.zeros((psi.size, psi.size))
                self.moment[i] = np.zeros(psi.size)
            self.gram[i] += np.outer(psi, psi)
            self.moment[i] += psi * values[i]
            scale = float(np.mean(np.diag(self.gram[i]))) or 1.0
            solution = np.linalg.solve(
                self.gram[i] + (self.ridge + 1e-14) * scale * np.eye(psi.size), self.moment[i])
            self.solution[i] = solution
        return True

    # -- reading the forecast ------------------------------------------------------
    @property
    def fitted(self) -> bool:
        """Whether a sample has been taken (each modelled channel then has a fit)."""
        return self.last_time is not None

    @property
    def coefficients(self) -> list:
        """Per channel the fitted ``a, b`` of each frequency (zeros before a fit)."""
        return [np.zeros(size) if solution is None else solution[:-1]
                for size, solution in zip(self.sizes, self.solution)]

    @property
    def weight(self) -> np.ndarray:
        """Per channel 1 where the model is used, 0 where the residual is held."""
        return self.modelled.astype(float) if self.fitted else np.zeros(self.channels)

    @property
    def any_active(self) -> bool:
        """Whether any channel uses its model (a fit was made and a channel is modelled)."""
        return self.fitted and bool(self.modelled.any())

    def forecast(self, t: float, times, current) -> np.ndarray:
        """``r`` at each of ``times`` (s), shape ``(len(times), channels)``.

        Modelled channels: the fitted sum of sinusoids (the disturbance itself, not
        its lagged estimate). The others: ``current`` (the hold).
        """
        times = np.asarray(times, dtype=float)
        out = np.tile(np.asarray(current, dtype=float), (times.size, 1))
        if not self.fitted:
            return out
        coefficients = self.coefficients
        for i in np.flatnonzero(self.modelled):
            out[:, i] = self.regressors(i, times) @ coefficients[i]
        return out


def frequencies_by_channel(frequencies, channels, n: int) -> tuple:
    """The declared frequencies as one tuple per channel, from terms ``(w_k, channel_k)``.

    Parameters
    ----------
    frequencies : sequence of float
        The terms' frequencies (rad/s).
    channels : sequence of float
        Each term's channel, an integer in ``1..n`` (a ROS 2 double array).
    n : int
        The number of channels.

    Raises
    ------
    ValueError
        When the lengths differ or a channel is not an integer in ``1..n``.
    """
    frequencies, channels = list(frequencies), list(channels)
    if len(frequencies) != len(channels):
        raise ValueError(f"harmonic terms: {len(frequencies)} frequencies but "
                         f"{len(channels)} channels")
    out = [[] for _ in range(n)]
    for w, ch in zip(frequencies, channels):
        if ch != int(ch) or not 1 <= ch <= n:
            raise ValueError(f"harmonic terms: channel {ch!r} is not an integer in 1..{n}")
        out[int(ch) - 1].append(float(w))
    return tuple(tuple(ch) for ch in out)
