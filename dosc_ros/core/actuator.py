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

    def record(self, t: float, v: float) -> None:
        """Record ``D(v)`` commanded at ``t`` without releasing anything."""
        self.line.record(t, self.deadzone(v))

    def release(self, t: float) -> float:
        """The torque due at ``t`` without a new command (real-time mode)."""
        return self.line.release(t)

    def release_if_known(self, t: float, next_command_time: float) -> float | None:
        """The torque due at ``t`` if no command still to come can change it, else None.

        Parameters
        ----------
        t : float
            The sample time to release at.
        next_command_time : float
            The earliest time stamp a command still to come can carry (commands
            arrive in time order).

        The release time ``s = t - tau(t)`` is covered when a command after ``s``
        is recorded (the interpolation between the two recorded commands around
        ``s`` is then the one every later record gives, operation for operation:
        at ``s`` equal to the newest record's time the line would return that
        record, and the full record ``v0 + (v1 - v0) * 0``, which differs in the
        sign of a zero), or when nothing is recorded and every command to come is
        later than ``s`` (the value is 0 before the first record).
        """
        s = t - self.delay(t)
        last = self.line.last_time
        if (s < last) if last is not None else (s < next_command_time):
            return self.line.release(t)
        return None

    def reset(self) -> None:
        self.line.reset()
