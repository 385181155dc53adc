"""Registry of controller methods: a new method is one entry.

Each entry builds a controller object from the flat parameter dict. A
controller object offers ``command(t, x) -> ControlOutput``, ``advance(dt)``,
``update(t, x, dt)``, ``reset()``, ``state_is_finite()``, ``n``, ``reference``
(the ``y_d`` it tracks) and ``set_parameters(params)`` (live tuning between
samples; raises ValueError for a change it cannot apply). Method-specific
signals go in ``ControlOutput.extras`` (name -> float or list of floats); the
controller node publishes them on its internals topic.

Each entry also names the parameter groups it reads (:class:`MethodParameters`, defined
in the method's own module beside the code that reads them): registering the method hands
them to the validator, and a controller node running it declares those groups and the
common schema only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .components import (make_deadzone_from_params, make_delay_from_params,
                         make_reference_from_params)
from .controller import (PAPER_GROUP, RBF_GROUP, PaperController,
                         paper_gains_from_params)
from .pade import PADE_GROUP, PadeController, pade_gains_from_params
from .param_registry import use_method_registry
from .parameters import register_method_parameters
from .pid import PID_GROUP, PidController, pid_gains_from_params
from .predictor import build_predictor
from .predictor_params import PREDICTOR_GROUP


@dataclass(frozen=True)
class Method:
    """A controller method.

    Attributes
    ----------
    name : str
    description : str
    build : callable
        ``build(params) -> controller``.
    oracle : bool
        True for a bound that is not an admissible controller (uses the true plant).
    needs_positive_delay : bool
        True for a method defined only for ``tau(t) > 0`` (a delay search starts above 0).
    parameters : tuple of MethodParameters
        The parameter groups the method reads (beyond the common schema).
    """

    name: str
    description: str
    build: Callable
    oracle: bool = False
    needs_positive_delay: bool = False
    parameters: tuple = ()


def _paper_builder(**options):
    def build(params):
        return PaperController(paper_gains_from_params(params, **options),
                               make_deadzone_from_params(params), make_delay_from_params(params),
                               make_reference_from_params(params), max_step=params["dt"])
    return build


METHODS: dict[str, Method] = {}
use_method_registry(METHODS)   # the schema checks `method` against this registry


def register(method: Method) -> Method:
    """Add a method to the registry (replacing one of the same name), and its parameter
    groups to the validator."""
    for group in method.parameters:
        register_method_parameters(group)
    METHODS[method.name] = method
    return method


_PAPER = (PAPER_GROUP, RBF_GROUP)
register(Method("paper", "the paper's controller: DSC + RBF + observers + auxiliary system",
                _paper_builder(), parameters=_PAPER))
register(Method("no-compensation", "the paper's controller with the auxiliary system off "
                "(mu = 0)", _paper_builder(aux_enabled=False), parameters=_PAPER))
register(Method("no-observer", "the paper's controller with the disturbance observers off "
                "(D_hat = 0)", _paper_builder(observer_enabled=False), parameters=_PAPER))


def _predictor_builder(oracle: bool):
    def build(params):
        return build_predictor(params, oracle=oracle)
    return build


register(Method("predictor", "predictor feedback beyond the paper: lumped-term observer, "
                "state-linear model by recursive least squares, DSC on the state predicted at "
                "the arrival time (docs/predictor.md)", _predictor_builder(False),
                parameters=(PREDICTOR_GROUP,)))
register(Method("predictor-true-f", "ORACLE, not an admissible controller: the predictor given "
                "the plant's true f (only the disturbances unknown, held or forecast as in the "
                "predictor); what a better model of f could give, not a bound on what a "
                "predictor can do", _predictor_builder(True), oracle=True,
                parameters=(PREDICTOR_GROUP,)))


def _pade_builder(params):
    return PadeController(pade_gains_from_params(params), make_delay_from_params(params),
                          make_reference_from_params(params), max_step=params["dt"])


register(Method("pade", "a Padé-approximation design of the family the paper compares against "
                "(not [53] itself): first-order Padé state, adaptive neural DSC with RBF "
                "networks and observers over n + 1 steps (docs/pade.md)", _pade_builder,
                needs_positive_delay=True, parameters=(PADE_GROUP, RBF_GROUP)))


def _pid_builder(params):
    return PidController(pid_gains_from_params(params), make_reference_from_params(params),
                         params["n"], params["dt"])


register(Method("pid", "baseline: the discrete PID of ros2_control's control_toolbox on "
                "y_d - y (gains, integral clamp and anti-windup, derivative on the filtered "
                "error, optional feed-forward of dy_d/dt), no model of the delay or the "
                "dead-zone (pid.* parameters)", _pid_builder, parameters=(PID_GROUP,)))
