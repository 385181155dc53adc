"""Reference signals y_d(t) with their derivatives."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence


@dataclass(frozen=True)
class SinusoidReference:
    """``y_d(t) = sum_k a_k sin(w_k t + phi_k)``.

    Parameters
    ----------
    amplitudes, frequencies, phases : sequence of float, equal lengths
    """

    amplitudes: Sequence[float]
    frequencies: Sequence[float]
    phases: Sequence[float]

    def __post_init__(self):
        lengths = {len(self.amplitudes), len(self.frequencies), len(self.phases)}
        if len(lengths) != 1:
            raise ValueError("reference amplitudes, frequencies and phases must have equal "
                             f"lengths, got {len(self.amplitudes)}, {len(self.frequencies)}, "
                             f"{len(self.phases)}")
        for name in ("amplitudes", "frequencies", "phases"):
            if not all(math.isfinite(float(v)) for v in getattr(self, name)):
                raise ValueError(f"reference {name} must be finite")
        object.__setattr__(self, "_terms", tuple(
            (float(a), float(w), float(p))
            for a, w, p in zip(self.amplitudes, self.frequencies, self.phases)))

    def __call__(self, t: float) -> float:
        return sum(a * math.sin(w * t + p) for a, w, p in self._terms)

    def derivative(self, t: float) -> float:
        """``dy_d/dt`` at ``t``."""
        return sum(a * w * math.cos(w * t + p) for a, w, p in self._terms)

    @property
    def amplitude(self) -> float:
        """Sum of the amplitudes, a bound on ``|y_d|``."""
        return sum(abs(a) for a, _, _ in self._terms)


@dataclass(frozen=True)
class CallableReference:
    """A user reference from two callables ``y_d(t)`` and ``dy_d/dt(t)``."""

    func: Callable[[float], float]
    deriv: Callable[[float], float]

    def __call__(self, t: float) -> float:
        return float(self.func(t))

    def derivative(self, t: float) -> float:
        return float(self.deriv(t))


def example1_reference() -> SinusoidReference:
    """``y_d = 0.5 sin t + 0.5 cos 0.5t``."""
    return SinusoidReference((0.5, 0.5), (1.0, 0.5), (0.0, math.pi / 2))


def example2_reference() -> SinusoidReference:
    """``y_d = 0.5 sin t``."""
    return SinusoidReference((0.5,), (1.0,), (0.0,))
