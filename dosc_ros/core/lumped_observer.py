"""Observer of the lumped terms ``F_i = f_i(x) + d_i(t)``, driven by the applied input.

For a strict-feedback plant ``x_i' = x_{i+1} + F_i`` (``i < n``),
``x_n' = b u_a + F_n``:

    F_hat_i = l (x_i - xi_i),   xi(0) = x(0)
    xi_i'   = x_{i+1} + F_hat_i   (i < n),   xi_n' = b u_a + F_hat_n

so ``F_hat_i' = l (F_i - F_hat_i)``: ``F_hat`` is ``F`` through the first-order
filter ``l / (s + l)``. The same filter is applied to the state
(``x_f' = l (x - x_f)``), so that a model fitted to ``F_hat`` sees regressors
with the same lag. Forward Euler over each sample, inputs held, except the chain
term ``x_{i+1}`` of ``xi_i'`` (``i < n``): it moves within the sample, and its
integral is taken by the trapezoid once the next state is measured. With it held
at the sample's start, ``F_hat_i`` would absorb ``dt / 2`` times ``x_{i+1}'``,
which for ``i = n - 1`` holds the applied torque: an estimate that echoes the torque
into the predictor's model (which amplifies it over the horizon; Example 2
diverged at dt = 15-20 ms by that echo).
"""

from __future__ import annotations

import math

import numpy as np


class LumpedObserver:
    """The observer ``F_hat`` and the filtered state ``x_f``.

    Parameters
    ----------
    n : int
        Plant order, >= 2.
    gain : float
        ``l > 0`` (1/s).
    b : float
        The plant's input gain, nonzero.
    """

    def __init__(self, n: int, gain: float, b: float):
        if n < 2:
            raise ValueError(f"LumpedObserver: n must be >= 2, got {n}")
        self.n = n
        self.reset()
        self.set_gains(gain, b)

    def set_gains(self, gain: float, b: float) -> None:
        """Set ``l`` and ``b``; a running estimate is kept where it is.

        ``F_hat = l (x - xi)`` would jump by the ratio of the gains at a live change of
        ``l`` (a command spike through the prediction); ``xi`` is rescaled about the last
        measured state instead, so that ``F_hat`` there is unchanged and the new gain acts
        on what comes next.
        """
        if not (math.isfinite(gain) and gain > 0):
            raise ValueError(f"LumpedObserver: gain l must be > 0, got {gain!r}")
        if not (math.isfinite(b) and b != 0):
            raise ValueError(f"LumpedObserver: b must be finite and nonzero, got {b!r}")
        gain = float(gain)
        if self.x_measured is not None and gain != self.gain:
            self.xi = self.x_measured - (self.gain / gain) * (self.x_measured - self.xi)
        self.gain = gain
        self.b = float(b)

    def reset(self) -> None:
        """Uninitialised: the first :meth:`estimate` sets ``xi = x_f = x``."""
        self.xi = None
        self.x_filtered = None
        self.x_measured = None  # the last state given to estimate()
        self.pending = None     # (span, x at its start) of the steps since the last state

    def estimate(self, x: np.ndarray) -> np.ndarray:
        """``F_hat`` at a newly measured state ``x`` (initialising on the first call).

        Completes the trapezoid of the chain terms over the steps since the last
        measured state: ``xi_i += span / 2 (x_{i+1} - x_{i+1, start})``.
        """
        if self.xi is None:
            self.xi = np.array(x, dtype=float)
            self.x_filtered = np.array(x, dtype=float)
        elif self.pending is not None:
            span, start = self.pending
            self.xi[:-1] += 0.5 * span * (np.asarray(x[1:], dtype=float) - start[1:])
        self.pending = None
        self.x_measured = np.array(x, dtype=float)
        return self.held_estimate(x)

    def held_estimate(self, x: np.ndarray) -> np.ndarray:
        """``F_hat`` with ``x`` the state held since the last measurement (a sub-step)."""
        return self.gain * (x - self.xi)

    def advance(self, x: np.ndarray, f_hat: np.ndarray, u_applied: float, dt: float) -> None:
        """One Euler step of ``xi`` and ``x_f`` over ``dt`` with ``x`` and ``u_a`` held.

        The chain terms' trapezoid is completed by the next :meth:`estimate`.
        """
        rate = np.empty(self.n)
        rate[:-1] = x[1:]
        rate[-1] = self.b * u_applied
        self.xi = self.xi + dt * (rate + f_hat)
        self.x_filtered = self.x_filtered + dt * self.gain * (x - self.x_filtered)
        if self.pending is None:
            self.pending = (dt, np.array(x, dtype=float))
        else:
            self.pending = (self.pending[0] + dt, self.pending[1])
