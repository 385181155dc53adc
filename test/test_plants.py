"""Strict-feedback plants: the two examples' equations, a generic plant of any order, the
RK4 step, and the ground truth the observers should converge to."""

import math

import pytest

from dosc_ros.core.deadzone import DeadZone, NoDeadZone
from dosc_ros.core.plants import (PLANTS, StrictFeedbackPlant, example1_plant, example2_plant,
                                  make_plant)


def test_example1_rhs_by_hand():
    plant = example1_plant()
    assert plant.x0 == [0.5, 0.0, 0.0] and plant.b == 1.0
    x, t, u = [0.3, -0.4, 0.2], 1.1, 0.7
    x1, x2, x3 = x
    f = [-x1 - math.sin(x1),
         x1 ** 2 + x1 * x2 + x2 * math.cos(x1),
         0.1 * x1 * x2 * math.exp(-x3) + 0.5 * x3 * math.cos(x1 * x2)]
    d = [0.5 * math.cos(t), math.sin(0.5 * t), math.sin(0.2 * t) + 0.5 * math.cos(0.1 * t)]
    expected = [f[0] + x2 + d[0], f[1] + x3 + d[1], f[2] + u + d[2]]
    assert plant.rhs(t, x, u) == pytest.approx(expected, rel=1e-14)
    assert plant.f(x) == pytest.approx(f, rel=1e-14)
    assert plant.d(t) == pytest.approx(d, rel=1e-14)


def test_example2_is_the_one_link_robot():
    # D q'' + B q' + N sin q = I, M I' + H I = -K_m q' + u with D = B = M = 1, K_m = 10,
    # H = 0.5, N = 10, x = (q, q', I / D): x3' = -10 x2 - 0.5 x3 + u + d3.
    plant = example2_plant()
    assert plant.x0 == [0.0, 0.0, 0.0] and plant.b == 1.0 and plant.open_loop_stable
    x, t, u = [0.4, 0.1, -0.3], 0.6, 1.5
    d = [0.3 * math.sin(t), 0.2 * math.sin(2 * t), 0.3 * math.cos(t)]
    expected = [x[1] + d[0],
                -10.0 * math.sin(x[0]) - x[1] + x[2] + d[1],
                -10.0 * x[1] - 0.5 * x[2] + u + d[2]]
    assert plant.rhs(t, x, u) == pytest.approx(expected, rel=1e-14)


def test_example2_constants_and_input_gain():
    plant = example2_plant(D=2.0, M=4.0)
    assert plant.b == pytest.approx(1 / 8)
    with pytest.raises(ValueError, match="unknown constants"):
        example2_plant(J=1.0)
    with pytest.raises(ValueError, match="K_m must be > 0"):
        example2_plant(K_m=0.0)


def test_shifted_disturbance_variant():
    plant = make_plant("example2-shifted-disturbance")
    t = 1.3
    assert plant.d(t) == pytest.approx([0.3 * math.sin(0.37 * t), 0.2 * math.sin(1.7 * t),
                                        0.3 * math.cos(2.9 * t)], rel=1e-14)
    assert set(PLANTS) >= {"example1", "example2", "example2-shifted-disturbance"}


def test_rk4_step_is_exact_on_a_double_integrator():
    # x1' = x2, x2' = b u with u held: the solution is a quadratic in t, which RK4
    # integrates exactly (up to rounding).
    plant = StrictFeedbackPlant(lambda x: [0.0, 0.0], None, 2.0, [1.0, -0.5])
    dt, u = 0.1, 3.0
    x = plant.step(0.0, [1.0, -0.5], u, dt)
    assert x == pytest.approx([1.0 - 0.5 * dt + 2.0 * u * dt ** 2 / 2, -0.5 + 2.0 * u * dt],
                              rel=1e-14)


def test_rk4_step_has_fourth_order_accuracy():
    # x1' = -x1 + x2, x2' = -x2 + u + cos t over 2 s against a dt = 1 ms run (error ~1e-15):
    # RK4's global error is O(dt^4), so halving dt must cut it by about 2^4 = 16.
    plant = StrictFeedbackPlant([lambda x: -x[0], lambda x: -x[1]],
                                [lambda t: 0.0, lambda t: math.cos(t)], 1.0, [1.0, 0.0])

    def run(dt, steps):
        x = list(plant.x0)
        for k in range(steps):
            x = plant.step(k * dt, x, 0.2, dt)
        return x
    reference = run(0.001, 2000)
    err_coarse = max(abs(a - b) for a, b in zip(run(0.1, 20), reference))
    err_fine = max(abs(a - b) for a, b in zip(run(0.05, 40), reference))
    assert 10 < err_coarse / err_fine < 22


def test_generic_plant_of_order_four_with_user_callables():
    f = [lambda x: -x[0], lambda x: x[0] * x[1], lambda x: math.sin(x[2]), lambda x: -x[3]]
    d = lambda t: [0.1, 0.2 * t, 0.0, math.cos(t)]        # noqa: E731 - a user callable
    plant = StrictFeedbackPlant(f, d, 0.5, [0.1, 0.2, 0.3, 0.4], name="toy4")
    x, t, u = [1.0, 2.0, 0.5, -1.0], 2.0, 4.0
    expected = [-1.0 + 2.0 + 0.1, 2.0 + 0.5 + 0.4, math.sin(0.5) - 1.0, 1.0 + 0.5 * 4.0 +
                math.cos(2.0)]
    assert plant.rhs(t, x, u) == pytest.approx(expected, rel=1e-14)
    assert plant.n == 4 and plant.name == "toy4"


def test_observer_truth_is_f_plus_d_and_the_unmodelled_input_terms():
    dz = DeadZone(2.5, 2.0, -2.0)
    plant = example2_plant()
    x, t, v, u = [0.4, 0.1, -0.3], 0.6, 3.0, 1.5
    f, d = plant.f(x), plant.d(t)
    truth = plant.observer_truth(t, x, v, u, dz)
    assert truth[:2] == pytest.approx([f[0] + d[0], f[1] + d[1]], rel=1e-14)
    # b = 1: the last adds D(v) - m v = 2.5 (3 - 2) - 7.5 = -5.
    assert truth[2] == pytest.approx(f[2] + d[2] - 5.0, rel=1e-14)
    # b = 2: also (b - 1) u, and with no dead-zone D(v) - m v = 0.
    plant2 = StrictFeedbackPlant(lambda x: [0.0, 1.0], None, 2.0, [0.0, 0.0])
    assert plant2.observer_truth(0.0, [0.0, 0.0], v, u, NoDeadZone()) == [0.0, 1.0 + u]


@pytest.mark.parametrize("kwargs, match", [
    ({"x0": [0.0]}, "n must be >= 2"),
    ({"x0": [0.0, math.nan]}, "finite"),
    ({"b": 0.0}, "nonzero"),
    ({"b": math.inf}, "finite"),
    ({"f": [lambda x: 0.0]}, "callable or 2 callables"),
])
def test_bad_plants_refused(kwargs, match):
    args = {"f": lambda x: [0.0, 0.0], "d": None, "b": 1.0, "x0": [0.0, 0.0], **kwargs}
    with pytest.raises(ValueError, match=match):
        StrictFeedbackPlant(**args)


def test_wrong_length_from_a_user_function_is_reported():
    plant = StrictFeedbackPlant(lambda x: [0.0, 0.0, 0.0], None, 1.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="f returned 3 values, expected 2"):
        plant.rhs(0.0, [0.0, 0.0], 0.0)


def test_make_plant_by_name():
    assert make_plant("example1", (1.0, 2.0, 3.0)).x0 == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="unknown plant 'nope'"):
        make_plant("nope")


def _reference_rk4(plant, t, x, u, dt):
    """The classical RK4 step of the plant's equations, written out as the textbook does."""
    def rates(t, x):
        f, d = plant.f(x), plant.d(t)
        return [f[i] + (x[i + 1] if i < plant.n - 1 else plant.b * u) + d[i]
                for i in range(plant.n)]
    k1 = rates(t, x)
    k2 = rates(t + dt / 2, [a + dt / 2 * k for a, k in zip(x, k1)])
    k3 = rates(t + dt / 2, [a + dt / 2 * k for a, k in zip(x, k2)])
    k4 = rates(t + dt, [a + dt * k for a, k in zip(x, k3)])
    return [a + dt / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]


@pytest.mark.parametrize("n", [2, 3, 5])
def test_step_follows_a_reference_rk4_trajectory(n):
    # step() is integrate.rk_step on the plant's rhs; against the textbook RK4 along a
    # 50-step trajectory, for user callables and for the built-in examples.
    f = [lambda x, i=i: math.sin(x[i]) * x[0] - 0.3 * x[i] ** 2 for i in range(n)]
    plant = StrictFeedbackPlant(f, lambda t: [math.cos(t * (i + 1)) for i in range(n)], 0.7,
                                [0.1 * (i + 1) for i in range(n)])
    x = ref = list(plant.x0)
    for k in range(50):
        t, u = k * 0.01, math.sin(k)
        x, ref = plant.step(t, x, u, 0.01), _reference_rk4(plant, t, ref, u, 0.01)
        assert x == pytest.approx(ref, rel=1e-12, abs=1e-12)
    for plant in (example1_plant(), example2_plant()):
        x = [0.3, -0.7, 0.2]
        assert plant.step(1.3, x, 2.0, 1e-3) == pytest.approx(
            _reference_rk4(plant, 1.3, x, 2.0, 1e-3), rel=1e-12, abs=1e-12)


def test_substeps_are_equal_rk4_steps_over_the_sample():
    plant = example1_plant().with_substeps(4)
    x, h = [0.3, -0.7, 0.2], 1e-3 / 4
    ref = list(x)
    for j in range(4):
        ref = _reference_rk4(plant, 1.3 + j * h, ref, 2.0, h)
    assert plant.step(1.3, x, 2.0, 1e-3) == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_a_model_out_of_its_domain_raises_a_domain_error_not_a_value_error():
    """cos(inf) in a built-in model is ModelDomainError, an ArithmeticError (what the
    simulator, the plant node and the predictor take as a divergence), by type."""
    from dosc_ros.core.plants import EXAMPLE1_BASIS, ModelDomainError, SinusoidDisturbance

    assert issubclass(ModelDomainError, ArithmeticError)
    assert not issubclass(ModelDomainError, ValueError)
    one, two = example1_plant(), example2_plant()
    shifted = example1_plant(coefficients=[1, 1, 1, 1, 1, 0.1, 0.5])
    calls = [lambda: one.f([math.inf, 0.0, 0.0]), lambda: one.d(math.inf),
             lambda: shifted.f([math.inf, 1.0, 0.0]),
             lambda: two.f([math.inf, 0.0, 0.0]), lambda: two.d(-math.inf),
             lambda: SinusoidDisturbance(1, [1.0], [1.0], [0.0], [1])(math.inf),
             lambda: EXAMPLE1_BASIS.terms([math.inf, 1.0, 0.0], math),
             lambda: two.basis.terms([math.inf, 0.0, 0.0], math)]
    for call in calls:
        with pytest.raises(ModelDomainError, match="math domain error"):
            call()
    with pytest.raises(ModelDomainError):
        one.step(0.0, [1e300, 1e300, 0.0], 0.0, 0.001)     # x1 x2 = inf: cos(inf)


def test_a_value_error_in_a_given_plant_function_is_a_bug_not_a_divergence():
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.plants import ModelDomainError
    from dosc_ros.core.simulator import Loop

    params = load_suite_params(example_config_path(2), {"duration": 0.05})
    plant = Loop(params).plant

    def loop_failing_in_the_step(error):
        calls = []

        def f(x):      # the first call is the sample's truth, the next ones the RK4 step's
            calls.append(1)
            if len(calls) > 1:
                raise error
            return plant.f(x)
        loop = Loop(params)
        loop.plant = StrictFeedbackPlant(f, plant.d, plant.b, plant.x0)
        return loop
    with pytest.raises(ValueError, match="a bug in the model"):
        loop_failing_in_the_step(ValueError("a bug in the model")).run()
    result = loop_failing_in_the_step(ModelDomainError("log of a negative x1")).run()
    assert not result.finished and result.steps == 1
    assert "could not be integrated" in result.diagnosis
    assert result.diagnosis.endswith("(log of a negative x1)")
