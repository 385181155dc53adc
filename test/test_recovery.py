"""Example 1 from the state a long delay leaves it in: the plant's integration sub-steps
(``plant_substeps``, a fidelity option of the simulated plant), the stiff-stable prediction
(``predictor.prediction_integrator: rosenbrock``) and the predictor's recovery mode
(``predictor.recovery_torque_bound``, ``predictor.recovery_region``), and the deadline by
which a recovery's torque must be committed."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from dosc_ros.analysis.escape import (held_input_outcome, open_loop_state, recovery_deadline,
                                      turned_back_by_held_torque)
from dosc_ros.core.builders import make_controller_from_params, make_plant_from_params
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.parameters import ConfigError
from dosc_ros.core.plants import StrictFeedbackPlant, example1_plant
from dosc_ros.core.prediction import predict_rk4, predict_rosenbrock
from dosc_ros.core.predictor_settings import PredictorSettings
from dosc_ros.core.residual_models import HarmonicResidual, TrueDResidual


def test_one_substep_is_the_plain_step_and_m_substeps_are_m_plain_steps_exactly():
    plant = example1_plant()
    x, t, u = [0.3, -0.7, 0.2], 1.3, 2.0
    assert plant.substeps == 1
    assert plant.with_substeps(1).step(t, x, u, 1e-3) == plant.step(t, x, u, 1e-3)
    fine = plant.with_substeps(4)
    by_hand = list(x)
    for j in range(4):
        by_hand = plant.step(t + j * 2.5e-4, by_hand, u, 2.5e-4)
    assert fine.step(t, x, u, 1e-3) == by_hand
    # with_disturbance keeps the sub-steps
    assert fine.with_disturbance(lambda s: [0.0, 0.0, 0.0]).substeps == 4


@pytest.mark.parametrize("bad", [0, -1, 1.5])
def test_bad_substeps_refused(bad):
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        StrictFeedbackPlant(lambda x: [0.0, 0.0], None, 1.0, [0.0, 0.0], substeps=bad)


def test_plant_substeps_is_a_validated_plant_parameter():
    params = load_suite_params(example_config_path(1), {"plant_substeps": 10})
    assert make_plant_from_params(params).substeps == 10
    assert make_plant_from_params(load_suite_params(example_config_path(1), {})).substeps == 1
    with pytest.raises(ConfigError, match="plant_substeps"):
        load_suite_params(example_config_path(1), {"plant_substeps": 0})


def test_substeps_give_the_fine_step_result_where_the_1_ms_step_is_unstable():
    """From x(1.5) a torque of -2e4 held for 1 s: at the plant's 1 ms step it blows up
    (RK4 unstable where exp(-x3) is stiff); with 10 sub-steps per 1 ms sample it is the
    0.1 ms result (x2 held below 5, x3 near -10), to round-off."""
    plant = example1_plant()
    x = open_loop_state(plant, 1.5, 1e-4)
    assert not held_input_outcome(plant, x, 1.5, -2e4, 1e-3, 1.0)["bounded"]
    sub = held_input_outcome(plant.with_substeps(10), x, 1.5, -2e4, 1e-3, 1.0)
    fine = held_input_outcome(plant, x, 1.5, -2e4, 1e-4, 1.0)
    assert sub["bounded"] and abs(sub["state"][1]) < 5.0 and -11.0 < sub["state"][2] < -9.0
    assert sub["state"] == pytest.approx(fine["state"], abs=1e-9)


def _held_model(plant, t):
    d = plant.d(t)
    return lambda z: [a + b for a, b in zip(plant.f(z), d)]


def test_rosenbrock_prediction_agrees_with_rk4_where_the_model_is_not_stiff():
    plant = example1_plant()
    model = _held_model(plant, 0.0)
    u = [math.sin(0.01 * j) for j in range(500)]
    exact = predict_rk4(model, 1.0, plant.x0, 0.002, u)
    got = predict_rosenbrock(model, 1.0, plant.x0, 0.002, u)
    assert np.max(np.abs(got - exact)) < 1e-4, (got, exact)


def test_rosenbrock_prediction_follows_the_stiff_plant_where_rk4_cannot():
    """-4e4 held from x(1.5) for 0.3 s: x3 falls to about -11.1 within a millisecond and
    exp(-x3) makes the rate ~4e4 1/s. ROS2 at 2 ms steps (halved where it enters the
    stiff region) matches the plant integrated at 2e-5 s (d held in both) to 2e-3; RK4
    at 2 ms does not stay finite."""
    plant = example1_plant()
    x = open_loop_state(plant, 1.5, 1e-4)
    d = plant.d(1.5)
    held = StrictFeedbackPlant(plant.f, lambda t: d, 1.0, x, substeps=100)
    truth = list(x)
    for _ in range(150):
        truth = held.step(0.0, truth, -4e4, 0.002)
    got = predict_rosenbrock(_held_model(plant, 1.5), 1.0, x, 0.002, [-4e4] * 150)
    assert truth[2] == pytest.approx(-11.14, abs=0.05)
    assert np.max(np.abs(got - np.array(truth))) < 2e-3, (got, truth)
    with np.errstate(all="ignore"):
        try:
            coarse = predict_rk4(_held_model(plant, 1.5), 1.0, x, 0.002, [-4e4] * 150)
            finite = bool(np.all(np.isfinite(coarse))) and np.max(np.abs(coarse)) < 1e3
        except (ArithmeticError, ValueError):
            finite = False
    assert not finite


def test_rosenbrock_prediction_that_overflows_is_an_arithmetic_error():
    plant = example1_plant()
    x = open_loop_state(plant, 1.5, 1e-4)
    # A torque held long after x2 has stopped drives x3 to -inf (x1 x2 -> 0): overflow.
    with pytest.raises(ArithmeticError):
        predict_rosenbrock(_held_model(plant, 1.5), 1.0, x, 0.002, [-1e5] * 1000)


def _oracle(overrides):
    params = load_suite_params(example_config_path(1), {
        "method": "predictor-true-f", "tau.offset": 1.5, **overrides})
    return make_controller_from_params(params)


def test_recovery_settings_are_validated():
    for bad, match in (({"prediction_integrator": "euler"}, "prediction_integrator"),
                       ({"recovery_region": 0.0}, "recovery_region"),
                       ({"recovery_torque_bound": -1.0}, "recovery_torque_bound")):
        with pytest.raises(ValueError, match=match):
            PredictorSettings(**bad).check()
    with pytest.raises(ConfigError, match="predictor.recovery_torque_bound"):
        load_suite_params(example_config_path(1), {"predictor.recovery_torque_bound": -1.0})
    params = load_suite_params(example_config_path(1), {
        "method": "predictor", "predictor.prediction_integrator": "rosenbrock"})
    with pytest.raises(ValueError, match="rosenbrock applies to a nonlinear model"):
        make_controller_from_params(params)


def test_recovery_mode_is_off_by_default_and_inside_its_region():
    controller = _oracle({})
    assert controller.settings.recovery_torque_bound == 0.0
    assert "recovering" not in controller.command(0.0, [0.5, 0.0, 0.0]).extras
    # At t = 0 the observer has not yet seen f: the prediction is x0, near y_d, inside.
    on = _oracle({"predictor.recovery_torque_bound": 1e4})
    out = on.command(0.0, [0.5, 0.0, 0.0])
    assert out.extras["recovering"] == 0.0
    off = _oracle({}).command(0.0, [0.5, 0.0, 0.0])
    assert out.v == off.v


def _recovery_of(controller, P):
    """The recovery command on the predicted state P with the true f and no residual."""
    f = controller.model.true_f
    m_p = np.asarray(f(P))
    return controller._recovery_command(np.asarray(P), m_p, 1.5,
                                        lambda zeta: np.asarray(f(zeta), dtype=float))


def test_recovery_torque_holds_the_target_level_within_its_bound():
    """From x(1.5) the cascade's target for x3 is far below -8; the torque is the one that
    holds x3 at the lowest level its bound U allows, so it equals -U to round-off; with a
    larger U the level it aims at is lower (about one unit of x3 per factor e of U)."""
    controller = _oracle({"predictor.recovery_torque_bound": 4e4})
    P = [1.1427, 4.3001, 1.1367]
    active, u = _recovery_of(controller, P)
    assert active and u == pytest.approx(-4e4, rel=1e-9)
    # Below the held level (x3 = -20, exp(20) ~ 5e8) the torque is not exp(-x3)'s: it is
    # still within the bound, the level it holds being where that torque balances f3.
    active, u = _recovery_of(controller, [1.1427, 4.3001, -20.0])
    assert active and abs(u) <= 4e4 + 1e-6
    # Inside the region (on the reference, x2 at its target) the DSC keeps the command.
    yd = controller.reference(1.5)
    rate = controller.reference.derivative(1.5)
    x1 = yd
    x2 = rate + x1 + math.sin(x1) - 0.0   # a_1 with z1 = 0 and no residual
    active, _ = _recovery_of(controller, [x1, x2, 0.0])
    assert not active


def test_recovery_torque_below_the_bound_is_the_hold_at_the_target():
    """A mild state: the target a_2 is reachable, and the torque is exactly
    -f3(P1, P2, a_2) + k3 (a_2 - P3)."""
    controller = _oracle({"predictor.recovery_torque_bound": 1e6,
                          "predictor.recovery_region": 0.1})
    P = [0.9, 1.2, 0.4]
    f = controller.model.true_f
    k = controller.settings.k
    yd, rate = controller.reference(1.5), controller.reference.derivative(1.5)
    a1 = -k[0] * (P[0] - yd) - f(P)[0] + rate
    a2 = -k[1] * (P[1] - a1) - f(P)[1]
    expected = -f([P[0], P[1], a2])[2] + k[2] * (a2 - P[2])
    active, u = _recovery_of(controller, P)
    assert active and u == pytest.approx(expected, rel=1e-12)


def test_true_disturbance_oracle_predicts_the_plant_and_is_refused_elsewhere():
    """``predictor.oracle_disturbance: plant``: with the true f and d the first prediction
    is the plant's x(tau) (the open-loop drift, u = 0 until tau), to the prediction's
    accuracy; with the observer's estimate it is x0 (the observer has seen nothing yet)."""
    plant = example1_plant()
    drift = open_loop_state(plant, 1.3, 1e-4)
    perfect = _oracle({"tau.offset": 1.3, "predictor.oracle_disturbance": "plant",
                       "predictor.max_step": 0.002})
    got = perfect.command(0.0, list(plant.x0)).extras["P"]
    assert got == pytest.approx(drift, abs=1e-5)   # d at step midpoints, 2 ms steps
    estimate = _oracle({"tau.offset": 1.3}).command(0.0, list(plant.x0)).extras["P"]
    assert estimate == pytest.approx(plant.x0, abs=1e-12)
    for overrides in ({"method": "predictor"}, {"disturbance.source": "parameters"}):
        params = load_suite_params(example_config_path(1), {
            "method": "predictor-true-f", "predictor.oracle_disturbance": "plant", **overrides})
        with pytest.raises(ConfigError, match="predictor.oracle_disturbance"):
            make_controller_from_params(params)


# --- the deadline of a recovery ------------------------------------------------------------

@pytest.mark.slow
def test_example1_is_turned_back_by_5e4_held_only_from_an_onset_before_1_52_s():
    """Reference: a bisection to 1 ms at tolerance 1e-9 put the last onset from which
    u = -5e4 held turns x2 back at 1.5195 s (-1e6: 1.5889 s; -2e3: 1.4160 s). Under
    tau = 1.5 s that torque must be committed within the first 20 ms of the run."""
    plant = example1_plant()
    assert turned_back_by_held_torque(plant, 1.515, -5e4, tolerance=1e-7)
    assert not turned_back_by_held_torque(plant, 1.525, -5e4, tolerance=1e-7)


def test_the_deadline_of_a_linear_escape_is_its_closed_form():
    """x1' = x1 + x2, x2' = u + 1, x0 = [1, 0]: up to the onset T, x1(T) = 2 e^T - T - 1 and
    x2(T) = T; with u = -4 from T on, x2 = T - 3 s and
    x1 = (2 e^T - 4) e^s + 3 s + 3 - T (s = t - T), which falls to 0 only if 2 e^T < 4,
    and within the horizon H only if (4 - 2 e^T) e^H > 3 H + 3 - T: the deadline is the
    root of that (0.6635 s at H = 5 s; ln 2 as H grows)."""
    plant = StrictFeedbackPlant(lambda x: [x[0], 0.0], lambda t: [0.0, 1.0], 1.0, [1.0, 0.0])
    options = {"state": 0, "horizon": 5.0, "tolerance": 1e-9}
    assert turned_back_by_held_torque(plant, 0.6, -4.0, **options)
    assert not turned_back_by_held_torque(plant, 0.8, -4.0, **options)
    deadline = recovery_deadline(plant, -4.0, 0.0, 3.0, resolution=1e-4, **options)
    expected = brentq(lambda T: (4 - 2 * math.exp(T)) * math.exp(5.0) - (18.0 - T),
                      0.0, math.log(2.0))
    assert expected == pytest.approx(0.6635, abs=1e-4)
    assert deadline == pytest.approx(expected, abs=2e-4)
    assert recovery_deadline(plant, -4.0, 0.0, 0.5, **options) == 0.5   # still turns back
    assert recovery_deadline(plant, +4.0, 0.0, 3.0, **options) is None  # never does


@pytest.mark.parametrize("kwargs, message", [
    ({"onset": -1.0}, "onset must be finite and >= 0"),
    ({"torque": math.nan}, "torque must be finite"),
    ({"state": 3}, "state must index one of the plant's 3 states"),
    ({"horizon": 0.0}, "horizon must be finite and > 0"),
    ({"tolerance": -1e-9}, "tolerance must be finite and > 0"),
])
def test_bad_arguments_of_the_turn_back_check_are_refused(kwargs, message):
    arguments = {"onset": 1.0, "torque": -1.0, **kwargs}
    with pytest.raises(ValueError, match=message):
        turned_back_by_held_torque(example1_plant(), **arguments)
    with pytest.raises(ValueError, match="resolution must be finite and > 0"):
        recovery_deadline(example1_plant(), -1.0, 1.0, 2.0, resolution=0.0)
    with pytest.raises(ValueError, match="earliest"):
        recovery_deadline(example1_plant(), -1.0, 2.0, 1.0)


# --- the observer's start-up gain ---------------------------------------------------------

def _early_residuals(overrides, samples: int = 60):
    """The oracle's residual (``delta_hat``) over the first samples of Example 1, tau = 1.5 s
    (the true f, d estimated), with the observer's gain at each sample."""
    from dosc_ros.core.simulator import Loop
    params = load_suite_params(example_config_path(1), {
        "method": "predictor-true-f", "tau.offset": 1.5, "duration": samples * 1e-3,
        **overrides})
    loop = Loop(params)
    controller, seen = loop.controller, []
    command = controller.command

    def recording(t, x):
        out = command(t, x)
        seen.append((t, np.array(out.extras["delta_hat"]), controller.observer.gain))
        return out
    controller.command = recording
    assert loop.run().finished
    return seen, loop.plant


def test_the_startup_gain_converges_the_residual_before_the_first_commands_are_late():
    """d = (0.5 cos t, sin 0.5t, sin 0.2t + 0.5 cos 0.1t). At l = 20 the residual starts at
    -f(x0) (F_hat(0) = 0, the filtered f at f(x0)) and after 20 ms is still 0.3 off; at
    L0 = 500 for 50 ms it is within 1e-3 of d by then; after 50 ms the gain is l again
    and the residual stays continuous there."""
    plain, plant = _early_residuals({})
    fast, _ = _early_residuals({"predictor.observer_startup_gain": 500.0,
                                "predictor.observer_startup_time": 0.05})
    at = 20
    assert plain[at][0] == pytest.approx(0.02)
    assert np.max(np.abs(plain[at][1] - plant.d(0.02))) > 0.3
    assert np.max(np.abs(fast[at][1] - plant.d(0.02))) < 1e-3
    gains = [gain for _, _, gain in fast]
    assert gains[:50] == [500.0] * 50 and gains[50:] == [20.0] * (len(fast) - 50)
    assert [gain for _, _, gain in plain] == [20.0] * len(plain)
    jumps = [np.max(np.abs(b[1] - a[1])) for a, b in zip(fast[45:], fast[46:])]
    assert max(jumps) < 1e-3, jumps


@pytest.mark.parametrize("overrides, name, message", [
    ({"predictor.observer_startup_gain": 1000.0, "predictor.observer_startup_time": 0.03},
     "predictor.observer_startup_gain", "l \\* dt = 1 must be < 1"),
    ({"predictor.observer_startup_gain": 500.0}, "predictor.observer_startup_time",
     "must be > 0 with observer_startup_gain = 500"),
    ({"predictor.observer_startup_time": -1.0}, "predictor.observer_startup_time", ">= 0"),
])
def test_bad_startup_gains_are_refused(overrides, name, message):
    with pytest.raises(ConfigError, match=message) as caught:
        load_suite_params(example_config_path(1), {"method": "predictor-true-f", **overrides})
    assert caught.value.name == name


def test_the_shipped_estimated_d_recovery_config_differs_from_the_true_d_one_as_stated():
    """``config/predictor_example1_recovery_estimated.yaml`` (its 30 s figures in
    docs/predictor_results.md) is the true-d recovery config with tau = 1.3 s, the
    observer's residual over the horizon and the start-up gain, and nothing else."""
    from dosc_ros.core.config import config_dir
    estimated = load_suite_params(config_dir() / "predictor_example1_recovery_estimated.yaml",
                                  {})
    true_d = load_suite_params(config_dir() / "predictor_example1_recovery.yaml", {})
    changed = {key for key in estimated if estimated[key] != true_d[key]}
    assert changed == {"tau.offset", "predictor.oracle_disturbance",
                       "predictor.observer_startup_gain", "predictor.observer_startup_time"}
    assert (estimated["tau.offset"], estimated["predictor.oracle_disturbance"]) == (1.3,
                                                                                   "estimate")
    assert (estimated["predictor.observer_startup_gain"],
            estimated["predictor.observer_startup_time"]) == (500.0, 0.05)
    assert not isinstance(make_controller_from_params(estimated).residual, TrueDResidual)


@pytest.mark.slow
def test_the_trapezoid_model_filter_makes_the_residual_the_filtered_d():
    """The observer's estimate moves with the lumped term averaged over each step; with
    ``model_filter: trapezoid`` the oracle's f(x) steps through the filter the same way, so
    the residual is d through the observer's Euler filter (from F_hat = 0, offset by
    -f(x0) times its decay) to round-off; with ``euler`` (f at each step's start) it is
    off by about dt/2 times the rate of f, 1e-3 on Example 1's drift."""
    errors = {}
    for rule in ("euler", "trapezoid"):
        seen, plant = _early_residuals({"predictor.model_filter": rule}, samples=500)
        estimate, decay = np.zeros(3), 1.0
        mismatch = np.array(plant.f(plant.x0))
        worst = np.zeros(3)
        for t, residual, gain in seen:
            if t >= 0.1:
                worst = np.maximum(worst, np.abs(residual - (estimate - mismatch * decay)))
            estimate = estimate + 1e-3 * gain * (np.array(plant.d(t + 5e-4)) - estimate)
            decay *= 1.0 - 1e-3 * gain
        errors[rule] = worst
    assert errors["trapezoid"].max() < 1e-5, errors
    assert errors["euler"].max() > 3e-4, errors


def test_an_unknown_model_filter_is_refused_by_name():
    with pytest.raises(ConfigError) as caught:
        load_suite_params(example_config_path(1), {"method": "predictor-true-f",
                                                   "predictor.model_filter": "simpson"})
    assert caught.value.name == "predictor.model_filter"


def test_the_shipped_harmonic_recovery_config_differs_from_the_true_d_one_as_stated():
    """``config/predictor_example1_recovery_harmonic.yaml`` (its 30 s figures in
    docs/predictor_results.md) is the true-d recovery config (tau = 1.5 s) with the
    observer's residual over the horizon, forecast by the declared harmonic model, the
    start-up gain and the trapezoid model filter, and nothing else."""
    from dosc_ros.core.config import config_dir
    from dosc_ros.core.harmonic import HarmonicForecaster
    harmonic = load_suite_params(config_dir() / "predictor_example1_recovery_harmonic.yaml",
                                 {})
    true_d = load_suite_params(config_dir() / "predictor_example1_recovery.yaml", {})
    changed = {key: harmonic[key] for key in harmonic if harmonic[key] != true_d[key]}
    assert changed == {"predictor.oracle_disturbance": "estimate",
                       "predictor.observer_startup_gain": 500.0,
                       "predictor.observer_startup_time": 0.05,
                       "predictor.disturbance_model": "harmonic",
                       "predictor.model_filter": "trapezoid"}
    assert harmonic["tau.offset"] == 1.5
    controller = make_controller_from_params(harmonic)
    assert isinstance(controller.residual, HarmonicResidual)      # not the plant's true d
    assert isinstance(controller.residual.forecaster, HarmonicForecaster)
    assert controller.residual.forecaster.frequencies == [[1.0], [0.5], [0.2, 0.1]]


def _first_commands(config_name, overrides, samples):
    """The first commands, and the residual's errors at their arrival times, of a config."""
    from dosc_ros.core.config import config_dir
    from dosc_ros.core.simulator import Loop
    params = load_suite_params(config_dir() / config_name,
                               {"duration": samples * 1e-3, **overrides})
    loop = Loop(params)
    controller, seen = loop.controller, []
    command = controller.command

    def recording(t, x):
        out = command(t, x)
        error = np.array(out.extras["r_at_sigma"]) - loop.plant.d(out.extras["sigma"])
        seen.append((out.v, np.abs(error)))
        return out
    controller.command = recording
    assert loop.run().finished
    return seen


@pytest.mark.slow
def test_the_harmonic_forecast_meets_the_deadline_at_tau_1_5_where_the_ar_one_does_not():
    """At tau = 1.5 s a torque within 5e4 must be at its bound from the 20th ms
    (recovery_deadline, above). With the declared harmonic model the recovery mode asks for
    -U from the 2nd sample on, on a forecast of d at the arrival time within 2e-2; the
    AR forecaster's configuration at the same delay (the residual held until its back-test
    passes) does not reach -U within the first 40 ms."""
    bound = -50000.0 - 2.0           # -U through the dead-zone inverse (b_l = -2)
    harmonic = _first_commands("predictor_example1_recovery_harmonic.yaml", {}, 40)
    assert all(v == pytest.approx(bound) for v, _ in harmonic[2:]), [v for v, _ in harmonic]
    assert max(float(e.max()) for _, e in harmonic[5:]) < 2e-2
    held = _first_commands("predictor_example1_recovery_estimated.yaml",
                           {"tau.offset": 1.5}, 40)
    assert all(v > bound / 2 for v, _ in held), [v for v, _ in held]
