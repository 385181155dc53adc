"""Gaussian radial-basis-function networks (paper eqs. 5-6)."""

from __future__ import annotations

import numpy as np


class RBFBasis:
    """Gaussian basis with node j centred at ``c_j (1, ..., 1)``.

    ``s_j(Z) = exp(-||Z - c_j 1||^2 / width^2)``.

    Parameters
    ----------
    centres : array_like, shape (N,)
        The scalars ``c_j``; the paper uses ``-5, -4, ..., 5`` (N = 11).
    width : float
        ``eta > 0``; the paper uses 1.
    """

    def __init__(self, centres=np.arange(-5.0, 6.0), width: float = 1.0):
        centres = np.asarray(centres, dtype=float)
        if centres.ndim != 1 or centres.size == 0:
            raise ValueError("rbf centres must be a non-empty 1-D sequence")
        if not np.all(np.isfinite(centres)):
            raise ValueError("rbf centres must be finite")
        if not (np.isfinite(width) and width > 0):
            raise ValueError(f"rbf width must be > 0, got {width!r}")
        self.centres = centres
        self.width = float(width)
        # A 0-d array: a ufunc takes it without converting a Python float every call.
        self._scale = np.array(-1.0 / self.width ** 2)

    @property
    def size(self) -> int:
        """Number of nodes N."""
        return self.centres.size

    def __call__(self, z) -> np.ndarray:
        """Evaluate the N node outputs at one input ``z`` of shape (i,)."""
        z = np.asarray(z, dtype=float)
        diff = z[None, :] - self.centres[:, None]
        return np.exp(-np.einsum("ji,ji->j", diff, diff) / self.width ** 2)

    def cascade(self, x, out=None) -> np.ndarray:
        """Evaluate ``Phi_i(x_1..x_i)`` for every i at once.

        Parameters
        ----------
        x : array_like, shape (n,)
        out : ndarray, shape (n, N), optional
            Where to write the result (saves an allocation per sample).

        Returns
        -------
        ndarray, shape (n, N)
            Row i-1 is ``Phi_i``; the squared distances accumulate over i.
        """
        # Five ufunc calls in place, positional arguments: on a 3 x 11 array the call
        # overhead is the cost.
        d = np.subtract.outer(np.asarray(x, dtype=float), self.centres)
        d *= d
        np.add.accumulate(d, 0, None, d)
        np.multiply(d, self._scale, d)
        return np.exp(d, d if out is None else out)
