"""The actuator of the sampled-data loop: dead-zone, then the input delay."""

from __future__ import annotations

from .delay import DelayLine


class Actuator:
    """Applies ``D`` to each command and releases ``D(v(t - tau(t)))``.

    Parameters
    ----------
    deadzone : callable
        ``D(v)``.
    delay : delay object
        ``tau(t)``.
    """

    def __init__(self, deadzone, delay):
        self.deadzone = deadzone
        self.delay = delay
        self.line = DelayLine(delay)

    def apply(self, t: float, v: float) -> float:
        """Record ``D(v)`` commanded at ``t`` and return the torque released at ``t``."""
        self.line.record(t, self.deadzone(v))
        return self.line.release(t)

    def release(self, t: float) -> float:
        """The torque due at ``t`` without a new command (real-time mode)."""
        return self.line.release(t)

    def reset(self) -> None:
        self.line.reset()
