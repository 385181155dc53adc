"""The open-loop escape time of an example, with the simulator's divergence bound."""

from __future__ import annotations

from functools import lru_cache

from ..core.components import make_plant_from_params
from ..core.config import load_suite_params
from ..core.plants import open_loop_escape_time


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
    import math

    x, t, peak = list(x), float(start), max(abs(v) for v in x)
    for _ in range(int(round(horizon / step))):
        try:
            x = plant.step(t, x, u, step)
        except (ArithmeticError, ValueError):
            return {"bounded": False, "until": t, "state": x, "peak": math.inf}
        t += step
        size = max(abs(v) for v in x)
        if not size <= bound:
            return {"bounded": False, "until": t, "state": x, "peak": size}
        peak = max(peak, size)
    return {"bounded": True, "until": t, "state": x, "peak": peak}
