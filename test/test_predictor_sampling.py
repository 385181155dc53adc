"""The predictor at coarser sample periods: the lumped-term observer's discrete step and
the parameter rules that refuse a sample period its forward-Euler states cannot take."""

import numpy as np
import pytest

from dosc_ros.core.config import config_dir, load_suite_params
from dosc_ros.core.lumped_observer import LumpedObserver
from dosc_ros.core.parameters import ConfigError

CONFIG = config_dir() / "predictor_example2.yaml"


def _observe_chain(dt: float, u: float) -> np.ndarray:
    """The observer on x1' = x2 + F1, x2' = b u + F2 (constant F, u held), sampled exactly.

    Returns ``F_hat - F`` after ``l t = 40`` (the initial error's share ``e^-40``)."""
    F, b = np.array([0.3, -0.7]), 1.5
    observer = LumpedObserver(2, gain=20.0, b=b)
    x = np.array([0.1, -0.2])
    for _ in range(int(round(40.0 / (20.0 * dt)))):
        f_hat = observer.estimate(x)
        observer.advance(x, f_hat, u, dt)
        rate2 = b * u + F[1]
        x = x + dt * np.array([x[1] + F[0], rate2]) + np.array([0.5 * dt * dt * rate2, 0.0])
    return observer.estimate(x) - F


@pytest.mark.parametrize("dt", [0.001, 0.02])
def test_the_observer_takes_no_share_of_the_input_into_the_estimate(dt):
    # x2 moves within each sample by the applied torque. Held at the sample's start, the
    # chain term would leave F_hat_1 off by dt / 2 (b u + F2) = 1.5 at dt = 20 ms, u = 100 (an
    # estimate that echoes the torque); by the trapezoid it is exact for this plant.
    error = _observe_chain(dt, u=100.0)
    assert np.max(np.abs(error)) < 1e-9, error


def test_a_gap_is_completed_by_the_next_measured_state():
    # Three 10 ms steps with x held (a real-time gap), then the measured state: the same
    # estimate as one 30 ms step, so the trapezoid spans the whole gap.
    def run(steps):
        observer = LumpedObserver(2, gain=20.0, b=1.0)
        x0, x1 = np.array([0.1, -0.2]), np.array([0.11, 0.4])
        f_hat = observer.estimate(x0)
        for _ in range(steps):
            observer.advance(x0, f_hat, 2.0, 0.03 / steps)
            f_hat = observer.held_estimate(x0)
        return observer.estimate(x1)
    # Sub-steps move F_hat within the gap (a different Euler path), but both complete the
    # chain term by the trapezoid over 30 ms: the same to first order in l dt.
    one, three = run(1), run(3)
    assert np.max(np.abs(one - three)) < 0.5 * np.max(np.abs(one))
    observer = LumpedObserver(2, gain=20.0, b=1.0)
    observer.estimate(np.array([0.0, 0.0]))
    observer.advance(np.array([0.0, 0.0]), np.zeros(2), 0.0, 0.01)
    observer.advance(np.array([0.0, 0.0]), np.zeros(2), 0.0, 0.02)
    assert observer.pending[0] == pytest.approx(0.03)
    observer.estimate(np.array([0.0, 1.0]))
    assert observer.xi[0] == pytest.approx(0.5 * 0.03 * 1.0) and observer.pending is None


@pytest.mark.parametrize("override, name, words", [
    ({"dt": 0.015}, "predictor.rls_initial_covariance", "take rls_initial_covariance < 66.7"),
    ({"dt": 0.03, "predictor.rls_initial_covariance": 10.0}, "predictor.ar_sample_period",
     "whole number of samples"),
    ({"dt": 0.2, "predictor.observer_gain": 2.0, "predictor.rls_initial_covariance": 1.0},
     "predictor.ar_sample_period", "whole number of samples"),
    ({"dt": 0.015, "method": "predictor-true-f"}, "predictor.ar_sample_period", None),
])
def test_a_sample_period_the_predictor_cannot_take_is_refused_naming_it(override, name, words):
    with pytest.raises(ConfigError) as info:
        load_suite_params(CONFIG, override)
    assert info.value.name == name
    if words:
        assert words in str(info.value)


def test_the_rules_accept_what_the_steps_can_take_and_leave_other_methods_alone():
    # dt gamma g0 = 1 < 1 + dt beta at 10 ms and, with gamma = 0.5, at 20 ms (whole numbers
    # of 0.1 s samples); the predictor's rules do not concern the paper's method.
    assert load_suite_params(CONFIG, {"dt": 0.01})["dt"] == 0.01
    assert load_suite_params(CONFIG, {"dt": 0.02, "predictor.rls_gamma": 0.5})["dt"] == 0.02
    assert load_suite_params(CONFIG, {"dt": 0.03, "method": "paper"})["dt"] == 0.03


def _chain_observer_after(seconds: float, gains, switch: float, dt: float = 1e-3):
    """``F_hat - F`` on the chain of :func:`_observe_chain` (u = 0), the gain changed from
    ``gains[0]`` to ``gains[1]`` at ``switch`` (s); also the held estimate just before and
    just after the change."""
    F = np.array([0.3, -0.7])
    observer = LumpedObserver(2, gain=gains[0], b=1.0)
    x = np.array([0.1, -0.2])
    around = None
    for k in range(int(round(seconds / dt))):
        f_hat = observer.estimate(x)
        if around is None and k * dt >= switch - 1e-12:
            observer.set_gains(gains[1], 1.0)
            around = (f_hat, observer.held_estimate(x))
        observer.advance(x, f_hat, 0.0, dt)
        x = x + dt * np.array([x[1] + F[0], F[1]]) + np.array([0.5 * dt * dt * F[1], 0.0])
    return observer.estimate(x) - F, around


def test_a_live_gain_change_keeps_the_estimate_and_converges_at_the_new_gain():
    # F_hat = l (x - xi) would double with l; xi is rescaled about the measured state.
    error, (before, after) = _chain_observer_after(0.07, (20.0, 200.0), switch=0.05)
    assert np.max(np.abs(after - before)) < 1e-12, (before, after)
    assert np.max(np.abs(before - np.array([0.3, -0.7]))) > 0.2   # e^-1 of the step is left
    # 20 ms at l = 200 leaves e^-4 of that, where l = 20 would leave e^-0.4.
    slow, _ = _chain_observer_after(0.07, (20.0, 20.0), switch=0.05)
    assert np.max(np.abs(error)) < 0.05 * np.max(np.abs(slow)), (error, slow)


def test_a_live_observer_gain_change_of_the_predictor_keeps_its_estimate():
    from dosc_ros.core.builders import make_controller_from_params
    params = load_suite_params(CONFIG, {})
    controller = make_controller_from_params(params)
    for k in range(200):
        t = k * 1e-3
        x = [0.1 * np.sin(t), 0.1 * np.cos(t), 0.2 * t]
        controller.command(t, x)
        controller.advance(1e-3)
    before = controller.observer.held_estimate(np.array(x))
    controller.set_parameters({**params, "predictor.observer_gain": 40.0})
    assert controller.observer.gain == 40.0
    after = controller.observer.held_estimate(np.array(x))
    assert np.max(np.abs(after - before)) < 1e-12, (before, after)
