"""Recursive least squares with forgetting for a strict-feedback, state-linear model.

Row ``i`` (1-based) fits ``F_i ~ theta_i . phi_i`` with the regressor
``phi_i = [1, x_1, ..., x_i]``:

    e_i      = F_i - theta_i . phi_i
    theta_i' = gamma Gamma_i phi_i e_i
    Gamma_i' = beta Gamma_i - gamma Gamma_i phi_i phi_i^T Gamma_i,
    Gamma_i(0) = g0 I,  theta_i(0) = 0

All rows are held in one padded array (row ``i`` uses its first ``i + 1``
entries; the rest of ``theta_i`` and of ``Gamma_i`` stay exactly 0), so a
sample is a few batched numpy operations. Forward Euler over each sample.
"""

from __future__ import annotations

import math

import numpy as np


class StateLinearRLS:
    """The ``n`` least-squares fits of a strict-feedback state-linear model.

    Parameters
    ----------
    n : int
        Order, >= 1.
    gamma : float
        Adaptation gain ``gamma > 0``.
    forgetting : float
        ``beta >= 0`` (1/s).
    initial_covariance : float
        ``g0 > 0`` in ``Gamma_i(0) = g0 I``.
    mask : array of bool, shape (n, n + 1), optional
        A user-given basis: ``mask[i, j]`` says whether row ``i`` uses regressor ``j``
        (0: the constant, ``j``: ``x_j``). It must lie within the strict-feedback
        pattern (row ``i`` may use ``x_1..x_i`` only); default that whole pattern.
    """

    def __init__(self, n: int, gamma: float, forgetting: float, initial_covariance: float,
                 mask=None):
        if n < 1:
            raise ValueError(f"StateLinearRLS: n must be >= 1, got {n}")
        if not (math.isfinite(initial_covariance) and initial_covariance > 0):
            raise ValueError("StateLinearRLS: initial_covariance must be > 0, "
                             f"got {initial_covariance!r}")
        self.n = n
        self.initial_covariance = float(initial_covariance)
        self.set_gains(gamma, forgetting)
        # mask[i, j]: entry j of row i is a regressor of F_{i+1} (j = 0 is the constant).
        pattern = np.tri(n, n + 1, k=1, dtype=bool)
        if mask is None:
            self.mask = pattern
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (n, n + 1):
                raise ValueError(f"StateLinearRLS: mask must have shape {(n, n + 1)}, "
                                 f"got {mask.shape}")
            if (mask & ~pattern).any():
                raise ValueError("StateLinearRLS: mask may give row i only the constant and "
                                 "x_1..x_i (strict feedback)")
            self.mask = mask
        self.reset()

    def set_gains(self, gamma: float, forgetting: float) -> None:
        if not (math.isfinite(gamma) and gamma > 0):
            raise ValueError(f"StateLinearRLS: gamma must be > 0, got {gamma!r}")
        if not (math.isfinite(forgetting) and forgetting >= 0):
            raise ValueError(f"StateLinearRLS: forgetting must be >= 0, got {forgetting!r}")
        self.gamma = float(gamma)
        self.forgetting = float(forgetting)

    def reset(self) -> None:
        """``theta = 0``, ``Gamma_i = g0 I`` on each row's own entries."""
        self.theta = np.zeros(self.mask.shape)
        eye = np.eye(self.mask.shape[1])
        self.covariance = self.initial_covariance * (
            eye[None, :, :] * self.mask[:, :, None] * self.mask[:, None, :])

    def regressors(self, x) -> np.ndarray:
        """``phi_i(x)`` for every row, shape ``(n, n + 1)`` (zeros past each row's end)."""
        full = np.concatenate([[1.0], np.asarray(x, dtype=float)])
        return self.mask * full

    def fitted(self, phi: np.ndarray) -> np.ndarray:
        """``theta_i . phi_i`` for every row."""
        return np.einsum("ij,ij->i", self.theta, phi)

    def evaluate(self, x) -> np.ndarray:
        """The model ``theta_i . phi_i(x)`` at the state ``x``."""
        return self.theta[:, 0] + self.theta[:, 1:] @ np.asarray(x, dtype=float)

    def advance(self, phi: np.ndarray, target, dt: float) -> np.ndarray:
        """One Euler step of the fits towards ``target`` (``F``); returns the errors ``e_i``."""
        e = np.asarray(target, dtype=float) - self.fitted(phi)
        g_phi = np.einsum("ijk,ik->ij", self.covariance, phi)   # Gamma_i phi_i
        gamma = self.gamma
        self.theta = self.theta + (dt * gamma) * g_phi * e[:, None]
        # Gamma symmetric: Gamma phi phi^T Gamma = (Gamma phi)(Gamma phi)^T.
        self.covariance = self.covariance + dt * (
            self.forgetting * self.covariance - gamma * g_phi[:, :, None] * g_phi[:, None, :])
        return e

    @property
    def theta_rows(self) -> list:
        """``theta_i`` without padding, one list per row."""
        return [self.theta[i, :i + 2].tolist() for i in range(self.n)]


class DeclaredBasisRLS(StateLinearRLS):
    """The same least squares on a plant's declared basis ``[1, phi_i(x)]`` per row.

    Parameters
    ----------
    basis : RegressorBasis
        The regressor functions (:mod:`dosc_ros.core.basis`); its ``n`` is the order.
    gamma, forgetting, initial_covariance : float
        As :class:`StateLinearRLS`.

    Notes
    -----
    :meth:`regressors` is ``phi(x)`` itself; the controller filters it (the observer's
    filter ``l / (s + l)``) before :meth:`advance`, since for a nonlinear basis the
    filtered features differ from the features of the filtered state.
    """

    def __init__(self, basis, gamma: float, forgetting: float, initial_covariance: float):
        super().__init__(basis.n, gamma, forgetting, initial_covariance)
        self.basis = basis
        self.mask = basis.mask
        self.reset()

    def regressors(self, x) -> np.ndarray:
        """``[1, phi_i(x)]`` padded, shape ``(n, width)``."""
        return self.basis.rows(x)

    def evaluate(self, x) -> np.ndarray:
        """The model ``theta_i . [1, phi_i(x)]`` at the state ``x``."""
        return self.fitted(self.basis.rows(x))

    def model(self, lower=None, upper=None):
        """The current model as a plain-Python function of one state (for the prediction),
        optionally evaluated at the state clipped to the box ``[lower, upper]``."""
        return self.basis.model(self.theta, lower, upper)

    @property
    def theta_rows(self) -> list:
        """``theta_i`` without padding, one list per row."""
        return [self.theta[i, self.mask[i]].tolist() for i in range(self.n)]
