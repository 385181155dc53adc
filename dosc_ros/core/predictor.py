"""Predictor feedback for long input delays (beyond the paper; ``docs/predictor.md``).

At each sample ``t`` the controller

1. estimates the lumped terms ``F_i = f_i + d_i`` with an observer driven by
   the applied (delayed) torque (:mod:`dosc_ros.core.lumped_observer`);
2. fits the state-linear model ``M_i(zeta) = theta_i . [1, zeta_1..zeta_i] + delta_i``
   to them by recursive least squares with forgetting (:mod:`dosc_ros.core.rls`),
   ``delta_i`` being the current residual, held over the horizon;
3. finds the arrival time ``sigma(t)`` of the command it is about to issue
   (:mod:`dosc_ros.core.arrival`);
4. predicts ``P = x(sigma)`` by integrating the model from ``x(t)`` over
   ``[t, sigma]`` with the torques already committed (RK4, equal steps of at
   most ``max_step``, the torque averaged exactly over each step);
5. runs dynamic surface control on ``P`` in arrival time and inverts the
   dead-zone, so that the torque that arrives at ``sigma`` is ``u_c``.

An optional identification phase (open-loop multisine, for plants declared
open-loop stable only) excites the plant before the feedback starts.

With ``disturbance_model: ar`` the residual ``delta_i`` is forecast over the horizon
(:mod:`dosc_ros.core.forecaster`) instead of held.

The oracle variant is given the plant's true ``f``: ``M_i = f_i + delta_i``. It is
not an admissible controller, and not a bound on what a predictor can do (a
predictor that forecasts the residual, or whose model absorbs a disturbance that
shares the reference's period, does better than the oracle that holds it).

No stability proof comes with this method. The controller's own states are
integrated by forward Euler over each sample (as in the doc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .arrival import CommittedInput, arrival_rate, arrival_time
from .components import (make_deadzone_from_params, make_delay_from_params,
                         make_plant_from_params, make_reference_from_params)
from .controller import ControlOutput, sub_step_count
from .forecaster import ARForecaster
from .harmonic import HarmonicForecaster, frequencies_by_channel
from .lumped_observer import LumpedObserver
from .parameters import ConfigError
from .model_errors import ModelDomainError
from .plant_registry import PlantReferenceError, nominal_plant
from .predictor_params import PREDICTOR_SPECS
from .rls import DeclaredBasisRLS, StateLinearRLS

#: Settings that may change on a running controller (the others need a new run).
LIVE_SETTINGS = ("k", "eps", "b", "observer_gain", "rls_gamma", "rls_forgetting", "max_step")


@dataclass(frozen=True)
class PredictorSettings:
    """Gains and options of the predictor controller for order ``n = len(k)``.

    Attributes
    ----------
    k : tuple of float, length n
        Surface gains ``k_i > 0``.
    eps : tuple of float, length n - 1
        DSC filter time constants ``eps_2..eps_n > 0`` (s, in arrival time).
    b : float
        The plant's input gain (known to the controller), nonzero.
    observer_gain : float
        ``l > 0`` of the lumped-term observer and the regressor filter (1/s).
    observer_startup_gain, observer_startup_time : float
        A gain ``>= 0`` (1/s) the observer and filters use over the first
        ``observer_startup_time >= 0`` seconds from the first sample instead of
        ``observer_gain`` (0: off). A plant that escapes open loop needs its first
        commands on a converged estimate: ``l = 20`` lags by 50 ms.
    rls_gamma, rls_forgetting, rls_initial_covariance : float
        ``gamma > 0``, ``beta >= 0`` (1/s), ``Gamma_i(0) = g0 I`` with ``g0 > 0``.
    max_step : float
        Largest RK4 step of the prediction (s), > 0.
    identification : bool
        Run the open-loop identification phase first.
    identification_time : float
        Its length (s).
    identification_amplitude : float
        ``A`` in ``u_c = A sum_j sin(w_j t)``.
    identification_frequencies : tuple of float
        The ``w_j`` (rad/s).
    plant_open_loop_stable : bool
        The configuration's declaration that the plant is stable with ``u = 0``;
        the identification phase is refused without it.
    applied_input : str
        ``measured``: the lumped-term observer is driven by the torque the plant
        reports it applied (``advance(dt, applied_input=u)``); ``committed``: by
        the controller's own record of what the actuator releases. The two are
        the same value when every torque arrives in time.
    fast_prediction : bool
        Use the closed-form composition of the affine RK4 steps (same numbers as
        the step loop to round-off) instead of the loop.
    disturbance_model : str
        ``hold``: the residual ``r = F_hat - f_hat`` is held constant over the
        horizon; ``ar``: it is forecast by :class:`~dosc_ros.core.forecaster.ARForecaster`
        (per channel, where its back-test beats the hold).
    ar_order, ar_window, ar_sample_period, ar_refit_period, ar_ridge, ar_backtest_origins
        The forecaster's AR order ``p >= 1``, fitting window (s), sampling and
        refit periods (s), relative ridge weight ``>= 0`` and back-test length.
    ar_lag_correction : bool
        Advance the forecast by the observer's lag ``1 / l``.
    ar_blend_time : float
        Time (s) over which a channel blends between hold and forecast when its
        back-test's verdict changes (0: at once).
    regressor_mask : tuple of float
        A user-given basis for the least squares: ``n (n + 1)`` entries 0 or 1, row
        ``i`` (constant, ``x_1..x_n``) saying which regressors ``F_i``'s model uses
        (within the strict-feedback pattern); empty: every one of ``1, x_1..x_i``.
    basis : str
        ``generic``: the state-linear regressors ``1, x_1..x_i`` (with ``regressor_mask``);
        ``declared``: the plant's declared regressor functions ``1, phi_i(x)``
        (:class:`~dosc_ros.core.basis.RegressorBasis`), filtered by the observer's filter,
        and the prediction integrates that nonlinear model.
    model_input_clamp : bool
        With ``basis: declared``: the model is evaluated at the state clipped to the box
        of the states seen so far (the fit says nothing beyond it; ``exp(-x3)`` on
        Example 1 extrapolates to overflow).
    recovery_time : float
        ``T > 0``: the DSC tracks a recovery reference ``y_d + w`` instead of ``y_d``, with
        ``w(s) = (a + b (s - s0)) exp(-(s - s0) / T)`` in arrival time from the first
        sample's ``s0 = sigma``, ``a``, ``b`` chosen so that ``y_d + w`` starts at the
        predicted output and its predicted rate (``P_1``, ``P_2 + M_1(P)``): the surfaces
        start at 0 and the reference reaches ``y_d`` smoothly. 0: off.
    prediction_integrator : str
        ``rk4`` (the step loop, or its closed form for the affine model) or ``rosenbrock``:
        the two-stage L-stable linearly implicit method ROS2 with a finite-difference
        Jacobian (:func:`predict_rosenbrock`), for a nonlinear model (the oracle's true f,
        ``basis: declared``) predicted where it is stiff.
    recovery_torque_bound : float
        ``U > 0``: the recovery mode (:meth:`PredictorController._recovery_command`) replaces
        the DSC while the predicted state is outside the region, with its torque bounded by
        ``U``; 0: off.
    recovery_region : float
        ``r > 0``: the recovery mode is active while ``|P_i - a_{i-1}| > r`` for some
        ``i < n`` (``a_0 = y_d``, ``a_i`` its cascade's targets), and hands back to the DSC
        once the prediction is inside ``r / 2`` (hysteresis).
    """

    k: tuple = (3.0, 3.0, 3.0)
    eps: tuple = (0.02, 0.02)
    b: float = 1.0
    observer_gain: float = 20.0
    observer_startup_gain: float = 0.0
    observer_startup_time: float = 0.0
    rls_gamma: float = 1.0
    rls_forgetting: float = 0.2
    rls_initial_covariance: float = 100.0
    max_step: float = 0.005
    identification: bool = False
    identification_time: float = 6.0
    identification_amplitude: float = 2.0
    identification_frequencies: tuple = (1.1, 2.3, 3.7)
    plant_open_loop_stable: bool = False
    applied_input: str = "measured"
    fast_prediction: bool = True
    disturbance_model: str = "hold"
    ar_order: int = 6
    ar_window: float = 10.0
    ar_sample_period: float = 0.1
    ar_refit_period: float = 0.1
    ar_ridge: float = 1e-8
    ar_backtest_origins: int = 20
    ar_lag_correction: bool = True
    ar_blend_time: float = 0.0
    harmonic_frequencies: tuple = ()
    harmonic_forgetting_time: float = 10.0
    harmonic_ridge: float = 1e-9
    harmonic_gate: float = 0.1
    harmonic_warmup: float = 0.1
    model_filter: str = "euler"
    regressor_mask: tuple = ()
    basis: str = "generic"
    model_input_clamp: bool = False
    recovery_time: float = 0.0
    prediction_integrator: str = "rk4"
    recovery_torque_bound: float = 0.0
    recovery_region: float = 1.0

    @property
    def n(self) -> int:
        return len(self.k)

    def mask(self):
        """The least squares' regressor mask ``(n, n + 1)``, or None for the full pattern."""
        if not self.regressor_mask:
            return None
        n = self.n
        values = np.asarray(self.regressor_mask, dtype=float)
        if values.size != n * (n + 1) or not np.isin(values, (0.0, 1.0)).all():
            raise ValueError(f"must be {n * (n + 1)} entries 0 or 1, got "
                             f"{list(self.regressor_mask)!r}")
        mask = values.reshape(n, n + 1).astype(bool)
        if (mask & ~np.tri(n, n + 1, k=1, dtype=bool)).any():
            raise ValueError("row i may use only the constant and x_1..x_i (strict feedback)")
        return mask

    def make_forecaster(self) -> ARForecaster | HarmonicForecaster | None:
        """The disturbance forecaster these settings ask for (None for ``hold``)."""
        if self.disturbance_model == "harmonic":
            return HarmonicForecaster(self.harmonic_frequencies,
                                      forgetting_time=self.harmonic_forgetting_time,
                                      ridge=self.harmonic_ridge,
                                      gate=self.harmonic_gate or math.inf,
                                      warmup=self.harmonic_warmup)
        if self.disturbance_model != "ar":
            return None
        return ARForecaster(self.n, order=self.ar_order, window=self.ar_window,
                            sample_period=self.ar_sample_period,
                            refit_period=self.ar_refit_period, ridge=self.ar_ridge,
                            backtest_origins=self.ar_backtest_origins,
                            lag=1.0 / self.observer_gain if self.ar_lag_correction else 0.0,
                            blend_time=self.ar_blend_time)

    def check(self) -> None:
        """Raise ValueError naming the first setting that is out of range."""
        n = self.n
        if n < 2:
            raise ValueError(f"predictor: k must have n >= 2 entries, got {len(self.k)}")
        if len(self.eps) != n - 1:
            raise ValueError(f"predictor: eps must have n - 1 = {n - 1} entries, "
                             f"got {len(self.eps)}")
        for name in ("k", "eps"):
            for j, value in enumerate(getattr(self, name)):
                if not (math.isfinite(value) and value > 0):
                    raise ValueError(f"predictor: {name}[{j}] must be > 0, got {value!r}")
        for name in ("observer_gain", "rls_gamma", "rls_initial_covariance", "max_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"predictor: {name} must be > 0, got {value!r}")
        for name in ("rls_forgetting", "identification_time", "identification_amplitude",
                     "recovery_time", "recovery_torque_bound", "observer_startup_gain",
                     "observer_startup_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"predictor: {name} must be >= 0, got {value!r}")
        if self.applied_input not in ("measured", "committed"):
            raise ValueError(f"predictor: applied_input must be 'measured' or 'committed', "
                             f"got {self.applied_input!r}")
        if not (math.isfinite(self.b) and self.b != 0):
            raise ValueError(f"predictor: b must be finite and nonzero, got {self.b!r}")
        if self.regressor_mask:
            try:
                self.mask()
            except ValueError as exc:
                raise ValueError(f"predictor: regressor_mask: {exc}") from None
        if self.basis not in ("generic", "declared"):
            raise ValueError(f"predictor: basis must be 'generic' or 'declared', "
                             f"got {self.basis!r}")
        if self.basis == "declared" and self.regressor_mask:
            raise ValueError("predictor: regressor_mask applies to the generic basis only "
                             "(basis: declared takes the plant's own regressors)")
        if not (math.isfinite(self.recovery_region) and self.recovery_region > 0):
            raise ValueError(f"predictor: recovery_region must be > 0, "
                             f"got {self.recovery_region!r}")
        if self.prediction_integrator not in ("rk4", "rosenbrock"):
            raise ValueError(f"predictor: prediction_integrator must be 'rk4' or "
                             f"'rosenbrock', got {self.prediction_integrator!r}")
        if self.model_filter not in ("euler", "trapezoid"):
            raise ValueError(f"predictor: model_filter must be 'euler' or 'trapezoid', "
                             f"got {self.model_filter!r}")
        if self.disturbance_model not in ("hold", "ar", "harmonic"):
            raise ValueError(f"predictor: disturbance_model must be 'hold', 'ar' or "
                             f"'harmonic', got {self.disturbance_model!r}")
        if self.disturbance_model == "ar":
            try:
                self.make_forecaster()
            except ValueError as exc:
                raise ValueError(f"predictor: {exc}".replace("ARForecaster: ", "ar_")) \
                    from None
        if self.disturbance_model == "harmonic":
            if len(self.harmonic_frequencies) != n:
                raise ValueError(f"predictor: harmonic_frequencies must have one sequence per "
                                 f"channel (n = {n}), got {len(self.harmonic_frequencies)}")
            try:
                self.make_forecaster()
            except ValueError as exc:
                raise ValueError(f"predictor: {exc}".replace("HarmonicForecaster: ",
                                                             "harmonic_")) from None
        if self.identification and not self.plant_open_loop_stable:
            raise ValueError("predictor: the identification phase runs the plant open loop and "
                             "is refused unless the plant is declared open-loop stable")


#: The settings' field names (what :func:`predictor_settings_from_params` fills from specs).
_SETTINGS_FIELDS = frozenset(f.name for f in fields(PredictorSettings))


# --- the prediction ----------------------------------------------------------

def linear_model_matrices(theta: np.ndarray, delta: np.ndarray):
    """``dx/ds = A x + c + b u e_n`` of the strict-feedback chain with the model ``M``.

    ``theta`` is ``(n, n + 1)`` (row ``i``: constant, then ``x_1..x_n`` weights,
    zeros past ``x_i``); ``delta`` the held residuals.
    """
    n = theta.shape[0]
    A = np.array(theta[:, 1:], dtype=float)
    A[np.arange(n - 1), np.arange(1, n)] += 1.0
    return A, theta[:, 0] + delta


def predict_affine_loop(A, c, b: float, x0, h: float, u_steps, forcing_steps=None) -> np.ndarray:
    """RK4 over ``len(u_steps)`` steps of ``h`` of ``x' = A x + c + b u e_n``, ``u`` per step.

    The plain reference implementation (one RK4 step at a time). ``forcing_steps``
    (``(steps, n)``, optional) adds a per-step constant to ``c`` (the forecast residual).
    """
    x = np.array(x0, dtype=float)
    for j, u in enumerate(u_steps):
        g = np.array(c, dtype=float)
        if forcing_steps is not None:
            g = g + forcing_steps[j]
        g[-1] += b * u
        k1 = A @ x + g
        k2 = A @ (x + 0.5 * h * k1) + g
        k3 = A @ (x + 0.5 * h * k2) + g
        k4 = A @ (x + h * k3) + g
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _rk4_affine_maps(A, h: float, n: int) -> tuple:
    """``(R, S)`` of one RK4 step of ``x' = A x + g`` with ``g`` held: ``x -> R x + S g``."""
    hA = h * np.asarray(A, dtype=float)
    eye = np.eye(n)
    hA2 = hA @ hA
    hA3 = hA2 @ hA
    R = eye + hA + hA2 / 2.0 + hA3 / 6.0 + (hA3 @ hA) / 24.0
    S = h * (eye + hA / 2.0 + hA2 / 6.0 + hA3 / 24.0)
    return R, S


def _powers_by_doubling(seeds, R, steps: int) -> np.ndarray:
    """``R^j w`` for each seed ``w`` and ``j < steps``, stacked as rows.

    Row ``width j + i`` is ``R^j seeds[i]`` (``width = len(seeds)``), built as rows so
    that one doubling is one matrix product (rows times ``power^T``); the array has
    room for the next power of two of ``steps``.
    """
    width = len(seeds)
    size = 1
    while size < steps:
        size *= 2
    krylov = np.empty((width * size, R.shape[0]))
    krylov[:width] = seeds
    power = R
    filled = 1
    while filled < steps:
        np.matmul(krylov[:width * filled], power.T, out=krylov[width * filled:2 * width * filled])
        power = power @ power
        filled *= 2
    return krylov


def predict_affine_fast(A, c, b: float, x0, h: float, u_steps, forcing_steps=None) -> np.ndarray:
    """The same numbers as :func:`predict_affine_loop`, in a few vectorised operations.

    One RK4 step of an affine system with the input held is the affine map
    ``x -> R x + S (c + b u e_n)`` with ``R = sum_{m<=4} (hA)^m / m!`` and
    ``S = h sum_{m<=3} (hA)^m / (m + 1)!``, so after ``N`` steps
    ``x_N = R^N x_0 + sum_j R^(N-1-j) S (c + b u_j e_n)``. The vectors
    ``R^j w`` (``j < N``) are built by doubling (``log2 N`` matrix products).
    With ``forcing_steps`` (``(N, n)``: ``r_j`` added to ``c`` over step ``j``) the
    vectors ``R^j S e_k`` are built too and weighted by ``r_j``.
    """
    if forcing_steps is not None:
        return _predict_affine_fast_forced(A, c, b, x0, h, u_steps, forcing_steps)
    u_steps = np.asarray(u_steps, dtype=float)
    steps = u_steps.size
    x0 = np.asarray(x0, dtype=float)
    if steps == 0:
        return x0.copy()
    R, S = _rk4_affine_maps(A, h, x0.size)
    # Rows 3j, 3j + 1, 3j + 2 of ``krylov`` are R^j x0, R^j S c and R^j S b e_n.
    krylov = _powers_by_doubling([x0, S @ np.asarray(c, dtype=float), b * S[:, -1]], R, steps)
    weights = np.zeros((steps, 3))
    weights[:, 1] = 1.0
    weights[:, 2] = u_steps[::-1]
    # Row-major weights (j, c) match the rows 3j + c: one matrix-vector product.
    return R @ krylov[3 * steps - 3] + weights.ravel() @ krylov[:3 * steps]


def _predict_affine_fast_forced(A, c, b, x0, h, u_steps, forcing_steps) -> np.ndarray:
    """:func:`predict_affine_fast` with a per-step forcing ``r_j`` (same numbers as the loop)."""
    u_steps = np.asarray(u_steps, dtype=float)
    steps = u_steps.size
    x0 = np.asarray(x0, dtype=float)
    if steps == 0:
        return x0.copy()
    R, S = _rk4_affine_maps(A, h, x0.size)
    width = 3 + x0.size     # rows per power: R^j x0, R^j S c, R^j S b e_n, R^j S e_1..e_n
    krylov = _powers_by_doubling([x0, S @ np.asarray(c, dtype=float), b * S[:, -1], *S.T],
                                 R, steps)
    weights = np.zeros((steps, width))
    weights[:, 1] = 1.0
    weights[:, 2] = u_steps[::-1]
    weights[:, 3:] = np.asarray(forcing_steps, dtype=float)[::-1]
    return R @ krylov[width * (steps - 1)] + weights.ravel() @ krylov[:width * steps]


def _chain_rhs(model, b: float, n: int):
    """The chain's right-hand side ``rhs(x, u, r)``: ``x_{i+1} + m_i(x) (+ r_i)`` for
    i < n, ``m_n(x) (+ r_n) + b u`` last (``r``, a forcing per channel, may be None)."""
    def rhs(state, u, r):
        m = model(state)
        if r is not None:
            m = [a + c for a, c in zip(m, r)]
        out = [state[i + 1] + m[i] for i in range(n - 1)]
        out.append(m[n - 1] + b * u)
        return out
    return rhs


def predict_rk4(model, b: float, x0, h: float, u_steps, forcing_steps=None) -> np.ndarray:
    """RK4 of ``x_i' = x_{i+1} + M_i(x)``, ``x_n' = M_n(x) + b u`` with ``u`` per step.

    ``model(x) -> sequence of n floats`` is any (nonlinear) model; ``forcing_steps``
    (``(steps, n)``, optional) is added to it over each step (the forecast residual).
    """
    x = [float(v) for v in x0]
    n = len(x)
    forcing = [None] if forcing_steps is None else np.asarray(forcing_steps).tolist()

    rhs = _chain_rhs(model, b, n)
    h2, h6 = h / 2.0, h / 6.0
    for j, u in enumerate(u_steps):
        r = forcing[j] if forcing_steps is not None else None
        k1 = rhs(x, u, r)
        k2 = rhs([a + h2 * d for a, d in zip(x, k1)], u, r)
        k3 = rhs([a + h2 * d for a, d in zip(x, k2)], u, r)
        k4 = rhs([a + h * d for a, d in zip(x, k3)], u, r)
        x = [a + h6 * (p + 2.0 * (q + r) + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]
    return np.array(x)


#: ROS2's gamma (Verwer, Spee, Blom and Hundsdorfer 1999): L-stable, order 2.
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

#: :func:`predict_rosenbrock`'s tolerance on its local error estimate (absolute and relative
#: to the state), and the most halvings of one prediction step.
ROS2_TOLERANCE = 1e-3
ROS2_MAX_HALVINGS = 16


def predict_rosenbrock(model, b: float, x0, h: float, u_steps, forcing_steps=None) -> np.ndarray:
    """:func:`predict_rk4`'s system integrated by ROS2, a linearly implicit two-stage method.

    Per sub-step of length ``g``, with ``F`` the right-hand side (input and forcing held
    over the step) and ``J`` its Jacobian by forward differences at the sub-step's start,
    ``W = I - gamma g J``, ``W k1 = F(x)``, ``W k2 = F(x + g k1) - 2 k1``,
    ``x+ = x + g (3 k1 + k2) / 2``, ``gamma = 1 + 1/sqrt(2)``: L-stable, so a stiff
    model term (Example 1's ``0.1 x1 x2 exp(-x3)`` below ``x3 ~ -8``, rates of 10^4 1/s)
    is damped at steps of milliseconds where RK4 needs ``g |rate| < 2.8``; second order
    where it is not stiff. ``J`` is taken at the sub-step's start, so a step that enters
    the stiff region from outside it would overshoot (a linearisation of ``exp`` far from
    where it holds): each of the ``len(u_steps)`` steps of ``h`` is split, by halving, into
    sub-steps whose error estimate ``g |k1 + k2| / 2`` (the difference from the embedded
    linearly implicit Euler step) is at most ``ROS2_TOLERANCE (1 + |x|)`` per component,
    or at most ``ROS2_MAX_HALVINGS`` times; a sub-step that overflows is halved too. Where
    nothing is stiff the steps of ``h`` are taken whole. Each sub-step costs ``n + 2``
    model evaluations and one ``n x n`` inversion.

    Raises
    ------
    ArithmeticError
        If a sub-step still overflows or is not finite at the smallest length.
    """
    x = [float(v) for v in x0]
    n = len(x)
    forcing = None if forcing_steps is None else np.asarray(forcing_steps, dtype=float).tolist()
    sqrt_eps = math.sqrt(np.finfo(float).eps)
    smallest = h / 2 ** ROS2_MAX_HALVINGS
    isfinite = math.isfinite

    rhs = _chain_rhs(model, b, n)

    def sub_step(state, u, r, g):
        f0 = rhs(state, u, r)
        # W = I - gamma g J, J by forward differences, column by column.
        scale = -ROS2_GAMMA * g
        w = [[0.0] * n for _ in range(n)]
        for col in range(n):
            delta = sqrt_eps * max(1.0, abs(state[col]))
            shifted = list(state)
            shifted[col] += delta
            f1 = rhs(shifted, u, r)
            for row in range(n):
                w[row][col] = scale * (f1[row] - f0[row]) / delta
            w[col][col] += 1.0
        lu = _lu_factor(w)
        k1 = _lu_solve(lu, f0)
        f2 = rhs([a + g * c for a, c in zip(state, k1)], u, r)
        k2 = _lu_solve(lu, [a - 2.0 * c for a, c in zip(f2, k1)])
        half = 0.5 * g
        new = [a + half * (3.0 * p + q) for a, p, q in zip(state, k1, k2)]
        return new, [half * abs(p + q) for p, q in zip(k1, k2)]

    g = h
    for j, u in enumerate(u_steps):
        r = None if forcing is None else forcing[j]
        left = h
        while left > 0:
            g = min(g, left)
            try:
                new, error = sub_step(x, u, r, g)
                ok = all(isfinite(v) for v in new) and all(
                    e <= ROS2_TOLERANCE * (1.0 + abs(v)) for e, v in zip(error, new))
            except (ArithmeticError, ValueError):
                new, ok = None, False
            if not ok and g > smallest * 1.5:
                g *= 0.5
                continue
            if new is None or not all(isfinite(v) for v in new):
                raise ArithmeticError("the Rosenbrock prediction overflowed at its "
                                      "smallest sub-step")
            x = new
            left = 0.0 if g >= left * (1 - 1e-12) else left - g
            g = min(h, 2.0 * g)
    return np.array(x)


def _lu_factor(w):
    """LU factors of the small square matrix ``w`` (lists), partial pivoting, in place.

    Returns ``(w, pivots)``; raises ArithmeticError on a zero pivot.
    """
    n = len(w)
    pivots = list(range(n))
    for c in range(n):
        p = max(range(c, n), key=lambda i: abs(w[i][c]))
        if not abs(w[p][c]) > 0.0:
            raise ArithmeticError("singular matrix in the Rosenbrock step")
        if p != c:
            w[c], w[p] = w[p], w[c]
            pivots[c], pivots[p] = pivots[p], pivots[c]
        inv = 1.0 / w[c][c]
        for i in range(c + 1, n):
            factor = w[i][c] * inv
            if factor:
                w[i][c] = factor
                row, top = w[i], w[c]
                for k in range(c + 1, n):
                    row[k] -= factor * top[k]
            else:
                w[i][c] = 0.0
    return w, pivots


def _lu_solve(lu, rhs):
    """Solve ``w y = rhs`` with :func:`_lu_factor`'s factors."""
    w, pivots = lu
    n = len(w)
    y = [rhs[p] for p in pivots]
    for i in range(n):
        y[i] -= sum(w[i][k] * y[k] for k in range(i))
    for i in range(n - 1, -1, -1):
        y[i] = (y[i] - sum(w[i][k] * y[k] for k in range(i + 1, n))) / w[i][i]
    return y


def prediction_steps(horizon: float, max_step: float) -> int:
    """Equal RK4 steps over ``horizon``: the fewest with a step ``<= max_step``."""
    return 0 if horizon <= 0 else sub_step_count(horizon, max_step)


# --- the controller ------------------------------------------------------------

class PredictorController:
    """Predictor-feedback DSC for a strict-feedback plant of order ``n >= 2``.

    Parameters
    ----------
    settings : PredictorSettings
    deadzone : DeadZone
        The actuator's dead-zone (known).
    delay : delay object
        ``tau(t)`` (known, evaluated ahead up to the arrival time).
    reference : reference object
        ``y_d(t)`` with ``derivative(t)``.
    dt : float
        The actuator's sample period (its zero-order hold grid), > 0.
    true_f : callable, optional
        The plant's true ``f(x) -> n floats``: the oracle variant (a bound, not
        an admissible controller). Without it the model is learned.
    regressor_basis : RegressorBasis, optional
        The plant's declared regressors, required by ``basis: declared``.
    true_d : callable, optional
        With ``true_f``: the plant's true ``d(t)``, used over the horizon instead of the
        observer's residual (``predictor.oracle_disturbance: plant``): a perfect
        prediction, a further oracle that isolates the feedback law from the
        prediction's error.
    """

    def __init__(self, settings: PredictorSettings, deadzone, delay, reference, dt: float,
                 true_f=None, regressor_basis=None, true_d=None):
        settings.check()
        self.settings = settings
        self.n = settings.n
        self.deadzone = deadzone
        self.delay = delay
        self.reference = reference
        self.dt = float(dt)
        self.true_f = true_f
        self.oracle = true_f is not None
        if true_d is not None and not self.oracle:
            raise ValueError("predictor: the true d is for the oracle (given the true f) only")
        self.true_d = true_d
        self.observer = LumpedObserver(self.n, settings.observer_gain, settings.b)
        self.declared = settings.basis == "declared"
        if self.declared:
            if regressor_basis is None or regressor_basis.n != self.n:
                raise ValueError("predictor: basis: declared needs the plant's declared "
                                 f"regressors for n = {self.n}")
            self.rls = DeclaredBasisRLS(regressor_basis, settings.rls_gamma,
                                        settings.rls_forgetting,
                                        settings.rls_initial_covariance)
        else:
            self.rls = StateLinearRLS(self.n, settings.rls_gamma, settings.rls_forgetting,
                                      settings.rls_initial_covariance, mask=settings.mask())
        if settings.prediction_integrator == "rosenbrock" and not (self.oracle or self.declared):
            raise ValueError("predictor: prediction_integrator: rosenbrock applies to a "
                             "nonlinear model (the oracle's true f or basis: declared); the "
                             "generic basis's affine prediction is computed in closed form")
        self.committed = CommittedInput(delay, dt)
        self.forecaster = settings.make_forecaster()
        self.reset()

    # -- configuration --------------------------------------------------------
    def set_settings(self, settings: PredictorSettings) -> None:
        """Replace the live settings between samples; states are kept.

        Raises
        ------
        ValueError
            If ``n`` or a setting outside :data:`LIVE_SETTINGS` would change.
        """
        settings.check()
        if settings.n != self.n:
            raise ValueError(f"predictor: n cannot change while running ({self.n} -> "
                             f"{settings.n})")
        for item in fields(PredictorSettings):
            name = item.name
            if name not in LIVE_SETTINGS and getattr(settings, name) != getattr(self.settings,
                                                                                name):
                raise ValueError(f"predictor.{name} cannot change while running")
        self.settings = settings
        self.observer.set_gains(settings.observer_gain, settings.b)
        self.rls.set_gains(settings.rls_gamma, settings.rls_forgetting)

    def set_parameters(self, params: dict) -> None:
        """Apply a validated flat parameter dict's ``predictor.*`` settings (live ones only)."""
        new = predictor_settings_from_params(params)
        self.set_settings(replace(new, fast_prediction=self.settings.fast_prediction))

    @property
    def wants_applied_input(self) -> bool:
        """Whether :meth:`advance` should be given the torque the plant applied."""
        return self.settings.applied_input == "measured"

    # -- state ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial values; the first sample re-initialises ``xi``, ``omega``."""
        self.observer.reset()
        self.rls.reset()
        self.committed.reset()
        if self.forecaster is not None:
            self.forecaster.reset()
        self.omega = None              # omega_2..omega_n
        self.f_filtered = None         # oracle: f(x) through the observer's filter
        self.phi_filtered = None       # declared basis: phi(x) through the observer's filter
        self._filter_pending = None    # model_filter trapezoid: (sum of l h, f or phi at start)
        self._seen = None              # model_input_clamp: (lowest, highest) state seen
        self._recovery = None          # recovery_time: (s0, a, b) of the recovery reference
        self.recovering = False        # recovery_torque_bound: the last sample's mode
        self._held = None
        self.time = None
        self.start_time = None         # the first sample's time (observer_startup_time)

    def state_is_finite(self) -> bool:
        """Whether every controller state is finite."""
        parts = [self.rls.theta, self.rls.covariance]
        for extra in (self.observer.xi, self.observer.x_filtered, self.omega, self.f_filtered,
                      self.phi_filtered):
            if extra is not None:
                parts.append(np.asarray(extra))
        return all(bool(np.isfinite(p).all()) for p in parts)

    # -- one sample -------------------------------------------------------------
    def predict(self, t: float, x: np.ndarray, theta, delta, model=None, sigma=None):
        """``(P, sigma, H, steps)``: the state predicted at the arrival time of a command at t.

        With a disturbance forecaster whose back-test passes on some channel, the
        residual over each RK4 step is the forecast at the step's midpoint instead
        of ``delta`` held (``model``, if given, is then used without ``delta``).
        """
        s = self.settings
        if sigma is None:
            sigma = arrival_time(self.delay, t)
        horizon = sigma - t
        steps = prediction_steps(horizon, s.max_step)
        if steps == 0:
            return x.copy(), sigma, horizon, 0
        h = horizon / steps
        u_steps = self.committed.step_averages(t, horizon, steps)
        forcing = None
        if self.true_d is not None:
            d = self.true_d
            forcing = np.array([d(float(m)) for m in t + h * (np.arange(steps) + 0.5)])
        elif self.forecaster is not None and self.forecaster.any_active:
            forcing = self.forecaster.forecast(t, t + h * (np.arange(steps) + 0.5), delta)
        if model is not None:
            integrate = predict_rosenbrock if s.prediction_integrator == "rosenbrock" \
                else predict_rk4
            if forcing is None:
                P = integrate(lambda zeta: [a + d for a, d in zip(model(zeta), delta)],
                              s.b, x, h, u_steps)
            else:
                P = integrate(model, s.b, x, h, u_steps, forcing)
        else:
            integrate = predict_affine_fast if s.fast_prediction else predict_affine_loop
            if forcing is None:
                A, c = linear_model_matrices(theta, delta)
                P = integrate(A, c, s.b, x, h, u_steps)
            else:
                A, c = linear_model_matrices(theta, np.zeros(self.n))
                P = integrate(A, c, s.b, x, h, u_steps, forcing)
        return P, sigma, horizon, steps

    def residual_at(self, t: float, when: float, delta) -> np.ndarray:
        """The residual the model uses at time ``when``: forecast, or ``delta`` held (the
        plant's own ``d(when)`` with ``oracle_disturbance: plant``)."""
        if self.true_d is not None:
            return np.asarray(self.true_d(when), dtype=float)
        if self.forecaster is not None and self.forecaster.any_active:
            return self.forecaster.forecast(t, [when], delta)[0]
        return np.asarray(delta, dtype=float)

    def command(self, t: float, x) -> ControlOutput:
        """The command ``v_k`` at sample time ``t`` from the plant state ``x``; records it."""
        s = self.settings
        n = self.n
        x = np.array([float(v) for v in x])
        if x.size != n:
            raise ValueError(f"controller: state has {x.size} entries, expected {n}")
        f_hat = self.observer.estimate(x)
        self._schedule_observer_gain(t)
        if self.oracle:
            f_now = np.array([float(v) for v in self.true_f(x)])
            if self.f_filtered is None:
                self.f_filtered = f_now.copy()
            else:
                self.f_filtered = self._complete_trapezoid(self.f_filtered, f_now)
            delta = f_hat - self.f_filtered
            model = self.true_f
            phi = None
            theta = np.zeros((n, n + 1))
        elif self.declared:
            # phi(x) through l / (s + l), as F_hat is F through it: F_hat = theta . phi_f
            # when F = theta . phi(x) (the features of the filtered state would not be).
            f_now = self.rls.regressors(x)
            if self.phi_filtered is None:
                self.phi_filtered = f_now.copy()
            else:
                self.phi_filtered = self._complete_trapezoid(self.phi_filtered, f_now)
            phi = self.phi_filtered
            if s.model_input_clamp:
                self._seen = (x.copy(), x.copy()) if self._seen is None else (
                    np.minimum(self._seen[0], x), np.maximum(self._seen[1], x))
                model = self.rls.model(*self._seen)
            else:
                model = self.rls.model()
            delta = f_hat - self.rls.fitted(phi)
            theta = self.rls.theta
        else:
            f_now, model = None, None
            phi = self.rls.regressors(self.observer.x_filtered)
            delta = f_hat - self.rls.fitted(phi)
            theta = self.rls.theta
        sigma = arrival_time(self.delay, t)
        identifying = s.identification and t < s.identification_time
        if self.forecaster is not None and not identifying:
            # The forecaster starts with the closed loop: the residual under the open-loop
            # multisine says little about the closed loop's, and a forecast in use when the
            # loop closes would be dropped at once, a jump in the prediction (a command spike).
            self.forecaster.observe(t, delta, sigma - t, gain=self.observer.gain)
        try:
            P, sigma, horizon, steps = self.predict(t, x, theta, delta, model, sigma)
            residual = self.residual_at(t, sigma, delta)
            if model is not None:
                m_p = np.asarray([a + d for a, d in zip(model(P), residual)])
            else:
                m_p = np.asarray(self.rls.evaluate(P) + residual)
        except np.linalg.LinAlgError as exc:
            # The Rosenbrock step's matrix on a non-finite Jacobian (a diverging prediction).
            raise ArithmeticError(f"the prediction diverged ({exc})") from exc
        except ModelDomainError as exc:
            # A nonlinear model on a diverging prediction: cos(inf) is a domain error where
            # exp overflows; both are the controller diverging (an ArithmeticError).
            raise ArithmeticError(f"the prediction left the model's domain ({exc})") from exc
        rate = arrival_rate(self.delay, sigma)
        z, alpha, u_c = self._surfaces(P, m_p, sigma)
        recovering = False
        if s.recovery_torque_bound > 0 and not identifying:
            if model is not None:
                def lumped(zeta):
                    return np.asarray(model(zeta), dtype=float) + residual
            else:
                def lumped(zeta):
                    return np.asarray(self.rls.evaluate(np.asarray(zeta)), dtype=float) + residual
            recovering, u_recovery = self._recovery_command(P, m_p, sigma, lumped)
            if recovering:
                u_c = u_recovery
        self.recovering = recovering
        if identifying:
            u_c = s.identification_amplitude * sum(
                math.sin(w * t) for w in s.identification_frequencies)
        v = self.deadzone.inverse(u_c)
        self.committed.record(t, self.deadzone(v))
        u_applied = self.committed.released(t)
        self._held = (x, f_hat, phi, f_now, u_applied, alpha, rate, identifying or recovering)
        self.time = t
        row_norms = np.sqrt(np.einsum("ij,ij->i", theta, theta))
        extras = {
            "P": P.tolist(), "sigma": float(sigma), "H": float(horizon),
            "prediction_steps": float(steps), "theta": theta[self.rls.mask].tolist(),
            "F_hat": f_hat.tolist(), "delta_hat": np.asarray(delta).tolist(),
            "u_c": float(u_c), "identifying": float(identifying), "oracle": float(self.oracle),
        }
        if s.recovery_torque_bound > 0:
            extras["recovering"] = float(recovering)
        if self.forecaster is not None:
            extras["forecast_weight"] = self.forecaster.weight.tolist()
            extras["r_at_sigma"] = residual.tolist()
        if isinstance(self.forecaster, HarmonicForecaster):
            extras["harmonic_rejected"] = [float(c) for c in self.forecaster.rejected]
        return ControlOutput(v=float(v), z=z, mu=[0.0] * n, d_hat=f_hat.tolist(),
                             w_norm=row_norms.tolist(), alpha=alpha, u_delayed=u_applied,
                             extras=extras)

    def _complete_trapezoid(self, filtered, value_now):
        """With ``model_filter: trapezoid``, the filter steps since the last sample took
        the model's value at their start (Euler); add half the change to this sample's
        value, so each step takes the mean of its two ends, as the observer's estimate
        does (it moves with the lumped term averaged over the step)."""
        pending, self._filter_pending = self._filter_pending, None
        if pending is None:
            return filtered
        weight, value_start = pending
        return filtered + 0.5 * weight * (value_now - value_start)

    def _schedule_observer_gain(self, t: float) -> None:
        """``observer_startup_gain`` over the first ``observer_startup_time`` seconds, then
        ``observer_gain``; set after this sample's estimate, which the observer keeps."""
        s = self.settings
        if self.start_time is None:
            self.start_time = t
        gain = s.observer_gain
        if s.observer_startup_gain > 0 and t - self.start_time < s.observer_startup_time:
            gain = s.observer_startup_gain
        if gain != self.observer.gain:
            self.observer.set_gains(gain, s.b)

    def _surfaces(self, P, m_p, sigma):
        """DSC on the prediction in arrival time: ``(z, alpha_1..alpha_{n-1}, u_c)``."""
        s = self.settings
        n = self.n
        k, eps = s.k, s.eps
        P = P.tolist()
        m_p = [float(v) for v in m_p]
        yd, yd_rate = self.reference(sigma), self.reference.derivative(sigma)
        if s.recovery_time > 0:
            yd, yd_rate = self._recovery_reference(P, m_p, sigma, yd, yd_rate)
        if self.omega is None:
            # omega_i(0) = alpha_{i-1}(0), filled in order i = 2..n.
            self.omega = [0.0] * (n - 1)
            for i in range(1, n):
                self.omega[i - 1] = self._chain(P, m_p, yd, yd_rate, k, eps, upto=i)[1][i - 1]
        z, alpha, u_c = self._chain(P, m_p, yd, yd_rate, k, eps, upto=n)
        return z, alpha, u_c

    def _recovery_command(self, P, m_p, sigma, lumped):
        """``(active, u)``: the recovery mode's torque on the prediction, if it is active.

        A cascade aims each predicted state at the level that makes the one before it
        converge: ``a_0 = y_d``, ``a_1 = -k_1 (P_1 - y_d) - M_1(P) + y_d'``,
        ``a_i = -k_i (P_i - a_{i-1}) - M_i(P)`` for ``1 < i < n`` (the target of
        ``x_{i+1}``). It becomes active when ``|P_i - a_{i-1}| > r`` for some ``i < n``
        (``r = recovery_region``) and stays active until every one is within ``r / 2``.
        The torque holds ``x_n`` at its target ``xi``: the model's ``M_n`` is evaluated
        at the target, not at the predicted ``x_n``,
        ``u = (-M_n(P_1..P_{n-1}, xi) + k_n (xi - P_n)) / b``. ``xi = a_{n-1}`` if that
        torque is within ``U = recovery_torque_bound``; otherwise ``xi`` is moved from
        ``a_{n-1}`` towards ``P_n`` (bisection, 40 halvings) to the last level whose
        torque is within ``U`` (a model value that overflows counts as beyond it). The
        torque is then clipped to ``[-U, U]``. On Example 1 this keeps the commands from
        following ``exp(-x3)`` of a predicted ``x3`` that overshoots far below the level
        that stops ``x2``.
        """
        s = self.settings
        n, k, bound = self.n, s.k, s.recovery_torque_bound
        yd = self.reference(sigma)
        targets = [yd, -k[0] * (P[0] - yd) - m_p[0] + self.reference.derivative(sigma)]
        for i in range(1, n - 1):
            targets.append(-k[i] * (P[i] - targets[i]) - m_p[i])
        # Hysteresis: it enters outside r and leaves inside r / 2 (no switching every sample
        # on the region's edge).
        region = s.recovery_region * (0.5 if self.recovering else 1.0)
        if all(abs(P[i] - targets[i]) <= region for i in range(n - 1)):
            return False, math.nan

        def torque(level):
            zeta = list(P[:-1]) + [level]
            try:
                value = (-float(lumped(zeta)[-1]) + k[-1] * (level - P[-1])) / s.b
            except (ArithmeticError, ValueError):
                return math.inf
            return value if math.isfinite(value) else math.inf

        aim = targets[-1]
        u = torque(aim)
        if abs(u) > bound:
            inside, outside = float(P[-1]), aim
            u_inside = torque(inside)
            if abs(u_inside) <= bound:
                for _ in range(40):
                    middle = 0.5 * (inside + outside)
                    u_middle = torque(middle)
                    if abs(u_middle) <= bound:
                        inside, u_inside = middle, u_middle
                    else:
                        outside = middle
            u = u_inside
        if not math.isfinite(u):
            at_p = float(lumped(list(P))[-1])
            u = math.copysign(bound, -at_p) if math.isfinite(at_p) else -bound
        return True, min(bound, max(-bound, u))

    def _recovery_reference(self, P, m_p, sigma, yd, yd_rate):
        """``y_d + w`` and its rate at ``sigma`` (``recovery_time``; set up at sample one)."""
        T = self.settings.recovery_time
        if self._recovery is None:
            start, rate = P[0] - yd, P[1] + m_p[0] - yd_rate
            self._recovery = (sigma, start, rate + start / T)
        s0, a, b = self._recovery
        r = sigma - s0
        decay = math.exp(-r / T)
        return yd + (a + b * r) * decay, yd_rate + (b - (a + b * r) / T) * decay

    def _chain(self, P, m_p, yd, yd_rate, k, eps, upto):
        n = self.n
        omega = self.omega
        z = [P[0] - yd]
        alpha = [-k[0] * z[0] - m_p[0] + yd_rate]
        u_c = math.nan
        for i in range(1, upto):
            z.append(P[i] - omega[i - 1])
            filt = (alpha[i - 1] - omega[i - 1]) / eps[i - 1]
            value = -z[i - 1] - k[i] * z[i] - m_p[i] + filt
            if i < n - 1:
                alpha.append(value)
            else:
                u_c = value / self.settings.b
        return z, alpha, u_c

    def advance(self, dt: float, applied_input: float | None = None) -> None:
        """Integrate the controller's states over ``dt`` (forward Euler, inputs held).

        A ``dt`` longer than the sample period (a real-time gap) is split into
        equal sub-steps no longer than it, so that the Euler steps stay stable.
        ``applied_input`` is the torque the plant applied since the last
        command; with ``applied_input: measured`` it drives the observer in place
        of the committed record's value (ignored with ``committed`` or None).
        """
        if self._held is None:
            raise RuntimeError("controller: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"controller: dt must be > 0, got {dt!r}")
        x, f_hat, phi, f_now, u_applied, alpha, rate, identifying = self._held
        if applied_input is not None and self.wants_applied_input:
            u_applied = float(applied_input)
        steps = max(1, int(math.ceil(dt / self.dt - 1e-9)))
        h = dt / steps
        gain = self.observer.gain     # observer_gain, or the start-up gain
        for step in range(steps):
            if step:
                f_hat = self.observer.held_estimate(x)
                if self.declared and not self.oracle:
                    phi = self.phi_filtered
                elif not self.oracle:
                    phi = self.rls.regressors(self.observer.x_filtered)
            self.observer.advance(x, f_hat, u_applied, h)
            if self.settings.model_filter == "trapezoid" and f_now is not None:
                weight = h * gain + (0.0 if self._filter_pending is None
                                     else self._filter_pending[0])
                self._filter_pending = (weight, f_now)
            if self.oracle:
                self.f_filtered = self.f_filtered + h * gain * (f_now - self.f_filtered)
            else:
                self.rls.advance(phi, f_hat, h)
                if self.declared:   # f_now holds phi(x) here
                    self.phi_filtered = self.phi_filtered + h * gain * (f_now - self.phi_filtered)
            if identifying:
                self.omega = list(alpha)  # held equal to alpha: no filter transient at the switch
            else:
                self.omega = [w + h * rate * (a - w) / e
                              for w, a, e in zip(self.omega, alpha, self.settings.eps)]
        self._held = None

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out


# --- from the flat parameter namespace -------------------------------------------

def predictor_settings_from_params(params: dict) -> PredictorSettings:
    """The ``predictor.*`` block of a (validated) parameter dict.

    Derived from the specs (:data:`~dosc_ros.core.predictor_params.PREDICTOR_SPECS`): each
    spec ``predictor.<name>`` whose name is a settings field gives that field (arrays as
    tuples). Two fields are read in their own way: ``harmonic_frequencies`` (by channel,
    with ``harmonic_channels``) and ``regressor_mask`` (``[-1]``: none).
    """
    values = {}
    for spec in PREDICTOR_SPECS:
        name = spec.name[len("predictor."):]
        if name in _SETTINGS_FIELDS:
            value = params[spec.name]
            values[name] = tuple(value) if isinstance(value, (list, tuple)) else value
    p = "predictor."
    values["harmonic_frequencies"] = frequencies_by_channel(
        params[p + "harmonic_frequencies"], params[p + "harmonic_channels"],
        len(params[p + "k"])) if params[p + "disturbance_model"] == "harmonic" else ()
    values["regressor_mask"] = () if list(params[p + "regressor_mask"]) == [-1.0] \
        else tuple(params[p + "regressor_mask"])
    return PredictorSettings(**values)


def check_identification_allowed(params: dict) -> None:
    """Refuse the identification phase unless the plant is declared (and registered) stable.

    Raises
    ------
    ConfigError
        Naming ``predictor.identification`` when the configuration does not
        declare ``predictor.plant_open_loop_stable``, or when the registered
        plant named by ``plant`` is not open-loop stable.
    """
    if not params.get("predictor.identification", False):
        return
    if not params.get("predictor.plant_open_loop_stable", False):
        raise ConfigError("predictor.identification",
                          "the identification phase drives the plant open loop and is refused: "
                          "set predictor.plant_open_loop_stable: true only for a plant that is "
                          "stable with u = 0")
    name = params.get("plant")
    try:
        declared_stable = name is None or nominal_plant(name).open_loop_stable
    except PlantReferenceError:
        declared_stable = True     # the plant rule reports the reference itself
    if not declared_stable:
        raise ConfigError("predictor.identification",
                          f"plant {name!r} is registered as not open-loop stable, so the "
                          "identification phase is refused (the configuration's "
                          "predictor.plant_open_loop_stable: true contradicts it)")


def build_predictor(params: dict, oracle: bool = False) -> PredictorController:
    """The predictor controller (or, with ``oracle``, the true-f bound) for ``params``."""
    check_identification_allowed(params)
    true_f = regressor_basis = true_d = None
    if params.get("predictor.oracle_disturbance", "estimate") == "plant" and not oracle:
        raise ConfigError("predictor.oracle_disturbance",
                          "plant (the plant's own d over the horizon) is for the oracle "
                          "predictor-true-f only")
    declared = params["predictor.basis"] == "declared"
    # The true f and d (the oracle) and the declared regressors come from the one plant.
    plant = make_plant_from_params(params) if "plant" in params and (oracle or declared) \
        else None
    if oracle:
        if plant is None:
            raise ConfigError("plant", "predictor-true-f is given the true f of the plant this "
                                       "parameter names, and it is not set for the controller")
        true_f = plant.f
        if params.get("predictor.oracle_disturbance", "estimate") == "plant":
            # The registered plant's own d (the controller node does not declare the
            # disturbance.* terms, so it could not follow them).
            if params.get("disturbance.source", "plant") != "plant":
                raise ConfigError("predictor.oracle_disturbance",
                                  "plant takes the registered plant's own d(t); it is refused "
                                  "with disturbance.source: parameters")
            true_d = plant.d
    if declared:
        if plant is None:
            raise ConfigError("predictor.basis", "declared takes the regressors of the plant "
                                                 "that plant names, and it is not set for the "
                                                 "controller")
        regressor_basis = plant.basis
    return PredictorController(predictor_settings_from_params(params),
                               make_deadzone_from_params(params), make_delay_from_params(params),
                               make_reference_from_params(params), params["dt"], true_f=true_f,
                               true_d=true_d,
                               regressor_basis=regressor_basis)
