"""The predictor's model of the lumped terms' state part ``M(x)`` (``docs/predictor.md``).

The predictor models the lumped terms ``F_i = f_i(x) + d_i(t)`` as ``M_i(x) + r_i(t)``:
a model of the state (one class here per kind) plus a residual over the horizon
(:mod:`.residual_models`). Each class below is a :class:`StateModel`:

* :class:`GenericStateModel`: ``M_i = theta_i . [1, x_1..x_i]`` fitted by recursive least
  squares to the observer's estimate, on the observer's filtered state (``basis:
  generic``, with ``regressor_mask``); its prediction is affine, in closed form;
* :class:`DeclaredBasisModel`: ``M_i = theta_i . [1, phi_i(x)]`` on the plant's declared
  regressor functions, ``phi(x)`` filtered as the observer filters ``F`` (``basis:
  declared``); a nonlinear prediction;
* :class:`TrueFModel`: the plant's true ``f`` (the oracle ``predictor-true-f``, not an
  admissible controller), ``f(x)`` filtered likewise; a nonlinear prediction.

:func:`make_state_model` picks the one the settings and the given plant terms ask for.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .prediction import (linear_model_matrices, predict_affine_fast, predict_affine_loop,
                         predict_rk4, predict_rosenbrock)
from .rls import DeclaredBasisRLS, StateLinearRLS


@runtime_checkable
class StateModel(Protocol):
    """What the control law asks of a model ``M(x)`` of the lumped terms.

    Attributes
    ----------
    theta : ndarray, shape (n, width)
        The fitted weights (zeros for a model that learns none), recorded as ``theta``.
    mask : ndarray of bool, shape (n, width)
        The entries of ``theta`` the model uses (what is recorded).
    """

    theta: np.ndarray
    mask: np.ndarray

    def reset(self) -> None:
        """Back to the initial fit and filters."""

    def set_gains(self, gamma: float, forgetting: float) -> None:
        """The least squares' live gains (ignored by a model that learns nothing)."""

    def observe(self, x: np.ndarray, f_hat: np.ndarray, observer) -> np.ndarray:
        """Take the sample's state and estimate ``F_hat``; return the residual
        ``delta = F_hat - M`` (``M`` as the observer's filter sees it)."""

    def sub_step(self, observer) -> None:
        """Before each later Euler sub-step of a sample: refresh the regressors."""

    def advance(self, f_hat: np.ndarray, h: float, gain: float) -> None:
        """One forward Euler sub-step of ``h`` of the fit and filters (filter gain ``l``)."""

    def predict(self, x: np.ndarray, b: float, h: float, u_steps, delta,
                forcing) -> np.ndarray:
        """The state after ``len(u_steps)`` steps of ``h`` of the model with ``delta`` held
        (``forcing`` None) or with the per-step ``forcing`` instead."""

    def lumped(self, zeta, residual) -> np.ndarray:
        """``M(zeta) + residual``: the lumped terms the model gives at the state ``zeta``."""

    def states(self) -> list:
        """Its states (arrays), for the controller's finiteness check."""


class KnownValueFilter:
    """A known function's value (``f(x)`` or ``phi(x)``) through the observer's filter
    ``l / (s + l)``, stepped by forward Euler (``euler``: the value at the step's start)
    or by the trapezoid (the mean of the step's two ends, as the observer's estimate
    moves with the lumped term averaged over the step)."""

    def __init__(self, trapezoid: bool):
        self.trapezoid = bool(trapezoid)
        self.reset()

    def reset(self) -> None:
        self.value = None
        self._now = None         # the value at the last sample
        self._pending = None     # trapezoid: (sum of l h since that sample, value there)

    def sample(self, now: np.ndarray) -> np.ndarray:
        """The filtered value at a sample where the function's value is ``now``."""
        self._now = now
        if self.value is None:
            self.value = now.copy()
            return self.value
        # With the trapezoid, the sub-steps since the last sample took the value at their
        # start (Euler); half the change completes each to the mean of its two ends.
        pending, self._pending = self._pending, None
        if pending is not None:
            weight, start = pending
            self.value = self.value + 0.5 * weight * (now - start)
        return self.value

    def step(self, h: float, gain: float) -> None:
        """One Euler sub-step of ``h`` towards the last sample's value."""
        if self.trapezoid:
            weight = h * gain + (0.0 if self._pending is None else self._pending[0])
            self._pending = (weight, self._now)
        self.value = self.value + h * gain * (self._now - self.value)


def _nonlinear_prediction(model, integrate, x, b, h, u_steps, delta, forcing):
    """A nonlinear model's prediction, ``delta`` added to it or the forcing instead."""
    if forcing is None:
        return integrate(lambda zeta: [a + d for a, d in zip(model(zeta), delta)],
                         b, x, h, u_steps)
    return integrate(model, b, x, h, u_steps, forcing)


class _NonlinearModel:
    """What the models of ``f`` as a function of ``x`` share: the sample's model
    ``self._model`` (``x -> n floats``) integrated by ``self._integrate`` over the horizon,
    and the lumped term ``M(zeta) + residual``."""

    def predict(self, x, b, h, u_steps, delta, forcing) -> np.ndarray:
        return _nonlinear_prediction(self._model, self._integrate, x, b, h, u_steps, delta,
                                     forcing)

    def lumped(self, zeta, residual) -> np.ndarray:
        return np.asarray(self._model(zeta), dtype=float) + residual


class GenericStateModel:
    """``M_i = theta_i . [1, x_1..x_i]`` by least squares on the observer's filtered state.

    Parameters
    ----------
    n : int
    gamma, forgetting, initial_covariance : float
        The least squares' gains (:class:`~dosc_ros.core.rls.StateLinearRLS`).
    mask : ndarray of bool, optional
        A user-given basis within the strict-feedback pattern (``regressor_mask``).
    fast : bool
        Predict in closed form (:func:`~dosc_ros.core.prediction.predict_affine_fast`)
        instead of the step loop; the same numbers to round-off.
    """

    def __init__(self, n: int, gamma: float, forgetting: float, initial_covariance: float,
                 mask=None, fast: bool = True):
        self.n = n
        self.rls = StateLinearRLS(n, gamma, forgetting, initial_covariance, mask=mask)
        self.mask = self.rls.mask
        self._integrate = predict_affine_fast if fast else predict_affine_loop
        self._phi = None

    @property
    def theta(self) -> np.ndarray:
        return self.rls.theta

    def reset(self) -> None:
        self.rls.reset()
        self._phi = None

    def set_gains(self, gamma: float, forgetting: float) -> None:
        self.rls.set_gains(gamma, forgetting)

    def observe(self, x, f_hat, observer) -> np.ndarray:
        self._phi = self.rls.regressors(observer.x_filtered)
        return f_hat - self.rls.fitted(self._phi)

    def sub_step(self, observer) -> None:
        self._phi = self.rls.regressors(observer.x_filtered)

    def advance(self, f_hat, h: float, gain: float) -> None:
        self.rls.advance(self._phi, f_hat, h)

    def predict(self, x, b, h, u_steps, delta, forcing) -> np.ndarray:
        if forcing is None:
            A, c = linear_model_matrices(self.rls.theta, delta)
            return self._integrate(A, c, b, x, h, u_steps)
        A, c = linear_model_matrices(self.rls.theta, np.zeros(self.n))
        return self._integrate(A, c, b, x, h, u_steps, forcing)

    def lumped(self, zeta, residual) -> np.ndarray:
        return np.asarray(self.rls.evaluate(np.asarray(zeta)), dtype=float) + residual

    def states(self) -> list:
        return [self.rls.theta, self.rls.covariance]


class DeclaredBasisModel(_NonlinearModel):
    """``M_i = theta_i . [1, phi_i(x)]`` by least squares on the plant's declared regressors.

    ``phi(x)`` goes through the observer's filter ``l / (s + l)`` as ``F_hat`` is ``F``
    through it: ``F_hat = theta . phi_f`` when ``F = theta . phi(x)`` (the features of the
    filtered state would not be).

    Parameters
    ----------
    basis : RegressorBasis
        The plant's declared regressor functions (:mod:`dosc_ros.core.basis`).
    gamma, forgetting, initial_covariance : float
        The least squares' gains.
    trapezoid : bool
        ``model_filter: trapezoid`` (:class:`KnownValueFilter`).
    clamp : bool
        ``model_input_clamp``: evaluate the model at the state clipped to the box of the
        states seen so far.
    integrate : callable
        :func:`~dosc_ros.core.prediction.predict_rk4` or ``predict_rosenbrock``.
    """

    def __init__(self, basis, gamma: float, forgetting: float, initial_covariance: float,
                 trapezoid: bool = False, clamp: bool = False, integrate=predict_rk4):
        self.rls = DeclaredBasisRLS(basis, gamma, forgetting, initial_covariance)
        self.mask = self.rls.mask
        self.filter = KnownValueFilter(trapezoid)
        self.clamp = bool(clamp)
        self._integrate = integrate
        self.reset()

    @property
    def theta(self) -> np.ndarray:
        return self.rls.theta

    @property
    def phi_filtered(self):
        """``phi(x)`` through the observer's filter (None before the first sample)."""
        return self.filter.value

    def reset(self) -> None:
        self.rls.reset()
        self.filter.reset()
        self._seen = None      # model_input_clamp: (lowest, highest) state seen
        self._model = None     # the sample's model, a plain function of one state
        self._phi = None

    def set_gains(self, gamma: float, forgetting: float) -> None:
        self.rls.set_gains(gamma, forgetting)

    def observe(self, x, f_hat, observer) -> np.ndarray:
        self._phi = self.filter.sample(self.rls.regressors(x))
        if self.clamp:
            self._seen = (x.copy(), x.copy()) if self._seen is None else (
                np.minimum(self._seen[0], x), np.maximum(self._seen[1], x))
            self._model = self.rls.model(*self._seen)
        else:
            self._model = self.rls.model()
        return f_hat - self.rls.fitted(self._phi)

    def sub_step(self, observer) -> None:
        self._phi = self.filter.value

    def advance(self, f_hat, h: float, gain: float) -> None:
        self.rls.advance(self._phi, f_hat, h)
        self.filter.step(h, gain)

    def states(self) -> list:
        return [self.rls.theta, self.rls.covariance] + (
            [] if self.filter.value is None else [self.filter.value])


class TrueFModel(_NonlinearModel):
    """The plant's true ``f`` (the oracle): ``M = f``, nothing learned.

    ``f(x)`` goes through the observer's filter, as :class:`DeclaredBasisModel`'s
    ``phi(x)``, so that the residual ``F_hat - f_filtered`` is the disturbance through it.

    Parameters
    ----------
    true_f : callable
        ``f(x) -> n floats``.
    n : int
    mask : ndarray of bool, optional
        The entries of the (zero) weights recorded (``regressor_mask``).
    trapezoid : bool
        ``model_filter: trapezoid``.
    integrate : callable
        :func:`~dosc_ros.core.prediction.predict_rk4` or ``predict_rosenbrock``.
    """

    def __init__(self, true_f, n: int, mask=None, trapezoid: bool = False,
                 integrate=predict_rk4):
        self.true_f = true_f
        self._model = true_f    # the sample's f (read at each sample: a test may swap it)
        self.n = n
        self.mask = np.tri(n, n + 1, k=1, dtype=bool) if mask is None else mask
        self.theta = np.zeros((n, n + 1))
        self.filter = KnownValueFilter(trapezoid)
        self._integrate = integrate

    @property
    def f_filtered(self):
        """``f(x)`` through the observer's filter (None before the first sample)."""
        return self.filter.value

    def reset(self) -> None:
        self.filter.reset()

    def set_gains(self, gamma: float, forgetting: float) -> None:
        """Nothing is learned: the gains are not used."""

    def observe(self, x, f_hat, observer) -> np.ndarray:
        self._model = self.true_f
        return f_hat - self.filter.sample(np.array([float(v) for v in self._model(x)]))

    def sub_step(self, observer) -> None:
        """Nothing to refresh: ``f`` is filtered at the sample's value."""

    def advance(self, f_hat, h: float, gain: float) -> None:
        self.filter.step(h, gain)

    def states(self) -> list:
        return [] if self.filter.value is None else [self.filter.value]


def make_state_model(settings, true_f=None, regressor_basis=None) -> StateModel:
    """The state model ``settings`` ask for: the true ``f`` if given (the oracle), else the
    declared basis (``basis: declared``, ``regressor_basis`` required), else the generic one.

    Raises
    ------
    ValueError
        ``basis: declared`` without the plant's regressors for this ``n``, or the
        Rosenbrock integrator asked of the generic basis's affine prediction.
    """
    s, n = settings, settings.n
    integrate = predict_rosenbrock if s.prediction_integrator == "rosenbrock" else predict_rk4
    trapezoid = s.model_filter == "trapezoid"
    if s.basis == "declared" and (regressor_basis is None or regressor_basis.n != n):
        raise ValueError("predictor: basis: declared needs the plant's declared "
                         f"regressors for n = {n}")
    if true_f is not None:
        # The oracle records its (zero) weights in the pattern of the basis it was given.
        mask = regressor_basis.mask if s.basis == "declared" else s.mask()
        return TrueFModel(true_f, n, mask=mask, trapezoid=trapezoid, integrate=integrate)
    if s.basis == "declared":
        return DeclaredBasisModel(regressor_basis, s.rls_gamma, s.rls_forgetting,
                                  s.rls_initial_covariance, trapezoid=trapezoid,
                                  clamp=s.model_input_clamp, integrate=integrate)
    if s.prediction_integrator == "rosenbrock":
        raise ValueError("predictor: prediction_integrator: rosenbrock applies to a "
                         "nonlinear model (the oracle's true f or basis: declared); the "
                         "generic basis's affine prediction is computed in closed form")
    return GenericStateModel(n, s.rls_gamma, s.rls_forgetting, s.rls_initial_covariance,
                             mask=s.mask(), fast=s.fast_prediction)
