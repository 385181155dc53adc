"""Progress of one run on a terminal: simulated time, rate and ETA (a tqdm bar on stderr).

``simulate`` and ``run`` show ``simulate example 2:  41%|####  | 12.3/30.0 sim-s
[00:04<00:06, 3.05 sim-s/s]``: the simulated seconds done, the rate in simulated
seconds per wall second (the real-time factor) and the time left. Nothing is written
when stderr is not a terminal (a pipe, a file, CI), so logs stay clean.
"""

from __future__ import annotations

import sys


class SimTimeProgress:
    """A ``progress(k, steps)`` callable drawing a tqdm bar in simulated seconds.

    Parameters
    ----------
    label : str
    duration : float
        Simulated seconds of the run (the bar's total).
    dt : float
        Sample period: sample k is at ``k dt`` simulated seconds.
    stream : file, optional
        Default ``sys.stderr``.
    force : bool
        Draw even when ``stream`` is not a terminal (tests).
    """

    def __init__(self, label: str, duration: float, dt: float, stream=None,
                 force: bool = False):
        stream = stream or sys.stderr
        self.enabled = force or (hasattr(stream, "isatty") and stream.isatty())
        self.dt = dt
        self.bar = None
        if not self.enabled:
            return      # no bar: tqdm is not even imported (it costs start-up time)
        from tqdm import tqdm

        self.bar = tqdm(total=round(duration, 9), desc=label, unit=" sim-s", file=stream,
                        mininterval=0.2, dynamic_ncols=True,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f}"
                                   "{unit} [{elapsed}<{remaining}, {rate_fmt}]")

    def __call__(self, k: int, steps: int) -> None:
        if not self.enabled:
            return
        done = min(k * self.dt, self.bar.total)
        if done > self.bar.n:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
