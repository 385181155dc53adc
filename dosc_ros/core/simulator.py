"""The offline simulator: plant, actuator and controller chained in one process.

Each sample ``k`` (``t_k = k dt``): the controller computes ``v_k`` from
``x_k``; the actuator records ``D(v_k)`` and releases ``D(v(t_k - tau(t_k)))``;
the plant integrates over ``[t_k, t_k + dt]`` with that torque held (RK4);
the controller integrates its own states over the same interval. The ROS
nodes run the same three objects in lock-step and give the same numbers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .actuator import Actuator
from .builders import (make_controller_from_params, make_deadzone_from_params,
                       make_delay_from_params, make_plant_from_params)
from .plant_registry import PlantReferenceError, nominal_plant
from .recording import Trajectory, trajectory_metrics


def sample_time(k: int, dt: float) -> float:
    """The time of sample ``k``; every node computes it this way (no accumulated sums)."""
    return k * dt


def sample_count(duration: float, dt: float) -> int:
    """Samples in a run: ``round(duration / dt)`` (at least 1)."""
    return max(1, int(round(duration / dt)))


@dataclass
class RunResult:
    """Outcome of a run: the record and its summary fields."""

    trajectory: Trajectory
    finished: bool
    diverged_at: float | None
    diagnosis: str | None
    steps: int
    wall_s: float
    extras: dict = field(default_factory=dict)


def divergence_check(x, bound: float) -> str | None:
    """A one-line reason if the plant state is non-finite or beyond ``bound``."""
    if all(map(math.isfinite, x)) and max(map(abs, x)) <= bound:
        return None                      # the common case, without a Python-level loop
    for i, value in enumerate(x):
        if not math.isfinite(value):
            return f"x{i + 1} is not finite ({value})"
        if abs(value) > bound:
            return f"|x{i + 1}| = {abs(value):.6g} exceeds the divergence bound {bound:g}"
    return None


class Loop:
    """One sampled-data loop over the three core objects (the offline simulator).

    ``plant`` and ``controller``, when given, are used instead of those ``params`` builds
    (a plant from outside the registry, such as a MuJoCo model).
    """

    def __init__(self, params: dict, plant=None, controller=None):
        self.params = params
        self.plant = make_plant_from_params(params) if plant is None else plant
        self.deadzone = make_deadzone_from_params(params)
        self.delay = make_delay_from_params(params)
        self.actuator = Actuator(self.deadzone, self.delay)
        self.controller = make_controller_from_params(params) if controller is None \
            else controller
        self.dt = params["dt"]
        self.bound = params["divergence_bound"]
        self.reference = self.controller.reference

    def run(self, duration: float | None = None, progress=None, stop=None,
            spill=None) -> RunResult:
        """Simulate ``duration`` seconds (default ``params['duration']``).

        Parameters
        ----------
        progress : callable, optional
            ``progress(k, steps)`` called now and then.
        stop : callable, optional
            ``stop() -> bool``, asked before each sample: True ends the run there
            (a signal), keeping every sample recorded so far; the result is not
            finished and ``extras["interrupted"]`` is True.
        spill : str or Path, optional
            Keep the record on disk in this folder (:class:`~.recording.Trajectory`),
            only a few chunks of it in memory: a run of any length then holds a
            constant amount of memory.
        """
        duration = self.params["duration"] if duration is None else duration
        dt = self.dt
        steps = sample_count(duration, dt)
        plant, actuator, controller = self.plant, self.actuator, self.controller
        n = plant.n
        traj = Trajectory(n, spill=spill)
        x = list(plant.x0)
        diverged_at, diagnosis = None, None
        report_every = max(1, steps // 100)
        start = time.perf_counter()
        k = 0
        # Bound methods as locals: this loop runs once per sample.
        command, advance, apply = controller.command, controller.advance, actuator.apply
        state_is_finite, truth_of, append = (controller.state_is_finite, plant.observer_truth,
                                             traj.append)
        step, reference, deadzone, bound = plant.step, self.reference, self.deadzone, self.bound
        if not plant.disturbance_known:
            # No ground truth: the record's Dtrue columns stay NaN, never zeros.
            absent = [math.nan] * n

            def truth_of(t, x, v, u, deadzone):
                return absent
        isfinite = math.isfinite
        # A controller that takes the applied torque (the predictor's "measured") is given
        # what the plant integrates, as the ROS controller node reads it off plant/state.
        measured = getattr(controller, "wants_applied_input", False)
        interrupted = False
        for k in range(steps):
            t = sample_time(k, dt)
            if stop is not None and stop():
                interrupted = True
                diagnosis = f"interrupted at t = {t:g} s"
                break
            try:
                out = command(t, x)
            except ArithmeticError as exc:
                # A model evaluated on a diverging prediction (the oracle's true f of
                # Example 1, exp(-x3)) can overflow in plain float math: the controller
                # has diverged, as if its command were not finite.
                diverged_at = t
                diagnosis = f"controller computation overflowed at t = {t:g} ({exc})"
                break
            if not (isfinite(out.v) and state_is_finite()):
                diverged_at, diagnosis = t, f"controller command v is not finite at t = {t:g}"
                break
            u = apply(t, out.v)
            truth = truth_of(t, x, out.v, u, deadzone)
            append(t, x, reference(t), out.v, u, out.mu, out.z, out.d_hat, truth, out.w_norm)
            if measured:
                advance(dt, applied_input=u)
            else:
                advance(dt)
            try:
                x = step(t, x, u, dt)
            except ArithmeticError as exc:
                # A state still inside the bound can overflow a plant function within the
                # step (Example 1's exp(-x3) does below x3 = -709), or take it out of its
                # domain (plants.ModelDomainError: cos(inf)): that is a divergence, reported
                # like one, not a crash. Any other exception is a plant bug and propagates.
                diverged_at = sample_time(k + 1, dt)
                diagnosis = (f"diverged at t = {diverged_at:g} s: the plant could not be "
                             f"integrated from x = {[float(f'{v:.6g}') for v in x]} ({exc})")
                k += 1
                break
            reason = divergence_check(x, bound)
            if reason is not None:
                diverged_at = sample_time(k + 1, dt)
                diagnosis = f"diverged at t = {diverged_at:g} s: {reason}"
                k += 1
                break
            if progress is not None and k % report_every == 0:
                progress(k, steps)
        else:
            k = steps
        wall = time.perf_counter() - start
        result = RunResult(traj, diverged_at is None and not interrupted, diverged_at,
                           diagnosis, k, wall)
        if interrupted:
            result.extras["interrupted"] = True
        if not plant.disturbance_known:
            result.extras["truth_reason"] = plant.truth_reason
        return result


def simulate(params: dict, progress=None, stop=None, spill=None) -> RunResult:
    """Run the offline simulator for ``params`` (validated) and return the result.

    ``stop`` and ``spill`` as for :meth:`Loop.run`.
    """
    return Loop(params).run(progress=progress, stop=stop, spill=spill)


def summarise(result: RunResult, params: dict, **fields) -> dict:
    """The ``summary.json`` fields of a run."""
    metrics = trajectory_metrics(result.trajectory, params["duration"])
    summary = {
        "tau": make_delay_from_params(params).describe(),
        "dt": params["dt"],
        "duration": params["duration"],
        "method": params["method"],
        "plant": params["plant"],
        "finished": result.finished,
        "diverged_at": result.diverged_at,
        "diagnosis": result.diagnosis,
        "steps": result.steps,
        "wall_s": result.wall_s,
        "realtime_factor": (result.steps * params["dt"] / result.wall_s
                            if result.wall_s > 0 else None),
        **metrics,
        "truth": truth_summary(result.extras["truth_reason"] if "truth_reason" in result.extras
                               else _plant_truth_reason(params)),
    }
    summary.update(fields)
    return summary


def _plant_truth_reason(params: dict) -> str | None:
    """Why the plant ``params`` names has no ground truth (None: it has, or it is not a
    plant this core builds, whose record says for itself)."""
    try:
        return nominal_plant(params["plant"]).truth_reason
    except (KeyError, PlantReferenceError):
        return None


def truth_summary(reason: str | None) -> dict:
    """``summary.json``'s ``truth``: ``{"available": true}``, or false with the reason."""
    return {"available": True} if reason is None else {"available": False, "reason": reason}


def as_array(values) -> np.ndarray:
    return np.asarray(values, dtype=float)
