"""The paper's controller: adaptive neural DSC + disturbance observers + auxiliary system.

Written out in ``shared/docs/algorithm.md`` (eqs. 9-68 of the paper). One
object holds the controller's states and runs the sampled-data form: at each
sample it computes the command ``v_k`` from ``(t_k, x_k)`` and its states,
then integrates its states over the sample period by RK4 with ``x_k``,
``y_d(t_k)``, ``dy_d/dt(t_k)``, ``v_k`` and ``D(v(t_k - tau))`` held (the
command is piecewise constant, as the actuator applies it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from operator import mul

import numpy as np

from .delay import DelayLine
from .rbf import RBFBasis

#: [reading] Where sigma sits in the weight law: ``outside`` is
#: ``W' = Lambda z Phi - sigma W`` (the spec's default); ``inside`` is
#: ``W' = Lambda (z Phi - sigma W)``.
SIGMA_PLACEMENTS = ("outside", "inside")
#: [reading] Initial filter states: ``zero`` is ``omega(0) = 0`` (the paper's
#: simulation, the default); ``alpha`` is ``omega_i(0) = alpha_{i-1}(0)`` (its eq. 11).
OMEGA_INITS = ("zero", "alpha")


@dataclass(frozen=True)
class PaperGains:
    """Gains and options of the paper's controller for order ``n``.

    Vectors have length n except ``g`` and ``eps`` (length n - 1, for steps
    2..n). See ``algorithm.md`` for each symbol.
    """

    k: tuple
    h: tuple
    g: tuple
    Lambda: tuple
    sigma: tuple
    p: tuple
    l: tuple
    eps: tuple
    W0: float = 0.1
    m: float = 1.0
    rbf_centres: tuple = tuple(float(c) for c in range(-5, 6))
    rbf_width: float = 1.0
    sigma_placement: str = "outside"
    omega_init: str = "zero"
    aux_enabled: bool = True
    observer_enabled: bool = True

    @property
    def n(self) -> int:
        return len(self.k)

    def with_options(self, **changes) -> "PaperGains":
        return replace(self, **changes)


@dataclass
class ControlOutput:
    """What one controller sample produces (all at the sample time).

    Attributes
    ----------
    v : float
        The command sent to the actuator.
    z, mu, d_hat, w_norm : list of float, length n
        Surface errors, auxiliary states, disturbance estimates, ``||W_i||``.
    alpha : list of float, length n - 1
        Virtual controls ``alpha_1..alpha_{n-1}``.
    u_delayed : float
        ``D(v(t - tau))`` from the controller's own record.
    """

    v: float
    z: list
    mu: list
    d_hat: list
    w_norm: list
    alpha: list
    u_delayed: float
    extras: dict = field(default_factory=dict)


class PaperController:
    """Sampled-data form of the paper's controller for any order ``n >= 2``.

    Parameters
    ----------
    gains : PaperGains
    deadzone : DeadZone
        The actuator's dead-zone, known to the auxiliary system.
    delay : delay object
        ``tau(t)``, known to the controller (as the paper assumes).
    reference : reference object
        ``y_d(t)`` with ``derivative(t)``.
    """

    def __init__(self, gains: PaperGains, deadzone, delay, reference):
        n = gains.n
        if n < 2:
            raise ValueError(f"controller order n must be >= 2, got {n}")
        if gains.sigma_placement not in SIGMA_PLACEMENTS:
            raise ValueError(f"sigma_placement must be one of {SIGMA_PLACEMENTS}, "
                             f"got {gains.sigma_placement!r}")
        if gains.omega_init not in OMEGA_INITS:
            raise ValueError(f"omega_init must be one of {OMEGA_INITS}, got {gains.omega_init!r}")
        self.gains = gains
        self.n = n
        self.deadzone = deadzone
        self.delay = delay
        self.reference = reference
        self.basis = RBFBasis(gains.rbf_centres, gains.rbf_width)
        self.N = self.basis.size
        self._set_gain_arrays()
        self.reset()

    # -- configuration --------------------------------------------------------
    def _set_gain_arrays(self):
        g = self.gains
        self._k = [float(v) for v in g.k]
        self._h = [float(v) for v in g.h]
        # g_{i-1} and eps_i live at index i-2; pad so index i-1 reads them for step i.
        self._g = [0.0] + [float(v) for v in g.g]  # g_0 = 0: no mu_0 term in step 1
        self._eps = [math.nan] + [float(v) for v in g.eps]
        self._p = [float(v) for v in g.p]
        self._l = [float(v) for v in g.l]
        self._m = float(self.deadzone.m)
        lam = [float(v) for v in g.Lambda]
        sig = [float(v) for v in g.sigma]
        self._w_gain_list = lam
        if g.sigma_placement == "outside":
            self._w_leak_list = sig
        else:
            self._w_leak_list = [a * b for a, b in zip(lam, sig)]
        self._aux = bool(g.aux_enabled)
        self._obs = bool(g.observer_enabled)
        # Per step i: (k_i, h_i, g_{i-1}, eps_i, p_i, l_i, weight gain, weight leak).
        self._step_gains = tuple(zip(self._k, self._h, self._g, self._eps, self._p, self._l,
                                     self._w_gain_list, self._w_leak_list))
        self._leak_cache = {}

    def set_gains(self, gains: PaperGains) -> None:
        """Replace gains between samples (live tuning); states are kept.

        The order n, the RBF basis and the initial-value options cannot change
        on a running controller.
        """
        if gains.n != self.n or tuple(gains.rbf_centres) != tuple(self.gains.rbf_centres) \
                or gains.rbf_width != self.gains.rbf_width:
            raise ValueError("set_gains: n and the RBF basis cannot change while running")
        self.gains = gains
        self._set_gain_arrays()

    def set_parameters(self, params: dict) -> None:
        """Apply a (validated) flat parameter dict's gains between samples; states are kept.

        The method's own switches (auxiliary system, observers) stay as built.
        """
        from .methods import paper_gains_from_params
        self.set_gains(paper_gains_from_params(
            params, aux_enabled=self.gains.aux_enabled,
            observer_enabled=self.gains.observer_enabled))

    # -- state ----------------------------------------------------------------
    # Over one sample x is held, so Phi_i is constant and W_i stays in
    # span{W_i(t_k), Phi_i}: W_i = a_i W_i(t_k) + b_i Phi_i, a_i(t_k) = 1, b_i(t_k) = 0.
    # RK4 on (a_i, b_i) is RK4 on W_i at the cost of two scalars. a_i' = -leak_i a_i
    # involves nothing else, so its RK4 stage values are the same every sample and are
    # computed once per dt (_leak_stages). Every other state is a scalar: the sample is
    # integrated on one flat list
    #     y = [mu_1..mu_n, omega_1..omega_n, rho_1..rho_n, phi_1..phi_n, b_1..b_n]
    # (omega_1 is an unused slot kept at 0 so that every block has n entries).

    @property
    def state_size(self) -> int:
        """Length of :attr:`state` (mu, omega_2..omega_n, rho, phi, then the n x N weights)."""
        return 4 * self.n - 1 + self.n * self.N

    @property
    def state(self) -> np.ndarray:
        """The controller's states as one vector: mu, omega_2.., rho, phi, W (row-major)."""
        n = self.n
        head = self._y[:n] + self._y[n + 1:4 * n]
        return np.concatenate([np.asarray(head, dtype=float), self.W.ravel()])

    @property
    def weights(self) -> np.ndarray:
        """``W_hat``, shape (n, N) (a copy)."""
        return self.W.copy()

    def reset(self) -> None:
        """Return to the initial values (mu = phi = 0, gamma = 0, W = W0, omega per option)."""
        n = self.n
        self._y = [0.0] * (5 * n)
        # Two (W, Phi) stacks: a sample reads one and writes the next W into the other.
        self._stacks = np.empty((2, 2, n, self.N))
        self._products = np.empty((2, n, self.N))
        self._current = 0
        self.W = self._stacks[0, 0]
        self.W.fill(float(self.gains.W0))
        self._w_sq = np.einsum("ij,ij->i", self.W, self.W).tolist()
        self.record = DelayLine(self.delay)
        self._initialised = False
        self._sample = None
        self.time = None

    def _leak_stages(self, dt: float):
        """RK4 of ``a_i' = -leak_i a_i`` from ``a_i = 1`` over ``dt``.

        Returns ``(stage values at the 2nd, 3rd and 4th RK4 points, a_i(t_k + dt), ab)``,
        ``ab`` a (2, n, 1) array whose row 0 holds ``a_i(t_k + dt)`` (row 1 is scratch for
        ``b``). These are the expressions RK4 on the flat list would evaluate, so the numbers
        are identical.
        """
        cached = self._leak_cache.get(dt)
        if cached is None:
            h2, h6 = dt / 2, dt / 6
            s2, s3, s4, final = [], [], [], []
            for leak in self._w_leak_list:
                k1 = -leak * 1.0
                s2.append(1.0 + h2 * k1)
                k2 = -leak * s2[-1]
                s3.append(1.0 + h2 * k2)
                k3 = -leak * s3[-1]
                s4.append(1.0 + dt * k3)
                k4 = -leak * s4[-1]
                final.append(1.0 + h6 * (k1 + 2 * (k2 + k3) + k4))
            ab = np.zeros((2, self.n, 1))
            ab[0, :, 0] = final
            cached = self._leak_cache[dt] = ((s2, s3, s4), final, ab)
        return cached

    def _signals(self, y, x, yd, yd_dot, c, q):
        """``(z, mu, d_hat, alpha)`` at ``y``; ``alpha[-1]`` is ``m v`` (eq. 61 times m).

        ``c_i = W_i(t_k) . Phi_i`` and ``q_i = |Phi_i|^2``; ``W_i = a_i W_i(t_k) + b_i Phi_i``
        with ``a_i = 1`` at a sample time.
        """
        n, n2, n3, n4 = self.n, 2 * self.n, 3 * self.n, 4 * self.n
        aux, obs = self._aux, self._obs
        zs, mus, d_hats, alphas = [], [], [], []
        z_prev = mu_prev = alpha_prev = 0.0
        for i, (k, h, g, eps, p, l, gain, leak) in enumerate(self._step_gains):
            mu = y[i] if aux else 0.0
            if i == 0:
                z = x[0] - yd - mu
                od = yd_dot            # plays omega_1' (eq. 17)
            else:
                omega = y[n + i]
                z = x[i] - omega - mu
                od = (alpha_prev - omega) / eps
            gamma = z - y[n2 + i]
            d_hat = l * (gamma - y[n3 + i]) if obs else 0.0
            w_phi = c[i] + y[n4 + i] * q[i]
            alpha = -z_prev - k * z - w_phi - d_hat - h * mu - g * mu_prev + od
            zs.append(z)
            mus.append(mu)
            d_hats.append(d_hat)
            alphas.append(alpha)
            z_prev, mu_prev, alpha_prev = z, mu, alpha
        return zs, mus, d_hats, alphas

    def _rates(self, y, ac):
        """``dy/dt`` at ``y`` with the sample's inputs held; ``ac_i = a_i W_i(t_k) . Phi_i``.

        One pass over the steps i = 1..n (alpha_{i-1} feeds omega_i'), written for speed:
        this runs four times per sample.
        """
        x, x_next, yd, yd_dot, q, u_in = self._sample
        n, n2, n3, n4 = self.n, 2 * self.n, 3 * self.n, 4 * self.n
        aux, obs = self._aux, self._obs
        last = n - 1
        dy = [0.0] * (5 * n)
        z_prev = mu_prev = alpha_prev = 0.0
        for i, (k, h, g, eps, p, l, gain, leak) in enumerate(self._step_gains):
            if aux:
                mu = y[i]
                mu_next = y[i + 1] if i < last else 0.0
            else:
                mu = mu_next = 0.0
            if i == 0:
                z = x[0] - yd - mu
                od = yd_dot            # plays omega_1' in rho_1' (eq. 23)
            else:
                omega = y[n + i]
                z = x[i] - omega - mu
                od = (alpha_prev - omega) / eps
                dy[n + i] = od
            gamma = z - y[n2 + i]
            b = y[n4 + i]
            if aux:
                # mu_n' carries the input mismatch D(v(t - tau)) - D(v(t)) (eq. 9).
                dmu = mu_next - h * mu - g * mu_prev
                dy[i] = dmu + u_in if i == last else dmu
            if obs:
                d_hat = l * (gamma - y[n3 + i])
                dy[n2 + i] = p * gamma + x_next[i] - od - mu_next + h * mu + g * mu_prev
                dy[n3 + i] = -p * gamma + d_hat
            else:
                d_hat = 0.0
            dy[n4 + i] = gain * z - leak * b
            if i < last:
                w_phi = ac[i] + b * q[i]
                alpha_prev = -z_prev - k * z - w_phi - d_hat - h * mu - g * mu_prev + od
                z_prev, mu_prev = z, mu
        return dy

    # -- sampled-data stepping ------------------------------------------------
    def command(self, t: float, x) -> ControlOutput:
        """Compute ``v_k`` at sample time ``t`` from the plant state ``x``; records it.

        Call ``advance(dt)`` afterwards to integrate the controller's states
        over the sample period (``update`` does both).
        """
        x = list(map(float, x))
        if len(x) != self.n:
            raise ValueError(f"controller: state has {len(x)} entries, expected {self.n}")
        yd = self.reference(t)
        yd_dot = self.reference.derivative(t)
        stack = self._stacks[self._current]      # stack[0] = W, stack[1] <- Phi
        self.basis.cascade(x, out=stack[1])
        # c_i = W_i . Phi_i and q_i = |Phi_i|^2 in one call.
        c, q = np.einsum("kij,ij->ki", stack, stack[1]).tolist()
        if not self._initialised:
            self._initialise(x, yd, yd_dot, c, q)
        z, mu, d_hat, alpha = self._signals(self._y, x, yd, yd_dot, c, q)
        v = alpha[-1] / self._m
        dv = self.deadzone(v)
        self.record.record(t, dv)
        u_del = self.record.release(t)
        self._sample = (x, x[1:] + [self._m * v], yd, yd_dot, q, u_del - dv)
        self._c = c
        self.time = t
        return ControlOutput(v=v, z=z, mu=mu, d_hat=d_hat,
                             w_norm=list(map(math.sqrt, self._w_sq)), alpha=alpha[:-1],
                             u_delayed=u_del)

    def _initialise(self, x, yd, yd_dot, c, q):
        # gamma(0) = 0, so rho_i(0) = z_i(0) and D_hat_i(0) = 0; omega per the [reading] option.
        n = self.n
        y = self._y
        if self.gains.omega_init == "alpha":
            # alpha_{i-1}(0) depends on omega_{i-1}(0) and on D_hat_{i-1}(0) = 0: fill in order
            # i = 2..n, setting rho = z first so that every gamma (and D_hat) used is 0.
            for i in range(1, n):
                y[2 * n:3 * n] = self._signals(y, x, yd, yd_dot, c, q)[0]
                y[n + i] = self._signals(y, x, yd, yd_dot, c, q)[3][i - 1]
        y[2 * n:3 * n] = self._signals(y, x, yd, yd_dot, c, q)[0]
        self._initialised = True

    def advance(self, dt: float) -> None:
        """Integrate the controller's states over ``dt`` by RK4, the last command's inputs held."""
        if self._sample is None:
            raise RuntimeError("controller: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"controller: dt must be > 0, got {dt!r}")
        (a2, a3, a4), a_end, ab = self._leak_stages(dt)
        c = self._c
        f = self._rates
        y = self._y
        h2 = dt / 2
        k1 = f(y, c)                           # a_i = 1 at the sample time
        k2 = f([a + h2 * b for a, b in zip(y, k1)], list(map(mul, a2, c)))
        k3 = f([a + h2 * b for a, b in zip(y, k2)], list(map(mul, a3, c)))
        k4 = f([a + dt * b for a, b in zip(y, k3)], list(map(mul, a4, c)))
        h6 = dt / 6
        y = [a + h6 * (p + 2 * (q + r) + w) for a, p, q, r, w in zip(y, k1, k2, k3, k4)]
        n = self.n
        b = y[4 * n:]
        ab[1, :, 0] = b
        stacks, current = self._stacks, self._current
        # W <- a W + b Phi (two ufunc calls), into the other stack.
        products = np.multiply(stacks[current], ab, out=self._products)
        np.add(products[0], products[1], out=stacks[1 - current, 0])
        self._current = 1 - current
        self.W = stacks[1 - current, 0]
        # |a W + b Phi|^2 from scalars, so the norms cost no pass over W. Rounding can take
        # the sum a hair below 0 when W passes near 0: clamp, so sqrt never sees it.
        q = self._sample[4]
        self._w_sq = [max(ai * ai * w + 2 * ai * bi * ci + bi * bi * qi, 0.0)
                      for ai, bi, w, ci, qi in zip(a_end, b, self._w_sq, c, q)]
        y[4 * n:] = [0.0] * n
        self._y = y
        self._sample = None

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out

    def state_is_finite(self) -> bool:
        """Whether every controller state is finite.

        The weights are checked through their sum (one reduction): a sum of finite weights
        that overflows (|W| near 1e308) also counts as not finite.
        """
        return all(map(math.isfinite, self._y)) and math.isfinite(self.W.sum())
