"""A plant's disturbance as configuration: sums of sinusoids per channel
(``disturbance.source: parameters``)."""

from __future__ import annotations

import math

from .model_errors import ModelDomainError


class SinusoidDisturbance:
    """``d_i(t) = sum of a_k sin(w_k t + phi_k)`` over the terms ``k`` of channel ``i``.

    Parameters
    ----------
    n : int
        Number of channels (the plant order), >= 1.
    amplitudes, frequencies, phases : sequence of float
        ``a_k``, ``w_k`` (rad/s), ``phi_k`` (rad) of each term, equal lengths, finite.
    channels : sequence of int
        The channel ``i`` (1-based, ``1 <= i <= n``) each term adds to; a channel
        without a term is 0.

    Raises
    ------
    ValueError
        Naming the argument that is out of range or of the wrong length.
    """

    returns_float_list = True

    def __init__(self, n: int, amplitudes, frequencies, phases, channels):
        if n < 1:
            raise ValueError(f"SinusoidDisturbance: n must be >= 1, got {n}")
        columns = {"amplitudes": list(amplitudes), "frequencies": list(frequencies),
                   "phases": list(phases), "channels": list(channels)}
        size = len(columns["amplitudes"])
        for name, values in columns.items():
            if len(values) != size:
                raise ValueError(f"SinusoidDisturbance: {name} has {len(values)} entries, "
                                 f"amplitudes has {size}")
            for value in values:
                if not math.isfinite(float(value)):
                    raise ValueError(f"SinusoidDisturbance: {name} must be finite, "
                                     f"got {value!r}")
        for value in columns["channels"]:
            if float(value) != int(value) or not 1 <= int(value) <= n:
                raise ValueError(f"SinusoidDisturbance: channels must be integers in 1..{n}, "
                                 f"got {value!r}")
        self.n = n
        self.terms = [[(float(a), float(w), float(p))
                       for a, w, p, c in zip(*columns.values()) if int(c) == i + 1]
                      for i in range(n)]

    def __call__(self, t: float) -> list[float]:
        sin = math.sin
        try:
            return [sum(a * sin(w * t + p) for a, w, p in channel) if channel else 0.0
                    for channel in self.terms]
        except ValueError as exc:       # sin(inf): a time or term out of math's domain
            raise ModelDomainError(str(exc)) from exc
