"""Strict-feedback plants (paper eq. 1): the two examples and a generic one.

``x_i' = f_i(x_1..x_i) + x_{i+1} + d_i(t)`` for ``i < n`` and
``x_n' = f_n(x) + b u + d_n(t)``, where ``u = D(v(t - tau))`` is the torque the
actuator applies. ``f`` and ``d`` are unknown to the controller; the plant
also reports the lumped terms the disturbance observers should follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence


from .basis import RegressorBasis
from .disturbance import SinusoidDisturbance  # noqa: F401 - re-exported (its home was here)
from .integrate import RK4_TERMWISE, rk_step
from .model_errors import ModelDomainError  # noqa: F401 - re-exported
from .open_loop import open_loop_escape_time  # noqa: F401 - re-exported (its home was here)


@dataclass(frozen=True)
class Coefficient:
    """One coefficient a plant's factory takes (the ``plant_coefficients`` parameter).

    Attributes
    ----------
    name : str
    nominal : float
        The value the plant has when none is given.
    above : float or None
        Admissible values are ``> above`` (the robot's constants: ``> 0``); None: any
        finite value.
    """

    name: str
    nominal: float
    above: float | None = None

    def error(self, value) -> str | None:
        """Why ``value`` is not admissible, or None."""
        if not math.isfinite(value):
            return f"{self.name} must be finite, got {value!r}"
        if self.above is not None and not value > self.above:
            return f"{self.name} must be > {self.above:g}, got {value!r}"
        return None


_KEEP = object()   # StrictFeedbackPlant._copy: keep this attribute



class StrictFeedbackPlant:
    """A strict-feedback plant of order ``n >= 2``.

    Parameters
    ----------
    f : callable or sequence of callables
        ``f(x) -> sequence of n floats`` or ``[f_1, ..., f_n]``, each ``f_i(x)``
        taking the whole state (of which it may use only ``x_1..x_i``).
    d : callable or sequence of callables or None
        ``d(t) -> sequence of n floats`` or ``[d_1, ..., d_n]``; None is zero.
    b : float
        Input gain, nonzero.
    x0 : sequence of float, shape (n,)
        Initial state.
    name : str
        A label for outputs.
    open_loop_stable : bool
        Whether the plant is declared stable with ``u = 0`` (the predictor's
        identification phase is refused otherwise).
    basis : RegressorBasis, optional
        Regressor functions the plant declares for a model of ``f``
        (``predictor.basis: declared``): its structure, not its coefficients.
    substeps : int
        RK4 steps per :meth:`step` (the ``plant_substeps`` parameter), >= 1: a fidelity
        option of the simulated plant, not of any controller. 1 (the default) is one RK4
        step over the sample; m > 1 integrates the same sample in m equal steps, for a
        plant driven where it is stiff (Example 1's ``0.1 x1 x2 exp(-x3)`` below
        ``x3 ~ -8``, whose rate RK4 at 1 ms no longer integrates stably).
    coefficients : sequence of Coefficient
        The coefficients its factory takes as ``coefficients=`` (names, nominal values,
        admissible ranges), in order; empty (the default): it takes none.
    disturbance_known : bool
        Whether ``d`` is the plant's true disturbance, so that :meth:`observer_truth` is
        the ground truth of the observers. False for a plant whose disturbance is not
        known (``d`` then only drives the simulation, or is None): its runs record no
        truth (NaN, an empty cell, ``"truth": {"available": false}``), never zeros.
    """

    def __init__(self, f, d, b: float, x0, name: str = "generic",
                 open_loop_stable: bool = False, basis: RegressorBasis | None = None,
                 substeps: int = 1, coefficients: Sequence[Coefficient] = (),
                 disturbance_known: bool = True):
        x0 = [float(v) for v in x0]
        n = len(x0)
        if n < 2:
            raise ValueError(f"plant order n must be >= 2, got {n}")
        if not all(math.isfinite(v) for v in x0):
            raise ValueError(f"plant x0 must be finite, got {x0}")
        if not (math.isfinite(b) and b != 0):
            raise ValueError(f"plant input gain b must be finite and nonzero, got {b!r}")
        self.n = n
        self.b = float(b)
        self.x0 = x0
        self.name = name
        self.open_loop_stable = bool(open_loop_stable)
        if basis is not None and basis.n != n:
            raise ValueError(f"plant basis has {basis.n} channels, expected {n}")
        self.basis = basis
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"plant substeps must be an integer >= 1, got {substeps!r}")
        self.substeps = int(substeps)
        self.coefficients = tuple(coefficients)
        if not all(isinstance(c, Coefficient) for c in self.coefficients):
            raise ValueError("plant coefficients must be Coefficient declarations")
        self.disturbance_known = bool(disturbance_known)
        self._f = _as_vector_function(f, n, "f")
        self._d = _as_vector_function(d, n, "d") if d is not None else (lambda t: [0.0] * n)
        self._input_rhs = _held_input_rhs(self._f, self._d)

    def _copy(self, d=_KEEP, x0=None, substeps=None) -> "StrictFeedbackPlant":
        return StrictFeedbackPlant(self._f, self._d if d is _KEEP else d, self.b,
                                   self.x0 if x0 is None else x0, name=self.name,
                                   open_loop_stable=self.open_loop_stable, basis=self.basis,
                                   substeps=self.substeps if substeps is None else substeps,
                                   coefficients=self.coefficients,
                                   disturbance_known=self.disturbance_known)

    def with_disturbance(self, d) -> "StrictFeedbackPlant":
        """The same plant (``f``, ``b``, ``x0``, name) with the disturbance ``d`` instead."""
        return self._copy(d=d)

    def with_substeps(self, substeps: int) -> "StrictFeedbackPlant":
        """The same plant integrated in ``substeps`` RK4 steps per :meth:`step`."""
        return self._copy(substeps=substeps)

    def with_x0(self, x0) -> "StrictFeedbackPlant":
        """The same plant started from ``x0`` (of length n)."""
        if len(list(x0)) != self.n:
            raise ValueError(f"plant x0 has {len(list(x0))} entries, the plant's order is "
                             f"{self.n}")
        return self._copy(x0=x0)

    @property
    def truth_reason(self) -> str | None:
        """Why the plant has no observer ground truth (one line), or None when it has."""
        if self.disturbance_known:
            return None
        return (f"plant {self.name!r} declares its disturbance unknown "
                "(disturbance_known=False): no ground truth for the observers")

    def f(self, x) -> list[float]:
        """The unknown nonlinearities ``f_1..f_n`` at state ``x``."""
        return self._f(x)

    def d(self, t: float) -> list[float]:
        """The disturbances ``d_1..d_n`` at time ``t``."""
        return self._d(t)

    def rhs(self, t: float, x, u: float) -> list[float]:
        """``dx/dt`` with the applied torque ``u`` held."""
        return self._input_rhs(t, x, self.b * u)

    def step(self, t: float, x, u: float, dt: float) -> list[float]:
        """Advance ``x`` over ``[t, t + dt]`` by one RK4 step with ``u`` held.

        :func:`~.integrate.rk_step` with :data:`~.integrate.RK4_TERMWISE` (the classical
        weights summed term by term, the order this plant has always used); ``f`` and ``d``
        are evaluated at each of the four stages (``d`` twice at ``t + dt/2``). With
        ``substeps = m > 1`` the interval is split into ``m`` equal RK4 steps of ``dt / m``
        (step ``j`` starting at ``t + j dt / m``).
        """
        rhs, bu = self._input_rhs, self.b * u
        if self.substeps == 1:
            return rk_step(rhs, t, x, dt, bu, tableau=RK4_TERMWISE)
        m = self.substeps
        h = dt / m
        for j in range(m):
            x = rk_step(rhs, t + j * h, x, h, bu, tableau=RK4_TERMWISE)
        return x

    def observer_truth(self, t: float, x, v: float, u: float, deadzone) -> list[float]:
        """What each observer's ``D_hat_i`` converges to at sample time ``t``.

        ``f_i(x) + d_i(t)`` for ``i < n``; for ``i = n`` also the input terms the
        controller does not model: ``(b - 1) u + D(v) - m v``, where ``u`` is the
        applied (delayed) torque and ``v`` the current command (with b = 1, as
        in both examples, this is the spec's ``D(v) - m v``). With ``disturbance_known``
        False these values are not the truth (its ``d`` is not the plant's): a record of its
        runs shows none (:attr:`truth_reason`).
        """
        f = self._f(x)
        d = self._d(t)
        truth = [fi + di for fi, di in zip(f, d)]
        truth[-1] += (self.b - 1.0) * u + deadzone(v) - deadzone.m * v
        return truth


def _held_input_rhs(f: Callable, d: Callable) -> Callable:
    """``rhs(t, x, bu)``: ``dx/dt`` with the input term ``b u`` held (what ``step``
    integrates); ``f`` and ``d`` bound in the closure, as it runs four times a step."""
    def rhs(t, x, bu):
        fx, dist = f(x), d(t)
        dx = [fi + x_next + di for fi, x_next, di in zip(fx, x[1:], dist)]   # i < n
        dx.append(fx[-1] + bu + dist[-1])
        return dx
    return rhs


def _returns_float_list(func: Callable) -> Callable:
    """Mark a built-in plant function that already returns a list of n floats.

    The plant then calls it directly instead of through the converting, length-checking
    wrapper that user callables get (a few microseconds per RK4 stage).
    """
    func.returns_float_list = True
    return func


def _as_vector_function(spec, n: int, name: str) -> Callable:
    if callable(spec) and getattr(spec, "returns_float_list", False):
        return spec
    if callable(spec):
        def vector(arg):
            out = [float(v) for v in spec(arg)]
            if len(out) != n:
                raise ValueError(f"plant {name} returned {len(out)} values, expected {n}")
            return out
        return vector
    funcs = list(spec)
    if len(funcs) != n or not all(callable(g) for g in funcs):
        raise ValueError(f"plant {name} must be a callable or {n} callables")
    return lambda arg: [float(g(arg)) for g in funcs]


# --- Example 1: third-order numerical system -------------------------------
# [reading] f_1 = -x1 - sin x1; f_2 = x1^2 + x1 x2 + x2 cos x1 ("X7" read as x1^2);
# f_3 = 0.1 x1 x2 exp(-x3) + 0.5 x3 cos(x1 x2) (the exponent is garbled in the OCR).

@_returns_float_list
def _example1_f(x: Sequence[float]) -> list[float]:
    x1, x2, x3 = x[0], x[1], x[2]
    try:    # free in Python 3.11 unless raised: math's only ValueError here is a domain error
        return [-x1 - math.sin(x1),
                x1 * x1 + x1 * x2 + x2 * math.cos(x1),
                0.1 * x1 * x2 * math.exp(-x3) + 0.5 * x3 * math.cos(x1 * x2)]
    except ValueError as exc:
        raise ModelDomainError(str(exc)) from exc


@_returns_float_list
def _example1_d(t: float) -> list[float]:
    try:
        return [0.5 * math.cos(t), math.sin(0.5 * t),
                math.sin(0.2 * t) + 0.5 * math.cos(0.1 * t)]
    except ValueError as exc:
        raise ModelDomainError(str(exc)) from exc


#: Example 1's coefficients and their nominal values: ``f_1 = -a1 x1 - a2 sin x1``,
#: ``f_2 = a3 x1^2 + a4 x1 x2 + a5 x2 cos x1``,
#: ``f_3 = a6 x1 x2 exp(-x3) + a7 x3 cos(x1 x2)``.
EXAMPLE1_COEFFICIENTS = {"a1": 1.0, "a2": 1.0, "a3": 1.0, "a4": 1.0, "a5": 1.0, "a6": 0.1,
                         "a7": 0.5}
#: The same, as the plant declares them (any finite value).
EXAMPLE1_DECLARED = tuple(Coefficient(k, v) for k, v in EXAMPLE1_COEFFICIENTS.items())


def _example1_f_with(a) -> Callable:
    """Example 1's f with the coefficients ``a = (a1, ..., a7)``."""
    a1, a2, a3, a4, a5, a6, a7 = (float(v) for v in a)

    @_returns_float_list
    def f(x):
        x1, x2, x3 = x[0], x[1], x[2]
        try:
            return [-a1 * x1 - a2 * math.sin(x1),
                    a3 * x1 * x1 + a4 * x1 * x2 + a5 * x2 * math.cos(x1),
                    a6 * x1 * x2 * math.exp(-x3) + a7 * x3 * math.cos(x1 * x2)]
        except ValueError as exc:
            raise ModelDomainError(str(exc)) from exc
    return f


def _example1_terms(x, xp):
    """Example 1's true terms (:func:`_example1_f_with` without its coefficients)."""
    x1, x2, x3 = x[0], x[1], x[2]
    x1x2 = x1 * x2
    try:    # with xp = math (numpy warns instead)
        return ([x1, xp.sin(x1)], [x1 * x1, x1x2, x2 * xp.cos(x1)],
                [x1x2 * xp.exp(-x3), x3 * xp.cos(x1x2)])
    except ValueError as exc:
        raise ModelDomainError(str(exc)) from exc


#: Example 1's declared basis: the terms of f whose weights are ``-a1, -a2``,
#: ``a3, a4, a5`` and ``a6, a7`` (each channel's constant comes first in the model).
EXAMPLE1_BASIS = RegressorBasis(
    [["x1", "sin x1"], ["x1^2", "x1 x2", "x2 cos x1"], ["x1 x2 exp(-x3)", "x3 cos(x1 x2)"]],
    _example1_terms)


def example1_plant(x0=(0.5, 0.0, 0.0), coefficients=None) -> StrictFeedbackPlant:
    """The paper's Example 1, ``x(0) = (0.5, 0, 0)``.

    ``coefficients`` (a1..a7 of :data:`EXAMPLE1_COEFFICIENTS`, in that order) replace
    the nominal ones; None keeps the paper's (and its faster f).
    """
    f = _example1_f
    if coefficients is not None:
        f = _example1_f_with(check_coefficients(EXAMPLE1_DECLARED, coefficients, "example1"))
    return StrictFeedbackPlant(f, _example1_d, 1.0, x0, name="example1",
                               open_loop_stable=False, basis=EXAMPLE1_BASIS,
                               coefficients=EXAMPLE1_DECLARED)


# --- Example 2: one-link robot ----------------------------------------------

ROBOT_CONSTANTS = {"D": 1.0, "B": 1.0, "M": 1.0, "K_m": 10.0, "H": 0.5, "N": 10.0}
#: The robot's constants as the plant declares them: physical constants, each > 0.
ROBOT_DECLARED = tuple(Coefficient(k, v, above=0.0) for k, v in ROBOT_CONSTANTS.items())


def _robot_terms(x, xp):
    """The robot's physics without its constants: x1' = x2 (kinematics), sin q and friction."""
    try:
        return ([], [xp.sin(x[0]), x[1]], [x[1], x[2]])
    except ValueError as exc:
        raise ModelDomainError(str(exc)) from exc


#: Example 2's declared basis: ``f_2 = -(N/D) sin x1 - (B/D) x2``,
#: ``f_3 = -(K_m/(M D)) x2 - (H/M) x3`` with D, B, M, K_m, H, N unknown; ``f_1 = 0``.
ROBOT_BASIS = RegressorBasis([[], ["sin x1", "x2"], ["x2", "x3"]], _robot_terms)


def example2_plant(x0=(0.0, 0.0, 0.0), disturbance_frequencies=(1.0, 2.0, 1.0),
                   coefficients=None, **constants) -> StrictFeedbackPlant:
    """The paper's Example 2: ``D q'' + B q' + N sin q = I``, ``M I' + H I = -K_m q' + u``.

    State ``x = (q, q', I/D)``. ``disturbance_frequencies`` (default the
    paper's 1, 2, 1 rad/s) moves ``d = (0.3 sin w1 t, 0.2 sin w2 t, 0.3 cos w3 t)``.
    ``coefficients`` gives D, B, M, K_m, H, N in that order (as the
    ``plant_coefficients`` parameter does); keyword constants override single ones.
    """
    if coefficients is not None:
        given = check_coefficients(ROBOT_DECLARED, coefficients, "example2")
        constants = {**dict(zip(ROBOT_CONSTANTS, given)), **constants}
    unknown = set(constants) - set(ROBOT_CONSTANTS)
    if unknown:
        raise ValueError(f"example2 plant: unknown constants {sorted(unknown)}")
    c = {**ROBOT_CONSTANTS, **constants}
    for key, value in c.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"example2 plant: {key} must be > 0, got {value!r}")
    D, B, M, K_m, H, N = (c[k] for k in ("D", "B", "M", "K_m", "H", "N"))
    w1, w2, w3 = (float(w) for w in disturbance_frequencies)
    # The coefficients of f, each computed once as f wrote it (five calls a sample).
    sin_gain, rate_gain = -(N / D), (B / D)
    back_emf, resistance = -(K_m / (M * D)), (H / M)

    @_returns_float_list
    def f(x):
        try:
            return [0.0, sin_gain * math.sin(x[0]) - rate_gain * x[1],
                    back_emf * x[1] - resistance * x[2]]
        except ValueError as exc:
            raise ModelDomainError(str(exc)) from exc

    @_returns_float_list
    def d(t):
        try:
            return [0.3 * math.sin(w1 * t), 0.2 * math.sin(w2 * t), 0.3 * math.cos(w3 * t)]
        except ValueError as exc:
            raise ModelDomainError(str(exc)) from exc

    name = "example2" if (w1, w2, w3) == (1.0, 2.0, 1.0) else "example2-shifted-disturbance"
    return StrictFeedbackPlant(f, d, 1.0 / (M * D), x0, name=name, open_loop_stable=True,
                               basis=ROBOT_BASIS, coefficients=ROBOT_DECLARED)


def example2_shifted_plant(x0=(0.0, 0.0, 0.0), coefficients=None) -> StrictFeedbackPlant:
    """Example 2 with its disturbance at other frequencies (0.37, 1.7, 2.9 rad/s)."""
    return example2_plant(x0, disturbance_frequencies=(0.37, 1.7, 2.9),
                          coefficients=coefficients)


#: The built-in plants, by name. They are declared as entry points of the group
#: ``dosc_ros.plants`` (setup.py) like any installed plant; this table is the fallback of a
#: checkout that is not installed. A plant of one's own is named ``module:attribute`` or
#: given an entry point (:mod:`dosc_ros.core.plant_registry`), not added here.
PLANTS: dict[str, Callable[..., StrictFeedbackPlant]] = {
    "example1": example1_plant,
    "example2": example2_plant,
    "example2-shifted-disturbance": example2_shifted_plant,
}


def check_coefficients(declared: Sequence[Coefficient], coefficients,
                       plant: str = "the plant") -> list[float]:
    """``coefficients`` as floats, checked against a plant's ``declared`` ones.

    Raises
    ------
    ValueError
        ``plant_coefficients: ...`` naming the plant and what is wrong: a plant that takes
        none, the wrong number, or a value outside a coefficient's admissible range.
    """
    values = [float(v) for v in coefficients]
    if not declared:
        raise ValueError(f"plant_coefficients: plant {plant!r} takes no coefficients")
    if len(values) != len(declared):
        raise ValueError(f"plant_coefficients: plant {plant!r} takes {len(declared)} "
                         f"({', '.join(c.name for c in declared)}), got {len(values)}")
    for coefficient, value in zip(declared, values):
        error = coefficient.error(value)
        if error is not None:
            raise ValueError(f"plant_coefficients: {error}")
    return values


def make_plant(name: str, x0=None, coefficients=None) -> StrictFeedbackPlant:
    """Build a built-in plant by name (:data:`PLANTS`), optionally with its own ``x0`` and
    coefficients; :func:`dosc_ros.core.plant_registry.make_plant` takes any reference.

    ``coefficients`` empty or None keeps the plant's nominal ones.
    """
    if name not in PLANTS:
        raise ValueError(f"plant: unknown plant {name!r}; known: {sorted(PLANTS)}")
    options = {"coefficients": list(coefficients)} if coefficients else {}
    return PLANTS[name](**options) if x0 is None else PLANTS[name](tuple(x0), **options)
