"""A plant's declared regressor basis: ``f_i(x) ~ theta_i . [1, phi_i(x)]`` (docs/predictor.md).

A plant may declare, per channel ``i``, named regressor functions ``phi_i1..phi_ip_i``
of the state (for a robot arm: the known physics, with unknown masses and frictions).
The predictor's least squares (``predictor.basis: declared``) then learns the weights
of ``[1, phi_i(x)]`` per channel instead of those of the generic ``[1, x_1..x_i]``.

The declaration is one function written once for two uses::

    terms(x, xp) -> [[phi_11, ..., phi_1p_1], ..., [phi_n1, ..., phi_np_n]]

``x`` is indexable by state component (``x[0]`` is ``x_1``) and ``xp`` the math
namespace to use: with a sequence of ``n`` floats and ``xp = math`` each entry is a
float (the prediction evaluates it thousands of times per sample, so the scalar path
must be plain Python); with an array of shape ``(n, m)`` (``m`` states, one per
column) and ``xp = numpy`` each entry has shape ``(m,)`` (vectorised over states).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np


class RegressorBasis:
    """Named regressor functions per channel, with the constant ``1`` first.

    Parameters
    ----------
    names : sequence of sequence of str
        ``names[i]`` names channel ``i``'s declared terms (``p_i`` of them, possibly none),
        in the order ``terms`` returns them.
    terms : callable
        ``terms(x, xp)`` as in the module docstring.

    Attributes
    ----------
    n : int
        Number of channels.
    width : int
        ``1 + max_i p_i``: the padded width of a row of regressors.
    mask : ndarray of bool, shape (n, width)
        ``mask[i, j]``: entry ``j`` of row ``i`` is a regressor (``j = 0`` the constant).
    """

    def __init__(self, names: Sequence[Sequence[str]], terms: Callable):
        self.names = tuple(tuple(str(name) for name in row) for row in names)
        if not self.names:
            raise ValueError("RegressorBasis: names must have one row per channel")
        if not callable(terms):
            raise ValueError("RegressorBasis: terms must be callable")
        self.terms = terms
        self.n = len(self.names)
        self.width = 1 + max(len(row) for row in self.names)
        self.mask = np.zeros((self.n, self.width), dtype=bool)
        for i, row in enumerate(self.names):
            self.mask[i, :1 + len(row)] = True

    def labels(self) -> list:
        """``"i:name"`` of every regressor, row by row (the constant is ``"i:1"``)."""
        return [f"{i + 1}:{name}" for i, row in enumerate(self.names) for name in ("1", *row)]

    def rows(self, x) -> np.ndarray:
        """The padded regressors ``[1, phi_i(x), 0...]`` at one state, shape ``(n, width)``."""
        out = np.zeros((self.n, self.width))
        out[:, 0] = 1.0
        for i, values in enumerate(self._checked(self.terms(x, math))):
            out[i, 1:1 + len(values)] = values
        return out

    def evaluate(self, states) -> np.ndarray:
        """The padded regressors at ``m`` states: ``(m, n)`` in, ``(m, n, width)`` out."""
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != self.n:
            raise ValueError(f"RegressorBasis: states must have shape (m, {self.n}), "
                             f"got {states.shape}")
        m = states.shape[0]
        out = np.zeros((m, self.n, self.width))
        out[:, :, 0] = 1.0
        for i, values in enumerate(self._checked(self.terms(states.T, np))):
            for j, value in enumerate(values):
                out[:, i, 1 + j] = value
        return out

    def model(self, theta, lower=None, upper=None) -> Callable:
        """``zeta -> [theta_i . [1, phi_i(zeta)]]`` as plain Python (floats in, list out).

        ``theta`` (``(n, width)``, zeros in the padding) is copied: the returned model
        keeps the weights of the moment it was made. With ``lower`` and ``upper``
        (``n`` floats each) the model is evaluated at ``zeta`` clipped to that box.
        """
        weights = [list(map(float, row[1:1 + len(names)]))
                   for row, names in zip(np.asarray(theta), self.names)]
        constants = [float(row[0]) for row in np.asarray(theta)]
        terms = self.terms

        def model(zeta):
            return [c + sum(w * p for w, p in zip(ws, values))
                    for c, ws, values in zip(constants, weights, terms(zeta, math))]
        if lower is None:
            return model
        box = list(zip(map(float, lower), map(float, upper)))

        def clipped(zeta):
            return model([lo if z < lo else hi if z > hi else z for z, (lo, hi) in zip(zeta, box)])
        return clipped

    def _checked(self, rows):
        """``rows`` from ``terms``, checked against the declared counts."""
        rows = list(rows)
        if len(rows) != self.n or any(len(v) != len(names)
                                      for v, names in zip(rows, self.names)):
            raise ValueError(f"RegressorBasis: terms returned {[len(v) for v in rows]} terms "
                             f"per channel, declared {[len(r) for r in self.names]}")
        return rows
