"""The predictor's parts: arrival time, committed input, prediction, least squares, dead-zone."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from dosc_ros.core.arrival import CommittedInput, arrival_rate, arrival_time
from dosc_ros.core.deadzone import DeadZone
from dosc_ros.core.delay import ConstantDelay, DelayLine, SinusoidalDelay
from dosc_ros.core.prediction import (linear_model_matrices, predict_affine_fast,
                                      predict_affine_loop, predict_rk4, prediction_steps)
from dosc_ros.core.rls import StateLinearRLS

# --- arrival time ------------------------------------------------------------------


@pytest.mark.parametrize("tau", [0.0, 0.3, 2.0])
def test_arrival_time_constant_delay_is_t_plus_tau(tau):
    for t in (0.0, 1.234, 17.5):
        assert arrival_time(ConstantDelay(tau), t) == pytest.approx(t + tau, abs=1e-15)
        assert arrival_rate(ConstantDelay(tau), t + tau) == 1.0


def test_arrival_time_sinusoidal_delay_known_answers():
    # Known answers built backwards: pick sigma, then t = sigma - tau(sigma) is the query
    # whose arrival time must be sigma (unique because |dtau/dt| <= 0.5 < 1).
    delay = SinusoidalDelay(0.8, 0.5, 1.0)
    for sigma in np.linspace(0.0, 20.0, 41):
        t = sigma - delay(sigma)
        assert arrival_time(delay, t) == pytest.approx(sigma, abs=1e-10)
        # dsigma/dt = 1 / (1 - tau'(sigma)) with tau' = 0.5 cos sigma.
        assert arrival_rate(delay, sigma) == pytest.approx(1 / (1 - 0.5 * math.cos(sigma)),
                                                           rel=1e-14)


def test_arrival_time_rate_agrees_with_finite_difference():
    # sigma'(t) from the formula equals the numerical derivative of the solver's answer,
    # to the O(h^2) central-difference error (h = 1e-5: ~1e-10, plus 1e-12/h solver noise).
    delay = SinusoidalDelay(1.0, 0.9, 1.0)
    for t in (0.3, 2.0, 5.1):
        h = 1e-5
        numeric = (arrival_time(delay, t + h) - arrival_time(delay, t - h)) / (2 * h)
        assert arrival_rate(delay, arrival_time(delay, t)) == pytest.approx(numeric, rel=1e-6)


def test_arrival_time_refuses_non_finite_time():
    with pytest.raises(ValueError, match="finite"):
        arrival_time(ConstantDelay(1.0), math.nan)


# --- committed input ------------------------------------------------------------------

def test_committed_input_releases_what_the_actuator_releases():
    # Same interpolation rule as the actuator's DelayLine, sample by sample (exact equality
    # up to the last bit is not promised by two interpolation codes: 1e-12).
    delay = SinusoidalDelay(0.8, 0.5, 1.0)
    dt = 0.001
    line, record = DelayLine(delay), CommittedInput(delay, dt)
    rng = np.random.default_rng(3)
    for k in range(6000):
        t = k * dt
        value = float(rng.normal())
        line.record(t, value)
        record.record(t, value)
        assert record.released(t) == pytest.approx(line.release(t), abs=1e-12)


def test_cached_sample_torques_equal_a_fresh_computation():
    # The cache keeps only torques whose release time is not after the newest record;
    # interleaving records and queries (as the controller does) must give exactly the
    # numbers computed from scratch, for a time-varying delay and varying horizons (to
    # round-off: the cache's sample times are m dt, the fresh ones t + j dt, which differ
    # by ~1e-16 s and move an interpolation by ~1e-13 of a unit-size torque step).
    delay = SinusoidalDelay(0.8, 0.5, 1.0)
    dt = 0.001
    record = CommittedInput(delay, dt)
    rng = np.random.default_rng(8)
    for k in range(3000):
        t = k * dt
        count = int(math.ceil((arrival_time(delay, t) - t) / dt))
        cached = record.sample_torques(t, count)
        fresh = record._compute_torques(t + dt * np.arange(count))
        assert np.allclose(cached, fresh, rtol=0, atol=1e-11)
        record.record(t, float(rng.normal()))


def test_step_averages_are_exact_integrals_of_the_held_torque():
    # tau = 0.35 s, dt = 0.01: the torque over [t_m, t_m + dt) is the record at t_m - tau.
    dt, tau = 0.01, 0.35
    record = CommittedInput(ConstantDelay(tau), dt)
    for k in range(200):
        record.record(k * dt, math.sin(0.37 * k))
    t = 199 * dt
    steps = 7
    averages = record.step_averages(t, tau, steps)
    # Brute force: integrate the piecewise-constant torque on a 1000x finer grid.
    fine = np.linspace(t, t + tau, 7 * 5000 + 1)[:-1] + tau / (7 * 5000) / 2
    held = np.array([record.values_at(t + math.floor((s - t) / dt + 1e-9) * dt - tau)
                     for s in fine])
    brute = held.reshape(steps, -1).mean(axis=1)
    # The torque's jumps (every dt = 1000 fine cells) fall on fine-cell edges, so the
    # midpoint sum is exact: agreement to round-off (1e-9).
    assert np.allclose(averages, brute, atol=1e-9)
    # And the integral over the whole horizon is exactly dt * sum of the torques.
    total = dt * record.sample_torques(t, 35).sum()
    assert averages.sum() * tau / steps == pytest.approx(total, abs=1e-12)


# --- prediction --------------------------------------------------------------------

def _chain(n=3):
    rng = np.random.default_rng(11)
    theta = np.zeros((n, n + 1))
    for i in range(n):
        theta[i, :i + 2] = rng.uniform(-1.5, 1.0, i + 2)
    delta = rng.normal(size=n)
    return theta, delta


def test_prediction_matches_exact_solution_of_linear_chain():
    # x' = A x + c + b u e_n with u piecewise constant on the sample grid: the exact
    # solution steps each constant piece with the matrix exponential of [[A, g], [0, 0]].
    theta, delta = _chain()
    A, c = linear_model_matrices(theta, delta)
    b, dt, tau = 1.7, 0.001, 0.8
    record = CommittedInput(ConstantDelay(tau), dt)
    for k in range(3000):
        record.record(k * dt, 2.0 * math.sin(0.003 * k) + math.cos(0.011 * k))
    t = 2999 * dt
    x0 = np.array([0.3, -0.2, 0.1])
    steps = prediction_steps(tau, 0.005)
    h = tau / steps
    predicted = predict_affine_loop(A, c, b, x0, h, record.step_averages(t, tau, steps))

    exact = x0.copy()
    n = 3
    for u in record.sample_torques(t, int(round(tau / dt))):
        block = np.zeros((n + 1, n + 1))
        block[:n, :n] = A
        block[:n, n] = c + b * u * np.eye(n)[-1]
        exact = (expm(block * dt) @ np.append(exact, 1.0))[:n]
    # RK4 local error ~ (h |A|)^5 / 120 per step plus the input-average error within a
    # step (O(h^2 |A| |b u|)); measured ~1e-6 here, bound 1e-5 (a wrong input or a
    # sign error in the chain gives O(0.1)).
    assert np.max(np.abs(predicted - exact)) < 1e-5


def test_prediction_fast_path_equals_the_step_loop():
    # The closed-form composition performs the same affine maps: equal to round-off
    # (relative 1e-10), for a stable and an unstable model, 1 to 400 steps.
    rng = np.random.default_rng(5)
    for scale in (1.0, -1.0):
        theta, delta = _chain()
        theta[:, 1:] *= scale
        A, c = linear_model_matrices(theta, delta)
        for steps in (1, 2, 3, 57, 256, 400):
            u = rng.normal(size=steps) * 5
            x0 = rng.normal(size=3)
            slow = predict_affine_loop(A, c, 1.3, x0, 0.005, u)
            fast = predict_affine_fast(A, c, 1.3, x0, 0.005, u)
            assert np.allclose(fast, slow, rtol=1e-10, atol=1e-10 * np.max(np.abs(slow)))


def test_nonlinear_rk4_equals_affine_loop_on_a_linear_model():
    theta, delta = _chain()
    A, c = linear_model_matrices(theta, delta)
    def model(x):
        return (theta[:, 0] + theta[:, 1:] @ np.asarray(x) + delta).tolist()
    u = np.linspace(-3, 3, 40)
    x0 = np.array([0.5, 0.1, -0.4])
    assert np.allclose(predict_rk4(model, 0.9, x0, 0.004, u),
                       predict_affine_loop(A, c, 0.9, x0, 0.004, u), rtol=1e-12, atol=1e-12)


def test_prediction_steps_respect_max_step():
    assert prediction_steps(0.0, 0.005) == 0
    assert prediction_steps(2.0, 0.005) == 400
    assert prediction_steps(1.3001, 0.005) == 261
    assert 1.3001 / prediction_steps(1.3001, 0.005) <= 0.005


# --- least squares ---------------------------------------------------------------------

def test_rls_recovers_known_linear_f():
    # F_i = theta_i . [1, x_1..x_i] exactly, regressors excited by three incommensurate
    # sines: with beta = 0.2 the fit converges exponentially; after 40 s the error is
    # below 1e-3 (a wrong update sign or mask diverges or stalls at O(1)).
    true = np.array([[0.5, -1.0, 0, 0], [-0.3, 2.0, -1.5, 0], [1.0, 0.7, -0.4, -2.0]])
    rls = StateLinearRLS(3, gamma=1.0, forgetting=0.2, initial_covariance=100.0)
    dt = 0.001
    for k in range(40000):
        t = k * dt
        x = np.array([math.sin(1.1 * t), math.cos(2.3 * t), math.sin(3.7 * t + 1)])
        phi = rls.regressors(x)
        rls.advance(phi, np.einsum("ij,ij->i", true, phi), dt)
    assert np.max(np.abs(rls.theta - true)) < 1e-3
    # Padding stays exactly zero: row i never weights x_{i+1}..x_n.
    assert np.all(rls.theta[~rls.mask] == 0)
    assert np.allclose(rls.evaluate([0.1, 0.2, 0.3]),
                       true[:, 0] + true[:, 1:] @ np.array([0.1, 0.2, 0.3]), atol=1e-3)


# --- dead-zone inverse ----------------------------------------------------------------

@pytest.mark.parametrize("m,b_r,b_l", [(2.5, 2.0, -2.0), (1.0, 0.3, -1.7)])
def test_deadzone_inverse_delivers_the_wanted_torque(m, b_r, b_l):
    zone = DeadZone(m, b_r, b_l)
    for u_c in np.linspace(-50, 50, 201):
        assert zone(zone.inverse(float(u_c))) == pytest.approx(u_c, abs=1e-12)
    assert zone.inverse(0.0) == 0.0
