"""The tracking criterion and the verdict of one run.

A run *tracked* when it finished without divergence and its
``rms_error_last10s`` is at most a threshold (default 0.05, a tenth of the
reference amplitude 0.5). A run at a constant delay at or beyond the plant's
open-loop escape time is marked *beyond escape*: the state passes the
divergence bound before any command arrives, so no causal controller could
keep it bounded and the cell is not a failure of the method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TRACKED = "tracked"
NOT_TRACKED = "not tracked"
DIVERGED = "diverged"
BEYOND_ESCAPE = "beyond escape"

#: Every verdict, in the order tables explain them.
VERDICTS = (TRACKED, NOT_TRACKED, DIVERGED, BEYOND_ESCAPE)

DEFAULT_THRESHOLD = 0.05


@dataclass(frozen=True)
class TrackingCriterion:
    """``finished and rms_error_last10s <= threshold``.

    Parameters
    ----------
    threshold : float
        The largest ``rms_error_last10s`` that still counts as tracking, > 0.
    """

    threshold: float = DEFAULT_THRESHOLD

    def __post_init__(self):
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"tracking threshold must be finite and > 0, "
                             f"got {self.threshold!r}")

    def describe(self) -> str:
        """The criterion as one printable sentence."""
        return (f"tracked = the run finished without divergence and rms_error_last10s "
                f"<= {self.threshold:g}")

    def tracks(self, outcome: dict) -> bool:
        """Whether the run summarised by ``outcome`` tracked."""
        rms = outcome.get("rms_error_last10s")
        return bool(outcome["finished"]) and rms is not None and rms <= self.threshold

    def verdict(self, outcome: dict, escape_time: float | None = None) -> str:
        """The verdict of one run.

        Parameters
        ----------
        outcome : dict
            A run outcome (``finished``, ``rms_error_last10s``, ``tau``,
            ``tau_constant``), as :func:`dosc_ros.analysis.runs.run_one` returns.
        escape_time : float or None
            The plant's open-loop escape time; None if it has none.
        """
        if self.tracks(outcome):
            return TRACKED
        if (escape_time is not None and outcome.get("tau_constant")
                and outcome["tau"] >= escape_time):
            return BEYOND_ESCAPE
        return NOT_TRACKED if outcome["finished"] else DIVERGED


def verdict_legend(criterion: TrackingCriterion) -> list[str]:
    """One line per verdict saying what it means."""
    return [
        f"{TRACKED}: finished without divergence and rms_error_last10s <= "
        f"{criterion.threshold:g}",
        f"{NOT_TRACKED}: finished, but rms_error_last10s > {criterion.threshold:g}",
        f"{DIVERGED}: the state or the command left the divergence bound (time given)",
        f"{BEYOND_ESCAPE}: constant delay >= the open-loop escape time: the state passes "
        "the divergence bound before any command arrives, so no causal controller can "
        "keep it bounded (not a failure of the method)",
    ]
