"""Strict-feedback chains of any order n, for trying the suite at an order of one's choice.

``f_1 = -x1``, ``f_i = 0.1 sin x_{i-1} - x_i`` (i > 1), ``d_i = 0.1 sin(t + i)``, ``b = 1``,
with the declared basis ``[x1]``, ``[x_i, sin x_{i-1}]`` (``predictor.basis: declared``).
``plant: "chain_plants:chain4"`` names the order-4 one; ``chain_orders.py`` writes a params
file for each order (docs/own-plant.md).
"""

import math

from dosc_ros.core.basis import RegressorBasis
from dosc_ros.core.plants import StrictFeedbackPlant


def chain(n, x0=None):
    """The chain of order ``n`` from ``x0`` (default ``(0.5, 0, ..., 0)``)."""
    def f(x):
        return [-x[0]] + [0.1 * math.sin(x[i - 1]) - x[i] for i in range(1, n)]

    def d(t):
        return [0.1 * math.sin(t + i) for i in range(n)]

    def terms(x, xp):
        return [[x[0]]] + [[x[i], xp.sin(x[i - 1])] for i in range(1, n)]

    names = [["x1"]] + [[f"x{i + 1}", f"sin x{i}"] for i in range(1, n)]
    return StrictFeedbackPlant(f, d, 1.0, x0 or [0.5] + [0.0] * (n - 1), name=f"chain{n}",
                               basis=RegressorBasis(names, terms))


def _order(n):
    def factory(x0=None):
        return chain(n, x0)
    factory.__doc__ = f"The chain of order {n}."
    return factory


chain2, chain3, chain4, chain5, chain6, chain8, chain10 = (
    _order(n) for n in (2, 3, 4, 5, 6, 8, 10))
