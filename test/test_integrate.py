"""The one integrator (core/integrate.py): tableaux, RK steps, ROS2, against exact solutions."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from dosc_ros.core.integrate import (EULER, HEUN, RK4, RK4_TERMWISE, ROS2_GAMMA, ButcherTableau,
                                     equal_steps, lu_factor, lu_solve, rk_step, rosenbrock_step)

#: A damped oscillator, x' = A x: its exact flow is expm(A t).
A = np.array([[0.0, 1.0], [-4.0, -0.3]])
X0 = [1.0, -0.5]


def _linear(t, x):
    return (A @ np.asarray(x)).tolist()


def _global_error(step, h, horizon=2.0):
    x, t = list(X0), 0.0
    for _ in range(int(round(horizon / h))):
        x = step(t, x, h)
        t += h
    return float(np.max(np.abs(np.asarray(x) - expm(A * horizon) @ X0)))


def _observed_order(step, h=0.04):
    return math.log2(_global_error(step, h) / _global_error(step, h / 2))


@pytest.mark.parametrize("tableau", [RK4, RK4_TERMWISE, EULER, HEUN], ids=lambda t: t.name)
def test_tableaux_satisfy_their_order_conditions(tableau):
    residuals = tableau.order_conditions()
    assert set(residuals) == {"row sums"} | {f"order {p}" for p in range(1, tableau.order + 1)}
    assert max(residuals.values()) < 1e-15


def test_rk4_weights_are_the_classical_ones():
    assert RK4.weights == pytest.approx((1 / 6, 1 / 3, 1 / 3, 1 / 6), rel=1e-15)
    assert RK4.stages == 4 and RK4.order == 4
    assert RK4_TERMWISE.weights == RK4.weights and RK4_TERMWISE.groups is None


@pytest.mark.parametrize("tableau, order", [(RK4, 4), (RK4_TERMWISE, 4), (HEUN, 2), (EULER, 1)],
                         ids=lambda v: getattr(v, "name", str(v)))
def test_global_error_has_the_tableau_order_on_a_linear_ode(tableau, order):
    observed = _observed_order(lambda t, x, h: rk_step(_linear, t, x, h, tableau=tableau))
    assert abs(observed - order) < 0.15


def test_rk4_global_error_is_small_at_a_small_step():
    assert _global_error(lambda t, x, h: rk_step(_linear, t, x, h), 1e-3) < 1e-11


def test_rk4_on_a_time_dependent_rate_is_fourth_order():
    # x' = cos t: RK4 is Simpson's rule on the time axis; exact x(T) = sin T.
    def rate(t, x):
        return [math.cos(t)]

    def error(h):
        x, t = [0.0], 0.0
        for _ in range(int(round(3.0 / h))):
            x = rk_step(rate, t, x, h)
            t += h
        return abs(x[0] - math.sin(3.0))
    assert abs(math.log2(error(0.1) / error(0.05)) - 4) < 0.15


def test_rk4_step_has_the_written_summation_orders_bit_for_bit():
    # RK4: x + h/6 (k1 + 2 (k2 + k3) + k4); RK4_TERMWISE: x + h/6 (k1 + 2 k2 + 2 k3 + k4).
    def f(t, x, u):
        return [x[1] * math.sin(t) + 0.3, -x[0] * x[1] + u]
    t, x, h, u = 0.37, [0.123456789, -1.987654321], 0.0123, 0.7
    k1 = f(t, x, u)
    k2 = f(t + h / 2, [a + h / 2 * r for a, r in zip(x, k1)], u)
    k3 = f(t + h / 2, [a + h / 2 * r for a, r in zip(x, k2)], u)
    k4 = f(t + h, [a + h * r for a, r in zip(x, k3)], u)
    grouped = [a + h / 6 * (p + 2 * (q + r) + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]
    termwise = [a + h / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]
    assert rk_step(f, t, x, h, u) == grouped
    assert rk_step(f, t, x, h, u, tableau=RK4_TERMWISE) == termwise


def test_rk_step_passes_args_and_takes_a_tuple_state():
    seen = []

    def f(t, x, u, r):
        seen.append((u, r))
        return [u + r, 0.0]
    assert rk_step(f, 0.0, (1.0, 2.0), 0.5, 2.0, 1.0) == pytest.approx([2.5, 2.0], rel=1e-15)
    assert seen == [(2.0, 1.0)] * 4


@pytest.mark.parametrize("h", [0.0, -0.1, math.nan, math.inf])
def test_steps_refuse_a_step_that_is_not_finite_and_positive(h):
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        rk_step(_linear, 0.0, X0, h)
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        rosenbrock_step(_linear, 0.0, X0, h)


def test_rk_step_refuses_a_rate_of_the_wrong_length():
    with pytest.raises(ValueError, match="f returned 1 rates for a state of 2"):
        rk_step(lambda t, x: [0.0], 0.0, X0, 0.1)


@pytest.mark.parametrize("kwargs, message", [
    (dict(c=(0.0, 1.0), a=((), (1.0,)), b=(1.0,)), "one entry per stage"),
    (dict(c=(0.0, 1.0), a=((), (1.0, 0.0)), b=(1.0, 1.0)), "row a\\[1\\]"),
    (dict(c=(0.5,), a=((),), b=(1.0,)), "c\\[0\\] must be 0"),
    (dict(c=(0.0,), a=((),), b=(math.nan,)), "finite"),
    (dict(c=(0.0,), a=((),), b=(1.0,), denominator=0.0), "denominator must be > 0"),
    (dict(c=(0.0,), a=((),), b=(1.0,), order=0), "order must be an integer >= 1"),
    (dict(c=(0.0, 1.0), a=((), (1.0,)), b=(1.0, 2.0), groups=((0, 1),)), "different weights"),
    (dict(c=(0.0, 1.0), a=((), (1.0,)), b=(1.0, 1.0), groups=((1,), (0,))), "consecutive"),
    (dict(c=(), a=(), b=()), "at least one stage"),
])
def test_a_bad_tableau_is_refused_with_what_is_wrong(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ButcherTableau("bad", **kwargs)


def test_rosenbrock_is_second_order_on_a_linear_ode():
    observed = _observed_order(lambda t, x, h: rosenbrock_step(_linear, t, x, h)[0])
    assert abs(observed - 2) < 0.15


def test_rosenbrock_with_the_exact_jacobian_matches_forward_differences():
    x, h = [0.3, -0.2], 0.01
    given = rosenbrock_step(_linear, 0.0, x, h, jacobian=lambda t, x: A.tolist())
    differenced = rosenbrock_step(_linear, 0.0, x, h)
    assert given[0] == pytest.approx(differenced[0], rel=1e-8, abs=1e-12)
    assert given[1] == pytest.approx(differenced[1], rel=1e-5, abs=1e-14)


def test_rosenbrock_error_estimate_is_the_distance_to_linearly_implicit_euler():
    x, h = [0.3, -0.2], 0.05
    new, error = rosenbrock_step(_linear, 0.0, x, h, jacobian=lambda t, x: A.tolist())
    # Linearly implicit Euler with the same W: x + h k1, W k1 = f(x).
    w = np.eye(2) - ROS2_GAMMA * h * A
    euler = np.asarray(x) + h * np.linalg.solve(w, A @ x)
    assert error == pytest.approx(np.abs(np.asarray(new) - euler), rel=1e-10, abs=1e-16)


def test_rosenbrock_damps_a_stiff_mode_rk4_cannot_integrate():
    lam = -1e4

    def stiff(t, x):
        return [lam * x[0]]
    h, x_rk4, x_ros = 1e-3, [1.0], [1.0]
    for _ in range(20):
        x_rk4 = rk_step(stiff, 0.0, x_rk4, h)
        x_ros = rosenbrock_step(stiff, 0.0, x_ros, h)[0]
    assert abs(x_rk4[0]) > 1e10            # h |lambda| = 10 > 2.8: RK4 is unstable
    assert abs(x_ros[0]) < 1e-6            # L-stable: the mode decays
    # The amplification of one step at h lambda = z is R(z) -> 0 as z -> -inf (L-stability).
    assert abs(rosenbrock_step(stiff, 0.0, [1.0], 1.0)[0][0]) < 1e-3


def test_rosenbrock_refuses_a_jacobian_of_the_wrong_shape():
    with pytest.raises(ValueError, match="Jacobian must be 2 x 2"):
        rosenbrock_step(_linear, 0.0, X0, 0.1, jacobian=lambda t, x: [[1.0]])


def test_lu_factors_solve_a_small_system_and_refuse_a_singular_one():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(4, 4))
    rhs = rng.normal(size=4)
    solved = lu_solve(lu_factor(m.tolist()), rhs.tolist())
    assert solved == pytest.approx(np.linalg.solve(m, rhs).tolist(), rel=1e-12, abs=1e-12)
    with pytest.raises(ArithmeticError, match="singular"):
        lu_factor([[1.0, 2.0], [2.0, 4.0]])


def test_equal_steps():
    assert equal_steps(0.01, None) == 1
    assert equal_steps(0.01, 0.01) == 1
    assert equal_steps(0.03, 0.01) == 3      # 0.03 / 0.01 = 2.9999999999999996
    assert equal_steps(0.031, 0.01) == 4
    assert equal_steps(1e-4, 0.01) == 1


# --- its users: the closed loops of Examples 1 and 2, and the benchmark of generated code --

#: Examples 1 (at tau = 20 ms) and 2 (its own parameters) after 0.5 s and 1 s of simulate:
#: x1, x2, x3 and v, recorded before the plant and the controller moved to integrate.py
#: (their generated straight-line RK4 then), and unchanged since.
CLOSED_LOOP_REFERENCE = {
    1: {500: [0.7326311667315845, 1.3132810816533476, -2.3676420273765024, -3.2761868713019413],
        999: [0.8568680518831013, 1.4860109609999475, -3.2724765100995046, -7.6145661320791875]},
    2: {500: [0.04024714102929302, 0.0007756626469034384, 0.09503513313829016,
              45.92533504696296],
        999: [0.10991525157632796, -0.14145656288576974, 0.45941928054481496,
              52.88976380001395]},
}


@pytest.mark.parametrize("example", [1, 2])
def test_examples_follow_their_reference_trajectories(example):
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import simulate

    changes = {"duration": 1.0}
    if example == 1:
        changes.update({"tau.offset": 0.02, "tau.amplitude": 0.0})
    trajectory = simulate(load_suite_params(example_config_path(example), changes)).trajectory
    for sample, expected in CLOSED_LOOP_REFERENCE[example].items():
        got = [float(trajectory.column(name)[sample]) for name in ("x1", "x2", "x3", "v")]
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_bench_integrator_runs_the_generated_baseline_to_the_same_numbers(capsys):
    import argparse

    from dosc_ros.benchmarks import integrator_bench

    args = argparse.Namespace(duration=0.2, pairs=1, tau=0.02, quick=False)
    assert integrator_bench.main(args) == 0
    out = capsys.readouterr().out
    assert "same numbers in all four: yes" in out
    assert "load average" in out
    for variant in integrator_bench.VARIANTS[1:]:
        assert f"{variant}: " in out and "end to end against the generic step" in out


def test_bench_integrator_refuses_bad_arguments():
    import argparse

    from dosc_ros.benchmarks import integrator_bench
    from dosc_ros.errors import CommandLineError

    with pytest.raises(CommandLineError, match="--pairs"):
        integrator_bench.main(argparse.Namespace(duration=1.0, pairs=0, tau=0.02, quick=False))
    with pytest.raises(ValueError, match="variant must be one of"):
        integrator_bench.make_loop({}, "fast")


def _chain(model, b):
    """The predictor's chain x_i' = x_{i+1} + M_i(x), x_n' = M_n(x) + b u (+ forcing r)."""
    def rhs(t, x, u, r):
        m = model(x) if r is None else [a + c for a, c in zip(model(x), r)]
        return [x[i + 1] + m[i] for i in range(len(x) - 1)] + [m[-1] + b * u]
    return rhs


def _model(x):
    return [-x[0] - math.sin(x[0]), x[0] * x[1], 0.5 * x[2] * math.cos(x[0] * x[1])]


def test_the_predictors_integrators_are_these_steps():
    # predict_rk4 and predict_rosenbrock (core/predictor.py) give these steps' numbers to
    # the last bit: they can call rk_step and rosenbrock_step without changing a prediction.
    from dosc_ros.core.prediction import predict_rk4, predict_rosenbrock

    x0, h, u = [0.3, -0.2, 0.1], 0.002, [1.5, -0.5, 2.0]
    forcing = [[0.01, -0.02, 0.03]] * 3
    x = list(x0)
    for uj, rj in zip(u, forcing):
        x = rk_step(_chain(_model, 0.8), 0.0, x, h, uj, rj)
    assert predict_rk4(_model, 0.8, x0, h, u, forcing).tolist() == x
    # One ROS2 step of h whose error estimate is within the predictor's tolerance: taken
    # whole (no halving).
    new, error = rosenbrock_step(_chain(_model, 0.8), 0.0, x0, h, 1.5, None)
    assert max(error) < 1e-3
    assert predict_rosenbrock(_model, 0.8, x0, h, [1.5]).tolist() == new


def test_the_predictors_affine_reference_loop_is_the_termwise_rk4():
    from dosc_ros.core.prediction import predict_affine_loop

    rng = np.random.default_rng(7)
    a, c = rng.normal(size=(3, 3)), rng.normal(size=3)
    x0, h, u = rng.normal(size=3), 0.004, rng.normal(size=5)
    forcing = rng.normal(size=(5, 3))

    def affine(t, x, g):
        return (a @ np.asarray(x) + g).tolist()
    x = x0.tolist()
    for uj, rj in zip(u, forcing):
        g = c + rj
        g[-1] += 0.9 * uj
        x = rk_step(affine, 0.0, x, h, g, tableau=RK4_TERMWISE)
    assert predict_affine_loop(a, c, 0.9, x0, h, u, forcing).tolist() == x


def test_the_one_pass_combinations_of_rk4_and_rk4_termwise_equal_the_general_one_bit_for_bit():
    from dosc_ros.core import integrate

    rng = np.random.default_rng(23)
    for tableau in (integrate.RK4, integrate.RK4_TERMWISE):
        _, runs, fused = tableau._plan
        assert fused is not None
        for _ in range(200):
            x = (rng.standard_normal(7) * 10.0 ** rng.integers(-8, 8, 7)).tolist()
            k = [(rng.standard_normal(7) * 10.0 ** rng.integers(-8, 8, 7)).tolist()
                 for _ in range(4)]
            scale = float(rng.uniform(1e-5, 1.0)) / tableau.denominator
            assert np.array(fused(x, k, runs, scale)).tobytes() == \
                np.array(integrate._combine(x, k, runs, scale)).tobytes()
    for other in (integrate.EULER, integrate.HEUN):
        assert other._plan[2] is None
