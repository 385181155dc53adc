"""Input dead-zone D(v) of the paper (eqs. 2-4)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DeadZone:
    """Symmetric-slope dead-zone.

    ``D(v) = m (v - b_r)`` for ``v >= b_r``, ``0`` for ``b_l < v < b_r`` and
    ``m (v - b_l)`` for ``v <= b_l``.

    Parameters
    ----------
    m : float
        Slope outside the dead band, ``m > 0``.
    b_r : float
        Right break point, ``b_r > 0``.
    b_l : float
        Left break point, ``b_l < 0``.
    """

    m: float
    b_r: float
    b_l: float

    def __post_init__(self):
        for name in ("m", "b_r", "b_l"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"dead-zone {name} must be finite, got {getattr(self, name)!r}")
        if self.m <= 0:
            raise ValueError(f"dead-zone m must be > 0, got {self.m}")
        if self.b_r <= 0:
            raise ValueError(f"dead-zone b_r must be > 0, got {self.b_r}")
        if self.b_l >= 0:
            raise ValueError(f"dead-zone b_l must be < 0, got {self.b_l}")

    def __call__(self, v: float) -> float:
        """Return D(v) for a scalar command ``v``."""
        if v >= self.b_r:
            return self.m * (v - self.b_r)
        if v <= self.b_l:
            return self.m * (v - self.b_l)
        return 0.0

    def linear_part(self, v: float) -> float:
        """Return ``m v``, the linear part of the split ``D(v) = m v + d(v)``."""
        return self.m * v

    def residual(self, v: float) -> float:
        """Return ``d(v) = D(v) - m v``; ``|d(v)| <= m max(b_r, -b_l)``."""
        return self(v) - self.m * v

    @property
    def residual_bound(self) -> float:
        """The bound ``m max(b_r, -b_l)`` on ``|d(v)|``."""
        return self.m * max(self.b_r, -self.b_l)

    def inverse(self, u: float) -> float:
        """Return a ``v`` with ``D(v) = u`` (right branch for ``u > 0``, left for ``u < 0``)."""
        if u > 0:
            return u / self.m + self.b_r
        if u < 0:
            return u / self.m + self.b_l
        return 0.0


#: A dead-zone-free actuator (slope 1, no dead band) for tests and ablations.
def identity_deadzone() -> "NoDeadZone":
    """Return an actuator map with ``D(v) = v``."""
    return NoDeadZone()


@dataclass(frozen=True)
class NoDeadZone:
    """``D(v) = v``: an ideal actuator, ``m = 1`` and no dead band."""

    m: float = 1.0
    b_r: float = 0.0
    b_l: float = 0.0

    def __call__(self, v: float) -> float:
        return float(v)

    def linear_part(self, v: float) -> float:
        return float(v)

    def residual(self, v: float) -> float:
        return 0.0

    @property
    def residual_bound(self) -> float:
        return 0.0

    def inverse(self, u: float) -> float:
        return float(u)
