"""One integrator: an explicit Runge-Kutta step from a Butcher tableau, and ROS2 beside it.

The fixed-step integrations of the core go through here: the simulated plant over a
sample, the paper controller's and the Padé comparator's internal states over a sample;
the predictor's forecast computes the same steps (``predict_rk4`` is :func:`rk_step`,
the sub-step of ``predict_rosenbrock`` is :func:`rosenbrock_step`, to the last bit).

* :func:`rk_step` takes one explicit Runge-Kutta step of ``x' = f(t, x, *args)``
  defined by a :class:`ButcherTableau` (:data:`RK4`, the classical method, by default).
* :func:`rosenbrock_step` takes one step of ROS2, a linearly implicit (Rosenbrock)
  method of order 2 that is L-stable, for a stiff right-hand side, with a Jacobian given
  or taken by forward differences; it also returns an estimate of its local error.

States are flat sequences of floats (Python lists: the systems here have a handful of
states, for which list arithmetic is several times faster than small numpy arrays).

The arithmetic is done in a fixed order, so that a step gives the same numbers as the
hand-written RK4 each caller had before: ``h a_ij`` and ``t + c_i h`` with ``a_ij, c_i``
in {1/2, 1} equal their ``h / 2`` and ``t + h / 2`` exactly, the weights are applied as
``x + (h / 6) (k1 + 2 ...)`` as they wrote it, and the two summation orders they used are
the tableaux :data:`RK4` and :data:`RK4_TERMWISE` (:attr:`ButcherTableau.groups`).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

__all__ = ["ButcherTableau", "RK4", "RK4_TERMWISE", "EULER", "HEUN", "ROS2_GAMMA",
           "equal_steps", "rk_step", "rosenbrock_step", "lu_factor", "lu_solve"]


def _fused_combine(runs):
    """The one-comprehension form of :func:`_combine` for the two four-stage summation
    orders of :data:`RK4` and :data:`RK4_TERMWISE` (first and last weights 1), or None.

    The same additions and products in the same order as :func:`_combine`; one pass over
    the state instead of two or three (the plant and the controllers step every sample).
    """
    shape = tuple((weight == 1.0, len(run)) for weight, run in runs)
    if len(runs) == 3 and shape[0] == (True, 1) and shape[1][1] == 2 and \
            shape[2] == (True, 1) and runs[0][1] + runs[1][1] + runs[2][1] == (0, 1, 2, 3):
        return _combine_pair if not shape[1][0] else None
    if len(runs) == 4 and shape[0] == (True, 1) and shape[3] == (True, 1) and \
            not shape[1][0] and not shape[2][0] and \
            sum((run for _, run in runs), ()) == (0, 1, 2, 3):
        return _combine_termwise
    return None


def _combine_pair(x, k, runs, scale) -> list:
    """``x + scale ((k1 + w (k2 + k3)) + k4)`` (:data:`RK4`'s grouping)."""
    weight = runs[1][0]
    return [a + scale * ((p + weight * (q + r)) + s)
            for a, p, q, r, s in zip(x, k[0], k[1], k[2], k[3])]


def _combine_termwise(x, k, runs, scale) -> list:
    """``x + scale (((k1 + w2 k2) + w3 k3) + k4)`` (:data:`RK4_TERMWISE`'s order)."""
    second, third = runs[1][0], runs[2][0]
    return [a + scale * (((p + second * q) + third * r) + s)
            for a, p, q, r, s in zip(x, k[0], k[1], k[2], k[3])]


@dataclass(frozen=True)
class ButcherTableau:
    """The coefficients of an explicit Runge-Kutta method of ``s`` stages.

    Stage ``i`` is ``k_i = f(t + c_i h, x + h sum_{j<i} a_ij k_j)`` and the step is
    ``x + (h / denominator) sum_i b_i k_i``.

    Parameters
    ----------
    name : str
    c : sequence of float, shape (s,)
        The nodes; ``c[0]`` must be 0 (an explicit method's first stage is at ``t``).
    a : sequence of sequences of float
        The strictly lower triangle by rows: ``a[i]`` has ``i`` entries
        (``a[0]`` is empty).
    b : sequence of float, shape (s,)
        The weights' numerators: the weights are ``b_i / denominator``.
    denominator : float
        A common denominator of the weights, > 0 (RK4's ``(1, 2, 2, 1) / 6``: the step
        is then ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)`` as the method is written).
    order : int
        The method's classical order, >= 1 (documentation and tests; not used to step).
    groups : sequence of sequences of int, optional
        The floating-point summation order of ``sum_i b_i k_i``: a partition of the
        stages ``0..s-1`` into consecutive runs of equal weights, each run's rates added
        first, then weighted, the runs added left to right. None (the default): each stage
        alone, ``((b_1 k_1 + b_2 k_2) + b_3 k_3) + ...``. Mathematically the same sum;
        in floating point the last bits differ.

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite coefficients, ``c[0] != 0``, a denominator
        that is not > 0, or groups that are not consecutive runs of equal weights
        covering every stage once.
    """

    name: str
    c: tuple
    a: tuple
    b: tuple
    denominator: float = 1.0
    order: int = 1
    groups: tuple | None = None
    _plan: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        c = tuple(float(v) for v in self.c)
        b = tuple(float(v) for v in self.b)
        a = tuple(tuple(float(v) for v in row) for row in self.a)
        s = len(c)
        if s < 1:
            raise ValueError(f"tableau {self.name!r}: needs at least one stage")
        if len(b) != s or len(a) != s:
            raise ValueError(f"tableau {self.name!r}: c, a and b must have one entry per "
                             f"stage, got {len(c)}, {len(a)} and {len(b)}")
        for i, row in enumerate(a):
            if len(row) != i:
                raise ValueError(f"tableau {self.name!r}: row a[{i}] of an explicit method "
                                 f"has {i} entries, got {len(row)}")
        values = c + b + tuple(v for row in a for v in row) + (float(self.denominator),)
        if not all(map(math.isfinite, values)):
            raise ValueError(f"tableau {self.name!r}: coefficients must be finite")
        if c[0] != 0.0:
            raise ValueError(f"tableau {self.name!r}: c[0] must be 0, got {c[0]!r}")
        if not float(self.denominator) > 0:
            raise ValueError(f"tableau {self.name!r}: denominator must be > 0, "
                             f"got {self.denominator!r}")
        if int(self.order) != self.order or self.order < 1:
            raise ValueError(f"tableau {self.name!r}: order must be an integer >= 1, "
                             f"got {self.order!r}")
        groups = tuple((i,) for i in range(s)) if self.groups is None else \
            tuple(tuple(int(i) for i in run) for run in self.groups)
        if [i for run in groups for i in run] != list(range(s)) or not all(groups):
            raise ValueError(f"tableau {self.name!r}: groups must split the stages 0..{s - 1} "
                             f"into consecutive runs, got {self.groups!r}")
        for run in groups:
            if len({b[i] for i in run}) != 1:
                raise ValueError(f"tableau {self.name!r}: the stages of group {run} have "
                                 "different weights")
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "denominator", float(self.denominator))
        object.__setattr__(self, "order", int(self.order))
        object.__setattr__(self, "groups", None if self.groups is None else groups)
        # What rk_step runs: per stage (c_i, its first nonzero a_ij as j, a_ij (j = -1:
        # none), the other nonzero ones); per group of nonzero weight (weight, its stages).
        stages = []
        for ci, row in zip(c, a):
            nonzero = tuple((j, v) for j, v in enumerate(row) if v != 0.0)
            first = nonzero[0] if nonzero else (-1, 0.0)
            stages.append((ci, first[0], first[1], nonzero[1:]))
        runs = tuple((b[run[0]], run) for run in groups if b[run[0]] != 0.0)
        object.__setattr__(self, "_plan", (tuple(stages), runs, _fused_combine(runs)))

    @property
    def stages(self) -> int:
        """The number of stages ``s``."""
        return len(self.c)

    @property
    def weights(self) -> tuple:
        """The weights ``b_i / denominator``, shape (s,)."""
        return tuple(v / self.denominator for v in self.b)

    def order_conditions(self) -> dict:
        """The residuals of the consistency and order conditions up to order 4.

        Returns
        -------
        dict
            ``name -> residual`` (0 when the condition holds): ``row sums`` (the largest
            ``|c_i - sum_j a_ij|``) and, for each order ``p <= self.order`` (at most 4),
            the largest ``|sum ... - 1/gamma|`` of the rooted trees of order ``p``.
        """
        w = self.weights
        s = self.stages
        a = [list(row) + [0.0] * (s - len(row)) for row in self.a]
        c = self.c
        ac = [sum(a[i][j] * c[j] for j in range(s)) for i in range(s)]
        residuals = {"row sums": max(abs(c[i] - sum(a[i])) for i in range(s))}
        trees = {
            1: [(sum(w), 1.0)],
            2: [(sum(wi * ci for wi, ci in zip(w, c)), 1 / 2)],
            3: [(sum(wi * ci * ci for wi, ci in zip(w, c)), 1 / 3),
                (sum(wi * v for wi, v in zip(w, ac)), 1 / 6)],
            4: [(sum(wi * ci ** 3 for wi, ci in zip(w, c)), 1 / 4),
                (sum(wi * ci * v for wi, ci, v in zip(w, c, ac)), 1 / 8),
                (sum(w[i] * sum(a[i][j] * c[j] ** 2 for j in range(s)) for i in range(s)),
                 1 / 12),
                (sum(w[i] * sum(a[i][j] * ac[j] for j in range(s)) for i in range(s)),
                 1 / 24)],
        }
        for p in range(1, min(self.order, 4) + 1):
            residuals[f"order {p}"] = max(abs(value - target) for value, target in trees[p])
        return residuals


#: The classical Runge-Kutta method of order 4, ``x + h/6 (k1 + 2 (k2 + k3) + k4)``
#: (the two midpoint stages added first).
RK4 = ButcherTableau("rk4", c=(0.0, 0.5, 0.5, 1.0),
                     a=((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)),
                     b=(1.0, 2.0, 2.0, 1.0), denominator=6.0, order=4,
                     groups=((0,), (1, 2), (3,)))
#: RK4 summed term by term, ``x + h/6 (((k1 + 2 k2) + 2 k3) + k4)``: the simulated plant's
#: summation order (Examples 1 and 2 keep their numbers to the last bit).
RK4_TERMWISE = replace(RK4, name="rk4-termwise", groups=None)
#: The explicit Euler method (order 1).
EULER = ButcherTableau("euler", c=(0.0,), a=((),), b=(1.0,), order=1)
#: Heun's method, the explicit trapezoidal rule (order 2).
HEUN = ButcherTableau("heun", c=(0.0, 1.0), a=((), (1.0,)), b=(1.0, 1.0), denominator=2.0,
                      order=2)


def equal_steps(span: float, max_step: float | None) -> int:
    """The fewest equal steps over ``span > 0`` with a step ``<= max_step``.

    1 when ``max_step`` is None. A relative slack of 1e-9 keeps ``span = m max_step``
    (up to rounding) at ``m`` steps.
    """
    if max_step is None:
        return 1
    return max(1, int(math.ceil(span / max_step - 1e-9)))


def rk_step(f: Callable, t: float, x: Sequence[float], h: float, *args,
            tableau: ButcherTableau = RK4) -> list:
    """One explicit Runge-Kutta step of ``x' = f(t, x, *args)`` from ``(t, x)`` over ``h``.

    Parameters
    ----------
    f : callable
        ``f(t, x, *args) -> sequence of float, shape (n,)``, the right-hand side. It is
        called once per stage (with the ``x`` given at the first, lists of n floats at
        the others) and must not change ``x``; ``args`` are passed through unchanged (held
        inputs: a torque, a forcing).
    t : float
        The time at the step's start.
    x : sequence of float, shape (n,)
        The state at ``t``.
    h : float
        The step, finite and > 0.
    *args
        Passed to ``f``.
    tableau : ButcherTableau
        The method; :data:`RK4` by default.

    Returns
    -------
    list of float, shape (n,)
        The state at ``t + h``.

    Raises
    ------
    ValueError
        If ``h`` is not finite and > 0, or ``f`` returns other than n values.
    """
    if not 0.0 < h < math.inf:
        raise ValueError(f"rk_step: h must be finite and > 0, got {h!r}")
    stages, runs, fused = tableau._plan
    n = len(x)
    k = []
    for ci, j, aij, rest in stages:
        if j < 0:
            xs = x
        else:
            step = h * aij
            xs = [a + step * r for a, r in zip(x, k[j])]
            for j, aij in rest:
                step = h * aij
                xs = [a + step * r for a, r in zip(xs, k[j])]
        rates = f(t + ci * h if ci else t, xs, *args)
        if len(rates) != n:
            raise ValueError(f"rk_step: f returned {len(rates)} rates for a state of {n}")
        k.append(rates)
    if fused is not None:
        return fused(x, k, runs, h / tableau.denominator)
    return _combine(x, k, runs, h / tableau.denominator)


def _combine(x, k, runs, scale) -> list:
    """``x + scale sum_runs weight (sum of the run's k)``, the runs added left to right.

    The same additions and products in the same order as written out, with the last run
    folded into the final comprehension and a two-stage run added inside its weighting
    (Python 3.11 pays a call per comprehension).
    """
    if not runs:                  # every weight zero: a degenerate tableau
        return list(x)
    total = None
    for weight, run in runs[:-1]:
        if total is not None and len(run) == 2:
            first, second = k[run[0]], k[run[1]]
            if weight == 1.0:
                total = [s + (p + q) for s, p, q in zip(total, first, second)]
            else:
                total = [s + weight * (p + q) for s, p, q in zip(total, first, second)]
            continue
        part = k[run[0]] if len(run) == 1 else _run_sum(k, run)
        if total is None:
            total = part if weight == 1.0 else [weight * p for p in part]
        elif weight == 1.0:
            total = [s + p for s, p in zip(total, part)]
        else:
            total = [s + weight * p for s, p in zip(total, part)]
    weight, run = runs[-1]
    part = k[run[0]] if len(run) == 1 else _run_sum(k, run)
    if total is None:
        if weight == 1.0:
            return [a + scale * p for a, p in zip(x, part)]
        return [a + scale * (weight * p) for a, p in zip(x, part)]
    if weight == 1.0:
        return [a + scale * (s + p) for a, s, p in zip(x, total, part)]
    return [a + scale * (s + weight * p) for a, s, p in zip(x, total, part)]


def _run_sum(k, run) -> list:
    """The rates of the stages of one run, added left to right."""
    part = k[run[0]]
    for i in run[1:]:
        part = [p + r for p, r in zip(part, k[i])]
    return part


#: ROS2's gamma (Verwer, Spee, Blom and Hundsdorfer 1999): L-stable, order 2.
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def rosenbrock_step(f: Callable, t: float, x: Sequence[float], h: float, *args,
                    jacobian: Callable | None = None) -> tuple:
    """One ROS2 step of ``x' = f(t, x, *args)``: linearly implicit, L-stable, order 2.

    With ``J`` the Jacobian ``df/dx`` at ``(t, x)`` and ``W = I - gamma h J``
    (``gamma`` = :data:`ROS2_GAMMA`)::

        W k1 = f(t, x)
        W k2 = f(t + h, x + h k1) - 2 k1
        x+   = x + h (3 k1 + k2) / 2

    The linearisation makes a stiff term (rates of ``1e4 1/s`` at steps of milliseconds,
    where RK4 needs ``h |rate| < 2.8``) decay instead of blowing up. ``f`` is treated as
    autonomous over the step (no ``df/dt`` term): order 2 for inputs held over the step,
    as every caller here holds them.

    Parameters
    ----------
    f : callable
        ``f(t, x, *args) -> sequence of float, shape (n,)``.
    t : float
    x : sequence of float, shape (n,)
    h : float
        The step, finite and > 0.
    *args
        Passed to ``f`` (and to ``jacobian``).
    jacobian : callable, optional
        ``jacobian(t, x, *args) -> (n, n)`` nested sequence (rows), ``df_i/dx_j``. None:
        forward differences, column ``j`` from ``f`` at ``x + delta_j e_j`` with
        ``delta_j = sqrt(eps) max(1, |x_j|)`` (n more evaluations of ``f``).

    Returns
    -------
    x_new : list of float, shape (n,)
        The state at ``t + h``.
    error : list of float, shape (n,)
        ``h |k1 + k2| / 2``, the difference from the embedded linearly implicit Euler
        step: an estimate of the local error, for step-size control.

    Raises
    ------
    ValueError
        If ``h`` is not finite and > 0, or the Jacobian is not n x n.
    ArithmeticError
        If ``W`` is singular (a zero pivot), or an evaluation overflows.
    """
    if not 0.0 < h < math.inf:
        raise ValueError(f"rosenbrock_step: h must be finite and > 0, got {h!r}")
    state = [float(v) for v in x]
    n = len(state)
    f0 = f(t, state, *args)
    scale = -ROS2_GAMMA * h
    if jacobian is None:
        sqrt_eps = _SQRT_EPS
        w = [[0.0] * n for _ in range(n)]
        for col in range(n):
            delta = sqrt_eps * max(1.0, abs(state[col]))
            shifted = list(state)
            shifted[col] += delta
            f1 = f(t, shifted, *args)
            for row in range(n):
                w[row][col] = scale * (f1[row] - f0[row]) / delta
            w[col][col] += 1.0
    else:
        jac = [[float(v) for v in row] for row in jacobian(t, state, *args)]
        if len(jac) != n or any(len(row) != n for row in jac):
            raise ValueError(f"rosenbrock_step: the Jacobian must be {n} x {n}")
        w = [[scale * v for v in row] for row in jac]
        for i in range(n):
            w[i][i] += 1.0
    lu = lu_factor(w)
    k1 = lu_solve(lu, f0)
    f2 = f(t + h, [a + h * c for a, c in zip(state, k1)], *args)
    k2 = lu_solve(lu, [a - 2.0 * c for a, c in zip(f2, k1)])
    half = 0.5 * h
    new = [a + half * (3.0 * p + q) for a, p, q in zip(state, k1, k2)]
    return new, [half * abs(p + q) for p, q in zip(k1, k2)]


_SQRT_EPS = math.sqrt(sys.float_info.epsilon)


def lu_factor(w):
    """LU factors of the small square matrix ``w`` (a list of rows), partial pivoting.

    ``w`` is overwritten. Returns ``(w, pivots)`` for :func:`lu_solve`.

    Raises
    ------
    ArithmeticError
        On a zero pivot (a singular matrix).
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


def lu_solve(lu, rhs) -> list:
    """Solve ``w y = rhs`` with :func:`lu_factor`'s factors; ``rhs`` shape (n,)."""
    w, pivots = lu
    n = len(w)
    y = [rhs[p] for p in pivots]
    for i in range(n):
        y[i] -= sum(w[i][k] * y[k] for k in range(i))
    for i in range(n - 1, -1, -1):
        y[i] = (y[i] - sum(w[i][k] * y[k] for k in range(i + 1, n))) / w[i][i]
    return y
