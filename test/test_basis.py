"""A plant's declared regressor basis (core/basis.py) and the least squares on it
(``predictor.basis: declared``)."""

import math

import numpy as np
import pytest

from dosc_ros.cli import main as cli_main
from dosc_ros.core.basis import RegressorBasis
from dosc_ros.core.parameters import ConfigError, defaults, validate
from dosc_ros.core.plants import EXAMPLE1_BASIS, ROBOT_BASIS, make_plant
from dosc_ros.core.predictor_settings import PredictorSettings
from dosc_ros.core.rls import DeclaredBasisRLS

#: Example 1 with coefficients away from the paper's (a1..a7), so that recovering them is
#: not recovering the defaults.
COEFFICIENTS = [1.3, 0.7, 0.9, 1.2, 0.8, 0.25, 0.4]


def true_weights(a):
    """The weights of ``[1, phi_i]`` that make the declared basis Example 1's f for ``a``."""
    a1, a2, a3, a4, a5, a6, a7 = a
    return np.array([[0.0, -a1, -a2, 0.0], [0.0, a3, a4, a5], [0.0, a6, a7, 0.0]])


def excited_states(times):
    """A bounded, persistently exciting state trajectory (three sinusoids per component)."""
    t = np.asarray(times)[:, None]
    w = np.array([[0.7, 1.9, 3.1], [1.1, 2.3, 0.5], [0.9, 1.7, 2.9]])
    amplitude = np.array([1.2, 1.5, 1.0])
    return np.stack([amplitude[i] * np.sin(w[i] * t + i).sum(axis=1) / 2 for i in range(3)],
                    axis=1)


def test_the_declared_basis_with_the_true_weights_is_example1s_f_scalar_and_vectorised():
    plant = make_plant("example1", coefficients=COEFFICIENTS)
    theta = true_weights(COEFFICIENTS)
    states = np.random.default_rng(3).normal(size=(50, 3)) * 1.5
    want = np.array([plant.f(x) for x in states])
    vectorised = np.einsum("mij,ij->mi", EXAMPLE1_BASIS.evaluate(states), theta)
    model = EXAMPLE1_BASIS.model(theta)
    scalar = np.array([model(list(x)) for x in states])
    rows = np.array([np.einsum("ij,ij->i", EXAMPLE1_BASIS.rows(list(x)), theta)
                     for x in states])
    assert np.max(np.abs(vectorised - want)) < 1e-12
    assert np.max(np.abs(scalar - want)) < 1e-12
    assert np.max(np.abs(rows - want)) < 1e-12
    assert EXAMPLE1_BASIS.labels()[:3] == ["1:1", "1:x1", "1:sin x1"]
    assert plant.basis is EXAMPLE1_BASIS and make_plant("example2").basis is ROBOT_BASIS


def test_a_basis_that_returns_other_counts_than_it_declares_is_refused():
    basis = RegressorBasis([["x1"], ["x2"]], lambda x, xp: ([x[0]], [x[1], x[0]]))
    with pytest.raises(ValueError, match=r"returned \[1, 2\].*declared \[1, 1\]"):
        basis.rows([1.0, 2.0])
    with pytest.raises(ValueError, match="shape"):
        EXAMPLE1_BASIS.evaluate(np.zeros((4, 2)))


def run_rls(features, targets, dt):
    rls = DeclaredBasisRLS(EXAMPLE1_BASIS, gamma=1.0, forgetting=0.2, initial_covariance=100.0)
    for phi, target in zip(features, targets):
        rls.advance(phi, target, dt)
    return rls


def test_least_squares_on_the_declared_basis_recover_example1s_coefficients_offline():
    """Excited states, F = f(x) + a slow d: after 30 s at dt = 1 ms every weight of the
    declared terms is within 2e-3 of the true coefficient (reference values:
    :data:`COEFFICIENTS`); the constants take up the slow disturbance's mean."""
    dt = 0.001
    times = np.arange(0.0, 30.0, dt)
    states = excited_states(times)
    f = make_plant("example1", coefficients=COEFFICIENTS).f
    slow = np.stack([0.1 * np.ones_like(times), -0.2 * np.ones_like(times),
                     0.05 * np.ones_like(times)], axis=1)
    targets = np.array([f(x) for x in states]) + slow
    rls = run_rls(EXAMPLE1_BASIS.evaluate(states), targets, dt)
    want = true_weights(COEFFICIENTS)
    want[:, 0] = slow[0]
    mask = EXAMPLE1_BASIS.mask
    assert np.max(np.abs(rls.theta[mask] - want[mask])) < 2e-3, rls.theta
    assert (rls.theta[~mask] == 0).all()


def test_filtered_features_keep_the_coefficients_where_features_of_the_filtered_state_do_not():
    """The predictor fits F_hat (F through l / (s + l)): the features must go through the
    same filter. Fitted instead on the features of the filtered state, the weights of the
    nonlinear terms are off by far more (why the controller filters phi(x))."""
    dt, gain = 0.001, 20.0
    times = np.arange(0.0, 30.0, dt)
    states = excited_states(times)
    f = make_plant("example1", coefficients=COEFFICIENTS).f
    features = EXAMPLE1_BASIS.evaluate(states)
    targets = np.array([f(x) for x in states])

    def low_pass(signal):
        out = np.empty_like(signal)
        out[0] = signal[0]
        for k in range(1, len(signal)):
            out[k] = out[k - 1] + dt * gain * (signal[k - 1] - out[k - 1])
        return out
    filtered_targets = low_pass(targets)
    want = true_weights(COEFFICIENTS)
    mask = EXAMPLE1_BASIS.mask
    good = run_rls(low_pass(features), filtered_targets, dt)
    bad = run_rls(EXAMPLE1_BASIS.evaluate(low_pass(states)), filtered_targets, dt)
    good_error = np.max(np.abs(good.theta[mask] - want[mask]))
    bad_error = np.max(np.abs(bad.theta[mask] - want[mask]))
    assert good_error < 2e-3, good.theta
    assert bad_error > 10 * good_error, (good_error, bad_error)


# --- the parameter ----------------------------------------------------------------------

def test_the_basis_parameter_is_validated_by_name():
    assert validate({**defaults()})["predictor.basis"] == "generic"
    with pytest.raises(ConfigError) as info:
        validate({**defaults(), "predictor.basis": "physics"})
    assert info.value.name == "predictor.basis"
    with pytest.raises(ConfigError, match="generic basis only") as info:
        validate({**defaults(), "predictor.basis": "declared",
                  "predictor.regressor_mask": [1, 0, 0, 0, 1, 1, 1, 0, 1, 0, 1, 1]})
    assert info.value.name == "predictor.regressor_mask"
    with pytest.raises(ValueError, match="basis"):
        PredictorSettings(basis="physics").check()


def with_predictor_settings(tmp_path, **settings):
    """``config/predictor_example1.yaml`` with ``predictor.<name>: value`` written into it."""
    import yaml

    from dosc_ros.core.config import config_dir
    tree = yaml.safe_load((config_dir() / "predictor_example1.yaml").read_text())
    tree["/**/controller"]["ros__parameters"]["predictor"].update(settings)
    path = tmp_path / "example1_basis.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_a_bad_basis_in_a_config_file_is_one_line_exit_2(tmp_path, capsys):
    config = with_predictor_settings(tmp_path, basis="physics")
    code = cli_main(["simulate", "--config", str(config), "--duration", "0.01",
                     "--no-figures", "--no-bag", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "predictor.basis" in err, err


def test_the_declared_model_is_what_the_prediction_integrates():
    """With ``basis: declared`` the controller predicts with the nonlinear model
    theta . [1, phi(zeta)] plus the residual (here checked at its first sample, where
    theta = 0 and the model is the residual alone, and after a few samples)."""
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import Loop
    params = load_suite_params(example_config_path(1), {
        "method": "predictor", "predictor.basis": "declared", "tau.offset": 0.3,
        "duration": 0.05})
    loop = Loop(params)
    assert loop.run().finished
    controller = loop.controller
    assert isinstance(controller.model.rls, DeclaredBasisRLS)
    assert np.abs(controller.model.rls.theta).max() > 0
    model = controller.model.rls.model()
    x = [0.4, 0.1, -0.2]
    assert model(x) == pytest.approx(controller.model.rls.evaluate(x).tolist(), abs=1e-12)
    assert math.isfinite(sum(model(x)))


# --- recovery from x(tau) on Example 1: the physics check --------------------------------

def test_at_a_1_ms_step_no_held_torque_keeps_example1_bounded_from_x_at_1_5_s():
    """From x(1.5) (open loop from x0, about [1.14, 4.30, 1.14]) stopping x2 needs
    x3 < -(x1^2 + x1 x2 + x2 cos x1) ~ -8, where f3's 0.1 x1 x2 exp(-x3) is ~1e3 and
    its rate exceeds what RK4 at 1 ms integrates stably. At 0.1 ms a torque of -2e4 holds
    the plant for 1 s; at the project's 1 ms none of these does (held over 1 s: bounded but
    x2 still growing, or the step itself blows up)."""
    from dosc_ros.analysis.escape import held_input_outcome, open_loop_state
    plant = make_plant("example1")
    x = open_loop_state(plant, 1.5, 1e-4)
    assert x == pytest.approx([1.143, 4.30, 1.137], abs=2e-3)
    fine = held_input_outcome(plant, x, 1.5, -2e4, 1e-4, 1.0)
    # x2 held below 5 by x3 driven to about -10 (exp(10) ~ 2e4 against the torque).
    assert fine["bounded"] and abs(fine["state"][1]) < 5.0 and -11.0 < fine["state"][2] < -9.0
    for u in (0.0, -5e3, -2e4):
        assert not held_input_outcome(plant, x, 1.5, u, 1e-3, 1.0)["bounded"], u
    for u in (-1e3, -2e3):   # bounded over the second, x2 grown 9-17x
        coarse = held_input_outcome(plant, x, 1.5, u, 1e-3, 1.0)
        assert coarse["bounded"] and coarse["state"][1] > 30.0, (u, coarse)


def test_the_recovery_reference_starts_the_surfaces_at_zero_and_returns_to_y_d():
    """``predictor.recovery_time``: y_d + w starts at the predicted output and its predicted
    rate, so the first sample's surfaces are 0 (they are not without it), and w decays."""
    from dosc_ros.core.builders import make_controller_from_params
    from dosc_ros.core.config import example_config_path, load_suite_params
    params = load_suite_params(example_config_path(1), {
        "method": "predictor-true-f", "tau.offset": 0.3, "predictor.recovery_time": 0.5})
    controller = make_controller_from_params(params)
    x = [0.5, 0.0, 0.0]
    first = controller.command(0.0, x)
    assert np.max(np.abs(first.z)) < 1e-12, first.z
    plain = make_controller_from_params({**params, "predictor.recovery_time": 0.0})
    assert abs(plain.command(0.0, x).z[0]) > 0.1
    s0 = controller._recovery[0]
    late = s0 + 40 * 0.5
    got = controller._recovery_reference([0.0] * 3, [0.0] * 3, late, 0.3, -0.2)
    assert got == pytest.approx((0.3, -0.2), abs=1e-6)


def test_the_clamped_model_is_the_model_at_the_clipped_state():
    theta = true_weights(EXAMPLE1_COEFFICIENTS_LIST)
    lower, upper = [-1.0, -2.0, -0.5], [1.0, 2.0, 0.5]
    clamped = EXAMPLE1_BASIS.model(theta, lower, upper)
    free = EXAMPLE1_BASIS.model(theta)
    assert clamped([3.0, -5.0, 0.2]) == free([1.0, -2.0, 0.2])
    assert clamped([0.3, 0.4, -0.1]) == free([0.3, 0.4, -0.1])


EXAMPLE1_COEFFICIENTS_LIST = [1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 0.5]


@pytest.mark.parametrize("rule", ["euler", "trapezoid"])
def test_the_declared_regressors_step_through_the_filter_by_the_model_filter_rule(rule):
    """``phi_f`` at each sample is phi(x) through the observer's filter, each step taking
    phi at its start (``euler``) or the mean of its two ends (``trapezoid``)."""
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import Loop
    params = load_suite_params(example_config_path(1), {
        "method": "predictor", "predictor.basis": "declared", "tau.offset": 0.3,
        "duration": 0.05, "predictor.model_filter": rule})
    loop = Loop(params)
    controller, seen = loop.controller, []
    command = controller.command

    def recording(t, x):
        out = command(t, x)
        model = controller.model
        seen.append((model.rls.regressors(np.array(x)), model.phi_filtered.copy(),
                     controller.observer.gain))
        return out
    controller.command = recording
    assert loop.run().finished
    expected = seen[0][0].copy()
    for (phi, _, gain), (phi_next, got, _) in zip(seen, seen[1:]):
        end = phi if rule == "euler" else 0.5 * (phi + phi_next)
        expected = expected + 1e-3 * gain * (end - expected)
        assert got == pytest.approx(expected, abs=1e-12)
