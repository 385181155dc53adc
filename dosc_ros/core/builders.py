"""Build the core objects (plant, actuator, controller) from a parameter dict.

The basic components' builders live in :mod:`dosc_ros.core.components` (below the
method registry, which uses them) and are offered here too, beside the controller's.
"""

from __future__ import annotations

from .components import (make_deadzone_from_params, make_delay_from_params,
                         make_disturbance_from_params, make_plant_from_params,
                         make_reference_from_params)
from .methods import METHODS

__all__ = ["make_controller_from_params", "make_deadzone_from_params", "make_delay_from_params",
           "make_disturbance_from_params", "make_plant_from_params",
           "make_reference_from_params"]


def make_controller_from_params(params: dict):
    """The controller of ``params['method']`` (see :mod:`dosc_ros.core.methods`)."""
    return METHODS[params["method"]].build(params)
