"""An order-4 plant of one's own: a single-link arm with a flexible joint (Spong's model).

``I q1'' + M g L sin q1 + k (q1 - q2) = 0`` (the link), ``J q2'' - k (q1 - q2) = u`` (the
motor). In the coordinates ``x = (q1, q1', q1'', q1''')`` it is strict-feedback of order 4:
``x1' = x2``, ``x2' = x3``, ``x3' = x4``, ``x4' = f4(x) + b u + d4(t)`` with
``f4 = a x2^2 sin x1 - a x3 cos x1 - (c + e) x3 - e a sin x1``, ``a = M g L / I``,
``c = k / I``, ``e = k / J`` and ``b = k / (I J)`` (1 with the nominal values). ``d4`` is a
torque disturbance on the motor. Used by ``docs/own-plant.md``:
``plant: "my_plant4:flexible_arm"`` (run from this folder, or with it on PYTHONPATH).
"""

import math

from dosc_ros.core.basis import RegressorBasis
from dosc_ros.core.plants import Coefficient, StrictFeedbackPlant

#: The coefficients the plant declares (``plant_coefficients: [a, c, e]``), each > 0.
COEFFICIENTS = (Coefficient("a", 1.0, above=0.0), Coefficient("c", 1.0, above=0.0),
                Coefficient("e", 1.0, above=0.0))


def _terms(x, xp):
    """f4's regressors without its coefficients (f1 = f2 = f3 = 0: nothing to learn)."""
    return ([], [], [], [x[1] * x[1] * xp.sin(x[0]), x[2] * xp.cos(x[0]), x[2],
                         xp.sin(x[0])])


BASIS = RegressorBasis([[], [], [], ["x2^2 sin x1", "x3 cos x1", "x3", "sin x1"]], _terms)


def flexible_arm(x0=(0.5, 0.0, 0.0, 0.0), coefficients=None):
    """The flexible-joint arm; ``coefficients`` = (a, c, e), default (1, 1, 1)."""
    a, c, e = [k.nominal for k in COEFFICIENTS] if not coefficients else coefficients

    def f(x):
        x1, x2, x3 = x[0], x[1], x[2]
        return [0.0, 0.0, 0.0,
                a * x2 * x2 * math.sin(x1) - a * x3 * math.cos(x1) - (c + e) * x3
                - e * a * math.sin(x1)]

    def d(t):
        return [0.0, 0.0, 0.0, 0.2 * math.sin(0.5 * t)]

    return StrictFeedbackPlant(f, d, b=c * e, x0=x0, name="flexible-arm", basis=BASIS,
                               coefficients=COEFFICIENTS)
