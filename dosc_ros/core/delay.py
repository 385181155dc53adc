"""Input delays tau(t) and the delay line that releases D(v(t - tau(t))).

Rule for delays whose release time ``t - tau(t)`` would run backwards
(``dtau/dt >= 1``): such a delay is refused. Known delay types check it when
they are built (a sinusoid ``a + b sin(w t)`` needs ``|b| w < 1``); for a
user-supplied callable the delay line checks every query and raises
``ValueError`` the first time a release time goes backwards, since a
physical actuator cannot release a command it has already passed.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class ConstantDelay:
    """A constant delay ``tau(t) = value`` seconds, ``value >= 0``."""

    value: float

    def __post_init__(self):
        if not math.isfinite(self.value) or self.value < 0:
            raise ValueError(f"tau must be a finite number >= 0, got {self.value!r}")

    def __call__(self, t: float) -> float:
        return self.value

    def rate(self, t: float) -> float:
        """``dtau/dt`` at ``t``."""
        return 0.0

    @property
    def max_value(self) -> float:
        return self.value

    def describe(self):
        """The delay as a JSON-friendly value: a number."""
        return self.value


@dataclass(frozen=True)
class SinusoidalDelay:
    """``tau(t) = offset + amplitude sin(frequency t)`` seconds.

    Refused unless ``tau(t) >= 0`` for all t and ``|amplitude| frequency < 1``
    (release time ``t - tau(t)`` strictly increasing).
    """

    offset: float
    amplitude: float
    frequency: float = 1.0

    def __post_init__(self):
        for name in ("offset", "amplitude", "frequency"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"tau {name} must be finite, got {getattr(self, name)!r}")
        if self.offset - abs(self.amplitude) < 0:
            raise ValueError(
                f"tau(t) = {self.describe()} becomes negative: need offset >= |amplitude|")
        if abs(self.amplitude) * abs(self.frequency) >= 1:
            raise ValueError(
                f"tau(t) = {self.describe()} has dtau/dt reaching "
                f"{abs(self.amplitude * self.frequency)} >= 1: the release time t - tau(t) "
                "would run backwards")

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(self.frequency * t)

    def rate(self, t: float) -> float:
        return self.amplitude * self.frequency * math.cos(self.frequency * t)

    @property
    def max_value(self) -> float:
        return self.offset + abs(self.amplitude)

    def describe(self):
        return f"{self.offset:g}+{self.amplitude:g}*sin({self.frequency:g}*t)"


@dataclass(frozen=True)
class CallableDelay:
    """A user-supplied ``tau(t)``; ``max_value`` bounds it (for the record's length)."""

    func: Callable[[float], float]
    max_value: float
    name: str = "tau(t)"

    def __call__(self, t: float) -> float:
        return float(self.func(t))

    def rate(self, t: float, h: float = 1e-6) -> float:
        return (self.func(t + h) - self.func(t - h)) / (2 * h)

    def describe(self):
        return self.name


def make_delay(spec) -> ConstantDelay | SinusoidalDelay | CallableDelay:
    """Build a delay from a number, a mapping or an existing delay object.

    Parameters
    ----------
    spec : float or dict or delay
        A number is a constant delay. A dict ``{"offset": a, "amplitude": b,
        "frequency": w}`` is ``a + b sin(w t)``.
    """
    if isinstance(spec, (ConstantDelay, SinusoidalDelay, CallableDelay)):
        return spec
    if isinstance(spec, bool):
        raise ValueError(f"tau must be a number or a sinusoid mapping, got {spec!r}")
    if isinstance(spec, (int, float)):
        return ConstantDelay(float(spec))
    if isinstance(spec, dict):
        unknown = set(spec) - {"offset", "amplitude", "frequency"}
        if unknown:
            raise ValueError(f"tau: unknown keys {sorted(unknown)}")
        return SinusoidalDelay(float(spec.get("offset", 0.0)), float(spec.get("amplitude", 0.0)),
                               float(spec.get("frequency", 1.0)))
    raise ValueError(f"tau must be a number or a sinusoid mapping, got {spec!r}")


class DelayLine:
    """Record of applied samples ``(t_k, u_k)`` released as ``u(t - tau(t))``.

    The value at a release time between two recorded samples is linearly
    interpolated; before the first recorded sample it is 0. Samples older than
    the longest delay (plus a margin) are dropped, so memory stays bounded in
    an endless run.

    Parameters
    ----------
    delay : callable
        ``tau(t)`` in seconds, with a ``max_value`` attribute.
    keep : float, optional
        Extra seconds of history kept beyond ``delay.max_value``.
    """

    def __init__(self, delay, keep: float = 1.0):
        self.delay = delay
        self._horizon = float(delay.max_value) + keep
        self._times: list[float] = []
        self._values: list[float] = []
        self._start = 0
        self._last_release = -math.inf

    def __len__(self) -> int:
        return len(self._times) - self._start

    @property
    def last_time(self) -> float | None:
        """Time of the newest recorded sample, or None."""
        return self._times[-1] if len(self) else None

    def record(self, t: float, value: float) -> None:
        """Append the sample ``value`` applied at time ``t`` (strictly after the last one)."""
        times = self._times
        if times and t <= times[-1]:
            raise ValueError(f"delay line: sample time {t} is not after the last one "
                             f"{times[-1]}")
        times.append(float(t))
        self._values.append(float(value))
        # Drop history no release can reach any more; compact in batches.
        cutoff = t - self._horizon
        start, stop = self._start, len(times) - 2
        while start < stop and times[start + 1] < cutoff:
            start += 1
        if start > 4096 and start > len(times) // 2:
            del times[:start]
            del self._values[:start]
            start = 0
        self._start = start

    def value_at(self, s: float) -> float:
        """The recorded signal at time ``s``: interpolated, 0 before the first sample."""
        times, values, start = self._times, self._values, self._start
        if len(times) == start or s < times[start]:
            return 0.0
        if s >= times[-1]:
            return values[-1]
        j = bisect.bisect_right(times, s, lo=start)  # times[j-1] <= s < times[j]
        t0, t1 = times[j - 1], times[j]
        v0, v1 = values[j - 1], values[j]
        return v0 + (v1 - v0) * (s - t0) / (t1 - t0)

    def release(self, t: float) -> float:
        """The delayed value ``u(t - tau(t))``.

        Raises
        ------
        ValueError
            If ``t - tau(t)`` is earlier than a release time already served.
        """
        s = t - self.delay(t)
        last = self._last_release
        if s < last - 1e-12:
            raise ValueError(
                f"delay line: release time t - tau(t) = {s:.9g} at t = {t:.9g} is earlier than "
                f"the previous one {last:.9g} (dtau/dt >= 1 is not supported)")
        if s > last:
            self._last_release = s
        return self.value_at(s)

    def reset(self) -> None:
        """Forget every recorded sample."""
        self._times.clear()
        self._values.clear()
        self._start = 0
        self._last_release = -math.inf
