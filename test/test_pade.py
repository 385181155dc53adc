"""The Padé comparator (docs/pade.md): its Padé state, its approximation error, its loop.

The comparator is "a Padé-approximation design of the family the paper compares
against", not the paper's reference [53] itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dosc_ros.core.builders import make_controller_from_params
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.delay import ConstantDelay
from dosc_ros.core.methods import METHODS
from dosc_ros.core.pade import PadeController, pade_gains_from_params, pade_state_step
from dosc_ros.core.parameters import ConfigError, validate
from dosc_ros.core.plants import StrictFeedbackPlant
from dosc_ros.core.simulator import simulate, summarise
from test_controller_gaps import gap_errors


def pade_params(example=1, **overrides):
    return load_suite_params(example_config_path(example), {"method": "pade", **overrides})


def pade_output(u, tau, dt, drive=None):
    """The first-order Padé approximation of ``u(t - tau)`` at the samples: ``x - u`` with
    ``x' = -(2/tau) x + (4/tau) u``, the state driven by ``drive`` (default ``u``) held over
    each step (exact per step)."""
    x, out = 0.0, []
    for value, held in zip(u, u if drive is None else drive):
        out.append(x - value)
        x = pade_state_step(x, held, tau, dt)
    return np.asarray(out)


# -- the Padé state equations -----------------------------------------------------------
def test_pade_state_step_against_a_hand_computed_step():
    # x' = -(2/tau) x + (4/tau) w from x(0) = 0.3, w = 1.5 held, tau = 0.1, over dt = 0.01:
    # x(dt) = 2 w + exp(-2 dt / tau) (x(0) - 2 w) = 3 - 2.7 exp(-0.2) = 0.78943...
    assert pade_state_step(0.3, 1.5, 0.1, 0.01) == pytest.approx(3 - 2.7 * math.exp(-0.2),
                                                                  rel=1e-15)
    assert 3 - 2.7 * math.exp(-0.2) == pytest.approx(0.789427, abs=1e-6)
    # The same step by a fine RK4 of the state equation itself.
    x, h = 0.3, 1e-5
    rate = lambda v: -(2 / 0.1) * v + (4 / 0.1) * 1.5  # noqa: E731
    for _ in range(1000):
        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        x += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert pade_state_step(0.3, 1.5, 0.1, 0.01) == pytest.approx(x, abs=1e-12)


@pytest.mark.parametrize("tau,dt", [(0.0, 0.001), (-1.0, 0.001), (0.1, 0.0)])
def test_pade_state_step_refuses_a_nonpositive_delay_or_step(tau, dt):
    with pytest.raises(ValueError, match="tau" if tau <= 0 else "dt"):
        pade_state_step(0.0, 1.0, tau, dt)


def test_controller_advances_its_pade_state_exactly_for_the_held_command():
    params = pade_params(**{"tau.offset": 0.5})
    controller = make_controller_from_params(params)
    assert isinstance(controller, PadeController)
    out = controller.update(0.0, [0.5, 0.0, 0.0], 0.001)
    m = params["deadzone.m"]
    # From x_{n+1}(0) = 0 with m v held: x_{n+1}(dt) = 2 m v (1 - exp(-2 dt / tau)).
    assert controller.x_pade == pytest.approx(2 * m * out.v * (1 - math.exp(-0.004)),
                                              rel=1e-12)
    # The estimate of the delayed input at the first sample is x_{n+1} - m v = -m v.
    assert out.u_delayed == pytest.approx(-m * out.v)
    assert out.extras["tau_pade"] == 0.5 and out.extras["x_pade"] == 0.0


# -- the approximation against the exact delay ------------------------------------------
def test_step_response_is_the_hand_computed_one_and_its_l1_error_is_of_order_tau():
    # A unit step: x_{n+1} - u = 1 - 2 exp(-2 t / tau); it starts at -1 (the approximant's
    # zero at s = +2/tau). Against the exact delayed step H(t - tau) the pointwise error is
    # O(1) near t = tau for every tau (no rational function reproduces the jump), and its
    # integral is of order tau: int |1 - 2 e^{-2t/tau} - H(t - tau)| dt
    # = tau (1 - ln 2 + 2 e^{-2}) = 0.5773 tau (by hand, splitting at t = tau ln2 / 2).
    dt = 1e-5
    errors = {}
    for tau in (0.02, 0.04):
        t = np.arange(0.0, 20 * tau, dt)
        y = pade_output(np.ones_like(t), tau, dt)
        assert np.max(np.abs(y - (1 - 2 * np.exp(-2 * t / tau)))) < 1e-12
        exact = (t >= tau).astype(float)
        errors[tau] = np.sum(np.abs(y - exact)) * dt
        assert np.max(np.abs(y - exact)) > 0.7          # O(1) pointwise, whatever tau
        assert errors[tau] == pytest.approx(tau * (1 - math.log(2) + 2 * math.exp(-2)),
                                            rel=2e-3)
    assert errors[0.04] / errors[0.02] == pytest.approx(2.0, rel=2e-3)


def test_smooth_input_error_is_tau_cubed_over_twelve_times_u_triple_dot():
    # R(s) - e^{-tau s} = -(tau s)^3 / 12 + (tau s)^4 / 12 + ...: for a smooth input the
    # error is -(tau^3 / 12) u''' + O(tau^4), so for sin(w t) its steady amplitude is
    # |R(jw) - e^{-jw tau}| ~ (w tau)^3 / 12, and halving tau divides it by 8.
    w, dt = 5.0, 1e-5
    amplitudes = {}
    for tau in (0.02, 0.04):
        t = np.arange(0.0, 3.0, dt)
        # The state is driven by the input at each step's midpoint (second order in dt).
        y = pade_output(np.sin(w * t), tau, dt, drive=np.sin(w * (t + dt / 2)))
        error = y - np.sin(w * (t - tau))
        settled = t > 1.0                      # the approximant's own transient has died
        amplitudes[tau] = np.max(np.abs(error[settled]))
        s = 1j * w
        exact = abs((1 - tau * s / 2) / (1 + tau * s / 2) - np.exp(-tau * s))
        assert amplitudes[tau] == pytest.approx(exact, rel=0.02)
        assert amplitudes[tau] == pytest.approx((w * tau) ** 3 / 12, rel=0.12)
    assert amplitudes[0.04] / amplitudes[0.02] == pytest.approx(8.0, rel=0.12)


# -- the closed loop ---------------------------------------------------------------------
@pytest.mark.parametrize("form", ["direct", "half"])
def test_design_tracks_its_own_model_where_its_linear_analysis_is_stable(form):
    # The design's premise: a plant whose delayed input IS the Padé approximant (here a
    # triple integrator driven by x_s - D(v), x_s the same Padé state equation). With the
    # paper's printed gains the linearised loop is stable for tau < 0.0069 s (direct) and
    # 0.0095 s (half) (docs/pade.md); at tau = 0.003 s and dt = 0.1 ms the output must
    # follow y_d to within a fiftieth of its amplitude (the direct form's last step is
    # lightly damped there: its error is about 3e-3, the half form's below 1e-3).
    params = pade_params(**{"tau.offset": 0.003, "dt": 1e-4, "duration": 3.0,
                            "pade.form": form})
    controller = make_controller_from_params(params)
    plant = StrictFeedbackPlant(f=lambda x: [0.0, 0.0, 0.0], d=None, b=1.0, x0=(0.5, 0, 0))
    x, x_s, dt = [0.5, 0.0, 0.0], 0.0, 1e-4
    errors = []
    for k in range(30000):
        t = k * dt
        out = controller.command(t, x)
        u = x_s - out.v                          # deadzone.m = 1, as the design's m v
        x_s = pade_state_step(x_s, out.v, 0.003, dt)
        controller.advance(dt)
        x = plant.step(t, x, u, dt)
        errors.append(x[0] - controller.reference((k + 1) * dt))
    assert max(abs(e) for e in errors[-10000:]) < 0.01


def test_printed_gains_at_tau_002_diverge_on_example_1():
    # The measured outcome with the gains the paper prints for [53] (and k_last = k_n,
    # beta_last = beta_2), in either form: the loop's bandwidth is beyond the approximant's
    # zero 2/tau (its linearisation is unstable for tau > 0.0069 s, direct, 0.0095 s, half).
    for form in ("direct", "half"):
        result = simulate(pade_params(**{"tau.offset": 0.02, "duration": 2.0,
                                         "pade.form": form}))
        assert not result.finished
        assert 0.05 < result.diverged_at < 0.5


@pytest.mark.parametrize("example", [1, 2])
def test_design_tracks_at_tau_002_with_gains_below_the_approximant_zero(example):
    # Closed-loop tracking at tau = 0.02 s: the design in its half form (which accounts for
    # the gain 1/2 the approximant gives x_{n+1}), with gains whose loop stays below
    # 2/tau = 100 rad/s (k_i = 2, filters 0.05 s; linearised loop stable to tau = 0.2 s).
    # Not the comparator's gains (those diverge, above): this checks the design itself
    # tracks where its analysis says it can. (The direct form with these gains does not:
    # docs/pade.md.)
    params = pade_params(example, **{"tau.offset": 0.02, "tau.amplitude": 0.0,
                                     "pade.form": "half",
                                     "pade.k": [2.0, 2.0, 2.0], "pade.k_last": 2.0,
                                     "pade.beta": [0.05, 0.05], "pade.beta_last": 0.05})
    result = simulate(params)
    summary = summarise(result, params)
    assert result.finished, result.diagnosis
    assert summary["rms_error_last10s"] <= 0.05


# -- parameters and options -----------------------------------------------------------
def test_registered_as_an_admissible_method_needing_a_positive_delay():
    method = METHODS["pade"]
    assert not method.oracle and method.needs_positive_delay
    assert "family the paper compares against" in method.description
    assert "not [53] itself" in method.description


@pytest.mark.parametrize("name,value,match", [
    ("pade.k", [20.0, 30.0], "pade.k: must have 3 entries"),
    ("pade.beta", [0.01, 0.01, 0.01], "pade.beta: must have 2 entries"),
    ("pade.c", [8.0, -1.0, 15.0], "pade.c: every entry must be > 0"),
    ("pade.k_last", 0.0, "pade.k_last: must be > 0"),
    ("pade.beta_last", float("nan"), "pade.beta_last: must be finite"),
    ("pade.form", "exact", "pade.form: unknown option"),
    ("tau.offset", 0.0, "tau.offset: method pade needs tau"),
])
def test_invalid_pade_parameters_are_refused_naming_the_parameter(name, value, match):
    with pytest.raises(ConfigError, match=match):
        pade_params(**{name: value})


def test_core_refuses_bad_gains_with_the_parameter_named():
    gains = pade_gains_from_params(pade_params())
    from dataclasses import replace
    with pytest.raises(ValueError, match="pade.l: must have 3 entries"):
        PadeController(replace(gains, l=(1.0, 2.0)), ConstantDelay(1.0), None)
    with pytest.raises(ValueError, match="pade.Lambda: every entry must be finite and > 0"):
        PadeController(replace(gains, Lambda=(0.01, 0.0, 0.01)), ConstantDelay(1.0), None)
    with pytest.raises(ValueError, match="pade.form"):
        PadeController(replace(gains, form="exact"), ConstantDelay(1.0), None)
    with pytest.raises(ValueError, match=r"pade.k_last: must be finite and > 0, got -1.0$"):
        PadeController(replace(gains, k_last=-1.0), ConstantDelay(1.0), None)


def test_live_gain_change_keeps_states_and_changes_the_next_command():
    params = pade_params(**{"tau.offset": 1.0})
    a, b = make_controller_from_params(params), make_controller_from_params(params)
    x = [0.5, 0.0, 0.0]
    a.update(0.0, x, 0.001)
    b.update(0.0, x, 0.001)
    b.set_parameters(validate({**params, "pade.k_last": 10.0}))
    assert b.x_pade == a.x_pade
    assert a.command(0.001, x).v != b.command(0.001, x).v
    with pytest.raises(ValueError, match="cannot change while running"):
        b.set_parameters(validate({**params, "rbf.width": 2.0}))
    with pytest.raises(ValueError, match="pade.form: cannot change while running"):
        b.set_parameters(validate({**params, "pade.form": "half"}))


def test_the_two_forms_differ_only_in_how_step_n_takes_the_pade_state():
    half = make_controller_from_params(pade_params(**{"pade.form": "half"}))
    direct = make_controller_from_params(pade_params(**{"pade.form": "direct"}))
    x = [0.5, 0.1, -0.2]
    out_h, out_d = half.command(0.0, x), direct.command(0.0, x)
    assert out_h.alpha == out_d.alpha and out_h.extras["alpha_last"] == \
        out_d.extras["alpha_last"]
    # omega_{n+1}(0) = 0 = x_{n+1}(0), so z_{n+1} = 0 and
    # m v = (tau/4) (-g z_n + omega_{n+1}') with omega_{n+1}' = alpha_n / (g eps_{n+1}).
    tau, eps, z_n = 1.0, 0.01, x[2]          # omega_n(0) = 0: z_n = x_n
    for out, g in ((out_h, 0.5), (out_d, 1.0)):
        assert out.v == pytest.approx(tau / 4 * (-g * z_n + out.extras["alpha_last"]
                                                 / (g * eps)), rel=1e-12)


def test_time_varying_delay_uses_the_current_tau():
    params = pade_params(2)   # Example 2's own tau(t) = 0.8 + 0.5 sin t
    controller = make_controller_from_params(params)
    x = [0.0, 0.0, 0.0]
    for k in range(3):
        out = controller.update(k * 0.5, x, 0.001)
        assert out.extras["tau_pade"] == pytest.approx(0.8 + 0.5 * math.sin(k * 0.5))
    assert controller.state_is_finite()


# -- the linear analysis of docs/pade.md ---------------------------------------------------
@pytest.mark.parametrize("k,k_last,eps,form,limit", [
    ((20, 30, 40), 40, (0.015, 0.01, 0.01), "direct", 0.0069),     # Example 1, printed
    ((20, 30, 40), 40, (0.015, 0.01, 0.01), "half", 0.0095),
    ((20, 10, 10), 10, (0.015, 0.01, 0.01), "direct", 0.046),      # Example 2's mapping
    ((20, 10, 10), 10, (0.015, 0.01, 0.01), "half", 0.026),
    ((20, 30, 40), 40, (0.015, 0.01, 0.001), "direct", 0.028),     # beta_last ten times less
    ((20, 10, 10), 10, (0.015, 0.01, 0.001), "direct", 0.067),
    ((2, 2, 2), 2, (0.05, 0.05, 0.05), "half", 0.21),              # the low-gain check
])
def test_linear_stability_limits_quoted_in_the_docs(k, k_last, eps, form, limit):
    from dosc_ros.analysis.pade_linear import spectral_abscissa, stability_limit
    found = stability_limit(k, k_last, eps, form)
    assert found == pytest.approx(limit, rel=0.03)
    assert spectral_abscissa(0.9 * found, k, k_last, eps, form) < 0
    assert spectral_abscissa(1.1 * found, k, k_last, eps, form) > 0


def test_linear_analysis_matrix_is_the_rates_of_the_design():
    # The matrix columns against the design's own numbers: one controller command on the
    # integrator chain (observers and RBF off: l, Lambda tiny, W0 = 0) gives the same m v.
    from dosc_ros.analysis.pade_linear import closed_loop_matrix
    params = pade_params(**{"tau.offset": 0.05, "W0": 0.0, "pade.l": [1e-12] * 3,
                            "reference.amplitudes": [0.0, 0.0]})
    controller = make_controller_from_params(params)
    x = [0.1, -0.2, 0.3]
    out = controller.command(0.0, x)
    a = closed_loop_matrix(0.05, (20, 30, 40), 40, (0.015, 0.01, 0.01), "direct")
    state = np.array(x + [0.0, 0.0, 0.0, 0.0, 0.0])     # x_s = x_p = 0, omega(0) = 0
    rates = a @ state
    # The plant's x_3' is x_s - m v, the Padé states' (4/tau) m v at x_s = x_p = 0.
    assert rates[2] == pytest.approx(-out.v, rel=1e-9)
    assert rates[4] == pytest.approx(4 / 0.05 * out.v, rel=1e-9)


def test_one_period_is_one_step_and_a_gap_is_split_into_sub_steps():
    """advance(dt) with max_step = dt is the unsplit step bit for bit (lock-step); a
    real-time gap of 4 periods in 4 sub-steps is within 1 % of the same in 40, one step
    over it is not (as the paper's controller, test_controller_gaps.py)."""
    params = pade_params(2, **{"dt": 0.01})
    x = [0.3, -0.2, 0.1]
    assert make_controller_from_params(params).max_step == params["dt"]
    sub_steps, one_step = gap_errors(params, x, extra=lambda controller: [controller.x_pade])
    assert sub_steps < 1e-2
    assert one_step > 10 * sub_steps
    outs = []
    for max_step in (0.01, None):
        controller = make_controller_from_params(params)
        controller.max_step = max_step
        for k in range(20):
            controller.command(k * 0.01, x)
            controller.advance(0.01)
        outs.append(controller.command(0.2, x))
    assert outs[0].v == outs[1].v and outs[0].w_norm == outs[1].w_norm
