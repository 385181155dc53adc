"""The offline simulator over a MuJoCo plant: a params file in, a run out.

:func:`load_params` reads ``config/mujoco_arm*.yaml``; :func:`make_loop` builds the
simulator's :class:`~dosc_ros.core.simulator.Loop` with :func:`~.adapter.from_params`'s
plant and a controller that knows of the model only what :func:`~.model.describe` reads
(the declared basis, with ``predictor.basis: declared``; ``predictor.b`` and the
``joint_state.scales`` are in the params file).
"""

from __future__ import annotations

from ..core.builders import (make_controller_from_params, make_deadzone_from_params,
                             make_delay_from_params, make_reference_from_params)
from ..core.config import NODES, read_params_file
from ..core.parameters import SPEC_BY_NAME, ConfigError, defaults, validate
from ..core.simulator import Loop
from .adapter import MujocoPlant, from_params

#: Parameters of CONTRACT part A that a branch without the joint_state interface does not
#: declare yet: kept aside from validation there, passed through as they are.
_INTERFACE = ("plant_interface", "joint_state.joint", "joint_state.fields",
              "joint_state.scales")


def _plant_accepted(value) -> bool:
    try:
        validate({"plant": value})
    except ConfigError:
        return False
    return True


def load_params(path) -> dict:
    """The suite's parameters from ``path`` (defaults, ``/**``, then each node's block).

    A ``plant: module:attribute`` reference, and CONTRACT part A's ``plant_interface`` and
    ``joint_state.*``, are passed through unvalidated where this version of the schema does
    not know them yet; everything else is validated as ``load_suite_params`` does.
    """
    blocks = read_params_file(path)
    params, aside = defaults(), {}
    for node in ("*",) + NODES:
        block = dict(blocks.get(node, {}))
        for name in _INTERFACE:
            if name in block and name not in SPEC_BY_NAME:
                aside[name] = block.pop(name)
        if "plant" in block and ":" in str(block["plant"]) and \
                not _plant_accepted(block["plant"]):
            aside["plant"] = block.pop("plant")
        params.update(block)
    params = validate(params)
    params.update(aside)
    return params


def make_controller(params: dict, plant: MujocoPlant):
    """The controller of ``params['method']``; with ``predictor.basis: declared`` its
    regressors are the plant's declared basis (what :func:`~.model.describe` reads)."""
    if params["method"] == "predictor" and params["predictor.basis"] == "declared":
        from ..core.predictor import (PredictorController, check_identification_allowed,
                                      predictor_settings_from_params)
        check_identification_allowed(params)
        return PredictorController(predictor_settings_from_params(params),
                                   make_deadzone_from_params(params),
                                   make_delay_from_params(params),
                                   make_reference_from_params(params), params["dt"],
                                   regressor_basis=plant.basis)
    if params["method"] not in ("paper", "no-compensation", "no-observer", "predictor",
                                "pade"):
        raise ConfigError("method", f"{params['method']!r} needs the plant's true f, which a "
                                    "MuJoCo plant does not have in closed form")
    return make_controller_from_params(params)


def make_loop(params: dict) -> Loop:
    """The offline loop of ``params`` with the MuJoCo plant of ``mujoco.model``."""
    plant = from_params(params)
    if params["n"] != plant.n:
        raise ConfigError("n", f"the MuJoCo model {params.get('mujoco.model')!r} has order "
                               f"{plant.n}, got n = {params['n']}")
    return Loop(params, plant=plant, controller=make_controller(params, plant))
