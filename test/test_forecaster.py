"""The disturbance forecaster (core/forecaster.py), its use in the predictor, and the
disturbances as configuration (disturbance.*)."""

import math

import numpy as np
import pytest

from dosc_ros.core.builders import make_plant_from_params
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.forecaster import ARForecaster
from dosc_ros.core.parameters import ConfigError, defaults, validate
from dosc_ros.core.plants import SinusoidDisturbance, make_plant
from dosc_ros.core.prediction import (linear_model_matrices, predict_affine_fast,
                                      predict_affine_loop, predict_rk4)
from dosc_ros.core.predictor_settings import PredictorSettings


def three_channels(t):
    """Unrelated frequencies, two terms on channel 2, with phases."""
    return np.array([0.3 * math.sin(0.37 * t + 0.4),
                     0.2 * math.sin(1.7 * t) + 0.1 * math.sin(2.9 * t + 1.0),
                     0.3 * math.cos(2.9 * t)])


def feed(forecaster, signal, until, dt=0.001, horizon=2.0, every=None):
    """Call ``observe`` at every ``dt`` up to ``until``; yield the times of ``every``."""
    steps = int(round(until / dt))
    for k in range(steps + 1):
        t = k * dt
        forecaster.observe(t, signal(t), horizon)
        if every is not None and k % every == 0:
            yield t


# --- the forecaster -------------------------------------------------------------------

def test_a_sum_of_sinusoids_is_forecast_over_two_seconds_to_1e_3():
    # AR(6) with a constant holds any sum of three sinusoids exactly (a linear recurrence);
    # the stated accuracy is that of the fit and of the cubic interpolation between the
    # 0.1 s samples: max error <= 1e-3 over [t, t + 2 s], at every origin after 15 s.
    forecaster = ARForecaster(3, order=6)
    worst, hold_worst = np.zeros(3), np.zeros(3)
    for t in feed(forecaster, three_channels, 30.0, every=50):
        if t < 15.0:
            continue
        assert forecaster.active.all()
        times = t + np.linspace(0.0, 2.0, 41)
        got = forecaster.forecast(t, times, three_channels(t))
        want = np.array([three_channels(s) for s in times])
        worst = np.maximum(worst, np.abs(got - want).max(axis=0))
        hold_worst = np.maximum(hold_worst, np.abs(want - want[0]).max(axis=0))
    assert (worst <= 1e-3).all(), worst
    # The constant hold of the same signals is far worse over that horizon.
    assert (hold_worst > 0.2).all(), hold_worst


def test_the_forecast_starts_at_the_current_estimate_and_is_advanced_by_the_lag():
    lag = 0.05
    forecaster = ARForecaster(1, order=2, lag=lag)
    signal = lambda t: np.array([math.sin(t)])   # noqa: E731
    list(feed(forecaster, signal, 20.0))
    t = 20.0 + 0.001
    current = np.array([0.123])
    got = forecaster.forecast(t, [t, t + 1.0], current)[:, 0]
    # current + g(s + lag) - g(t), g the forecast of sin: sin(s + lag) - sin(t).
    assert got[0] == pytest.approx(0.123 + math.sin(t + lag) - math.sin(t), abs=1e-5)
    assert got[1] == pytest.approx(0.123 + math.sin(t + 1 + lag) - math.sin(t), abs=1e-5)


def test_white_noise_keeps_the_mean_forecast_only_where_it_beats_the_hold():
    # On white noise the AR forecast is about the window's mean, whose squared error
    # (sigma^2) is half the hold's (2 sigma^2): the back-test keeps the forecast because
    # it is better, and the figure it decides on says so.
    rng = np.random.default_rng(1)
    forecaster = ARForecaster(2, order=6)
    used = []
    for k in range(600):
        forecaster.observe(0.1 * k, rng.normal(size=2), 2.0)
        if len(forecaster.errors) == forecaster.backtest_origins:
            ar = np.mean([e[0] for e in forecaster.errors], axis=0)
            hold = np.mean([e[1] for e in forecaster.errors], axis=0)
            assert ((ar < hold) == forecaster.active).all()
            used.append(forecaster.active.copy())
    assert len(used) > 500
    assert (np.mean(used, axis=0) > 0.8).all()


def test_the_back_test_falls_back_to_the_hold_while_the_forecast_is_worse():
    # A signal whose frequency jumps: the AR fitted on the old window forecasts the old
    # sinusoid, which is worse than the hold until the window has refilled. The forecaster
    # must hold in between and use the forecast again afterwards.
    def signal(t):
        return np.array([math.sin(0.5 * t) if t < 30.0 else 0.05 * math.sin(2.5 * t) + 0.6])
    forecaster = ARForecaster(1, order=6)
    active = {}
    for k in range(int(60.0 / 0.1) + 1):
        t = 0.1 * k
        forecaster.observe(t, signal(t), 2.0)
        active[round(t, 1)] = bool(forecaster.active[0])
    assert active[29.0]
    assert not any(active[round(30.0 + 0.1 * j, 1)] for j in range(22, 40))
    assert active[59.0]


def test_each_new_origins_forecast_is_cross_faded_in():
    # Successive origins' forecasts differ (new sample, refit): read without the fade the
    # forecast 2 s ahead jumps at every origin; with it, it moves by about the signal's own
    # change per millisecond.
    noise = np.random.default_rng(4).normal(size=400)

    def signal(t):
        return np.array([math.sin(1.3 * t) + 0.5 * math.sin(2.9 * t)
                         + 1e-3 * noise[int(t / 0.1 + 1e-9)]])
    forecaster = ARForecaster(1, order=6, lag=0.05)
    faded, unfaded = [], []
    for t in feed(forecaster, signal, 30.0, every=1):
        if t < 15.0:
            continue
        assert forecaster.weight[0] == 1.0
        faded.append(forecaster.forecast(t, [t + 2.0], np.zeros(1))[0, 0])
        previous, forecaster.previous = forecaster.previous, None
        unfaded.append(forecaster.forecast(t, [t + 2.0], np.zeros(1))[0, 0])
        forecaster.previous = previous
    faded_steps, unfaded_steps = np.abs(np.diff(faded)), np.abs(np.diff(unfaded))
    assert unfaded_steps.max() > 0.05, unfaded_steps.max()
    assert faded_steps.max() < 0.01, faded_steps.max()      # the signal moves ~0.0015 / ms


def test_the_cross_fade_on_one_grid_equals_the_two_forecasts_mixed():
    # On the same sample grid the previous origin's knots are mixed into the new ones (one
    # interpolation); off the grid both forecasts are interpolated and mixed. The same
    # numbers up to the effect of moving the previous grid by 1e-9 s.
    forecaster = ARForecaster(3, order=6, lag=0.05)
    worst = 0.0
    for t in feed(forecaster, three_channels, 20.0, every=7):
        if t < 15.0:
            continue
        times = t + np.linspace(0.0, 2.0, 50)
        aligned = forecaster.forecast(t, times, np.zeros(3))
        knot_time, knots = forecaster.previous
        forecaster.previous = (knot_time + 1e-9, knots)
        mixed = forecaster.forecast(t, times, np.zeros(3))
        forecaster.previous = (knot_time, knots)
        worst = max(worst, float(np.max(np.abs(aligned - mixed))))
    assert worst < 1e-7, worst


def test_without_enough_origins_every_channel_holds():
    forecaster = ARForecaster(3, order=6, backtest_origins=20)
    list(feed(forecaster, three_channels, 2.5))
    assert not forecaster.any_active
    current = np.array([1.0, 2.0, 3.0])
    assert (forecaster.forecast(2.5, [2.5, 3.5], current) == current).all()


@pytest.mark.parametrize("kwargs, name", [
    ({"order": 0}, "order"), ({"channels": 0}, "channels"), ({"window": 0.0}, "window"),
    ({"sample_period": -0.1}, "sample_period"), ({"refit_period": 0.05}, "refit_period"),
    ({"ridge": -1.0}, "ridge"), ({"backtest_origins": 0}, "backtest_origins"),
    ({"lag": math.nan}, "lag"), ({"window": 0.5}, "window")])
def test_forecaster_arguments_out_of_range_are_refused_by_name(kwargs, name):
    args = {"channels": 3, **kwargs}
    with pytest.raises(ValueError, match=name):
        ARForecaster(**args)


def test_observe_refuses_a_wrong_number_of_channels():
    with pytest.raises(ValueError, match="values"):
        ARForecaster(3).observe(0.0, [1.0, 2.0], 1.0)


# --- the prediction with a per-step forcing ----------------------------------------------

def test_forced_fast_prediction_equals_the_forced_step_loop_and_the_nonlinear_rk4():
    rng = np.random.default_rng(3)
    theta = np.zeros((3, 4))
    theta[np.tri(3, 4, k=1, dtype=bool)] = rng.normal(scale=0.5, size=9)
    A, c = linear_model_matrices(theta, np.zeros(3))
    x0, steps, h = rng.normal(size=3), 1000, 0.002
    u = rng.normal(size=steps)
    forcing = rng.normal(size=(steps, 3))
    loop = predict_affine_loop(A, c, 1.3, x0, h, u, forcing)
    fast = predict_affine_fast(A, c, 1.3, x0, h, u, forcing)
    assert np.max(np.abs(fast - loop)) <= 1e-9 * max(1.0, np.max(np.abs(loop)))

    def model(x):
        return list(theta[:, 0] + theta[:, 1:] @ np.asarray(x))
    nonlinear = predict_rk4(model, 1.3, x0, h, u, forcing)
    assert np.max(np.abs(nonlinear - loop)) <= 1e-9 * max(1.0, np.max(np.abs(loop)))
    # A constant forcing is the held residual.
    held = predict_affine_fast(*linear_model_matrices(theta, forcing[0]), 1.3, x0, h, u)
    same = predict_affine_fast(A, c, 1.3, x0, h, u, np.tile(forcing[0], (steps, 1)))
    assert np.max(np.abs(held - same)) <= 1e-9 * max(1.0, np.max(np.abs(held)))


# --- the predictor's settings and parameters -----------------------------------------------

@pytest.mark.parametrize("override, name", [
    ({"predictor.disturbance_model": "arma"}, "predictor.disturbance_model"),
    ({"predictor.ar_order": 0}, "predictor.ar_order"),
    ({"predictor.ar_window": 0.0}, "predictor.ar_window"),
    ({"predictor.ar_ridge": -1e-3}, "predictor.ar_ridge"),
    ({"predictor.ar_backtest_origins": 0}, "predictor.ar_backtest_origins"),
    ({"predictor.disturbance_model": "ar", "predictor.ar_refit_period": 0.05},
     "predictor.ar_refit_period"),
    ({"predictor.disturbance_model": "ar", "predictor.ar_window": 0.5},
     "predictor.ar_window")])
def test_bad_forecaster_parameters_are_refused_naming_them(override, name):
    with pytest.raises(ConfigError) as info:
        validate({**defaults(), **override})
    assert info.value.name == name


def test_settings_check_names_the_forecaster_setting():
    with pytest.raises(ValueError, match="ar_order"):
        PredictorSettings(disturbance_model="ar", ar_order=0).check()
    assert PredictorSettings().make_forecaster() is None
    assert PredictorSettings(disturbance_model="ar").make_forecaster().lag == 1 / 20.0


# --- disturbances as configuration --------------------------------------------------------

def test_the_default_disturbance_terms_are_example1s():
    params = validate(defaults())
    d = make_plant_from_params({**params, "disturbance.source": "parameters"}).d
    paper = make_plant("example1").d
    for t in (0.0, 0.7, 3.3, 12.0):
        assert d(t) == pytest.approx(paper(t), abs=1e-15)


def test_source_plant_keeps_the_registered_disturbance_bit_for_bit():
    for name in ("example1", "example2", "example2-shifted-disturbance"):
        params = validate({**defaults(), "plant": name})
        assert make_plant_from_params(params).d(1.234) == make_plant(name).d(1.234)
    shifted = make_plant("example2-shifted-disturbance").d(2.0)
    assert shifted == pytest.approx([0.3 * math.sin(0.74), 0.2 * math.sin(3.4),
                                     0.3 * math.cos(5.8)], abs=1e-15)


def test_configured_disturbance_replaces_the_plants_in_the_simulator():
    params = load_suite_params(example_config_path(2), {
        "disturbance.source": "parameters", "disturbance.amplitudes": [0.3, 0.2, 0.3],
        "disturbance.frequencies": [0.55, 1.3, 2.3], "disturbance.phases": [0.5, 1.0, 2.0],
        "disturbance.channels": [1, 2, 3]})
    plant = make_plant_from_params(params)
    assert plant.name == "example2" and plant.n == 3
    t = 4.2
    assert plant.d(t) == pytest.approx([0.3 * math.sin(0.55 * t + 0.5),
                                        0.2 * math.sin(1.3 * t + 1.0),
                                        0.3 * math.sin(2.3 * t + 2.0)], abs=1e-15)
    assert plant.f([0.1, 0.2, 0.3]) == make_plant("example2").f([0.1, 0.2, 0.3])


@pytest.mark.parametrize("override, name", [
    ({"disturbance.phases": [0.0]}, "disturbance.phases"),
    ({"disturbance.channels": [1, 2, 3, 4]}, "disturbance.channels"),
    ({"disturbance.channels": [1, 2, 2.5, 3]}, "disturbance.channels"),
    ({"disturbance.channels": [0, 1, 2, 3]}, "disturbance.channels"),
    ({"disturbance.amplitudes": [], "disturbance.frequencies": [], "disturbance.phases": [],
      "disturbance.channels": []}, "disturbance.amplitudes"),
    ({"disturbance.frequencies": [1.0, math.inf, 0.2, 0.1]}, "disturbance.frequencies[1]"),
    ({"disturbance.source": "file"}, "disturbance.source")])
def test_bad_disturbance_parameters_are_refused_naming_them(override, name):
    with pytest.raises(ConfigError) as info:
        validate({**defaults(), **override})
    assert info.value.name == name


def test_sinusoid_disturbance_refuses_bad_arguments_by_name():
    with pytest.raises(ValueError, match="phases"):
        SinusoidDisturbance(3, [1.0], [1.0], [], [1])
    with pytest.raises(ValueError, match="channels"):
        SinusoidDisturbance(3, [1.0], [1.0], [0.0], [4])
    assert SinusoidDisturbance(3, [1.0], [2.0], [0.0], [2])(0.25) == [0.0, math.sin(0.5), 0.0]


# --- a user-given basis for the least squares (predictor.regressor_mask) --------------------

# F_1: constant; F_2: 1, x1, x2; F_3: 1, x2, x3.
EXAMPLE2_BASIS = [1, 0, 0, 0, 1, 1, 1, 0, 1, 0, 1, 1]


def test_a_declared_basis_keeps_the_other_weights_at_zero_and_fits_a_known_f():
    from dosc_ros.core.rls import StateLinearRLS
    mask = np.array(EXAMPLE2_BASIS, dtype=bool).reshape(3, 4)
    rls = StateLinearRLS(3, 1.0, 0.0, 10.0, mask=mask)
    truth = np.array([[0.3, 0, 0, 0], [0.1, -2.0, -1.0, 0], [0.0, 0, -10.0, -0.5]])
    rng = np.random.default_rng(5)
    for _ in range(20000):
        x = rng.normal(size=3)
        phi = rls.regressors(x)
        rls.advance(phi, np.einsum("ij,ij->i", truth, phi), 0.002)
    assert (rls.theta[~mask] == 0).all()
    assert np.max(np.abs(rls.theta - truth)) < 3e-3 * np.max(np.abs(truth))   # 0.3 %


@pytest.mark.parametrize("mask, words", [
    ([1, 1, 1, 0, 1, 1, 1, 0, 1, 1, 1, 1], "row 1, x_2"),
    ([1, 0, 0], "12 entries"), ([1, 0.5, 0, 0, 1, 1, 1, 0, 1, 1, 1, 1], "0 or 1")])
def test_a_basis_outside_the_strict_feedback_pattern_is_refused(mask, words):
    with pytest.raises(ConfigError, match=words) as info:
        validate({**defaults(), "predictor.regressor_mask": mask})
    assert info.value.name == "predictor.regressor_mask"
    with pytest.raises(ValueError, match="regressor_mask"):
        PredictorSettings(regressor_mask=tuple(mask)).check()


def test_the_default_basis_is_the_whole_pattern_for_any_order():
    assert validate({**defaults()})["predictor.regressor_mask"] == [-1.0]
    assert PredictorSettings(k=(3.0, 3.0), eps=(0.02,)).mask() is None


def test_the_forecaster_starts_with_the_closed_loop():
    # No samples while the identification phase runs: a forecast in use when the loop closes
    # would be dropped there at once (the jump gave |v| = 94-872 at t = 6 s on Example 2).
    from dosc_ros.core.builders import make_controller_from_params
    params = load_suite_params(example_config_path(2).parent / "predictor_example2.yaml", {
        "predictor.identification_time": 1.0, "tau.offset": 1.0, "tau.amplitude": 0.0})
    controller = make_controller_from_params(params)
    assert params["predictor.disturbance_model"] == "ar"
    counts = {}
    for k in range(1300):
        t = k * 0.001
        controller.command(t, [0.01 * math.sin(t), 0.01 * math.cos(t), 0.0])
        controller.advance(0.001)
        counts[k] = controller.residual.forecaster.count
    assert counts[999] == 0
    assert counts[1000] == 1          # the closed loop's first sample
    assert counts[1299] == 3
