"""Independent simulator runs, one per (example, method, delay), in parallel.

A run is described by a :class:`RunSpec` and returns a small picklable
outcome dict, so runs can go to the Dask engine (:mod:`.engine`). A spec is
self-contained: it carries its configuration's full validated parameters, not
a file path, so a worker on another machine needs no file of this one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..core.config import example_config_path
from ..core.parameters import validate
from ..core.simulator import simulate, summarise
from .engine import Engine, check_jobs, default_jobs

__all__ = ["RunSpec", "check_jobs", "config_for_example", "default_jobs", "format_outcome",
           "run_many", "run_one"]


@dataclass(frozen=True)
class RunSpec:
    """One offline run.

    Attributes
    ----------
    example : int
        1 or 2 (a label; ``params`` decides the run).
    params : dict
        The configuration's full validated parameters (e.g.
        ``load_suite_params(path)``); the run applies :meth:`overrides` to them.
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
    params: dict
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

    def run_params(self) -> dict:
        """The run's validated parameters: :attr:`params` with :meth:`overrides` applied."""
        return validate({**self.params, **self.overrides()})


def config_for_example(example: int, config: str | None = None) -> str:
    """The params file of an example (or ``config`` when given)."""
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

    params = spec.run_params()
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


def run_many(specs, jobs: int | None = None, progress=None, scheduler: str | None = None,
             label: str | None = None) -> list[dict]:
    """Run every spec on the engine, ``jobs`` at a time; the outcomes in spec order.

    Parameters
    ----------
    specs : sequence of RunSpec
    jobs : int, optional
        Worker processes of the embedded Dask cluster (default: the machine's
        cores). 1 runs in this process.
    progress : callable, optional
        ``progress(done, total)`` after each run.
    scheduler : str, optional
        A running Dask scheduler's address instead of the embedded cluster.
    label : str, optional
        A progress bar's label (shown on a terminal).
    """
    specs = list(specs)
    jobs = check_jobs(default_jobs() if jobs is None else jobs)
    if len(specs) <= 1 and scheduler is None:
        jobs = 1
    with Engine(jobs=min(jobs, max(1, len(specs))), scheduler=scheduler) as engine:
        return engine.run(run_one, specs, label=label, progress=progress)


def format_outcome(outcome: dict) -> str:
    """``rms 0.00209`` or ``diverged at 1.85 s`` (the measured figure of a run)."""
    if outcome["finished"]:
        rms = outcome["rms_error_last10s"]
        return "rms n/a" if rms is None or not math.isfinite(rms) else f"rms {rms:.3g}"
    return f"diverged at {outcome['diverged_at']:.3g} s"
