"""The open-loop escape time of a plant: how long ``u = 0`` keeps its state bounded."""

from __future__ import annotations

import math

import numpy as np


def open_loop_escape_time(plant, bound: float = 1e3,
                          horizon: float = 100.0) -> float | None:
    """First time ``max_i |x_i|`` exceeds ``bound`` with ``u = 0`` from ``x0``.

    Before the first command arrives (``t < tau`` for a constant delay) the
    actuator applies nothing, so the plant runs open loop: a constant delay
    at or beyond this time lets the state pass ``bound`` whatever any causal
    controller does. Pass the simulator's ``divergence_bound`` as ``bound`` to
    get the time at which a run is declared diverged; ``bound = inf`` gives
    the finite escape (blow-up) time itself.

    Parameters
    ----------
    plant : StrictFeedbackPlant
    bound : float
        Threshold on ``max_i |x_i|``, > 0 (may be ``inf``).
    horizon : float
        How far to look, > 0 (s).

    Returns
    -------
    float or None
        The time, or None if the state stays within ``bound`` up to ``horizon``.

    Notes
    -----
    scipy's adaptive integrator with an event locates the crossing
    independently of the controller's sample period. A solution that blows
    up makes the integrator fail (step size underflow, overflow or a
    non-finite state) before reaching ``bound``: that is an escape too, at
    the last time the integrator reached.
    """
    from scipy.integrate import solve_ivp

    if not bound > 0:
        raise ValueError(f"open_loop_escape_time: bound must be > 0, got {bound!r}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"open_loop_escape_time: horizon must be finite and > 0, "
                         f"got {horizon!r}")
    reached = [0.0]

    def rhs(t, x):
        reached[0] = max(reached[0], float(t))
        return plant.rhs(t, x, 0.0)

    def escape(t, x):
        return bound - float(np.max(np.abs(x)))
    escape.terminal = True
    events = escape if math.isfinite(bound) else None
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            sol = solve_ivp(rhs, (0.0, horizon), plant.x0, events=events, rtol=1e-9,
                            atol=1e-9, max_step=0.05)
    except (OverflowError, FloatingPointError):
        # The state overflowed inside a step: it escaped by the time reached.
        return reached[0]
    if events is not None and sol.t_events[0].size:
        return float(sol.t_events[0][0])
    if sol.status == -1 or not np.all(np.isfinite(sol.y[:, -1])):
        # Integration failed short of the horizon: the solution blows up there.
        return float(sol.t[-1])
    return None
