"""The largest value that passes a monotone pass/fail test: bracketing, then bisection.

Values live on a grid of ``resolution`` (0.01 s for delays), so the answer
is exact on that grid: the last value that passed and the first above it
that failed, one grid step apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable


@dataclass
class MarginSearch:
    """The outcome of :func:`find_margin`.

    Attributes
    ----------
    margin : float or None
        The largest value found to pass; None if even ``min_value`` failed.
    first_fail : float or None
        The smallest value above ``margin`` found to fail; None if ``max_value``
        passed (then the margin is at least ``max_value``).
    evaluations : list of (float, bool)
        Every value tested, in order, with its result.

    Notes
    -----
    Bracketing and bisection only ever test between the largest pass and the
    smallest fail seen so far, so what they see is always consistent with a
    monotone test: a test that is not monotone (e.g. tracks again at a larger
    delay) cannot be detected from these evaluations. Cross-check against an
    independent grid (the sweep).
    """

    margin: float | None
    first_fail: float | None
    resolution: float
    evaluations: list = field(default_factory=list)

    @property
    def capped(self) -> bool:
        """True when the largest value allowed still passed."""
        return self.margin is not None and self.first_fail is None


def find_margin(passes: Callable[[float], bool], start: float = 0.5,
                resolution: float = 0.01, min_value: float = 0.0,
                max_value: float = 10.0) -> MarginSearch:
    """Bracket then bisect the pass/fail boundary of ``passes`` to ``resolution``.

    Bracketing doubles up from ``start`` while it passes (to ``max_value``),
    or halves down while it fails (to ``min_value``); bisection then halves the
    bracket until its ends are one grid step apart.

    Parameters
    ----------
    passes : callable
        ``passes(value) -> bool``, assumed to pass below a threshold and fail above it.
    start : float
        First value tested, in ``[min_value, max_value]``.
    resolution : float
        Grid step, > 0.
    min_value, max_value : float
        The range searched, ``0 <= min_value <= max_value``.
    """
    for name, value in (("start", start), ("resolution", resolution),
                        ("min_value", min_value), ("max_value", max_value)):
        if not math.isfinite(value):
            raise ValueError(f"find_margin: {name} must be finite, got {value!r}")
    if resolution <= 0:
        raise ValueError(f"find_margin: resolution must be > 0, got {resolution!r}")
    if not 0 <= min_value <= max_value:
        raise ValueError(f"find_margin: need 0 <= min_value <= max_value, got "
                         f"{min_value!r}, {max_value!r}")
    if not min_value <= start <= max_value:
        raise ValueError(f"find_margin: start {start!r} is outside [{min_value!r}, "
                         f"{max_value!r}]")
    k_min = math.ceil(min_value / resolution - 1e-9)
    k_max = math.floor(max_value / resolution + 1e-9)
    k_start = min(max(round(start / resolution), k_min), k_max)
    evaluations: list[tuple[float, bool]] = []
    results: dict[int, bool] = {}

    def value_of(k: int) -> float:
        return round(k * resolution, 12)

    def test(k: int) -> bool:
        if k not in results:
            results[k] = bool(passes(value_of(k)))
            evaluations.append((value_of(k), results[k]))
        return results[k]

    def finish(lo, hi) -> MarginSearch:
        return MarginSearch(None if lo is None else value_of(lo),
                            None if hi is None else value_of(hi), resolution, evaluations)

    if test(k_start):
        lo, hi = k_start, None
        while hi is None:
            k_next = min(max(2 * lo, lo + 1), k_max)
            if k_next == lo:
                return finish(lo, None)
            if test(k_next):
                lo = k_next
            else:
                hi = k_next
    else:
        lo, hi = None, k_start
        while lo is None:
            if hi == k_min:
                return finish(None, hi)
            k_next = max(hi // 2, k_min)
            if test(k_next):
                lo = k_next
            else:
                hi = k_next
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if test(mid):
            lo = mid
        else:
            hi = mid
    return finish(lo, hi)
