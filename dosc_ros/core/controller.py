"""The paper's controller: adaptive neural DSC + disturbance observers + auxiliary system.

Written out in ``docs/algorithm.md`` (eqs. 9-68 of the paper). One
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
from .integrate import RK4, equal_steps, rk_step
from .parameters import MAX_RBF_CENTRES, MethodParameters, ParamSpec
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
    max_step : float, optional
        Longest RK4 step of :meth:`advance` (the sample period): a longer ``dt``
        (a real-time gap of several samples) is split into equal sub-steps no
        longer than it. One RK4 step over a gap is unstable once the gap passes
        about 2.8 eps_i (the DSC filters' time constant), e.g. 4 samples of
        10 ms with eps = 0.01. None: one step, whatever ``dt``.
    """

    def __init__(self, gains: PaperGains, deadzone, delay, reference,
                 max_step: float | None = None):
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
        if max_step is not None and not max_step > 0:
            raise ValueError(f"controller: max_step must be > 0, got {max_step!r}")
        self.max_step = max_step
        self._steps_for = (None, 1)     # (dt, equal_steps(dt, max_step)) of the last advance
        self.basis = RBFBasis(gains.rbf_centres, gains.rbf_width)
        self.N = self.basis.size
        # Where the state list's blocks (mu, omega, rho, phi, b, a) start: n, 2n, ...
        self._offsets = tuple(j * n for j in range(1, 6))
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
        self.set_gains(paper_gains_from_params(
            params, aux_enabled=self.gains.aux_enabled,
            observer_enabled=self.gains.observer_enabled))

    # -- state ----------------------------------------------------------------
    # Over one sample x is held, so Phi_i is constant and W_i stays in
    # span{W_i(t_k), Phi_i}: W_i = a_i W_i(t_k) + b_i Phi_i, a_i(t_k) = 1, b_i(t_k) = 0.
    # Integrating (a_i, b_i) is integrating W_i at the cost of two scalars. Every other
    # state is a scalar: the sample is integrated (integrate.rk_step, RK4) on one flat list
    #     y = [mu_1..mu_n, omega_1..omega_n, rho_1..rho_n, phi_1..phi_n, b_1..b_n, a_1..a_n]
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
        self._y = [0.0] * (5 * n) + [1.0] * n
        self._ab = np.zeros((2, n, 1))     # (a, b) of the last step, as columns
        self._a_end = None                 # the a of self._ab (a list)
        # Two (W, Phi) stacks: a sample reads one and writes the next W into the other.
        self._stacks = np.empty((2, 2, n, self.N))
        self._products = np.empty((2, n, self.N))
        self._product_rows = (self._products[0], self._products[1])
        # Views made once: (stack, its W, its Phi) for each of the two stacks.
        self._views = tuple((stack, stack[0], stack[1]) for stack in self._stacks)
        self._current = 0
        self.W = self._stacks[0, 0]
        self.W.fill(float(self.gains.W0))
        self._w_sq = np.einsum("ij,ij->i", self.W, self.W).tolist()
        self.record = DelayLine(self.delay)
        self._initialised = False
        self._sample = None
        self.time = None

    def _signals(self, y, x, yd, yd_dot, c, q):
        """``(z, mu, d_hat, alpha)`` at ``y``; ``alpha[-1]`` is ``m v`` (eq. 61 times m).

        ``c_i = W_i(t_k) . Phi_i`` and ``q_i = |Phi_i|^2``; ``W_i = a_i W_i(t_k) + b_i Phi_i``
        with ``a_i = 1`` at a sample time.
        """
        n, n2, n3, n4, _ = self._offsets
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

    def _rates(self, t, y, sample, c):
        """``dy/dt`` at ``y`` with the sample's inputs held (``t`` unused: nothing moves
        with time over a sample); ``c_i = W_i(t_k) . Phi_i``, so ``W_i . Phi_i`` is
        ``a_i c_i + b_i |Phi_i|^2``.

        One pass over the steps i = 1..n (alpha_{i-1} feeds omega_i'): the state equations
        of ``docs/algorithm.md``, integrated by :func:`~.integrate.rk_step`.
        """
        x, x_next, yd, yd_dot, q, u_in = sample
        n, n2, n3, n4, n5 = self._offsets
        aux, obs = self._aux, self._obs
        last = n - 1
        dy = [0.0] * (6 * n)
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
            a = y[n5 + i]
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
            dy[n5 + i] = -leak * a
            if i < last:
                w_phi = a * c[i] + b * q[i]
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
        stack, _, phi = self._views[self._current]
        self.basis.cascade(x, out=phi)
        # c_i = W_i . Phi_i and q_i = |Phi_i|^2 in one call.
        c, q = np.einsum("kij,ij->ki", stack, phi).tolist()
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
        """Integrate the controller's states over ``dt`` by RK4, the last command's inputs held.

        A ``dt`` longer than ``max_step`` is split into equal RK4 sub-steps no longer
        than it, the sample's inputs held (W . Phi follows the weights between them).
        """
        if self._sample is None:
            raise RuntimeError("controller: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"controller: dt must be > 0, got {dt!r}")
        if dt != self._steps_for[0]:    # every sample has the same dt: count its sub-steps once
            self._steps_for = (dt, equal_steps(dt, self.max_step))
        steps = self._steps_for[1]
        if steps == 1:
            self._advance_step(dt)
            return
        sample, h = self._sample, dt / steps
        for _ in range(steps):
            self._sample = sample
            self._advance_step(h)
            # The held Phi into the stack that now holds W (its Phi row is an old one).
            self._views[self._current][2][:] = self._views[1 - self._current][2]
            # The new weights times the held Phi: a W . Phi + b |Phi|^2.
            a_end, b_end = self._ab[:, :, 0].tolist()
            self._c = [a * c + b * q for a, c, b, q in zip(a_end, self._c, b_end, sample[4])]

    def _advance_step(self, dt: float) -> None:
        """One RK4 step of :meth:`advance` over ``dt``."""
        c = self._c
        sample = self._sample
        y = rk_step(self._rates, 0.0, self._y, dt, sample, c, tableau=RK4)
        n = self.n
        b, a_end = y[4 * n:5 * n], y[5 * n:]
        ab = self._ab
        # a_i' = -leak_i a_i from 1: the same a_i every sample of a run. Never 0 (RK4's
        # 1 - z + z^2/2 - z^3/6 + z^4/24 > 0.27), so == compares its bits (0.0 == -0.0).
        if a_end != self._a_end:
            ab[0, :, 0] = self._a_end = a_end
        ab[1, :, 0] = b
        current = self._current
        new_w = self._views[1 - current][1]
        # W <- a W + b Phi (two ufunc calls), into the other stack.
        np.multiply(self._views[current][0], ab, self._products)
        np.add(*self._product_rows, new_w)
        self._current = 1 - current
        self.W = new_w
        # |a W + b Phi|^2 from scalars, so the norms cost no pass over W. Rounding can take
        # the sum a hair below 0 when W passes near 0: clamp, so sqrt never sees it.
        q = sample[4]
        self._w_sq = [max(ai * ai * w + 2 * ai * bi * ci + bi * bi * qi, 0.0)
                      for ai, bi, w, ci, qi in zip(a_end, b, self._w_sq, c, q)]
        y[4 * n:] = [0.0] * n + [1.0] * n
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


def paper_gains_from_params(params: dict, **options) -> PaperGains:
    """The paper controller's gains from a (validated) flat parameter dict; ``options``
    (``aux_enabled``, ``observer_enabled``) switch parts of the method off."""
    return PaperGains(
        k=tuple(params["k"]), h=tuple(params["h"]), g=tuple(params["g"]),
        Lambda=tuple(params["Lambda"]), sigma=tuple(params["sigma"]), p=tuple(params["p"]),
        l=tuple(params["l"]), eps=tuple(params["eps"]), W0=params["W0"],
        m=params["deadzone.m"], rbf_centres=tuple(params["rbf.centres"]),
        rbf_width=params["rbf.width"], sigma_placement=params["sigma_placement"],
        omega_init=params["omega_init"], **options)


# --- the parameters of the paper's family (paper, no-compensation, no-observer) ----------
_C = ("controller",)


def _gain(name, default, what, length="n"):
    return ParamSpec(name, "double_array", default, what, _C, positive=True, length=length,
                     live=True)


def _rule_design(p):
    """The paper's conditions on the auxiliary gains h and g."""
    if "h" not in p or "g" not in p:
        return None
    h, g = list(p["h"]), list(p["g"])
    n = len(h)
    if len(g) != n - 1 or n < 2:
        return None
    for i in range(n):
        if i == 0:
            bound = abs(1 - g[0]) / 2
            text = "|1 - g_1|/2"
        elif i == n - 1:
            bound = abs(1 - g[n - 2]) / 2
            text = f"|1 - g_{n - 1}|/2"
        else:
            bound = (abs(1 - g[i]) + abs(1 - g[i - 1])) / 2
            text = f"(|1 - g_{i + 1}| + |1 - g_{i}|)/2"
        if not h[i] > bound:
            return "h", (f"design condition h_{i + 1} > {text} = {bound:g} fails "
                         f"(h_{i + 1} = {h[i]:g})")
    return None


#: The paper's gains (docs/algorithm.md), read by the three methods of its family.
PAPER_GROUP = MethodParameters("paper", "the paper's gains (methods paper, "
                                    "no-compensation, no-observer)", (
    _gain("k", [20.0, 30.0, 40.0], "surface gains k_i > 0"),
    _gain("h", [2.0, 4.0, 3.0], "auxiliary-system gains h_i > 0"),
    ParamSpec("g", "double_array", [1.0, 1.0], "auxiliary-system couplings g_1..g_{n-1}", _C,
              length="n-1", live=True),
    _gain("Lambda", [0.01, 0.02, 0.01], "weight-adaptation gains Lambda_i > 0 (times I)"),
    _gain("sigma", [5.0, 8.0, 15.0], "sigma-modification leak sigma_i > 0"),
    _gain("p", [8.0, 10.0, 15.0], "observer gains p_i > 0"),
    _gain("l", [20.0, 20.0, 50.0], "observer gains l_i > 0"),
    _gain("eps", [0.015, 0.01], "DSC filter time constants eps_2..eps_n > 0", length="n-1"),
), rules=(_rule_design,))

#: The smallest RBF width: the Gaussians use 1 / width**2, which must be a finite number.
MIN_RBF_WIDTH = 1e-150


def _rule_rbf(p):
    if "rbf.centres" in p and len(list(p["rbf.centres"])) == 0:
        return "rbf.centres", "must have at least one centre, got []"
    width = p.get("rbf.width")
    if width is not None and 0 < width < MIN_RBF_WIDTH:
        return "rbf.width", (f"must be >= {MIN_RBF_WIDTH:g} (1 / width**2 must be a finite "
                             f"number), got {width!r}")
    return None


def _rule_rbf_centres_bound(p):
    centres = p.get("rbf.centres")
    if centres is not None and len(list(centres)) > MAX_RBF_CENTRES:
        return "rbf.centres", (f"{len(list(centres))} centres (n x centres Gaussians four "
                               f"times a sample), more than the limit of {MAX_RBF_CENTRES:.0e}")
    return None


#: The RBF networks and the paper's two readings, shared by the paper's family and pade.
RBF_GROUP = MethodParameters("rbf", "RBF networks and readings of the paper (methods "
                                  "paper, no-compensation, no-observer, pade)", (
    ParamSpec("W0", "double", 0.1, "initial value of every RBF weight", _C),
    ParamSpec("rbf.centres", "double_array", [float(c) for c in range(-5, 6)],
              "RBF centres c_j (node j at c_j (1,...,1))", _C),
    ParamSpec("rbf.width", "double", 1.0, "RBF width eta > 0", _C, positive=True),
    ParamSpec("sigma_placement", "string", "outside",
              "[reading] weight law: outside = Lambda z Phi - sigma W; "
              "inside = Lambda (z Phi - sigma W)", _C, choices=("outside", "inside")),
    ParamSpec("omega_init", "string", "zero",
              "[reading] DSC filter initial value: zero (the paper's simulation) or "
              "alpha (omega_i(0) = alpha_{i-1}(0), eq. 11)", _C, choices=("zero", "alpha")),
), rules=(_rule_rbf, _rule_rbf_centres_bound))
