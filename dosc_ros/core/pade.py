"""A Padé-approximation design of the family the paper compares against (not [53] itself).

The paper contrasts its method with Padé-based adaptive neural backstepping
designs ([52], [53] in its references, whose text the project does not have).
This module is a design of that family, derived in ``docs/pade.md``:

1. the first-order Padé approximation ``e^(-tau s) ~ (1 - tau s/2) / (1 + tau s/2)``
   of the delay, applied to the dead-zone's linear part ``m v``
   (``D(v) = m v + d(v)``, ``m`` known, ``d`` bounded), becomes an extra state
   ``x_{n+1}' = -(2/tau) x_{n+1} + (4/tau) m v`` with
   ``m v(t - tau) ~ x_{n+1} - m v``;
2. adaptive neural DSC runs over the n + 1 steps of the extended system:
   surfaces ``z_1 = x_1 - y_d``, ``z_i = x_i - omega_i`` (``x_{n+1}`` the Padé
   state), first-order DSC filters ``omega_i`` between the steps, one RBF
   network with sigma-modification and one disturbance observer for each of
   the steps 1..n (whose dynamics hold the unknown ``f_i`` and ``d_i``); step
   n + 1 is the controller's own Padé state and has nothing unknown.

The term ``-m v`` that the approximation feeds straight into step n cannot be
cancelled there (that would make the command depend on itself through the
filter ``omega_{n+1}``); as in the family's designs it is left to a Young
inequality (``-z_n m v <= z_n^2/2 + m^2 v^2/2``), whence the ``1/2`` added to
``k_n``. The analysis of the family then needs a bounded input, which a
dead-zone does not give. Option ``form = half`` uses instead the exact
rewriting ``x_{n+1} - m v = x_{n+1}/2 - (tau/4) x_{n+1}'`` (from the Padé
state's own equation): step n asks ``alpha_n`` of ``x_{n+1}/2`` and only
``-(tau/4) x_{n+1}'`` is left to the inequality.

Sampled-data form (as the paper's controller): at sample ``t_k`` the command
``v_k`` is computed from ``x_k``, the Padé state and the controller's states,
with ``tau_k = tau(t_k)`` (for a time-varying delay the approximation uses the
delay at the current sample: a frozen-time Padé); then the controller's states
are integrated over the sample by RK4 with ``x_k``, the Padé state, ``y_d(t_k)``,
``dy_d/dt(t_k)`` and ``v_k`` held, and the Padé state is advanced exactly for
``v_k`` held (a first-order lag: ``x+ = 2 m v + exp(-2 dt / tau) (x - 2 m v)``),
which is stable for every ``tau > 0`` and ``dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controller import OMEGA_INITS, SIGMA_PLACEMENTS, ControlOutput
from .integrate import RK4, equal_steps, rk_step
from .parameters import MethodParameters, ParamSpec
from .rbf import RBFBasis

#: The parameters of the method, ``pade.<name>``, and what each is in the design.
PADE_PARAMETERS = ("k", "k_last", "Lambda", "sigma", "c", "l", "beta", "beta_last")
#: How step n takes the Padé state: the gain ``g`` of ``x_{n+1}`` in the design's step n.
PADE_FORMS = ("direct", "half")
FORM_GAINS = {"direct": 1.0, "half": 0.5}


@dataclass(frozen=True)
class PadeGains:
    """Gains and options of the Padé design for order ``n = len(k)``.

    Attributes
    ----------
    k : tuple of float, length n
        Surface gains ``k_1..k_n > 0`` (the paper's ``k_i`` for [53]).
    k_last : float
        Gain ``k_{n+1} > 0`` of the extra step (the Padé state); the paper prints none.
    Lambda, sigma : tuple of float, length n
        RBF weight-adaptation gains ``lambda_i`` and sigma-modification leaks ``sigma_i``.
    c, l : tuple of float, length n
        Disturbance-observer gains (the paper's ``c_i`` and ``l_i`` for [53], in the
        observer of the paper's own design, where they are ``p_i`` and ``l_i``).
    beta : tuple of float, length n - 1
        DSC filter time constants ``eps_2..eps_n`` (the paper's ``beta_1, beta_2``).
    beta_last : float
        Time constant ``eps_{n+1}`` of the filter of ``alpha_n``; the paper prints none.
    m : float
        The dead-zone slope, known to the controller.
    W0 : float
        Initial value of every RBF weight.
    rbf_centres, rbf_width
        The RBF basis (node j at ``c_j (1, ..., 1)``).
    sigma_placement, omega_init : str
        The same [reading] options as the paper's controller.
    form : str
        How step n takes the Padé state (``docs/pade.md``): ``direct`` (default, the
        family's construction) asks the virtual control ``alpha_n`` of ``x_{n+1}`` and
        leaves all of ``-m v`` to the Young inequality; ``half`` uses the exact rewriting
        ``x_n' = f_n + d_n + x_{n+1}/2 - (tau/4) x_{n+1}'`` and asks ``alpha_n`` of
        ``x_{n+1}/2``, leaving only ``-(tau/4) x_{n+1}'`` to the inequality.
    """

    k: tuple
    k_last: float
    Lambda: tuple
    sigma: tuple
    c: tuple
    l: tuple
    beta: tuple
    beta_last: float
    m: float = 1.0
    W0: float = 0.1
    rbf_centres: tuple = tuple(float(c) for c in range(-5, 6))
    rbf_width: float = 1.0
    sigma_placement: str = "outside"
    omega_init: str = "zero"
    form: str = "direct"

    @property
    def n(self) -> int:
        return len(self.k)

    def check(self) -> None:
        """Raise ValueError naming the first gain that breaks a rule."""
        n = self.n
        if n < 2:
            raise ValueError(f"pade.k: the plant order n must be >= 2, got {n} entries")
        for name, want in (("Lambda", n), ("sigma", n), ("c", n), ("l", n), ("beta", n - 1)):
            values = getattr(self, name)
            if len(values) != want:
                raise ValueError(f"pade.{name}: must have {want} entries (n = {n}), "
                                 f"got {len(values)}")
        for name in PADE_PARAMETERS:
            values = getattr(self, name)
            if not isinstance(values, tuple):
                if not (math.isfinite(values) and values > 0):
                    raise ValueError(f"pade.{name}: must be finite and > 0, got {values!r}")
                continue
            for j, value in enumerate(values):
                if not (math.isfinite(value) and value > 0):
                    raise ValueError(f"pade.{name}: every entry must be finite and > 0, got "
                                     f"{value!r} at index {j}")
        if not (math.isfinite(self.m) and self.m > 0):
            raise ValueError(f"deadzone.m: must be > 0, got {self.m!r}")
        if self.sigma_placement not in SIGMA_PLACEMENTS:
            raise ValueError(f"sigma_placement: must be one of {SIGMA_PLACEMENTS}, got "
                             f"{self.sigma_placement!r}")
        if self.form not in PADE_FORMS:
            raise ValueError(f"pade.form: must be one of {PADE_FORMS}, got {self.form!r}")
        if self.omega_init not in OMEGA_INITS:
            raise ValueError(f"omega_init: must be one of {OMEGA_INITS}, got "
                             f"{self.omega_init!r}")


def pade_gains_from_params(params: dict) -> PadeGains:
    """The :class:`PadeGains` of a (validated) flat parameter dict."""
    return PadeGains(
        k=tuple(params["pade.k"]), k_last=float(params["pade.k_last"]),
        Lambda=tuple(params["pade.Lambda"]), sigma=tuple(params["pade.sigma"]),
        c=tuple(params["pade.c"]), l=tuple(params["pade.l"]), beta=tuple(params["pade.beta"]),
        beta_last=float(params["pade.beta_last"]), m=float(params["deadzone.m"]),
        W0=float(params["W0"]), rbf_centres=tuple(params["rbf.centres"]),
        rbf_width=float(params["rbf.width"]), sigma_placement=params["sigma_placement"],
        omega_init=params["omega_init"], form=params["pade.form"])


def pade_state_step(x_pade: float, drive: float, tau: float, dt: float) -> float:
    """The Padé state after ``dt`` with its input ``drive`` (``m v``) held: exact.

    ``x' = -(2/tau) x + (4/tau) drive`` gives
    ``x(dt) = 2 drive + exp(-2 dt / tau) (x(0) - 2 drive)``.

    Raises
    ------
    ValueError
        For ``tau <= 0`` (the approximation needs a positive delay) or ``dt <= 0``.
    """
    if not tau > 0:
        raise ValueError(f"tau: the Padé approximation needs tau > 0, got {tau!r}")
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    target = 2.0 * drive
    return target + math.exp(-2.0 * dt / tau) * (x_pade - target)


class PadeController:
    """Sampled-data form of the Padé design (see the module docstring and ``docs/pade.md``).

    Parameters
    ----------
    gains : PadeGains
    delay : delay object
        ``tau(t) > 0``, known to the controller.
    reference : reference object
        ``y_d(t)`` with ``derivative(t)``.
    max_step : float, optional
        Longest RK4 step of :meth:`advance` (the sample period): a longer ``dt`` (a
        real-time gap of several samples) is split into equal sub-steps no longer than
        it, as in the paper's controller (one RK4 step over a gap of several filter
        time constants is unstable). None: one step, whatever ``dt``.

    Notes
    -----
    The flat state list ``y`` holds, for the steps, ``omega_2..omega_{n+1}`` (n),
    ``rho_1..rho_n``, ``phi_1..phi_n`` (the observers) and ``a_1..a_n``,
    ``b_1..b_n``: over one sample ``x`` is held, so ``Phi_i`` is constant and the
    weight law keeps ``W_i = a_i W_i(t_k) + b_i Phi_i`` (``a_i = 1``, ``b_i = 0`` at
    each sample time); RK4 on ``(a_i, b_i)`` is RK4 on ``W_i``.
    """

    def __init__(self, gains: PadeGains, delay, reference, max_step: float | None = None):
        gains.check()
        if max_step is not None and not max_step > 0:
            raise ValueError(f"pade: max_step must be > 0, got {max_step!r}")
        self.gains = gains
        self.n = gains.n
        self.delay = delay
        self.reference = reference
        self.max_step = max_step
        self.basis = RBFBasis(gains.rbf_centres, gains.rbf_width)
        self.N = self.basis.size
        self._set_gain_arrays()
        self.reset()

    # -- configuration --------------------------------------------------------
    def _set_gain_arrays(self) -> None:
        g = self.gains
        n = self.n
        self._m = float(g.m)
        # The Young term of -z_n m v adds 1/2 to k_n (module docstring).
        self._k = [float(v) for v in g.k[:-1]] + [float(g.k[-1]) + 0.5]
        self._k_last = float(g.k_last)
        self._g_last = FORM_GAINS[g.form]
        self._eps = [float(v) for v in g.beta] + [float(g.beta_last)]   # eps_2..eps_{n+1}
        self._c_obs = [float(v) for v in g.c]
        self._l_obs = [float(v) for v in g.l]
        self._w_gain = [float(v) for v in g.Lambda]
        sig = [float(v) for v in g.sigma]
        self._w_leak = sig if g.sigma_placement == "outside" else \
            [a * b for a, b in zip(self._w_gain, sig)]
        self._steps = tuple(zip(range(n), self._k, self._c_obs, self._l_obs, self._w_gain,
                                self._w_leak))

    def set_gains(self, gains: PadeGains) -> None:
        """Replace gains between samples (live tuning); states are kept.

        The order n, the RBF basis, the form and the initial-value option cannot change.
        """
        gains.check()
        if gains.n != self.n or tuple(gains.rbf_centres) != tuple(self.gains.rbf_centres) \
                or gains.rbf_width != self.gains.rbf_width:
            raise ValueError("pade: n and the RBF basis cannot change while running")
        for name in ("form", "omega_init"):
            if getattr(gains, name) != getattr(self.gains, name):
                label = "pade.form" if name == "form" else name
                raise ValueError(f"{label}: cannot change while running")
        self.gains = gains
        self._set_gain_arrays()

    def set_parameters(self, params: dict) -> None:
        """Apply a (validated) flat parameter dict's ``pade.*`` gains between samples."""
        self.set_gains(pade_gains_from_params(params))

    # -- state ----------------------------------------------------------------
    def reset(self) -> None:
        """Initial values: omega per option, gamma = 0, phi = 0, W = W0, Padé state 0."""
        n = self.n
        self._y = [0.0] * (5 * n)
        self._y[3 * n:4 * n] = [1.0] * n
        self.W = np.full((n, self.N), float(self.gains.W0))
        self._phi = np.empty((n, self.N))
        self.x_pade = 0.0
        self._initialised = False
        self._sample = None
        self.time = None

    @property
    def weights(self) -> np.ndarray:
        """``W_hat``, shape (n, N) (a copy)."""
        return self.W.copy()

    @property
    def state(self) -> np.ndarray:
        """omega_2..omega_{n+1}, rho, phi, the Padé state, then the weights (row-major)."""
        n = self.n
        return np.concatenate([np.asarray(self._y[:3 * n] + [self.x_pade], dtype=float),
                               self.W.ravel()])

    def state_is_finite(self) -> bool:
        """Whether every controller state is finite (weights through their sum)."""
        return (all(map(math.isfinite, self._y)) and math.isfinite(self.x_pade)
                and math.isfinite(float(self.W.sum())))

    # -- the design's signals ---------------------------------------------------
    def _signals(self, y, x, xp, yd, yd_dot, c, q, tau):
        """Every signal at the flat state ``y`` with ``x``, the Padé state ``xp`` held.

        Returns
        -------
        z : list, length n + 1
        d_hat, gamma, alpha, omega_dot : lists, length n (``omega_dot[0]`` is ``dy_d/dt``,
            ``omega_dot[i]`` is ``omega_{i+1}'``)
        omega_dot_last : float
            ``omega_{n+1}'``.
        mv : float
            ``m v`` (the command times the dead-zone slope).
        """
        n, n2, n3, n4 = self.n, 2 * self.n, 3 * self.n, 4 * self.n
        z, d_hat, gamma, alpha, omega_dot = [], [], [], [], []
        z_prev = alpha_prev = 0.0
        for i, k, _c, l_obs, _gain, _leak in self._steps:
            if i == 0:
                zi = x[0] - yd
                od = yd_dot
            else:
                omega = y[i - 1]
                zi = x[i] - omega
                od = (alpha_prev - omega) / self._eps[i - 1]
            gi = zi - y[n + i]
            dh = l_obs * (gi - y[n2 + i])
            w_phi = y[n3 + i] * c[i] + y[n4 + i] * q[i]
            ai = -z_prev - k * zi - w_phi - dh + od
            z.append(zi)
            d_hat.append(dh)
            gamma.append(gi)
            alpha.append(ai)
            omega_dot.append(od)
            z_prev, alpha_prev = zi, ai
        omega_last = y[n - 1]
        z_last = xp - omega_last
        g_last = self._g_last
        # omega_{n+1} filters alpha_n / g: step n asks alpha_n of g x_{n+1}.
        od_last = (alpha_prev / g_last - omega_last) / self._eps[n - 1]
        z.append(z_last)
        mv = 0.25 * tau * ((2.0 / tau) * xp - g_last * z_prev - self._k_last * z_last
                           + od_last)
        return z, d_hat, gamma, alpha, omega_dot, od_last, mv

    def _held_rates(self, t, y, *sample):
        """:meth:`_rates` in :func:`~.integrate.rk_step`'s form (``t`` unused: the
        sample's inputs are held)."""
        return self._rates(y, *sample)

    def _rates(self, y, x, xp, yd, yd_dot, c, q, tau, mv):
        """``dy/dt`` at ``y`` with the sample's inputs (and ``m v``) held."""
        n, n2, n3, n4 = self.n, 2 * self.n, 3 * self.n, 4 * self.n
        z, d_hat, gamma, _, omega_dot, od_last, _ = self._signals(y, x, xp, yd, yd_dot, c, q,
                                                                  tau)
        dy = [0.0] * (5 * n)
        last = n - 1
        for i, _k, c_obs, _l, gain, leak in self._steps:
            if i > 0:
                dy[i - 1] = omega_dot[i]
            # The known part of z_i': x_{i+1} - omega_i' (at step n: x_{n+1} - m v - omega_n').
            known = (xp - mv if i == last else x[i + 1]) - omega_dot[i]
            dy[n + i] = c_obs * gamma[i] + known
            dy[n2 + i] = -c_obs * gamma[i] + d_hat[i]
            dy[n3 + i] = -leak * y[n3 + i]
            dy[n4 + i] = gain * z[i] - leak * y[n4 + i]
        dy[n - 1] = od_last
        return dy

    # -- sampled-data stepping ------------------------------------------------
    def command(self, t: float, x) -> ControlOutput:
        """Compute ``v_k`` at sample time ``t`` from the plant state ``x``.

        Call ``advance(dt)`` afterwards (``update`` does both).
        """
        x = list(map(float, x))
        if len(x) != self.n:
            raise ValueError(f"pade: state has {len(x)} entries, expected {self.n}")
        tau = float(self.delay(t))
        if not tau > 0:
            raise ValueError(f"tau: the Padé approximation needs tau > 0, got {tau!r} at "
                             f"t = {t:g}")
        yd = self.reference(t)
        yd_dot = self.reference.derivative(t)
        phi = self.basis.cascade(x, out=self._phi)
        c = np.einsum("ij,ij->i", self.W, phi).tolist()
        q = np.einsum("ij,ij->i", phi, phi).tolist()
        if not self._initialised:
            self._initialise(x, yd, yd_dot, c, q, tau)
        z, d_hat, _, alpha, _, _, mv = self._signals(self._y, x, self.x_pade, yd, yd_dot, c,
                                                     q, tau)
        v = mv / self._m
        self._sample = (x, self.x_pade, yd, yd_dot, c, q, tau, mv)
        self.time = t
        w_norm = np.sqrt(np.einsum("ij,ij->i", self.W, self.W)).tolist()
        return ControlOutput(
            v=v, z=z[:-1], mu=[0.0] * self.n, d_hat=d_hat, w_norm=w_norm, alpha=alpha[:-1],
            u_delayed=self.x_pade - mv,
            extras={"x_pade": self.x_pade, "z_pade": z[-1], "alpha_last": alpha[-1],
                    "tau_pade": tau})

    def _initialise(self, x, yd, yd_dot, c, q, tau) -> None:
        # gamma(0) = 0 (rho_i(0) = z_i(0), so D_hat_i(0) = 0); omega per the option.
        n = self.n
        y = self._y
        if self.gains.omega_init == "alpha":
            # omega_{i+1}(0) = alpha_i(0), in order i = 1..n, with rho = z before each alpha.
            for i in range(n):
                y[n:2 * n] = self._signals(y, x, self.x_pade, yd, yd_dot, c, q, tau)[0][:n]
                y[i] = self._signals(y, x, self.x_pade, yd, yd_dot, c, q, tau)[3][i]
        y[n:2 * n] = self._signals(y, x, self.x_pade, yd, yd_dot, c, q, tau)[0][:n]
        self._initialised = True

    def advance(self, dt: float) -> None:
        """Integrate the states over ``dt`` (RK4; the Padé state exactly), inputs held.

        A ``dt`` longer than ``max_step`` is split into equal RK4 sub-steps no longer
        than it, the sample's inputs held; the Padé state takes its exact step over ``dt``.
        """
        if self._sample is None:
            raise RuntimeError("pade: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"pade: dt must be > 0, got {dt!r}")
        sample = self._sample
        _, xp, _, _, _, _, tau, mv = sample
        steps = equal_steps(dt, self.max_step)
        for _ in range(steps):
            self._sample = sample
            self._advance_step(dt / steps)
        self.x_pade = pade_state_step(xp, mv, tau, dt)
        self._sample = None

    def _advance_step(self, dt: float) -> None:
        """One RK4 step of the steps' states over ``dt`` on the held sample."""
        y = rk_step(self._held_rates, 0.0, self._y, dt, *self._sample, tableau=RK4)
        n = self.n
        a = np.asarray(y[3 * n:4 * n])[:, None]
        b = np.asarray(y[4 * n:])[:, None]
        self.W = a * self.W + b * self._phi
        y[3 * n:4 * n] = [1.0] * n
        y[4 * n:] = [0.0] * n
        self._y = y

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out


# --- the Padé comparator's parameters (docs/pade.md): the gains the paper
# prints for [53] in Example 1, mapped onto this design; k_last, beta_last it does not print.
_C = ("controller",)
PADE_GROUP = MethodParameters("pade", "the Padé comparator (method pade)", (
    ParamSpec("pade.k", "double_array", [20.0, 30.0, 40.0],
              "pade: surface gains k_1..k_n > 0 (the paper's k_i for [53])", _C, positive=True,
              length="n", live=True),
    ParamSpec("pade.k_last", "double", 40.0,
              "pade: gain k_{n+1} > 0 of the extra (Padé-state) step; not printed by the paper "
              "(default: k_n)", _C, positive=True, live=True),
    ParamSpec("pade.Lambda", "double_array", [0.01, 0.02, 0.01],
              "pade: RBF weight-adaptation gains lambda_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.sigma", "double_array", [5.0, 8.0, 15.0],
              "pade: sigma-modification leaks sigma_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.c", "double_array", [8.0, 10.0, 15.0],
              "pade: disturbance-observer gains c_i > 0 (the paper's c_i for [53])", _C,
              positive=True, length="n", live=True),
    ParamSpec("pade.l", "double_array", [20.0, 20.0, 50.0],
              "pade: disturbance-observer gains l_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.beta", "double_array", [0.015, 0.01],
              "pade: DSC filter time constants eps_2..eps_n > 0 (the paper's beta_1, beta_2)",
              _C, positive=True, length="n-1", live=True),
    ParamSpec("pade.form", "string", "direct",
              "pade: how step n takes the Padé state: direct (the family's construction: "
              "alpha_n asked of x_{n+1}, all of -m v left to a Young inequality) or half "
              "(x_n' = f_n + x_{n+1}/2 - (tau/4) x_{n+1}': alpha_n asked of x_{n+1}/2)", _C,
              choices=("direct", "half")),
    ParamSpec("pade.beta_last", "double", 0.01,
              "pade: time constant eps_{n+1} > 0 of the filter of alpha_n; not printed by the "
              "paper (default: beta_{n-1})", _C, positive=True, live=True),
))
