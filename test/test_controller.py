"""The paper's controller (core/controller.py): hand-derived first commands, the [reading]
options, the ablation switches, the auxiliary system, the observers, and tracking on
generic strict-feedback plants of order 2, 3 and 4."""

import math

import numpy as np
import pytest

from dosc_ros.core.actuator import Actuator
from dosc_ros.core.controller import PaperController, PaperGains
from dosc_ros.core.deadzone import DeadZone, NoDeadZone
from dosc_ros.core.delay import ConstantDelay
from dosc_ros.core.plants import StrictFeedbackPlant, example1_plant
from dosc_ros.core.reference import CallableReference, SinusoidReference
from dosc_ros.core.simulator import sample_time

SINE = SinusoidReference((0.5,), (1.0,), (0.0,))          # y_d = 0.5 sin t
CENTRES = np.arange(-5.0, 6.0)


def gains(n, **changes):
    """Moderate gains for a generic plant of order n (design conditions hold: g = 1)."""
    base = dict(k=(10.0,) * n, h=(2.0,) * n, g=(1.0,) * (n - 1), Lambda=(0.01,) * n,
                sigma=(1.0,) * n, p=(5.0,) * n, l=(20.0,) * n, eps=(0.01,) * (n - 1), W0=0.0)
    base.update(changes)
    return PaperGains(**base)


def run_loop(controller, plant, actuator, duration, dt=1e-3):
    """The simulator's sampled-data loop on explicit objects; returns per-sample arrays."""
    x = list(plant.x0)
    rows = {"t": [], "e": [], "v": [], "mu": [], "d_hat": [], "truth": []}
    for k in range(int(round(duration / dt))):
        t = sample_time(k, dt)
        out = controller.command(t, x)
        u = actuator.apply(t, out.v)
        rows["t"].append(t)
        rows["e"].append(x[0] - controller.reference(t))
        rows["v"].append(out.v)
        rows["mu"].append(out.mu)
        rows["d_hat"].append(out.d_hat)
        rows["truth"].append(plant.observer_truth(t, x, out.v, u, actuator.deadzone))
        controller.advance(dt)
        x = plant.step(t, x, u, dt)
    assert controller.state_is_finite()
    return {name: np.array(values) for name, values in rows.items()}


# --------------------------------------------------------------------------- hand values

def test_first_command_by_hand_without_weights():
    # n = 2, W0 = 0, omega(0) = 0, mu(0) = 0, gamma(0) = 0 (so D_hat(0) = 0), at t = 0:
    #   z1 = x1 - y_d = 0.2, z2 = x2 - omega2 = -0.1
    #   alpha1 = -k1 z1 + y_d' = -0.6 + 0.5 = -0.1;  omega2' = (alpha1 - 0) / eps2 = -1
    #   v = (-z1 - k2 z2 + omega2') / m = (-0.2 + 0.4 - 1) / 1 = -0.8
    c = PaperController(gains(2, k=(3.0, 4.0), eps=(0.1,)), NoDeadZone(), ConstantDelay(0.0),
                        SINE)
    out = c.command(0.0, [0.2, -0.1])
    assert out.z == pytest.approx([0.2, -0.1], abs=1e-15)
    assert out.alpha == pytest.approx([-0.1], abs=1e-15)
    assert out.d_hat == [0.0, 0.0] and out.mu == [0.0, 0.0]
    assert out.v == pytest.approx(-0.8, abs=1e-14)


def test_first_command_by_hand_with_weights_and_slope():
    # Same, with W0 = 0.1 and a dead-zone slope m = 2: alpha1 gains -W1.Phi1 and v gains
    # -W2.Phi2, then v is divided by m (eq. 61); ||W_i|| = 0.1 sqrt(11).
    x = [0.2, -0.1]
    w_phi1 = 0.1 * sum(math.exp(-(x[0] - c) ** 2) for c in CENTRES)
    w_phi2 = 0.1 * sum(math.exp(-(x[0] - c) ** 2 - (x[1] - c) ** 2) for c in CENTRES)
    alpha1 = -3.0 * 0.2 - w_phi1 + 0.5
    v = (-0.2 - 4.0 * -0.1 - w_phi2 + alpha1 / 0.1) / 2.0
    c = PaperController(gains(2, k=(3.0, 4.0), eps=(0.1,), W0=0.1), DeadZone(2.0, 1.0, -1.0),
                        ConstantDelay(0.0), SINE)
    out = c.command(0.0, x)
    assert out.alpha == pytest.approx([alpha1], rel=1e-13)
    assert out.v == pytest.approx(v, rel=1e-13)
    assert out.w_norm == pytest.approx([0.1 * math.sqrt(11)] * 2, rel=1e-14)


def test_omega_init_alpha_starts_the_filter_on_alpha():
    # [reading] omega_i(0) = alpha_{i-1}(0): omega2(0) = -0.1, so z2 = x2 - omega2 = 0 and
    # omega2' = 0: v = -z1 = -0.2 (with W0 = 0).
    c = PaperController(gains(2, k=(3.0, 4.0), eps=(0.1,), omega_init="alpha"), NoDeadZone(),
                        ConstantDelay(0.0), SINE)
    out = c.command(0.0, [0.2, -0.1])
    assert out.z == pytest.approx([0.2, 0.0], abs=1e-15)
    assert out.v == pytest.approx(-0.2, abs=1e-15)


@pytest.mark.parametrize("placement, leak", [("outside", 2.0), ("inside", 0.5 * 2.0)])
def test_sigma_placement_sets_the_weight_leak(placement, leak):
    # Far from every centre Phi = 0 exactly (exp(-1600) underflows), so W' = -leak W:
    # leak = sigma (outside) or Lambda sigma (inside). After one RK4 step of dt,
    # W = W0 (1 - leak dt + (leak dt)^2/2 - (leak dt)^3/6 + (leak dt)^4/24).
    dt, w0 = 0.01, 0.3
    c = PaperController(gains(2, Lambda=(0.5, 0.5), sigma=(2.0, 2.0), W0=w0,
                              sigma_placement=placement),
                        NoDeadZone(), ConstantDelay(0.0), SINE)
    c.update(0.0, [40.0, 0.0], dt)
    s = leak * dt
    expected = w0 * (1 - s + s ** 2 / 2 - s ** 3 / 6 + s ** 4 / 24)
    np.testing.assert_allclose(c.weights, expected, rtol=1e-14)
    assert c.command(dt, [40.0, 0.0]).w_norm == pytest.approx([expected * math.sqrt(11)] * 2,
                                                               rel=1e-13)


# --------------------------------------------------------------------------- auxiliary system

def _example1_loop(deadzone, tau, duration=1.0, **options):
    plant = example1_plant()
    c = PaperController(
        PaperGains(k=(20.0, 30.0, 40.0), h=(2.0, 4.0, 3.0), g=(1.0, 1.0),
                   Lambda=(0.01, 0.02, 0.01), sigma=(5.0, 8.0, 15.0), p=(8.0, 10.0, 15.0),
                   l=(20.0, 20.0, 50.0), eps=(0.015, 0.01), W0=0.1, **options),
        deadzone, ConstantDelay(tau), SinusoidReference((0.5, 0.5), (1.0, 0.5),
                                                        (0.0, math.pi / 2)))
    return run_loop(c, plant, Actuator(deadzone, ConstantDelay(tau)), duration)


def test_mu_is_exactly_zero_without_delay_and_dead_zone():
    # mu' is linear and homogeneous in mu except for the forcing D(v(t - tau)) - D(v(t)) in
    # mu_n'; with tau = 0 and D(v) = v the forcing is 0 at every stage, and mu(0) = 0, so mu
    # stays exactly 0 (not just small).
    run = _example1_loop(NoDeadZone(), 0.0)
    assert np.all(run["mu"] == 0.0)


def test_mu_is_zero_at_zero_delay_even_with_the_dead_zone():
    # The forcing is D(v(t - tau)) - D(v(t)): at tau = 0 it vanishes whatever D is, so the
    # dead-zone alone does not excite the auxiliary system either (its dead-zone term is in
    # the observer's truth instead, D(v) - m v).
    run = _example1_loop(DeadZone(1.0, 2.0, -2.0), 0.0)
    assert np.all(run["mu"] == 0.0)


def test_mu_responds_to_a_delay():
    # The control experiment for the two tests above: with tau > 0 the forcing is nonzero
    # (v changes within the delay), so mu must move.
    run = _example1_loop(NoDeadZone(), 0.05, duration=0.5)
    assert np.max(np.abs(run["mu"][:, -1])) > 1e-3


def test_auxiliary_system_off_keeps_mu_zero_under_delay():
    # (0.1 s: without compensation this loop diverges within 0.2 s.)
    run = _example1_loop(DeadZone(1.0, 2.0, -2.0), 0.05, duration=0.1, aux_enabled=False)
    assert np.all(run["mu"] == 0.0)


def test_observers_off_keep_d_hat_zero():
    run = _example1_loop(DeadZone(1.0, 2.0, -2.0), 0.0, duration=0.5, observer_enabled=False)
    assert np.all(run["d_hat"] == 0.0)
    assert np.max(np.abs(run["truth"])) > 0.1         # there was something to estimate


# --------------------------------------------------------------------------- observers

def _observer_toy(dt, duration=2.0):
    # n = 2, f = 0, constant d = (0.3, -0.5), b = 1, no dead-zone, tau = 0: the lumped
    # terms the observers estimate are exactly D = (0.3, -0.5).
    plant = StrictFeedbackPlant(lambda x: [0.0, 0.0], lambda t: [0.3, -0.5], 1.0, [0.0, 0.0])
    c = PaperController(gains(2), NoDeadZone(), ConstantDelay(0.0), SINE)
    run = run_loop(c, plant, Actuator(NoDeadZone(), ConstantDelay(0.0)), duration, dt)
    assert np.all(run["truth"] == [0.3, -0.5])
    return run


def test_observer_converges_to_a_constant_disturbance():
    # In continuous time D_hat_i' = l_i (D_i - D_hat_i) (eqs. 22-26), so from D_hat(0) = 0
    # the error is 0.5 e^{-20 t}: below 1e-8 after 1 s. The sampled controller holds x over
    # each sample, which adds an O(dt) bias (next test). Measured after 1 s at dt = 1 ms:
    # 3e-6 (step 1) and 5.0e-3 (step 2); the bounds 1e-4 and 1e-2 are 30x and 2x that,
    # both far below the initial error 0.3 / 0.5, and a broken observer (no convergence,
    # wrong sign, wrong gain) misses them by orders of magnitude.
    run = _observer_toy(1e-3)
    error = np.abs(run["d_hat"] - run["truth"])
    assert error[0].tolist() == [0.3, 0.5]
    settled = run["t"] >= 1.0
    assert error[settled, 0].max() < 1e-4
    assert error[settled, 1].max() < 1e-2


def test_observer_bias_is_first_order_in_the_sample_period():
    # The bias of D_hat_2 comes from holding x over a sample: halving dt must halve it
    # (measured 5.01e-3 at 1 ms, 2.50e-3 at 0.5 ms). A bias that does not shrink with dt
    # would be a modelling error, not sampling.
    coarse = _observer_toy(1e-3, duration=1.5)
    fine = _observer_toy(5e-4, duration=1.5)
    bias = [np.abs(r["d_hat"] - r["truth"])[r["t"] >= 1.0, 1].max() for r in (coarse, fine)]
    assert 1.7 < bias[0] / bias[1] < 2.3


# --------------------------------------------------------------------------- generic plants

def _generic_plant(n):
    # Unknown nonlinearities f_i(x_1..x_i) for the RBF networks and observers to absorb, and
    # sinusoidal disturbances.
    f = [lambda x, i=i: 0.3 * math.sin(x[0]) * math.cos(x[i]) - 0.5 * x[i] for i in range(n)]
    return StrictFeedbackPlant(f, lambda t: [0.2 * math.sin(t + i) for i in range(n)], 1.0,
                               [0.2] + [0.0] * (n - 1), name=f"generic{n}")


@pytest.mark.parametrize("n", [2, 3, 4])
def test_tracks_on_a_generic_plant_of_order_n(n):
    # tau = 0, dead-zone (1, 0.5, -0.5), y_d = 0.5 sin t, eps_i = 0.02, 6 s. With omega(0) =
    # 0 the DSC filters make v peak at the start (1.9e5 for n = 4: each layer adds a factor
    # ~1/eps), so boundedness and tracking are judged on [4, 6] s, after the transient.
    # Measured there: max |e| = 1.18e-3, 1.21e-3, 1.24e-3 and max |v| = 1.29, 1.43, 2.86 for
    # n = 2, 3, 4. Bounds: |e| < 5e-3 (1% of the reference amplitude 0.5; ~4x the measured
    # error, room for platform rounding, while a loop that does not track, |e| ~ 0.5, or
    # tracks loosely fails) and |v| < 10 (a loop still peaking or diverging fails).
    dz = DeadZone(1.0, 0.5, -0.5)
    c = PaperController(gains(n, eps=(0.02,) * (n - 1)), dz, ConstantDelay(0.0), SINE)
    run = run_loop(c, _generic_plant(n), Actuator(dz, ConstantDelay(0.0)), 6.0)
    tail = run["t"] >= 4.0
    assert np.abs(run["e"][tail]).max() < 5e-3
    assert np.abs(run["v"][tail]).max() < 10


# --------------------------------------------------------------------------- API contract

def test_update_is_command_then_advance_and_reset_restores():
    def fresh():
        return PaperController(gains(3, W0=0.1), DeadZone(1.0, 0.5, -0.5), ConstantDelay(0.01),
                               SINE)
    a, b = fresh(), fresh()
    x = [0.1, 0.2, -0.3]
    for k in range(5):
        t = k * 1e-3
        out_a = a.update(t, x, 1e-3)
        out_b = b.command(t, x)
        b.advance(1e-3)
        assert out_a.v == out_b.v
    np.testing.assert_array_equal(a.state, b.state)
    initial = fresh().state
    a.reset()
    np.testing.assert_array_equal(a.state, initial)
    assert a.state.shape == (a.state_size,)


def test_set_gains_keeps_states_and_refuses_a_new_order():
    c = PaperController(gains(2), NoDeadZone(), ConstantDelay(0.0), SINE)
    for k in range(10):
        c.update(k * 1e-3, [0.1, 0.0], 1e-3)
    before = c.state
    c.set_gains(gains(2, k=(50.0, 50.0)))
    np.testing.assert_array_equal(c.state, before)
    assert c.command(0.01, [0.1, 0.0]).v != PaperController(
        gains(2), NoDeadZone(), ConstantDelay(0.0), SINE).command(0.0, [0.1, 0.0]).v
    with pytest.raises(ValueError, match="n and the RBF basis"):
        c.set_gains(gains(3))


def test_bad_use_is_refused():
    with pytest.raises(ValueError, match="n must be >= 2"):
        PaperController(gains(1), NoDeadZone(), ConstantDelay(0.0), SINE)
    with pytest.raises(ValueError, match="sigma_placement"):
        PaperController(gains(2, sigma_placement="middle"), NoDeadZone(), ConstantDelay(0.0),
                        SINE)
    with pytest.raises(ValueError, match="omega_init"):
        PaperController(gains(2, omega_init="one"), NoDeadZone(), ConstantDelay(0.0), SINE)
    c = PaperController(gains(2), NoDeadZone(), ConstantDelay(0.0), SINE)
    with pytest.raises(RuntimeError, match="before command"):
        c.advance(1e-3)
    with pytest.raises(ValueError, match="3 entries, expected 2"):
        c.command(0.0, [0.0, 0.0, 0.0])
    c.command(0.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="dt must be > 0"):
        c.advance(0.0)


def test_non_finite_state_is_detected():
    c = PaperController(gains(2), NoDeadZone(), ConstantDelay(0.0),
                        CallableReference(lambda t: 0.0, lambda t: 0.0))
    c.update(0.0, [0.0, 0.0], 1e-3)
    assert c.state_is_finite()
    c.command(1e-3, [math.nan, 0.0])
    c.advance(1e-3)
    assert not c.state_is_finite()


def _full_weight_rk4(c, dt, steps):
    """The sample's states and the whole weight matrices integrated by a textbook RK4.

    ``W_i' = Lambda_i z_i Phi_i - leak_i W_i`` on the n x N matrix itself (not the controller's
    span form ``a_i W_i(t_k) + b_i Phi_i``); the scalar states' rates are the controller's
    ``_rates`` at ``a = 1, b = 0`` given ``W_i . Phi_i`` of the current W.
    """
    n, sample = c.n, c._sample
    phi = c._views[c._current][2].copy()
    leak = np.asarray(c._w_leak_list)[:, None]

    def rates(y, w):
        held = list(y[:4 * n]) + [0.0] * n + [1.0] * n
        dy = c._rates(0.0, held, sample, (w * phi).sum(axis=1).tolist())
        return np.asarray(dy[:4 * n]), np.asarray(dy[4 * n:5 * n])[:, None] * phi - leak * w
    y, w, h = np.asarray(c._y[:4 * n]), c.W.copy(), dt / steps
    for _ in range(steps):
        k1 = rates(y, w)
        k2 = rates(y + h / 2 * k1[0], w + h / 2 * k1[1])
        k3 = rates(y + h / 2 * k2[0], w + h / 2 * k2[1])
        k4 = rates(y + h * k3[0], w + h * k3[1])
        y = y + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w = w + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return y, w


@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("aux, obs", [(True, True), (False, True), (True, False),
                                      (False, False)])
def test_advance_follows_a_reference_rk4_of_the_whole_weight_matrix(n, aux, obs):
    # The controller integrates each sample with integrate.rk_step on scalars, the weights in
    # the span of W(t_k) and Phi; a textbook RK4 on the whole matrices must agree (1e-12),
    # on random states, inputs and gains (g of either sign), with a gap split in sub-steps.
    rng = np.random.default_rng(100 * n + 10 * aux + obs)

    def vec(size, low=0.1, high=5.0):
        return tuple(float(v) for v in rng.uniform(low, high, size))
    c = PaperController(
        PaperGains(k=vec(n), h=vec(n, 3.0, 6.0), g=vec(n - 1, -1.0, 2.0), Lambda=vec(n),
                   sigma=vec(n), p=vec(n), l=vec(n), eps=vec(n - 1, 0.01, 0.1), W0=0.05,
                   aux_enabled=aux, observer_enabled=obs),
        DeadZone(1.5, 0.5, -0.5), ConstantDelay(0.003), SINE, max_step=1e-3)
    for k in range(20):
        x = rng.uniform(-1, 1, n).tolist()
        out = c.command(k * 1e-3, x)
        c._y[:4 * n] = rng.uniform(-1, 1, 4 * n).tolist()   # any state, not only reachable
        c._y[n] = 0.0                                       # the unused omega_1 slot
        if not aux:
            c._y[:n] = [0.0] * n
        dt = 3e-3 if k % 5 == 4 else 1e-3                   # a gap of three sub-steps
        y_ref, w_ref = _full_weight_rk4(c, dt, round(dt / 1e-3))
        c.advance(dt)
        assert c._y[:4 * n] == pytest.approx(y_ref.tolist(), rel=1e-12, abs=1e-12)
        assert np.allclose(c.W, w_ref, rtol=1e-12, atol=1e-12)
        assert c._y[4 * n:] == [0.0] * n + [1.0] * n        # the span restarts each sample
        assert math.isfinite(out.v)
