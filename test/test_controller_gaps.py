"""A real-time gap of several samples: the paper controller's advance splits it into sub-steps.

In real time the controller node integrates its states over the whole time since
its last command (``advance(gap * dt)``). One RK4 step over a gap is unstable once
the gap passes about 2.8 eps_i (the DSC filters' time constant): at dt = 10 ms with
Example 2's eps = 0.01 a gap of 4 samples already blows the filters up. This was
the cause of the restart test's ``('diverged', '')`` under load (a late controller,
a gap of several samples, one unstable step). ``max_step`` (the sample period,
set by the method builder) splits the gap into stable sub-steps; lock-step
advances by exactly one period, so its numbers are unchanged.
"""

from __future__ import annotations

import numpy as np

from dosc_ros.core.builders import (make_controller_from_params, make_deadzone_from_params,
                                    make_plant_from_params)
from dosc_ros.core.config import example_config_path, load_suite_params


def gapped_run(gap: int, max_step) -> float:
    """max |x| of Example 2 (tau = 0, dt = 10 ms) where the controller skips ``gap - 1``
    of every 20 samples after 0.5 s (the plant holds the last torque meanwhile)."""
    params = load_suite_params(example_config_path(2), {
        "tau.offset": 0.0, "tau.amplitude": 0.0, "dt": 0.01, "duration": 5.0})
    dt = params["dt"]
    deadzone, plant = make_deadzone_from_params(params), make_plant_from_params(params)
    controller = make_controller_from_params(params)
    assert controller.max_step == dt
    controller.max_step = max_step
    x, u, last, peak = list(plant.x0), 0.0, None, 0.0
    for k in range(500):
        t = k * dt
        if k < 50 or k % 20 <= 20 - gap:
            if last is not None:
                controller.advance((k - last) * dt)
            u, last = deadzone(controller.command(t, x).v), k
        x = plant.step(t, x, u, dt)
        peak = max(peak, float(np.max(np.abs(x))))
        if peak > 1e6:
            break
    return peak


def test_a_gap_of_four_samples_is_stable_only_with_sub_steps():
    every_sample = gapped_run(1, 0.01)
    assert gapped_run(4, None) > 1e5            # one RK4 step over 40 ms: the filters blow up
    assert gapped_run(4, 0.01) < 2 * every_sample   # four 10 ms sub-steps: as without gaps


def gap_errors(params, x, extra=lambda controller: ()) -> tuple[float, float]:
    """A 0.04 s gap (4 periods at dt = 0.01) after one command: the relative errors of 4
    sub-steps and of one step against 40 sub-steps, over z, mu, D_hat, the weight norms, v
    and ``extra(controller)`` (a method's own states)."""
    states = {}
    for max_step in (0.001, 0.01, None):
        controller = make_controller_from_params(params)
        controller.max_step = max_step
        controller.command(0.0, x)
        controller.advance(0.04)
        out = controller.command(0.04, x)
        states[max_step] = np.array([*out.z, *out.mu, *out.d_hat, *out.w_norm, out.v,
                                     *extra(controller)])
    fine = states[0.001]

    def error(max_step):
        return float(np.max(np.abs(states[max_step] - fine) / (np.abs(fine) + 1e-3)))

    print(f"relative error against 40 sub-steps: 4 sub-steps {error(0.01):.3g}, "
          f"one step {error(None):.3g}")
    return error(0.01), error(None)


def test_sub_steps_converge_to_a_finer_integration():
    """advance(4 dt) in 4 sub-steps is within 1 % of the same in 40; one step is not."""
    params = load_suite_params(example_config_path(2), {"dt": 0.01})
    sub_steps, one_step = gap_errors(params, [0.3, -0.2, 0.1])
    assert sub_steps < 1e-2
    assert one_step > 10 * sub_steps


def test_one_period_is_one_step():
    """advance(dt) with max_step = dt is the unsplit step, bit for bit (lock-step)."""
    params = load_suite_params(example_config_path(2), {"dt": 0.001})
    outs = []
    for max_step in (0.001, None):
        controller = make_controller_from_params(params)
        controller.max_step = max_step
        x = [0.1, 0.0, 0.0]
        for k in range(50):
            controller.command(k * 0.001, x)
            controller.advance(0.001)
        outs.append(controller.command(0.05, x))
    assert outs[0].v == outs[1].v and outs[0].w_norm == outs[1].w_norm
