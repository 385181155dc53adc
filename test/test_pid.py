"""The PID baseline: control_toolbox's discrete law against hand-computed values."""

from __future__ import annotations

import math

import pytest

from dosc_ros.core.config import load_suite_params
from dosc_ros.core.config import example_config_path
from dosc_ros.core.parameters import ConfigError, validate
from dosc_ros.core.pid import PidController, PidGains, PidState, pid_step
from dosc_ros.core.simulator import simulate, summarise


def run(gains, errors, dt=0.1):
    state, out = PidState(), []
    for e in errors:
        u, state, terms = pid_step(gains, state, e, dt)
        out.append((u, state, terms))
    return out


def test_p_i_d_terms_by_hand():
    # p = 2, i = 3, d = 0.5, dt = 0.1, errors 1, 2, 0.5.
    # k0: de = (1 - 0)/0.1 = 10; u = 2*1 + 0 + 0.5*10 = 7;  I = 0.1*3*1 = 0.3
    # k1: de = (2 - 1)/0.1 = 10; u = 4 + 0.3 + 5 = 9.3;     I = 0.3 + 0.6 = 0.9
    # k2: de = (0.5 - 2)/0.1 = -15; u = 1 + 0.9 - 7.5 = -5.6; I = 0.9 + 0.15 = 1.05
    out = run(PidGains(p=2.0, i=3.0, d=0.5), [1.0, 2.0, 0.5])
    assert [u for u, _, _ in out] == pytest.approx([7.0, 9.3, -5.6], abs=1e-12)
    assert [s.i_term for _, s, _ in out] == pytest.approx([0.3, 0.9, 1.05], abs=1e-12)


def test_integral_clamp():
    # i = 10, dt = 0.1, e = 1: I would be 1, 2, 3; clamped at 1.5.
    out = run(PidGains(p=0.0, i=10.0, i_min=-1.5, i_max=1.5), [1.0, 1.0, 1.0])
    assert [s.i_term for _, s, _ in out] == pytest.approx([1.0, 1.5, 1.5])
    assert [u for u, _, _ in out] == pytest.approx([0.0, 1.0, 1.5])


def test_back_calculation_by_hand():
    # p = 1, i = 2, d = 0: T_t = p / i = 0.5; u clamped to [-1, 1]; dt = 0.1, e = 3.
    # k0: u_unsat = 3, u = 1; I = 0.1 * (2*3 + (1 - 3)/0.5) = 0.1 * 2 = 0.2
    # k1: u_unsat = 3.2, u = 1; I = 0.2 + 0.1 * (6 + (1 - 3.2)/0.5) = 0.2 + 0.16 = 0.36
    gains = PidGains(p=1.0, i=2.0, u_min=-1.0, u_max=1.0, antiwindup="back_calculation")
    assert gains.effective_tracking_time_constant == 0.5
    out = run(gains, [3.0, 3.0])
    assert [u for u, _, _ in out] == [1.0, 1.0]
    assert [s.i_term for _, s, _ in out] == pytest.approx([0.2, 0.36])
    # With d != 0 the default is sqrt(d / i).
    assert PidGains(p=1.0, i=2.0, d=8.0, antiwindup="back_calculation") \
        .effective_tracking_time_constant == 2.0


def test_conditional_integration_freezes_while_saturated_the_same_way():
    gains = PidGains(p=1.0, i=2.0, u_min=-1.0, u_max=1.0, antiwindup="conditional_integration")
    # e = 3: saturated and e * u_unsat > 0: no integration. e = -3 next: u_unsat = -3,
    # saturated, e * u_unsat = 9 > 0: frozen too. e = 0.5: not saturated: I = 0.1.
    out = run(gains, [3.0, -3.0, 0.5])
    assert [s.i_term for _, s, _ in out] == [0.0, 0.0, pytest.approx(0.1)]


def test_error_deadband_stops_integration():
    out = run(PidGains(p=0.0, i=1.0, error_deadband=0.2), [0.1, 0.3])
    assert [s.i_term for _, s, _ in out] == pytest.approx([0.0, 0.03])


def test_derivative_on_the_filtered_error_and_feedforward():
    # a = 0.5: ef = 0.5, then 0.5*1 + 0.5*0.5 = 0.75; de = 5, then 2.5; d = 1, dt = 0.1.
    gains = PidGains(p=0.0, d=1.0, derivative_filter=0.5, feedforward=2.0)
    state = PidState()
    u0, state, t0 = pid_step(gains, state, 1.0, 0.1, yd_dot=0.25)
    u1, state, t1 = pid_step(gains, state, 1.0, 0.1, yd_dot=-1.0)
    assert (t0["error_filtered"], t1["error_filtered"]) == (0.5, 0.75)
    assert u0 == pytest.approx(5.0 + 0.5) and u1 == pytest.approx(2.5 - 2.0)


def test_bad_gains_are_refused_naming_the_parameter():
    with pytest.raises(ValueError, match="pid.antiwindup"):
        PidGains(p=1.0, antiwindup="windy")
    with pytest.raises(ValueError, match="i_min <= 0 <= i_max"):
        PidGains(p=1.0, i_min=0.5)
    with pytest.raises(ValueError, match="derivative_filter"):
        PidGains(p=1.0, derivative_filter=0.0)
    with pytest.raises(ValueError, match="dt must be > 0"):
        pid_step(PidGains(p=1.0), PidState(), 1.0, 0.0)


def test_schema_rules():
    base = load_suite_params(example_config_path(1), {"method": "pid"})
    for name, value, match in (("pid.i_min", 1.0, "pid.i_min"),
                               ("pid.u_max", -2e300, "pid.u_max"),
                               ("pid.derivative_filter", 1.5, "pid.derivative_filter"),
                               ("pid.antiwindup", "x", "pid.antiwindup")):
        with pytest.raises(ConfigError, match=name if match is None else match):
            validate({**base, name: value})
    with pytest.raises(ConfigError, match="pid.tracking_time_constant"):
        validate({**base, "pid.antiwindup": "back_calculation", "pid.i": 1.0, "pid.p": 0.0})


class _Reference:
    def __call__(self, t):
        return math.sin(t)

    def derivative(self, t):
        return math.cos(t)


def test_controller_commits_states_only_on_advance_and_uses_the_sample_spacing():
    pid = PidController(PidGains(p=1.0, i=1.0, d=0.1), _Reference(), n=2, period=0.01)
    first = pid.command(0.0, [0.5, 0.0]).v        # e = -0.5, dt_0 = the period
    assert first == pytest.approx(-0.5 + 0.1 * (-0.5 / 0.01))
    assert pid.command(0.0, [0.5, 0.0]).v == first   # nothing committed yet
    pid.advance(0.01)
    assert pid.pid_state.i_term == pytest.approx(-0.005)
    out = pid.command(0.03, [0.5, 0.0])           # 30 ms later: dt = 0.03
    e = math.sin(0.03) - 0.5
    assert out.v == pytest.approx(e - 0.005 + 0.1 * (e + 0.5) / 0.03)
    assert out.z[0] == pytest.approx(-e) and out.u_delayed == 0.0


def test_pid_method_runs_example1_through_the_actuator():
    params = load_suite_params(example_config_path(1), {
        "method": "pid", "duration": 12.0, "tau.offset": 0.1, "pid.p": 20.0, "pid.i": 5.0,
        "pid.d": 5.0})
    result = simulate(params)
    summary = summarise(result, params)
    assert summary["steps"] == result.steps > 0
    # The same parameters give the same numbers (a deterministic law).
    assert summarise(simulate(params), params)["rms_error"] == summary["rms_error"]
