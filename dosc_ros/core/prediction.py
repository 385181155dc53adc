"""The prediction: the plant's model integrated over the horizon (``docs/predictor.md``).

The predictor integrates its strict-feedback model of the plant,
``x_i' = x_{i+1} + M_i(x)``, ``x_n' = M_n(x) + b u``, from the state ``x(t)`` over
``[t, sigma]`` in equal steps (:func:`prediction_steps`), with the torques already
committed averaged over each step:

* the affine model of the generic basis (:func:`linear_model_matrices`) by RK4, as a
  step loop (:func:`predict_affine_loop`) or in closed form (:func:`predict_affine_fast`,
  the same numbers to round-off);
* a nonlinear model (the oracle's true f, the declared basis) by RK4
  (:func:`predict_rk4`) or by the L-stable Rosenbrock method ROS2
  (:func:`predict_rosenbrock`) where the model is stiff.

Each takes an optional per-step forcing (the residual's forecast over the horizon).
"""

from __future__ import annotations

import math

import numpy as np

from .integrate import RK4_TERMWISE, equal_steps, rk_step, rosenbrock_step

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
        x = np.array(rk_step(_affine_rates, 0.0, x, h, A, g, tableau=RK4_TERMWISE))
    return x


def _affine_rates(t, x, A, g) -> list:
    """``A x + g`` (``x' = A x + g`` with ``g`` held over the step)."""
    return (A @ np.asarray(x) + g).tolist()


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
    u_steps = np.asarray(u_steps, dtype=float)
    steps = u_steps.size
    x0 = np.asarray(x0, dtype=float)
    if steps == 0:
        return x0.copy()
    R, S = _rk4_affine_maps(A, h, x0.size)
    # The rows of power j: R^j x0, R^j S c, R^j S b e_n (and R^j S e_1..e_n when forced),
    # weighted by 1, 1, u_{N-1-j} (and r_{N-1-j}); row-major weights (j, k) match the
    # rows width j + k: one matrix-vector product. Unforced, the forcing's n rows per
    # power are not built (zero weights would cost n more rows in every doubling).
    seeds = [x0, S @ np.asarray(c, dtype=float), b * S[:, -1]]
    if forcing_steps is not None:
        seeds.extend(S.T)
    width = len(seeds)
    krylov = _powers_by_doubling(seeds, R, steps)
    weights = np.zeros((steps, width))
    weights[:, 1] = 1.0
    weights[:, 2] = u_steps[::-1]
    if forcing_steps is not None:
        weights[:, 3:] = np.asarray(forcing_steps, dtype=float)[::-1]
    return R @ krylov[width * (steps - 1)] + weights.ravel() @ krylov[:width * steps]


def _chain_rhs(model, b: float, n: int):
    """The chain's right-hand side ``rhs(t, x, u, r)``: ``x_{i+1} + m_i(x) (+ r_i)`` for
    i < n, ``m_n(x) (+ r_n) + b u`` last (``r``, a forcing per channel, may be None)."""
    def rhs(t, state, u, r):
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
    for j, u in enumerate(u_steps):
        r = forcing[j] if forcing_steps is not None else None
        x = rk_step(rhs, 0.0, x, h, u, r)
    return np.array(x)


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
    smallest = h / 2 ** ROS2_MAX_HALVINGS
    isfinite = math.isfinite
    rhs = _chain_rhs(model, b, n)

    g = h
    for j, u in enumerate(u_steps):
        r = None if forcing is None else forcing[j]
        left = h
        while left > 0:
            g = min(g, left)
            try:
                new, error = rosenbrock_step(rhs, 0.0, x, g, u, r)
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


def prediction_steps(horizon: float, max_step: float) -> int:
    """Equal RK4 steps over ``horizon``: the fewest with a step ``<= max_step``."""
    return 0 if horizon <= 0 else equal_steps(horizon, max_step)

