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
    # RK4 on (a_i, b_i) is RK4 on W_i at the cost of two scalars, and every
    # other state is a scalar: the sample is integrated on one flat list
    #     y = [mu_1..mu_n, omega_1..omega_n, rho_1..rho_n, phi_1..phi_n, a_1..a_n, b_1..b_n]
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
        self._y = [0.0] * (4 * n) + [1.0] * n + [0.0] * n
        self.W = np.full((n, self.N), float(self.gains.W0))
        self._w_sq = np.einsum("ij,ij->i", self.W, self.W).tolist()
        self.record = DelayLine(self.delay)
        self._initialised = False
        self._held = None
        self.time = None

    def _evaluate(self, y, held, rates: bool):
        """The signals at ``y`` with the sample's inputs ``held``; with ``rates``, dy/dt.

        ``held = (x, yd, yd_dot, c, q, v, dv, u_del)`` where ``c_i = W_i(t_k) . Phi_i``
        and ``q_i = |Phi_i|^2``. Returns ``dy`` or ``(z, mu, d_hat, alpha)``.
        """
        n = self.n
        x, yd, yd_dot, c, q, v, dv, u_del = held
        k, h, g, eps, l, p = self._k, self._h, self._g, self._eps, self._l, self._p
        aux, obs = self._aux, self._obs
        gain, leak = self._w_gain_list, self._w_leak_list
        n2, n3, n4, n5 = 2 * n, 3 * n, 4 * n, 5 * n
        dy = [0.0] * (6 * n) if rates else None
        zs, mus, d_hats, alphas = [], [], [], []
        z_prev = mu_prev = alpha_prev = 0.0
        for i in range(n):
            mu = y[i] if aux else 0.0
            if i == 0:
                z = x[0] - yd - mu
                od = yd_dot            # plays omega_1' in rho_1' (eq. 23)
            else:
                omega = y[n + i]
                z = x[i] - omega - mu
                od = (alpha_prev - omega) / eps[i]
            gamma = z - y[n2 + i]
            d_hat = l[i] * (gamma - y[n3 + i]) if obs else 0.0
            w_phi = y[n4 + i] * c[i] + y[n5 + i] * q[i]
            # alpha_n is m v (eq. 61 before dividing by m).
            alpha = -z_prev - k[i] * z - w_phi - d_hat - h[i] * mu - g[i] * mu_prev + od
            if rates:
                mu_next = (y[i + 1] if aux else 0.0) if i < n - 1 else 0.0
                if aux:
                    dmu = mu_next - h[i] * mu - g[i] * mu_prev
                    dy[i] = dmu + (u_del - dv if i == n - 1 else 0.0)
                if i > 0:
                    dy[n + i] = od
                if obs:
                    x_next = x[i + 1] if i < n - 1 else self._m * v
                    dy[n2 + i] = p[i] * gamma + x_next - od - mu_next + h[i] * mu \
                        + g[i] * mu_prev
                    dy[n3 + i] = -p[i] * gamma + d_hat
                dy[n4 + i] = -leak[i] * y[n4 + i]
                dy[n5 + i] = gain[i] * z - leak[i] * y[n5 + i]
            else:
                zs.append(z)
                mus.append(mu)
                d_hats.append(d_hat)
                alphas.append(alpha)
            z_prev, mu_prev, alpha_prev = z, mu, alpha
        return dy if rates else (zs, mus, d_hats, alphas)

    # -- sampled-data stepping ------------------------------------------------
    def command(self, t: float, x) -> ControlOutput:
        """Compute ``v_k`` at sample time ``t`` from the plant state ``x``; records it.

        Call ``advance(dt)`` afterwards to integrate the controller's states
        over the sample period (``update`` does both).
        """
        x = [float(v) for v in x]
        if len(x) != self.n:
            raise ValueError(f"controller: state has {len(x)} entries, expected {self.n}")
        yd = self.reference(t)
        yd_dot = self.reference.derivative(t)
        Phi = self.basis.cascade(x)
        c = np.einsum("ij,ij->i", self.W, Phi).tolist()
        q = np.einsum("ij,ij->i", Phi, Phi).tolist()
        held = [x, yd, yd_dot, c, q, 0.0, 0.0, 0.0]
        if not self._initialised:
            self._initialise(held)
        z, mu, d_hat, alpha = self._evaluate(self._y, held, rates=False)
        v = alpha[-1] / self._m
        dv = self.deadzone(v)
        self.record.record(t, dv)
        u_del = self.record.release(t)
        held[5:] = v, dv, u_del
        self._held = held
        self._phi = Phi
        self.time = t
        return ControlOutput(v=v, z=z, mu=mu, d_hat=d_hat,
                             w_norm=[math.sqrt(s) for s in self._w_sq], alpha=alpha[:-1],
                             u_delayed=u_del)

    def _initialise(self, held):
        # gamma(0) = 0, so rho_i(0) = z_i(0); omega per the [reading] option.
        n = self.n
        if self.gains.omega_init == "alpha":
            # alpha_{i-1}(0) depends on omega_{i-1}(0): fill in order i = 2..n.
            for i in range(1, n):
                self._y[n + i] = self._evaluate(self._y, held, rates=False)[3][i - 1]
        z = self._evaluate(self._y, held, rates=False)[0]
        self._y[2 * n:3 * n] = z
        self._initialised = True

    def advance(self, dt: float) -> None:
        """Integrate the controller's states over ``dt`` by RK4, the last command's inputs held."""
        if self._held is None:
            raise RuntimeError("controller: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"controller: dt must be > 0, got {dt!r}")
        held = self._held
        f = self._evaluate
        y = self._y
        h2 = dt / 2
        k1 = f(y, held, True)
        k2 = f([a + h2 * b for a, b in zip(y, k1)], held, True)
        k3 = f([a + h2 * b for a, b in zip(y, k2)], held, True)
        k4 = f([a + dt * b for a, b in zip(y, k3)], held, True)
        h6 = dt / 6
        y = [a + h6 * (p + 2 * (q + r) + w) for a, p, q, r, w in zip(y, k1, k2, k3, k4)]
        n = self.n
        a, b = y[4 * n:5 * n], y[5 * n:]
        ab = np.array(y[4 * n:]).reshape(2, n, 1)
        self.W = ab[0] * self.W + ab[1] * self._phi
        # |a W + b Phi|^2 from scalars, so the norms cost no pass over W.
        c, q = held[3], held[4]
        self._w_sq = [ai * ai * w + 2 * ai * bi * ci + bi * bi * qi
                      for ai, bi, w, ci, qi in zip(a, b, self._w_sq, c, q)]
        y[4 * n:5 * n] = [1.0] * n
        y[5 * n:] = [0.0] * n
        self._y = y
        self._held = None

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out

    def state_is_finite(self) -> bool:
        """Whether every controller state is finite."""
        return all(math.isfinite(v) for v in self._y) and bool(np.isfinite(self.W).all())
