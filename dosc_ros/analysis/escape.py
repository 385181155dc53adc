"""The open-loop escape time of an example, with the simulator's divergence bound, and the
physics checks of a recovery from the state a long delay leaves the plant in."""

from __future__ import annotations

import math
from functools import lru_cache

from scipy.integrate import solve_ivp

from ..core.components import make_plant_from_params
from ..core.config import load_suite_params
from ..core.open_loop import open_loop_escape_time


@lru_cache(maxsize=None)
def escape_time_of_config(config_path: str) -> float | None:
    """First time the open-loop state (``u = 0`` from ``x0``) passes ``divergence_bound``.

    Parameters
    ----------
    config_path : str
        A suite params file (e.g. ``config/example1.yaml``).

    Returns
    -------
    float or None
        None when the state stays bounded (over 100 s).
    """

    return escape_time_of_params(load_suite_params(config_path, {}))


def escape_time_of_params(params: dict) -> float | None:
    """:func:`escape_time_of_config` of a validated parameter set (its plant, x0 and bound)."""

    return open_loop_escape_time(make_plant_from_params(params),
                                 bound=params["divergence_bound"])


def describe_escape(example_label: str, escape: float | None, bound: float = 1e3) -> str:
    """A printable line about an example's escape time."""
    if escape is None:
        return (f"{example_label}: open-loop escape time: none (with u = 0 the state stays "
                f"within the divergence bound {bound:g} for 100 s)")
    return (f"{example_label}: open-loop escape time {escape:.3f} s (with u = 0 from x(0) the "
            f"state passes the divergence bound {bound:g}); a constant delay >= it cannot be "
            "kept bounded by any causal controller")


def open_loop_state(plant, until: float, step: float) -> list:
    """The state at ``until`` with ``u = 0`` from ``x0`` (RK4 at ``step``): where the plant
    is when the first command of a constant delay ``until`` arrives."""
    x, t = list(plant.x0), 0.0
    for _ in range(int(round(until / step))):
        x = plant.step(t, x, 0.0, step)
        t += step
    return x


def held_input_outcome(plant, x, start: float, u: float, step: float, horizon: float,
                       bound: float = 1e3) -> dict:
    """The plant from state ``x`` at time ``start`` with the torque ``u`` held (RK4 at ``step``).

    A physics check for recovery from the state a long delay leaves the plant in: does any
    constant torque keep it within ``bound`` over ``horizon``, and at which integration step?

    Returns
    -------
    dict
        ``bounded`` (bool), ``until`` (the time reached: ``start + horizon`` if bounded),
        ``state`` (the last state) and ``peak`` (the largest ``max_i |x_i|`` on the way).
    """
    x, t, peak = list(x), float(start), max(abs(v) for v in x)
    for _ in range(int(round(horizon / step))):
        try:
            x = plant.step(t, x, u, step)
        except ArithmeticError:   # overflow, or plants.ModelDomainError
            return {"bounded": False, "until": t, "state": x, "peak": math.inf}
        t += step
        size = max(abs(v) for v in x)
        if not size <= bound:
            return {"bounded": False, "until": t, "state": x, "peak": size}
        peak = max(peak, size)
    return {"bounded": True, "until": t, "state": x, "peak": peak}


def turned_back_by_held_torque(plant, onset: float, torque: float, state: int = 1,
                               horizon: float = 3.0, bound: float = 1e3,
                               tolerance: float = 1e-9) -> bool:
    """Whether ``torque`` held from ``onset`` on (``u = 0`` before) turns the escape back.

    The plant runs open loop from ``x0`` at ``t = 0``, as it does under any constant delay
    ``tau <= onset`` before the first command arrives. It is integrated by scipy's BDF
    (stiff: holding ``x3`` of Example 1 near -11 makes ``exp(-x3)`` rates of 1e4-1e5 1/s).

    Parameters
    ----------
    plant : StrictFeedbackPlant
        The plant (its ``x0``, ``rhs``).
    onset : float
        Time (s, >= 0) from which the torque is applied.
    torque : float
        The applied torque ``u`` (after the dead-zone) held from ``onset``.
    state : int
        Index of the state whose fall to 0 after ``onset`` counts as turned back (Example 1:
        1, that is ``x2``, whose positive feedback ``x1 x2 + x2 cos x1`` is the escape).
    horizon : float
        Seconds after ``onset`` within which the fall must come, > 0.
    bound : float
        The escape: some ``|x_i| > bound`` first (or the plant's functions overflow).
    tolerance : float
        Relative and absolute tolerance of the integration, > 0.

    Returns
    -------
    bool
        True if ``x[state]`` falls to 0 after ``onset`` before any ``|x_i|`` passes
        ``bound`` and within ``horizon``.

    Raises
    ------
    ValueError
        Naming the argument that is out of range.
    """
    if not (math.isfinite(onset) and onset >= 0):
        raise ValueError(f"onset must be finite and >= 0, got {onset!r}")
    if not math.isfinite(torque):
        raise ValueError(f"torque must be finite, got {torque!r}")
    if not 0 <= state < plant.n:
        raise ValueError(f"state must index one of the plant's {plant.n} states, got {state!r}")
    for name, value in (("horizon", horizon), ("bound", bound), ("tolerance", tolerance)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")

    def rates(t, x):
        try:
            return plant.rhs(t, x, torque if t >= onset else 0.0)
        except ArithmeticError:   # overflow, or plants.ModelDomainError
            return [math.inf] * plant.n      # exp(-x3) overflowed: the step is refused

    def falls(t, x):
        return x[state] if t > onset else 1.0
    falls.terminal, falls.direction = True, -1

    def escapes(t, x):
        return bound - max(abs(v) for v in x)
    escapes.terminal = True

    # The open-loop part first, so that the stiff part starts at the onset exactly.
    before = solve_ivp(rates, (0.0, onset), list(plant.x0), method="BDF", rtol=tolerance,
                       atol=tolerance, events=escapes) if onset > 0 else None
    if before is not None and (before.status != 0 or before.t_events[0].size):
        return False
    x_onset = list(plant.x0) if before is None else before.y[:, -1]
    after = solve_ivp(rates, (onset, onset + horizon), x_onset, method="BDF",
                      rtol=tolerance, atol=tolerance, events=(falls, escapes),
                      first_step=1e-6)
    return after.status == 1 and after.t_events[0].size > 0


def recovery_deadline(plant, torque: float, earliest: float, latest: float,
                      resolution: float = 1e-3, **options) -> float | None:
    """The latest onset in ``[earliest, latest]`` from which ``torque`` held turns the plant
    back (:func:`turned_back_by_held_torque`, bisection to ``resolution``).

    With a constant delay ``tau``, a command issued at ``t`` arrives at ``t + tau``: a
    recovery that needs this torque from an onset ``T`` needs it committed by ``T - tau``,
    on what the controller knows by then.

    Returns
    -------
    float or None
        None if it does not turn back even from ``earliest``; ``latest`` if it still does
        from there. Otherwise the last onset found that turns it back (within
        ``resolution`` of the first that does not).

    Raises
    ------
    ValueError
        If ``earliest > latest`` or ``resolution`` is not > 0.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be finite and > 0, got {resolution!r}")
    if not earliest <= latest:
        raise ValueError(f"earliest ({earliest!r}) must be <= latest ({latest!r})")
    if not turned_back_by_held_torque(plant, earliest, torque, **options):
        return None
    if turned_back_by_held_torque(plant, latest, torque, **options):
        return latest
    good, bad = earliest, latest
    while bad - good > resolution:
        middle = 0.5 * (good + bad)
        if turned_back_by_held_torque(plant, middle, torque, **options):
            good = middle
        else:
            bad = middle
    return good
