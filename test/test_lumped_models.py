"""The predictor's lumped-term models, each through its interface (issue 23 item 2).

The state models (:mod:`dosc_ros.core.lumped_models`: generic, declared basis, true f)
and the residual models (:mod:`dosc_ros.core.residual_models`: hold, AR, harmonic,
true d), driven only by the calls the control law makes.
"""

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from dosc_ros.core.forecaster import ARForecaster
from dosc_ros.core.harmonic import HarmonicForecaster
from dosc_ros.core.lumped_models import (DeclaredBasisModel, GenericStateModel,
                                         KnownValueFilter, StateModel, TrueFModel,
                                         make_state_model)
from dosc_ros.core.plants import EXAMPLE1_BASIS, make_plant
from dosc_ros.core.prediction import (linear_model_matrices, predict_affine_loop, predict_rk4,
                                      predict_rosenbrock)
from dosc_ros.core.predictor_settings import PredictorSettings
from dosc_ros.core.residual_models import (ARResidual, HarmonicResidual, HoldResidual,
                                           ResidualModel, TrueDResidual, make_residual)

N = 3


def _observer(x):
    """What the state models read of the observer: its filtered state."""
    return SimpleNamespace(x_filtered=np.asarray(x, dtype=float))


def _fit(model, lumped, states, dt=0.001, gain=20.0):
    """Observe and advance ``model`` along ``states`` with ``F_hat = lumped(x)``; the
    residuals ``delta`` it returned."""
    deltas = []
    for x in states:
        x = np.asarray(x, dtype=float)
        deltas.append(model.observe(x, lumped(x), _observer(x)))
        model.advance(lumped(x), dt, gain)
    return np.array(deltas)


def _wander(samples, dt=0.001):
    """A state that excites every regressor: three incommensurate sinusoids."""
    return [[math.sin(1.3 * k * dt), math.cos(0.7 * k * dt), 0.5 * math.sin(2.9 * k * dt)]
            for k in range(samples)]


# --- state models ------------------------------------------------------------------------

def test_the_generic_model_learns_a_state_linear_f_and_predicts_with_its_affine_model():
    theta_true = np.array([[0.5, -1.0, 0.0, 0.0], [0.2, 0.3, -0.4, 0.0],
                           [-0.1, 0.0, 0.6, -2.0]])

    def lumped(x):
        return theta_true[:, 0] + theta_true[:, 1:] @ x
    model = GenericStateModel(N, 5.0, 0.0, 100.0, fast=False)
    assert isinstance(model, StateModel)
    deltas = _fit(model, lumped, _wander(20000))
    assert np.abs(deltas[0] - lumped(np.array(_wander(1)[0]))).max() == 0.0   # theta = 0
    assert np.abs(deltas[-1]).max() < 1e-3
    assert np.abs(model.theta - theta_true).max() < 2e-3
    x, delta, u = np.array([0.1, -0.2, 0.3]), np.array([0.01, 0.0, -0.02]), [0.5] * 10
    A, c = linear_model_matrices(model.theta, delta)
    assert np.array_equal(model.predict(x, 1.2, 0.004, u, delta, None),
                          predict_affine_loop(A, c, 1.2, x, 0.004, u))
    assert np.array_equal(model.lumped([0.1, 0.2, 0.3], delta),
                          model.rls.evaluate([0.1, 0.2, 0.3]) + delta)
    model.reset()
    assert not model.theta.any()


def test_the_declared_basis_model_filters_phi_as_the_observer_filters_f():
    model = DeclaredBasisModel(EXAMPLE1_BASIS, 1.0, 0.2, 100.0)
    assert isinstance(model, StateModel)
    x = np.array([0.4, 0.1, -0.2])
    f_hat = np.array([0.3, -0.1, 0.2])
    # First sample: phi_f = phi(x), theta = 0, so the residual is all of F_hat and the
    # model's lumped terms are the residual alone.
    assert np.array_equal(model.observe(x, f_hat, None), f_hat)
    assert np.array_equal(model.phi_filtered, EXAMPLE1_BASIS.rows(x))
    assert np.array_equal(model.lumped([1.0, 2.0, 3.0], f_hat), f_hat)
    # One Euler step of l / (s + l) towards phi at the next state.
    model.advance(f_hat, 0.001, 20.0)
    y = np.array([0.5, 0.0, -0.3])
    before = model.phi_filtered.copy()
    model.observe(y, f_hat, None)
    assert np.array_equal(model.phi_filtered, before)    # Euler: phi(x) until the sample
    assert model.theta.any()
    predicted = model.predict(y, 1.0, 0.002, [0.1] * 5, f_hat, None)
    want = predict_rk4(lambda z: [a + d for a, d in zip(model.rls.model()(z), f_hat)],
                       1.0, y, 0.002, [0.1] * 5)
    assert np.array_equal(predicted, want)


def test_the_declared_basis_model_clamps_its_input_to_the_states_seen():
    model = DeclaredBasisModel(EXAMPLE1_BASIS, 1.0, 0.2, 100.0, clamp=True)
    for x in ([0.0, 0.0, 0.0], [0.5, 1.0, -1.0]):
        model.observe(np.array(x), np.ones(N), None)
        model.advance(np.ones(N), 0.001, 20.0)
    model.observe(np.array([0.2, 0.2, -0.2]), np.ones(N), None)
    r = np.zeros(N)
    # exp(-x3) far outside the box is evaluated at the box's edge.
    assert np.array_equal(model.lumped([0.2, 0.2, -50.0], r), model.lumped([0.2, 0.2, -1.0], r))


def test_the_true_f_model_is_f_filtered_and_learns_nothing():
    plant = make_plant("example1")
    model = TrueFModel(plant.f, N)
    assert isinstance(model, StateModel)
    x = np.array([0.4, 0.1, -0.2])
    f_hat = np.array(plant.f(x)) + [0.1, 0.2, 0.3]
    assert np.allclose(model.observe(x, f_hat, None), [0.1, 0.2, 0.3], atol=1e-15)
    assert model.theta.shape == (N, N + 1) and not model.theta.any()
    assert model.mask.sum() == 9          # the full strict-feedback pattern is recorded
    model.set_gains(5.0, 1.0)             # nothing learned: no effect
    assert np.array_equal(model.lumped(x, np.zeros(N)), np.array(plant.f(x)))
    delta = np.array([0.1, 0.2, 0.3])
    for integrate in (predict_rk4, predict_rosenbrock):
        got = TrueFModel(plant.f, N, integrate=integrate)
        got.observe(x, f_hat, None)
        want = integrate(lambda z: [a + d for a, d in zip(plant.f(z), delta)],
                         1.0, x, 0.002, [0.3] * 4)
        assert np.array_equal(got.predict(x, 1.0, 0.002, [0.3] * 4, delta, None), want)
    forcing = np.tile(delta, (4, 1))
    assert np.array_equal(model.predict(x, 1.0, 0.002, [0.3] * 4, delta, forcing),
                          predict_rk4(plant.f, 1.0, x, 0.002, [0.3] * 4, forcing))


def test_the_known_value_filter_trapezoid_completes_each_step_to_its_two_ends_mean():
    euler, trapezoid = KnownValueFilter(False), KnownValueFilter(True)
    for value in (euler, trapezoid):
        value.sample(np.array([0.0]))
        value.step(0.01, 10.0)                      # towards 0: stays 0
    got = [value.sample(np.array([1.0]))[0] for value in (euler, trapezoid)]
    # Euler took the value at the step's start (0); the trapezoid adds half the change.
    assert got == [0.0, 0.5 * 0.1 * 1.0]


def test_the_settings_pick_the_state_model():
    s = PredictorSettings()
    assert isinstance(make_state_model(s), GenericStateModel)
    declared = replace(s, basis="declared")
    assert isinstance(make_state_model(declared, regressor_basis=EXAMPLE1_BASIS),
                      DeclaredBasisModel)
    oracle = make_state_model(declared, true_f=make_plant("example1").f,
                              regressor_basis=EXAMPLE1_BASIS)
    assert isinstance(oracle, TrueFModel)
    assert np.array_equal(oracle.mask, EXAMPLE1_BASIS.mask)
    with pytest.raises(ValueError, match="declared needs the plant's declared regressors"):
        make_state_model(declared)
    with pytest.raises(ValueError, match="rosenbrock applies to a nonlinear model"):
        make_state_model(replace(s, prediction_integrator="rosenbrock"))


# --- residual models ---------------------------------------------------------------------

def _signal(t):
    return np.array([0.3 * math.sin(1.1 * t), 0.2 * math.cos(0.6 * t), 0.1])


def test_the_hold_residual_holds_delta():
    hold = HoldResidual()
    assert isinstance(hold, ResidualModel)
    delta = np.array([0.1, -0.2, 0.3])
    hold.observe(0.0, delta, 1.0, 20.0)
    assert hold.forcing(0.0, np.array([0.1, 0.2]), delta) is None
    assert np.array_equal(hold.at(0.0, 1.0, delta), delta)
    assert hold.extras(delta) == {}


def test_the_ar_residual_forecasts_once_its_back_test_beats_the_hold():
    residual = ARResidual(ARForecaster(N, order=4, window=3.0, sample_period=0.05,
                                       refit_period=0.05, backtest_origins=5, lag=0.0))
    assert isinstance(residual, ResidualModel)
    delta = _signal(0.0)
    assert residual.forcing(0.0, np.array([0.1]), delta) is None     # nothing observed
    for k in range(4001):
        t = k * 0.001
        residual.observe(t, _signal(t), 0.5, 20.0)
    t, times = 4.0, 4.0 + np.array([0.1, 0.3, 0.5])
    forcing = residual.forcing(t, times, _signal(t))
    assert forcing.shape == (3, N)
    assert np.abs(forcing - [_signal(s) for s in times]).max() < 1e-3
    assert np.abs(residual.at(t, 4.5, _signal(t)) - _signal(4.5)).max() < 1e-3
    extras = residual.extras(residual.at(t, 4.5, _signal(t)))
    assert set(extras) == {"forecast_weight", "r_at_sigma"}
    residual.reset()
    assert residual.forcing(t, times, _signal(t)) is None


def test_the_harmonic_residual_fits_its_declared_frequencies_and_counts_the_gated():
    residual = HarmonicResidual(HarmonicForecaster(((1.1,), (0.6,), (0.0,)), warmup=0.0))
    assert isinstance(residual, ResidualModel)
    # The residual as the observer sees it: the signal through l / (s + l), from 0.
    estimate, gain, dt = np.zeros(N), 20.0, 0.001
    for k in range(2001):
        t = k * dt
        residual.observe(t, estimate, 0.5, gain)
        estimate = estimate + dt * gain * (_signal(t + 0.5 * dt) - estimate)
    t = 2000 * dt
    assert np.abs(residual.at(t, t + 0.5, estimate) - _signal(t + 0.5)).max() < 1e-3
    extras = residual.extras(np.zeros(N))
    assert extras["harmonic_rejected"] == [0.0, 0.0, 0.0]
    assert set(extras) == {"forecast_weight", "r_at_sigma", "harmonic_rejected"}


def test_the_true_d_residual_is_the_plants_d_and_its_inner_model_still_records():
    d = make_plant("example1").d
    inner = ARResidual(ARForecaster(N, order=2, window=1.0, sample_period=0.1,
                                    refit_period=0.1, backtest_origins=3))
    residual = TrueDResidual(d, inner)
    assert isinstance(residual, ResidualModel)
    residual.observe(0.0, np.zeros(N), 1.0, 20.0)
    assert inner.forecaster.count == 1
    times = np.array([0.25, 0.75])
    assert np.array_equal(residual.forcing(0.0, times, np.zeros(N)), np.array([d(0.25),
                                                                               d(0.75)]))
    assert np.array_equal(residual.at(0.0, 1.0, np.zeros(N)), np.asarray(d(1.0)))
    assert set(residual.extras(np.zeros(N))) == {"forecast_weight", "r_at_sigma"}


def test_the_settings_pick_the_residual_model():
    s = PredictorSettings()
    assert isinstance(make_residual(s), HoldResidual)
    assert isinstance(make_residual(replace(s, disturbance_model="ar")), ARResidual)
    harmonic = replace(s, disturbance_model="harmonic",
                       harmonic_frequencies=((1.0,), (0.5,), (0.2, 0.1)))
    assert isinstance(make_residual(harmonic), HarmonicResidual)
    true_d = make_residual(harmonic, true_d=make_plant("example1").d)
    assert isinstance(true_d, TrueDResidual) and isinstance(true_d.inner, HarmonicResidual)
