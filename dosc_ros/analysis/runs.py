"""Independent simulator runs, one per (example, method, delay), in parallel.

A run is described by a :class:`RunSpec` and returns a small picklable
outcome dict, so runs can go to a :class:`concurrent.futures.ProcessPoolExecutor`.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class RunSpec:
    """One offline run.

    Attributes
    ----------
    example : int
        1 or 2 (a label; ``config_path`` decides the run).
    config_path : str
        The suite params file.
    method : str
        A name in :data:`dosc_ros.core.methods.METHODS`.
    tau : float or None
        Constant delay (s); None keeps the config's own (possibly time-varying) delay.
    duration : float
        Simulated seconds.
    dt : float
        Sample period (s).
    """

    example: int
    config_path: str
    method: str
    tau: float | None
    duration: float
    dt: float

    def overrides(self) -> dict:
        """The parameter overrides this run applies to its config."""
        out = {"method": self.method, "duration": self.duration, "dt": self.dt}
        if self.tau is not None:
            out.update({"tau.offset": self.tau, "tau.amplitude": 0.0})
        return out


def config_for_example(example: int, config: str | None = None) -> str:
    """The params file of an example (or ``config`` when given)."""
    from ..core.config import example_config_path
    return str(Path(config) if config is not None else example_config_path(example))


def run_one(spec: RunSpec) -> dict:
    """Simulate ``spec`` and return its outcome.

    Returns
    -------
    dict
        ``example, method, tau, tau_constant, tau_label, dt, duration, finished,
        diverged_at, diagnosis, rms_error, rms_error_last10s,
        max_abs_error_last10s, wall_s``. ``tau`` is the constant delay, or the
        offset of a time-varying one (``tau_constant`` False).
    """
    from ..core.config import load_suite_params
    from ..core.simulator import simulate, summarise

    params = load_suite_params(spec.config_path, spec.overrides())
    result = simulate(params)
    summary = summarise(result, params)
    constant = params["tau.amplitude"] == 0.0
    return {
        "example": spec.example,
        "method": spec.method,
        "tau": float(params["tau.offset"]),
        "tau_constant": constant,
        "tau_label": summary["tau"] if not constant else f"{params['tau.offset']:g}",
        "dt": spec.dt,
        "duration": spec.duration,
        "finished": summary["finished"],
        "diverged_at": summary["diverged_at"],
        "diagnosis": summary["diagnosis"],
        "rms_error": summary["rms_error"],
        "rms_error_last10s": summary["rms_error_last10s"],
        "max_abs_error_last10s": summary["max_abs_error_last10s"],
        "wall_s": summary["wall_s"],
    }


def default_jobs() -> int:
    """The machine's cores (those this process may use)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def check_jobs(jobs: int) -> int:
    """``jobs`` if it is a positive integer, else ValueError."""
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    return jobs


def run_many(specs, jobs: int | None = None, progress=None) -> list[dict]:
    """Run every spec, ``jobs`` at a time, and return the outcomes in spec order.

    Parameters
    ----------
    specs : sequence of RunSpec
    jobs : int, optional
        Worker processes (default: the machine's cores). 1 runs in this process.
    progress : callable, optional
        ``progress(done, total)`` after each run.
    """
    specs = list(specs)
    jobs = check_jobs(default_jobs() if jobs is None else jobs)
    outcomes: list[dict | None] = [None] * len(specs)
    if progress is not None:
        progress(0, len(specs))
    if jobs == 1 or len(specs) <= 1:
        for i, spec in enumerate(specs):
            outcomes[i] = run_one(spec)
            if progress is not None:
                progress(i + 1, len(specs))
        return outcomes
    with ProcessPoolExecutor(max_workers=min(jobs, len(specs))) as pool:
        futures = {pool.submit(run_one, spec): i for i, spec in enumerate(specs)}
        for done, future in enumerate(as_completed(futures), start=1):
            outcomes[futures[future]] = future.result()
            if progress is not None:
                progress(done, len(specs))
    return outcomes


def format_outcome(outcome: dict) -> str:
    """``rms 0.00209`` or ``diverged at 1.85 s`` (the measured figure of a run)."""
    if outcome["finished"]:
        rms = outcome["rms_error_last10s"]
        return "rms n/a" if rms is None or not math.isfinite(rms) else f"rms {rms:.3g}"
    return f"diverged at {outcome['diverged_at']:.3g} s"
