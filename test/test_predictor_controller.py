"""The predictor controller: registration, parameters, refusals, live tuning, closed loop."""

import math
from pathlib import Path

import numpy as np
import pytest

from dosc_ros.core.builders import make_controller_from_params
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.methods import METHODS
from dosc_ros.core.parameters import ConfigError, validate
from dosc_ros.core.predictor import PredictorController
from dosc_ros.core.simulator import simulate, summarise

CONFIG = Path(__file__).resolve().parents[1] / "config"
IDENTIFY = {"predictor.identification": True, "predictor.plant_open_loop_stable": True}


def _params(example=2, **overrides):
    overrides = {k.replace("__", "."): v for k, v in overrides.items()}
    return load_suite_params(example_config_path(example), {"method": "predictor", **overrides})


def test_both_methods_registered_and_oracle_labelled_as_bound():
    assert not METHODS["predictor"].oracle
    oracle = METHODS["predictor-true-f"]
    assert oracle.oracle
    assert "bound" in oracle.description.lower()
    assert "not an admissible controller" in oracle.description


def test_predictor_defaults_let_the_paper_example_files_run_it():
    for example in (1, 2):
        controller = make_controller_from_params(_params(example))
        assert isinstance(controller, PredictorController)
        assert controller.n == 3 and not controller.oracle


#: The predictor as shipped before the forecaster: residual held, generic basis.
HELD_RESIDUAL = {"predictor.disturbance_model": "hold", "predictor.regressor_mask": [-1.0],
                 "predictor.rls_forgetting": 0.2, "predictor.max_step": 0.005}


@pytest.mark.parametrize("name", ["predictor_example1.yaml", "predictor_example2.yaml",
                                  "predictor_example1_declared.yaml"])
def test_predictor_config_files_load_and_build(name):
    params = load_suite_params(CONFIG / name)
    assert params["method"] == "predictor"
    assert isinstance(make_controller_from_params(params), PredictorController)


def test_identification_refused_without_the_stability_declaration():
    with pytest.raises(ConfigError, match="predictor.identification") as info:
        _params(2, **{"predictor.identification": True})
    assert "open loop" in str(info.value)


def test_identification_refused_on_a_plant_registered_unstable():
    # Example 1 escapes open loop: even a (false) declaration in the configuration is refused
    # when the controller is built against the registered plant.
    params = _params(1, **IDENTIFY)
    for method in ("predictor", "predictor-true-f"):
        with pytest.raises(ConfigError, match="predictor.identification") as info:
            METHODS[method].build(params)
        assert "'example1'" in str(info.value) and "not open-loop stable" in str(info.value)


def test_identification_allowed_on_the_stable_robot():
    controller = make_controller_from_params(_params(2, **IDENTIFY))
    out = controller.command(0.0, [0.0, 0.0, 0.0])
    # t = 0: u_c = A (sin 0 + sin 0 + sin 0) = 0, the identification input, not feedback.
    assert out.extras["identifying"] == 1.0 and out.extras["u_c"] == 0.0


@pytest.mark.parametrize("name,value,match", [
    ("predictor.max_step", 0.01, "0.005"),
    ("predictor.b", 0.0, "nonzero"),
    ("predictor.observer_gain", 2000.0, "l \\* dt"),
    ("predictor.k", [3.0, 3.0], "3 entries"),
    ("predictor.rls_forgetting", -0.1, ">= 0"),
])
def test_bad_predictor_parameters_are_named(name, value, match):
    with pytest.raises(ConfigError, match=match) as info:
        _params(2, **{name: value})
    assert info.value.name == name


def test_output_fields_and_extras():
    controller = make_controller_from_params(_params(2, **{"tau.offset": 1.0,
                                                          "tau.amplitude": 0.0}))
    out = controller.update(0.0, [0.1, 0.0, 0.0], 0.001)
    assert len(out.z) == 3 and len(out.alpha) == 2 and out.mu == [0.0] * 3
    assert out.d_hat == out.extras["F_hat"] and len(out.w_norm) == 3
    assert out.extras["sigma"] == pytest.approx(1.0) and out.extras["H"] == pytest.approx(1.0)
    assert out.extras["prediction_steps"] == 200.0
    assert len(out.extras["P"]) == 3 and len(out.extras["theta"]) == 2 + 3 + 4
    for value in out.extras.values():
        assert all(isinstance(v, float) for v in (value if isinstance(value, list) else [value]))
    assert controller.state_is_finite()


def test_live_tuning_keeps_states_and_refuses_fixed_settings():
    params = _params(2)
    controller = make_controller_from_params(params)
    for k in range(50):
        controller.update(k * 0.001, [0.01 * k, 0.0, 0.0], 0.001)
    xi = controller.observer.xi.copy()
    controller.set_parameters(validate({**params, "predictor.k": [4.0, 4.0, 4.0]}))
    assert controller.settings.k == (4.0, 4.0, 4.0)
    assert np.array_equal(controller.observer.xi, xi)
    for name, value in (("predictor.identification_time", 3.0),
                        ("predictor.rls_initial_covariance", 10.0)):
        with pytest.raises(ValueError, match=name):
            controller.set_parameters(validate({**params, name: value}))


def test_reset_returns_to_the_first_sample():
    controller = make_controller_from_params(_params(2))
    first = controller.update(0.0, [0.2, 0.1, 0.0], 0.001).v
    for k in range(1, 30):
        controller.update(k * 0.001, [0.2, 0.1, 0.0], 0.001)
    controller.reset()
    assert controller.update(0.0, [0.2, 0.1, 0.0], 0.001).v == first


def test_fast_and_loop_prediction_give_the_same_closed_loop():
    # 0.5 s of Example 2 at tau = 1 s: commands agree to 1e-8 relative (round-off of the
    # two orders of summation, fed back for 500 samples).
    from dataclasses import replace
    params = _params(2, **{"tau.offset": 1.0, "tau.amplitude": 0.0})
    fast = make_controller_from_params(params)
    slow = make_controller_from_params(params)
    slow.settings = replace(slow.settings, fast_prediction=False)
    x = [0.05, 0.0, 0.0]
    for k in range(500):
        a = fast.update(k * 0.001, x, 0.001)
        b = slow.update(k * 0.001, x, 0.001)
        assert a.v == pytest.approx(b.v, rel=1e-8, abs=1e-9)
        x = [x[0] + 0.001 * x[1], x[1] + 0.001 * math.sin(k * 0.01), 0.0]


@pytest.mark.slow
def test_closed_loop_example2_tau_1_tracks_under_the_sweep_criterion():
    # The sweep's criterion: finished and rms_error_last10s <= 0.05 (a tenth of the
    # reference amplitude 0.5). 30 s with the identification phase; measured 0.0173 on
    # this machine (max |v| 10.3), so the bound has a margin of ~3x, not a tuned edge.
    params = _params(2, **{"tau.offset": 1.0, "tau.amplitude": 0.0, **IDENTIFY})
    result = simulate(params)
    summary = summarise(result, params)
    assert result.finished, result.diagnosis
    assert summary["rms_error_last10s"] <= 0.05
    assert summary["max_abs_v"] < 50.0


def test_oracle_uses_the_plants_true_f():
    # The oracle's residual is delta_hat = F_hat - (f(x) through the observer's filter).
    # At the first sample xi = x, so F_hat = 0, and the filtered f starts at f(x0):
    # delta_hat = -f(x0) exactly, with f the registered plant's own.
    from dosc_ros.core.builders import make_plant_from_params
    params = _params(2, **{"tau.offset": 0.2, "tau.amplitude": 0.0})
    params["method"] = "predictor-true-f"
    oracle = make_controller_from_params(params)
    assert oracle.oracle
    x0 = [0.3, -0.2, 0.1]
    out = oracle.command(0.0, x0)
    f0 = make_plant_from_params(params).f(x0)
    assert out.extras["F_hat"] == [0.0, 0.0, 0.0]
    assert out.extras["delta_hat"] == pytest.approx([-v for v in f0], abs=1e-15)
    assert out.extras["oracle"] == 1.0 and out.w_norm == [0.0] * 3


def test_oracle_needs_the_plant_name():
    params = {k: v for k, v in _params(2).items() if k != "plant"}
    with pytest.raises(ConfigError, match="plant"):
        METHODS["predictor-true-f"].build(params)


def test_a_long_advance_is_split_into_stable_sub_steps():
    # A real-time gap of 0.5 s: one Euler step would multiply the observer error by
    # 1 - l dt = -9. Split into 1 ms sub-steps with x and u_a held, xi follows the
    # continuous solution, whose F_hat tends to (-x_2, -x_3, -b u_a) with e^{-l t} = e^{-10}
    # of the initial gap left: agreement to 1e-3.
    params = _params(2, **{"tau.offset": 0.0, "tau.amplitude": 0.0})
    controller = make_controller_from_params(params)
    x = [0.2, 0.4, -0.3]
    out = controller.command(0.0, x)
    controller.advance(0.5)
    assert controller.state_is_finite()
    f_hat = controller.observer.estimate(np.array(x))
    u_a = out.u_delayed
    assert f_hat == pytest.approx([-0.4, 0.3, -u_a], abs=1e-3)


def _run_with_held_samples(applied_input: str, hold_rate: float, seed: int = 1,
                           skip_rate: float = 0.0) -> float:
    """Example 2 at tau = 2 s, dt = 10 ms, 30 s, with the ROS real-time mode's slips.

    A share ``hold_rate`` of samples holds the last torque (a missed deadline:
    the plant keeps the previous torque); a share ``skip_rate`` of states is
    skipped by the controller (a stall with ``state_queue_depth: 1``: no command
    for that sample, the actuator interpolates its neighbours, and the
    controller then integrates over two samples). Returns the rms error over
    the last 10 s (inf if it diverged).
    """
    from dosc_ros.core.actuator import Actuator
    from dosc_ros.core.builders import (make_deadzone_from_params, make_delay_from_params,
                                        make_plant_from_params)

    # The configuration this study was made with: the residual held, the generic basis
    # (the shipped file now forecasts the residual; docs/predictor_results.md).
    params = load_suite_params(CONFIG / "predictor_example2.yaml", {
        "dt": 0.01, "tau.offset": 2.0, "tau.amplitude": 0.0, "duration": 30.0,
        "predictor.applied_input": applied_input, **HELD_RESIDUAL})
    plant = make_plant_from_params(params)
    actuator = Actuator(make_deadzone_from_params(params), make_delay_from_params(params))
    controller = make_controller_from_params(params)
    rng = np.random.default_rng(seed)
    x, u_last, errors, last_command = list(plant.x0), 0.0, [], None
    for k in range(3000):
        t = k * 0.01
        if k and rng.random() < skip_rate:
            u = actuator.release(t)          # no command for this sample
        else:
            if last_command is not None:     # what plant/state reports: the last torque
                controller.advance((k - last_command) * 0.01, applied_input=u_last)
            u = actuator.apply(t, controller.command(t, x).v)
            last_command = k
        if rng.random() < hold_rate:
            u = u_last                      # the plant held the previous torque
        x = plant.step(t, x, u, 0.01)
        u_last = u
        if max(abs(value) for value in x) > params["divergence_bound"]:
            return math.inf
        errors.append(x[0] - controller.reference(t + 0.01))
    return float(np.sqrt(np.mean(np.square(errors[-1000:]))))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # the diverging run overflows
def test_measured_applied_input_keeps_tracking_when_samples_are_held():
    """Why ``applied_input: measured`` is the default (the ROS real-time mode).

    With 3 % of samples holding the previous torque, the observer driven by
    its own record of the committed torque learns the holds as a disturbance
    that the 2 s prediction amplifies: it diverged here (and at 18-22 s over
    three seeds in docs/predictor_results.md). Driven by the torque the plant
    applied it tracks as without holds (0.0315 against 0.0312). Bounds: the
    sweep's 0.05 criterion, and within 10 % of the run without holds.
    """
    clean = _run_with_held_samples("measured", 0.0)
    measured = _run_with_held_samples("measured", 0.03)
    committed = _run_with_held_samples("committed", 0.03)
    assert clean < 0.05
    assert measured < 0.05 and measured < 1.1 * clean
    assert committed > 0.05


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # the diverging run overflows
def test_skipped_states_disturb_the_predictor():
    """Why the predictor configs set ``state_queue_depth: 100`` (answer every state).

    Skipping 4 % of the states (seeded) made the run diverge here (at dt = 2 ms,
    1 % / 2 % / 4 % gave 0.0301 / 0.0457 / a divergence). The bound: the sweep's
    0.05 criterion, against 0.0312 without skips.
    """
    assert _run_with_held_samples("measured", 0.0, skip_rate=0.04) > 0.05


class _OverflowingFrom:
    """A controller whose ``command`` raises OverflowError from time ``t_fail`` on.

    That is what the oracle's true f of Example 1 (``exp(-x3)`` in float math)
    does on a diverging prediction.
    """

    def __init__(self, inner, t_fail: float):
        self._inner, self._t_fail = inner, t_fail

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def command(self, t, x):
        if t >= self._t_fail - 1e-12:
            raise OverflowError("math range error")
        return self._inner.command(t, x)


def test_an_overflow_inside_the_controller_is_a_divergence_with_the_data_kept():
    from dosc_ros.core.simulator import Loop

    loop = Loop(_params(2, tau__offset=1.0, tau__amplitude=0.0, duration=0.05))
    loop.controller = _OverflowingFrom(loop.controller, 0.02)
    result = loop.run()
    assert not result.finished and result.diverged_at == 0.02
    assert result.diagnosis == ("controller computation overflowed at t = 0.02 "
                                "(math range error)")
    assert result.steps == 20 and len(result.trajectory) == 20


def test_a_domain_error_in_the_predicted_model_is_a_divergence_with_the_data_kept():
    """A nonlinear model on a diverging prediction meets cos(inf) (a ValueError in plain
    float math) where exp overflows: the run ends as diverged, not with a traceback."""
    from dosc_ros.core.simulator import Loop

    loop = Loop(_params(1, method="predictor-true-f", tau__offset=0.3, tau__amplitude=0.0,
                        duration=0.05))
    true_f = loop.controller.model.true_f

    def breaks_in_the_prediction(x):
        # The sample's state comes as an array, the prediction's RK4 stages as lists.
        if isinstance(x, list) and len(calls) >= 20:
            return true_f([math.inf, 0.0, 0.0])     # sin(inf): the model's domain error
        calls.append(1)
        return true_f(x)
    calls = []
    loop.controller.model.true_f = breaks_in_the_prediction
    result = loop.run()
    assert not result.finished and result.steps < 50
    assert "controller computation overflowed" in result.diagnosis
    assert "left the model's domain" in result.diagnosis
